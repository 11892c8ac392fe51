//! `labflow replay RUN.mcap`: a recorded run replayed on the simulated cell with the recording's
//! readings takes every decision the recording took, and says the same twice; an edited
//! protocol replayed against the recording shows exactly the decisions the edit changed; a
//! failure the recorded run met is met again without its fault being injected; a recording cut
//! off or not one at all is told, not a panic.

use labflow_runtime::record::{self, Recording};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn labflow(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_labflow")).args(args).env("NO_COLOR", "1").output().expect("labflow runs")
}

fn temp_dir() -> PathBuf {
    let dir = std::env::temp_dir().join(format!("labflow-replay-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

fn s(path: &Path) -> &str {
    path.to_str().expect("utf-8")
}

/// Records a dry-run of `protocol` with `extra` flags into `name` in the temp dir.
fn recorded(protocol: &str, name: &str, extra: &[&str]) -> (PathBuf, Recording) {
    let path = temp_dir().join(name);
    let _ = std::fs::remove_file(&path);
    let _ = std::fs::remove_file(path.with_extension("journal"));
    let mut args = vec!["dry-run", protocol, "--record", s(&path), "--no-timeline"];
    args.extend_from_slice(extra);
    let out = labflow(&args);
    assert!(matches!(out.status.code(), Some(0 | 1)), "{}", String::from_utf8_lossy(&out.stderr));
    let recording = record::read(&std::fs::read(&path).expect("recorded")).expect("an MCAP file");
    (path, recording)
}

fn replay_json(path: &Path, extra: &[&str]) -> (Option<i32>, Value) {
    let mut args = vec!["replay", s(path), "--format", "json"];
    args.extend_from_slice(extra);
    let out = labflow(&args);
    let json = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&out.stderr)));
    (out.status.code(), json)
}

#[test]
fn each_example_replayed_takes_every_decision_it_took_and_says_so_twice_alike() {
    for (protocol, name) in
        [("protocols/cmc.lab", "cmc.mcap"), ("protocols/qr_sort.lab", "qr.mcap"), ("protocols/scanner_pick.lab", "scanner.mcap")]
    {
        let (path, recording) = recorded(protocol, name, &[]);
        assert!(!recording.readings.is_empty(), "{protocol}: no readings recorded");
        let first = labflow(&["replay", s(&path)]);
        let second = labflow(&["replay", s(&path)]);
        assert_eq!(first.status.code(), Some(0), "{protocol}: {}", String::from_utf8_lossy(&first.stdout));
        assert_eq!(first.stdout, second.stdout, "{protocol}: two replays differ");
        assert!(String::from_utf8_lossy(&first.stdout).contains("every decision is the same"));

        let (code, json) = replay_json(&path, &[]);
        assert_eq!(code, Some(0));
        assert_eq!(json["format"], "labflow-replay/1");
        assert_eq!(json["differences"].as_array().map(Vec::len), Some(0));
        // Every reading the recording has was given to the step that asked for it, and no step
        // asked for one the recording lacks or ran against the simulator's outcome.
        assert_eq!(json["feed"]["used"].as_u64(), Some(recording.readings.len() as u64), "{protocol}: {:#}", json["feed"]);
        assert_eq!(json["feed"]["unrecorded"].as_array().map(Vec::len), Some(0), "{protocol}");
        assert_eq!(json["feed"]["overruled"].as_array().map(Vec::len), Some(0), "{protocol}");
        let ended = recording.steps.iter().filter(|s| s.end.is_some()).count() as u64;
        assert_eq!(json["recorded_decisions"].as_u64(), Some(ended));
        assert_eq!(json["replayed_decisions"].as_u64(), Some(ended));
    }
}

