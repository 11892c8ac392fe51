//! The executor against the simulated lab: the reference workflows, the localization
//! strategies, faults and their handlers, concurrency, virtual time.

use labflow_check::loader::{DiskFileSystem, FileSystem};
use labflow_check::plan::{Plan, Rough};
use labflow_drivers::model::Seating;
use labflow_drivers::sim::{Fault, FaultKind, FaultWhen, SimConfig};
use labflow_runtime::dryrun::{dry_run, monte_carlo, DryRun, DryRunOptions, Problem};
use std::path::Path;

struct NoFiles;

impl FileSystem for NoFiles {
    fn read(&self, path: &Path) -> std::io::Result<String> {
        Err(std::io::Error::new(std::io::ErrorKind::NotFound, path.display().to_string()))
    }
}

fn plan_file(path: &str) -> Plan {
    let checked = labflow_check::check_file(Path::new(path), &DiskFileSystem).expect("readable");
    checked.plan(None, &[]).expect("plans")
}

fn plan_source(source: &str) -> Plan {
    let checked = labflow_check::check("test.lab", source, None, &NoFiles);
    let errors: Vec<String> = checked.diagnostics.iter().filter(|d| d.is_error()).map(|d| format!("{} {}", d.code, d.message)).collect();
    assert!(errors.is_empty(), "{errors:#?}");
    checked.plan(None, &[]).expect("plans")
}

/// The codes of a check's diagnostics, in order.
fn codes(checked: &labflow_check::Checked) -> Vec<&'static str> {
    checked.diagnostics.iter().map(|d| d.code).collect()
}

/// The one-based line of the first line containing `text`.
fn line_of(source: &str, text: &str) -> usize {
    source.lines().position(|l| l.contains(text)).expect("present") + 1
}

fn run(plan: &Plan, config: SimConfig) -> DryRun {
    dry_run(plan, &DryRunOptions { sim: config, ..DryRunOptions::default() })
}

/// The declared durations of the actions on the one path `protocols/cmc.lab` takes, in seconds
/// (`stdlib/instruments.lab`; the protocol's stations override none of them). Each of its five
/// cycles runs `receive`, `run` and `give` once at each of the three stations:
///
/// - pipetting station: 20 s + 6 min + 20 s = 20 + 360 + 20 = 400 s
/// - plate sealer:      15 s + 45 s + 15 s  = 15 + 45 + 15  =  75 s
/// - plate reader:      15 s + 2 min + 15 s = 15 + 120 + 15 = 150 s
///
/// 400 + 75 + 150 = 625 s a cycle; 5 × 625 = 3,125 s (52 min 5 s), over 5 × 3 × 3 = 45 actions.
const CMC_ACTIONS_S: f64 = 3_125.0;

/// What a cycle of `cmc.lab` can spend on everything but actions, at most, in the simulator
/// (`drivers/src/sim/devices.rs`), in seconds. Virtual time only moves on to the end of a device
/// call's wait, so the run lasts at most as long as all of its device calls together; this is the
/// sum of the longest each non-action call can take (the figures are the simulator's, the lab's
/// and `check::motion`'s):
///
/// - an arm move takes `max(distance / speed, angle / 90°/s) + 0.2 s`. Both ends of any move are
///   within the GoFa's 950 mm reach of its base (the limiter refuses any target, or probe start
///   or end, beyond it), give or take the arm's noise (σ 0.05 mm; 1 mm is 20 σ), so a move is at
///   most 2 × 951 = 1,902 mm: at the lab's 250 mm/s, 7.608 s, more than a half turn's 2 s; so a
///   long move takes at most 7.808 s;
/// - a pick or a place is a long move above the target, 50 mm down at half speed (51 mm with
///   noise: 51 / 125 + 0.2 = 0.608 s), the gripper (0.5 s), 50 mm up (51 / 250 + 0.2 = 0.404 s):
///   7.808 + 0.608 + 0.5 + 0.404 = 9.32 s. A cycle has eight: the pick from the rack, a place and
///   a pick at each station, the place at the rack: 8 × 9.32 = 74.56 s;
/// - a `cv + touch` localization is a long move of the camera above the marker (7.808 s), one
///   marker detection (1/30 s) and six guarded moves, each at most its travel (3 × the 10 mm probe
///   approach = 30 mm) at the 10 mm/s probe speed, plus 1 s: 4 s. 7.808 + 1/30 + 24 = 31.8413 s,
///   three a cycle: 95.524 s (rounded up);
/// - each `goto` drives to another dock (the stations have a dock each, and each cycle starts
///   from the reader's): 30 s, three a cycle: 90 s;
/// - tokio's timer wakes a wait at the next whole millisecond: at most 1 ms more for each of the
///   3 + 27 + 8 + 3 + 18 = 59 non-action waits of a cycle (drives, arm moves, grips, detections,
///   touches): 0.059 s. (An action starts on a millisecond and lasts whole seconds: never late.)
///
/// 74.56 + 95.524 + 90 + 0.059 = 260.143 s a cycle.
const CMC_MOTION_PER_CYCLE_S: f64 = 260.143;

#[test]
fn the_cmc_protocol_lasts_its_actions_and_at_most_its_motions_more() {
    let result = run(&plan_file(concat!(env!("CARGO_MANIFEST_DIR"), "/../../protocols/cmc.lab")), SimConfig::default());
    assert!(result.run.failure.is_none(), "{:?}", result.run.failure);
    // The one path: no retry and no recover block ran, so each action ran exactly once a cycle.
    assert_eq!((result.run.retries, result.run.recovered), (0, 0));
    let actions: Vec<_> = result.run.timeline.iter().filter(|e| e.kind == "action").collect();
    assert_eq!(actions.len(), 45);
    // The simulated instrument waits exactly its declared duration: the actions' total in the
    // timeline is the declared total, to the clock's nanosecond.
    let total_ns: u64 = actions.iter().map(|e| (e.duration * 1e9).round() as u64).sum();
    assert_eq!(total_ns, 3_125_000_000_000);
    // Actions never overlap (each claims its station, a station's three follow one another, and
    // the stations and the cycles follow one another), so the run lasts at least their total; and
    // at most the motions' allowance more.
    let duration = result.run.duration;
    assert!(duration >= CMC_ACTIONS_S, "{duration} s");
    let allowance = 5.0 * CMC_MOTION_PER_CYCLE_S;
    assert!(duration <= CMC_ACTIONS_S + allowance, "{duration} s is more than {CMC_ACTIONS_S} + {allowance} s");
    // Five cycles of three placements.
    assert_eq!(result.world.placements.len(), 15);
    for station in ["pipetting", "sealer", "reader"] {
        assert_eq!(result.world.placements.iter().filter(|p| p.station == station).count(), 5, "{station}");
    }
    // Placements are close: the touch localization is millimetre-accurate.
    let worst = result.world.placements.iter().map(|p| p.position_error.get()).fold(0.0, f64::max);
    assert!(worst < 3.0, "worst placement {worst:.2} mm");
    // The timeline is in order and no entry ends after the run.
    let mut last = 0.0;
    for entry in &result.run.timeline {
        assert!(entry.start >= last - 1e-9);
        last = entry.start;
        assert!(entry.start + entry.duration <= duration + 1e-6);
    }
}

