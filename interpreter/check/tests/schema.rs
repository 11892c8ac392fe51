//! Every field the schema accepts is read by some stage: a lab that sets it resolves to another
//! `model::Lab` than the same lab without it (or with another value, for a required field).
//!
//! The test walks `schema.rs` itself (every lab kind, every model kind, every nested block), so
//! a field added to the schema fails here until it has a case in `CASES` — and then fails again
//! if nothing carries it into the resolved lab. A field that no stage reads would be accepted
//! silently: a lab user would believe the run honours it.

use labflow_check::loader::FileSystem;
use labflow_check::schema::{self, FieldSpec};
use labflow_check::types::{Kind, ModelKind};
use std::path::Path;

struct NoFiles;

impl FileSystem for NoFiles {
    fn read(&self, path: &Path) -> std::io::Result<String> {
        Err(std::io::Error::new(std::io::ErrorKind::NotFound, format!("{} is not here", path.display())))
    }
}

/// How a declaration of each kind is written in the test cell: `{}` is where the fields go.
/// Model kinds are declared at the top and used by one lab declaration, so that their fields can
/// reach the lab; nested blocks sit in an arm's `tool` or `gripper`.
fn template(kind: &str) -> (&'static str, &'static str) {
    // (declaration outside the lab, declaration inside it)
    match kind {
        "arm" => ("", "arm x: ur5e { {} }"),
        "base" => ("", "base x: mir250 { {} }"),
        "camera" => ("", "camera x { {} }"),
        "station" => ("", "station x { {} }"),
        "storage" => ("", "storage x { {} }"),
        "zone" => ("", "zone x { {} }"),
        "markers" => ("", "markers x { 7: pose() in world, {} }"),
        "scanner" => ("", "scanner x { {} }"),
        "button" => ("", "button x { {} }"),
        "scripts" => ("", "scripts x { {} }"),
        "labware" => ("labware x { {} }", ""),
        "arm_model" => ("arm_model x { {} }", "arm ax: x { mount: pose(y: 500 mm) in world }"),
        "base_model" => ("base_model x { {} }", "base bx: x { arms: [t] }"),
        "instrument" => ("instrument x { {} }", "station sx: x { }"),
        "probe" => ("", "arm x: ur5e { mount: pose(y: 500 mm) in world, tool: probe { {} } }"),
        "fingers" => ("", "arm x: ur5e { mount: pose(y: 500 mm) in world, gripper: fingers { {} } }"),
        "vacuum" => ("", "arm x: ur5e { mount: pose(y: 500 mm) in world, gripper: vacuum { {} } }"),
        other => panic!("no template for the kind `{other}`: add one to this test"),
    }
}

/// The cell around the declaration under test: what its fields may name.
fn program(outside: &str, inside: &str) -> String {
    format!(
        r#"use std::arms::ur5e
use std::bases::mir250
use std::labware::microplate_96
{outside}
lab cell {{
  arm t: ur5e {{ mount: pose() in world }}
  arm u: ur5e {{ mount: pose(x: 1 m) in world }}
  camera c1 {{ on: t.tool }}
  camera c2 {{ on: u.tool }}
  camera c3 {{ }}
  markers m1 {{ dict: "4x4_50", size: 70 mm, 1: pose() in world }}
  markers m2 {{ dict: "4x4_50", size: 70 mm, 2: pose(x: 1 m) in world }}
  {inside}
}}
"#
    )
}

/// One field's case: `(kind, field, first, second)`. The lab with `first` (or without the field,
/// when `first` is `None`) must resolve differently from the lab with `second`. A required field
/// is always given, so it compares two values; an optional one is compared with its absence, so
/// `second` must differ from the field's default.
type Case = (&'static str, &'static str, Option<&'static str>, &'static str);

/// Fields each declaration of a kind is written with, in every case but the field's own: the
/// kind's required fields, and an arm's mount (without it, its gripper could not be placed).
const WRITTEN: &[(&str, &str, &str)] = &[
    ("arm", "mount", "pose(y: 500 mm) in world"),
    ("base", "arms", "[t]"),
    ("storage", "at", "pose(x: 300 mm) in world"),
    ("zone", "camera", "c1"),
    ("zone", "observe", "pose(x: 300 mm) in t.base"),
    ("zone", "pick_z", "10 mm"),
    ("markers", "dict", "\"4x4_50\""),
    ("markers", "size", "70 mm"),
    ("scanner", "camera", "c3"),
    ("scanner", "markers", "m1"),
    ("arm_model", "reach", "800 mm"),
    ("probe", "tip", "10 mm"),
    ("fingers", "open", "100 mm"),
    ("vacuum", "output", "1"),
];

