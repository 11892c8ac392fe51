//! The checker's soundness, tested differentially: random well-formed programs over random
//! cells (`generate::random`) go through `check`, and every one the checker finds clean goes
//! through `plan` and a dry-run in the exact simulated lab (`SimConfig::exact`: no noise, no
//! faults). No such run may break a promise the checker makes: the simulator's monitor must see
//! no violation, and the run must not stop for a reason the checker rules out.
//!
//! `LABFLOW_SOUNDNESS_CASES=N` runs N programs instead of the suite's 3,000, from
//! `LABFLOW_SOUNDNESS_SEED` (0 by default). Below the random cases: each bug they found, as a
//! small program that failed before its fix, and the monitor's own tests, which break a clean
//! plan on purpose and assert the violation it must see.

use labflow_check::generate::random;
use labflow_check::loader::FileSystem;
use labflow_check::model::ActionRole;
use labflow_check::plan::{Expr, Plan, PlanValue, StepKind};
use labflow_drivers::sim::{Operation, Phase, SimConfig, Violation};
use labflow_runtime::dryrun::{dry_run, DryRun, DryRunOptions, SimCustomizer};
use labflow_runtime::exec::{FailureKind, FrameFailure};
use labflow_runtime::soundness::{self, Outcome, Verdict};
use std::collections::BTreeMap;
use std::path::Path;

