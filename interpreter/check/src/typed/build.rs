//! From the checker's record ([`Nodes`]) to the typed tree: a walk over the syntax tree the
//! checker read, each node given what was recorded for it.

use super::*;
use crate::symbols::Symbols;
use labflow_grammar::ast::{Block, Entry};
use labflow_grammar::visit::{self, Visitor};

/// The typed tree of a protocol the checker has just checked, from its record.
pub fn protocol(protocol: &ast::Protocol, module: usize, complete: bool, nodes: &Nodes) -> Protocol {
    let b = Builder { nodes };
    Protocol {
        name: protocol.name.clone(),
        params: protocol
            .params
            .iter()
            .map(|p| {
                let mut names = Vec::new();
                b.type_names(&p.ty, &mut names);
                Param { name: p.name.clone(), ty: p.ty.clone(), default: p.default.as_ref().map(|d| b.expr(d)), names }
            })
            .collect(),
        body: b.body(&protocol.body),
        span: protocol.span,
        module,
        complete,
    }
}

/// The typed declarations of the lab block and the models, from the lab builder's record.
pub fn decls(symbols: &Symbols, nodes: &Nodes) -> Vec<Decl> {
    let b = Builder { nodes };
    let lab = symbols.lab_module();
    let entities = symbols.entities.iter().map(|e| (&e.decl, lab));
    let models = symbols.models.iter().map(|m| (&m.decl, m.module));
    entities.chain(models).map(|(decl, module)| b.decl(decl, module)).collect()
}

struct Builder<'a> {
    nodes: &'a Nodes,
}

