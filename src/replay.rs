//! `labflow replay RUN.mcap`: runs a recorded run's plan again (or a protocol as it is now, with
//! `--with`) on the simulated cell, every step that measures or acts answered from the
//! recording's readings (`/results`: localizations, scans, scanner poses, instrument actions,
//! picks and places, with their failures), and says every decision that differs from the
//! recording's.
//!
//! A decision is a step run as the recording's `/steps` says it ended: the step in words with
//! what it resolved (the station, bin or pose a plate went to, the station localized, the
//! action of which instrument) and its outcome. Each subject's decisions (an arm's, a
//! station's, a zone's, a scanner's), in the order they ended, are lined up with the other
//! run's (Myers' difference) by their kind and outcome, so one step added or left out shows as
//! itself rather than as every step after it, and steps on two devices that ended in the other
//! order are no difference; two decisions lined up differ when they did different things (a
//! part placed into another bin).
//!
//! The simulated cell is the recorded run's (its configuration and seed, from the recording's
//! metadata: the parts lie where they lay, `random()` in script functions draws what it drew),
//! without its faults: a failure comes only from the recording. The simulator is
//! deterministic, so two replays of a recording say the same; what the devices found is the
//! recording's, never the simulator's (see `labflow_runtime::exec::feed`).

use crate::cli::{Format, EXIT_ERRORS, EXIT_OK, EXIT_USAGE};
use crate::output::{errln, out, outln};
use crate::render::Style;
use labflow_check::plan::Plan;
use labflow_drivers::sim::SimConfig;
use labflow_runtime::dryrun::{self, DryRunOptions};
use labflow_runtime::exec::feed::{Feed, FeedReport};
use labflow_runtime::exec::observe::{Observer, RunEvent, RunObserver, StepOutcome};
use labflow_runtime::record::Recording;
use serde::Serialize;
use std::collections::HashMap;
use std::fmt::Write;
use std::path::Path;
use std::sync::{Arc, Mutex};

/// The `format` of `replay --format json`.
pub const FORMAT: &str = "labflow-replay/1";

/// What `labflow replay` was asked.
pub(crate) struct ReplayRequest<'a> {
    /// A protocol file to replay instead of the recorded plan.
    pub(crate) with: Option<&'a Path>,
    /// Which protocol of it (the recorded one's name by default).
    pub(crate) protocol: Option<String>,
    pub(crate) params: &'a [String],
    pub(crate) format: Format,
}

/// One step run as it ended: what the replay compares.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Decision {
    pub step: u32,
    pub attempt: u64,
    pub line: usize,
    pub kind: String,
    /// The device or place it is counted by.
    pub subject: String,
    /// The step in words, with what it resolved.
    pub what: String,
    /// `done`, `failed` or `body-failed`.
    pub outcome: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub failure: Option<String>,
    /// When it ended, seconds of the run's clock.
    pub end: f64,
}

impl Decision {
    /// What lines two decisions up: the same kind of step on the same subject, ended the same
    /// way. Lined up, they are the same decision when they did the same (`what`).
    fn key(&self) -> (String, String, String, Option<String>) {
        (self.kind.clone(), self.subject.clone(), self.outcome.clone(), self.failure.clone())
    }
}

/// A decision of one run that the other did not take: the recording's, the replay's, or both
/// (the step at the same place in both sequences, taken differently).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Difference {
    pub recorded: Option<Decision>,
    pub replayed: Option<Decision>,
}

/// A replay's result (`--format json`).
#[derive(Debug, Serialize)]
pub struct Replayed {
    pub format: &'static str,
    pub recording: String,
    pub protocol: String,
    /// `recorded` (the plan the recording holds) or the protocol file given with `--with`.
    pub plan: String,
    pub recorded_decisions: usize,
    pub replayed_decisions: usize,
    pub differences: Vec<Difference>,
    pub feed: FeedReport,
    /// Why the replayed run stopped, if it did.
    pub failure: Option<String>,
}

/// Collects the replay's decisions.
#[derive(Default)]
struct Decisions {
    started: Mutex<HashMap<u32, (String, usize)>>,
    ended: Mutex<Vec<Decision>>,
}

