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
}

const fn field(name: &'static str, ty: FieldTy, doc: &'static str) -> FieldSpec {
    FieldSpec { name, ty, required: false, doc }
}

const fn required(name: &'static str, ty: FieldTy, doc: &'static str) -> FieldSpec {
    FieldSpec { name, ty, required: true, doc }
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
        field("footprint", FieldTy::Pair(Dim::LENGTH), "Length × width of the footprint."),
        field("height", LENGTH, "Height, from the bottom of the skirt to the top."),
        field("wells", FieldTy::Count, "Number of wells."),
        field("rows", FieldTy::Count, "Rows of wells."),
        field("columns", FieldTy::Count, "Columns of wells."),
        field("well_pitch", LENGTH, "Distance between well centres."),
        field("a1_offset", FieldTy::Pair(Dim::LENGTH), "Centre of well A1 from the left and top edges."),
    ],
    model: None,
    actions: false,
    sub_blocks: &[],
    entries: EntryKeys::FieldsOnly,
};

pub const ARM_MODEL: KindSpec = KindSpec {
    keyword: "arm_model",
    doc: "A robot arm model: its work envelope and limits.",
    fields: &[
        field("vendor", FieldTy::Text, "Who makes it."),
        field("dof", FieldTy::Count, "Number of axes."),
        required("reach", LENGTH, "Maximum distance from the base origin to the tool flange."),
        field("min_reach", LENGTH, "Minimum distance from the base origin the tool can reach."),
        field("payload", MASS, "Rated payload."),
        field("max_tcp_speed", SPEED, "Maximum tool-centre speed."),
        field("repeatability", LENGTH, "Pose repeatability."),
        field(
            "kinematics",
            FieldTy::Text,
            "The joint geometry labflow models for it (\"dobot-mg400\"): with `max_joint_speed` and `joint_ramp` a dry-run times moves joint by joint.",
        ),
        field("max_joint_speed", ANGULAR_SPEED, "The joints' top speed (a dry-run times moves by joints with `kinematics` and `joint_ramp`)."),
        field("joint_ramp", DURATION, "The time a joint takes from rest to its top speed (with `kinematics` and `max_joint_speed`)."),
    ],
    model: None,
    actions: false,
    sub_blocks: &[],
    entries: EntryKeys::FieldsOnly,
};

pub const BASE_MODEL: KindSpec = KindSpec {
    keyword: "base_model",
    doc: "A mobile base model.",
    fields: &[
        field("vendor", FieldTy::Text, "Who makes it."),
        field("max_speed", SPEED, "Top driving speed."),
        field("payload", MASS, "Rated payload."),
        field("waypoint_accuracy", LENGTH, "Typical position error on arrival at a waypoint."),
        field("docking_accuracy", LENGTH, "Typical position error after docking on a marker."),
    ],
    model: None,
    actions: false,
    sub_blocks: &[],
    entries: EntryKeys::FieldsOnly,
};

pub const INSTRUMENT: KindSpec = KindSpec {
    keyword: "instrument",
    doc: "An instrument model: its actions and handover tolerance, shared by the stations declared from it.",
    fields: &[
        field("vendor", FieldTy::Text, "Who makes it."),
        field("tolerance", FieldTy::Tolerance, "How far a placed plate may be from the handover pose."),
    ],
    model: None,
    actions: true,
    sub_blocks: &[],
    entries: EntryKeys::FieldsOnly,
};

pub const BASE: KindSpec = KindSpec {
    keyword: "base",
    doc: "A mobile base that carries arms from station to station. The arms it carries share the `world` frame, which moves with it.",
    fields: &[
        required("arms", FieldTy::RefList(Kind::Arm), "The arms mounted on the base."),
        field("max_speed", SPEED, "Driving speed limit."),
        field("driver", FieldTy::Text, DRIVER_DOC),
        field("address", FieldTy::Text, "Network address of the base's controller."),
    ],
    model: Some(ModelKind::BaseModel),
    actions: false,
    sub_blocks: &[],
    entries: EntryKeys::FieldsOnly,
};

