//! The simulated world: where everything truly is, which differs from the drawing by the
//! configured disturbances, and what happened to it (the report).

use super::config::{FaultKind, FaultWhen, SimConfig};
use super::monitor::{transition, Operation, Phase, Violation};
use crate::geometry::touch::TouchLayout;
use crate::model::{Capture, Frame, Lab, Seating, Station, DEFAULT_CAPTURE, DEFAULT_TOLERANCE, NEST_REACH};
use crate::pose::rotation_from_rpy;
use crate::traits::Intent;
use crate::twin;
use crate::units::{Degrees, Millimetres};
use nalgebra::{Isometry3, Matrix3, Point3, Translation3, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::collections::HashMap;
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::Arc;

/// A plate let go at a station's nest: the station whose handover is nearest the release, among
/// those within [`NEST_REACH`] of it in their nest's plane, whatever else runs at the same time.
///
/// The figures compare the released tool pose with the station's true handover pose (where the
/// instrument really is, not where localization put it), in the handover's own frame:
/// `position_error` is the distance between them in the handover frame's x–y plane (the nest's
/// plane; the height is left out, so a deliberate approach or drop height is no error),
/// `angle_error` the angle of the rotation between them, `height` how far the release was above
/// the seat along the nest's upward normal (the handover's z axis, turned to point up when it
/// points down, as a gripper's tool axis does; negative below the seat).
#[derive(Clone, Debug, PartialEq, Serialize, schemars::JsonSchema)]
pub struct Placement {
    pub station: String,
    /// The arm that let it go.
    pub arm: String,
    /// The tool at the release against the nest's true handover, in `world` (tool minus truth,
    /// signed), along x, y and z: what a study measures with a ruler on the table.
    pub error_x: Millimetres,
    pub error_y: Millimetres,
    pub error_z: Millimetres,
    pub position_error: Millimetres,
    pub angle_error: Degrees,
    pub height: Millimetres,
    /// Within the station's `tolerance` (its model's, else [`crate::model::DEFAULT_TOLERANCE`]):
    /// the precision the protocol asked for, on `position_error` and `angle_error`.
    pub within_tolerance: bool,
    /// How the plate came to rest, judged against the station's `capture` (its model's, else
    /// [`crate::model::DEFAULT_CAPTURE`]) by [`Capture::judge`]: `seated`, `partial`, `missed`,
    /// `dropped-high` or `crashed`. A placement succeeds when it is `seated`.
    pub outcome: Seating,
}

/// A plate let go into a storage (a rack slot, a hotel, a declared spot on a table): the storage
/// whose `at` pose is nearest the release, within [`NEST_REACH`] of it in its plane, when no
/// station's nest is nearer. Its figures are those of a [`Placement`], against the storage's
/// `at` pose; a storage declares no nest, so it is judged against no capture or tolerance.
#[derive(Clone, Debug, PartialEq, Serialize, schemars::JsonSchema)]
pub struct Stored {
    pub storage: String,
    pub arm: String,
    /// As a [`Placement`]'s, against the storage's `at` pose.
    pub error_x: Millimetres,
    pub error_y: Millimetres,
    pub error_z: Millimetres,
    pub position_error: Millimetres,
    pub angle_error: Degrees,
    pub height: Millimetres,
}

/// A plate let go over no station's nest and no storage (further than [`NEST_REACH`] from every
/// one in its plane): the simulated cell cannot say where it ended up, and the run is no success.
#[derive(Clone, Debug, PartialEq, Serialize, schemars::JsonSchema)]
pub struct Loose {
    pub arm: String,
    /// Where the tool was, in `world`, mm.
    pub at: [f64; 3],
    /// The station or storage whose seat was nearest, and how far from it the plate was let go.
    pub nearest: Option<String>,
    pub distance: Millimetres,
}

/// A pick at a place found by vision (a QR part, a scanned target).
#[derive(Clone, Debug, PartialEq, Serialize, schemars::JsonSchema)]
pub struct Pick {
    pub what: String,
    /// Distance in the table's plane from the object's true position to the tool (Euclidean).
    pub error: Millimetres,
    /// The same, along x and along y (tool minus truth, signed): in `world` for a scanned
    /// target, in the zone's frame for a part on a zone.
    pub error_x: Millimetres,
    pub error_y: Millimetres,
    pub held: bool,
    /// The object, when it can be picked again (a scanner target, put back between presses);
    /// a part taken off a zone is gone once picked.
    pub object: Option<usize>,
}

const ZERO: Degrees = Degrees::new(0.0);
const HALF_TURN: Degrees = Degrees::new(180.0);

/// The side of a QR sticker.
pub const QR_STICKER: Millimetres = Millimetres::new(20.0);

/// Something a camera can image, and where it is in the camera's optical frame (mm).
#[derive(Clone, Debug, PartialEq)]
pub struct Sticker {
    pub kind: StickerKind,
    pub camera_from_sticker: Isometry3<f64>,
}

#[derive(Clone, Debug, PartialEq)]
pub enum StickerKind {
    /// A fiducial marker of a dictionary (`4x4_50`, `apriltag_36h11`), with its side.
    Marker { dictionary: String, id: u32, size: Millimetres },
    /// A QR sticker with its text and side.
    Qr { text: String, size: Millimetres },
}

/// The bin for parts whose label no other bin names.
pub const REJECT_BIN: &str = "reject";

/// A part dropped into a bin.
#[derive(Clone, Debug, PartialEq, Serialize, schemars::JsonSchema)]
pub struct Sorted {
    pub label: String,
    pub bin: String,
    pub correct: bool,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, schemars::JsonSchema)]
