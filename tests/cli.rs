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
    let plan = labflow_check::plan::Plan::from_json(&text).expect("a plan");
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
    let plan = labflow_check::plan::Plan::from_json(&std::fs::read_to_string(&path).expect("written")).expect("a plan");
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
fn explain_list_names_every_code_with_its_title_in_order() {
    let out = labflow(&["explain", "--list"]);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8(out.stdout).expect("utf-8");
    let listed: Vec<(String, String)> = text
        .lines()
        .filter_map(|l| l.strip_prefix("  "))
        .filter_map(|l| l.split_once("  "))
        .map(|(code, title)| (code.to_string(), title.to_string()))
        .collect();
    let mut expected: Vec<(String, String)> =
        labflow_check::codes::CODES.iter().map(|d| (d.code.to_string(), d.title.to_string())).collect();
    // Errors first, then warnings, each by code.
    expected.sort_by_key(|(code, _)| (!code.starts_with('E'), code.clone()));
    assert_eq!(listed, expected);
    let errors = text.find("Errors:").expect("an errors heading");
    let warnings = text.find("Warnings:").expect("a warnings heading");
    assert!(errors < warnings && text[..warnings].contains("E0301  frame not linked"), "{text}");
    // A code and the list together, or neither, is a usage mistake.
    assert_eq!(labflow(&["explain", "--list", "E0301"]).status.code(), Some(2));
    assert_eq!(labflow(&["explain"]).status.code(), Some(2));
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

/// A protocol that moves in a range, then aborts.
const ABORTING: &str = "use std::arms::ur5e

lab cell {
  arm r1: ur5e { mount: pose() in world, gripper: fingers { open: 80 mm } }
}

protocol p(tips: count = 0) {
  for i in 0..2 {
    move r1 to pose(x: 400 mm + i * 50 mm, z: 300 mm) in world recover {
      log \"stopped\"
    }
  }
  if tips == 0 {
    abort \"no tips left\"
  }
  log \"never\"
}
";

#[test]
fn an_aborted_dry_run_exits_three_and_says_why_where() {
    let path = temp_file("aborting.lab", ABORTING);
    let file = path.to_str().expect("UTF-8 path");
    let out = labflow(&["dry-run", file]);
    assert_eq!(out.status.code(), Some(3), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains(&format!("aborted: no tips left ({file}:14, step 4); every device was stopped")), "{text}");
    assert!(!text.contains("FAILED") && !text.contains("never"), "{text}");
    // The timeline names the iteration of each move.
    assert!(text.lines().any(|l| l.contains("move") && l.ends_with("(i = 0)")), "{text}");
    assert!(text.lines().any(|l| l.contains("move") && l.ends_with("(i = 1)")), "{text}");
    let out = labflow(&["dry-run", file, "--format", "json"]);
    assert_eq!(out.status.code(), Some(3));
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    let failure = &report["run"]["failure"];
    assert_eq!(
        (&failure["failure"], &failure["reason"], &failure["location"]["line"]),
        (&"aborted".into(), &"aborted: no tips left".into(), &14.into())
    );
    assert_eq!(report["run"]["timeline"][1]["iteration"], "i = 1");
    // The plan has the new steps; the file is formatted.
    let plan = labflow(&["plan", file, "--json"]);
    assert_eq!(plan.status.code(), Some(0));
    let plan = String::from_utf8_lossy(&plan.stdout);
    assert!(plan.contains("\"step\": \"for_range\"") && plan.contains("\"step\": \"abort\"") && plan.contains("labflow-plan/3"), "{plan}");
    assert_eq!(labflow(&["fmt", "--check", file]).status.code(), Some(0));
}

#[test]
fn dry_run_refuses_bad_options() {
    assert_eq!(labflow(&["dry-run", "protocols/cmc.lab", "--fault", "gremlins@p=0.1"]).status.code(), Some(2));
    assert_eq!(labflow(&["dry-run", "protocols/cmc.lab", "--strategy", "telepathy"]).status.code(), Some(2));
    assert_eq!(labflow(&["dry-run", "protocols/cmc.lab", "--disturbance", "ten"]).status.code(), Some(2));
    assert_eq!(labflow(&["dry-run", "protocols/cmc.lab", "--runs", "0"]).status.code(), Some(2));
    assert_eq!(labflow(&["dry-run", "tests/fixtures/E0404.lab"]).status.code(), Some(1));
}

/// The write end of a pipe whose read end is already closed: every write to it fails with
/// `EPIPE`, as when `head -1` has read its line and gone.
#[cfg(target_os = "linux")]
fn closed_pipe() -> std::process::Stdio {
    use std::os::fd::{FromRawFd, OwnedFd};
    let mut fds = [0; 2];
    // SAFETY: `fds` has room for the two descriptors; close-on-exec keeps other tests' children
    // from inheriting the read end (the child gets the write end through `dup2`).
    assert_eq!(unsafe { libc::pipe2(fds.as_mut_ptr(), libc::O_CLOEXEC) }, 0);
    // SAFETY: both descriptors are new and owned by nothing else.
    let (read, write) = unsafe { (OwnedFd::from_raw_fd(fds[0]), OwnedFd::from_raw_fd(fds[1])) };
    drop(read);
    std::process::Stdio::from(write)
}

#[cfg(target_os = "linux")]
#[test]
fn output_to_a_closed_pipe_ends_quietly() {
    // Each command writes to a reader that has gone: nothing on standard error (no panic, no
    // "Broken pipe"), and the exit code the command decided (the E0101 fixture has an error, the
    // unformatted file is not formatted). `plan` and `dry-run` print the checker's warnings on
    // standard error, so they run an example without any (`cmc.lab` has the reader's W0308).
    let unformatted = temp_file("unformatted.lab", "lab   cell {}\n");
    let unformatted = unformatted.to_str().expect("a UTF-8 path");
    let cases: [(&[&str], i32); 8] = [
        (&["plan", "protocols/qr_sort.lab", "--json"], 0),
        (&["plan", "protocols/qr_sort.lab"], 0),
        (&["check", "--format", "json", "tests/fixtures/E0101.lab"], 1),
        (&["check", "--format", "json", "protocols/cmc.lab", "protocols/qr_sort.lab"], 0),
        (&["dry-run", "protocols/qr_sort.lab"], 0),
        (&["dry-run", "protocols/qr_sort.lab", "--format", "json"], 0),
        (&["explain", "E0301"], 0),
        (&["fmt", "--check", unformatted], 1),
    ];
    for (args, code) in cases {
        let out = Command::new(env!("CARGO_BIN_EXE_labflow"))
            .args(args)
            .env("NO_COLOR", "1")
            .env("RUST_BACKTRACE", "0")
            .stdout(closed_pipe())
            .output()
            .expect("labflow runs");
        assert_eq!(String::from_utf8_lossy(&out.stderr), "", "labflow {args:?}");
        assert_eq!(out.status.code(), Some(code), "labflow {args:?}");
    }
    // Diagnostics go to standard error; a closed pipe there ends them quietly too.
    let out = Command::new(env!("CARGO_BIN_EXE_labflow"))
        .args(["check", "tests/fixtures/E0101.lab"])
        .stderr(closed_pipe())
        .output()
        .expect("labflow runs");
    assert_eq!(out.status.code(), Some(1));
}

#[cfg(target_os = "linux")]
#[test]
fn output_that_cannot_be_written_is_an_io_error() {
    // A full disk is not a reader that went away: it is said, and the exit code is 2.
    let full = std::fs::OpenOptions::new().write(true).open("/dev/full").expect("/dev/full");
    let out = Command::new(env!("CARGO_BIN_EXE_labflow")).args(["explain", "E0301"]).stdout(full).output().expect("labflow runs");
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.starts_with("error: cannot write to standard output: No space left on device"), "{stderr}");
}

