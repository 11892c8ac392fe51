//! The differential test of the checker's soundness, one case at a time: a random program
//! ([`super::random`]) through `check`, and when the checker finds it clean, through `plan` and a
//! dry-run in the exact simulated lab ([`SimConfig::exact`]: no noise, no faults). A clean
//! program must run without breaking anything the checker proves: the simulator's monitor must
//! see no violation, and the run must not stop for a reason the checker rules out.
//!
//! `tests/soundness.rs` runs a few thousand cases; its `LABFLOW_SOUNDNESS_CASES` and the
//! `soundness` benchmark run many more.

use crate::dryrun::{dry_run, DryRunOptions};
use crate::exec::{ExecOptions, Failure, FailureKind};
use labflow_check::generate::random::{self, Program, DYNAMIC};
use labflow_check::loader::FileSystem;
use labflow_drivers::error::DeviceFailure;
use labflow_drivers::sim::{SimConfig, Violation};
use std::path::Path;

/// Warnings that say the checker could not prove a property: a protocol with one is not claimed
/// to have it (near the edge of reach, out of reach at a station's nominal pose).
pub const DISCLAIMERS: [&str; 2] = ["W0502", "W0503"];

/// What one case showed.
#[derive(Clone, Debug, PartialEq)]
pub enum Verdict {
    /// The checker reported errors, or a warning that disclaims a proof: the program is not run.
    Rejected { codes: Vec<&'static str> },
    /// The checker found it clean, and the run kept every promise.
    Sound(Outcome),
    /// The checker found it clean, and the run broke a promise.
    Unsound(String),
}

/// How a sound run ended.
#[derive(Clone, Debug, PartialEq)]
pub enum Outcome {
    Completed,
    /// A device could not do what it was asked, which the checker does not promise (a marker out
    /// of the camera's view, a probe that met nothing, a part the gripper missed).
    Device(DeviceFailure, String),
    /// The limiter refused a target the checker could not place before the run (on a tool, a
    /// detection, a station with no nominal pose).
    UnclaimedRefusal,
    /// A value only the run knows could not be used (an index, a script's error).
    Mistake(String),
}

struct NoFiles;

impl FileSystem for NoFiles {
    fn read(&self, path: &Path) -> std::io::Result<String> {
        Err(std::io::Error::new(std::io::ErrorKind::NotFound, format!("{} is not here", path.display())))
    }
}

/// Generates the program of `seed` and judges it.
pub fn case(seed: u64) -> (Program, Verdict) {
    let program = random::program(seed);
    let verdict = judge(&program.source, seed);
    (program, verdict)
}

/// Checks a program and, when it is clean, runs it in the exact simulated lab with this seed.
pub fn judge(source: &str, seed: u64) -> Verdict {
    let checked = labflow_check::check("generated.lab", source, None, &NoFiles);
    let refusing: Vec<&'static str> =
        checked.diagnostics.iter().filter(|d| d.is_error() || DISCLAIMERS.contains(&d.code)).map(|d| d.code).collect();
    if !refusing.is_empty() {
        return Verdict::Rejected { codes: refusing };
    }
    let plan = match checked.plan(None, &[]) {
        Ok(plan) => plan,
        Err(e) => return Verdict::Unsound(format!("the checker found it clean, and it does not plan: {e}")),
    };
    // A bounded run: generated programs are short, so a run this long is stuck.
    let exec = ExecOptions { timeline: false, max_steps: 200_000, ..ExecOptions::default() };
    let run = dry_run(&plan, &DryRunOptions { sim: SimConfig::exact(seed), exec, ..DryRunOptions::default() });
    if let Some(first) = run.world.violations.first() {
        return Verdict::Unsound(format!("the monitor saw {}: {first:?}", violation_code(first)));
    }
    match &run.run.failure {
        None => Verdict::Sound(Outcome::Completed),
        Some(failure) => classify(source, failure),
    }
}

/// The checker's code for the property a violation breaks.
pub fn violation_code(violation: &Violation) -> &'static str {
    match violation {
        Violation::ReleasedNothing { .. } => "E0401",
        Violation::GrippedWhileHolding { .. } => "E0402",
        Violation::WrongItem { .. } => "E0403",
        Violation::InstrumentOrder { .. } => "E0404",
        Violation::NotDocked { .. } => "E0306",
    }
}

fn classify(source: &str, failure: &Failure) -> Verdict {
    let line = source.lines().nth(failure.location.line.saturating_sub(1)).unwrap_or_default();
    let unsound = |what: &str| Verdict::Unsound(format!("{what} at line {} ({}): {}", failure.location.line, line.trim(), failure.reason));
    match failure.failure {
        FailureKind::Device(device) => Verdict::Sound(Outcome::Device(device, format!("{} ({})", failure.reason, failure.kind))),
        FailureKind::Refused if line.contains(DYNAMIC) => Verdict::Sound(Outcome::UnclaimedRefusal),
        FailureKind::Refused => unsound("the limiter refused a target the checker placed"),
        FailureKind::Frame(_) => unsound("a frame the checker proves known and fresh was not"),
        FailureKind::Type => unsound("a value of a type or unit the checker rules out"),
        FailureKind::Bound => unsound("a bound the checker proves was broken"),
        FailureKind::Unsupported => unsound("a device was asked for what it does not have"),
        FailureKind::Mistake => Verdict::Sound(Outcome::Mistake(failure.reason.clone())),
        FailureKind::DeviceFault => unsound("a device reported a fault"),
        FailureKind::Cancelled => unsound("the run was cancelled"),
        // The generator writes no `abort`, so none can stop a run it made.
        FailureKind::Aborted => unsound("the run was aborted"),
    }
}
