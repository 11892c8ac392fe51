//! The formatter: one canonical layout for every file, keeping every comment.
//!
//! The tree is printed afresh: two-space indents, one statement or entry per line, spaces around
//! binary operators, parentheses only where precedence needs them. A block of a few short
//! fields without comments prints on one line when it fits in [`WIDTH`] columns. Comments are
//! taken from the source by position: those before a node print on their own lines before it,
//! one on the same line after a node stays there. A single blank line between two statements,
//! entries or items is kept; more collapse to one.

use crate::ast::*;
use crate::lexer::{self, TokenKind};
use crate::lines::{self, LineEnding};
use crate::span::FileId;
use crate::visit::Visitor;
use crate::Diagnostic;

/// Lines are kept within this width where a layout choice exists.
pub const WIDTH: usize = 100;

/// Formats a file, or returns its syntax error (with spans into `source`).
///
/// The result keeps the file's line ending (that of its first line break: `\n`, `\r\n` or a
/// lone `\r`; `\n` when it has none), written for every line break, inside comments and script
/// bodies too; and a byte-order mark the file starts with.
pub fn format(source: &str) -> Result<String, Box<Diagnostic>> {
    let ending = LineEnding::of(source);
    // A lone `\r` becomes `\n` in place, so the spans of this parse are spans of `source`.
    let text = lines::lone_cr_to_lf(source);
    let mut formatted = ending.apply(&format_lf(&text)?);
    if source.starts_with(lines::BOM) {
        formatted.insert(0, lines::BOM);
    }
    Ok(formatted)
}

/// The canonical layout with `\n` line breaks (script bodies and block comments keep theirs).
fn format_lf(source: &str) -> Result<String, Box<Diagnostic>> {
    let module = crate::parse(FileId(0), source)?;
    // Script bodies are Rhai, printed verbatim with their comments.
    let comments = comments(source, &script_bodies(&module));
    let mut printer = Printer { source, comments, next_comment: 0, out: String::new(), indent: 0 };
    printer.module(&module);
    Ok(printer.finish())
}

/// The byte ranges of the module's script bodies, in order.
pub fn script_bodies(module: &Module) -> Vec<(usize, usize)> {
    struct Bodies(Vec<(usize, usize)>);
    impl Visitor<'_> for Bodies {
        fn visit_script_fn(&mut self, script: &ScriptFn) {
            if let Some(body) = &script.body {
                self.0.push((body.span.start as usize, body.span.end as usize));
            }
        }
    }
    let mut bodies = Bodies(Vec::new());
    bodies.visit_module(module);
    bodies.0.sort_unstable();
    bodies.0
}

#[derive(Clone, Debug)]
struct Comment {
    start: usize,
    text: String,
}

/// Every comment in the source, in order, as the lexer finds them (with the grammar's rules:
/// texts are skipped, `//` runs to the end of the line, `/* */` does not nest). The `verbatim`
/// ranges (script bodies, sorted) are not Lab and are skipped.
fn comments(source: &str, verbatim: &[(usize, usize)]) -> Vec<Comment> {
    lexer::lex_outside(source, verbatim)
        .into_iter()
        .filter_map(|token| match token.kind {
            TokenKind::LineComment { .. } => Some(Comment { start: token.start, text: token.text(source).trim_end().to_string() }),
            TokenKind::BlockComment { .. } => Some(Comment { start: token.start, text: token.text(source).to_string() }),
            TokenKind::Text { .. } | TokenKind::Number | TokenKind::Word | TokenKind::Unit | TokenKind::Operator | TokenKind::Punct => None,
        })
        .collect()
}

struct Printer<'s> {
    source: &'s str,
    comments: Vec<Comment>,
    next_comment: usize,
    out: String,
    indent: usize,
}

