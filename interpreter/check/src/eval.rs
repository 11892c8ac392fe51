//! Typing and constant evaluation of expressions, shared by the lab block and protocols.
//!
//! Every expression gets a [`Typed`]: its type, and its value when the checker can compute it.
//! Problems become diagnostics and the expression becomes [`Ty::Unknown`], which is accepted
//! everywhere so that one mistake is reported once.

use crate::model::{FiducialMarker, Frame, Lab};
use crate::script::compile::{Scripts, Signature};
use crate::types::{Kind, ModelKind, PoseValue, Ty, Typed, Value};
use crate::units::{find_unit, parse_number, Dim, LiteralError, Num, Quantity, Ratio, UNITS};
use labflow_grammar::ast::{Arg, BinaryOp, Expr, ExprKind, Path, UnaryOp};
use labflow_grammar::{did_you_mean, Diagnostic, Span};

/// How plain names resolve where an expression is written.
pub trait Names {
    /// The meaning of `name`, or `None` if it means nothing here. Implementations record the
    /// reference for editors.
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
    /// Where to record the type of every expression evaluated (for editors' hover).
    pub types: Option<&'a mut Vec<(Span, Ty)>>,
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
        if let Some(types) = self.types.as_deref_mut() {
            types.push((expr.span, typed.ty.clone()));
        }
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

    /// Resolves `world`, `r1.base`, `pipetting.inst`, `wrist`, or inside a station `inst`.
    pub fn frame(&mut self, path: &Path) -> Option<Frame> {
        let first = path.segments.first()?;
        let rest = &path.segments[1..];
        if first.name == "world" && rest.is_empty() {
            return Some(Frame::World);
        }
        if rest.is_empty() {
            if let Some(station) = self.names.station() {
                match first.name.as_str() {
                    "inst" => return Some(Frame::Inst(station)),
                    "marker" => return Some(Frame::Marker(station)),
                    _ => {}
                }
            }
        }
        let typed = self.names.lookup(&first.name, first.span);
        let Some(typed) = typed else {
            let mut candidates = self.names.candidates();
            candidates.push("world".to_string());
            let mut d = Diagnostic::error("E0304", format!("unknown frame `{}`", path.display()), path.span, "no such frame");
            if let Some(near) = did_you_mean(&first.name, candidates.iter().map(String::as_str)) {
                d = d.with_hint(format!("did you mean `{near}`?"));
            } else {
                d = d.with_hint("frames are `world`, `ARM.base`, `ARM.tool`, a camera's name, `STATION.inst` and `STATION.marker`");
            }
            self.diagnostics.push(d);
            return None;
        };
        let entity = match (&typed.ty, &typed.value) {
            (Ty::Unknown, _) => return None,
            (_, Some(Value::Entity(kind, name))) => (*kind, name.clone()),
            // A station variable whose value is not known here (a loop the checker did not unroll).
            (Ty::Entity(_), None) => return None,
            _ => {
                self.diagnostics.push(Diagnostic::error(
                    "E0304",
                    format!("`{}` is a {}, not a frame", first.name, typed.ty),
                    first.span,
                    "not a frame",
                ));
                return None;
            }
        };
        let member = rest.first().map(|s| s.name.as_str());
        let frame = match (entity.0, member, rest.len()) {
            (Kind::Arm, Some("base"), 1) => Some(Frame::ArmBase(entity.1.clone())),
            (Kind::Arm, Some("tool"), 1) => Some(Frame::ArmTool(entity.1.clone())),
            (Kind::Station, Some("inst"), 1) => Some(Frame::Inst(entity.1.clone())),
            (Kind::Station, Some("marker"), 1) => Some(Frame::Marker(entity.1.clone())),
            (Kind::Camera, None, 0) => Some(Frame::Camera(entity.1.clone())),
            _ => None,
        };
        if frame.is_none() {
            let options = match entity.0 {
                Kind::Arm => format!("`{0}.base` or `{0}.tool`", entity.1),
                Kind::Station => format!("`{0}.inst` or `{0}.marker`", entity.1),
                Kind::Camera => format!("`{}`", entity.1),
                _ => "`world`, `ARM.base`, `ARM.tool`, a camera, `STATION.inst` or `STATION.marker`".to_string(),
            };
            self.diagnostics.push(
                Diagnostic::error("E0304", format!("`{}` is not a frame", path.display()), path.span, "not a frame")
                    .with_hint(format!("write {options}")),
            );
        }
        frame
    }

