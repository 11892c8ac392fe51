//! Checking the `lab` block and the model declarations, and resolving them to a [`model::Lab`].

use crate::eval::{Eval, Names};
use crate::model::{self, ActionRole, Frame, InstrumentAction, Pose, Tolerance, TouchFace, TouchPoints};
use crate::schema::{self, EntryKeys, FieldSpec, FieldTy, KindSpec};
use crate::symbols::{Reference, Symbols};
use crate::types::{Kind, ModelKind, PoseValue, Ty, Typed, Value};
use crate::units::{Dim, Num, Quantity};
use labflow_cell::units::{Degrees, Kilograms, Millimetres, MillimetresPerSecond, Newtons, Pixels, Seconds, Unit};
use labflow_grammar::ast::{self, Block, Decl, Entry, KeyKind};
use labflow_grammar::{did_you_mean, Diagnostic, Span};
use std::collections::HashMap;

/// The deepest script call nesting a lab may allow (see `scripts { call_depth }`).
pub const MAX_CALL_DEPTH: u64 = 256;
/// The largest memory limit a lab may give its scripts, MiB.
pub const MAX_MEMORY_MB: u64 = 4096;

/// The predefined ArUco and AprilTag dictionaries (OpenCV's names without `DICT_`, in lower case).
pub use labflow_cell::MARKER_DICTIONARIES as ARUCO_DICTIONARIES;

/// The standard deviation of a touch contact when the probe does not say.
pub const DEFAULT_TOUCH_NOISE: Millimetres = Millimetres::new(0.1);

/// How names resolve inside the lab block and model declarations.
pub struct LabNames<'a> {
    pub symbols: &'a Symbols,
    pub module: usize,
    pub station: Option<String>,
    pub references: &'a mut Vec<Reference>,
}

impl Names for LabNames<'_> {
    fn lookup(&mut self, name: &str, span: Span) -> Option<Typed> {
        if let Some(entity) = self.symbols.entity(name) {
            self.references.push(Reference { use_span: span, def_span: entity.decl.name.span });
            return Some(Typed::constant(Ty::Entity(entity.kind), Value::Entity(entity.kind, entity.name.clone())));
        }
        if let Some(item) = self.symbols.model(self.module, name) {
            self.references.push(Reference { use_span: span, def_span: item.decl.name.span });
            return Some(crate::eval::model_typed(item.kind, &item.name));
        }
        None
    }

    fn candidates(&self) -> Vec<String> {
        let mut names: Vec<String> = self.symbols.entities.iter().map(|e| e.name.clone()).collect();
        if let Some(scope) = self.symbols.scopes.get(self.module) {
            names.extend(scope.keys().cloned());
        }
        names
    }

    fn station(&self) -> Option<String> {
        self.station.clone()
    }
}

/// A field's value once checked against its [`FieldTy`].
#[derive(Clone, Debug)]
enum FieldValue {
    /// A quantity as the checker computed it; it becomes a unit type only through
    /// [`Quantity::to`], which names the unit.
    Quantity(Quantity),
    Count(u64),
    Text(String),
    Pose(Pose),
    Pair(Quantity, Quantity),
    Resolution(u32, u32),
    Points(Vec<[f64; 3]>),
    Tolerance(Millimetres, Option<Degrees>),
    Ref(String),
    RefList(Vec<String>),
    Frame(Frame),
    Marker(model::FiducialMarker),
    Tool(model::Tool),
    Gripper(model::Gripper),
    CountOf(u32, String),
}

/// The checked contents of one block.
#[derive(Default)]
struct Contents<'d> {
    fields: HashMap<&'static str, (FieldValue, Span)>,
    /// Fields written, valid or not (an invalid one is reported once, never as missing too).
    present: Vec<String>,
    entries: Vec<(KeyKind, Span, Pose)>,
    subs: Vec<&'d ast::SubBlock>,
    actions: Vec<&'d ast::Action>,
}

impl Contents<'_> {
    /// A quantity field in the unit `U`. The schema gives each field its dimension, so a unit of
    /// another dimension is a mistake in this file, caught by the tests of every field kind.
    fn quantity<U: Unit>(&self, name: &str) -> Option<U> {
        match self.fields.get(name) {
            Some((FieldValue::Quantity(q), _)) => {
                let value = q.to::<U>();
                debug_assert!(value.is_some(), "`{name}` is read in {}, which is not its dimension", U::SYMBOL);
                value
            }
            _ => None,
        }
    }

    fn pair<U: Unit>(&self, name: &str) -> Option<(U, U)> {
        match self.fields.get(name) {
            Some((FieldValue::Pair(a, b), _)) => Some((a.to::<U>()?, b.to::<U>()?)),
            _ => None,
        }
    }
    fn count(&self, name: &str) -> Option<u64> {
        match self.fields.get(name) {
            Some((FieldValue::Count(v), _)) => Some(*v),
            _ => None,
        }
    }
    fn text(&self, name: &str) -> Option<String> {
        match self.fields.get(name) {
            Some((FieldValue::Text(v), _)) => Some(v.clone()),
            _ => None,
        }
    }
    fn pose(&self, name: &str) -> Option<Pose> {
        match self.fields.get(name) {
            Some((FieldValue::Pose(v), _)) => Some(v.clone()),
            _ => None,
        }
    }
    fn reference(&self, name: &str) -> Option<String> {
        match self.fields.get(name) {
            Some((FieldValue::Ref(v), _)) => Some(v.clone()),
            _ => None,
        }
    }
    fn frame(&self, name: &str) -> Option<Frame> {
        match self.fields.get(name) {
            Some((FieldValue::Frame(v), _)) => Some(v.clone()),
            _ => None,
        }
    }
    fn tolerance(&self, name: &str) -> Option<Tolerance> {
        match self.fields.get(name) {
            Some((FieldValue::Tolerance(position, angle), _)) => Some(Tolerance { position: *position, angle: *angle }),
            _ => None,
        }
    }
    fn span(&self, name: &str) -> Option<Span> {
        self.fields.get(name).map(|(_, s)| *s)
    }
}

pub struct LabBuilder<'a> {
    pub symbols: &'a Symbols,
    pub diagnostics: &'a mut Vec<Diagnostic>,
    pub references: &'a mut Vec<Reference>,
    pub types: &'a mut Vec<(Span, Ty)>,
}