const CASES: &[Case] = &[
    ("arm", "mount", None, "pose(y: 600 mm) in world"),
    ("arm", "tool", None, "probe { tip: 10 mm }"),
    ("arm", "gripper", None, "fingers { open: 130 mm }"),
    ("arm", "camera", None, "c3"),
    ("arm", "reach", None, "700 mm"),
    ("arm", "min_reach", None, "100 mm"),
    ("arm", "max_speed", None, "100 mm/s"),
    ("arm", "max_force", None, "10 N"),
    ("arm", "payload", None, "2 kg"),
    ("arm", "home", None, "pose(z: 300 mm) in world"),
    ("arm", "driver", None, "\"simulated\""),
    ("arm", "address", None, "\"192.168.0.10\""),
    ("base", "arms", Some("[t]"), "[t, u]"),
    ("base", "max_speed", None, "1 m/s"),
    ("base", "driver", None, "\"simulated\""),
    ("base", "address", None, "\"192.168.0.20\""),
    ("camera", "on", None, "world"),
    ("camera", "mount", None, "pose(z: 2 m) in world"),
    ("camera", "intrinsics", None, "\"wrist.toml\""),
    ("camera", "resolution", None, "(1920, 1080)"),
    ("camera", "driver", None, "\"simulated\""),
    ("camera", "device", None, "\"/dev/video0\""),
    ("station", "dock", None, "\"d1\""),
    ("station", "vl_marker", None, "4"),
    ("station", "at", None, "pose(x: 400 mm) in world"),
    ("station", "marker", None, "aruco(id: 5, size: 30 mm, dict: \"4x4_50\")"),
    ("station", "handover", None, "pose(z: 20 mm) in inst"),
    ("station", "tolerance", None, "1 mm"),
    ("station", "driver", None, "\"simulated\""),
    ("station", "address", None, "\"192.168.0.30\""),
    ("storage", "at", Some("pose(x: 300 mm) in world"), "pose(x: 400 mm) in world"),
    ("storage", "holds", None, "5 of microplate_96"),
    ("zone", "camera", Some("c1"), "c2"),
    ("zone", "observe", Some("pose(x: 300 mm) in t.base"), "pose(x: 350 mm) in t.base"),
    ("zone", "pick_z", Some("10 mm"), "20 mm"),
    ("zone", "frame", None, "world"),
    ("zone", "homography", None, "\"table.toml\""),
    ("zone", "grid", None, "30 px"),
    ("markers", "family", None, "\"apriltag\""),
    ("markers", "dict", Some("\"4x4_50\""), "\"5x5_100\""),
    ("markers", "size", Some("70 mm"), "60 mm"),
    ("scanner", "camera", Some("c3"), "c1"),
    ("scanner", "markers", Some("m1"), "m2"),
    ("scanner", "tip", None, "pose(z: 100 mm) in c3"),
    ("scanner", "button", None, "2"),
    ("scanner", "fuse", None, "\"all\""),
    ("button", "input", None, "3"),
    ("scripts", "operations", None, "5000"),
    ("scripts", "call_depth", None, "8"),
    ("scripts", "string_size", None, "100"),
    ("scripts", "array_size", None, "100"),
    ("scripts", "map_size", None, "100"),
    ("scripts", "time", None, "2 s"),
    ("scripts", "memory_mb", None, "32"),
    ("labware", "footprint", None, "(127.76, 85.48) mm"),
    ("labware", "height", None, "14 mm"),
    ("labware", "wells", None, "96"),
    ("labware", "rows", None, "8"),
    ("labware", "columns", None, "12"),
    ("labware", "well_pitch", None, "9 mm"),
    ("labware", "a1_offset", None, "(14.38, 11.24) mm"),
    ("arm_model", "vendor", None, "\"Universal Robots\""),
    ("arm_model", "dof", None, "4"),
    ("arm_model", "reach", Some("800 mm"), "900 mm"),
    ("arm_model", "min_reach", None, "100 mm"),
    ("arm_model", "payload", None, "3 kg"),
    ("arm_model", "max_tcp_speed", None, "500 mm/s"),
    ("arm_model", "repeatability", None, "0.03 mm"),
    ("arm_model", "kinematics", None, "\"dobot-mg400\""),
    ("arm_model", "max_joint_speed", None, "300 deg/s"),
    ("arm_model", "joint_ramp", None, "0.2 s"),
    ("base_model", "vendor", None, "\"Mobile Industrial Robots\""),
    ("base_model", "max_speed", None, "2 m/s"),
    ("base_model", "payload", None, "250 kg"),
    ("base_model", "waypoint_accuracy", None, "50 mm"),
    ("base_model", "docking_accuracy", None, "10 mm"),
    ("instrument", "vendor", None, "\"Hamilton\""),
    ("instrument", "tolerance", None, "2 mm"),
    ("probe", "tip", Some("10 mm"), "12 mm"),
    ("probe", "stem", None, "30 mm"),
    ("probe", "noise", None, "0.2 mm"),
    ("fingers", "open", Some("100 mm"), "120 mm"),
    ("fingers", "force", None, "20 N"),
    ("vacuum", "output", Some("1"), "2"),
];

