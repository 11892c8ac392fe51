//! The step plan: what a checked protocol compiles to, and what an executor runs.
//!
//! A plan is versioned JSON ([`FORMAT`]). It keeps the protocol's structure: loops stay loops and
//! data-dependent branches stay branches (the QR loop is not unrolled), so a plan is as long as
//! its protocol. Every step carries the source span it came from and the resources it claims
//! (everything whose state it reads or changes, worked out in [`crate::claims`]), so that an
//! executor can run steps that cannot collide at once and report failures at the line that
//! caused them. Expressions the checker could compute are constants; the rest is kept
//! as expressions over parameters, variables and lab entities for the executor to evaluate.

use crate::claims;
use crate::eval::{Eval, Names};
use crate::model::{self, Frame};
use crate::source::{Location, SourceMap};
use crate::symbols::Symbols;
use crate::types::{Kind, PoseValue, Ty, Typed, Value};
use crate::units::{Dim, Num};
use labflow_grammar::ast::{self, ExprKind, Rhs, StmtKind};
use labflow_grammar::{Diagnostic, Span};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeSet, HashMap};

/// The plan format; a reader refuses any other. Version 2: the lab's forces are newtons (version 1
/// carried thousandths of a newton where it said newtons, so a version-1 plan must never be read
/// as this one), and every arm carries its speed and force limits.
pub const FORMAT: &str = "labflow-plan/2";

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    pub format: String,
    pub protocol: String,
    /// The file the protocol is in.
    pub source: String,
    pub params: Vec<Param>,
    pub lab: model::Lab,
    pub steps: Vec<Step>,
    /// The script functions the steps may call, with their sources.
    #[serde(default, skip_serializing_if = "crate::script::ScriptSet::is_empty")]
    pub scripts: crate::script::ScriptSet,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Param {
    pub name: String,
    #[serde(rename = "type")]
    pub ty: String,
    pub value: PlanValue,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Step {
    /// Unique within the plan, in source order.
    pub id: u32,
    pub location: Location,
    /// Byte span in the source file.
    pub span: (u32, u32),
    /// Everything the step claims: each resource whose state it reads or changes.
    pub resources: Vec<Resource>,
    /// Those of `resources` it only reads, which other readers may share; it changes (or uses
    /// alone) the rest. A plan without this field shares nothing.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub reads: Vec<Resource>,
    /// The step runs alone in its block: it waits for every step before it, and every step after
    /// it waits for it (a `wait`, a `wait for`, and any step with one inside). A step that claims
    /// nothing is a barrier too.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub barrier: bool,
    #[serde(flatten)]
    pub kind: StepKind,
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub on_failure: Option<Handler>,
}

/// `on failure retry N` and `recover { ... }`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Handler {
    pub retry: Option<Expr>,
    pub recover: Option<Vec<Step>>,
}

/// Something a step reads or changes while it runs.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(tag = "kind", content = "of", rename_all = "snake_case")]
pub enum Resource {
    /// An arm: its pose (what its tool frame resolves through), its gripper and its probe.
    Arm(String),
    /// A mobile base: where it is, which the base frames of the arms it carries depend on.
    Base(String),
    Camera(String),
    Scanner(String),
    /// A station's instrument (its actions, the plate it holds), by name or through a variable.
    Station(StationRef),
    /// A station's localized frames (`inst`, `marker`): written by `localize`, made stale by
    /// `goto`.
    Frames(String),
    /// A zone: the parts on it and whether it is `empty`.
    Zone(String),
    /// A variable the step reads or writes.
    Var(String),
}

impl Resource {
    /// Whether it is a device (an arm, a base, a camera, a scanner, an instrument), as opposed to
    /// state the executor keeps (frames, zones' flags, variables).
    pub fn is_device(&self) -> bool {
        matches!(self, Resource::Arm(_) | Resource::Base(_) | Resource::Camera(_) | Resource::Scanner(_) | Resource::Station(_))
    }
}

