//! Finding nodes in the typed tree: the expression under a cursor, the name under it and what it
//! names, every expression, every name.

use super::*;
use crate::symbols::Reference;
use labflow_grammar::FileId;

/// Whether a span covers an offset of a file (its end included, as a cursor after a name is on
/// it).
fn at(span: Span, file: FileId, offset: usize) -> bool {
    span.file == file && span.contains(offset)
}

impl Tree {
    /// The innermost expression at a byte offset of a file: a protocol's or a declaration's.
    pub fn expr_at(&self, file: FileId, offset: usize) -> Option<&Expr> {
        self.protocols.iter().find_map(|p| p.node_at(file, offset)).or_else(|| self.decls.iter().find_map(|d| d.node_at(file, offset)))
    }

    /// The name at a byte offset of a file, in an expression or not: where it is written, and
    /// what it names.
    pub fn def_at(&self, file: FileId, offset: usize) -> Option<(Span, Def)> {
        if let Some(found) = self.expr_at(file, offset).and_then(|e| e.def_at(file, offset)) {
            return Some(found);
        }
        let mut found = None;
        self.each_use(&mut |u| {
            if found.is_none() && at(u.ident.span, file, offset) {
                found = Some((u.ident.span, u.def));
            }
        });
        found
    }

    /// Every name of the program that resolved, with the declaration it names, sorted by where
    /// it is written: the uses that find-references lists.
    pub fn references(&self) -> Vec<Reference> {
        let mut out = Vec::new();
        let mut push = |use_span: Span, def: Def| out.push(Reference { use_span, def_span: def.span });
        for expr in self.protocols.iter().flat_map(|p| p.exprs()).chain(self.decls.iter().flat_map(|d| d.all_exprs())) {
            if let Some((span, def)) = expr.own_def() {
                push(span, def);
            }
        }
        self.each_use(&mut |u| push(u.ident.span, u.def));
        out.sort_by_key(|r| (r.use_span.file, r.use_span.start));
        out.dedup();
        out
    }

    /// Every name written outside an expression.
    fn each_use(&self, f: &mut dyn FnMut(&Use)) {
        for protocol in &self.protocols {
            protocol.params.iter().flat_map(|p| &p.names).for_each(&mut *f);
            protocol.body.each_use(f);
        }
        self.decls.iter().flat_map(|d| &d.names).for_each(&mut *f);
        self.imports.iter().for_each(f);
    }
}

impl Decl {
    fn node_at(&self, file: FileId, offset: usize) -> Option<&Expr> {
        if !at(self.span, file, offset) {
            return None;
        }
        self.exprs.iter().find_map(|e| e.node_at(file, offset))
    }

    /// Every expression of the declaration, outermost first, in source order.
    pub fn all_exprs(&self) -> Vec<&Expr> {
        let mut out = Vec::new();
        for expr in &self.exprs {
            expr.collect(&mut out);
        }
        out
    }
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
            ExprKind::Literal | ExprKind::Name { .. } => None,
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

    /// The name this expression itself writes, and what it names: a name's, a called script
    /// function's, the first name of a frame path.
    fn own_def(&self) -> Option<(Span, Def)> {
        match &self.kind {
            ExprKind::Name { def, .. } => def.map(|d| (self.span, d)),
            ExprKind::Call { function, def, .. } => def.map(|d| (function.span, d)),
            ExprKind::InFrame { frame, .. } => frame.def.zip(frame.path.segments.first()).map(|(d, s)| (s.span, d)),
            _ => None,
        }
    }

    /// The name of this expression at a byte offset, and what it names.
    fn def_at(&self, file: FileId, offset: usize) -> Option<(Span, Def)> {
        self.own_def().filter(|(span, _)| at(*span, file, offset))
    }

    fn collect<'a>(&'a self, out: &mut Vec<&'a Expr>) {
        out.push(self);
        match &self.kind {
            ExprKind::Literal | ExprKind::Name { .. } => {}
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

impl Protocol {
    /// The innermost expression at a byte offset of the protocol's file, for editors.
    pub fn node_at(&self, file: FileId, offset: usize) -> Option<&Expr> {
        if !at(self.span, file, offset) {
            return None;
        }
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

    fn each_use(&self, f: &mut dyn FnMut(&Use)) {
        for stmt in &self.stmts {
            stmt.names.iter().for_each(&mut *f);
            for body in stmt.parts().1 {
                body.each_use(f);
            }
        }
    }
}

impl Stmt {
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
