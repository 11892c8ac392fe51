//! Operators: units through every arithmetic operator (dimensions checked, exponents bounded),
//! comparisons of like quantities, poses offset by offsets.

use super::*;

impl Eval<'_> {
    pub(super) fn unary(&mut self, op: UnaryOp, operand: Typed, span: Span) -> Typed {
        match (op, &operand.ty) {
            (_, Ty::Unknown) => Typed::unknown(),
            (UnaryOp::Not, Ty::Bool) => Typed {
                ty: Ty::Bool,
                value: match operand.value {
                    Some(Value::Bool(b)) => Some(Value::Bool(!b)),
                    _ => None,
                },
            },
            (UnaryOp::Neg, Ty::Count | Ty::Number) => match operand.value {
                Some(Value::Num(n)) => number(n.negated()),
                _ => Typed::dynamic(Ty::Number),
            },
            (UnaryOp::Neg, Ty::Quantity(dim)) => Typed {
                ty: Ty::Quantity(*dim),
                value: match operand.value {
                    Some(Value::Quantity(q)) => Some(Value::Quantity(Quantity { value: q.value.negated(), dim: q.dim })),
                    _ => None,
                },
            },
            (UnaryOp::Neg, Ty::Offset) => Typed {
                ty: Ty::Offset,
                value: match operand.value {
                    Some(Value::Offset(o)) => Some(Value::Offset(o.map(|v| -v))),
                    _ => None,
                },
            },
            (UnaryOp::Not, other) => self.error("E0201", format!("`not` needs a bool, not a {other}"), span, "not a bool"),
            (UnaryOp::Neg, other) => self.error("E0201", format!("cannot negate a {other}"), span, "cannot negate"),
        }
    }

    pub(super) fn binary(&mut self, op: BinaryOp, l: Typed, r: Typed, lspan: Span, rspan: Span, span: Span) -> Typed {
        if l.ty.is_unknown() || r.ty.is_unknown() {
            return Typed::unknown();
        }
        match op {
            BinaryOp::And | BinaryOp::Or => {
                if l.ty != Ty::Bool || r.ty != Ty::Bool {
                    let (bad, bad_span) = if l.ty != Ty::Bool { (&l.ty, lspan) } else { (&r.ty, rspan) };
                    return self.error(
                        "E0201",
                        format!("`{}` needs bools on both sides; this is a {bad}", op.symbol()),
                        bad_span,
                        "not a bool",
                    );
                }
                let value = match (&l.value, &r.value) {
                    (Some(Value::Bool(a)), Some(Value::Bool(b))) => {
                        Some(Value::Bool(if op == BinaryOp::And { *a && *b } else { *a || *b }))
                    }
                    _ => None,
                };
                Typed { ty: Ty::Bool, value }
            }
            op if op.is_comparison() => self.compare(op, l, r, lspan, rspan, span),
            BinaryOp::Add | BinaryOp::Sub => self.add(op, l, r, lspan, rspan, span),
            BinaryOp::Mul | BinaryOp::Div => self.multiply(op, l, r, lspan, rspan, span),
            _ => Typed::unknown(),
        }
    }

    pub(super) fn compare(&mut self, op: BinaryOp, l: Typed, r: Typed, lspan: Span, rspan: Span, span: Span) -> Typed {
        let ordering_ok = |t: &Ty| matches!(t, Ty::Count | Ty::Number | Ty::Quantity(_));
        let same = match (&l.ty, &r.ty) {
            (Ty::Count | Ty::Number, Ty::Count | Ty::Number) => true,
            (Ty::Quantity(a), Ty::Quantity(b)) => a == b,
            (a, b) => a == b && matches!(op, BinaryOp::Eq | BinaryOp::Ne),
        };
        if !same {
            if let (Ty::Quantity(a), Ty::Quantity(b)) = (&l.ty, &r.ty) {
                return self.push(
                    Diagnostic::error(
                        "E0203",
                        format!("cannot compare a {} with a {}", a.name(), b.name()),
                        span,
                        "incompatible dimensions",
                    )
                    .with_label(lspan, a.name())
                    .with_label(rspan, b.name()),
                );
            }
            return self.push(
                Diagnostic::error(
                    "E0201",
                    format!("cannot compare a {} with a {} using `{}`", l.ty, r.ty, op.symbol()),
                    span,
                    "mismatched types",
                )
                .with_label(lspan, l.ty.to_string())
                .with_label(rspan, r.ty.to_string()),
            );
        }
        if !matches!(op, BinaryOp::Eq | BinaryOp::Ne) && !ordering_ok(&l.ty) {
            return self.error(
                "E0201",
                format!("a {} has no order; `{}` compares numbers and quantities", l.ty, op.symbol()),
                span,
                "not ordered",
            );
        }
        let value = match (numeric(&l.value), numeric(&r.value)) {
            (Some(a), Some(b)) => {
                let ord = a.compare(b);
                Some(Value::Bool(match op {
                    BinaryOp::Eq => ord.is_eq(),
                    BinaryOp::Ne => ord.is_ne(),
                    BinaryOp::Lt => ord.is_lt(),
                    BinaryOp::Le => ord.is_le(),
                    BinaryOp::Gt => ord.is_gt(),
                    _ => ord.is_ge(),
                }))
            }
            _ => match (&l.value, &r.value, op) {
                (Some(a), Some(b), BinaryOp::Eq) => Some(Value::Bool(a == b)),
                (Some(a), Some(b), BinaryOp::Ne) => Some(Value::Bool(a != b)),
                _ => None,
            },
        };
        Typed { ty: Ty::Bool, value }
    }

    pub(super) fn add(&mut self, op: BinaryOp, l: Typed, r: Typed, lspan: Span, rspan: Span, span: Span) -> Typed {
        let sub = op == BinaryOp::Sub;
        match (&l.ty, &r.ty) {
            (Ty::Count | Ty::Number, Ty::Count | Ty::Number) => match (&l.value, &r.value) {
                // Known: the result's own type, so `3 - 5` is a (negative) number, not a count.
                (Some(Value::Num(a)), Some(Value::Num(b))) => number(if sub { a.minus(*b) } else { a.plus(*b) }),
                // A count minus a count is taken to be a count (`repeat n - 1`), though it may be
                // negative: the checker says so where it knows the values (a plan's parameters),
                // and a run refuses a negative count at the step that uses it.
                _ => Typed::dynamic(if l.ty == Ty::Count && r.ty == Ty::Count { Ty::Count } else { Ty::Number }),
            },
            (Ty::Quantity(a), Ty::Quantity(b)) if a == b => {
                let value = match (&l.value, &r.value) {
                    (Some(Value::Quantity(x)), Some(Value::Quantity(y))) => {
                        Some(Value::Quantity(Quantity { value: if sub { x.value.minus(y.value) } else { x.value.plus(y.value) }, dim: *a }))
                    }
                    _ => None,
                };
                Typed { ty: Ty::Quantity(*a), value }
            }
            (Ty::Quantity(a), Ty::Quantity(b)) => self.push(
                Diagnostic::error(
                    "E0203",
                    format!("cannot {} a {} and a {}", if sub { "subtract" } else { "add" }, a.name(), b.name()),
                    span,
                    "incompatible dimensions",
                )
                .with_label(lspan, a.name())
                .with_label(rspan, b.name()),
            ),
            (Ty::Quantity(d), Ty::Count) | (Ty::Count, Ty::Quantity(d))
                if (if matches!(l.ty, Ty::Count) { &l } else { &r }).value.is_none() =>
            {
                // A count known only at run time (a loop index, a parameter): it counts something,
                // and giving it a unit is rarely what was meant; scaling is.
                let (count_span, quantity_span) = if matches!(l.ty, Ty::Quantity(_)) { (rspan, lspan) } else { (lspan, rspan) };
                self.push(
                    Diagnostic::error(
                        "E0208",
                        format!("cannot {} a count and a {}: a count has no unit", if sub { "subtract" } else { "add" }, d.name()),
                        count_span,
                        "a count",
                    )
                    .with_label(quantity_span, format!("a {}", d.name()))
                    .with_hint(format!(
                        "to step a {} by a count, multiply them (`i * {}`)",
                        d.name(),
                        example_unit(*d)
                    )),
                )
            }
            (Ty::Quantity(d), Ty::Count | Ty::Number) | (Ty::Count | Ty::Number, Ty::Quantity(d)) => {
                let number_span = if matches!(l.ty, Ty::Quantity(_)) { rspan } else { lspan };
                self.push(
                    Diagnostic::error(
                        "E0208",
                        format!("cannot {} a plain number and a {}", if sub { "subtract" } else { "add" }, d.name()),
                        number_span,
                        "this number has no unit",
                    )
                    .with_hint(format!("give the number a unit, e.g. `{}`", example_unit(*d))),
                )
            }
            (Ty::Pose(frame), Ty::Offset) => Typed {
                ty: Ty::Pose(frame.clone()),
                value: match (&l.value, &r.value) {
                    (Some(Value::Pose(p)), Some(Value::Offset(o))) => Some(Value::Pose(apply_offset(p, o, sub))),
                    _ => None,
                },
            },
            (Ty::Point(frame), Ty::Offset) => Typed {
                ty: Ty::Point(frame.clone()),
                value: match (&l.value, &r.value) {
                    (Some(Value::Point(p, f)), Some(Value::Offset(o))) => {
                        let s = if sub { -1.0 } else { 1.0 };
                        Some(Value::Point([p[0] + s * o[0], p[1] + s * o[1], p[2] + s * o[2]], f.clone()))
                    }
                    _ => None,
                },
            },
            (Ty::Offset, Ty::Offset) => Typed {
                ty: Ty::Offset,
                value: match (&l.value, &r.value) {
                    (Some(Value::Offset(a)), Some(Value::Offset(b))) => {
                        let s = if sub { -1.0 } else { 1.0 };
                        let mut out = [0.0; 6];
                        for i in 0..6 {
                            out[i] = a[i] + s * b[i];
                        }
                        Some(Value::Offset(out))
                    }
                    _ => None,
                },
            },
            (Ty::Text, Ty::Text) if !sub => Typed {
                ty: Ty::Text,
                value: match (&l.value, &r.value) {
                    (Some(Value::Text(a)), Some(Value::Text(b))) => Some(Value::Text(format!("{a}{b}"))),
                    _ => None,
                },
            },
            (Ty::Pose(_), Ty::Pose(_)) => self.push(
                Diagnostic::error("E0201", format!("cannot {} two poses", if sub { "subtract" } else { "add" }), span, "two poses")
                    .with_hint("move a pose with an offset: `target + offset(z: 20 mm)`"),
            ),
            (a, b) => self.push(
                Diagnostic::error(
                    "E0201",
                    format!("cannot {} a {a} and a {b}", if sub { "subtract" } else { "add" }),
                    span,
                    "mismatched types",
                )
                .with_label(lspan, a.to_string())
                .with_label(rspan, b.to_string()),
            ),
        }
    }

    pub(super) fn multiply(&mut self, op: BinaryOp, l: Typed, r: Typed, lspan: Span, rspan: Span, span: Span) -> Typed {
        let div = op == BinaryOp::Div;
        let as_quantity = |t: &Typed| -> Option<(Dim, Option<Num>)> {
            match (&t.ty, &t.value) {
                (Ty::Count | Ty::Number, v) => Some((Dim::NONE, numeric(v))),
                (Ty::Quantity(d), v) => Some((*d, numeric(v))),
                _ => None,
            }
        };
        let (Some((ld, lv)), Some((rd, rv))) = (as_quantity(&l), as_quantity(&r)) else {
            let (bad, bad_span) = if as_quantity(&l).is_none() { (&l.ty, lspan) } else { (&r.ty, rspan) };
            return self.error(
                "E0201",
                format!("`{}` works on numbers and quantities, not on a {bad}", op.symbol()),
                bad_span,
                "not a number",
            );
        };
        let Some(dim) = (if div { ld.per(rd) } else { ld.times(rd) }) else {
            return self.push(
                Diagnostic::error(
                    "E0203",
                    format!("the unit of this {} has an exponent beyond ±127", if div { "quotient" } else { "product" }),
                    span,
                    "unit out of range",
                )
                .with_label(lspan, ld.name())
                .with_label(rspan, rd.name()),
            );
        };
        let value = match (lv, rv) {
            (Some(a), Some(b)) => {
                if div {
                    match a.checked_div(b) {
                        Some(v) => Some(v),
                        None => return self.error("E0205", "division by zero", rspan, "this is zero"),
                    }
                } else {
                    Some(a.times(b))
                }
            }
            _ => None,
        };
        if dim.is_none() {
            return match value {
                Some(v) => number(v),
                None => Typed::dynamic(if !div && l.ty == Ty::Count && r.ty == Ty::Count { Ty::Count } else { Ty::Number }),
            };
        }
        Typed { ty: Ty::Quantity(dim), value: value.map(|v| Value::Quantity(Quantity { value: v, dim })) }
    }

    // --- built-in functions ------------------------------------------------------------------
}
