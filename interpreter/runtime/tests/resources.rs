//! Resource claims prevent collisions: over generated protocols, no two steps ever run at once
//! when one changes what the other reads.
//!
//! Each protocol is checked, planned and dry-run with the run traced: the executor records, per
//! run of a step, what of its own state it read and changed (variables, the arms' last tool
//! poses, the stations' localizations, zones' flags, the base under a carried arm's base frame),
//! and every simulated device is wrapped here in a recorder that notes each command it gets,
//! from inside the step that sent it. The judge below looks only at that record, never at the
//! plan's claims: two runs of steps (neither inside the other) that overlap in the run's order of
//! events must not have one writing what the other reads or writes.
//!
//! The three collisions of the issue, and a recover block's, are fixed cases, each also run with
//! the claims the plan had before (put back by hand), to show the judge sees the collision they let
//! through. 300 generated protocols run in the suite; `LABFLOW_RESOURCE_CASES=N` runs N.

use async_trait::async_trait;
use labflow_check::claims::{overlap, Access};
use labflow_check::loader::FileSystem;
use labflow_check::plan::{Expr, FramePath, Plan, Resource, Rough, StationRef, Step, StepKind};
use labflow_drivers::error::DriverError;
use labflow_drivers::limiter::Limits;
use labflow_drivers::model::{Frame, Lab};
use labflow_drivers::sim::devices::{Shared, SimArm, SimProbe};
use labflow_drivers::sim::{Fault, FaultKind, FaultWhen, SimConfig, SimLab};
use labflow_drivers::traits::{
    Arm, BasePose, Gripper, Instrument, MarkerDetection, MobileBase, Pose, QrDetection, TouchProbe, Trigger, Vision,
};
use labflow_drivers::units::{Millimetres, MillimetresPerSecond, Newtons};
use labflow_runtime::dryrun::{dry_run, DryRun, DryRunOptions, SimCustomizer};
use labflow_runtime::exec::trace::{touch, TraceEntry};
use nalgebra::{Point3, Unit, Vector3};
use std::collections::{BTreeSet, HashMap};
use std::path::Path;
use std::sync::Arc;

// --- recording devices ------------------------------------------------------------------------

/// What a device's own state depends on besides itself: whatever carries it. An arm on a mobile
/// base moves with the base; a camera on an arm's tool moves with the arm (and its base).
fn carriers(lab: &Lab, frame: Option<&Frame>) -> Vec<Resource> {
    match frame {
        Some(Frame::ArmTool(arm)) | Some(Frame::ArmBase(arm)) => {
            let mut out = vec![Resource::Arm(arm.clone())];
            out.extend(lab.base_of(arm).map(|b| Resource::Base(b.name.clone())));
            out
        }
        _ => Vec::new(),
    }
}

fn note(access: Access, resources: &[Resource]) {
    for r in resources {
        touch(access, || r.clone());
    }
}

/// The arm itself (written by every command, read by a pose query) and what carries it.
struct RecArm {
    inner: Arc<dyn Arm>,
    arm: RecArmInfo,
}

#[async_trait]
impl Arm for RecArm {
    async fn move_to(&self, target: &Pose, speed: MillimetresPerSecond) -> Result<(), DriverError> {
        self.arm.commanded();
        self.inner.move_to(target, speed).await
    }
    async fn move_joints(&self, joints: &[f64], speed_fraction: f64) -> Result<(), DriverError> {
        self.arm.commanded();
        self.inner.move_joints(joints, speed_fraction).await
    }
    async fn current_pose(&self) -> Result<Pose, DriverError> {
        note(Access::Read, std::slice::from_ref(&self.arm.me));
        self.inner.current_pose().await
    }
    async fn set_digital_output(&self, index: u32, on: bool) -> Result<(), DriverError> {
        self.arm.commanded();
        self.inner.set_digital_output(index, on).await
    }
    async fn stop(&self) -> Result<(), DriverError> {
        self.inner.stop().await
    }
}

/// A gripper is part of its arm. In the simulator a grip takes a part from a zone in the arm's
/// base frame, and a plate let go is taken by the station waiting for one (its `receive` ran),
/// wherever it is let go.
struct RecGripper {
    inner: Arc<dyn Gripper>,
    arm: RecArmInfo,
    zones: Vec<Resource>,
    world: Shared,
}

#[derive(Clone)]
struct RecArmInfo {
    me: Resource,
    carried_by: Vec<Resource>,
}

impl RecArmInfo {
    fn commanded(&self) {
        note(Access::Write, std::slice::from_ref(&self.me));
        note(Access::Read, &self.carried_by);
    }
}

impl RecGripper {
    fn receiving(&self) -> Vec<String> {
        self.world.lock().unwrap_or_else(|p| p.into_inner()).receiving.clone()
    }
}