#[test]
fn the_qr_protocol_sorts_every_part_into_its_bin() {
    let config = SimConfig::default();
    let parts = config.qr_items;
    let result = run(&plan_file(concat!(env!("CARGO_MANIFEST_DIR"), "/../../protocols/qr_sort.lab")), config);
    assert!(result.success, "{:?}", result.run.failure);
    assert_eq!(result.world.sorted.len(), parts);
    assert!(result.world.sorted.iter().all(|s| s.correct));
    assert_eq!(result.world.left_on_zones, vec![("table".to_string(), 0)]);
    // Each part is picked within the vacuum cup's 5 mm.
    assert!(result.world.picks.iter().all(|p| p.held && p.error.get() < 5.0));
}

#[test]
fn a_loop_until_the_table_is_empty_that_ends_with_parts_unseen_does_not_succeed() {
    // `repeat until table.empty` ends when a scan reads nothing. When the camera misses every
    // sticker, the first scan ends it with all 22 parts on the table: the run did not do its
    // work, and says so.
    let plan = plan_file(concat!(env!("CARGO_MANIFEST_DIR"), "/../../protocols/qr_sort.lab"));
    let blind = run(&plan, SimConfig { qr_miss: 1.0, ..SimConfig::default() });
    assert!(blind.run.failure.is_none());
    assert_eq!(blind.world.left_on_zones, vec![("table".to_string(), 22)]);
    assert_eq!(blind.run.seen_empty, ["table"]);
    assert_eq!(blind.problems, [Problem::PartsUnseen]);
    assert!(!blind.success && blind.failed());
    // A scan that misses some stickers: later scans read what earlier ones missed, and only a run
    // whose last scan missed what was left reports it.
    let mut unseen = 0;
    for seed in 1..=12 {
        let result = run(&plan, SimConfig { seed, qr_miss: 0.5, ..SimConfig::default() });
        let left = result.world.left_on_zones.iter().map(|(_, n)| n).sum::<usize>();
        assert_eq!(result.problems.contains(&Problem::PartsUnseen), left > 0, "seed {seed}: {:?}", result.problems);
        unseen += usize::from(left > 0);
    }
    eprintln!("{unseen} of 12 runs ended with parts unseen at a miss rate of one in two");
}

#[test]
fn a_plate_let_go_high_above_its_nest_is_dropped_there_not_placed() {
    // 250 mm above the handover: the plate falls onto the nest (its walls stand 10 mm at most),
    // so each release is judged at the station below it, dropped high, and the run cannot
    // succeed. The height is no error in the nest's plane: there the error is the localization's
    // alone, the few millimetres the placements below show.
    let source = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../protocols/cmc.lab")).expect("readable");
    let dropped =
        source.replacen("place plate at s.handover + offset(z: 2 mm) with r2", "place plate at s.handover + offset(z: 250 mm) with r2", 1);
    assert_ne!(dropped, source);
    let result = run(&plan_source(&dropped), SimConfig::default());
    assert_eq!(result.world.placements.len(), 15, "every release over a nest is judged there");
    for station in ["pipetting", "sealer", "reader"] {
        assert_eq!(result.world.placements.iter().filter(|p| p.station == station).count(), 5, "{station}");
    }
    for p in &result.world.placements {
        assert_eq!(p.outcome, Seating::DroppedHigh, "{p:?}");
        // The offset is along the world's z, the nest's upward normal up to the instrument's
        // tilt as localized (well under a degree: cos 1° × 250 = 249.96 mm).
        assert!((p.height.get() - 250.0).abs() < 5.0, "{p:?}");
        assert!(p.position_error.get() < 5.0, "{p:?}");
    }
    assert!(!result.success);
}

#[test]
fn the_simulated_probe_has_the_noise_its_declaration_gives() {
    let source = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../protocols/cmc.lab")).expect("readable");
    let noisy = source.replacen("tool: probe { tip: 10 mm, stem: 30 mm }", "tool: probe { tip: 10 mm, stem: 30 mm, noise: 1 mm }", 1);
    assert_ne!(noisy, source);
    let mean = |plan: &Plan, touch: Option<f64>| {
        let mut options = DryRunOptions::default();
        options.sim.errors.touch_sigma_mm = touch;
        let mc = monte_carlo(plan, &options, 20, 2, &|_| {});
        mc.stations.values().map(|s| s.mean_mm * s.placements as f64).sum::<f64>() / mc.placements.max(1) as f64
    };
    let (quiet, loud) = (plan_file(concat!(env!("CARGO_MANIFEST_DIR"), "/../../protocols/cmc.lab")), plan_source(&noisy));
    let (default, declared) = (mean(&quiet, None), mean(&loud, None));
    // Ten times the contact noise: the fit's share of the error grows well past everything else.
    assert!(declared > 2.0 * default, "declared 1 mm: {declared:.2} mm, default 0.1 mm: {default:.2} mm");
    // The simulator's own figure, when given, overrides the declaration.
    let overridden = mean(&loud, Some(0.1));
    assert!((overridden - default).abs() < 0.2 * default, "{overridden:.2} against {default:.2}");
}

#[test]
fn parts_in_the_wrong_bin_fail_the_run() {
    let source = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../protocols/qr_sort.lab")).expect("readable");
    let wrong = source.replacen("drop[bin_for(item.label)]", "drop[\"A\"]", 1);
    assert_ne!(wrong, source);
    let result = run(&plan_source(&wrong), SimConfig::default());
    assert!(result.run.failure.is_none());
    assert!(result.world.sorted.iter().any(|s| !s.correct) && result.world.sorted.iter().any(|s| s.correct));
    assert!(!result.success);
}

#[test]
fn the_scanner_protocol_picks_at_the_scanned_targets() {
    let result = run(&plan_file(concat!(env!("CARGO_MANIFEST_DIR"), "/../../protocols/scanner_pick.lab")), SimConfig::default());
    assert!(result.success, "{:?}", result.run.failure);
    assert_eq!(result.world.picks.len(), 24);
    assert!(result.world.picks.iter().all(|p| p.held));
    // With landmarks placed to ±5 mm and 1.8 mm frame noise averaged over 30 frames, the pick
    // error is a few millimetres, as the published study found (about 3 mm).
    let mean = result.world.picks.iter().map(|p| p.error.get()).sum::<f64>() / 24.0;
    assert!((0.5..8.0).contains(&mean), "mean pick error {mean:.2} mm");
}