pub struct SimReport {
    pub placements: Vec<Placement>,
    /// Plates let go into storage.
    pub stored: Vec<Stored>,
    /// Plates let go over no nest and no storage.
    pub loose: Vec<Loose>,
    pub picks: Vec<Pick>,
    pub sorted: Vec<Sorted>,
    /// Faults injected: kind and the plan step that was running.
    pub faults: Vec<(String, u32)>,
    /// Parts still on each zone at the end.
    pub left_on_zones: Vec<(String, usize)>,
    /// Devices told to stop, in order.
    pub stopped: Vec<String>,
    /// Each requested fault that never fired, and why: a fault that did not happen tested
    /// nothing, and a run must not pass for having survived it.
    pub unfired: Vec<String>,
    /// Every breach of what the checker proves that the monitor saw, in order.
    pub violations: Vec<Violation>,
}

/// What a gripper holds.
#[derive(Clone, Debug, PartialEq)]
pub enum Held {
    /// Labware from storage or a station.
    Plate,
    /// A labelled part from a zone.
    Part { label: String },
    /// The object at a scanner target.
    Object { target: usize },
}

#[derive(Clone, Debug)]
pub struct ArmState {
    /// The tool flange in the arm's base frame.
    pub pose: Isometry3<f64>,
    pub holding: Option<Held>,
    /// The protocol's name for what it holds, when the grip that took it named one.
    pub item: Option<String>,
    pub outputs: HashMap<u32, bool>,
    /// Where the joints are (degrees), for an arm whose joints the cell models
    /// (`model::Arm::joints`); `None` for the others.
    pub joints: Option<[f64; 4]>,
}

/// A labelled part on a zone, at (x, y) in the zone's frame.
#[derive(Clone, Debug)]
pub struct Part {
    pub label: String,
    pub x: f64,
    pub y: f64,
    /// Rotation of the sticker about the zone's z axis (its yaw).
    pub angle: Degrees,
}

pub struct World {
    pub lab: Lab,
    pub config: SimConfig,
    rng: ChaCha8Rng,
    /// The step the executor started last (shared with it), for step-triggered faults.
    step_started: Arc<AtomicU32>,
    occurrences: HashMap<FaultKind, usize>,
    fired: Vec<usize>,
    /// Each instrument's true pose relative to its nominal one.
    disturbance: HashMap<String, Isometry3<f64>>,
    /// Each landmark's true pose relative to its declared one (markers are placed by hand).
    landmarks: HashMap<(String, u32), Isometry3<f64>>,
    /// Each arm's true mount relative to its declared one.
    mounts: HashMap<String, Isometry3<f64>>,
    /// The station whose dock the base is at, and the base's pose error there (true base pose in
    /// the ideal docked base pose).
    pub base_at: Option<String>,
    base_error: Isometry3<f64>,
    pub arms: HashMap<String, ArmState>,
    pub parts: HashMap<String, Vec<Part>>,
    /// The scanner targets (world), and which one the person holds the scanner on.
    pub targets: Vec<Point3<f64>>,
    pub taken: Vec<bool>,
    pub scanner_at: Option<usize>,
    /// Where the person put the scanner's tip for the last press, relative to the target
    /// (world, mm, in the table's plane).
    pub scanner_press: Vector3<f64>,
    /// Each calibrated zone's calibration error this run: the affine map from where the table
    /// point truly is to where the run's homography puts it (see [`World::calibration_error`]).
    pub calibration_errors: HashMap<String, Matrix3<f64>>,
    /// For each arm, the station whose nest took the last plate it let go (`None` when it went
    /// elsewhere, or the arm let go of something else).
    pub placed_at: HashMap<String, Option<String>>,
    /// Where each station is in its receive → place → run → give → pick cycle (the monitor's).
    pub phases: HashMap<String, Phase>,
    /// What each arm's next grip or release is for, as the executor said (the monitor's).
    pub pending: HashMap<String, Intent>,
    pub report: SimReport,
}

