//! The executor: runs a [`Plan`] against any set of [`Devices`].
//!
//! The same code serves dry-runs and real runs; only the devices and the clock differ (a dry-run
//! runs under tokio's paused clock). Within a block, a step starts as soon as no step still
//! running conflicts with it (one changes a resource the other reads or changes, see
//! [`labflow_check::claims`]), so two arms move at once when the protocol lets them; a barrier (a wait, a
//! step without resources) waits for everything before it. `on failure retry N` and
//! `recover { }` are honoured; an unhandled failure stops every device and reports the step, the
//! reason and the source line.

pub mod eval;
pub mod trace;

use eval::{EvalError, EvalErrorKind, Scope};
use futures::future::BoxFuture;
use futures::stream::{FuturesUnordered, StreamExt};
use labflow_check::claims::Access;
use labflow_check::model::{Frame, Gripper, Lab, Tool};
use labflow_check::motion;
use labflow_check::plan::{Expr, Plan, Resource, Rough, StationRef, Step, StepKind};
use labflow_check::script::ScriptRuntime;
use labflow_check::source::Location;
use labflow_check::value::{from_plan, RtValue};
use labflow_drivers::error::{DeviceFailure, DriverError};
use labflow_drivers::geometry::{self, TouchLayout, Touches};
use labflow_drivers::limiter;
use labflow_drivers::traits::{Arm, Intent, TouchProbe};
use labflow_drivers::units::{Millimetres, MillimetresPerSecond, Newtons};
use labflow_drivers::Devices;
use nalgebra::{Isometry3, Point2, Translation3, UnitQuaternion, Vector3};
use serde::Serialize;
use std::collections::{BTreeSet, HashMap};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use trace::{touch, Trace, TraceEntry};

/// The default step budget of a run ([`ExecOptions::max_steps`]): the run's bound.
pub const MAX_STEPS: u64 = labflow_check::bounds::MAX_STEPS;
use labflow_check::bounds::{MAX_FRAMES, MAX_ITERATIONS, MAX_WAIT};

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
    /// Stops the run, and every device, when notified (Ctrl-C).
    pub cancel: Option<Arc<tokio::sync::Notify>>,
    /// Seeds `random()` in script functions, so that a dry-run repeats exactly.
    pub seed: u64,
    /// Record what each step touched ([`RunReport::trace`]), to check claims against.
    pub trace: bool,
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
        }
    }
}

/// One step as it ran.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TimelineEntry {
    pub step: u32,
    pub kind: &'static str,
    pub line: usize,
    /// Seconds from the start of the run.
    pub start: f64,
    pub duration: f64,
    pub devices: String,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LogEntry {
    pub time: f64,
    pub step: u32,
    pub text: String,
}

/// What kind of failure stopped a step, and so whether anything may handle it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum FailureKind {
    /// A device failed in a way the protocol may handle: `on failure retry` retries the step,
    /// `recover { }` runs instead.
    Device(DeviceFailure),
    /// The limiter refused a command before it reached the device: the protocol asked for a
    /// move outside the arm's limits. Never retried or recovered, at any depth.
    Refused,
    /// A device cannot do what it was asked (an action it does not have, a tilt a 4-axis arm
    /// cannot make), or someone stopped it.
    Unsupported,
    /// A frame used where it is not known (a station's before `localize`, an arm's that is not
    /// linked to `world`) or no longer holds (a station's after the base moved): what the
    /// checker's frame rules (E0301, E0302, E0303) rule out.
    Frame(FrameFailure),
    /// A value of the wrong type or dimension, or a name of the wrong kind (a station without a
    /// dock, a speed in seconds): what the checker's names, types and units rule out.
    Type,
    /// A bound of the run broken (the step budget, a wait over a year, too many retries or
    /// frames, a `repeat until` past its iterations).
    Bound,
    /// A mistake found during the run: a value only known then that cannot be used (a label no
    /// bin names, an index past the end, a division by zero), a failed `assert`, a script error.
    Mistake,
    /// The run was interrupted (Ctrl-C).
    Cancelled,
}