    fn in_frame(&mut self, value: Typed, frame: Option<Frame>, value_span: Span, frame_span: Span) -> Typed {
        let Some(frame) = frame else {
            return Typed::unknown();
        };
        match value.ty {
            Ty::Unknown => Typed::unknown(),
            Ty::Pose(None) => {
                let v = match value.value {
                    Some(Value::Pose(mut p)) => {
                        p.frame = Some(frame.clone());
                        Some(Value::Pose(p))
                    }
                    _ => None,
                };
                Typed { ty: Ty::Pose(Some(frame)), value: v }
            }
            Ty::Point(None) => {
                let v = match value.value {
                    Some(Value::Point(p, _)) => Some(Value::Point(p, Some(frame.clone()))),
                    _ => None,
                };
                Typed { ty: Ty::Point(Some(frame)), value: v }
            }
            Ty::Pose(Some(old)) | Ty::Point(Some(old)) => self.push(
                Diagnostic::error("E0201", format!("this already is in frame `{old}`"), frame_span, "a second frame")
                    .with_label(value_span, format!("in `{old}`")),
            ),
            other => self.push(
                Diagnostic::error(
                    "E0201",
                    format!("only poses and points have a frame; this is a {other}"),
                    value_span,
                    format!("a {other}"),
                )
                .with_label(frame_span, "frame given here"),
            ),
        }
    }

