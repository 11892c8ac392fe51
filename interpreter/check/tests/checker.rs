//! What the checker proves, case by case: for each property a program that must pass and
//! programs that must fail, including the paths through branches, loops and recover blocks.
//! Tests are data: one `check(source, expected codes)` helper.

use labflow_check::loader::FileSystem;
use labflow_check::model::Fuse;
use labflow_check::units::{Dim, Num, Quantity, Ratio};
use std::path::Path;

struct NoFiles;

impl FileSystem for NoFiles {
    fn read(&self, path: &Path) -> std::io::Result<String> {
        Err(std::io::Error::new(std::io::ErrorKind::NotFound, format!("{} is not here", path.display())))
    }
}

/// Checks `source` and asserts the codes of its diagnostics, in source order.
#[track_caller]
fn check(source: &str, expected: &[&str]) {
    let checked = labflow_check::check("test.lab", source, None, &NoFiles);
    let codes: Vec<&str> = checked.diagnostics.iter().map(|d| d.code).collect();
    let messages: Vec<String> = checked.diagnostics.iter().map(|d| format!("{}: {}", d.code, d.message)).collect();
    assert_eq!(codes, expected, "{messages:#?}");
}

/// A fixed cell: one UR5e on the table, a rack.
const CELL: &str = r#"
use std::arms::ur5e
use std::labware::{microplate_96, microplate_384}
lab cell {
  arm r1: ur5e { mount: pose() in world, gripper: fingers { open: 130 mm } }
  storage rack { at: pose(x: 300 mm, y: -200 mm, z: 50 mm) in world, holds: 5 of microplate_96 }
  storage shelf { at: pose(x: 300 mm, y: 200 mm, z: 50 mm) in world }
}
"#;

/// A mobile cell: two arms on a base, two stations.
const MOBILE: &str = r#"
use std::arms::gofa_crb15000
use std::bases::mir250
use std::labware::microplate_96
use std::instruments::plate_sealer
lab cell {
  base simo: mir250 { arms: [r1, r2] }
  arm r1: gofa_crb15000 { mount: pose(y: 250 mm) in world, tool: probe { tip: 10 mm }, camera: wrist }
  arm r2: gofa_crb15000 { mount: pose(y: -250 mm) in world, gripper: fingers { open: 130 mm } }
  camera wrist { }
  storage rack { at: pose(x: 300 mm, y: -450 mm, z: 150 mm) in world, holds: 5 of microplate_96 }
  station a: plate_sealer {
    dock: "a", vl_marker: 1
    at: pose(x: 600 mm) in world
    marker: aruco(id: 1, size: 30 mm, dict: "4x4_50")
    touch in marker {
      top: (10, 10, 0) mm, (90, 10, 0) mm, (50, 80, 0) mm
      front: (10, -5, -20) mm, (90, -5, -20) mm
      side: (105, 40, -20) mm
    }
    handover: pose(x: -60 mm, y: -100 mm) in inst
  }
  station b: plate_sealer {
    dock: "b"
    marker: aruco(id: 2, size: 30 mm, dict: "4x4_50")
    handover: pose(x: -60 mm) in inst
  }
}
"#;

fn with(cell: &str, protocol: &str) -> String {
    format!("{cell}\n{protocol}")
}

/// A full visit of station `a`, handled so that recovery warnings stay out of the way.
const VISIT_A: &str = r#"
protocol p() {
  repeat 1 {
    pick plate: microplate_96 from rack with r2
    goto a
    localize a using cv + touch with r1
    a.receive
    place plate at a.handover with r2
    a.run
    a.give
    pick plate from a.handover with r2
    place plate at rack with r2
  } recover { log "stopped" }
}
"#;

// --- 1. names ----------------------------------------------------------------------------------

#[test]
fn names_resolve() {
    // A move can fail (a protective stop): with nothing to handle it, W0601 says the run stops.
    check(&with(CELL, "protocol p() { move r1 to rack.at }"), &["W0601"]);
    check(&with(CELL, "protocol p() { move r1 to rack.at recover { log \"stopped\" } }"), &[]);
}

#[test]
fn unknown_names_are_errors_with_suggestions() {
    let checked = labflow_check::check("t.lab", &with(CELL, "protocol p() { move r1 to rakc.at recover { log \"x\" } }"), None, &NoFiles);
    assert_eq!(checked.diagnostics.len(), 1);
    assert_eq!(checked.diagnostics[0].code, "E0101");
    assert_eq!(checked.diagnostics[0].hint.as_deref(), Some("did you mean `rack`?"));
}

#[test]
fn duplicates_are_errors() {
    check("lab cell { button go { input: 1 } button go { input: 2 } }", &["E0102"]);
    check("protocol p() { wait 1 s } protocol p() { wait 2 s }", &["E0102"]);
    check("protocol p(n: count, n: count) { wait 1 s }", &["E0102"]);
}

#[test]
fn all_problems_are_collected_not_just_the_first() {
    check(&with(CELL, "protocol p() {\n log rakc\n wait 5 sec\n let t = 5 mm + 2 s\n}"), &["E0101", "E0204", "E0203"]);
}

