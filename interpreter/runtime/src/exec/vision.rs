//! Vision: `scan qr` (the zone's camera, one sticker one object, pixels to the table by the zone's
//! homography) and `measure` (a scanner's pose averaged over frames, with outlier rejection).

use super::{ExecError, Executor};
use labflow_check::bounds::MAX_FRAMES;
use labflow_check::model::{Frame, Fuse};
use labflow_check::plan::Expr;
use labflow_check::value::{FramedPose, RtValue};
use labflow_drivers::error::DriverError;
use labflow_drivers::geometry;
use nalgebra::{Isometry3, Point2, Translation3};
use std::collections::BTreeSet;

impl Executor<'_> {
    // --- vision -------------------------------------------------------------------------------

    pub(super) async fn scan(&self, zone_name: &str, camera: &str) -> Result<Vec<RtValue>, ExecError> {
        let lab = self.lab();
        let zone = lab.zone(zone_name).ok_or_else(|| ExecError::Type(format!("no zone `{zone_name}`")))?.clone();
        if let Some(Frame::ArmTool(arm)) = lab.camera(camera).and_then(|c| c.on.clone()) {
            let observe = self.world_from(&zone.observe.frame)? * zone.observe.isometry();
            self.move_arm(&arm, &observe, self.arm_speed(&arm)).await?;
        }
        let homography =
            *self.devices.homographies.get(zone_name).ok_or_else(|| ExecError::NoHomography { zone: zone_name.to_string() })?;
        let detections = self.devices.vision_for(camera)?.detect_qr().await?;
        // One sticker is one object: detections in the same grid cell are the same part.
        let mut cells = BTreeSet::new();
        let mut out = Vec::new();
        for d in detections {
            let grid = zone.grid.get();
            let cell = ((d.centroid.x / grid).floor() as i64, (d.centroid.y / grid).floor() as i64);
            if !cells.insert(cell) {
                continue;
            }
            let surface = apply_homography(&homography, &d.centroid).ok_or(ExecError::HomographyAtInfinity)?;
            let pose = Isometry3::from_parts(Translation3::new(surface.x, surface.y, zone.pick_z.get()), zone.observe.isometry().rotation);
            out.push(RtValue::Detection { label: d.text, pose, frame: zone.frame.clone() });
        }
        Ok(out)
    }

    /// Averages the scanner's pose over frames, with outlier rejection.
    pub(super) async fn measure(&self, source: &Expr, frames: &Expr, reject: Option<&Expr>) -> Result<RtValue, ExecError> {
        let Expr::Member { base, .. } = source else { return Err(ExecError::Type("`measure` reads a scanner's pose".to_string())) };
        let scanner = match self.eval(base)? {
            RtValue::Entity { name, .. } => {
                self.lab().scanner(&name).cloned().ok_or_else(|| ExecError::Type(format!("no scanner `{name}`")))?
            }
            other => return Err(ExecError::Type(format!("`measure` reads a scanner's pose, not {}", other.describe()))),
        };
        let n = match self.eval(frames)? {
            RtValue::Count(n) if n > MAX_FRAMES => {
                return Err(ExecError::Bound(format!(
                    "`measure` takes at most {} frames, not {n}",
                    labflow_check::units::format_count(MAX_FRAMES)
                )));
            }
            RtValue::Count(n) if n > 0 => n,
            RtValue::Count(_) => return Err(ExecError::Bound("`measure` needs at least one frame".to_string())),
            other => return Err(ExecError::Type(format!("a number of frames is a positive count, not {}", other.describe()))),
        };
        let k = match reject.map(|r| self.eval(r)).transpose()? {
            Some(RtValue::Filter(k)) => Some(k),
            Some(other) => return Err(ExecError::Type(format!("an outlier filter is `iqr(k)`, not {}", other.describe()))),
            None => None,
        };
        let set = self.lab().marker_set(&scanner.markers).cloned().ok_or_else(|| ExecError::NoMarkers { set: scanner.markers.clone() })?;
        let vision = self.devices.vision_for(&scanner.camera)?;
        let camera_from_tip = scanner.tip.as_ref().map(|t| t.isometry()).unwrap_or_else(Isometry3::identity);
        let mut samples = Vec::new();
        for _ in 0..n {
            let detections = vision.detect_markers(&set.dict, set.size).await?;
            let mut known: Vec<_> =
                detections.iter().filter_map(|d| set.markers.iter().find(|(id, _)| *id == d.id).map(|(_, p)| (d, p))).collect();
            // The closest marker the set knows gives the best pose; fusing, every one gives one.
            known.sort_by(|a, b| {
                a.0.camera_from_marker.translation.vector.norm().total_cmp(&b.0.camera_from_marker.translation.vector.norm())
            });
            let used = match scanner.fuse {
                Fuse::Nearest => known.len().min(1),
                Fuse::All => known.len(),
            };
            for (detection, marker_pose) in &known[..used] {
                let world_from_marker = self.world_from(&marker_pose.frame)? * marker_pose.isometry();
                samples.push(world_from_marker * detection.camera_from_marker.inverse() * camera_from_tip);
            }
            tokio::time::sleep(std::time::Duration::from_secs_f64(1.0 / self.options.frame_rate)).await;
        }
        if samples.len() * 2 < n as usize {
            return Err(ExecError::Driver(DriverError::NoMarkerSeen));
        }
        let pose = match k {
            Some(k) => geometry::filtered_mean(&samples, k).map(|f| f.pose),
            None => geometry::average_poses(&samples),
        }
        .ok_or(DriverError::NoMarkerSeen)?;
        let frame = set.markers.first().map(|(_, p)| p.frame.clone()).unwrap_or(Frame::World);
        let world_from_frame = self.world_from(&frame)?;
        Ok(RtValue::Pose(FramedPose { pose: world_from_frame.inverse() * pose, frame: Some(frame) }))
    }
}

fn apply_homography(h: &nalgebra::Matrix3<f64>, pixel: &Point2<f64>) -> Option<Point2<f64>> {
    let v = h * nalgebra::Vector3::new(pixel.x, pixel.y, 1.0);
    if v.z.abs() < 1e-12 {
        return None;
    }
    Some(Point2::new(v.x / v.z, v.y / v.z))
}
