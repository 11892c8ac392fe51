//! `labflow dry-run --vision rendered`: the simulated cameras render what they see, and the real
//! detection pipeline reads the frames.
//!
//! The default simulator vision is a noise model over the world's truth. Rendered vision swaps each
//! camera's `Vision` device for one that asks the vision worker: every `detect_markers` or
//! `detect_qr` sends the camera's view of the world at that moment (its stations' markers,
//! landmark markers, QR stickers on the zones) as a scene, which the worker renders through the
//! camera model, with noise and blur, and reads with the OpenCV pipeline. The run waits for the
//! answer on its own thread, so a dry-run's virtual clock stands still meanwhile, as it did when
//! the frame was rendered in this process. Each zone's homography is computed from the same camera
//! model and the zone's observation pose, as a calibration against the table would give it.
//! Faults and the time a frame takes are those of the simulated vision. A hand-held scanner's
//! camera keeps the noise model: the simulated person does not aim it at a landmark.

use crate::vision_worker::{Handle, Worker};
use labflow_check::model::{Camera, Frame, Lab};
use labflow_drivers::error::DriverError;
use labflow_drivers::sim::devices::Shared;
use labflow_drivers::sim::{FaultKind, SimLab, StickerKind};
use labflow_drivers::traits::{MarkerDetection, QrDetection, Vision};
use labflow_optics::sorting::PointPair;
use labflow_optics::VisionError;
use labflow_optics::{CameraModel, Homography, ItemKind, RenderOptions, Scene, SceneItem};
use labflow_runtime::dryrun::SimCustomizer;
use nalgebra::{Matrix3, Point3};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// Why rendered vision cannot be set up for a lab: a camera's model or a zone's homography.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum RenderedVisionError {
    /// The camera's calibration file exists but cannot be read as one.
    #[error("camera `{camera}`: {}: {source}", path.display())]
    Calibration { camera: String, path: PathBuf, source: VisionError },
    /// The default model for the camera's resolution is not a valid camera.
    #[error("camera `{camera}`: {source}")]
    Camera { camera: String, source: VisionError },
    /// The pixel → table homography of a zone cannot be computed from the camera model.
    #[error("zone `{zone}`: {source}")]
    Homography { zone: String, source: VisionError },
    /// The vision worker cannot be found or started.
    #[error("{0}")]
    Worker(String),
}

/// The camera model of a simulated camera: its calibration file if it can be read, else a model
/// for its resolution (1920 × 1080 by default) with a focal length of 0.45 image widths (about
/// 96° across: a table camera 18 cm above the parts sees 40 × 22 cm) and a little barrel distortion.
pub fn camera_model(camera: &Camera, base: &Path) -> Result<(CameraModel, String), RenderedVisionError> {
    let mut missing = String::new();
    if let Some(file) = &camera.intrinsics {
        let path = base.join(file);
        if path.exists() {
            let model = CameraModel::load(&path).map_err(|source| RenderedVisionError::Calibration {
                camera: camera.name.clone(),
                path: path.clone(),
                source,
            })?;
            return Ok((model, format!("calibration {}", path.display())));
        }
        missing = format!(" (its calibration {} does not exist yet; `labflow calibrate camera` writes it)", path.display());
    }
    let (width, height) = camera.resolution.unwrap_or((1920, 1080));
    let f = 0.45 * f64::from(width);
    let mut model = CameraModel::pinhole(width, height, f, f, f64::from(width) / 2.0, f64::from(height) / 2.0);
    model.k1 = -0.05;
    model.k2 = 0.01;
    model.validate().map_err(|source| RenderedVisionError::Camera { camera: camera.name.clone(), source })?;
    Ok((model, format!("default model {width} × {height}, f = {f} px{missing}")))
}

/// The language writes AprilTag dictionaries as `36h11`; OpenCV's names are `apriltag_36h11`.
pub(crate) fn dictionary_name(dictionary: &str) -> String {
    let is_apriltag = dictionary.split_once('h').is_some_and(|(a, b)| {
        !a.is_empty() && !b.is_empty() && a.chars().all(|c| c.is_ascii_digit()) && b.chars().all(|c| c.is_ascii_digit())
    });
    if is_apriltag {
        format!("apriltag_{dictionary}")
    } else {
        dictionary.to_string()
    }
}

/// How the rendered frames differ from perfect ones.
pub fn render_options(seed: u64) -> RenderOptions {
    RenderOptions { noise_sigma: 1.5, blur_sigma: 0.6, seed, ..RenderOptions::default() }
}

/// A camera's view of the simulated world as a scene to render.
fn scene(world: &Shared, camera: &str) -> Scene {
    let items = SimLab::view(world, camera)
        .into_iter()
        .map(|sticker| SceneItem {
            camera_from_item: sticker.camera_from_sticker,
            kind: match sticker.kind {
                StickerKind::Marker { dictionary, id, size } => {
                    ItemKind::Marker { dictionary: dictionary_name(&dictionary), id, size_mm: size.get() }
                }
                StickerKind::Qr { text, size } => ItemKind::Qr { text, size_mm: size.get() },
            },
        })
        .collect();
    Scene { items }
}

