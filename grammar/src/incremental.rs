//! Reparsing one statement after an edit, instead of the whole file.
//!
//! An editor sends a change as a range and its new text. When the range lies inside one simple
//! statement (one without a body) and the statement's new text parses alone as one simple
//! statement, the old tree is kept: the statement is replaced and every span after it shifts by
//! the change in length. The result is the tree a full parse of the new text gives; a test
//! checks that on many edits. Anything else returns `false`, leaving the tree as it was, and the
//! caller parses everything.
//!
//! No statement starts with an operator, a dot, a bracket or `else`, so a simple statement that
//! parses alone cannot have parsed differently next to its neighbours.

use crate::ast::*;
use crate::span::Span;

/// Tries to update `module` (parsed from `old_text`) for an edit that replaced
/// `old_text[start..old_end]` and produced `new_text`. Returns whether it could; when it could
/// not, `module` is unchanged.
pub fn reparse(module: &mut Module, old_text: &str, new_text: &str, start: usize, old_end: usize) -> bool {
    let (Ok(new_len), Ok(old_len)) = (i64::try_from(new_text.len()), i64::try_from(old_text.len())) else { return false };
    let delta = new_len - old_len;
    let file = module.span.file;
    let Some((stmt_start, stmt_end)) = find_simple_statement(module, start, old_end).map(|s| (s.span.start, s.span.end)) else {
        return false;
    };
    let Ok(new_end) = u32::try_from(i64::from(stmt_end) + delta) else { return false };
    let Some(text) = new_text.get(stmt_start as usize..new_end as usize) else { return false };
    let Ok(replacement) = crate::parser::parse_statement(file, text, stmt_start as usize) else { return false };
    if has_body(&replacement.kind) || replacement.recover.is_some() || replacement.span.start != stmt_start {
        return false;
    }
    // Nothing has changed yet, and nothing changes unless the edit is taken: a caller may keep
    // the tree when this returns false.
    if find_simple_statement(module, stmt_start as usize, stmt_start as usize).map(|s| s.span.start) != Some(stmt_start) {
        return false;
    }
    // Everything from the old statement's end on moves by the change in length; then the old
    // statement (now spanning the new text) is replaced by the new one; its start did not move,
    // so it is found again.
    shift_from(module, stmt_end, delta);
    match find_simple_statement(module, stmt_start as usize, stmt_start as usize) {
        Some(stmt) if stmt.span.start == stmt_start => {
            *stmt = replacement;
            true
        }
        _ => false,
    }
}

fn has_body(kind: &StmtKind) -> bool {
    matches!(kind, StmtKind::Repeat { .. } | StmtKind::RepeatUntil { .. } | StmtKind::For { .. } | StmtKind::If { .. })
}

/// The innermost simple statement whose span contains `start..=end`.
fn find_simple_statement(module: &mut Module, start: usize, end: usize) -> Option<&mut Stmt> {
    for item in &mut module.items {
        if let Item::Protocol(p) = item {
            if let Some(found) = find_in_body(&mut p.body, start, end) {
                return Some(found);
            }
        }
    }
    None
}

fn find_in_body(body: &mut Body, start: usize, end: usize) -> Option<&mut Stmt> {
    for stmt in &mut body.stmts {
        let (s, e) = (stmt.span.start as usize, stmt.span.end as usize);
        if start < s || end > e {
            continue;
        }
        // Inside the `recover` block, or inside the statement itself.
        let in_recover = stmt.recover.as_ref().is_some_and(|r| r.span.start as usize <= start && end <= r.span.end as usize);
        if in_recover {
            return stmt.recover.as_mut().and_then(|recover| find_in_body(recover, start, end));
        }
        if !has_body(&stmt.kind) {
            // A statement with handlers is replaced whole only when it has none: the handlers
            // would have to be reparsed with it.
            return if stmt.recover.is_none() { Some(stmt) } else { None };
        }
        return match &mut stmt.kind {
            StmtKind::Repeat { body, .. } | StmtKind::RepeatUntil { body, .. } | StmtKind::For { body, .. } => {
                find_in_body(body, start, end)
            }
            StmtKind::If { branches, else_body } => {
                for (_, b) in branches.iter_mut() {
                    if let Some(found) = find_in_body(b, start, end) {
                        return Some(found);
                    }
                }
                else_body.as_mut().and_then(|b| find_in_body(b, start, end))
            }
            _ => None,
        };
    }
    None
}

/// Moves every span boundary at or after `at` by `delta`.
pub fn shift_from(module: &mut Module, at: u32, delta: i64) {
    let apply = |x: u32| -> u32 {
        if x >= at {
            u32::try_from((i64::from(x) + delta).max(0)).unwrap_or(u32::MAX)
        } else {
            x
        }
    };
    walk_module(module, &mut |span: &mut Span| {
        span.start = apply(span.start);
        span.end = apply(span.end);
    });
}