impl Printer<'_> {
    fn finish(mut self) -> String {
        self.flush_comments(usize::MAX);
        let mut text = self.out.trim_end().to_string();
        text.push('\n');
        text
    }

    fn line(&mut self, text: &str) {
        if text.is_empty() {
            self.out.push('\n');
            return;
        }
        for _ in 0..self.indent {
            self.out.push_str("  ");
        }
        self.out.push_str(text);
        self.out.push('\n');
    }

    /// Ends the last line with a trailing comment if one starts on the line where `end` is.
    fn trailing(&mut self, end: usize) {
        let Some(comment) = self.comments.get(self.next_comment) else { return };
        let between = self.source.get(end..comment.start).unwrap_or("\n");
        if lines::has_break(between) || !between.trim().is_empty() {
            return;
        }
        let text = comment.text.clone();
        self.next_comment += 1;
        if self.out.ends_with('\n') {
            self.out.pop();
        }
        self.out.push_str("  ");
        self.out.push_str(&text);
        self.out.push('\n');
    }

    /// Prints the comments that start before `offset`, each on its own line, keeping a blank line
    /// that separated them from what came before.
    fn flush_comments(&mut self, offset: usize) {
        while let Some(comment) = self.comments.get(self.next_comment) {
            if comment.start >= offset {
                break;
            }
            let comment = comment.clone();
            self.next_comment += 1;
            if self.blank_before(comment.start) {
                self.blank();
            }
            for (i, line) in lines::split(&comment.text).enumerate() {
                let line = if i == 0 { line.to_string() } else { format!(" {}", line.trim()) };
                self.line(&line);
            }
        }
    }

    /// A blank line unless there already is one (or nothing yet).
    fn blank(&mut self) {
        if !self.out.is_empty() && !self.out.ends_with("\n\n") && !self.out.ends_with("{\n") {
            self.out.push('\n');
        }
    }

    /// Whether the source has a blank line right before `offset` (after the previous token).
    fn blank_before(&self, offset: usize) -> bool {
        let before = self.source.get(..offset).unwrap_or("");
        let gap_start = before.trim_end().len();
        lines::count_breaks(&before[gap_start..]) >= 2
    }

    /// Before a node: its comments, and the blank line the source had before it.
    fn open_node(&mut self, start: usize) {
        let first = self.next_comment;
        let has_comments = self.comments.get(first).is_some_and(|c| c.start < start);
        let blank_first = if has_comments { self.blank_before(self.comments[first].start) } else { self.blank_before(start) };
        if blank_first {
            self.blank();
        }
        self.flush_comments(start);
        if has_comments && self.blank_before(start) {
            self.blank();
        }
    }

    fn has_comments_in(&self, start: usize, end: usize) -> bool {
        self.comments[self.next_comment..].iter().any(|c| c.start >= start && c.start < end)
    }

    // --- items ------------------------------------------------------------------------------

    fn module(&mut self, module: &Module) {
        let mut previous: Option<&Item> = None;
        for item in &module.items {
            let start = item_span(item).start as usize;
            // Blocks stand apart from what comes before them.
            if let Some(prev) = previous {
                let both_uses = matches!((prev, item), (Item::Use(_), Item::Use(_)));
                if !both_uses && !self.blank_before_comments(start) {
                    self.blank();
                }
            }
            self.open_node(start);
            match item {
                Item::Use(u) => self.use_decl(u),
                Item::Lab(lab) => self.lab(lab),
                Item::Protocol(p) => self.protocol(p),
                Item::Decl(d) => self.decl(d),
                Item::Script(f) => self.script_fn(f),
            }
            self.trailing(item_span(item).end as usize);
            previous = Some(item);
        }
    }

    /// Whether the source leaves a blank line before `start` or before the comments above it.
    fn blank_before_comments(&self, start: usize) -> bool {
        match self.comments.get(self.next_comment) {
            Some(c) if c.start < start => self.blank_before(c.start),
            _ => self.blank_before(start),
        }
    }

    fn use_decl(&mut self, u: &Use) {
        let text = match &u.target {
            UseTarget::File { path, .. } => format!("use {}", quote(path)),
            UseTarget::Path { segments, tail } => {
                let path: Vec<&str> = segments.iter().map(|s| s.name.as_str()).collect();
                let mut text = format!("use {}", path.join("::"));
                match tail {
                    UseTail::Single => {}
                    UseTail::All(_) => text.push_str("::*"),
                    UseTail::Group(names) => {
                        let names: Vec<&str> = names.iter().map(|n| n.name.as_str()).collect();
                        text.push_str(&format!("::{{{}}}", names.join(", ")));
                    }
                }
                text
            }
        };
        if u.functions.is_empty() {
            self.line(&text);
            return;
        }
        self.line(&format!("{text} {{"));
        self.indent += 1;
        for f in &u.functions {
            self.open_node(f.span.start as usize);
            self.line(&script_signature("fn", f));
            self.trailing(f.span.end as usize);
        }
        self.flush_comments(u.span.end as usize);
        self.indent -= 1;
        self.line("}");
    }

    /// The signature as written, and the Rhai body exactly as in the source.
    fn script_fn(&mut self, f: &ScriptFn) {
        let head = script_signature("script fn", f);
        match &f.body {
            Some(body) => self.line(&format!("{head} {{{}}}", body.text)),
            None => self.line(&head),
        }
    }

    fn lab(&mut self, lab: &Lab) {
        self.line(&format!("lab {} {{", lab.name.name));
        self.indent += 1;
        for (i, decl) in lab.decls.iter().enumerate() {
            if i > 0 && self.is_multiline_decl(&lab.decls[i - 1]) && !self.blank_before_comments(decl.span.start as usize) {
                self.blank();
            }
            self.open_node(decl.span.start as usize);
            self.decl(decl);
            self.trailing(decl.span.end as usize);
        }
        self.flush_comments(lab.span.end as usize);
        self.indent -= 1;
        self.line("}");
    }

    fn is_multiline_decl(&self, decl: &Decl) -> bool {
        self.inline_block(&decl.body).is_none()
    }

    fn decl(&mut self, decl: &Decl) {
        let mut head = format!("{} {}", decl.kind.name, decl.name.name);
        if let Some(model) = &decl.model {
            head.push_str(&format!(": {}", model.name));
        }
        self.block(&head, &decl.body);
    }

    /// A block on one line, if it is simple and short enough.
    fn inline_block(&self, block: &Block) -> Option<String> {
        if block.entries.is_empty() {
            return Some("{ }".to_string());
        }
        if block.entries.len() > 4 || self.has_comments_in(block.span.start as usize, block.span.end as usize) {
            return None;
        }
        let mut parts = Vec::new();
        for entry in &block.entries {
            match entry {
                Entry::Field(field) if field.values.len() == 1 => parts.push(self.field_text(field)?),
                _ => return None,
            }
        }
        let text = format!("{{ {} }}", parts.join(", "));
        (!text.contains('\n')).then_some(text)
    }

    fn block(&mut self, head: &str, block: &Block) {
        if let Some(inline) = self.inline_block(block) {
            let line = format!("{head} {inline}");
            if self.indent * 2 + line.len() <= WIDTH {
                self.line(&line);
                return;
            }
        }
        self.line(&format!("{head} {{"));
        self.indent += 1;
        for entry in &block.entries {
            let span = entry_span(entry);
            self.open_node(span.start as usize);
            match entry {
                Entry::Field(field) => match self.field_text(field) {
                    Some(text) => self.line(&text),
                    None => self.field_block(field),
                },
                Entry::Action(action) => {
                    let mut text = format!("action {} takes {}", action.name.name, self.expr(&action.duration, 0));
                    if let Some(role) = &action.role {
                        text.push_str(&format!(" as {}", role.name));
                    }
                    self.line(&text);
                }
                Entry::Sub(sub) => {
                    let mut head = sub.name.name.clone();
                    if let Some(frame) = &sub.frame {
                        head.push_str(&format!(" in {}", frame.display()));
                    }
                    self.block_multiline(&head, &sub.body);
                }
            }
            self.trailing(span.end as usize);
        }
        self.flush_comments(block.span.end as usize);
        self.indent -= 1;
        self.line("}");
    }

    /// A block that always takes one line per entry (touch points read best that way).
    fn block_multiline(&mut self, head: &str, block: &Block) {
        self.line(&format!("{head} {{"));
        self.indent += 1;
        for entry in &block.entries {
            let span = entry_span(entry);
            self.open_node(span.start as usize);
            if let Entry::Field(field) = entry {
                match self.field_text(field) {
                    Some(text) => self.line(&text),
                    None => self.field_block(field),
                }
            }
            self.trailing(span.end as usize);
        }
        self.flush_comments(block.span.end as usize);
        self.indent -= 1;
        self.line("}");
    }

    /// A field whose value is a block that does not fit on one line.
    fn field_block(&mut self, field: &Field) {
        if let Some(Value::Struct { kind, body, .. }) = field.values.first() {
            let head = format!("{}: {}", field.key.display_source(), kind.name);
            self.block(&head, body);
        }
    }

    /// `key: value[, value]` on one line, or `None` for a block value that needs several.
    fn field_text(&self, field: &Field) -> Option<String> {
        let mut values = Vec::new();
        for value in &field.values {
            values.push(match value {
                Value::Expr { expr, of, .. } => {
                    let mut text = self.expr(expr, 0);
                    if let Some(of) = of {
                        text.push_str(&format!(" of {}", of.name));
                    }
                    text
                }
                Value::Struct { kind, body, .. } => format!("{} {}", kind.name, self.inline_block(body)?),
            });
        }
        Some(format!("{}: {}", field.key.display_source(), values.join(", ")))
    }

    fn protocol(&mut self, protocol: &Protocol) {
        let params: Vec<String> = protocol
            .params
            .iter()
            .map(|p| {
                let mut text = format!("{}: {}", p.name.name, type_text(&p.ty));
                if let Some(default) = &p.default {
                    text.push_str(&format!(" = {}", self.expr(default, 0)));
                }
                text
            })
            .collect();
        self.line(&format!("protocol {}({}) {{", protocol.name.name, params.join(", ")));
        self.body_contents(&protocol.body);
        self.line("}");
    }

    // --- statements -------------------------------------------------------------------------

    fn body_contents(&mut self, body: &Body) {
        self.indent += 1;
        for stmt in &body.stmts {
            self.open_node(stmt.span.start as usize);
            self.stmt(stmt);
            self.trailing(stmt.span.end as usize);
        }
        self.flush_comments(body.span.end as usize);
        self.indent -= 1;
    }

    /// `head {`, the body, and the closing line (which handlers may extend).
    fn nested(&mut self, head: &str, body: &Body) -> String {
        self.line(&format!("{head} {{"));
        self.body_contents(body);
        "}".to_string()
    }

    fn stmt(&mut self, stmt: &Stmt) {
        let retry = stmt.retry.as_ref().map(|r| format!(" on failure retry {}", self.expr(r, 0))).unwrap_or_default();
        // The line the statement ends on: all of a simple statement, or the `}` that closes the
        // last body of a compound one. Handlers go on it.
        let last_line = match &stmt.kind {
            StmtKind::Repeat { count, body } => self.nested(&format!("repeat {}", self.expr(count, 0)), body),
            StmtKind::RepeatUntil { cond, body } => self.nested(&format!("repeat until {}", self.expr(cond, 0)), body),
            StmtKind::For { var, index: None, iter, body } => self.nested(&format!("for {} in {}", var.name, self.rhs(iter)), body),
            StmtKind::For { var, index: Some(index), iter, body } => {
                self.nested(&format!("for ({}, {}) in enumerate({})", index.name, var.name, self.rhs(iter)), body)
            }
            StmtKind::ForRange { var, range, body } => {
                let op = if range.inclusive { "..=" } else { ".." };
                self.nested(&format!("for {} in {}{op}{}", var.name, self.expr(&range.start, 0), self.expr(&range.end, 0)), body)
            }
            StmtKind::If { branches, else_body } => {
                let mut closing = String::new();
                for (i, (cond, body)) in branches.iter().enumerate() {
                    let head =
                        if i == 0 { format!("if {}", self.expr(cond, 0)) } else { format!("{closing} else if {}", self.expr(cond, 0)) };
                    closing = self.nested(&head, body);
                }
                if let Some(body) = else_body {
                    closing = self.nested(&format!("{closing} else"), body);
                }
                closing
            }
            StmtKind::Let { name, ty, value } => {
                let ty = ty.as_ref().map(|t| format!(": {}", type_text(t))).unwrap_or_default();
                format!("let {}{ty} = {}", name.name, self.rhs(value))
            }
            StmtKind::Goto { target } => format!("goto {}", self.expr(target, 0)),
            StmtKind::Localize { station, strategy, arm } => {
                let strategy: Vec<&str> = strategy.iter().map(|s| s.name.as_str()).collect();
                let arm = arm.as_ref().map(|a| format!(" with {}", a.name)).unwrap_or_default();
                format!("localize {} using {}{arm}", self.expr(station, 0), strategy.join(" + "))
            }
            StmtKind::Pick { item, from, arm } => format!("pick {} from {} with {}", item_text(item), self.expr(from, 0), arm.name),
            StmtKind::Place { item, at, arm } => format!("place {} at {} with {}", item.name, self.expr(at, 0), arm.name),
            StmtKind::Grip { item, arm } => match item {
                Some(item) => format!("grip {} with {}", item_text(item), arm.name),
                None => format!("grip with {}", arm.name),
            },
            StmtKind::Release { item, arm } => match item {
                Some(item) => format!("release {} with {}", item.name, arm.name),
                None => format!("release with {}", arm.name),
            },
            StmtKind::Move { arm, to, speed } => {
                let speed = speed.as_ref().map(|s| format!(" speed {}", self.expr(s, 0))).unwrap_or_default();
                format!("move {} to {}{speed}", arm.name, self.expr(to, 0))
            }
            StmtKind::Wait { duration } => format!("wait {}", self.expr(duration, 0)),
            StmtKind::WaitFor { trigger } => format!("wait for {}", self.expr(trigger, 0)),
            StmtKind::Abort { message } => format!("abort {}", self.expr(message, 0)),
            StmtKind::Log { args } => {
                let args: Vec<String> = args.iter().map(|a| self.expr(a, 0)).collect();
                format!("log {}", args.join(", "))
            }
            StmtKind::Assert { cond, message } => match message {
                Some(m) => format!("assert {}, {}", self.expr(cond, 0), self.expr(m, 0)),
                None => format!("assert {}", self.expr(cond, 0)),
            },
            StmtKind::Scan(scan) => self.scan(scan),
            StmtKind::Measure(m) => self.measure(m),
            StmtKind::Action { target } => target.display(),
        };
        let head_line = format!("{last_line}{retry}");
        match &stmt.recover {
            Some(recover) => {
                self.line(&format!("{head_line} recover {{"));
                self.body_contents(recover);
                self.line("}");
            }
            None => self.line(&head_line),
        }
    }

    fn rhs(&self, rhs: &Rhs) -> String {
        match rhs {
            Rhs::Expr(e) => self.expr(e, 0),
            Rhs::Scan(s) => self.scan(s),
            Rhs::Measure(m) => self.measure(m),
        }
    }

    fn scan(&self, scan: &Scan) -> String {
        format!("scan {} on {} with {}", scan.kind.name, self.expr(&scan.zone, 0), scan.camera.name)
    }

    fn measure(&self, m: &Measure) -> String {
        let reject = m.reject.as_ref().map(|r| format!(" reject {}", self.expr(r, 0))).unwrap_or_default();
        format!("measure {} over {} frames{reject}", self.expr(&m.source, 0), self.expr(&m.frames, 0))
    }

    // --- expressions ------------------------------------------------------------------------

    /// An expression whose surroundings bind with power `outer`: parenthesized if it binds looser.
    fn expr(&self, expr: &Expr, outer: u8) -> String {
        let (text, power) = match &expr.kind {
            ExprKind::Number(n) => (n.clone(), ATOM),
            ExprKind::Quantity { value, unit } => (format!("{value} {}", unit.name), ATOM),
            ExprKind::Text(t) => (quote(t), ATOM),
            ExprKind::Bool(b) => (b.to_string(), ATOM),
            ExprKind::Name(n) => (n.clone(), ATOM),
            ExprKind::Member { base, name } => (format!("{}.{}", self.expr(base, POSTFIX), name.name), POSTFIX),
            ExprKind::Index { base, index } => (format!("{}[{}]", self.expr(base, POSTFIX), self.expr(index, 0)), POSTFIX),
            ExprKind::Call { callee, args } => {
                let args: Vec<String> = args
                    .iter()
                    .map(|a| match &a.name {
                        Some(name) => format!("{}: {}", name.name, self.expr(&a.value, 0)),
                        None => self.expr(&a.value, 0),
                    })
                    .collect();
                (format!("{}({})", self.expr(callee, POSTFIX), args.join(", ")), POSTFIX)
            }
            ExprKind::List(items) => {
                let items: Vec<String> = items.iter().map(|i| self.expr(i, 0)).collect();
                (format!("[{}]", items.join(", ")), ATOM)
            }
            ExprKind::Tuple { items, unit } => {
                let items: Vec<String> = items.iter().map(|i| self.expr(i, 0)).collect();
                let unit = unit.as_ref().map(|u| format!(" {}", u.name)).unwrap_or_default();
                (format!("({}){unit}", items.join(", ")), ATOM)
            }
            ExprKind::Unary { op: UnaryOp::Neg, operand } => (format!("-{}", self.expr(operand, NEG)), NEG),
            ExprKind::Unary { op: UnaryOp::Not, operand } => (format!("not {}", self.expr(operand, NOT)), NOT),
            ExprKind::Binary { op, lhs, rhs } => {
                let power = binary_power(*op);
                // Left-associative: the right operand must bind tighter.
                (format!("{} {} {}", self.expr(lhs, power), op.symbol(), self.expr(rhs, power + 1)), power)
            }
            ExprKind::InFrame { value, frame } => (format!("{} in {}", self.expr(value, POSTFIX), frame.display()), POSTFIX),
        };
        if power < outer {
            format!("({text})")
        } else {
            text
        }
    }
}

