//! The language reference as data: the example lab every example refers to, the statements,
//! the built-in functions, the members of values and the frames. Declarations, fields and units are documented where the checker reads
//! them (`schema.rs`, `units.rs`); this module holds what has no other table.
//!
//! `labflow doc` prints it and `docs/reference.md` is generated from it, so it cannot drift from
//! the checker: `interpreter/check/tests/reference.rs` checks every example here and in the
//! schema against the checker, that every statement kind of the syntax tree has an entry, and
//! that every built-in `eval/calls.rs` accepts and every member `eval/members.rs` knows has one.

/// The cell every example of the reference refers to: a mobile base with a probing arm and a
/// gripping arm (the CMC workflow), a 4-axis arm that sorts from a table into bins (QR sorting),
/// a hand-held scanner over landmarks, and a push button. Each lab declaration in it is its
/// kind's example in the schema, written the same way.
pub const EXAMPLE_LAB: &str = r#"use std::labware::microplate_96
use std::arms::{gofa_crb15000, mg400}
use std::bases::mir250
use std::instruments::plate_sealer

lab example_cell {
  base simo: mir250 {
    arms: [r1, r2]
  }
  arm r1: gofa_crb15000 {
    mount: pose(y: 250 mm) in world
    tool: probe { tip: 10 mm, stem: 30 mm }
    camera: wrist
    home: pose(x: 300 mm, z: 400 mm, roll: 180 deg) in world
    max_speed: 250 mm/s
    max_force: 20 N
  }
  arm r2: gofa_crb15000 {
    mount: pose(y: -250 mm) in world
    gripper: fingers { open: 130 mm, force: 40 N }
  }
  camera wrist {
    mount: pose(z: 40 mm, roll: 180 deg) in r1.tool
    intrinsics: "calib/wrist.toml"
    resolution: (1920, 1080)
  }
  storage rack {
    at: pose(x: 300 mm, y: -450 mm, z: 150 mm) in world
    holds: 5 of microplate_96
  }
  station sealer: plate_sealer {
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
  }
  arm mg: mg400 {
    mount: pose(x: -700 mm) in world
    gripper: vacuum { output: 1 }
    camera: eye
  }
  camera eye {
    mount: pose(roll: 180 deg) in mg.tool
    resolution: (1920, 1080)
  }
  zone table {
    camera: eye
    observe: pose(x: 270 mm, z: 170 mm) in mg.base
    pick_z: 22 mm
    grid: 20 px
  }
  bins drop {
    "A": pose(x: 60 mm, y: 280 mm, z: 60 mm) in mg.base
    "B": pose(x: 160 mm, y: 280 mm, z: 60 mm) in mg.base
  }
  camera scam {
    resolution: (1920, 1080)
  }
  markers ws {
    dict: "4x4_50"
    size: 70 mm
    0: pose(x: 650 mm, y: -300 mm) in world
    1: pose(x: 650 mm, y: 300 mm) in world
  }
  scanner pls {
    camera: scam
    markers: ws
    button: 0
    tip: pose(z: 120 mm) in scam
  }
  button go {
    input: 3
  }
}

/// The free slots of each rack, from a script function.
script fn slots() -> map<count> {
  #{ "rack": 5, "hotel": 0 }
}
"#;

/// The protocol the statement and built-in examples stand in: [`EXAMPLE_LAB`] and a protocol
/// with one parameter, `n`, whose body is `body`.
pub fn example_program(body: &str) -> String {
    let body: Vec<String> = body.lines().map(|line| if line.is_empty() { String::new() } else { format!("  {line}") }).collect();
    format!("{EXAMPLE_LAB}\nprotocol example(n: count = 3) {{\n{}\n}}\n", body.join("\n"))
}

