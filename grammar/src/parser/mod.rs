//! From text to [`ast::Module`]: the pest parse, then a walk over its pairs.
//!
//! The parse stops at the first syntax error and reports it as one diagnostic (`E0001`) that
//! names the expected tokens in words. Before pest runs, a quick scan refuses nesting deeper than
//! [`MAX_NESTING`] (`E0002`), so neither the parser nor later recursive passes can exhaust the
//! stack on hostile input.
//!
//! `syntax_error.rs` puts a failed parse into words; `expr.rs` arranges an expression's flat row
//! of operands and operators by precedence.

mod expr;
mod syntax_error;

use crate::ast::*;
use crate::diagnostic::Diagnostic;
use crate::lexer::{self, TokenKind};
use crate::lines;
use crate::span::{FileId, Span};
use crate::{LabParser, Rule};
use pest::iterators::Pair;
use pest::Parser;

/// The deepest nesting of brackets, braces and parentheses a file may have.
pub const MAX_NESTING: usize = 100;

/// The deepest expression tree the parser builds: operator chains count as deep as they are
/// long (`-(-(-x))`, `a + b + c` nest), so later passes can recurse over any tree safely.
pub const MAX_EXPRESSION_DEPTH: usize = 200;

/// Parses one file. `file` is stamped on every span.
pub fn parse(file: FileId, source: &str) -> Result<Module, Box<Diagnostic>> {
    check_nesting(file, source)?;
    let mut pairs = match LabParser::parse(Rule::file, source) {
        Ok(pairs) => pairs,
        Err(_) => return Err(Box::new(syntax_error::syntax_error(file, source))),
    };
    let builder = Builder::new(file, source);
    let Some(file_pair) = pairs.next() else {
        return Err(builder.bug(0, "the parser produced no tree"));
    };
    builder.module(file_pair)
}

/// Parses one statement written at byte `base` of its file (its spans are file offsets).
pub fn parse_statement(file: FileId, source: &str, base: usize) -> Result<Stmt, Box<Diagnostic>> {
    check_nesting(file, source)?;
    let Ok(mut pairs) = LabParser::parse(Rule::stmt_only, source) else {
        return Err(Box::new(Diagnostic::error("E0001", "not one statement", Span::new(file, base, base + source.len()), "here")));
    };
    let builder = Builder { base, ..Builder::new(file, source) };
    let top = pairs.next().ok_or_else(|| builder.bug(0, "the parser produced no tree"))?;
    let stmt = Children::new(top).next().ok_or_else(|| builder.bug(0, "a statement without a tree"))?;
    builder.stmt(stmt)
}

/// Parses one expression, such as a parameter value given on the command line.
pub fn parse_expression(file: FileId, source: &str) -> Result<Expr, Box<Diagnostic>> {
    check_nesting(file, source)?;
    let mut pairs = match LabParser::parse(Rule::expr_only, source) {
        Ok(pairs) => pairs,
        Err(error) => {
            let position = syntax_error::error_position(&error).min(source.len());
            let found = syntax_error::found_at(source, position);
            let found_words = if found.is_empty() { "end of input".to_string() } else { format!("`{found}`") };
            let span = Span::new(file, position, position + found.len());
            return Err(Box::new(Diagnostic::error(
                "E0001",
                format!("expected an expression, found {found_words}"),
                span,
                "not an expression",
            )));
        }
    };
    let builder = Builder::new(file, source);
    let Some(top) = pairs.next() else {
        return Err(builder.bug(0, "the parser produced no tree"));
    };
    let Some(expr) = Children::new(top).next() else {
        return Err(builder.bug(0, "an expression without a tree"));
    };
    builder.expr(expr)
}

// ---------------------------------------------------------------------------------------------
// Nesting