// --- 2. types and units ---------------------------------------------------------------------------

#[test]
fn a_reach_must_be_a_length() {
    check("lab cell { arm r1 { reach: 900 mm } }", &[]);
    check("lab cell { arm r1 { reach: 90 deg } }", &["E0202"]);
    check("lab cell { arm r1 { reach: 900 } }", &["E0208"]);
}

#[test]
fn a_nest_capture_is_a_positive_length_and_optionally_an_angle() {
    let lab = |fields: &str| format!("use std::instruments::plate_reader\nlab cell {{ station s {{ {fields} }} }}");
    check(&lab("capture: 4 mm, 2 deg"), &[]);
    check(&lab("capture: 4"), &["E0208"]);
    check(&lab("capture: 2 deg"), &["E0202"]);
    check(&lab("capture: 4 s"), &["E0202"]);
    check(&lab("capture: 4 mm, 2 mm"), &["E0202"]);
    check(&lab("capture: -1 mm"), &["E0205"]);
    check(&lab("capture: 4 mm, 0 deg"), &["E0205"]);
    check(&lab("capture: 4 mm, 2 deg, 3 deg"), &["E0202"]);
    // Narrower than the default tolerance (1.5 mm): the tolerance promises what the nest cannot keep.
    check(&lab("capture: 1 mm"), &["W0115"]);
    check(&lab("capture: 1.5 mm"), &[]);
    // In its unit whatever the source wrote: 0.4 cm is 4 mm, 0.05 rad is 2.8648 deg.
    let checked = labflow_check::check("t.lab", &lab("capture: 0.4 cm, 0.05 rad"), None, &NoFiles);
    let capture = checked.lab.stations[0].capture.clone().expect("declared");
    assert!((capture.lateral.get() - 4.0).abs() < 1e-12);
    assert!((capture.angle.expect("declared").get() - 0.05f64.to_degrees()).abs() < 1e-9);
    // From the model (the reader's 2 mm, 1 deg), unless the station gives its own.
    let from_model =
        labflow_check::check("t.lab", "use std::instruments::plate_reader\nlab cell { station s: plate_reader { } }", None, &NoFiles);
    let capture = from_model.lab.stations[0].capture.clone().expect("the model's");
    assert_eq!((capture.lateral.get(), capture.angle.map(|a| a.get())), (2.0, Some(1.0)));
    let own = labflow_check::check(
        "t.lab",
        "use std::instruments::plate_reader\nlab cell { station s: plate_reader { capture: 3 mm } }",
        None,
        &NoFiles,
    );
    assert_eq!(own.lab.stations[0].capture.as_ref().map(|c| (c.lateral.get(), c.angle)), Some((3.0, None)));
}

#[test]
fn a_tolerance_wider_than_the_nest_captures_warns() {
    // The reader's nest captures 2 mm, 1 deg: a 2 mm tolerance is as wide, 2.5 mm wider.
    let reader = |fields: &str| format!("use std::instruments::plate_reader\nlab cell {{ station s: plate_reader {{ {fields} }} }}");
    check(&reader("tolerance: 2 mm, 1 deg"), &[]);
    check(&reader("tolerance: 2.5 mm"), &["W0115"]);
    check(&reader("tolerance: 1 mm, 1.5 deg"), &["W0115"]);
    // A capture with no angle forgives the turn that moves the plate's corners by its length:
    // 3 mm over the footprint's half diagonal, √(63.88² + 42.74²) = 76.859 mm, is 2.236 deg.
    check(&reader("capture: 3 mm, tolerance: 1 mm, 2.2 deg"), &[]);
    check(&reader("capture: 3 mm, tolerance: 1 mm, 2.3 deg"), &["W0115"]);
    // Every instrument of the standard library is coherent as shipped.
    for model in ["pipetting_station", "plate_sealer", "plate_reader", "shaker"] {
        check(&format!("use std::instruments::{model}\nlab cell {{ station s: {model} {{ }} }}"), &[]);
    }
}

#[test]
fn mixed_units_of_one_dimension_add_exactly() {
    check("protocol p() { wait 6 min + 20 s }", &[]);
    check("protocol p() { assert 6 min + 20 s == 380 s, \"exact\" }", &[]);
    check("protocol p() { assert 1.5 mm + 2 cm == 21.5 mm }", &[]);
    // Independently: 6 min = 360 s, so the sum is exactly the rational 380.
    let sum = Quantity::from_literal("6", "min").unwrap().value.plus(Quantity::from_literal("20", "s").unwrap().value);
    assert_eq!(sum, Num::Exact(Ratio::integer(380)));
    assert_eq!(Quantity::from_literal("250", "mm/s").unwrap().dim, Dim::SPEED);
}