/// A statement: its topic (`labflow doc TOPIC`), how it is written, what it does, and an example
/// in [`example_program`].
#[derive(Debug)]
pub struct Statement {
    /// The topic's name, such as `repeat-until`.
    pub topic: &'static str,
    /// The statement as written, with its parts in capitals.
    pub syntax: &'static str,
    pub doc: &'static str,
    pub example: &'static str,
    /// The variant of the syntax tree's `StmtKind` it is (the example holds one); `None` for
    /// what is part of every statement (`on failure retry`, `recover`).
    pub variant: Option<&'static str>,
}

const fn statement(
    topic: &'static str,
    syntax: &'static str,
    doc: &'static str,
    example: &'static str,
    variant: &'static str,
) -> Statement {
    Statement { topic, syntax, doc, example, variant: Some(variant) }
}

/// Every statement, in the order the reference lists them.
pub const STATEMENTS: &[Statement] = &[
    statement(
        "let",
        "let NAME = EXPR | let NAME = scan ... | let NAME = measure ...",
        "Binds a name to a value for the rest of the block: an expression, the detections of a `scan`, or the pose a `measure` averages.",
        "let lift = offset(z: 20 mm)\nlet above = rack.at + lift\nlog above",
        "Let",
    ),
    statement(
        "goto",
        "goto STATION",
        "Drives the mobile base to the station's dock. Every station's localized frames go stale: localize again after it.",
        "goto sealer",
        "Goto",
    ),
    statement(
        "localize",
        "localize STATION using vl | cv | vl + cv | vl + touch | cv + touch | vl + cv + touch with ARM",
        "Finds where the station really is: `vl` docks on its VL marker, `cv` sees its fiducial marker with the arm's camera, `touch` probes the touch points of its `touch in marker` block with the arm's probe. Its `inst` and `marker` frames (and its handover) are known after it, until the base moves.",
        "goto sealer\nlocalize sealer using cv + touch with r1",
        "Localize",
    ),
    statement(
        "pick",
        "pick ITEM[: LABWARE] from TARGET with ARM",
        "Picks an item with the arm's gripper from a storage, a station's handover, a pose or a detection. The labware names what the item is, the first time it is named.",
        "pick plate: microplate_96 from rack with r2",
        "Pick",
    ),
    statement(
        "place",
        "place ITEM at TARGET with ARM",
        "Places the item the arm holds at a storage, a station's handover, a pose or a bin.",
        "pick plate: microplate_96 from rack with r2\nplace plate at rack with r2",
        "Place",
    ),
    statement(
        "grip",
        "grip [ITEM[: LABWARE]] with ARM",
        "Closes the arm's gripper (or switches its vacuum on) where the arm is, taking the item named.",
        "move mg to table.observe\ngrip part with mg",
        "Grip",
    ),
    statement(
        "release",
        "release [ITEM] with ARM",
        "Opens the arm's gripper (or switches its vacuum off) where the arm is.",
        "grip part with mg\nrelease part with mg",
        "Release",
    ),
    statement(
        "move",
        "move ARM to POSE [speed SPEED]",
        "Moves the arm's tool to a pose, at most at the speed given (and never above the arm's limit).",
        "move r1 to pose(x: 400 mm, z: 300 mm, roll: 180 deg) in world speed 100 mm/s",
        "Move",
    ),
    statement(
        "action",
        "STATION.ACTION",
        "Runs one of the station's actions (its model's, or its own `action NAME takes DURATION`); an instrument goes receive, place, run, give, pick.",
        "sealer.receive",
        "Action",
    ),
    statement(
        "repeat",
        "repeat COUNT { ... }",
        "Runs the block COUNT times (a count, known or a parameter).",
        "repeat n {\n  wait 1 s\n}",
        "Repeat",
    ),
    statement(
        "repeat-until",
        "repeat until CONDITION { ... }",
        "Runs the block until the condition holds after it, such as a zone's `empty` after a scan (at most 100,000 times).",
        "repeat until table.empty {\n  let items = scan qr on table with eye\n  log items\n}",
        "RepeatUntil",
    ),
    statement(
        "for",
        "for NAME in LIST { ... } | for (INDEX, NAME) in enumerate(LIST) { ... }",
        "Runs the block once for each element of a list (stations, detections of a `scan`, values), in order; with `enumerate`, INDEX counts the elements from 0.",
        "for (i, item) in enumerate(scan qr on table with eye) {\n  log i, item.label\n}",
        "For",
    ),
    statement(
        "for-range",
        "for NAME in START..END { ... } | for NAME in START..=END { ... }",
        "Runs the block for each count from START up to END, END left out with `..` and taken with `..=`; a range counts up.",
        "for i in 0..n {\n  log i\n}",
        "ForRange",
    ),
    statement(
        "if",
        "if CONDITION { ... } else if CONDITION { ... } else { ... }",
        "Runs the first block whose condition holds, else the `else` block.",
        "if n > 2 {\n  log \"many\"\n} else {\n  log \"few\"\n}",
        "If",
    ),
    statement(
        "wait",
        "wait DURATION",
        "Waits (at most a year).",
        "wait 10 s",
        "Wait",
    ),
    statement(
        "wait-for",
        "wait for TRIGGER",
        "Waits until a button (or a scanner's button) is pressed.",
        "wait for go",
        "WaitFor",
    ),
    statement(
        "log",
        "log EXPR, ...",
        "Writes its values to the run's log.",
        "log \"rack at\", rack.at",
        "Log",
    ),
    statement(
        "assert",
        "assert CONDITION[, MESSAGE]",
        "Stops the run with the message when the condition does not hold.",
        "assert n > 0, \"at least one cycle\"",
        "Assert",
    ),
    statement(
        "abort",
        "abort MESSAGE",
        "Stops the run on purpose: every device stops, nothing after it runs, and no retry or `recover` catches it. `labflow run` and `dry-run` exit 3.",
        "if n == 0 {\n  abort \"nothing to do\"\n}",
        "Abort",
    ),
    statement(
        "scan",
        "scan qr on ZONE with CAMERA",
        "Detects and decodes the QR codes on a zone: a list of detections, each with its `label` and `pose` (`let NAME = scan ...` keeps it); the zone is `empty` when it saw none.",
        "scan qr on table with eye\nlet items = scan qr on table with eye\nlog items",
        "Scan",
    ),
    statement(
        "measure",
        "measure SCANNER.pose over FRAMES frames [reject iqr(K)]",
        "Averages the scanner's pose over that many frames, rejecting outliers beyond K interquartile ranges; `let NAME = measure ...` keeps the pose.",
        "measure pls.pose over 30 frames reject iqr(1.5)\nlet target = measure pls.pose over 30 frames\nlog target",
        "Measure",
    ),
    Statement {
        topic: "on-failure",
        syntax: "STATEMENT on failure retry N | STATEMENT recover { ... }",
        doc: "Any statement may end in `on failure retry N` (tried again up to N times, at most 100, when a device fails) and in `recover { ... }` (run when it still fails; the run goes on after the statement). A step that can fail without either stops the run safely (W0601).",
        example: "pick plate: microplate_96 from rack with r2 on failure retry 2 recover {\n  log \"no plate\"\n}",
        variant: None,
    },
];