#[async_trait]
impl Gripper for RecGripper {
    async fn grip(&self) -> Result<(), DriverError> {
        self.arm.commanded();
        note(Access::Write, &self.zones);
        self.inner.grip().await
    }
    async fn release(&self) -> Result<(), DriverError> {
        self.arm.commanded();
        let before = self.receiving();
        let result = self.inner.release().await;
        // The station that took the plate is no longer waiting for one.
        let after = self.receiving();
        let stations: Vec<Resource> =
            before.iter().filter(|s| !after.contains(s)).map(|s| Resource::Station(StationRef::Name(s.clone()))).collect();
        note(Access::Write, &stations);
        result
    }
    async fn holding(&self) -> Result<bool, DriverError> {
        note(Access::Read, std::slice::from_ref(&self.arm.me));
        self.inner.holding().await
    }
}

struct RecProbe {
    inner: Arc<dyn TouchProbe>,
    arm: RecArmInfo,
}

#[async_trait]
impl TouchProbe for RecProbe {
    async fn guarded_move(
        &self,
        start: &Point3<f64>,
        direction: &Unit<Vector3<f64>>,
        travel: Millimetres,
        speed: MillimetresPerSecond,
        force: Newtons,
    ) -> Result<Point3<f64>, DriverError> {
        self.arm.commanded();
        self.inner.guarded_move(start, direction, travel, speed, force).await
    }
}

/// A camera is used by each detection; what it sees depends on where its carrier put it, and a
/// QR detection reads the parts on its zones.
struct RecVision {
    inner: Arc<dyn Vision>,
    me: Resource,
    carried_by: Vec<Resource>,
    zones: Vec<Resource>,
}

#[async_trait]
impl Vision for RecVision {
    async fn detect_markers(&self, dictionary: &str, size: Millimetres) -> Result<Vec<MarkerDetection>, DriverError> {
        note(Access::Write, std::slice::from_ref(&self.me));
        note(Access::Read, &self.carried_by);
        self.inner.detect_markers(dictionary, size).await
    }
    async fn detect_qr(&self) -> Result<Vec<QrDetection>, DriverError> {
        note(Access::Write, std::slice::from_ref(&self.me));
        note(Access::Read, &self.carried_by);
        note(Access::Read, &self.zones);
        self.inner.detect_qr().await
    }
}

struct RecBase {
    inner: Arc<dyn MobileBase>,
    me: Resource,
}

#[async_trait]
impl MobileBase for RecBase {
    async fn navigate(&self, waypoint: &str) -> Result<(), DriverError> {
        note(Access::Write, std::slice::from_ref(&self.me));
        self.inner.navigate(waypoint).await
    }
    async fn dock(&self, marker: u32) -> Result<(), DriverError> {
        note(Access::Write, std::slice::from_ref(&self.me));
        self.inner.dock(marker).await
    }
    async fn current_pose(&self) -> Result<BasePose, DriverError> {
        note(Access::Read, std::slice::from_ref(&self.me));
        self.inner.current_pose().await
    }
    async fn stop(&self) -> Result<(), DriverError> {
        self.inner.stop().await
    }
}

struct RecInstrument {
    inner: Arc<dyn Instrument>,
    me: Resource,
}

#[async_trait]
impl Instrument for RecInstrument {
    async fn action(&self, name: &str) -> Result<(), DriverError> {
        note(Access::Write, std::slice::from_ref(&self.me));
        self.inner.action(name).await
    }
    async fn stop(&self) -> Result<(), DriverError> {
        self.inner.stop().await
    }
}

/// A press moves the scanner (the person puts it on the next target).
struct RecTrigger {
    inner: Arc<dyn Trigger>,
    me: Vec<Resource>,
}

#[async_trait]
impl Trigger for RecTrigger {
    async fn wait(&self) -> Result<(), DriverError> {
        note(Access::Write, &self.me);
        self.inner.wait().await
    }
}

