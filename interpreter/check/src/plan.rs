//! The step plan: what a checked protocol compiles to, and what an executor runs.
//!
//! A plan is versioned JSON ([`FORMAT`]). It keeps the protocol's structure: loops stay loops and
//! data-dependent branches stay branches (the QR loop is not unrolled), so a plan is as long as
//! its protocol. Every step carries the source span it came from and the resources it claims
//! (everything whose state it reads or changes, worked out in [`crate::claims`]; the steps are
//! lowered from the checker's typed tree in [`crate::lower`]), so that an
//! executor can run steps that cannot collide at once and report failures at the line that
//! caused them. Expressions the checker could compute are constants; the rest is kept
//! as expressions over parameters, variables and lab entities for the executor to evaluate.

use crate::model::{self, Frame, Pose};
use crate::source::Location;
use crate::types::{Kind, Ty, Value};
use crate::units::{Dim, Num};
use labflow_grammar::Diagnostic;
use serde::{Deserialize, Serialize};

/// The plan format; a reader refuses any other. Version 2: the lab's forces are newtons (version 1
/// carried thousandths of a newton where it said newtons, so a version-1 plan must never be read
/// as this one), and every arm carries its speed and force limits. Version 3: `abort` steps,
/// `for` over ranges, and the index of `enumerate` on a `for` (which a version-2 reader would
/// drop without a word, leaving the index unbound).
pub const FORMAT: &str = "labflow-plan/3";

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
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

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Param {
    pub name: String,
    #[serde(rename = "type")]
    pub ty: String,
    pub value: PlanValue,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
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
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Handler {
    pub retry: Option<Expr>,
    pub recover: Option<Vec<Step>>,
}

/// Something a step reads or changes while it runs.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize, schemars::JsonSchema)]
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

#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(tag = "by", content = "name", rename_all = "snake_case")]
pub enum StationRef {
    Name(String),
    Var(String),
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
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
        /// `for (index, var) in enumerate(list)`: the variable that counts the elements from 0.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        index: Option<String>,
        list: Expr,
        body: Vec<Step>,
    },
    /// `for var in start..end` (`end` excluded) or `start..=end` (`inclusive`), over counts.
    ForRange {
        var: String,
        start: Expr,
        end: Expr,
        inclusive: bool,
        body: Vec<Step>,
    },
    /// `abort message`: the run stops here on purpose, with its reason; no retry or `recover`
    /// catches it.
    Abort {
        message: Expr,
    },
    If {
        branches: Vec<Branch>,
        otherwise: Option<Vec<Step>>,
    },
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Rough {
    /// From docking on the VL marker and the station's nominal pose.
    Vl,
    /// From the fiducial marker seen by the arm's camera.
    Cv,
    /// Docking on the VL marker first, then the fiducial marker seen by the arm's camera: the
    /// camera looks where the docked base puts the station (within docking's ±10 mm rather than a
    /// waypoint's ±50 mm), and the marker gives the pose (`vl + cv`, the CMC study's full
    /// strategy with `+ touch`).
    VlCv,
}

impl Rough {
    /// Whether it docks the base (and so moves every arm the base carries).
    pub fn docks(self) -> bool {
        matches!(self, Rough::Vl | Rough::VlCv)
    }

    /// Whether the arm's camera sees the station's marker.
    pub fn sees(self) -> bool {
        matches!(self, Rough::Cv | Rough::VlCv)
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Branch {
    pub condition: Expr,
    pub body: Vec<Step>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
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

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Arg {
    pub name: Option<String>,
    pub value: Expr,
}

/// A frame written in the source: `world`, or a member of an entity or variable (`s.inst`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(tag = "path", rename_all = "snake_case")]
pub enum FramePath {
    Known { frame: Frame },
    Of { base: Box<Expr>, member: Option<String> },
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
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
        pose: Pose<Option<Frame>>,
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
            Value::Pose(p) => PlanValue::Pose { pose: p.clone() },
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
            StepKind::Repeat { body, .. }
            | StepKind::RepeatUntil { body, .. }
            | StepKind::ForEach { body, .. }
            | StepKind::ForRange { body, .. } => vec![body],
            StepKind::If { branches, otherwise } => {
                let mut bodies: Vec<&Vec<Step>> = branches.iter().map(|b| &b.body).collect();
                if let Some(o) = otherwise {
                    bodies.push(o);
                }
                bodies
            }
            StepKind::Let { .. }
            | StepKind::Goto { .. }
            | StepKind::Localize { .. }
            | StepKind::Pick { .. }
            | StepKind::Place { .. }
            | StepKind::Grip { .. }
            | StepKind::Release { .. }
            | StepKind::Move { .. }
            | StepKind::Action { .. }
            | StepKind::Wait { .. }
            | StepKind::WaitFor { .. }
            | StepKind::Scan { .. }
            | StepKind::Measure { .. }
            | StepKind::Log { .. }
            | StepKind::Assert { .. }
            | StepKind::Abort { .. } => Vec::new(),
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
            StepKind::ForRange { .. } => "for range",
            StepKind::Abort { .. } => "abort",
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

/// The JSON Schema (draft 2020-12) of a type as it serializes (`schemars`, reading the same
/// serde attributes as the serializer), its `format` property fixed to `format`: what
/// `docs/schema/` holds.
pub fn schema_of<T: schemars::JsonSchema>(format: &str) -> serde_json::Value {
    let generator = schemars::generate::SchemaSettings::draft2020_12().for_serialize().into_generator();
    let mut schema = generator.into_root_schema_for::<T>().to_value();
    if let Some(properties) = schema.get_mut("properties").and_then(serde_json::Value::as_object_mut) {
        properties.insert("format".to_string(), serde_json::json!({ "description": "The format and its version.", "const": format }));
    }
    schema
}

/// The schema of `labflow plan --json`.
pub fn json_schema() -> serde_json::Value {
    schema_of::<Plan>(FORMAT)
}
