//! Journals and `labflow resume`: a dry-run killed with SIGKILL at seeded random moments (when
//! its journal reaches a seeded random length) and resumed (killed again, sometimes, while it
//! resumes) does every journaled step run exactly once, the same ones an uninterrupted run does,
//! and ends with the same result.
//!
//! The suite kills at `LABFLOW_KILL_POINTS` moments (8 by default); the soak of the issue is
//! `LABFLOW_KILL_POINTS=1000 cargo test --release --test resume` (`make soak-resume`).

use labflow_runtime::journal::{self, Record};
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn labflow(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_labflow")).args(args).env("NO_COLOR", "1").output().expect("labflow runs")
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("labflow-resume-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

/// Every step run the journal says is done, and how many times.
fn done(path: &Path) -> BTreeMap<(u32, u64), usize> {
    let mut done = BTreeMap::new();
    for record in journal::read(path).expect("a journal").records {
        if let Record::Done { step, occurrence, .. } = record {
            *done.entry((step, occurrence)).or_insert(0) += 1;
        }
    }
    done
}

/// The arguments of a journaled dry-run of `protocol` (with `params`).
fn args(protocol: &str, params: &[&str], journal: &Path) -> Vec<String> {
    let mut args = vec!["dry-run".to_string(), format!("protocols/{protocol}.lab")];
    for p in params {
        args.extend(["--param".to_string(), p.to_string()]);
    }
    args.extend(["--journal".to_string(), journal.display().to_string(), "--format".to_string(), "json".to_string()]);
    args
}

/// Starts `labflow ARGS` and kills it with SIGKILL once `journal` has reached `size` bytes,
/// unless it ended first; says whether it was killed.
fn kill_at(args: &[String], journal: &Path, size: u64) -> bool {
    let mut child = Command::new(env!("CARGO_BIN_EXE_labflow"))
        .args(args)
        .env("NO_COLOR", "1")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("labflow runs");
    let deadline = Instant::now() + Duration::from_secs(120);
    while std::fs::metadata(journal).map_or(0, |m| m.len()) < size && Instant::now() < deadline {
        if child.try_wait().expect("waits").is_some() {
            return false;
        }
        std::thread::sleep(Duration::from_micros(200));
    }
    let killed = child.try_wait().expect("waits").is_none();
    child.kill().ok();
    child.wait().expect("reaped");
    killed
}

/// The length of a journal's header record, and of the whole file.
fn lengths(path: &Path) -> (u64, u64) {
    let bytes = std::fs::read(path).expect("a journal");
    let header = u32::from_le_bytes([bytes[0], bytes[1], bytes[2], bytes[3]]) as u64 + 8;
    (header, bytes.len() as u64)
}

/// A small seeded generator (xorshift64*), so the kill points repeat.
struct Points(u64);

impl Points {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// The result JSON of a dry-run, without what says where it ran.
fn result(out: &Output) -> Value {
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("json")
}

fn soak(protocol: &str, params: &[&str], points: usize, seed: u64) {
    let dir = temp_dir(protocol);
    let full_journal = dir.join("full.journal");
    let started = Instant::now();
    let full = result(&labflow(&args(protocol, params, &full_journal).iter().map(String::as_str).collect::<Vec<_>>()));
    let took = started.elapsed();
    let full_done = done(&full_journal);
    assert!(full_done.len() > 10, "{full_done:?}");
    assert!(full_done.values().all(|n| *n == 1));
    eprintln!("{protocol}: {} journaled step runs, {took:?} uninterrupted", full_done.len());

    // Each point is a moment in the run, as a length of its journal: anywhere from before its
    // header is whole to after its last record.
    let (header_len, full_len) = lengths(&full_journal);
    let mut random = Points(seed);
    let (mut killed, mut before_start, mut twice) = (0, 0, 0);
    for point in 0..points {
        let journal = dir.join(format!("killed-{point}.journal"));
        let at = if point == 0 { header_len / 2 } else { header_len + ((full_len - header_len) as f64 * random.next()) as u64 };
        let was_killed = kill_at(&args(protocol, params, &journal), &journal, at);
        killed += usize::from(was_killed);
        let header = journal::read(&journal);
        if header.is_err() {
            // Killed before the journal's header was on disk: nothing began.
            assert!(was_killed, "{header:?}");
            before_start += 1;
            continue;
        }
        let resume = ["resume".to_string(), journal.display().to_string()];
        // Every third point is killed again while it resumes, a little further on.
        if point % 3 == 2 {
            let further = lengths(&journal).1 + ((full_len - header_len) as f64 * random.next() / 4.0) as u64;
            twice += usize::from(kill_at(&resume, &journal, further));
        }
        let out = labflow(&resume.iter().map(String::as_str).collect::<Vec<_>>());
        let stderr = String::from_utf8_lossy(&out.stderr);
        if was_killed && !stderr.contains("nothing to resume") {
            let resumed = result(&out);
            assert_eq!(resumed, full, "point {point} (at {at} bytes): the resumed run ended differently");
        }
        let resumed_done = done(&journal);
        let repeated: Vec<_> = resumed_done.iter().filter(|(_, n)| **n > 1).collect();
        assert!(repeated.is_empty(), "point {point} (at {at} bytes): done twice: {repeated:?}");
        assert_eq!(
            resumed_done.keys().collect::<Vec<_>>(),
            full_done.keys().collect::<Vec<_>>(),
            "point {point} (at {at} bytes): the step runs done differ from an uninterrupted run's"
        );
    }
    eprintln!(
        "{protocol}: {points} points, {killed} killed ({before_start} before the journal began), {twice} killed again while resuming"
    );
    assert!(killed > points / 2, "most points fall inside the run");
    let _ = std::fs::remove_dir_all(&dir);
}

fn points() -> usize {
    std::env::var("LABFLOW_KILL_POINTS").ok().and_then(|n| n.parse().ok()).unwrap_or(8)
}

#[test]
fn a_dry_run_killed_at_random_moments_and_resumed_does_every_step_once() {
    soak("cmc", &["cycles=2"], points(), 0x5eed_0001);
}

#[test]
fn the_other_examples_resume_too() {
    for protocol in ["scanner_pick", "qr_sort"] {
        soak(protocol, &[], points().div_ceil(4), 0x5eed_0002);
    }
}

#[test]
fn a_finished_run_has_nothing_to_resume_and_a_missing_journal_is_a_clear_error() {
    let dir = temp_dir("finished");
    let path = dir.join("run.journal");
    let out = labflow(&args("scanner_pick", &[], &path).iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(out.status.code(), Some(0));
    assert!(String::from_utf8_lossy(&out.stderr).contains("journaling to"));
    let again = labflow(&["resume", path.to_str().expect("utf-8")]);
    assert_eq!(again.status.code(), Some(0));
    assert!(String::from_utf8_lossy(&again.stderr).contains("nothing to resume"), "{}", String::from_utf8_lossy(&again.stderr));
    let missing = labflow(&["resume", dir.join("nope.journal").to_str().expect("utf-8")]);
    assert_eq!(missing.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&missing.stderr).contains("nope.journal"));
    // A journal is never written over.
    let twice = labflow(&args("scanner_pick", &[], &path).iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(twice.status.code(), Some(2), "{}", String::from_utf8_lossy(&twice.stderr));
    let _ = std::fs::remove_dir_all(&dir);
}