impl World {
    pub fn new(lab: &Lab, config: SimConfig, step_started: Arc<AtomicU32>) -> World {
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
        let mut disturbance = HashMap::new();
        for station in &lab.stations {
            let pose = twin::planar(&mut rng, config.errors.disturbance_mm, config.errors.disturbance_deg);
            disturbance.insert(station.name.clone(), pose);
        }
        let mut landmarks = HashMap::new();
        for set in &lab.markers {
            for (id, _) in &set.markers {
                let offset = planar_normal(&mut rng, config.landmark_sigma_mm);
                landmarks.insert((set.name.clone(), *id), offset);
            }
        }
        let mut mounts = HashMap::new();
        for arm in &lab.arms {
            mounts.insert(arm.name.clone(), twin::mount_error(&mut rng, config.errors.mount_mm));
        }
        let mut arms = HashMap::new();
        for arm in &lab.arms {
            let geometry = arm.joints().and_then(|j| j.geometry());
            // An arm whose joints are modelled starts with them at zero (its home posture),
            // unless the cell gives it a home its joints reach.
            let (home, joints) = match (arm.home.as_ref().map(|h| h.isometry()), geometry) {
                (Some(home), Some(g)) => {
                    let t = home.translation.vector;
                    (home, g.inverse([t.x, t.y, t.z], crate::pose::rpy_of(&home.rotation).2.get(), 0.0))
                }
                (Some(home), None) => (home, None),
                (None, Some(g)) => {
                    let (p, yaw) = g.forward([0.0; 4]);
                    let rotation = rotation_from_rpy(Degrees::new(0.0), Degrees::new(0.0), Degrees::new(yaw));
                    (Isometry3::from_parts(nalgebra::Translation3::new(p[0], p[1], p[2]), rotation), Some([0.0; 4]))
                }
                (None, None) => (Isometry3::translation(0.0, 0.0, arm.reach.get() * 0.5), None),
            };
            arms.insert(arm.name.clone(), ArmState { pose: home, holding: None, item: None, outputs: HashMap::new(), joints });
        }
        let mut world = World {
            lab: lab.clone(),
            config,
            rng,
            step_started,
            occurrences: HashMap::new(),
            fired: Vec::new(),
            disturbance,
            landmarks,
            mounts,
            base_at: None,
            base_error: Isometry3::identity(),
            arms,
            parts: HashMap::new(),
            targets: Vec::new(),
            taken: Vec::new(),
            scanner_at: None,
            scanner_press: Vector3::zeros(),
            calibration_errors: HashMap::new(),
            placed_at: HashMap::new(),
            phases: lab.stations.iter().map(|s| (s.name.clone(), Phase::Idle)).collect(),
            pending: HashMap::new(),
            report: SimReport::default(),
        };
        world.lay_out_parts();
        world.lay_out_targets();
        world
    }

    /// Whether to inject a fault of this kind now.
    pub fn fault(&mut self, kind: FaultKind) -> bool {
        let count = {
            let c = self.occurrences.entry(kind).or_insert(0);
            *c += 1;
            *c
        };
        let step = self.step_started.load(Ordering::Relaxed);
        let faults = self.config.faults.clone();
        for (index, fault) in faults.iter().enumerate() {
            if fault.kind != kind {
                continue;
            }
            let fire = match fault.when {
                FaultWhen::Probability(p) => self.rng.random::<f64>() < p,
                FaultWhen::Step(s) => step >= s && !self.fired.contains(&index),
                FaultWhen::Occurrence(n) => count == n,
            };
            if fire {
                self.fired.push(index);
                self.report.faults.push((kind.name().to_string(), step));
                return true;
            }
        }
        false
    }

    pub fn uniform(&mut self, half_width: f64) -> f64 {
        twin::uniform(&mut self.rng, half_width)
    }

