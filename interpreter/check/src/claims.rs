//! What each step reads and what it changes: the resources a step claims.
//!
//! The executor runs two steps of a block at once only when neither changes a resource the other
//! reads or changes (see the runtime's `exec::schedule::conflicts`), so a step must claim every
//! resource whose state it depends on, not only the device it drives. Here is where that is worked out, once, for every
//! kind of step; the lowering stores the result in each [`Step`] (`resources` and `reads`).
//!
//! What the executor reads and writes, and so what a step claims:
//!
//! - A frame is resolved to `world` through a chain ([`frame_reads`]): an arm's tool frame reads
//!   that arm's last pose (the arm), an arm's base frame reads the mobile base that carries the
//!   arm, a camera's frame reads the camera and whatever it is mounted on, a station's `inst` and
//!   `marker` frames read the station's localization ([`Resource::Frames`]), a landmark reads the
//!   frame it is declared in.
//! - A value held in a variable is resolved where it is used, so the lowering follows what each
//!   variable may hold (its *origin*: `let p = pose(...) in r1.tool` makes every later use of `p`
//!   read `r1`; a loop over `[a, b]` makes its variable read both stations' frames).
//! - A move, pick, place, grip or release writes its arm (the arm's pose and its gripper); a pick
//!   or place also uses every station it reaches into (the plate goes in or out) and the zones it
//!   may take a part from. `localize` writes the station's frames and uses the station, the arm,
//!   its camera and probe (and the base and every arm on it when it docks). `goto` writes the
//!   base, every arm the base carries and every station's frames (the base moved: they are
//!   stale). `scan` uses the camera, moves the arm it is on and writes the zone's `empty`;
//!   `measure` uses the scanner and its camera and reads the landmarks' frames.
//! - `wait` and `wait for` are barriers: they wait for every step before them and hold back every
//!   step after them, and so is any step with a barrier inside it.

use crate::model::{Frame, Lab};
use crate::plan::{Expr, FramePath, Handler, PlanValue, Resource, Rough, StationRef, Step, StepKind};
use crate::script::{ScriptSet, ScriptType};
use crate::types::Kind;
use std::collections::BTreeSet;

/// How a step uses a resource.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Access {
    /// Its state is read: other readers may share it.
    Read,
    /// It is changed or used exclusively: nothing else may read or change it meanwhile.
    Write,
}

/// What a step reads and writes.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Claims {
    pub reads: BTreeSet<Resource>,
    pub writes: BTreeSet<Resource>,
    /// Runs alone: it waits for every step before it and every step after it waits for it.
    pub barrier: bool,
}

impl Claims {
    pub fn barrier() -> Claims {
        Claims { barrier: true, ..Claims::default() }
    }

    pub fn read(&mut self, resource: Resource) {
        self.reads.insert(resource);
    }

    pub fn write(&mut self, resource: Resource) {
        self.writes.insert(resource);
    }

    pub fn extend(&mut self, other: Claims) {
        self.reads.extend(other.reads);
        self.writes.extend(other.writes);
        self.barrier |= other.barrier;
    }

    /// The claims a plan step carries: its `resources`, of which `reads` are only read.
    pub fn of(step: &Step) -> Claims {
        let reads: BTreeSet<Resource> = step.reads.iter().cloned().collect();
        let writes = step.resources.iter().filter(|r| !reads.contains(r)).cloned().collect();
        Claims { reads, writes, barrier: step.barrier }
    }

    /// Every resource claimed, read or written, in order (a plan step's `resources`).
    pub fn resources(&self) -> Vec<Resource> {
        self.reads.union(&self.writes).cloned().collect()
    }

    /// The resources only read (a plan step's `reads`).
    pub fn shared(&self) -> Vec<Resource> {
        self.reads.difference(&self.writes).cloned().collect()
    }

    /// Drops what another claim already covers: a station named through a variable stands for
    /// every station, so named ones beside it add nothing.
    fn simplify(&mut self) {
        if self.writes.iter().any(|r| matches!(r, Resource::Station(StationRef::Var(_)))) {
            self.writes.retain(|r| !matches!(r, Resource::Station(StationRef::Name(_))));
        }
    }
}