#[test]
fn the_same_seed_gives_the_same_run() {
    let plan = plan_file(concat!(env!("CARGO_MANIFEST_DIR"), "/../../protocols/cmc.lab"));
    let config = SimConfig { seed: 7, ..SimConfig::default() };
    let a = run(&plan, config.clone());
    let b = run(&plan, config);
    assert_eq!(a.world, b.world);
    assert_eq!(a.run.duration, b.run.duration);
    let c = run(&plan, SimConfig { seed: 8, ..SimConfig::default() });
    assert_ne!(a.world.placements, c.world.placements);
}

#[test]
fn monte_carlo_is_the_same_on_one_thread_or_two() {
    let plan = plan_file(concat!(env!("CARGO_MANIFEST_DIR"), "/../../protocols/cmc.lab"));
    let options = DryRunOptions::default();
    let one = monte_carlo(&plan, &options, 12, 1, &|_| {});
    let two = monte_carlo(&plan, &options, 12, 2, &|_| {});
    assert_eq!(one, two);
    assert_eq!(one.runs, 12);
    assert_eq!(one.placements, 12 * 15);
}

/// Localization strategies under instrument rotations of ±90°, as in the published comparison:
/// CV + touch well above CV, CV above VL.
#[test]
fn localization_strategies_rank_as_published() {
    let plan = plan_file(concat!(env!("CARGO_MANIFEST_DIR"), "/../../protocols/cmc.lab"));
    let rate = |rough: Rough, touch: bool| {
        let mut options = DryRunOptions::default();
        options.sim.errors.disturbance_deg = 90.0;
        options.exec.strategy = Some((Some(rough), touch));
        monte_carlo(&plan, &options, 40, 2, &|_| {})
    };
    let vl = rate(Rough::Vl, false);
    let cv = rate(Rough::Cv, false);
    let cv_touch = rate(Rough::Cv, true);
    let mean_error = |mc: &labflow_runtime::dryrun::MonteCarlo| {
        mc.stations.values().map(|s| s.mean_mm * s.placements as f64).sum::<f64>() / mc.placements.max(1) as f64
    };
    eprintln!(
        "placement success at ±90°: vl {:.1}%, cv {:.1}%, cv + touch {:.1}%; mean error vl {:.1} mm, cv {:.1} mm, cv + touch {:.2} mm",
        vl.placement_rate * 100.0,
        cv.placement_rate * 100.0,
        cv_touch.placement_rate * 100.0,
        mean_error(&vl),
        mean_error(&cv),
        mean_error(&cv_touch)
    );
    assert!(cv_touch.placement_rate > 0.8, "cv + touch {:.3}", cv_touch.placement_rate);
    assert!(cv_touch.placement_rate > cv.placement_rate + 0.3);
    assert!(cv.placement_rate >= vl.placement_rate);
    // VL cannot see the rotation at all: its errors are tens of millimetres, CV's a few.
    assert!(mean_error(&cv) * 5.0 < mean_error(&vl));
    assert!(mean_error(&cv_touch) * 3.0 < mean_error(&cv));
}

const TWO_ARMS: &str = r#"
use std::arms::ur5e
lab cell {
  arm a: ur5e { mount: pose() in world, gripper: fingers { open: 80 mm } }
  arm b: ur5e { mount: pose(x: 1 m) in world, gripper: fingers { open: 80 mm } }
  storage rack { at: pose(x: 300 mm, z: 100 mm) in world }
  storage shelf { at: pose(x: 700 mm, z: 100 mm) in world }
}
"#;

#[test]
fn steps_on_different_arms_run_at_once_and_a_wait_waits_for_both() {
    let plan = plan_source(&format!(
        "{TWO_ARMS}\nprotocol p() {{\n  move a to pose(x: 400 mm, z: 300 mm) in world\n  move b to pose(x: 600 mm, z: 300 mm) in world\n  wait 1 s\n  move a to pose(x: 300 mm, z: 300 mm) in world\n}}"
    ));
    let result = run(&plan, SimConfig::default());
    let timeline = &result.run.timeline;
    assert_eq!(timeline.len(), 4, "{timeline:#?}");
    let (first, second, wait, last) = (&timeline[0], &timeline[1], &timeline[2], &timeline[3]);
    // The two moves overlap.
    assert!(second.start < first.start + first.duration - 1e-6, "{first:?} {second:?}");
    // The wait starts once both are done, and the next move after the wait.
    assert!(wait.start >= first.start + first.duration - 1e-9 && wait.start >= second.start + second.duration - 1e-9);
    assert!((last.start - (wait.start + 1.0)).abs() < 1e-6);
}

#[test]
fn waits_cost_virtual_time_only() {
    let plan = plan_source("protocol p() {\n  wait 1 h\n  wait 30 min + 30 s\n}");
    let result = run(&plan, SimConfig::default());
    assert!((result.run.duration - 5430.0).abs() < 1e-6, "{}", result.run.duration);
}

const GRIP: &str = r#"
protocol p() {
  pick plate from rack with a
  place plate at shelf with a
}
"#;

#[test]
fn an_unhandled_failure_stops_the_run_and_says_where() {
    let plan = plan_source(&format!("{TWO_ARMS}{GRIP}"));
    let config = SimConfig { faults: vec![Fault { kind: FaultKind::GraspLost, when: FaultWhen::Occurrence(1) }], ..SimConfig::default() };
    let result = run(&plan, config);
    let failure = result.run.failure.expect("the run stops");
    assert_eq!(failure.kind, "pick");
    assert_eq!(failure.failure.name(), "grasp-lost");
    assert_eq!(failure.location.line, line_of(&format!("{TWO_ARMS}{GRIP}"), "pick plate"));
    assert!(!result.success);
}

#[test]
fn retries_and_recover_blocks_handle_failures() {
    let retried = plan_source(&format!("{TWO_ARMS}{}", GRIP.replace("with a\n  place", "with a on failure retry 2\n  place")));
    let config = SimConfig { faults: vec![Fault { kind: FaultKind::GraspLost, when: FaultWhen::Occurrence(1) }], ..SimConfig::default() };
    let result = run(&retried, config.clone());
    assert!(result.run.failure.is_none(), "{:?}", result.run.failure);
    assert_eq!(result.run.retries, 1);
    let recovered = plan_source(&format!(
        "{TWO_ARMS}\nprotocol p() {{\n  repeat 1 {{\n    pick plate from rack with a\n    place plate at shelf with a\n  }} recover {{\n    log \"gave up\"\n  }}\n}}"
    ));
    let result = run(&recovered, config);
    assert!(result.run.failure.is_none());
    assert_eq!(result.run.recovered, 1);
    assert_eq!(result.run.recovered_failures.iter().map(|k| k.name()).collect::<Vec<_>>(), vec!["grasp-lost"]);
    assert!(result.run.logs.iter().any(|l| l.text == "gave up"));
    assert!(!result.success, "a recovered run did not do what it set out to");
}