    /// The calibration error of a zone's homography this run, drawn once: a fit to n points of
    /// error σ per axis ([`super::config::HomographyFit::point_sigma_mm`]) spread evenly over
    /// the camera's view errs, at a point of that view, by σ²·(leverage), on average 4σ²/n per
    /// axis for a homography's 4 parameters per axis. The twin draws an affine error of that
    /// size: an offset of variance 2σ²/n and a gradient whose share over the view is another
    /// 2σ²/n (the projective terms' part is taken into the gradient). Identity for a zone with
    /// no fit.
    pub fn calibration_error(&mut self, zone: &str) -> Matrix3<f64> {
        if let Some(e) = self.calibration_errors.get(zone) {
            return *e;
        }
        let fit = self.config.homography_fits.get(zone).copied();
        let centre = self.lab.zone(zone).map(|z| (z.observe.x.get(), z.observe.y.get()));
        let error = match (fit.and_then(|f| f.point_sigma_mm().map(|s| (s, f.points))), centre) {
            (Some((sigma, n)), Some((cx, cy))) if sigma > 0.0 => {
                let n = n as f64;
                let k = super::devices::QR_PIXELS_PER_MM;
                // An even spread over a w × h view has variance w²/12 and h²/12.
                let spread = [super::devices::IMAGE_WIDTH / k / 12f64.sqrt(), super::devices::IMAGE_HEIGHT / k / 12f64.sqrt()];
                let offset = [self.normal(sigma * (2.0 / n).sqrt()), self.normal(sigma * (2.0 / n).sqrt())];
                // Each axis's error gains σ²/n per view axis from its gradient: 2σ²/n in all.
                let mut g = [[0.0; 2]; 2];
                for row in &mut g {
                    for (j, cell) in row.iter_mut().enumerate() {
                        *cell = self.normal(sigma / (n.sqrt() * spread[j]));
                    }
                }
                // p' = p + a + G·(p − c).
                Matrix3::new(
                    1.0 + g[0][0],
                    g[0][1],
                    offset[0] - g[0][0] * cx - g[0][1] * cy,
                    g[1][0],
                    1.0 + g[1][1],
                    offset[1] - g[1][0] * cx - g[1][1] * cy,
                    0.0,
                    0.0,
                    1.0,
                )
            }
            _ => Matrix3::identity(),
        };
        self.calibration_errors.insert(zone.to_string(), error);
        error
    }

    pub fn normal(&mut self, sigma: f64) -> f64 {
        twin::normal(&mut self.rng, sigma)
    }

    pub fn chance(&mut self, p: f64) -> bool {
        self.rng.random::<f64>() < p
    }

    pub fn normal_vector(&mut self, sigma: f64) -> Vector3<f64> {
        twin::normal_vector(&mut self.rng, sigma)
    }

    /// A small random rigid motion: ±mm per axis, ±deg about each axis.
    pub fn jitter(&mut self, mm: f64, deg: f64) -> Isometry3<f64> {
        twin::jitter(&mut self.rng, mm, deg)
    }

    /// σ per axis of where an arm ends a move, mm: the configured figure for every arm, else the
    /// arm's declared repeatability (`twin::ErrorModel::arm_sigma`).
    pub fn arm_sigma(&self, arm: &str) -> f64 {
        match self.lab.arm(arm) {
            Some(model) => self.config.errors.arm_sigma(model),
            None => self.config.errors.arm_sigma_mm.unwrap_or(twin::DEFAULT_ARM_SIGMA.get()),
        }
    }

    /// The base arrives at a station's dock by navigation.
    pub fn arrive(&mut self, station: Option<String>) {
        self.base_at = station;
        let (mm, deg) = (self.config.errors.waypoint_mm, self.config.errors.waypoint_deg);
        self.base_error = twin::planar(&mut self.rng, mm, deg);
    }

    /// The base is at this station's dock (`None`: at none) exactly, without the errors a
    /// simulated drive or docking draws: what the world takes when a real base got there (its
    /// own error is in the real cell, which the world cannot know), and what a protocol
    /// simulator's world takes, so that the two agree.
    pub fn place_base(&mut self, station: Option<String>) {
        self.base_at = station;
        self.base_error = Isometry3::identity();
    }

    /// The base docks on its station's VL marker.
    pub fn dock(&mut self) {
        let (mm, deg) = (self.config.errors.docking_mm, self.config.errors.docking_deg);
        self.base_error = twin::planar(&mut self.rng, mm, deg);
    }

