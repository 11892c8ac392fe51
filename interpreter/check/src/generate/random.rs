//! Random well-formed programs over random cells, seeded: what the differential soundness test
//! (`tests/soundness.rs`), its benchmark and the fuzz target run through `check`, `plan` and a
//! dry-run.
//!
//! A cell has zero or one mobile base, one to three arms of the standard library's models
//! mounted about the cell's origin (with grippers, touch probes and cameras on their tools), one
//! to six stations (docks, some shared; nominal poses; fiducial markers; touch layouts;
//! handovers; actions from an instrument model or their own), storage, and sometimes a zone
//! with QR-labelled parts and bins. The protocol over it is built from units that keep the cell
//! coherent (a pick and its place; drive, localize, then use a station's frames; a station's
//! receive → place → run → give → pick), nested in `repeat`, `for` over stations, `if`/`else`,
//! with `on failure retry` and `recover`. The generator follows what each unit does in a small
//! model of the cell, so most programs are coherent; a share of them carry deliberate mistakes
//! (a place from an empty gripper, an action out of order, a frame used before `localize`, a
//! target out of reach, a unit where another belongs, a typo), so that every check runs.
//!
//! Every program parses, and its text is the formatter's. A statement whose target the checker
//! cannot place before the run (a pose on an arm's tool, a QR detection, a station with no
//! nominal pose) ends in the comment [`DYNAMIC`]: the checker claims nothing about its reach.

//!
//! The parts: this module holds the randomness, the cell's specification types, the model of what
//! the protocol did and the generator's state; `cell` draws the cell and writes the `lab` block
//! (and says what an arm reaches); `protocol` writes statements, the protocol and its structure
//! (blocks, `repeat`, `if`, small statements); `work` writes the units of work over the cell (arm
//! moves, transfers, station cycles, `for` over stations, scans).

mod cell;
mod protocol;
mod work;

use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use std::collections::{BTreeMap, BTreeSet};

/// The comment that ends a statement whose reach is only known at run time.
pub const DYNAMIC: &str = "// reach known only at run time";

/// One generated program.
#[derive(Clone, Debug)]
pub struct Program {
    pub seed: u64,
    pub source: String,
    /// Mistakes put in on purpose (0 for a program meant to be coherent).
    pub mistakes: usize,
}

/// The program of a seed. The same seed always gives the same text.
pub fn program(seed: u64) -> Program {
    let (source, mistakes) = written(seed);
    // The formatter's text; a program it cannot format would be a generator bug, and is kept as
    // written so that the parse reports it.
    let source = labflow_grammar::format::format(&source).unwrap_or(source);
    Program { seed, source, mistakes }
}

/// The program of a seed as the generator writes it, before the formatter, and its count of
/// deliberate mistakes.
fn written(seed: u64) -> (String, usize) {
    let mut g = Gen::new(seed);
    g.cell();
    let protocol = g.protocol();
    let mut source = g.header();
    source.push_str(&protocol);
    (source, g.mistakes)
}

// --- randomness ----------------------------------------------------------------------------------

/// SplitMix64: small, seeded, and the same on every platform.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            0
        } else {
            (self.next() % n as u64) as usize
        }
    }

    fn chance(&mut self, p: f64) -> bool {
        self.unit() < p
    }

    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// A whole number of millimetres (or degrees) in `[lo, hi]`, so that the text is exact.
    fn whole(&mut self, lo: f64, hi: f64) -> f64 {
        (lo + self.unit() * (hi - lo)).round()
    }

    fn pick<'a, T>(&mut self, items: &'a [T]) -> Option<&'a T> {
        if items.is_empty() {
            None
        } else {
            items.get(self.below(items.len()))
        }
    }
}

// --- the cell ------------------------------------------------------------------------------------

/// The standard library's arm models: name, reach (mm), 4-axis.
const ARM_MODELS: [(&str, f64, bool); 5] =
    [("ur3e", 500.0, false), ("ur5e", 850.0, false), ("ur10e", 1300.0, false), ("mg400", 440.0, true), ("gofa_crb15000", 950.0, false)];

/// The standard library's instruments and their actions (receive, run, give).
const INSTRUMENTS: [(&str, [bool; 3]); 4] = [
    ("pipetting_station", [true, true, true]),
    ("plate_sealer", [true, true, true]),
    ("plate_reader", [true, true, true]),
    ("shaker", [false, true, false]),
];

/// How far above a pick or place the executor approaches from, mm.
const APPROACH: f64 = 50.0;
/// How far above a marker the camera looks from, mm.
const VIEW: f64 = 300.0;
/// The share of an arm's reach coherent targets stay within (the checker warns past 95 %).
const MARGIN: f64 = 0.9;

#[derive(Clone, Copy, Debug, PartialEq)]
enum GripKind {
    Fingers,
    Vacuum,
}

#[derive(Clone, Debug)]
struct ArmSpec {
    name: String,
    reach: f64,
    four_axis: bool,
    /// The arm's base in `world`: a position and a yaw.
    world_from_base: Isometry3<f64>,
    yaw: f64,
    gripper: Option<GripKind>,
    probe: bool,
    camera: Option<String>,
    /// The camera looks down when the tool is level (mounted `roll: 180 deg` on the tool).
    camera_down: bool,
}

