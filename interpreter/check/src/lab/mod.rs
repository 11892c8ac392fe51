//! Checking the `lab` block and the model declarations, and resolving them to a [`model::Lab`].
//!
//! [`LabBuilder::build`] reads the model declarations, then each lab declaration against its
//! kind's schema ([`read`], [`values`]), and resolves it in the module of its kind: [`arms`],
//! [`bases`], [`cameras`] (with marker sets, scanners and buttons), [`stations`], [`storage`]
//! (with zones and bins) and [`scripts`]. Last come the checks across declarations (the cameras
//! arms carry, the arms bases carry).

mod arms;
mod bases;
mod cameras;
mod contents;
mod devices;
mod models;
mod read;
mod scripts;
mod stations;
mod storage;
mod values;

use crate::eval::Names;
use crate::model;
use crate::schema;
use crate::symbols::Symbols;
use crate::typed::{Nodes, Target};
use crate::types::{Kind, Ty, Typed, Value};
use crate::units::Num;
use labflow_cell::units::{Millimetres, Unit};
use labflow_grammar::{Diagnostic, Span};
use std::collections::HashMap;

pub use scripts::{MAX_CALL_DEPTH, MAX_MEMORY_MB};

/// The predefined ArUco and AprilTag dictionaries (OpenCV's names without `DICT_`, in lower case).
pub use labflow_cell::MARKER_DICTIONARIES as ARUCO_DICTIONARIES;

/// The standard deviation of a touch contact when the probe does not say.
pub const DEFAULT_TOUCH_NOISE: Millimetres = Millimetres::new(0.1);

/// How names resolve inside the lab block and model declarations.
pub struct LabNames<'a> {
    pub symbols: &'a Symbols,
    pub module: usize,
    pub station: Option<String>,
    /// Where the declarations' expressions and names are recorded, for the typed tree (`None`
    /// for a parameter's value, which is not part of it).
    pub nodes: Option<&'a mut Nodes>,
}

impl Names for LabNames<'_> {
    fn lookup(&mut self, name: &str, span: Span) -> Option<Typed> {
        if let Some(entity) = self.symbols.entity(name) {
            if let Some(nodes) = self.nodes.as_deref_mut() {
                nodes.name(span, Target::Entity(entity.kind), entity.decl.name.span);
            }
            return Some(Typed::constant(Ty::Entity(entity.kind), Value::Entity(entity.kind, entity.name.clone())));
        }
        if let Some(item) = self.symbols.model(self.module, name) {
            if let Some(nodes) = self.nodes.as_deref_mut() {
                nodes.name(span, Target::Model(item.kind), item.decl.name.span);
            }
            return Some(crate::eval::model_typed(item.kind, &item.name));
        }
        None
    }

    fn record(&mut self, expr: &labflow_grammar::ast::Expr, typed: &Typed) {
        if let Some(nodes) = self.nodes.as_deref_mut() {
            nodes.expr(expr, typed);
        }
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

pub struct LabBuilder<'a> {
    pub symbols: &'a Symbols,
    pub diagnostics: &'a mut Vec<Diagnostic>,
    /// What the declarations' expressions gave and their names named: the typed tree's source
    /// ([`crate::typed::decls`]).
    pub nodes: &'a mut Nodes,
}

impl LabBuilder<'_> {
    fn error(&mut self, code: &'static str, message: impl Into<String>, span: Span, label: impl Into<String>) {
        self.diagnostics.push(Diagnostic::error(code, message, span, label));
    }

    /// Checks every declaration and resolves the lab.
    pub fn build(&mut self) -> model::Lab {
        let symbols = self.symbols;
        let mut lab =
            model::Lab { name: symbols.lab.as_ref().map(|(_, n, _)| n.name.clone()).unwrap_or_default(), ..model::Lab::default() };
        // Model declarations, wherever they are: checked once each.
        let model_fields = self.models(&mut lab);
        let module = symbols.lab_module();
        let mut camera_claims: HashMap<String, (String, Span)> = HashMap::new();
        let mut scripts_decl: Option<String> = None;
        for entity in &symbols.entities {
            let spec = schema::lab_kind(entity.kind);
            let station = (entity.kind == Kind::Station).then(|| entity.name.clone());
            let c = self.read_block(spec, &entity.decl, module, station);
            let (model, model_failed) = match self.resolve_model(entity.kind, &entity.decl, module) {
                Ok(model) => (model, false),
                Err(()) => (None, true),
            };
            let model_item = model.map(|i| &symbols.models[i]);
            let m = model.and_then(|i| model_fields.get(i));
            let decl = &entity.decl;
            match entity.kind {
                Kind::Arm => {
                    let arm = self.arm(decl, &c, model_item, m, model_failed);
                    if let Some(camera) = &arm.camera {
                        camera_claims.insert(camera.clone(), (arm.name.clone(), c.span("camera").unwrap_or(decl.name.span)));
                    }
                    lab.arms.push(arm);
                }
                Kind::Base => lab.bases.push(self.base(decl, &c, model_item, m)),
                Kind::Camera => lab.cameras.push(self.camera(decl, &c)),
                Kind::Station => lab.stations.push(self.station(decl, &c, model_item, m)),
                Kind::Storage => lab.storage.extend(storage::storage(&entity.name, &c)),
                Kind::Zone => lab.zones.extend(self.zone(&entity.name, &c)),
                Kind::Bins => lab.bins.push(self.bins(entity, &c)),
                Kind::Markers => lab.markers.push(self.marker_set(entity, &c)),
                Kind::Scanner => lab.scanners.extend(self.scanner(&entity.name, &c)),
                Kind::Button => lab.buttons.push(cameras::button(&entity.name, &c)),
                Kind::Scripts => self.scripts(entity, &c, &mut scripts_decl, &mut lab.script_limits),
            }
        }
        self.link_cameras(&mut lab, &camera_claims);
        self.check_bases(&lab);
        lab
    }
}

/// The exact value of a count literal, for parameters and fields.
pub fn as_count(value: &Value) -> Option<u64> {
    match value {
        Value::Num(n) => n.as_count(),
        _ => None,
    }
}

pub fn num_to_f64(n: Num) -> f64 {
    n.to_f64()
}

/// A limit as a person reads it: `1000 mm/s`, `20 N`.
fn fmt_quantity<U: Unit>(value: U) -> String {
    format!("{} {}", crate::units::format_float(value.get()), U::SYMBOL)
}