#[test]
fn different_dimensions_do_not_mix() {
    check("protocol p() { let x = 5 mm + 2 s }", &["E0203"]);
    check("protocol p() { if 5 mm > 2 s { wait 1 s } }", &["E0203"]);
    check("protocol p() { wait 10 mm }", &["E0202"]);
    check("protocol p() { wait 10 }", &["E0208"]);
    check("protocol p() { let speed: speed = 250 mm / 1 s }", &[]);
    check("protocol p() { let speed: speed = 250 mm }", &["E0202"]);
}

#[test]
fn parameters_have_types() {
    check("protocol p(n: count = 3, gap: length = 5 mm) { repeat n { wait 1 s } }", &[]);
    check("protocol p(gap: length = 5 s) { wait 1 s }", &["E0202"]);
    check("protocol p(n: integer) { wait 1 s }", &["E0206"]);
}

// --- 3. frames --------------------------------------------------------------------------------------

#[test]
fn poses_in_linked_frames_are_usable() {
    check(&with(CELL, "protocol p() { repeat 1 { move r1 to pose(x: 100 mm) in r1.base\n move r1 to pose(x: 100 mm) in world } recover { log \"x\" } }"), &[]);
}

#[test]
fn a_frame_no_transform_links_to_the_arm_is_an_error() {
    let cell = "use std::arms::mg400\nlab cell { arm mg: mg400 { } arm ur: mg400 { mount: pose() in world } }";
    check(&with(cell, "protocol p() { move mg to pose(x: 100 mm) in world recover { log \"x\" } }"), &["E0301"]);
    check(&with(cell, "protocol p() { move ur to pose(x: 100 mm) in mg.base recover { log \"x\" } }"), &["E0301"]);
    check(&with(cell, "protocol p() { move mg to pose(x: 100 mm) in mg.base recover { log \"x\" } }"), &[]);
}

#[test]
fn station_frames_are_known_only_after_localize() {
    check(&with(MOBILE, VISIT_A), &[]);
    let early = VISIT_A.replace("    localize a using cv + touch with r1\n", "");
    check(&with(MOBILE, &early), &["E0302", "E0302"]);
}

#[test]
fn station_frames_go_stale_when_the_base_moves() {
    let stale = VISIT_A.replace("    a.receive\n", "    goto b\n    goto a\n    a.receive\n");
    check(&with(MOBILE, &stale), &["E0303", "E0303"]);
    let relocalized =
        VISIT_A.replace("    a.receive\n", "    goto b\n    goto a\n    localize a using cv + touch with r1\n    a.receive\n");
    check(&with(MOBILE, &relocalized), &[]);
}

#[test]
fn localization_on_only_one_branch_is_not_enough() {
    // The condition is always false, so the block never runs (W0705) and `a` is never localized.
    let branch = VISIT_A.replace("    localize a using cv + touch with r1\n", "    if true and false { localize a using cv with r1 }\n");
    check(&with(MOBILE, &branch), &["W0705", "E0302", "E0302"]);
}

#[test]
fn a_pose_needs_a_frame() {
    check(&with(CELL, "protocol p() { move r1 to pose(x: 100 mm) recover { log \"x\" } }"), &["E0304"]);
    check(&with(CELL, "protocol p() { move r1 to pose(x: 100 mm) in wrld recover { log \"x\" } }"), &["E0304"]);
}

// --- 4. state ----------------------------------------------------------------------------------------

const HANDLED: &str = "} recover { log \"stopped\" }\n}";

fn handled(body: &str) -> String {
    format!("protocol p(flag: bool = true) {{\n  repeat 1 {{\n{body}\n  {HANDLED}")
}

#[test]
fn pick_then_place_is_fine() {
    check(&with(CELL, &handled("pick plate: microplate_96 from rack with r1\nplace plate at shelf with r1")), &[]);
}

#[test]
fn place_from_an_empty_gripper_is_an_error() {
    check(&with(CELL, &handled("place plate at shelf with r1")), &["E0401", "E0101"]);
    check(
        &with(CELL, &handled("pick plate: microplate_96 from rack with r1\nplace plate at shelf with r1\nplace plate at rack with r1")),
        &["E0401"],
    );
}

#[test]
fn pick_into_a_full_gripper_is_an_error() {
    check(&with(CELL, &handled("pick a: microplate_96 from rack with r1\npick b: microplate_96 from rack with r1")), &["E0402"]);
}

#[test]
fn gripper_state_joins_across_branches() {
    // Picked on one branch only: the place may find the gripper empty.
    check(&with(CELL, &handled("if flag { pick plate: microplate_96 from rack with r1 }\nplace plate at shelf with r1")), &["E0401"]);
    // Picked on both branches: fine.
    check(
        &with(CELL, &handled("pick plate: microplate_96 from rack with r1\nif flag { place plate at shelf with r1 } else { place plate at rack with r1 }")),
        &[],
    );
}

#[test]
fn gripper_state_is_tracked_around_loops() {
    // Each iteration picks and places: fine however often it runs.
    check(&with(CELL, "protocol p(n: count = 3) { repeat n { pick plate: microplate_96 from rack with r1\n place plate at shelf with r1 } recover { log \"x\" } }"), &[]);
    // Picked in the loop, never placed: the second iteration picks into a full gripper.
    check(
        &with(CELL, "protocol p(n: count = 3) { repeat n { pick plate: microplate_96 from rack with r1 } recover { log \"x\" } }"),
        &["E0402"],
    );
}