#[test]
fn every_fault_kind_can_be_injected() {
    let cmc = plan_file(concat!(env!("CARGO_MANIFEST_DIR"), "/../../protocols/cmc.lab"));
    let qr = plan_file(concat!(env!("CARGO_MANIFEST_DIR"), "/../../protocols/qr_sort.lab"));
    for (kind, plan, expected) in [
        (FaultKind::MarkerNotSeen, &cmc, "marker-not-seen"),
        (FaultKind::NoContact, &cmc, "no-contact"),
        (FaultKind::InstrumentError, &cmc, "instrument-error"),
        (FaultKind::Disconnect, &cmc, "disconnect"),
        (FaultKind::GraspLost, &cmc, "grasp-lost"),
        (FaultKind::QrUnreadable, &qr, "qr-unreadable"),
    ] {
        // Every occurrence fails, so the retries run out and the protocol's recover block runs.
        let config = SimConfig { faults: vec![Fault { kind, when: FaultWhen::Probability(1.0) }], ..SimConfig::default() };
        let result = run(plan, config);
        assert!(!result.world.faults.is_empty(), "{kind:?} was not injected");
        assert!(result.world.faults.iter().all(|(k, _)| k == expected));
        assert_eq!(result.run.recovered_failures.iter().map(|k| k.name()).collect::<Vec<_>>(), vec![expected], "{kind:?}");
        assert!(!result.success);
    }
}

#[test]
fn a_fault_at_a_step_fires_once_that_step_has_started() {
    let plan = plan_file(concat!(env!("CARGO_MANIFEST_DIR"), "/../../protocols/cmc.lab"));
    // Step 5 is the first `place` at a station in the plan (ids follow the source).
    let place = plan.walk().into_iter().find(|s| s.kind.name() == "place").expect("a place").id;
    let config = SimConfig { faults: vec![Fault { kind: FaultKind::Disconnect, when: FaultWhen::Step(place) }], ..SimConfig::default() };
    let result = run(&plan, config);
    assert_eq!(result.world.faults.len(), 1);
    assert!(result.world.faults[0].1 >= place);
}

#[test]
fn a_run_time_mistake_names_its_line() {
    // A bin label that only exists at run time: the plan cannot know it.
    let source = r#"
use std::arms::mg400
lab cell {
  arm mg: mg400 { mount: pose() in world, gripper: vacuum { output: 1 }, camera: eye }
  camera eye { mount: pose(roll: 180 deg) in mg.tool }
  zone table { camera: eye, observe: pose(x: 270 mm, z: 170 mm) in mg.base, pick_z: 22 mm }
  bins drop { "A": pose(x: 60 mm, y: 280 mm, z: 60 mm) in mg.base }
}
protocol p() {
  repeat 1 {
    let items = scan qr on table with eye
    for item in items {
      pick item from item.pose with mg
      place item at drop[item.label + "-missing"] with mg
    }
  } recover { log "a mistake is not a device failure: recover does not catch it" }
}
"#;
    let result = run(&plan_source(source), SimConfig::default());
    let failure = result.run.failure.expect("stops");
    assert_eq!(failure.kind, "place");
    assert_eq!(failure.failure.name(), "error");
    assert!(failure.reason.contains("-missing"), "{}", failure.reason);
    assert_eq!(failure.location.line, line_of(source, "place item"));
    assert_eq!(result.run.recovered, 0);
}

#[test]
fn a_loop_that_never_ends_is_stopped() {
    let plan = plan_source("protocol p() {\n  repeat until false {\n    wait 1 s\n  }\n}");
    let options =
        DryRunOptions { exec: labflow_runtime::exec::ExecOptions { max_iterations: 50, ..Default::default() }, ..DryRunOptions::default() };
    let result = dry_run(&plan, &options);
    let failure = result.run.failure.expect("stopped");
    assert!(failure.reason.contains("50 iterations"), "{}", failure.reason);
    assert!((result.run.duration - 50.0).abs() < 1e-6);
}

#[test]
fn an_enormous_repeat_or_endless_retries_run_into_the_step_budget() {
    // A constant count beyond the run's step budget is the checker's to refuse (E0205), before
    // anything runs.
    let checked = labflow_check::check("t.lab", "protocol p() {\n  repeat 18446744073709551615 {\n    wait 1 s\n  }\n}", None, &NoFiles);
    assert_eq!(codes(&checked), ["E0205"]);
    // A count only known during the run (a script's, drawn at random so the checker cannot run
    // it) runs into the budget instead: the largest count there is, without a budget this would
    // run for ever.
    let options =
        DryRunOptions { exec: labflow_runtime::exec::ExecOptions { max_steps: 1000, ..Default::default() }, ..DryRunOptions::default() };
    let source = "script fn many() -> count { if random() < 2.0 { 9223372036854775807 } else { 0 } }\nprotocol p() {\n  repeat many() {\n    wait 1 s\n  }\n}";
    let result = dry_run(&plan_source(source), &options);
    let failure = result.run.failure.expect("stopped");
    assert!(failure.reason.contains("went past 1000 steps"), "{}", failure.reason);
    assert_eq!(failure.location.line, 4);
    // The default budget is far above the reference workflows' few hundred steps.
    let default_budget = labflow_runtime::exec::ExecOptions::default().max_steps;
    assert!(default_budget >= 10_000_000, "{default_budget}");
}

#[test]
fn absurd_waits_and_frame_counts_are_errors_not_panics_or_hangs() {
    // Constants beyond the run's bounds are check errors (E0205), never a stop mid-run.
    let checked = labflow_check::check("t.lab", "protocol p() {\n  wait 99999999999999999999999 h\n}", None, &NoFiles);
    assert_eq!(codes(&checked), ["E0205"]);
    assert!(checked.diagnostics[0].message.contains("at most a year"), "{}", checked.diagnostics[0].message);
    // A duration only known during the run is refused at its line.
    let source = "script fn long() -> duration { if random() < 2.0 { quantity(99999999999.0, \"h\") } else { quantity(1.0, \"s\") } }\nprotocol p() {\n  wait long()\n}";
    let failure = dry_run(&plan_source(source), &DryRunOptions::default()).run.failure.expect("refused");
    assert!(failure.reason.contains("at most a year"), "{}", failure.reason);
    assert_eq!(failure.location.line, 3);
    // A year is fine, and costs no wall time.
    let plan = plan_source("protocol p() {\n  wait 8760 h\n}");
    let result = dry_run(&plan, &DryRunOptions::default());
    assert!(result.run.failure.is_none(), "{:?}", result.run.failure);
    assert!((result.run.duration - 8760.0 * 3600.0).abs() < 1e-3);
    let source = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../protocols/scanner_pick.lab")).expect("readable");
    let many = source.replacen("over 30 frames", "over 99999999999 frames", 1);
    assert_ne!(many, source);
    let checked = labflow_check::check("t.lab", &many, None, &NoFiles);
    assert_eq!(codes(&checked), ["E0205"]);
    assert!(checked.diagnostics[0].message.contains("at most 100,000 frames"), "{}", checked.diagnostics[0].message);
}