fn check_nesting(file: FileId, source: &str) -> Result<(), Box<Diagnostic>> {
    let mut depth = 0usize;
    // Brackets inside texts and comments do not count; the lexer skips them as the grammar does.
    for token in lexer::lex(source).filter(|t| t.kind == TokenKind::Punct) {
        match source.as_bytes()[token.start] {
            b'(' | b'[' | b'{' => {
                depth += 1;
                if depth > MAX_NESTING {
                    let span = Span::new(file, token.start, token.end);
                    return Err(Box::new(
                        Diagnostic::error(
                            "E0002",
                            format!("nesting is deeper than {MAX_NESTING} levels"),
                            span,
                            "this opens one level too many",
                        )
                        .with_hint("split the protocol into smaller blocks or flatten the expression"),
                    ));
                }
            }
            b')' | b']' | b'}' => depth = depth.saturating_sub(1),
            _ => {}
        }
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// From pairs to the tree

/// The end of the last token in `source[start..end]`, skipping trailing whitespace and comments.
fn trim_trivia(source: &str, start: usize, end: usize) -> usize {
    let Some(text) = source.get(start..end) else { return end };
    let Some(&last) = text.as_bytes().last() else { return end };
    // Only a span that ends in whitespace or in a comment needs trimming; a comment at the end
    // is on the span's last line (a `//` comment) or ends it (`*/`).
    let last_line = &text[lines::line_start(text, text.len())..];
    if !last.is_ascii_whitespace() && !text.ends_with("*/") && !last_line.contains("//") {
        return end;
    }
    lexer::lex(text).filter(|t| !t.kind.is_comment()).last().map_or(start, |t| start + t.end)
}

struct Builder<'s> {
    file: FileId,
    source: &'s str,
    /// Where `source` starts in its file (non-zero when one statement is reparsed).
    base: usize,
    /// How much deeper the expression being built may go.
    depth_left: std::cell::Cell<usize>,
}

/// Gives back the depth an expression used when it is built.
struct DepthGuard<'a> {
    cell: &'a std::cell::Cell<usize>,
    restore: usize,
}

impl Drop for DepthGuard<'_> {
    fn drop(&mut self) {
        self.cell.set(self.restore);
    }
}

type BuildResult<T> = std::result::Result<T, Box<Diagnostic>>;

fn is_keyword(rule: Rule) -> bool {
    matches!(
        rule,
        Rule::kw_use
            | Rule::kw_lab
            | Rule::kw_protocol
            | Rule::kw_let
            | Rule::kw_goto
            | Rule::kw_localize
            | Rule::kw_using
            | Rule::kw_with
            | Rule::kw_pick
            | Rule::kw_from
            | Rule::kw_place
            | Rule::kw_at
            | Rule::kw_grip
            | Rule::kw_release
            | Rule::kw_move
            | Rule::kw_to
            | Rule::kw_speed
            | Rule::kw_repeat
            | Rule::kw_until
            | Rule::kw_for
            | Rule::kw_abort
            | Rule::kw_in
            | Rule::kw_if
            | Rule::kw_else
            | Rule::kw_scan
            | Rule::kw_on
            | Rule::kw_wait
            | Rule::kw_measure
            | Rule::kw_over
            | Rule::kw_frames
            | Rule::kw_reject
            | Rule::kw_failure
            | Rule::kw_retry
            | Rule::kw_recover
            | Rule::kw_log
            | Rule::kw_assert
            | Rule::kw_action
            | Rule::kw_takes
            | Rule::kw_as
            | Rule::kw_of
            | Rule::kw_script
            | Rule::kw_fn
    )
}

/// The children of a pair that carry meaning (keywords only guide the parse).
struct Children<'i> {
    inner: pest::iterators::Pairs<'i, Rule>,
    parent: Rule,
    end: usize,
}

impl<'i> Children<'i> {
    fn new(pair: Pair<'i, Rule>) -> Children<'i> {
        let parent = pair.as_rule();
        let end = pair.as_span().end();
        Children { inner: pair.into_inner(), parent, end }
    }

    /// The next child, which the grammar guarantees exists.
    fn expect(&mut self, builder: &Builder) -> BuildResult<Pair<'i, Rule>> {
        self.next().ok_or_else(|| builder.bug(self.end, &format!("a child is missing in {:?}", self.parent)))
    }

