//! The typed tree: what the checker found, on the protocol's own structure.
//!
//! Each protocol the checker checks comes out as a [`Protocol`] of this module: the statements of
//! the syntax tree, each expression carrying its type, the value the checker folded (when it is
//! the same every time the expression is evaluated) and, for names, what the name resolved to.
//! The plan is a plain mapping over this tree (`plan::Lowering`): no expression is evaluated
//! again and no script function is called again. Editors find the node under the cursor in it
//! ([`Protocol::node_at`]).
//!
//! The checker evaluates an expression once per path and iteration it follows (a loop over a
//! known list once per element, a loop to its fixed point once per pass). [`Nodes`] merges
//! those evaluations: the types join, and a value is kept only when every evaluation gave it, so
//! a folded value holds for every run the checker followed. When the checker gave up (E0003) it
//! did not follow every run: [`Protocol::complete`] is false and the lowering folds nothing that
//! reads a local name.

use crate::model::Frame;
use crate::types::{Ty, Typed, Value};
use labflow_grammar::ast::{self, BinaryOp, Ident, ItemDecl, Path, TypeExpr, UnaryOp};
use labflow_grammar::{FileId, Span};
use std::collections::HashMap;

/// What evaluating one expression gave, merged over every time the checker evaluated it.
#[derive(Clone, Debug, PartialEq)]
pub struct Found {
    /// The join of every evaluation's type.
    pub ty: Ty,
    /// Every distinct type, in the order the checker met them (at most [`MAX_TYPES`]); empty
    /// while there was only one, `ty`.
    pub each: Vec<Ty>,
    /// The value, when every evaluation gave this one.
    pub value: Option<Value>,
}

/// How many distinct types of one expression are kept for editors.
pub const MAX_TYPES: usize = 8;

/// The checker's record of the expressions and frame paths it evaluated, while it runs: keyed by
/// the syntax node's address, which is stable while the checker borrows the tree. It never
/// leaves the checker: [`build`] turns it into the typed tree before the tree is released.
#[derive(Default)]
pub struct Nodes {
    exprs: HashMap<usize, Found, ByAddress>,
    frames: HashMap<usize, Option<Frame>, ByAddress>,
}

/// Hashing for node addresses: distinct, and not chosen by anyone, so a multiply spreads them
/// well enough; SipHash's protection against chosen keys buys nothing here, and every evaluation
/// the checker makes is recorded.
#[derive(Clone, Copy, Default)]
struct ByAddress;

impl std::hash::BuildHasher for ByAddress {
    type Hasher = AddressHasher;
    fn build_hasher(&self) -> AddressHasher {
        AddressHasher(0)
    }
}

#[derive(Default)]
struct AddressHasher(u64);

impl std::hash::Hasher for AddressHasher {
    fn finish(&self) -> u64 {
        self.0
    }

    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0.rotate_left(5) ^ u64::from(b)).wrapping_mul(0x51_7c_c1_b7_27_22_0a_95);
        }
    }

    fn write_usize(&mut self, n: usize) {
        self.0 = (n as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15).rotate_left(29);
    }
}

fn key<T>(node: &T) -> usize {
    node as *const T as usize
}

impl Nodes {
    /// Records one evaluation of `expr`.
    pub fn expr(&mut self, expr: &ast::Expr, typed: &Typed) {
        match self.exprs.get_mut(&key(expr)) {
            None => {
                self.exprs.insert(key(expr), Found { ty: typed.ty.clone(), each: Vec::new(), value: typed.value.clone() });
            }
            Some(found) => {
                if found.each.is_empty() && found.ty != typed.ty {
                    // A second type: from now on every distinct one is kept.
                    found.each.push(found.ty.clone());
                }
                if !found.each.is_empty() && found.each.len() < MAX_TYPES && !found.each.contains(&typed.ty) {
                    found.each.push(typed.ty.clone());
                }
                if found.ty != typed.ty {
                    found.ty = join(&found.ty, &typed.ty);
                }
                if found.value.is_some() && found.value != typed.value {
                    found.value = None;
                }
            }
        }
    }

    /// Records one resolution of a frame path (`None`: not known before the run).
    pub fn frame(&mut self, path: &Path, frame: Option<&Frame>) {
        match self.frames.get_mut(&key(path)) {
            None => {
                self.frames.insert(key(path), frame.cloned());
            }
            Some(found) => {
                if found.as_ref() != frame {
                    *found = None;
                }
            }
        }
    }
}