    pub fn member(&mut self, base: Typed, name: &str, name_span: Span, base_span: Span) -> Typed {
        let entity_name = match &base.value {
            Some(Value::Entity(_, n)) => Some(n.clone()),
            _ => None,
        };
        let result = match (&base.ty, name) {
            (Ty::Unknown, _) => return Typed::unknown(),
            (Ty::Entity(Kind::Station), "handover") => match &entity_name {
                Some(s) => match self.lab.station(s) {
                    Some(station) => match &station.handover {
                        Some(pose) => {
                            Some(Typed::constant(Ty::Pose(Some(Frame::Inst(s.clone()))), Value::Pose(PoseValue::from_model(pose))))
                        }
                        None => {
                            return self.push(
                                Diagnostic::error("E0110", format!("station `{s}` has no handover pose"), name_span, "not declared")
                                    .with_hint(format!("add `handover: pose(...) in inst` to station `{s}`")),
                            )
                        }
                    },
                    None => Some(Typed::unknown()),
                },
                None => Some(Typed::unknown()),
            },
            (Ty::Entity(Kind::Station), "inst") => entity_name.clone().map(|s| frame_value(Frame::Inst(s))),
            (Ty::Entity(Kind::Station), "marker") => entity_name.clone().map(|s| frame_value(Frame::Marker(s))),
            (Ty::Entity(Kind::Station), "at") => match entity_name.as_deref().and_then(|s| self.lab.station(s)) {
                Some(st) => match &st.at {
                    Some(p) => Some(Typed::constant(Ty::Pose(Some(p.frame.clone())), Value::Pose(PoseValue::from_model(p)))),
                    None => {
                        return self.error("E0110", format!("station `{}` has no nominal pose `at`", st.name), name_span, "not declared")
                    }
                },
                None => Some(Typed::unknown()),
            },
            (Ty::Entity(Kind::Station), action) => {
                if let Some(station) = entity_name.as_deref().and_then(|s| self.lab.station(s)) {
                    if station.action(action).is_some() {
                        return self.push(
                            Diagnostic::error(
                                "E0201",
                                format!("`{}.{action}` is an action, not a value", station.name),
                                name_span,
                                "an action",
                            )
                            .with_hint("write the action as a statement of its own"),
                        );
                    }
                }
                None
            }
            (Ty::Entity(Kind::Arm), "base") => entity_name.clone().map(|a| frame_value(Frame::ArmBase(a))),
            (Ty::Entity(Kind::Arm), "tool") => entity_name.clone().map(|a| frame_value(Frame::ArmTool(a))),
            (Ty::Entity(Kind::Arm), field @ ("home" | "mount")) => match entity_name.as_deref().and_then(|a| self.lab.arm(a)) {
                Some(arm) => {
                    let pose = if field == "home" { &arm.home } else { &arm.mount };
                    match pose {
                        Some(p) => Some(Typed::constant(Ty::Pose(Some(p.frame.clone())), Value::Pose(PoseValue::from_model(p)))),
                        None => return self.error("E0110", format!("arm `{}` has no `{field}` pose", arm.name), name_span, "not declared"),
                    }
                }
                None => Some(Typed::unknown()),
            },
            (Ty::Entity(Kind::Storage), "at") => match entity_name.as_deref().and_then(|s| self.lab.storage(s)) {
                Some(st) => Some(Typed::constant(Ty::Pose(Some(st.at.frame.clone())), Value::Pose(PoseValue::from_model(&st.at)))),
                None => Some(Typed::unknown()),
            },
            (Ty::Entity(Kind::Zone), "empty") => Some(Typed::dynamic(Ty::Bool)),
            (Ty::Entity(Kind::Zone), "observe") => match entity_name.as_deref().and_then(|z| self.lab.zone(z)) {
                Some(zone) => {
                    Some(Typed::constant(Ty::Pose(Some(zone.observe.frame.clone())), Value::Pose(PoseValue::from_model(&zone.observe))))
                }
                None => Some(Typed::unknown()),
            },
            // The scanner's pose comes out in the frame its markers are declared in.
            (Ty::Entity(Kind::Scanner), "pose") => {
                let frame = entity_name
                    .as_deref()
                    .and_then(|s| self.lab.scanner(s))
                    .and_then(|s| self.lab.marker_set(&s.markers))
                    .and_then(|m| m.markers.first().map(|(_, p)| p.frame.clone()))
                    .unwrap_or(Frame::World);
                Some(Typed::dynamic(Ty::LivePose(frame)))
            }
            (Ty::Entity(Kind::Scanner), "button") => Some(Typed::dynamic(Ty::Trigger)),
            (Ty::Detection(_), "label") => Some(Typed::dynamic(Ty::Text)),
            (Ty::Detection(frame), "pose") => Some(Typed::dynamic(Ty::Pose(Some(frame.clone())))),
            (Ty::List(_), "count") => Some(match &base.value {
                Some(Value::List(items)) => number(Num::Exact(Ratio::integer(items.len() as i128))),
                _ => Typed::dynamic(Ty::Count),
            }),
            (Ty::List(_), "empty") => Some(match &base.value {
                Some(Value::List(items)) => Typed::constant(Ty::Bool, Value::Bool(items.is_empty())),
                _ => Typed::dynamic(Ty::Bool),
            }),
            (Ty::Map(_), "count") => Some(Typed::dynamic(Ty::Count)),
            (Ty::Map(_), "empty") => Some(Typed::dynamic(Ty::Bool)),
            _ => None,
        };
        if let Some(typed) = result {
            return typed;
        }
        let mut candidates: Vec<String> = members_of(&base.ty).iter().map(|s| s.to_string()).collect();
        if let Some(station) = entity_name.as_deref().and_then(|s| self.lab.station(s)) {
            candidates.extend(station.actions.iter().map(|a| a.name.clone()));
        }
        let what = match &entity_name {
            Some(n) => format!("`{n}` ({})", base.ty),
            None => format!("a {}", base.ty),
        };
        let mut d = Diagnostic::error("E0110", format!("{what} has no member `{name}`"), name_span, "no such member")
            .with_label(base_span, format!("this is {what}"));
        if let Some(near) = did_you_mean(name, candidates.iter().map(String::as_str)) {
            d = d.with_hint(format!("did you mean `{near}`?"));
        } else if !candidates.is_empty() {
            d = d.with_hint(format!("it has {}", candidates.iter().map(|c| format!("`{c}`")).collect::<Vec<_>>().join(", ")));
        }
        self.push(d)
    }