impl LabBuilder<'_> {
    fn error(&mut self, code: &'static str, message: impl Into<String>, span: Span, label: impl Into<String>) {
        self.diagnostics.push(Diagnostic::error(code, message, span, label));
    }

    /// Checks every declaration and resolves the lab.
    pub fn build(&mut self) -> model::Lab {
        let mut lab =
            model::Lab { name: self.symbols.lab.as_ref().map(|(_, n, _)| n.name.clone()).unwrap_or_default(), ..model::Lab::default() };
        // Model declarations, wherever they are: checked once each.
        let mut model_fields: Vec<Option<Contents>> = Vec::new();
        for item in &self.symbols.models {
            let spec = schema::model_kind(item.kind);
            let contents = self.read_block(spec, &item.decl, item.module, None);
            if item.kind == ModelKind::Labware {
                lab.labware.push(model::Labware {
                    name: item.name.clone(),
                    footprint: contents.pair::<Millimetres>("footprint"),
                    height: contents.quantity::<Millimetres>("height"),
                    wells: contents.count("wells").and_then(|n| u32::try_from(n).ok()),
                });
            }
            model_fields.push(Some(contents));
        }
        let module = self.symbols.lab_module();
        let entities = self.symbols.entities.clone();
        let mut camera_claims: HashMap<String, (String, Span)> = HashMap::new();
        let mut scripts_decl: Option<String> = None;
        for entity in &entities {
            let spec = schema::lab_kind(entity.kind);
            let station = (entity.kind == Kind::Station).then(|| entity.name.clone());
            let contents = self.read_block(spec, &entity.decl, module, station);
            let (model, model_failed) = match self.resolve_model(entity.kind, &entity.decl, module) {
                Ok(model) => (model, false),
                Err(()) => (None, true),
            };
            let model_contents = model.and_then(|i| model_fields.get(i).and_then(|c| c.as_ref()));
            match entity.kind {
                Kind::Arm => {
                    let arm = self.arm(&entity.decl, &contents, model.map(|i| &self.symbols.models[i]), model_contents, model_failed);
                    if let Some(camera) = &arm.camera {
                        camera_claims.insert(camera.clone(), (arm.name.clone(), contents.span("camera").unwrap_or(entity.decl.name.span)));
                    }
                    lab.arms.push(arm);
                }
                Kind::Base => {
                    let arms = match contents.fields.get("arms") {
                        Some((FieldValue::RefList(arms), _)) => arms.clone(),
                        _ => Vec::new(),
                    };
                    lab.bases.push(model::Base {
                        name: entity.name.clone(),
                        model: model.map(|i| self.symbols.models[i].name.clone()),
                        arms,
                        max_speed: contents
                            .quantity::<MillimetresPerSecond>("max_speed")
                            .or_else(|| model_contents.and_then(|m| m.quantity("max_speed"))),
                        waypoint_accuracy: model_contents.and_then(|m| m.quantity::<Millimetres>("waypoint_accuracy")),
                        docking_accuracy: model_contents.and_then(|m| m.quantity::<Millimetres>("docking_accuracy")),
                    });
                }
                Kind::Camera => {
                    let resolution = match contents.fields.get("resolution") {
                        Some((FieldValue::Resolution(w, h), _)) => Some((*w, *h)),
                        _ => None,
                    };
                    let mount = contents.pose("mount");
                    let on = contents.frame("on").or_else(|| mount.as_ref().map(|m| m.frame.clone()));
                    if let (Some(on), Some(mount)) = (&on, &mount) {
                        if *on != mount.frame {
                            self.error(
                                "E0301",
                                format!("camera `{}` is on `{on}` but its mount pose is in `{}`", entity.name, mount.frame),
                                contents.span("mount").unwrap_or(entity.decl.name.span),
                                format!("expected a pose in `{on}`"),
                            );
                        }
                    }
                    lab.cameras.push(model::Camera {
                        name: entity.name.clone(),
                        on,
                        mount,
                        intrinsics: contents.text("intrinsics"),
                        resolution,
                    });
                }
                Kind::Station => {
                    lab.stations.push(self.station(&entity.decl, &contents, model.map(|i| &self.symbols.models[i]), model_contents))
                }
                Kind::Storage => {
                    let holds = match contents.fields.get("holds") {
                        Some((FieldValue::CountOf(n, kind), _)) => Some((*n, kind.clone())),
                        _ => None,
                    };
                    if let Some(at) = contents.pose("at") {
                        lab.storage.push(model::Storage { name: entity.name.clone(), at, holds });
                    }
                }
                Kind::Zone => {
                    let (Some(camera), Some(observe), Some(pick_z)) =
                        (contents.reference("camera"), contents.pose("observe"), contents.quantity::<Millimetres>("pick_z"))
                    else {
                        continue;
                    };
                    let frame = contents.frame("frame").unwrap_or_else(|| observe.frame.clone());
                    let grid = match (contents.quantity::<Pixels>("grid"), contents.span("grid")) {
                        (Some(g), Some(span)) => {
                            if g.get() <= 0.0 {
                                self.error("E0205", "the grid cell must be larger than zero", span, "not positive");
                            }
                            g
                        }
                        _ => Pixels::new(20.0),
                    };
                    lab.zones.push(model::Zone {
                        name: entity.name.clone(),
                        camera,
                        observe,
                        frame,
                        pick_z,
                        homography: contents.text("homography"),
                        grid,
                    });
                }
                Kind::Bins => {
                    let mut entries: Vec<(String, Pose)> = Vec::new();
                    for (key, span, pose) in &contents.entries {
                        if let KeyKind::Text(label) = key {
                            if let Some((_, first)) = entries.first() {
                                if first.frame != pose.frame {
                                    self.error(
                                        "E0201",
                                        format!(
                                            "every bin of `{}` must be in one frame: this one is in `{}`, the first in `{}`",
                                            entity.name, pose.frame, first.frame
                                        ),
                                        *span,
                                        "another frame",
                                    );
                                }
                            }
                            entries.push((label.clone(), pose.clone()));
                        }
                    }
                    if entries.is_empty() {
                        self.error("E0104", format!("bins `{}` have no bins", entity.name), entity.decl.name.span, "empty")
                    }
                    lab.bins.push(model::Bins { name: entity.name.clone(), entries });
                }
                Kind::Markers => {
                    let family = contents.text("family").unwrap_or_else(|| "aruco".to_string());
                    let dict = contents.text("dict").unwrap_or_default();
                    if family != "aruco" && family != "apriltag" {
                        self.error(
                            "E0205",
                            format!("unknown marker family \"{family}\""),
                            contents.span("family").unwrap_or(entity.decl.name.span),
                            "expected \"aruco\" or \"apriltag\"",
                        );
                    } else if family == "aruco" && !dict.is_empty() && !ARUCO_DICTIONARIES.contains(&dict.as_str()) {
                        let mut d = Diagnostic::error(
                            "E0205",
                            format!("unknown ArUco dictionary \"{dict}\""),
                            contents.span("dict").unwrap_or(entity.decl.name.span),
                            "no such dictionary",
                        );
                        if let Some(near) = did_you_mean(&dict, ARUCO_DICTIONARIES.iter().copied()) {
                            d = d.with_hint(format!("did you mean \"{near}\"?"));
                        }
                        self.diagnostics.push(d);
                    }
                    let mut markers: Vec<(u32, Pose)> = Vec::new();
                    for (key, span, pose) in &contents.entries {
                        if let Some((_, first)) = markers.first() {
                            if first.frame != pose.frame {
                                self.error(
                                    "E0201",
                                    format!(
                                        "every marker of `{}` must be in one frame: this one is in `{}`, the first in `{}`",
                                        entity.name, pose.frame, first.frame
                                    ),
                                    *span,
                                    "another frame",
                                );
                            }
                        }
                        if let KeyKind::Number(id) = key {
                            match id.parse::<u32>() {
                                Ok(id) => markers.push((id, pose.clone())),
                                Err(_) => self.error("E0205", format!("marker id {id} is too large"), *span, "too large"),
                            }
                        }
                    }
                    lab.markers.push(model::MarkerSet {
                        name: entity.name.clone(),
                        family,
                        dict,
                        size: contents.quantity::<Millimetres>("size").unwrap_or_default(),
                        markers,
                    });
                }
                Kind::Scanner => {
                    let (Some(camera), Some(markers)) = (contents.reference("camera"), contents.reference("markers")) else { continue };
                    lab.scanners.push(model::Scanner {
                        name: entity.name.clone(),
                        camera,
                        markers,
                        tip: contents.pose("tip"),
                        button: contents.count("button").map(|b| b.to_string()),
                    });
                }
                Kind::Button => lab
                    .buttons
                    .push(model::Button { name: entity.name.clone(), input: contents.count("input").and_then(|n| u32::try_from(n).ok()) }),
                Kind::Scripts => {
                    if let Some(first) = &scripts_decl {
                        self.error(
                            "E0112",
                            format!("the lab has two script sandboxes, `{first}` and `{}`", entity.name),
                            entity.decl.name.span,
                            "second sandbox",
                        );
                        continue;
                    }
                    scripts_decl = Some(entity.name.clone());
                    let defaults = model::ScriptLimits::default();
                    let mut limits = defaults;
                    let positive = |this: &mut Self, name: &str, default: u64| -> u64 {
                        match contents.count(name) {
                            Some(0) => {
                                let span = contents.span(name).unwrap_or(entity.decl.name.span);
                                this.error("E0205", format!("`{name}` must be at least 1"), span, "zero");
                                default
                            }
                            Some(n) => n,
                            None => default,
                        }
                    };
                    // Each nested Rhai call takes native stack; deeper than this could overflow a
                    // thread's stack (2 MiB by default) before Rhai's own limit stops it. So could
                    // a memory limit larger than a machine has.
                    let at_most = |this: &mut Self, name: &str, value: u64, max: u64, why: &str| -> u64 {
                        if value > max {
                            let span = contents.span(name).unwrap_or(entity.decl.name.span);
                            this.diagnostics.push(
                                Diagnostic::error("E0205", format!("`{name}` must be at most {max}, not {value}"), span, "too large")
                                    .with_hint(why.to_string()),
                            );
                            return max;
                        }
                        value
                    };
                    limits.operations = positive(self, "operations", defaults.operations);
                    let depth = positive(self, "call_depth", defaults.call_depth as u64);
                    let depth = at_most(
                        self,
                        "call_depth",
                        depth,
                        MAX_CALL_DEPTH,
                        "each nested call takes stack; deeper recursion could overflow it",
                    );
                    limits.call_depth = usize::try_from(depth).unwrap_or(usize::MAX);
                    limits.string_size = usize::try_from(positive(self, "string_size", defaults.string_size as u64)).unwrap_or(usize::MAX);
                    limits.array_size = usize::try_from(positive(self, "array_size", defaults.array_size as u64)).unwrap_or(usize::MAX);
                    limits.map_size = usize::try_from(positive(self, "map_size", defaults.map_size as u64)).unwrap_or(usize::MAX);
                    let memory = positive(self, "memory_mb", defaults.memory_mb);
                    limits.memory_mb = at_most(self, "memory_mb", memory, MAX_MEMORY_MB, "a script needing more than this is a mistake");
                    if let Some(time) = contents.quantity::<Seconds>("time") {
                        if time.get() <= 0.0 {
                            let span = contents.span("time").unwrap_or(entity.decl.name.span);
                            self.error("E0205", "the script time limit must be longer than zero", span, "not positive");
                        } else {
                            limits.time_ms = ((time.get() * 1000.0).round() as u64).max(1);
                        }
                    }
                    lab.script_limits = limits;
                }
            }
        }
        self.link_cameras(&mut lab, &camera_claims);
        self.check_bases(&lab);
        lab
    }

    /// A camera named by an arm's `camera:` field sits on that arm's tool, unless it says otherwise.
    fn link_cameras(&mut self, lab: &mut model::Lab, claims: &HashMap<String, (String, Span)>) {
        for camera in &mut lab.cameras {
            let Some((arm, span)) = claims.get(&camera.name) else { continue };
            let tool = Frame::ArmTool(arm.clone());
            match &camera.on {
                None => camera.on = Some(tool),
                Some(on) if *on == tool => {}
                Some(on) => self.diagnostics.push(
                    Diagnostic::error(
                        "E0112",
                        format!("arm `{arm}` carries camera `{}`, but the camera says it is on `{on}`", camera.name),
                        *span,
                        "carried here",
                    )
                    .with_hint(format!("declare the camera `on: {arm}.tool`, or remove it from the arm")),
                ),
            }
        }
    }

    fn check_bases(&mut self, lab: &model::Lab) {
        let mut carried: HashMap<&str, &str> = HashMap::new();
        for base in &lab.bases {
            for arm in &base.arms {
                if let Some(first) = carried.insert(arm, &base.name) {
                    let span = self.symbols.entity(&base.name).map(|e| e.decl.name.span).unwrap_or_default();
                    self.error("E0112", format!("arm `{arm}` is on two bases, `{first}` and `{}`", base.name), span, "second base");
                }
            }
        }
        if lab.bases.len() > 1 {
            let span = self.symbols.entity(&lab.bases[1].name).map(|e| e.decl.name.span).unwrap_or_default();
            self.error("E0112", "a lab has at most one mobile base", span, "second base");
        }
    }

    /// The model a `NAME: MODEL` declaration names, as an index into the symbol table's models.
    /// `Err` when the model was named but is wrong (already reported).
    fn resolve_model(&mut self, kind: Kind, decl: &Decl, module: usize) -> Result<Option<usize>, ()> {
        let Some(model_name) = decl.model.as_ref() else { return Ok(None) };
        let spec = schema::lab_kind(kind);
        let Some(expected) = spec.model else {
            self.error("E0201", format!("a {} takes no model", kind.keyword()), model_name.span, "no model expected");
            return Err(());
        };
        let Some(scope) = self.symbols.scopes.get(module) else { return Err(()) };
        match scope.get(&model_name.name) {
            Some(&index) => {
                let item = &self.symbols.models[index];
                self.references.push(Reference { use_span: model_name.span, def_span: item.decl.name.span });
                if item.kind != expected {
                    self.error(
                        "E0201",
                        format!("`{}` is a {}, but a {} needs a {}", item.name, item.kind.keyword(), kind.keyword(), expected.keyword()),
                        model_name.span,
                        format!("expected a {}", expected.keyword()),
                    );
                    return Err(());
                }
                Ok(Some(index))
            }
            None => {
                let candidates: Vec<&str> =
                    scope.iter().filter(|(_, &i)| self.symbols.models[i].kind == expected).map(|(n, _)| n.as_str()).collect();
                let mut d = Diagnostic::error(
                    "E0101",
                    format!("unknown {} `{}`", expected.keyword(), model_name.name),
                    model_name.span,
                    "not found",
                );
                if let Some(near) = did_you_mean(&model_name.name, candidates.iter().copied()) {
                    d = d.with_hint(format!("did you mean `{near}`?"));
                } else {
                    let std_module = match expected {
                        ModelKind::ArmModel => "std::arms",
                        ModelKind::BaseModel => "std::bases",
                        ModelKind::Instrument => "std::instruments",
                        ModelKind::Labware => "std::labware",
                    };
                    d = d.with_hint(format!("models come from imports, e.g. `use {std_module}::{}`", model_name.name));
                }
                self.diagnostics.push(d);
                Err(())
            }
        }
    }

    fn arm(
        &mut self,
        decl: &Decl,
        c: &Contents,
        model: Option<&crate::symbols::ModelItem>,
        m: Option<&Contents>,
        model_failed: bool,
    ) -> model::Arm {
        let reach = c.quantity::<Millimetres>("reach").or_else(|| m.and_then(|m| m.quantity("reach")));
        if reach.is_none() && !model_failed && !c.present.iter().any(|p| p == "reach") {
            self.diagnostics.push(
                Diagnostic::error(
                    "E0104",
                    format!("arm `{}` has no work envelope", decl.name.name),
                    decl.name.span,
                    "no model and no `reach`",
                )
                .with_hint(format!(
                    "give it a model, e.g. `arm {}: ur5e {{ ... }}` with `use std::arms::ur5e`, or a `reach:`",
                    decl.name.name
                )),
            );
        }
        let tool = match c.fields.get("tool") {
            Some((FieldValue::Tool(t), _)) => Some(t.clone()),
            _ => None,
        };
        let gripper = match c.fields.get("gripper") {
            Some((FieldValue::Gripper(g), _)) => Some(g.clone()),
            _ => None,
        };
        let reach_value = reach.unwrap_or_default();
        let min_reach = c.quantity::<Millimetres>("min_reach").or_else(|| m.and_then(|m| m.quantity("min_reach"))).unwrap_or_default();
        if reach.is_some() && min_reach >= reach_value {
            self.error(
                "E0205",
                "the inner radius of the envelope must be smaller than the reach",
                c.span("min_reach").unwrap_or(decl.name.span),
                "not smaller",
            );
        }
        let dof = m.and_then(|m| m.count("dof")).and_then(|d| u32::try_from(d).ok());
        // The speed the checker and the limiter both hold the arm to: the cell's, which may not
        // be above the model's data-sheet speed; else the model's; else a cautious default.
        let top_speed = m.and_then(|m| m.quantity::<MillimetresPerSecond>("max_tcp_speed"));
        let cell_speed = c.quantity::<MillimetresPerSecond>("max_speed");
        if let (Some(cell), Some(top), Some(span)) = (cell_speed, top_speed, c.span("max_speed")) {
            if cell > top {
                self.diagnostics.push(
                    Diagnostic::error(
                        "E0205",
                        format!(
                            "`max_speed` of {} is above the {} the model `{}` can move at",
                            fmt_quantity(cell),
                            fmt_quantity(top),
                            model.map(|i| i.name.as_str()).unwrap_or_default()
                        ),
                        span,
                        "faster than the arm",
                    )
                    .with_hint("a cell may lower an arm's speed, never raise it above its data sheet"),
                );
            }
        }
        if cell_speed.is_some_and(|s| s.get() <= 0.0) || c.quantity::<Newtons>("max_force").is_some_and(|f| f.get() <= 0.0) {
            let span = c.span(if cell_speed.is_some_and(|s| s.get() <= 0.0) { "max_speed" } else { "max_force" });
            self.error("E0205", "a limit must be larger than zero", span.unwrap_or(decl.name.span), "not positive");
        }
        model::Arm {
            name: decl.name.name.clone(),
            model: model.map(|i| i.name.clone()),
            dof,
            reach: reach_value,
            min_reach,
            max_speed: cell_speed.or(top_speed).unwrap_or(labflow_cell::limits::DEFAULT_MAX_SPEED),
            max_force: c.quantity::<Newtons>("max_force").unwrap_or(labflow_cell::limits::DEFAULT_MAX_FORCE),
            payload: c.quantity::<Kilograms>("payload").or_else(|| m.and_then(|m| m.quantity("payload"))),
            mount: c.pose("mount"),
            tool,
            gripper,
            camera: c.reference("camera"),
            home: c.pose("home"),
        }
    }

    fn station(&mut self, decl: &Decl, c: &Contents, model: Option<&crate::symbols::ModelItem>, m: Option<&Contents>) -> model::Station {
        let name = decl.name.name.clone();
        let marker = match c.fields.get("marker") {
            Some((FieldValue::Marker(marker), _)) => Some(marker.clone()),
            _ => None,
        };
        let handover = c.pose("handover");
        if let (Some(pose), Some(span)) = (&handover, c.span("handover")) {
            if pose.frame != Frame::Inst(name.clone()) {
                self.diagnostics.push(
                    Diagnostic::error(
                        "E0301",
                        format!("the handover of `{name}` must be in its instrument frame, not in `{}`", pose.frame),
                        span,
                        "wrong frame",
                    )
                    .with_hint("write the pose `in inst`"),
                );
            }
        }
        let at = c.pose("at");
        if let (Some(pose), Some(span)) = (&at, c.span("at")) {
            if pose.frame != Frame::World {
                self.error(
                    "E0301",
                    format!("the nominal pose `at` of `{name}` must be in `world`, not in `{}`", pose.frame),
                    span,
                    "wrong frame",
                );
            }
        }
        // Actions: the model's, then the station's own, which replace the model's of the same name.
        let mut actions: Vec<InstrumentAction> = Vec::new();
        if let Some(model) = model {
            let model_actions: Vec<ast::Action> = model
                .decl
                .body
                .entries
                .iter()
                .filter_map(|e| match e {
                    Entry::Action(a) => Some(a.clone()),
                    _ => None,
                })
                .collect();
            for action in &model_actions {
                if let Some(a) = self.action(action, model.module) {
                    actions.push(a);
                }
            }
        }
        let mut own_names: HashMap<String, Span> = HashMap::new();
        for action in &c.actions {
            if let Some(first) = own_names.get(&action.name.name) {
                self.diagnostics.push(
                    Diagnostic::error(
                        "E0105",
                        format!("action `{}` is declared twice", action.name.name),
                        action.name.span,
                        "declared again",
                    )
                    .with_label(*first, "first declared here"),
                );
                continue;
            }
            own_names.insert(action.name.name.clone(), action.name.span);
            if let Some(a) = self.action(action, self.symbols.lab_module()) {
                actions.retain(|existing| existing.name != a.name);
                actions.push(a);
            }
        }
        for role in [ActionRole::Receive, ActionRole::Run, ActionRole::Give] {
            let with_role: Vec<&InstrumentAction> = actions.iter().filter(|a| a.role == Some(role)).collect();
            if with_role.len() > 1 {
                let names: Vec<String> = with_role.iter().map(|a| format!("`{}`", a.name)).collect();
                self.error(
                    "E0112",
                    format!("station `{name}` has {} actions in the role {role:?}: {}", with_role.len(), names.join(", ")),
                    decl.name.span,
                    "one action per role",
                );
            }
        }
        let touch = c.subs.first().and_then(|sub| self.touch(sub, &name));
        for extra in c.subs.iter().skip(1) {
            self.error("E0105", "a station has one `touch` block", extra.name.span, "second touch block");
        }
        model::Station {
            name,
            model: model.map(|i| i.name.clone()),
            dock: c.text("dock"),
            vl_marker: c.count("vl_marker").and_then(|n| u32::try_from(n).ok()),
            at,
            marker,
            touch,
            handover,
            tolerance: c.tolerance("tolerance").or_else(|| m.and_then(|m| m.tolerance("tolerance"))),
            actions,
        }
    }

    fn action(&mut self, action: &ast::Action, module: usize) -> Option<InstrumentAction> {
        let mut names = LabNames { symbols: self.symbols, module, station: None, references: self.references };
        let lab = model::Lab::default();
        let typed =
            Eval { lab: &lab, names: &mut names, diagnostics: self.diagnostics, types: Some(&mut *self.types) }.expr(&action.duration);
        let duration = match (&typed.ty, &typed.value) {
            (Ty::Unknown, _) => return None,
            (Ty::Quantity(d), Some(Value::Quantity(q))) if *d == Dim::DURATION => q.to::<Seconds>()?,
            (Ty::Count | Ty::Number, _) => {
                self.diagnostics.push(
                    Diagnostic::error("E0208", "an action's duration needs a unit", action.duration.span, "no unit")
                        .with_hint("write e.g. `takes 20 s`"),
                );
                return None;
            }
            (ty, _) => {
                self.error("E0202", format!("an action takes a duration, not a {ty}"), action.duration.span, "expected a duration");
                return None;
            }
        };
        if duration.get() < 0.0 {
            self.error("E0205", "an action cannot take negative time", action.duration.span, "negative");
        }
        let role = match &action.role {
            Some(role) => match ActionRole::from_name(&role.name) {
                Some(r) => Some(r),
                None => {
                    let mut d = Diagnostic::error("E0101", format!("unknown action role `{}`", role.name), role.span, "not a role")
                        .with_hint("the roles are receive, run and give");
                    if let Some(near) = did_you_mean(&role.name, ["receive", "run", "give"]) {
                        d = d.with_hint(format!("did you mean `{near}`?"));
                    }
                    self.diagnostics.push(d);
                    None
                }
            },
            None => ActionRole::from_name(&action.name.name),
        };
        Some(InstrumentAction { name: action.name.name.clone(), duration, role })
    }

    fn touch(&mut self, sub: &ast::SubBlock, station: &str) -> Option<TouchPoints> {
        let mut names = LabNames {
            symbols: self.symbols,
            module: self.symbols.lab_module(),
            station: Some(station.to_string()),
            references: self.references,
        };
        let lab = model::Lab::default();
        let frame = match &sub.frame {
            Some(path) => Eval { lab: &lab, names: &mut names, diagnostics: self.diagnostics, types: None }.frame(path)?,
            None => Frame::Marker(station.to_string()),
        };
        if frame != Frame::Marker(station.to_string()) {
            self.error(
                "E0301",
                format!("touch points are given in the station's marker frame (`touch in marker`), not in `{frame}`"),
                sub.name.span,
                "wrong frame",
            );
            return None;
        }
        let mut faces = Vec::new();
        for entry in &sub.body.entries {
            let Entry::Field(field) = entry else {
                self.error("E0103", "a touch block lists faces: `top: (x, y, z) mm, ...`", sub.name.span, "not a face");
                continue;
            };
            let KeyKind::Name(face) = &field.key.kind else {
                self.error("E0103", "a face is named by a word such as `top`", field.key.span, "not a face name");
                continue;
            };
            if let Some(FieldValue::Points(points)) =
                self.field_value(field, FieldTy::Points, self.symbols.lab_module(), Some(station.to_string()))
            {
                faces.push((TouchFace { name: face.clone(), points }, field.key.span));
            }
        }
        if faces.len() != 3 {
            self.diagnostics.push(
                Diagnostic::error(
                    "E0205",
                    format!("touch points go on three faces; `{station}` lists {}", faces.len()),
                    sub.name.span,
                    "expected three faces",
                )
                .with_hint("the first face needs three points, the second two, the third one (or more)"),
            );
            return None;
        }
        let needed = [3, 2, 1];
        let mut ok = true;
        for ((face, span), need) in faces.iter().zip(needed) {
            if face.points.len() < need {
                let ordinal = ["first", "second", "third"][3 - need];
                self.diagnostics.push(
                    Diagnostic::error(
                        "E0205",
                        format!("the {ordinal} face `{}` needs at least {need} point{}", face.name, if need > 1 { "s" } else { "" }),
                        *span,
                        format!("{} given", face.points.len()),
                    )
                    .with_hint("faces are read in order: three points, then two, then one"),
                );
                ok = false;
            }
        }
        if ok {
            let top = &faces[0].0.points;
            let a = nalgebra::Vector3::from(top[0]);
            let b = nalgebra::Vector3::from(top[1]);
            let c = nalgebra::Vector3::from(top[2]);
            if (b - a).cross(&(c - b)).norm() < 1e-6 {
                self.error(
                    "E0205",
                    format!("the first three points of `{}` lie on one line, so they define no plane", faces[0].0.name),
                    faces[0].1,
                    "collinear points",
                );
                ok = false;
            }
        }
        ok.then(|| TouchPoints { frame, faces: faces.into_iter().map(|(f, _)| f).collect() })
    }

    /// Checks a declaration's block against its kind.
    fn read_block<'d>(&mut self, spec: &'static KindSpec, decl: &'d Decl, module: usize, station: Option<String>) -> Contents<'d> {
        let kind_name = &decl.kind.name;
        let contents = self.read_entries(spec.fields, spec, &decl.body, module, station, kind_name);
        for required in spec.fields.iter().filter(|f| f.required) {
            if !contents.present.iter().any(|p| p == required.name) {
                self.diagnostics.push(
                    Diagnostic::error(
                        "E0104",
                        format!("{kind_name} `{}` needs `{}`", decl.name.name, required.name),
                        decl.name.span,
                        format!("`{}` missing", required.name),
                    )
                    .with_hint(format!("`{}` is {}: {}", required.name, required.ty.describe(), required.doc)),
                );
            }
        }
        contents
    }

    fn read_entries<'d>(
        &mut self,
        fields: &'static [FieldSpec],
        spec: &'static KindSpec,
        block: &'d Block,
        module: usize,
        station: Option<String>,
        kind_name: &str,
    ) -> Contents<'d> {
        let mut contents = Contents::default();
        let mut seen: HashMap<String, Span> = HashMap::new();
        for entry in &block.entries {
            match entry {
                Entry::Action(action) => {
                    if spec.actions {
                        contents.actions.push(action);
                    } else {
                        self.error(
                            "E0103",
                            format!("a {kind_name} has no actions"),
                            action.name.span,
                            "actions belong to stations and instruments",
                        );
                    }
                }
                Entry::Sub(sub) => {
                    if spec.sub_blocks.contains(&sub.name.name.as_str()) {
                        contents.subs.push(sub);
                    } else {
                        let mut d = Diagnostic::error(
                            "E0103",
                            format!("a {kind_name} has no `{}` block", sub.name.name),
                            sub.name.span,
                            "unknown block",
                        );
                        if let Some(near) = did_you_mean(&sub.name.name, spec.sub_blocks.iter().copied()) {
                            d = d.with_hint(format!("did you mean `{near}`?"));
                        }
                        self.diagnostics.push(d);
                    }
                }
                Entry::Field(field) => {
                    let key_text = field.key.display();
                    if let Some(first) = seen.get(&key_text) {
                        self.diagnostics.push(
                            Diagnostic::error("E0105", format!("`{key_text}` is given twice"), field.key.span, "given again")
                                .with_label(*first, "first given here"),
                        );
                        continue;
                    }
                    seen.insert(key_text.clone(), field.key.span);
                    contents.present.push(key_text.clone());
                    match (&field.key.kind, spec.entries) {
                        (KeyKind::Name(name), _) => match fields.iter().find(|f| f.name == name) {
                            Some(field_spec) => {
                                if let Some(value) = self.field_value(field, field_spec.ty, module, station.clone()) {
                                    contents.fields.insert(field_spec.name, (value, field.span));
                                }
                            }
                            None => {
                                let mut d = Diagnostic::error(
                                    "E0103",
                                    format!("a {kind_name} has no field `{name}`"),
                                    field.key.span,
                                    "unknown field",
                                );
                                if let Some(near) = did_you_mean(name, fields.iter().map(|f| f.name)) {
                                    d = d.with_hint(format!("did you mean `{near}`?"));
                                } else if !fields.is_empty() {
                                    let names: Vec<&str> = fields.iter().map(|f| f.name).collect();
                                    d = d.with_hint(format!("its fields are {}", names.join(", ")));
                                }
                                self.diagnostics.push(d);
                            }
                        },
                        (KeyKind::Text(_), EntryKeys::TextToPose) | (KeyKind::Number(_), EntryKeys::IdToPose) => {
                            if let Some(FieldValue::Pose(pose)) = self.field_value(field, FieldTy::Pose, module, station.clone()) {
                                contents.entries.push((field.key.kind.clone(), field.key.span, pose));
                            }
                        }
                        (other, _) => {
                            let what = if matches!(other, KeyKind::Text(_)) { "labels" } else { "numbers" };
                            self.error("E0103", format!("a {kind_name} has no entries keyed by {what}"), field.key.span, "unexpected key");
                        }
                    }
                }
            }
        }
        contents
    }

    fn eval(&mut self, expr: &ast::Expr, module: usize, station: Option<String>) -> Typed {
        let mut names = LabNames { symbols: self.symbols, module, station, references: self.references };
        let lab = model::Lab::default();
        Eval { lab: &lab, names: &mut names, diagnostics: self.diagnostics, types: Some(&mut *self.types) }.expr(expr)
    }

    /// Checks one field's values against its type.
    fn field_value(&mut self, field: &ast::Field, ty: FieldTy, module: usize, station: Option<String>) -> Option<FieldValue> {
        let multi = matches!(ty, FieldTy::Points | FieldTy::Tolerance);
        if !multi {
            if let Some(extra) = field.values.get(1) {
                self.error("E0201", format!("`{}` takes one value", field.key.display()), extra.span(), "extra value");
            }
        }
        let first = field.values.first()?;
        match (ty, first) {
            (FieldTy::Tool | FieldTy::Gripper, ast::Value::Struct { kind, body, span }) => self.struct_value(ty, kind, body, *span, module),
            (_, ast::Value::Struct { kind, span, .. }) => {
                self.error(
                    "E0201",
                    format!("`{}` is {}, not a `{} {{ ... }}` block", field.key.display(), ty.describe(), kind.name),
                    *span,
                    "unexpected block",
                );
                None
            }
            (FieldTy::CountOf, ast::Value::Expr { expr, of, span }) => {
                let typed = self.eval(expr, module, station);
                let Some(of) = of else {
                    self.error("E0201", "write what it holds as `COUNT of LABWARE`, e.g. `5 of microplate_96`", *span, "expected `of`");
                    return None;
                };
                let count = self.count_of(&typed, expr.span)?;
                match self.symbols.model(module, &of.name) {
                    Some(item) if item.kind == ModelKind::Labware => {
                        self.references.push(Reference { use_span: of.span, def_span: item.decl.name.span });
                        Some(FieldValue::CountOf(count, item.name.clone()))
                    }
                    Some(item) => {
                        self.error("E0201", format!("`{}` is a {}, not a labware", item.name, item.kind.keyword()), of.span, "not labware");
                        None
                    }
                    None => {
                        let mut d = Diagnostic::error("E0101", format!("unknown labware `{}`", of.name), of.span, "not found");
                        let scope = self.symbols.scopes.get(module);
                        let names: Vec<&str> = scope.map(|s| s.keys().map(String::as_str).collect()).unwrap_or_default();
                        if let Some(near) = did_you_mean(&of.name, names.iter().copied()) {
                            d = d.with_hint(format!("did you mean `{near}`?"));
                        } else {
                            d = d.with_hint(format!("labware comes from imports, e.g. `use std::labware::{}`", of.name));
                        }
                        self.diagnostics.push(d);
                        None
                    }
                }
            }
            (_, ast::Value::Expr { of: Some(of), .. }) => {
                self.error(
                    "E0201",
                    format!("`{}` is {}; `of` belongs to counts of labware", field.key.display(), ty.describe()),
                    of.span,
                    "unexpected `of`",
                );
                None
            }
            (FieldTy::Points, _) => {
                let mut points = Vec::new();
                for value in &field.values {
                    let ast::Value::Expr { expr, .. } = value else { continue };
                    let typed = self.eval(expr, module, station.clone());
                    match (&typed.ty, &typed.value) {
                        (Ty::Unknown, _) => return None,
                        (Ty::Point(_), Some(Value::Point(p, _))) => points.push(*p),
                        (ty, _) => {
                            self.error(
                                "E0201",
                                format!("expected a point such as `(10, 20, 0) mm`, found a {ty}"),
                                expr.span,
                                "not a point",
                            );
                            return None;
                        }
                    }
                }
                Some(FieldValue::Points(points))
            }
            (FieldTy::Tolerance, _) => {
                let mut position = None;
                let mut angle = None;
                for value in &field.values {
                    let ast::Value::Expr { expr, .. } = value else { continue };
                    let typed = self.eval(expr, module, station.clone());
                    match (&typed.ty, &typed.value) {
                        (Ty::Unknown, _) => return None,
                        (Ty::Quantity(d), Some(Value::Quantity(q))) if *d == Dim::LENGTH && position.is_none() => {
                            position = q.to::<Millimetres>()
                        }
                        (Ty::Quantity(d), Some(Value::Quantity(q))) if *d == Dim::ANGLE && angle.is_none() => angle = q.to::<Degrees>(),
                        (Ty::Count | Ty::Number, _) => {
                            self.diagnostics.push(
                                Diagnostic::error("E0208", "a tolerance needs units", expr.span, "no unit")
                                    .with_hint("write e.g. `tolerance: 1.5 mm, 0.5 deg`"),
                            );
                            return None;
                        }
                        (ty, _) => {
                            self.error("E0202", format!("a tolerance is a length and an angle; this is a {ty}"), expr.span, "unexpected");
                            return None;
                        }
                    }
                }
                let Some(position) = position else {
                    self.error("E0202", "a tolerance needs a length, e.g. `1.5 mm`", field.span, "no length");
                    return None;
                };
                if position.get() <= 0.0 || angle.is_some_and(|a| a.get() <= 0.0) {
                    self.error("E0205", "a tolerance must be larger than zero", field.span, "not positive");
                    return None;
                }
                Some(FieldValue::Tolerance(position, angle))
            }
            (ty, ast::Value::Expr { expr, .. }) => {
                if ty == FieldTy::Frame {
                    if let Some(path) = expr_path(expr) {
                        let mut names = LabNames { symbols: self.symbols, module, station, references: self.references };
                        let lab = model::Lab::default();
                        return Eval { lab: &lab, names: &mut names, diagnostics: self.diagnostics, types: None }
                            .frame(&path)
                            .map(FieldValue::Frame);
                    }
                    self.error("E0201", "expected a frame such as `r1.tool` or `world`", expr.span, "not a frame");
                    return None;
                }
                let typed = self.eval(expr, module, station);
                self.scalar(ty, &typed, expr.span, &field.key.display())
            }
        }
    }

    fn count_of(&mut self, typed: &Typed, span: Span) -> Option<u32> {
        match (&typed.ty, &typed.value) {
            (Ty::Unknown, _) => None,
            (_, Some(Value::Num(n))) => match n.as_count().and_then(|n| u32::try_from(n).ok()) {
                Some(n) => Some(n),
                None => {
                    self.error("E0205", "a count is a whole number of zero or more", span, "not a count");
                    None
                }
            },
            (ty, _) => {
                self.error("E0201", format!("expected a count, found a {ty}"), span, "not a count");
                None
            }
        }
    }

    fn scalar(&mut self, ty: FieldTy, typed: &Typed, span: Span, field: &str) -> Option<FieldValue> {
        if typed.ty.is_unknown() {
            return None;
        }
        let mismatch = |this: &mut Self, found: &Ty| {
            this.diagnostics.push(Diagnostic::error(
                "E0201",
                format!("`{field}` is {}, not a {found}", ty.describe()),
                span,
                format!("a {found}"),
            ));
            None
        };
        match ty {
            FieldTy::Quantity(dim) => {
                let mut eval_names = NoNames;
                let lab = model::Lab::default();
                let value = Eval { lab: &lab, names: &mut eval_names, diagnostics: self.diagnostics, types: None }.require_quantity(
                    typed,
                    dim,
                    span,
                    &format!("`{field}`"),
                )??;
                if value < 0.0 {
                    self.error("E0205", format!("`{field}` cannot be negative"), span, "negative");
                    return None;
                }
                let quantity = match &typed.value {
                    Some(Value::Quantity(q)) => *q,
                    Some(Value::Num(n)) => Quantity::number(*n),
                    _ => return None,
                };
                Some(FieldValue::Quantity(quantity))
            }
            FieldTy::Count => match &typed.value {
                Some(Value::Num(n)) if n.as_count().is_some() => n.as_count().map(FieldValue::Count),
                Some(Value::Num(_)) => {
                    self.error("E0205", format!("`{field}` is a whole number of zero or more"), span, "not a count");
                    None
                }
                _ => mismatch(self, &typed.ty),
            },
            FieldTy::Text => match &typed.value {
                Some(Value::Text(t)) => Some(FieldValue::Text(t.clone())),
                _ => mismatch(self, &typed.ty),
            },
            FieldTy::Pose => match (&typed.ty, &typed.value) {
                (Ty::Pose(Some(_)), Some(Value::Pose(p))) => p.to_model().map(FieldValue::Pose),
                (Ty::Pose(None), _) => {
                    self.diagnostics.push(
                        Diagnostic::error("E0304", format!("the pose of `{field}` has no frame"), span, "no frame")
                            .with_hint("add the frame it is in, e.g. `in world`"),
                    );
                    None
                }
                _ => mismatch(self, &typed.ty),
            },
            FieldTy::Pair(dim) => match &typed.value {
                Some(Value::Tuple(items)) if items.len() == 2 => match (&items[0], &items[1]) {
                    (Value::Quantity(a), Value::Quantity(b)) if a.dim == dim && b.dim == dim => Some(FieldValue::Pair(*a, *b)),
                    (Value::Quantity(a), _) => {
                        self.error(
                            "E0202",
                            format!("`{field}` is two {}s, not {}s", dim.name(), a.dim.name()),
                            span,
                            format!("{}s", a.dim.name()),
                        );
                        None
                    }
                    _ => {
                        self.diagnostics.push(
                            Diagnostic::error("E0208", format!("`{field}` needs a unit"), span, "no unit")
                                .with_hint(format!("write e.g. `(10, 20) {}`", dim.canonical_unit())),
                        );
                        None
                    }
                },
                _ => mismatch(self, &typed.ty),
            },
            FieldTy::Resolution => match &typed.value {
                Some(Value::Tuple(items)) if items.len() == 2 => match (&items[0], &items[1]) {
                    (Value::Num(w), Value::Num(h)) => {
                        match (w.as_count().and_then(|w| u32::try_from(w).ok()), h.as_count().and_then(|h| u32::try_from(h).ok())) {
                            (Some(w), Some(h)) if w > 0 && h > 0 => Some(FieldValue::Resolution(w, h)),
                            _ => {
                                self.error("E0205", "an image size is two positive whole numbers", span, "not a size");
                                None
                            }
                        }
                    }
                    _ => mismatch(self, &typed.ty),
                },
                _ => mismatch(self, &typed.ty),
            },
            FieldTy::Ref(kind) => match &typed.value {
                Some(Value::Entity(k, name)) if *k == kind => Some(FieldValue::Ref(name.clone())),
                _ => mismatch(self, &typed.ty),
            },
            FieldTy::RefList(kind) => match &typed.value {
                Some(Value::List(items)) => {
                    let mut names = Vec::new();
                    for item in items {
                        match item {
                            Value::Entity(k, name) if *k == kind => names.push(name.clone()),
                            _ => return mismatch(self, &typed.ty),
                        }
                    }
                    Some(FieldValue::RefList(names))
                }
                _ => mismatch(self, &typed.ty),
            },
            FieldTy::Marker => match &typed.value {
                Some(Value::Marker(m)) => Some(FieldValue::Marker(m.clone())),
                _ => mismatch(self, &typed.ty),
            },
            FieldTy::Frame | FieldTy::Points | FieldTy::Tolerance | FieldTy::Tool | FieldTy::Gripper | FieldTy::CountOf => {
                mismatch(self, &typed.ty)
            }
        }
    }

    fn struct_value(&mut self, ty: FieldTy, kind: &ast::Ident, body: &Block, span: Span, module: usize) -> Option<FieldValue> {
        let allowed: &[&str] = if ty == FieldTy::Tool { &["probe"] } else { &["fingers", "vacuum"] };
        if !allowed.contains(&kind.name.as_str()) {
            let mut d = Diagnostic::error(
                "E0201",
                format!("`{}` is not a {}", kind.name, if ty == FieldTy::Tool { "tool" } else { "gripper" }),
                kind.span,
                "unknown kind",
            );
            if let Some(near) = did_you_mean(&kind.name, allowed.iter().copied()) {
                d = d.with_hint(format!("did you mean `{near}`?"));
            } else {
                d = d.with_hint(format!("expected {}", allowed.join(" or ")));
            }
            self.diagnostics.push(d);
            return None;
        }
        let fields = schema::struct_fields(&kind.name)?;
        let spec: &'static KindSpec = match kind.name.as_str() {
            "probe" => &PROBE_SPEC,
            "fingers" => &FINGERS_SPEC,
            _ => &VACUUM_SPEC,
        };
        let contents = self.read_entries(fields, spec, body, module, None, &kind.name);
        for required in fields.iter().filter(|f| f.required) {
            if !contents.present.iter().any(|p| p == required.name) {
                self.diagnostics.push(
                    Diagnostic::error(
                        "E0104",
                        format!("`{}` needs `{}`", kind.name, required.name),
                        span,
                        format!("`{}` missing", required.name),
                    )
                    .with_hint(format!("`{}` is {}: {}", required.name, required.ty.describe(), required.doc)),
                );
                return None;
            }
        }
        match kind.name.as_str() {
            "probe" => {
                let tip = contents.quantity::<Millimetres>("tip")?;
                if tip.get() <= 0.0 {
                    self.error("E0205", "the probe tip must be larger than zero", contents.span("tip").unwrap_or(span), "not positive");
                    return None;
                }
                let noise = contents.quantity::<Millimetres>("noise").unwrap_or(DEFAULT_TOUCH_NOISE);
                let stem = contents.quantity::<Millimetres>("stem").unwrap_or_default();
                Some(FieldValue::Tool(model::Tool::Probe { tip, stem, noise }))
            }
            "fingers" => Some(FieldValue::Gripper(model::Gripper::Fingers {
                open: contents.quantity::<Millimetres>("open")?,
                force: contents.quantity::<Newtons>("force"),
            })),
            _ => {
                let output = contents.count("output").and_then(|o| u32::try_from(o).ok())?;
                Some(FieldValue::Gripper(model::Gripper::Vacuum { output }))
            }
        }
    }
}

