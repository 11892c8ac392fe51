//! The syntax tree of a `.lab` file.
//!
//! Every node carries the byte span it came from. The tree says nothing about meaning: numbers
//! keep their literal text, units are plain words and names are unresolved. The interpreter gives
//! them meaning.

use crate::span::Span;
use serde::Serialize;

/// A name as written, with where it was written.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct Ident {
    pub name: String,
    pub span: Span,
}

/// One parsed file.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Module {
    pub items: Vec<Item>,
    pub span: Span,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub enum Item {
    Use(Use),
    Lab(Lab),
    Protocol(Protocol),
    Decl(Decl),
    Script(ScriptFn),
}

/// `use std::labware::microplate_96`, `use std::arms::{ur5e, mg400}`, `use std::labware::*`
/// or `use "cells/common.lab"`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Use {
    pub target: UseTarget,
    /// For a Rhai file: the signatures of the functions taken from it (`use "f.rhai" { fn ... }`).
    pub functions: Vec<ScriptFn>,
    pub span: Span,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub enum UseTarget {
    /// A module path. With `UseTail::Single` the last segment names one item of the module the
    /// other segments name.
    Path { segments: Vec<Ident>, tail: UseTail },
    /// A file path relative to the importing file.
    File { path: String, span: Span },
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub enum UseTail {
    Single,
    All(Span),
    Group(Vec<Ident>),
}

/// `lab NAME { declarations }`: the cell.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Lab {
    pub name: Ident,
    pub decls: Vec<Decl>,
    pub doc: Option<String>,
    pub span: Span,
}

/// `KIND NAME [: MODEL] { entries }`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Decl {
    pub kind: Ident,
    pub name: Ident,
    pub model: Option<Ident>,
    pub body: Block,
    pub doc: Option<String>,
    pub span: Span,
}

/// `{ entries }` of a declaration or of a nested value such as `probe { tip: 10 mm }`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Block {
    pub entries: Vec<Entry>,
    pub span: Span,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub enum Entry {
    Field(Field),
    Action(Action),
    Sub(SubBlock),
}

/// `key: value[, value...]`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Field {
    pub key: Key,
    pub values: Vec<Value>,
    pub doc: Option<String>,
    pub span: Span,
}

#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct Key {
    pub kind: KeyKind,
    pub span: Span,
}

#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub enum KeyKind {
    Name(String),
    Text(String),
    Number(String),
}

impl Key {
    /// The key as it is written in source.
    pub fn display_source(&self) -> String {
        match &self.kind {
            KeyKind::Name(name) => name.clone(),
            KeyKind::Text(text) => crate::format::quote(text),
            KeyKind::Number(number) => number.clone(),
        }
    }

    /// The key as the user would say it in a message.
    pub fn display(&self) -> String {
        match &self.kind {
            KeyKind::Name(name) => name.clone(),
            KeyKind::Text(text) => format!("\"{text}\""),
            KeyKind::Number(number) => number.clone(),
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub enum Value {
    /// An expression, optionally followed by `of KIND` (`5 of microplate_96`).
    Expr { expr: Expr, of: Option<Ident>, span: Span },
    /// `KIND { entries }`, e.g. `probe { tip: 10 mm, stem: 30 mm }`.
    Struct { kind: Ident, body: Block, span: Span },
}

impl Value {
    pub fn span(&self) -> Span {
        match self {
            Value::Expr { span, .. } | Value::Struct { span, .. } => *span,
        }
    }
}

/// `action NAME takes DURATION [as ROLE]`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Action {
    pub name: Ident,
    pub duration: Expr,
    pub role: Option<Ident>,
    pub doc: Option<String>,
    pub span: Span,
}

/// `NAME [in FRAME] { entries }`, e.g. `touch in marker { top: ... }`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SubBlock {
    pub name: Ident,
    pub frame: Option<Path>,
    pub body: Block,
    pub span: Span,
}

/// A dotted path such as `pipetting.inst` or `r1.base`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct Path {
    pub segments: Vec<Ident>,
    pub span: Span,
}

impl Path {
    pub fn display(&self) -> String {
        let names: Vec<&str> = self.segments.iter().map(|s| s.name.as_str()).collect();
        names.join(".")
    }
}

/// `protocol NAME(params) { statements }`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Protocol {
    pub name: Ident,
    pub params: Vec<Param>,
    pub body: Body,
    pub doc: Option<String>,
    pub span: Span,
}

/// `NAME: TYPE [= DEFAULT]`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Param {
    pub name: Ident,
    pub ty: TypeExpr,
    pub default: Option<Expr>,
    pub span: Span,
}

/// `count`, `length`, `list<pose>`, `pose in r1.base`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct TypeExpr {
    pub name: Ident,
    pub args: Vec<TypeExpr>,
    /// `in FRAME`, for poses.
    pub frame: Option<Path>,
    pub span: Span,
}

/// `script fn NAME(params) -> TYPE { rhai }`, or, inside `use "file.rhai" { ... }`, the signature
/// `fn NAME(params) -> TYPE` of a function the file defines.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ScriptFn {
    pub name: Ident,
    pub params: Vec<ScriptParam>,
    pub ret: TypeExpr,
    /// The Rhai body; `None` for a signature of a function in a Rhai file.
    pub body: Option<ScriptBody>,
    pub doc: Option<String>,
    pub span: Span,
}

/// `NAME: TYPE` of a script function.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct ScriptParam {
    pub name: Ident,
    pub ty: TypeExpr,
    pub span: Span,
}

/// The Rhai text between a script function's braces, verbatim; `span` covers exactly that text.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct ScriptBody {
    pub text: String,
    pub span: Span,
}

