//! The command line: exit codes, output formats, files it cannot read.

use std::process::{Command, Output};

fn labflow(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_labflow")).args(args).env("NO_COLOR", "1").output().expect("labflow runs")
}

fn temp_file(name: &str, text: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("labflow-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join(name);
    std::fs::write(&path, text).expect("writable");
    path
}

#[test]
fn a_clean_file_exits_zero() {
    let out = labflow(&["check", "protocols/qr_sort.lab"]);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no problems"));
}

#[test]
fn errors_exit_one_and_render_with_their_code() {
    let out = labflow(&["check", "tests/fixtures/E0501.lab"]);
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("[E0501]") && stderr.contains("E0501.lab:13"), "{stderr}");
}

#[test]
fn warnings_alone_exit_zero() {
    let out = labflow(&["check", "tests/fixtures/W0601.lab"]);
    assert_eq!(out.status.code(), Some(0));
}

#[test]
fn usage_and_io_problems_exit_two() {
    assert_eq!(labflow(&["check", "no/such/file.lab"]).status.code(), Some(2));
    assert_eq!(labflow(&["frobnicate"]).status.code(), Some(2));
    assert_eq!(labflow(&["explain", "E9999"]).status.code(), Some(2));
    assert_eq!(labflow(&["plan", "protocols/cmc.lab", "--param", "nonsense"]).status.code(), Some(2));
    assert_eq!(labflow(&["plan", "protocols/cmc.lab", "--param", "cycles=2 mm"]).status.code(), Some(2));
    // Simulator settings outside what the simulator can draw from are refused, not a panic.
    assert_eq!(labflow(&["dry-run", "protocols/cmc.lab", "--disturbance", "1e308,5"]).status.code(), Some(2));
    assert_eq!(labflow(&["dry-run", "protocols/cmc.lab", "--touch-noise", "1e300"]).status.code(), Some(2));
}

#[test]
fn json_diagnostics_carry_code_span_label_and_hint() {
    let out = labflow(&["check", "--format", "json", "tests/fixtures/E0101.lab"]);
    assert_eq!(out.status.code(), Some(1));
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON on stdout");
    assert_eq!(report["errors"], 1);
    let d = &report["diagnostics"][0];
    assert_eq!(d["code"], "E0101");
    assert_eq!(d["severity"], "error");
    assert_eq!(d["line"], 13);
    assert_eq!(d["hint"], "did you mean `rack`?");
    assert!(d["message"].as_str().is_some_and(|m| m.contains("rakc")));
    assert_eq!(d["label"], "not found in this scope");
    assert!(d["end"].as_u64() > d["start"].as_u64());
}

#[test]
fn plan_prints_json_that_reads_back() {
    let out = labflow(&["plan", "protocols/cmc.lab", "--json"]);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8(out.stdout).expect("utf-8");
    let plan = labflow_interpreter::plan::Plan::from_json(&text).expect("a plan");
    assert_eq!(plan.protocol, "cmc");
}

#[test]
fn plan_refuses_a_program_with_errors() {
    let out = labflow(&["plan", "tests/fixtures/E0404.lab"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no plan"));
}

#[test]
fn plan_writes_to_a_file_and_takes_parameters() {
    let path = std::env::temp_dir().join(format!("labflow-plan-{}.json", std::process::id()));
    let out = labflow(&["plan", "protocols/scanner_pick.lab", "--json", "--param", "targets=3", "-o", path.to_str().expect("utf-8 path")]);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let plan = labflow_interpreter::plan::Plan::from_json(&std::fs::read_to_string(&path).expect("written")).expect("a plan");
    assert_eq!(serde_json::to_value(&plan.params[0].value).expect("json")["value"], 3);
    let _ = std::fs::remove_file(path);
}

#[test]
fn relative_imports_resolve_from_the_importing_file() {
    let cell = temp_file("cell.lab", "use std::arms::ur5e\nlab c { arm r: ur5e { mount: pose() in world } }\n");
    let main = temp_file("main.lab", "use \"cell.lab\"\nprotocol p() { move r to pose(x: 100 mm) in world }\n");
    let out = labflow(&["check", main.to_str().expect("utf-8")]);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let missing = temp_file("broken.lab", "use \"nowhere.lab\"\n");
    let out = labflow(&["check", missing.to_str().expect("utf-8")]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("E0108"));
    let _ = std::fs::remove_file(cell);
}

#[test]
fn explain_prints_the_code_doc() {
    let out = labflow(&["explain", "E0301"]);
    assert_eq!(out.status.code(), Some(0));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.starts_with("E0301: frame not linked") && text.contains("Fix:"), "{text}");
}

#[test]
fn dry_run_prints_a_timeline_and_a_summary() {
    let out = labflow(&["dry-run", "protocols/qr_sort.lab"]);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("predicted duration:") && text.contains("sorted: 22 of 22 into the right bin") && text.contains("success"),
        "{text}"
    );
    assert!(text.lines().next().is_some_and(|l| l.contains("step") && l.contains("start")), "{text}");
}

#[test]
fn dry_run_json_is_a_report() {
    let out = labflow(&["dry-run", "protocols/cmc.lab", "--format", "json", "--seed", "3"]);
    assert_eq!(out.status.code(), Some(0));
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    assert_eq!(report["seed"], 3);
    assert_eq!(report["world"]["placements"].as_array().map(Vec::len), Some(15));
    assert!(report["run"]["duration"].as_f64().is_some_and(|d| d > 2700.0));
    let many = labflow(&["dry-run", "protocols/cmc.lab", "--format", "json", "--runs", "4"]);
    assert_eq!(many.status.code(), Some(0));
    let mc: serde_json::Value = serde_json::from_slice(&many.stdout).expect("JSON");
    assert_eq!(mc["runs"], 4);
    assert_eq!(mc["placements"], 60);
}

#[test]
fn a_failing_dry_run_exits_one_and_names_the_line() {
    let out = labflow(&["dry-run", "tests/fixtures/W0601.lab", "--fault", "grasp-lost@n=1", "--no-timeline"]);
    assert_eq!(out.status.code(), Some(1));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("FAILED at step 0 (`pick`, tests/fixtures/W0601.lab:13)"), "{text}");
}

#[test]
fn dry_run_refuses_bad_options() {
    assert_eq!(labflow(&["dry-run", "protocols/cmc.lab", "--fault", "gremlins@p=0.1"]).status.code(), Some(2));
    assert_eq!(labflow(&["dry-run", "protocols/cmc.lab", "--strategy", "telepathy"]).status.code(), Some(2));
    assert_eq!(labflow(&["dry-run", "protocols/cmc.lab", "--disturbance", "ten"]).status.code(), Some(2));
    assert_eq!(labflow(&["dry-run", "protocols/cmc.lab", "--runs", "0"]).status.code(), Some(2));
    assert_eq!(labflow(&["dry-run", "tests/fixtures/E0404.lab"]).status.code(), Some(1));
}