#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(tag = "by", content = "name", rename_all = "snake_case")]
pub enum StationRef {
    Name(String),
    Var(String),
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "step", rename_all = "snake_case")]
pub enum StepKind {
    Let {
        name: String,
        value: Expr,
    },
    Goto {
        base: String,
        station: Expr,
    },
    Localize {
        station: Expr,
        rough: Option<Rough>,
        touch: bool,
        arm: Option<String>,
    },
    Pick {
        item: String,
        labware: Option<String>,
        from: Expr,
        arm: String,
    },
    Place {
        item: String,
        at: Expr,
        arm: String,
    },
    Grip {
        item: Option<String>,
        arm: String,
    },
    Release {
        arm: String,
        /// The item the protocol says it lets go, when it names one (`release plate with r2`).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        item: Option<String>,
    },
    Move {
        arm: String,
        to: Expr,
        speed: Option<Expr>,
    },
    Action {
        station: Expr,
        action: String,
    },
    Wait {
        duration: Expr,
    },
    WaitFor {
        trigger: Expr,
    },
    /// Detects and decodes QR codes; the list of detections goes into `into`.
    Scan {
        into: Option<String>,
        zone: String,
        camera: String,
    },
    /// Averages a live pose; the result goes into `into`.
    Measure {
        into: Option<String>,
        source: Expr,
        frames: Expr,
        reject: Option<Expr>,
    },
    Log {
        args: Vec<Expr>,
    },
    Assert {
        condition: Expr,
        message: Option<Expr>,
    },
    Repeat {
        count: Expr,
        body: Vec<Step>,
    },
    RepeatUntil {
        condition: Expr,
        body: Vec<Step>,
    },
    ForEach {
        var: String,
        list: Expr,
        body: Vec<Step>,
    },
    If {
        branches: Vec<Branch>,
        otherwise: Option<Vec<Step>>,
    },
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Rough {
    /// From docking on the VL marker and the station's nominal pose.
    Vl,
    /// From the fiducial marker seen by the arm's camera.
    Cv,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Branch {
    pub condition: Expr,
    pub body: Vec<Step>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "expr", rename_all = "snake_case")]
pub enum Expr {
    Const { value: PlanValue },
    Param { name: String },
    Var { name: String },
    Entity { kind: Kind, name: String },
    Member { base: Box<Expr>, member: String },
    Index { base: Box<Expr>, index: Box<Expr> },
    Call { function: String, args: Vec<Arg> },
    List { items: Vec<Expr> },
    Tuple { items: Vec<Expr>, unit: Option<String> },
    Unary { op: String, operand: Box<Expr> },
    Binary { op: String, lhs: Box<Expr>, rhs: Box<Expr> },
    InFrame { value: Box<Expr>, frame: FramePath },
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Arg {
    pub name: Option<String>,
    pub value: Expr,
}

/// A frame written in the source: `world`, or a member of an entity or variable (`s.inst`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "path", rename_all = "snake_case")]
pub enum FramePath {
    Known { frame: Frame },
    Of { base: Box<Expr>, member: Option<String> },
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum PlanValue {
    Bool {
        value: bool,
    },
    Text {
        value: String,
    },
    Count {
        value: u64,
    },
    Number {
        value: f64,
    },
    /// In the dimension's unit: mm, s, deg, N, mm/s, kg, px.
    Quantity {
        value: f64,
        unit: String,
    },
    Pose {
        pose: PlanPose,
    },
    Point {
        x: f64,
        y: f64,
        z: f64,
        frame: Option<Frame>,
    },
    Offset {
        x: f64,
        y: f64,
        z: f64,
        roll: f64,
        pitch: f64,
        yaw: f64,
    },
    Tuple {
        items: Vec<PlanValue>,
    },
    List {
        items: Vec<PlanValue>,
    },
    Entity {
        kind: Kind,
        name: String,
    },
    Filter {
        iqr: f64,
    },
}

/// A pose as in [`model::Pose`], whose frame may still be missing inside an expression.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlanPose {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub roll: f64,
    pub pitch: f64,
    pub yaw: f64,
    pub frame: Option<Frame>,
}

impl PlanValue {
    pub fn from_value(value: &Value) -> Option<PlanValue> {
        Some(match value {
            Value::Bool(b) => PlanValue::Bool { value: *b },
            Value::Text(t) => PlanValue::Text { value: t.clone() },
            Value::Num(n) => match n.as_count() {
                Some(c) => PlanValue::Count { value: c },
                None => PlanValue::Number { value: n.to_f64() },
            },
            Value::Quantity(q) => PlanValue::Quantity { value: q.display_value(), unit: q.dim.canonical_unit() },
            Value::Pose(p) => PlanValue::Pose { pose: plan_pose(p) },
            Value::Point(p, frame) => PlanValue::Point { x: p[0], y: p[1], z: p[2], frame: frame.clone() },
            Value::Offset(o) => PlanValue::Offset { x: o[0], y: o[1], z: o[2], roll: o[3], pitch: o[4], yaw: o[5] },
            Value::Tuple(items) => PlanValue::Tuple { items: items.iter().map(PlanValue::from_value).collect::<Option<Vec<_>>>()? },
            Value::List(items) => PlanValue::List { items: items.iter().map(PlanValue::from_value).collect::<Option<Vec<_>>>()? },
            Value::Entity(kind, name) => PlanValue::Entity { kind: *kind, name: name.clone() },
            Value::Filter(k) => PlanValue::Filter { iqr: *k },
            Value::Model(..) | Value::Marker(_) | Value::Frame(_) => return None,
        })
    }
}

fn plan_pose(p: &PoseValue) -> PlanPose {
    PlanPose { x: p.xyz[0], y: p.xyz[1], z: p.xyz[2], roll: p.rpy[0], pitch: p.rpy[1], yaw: p.rpy[2], frame: p.frame.clone() }
}

impl Plan {
    /// Reads a plan, refusing other formats.
    pub fn from_json(text: &str) -> Result<Plan, PlanReadError> {
        let value: serde_json::Value = serde_json::from_str(text).map_err(PlanReadError::NotJson)?;
        match value.get("format").and_then(|f| f.as_str()) {
            Some(FORMAT) => {}
            Some(other) => return Err(PlanReadError::Format(other.to_string())),
            None => return Err(PlanReadError::NoFormat),
        }
        serde_json::from_value(value).map_err(PlanReadError::Invalid)
    }

