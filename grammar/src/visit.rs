//! The one walk over the syntax tree.
//!
//! [`Visitor`] reads a tree, [`mutable::VisitorMut`] changes one in place (the incremental
//! reparse shifts spans with it). Each has one method per kind of node; every method's default
//! calls the `walk_*` function of the same name, which visits the node's own spans and then its
//! children in source order. A pass overrides the methods for the nodes it cares about and calls
//! `walk_*` from them to go on below (or does not, to stop there).
//!
//! The `walk_*` functions match every statement kind ([`StmtKind`]) and every expression kind
//! ([`ExprKind`]) without a catch-all arm, as do [`StmtKind::bodies`] and
//! [`StmtKind::bodies_mut`]: a new kind of statement or expression does not compile until the walk
//! says what is inside it, and every pass that goes through the visitor sees it from then on.
//!
//! Every [`Span`] in the tree is passed to `visit_span` exactly once, so that a pass over spans
//! (shifting them after an edit) touches each one once.

use crate::ast::*;
use crate::span::Span;

impl StmtKind {
    /// The blocks of statements directly inside this statement (not its `recover` block, which
    /// belongs to [`Stmt`]): a loop's body, each branch of an `if` and its `else`. Empty for a
    /// simple statement.
    pub fn bodies(&self) -> Vec<&Body> {
        match self {
            StmtKind::Repeat { body, .. }
            | StmtKind::RepeatUntil { body, .. }
            | StmtKind::For { body, .. }
            | StmtKind::ForRange { body, .. } => vec![body],
            StmtKind::If { branches, else_body } => branches.iter().map(|(_, body)| body).chain(else_body.as_ref()).collect(),
            StmtKind::Let { .. }
            | StmtKind::Goto { .. }
            | StmtKind::Localize { .. }
            | StmtKind::Pick { .. }
            | StmtKind::Place { .. }
            | StmtKind::Grip { .. }
            | StmtKind::Release { .. }
            | StmtKind::Move { .. }
            | StmtKind::Wait { .. }
            | StmtKind::WaitFor { .. }
            | StmtKind::Log { .. }
            | StmtKind::Assert { .. }
            | StmtKind::Abort { .. }
            | StmtKind::Scan(_)
            | StmtKind::Measure(_)
            | StmtKind::Action { .. } => Vec::new(),
        }
    }

    /// [`StmtKind::bodies`], to change.
    pub fn bodies_mut(&mut self) -> Vec<&mut Body> {
        match self {
            StmtKind::Repeat { body, .. }
            | StmtKind::RepeatUntil { body, .. }
            | StmtKind::For { body, .. }
            | StmtKind::ForRange { body, .. } => vec![body],
            StmtKind::If { branches, else_body } => branches.iter_mut().map(|(_, body)| body).chain(else_body.as_mut()).collect(),
            StmtKind::Let { .. }
            | StmtKind::Goto { .. }
            | StmtKind::Localize { .. }
            | StmtKind::Pick { .. }
            | StmtKind::Place { .. }
            | StmtKind::Grip { .. }
            | StmtKind::Release { .. }
            | StmtKind::Move { .. }
            | StmtKind::Wait { .. }
            | StmtKind::WaitFor { .. }
            | StmtKind::Log { .. }
            | StmtKind::Assert { .. }
            | StmtKind::Abort { .. }
            | StmtKind::Scan(_)
            | StmtKind::Measure(_)
            | StmtKind::Action { .. } => Vec::new(),
        }
    }

    /// Whether the statement holds statements of its own (a loop or an `if`).
    pub fn has_body(&self) -> bool {
        !self.bodies().is_empty()
    }
}