#[test]
fn gripper_state_is_tracked_into_recover_blocks() {
    // The recover runs after the pick may have failed: the gripper may be empty there.
    check(
        &with(CELL, "protocol p() { repeat 1 { pick plate: microplate_96 from rack with r1\n place plate at shelf with r1 } recover { place plate at rack with r1 } }"),
        &["E0401", "W0601"],
    );
}

#[test]
fn labware_must_match_the_storage() {
    check(&with(CELL, &handled("pick plate: microplate_384 from rack with r1\nplace plate at shelf with r1")), &["E0201"]);
}

#[test]
fn instruments_follow_receive_place_run_give_pick() {
    check(&with(MOBILE, VISIT_A), &[]);
    let without_receive = VISIT_A.replace("    a.receive\n", "");
    check(&with(MOBILE, &without_receive), &["E0404"]);
    let run_twice = VISIT_A.replace("    a.run\n", "    a.run\n    a.run\n");
    check(&with(MOBILE, &run_twice), &["E0404"]);
    let pick_early = VISIT_A.replace("    a.give\n", "");
    check(&with(MOBILE, &pick_early), &["E0404"]);
}

#[test]
fn instrument_order_holds_around_loops() {
    // Three full visits in a row are fine; a loop that leaves the instrument loaded is not.
    let three = VISIT_A.replace("repeat 1 {", "repeat 3 {");
    check(&with(MOBILE, &three), &[]);
    let leaves_loaded = VISIT_A
        .replace("    a.give\n    pick plate from a.handover with r2\n    place plate at rack with r2\n", "")
        .replace("repeat 1 {", "repeat 2 {");
    // The second cycle's `receive` finds the sealer done, its plate never given back.
    check(&with(MOBILE, &leaves_loaded), &["E0404"]);
}

// --- 5. reach -----------------------------------------------------------------------------------------

#[test]
fn targets_inside_the_envelope_pass() {
    check(&with(CELL, "protocol p() { move r1 to pose(x: 600 mm, y: 300 mm) in world recover { log \"x\" } }"), &[]);
}

#[test]
fn a_static_target_out_of_reach_is_an_error_with_the_distance() {
    let checked = labflow_check::check(
        "t.lab",
        &with(CELL, "protocol p() { move r1 to pose(x: 600 mm, y: 800 mm) in world recover { log \"x\" } }"),
        None,
        &NoFiles,
    );
    assert_eq!(checked.diagnostics.len(), 1);
    let d = &checked.diagnostics[0];
    assert_eq!(d.code, "E0501");
    // √(600² + 800²) = 1000 mm, beyond the UR5e's 850 mm.
    assert!(d.message.contains("1000 mm") && d.message.contains("850 mm"), "{}", d.message);
}

#[test]
fn reach_is_measured_from_the_arms_own_mount() {
    // r2 stands at y = -250 mm: a point at y = +690 mm is 940 mm away (the GoFa reaches 950 mm:
    // within 5 % of the edge), and its approach 50 mm above is √(940² + 50²) = 941.3 mm away,
    // still in reach. At y = +700 mm the point is 950 mm away, in reach, but its approach is
    // √(950² + 50²) = 951.3 mm away, beyond it; at y = +750 mm both are out.
    let near = "protocol p() { repeat 1 { pick plate: microplate_96 from rack with r2\n place plate at pose(y: 690 mm) in world with r2 } recover { log \"x\" } }";
    check(&with(MOBILE, near), &["W0502"]);
    let edge = near.replace("y: 690 mm", "y: 700 mm");
    let checked = labflow_check::check("t.lab", &with(MOBILE, &edge), None, &NoFiles);
    let approach = checked.diagnostics.iter().find(|d| d.code == "E0501").expect("the approach is out of reach");
    assert!(approach.message.contains("approach 50 mm above") && approach.message.contains("951.3 mm"), "{}", approach.message);
    let far = near.replace("y: 690 mm", "y: 750 mm");
    check(&with(MOBILE, &far), &["E0501"]);
}

#[test]
fn arm_models_carry_their_published_reach() {
    for (model, reach) in [("ur5e", 850.0), ("mg400", 440.0), ("gofa_crb15000", 950.0)] {
        let source = format!("use std::arms::{model}\nlab c {{ arm a: {model} {{ mount: pose() in world }} }}");
        let checked = labflow_check::check("t.lab", &source, None, &NoFiles);
        assert!(checked.diagnostics.is_empty());
        assert_eq!(checked.lab.arms[0].reach.get(), reach, "{model}");
    }
}

