//! `labflow run`: a protocol on the cell a cell file describes.
//!
//! In order, and stopping at the first that fails with nothing moved: the protocol checked and
//! planned (never unchecked), the cell file read against its lab, every real device connected,
//! each one's state surveyed (remote control, enabled, no active fault), what will move printed,
//! the person's confirmation (`--yes` to skip it), the devices made ready (power on, brakes,
//! grippers), the run. Ctrl-C, a refused command, a device's fault or a lost connection stops
//! every device and names the step and its source line.

use crate::cli::{aborted, checked_plan, parse_params, PlanRequest, EXIT_ABORTED, EXIT_ERRORS, EXIT_OK, EXIT_USAGE};
use crate::dry_run::clock;
use crate::output::{errln, out, outln};
use crate::render::Style;
use labflow_drivers::sim::SimConfig;
use labflow_runtime::cell::{Cell, CellRun, Readiness};
use labflow_runtime::exec::{Cancel, ExecOptions};
use serde::Serialize;
use std::fmt::Write as _;
use std::io::{BufRead, IsTerminal};
use std::path::Path;
use std::sync::atomic::Ordering;
use std::sync::Arc;

/// The `format` of `labflow run --format json`: `protocol`, `devices` (each real device's
/// state before the run), `run` (the executor's report, as a dry-run's), `world` (what the
/// simulated devices saw), `success`.
/// Version 2: as `labflow-dry-run/3`, the timeline is in the order the steps started and each
/// entry says its `action` (`sealer.run`) and the iterations of every loop around it.
pub const FORMAT: &str = "labflow-run/2";

pub struct RunRequest {
    pub protocol: Option<String>,
    pub params: Vec<String>,
    pub yes: bool,
    pub seed: u64,
    /// How many times faster than the real ones the simulated devices act.
    pub simulated_speed: f64,
    /// Where to record: `None` records nothing, `Some(None)` the default path
    /// ([`crate::recording::default_path`]).
    pub record: Option<Option<std::path::PathBuf>>,
    /// `--live`: the port to serve the run on.
    pub live: Option<u16>,
    /// Where to journal (beside the recording by default, even when nothing is recorded), or
    /// the journal of the run this one resumes.
    pub journal: crate::journaling::JournalMode,
    pub json: bool,
}

#[derive(Serialize)]
struct RunJson<'a> {
    format: &'static str,
    protocol: &'a str,
    devices: Vec<DeviceJson>,
    run: &'a labflow_runtime::exec::RunReport,
    world: &'a labflow_drivers::sim::SimReport,
    success: bool,
}

#[derive(Serialize)]
struct DeviceJson {
    device: String,
    driver: &'static str,
    address: String,
    state: String,
}