/// A built-in function.
#[derive(Debug)]
pub struct Builtin {
    pub name: &'static str,
    /// Its arguments, as written.
    pub signature: &'static str,
    /// What it gives.
    pub returns: &'static str,
    pub doc: &'static str,
    /// Statements in [`example_program`] that call it.
    pub example: &'static str,
}

/// Every built-in function: the names of `symbols::BUILTIN_FUNCTIONS`, and `enumerate`, which
/// only a `for` takes.
pub const BUILTINS: &[Builtin] = &[
    Builtin {
        name: "pose",
        signature: "pose(x:, y:, z:, roll:, pitch:, yaw:) in FRAME",
        returns: "pose",
        doc: "A pose: lengths x, y, z and angles roll, pitch, yaw (about the fixed x, y, z axes), each 0 when left out, in a frame.",
        example: "let p = pose(x: 100 mm, z: 50 mm, yaw: 90 deg) in world\nlog p",
    },
    Builtin {
        name: "offset",
        signature: "offset(x:, y:, z:, roll:, pitch:, yaw:)",
        returns: "offset",
        doc: "A displacement to add to a pose (`pose + offset`): along the pose's own axes, turned after its rotation.",
        example: "let above = rack.at + offset(z: 20 mm)\nlog above",
    },
    Builtin {
        name: "aruco",
        signature: "aruco(id:, size:, dict:)",
        returns: "marker",
        doc: "An ArUco marker: its id, its side length and its dictionary (such as \"4x4_50\"), for a station's `marker`.",
        example: "let m = aruco(id: 11, size: 30 mm, dict: \"4x4_50\")\nlog m",
    },
    Builtin {
        name: "apriltag",
        signature: "apriltag(id:, size:[, dict:])",
        returns: "marker",
        doc: "An AprilTag: its id, its side length and its family (\"36h11\" when left out).",
        example: "let m = apriltag(id: 3, size: 40 mm)\nlog m",
    },
    Builtin {
        name: "iqr",
        signature: "iqr(K)",
        returns: "filter",
        doc: "The outlier filter of a `measure`: frames beyond K interquartile ranges of the median are rejected.",
        example: "let target = measure pls.pose over 30 frames reject iqr(1.5)\nlog target",
    },
    Builtin {
        name: "enumerate",
        signature: "enumerate(LIST)",
        returns: "pairs of an index and an element, for `for (i, x) in`",
        doc: "Only in a `for` with two names: the index counts the elements from 0.",
        example: "for (i, s) in enumerate([sealer]) {\n  log i, s\n}",
    },
];