#[test]
fn a_touch_layout_that_cannot_meet_the_tolerance_warns_with_the_figure() {
    let cramped = MOBILE
        .replace("(90, 10, 0) mm, (50, 80, 0) mm", "(14, 10, 0) mm, (12, 14, 0) mm")
        .replace("(90, -5, -20) mm", "(14, -5, -20) mm")
        .replace("(105, 40, -20) mm", "(16, 12, -20) mm");
    let checked = labflow_check::check("t.lab", &with(&cramped, VISIT_A), None, &NoFiles);
    let codes: Vec<&str> = checked.diagnostics.iter().map(|d| d.code).collect();
    assert_eq!(codes, ["W0308"], "{:?}", checked.diagnostics);
    let d = &checked.diagnostics[0];
    // The warning stands at the placement and names the localization that leads to it.
    assert!(
        d.message.starts_with("placing at `a` with `r2` after `cv + touch` with `r1` is predicted to miss its tolerance of 1.5 mm"),
        "{}",
        d.message
    );
    assert_eq!(&with(&cramped, VISIT_A)[d.primary.span.start as usize..d.primary.span.end as usize], "a.handover");
    // Touch points 2 to 6 mm apart measure the faces' normals over a baseline a seventh of the
    // example's, so the contact noise dominates, and the hint says how to spread the points.
    assert!(d.primary.message.contains("contact noise") && d.primary.message.contains("dominates"), "{}", d.primary.message);
    assert!(d.hint.as_deref().is_some_and(|h| h.contains("spread the touch points")), "{:?}", d.hint);
    // A loop whose count is a parameter is checked to a fixed point over several passes, of which
    // only the last keeps its diagnostics: the warning must survive that too.
    let looped = VISIT_A.replace("protocol p() {\n  repeat 1 {", "protocol p(n: count = 5) {\n  repeat n {");
    assert_ne!(looped, VISIT_A);
    let checked = labflow_check::check("t.lab", &with(&cramped, &looped), None, &NoFiles);
    let codes: Vec<&str> = checked.diagnostics.iter().map(|d| d.code).collect();
    assert_eq!(codes, ["W0308"], "{:?}", checked.diagnostics);
}

#[test]
fn a_placement_after_a_marker_alone_warns_and_names_the_marker() {
    // The marker's pose is off by up to ±4 mm per axis and ±1° about each: alone it cannot meet
    // the sealer's 1.5 mm, whatever the arms do.
    let cv = VISIT_A.replace("cv + touch with r1", "cv with r1");
    let checked = labflow_check::check("t.lab", &with(MOBILE, &cv), None, &NoFiles);
    let codes: Vec<&str> = checked.diagnostics.iter().map(|d| d.code).collect();
    assert_eq!(codes, ["W0308"], "{:?}", checked.diagnostics);
    let d = &checked.diagnostics[0];
    assert!(d.message.contains("after `cv` with `r1`"), "{}", d.message);
    assert!(d.primary.message.starts_with("the marker pose from `r1`'s camera"), "{}", d.primary.message);
    // Docking alone leaves the base within ±10 mm and the instrument within ±10 mm of its drawing.
    let vl = VISIT_A.replace("cv + touch with r1", "vl");
    let checked = labflow_check::check("t.lab", &with(MOBILE, &vl), None, &NoFiles);
    let d = checked.diagnostics.iter().find(|d| d.code == "W0308").expect("vl alone misses 1.5 mm");
    assert!(d.message.contains("after `vl` is predicted"), "{}", d.message);
    // The touches after the marker bring it within the tolerance (the cell of VISIT_A is clean).
    check(&with(MOBILE, VISIT_A), &[]);
}

