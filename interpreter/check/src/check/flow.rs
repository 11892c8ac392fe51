//! Flow: statements and blocks, branches that join, loops to their fixed point (or followed
//! iteration by iteration when the count or list is known), failure states into `recover` and
//! `retry`, dead branches, and the run's step bound.

use super::*;

impl Checker<'_> {
    pub(super) fn block(&mut self, body: &Body, state: State) -> State {
        self.scopes.push(HashMap::new());
        let mut state = state;
        let mut reported = false;
        for (i, stmt) in body.stmts.iter().enumerate() {
            let reachable = !state.is_unreachable();
            state = self.stmt(stmt, state);
            // Every path through this statement ends in it (an `abort`, or branches that all
            // abort): what follows in the block never runs. Still checked, from no state.
            if reachable && state.is_unreachable() && !reported {
                if let (Some(next), Some(last)) = (body.stmts.get(i + 1), body.stmts.last()) {
                    reported = true;
                    self.diagnostics.push(
                        Diagnostic::warning(
                            "W0706",
                            "this code never runs: the run stops before it",
                            next.span.to(last.span),
                            "unreachable",
                        )
                        .with_label(stmt.head_span, "every path ends here")
                        .with_hint("remove it, or leave a path that does not end in `abort`"),
                    );
                }
            }
        }
        self.scopes.pop();
        state
    }

    /// A block run with extra bindings (loop variables).
    pub(super) fn block_with(&mut self, body: &Body, state: State, vars: &[(&Ident, Typed)]) -> State {
        self.scopes.push(HashMap::new());
        for (var, typed) in vars {
            self.bind(var, typed.clone(), false);
        }
        let out = self.block(body, state);
        self.scopes.pop();
        out
    }

    /// Registers a step that can fail: warns when nothing handles the failure, and records the
    /// state the failure leaves for the handlers that will see it.
    pub(super) fn may_fail(&mut self, step: &str, span: Span, failure_state: State) {
        // A step no run reaches (after an `abort`) fails on no run either.
        if failure_state.is_unreachable() {
            return;
        }
        match self.collectors.last_mut() {
            Some(collector) => join_into(collector, failure_state),
            None => self.diagnostics.push(
                Diagnostic::warning(
                    "W0601",
                    format!("if this `{step}` fails ({}), nothing handles it", failure_words(step)),
                    span,
                    "the run stops here safely, every device stopped",
                )
                .with_hint("add `on failure retry N` or `recover { ... }` to this step or to a block around it"),
            ),
        }
    }

    /// A block that never runs (a branch a constant condition never takes, `repeat 0`): checked
    /// for every mistake all the same, from the state before it, and its own state and failures
    /// go nowhere.
    pub(super) fn dead_block(&mut self, body: &Body, state: State) {
        self.collectors.push(None);
        self.block(body, state);
        self.collectors.pop();
    }

    pub(super) fn never_runs(&mut self, body: Span, why: &str, because: Span) {
        self.diagnostics.push(
            Diagnostic::warning("W0705", format!("this block never runs: {why}"), body, "never runs")
                .with_label(because, "always decided here"),
        );
    }

    /// A `repeat N` whose N is known: the body runs at least N times for each time the loops
    /// around it run, and each run of it is at least one step per statement; more than the run's
    /// step bound would stop the run part-way, so it is an error here.
    pub(super) fn within_step_bound(&mut self, count: u64, body: &Body, span: Span) {
        let per_iteration = body.stmts.len().max(1) as u128;
        let steps = self.repetitions.saturating_mul(u128::from(count)).saturating_mul(per_iteration);
        if steps > u128::from(crate::bounds::MAX_STEPS) {
            let shown = u64::try_from(steps).map(crate::units::format_count).unwrap_or_else(|_| "more than 18 quintillion".to_string());
            self.diagnostics.push(
                Diagnostic::error(
                    "E0205",
                    format!(
                        "this loop runs at least {shown} steps, more than the {} a run may take",
                        crate::units::format_count(crate::bounds::MAX_STEPS)
                    ),
                    span,
                    "too many repetitions",
                )
                .with_hint("a run would be stopped part-way; lower the count"),
            );
        }
    }

    pub(super) fn stmt(&mut self, stmt: &Stmt, state: State) -> State {
        if !self.use_fuel(stmt.head_span) {
            return state;
        }
        let handled = stmt.retry.is_some() || stmt.recover.is_some();
        let unreachable = state.is_unreachable();
        if let Some(retry) = &stmt.retry {
            let typed = self.eval(retry);
            if self.expect_type(&typed, &Ty::Count, retry.span, "the number of retries") {
                match typed.value.as_ref().and_then(crate::lab::as_count) {
                    Some(0) => self.diagnostics.push(Diagnostic::warning("W0603", "`retry 0` never retries", retry.span, "zero retries")),
                    Some(n) if n > crate::bounds::MAX_RETRIES => self.diagnostics.push(
                        Diagnostic::error(
                            "E0205",
                            format!(
                                "a step is retried at most {} times, not {}",
                                crate::bounds::MAX_RETRIES,
                                crate::units::format_count(n)
                            ),
                            retry.span,
                            "too many retries",
                        )
                        .with_hint("a step that still fails after a few retries needs a `recover` block, not more retries"),
                    ),
                    _ => {}
                }
            }
        }
        if !handled {
            return self.stmt_kind(stmt, state);
        }
        self.collectors.push(None);
        let out = if stmt.retry.is_some() {
            // A retry starts the statement again from whatever state the failure left.
            let mut entry = state;
            loop {
                let mark = self.diagnostics.len();
                if let Some(c) = self.collectors.last_mut() {
                    *c = None;
                }
                let out = self.stmt_kind(stmt, entry.clone());
                let next = match self.collectors.last().and_then(Option::as_ref) {
                    Some(failed) => entry.join(failed),
                    None => entry.clone(),
                };
                // The join only grows and the lattice is finite, so this ends at the fixed point.
                if next == entry || self.gave_up() {
                    break out;
                }
                self.diagnostics.truncate(mark);
                entry = next;
            }
        } else {
            self.stmt_kind(stmt, state.clone())
        };
        let failures = self.collectors.pop().flatten();
        match &stmt.recover {
            Some(recover) => {
                let Some(failed) = failures else {
                    if unreachable {
                        // Code after an `abort`, already reported as such.
                        self.block(recover, out.clone());
                        return out;
                    }
                    self.diagnostics.push(
                        Diagnostic::warning(
                            "W0602",
                            "nothing in this statement can fail, so this `recover` never runs",
                            recover.span,
                            "never runs",
                        )
                        .with_label(stmt.head_span, "cannot fail"),
                    );
                    return out;
                };
                let recovered = self.block(recover, failed);
                out.join(&recovered)
            }
            None => {
                // Retries exhausted: the failure goes on to the next handler out.
                match self.collectors.last_mut() {
                    Some(outer) => {
                        if let Some(failed) = failures {
                            join_into(outer, failed);
                        }
                    }
                    None => {
                        if failures.is_some() {
                            self.diagnostics.push(
                                Diagnostic::warning(
                                    "W0601",
                                    "if this still fails after its retries, nothing handles it",
                                    stmt.head_span,
                                    "the run stops here safely, every device stopped",
                                )
                                .with_hint("add a `recover { ... }` block to decide what happens then"),
                            );
                        }
                    }
                }
                out
            }
        }
    }

    pub(super) fn stmt_kind(&mut self, stmt: &Stmt, state: State) -> State {
        let span = stmt.head_span;
        match &stmt.kind {
            StmtKind::Let { name, ty, value } => {
                let (typed, state) = self.rhs(value, state);
                let typed = match ty {
                    Some(annotation) => match self.type_expr(annotation) {
                        Some(expected) => {
                            if self.expect_type(&typed, &expected, value.span(), &format!("`{}`", name.name)) {
                                typed
                            } else {
                                Typed::dynamic(expected)
                            }
                        }
                        None => typed,
                    },
                    None => typed,
                };
                self.bind(name, typed, false);
                state
            }
            StmtKind::Goto { target } => self.goto(target, span, state),
            StmtKind::Localize { station, strategy, arm } => self.localize(station, strategy, arm.as_ref(), span, state),
            StmtKind::Pick { item, from, arm } => self.pick(item, from, arm, span, state),
            StmtKind::Place { item, at, arm } => self.place(item, at, arm, span, state),
            StmtKind::Grip { item, arm } => self.grip(item.as_ref(), arm, span, state),
            StmtKind::Release { item, arm } => self.release(item.as_ref(), arm, span, state),
            StmtKind::Move { arm, to, speed } => {
                let Some(arm_index) = self.arm(arm) else { return state };
                let target = self.eval(to);
                self.arm_target(arm_index, &target, to.span, &state, "move to");
                // An arm may stop short: a protective stop, a lost connection.
                self.may_fail("move", span, state.clone());
                if let Some(speed) = speed {
                    let typed = self.eval(speed);
                    if let Some(Some(_)) = self.require_quantity(&typed, Dim::SPEED, speed.span, "the speed") {
                        let value = match &typed.value {
                            Some(Value::Quantity(q)) => q.to::<MillimetresPerSecond>(),
                            _ => None,
                        };
                        // The limit the limiter will hold the arm to, resolved once for both.
                        let limit = self.lab.arms[arm_index].max_speed;
                        match value {
                            Some(v) if v.get() <= 0.0 => {
                                self.error("E0205", "a speed must be larger than zero", speed.span, "not positive")
                            }
                            Some(v) if v > limit => self.diagnostics.push(
                                Diagnostic::error(
                                    "E0205",
                                    format!("{} mm/s is above `{}`'s limit of {} mm/s", fmt(v.get()), arm.name, fmt(limit.get())),
                                    speed.span,
                                    "too fast",
                                )
                                .with_hint("lower the speed, or raise the arm's `max_speed` if the cell and the arm allow it"),
                            ),
                            _ => {}
                        }
                    }
                }
                state
            }
            StmtKind::Repeat { count, body } => {
                let typed = self.eval(count);
                self.expect_type(&typed, &Ty::Count, count.span, "the number of repetitions");
                match typed.value.as_ref().and_then(crate::lab::as_count) {
                    Some(0) => {
                        self.diagnostics.push(Diagnostic::warning("W0704", "`repeat 0` never runs its body", count.span, "zero times"));
                        self.dead_block(body, state.clone());
                        state
                    }
                    Some(n) => {
                        self.within_step_bound(n, body, count.span);
                        let outer = self.repetitions;
                        self.repetitions = outer.saturating_mul(u128::from(n));
                        let out = self.repeat_known(body, state, n, &[]);
                        self.repetitions = outer;
                        out
                    }
                    None => self.loop_body(body, state, false, &[]),
                }
            }
            StmtKind::RepeatUntil { cond, body } => {
                let out = self.loop_body(body, state, true, &[]);
                let typed = self.eval(cond);
                self.expect_type(&typed, &Ty::Bool, cond.span, "the loop condition");
                self.check_termination(cond, &typed, body);
                out
            }
            StmtKind::For { var, index, iter, body } => {
                let (list, state) = self.rhs(iter, state);
                let item_ty = match &list.ty {
                    Ty::List(item) => (**item).clone(),
                    Ty::Unknown => Ty::Unknown,
                    other => {
                        self.error("E0201", format!("`for` goes over a list, not a {other}"), iter.span(), "not a list");
                        Ty::Unknown
                    }
                };
                // The index of `enumerate` is a count the checker does not follow value by
                // value: a branch on it is neither always nor never taken.
                let index = index.as_ref().map(|i| (i, Typed::dynamic(Ty::Count)));
                match &list.value {
                    // A list known at check time is followed element by element, however long it
                    // is: the checker's fuel, not the list, bounds the work (and running out of it
                    // is an error, never a silent stop).
                    Some(Value::List(items)) => {
                        let mut state = state;
                        for item in items {
                            if self.gave_up() {
                                break;
                            }
                            let mut vars = vec![(var, Typed::constant(item_ty.clone(), item.clone()))];
                            vars.extend(index.clone());
                            state = self.block_with(body, state, &vars);
                        }
                        state
                    }
                    _ => {
                        let mut vars = vec![(var, Typed::dynamic(item_ty))];
                        vars.extend(index);
                        self.loop_body(body, state, false, &vars)
                    }
                }
            }
            StmtKind::ForRange { var, range, body } => self.for_range(var, range, body, state),
            StmtKind::If { branches, else_body } => {
                let mut outs = Vec::new();
                // The span of an earlier condition that is always true: every later branch is dead.
                let mut decided: Option<Span> = None;
                for (cond, body) in branches {
                    let typed = self.eval(cond);
                    self.expect_type(&typed, &Ty::Bool, cond.span, "the condition");
                    if let Some(by) = decided {
                        self.never_runs(body.span, "an earlier condition is always true", by);
                        self.dead_block(body, state.clone());
                        continue;
                    }
                    match typed.value {
                        Some(Value::Bool(false)) => {
                            self.never_runs(body.span, "its condition is always false", cond.span);
                            self.dead_block(body, state.clone());
                        }
                        Some(Value::Bool(true)) => {
                            outs.push(self.block(body, state.clone()));
                            decided = Some(cond.span);
                        }
                        _ => outs.push(self.block(body, state.clone())),
                    }
                }
                match (else_body, decided) {
                    (Some(body), Some(by)) => {
                        self.never_runs(body.span, "an earlier condition is always true", by);
                        self.dead_block(body, state.clone());
                    }
                    (Some(body), None) => outs.push(self.block(body, state.clone())),
                    (None, None) => outs.push(state.clone()),
                    (None, Some(_)) => {}
                }
                join_all(&outs).unwrap_or(state)
            }
            StmtKind::Wait { duration } => {
                let typed = self.eval(duration);
                if let Some(Some(_)) = self.require_quantity(&typed, Dim::DURATION, duration.span, "`wait`") {
                    let seconds = match &typed.value {
                        Some(Value::Quantity(q)) => q.to::<labflow_cell::units::Seconds>(),
                        _ => None,
                    };
                    match seconds {
                        Some(s) if s.get() < 0.0 => self.error("E0205", "cannot wait a negative time", duration.span, "negative"),
                        Some(s) if s > crate::bounds::MAX_WAIT => self.diagnostics.push(
                            Diagnostic::error(
                                "E0205",
                                format!("one `wait` is at most a year (8,760 h), not {}", long_duration(s.get())),
                                duration.span,
                                "longer than a year",
                            )
                            .with_hint("a wait this long is a mistake in its unit or its arithmetic"),
                        ),
                        _ => {}
                    }
                }
                state
            }
            StmtKind::WaitFor { trigger } => {
                let typed = self.eval(trigger);
                match &typed.ty {
                    Ty::Unknown | Ty::Trigger | Ty::Entity(Kind::Button) => {}
                    other => self.diagnostics.push(
                        Diagnostic::error(
                            "E0201",
                            format!("`wait for` waits on a button or a trigger, not a {other}"),
                            trigger.span,
                            "not a trigger",
                        )
                        .with_hint("write e.g. `wait for pls.button`, or `wait 10 s` to wait a time"),
                    ),
                }
                state
            }
            StmtKind::Log { args } => {
                for arg in args {
                    self.eval(arg);
                }
                state
            }
            StmtKind::Assert { cond, message } => {
                let typed = self.eval(cond);
                self.expect_type(&typed, &Ty::Bool, cond.span, "the assertion");
                if let Some(message) = message {
                    let m = self.eval(message);
                    self.expect_type(&m, &Ty::Text, message.span, "the assertion's message");
                }
                state
            }
            StmtKind::Abort { message } => {
                let typed = self.eval(message);
                self.expect_type(&typed, &Ty::Text, message.span, "the reason of an `abort`");
                // The path ends here, on purpose: nothing after it runs, nothing fails after it.
                state.unreachable()
            }
            StmtKind::Scan(scan) => self.scan(scan, state).1,
            StmtKind::Measure(measure) => self.measure(measure, state).1,
            StmtKind::Action { target } => self.action(target, state),
        }
    }

    pub(super) fn rhs(&mut self, rhs: &Rhs, state: State) -> (Typed, State) {
        match rhs {
            Rhs::Expr(e) => (self.eval(e), state),
            Rhs::Scan(scan) => self.scan(scan, state),
            Rhs::Measure(measure) => self.measure(measure, state),
        }
    }

    /// Runs a loop body to a fixed point. Diagnostics of passes that did not reach it are
    /// dropped, so each problem is reported once, for the state the loop really has.
    pub(super) fn loop_body(&mut self, body: &Body, entry: State, at_least_once: bool, vars: &[(&Ident, Typed)]) -> State {
        let mut head = entry.clone();
        loop {
            let mark = self.diagnostics.len();
            let out = self.block_with(body, head.clone(), vars);
            let next = head.join(&out);
            // The head only grows and every set is finite, so this reaches the fixed point; the
            // fuel bounds the work on the way (running out is an error).
            if next == head || self.gave_up() {
                return if at_least_once { out } else { next };
            }
            self.diagnostics.truncate(mark);
            head = next;
        }
    }

    /// `repeat N` with N known: the body is followed iteration by iteration, as precisely as N
    /// copies would be, until its state stops changing (then further iterations change nothing);
    /// past [`UNROLL_LIMIT`] iterations the rest is a fixed point.
    pub(super) fn repeat_known(&mut self, body: &Body, entry: State, count: u64, vars: &[(&Ident, Typed)]) -> State {
        let mut state = entry;
        let mut done = 0u64;
        while done < count {
            if done >= UNROLL_LIMIT || self.gave_up() {
                return self.loop_body(body, state, true, vars);
            }
            let next = self.block_with(body, state.clone(), vars);
            done += 1;
            if next == state {
                break;
            }
            state = next;
        }
        state
    }

    /// `for VAR in START..END` (or `..=END`): both bounds counts, the variable a count. With
    /// both known, the body is followed as `repeat N` is (an empty range is a warning, and its
    /// body is checked as a block that never runs); otherwise to its fixed point. The variable is
    /// a count the checker does not follow value by value.
    fn for_range(&mut self, var: &Ident, range: &ast::Range, body: &Body, state: State) -> State {
        let start = self.eval(&range.start);
        let end = self.eval(&range.end);
        let start_ok = self.expect_type(&start, &Ty::Count, range.start.span, "the start of a range");
        let end_ok = self.expect_type(&end, &Ty::Count, range.end.span, "the end of a range");
        let index = [(var, Typed::dynamic(Ty::Count))];
        let known = |t: &Typed| t.value.as_ref().and_then(crate::lab::as_count);
        let (Some(first), Some(last), true, true) = (known(&start), known(&end), start_ok, end_ok) else {
            return self.loop_body(body, state, false, &index);
        };
        // The number of values: END - START, one more with `..=`.
        let count = if range.inclusive { last.saturating_add(1) } else { last }.saturating_sub(first);
        if count == 0 {
            let op = if range.inclusive { "..=" } else { ".." };
            let why = if first > last {
                format!("{first}{op}{last} counts up from {first} and {last} is below it")
            } else {
                format!("{first}..{last} stops before {last}, so it holds no value")
            };
            self.diagnostics.push(
                Diagnostic::warning("W0707", format!("this range is empty: {why}"), range.span, "no iterations").with_hint(
                    if first > last {
                        format!("a range counts up: write `{last}..={first}` for the values from {last} to {first}")
                    } else {
                        format!("write `{first}..={last}` to include {last}")
                    },
                ),
            );
            self.collectors.push(None);
            self.block_with(body, state.clone(), &index);
            self.collectors.pop();
            return state;
        }
        self.within_step_bound(count, body, range.span);
        let outer = self.repetitions;
        self.repetitions = outer.saturating_mul(u128::from(count));
        let out = self.repeat_known(body, state, count, &index);
        self.repetitions = outer;
        out
    }

    /// `repeat until` a condition that the body never changes would never end.
    pub(super) fn check_termination(&mut self, cond: &Expr, typed: &Typed, body: &Body) {
        if let Some(Value::Bool(false)) = typed.value {
            self.diagnostics.push(Diagnostic::warning(
                "W0701",
                "this loop never ends: its condition is always false",
                cond.span,
                "always false",
            ));
            return;
        }
        let mut zones = Vec::new();
        zones_read(cond, &mut zones);
        for (zone, span) in zones {
            if !body_scans(body, &zone) {
                self.diagnostics.push(
                    Diagnostic::warning(
                        "W0701",
                        format!("this loop may never end: nothing in it scans `{zone}`, so `{zone}.empty` never changes"),
                        span,
                        "never updated",
                    )
                    .with_hint(format!("scan the zone in the loop, e.g. `let items = scan qr on {zone} with CAMERA`")),
                );
            }
        }
    }

    // --- devices ------------------------------------------------------------------------------
}