/// Wraps every device of the simulated lab in its recorder.
fn recorders(lab: &Lab) -> SimCustomizer {
    let lab = lab.clone();
    SimCustomizer(Arc::new(move |sim: &mut SimLab| {
        for arm in &lab.arms {
            let info = RecArmInfo {
                me: Resource::Arm(arm.name.clone()),
                carried_by: lab.base_of(&arm.name).map(|b| Resource::Base(b.name.clone())).into_iter().collect(),
            };
            let inner = Arc::new(SimArm { name: arm.name.clone(), world: sim.world.clone() });
            sim.devices.add_arm(&arm.name, Arc::new(RecArm { inner, arm: info.clone() }), Limits::from_model(arm));
            if let Some(labflow_drivers::model::Tool::Probe { tip, noise, .. }) = &arm.tool {
                let inner = Arc::new(SimProbe { arm: arm.name.clone(), tip_radius: *tip / 2.0, noise: *noise, world: sim.world.clone() });
                sim.devices.add_probe(&arm.name, Arc::new(RecProbe { inner, arm: info.clone() }), Limits::from_model(arm));
            }
            if let Some(inner) = sim.devices.grippers.get(&arm.name).cloned() {
                let zones = lab
                    .zones
                    .iter()
                    .filter(|z| z.frame == Frame::ArmBase(arm.name.clone()))
                    .map(|z| Resource::Zone(z.name.clone()))
                    .collect();
                let world = sim.world.clone();
                sim.devices.grippers.insert(arm.name.clone(), Arc::new(RecGripper { inner, arm: info, zones, world }));
            }
        }
        for camera in &lab.cameras {
            if let Some(inner) = sim.devices.vision.get(&camera.name).cloned() {
                let zones = lab.zones.iter().filter(|z| z.camera == camera.name).map(|z| Resource::Zone(z.name.clone())).collect();
                let rec =
                    RecVision { inner, me: Resource::Camera(camera.name.clone()), carried_by: carriers(&lab, camera.on.as_ref()), zones };
                sim.devices.vision.insert(camera.name.clone(), Arc::new(rec));
            }
        }
        for (name, inner) in sim.devices.bases.clone() {
            sim.devices.bases.insert(name.clone(), Arc::new(RecBase { inner, me: Resource::Base(name) }));
        }
        for (name, inner) in sim.devices.instruments.clone() {
            let me = Resource::Station(StationRef::Name(name.clone()));
            sim.devices.instruments.insert(name, Arc::new(RecInstrument { inner, me }));
        }
        for (name, inner) in sim.devices.triggers.clone() {
            let me = lab.scanner(&name).map(|s| vec![Resource::Scanner(s.name.clone())]).unwrap_or_default();
            sim.devices.triggers.insert(name, Arc::new(RecTrigger { inner, me }));
        }
    }))
}

/// A dry-run with every step's touches recorded.
fn traced_run(plan: &Plan, seed: u64, faults: Vec<Fault>) -> DryRun {
    let mut options = DryRunOptions { sim: SimConfig { seed, faults, ..SimConfig::default() }, ..DryRunOptions::default() };
    options.exec.trace = true;
    options.customize = Some(recorders(&plan.lab));
    dry_run(plan, &options)
}

// --- the judge --------------------------------------------------------------------------------

/// Two runs of steps that were under way at once, and what one changed that the other used.
#[derive(Clone, Debug, PartialEq)]
struct Collision {
    first: TraceEntry,
    second: TraceEntry,
    resource: Resource,
}

fn ancestors(trace: &[TraceEntry], mut i: usize) -> BTreeSet<usize> {
    let mut out = BTreeSet::new();
    while let Some(parent) = trace.get(i).and_then(|e| e.parent) {
        if !out.insert(parent) {
            break;
        }
        i = parent;
    }
    out
}

/// Every pair of overlapping runs of steps, neither inside the other, where one wrote a resource
/// the other read or wrote. Only the trace is looked at.
fn collisions(trace: &[TraceEntry]) -> Vec<Collision> {
    let lineage: Vec<BTreeSet<usize>> = (0..trace.len()).map(|i| ancestors(trace, i)).collect();
    let mut out = Vec::new();
    for (i, a) in trace.iter().enumerate() {
        for (j, b) in trace.iter().enumerate().skip(i + 1) {
            if lineage[i].contains(&j) || lineage[j].contains(&i) || !a.overlaps(b) {
                continue;
            }
            let clash = a
                .writes
                .iter()
                .find(|r| b.reads.contains(r) || b.writes.contains(r))
                .or_else(|| b.writes.iter().find(|r| a.reads.contains(r)));
            if let Some(resource) = clash {
                out.push(Collision { first: a.clone(), second: b.clone(), resource: resource.clone() });
            }
        }
    }
    out
}

/// Every resource a step touched is among its claims, written ones among what it may write: the
/// invariant itself, step by step. (Steps that run alone need no claims.)
fn unclaimed(plan: &Plan, trace: &[TraceEntry]) -> Vec<String> {
    let steps: HashMap<u32, &Step> = plan.walk().into_iter().map(|s| (s.id, s)).collect();
    let mut out = Vec::new();
    for entry in trace {
        let Some(step) = steps.get(&entry.step) else { continue };
        if step.barrier || step.resources.is_empty() {
            continue;
        }
        let claimed = |r: &Resource, write: bool| step.resources.iter().any(|c| overlap(c, r) && (!write || !step.reads.contains(c)));
        for r in &entry.reads {
            if !claimed(r, false) {
                out.push(format!("step {} (line {}) read {r:?} without claiming it", step.id, step.location.line));
            }
        }
        for r in &entry.writes {
            if !claimed(r, true) {
                out.push(format!("step {} (line {}) changed {r:?} without claiming to write it", step.id, step.location.line));
            }
        }
    }
    out
}

// --- cells and protocols ----------------------------------------------------------------------

struct NoFiles;

impl FileSystem for NoFiles {
    fn read(&self, path: &Path) -> std::io::Result<String> {
        Err(std::io::Error::new(std::io::ErrorKind::NotFound, path.display().to_string()))
    }
}

