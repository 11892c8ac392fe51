//! Reading a block against its kind's schema: unknown, repeated and missing fields, and each
//! field's values checked against its [`FieldTy`].

use super::contents::{Contents, FieldValue};
use super::{LabBuilder, LabNames};
use crate::eval::Eval;
use crate::model;
use crate::schema::{EntryKeys, FieldSpec, FieldTy, KindSpec};
use crate::typed::Target;
use crate::types::{ModelKind, Ty, Typed, Value};
use crate::units::Dim;
use labflow_cell::units::{Degrees, Millimetres};
use labflow_grammar::ast::{self, Block, Decl, Entry, KeyKind};
use labflow_grammar::{did_you_mean, Diagnostic, Span};
use std::collections::HashMap;

impl LabBuilder<'_> {
    /// Checks a declaration's block against its kind.
    pub(super) fn read_block<'d>(
        &mut self,
        spec: &'static KindSpec,
        decl: &'d Decl,
        module: usize,
        station: Option<String>,
    ) -> Contents<'d> {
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

    pub(super) fn read_entries<'d>(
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

    pub(super) fn eval(&mut self, expr: &ast::Expr, module: usize, station: Option<String>) -> Typed {
        let mut names = LabNames { symbols: self.symbols, module, station, nodes: Some(&mut *self.nodes) };
        let lab = model::Lab::default();
        Eval { lab: &lab, names: &mut names, diagnostics: self.diagnostics }.expr(expr)
    }

    /// Checks one field's values against its type.
    pub(super) fn field_value(&mut self, field: &ast::Field, ty: FieldTy, module: usize, station: Option<String>) -> Option<FieldValue> {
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
            (FieldTy::CountOf, ast::Value::Expr { expr, of, span }) => self.count_of_labware(expr, of.as_ref(), *span, module, station),
            (_, ast::Value::Expr { of: Some(of), .. }) => {
                self.error(
                    "E0201",
                    format!("`{}` is {}; `of` belongs to counts of labware", field.key.display(), ty.describe()),
                    of.span,
                    "unexpected `of`",
                );
                None
            }
            (FieldTy::Points, _) => self.points(field, module, station),
            (FieldTy::Tolerance, _) => self.tolerance(field, module, station),
            (ty, ast::Value::Expr { expr, .. }) => {
                if ty == FieldTy::Frame {
                    if let Some(path) = expr_path(expr) {
                        let mut names = LabNames { symbols: self.symbols, module, station, nodes: Some(&mut *self.nodes) };
                        let lab = model::Lab::default();
                        return Eval { lab: &lab, names: &mut names, diagnostics: self.diagnostics }.frame(&path).map(FieldValue::Frame);
                    }
                    self.error("E0201", "expected a frame such as `r1.tool` or `world`", expr.span, "not a frame");
                    return None;
                }
                let typed = self.eval(expr, module, station);
                self.scalar(ty, &typed, expr.span, &field.key.display())
            }
        }
    }

    /// `COUNT of LABWARE`, the labware named by an import in `module`.
    fn count_of_labware(
        &mut self,
        expr: &ast::Expr,
        of: Option<&ast::Ident>,
        span: Span,
        module: usize,
        station: Option<String>,
    ) -> Option<FieldValue> {
        let typed = self.eval(expr, module, station);
        let Some(of) = of else {
            self.error("E0201", "write what it holds as `COUNT of LABWARE`, e.g. `5 of microplate_96`", span, "expected `of`");
            return None;
        };
        let count = self.count_of(&typed, expr.span)?;
        match self.symbols.model(module, &of.name) {
            Some(item) if item.kind == ModelKind::Labware => {
                self.nodes.name(of.span, Target::Model(ModelKind::Labware), item.decl.name.span);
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

    /// One or more points, `(x, y, z) mm, ...`.
    fn points(&mut self, field: &ast::Field, module: usize, station: Option<String>) -> Option<FieldValue> {
        let mut points = Vec::new();
        for value in &field.values {
            let ast::Value::Expr { expr, .. } = value else { continue };
            let typed = self.eval(expr, module, station.clone());
            match (&typed.ty, &typed.value) {
                (Ty::Unknown, _) => return None,
                (Ty::Point(_), Some(Value::Point(p, _))) => points.push(*p),
                (ty, _) => {
                    self.error("E0201", format!("expected a point such as `(10, 20, 0) mm`, found a {ty}"), expr.span, "not a point");
                    return None;
                }
            }
        }
        Some(FieldValue::Points(points))
    }

    /// A length and optionally an angle, `1.5 mm, 0.5 deg`.
    fn tolerance(&mut self, field: &ast::Field, module: usize, station: Option<String>) -> Option<FieldValue> {
        let mut position = None;
        let mut angle = None;
        for value in &field.values {
            let ast::Value::Expr { expr, .. } = value else { continue };
            let typed = self.eval(expr, module, station.clone());
            match (&typed.ty, &typed.value) {
                (Ty::Unknown, _) => return None,
                (Ty::Quantity(d), Some(Value::Quantity(q))) if *d == Dim::LENGTH && position.is_none() => position = q.to::<Millimetres>(),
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

    pub(super) fn count_of(&mut self, typed: &Typed, span: Span) -> Option<u32> {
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
