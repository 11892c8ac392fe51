//! The declaration kinds and their fields: what each field means and which type it takes.
//!
//! The lab checker validates declarations against these tables, and editors use them for
//! completion and hover, so the documentation lives here once.

use crate::types::{Kind, ModelKind};
use crate::units::Dim;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FieldTy {
    Quantity(Dim),
    Count,
    Text,
    /// A pose with a frame.
    Pose,
    /// Two quantities of one dimension, `(127.76, 85.48) mm`.
    Pair(Dim),
    /// Two whole numbers, `(1920, 1080)`.
    Resolution,
    /// One or more points `(x, y, z) mm`.
    Points,
    /// A length, optionally followed by an angle: `1.5 mm, 0.5 deg`.
    Tolerance,
    /// What a nest forgives, a length and optionally an angle: `4 mm, 2 deg`.
    Capture,
    /// The name of a lab declaration of this kind.
    Ref(Kind),
    /// A list of such names, `[r1, r2]`.
    RefList(Kind),
    /// A frame such as `r1.tool` or `world`.
    Frame,
    /// `aruco(id: 11, size: 30 mm, dict: "4x4_50")` or `apriltag(...)`.
    Marker,
    /// `probe { tip: 10 mm, stem: 30 mm }`.
    Tool,
    /// `fingers { open: 130 mm }` or `vacuum { output: 1 }`.
    Gripper,
    /// `5 of microplate_96`.
    CountOf,
}

impl FieldTy {
    /// The type in a word or two, for the reference's tables: `length`, `pose`, `arm names`.
    pub fn name(self) -> String {
        match self {
            FieldTy::Quantity(dim) => dim.name(),
            FieldTy::Count => "count".to_string(),
            FieldTy::Text => "text".to_string(),
            FieldTy::Pose => "pose".to_string(),
            FieldTy::Pair(dim) => format!("two {}s", dim.name()),
            FieldTy::Resolution => "resolution".to_string(),
            FieldTy::Points => "points".to_string(),
            FieldTy::Tolerance => "tolerance".to_string(),
            FieldTy::Capture => "capture".to_string(),
            FieldTy::Ref(kind) => format!("{} name", kind.keyword()),
            FieldTy::RefList(kind) => format!("list of {} names", kind.keyword()),
            FieldTy::Frame => "frame".to_string(),
            FieldTy::Marker => "marker".to_string(),
            FieldTy::Tool => "tool".to_string(),
            FieldTy::Gripper => "gripper".to_string(),
            FieldTy::CountOf => "count of labware".to_string(),
        }
    }

    pub fn describe(self) -> String {
        match self {
            FieldTy::Quantity(dim) => format!("a {} such as `{}`", dim.name(), example_of(dim)),
            FieldTy::Count => "a whole number".to_string(),
            FieldTy::Text => "a text in quotes".to_string(),
            FieldTy::Pose => "a pose such as `pose(x: 100 mm, yaw: 90 deg) in world`".to_string(),
            FieldTy::Pair(dim) => format!("two {}s such as `(10, 20) {}`", dim.name(), dim.canonical_unit()),
            FieldTy::Resolution => "two whole numbers such as `(1920, 1080)`".to_string(),
            FieldTy::Points => "points such as `(10, 10, 0) mm, (50, 10, 0) mm`".to_string(),
            FieldTy::Tolerance => "a length and optionally an angle, such as `1.5 mm, 0.5 deg`".to_string(),
            FieldTy::Capture => "a length and optionally an angle, such as `4 mm, 2 deg`".to_string(),
            FieldTy::Ref(kind) => format!("the name of a {}", kind.keyword()),
            FieldTy::RefList(kind) => format!("a list of {} names such as `[a, b]`", kind.keyword()),
            FieldTy::Frame => "a frame such as `r1.tool` or `world`".to_string(),
            FieldTy::Marker => "a marker such as `aruco(id: 11, size: 30 mm, dict: \"4x4_50\")`".to_string(),
            FieldTy::Tool => "a tool such as `probe { tip: 10 mm, stem: 30 mm }`".to_string(),
            FieldTy::Gripper => "a gripper such as `fingers { open: 130 mm }` or `vacuum { output: 1 }`".to_string(),
            FieldTy::CountOf => "a count of labware such as `5 of microplate_96`".to_string(),
        }
    }
}