    /// The next child if it has the given rule.
    fn take_rule(&mut self, rule: Rule) -> Option<Pair<'i, Rule>> {
        let mut peek = self.inner.clone();
        let next = loop {
            let candidate = peek.next()?;
            if !is_keyword(candidate.as_rule()) {
                break candidate;
            }
        };
        if next.as_rule() == rule {
            self.inner = peek;
            Some(next)
        } else {
            None
        }
    }
}

impl<'i> Iterator for Children<'i> {
    type Item = Pair<'i, Rule>;
    fn next(&mut self) -> Option<Pair<'i, Rule>> {
        self.inner.by_ref().find(|p| !is_keyword(p.as_rule()))
    }
}

impl<'s> Builder<'s> {
    fn new(file: FileId, source: &'s str) -> Builder<'s> {
        Builder { file, source, base: 0, depth_left: std::cell::Cell::new(MAX_EXPRESSION_DEPTH) }
    }

    /// Takes `levels` of expression depth for as long as the guard lives.
    fn descend(&self, levels: usize, pair: &Pair<Rule>) -> BuildResult<DepthGuard<'_>> {
        let left = self.depth_left.get();
        if levels >= left {
            return Err(Box::new(
                Diagnostic::error(
                    "E0002",
                    format!("this expression nests deeper than {MAX_EXPRESSION_DEPTH} levels"),
                    Span::new(self.file, self.base + pair.as_span().start(), self.base + pair.as_span().start() + 1),
                    "too deep from here",
                )
                .with_hint("split it with `let` into smaller expressions"),
            ));
        }
        self.depth_left.set(left - levels);
        Ok(DepthGuard { cell: &self.depth_left, restore: left })
    }

    /// The pair's span without the whitespace and comments pest consumed after its last token.
    fn span(&self, pair: &Pair<Rule>) -> Span {
        let s = pair.as_span();
        Span::new(self.file, self.base + s.start(), self.base + trim_trivia(self.source, s.start(), s.end()))
    }

    fn bug(&self, offset: usize, what: &str) -> Box<Diagnostic> {
        Box::new(
            Diagnostic::error(
                "E0001",
                format!("internal parser error: {what}"),
                Span::new(self.file, offset, offset),
                "the parser could not build a tree here",
            )
            .with_hint("this is a bug in labflow; please report it with the file"),
        )
    }

    fn unexpected(&self, pair: &Pair<Rule>) -> Box<Diagnostic> {
        self.bug(pair.as_span().start(), &format!("unexpected {:?}", pair.as_rule()))
    }

    fn ident(&self, pair: Pair<Rule>) -> Ident {
        Ident { name: pair.as_str().to_string(), span: self.span(&pair) }
    }

    /// The `///` lines right before `offset`, without their markers.
    fn doc_before(&self, offset: usize) -> Option<String> {
        let before = self.source.get(..offset)?;
        let mut lines: Vec<&str> = Vec::new();
        for line in lines::split_rev(before).skip_while(|l| l.trim().is_empty()) {
            let trimmed = line.trim();
            if let Some(doc) = trimmed.strip_prefix("///") {
                if doc.starts_with('/') {
                    break;
                }
                lines.push(doc.strip_prefix(' ').unwrap_or(doc));
            } else {
                break;
            }
        }
        if lines.is_empty() {
            return None;
        }
        lines.reverse();
        Some(lines.join("\n"))
    }

    fn module(&self, pair: Pair<Rule>) -> BuildResult<Module> {
        let span = self.span(&pair);
        let mut items = Vec::new();
        for child in Children::new(pair) {
            match child.as_rule() {
                Rule::use_decl => items.push(Item::Use(self.use_decl(child)?)),
                Rule::lab_decl => items.push(Item::Lab(self.lab(child)?)),
                Rule::protocol_decl => items.push(Item::Protocol(self.protocol(child)?)),
                Rule::decl => items.push(Item::Decl(self.decl(child)?)),
                Rule::script_decl => items.push(Item::Script(self.script_fn(child)?)),
                Rule::EOI => {}
                _ => return Err(self.unexpected(&child)),
            }
        }
        Ok(Module { items, span })
    }