pub const ARM: KindSpec = KindSpec {
    keyword: "arm",
    doc: "A robot arm. `arm r1: ur5e { ... }` takes its envelope and limits from the model.",
    fields: &[
        field("mount", FieldTy::Pose, "Where the arm's base stands, e.g. `pose(y: 250 mm) in world`."),
        field("tool", FieldTy::Tool, "A fixed tool on the flange, such as a touch probe."),
        field("gripper", FieldTy::Gripper, "The gripper on the flange."),
        field("camera", FieldTy::Ref(Kind::Camera), "A camera carried on the arm's tool."),
        field("reach", LENGTH, "Work envelope radius (overrides the model)."),
        field("min_reach", LENGTH, "Inner radius of the work envelope (overrides the model)."),
        field("max_speed", SPEED, "Tool-centre speed limit for this cell."),
        field("max_force", FORCE, "Contact force limit for this cell."),
        field("payload", MASS, "Payload limit (overrides the model)."),
        field("home", FieldTy::Pose, "A safe pose to return to."),
        field("driver", FieldTy::Text, DRIVER_DOC),
        field("address", FieldTy::Text, "Network address of the arm's controller."),
    ],
    model: Some(ModelKind::ArmModel),
    actions: false,
    sub_blocks: &[],
    entries: EntryKeys::FieldsOnly,
};

pub const CAMERA: KindSpec = KindSpec {
    keyword: "camera",
    doc: "A camera. Fixed to a frame with `on:`; hand-held when it has none.",
    fields: &[
        field("on", FieldTy::Frame, "The frame the camera is fixed to, e.g. `r1.tool`."),
        field("mount", FieldTy::Pose, "The camera's pose in the frame it is on (the hand-eye transform)."),
        field("intrinsics", FieldTy::Text, "Calibration file with the intrinsics and distortion."),
        field("resolution", FieldTy::Resolution, "Image size in pixels, `(width, height)`."),
        field("driver", FieldTy::Text, DRIVER_DOC),
        field("device", FieldTy::Text, "Device path or address."),
    ],
    model: None,
    actions: false,
    sub_blocks: &[],
    entries: EntryKeys::FieldsOnly,
};

pub const STATION: KindSpec = KindSpec {
    keyword: "station",
    doc: "An instrument the robot serves: where it docks, how it is localized, where the plate goes, and its actions.",
    fields: &[
        field("dock", FieldTy::Text, "The base's waypoint for this station."),
        field("vl_marker", FieldTy::Count, "The docking marker's number, for `localize ... using vl`."),
        field("at", FieldTy::Pose, "Nominal pose of the instrument frame in `world` when docked."),
        field("marker", FieldTy::Marker, "The fiducial marker on the instrument, for `using cv`."),
        field("handover", FieldTy::Pose, "Where the plate is placed and picked, in the instrument frame (`in inst`)."),
        field("tolerance", FieldTy::Tolerance, "How far a placed plate may be from the handover pose."),
        field("driver", FieldTy::Text, DRIVER_DOC),
        field("address", FieldTy::Text, "Network address of the instrument."),
    ],
    model: Some(ModelKind::Instrument),
    actions: true,
    sub_blocks: &["touch"],
    entries: EntryKeys::FieldsOnly,
};

pub const STORAGE: KindSpec = KindSpec {
    keyword: "storage",
    doc: "A place that holds labware, such as a plate rack or hotel.",
    fields: &[
        required("at", FieldTy::Pose, "Where an arm picks and places there."),
        field("holds", FieldTy::CountOf, "What it holds at the start, e.g. `5 of microplate_96`."),
    ],
    model: None,
    actions: false,
    sub_blocks: &[],
    entries: EntryKeys::FieldsOnly,
};

pub const ZONE: KindSpec = KindSpec {
    keyword: "zone",
    doc: "A work surface a camera watches, such as a table with QR-labelled parts.",
    fields: &[
        required("camera", FieldTy::Ref(Kind::Camera), "The camera that looks at the zone."),
        required("observe", FieldTy::Pose, "Where the camera's arm goes to look."),
        required("pick_z", LENGTH, "Height of the pick point in the zone's frame."),
        field("frame", FieldTy::Frame, "The frame the pixel-to-surface homography maps into (default: the frame of `observe`)."),
        field("homography", FieldTy::Text, "Calibration file with the pixel-to-surface homography."),
        field("grid", FieldTy::Quantity(Dim::PIXELS), "Grid cell that identifies one object across frames (default 20 px)."),
    ],
    model: None,
    actions: false,
    sub_blocks: &[],
    entries: EntryKeys::FieldsOnly,
};