fn example_of(dim: Dim) -> &'static str {
    match dim {
        d if d == Dim::LENGTH => "10 mm",
        d if d == Dim::ANGLE => "90 deg",
        d if d == Dim::DURATION => "20 s",
        d if d == Dim::SPEED => "250 mm/s",
        d if d == Dim::FORCE => "5 N",
        d if d == Dim::MASS => "5 kg",
        d if d == Dim::PIXELS => "20 px",
        _ => "1",
    }
}

#[derive(Debug)]
pub struct FieldSpec {
    pub name: &'static str,
    pub ty: FieldTy,
    pub required: bool,
    pub doc: &'static str,
    /// A value as written after `name:`, in the reference's example lab
    /// ([`crate::reference::EXAMPLE_LAB`]): `interpreter/check/tests/reference.rs` checks each
    /// one in a declaration of its kind, so a wrong example fails there.
    pub example: &'static str,
    /// What the field is when it is left out, in words or as written (`20 N`); `None` when
    /// leaving it out means the device has no such thing (a camera with no `intrinsics`).
    pub default: Option<&'static str>,
}

const fn field(name: &'static str, ty: FieldTy, doc: &'static str) -> FieldSpec {
    FieldSpec { name, ty, required: false, doc, example: "", default: None }
}

const fn required(name: &'static str, ty: FieldTy, doc: &'static str) -> FieldSpec {
    FieldSpec { name, ty, required: true, doc, example: "", default: None }
}

impl FieldSpec {
    const fn example(self, example: &'static str) -> FieldSpec {
        FieldSpec { example, ..self }
    }

    const fn defaults_to(self, default: &'static str) -> FieldSpec {
        FieldSpec { default: Some(default), ..self }
    }
}

/// Keys other than field names that a block accepts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EntryKeys {
    /// Only the named fields.
    FieldsOnly,
    /// Also `"LABEL": pose` entries (bins).
    TextToPose,
    /// Also `ID: pose` entries (marker maps).
    IdToPose,
}

#[derive(Debug)]
pub struct KindSpec {
    pub keyword: &'static str,
    pub doc: &'static str,
    pub fields: &'static [FieldSpec],
    /// The model kind `NAME: MODEL` refers to, if the kind takes one.
    pub model: Option<ModelKind>,
    pub actions: bool,
    /// Named sub-blocks, such as a station's `touch in marker { ... }`.
    pub sub_blocks: &'static [&'static str],
    pub entries: EntryKeys,
    /// A whole declaration of the kind, which checks in the reference's example lab (for a
    /// model kind, at the top of the file; `interpreter/check/tests/reference.rs`).
    pub example: &'static str,
}

/// The `driver` field of every device kind.
const DRIVER_DOC: &str = "The driver a run reaches the device through: a name labflow knows, such as `simulated` \
                          (`labflow explain E0113` lists them).";

const LENGTH: FieldTy = FieldTy::Quantity(Dim::LENGTH);
const SPEED: FieldTy = FieldTy::Quantity(Dim::SPEED);
const MASS: FieldTy = FieldTy::Quantity(Dim::MASS);
const FORCE: FieldTy = FieldTy::Quantity(Dim::FORCE);
const ANGULAR_SPEED: FieldTy = FieldTy::Quantity(Dim::ANGULAR_SPEED);
const DURATION: FieldTy = FieldTy::Quantity(Dim::DURATION);

pub const LABWARE: KindSpec = KindSpec {
    keyword: "labware",
    doc: "A kind of labware, such as a microplate: its footprint, height and wells.",
    fields: &[
        field("footprint", FieldTy::Pair(Dim::LENGTH), "Length × width of the footprint.").example("(127.76, 85.48) mm"),
        field("height", LENGTH, "Height, from the bottom of the skirt to the top.").example("14.35 mm"),
        field("wells", FieldTy::Count, "Number of wells.").example("96"),
        field("rows", FieldTy::Count, "Rows of wells.").example("8"),
        field("columns", FieldTy::Count, "Columns of wells.").example("12"),
        field("well_pitch", LENGTH, "Distance between well centres.").example("9 mm"),
        field("a1_offset", FieldTy::Pair(Dim::LENGTH), "Centre of well A1 from the left and top edges.").example("(14.38, 11.24) mm"),
    ],
    model: None,
    actions: false,
    sub_blocks: &[],
    entries: EntryKeys::FieldsOnly,
    example: r#"labware deep_plate {
  footprint: (127.76, 85.48) mm
  height: 41.2 mm
  wells: 96
  rows: 8
  columns: 12
  well_pitch: 9 mm
  a1_offset: (14.38, 11.24) mm
}"#,
};

