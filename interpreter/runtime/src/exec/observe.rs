//! What a run tells an observer as it goes: each step attempt's start and end, each log line,
//! each localization (its rough pose, every touch contact, the fine fit), and where each arm's
//! tool is after each motion. A recorder (an MCAP file, a journal, a live view) is an observer.
//!
//! Times are the run's clock, seconds from its start: virtual time in a dry-run, the wall clock
//! on a real cell. An observer is called on the executor's task, between the step's work and
//! the next, and must return at once: it records, and never changes what the run does.

use nalgebra::{Isometry3, Point3};
use serde::Serialize;

/// How a step attempt ended.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "outcome", rename_all = "kebab-case")]
pub enum StepOutcome {
    Done,
    /// Its failure's kind (`FailureKind`'s name) and why; a retry or `recover` may follow.
    Failed {
        failure: String,
        reason: String,
    },
    /// A compound step (a loop, a block) whose body failed where the body's step said.
    BodyFailed,
}

/// One thing the run did.
#[derive(Clone, Debug, PartialEq)]
pub enum RunEvent {
    /// A step attempt began (`attempt` 0 the first, 1 the first retry, ...).
    StepStarted {
        time: f64,
        step: u32,
        attempt: u64,
        kind: &'static str,
        line: usize,
    },
    StepEnded {
        time: f64,
        step: u32,
        attempt: u64,
        outcome: StepOutcome,
    },
    Log {
        time: f64,
        step: u32,
        text: String,
    },
    /// A station was localized: where its instrument frame and its marker are in `world`.
    Localized {
        time: f64,
        step: u32,
        station: String,
        world_from_inst: Isometry3<f64>,
        world_from_marker: Isometry3<f64>,
    },
    /// An arm's tool flange is at `base_from_tool` (in the arm's base frame, mm): after each
    /// motion, and after the probing of a localization, where the device says it is.
    ToolMoved {
        time: f64,
        step: u32,
        arm: String,
        base_from_tool: Isometry3<f64>,
    },
    /// A localization's rough pose of the station's marker in `world`, before any touch: from
    /// the nominal pose where the base docked (`vl`) or the marker seen by `camera` (`cv`,
    /// `vl + cv`, with the detection's RMS reprojection error in pixels).
    RoughPose {
        time: f64,
        step: u32,
        station: String,
        /// `vl`, `cv` or `vl+cv`.
        source: &'static str,
        world_from_marker: Isometry3<f64>,
        camera: Option<String>,
        reprojection_px: Option<f64>,
    },
    /// The probe touched `station`'s face `face` (0, 1 or 2 of its touch layout): the tip
    /// centre's position in `world`, mm, when it stopped.
    Contact {
        time: f64,
        step: u32,
        station: String,
        arm: String,
        face: usize,
        world_point: Point3<f64>,
    },
    /// The touches' least-squares fit of the fine pose, with the RMS distance of the contacts
    /// from their fitted planes (mm) and how many contacts it used.
    FineFit {
        time: f64,
        step: u32,
        station: String,
        world_from_inst: Isometry3<f64>,
        world_from_marker: Isometry3<f64>,
        rms_residual_mm: f64,
        contacts: usize,
    },
}

/// Told every [`RunEvent`] of a run, in order.
pub trait RunObserver: Send + Sync {
    fn event(&self, event: &RunEvent);
}

/// An observer, as [`super::ExecOptions`] holds it.
#[derive(Clone)]
pub struct Observer(pub std::sync::Arc<dyn RunObserver>);

impl std::fmt::Debug for Observer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Observer(..)")
    }
}
