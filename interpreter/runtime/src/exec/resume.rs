//! The journal in the executor: each step that acts on the cell or measures it writes an intent
//! before it and its end after it ([`crate::journal`]); on a resume, the same steps look up how
//! they ended before.
//!
//! - Done before: not sent again. What it measured (a localization, a scan, a measurement) is
//!   taken from the journal and what it changed in the run's state (a base's move makes the
//!   stations' frames stale) is applied, so the run takes the decisions it took then.
//! - Failed before: the failure is handled as it was (the retry, the `recover` block).
//! - In doubt (begun, never ended): settled against the devices before anything moves. A pick
//!   or grip is done when the gripper holds something, a place or release when it holds nothing;
//!   an instrument's action cannot be asked of the instrument, so a person is asked; a motion, a
//!   localization, a scan, a measurement or a wait is run again, which is safe (it changes
//!   nothing the run keeps track of that doing it twice would undo). What was found is logged.
//! - A dry-run's simulated cell died with its process: steps done are simulated again, without
//!   journaling them, which brings the simulated cell to where it was (the simulator is
//!   deterministic); a step in doubt had not happened in it, and runs. On a cell
//!   (`ExecOptions::real_devices` names the real devices), the simulated world that follows the
//!   real devices (and drives the simulated ones: a simulated scanner's person points at the next
//!   object not yet picked) died too: a step done that used devices is simulated again with the
//!   real ones replaying ([`labflow_drivers::traits::Replay`]: they send nothing, and the world
//!   follows the command), and what it measured is still the journal's. A real device is never
//!   sent a step done again.
//!
//! A step run is named by its id and its occurrence (how many times the step ran before in this
//! run: once per iteration of a loop around it), which are the same on a resume because the
//! decisions are.

use super::failure::ExecError;
use super::schedule::Outcome;
use super::{Executor, Localized};
use crate::journal::{Journal, Past, Record, StepResult};
use labflow_check::plan::{Resource, StationRef, Step, StepKind};
use labflow_check::value::RtValue;
use std::sync::Arc;

/// Asks a person whether a step in doubt finished: `Some(true)` it did, `Some(false)` it did not
/// (run it again), `None` nobody can say (the resume stops there).
#[derive(Clone)]
pub struct Ask(pub Arc<AskFn>);

/// The question in words, to the answer.
pub type AskFn = dyn Fn(&str) -> Option<bool> + Send + Sync;

impl std::fmt::Debug for Ask {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Ask(..)")
    }
}

/// Whether a step is journaled: it acts on the cell, waits, or measures it. The rest (a `let`,
/// a log line, an assertion, an `abort`, a loop or branch around steps) is computed again on a
/// resume.
pub fn journaled(kind: &StepKind) -> bool {
    match kind {
        StepKind::Wait { .. }
        | StepKind::WaitFor { .. }
        | StepKind::Goto { .. }
        | StepKind::Localize { .. }
        | StepKind::Action { .. }
        | StepKind::Pick { .. }
        | StepKind::Place { .. }
        | StepKind::Grip { .. }
        | StepKind::Release { .. }
        | StepKind::Move { .. }
        | StepKind::Scan { .. }
        | StepKind::Measure { .. } => true,
        StepKind::Let { .. }
        | StepKind::Log { .. }
        | StepKind::Assert { .. }
        | StepKind::Repeat { .. }
        | StepKind::RepeatUntil { .. }
        | StepKind::ForEach { .. }
        | StepKind::ForRange { .. }
        | StepKind::Abort { .. }
        | StepKind::If { .. } => false,
    }
}

/// What settling a step in doubt found.
enum Settled {
    Done(String),
    Again(String),
}