pub const BINS: KindSpec = KindSpec {
    keyword: "bins",
    doc: "Drop poses by label: `\"A\": pose(...) in mg.base`. Index it with a label: `drop[item.label]`.",
    fields: &[],
    model: None,
    actions: false,
    sub_blocks: &[],
    entries: EntryKeys::TextToPose,
};

pub const MARKERS: KindSpec = KindSpec {
    keyword: "markers",
    doc: "Fiducial markers at known poses: `3: pose(...) in world`.",
    fields: &[
        field("family", FieldTy::Text, "`aruco` (default) or `apriltag`."),
        required("dict", FieldTy::Text, "Dictionary, such as `4x4_50`."),
        required("size", LENGTH, "Side length of each marker."),
    ],
    model: None,
    actions: false,
    sub_blocks: &[],
    entries: EntryKeys::IdToPose,
};

pub const SCANNER: KindSpec = KindSpec {
    keyword: "scanner",
    doc: "A hand-held camera with a button; its pose comes from the markers it sees.",
    fields: &[
        required("camera", FieldTy::Ref(Kind::Camera), "The scanner's camera."),
        required("markers", FieldTy::Ref(Kind::Markers), "The markers it localizes from."),
        field("tip", FieldTy::Pose, "The scanner's tip in the camera frame (the point put on the object)."),
        field("button", FieldTy::Count, "The digital input of its button."),
        field(
            "fuse",
            FieldTy::Text,
            "Which markers seen in a frame give its pose: \"nearest\" (the default: the nearest marker's placement error is the scanner's) or \"all\" (every marker in view, averaged).",
        ),
    ],
    model: None,
    actions: false,
    sub_blocks: &[],
    entries: EntryKeys::FieldsOnly,
};

pub const BUTTON: KindSpec = KindSpec {
    keyword: "button",
    doc: "A push button on a digital input, for `wait for`.",
    fields: &[field("input", FieldTy::Count, "The digital input number.")],
    model: None,
    actions: false,
    sub_blocks: &[],
    entries: EntryKeys::FieldsOnly,
};

pub const SCRIPTS: KindSpec = KindSpec {
    keyword: "scripts",
    doc: "The sandbox of the program's script functions: what one call may use before it is stopped with an error. \
          Every field is optional; the defaults are 1,000,000 operations, 32 nested calls, strings of 65,536 \
          bytes, arrays and maps of 10,000 items, 1 s and 64 MiB.",
    fields: &[
        field("operations", FieldTy::Count, "Rhai operations per call (default 1,000,000)."),
        field("call_depth", FieldTy::Count, "Nested function calls (default 32)."),
        field("string_size", FieldTy::Count, "Bytes (UTF-8) in one string, or in the strings of one array or map (default 65,536)."),
        field("array_size", FieldTy::Count, "Elements in one array, nested ones included (default 10,000)."),
        field("map_size", FieldTy::Count, "Entries in one map, nested ones included (default 10,000)."),
        field("time", FieldTy::Quantity(Dim::DURATION), "Wall time per call in a run; checks count operations (default 1 s)."),
        field("memory_mb", FieldTy::Count, "Memory one call may allocate, in MiB (default 64)."),
    ],
    model: None,
    actions: false,
    sub_blocks: &[],
    entries: EntryKeys::FieldsOnly,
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

/// Fields of the nested values `probe { ... }`, `fingers { ... }`, `vacuum { ... }`.
pub fn struct_fields(kind: &str) -> Option<&'static [FieldSpec]> {
    const PROBE: &[FieldSpec] = &[
        required("tip", LENGTH, "Diameter of the spherical tip."),
        field("stem", LENGTH, "Length of the stem from the flange to the tip centre."),
        field("noise", LENGTH, "Standard deviation of a contact point (default 0.1 mm)."),
    ];
    const FINGERS: &[FieldSpec] = &[required("open", LENGTH, "Opening width."), field("force", FORCE, "Grip force.")];
    const VACUUM: &[FieldSpec] = &[required("output", FieldTy::Count, "The digital output that switches the vacuum.")];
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