    fn index(&mut self, base: Typed, index: Typed, index_span: Span, span: Span) -> Typed {
        match &base.ty {
            Ty::Unknown => Typed::unknown(),
            Ty::Entity(Kind::Bins) => {
                if !index.ty.fits(&Ty::Text) {
                    return self.error(
                        "E0201",
                        format!("bins are indexed by a text label, not a {}", index.ty),
                        index_span,
                        "expected text",
                    );
                }
                let Some(Value::Entity(_, bins_name)) = &base.value else { return Typed::unknown() };
                let Some(bins) = self.lab.bins(bins_name) else { return Typed::unknown() };
                let frame = bins.entries.first().map(|(_, p)| p.frame.clone());
                match &index.value {
                    Some(Value::Text(label)) => match bins.entries.iter().find(|(l, _)| l == label) {
                        Some((_, pose)) => Typed::constant(Ty::Pose(Some(pose.frame.clone())), Value::Pose(PoseValue::from_model(pose))),
                        None => {
                            let mut d = Diagnostic::error(
                                "E0110",
                                format!("bins `{bins_name}` have no bin \"{label}\""),
                                index_span,
                                "no such bin",
                            );
                            if let Some(near) = did_you_mean(label, bins.entries.iter().map(|(l, _)| l.as_str())) {
                                d = d.with_hint(format!("did you mean \"{near}\"?"));
                            }
                            self.push(d)
                        }
                    },
                    _ => Typed::dynamic(Ty::Pose(frame)),
                }
            }
            Ty::List(item) => {
                if !index.ty.fits(&Ty::Count) {
                    return self.error(
                        "E0201",
                        format!("a list is indexed by a count, not a {}", index.ty),
                        index_span,
                        "expected a count",
                    );
                }
                match (&base.value, &index.value) {
                    (Some(Value::List(items)), Some(Value::Num(n))) => match n.as_count().and_then(|i| items.get(i as usize)) {
                        Some(v) => Typed::constant((**item).clone(), v.clone()),
                        None => self.error(
                            "E0205",
                            format!("index {n} is past the end of a list of {}", items.len()),
                            index_span,
                            "out of range",
                        ),
                    },
                    _ => Typed::dynamic((**item).clone()),
                }
            }
            Ty::Map(item) => {
                if !index.ty.fits(&Ty::Text) {
                    return self.error("E0201", format!("a map is indexed by a text key, not a {}", index.ty), index_span, "expected text");
                }
                Typed::dynamic((**item).clone())
            }
            other => self.error("E0201", format!("a {other} cannot be indexed"), span, "not indexable"),
        }
    }

    fn list(&mut self, items: &[Expr], span: Span) -> Typed {
        let mut item_ty: Option<Ty> = None;
        let mut values = Some(Vec::with_capacity(items.len()));
        for item in items {
            let typed = self.expr(item);
            match &item_ty {
                None => item_ty = Some(typed.ty.clone()),
                Some(t) if typed.ty.fits(t) => {}
                Some(t) if t.fits(&typed.ty) => item_ty = Some(typed.ty.clone()),
                Some(t) => {
                    self.diagnostics.push(
                        Diagnostic::error(
                            "E0201",
                            format!("a list holds one type; this is a {} among {t}s", typed.ty),
                            item.span,
                            format!("a {}", typed.ty),
                        )
                        .with_label(span, "in this list"),
                    );
                    values = None;
                    continue;
                }
            }
            match (typed.value, values.as_mut()) {
                (Some(v), Some(vs)) => vs.push(v),
                _ => values = None,
            }
        }
        let ty = Ty::List(Box::new(item_ty.unwrap_or(Ty::Unknown)));
        Typed { ty, value: values.map(Value::List) }
    }

