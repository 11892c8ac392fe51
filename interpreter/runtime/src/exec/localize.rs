//! Localization: a rough pose from docking (`vl`), the station's marker seen by the arm's camera
//! (`cv`), or docking and then the marker (`vl + cv`), then, with `touch`, the probe's touches on the instrument and the least-squares fit of
//! the fine pose.

use super::observe::RunEvent;
use super::{touch_layout, trace};
use super::{ExecError, Executor, Localized};
use labflow_check::claims::Access;
use labflow_check::model::{Frame, Tool};
use labflow_check::plan::{Resource, Rough};
use labflow_drivers::error::DriverError;
use labflow_drivers::geometry::{self, TouchLayout, Touches};
use labflow_drivers::traits::{Arm, TouchProbe};
use labflow_drivers::units::Millimetres;
use nalgebra::Isometry3;

impl Executor<'_> {
    // --- localization ---------------------------------------------------------------------

    pub(super) async fn localize(&self, station: &str, rough: Option<Rough>, touch: bool, arm: Option<&str>) -> Result<(), ExecError> {
        let lab = self.lab();
        let model = lab.station(station).ok_or_else(|| ExecError::Type(format!("no station `{station}`")))?.clone();
        let layout = touch_layout(&model);
        let inst_from_marker = layout.as_ref().map(|l| l.marker_from_inst().inverse()).unwrap_or_else(Isometry3::identity);
        let nominal = model.at.as_ref().map(|a| a.isometry());
        let Some(rough) = rough else { return Err(ExecError::Type("touching needs a rough pose first".to_string())) };
        if rough.docks() {
            let base = lab.bases.first().ok_or_else(|| ExecError::Type("`vl` localization needs a mobile base".to_string()))?;
            let marker = model.vl_marker.ok_or_else(|| ExecError::Type(format!("station `{station}` has no VL marker")))?;
            self.devices.base(&base.name)?.dock(marker).await?;
            // Docking moves the base: what was localized from where it stood no longer holds.
            for l in self.state().localized.values_mut() {
                l.fresh = false;
            }
        }
        let (world_from_marker, seen) = if rough.sees() {
            // After docking, the camera looks where the docked base puts the station's marker.
            let arm = arm.ok_or_else(|| ExecError::Type("`cv` localization needs an arm with a camera".to_string()))?;
            let (pose, camera, reprojection) = self.see_marker(station, &model, arm, nominal.map(|n| n * inst_from_marker)).await?;
            (pose, Some((camera, reprojection)))
        } else {
            let at = nominal.ok_or_else(|| ExecError::Type(format!("station `{station}` has no nominal pose")))?;
            (at * inst_from_marker, None)
        };
        let step = self.state().last_started.unwrap_or(0);
        self.observe(|| RunEvent::RoughPose {
            time: self.now(),
            step,
            station: station.to_string(),
            source: match rough {
                Rough::Vl => "vl",
                Rough::Cv => "cv",
                Rough::VlCv => "vl+cv",
            },
            world_from_marker,
            camera: seen.as_ref().map(|(camera, _)| camera.clone()),
            reprojection_px: seen.as_ref().map(|(_, px)| *px),
        });
        let (world_from_inst, world_from_marker) = if touch {
            let arm = arm.ok_or_else(|| ExecError::Type("`touch` localization needs an arm with a probe".to_string()))?;
            let layout = layout.ok_or_else(|| ExecError::Type(format!("station `{station}` has no touch points")))?;
            let (fine, contacts) = self.touch(station, &layout, arm, &world_from_marker).await?;
            self.observe(|| RunEvent::FineFit {
                time: self.now(),
                step,
                station: station.to_string(),
                world_from_inst: fine.world_from_inst,
                world_from_marker: fine.world_from_marker,
                rms_residual_mm: fine.rms_residual,
                contacts,
            });
            (fine.world_from_inst, fine.world_from_marker)
        } else {
            (world_from_marker * inst_from_marker.inverse(), world_from_marker)
        };
        trace::touch(Access::Write, || Resource::Frames(station.to_string()));
        self.state().localized.insert(station.to_string(), Localized { world_from_inst, world_from_marker, fresh: true });
        self.observe(|| RunEvent::Localized { time: self.now(), step, station: station.to_string(), world_from_inst, world_from_marker });
        Ok(())
    }

    /// Looks at the station's marker from above with the arm's camera: the marker's pose in
    /// `world`, the camera's name and the detection's RMS reprojection error in pixels.
    async fn see_marker(
        &self,
        station: &str,
        model: &labflow_check::model::Station,
        arm: &str,
        nominal_marker: Option<Isometry3<f64>>,
    ) -> Result<(Isometry3<f64>, String, f64), ExecError> {
        let lab = self.lab();
        let marker = model.marker.as_ref().ok_or_else(|| ExecError::Type(format!("station `{station}` has no marker")))?;
        let camera = lab
            .cameras
            .iter()
            .find(|c| c.on == Some(Frame::ArmTool(arm.to_string())))
            .ok_or_else(|| ExecError::Type(format!("arm `{arm}` carries no camera")))?
            .clone();
        if let Some(nominal) = nominal_marker {
            // Camera straight above the marker, looking down.
            let mount = camera.mount.as_ref().map(|m| m.isometry()).unwrap_or_else(Isometry3::identity);
            let world_from_camera =
                labflow_check::motion::camera_view(nalgebra::Point3::from(nominal.translation.vector), self.options.view_distance);
            self.move_arm(arm, &(world_from_camera * mount.inverse()), self.arm_speed(arm)).await?;
        }
        let detections = self.devices.vision_for(&camera.name)?.detect_markers(&marker.dict, marker.size).await?;
        let seen = detections.iter().find(|d| d.id == marker.id).ok_or(DriverError::MarkerNotSeen { id: marker.id })?;
        let world_from_marker = self.world_from(&Frame::Camera(camera.name.clone()))? * seen.camera_from_marker;
        Ok((world_from_marker, camera.name, seen.reprojection_error.get()))
    }

    /// Touches the instrument at its layout's points from a rough marker pose and fits the fine
    /// pose; also says how many contacts the fit had.
    async fn touch(
        &self,
        station: &str,
        layout: &TouchLayout,
        arm: &str,
        world_from_marker: &Isometry3<f64>,
    ) -> Result<(geometry::FinePose, usize), ExecError> {
        let tip_radius = match self.lab().arm(arm).and_then(|a| a.tool.clone()) {
            Some(Tool::Probe { tip, .. }) => tip.get() / 2.0,
            _ => return Err(ExecError::Type(format!("arm `{arm}` has no touch probe"))),
        };
        let probe = self.devices.probe(arm)?;
        let base_from_world = self.world_from(&Frame::ArmBase(arm.to_string()))?.inverse();
        let approach = self.options.probe_approach.get();
        let mut touches = Touches { faces: [Vec::new(), Vec::new(), Vec::new()] };
        for target in layout.probe_targets(world_from_marker, tip_radius, approach) {
            let start = base_from_world * target.start;
            let direction = nalgebra::Unit::new_normalize(base_from_world.rotation * target.direction.into_inner());
            let contact = probe
                .guarded_move(&start, &direction, Millimetres::new(3.0 * approach), self.options.probe_speed, self.options.probe_force)
                .await?;
            let world_point = base_from_world.inverse() * contact;
            let step = self.state().last_started.unwrap_or(0);
            self.observe(|| RunEvent::Contact {
                time: self.now(),
                step,
                station: station.to_string(),
                arm: arm.to_string(),
                face: target.face,
                world_point,
            });
            if let Some(face) = touches.faces.get_mut(target.face) {
                face.push(world_point);
            }
        }
        // The probing moved the arm: its tool is where the device says now, so a pose in its
        // tool frame resolves against where it really is.
        if let Ok(now) = self.devices.arm(arm)?.current_pose().await {
            let step = {
                let mut state = self.state();
                state.tool.insert(arm.to_string(), now);
                state.last_started.unwrap_or(0)
            };
            self.observe(|| RunEvent::ToolMoved { time: self.now(), step, arm: arm.to_string(), base_from_tool: now });
        }
        let contacts = touches.faces.iter().map(Vec::len).sum();
        let fine = geometry::fine_pose_least_squares(layout, &touches, tip_radius, world_from_marker).map_err(ExecError::TouchFit)?;
        Ok((fine, contacts))
    }
}
