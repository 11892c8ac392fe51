//! Reports: `dry-run --report DIR` and `report RUN.mcap --out DIR` write the tables and plots of
//! a run, whose rows are the run's step attempts and transfers with the figures the dry-run's own
//! report and the lab's drawing give; the plots render to pictures with something drawn in them;
//! a Monte Carlo writes one histogram per station; a cut-off or foreign file never panics.

use labflow_check::loader::DiskFileSystem;
use labflow_runtime::record::{self, RecordSources, Recorder};
use serde_json::Value;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn labflow(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_labflow")).args(args).env("NO_COLOR", "1").output().expect("labflow runs")
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("labflow-report-{}", std::process::id())).join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

/// A CSV file's rows, each a map from its header's names to the cell's text.
fn rows(path: &Path) -> Vec<HashMap<String, String>> {
    let mut reader = csv::Reader::from_path(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let headers = reader.headers().expect("a header").clone();
    reader
        .records()
        .map(|r| {
            let r = r.expect("a row");
            headers.iter().zip(r.iter()).map(|(h, v)| (h.to_string(), v.to_string())).collect()
        })
        .collect()
}

fn number(row: &HashMap<String, String>, column: &str) -> Option<f64> {
    row.get(column).filter(|v| !v.is_empty()).map(|v| v.parse().unwrap_or_else(|_| panic!("{column}: {v}")))
}

/// An SVG rendered to RGBA pixels.
fn render(path: &Path) -> resvg::tiny_skia::Pixmap {
    let text = std::fs::read(path).expect("written");
    let mut options = resvg::usvg::Options::default();
    options.fontdb_mut().load_system_fonts();
    options.fontdb_mut().set_sans_serif_family("DejaVu Sans");
    let tree = resvg::usvg::Tree::from_data(&text, &options).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let size = tree.size().to_int_size();
    let mut pixmap = resvg::tiny_skia::Pixmap::new(size.width(), size.height()).expect("a size");
    pixmap.fill(resvg::tiny_skia::Color::WHITE);
    resvg::render(&tree, resvg::tiny_skia::Transform::default(), &mut pixmap.as_mut());
    pixmap
}

/// How many pixels are near this colour.
fn pixels_of(pixmap: &resvg::tiny_skia::Pixmap, rgb: (u8, u8, u8)) -> usize {
    let near = |a: u8, b: u8| a.abs_diff(b) <= 12;
    pixmap.pixels().iter().filter(|p| near(p.red(), rgb.0) && near(p.green(), rgb.1) && near(p.blue(), rgb.2)).count()
}

/// The plots' colours (see `src/report.rs`).
const DONE: (u8, u8, u8) = (66, 122, 186);
const PICK: (u8, u8, u8) = (46, 140, 70);
const DROP: (u8, u8, u8) = (208, 58, 50);

/// `dry-run FILE --report DIR --format json` with these arguments: its JSON.
fn dry_run_report(file: &str, extra: &[&str], dir: &Path) -> Value {
    let mut args = vec!["dry-run", file, "--report", dir.to_str().expect("utf-8"), "--format", "json"];
    args.extend_from_slice(extra);
    let out = labflow(&args);
    assert!(matches!(out.status.code(), Some(0 | 1)), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("json")
}

/// The checks every one-run report passes, against the dry-run's own JSON.
fn check_report(dir: &Path, result: &Value, arms: &[&str]) {
    let run = &result["run"];
    let recording = record::read(&std::fs::read(dir.join("run.mcap")).expect("recorded")).expect("an MCAP file");

    // steps.csv: one row per attempt; those ended done or failed are the report's count.
    let steps = rows(&dir.join("steps.csv"));
    assert_eq!(steps.len(), recording.steps.len());
    let counted = steps.iter().filter(|r| matches!(r["outcome"].as_str(), "done" | "failed")).count();
    assert_eq!(counted as u64, run["steps"].as_u64().expect("steps"));
    assert_eq!(steps.iter().filter(|r| r["attempt"] != "0").count() as u64, run["retries"].as_u64().expect("retries"));
    // Every timeline entry is a row with its start, duration and devices.
    let timeline = run["timeline"].as_array().expect("timeline");
    assert!(!timeline.is_empty());
    for entry in timeline {
        let start = entry["start"].as_f64().expect("start");
        let row = steps
            .iter()
            .find(|r| number(r, "step") == entry["step"].as_f64() && (number(r, "start").expect("start") - start).abs() < 1e-6)
            .unwrap_or_else(|| panic!("{entry} in steps.csv"));
        let duration = number(row, "duration").expect("ended");
        assert!((duration - entry["duration"].as_f64().expect("duration")).abs() < 1e-6, "{entry}");
        assert!((number(row, "end").expect("end") - (start + duration)).abs() < 1e-6);
        assert_eq!(row["devices"].replace(' ', ", "), entry["devices"].as_str().expect("devices"), "{entry}");
        assert_eq!(number(row, "line"), entry["line"].as_f64());
    }

    // placements.csv: one row per transfer; the places are the plates and parts the simulated
    // world saw let go, in order, with its errors.
    let placements = rows(&dir.join("placements.csv"));
    let world = &result["world"];
    let count = |key: &str| world[key].as_array().map(Vec::len).unwrap_or(0);
    let places: Vec<&HashMap<String, String>> = placements.iter().filter(|r| !r["place_step"].is_empty()).collect();
    let let_go = count("placements") + count("stored") + count("loose");
    assert!(places.len() >= let_go, "{} places, {let_go} let go", places.len());
    let judged: Vec<&&HashMap<String, String>> = places.iter().filter(|r| r["judged"] == "placement").collect();
    assert_eq!(judged.len(), count("placements"));
    for (row, placement) in judged.iter().zip(world["placements"].as_array().expect("placements")) {
        assert_eq!(row["judged_at"], placement["station"].as_str().expect("station"));
        let error = number(row, "position_error").expect("an error");
        assert!((error - placement["position_error"].as_f64().expect("mm")).abs() < 1e-9);
        let (x, y) = (number(row, "error_x").expect("x"), number(row, "error_y").expect("y"));
        // The plane of a level nest is the table's: its lateral error is the x–y one.
        assert!(x.hypot(y) + 1e-6 >= error * 0.9 || error < 1e-3, "{row:?}");
        assert_eq!(row["outcome"], placement["outcome"].as_str().expect("outcome"));
    }
    // The picks the world judged (parts found by vision) with its errors.
    let judged_picks: Vec<&HashMap<String, String>> = placements.iter().filter(|r| !r["pick_outcome"].is_empty()).collect();
    assert_eq!(judged_picks.len(), count("picks"));
    for (row, pick) in judged_picks.iter().zip(world["picks"].as_array().expect("picks")) {
        assert!((number(row, "pick_error").expect("mm") - pick["error"].as_f64().expect("mm")).abs() < 1e-9);
        assert_eq!(row["pick_outcome"] == "held", pick["held"].as_bool().expect("held"));
    }
    // Durations: a pick's and a place's are their steps' attempts (the pick or place is all the
    // step does), and a transfer's spans both.
    for row in &placements {
        for side in ["pick", "place"] {
            let Some(start) = number(row, &format!("{side}_start")) else { continue };
            let duration = number(row, &format!("{side}_duration")).expect("a duration");
            let step = &row[&format!("{side}_step")];
            let attempt = steps
                .iter()
                .find(|r| &r["step"] == step && (number(r, "start").expect("start") - start).abs() < 1e-6)
                .unwrap_or_else(|| panic!("{side} of {row:?} in steps.csv"));
            assert!((number(attempt, "duration").expect("ended") - duration).abs() < 1e-6, "{row:?}");
            assert!(duration > 0.0);
        }
        let sides = number(row, "pick_duration").unwrap_or(0.0) + number(row, "place_duration").unwrap_or(0.0);
        assert!(number(row, "duration").expect("duration") + 1e-9 >= sides, "{row:?}");
    }
    assert!(placements.iter().map(|r| number(r, "duration").expect("d")).sum::<f64>() <= run["duration"].as_f64().expect("s") + 1e-6);

    // The plots: a bar per device row in the Gantt chart, picks and drops on each arm's path.
    let gantt = render(&dir.join("gantt.svg"));
    assert!(pixels_of(&gantt, DONE) > 2000, "the Gantt chart has bars");
    for arm in arms {
        let path = render(&dir.join(format!("path-{arm}.svg")));
        assert!(pixels_of(&path, PICK) > 20, "{arm}'s picks are marked");
        assert!(pixels_of(&path, DROP) > 20, "{arm}'s drops are marked");
    }
    let svgs: Vec<String> = std::fs::read_dir(dir)
        .expect("a dir")
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter(|n| n.starts_with("path-"))
        .collect();
    assert_eq!(svgs.len(), arms.len(), "{svgs:?}");
}

#[test]
fn the_cmc_report_holds_every_attempt_and_transfer() {
    let dir = temp_dir("cmc");
    let result = dry_run_report("protocols/cmc.lab", &["--param", "cycles=2"], &dir);
    check_report(&dir, &result, &["r2"]);
    // Two cycles through every station, out of the rack and back: a transfer per station per
    // cycle and one to the rack.
    let placements = rows(&dir.join("placements.csv"));
    assert!(placements.iter().all(|r| !r["pick_step"].is_empty() && !r["place_step"].is_empty()), "{placements:?}");

    // `report` on the same recording writes the same tables.
    let again = temp_dir("cmc-again");
    let out = labflow(&["report", dir.join("run.mcap").to_str().expect("utf-8"), "--out", again.to_str().expect("utf-8")]);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    for file in ["steps.csv", "placements.csv", "gantt.svg", "path-r2.svg"] {
        assert_eq!(std::fs::read(dir.join(file)).expect("first"), std::fs::read(again.join(file)).expect("second"), "{file}");
    }
    // `inspect` prints the placements with their errors.
    let out = labflow(&["inspect", dir.join("run.mcap").to_str().expect("utf-8")]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("placements: ") && text.contains("mm in plane"), "{text}");
    let out = labflow(&["inspect", dir.join("run.mcap").to_str().expect("utf-8"), "--format", "json"]);
    let json: Value = serde_json::from_slice(&out.stdout).expect("json");
    assert_eq!(json["placements"].as_array().map(Vec::len), Some(placements.len() * 2));
}

#[test]
fn the_qr_sort_report_holds_every_attempt_and_transfer() {
    let dir = temp_dir("qr_sort");
    let result = dry_run_report("protocols/qr_sort.lab", &[], &dir);
    check_report(&dir, &result, &["mg"]);
}

#[test]
fn the_scanner_pick_report_holds_every_attempt_and_transfer() {
    let dir = temp_dir("scanner_pick");
    let result = dry_run_report("protocols/scanner_pick.lab", &["--param", "targets=4"], &dir);
    check_report(&dir, &result, &["ur"]);
}

#[test]
fn an_exact_runs_drops_are_at_the_nests_of_the_drawing() {
    use labflow_drivers::sim::SimConfig;
    use labflow_runtime::dryrun::{dry_run, DryRunOptions};
    use labflow_runtime::exec::observe::Observer;
    let checked = labflow_check::check_file(Path::new("protocols/cmc.lab"), &DiskFileSystem).expect("readable");
    let plan = checked.plan(None, &[("cycles".to_string(), "1".to_string())]).expect("plans");
    let dir = temp_dir("exact");
    let path = dir.join("run.mcap");
    let sources = RecordSources { command: "test".to_string(), start_unix_ns: 1_000_000_000, ..RecordSources::default() };
    let recorder = Recorder::create(&path, &plan, &sources).expect("created");
    let mut options = DryRunOptions { sim: SimConfig::exact(1), ..DryRunOptions::default() };
    options.exec.observer = Some(Observer(recorder.clone()));
    let result = dry_run(&plan, &options);
    assert!(result.run.failure.is_none(), "{:?}", result.run.failure);
    recorder.finish().expect("closed");
    let recording = record::read(&std::fs::read(&path).expect("recorded")).expect("an MCAP file");
    labflow::report::write(&recording, &dir).expect("written");

    let placements = rows(&dir.join("placements.csv"));
    let mut at_stations = 0;
    for row in &placements {
        let station = &row["station"];
        let Some(model) = plan.lab.stations.iter().find(|s| &s.name == station) else { continue };
        at_stations += 1;
        // The protocol places at the handover offset by 2 mm along the z axis of its frame (the
        // instrument's): in `world`, the nest of the drawing (the instrument's nominal pose, then
        // its handover) 2 mm up the instrument's z axis.
        let at = model.at.as_ref().expect("placed").isometry();
        let handover = model.handover.as_ref().expect("a nest").isometry();
        let t = (at * handover).translation.vector;
        let expected = (at * nalgebra::Translation3::new(0.0, 0.0, 2.0) * handover).translation.vector;
        let drop = [number(row, "drop_x"), number(row, "drop_y"), number(row, "drop_z")].map(|v| v.expect("a drop"));
        assert!((nalgebra::Vector3::from(drop) - expected).norm() < 1e-6, "{station}: {drop:?} against {expected:?}");
        // The exact world lets go where it was told: no error in the nest's plane, 2 mm from
        // the seat along its axis, which is the drop's distance from the nest in `world`.
        assert!(number(row, "position_error").expect("an error") < 1e-6, "{row:?}");
        let error = [number(row, "error_x"), number(row, "error_y"), number(row, "error_z")].map(|v| v.expect("an error"));
        assert!((nalgebra::Vector3::from(error) - (expected - t)).norm() < 1e-6, "{row:?}");
        assert!((nalgebra::Vector3::from(error).norm() - 2.0).abs() < 1e-6, "{row:?}");
        // The plate was picked from the rack first, or from the station before.
        assert!(!row["pick_x"].is_empty());
    }
    assert_eq!(at_stations, result.world.placements.len());
    assert!(at_stations > 0);
}

#[test]
fn a_monte_carlo_report_draws_a_histogram_per_station() {
    let dir = temp_dir("monte-carlo");
    let out = labflow(&[
        "dry-run",
        "protocols/cmc.lab",
        "--param",
        "cycles=1",
        "--runs",
        "6",
        "--report",
        dir.to_str().expect("utf-8"),
        "--format",
        "json",
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let result: Value = serde_json::from_slice(&out.stdout).expect("json");
    let stations = result["stations"].as_object().expect("stations");
    assert!(!stations.is_empty());
    let mut files: Vec<String> = std::fs::read_dir(&dir).expect("a dir").filter_map(|e| e.ok()?.file_name().into_string().ok()).collect();
    files.sort();
    let mut expected: Vec<String> = stations.keys().map(|s| format!("handover-{s}.svg")).collect();
    expected.sort();
    assert_eq!(files, expected);
    for file in &files {
        let pixmap = render(&dir.join(file));
        assert!(pixels_of(&pixmap, DONE) > 500, "{file} has bars");
    }
}

#[test]
fn a_report_of_a_cut_off_or_foreign_file_is_partial_or_an_error() {
    let dir = temp_dir("bad");
    let full = temp_dir("bad-full");
    dry_run_report("protocols/cmc.lab", &["--param", "cycles=2"], &full);
    let bytes = std::fs::read(full.join("run.mcap")).expect("recorded");

    // Cut in half: a partial report, said so.
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).expect("written");
    let out_dir = dir.join("cut");
    let out = labflow(&["report", cut.to_str().expect("utf-8"), "--out", out_dir.to_str().expect("utf-8")]);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stderr).contains("cut off"));
    let steps = rows(&out_dir.join("steps.csv"));
    assert!(!steps.is_empty() && steps.len() < rows(&full.join("steps.csv")).len());

    // Cut inside its header, or not an MCAP file, or an MCAP file of someone else's: an error.
    for (name, data) in [("header.mcap", bytes[..12].to_vec()), ("text.mcap", b"not a recording".to_vec()), ("empty.mcap", Vec::new())] {
        let path = dir.join(name);
        std::fs::write(&path, &data).expect("written");
        let out = labflow(&["report", path.to_str().expect("utf-8"), "--out", dir.join("x").to_str().expect("utf-8")]);
        assert_eq!(out.status.code(), Some(1), "{name}: {}", String::from_utf8_lossy(&out.stderr));
        assert!(String::from_utf8_lossy(&out.stderr).starts_with("error: "), "{name}");
    }
    let foreign = dir.join("foreign.mcap");
    {
        let mut writer = mcap::Writer::new(std::io::BufWriter::new(std::fs::File::create(&foreign).expect("created"))).expect("a writer");
        writer.finish().expect("closed");
    }
    let out = labflow(&["report", foreign.to_str().expect("utf-8"), "--out", dir.join("y").to_str().expect("utf-8")]);
    assert_eq!(out.status.code(), Some(1), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stderr).contains("not a labflow recording"));
    let out = labflow(&["report", dir.join("missing.mcap").to_str().expect("utf-8"), "--out", dir.join("z").to_str().expect("utf-8")]);
    assert_eq!(out.status.code(), Some(2));
}
