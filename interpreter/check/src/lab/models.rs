//! Model declarations (labware, arm and base models, instruments), wherever they are, and the
//! `NAME: MODEL` references of lab declarations to them.

use super::contents::Contents;
use super::{fmt_quantity, LabBuilder};
use crate::model;
use crate::schema;
use crate::symbols::ModelItem;
use crate::typed::Target;
use crate::types::{Kind, ModelKind};
use labflow_cell::units::Millimetres;
use labflow_grammar::ast::Decl;
use labflow_grammar::{did_you_mean, Diagnostic};

impl<'a> LabBuilder<'a> {
    /// Checks every model declaration once, and resolves the labware among them into `lab`. The
    /// contents are indexed as the symbol table's models, for the declarations that name them.
    pub(super) fn models(&mut self, lab: &mut model::Lab) -> Vec<Contents<'a>> {
        let symbols = self.symbols;
        let mut model_fields = Vec::new();
        for item in &symbols.models {
            let spec = schema::model_kind(item.kind);
            let contents = self.read_block(spec, &item.decl, item.module, None);
            if item.kind == ModelKind::Labware {
                lab.labware.push(self.labware(item, &contents));
            }
            model_fields.push(contents);
        }
        model_fields
    }

    /// A labware and its grid of wells, which must add up: `rows × columns` wells, every well
    /// centre on the footprint.
    fn labware(&mut self, item: &ModelItem, c: &Contents) -> model::Labware {
        let count = |name: &str| c.count(name).and_then(|n| u32::try_from(n).ok());
        let labware = model::Labware {
            name: item.name.clone(),
            footprint: c.pair::<Millimetres>("footprint"),
            height: c.quantity::<Millimetres>("height"),
            wells: count("wells"),
            rows: count("rows"),
            columns: count("columns"),
            well_pitch: c.quantity::<Millimetres>("well_pitch"),
            a1_offset: c.pair::<Millimetres>("a1_offset"),
        };
        let name = &item.name;
        let at = |field: &str| c.span(field).unwrap_or(item.decl.name.span);
        if let (Some(wells), Some(rows), Some(columns)) = (labware.wells, labware.rows, labware.columns) {
            if u64::from(rows) * u64::from(columns) != u64::from(wells) {
                self.diagnostics.push(
                    Diagnostic::error(
                        "E0114",
                        format!(
                            "`{name}` has {rows} rows of {columns} wells, which is {} wells, not {wells}",
                            u64::from(rows) * u64::from(columns)
                        ),
                        at("wells"),
                        "not rows × columns",
                    )
                    .with_label(at("rows"), "rows")
                    .with_label(at("columns"), "columns"),
                );
            }
        }
        if let Some(pitch) = labware.well_pitch {
            if pitch.get() <= 0.0 {
                self.error("E0205", "the well pitch must be larger than zero", at("well_pitch"), "not positive");
            }
        }
        // The centre of the last well of a row (of a column) is A1's plus a pitch per further
        // column (row); it must stay on the footprint, whose length the columns run along.
        if let (Some((length, width)), Some((left, top))) = (labware.footprint, labware.a1_offset) {
            let pitch = labware.well_pitch.map_or(0.0, |p| p.get());
            let extent = |first: Millimetres, wells: Option<u32>| first.get() + pitch * f64::from(wells.unwrap_or(1).saturating_sub(1));
            for (reach, edge, side, of) in
                [(extent(left, labware.columns), length, "left", "length"), (extent(top, labware.rows), width, "top", "width")]
            {
                if reach > edge.get() {
                    self.diagnostics.push(
                        Diagnostic::error(
                            "E0114",
                            format!(
                                "the wells of `{name}` reach {} from its {side} edge, beyond its {of} of {}",
                                fmt_quantity(Millimetres::new(reach)),
                                fmt_quantity(edge)
                            ),
                            at("a1_offset"),
                            "the wells leave the footprint",
                        )
                        .with_label(at("footprint"), "the footprint"),
                    );
                }
            }
        }
        labware
    }

    /// The model a `NAME: MODEL` declaration names, as an index into the symbol table's models.
    /// `Err` when the model was named but is wrong (already reported).
    pub(super) fn resolve_model(&mut self, kind: Kind, decl: &Decl, module: usize) -> Result<Option<usize>, ()> {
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
                self.nodes.name(model_name.span, Target::Model(item.kind), item.decl.name.span);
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
}