#[cfg(unix)]
#[test]
fn a_root_file_that_is_not_protocol_text_is_an_io_error() {
    let dir = std::env::temp_dir().join(format!("labflow-cli-roots-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("folder.lab")).expect("temp dir");
    let fifo = dir.join("pipe.lab");
    {
        use std::os::unix::ffi::OsStrExt;
        let name = std::ffi::CString::new(fifo.as_os_str().as_bytes()).expect("no NUL");
        // SAFETY: `name` is a valid NUL-terminated path for the duration of the call.
        assert_eq!(unsafe { libc::mkfifo(name.as_ptr(), 0o600) }, 0);
    }
    let big = std::fs::File::create(dir.join("big.lab")).expect("creatable");
    big.set_len(labflow_check::loader::MAX_FILE_BYTES as u64 + 1).expect("sized");
    std::fs::write(dir.join("latin1.lab"), b"// caf\xe9\n").expect("writable");
    std::fs::write(dir.join("nul.lab"), b"lab c { }\0").expect("writable");
    let path = |name: &str| dir.join(name).display().to_string();
    let cases = [
        (path("folder.lab"), "it is a directory, not a file"),
        (path("pipe.lab"), "it is a named pipe (FIFO), not a file"),
        ("/dev/zero".to_string(), "it is a character device, not a file"),
        (path("big.lab"), "it has 4194305 bytes; a file may have at most 4194304 (4 MiB)"),
        (path("latin1.lab"), "it is not UTF-8 text (byte 0xe9 at offset 6)"),
        (path("nul.lab"), "it contains a NUL byte (at offset 9), so it is not text"),
    ];
    for (file, says) in &cases {
        for command in [&["check"][..], &["plan"], &["dry-run"], &["fmt", "--check"]] {
            let mut args = command.to_vec();
            args.push(file);
            let out = labflow(&args);
            let stderr = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(2), "labflow {args:?}: {stderr}");
            assert_eq!(stderr.trim_end(), format!("error: cannot read {file}: {says}"), "labflow {args:?}");
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_file_the_checker_gave_up_on_exits_one_and_is_planned_only_when_told() {
    // E0003: the checker did not finish, so the file is not "checked"; a plan needs the
    // explicit flag, and says it is unchecked.
    let checked = labflow(&["check", "tests/fixtures/E0003.lab"]);
    assert_eq!(checked.status.code(), Some(1));
    let refused = labflow(&["plan", "tests/fixtures/E0003.lab"]);
    assert_eq!(refused.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&refused.stderr).contains("--allow-unchecked"));
    let allowed = labflow(&["plan", "tests/fixtures/E0003.lab", "--allow-unchecked"]);
    assert_eq!(allowed.status.code(), Some(0), "{}", String::from_utf8_lossy(&allowed.stderr));
    assert!(String::from_utf8_lossy(&allowed.stderr).contains("planned unchecked"));
}

#[test]
fn parameter_values_the_source_would_reject_are_refused_by_plan_and_dry_run() {
    let file = temp_file(
        "params.lab",
        "use std::arms::ur5e\nlab c {\n  arm r1: ur5e { mount: pose() in world }\n}\nprotocol p(x: length = 300 mm, t: duration = 1 s) {\n  move r1 to pose(x: x, z: 100 mm) in world recover { log \"x\" }\n  wait t\n}\n",
    );
    let file = file.to_str().expect("utf-8 path");
    assert_eq!(labflow(&["plan", file]).status.code(), Some(0));
    // 5 m is out of the UR5e's reach; −5 s is no wait. Each is an error at the line it breaks.
    let far = labflow(&["plan", file, "--param", "x=5m"]);
    assert_eq!(far.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&far.stderr);
    assert!(stderr.contains("[E0501]") && stderr.contains("with x=5m"), "{stderr}");
    let negative = labflow(&["dry-run", file, "--param", "t=-5s"]);
    assert_eq!(negative.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&negative.stderr);
    assert!(stderr.contains("[E0205]") && stderr.contains("nothing was run"), "{stderr}");
    assert!(negative.stdout.is_empty(), "nothing ran: {}", String::from_utf8_lossy(&negative.stdout));
}

/// An example protocol, copied to a temporary file with one text replaced (which must be in it).
fn variant(example: &str, name: &str, from: &str, to: &str) -> std::path::PathBuf {
    let text = std::fs::read_to_string(format!("protocols/{example}")).expect("the example");
    assert!(text.contains(from), "`{from}` is in {example}");
    temp_file(name, &text.replace(from, to))
}

#[test]
fn a_dry_run_whose_plates_miss_their_nests_exits_one() {
    // Every plate is let go 20 mm beside the handover: beyond the partial band of every
    // station's nest (1.25 × its 2 to 4 mm capture) whatever the noise, so the run finishes and
    // still fails, and says how each plate came to rest.
    let file = variant(
        "cmc.lab",
        "offset_place.lab",
        "place plate at s.handover + offset(z: 2 mm) with r2",
        "place plate at s.handover + offset(x: 20 mm, z: 2 mm) with r2",
    );
    let out = labflow(&["dry-run", file.to_str().expect("utf-8"), "--param", "cycles=1", "--no-timeline", "--format", "json"]);
    assert_eq!(out.status.code(), Some(1), "{}", String::from_utf8_lossy(&out.stderr));
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    assert_eq!(report["format"], "labflow-dry-run/3");
    assert!(report["run"]["failure"].is_null(), "it finished: {}", report["run"]["failure"]);
    assert_eq!(report["success"], false);
    assert_eq!(report["problems"], serde_json::json!(["placement-missed"]));
    let placements = report["world"]["placements"].as_array().expect("placements");
    assert_eq!(placements.len(), 3);
    assert!(placements.iter().all(|p| p["outcome"] == "missed" && p["within_tolerance"] == false), "{placements:?}");
    // The rack took the plate back at the end of the cycle: stored, not a placement.
    assert_eq!(report["world"]["stored"].as_array().map(|s| s.len()), Some(1));
    let text = labflow(&["dry-run", file.to_str().expect("utf-8"), "--param", "cycles=1", "--no-timeline"]);
    assert_eq!(text.status.code(), Some(1));
    let stdout = String::from_utf8_lossy(&text.stdout);
    assert!(stdout.contains("finished, with plates that missed their nest"), "{stdout}");
    assert!(stdout.contains("placements: 0 of 3 seated, 0 within tolerance"), "{stdout}");
}

#[test]
fn a_dry_run_that_drops_its_plates_from_high_above_the_nests_says_so() {
    // 30 mm above the handover is three times the height a nest's walls stand: each plate falls
    // onto its nest, however well aimed in the plane.
    let file = variant(
        "cmc.lab",
        "high_place.lab",
        "place plate at s.handover + offset(z: 2 mm) with r2",
        "place plate at s.handover + offset(z: 30 mm) with r2",
    );
    let out = labflow(&["dry-run", file.to_str().expect("utf-8"), "--param", "cycles=1", "--no-timeline", "--format", "json"]);
    assert_eq!(out.status.code(), Some(1), "{}", String::from_utf8_lossy(&out.stderr));
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    assert_eq!(report["problems"], serde_json::json!(["placement-dropped-high"]));
    let placements = report["world"]["placements"].as_array().expect("placements");
    assert!(placements.iter().all(|p| p["outcome"] == "dropped-high"), "{placements:?}");
    let text = labflow(&["dry-run", file.to_str().expect("utf-8"), "--param", "cycles=1", "--no-timeline"]);
    let stdout = String::from_utf8_lossy(&text.stdout);
    assert!(stdout.contains("finished, with plates let go too high above their nest"), "{stdout}");
}

#[test]
fn a_dry_run_that_sorts_into_the_wrong_bin_exits_one() {
    // Every label is sent to bin "A": the parts labelled B, C, D and the unknown ones go wrong.
    let file = variant("qr_sort.lab", "one_bin.lab", "if known.contains(l) { l } else { \"reject\" }", "\"A\"");
    let out = labflow(&["dry-run", file.to_str().expect("utf-8"), "--no-timeline", "--format", "json"]);
    assert_eq!(out.status.code(), Some(1), "{}", String::from_utf8_lossy(&out.stderr));
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    assert!(report["run"]["failure"].is_null());
    assert_eq!(report["problems"], serde_json::json!(["wrong-bin"]));
    let sorted = report["world"]["sorted"].as_array().expect("sorted parts");
    assert!(sorted.iter().all(|s| s["bin"] == "A" && s["correct"] == (s["label"] == "A")), "{sorted:?}");
}

#[test]
fn require_gates_on_the_lower_bound_of_the_success_rate() {
    // A protocol that cannot fail (one move, no placement): 20 of 20 runs succeed, and the
    // Wilson interval's lower bound for 20 of 20 at z = 1.96 is n / (n + z²) = 20 / 23.84 = 0.839.
    let file = temp_file(
        "one_move.lab",
        "use std::arms::ur5e\nlab l { arm a: ur5e { mount: pose() in world } }\nprotocol p() { move a to pose(x: 300 mm, z: 300 mm, roll: 180 deg) in world }\n",
    );
    let path = file.to_str().expect("utf-8");
    let run = |require: &str| labflow(&["dry-run", path, "--runs", "20", "--require", require]);
    assert_eq!(run("0.83").status.code(), Some(0));
    assert_eq!(run("83%").status.code(), Some(0));
    let under = run("0.85");
    assert_eq!(under.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&under.stderr);
    assert!(stderr.contains("20 of 20 runs succeeded (100.0%, 95% lower bound 83.9%), under the required 85.0%"), "{stderr}");
    assert!(stderr.contains("more runs narrow the interval"), "{stderr}");
    // One run alone: 1 of 1 has a lower bound of 1 / (1 + 3.84) = 20.7%.
    let one = labflow(&["dry-run", path, "--require", "0.5", "--no-timeline"]);
    assert_eq!(one.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&one.stderr).contains("1 of 1 run succeeded (100.0%, 95% lower bound 20.7%)"));
    assert_eq!(labflow(&["dry-run", path, "--require", "0.2", "--no-timeline"]).status.code(), Some(0));
    for bad in ["1.5", "-0.1", "120%", "most"] {
        assert_eq!(labflow(&["dry-run", path, "--require", bad]).status.code(), Some(2), "{bad}");
    }
    let json = labflow(&["dry-run", path, "--runs", "3", "--format", "json"]);
    let mc: serde_json::Value = serde_json::from_slice(&json.stdout).expect("JSON");
    assert_eq!(mc["format"], "labflow-monte-carlo/2");
    assert_eq!(mc["successful_runs"], 3);
}
