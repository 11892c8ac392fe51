//! What each leaf step does: variables, logs, asserts, aborts, waits, triggers, driving the base,
//! actions, and the entry to the rooms that move arms (`handling`), localize (`localize`) and look
//! (`vision`).

use super::trace::touch;
use super::{ExecError, Executor};
use labflow_check::bounds::MAX_WAIT;
use labflow_check::claims::Access;
use labflow_check::plan::{Resource, Step, StepKind};
use labflow_check::value::RtValue;
use labflow_drivers::traits::Intent;
use labflow_drivers::units::MillimetresPerSecond;

impl Executor<'_> {
    pub(super) async fn device_step(&self, step: &Step) -> Result<(), ExecError> {
        match &step.kind {
            StepKind::Let { name, value } => {
                let v = self.eval(value)?;
                touch(Access::Write, || Resource::Var(name.clone()));
                self.state().vars.insert(name.clone(), v);
                Ok(())
            }
            StepKind::Log { args } => {
                let parts = args.iter().map(|a| self.eval(a).map(|v| v.describe())).collect::<Result<Vec<_>, _>>()?;
                self.log(step.id, parts.join(" "));
                Ok(())
            }
            StepKind::Assert { condition, message } => match self.eval(condition)? {
                RtValue::Bool(true) => Ok(()),
                _ => {
                    let text = match message {
                        Some(m) => self.eval(m)?.describe(),
                        None => "the assertion failed".to_string(),
                    };
                    Err(ExecError::Mistake(format!("assertion failed: {text}")))
                }
            },
            StepKind::Wait { duration } => {
                let value = self.eval(duration)?;
                match value.in_unit::<labflow_drivers::units::Seconds>() {
                    Some(s) if s > MAX_WAIT && s.is_finite() => Err(ExecError::Bound(format!(
                        "cannot wait {} h: a single wait is at most a year",
                        labflow_check::units::format_float(s.get() / 3600.0)
                    ))),
                    Some(s) if s.get() >= 0.0 && s.is_finite() => {
                        tokio::time::sleep(std::time::Duration::from_secs_f64(s.get())).await;
                        Ok(())
                    }
                    _ => Err(ExecError::Type(format!("cannot wait {}", value.describe()))),
                }
            }
            StepKind::WaitFor { trigger } => match self.eval(trigger)? {
                RtValue::Entity { name, .. } => Ok(self.devices.trigger(&name)?.wait().await?),
                other => Err(ExecError::Type(format!("cannot wait for {}", other.describe()))),
            },
            StepKind::Goto { base, station } => {
                let station = self.station(station)?;
                let dock = self
                    .lab()
                    .station(&station)
                    .and_then(|s| s.dock.clone())
                    .ok_or_else(|| ExecError::Type(format!("station `{station}` has no dock")))?;
                // The base moves: what was localized no longer holds.
                for (station, l) in self.state().localized.iter_mut() {
                    touch(Access::Write, || Resource::Frames(station.clone()));
                    l.fresh = false;
                }
                self.devices.base(base)?.navigate(&dock).await?;
                Ok(())
            }
            StepKind::Localize { station, rough, touch, arm } => {
                let station = self.station(station)?;
                self.devices.intend(Intent::Localize { station: station.clone(), step: step.id });
                let (rough, touch) = self.options.strategy.unwrap_or((*rough, *touch));
                self.localize(&station, rough, touch, arm.as_deref()).await
            }
            StepKind::Action { station, action } => {
                let station = self.station(station)?;
                Ok(self.devices.instrument(&station)?.action(action).await?)
            }
            StepKind::Pick { from, arm, item, .. } => {
                let (target, station, text) = self.target(from)?;
                self.resolved(step.id, text, &target);
                let intent = Intent::Grip { arm: arm.clone(), item: Some(item.clone()), station, step: step.id };
                self.handle(arm, &target, intent).await
            }
            StepKind::Place { at, arm, item } => {
                let (target, station, text) = self.target(at)?;
                self.resolved(step.id, text, &target);
                let intent = Intent::Release { arm: arm.clone(), item: Some(item.clone()), station, step: step.id };
                self.handle(arm, &target, intent).await
            }
            StepKind::Grip { arm, item } => {
                let gripper = self.devices.gripper(arm)?;
                self.devices.intend(Intent::Grip { arm: arm.clone(), item: item.clone(), station: None, step: step.id });
                Ok(gripper.grip().await?)
            }
            StepKind::Release { arm, item } => {
                let gripper = self.devices.gripper(arm)?;
                self.devices.intend(Intent::Release { arm: arm.clone(), item: item.clone(), station: None, step: step.id });
                Ok(gripper.release().await?)
            }
            StepKind::Move { arm, to, speed } => {
                let target = self.move_target(to)?;
                let speed = match speed {
                    Some(s) => {
                        let value = self.eval(s)?;
                        value
                            .in_unit::<MillimetresPerSecond>()
                            .ok_or_else(|| ExecError::Type(format!("a speed is a speed, not {}", value.describe())))?
                    }
                    None => self.arm_speed(arm),
                };
                self.resolved(step.id, String::new(), &target);
                self.move_arm(arm, &target, speed).await
            }
            StepKind::Scan { into, zone, camera } => {
                let detections = self.scan(zone, camera).await?;
                touch(Access::Write, || Resource::Zone(zone.clone()));
                if let Some(into) = into {
                    touch(Access::Write, || Resource::Var(into.clone()));
                }
                let mut state = self.state();
                state.zone_empty.insert(zone.clone(), detections.is_empty());
                if let Some(into) = into {
                    state.vars.insert(into.clone(), RtValue::List(detections));
                }
                Ok(())
            }
            StepKind::Measure { into, source, frames, reject } => {
                let pose = self.measure(source, frames, reject.as_ref()).await?;
                if let Some(into) = into {
                    touch(Access::Write, || Resource::Var(into.clone()));
                    self.state().vars.insert(into.clone(), pose);
                }
                Ok(())
            }
            StepKind::Abort { message } => {
                let reason = self.eval(message)?.describe();
                self.log(step.id, format!("aborted: {reason} (line {})", step.location.line));
                Err(ExecError::Aborted(reason))
            }
            StepKind::Repeat { .. }
            | StepKind::RepeatUntil { .. }
            | StepKind::ForEach { .. }
            | StepKind::ForRange { .. }
            | StepKind::If { .. } => Ok(()),
        }
    }
}
