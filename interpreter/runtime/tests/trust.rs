//! The promises a user trusts before a robot moves: numbers reach the limiter in the units the
//! cell wrote, failures the limiter refuses stay failures, the checker never loses a fact it
//! needs, and values given for a run go through the same checks as the source.
//!
//! Every expected value here is worked out by hand in the comment beside it.

use async_trait::async_trait;
use labflow_check::loader::FileSystem;
use labflow_check::plan::PlanError;
use labflow_check::Checked;
use labflow_drivers::error::{DriverError, LimitViolation};
use labflow_drivers::limiter::{Limited, Limits};
use labflow_drivers::model::{Gripper, Tool};
use labflow_drivers::sim::{Fault, SimConfig};
use labflow_drivers::traits::{Arm, Pose, TouchProbe};
use labflow_drivers::units::{Degrees, Kilograms, Millimetres, MillimetresPerSecond, Newtons, Pixels, Seconds};
use labflow_runtime::dryrun::{dry_run, DryRunOptions};
use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use std::path::Path;
use std::sync::{Arc, Mutex};

struct NoFiles;

impl FileSystem for NoFiles {
    fn read(&self, path: &Path) -> std::io::Result<String> {
        Err(std::io::Error::new(std::io::ErrorKind::NotFound, path.display().to_string()))
    }
}

fn checked(source: &str) -> Checked {
    labflow_check::check("test.lab", source, None, &NoFiles)
}

/// Checks `source` and asserts the codes of its diagnostics, in source order.
#[track_caller]
fn check(source: &str, expected: &[&str]) -> Checked {
    let checked = checked(source);
    let messages: Vec<String> = checked.diagnostics.iter().map(|d| format!("{}: {}", d.code, d.message)).collect();
    let codes: Vec<&str> = checked.diagnostics.iter().map(|d| d.code).collect();
    assert_eq!(codes, expected, "{messages:#?}");
    checked
}

fn message(checked: &Checked, code: &str) -> String {
    checked.diagnostics.iter().find(|d| d.code == code).map(|d| d.message.clone()).unwrap_or_default()
}

fn block<F: std::future::Future>(f: F) -> F::Output {
    tokio::runtime::Builder::new_current_thread().enable_time().start_paused(true).build().expect("a runtime").block_on(f)
}

/// An arm and a probe that record every command they get.
#[derive(Default)]
struct Recorder {
    commands: Mutex<Vec<String>>,
}

#[async_trait]
impl Arm for Recorder {
    async fn move_to(&self, target: &Pose, speed: MillimetresPerSecond) -> Result<(), DriverError> {
        self.commands.lock().expect("lock").push(format!("move {:?} at {speed}", target.translation.vector.as_slice()));
        Ok(())
    }
    async fn move_joints(&self, _joints: &[f64], _speed_fraction: f64) -> Result<(), DriverError> {
        Ok(())
    }
    async fn current_pose(&self) -> Result<Pose, DriverError> {
        Ok(Isometry3::identity())
    }
    async fn set_digital_output(&self, _index: u32, _on: bool) -> Result<(), DriverError> {
        Ok(())
    }
    async fn stop(&self) -> Result<(), DriverError> {
        Ok(())
    }
}

#[async_trait]
impl TouchProbe for Recorder {
    async fn guarded_move(
        &self,
        start: &Point3<f64>,
        _direction: &Unit<Vector3<f64>>,
        _travel: Millimetres,
        _speed: MillimetresPerSecond,
        force: Newtons,
    ) -> Result<Point3<f64>, DriverError> {
        self.commands.lock().expect("lock").push(format!("touch at {force}"));
        Ok(*start)
    }
}

// --- the limiter and units ---------------------------------------------------------------------

const LIMITED_CELL: &str = r#"
use std::arms::ur5e
lab cell {
  arm r: ur5e {
    mount: pose() in world
    max_force: 20 N
    max_speed: 25 cm/s
    tool: probe { tip: 1 cm, stem: 0.03 m, noise: 100 um }
  }
  arm g: ur5e { mount: pose(y: 1 m) in world, reach: 0.8 m, payload: 750 g, gripper: fingers { open: 13 cm, force: 40 N } }
  camera eye { }
  zone table { camera: eye, observe: pose(x: 300 mm, z: 300 mm) in g.base, pick_z: 2.2 cm, grid: 20 px }
  station s {
    marker: aruco(id: 1, size: 3 cm, dict: "4x4_50")
    handover: pose() in inst
    tolerance: 1.5 mm, 0.5 deg
    action run takes 2 min
  }
  scripts sandbox { time: 100 ms }
}
"#;