    fn use_decl(&self, pair: Pair<Rule>) -> BuildResult<Use> {
        let span = self.span(&pair);
        let mut children = Children::new(pair);
        let target = children.expect(self)?;
        let mut functions = Vec::new();
        if let Some(sigs) = children.take_rule(Rule::script_sigs) {
            for sig in Children::new(sigs) {
                functions.push(self.script_fn(sig)?);
            }
        }
        let target = match target.as_rule() {
            Rule::string => {
                let span = self.span(&target);
                UseTarget::File { path: self.string(target)?, span }
            }
            Rule::use_path => {
                let mut segments = Vec::new();
                let mut tail = UseTail::Single;
                for part in Children::new(target) {
                    match part.as_rule() {
                        Rule::ident => segments.push(self.ident(part)),
                        Rule::use_glob => tail = UseTail::All(self.span(&part)),
                        Rule::use_group => tail = UseTail::Group(Children::new(part).map(|p| self.ident(p)).collect()),
                        _ => return Err(self.unexpected(&part)),
                    }
                }
                UseTarget::Path { segments, tail }
            }
            _ => return Err(self.unexpected(&target)),
        };
        Ok(Use { target, functions, span })
    }

    fn lab(&self, pair: Pair<Rule>) -> BuildResult<Lab> {
        let span = self.span(&pair);
        let doc = self.doc_before(pair.as_span().start());
        let mut children = Children::new(pair);
        let name = self.ident(children.expect(self)?);
        let decls = children.map(|d| self.decl(d)).collect::<BuildResult<Vec<_>>>()?;
        Ok(Lab { name, decls, doc, span })
    }

    fn decl(&self, pair: Pair<Rule>) -> BuildResult<Decl> {
        let span = self.span(&pair);
        let doc = self.doc_before(pair.as_span().start());
        let mut children = Children::new(pair);
        let kind = self.ident(children.expect(self)?);
        let name = self.ident(children.expect(self)?);
        let model = children.take_rule(Rule::ident).map(|p| self.ident(p));
        let body = self.block(children.expect(self)?)?;
        Ok(Decl { kind, name, model, body, doc, span })
    }

    fn block(&self, pair: Pair<Rule>) -> BuildResult<Block> {
        let span = self.span(&pair);
        let mut entries = Vec::new();
        for entry in Children::new(pair) {
            entries.push(match entry.as_rule() {
                Rule::field => Entry::Field(self.field(entry)?),
                Rule::action_entry => Entry::Action(self.action(entry)?),
                Rule::sub_block => Entry::Sub(self.sub_block(entry)?),
                _ => return Err(self.unexpected(&entry)),
            });
        }
        Ok(Block { entries, span })
    }

    fn field(&self, pair: Pair<Rule>) -> BuildResult<Field> {
        let span = self.span(&pair);
        let doc = self.doc_before(pair.as_span().start());
        let mut children = Children::new(pair);
        let key = self.key(children.expect(self)?)?;
        let values = children.map(|v| self.value(v)).collect::<BuildResult<Vec<_>>>()?;
        Ok(Field { key, values, doc, span })
    }

    fn key(&self, pair: Pair<Rule>) -> BuildResult<Key> {
        let span = self.span(&pair);
        let inner = Children::new(pair).expect(self)?;
        let kind = match inner.as_rule() {
            Rule::raw_ident => KeyKind::Name(inner.as_str().to_string()),
            Rule::string => KeyKind::Text(self.string(inner)?),
            Rule::integer => KeyKind::Number(inner.as_str().to_string()),
            _ => return Err(self.unexpected(&inner)),
        };
        Ok(Key { kind, span })
    }

    fn value(&self, pair: Pair<Rule>) -> BuildResult<Value> {
        let span = self.span(&pair);
        let mut children = Children::new(pair);
        let first = children.expect(self)?;
        match first.as_rule() {
            Rule::struct_lit => {
                let mut parts = Children::new(first);
                let kind = self.ident(parts.expect(self)?);
                let body = self.block(parts.expect(self)?)?;
                Ok(Value::Struct { kind, body, span })
            }
            Rule::expr => {
                let expr = self.expr(first)?;
                let of = match children.next() {
                    Some(of) => Some(self.ident(Children::new(of).expect(self)?)),
                    None => None,
                };
                Ok(Value::Expr { expr, of, span })
            }
            _ => Err(self.unexpected(&first)),
        }
    }

