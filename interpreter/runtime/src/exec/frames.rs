//! Frames at run time: where a frame is in `world` now (localization results, the arms' tool
//! poses as last known, mounts, cameras, landmarks), and pick or place targets as poses in `world`.

use super::trace::touch;
use super::{ExecError, Executor, FrameFailure};
use labflow_check::claims::Access;
use labflow_check::model::Frame;
use labflow_check::plan::{Expr, Resource};
use labflow_check::value::{FramedPose, RtValue};
use nalgebra::Isometry3;

impl Executor<'_> {
    // --- frames ----------------------------------------------------------------------------

    pub(super) fn station(&self, expr: &Expr) -> Result<String, ExecError> {
        match self.eval(expr)? {
            RtValue::Entity { name, .. } => Ok(name),
            other => Err(ExecError::Type(format!("expected a station, found {}", other.describe()))),
        }
    }

    /// Where a frame is in `world` now.
    pub(super) fn world_from(&self, frame: &Frame) -> Result<Isometry3<f64>, ExecError> {
        self.world_from_depth(frame, 0)
    }

    fn world_from_depth(&self, frame: &Frame, depth: usize) -> Result<Isometry3<f64>, ExecError> {
        if depth > 8 {
            return Err(ExecError::Mistake(format!("the frames leading to `{frame}` form a loop")));
        }
        let lab = self.lab();
        match frame {
            Frame::World => Ok(Isometry3::identity()),
            Frame::ArmBase(arm) => match lab.arm(arm).and_then(|a| a.mount.as_ref()) {
                Some(mount) => {
                    // A base carrying the arm takes its base frame along.
                    if let Some(base) = lab.base_of(arm) {
                        touch(Access::Read, || Resource::Base(base.name.clone()));
                    }
                    Ok(self.world_from_depth(&mount.frame, depth + 1)? * mount.isometry())
                }
                None => {
                    Err(ExecError::Frame(FrameFailure::Unknown, format!("arm `{arm}` has no mount, so `{frame}` is not linked to `world`")))
                }
            },
            Frame::ArmTool(arm) => {
                touch(Access::Read, || Resource::Arm(arm.clone()));
                let tool = self.state().tool.get(arm).copied();
                let tool = match tool {
                    Some(t) => t,
                    None => return Err(ExecError::Frame(FrameFailure::Unknown, format!("where `{arm}`'s tool is is not known yet"))),
                };
                Ok(self.world_from_depth(&Frame::ArmBase(arm.clone()), depth + 1)? * tool)
            }
            Frame::Camera(camera) => {
                touch(Access::Read, || Resource::Camera(camera.clone()));
                let model = lab.camera(camera).ok_or_else(|| ExecError::Type(format!("no camera `{camera}`")))?;
                let on = model.on.as_ref().ok_or_else(|| {
                    ExecError::Frame(FrameFailure::Unknown, format!("camera `{camera}` is hand-held; its frame is not linked to `world`"))
                })?;
                let mount = model.mount.as_ref().map(|m| m.isometry()).unwrap_or_else(Isometry3::identity);
                Ok(self.world_from_depth(on, depth + 1)? * mount)
            }
            Frame::Inst(station) | Frame::Marker(station) => {
                touch(Access::Read, || Resource::Frames(station.clone()));
                let localized = self.state().localized.get(station).cloned();
                match localized {
                    Some(l) if l.fresh => Ok(if matches!(frame, Frame::Inst(_)) { l.world_from_inst } else { l.world_from_marker }),
                    Some(_) => Err(ExecError::Frame(
                        FrameFailure::Stale,
                        format!("`{frame}` is stale: the base moved after `{station}` was localized"),
                    )),
                    None => Err(ExecError::Frame(FrameFailure::Unknown, format!("`{frame}` is not known: `{station}` was not localized"))),
                }
            }
            Frame::Landmark(set, id) => {
                let pose = lab.marker_set(set).and_then(|s| s.markers.iter().find(|(i, _)| i == id)).map(|(_, p)| p.clone());
                match pose {
                    Some(p) => Ok(self.world_from_depth(&p.frame, depth + 1)? * p.isometry()),
                    None => Err(ExecError::Type(format!("no marker {id} in `{set}`"))),
                }
            }
        }
    }

    /// A move's target as a pose in `world`.
    pub(super) fn move_target(&self, to: &Expr) -> Result<Isometry3<f64>, ExecError> {
        match self.eval(to)? {
            RtValue::Pose(FramedPose { pose, frame: Some(frame) }) => Ok(self.world_from(&frame)? * pose),
            other => Err(ExecError::Type(format!("cannot move to {}", other.describe()))),
        }
    }

    /// A pick or place target as a pose in `world`, the station whose instrument it is at (a
    /// station, for its handover, or a pose in a station's `inst` frame), and what it is in words
    /// (the station or storage, the QR code, the frame of the pose).
    pub(super) fn target(&self, expr: &Expr) -> Result<(Isometry3<f64>, Option<String>, String), ExecError> {
        match self.eval(expr)? {
            RtValue::Pose(FramedPose { pose, frame: Some(frame) }) => {
                let station = match &frame {
                    Frame::Inst(s) => Some(s.clone()),
                    _ => None,
                };
                Ok((self.world_from(&frame)? * pose, station, format!("a pose in {frame}")))
            }
            RtValue::Detection { pose, frame, label } => Ok((self.world_from(&frame)? * pose, None, format!("QR \"{label}\""))),
            RtValue::Entity { name, .. } => {
                if let Some(storage) = self.lab().storage(&name) {
                    return Ok((self.world_from(&storage.at.frame)? * storage.at.isometry(), None, name));
                }
                let handover = self
                    .lab()
                    .station(&name)
                    .and_then(|s| s.handover.clone())
                    .ok_or_else(|| ExecError::Type(format!("`{name}` has no pose to go to")))?;
                Ok((self.world_from(&Frame::Inst(name.clone()))? * handover.isometry(), Some(name.clone()), name))
            }
            other => Err(ExecError::Type(format!("cannot go to {}", other.describe()))),
        }
    }
}