pub const ARM_MODEL: KindSpec = KindSpec {
    keyword: "arm_model",
    doc: "A robot arm model: its work envelope and limits.",
    fields: &[
        field("vendor", FieldTy::Text, "Who makes it.").example("\"Universal Robots\""),
        field("dof", FieldTy::Count, "Number of axes.").example("6"),
        required("reach", LENGTH, "Maximum distance from the base origin to the tool flange.").example("850 mm"),
        field("min_reach", LENGTH, "Minimum distance from the base origin the tool can reach.").example("150 mm").defaults_to("0 mm"),
        field("payload", MASS, "Rated payload.").example("5 kg"),
        field("max_tcp_speed", SPEED, "Maximum tool-centre speed.").example("1 m/s"),
        field("repeatability", LENGTH, "Pose repeatability.").example("0.03 mm"),
        field(
            "kinematics",
            FieldTy::Text,
            "The joint geometry labflow models for it (\"dobot-mg400\"): with `max_joint_speed` and `joint_ramp` a dry-run times moves joint by joint.",
        ).example("\"dobot-mg400\""),
        field("max_joint_speed", ANGULAR_SPEED, "The joints' top speed (a dry-run times moves by joints with `kinematics` and `joint_ramp`).").example("300 deg/s"),
        field("joint_ramp", DURATION, "The time a joint takes from rest to its top speed (with `kinematics` and `max_joint_speed`).").example("0.2 s"),
    ],
    model: None,
    actions: false,
    sub_blocks: &[],
    entries: EntryKeys::FieldsOnly,
    example: r#"arm_model my_arm {
  vendor: "Universal Robots"
  dof: 6
  reach: 850 mm
  payload: 5 kg
  max_tcp_speed: 1 m/s
  repeatability: 0.03 mm
}"#,
};

pub const BASE_MODEL: KindSpec = KindSpec {
    keyword: "base_model",
    doc: "A mobile base model.",
    fields: &[
        field("vendor", FieldTy::Text, "Who makes it.").example("\"Mobile Industrial Robots\""),
        field("max_speed", SPEED, "Top driving speed.").example("2 m/s"),
        field("payload", MASS, "Rated payload.").example("250 kg"),
        field("waypoint_accuracy", LENGTH, "Typical position error on arrival at a waypoint.").example("50 mm"),
        field("docking_accuracy", LENGTH, "Typical position error after docking on a marker.").example("10 mm"),
    ],
    model: None,
    actions: false,
    sub_blocks: &[],
    entries: EntryKeys::FieldsOnly,
    example: r#"base_model my_base {
  vendor: "Mobile Industrial Robots"
  max_speed: 2 m/s
  payload: 250 kg
  waypoint_accuracy: 50 mm
  docking_accuracy: 10 mm
}"#,
};

pub const INSTRUMENT: KindSpec = KindSpec {
    keyword: "instrument",
    doc: "An instrument model: its actions, handover tolerance and nest capture, shared by the stations declared from it.",
    fields: &[
        field("vendor", FieldTy::Text, "Who makes it.").example("\"Acme Instruments\""),
        field("tolerance", FieldTy::Tolerance, "How far a placed plate may be from the handover pose.").example("1.5 mm, 0.5 deg").defaults_to("1.5 mm"),
        field(
            "capture",
            FieldTy::Capture,
            "What the nest forgives: how far off (and turned) a plate let go at the handover may be and still seat, guided by the nest's lead-in.",
        ).example("3 mm, 2 deg").defaults_to("3 mm, 2 deg"),
    ],
    model: None,
    actions: true,
    sub_blocks: &[],
    entries: EntryKeys::FieldsOnly,
    example: r#"instrument incubator {
  vendor: "Acme Instruments"
  tolerance: 1.5 mm, 0.5 deg
  capture: 3 mm, 2 deg
  action receive takes 20 s
  action run takes 30 min
  action give takes 20 s
}"#,
};