/// Zones whose `.empty` a condition reads.
pub(super) fn zones_read(expr: &Expr, out: &mut Vec<(String, Span)>) {
    match &expr.kind {
        ExprKind::Member { base, name } if name.name == "empty" => {
            if let ExprKind::Name(zone) = &base.kind {
                out.push((zone.clone(), expr.span));
            }
        }
        ExprKind::Unary { operand, .. } => zones_read(operand, out),
        ExprKind::Binary { lhs, rhs, .. } => {
            zones_read(lhs, out);
            zones_read(rhs, out);
        }
        _ => {}
    }
}

/// Whether a body scans the zone anywhere (nested blocks and recover blocks included), found by
/// the syntax tree's one visitor, so a new statement kind's scans are found too.
pub(super) fn body_scans(body: &Body, zone: &str) -> bool {
    struct Scans<'z> {
        zone: &'z str,
        found: bool,
    }
    impl labflow_grammar::visit::Visitor<'_> for Scans<'_> {
        fn visit_scan(&mut self, scan: &ast::Scan) {
            self.found |= matches!(&scan.zone.kind, ExprKind::Name(z) if z == self.zone);
        }
    }
    let mut scans = Scans { zone, found: false };
    labflow_grammar::visit::Visitor::visit_body(&mut scans, body);
    scans.found
}