fn env(name: &str, default: u64) -> u64 {
    std::env::var(name).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

#[test]
fn clean_programs_keep_every_promise_when_run() {
    let (first, n) = (env("LABFLOW_SOUNDNESS_SEED", 0), env("LABFLOW_SOUNDNESS_CASES", 3000));
    let started = std::time::Instant::now();
    let mut rejected: BTreeMap<&str, usize> = BTreeMap::new();
    let mut outcomes: BTreeMap<String, usize> = BTreeMap::new();
    let mut unsound = Vec::new();
    let (mut clean, mut with_mistakes, mut mistakes_caught) = (0usize, 0usize, 0usize);
    for seed in first..first + n {
        let (program, verdict) = soundness::case(seed);
        if program.mistakes > 0 {
            with_mistakes += 1;
        }
        match verdict {
            Verdict::Rejected { codes } => {
                // The generator writes only programs that parse.
                assert!(!codes.iter().any(|c| matches!(*c, "E0001" | "E0002")), "seed {seed} does not parse:\n{}", program.source);
                if program.mistakes > 0 {
                    mistakes_caught += 1;
                } else if let Ok(code) = std::env::var("LABFLOW_SOUNDNESS_COHERENT") {
                    // Debugging aid: a program written without mistakes that the checker rejects.
                    if codes.iter().any(|c| c.starts_with(code.as_str())) {
                        eprintln!("coherent seed {seed} rejected with {codes:?}");
                        std::fs::create_dir_all("target/soundness").ok();
                        std::fs::write(format!("target/soundness/{seed}.lab"), &program.source).ok();
                    }
                }
                let distinct: std::collections::BTreeSet<&str> = codes.into_iter().collect();
                for code in distinct {
                    *rejected.entry(code).or_default() += 1;
                }
            }
            Verdict::Sound(outcome) => {
                clean += 1;
                let key = match outcome {
                    Outcome::Completed => "completed".to_string(),
                    Outcome::Device(d, _) => format!("stopped by a device failure the checker does not claim: {}", d.name()),
                    Outcome::UnclaimedRefusal => "refused at a target the checker cannot place".to_string(),
                    Outcome::Mistake(m) => format!("stopped by a run-time mistake: {m}"),
                };
                *outcomes.entry(key).or_default() += 1;
            }
            Verdict::Unsound(why) => {
                clean += 1;
                if unsound.len() < 5 {
                    std::fs::create_dir_all("target/soundness").ok();
                    std::fs::write(format!("target/soundness/{seed}.lab"), &program.source).ok();
                }
                unsound.push((seed, why));
            }
        }
    }
    eprintln!(
        "{n} programs (seeds {first}..{}) in {:.1} s: {clean} clean and run; {with_mistakes} written with mistakes, {mistakes_caught} of them rejected",
        first + n,
        started.elapsed().as_secs_f64()
    );
    for (outcome, count) in &outcomes {
        eprintln!("  {count:>6} {outcome}");
    }
    for (code, count) in &rejected {
        eprintln!("  {count:>6} rejected with {code}");
    }
    for (seed, why) in unsound.iter().take(20) {
        eprintln!("  UNSOUND seed {seed} (source in target/soundness/): {why}");
    }
    assert!(unsound.is_empty(), "{} unsound verdicts, the first: {:?}", unsound.len(), unsound.first());
    // The generator's own promises: a good share of its programs are clean, and most of those
    // run to their end (the rest stop where the checker promises nothing).
    assert!(clean * 3 >= n as usize, "only {clean} of {n} programs are clean");
    let completed = outcomes.get("completed").copied().unwrap_or(0);
    assert!(completed * 2 >= clean, "only {completed} of {clean} clean programs ran to their end");
}

#[test]
fn the_generator_is_deterministic_and_formatted() {
    for seed in [0, 1, 17, 4242, 99_999] {
        let a = random::program(seed);
        let b = random::program(seed);
        assert_eq!(a.source, b.source, "seed {seed}");
        let formatted = labflow_check::grammar::format::format(&a.source).expect("it parses");
        assert_eq!(formatted, a.source, "seed {seed} is not in the formatter's layout");
    }
}

// --- helpers ---------------------------------------------------------------------------------------

struct NoFiles;

impl FileSystem for NoFiles {
    fn read(&self, path: &Path) -> std::io::Result<String> {
        Err(std::io::Error::new(std::io::ErrorKind::NotFound, path.display().to_string()))
    }
}

fn plan_of(source: &str) -> Plan {
    let checked = labflow_check::check("test.lab", source, None, &NoFiles);
    let errors: Vec<String> = checked.diagnostics.iter().filter(|d| d.is_error()).map(|d| format!("{} {}", d.code, d.message)).collect();
    assert!(errors.is_empty(), "{errors:#?}");
    checked.plan(None, &[]).expect("plans")
}

fn exact(plan: &Plan) -> DryRun {
    dry_run(plan, &DryRunOptions { sim: SimConfig::exact(1), ..DryRunOptions::default() })
}

/// Asserts the verdict the differential test gives a program.
#[track_caller]
fn sound(source: &str) {
    match soundness::judge(source, 1) {
        Verdict::Sound(Outcome::Completed) => {}
        other => panic!("{other:?}"),
    }
}

/// The id of the `nth` top-level step of a kind (`"place"`, `"action"`, ...).
fn step_id(plan: &Plan, kind: &str, nth: usize) -> u32 {
    plan.steps.iter().filter(|s| s.kind.name() == kind).nth(nth).map(|s| s.id).expect("the step is there")
}

fn remove(plan: &mut Plan, id: u32) {
    plan.steps.retain(|s| s.id != id);
}

/// One arm with a gripper and a camera looking down, a rack, a sealer. Every distance is well in
/// the UR5e's 850 mm: the rack is 469 mm from its base, the sealer's handover 412 mm (and 50 mm
/// above each, at most 479 mm), the camera's view of the marker, 300 mm above it, 589 mm.
const FIXED_CELL: &str = r#"
use std::labware::microplate_96
use std::arms::ur5e
use std::instruments::plate_sealer
lab cell {
  arm r1: ur5e { mount: pose() in world, gripper: fingers { open: 130 mm }, camera: eye }
  arm r2: ur5e { mount: pose(y: 600 mm) in world, gripper: fingers { open: 130 mm } }
  camera eye { mount: pose(roll: 180 deg) in r1.tool }
  storage rack { at: pose(x: 400 mm, y: -200 mm, z: 100 mm, roll: 180 deg) in world, holds: 5 of microplate_96 }
  station sealer: plate_sealer {
    at: pose(x: 450 mm, y: 150 mm, z: 50 mm) in world
    marker: aruco(id: 12, size: 30 mm, dict: "4x4_50")
    handover: pose(x: -60 mm, z: 20 mm, roll: 180 deg) in inst
  }
}
"#;

fn cell(cell: &str, protocol: &str) -> String {
    format!("{cell}\nprotocol p() {{\n{protocol}\n}}\n")
}

/// A plate through the sealer and back: correct, and clean.
const CYCLE: &str = "
  pick plate: microplate_96 from rack with r1
  localize sealer using cv with r1
  sealer.receive
  place plate at sealer.handover with r1
  sealer.run
  sealer.give
  pick plate from sealer.handover with r1
  place plate at rack with r1
  wait 1 s";

// --- bugs the random cases found, each fixed at its root -------------------------------------------

#[test]
fn a_move_in_a_station_frame_waits_for_the_localize_before_it() {
    // The move used only its arm, so it started with the localization (another arm, the camera,
    // the station) still running, and found `sealer.inst` not yet known. A step that uses a
    // station's frames now holds the station, as the checker's order assumes.
    sound(&cell(FIXED_CELL, "  localize sealer using cv with r1\n  move r2 to pose(z: 60 mm) in sealer.inst"));
    // The same through a variable: the `let` holds the station, and the move waits for the `let`.
    sound(&cell(FIXED_CELL, "  localize sealer using cv with r1\n  let above = pose(z: 60 mm) in sealer.inst\n  move r2 to above"));
}

#[test]
fn a_pose_on_a_tool_is_known_before_its_arm_first_moves() {
    // `r2.tool` is linked to `r1.base` (E0301 holds), but the executor only learnt where a tool
    // was from the arm's own moves, so a first move relative to it stopped: "not known yet". It
    // now asks every arm where its tool is when the run starts. r2's tool starts at its home,
    // 425 mm above its base (half the reach), 600 mm along y from r1: 80 mm below that is
    // sqrt(600² + 345²) = 692 mm from r1's base, in reach.
    sound(&cell(FIXED_CELL, "  move r1 to pose(z: -80 mm) in r2.tool"));
}

#[test]
fn stations_on_one_dock_are_both_there_when_the_base_is() {
    // The simulator kept the station the base was driven to, not its dock, so the other station
    // on that dock was never seen (marker not seen) and never docked at (docking failed).
    let source = r#"
use std::arms::ur5e
use std::bases::mir250
lab cell {
  base mb: mir250 { arms: [r1] }
  arm r1: ur5e { mount: pose() in world, camera: eye }
  camera eye { mount: pose(roll: 180 deg) in r1.tool }
  station a { dock: "bench", vl_marker: 1, at: pose(x: 450 mm, y: -200 mm) in world, marker: aruco(id: 1, size: 30 mm, dict: "4x4_50") }
  station b { dock: "bench", vl_marker: 2, at: pose(x: 450 mm, y: 200 mm) in world, marker: aruco(id: 2, size: 30 mm, dict: "4x4_50") }
}
protocol p() {
  goto a
  localize b using cv with r1
  localize b using vl
  move r1 to pose(z: 100 mm) in b.inst
}
"#;
    sound(source);
}

#[test]
fn the_probe_touches_only_the_instrument_it_probes() {
    // The simulated probe met any instrument's faces as endless planes: probing `a`'s top from
    // above, it met the plane of `b`'s top 7 mm higher, 300 mm away, so the fit put `a` 7 mm too
    // high and the plate was let go 7 mm off. A face now ends 25 mm beyond its touch points.
    let source = r#"
use std::labware::microplate_96
use std::arms::ur5e
lab cell {
  arm r1: ur5e { mount: pose() in world, gripper: fingers { open: 130 mm }, tool: probe { tip: 10 mm, stem: 30 mm }, camera: eye }
  camera eye { mount: pose(roll: 180 deg) in r1.tool }
  storage rack { at: pose(x: 300 mm, y: -300 mm, z: 100 mm, roll: 180 deg) in world, holds: 5 of microplate_96 }
  station a {
    at: pose(x: 450 mm, z: 100 mm) in world
    marker: aruco(id: 1, size: 30 mm, dict: "4x4_50")
    touch in marker {
      top: (10, 10, 0) mm, (90, 10, 0) mm, (50, 80, 0) mm
      front: (10, -5, -20) mm, (90, -5, -20) mm
      side: (105, 40, -20) mm
    }
    handover: pose(x: -60 mm, z: 20 mm, roll: 180 deg) in inst
  }
  station b {
    at: pose(x: 450 mm, y: 300 mm, z: 107 mm) in world
    marker: aruco(id: 2, size: 30 mm, dict: "4x4_50")
    touch in marker {
      top: (10, 10, 0) mm, (90, 10, 0) mm, (50, 80, 0) mm
      front: (10, -5, -20) mm, (90, -5, -20) mm
      side: (105, 40, -20) mm
    }
  }
}
protocol p() {
  pick plate: microplate_96 from rack with r1
  localize a using cv + touch with r1
  place plate at a.handover with r1
}
"#;
    let result = exact(&plan_of(source));
    assert!(result.run.failure.is_none(), "{:?}", result.run.failure);
    let placement = &result.world.placements[0];
    assert_eq!(placement.station, "a");
    // With nothing disturbed and no noise, the fit is the truth, to rounding.
    assert!(placement.position_error.get() < 1e-6, "{} mm off", placement.position_error.get());
}

// --- the monitor: each violation seen, and nothing changed ------------------------------------------

#[test]
fn a_correct_run_shows_no_violation() {
    let result = exact(&plan_of(&cell(FIXED_CELL, CYCLE)));
    assert!(result.run.failure.is_none(), "{:?}", result.run.failure);
    assert_eq!(result.world.violations, vec![]);
    assert_eq!(result.world.placements.len(), 1);
}

#[test]
fn the_monitor_sees_a_release_from_an_empty_gripper() {
    // Without the first pick, the first place lets go of nothing (E0401 in the source).
    let mut plan = plan_of(&cell(FIXED_CELL, CYCLE));
    let id = step_id(&plan, "pick", 0);
    remove(&mut plan, id);
    let place = step_id(&plan, "place", 0);
    let result = exact(&plan);
    assert_eq!(result.world.violations, vec![Violation::ReleasedNothing { arm: "r1".to_string(), step: place }]);
}

#[test]
fn the_monitor_sees_a_grip_into_a_full_gripper() {
    // The first pick twice: the second closes on the plate it holds (E0402).
    let mut plan = plan_of(&cell(FIXED_CELL, CYCLE));
    let mut again = plan.steps[0].clone();
    again.id = 1000;
    plan.steps.insert(1, again);
    let result = exact(&plan);
    assert_eq!(
        result.world.violations,
        vec![Violation::GrippedWhileHolding { arm: "r1".to_string(), held: Some("plate".to_string()), step: 1000 }]
    );
}

#[test]
fn the_monitor_sees_the_wrong_item_placed() {
    // The plan places `tube` while the gripper holds `plate` (E0403).
    let mut plan = plan_of(&cell(FIXED_CELL, CYCLE));
    let place = step_id(&plan, "place", 0);
    for step in &mut plan.steps {
        if let StepKind::Place { item, .. } = &mut step.kind {
            if step.id == place {
                *item = "tube".to_string();
            }
        }
    }
    let result = exact(&plan);
    assert_eq!(
        result.world.violations,
        vec![Violation::WrongItem { arm: "r1".to_string(), held: "plate".to_string(), named: "tube".to_string(), step: place }]
    );
}

#[test]
fn the_monitor_sees_an_instrument_out_of_order() {
    // Without `receive`, the plate goes into an idle sealer, which takes plates only when open.
    let mut plan = plan_of(&cell(FIXED_CELL, CYCLE));
    let id = step_id(&plan, "action", 0);
    remove(&mut plan, id);
    let place = step_id(&plan, "place", 0);
    let result = exact(&plan);
    assert_eq!(
        result.world.violations,
        vec![Violation::InstrumentOrder { station: "sealer".to_string(), operation: Operation::Place, phase: Phase::Idle, step: place }]
    );
    // Without `run`, `give` finds the sealer loaded, not done.
    let mut plan = plan_of(&cell(FIXED_CELL, CYCLE));
    let give = step_id(&plan, "action", 2);
    let id = step_id(&plan, "action", 1);
    remove(&mut plan, id);
    let result = exact(&plan);
    assert_eq!(
        result.world.violations,
        vec![Violation::InstrumentOrder {
            station: "sealer".to_string(),
            operation: Operation::Action(ActionRole::Give),
            phase: Phase::Loaded,
            step: give
        }]
    );
}

#[test]
fn an_unknown_frame_stops_the_run_as_a_frame_failure() {
    // Without the localize, `sealer.handover` is not known when the place needs it (E0302).
    let mut plan = plan_of(&cell(FIXED_CELL, CYCLE));
    let id = step_id(&plan, "localize", 0);
    remove(&mut plan, id);
    let result = exact(&plan);
    let failure = result.run.failure.expect("it stops");
    assert_eq!(failure.failure, FailureKind::Frame(FrameFailure::Unknown));
    assert_eq!(failure.kind, "place");
    assert!(!failure.recoverable);
}

#[test]
fn a_wait_of_a_length_stops_the_run_as_a_type_failure() {
    // `wait 1 s` made `wait 1 mm` (E0202 in the source): the executor used to sleep one second.
    let mut plan = plan_of(&cell(FIXED_CELL, CYCLE));
    for step in &mut plan.steps {
        if let StepKind::Wait { duration } = &mut step.kind {
            *duration = Expr::Const { value: PlanValue::Quantity { value: 1.0, unit: "mm".to_string() } };
        }
    }
    let result = exact(&plan);
    let failure = result.run.failure.expect("it stops");
    assert_eq!(failure.failure, FailureKind::Type);
    assert_eq!(failure.kind, "wait");
    // A length plus a duration (E0203) is refused too, where the executor used to add them. The
    // checker folds `d + 1 s` to 2 s, so the sum is written into the plan by hand.
    let mut plan = plan_of(&cell(FIXED_CELL, "  let d = 1 s\n  wait d + 1 s"));
    for step in &mut plan.steps {
        if let StepKind::Wait { duration } = &mut step.kind {
            *duration = Expr::Binary {
                op: "+".to_string(),
                lhs: Box::new(Expr::Const { value: PlanValue::Quantity { value: 1.0, unit: "mm".to_string() } }),
                rhs: Box::new(Expr::Const { value: PlanValue::Quantity { value: 1.0, unit: "s".to_string() } }),
            };
        }
    }
    let failure = exact(&plan).run.failure.expect("it stops");
    assert_eq!(failure.failure, FailureKind::Type);
    assert!(failure.reason.contains("units differ"), "{}", failure.reason);
}

/// A base with one arm and two stations on their own docks.
const MOBILE_CELL: &str = r#"
use std::arms::ur5e
use std::bases::mir250
lab cell {
  base mb: mir250 { arms: [r1] }
  arm r1: ur5e { mount: pose() in world, camera: eye }
  camera eye { mount: pose(roll: 180 deg) in r1.tool }
  station a { dock: "a", at: pose(x: 450 mm) in world, marker: aruco(id: 1, size: 30 mm, dict: "4x4_50") }
  station b { dock: "b", at: pose(x: 450 mm, y: 100 mm) in world, marker: aruco(id: 2, size: 30 mm, dict: "4x4_50") }
}
"#;

const TOUR: &str = "
  goto a
  localize a using cv with r1
  goto b
  localize b using cv with r1
  move r1 to pose(z: 100 mm) in b.inst";

#[test]
fn the_monitor_sees_a_localization_away_from_the_dock() {
    // Without the second goto, `b` is localized with the base at `a`'s dock (E0306).
    let mut plan = plan_of(&cell(MOBILE_CELL, TOUR));
    assert!(exact(&plan).run.failure.is_none());
    let localize = step_id(&plan, "localize", 1);
    let id = step_id(&plan, "goto", 1);
    remove(&mut plan, id);
    let result = exact(&plan);
    assert_eq!(
        result.world.violations,
        vec![Violation::NotDocked { station: "b".to_string(), base_at: Some("a".to_string()), step: localize }]
    );
}

#[test]
fn a_stale_frame_stops_the_run_as_a_frame_failure() {
    // The last move made relative to `a`, localized before the base drove to `b` (E0303).
    let mut plan = plan_of(&cell(MOBILE_CELL, TOUR));
    for step in &mut plan.steps {
        if let StepKind::Move { to: Expr::Const { value: PlanValue::Pose { pose } }, .. } = &mut step.kind {
            pose.frame = Some(labflow_check::model::Frame::Inst("a".to_string()));
        }
    }
    let failure = exact(&plan).run.failure.expect("it stops");
    assert_eq!(failure.failure, FailureKind::Frame(FrameFailure::Stale));
}

#[test]
fn a_target_out_of_reach_stops_the_run_as_a_refusal() {
    // The last move sent 2 m up (E0501 in the source): the limiter refuses it.
    let mut plan = plan_of(&cell(MOBILE_CELL, TOUR));
    for step in &mut plan.steps {
        if let StepKind::Move { to: Expr::Const { value: PlanValue::Pose { pose } }, .. } = &mut step.kind {
            pose.z = labflow_check::cell::units::Millimetres::new(2000.0);
        }
    }
    let failure = exact(&plan).run.failure.expect("it stops");
    assert_eq!(failure.failure, FailureKind::Refused);
}

#[test]
fn the_monitor_changes_no_outcome_and_no_timing() {
    // The reference CMC protocol, with the default noise and disturbances, with and without the
    // monitor: the same run, to the microsecond and the placement.
    let checked = labflow_check::check_file(
        Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../protocols/cmc.lab")),
        &labflow_check::loader::DiskFileSystem,
    )
    .expect("readable");
    let plan = checked.plan(None, &[]).expect("plans");
    let options = DryRunOptions { sim: SimConfig { seed: 7, ..SimConfig::default() }, ..DryRunOptions::default() };
    let mut watched = dry_run(&plan, &options);
    let mut unwatched = dry_run(
        &plan,
        &DryRunOptions { customize: Some(SimCustomizer(std::sync::Arc::new(|sim| sim.devices.monitor = None))), ..options.clone() },
    );
    assert_eq!(watched.world.violations, vec![]);
    assert_eq!(watched.world.placements.len(), 15);
    assert_eq!(watched.run, unwatched.run);
    // Only the record differs: without the executor's intents, the instruments' cycles miss
    // every place and pick, and their own actions look out of order.
    assert!(!unwatched.world.violations.is_empty());
    watched.world.violations.clear();
    unwatched.world.violations.clear();
    assert_eq!(watched.world, unwatched.world);
}

#[test]
fn a_localization_checks_the_moves_it_makes() {
    // The checker checked no move a `localize` makes, and the limiter refused them. With `cv`, the
    // camera goes 300 mm straight above the marker's nominal pose: (700, 0, 200) + 300 mm up is
    // sqrt(700² + 500²) = 860.2 mm from the base, past the UR5e's 850 mm (E0501).
    let far = r#"
use std::arms::ur5e
lab cell {
  arm r1: ur5e { mount: pose() in world, camera: eye }
  camera eye { }
  station far { at: pose(x: 700 mm, z: 200 mm) in world, marker: aruco(id: 3, size: 30 mm, dict: "4x4_50") }
}
protocol p() {
  localize far using cv with r1
}
"#;
    let checked = labflow_check::check("test.lab", far, None, &NoFiles);
    let e0501: Vec<&str> = checked.diagnostics.iter().filter(|d| d.code == "E0501").map(|d| d.message.as_str()).collect();
    assert_eq!(e0501, vec!["the camera's view of `far`'s marker, 300 mm above it, is 860.2 mm from `r1`'s base; `ur5e` reaches 850 mm"]);
    // Localized twice, it is refused twice, each time where it is written (the checker works the
    // moves out once and reports them at every `localize` alike).
    let twice = far.replace("  localize far using cv with r1\n", "  localize far using cv with r1\n  localize far using cv with r1\n");
    assert_ne!(twice, far);
    let checked = labflow_check::check("test.lab", &twice, None, &NoFiles);
    let lines: Vec<usize> =
        checked.diagnostics.iter().filter(|d| d.code == "E0501").map(|d| twice[..d.primary.span.start as usize].lines().count()).collect();
    let written: Vec<usize> = twice.lines().enumerate().filter(|(_, l)| l.contains("localize far")).map(|(i, _)| i + 1).collect();
    assert_eq!(lines, written);
    // 100 mm nearer, (600, 0, 500) is 781 mm away: clean, and it runs.
    sound(&far.replace("x: 700 mm", "x: 600 mm"));
}

#[test]
fn a_failure_lets_the_steps_running_beside_it_finish() {
    // The release runs beside the localization (other arm, disjoint resources). The marker of a
    // station with no nominal pose is never in view, so the localization fails at once, and the
    // block used to return with the release still waiting on its gripper: dropped half-way, the
    // plate still held, while the checker (rightly, in program order) takes it as released. The
    // grip after the recover then closed on a full gripper. A failing block now lets the steps
    // already running finish before the failure goes on.
    let source = r#"
use std::arms::ur5e
lab cell {
  arm r1: ur5e { mount: pose() in world, gripper: fingers { open: 130 mm } }
  arm r2: ur5e { mount: pose(y: 600 mm) in world, camera: eye }
  camera eye { mount: pose(roll: 180 deg) in r2.tool }
  station s { marker: aruco(id: 1, size: 30 mm, dict: "4x4_50") }
}
protocol p() {
  repeat 1 {
    grip with r1
    release with r1
    localize s using cv with r2
  } recover {
    log "not localized"
  }
  grip with r1
  release with r1
}
"#;
    let result = exact(&plan_of(source));
    assert_eq!(result.world.violations, vec![]);
    assert!(result.run.failure.is_none(), "{:?}", result.run.failure);
    assert_eq!(result.run.recovered_failures, vec![FailureKind::Device(labflow_drivers::DeviceFailure::MarkerNotSeen)]);
}