const PROBE_SPEC: KindSpec =
    KindSpec { keyword: "probe", doc: "", fields: &[], model: None, actions: false, sub_blocks: &[], entries: EntryKeys::FieldsOnly };
const FINGERS_SPEC: KindSpec =
    KindSpec { keyword: "fingers", doc: "", fields: &[], model: None, actions: false, sub_blocks: &[], entries: EntryKeys::FieldsOnly };
const VACUUM_SPEC: KindSpec =
    KindSpec { keyword: "vacuum", doc: "", fields: &[], model: None, actions: false, sub_blocks: &[], entries: EntryKeys::FieldsOnly };

/// Names for evaluations that resolve nothing (unit checks of values already computed).
struct NoNames;

impl Names for NoNames {
    fn lookup(&mut self, _name: &str, _span: Span) -> Option<Typed> {
        None
    }
    fn candidates(&self) -> Vec<String> {
        Vec::new()
    }
}

/// `r1.tool` written as an expression, read back as a frame path.
fn expr_path(expr: &ast::Expr) -> Option<ast::Path> {
    let mut segments = Vec::new();
    let mut current = expr;
    loop {
        match &current.kind {
            ast::ExprKind::Name(name) => {
                segments.push(ast::Ident { name: name.clone(), span: current.span });
                break;
            }
            ast::ExprKind::Member { base, name } => {
                segments.push(name.clone());
                current = base;
            }
            _ => return None,
        }
    }
    segments.reverse();
    Some(ast::Path { segments, span: expr.span })
}

/// The exact value of a count literal, for parameters and fields.
pub fn as_count(value: &Value) -> Option<u64> {
    match value {
        Value::Num(n) => n.as_count(),
        _ => None,
    }
}

pub fn pose_value(pose: &Pose) -> PoseValue {
    PoseValue::from_model(pose)
}

pub fn num_to_f64(n: Num) -> f64 {
    n.to_f64()
}

/// A limit as a person reads it: `1000 mm/s`, `20 N`.
fn fmt_quantity<U: Unit>(value: U) -> String {
    format!("{} {}", crate::units::format_float(value.get()), U::SYMBOL)
}