/// How a frame failed to resolve.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum FrameFailure {
    /// Not known: its station was never localized, or no transform links it to `world`.
    Unknown,
    /// Known once, but the base moved since its station was localized.
    Stale,
}

impl FailureKind {
    /// Only a device failure may be retried or recovered from.
    pub fn recoverable(self) -> bool {
        matches!(self, FailureKind::Device(_))
    }

    /// The name reports use: the device failure's (`grasp-lost`), or `refused`, `unsupported`,
    /// `unknown-frame`, `stale-frame`, `type`, `bound`, `error`, `cancelled`.
    pub fn name(self) -> &'static str {
        match self {
            FailureKind::Device(d) => d.name(),
            FailureKind::Refused => "refused",
            FailureKind::Unsupported => "unsupported",
            FailureKind::Frame(FrameFailure::Unknown) => "unknown-frame",
            FailureKind::Frame(FrameFailure::Stale) => "stale-frame",
            FailureKind::Type => "type",
            FailureKind::Bound => "bound",
            FailureKind::Mistake => "error",
            FailureKind::Cancelled => "cancelled",
        }
    }

    fn of_driver(error: &DriverError) -> FailureKind {
        match (error.device_failure(), error) {
            (Some(d), _) => FailureKind::Device(d),
            (None, DriverError::Limit(_)) => FailureKind::Refused,
            (None, _) => FailureKind::Unsupported,
        }
    }
}

impl Serialize for FailureKind {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_str(self.name())
    }
}

impl std::fmt::Display for FailureKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Why a run stopped.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Failure {
    pub step: u32,
    pub kind: &'static str,
    pub location: Location,
    /// What failed, in words.
    pub reason: String,
    /// What kind of failure it was (in JSON, its name: `grasp-lost`, `refused`, `error`, ...).
    pub failure: FailureKind,
    /// Whether a retry or a `recover` block could have handled it.
    pub recoverable: bool,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct RunReport {
    /// Seconds from start to end (virtual in a dry-run).
    pub duration: f64,
    pub steps: u64,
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
    /// What each step touched, when [`ExecOptions::trace`] asked for it.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub trace: Vec<TraceEntry>,
}

#[derive(Debug)]
enum ExecError {
    Driver(DriverError),
    /// See [`FailureKind::Mistake`].
    Mistake(String),
    /// See [`FailureKind::Type`].
    Type(String),
    Frame(FrameFailure, String),
    Bound(String),
}

impl ExecError {
    fn reason(&self) -> String {
        match self {
            ExecError::Driver(e) => e.to_string(),
            ExecError::Mistake(e) | ExecError::Type(e) | ExecError::Frame(_, e) | ExecError::Bound(e) => e.clone(),
        }
    }