    fn action(&self, pair: Pair<Rule>) -> BuildResult<Action> {
        let span = self.span(&pair);
        let doc = self.doc_before(pair.as_span().start());
        let mut children = Children::new(pair);
        let name = self.ident(children.expect(self)?);
        let duration = self.expr(children.expect(self)?)?;
        let role = children.next().map(|p| self.ident(p));
        Ok(Action { name, duration, role, doc, span })
    }

    fn sub_block(&self, pair: Pair<Rule>) -> BuildResult<SubBlock> {
        let span = self.span(&pair);
        let mut children = Children::new(pair);
        let name = self.ident(children.expect(self)?);
        let frame = children.take_rule(Rule::frame_path).map(|p| self.path(p));
        let body = self.block(children.expect(self)?)?;
        Ok(SubBlock { name, frame, body, span })
    }

    fn path(&self, pair: Pair<Rule>) -> Path {
        let span = self.span(&pair);
        Path { segments: Children::new(pair).map(|p| self.ident(p)).collect(), span }
    }

    fn protocol(&self, pair: Pair<Rule>) -> BuildResult<Protocol> {
        let span = self.span(&pair);
        let doc = self.doc_before(pair.as_span().start());
        let mut children = Children::new(pair);
        let name = self.ident(children.expect(self)?);
        let mut params = Vec::new();
        let mut body = None;
        for child in children {
            match child.as_rule() {
                Rule::param => params.push(self.param(child)?),
                Rule::stmt_block => body = Some(self.body(child)?),
                _ => return Err(self.unexpected(&child)),
            }
        }
        let body = body.ok_or_else(|| self.bug(span.end as usize, "a protocol without a body"))?;
        Ok(Protocol { name, params, body, doc, span })
    }

    fn param(&self, pair: Pair<Rule>) -> BuildResult<Param> {
        let span = self.span(&pair);
        let mut children = Children::new(pair);
        let name = self.ident(children.expect(self)?);
        let ty = self.type_expr(children.expect(self)?)?;
        let default = match children.next() {
            Some(e) => Some(self.expr(e)?),
            None => None,
        };
        Ok(Param { name, ty, default, span })
    }

    fn type_expr(&self, pair: Pair<Rule>) -> BuildResult<TypeExpr> {
        let span = self.span(&pair);
        let mut children = Children::new(pair);
        let name = self.ident(children.expect(self)?);
        let mut args = Vec::new();
        let mut frame = None;
        for child in children {
            match child.as_rule() {
                Rule::type_expr => args.push(self.type_expr(child)?),
                Rule::frame_path => frame = Some(self.path(child)),
                _ => return Err(self.unexpected(&child)),
            }
        }
        Ok(TypeExpr { name, args, frame, span })
    }

    /// `script fn ...` with its body, or a `fn ...` signature inside `use "f.rhai" { }`.
    fn script_fn(&self, pair: Pair<Rule>) -> BuildResult<ScriptFn> {
        let span = self.span(&pair);
        let doc = self.doc_before(pair.as_span().start());
        let mut children = Children::new(pair);
        let name = self.ident(children.expect(self)?);
        let mut params = Vec::new();
        for param in Children::new(children.expect(self)?) {
            let span = self.span(&param);
            let mut c = Children::new(param);
            let name = self.ident(c.expect(self)?);
            let ty = self.type_expr(c.expect(self)?)?;
            params.push(ScriptParam { name, ty, span });
        }
        let ret = self.type_expr(children.expect(self)?)?;
        let body = match children.next() {
            Some(body) => {
                let text = Children::new(body).expect(self)?;
                let s = text.as_span();
                Some(ScriptBody { text: text.as_str().to_string(), span: Span::new(self.file, self.base + s.start(), self.base + s.end()) })
            }
            None => None,
        };
        Ok(ScriptFn { name, params, ret, body, doc, span })
    }