#[test]
fn the_studys_full_strategy_docks_then_sees_then_touches_in_one_localize() {
    // `vl + cv + touch`: docking on the VL marker, the marker from the camera, then six touches.
    let full = VISIT_A.replace("cv + touch with r1", "vl + cv + touch with r1");
    let checked = labflow_check::check("t.lab", &with(MOBILE, &full), None, &NoFiles);
    assert!(checked.diagnostics.is_empty(), "{:?}", checked.diagnostics);
    assert_eq!(checked.predictions.len(), 1);
    assert_eq!(checked.predictions[0].strategy, "vl + cv + touch");
    let plan = checked.plan(None, &[]).expect("plans");
    let json = serde_json::to_string(&plan).expect("serializes");
    assert!(json.contains(r#""rough":"vl_cv","touch":true"#), "{json}");
    // It needs what both rough poses need: `b` has no VL marker and no nominal pose, and no touch
    // points; a lab without a base cannot dock at all.
    let at_b = full.replace("localize a", "localize b").replace("goto a", "goto b").replace("a.", "b.");
    let checked = labflow_check::check("t.lab", &with(MOBILE, &at_b), None, &NoFiles);
    let codes: Vec<&str> = checked.diagnostics.iter().map(|d| d.code).collect();
    assert!(codes.contains(&"E0305"), "{:?}", checked.diagnostics);
    let camera_and_dock = VISIT_A.replace("cv + touch with r1", "vl + cv with r1");
    let checked = labflow_check::check("t.lab", &with(MOBILE, &camera_and_dock), None, &NoFiles);
    let d = checked.diagnostics.iter().find(|d| d.code == "W0308").expect("the marker alone misses 1.5 mm");
    assert!(d.message.contains("after `vl + cv` with `r1`"), "{}", d.message);
}

#[test]
fn every_station_a_loop_places_at_is_predicted() {
    // One `place` statement, two stations: each has its own prediction and its own warning.
    let visit = r#"
protocol p() {
  repeat 1 {
    pick plate: microplate_96 from rack with r2
    for s in [a, b] {
      goto s
      localize s using cv with r1
      s.receive
      place plate at s.handover with r2
      s.run
      s.give
      pick plate from s.handover with r2
    }
    place plate at rack with r2
  } recover { log "stopped" }
}
"#;
    let checked = labflow_check::check("t.lab", &with(MOBILE, visit), None, &NoFiles);
    let warned: Vec<&str> = checked.diagnostics.iter().filter(|d| d.code == "W0308").map(|d| d.message.as_str()).collect();
    assert_eq!(warned.len(), 2, "{:?}", checked.diagnostics);
    assert!(warned.iter().any(|m| m.starts_with("placing at `a`")) && warned.iter().any(|m| m.starts_with("placing at `b`")), "{warned:?}");
    let stations: Vec<&str> = checked.predictions.iter().map(|p| p.station.as_str()).collect();
    assert_eq!(stations, ["a", "b"]);
}

// --- 6. recovery coverage ----------------------------------------------------------------------

#[test]
fn steps_that_can_fail_need_a_handler() {
    check(&with(CELL, "protocol p() { pick plate: microplate_96 from rack with r1\n place plate at shelf with r1 }"), &["W0601", "W0601"]);
    check(&with(CELL, "protocol p() { pick plate: microplate_96 from rack with r1 on failure retry 2 recover { log \"x\" }\n place plate at shelf with r1 recover { log \"y\" } }"), &["E0401"]);
}

#[test]
fn a_retry_alone_still_stops_when_it_runs_out() {
    check(&with(CELL, "protocol p() { repeat 1 { pick plate: microplate_96 from rack with r1 on failure retry 2\n place plate at shelf with r1 } recover { log \"x\" } }"), &[]);
    check(&with(CELL, "protocol p() { pick plate: microplate_96 from rack with r1 on failure retry 2\n place plate at shelf with r1 on failure retry 1 }"), &["W0601", "W0601"]);
}

#[test]
fn steps_that_cannot_fail_need_no_handler() {
    check("protocol p() { wait 1 s\n log \"hello\" }", &[]);
    check("protocol p() { wait 1 s recover { log \"never\" } }", &["W0602"]);
}

// --- robustness of the language itself ------------------------------------------------------------

#[test]
fn a_parse_error_is_one_diagnostic_in_words() {
    let checked = labflow_check::check("t.lab", "protocol p() { pick plate from rack wth r2 }", None, &NoFiles);
    assert_eq!(checked.diagnostics.len(), 1);
    let d = &checked.diagnostics[0];
    assert_eq!(d.code, "E0001");
    assert_eq!(d.message, "expected `with` or an operator, found `wth`");
    assert_eq!(d.hint.as_deref(), Some("did you mean `with`?"));
    assert!(!d.message.contains("Rule") && !d.message.contains("positives"));
    // With nothing to name as expected, the message names the next token, not blank space.
    let source = "protocol p() {\n  pick from with r1\n}\n";
    let checked = labflow_check::check("t.lab", source, None, &NoFiles);
    let d = &checked.diagnostics[0];
    assert_eq!(d.message, "unexpected `with`");
    assert_eq!(d.primary.span.start as usize, source.find("with").expect("present"));
    // Exponents are not in the language; the hint says so, whatever the parser tripped on.
    for number in ["1e300 mm", "2.5E-3 s", "4e+2 ms"] {
        let checked = labflow_check::check("t.lab", &format!("protocol p() {{\n  wait {number}\n}}\n"), None, &NoFiles);
        let d = &checked.diagnostics[0];
        assert!(matches!(d.code, "E0001" | "E0204"), "{number}: {}", d.code);
        assert!(d.hint.as_deref().is_some_and(|h| h.contains("exponent")), "{number}: {} / {:?}", d.message, d.hint);
    }
}

#[test]
fn comments_and_doc_comments_are_allowed_everywhere() {
    let source = "/// The cell.\nlab c { /* inline */ button b { input: 1 } // end\n}\n/// Waits.\nprotocol p() { wait 1 s // why\n}";
    check(source, &[]);
}

#[test]
fn a_unit_must_be_on_the_line_of_its_number() {
    // `let n = 5` then `s.run` on the next line must not read as `5 s`.
    let source = "lab c { station s { action beep takes 1 s } }\nprotocol p() { let n = 5\n s.beep recover { log \"x\" } }";
    check(source, &[]);
}

#[test]
fn a_scanner_fuses_the_nearest_marker_or_all_of_them() {
    let cell = |fuse: &str| {
        format!(
            "lab l {{\n  camera scam {{ }}\n  markers ws {{ dict: \"4x4_50\", size: 70 mm, 0: pose() in world }}\n  scanner pls {{ camera: scam, markers: ws{fuse} }}\n}}\n"
        )
    };
    for (fuse, want) in [("", Fuse::Nearest), (", fuse: \"nearest\"", Fuse::Nearest), (", fuse: \"all\"", Fuse::All)] {
        let checked = labflow_check::check("t.lab", &cell(fuse), None, &NoFiles);
        assert!(checked.diagnostics.iter().all(|d| !d.is_error()), "{fuse}: {:?}", checked.diagnostics);
        assert_eq!(checked.lab.scanners[0].fuse, want, "{fuse}");
    }
    let checked = labflow_check::check("t.lab", &cell(", fuse: \"alll\""), None, &NoFiles);
    let d = checked.diagnostics.iter().find(|d| d.code == "E0205").expect("refused");
    assert_eq!(d.message, "a scanner fuses \"nearest\" or \"all\", not \"alll\"");
    assert_eq!(d.hint.as_deref(), Some("did you mean \"all\"?"));
}

// --- abort, ranges and enumerate --------------------------------------------------------------

#[test]
fn abort_ends_its_path() {
    check(&with(CELL, "protocol p() { abort \"stop\" }"), &[]);
    check(&with(CELL, "protocol p() { abort 5 }"), &["E0201"]);
    // What follows never runs: reported once, and nothing in it can fail or be in a wrong state.
    check(&with(CELL, "protocol p() { abort \"stop\"\n move r1 to rack.at\n pick plate: microplate_96 from rack with r1 }"), &["W0706"]);
    // Names and types are still checked there.
    check(&with(CELL, "protocol p() { abort \"stop\"\n wait 5 mm }"), &["W0706", "E0202"]);
    // Branches that all abort end the path too; one that does not keeps it going.
    check(&with(CELL, "protocol p(ok: bool = true) { if ok { abort \"a\" } else { abort \"b\" }\n log \"after\" }"), &["W0706"]);
    check(&with(CELL, "protocol p(ok: bool = true) { if ok { abort \"a\" }\n log \"after\" }"), &[]);
    // A `recover` never catches an abort: nothing in the statement can fail.
    check(&with(CELL, "protocol p() { abort \"stop\" recover { log \"never\" } }"), &["W0602"]);
    // A loop whose body aborts.
    check(&with(CELL, "protocol p(n: count = 2) { repeat n { abort \"stop\" }\n for i in 0..n { abort \"stop\" } }"), &[]);
}

#[test]
fn abort_keeps_a_frame_from_being_used_unlocalized() {
    // The path on which `a` is not localized ends at the abort: no E0302 at the place.
    let guarded = VISIT_A.replace(
        "localize a using cv + touch with r1",
        "if ready { localize a using cv + touch with r1 } else { abort \"not localized\" }",
    );
    let guarded = guarded.replace("protocol p()", "protocol p(ready: bool = true)");
    check(&with(MOBILE, &guarded), &[]);
    let unguarded = guarded.replace("abort \"not localized\"", "log \"not localized\"");
    let checked = labflow_check::check("t.lab", &with(MOBILE, &unguarded), None, &NoFiles);
    let codes: Vec<&str> = checked.diagnostics.iter().map(|d| d.code).collect();
    assert!(codes.contains(&"E0302"), "{codes:?}");
}

#[test]
fn a_range_index_is_a_count() {
    check(&with(CELL, "protocol p() { for i in 0..3 { log i } }"), &[]);
    check(&with(CELL, "protocol p(n: count = 4) { for i in 1..=n { log i + 1, 2 * i, n - 1\n wait i * 1 s\n assert i <= n } }"), &[]);
    // The index is not followed value by value: a branch on it is neither always nor never taken.
    check(&with(CELL, "protocol p() { for i in 0..3 { if i < 2 { log \"early\" } } }"), &[]);
    // Units do not mix with a count.
    check(&with(CELL, "protocol p() { for i in 0..3 { wait i + 1 s } }"), &["E0208"]);
    check(&with(CELL, "protocol p() { for i in 0..3 { if i < 5 mm { log i } } }"), &["E0201"]);
    // It is in scope in its body only.
    check(&with(CELL, "protocol p() { for i in 0..3 { }\n log i }"), &["E0101"]);
}

#[test]
fn a_range_has_count_bounds_in_order() {
    check(&with(CELL, "protocol p() { for i in 0 mm..3 { } }"), &["E0201"]);
    check(&with(CELL, "protocol p() { for i in 1.5..3 { } }"), &["E0201"]);
    check(&with(CELL, "protocol p() { for i in 0..\"3\" { } }"), &["E0201"]);
    check(&with(CELL, "protocol p(n: count = 1) { for i in n - 2..3 { } }"), &["E0205"]);
    // Empty or reversed, when known: a warning, and the body is checked as one that never runs.
    check(&with(CELL, "protocol p() { for i in 5..1 { log i } }"), &["W0707"]);
    check(&with(CELL, "protocol p() { for i in 3..3 { log i } }"), &["W0707"]);
    check(&with(CELL, "protocol p() { for i in 5..=1 { wait 5 mm } }"), &["W0707", "E0202"]);
    check(&with(CELL, "protocol p() { for i in 3..=3 { log i } }"), &[]);
    // More iterations than a run may take.
    check(&with(CELL, "protocol p() { for i in 0..100000000 { log i } }"), &["E0205"]);
}

#[test]
fn the_state_is_followed_through_ranges() {
    let handled = |body: &str| format!("protocol p(n: count = 2) {{ repeat 1 {{ {body} }} recover {{ log \"stopped\" }} }}");
    // Picked and placed each time: fine, for a known range, a long one and an unknown one.
    for range in ["0..2", "0..1000000", "0..n", "1..=n"] {
        let body = format!("for i in {range} {{ pick plate: microplate_96 from rack with r1\n place plate at shelf with r1 }}");
        check(&with(CELL, &handled(&body)), &[]);
    }
    // Picked each time, never placed: the second iteration's pick finds the gripper full.
    for range in ["0..2", "0..n", "0..1000000"] {
        let body = format!("for i in {range} {{ pick plate: microplate_96 from rack with r1 }}");
        check(&with(CELL, &handled(&body)), &["E0402"]);
    }
    // One iteration only: nothing is picked twice.
    check(&with(CELL, &handled("for i in 0..1 { pick plate: microplate_96 from rack with r1 }")), &[]);
}

#[test]
fn enumerate_counts_the_elements() {
    check(&with(CELL, "protocol p() { for (i, d) in enumerate([1 mm, 2 mm]) { wait i * 1 s\n log d + 1 mm, i + 1 } }"), &[]);
    check(&with(CELL, "protocol p() { for (i, d) in enumerate([1 mm]) { log i + d } }"), &["E0208"]);
    check(&with(CELL, "protocol p() { for (i, d) in enumerate(5) { } }"), &["E0201"]);
    check(&with(CELL, "protocol p() { for (i, d) in enumerate([1]) { }\n log i }"), &["E0101"]);
}

#[test]
fn ranges_enumerate_and_abort_lower_to_their_steps() {
    use labflow_check::plan::{Expr, Plan, PlanValue, StepKind};
    let source = with(
        CELL,
        "protocol p(n: count = 3, ok: bool = true) {\n for i in 1..=n { log i }\n for (k, d) in enumerate([1 mm, 2 mm]) { log k, d }\n for j in 0..2 { log j }\n if not ok { abort \"not ok\" }\n}",
    );
    let checked = labflow_check::check("t.lab", &source, None, &NoFiles);
    assert!(checked.diagnostics.is_empty(), "{:?}", checked.diagnostics);
    let plan = checked.plan(None, &[]).expect("plans");
    let [range, enumerate, known, branch] = &plan.steps[..] else { panic!("{:#?}", plan.steps) };
    // The bounds stay expressions over parameters: the plan is as long as the protocol.
    let StepKind::ForRange { var, start, end, inclusive: true, body } = &range.kind else { panic!("{:?}", range.kind) };
    assert_eq!(var, "i");
    assert_eq!(start, &Expr::Const { value: PlanValue::Count { value: 1 } });
    assert_eq!(end, &Expr::Param { name: "n".into() });
    assert_eq!(body.len(), 1);
    assert!(matches!(&body[0].kind, StepKind::Log { args } if args == &[Expr::Var { name: "i".into() }]), "{:?}", body[0].kind);
    let StepKind::ForEach { var, index: Some(index), .. } = &enumerate.kind else { panic!("{:?}", enumerate.kind) };
    assert_eq!((var.as_str(), index.as_str()), ("d", "k"));
    assert!(matches!(&known.kind, StepKind::ForRange { inclusive: false, .. }), "{:?}", known.kind);
    let StepKind::If { branches, .. } = &branch.kind else { panic!("{:?}", branch.kind) };
    let abort = &branches[0].body[0];
    assert_eq!(abort.kind, StepKind::Abort { message: Expr::Const { value: PlanValue::Text { value: "not ok".into() } } });
    // An abort runs alone: nothing beside it, nothing after it starts before it ends.
    assert!(abort.barrier);
    let json = serde_json::to_string(&plan).expect("serializes");
    for part in [r#""step":"for_range""#, r#""index":"k""#, r#""step":"abort""#, r#""inclusive":true"#] {
        assert!(json.contains(part), "{part} in {json}");
    }
    assert_eq!(Plan::from_json(&json).expect("reads back"), plan);
}

#[test]
fn enumerate_outside_a_pair_says_how_it_is_written() {
    let checked = labflow_check::check("t.lab", &with(CELL, "protocol p() { for x in enumerate([1]) { } }"), None, &NoFiles);
    let d = checked.diagnostics.iter().find(|d| d.code == "E0101").expect("an unknown function");
    assert!(d.hint.as_deref().is_some_and(|h| h.contains("for (i, x) in enumerate(LIST)")), "{d:?}");
}