#[test]
fn every_field_kind_reaches_the_resolved_lab_in_its_own_unit() {
    let checked = check(LIMITED_CELL, &[]);
    let lab = &checked.lab;
    let r = lab.arm("r").expect("r");
    let g = lab.arm("g").expect("g");
    // Force: 20 N is 20 newtons (the checker computes in thousandths of a newton).
    assert_eq!(r.max_force, Newtons::new(20.0));
    assert_eq!(g.gripper, Some(Gripper::Fingers { open: Millimetres::new(130.0), force: Some(Newtons::new(40.0)) }));
    // Speed: 25 cm/s is 250 mm/s.
    assert_eq!(r.max_speed, MillimetresPerSecond::new(250.0));
    // Length: 0.8 m is 800 mm; 1 cm, 0.03 m and 100 µm are 10, 30 and 0.1 mm.
    assert_eq!(g.reach, Millimetres::new(800.0));
    assert_eq!(r.tool, Some(Tool::Probe { tip: Millimetres::new(10.0), stem: Millimetres::new(30.0), noise: Millimetres::new(0.1) }));
    // Mass: 750 g is 0.75 kg.
    assert_eq!(g.payload, Some(Kilograms::new(0.75)));
    // Duration: 2 min is 120 s; the script limit's 100 ms is 100 ms.
    let s = lab.station("s").expect("s");
    assert_eq!(s.action("run").map(|a| a.duration), Some(Seconds::new(120.0)));
    assert_eq!(lab.script_limits.time_ms, 100);
    // Angle and length of a tolerance; the marker's 3 cm is 30 mm.
    let tolerance = s.tolerance.clone().expect("tolerance");
    assert_eq!((tolerance.position, tolerance.angle), (Millimetres::new(1.5), Some(Degrees::new(0.5))));
    assert_eq!(s.marker.as_ref().map(|m| m.size), Some(Millimetres::new(30.0)));
    // Pixels, and a length in a zone: 2.2 cm is 22 mm.
    let zone = lab.zone("table").expect("table");
    assert_eq!((zone.grid, zone.pick_z), (Pixels::new(20.0), Millimetres::new(22.0)));
    // The plan carries the same numbers: newtons, not thousandths.
    let plan = checked.plan(None, &[]);
    assert!(matches!(plan, Err(PlanError::NoProtocol)));
    let json = serde_json::to_value(lab).expect("json");
    assert_eq!(json["arms"][0]["max_force"], 20.0);
    assert_eq!(json["arms"][0]["max_speed"], 250.0);
}

#[test]
fn a_20_newton_limit_refuses_21_newtons_and_allows_19() {
    let checked = check(LIMITED_CELL, &[]);
    let limits = Limits::from_model(checked.lab.arm("r").expect("r"));
    let recorder = Arc::new(Recorder::default());
    let probe = Limited::new(recorder.clone() as Arc<dyn TouchProbe>, limits);
    let down = Unit::new_normalize(Vector3::new(0.0, 0.0, -1.0));
    let start = Point3::new(400.0, 0.0, 200.0);
    let press = |newtons: f64| {
        block(probe.guarded_move(&start, &down, Millimetres::new(30.0), MillimetresPerSecond::new(10.0), Newtons::new(newtons)))
    };
    assert!(press(19.0).is_ok());
    assert!(matches!(press(21.0), Err(DriverError::Limit(LimitViolation::BadForce { .. }))));
    assert_eq!(recorder.commands.lock().expect("lock").as_slice(), ["touch at 19 N"]);
}

#[test]
fn a_25_cm_per_second_limit_refuses_260_mm_per_second() {
    let checked = check(LIMITED_CELL, &[]);
    let limits = Limits::from_model(checked.lab.arm("r").expect("r"));
    let recorder = Arc::new(Recorder::default());
    let arm = Limited::new(recorder.clone() as Arc<dyn Arm>, limits);
    let target = Isometry3::translation(400.0, 0.0, 200.0);
    assert!(matches!(
        block(arm.move_to(&target, MillimetresPerSecond::new(260.0))),
        Err(DriverError::Limit(LimitViolation::TooFast { .. }))
    ));
    assert!(block(arm.move_to(&target, MillimetresPerSecond::new(240.0))).is_ok());
    assert_eq!(recorder.commands.lock().expect("lock").len(), 1);
    // The checker refuses the same constant before any run: 260 > 250.
    let protocol = format!(
        "{LIMITED_CELL}\nprotocol p() {{\n  move r to pose(x: 400 mm, z: 200 mm) in world speed 260 mm/s recover {{ log \"x\" }}\n}}\n"
    );
    let refused = check(&protocol, &["E0205"]);
    assert!(message(&refused, "E0205").contains("260 mm/s is above `r`'s limit of 250 mm/s"), "{}", message(&refused, "E0205"));
    check(&protocol.replace("260 mm/s", "24 cm/s"), &[]);
}

