//! The executor: runs a [`Plan`] against any set of [`Devices`].
//!
//! The same code serves dry-runs and real runs; only the devices and the clock differ (a dry-run
//! runs under tokio's paused clock). Within a block, a step starts as soon as no step still
//! running conflicts with it (one changes a resource the other reads or changes, see
//! [`labflow_check::claims`]), so two arms move at once when the protocol lets them; a barrier (a wait, a
//! step without resources) waits for everything before it. `on failure retry N` and
//! `recover { }` are honoured; an unhandled failure stops every device and reports the step, the
//! reason and the source line.

//!
//! This module holds the options, the report and the [`Executor`] with its run state; the rooms
//! are its submodules: `schedule` runs blocks and steps (conflicts, retry, recover, the step
//! budget, the timeline, the log); `steps` does what each leaf step does; `frames` resolves frames
//! at run time; `handling` moves arms, picks and places; `localize` docks, sees markers, touches
//! and fits; `vision` scans QR codes and measures a scanner's pose; `failure` is what a failed
//! step is ([`FailureKind`], [`Failure`]); `describe` puts a step and what it resolved in words.
//! [`eval`] evaluates plan expressions, [`trace`] records what each step touched, [`resume`]
//! goes on from a journal and [`feed`] answers a replay's steps from a recording.

mod describe;
pub mod eval;
mod failure;
pub mod feed;
mod frames;
mod handling;
mod localize;
pub mod observe;
pub mod resume;
mod schedule;
mod steps;
pub mod trace;
mod vision;

use failure::ExecError;
pub use failure::{Failure, FailureKind, FrameFailure};
pub use handling::is_vacuum;
pub use labflow_check::motion::touch_layout;

use crate::scripts::{self, ScriptError};
use eval::Scope;
use labflow_check::bounds::MAX_ITERATIONS;
use labflow_check::model::Lab;
use labflow_check::motion;
use labflow_check::plan::{Expr, Plan, Rough};
use labflow_check::script::ScriptRuntime;
use labflow_check::source::Location;
use labflow_check::value::{from_plan, RtValue};
use labflow_drivers::traits::Arm;
use labflow_drivers::units::{Millimetres, MillimetresPerSecond, Newtons};
use labflow_drivers::Devices;
use nalgebra::Isometry3;
use serde::Serialize;
use std::collections::HashMap;
use std::sync::atomic::AtomicU32;
use std::sync::{Arc, Mutex, MutexGuard};
use trace::{Trace, TraceEntry};

/// The default step budget of a run ([`ExecOptions::max_steps`]): the run's bound.
pub const MAX_STEPS: u64 = labflow_check::bounds::MAX_STEPS;

#[derive(Clone, Debug)]
pub struct ExecOptions {
    /// Iterations after which a `repeat until` is taken to be stuck.
    pub max_iterations: u64,
    /// Step attempts after which a run is stopped: a `repeat` with an enormous count, or retries
    /// without end, would otherwise never finish.
    pub max_steps: u64,
    pub probe_speed: MillimetresPerSecond,
    /// Contact force at which a guarded move stops.
    pub probe_force: Newtons,
    /// How far before a face a touch starts.
    pub probe_approach: Millimetres,
    /// How far above a pick or place the arm approaches from.
    pub approach: Millimetres,
    /// Frames per second of a `measure`.
    pub frame_rate: f64,
    /// The camera's distance above a marker it localizes.
    pub view_distance: Millimetres,
    /// Overrides every `localize` strategy (`--strategy`).
    pub strategy: Option<(Option<Rough>, bool)>,
    /// Keep a timeline entry for each step run.
    pub timeline: bool,
    /// Stops the run, and every device, when cancelled (Ctrl-C, a device gone silent).
    pub cancel: Option<Arc<Cancel>>,
    /// Seeds `random()` in script functions, so that a dry-run repeats exactly.
    pub seed: u64,
    /// Record what each step touched ([`RunReport::trace`]), to check claims against.
    pub trace: bool,
    /// Told each step's start and end, each log line and each localization as they happen.
    pub observer: Option<observe::Observer>,
    /// Where each step that acts on the cell is journaled before and after it; on a resume, what
    /// the runs before did ([`resume`]).
    pub journal: Option<Arc<crate::journal::Journal>>,
    /// Asked about a resumed step in doubt that the devices cannot settle.
    pub ask: Option<resume::Ask>,
    /// The devices that are real (`r1`, `r1's gripper`, a station's instrument), on a cell whose
    /// other devices are simulated in this process: on a resume, a step done before that used
    /// only simulated devices is simulated again, so they come back to where they were.
    pub real_devices: Option<Vec<String>>,
    /// A replay's readings: each step that measures or acts takes its outcome and what it
    /// measured from a recording, in the order the recording has them ([`feed`]).
    pub feed: Option<Arc<feed::Feed>>,
}

