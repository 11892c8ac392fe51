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
use crate::visit::mutable::VisitorMut;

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
    if replacement.kind.has_body() || replacement.recover.is_some() || replacement.span.start != stmt_start {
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
        if !stmt.kind.has_body() {
            // A statement with handlers is replaced whole only when it has none: the handlers
            // would have to be reparsed with it.
            return if stmt.recover.is_none() { Some(stmt) } else { None };
        }
        return stmt.kind.bodies_mut().into_iter().find_map(|body| find_in_body(body, start, end));
    }
    None
}

/// Moves every span boundary at or after `at` by `delta`.
pub fn shift_from(module: &mut Module, at: u32, delta: i64) {
    Shift { at, delta }.visit_module(module);
}

/// The pass over every span that moves them.
struct Shift {
    at: u32,
    delta: i64,
}

impl Shift {
    fn apply(&self, x: u32) -> u32 {
        if x >= self.at {
            u32::try_from((i64::from(x) + self.delta).max(0)).unwrap_or(u32::MAX)
        } else {
            x
        }
    }
}

impl VisitorMut for Shift {
    fn visit_span(&mut self, span: &mut Span) {
        span.start = self.apply(span.start);
        span.end = self.apply(span.end);
    }
}