pub fn run(file: &Path, cell: &Path, request: RunRequest, style: Style) -> i32 {
    let cell_path = cell;
    if !(request.simulated_speed.is_finite() && request.simulated_speed > 0.0 && request.simulated_speed <= 1000.0) {
        errln!("error: --simulated-speed takes a factor over 0 and at most 1000, not {}", request.simulated_speed);
        return EXIT_USAGE;
    }
    let pairs = match parse_params(&request.params) {
        Ok(p) => p,
        Err(e) => {
            errln!("error: {e}");
            return EXIT_USAGE;
        }
    };
    let plan_request = PlanRequest { protocol: request.protocol.as_deref(), params: &request.params, allow_unchecked: false };
    // A resumed run goes on with the plan it began with, whatever the file says now.
    let plan = match request.journal.plan() {
        Some(plan) => plan.clone(),
        None => match checked_plan(file, &plan_request, &pairs, style, "nothing moved") {
            Ok((_, plan)) => plan,
            Err(code) => return code,
        },
    };
    let cell_file = match crate::cells::read_cell(cell, &plan.lab) {
        Ok(c) => c,
        Err(code) => return code,
    };
    let Some(runtime) = crate::cells::runtime() else { return EXIT_USAGE };
    runtime.block_on(async {
        let sim = SimConfig { seed: request.seed, time_scale: request.simulated_speed, ..SimConfig::default() };
        let connected = Cell::connect(&plan.lab, &cell_file, sim.clone()).await;
        let mut cell = match connected {
            Ok(cell) => cell,
            Err(failures) => {
                for (device, error) in &failures {
                    errln!("error: {device}: {error}");
                }
                errln!("{}: {} device(s) could not be reached; nothing moved", cell.display(), failures.len());
                return EXIT_ERRORS;
            }
        };
        let base = file.parent().unwrap_or(Path::new("."));
        match crate::cameras::open_all(&plan.lab, &cell_file, base).await {
            Ok(cameras) => {
                for c in cameras {
                    cell.drive_camera(&c.name, c.driver, c.address, c.state, c.camera, c.vision);
                }
            }
            Err(failures) => {
                for (camera, why) in &failures {
                    errln!("error: camera {camera}: {why}");
                }
                errln!("{}: {} camera(s) could not be opened; nothing moved", cell_path.display(), failures.len());
                return EXIT_ERRORS;
            }
        }
        let survey = cell.survey().await;
        errln!("{}", describe(&plan, &cell, &survey, cell_file.devices.iter().map(|d| d.name.as_str())));
        if survey.iter().any(|r| r.blocked.is_some()) {
            errln!("not started: a device is not ready (above); nothing moved");
            return EXIT_ERRORS;
        }
        if !request.yes && !confirmed() {
            return EXIT_USAGE;
        }
        let cancel = Arc::new(Cancel::new());
        let interrupt = cancel.clone();
        tokio::spawn(async move {
            if tokio::signal::ctrl_c().await.is_ok() {
                interrupt.cancel("interrupted (Ctrl-C)");
            }
        });
        // Making the devices ready moves them (brakes, fingers): Ctrl-C stops that too.
        let ready = tokio::select! {
            ready = cell.prepare() => ready,
            _ = cancel.cancelled() => Err(("the run".to_string(), labflow_drivers::DriverError::Stopped)),
        };
        if let Err((device, error)) = ready {
            for (name, e) in cell.devices().stop_all().await {
                errln!("error: {name} could not be stopped: {e}");
            }
            errln!("error: {device}: {error}; the run did not start, and every device was stopped");
            return EXIT_ERRORS;
        }
        let default = crate::recording::default_path(cell_path, &plan.protocol);
        let recording = request.record.as_ref().map(|path| path.clone().unwrap_or_else(|| default.clone()));
        // Real devices keep their state: a resume never sends a step done again.
        let journal_path = labflow_runtime::journal::beside(recording.as_ref().unwrap_or(&default));
        let (journal, ask) = match request.journal.open(&plan, Some(journal_path), false) {
            Ok(opened) => opened,
            Err(e) => {
                errln!("error: {e}; the run did not start");
                return EXIT_USAGE;
            }
        };
        let recorder = match &recording {
            Some(path) => {
                let path = crate::journaling::free_beside(path);
                match crate::recording::start(&path, &plan, "run", file, Some(cell_path), &sim) {
                    Ok(recorder) => Some(recorder),
                    Err(e) => {
                        errln!("error: {e}; the run did not start (`--no-record` runs without a recording)");
                        return EXIT_USAGE;
                    }
                }
            }
            None if request.live.is_some() => match crate::recording::start_unrecorded(&plan, "run", file) {
                Ok(recorder) => Some(recorder),
                Err(e) => {
                    errln!("error: {e}; the run did not start");
                    return EXIT_USAGE;
                }
            },
            None => None,
        };
        // A real run plays at its own pace: `--live` only serves it.
        let live = match (&recorder, request.live) {
            (Some(recorder), Some(port)) => match crate::recording::serve(recorder, port) {
                Ok(server) => Some(server),
                Err(e) => {
                    errln!("error: {e}; the run did not start");
                    return EXIT_USAGE;
                }
            },
            _ => None,
        };
        let observer = recorder.clone().map(|r| labflow_runtime::exec::observe::Observer(r));
        // `--seed` seeds `random()` in script functions too, as in a dry-run (a replay uses it).
        let options = ExecOptions { cancel: Some(cancel.clone()), observer, journal, ask, seed: request.seed, ..ExecOptions::default() };
        let printer = (!request.json).then(|| tokio::spawn(progress(plan.clone(), cell.progress())));
        let result = cell.run(&plan, options).await;
        if let Some(printer) = printer {
            printer.abort();
        }
        if let Some(live) = live {
            live.stop();
        }
        if let Some(recorder) = &recorder {
            if let Err(e) = crate::recording::finish(recorder) {
                errln!("error: {e}");
            }
        }
        let success = result.run.failure.is_none();
        if request.json {
            let devices = survey
                .iter()
                .map(|r| DeviceJson { device: r.device.clone(), driver: r.driver, address: r.address.clone(), state: r.state.clone() })
                .collect();
            let json = RunJson { format: FORMAT, protocol: &plan.protocol, devices, run: &result.run, world: &result.world, success };
            outln!("{}", serde_json::to_string_pretty(&json).unwrap_or_default());
        } else {
            out!("{}", render(&result));
        }
        if success {
            EXIT_OK
        } else if aborted(&result.run) {
            EXIT_ABORTED
        } else {
            EXIT_ERRORS
        }
    })
}