impl Default for ExecOptions {
    fn default() -> ExecOptions {
        ExecOptions {
            max_iterations: MAX_ITERATIONS,
            max_steps: MAX_STEPS,
            probe_speed: motion::PROBE_SPEED,
            probe_force: motion::PROBE_FORCE,
            probe_approach: motion::PROBE_APPROACH,
            approach: motion::APPROACH,
            frame_rate: motion::FRAME_RATE,
            view_distance: motion::VIEW_DISTANCE,
            strategy: None,
            timeline: true,
            cancel: None,
            seed: 0,
            trace: false,
            observer: None,
            journal: None,
            ask: None,
            real_devices: None,
            feed: None,
        }
    }
}

/// A request to stop a run, with its reason: Ctrl-C, or a watchdog that found a device silent.
/// The first reason given is the one the run reports.
#[derive(Debug, Default)]
pub struct Cancel {
    notify: tokio::sync::Notify,
    reason: Mutex<Option<String>>,
}

impl Cancel {
    pub fn new() -> Cancel {
        Cancel::default()
    }

    /// Stops the run (once it is running, or as soon as it starts).
    pub fn cancel(&self, reason: impl Into<String>) {
        self.reason.lock().unwrap_or_else(|p| p.into_inner()).get_or_insert_with(|| reason.into());
        self.notify.notify_waiters();
    }

    /// Why the run was stopped, when it was.
    pub fn reason(&self) -> Option<String> {
        self.reason.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }

    /// Returns once the run is stopped (at once if it is already): every waiter wakes, however
    /// many there are and whenever they began to wait.
    pub async fn cancelled(&self) {
        loop {
            let notified = self.notify.notified();
            tokio::pin!(notified);
            // Registered before the check, so a cancel between the two still wakes it.
            notified.as_mut().enable();
            if self.reason().is_some() {
                return;
            }
            notified.await;
        }
    }
}

/// One step as it ran. [`RunReport::timeline`] holds them in the order they started (ties by
/// step id, then in the order they ended), whatever order they ended in.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TimelineEntry {
    pub step: u32,
    pub kind: &'static str,
    /// What it did, in the words a recording uses for the step (`sealer.run`, `pick plate from
    /// rack with r2`, `localize reader`, `wait 5 s`), a resolved target by its name.
    pub action: String,
    pub line: usize,
    /// Seconds from the start of the run.
    pub start: f64,
    pub duration: f64,
    pub devices: String,
    /// The iterations of the loops around the step, outermost first: `repeat 2/5` (the second
    /// of five), `repeat 3` (the third of a `repeat until`), `i = 2` (an index), `s = reader`
    /// (a `for` over a list, by its element; `item 3/12` when the element is a detection, a
    /// pose or another value without a short name). Empty outside loops.
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub iteration: String,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LogEntry {
    pub time: f64,
    pub step: u32,
    pub text: String,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct RunReport {
    /// Seconds from start to end (virtual in a dry-run).
    pub duration: f64,
    pub steps: u64,
    /// Every leaf step that used a device or waited, in the order they started.
    pub timeline: Vec<TimelineEntry>,
    pub logs: Vec<LogEntry>,
    pub retries: u32,
    pub recovered: u32,
    /// The kinds of the failures a `recover` block handled.
    pub recovered_failures: Vec<FailureKind>,
    pub failure: Option<Failure>,
    /// Devices that could not be stopped after a failure.
    pub stop_failures: Vec<String>,
    /// For each arm, the largest share of its reach a move used.
    pub reach_used: std::collections::BTreeMap<String, f64>,
    /// The zones whose last scan saw nothing: what `ZONE.empty` said at the end of the run.
    pub seen_empty: Vec<String>,
    /// What each step touched, when [`ExecOptions::trace`] asked for it.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub trace: Vec<TraceEntry>,
}

type StepResult = Result<(), Box<Failure>>;

#[derive(Clone, Debug)]
struct Localized {
    world_from_inst: Isometry3<f64>,
    world_from_marker: Isometry3<f64>,
    fresh: bool,
}

#[derive(Default)]
struct RunState {
    params: HashMap<String, RtValue>,
    vars: HashMap<String, RtValue>,
    zone_empty: HashMap<String, bool>,
    localized: HashMap<String, Localized>,
    /// The last known tool flange of each arm, in its base frame.
    tool: HashMap<String, Isometry3<f64>>,
    timeline: Vec<TimelineEntry>,
    logs: Vec<LogEntry>,
    steps: u64,
    /// Step attempts begun, retries included, against `max_steps`.
    attempts: u64,
    /// The step begun last, for where a cancelled run stopped.
    last_started: Option<u32>,
    retries: u32,
    recovered: u32,
    recovered_failures: Vec<FailureKind>,
    reach_used: std::collections::BTreeMap<String, f64>,
    /// How many times each step has begun (its first attempts): the occurrence the journal names.
    occurrences: HashMap<u32, u64>,
    /// What a step running now resolved its target to, for its end's description.
    resolved: HashMap<u32, describe::Resolved>,
}

pub struct Executor<'a> {
    plan: &'a Plan,
    devices: &'a Devices,
    options: ExecOptions,
    state: Mutex<RunState>,
    start: tokio::time::Instant,
    /// Where to publish the id of each step as it starts (the simulator's fault injection).
    progress: Option<Arc<AtomicU32>>,
    /// The plan's script functions, compiled; the error if they do not compile.
    scripts: Option<Result<ScriptRuntime, ScriptError>>,
    trace: Option<Arc<Trace>>,
}