/// Every kind the schema has, with its fields.
fn kinds() -> Vec<(&'static str, &'static [FieldSpec])> {
    let mut kinds: Vec<(&'static str, &'static [FieldSpec])> = Vec::new();
    for kind in Kind::ALL {
        let spec = schema::lab_kind(kind);
        kinds.push((spec.keyword, spec.fields));
    }
    for kind in ModelKind::ALL {
        let spec = schema::model_kind(kind);
        kinds.push((spec.keyword, spec.fields));
    }
    for nested in ["probe", "fingers", "vacuum"] {
        kinds.push((nested, schema::struct_fields(nested).expect("the schema has this nested block")));
    }
    kinds
}

/// The declaration's fields: those of `WRITTEN`, with `field` set to `value` (or left out).
fn fields(kind: &str, field: &str, value: Option<&str>) -> String {
    let mut written: Vec<String> =
        WRITTEN.iter().filter(|(k, f, _)| *k == kind && *f != field).map(|(_, f, v)| format!("{f}: {v}")).collect();
    if let Some(value) = value {
        written.push(format!("{field}: {value}"));
    }
    written.join(", ")
}

/// The resolved lab of the test cell with one declaration, as JSON; every diagnostic is a
/// failure of the case (the values must be valid, or the comparison proves nothing).
fn resolved(kind: &str, field: &str, value: Option<&str>) -> Result<serde_json::Value, String> {
    let (outside, inside) = template(kind);
    let body = fields(kind, field, value);
    let source = program(&outside.replace("{}", &body), &inside.replace("{}", &body));
    let checked = labflow_check::check("schema.lab", &source, None, &NoFiles);
    if checked.errors() > 0 {
        let messages: Vec<String> = checked.diagnostics.iter().map(|d| format!("{}: {}", d.code, d.message)).collect();
        return Err(format!("`{kind}.{field}` = {value:?} does not check:\n{source}\n{messages:#?}"));
    }
    serde_json::to_value(&checked.lab).map_err(|e| e.to_string())
}