pub const BASE: KindSpec = KindSpec {
    keyword: "base",
    doc: "A mobile base that carries arms from station to station. The arms it carries share the `world` frame, which moves with it.",
    fields: &[
        required("arms", FieldTy::RefList(Kind::Arm), "The arms mounted on the base.").example("[r1, r2]"),
        field("max_speed", SPEED, "Driving speed limit.").example("1 m/s").defaults_to("the model's `max_speed`"),
        field("driver", FieldTy::Text, DRIVER_DOC).example("\"simulated\""),
        field("address", FieldTy::Text, "Network address of the base's controller.").example("\"10.0.0.20\""),
    ],
    model: Some(ModelKind::BaseModel),
    actions: false,
    sub_blocks: &[],
    entries: EntryKeys::FieldsOnly,
    example: r#"base simo: mir250 {
  arms: [r1, r2]
}"#,
};

pub const ARM: KindSpec = KindSpec {
    keyword: "arm",
    doc: "A robot arm. `arm r1: ur5e { ... }` takes its envelope and limits from the model.",
    fields: &[
        field("mount", FieldTy::Pose, "Where the arm's base stands, e.g. `pose(y: 250 mm) in world`.").example("pose(y: 250 mm) in world"),
        field("tool", FieldTy::Tool, "A fixed tool on the flange, such as a touch probe.").example("probe { tip: 10 mm, stem: 30 mm }"),
        field("gripper", FieldTy::Gripper, "The gripper on the flange.").example("fingers { open: 130 mm, force: 40 N }"),
        field("camera", FieldTy::Ref(Kind::Camera), "A camera carried on the arm's tool.").example("wrist"),
        field("reach", LENGTH, "Work envelope radius (overrides the model).").example("850 mm").defaults_to("the model's `reach`"),
        field("min_reach", LENGTH, "Inner radius of the work envelope (overrides the model).")
            .example("100 mm")
            .defaults_to("the model's `min_reach`, else 0 mm"),
        field("max_speed", SPEED, "Tool-centre speed limit for this cell.")
            .example("250 mm/s")
            .defaults_to("the model's `max_tcp_speed`, else 250 mm/s"),
        field("max_force", FORCE, "Contact force limit for this cell.").example("20 N").defaults_to("20 N"),
        field("payload", MASS, "Payload limit (overrides the model).").example("5 kg").defaults_to("the model's `payload`"),
        field("home", FieldTy::Pose, "A safe pose to return to.").example("pose(x: 300 mm, z: 400 mm, roll: 180 deg) in world"),
        field("driver", FieldTy::Text, DRIVER_DOC).example("\"simulated\""),
        field("address", FieldTy::Text, "Network address of the arm's controller.").example("\"10.0.0.11\""),
    ],
    model: Some(ModelKind::ArmModel),
    actions: false,
    sub_blocks: &[],
    entries: EntryKeys::FieldsOnly,
    example: r#"arm r1: gofa_crb15000 {
  mount: pose(y: 250 mm) in world
  tool: probe { tip: 10 mm, stem: 30 mm }
  camera: wrist
  home: pose(x: 300 mm, z: 400 mm, roll: 180 deg) in world
  max_speed: 250 mm/s
  max_force: 20 N
}"#,
};

