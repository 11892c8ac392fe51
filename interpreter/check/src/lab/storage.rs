//! Where labware and parts wait: storages, zones a camera watches, and drop bins.

use super::contents::{Contents, FieldValue};
use super::LabBuilder;
use crate::model::{self, Pose};
use crate::symbols::Entity;
use labflow_cell::units::{Millimetres, Pixels};
use labflow_grammar::ast::KeyKind;

/// A zone's grid cell when it declares none.
const DEFAULT_GRID: Pixels = Pixels::new(20.0);

/// A storage, once it has its pose (a missing one is reported as missing).
pub(super) fn storage(name: &str, c: &Contents) -> Option<model::Storage> {
    let holds = match c.fields.get("holds") {
        Some((FieldValue::CountOf(n, kind), _)) => Some((*n, kind.clone())),
        _ => None,
    };
    Some(model::Storage { name: name.to_string(), at: c.pose("at")?, holds })
}

impl LabBuilder<'_> {
    /// A zone, once it has its camera, observation pose and pick height.
    pub(super) fn zone(&mut self, name: &str, c: &Contents) -> Option<model::Zone> {
        let (Some(camera), Some(observe), Some(pick_z)) = (c.reference("camera"), c.pose("observe"), c.quantity::<Millimetres>("pick_z"))
        else {
            return None;
        };
        let frame = c.frame("frame").unwrap_or_else(|| observe.frame.clone());
        let grid = match (c.quantity::<Pixels>("grid"), c.span("grid")) {
            (Some(g), Some(span)) => {
                if g.get() <= 0.0 {
                    self.error("E0205", "the grid cell must be larger than zero", span, "not positive");
                }
                g
            }
            _ => DEFAULT_GRID,
        };
        Some(model::Zone { name: name.to_string(), camera, observe, frame, pick_z, homography: c.text("homography"), grid })
    }

    pub(super) fn bins(&mut self, entity: &Entity, c: &Contents) -> model::Bins {
        let mut entries: Vec<(String, Pose)> = Vec::new();
        for (key, span, pose) in &c.entries {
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
        model::Bins { name: entity.name.clone(), entries }
    }
}
