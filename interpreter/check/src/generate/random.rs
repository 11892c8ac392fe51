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

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write;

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
    let mut g = Gen::new(seed);
    g.cell();
    let protocol = g.protocol();
    let mut source = g.header();
    source.push_str(&protocol);
    // The formatter's text; a program it cannot format would be a generator bug, and is kept as
    // written so that the parse reports it.
    let source = labflow_grammar::format::format(&source).unwrap_or(source);
    Program { seed, source, mistakes: g.mistakes }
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
    Isometry3::from_parts(
        Translation3::new(xyz[0], xyz[1], xyz[2]),
        UnitQuaternion::from_euler_angles(rpy[0].to_radians(), rpy[1].to_radians(), rpy[2].to_radians()),
    )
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

    // --- the lab ---------------------------------------------------------------------------------

    fn cell(&mut self) {
        let mut text = String::new();
        let has_base = self.rng.chance(0.5);
        let n_arms = 1 + self.rng.below(3);
        let mut arm_lines = Vec::new();
        let mut camera_lines = Vec::new();
        for i in 0..n_arms {
            let (model, reach, four_axis) = ARM_MODELS[self.rng.below(ARM_MODELS.len())];
            let name = format!("r{}", i + 1);
            let spread = n_arms as f64 - 1.0;
            let xyz = [
                self.rng.whole(-150.0, 150.0),
                (i as f64 - spread / 2.0) * 500.0 + self.rng.whole(-100.0, 100.0),
                self.rng.whole(0.0, 60.0),
            ];
            let yaw = *self.rng.pick(&[0.0, 90.0, -90.0, 180.0, 45.0]).unwrap_or(&0.0);
            let gripper = if self.rng.chance(0.75) || i == 0 {
                Some(if self.rng.chance(0.35) { GripKind::Vacuum } else { GripKind::Fingers })
            } else {
                None
            };
            let probe = self.rng.chance(0.45);
            let camera = self.rng.chance(0.6).then(|| format!("cam{}", i + 1));
            let camera_down = four_axis || self.rng.chance(0.7);
            let mut fields = vec![format!("mount: {} in world", pose_text(xyz, [0.0, 0.0, yaw]))];
            match gripper {
                Some(GripKind::Fingers) => fields.push("gripper: fingers { open: 130 mm }".to_string()),
                Some(GripKind::Vacuum) => fields.push(format!("gripper: vacuum {{ output: {} }}", i + 1)),
                None => {}
            }
            if probe {
                fields.push("tool: probe { tip: 10 mm, stem: 30 mm }".to_string());
            }
            if let Some(camera) = &camera {
                fields.push(format!("camera: {camera}"));
                camera_lines.push(if camera_down {
                    format!("  camera {camera} {{ mount: pose(roll: 180 deg) in {name}.tool }}\n")
                } else {
                    format!("  camera {camera} {{ }}\n")
                });
            }
            arm_lines.push(format!("  arm {name}: {model} {{ {} }}\n", fields.join(", ")));
            self.cell.arm_models.insert(model);
            self.cell.arms.push(ArmSpec {
                name,
                reach,
                four_axis,
                world_from_base: iso(xyz, [0.0, 0.0, yaw]),
                yaw,
                gripper,
                probe,
                camera,
                camera_down,
            });
        }
        if has_base {
            let arms: Vec<String> = self.cell.arms.iter().map(|a| a.name.clone()).collect();
            text.push_str(&format!("  base mb: mir250 {{ arms: [{}] }}\n", arms.join(", ")));
            self.cell.base = Some("mb".to_string());
        }
        for line in arm_lines.iter().chain(&camera_lines) {
            text.push_str(line);
        }
        let n_stations = 1 + self.rng.below(6);
        let mut docks: Vec<String> = Vec::new();
        let mut marker_id = 10;
        for i in 0..n_stations {
            let station = self.station(i, has_base, &mut docks, &mut marker_id);
            text.push_str(&self.station_text(&station));
            self.cell.stations.push(station);
        }
        let n_storage = self.rng.below(3);
        for i in 0..n_storage {
            let storage = self.storage(i);
            text.push_str(&format!(
                "  storage {} {{ at: {}{} }}\n",
                storage.name,
                storage.text,
                if storage.holds { ", holds: 5 of microplate_96" } else { "" }
            ));
            self.cell.storage.push(storage);
        }
        // A zone of QR-labelled parts, watched by an arm's camera and picked by the same arm.
        let candidates: Vec<usize> =
            (0..self.cell.arms.len()).filter(|&i| self.cell.arms[i].camera.is_some() && self.cell.arms[i].gripper.is_some()).collect();
        if let Some(&i) = self.rng.pick(&candidates) {
            if self.rng.chance(0.35) {
                let arm = self.cell.arms[i].clone();
                let r = arm.reach;
                // Parts lie within ±150 × ±90 mm of the observation point: keep them in reach.
                let d = self.rng.whole(0.25 * r, (MARGIN * r - 180.0).max(0.25 * r));
                let angle = self.rng.whole(-60.0, 60.0).to_radians();
                let (x, y) = ((d * angle.cos()).round(), (d * angle.sin()).round());
                let camera = arm.camera.clone().unwrap_or_default();
                text.push_str(&format!(
                    "  zone table{} {{ camera: {camera}, observe: {} in {}.base, pick_z: 22 mm }}\n",
                    i + 1,
                    pose_text([x, y, 200.0], [0.0, 0.0, 0.0]),
                    arm.name
                ));
                let labels: Vec<String> = ["A", "B", "C"][..1 + self.rng.below(3)].iter().map(|s| s.to_string()).collect();
                let mut bins = Vec::new();
                for (k, label) in labels.iter().enumerate() {
                    let a = (90.0 + 30.0 * k as f64).to_radians() * if k % 2 == 0 { 1.0 } else { -1.0 };
                    let d = 0.6 * r;
                    bins.push(format!(
                        "\"{label}\": {} in {}.base",
                        pose_text([(d * a.cos()).round(), (d * a.sin()).round(), 60.0], [0.0; 3]),
                        arm.name
                    ));
                }
                text.push_str(&format!("  bins drop{} {{ {} }}\n", i + 1, bins.join(", ")));
                self.cell.zones.push(ZoneSpec {
                    name: format!("table{}", i + 1),
                    camera,
                    arm: arm.name.clone(),
                    bins: format!("drop{}", i + 1),
                    labels,
                });
            }
        }
        self.cell.lab_text = text;
    }

    /// An arm with a gripper, to place things for.
    fn some_gripper_arm(&mut self) -> Option<ArmSpec> {
        let grippers: Vec<ArmSpec> = self.cell.arms.iter().filter(|a| a.gripper.is_some()).cloned().collect();
        self.rng.pick(&grippers).cloned().or_else(|| self.cell.arms.first().cloned())
    }

    /// A point in front of an arm, at a share of its reach, in `world`.
    fn point_near(&mut self, arm: &ArmSpec, lo: f64, hi: f64, z: (f64, f64)) -> Point3<f64> {
        let d = self.rng.whole(lo * arm.reach, hi * arm.reach);
        let angle = self.rng.whole(-80.0, 80.0).to_radians();
        let local = Point3::new(d * angle.cos(), d * angle.sin(), self.rng.whole(z.0, z.1));
        let p = arm.world_from_base * local;
        Point3::new(p.x.round(), p.y.round(), p.z.round())
    }

    fn station(&mut self, i: usize, has_base: bool, docks: &mut Vec<String>, marker_id: &mut u32) -> StationSpec {
        let name = format!("s{}", i + 1);
        let (model, roles, extra) = if self.rng.chance(0.7) {
            let (model, roles) = INSTRUMENTS[self.rng.below(INSTRUMENTS.len())];
            (Some(model), roles, None)
        } else {
            let mut roles = [self.rng.chance(0.7), self.rng.chance(0.8), self.rng.chance(0.7)];
            if roles == [false; 3] {
                roles[1] = true;
            }
            (None, roles, self.rng.chance(0.4).then(|| "wash".to_string()))
        };
        if let Some(model) = model {
            self.cell.instruments.insert(model);
        }
        let dock = if has_base {
            if !docks.is_empty() && self.rng.chance(0.25) {
                self.rng.pick(docks).cloned()
            } else if self.rng.chance(0.95) {
                let d = format!("d{}", docks.len() + 1);
                docks.push(d.clone());
                Some(d)
            } else {
                None
            }
        } else {
            None
        };
        let vl = (has_base && self.rng.chance(0.5)).then_some(i as u32 + 1);
        let marker = self.rng.chance(0.8).then(|| {
            *marker_id += 1;
            *marker_id
        });
        let touch = (marker.is_some() && self.rng.chance(0.5)).then(|| Layout {
            width: self.rng.whole(70.0, 120.0),
            depth: self.rng.whole(60.0, 100.0),
            height: self.rng.whole(15.0, 30.0),
            front: self.rng.whole(3.0, 8.0),
            side: self.rng.whole(3.0, 8.0),
        });
        // The handover in the instrument frame, and the instrument placed so that the handover
        // is in front of an arm with a gripper.
        let level = self.cell.arms.iter().any(|a| a.four_axis && a.gripper.is_some()) || self.rng.chance(0.4);
        let h_xyz = [self.rng.whole(-130.0, -40.0), self.rng.whole(-160.0, 60.0), self.rng.whole(5.0, 30.0)];
        let h_rpy = [if level { 0.0 } else { 180.0 }, 0.0, 0.0];
        let handover = self.rng.chance(0.95).then(|| iso(h_xyz, h_rpy));
        let yaw = self.rng.whole(-180.0, 180.0);
        let arm = self.some_gripper_arm();
        // Instruments that stand in the cell at once (on one dock, or in a cell without a base)
        // are kept apart, so that a probe touching one never meets another.
        let together: Vec<Vector3<f64>> = self
            .cell
            .stations
            .iter()
            .filter(|s| !has_base || s.dock.is_none() || s.dock == dock || dock.is_none())
            .filter_map(|s| s.at.map(|a| a.translation.vector))
            .collect();
        let at = if self.rng.chance(0.9) {
            arm.and_then(|arm| {
                (0..20).find_map(|_| {
                    let h_world = self.point_near(&arm, 0.4, 0.75, (-20.0, 150.0));
                    let rotation = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw.to_radians());
                    let offset = rotation * Vector3::new(h_xyz[0], h_xyz[1], h_xyz[2]);
                    let p = h_world.coords - offset;
                    let p = Vector3::new(p.x.round(), p.y.round(), p.z.round());
                    together.iter().all(|q| (q - p).norm() >= 350.0).then_some([p.x, p.y, p.z])
                })
            })
        } else {
            None
        };
        let tolerance = self.rng.chance(0.3).then(|| ["1.5 mm, 0.5 deg", "2 mm", "1 mm, 1 deg"][self.rng.below(3)].to_string());
        StationSpec {
            name,
            model,
            roles,
            extra,
            dock,
            vl,
            at: at.map(|p| iso(p, [0.0, 0.0, yaw])),
            at_text: at.map(|p| format!("{} in world", pose_text(p, [0.0, 0.0, yaw]))).unwrap_or_default(),
            marker,
            touch,
            handover,
            handover_text: format!("{} in inst", pose_text(h_xyz, h_rpy)),
            tolerance,
        }
    }

    fn station_text(&self, s: &StationSpec) -> String {
        let mut fields = Vec::new();
        if let Some(dock) = &s.dock {
            fields.push(format!("dock: \"{dock}\""));
        }
        if let Some(vl) = s.vl {
            fields.push(format!("vl_marker: {vl}"));
        }
        if s.at.is_some() {
            fields.push(format!("at: {}", s.at_text));
        }
        if let Some(id) = s.marker {
            fields.push(format!("marker: aruco(id: {id}, size: 30 mm, dict: \"4x4_50\")"));
        }
        if let Some(layout) = &s.touch {
            let faces = layout.faces();
            let points = |face: &Vec<[f64; 3]>| -> String {
                face.iter().map(|p| format!("({}, {}, {}) mm", p[0], p[1], p[2])).collect::<Vec<_>>().join(", ")
            };
            fields.push(format!(
                "touch in marker {{ top: {}\n front: {}\n side: {} }}",
                points(&faces[0]),
                points(&faces[1]),
                points(&faces[2])
            ));
        }
        if s.handover.is_some() {
            fields.push(format!("handover: {}", s.handover_text));
        }
        if let Some(t) = &s.tolerance {
            fields.push(format!("tolerance: {t}"));
        }
        if s.model.is_none() {
            for (role, name) in s.roles.iter().zip(["receive", "run", "give"]) {
                if *role {
                    fields.push(format!("action {name} takes {} s", 5 + self.seed % 20));
                }
            }
        }
        if let Some(extra) = &s.extra {
            fields.push(format!("action {extra} takes 3 s"));
        }
        let model = s.model.map(|m| format!(": {m}")).unwrap_or_default();
        format!("  station {}{model} {{\n    {}\n  }}\n", s.name, fields.join("\n    "))
    }

    fn storage(&mut self, i: usize) -> StorageSpec {
        let name = format!("rack{}", i + 1);
        let arm = self.some_gripper_arm();
        let level = self.cell.arms.iter().any(|a| a.four_axis && a.gripper.is_some()) || self.rng.chance(0.5);
        let rpy = [if level { 0.0 } else { 180.0 }, 0.0, self.rng.whole(-90.0, 90.0)];
        let holds = self.rng.chance(0.7);
        match arm {
            Some(arm) if self.rng.chance(0.3) => {
                // In the arm's own base frame.
                let d = self.rng.whole(0.4 * arm.reach, 0.75 * arm.reach);
                let a = self.rng.whole(-70.0, 70.0).to_radians();
                let local = [(d * a.cos()).round(), (d * a.sin()).round(), self.rng.whole(0.0, 150.0)];
                StorageSpec {
                    name,
                    world: arm.world_from_base * iso(local, rpy),
                    text: format!("{} in {}.base", pose_text(local, rpy), arm.name),
                    holds,
                }
            }
            Some(arm) => {
                let p = self.point_near(&arm, 0.4, 0.75, (0.0, 150.0));
                let xyz = [p.x, p.y, p.z];
                StorageSpec { name, world: iso(xyz, rpy), text: format!("{} in world", pose_text(xyz, rpy)), holds }
            }
            None => StorageSpec {
                name,
                world: iso([300.0, 0.0, 100.0], rpy),
                text: format!("{} in world", pose_text([300.0, 0.0, 100.0], rpy)),
                holds,
            },
        }
    }

    fn header(&self) -> String {
        let mut text = String::from("use std::labware::microplate_96\n");
        let arms: Vec<&str> = self.cell.arm_models.iter().copied().collect();
        let _ = writeln!(text, "use std::arms::{{{}}}", arms.join(", "));
        if self.cell.base.is_some() {
            text.push_str("use std::bases::mir250\n");
        }
        if !self.cell.instruments.is_empty() {
            let instruments: Vec<&str> = self.cell.instruments.iter().copied().collect();
            let _ = writeln!(text, "use std::instruments::{{{}}}", instruments.join(", "));
        }
        let _ = write!(text, "\nlab cell{} {{\n{}}}\n\n", self.seed % 1000, self.cell.lab_text);
        text
    }

    // --- reach, as the generator sees it ---------------------------------------------------------

    /// Whether an arm reaches a world point comfortably.
    fn reaches(&self, arm: &ArmSpec, p: &Point3<f64>) -> bool {
        (arm.world_from_base.inverse() * p).coords.norm() <= MARGIN * arm.reach
    }

    /// Whether an arm can pick or place at a world pose: it and the approach above it in reach,
    /// and level for a 4-axis arm.
    fn can_handle(&self, arm: &ArmSpec, target: &Isometry3<f64>) -> bool {
        let p = Point3::from(target.translation.vector);
        let above = p + Vector3::new(0.0, 0.0, APPROACH);
        self.reaches(arm, &p) && self.reaches(arm, &above) && (!arm.four_axis || tilt(&target.rotation) < 1e-6)
    }

    /// Whether an arm can look at a station's marker from above with its camera.
    fn can_see(&self, arm: &ArmSpec, station: &StationSpec) -> bool {
        let Some(marker) = station.world_from_marker() else { return arm.camera.is_some() };
        let above = Point3::from(marker.translation.vector) + Vector3::new(0.0, 0.0, VIEW);
        arm.camera.is_some() && self.reaches(arm, &above) && (!arm.four_axis || arm.camera_down)
    }

    /// Whether an arm's probe reaches every start and end of a station's touches.
    fn can_touch(&self, arm: &ArmSpec, station: &StationSpec) -> bool {
        let (Some(layout), Some(marker)) = (station.touch, station.world_from_marker()) else { return false };
        arm.probe
            && layout.faces().iter().zip(Layout::NORMALS).all(|(face, n)| {
                face.iter().all(|p| {
                    let n = Vector3::from(n);
                    let p = Vector3::from(*p);
                    [p + n * 15.0, p - n * 15.0].iter().all(|q| self.reaches(arm, &(marker * Point3::from(*q))))
                })
            })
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

    // --- the protocol ----------------------------------------------------------------------------

    fn protocol(&mut self) -> String {
        if self.rng.chance(0.5) {
            self.params.push(("n", "count = 2"));
        }
        if self.rng.chance(0.3) {
            self.params.push(("settle", "duration = 1 s"));
        }
        for arm in self.cell.arms.clone() {
            self.model.holds.insert(arm.name.clone(), None);
        }
        let wrap = self.rng.chance(0.25);
        if wrap {
            self.open("repeat 1");
        }
        // Every unit writes a line or more nearly always; the count only bounds a cell in which
        // few units apply.
        for _ in 0..500 {
            if self.budget == 0 {
                break;
            }
            self.unit(0);
        }
        if wrap {
            self.close(" recover {");
            self.indent += 1;
            self.line("log \"the run stopped\"");
            self.close("");
        }
        let params: Vec<String> = self.params.iter().map(|(n, t)| format!("{n}: {t}")).collect();
        let mut text = format!("protocol run({}) {{\n", params.join(", "));
        for line in &self.lines {
            text.push_str(line);
            text.push('\n');
        }
        text.push_str("}\n");
        text
    }

    /// One unit of work, which leaves what the arms hold and the instruments as it found them.
    fn unit(&mut self, depth: usize) {
        let roll = self.rng.below(100);
        match roll {
            0..=17 => self.transfer(depth),
            18..=37 => self.cycle(),
            38..=47 => self.station_move(),
            48..=59 => self.misc(),
            60..=67 if depth < 3 => self.repeat(depth),
            68..=74 if depth < 3 => self.for_stations(),
            75..=82 if depth < 3 => self.branch(depth),
            83..=87 => self.grip_release(),
            88..=92 => self.scan(),
            93..=96 => self.world_move(),
            _ => self.misc(),
        }
    }

    /// A block that may run several times or not at all: what it relies on, it establishes.
    fn block(&mut self, depth: usize) {
        let before = self.model.clone();
        self.model.base = BaseAt::Unknown;
        self.model.fresh.clear();
        let n = 1 + self.rng.below(3);
        let budget = self.budget;
        self.budget = n.min(budget.max(1));
        for _ in 0..n {
            if self.budget == 0 {
                break;
            }
            self.unit(depth + 1);
        }
        self.budget = budget.saturating_sub(n);
        // Afterwards: where the base is and what is fresh may differ by path.
        self.model = Model { base: BaseAt::Unknown, fresh: BTreeSet::new(), holds: before.holds };
    }

    fn repeat(&mut self, depth: usize) {
        let count = match self.rng.below(4) {
            0 if self.params.iter().any(|(n, _)| *n == "n") => "n".to_string(),
            _ => (1 + self.rng.below(3)).to_string(),
        };
        let count = if self.mistake() { ["n + 1 s", "0 - 1", "2.5"][self.rng.below(3)].to_string() } else { count };
        self.open(format!("repeat {count}"));
        self.block(depth);
        if self.rng.chance(0.3) {
            self.close(" recover {");
            self.indent += 1;
            self.line("log \"recovered\"");
            self.close("");
        } else {
            self.close("");
        }
    }

    fn branch(&mut self, depth: usize) {
        let mut conditions = vec!["true".to_string(), "false".to_string(), "1 < 2".to_string(), "2 mm > 1 mm".to_string()];
        if self.params.iter().any(|(n, _)| *n == "n") {
            conditions.push("n > 1".to_string());
            conditions.push("n == 2 and true".to_string());
        }
        if self.params.iter().any(|(n, _)| *n == "settle") {
            conditions.push("settle < 2 s".to_string());
        }
        let mut cond = self.rng.pick(&conditions).cloned().unwrap_or_else(|| "true".to_string());
        if self.mistake() {
            cond = ["1 mm < 2 s", "\"yes\"", "3"][self.rng.below(3)].to_string();
        }
        self.open(format!("if {cond}"));
        self.block(depth);
        if self.rng.chance(0.6) {
            self.close(" else {");
            self.indent += 1;
            self.block(depth);
            self.close("");
        } else {
            self.close("");
        }
    }

    fn misc(&mut self) {
        match self.rng.below(5) {
            0 => {
                let d = if self.params.iter().any(|(n, _)| *n == "settle") && self.rng.chance(0.5) {
                    "settle + 500 ms".to_string()
                } else {
                    ["1 s", "500 ms", "2 min", "0 s"][self.rng.below(4)].to_string()
                };
                let d = if self.mistake() { ["5 mm", "-1 s", "3", "10000 h"][self.rng.below(4)].to_string() } else { d };
                self.line(format!("wait {d}"));
            }
            1 => {
                let n = self.rng.below(10);
                self.line(format!("log \"step\", {n}"));
            }
            2 => {
                self.next_var += 1;
                let v = self.next_var;
                let value = if self.mistake() { "2 mm + 3 s".to_string() } else { format!("{} mm + {} cm", v, v % 3) };
                self.line(format!("let l{v} = {value}"));
                self.line(format!("log \"length\", l{v}"));
            }
            3 => {
                let cond = if self.mistake() { "1 mm < 2 s" } else { "1 < 2" };
                self.line(format!("assert {cond}, \"arithmetic\""));
            }
            _ => self.world_move(),
        }
    }

    /// A target pose for an arm's move: in `world`, its base, another arm's base or tool.
    fn world_move(&mut self) {
        let Some(arm) = self.rng.pick(&self.cell.arms).cloned() else { return };
        let speed = match self.rng.below(5) {
            0 => " speed 100 mm/s".to_string(),
            1 => " speed 25 cm/s".to_string(),
            _ => String::new(),
        };
        let speed = if self.mistake() { [" speed 5 m/s", " speed 5 s", " speed 0 mm/s"][self.rng.below(3)].to_string() } else { speed };
        let level = [0.0, 0.0, *self.rng.pick(&[0.0, 90.0, -45.0]).unwrap_or(&0.0)];
        let tilted = [180.0, 0.0, 0.0];
        let rpy = if arm.four_axis || self.rng.chance(0.5) { level } else { tilted };
        let rpy = if arm.four_axis && self.mistake() { tilted } else { rpy };
        let choice = self.rng.below(6);
        let choice = if choice == 5 && self.cell.storage.is_empty() { 0 } else { choice };
        match choice {
            0 | 1 => {
                // In world, in reach (or far out of it, as a mistake).
                let p = if self.mistake() {
                    self.point_near(&arm, 1.3, 1.6, (0.0, 100.0))
                } else {
                    self.point_near(&arm, 0.3, 0.8, (0.0, 200.0))
                };
                self.step(format!("move {} to {} in world{speed}", arm.name, pose_text([p.x, p.y, p.z], rpy)));
            }
            2 => {
                let d = self.rng.whole(0.3 * arm.reach, 0.8 * arm.reach);
                let a = self.rng.whole(-90.0, 90.0).to_radians();
                let local = [(d * a.cos()).round(), (d * a.sin()).round(), self.rng.whole(0.0, 200.0)];
                self.step(format!("move {} to {} in {}.base{speed}", arm.name, pose_text(local, rpy), arm.name));
            }
            3 => {
                // In another arm's base frame: a world point expressed there.
                let Some(other) = self.rng.pick(&self.cell.arms).cloned() else { return };
                let p = self.point_near(&arm, 0.3, 0.8, (0.0, 200.0));
                let local = other.world_from_base.inverse() * p;
                let r = UnitQuaternion::from_euler_angles(rpy[0].to_radians(), 0.0, (rpy[2] - other.yaw).to_radians());
                let (roll, _, yaw) = r.euler_angles();
                let local_rpy = [roll.to_degrees().round(), 0.0, yaw.to_degrees().round()];
                self.step(format!(
                    "move {} to {} in {}.base{speed}",
                    arm.name,
                    pose_text([local.x.round(), local.y.round(), local.z.round()], local_rpy),
                    other.name
                ));
            }
            5 => {
                // Above a storage, along its own axes (down its z when it is turned over).
                let Some(storage) = self.rng.pick(&self.cell.storage).cloned() else { return };
                let up = if tilt(&storage.world.rotation) > 90.0 { -60.0 } else { 60.0 };
                let target = storage.world * Isometry3::translation(0.0, 0.0, up);
                let ok = self.reaches(&arm, &Point3::from(target.translation.vector)) && (!arm.four_axis || tilt(&target.rotation) < 1e-6);
                if ok || self.rng.chance(0.1) {
                    self.step(format!("move {} to {}.at + offset(z: {}){speed}", arm.name, storage.name, mm(up)));
                }
            }
            _ => {
                // Relative to an arm's tool: where that is, only the run knows.
                let Some(other) = self.rng.pick(&self.cell.arms).cloned() else { return };
                let offset = [0.0, 0.0, self.rng.whole(-40.0, 40.0)];
                let frame = if other.camera.is_some() && self.rng.chance(0.3) {
                    other.camera.clone().unwrap_or_default()
                } else {
                    format!("{}.tool", other.name)
                };
                self.step(format!("move {} to {} in {frame}{speed}  {DYNAMIC}", arm.name, pose_text(offset, [0.0; 3])));
            }
        }
    }

    /// Drives to a station (when the cell has a base) and localizes it, if it is not already
    /// fresh. Returns whether the station's frames are known afterwards.
    fn reach_station(&mut self, station: &StationSpec) -> bool {
        let needs_drive = self.cell.base.is_some() && station.dock.is_some();
        let docked = match &self.model.base {
            BaseAt::Dock(d) => Some(d) == station.dock.as_ref(),
            _ => false,
        };
        if self.model.fresh.contains(&station.name) && (docked || !needs_drive) {
            return true;
        }
        if self.mistake() {
            // Used without a (fresh) localization.
            return true;
        }
        if needs_drive && (!docked || self.rng.chance(0.2)) && !self.mistake() {
            let h = self.handler();
            self.line(format!("goto {}{h}", station.name));
            self.model.base = BaseAt::Dock(station.dock.clone().unwrap_or_default());
            self.model.fresh.clear();
        } else if self.cell.base.is_some() && station.dock.is_none() && self.mistake() {
            self.line(format!("goto {}", station.name));
        }
        let Some(strategy) = self.strategy(station) else { return false };
        let h = self.handler();
        let dynamic = if station.at.is_none() { format!("  {DYNAMIC}") } else { String::new() };
        self.line(format!("localize {} using {strategy}{h}{dynamic}", station.name));
        self.model.fresh.insert(station.name.clone());
        true
    }

    /// A localization strategy the station and the cell allow, with its arm: `cv with r1`.
    fn strategy(&mut self, station: &StationSpec) -> Option<String> {
        let careful = !self.rng.chance(0.1);
        let arms = self.cell.arms.clone();
        let seeing: Vec<&ArmSpec> = arms.iter().filter(|a| if careful { self.can_see(a, station) } else { a.camera.is_some() }).collect();
        let touching: Vec<&ArmSpec> = arms.iter().filter(|a| if careful { self.can_touch(a, station) } else { a.probe }).collect();
        let mut options: Vec<String> = Vec::new();
        let vl = self.cell.base.is_some() && station.vl.is_some() && station.at.is_some() && station.dock.is_some();
        if vl {
            options.push("vl".to_string());
        }
        if station.marker.is_some() {
            for a in &seeing {
                options.push(format!("cv with {}", a.name));
                if station.touch.is_some() && touching.iter().any(|t| t.name == a.name) {
                    options.push(format!("cv + touch with {}", a.name));
                }
            }
        }
        if vl && station.touch.is_some() {
            for a in &touching {
                options.push(format!("vl + touch with {}", a.name));
            }
        }
        if self.mistake() {
            let any = self.rng.pick(&arms).map(|a| a.name.clone()).unwrap_or_default();
            return Some(format!("{}{any}", ["touch with ", "cv + vl with ", "cv with ", "vl + touch with "][self.rng.below(4)]));
        }
        self.rng.pick(&options).cloned()
    }

    /// Arms that can pick and place at a world pose.
    fn handlers(&self, target: &Isometry3<f64>) -> Vec<ArmSpec> {
        self.cell.arms.iter().filter(|a| a.gripper.is_some() && self.can_handle(a, target)).cloned().collect()
    }

    /// Where an item can be picked from: a storage the arm reaches, else a grip where it is.
    fn source_for(&mut self, arm: &ArmSpec) -> Option<StorageSpec> {
        let storage: Vec<StorageSpec> = self.cell.storage.iter().filter(|s| self.can_handle(arm, &s.world)).cloned().collect();
        self.rng.pick(&storage).cloned()
    }

    /// Takes an item into an empty gripper: from storage, or a grip where the arm is.
    fn take(&mut self, arm: &ArmSpec, item: &str) {
        let mistake = self.mistake();
        let labware = if mistake && self.rng.chance(0.3) { "microplate_1536" } else { "microplate_96" };
        let h = self.handler();
        match self.source_for(arm) {
            Some(storage) => self.line(format!("pick {item}: {labware} from {} with {}{h}", storage.name, arm.name)),
            None => self.line(format!("grip {item}: {labware} with {}{h}", arm.name)),
        }
        if mistake && self.rng.chance(0.5) {
            // Into a full gripper.
            self.line(format!(
                "pick other{}: microplate_96 from {} with {}",
                self.next_item,
                self.cell.storage.first().map_or("rack1", |s| s.name.as_str()),
                arm.name
            ));
        }
        self.model.holds.insert(arm.name.clone(), Some(item.to_string()));
    }

    /// Puts an item back: into storage, or releases it where the arm is.
    fn put_back(&mut self, arm: &ArmSpec, item: &str) {
        let named = if self.mistake() { "ghost".to_string() } else { item.to_string() };
        match self.source_for(arm) {
            Some(storage) => self.line(format!("place {named} at {} with {}", storage.name, arm.name)),
            None => self.line(format!("release {named} with {}", arm.name)),
        }
        if self.mistake() {
            // Again, from an empty gripper.
            self.line(format!("release with {}", arm.name));
        }
        self.model.holds.insert(arm.name.clone(), None);
    }

    /// Pick an item, do something else, put it down.
    fn transfer(&mut self, depth: usize) {
        let arms: Vec<ArmSpec> =
            self.cell.arms.iter().filter(|a| a.gripper.is_some() && self.model.holds.get(&a.name) == Some(&None)).cloned().collect();
        let Some(arm) = self.rng.pick(&arms).cloned() else { return self.misc() };
        let item = self.item_name();
        self.take(&arm, &item);
        if self.rng.chance(0.5) && self.budget > 0 {
            self.unit(depth + 1);
        }
        // Down at a world pose in reach, or back.
        if self.rng.chance(0.3) {
            let p = self.point_near(&arm, 0.35, 0.75, (0.0, 150.0));
            let rpy = if arm.four_axis { [0.0; 3] } else { [180.0, 0.0, 0.0] };
            self.next_var += 1;
            let v = self.next_var;
            self.line(format!("let spot{v} = {} in world", pose_text([p.x, p.y, p.z], rpy)));
            let named = if self.mistake() { "ghost".to_string() } else { item.clone() };
            self.line(format!("place {named} at spot{v} with {}", arm.name));
            self.model.holds.insert(arm.name.clone(), None);
        } else if self.model.holds.get(&arm.name) == Some(&Some(item.clone())) {
            self.put_back(&arm, &item);
        }
    }

    /// Grip and release without moving: a named or unnamed item.
    fn grip_release(&mut self) {
        let arms: Vec<ArmSpec> =
            self.cell.arms.iter().filter(|a| a.gripper.is_some() && self.model.holds.get(&a.name) == Some(&None)).cloned().collect();
        let Some(arm) = self.rng.pick(&arms).cloned() else { return self.misc() };
        if self.rng.chance(0.5) {
            let item = self.item_name();
            self.line(format!("grip {item} with {}", arm.name));
            let named = if self.mistake() { "other" } else { item.as_str() };
            self.line(format!("release {named} with {}", arm.name));
        } else {
            self.line(format!("grip with {}", arm.name));
            self.line(format!("release with {}", arm.name));
        }
    }

    /// Moves an arm in a station's frames: drive and localize first.
    fn station_move(&mut self) {
        let Some(station) = self.rng.pick(&self.cell.stations).cloned() else { return self.misc() };
        let Some(arm) = self.rng.pick(&self.cell.arms).cloned() else { return };
        if !self.reach_station(&station) {
            return;
        }
        let dynamic = if station.at.is_none() { format!("  {DYNAMIC}") } else { String::new() };
        let frame = if self.rng.chance(0.7) { "inst" } else { "marker" };
        // 60 mm above the handover (or the instrument frame's origin), in that frame.
        let handover = station.handover.unwrap_or_else(Isometry3::identity);
        let corner = station.touch.map(|l| l.corner()).unwrap_or_else(Vector3::zeros);
        let in_frame = match frame {
            "inst" => handover,
            _ => Isometry3::translation(corner.x, corner.y, corner.z) * handover,
        };
        let in_frame = Isometry3::translation(0.0, 0.0, 60.0) * in_frame;
        let frame_world = match frame {
            "inst" => station.at,
            _ => station.world_from_marker(),
        };
        let world = frame_world.map(|f| f * in_frame);
        let ok =
            world.is_none_or(|w| self.reaches(&arm, &Point3::from(w.translation.vector)) && (!arm.four_axis || tilt(&w.rotation) < 1e-6));
        if !ok && !self.rng.chance(0.1) {
            return;
        }
        let t = in_frame.translation.vector;
        let (roll, pitch, yaw) = in_frame.rotation.euler_angles();
        let xyz = [t.x.round(), t.y.round(), t.z.round()];
        let rpy = [roll.to_degrees().round(), pitch.to_degrees().round(), yaw.to_degrees().round()];
        let h = self.handler();
        self.step(format!("move {} to {} in {}.{frame}{h}{dynamic}", arm.name, pose_text(xyz, rpy), station.name));
    }

    /// One station's cycle with an item: receive, place, run, give, pick, as its actions allow.
    fn station_cycle(&mut self, station: &str, roles: [bool; 3], extra: bool, arm: &ArmSpec, item: &str, dynamic: &str) {
        let [receive, run, give] = roles;
        let skip = |g: &mut Gen| g.mistake();
        if receive && !skip(self) {
            self.line(format!("{station}.receive"));
        }
        let target = match self.rng.below(4) {
            0 => station.to_string(),
            1 => format!("{station}.handover + offset(z: 2 mm)"),
            _ => format!("{station}.handover"),
        };
        let h = self.handler();
        let named = if self.mistake() { "ghost" } else { item };
        self.line(format!("place {named} at {target} with {}{h}{dynamic}", arm.name));
        if extra && self.rng.chance(0.5) {
            self.line(format!("{station}.wash"));
        }
        if run && !skip(self) {
            let h = if self.rng.chance(0.3) { " on failure retry 1" } else { "" };
            self.line(format!("{station}.run{h}"));
        }
        if self.mistake() {
            self.line(format!("{station}.run"));
        }
        if give && !skip(self) {
            self.line(format!("{station}.give"));
        }
        let h = self.handler();
        self.line(format!("pick {item} from {station}.handover with {}{h}{dynamic}", arm.name));
    }

    /// A station visited with an item: drive, localize, then its cycle.
    fn cycle(&mut self) {
        let stations: Vec<StationSpec> = self.cell.stations.iter().filter(|s| s.handover.is_some()).cloned().collect();
        let Some(station) = self.rng.pick(&stations).cloned() else { return self.misc() };
        let candidates: Vec<ArmSpec> = match station.world_handover() {
            Some(h) => self.handlers(&h),
            None => self.cell.arms.iter().filter(|a| a.gripper.is_some()).cloned().collect(),
        };
        let free: Vec<ArmSpec> = candidates.into_iter().filter(|a| self.model.holds.get(&a.name) == Some(&None)).collect();
        let Some(arm) = self.rng.pick(&free).cloned() else { return self.misc() };
        let item = self.item_name();
        self.take(&arm, &item);
        if !self.reach_station(&station) {
            self.put_back(&arm, &item);
            return;
        }
        let dynamic = if station.at.is_none() { format!("  {DYNAMIC}") } else { String::new() };
        self.station_cycle(&station.name, station.roles, station.extra.is_some(), &arm, &item, &dynamic);
        // The base may have to drive back to the storage's side: storage rides on the base.
        self.put_back(&arm, &item);
    }

    /// `for s in [stations] { ... }` over stations alike enough for one body.
    fn for_stations(&mut self) {
        let first = self.rng.pick(&self.cell.stations).cloned();
        let Some(first) = first else { return self.misc() };
        let same: Vec<StationSpec> = self
            .cell
            .stations
            .iter()
            .filter(|s| {
                s.roles == first.roles
                    && s.handover.is_some() == first.handover.is_some()
                    && s.dock.is_some() == first.dock.is_some()
                    && s.marker.is_some() == first.marker.is_some()
            })
            .cloned()
            .collect();
        let mut list: Vec<StationSpec> = same.into_iter().filter(|_| self.rng.chance(0.7)).collect();
        if list.is_empty() {
            list.push(first.clone());
        }
        let names: Vec<String> = list.iter().map(|s| s.name.clone()).collect();
        // A strategy every listed station allows, with an arm that can see (and touch) them all.
        let arms = self.cell.arms.clone();
        let mut strategies = Vec::new();
        if list.iter().all(|s| s.marker.is_some()) {
            for a in &arms {
                if list.iter().all(|s| self.can_see(a, s)) {
                    strategies.push(format!("cv with {}", a.name));
                    if list.iter().all(|s| self.can_touch(a, s)) {
                        strategies.push(format!("cv + touch with {}", a.name));
                    }
                }
            }
        }
        if self.cell.base.is_some() && list.iter().all(|s| s.vl.is_some() && s.at.is_some() && s.dock.is_some()) {
            strategies.push("vl".to_string());
        }
        let Some(strategy) = self.rng.pick(&strategies).cloned() else { return self.misc() };
        let dynamic = if list.iter().any(|s| s.at.is_none()) { format!("  {DYNAMIC}") } else { String::new() };
        // An arm that reaches every handover.
        let handler: Option<ArmSpec> = if first.handover.is_some() {
            let ok: Vec<ArmSpec> = arms
                .iter()
                .filter(|a| {
                    a.gripper.is_some()
                        && self.model.holds.get(&a.name) == Some(&None)
                        && list.iter().all(|s| s.world_handover().is_none_or(|h| self.can_handle(a, &h)))
                })
                .cloned()
                .collect();
            self.rng.pick(&ok).cloned()
        } else {
            None
        };
        let item = handler.as_ref().map(|_| self.item_name());
        if let (Some(arm), Some(item)) = (&handler, &item) {
            self.take(arm, item);
        }
        self.open(format!("for s in [{}]", names.join(", ")));
        if self.cell.base.is_some() && first.dock.is_some() {
            let h = self.handler();
            self.line(format!("goto s{h}"));
        }
        let h = self.handler();
        self.line(format!("localize s using {strategy}{h}{dynamic}"));
        match (&handler, &item) {
            (Some(arm), Some(item)) => {
                let arm = arm.clone();
                let item = item.clone();
                self.station_cycle("s", first.roles, false, &arm, &item, &dynamic);
            }
            _ => self.line("log \"localized\", s"),
        }
        self.close("");
        self.model.base = BaseAt::Unknown;
        self.model.fresh.clear();
        if let (Some(arm), Some(item)) = (&handler, &item) {
            let arm = arm.clone();
            self.put_back(&arm, item);
        }
    }

    /// Scans a zone and sorts what it finds.
    fn scan(&mut self) {
        let Some(zone) = self.rng.pick(&self.cell.zones).cloned() else { return self.misc() };
        if self.model.holds.get(&zone.arm) != Some(&None) {
            return self.misc();
        }
        self.next_var += 1;
        let v = self.next_var;
        self.line(format!("let found{v} = scan qr on {} with {} on failure retry 1", zone.name, zone.camera));
        self.open(format!("for part in found{v}"));
        self.line(format!("pick part from part.pose with {} on failure retry 1  {DYNAMIC}", zone.arm));
        let label =
            if zone.labels.len() == 3 || self.rng.chance(0.7) { "part.label".to_string() } else { format!("\"{}\"", zone.labels[0]) };
        self.line(format!("place part at {}[{label}] with {}", zone.bins, zone.arm));
        self.close("");
    }
}