/// Two types of one expression from two evaluations: the type both are (a pose in one of two
/// frames is a pose; a count or a number is a number), else unknown. An evaluation that gave
/// nothing (unknown) adds nothing.
pub fn join(a: &Ty, b: &Ty) -> Ty {
    match (a, b) {
        _ if a == b => a.clone(),
        (Ty::Unknown, other) | (other, Ty::Unknown) => other.clone(),
        (Ty::Count, Ty::Number) | (Ty::Number, Ty::Count) => Ty::Number,
        (Ty::Pose(_), Ty::Pose(_)) => Ty::Pose(None),
        (Ty::Point(_), Ty::Point(_)) => Ty::Point(None),
        (Ty::List(x), Ty::List(y)) => Ty::List(Box::new(join(x, y))),
        (Ty::Map(x), Ty::Map(y)) => Ty::Map(Box::new(join(x, y))),
        (Ty::Tuple(xs), Ty::Tuple(ys)) if xs.len() == ys.len() => Ty::Tuple(xs.iter().zip(ys).map(|(x, y)| join(x, y)).collect()),
        _ => Ty::Unknown,
    }
}

/// A checked protocol.
#[derive(Clone, Debug, PartialEq)]
pub struct Protocol {
    pub name: Ident,
    pub params: Vec<Param>,
    pub body: Body,
    pub span: Span,
    /// The module the protocol is in (0: the root file).
    pub module: usize,
    /// Whether the checker followed every run of it (it did not give up with E0003).
    pub complete: bool,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Param {
    pub name: Ident,
    pub ty: TypeExpr,
    pub default: Option<Expr>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Body {
    pub stmts: Vec<Stmt>,
    pub span: Span,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Stmt {
    pub kind: StmtKind,
    pub retry: Option<Expr>,
    pub recover: Option<Body>,
    pub span: Span,
    pub head_span: Span,
}

/// The statements of `ast::StmtKind`, with typed expressions.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug, PartialEq)]
pub enum StmtKind {
    Let { name: Ident, ty: Option<TypeExpr>, value: Rhs },
    Goto { target: Expr },
    Localize { station: Expr, strategy: Vec<Ident>, arm: Option<Ident> },
    Pick { item: ItemDecl, from: Expr, arm: Ident },
    Place { item: Ident, at: Expr, arm: Ident },
    Grip { item: Option<ItemDecl>, arm: Ident },
    Release { item: Option<Ident>, arm: Ident },
    Move { arm: Ident, to: Expr, speed: Option<Expr> },
    Repeat { count: Expr, body: Body },
    RepeatUntil { cond: Expr, body: Body },
    For { var: Ident, iter: Rhs, body: Body },
    If { branches: Vec<(Expr, Body)>, else_body: Option<Body> },
    Wait { duration: Expr },
    WaitFor { trigger: Expr },
    Log { args: Vec<Expr> },
    Assert { cond: Expr, message: Option<Expr> },
    Scan(Scan),
    Measure(Measure),
    Action { target: Path },
}

// Built once per check and only read: the variants' sizes cost nothing worth boxing for.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug, PartialEq)]
pub enum Rhs {
    Expr(Expr),
    Scan(Scan),
    Measure(Measure),
}

#[derive(Clone, Debug, PartialEq)]
pub struct Scan {
    pub kind: Ident,
    pub zone: Expr,
    pub camera: Ident,
    pub span: Span,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Measure {
    pub source: Expr,
    pub frames: Expr,
    pub reject: Option<Expr>,
    pub span: Span,
}

/// An expression with what the checker found: its type, its folded value.
#[derive(Clone, Debug, PartialEq)]
pub struct Expr {
    pub kind: ExprKind,
    pub span: Span,
    /// The join of the types it had (see [`join`]).
    pub ty: Ty,
    /// Every distinct type it had, in the order the checker met them, when it had more than one
    /// (`s.handover` in a loop over stations: each station's frame); empty when `ty` is the
    /// only one. [`Expr::types`] gives them either way.
    pub each: Vec<Ty>,
    /// The value, when the checker knows it for every run it followed.
    pub value: Option<Value>,
}

#[derive(Clone, Debug, PartialEq)]
pub enum ExprKind {
    /// A number, quantity, text or truth value as written: its value is [`Expr::value`].
    Literal,
    Name(String),
    Member {
        base: Box<Expr>,
        name: Ident,
    },
    Index {
        base: Box<Expr>,
        index: Box<Expr>,
    },
    /// A call of a built-in or a script function, by name.
    Call {
        function: String,
        args: Vec<Arg>,
    },
    List(Vec<Expr>),
    Tuple {
        items: Vec<Expr>,
        unit: Option<Ident>,
    },
    Unary {
        op: UnaryOp,
        operand: Box<Expr>,
    },
    Binary {
        op: BinaryOp,
        lhs: Box<Expr>,
        rhs: Box<Expr>,
    },
    InFrame {
        value: Box<Expr>,
        frame: FrameRef,
    },
}

#[derive(Clone, Debug, PartialEq)]
pub struct Arg {
    pub name: Option<Ident>,
    pub value: Expr,
}

/// A frame path (`in s.inst`) and the frame it names, when the same one every time.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameRef {
    pub path: Path,
    pub frame: Option<Frame>,
}

/// The typed tree of a protocol the checker has just checked, from its record.
pub fn build(protocol: &ast::Protocol, module: usize, complete: bool, nodes: &Nodes) -> Protocol {
    let b = Builder { nodes };
    Protocol {
        name: protocol.name.clone(),
        params: protocol
            .params
            .iter()
            .map(|p| Param { name: p.name.clone(), ty: p.ty.clone(), default: p.default.as_ref().map(|d| b.expr(d)) })
            .collect(),
        body: b.body(&protocol.body),
        span: protocol.span,
        module,
        complete,
    }
}

struct Builder<'a> {
    nodes: &'a Nodes,
}

impl Builder<'_> {
    fn body(&self, body: &ast::Body) -> Body {
        Body { stmts: body.stmts.iter().map(|s| self.stmt(s)).collect(), span: body.span }
    }

    fn stmt(&self, stmt: &ast::Stmt) -> Stmt {
        use ast::StmtKind as S;
        let kind = match &stmt.kind {
            S::Let { name, ty, value } => StmtKind::Let { name: name.clone(), ty: ty.clone(), value: self.rhs(value) },
            S::Goto { target } => StmtKind::Goto { target: self.expr(target) },
            S::Localize { station, strategy, arm } => {
                StmtKind::Localize { station: self.expr(station), strategy: strategy.clone(), arm: arm.clone() }
            }
            S::Pick { item, from, arm } => StmtKind::Pick { item: item.clone(), from: self.expr(from), arm: arm.clone() },
            S::Place { item, at, arm } => StmtKind::Place { item: item.clone(), at: self.expr(at), arm: arm.clone() },
            S::Grip { item, arm } => StmtKind::Grip { item: item.clone(), arm: arm.clone() },
            S::Release { item, arm } => StmtKind::Release { item: item.clone(), arm: arm.clone() },
            S::Move { arm, to, speed } => {
                StmtKind::Move { arm: arm.clone(), to: self.expr(to), speed: speed.as_ref().map(|s| self.expr(s)) }
            }
            S::Repeat { count, body } => StmtKind::Repeat { count: self.expr(count), body: self.body(body) },
            S::RepeatUntil { cond, body } => StmtKind::RepeatUntil { cond: self.expr(cond), body: self.body(body) },
            S::For { var, iter, body } => StmtKind::For { var: var.clone(), iter: self.rhs(iter), body: self.body(body) },
            S::If { branches, else_body } => StmtKind::If {
                branches: branches.iter().map(|(c, b)| (self.expr(c), self.body(b))).collect(),
                else_body: else_body.as_ref().map(|b| self.body(b)),
            },
            S::Wait { duration } => StmtKind::Wait { duration: self.expr(duration) },
            S::WaitFor { trigger } => StmtKind::WaitFor { trigger: self.expr(trigger) },
            S::Log { args } => StmtKind::Log { args: args.iter().map(|a| self.expr(a)).collect() },
            S::Assert { cond, message } => StmtKind::Assert { cond: self.expr(cond), message: message.as_ref().map(|m| self.expr(m)) },
            S::Scan(scan) => StmtKind::Scan(self.scan(scan)),
            S::Measure(measure) => StmtKind::Measure(self.measure(measure)),
            S::Action { target } => StmtKind::Action { target: target.clone() },
        };
        Stmt {
            kind,
            retry: stmt.retry.as_ref().map(|r| self.expr(r)),
            recover: stmt.recover.as_ref().map(|r| self.body(r)),
            span: stmt.span,
            head_span: stmt.head_span,
        }
    }

    fn rhs(&self, rhs: &ast::Rhs) -> Rhs {
        match rhs {
            ast::Rhs::Expr(e) => Rhs::Expr(self.expr(e)),
            ast::Rhs::Scan(s) => Rhs::Scan(self.scan(s)),
            ast::Rhs::Measure(m) => Rhs::Measure(self.measure(m)),
        }
    }

    fn scan(&self, scan: &ast::Scan) -> Scan {
        Scan { kind: scan.kind.clone(), zone: self.expr(&scan.zone), camera: scan.camera.clone(), span: scan.span }
    }

    fn measure(&self, measure: &ast::Measure) -> Measure {
        Measure {
            source: self.expr(&measure.source),
            frames: self.expr(&measure.frames),
            reject: measure.reject.as_ref().map(|r| self.expr(r)),
            span: measure.span,
        }
    }

    fn expr(&self, expr: &ast::Expr) -> Expr {
        use ast::ExprKind as E;
        let boxed = |e: &ast::Expr| Box::new(self.expr(e));
        let kind = match &expr.kind {
            E::Number(_) | E::Quantity { .. } | E::Text(_) | E::Bool(_) => ExprKind::Literal,
            E::Name(name) => ExprKind::Name(name.clone()),
            E::Member { base, name } => ExprKind::Member { base: boxed(base), name: name.clone() },
            E::Index { base, index } => ExprKind::Index { base: boxed(base), index: boxed(index) },
            E::Call { callee, args } => ExprKind::Call {
                function: match &callee.kind {
                    E::Name(n) => n.clone(),
                    // The grammar only calls names; anything else is a checker error.
                    _ => String::new(),
                },
                args: args.iter().map(|a| Arg { name: a.name.clone(), value: self.expr(&a.value) }).collect(),
            },
            E::List(items) => ExprKind::List(items.iter().map(|i| self.expr(i)).collect()),
            E::Tuple { items, unit } => ExprKind::Tuple { items: items.iter().map(|i| self.expr(i)).collect(), unit: unit.clone() },
            E::Unary { op, operand } => ExprKind::Unary { op: *op, operand: boxed(operand) },
            E::Binary { op, lhs, rhs } => ExprKind::Binary { op: *op, lhs: boxed(lhs), rhs: boxed(rhs) },
            E::InFrame { value, frame } => ExprKind::InFrame {
                value: boxed(value),
                frame: FrameRef { path: frame.clone(), frame: self.nodes.frames.get(&key(frame)).cloned().flatten() },
            },
        };
        // An expression the checker never evaluated (it gave up first) has no type and no value.
        let found = self.nodes.exprs.get(&key(expr));
        Expr {
            kind,
            span: expr.span,
            ty: found.map(|f| f.ty.clone()).unwrap_or(Ty::Unknown),
            each: found.map(|f| f.each.clone()).unwrap_or_default(),
            value: found.and_then(|f| f.value.clone()),
        }
    }
}

/// Whether a span covers an offset of a file (its end included, as a cursor after a name is on
/// it).
fn at(span: Span, file: FileId, offset: usize) -> bool {
    span.file == file && span.contains(offset)
}

impl Expr {
    /// Every distinct type the expression had, in the order the checker met them.
    pub fn types(&self) -> Vec<&Ty> {
        if self.each.is_empty() {
            vec![&self.ty]
        } else {
            self.each.iter().collect()
        }
    }

