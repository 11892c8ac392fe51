//! Recordings on the command line: where `run` and `dry-run --record` write their MCAP file,
//! `--live` (the same messages served to Foxglove), and `labflow inspect`, which prints one
//! back. The recorder itself is `labflow_runtime::record`, the live server `labflow_runtime::live`.

use crate::output::{errln, out, outln};
use labflow_check::plan::Plan;
use labflow_drivers::sim::SimConfig;
use labflow_runtime::live::{self, LiveServer};
use labflow_runtime::record::{self, RecordSources, Recorder, Recording};
use std::fmt::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Starts recording a run of `plan` to `path` (making its directory) and says where on standard
/// error. The protocol's text and the cell file, when there is one, go into the recording.
pub fn start(
    path: &Path,
    plan: &Plan,
    command: &str,
    protocol: &Path,
    cell: Option<&Path>,
    sim: &SimConfig,
) -> Result<Arc<Recorder>, String> {
    let recorder = create(path, plan, command, protocol, cell, sim)?;
    errln!("recording to {}", path.display());
    Ok(recorder)
}

/// Starts recording a dry-run to a file nobody asked for (read once and removed: what
/// `dry-run --placements-csv` reads its table from), saying nothing.
pub fn start_quietly(path: &Path, plan: &Plan, command: &str, protocol: &Path, sim: &SimConfig) -> Result<Arc<Recorder>, String> {
    create(path, plan, command, protocol, None, sim)
}

fn create(path: &Path, plan: &Plan, command: &str, protocol: &Path, cell: Option<&Path>, sim: &SimConfig) -> Result<Arc<Recorder>, String> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| format!("recording {}: {e}", path.display()))?;
    }
    let start_unix_ns = now_unix_ns();
    let cell = match cell {
        Some(cell) => {
            let text = std::fs::read_to_string(cell).map_err(|e| format!("{}: {e}", cell.display()))?;
            let name = cell.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "cell.toml".to_string());
            Some((name, text))
        }
        None => None,
    };
    let sources = RecordSources {
        command: command.to_string(),
        protocol_text: std::fs::read_to_string(protocol).ok(),
        cell,
        start_unix_ns,
        seed: Some(sim.seed),
        sim: serde_json::to_string(sim).ok(),
    };
    Recorder::create(path, plan, &sources).map_err(|e| e.to_string())
}

/// A file name for such a recording in the system's temporary folder, unique to this process
/// and moment.
pub fn temporary_path() -> PathBuf {
    std::env::temp_dir().join(format!("labflow-{}-{}.mcap", std::process::id(), now_unix_ns()))
}

/// A recorder that writes no file, for `dry-run --live` without `--record`.
pub fn start_unrecorded(plan: &Plan, command: &str, protocol: &Path) -> Result<Arc<Recorder>, String> {
    let sources = RecordSources {
        command: command.to_string(),
        protocol_text: std::fs::read_to_string(protocol).ok(),
        cell: None,
        start_unix_ns: now_unix_ns(),
        seed: None,
        sim: None,
    };
    Recorder::unrecorded(plan, &sources).map_err(|e| e.to_string())
}

/// Serves a recorder's messages live (`--live`) and says where on standard error.
pub fn serve(recorder: &Recorder, port: u16) -> Result<LiveServer, String> {
    let server = live::serve(recorder, port).map_err(|e| e.to_string())?;
    errln!("live: open {} in Foxglove (Open connection, Foxglove WebSocket)", server.url());
    Ok(server)
}

fn now_unix_ns() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)).unwrap_or(0)
}

/// Closes a recording.
pub fn finish(recorder: &Recorder) -> Result<(), String> {
    recorder.finish().map_err(|e| e.to_string())
}

/// Where `labflow run` records by default: `runs/<protocol>-<UTC time>.mcap` beside the cell
/// file, e.g. `runs/cmc-20261217T002827Z.mcap`.
pub fn default_path(cell: &Path, protocol: &str) -> PathBuf {
    let dir = cell.parent().unwrap_or(Path::new("."));
    let seconds = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0);
    dir.join("runs").join(format!("{protocol}-{}.mcap", utc_stamp(seconds)))
}