impl RunObserver for Decisions {
    fn event(&self, event: &RunEvent) {
        match event {
            RunEvent::StepStarted { step, kind, line, .. } => {
                if let Ok(mut started) = self.started.lock() {
                    started.insert(*step, (kind.to_string(), *line));
                }
            }
            RunEvent::StepEnded { time, step, attempt, outcome, what, subject } => {
                let (kind, line) = self.started.lock().ok().and_then(|s| s.get(step).cloned()).unwrap_or_default();
                let failure = match outcome {
                    StepOutcome::Failed { failure, .. } => Some(failure.clone()),
                    StepOutcome::Done | StepOutcome::BodyFailed => None,
                };
                let outcome = outcome.name().to_string();
                let decision = Decision {
                    step: *step,
                    attempt: *attempt,
                    line,
                    kind,
                    subject: subject.clone(),
                    what: what.clone(),
                    outcome,
                    failure,
                    end: *time,
                };
                if let Ok(mut ended) = self.ended.lock() {
                    ended.push(decision);
                }
            }
            RunEvent::Log { .. }
            | RunEvent::Localized { .. }
            | RunEvent::ToolMoved { .. }
            | RunEvent::RoughPose { .. }
            | RunEvent::Contact { .. }
            | RunEvent::FineFit { .. }
            | RunEvent::Handled(_)
            | RunEvent::Reading(_) => {}
        }
    }
}

/// The recording's decisions, in the order its steps ended. A recording older than the steps'
/// words has none to compare, and says so.
fn recorded_decisions(recording: &Recording) -> Result<Vec<Decision>, String> {
    let mut ended: Vec<(usize, Decision)> = Vec::new();
    for step in &recording.steps {
        let (Some(end), Some(order), Some(outcome)) = (step.end, step.end_order, &step.outcome) else { continue };
        let Some(what) = &step.what else {
            return Err("the recording's steps do not say what they did (a recording older than `labflow replay`)".to_string());
        };
        ended.push((
            order,
            Decision {
                step: step.step,
                attempt: step.attempt,
                line: step.line,
                kind: step.kind.clone(),
                subject: step.subject.clone().unwrap_or_default(),
                what: what.clone(),
                outcome: outcome.clone(),
                failure: step.failure.clone(),
                end,
            },
        ));
    }
    // In the order the executor told their ends.
    ended.sort_by_key(|(order, _)| *order);
    Ok(ended.into_iter().map(|(_, d)| d).collect())
}

/// The decisions of one run that the other did not take. Each subject's decisions (an arm's,
/// a station's, a zone's; the steps of no device together) are lined up on their own, in the
/// order they ended: steps on different devices that ran at once may end in either order on a
/// real cell, and that is no decision. The differences are in the replay's order.
pub fn differences(recorded: &[Decision], replayed: &[Decision]) -> Vec<Difference> {
    use std::collections::BTreeMap;
    let mut lanes: BTreeMap<&str, (Vec<usize>, Vec<usize>)> = BTreeMap::new();
    for (i, d) in recorded.iter().enumerate() {
        lanes.entry(d.subject.as_str()).or_default().0.push(i);
    }
    for (i, d) in replayed.iter().enumerate() {
        lanes.entry(d.subject.as_str()).or_default().1.push(i);
    }
    let mut out: Vec<((usize, usize), Difference)> = Vec::new();
    for (was, now) in lanes.values() {
        let (a, b): (Vec<&Decision>, Vec<&Decision>) =
            (was.iter().map(|&i| &recorded[i]).collect(), now.iter().map(|&i| &replayed[i]).collect());
        // Where a difference goes among the others: at its replayed decision, else just after
        // the replayed decision before it in its lane.
        let at = |old: Option<usize>, new: Option<usize>| match (old, new) {
            (_, Some(n)) => (now[n], 0),
            (Some(o), None) => (if now.is_empty() { o } else { now[now.len().min(o).saturating_sub(1)] }, 1),
            (None, None) => (0, 0),
        };
        for (old, new) in lane_differences(&a, &b) {
            out.push((at(old, new), Difference { recorded: old.map(|o| a[o].clone()), replayed: new.map(|n| b[n].clone()) }));
        }
    }
    out.sort_by_key(|(key, _)| *key);
    out.into_iter().map(|(_, d)| d).collect()
}

