//! Scheduling: how a block's steps run. A step starts once no running step conflicts with it (one
//! writes a resource the other reads or writes, or either is a barrier or claims nothing; under
//! `--strategy` a step with a localization runs alone); when one fails, the steps already running
//! finish before the failure goes on. Here too: `on failure retry` and `recover`, the step
//! budget, loops and branches, names going out of scope at a block's end, the timeline and the log.

use super::describe::{Detail, Resolved};
use super::observe::{RunEvent, StepOutcome};
use super::trace::touch;
use super::{ExecError, Executor, Failure, LogEntry, StepResult, TimelineEntry};
use futures::future::BoxFuture;
use futures::stream::{FuturesUnordered, StreamExt};
use labflow_check::claims::Access;
use labflow_check::plan::{Resource, StationRef, Step, StepKind};
use labflow_check::value::RtValue;
use std::sync::atomic::Ordering;

tokio::task_local! {
    /// The iterations of the loops the running step is inside, outermost first, for the timeline.
    static ITERATION: Vec<Iteration>;
}

/// One iteration of a loop, as the timeline names it ([`TimelineEntry::iteration`]).
#[derive(Clone, Debug)]
enum Iteration {
    /// The `n`-th run (from 1) of a `repeat`, of `of` when the count is known (`repeat N`), not
    /// for a `repeat until`.
    Repeat { n: u64, of: Option<u64> },
    /// A loop variable and its value in words: an index (`i = 2`) or a list's element
    /// (`s = reader`).
    Bound { var: String, value: String },
    /// A list's element without a short name (a detection, a pose): its place in the list,
    /// from 1.
    Element { var: String, n: u64, of: u64 },
}

impl std::fmt::Display for Iteration {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Iteration::Repeat { n, of: Some(of) } => write!(f, "repeat {n}/{of}"),
            Iteration::Repeat { n, of: None } => write!(f, "repeat {n}"),
            Iteration::Bound { var, value } => write!(f, "{var} = {value}"),
            Iteration::Element { var, n, of } => write!(f, "{var} {n}/{of}"),
        }
    }
}

/// A list element's value in words when it has a short one: an entity's name, a text, a number.
fn element_words(value: &RtValue) -> Option<String> {
    match value {
        RtValue::Entity { name, .. } => Some(name.clone()),
        RtValue::Bool(_) | RtValue::Count(_) | RtValue::Number(_) | RtValue::Text(_) | RtValue::Quantity { .. } => Some(value.describe()),
        RtValue::Pose(_)
        | RtValue::Point { .. }
        | RtValue::Offset(_)
        | RtValue::Tuple(_)
        | RtValue::List(_)
        | RtValue::Map(_)
        | RtValue::Detection { .. }
        | RtValue::Filter(_) => None,
    }
}

/// One iteration of a loop, run with its iterations added to those around it. Only the timeline
/// reads them: a run without one (a Monte Carlo's) neither words nor keeps them.
async fn iteration<F: std::future::Future>(timeline: bool, marks: impl FnOnce() -> Vec<Iteration>, future: F) -> F::Output {
    if !timeline {
        return future.await;
    }
    let mut around = ITERATION.try_with(Clone::clone).unwrap_or_default();
    around.extend(marks());
    ITERATION.scope(around, future).await
}

/// The iterations around the step running here, in words (`repeat 2/5, s = reader`).
fn iteration_words() -> String {
    ITERATION.try_with(|marks| marks.iter().map(ToString::to_string).collect::<Vec<_>>().join(", ")).unwrap_or_default()
}