/// Whether two claimed resources may be the same thing: equal, or a station named through a
/// variable (which may be any station) and a station.
pub fn overlap(a: &Resource, b: &Resource) -> bool {
    a == b
        || matches!(
            (a, b),
            (Resource::Station(StationRef::Var(_)), Resource::Station(_)) | (Resource::Station(_), Resource::Station(StationRef::Var(_)))
        )
}

/// What the lowering knows about the names a step's expressions use.
pub trait Origins {
    /// What resolving the value a variable or parameter holds may read (the frames its poses are
    /// in, the stations it may name, ...); `None` when the name is not known here.
    fn origin(&self, name: &str) -> Option<&BTreeSet<Resource>>;
}

/// Everything claims are worked out from.
pub struct Context<'a> {
    pub lab: &'a Lab,
    /// The script functions, whose declared results may carry frames.
    pub scripts: Option<&'a ScriptSet>,
    pub origins: &'a dyn Origins,
}

/// What resolving `frame` to `world` reads, as the executor does it (`Executor::world_from`).
pub fn frame_reads(lab: &Lab, frame: &Frame, out: &mut BTreeSet<Resource>) {
    frame_reads_depth(lab, frame, out, 0);
}

fn frame_reads_depth(lab: &Lab, frame: &Frame, out: &mut BTreeSet<Resource>, depth: usize) {
    // The executor refuses a chain this long (it is a loop), before going further.
    if depth > 8 {
        return;
    }
    match frame {
        Frame::World => {}
        Frame::ArmBase(arm) => {
            if let Some(base) = lab.base_of(arm) {
                out.insert(Resource::Base(base.name.clone()));
            }
            if let Some(mount) = lab.arm(arm).and_then(|a| a.mount.as_ref()) {
                frame_reads_depth(lab, &mount.frame, out, depth + 1);
            }
        }
        Frame::ArmTool(arm) => {
            out.insert(Resource::Arm(arm.clone()));
            frame_reads_depth(lab, &Frame::ArmBase(arm.clone()), out, depth + 1);
        }
        Frame::Camera(camera) => {
            out.insert(Resource::Camera(camera.clone()));
            if let Some(on) = lab.camera(camera).and_then(|c| c.on.as_ref()) {
                frame_reads_depth(lab, on, out, depth + 1);
            }
        }
        Frame::Inst(station) | Frame::Marker(station) => {
            out.insert(Resource::Frames(station.clone()));
        }
        Frame::Landmark(set, id) => {
            if let Some((_, pose)) = lab.marker_set(set).and_then(|s| s.markers.iter().find(|(i, _)| i == id)) {
                frame_reads_depth(lab, &pose.frame, out, depth + 1);
            }
        }
    }
}

/// What resolving any pose an entity stands for, or any frame of it, may read.
pub fn entity_reads(lab: &Lab, kind: Kind, name: &str, out: &mut BTreeSet<Resource>) {
    match kind {
        Kind::Station => {
            out.insert(Resource::Frames(name.to_string()));
            if let Some(at) = lab.station(name).and_then(|s| s.at.as_ref()) {
                frame_reads(lab, &at.frame, out);
            }
        }
        Kind::Arm => {
            frame_reads(lab, &Frame::ArmTool(name.to_string()), out);
            if let Some(home) = lab.arm(name).and_then(|a| a.home.as_ref()) {
                frame_reads(lab, &home.frame, out);
            }
        }
        Kind::Camera => frame_reads(lab, &Frame::Camera(name.to_string()), out),
        Kind::Storage => {
            if let Some(storage) = lab.storage(name) {
                frame_reads(lab, &storage.at.frame, out);
            }
        }
        Kind::Zone => {
            out.insert(Resource::Zone(name.to_string()));
            if let Some(zone) = lab.zone(name) {
                frame_reads(lab, &zone.observe.frame, out);
                frame_reads(lab, &zone.frame, out);
            }
        }
        Kind::Bins => {
            for (_, pose) in lab.bins(name).map(|b| b.entries.as_slice()).unwrap_or_default() {
                frame_reads(lab, &pose.frame, out);
            }
        }
        Kind::Markers => {
            for (id, _) in lab.marker_set(name).map(|s| s.markers.as_slice()).unwrap_or_default() {
                frame_reads(lab, &Frame::Landmark(name.to_string(), *id), out);
            }
        }
        Kind::Scanner => {
            if let Some(scanner) = lab.scanner(name) {
                frame_reads(lab, &Frame::Camera(scanner.camera.clone()), out);
                entity_reads(lab, Kind::Markers, &scanner.markers, out);
            }
        }
        Kind::Base => {
            out.insert(Resource::Base(name.to_string()));
        }
        Kind::Button | Kind::Scripts => {}
    }
}