pub const CAMERA: KindSpec = KindSpec {
    keyword: "camera",
    doc: "A camera. Fixed to a frame with `on:`; hand-held when it has none.",
    fields: &[
        field("on", FieldTy::Frame, "The frame the camera is fixed to, e.g. `r1.tool`.").example("r1.tool"),
        field("mount", FieldTy::Pose, "The camera's pose in the frame it is on (the hand-eye transform).")
            .example("pose(z: 40 mm, roll: 180 deg) in r1.tool")
            .defaults_to("the origin of its frame"),
        field("intrinsics", FieldTy::Text, "Calibration file with the intrinsics and distortion.").example("\"calib/wrist.toml\""),
        field("resolution", FieldTy::Resolution, "Image size in pixels, `(width, height)`.").example("(1920, 1080)"),
        field("driver", FieldTy::Text, DRIVER_DOC).example("\"simulated\""),
        field("device", FieldTy::Text, "Device path or address.").example("\"/dev/video0\""),
    ],
    model: None,
    actions: false,
    sub_blocks: &[],
    entries: EntryKeys::FieldsOnly,
    example: r#"camera wrist {
  mount: pose(z: 40 mm, roll: 180 deg) in r1.tool
  intrinsics: "calib/wrist.toml"
  resolution: (1920, 1080)
}"#,
};

pub const STATION: KindSpec = KindSpec {
    keyword: "station",
    doc: "An instrument the robot serves: where it docks, how it is localized, where the plate goes, and its actions.",
    fields: &[
        field("dock", FieldTy::Text, "The base's waypoint for this station.").example("\"sealer\""),
        field("vl_marker", FieldTy::Count, "The docking marker's number, for `localize ... using vl`.").example("2"),
        field("at", FieldTy::Pose, "Nominal pose of the instrument frame in `world` when docked.").example("pose(x: 620 mm, y: 80 mm, z: 60 mm) in world"),
        field("marker", FieldTy::Marker, "The fiducial marker on the instrument, for `using cv`.").example("aruco(id: 12, size: 30 mm, dict: \"4x4_50\")"),
        field("handover", FieldTy::Pose, "Where the plate is placed and picked, in the instrument frame (`in inst`).").example("pose(x: -110 mm, y: -120 mm, z: 20 mm, roll: 180 deg) in inst"),
        field("tolerance", FieldTy::Tolerance, "How far a placed plate may be from the handover pose.").example("1.5 mm, 0.5 deg").defaults_to("the model's `tolerance`, else 1.5 mm"),
        field(
            "capture",
            FieldTy::Capture,
            "What the nest forgives: how far off (and turned) a plate let go at the handover may be and still seat, guided by the nest's lead-in.",
        ).example("3 mm, 2 deg").defaults_to("the model's `capture`, else 3 mm, 2 deg"),
        field("driver", FieldTy::Text, DRIVER_DOC).example("\"simulated\""),
        field("address", FieldTy::Text, "Network address of the instrument.").example("\"10.0.0.30\""),
    ],
    model: Some(ModelKind::Instrument),
    actions: true,
    sub_blocks: &["touch"],
    entries: EntryKeys::FieldsOnly,
    example: r#"station sealer: plate_sealer {
  dock: "sealer"
  vl_marker: 2
  at: pose(x: 620 mm, y: 80 mm, z: 60 mm) in world
  marker: aruco(id: 12, size: 30 mm, dict: "4x4_50")
  touch in marker {
    top: (10, 10, 0) mm, (100, 10, 0) mm, (55, 70, 0) mm
    front: (10, -5, -25) mm, (100, -5, -25) mm
    side: (115, 35, -25) mm
  }
  handover: pose(x: -110 mm, y: -120 mm, z: 20 mm, roll: 180 deg) in inst
  tolerance: 1.5 mm, 0.5 deg
  action run takes 45 s
}"#,
};

pub const STORAGE: KindSpec = KindSpec {
    keyword: "storage",
    doc: "A place that holds labware, such as a plate rack or hotel.",
    fields: &[
        required("at", FieldTy::Pose, "Where an arm picks and places there.").example("pose(x: 300 mm, y: -450 mm, z: 150 mm) in world"),
        field("holds", FieldTy::CountOf, "What it holds at the start, e.g. `5 of microplate_96`.")
            .example("5 of microplate_96")
            .defaults_to("nothing"),
    ],
    model: None,
    actions: false,
    sub_blocks: &[],
    entries: EntryKeys::FieldsOnly,
    example: r#"storage rack {
  at: pose(x: 300 mm, y: -450 mm, z: 150 mm) in world
  holds: 5 of microplate_96
}"#,
};