/// What the run will do: each real device, its state and what making it ready does; the
/// simulated ones; the plan.
fn describe<'a>(plan: &labflow_check::plan::Plan, cell: &Cell, survey: &[Readiness], all: impl Iterator<Item = &'a str>) -> String {
    let mut out = String::new();
    let real = cell.real_devices();
    let _ = writeln!(out, "protocol `{}`: {} steps, on the cell `{}`", plan.protocol, plan.walk().len(), plan.lab.name);
    for r in survey {
        let _ = writeln!(out, "  {} ({} at {}): {}", r.device, r.driver, r.address, r.state);
        if let Some(limits) = cell.limits(&r.device) {
            let mut line = format!("    moves at most {:.0} mm/s, within {:.0} mm of its base", limits.max_speed.get(), limits.reach.get());
            if let Some(b) = limits.work_box {
                let _ = write!(
                    line,
                    ", inside ({:.0}, {:.0}, {:.0}) to ({:.0}, {:.0}, {:.0}) mm",
                    b.min[0].get(),
                    b.min[1].get(),
                    b.min[2].get(),
                    b.max[0].get(),
                    b.max[1].get(),
                    b.max[2].get()
                );
            }
            let _ = writeln!(out, "{line}");
        }
        for will in &r.will {
            let _ = writeln!(out, "    before the run: {will}");
        }
        if let Some(why) = &r.blocked {
            let _ = writeln!(out, "    NOT READY: {why}");
        }
    }
    let simulated: Vec<&str> = all.filter(|d| !real.iter().any(|r| r == d)).collect();
    if !simulated.is_empty() {
        let _ = writeln!(out, "  simulated: {}", simulated.join(", "));
    }
    if real.is_empty() {
        let _ = write!(out, "no device is real: nothing physical will move");
    } else {
        let _ = write!(out, "these will move: {}", real.join(", "));
    }
    out
}

/// Asks the person at the terminal; `false`, said, when there is none or they do not say yes.
fn confirmed() -> bool {
    if !std::io::stdin().is_terminal() {
        errln!("not started: nobody at a terminal to confirm; run with --yes to start without asking");
        return false;
    }
    eprint!("start the run? type `yes` to go on: ");
    let mut line = String::new();
    let answered = std::io::stdin().lock().read_line(&mut line).is_ok();
    if answered && line.trim().eq_ignore_ascii_case("yes") {
        true
    } else {
        errln!("not started; nothing moved");
        false
    }
}

/// Prints each step as it starts.
async fn progress(plan: labflow_check::plan::Plan, started: Arc<std::sync::atomic::AtomicU32>) {
    let steps = plan.walk();
    let mut last = 0;
    let mut tick = tokio::time::interval(std::time::Duration::from_millis(50));
    loop {
        tick.tick().await;
        let now = started.load(Ordering::Relaxed);
        if now != last && now != 0 {
            last = now;
            if let Some(step) = steps.iter().find(|s| s.id == now) {
                errln!("step {} ({}, line {})", step.id, step.kind.name(), step.location.line);
            }
        }
    }
}

fn render(result: &CellRun) -> String {
    let mut out = String::new();
    let run = &result.run;
    if !run.timeline.is_empty() {
        out.push_str(&crate::dry_run::timeline_table(&run.timeline));
        let _ = writeln!(out);
    }
    for log in &run.logs {
        let _ = writeln!(out, "[{}] step {}: {}", clock(log.time), log.step, log.text);
    }
    if run.retries > 0 || run.recovered > 0 {
        let _ = writeln!(out, "retries: {}, recovered failures: {}", run.retries, run.recovered);
    }
    match &run.failure {
        Some(f) => {
            // An `abort` is the protocol's own stop, not a failure.
            let head = if f.failure == labflow_runtime::exec::FailureKind::Aborted { "STOPPED" } else { "FAILED" };
            let _ = writeln!(
                out,
                "{head} at step {} (`{}`, {}:{}): {}; every device was told to stop",
                f.step, f.kind, f.location.file, f.location.line, f.reason
            );
            for s in &run.stop_failures {
                let _ = writeln!(out, "  NOT STOPPED: {s}");
            }
        }
        None => {
            let _ = writeln!(out, "done in {} ({} steps)", clock(run.duration), run.steps);
        }
    }
    out
}