/// A frame poses may be written in.
#[derive(Debug)]
pub struct FrameDoc {
    pub syntax: &'static str,
    pub doc: &'static str,
    /// A pose in it, in [`example_program`].
    pub example: &'static str,
}

/// Every kind of frame.
pub const FRAMES: &[FrameDoc] = &[
    FrameDoc {
        syntax: "world",
        doc: "The cell's frame; on a mobile base, the frame the arms it carries share, which moves with it.",
        example: "let p = pose(x: 400 mm) in world\nlog p",
    },
    FrameDoc { syntax: "ARM.base", doc: "An arm's base: its mount.", example: "let p = pose(x: 300 mm) in r1.base\nlog p" },
    FrameDoc { syntax: "ARM.tool", doc: "An arm's tool flange, wherever the arm is.", example: "let p = pose(z: 50 mm) in r1.tool\nlog p" },
    FrameDoc { syntax: "CAMERA", doc: "A camera's optical frame.", example: "let p = pose(z: 300 mm) in wrist\nlog p" },
    FrameDoc {
        syntax: "STATION.inst",
        doc: "A station's instrument frame, known after `localize` (`inst` inside the station's declaration).",
        example: "goto sealer\nlocalize sealer using cv + touch with r1\nmove r2 to pose(z: 80 mm, roll: 180 deg) in sealer.inst",
    },
    FrameDoc {
        syntax: "STATION.marker",
        doc: "A station's fiducial marker, known after `localize` (`marker` inside the declaration, as in `touch in marker`).",
        example: "goto sealer\nlocalize sealer using cv with r1\nmove r1 to pose(z: 150 mm, roll: 180 deg) in sealer.marker",
    },
];

/// A member of a value: `sealer.handover`, `table.empty`, `item.label`.
#[derive(Debug)]
pub struct Member {
    /// What it is a member of: a declaration kind's keyword, `detection`, `list` or `map`.
    pub of: &'static str,
    /// Its name; `ACTION` for a station's actions.
    pub name: &'static str,
    /// What it gives.
    pub gives: &'static str,
    pub doc: &'static str,
    /// Statements in [`example_program`] that use it.
    pub example: &'static str,
}