#[test]
fn every_arm_model_has_a_top_speed_that_the_checker_holds_a_constant_to() {
    let checked = check("use std::arms::*\nlab c { }", &[]);
    let symbols = &checked.symbols;
    for name in ["ur3e", "ur5e", "ur10e", "mg400", "gofa_crb15000"] {
        let cell = format!("use std::arms::{name}\nlab c {{ arm a: {name} {{ mount: pose() in world }} }}");
        let checked = check(&cell, &[]);
        let speed = checked.lab.arm("a").expect("a").max_speed;
        // Data-sheet speeds: 1 m/s for the URs, 2.2 m/s for the GoFa; 500 mm/s is labflow's cap
        // for the MG400, whose data sheet gives joint speeds only. None is the 250 mm/s fallback.
        let expected = match name {
            "gofa_crb15000" => 2200.0,
            "mg400" => 500.0,
            _ => 1000.0,
        };
        assert_eq!(speed, MillimetresPerSecond::new(expected), "{name}");
    }
    let _ = symbols;
    // The MG400 at 600 mm/s is refused by the checker, as the limiter would refuse it.
    let mg = "use std::arms::mg400\nlab c { arm mg: mg400 { mount: pose() in world } }\n";
    check(
        &format!("{mg}protocol p() {{\n  move mg to pose(x: 250 mm, z: 100 mm) in mg.base speed 600 mm/s recover {{ log \"x\" }}\n}}"),
        &["E0205"],
    );
    check(
        &format!("{mg}protocol p() {{\n  move mg to pose(x: 250 mm, z: 100 mm) in mg.base speed 400 mm/s recover {{ log \"x\" }}\n}}"),
        &[],
    );
    // A cell may lower an arm's speed, never raise it above the data sheet: 5 m/s > 1 m/s.
    let fast = check("use std::arms::ur5e\nlab c { arm r: ur5e { mount: pose() in world, max_speed: 5 m/s } }", &["E0205"]);
    assert!(message(&fast, "E0205").contains("above the 1000 mm/s"), "{}", message(&fast, "E0205"));
}

const TWO_ARMS: &str = r#"
use std::arms::ur5e
lab cell {
  arm r1: ur5e { mount: pose() in world, camera: eye }
  arm r2: ur5e { mount: pose(y: 500 mm) in world }
  camera eye { mount: pose(z: 50 mm) in r1.tool }
}
"#;

#[test]
fn a_pose_in_an_arms_tool_frame_out_of_reach_wherever_the_tool_is_is_an_error() {
    // The UR5e reaches 850 mm: a point 1800 mm from its own tool is at least 1800 − 850 = 950 mm
    // from its base wherever the tool is, so beyond its reach; 1600 mm may be 750 mm away.
    let own = |x: &str| format!("{TWO_ARMS}protocol p() {{\n  move r1 to pose(x: {x}) in r1.tool recover {{ log \"x\" }}\n}}");
    let far = check(&own("1800 mm"), &["E0501"]);
    assert!(message(&far, "E0501").contains("at least 950 mm"), "{}", message(&far, "E0501"));
    check(&own("1600 mm"), &[]);
    // For r2, 500 mm from r1: a point 3000 mm from r1's tool is at least 3000 − 850 = 2150 mm
    // from r1's base, so at least 2150 − 500 = 1650 mm from r2's.
    let other = |x: &str| format!("{TWO_ARMS}protocol p() {{\n  move r2 to pose(x: {x}) in r1.tool recover {{ log \"x\" }}\n}}");
    let far = check(&other("3000 mm"), &["E0501"]);
    assert!(message(&far, "E0501").contains("at least 1650 mm"), "{}", message(&far, "E0501"));
    check(&other("1000 mm"), &[]);
    // Through the camera on r1's tool, 50 mm out: √(1800² + 50²) − 850 = 950.7 mm.
    let camera = format!("{TWO_ARMS}protocol p() {{\n  move r1 to pose(x: 1800 mm) in eye recover {{ log \"x\" }}\n}}");
    let far = check(&camera, &["E0501"]);
    assert!(message(&far, "E0501").contains("at least 950.7 mm"), "{}", message(&far, "E0501"));
}