    /// Every step, depth first.
    pub fn walk(&self) -> Vec<&Step> {
        fn visit<'a>(steps: &'a [Step], out: &mut Vec<&'a Step>) {
            for step in steps {
                out.push(step);
                for body in step.kind.bodies() {
                    visit(body, out);
                }
                if let Some(Handler { recover: Some(recover), .. }) = &step.on_failure {
                    visit(recover, out);
                }
            }
        }
        let mut out = Vec::new();
        visit(&self.steps, &mut out);
        out
    }
}

impl StepKind {
    /// The nested bodies of a compound step.
    pub fn bodies(&self) -> Vec<&Vec<Step>> {
        match self {
            StepKind::Repeat { body, .. } | StepKind::RepeatUntil { body, .. } | StepKind::ForEach { body, .. } => vec![body],
            StepKind::If { branches, otherwise } => {
                let mut bodies: Vec<&Vec<Step>> = branches.iter().map(|b| &b.body).collect();
                if let Some(o) = otherwise {
                    bodies.push(o);
                }
                bodies
            }
            _ => Vec::new(),
        }
    }

    pub fn name(&self) -> &'static str {
        match self {
            StepKind::Let { .. } => "let",
            StepKind::Goto { .. } => "goto",
            StepKind::Localize { .. } => "localize",
            StepKind::Pick { .. } => "pick",
            StepKind::Place { .. } => "place",
            StepKind::Grip { .. } => "grip",
            StepKind::Release { .. } => "release",
            StepKind::Move { .. } => "move",
            StepKind::Action { .. } => "action",
            StepKind::Wait { .. } => "wait",
            StepKind::WaitFor { .. } => "wait for",
            StepKind::Scan { .. } => "scan",
            StepKind::Measure { .. } => "measure",
            StepKind::Log { .. } => "log",
            StepKind::Assert { .. } => "assert",
            StepKind::Repeat { .. } => "repeat",
            StepKind::RepeatUntil { .. } => "repeat until",
            StepKind::ForEach { .. } => "for",
            StepKind::If { .. } => "if",
        }
    }
}