/// Writes the visitor trait and its walk functions once for shared and once for mutable
/// references: `[$lt]` is the lifetime of the shared visitor's references, `[$mut]` is `mut` for
/// the mutable one.
macro_rules! make_visitor {
    ($visitor:ident, [$($lt:lifetime)?], [$($mut:ident)?]) => {
        /// A pass over the tree: override the methods for the nodes you need; each default
        /// walks on into the node's children.
        pub trait $visitor $(<$lt>)? {
            /// Every span of the tree, once.
            fn visit_span(&mut self, _span: & $($mut)? Span) {}
            fn visit_ident(&mut self, ident: & $($lt)? $($mut)? Ident) {
                walk_ident(self, ident)
            }
            fn visit_module(&mut self, module: & $($lt)? $($mut)? Module) {
                walk_module(self, module)
            }
            fn visit_item(&mut self, item: & $($lt)? $($mut)? Item) {
                walk_item(self, item)
            }
            fn visit_use(&mut self, use_decl: & $($lt)? $($mut)? Use) {
                walk_use(self, use_decl)
            }
            fn visit_lab(&mut self, lab: & $($lt)? $($mut)? Lab) {
                walk_lab(self, lab)
            }
            /// A declaration: in a `lab` block or at the top of a file.
            fn visit_decl(&mut self, decl: & $($lt)? $($mut)? Decl) {
                walk_decl(self, decl)
            }
            /// The `{ entries }` of a declaration, a nested value or a sub-block.
            fn visit_block(&mut self, block: & $($lt)? $($mut)? Block) {
                walk_block(self, block)
            }
            fn visit_entry(&mut self, entry: & $($lt)? $($mut)? Entry) {
                walk_entry(self, entry)
            }
            fn visit_field(&mut self, field: & $($lt)? $($mut)? Field) {
                walk_field(self, field)
            }
            fn visit_value(&mut self, value: & $($lt)? $($mut)? Value) {
                walk_value(self, value)
            }
            fn visit_action(&mut self, action: & $($lt)? $($mut)? Action) {
                walk_action(self, action)
            }
            fn visit_sub_block(&mut self, sub: & $($lt)? $($mut)? SubBlock) {
                walk_sub_block(self, sub)
            }
            fn visit_path(&mut self, path: & $($lt)? $($mut)? Path) {
                walk_path(self, path)
            }
            fn visit_protocol(&mut self, protocol: & $($lt)? $($mut)? Protocol) {
                walk_protocol(self, protocol)
            }
            fn visit_param(&mut self, param: & $($lt)? $($mut)? Param) {
                walk_param(self, param)
            }
            fn visit_type_expr(&mut self, ty: & $($lt)? $($mut)? TypeExpr) {
                walk_type_expr(self, ty)
            }
            /// A script function: `script fn`, or a signature in `use "f.rhai" { ... }`.
            fn visit_script_fn(&mut self, script: & $($lt)? $($mut)? ScriptFn) {
                walk_script_fn(self, script)
            }
            fn visit_script_param(&mut self, param: & $($lt)? $($mut)? ScriptParam) {
                walk_script_param(self, param)
            }
            /// The `{ statements }` of a protocol, a loop, a branch or a `recover`.
            fn visit_body(&mut self, body: & $($lt)? $($mut)? Body) {
                walk_body(self, body)
            }
            /// A statement with its handlers.
            fn visit_stmt(&mut self, stmt: & $($lt)? $($mut)? Stmt) {
                walk_stmt(self, stmt)
            }
            fn visit_rhs(&mut self, rhs: & $($lt)? $($mut)? Rhs) {
                walk_rhs(self, rhs)
            }
            fn visit_scan(&mut self, scan: & $($lt)? $($mut)? Scan) {
                walk_scan(self, scan)
            }
            fn visit_measure(&mut self, measure: & $($lt)? $($mut)? Measure) {
                walk_measure(self, measure)
            }
            fn visit_item_decl(&mut self, item: & $($lt)? $($mut)? ItemDecl) {
                walk_item_decl(self, item)
            }
            fn visit_expr(&mut self, expr: & $($lt)? $($mut)? Expr) {
                walk_expr(self, expr)
            }
            fn visit_arg(&mut self, arg: & $($lt)? $($mut)? Arg) {
                walk_arg(self, arg)
            }
        }

        pub fn walk_ident<$($lt,)? V: $visitor $(<$lt>)? + ?Sized>(v: &mut V, ident: & $($lt)? $($mut)? Ident) {
            v.visit_span(& $($mut)? ident.span);
        }

        pub fn walk_module<$($lt,)? V: $visitor $(<$lt>)? + ?Sized>(v: &mut V, module: & $($lt)? $($mut)? Module) {
            v.visit_span(& $($mut)? module.span);
            for item in & $($mut)? module.items {
                v.visit_item(item);
            }
        }

        pub fn walk_item<$($lt,)? V: $visitor $(<$lt>)? + ?Sized>(v: &mut V, item: & $($lt)? $($mut)? Item) {
            match item {
                Item::Use(use_decl) => v.visit_use(use_decl),
                Item::Lab(lab) => v.visit_lab(lab),
                Item::Protocol(protocol) => v.visit_protocol(protocol),
                Item::Decl(decl) => v.visit_decl(decl),
                Item::Script(script) => v.visit_script_fn(script),
            }
        }

        pub fn walk_use<$($lt,)? V: $visitor $(<$lt>)? + ?Sized>(v: &mut V, use_decl: & $($lt)? $($mut)? Use) {
            v.visit_span(& $($mut)? use_decl.span);
            match & $($mut)? use_decl.target {
                UseTarget::Path { segments, tail } => {
                    for segment in segments {
                        v.visit_ident(segment);
                    }
                    match tail {
                        UseTail::Single => {}
                        UseTail::All(span) => v.visit_span(span),
                        UseTail::Group(names) => {
                            for name in names {
                                v.visit_ident(name);
                            }
                        }
                    }
                }
                UseTarget::File { span, .. } => v.visit_span(span),
            }
            for function in & $($mut)? use_decl.functions {
                v.visit_script_fn(function);
            }
        }

        pub fn walk_lab<$($lt,)? V: $visitor $(<$lt>)? + ?Sized>(v: &mut V, lab: & $($lt)? $($mut)? Lab) {
            v.visit_span(& $($mut)? lab.span);
            v.visit_ident(& $($mut)? lab.name);
            for decl in & $($mut)? lab.decls {
                v.visit_decl(decl);
            }
        }

        pub fn walk_decl<$($lt,)? V: $visitor $(<$lt>)? + ?Sized>(v: &mut V, decl: & $($lt)? $($mut)? Decl) {
            v.visit_span(& $($mut)? decl.span);
            v.visit_ident(& $($mut)? decl.kind);
            v.visit_ident(& $($mut)? decl.name);
            if let Some(model) = & $($mut)? decl.model {
                v.visit_ident(model);
            }
            v.visit_block(& $($mut)? decl.body);
        }

        pub fn walk_block<$($lt,)? V: $visitor $(<$lt>)? + ?Sized>(v: &mut V, block: & $($lt)? $($mut)? Block) {
            v.visit_span(& $($mut)? block.span);
            for entry in & $($mut)? block.entries {
                v.visit_entry(entry);
            }
        }

        pub fn walk_entry<$($lt,)? V: $visitor $(<$lt>)? + ?Sized>(v: &mut V, entry: & $($lt)? $($mut)? Entry) {
            match entry {
                Entry::Field(field) => v.visit_field(field),
                Entry::Action(action) => v.visit_action(action),
                Entry::Sub(sub) => v.visit_sub_block(sub),
            }
        }

        pub fn walk_field<$($lt,)? V: $visitor $(<$lt>)? + ?Sized>(v: &mut V, field: & $($lt)? $($mut)? Field) {
            v.visit_span(& $($mut)? field.span);
            v.visit_span(& $($mut)? field.key.span);
            for value in & $($mut)? field.values {
                v.visit_value(value);
            }
        }

        pub fn walk_value<$($lt,)? V: $visitor $(<$lt>)? + ?Sized>(v: &mut V, value: & $($lt)? $($mut)? Value) {
            match value {
                Value::Expr { expr, of, span } => {
                    v.visit_span(span);
                    v.visit_expr(expr);
                    if let Some(of) = of {
                        v.visit_ident(of);
                    }
                }
                Value::Struct { kind, body, span } => {
                    v.visit_span(span);
                    v.visit_ident(kind);
                    v.visit_block(body);
                }
            }
        }

        pub fn walk_action<$($lt,)? V: $visitor $(<$lt>)? + ?Sized>(v: &mut V, action: & $($lt)? $($mut)? Action) {
            v.visit_span(& $($mut)? action.span);
            v.visit_ident(& $($mut)? action.name);
            v.visit_expr(& $($mut)? action.duration);
            if let Some(role) = & $($mut)? action.role {
                v.visit_ident(role);
            }
        }

        pub fn walk_sub_block<$($lt,)? V: $visitor $(<$lt>)? + ?Sized>(v: &mut V, sub: & $($lt)? $($mut)? SubBlock) {
            v.visit_span(& $($mut)? sub.span);
            v.visit_ident(& $($mut)? sub.name);
            if let Some(frame) = & $($mut)? sub.frame {
                v.visit_path(frame);
            }
            v.visit_block(& $($mut)? sub.body);
        }

        pub fn walk_path<$($lt,)? V: $visitor $(<$lt>)? + ?Sized>(v: &mut V, path: & $($lt)? $($mut)? Path) {
            v.visit_span(& $($mut)? path.span);
            for segment in & $($mut)? path.segments {
                v.visit_ident(segment);
            }
        }

        pub fn walk_protocol<$($lt,)? V: $visitor $(<$lt>)? + ?Sized>(v: &mut V, protocol: & $($lt)? $($mut)? Protocol) {
            v.visit_span(& $($mut)? protocol.span);
            v.visit_ident(& $($mut)? protocol.name);
            for param in & $($mut)? protocol.params {
                v.visit_param(param);
            }
            v.visit_body(& $($mut)? protocol.body);
        }

        pub fn walk_param<$($lt,)? V: $visitor $(<$lt>)? + ?Sized>(v: &mut V, param: & $($lt)? $($mut)? Param) {
            v.visit_span(& $($mut)? param.span);
            v.visit_ident(& $($mut)? param.name);
            v.visit_type_expr(& $($mut)? param.ty);
            if let Some(default) = & $($mut)? param.default {
                v.visit_expr(default);
            }
        }

        pub fn walk_type_expr<$($lt,)? V: $visitor $(<$lt>)? + ?Sized>(v: &mut V, ty: & $($lt)? $($mut)? TypeExpr) {
            v.visit_span(& $($mut)? ty.span);
            v.visit_ident(& $($mut)? ty.name);
            for arg in & $($mut)? ty.args {
                v.visit_type_expr(arg);
            }
            if let Some(frame) = & $($mut)? ty.frame {
                v.visit_path(frame);
            }
        }

        pub fn walk_script_fn<$($lt,)? V: $visitor $(<$lt>)? + ?Sized>(v: &mut V, script: & $($lt)? $($mut)? ScriptFn) {
            v.visit_span(& $($mut)? script.span);
            v.visit_ident(& $($mut)? script.name);
            for param in & $($mut)? script.params {
                v.visit_script_param(param);
            }
            v.visit_type_expr(& $($mut)? script.ret);
            if let Some(body) = & $($mut)? script.body {
                v.visit_span(& $($mut)? body.span);
            }
        }

        pub fn walk_script_param<$($lt,)? V: $visitor $(<$lt>)? + ?Sized>(v: &mut V, param: & $($lt)? $($mut)? ScriptParam) {
            v.visit_span(& $($mut)? param.span);
            v.visit_ident(& $($mut)? param.name);
            v.visit_type_expr(& $($mut)? param.ty);
        }

        pub fn walk_body<$($lt,)? V: $visitor $(<$lt>)? + ?Sized>(v: &mut V, body: & $($lt)? $($mut)? Body) {
            v.visit_span(& $($mut)? body.span);
            for stmt in & $($mut)? body.stmts {
                v.visit_stmt(stmt);
            }
        }

        /// The statement's spans, what its kind holds (with nested bodies), then its handlers.
        pub fn walk_stmt<$($lt,)? V: $visitor $(<$lt>)? + ?Sized>(v: &mut V, stmt: & $($lt)? $($mut)? Stmt) {
            v.visit_span(& $($mut)? stmt.span);
            v.visit_span(& $($mut)? stmt.head_span);
            match & $($mut)? stmt.kind {
                StmtKind::Let { name, ty, value } => {
                    v.visit_ident(name);
                    if let Some(ty) = ty {
                        v.visit_type_expr(ty);
                    }
                    v.visit_rhs(value);
                }
                StmtKind::Goto { target } => v.visit_expr(target),
                StmtKind::Localize { station, strategy, arm } => {
                    v.visit_expr(station);
                    for part in strategy {
                        v.visit_ident(part);
                    }
                    if let Some(arm) = arm {
                        v.visit_ident(arm);
                    }
                }
                StmtKind::Pick { item, from, arm } => {
                    v.visit_item_decl(item);
                    v.visit_expr(from);
                    v.visit_ident(arm);
                }
                StmtKind::Place { item, at, arm } => {
                    v.visit_ident(item);
                    v.visit_expr(at);
                    v.visit_ident(arm);
                }
                StmtKind::Grip { item, arm } => {
                    if let Some(item) = item {
                        v.visit_item_decl(item);
                    }
                    v.visit_ident(arm);
                }
                StmtKind::Release { item, arm } => {
                    if let Some(item) = item {
                        v.visit_ident(item);
                    }
                    v.visit_ident(arm);
                }
                StmtKind::Move { arm, to, speed } => {
                    v.visit_ident(arm);
                    v.visit_expr(to);
                    if let Some(speed) = speed {
                        v.visit_expr(speed);
                    }
                }
                StmtKind::Repeat { count, body } => {
                    v.visit_expr(count);
                    v.visit_body(body);
                }
                StmtKind::RepeatUntil { cond, body } => {
                    v.visit_expr(cond);
                    v.visit_body(body);
                }
                StmtKind::For { var, index, iter, body } => {
                    // In source order: `for (index, var) in enumerate(iter)`.
                    if let Some(index) = index {
                        v.visit_ident(index);
                    }
                    v.visit_ident(var);
                    v.visit_rhs(iter);
                    v.visit_body(body);
                }
                StmtKind::ForRange { var, range, body } => {
                    v.visit_ident(var);
                    v.visit_span(& $($mut)? range.span);
                    v.visit_expr(& $($mut)? range.start);
                    v.visit_expr(& $($mut)? range.end);
                    v.visit_body(body);
                }
                StmtKind::If { branches, else_body } => {
                    for (cond, body) in branches {
                        v.visit_expr(cond);
                        v.visit_body(body);
                    }
                    if let Some(body) = else_body {
                        v.visit_body(body);
                    }
                }
                StmtKind::Wait { duration } => v.visit_expr(duration),
                StmtKind::WaitFor { trigger } => v.visit_expr(trigger),
                StmtKind::Log { args } => {
                    for arg in args {
                        v.visit_expr(arg);
                    }
                }
                StmtKind::Assert { cond, message } => {
                    v.visit_expr(cond);
                    if let Some(message) = message {
                        v.visit_expr(message);
                    }
                }
                StmtKind::Abort { message } => v.visit_expr(message),
                StmtKind::Scan(scan) => v.visit_scan(scan),
                StmtKind::Measure(measure) => v.visit_measure(measure),
                StmtKind::Action { target } => v.visit_path(target),
            }
            if let Some(retry) = & $($mut)? stmt.retry {
                v.visit_expr(retry);
            }
            if let Some(recover) = & $($mut)? stmt.recover {
                v.visit_body(recover);
            }
        }

        pub fn walk_rhs<$($lt,)? V: $visitor $(<$lt>)? + ?Sized>(v: &mut V, rhs: & $($lt)? $($mut)? Rhs) {
            match rhs {
                Rhs::Expr(expr) => v.visit_expr(expr),
                Rhs::Scan(scan) => v.visit_scan(scan),
                Rhs::Measure(measure) => v.visit_measure(measure),
            }
        }

        pub fn walk_scan<$($lt,)? V: $visitor $(<$lt>)? + ?Sized>(v: &mut V, scan: & $($lt)? $($mut)? Scan) {
            v.visit_span(& $($mut)? scan.span);
            v.visit_ident(& $($mut)? scan.kind);
            v.visit_expr(& $($mut)? scan.zone);
            v.visit_ident(& $($mut)? scan.camera);
        }

        pub fn walk_measure<$($lt,)? V: $visitor $(<$lt>)? + ?Sized>(v: &mut V, measure: & $($lt)? $($mut)? Measure) {
            v.visit_span(& $($mut)? measure.span);
            v.visit_expr(& $($mut)? measure.source);
            v.visit_expr(& $($mut)? measure.frames);
            if let Some(reject) = & $($mut)? measure.reject {
                v.visit_expr(reject);
            }
        }

        pub fn walk_item_decl<$($lt,)? V: $visitor $(<$lt>)? + ?Sized>(v: &mut V, item: & $($lt)? $($mut)? ItemDecl) {
            v.visit_ident(& $($mut)? item.name);
            if let Some(labware) = & $($mut)? item.labware {
                v.visit_ident(labware);
            }
        }

        pub fn walk_expr<$($lt,)? V: $visitor $(<$lt>)? + ?Sized>(v: &mut V, expr: & $($lt)? $($mut)? Expr) {
            v.visit_span(& $($mut)? expr.span);
            match & $($mut)? expr.kind {
                ExprKind::Number(_) | ExprKind::Text(_) | ExprKind::Bool(_) | ExprKind::Name(_) => {}
                ExprKind::Quantity { unit, .. } => v.visit_ident(unit),
                ExprKind::Member { base, name } => {
                    v.visit_expr(base);
                    v.visit_ident(name);
                }
                ExprKind::Index { base, index } => {
                    v.visit_expr(base);
                    v.visit_expr(index);
                }
                ExprKind::Call { callee, args } => {
                    v.visit_expr(callee);
                    for arg in args {
                        v.visit_arg(arg);
                    }
                }
                ExprKind::List(items) => {
                    for item in items {
                        v.visit_expr(item);
                    }
                }
                ExprKind::Tuple { items, unit } => {
                    for item in items {
                        v.visit_expr(item);
                    }
                    if let Some(unit) = unit {
                        v.visit_ident(unit);
                    }
                }
                ExprKind::Unary { operand, .. } => v.visit_expr(operand),
                ExprKind::Binary { lhs, rhs, .. } => {
                    v.visit_expr(lhs);
                    v.visit_expr(rhs);
                }
                ExprKind::InFrame { value, frame } => {
                    v.visit_expr(value);
                    v.visit_path(frame);
                }
            }
        }

        pub fn walk_arg<$($lt,)? V: $visitor $(<$lt>)? + ?Sized>(v: &mut V, arg: & $($lt)? $($mut)? Arg) {
            if let Some(name) = & $($mut)? arg.name {
                v.visit_ident(name);
            }
            v.visit_expr(& $($mut)? arg.value);
        }
    };
}