    fn tuple(&mut self, items: &[Expr], unit: Option<(&str, Span)>, span: Span) -> Typed {
        let typed: Vec<Typed> = items.iter().map(|e| self.expr(e)).collect();
        let Some((unit_name, unit_span)) = unit else {
            let ty = Ty::Tuple(typed.iter().map(|t| t.ty.clone()).collect());
            let value = typed.iter().map(|t| t.value.clone()).collect::<Option<Vec<_>>>().map(Value::Tuple);
            return Typed { ty, value };
        };
        let Some(unit_def) = find_unit(unit_name) else {
            return self.quantity("0", unit_name, span, unit_span);
        };
        let _ = span;
        // `(10, 20, 0) mm`: every component is a plain number in that unit.
        let mut quantities = Vec::with_capacity(typed.len());
        for (t, e) in typed.iter().zip(items) {
            match (&t.ty, &t.value) {
                (Ty::Unknown, _) => return Typed::unknown(),
                (Ty::Count | Ty::Number, Some(Value::Num(n))) => {
                    quantities.push(Quantity { value: unit_def.apply(*n), dim: unit_def.dim });
                }
                (Ty::Count | Ty::Number, None) => {
                    return self.error("E0201", "the components of a point must be numbers known at check time", e.span, "not a constant")
                }
                (other, _) => {
                    return self.push(
                        Diagnostic::error(
                            "E0201",
                            format!("the unit after `(...)` applies to plain numbers; this is a {other}"),
                            e.span,
                            format!("a {other}"),
                        )
                        .with_label(unit_span, "unit for every component"),
                    )
                }
            }
        }
        if unit_def.dim == Dim::LENGTH && quantities.len() == 3 {
            let p = [quantities[0].canonical(), quantities[1].canonical(), quantities[2].canonical()];
            return Typed::constant(Ty::Point(None), Value::Point(p, None));
        }
        let ty = Ty::Tuple(quantities.iter().map(|q| Ty::Quantity(q.dim)).collect());
        Typed::constant(ty, Value::Tuple(quantities.into_iter().map(Value::Quantity).collect()))
    }