/// Why a text is not a plan this labflow can run.
#[derive(Debug, thiserror::Error)]
pub enum PlanReadError {
    #[error("not a plan: {0}")]
    NotJson(serde_json::Error),
    /// The plan's `format`, another than [`FORMAT`].
    #[error("this plan has format `{0}`; this labflow reads `{FORMAT}`")]
    Format(String),
    #[error("not a plan: it has no `format` field")]
    NoFormat,
    #[error("not a valid plan: {0}")]
    Invalid(serde_json::Error),
}

/// Why a plan could not be made.
#[derive(Debug, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// The program has errors; the plan needs a clean check.
    #[error("the program has {0} error{s}; fix them first", s = plural(*.0))]
    NotChecked(usize),
    #[error("the file declares no protocol")]
    NoProtocol,
    #[error("no protocol `{name}`; the file has {}", .available.join(", "))]
    UnknownProtocol { name: String, available: Vec<String> },
    /// Several protocols and none chosen.
    #[error("the file has several protocols ({}); choose one with --protocol", .0.join(", "))]
    Ambiguous(Vec<String>),
    #[error("the protocol has no parameter `{name}`; {}", parameters(.available))]
    UnknownParam { name: String, available: Vec<String> },
    #[error("parameter `{name}`: {message}")]
    BadParam { name: String, message: String },
    /// The checker gave up on the program (`E0003`) and the caller did not accept it unchecked.
    #[error("the checker gave up on this program (E0003), so it is not checked; pass --allow-unchecked to plan it anyway")]
    Unchecked,
    /// With the parameter values given (or the defaults), the protocol has errors.
    #[error("with these parameter values the protocol has {} error{}", .0.len(), plural(.0.len()))]
    Rejected(Vec<Diagnostic>),
}

fn plural(n: usize) -> &'static str {
    if n == 1 {
        ""
    } else {
        "s"
    }
}

/// "it takes none", or "it has a, b".
fn parameters(available: &[String]) -> String {
    if available.is_empty() {
        "it takes none".to_string()
    } else {
        format!("it has {}", available.join(", "))
    }
}

// ---------------------------------------------------------------------------------------------
// Lowering

/// Names as the lowering sees them: locals have no value (they are computed at run time),
/// entities and models are what they are.
struct LowerNames<'a> {
    locals: &'a [HashMap<String, Binding>],
    symbols: &'a Symbols,
    module: usize,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Local {
    Param,
    Var,
}

/// A name in scope, and what resolving its value may read (see [`claims::Origins`]).
#[derive(Clone, Debug)]
struct Binding {
    local: Local,
    origin: BTreeSet<Resource>,
}

impl Names for LowerNames<'_> {
    fn lookup(&mut self, name: &str, _span: Span) -> Option<Typed> {
        if self.locals.iter().any(|s| s.contains_key(name)) {
            return Some(Typed::unknown());
        }
        if let Some(entity) = self.symbols.entity(name) {
            return Some(Typed::constant(Ty::Entity(entity.kind), Value::Entity(entity.kind, entity.name.clone())));
        }
        self.symbols.model(self.module, name).map(|item| crate::eval::model_typed(item.kind, &item.name))
    }

    fn candidates(&self) -> Vec<String> {
        Vec::new()
    }

    fn scripts(&self) -> Option<std::sync::Arc<crate::script::compile::Scripts>> {
        self.symbols.compiled_scripts.clone()
    }
}