#[test]
fn values_given_for_a_run_go_through_the_checks_of_the_source() {
    let source = format!(
        "{TWO_ARMS}protocol p(x: length = 300 mm, t: duration = 1 s, n: count = 3) {{\n  move r1 to pose(x: x, z: 100 mm) in world recover {{ log \"x\" }}\n  wait t\n  repeat n - 1 {{\n    wait 1 s\n  }}\n}}"
    );
    let checked = check(&source, &[]);
    assert!(checked.plan(None, &[]).is_ok());
    let rejected = |name: &str, value: &str, code: &str| match checked.plan(None, &[(name.to_string(), value.to_string())]) {
        Err(PlanError::Rejected(d)) => assert!(d.iter().any(|d| d.code == code), "{name}={value}: {d:#?}"),
        other => panic!("{name}={value}: {other:?}"),
    };
    // 5 m is beyond the UR5e's 850 mm, as `pose(x: 5 m)` would be.
    rejected("x", "5m", "E0501");
    // A negative wait, as `wait -5 s` would be.
    rejected("t", "-5s", "E0205");
    // 0 − 1 is no count.
    rejected("n", "0", "E0205");
    // A default the source would reject is reported by `check`, at the line it breaks, with a
    // label at the default.
    let bad_default = source.replace("t: duration = 1 s", "t: duration = -5 s");
    let checked = check(&bad_default, &["E0205"]);
    assert!(checked.diagnostics[0].labels.iter().any(|l| l.message == "with this default"));
}

#[test]
fn a_four_axis_arm_never_tilts_its_tool_in_the_checker_or_in_the_simulator() {
    let mg = "use std::arms::mg400\nlab c { arm mg: mg400 { mount: pose() in world } }\n";
    let tilted = check(
        &format!("{mg}protocol p() {{\n  move mg to pose(x: 250 mm, z: 100 mm, pitch: 10 deg) in mg.base recover {{ log \"x\" }}\n}}"),
        &["E0503"],
    );
    assert!(message(&tilted, "E0503").contains("tilts it by 10 deg"), "{}", message(&tilted, "E0503"));
    // Turning about the vertical is what it does.
    check(
        &format!("{mg}protocol p() {{\n  move mg to pose(x: 250 mm, z: 100 mm, yaw: 90 deg) in mg.base recover {{ log \"x\" }}\n}}"),
        &[],
    );
    // The simulated MG400 refuses a tilted target itself, without taking any time for it.
    let checked = check(mg, &[]);
    let sim = labflow_drivers::sim::SimLab::new(&checked.lab, SimConfig::default());
    let arm = labflow_drivers::sim::devices::SimArm { name: "mg".to_string(), world: sim.world.clone() };
    let target = Isometry3::from_parts(Translation3::new(250.0, 0.0, 100.0), UnitQuaternion::from_euler_angles(0.0, 0.2, 0.0));
    let (result, waited) = block(async {
        let start = tokio::time::Instant::now();
        let result = arm.move_to(&target, MillimetresPerSecond::new(100.0)).await;
        (result, start.elapsed())
    });
    assert!(matches!(result, Err(DriverError::Unsupported { .. })), "{result:?}");
    assert_eq!(waited, std::time::Duration::ZERO);
}