#[test]
fn every_schema_field_reaches_the_resolved_lab() {
    let mut failures = Vec::new();
    let mut tested = 0;
    for (kind, specs) in kinds() {
        for spec in specs {
            let Some(&(_, _, first, second)) = CASES.iter().find(|(k, f, _, _)| *k == kind && *f == spec.name) else {
                failures.push(format!(
                    "`{kind}.{}` has no case in CASES: add one, and carry the field into the resolved lab (or refuse it)",
                    spec.name
                ));
                continue;
            };
            // A required field cannot be left out; its case compares two values.
            assert_eq!(
                spec.required,
                first.is_some(),
                "`{kind}.{}`: a required field compares two values, an optional one its absence",
                spec.name
            );
            match (resolved(kind, spec.name, first), resolved(kind, spec.name, Some(second))) {
                (Ok(a), Ok(b)) if a == b => failures.push(format!(
                    "`{kind}.{}` is accepted but no stage reads it: the lab resolves the same with {first:?} and with {second:?}",
                    spec.name
                )),
                (Ok(_), Ok(_)) => tested += 1,
                (Err(e), _) | (_, Err(e)) => failures.push(e),
            }
        }
    }
    // No case for a field the schema no longer has.
    for (kind, field, _, _) in CASES {
        let known = kinds().iter().any(|(k, specs)| k == kind && specs.iter().any(|s| s.name == *field));
        if !known {
            failures.push(format!("CASES has `{kind}.{field}`, which the schema does not"));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    assert_eq!(tested, CASES.len());
}

/// The walk is only as good as its comparison: two labs that differ in nothing the builder
/// reads (here, a comment) must compare equal, or every field would pass; one changed value must
/// not.
#[test]
fn the_comparison_sees_no_difference_where_there_is_none() {
    let a = program("", "arm x: ur5e { mount: pose(y: 500 mm) in world }");
    let b = program("", "arm x: ur5e { mount: pose(y: 500 mm) in world } // a comment reads nothing");
    let lab =
        |source: &str| serde_json::to_value(&labflow_check::check("schema.lab", source, None, &NoFiles).lab).expect("a lab serializes");
    assert_eq!(lab(&a), lab(&b));
    let c = program("", "arm x: ur5e { mount: pose(y: 600 mm) in world }");
    assert_ne!(lab(&a), lab(&c));
}

fn codes(source: &str) -> Vec<&'static str> {
    labflow_check::check("schema.lab", source, None, &NoFiles).diagnostics.iter().map(|d| d.code).collect()
}

#[test]
fn drivers_and_addresses_are_checked() {
    // `simulated` is the one driver labflow has; it drives every kind of device.
    assert_eq!(
        codes(&program("", r#"arm x: ur5e { mount: pose(y: 500 mm) in world, driver: "simulated", address: "10.0.0.1" }"#)),
        Vec::<&str>::new()
    );
    assert_eq!(codes(&program("", r#"camera x { driver: "simulated", device: "/dev/video0" }"#)), Vec::<&str>::new());
    // A driver labflow does not have would only fail when the run starts: refused now.
    assert_eq!(codes(&program("", r#"station x { driver: "ur_rtde" }"#)), ["E0113"]);
    // An empty address names no device.
    assert_eq!(codes(&program("", r#"arm x: ur5e { mount: pose(y: 500 mm) in world, address: " " }"#)), ["E0205"]);
    let checked = labflow_check::check(
        "schema.lab",
        &program("", r#"arm x: ur5e { mount: pose(y: 500 mm) in world, driver: "simulated", address: "10.0.0.1" }"#),
        None,
        &NoFiles,
    );
    let arm = checked.lab.arm("x").expect("the arm resolves");
    assert_eq!(arm.connection.driver.as_deref(), Some("simulated"));
    assert_eq!(arm.connection.address.as_deref(), Some("10.0.0.1"));
    // The UR5e's data sheet: ±0.03 mm repeatability (stdlib/arms.lab).
    assert_eq!(arm.repeatability.map(|r| r.get()), Some(0.03));
    assert_eq!(arm.vendor.as_deref(), Some("Universal Robots"));
}

#[test]
fn labware_grids_must_add_up() {
    // The standard 96-well plate (ANSI/SLAS 4-2004): 8 × 12 wells 9 mm apart, A1 at 14.38 mm from
    // the left and 11.24 mm from the top; its last column is at 14.38 + 11 × 9 = 113.38 mm and
    // its last row at 11.24 + 7 × 9 = 74.24 mm, inside 127.76 × 85.48 mm.
    let checked = labflow_check::check(
        "schema.lab",
        &program("", "storage s { at: pose(x: 300 mm) in world, holds: 1 of microplate_96 }"),
        None,
        &NoFiles,
    );
    assert_eq!(checked.errors(), 0);
    let plate = checked.lab.labware("microplate_96").expect("the stdlib plate resolves");
    assert_eq!((plate.wells, plate.rows, plate.columns), (Some(96), Some(8), Some(12)));
    assert_eq!(plate.well_pitch.map(|p| p.get()), Some(9.0));
    assert_eq!(plate.a1_offset.map(|(x, y)| (x.get(), y.get())), Some((14.38, 11.24)));
    // 95 wells cannot be 8 rows of 12.
    assert_eq!(codes(&program("labware x { wells: 95, rows: 8, columns: 12 }", "")), ["E0114"]);
    // 24 columns 4.5 mm apart from 14.38 mm end at 14.38 + 23 × 4.5 = 117.88 mm: on a 127.76 mm
    // plate, but not on a 110 mm one.
    let grid = "rows: 16, columns: 24, well_pitch: 4.5 mm, a1_offset: (14.38, 11.24) mm";
    assert_eq!(codes(&program(&format!("labware x {{ footprint: (127.76, 85.48) mm, {grid} }}"), "")), Vec::<&str>::new());
    assert_eq!(codes(&program(&format!("labware x {{ footprint: (110, 85.48) mm, {grid} }}"), "")), ["E0114"]);
    // Rows run along the width: 16 rows from 11.24 mm end at 11.24 + 15 × 4.5 = 78.74 mm, off a
    // 75 mm wide plate.
    assert_eq!(codes(&program(&format!("labware x {{ footprint: (127.76, 75) mm, {grid} }}"), "")), ["E0114"]);
    // A pitch of zero puts every well on one spot.
    assert_eq!(codes(&program("labware x { well_pitch: 0 mm }", "")), ["E0205"]);
}