impl Executor<'_> {
    // --- blocks and steps -------------------------------------------------------------------

    /// Runs a block: each step starts once no running step conflicts with it.
    pub(super) fn block<'s>(&'s self, steps: &'s [Step]) -> BoxFuture<'s, StepResult> {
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
        // Which run of this step this is (a step in a loop runs once per iteration): with the
        // attempt, what names it in the journal.
        let occurrence = {
            let mut state = self.state();
            let count = state.occurrences.entry(step.id).or_insert(0);
            *count += 1;
            *count - 1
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
            let event = || RunEvent::StepStarted {
                time: started,
                step: step.id,
                attempt,
                kind: step.kind.name(),
                line: step.location.line,
                devices: if step.kind.bodies().is_empty() { own_devices(step, &self.state().vars) } else { Vec::new() },
            };
            // Told once the step is known to run: not when a resumed run takes it from the journal.
            let (outcome, replayed) = self.journaled(step, occurrence, attempt, || self.observe(event)).await;
            let resolved = self.take_resolved(step.id);
            if !replayed {
                self.observe(|| RunEvent::StepEnded {
                    time: self.now(),
                    step: step.id,
                    attempt,
                    outcome: match &outcome {
                        Ok(()) => StepOutcome::Done,
                        Err(Outcome::Nested(_)) => StepOutcome::BodyFailed,
                        Err(Outcome::Here(error)) => {
                            StepOutcome::Failed { failure: error.kind().name().to_string(), reason: error.reason() }
                        }
                    },
                    what: self.what(step, resolved.as_ref(), Detail::Resolved),
                    subject: self.subject(step),
                });
            }
            if let Some(Ok(scripts)) = &self.scripts {
                for text in scripts.take_printed() {
                    self.log(step.id, format!("script: {text}"));
                }
            }
            let failure = match outcome {
                Ok(()) => {
                    if !replayed {
                        self.record(step, started, resolved.as_ref());
                    }
                    return Ok(());
                }
                // A failure inside a compound step was reported where it happened.
                Err(Outcome::Nested(failure)) => failure,
                Err(Outcome::Here(error)) => {
                    if !replayed {
                        self.record(step, started, resolved.as_ref());
                    }
                    self.fail(step, &error)
                }
            };
            // A refusal, a mistake, a cancellation or an `abort` stops the run where it happened,
            // however deep: no retry or `recover` around it may swallow it.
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

    fn record(&self, step: &Step, started: f64, resolved: Option<&Resolved>) {
        self.state().steps += 1;
        if !self.options.timeline
            || step.resources.iter().all(|r| !r.is_device()) && !matches!(step.kind, StepKind::Wait { .. } | StepKind::WaitFor { .. })
        {
            return;
        }
        if !step.kind.bodies().is_empty() {
            return;
        }
        let action = self.what(step, resolved, Detail::Named);
        let end = self.now();
        let mut state = self.state();
        let devices = own_devices(step, &state.vars);
        state.timeline.push(TimelineEntry {
            step: step.id,
            kind: step.kind.name(),
            action,
            line: step.location.line,
            start: started,
            duration: end - started,
            devices: devices.join(", "),
            iteration: iteration_words(),
        });
    }

    pub(super) fn log(&self, step: u32, text: String) {
        let time = self.now();
        self.observe(|| RunEvent::Log { time, step, text: text.clone() });
        self.state().logs.push(LogEntry { time, step, text });
    }

    /// Tells the observer, if there is one, what just happened.
    pub(super) fn observe(&self, event: impl FnOnce() -> RunEvent) {
        if let Some(observer) = &self.options.observer {
            observer.0.event(&event());
        }
    }

    pub(super) async fn step_once(&self, step: &Step) -> Result<(), Outcome> {
        match &step.kind {
            StepKind::Repeat { count, body } => {
                let n = match self.eval(count).map_err(Outcome::Here)? {
                    RtValue::Count(n) => n,
                    other => return Err(Outcome::Here(ExecError::Type(format!("`repeat` needs a count, not {}", other.describe())))),
                };
                for k in 1..=n {
                    let marks = || vec![Iteration::Repeat { n: k, of: Some(n) }];
                    iteration(self.options.timeline, marks, self.block(body)).await.map_err(Outcome::Nested)?;
                }
                Ok(())
            }
            StepKind::RepeatUntil { condition, body } => {
                for k in 1..=self.options.max_iterations {
                    let marks = || vec![Iteration::Repeat { n: k, of: None }];
                    iteration(self.options.timeline, marks, self.block(body)).await.map_err(Outcome::Nested)?;
                    match self.eval(condition).map_err(Outcome::Here)? {
                        RtValue::Bool(true) => return Ok(()),
                        RtValue::Bool(false) => {}
                        other => return Err(Outcome::Here(ExecError::Type(format!("the condition is {}, not a bool", other.describe())))),
                    }
                }
                Err(Outcome::Here(ExecError::Bound(format!("the loop did not end after {} iterations", self.options.max_iterations))))
            }
            StepKind::ForEach { var, index, list, body } => {
                let items = match self.eval(list).map_err(Outcome::Here)? {
                    RtValue::List(items) => items,
                    other => return Err(Outcome::Here(ExecError::Type(format!("`for` needs a list, not {}", other.describe())))),
                };
                let mut bound = vec![(var.clone(), self.state().vars.get(var).cloned())];
                if let Some(index) = index {
                    bound.push((index.clone(), self.state().vars.get(index).cloned()));
                }
                let mut result = Ok(());
                let of = items.len() as u64;
                for (i, item) in (0u64..).zip(items) {
                    let element = self.options.timeline.then(|| element_words(&item));
                    let marks = || {
                        let mut marks = Vec::new();
                        if let Some(index) = index {
                            marks.push(Iteration::Bound { var: index.clone(), value: i.to_string() });
                        }
                        match element.flatten() {
                            Some(value) => marks.push(Iteration::Bound { var: var.clone(), value }),
                            // With an index, the index says which element it is.
                            None if index.is_none() => marks.push(Iteration::Element { var: var.clone(), n: i + 1, of }),
                            None => {}
                        }
                        marks
                    };
                    touch(Access::Write, || Resource::Var(var.clone()));
                    self.state().vars.insert(var.clone(), item);
                    if let Some(index) = index {
                        touch(Access::Write, || Resource::Var(index.clone()));
                        self.state().vars.insert(index.clone(), RtValue::Count(i));
                    }
                    let run = iteration(self.options.timeline, marks, self.block(body)).await;
                    if let Err(f) = run {
                        result = Err(Outcome::Nested(f));
                        break;
                    }
                }
                self.restore(bound);
                result
            }
            StepKind::ForRange { var, start, end, inclusive, body } => {
                let bound = |e| match self.eval(e).map_err(Outcome::Here)? {
                    RtValue::Count(n) => Ok(n),
                    other => Err(Outcome::Here(ExecError::Type(format!("a range's bounds are counts, not {}", other.describe())))),
                };
                let (first, last) = (bound(start)?, bound(end)?);
                // `first..last` stops before `last`; `first..=last` takes it too. An empty range
                // runs nothing; each iteration of a body takes steps from the run's budget, and
                // an empty body does nothing however often it runs (so it is not run at all:
                // `0..=u64::MAX` of nothing must not spin).
                let end = if *inclusive { Some(last) } else { last.checked_sub(1) };
                #[allow(clippy::reversed_empty_ranges)]
                let values = match end {
                    Some(end) if !body.is_empty() => first..=end,
                    _ => 1..=0,
                };
                let previous = self.state().vars.get(var).cloned();
                let mut result = Ok(());
                for i in values {
                    touch(Access::Write, || Resource::Var(var.clone()));
                    self.state().vars.insert(var.clone(), RtValue::Count(i));
                    let marks = || vec![Iteration::Bound { var: var.clone(), value: i.to_string() }];
                    if let Err(f) = iteration(self.options.timeline, marks, self.block(body)).await {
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
            StepKind::Let { .. }
            | StepKind::Log { .. }
            | StepKind::Assert { .. }
            | StepKind::Wait { .. }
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
            | StepKind::Measure { .. }
            | StepKind::Abort { .. } => self.device_step(step).await.map_err(Outcome::Here),
        }
    }
}

pub(super) enum Outcome {
    Here(ExecError),
    Nested(Box<Failure>),
}

impl Outcome {
    pub(super) fn reason(&self) -> String {
        match self {
            Outcome::Here(error) => error.reason(),
            Outcome::Nested(failure) => failure.reason.clone(),
        }
    }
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

/// The devices a step uses as its own; those it only reads (the base under an arm) are not.
fn own_devices(step: &Step, vars: &std::collections::HashMap<String, RtValue>) -> Vec<String> {
    step.resources
        .iter()
        .filter(|r| !step.reads.contains(r))
        .filter_map(|r| match r {
            Resource::Arm(a) | Resource::Base(a) | Resource::Camera(a) | Resource::Scanner(a) => Some(a.clone()),
            Resource::Station(StationRef::Name(s)) => Some(s.clone()),
            Resource::Station(StationRef::Var(v)) => match vars.get(v) {
                Some(RtValue::Entity { name, .. }) => Some(name.clone()),
                _ => None,
            },
            Resource::Frames(_) | Resource::Zone(_) | Resource::Var(_) => None,
        })
        .collect()
}
