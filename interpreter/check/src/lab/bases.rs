//! Mobile bases: the arms they carry, their speed and accuracies, and one base per lab.

use super::contents::{Contents, FieldValue};
use super::LabBuilder;
use crate::model::{self, DeviceKind};
use crate::symbols::ModelItem;
use labflow_cell::units::{Kilograms, Millimetres, MillimetresPerSecond};
use labflow_grammar::ast::Decl;
use std::collections::HashMap;

impl LabBuilder<'_> {
    pub(super) fn base(&mut self, decl: &Decl, c: &Contents, model: Option<&ModelItem>, m: Option<&Contents>) -> model::Base {
        let arms = match c.fields.get("arms") {
            Some((FieldValue::RefList(arms), _)) => arms.clone(),
            _ => Vec::new(),
        };
        model::Base {
            name: decl.name.name.clone(),
            model: model.map(|i| i.name.clone()),
            vendor: m.and_then(|m| m.text("vendor")),
            arms,
            max_speed: c.quantity::<MillimetresPerSecond>("max_speed").or_else(|| m.and_then(|m| m.quantity("max_speed"))),
            waypoint_accuracy: m.and_then(|m| m.quantity::<Millimetres>("waypoint_accuracy")),
            docking_accuracy: m.and_then(|m| m.quantity::<Millimetres>("docking_accuracy")),
            payload: m.and_then(|m| m.quantity::<Kilograms>("payload")),
            connection: self.connection(DeviceKind::Base, decl, c, "address"),
        }
    }

    pub(super) fn check_bases(&mut self, lab: &model::Lab) {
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
}