/// `20261217T002827Z`: seconds from the Unix epoch as a compact UTC time.
pub fn utc_stamp(seconds: u64) -> String {
    let (days, rest) = (seconds / 86_400, seconds % 86_400);
    let (year, month, day) = civil_from_days(days as i64);
    format!("{year:04}{month:02}{day:02}T{:02}{:02}{:02}Z", rest / 3600, (rest / 60) % 60, rest % 60)
}

/// The Gregorian date of a day count from 1970-01-01 (Howard Hinnant's algorithm).
fn civil_from_days(days: i64) -> (i64, u32, u32) {
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let month = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    let year = yoe + era * 400 + i64::from(month <= 2);
    (year, month, day)
}

/// Reads a recording for `inspect` and `report`; says what is wrong on standard error and gives
/// the exit code: a file that cannot be read is a usage error, one that is not a recording an
/// error.
pub fn open(path: &Path) -> Result<Recording, i32> {
    let bytes = std::fs::read(path).map_err(|e| {
        errln!("error: {}: {e}", path.display());
        crate::cli::EXIT_USAGE
    })?;
    record::read(&bytes).map_err(|e| {
        errln!("error: {}: {e}", path.display());
        crate::cli::EXIT_ERRORS
    })
}

/// A recording labflow wrote, read: as [`open`], and an MCAP file without labflow's metadata
/// (someone else's, or not one at all) is an error.
pub fn open_labflow(path: &Path) -> Result<Recording, i32> {
    let recording = open(path)?;
    if recording.metadata.get("format").map(String::as_str) != Some(record::FORMAT) {
        errln!("error: {}: not a labflow recording (no `labflow` metadata of format {})", path.display(), record::FORMAT);
        return Err(crate::cli::EXIT_ERRORS);
    }
    Ok(recording)
}

/// `labflow inspect RUN.mcap`.
pub fn inspect(path: &Path, json: bool) -> i32 {
    let recording = match open(path) {
        Ok(r) => r,
        Err(code) => return code,
    };
    if json {
        outln!("{}", serde_json::to_string_pretty(&recording).unwrap_or_default());
    } else {
        out!("{}", render(&recording));
    }
    crate::cli::EXIT_OK
}