/// `{ statements }`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Body {
    pub stmts: Vec<Stmt>,
    pub span: Span,
}

/// A statement with its optional failure handlers:
/// `STMT [on failure retry N] [recover { ... }]`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Stmt {
    pub kind: StmtKind,
    pub retry: Option<Expr>,
    pub recover: Option<Body>,
    pub span: Span,
    /// The span of the statement without its handlers.
    pub head_span: Span,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub enum StmtKind {
    Let {
        name: Ident,
        ty: Option<TypeExpr>,
        value: Rhs,
    },
    Goto {
        target: Expr,
    },
    Localize {
        station: Expr,
        strategy: Vec<Ident>,
        arm: Option<Ident>,
    },
    Pick {
        item: ItemDecl,
        from: Expr,
        arm: Ident,
    },
    Place {
        item: Ident,
        at: Expr,
        arm: Ident,
    },
    Grip {
        item: Option<ItemDecl>,
        arm: Ident,
    },
    Release {
        item: Option<Ident>,
        arm: Ident,
    },
    Move {
        arm: Ident,
        to: Expr,
        speed: Option<Expr>,
    },
    Repeat {
        count: Expr,
        body: Body,
    },
    RepeatUntil {
        cond: Expr,
        body: Body,
    },
    /// `for VAR in LIST`, or `for (INDEX, VAR) in enumerate(LIST)`: the index counts the
    /// elements from 0.
    For {
        var: Ident,
        index: Option<Ident>,
        iter: Rhs,
        body: Body,
    },
    /// `for VAR in START..END` (END excluded) or `for VAR in START..=END` (END included), over
    /// counts.
    ForRange {
        var: Ident,
        range: Range,
        body: Body,
    },
    If {
        branches: Vec<(Expr, Body)>,
        else_body: Option<Body>,
    },
    Wait {
        duration: Expr,
    },
    WaitFor {
        trigger: Expr,
    },
    Log {
        args: Vec<Expr>,
    },
    Assert {
        cond: Expr,
        message: Option<Expr>,
    },
    /// `abort MESSAGE`: the run stops here, on purpose; nothing after it runs and no `recover`
    /// catches it.
    Abort {
        message: Expr,
    },
    Scan(Scan),
    Measure(Measure),
    /// `station.action`, e.g. `pipetting.run`.
    Action {
        target: Path,
    },
}

/// The right-hand side of `let` and the list of `for`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub enum Rhs {
    Expr(Expr),
    Scan(Scan),
    Measure(Measure),
}

impl Rhs {
    pub fn span(&self) -> Span {
        match self {
            Rhs::Expr(e) => e.span,
            Rhs::Scan(s) => s.span,
            Rhs::Measure(m) => m.span,
        }
    }
}

/// `START..END` or `START..=END` in a `for`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Range {
    pub start: Expr,
    pub end: Expr,
    /// `..=`: the end is one of the values.
    pub inclusive: bool,
    pub span: Span,
}

/// `scan KIND on ZONE with CAMERA`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Scan {
    pub kind: Ident,
    pub zone: Expr,
    pub camera: Ident,
    pub span: Span,
}

/// `measure SOURCE over N frames [reject FILTER]`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Measure {
    pub source: Expr,
    pub frames: Expr,
    pub reject: Option<Expr>,
    pub span: Span,
}

/// `NAME [: LABWARE]` in `pick` and `grip`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct ItemDecl {
    pub name: Ident,
    pub labware: Option<Ident>,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Expr {
    pub kind: ExprKind,
    pub span: Span,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub enum ExprKind {
    /// A plain number, as written (`5`, `1.5`).
    Number(String),
    /// A number with a unit, as written (`12.5 mm`).
    Quantity {
        value: String,
        unit: Ident,
    },
    Text(String),
    Bool(bool),
    Name(String),
    Member {
        base: Box<Expr>,
        name: Ident,
    },
    Index {
        base: Box<Expr>,
        index: Box<Expr>,
    },
    Call {
        callee: Box<Expr>,
        args: Vec<Arg>,
    },
    List(Vec<Expr>),
    /// `(a, b, c)` with an optional unit: `(10, 20, 0) mm`. `(a)` without a unit is grouping
    /// and never reaches the tree as a tuple.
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
    /// `VALUE in FRAME`, e.g. `pose(x: 10 mm) in world`.
    InFrame {
        value: Box<Expr>,
        frame: Path,
    },
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Arg {
    pub name: Option<Ident>,
    pub value: Expr,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum UnaryOp {
    Neg,
    Not,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum BinaryOp {
    Add,
    Sub,
    Mul,
    Div,
    Eq,
    Ne,
    Lt,
    Le,
    Gt,
    Ge,
    And,
    Or,
}

impl BinaryOp {
    pub fn symbol(self) -> &'static str {
        match self {
            BinaryOp::Add => "+",
            BinaryOp::Sub => "-",
            BinaryOp::Mul => "*",
            BinaryOp::Div => "/",
            BinaryOp::Eq => "==",
            BinaryOp::Ne => "!=",
            BinaryOp::Lt => "<",
            BinaryOp::Le => "<=",
            BinaryOp::Gt => ">",
            BinaryOp::Ge => ">=",
            BinaryOp::And => "and",
            BinaryOp::Or => "or",
        }
    }

    pub fn is_comparison(self) -> bool {
        matches!(self, BinaryOp::Eq | BinaryOp::Ne | BinaryOp::Lt | BinaryOp::Le | BinaryOp::Gt | BinaryOp::Ge)
    }
}