#[test]
fn a_cancelled_run_stops_every_device() {
    let plan = plan_source(&plan_text());
    let cancel = std::sync::Arc::new(labflow_runtime::exec::Cancel::new());
    let mut options = DryRunOptions::default();
    options.exec.cancel = Some(cancel.clone());
    // Cancel before the run starts: the request is kept until the run waits on it.
    cancel.cancel("the operator stopped it");
    let result = dry_run(&plan, &options);
    let failure = result.run.failure.expect("cancelled");
    assert_eq!(failure.failure.name(), "cancelled");
    assert_eq!(failure.reason, "the operator stopped it");
    assert!(result.run.duration < 1.0, "the hour's wait was not waited: {}", result.run.duration);
    assert!(result.run.timeline.iter().all(|e| e.kind != "move"));
    // It says where it stopped, and both arms were told to stop.
    assert_eq!((failure.kind, failure.location.line), ("wait", line_of(&plan_text(), "wait 1 h")));
    let mut stopped = result.world.stopped.clone();
    stopped.sort();
    assert_eq!(stopped, ["a", "b"]);
}

fn plan_text() -> String {
    format!("{TWO_ARMS}\nprotocol p() {{\n  wait 1 h\n  move a to pose(x: 400 mm, z: 300 mm) in world\n}}")
}

#[test]
fn a_base_move_waits_for_the_arms_it_carries() {
    let source = r#"
use std::arms::ur5e
use std::bases::mir250
lab cell {
  base b: mir250 { arms: [a] }
  arm a: ur5e { mount: pose() in world }
  arm free: ur5e { mount: pose(y: 2 m) in world }
  station s { dock: "s", at: pose(x: 500 mm) in world }
}
protocol p() {
  move a to pose(x: 400 mm, z: 300 mm) in world
  move free to pose(x: 700 mm, y: 2 m, z: 300 mm) in world
  goto s recover { log "x" }
}
"#;
    let result = run(&plan_source(source), SimConfig::default());
    let timeline = &result.run.timeline;
    let (arm_move, free_move, drive) = (&timeline[0], &timeline[1], &timeline[2]);
    assert_eq!(drive.kind, "goto");
    // The free arm moves at once with the first; the base leaves only after its own arm is done.
    assert!(free_move.start < arm_move.start + arm_move.duration);
    assert!(drive.start >= arm_move.start + arm_move.duration - 1e-9);
    // The free arm's longer move is still running when the base leaves: the base does not wait
    // for arms it does not carry.
    assert!(free_move.duration > arm_move.duration);
    assert!(drive.start < free_move.start + free_move.duration);
}

// --- placements judged where they happen --------------------------------------------------------

/// One arm, a rack and a sealer whose nest captures 4 mm and 2 deg (wider than the sealer's
/// tolerance of 1.5 mm and 0.5 deg), localized by its marker: in the exact simulator the
/// localization is the truth, so a release is off its seat by just the offset the protocol adds.
const NEST_CELL: &str = r#"
use std::labware::microplate_96
use std::arms::ur5e
use std::instruments::plate_sealer
lab cell {
  arm r1: ur5e { mount: pose() in world, gripper: fingers { open: 130 mm }, camera: eye }
  camera eye { mount: pose(roll: 180 deg) in r1.tool }
  storage rack { at: pose(x: 400 mm, y: -200 mm, z: 100 mm, roll: 180 deg) in world, holds: 5 of microplate_96 }
  station sealer: plate_sealer {
    at: pose(x: 450 mm, y: 150 mm, z: 50 mm) in world
    marker: aruco(id: 12, size: 30 mm, dict: "4x4_50")
    handover: pose(x: -60 mm, z: 20 mm, roll: 180 deg) in inst
    capture: 4 mm, 2 deg
  }
}
"#;

/// The one release of a plate at the sealer's handover plus `offset` (in the instrument frame,
/// whose z is up), in the exact simulator.
fn release_at_sealer(offset: &str) -> DryRun {
    let source = format!(
        "{NEST_CELL}\nprotocol p() {{\n  pick plate: microplate_96 from rack with r1\n  localize sealer using cv with r1\n  sealer.receive\n  place plate at sealer.handover + offset({offset}) with r1\n}}\n"
    );
    let result = run(&plan_source(&source), SimConfig::exact(1));
    assert!(result.run.failure.is_none(), "{offset}: {:?}", result.run.failure);
    result
}

#[test]
fn a_plate_let_go_within_the_nests_capture_seats_outside_its_tolerance() {
    // 3 mm off in a nest that captures 4 mm: seated, though the sealer's 1.5 mm tolerance is not
    // met; both are said.
    let result = release_at_sealer("x: 3 mm");
    assert_eq!(result.world.placements.len(), 1);
    let p = &result.world.placements[0];
    assert_eq!(p.station, "sealer");
    assert!((p.position_error.get() - 3.0).abs() < 1e-6, "{p:?}");
    assert!(p.height.get().abs() < 1e-6 && p.angle_error.get() < 1e-6, "{p:?}");
    assert_eq!(p.outcome, Seating::Seated);
    assert!(!p.within_tolerance);
    assert!(result.success, "a seated plate is a successful placement");
    assert!(result.problems.is_empty() && !result.failed(), "{:?}", result.problems);
    assert!(result.warnings.iter().any(|w| w.starts_with("1 placement(s) seated in the nest but let go outside")), "{:?}", result.warnings);
    let s = &result.stations["sealer"];
    assert_eq!((s.placements, s.seated, s.within_tolerance), (1, 1, 0));
}

