//! What a run tells an observer as it goes: each step attempt's start (with the devices it
//! uses) and end, each log line, each localization (its rough pose, every touch contact, the
//! fine fit), where each arm's tool is after each motion, and each pick and place. A recorder
//! (an MCAP file, a live view) is an observer.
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

impl StepOutcome {
    /// `done`, `failed` or `body-failed`, as recordings and replays write it.
    pub fn name(&self) -> &'static str {
        match self {
            StepOutcome::Done => "done",
            StepOutcome::Failed { .. } => "failed",
            StepOutcome::BodyFailed => "body-failed",
        }
    }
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
        /// The devices it uses as its own (arms, bases, cameras, scanners, stations), as the
        /// timeline names them; empty for a step that uses none (or a compound step).
        devices: Vec<String>,
    },
    StepEnded {
        time: f64,
        step: u32,
        attempt: u64,
        outcome: StepOutcome,
        /// The step in words with what it resolved as it ran (`place plate at reader.handover
        /// (120.0, 40.0, 85.0 mm in world) with r1`): what a replay compares.
        what: String,
        /// The device or place it is counted by (see [`super::feed`]): what a replay aligns.
        subject: String,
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
    /// A pick or a place ended (done or failed).
    Handled(Box<Handling>),
    /// A step that acts on the cell or measures it ended: what it measured, or the failure the
    /// run handled. What `labflow replay` feeds a run in place of live devices.
    Reading(Box<super::feed::Reading>),
}

/// A pick or a place: where the arm was sent, how long it took, and how it ended.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Handling {
    /// When it began and ended, seconds of the run's clock.
    pub start: f64,
    pub end: f64,
    pub step: u32,
    /// `pick` or `place`.
    pub kind: &'static str,
    pub arm: String,
    pub item: Option<String>,
    /// The station whose nest it picks from or places at, when it is one.
    pub station: Option<String>,
    /// The commanded tool pose at the grip or the release, in `world`: x, y, z in mm and the yaw
    /// about `world`'s z in degrees.
    pub target: [f64; 4],
    /// Why it failed, if it did (the failure's kind and reason).
    pub failure: Option<(String, String)>,
    /// What the simulator found it did (a dry-run only; a real run cannot know).
    pub truth: Option<Truth>,
}

/// What the simulated world saw of a pick or a place: the truth a real run cannot know.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Truth {
    /// Where the plate was let go: the station (`placement`), the storage (`stored`), nowhere
    /// (`loose`); for a pick of a part found by vision, `pick`.
    pub judged: &'static str,
    /// The station or storage it was judged at, or the object picked.
    pub at: Option<String>,
    /// The tool's pose at the release against the seat's true pose, in `world`, mm (tool minus
    /// truth); for a pick, the tool against the object, in the table plane (z 0).
    pub error: [f64; 3],
    /// In the seat's plane, mm, and the angle between the two, degrees.
    pub position_error: f64,
    pub angle_error: f64,
    /// The seat's outcome (`seated`, `partial`, `missed`, `dropped-high`, `crashed`), or for a
    /// pick `held` or `missed`.
    pub outcome: Option<String>,
    pub within_tolerance: Option<bool>,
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
