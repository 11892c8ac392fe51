//! The typed tree: what the checker found, on the program's own structure.
//!
//! The checker's output is a [`Tree`]: each protocol it checked as a [`Protocol`] (the statements
//! of the syntax tree, each expression carrying its type and the value the checker folded, when
//! it is the same every time the expression is evaluated), each declaration of the lab block and
//! each model declaration as a [`Decl`] (the expressions of its fields, typed the same way), and
//! the names imports bring in. Every name, in an expression or not (`with r1`, `arm r1: ur5e`,
//! `use std::arms::{ur5e}`), carries what it resolved to: a [`Def`], the kind of declaration and
//! where its name is. The plan is a plain mapping over the protocols (`plan::Lowering`): no
//! expression is evaluated again and no script function is called again. Editors find the node
//! under the cursor in it ([`Tree::expr_at`] for its type, [`Tree::def_at`] for what a name
//! names), and the flat list of references is read off it ([`Tree::references`]).
//!
//! The checker evaluates an expression once per path and iteration it follows (a loop over a
//! known list once per element, a loop to its fixed point once per pass). [`Nodes`] merges
//! those evaluations: the types join, and a value is kept only when every evaluation gave it, so
//! a folded value holds for every run the checker followed. When the checker gave up (E0003) it
//! did not follow every run: [`Protocol::complete`] is false and the lowering folds nothing that
//! reads a local name.
//!
//! `build.rs` turns the record into the tree; `find.rs` finds nodes in it.

use crate::model::Frame;
use crate::types::{Kind, ModelKind, Ty, Typed, Value};
use labflow_grammar::ast::{self, BinaryOp, Ident, ItemDecl, Path, TypeExpr, UnaryOp};
use labflow_grammar::Span;
use std::collections::HashMap;

mod build;
mod find;

pub use build::{decls, protocol};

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

/// What a name names: the declaration it resolved to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Def {
    pub target: Target,
    /// The declaration's name (an imported module's: its file, at 0..0).
    pub span: Span,
}

/// The kinds of declaration a name can name.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Target {
    /// A parameter, a `let`, a loop variable or an item (`pick plate: ...`) of a protocol.
    Local,
    /// A declaration of the lab block.
    Entity(Kind),
    /// A model declaration, in this file or imported.
    Model(ModelKind),
    /// A script function.
    Script,
    /// A module, as an import names it.
    Module,
}

/// A name written outside an expression (`with r1`, `arm r1: ur5e`, `of microplate_96`, an
/// import) and the declaration it names. Only names that resolved have one: a name that names
/// nothing was reported.
#[derive(Clone, Debug, PartialEq)]
pub struct Use {
    pub ident: Ident,
    pub def: Def,
}

/// The checker's record of the expressions, frame paths and names it resolved, while it runs.
/// Expressions and frame paths are keyed by the syntax node's address, which is stable while
/// the checker borrows the tree; names by their span, which is one name's alone, so that a name
/// the checker resolves outside an expression (an arm, a frame written as a path) is found too.
/// It never leaves the checker: [`protocol`] and [`decls`] turn it into the typed tree before the
/// syntax tree is released.
#[derive(Default)]
pub struct Nodes {
    exprs: HashMap<usize, Found, Cheap>,
    frames: HashMap<usize, Option<Frame>, Cheap>,
    names: HashMap<Span, Def, Cheap>,
}

/// Hashing for node addresses and spans: distinct, and not chosen by anyone, so a multiply
/// spreads them well enough; SipHash's protection against chosen keys buys nothing here, and
/// every evaluation the checker makes is recorded.
#[derive(Clone, Copy, Default)]
struct Cheap;

impl std::hash::BuildHasher for Cheap {
    type Hasher = CheapHasher;
    fn build_hasher(&self) -> CheapHasher {
        CheapHasher(0)
    }
}

#[derive(Default)]
struct CheapHasher(u64);

const MIX: u64 = 0x9e37_79b9_7f4a_7c15;