    fn body(&self, pair: Pair<Rule>) -> BuildResult<Body> {
        let span = self.span(&pair);
        let stmts = Children::new(pair).map(|s| self.stmt(s)).collect::<BuildResult<Vec<_>>>()?;
        Ok(Body { stmts, span })
    }

    fn stmt(&self, pair: Pair<Rule>) -> BuildResult<Stmt> {
        let span = self.span(&pair);
        let mut children = Children::new(pair);
        let head = children.expect(self)?;
        let head_span = self.span(&head);
        let kind = self.stmt_kind(head)?;
        let mut retry = None;
        let mut recover = None;
        for clause in children {
            match clause.as_rule() {
                Rule::retry_clause => retry = Some(self.expr(Children::new(clause).expect(self)?)?),
                Rule::recover_clause => recover = Some(self.body(Children::new(clause).expect(self)?)?),
                _ => return Err(self.unexpected(&clause)),
            }
        }
        Ok(Stmt { kind, retry, recover, span, head_span })
    }

    fn stmt_kind(&self, pair: Pair<Rule>) -> BuildResult<StmtKind> {
        let rule = pair.as_rule();
        let mut c = Children::new(pair.clone());
        Ok(match rule {
            Rule::let_stmt => {
                let name = self.ident(c.expect(self)?);
                let ty = match c.take_rule(Rule::type_expr) {
                    Some(t) => Some(self.type_expr(t)?),
                    None => None,
                };
                let value = self.rhs(c.expect(self)?)?;
                StmtKind::Let { name, ty, value }
            }
            Rule::goto_stmt => StmtKind::Goto { target: self.expr(c.expect(self)?)? },
            Rule::localize_stmt => {
                let station = self.expr(c.expect(self)?)?;
                let strategy = Children::new(c.expect(self)?).map(|p| self.ident(p)).collect();
                let arm = c.next().map(|p| self.ident(p));
                StmtKind::Localize { station, strategy, arm }
            }
            Rule::pick_stmt => {
                let item = self.item_decl(c.expect(self)?)?;
                let from = self.expr(c.expect(self)?)?;
                let arm = self.ident(c.expect(self)?);
                StmtKind::Pick { item, from, arm }
            }
            Rule::place_stmt => {
                let item = self.ident(c.expect(self)?);
                let at = self.expr(c.expect(self)?)?;
                let arm = self.ident(c.expect(self)?);
                StmtKind::Place { item, at, arm }
            }
            Rule::grip_stmt => {
                let item = match c.take_rule(Rule::item_decl) {
                    Some(i) => Some(self.item_decl(i)?),
                    None => None,
                };
                let arm = self.ident(c.expect(self)?);
                StmtKind::Grip { item, arm }
            }
            Rule::release_stmt => {
                let first = self.ident(c.expect(self)?);
                match c.next() {
                    Some(arm) => StmtKind::Release { item: Some(first), arm: self.ident(arm) },
                    None => StmtKind::Release { item: None, arm: first },
                }
            }
            Rule::move_stmt => {
                let arm = self.ident(c.expect(self)?);
                let to = self.expr(c.expect(self)?)?;
                let speed = match c.next() {
                    Some(s) => Some(self.expr(s)?),
                    None => None,
                };
                StmtKind::Move { arm, to, speed }
            }
            Rule::repeat_stmt => {
                let count = self.expr(c.expect(self)?)?;
                let body = self.body(c.expect(self)?)?;
                StmtKind::Repeat { count, body }
            }
            Rule::repeat_until_stmt => {
                let cond = self.expr(c.expect(self)?)?;
                let body = self.body(c.expect(self)?)?;
                StmtKind::RepeatUntil { cond, body }
            }
            Rule::for_stmt => {
                let head = c.expect(self)?;
                match head.as_rule() {
                    Rule::for_pair => {
                        let mut names = Children::new(head);
                        let index = self.ident(names.expect(self)?);
                        let var = self.ident(names.expect(self)?);
                        let mut enumerated = Children::new(c.expect(self)?);
                        let iter = self.rhs(enumerated.expect(self)?)?;
                        let body = self.body(c.expect(self)?)?;
                        StmtKind::For { var, index: Some(index), iter, body }
                    }
                    _ => {
                        let var = self.ident(head);
                        let iter = c.expect(self)?;
                        if iter.as_rule() == Rule::range {
                            let span = self.span(&iter);
                            let mut parts = Children::new(iter);
                            let start = self.expr(parts.expect(self)?)?;
                            let inclusive = parts.expect(self)?.as_str() == "..=";
                            let end = self.expr(parts.expect(self)?)?;
                            let body = self.body(c.expect(self)?)?;
                            StmtKind::ForRange { var, range: Range { start, end, inclusive, span }, body }
                        } else {
                            let iter = self.rhs(iter)?;
                            let body = self.body(c.expect(self)?)?;
                            StmtKind::For { var, index: None, iter, body }
                        }
                    }
                }
            }
            Rule::if_stmt => {
                let cond = self.expr(c.expect(self)?)?;
                let then = self.body(c.expect(self)?)?;
                let mut branches = vec![(cond, then)];
                let mut else_body = None;
                for part in c {
                    let part_rule = part.as_rule();
                    let mut p = Children::new(part);
                    match part_rule {
                        Rule::else_if => {
                            let cond = self.expr(p.expect(self)?)?;
                            let body = self.body(p.expect(self)?)?;
                            branches.push((cond, body));
                        }
                        Rule::else_block => else_body = Some(self.body(p.expect(self)?)?),
                        _ => return Err(self.bug(self.span(&pair).start as usize, "bad else")),
                    }
                }
                StmtKind::If { branches, else_body }
            }
            Rule::wait_for_stmt => StmtKind::WaitFor { trigger: self.expr(c.expect(self)?)? },
            Rule::wait_stmt => StmtKind::Wait { duration: self.expr(c.expect(self)?)? },
            Rule::log_stmt => StmtKind::Log { args: c.map(|e| self.expr(e)).collect::<BuildResult<Vec<_>>>()? },
            Rule::assert_stmt => {
                let cond = self.expr(c.expect(self)?)?;
                let message = match c.next() {
                    Some(m) => Some(self.expr(m)?),
                    None => None,
                };
                StmtKind::Assert { cond, message }
            }
            Rule::abort_stmt => StmtKind::Abort { message: self.expr(c.expect(self)?)? },
            Rule::scan_expr => StmtKind::Scan(self.scan(pair)?),
            Rule::measure_expr => StmtKind::Measure(self.measure(pair)?),
            Rule::action_stmt => {
                let span = self.span(&pair);
                StmtKind::Action { target: Path { segments: c.map(|p| self.ident(p)).collect(), span } }
            }
            _ => return Err(self.unexpected(&pair)),
        })
    }

