//! Typing and constant evaluation of expressions, shared by the lab block and protocols.
//!
//! Every expression gets a [`Typed`]: its type, and its value when the checker can compute it.
//! Problems become diagnostics and the expression becomes [`Ty::Unknown`], which is accepted
//! everywhere so that one mistake is reported once. `mod.rs` holds the evaluator and names;
//! `frames.rs`, `members.rs`, `operators.rs` and `calls.rs` one kind of expression each.

use crate::model::{FiducialMarker, Frame, Lab, Pose};
use crate::script::compile::{Scripts, Signature};
use crate::types::{Kind, ModelKind, Ty, Typed, Value};
use crate::units::{find_unit, parse_number, Dim, LiteralError, Num, Quantity, Ratio, UNITS};
use labflow_grammar::ast::{Arg, BinaryOp, Expr, ExprKind, Path, UnaryOp};
use labflow_grammar::{did_you_mean, Diagnostic, Span};

mod calls;
mod frames;
mod members;
mod operators;

/// How plain names resolve where an expression is written.
pub trait Names {
    /// The meaning of `name`, or `None` if it means nothing here. Implementations record what
    /// it names for the typed tree.
    fn lookup(&mut self, name: &str, span: Span) -> Option<Typed>;
    /// Names that could have been meant, for "did you mean".
    fn candidates(&self) -> Vec<String>;
    /// Inside a station block: that station, whose frames `inst` and `marker` name.
    fn station(&self) -> Option<String> {
        None
    }
    /// The script functions callable here.
    fn scripts(&self) -> Option<std::sync::Arc<Scripts>> {
        None
    }
    /// Records a use of a declaration that is not a name lookup (a call of a script function).
    fn reference(&mut self, _use_span: Span, _def_span: Span) {}
    /// Called with every expression evaluated and what it gave, for the typed tree.
    fn record(&mut self, _expr: &Expr, _typed: &Typed) {}
    /// Called with every frame path resolved (`None`: not known before the run).
    fn record_frame(&mut self, _path: &Path, _frame: Option<&Frame>) {}
}

/// Member names of each kind, for "did you mean" and completion.
pub fn members_of(ty: &Ty) -> &'static [&'static str] {
    match ty {
        Ty::Entity(Kind::Station) => &["handover", "inst", "marker", "at"],
        Ty::Entity(Kind::Arm) => &["base", "tool", "home", "mount"],
        Ty::Entity(Kind::Storage) => &["at"],
        Ty::Entity(Kind::Zone) => &["empty", "observe"],
        Ty::Entity(Kind::Scanner) => &["pose", "button"],
        Ty::Detection(_) => &["label", "pose"],
        Ty::List(_) | Ty::Map(_) => &["count", "empty"],
        _ => &[],
    }
}

pub struct Eval<'a> {
    pub lab: &'a Lab,
    pub names: &'a mut dyn Names,
    pub diagnostics: &'a mut Vec<Diagnostic>,
}

