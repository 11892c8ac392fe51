//! `labflow new NAME`: the starter project checks with no warnings, dry-runs, is in the
//! formatter's layout, its cell file reads against its lab, and nothing is written over.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn labflow(args: &[&str], dir: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_labflow")).args(args).current_dir(dir).env("NO_COLOR", "1").output().expect("labflow runs")
}

/// A folder of this test's own, emptied.
fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("labflow-new-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("a folder");
    dir
}

fn said(out: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr))
}

#[test]
fn a_new_project_checks_clean_dry_runs_and_is_formatted() {
    let dir = temp_dir("clean");
    let out = labflow(&["new", "plates"], &dir);
    assert_eq!(out.status.code(), Some(0), "{}", said(&out));
    let project = dir.join("plates");
    for file in ["protocol.lab", "cell.toml", "README.md", "simulator.password"] {
        assert!(project.join(file).is_file(), "{file}");
    }
    assert!(project.join("calib").is_dir());
    assert_eq!(std::fs::read_dir(project.join("calib")).expect("calib").count(), 0);
    let protocol = std::fs::read_to_string(project.join("protocol.lab")).expect("the protocol");
    assert!(protocol.contains("lab plates_cell {") && protocol.contains("protocol plates("), "{protocol}");
    assert!(!protocol.contains("{{name}}"));

    let check = labflow(&["check", "protocol.lab"], &project);
    assert_eq!(check.status.code(), Some(0), "{}", said(&check));
    assert!(String::from_utf8_lossy(&check.stderr).contains("protocol.lab: no problems"), "{}", said(&check));

    let dry = labflow(&["dry-run", "protocol.lab", "--format", "json"], &project);
    assert_eq!(dry.status.code(), Some(0), "{}", said(&dry));
    let report: serde_json::Value = serde_json::from_slice(&dry.stdout).expect("JSON");
    assert_eq!(report["success"], true, "{report:#}");
    // Two plates, each placed in the sealer and back in the rack.
    assert_eq!(report["world"]["placements"].as_array().map(Vec::len), Some(2), "{report:#}");
    let timeline = report["run"]["timeline"].as_array().expect("a timeline");
    for action in ["localize sealer", "sealer.run", "pick plate from rack with arm1"] {
        assert!(timeline.iter().any(|e| e["action"] == action), "{action}: {timeline:#?}");
    }

    let fmt = labflow(&["fmt", "--check", "protocol.lab"], &project);
    assert_eq!(fmt.status.code(), Some(0), "{}", said(&fmt));
    assert!(fmt.stdout.is_empty(), "{}", said(&fmt));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_cell_file_reads_against_the_lab() {
    let dir = temp_dir("cell");
    let out = labflow(&["new", "cell_one"], &dir);
    assert_eq!(out.status.code(), Some(0), "{}", said(&out));
    let project = dir.join("cell_one");
    let checked = labflow_check::check_file(&project.join("protocol.lab"), &labflow_check::loader::DiskFileSystem).expect("reads");
    assert_eq!(checked.errors() + checked.warnings(), 0);
    let text = std::fs::read_to_string(project.join("cell.toml")).expect("the cell file");
    // As `labflow simulate` reads it: the simulator makes the certificate the file names.
    let options = labflow_drivers::cellfile::ReadOptions { dir: project.clone(), need_certificates: false };
    let cell = labflow_drivers::cellfile::read_with(&text, &checked.lab, &options);
    assert!(cell.is_ok(), "{:?}", cell.err());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn nothing_is_written_over_and_a_bad_name_is_refused() {
    let dir = temp_dir("refuse");
    assert_eq!(labflow(&["new", "twice"], &dir).status.code(), Some(0));
    let protocol = dir.join("twice/protocol.lab");
    std::fs::write(&protocol, "// mine\n").expect("writes");
    let again = labflow(&["new", "twice"], &dir);
    assert_eq!(again.status.code(), Some(2));
    assert!(said(&again).contains("exists and is not empty"), "{}", said(&again));
    assert_eq!(std::fs::read_to_string(&protocol).expect("kept"), "// mine\n");
    // An empty folder is filled.
    std::fs::create_dir(dir.join("empty")).expect("a folder");
    assert_eq!(labflow(&["new", "empty"], &dir).status.code(), Some(0));
    // A file where the folder would go.
    std::fs::write(dir.join("afile"), "x").expect("writes");
    assert_eq!(labflow(&["new", "afile"], &dir).status.code(), Some(2));
    for bad in ["my-cell", "2cells", "repeat", "sealer"] {
        let out = labflow(&["new", bad], &dir);
        assert_eq!(out.status.code(), Some(2), "{bad}");
        assert!(said(&out).contains("cannot name a project"), "{bad}: {}", said(&out));
        assert!(!dir.join(bad).exists(), "{bad}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