    fn unary(&mut self, op: UnaryOp, operand: Typed, span: Span) -> Typed {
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

    fn binary(&mut self, op: BinaryOp, l: Typed, r: Typed, lspan: Span, rspan: Span, span: Span) -> Typed {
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

    fn compare(&mut self, op: BinaryOp, l: Typed, r: Typed, lspan: Span, rspan: Span, span: Span) -> Typed {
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

    fn add(&mut self, op: BinaryOp, l: Typed, r: Typed, lspan: Span, rspan: Span, span: Span) -> Typed {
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

    fn multiply(&mut self, op: BinaryOp, l: Typed, r: Typed, lspan: Span, rspan: Span, span: Span) -> Typed {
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

    fn call(&mut self, callee: &Expr, args: &[Arg], span: Span) -> Typed {
        let ExprKind::Name(function) = &callee.kind else {
            return self.error("E0201", "only named functions can be called", callee.span, "not a function");
        };
        match function.as_str() {
            "pose" | "offset" => {
                let specs = [
                    ("x", Dim::LENGTH),
                    ("y", Dim::LENGTH),
                    ("z", Dim::LENGTH),
                    ("roll", Dim::ANGLE),
                    ("pitch", Dim::ANGLE),
                    ("yaw", Dim::ANGLE),
                ];
                let mut out = [0.0f64; 6];
                let mut known = true;
                let mut seen = [false; 6];
                for arg in args {
                    let typed = self.expr(&arg.value);
                    let Some(name) = &arg.name else {
                        self.diagnostics.push(
                            Diagnostic::error("E0109", format!("`{function}` takes named arguments"), arg.value.span, "name this argument")
                                .with_hint(format!("write e.g. `{function}(x: 10 mm, yaw: 90 deg)`")),
                        );
                        known = false;
                        continue;
                    };
                    let Some(slot) = specs.iter().position(|(n, _)| *n == name.name) else {
                        let mut d = Diagnostic::error(
                            "E0109",
                            format!("`{function}` has no argument `{}`", name.name),
                            name.span,
                            "unknown argument",
                        )
                        .with_hint("its arguments are x, y, z (lengths) and roll, pitch, yaw (angles)");
                        if let Some(near) = did_you_mean(&name.name, specs.iter().map(|(n, _)| *n)) {
                            d = d.with_hint(format!("did you mean `{near}`?"));
                        }
                        self.diagnostics.push(d);
                        known = false;
                        continue;
                    };
                    if seen[slot] {
                        self.diagnostics.push(Diagnostic::error(
                            "E0109",
                            format!("`{}` is given twice", name.name),
                            name.span,
                            "given again",
                        ));
                        continue;
                    }
                    seen[slot] = true;
                    let dim = specs[slot].1;
                    match self.require_quantity(&typed, dim, arg.value.span, &format!("`{}`", name.name)) {
                        Some(Some(v)) => out[slot] = v,
                        Some(None) => known = false,
                        None => known = false,
                    }
                }
                if function == "pose" {
                    let value =
                        known.then(|| Value::Pose(PoseValue { xyz: [out[0], out[1], out[2]], rpy: [out[3], out[4], out[5]], frame: None }));
                    Typed { ty: Ty::Pose(None), value }
                } else {
                    Typed { ty: Ty::Offset, value: known.then_some(Value::Offset(out)) }
                }
            }
            "aruco" | "apriltag" => self.marker(function, args, span),
            "iqr" => {
                if args.len() != 1 || args[0].name.as_ref().is_some_and(|n| n.name != "k") {
                    return self.error("E0109", "`iqr` takes one factor, e.g. `iqr(1.5)`", span, "expected one number");
                }
                let typed = self.expr(&args[0].value);
                match (&typed.ty, numeric(&typed.value)) {
                    (Ty::Unknown, _) => Typed::unknown(),
                    (Ty::Count | Ty::Number, Some(k)) if k.to_f64() > 0.0 => Typed::constant(Ty::Filter, Value::Filter(k.to_f64())),
                    (Ty::Count | Ty::Number, Some(_)) => {
                        self.error("E0205", "the IQR factor must be positive", args[0].value.span, "not positive")
                    }
                    (Ty::Count | Ty::Number, None) => Typed::dynamic(Ty::Filter),
                    (other, _) => self.error(
                        "E0201",
                        format!("the IQR factor is a plain number, not a {other}"),
                        args[0].value.span,
                        "expected a number",
                    ),
                }
            }
            other => {
                let scripts = self.names.scripts();
                if let Some(scripts) = &scripts {
                    if let Some(signature) = scripts.signatures.get(other) {
                        self.names.reference(callee.span, signature.span);
                        return self.script_call(other, signature, scripts, args, span);
                    }
                }
                let mut d = Diagnostic::error("E0101", format!("unknown function `{other}`"), callee.span, "not a function");
                let mut functions: Vec<String> = crate::symbols::BUILTIN_FUNCTIONS.iter().map(|f| f.to_string()).collect();
                if let Some(scripts) = &scripts {
                    let mut names: Vec<String> = scripts.signatures.keys().cloned().collect();
                    names.sort();
                    functions.extend(names);
                }
                if let Some(near) = did_you_mean(other, functions.iter().map(String::as_str)) {
                    d = d.with_hint(format!("did you mean `{near}`?"));
                } else {
                    let (init, last) = functions.split_at(functions.len() - 1);
                    d = d.with_hint(format!("the functions are {} and {}", init.join(", "), last.join("")));
                }
                self.push(d)
            }
        }
    }

    /// A call of a script function: typed from its signature, and run now if its arguments are
    /// known and it does not use `random()`.
    fn script_call(&mut self, name: &str, signature: &Signature, scripts: &Scripts, args: &[Arg], span: Span) -> Typed {
        let ret = signature.ret.clone();
        let mut values = Vec::new();
        let mut known = true;
        let mut ok = true;
        for (i, arg) in args.iter().enumerate() {
            let typed = self.expr(&arg.value);
            if let Some(arg_name) = &arg.name {
                self.diagnostics.push(
                    Diagnostic::error("E0109", "script functions take their arguments in order, without names", arg_name.span, "named")
                        .with_hint(format!("write `{}`", signature.display(name).trim_start_matches("script fn "))),
                );
                ok = false;
                continue;
            }
            let Some((param, expected)) = signature.params.get(i) else { continue };
            if !typed.ty.fits(expected) {
                let what = format!("argument `{param}` of `{name}`");
                let d = match (&typed.ty, expected) {
                    (Ty::Count | Ty::Number, Ty::Quantity(d)) => {
                        Diagnostic::error("E0208", format!("{what} is a {} and needs a unit", d.name()), arg.value.span, "no unit")
                            .with_hint(format!("write e.g. `{}`", example_unit(*d)))
                    }
                    (Ty::Quantity(found), Ty::Quantity(want)) => Diagnostic::error(
                        "E0202",
                        format!("{what} must be a {}, not a {}", want.name(), found.name()),
                        arg.value.span,
                        format!("a {}", found.name()),
                    ),
                    (found, want) => {
                        Diagnostic::error("E0201", format!("{what} must be a {want}, not a {found}"), arg.value.span, format!("a {found}"))
                    }
                };
                self.diagnostics.push(d);
                ok = false;
                continue;
            }
            match typed.value.as_ref().and_then(crate::plan::PlanValue::from_value) {
                Some(value) => values.push(crate::value::from_plan(&value)),
                None => known = false,
            }
        }
        if args.len() != signature.params.len() {
            let n = signature.params.len();
            self.diagnostics.push(
                Diagnostic::error(
                    "E0109",
                    format!("`{name}` takes {n} argument{}, not {}", if n == 1 { "" } else { "s" }, args.len()),
                    span,
                    "wrong number of arguments",
                )
                .with_hint(signature.display(name)),
            );
            return Typed::dynamic(ret);
        }
        if !ok || !known {
            return Typed::dynamic(ret);
        }
        match scripts.run_constant(name, &values) {
            Some(Ok(result)) => match crate::script::constant(&result) {
                Some(value) => Typed::constant(ret, value),
                None => Typed::dynamic(ret),
            },
            Some(Err(message)) => {
                self.diagnostics.push(
                    Diagnostic::error("E0804", format!("this call fails when the checker runs it: {message}"), span, "fails")
                        .with_hint("its arguments are known before the run, so the checker ran it with the run's limits"),
                );
                Typed::unknown()
            }
            None => Typed::dynamic(ret),
        }
    }

    fn marker(&mut self, family: &str, args: &[Arg], span: Span) -> Typed {
        let mut id = None;
        let mut size = None;
        let mut dict = if family == "apriltag" { Some("36h11".to_string()) } else { None };
        let mut ok = true;
        for arg in args {
            let typed = self.expr(&arg.value);
            let name = arg.name.as_ref().map(|n| n.name.as_str());
            match name {
                Some("id") => match (&typed.ty, numeric(&typed.value).and_then(Num::as_count)) {
                    (Ty::Unknown, _) => ok = false,
                    (_, Some(n)) => id = u32::try_from(n).ok(),
                    _ => {
                        self.error("E0201", "a marker id is a whole number", arg.value.span, "expected a count");
                        ok = false;
                    }
                },
                Some("size") => match self.require_quantity(&typed, Dim::LENGTH, arg.value.span, "the marker size") {
                    Some(Some(v)) if v > 0.0 => {
                        size = match &typed.value {
                            Some(Value::Quantity(q)) => q.to::<labflow_cell::units::Millimetres>(),
                            _ => None,
                        }
                    }
                    Some(Some(_)) => {
                        self.error("E0205", "a marker size must be positive", arg.value.span, "not positive");
                        ok = false;
                    }
                    _ => ok = false,
                },
                Some("dict") => match &typed.value {
                    Some(Value::Text(t)) => dict = Some(t.clone()),
                    _ if typed.ty.is_unknown() => ok = false,
                    _ => {
                        self.error("E0201", "a marker dictionary is a text such as \"4x4_50\"", arg.value.span, "expected text");
                        ok = false;
                    }
                },
                Some(other) => {
                    self.diagnostics.push(
                        Diagnostic::error("E0109", format!("`{family}` has no argument `{other}`"), arg.value.span, "unknown argument")
                            .with_hint("its arguments are id, size and dict"),
                    );
                    ok = false;
                }
                None => {
                    self.diagnostics.push(Diagnostic::error(
                        "E0109",
                        format!("`{family}` takes named arguments: id, size, dict"),
                        arg.value.span,
                        "name this argument",
                    ));
                    ok = false;
                }
            }
        }
        if !ok {
            return Typed::unknown();
        }
        let (Some(id), Some(size), Some(dict)) = (id, size, dict) else {
            let missing: Vec<&str> =
                [("id", id.is_none()), ("size", size.is_none()), ("dict", false)].iter().filter(|(_, m)| *m).map(|(n, _)| *n).collect();
            let missing = if missing.is_empty() { vec!["dict"] } else { missing };
            return self.error("E0109", format!("`{family}(...)` needs {}", missing.join(" and ")), span, "incomplete marker");
        };
        if family == "aruco" && !crate::lab::ARUCO_DICTIONARIES.contains(&dict.as_str()) {
            let mut d = Diagnostic::error("E0205", format!("unknown ArUco dictionary \"{dict}\""), span, "no such dictionary");
            if let Some(near) = did_you_mean(&dict, crate::lab::ARUCO_DICTIONARIES.iter().copied()) {
                d = d.with_hint(format!("did you mean \"{near}\"?"));
            }
            return self.push(d);
        }
        Typed::constant(Ty::Marker, Value::Marker(FiducialMarker { family: family.to_string(), dict, id, size }))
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
pub fn apply_offset(pose: &PoseValue, offset: &[f64; 6], subtract: bool) -> PoseValue {
    let s = if subtract { -1.0 } else { 1.0 };
    let base = nalgebra::UnitQuaternion::from_euler_angles(pose.rpy[0].to_radians(), pose.rpy[1].to_radians(), pose.rpy[2].to_radians());
    let delta = nalgebra::UnitQuaternion::from_euler_angles(
        (s * offset[3]).to_radians(),
        (s * offset[4]).to_radians(),
        (s * offset[5]).to_radians(),
    );
    let (roll, pitch, yaw) = (base * delta).euler_angles();
    PoseValue {
        xyz: [pose.xyz[0] + s * offset[0], pose.xyz[1] + s * offset[1], pose.xyz[2] + s * offset[2]],
        rpy: [roll.to_degrees(), pitch.to_degrees(), yaw.to_degrees()],
        frame: pose.frame.clone(),
    }
}

/// Whether a model kind declared `name` (used by `ModelKind` lookups in names).
pub fn model_typed(kind: ModelKind, name: &str) -> Typed {
    Typed::constant(Ty::Model(kind), Value::Model(kind, name.to_string()))
}