// --- a walk over every span of the tree ------------------------------------------------------

fn walk_module(m: &mut Module, f: &mut impl FnMut(&mut Span)) {
    f(&mut m.span);
    for item in &mut m.items {
        match item {
            Item::Use(u) => {
                f(&mut u.span);
                match &mut u.target {
                    UseTarget::Path { segments, tail } => {
                        segments.iter_mut().for_each(|s| f(&mut s.span));
                        match tail {
                            UseTail::Single => {}
                            UseTail::All(span) => f(span),
                            UseTail::Group(names) => names.iter_mut().for_each(|n| f(&mut n.span)),
                        }
                    }
                    UseTarget::File { span, .. } => f(span),
                }
                u.functions.iter_mut().for_each(|s| walk_script(s, f));
            }
            Item::Lab(lab) => {
                f(&mut lab.span);
                f(&mut lab.name.span);
                lab.decls.iter_mut().for_each(|d| walk_decl(d, f));
            }
            Item::Protocol(p) => {
                f(&mut p.span);
                f(&mut p.name.span);
                for param in &mut p.params {
                    f(&mut param.span);
                    f(&mut param.name.span);
                    walk_type(&mut param.ty, f);
                    if let Some(d) = &mut param.default {
                        walk_expr(d, f);
                    }
                }
                walk_body(&mut p.body, f);
            }
            Item::Decl(d) => walk_decl(d, f),
            Item::Script(s) => walk_script(s, f),
        }
    }
}

fn walk_script(s: &mut ScriptFn, f: &mut impl FnMut(&mut Span)) {
    f(&mut s.span);
    f(&mut s.name.span);
    for param in &mut s.params {
        f(&mut param.span);
        f(&mut param.name.span);
        walk_type(&mut param.ty, f);
    }
    walk_type(&mut s.ret, f);
    if let Some(body) = &mut s.body {
        f(&mut body.span);
    }
}

fn walk_type(t: &mut TypeExpr, f: &mut impl FnMut(&mut Span)) {
    f(&mut t.span);
    f(&mut t.name.span);
    t.args.iter_mut().for_each(|a| walk_type(a, f));
    if let Some(frame) = &mut t.frame {
        walk_path(frame, f);
    }
}

fn walk_decl(d: &mut Decl, f: &mut impl FnMut(&mut Span)) {
    f(&mut d.span);
    f(&mut d.kind.span);
    f(&mut d.name.span);
    if let Some(m) = &mut d.model {
        f(&mut m.span);
    }
    walk_block(&mut d.body, f);
}

fn walk_block(b: &mut Block, f: &mut impl FnMut(&mut Span)) {
    f(&mut b.span);
    for entry in &mut b.entries {
        match entry {
            Entry::Field(field) => {
                f(&mut field.span);
                f(&mut field.key.span);
                for value in &mut field.values {
                    match value {
                        Value::Expr { expr, of, span } => {
                            f(span);
                            walk_expr(expr, f);
                            if let Some(of) = of {
                                f(&mut of.span);
                            }
                        }
                        Value::Struct { kind, body, span } => {
                            f(span);
                            f(&mut kind.span);
                            walk_block(body, f);
                        }
                    }
                }
            }
            Entry::Action(a) => {
                f(&mut a.span);
                f(&mut a.name.span);
                walk_expr(&mut a.duration, f);
                if let Some(r) = &mut a.role {
                    f(&mut r.span);
                }
            }
            Entry::Sub(sub) => {
                f(&mut sub.span);
                f(&mut sub.name.span);
                if let Some(p) = &mut sub.frame {
                    walk_path(p, f);
                }
                walk_block(&mut sub.body, f);
            }
        }
    }
}

fn walk_path(p: &mut Path, f: &mut impl FnMut(&mut Span)) {
    f(&mut p.span);
    p.segments.iter_mut().for_each(|s| f(&mut s.span));
}

fn walk_body(b: &mut Body, f: &mut impl FnMut(&mut Span)) {
    f(&mut b.span);
    b.stmts.iter_mut().for_each(|s| walk_stmt(s, f));
}

fn walk_item(item: &mut ItemDecl, f: &mut impl FnMut(&mut Span)) {
    f(&mut item.name.span);
    if let Some(l) = &mut item.labware {
        f(&mut l.span);
    }
}

fn walk_rhs(r: &mut Rhs, f: &mut impl FnMut(&mut Span)) {
    match r {
        Rhs::Expr(e) => walk_expr(e, f),
        Rhs::Scan(s) => walk_scan(s, f),
        Rhs::Measure(m) => walk_measure(m, f),
    }
}