impl<'a> Executor<'a> {
    pub fn new(plan: &'a Plan, devices: &'a Devices, options: ExecOptions) -> Executor<'a> {
        let mut state = RunState::default();
        for param in &plan.params {
            state.params.insert(param.name.clone(), from_plan(&param.value));
        }
        let scripts = (!plan.scripts.is_empty()).then(|| scripts::compile(&plan.scripts, &plan.lab.script_limits, options.seed));
        let trace = options.trace.then(Arc::default);
        Executor { plan, devices, options, state: Mutex::new(state), start: tokio::time::Instant::now(), progress: None, scripts, trace }
    }

    pub fn with_progress(mut self, progress: Arc<AtomicU32>) -> Executor<'a> {
        self.progress = Some(progress);
        self
    }

    fn lab(&self) -> &Lab {
        &self.plan.lab
    }

    fn state(&self) -> MutexGuard<'_, RunState> {
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn now(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }

    /// Runs the plan to its end or its first unhandled failure, then stops every device if it
    /// failed.
    pub async fn run(self) -> RunReport {
        // Where each arm's tool is before the protocol moves it, so that a pose in `ARM.tool` (or
        // on a camera it carries) is known from the first step, as the checker takes it to be.
        for arm in &self.plan.lab.arms {
            if let Ok(device) = self.devices.arm(&arm.name) {
                if let Ok(pose) = device.current_pose().await {
                    self.state().tool.insert(arm.name.clone(), pose);
                }
            }
        }
        let result = match self.options.cancel.clone() {
            Some(cancel) => tokio::select! {
                // The run first, so that a cancellation already pending finds its first step begun.
                biased;
                result = self.block(&self.plan.steps) => result,
                _ = cancel.cancelled() => {
                    // Where it stopped: the step begun last (the whole program before any).
                    let last = self.state().last_started;
                    let step = last.and_then(|id| self.plan.walk().into_iter().find(|s| s.id == id));
                    Err(Box::new(Failure {
                        step: step.map_or(0, |s| s.id),
                        kind: step.map_or("run", |s| s.kind.name()),
                        location: step.map(|s| s.location.clone()).unwrap_or(Location {
                            file: self.plan.source.clone(),
                            line: 1,
                            column: 1,
                            end_line: 1,
                            end_column: 1,
                        }),
                        reason: cancel.reason().unwrap_or_else(|| "interrupted".to_string()),
                        failure: FailureKind::Cancelled,
                        recoverable: false,
                    }))
                }
            },
            None => self.block(&self.plan.steps).await,
        };
        if let Some(journal) = &self.options.journal {
            let failed_at =
                result.as_ref().err().map(|f| (f.step, self.state().occurrences.get(&f.step).map_or(0, |n| n.saturating_sub(1))));
            // The end of the run; a write that fails leaves the journal as a crash would.
            let _ = journal.append(&crate::journal::Record::Finished { ok: result.is_ok(), failed_at });
        }
        let mut stop_failures = Vec::new();
        if result.is_err() {
            for (device, error) in self.devices.stop_all().await {
                stop_failures.push(format!("{device}: {error}"));
            }
        }
        let duration = self.now();
        let mut state = self.state.into_inner().unwrap_or_else(|p| p.into_inner());
        // Pushed as each step ended; read in the order they began. Stable, so two runs of one
        // step that began together stay in the order they ended.
        state.timeline.sort_by(|a, b| a.start.total_cmp(&b.start).then(a.step.cmp(&b.step)));
        RunReport {
            duration,
            steps: state.steps,
            timeline: state.timeline,
            logs: state.logs,
            retries: state.retries,
            recovered: state.recovered,
            recovered_failures: state.recovered_failures,
            failure: result.err().map(|f| *f),
            stop_failures,
            reach_used: state.reach_used,
            seen_empty: {
                let mut zones: Vec<String> = state.zone_empty.iter().filter(|(_, empty)| **empty).map(|(z, _)| z.clone()).collect();
                zones.sort();
                zones
            },
            trace: self.trace.map(|t| t.entries()).unwrap_or_default(),
        }
    }

    fn eval(&self, expr: &Expr) -> Result<RtValue, ExecError> {
        let state = self.state();
        let scripts = match &self.scripts {
            None => None,
            Some(Ok(runtime)) => Some(runtime),
            Some(Err(error)) => return Err(ExecError::Script(error.clone())),
        };
        let scope = Scope { lab: self.lab(), params: &state.params, vars: &state.vars, zone_empty: &state.zone_empty, scripts };
        scope.eval(expr).map_err(ExecError::from)
    }
}
