//! Single field values (quantities, counts, texts, poses, references, ...) and the nested
//! `probe { ... }`, `fingers { ... }` and `vacuum { ... }` blocks.

use super::contents::FieldValue;
use super::{LabBuilder, DEFAULT_TOUCH_NOISE};
use crate::eval::{Eval, Names};
use crate::model;
use crate::schema::{self, EntryKeys, FieldTy, KindSpec};
use crate::types::{Ty, Typed, Value};
use crate::units::Quantity;
use labflow_cell::units::{Millimetres, Newtons};
use labflow_grammar::ast::{self, Block};
use labflow_grammar::{did_you_mean, Diagnostic, Span};

impl LabBuilder<'_> {
    pub(super) fn scalar(&mut self, ty: FieldTy, typed: &Typed, span: Span, field: &str) -> Option<FieldValue> {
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
                let value = Eval { lab: &lab, names: &mut eval_names, diagnostics: self.diagnostics }.require_quantity(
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
                (Ty::Pose(Some(_)), Some(Value::Pose(p))) => p.framed().map(FieldValue::Pose),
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
            FieldTy::Frame
            | FieldTy::Points
            | FieldTy::Tolerance
            | FieldTy::Capture
            | FieldTy::Tool
            | FieldTy::Gripper
            | FieldTy::CountOf => mismatch(self, &typed.ty),
        }
    }

    pub(super) fn struct_value(&mut self, ty: FieldTy, kind: &ast::Ident, body: &Block, span: Span, module: usize) -> Option<FieldValue> {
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

const PROBE_SPEC: KindSpec = KindSpec {
    keyword: "probe",
    doc: "",
    fields: &[],
    model: None,
    actions: false,
    sub_blocks: &[],
    entries: EntryKeys::FieldsOnly,
    example: "",
};
const FINGERS_SPEC: KindSpec = KindSpec {
    keyword: "fingers",
    doc: "",
    fields: &[],
    model: None,
    actions: false,
    sub_blocks: &[],
    entries: EntryKeys::FieldsOnly,
    example: "",
};
const VACUUM_SPEC: KindSpec = KindSpec {
    keyword: "vacuum",
    doc: "",
    fields: &[],
    model: None,
    actions: false,
    sub_blocks: &[],
    entries: EntryKeys::FieldsOnly,
    example: "",
};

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
