//! Expressions: the grammar keeps an expression as a flat row of operands and operators; the
//! builder arranges it by precedence climbing, within [`MAX_EXPRESSION_DEPTH`] levels.

use super::*;

/// Binding powers, loosest first. `not` takes a comparison as its operand (`not a == b` is
/// `not (a == b)`), unary minus takes a product's factor (`-a * b` is `(-a) * b`).
const OR: u8 = 1;
const AND: u8 = 2;
const NOT_OPERAND: u8 = 3;
const COMPARE: u8 = 4;
const ADD: u8 = 5;
const MULTIPLY: u8 = 6;
const NEG_OPERAND: u8 = 7;

fn infix(pair: &Pair<Rule>) -> Option<(BinaryOp, u8)> {
    Some(match (pair.as_rule(), pair.as_str()) {
        (Rule::op_or, _) => (BinaryOp::Or, OR),
        (Rule::op_and, _) => (BinaryOp::And, AND),
        (Rule::op_cmp, "==") => (BinaryOp::Eq, COMPARE),
        (Rule::op_cmp, "!=") => (BinaryOp::Ne, COMPARE),
        (Rule::op_cmp, "<") => (BinaryOp::Lt, COMPARE),
        (Rule::op_cmp, "<=") => (BinaryOp::Le, COMPARE),
        (Rule::op_cmp, ">") => (BinaryOp::Gt, COMPARE),
        (Rule::op_cmp, ">=") => (BinaryOp::Ge, COMPARE),
        (Rule::op_add, "+") => (BinaryOp::Add, ADD),
        (Rule::op_add, "-") => (BinaryOp::Sub, ADD),
        (Rule::op_mul, "*") => (BinaryOp::Mul, MULTIPLY),
        (Rule::op_mul, "/") => (BinaryOp::Div, MULTIPLY),
        _ => return None,
    })
}

/// The flat children of an `expr`, consumed left to right.
struct Row<'i> {
    tokens: Vec<Pair<'i, Rule>>,
    next: usize,
}

impl<'i> Row<'i> {
    fn peek(&self) -> Option<&Pair<'i, Rule>> {
        self.tokens.get(self.next)
    }

    fn take(&mut self, builder: &Builder) -> BuildResult<Pair<'i, Rule>> {
        let token = self.tokens.get(self.next).cloned().ok_or_else(|| builder.bug(0, "an expression ended early"))?;
        self.next += 1;
        Ok(token)
    }
}

