//! Lowering: the typed tree of a checked protocol ([`crate::typed`]) mapped to plan steps.
//!
//! A plain mapping: every expression the checker folded to one value for every run becomes a
//! constant, the rest keeps its structure over parameters, variables and lab entities; nothing
//! is evaluated here, and no script function is called. Each step gets its claims
//! ([`crate::claims`]), from what each variable may hold, followed through the scopes.

use crate::claims;
use crate::model;
use crate::plan::{Arg, Branch, Expr, FramePath, Handler, PlanValue, Resource, Rough, Step, StepKind};
use crate::source::SourceMap;
use crate::symbols::Symbols;
use crate::typed::{self, ExprKind, Rhs, StmtKind};
use crate::types::{Kind, Value};
use labflow_grammar::ast;
use labflow_grammar::Span;
use std::collections::{BTreeSet, HashMap};

#[derive(Clone, Copy, Debug, PartialEq)]
enum Local {
    Param,
    Var,
}

/// A name in scope, and what resolving its value may read (see [`claims::Origins`]).
#[derive(Clone, Debug)]
struct Binding {
    local: Local,
    origin: BTreeSet<Resource>,
}

pub struct Lowering<'a> {
    pub lab: &'a model::Lab,
    pub symbols: &'a Symbols,
    pub sources: &'a SourceMap,
    pub module: usize,
    locals: Vec<HashMap<String, Binding>>,
    /// Whether the checker followed every run (else nothing that reads a local is folded).
    complete: bool,
    /// What each parameter's value may read, from the values the plan gives them.
    params: HashMap<String, BTreeSet<Resource>>,
    next_id: u32,
}

impl claims::Origins for Lowering<'_> {
    fn origin(&self, name: &str) -> Option<&BTreeSet<Resource>> {
        self.locals.iter().rev().find_map(|s| s.get(name)).map(|b| &b.origin)
    }
}

impl<'a> Lowering<'a> {
    pub fn new(lab: &'a model::Lab, symbols: &'a Symbols, sources: &'a SourceMap, module: usize) -> Lowering<'a> {
        Lowering { lab, symbols, sources, module, locals: Vec::new(), complete: true, params: HashMap::new(), next_id: 0 }
    }

    /// The values the protocol's parameters take, so that a step using a parameter claims what
    /// its value reads (a pose parameter's frame).
    pub fn with_params(mut self, params: &[crate::plan::Param]) -> Lowering<'a> {
        for p in params {
            let mut origin = BTreeSet::new();
            claims::plan_value_reads(self.lab, &p.value, &mut origin);
            self.params.insert(p.name.clone(), origin);
        }
        self
    }

    pub fn protocol(&mut self, protocol: &typed::Protocol) -> Vec<Step> {
        self.complete = protocol.complete;
        let mut params = HashMap::new();
        for p in &protocol.params {
            // A parameter the plan gives no value could hold anything.
            let origin = self.params.get(&p.name.name).cloned().unwrap_or_else(|| {
                let mut all = BTreeSet::new();
                claims::everything(self.lab, &mut all);
                all
            });
            params.insert(p.name.name.clone(), Binding { local: Local::Param, origin });
        }
        self.locals.push(params);
        let steps = self.body(&protocol.body);
        self.locals.pop();
        steps
    }

    fn body(&mut self, body: &typed::Body) -> Vec<Step> {
        self.locals.push(HashMap::new());
        let mut steps = Vec::new();
        for stmt in &body.stmts {
            self.stmt(stmt, &mut steps);
        }
        self.locals.pop();
        steps
    }

    /// Binds a variable in the innermost scope, holding a value whose resolution reads `origin`.
    fn declare(&mut self, name: &str, origin: BTreeSet<Resource>) {
        if let Some(scope) = self.locals.last_mut() {
            scope.insert(name.to_string(), Binding { local: Local::Var, origin });
        }
    }

    /// Items stay known for the rest of the protocol, as in the checker. An item is not a value,
    /// so it never replaces a name already bound there.
    fn declare_item(&mut self, name: &str) {
        if let Some(scope) = self.locals.first_mut() {
            scope.entry(name.to_string()).or_insert(Binding { local: Local::Var, origin: BTreeSet::new() });
        }
    }

    fn local(&self, name: &str) -> Option<Local> {
        self.locals.iter().rev().find_map(|s| s.get(name).map(|b| b.local))
    }