    /// Retries and recover blocks handle device failures; a refusal, or a value that cannot be
    /// computed, is a mistake no retry will mend.
    fn kind(&self) -> FailureKind {
        match self {
            ExecError::Driver(e) => FailureKind::of_driver(e),
            ExecError::Mistake(_) => FailureKind::Mistake,
            ExecError::Type(_) => FailureKind::Type,
            ExecError::Frame(f, _) => FailureKind::Frame(*f),
            ExecError::Bound(_) => FailureKind::Bound,
        }
    }
}

impl From<DriverError> for ExecError {
    fn from(e: DriverError) -> ExecError {
        ExecError::Driver(e)
    }
}

impl From<EvalError> for ExecError {
    fn from(e: EvalError) -> ExecError {
        match e.kind {
            EvalErrorKind::Type => ExecError::Type(e.message),
            EvalErrorKind::Value => ExecError::Mistake(e.message),
        }
    }
}

impl From<String> for ExecError {
    fn from(e: String) -> ExecError {
        ExecError::Mistake(e)
    }
}

impl From<&str> for ExecError {
    fn from(e: &str) -> ExecError {
        ExecError::Mistake(e.to_string())
    }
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
    scripts: Option<Result<ScriptRuntime, String>>,
    trace: Option<Arc<Trace>>,
}

impl<'a> Executor<'a> {
    pub fn new(plan: &'a Plan, devices: &'a Devices, options: ExecOptions) -> Executor<'a> {
        let mut state = RunState::default();
        for param in &plan.params {
            state.params.insert(param.name.clone(), from_plan(&param.value));
        }
        let scripts = (!plan.scripts.is_empty())
            .then(|| ScriptRuntime::new(&plan.scripts, &plan.lab.script_limits, options.seed).map_err(|e| e.to_string()));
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
                _ = cancel.notified() => {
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
                        reason: "interrupted".to_string(),
                        failure: FailureKind::Cancelled,
                        recoverable: false,
                    }))
                }
            },
            None => self.block(&self.plan.steps).await,
        };
        let mut stop_failures = Vec::new();
        if result.is_err() {
            for (device, error) in self.devices.stop_all().await {
                stop_failures.push(format!("{device}: {error}"));
            }
        }
        let duration = self.now();
        let state = self.state.into_inner().unwrap_or_else(|p| p.into_inner());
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
            trace: self.trace.map(|t| t.entries()).unwrap_or_default(),
        }
    }

    fn eval(&self, expr: &Expr) -> Result<RtValue, ExecError> {
        let state = self.state();
        let scripts = match &self.scripts {
            None => None,
            Some(Ok(runtime)) => Some(runtime),
            Some(Err(message)) => return Err(ExecError::Mistake(message.clone())),
        };
        let scope = Scope { lab: self.lab(), params: &state.params, vars: &state.vars, zone_empty: &state.zone_empty, scripts };
        scope.eval(expr).map_err(ExecError::from)
    }

    // --- blocks and steps -------------------------------------------------------------------

    /// Runs a block: each step starts once no running step conflicts with it.
    fn block<'s>(&'s self, steps: &'s [Step]) -> BoxFuture<'s, StepResult> {
        Box::pin(async move {
            let mut running: FuturesUnordered<BoxFuture<'s, (usize, StepResult)>> = FuturesUnordered::new();
            // Running steps, and whether each runs alone.
            let mut busy: Vec<(usize, &'s Step, bool)> = Vec::new();
            let mut bound: Vec<(String, Option<RtValue>)> = Vec::new();
            for (index, step) in steps.iter().enumerate() {
                let alone = self.runs_alone(step);
                while busy.iter().any(|(_, other, other_alone)| alone || *other_alone || conflicts(other, step)) {
                    let Some((done, result)) = running.next().await else { break };
                    busy.retain(|(i, _, _)| *i != done);
                    if let Err(failure) = result {
                        // The steps still running finish first: none is dropped half-way (a
                        // release that never opened the gripper), as the checker assumes.
                        while running.next().await.is_some() {}
                        self.restore(bound);
                        return Err(failure);
                    }
                }
                if let StepKind::Let { name, .. } | StepKind::Scan { into: Some(name), .. } | StepKind::Measure { into: Some(name), .. } =
                    &step.kind
                {
                    let previous = self.state().vars.get(name).cloned();
                    bound.push((name.clone(), previous));
                }
                running.push(Box::pin(async move { (index, self.traced(step).await) }));
                busy.push((index, step, alone));
            }
            while let Some((_, result)) = running.next().await {
                if let Err(failure) = result {
                    while running.next().await.is_some() {}
                    self.restore(bound);
                    return Err(failure);
                }
            }
            self.restore(bound);
            Ok(())
        })
    }

    /// A step whose claims the run's options make wrong runs alone: `--strategy` may turn a
    /// localization into one that docks the base, which its plan did not claim.
    fn runs_alone(&self, step: &Step) -> bool {
        fn localizes(step: &Step) -> bool {
            matches!(step.kind, StepKind::Localize { .. })
                || step.kind.bodies().into_iter().flatten().any(localizes)
                || step.on_failure.as_ref().and_then(|h| h.recover.as_ref()).is_some_and(|r| r.iter().any(localizes))
        }
        self.options.strategy.is_some() && localizes(step)
    }

    /// One step, with what it touches recorded when the run is traced.
    async fn traced(&self, step: &Step) -> StepResult {
        let Some(trace) = &self.trace else { return self.step(step).await };
        let entry = trace.begin(step.id, self.now());
        let result = trace.clone().scope(entry, self.step(step)).await;
        trace.end(entry, self.now());
        result
    }

    /// Names bound in a block go out of scope at its end.
    fn restore(&self, bound: Vec<(String, Option<RtValue>)>) {
        let mut state = self.state();
        for (name, previous) in bound.into_iter().rev() {
            touch(Access::Write, || Resource::Var(name.clone()));
            match previous {
                Some(v) => state.vars.insert(name, v),
                None => state.vars.remove(&name),
            };
        }
    }

    fn fail(&self, step: &Step, error: &ExecError) -> Box<Failure> {
        Box::new(Failure {
            step: step.id,
            kind: step.kind.name(),
            location: step.location.clone(),
            reason: error.reason(),
            failure: error.kind(),
            recoverable: error.kind().recoverable(),
        })
    }

    /// One step with its handlers.
    async fn step(&self, step: &Step) -> StepResult {
        if let Some(progress) = &self.progress {
            progress.fetch_max(step.id, Ordering::Relaxed);
        }
        let retries = match step.on_failure.as_ref().and_then(|h| h.retry.as_ref()) {
            Some(expr) => match self.eval(expr) {
                Ok(RtValue::Count(n)) if n > labflow_check::bounds::MAX_RETRIES => {
                    return Err(self.fail(
                        step,
                        &ExecError::Bound(format!("a step is retried at most {} times, not {n}", labflow_check::bounds::MAX_RETRIES)),
                    ))
                }
                Ok(RtValue::Count(n)) => n,
                Ok(other) => {
                    return Err(self.fail(step, &ExecError::Type(format!("a number of retries is a count, not {}", other.describe()))))
                }
                Err(e) => return Err(self.fail(step, &e)),
            },
            None => 0,
        };
        let mut attempt = 0;
        loop {
            {
                let mut state = self.state();
                state.attempts += 1;
                state.last_started = Some(step.id);
                if state.attempts > self.options.max_steps {
                    drop(state);
                    let error = ExecError::Bound(format!(
                        "the run went past {} steps, so it was stopped: a loop this long is a mistake (or raise the limit)",
                        self.options.max_steps
                    ));
                    return Err(self.fail(step, &error));
                }
            }
            let started = self.now();
            let outcome = self.step_once(step).await;
            if let Some(Ok(scripts)) = &self.scripts {
                for text in scripts.take_printed() {
                    self.log(step.id, format!("script: {text}"));
                }
            }
            let failure = match outcome {
                Ok(()) => {
                    self.record(step, started);
                    return Ok(());
                }
                // A failure inside a compound step was reported where it happened.
                Err(Outcome::Nested(failure)) => failure,
                Err(Outcome::Here(error)) => {
                    self.record(step, started);
                    self.fail(step, &error)
                }
            };
            // A refusal, a mistake or a cancellation stops the run where it happened, however
            // deep: no retry or `recover` around it may swallow it.
            if !failure.failure.recoverable() {
                return Err(failure);
            }
            if attempt < retries {
                attempt += 1;
                self.state().retries += 1;
                self.log(step.id, format!("retry {attempt} of {retries} after: {}", failure.reason));
                continue;
            }
            match step.on_failure.as_ref().and_then(|h| h.recover.as_ref()) {
                Some(recover) => {
                    {
                        let mut state = self.state();
                        state.recovered += 1;
                        state.recovered_failures.push(failure.failure);
                    }
                    self.log(step.id, format!("recovering from: {} (line {})", failure.reason, failure.location.line));
                    return self.block(recover).await;
                }
                None => return Err(failure),
            }
        }
    }

    fn record(&self, step: &Step, started: f64) {
        let mut state = self.state();
        state.steps += 1;
        if !self.options.timeline
            || step.resources.iter().all(|r| !r.is_device()) && !matches!(step.kind, StepKind::Wait { .. } | StepKind::WaitFor { .. })
        {
            return;
        }
        if !step.kind.bodies().is_empty() {
            return;
        }
        // The devices it uses; those it only reads (the base under an arm) are not its own.
        let devices: Vec<String> = step
            .resources
            .iter()
            .filter(|r| !step.reads.contains(r))
            .filter_map(|r| match r {
                Resource::Arm(a) | Resource::Base(a) | Resource::Camera(a) | Resource::Scanner(a) => Some(a.clone()),
                Resource::Station(StationRef::Name(s)) => Some(s.clone()),
                Resource::Station(StationRef::Var(v)) => match state.vars.get(v) {
                    Some(RtValue::Entity { name, .. }) => Some(name.clone()),
                    _ => None,
                },
                Resource::Frames(_) | Resource::Zone(_) | Resource::Var(_) => None,
            })
            .collect();
        let end = self.now();
        state.timeline.push(TimelineEntry {
            step: step.id,
            kind: step.kind.name(),
            line: step.location.line,
            start: started,
            duration: end - started,
            devices: devices.join(", "),
        });
    }

    fn log(&self, step: u32, text: String) {
        let time = self.now();
        self.state().logs.push(LogEntry { time, step, text });
    }

    async fn step_once(&self, step: &Step) -> Result<(), Outcome> {
        match &step.kind {
            StepKind::Repeat { count, body } => {
                let n = match self.eval(count).map_err(Outcome::Here)? {
                    RtValue::Count(n) => n,
                    other => return Err(Outcome::Here(ExecError::Type(format!("`repeat` needs a count, not {}", other.describe())))),
                };
                for _ in 0..n {
                    self.block(body).await.map_err(Outcome::Nested)?;
                }
                Ok(())
            }
            StepKind::RepeatUntil { condition, body } => {
                for _ in 0..self.options.max_iterations {
                    self.block(body).await.map_err(Outcome::Nested)?;
                    match self.eval(condition).map_err(Outcome::Here)? {
                        RtValue::Bool(true) => return Ok(()),
                        RtValue::Bool(false) => {}
                        other => return Err(Outcome::Here(ExecError::Type(format!("the condition is {}, not a bool", other.describe())))),
                    }
                }
                Err(Outcome::Here(ExecError::Bound(format!("the loop did not end after {} iterations", self.options.max_iterations))))
            }
            StepKind::ForEach { var, list, body } => {
                let items = match self.eval(list).map_err(Outcome::Here)? {
                    RtValue::List(items) => items,
                    other => return Err(Outcome::Here(ExecError::Type(format!("`for` needs a list, not {}", other.describe())))),
                };
                let previous = self.state().vars.get(var).cloned();
                let mut result = Ok(());
                for item in items {
                    touch(Access::Write, || Resource::Var(var.clone()));
                    self.state().vars.insert(var.clone(), item);
                    if let Err(f) = self.block(body).await {
                        result = Err(Outcome::Nested(f));
                        break;
                    }
                }
                self.restore(vec![(var.clone(), previous)]);
                result
            }
            StepKind::If { branches, otherwise } => {
                for branch in branches {
                    if let RtValue::Bool(true) = self.eval(&branch.condition).map_err(Outcome::Here)? {
                        return self.block(&branch.body).await.map_err(Outcome::Nested);
                    }
                }
                match otherwise {
                    Some(body) => self.block(body).await.map_err(Outcome::Nested),
                    None => Ok(()),
                }
            }
            _ => self.device_step(step).await.map_err(Outcome::Here),
        }
    }

    async fn device_step(&self, step: &Step) -> Result<(), ExecError> {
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
                let (target, station) = self.target(from)?;
                let intent = Intent::Grip { arm: arm.clone(), item: Some(item.clone()), station, step: step.id };
                self.handle(arm, &target, intent).await
            }
            StepKind::Place { at, arm, item } => {
                let (target, station) = self.target(at)?;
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
                let target = match self.eval(to)? {
                    RtValue::Pose { pose, frame: Some(frame) } => self.world_from(&frame)? * pose,
                    other => return Err(ExecError::Type(format!("cannot move to {}", other.describe()))),
                };
                let speed = match speed {
                    Some(s) => {
                        let value = self.eval(s)?;
                        value
                            .in_unit::<MillimetresPerSecond>()
                            .ok_or_else(|| ExecError::Type(format!("a speed is a speed, not {}", value.describe())))?
                    }
                    None => self.arm_speed(arm),
                };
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
            StepKind::Repeat { .. } | StepKind::RepeatUntil { .. } | StepKind::ForEach { .. } | StepKind::If { .. } => Ok(()),
        }
    }

    // --- frames ----------------------------------------------------------------------------

    fn station(&self, expr: &Expr) -> Result<String, ExecError> {
        match self.eval(expr)? {
            RtValue::Entity { name, .. } => Ok(name),
            other => Err(ExecError::Type(format!("expected a station, found {}", other.describe()))),
        }
    }

    /// Where a frame is in `world` now.
    fn world_from(&self, frame: &Frame) -> Result<Isometry3<f64>, ExecError> {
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

    /// A pick or place target as a pose in `world`, and the station whose instrument it is at:
    /// a station (its handover), or a pose in a station's `inst` frame.
    fn target(&self, expr: &Expr) -> Result<(Isometry3<f64>, Option<String>), ExecError> {
        match self.eval(expr)? {
            RtValue::Pose { pose, frame: Some(frame) } => {
                let station = match &frame {
                    Frame::Inst(s) => Some(s.clone()),
                    _ => None,
                };
                Ok((self.world_from(&frame)? * pose, station))
            }
            RtValue::Detection { pose, frame, .. } => Ok((self.world_from(&frame)? * pose, None)),
            RtValue::Entity { name, .. } => {
                if let Some(storage) = self.lab().storage(&name) {
                    return Ok((self.world_from(&storage.at.frame)? * storage.at.isometry(), None));
                }
                let handover = self
                    .lab()
                    .station(&name)
                    .and_then(|s| s.handover.clone())
                    .ok_or_else(|| ExecError::Type(format!("`{name}` has no pose to go to")))?;
                Ok((self.world_from(&Frame::Inst(name.clone()))? * handover.isometry(), Some(name)))
            }
            other => Err(ExecError::Type(format!("cannot go to {}", other.describe()))),
        }
    }

    fn arm_speed(&self, arm: &str) -> MillimetresPerSecond {
        self.devices.arm(arm).map(|a| a.limits().max_speed).unwrap_or(labflow_drivers::limiter::DEFAULT_MAX_SPEED)
    }

    /// Moves an arm's tool flange to a pose given in `world`.
    async fn move_arm(&self, arm: &str, world_target: &Isometry3<f64>, speed: MillimetresPerSecond) -> Result<(), ExecError> {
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
        let mut state = self.state();
        state.tool.insert(arm.to_string(), now);
        let used = state.reach_used.entry(arm.to_string()).or_insert(0.0);
        *used = used.max(share);
        Ok(())
    }

    /// Pick or place: approach from above, go to the target, grip or release, retreat. The intent
    /// (a grip or a release) says which, and goes to the monitor just before the gripper acts.
    async fn handle(&self, arm: &str, target: &Isometry3<f64>, intent: Intent) -> Result<(), ExecError> {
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

    // --- localization ---------------------------------------------------------------------

    async fn localize(&self, station: &str, rough: Option<Rough>, touch: bool, arm: Option<&str>) -> Result<(), ExecError> {
        let lab = self.lab();
        let model = lab.station(station).ok_or_else(|| ExecError::Type(format!("no station `{station}`")))?.clone();
        let layout = touch_layout(&model);
        let inst_from_marker = layout.as_ref().map(|l| l.marker_from_inst().inverse()).unwrap_or_else(Isometry3::identity);
        let nominal = model.at.as_ref().map(|a| a.isometry());
        let world_from_marker = match rough {
            Some(Rough::Vl) => {
                let base = lab.bases.first().ok_or_else(|| ExecError::Type("`vl` localization needs a mobile base".to_string()))?;
                let marker = model.vl_marker.ok_or_else(|| ExecError::Type(format!("station `{station}` has no VL marker")))?;
                self.devices.base(&base.name)?.dock(marker).await?;
                // Docking moves the base: what was localized from where it stood no longer holds.
                for l in self.state().localized.values_mut() {
                    l.fresh = false;
                }
                let at = nominal.ok_or_else(|| ExecError::Type(format!("station `{station}` has no nominal pose")))?;
                at * inst_from_marker
            }
            Some(Rough::Cv) => {
                let arm = arm.ok_or_else(|| ExecError::Type("`cv` localization needs an arm with a camera".to_string()))?;
                self.see_marker(station, &model, arm, nominal.map(|n| n * inst_from_marker)).await?
            }
            None => return Err(ExecError::Type("touching needs a rough pose first".to_string())),
        };
        let (world_from_inst, world_from_marker) = if touch {
            let arm = arm.ok_or_else(|| ExecError::Type("`touch` localization needs an arm with a probe".to_string()))?;
            let layout = layout.ok_or_else(|| ExecError::Type(format!("station `{station}` has no touch points")))?;
            let fine = self.touch(&layout, arm, &world_from_marker).await?;
            (fine.world_from_inst, fine.world_from_marker)
        } else {
            (world_from_marker * inst_from_marker.inverse(), world_from_marker)
        };
        trace::touch(Access::Write, || Resource::Frames(station.to_string()));
        self.state().localized.insert(station.to_string(), Localized { world_from_inst, world_from_marker, fresh: true });
        Ok(())
    }

    /// Looks at the station's marker from above with the arm's camera.
    async fn see_marker(
        &self,
        station: &str,
        model: &labflow_check::model::Station,
        arm: &str,
        nominal_marker: Option<Isometry3<f64>>,
    ) -> Result<Isometry3<f64>, ExecError> {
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
            let above = Translation3::from(nominal.translation.vector + Vector3::new(0.0, 0.0, self.options.view_distance.get()));
            let world_from_camera = Isometry3::from_parts(above, UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0));
            self.move_arm(arm, &(world_from_camera * mount.inverse()), self.arm_speed(arm)).await?;
        }
        let detections = self.devices.vision_for(&camera.name)?.detect_markers(&marker.dict, marker.size).await?;
        let seen = detections.iter().find(|d| d.id == marker.id).ok_or(DriverError::MarkerNotSeen { id: marker.id })?;
        Ok(self.world_from(&Frame::Camera(camera.name.clone()))? * seen.camera_from_marker)
    }

    /// Touches the instrument at its layout's points from a rough marker pose and fits the fine pose.
    async fn touch(&self, layout: &TouchLayout, arm: &str, world_from_marker: &Isometry3<f64>) -> Result<geometry::FinePose, ExecError> {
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
            if let Some(face) = touches.faces.get_mut(target.face) {
                face.push(base_from_world.inverse() * contact);
            }
        }
        // The probing moved the arm: its tool is where the device says now, so a pose in its
        // tool frame resolves against where it really is.
        if let Ok(now) = self.devices.arm(arm)?.current_pose().await {
            self.state().tool.insert(arm.to_string(), now);
        }
        geometry::fine_pose_least_squares(layout, &touches, tip_radius, world_from_marker)
            .map_err(|e| ExecError::Mistake(format!("the touch points do not fit: {e}")))
    }

    // --- vision -------------------------------------------------------------------------------

    async fn scan(&self, zone_name: &str, camera: &str) -> Result<Vec<RtValue>, ExecError> {
        let lab = self.lab();
        let zone = lab.zone(zone_name).ok_or_else(|| ExecError::Type(format!("no zone `{zone_name}`")))?.clone();
        if let Some(Frame::ArmTool(arm)) = lab.camera(camera).and_then(|c| c.on.clone()) {
            let observe = self.world_from(&zone.observe.frame)? * zone.observe.isometry();
            self.move_arm(&arm, &observe, self.arm_speed(&arm)).await?;
        }
        let homography = *self.devices.homographies.get(zone_name).ok_or_else(|| format!("zone `{zone_name}` has no homography"))?;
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
            let surface = apply_homography(&homography, &d.centroid).ok_or("the homography maps this pixel to infinity")?;
            let pose = Isometry3::from_parts(Translation3::new(surface.x, surface.y, zone.pick_z.get()), zone.observe.isometry().rotation);
            out.push(RtValue::Detection { label: d.text, pose, frame: zone.frame.clone() });
        }
        Ok(out)
    }

    /// Averages the scanner's pose over frames, with outlier rejection.
    async fn measure(&self, source: &Expr, frames: &Expr, reject: Option<&Expr>) -> Result<RtValue, ExecError> {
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
        let set = self.lab().marker_set(&scanner.markers).cloned().ok_or_else(|| format!("no markers `{}`", scanner.markers))?;
        let vision = self.devices.vision_for(&scanner.camera)?;
        let camera_from_tip = scanner.tip.as_ref().map(|t| t.isometry()).unwrap_or_else(Isometry3::identity);
        let mut samples = Vec::new();
        for _ in 0..n {
            let detections = vision.detect_markers(&set.dict, set.size).await?;
            // The closest marker the set knows gives the best pose.
            let best =
                detections.iter().filter_map(|d| set.markers.iter().find(|(id, _)| *id == d.id).map(|(_, p)| (d, p))).min_by(|a, b| {
                    a.0.camera_from_marker.translation.vector.norm().total_cmp(&b.0.camera_from_marker.translation.vector.norm())
                });
            if let Some((detection, marker_pose)) = best {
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
        Ok(RtValue::Pose { pose: world_from_frame.inverse() * pose, frame: Some(frame) })
    }
}

enum Outcome {
    Here(ExecError),
    Nested(Box<Failure>),
}

/// Whether two steps may not run at once: either is a barrier (or claims nothing), or one changes
/// a resource the other reads or changes. Readers of a resource share it.
fn conflicts(a: &Step, b: &Step) -> bool {
    if a.barrier || b.barrier || a.resources.is_empty() || b.resources.is_empty() {
        return true;
    }
    let writes = |step: &Step, r: &Resource| !step.reads.contains(r);
    a.resources.iter().any(|x| b.resources.iter().any(|y| labflow_check::claims::overlap(x, y) && (writes(a, x) || writes(b, y))))
}

fn apply_homography(h: &nalgebra::Matrix3<f64>, pixel: &Point2<f64>) -> Option<Point2<f64>> {
    let v = h * nalgebra::Vector3::new(pixel.x, pixel.y, 1.0);
    if v.z.abs() < 1e-12 {
        return None;
    }
    Some(Point2::new(v.x / v.z, v.y / v.z))
}

pub use labflow_check::motion::touch_layout;

/// Whether an arm's gripper is a vacuum cup.
pub fn is_vacuum(lab: &Lab, arm: &str) -> bool {
    matches!(lab.arm(arm).and_then(|a| a.gripper.as_ref()), Some(Gripper::Vacuum { .. }))
}