/// The checked plan, or the errors that kept it from one.
fn try_plan(source: &str) -> Result<Plan, Vec<String>> {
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

fn plan(source: &str) -> Plan {
    match try_plan(source) {
        Ok(plan) => plan,
        Err(errors) => panic!("{errors:#?}\n{source}"),
    }
}

/// Two GoFa arms on a shared mount (or on a mobile base): r1 with a touch probe and the wrist
/// camera on its tool, r2 with a plate gripper; two instruments with markers and touch points,
/// half a metre apart, both within reach of both arms; a plate rack.
fn cell(mobile: bool) -> String {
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

const ARMS: [&str; 2] = ["r1", "r2"];
const STATIONS: [&str; 2] = ["a", "b"];

/// A frame a generated pose is in.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Where {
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
struct State {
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

struct Gen {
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
fn generate(seed: u64) -> String {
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
fn cases() -> u64 {
    std::env::var("LABFLOW_RESOURCE_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(300)
}

/// The simulated faults of a generated case: none, or markers and contacts that fail at random
/// (so retries and recover blocks run).
fn faults(seed: u64) -> Vec<Fault> {
    if seed % 2 == 0 {
        vec![
            Fault { kind: FaultKind::MarkerNotSeen, when: FaultWhen::Probability(0.2) },
            Fault { kind: FaultKind::NoContact, when: FaultWhen::Probability(0.05) },
        ]
    } else {
        Vec::new()
    }
}

fn describe(c: &Collision, plan: &Plan) -> String {
    let line = |e: &TraceEntry| plan.walk().into_iter().find(|s| s.id == e.step).map_or(0, |s| s.location.line);
    format!(
        "step {} (line {}, {:.2}..{:?} s) and step {} (line {}, {:.2}..{:?} s) ran at once over {:?}",
        c.first.step,
        line(&c.first),
        c.first.start,
        c.first.end,
        c.second.step,
        line(&c.second),
        c.second.start,
        c.second.end,
        c.resource
    )
}

/// Pairs of runs of device steps (neither inside the other) that were under way at once: the
/// concurrency the property is about.
fn concurrent_pairs(plan: &Plan, trace: &[TraceEntry]) -> usize {
    let steps: HashMap<u32, &Step> = plan.walk().into_iter().map(|s| (s.id, s)).collect();
    let device = |e: &TraceEntry| steps.get(&e.step).is_some_and(|s| s.kind.bodies().is_empty()) && e.writes.iter().any(|r| r.is_device());
    let lineage: Vec<BTreeSet<usize>> = (0..trace.len()).map(|i| ancestors(trace, i)).collect();
    let mut n = 0;
    for (i, a) in trace.iter().enumerate() {
        for (j, b) in trace.iter().enumerate().skip(i + 1) {
            if device(a) && device(b) && !lineage[i].contains(&j) && !lineage[j].contains(&i) && a.overlaps(b) {
                n += 1;
            }
        }
    }
    n
}

#[test]
fn generated_protocols_never_run_a_step_while_another_changes_what_it_reads() {
    let cases = cases();
    let (mut planned, mut mobile, mut ended, mut recovered, mut with_concurrency) = (0u64, 0u64, 0u64, 0u64, 0u64);
    let mut discarded = Vec::new();
    for seed in 0..cases {
        let source = generate(seed);
        let plan = match try_plan(&source) {
            Ok(plan) => plan,
            Err(errors) => {
                discarded.push((seed, errors));
                continue;
            }
        };
        planned += 1;
        mobile += u64::from(!plan.lab.bases.is_empty());
        let result = traced_run(&plan, seed, faults(seed));
        let trace = &result.run.trace;
        let found = collisions(trace);
        assert!(found.is_empty(), "seed {seed}: {}\n{source}", found.iter().map(|c| describe(c, &plan)).collect::<Vec<_>>().join("\n"));
        let missing = unclaimed(&plan, trace);
        assert!(missing.is_empty(), "seed {seed}: {missing:#?}\n{source}");
        ended += u64::from(result.run.failure.is_none());
        recovered += u64::from(result.run.recovered > 0);
        with_concurrency += u64::from(concurrent_pairs(&plan, trace) > 0);
    }
    // The generator writes protocols that check clean (a few may trip a rule it does not model).
    assert!(discarded.len() as u64 * 20 <= cases, "{} of {cases} discarded: {:#?}", discarded.len(), &discarded[..discarded.len().min(3)]);
    // Both cells, runs that end and runs that recover, and real concurrency: the property is not
    // vacuous.
    assert!(mobile * 4 >= planned && (planned - mobile) * 4 >= planned, "{mobile} mobile of {planned}");
    assert!(ended * 2 >= planned, "only {ended} of {planned} runs ended");
    assert!(recovered > 0, "no recover block ran");
    assert!(with_concurrency * 3 >= planned, "only {with_concurrency} of {planned} runs had device steps at once");
}

// --- the collisions of the issue, and one more --------------------------------------------

/// The variables an expression names.
fn vars(expr: &Expr, out: &mut BTreeSet<Resource>) {
    match expr {
        Expr::Var { name } => {
            out.insert(Resource::Var(name.clone()));
        }
        Expr::Member { base, .. } => vars(base, out),
        Expr::Index { base, index } => {
            vars(base, out);
            vars(index, out);
        }
        Expr::Call { args, .. } => args.iter().for_each(|a| vars(&a.value, out)),
        Expr::List { items } | Expr::Tuple { items, .. } => items.iter().for_each(|i| vars(i, out)),
        Expr::Unary { operand, .. } => vars(operand, out),
        Expr::Binary { lhs, rhs, .. } => {
            vars(lhs, out);
            vars(rhs, out);
        }
        Expr::InFrame { value, frame } => {
            vars(value, out);
            if let FramePath::Of { base, .. } = frame {
                vars(base, out);
            }
        }
        Expr::Const { .. } | Expr::Param { .. } | Expr::Entity { .. } => {}
    }
}

/// Puts back the claims the lowering gave before resources were worked out from what steps read,
/// for the kinds of step the fixed cases use: a move claimed its arm, a localization its station,
/// its arm and the camera the arm names (and the base for `vl`), a `let` its variable, each of
/// them every variable its expressions named, all of it exclusively; a wait claimed nothing, and
/// nothing came from a recover block.
fn old_claims(steps: &mut [Step], lab: &Lab) {
    for step in steps {
        let mut claims = BTreeSet::new();
        match &step.kind {
            StepKind::Move { arm, to, .. } => {
                claims.insert(Resource::Arm(arm.clone()));
                vars(to, &mut claims);
            }
            StepKind::Localize { station, rough, arm, .. } => {
                match station {
                    Expr::Entity { name, .. } => claims.insert(Resource::Station(StationRef::Name(name.clone()))),
                    Expr::Var { name } => claims.insert(Resource::Station(StationRef::Var(name.clone()))),
                    other => panic!("a station, not {other:?}"),
                };
                if let Some(arm) = arm {
                    claims.insert(Resource::Arm(arm.clone()));
                    claims.extend(lab.arm(arm).and_then(|a| a.camera.clone()).map(Resource::Camera));
                }
                if *rough == Some(Rough::Vl) {
                    claims.extend(lab.bases.first().map(|b| Resource::Base(b.name.clone())));
                }
            }
            StepKind::Let { name, value } => {
                claims.insert(Resource::Var(name.clone()));
                vars(value, &mut claims);
            }
            StepKind::Wait { .. } => {}
            other => panic!("no old claims written down for {other:?}"),
        }
        step.resources = claims.into_iter().collect();
        step.reads.clear();
        step.barrier = false;
        if let Some(recover) = step.on_failure.as_mut().and_then(|h| h.recover.as_mut()) {
            old_claims(recover, lab);
        }
    }
}

/// The id of the step on the first line containing `text`.
fn step_at(plan: &Plan, source: &str, text: &str) -> u32 {
    let line = source.lines().position(|l| l.contains(text)).expect("present") + 1;
    plan.walk().into_iter().find(|s| s.location.line == line).map(|s| s.id).expect("a step there")
}

fn entry(trace: &[TraceEntry], step: u32) -> &TraceEntry {
    trace.iter().find(|e| e.step == step).expect("the step ran")
}

/// The collision between two steps that a fixed case is about: absent with the claims the plan
/// makes now (the second step waits for the first), present with the old ones (the two overlap
/// in the dry-run's timeline and one changes `resource` while the other uses it).
fn collision_is_fixed(source: &str, first: &str, second: &str, resource: Resource, faults: Vec<Fault>) {
    let now = plan(source);
    let (a, b) = (step_at(&now, source, first), step_at(&now, source, second));
    let run = traced_run(&now, 1, faults.clone());
    assert!(run.run.failure.is_none(), "{:?}", run.run.failure);
    let found = collisions(&run.run.trace);
    assert!(found.is_empty(), "{}", found.iter().map(|c| describe(c, &now)).collect::<Vec<_>>().join("\n"));
    assert_eq!(unclaimed(&now, &run.run.trace), Vec::<String>::new());
    let (ea, eb) = (entry(&run.run.trace, a), entry(&run.run.trace, b));
    assert!(eb.began > ea.ended.expect("ended") && eb.start >= ea.end.expect("ended") - 1e-9, "{ea:?}\n{eb:?}");

    let mut before = now.clone();
    old_claims(&mut before.steps, &now.lab);
    let run = traced_run(&before, 1, faults);
    let found = collisions(&run.run.trace);
    let pair = found
        .iter()
        .find(|c| BTreeSet::from([c.first.step, c.second.step]) == BTreeSet::from([a, b]))
        .unwrap_or_else(|| panic!("no collision between steps {a} and {b}: {found:#?}"));
    assert_eq!(pair.resource, resource);
    let (ea, eb) = (entry(&run.run.trace, a), entry(&run.run.trace, b));
    let (end_a, end_b) = (ea.end.unwrap_or(f64::INFINITY), eb.end.unwrap_or(f64::INFINITY));
    assert!(ea.start < end_b && eb.start < end_a, "they overlap in virtual time: {ea:?}\n{eb:?}");
}

fn protocol(mobile: bool, body: &str) -> String {
    format!("{}\nprotocol p() {{\n{body}}}\n", cell(mobile))
}

#[test]
fn a_move_to_a_pose_in_another_arms_tool_frame_waits_for_that_arm() {
    // Before: `move r2 ... in r1.tool` claimed only r2, so it started with r1's second move
    // (nothing shared) and resolved r1's tool pose while r1 was driving away from it. Now it
    // reads r1, which that move writes.
    let source = protocol(
        false,
        "  move r1 to pose(x: 450 mm, y: 0 mm, z: 300 mm, roll: 180 deg) in world
  wait 1 s
  move r1 to pose(x: 550 mm, y: 100 mm, z: 250 mm, roll: 180 deg) in world
  move r2 to pose(z: -60 mm) in r1.tool
",
    );
    collision_is_fixed(&source, "move r1 to pose(x: 550", "move r2", Resource::Arm("r1".to_string()), Vec::new());
}

#[test]
fn a_move_to_a_stations_handover_waits_for_its_localization() {
    // Before: the move claimed only r2 and the second localization its station, r1 and the
    // wrist camera, so after the wait both started at once and the move took `a.inst` from the
    // first localization while the second replaced it. Now it reads `a`'s frames.
    let source = protocol(
        false,
        "  localize a using cv with r1
  wait 1 s
  localize a using cv + touch with r1
  move r2 to a.handover + offset(z: 40 mm)
",
    );
    collision_is_fixed(&source, "localize a using cv + touch", "move r2", Resource::Frames("a".to_string()), Vec::new());
}

#[test]
fn a_move_to_a_pose_in_a_stations_marker_frame_held_in_a_let_waits_for_its_localization() {
    // The same through a `let`: before, the move claimed r2 and the variable; the variable was
    // written before the wait, so nothing held the move back from the second localization. Now
    // the variable carries what its pose is in, and the move reads `a`'s frames through it.
    let source = protocol(
        false,
        "  localize a using cv with r1
  let above = pose(x: 40 mm, y: 40 mm, z: 90 mm, roll: 180 deg) in a.marker
  wait 1 s
  localize a using cv + touch with r1
  move r2 to above
",
    );
    collision_is_fixed(&source, "localize a using cv + touch", "move r2", Resource::Frames("a".to_string()), Vec::new());
}

#[test]
fn a_step_whose_recover_block_moves_an_arm_claims_that_arm() {
    // Before: a step's recover block added nothing to its claims, so the slow move of r2 started
    // beside the localization (r2 against r1, the camera and `a`); the marker is not seen, the
    // recover block moves r2, and r2 had two moves at once. Now the localization claims r2.
    let source = protocol(
        false,
        "  localize a using cv with r1 recover {
    move r2 to pose(x: 400 mm, y: -100 mm, z: 350 mm, roll: 180 deg) in world
  }
  move r2 to pose(x: 500 mm, y: -50 mm, z: 250 mm, roll: 180 deg) in world speed 20 mm/s
",
    );
    let step = step_at(&plan(&source), &source, "localize a");
    let fault = Fault { kind: FaultKind::MarkerNotSeen, when: FaultWhen::Step(step) };
    // The collision is between the recover block's move and the slow one.
    collision_is_fixed(&source, "move r2 to pose(x: 400", "move r2 to pose(x: 500", Resource::Arm("r2".to_string()), vec![fault]);
}

// --- claims, as the plan states them ----------------------------------------------------------

fn step_of<'p>(plan: &'p Plan, source: &str, text: &str) -> &'p Step {
    let id = step_at(plan, source, text);
    plan.walk().into_iter().find(|s| s.id == id).expect("present")
}

/// (written, only read) as sets.
fn claims_of(step: &Step) -> (BTreeSet<Resource>, BTreeSet<Resource>) {
    let reads: BTreeSet<Resource> = step.reads.iter().cloned().collect();
    (step.resources.iter().filter(|r| !reads.contains(r)).cloned().collect(), reads)
}

fn set<const N: usize>(items: [Resource; N]) -> BTreeSet<Resource> {
    items.into_iter().collect()
}

fn arm(name: &str) -> Resource {
    Resource::Arm(name.to_string())
}

fn frames(name: &str) -> Resource {
    Resource::Frames(name.to_string())
}

fn var(name: &str) -> Resource {
    Resource::Var(name.to_string())
}

fn station(name: &str) -> Resource {
    Resource::Station(StationRef::Name(name.to_string()))
}

#[test]
fn a_step_claims_what_its_targets_resolve_through() {
    let source = format!(
        "{}
/// A pose 10 mm above the one given, in its frame.
script fn lift(p: pose in r1.tool) -> pose in r1.tool {{ p.offset(mm(0), mm(0), mm(10)) }}
/// A point on the instrument `a`.
script fn on_a(x: length) -> pose in a.inst {{ pose(x, mm(0), mm(50)) }}
protocol p(z: length = -60 mm) {{
  move r1 to pose(x: 450 mm, y: 0 mm, z: 300 mm, roll: 180 deg) in world
  let p = pose(z: -60 mm) in r1.tool
  move r2 to p
  let q = pose(z: z) in r1.tool
  move r2 to q
  move r2 to lift(p)
  localize a using cv + touch with r1
  localize b using cv with r1
  for s in [a, b] {{
    move r2 to s.handover + offset(z: 30 mm)
  }}
  let d = -80 mm
  move r2 to on_a(d)
  pick plate: microplate_96 from rack with r2
  place plate at pose(x: 40 mm, y: 40 mm, z: 12 mm) in b.marker with r2
}}
",
        cell(false)
    );
    let plan = plan(&source);
    // The pose `p` holds is in r1's tool frame, which resolves through r1's last pose; with no
    // mobile base, r1's and r2's base frames are fixed. The checker knows `p` (the same pose on
    // every run), so the plan carries the pose itself and the step reads no variable.
    assert_eq!(claims_of(step_of(&plan, &source, "move r2 to p")), (set([arm("r2")]), set([arm("r1")])));
    // A script's pose is in the frame it declares (or, undeclared, that of a pose it was given);
    // `lift(p)` ran at check time, so its pose is a constant of the plan too.
    assert_eq!(claims_of(step_of(&plan, &source, "move r2 to lift(p)")), (set([arm("r2")]), set([arm("r1")])));
    // A parameter's value is only known for the run: `q` stays a variable, and the step reads it.
    assert_eq!(claims_of(step_of(&plan, &source, "move r2 to q")), (set([arm("r2")]), set([arm("r1"), var("q")])));
    // `on_a(d)` with the `d` the checker knows ran at check time: a pose on `a`.
    assert_eq!(claims_of(step_of(&plan, &source, "move r2 to on_a(d)")), (set([arm("r2")]), set([frames("a")])));
    // A localization writes the station's frames and uses the station, the arm and its camera.
    let camera = Resource::Camera("wrist".to_string());
    assert_eq!(claims_of(step_of(&plan, &source, "localize a")), (set([arm("r1"), camera.clone(), frames("a"), station("a")]), set([])));
    // The loop variable names `a` or `b`: the move reads both stations' frames.
    let (written, read) = claims_of(step_of(&plan, &source, "move r2 to s.handover"));
    assert_eq!(read, set([frames("a"), frames("b"), var("s")]));
    assert!(written.contains(&arm("r2")), "{written:?}");
    // A plate put down in `b`'s marker frame goes into `b`.
    assert_eq!(claims_of(step_of(&plan, &source, "place plate")), (set([arm("r2"), station("b")]), set([frames("b")])));
}

#[test]
fn on_a_mobile_base_the_base_is_claimed_by_what_it_carries() {
    let source = protocol(
        true,
        "  goto a
  localize a using vl + touch with r1
  move r2 to pose(x: 450 mm, y: 0 mm, z: 300 mm, roll: 180 deg) in world
  goto b
",
    );
    let plan = plan(&source);
    let base = Resource::Base("simo".to_string());
    // The base carries both arms: it moves them, and every station's localization goes stale.
    assert_eq!(
        claims_of(step_of(&plan, &source, "goto b")),
        (set([arm("r1"), arm("r2"), base.clone(), frames("a"), frames("b"), station("b")]), set([]))
    );
    // A move reads where the base is, under the arm's base frame; docking on the VL marker
    // moves the base and everything on it. (The camera of the arm named is claimed whatever the
    // strategy.)
    assert_eq!(claims_of(step_of(&plan, &source, "move r2")), (set([arm("r2")]), set([base.clone()])));
    assert_eq!(
        claims_of(step_of(&plan, &source, "localize a")),
        (set([arm("r1"), arm("r2"), base, Resource::Camera("wrist".to_string()), frames("a"), station("a")]), set([]))
    );
}

// --- what still runs at once, and what no longer does -----------------------------------------

fn timeline_entry<'r>(run: &'r DryRun, plan: &Plan, source: &str, text: &str) -> &'r labflow_runtime::exec::TimelineEntry {
    let id = step_at(plan, source, text);
    run.run.timeline.iter().find(|e| e.step == id).expect("in the timeline")
}

fn overlap_in_time(a: &labflow_runtime::exec::TimelineEntry, b: &labflow_runtime::exec::TimelineEntry) -> bool {
    a.start < b.start + b.duration && b.start < a.start + a.duration
}

#[test]
fn steps_that_only_read_the_same_variable_run_at_once() {
    // Both moves read `p` and change nothing the other uses: they share it.
    let source = protocol(
        false,
        "  let p = pose(x: 450 mm, y: 0 mm, z: 300 mm, roll: 180 deg) in world
  move r1 to p + offset(y: 100 mm)
  move r2 to p + offset(y: -100 mm)
",
    );
    let plan = plan(&source);
    let run = traced_run(&plan, 1, Vec::new());
    assert!(overlap_in_time(timeline_entry(&run, &plan, &source, "move r1"), timeline_entry(&run, &plan, &source, "move r2")));
    assert!(collisions(&run.run.trace).is_empty());
}

#[test]
fn an_instrument_runs_while_the_base_drives_to_the_next() {
    // The base leaving makes `a`'s frames stale but does not touch the instrument: its six-minute
    // run and the drive to `b` overlap.
    let source = protocol(
        true,
        "  pick plate: microplate_96 from rack with r2
  goto a
  localize a using cv + touch with r1
  a.receive
  place plate at a.handover with r2
  a.run
  goto b
",
    );
    let plan = plan(&source);
    let run = traced_run(&plan, 1, Vec::new());
    assert!(run.run.failure.is_none(), "{:?}", run.run.failure);
    let (running, driving) = (timeline_entry(&run, &plan, &source, "a.run"), timeline_entry(&run, &plan, &source, "goto b"));
    assert!((running.duration - 360.0).abs() < 1e-6);
    assert!(overlap_in_time(running, driving), "{running:?} {driving:?}");
    assert!(collisions(&run.run.trace).is_empty());
}

#[test]
fn a_wait_inside_a_loop_waits_for_the_steps_before_the_loop() {
    // The slow move takes about 10 s (its distance at 20 mm/s). The loop holds a wait, so the
    // loop is a barrier: its wait starts once the move is done, not beside it.
    let source = protocol(
        false,
        "  move r2 to pose(x: 500 mm, y: -100 mm, z: 250 mm, roll: 180 deg) in world speed 20 mm/s
  repeat 1 {
    wait 1 s
    move r1 to pose(x: 450 mm, y: 100 mm, z: 300 mm, roll: 180 deg) in world
  }
",
    );
    let plan = plan(&source);
    assert!(step_of(&plan, &source, "repeat 1").barrier);
    let run = traced_run(&plan, 1, Vec::new());
    let (slow, wait) = (timeline_entry(&run, &plan, &source, "move r2"), timeline_entry(&run, &plan, &source, "wait 1 s"));
    assert!(slow.duration > 5.0, "{slow:?}");
    assert!(wait.start >= slow.start + slow.duration - 1e-9, "{slow:?} {wait:?}");
}

#[test]
fn a_localization_the_run_turns_into_docking_runs_alone() {
    // With `cv`, the localization and the slow move of r2 share only the base, which both read:
    // they overlap. `--strategy vl` makes the localization dock, which moves the base: it then
    // runs alone, and the move waits for it.
    let source = protocol(
        true,
        "  goto a
  localize a using cv with r1
  move r2 to pose(x: 500 mm, y: -100 mm, z: 250 mm, roll: 180 deg) in world speed 20 mm/s
",
    );
    let plan = plan(&source);
    let run = traced_run(&plan, 1, Vec::new());
    assert!(overlap_in_time(timeline_entry(&run, &plan, &source, "localize"), timeline_entry(&run, &plan, &source, "move r2")));

    let mut options = DryRunOptions { sim: SimConfig { seed: 1, ..SimConfig::default() }, ..DryRunOptions::default() };
    options.exec.trace = true;
    options.exec.strategy = Some((Some(Rough::Vl), false));
    options.customize = Some(recorders(&plan.lab));
    let run = dry_run(&plan, &options);
    assert!(run.run.failure.is_none(), "{:?}", run.run.failure);
    let (docking, moving) = (timeline_entry(&run, &plan, &source, "localize"), timeline_entry(&run, &plan, &source, "move r2"));
    assert!(moving.start >= docking.start + docking.duration - 1e-9, "{docking:?} {moving:?}");
    assert!(collisions(&run.run.trace).is_empty());
}

#[test]
fn the_reference_workflows_claim_everything_they_touch() {
    for file in [
        concat!(env!("CARGO_MANIFEST_DIR"), "/../../protocols/cmc.lab"),
        concat!(env!("CARGO_MANIFEST_DIR"), "/../../protocols/qr_sort.lab"),
        concat!(env!("CARGO_MANIFEST_DIR"), "/../../protocols/scanner_pick.lab"),
    ] {
        let checked = labflow_check::check_file(Path::new(file), &labflow_check::loader::DiskFileSystem).expect("readable");
        let plan = checked.plan(None, &[]).expect("plans");
        let run = traced_run(&plan, 3, Vec::new());
        assert!(run.run.failure.is_none(), "{file}: {:?}", run.run.failure);
        let found = collisions(&run.run.trace);
        assert!(found.is_empty(), "{file}: {}", found.iter().map(|c| describe(c, &plan)).collect::<Vec<_>>().join("\n"));
        assert_eq!(unclaimed(&plan, &run.run.trace), Vec::<String>::new(), "{file}");
    }
}