    fn context(&self) -> claims::Context<'_> {
        claims::Context { lab: self.lab, scripts: self.symbols.compiled_scripts.as_ref().map(|s| &s.set), origins: self }
    }

    fn reserve_id(&mut self) -> u32 {
        let id = self.next_id;
        self.next_id += 1;
        id
    }

    /// A step with its claims, its handler's included.
    fn step(&mut self, id: u32, span: Span, kind: StepKind, on_failure: Option<Handler>) -> Step {
        let cx = self.context();
        let mut claims = cx.claims(&kind);
        if let Some(handler) = &on_failure {
            claims.extend(cx.handler_claims(handler));
        }
        Step {
            id,
            location: self.sources.location(span),
            span: (span.start, span.end),
            resources: claims.resources(),
            reads: claims.shared(),
            barrier: claims.barrier,
            kind,
            on_failure,
        }
    }

    fn stmt(&mut self, stmt: &typed::Stmt, out: &mut Vec<Step>) {
        let span = stmt.head_span;
        // `for x in scan ...` (or `measure`) first puts the list into a hidden variable, in a
        // step of its own before the loop.
        let hidden_list = match &stmt.kind {
            StmtKind::For { iter: Rhs::Expr(_), .. } => None,
            StmtKind::For { iter: Rhs::Scan(scan), .. } => {
                let hidden = format!("scan@{}", scan.span.start);
                let id = self.reserve_id();
                let kind = self.scan(scan, Some(hidden.clone()));
                let step = self.step(id, scan.span, kind, None);
                out.push(step);
                Some((hidden, self.context().scan_origin(&scan_zone(scan))))
            }
            StmtKind::For { iter: Rhs::Measure(measure), .. } => {
                let hidden = format!("measure@{}", measure.span.start);
                let id = self.reserve_id();
                let kind = self.measure(measure, Some(hidden.clone()));
                let origin = match &kind {
                    StepKind::Measure { source, .. } => self.context().measure_origin(source),
                    _ => BTreeSet::new(),
                };
                let step = self.step(id, measure.span, kind, None);
                out.push(step);
                Some((hidden, origin))
            }
            StmtKind::Let { .. }
            | StmtKind::Goto { .. }
            | StmtKind::Localize { .. }
            | StmtKind::Pick { .. }
            | StmtKind::Place { .. }
            | StmtKind::Grip { .. }
            | StmtKind::Release { .. }
            | StmtKind::Move { .. }
            | StmtKind::Repeat { .. }
            | StmtKind::RepeatUntil { .. }
            | StmtKind::If { .. }
            | StmtKind::Wait { .. }
            | StmtKind::WaitFor { .. }
            | StmtKind::Log { .. }
            | StmtKind::Assert { .. }
            | StmtKind::Abort { .. }
            | StmtKind::ForRange { .. }
            | StmtKind::Scan(_)
            | StmtKind::Measure(_)
            | StmtKind::Action { .. } => None,
        };
        let id = self.reserve_id();
        let retry = stmt.retry.as_ref().map(|r| self.expr(r));
        let kind = match &stmt.kind {
            StmtKind::Let { name, value, .. } => {
                let (kind, origin) = match value {
                    Rhs::Expr(e) => {
                        let value = self.expr(e);
                        let origin = self.context().origin_of(&value);
                        (StepKind::Let { name: name.name.clone(), value }, origin)
                    }
                    Rhs::Scan(scan) => (self.scan(scan, Some(name.name.clone())), self.context().scan_origin(&scan_zone(scan))),
                    Rhs::Measure(measure) => {
                        let kind = self.measure(measure, Some(name.name.clone()));
                        let origin = match &kind {
                            StepKind::Measure { source, .. } => self.context().measure_origin(source),
                            _ => BTreeSet::new(),
                        };
                        (kind, origin)
                    }
                };
                self.declare(&name.name, origin);
                kind
            }
            StmtKind::Goto { target } => {
                let base = self.lab.bases.first().map(|b| b.name.clone()).unwrap_or_default();
                StepKind::Goto { base, station: self.expr(target) }
            }
            StmtKind::Localize { station, strategy, arm } => {
                let station = self.expr(station);
                let has = |p: &str| strategy.iter().any(|s| s.name == p);
                let rough = if has("vl") && has("cv") {
                    Some(Rough::VlCv)
                } else if has("vl") {
                    Some(Rough::Vl)
                } else if has("cv") {
                    Some(Rough::Cv)
                } else {
                    None
                };
                StepKind::Localize { station, rough, touch: has("touch"), arm: arm.as_ref().map(|a| a.name.clone()) }
            }
            StmtKind::Pick { item, from, arm } => {
                let from = self.expr(from);
                let labware = item.labware.as_ref().map(|l| l.name.clone()).or_else(|| storage_labware(self.lab, &from));
                self.declare_item(&item.name.name);
                StepKind::Pick { item: item.name.name.clone(), labware, from, arm: arm.name.clone() }
            }
            StmtKind::Place { item, at, arm } => StepKind::Place { item: item.name.clone(), at: self.expr(at), arm: arm.name.clone() },
            StmtKind::Grip { item, arm } => {
                if let Some(item) = item {
                    self.declare_item(&item.name.name);
                }
                StepKind::Grip { item: item.as_ref().map(|i| i.name.name.clone()), arm: arm.name.clone() }
            }
            StmtKind::Release { arm, item } => StepKind::Release { arm: arm.name.clone(), item: item.as_ref().map(|i| i.name.clone()) },
            StmtKind::Move { arm, to, speed } => {
                StepKind::Move { arm: arm.name.clone(), to: self.expr(to), speed: speed.as_ref().map(|s| self.expr(s)) }
            }
            StmtKind::Repeat { count, body } => StepKind::Repeat { count: self.expr(count), body: self.body(body) },
            StmtKind::RepeatUntil { cond, body } => {
                let body = self.body(body);
                StepKind::RepeatUntil { condition: self.expr(cond), body }
            }
            StmtKind::For { var, index, iter, body } => {
                let (list, origin) = match (iter, hidden_list) {
                    (_, Some((hidden, origin))) => (Expr::Var { name: hidden }, origin),
                    (Rhs::Expr(e), None) => {
                        let list = self.expr(e);
                        let origin = self.context().origin_of(&list);
                        (list, origin)
                    }
                    (_, None) => (Expr::List { items: Vec::new() }, BTreeSet::new()),
                };
                let mut scope = HashMap::from([(var.name.clone(), Binding { local: Local::Var, origin })]);
                if let Some(index) = index {
                    // A count reads nothing.
                    scope.insert(index.name.clone(), Binding { local: Local::Var, origin: BTreeSet::new() });
                }
                self.locals.push(scope);
                let body = self.body(body);
                self.locals.pop();
                StepKind::ForEach { var: var.name.clone(), index: index.as_ref().map(|i| i.name.clone()), list, body }
            }
            StmtKind::ForRange { var, start, end, inclusive, body } => {
                let (start, end) = (self.expr(start), self.expr(end));
                self.locals.push(HashMap::from([(var.name.clone(), Binding { local: Local::Var, origin: BTreeSet::new() })]));
                let body = self.body(body);
                self.locals.pop();
                StepKind::ForRange { var: var.name.clone(), start, end, inclusive: *inclusive, body }
            }
            StmtKind::If { branches, else_body } => {
                let branches = branches.iter().map(|(c, b)| Branch { condition: self.expr(c), body: self.body(b) }).collect();
                let otherwise = else_body.as_ref().map(|b| self.body(b));
                StepKind::If { branches, otherwise }
            }
            StmtKind::Wait { duration } => StepKind::Wait { duration: self.expr(duration) },
            StmtKind::WaitFor { trigger } => StepKind::WaitFor { trigger: self.expr(trigger) },
            StmtKind::Log { args } => StepKind::Log { args: args.iter().map(|a| self.expr(a)).collect() },
            StmtKind::Assert { cond, message } => {
                StepKind::Assert { condition: self.expr(cond), message: message.as_ref().map(|m| self.expr(m)) }
            }
            StmtKind::Abort { message } => StepKind::Abort { message: self.expr(message) },
            StmtKind::Scan(scan) => self.scan(scan, None),
            StmtKind::Measure(measure) => self.measure(measure, None),
            StmtKind::Action { target } => {
                let Some((station_ident, action)) = target.segments.first().zip(target.segments.get(1)) else { return };
                StepKind::Action { station: self.name(&station_ident.name), action: action.name.clone() }
            }
        };
        let recover = stmt.recover.as_ref().map(|r| self.body(r));
        let on_failure = (retry.is_some() || recover.is_some()).then_some(Handler { retry, recover });
        let step = self.step(id, span, kind, on_failure);
        out.push(step);
    }

    fn scan(&mut self, scan: &typed::Scan, into: Option<String>) -> StepKind {
        StepKind::Scan { into, zone: scan_zone(scan), camera: scan.camera.name.clone() }
    }

    fn measure(&mut self, measure: &typed::Measure, into: Option<String>) -> StepKind {
        let source = self.expr(&measure.source);
        StepKind::Measure { into, source, frames: self.expr(&measure.frames), reject: measure.reject.as_ref().map(|r| self.expr(r)) }
    }

    fn name(&self, name: &str) -> Expr {
        match self.local(name) {
            Some(Local::Param) => Expr::Param { name: name.to_string() },
            Some(Local::Var) => Expr::Var { name: name.to_string() },
            None => match self.symbols.entity(name) {
                Some(entity) => Expr::Entity { kind: entity.kind, name: entity.name.clone() },
                None => Expr::Var { name: name.to_string() },
            },
        }
    }

    /// Whether an expression reads a parameter or variable in scope here.
    fn reads_local(&self, expr: &typed::Expr) -> bool {
        let reads = |e: &typed::Expr| self.reads_local(e);
        match &expr.kind {
            ExprKind::Literal => false,
            ExprKind::Name { name, .. } => self.local(name).is_some(),
            ExprKind::Member { base, .. } => reads(base),
            ExprKind::Index { base, index } => reads(base) || reads(index),
            ExprKind::Call { args, .. } => args.iter().any(|a| reads(&a.value)),
            ExprKind::List(items) | ExprKind::Tuple { items, .. } => items.iter().any(reads),
            ExprKind::Unary { operand, .. } => reads(operand),
            ExprKind::Binary { lhs, rhs, .. } => reads(lhs) || reads(rhs),
            ExprKind::InFrame { value, frame } => {
                reads(value) || frame.path.segments.first().is_some_and(|s| self.local(&s.name).is_some())
            }
        }
    }

    /// Whether the checker's folded values may be used for an expression: always when it
    /// followed every run, else only for what reads no local name.
    fn may_fold(&self, expr: &typed::Expr) -> bool {
        self.complete || !self.reads_local(expr)
    }

    /// Lowers an expression: the checker's value when it folded one, its structure otherwise.
    pub fn expr(&mut self, expr: &typed::Expr) -> Expr {
        // An entity stays a name: the claims follow it.
        let folded = expr.value.as_ref().filter(|v| !matches!(v, Value::Entity(..))).and_then(PlanValue::from_value);
        if let Some(value) = folded.filter(|_| self.may_fold(expr)) {
            return Expr::Const { value };
        }
        match &expr.kind {
            ExprKind::Name { name, .. } => self.name(name),
            ExprKind::Member { base, name } => Expr::Member { base: Box::new(self.expr(base)), member: name.name.clone() },
            ExprKind::Index { base, index } => Expr::Index { base: Box::new(self.expr(base)), index: Box::new(self.expr(index)) },
            ExprKind::Call { function, args, .. } => Expr::Call {
                function: function.name.clone(),
                args: args.iter().map(|a| Arg { name: a.name.as_ref().map(|n| n.name.clone()), value: self.expr(&a.value) }).collect(),
            },
            ExprKind::List(items) => Expr::List { items: items.iter().map(|i| self.expr(i)).collect() },
            ExprKind::Tuple { items, unit } => {
                Expr::Tuple { items: items.iter().map(|i| self.expr(i)).collect(), unit: unit.as_ref().map(|u| u.name.clone()) }
            }
            ExprKind::Unary { op, operand } => Expr::Unary {
                op: match op {
                    ast::UnaryOp::Neg => "-".to_string(),
                    ast::UnaryOp::Not => "not".to_string(),
                },
                operand: Box::new(self.expr(operand)),
            },
            ExprKind::Binary { op, lhs, rhs } => {
                Expr::Binary { op: op.symbol().to_string(), lhs: Box::new(self.expr(lhs)), rhs: Box::new(self.expr(rhs)) }
            }
            ExprKind::InFrame { value, frame } => {
                let frame_path = match &frame.frame {
                    Some(known) if self.may_fold(expr) => FramePath::Known { frame: known.clone() },
                    _ => {
                        let first = frame.path.segments.first().map(|s| s.name.clone()).unwrap_or_default();
                        FramePath::Of { base: Box::new(self.name(&first)), member: frame.path.segments.get(1).map(|s| s.name.clone()) }
                    }
                };
                Expr::InFrame { value: Box::new(self.expr(value)), frame: frame_path }
            }
            // A literal always has its value; a program with errors is never lowered. This arm
            // only keeps the mapping total.
            ExprKind::Literal => Expr::Const { value: PlanValue::Bool { value: false } },
        }
    }
}

/// The zone a scan looks at, by name.
fn scan_zone(scan: &typed::Scan) -> String {
    match &scan.zone.kind {
        ExprKind::Name { name, .. } => name.clone(),
        _ => String::new(),
    }
}

fn storage_labware(lab: &model::Lab, from: &Expr) -> Option<String> {
    match from {
        Expr::Entity { kind: Kind::Storage, name } => lab.storage(name).and_then(|s| s.holds.as_ref().map(|(_, l)| l.clone())),
        _ => None,
    }
}