    /// The innermost expression at a byte offset, within this one.
    pub fn node_at(&self, file: FileId, offset: usize) -> Option<&Expr> {
        if !at(self.span, file, offset) {
            return None;
        }
        let inner = match &self.kind {
            ExprKind::Literal | ExprKind::Name(_) => None,
            ExprKind::Member { base, .. } => base.node_at(file, offset),
            ExprKind::Index { base, index } => base.node_at(file, offset).or_else(|| index.node_at(file, offset)),
            ExprKind::Call { args, .. } => args.iter().find_map(|a| a.value.node_at(file, offset)),
            ExprKind::List(items) | ExprKind::Tuple { items, .. } => items.iter().find_map(|i| i.node_at(file, offset)),
            ExprKind::Unary { operand, .. } => operand.node_at(file, offset),
            ExprKind::Binary { lhs, rhs, .. } => lhs.node_at(file, offset).or_else(|| rhs.node_at(file, offset)),
            ExprKind::InFrame { value, .. } => value.node_at(file, offset),
        };
        inner.or(Some(self))
    }
}

impl Protocol {
    /// The innermost expression at a byte offset of the protocol's file, for editors.
    pub fn node_at(&self, file: FileId, offset: usize) -> Option<&Expr> {
        self.params
            .iter()
            .filter_map(|p| p.default.as_ref())
            .find_map(|d| d.node_at(file, offset))
            .or_else(|| self.body.node_at(file, offset))
    }

