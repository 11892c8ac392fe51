//! Model declarations (labware, arm and base models, instruments), wherever they are, and the
//! `NAME: MODEL` references of lab declarations to them.

use super::contents::Contents;
use super::LabBuilder;
use crate::model;
use crate::schema;
use crate::symbols::Reference;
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
                lab.labware.push(model::Labware {
                    name: item.name.clone(),
                    footprint: contents.pair::<Millimetres>("footprint"),
                    height: contents.quantity::<Millimetres>("height"),
                    wells: contents.count("wells").and_then(|n| u32::try_from(n).ok()),
                });
            }
            model_fields.push(contents);
        }
        model_fields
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
}