    /// Where a camera truly is in the world now (its optical frame: z forward).
    pub fn world_from_camera(&self, camera: &str) -> Option<Isometry3<f64>> {
        let model = self.lab.camera(camera)?;
        if let Some(Frame::ArmTool(arm)) = &model.on {
            let tool = self.arms.get(arm)?.pose;
            let mount = model.mount.as_ref().map(|m| m.isometry()).unwrap_or_else(Isometry3::identity);
            return Some(self.world_from_arm_base(arm) * tool * mount);
        }
        if let Some(scanner) = self.lab.scanners.iter().find(|s| s.camera == camera) {
            let target = self.targets.get(self.scanner_at?)?;
            let camera_from_tip = scanner.tip.as_ref().map(|t| t.isometry()).unwrap_or_else(Isometry3::identity);
            // The person holds the scanner tip on the target, camera looking down (rolled half a turn).
            let tip = target.coords + self.scanner_press;
            let world_from_tip = Isometry3::from_parts(Translation3::from(tip), rotation_from_rpy(HALF_TURN, ZERO, ZERO));
            return Some(world_from_tip * camera_from_tip.inverse());
        }
        if let (Some(on), Some(mount)) = (&model.on, &model.mount) {
            if *on == Frame::World {
                return Some(mount.isometry());
            }
        }
        None
    }

    /// Where a frame of the cell truly is in the world, for the frames zones are declared in.
    pub fn world_from_frame(&self, frame: &Frame) -> Option<Isometry3<f64>> {
        match frame {
            Frame::World => Some(Isometry3::identity()),
            Frame::ArmBase(arm) => Some(self.world_from_arm_base(arm)),
            Frame::Inst(station) => self.world_from_inst(station),
            Frame::Marker(station) => self.world_from_marker(station),
            _ => None,
        }
    }

    /// Every sticker a camera could image now, in its optical frame: the stations' fiducial
    /// markers, the landmark markers and the QR stickers on the zones. Each sticker's frame has
    /// its origin at the sticker's centre, x to the right and y up as printed, z out of its face.
    /// Whether a sticker is in view, and how it looks, is the renderer's to say.
    pub fn view(&self, camera: &str) -> Vec<Sticker> {
        let Some(world_from_camera) = self.world_from_camera(camera) else { return Vec::new() };
        let camera_from_world = world_from_camera.inverse();
        let mut out = Vec::new();
        for station in &self.lab.stations {
            let (Some(marker), Some(world_from_marker)) = (&station.marker, self.world_from_marker(&station.name)) else { continue };
            out.push(Sticker {
                kind: StickerKind::Marker { dictionary: marker.dict.clone(), id: marker.id, size: marker.size },
                camera_from_sticker: camera_from_world * world_from_marker,
            });
        }
        for set in &self.lab.markers {
            for (id, _) in &set.markers {
                let Some(world_from_marker) = self.world_from_landmark(&set.name, *id) else { continue };
                out.push(Sticker {
                    kind: StickerKind::Marker { dictionary: set.dict.clone(), id: *id, size: set.size },
                    camera_from_sticker: camera_from_world * world_from_marker,
                });
            }
        }
        for zone in &self.lab.zones {
            let Some(world_from_zone) = self.world_from_frame(&zone.frame) else { continue };
            for part in self.parts.get(&zone.name).into_iter().flatten() {
                // Face up on the part's top, where the vacuum cup picks it, turned by its angle.
                let zone_from_sticker =
                    Isometry3::from_parts(Translation3::new(part.x, part.y, zone.pick_z.get()), rotation_from_rpy(ZERO, ZERO, part.angle));
                out.push(Sticker {
                    kind: StickerKind::Qr { text: part.label.clone(), size: QR_STICKER },
                    camera_from_sticker: camera_from_world * world_from_zone * zone_from_sticker,
                });
            }
        }
        out
    }

    /// Where a landmark of a marker set truly is.
    pub fn world_from_landmark(&self, set: &str, id: u32) -> Option<Isometry3<f64>> {
        let declared = self.lab.marker_set(set)?.markers.iter().find(|(i, _)| *i == id)?.1.isometry();
        Some(declared * self.landmarks.get(&(set.to_string(), id)).copied().unwrap_or_else(Isometry3::identity))
    }

    /// Where an arm's base truly is in `world` (the frame the base carries, or the cell's).
    pub fn world_from_arm_base(&self, arm: &str) -> Isometry3<f64> {
        let declared = self.lab.arm(arm).and_then(|a| a.mount.as_ref()).map(|m| m.isometry()).unwrap_or_else(Isometry3::identity);
        declared * self.mounts.get(arm).copied().unwrap_or_else(Isometry3::identity)
    }

