//! The two-arm cell and the seeded generator of protocols over it.

use labflow_check::loader::FileSystem;
use labflow_check::plan::Plan;
use labflow_drivers::sim::{Fault, FaultKind, FaultWhen};
use std::collections::BTreeSet;
use std::path::Path;

pub struct NoFiles;

impl FileSystem for NoFiles {
    fn read(&self, path: &Path) -> std::io::Result<String> {
        Err(std::io::Error::new(std::io::ErrorKind::NotFound, path.display().to_string()))
    }
}

/// The checked plan, or the errors that kept it from one.
pub fn try_plan(source: &str) -> Result<Plan, Vec<String>> {
    let checked = labflow_check::check("test.lab", source, None, &NoFiles);
    let errors: Vec<String> = checked
        .diagnostics
        .iter()
        .filter(|d| d.is_error())
        .map(|d| format!("{} {} at {}", d.code, d.message, d.primary.span.start))
        .collect();
    if !errors.is_empty() {
        return Err(errors);
    }
    checked.plan(None, &[]).map_err(|e| vec![e.to_string()])
}

pub fn plan(source: &str) -> Plan {
    match try_plan(source) {
        Ok(plan) => plan,
        Err(errors) => panic!("{errors:#?}\n{source}"),
    }
}

/// Two GoFa arms on a shared mount (or on a mobile base): r1 with a touch probe and the wrist
/// camera on its tool, r2 with a plate gripper; two instruments with markers and touch points,
/// half a metre apart, both within reach of both arms; a plate rack.
pub fn cell(mobile: bool) -> String {
    let (base, dock_a, dock_b) = if mobile {
        ("  base simo: mir250 { arms: [r1, r2] }\n", "dock: \"a\", vl_marker: 1, ", "dock: \"b\", vl_marker: 2, ")
    } else {
        ("", "", "")
    };
    format!(
        r#"use std::labware::microplate_96
use std::arms::gofa_crb15000
use std::bases::mir250
use std::instruments::{{pipetting_station, plate_sealer}}

lab cell {{
{base}  arm r1: gofa_crb15000 {{ mount: pose(y: 250 mm) in world, tool: probe {{ tip: 10 mm, stem: 30 mm }}, camera: wrist, max_speed: 250 mm/s, max_force: 20 N }}
  arm r2: gofa_crb15000 {{ mount: pose(y: -250 mm) in world, gripper: fingers {{ open: 130 mm, force: 40 N }}, max_speed: 250 mm/s }}
  camera wrist {{ resolution: (1920, 1080) }}
  storage rack {{ at: pose(x: 300 mm, y: -450 mm, z: 150 mm, yaw: 90 deg) in world, holds: 5 of microplate_96 }}
  station a: pipetting_station {{
    {dock_a}at: pose(x: 650 mm, y: 250 mm, z: 80 mm) in world
    marker: aruco(id: 11, size: 30 mm, dict: "4x4_50")
    touch in marker {{
      top: (10, 10, 0) mm, (90, 10, 0) mm, (50, 80, 0) mm
      front: (10, -5, -20) mm, (90, -5, -20) mm
      side: (105, 40, -20) mm
    }}
    handover: pose(x: -100 mm, y: -140 mm, z: 12 mm, roll: 180 deg) in inst
  }}
  station b: plate_sealer {{
    {dock_b}at: pose(x: 650 mm, y: -250 mm, z: 80 mm) in world
    marker: aruco(id: 12, size: 30 mm, dict: "4x4_50")
    touch in marker {{
      top: (10, 10, 0) mm, (100, 10, 0) mm, (55, 70, 0) mm
      front: (10, -5, -25) mm, (100, -5, -25) mm
      side: (115, 35, -25) mm
    }}
    handover: pose(x: -110 mm, y: -120 mm, z: 20 mm, roll: 180 deg) in inst
  }}
}}
"#
    )
}

/// A small seeded generator (SplitMix64): the same seed, the same protocol.
pub struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }

    fn chance(&mut self, percent: u64) -> bool {
        self.next() % 100 < percent
    }

    /// A whole number in `lo..=hi`.
    fn range(&mut self, lo: i64, hi: i64) -> i64 {
        lo + (self.next() % (hi - lo + 1) as u64) as i64
    }
}

pub const ARMS: [&str; 2] = ["r1", "r2"];
pub const STATIONS: [&str; 2] = ["a", "b"];