impl Eval<'_> {
    fn error(&mut self, code: &'static str, message: impl Into<String>, span: Span, label: impl Into<String>) -> Typed {
        self.diagnostics.push(Diagnostic::error(code, message, span, label));
        Typed::unknown()
    }

    fn push(&mut self, diagnostic: Diagnostic) -> Typed {
        self.diagnostics.push(diagnostic);
        Typed::unknown()
    }

    pub fn expr(&mut self, expr: &Expr) -> Typed {
        let typed = self.expr_untracked(expr);
        self.names.record(expr, &typed);
        typed
    }

    fn expr_untracked(&mut self, expr: &Expr) -> Typed {
        match &expr.kind {
            ExprKind::Number(text) => match parse_number(text) {
                Ok(n) => number(n),
                Err(_) => self.error("E0207", "this number is too large", expr.span, "too large"),
            },
            ExprKind::Quantity { value, unit } => self.quantity(value, &unit.name, expr.span, unit.span),
            ExprKind::Text(text) => Typed::constant(Ty::Text, Value::Text(text.clone())),
            ExprKind::Bool(b) => Typed::constant(Ty::Bool, Value::Bool(*b)),
            ExprKind::Name(name) => self.name(name, expr.span),
            ExprKind::Member { base, name } => {
                let base_typed = self.expr(base);
                self.member(base_typed, &name.name, name.span, base.span)
            }
            ExprKind::Index { base, index } => {
                let base_typed = self.expr(base);
                let index_typed = self.expr(index);
                self.index(base_typed, index_typed, index.span, expr.span)
            }
            ExprKind::Call { callee, args } => self.call(callee, args, expr.span),
            ExprKind::List(items) => self.list(items, expr.span),
            ExprKind::Tuple { items, unit } => self.tuple(items, unit.as_ref().map(|u| (u.name.as_str(), u.span)), expr.span),
            ExprKind::Unary { op, operand } => {
                let operand_typed = self.expr(operand);
                self.unary(*op, operand_typed, expr.span)
            }
            ExprKind::Binary { op, lhs, rhs } => {
                let l = self.expr(lhs);
                let r = self.expr(rhs);
                self.binary(*op, l, r, lhs.span, rhs.span, expr.span)
            }
            ExprKind::InFrame { value, frame } => {
                let value_typed = self.expr(value);
                let frame_typed = self.frame(frame);
                self.in_frame(value_typed, frame_typed, value.span, frame.span)
            }
        }
    }

    fn quantity(&mut self, value: &str, unit: &str, span: Span, unit_span: Span) -> Typed {
        match Quantity::from_literal(value, unit) {
            Ok(q) => Typed::constant(Ty::Quantity(q.dim), Value::Quantity(q)),
            Err(LiteralError::UnknownUnit) => {
                let mut d = Diagnostic::error("E0204", format!("unknown unit `{unit}`"), unit_span, "not a unit");
                if unit.eq_ignore_ascii_case("e") {
                    // `2.5e-3 s` reads as 2.5 of a unit `e`, minus 3 s.
                    return self.push(d.with_hint(
                        "numbers are written out in full: the language reads no exponent; write e.g. `0.0025 s` or `2.5 ms`, not `2.5e-3 s`",
                    ));
                }
                match did_you_mean(unit, UNITS.iter().map(|u| u.name)) {
                    Some(near) => d = d.with_hint(format!("did you mean `{near}`?")),
                    None => {
                        let all: Vec<&str> = UNITS.iter().map(|u| u.name).collect();
                        d = d.with_hint(format!("the units are {}", all.join(", ")));
                    }
                }
                self.push(d)
            }
            Err(LiteralError::TooLarge) => self.error("E0207", "this number is too large", span, "too large"),
        }
    }

    fn name(&mut self, name: &str, span: Span) -> Typed {
        if let Some(typed) = self.names.lookup(name, span) {
            return typed;
        }
        let candidates = self.names.candidates();
        let mut d = Diagnostic::error("E0101", format!("unknown name `{name}`"), span, "not found in this scope");
        if let Some(near) = did_you_mean(name, candidates.iter().map(String::as_str)) {
            d = d.with_hint(format!("did you mean `{near}`?"));
        }
        self.push(d)
    }

    /// Checks that `typed` is a quantity of `dim`; returns its canonical value when constant.
    /// `None` when it is not of that dimension (reported).
    pub fn require_quantity(&mut self, typed: &Typed, dim: Dim, span: Span, what: &str) -> Option<Option<f64>> {
        match (&typed.ty, &typed.value) {
            (Ty::Unknown, _) => None,
            (Ty::Quantity(d), v) if *d == dim => Some(match v {
                Some(Value::Quantity(q)) => Some(q.canonical()),
                _ => None,
            }),
            (Ty::Count | Ty::Number, v) if dim.is_none() => Some(numeric(v).map(Num::to_f64)),
            (Ty::Count | Ty::Number, _) => {
                self.diagnostics.push(
                    Diagnostic::error("E0208", format!("{what} needs a unit: it is a {}", dim.name()), span, "no unit")
                        .with_hint(format!("write e.g. `{}`", example_unit(dim))),
                );
                None
            }
            (Ty::Quantity(d), _) => {
                self.diagnostics.push(Diagnostic::error(
                    "E0202",
                    format!("{what} must be a {}, but this is a {}", dim.name(), d.name()),
                    span,
                    format!("a {}", d.name()),
                ));
                None
            }
            (other, _) => {
                self.diagnostics.push(Diagnostic::error(
                    "E0201",
                    format!("{what} must be a {}, not a {other}", dim.name()),
                    span,
                    format!("a {other}"),
                ));
                None
            }
        }
    }
}

fn frame_value(frame: Frame) -> Typed {
    Typed::constant(Ty::FrameRef(frame.clone()), Value::Frame(frame))
}

/// A plain number: `count` when it is a whole number of zero or more.
pub fn number(n: Num) -> Typed {
    let ty = if n.as_count().is_some() { Ty::Count } else { Ty::Number };
    Typed::constant(ty, Value::Num(n))
}

fn numeric(value: &Option<Value>) -> Option<Num> {
    match value {
        Some(Value::Num(n)) => Some(*n),
        Some(Value::Quantity(q)) => Some(q.value),
        _ => None,
    }
}

pub fn example_unit(dim: Dim) -> String {
    format!("10 {}", dim.canonical_unit())
}

/// `pose + offset`: the translation is added along the axes of the pose's frame and the rotation
/// is applied after the pose's own, so `handover + offset(z: 20 mm)` is 20 mm above it.
pub fn apply_offset(pose: &Pose<Option<Frame>>, offset: &[f64; 6], subtract: bool) -> Pose<Option<Frame>> {
    let sign = if subtract { -1.0 } else { 1.0 };
    Pose::from_isometry(&crate::value::apply_offset(&pose.isometry(), offset, sign), pose.frame.clone())
}

/// Whether a model kind declared `name` (used by `ModelKind` lookups in names).
pub fn model_typed(kind: ModelKind, name: &str) -> Typed {
    Typed::constant(Ty::Model(kind), Value::Model(kind, name.to_string()))
}