    /// Where a station's instrument frame truly is in `world`, if the base is docked there (or
    /// there is no base, so the cell is fixed, or the station has no dock, so it rides on the
    /// base).
    pub fn world_from_inst(&self, station: &str) -> Option<Isometry3<f64>> {
        let model = self.lab.station(station)?;
        let at = model.at.as_ref()?.isometry();
        let disturbance = self.disturbance.get(station).copied().unwrap_or_else(Isometry3::identity);
        if self.lab.bases.is_empty() || model.dock.is_none() {
            return Some(at * disturbance);
        }
        if !self.docked_at(station) {
            return None;
        }
        Some(self.base_error.inverse() * at * disturbance)
    }

    /// Whether the base is at this station's dock, which other stations may share.
    pub fn docked_at(&self, station: &str) -> bool {
        let dock_of = |name: &str| self.lab.station(name).and_then(|s| s.dock.clone());
        match (self.base_at.as_deref().and_then(dock_of), dock_of(station)) {
            (Some(here), Some(dock)) => here == dock,
            _ => false,
        }
    }

    // --- the monitor ------------------------------------------------------------------------

    /// What the executor said this arm's next grip (or release) is for, taken once.
    pub fn take_intent(&mut self, arm: &str, grip: bool) -> (Option<String>, Option<String>, u32) {
        let step = self.step_started.load(Ordering::Relaxed);
        match self.pending.remove(arm) {
            Some(Intent::Grip { item, station, step, .. }) if grip => (item, station, step),
            Some(Intent::Release { item, station, step, .. }) if !grip => (item, station, step),
            _ => (None, None, step),
        }
    }

    /// The plan step the executor began last.
    pub fn current_step(&self) -> u32 {
        self.step_started.load(Ordering::Relaxed)
    }

    pub fn violation(&mut self, violation: Violation) {
        self.report.violations.push(violation);
    }

    /// An instrument is asked to do something: out of its cycle's order, it is a violation. The
    /// cycle moves on all the same, as the checker's state does, so one mistake is one record.
    pub fn operate(&mut self, station: &str, operation: Operation, step: u32) {
        let Some(model) = self.lab.station(station) else { return };
        let (allowed, next) = transition(model, operation);
        let phase = self.phases.get(station).copied().unwrap_or(Phase::Idle);
        if !allowed.contains(&phase) {
            self.violation(Violation::InstrumentOrder { station: station.to_string(), operation, phase, step });
        }
        self.phases.insert(station.to_string(), next);
    }

    /// A station is about to be localized: on a mobile base, the base must be at its dock.
    pub fn localizing(&mut self, station: &str, step: u32) {
        let has_dock = self.lab.station(station).is_some_and(|s| s.dock.is_some());
        if self.lab.bases.is_empty() || !has_dock || self.docked_at(station) {
            return;
        }
        let base_at = self.base_at.as_deref().and_then(|s| self.lab.station(s)).and_then(|s| s.dock.clone());
        self.violation(Violation::NotDocked { station: station.to_string(), base_at, step });
    }

    pub fn world_from_marker(&self, station: &str) -> Option<Isometry3<f64>> {
        let model = self.lab.station(station)?;
        Some(self.world_from_inst(station)? * inst_from_marker(model))
    }