/// A frame a generated pose is in.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Where {
    World,
    Base(usize),
    /// An arm's tool (or, for r1, the wrist camera on it).
    Tool(usize, bool),
    Inst(&'static str),
    Marker(&'static str),
    Handover(&'static str),
}

/// What the generator knows of the run so far, so that every protocol checks clean and its
/// targets stay within both arms' reach.
#[derive(Clone)]
pub struct State {
    /// Stations whose frames are localized and not stale.
    fresh: BTreeSet<&'static str>,
    /// Where the base is docked (a mobile cell).
    docked: Option<&'static str>,
    /// Whether the executor knows each arm's tool pose, and whether that pose is an absolute
    /// target in the shared region (so a pose near it is within both arms' reach).
    tool_known: [bool; 2],
    in_region: [bool; 2],
    holding: bool,
    picks_left: u32,
}

pub struct Gen {
    rng: Rng,
    mobile: bool,
    out: String,
    depth: usize,
    state: State,
    /// `let`s in scope, innermost last: name and frame.
    lets: Vec<Vec<(String, Where)>>,
    next_var: usize,
}

impl Gen {
    fn line(&mut self, text: &str) {
        self.out.push_str(&"  ".repeat(self.depth + 1));
        self.out.push_str(text);
        self.out.push('\n');
    }

    /// A point of the shared region, where both arms reach.
    fn region_point(&mut self) -> (i64, i64, i64) {
        (self.rng.range(35, 60) * 10, self.rng.range(-15, 15) * 10, self.rng.range(15, 40) * 10)
    }

    /// Whether a pose in this frame can be used now.
    fn usable(&self, at: Where) -> bool {
        match at {
            Where::World | Where::Base(_) => true,
            Where::Tool(arm, _) => self.state.tool_known[arm] && self.state.in_region[arm],
            Where::Inst(s) | Where::Marker(s) | Where::Handover(s) => self.state.fresh.contains(s),
        }
    }

    /// A pose in a frame, and whether it is an absolute target in the shared region.
    fn pose_in(&mut self, at: Where) -> (String, bool) {
        match at {
            Where::World => {
                let (x, y, z) = self.region_point();
                (format!("pose(x: {x} mm, y: {y} mm, z: {z} mm, roll: 180 deg) in world"), true)
            }
            Where::Base(arm) => {
                let (x, y, z) = self.region_point();
                let y = if arm == 0 { y - 250 } else { y + 250 };
                (format!("pose(x: {x} mm, y: {y} mm, z: {z} mm, roll: 180 deg) in {}.base", ARMS[arm]), true)
            }
            Where::Tool(arm, camera) => {
                let (dx, dy, dz) = (self.rng.range(-30, 30), self.rng.range(-30, 30), self.rng.range(-30, 30));
                let frame = if camera { "wrist".to_string() } else { format!("{}.tool", ARMS[arm]) };
                (format!("pose(x: {dx} mm, y: {dy} mm, z: {dz} mm) in {frame}"), false)
            }
            Where::Inst(s) => (format!("pose(x: -100 mm, y: -140 mm, z: {} mm, roll: 180 deg) in {s}.inst", self.rng.range(40, 90)), false),
            Where::Marker(s) => {
                (format!("pose(x: 40 mm, y: 40 mm, z: {} mm, roll: 180 deg) in {s}.marker", self.rng.range(60, 120)), false)
            }
            Where::Handover(s) => (format!("{s}.handover + offset(z: {} mm)", self.rng.range(20, 60)), false),
        }
    }

    /// A frame for a move of `arm`, among those usable now.
    fn frame_for(&mut self, arm: usize) -> Where {
        let other = 1 - arm;
        let mut choices = vec![Where::World, Where::Base(0), Where::Base(1), Where::Tool(other, false)];
        if other == 0 {
            choices.push(Where::Tool(0, true));
        }
        for s in STATIONS {
            choices.extend([Where::Inst(s), Where::Marker(s), Where::Handover(s)]);
        }
        choices.retain(|w| self.usable(*w));
        choices[self.rng.below(choices.len())]
    }

    fn moved(&mut self, arm: usize, in_region: bool) {
        self.state.tool_known[arm] = true;
        self.state.in_region[arm] = in_region;
    }

    fn gen_move(&mut self) {
        let arm = self.rng.below(2);
        let at = self.frame_for(arm);
        let (pose, in_region) = self.pose_in(at);
        self.line(&format!("move {} to {pose}", ARMS[arm]));
        self.moved(arm, in_region);
    }

    fn gen_let(&mut self) {
        let arm = self.rng.below(2);
        let at = self.frame_for(arm);
        let (pose, _) = self.pose_in(at);
        let name = format!("p{}", self.next_var);
        self.next_var += 1;
        self.line(&format!("let {name} = {pose}"));
        if let Some(scope) = self.lets.last_mut() {
            scope.push((name, at));
        }
    }

    /// A move to a pose a `let` holds, if one is usable now.
    fn gen_use_let(&mut self) -> bool {
        let usable: Vec<(String, Where)> = self.lets.iter().flatten().filter(|(_, w)| self.usable(*w)).cloned().collect();
        if usable.is_empty() {
            return false;
        }
        let (name, at) = usable[self.rng.below(usable.len())].clone();
        // An arm never moves relative to its own tool (it would drift out of reach).
        let arm = match at {
            Where::Tool(a, _) => 1 - a,
            _ => self.rng.below(2),
        };
        if self.rng.chance(50) {
            self.line(&format!("move {} to {name}", ARMS[arm]));
        } else {
            let text = format!("move {} to {name} + offset(z: {} mm)", ARMS[arm], self.rng.range(0, 20));
            self.line(&text);
        }
        // 20 mm above a point of the region is still well within both arms' reach.
        self.moved(arm, matches!(at, Where::World | Where::Base(_)));
        true
    }

    fn strategy(&mut self) -> &'static str {
        let mut strategies = vec!["cv", "cv + touch"];
        if self.mobile {
            strategies.extend(["vl", "vl + touch"]);
        }
        strategies[self.rng.below(strategies.len())]
    }

    fn gen_localize(&mut self, station: &'static str) {
        let strategy = self.strategy();
        let retry = if self.rng.chance(50) { " on failure retry 2" } else { "" };
        if self.rng.chance(25) {
            // When it fails for good, r2 goes out of the way; the station is then not localized
            // on every path, so nothing after may use its frames.
            let (pose, _) = self.pose_in(Where::World);
            self.line(&format!("localize {station} using {strategy} with r1 recover {{"));
            self.line(&format!("  log \"{station} not localized\""));
            self.line(&format!("  move r2 to {pose}"));
            self.line("}");
            self.state.fresh.remove(station);
            self.state.in_region[1] = false;
        } else {
            self.line(&format!("localize {station} using {strategy} with r1{retry}"));
            self.state.fresh.insert(station);
        }
        if strategy.starts_with("cv") {
            self.moved(0, false);
        }
    }

    fn gen_goto(&mut self, station: &'static str) {
        let retry = if self.rng.chance(50) { " on failure retry 2" } else { "" };
        self.line(&format!("goto {station}{retry}"));
        self.state.docked = Some(station);
        self.state.fresh.clear();
    }

    /// Something to do while an instrument runs: nothing that touches the gripper or the base.
    fn gen_aside(&mut self, busy: &'static str) {
        match self.rng.below(5) {
            0 | 1 => self.gen_move(),
            2 => self.gen_let(),
            3 if !self.mobile => {
                let other = if busy == "a" { "b" } else { "a" };
                self.gen_localize(other);
            }
            _ => {
                if !self.gen_use_let() {
                    self.line("wait 1 s");
                }
            }
        }
    }

    /// A plate through an instrument, with other work while it runs.
    fn gen_cycle(&mut self, station: &'static str) {
        self.line(&format!("{station}.receive"));
        // The handover, or the same pose written in the instrument's frame.
        if self.rng.chance(50) {
            self.line(&format!("place plate at {station}.handover with r2"));
        } else {
            let (x, y, z) = if station == "a" { (-100, -140, 12) } else { (-110, -120, 20) };
            self.line(&format!("place plate at pose(x: {x} mm, y: {y} mm, z: {z} mm, roll: 180 deg) in {station}.inst with r2"));
        }
        self.moved(1, false);
        self.line(&format!("{station}.run"));
        for _ in 0..self.rng.range(0, 3) {
            self.gen_aside(station);
        }
        self.line(&format!("{station}.give"));
        self.line(&format!("pick plate from {station}.handover with r2"));
    }

    fn gen_loop(&mut self) {
        let holding = self.state.holding;
        self.line("for s in [a, b] {");
        self.depth += 1;
        self.lets.push(Vec::new());
        if self.mobile {
            self.line("goto s on failure retry 2");
        }
        let strategy = self.strategy();
        self.line(&format!("localize s using {strategy} with r1 on failure retry 2"));
        let uses = self.rng.range(1, 3);
        for _ in 0..uses {
            match self.rng.below(4) {
                0 => {
                    let text = format!("move {} to s.handover + offset(z: {} mm)", ARMS[self.rng.below(2)], self.rng.range(20, 60));
                    self.line(&text)
                }
                1 => {
                    let text =
                        format!("move {} to pose(x: -100 mm, y: -140 mm, z: 60 mm, roll: 180 deg) in s.inst", ARMS[self.rng.below(2)]);
                    self.line(&text)
                }
                2 => {
                    let name = format!("q{}", self.next_var);
                    self.next_var += 1;
                    self.line(&format!("let {name} = pose(x: 40 mm, y: 40 mm, z: 90 mm, roll: 180 deg) in s.marker"));
                    let text = format!("move {} to {name}", ARMS[self.rng.below(2)]);
                    self.line(&text);
                }
                _ if holding => {
                    self.line("s.receive");
                    self.line("place plate at s.handover with r2");
                    self.line("s.run");
                    self.line("s.give");
                    self.line("pick plate from s.handover with r2");
                }
                _ => self.line("log \"at\", s"),
            }
        }
        self.lets.pop();
        self.depth -= 1;
        self.line("}");
        // The arms went somewhere near the stations; the base (in a mobile cell) is docked at the
        // last one, but the generator does not count on it.
        self.moved(0, false);
        self.moved(1, false);
        if self.mobile {
            self.state.fresh.clear();
            self.state.docked = None;
        } else {
            self.state.fresh.extend(STATIONS);
        }
    }

    fn gen_repeat(&mut self) {
        let text = format!("repeat {} {{", self.rng.range(1, 3));
        self.line(&text);
        self.depth += 1;
        self.lets.push(Vec::new());
        for _ in 0..self.rng.range(1, 3) {
            match self.rng.below(3) {
                0 => self.gen_let(),
                1 => self.line("log \"again\""),
                _ => {
                    let arm = self.rng.below(2);
                    let at = if self.rng.chance(50) { Where::World } else { Where::Base(self.rng.below(2)) };
                    let (pose, _) = self.pose_in(at);
                    self.line(&format!("move {} to {pose}", ARMS[arm]));
                    self.moved(arm, true);
                }
            }
        }
        self.lets.pop();
        self.depth -= 1;
        self.line("}");
    }

    fn gen_statement(&mut self) {
        let station = STATIONS[self.rng.below(2)];
        match self.rng.below(14) {
            0..=2 => self.gen_move(),
            3 => self.gen_let(),
            4 => {
                if !self.gen_use_let() {
                    self.gen_move();
                }
            }
            5 | 6 => {
                if self.mobile && self.state.docked != Some(station) {
                    self.gen_goto(station);
                } else {
                    self.gen_localize(station);
                }
            }
            7 => {
                if !self.state.holding && self.state.picks_left > 0 {
                    self.line("pick plate: microplate_96 from rack with r2");
                    self.state.holding = true;
                    self.state.picks_left -= 1;
                    self.moved(1, false);
                } else if self.state.holding && self.rng.chance(30) {
                    self.line("place plate at rack with r2");
                    self.state.holding = false;
                    self.moved(1, false);
                } else if self.state.holding && self.state.fresh.contains(station) {
                    self.gen_cycle(station);
                } else {
                    self.gen_move();
                }
            }
            8 => self.gen_loop(),
            9 => self.gen_repeat(),
            10 => {
                let names: Vec<String> = self.lets.iter().flatten().map(|(n, _)| n.clone()).collect();
                if names.is_empty() || self.rng.chance(50) {
                    self.line("log \"here\"");
                } else {
                    let name = names[self.rng.below(names.len())].clone();
                    self.line(&format!("log \"pose\", {name}"));
                }
            }
            11 => {
                let text = format!("wait {} s", self.rng.range(1, 5));
                self.line(&text)
            }
            _ => self.gen_move(),
        }
    }
}

/// A well-formed protocol over the two-arm cell, from a seed.
pub fn generate(seed: u64) -> String {
    let mut rng = Rng(seed);
    let mobile = rng.chance(50);
    let state =
        State { fresh: BTreeSet::new(), docked: None, tool_known: [false; 2], in_region: [false; 2], holding: false, picks_left: 3 };
    let mut gen = Gen { rng, mobile, out: String::new(), depth: 0, state, lets: vec![Vec::new()], next_var: 0 };
    let statements = gen.rng.range(6, 14);
    for _ in 0..statements {
        gen.gen_statement();
    }
    format!("{}\nprotocol generated() {{\n{}}}\n", cell(mobile), gen.out)
}

/// How many generated protocols the suite runs; `LABFLOW_RESOURCE_CASES` asks for more.
pub fn cases() -> u64 {
    std::env::var("LABFLOW_RESOURCE_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(300)
}

/// The simulated faults of a generated case: none, or markers and contacts that fail at random
/// (so retries and recover blocks run).
pub fn faults(seed: u64) -> Vec<Fault> {
    if seed % 2 == 0 {
        vec![
            Fault { kind: FaultKind::MarkerNotSeen, when: FaultWhen::Probability(0.2) },
            Fault { kind: FaultKind::NoContact, when: FaultWhen::Probability(0.05) },
        ]
    } else {
        Vec::new()
    }
}