#[test]
fn a_target_outside_the_joints_ranges_is_an_error_in_the_checker_and_refused_by_the_simulator() {
    let mg = "use std::arms::mg400\nlab c { arm mg: mg400 { mount: pose() in world } }\n";
    let moving = |x: f64, y: f64, z: f64| {
        format!("{mg}protocol p() {{\n  move mg to pose(x: {x} mm, y: {y} mm, z: {z} mm) in mg.base recover {{ log \"x\" }}\n}}")
    };
    // Where the forward kinematics put the tool at joints well inside their ranges (J1 20°, J2
    // 30°, J3 40°): reachable, whatever the arithmetic of the inverse.
    let ([x, y, z], _) = labflow_drivers::kinematics::LevelArm::MG400.forward([20.0, 30.0, 40.0, 0.0]);
    check(&moving(x, y, z), &[]);
    // (150, 0, 250) mm is 291 mm from the base, inside the 440 mm reach. By hand: the wrist is
    // 150 − 43 − 66 = 41 mm out and 250 + 57 = 307 mm up from the shoulder, 309.7 mm; with two
    // 175 mm links, sin(J2 − J3) = (309.7² − 2·175²) / (2·175²) = 0.566, J2 − J3 = 34.5°, and
    // J2 = atan2(41, 307) − atan2(175·cos 34.5°, 175 + 175·0.566) = 7.6° − 27.8° = −20.2°, so J3 =
    // −54.7°: under the forearm's −25°.
    let far = check(&moving(150.0, 0.0, 250.0), &["E0504"]);
    assert!(message(&far, "E0504").contains("(150, 0, 250) mm in `mg.base`"), "{}", message(&far, "E0504"));
    // The simulated MG400 refuses it too, without moving or taking time; it makes the other.
    let checked = check(mg, &[]);
    let sim = labflow_drivers::sim::SimLab::new(&checked.lab, SimConfig::default());
    let arm = labflow_drivers::sim::devices::SimArm { name: "mg".to_string(), world: sim.world.clone() };
    let go = |t: Translation3<f64>| {
        block(async {
            let start = tokio::time::Instant::now();
            let result = arm.move_to(&Isometry3::from_parts(t, UnitQuaternion::identity()), MillimetresPerSecond::new(100.0)).await;
            (result, start.elapsed())
        })
    };
    let (result, waited) = go(Translation3::new(150.0, 0.0, 250.0));
    assert!(matches!(&result, Err(DriverError::Unsupported { what, .. }) if what.contains("joints' ranges")), "{result:?}");
    assert_eq!(waited, std::time::Duration::ZERO);
    let (result, waited) = go(Translation3::new(x, y, z));
    assert!(result.is_ok(), "{result:?}");
    assert!(waited > std::time::Duration::ZERO);
}

// --- failures that stay failures ---------------------------------------------------------------

/// A speed only known during the run (a script reaching `random()` is never run by the checker):
/// 5000 mm/s, above the UR5e's 1000 mm/s, so the limiter refuses the move.
const FAST: &str = "script fn fast() -> speed { if random() < 2.0 { quantity(5000, \"mm/s\") } else { quantity(1, \"mm/s\") } }\n";

#[test]
fn a_refusal_is_never_retried_or_recovered_at_any_depth() {
    for (wrapped, depth) in [
        ("repeat 1 {\n    move r1 to pose(x: 300 mm, z: 300 mm) in world speed fast()\n  } on failure retry 3 recover { log \"recovered\" }", 1),
        (
            "repeat 1 {\n    for i in [1, 2] {\n    move r1 to pose(x: 300 mm, z: 300 mm) in world speed fast()\n    }\n  } on failure retry 3 recover { log \"recovered\" }",
            2,
        ),
        ("move r1 to pose(x: 300 mm, z: 300 mm) in world speed fast() on failure retry 3 recover { log \"recovered\" }", 0),
    ] {
        let source = format!("{TWO_ARMS}{FAST}protocol p() {{\n  {wrapped}\n}}");
        let checked = check(&source, &[]);
        let plan = checked.plan(None, &[]).expect("plans");
        let result = dry_run(&plan, &DryRunOptions::default());
        let failure = result.run.failure.clone().unwrap_or_else(|| panic!("depth {depth}: the run must stop"));
        assert_eq!(failure.failure.name(), "refused", "depth {depth}");
        assert!(!failure.recoverable);
        assert_eq!(failure.kind, "move");
        assert_eq!(failure.location.line, source.lines().position(|l| l.contains("speed fast()")).expect("present") + 1);
        assert_eq!((result.run.retries, result.run.recovered), (0, 0), "depth {depth}");
        assert!(result.run.logs.iter().all(|l| !l.text.contains("recovered")), "depth {depth}");
        assert!(!result.success);
    }
}

#[test]
fn retries_have_an_upper_bound() {
    let cell = format!(
        "{TWO_ARMS}protocol p() {{\n  move r1 to pose(x: 300 mm, z: 300 mm) in world on failure retry N recover {{ log \"x\" }}\n}}"
    );
    check(&cell.replace('N', "100"), &[]);
    let refused = check(&cell.replace('N', "101"), &["E0205"]);
    assert!(message(&refused, "E0205").contains("at most 100 times"), "{}", message(&refused, "E0205"));
}