    fn rhs(&self, pair: Pair<Rule>) -> BuildResult<Rhs> {
        Ok(match pair.as_rule() {
            Rule::scan_expr => Rhs::Scan(self.scan(pair)?),
            Rule::measure_expr => Rhs::Measure(self.measure(pair)?),
            Rule::expr => Rhs::Expr(self.expr(pair)?),
            _ => return Err(self.unexpected(&pair)),
        })
    }

    fn scan(&self, pair: Pair<Rule>) -> BuildResult<Scan> {
        let span = self.span(&pair);
        let mut c = Children::new(pair);
        let kind = self.ident(c.expect(self)?);
        let zone = self.expr(c.expect(self)?)?;
        let camera = self.ident(c.expect(self)?);
        Ok(Scan { kind, zone, camera, span })
    }

    fn measure(&self, pair: Pair<Rule>) -> BuildResult<Measure> {
        let span = self.span(&pair);
        let mut c = Children::new(pair);
        let source = self.expr(c.expect(self)?)?;
        let frames = self.expr(c.expect(self)?)?;
        let reject = match c.next() {
            Some(r) => Some(self.expr(r)?),
            None => None,
        };
        Ok(Measure { source, frames, reject, span })
    }

    fn item_decl(&self, pair: Pair<Rule>) -> BuildResult<ItemDecl> {
        let mut c = Children::new(pair);
        let name = self.ident(c.expect(self)?);
        let labware = c.next().map(|p| self.ident(p));
        Ok(ItemDecl { name, labware })
    }