/// A touch layout in the marker frame: the top face is z = 0, the front face y = -front, the
/// side face x = width + side; they meet at (width + side, -front, 0), the instrument frame.
#[derive(Clone, Copy, Debug)]
struct Layout {
    width: f64,
    depth: f64,
    height: f64,
    front: f64,
    side: f64,
}

impl Layout {
    fn faces(&self) -> [Vec<[f64; 3]>; 3] {
        let (w, d, h) = (self.width, self.depth, self.height);
        [
            vec![[10.0, 10.0, 0.0], [w - 10.0, 10.0, 0.0], [(w / 2.0).round(), d - 10.0, 0.0]],
            vec![[10.0, -self.front, -h], [w - 10.0, -self.front, -h]],
            vec![[w + self.side, (d / 2.0).round(), -h]],
        ]
    }

    /// Outward normals of the faces, in the marker frame.
    const NORMALS: [[f64; 3]; 3] = [[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]];

    fn corner(&self) -> Vector3<f64> {
        Vector3::new(self.width + self.side, -self.front, 0.0)
    }
}

#[derive(Clone, Debug)]
struct StationSpec {
    name: String,
    model: Option<&'static str>,
    /// receive, run, give.
    roles: [bool; 3],
    /// An action with no role (`wash`), if it has one.
    extra: Option<String>,
    dock: Option<String>,
    vl: Option<u32>,
    /// The instrument frame in `world` when docked.
    at: Option<Isometry3<f64>>,
    at_text: String,
    marker: Option<u32>,
    touch: Option<Layout>,
    /// In the instrument frame.
    handover: Option<Isometry3<f64>>,
    handover_text: String,
    tolerance: Option<String>,
}

impl StationSpec {
    fn world_from_marker(&self) -> Option<Isometry3<f64>> {
        let corner = self.touch.map(|l| l.corner()).unwrap_or_else(Vector3::zeros);
        Some(self.at? * Isometry3::translation(-corner.x, -corner.y, -corner.z))
    }

    fn world_handover(&self) -> Option<Isometry3<f64>> {
        Some(self.at? * self.handover?)
    }
}

#[derive(Clone, Debug)]
struct StorageSpec {
    name: String,
    /// Where an arm picks there, in `world`.
    world: Isometry3<f64>,
    text: String,
    holds: bool,
}

#[derive(Clone, Debug)]
struct ZoneSpec {
    name: String,
    camera: String,
    arm: String,
    bins: String,
    labels: Vec<String>,
}

#[derive(Clone, Debug, Default)]
struct Cell {
    base: Option<String>,
    arms: Vec<ArmSpec>,
    stations: Vec<StationSpec>,
    storage: Vec<StorageSpec>,
    zones: Vec<ZoneSpec>,
    lab_text: String,
    instruments: BTreeSet<&'static str>,
    arm_models: BTreeSet<&'static str>,
}

fn mm(v: f64) -> String {
    format!("{} mm", crate::units::format_float(v))
}

fn deg(v: f64) -> String {
    format!("{} deg", crate::units::format_float(v))
}

/// `pose(...)` with the non-zero parts.
fn pose_text(xyz: [f64; 3], rpy: [f64; 3]) -> String {
    let mut parts = Vec::new();
    for (name, v) in ["x", "y", "z"].iter().zip(xyz) {
        if v != 0.0 {
            parts.push(format!("{name}: {}", mm(v)));
        }
    }
    for (name, v) in ["roll", "pitch", "yaw"].iter().zip(rpy) {
        if v != 0.0 {
            parts.push(format!("{name}: {}", deg(v)));
        }
    }
    format!("pose({})", parts.join(", "))
}

fn iso(xyz: [f64; 3], rpy: [f64; 3]) -> Isometry3<f64> {
    crate::value::isometry(xyz[0], xyz[1], xyz[2], rpy[0], rpy[1], rpy[2])
}

/// How far a rotation tilts the z axis, degrees.
fn tilt(rotation: &UnitQuaternion<f64>) -> f64 {
    (rotation * Vector3::z()).z.clamp(-1.0, 1.0).acos().to_degrees()
}

// --- the model of what the protocol did ----------------------------------------------------------

#[derive(Clone, Debug, PartialEq)]
enum BaseAt {
    Unknown,
    Undocked,
    Dock(String),
}

/// What the generator knows at one point of the protocol, along the path it follows. What it
/// does not know (after a branch or inside a loop body) it re-establishes before it relies on.
#[derive(Clone, Debug)]
struct Model {
    base: BaseAt,
    /// Stations whose frames are known and fresh.
    fresh: BTreeSet<String>,
    /// What each arm holds; an arm absent from the map may hold anything.
    holds: BTreeMap<String, Option<String>>,
}

struct Gen {
    rng: Rng,
    seed: u64,
    cell: Cell,
    lines: Vec<String>,
    indent: usize,
    model: Model,
    /// The chance that a statement is written with a deliberate mistake.
    error_rate: f64,
    mistakes: usize,
    /// Statements left to write.
    budget: usize,
    next_item: usize,
    next_var: usize,
    params: Vec<(&'static str, &'static str)>,
}