#[test]
fn a_fault_that_never_fired_is_said() {
    let source = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../protocols/cmc.lab")).expect("readable");
    // (The reader's placement is predicted to miss its 1 mm: W0308, a warning.)
    let plan = check(&source, &["W0308"]).plan(None, &[]).expect("plans");
    let mut options = DryRunOptions::default();
    // The plan has far fewer than 9999 steps, and far fewer than 10,000 grasps.
    options.sim.faults = vec![Fault::parse("grasp-lost@step=9999").expect("fault"), Fault::parse("grasp-lost@n=10000").expect("fault")];
    let result = dry_run(&plan, &options);
    assert_eq!(result.world.unfired.len(), 2, "{:#?}", result.world.unfired);
    assert!(
        result.world.unfired[0].contains("`grasp-lost@step=9999` never fired: step 9999 was never reached"),
        "{}",
        result.world.unfired[0]
    );
    assert!(result.world.unfired[1].contains("`grasp-lost@n=10000` never fired: it needed the 10000th"), "{}", result.world.unfired[1]);
    // A fault that fired is not listed.
    options.sim.faults = vec![Fault::parse("grasp-lost@n=1").expect("fault")];
    assert!(dry_run(&plan, &options).world.unfired.is_empty());
}

// --- a checker that never says "no problems" when it did not prove it -------------------------

/// A mobile cell with `n` stations on docks of their own, and a rack.
fn many_stations(n: usize) -> String {
    let mut cell = String::from(
        "use std::arms::gofa_crb15000\nuse std::bases::mir250\nuse std::labware::microplate_96\nlab cell {\n  base simo: mir250 { arms: [r1, r2] }\n  arm r1: gofa_crb15000 { mount: pose(y: 250 mm) in world, camera: wrist }\n  arm r2: gofa_crb15000 { mount: pose(y: -250 mm) in world, gripper: fingers { open: 130 mm } }\n  camera wrist { }\n  storage rack { at: pose(x: 300 mm, y: -450 mm, z: 150 mm) in world, holds: 5 of microplate_96 }\n  storage shelf { at: pose(x: 300 mm, y: -350 mm, z: 150 mm) in world }\n",
    );
    for i in 0..n {
        cell.push_str(&format!(
            "  station s{i} {{ dock: \"d{i}\", marker: aruco(id: {}, size: 30 mm, dict: \"4x4_1000\"), handover: pose(x: -60 mm) in inst, action run takes 1 s }}\n",
            i % 1000
        ));
    }
    cell.push_str("}\n");
    cell
}

#[test]
fn item_names_past_the_62nd_are_still_told_apart() {
    // 70 items, each picked and put away; then the 69th picked and the 70th placed: wrong item.
    let mut body = String::new();
    for i in 0..70 {
        body.push_str(&format!("    pick it{i}: microplate_96 from rack with r2\n    place it{i} at shelf with r2\n"));
    }
    let good = format!("{}protocol p() {{\n  repeat 1 {{\n{body}  }} recover {{ log \"x\" }}\n}}", many_stations(1));
    check(&good, &[]);
    let wrong = good.replace("    place it69 at shelf with r2\n", "    place it68 at shelf with r2\n");
    let checked = check(&wrong, &["E0403"]);
    assert!(message(&checked, "E0403").contains("holds `it69`, not `it68`"), "{}", message(&checked, "E0403"));
}

#[test]
fn stations_past_the_63rd_keep_their_docking_state() {
    let cell = many_stations(70);
    let visit = |go: &str, at: &str| {
        format!("{cell}protocol p() {{\n  repeat 1 {{\n    goto {go}\n    localize {at} using cv with r1\n  }} recover {{ log \"x\" }}\n}}")
    };
    // At its own dock, the 70th station is where the base is: no E0306.
    check(&visit("s69", "s69"), &[]);
    // At the 69th's dock it is not.
    let checked = check(&visit("s68", "s69"), &["E0306"]);
    assert!(message(&checked, "E0306").contains("at `s68`"), "{}", message(&checked, "E0306"));
}

#[test]
fn a_long_station_list_does_not_hide_its_gotos() {
    // `a` is localized, then a loop over 300 stations drives the base: `a.inst` is stale after.
    let cell = many_stations(3);
    let list = vec!["s1"; 300].join(", ");
    let source = format!(
        "{cell}protocol p() {{\n  repeat 1 {{\n    goto s0\n    localize s0 using cv with r1\n    for s in [{list}] {{\n      goto s\n    }}\n    pick plate: microplate_96 from rack with r2\n    place plate at s0.handover with r2\n  }} recover {{ log \"x\" }}\n}}"
    );
    let checked = check(&source, &["E0303"]);
    assert!(message(&checked, "E0303").contains("`s0.inst` is stale"), "{}", message(&checked, "E0303"));
}

