//! Readings: what each step that acts on the cell or measures it found, told to the observer as
//! it ends ([`Reading`], a recording's `/results`), and fed back to a replay ([`Feed`]).
//!
//! A replay runs a plan on simulated devices with every such step answered from a recording:
//! the n-th step of a kind on a subject (the n-th `localize` of `reader`, the n-th `scan` of
//! `table`, the n-th press of `pls.button`, the n-th pick by `mg`) takes the n-th reading the
//! recording has for the same kind and subject. Counted by subject rather than by step, the
//! readings still reach the right steps when a protocol was edited (a line added above moves
//! every step's number, not the order in which a station is localized).
//!
//! - A reading that failed fails the step the same way (a retry, a `recover`, the end of the
//!   run follow as the protocol says), and the simulated devices are not asked.
//! - A reading that was done runs the step on the simulated devices, so the simulated cell
//!   follows, then puts what the recording measured in place of what they measured. When the
//!   simulated devices fail it where the recording did not, the recording wins (the cell did
//!   it) and the feed notes it; a refusal or a mistake of labflow's own (the limiter, a type, a
//!   bound) is not a device's and stops the replay where it happens.
//! - A step the recording has no reading for runs on the simulated devices alone, and the
//!   feed notes it: the decisions after it are the simulator's.

use super::failure::ExecError;
use super::schedule::Outcome;
use super::Executor;
use crate::journal::StepResult;
use labflow_check::plan::Step;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap, VecDeque};
use std::sync::Mutex;

/// What one attempt of a step that acts or measures found: a recording's `/results` message
/// (`labflow.Reading`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Reading {
    /// When it ended, seconds of the run's clock.
    pub time: f64,
    pub step: u32,
    /// Earlier runs of the same step in this run; with `attempt`, what the journal names it by.
    pub occurrence: u64,
    pub attempt: u64,
    /// The step's kind (`localize`, `scan`, `measure`, `pick`, ...) and subject (a station,
    /// zone, scanner, arm, base, `station.action`; see the module).
    pub kind: String,
    pub subject: String,
    pub line: usize,
    /// What it measured, when it is a measuring step that was done.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub result: Option<StepResult>,
    /// The failure the run handled (a retry or `recover` followed, or it ended the run), by its
    /// kind's name, and why.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub failure: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
}

/// A step a replay ran on the simulated devices alone, or whose recorded outcome won over
/// theirs.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Noted {
    pub step: u32,
    pub line: usize,
    pub kind: String,
    pub subject: String,
    /// Why (for a step the recording has no reading for, empty).
    #[serde(skip_serializing_if = "String::is_empty")]
    pub reason: String,
}

/// What a replay's feed gave and could not give.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct FeedReport {
    /// Readings given to steps.
    pub used: usize,
    /// Readings the replay never asked for, by `kind subject`.
    pub unused: BTreeMap<String, usize>,
    /// Steps the recording had no reading for: simulated alone.
    pub unrecorded: Vec<Noted>,
    /// Steps the simulated devices failed where the recording's were done.
    pub overruled: Vec<Noted>,
}

#[derive(Debug, Default)]
struct FeedState {
    queues: HashMap<(String, String), VecDeque<Reading>>,
    report: FeedReport,
}

/// A recording's readings, each given once, in the recording's order per kind and subject.
#[derive(Debug)]
pub struct Feed {
    state: Mutex<FeedState>,
}

impl Feed {
    pub fn new(readings: impl IntoIterator<Item = Reading>) -> Feed {
        let mut state = FeedState::default();
        for reading in readings {
            state.queues.entry((reading.kind.clone(), reading.subject.clone())).or_default().push_back(reading);
        }
        Feed { state: Mutex::new(state) }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, FeedState> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The next reading of this kind and subject, if the recording has one left.
    fn next(&self, kind: &str, subject: &str) -> Option<Reading> {
        let mut state = self.lock();
        let reading = state.queues.get_mut(&(kind.to_string(), subject.to_string())).and_then(VecDeque::pop_front);
        if reading.is_some() {
            state.report.used += 1;
        }
        reading
    }

    fn note(&self, overruled: bool, noted: Noted) {
        let mut state = self.lock();
        if overruled {
            state.report.overruled.push(noted);
        } else {
            state.report.unrecorded.push(noted);
        }
    }

    /// What was given, what was left and what was missing, so far.
    pub fn report(&self) -> FeedReport {
        let state = self.lock();
        let mut report = state.report.clone();
        for ((kind, subject), left) in &state.queues {
            if !left.is_empty() {
                report.unused.insert(format!("{kind} {subject}"), left.len());
            }
        }
        report
    }
}

impl Executor<'_> {
    /// Tells the observer what a step attempt that acts or measures found, when it ended done
    /// or with a failure the run handles.
    pub(super) fn tell_reading(&self, step: &Step, occurrence: u64, attempt: u64, outcome: &Result<(), Outcome>) {
        if self.options.observer.is_none() {
            return;
        }
        let (result, failure, reason) = match outcome {
            Ok(()) => (self.result_of(step), None, None),
            Err(Outcome::Here(error)) if error.kind().recoverable() => (None, Some(error.kind().name().to_string()), Some(error.reason())),
            Err(_) => return,
        };
        let reading = Reading {
            time: self.now(),
            step: step.id,
            occurrence,
            attempt,
            kind: step.kind.name().to_string(),
            subject: self.subject(step),
            line: step.location.line,
            result,
            failure,
            reason,
        };
        self.observe(|| super::observe::RunEvent::Reading(Box::new(reading)));
    }

    /// Runs one attempt of a step that acts or measures, answered from the replay's feed.
    pub(super) async fn fed(&self, step: &Step, feed: &Feed, start: impl FnOnce()) -> Result<(), Outcome> {
        let kind = step.kind.name();
        let subject = self.subject(step);
        let noted =
            |reason: String| Noted { step: step.id, line: step.location.line, kind: kind.to_string(), subject: subject.clone(), reason };
        let reading = feed.next(kind, &subject);
        start();
        let Some(reading) = reading else {
            feed.note(false, noted(String::new()));
            return self.step_once(step).await;
        };
        if let Some(failure) = reading.failure {
            // Where it was going, as the step would have resolved it before the device failed.
            self.resolve_target(step);
            return Err(Outcome::Here(ExecError::replayed("the recording", reading.step, &failure, reading.reason.unwrap_or_default())));
        }
        match self.step_once(step).await {
            Ok(()) => {}
            Err(Outcome::Here(error)) if error.kind().recoverable() => feed.note(true, noted(error.reason())),
            Err(outcome) => return Err(outcome),
        }
        self.apply(step, reading.result).map_err(Outcome::Here)
    }
}