#[test]
fn an_edited_protocol_replayed_shows_the_decisions_the_edit_changed() {
    let (path, recording) = recorded("protocols/qr_sort.lab", "qr-edit.mcap", &[]);
    // The bins "A" and "B" trade places; every part that went to one of them goes to the other.
    let source = std::fs::read_to_string("protocols/qr_sort.lab").expect("readable");
    let (a, b) = ("\"A\": pose(x: 60 mm, y: 280 mm", "\"B\": pose(x: 160 mm, y: 280 mm");
    assert!(source.contains(a) && source.contains(b));
    let edited = source.replace(a, "\"A\": pose(x: TMP mm, y: 280 mm").replace(b, "\"B\": pose(x: 60 mm, y: 280 mm").replace("TMP", "160");
    let dir = Path::new("protocols");
    let edited_path = dir.join(format!("qr_sort-edited-{}.lab", std::process::id()));
    std::fs::write(&edited_path, edited).expect("written");
    let (code, json) = replay_json(&path, &["--with", s(&edited_path)]);
    let _ = std::fs::remove_file(&edited_path);

    // The recorded places into A or B, from the recording's own placements (mg's base is
    // `world`'s origin, so a bin's pose is its world pose).
    let into_a_or_b = recording
        .placements
        .iter()
        .filter(|p| p.kind == "place" && (p.target[1] - 280.0).abs() < 1e-6 && [60.0, 160.0].iter().any(|x| (p.target[0] - x).abs() < 1e-6))
        .count();
    assert!(into_a_or_b > 0);
    assert_eq!(code, Some(1));
    let differences = json["differences"].as_array().expect("differences");
    assert_eq!(differences.len(), into_a_or_b, "{json:#}");
    for d in differences {
        let (was, now) = (&d["recorded"], &d["replayed"]);
        assert_eq!((was["kind"].as_str(), now["kind"].as_str()), (Some("place"), Some("place")), "{d:#}");
        assert_eq!(was["line"], now["line"]);
        let (was, now) = (was["what"].as_str().unwrap_or(""), now["what"].as_str().unwrap_or(""));
        assert!(
            was.contains("(60.0, 280.0,") && now.contains("(160.0, 280.0,")
                || was.contains("(160.0, 280.0,") && now.contains("(60.0, 280.0,"),
            "{was} → {now}"
        );
    }
}

#[test]
fn a_failure_the_recorded_run_met_is_met_again_without_its_fault() {
    let (path, recording) = recorded("protocols/qr_sort.lab", "qr-fault.mcap", &["--fault", "grasp-lost@n=3"]);
    assert!(recording.readings.iter().any(|r| r.failure.as_deref() == Some("grasp-lost")), "the fault was met");
    let (code, json) = replay_json(&path, &[]);
    assert_eq!(code, Some(0), "{json:#}");
    assert_eq!(json["differences"].as_array().map(Vec::len), Some(0));
    // The replayed run failed where the recorded one did: its failure was the recording's.
    let recorded_failed = recording.steps.iter().filter(|s| s.outcome.as_deref() == Some("failed")).count();
    assert!(recorded_failed > 0);
}

#[test]
fn a_cut_off_recording_or_a_foreign_file_is_told() {
    let (path, _) = recorded("protocols/cmc.lab", "cmc-cut.mcap", &[]);
    let bytes = std::fs::read(&path).expect("recorded");
    let cut = path.with_file_name("cmc-cut-half.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).expect("written");
    let out = labflow(&["replay", s(&cut)]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(matches!(out.status.code(), Some(0 | 1)), "{stdout}{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("cut off"), "{stdout}");

    let foreign = path.with_file_name("not-a-recording.mcap");
    std::fs::write(&foreign, b"plate reader log, not a recording\n").expect("written");
    let out = labflow(&["replay", s(&foreign)]);
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("not-a-recording.mcap") && stderr.contains("not a labflow recording"), "{stderr}");
    let out = labflow(&["replay", s(&path.with_file_name("missing.mcap"))]);
    assert_eq!(out.status.code(), Some(2));
}