#[test]
fn beyond_the_capture_a_plate_sits_on_the_chamfer_then_misses_the_nest() {
    // Closed form in the nest's plane: (3, 3) mm is 3√2 = 4.243 mm, within 1.25 × 4 = 5 mm of the
    // partial band; 6 mm is beyond it. A turn of 2.2 deg is within 1.25 × 2 = 2.5 deg; 1.5 deg
    // within the capture, though three times the 0.5 deg tolerance.
    for (offset, mm, deg, outcome) in [
        ("x: 3 mm, y: 3 mm", 18f64.sqrt(), 0.0, Seating::Partial),
        ("x: 6 mm", 6.0, 0.0, Seating::Missed),
        ("y: -40 mm", 40.0, 0.0, Seating::Missed),
        ("yaw: 1.5 deg", 0.0, 1.5, Seating::Seated),
        ("yaw: 2.2 deg", 0.0, 2.2, Seating::Partial),
        ("yaw: 3 deg", 0.0, 3.0, Seating::Missed),
    ] {
        let result = release_at_sealer(offset);
        assert_eq!(result.world.placements.len(), 1, "{offset}");
        let p = &result.world.placements[0];
        assert!((p.position_error.get() - mm).abs() < 1e-6 && (p.angle_error.get() - deg).abs() < 1e-6, "{offset}: {p:?}");
        assert_eq!(p.outcome, outcome, "{offset}");
        assert_eq!(result.success, outcome == Seating::Seated, "{offset}");
        let problem = match outcome {
            Seating::Seated => None,
            Seating::Partial => Some(Problem::PlacementPartial),
            _ => Some(Problem::PlacementMissed),
        };
        assert_eq!(result.problems, problem.into_iter().collect::<Vec<_>>(), "{offset}");
        assert_eq!(result.failed(), outcome != Seating::Seated, "{offset}");
    }
}

#[test]
fn a_deliberate_drop_height_is_no_placement_error_until_it_is_higher_than_the_nest_allows() {
    // 5 mm above the seat: no error in the nest's plane, seated and within tolerance.
    let result = release_at_sealer("z: 5 mm");
    let p = &result.world.placements[0];
    assert!(p.position_error.get() < 1e-6 && (p.height.get() - 5.0).abs() < 1e-6, "{p:?}");
    assert_eq!(p.outcome, Seating::Seated);
    assert!(p.within_tolerance && result.success);
    // 12 mm is above the 10 mm a nest's walls stand: the plate falls onto them. Its own kind of
    // failure, however well aimed in the plane.
    let result = release_at_sealer("z: 12 mm");
    let p = &result.world.placements[0];
    assert!(p.position_error.get() < 1e-6 && (p.height.get() - 12.0).abs() < 1e-6, "{p:?}");
    assert_eq!(p.outcome, Seating::DroppedHigh);
    assert_eq!(result.problems, [Problem::PlacementDroppedHigh]);
    assert!(!result.success && result.failed());
    // 3 mm below the seat: the arm drove the plate into the nest.
    let result = release_at_sealer("z: -3 mm");
    assert_eq!(result.world.placements[0].outcome, Seating::Crashed);
    assert_eq!(result.problems, [Problem::PlacementCrashed]);
    assert!(!result.success);
}

#[test]
fn a_plate_let_go_beside_every_nest_and_storage_is_loose() {
    // 60 mm beside the handover is beyond the 42.74 mm (half the plate's short side) within
    // which a release is at the nest: no placement, a loose plate, and no success.
    let result = release_at_sealer("x: 60 mm");
    assert!(result.world.placements.is_empty(), "{:?}", result.world.placements);
    assert_eq!(result.world.loose.len(), 1);
    let loose = &result.world.loose[0];
    assert_eq!((loose.arm.as_str(), loose.nearest.as_deref()), ("r1", Some("sealer")));
    assert!((loose.distance.get() - 60.0).abs() < 1e-6, "{loose:?}");
    assert_eq!(result.problems, [Problem::PlateLoose]);
    assert!(!result.success);
}

#[test]
fn a_plate_put_back_into_its_rack_is_stored_there() {
    let source = format!(
        "{NEST_CELL}\nprotocol p() {{\n  pick plate: microplate_96 from rack with r1\n  localize sealer using cv with r1\n  sealer.receive\n  place plate at sealer.handover with r1\n  sealer.run\n  sealer.give\n  pick plate from sealer.handover with r1\n  place plate at rack with r1\n}}\n"
    );
    let result = run(&plan_source(&source), SimConfig::exact(1));
    assert!(result.run.failure.is_none(), "{:?}", result.run.failure);
    assert_eq!(result.world.placements.len(), 1);
    assert_eq!(result.world.stored.len(), 1);
    let stored = &result.world.stored[0];
    assert_eq!(stored.storage, "rack");
    assert!(stored.position_error.get() < 1e-6 && stored.angle_error.get() < 1e-6, "{stored:?}");
    assert!(result.world.loose.is_empty());
    assert!(result.success);
}

/// Two arms, each with its rack and its sealer, 600 mm apart; arm `a` is nearer its sealer than
/// `b` is to its own, so their placements, which run at once, do not land at the same instant.
const TWO_NESTS: &str = r#"
use std::labware::microplate_96
use std::arms::ur5e
use std::instruments::plate_sealer
lab cell {
  arm a: ur5e { mount: pose() in world, gripper: fingers { open: 130 mm }, camera: ea }
  arm b: ur5e { mount: pose(x: 1200 mm) in world, gripper: fingers { open: 130 mm }, camera: eb }
  camera ea { mount: pose(roll: 180 deg) in a.tool }
  camera eb { mount: pose(roll: 180 deg) in b.tool }
  storage rack_a { at: pose(x: 350 mm, y: -250 mm, z: 100 mm, roll: 180 deg) in world, holds: 3 of microplate_96 }
  storage rack_b { at: pose(x: 850 mm, y: -350 mm, z: 100 mm, roll: 180 deg) in world, holds: 3 of microplate_96 }
  station sa: plate_sealer {
    at: pose(x: 400 mm, y: 150 mm, z: 50 mm) in world
    marker: aruco(id: 1, size: 30 mm, dict: "4x4_50")
    handover: pose(x: -60 mm, z: 20 mm, roll: 180 deg) in inst
  }
  station sb: plate_sealer {
    at: pose(x: 1000 mm, y: 150 mm, z: 50 mm) in world
    marker: aruco(id: 2, size: 30 mm, dict: "4x4_50")
    handover: pose(x: -60 mm, z: 20 mm, roll: 180 deg) in inst
  }
}
protocol p() {
  localize sa using cv with a
  localize sb using cv with b
  repeat 3 {
    pick pa: microplate_96 from rack_a with a
    pick pb: microplate_96 from rack_b with b
    sb.receive
    sa.receive
    place pa at sa.handover with a
    place pb at sb.handover with b
    sa.run
    sb.run
    sa.give
    sb.give
    pick pa from sa.handover with a
    pick pb from sb.handover with b
    place pa at rack_a with a
    place pb at rack_b with b
  }
}
"#;