    /// Every expression of the protocol, outermost first, in source order within a statement.
    pub fn exprs(&self) -> Vec<&Expr> {
        let mut out = Vec::new();
        for param in &self.params {
            if let Some(default) = &param.default {
                default.collect(&mut out);
            }
        }
        self.body.collect(&mut out);
        out
    }
}

impl Body {
    fn node_at(&self, file: FileId, offset: usize) -> Option<&Expr> {
        if !at(self.span, file, offset) {
            return None;
        }
        self.stmts.iter().find_map(|s| s.node_at(file, offset))
    }

    fn collect<'a>(&'a self, out: &mut Vec<&'a Expr>) {
        for stmt in &self.stmts {
            stmt.collect(out);
        }
    }
}

fn rhs_exprs(rhs: &Rhs) -> Vec<&Expr> {
    match rhs {
        Rhs::Expr(e) => vec![e],
        Rhs::Scan(s) => vec![&s.zone],
        Rhs::Measure(m) => [Some(&m.source), Some(&m.frames), m.reject.as_ref()].into_iter().flatten().collect(),
    }
}

impl Stmt {
    /// The statement's own expressions, in source order, and its bodies.
    fn parts(&self) -> (Vec<&Expr>, Vec<&Body>) {
        let mut exprs: Vec<&Expr> = Vec::new();
        let mut bodies: Vec<&Body> = Vec::new();
        match &self.kind {
            StmtKind::Let { value, .. } => exprs.extend(rhs_exprs(value)),
            StmtKind::Goto { target } => exprs.push(target),
            StmtKind::Localize { station, .. } => exprs.push(station),
            StmtKind::Pick { from, .. } => exprs.push(from),
            StmtKind::Place { at, .. } => exprs.push(at),
            StmtKind::Grip { .. } | StmtKind::Release { .. } | StmtKind::Action { .. } => {}
            StmtKind::Move { to, speed, .. } => exprs.extend([Some(to), speed.as_ref()].into_iter().flatten()),
            StmtKind::Repeat { count, body } => {
                exprs.push(count);
                bodies.push(body);
            }
            StmtKind::RepeatUntil { cond, body } => {
                exprs.push(cond);
                bodies.push(body);
            }
            StmtKind::For { iter, body, .. } => {
                exprs.extend(rhs_exprs(iter));
                bodies.push(body);
            }
            StmtKind::If { branches, else_body } => {
                for (cond, body) in branches {
                    exprs.push(cond);
                    bodies.push(body);
                }
                bodies.extend(else_body.iter());
            }
            StmtKind::Wait { duration } => exprs.push(duration),
            StmtKind::WaitFor { trigger } => exprs.push(trigger),
            StmtKind::Log { args } => exprs.extend(args.iter()),
            StmtKind::Assert { cond, message } => exprs.extend([Some(cond), message.as_ref()].into_iter().flatten()),
            StmtKind::Scan(scan) => exprs.push(&scan.zone),
            StmtKind::Measure(m) => exprs.extend([Some(&m.source), Some(&m.frames), m.reject.as_ref()].into_iter().flatten()),
        }
        exprs.extend(self.retry.iter());
        bodies.extend(self.recover.iter());
        (exprs, bodies)
    }

