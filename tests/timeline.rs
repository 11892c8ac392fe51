//! The dry-run's timeline: in the order the steps started, each named by what it did and the
//! loop iterations around it, in one time format; `-o FILE`, `--format csv` and
//! `--placements-csv FILE`.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn labflow(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_labflow")).args(args).env("NO_COLOR", "1").output().expect("labflow runs")
}

/// A folder of this test's own, emptied.
fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("labflow-timeline-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("a folder");
    dir
}

fn json(out: &Output) -> serde_json::Value {
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("JSON")
}

/// Two arms that move at once: r2 makes two short moves while r1 makes one slow one, so the
/// steps end in another order than they start.
const TWO_ARMS: &str = "use std::arms::ur5e

lab two {
  arm r1: ur5e { mount: pose(y: 400 mm) in world }
  arm r2: ur5e { mount: pose(y: -400 mm) in world }
}

protocol p() {
  move r1 to pose(x: 300 mm, z: 300 mm, roll: 180 deg) in r1.base
  move r2 to pose(x: 300 mm, z: 300 mm, roll: 180 deg) in r2.base
  move r1 to pose(x: 300 mm, y: 300 mm, z: 300 mm, roll: 180 deg) in r1.base speed 10 mm/s
  move r2 to pose(x: 400 mm, z: 300 mm, roll: 180 deg) in r2.base
  move r2 to pose(x: 300 mm, z: 300 mm, roll: 180 deg) in r2.base
}
";

fn number(entry: &serde_json::Value, field: &str) -> f64 {
    entry[field].as_f64().unwrap_or_else(|| panic!("`{field}` in {entry}"))
}