#[test]
fn two_arms_placing_at_once_are_each_judged_at_their_own_station() {
    let plan = plan_source(TWO_NESTS);
    for config in [SimConfig::exact(1), SimConfig::default()] {
        let result = run(&plan, config.clone());
        assert!(result.run.failure.is_none(), "{:?}", result.run.failure);
        // The two arms' places at the sealers run at once: each of `a`'s overlaps one of `b`'s
        // in the timeline (its line is the source's `place pa at sa.handover`).
        let line = |text: &str| line_of(TWO_NESTS, text);
        let at = |text: &str| result.run.timeline.iter().filter(|e| e.line == line(text)).collect::<Vec<_>>();
        let (by_a, by_b) = (at("place pa at sa.handover"), at("place pb at sb.handover"));
        assert_eq!((by_a.len(), by_b.len()), (3, 3));
        for (x, y) in by_a.iter().zip(&by_b) {
            assert!(x.start < y.start + y.duration && y.start < x.start + x.duration, "{x:?} {y:?}");
        }
        // Six plates let go at the sealers, three at each, each judged at its own: within the
        // instruments' few millimetres of disturbance-after-localization, never the 600 mm
        // between the two.
        assert_eq!(result.world.placements.len(), 6, "{:?}", result.world.placements);
        for station in ["sa", "sb"] {
            assert_eq!(result.world.placements.iter().filter(|p| p.station == station).count(), 3, "{station}");
        }
        let worst = result.world.placements.iter().map(|p| p.position_error.get()).fold(0.0, f64::max);
        let bound = if config == SimConfig::exact(1) { 1e-6 } else { 10.0 };
        assert!(worst < bound, "worst {worst} mm");
        // And six into the racks, three each.
        assert_eq!(result.world.stored.len(), 6);
        for rack in ["rack_a", "rack_b"] {
            assert_eq!(result.world.stored.iter().filter(|s| s.storage == rack).count(), 3, "{rack}");
        }
        assert!(result.world.loose.is_empty());
    }
}

// --- touches that stop short --------------------------------------------------------------------

/// One station on a table, its marker's top face probed straight down.
const PROBED: &str = r#"
use std::arms::ur5e
lab cell {
  arm r1: ur5e { mount: pose() in world, tool: probe { tip: 10 mm, stem: 30 mm } }
  station a {
    at: pose(x: 450 mm, z: 100 mm) in world
    marker: aruco(id: 1, size: 30 mm, dict: "4x4_50")
    touch in marker {
      top: (10, 10, 0) mm, (90, 10, 0) mm, (50, 80, 0) mm
      front: (10, -5, -20) mm, (90, -5, -20) mm
      side: (105, 40, -20) mm
    }
  }
}
"#;

/// `n` touches straight down onto the top face of `a`, 40 mm above its touch point (50, 80, 0)
/// in the marker frame: each contact, and the true one (the tip's centre one radius above the
/// face).
fn touches(config: SimConfig, n: usize) -> (Vec<nalgebra::Point3<f64>>, nalgebra::Point3<f64>) {
    use labflow_drivers::sim::devices::SimProbe;
    use labflow_drivers::traits::TouchProbe;
    use labflow_drivers::units::{Millimetres, MillimetresPerSecond, Newtons};
    let plan = plan_source(&format!("{PROBED}\nprotocol p() {{ }}"));
    let sim = labflow_drivers::sim::SimLab::new(&plan.lab, config);
    let world_from_marker = sim.world.lock().expect("the world").world_from_marker("a").expect("placed");
    let on_face = world_from_marker * nalgebra::Point3::new(50.0, 80.0, 0.0);
    let truth = on_face + nalgebra::Vector3::new(0.0, 0.0, 5.0);
    let probe =
        SimProbe { arm: "r1".to_string(), tip_radius: Millimetres::new(5.0), noise: Millimetres::new(0.0), world: sim.world.clone() };
    let runtime = tokio::runtime::Builder::new_current_thread().enable_all().start_paused(true).build().expect("a runtime");
    let down = nalgebra::Unit::new_normalize(nalgebra::Vector3::new(0.0, 0.0, -1.0));
    let start = on_face + nalgebra::Vector3::new(0.0, 0.0, 40.0);
    let contacts = (0..n)
        .map(|_| {
            runtime
                .block_on(probe.guarded_move(&start, &down, Millimetres::new(60.0), MillimetresPerSecond::new(10.0), Newtons::new(5.0)))
                .expect("a contact")
        })
        .collect();
    (contacts, truth)
}

#[test]
fn a_gross_touch_error_stops_short_of_the_face_by_one_to_five_millimetres() {
    // Without outliers (and without noise) every contact is the truth.
    let (contacts, truth) = touches(SimConfig { touch_outliers: 0.0, ..SimConfig::exact(3) }, 50);
    assert!(contacts.iter().all(|c| (c - truth).norm() < 1e-9), "{contacts:?} {truth}");
    // With every contact an outlier, each stops short: above the face, straight back along the
    // approach, by 1 to 5 mm.
    let (contacts, truth) = touches(SimConfig { touch_outliers: 1.0, ..SimConfig::exact(3) }, 200);
    for c in &contacts {
        let d = c - truth;
        assert!(d.x.abs() < 1e-9 && d.y.abs() < 1e-9 && (1.0..=5.0).contains(&d.z), "{d:?}");
    }
    // Spread over the range: the mean of a uniform on [1, 5] is 3 mm, its σ 4/√12 = 1.155 mm, so
    // the mean of 200 is within 3 ± 4 × 1.155/√200 = 3 ± 0.33 mm.
    let mean = contacts.iter().map(|c| (c - truth).z).sum::<f64>() / 200.0;
    assert!((mean - 3.0).abs() < 0.33, "{mean}");
    // At 10 %, the share of 2,000 contacts that stopped short is within 0.1 ± 4 × √(0.1 × 0.9 /
    // 2000) = 0.1 ± 0.027.
    let (contacts, truth) = touches(SimConfig { touch_outliers: 0.1, ..SimConfig::exact(3) }, 2000);
    let short = contacts.iter().filter(|c| (*c - truth).norm() > 0.5).count() as f64 / 2000.0;
    assert!((short - 0.1).abs() < 0.027, "{short}");
}

/// Every event a run tells its observer, in order.
#[derive(Default)]
struct Collected(std::sync::Mutex<Vec<labflow_runtime::exec::observe::RunEvent>>);

impl labflow_runtime::exec::observe::RunObserver for Collected {
    fn event(&self, event: &labflow_runtime::exec::observe::RunEvent) {
        self.0.lock().expect("not poisoned").push(event.clone());
    }
}