    fn node_at(&self, file: FileId, offset: usize) -> Option<&Expr> {
        if !at(self.span, file, offset) {
            return None;
        }
        let (exprs, bodies) = self.parts();
        exprs.into_iter().find_map(|e| e.node_at(file, offset)).or_else(|| bodies.into_iter().find_map(|b| b.node_at(file, offset)))
    }

    fn collect<'a>(&'a self, out: &mut Vec<&'a Expr>) {
        let (exprs, bodies) = self.parts();
        for e in exprs {
            e.collect(out);
        }
        for b in bodies {
            b.collect(out);
        }
    }
}

impl Expr {
    fn collect<'a>(&'a self, out: &mut Vec<&'a Expr>) {
        out.push(self);
        match &self.kind {
            ExprKind::Literal | ExprKind::Name(_) => {}
            ExprKind::Member { base, .. } => base.collect(out),
            ExprKind::Index { base, index } => {
                base.collect(out);
                index.collect(out);
            }
            ExprKind::Call { args, .. } => args.iter().for_each(|a| a.value.collect(out)),
            ExprKind::List(items) | ExprKind::Tuple { items, .. } => items.iter().for_each(|i| i.collect(out)),
            ExprKind::Unary { operand, .. } => operand.collect(out),
            ExprKind::Binary { lhs, rhs, .. } => {
                lhs.collect(out);
                rhs.collect(out);
            }
            ExprKind::InFrame { value, .. } => value.collect(out),
        }
    }
}