/// The summary `inspect` prints.
pub fn render(recording: &Recording) -> String {
    let mut out = String::new();
    let meta = |key: &str| recording.metadata.get(key).cloned().unwrap_or_else(|| "?".to_string());
    let start = recording.metadata.get("start_unix_ns").and_then(|s| s.parse::<u64>().ok()).map(|ns| utc_stamp(ns / 1_000_000_000));
    let _ = writeln!(out, "protocol: {} ({}), by `labflow {}`", meta("protocol"), meta("source"), meta("command"));
    let _ = writeln!(out, "start: {}", start.unwrap_or_else(|| "?".to_string()));
    let _ = writeln!(out, "duration: {}", crate::dry_run::clock(recording.duration));
    // As a run's report counts them: the attempts that ended done or failed here.
    let ended = recording.steps.iter().filter(|s| matches!(s.outcome.as_deref(), Some("done" | "failed"))).count();
    let retries = recording.steps.iter().filter(|s| s.attempt > 0).count();
    let _ = writeln!(out, "steps: {ended} ({} attempts, {retries} retries)", recording.steps.len());
    for step in &recording.steps {
        let outcome = match (&step.outcome, &step.failure) {
            (Some(_), Some(failure)) => format!("failed: {failure}: {}", step.reason.as_deref().unwrap_or("")),
            (Some(outcome), None) => outcome.clone(),
            (None, _) => "not ended".to_string(),
        };
        let attempt = if step.attempt > 0 { format!(" (retry {})", step.attempt) } else { String::new() };
        let took = step.end.map(|end| crate::dry_run::clock(end - step.start)).unwrap_or_default();
        let _ = writeln!(
            out,
            "  {:>9}  step {:>3} {:<13} line {:<4} {took:>8}  {outcome}{attempt}",
            crate::dry_run::clock(step.start),
            step.step,
            step.kind,
            step.line
        );
    }
    for failed in recording.steps.iter().filter(|s| s.failure.is_some()) {
        let _ = writeln!(
            out,
            "failure: step {} (`{}`, line {}): {}",
            failed.step,
            failed.kind,
            failed.line,
            failed.failure.as_deref().unwrap_or("")
        );
    }
    for l in &recording.localizations {
        let [x, y, z] = l.translation.map(|m| m * 1000.0);
        let _ = writeln!(out, "localized {} at {}: ({x:.1}, {y:.1}, {z:.1}) mm in {}", l.child, crate::dry_run::clock(l.time), l.parent);
    }
    let picks = recording.placements.iter().filter(|p| p.kind == "pick").count();
    if !recording.placements.is_empty() {
        let _ = writeln!(out, "placements: {} places, {picks} picks", recording.placements.len() - picks);
    }
    for p in &recording.placements {
        let [x, y, z, _] = p.target;
        let at = p.station.as_deref().map(|s| format!(" at {s}")).unwrap_or_default();
        let item = p.item.as_deref().map(|i| format!(" {i}")).unwrap_or_default();
        let truth = match &p.truth {
            Some(t) => {
                let mm = |v: Option<f64>| v.map(|v| format!("{v:+.2}")).unwrap_or_else(|| "?".to_string());
                let error = match (t.error_x, t.error_y, t.error_z) {
                    (Some(_), Some(_), _) => format!(
                        "  error ({}, {}, {}) mm, {} mm in plane{}",
                        mm(t.error_x),
                        mm(t.error_y),
                        mm(t.error_z),
                        t.position_error.map(|v| format!("{v:.2}")).unwrap_or_else(|| "?".to_string()),
                        t.angle_error.map(|v| format!(", {v:.2} deg")).unwrap_or_default(),
                    ),
                    _ => String::new(),
                };
                let judged = match (t.judged.as_str(), &t.at) {
                    ("placement", _) => String::new(),
                    ("pick", Some(what)) => format!(" ({what})"),
                    (judged, Some(seat)) => format!(" ({judged} at {seat})"),
                    (judged, None) => format!(" ({judged})"),
                };
                let within = match t.within_tolerance {
                    Some(false) => ", outside tolerance",
                    _ => "",
                };
                format!("{error}  {}{judged}{within}", t.outcome.as_deref().unwrap_or(""))
            }
            None => String::new(),
        };
        let failed = p.failure.as_ref().map(|f| format!("  failed: {f}: {}", p.reason.as_deref().unwrap_or(""))).unwrap_or_default();
        let _ = writeln!(
            out,
            "  {:>9}  {:<5} {}{item}{at} step {} ({x:.1}, {y:.1}, {z:.1}) mm {:>8}{truth}{failed}",
            crate::dry_run::clock(p.start),
            p.kind,
            p.arm,
            p.step,
            crate::dry_run::clock(p.duration)
        );
    }
    for fine in recording.localization_records.iter().filter(|r| r.stage == "fine") {
        let rms = fine.rms_residual_mm.unwrap_or(f64::NAN);
        let missed = fine.correction_mm.map(|c| format!(", the rough pose {c:.2} mm off")).unwrap_or_default();
        let contacts = fine.contacts.unwrap_or(0);
        let _ = writeln!(out, "  {} touched at {contacts} points: fit RMS {rms:.3} mm{missed}", fine.station);
    }
    let tools = recording.transforms.iter().filter(|t| t.child.ends_with(".tool")).count();
    let _ = writeln!(out, "tool poses: {tools}, touch contacts: {}, scene entities: {}", recording.contacts.len(), recording.scene.len());
    let _ = writeln!(out, "logs: {}", recording.logs.len());
    if !recording.complete {
        let why = recording.cut.as_deref().map(|c| format!(" ({c})")).unwrap_or_default();
        let _ = writeln!(out, "cut off: the recording ends before its summary{why}; read up to its last complete chunk");
    }
    out
}
