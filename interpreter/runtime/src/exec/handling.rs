//! Handling: moving an arm's tool to a pose in `world` (levelled for a 4-axis arm, the reach it
//! used kept), and picking and placing (approach from above, grip or release, retreat).

use super::observe::{Handling, RunEvent};
use super::trace::touch;
use super::{ExecError, Executor};
use labflow_check::claims::Access;
use labflow_check::model::{Frame, Gripper, Lab};
use labflow_check::plan::Resource;
use labflow_drivers::limiter;
use labflow_drivers::traits::{Arm, Intent};
use labflow_drivers::units::MillimetresPerSecond;
use nalgebra::{Isometry3, Translation3, Vector3};

impl Executor<'_> {
    pub(super) fn arm_speed(&self, arm: &str) -> MillimetresPerSecond {
        self.devices.arm(arm).map(|a| a.limits().max_speed).unwrap_or(labflow_drivers::limiter::DEFAULT_MAX_SPEED)
    }

    /// Moves an arm's tool flange to a pose given in `world`.
    pub(super) async fn move_arm(&self, arm: &str, world_target: &Isometry3<f64>, speed: MillimetresPerSecond) -> Result<(), ExecError> {
        let mut target = self.world_from(&Frame::ArmBase(arm.to_string()))?.inverse() * world_target;
        let device = self.devices.arm(arm)?;
        // A 4-axis arm keeps its tool level. A target tilted a little by what was measured (a
        // localized station is never exactly level) is levelled; one tilted by more is sent as
        // it is, and the limiter refuses it.
        if device.limits().level_tool && limiter::tilt(&target) <= limiter::LEVELLED_TILT {
            target = limiter::level(&target);
        }
        let share = target.translation.vector.norm() / device.limits().reach.get().max(1e-9);
        device.move_to(&target, speed).await?;
        let now = device.current_pose().await.unwrap_or(target);
        touch(Access::Write, || Resource::Arm(arm.to_string()));
        let step = {
            let mut state = self.state();
            state.tool.insert(arm.to_string(), now);
            let used = state.reach_used.entry(arm.to_string()).or_insert(0.0);
            *used = used.max(share);
            state.last_started.unwrap_or(0)
        };
        self.observe(|| RunEvent::ToolMoved { time: self.now(), step, arm: arm.to_string(), base_from_tool: now });
        Ok(())
    }

    /// Pick or place: approach from above, go to the target, grip or release, retreat. The intent
    /// (a grip or a release) says which, and goes to the monitor just before the gripper acts.
    /// The observer is told of it when it ends ([`RunEvent::Handled`]), done or failed.
    pub(super) async fn handle(&self, arm: &str, target: &Isometry3<f64>, intent: Intent) -> Result<(), ExecError> {
        let start = self.now();
        let (kind, item, station, step) = match &intent {
            Intent::Grip { item, station, step, .. } => ("pick", item.clone(), station.clone(), *step),
            Intent::Release { item, station, step, .. } => ("place", item.clone(), station.clone(), *step),
            _ => ("handle", None, None, 0),
        };
        let result = self.pick_or_place(arm, target, intent).await;
        self.observe(|| {
            let t = target.translation.vector;
            let yaw = labflow_check::value::rpy_degrees(&target.rotation)[2];
            RunEvent::Handled(Box::new(Handling {
                start,
                end: self.now(),
                step,
                kind,
                arm: arm.to_string(),
                item,
                station,
                target: [t.x, t.y, t.z, yaw],
                failure: result.as_ref().err().map(|e| (e.kind().name().to_string(), e.reason())),
                truth: None,
            }))
        });
        result
    }

    async fn pick_or_place(&self, arm: &str, target: &Isometry3<f64>, intent: Intent) -> Result<(), ExecError> {
        let pick = matches!(intent, Intent::Grip { .. });
        let gripper = self.devices.gripper(arm)?;
        let speed = self.arm_speed(arm);
        let above = Isometry3::from_parts(
            Translation3::from(target.translation.vector + Vector3::new(0.0, 0.0, self.options.approach.get())),
            target.rotation,
        );
        self.move_arm(arm, &above, speed).await?;
        self.move_arm(arm, target, speed / 2.0).await?;
        self.devices.intend(intent);
        if pick {
            gripper.grip().await?;
        } else {
            gripper.release().await?;
        }
        self.move_arm(arm, &above, speed).await
    }
}

/// Whether an arm's gripper is a vacuum cup.
pub fn is_vacuum(lab: &Lab, arm: &str) -> bool {
    matches!(lab.arm(arm).and_then(|a| a.gripper.as_ref()), Some(Gripper::Vacuum { .. }))
}