#[test]
fn a_checker_that_gave_up_refuses_to_plan_unless_told() {
    let source = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../tests/fixtures/E0003.lab")).expect("readable");
    let checked = checked(&source);
    assert!(checked.errors() > 0, "E0003 is an error: `check` exits 1");
    assert!(matches!(checked.plan(None, &[]), Err(PlanError::Unchecked)));
    assert!(checked.plan_with(None, &[], true).is_ok());
}

#[test]
fn every_branch_is_checked_even_one_that_never_runs() {
    check("protocol p() {\n  if true {\n    log \"on\"\n  } else {\n    wait 5 sec\n  }\n}", &["W0705", "E0204"]);
    check("protocol p() {\n  if false {\n    wait 5 sec\n  }\n}", &["W0705", "E0204"]);
    check("protocol p() {\n  repeat 0 {\n    wait 5 sec\n  }\n}", &["W0704", "E0204"]);
}

#[test]
fn unit_exponents_never_wrap() {
    // mm², then squared six times: mm^128, beyond the ±127 the language keeps.
    let mut source = String::from("protocol p() {\n  let a = 1 mm * 1 mm\n");
    for (i, prev) in ["a", "b", "c", "d", "e", "f"].iter().enumerate() {
        source.push_str(&format!("  let {} = {prev} * {prev}\n", ["b", "c", "d", "e", "f", "g"][i]));
    }
    source.push_str("}\n");
    // a = mm², b = mm⁴, ..., f = mm⁶⁴, g = mm¹²⁸: only the last overflows.
    let checked = check(&source, &["E0203"]);
    assert!(message(&checked, "E0203").contains("beyond ±127"), "{}", message(&checked, "E0203"));
    assert_eq!(checked.sources.location(checked.diagnostics[0].primary.span).line, 8);
}

#[test]
fn two_instruments_on_one_dock_and_count_arithmetic_are_valid() {
    let source = r#"
use std::arms::gofa_crb15000
use std::bases::mir250
lab c {
  base b: mir250 { arms: [r1] }
  arm r1: gofa_crb15000 { mount: pose(y: 250 mm) in world, camera: wrist }
  camera wrist { }
  station a { dock: "bench", at: pose(x: 600 mm) in world, marker: aruco(id: 12, size: 30 mm, dict: "4x4_50") }
  station b2 { dock: "bench", at: pose(x: 600 mm, y: 300 mm) in world, marker: aruco(id: 13, size: 30 mm, dict: "4x4_50") }
}
protocol p(n: count = 3) {
  repeat 1 {
    goto a
    localize a using cv with r1
    localize b2 using cv with r1
    repeat n - 1 {
      log "once less"
    }
  } recover { log "x" }
}
"#;
    check(source, &[]);
}

#[test]
fn an_error_that_follows_from_an_unknown_name_is_not_reported() {
    let cell = r#"
use std::arms::ur5e
use std::labware::microplate_96
lab c {
  arm r1: ur5e { mount: pose() in world, gripper: fingers { open: 130 mm }, camera: eye }
  camera eye { }
  storage rack { at: pose(x: 300 mm, y: -200 mm, z: 50 mm) in world }
  station sealer { at: pose(x: 400 mm) in world, marker: aruco(id: 1, size: 30 mm, dict: "4x4_50"), handover: pose() in inst, tolerance: 10 mm, 5 deg, capture: 12 mm, 6 deg, action receive takes 1 s, action run takes 1 s }
}
"#;
    // (The tolerance is wide enough for a marker's pose alone, and the nest captures it, so that
    // no W0308 or W0115 joins the errors.)
    let body = |steps: &str| {
        format!("{cell}protocol p() {{\n  repeat 1 {{\n    localize sealer using cv with r1\n{steps}  }} recover {{ log \"x\" }}\n}}")
    };
    // `recieve` is unknown (E0110): whether the sealer is open is unknown, so no E0404.
    let source = body("    sealer.recieve\n    pick tube from rack with r1\n    place tube at sealer.handover with r1\n    sealer.run\n");
    check(&source, &["E0110"]);
    // An unknown arm (E0101): what the arms hold is unknown, so no E0401 at the place.
    let source = body("    pick tube from rack with r9\n    place tube at rack with r1\n");
    check(&source, &["E0101"]);
    // With the names right, the order mistake is found, and named as the protocol names it.
    let source = body("    pick tube from rack with r1\n    place tube at sealer.handover with r1\n");
    let checked = check(&source, &["E0404"]);
    assert!(message(&checked, "E0404").contains("to place `tube` at `sealer`"), "{}", message(&checked, "E0404"));
}