/// The pixel → zone homography of a camera on an arm's tool at the zone's observation pose,
/// for stickers at the zone's pick height: the map a calibration against the table would give.
pub fn zone_homography(
    model: &CameraModel,
    camera: &Camera,
    observe: &labflow_check::model::Pose,
    pick_z: f64,
) -> Result<Matrix3<f64>, VisionError> {
    let mount = camera.mount.as_ref().map(|m| m.isometry()).unwrap_or_else(nalgebra::Isometry3::identity);
    let camera_from_zone = (observe.isometry() * mount).inverse();
    let mut pairs = Vec::new();
    for dx in [-120.0, -40.0, 40.0, 120.0] {
        for dy in [-60.0, 0.0, 60.0] {
            let on_table = Point3::new(observe.x.get() + dx, observe.y.get() + dy, pick_z);
            let pixel = model.project_undistorted(&(camera_from_zone * on_table))?;
            pairs.push(PointPair::new(pixel.x, pixel.y, on_table.x, on_table.y));
        }
    }
    Ok(*Homography::from_pairs(&pairs)?.matrix())
}

/// A rendered camera that takes the simulated vision's time and honours its faults. Each frame's
/// noise is seeded by `options.seed` plus the frames rendered before it, so a run is
/// reproducible.
struct SimRenderedVision {
    handle: Handle,
    model: CameraModel,
    options: RenderOptions,
    frame: AtomicU64,
    camera: String,
    world: Shared,
}

impl SimRenderedVision {
    fn fault(&self, kind: FaultKind) -> bool {
        self.world.lock().unwrap_or_else(|p| p.into_inner()).fault(kind)
    }

    /// The next frame's options and the scene it shows.
    fn next(&self) -> (RenderOptions, Scene) {
        let n = self.frame.fetch_add(1, Ordering::Relaxed);
        (RenderOptions { seed: self.options.seed.wrapping_add(n), ..self.options }, scene(&self.world, &self.camera))
    }
}

#[async_trait::async_trait]
impl Vision for SimRenderedVision {
    async fn detect_markers(
        &self,
        dictionary: &str,
        size: labflow_drivers::units::Millimetres,
    ) -> Result<Vec<MarkerDetection>, DriverError> {
        tokio::time::sleep(Duration::from_secs_f64(1.0 / 30.0)).await;
        if self.fault(FaultKind::MarkerNotSeen) {
            return Ok(Vec::new());
        }
        let (options, scene) = self.next();
        self.handle.rendered_markers(self.model, options, scene, &dictionary_name(dictionary), size)
    }

    async fn detect_qr(&self) -> Result<Vec<QrDetection>, DriverError> {
        tokio::time::sleep(Duration::from_secs_f64(0.1)).await;
        if self.fault(FaultKind::QrUnreadable) {
            return Err(DriverError::QrUnreadable);
        }
        let (options, scene) = self.next();
        self.handle.rendered_qr(self.model, options, scene)
    }
}

/// Rendered vision for every camera of `lab`, whose calibration files are relative to `base`.
/// Returns the change to make to each simulated lab, and a line per camera saying which model it
/// renders with.
pub fn customizer(lab: &Lab, base: &Path) -> Result<(SimCustomizer, Vec<String>), RenderedVisionError> {
    let mut models = Vec::new();
    let mut notes = Vec::new();
    for camera in &lab.cameras {
        // The simulated person holds a scanner with its camera straight over the target, where a
        // real field of view shows no landmark; scanners keep the noise model.
        if lab.scanners.iter().any(|s| s.camera == camera.name) {
            notes.push(format!("camera `{}`: a hand-held scanner's, kept on the noise model", camera.name));
            continue;
        }
        let (model, source) = camera_model(camera, base)?;
        notes.push(format!("camera `{}`: {source}", camera.name));
        models.push((camera.clone(), model));
    }
    let mut homographies = Vec::new();
    for zone in &lab.zones {
        let Some((camera, model)) = models.iter().find(|(c, _)| c.name == zone.camera) else { continue };
        if !matches!(camera.on, Some(Frame::ArmTool(_))) || zone.observe.frame != zone.frame {
            continue;
        }
        let homography = zone_homography(model, camera, &zone.observe, zone.pick_z.get())
            .map_err(|source| RenderedVisionError::Homography { zone: zone.name.clone(), source })?;
        homographies.push((zone.name.clone(), homography));
        notes.push(format!(
            "zone `{}`: pixel → table homography from the camera model at the observation pose{}",
            zone.name,
            if zone.homography.is_some() { " (the simulated table's own, in place of the zone's calibration file)" } else { "" }
        ));
    }
    // The worker is started once, here, so that a missing one is said before anything runs.
    let worker = if models.is_empty() { None } else { Some(Worker::shared().map_err(RenderedVisionError::Worker)?) };
    let hook = move |sim: &mut SimLab| {
        let seed = sim.world.lock().unwrap_or_else(|p| p.into_inner()).config.seed;
        for (i, (camera, model)) in models.iter().enumerate() {
            let Some(worker) = &worker else { break };
            let options = render_options(seed.wrapping_mul(1000).wrapping_add(i as u64 * 100_000_000));
            let vision = SimRenderedVision {
                handle: Handle::new(worker.clone()),
                model: *model,
                options,
                frame: AtomicU64::new(0),
                camera: camera.name.clone(),
                world: sim.world.clone(),
            };
            sim.devices.vision.insert(camera.name.clone(), Arc::new(vision));
        }
        for (zone, h) in &homographies {
            // The run's calibration errs as the zone's fit says (identity without one).
            let error = sim.world.lock().unwrap_or_else(|p| p.into_inner()).calibration_error(zone);
            sim.devices.homographies.insert(zone.clone(), error * *h);
        }
    };
    Ok((SimCustomizer(Arc::new(hook)), notes))
}