    fn string(&self, pair: Pair<Rule>) -> BuildResult<String> {
        let text = Children::new(pair).next().map(|p| p.as_str()).unwrap_or("");
        let mut out = String::with_capacity(text.len());
        let mut chars = text.chars();
        while let Some(c) = chars.next() {
            if c == '\\' {
                match chars.next() {
                    Some('n') => out.push('\n'),
                    Some('t') => out.push('\t'),
                    Some(other) => out.push(other),
                    None => {}
                }
            } else {
                out.push(c);
            }
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use crate::ast::*;
    use crate::span::FileId;

    /// The statements of the one protocol in `body`.
    fn statements(body: &str) -> Vec<StmtKind> {
        let module = crate::parse(FileId(0), &format!("protocol p() {{\n{body}\n}}")).unwrap_or_else(|d| panic!("{}", d.message));
        let Some(Item::Protocol(p)) = module.items.into_iter().next() else { panic!("a protocol") };
        p.body.stmts.into_iter().map(|s| s.kind).collect()
    }

    fn name(expr: &Expr) -> &str {
        match &expr.kind {
            ExprKind::Name(n) | ExprKind::Number(n) => n,
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn abort_takes_its_reason() {
        let [StmtKind::Abort { message }] = &statements("abort \"no tips left\"")[..] else { panic!("one abort") };
        assert_eq!(message.kind, ExprKind::Text("no tips left".into()));
        // A keyword now: not a name.
        assert!(crate::parse(FileId(0), "protocol p() { let abort = 1 }").is_err());
    }

    #[test]
    fn ranges_are_exclusive_or_inclusive() {
        let kinds = statements("for i in 0..n { log i }\nfor j in 1..=3 { }\nfor k in n - 1..n + 1 { }\nfor x in xs { }");
        let [StmtKind::ForRange { var, range, body }, StmtKind::ForRange { range: inclusive, .. }, StmtKind::ForRange { range: sums, .. }, StmtKind::For { index: None, .. }] =
            &kinds[..]
        else {
            panic!("{kinds:?}")
        };
        assert_eq!((var.name.as_str(), name(&range.start), name(&range.end), range.inclusive, body.stmts.len()), ("i", "0", "n", false, 1));
        assert_eq!((name(&inclusive.start), name(&inclusive.end), inclusive.inclusive), ("1", "3", true));
        assert!(matches!(sums.start.kind, ExprKind::Binary { op: BinaryOp::Sub, .. }), "{:?}", sums.start);
        assert!(matches!(sums.end.kind, ExprKind::Binary { op: BinaryOp::Add, .. }), "{:?}", sums.end);
    }

    #[test]
    fn enumerate_binds_an_index_and_an_element() {
        let kinds = statements("for (i, s) in enumerate(stations) { log i, s }\nfor (n, d) in enumerate(scan qr on table with cam) { }");
        let [StmtKind::For { var, index: Some(index), iter: Rhs::Expr(list), .. }, StmtKind::For { iter: Rhs::Scan(_), index: Some(_), .. }] =
            &kinds[..]
        else {
            panic!("{kinds:?}")
        };
        assert_eq!((index.name.as_str(), var.name.as_str(), name(list)), ("i", "s", "stations"));
    }

    #[test]
    fn malformed_loops_are_syntax_errors() {
        for text in [
            "for i in 0.. { }",
            "for i in ..3 { }",
            "for i in 0...3 { }",
            "for (i, s) in stations { }",
            "for (i) in enumerate(xs) { }",
            "for (i, s, t) in enumerate(xs) { }",
            "abort",
        ] {
            let error = crate::parse(FileId(0), &format!("protocol p() {{ {text} }}")).expect_err(text);
            assert_eq!(error.code, "E0001", "{text}");
        }
    }
}