/// Everything a value whose origin is unknown could read: every frame of the cell.
pub fn everything(lab: &Lab, out: &mut BTreeSet<Resource>) {
    for arm in &lab.arms {
        entity_reads(lab, Kind::Arm, &arm.name, out);
    }
    for camera in &lab.cameras {
        entity_reads(lab, Kind::Camera, &camera.name, out);
    }
    for station in &lab.stations {
        entity_reads(lab, Kind::Station, &station.name, out);
    }
    for zone in &lab.zones {
        entity_reads(lab, Kind::Zone, &zone.name, out);
    }
    for set in &lab.markers {
        entity_reads(lab, Kind::Markers, &set.name, out);
    }
    for base in &lab.bases {
        out.insert(Resource::Base(base.name.clone()));
    }
}

/// What resolving a plan constant may read.
pub fn plan_value_reads(lab: &Lab, value: &PlanValue, out: &mut BTreeSet<Resource>) {
    match value {
        PlanValue::Pose { pose } => {
            if let Some(frame) = &pose.frame {
                frame_reads(lab, frame, out);
            }
        }
        PlanValue::Point { frame: Some(frame), .. } => frame_reads(lab, frame, out),
        PlanValue::Tuple { items } | PlanValue::List { items } => items.iter().for_each(|i| plan_value_reads(lab, i, out)),
        PlanValue::Entity { kind, name } => entity_reads(lab, *kind, name, out),
        PlanValue::Bool { .. }
        | PlanValue::Text { .. }
        | PlanValue::Count { .. }
        | PlanValue::Number { .. }
        | PlanValue::Quantity { .. }
        | PlanValue::Point { frame: None, .. }
        | PlanValue::Offset { .. }
        | PlanValue::Filter { .. } => {}
    }
}

fn script_type_reads(lab: &Lab, ty: &ScriptType, out: &mut BTreeSet<Resource>) {
    match ty {
        ScriptType::Pose { frame: Some(frame) } => frame_reads(lab, frame, out),
        ScriptType::List { item } | ScriptType::Map { item } => script_type_reads(lab, item, out),
        _ => {}
    }
}