// Binding powers, as the parser's (see `parser.rs`): loosest first.
const NOT: u8 = 3;
const NEG: u8 = 7;
const POSTFIX: u8 = 8;
const ATOM: u8 = 9;

fn binary_power(op: BinaryOp) -> u8 {
    match op {
        BinaryOp::Or => 1,
        BinaryOp::And => 2,
        BinaryOp::Eq | BinaryOp::Ne | BinaryOp::Lt | BinaryOp::Le | BinaryOp::Gt | BinaryOp::Ge => 4,
        BinaryOp::Add | BinaryOp::Sub => 5,
        BinaryOp::Mul | BinaryOp::Div => 6,
    }
}

fn item_span(item: &Item) -> crate::Span {
    match item {
        Item::Use(u) => u.span,
        Item::Lab(l) => l.span,
        Item::Protocol(p) => p.span,
        Item::Decl(d) => d.span,
        Item::Script(f) => f.span,
    }
}

fn script_signature(keyword: &str, f: &ScriptFn) -> String {
    let params: Vec<String> = f.params.iter().map(|p| format!("{}: {}", p.name.name, type_text(&p.ty))).collect();
    format!("{keyword} {}({}) -> {}", f.name.name, params.join(", "), type_text(&f.ret))
}

fn entry_span(entry: &Entry) -> crate::Span {
    match entry {
        Entry::Field(f) => f.span,
        Entry::Action(a) => a.span,
        Entry::Sub(s) => s.span,
    }
}

fn type_text(ty: &TypeExpr) -> String {
    let mut text = ty.name.name.clone();
    if !ty.args.is_empty() {
        let args: Vec<String> = ty.args.iter().map(type_text).collect();
        text = format!("{text}<{}>", args.join(", "));
    }
    if let Some(frame) = &ty.frame {
        text = format!("{text} in {}", frame.display());
    }
    text
}

fn item_text(item: &ItemDecl) -> String {
    match &item.labware {
        Some(l) => format!("{}: {}", item.name.name, l.name),
        None => item.name.name.clone(),
    }
}

/// A text literal as the grammar reads it back.
pub fn quote(text: &str) -> String {
    let mut out = String::with_capacity(text.len() + 2);
    out.push('"');
    for c in text.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            '\t' => out.push_str("\\t"),
            c => out.push(c),
        }
    }
    out.push('"');
    out
}