#[test]
fn an_observer_is_told_each_attempt_log_and_localization_as_the_report_has_them() {
    use labflow_runtime::exec::observe::{Observer, RunEvent, StepOutcome};
    // A grasp lost once, retried: the pick's first attempt fails, its second succeeds.
    let retried = plan_source(&format!("{TWO_ARMS}{}", GRIP.replace("with a\n  place", "with a on failure retry 2\n  place")));
    let collected = std::sync::Arc::new(Collected::default());
    let mut options = DryRunOptions {
        sim: SimConfig { faults: vec![Fault { kind: FaultKind::GraspLost, when: FaultWhen::Occurrence(1) }], ..SimConfig::default() },
        ..DryRunOptions::default()
    };
    options.exec.observer = Some(Observer(collected.clone()));
    let result = dry_run(&retried, &options);
    assert!(result.success);
    let events = collected.0.lock().expect("not poisoned").clone();
    // Each timeline entry is one attempt that ended: a start at its start, an end at its end.
    for entry in &result.run.timeline {
        let started = events
            .iter()
            .any(|e| matches!(e, RunEvent::StepStarted { step, time, .. } if *step == entry.step && (time - entry.start).abs() < 1e-9));
        let ended = events.iter().any(|e| {
            matches!(e, RunEvent::StepEnded { step, time, .. } if *step == entry.step && (time - entry.start - entry.duration).abs() < 1e-9)
        });
        assert!(started && ended, "step {} at {}: {events:#?}", entry.step, entry.start);
    }
    let pick = result.run.timeline.iter().find(|e| e.kind == "pick").expect("a pick").step;
    let attempts: Vec<(u64, &StepOutcome)> = events
        .iter()
        .filter_map(|e| match e {
            RunEvent::StepEnded { step, attempt, outcome, .. } if *step == pick => Some((*attempt, outcome)),
            _ => None,
        })
        .collect();
    assert!(
        matches!(attempts.as_slice(), [(0, StepOutcome::Failed { failure, .. }), (1, StepOutcome::Done)] if failure == "grasp-lost"),
        "{attempts:?}"
    );
    // Every log line, with its time and step, as the report has it; starts and ends alternate.
    let logs: Vec<(f64, u32, String)> = events
        .iter()
        .filter_map(|e| match e {
            RunEvent::Log { time, step, text } => Some((*time, *step, text.clone())),
            _ => None,
        })
        .collect();
    let reported: Vec<(f64, u32, String)> = result.run.logs.iter().map(|l| (l.time, l.step, l.text.clone())).collect();
    assert_eq!(logs, reported);
    assert!(!logs.is_empty());

    // The CMC cycle localizes each instrument once: three localizations, each where the
    // timeline's localize step runs.
    let cmc = plan_file(concat!(env!("CARGO_MANIFEST_DIR"), "/../../protocols/cmc.lab"));
    let collected = std::sync::Arc::new(Collected::default());
    let mut options = DryRunOptions::default();
    options.exec.observer = Some(Observer(collected.clone()));
    let mut plan = cmc.clone();
    if let Some(p) = plan.params.iter_mut().find(|p| p.name == "cycles") {
        p.value = labflow_check::plan::PlanValue::Count { value: 1 };
    }
    let result = dry_run(&plan, &options);
    assert!(result.success);
    let stations: Vec<String> = collected
        .0
        .lock()
        .expect("not poisoned")
        .iter()
        .filter_map(|e| match e {
            RunEvent::Localized { station, .. } => Some(station.clone()),
            _ => None,
        })
        .collect();
    assert_eq!(stations, ["pipetting", "sealer", "reader"]);
}

#[test]
fn ranges_and_enumerate_run_their_iterations_with_the_index_bound() {
    let plan = plan_source(
        "protocol p(n: count = 2) {\n  for i in 0..3 { log \"i\", i }\n  for j in 1..=n { log \"j\", j }\n  for e in n..n { log \"never\" }\n  for (k, x) in enumerate([10 mm, 20 mm]) { log k, x, k * 2 + 1 }\n  log \"i\", 7\n}",
    );
    let result = run(&plan, SimConfig::default());
    assert!(result.run.failure.is_none(), "{:?}", result.run.failure);
    let logs: Vec<&str> = result.run.logs.iter().map(|l| l.text.as_str()).collect();
    // `0..3` leaves 3 out, `1..=n` takes n, `n..n` is empty; each index gone after its loop.
    assert_eq!(logs, ["i 0", "i 1", "i 2", "j 1", "j 2", "0 10 mm 1", "1 20 mm 3", "i 7"]);
}

#[test]
fn the_timeline_names_each_steps_iteration() {
    let source = format!(
        "{TWO_ARMS}\nprotocol p() {{\n  for i in 0..2 {{\n    for (k, x) in enumerate([0 mm, 20 mm]) {{\n      move a to pose(x: 400 mm + i * 50 mm + x, z: 300 mm) in world recover {{ log \"stopped\" }}\n    }}\n  }}\n  move b to pose(x: 600 mm, z: 300 mm) in world recover {{ log \"stopped\" }}\n}}"
    );
    let result = run(&plan_source(&source), SimConfig::default());
    assert!(result.run.failure.is_none(), "{:?}", result.run.failure);
    // `b`'s move runs beside `a`'s loop; it is in none.
    let of = |arm: &str| result.run.timeline.iter().filter(|e| e.devices == arm).map(|e| e.iteration.as_str()).collect::<Vec<_>>();
    assert_eq!(of("a"), ["i = 0, k = 0, x = 0 mm", "i = 0, k = 1, x = 20 mm", "i = 1, k = 0, x = 0 mm", "i = 1, k = 1, x = 20 mm"]);
    assert_eq!(of("b"), [""]);
    // The outer loop once, the inner one once per outer iteration, four moves in it, one after.
    assert_eq!(result.run.steps, 1 + 2 + 4 + 1);
}

#[test]
fn an_abort_stops_the_run_on_purpose_and_no_recover_catches_it() {
    let source = format!(
        "{TWO_ARMS}\nprotocol p(tips: count = 0) {{\n  log \"before\"\n  repeat 2 {{\n    move a to pose(x: 400 mm, z: 300 mm) in world\n    if tips == 0 {{\n      abort \"no tips left\"\n    }}\n  }} on failure retry 2 recover {{\n    log \"caught\"\n  }}\n  log \"after\"\n}}"
    );
    let result = run(&plan_source(&source), SimConfig::default());
    let failure = result.run.failure.as_ref().expect("the run stops");
    assert_eq!(failure.failure.name(), "aborted");
    assert_eq!((failure.kind, failure.reason.as_str(), failure.recoverable), ("abort", "aborted: no tips left", false));
    assert_eq!(failure.location.line, line_of(&source, "abort \"no tips left\""));
    // The move before it ran, once: no retry, no recover, nothing after it.
    let logs: Vec<&str> = result.run.logs.iter().map(|l| l.text.as_str()).collect();
    assert_eq!(logs, ["before", &format!("aborted: no tips left (line {})", failure.location.line)]);
    assert_eq!((result.run.retries, result.run.recovered), (0, 0));
    assert_eq!(result.run.timeline.iter().filter(|e| e.kind == "move").count(), 1);
    assert!(!result.success && result.failed());
    // In JSON: the kind and the reason with the line.
    let json = serde_json::to_value(&result.run).expect("serializes");
    assert_eq!(json["failure"]["failure"], "aborted");
    assert_eq!(json["failure"]["reason"], "aborted: no tips left");
    assert_eq!(json["failure"]["location"]["line"], failure.location.line);
}
