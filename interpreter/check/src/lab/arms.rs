//! Arms: the work envelope, the one top speed and force limit, tools and grippers.

use super::contents::{Contents, FieldValue};
use super::{fmt_quantity, LabBuilder};
use crate::model::{self, DeviceKind};
use crate::symbols::ModelItem;
use labflow_cell::kinematics::LevelArm;
use labflow_cell::units::{DegreesPerSecond, Kilograms, Millimetres, MillimetresPerSecond, Newtons, Seconds};
use labflow_grammar::ast::Decl;
use labflow_grammar::{did_you_mean, Diagnostic};

impl LabBuilder<'_> {
    pub(super) fn arm(
        &mut self,
        decl: &Decl,
        c: &Contents,
        model: Option<&ModelItem>,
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
            vendor: m.and_then(|m| m.text("vendor")),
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
            repeatability: m.and_then(|m| m.quantity::<Millimetres>("repeatability")),
            kinematics: m.and_then(|m| self.kinematics(m)),
            max_joint_speed: m.and_then(|m| m.quantity::<DegreesPerSecond>("max_joint_speed")),
            joint_ramp: m.and_then(|m| m.quantity::<Seconds>("joint_ramp")),
            connection: self.connection(DeviceKind::Arm, decl, c, "address"),
        }
    }

    /// An arm model's joint geometry, when labflow models it (its joints' figures are read
    /// beside it; a dry-run times moves by joints when it has all three).
    fn kinematics(&mut self, m: &Contents) -> Option<String> {
        let name = m.text("kinematics")?;
        if LevelArm::from_name(&name).is_none() {
            if let Some(span) = m.span("kinematics") {
                let mut d = Diagnostic::error("E0205", format!("labflow models no joint geometry \"{name}\""), span, "unknown geometry")
                    .with_hint(format!("the geometries it models: {}", LevelArm::NAMES.join(", ")));
                if let Some(near) = did_you_mean(&name, LevelArm::NAMES.iter().copied()) {
                    d = d.with_hint(format!("did you mean \"{near}\"?"));
                }
                self.diagnostics.push(d);
            }
            return None;
        }
        Some(name)
    }
}