impl Executor<'_> {
    /// Runs one attempt of a step through the journal, when the run keeps one. The flag says the
    /// attempt was taken from the journal rather than run (nothing was sent to a device).
    pub(super) async fn journaled(&self, step: &Step, occurrence: u64, attempt: u64, start: impl FnOnce()) -> (Result<(), Outcome>, bool) {
        if !journaled(&step.kind) {
            start();
            return (self.step_once(step).await, false);
        }
        if let Some(feed) = self.options.feed.clone() {
            let outcome = self.fed(step, &feed, start).await;
            self.tell_reading(step, occurrence, attempt, &outcome);
            return (outcome, false);
        }
        let Some(journal) = self.options.journal.clone() else {
            start();
            let outcome = self.step_once(step).await;
            self.tell_reading(step, occurrence, attempt, &outcome);
            return (outcome, false);
        };
        let again = self.simulate_again(step, &journal);
        match journal.past(step.id, occurrence, attempt) {
            Past::Done(result) if again => {
                start();
                if let Err(outcome) = self.simulate(step).await {
                    self.log(
                        step.id,
                        format!("resuming: simulated again, step {} did not end as it did before ({})", step.id, outcome.reason()),
                    );
                }
                // What it measured is the journal's, as on a real cell (in a dry-run, the same).
                if !journal.resimulate() {
                    if let Err(error) = self.apply(step, result) {
                        return (Err(Outcome::Here(error)), false);
                    }
                }
                self.tell_reading(step, occurrence, attempt, &Ok(()));
                return (Ok(()), false);
            }
            Past::Done(result) => return (self.apply(step, result).map_err(Outcome::Here), true),
            Past::Failed { failure, reason } => {
                let error = ExecError::replayed("the journal", step.id, &failure, reason);
                if again {
                    start();
                    let _ = self.simulate(step).await;
                    let outcome = Err(Outcome::Here(error));
                    self.tell_reading(step, occurrence, attempt, &outcome);
                    return (outcome, false);
                }
                return (Err(Outcome::Here(error)), true);
            }
            // A step on simulated devices only had not happened in them: it runs.
            Past::InDoubt if !again => match self.settle(step).await {
                Ok(Settled::Done(found)) => {
                    self.log(
                        step.id,
                        format!("resuming: step {} ({}, line {}) was in doubt: {found}", step.id, step.kind.name(), step.location.line),
                    );
                    let outcome = self.apply(step, None).map_err(Outcome::Here);
                    if outcome.is_ok() {
                        let done = Record::Done { step: step.id, occurrence, attempt, time: self.now(), result: None };
                        if let Err(e) = journal.append(&done) {
                            return (Err(Outcome::Here(ExecError::Journal(e))), false);
                        }
                    }
                    return (outcome, true);
                }
                Ok(Settled::Again(found)) => {
                    self.log(
                        step.id,
                        format!("resuming: step {} ({}, line {}) was in doubt: {found}", step.id, step.kind.name(), step.location.line),
                    );
                }
                Err(error) => return (Err(Outcome::Here(error)), false),
            },
            Past::InDoubt | Past::New => {}
        }
        let intent = Record::Intent {
            step: step.id,
            occurrence,
            attempt,
            kind: step.kind.name().to_string(),
            line: step.location.line,
            time: self.now(),
        };
        if let Err(e) = journal.append(&intent) {
            return (Err(Outcome::Here(ExecError::Journal(e))), false);
        }
        start();
        let outcome = self.step_once(step).await;
        self.tell_reading(step, occurrence, attempt, &outcome);
        let end = match &outcome {
            Ok(()) => Some(Record::Done { step: step.id, occurrence, attempt, time: self.now(), result: self.result_of(step) }),
            Err(Outcome::Here(error)) if error.kind().recoverable() => Some(Record::Failed {
                step: step.id,
                occurrence,
                attempt,
                time: self.now(),
                failure: error.kind().name().to_string(),
                reason: error.reason(),
            }),
            // A refusal, a fault, a cancellation: the step stays in doubt, to be settled on a resume.
            Err(_) => None,
        };
        if let Some(end) = end {
            if let Err(e) = journal.append(&end) {
                return (Err(Outcome::Here(ExecError::Journal(e))), false);
            }
        }
        (outcome, false)
    }

    /// What a step that just ended measured, for the journal.
    pub(super) fn result_of(&self, step: &Step) -> Option<StepResult> {
        match &step.kind {
            StepKind::Localize { station, .. } => {
                let name = self.station(station).ok()?;
                let state = self.state();
                let l = state.localized.get(&name)?;
                Some(StepResult::Localized { station: name, world_from_inst: l.world_from_inst, world_from_marker: l.world_from_marker })
            }
            StepKind::Scan { zone, into, .. } => {
                let state = self.state();
                let empty = *state.zone_empty.get(zone)?;
                let detections = into.as_ref().and_then(|v| match state.vars.get(v) {
                    Some(RtValue::List(items)) => Some(items.clone()),
                    _ => None,
                });
                Some(StepResult::Scanned { zone: zone.clone(), empty, detections })
            }
            StepKind::Measure { into: Some(var), .. } => Some(StepResult::Measured { value: self.state().vars.get(var)?.clone() }),
            StepKind::Measure { into: None, .. }
            | StepKind::Wait { .. }
            | StepKind::WaitFor { .. }
            | StepKind::Goto { .. }
            | StepKind::Action { .. }
            | StepKind::Pick { .. }
            | StepKind::Place { .. }
            | StepKind::Grip { .. }
            | StepKind::Release { .. }
            | StepKind::Move { .. }
            | StepKind::Let { .. }
            | StepKind::Log { .. }
            | StepKind::Assert { .. }
            | StepKind::Repeat { .. }
            | StepKind::RepeatUntil { .. }
            | StepKind::ForEach { .. }
            | StepKind::ForRange { .. }
            | StepKind::Abort { .. }
            | StepKind::If { .. } => None,
        }
    }

    /// What a step done before changed in the run's state, applied without running it.
    pub(super) fn apply(&self, step: &Step, result: Option<StepResult>) -> Result<(), ExecError> {
        let missing =
            || ExecError::InDoubt(format!("the journal does not say what step {} (line {}) measured", step.id, step.location.line));
        // Only the steps that change the run's state have an arm; every other is a no-op here.
        match (&step.kind, result) {
            (StepKind::Goto { .. }, _) => {
                for l in self.state().localized.values_mut() {
                    l.fresh = false;
                }
            }
            (StepKind::Localize { .. }, Some(StepResult::Localized { station, world_from_inst, world_from_marker })) => {
                self.state().localized.insert(station, Localized { world_from_inst, world_from_marker, fresh: true });
            }
            (StepKind::Scan { into, .. }, Some(StepResult::Scanned { zone, empty, detections })) => {
                let mut state = self.state();
                state.zone_empty.insert(zone, empty);
                if let Some(var) = into {
                    state.vars.insert(var.clone(), RtValue::List(detections.ok_or_else(missing)?));
                }
            }
            (StepKind::Measure { into: Some(var), .. }, Some(StepResult::Measured { value })) => {
                self.state().vars.insert(var.clone(), value);
            }
            (StepKind::Localize { .. } | StepKind::Scan { .. } | StepKind::Measure { into: Some(_), .. }, _) => return Err(missing()),
            _ => {}
        }
        Ok(())
    }

    /// Whether a step done before is simulated again rather than only taken from the journal: in
    /// a dry-run, every one; on a cell, one that uses devices, with its real devices replaying
    /// (sending nothing) so that the simulated world follows what they did.
    fn simulate_again(&self, step: &Step, journal: &Journal) -> bool {
        if journal.resimulate() {
            return true;
        }
        let Some(real) = &self.options.real_devices else { return false };
        if let StepKind::WaitFor { trigger } = &step.kind {
            // A simulated button or scanner is pressed again (the simulated person moves on); a
            // real one is not waited for twice.
            return match self.eval(trigger) {
                Ok(RtValue::Entity { name, .. }) => !real.contains(&name),
                _ => false,
            };
        }
        !self.devices_of(step).is_empty()
    }

    /// The devices a step uses, by name.
    fn devices_of(&self, step: &Step) -> Vec<String> {
        step.resources
            .iter()
            .filter_map(|r| match r {
                Resource::Arm(a) | Resource::Base(a) | Resource::Camera(a) | Resource::Scanner(a) => Some(a.clone()),
                Resource::Station(StationRef::Name(s)) => Some(s.clone()),
                Resource::Station(StationRef::Var(_)) => self.station_of(step),
                Resource::Frames(_) | Resource::Zone(_) | Resource::Var(_) => None,
            })
            .collect()
    }

    /// Runs a step done before again, on a cell with its real devices replaying.
    async fn simulate(&self, step: &Step) -> Result<(), Outcome> {
        let devices = match (&self.devices.replay, self.options.real_devices.is_some()) {
            (Some(replay), true) => Some((replay.clone(), self.devices_of(step))),
            _ => None,
        };
        if let Some((replay, devices)) = &devices {
            devices.iter().for_each(|d| replay.replaying(d, true));
        }
        let outcome = self.step_once(step).await;
        if let Some((replay, devices)) = &devices {
            devices.iter().for_each(|d| replay.replaying(d, false));
        }
        outcome
    }

    /// The station a step names through a variable, resolved.
    fn station_of(&self, step: &Step) -> Option<String> {
        if let StepKind::Localize { station, .. } | StepKind::Action { station, .. } | StepKind::Goto { station, .. } = &step.kind {
            self.station(station).ok()
        } else {
            None
        }
    }

    async fn holds(&self, arm: &str) -> Result<bool, ExecError> {
        Ok(self.devices.gripper(arm)?.holding().await?)
    }

    /// Finds out whether a step in doubt happened, from the devices, or from a person.
    async fn settle(&self, step: &Step) -> Result<Settled, ExecError> {
        Ok(match &step.kind {
            StepKind::Pick { arm, .. } | StepKind::Grip { arm, .. } => {
                if self.holds(arm).await? {
                    Settled::Done(format!("the gripper of `{arm}` holds something, so it is taken as done"))
                } else {
                    Settled::Again(format!("the gripper of `{arm}` holds nothing, so it runs again"))
                }
            }
            StepKind::Place { arm, .. } | StepKind::Release { arm, .. } => {
                if self.holds(arm).await? {
                    Settled::Again(format!("the gripper of `{arm}` still holds it, so it runs again"))
                } else {
                    Settled::Done(format!("the gripper of `{arm}` holds nothing, so it is taken as done"))
                }
            }
            StepKind::Action { station, action } => {
                let station = self.station(station)?;
                let question = format!(
                    "step {} ({station}.{action}, line {}) began before the run stopped, and the instrument cannot say whether it finished. Did it finish?",
                    step.id, step.location.line
                );
                match self.options.ask.as_ref().and_then(|ask| (ask.0)(&question)) {
                    Some(true) => Settled::Done(format!("{station}.{action} finished, as a person said")),
                    Some(false) => Settled::Again(format!("{station}.{action} did not finish, as a person said, so it runs again")),
                    None => {
                        return Err(ExecError::InDoubt(format!(
                            "{station}.{action} (step {}, line {}) began before the run stopped and nobody said whether it finished: look at the instrument, then resume with `--in-doubt done` or `--in-doubt again`",
                            step.id, step.location.line
                        )))
                    }
                }
            }
            StepKind::Move { arm, .. } => Settled::Again(format!("`{arm}` moves to its target again, from where it stopped")),
            StepKind::Goto { base, .. } => Settled::Again(format!("`{base}` drives to its dock again")),
            StepKind::Localize { .. } | StepKind::Scan { .. } | StepKind::Measure { .. } => {
                Settled::Again("it measures again: what it measured before was not kept".to_string())
            }
            StepKind::Wait { .. } | StepKind::WaitFor { .. } => Settled::Again("the wait begins again, whole".to_string()),
            StepKind::Let { .. }
            | StepKind::Log { .. }
            | StepKind::Assert { .. }
            | StepKind::Repeat { .. }
            | StepKind::RepeatUntil { .. }
            | StepKind::ForEach { .. }
            | StepKind::ForRange { .. }
            | StepKind::Abort { .. }
            | StepKind::If { .. } => Settled::Again("it runs again".to_string()),
        })
    }
}