fn walk_scan(s: &mut Scan, f: &mut impl FnMut(&mut Span)) {
    f(&mut s.span);
    f(&mut s.kind.span);
    walk_expr(&mut s.zone, f);
    f(&mut s.camera.span);
}

fn walk_measure(m: &mut Measure, f: &mut impl FnMut(&mut Span)) {
    f(&mut m.span);
    walk_expr(&mut m.source, f);
    walk_expr(&mut m.frames, f);
    if let Some(r) = &mut m.reject {
        walk_expr(r, f);
    }
}

fn walk_stmt(s: &mut Stmt, f: &mut impl FnMut(&mut Span)) {
    f(&mut s.span);
    f(&mut s.head_span);
    if let Some(r) = &mut s.retry {
        walk_expr(r, f);
    }
    if let Some(b) = &mut s.recover {
        walk_body(b, f);
    }
    match &mut s.kind {
        StmtKind::Let { name, ty, value } => {
            f(&mut name.span);
            if let Some(t) = ty {
                walk_type(t, f);
            }
            walk_rhs(value, f);
        }
        StmtKind::Goto { target } => walk_expr(target, f),
        StmtKind::Localize { station, strategy, arm } => {
            walk_expr(station, f);
            strategy.iter_mut().for_each(|s| f(&mut s.span));
            if let Some(a) = arm {
                f(&mut a.span);
            }
        }
        StmtKind::Pick { item, from, arm } => {
            walk_item(item, f);
            walk_expr(from, f);
            f(&mut arm.span);
        }
        StmtKind::Place { item, at, arm } => {
            f(&mut item.span);
            walk_expr(at, f);
            f(&mut arm.span);
        }
        StmtKind::Grip { item, arm } => {
            if let Some(i) = item {
                walk_item(i, f);
            }
            f(&mut arm.span);
        }
        StmtKind::Release { item, arm } => {
            if let Some(i) = item {
                f(&mut i.span);
            }
            f(&mut arm.span);
        }
        StmtKind::Move { arm, to, speed } => {
            f(&mut arm.span);
            walk_expr(to, f);
            if let Some(s) = speed {
                walk_expr(s, f);
            }
        }
        StmtKind::Repeat { count, body } => {
            walk_expr(count, f);
            walk_body(body, f);
        }
        StmtKind::RepeatUntil { cond, body } => {
            walk_expr(cond, f);
            walk_body(body, f);
        }
        StmtKind::For { var, iter, body } => {
            f(&mut var.span);
            walk_rhs(iter, f);
            walk_body(body, f);
        }
        StmtKind::If { branches, else_body } => {
            for (c, b) in branches.iter_mut() {
                walk_expr(c, f);
                walk_body(b, f);
            }
            if let Some(b) = else_body {
                walk_body(b, f);
            }
        }
        StmtKind::Wait { duration } => walk_expr(duration, f),
        StmtKind::WaitFor { trigger } => walk_expr(trigger, f),
        StmtKind::Log { args } => args.iter_mut().for_each(|a| walk_expr(a, f)),
        StmtKind::Assert { cond, message } => {
            walk_expr(cond, f);
            if let Some(m) = message {
                walk_expr(m, f);
            }
        }
        StmtKind::Scan(scan) => walk_scan(scan, f),
        StmtKind::Measure(m) => walk_measure(m, f),
        StmtKind::Action { target } => walk_path(target, f),
    }
}

fn walk_expr(e: &mut Expr, f: &mut impl FnMut(&mut Span)) {
    f(&mut e.span);
    match &mut e.kind {
        ExprKind::Number(_) | ExprKind::Text(_) | ExprKind::Bool(_) | ExprKind::Name(_) => {}
        ExprKind::Quantity { unit, .. } => f(&mut unit.span),
        ExprKind::Member { base, name } => {
            walk_expr(base, f);
            f(&mut name.span);
        }
        ExprKind::Index { base, index } => {
            walk_expr(base, f);
            walk_expr(index, f);
        }
        ExprKind::Call { callee, args } => {
            walk_expr(callee, f);
            for a in args {
                if let Some(n) = &mut a.name {
                    f(&mut n.span);
                }
                walk_expr(&mut a.value, f);
            }
        }
        ExprKind::List(items) => items.iter_mut().for_each(|i| walk_expr(i, f)),
        ExprKind::Tuple { items, unit } => {
            items.iter_mut().for_each(|i| walk_expr(i, f));
            if let Some(u) = unit {
                f(&mut u.span);
            }
        }
        ExprKind::Unary { operand, .. } => walk_expr(operand, f),
        ExprKind::Binary { lhs, rhs, .. } => {
            walk_expr(lhs, f);
            walk_expr(rhs, f);
        }
        ExprKind::InFrame { value, frame } => {
            walk_expr(value, f);
            walk_path(frame, f);
        }
    }
}