/// One lane's differences, as index pairs into the recorded and the replayed decisions.
fn lane_differences(a: &[&Decision], b: &[&Decision]) -> Vec<(Option<usize>, Option<usize>)> {
    use similar::{capture_diff_slices, Algorithm, DiffOp};
    let (ka, kb): (Vec<_>, Vec<_>) = (a.iter().map(|d| d.key()).collect(), b.iter().map(|d| d.key()).collect());
    let mut out = Vec::new();
    for op in capture_diff_slices(Algorithm::Myers, &ka, &kb) {
        match op {
            DiffOp::Equal { old_index, new_index, len } => {
                out.extend(
                    (0..len).filter(|i| a[old_index + i].what != b[new_index + i].what).map(|i| (Some(old_index + i), Some(new_index + i))),
                );
            }
            DiffOp::Delete { old_index, old_len, .. } => out.extend((old_index..old_index + old_len).map(|o| (Some(o), None))),
            DiffOp::Insert { new_index, new_len, .. } => out.extend((new_index..new_index + new_len).map(|n| (None, Some(n)))),
            DiffOp::Replace { old_index, old_len, new_index, new_len } => {
                out.extend(
                    (0..old_len.max(new_len)).map(|i| ((i < old_len).then_some(old_index + i), (i < new_len).then_some(new_index + i))),
                );
            }
        }
    }
    out
}

/// The plan to replay: the recording's, or the protocol file given.
fn plan_of(recording: &Recording, request: &ReplayRequest, style: Style) -> Result<(Plan, String), i32> {
    match request.with {
        Some(file) => {
            let pairs = crate::cli::parse_params(request.params).map_err(|e| {
                errln!("error: {e}");
                EXIT_USAGE
            })?;
            let protocol = request.protocol.clone().or_else(|| recording.metadata.get("protocol").cloned());
            let plan_request = crate::cli::PlanRequest { protocol: protocol.as_deref(), params: request.params, allow_unchecked: false };
            let (_, plan) = crate::cli::checked_plan(file, &plan_request, &pairs, style, "nothing was replayed")?;
            Ok((plan, file.display().to_string()))
        }
        None => {
            if !request.params.is_empty() || request.protocol.is_some() {
                errln!("error: --protocol and --param take a protocol file: give it with --with FILE");
                return Err(EXIT_USAGE);
            }
            let Some(json) = &recording.plan_json else {
                errln!("error: the recording holds no plan (`plan.json`); give the protocol with --with FILE");
                return Err(EXIT_USAGE);
            };
            let plan: Plan = serde_json::from_str(json).map_err(|e| {
                errln!("error: the recording's plan does not read: {e}; give the protocol with --with FILE");
                EXIT_USAGE
            })?;
            Ok((plan, "recorded".to_string()))
        }
    }
}

/// `labflow replay RUN.mcap [--with FILE]`.
pub(crate) fn replay(path: &Path, request: ReplayRequest, style: Style) -> i32 {
    let recording = match crate::recording::open_labflow(path) {
        Ok(r) => r,
        Err(code) => return code,
    };
    let recorded = match recorded_decisions(&recording) {
        Ok(d) => d,
        Err(e) => {
            errln!("error: {}: {e}; nothing to compare with", path.display());
            return EXIT_USAGE;
        }
    };
    if recording.readings.is_empty() && !recording.steps.is_empty() {
        errln!("error: {}: the recording has no readings (`/results`), so there is nothing to feed a replay", path.display());
        return EXIT_USAGE;
    }
    let (plan, source) = match plan_of(&recording, &request, style) {
        Ok(p) => p,
        Err(code) => return code,
    };
    // The recorded run's simulated cell (its parts where they lay, its seed), without the
    // faults it was told to inject: every failure comes from the recording.
    let seed = recording.metadata.get("seed").and_then(|s| s.parse().ok()).unwrap_or(SimConfig::default().seed);
    let mut sim = recording
        .metadata
        .get("sim")
        .and_then(|json| serde_json::from_str::<SimConfig>(json).ok())
        .unwrap_or(SimConfig { seed, ..SimConfig::default() });
    sim.faults.clear();
    sim.time_scale = 1.0;
    let feed = Arc::new(Feed::new(recording.readings.iter().cloned()));
    let decisions = Arc::new(Decisions::default());
    let mut options = DryRunOptions { sim, ..DryRunOptions::default() };
    options.exec.feed = Some(feed.clone());
    options.exec.observer = Some(Observer(decisions.clone()));
    options.exec.timeline = false;
    let result = dryrun::dry_run(&plan, &options);
    let replayed = decisions.ended.lock().map(|d| d.clone()).unwrap_or_default();
    let differences = differences(&recorded, &replayed);
    let outcome = Replayed {
        format: FORMAT,
        recording: path.display().to_string(),
        protocol: plan.protocol.clone(),
        plan: source,
        recorded_decisions: recorded.len(),
        replayed_decisions: replayed.len(),
        differences,
        feed: feed.report(),
        failure: result.run.failure.as_ref().map(|f| format!("{} (line {})", f.reason, f.location.line)),
    };
    match request.format {
        Format::Json => outln!("{}", serde_json::to_string_pretty(&outcome).unwrap_or_default()),
        Format::Human => out!("{}", render(&outcome, recording.complete)),
    }
    if outcome.differences.is_empty() {
        EXIT_OK
    } else {
        EXIT_ERRORS
    }
}

