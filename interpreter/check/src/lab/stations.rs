//! Stations: their frames, actions (the model's, then their own) and touch points.

use super::contents::{Contents, FieldValue};
use super::{LabBuilder, LabNames};
use crate::eval::Eval;
use crate::model::{self, ActionRole, DeviceKind, Frame, InstrumentAction, TouchFace, TouchPoints};
use crate::schema::FieldTy;
use crate::symbols::ModelItem;
use crate::types::{Ty, Value};
use crate::units::Dim;
use labflow_cell::units::Seconds;
use labflow_grammar::ast::{self, Decl, Entry, KeyKind};
use labflow_grammar::{did_you_mean, Diagnostic, Span};
use std::collections::HashMap;

impl LabBuilder<'_> {
    pub(super) fn station(&mut self, decl: &Decl, c: &Contents, model: Option<&ModelItem>, m: Option<&Contents>) -> model::Station {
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
        let actions = self.station_actions(decl, c, model);
        let touch = c.subs.first().and_then(|sub| self.touch(sub, &name));
        for extra in c.subs.iter().skip(1) {
            self.error("E0105", "a station has one `touch` block", extra.name.span, "second touch block");
        }
        model::Station {
            name,
            model: model.map(|i| i.name.clone()),
            vendor: m.and_then(|m| m.text("vendor")),
            dock: c.text("dock"),
            vl_marker: c.count("vl_marker").and_then(|n| u32::try_from(n).ok()),
            at,
            marker,
            touch,
            handover,
            tolerance: c.tolerance("tolerance").or_else(|| m.and_then(|m| m.tolerance("tolerance"))),
            actions,
            connection: self.connection(DeviceKind::Instrument, decl, c, "address"),
        }
    }

    /// A station's actions: its model's, then its own, which replace the model's of the same
    /// name; at most one action in each role.
    fn station_actions(&mut self, decl: &Decl, c: &Contents, model: Option<&ModelItem>) -> Vec<InstrumentAction> {
        let name = &decl.name.name;
        let mut actions: Vec<InstrumentAction> = Vec::new();
        if let Some(model) = model {
            // Read where they are written, so that the typed tree finds what they gave.
            let model_actions = model.decl.body.entries.iter().filter_map(|e| match e {
                Entry::Action(a) => Some(a),
                _ => None,
            });
            for action in model_actions {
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
        actions
    }

    pub(super) fn action(&mut self, action: &ast::Action, module: usize) -> Option<InstrumentAction> {
        let mut names = LabNames { symbols: self.symbols, module, station: None, nodes: Some(&mut *self.nodes) };
        let lab = model::Lab::default();
        let typed = Eval { lab: &lab, names: &mut names, diagnostics: self.diagnostics }.expr(&action.duration);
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

    pub(super) fn touch(&mut self, sub: &ast::SubBlock, station: &str) -> Option<TouchPoints> {
        let mut names = LabNames {
            symbols: self.symbols,
            module: self.symbols.lab_module(),
            station: Some(station.to_string()),
            nodes: Some(&mut *self.nodes),
        };
        let lab = model::Lab::default();
        let frame = match &sub.frame {
            Some(path) => Eval { lab: &lab, names: &mut names, diagnostics: self.diagnostics }.frame(path)?,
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
}