pub const ZONE: KindSpec = KindSpec {
    keyword: "zone",
    doc: "A work surface a camera watches, such as a table with QR-labelled parts.",
    fields: &[
        required("camera", FieldTy::Ref(Kind::Camera), "The camera that looks at the zone.").example("eye"),
        required("observe", FieldTy::Pose, "Where the camera's arm goes to look.").example("pose(x: 270 mm, z: 170 mm) in mg.base"),
        required("pick_z", LENGTH, "Height of the pick point in the zone's frame.").example("22 mm"),
        field("frame", FieldTy::Frame, "The frame the pixel-to-surface homography maps into (default: the frame of `observe`).")
            .example("mg.base")
            .defaults_to("the frame of `observe`"),
        field("homography", FieldTy::Text, "Calibration file with the pixel-to-surface homography.")
            .example("\"calib/table_homography.toml\""),
        field("grid", FieldTy::Quantity(Dim::PIXELS), "Grid cell that identifies one object across frames (default 20 px).")
            .example("20 px")
            .defaults_to("20 px"),
    ],
    model: None,
    actions: false,
    sub_blocks: &[],
    entries: EntryKeys::FieldsOnly,
    example: r#"zone table {
  camera: eye
  observe: pose(x: 270 mm, z: 170 mm) in mg.base
  pick_z: 22 mm
  grid: 20 px
}"#,
};

pub const BINS: KindSpec = KindSpec {
    keyword: "bins",
    doc: "Drop poses by label: `\"A\": pose(...) in mg.base`. Index it with a label: `drop[item.label]`.",
    fields: &[],
    model: None,
    actions: false,
    sub_blocks: &[],
    entries: EntryKeys::TextToPose,
    example: r#"bins drop {
  "A": pose(x: 60 mm, y: 280 mm, z: 60 mm) in mg.base
  "B": pose(x: 160 mm, y: 280 mm, z: 60 mm) in mg.base
}"#,
};

pub const MARKERS: KindSpec = KindSpec {
    keyword: "markers",
    doc: "Fiducial markers at known poses: `3: pose(...) in world`.",
    fields: &[
        field("family", FieldTy::Text, "`aruco` (default) or `apriltag`.").example("\"aruco\"").defaults_to("\"aruco\""),
        required("dict", FieldTy::Text, "Dictionary, such as `4x4_50`.").example("\"4x4_50\""),
        required("size", LENGTH, "Side length of each marker.").example("70 mm"),
    ],
    model: None,
    actions: false,
    sub_blocks: &[],
    entries: EntryKeys::IdToPose,
    example: r#"markers ws {
  dict: "4x4_50"
  size: 70 mm
  0: pose(x: 650 mm, y: -300 mm) in world
  1: pose(x: 650 mm, y: 300 mm) in world
}"#,
};

pub const SCANNER: KindSpec = KindSpec {
    keyword: "scanner",
    doc: "A hand-held camera with a button; its pose comes from the markers it sees.",
    fields: &[
        required("camera", FieldTy::Ref(Kind::Camera), "The scanner's camera.").example("scam"),
        required("markers", FieldTy::Ref(Kind::Markers), "The markers it localizes from.").example("ws"),
        field("tip", FieldTy::Pose, "The scanner's tip in the camera frame (the point put on the object).").example("pose(z: 120 mm) in scam"),
        field("button", FieldTy::Count, "The digital input of its button.").example("0"),
        field(
            "fuse",
            FieldTy::Text,
            "Which markers seen in a frame give its pose: \"nearest\" (the default: the nearest marker's placement error is the scanner's) or \"all\" (every marker in view, averaged).",
        ).example("\"all\"").defaults_to("\"nearest\""),
    ],
    model: None,
    actions: false,
    sub_blocks: &[],
    entries: EntryKeys::FieldsOnly,
    example: r#"scanner pls {
  camera: scam
  markers: ws
  button: 0
  tip: pose(z: 120 mm) in scam
}"#,
};

pub const BUTTON: KindSpec = KindSpec {
    keyword: "button",
    doc: "A push button on a digital input, for `wait for`.",
    fields: &[field("input", FieldTy::Count, "The digital input number.").example("3")],
    model: None,
    actions: false,
    sub_blocks: &[],
    entries: EntryKeys::FieldsOnly,
    example: r#"button go {
  input: 3
}"#,
};