pub struct Lowering<'a> {
    pub lab: &'a model::Lab,
    pub symbols: &'a Symbols,
    pub sources: &'a SourceMap,
    pub module: usize,
    locals: Vec<HashMap<String, Binding>>,
    /// What each parameter's value may read, from the values the plan gives them.
    params: HashMap<String, BTreeSet<Resource>>,
    next_id: u32,
}

impl claims::Origins for Lowering<'_> {
    fn origin(&self, name: &str) -> Option<&BTreeSet<Resource>> {
        self.locals.iter().rev().find_map(|s| s.get(name)).map(|b| &b.origin)
    }
}

impl<'a> Lowering<'a> {
    pub fn new(lab: &'a model::Lab, symbols: &'a Symbols, sources: &'a SourceMap, module: usize) -> Lowering<'a> {
        Lowering { lab, symbols, sources, module, locals: Vec::new(), params: HashMap::new(), next_id: 0 }
    }

    /// The values the protocol's parameters take, so that a step using a parameter claims what
    /// its value reads (a pose parameter's frame).
    pub fn with_params(mut self, params: &[Param]) -> Lowering<'a> {
        for p in params {
            let mut origin = BTreeSet::new();
            claims::plan_value_reads(self.lab, &p.value, &mut origin);
            self.params.insert(p.name.clone(), origin);
        }
        self
    }

    pub fn protocol(&mut self, protocol: &ast::Protocol) -> Vec<Step> {
        let mut params = HashMap::new();
        for p in &protocol.params {
            // A parameter the plan gives no value could hold anything.
            let origin = self.params.get(&p.name.name).cloned().unwrap_or_else(|| {
                let mut all = BTreeSet::new();
                claims::everything(self.lab, &mut all);
                all
            });
            params.insert(p.name.name.clone(), Binding { local: Local::Param, origin });
        }
        self.locals.push(params);
        let steps = self.body(&protocol.body);
        self.locals.pop();
        steps
    }

    fn body(&mut self, body: &ast::Body) -> Vec<Step> {
        self.locals.push(HashMap::new());
        let mut steps = Vec::new();
        for stmt in &body.stmts {
            self.stmt(stmt, &mut steps);
        }
        self.locals.pop();
        steps
    }

    /// Binds a variable in the innermost scope, holding a value whose resolution reads `origin`.
    fn declare(&mut self, name: &str, origin: BTreeSet<Resource>) {
        if let Some(scope) = self.locals.last_mut() {
            scope.insert(name.to_string(), Binding { local: Local::Var, origin });
        }
    }

    /// Items stay known for the rest of the protocol, as in the checker. An item is not a value,
    /// so it never replaces a name already bound there.
    fn declare_item(&mut self, name: &str) {
        if let Some(scope) = self.locals.first_mut() {
            scope.entry(name.to_string()).or_insert(Binding { local: Local::Var, origin: BTreeSet::new() });
        }
    }

    fn local(&self, name: &str) -> Option<Local> {
        self.locals.iter().rev().find_map(|s| s.get(name).map(|b| b.local))
    }