impl Context<'_> {
    fn origin_reads(&self, name: &str, out: &mut BTreeSet<Resource>) {
        match self.origins.origin(name) {
            Some(origin) => out.extend(origin.iter().cloned()),
            None => everything(self.lab, out),
        }
    }

    /// What evaluating an expression reads from the run's state: the variables it names and the
    /// zones whose `empty` it asks. Frames are not resolved by evaluation.
    pub fn eval_reads(&self, expr: &Expr, out: &mut BTreeSet<Resource>) {
        match expr {
            Expr::Var { name } => {
                out.insert(Resource::Var(name.clone()));
            }
            Expr::Member { base, member } => {
                self.eval_reads(base, out);
                if member == "empty" {
                    let mut value = BTreeSet::new();
                    self.value_reads(base, &mut value);
                    out.extend(value.into_iter().filter(|r| matches!(r, Resource::Zone(_))));
                }
            }
            Expr::Index { base, index } => {
                self.eval_reads(base, out);
                self.eval_reads(index, out);
            }
            Expr::Call { args, .. } => args.iter().for_each(|a| self.eval_reads(&a.value, out)),
            Expr::List { items } | Expr::Tuple { items, .. } => items.iter().for_each(|i| self.eval_reads(i, out)),
            Expr::Unary { operand, .. } => self.eval_reads(operand, out),
            Expr::Binary { lhs, rhs, .. } => {
                self.eval_reads(lhs, out);
                self.eval_reads(rhs, out);
            }
            Expr::InFrame { value, frame } => {
                self.eval_reads(value, out);
                if let FramePath::Of { base, .. } = frame {
                    self.eval_reads(base, out);
                }
            }
            Expr::Const { .. } | Expr::Param { .. } | Expr::Entity { .. } => {}
        }
    }

    /// What evaluating an expression and resolving the frames of its value may read.
    pub fn value_reads(&self, expr: &Expr, out: &mut BTreeSet<Resource>) {
        match expr {
            Expr::Const { value } => plan_value_reads(self.lab, value, out),
            Expr::Param { name } => self.origin_reads(name, out),
            Expr::Var { name } => {
                out.insert(Resource::Var(name.clone()));
                self.origin_reads(name, out);
            }
            Expr::Entity { kind, name } => entity_reads(self.lab, *kind, name, out),
            Expr::Member { base, .. } => self.value_reads(base, out),
            Expr::Index { base, index } => {
                self.value_reads(base, out);
                self.value_reads(index, out);
            }
            Expr::Call { function, args } => {
                args.iter().for_each(|a| self.value_reads(&a.value, out));
                // A script's pose has no frame, the frame of a pose it was given, or the one its
                // signature declares.
                if let Some(signature) = self.scripts.and_then(|s| s.function(function)) {
                    script_type_reads(self.lab, &signature.ret, out);
                }
            }
            Expr::List { items } | Expr::Tuple { items, .. } => items.iter().for_each(|i| self.value_reads(i, out)),
            Expr::Unary { operand, .. } => self.value_reads(operand, out),
            Expr::Binary { lhs, rhs, .. } => {
                self.value_reads(lhs, out);
                self.value_reads(rhs, out);
            }
            Expr::InFrame { value, frame } => {
                self.value_reads(value, out);
                match frame {
                    FramePath::Known { frame } => frame_reads(self.lab, frame, out),
                    FramePath::Of { base, .. } => self.value_reads(base, out),
                }
            }
        }
    }

    /// What a variable bound to this expression holds for later steps to resolve: its value's
    /// reads, without the variables it was computed from (those were read once, when it was
    /// bound).
    pub fn origin_of(&self, expr: &Expr) -> BTreeSet<Resource> {
        let mut out = BTreeSet::new();
        self.value_reads(expr, &mut out);
        out.retain(|r| !matches!(r, Resource::Var(_)));
        out
    }

    /// What the detections of a scan of `zone` hold: poses in the zone's frame, parts on it.
    pub fn scan_origin(&self, zone: &str) -> BTreeSet<Resource> {
        let mut out = BTreeSet::from([Resource::Zone(zone.to_string())]);
        if let Some(zone) = self.lab.zone(zone) {
            frame_reads(self.lab, &zone.frame, &mut out);
        }
        out
    }

    /// What a measured pose holds: a pose in the frame of the scanner's landmarks.
    pub fn measure_origin(&self, source: &Expr) -> BTreeSet<Resource> {
        let mut out = BTreeSet::new();
        for scanner in self.scanners(source) {
            if let Some(set) = self.lab.scanner(&scanner).map(|s| s.markers.clone()) {
                entity_reads(self.lab, Kind::Markers, &set, &mut out);
            }
        }
        out
    }

    /// The scanners a `measure` source may read: the one it names, or any.
    fn scanners(&self, source: &Expr) -> Vec<String> {
        if let Expr::Member { base, .. } = source {
            if let Expr::Entity { kind: Kind::Scanner, name } = base.as_ref() {
                return vec![name.clone()];
            }
        }
        self.lab.scanners.iter().map(|s| s.name.clone()).collect()
    }

    /// The stations a station expression may name.
    fn stations(&self, station: &Expr) -> Vec<String> {
        match station {
            Expr::Entity { kind: Kind::Station, name } => vec![name.clone()],
            Expr::Const { value: PlanValue::Entity { kind: Kind::Station, name } } => vec![name.clone()],
            other => {
                // A variable over stations holds their frames in its origin.
                let mut reads = BTreeSet::new();
                self.value_reads(other, &mut reads);
                let named: Vec<String> = reads
                    .into_iter()
                    .filter_map(|r| match r {
                        Resource::Frames(s) => Some(s),
                        _ => None,
                    })
                    .collect();
                if named.is_empty() {
                    self.lab.stations.iter().map(|s| s.name.clone()).collect()
                } else {
                    named
                }
            }
        }
    }

    /// The claims of one step of this kind, its nested bodies included.
    pub fn claims(&self, kind: &StepKind) -> Claims {
        let lab = self.lab;
        let mut c = Claims::default();
        match kind {
            StepKind::Let { name, value } => {
                c.write(Resource::Var(name.clone()));
                self.eval_reads(value, &mut c.reads);
            }
            StepKind::Goto { base, station } => {
                if let Some(base) = lab.bases.iter().find(|b| b.name == *base) {
                    self.carried(&base.name, &mut c);
                }
                // The base moves: every station's localization goes stale.
                for s in &lab.stations {
                    c.write(Resource::Frames(s.name.clone()));
                }
                c.writes.extend(station_resource(station));
                self.eval_reads(station, &mut c.reads);
            }
            StepKind::Localize { station, rough, arm, .. } => {
                c.writes.extend(station_resource(station));
                for s in self.stations(station) {
                    c.write(Resource::Frames(s));
                }
                if let Some(arm) = arm {
                    c.write(Resource::Arm(arm.clone()));
                    frame_reads(lab, &Frame::ArmBase(arm.clone()), &mut c.reads);
                    for camera in arm_cameras(lab, arm) {
                        frame_reads(lab, &Frame::Camera(camera.clone()), &mut c.reads);
                        c.write(Resource::Camera(camera));
                    }
                }
                if rough.is_some_and(Rough::docks) {
                    // Docking moves the base, and every arm it carries with it.
                    if let Some(base) = lab.bases.first() {
                        self.carried(&base.name, &mut c);
                    }
                }
                self.eval_reads(station, &mut c.reads);
            }
            StepKind::Pick { from: target, arm, .. } | StepKind::Place { at: target, arm, .. } => {
                self.handling(arm, &mut c);
                let mut reads = BTreeSet::new();
                self.value_reads(target, &mut reads);
                for r in &reads {
                    match r {
                        // The plate goes into or out of the station whose frames the target is in.
                        Resource::Frames(s) => c.write(Resource::Station(StationRef::Name(s.clone()))),
                        // A part is taken from the zone it was detected on.
                        Resource::Zone(z) => c.write(Resource::Zone(z.clone())),
                        _ => {}
                    }
                }
                c.writes.extend(target_station(target));
                c.reads.extend(reads);
            }
            StepKind::Grip { arm, .. } | StepKind::Release { arm, .. } => self.handling(arm, &mut c),
            StepKind::Move { arm, to, speed } => {
                c.write(Resource::Arm(arm.clone()));
                frame_reads(lab, &Frame::ArmBase(arm.clone()), &mut c.reads);
                self.value_reads(to, &mut c.reads);
                if let Some(speed) = speed {
                    self.eval_reads(speed, &mut c.reads);
                }
            }
            StepKind::Action { station, .. } => {
                c.writes.extend(station_resource(station));
                self.eval_reads(station, &mut c.reads);
            }
            // A wait is about time and a trigger about the world outside (a person, a button):
            // they order everything around them.
            StepKind::Wait { .. } | StepKind::WaitFor { .. } => return Claims::barrier(),
            StepKind::Scan { into, zone, camera } => {
                c.write(Resource::Camera(camera.clone()));
                c.write(Resource::Zone(zone.clone()));
                frame_reads(lab, &Frame::Camera(camera.clone()), &mut c.reads);
                if let Some(Frame::ArmTool(arm)) = lab.camera(camera).and_then(|c| c.on.clone()) {
                    // The camera's arm goes to the zone's observation pose.
                    c.write(Resource::Arm(arm.clone()));
                    frame_reads(lab, &Frame::ArmBase(arm), &mut c.reads);
                }
                if let Some(zone) = lab.zone(zone) {
                    frame_reads(lab, &zone.observe.frame, &mut c.reads);
                }
                c.writes.extend(into.iter().map(|v| Resource::Var(v.clone())));
            }
            StepKind::Measure { into, source, frames, reject } => {
                for scanner in self.scanners(source) {
                    c.write(Resource::Scanner(scanner.clone()));
                    if let Some(scanner) = lab.scanner(&scanner) {
                        c.write(Resource::Camera(scanner.camera.clone()));
                        frame_reads(lab, &Frame::Camera(scanner.camera.clone()), &mut c.reads);
                        entity_reads(lab, Kind::Markers, &scanner.markers, &mut c.reads);
                    }
                }
                c.writes.extend(into.iter().map(|v| Resource::Var(v.clone())));
                for e in std::iter::once(source).chain(std::iter::once(frames)).chain(reject.iter()) {
                    self.eval_reads(e, &mut c.reads);
                }
            }
            StepKind::Log { args } => args.iter().for_each(|a| self.eval_reads(a, &mut c.reads)),
            StepKind::Assert { condition, message } => {
                for e in std::iter::once(condition).chain(message.iter()) {
                    self.eval_reads(e, &mut c.reads);
                }
            }
            StepKind::Repeat { count, .. } => self.eval_reads(count, &mut c.reads),
            StepKind::RepeatUntil { condition, .. } => self.eval_reads(condition, &mut c.reads),
            StepKind::ForEach { var, index, list, .. } => {
                c.write(Resource::Var(var.clone()));
                c.writes.extend(index.iter().map(|i| Resource::Var(i.clone())));
                self.eval_reads(list, &mut c.reads);
            }
            StepKind::ForRange { var, start, end, .. } => {
                c.write(Resource::Var(var.clone()));
                self.eval_reads(start, &mut c.reads);
                self.eval_reads(end, &mut c.reads);
            }
            // The run stops here: nothing runs beside it, and nothing after it starts.
            StepKind::Abort { .. } => return Claims::barrier(),
            StepKind::If { branches, .. } => branches.iter().for_each(|b| self.eval_reads(&b.condition, &mut c.reads)),
        }
        for body in kind.bodies() {
            for step in body {
                c.extend(Claims::of(step));
            }
        }
        c.simplify();
        c
    }

    /// What a step's failure handler adds: the retry count it evaluates and the recover block it
    /// may run.
    pub fn handler_claims(&self, handler: &Handler) -> Claims {
        let mut c = Claims::default();
        if let Some(retry) = &handler.retry {
            self.eval_reads(retry, &mut c.reads);
        }
        for step in handler.recover.iter().flatten() {
            c.extend(Claims::of(step));
        }
        c.simplify();
        c
    }

    /// A base and every arm it carries move.
    fn carried(&self, base: &str, c: &mut Claims) {
        c.write(Resource::Base(base.to_string()));
        if let Some(base) = self.lab.bases.iter().find(|b| b.name == base) {
            for arm in &base.arms {
                c.write(Resource::Arm(arm.clone()));
            }
        }
    }

    /// A pick, place, grip or release: the arm and its gripper, where the arm's base is, and the
    /// zones in the arm's frames a grip may take a part from.
    fn handling(&self, arm: &str, c: &mut Claims) {
        c.write(Resource::Arm(arm.to_string()));
        frame_reads(self.lab, &Frame::ArmBase(arm.to_string()), &mut c.reads);
        for zone in &self.lab.zones {
            if zone.frame == Frame::ArmBase(arm.to_string()) || zone.frame == Frame::ArmTool(arm.to_string()) {
                c.write(Resource::Zone(zone.name.clone()));
            }
        }
    }
}