fn decision_line(d: &Decision) -> String {
    let failure = d.failure.as_ref().map(|f| format!(" ({f})")).unwrap_or_default();
    format!("line {:>3}  {}  → {}{failure}", d.line, d.what, d.outcome)
}

/// The replay in words.
pub fn render(r: &Replayed, complete: bool) -> String {
    let mut out = String::new();
    let plan = if r.plan == "recorded" { "the recorded plan".to_string() } else { r.plan.clone() };
    let _ = writeln!(
        out,
        "replay of {} (protocol `{}`, {plan}) on the simulated cell, {} reading(s) fed from the recording",
        r.recording, r.protocol, r.feed.used
    );
    if !complete {
        let _ = writeln!(out, "  note: the recording was cut off; the replay goes on where it ends, on the simulator alone");
    }
    if r.differences.is_empty() {
        let _ =
            writeln!(out, "  every decision is the same: {} step run(s) recorded, {} replayed", r.recorded_decisions, r.replayed_decisions);
    } else {
        let _ = writeln!(
            out,
            "  {} decision(s) differ ({} step run(s) recorded, {} replayed):",
            r.differences.len(),
            r.recorded_decisions,
            r.replayed_decisions
        );
        for d in &r.differences {
            match (&d.recorded, &d.replayed) {
                (Some(a), Some(b)) => {
                    let _ = writeln!(out, "  - recorded  {}", decision_line(a));
                    let _ = writeln!(out, "  + replayed  {}", decision_line(b));
                }
                (Some(a), None) => {
                    let _ = writeln!(out, "  - recorded  {}   (not in the replay)", decision_line(a));
                }
                (None, Some(b)) => {
                    let _ = writeln!(out, "  + replayed  {}   (not in the recording)", decision_line(b));
                }
                (None, None) => {}
            }
        }
    }
    if !r.feed.unrecorded.is_empty() {
        let _ = writeln!(out, "  {} step run(s) had no reading in the recording and ran on the simulator alone:", r.feed.unrecorded.len());
        for n in &r.feed.unrecorded {
            let _ = writeln!(out, "    line {:>3}  {} {}", n.line, n.kind, n.subject);
        }
    }
    if !r.feed.overruled.is_empty() {
        let _ = writeln!(
            out,
            "  {} step run(s) failed on the simulator where the recording's were done (the recording's outcome was taken):",
            r.feed.overruled.len()
        );
        for n in &r.feed.overruled {
            let _ = writeln!(out, "    line {:>3}  {} {}: {}", n.line, n.kind, n.subject, n.reason);
        }
    }
    if !r.feed.unused.is_empty() {
        let unused: Vec<String> = r.feed.unused.iter().map(|(k, n)| format!("{k} ×{n}")).collect();
        let _ = writeln!(out, "  readings the replay never asked for: {}", unused.join(", "));
    }
    if let Some(failure) = &r.failure {
        let _ = writeln!(out, "  the replay stopped: {failure}");
    }
    out
}