    fn context(&self) -> claims::Context<'_> {
        claims::Context { lab: self.lab, scripts: self.symbols.compiled_scripts.as_ref().map(|s| &s.set), origins: self }
    }

    fn reserve_id(&mut self) -> u32 {
        let id = self.next_id;
        self.next_id += 1;
        id
    }

    /// A step with its claims, its handler's included.
    fn step(&mut self, id: u32, span: Span, kind: StepKind, on_failure: Option<Handler>) -> Step {
        let cx = self.context();
        let mut claims = cx.claims(&kind);
        if let Some(handler) = &on_failure {
            claims.extend(cx.handler_claims(handler));
        }
        Step {
            id,
            location: self.sources.location(span),
            span: (span.start, span.end),
            resources: claims.resources(),
            reads: claims.shared(),
            barrier: claims.barrier,
            kind,
            on_failure,
        }
    }

    fn stmt(&mut self, stmt: &ast::Stmt, out: &mut Vec<Step>) {
        let span = stmt.head_span;
        // `for x in scan ...` (or `measure`) first puts the list into a hidden variable, in a
        // step of its own before the loop.
        let hidden_list = match &stmt.kind {
            StmtKind::For { iter: Rhs::Scan(scan), .. } => {
                let hidden = format!("scan@{}", scan.span.start);
                let id = self.reserve_id();
                let kind = self.scan(scan, Some(hidden.clone()));
                let step = self.step(id, scan.span, kind, None);
                out.push(step);
                Some((hidden, self.context().scan_origin(&scan_zone(scan))))
            }
            StmtKind::For { iter: Rhs::Measure(measure), .. } => {
                let hidden = format!("measure@{}", measure.span.start);
                let id = self.reserve_id();
                let kind = self.measure(measure, Some(hidden.clone()));
                let origin = match &kind {
                    StepKind::Measure { source, .. } => self.context().measure_origin(source),
                    _ => BTreeSet::new(),
                };
                let step = self.step(id, measure.span, kind, None);
                out.push(step);
                Some((hidden, origin))
            }
            _ => None,
        };
        let id = self.reserve_id();
        let retry = stmt.retry.as_ref().map(|r| self.expr(r));
        let kind = match &stmt.kind {
            StmtKind::Let { name, value, .. } => {
                let (kind, origin) = match value {
                    Rhs::Expr(e) => {
                        let value = self.expr(e);
                        let origin = self.context().origin_of(&value);
                        (StepKind::Let { name: name.name.clone(), value }, origin)
                    }
                    Rhs::Scan(scan) => (self.scan(scan, Some(name.name.clone())), self.context().scan_origin(&scan_zone(scan))),
                    Rhs::Measure(measure) => {
                        let kind = self.measure(measure, Some(name.name.clone()));
                        let origin = match &kind {
                            StepKind::Measure { source, .. } => self.context().measure_origin(source),
                            _ => BTreeSet::new(),
                        };
                        (kind, origin)
                    }
                };
                self.declare(&name.name, origin);
                kind
            }
            StmtKind::Goto { target } => {
                let base = self.lab.bases.first().map(|b| b.name.clone()).unwrap_or_default();
                StepKind::Goto { base, station: self.expr(target) }
            }
            StmtKind::Localize { station, strategy, arm } => {
                let station = self.expr(station);
                let has = |p: &str| strategy.iter().any(|s| s.name == p);
                let rough = if has("vl") {
                    Some(Rough::Vl)
                } else if has("cv") {
                    Some(Rough::Cv)
                } else {
                    None
                };
                StepKind::Localize { station, rough, touch: has("touch"), arm: arm.as_ref().map(|a| a.name.clone()) }
            }
            StmtKind::Pick { item, from, arm } => {
                let from = self.expr(from);
                let labware = item.labware.as_ref().map(|l| l.name.clone()).or_else(|| storage_labware(self.lab, &from));
                self.declare_item(&item.name.name);
                StepKind::Pick { item: item.name.name.clone(), labware, from, arm: arm.name.clone() }
            }
            StmtKind::Place { item, at, arm } => StepKind::Place { item: item.name.clone(), at: self.expr(at), arm: arm.name.clone() },
            StmtKind::Grip { item, arm } => {
                if let Some(item) = item {
                    self.declare_item(&item.name.name);
                }
                StepKind::Grip { item: item.as_ref().map(|i| i.name.name.clone()), arm: arm.name.clone() }
            }
            StmtKind::Release { arm, item } => StepKind::Release { arm: arm.name.clone(), item: item.as_ref().map(|i| i.name.clone()) },
            StmtKind::Move { arm, to, speed } => {
                StepKind::Move { arm: arm.name.clone(), to: self.expr(to), speed: speed.as_ref().map(|s| self.expr(s)) }
            }
            StmtKind::Repeat { count, body } => StepKind::Repeat { count: self.expr(count), body: self.body(body) },
            StmtKind::RepeatUntil { cond, body } => {
                let body = self.body(body);
                StepKind::RepeatUntil { condition: self.expr(cond), body }
            }
            StmtKind::For { var, iter, body } => {
                let (list, origin) = match (iter, hidden_list) {
                    (_, Some((hidden, origin))) => (Expr::Var { name: hidden }, origin),
                    (Rhs::Expr(e), None) => {
                        let list = self.expr(e);
                        let origin = self.context().origin_of(&list);
                        (list, origin)
                    }
                    (_, None) => (Expr::List { items: Vec::new() }, BTreeSet::new()),
                };
                self.locals.push(HashMap::from([(var.name.clone(), Binding { local: Local::Var, origin })]));
                let body = self.body(body);
                self.locals.pop();
                StepKind::ForEach { var: var.name.clone(), list, body }
            }
            StmtKind::If { branches, else_body } => {
                let branches = branches.iter().map(|(c, b)| Branch { condition: self.expr(c), body: self.body(b) }).collect();
                let otherwise = else_body.as_ref().map(|b| self.body(b));
                StepKind::If { branches, otherwise }
            }
            StmtKind::Wait { duration } => StepKind::Wait { duration: self.expr(duration) },
            StmtKind::WaitFor { trigger } => StepKind::WaitFor { trigger: self.expr(trigger) },
            StmtKind::Log { args } => StepKind::Log { args: args.iter().map(|a| self.expr(a)).collect() },
            StmtKind::Assert { cond, message } => {
                StepKind::Assert { condition: self.expr(cond), message: message.as_ref().map(|m| self.expr(m)) }
            }
            StmtKind::Scan(scan) => self.scan(scan, None),
            StmtKind::Measure(measure) => self.measure(measure, None),
            StmtKind::Action { target } => {
                let Some((station_ident, action)) = target.segments.first().zip(target.segments.get(1)) else { return };
                StepKind::Action { station: self.name(&station_ident.name), action: action.name.clone() }
            }
        };
        let recover = stmt.recover.as_ref().map(|r| self.body(r));
        let on_failure = (retry.is_some() || recover.is_some()).then_some(Handler { retry, recover });
        let step = self.step(id, span, kind, on_failure);
        out.push(step);
    }

    fn scan(&mut self, scan: &ast::Scan, into: Option<String>) -> StepKind {
        StepKind::Scan { into, zone: scan_zone(scan), camera: scan.camera.name.clone() }
    }

    fn measure(&mut self, measure: &ast::Measure, into: Option<String>) -> StepKind {
        let source = self.expr(&measure.source);
        StepKind::Measure { into, source, frames: self.expr(&measure.frames), reject: measure.reject.as_ref().map(|r| self.expr(r)) }
    }

    fn name(&self, name: &str) -> Expr {
        match self.local(name) {
            Some(Local::Param) => Expr::Param { name: name.to_string() },
            Some(Local::Var) => Expr::Var { name: name.to_string() },
            None => match self.symbols.entity(name) {
                Some(entity) => Expr::Entity { kind: entity.kind, name: entity.name.clone() },
                None => Expr::Var { name: name.to_string() },
            },
        }
    }

    /// Lowers an expression: a constant when the checker can compute it, its structure otherwise.
    pub fn expr(&mut self, expr: &ast::Expr) -> Expr {
        let mut scratch: Vec<Diagnostic> = Vec::new();
        let mut names = LowerNames { locals: &self.locals, symbols: self.symbols, module: self.module };
        let typed = Eval { lab: self.lab, names: &mut names, diagnostics: &mut scratch, types: None }.expr(expr);
        if let Some(value) = typed.value.as_ref().filter(|v| !matches!(v, Value::Entity(..))).and_then(PlanValue::from_value) {
            return Expr::Const { value };
        }
        match &expr.kind {
            ExprKind::Name(name) => self.name(name),
            ExprKind::Member { base, name } => Expr::Member { base: Box::new(self.expr(base)), member: name.name.clone() },
            ExprKind::Index { base, index } => Expr::Index { base: Box::new(self.expr(base)), index: Box::new(self.expr(index)) },
            ExprKind::Call { callee, args } => Expr::Call {
                function: match &callee.kind {
                    ExprKind::Name(n) => n.clone(),
                    _ => String::new(),
                },
                args: args.iter().map(|a| Arg { name: a.name.as_ref().map(|n| n.name.clone()), value: self.expr(&a.value) }).collect(),
            },
            ExprKind::List(items) => Expr::List { items: items.iter().map(|i| self.expr(i)).collect() },
            ExprKind::Tuple { items, unit } => {
                Expr::Tuple { items: items.iter().map(|i| self.expr(i)).collect(), unit: unit.as_ref().map(|u| u.name.clone()) }
            }
            ExprKind::Unary { op, operand } => Expr::Unary {
                op: match op {
                    ast::UnaryOp::Neg => "-".to_string(),
                    ast::UnaryOp::Not => "not".to_string(),
                },
                operand: Box::new(self.expr(operand)),
            },
            ExprKind::Binary { op, lhs, rhs } => {
                Expr::Binary { op: op.symbol().to_string(), lhs: Box::new(self.expr(lhs)), rhs: Box::new(self.expr(rhs)) }
            }
            ExprKind::InFrame { value, frame } => Expr::InFrame { value: Box::new(self.expr(value)), frame: self.frame_path(frame) },
            // Literals always fold; these arms only keep the match total.
            ExprKind::Number(_) | ExprKind::Quantity { .. } | ExprKind::Text(_) | ExprKind::Bool(_) => {
                Expr::Const { value: PlanValue::Bool { value: false } }
            }
        }
    }

    fn frame_path(&mut self, path: &ast::Path) -> FramePath {
        let mut scratch = Vec::new();
        let mut names = LowerNames { locals: &self.locals, symbols: self.symbols, module: self.module };
        if let Some(frame) = (Eval { lab: self.lab, names: &mut names, diagnostics: &mut scratch, types: None }).frame(path) {
            return FramePath::Known { frame };
        }
        let first = path.segments.first().map(|s| s.name.clone()).unwrap_or_default();
        FramePath::Of { base: Box::new(self.name(&first)), member: path.segments.get(1).map(|s| s.name.clone()) }
    }
}

/// The zone a scan looks at, by name.
fn scan_zone(scan: &ast::Scan) -> String {
    match &scan.zone.kind {
        ExprKind::Name(name) => name.clone(),
        _ => String::new(),
    }
}

fn storage_labware(lab: &model::Lab, from: &Expr) -> Option<String> {
    match from {
        Expr::Entity { kind: Kind::Storage, name } => lab.storage(name).and_then(|s| s.holds.as_ref().map(|(_, l)| l.clone())),
        _ => None,
    }
}

/// The parameter's type as the plan names it.
pub fn type_name(ty: &Ty) -> String {
    match ty {
        Ty::Quantity(d) if *d == Dim::LENGTH => "length".to_string(),
        Ty::Quantity(d) if *d == Dim::ANGLE => "angle".to_string(),
        Ty::Quantity(d) if *d == Dim::DURATION => "duration".to_string(),
        other => other.to_string(),
    }
}

/// A parameter value as a plan value (counts stay counts).
pub fn param_value(value: &Value) -> Option<PlanValue> {
    match value {
        Value::Num(n) if n.as_count().is_none() => Some(PlanValue::Number { value: Num::to_f64(*n) }),
        other => PlanValue::from_value(other),
    }
}