make_visitor!(Visitor, ['ast], []);

/// The same walk over a tree to change in place.
pub mod mutable {
    use crate::ast::*;
    use crate::span::Span;

    make_visitor!(VisitorMut, [], [mut]);
}

#[cfg(test)]
mod tests {
    use super::mutable::VisitorMut;
    use super::*;
    use crate::span::FileId;
    use std::collections::BTreeMap;

    /// Counts the statements of each kind, and every expression.
    #[derive(Default)]
    struct Census {
        statements: BTreeMap<&'static str, usize>,
        expressions: usize,
        spans: usize,
    }

    fn kind_name(kind: &StmtKind) -> &'static str {
        match kind {
            StmtKind::Let { .. } => "let",
            StmtKind::Goto { .. } => "goto",
            StmtKind::Localize { .. } => "localize",
            StmtKind::Pick { .. } => "pick",
            StmtKind::Place { .. } => "place",
            StmtKind::Grip { .. } => "grip",
            StmtKind::Release { .. } => "release",
            StmtKind::Move { .. } => "move",
            StmtKind::Repeat { .. } => "repeat",
            StmtKind::RepeatUntil { .. } => "repeat until",
            StmtKind::For { .. } => "for",
            StmtKind::ForRange { .. } => "for range",
            StmtKind::If { .. } => "if",
            StmtKind::Wait { .. } => "wait",
            StmtKind::WaitFor { .. } => "wait for",
            StmtKind::Log { .. } => "log",
            StmtKind::Assert { .. } => "assert",
            StmtKind::Abort { .. } => "abort",
            StmtKind::Scan(_) => "scan",
            StmtKind::Measure(_) => "measure",
            StmtKind::Action { .. } => "action",
        }
    }

    impl Visitor<'_> for Census {
        fn visit_stmt(&mut self, stmt: &Stmt) {
            *self.statements.entry(kind_name(&stmt.kind)).or_default() += 1;
            walk_stmt(self, stmt);
        }
        fn visit_expr(&mut self, expr: &Expr) {
            self.expressions += 1;
            walk_expr(self, expr);
        }
        fn visit_span(&mut self, _span: &Span) {
            self.spans += 1;
        }
    }

    /// Every statement kind at least once, nested in each kind of body: a loop, a branch, an
    /// `else`, a `recover` block.
    const MODULE: &str = r#"
protocol p(n: count = 2) {
  let d = 5 mm
  repeat n {
    goto s
    localize s using cv + touch with r1
    pick plate from rack with r2
    place plate at s.handover with r2
  } recover {
    log "stopped", n
  }
  repeat until d > 3 mm {
    grip with r2
    release with r2
  }
  for x in [1, 2] {
    move r1 to pose(x: 1 mm) in world speed 10 mm/s
  }
  if d > 1 mm {
    wait 1 s
  } else if d > 2 mm {
    wait for go
  } else {
    assert d > 0 mm, "positive"
    s.run on failure retry 1
  }
  scan qr on table with eye
  measure pls.pose over 5 frames reject iqr(1.5)
  for i in 0..n {
    log i
  }
  for (k, y) in enumerate([3]) {
    abort "stop"
  }
}
"#;

    #[test]
    fn a_census_counts_every_statement_where_it_is_nested() {
        let module = crate::parse(FileId(0), MODULE).expect("parses");
        let mut census = Census::default();
        census.visit_module(&module);
        // Counted by hand from MODULE: 23 statements, at least one of each kind.
        let expected: BTreeMap<&str, usize> = [
            ("let", 1),
            ("repeat", 1),
            ("goto", 1),
            ("localize", 1),
            ("pick", 1),
            ("place", 1),
            ("log", 2),
            ("repeat until", 1),
            ("grip", 1),
            ("release", 1),
            ("for", 2),
            ("for range", 1),
            ("abort", 1),
            ("move", 1),
            ("if", 1),
            ("wait", 1),
            ("wait for", 1),
            ("assert", 1),
            ("action", 1),
            ("scan", 1),
            ("measure", 1),
        ]
        .into_iter()
        .collect();
        assert_eq!(census.statements, expected);
        assert_eq!(census.statements.values().sum::<usize>(), 23);
        // The expressions, by hand: `2`; `5 mm`; `n`; `s`; `s`; `rack`; `s.handover` and `s`;
        // `"stopped"`, `n`; `d > 3 mm`, `d`, `3 mm`; `[1, 2]`, `1`, `2`; `pose(x: 1 mm) in
        // world`, `pose(x: 1 mm)`, `pose`, `1 mm`; `10 mm/s`; `d > 1 mm`, `d`, `1 mm`; `1 s`;
        // `d > 2 mm`, `d`, `2 mm`; `go`; `d > 0 mm`, `d`, `0 mm`, `"positive"`; `1` (retry);
        // `table`; `pls.pose`, `pls`; `5`; `iqr(1.5)`, `iqr`, `1.5`; `0`, `n`, `i`; `[3]`, `3`,
        // `"stop"`: 47.
        assert_eq!(census.expressions, 47);
    }

    /// Shifts every span by one, as the incremental reparse does after an edit before them.
    struct Shift;

    impl VisitorMut for Shift {
        fn visit_span(&mut self, span: &mut Span) {
            span.start += 1;
            span.end += 1;
        }
    }

    #[test]
    fn the_mutable_walk_reaches_every_span_once() {
        // Parsing the text after one more leading space gives every span one byte later: the
        // shifted tree must be exactly that tree, so no span was missed or moved twice.
        let source = format!("use std::arms::{{ur5e, mg400}}\nuse \"f.rhai\" {{ fn f(a: count) -> count }}\nlab l {{ arm r1: ur5e {{ mount: pose(y: 1 mm) in world, tool: probe {{ tip: 10 mm }}, holds: 5 of x }} station s {{ action run takes 5 s as go\n touch in marker {{ top: (1, 2, 0) mm }} }} }}\nscript fn g(x: list<length>) -> length {{ x[0] }}\nuse std::labware::*\nprotocol q(a: pose in r1.base) {{ let t: list<length> = -a[0] + 1 mm\n grip p: plate with r2\n release p with r2\n pick p: plate from rack with r2\n assert not true\n for d in scan qr on z with c {{ log d }} }}\n{MODULE}");
        let mut module = crate::parse(FileId(0), &source).expect("parses");
        Shift.visit_module(&mut module);
        let later = crate::parse(FileId(0), &format!(" {source}")).expect("parses");
        // The module's own span starts at the text's start in both; the rest must agree.
        module.span = later.span;
        assert_eq!(module, later);
        // And the shared walk sees as many spans as there are.
        let mut census = Census::default();
        census.visit_module(&later);
        assert!(census.spans > 200, "{}", census.spans);
    }

    #[test]
    fn bodies_are_the_nested_blocks() {
        let module = crate::parse(FileId(0), MODULE).expect("parses");
        let Some(Item::Protocol(p)) = module.items.first() else { panic!("a protocol") };
        let counts: Vec<usize> = p.body.stmts.iter().map(|s| s.kind.bodies().len()).collect();
        // let, repeat (its body; `recover` is the statement's), repeat until, for, if with two
        // branches and an else, scan, measure, for over a range, for over `enumerate`.
        assert_eq!(counts, [0, 1, 1, 1, 3, 0, 0, 1, 1]);
        assert!(!p.body.stmts[0].kind.has_body() && p.body.stmts[4].kind.has_body());
    }
}