impl std::hash::Hasher for CheapHasher {
    fn finish(&self) -> u64 {
        self.0
    }

    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0.rotate_left(5) ^ u64::from(b)).wrapping_mul(MIX);
        }
    }

    fn write_u32(&mut self, n: u32) {
        self.0 = (self.0.rotate_left(21) ^ u64::from(n)).wrapping_mul(MIX);
    }

    fn write_usize(&mut self, n: usize) {
        self.0 = (self.0 ^ n as u64).wrapping_mul(MIX).rotate_left(29);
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

    /// Records what the name at `span` names. Names resolve by where they are written, so every
    /// evaluation finds the same declaration; the first is kept.
    pub fn name(&mut self, span: Span, target: Target, def: Span) {
        self.names.entry(span).or_insert(Def { target, span: def });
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

/// The checker's output for the whole program.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Tree {
    /// Every protocol, in the order of `Symbols::protocols`.
    pub protocols: Vec<Protocol>,
    /// Every declaration of the lab block (`Symbols::entities`' order), then every model
    /// declaration (`Symbols::models`' order).
    pub decls: Vec<Decl>,
    /// The names imports bring in (`use std::arms::{ur5e}`: `ur5e`, naming the model) and the
    /// imports of a whole module (`use std::labware::*`, naming the module).
    pub imports: Vec<Use>,
}

/// A declaration of the lab block or a model declaration, as the checker found it.
#[derive(Clone, Debug, PartialEq)]
pub struct Decl {
    /// Its keyword (`arm`, `labware`, ...).
    pub kind: Ident,
    pub name: Ident,
    /// The module it is in (0: the root file).
    pub module: usize,
    /// Every expression of its fields, nested blocks and actions that the checker evaluated,
    /// in source order.
    pub exprs: Vec<Expr>,
    /// The names it writes outside those expressions: its model (`arm r1: ur5e`), what a count
    /// is of (`5 of microplate_96`), a nested block's frame, and the names that resolved in a
    /// value read as a frame rather than evaluated (`on: r1.tool`).
    pub names: Vec<Use>,
    pub span: Span,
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
    /// The names of its type's frame (`pose in s.inst`: `s`).
    pub names: Vec<Use>,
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
    /// The names the statement writes outside its expressions, in source order: its arm and
    /// camera, the items it picks, places and releases (with their labware), the station of an
    /// action, its type's frame (`let p: pose in r1.tool`).
    pub names: Vec<Use>,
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
    For { var: Ident, index: Option<Ident>, iter: Rhs, body: Body },
    ForRange { var: Ident, start: Expr, end: Expr, inclusive: bool, body: Body },
    If { branches: Vec<(Expr, Body)>, else_body: Option<Body> },
    Wait { duration: Expr },
    WaitFor { trigger: Expr },
    Log { args: Vec<Expr> },
    Assert { cond: Expr, message: Option<Expr> },
    Abort { message: Expr },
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
    /// A name and what it names (`None`: nothing, which the checker reported, or the checker
    /// gave up before it).
    Name {
        name: String,
        def: Option<Def>,
    },
    Member {
        base: Box<Expr>,
        name: Ident,
    },
    Index {
        base: Box<Expr>,
        index: Box<Expr>,
    },
    /// A call of a built-in or a script function, by name (a script function's name names its
    /// declaration; a built-in's names none).
    Call {
        function: Ident,
        def: Option<Def>,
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
            StmtKind::ForRange { start, end, body, .. } => {
                exprs.extend([start, end]);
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
            StmtKind::Abort { message } => exprs.push(message),
            StmtKind::Log { args } => exprs.extend(args.iter()),
            StmtKind::Assert { cond, message } => exprs.extend([Some(cond), message.as_ref()].into_iter().flatten()),
            StmtKind::Scan(scan) => exprs.push(&scan.zone),
            StmtKind::Measure(m) => exprs.extend([Some(&m.source), Some(&m.frames), m.reject.as_ref()].into_iter().flatten()),
        }
        exprs.extend(self.retry.iter());
        bodies.extend(self.recover.iter());
        (exprs, bodies)
    }
}

/// A frame path (`in s.inst`), the frame it names when the same one every time, and what its
/// first name names (`s`).
#[derive(Clone, Debug, PartialEq)]
pub struct FrameRef {
    pub path: Path,
    pub frame: Option<Frame>,
    pub def: Option<Def>,
}