    /// Judges a plate let go at the arm's current pose, where it is let go: at the nearest
    /// station's nest or storage seat within [`NEST_REACH`] of the release in its plane (a
    /// [`Placement`] or a [`Stored`]), else nowhere the cell knows (a [`Loose`] plate). Only the
    /// geometry decides, never which station waits for a plate or what else is running: two arms
    /// placing at two stations at once are each judged at their own. Returns the station that
    /// took the plate.
    pub fn judge_release(&mut self, arm: &str) -> Option<String> {
        let state = self.arms.get(arm)?;
        let world_from_tool = self.world_from_arm_base(arm) * state.pose;
        enum Seat<'a> {
            Station(&'a Station),
            Storage(&'a str),
        }
        let mut seats: Vec<(Seat, Relative)> = Vec::new();
        for station in &self.lab.stations {
            let (Some(handover), Some(world_from_inst)) = (station.handover.as_ref(), self.world_from_inst(&station.name)) else {
                continue;
            };
            seats.push((Seat::Station(station), Relative::of(&(world_from_inst * handover.isometry()), &world_from_tool)));
        }
        for storage in &self.lab.storage {
            let Some(world_from_frame) = self.world_from_frame(&storage.at.frame) else { continue };
            seats.push((Seat::Storage(&storage.name), Relative::of(&(world_from_frame * storage.at.isometry()), &world_from_tool)));
        }
        let axes = |r: &Relative| (Millimetres::new(r.world[0]), Millimetres::new(r.world[1]), Millimetres::new(r.world[2]));
        let nearest = |within: bool| {
            seats.iter().filter(|(_, r)| !within || r.lateral <= NEST_REACH.get()).min_by(|a, b| a.1.distance.total_cmp(&b.1.distance))
        };
        match nearest(true) {
            Some((Seat::Station(station), r)) => {
                let tolerance = station.tolerance.clone().unwrap_or(DEFAULT_TOLERANCE);
                let capture: Capture = station.capture.clone().unwrap_or(DEFAULT_CAPTURE);
                let (position_error, angle_error, height) =
                    (Millimetres::new(r.lateral), Degrees::new(r.angle), Millimetres::new(r.height));
                let within_tolerance = position_error <= tolerance.position && tolerance.angle.is_none_or(|a| angle_error <= a);
                let (error_x, error_y, error_z) = axes(r);
                let placement = Placement {
                    station: station.name.clone(),
                    arm: arm.to_string(),
                    error_x,
                    error_y,
                    error_z,
                    position_error,
                    angle_error,
                    height,
                    within_tolerance,
                    outcome: capture.judge(position_error, angle_error, height),
                };
                self.report.placements.push(placement);
                Some(station.name.clone())
            }
            Some((Seat::Storage(storage), r)) => {
                let (error_x, error_y, error_z) = axes(r);
                let stored = Stored {
                    storage: storage.to_string(),
                    arm: arm.to_string(),
                    error_x,
                    error_y,
                    error_z,
                    position_error: Millimetres::new(r.lateral),
                    angle_error: Degrees::new(r.angle),
                    height: Millimetres::new(r.height),
                };
                self.report.stored.push(stored);
                None
            }
            None => {
                let (name, distance) = match nearest(false) {
                    Some((Seat::Station(s), r)) => (Some(s.name.clone()), r.distance),
                    Some((Seat::Storage(s), r)) => (Some(s.to_string()), r.distance),
                    None => (None, 0.0),
                };
                let t = world_from_tool.translation.vector;
                let loose = Loose { arm: arm.to_string(), at: [t.x, t.y, t.z], nearest: name, distance: Millimetres::new(distance) };
                self.report.loose.push(loose);
                None
            }
        }
    }

    fn lay_out_parts(&mut self) {
        // How far above a part the executor approaches it from (its default `approach`).
        const PICK_APPROACH_MM: f64 = 50.0;
        let labels: Vec<String> =
            self.lab.bins.iter().flat_map(|b| b.entries.iter().map(|(l, _)| l.clone())).filter(|l| l != REJECT_BIN).collect();
        if labels.is_empty() {
            return;
        }
        let zones: Vec<(String, f64, f64, f64)> =
            self.lab.zones.iter().map(|z| (z.name.clone(), z.observe.x.get(), z.observe.y.get(), z.pick_z.get())).collect();
        for (zone, cx, cy, pick_z) in zones {
            // Parts lie where the arm that picks them can: an arm whose joints are modelled
            // reaches a ring, not the whole view (the zone's frame is that arm's base).
            let geometry = self
                .lab
                .zone(&zone)
                .and_then(|z| self.lab.camera(&z.camera))
                .and_then(|c| match &c.on {
                    Some(Frame::ArmTool(arm)) => self.lab.arm(arm),
                    _ => None,
                })
                .and_then(|a| a.joints().and_then(|j| j.geometry()));
            // A few millimetres inside the ring, so that a part is not lost to where its
            // detection errs.
            let reachable = |x: f64, y: f64| {
                let r = x.hypot(y).max(1e-9);
                geometry.is_none_or(|g| {
                    [0.0, PICK_APPROACH_MM].iter().all(|dz| {
                        [-3.0, 3.0].iter().all(|dr| g.inverse([x * (r + dr) / r, y * (r + dr) / r, pick_z + dz], 0.0, 0.0).is_some())
                    })
                })
            };
            let mut parts: Vec<Part> = Vec::new();
            let mut attempts = 0;
            while parts.len() < self.config.qr_items && attempts < 10_000 {
                attempts += 1;
                // Within the camera's view from the observation pose (about 400 × 225 mm, the
                // image's long side along the zone's x; a sticker's half a side inside it across).
                let x = cx + self.uniform(150.0);
                let y = cy + self.uniform(80.0);
                // Stickers are 20 mm; keep parts 10 mm apart so that each can be picked alone.
                if parts.iter().any(|p| (p.x - x).hypot(p.y - y) < 30.0) || !reachable(x, y) {
                    continue;
                }
                let mut label = labels[self.rng.random_range(0..labels.len())].clone();
                if self.config.qr_unknown > 0.0 && self.rng.random::<f64>() < self.config.qr_unknown {
                    label = format!("unknown-{}", parts.len() + 1);
                }
                let angle = Degrees::new(self.uniform(180.0));
                parts.push(Part { label, x, y, angle });
            }
            self.parts.insert(zone, parts);
        }
    }

    fn lay_out_targets(&mut self) {
        let Some(scanner) = self.lab.scanners.first() else { return };
        let Some(set) = self.lab.marker_set(&scanner.markers) else { return };
        // Targets lie among the markers, on the table, within the first arm's reach.
        let reach = self.lab.arms.first().map(|a| a.reach.get()).unwrap_or(500.0);
        let n = set.markers.len().max(1) as f64;
        let (cx, cy) = set.markers.iter().fold((0.0, 0.0), |(x, y), (_, p)| (x + p.x.get() / n, y + p.y.get() / n));
        let mut targets = Vec::new();
        let mut attempts = 0;
        while targets.len() < self.config.scanner_targets && attempts < 10_000 {
            attempts += 1;
            let p = Point3::new(cx + 200.0 + self.uniform(150.0), cy + self.uniform(250.0), 0.0);
            if p.coords.norm() < 0.8 * reach && p.coords.norm() > 150.0 {
                targets.push(p);
            }
        }
        self.taken = vec![false; targets.len()];
        self.targets = targets;
    }

    /// Records the parts left on each zone.
    pub fn finish(&mut self) -> SimReport {
        let mut left: Vec<(String, usize)> = self.parts.iter().map(|(z, p)| (z.clone(), p.len())).collect();
        left.sort();
        self.report.left_on_zones = left;
        let reached = self.step_started.load(Ordering::Relaxed);
        self.report.unfired = self
            .config
            .faults
            .iter()
            .enumerate()
            .filter(|(i, _)| !self.fired.contains(i))
            .map(|(_, fault)| {
                let ran = self.occurrences.get(&fault.kind).copied().unwrap_or(0);
                let operations = |n: usize| format!("{n} `{}` operation{}", fault.kind.operation(), if n == 1 { "" } else { "s" });
                let why = match fault.when {
                    FaultWhen::Step(s) if reached < s => format!("step {s} was never reached (the last was step {reached})"),
                    FaultWhen::Step(s) => format!("no `{}` operation ran once step {s} had started", fault.kind.operation()),
                    FaultWhen::Occurrence(n) => format!("it needed the {n}th, and the run had {}", operations(ran)),
                    FaultWhen::Probability(_) => format!("it was drawn against {} and never came up", operations(ran)),
                };
                format!("`{fault}` never fired: {why}")
            })
            .collect();
        self.report.clone()
    }
}

/// A released tool pose as seen from a seat (a station's true handover, a storage's `at`), in
/// the seat's frame.
struct Relative {
    /// Distance in the seat frame's x–y plane, mm.
    lateral: f64,
    /// Along the seat's upward normal, mm: its z axis, or the opposite when that points down in
    /// `world` (a handover is the tool's pose, and a gripper's tool axis points down).
    height: f64,
    /// Angle of the rotation between the two, deg.
    angle: f64,
    /// Straight-line distance, mm: which of several seats a release is nearest.
    distance: f64,
    /// The tool's position minus the seat's, in `world`, mm.
    world: [f64; 3],
}

impl Relative {
    fn of(world_from_seat: &Isometry3<f64>, world_from_tool: &Isometry3<f64>) -> Relative {
        let seat_from_tool = world_from_seat.inverse() * world_from_tool;
        let t = seat_from_tool.translation.vector;
        let up = if (world_from_seat.rotation * Vector3::z()).z < 0.0 { -1.0 } else { 1.0 };
        let world = world_from_tool.translation.vector - world_from_seat.translation.vector;
        Relative {
            lateral: t.x.hypot(t.y),
            height: up * t.z,
            angle: seat_from_tool.rotation.angle().to_degrees(),
            distance: t.norm(),
            world: [world.x, world.y, world.z],
        }
    }
}

/// A random displacement in the plane: normal with σ `sigma` mm in x and in y.
fn planar_normal(rng: &mut ChaCha8Rng, sigma: f64) -> Isometry3<f64> {
    let x = twin::normal(rng, sigma);
    let y = twin::normal(rng, sigma);
    Isometry3::translation(x, y, 0.0)
}

pub fn inst_from_marker(station: &Station) -> Isometry3<f64> {
    TouchLayout::inst_from_marker(station)
}

pub fn touch_layout(station: &Station) -> Option<TouchLayout> {
    TouchLayout::of_station(station)
}