impl Builder<'_> {
    /// An expression: its flat row of operands and operators, arranged by precedence.
    pub(super) fn expr(&self, pair: Pair<Rule>) -> BuildResult<Expr> {
        if pair.as_rule() != Rule::expr {
            return self.primary(pair);
        }
        let tokens: Vec<Pair<Rule>> = Children::new(pair.clone()).collect();
        // Each operator and postfix operator adds at most one level to the tree.
        let levels = tokens
            .iter()
            .filter(|t| {
                matches!(
                    t.as_rule(),
                    Rule::op_or
                        | Rule::op_and
                        | Rule::op_not
                        | Rule::op_cmp
                        | Rule::op_add
                        | Rule::op_mul
                        | Rule::op_neg
                        | Rule::member
                        | Rule::index
                        | Rule::call
                        | Rule::frame_suffix
                )
            })
            .count();
        let _depth = self.descend(levels + 1, &pair)?;
        let mut row = Row { tokens, next: 0 };
        let expr = self.climb(&mut row, 0)?;
        if let Some(extra) = row.peek() {
            return Err(self.unexpected(extra));
        }
        Ok(expr)
    }

    /// Precedence climbing over the row: parses everything that binds tighter than `min`.
    fn climb(&self, row: &mut Row, min: u8) -> BuildResult<Expr> {
        let mut lhs = match row.peek().map(|p| p.as_rule()) {
            Some(Rule::op_not) => {
                let op = row.take(self)?;
                let operand = self.climb(row, NOT_OPERAND)?;
                let span = self.span(&op).to(operand.span);
                Expr { kind: ExprKind::Unary { op: UnaryOp::Not, operand: Box::new(operand) }, span }
            }
            Some(Rule::op_neg) => {
                let op = row.take(self)?;
                let operand = self.climb(row, NEG_OPERAND)?;
                let span = self.span(&op).to(operand.span);
                Expr { kind: ExprKind::Unary { op: UnaryOp::Neg, operand: Box::new(operand) }, span }
            }
            _ => self.operand(row)?,
        };
        while let Some(op_pair) = row.peek() {
            let Some((op, power)) = infix(op_pair) else { break };
            if power < min {
                break;
            }
            row.take(self)?;
            // Left-associative: the right side binds strictly tighter.
            let rhs = self.climb(row, power + 1)?;
            let span = lhs.span.to(rhs.span);
            lhs = Expr { kind: ExprKind::Binary { op, lhs: Box::new(lhs), rhs: Box::new(rhs) }, span };
        }
        Ok(lhs)
    }

    /// A primary with its postfix operators: `.member`, `[index]`, `(args)`, `in FRAME`.
    fn operand(&self, row: &mut Row) -> BuildResult<Expr> {
        let first = row.take(self)?;
        let mut expr = self.primary(first)?;
        while let Some(op) = row.peek() {
            let rule = op.as_rule();
            if !matches!(rule, Rule::member | Rule::index | Rule::call | Rule::frame_suffix) {
                break;
            }
            let op = row.take(self)?;
            let span = expr.span.to(self.span(&op));
            let kind = match rule {
                Rule::member => ExprKind::Member { base: Box::new(expr), name: self.ident(Children::new(op).expect(self)?) },
                Rule::index => ExprKind::Index { base: Box::new(expr), index: Box::new(self.expr(Children::new(op).expect(self)?)?) },
                Rule::call => {
                    let mut args = Vec::new();
                    for arg in Children::new(op) {
                        let mut parts = Children::new(arg);
                        let first = parts.expect(self)?;
                        let arg = if first.as_rule() == Rule::raw_ident {
                            Arg { name: Some(self.ident(first)), value: self.expr(parts.expect(self)?)? }
                        } else {
                            Arg { name: None, value: self.expr(first)? }
                        };
                        args.push(arg);
                    }
                    ExprKind::Call { callee: Box::new(expr), args }
                }
                _ => ExprKind::InFrame { value: Box::new(expr), frame: self.path(Children::new(op).expect(self)?) },
            };
            expr = Expr { kind, span };
        }
        Ok(expr)
    }

    pub(super) fn primary(&self, pair: Pair<Rule>) -> BuildResult<Expr> {
        let span = self.span(&pair);
        let kind = match pair.as_rule() {
            Rule::number => ExprKind::Number(pair.as_str().to_string()),
            Rule::quantity => {
                let mut c = Children::new(pair);
                let value = c.expect(self)?.as_str().to_string();
                let unit = self.ident(c.expect(self)?);
                ExprKind::Quantity { value, unit }
            }
            Rule::string => ExprKind::Text(self.string(pair)?),
            Rule::boolean => ExprKind::Bool(pair.as_str() == "true"),
            Rule::ident => ExprKind::Name(pair.as_str().to_string()),
            Rule::list => ExprKind::List(Children::new(pair).map(|e| self.expr(e)).collect::<BuildResult<Vec<_>>>()?),
            Rule::tuple => {
                let mut c = Children::new(pair);
                let items = Children::new(c.expect(self)?).map(|e| self.expr(e)).collect::<BuildResult<Vec<_>>>()?;
                let unit = c.next().map(|u| self.ident(u));
                if items.len() == 1 && unit.is_none() {
                    // Grouping: `(a + b)`. The span widens to the parentheses.
                    let mut inner = items.into_iter().next().ok_or_else(|| self.bug(0, "empty group"))?;
                    inner.span = span;
                    return Ok(inner);
                }
                ExprKind::Tuple { items, unit }
            }
            Rule::expr => return self.expr(pair),
            _ => return Err(self.unexpected(&pair)),
        };
        Ok(Expr { kind, span })
    }
}