impl Gen {
    fn new(seed: u64) -> Gen {
        let mut rng = Rng(seed ^ 0x5eed_1ab0_f10e);
        // Half the programs are meant to be coherent; the rest carry a mistake now and then.
        let error_rate = if rng.chance(0.5) { 0.0 } else { [0.02, 0.05, 0.1][rng.below(3)] };
        let budget = 6 + rng.below(30);
        Gen {
            rng,
            seed,
            cell: Cell::default(),
            lines: Vec::new(),
            indent: 1,
            model: Model { base: BaseAt::Undocked, fresh: BTreeSet::new(), holds: BTreeMap::new() },
            error_rate,
            mistakes: 0,
            budget,
            next_item: 0,
            next_var: 0,
            params: Vec::new(),
        }
    }

    fn mistake(&mut self) -> bool {
        if self.error_rate > 0.0 && self.rng.chance(self.error_rate) {
            self.mistakes += 1;
            true
        } else {
            false
        }
    }

    // --- writing statements ----------------------------------------------------------------------

    fn line(&mut self, text: impl Into<String>) {
        let text = text.into();
        self.lines.push(format!("{}{text}", "  ".repeat(self.indent)));
        self.budget = self.budget.saturating_sub(1);
    }

    fn open(&mut self, head: impl Into<String>) {
        self.line(format!("{} {{", head.into()));
        self.indent += 1;
    }

    fn close(&mut self, tail: &str) {
        self.indent -= 1;
        self.lines.push(format!("{}}}{tail}", "  ".repeat(self.indent)));
    }

    /// A statement that leaves the cell as it was whether it succeeds or fails (a move), now and
    /// then with a `recover` block of its own. A statement marked [`DYNAMIC`] keeps its line to
    /// itself: the formatter would move the comment into the block.
    fn step(&mut self, text: String) {
        if !self.rng.chance(0.1) || text.contains(DYNAMIC) {
            return self.line(text);
        }
        self.open(format!("{text} recover"));
        self.line("log \"the move stopped\"");
        self.close("");
    }

    /// `on failure retry N` now and then on a step that can fail.
    fn handler(&mut self) -> String {
        match self.rng.below(6) {
            0 => " on failure retry 1".to_string(),
            1 => format!(" on failure retry {}", 1 + self.rng.below(3)),
            _ => String::new(),
        }
    }

    fn item_name(&mut self) -> String {
        self.next_item += 1;
        format!("{}{}", ["plate", "p", "sample", "tube"][self.next_item % 4], self.next_item)
    }
}

#[cfg(test)]
mod tests {
    /// FNV-1a, 64 bits: a fixed, platform-independent hash of a text.
    fn fnv1a(text: &str) -> u64 {
        text.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3))
    }

    #[test]
    fn fnv1a_is_the_published_function() {
        // The FNV-1a test vectors of its authors (Fowler, Noll, Vo): "" and "a".
        assert_eq!(fnv1a(""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a("a"), 0xaf63_dc4c_8601_ec8c);
    }

    /// The generator's text for these seeds, with its length, hash and count of mistakes, as
    /// the generator wrote it when it was one file (measured on that code, before it was split
    /// into `cell`, `protocol` and `work`). A change of any draw, of the order of draws or of a
    /// written character changes the text. It is the text before the formatter, so that a change
    /// of the formatter's layout does not move these figures; `program` formats this text.
    #[test]
    fn the_same_seed_writes_the_same_program_as_before_the_split() {
        const PINNED: [(u64, usize, u64, usize); 10] = [
            (0, 2104, 0x1608_6a69_802e_0b61, 0),
            (1, 3784, 0x05e3_17da_1002_e6fb, 0),
            (2, 3075, 0xd930_41f9_d12c_8c7a, 0),
            (3, 2711, 0x798a_b9ce_19b6_484a, 4),
            (17, 2672, 0x8dd7_2acb_2e21_8c05, 1),
            (42, 4193, 0xc198_2e3b_1aaf_5da7, 7),
            (1000, 2202, 0xa941_1e73_4336_e0ac, 0),
            (99_999, 1965, 0x3f3e_6502_4f4a_8f16, 0),
            (123_456_789, 2568, 0x7754_cee7_f635_cf83, 5),
            (u64::MAX, 3092, 0xe521_17f1_e797_584e, 0),
        ];
        for (seed, length, hash, mistakes) in PINNED {
            let (text, made) = super::written(seed);
            assert_eq!((text.len(), fnv1a(&text), made), (length, hash, mistakes), "seed {seed}:\n{text}");
        }
    }

    #[test]
    fn a_program_is_the_formatted_written_text() {
        for seed in [0, 42, u64::MAX] {
            let (text, mistakes) = super::written(seed);
            let program = super::program(seed);
            assert_eq!(program.source, labflow_grammar::format::format(&text).expect("the generator writes what the formatter reads"));
            assert_eq!((program.seed, program.mistakes), (seed, mistakes));
        }
    }
}