/// The cameras an arm carries: the one its `camera:` names and any declared on its tool.
fn arm_cameras(lab: &Lab, arm: &str) -> BTreeSet<String> {
    let mut cameras: BTreeSet<String> = lab.arm(arm).and_then(|a| a.camera.clone()).into_iter().collect();
    cameras.extend(lab.cameras.iter().filter(|c| c.on == Some(Frame::ArmTool(arm.to_string()))).map(|c| c.name.clone()));
    cameras
}

/// The station a station expression names (directly, or through a variable).
pub fn station_resource(station: &Expr) -> Option<Resource> {
    match station {
        Expr::Entity { kind: Kind::Station, name } => Some(Resource::Station(StationRef::Name(name.clone()))),
        Expr::Const { value: PlanValue::Entity { kind: Kind::Station, name } } => Some(Resource::Station(StationRef::Name(name.clone()))),
        Expr::Var { name } => Some(Resource::Station(StationRef::Var(name.clone()))),
        _ => None,
    }
}

/// The station whose handover a pick or place goes to, if it is one (`s`, `s.handover + ...`).
fn target_station(target: &Expr) -> Option<Resource> {
    match target {
        Expr::Entity { kind: Kind::Station, .. } => station_resource(target),
        Expr::Var { .. } => None,
        Expr::Member { base, member } if member == "handover" => station_resource(base),
        Expr::Binary { lhs, .. } => target_station(lhs),
        _ => None,
    }
}