pub const SCRIPTS: KindSpec = KindSpec {
    keyword: "scripts",
    doc: "The sandbox of the program's script functions: what one call may use before it is stopped with an error. \
          Every field is optional; the defaults are 1,000,000 operations, 32 nested calls, strings of 65,536 \
          bytes, arrays and maps of 10,000 items, 1 s and 64 MiB.",
    fields: &[
        field("operations", FieldTy::Count, "Rhai operations per call (default 1,000,000).").example("100000").defaults_to("1000000"),
        field("call_depth", FieldTy::Count, "Nested function calls (default 32).").example("16").defaults_to("32"),
        field("string_size", FieldTy::Count, "Bytes (UTF-8) in one string, or in the strings of one array or map (default 65,536).")
            .example("4096")
            .defaults_to("65536"),
        field("array_size", FieldTy::Count, "Elements in one array, nested ones included (default 10,000).")
            .example("1000")
            .defaults_to("10000"),
        field("map_size", FieldTy::Count, "Entries in one map, nested ones included (default 10,000).")
            .example("1000")
            .defaults_to("10000"),
        field("time", FieldTy::Quantity(Dim::DURATION), "Wall time per call in a run; checks count operations (default 1 s).")
            .example("100 ms")
            .defaults_to("1 s"),
        field("memory_mb", FieldTy::Count, "Memory one call may allocate, in MiB (default 64).").example("16").defaults_to("64"),
    ],
    model: None,
    actions: false,
    sub_blocks: &[],
    entries: EntryKeys::FieldsOnly,
    example: r#"scripts sandbox {
  operations: 100000
  time: 100 ms
}"#,
};

pub fn lab_kind(kind: Kind) -> &'static KindSpec {
    match kind {
        Kind::Base => &BASE,
        Kind::Arm => &ARM,
        Kind::Camera => &CAMERA,
        Kind::Station => &STATION,
        Kind::Storage => &STORAGE,
        Kind::Zone => &ZONE,
        Kind::Bins => &BINS,
        Kind::Markers => &MARKERS,
        Kind::Scanner => &SCANNER,
        Kind::Button => &BUTTON,
        Kind::Scripts => &SCRIPTS,
    }
}

pub fn model_kind(kind: ModelKind) -> &'static KindSpec {
    match kind {
        ModelKind::Labware => &LABWARE,
        ModelKind::ArmModel => &ARM_MODEL,
        ModelKind::BaseModel => &BASE_MODEL,
        ModelKind::Instrument => &INSTRUMENT,
    }
}

/// The nested values a field takes as a block: a tool's `probe`, a gripper's `fingers` and
/// `vacuum`.
pub const STRUCT_KINDS: [&str; 3] = ["probe", "fingers", "vacuum"];

/// Fields of the nested values `probe { ... }`, `fingers { ... }`, `vacuum { ... }`.
pub fn struct_fields(kind: &str) -> Option<&'static [FieldSpec]> {
    const PROBE: &[FieldSpec] = &[
        required("tip", LENGTH, "Diameter of the spherical tip.").example("10 mm"),
        field("stem", LENGTH, "Length of the stem from the flange to the tip centre.").example("30 mm").defaults_to("0 mm"),
        field("noise", LENGTH, "Standard deviation of a contact point (default 0.1 mm).").example("0.05 mm").defaults_to("0.1 mm"),
    ];
    const FINGERS: &[FieldSpec] =
        &[required("open", LENGTH, "Opening width.").example("130 mm"), field("force", FORCE, "Grip force.").example("40 N")];
    const VACUUM: &[FieldSpec] = &[required("output", FieldTy::Count, "The digital output that switches the vacuum.").example("1")];
    match kind {
        "probe" => Some(PROBE),
        "fingers" => Some(FINGERS),
        "vacuum" => Some(VACUUM),
        _ => None,
    }
}

/// Every declaration keyword, for suggestions.
pub fn all_keywords() -> Vec<&'static str> {
    let mut words: Vec<&'static str> = Kind::ALL.iter().map(|k| k.keyword()).collect();
    words.extend(ModelKind::ALL.iter().map(|k| k.keyword()));
    words
}
