//! A replay's feed: a run whose measuring and acting steps are answered from readings takes the
//! readings' values and failures, not its devices'. Checked against known shifts: readings
//! moved by a known offset move the picks by exactly that offset, and a failure put into the
//! readings is retried as the protocol says.

use labflow_check::loader::DiskFileSystem;
use labflow_check::plan::Plan;
use labflow_check::value::RtValue;
use labflow_drivers::sim::SimConfig;
use labflow_runtime::dryrun::{dry_run, DryRun, DryRunOptions};
use labflow_runtime::exec::feed::{Feed, Reading};
use labflow_runtime::exec::observe::{Observer, RunEvent, RunObserver};
use labflow_runtime::journal::StepResult;
use nalgebra::{Translation3, Vector3};
use std::path::Path;
use std::sync::{Arc, Mutex};

fn plan_file(path: &str, params: &[(&str, &str)]) -> Plan {
    let checked = labflow_check::check_file(Path::new(path), &DiskFileSystem).expect("readable");
    let params: Vec<(String, String)> = params.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect();
    checked.plan(None, &params).expect("plans")
}

fn scanner_pick() -> Plan {
    plan_file(concat!(env!("CARGO_MANIFEST_DIR"), "/../../protocols/scanner_pick.lab"), &[("targets", "3")])
}

/// Every reading and every pick's commanded target of a run.
#[derive(Default)]
struct Seen {
    readings: Mutex<Vec<Reading>>,
    picks: Mutex<Vec<[f64; 4]>>,
}

impl RunObserver for Seen {
    fn event(&self, event: &RunEvent) {
        match event {
            RunEvent::Reading(reading) => self.readings.lock().expect("not poisoned").push((**reading).clone()),
            RunEvent::Handled(h) if h.kind == "pick" => self.picks.lock().expect("not poisoned").push(h.target),
            _ => {}
        }
    }
}

fn run(plan: &Plan, feed: Option<Vec<Reading>>) -> (DryRun, Arc<Seen>, Option<Arc<Feed>>) {
    let seen = Arc::new(Seen::default());
    let feed = feed.map(|readings| Arc::new(Feed::new(readings)));
    let mut options = DryRunOptions { sim: SimConfig { seed: 5, ..SimConfig::default() }, ..DryRunOptions::default() };
    options.exec.observer = Some(Observer(seen.clone()));
    options.exec.feed = feed.clone();
    (dry_run(plan, &options), seen, feed)
}

#[test]
fn every_step_that_measures_or_acts_tells_its_reading() {
    let (result, seen, _) = run(&scanner_pick(), None);
    assert!(result.success, "{:?}", result.run.failure);
    let readings = seen.readings.lock().expect("not poisoned").clone();
    let count = |kind: &str| readings.iter().filter(|r| r.kind == kind).count();
    // Three targets: three presses, three measurements, three picks and places, and the moves
    // home (one per target).
    assert_eq!((count("wait for"), count("measure"), count("pick"), count("place")), (3, 3, 3, 3));
    assert!(readings
        .iter()
        .filter(|r| r.kind == "measure")
        .all(|r| r.subject == "pls" && matches!(r.result, Some(StepResult::Measured { value: RtValue::Pose(_) }))));
    assert!(readings.iter().filter(|r| r.kind == "pick").all(|r| r.subject == "ur" && r.result.is_none() && r.failure.is_none()));
}

#[test]
fn a_fed_run_picks_where_the_readings_say_not_where_its_devices_measured() {
    let plan = scanner_pick();
    let (_, seen, _) = run(&plan, None);
    let readings = seen.readings.lock().expect("not poisoned").clone();
    let before = seen.picks.lock().expect("not poisoned").clone();
    assert_eq!(before.len(), 3);

    // Each measured target moved 30 mm along x and -20 mm along y, in `world`.
    let shift = Translation3::from(Vector3::new(30.0, -20.0, 0.0));
    let moved: Vec<Reading> = readings
        .iter()
        .cloned()
        .map(|mut r| {
            if let Some(StepResult::Measured { value: RtValue::Pose(pose) }) = &mut r.result {
                pose.pose = shift * pose.pose;
            }
            r
        })
        .collect();
    let (result, seen, feed) = run(&plan, Some(moved.clone()));
    let after = seen.picks.lock().expect("not poisoned").clone();
    assert_eq!(after.len(), 3, "{:?}", result.run.failure);
    for (a, b) in before.iter().zip(&after) {
        assert!((b[0] - a[0] - 30.0).abs() < 1e-6 && (b[1] - a[1] + 20.0).abs() < 1e-6 && (b[2] - a[2]).abs() < 1e-6, "{a:?} → {b:?}");
    }
    let report = feed.expect("fed").report();
    assert_eq!(report.used, moved.len());
    assert!(report.unused.is_empty() && report.unrecorded.is_empty(), "{report:?}");
    // The objects are where the simulated person pointed; a pick 36 mm off one may miss it in
    // the simulator, and then the readings' outcome (held) wins.
    assert!(report.overruled.iter().all(|n| n.kind == "pick" || n.kind == "place"), "{report:?}");
    assert!(result.run.failure.is_none());
}

#[test]
fn a_failure_in_the_readings_is_handled_as_the_protocol_says() {
    let plan = scanner_pick();
    let (clean, seen, _) = run(&plan, None);
    assert_eq!(clean.run.retries, 0);
    let mut readings = seen.readings.lock().expect("not poisoned").clone();
    // The second pick's grasp was lost; the protocol retries a pick once.
    let second = readings.iter().enumerate().filter(|(_, r)| r.kind == "pick").nth(1).map(|(i, _)| i).expect("two picks");
    let mut failed = readings[second].clone();
    failed.failure = Some("grasp-lost".to_string());
    failed.reason = Some("the part slipped out of the fingers".to_string());
    readings.insert(second, failed);
    let (result, _, feed) = run(&plan, Some(readings.clone()));
    assert!(result.run.failure.is_none(), "{:?}", result.run.failure);
    assert_eq!(result.run.retries, 1);
    assert!(result.run.logs.iter().any(|l| l.text.contains("retry 1 of 1") && l.text.contains("the part slipped out of the fingers")));
    assert_eq!(feed.expect("fed").report().used, readings.len());
}

#[test]
fn steps_the_readings_do_not_cover_run_on_the_simulator_and_are_named() {
    let plan = scanner_pick();
    let (_, seen, _) = run(&plan, None);
    let readings: Vec<Reading> = seen.readings.lock().expect("not poisoned").iter().filter(|r| r.kind != "measure").cloned().collect();
    let (result, _, feed) = run(&plan, Some(readings));
    assert!(result.success, "{:?}", result.run.failure);
    let report = feed.expect("fed").report();
    assert_eq!(report.unrecorded.len(), 3);
    assert!(report.unrecorded.iter().all(|n| n.kind == "measure" && n.subject == "pls"));
}