impl Builder<'_> {
    /// The name `ident`, when it resolved.
    fn resolved(&self, ident: &Ident) -> Option<Use> {
        self.nodes.names.get(&ident.span).map(|def| Use { ident: ident.clone(), def: *def })
    }

    fn push(&self, ident: Option<&Ident>, names: &mut Vec<Use>) {
        names.extend(ident.and_then(|i| self.resolved(i)));
    }

    /// The names of a type's frames (`pose in s.inst`, `list<pose in r1.tool>`).
    fn type_names(&self, ty: &TypeExpr, names: &mut Vec<Use>) {
        for arg in &ty.args {
            self.type_names(arg, names);
        }
        self.push(ty.frame.as_ref().and_then(|f| f.segments.first()), names);
    }

    fn decl(&self, decl: &ast::Decl, module: usize) -> Decl {
        let mut exprs = Vec::new();
        let mut names = Vec::new();
        self.push(decl.model.as_ref(), &mut names);
        self.block(&decl.body, &mut exprs, &mut names);
        Decl { kind: decl.kind.clone(), name: decl.name.clone(), module, exprs, names, span: decl.span }
    }

    fn block(&self, block: &Block, exprs: &mut Vec<Expr>, names: &mut Vec<Use>) {
        for entry in &block.entries {
            match entry {
                Entry::Field(field) => {
                    for value in &field.values {
                        match value {
                            ast::Value::Expr { expr, of, .. } => {
                                self.field_expr(expr, exprs, names);
                                self.push(of.as_ref(), names);
                            }
                            ast::Value::Struct { body, .. } => self.block(body, exprs, names),
                        }
                    }
                }
                Entry::Action(action) => self.field_expr(&action.duration, exprs, names),
                Entry::Sub(sub) => {
                    self.push(sub.frame.as_ref().and_then(|f| f.segments.first()), names);
                    self.block(&sub.body, exprs, names);
                }
            }
        }
    }

    /// A field's expression: typed when the checker evaluated it; else (a frame written as a
    /// path, `on: r1.tool`, or a value refused before it was evaluated) only its names that
    /// resolved.
    fn field_expr(&self, expr: &ast::Expr, exprs: &mut Vec<Expr>, names: &mut Vec<Use>) {
        if self.nodes.exprs.contains_key(&key(expr)) {
            exprs.push(self.expr(expr));
            return;
        }
        struct Resolved<'b, 'n> {
            builder: &'b Builder<'n>,
            names: &'b mut Vec<Use>,
        }
        impl<'ast> Visitor<'ast> for Resolved<'_, '_> {
            fn visit_expr(&mut self, expr: &'ast ast::Expr) {
                if let ast::ExprKind::Name(name) = &expr.kind {
                    self.names.extend(self.builder.resolved(&Ident { name: name.clone(), span: expr.span }));
                }
                visit::walk_expr(self, expr);
            }
        }
        Resolved { builder: self, names }.visit_expr(expr);
    }

    fn body(&self, body: &ast::Body) -> Body {
        Body { stmts: body.stmts.iter().map(|s| self.stmt(s)).collect(), span: body.span }
    }

    fn stmt(&self, stmt: &ast::Stmt) -> Stmt {
        use ast::StmtKind as S;
        let mut names = Vec::new();
        let item = |item: &ItemDecl, names: &mut Vec<Use>| {
            self.push(Some(&item.name), names);
            self.push(item.labware.as_ref(), names);
        };
        let kind = match &stmt.kind {
            S::Let { name, ty, value } => {
                if let Some(ty) = ty {
                    self.type_names(ty, &mut names);
                }
                StmtKind::Let { name: name.clone(), ty: ty.clone(), value: self.rhs(value, &mut names) }
            }
            S::Goto { target } => StmtKind::Goto { target: self.expr(target) },
            S::Localize { station, strategy, arm } => {
                self.push(arm.as_ref(), &mut names);
                StmtKind::Localize { station: self.expr(station), strategy: strategy.clone(), arm: arm.clone() }
            }
            S::Pick { item: picked, from, arm } => {
                item(picked, &mut names);
                self.push(Some(arm), &mut names);
                StmtKind::Pick { item: picked.clone(), from: self.expr(from), arm: arm.clone() }
            }
            S::Place { item, at, arm } => {
                self.push(Some(item), &mut names);
                self.push(Some(arm), &mut names);
                StmtKind::Place { item: item.clone(), at: self.expr(at), arm: arm.clone() }
            }
            S::Grip { item: gripped, arm } => {
                if let Some(gripped) = gripped {
                    item(gripped, &mut names);
                }
                self.push(Some(arm), &mut names);
                StmtKind::Grip { item: gripped.clone(), arm: arm.clone() }
            }
            S::Release { item, arm } => {
                self.push(item.as_ref(), &mut names);
                self.push(Some(arm), &mut names);
                StmtKind::Release { item: item.clone(), arm: arm.clone() }
            }
            S::Move { arm, to, speed } => {
                self.push(Some(arm), &mut names);
                StmtKind::Move { arm: arm.clone(), to: self.expr(to), speed: speed.as_ref().map(|s| self.expr(s)) }
            }
            S::Repeat { count, body } => StmtKind::Repeat { count: self.expr(count), body: self.body(body) },
            S::RepeatUntil { cond, body } => StmtKind::RepeatUntil { cond: self.expr(cond), body: self.body(body) },
            S::For { var, index, iter, body } => {
                StmtKind::For { var: var.clone(), index: index.clone(), iter: self.rhs(iter, &mut names), body: self.body(body) }
            }
            S::ForRange { var, range, body } => StmtKind::ForRange {
                var: var.clone(),
                start: self.expr(&range.start),
                end: self.expr(&range.end),
                inclusive: range.inclusive,
                body: self.body(body),
            },
            S::If { branches, else_body } => StmtKind::If {
                branches: branches.iter().map(|(c, b)| (self.expr(c), self.body(b))).collect(),
                else_body: else_body.as_ref().map(|b| self.body(b)),
            },
            S::Wait { duration } => StmtKind::Wait { duration: self.expr(duration) },
            S::WaitFor { trigger } => StmtKind::WaitFor { trigger: self.expr(trigger) },
            S::Abort { message } => StmtKind::Abort { message: self.expr(message) },
            S::Log { args } => StmtKind::Log { args: args.iter().map(|a| self.expr(a)).collect() },
            S::Assert { cond, message } => StmtKind::Assert { cond: self.expr(cond), message: message.as_ref().map(|m| self.expr(m)) },
            S::Scan(scan) => StmtKind::Scan(self.scan(scan, &mut names)),
            S::Measure(measure) => StmtKind::Measure(self.measure(measure)),
            S::Action { target } => {
                self.push(target.segments.first(), &mut names);
                StmtKind::Action { target: target.clone() }
            }
        };
        Stmt {
            kind,
            retry: stmt.retry.as_ref().map(|r| self.expr(r)),
            recover: stmt.recover.as_ref().map(|r| self.body(r)),
            span: stmt.span,
            head_span: stmt.head_span,
            names,
        }
    }

    fn rhs(&self, rhs: &ast::Rhs, names: &mut Vec<Use>) -> Rhs {
        match rhs {
            ast::Rhs::Expr(e) => Rhs::Expr(self.expr(e)),
            ast::Rhs::Scan(s) => Rhs::Scan(self.scan(s, names)),
            ast::Rhs::Measure(m) => Rhs::Measure(self.measure(m)),
        }
    }

    fn scan(&self, scan: &ast::Scan, names: &mut Vec<Use>) -> Scan {
        self.push(Some(&scan.camera), names);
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
            E::Name(name) => ExprKind::Name { name: name.clone(), def: self.nodes.names.get(&expr.span).copied() },
            E::Member { base, name } => ExprKind::Member { base: boxed(base), name: name.clone() },
            E::Index { base, index } => ExprKind::Index { base: boxed(base), index: boxed(index) },
            E::Call { callee, args } => ExprKind::Call {
                function: match &callee.kind {
                    E::Name(n) => Ident { name: n.clone(), span: callee.span },
                    // The grammar only calls names; anything else is a checker error.
                    _ => Ident { name: String::new(), span: callee.span },
                },
                def: self.nodes.names.get(&callee.span).copied(),
                args: args.iter().map(|a| Arg { name: a.name.clone(), value: self.expr(&a.value) }).collect(),
            },
            E::List(items) => ExprKind::List(items.iter().map(|i| self.expr(i)).collect()),
            E::Tuple { items, unit } => ExprKind::Tuple { items: items.iter().map(|i| self.expr(i)).collect(), unit: unit.clone() },
            E::Unary { op, operand } => ExprKind::Unary { op: *op, operand: boxed(operand) },
            E::Binary { op, lhs, rhs } => ExprKind::Binary { op: *op, lhs: boxed(lhs), rhs: boxed(rhs) },
            E::InFrame { value, frame } => ExprKind::InFrame {
                value: boxed(value),
                frame: FrameRef {
                    path: frame.clone(),
                    frame: self.nodes.frames.get(&key(frame)).cloned().flatten(),
                    def: frame.segments.first().and_then(|s| self.nodes.names.get(&s.span).copied()),
                },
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