const fn member(of: &'static str, name: &'static str, gives: &'static str, doc: &'static str, example: &'static str) -> Member {
    Member { of, name, gives, doc, example }
}

/// Every member `eval/members.rs` knows.
pub const MEMBERS: &[Member] = &[
    member(
        "station",
        "handover",
        "pose in its `inst` frame",
        "Where a plate is placed and picked; usable after `localize`.",
        "goto sealer\nlocalize sealer using cv + touch with r1\nsealer.receive\npick plate: microplate_96 from rack with r2\nplace plate at sealer.handover with r2",
    ),
    member(
        "station",
        "inst",
        "frame",
        "The instrument's frame, known after `localize`.",
        "goto sealer\nlocalize sealer using cv + touch with r1\nmove r2 to pose(z: 80 mm, roll: 180 deg) in sealer.inst",
    ),
    member(
        "station",
        "marker",
        "frame",
        "The fiducial marker's frame, known after `localize`.",
        "goto sealer\nlocalize sealer using cv with r1\nmove r1 to pose(z: 150 mm, roll: 180 deg) in sealer.marker",
    ),
    member("station", "at", "pose in `world`", "The nominal pose of the instrument when docked (its `at`).", "log sealer.at"),
    member("station", "ACTION", "an action statement", "One of its actions, as a statement (`sealer.run`).", "sealer.receive"),
    member("arm", "base", "frame", "The arm's base frame.", "let p = pose(x: 300 mm) in r1.base\nlog p"),
    member("arm", "tool", "frame", "The arm's tool flange, wherever it is.", "let p = pose(z: 50 mm) in r1.tool\nlog p"),
    member("arm", "home", "pose", "Its `home` pose.", "move r1 to r1.home"),
    member("arm", "mount", "pose", "Its `mount`: where its base stands.", "log r1.mount"),
    member("storage", "at", "pose", "Where an arm picks and places there.", "log rack.at"),
    member(
        "zone",
        "empty",
        "bool",
        "Whether its last `scan` saw nothing.",
        "repeat until table.empty {\n  let items = scan qr on table with eye\n  log items\n}",
    ),
    member("zone", "observe", "pose", "Where its camera's arm goes to look.", "move mg to table.observe"),
    member(
        "scanner",
        "pose",
        "pose, live",
        "The scanner's pose, for `measure`.",
        "let target = measure pls.pose over 30 frames reject iqr(1.5)\nlog target",
    ),
    member("scanner", "button", "trigger", "Its button, for `wait for`.", "wait for pls.button"),
    member(
        "detection",
        "label",
        "text",
        "The decoded text of a QR code a `scan` detected.",
        "let items = scan qr on table with eye\nfor item in items {\n  log item.label\n}",
    ),
    member(
        "detection",
        "pose",
        "pose in the zone's frame",
        "Where the code is: its centroid at the zone's `pick_z`.",
        "let items = scan qr on table with eye\nfor item in items {\n  pick item from item.pose with mg\n  place item at drop[\"A\"] with mg\n}",
    ),
    member("list", "count", "count", "How many elements it has.", "let xs = [1, 2, 3]\nlog xs.count"),
    member("list", "empty", "bool", "Whether it has none.", "let xs = [1, 2, 3]\nlog xs.empty"),
    member("map", "count", "count", "How many entries it has.", "let free = slots()\nlog free.count"),
    member("map", "empty", "bool", "Whether it has none.", "let free = slots()\nlog free.empty"),
];

/// The statements of a topic: the one of that name, or every one whose topic starts with the
/// word (`for` is `for` and `for-range`; `wait` is `wait` and `wait-for`).
pub fn statements_of(topic: &str) -> Vec<&'static Statement> {
    STATEMENTS.iter().filter(|s| s.topic == topic || s.topic.split('-').next() == Some(topic)).collect()
}

pub fn builtin(name: &str) -> Option<&'static Builtin> {
    BUILTINS.iter().find(|b| b.name == name)
}