#[test]
fn docking_on_a_vl_marker_moves_the_base_so_earlier_localizations_go_stale() {
    // `a` and `b` share a dock. `b` is localized by camera, then `a` by docking on its VL
    // marker: the docking moves the base, so `b.inst` is stale (as after a `goto`).
    let source = r#"
use std::arms::gofa_crb15000
use std::bases::mir250
use std::labware::microplate_96
lab c {
  base simo: mir250 { arms: [r1, r2] }
  arm r1: gofa_crb15000 { mount: pose(y: 250 mm) in world, camera: wrist }
  arm r2: gofa_crb15000 { mount: pose(y: -250 mm) in world, gripper: fingers { open: 130 mm } }
  camera wrist { }
  storage rack { at: pose(x: 300 mm, y: -450 mm, z: 150 mm) in world, holds: 5 of microplate_96 }
  station a { dock: "bench", vl_marker: 1, at: pose(x: 600 mm) in world, marker: aruco(id: 1, size: 30 mm, dict: "4x4_50"), handover: pose(x: -60 mm) in inst }
  station b { dock: "bench", at: pose(x: 600 mm, y: -200 mm) in world, marker: aruco(id: 2, size: 30 mm, dict: "4x4_50"), handover: pose(x: -60 mm) in inst }
}
protocol p() {
  repeat 1 {
    goto b
    localize b using cv with r1
    localize a using vl
    pick plate: microplate_96 from rack with r2
    place plate at b.handover with r2
  } recover { log "x" }
}
"#;
    let stale = check(source, &["E0303"]);
    assert!(message(&stale, "E0303").contains("`b.inst` is stale"), "{}", message(&stale, "E0303"));
    // Localized again, `b` is fresh: the placement is predicted from the camera's marker pose,
    // which cannot meet 1.5 mm (W0308); while it was stale, there was nothing to predict from.
    check(&source.replace("    localize a using vl\n", "    localize a using vl\n    localize b using cv with r1\n"), &["W0308"]);
}

#[test]
fn a_four_axis_arm_looks_at_a_marker_only_through_a_camera_that_looks_down() {
    // The executor looks at a marker from straight above. The MG400's tool is level, so a camera
    // mounted along the tool's z axis (pointing up) would need the tool turned over: 180°. (The
    // station lies 130 mm below the base, so that the view 300 mm above it is where the joints go.)
    let cell = |mount: &str| {
        format!(
            "use std::arms::mg400\nlab c {{\n  arm mg: mg400 {{ mount: pose() in world, camera: eye }}\n  camera eye {{ {mount} }}\n  station s {{ at: pose(x: 250 mm, z: -130 mm) in world, marker: aruco(id: 1, size: 30 mm, dict: \"4x4_50\") }}\n}}\nprotocol p() {{\n  localize s using cv with mg recover {{ log \"x\" }}\n}}\n"
        )
    };
    let up = check(&cell(""), &["E0503"]);
    assert!(message(&up, "E0503").contains("tilts it by 180 deg"), "{}", message(&up, "E0503"));
    check(&cell("mount: pose(roll: 180 deg) in mg.tool"), &[]);
}

#[test]
fn a_four_axis_arm_reaches_a_station_a_localization_found_slightly_tilted() {
    // A tilt of 0.5° (what a measured station may have) is levelled; the arm goes to the same
    // position, turned about z only. 30° is the protocol's mistake: refused.
    use labflow_drivers::limiter::{level, tilt, LEVELLED_TILT};
    let measured =
        Isometry3::from_parts(Translation3::new(250.0, 10.0, 50.0), UnitQuaternion::from_euler_angles(0.5f64.to_radians(), 0.0, 0.7));
    assert!(tilt(&measured) <= LEVELLED_TILT);
    let levelled = level(&measured);
    assert!(tilt(&levelled).get() < 1e-9);
    assert_eq!(levelled.translation, measured.translation);
    let (_, _, yaw) = levelled.rotation.euler_angles();
    assert!((yaw - 0.7).abs() < 1e-2, "{yaw}");
    let steep =
        Isometry3::from_parts(Translation3::new(250.0, 10.0, 50.0), UnitQuaternion::from_euler_angles(30f64.to_radians(), 0.0, 0.0));
    assert!(tilt(&steep) > LEVELLED_TILT);
}