#[test]
fn concurrent_steps_come_out_in_the_order_they_started() {
    let dir = temp_dir("arms");
    let file = dir.join("two.lab");
    std::fs::write(&file, TWO_ARMS).expect("writes");
    let report = json(&labflow(&["dry-run", file.to_str().expect("UTF-8"), "--format", "json"]));
    assert_eq!(report["format"], "labflow-dry-run/3");
    let timeline = report["run"]["timeline"].as_array().expect("a timeline");
    let steps: Vec<u64> = timeline.iter().map(|e| e["step"].as_u64().expect("a step")).collect();
    assert_eq!(steps, [0, 1, 2, 3, 4], "{timeline:#?}");
    let (start, end) =
        (|i: usize| number(&timeline[i], "start"), |i: usize| number(&timeline[i], "start") + number(&timeline[i], "duration"));
    // Each arm's moves follow one another; the two arms' run at once.
    assert_eq!(start(0), 0.0);
    assert_eq!(start(1), 0.0);
    assert!((start(2) - end(0)).abs() < 1e-9 && (start(3) - end(1)).abs() < 1e-9 && (start(4) - end(3)).abs() < 1e-9, "{timeline:#?}");
    // The slow move: 300 mm at 10 mm/s takes 30 s at least, so r2's two moves end before it;
    // in the order the steps ended it would come last.
    assert!(number(&timeline[2], "duration") >= 30.0, "{timeline:#?}");
    assert!(end(4) < end(2), "{timeline:#?}");
    for entry in timeline {
        assert_eq!(entry["kind"], "move");
        let arm = entry["devices"].as_str().expect("devices");
        assert!(entry["action"].as_str().is_some_and(|a| a.starts_with(&format!("move {arm} to ("))), "{entry}");
    }
    // The same order for people, each time in one format.
    let out = labflow(&["dry-run", file.to_str().expect("UTF-8")]);
    assert_eq!(out.status.code(), Some(0));
    let text = String::from_utf8_lossy(&out.stdout);
    let rows: Vec<&str> = text.lines().skip(1).take_while(|l| !l.is_empty()).collect();
    let shown: Vec<&str> = rows.iter().filter_map(|r| r.split_whitespace().next()).collect();
    assert_eq!(shown, ["0", "1", "2", "3", "4"], "{text}");
    for row in &rows {
        let fields: Vec<&str> = row.split_whitespace().collect();
        assert!(is_clock(fields[1]) && is_clock(fields[2]), "{row}");
    }
    let predicted = text.lines().find_map(|l| l.strip_prefix("predicted duration: ")).expect("a predicted duration");
    assert!(predicted.split_whitespace().next().is_some_and(is_clock), "{text}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// `m:ss.s` or `h:mm:ss.s`.
fn is_clock(text: &str) -> bool {
    let (whole, tenth) = match text.rsplit_once('.') {
        Some(parts) => parts,
        None => return false,
    };
    let parts: Vec<&str> = whole.split(':').collect();
    let digits = |p: &str, n: Option<usize>| !p.is_empty() && p.chars().all(|c| c.is_ascii_digit()) && n.is_none_or(|n| p.len() == n);
    tenth.len() == 1
        && digits(tenth, Some(1))
        && match parts.as_slice() {
            [m, s] => digits(m, None) && digits(s, Some(2)),
            [h, m, s] => digits(h, None) && digits(m, Some(2)) && digits(s, Some(2)),
            _ => false,
        }
}

#[test]
fn steps_are_named_by_what_they_did_and_the_loops_around_them() {
    let report = json(&labflow(&["dry-run", "protocols/cmc.lab", "--param", "cycles=2", "--format", "json"]));
    let timeline = report["run"]["timeline"].as_array().expect("a timeline");
    let named = |action: &str, iteration: &str| timeline.iter().any(|e| e["action"] == action && e["iteration"] == iteration);
    assert!(named("sealer.run", "repeat 1/2, s = sealer"), "{timeline:#?}");
    assert!(named("reader.give", "repeat 2/2, s = reader"), "{timeline:#?}");
    assert!(named("localize pipetting", "repeat 1/2, s = pipetting"), "{timeline:#?}");
    assert!(named("goto simo to sealer", "repeat 2/2, s = sealer"), "{timeline:#?}");
    assert!(named("pick plate from rack with r2", "repeat 1/2"), "{timeline:#?}");
    assert!(named("place plate at rack with r2", "repeat 2/2"), "{timeline:#?}");
    // The kind is kept beside the words.
    assert!(timeline.iter().any(|e| e["kind"] == "action" && e["action"] == "pipetting.run"), "{timeline:#?}");
    let starts: Vec<f64> = timeline.iter().map(|e| number(e, "start")).collect();
    assert!(starts.windows(2).all(|w| w[0] <= w[1]), "{starts:?}");
    // A wait, and an index loop's index.
    let dir = temp_dir("words");
    let file = dir.join("words.lab");
    std::fs::write(
        &file,
        "use std::arms::ur5e\nlab c {\n  arm r1: ur5e { mount: pose() in world }\n}\nprotocol p() {\n  for i in 0..2 {\n    wait 5 s\n  }\n}\n",
    )
    .expect("writes");
    let report = json(&labflow(&["dry-run", file.to_str().expect("UTF-8"), "--format", "json"]));
    let timeline = report["run"]["timeline"].as_array().expect("a timeline");
    let words: Vec<(&str, &str, f64)> =
        timeline.iter().map(|e| (e["action"].as_str().unwrap_or(""), e["iteration"].as_str().unwrap_or(""), number(e, "start"))).collect();
    assert_eq!(words, [("wait 5 s", "i = 0", 0.0), ("wait 5 s", "i = 1", 5.0)]);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_timeline_as_csv_has_a_row_per_entry_of_the_json() {
    let report = json(&labflow(&["dry-run", "protocols/cmc.lab", "--param", "cycles=1", "--seed", "3", "--format", "json"]));
    let timeline = report["run"]["timeline"].as_array().expect("a timeline");
    let out = labflow(&["dry-run", "protocols/cmc.lab", "--param", "cycles=1", "--seed", "3", "--format", "csv"]);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let mut reader = csv::Reader::from_reader(out.stdout.as_slice());
    let header: Vec<String> = reader.headers().expect("a header").iter().map(String::from).collect();
    assert_eq!(header, ["step", "kind", "action", "iteration", "line", "devices", "start", "end", "duration"]);
    let rows: Vec<csv::StringRecord> = reader.records().collect::<Result<_, _>>().expect("rows");
    assert_eq!(rows.len(), timeline.len());
    for (row, entry) in rows.iter().zip(timeline) {
        assert_eq!(row.get(0), Some(entry["step"].to_string().as_str()));
        assert_eq!(row.get(1), entry["kind"].as_str());
        assert_eq!(row.get(2), entry["action"].as_str());
        assert_eq!(row.get(3), Some(entry["iteration"].as_str().unwrap_or("")));
        assert_eq!(row.get(5).map(String::from), entry["devices"].as_str().map(|d| d.replace(", ", " ")));
        let start: f64 = row.get(6).and_then(|s| s.parse().ok()).expect("a start");
        let duration: f64 = row.get(8).and_then(|s| s.parse().ok()).expect("a duration");
        assert_eq!(start, number(entry, "start"));
        assert_eq!(duration, number(entry, "duration"));
    }
}

#[test]
fn output_goes_into_the_file_and_nothing_to_standard_output() {
    let dir = temp_dir("output");
    for format in ["human", "json", "csv"] {
        let file = dir.join(format!("out.{format}"));
        let args = ["dry-run", "protocols/qr_sort.lab", "--seed", "2", "--format", format];
        let out = labflow(&[&args[..], &["-o", file.to_str().expect("UTF-8")]].concat());
        assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
        assert!(out.stdout.is_empty(), "{}", String::from_utf8_lossy(&out.stdout));
        let printed = labflow(&args);
        assert_eq!(std::fs::read(&file).expect("written"), printed.stdout, "{format}");
    }
    // A file that cannot be written is an I/O error.
    let out = labflow(&["dry-run", "protocols/qr_sort.lab", "--output", dir.join("no/such/folder/x").to_str().expect("UTF-8")]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("cannot write"), "{}", String::from_utf8_lossy(&out.stderr));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_placements_csv_is_the_reports() {
    let dir = temp_dir("placements");
    let csv_file = dir.join("placements.csv");
    let report_dir = dir.join("report");
    let args = ["dry-run", "protocols/cmc.lab", "--param", "cycles=1", "--seed", "4"];
    // Its own temporary folder, to see that the recording the table is read from is removed.
    let tmp = dir.join("tmp");
    std::fs::create_dir_all(&tmp).expect("a folder");
    let out = Command::new(env!("CARGO_BIN_EXE_labflow"))
        .args(args)
        .arg("--placements-csv")
        .arg(&csv_file)
        .env("TMPDIR", &tmp)
        .output()
        .expect("labflow runs");
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("predicted duration:"));
    assert_eq!(std::fs::read_dir(&tmp).expect("the folder").count(), 0, "a recording left behind");
    let out = labflow(&[&args[..], &["--report", report_dir.to_str().expect("UTF-8")]].concat());
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let ours = std::fs::read_to_string(&csv_file).expect("written");
    assert_eq!(ours, std::fs::read_to_string(report_dir.join("placements.csv")).expect("the report's"));
    // A plate through three stations: four transfers (the rack to the pipetting station, on to
    // the sealer, to the reader, back to the rack).
    let mut reader = csv::Reader::from_reader(ours.as_bytes());
    assert!(reader.headers().expect("a header").iter().any(|h| h == "position_error"));
    assert_eq!(reader.records().count(), 4);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn csv_and_placements_take_one_run() {
    let out = labflow(&["dry-run", "protocols/qr_sort.lab", "--runs", "2", "--format", "csv"]);
    assert_eq!(out.status.code(), Some(2));
    let out = labflow(&["dry-run", "protocols/qr_sort.lab", "--format", "csv", "--no-timeline"]);
    assert_eq!(out.status.code(), Some(2));
    let out = labflow(&["dry-run", "protocols/qr_sort.lab", "--runs", "2", "--placements-csv", "x.csv"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(!Path::new("x.csv").exists());
}
