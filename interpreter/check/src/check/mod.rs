//! Checking protocols: names, types and units of every expression, frames of every pose an arm
//! uses, the state of grippers and instruments along every path, static reach, and recovery
//! coverage.
//!
//! The state analysis is an abstract interpretation over sets: each gripper holds one of a set of
//! possibilities (empty, an item), each instrument is in one of a set of states, each station's
//! frames are unknown, fresh or stale. Branches join by union; loops iterate to a fixed point;
//! a loop over a list of stations known at check time is followed element by element, so
//! `for s in [a, b, c] { localize s ... }` is checked as precisely as three copies would be.

use crate::eval::{Eval, Names};
use crate::frames::{self, FrameGraph};
use crate::model::{ActionRole, Frame, Gripper, Lab, Tool};
use crate::symbols::{Reference, Symbols};
use crate::types::{Kind, ModelKind, Ty, Typed, Value};
use crate::units::Dim;
use labflow_cell::units::MillimetresPerSecond;
use labflow_grammar::ast::{self, Body, Expr, ExprKind, Ident, Rhs, Stmt, StmtKind};
use labflow_grammar::{did_you_mean, Diagnostic, Span};
use state::*;
use std::collections::{BTreeSet, HashMap};

mod state;
pub use state::{Bits, State};

/// Statement visits allowed for one program before the checker gives up (`E0003`). Real
/// protocols use a tiny fraction; this only bounds pathological nesting.
pub const FUEL: u64 = 1_000_000;

/// `repeat N` with a known N is followed iteration by iteration up to this many iterations (or
/// until its state stops changing); the rest is the loop's fixed point, which covers them all.
const UNROLL_LIMIT: u64 = 256;

#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Hold {
    Empty,
    Item(String),
    /// Gripped without a name (`grip with r`).
    Something,
    /// Unknown after an earlier mistake.
    Unknown,
}

fn join_into(slot: &mut Option<State>, state: State) {
    match slot {
        Some(existing) => existing.join_with(&state),
        None => *slot = Some(state),
    }
}

fn join_all(states: &[State]) -> Option<State> {
    let (first, rest) = states.split_first()?;
    Some(rest.iter().fold(first.clone(), |acc, s| acc.join(s)))
}

/// The distinct docks of a lab's stations, in declaration order.
fn docks(lab: &Lab) -> Vec<String> {
    let mut docks: Vec<String> = Vec::new();
    for dock in lab.stations.iter().filter_map(|s| s.dock.clone()) {
        if !docks.contains(&dock) {
            docks.push(dock);
        }
    }
    docks
}

fn instrument_state_names(bits: u8) -> String {
    let names =
        [(IDLE, "idle"), (RECEIVING, "open to receive"), (LOADED, "loaded"), (DONE, "done running"), (GIVING, "presenting its item")];
    let parts: Vec<&str> = names.iter().filter(|(b, _)| bits & b != 0).map(|(_, n)| *n).collect();
    parts.join(" or ")
}

/// What a local name stands for.
#[derive(Clone, Debug)]
pub struct Binding {
    pub typed: Typed,
    pub def: Span,
    pub item: bool,
}

struct ProtocolNames<'a> {
    scopes: &'a [HashMap<String, Binding>],
    symbols: &'a Symbols,
    module: usize,
    references: &'a mut Vec<Reference>,
}

impl Names for ProtocolNames<'_> {
    fn lookup(&mut self, name: &str, span: Span) -> Option<Typed> {
        for scope in self.scopes.iter().rev() {
            if let Some(binding) = scope.get(name) {
                self.references.push(Reference { use_span: span, def_span: binding.def });
                return Some(binding.typed.clone());
            }
        }
        if let Some(entity) = self.symbols.entity(name) {
            self.references.push(Reference { use_span: span, def_span: entity.decl.name.span });
            return Some(Typed::constant(Ty::Entity(entity.kind), Value::Entity(entity.kind, entity.name.clone())));
        }
        if let Some(item) = self.symbols.model(self.module, name) {
            self.references.push(Reference { use_span: span, def_span: item.decl.name.span });
            return Some(crate::eval::model_typed(item.kind, &item.name));
        }
        None
    }

    fn scripts(&self) -> Option<std::sync::Arc<crate::script::compile::Scripts>> {
        self.symbols.compiled_scripts.clone()
    }

    fn reference(&mut self, use_span: Span, def_span: Span) {
        self.references.push(Reference { use_span, def_span });
    }

    fn candidates(&self) -> Vec<String> {
        let mut names: Vec<String> = self.scopes.iter().flat_map(|s| s.keys().cloned()).collect();
        names.extend(self.symbols.entities.iter().map(|e| e.name.clone()));
        if let Some(scope) = self.symbols.scopes.get(self.module) {
            names.extend(scope.keys().cloned());
        }
        names
    }
}

/// How a step can fail, in the words of the recovery warning.
fn failure_words(step: &str) -> &'static str {
    match step {
        "goto" => "the base may not reach the dock",
        "localize" => "the marker may not be seen or the probe may find no contact",
        "pick" => "the grasp may fail or be lost",
        "place" => "the move may be stopped before the item is down",
        "move" => "the arm may stop short, on a protective stop or a lost connection",
        "grip" => "the grasp may fail",
        "scan" => "a QR code may be unreadable",
        "measure" => "the marker may not be seen",
        "action" => "the instrument may report an error",
        _ => "it may fail",
    }
}

pub struct Checker<'a> {
    pub lab: &'a Lab,
    pub symbols: &'a Symbols,
    pub module: usize,
    pub diagnostics: Vec<Diagnostic>,
    pub references: Vec<Reference>,
    /// The type of every expression checked, by span (for hover).
    pub types: Vec<(Span, Ty)>,
    frames: FrameGraph,
    scopes: Vec<HashMap<String, Binding>>,
    fuel: u64,
    /// Where the checker ran out of fuel, if it did.
    out_of_fuel: Option<Span>,
    /// For each enclosing handler, innermost last: the join of the states its failures leave.
    collectors: Vec<Option<State>>,
    /// The predicted touch localization error of each station and arm pair (`None` when it
    /// cannot be predicted), computed once: a loop's body is checked more than once, and the
    /// diagnostics of all but its last pass are dropped, so the warning is issued on every
    /// pass and duplicates are removed with the others at the end.
    predicted: HashMap<(usize, usize), Option<labflow_cell::geometry::Prediction>>,
    /// Item names, by their number in a gripper's holds (`FIRST_ITEM + index`).
    items: Vec<String>,
    /// The docks of the lab's stations, by their number in the base's position
    /// (`FIRST_DOCK + index`): two stations on one dock share it.
    docks: Vec<String>,
    /// Iterations of the `repeat` loops with known counts around the statement being checked,
    /// multiplied: how often it runs at the least.
    repetitions: u128,
}

impl<'a> Checker<'a> {
    pub fn new(lab: &'a Lab, symbols: &'a Symbols, module: usize, fuel: u64) -> Checker<'a> {
        Checker {
            lab,
            symbols,
            module,
            diagnostics: Vec::new(),
            references: Vec::new(),
            types: Vec::new(),
            frames: FrameGraph::new(lab),
            scopes: Vec::new(),
            fuel,
            out_of_fuel: None,
            collectors: Vec::new(),
            predicted: HashMap::new(),
            items: Vec::new(),
            docks: docks(lab),
            repetitions: 1,
        }
    }

    /// The initial state of a protocol of this lab.
    fn initial_state(&self) -> State {
        State::initial(self.lab.arms.len(), self.lab.stations.len())
    }

    /// Where the base is when at a dock, in words: the station it serves, or the dock's name
    /// and the stations that share it.
    fn dock_words(&self, dock: usize) -> String {
        let name = self.docks.get(dock - FIRST_DOCK).cloned().unwrap_or_default();
        let at: Vec<String> =
            self.lab.stations.iter().filter(|s| s.dock.as_deref() == Some(name.as_str())).map(|s| format!("`{}`", s.name)).collect();
        match at.as_slice() {
            [one] => format!("at {one}"),
            many => format!("at the dock \"{name}\" of {}", many.join(" and ")),
        }
    }

    /// The base's position number when docked at a station's dock.
    fn dock_of(&self, station: usize) -> Option<usize> {
        let dock = self.lab.stations[station].dock.as_ref()?;
        self.docks.iter().position(|d| d == dock).map(|i| FIRST_DOCK + i)
    }

    pub fn fuel_left(&self) -> u64 {
        self.fuel
    }

    fn error(&mut self, code: &'static str, message: impl Into<String>, span: Span, label: impl Into<String>) {
        self.diagnostics.push(Diagnostic::error(code, message, span, label));
    }

    /// The number of a hold in a gripper's set; every item name has its own.
    fn hold_bit(&mut self, hold: &Hold) -> usize {
        match hold {
            Hold::Empty => HOLD_EMPTY,
            Hold::Something => HOLD_SOMETHING,
            Hold::Unknown => HOLD_UNKNOWN,
            Hold::Item(name) => {
                let index = match self.items.iter().position(|n| n == name) {
                    Some(i) => i,
                    None => {
                        self.items.push(name.clone());
                        self.items.len() - 1
                    }
                };
                FIRST_ITEM + index
            }
        }
    }

    /// What a gripper may hold, decoded.
    fn holds(&self, state: &State, arm: usize) -> BTreeSet<Hold> {
        state
            .holds(arm)
            .iter()
            .map(|bit| match bit {
                HOLD_EMPTY => Hold::Empty,
                HOLD_SOMETHING => Hold::Something,
                HOLD_UNKNOWN => Hold::Unknown,
                n => self.items.get(n - FIRST_ITEM).map(|name| Hold::Item(name.clone())).unwrap_or(Hold::Unknown),
            })
            .collect()
    }

    /// Sets what an arm holds after a pick or grip.
    fn set_hold(&mut self, state: &mut State, arm: usize, hold: Hold) {
        let bit = self.hold_bit(&hold);
        state.set_holds(arm, Bits::single(bit));
    }

    fn eval(&mut self, expr: &Expr) -> Typed {
        let Checker { lab, symbols, module, diagnostics, references, scopes, types, .. } = self;
        let mut names = ProtocolNames { scopes, symbols, module: *module, references };
        Eval { lab, names: &mut names, diagnostics, types: Some(types) }.expr(expr)
    }

    fn require_quantity(&mut self, typed: &Typed, dim: Dim, span: Span, what: &str) -> Option<Option<f64>> {
        let Checker { lab, symbols, module, diagnostics, references, scopes, .. } = self;
        let mut names = ProtocolNames { scopes, symbols, module: *module, references };
        Eval { lab, names: &mut names, diagnostics, types: None }.require_quantity(typed, dim, span, what)
    }

    /// Binds a name in the innermost scope. Items (what `pick` and `grip` name) are physical
    /// objects, not values: their names stay known for the rest of the protocol, so that
    /// `if c { pick plate: ... } else { pick plate: ... }` can be followed by `place plate`.
    fn bind(&mut self, name: &Ident, typed: Typed, item: bool) {
        let scope = if item { self.scopes.first_mut() } else { self.scopes.last_mut() };
        if let Some(scope) = scope {
            scope.insert(name.name.clone(), Binding { typed, def: name.span, item });
        }
    }

    fn lookup_binding(&self, name: &str) -> Option<&Binding> {
        self.scopes.iter().rev().find_map(|s| s.get(name))
    }

    fn use_fuel(&mut self, span: Span) -> bool {
        if self.fuel == 0 {
            if self.out_of_fuel.is_none() {
                self.out_of_fuel = Some(span);
            }
            return false;
        }
        self.fuel -= 1;
        true
    }

    fn out_of_fuel(&self) -> bool {
        self.out_of_fuel.is_some()
    }

    /// Reported once, after the protocol, so that no loop pass can drop it: the file has not
    /// been checked, and must not pass for checked.
    fn report_out_of_fuel(&mut self) {
        if let Some(span) = self.out_of_fuel {
            self.diagnostics.push(
                Diagnostic::error(
                    "E0003",
                    "the checker gave up here: this protocol is too complex to check completely, so it is not checked",
                    span,
                    "checking stopped here",
                )
                .with_hint(format!(
                    "the checker follows at most {} statements; deeply nested loops over long lists multiply the work. \
                     Split the protocol, or pass `--allow-unchecked` to `plan` and `dry-run` to accept it unchecked",
                    crate::units::format_count(FUEL)
                )),
            );
        }
    }

    // --- protocols ----------------------------------------------------------------------------

    /// Checks one protocol, for every value its parameters may take.
    pub fn protocol(&mut self, protocol: &ast::Protocol) {
        self.protocol_with(protocol, &HashMap::new());
    }

    /// Checks one protocol with some parameters fixed to known values (a plan's), so that the
    /// checks that need values (a wait's length, a reach, a count) see them.
    pub fn protocol_with(&mut self, protocol: &ast::Protocol, values: &HashMap<String, Typed>) {
        self.scopes.push(HashMap::new());
        let mut seen: HashMap<&str, Span> = HashMap::new();
        for param in &protocol.params {
            if let Some(first) = seen.get(param.name.name.as_str()) {
                self.diagnostics.push(
                    Diagnostic::error(
                        "E0102",
                        format!("parameter `{}` is declared twice", param.name.name),
                        param.name.span,
                        "declared again",
                    )
                    .with_label(*first, "first declared here"),
                );
                continue;
            }
            seen.insert(&param.name.name, param.name.span);
            let ty = self.type_expr(&param.ty);
            if let (Some(default), Some(ty)) = (&param.default, &ty) {
                let typed = self.eval(default);
                self.expect_type(&typed, ty, default.span, "the default");
            }
            // Parameters can be changed for a run, so their values are not known here, unless
            // the caller fixed them.
            let typed = match values.get(&param.name.name) {
                Some(value) => value.clone(),
                None => Typed::dynamic(ty.unwrap_or(Ty::Unknown)),
            };
            self.bind(&param.name, typed, false);
        }
        let state = self.initial_state();
        self.block(&protocol.body, state);
        self.scopes.pop();
        self.report_out_of_fuel();
    }

    /// The type a parameter or `let` annotation names.
    pub fn type_expr(&mut self, ty: &ast::TypeExpr) -> Option<Ty> {
        const WORDS: [&str; 14] =
            ["count", "number", "text", "bool", "length", "angle", "duration", "force", "speed", "mass", "pixels", "pose", "list", "map"];
        let simple = match ty.name.name.as_str() {
            "count" => Some(Ty::Count),
            "number" => Some(Ty::Number),
            "text" => Some(Ty::Text),
            "bool" => Some(Ty::Bool),
            "length" => Some(Ty::Quantity(Dim::LENGTH)),
            "angle" => Some(Ty::Quantity(Dim::ANGLE)),
            "duration" => Some(Ty::Quantity(Dim::DURATION)),
            "force" => Some(Ty::Quantity(Dim::FORCE)),
            "speed" => Some(Ty::Quantity(Dim::SPEED)),
            "mass" => Some(Ty::Quantity(Dim::MASS)),
            "pixels" => Some(Ty::Quantity(Dim::PIXELS)),
            "pose" => Some(Ty::Pose(None)),
            "list" | "map" => None,
            _ => {
                let mut d = Diagnostic::error("E0206", format!("unknown type `{}`", ty.name.name), ty.name.span, "not a type");
                if let Some(near) = did_you_mean(&ty.name.name, WORDS) {
                    d = d.with_hint(format!("did you mean `{near}`?"));
                } else {
                    d = d.with_hint(format!("the types are {}", WORDS.join(", ")));
                }
                self.diagnostics.push(d);
                return None;
            }
        };
        if let Some(frame) = &ty.frame {
            if simple != Some(Ty::Pose(None)) {
                self.error("E0206", format!("only a pose has a frame, not a `{}`", ty.name.name), frame.span, "unexpected frame");
                return None;
            }
            let Checker { lab, symbols, module, diagnostics, references, scopes, .. } = self;
            let mut names = ProtocolNames { scopes, symbols, module: *module, references };
            let frame = Eval { lab, names: &mut names, diagnostics, types: None }.frame(frame)?;
            return Some(Ty::Pose(Some(frame)));
        }
        if let Some(simple) = simple {
            if !ty.args.is_empty() {
                self.error("E0206", format!("`{}` takes no type arguments", ty.name.name), ty.span, "unexpected `<...>`");
            }
            return Some(simple);
        }
        let word = ty.name.name.as_str();
        match ty.args.as_slice() {
            [item] => self.type_expr(item).map(|t| if word == "list" { Ty::List(Box::new(t)) } else { Ty::Map(Box::new(t)) }),
            _ => {
                self.error(
                    "E0206",
                    format!("`{word}` takes one type argument, e.g. `{word}<length>`"),
                    ty.span,
                    format!("expected `{word}<T>`"),
                );
                None
            }
        }
    }

    fn expect_type(&mut self, typed: &Typed, expected: &Ty, span: Span, what: &str) -> bool {
        if typed.ty.fits(expected) {
            return true;
        }
        match (&typed.ty, expected) {
            // A whole number below zero, e.g. `n - 1` with `n = 0`.
            (Ty::Number, Ty::Count) if matches!(&typed.value, Some(Value::Num(n)) if n.to_f64() < 0.0 && n.to_f64().fract() == 0.0) => {
                let shown = match &typed.value {
                    Some(Value::Num(n)) => n.to_string(),
                    _ => String::new(),
                };
                self.diagnostics.push(
                    Diagnostic::error("E0205", format!("{what} is {shown}, and a count cannot be negative"), span, "negative count")
                        .with_hint("a count minus a count may be negative: make sure the first is at least the second"),
                )
            }
            (Ty::Count | Ty::Number, Ty::Quantity(d)) => self.diagnostics.push(
                Diagnostic::error("E0208", format!("{what} is a {} and needs a unit", d.name()), span, "no unit")
                    .with_hint(format!("write e.g. `{}`", crate::eval::example_unit(*d))),
            ),
            (Ty::Quantity(found), Ty::Quantity(want)) => self.error(
                "E0202",
                format!("{what} must be a {}, not a {}", want.name(), found.name()),
                span,
                format!("a {}", found.name()),
            ),
            (found, want) => self.error("E0201", format!("{what} must be a {want}, not a {found}"), span, format!("a {found}")),
        }
        false
    }

    // --- statements ---------------------------------------------------------------------------

    fn block(&mut self, body: &Body, state: State) -> State {
        self.scopes.push(HashMap::new());
        let mut state = state;
        for stmt in &body.stmts {
            state = self.stmt(stmt, state);
        }
        self.scopes.pop();
        state
    }

    /// A block run with one extra binding (a loop variable).
    fn block_with(&mut self, body: &Body, state: State, var: &Ident, typed: Typed) -> State {
        self.scopes.push(HashMap::new());
        self.bind(var, typed, false);
        let out = self.block(body, state);
        self.scopes.pop();
        out
    }

    /// Registers a step that can fail: warns when nothing handles the failure, and records the
    /// state the failure leaves for the handlers that will see it.
    fn may_fail(&mut self, step: &str, span: Span, failure_state: State) {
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
    fn dead_block(&mut self, body: &Body, state: State) {
        self.collectors.push(None);
        self.block(body, state);
        self.collectors.pop();
    }

    fn never_runs(&mut self, body: Span, why: &str, because: Span) {
        self.diagnostics.push(
            Diagnostic::warning("W0705", format!("this block never runs: {why}"), body, "never runs")
                .with_label(because, "always decided here"),
        );
    }

    /// A `repeat N` whose N is known: the body runs at least N times for each time the loops
    /// around it run, and each run of it is at least one step per statement; more than the run's
    /// step bound would stop the run part-way, so it is an error here.
    fn within_step_bound(&mut self, count: u64, body: &Body, span: Span) {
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

    fn stmt(&mut self, stmt: &Stmt, state: State) -> State {
        if !self.use_fuel(stmt.head_span) {
            return state;
        }
        let handled = stmt.retry.is_some() || stmt.recover.is_some();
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
                if next == entry || self.out_of_fuel() {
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

    fn stmt_kind(&mut self, stmt: &Stmt, state: State) -> State {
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
                        let out = self.repeat_known(body, state, n);
                        self.repetitions = outer;
                        out
                    }
                    None => self.loop_body(body, state, false, None),
                }
            }
            StmtKind::RepeatUntil { cond, body } => {
                let out = self.loop_body(body, state, true, None);
                let typed = self.eval(cond);
                self.expect_type(&typed, &Ty::Bool, cond.span, "the loop condition");
                self.check_termination(cond, &typed, body);
                out
            }
            StmtKind::For { var, iter, body } => {
                let (list, state) = self.rhs(iter, state);
                let item_ty = match &list.ty {
                    Ty::List(item) => (**item).clone(),
                    Ty::Unknown => Ty::Unknown,
                    other => {
                        self.error("E0201", format!("`for` goes over a list, not a {other}"), iter.span(), "not a list");
                        Ty::Unknown
                    }
                };
                match &list.value {
                    // A list known at check time is followed element by element, however long it
                    // is: the checker's fuel, not the list, bounds the work (and running out of it
                    // is an error, never a silent stop).
                    Some(Value::List(items)) => {
                        let mut state = state;
                        for item in items {
                            if self.out_of_fuel() {
                                break;
                            }
                            state = self.block_with(body, state, var, Typed::constant(item_ty.clone(), item.clone()));
                        }
                        state
                    }
                    _ => self.loop_body(body, state, false, Some((var, Typed::dynamic(item_ty)))),
                }
            }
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
            StmtKind::Scan(scan) => self.scan(scan, state).1,
            StmtKind::Measure(measure) => self.measure(measure, state).1,
            StmtKind::Action { target } => self.action(target, state),
        }
    }

    fn rhs(&mut self, rhs: &Rhs, state: State) -> (Typed, State) {
        match rhs {
            Rhs::Expr(e) => (self.eval(e), state),
            Rhs::Scan(scan) => self.scan(scan, state),
            Rhs::Measure(measure) => self.measure(measure, state),
        }
    }

    /// Runs a loop body to a fixed point. Diagnostics of passes that did not reach it are
    /// dropped, so each problem is reported once, for the state the loop really has.
    fn loop_body(&mut self, body: &Body, entry: State, at_least_once: bool, var: Option<(&Ident, Typed)>) -> State {
        let mut head = entry.clone();
        loop {
            let mark = self.diagnostics.len();
            let out = match &var {
                Some((ident, typed)) => self.block_with(body, head.clone(), ident, typed.clone()),
                None => self.block(body, head.clone()),
            };
            let next = head.join(&out);
            // The head only grows and every set is finite, so this reaches the fixed point; the
            // fuel bounds the work on the way (running out is an error).
            if next == head || self.out_of_fuel() {
                return if at_least_once { out } else { next };
            }
            self.diagnostics.truncate(mark);
            head = next;
        }
    }

    /// `repeat N` with N known: the body is followed iteration by iteration, as precisely as N
    /// copies would be, until its state stops changing (then further iterations change nothing);
    /// past [`UNROLL_LIMIT`] iterations the rest is a fixed point.
    fn repeat_known(&mut self, body: &Body, entry: State, count: u64) -> State {
        let mut state = entry;
        let mut done = 0u64;
        while done < count {
            if done >= UNROLL_LIMIT || self.out_of_fuel() {
                return self.loop_body(body, state, true, None);
            }
            let next = self.block(body, state.clone());
            done += 1;
            if next == state {
                break;
            }
            state = next;
        }
        state
    }

    /// `repeat until` a condition that the body never changes would never end.
    fn check_termination(&mut self, cond: &Expr, typed: &Typed, body: &Body) {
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

    fn arm(&mut self, arm: &Ident) -> Option<usize> {
        let Some(entity) = self.symbols.entity(&arm.name) else {
            let candidates: Vec<&str> = self.lab.arms.iter().map(|a| a.name.as_str()).collect();
            let mut d = Diagnostic::error("E0101", format!("unknown arm `{}`", arm.name), arm.span, "not an arm");
            if let Some(near) = did_you_mean(&arm.name, candidates.iter().copied()) {
                d = d.with_hint(format!("did you mean `{near}`?"));
            }
            self.diagnostics.push(d);
            return None;
        };
        self.references.push(Reference { use_span: arm.span, def_span: entity.decl.name.span });
        if entity.kind != Kind::Arm {
            self.error("E0201", format!("`{}` is a {}, not an arm", arm.name, entity.kind.keyword()), arm.span, "not an arm");
            return None;
        }
        self.lab.arms.iter().position(|a| a.name == arm.name)
    }

    fn station_of(&mut self, typed: &Typed, span: Span, what: &str) -> Option<usize> {
        match (&typed.ty, &typed.value) {
            (Ty::Unknown, _) => None,
            (Ty::Entity(Kind::Station), Some(Value::Entity(_, name))) => self.lab.stations.iter().position(|s| s.name == *name),
            (Ty::Entity(Kind::Station), None) => None,
            (other, _) => {
                self.error("E0201", format!("{what} needs a station, not a {other}"), span, "not a station");
                None
            }
        }
    }

    fn goto(&mut self, target: &Expr, span: Span, mut state: State) -> State {
        let typed = self.eval(target);
        let Some(station) = self.station_of(&typed, target.span, "`goto`") else {
            // Some station, already reported: the base moved somewhere.
            state.stale_all();
            state.forget_base();
            return state;
        };
        let Some(base) = self.lab.bases.first() else {
            self.diagnostics.push(
                Diagnostic::error("E0307", "`goto` drives a mobile base, and this lab has none", span, "no base to drive")
                    .with_hint("declare one in the lab: `base NAME: mir250 { arms: [...] }`"),
            );
            return state;
        };
        let station_name = self.lab.stations[station].name.clone();
        if self.lab.stations[station].dock.is_none() {
            self.diagnostics.push(
                Diagnostic::error(
                    "E0307",
                    format!("station `{station_name}` has no dock for base `{}` to drive to", base.name),
                    target.span,
                    "no dock",
                )
                .with_hint(format!("add `dock: \"WAYPOINT\"` to station `{station_name}`")),
            );
            return state;
        }
        // The base moves: every localized frame is now stale.
        state.stale_all();
        let mut failed = state.clone();
        failed.set_base(NOT_DOCKED);
        self.may_fail("goto", span, failed);
        if let Some(dock) = self.dock_of(station) {
            state.set_base(dock);
        }
        state
    }

    fn localize(&mut self, station_expr: &Expr, strategy: &[Ident], arm: Option<&Ident>, span: Span, mut state: State) -> State {
        let typed = self.eval(station_expr);
        let station = self.station_of(&typed, station_expr.span, "`localize`");
        let arm_index = arm.and_then(|a| self.arm(a));
        let mut parts: Vec<&str> = Vec::new();
        for part in strategy {
            match part.name.as_str() {
                "vl" | "cv" | "touch" => parts.push(&part.name),
                other => {
                    let mut d = Diagnostic::error("E0101", format!("unknown localization strategy `{other}`"), part.span, "not a strategy")
                        .with_hint("the strategies are `vl`, `cv`, `touch`, `cv + touch` and `vl + touch`");
                    if let Some(near) = did_you_mean(other, ["vl", "cv", "touch"]) {
                        d = d.with_hint(format!("did you mean `{near}`?"));
                    }
                    self.diagnostics.push(d);
                }
            }
        }
        let Some(station) = station else {
            state.forget_localizations();
            return state;
        };
        let station_model = &self.lab.stations[station];
        let name = station_model.name.clone();
        let strategy_span = strategy.first().map(|f| f.span.to(strategy[strategy.len() - 1].span)).unwrap_or(span);
        let has = |p: &str| parts.contains(&p);
        if has("vl") && has("cv") {
            self.error("E0305", "choose one rough localization: `vl` or `cv`, not both", strategy_span, "two rough poses");
        }
        if has("touch") && !has("vl") && !has("cv") {
            self.diagnostics.push(
                Diagnostic::error(
                    "E0305",
                    "touching needs a rough pose first, from the docking marker or from the camera",
                    strategy_span,
                    "no rough pose",
                )
                .with_hint("write `cv + touch` or `vl + touch`"),
            );
        }
        let mut needs_arm = false;
        if has("vl") {
            if self.lab.bases.is_empty() {
                self.error("E0305", "`vl` localization docks a mobile base, and this lab has none", strategy_span, "no base");
            } else if station_model.dock.is_none() {
                // A station without a dock is never where the base docks: it rides on the base.
                self.diagnostics.push(
                    Diagnostic::error(
                        "E0305",
                        format!("`vl` localization docks the base at `{name}`, and `{name}` has no dock"),
                        strategy_span,
                        "no dock",
                    )
                    .with_hint(format!("give `{name}` a `dock: \"WAYPOINT\"`, or localize it with `cv`")),
                );
            }
            if station_model.vl_marker.is_none() || station_model.at.is_none() {
                let missing: Vec<&str> = [("vl_marker", station_model.vl_marker.is_none()), ("at", station_model.at.is_none())]
                    .iter()
                    .filter(|(_, m)| *m)
                    .map(|(n, _)| *n)
                    .collect();
                self.diagnostics.push(
                    Diagnostic::error(
                        "E0305",
                        format!("`vl` localization of `{name}` needs its {}", missing.join(" and ")),
                        strategy_span,
                        "missing",
                    )
                    .with_hint("`vl_marker` is the docking marker; `at` is the instrument's pose in `world` when docked"),
                );
            }
        }
        if has("cv") {
            needs_arm = true;
            if station_model.marker.is_none() {
                self.diagnostics.push(
                    Diagnostic::error(
                        "E0305",
                        format!("`cv` localization of `{name}` needs its fiducial marker"),
                        strategy_span,
                        "no marker",
                    )
                    .with_hint("add e.g. `marker: aruco(id: 11, size: 30 mm, dict: \"4x4_50\")` to the station"),
                );
            }
            if let Some(a) = arm_index {
                let arm_model = &self.lab.arms[a];
                let has_camera =
                    arm_model.camera.is_some() || self.lab.cameras.iter().any(|c| c.on == Some(Frame::ArmTool(arm_model.name.clone())));
                if !has_camera {
                    self.diagnostics.push(
                        Diagnostic::error(
                            "E0405",
                            format!("arm `{}` carries no camera to see the marker", arm_model.name),
                            arm.map(|a| a.span).unwrap_or(span),
                            "no camera",
                        )
                        .with_hint("give the arm a camera (`camera: NAME`), or localize with an arm that has one"),
                    );
                }
            }
        }
        if has("touch") {
            needs_arm = true;
            if station_model.touch.is_none() {
                self.diagnostics.push(
                    Diagnostic::error(
                        "E0305",
                        format!("`touch` localization of `{name}` needs its touch points"),
                        strategy_span,
                        "no touch points",
                    )
                    .with_hint("add `touch in marker { top: ..., front: ..., side: ... }` to the station"),
                );
            }
            if let Some(a) = arm_index {
                let arm_model = &self.lab.arms[a];
                if !matches!(arm_model.tool, Some(Tool::Probe { .. })) {
                    self.diagnostics.push(
                        Diagnostic::error(
                            "E0405",
                            format!("arm `{}` has no touch probe", arm_model.name),
                            arm.map(|a| a.span).unwrap_or(span),
                            "no probe",
                        )
                        .with_hint("give the arm `tool: probe { tip: 10 mm, stem: 30 mm }`, or touch with an arm that has one"),
                    );
                }
            }
        }
        if needs_arm && arm.is_none() {
            self.diagnostics
                .push(Diagnostic::error("E0305", "this localization uses an arm: say which", span, "no arm").with_hint("add `with ARM`"));
        }
        // On a mobile base, the base must be at the station's dock (which other stations may
        // share).
        let here = self.dock_of(station);
        let base = state.base().clone();
        if !self.lab.bases.is_empty() && here.is_some() && !base.contains(BASE_UNKNOWN) && base.iter().any(|at| Some(at) != here) {
            let elsewhere: Vec<String> = base
                .iter()
                .filter(|at| Some(*at) != here)
                .map(|at| match at {
                    NOT_DOCKED => "not docked".to_string(),
                    dock => self.dock_words(dock),
                })
                .collect();
            let may = if here.is_some_and(|h| base.contains(h)) { "may be" } else { "is" };
            self.diagnostics.push(
                Diagnostic::error(
                    "E0306",
                    format!("the base {may} {} when `{name}` is localized", elsewhere.join(" or ")),
                    station_expr.span,
                    "not docked here",
                )
                .with_hint(format!("`goto {name}` first")),
            );
        }
        if has("touch") {
            if let Some(a) = arm_index {
                self.predict_touch(station, a, strategy_span);
            }
        }
        if let Some(a) = arm_index {
            self.localization_moves(station, a, has("cv"), has("touch"), strategy_span);
        }
        // Docking on the VL marker moves the base: what was localized before is stale.
        if has("vl") {
            state.stale_all();
        }
        self.may_fail("localize", span, state.clone());
        state.set_localized(station, FRESH);
        state
    }

    /// The moves a localization makes are targets too, and the limiter refuses them as it does
    /// any other: with `cv`, the arm takes its camera to look straight down at the marker from
    /// `view_distance` above the station's nominal pose (a target known exactly before the run);
    /// with `touch`, the probe starts `probe_approach` outside each touch point and may travel
    /// three times that, from the rough pose (which is the nominal pose only nominally).
    fn localization_moves(&mut self, station: usize, arm: usize, cv: bool, touch: bool, span: Span) {
        let name = self.lab.stations[station].name.clone();
        let marker = Frame::Marker(name.clone());
        let Some(world_from_marker) = frames::placement(self.lab, &marker).map(|p| p.world_from_frame) else { return };
        let arm_name = self.lab.arms[arm].name.clone();
        if cv {
            let camera = self.lab.cameras.iter().find(|c| c.on == Some(Frame::ArmTool(arm_name.clone()))).cloned();
            if let Some(camera) = camera {
                let view = crate::motion::VIEW_DISTANCE.get();
                let above = world_from_marker.translation.vector + nalgebra::Vector3::new(0.0, 0.0, view);
                let world_from_camera = nalgebra::Isometry3::from_parts(
                    nalgebra::Translation3::from(above),
                    nalgebra::UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0),
                );
                let mount = camera.mount.as_ref().map(|m| m.isometry()).unwrap_or_else(nalgebra::Isometry3::identity);
                let tool = world_from_camera * mount.inverse();
                let what = format!("the camera's view of `{name}`'s marker, {} mm above it,", fmt(view));
                if self.lab.arms[arm].dof == Some(4) {
                    if let Some(tilt) = frames::tilt_in_base(self.lab, &arm_name, &tool, &Frame::World) {
                        if tilt > labflow_cell::limits::LEVEL_TOLERANCE.get() {
                            self.diagnostics.push(
                                Diagnostic::error(
                                    "E0503",
                                    format!(
                                        "`{arm_name}` is a 4-axis arm and keeps its tool level, but looking down at `{name}`'s marker with camera `{}` tilts it by {} deg",
                                        camera.name,
                                        fmt(tilt)
                                    ),
                                    span,
                                    "needs a roll or pitch",
                                )
                                .with_hint(format!("mount the camera looking down: `mount: pose(roll: 180 deg) in {arm_name}.tool`")),
                            );
                        }
                    }
                }
                self.reach_of(arm, nalgebra::Point3::from(tool.translation.vector), &Frame::World, span, &what);
            }
        }
        if touch {
            let (Some(layout), Some(Tool::Probe { tip, .. })) =
                (crate::motion::touch_layout(&self.lab.stations[station]), &self.lab.arms[arm].tool)
            else {
                return;
            };
            let approach = crate::motion::PROBE_APPROACH.get();
            // In the marker frame, which rests on the station's nominal pose: where the probe
            // really goes depends on where the rough localization finds the station.
            let Some(base) = frames::placement(self.lab, &Frame::ArmBase(arm_name.clone())) else { return };
            let base_in_marker = nalgebra::Point3::from((world_from_marker.inverse() * base.world_from_frame).translation.vector);
            // The farthest and the nearest point a touch may take the probe to: its starts, and
            // the ends of its longest travel.
            let mut points: Vec<(f64, nalgebra::Point3<f64>)> = Vec::new();
            for target in layout.probe_targets(&nalgebra::Isometry3::identity(), tip.get() / 2.0, approach) {
                for point in [target.start, target.start + target.direction.into_inner() * 3.0 * approach] {
                    points.push(((point - base_in_marker).norm(), point));
                }
            }
            points.sort_by(|a, b| a.0.total_cmp(&b.0));
            if let (Some(nearest), Some(farthest)) = (points.first().copied(), points.last().copied()) {
                self.reach_of(arm, farthest.1, &marker, span, &format!("the farthest point of the probe's touches of `{name}`"));
                if nearest.0 < self.lab.arms[arm].min_reach.get() {
                    self.reach_of(arm, nearest.1, &marker, span, &format!("the nearest point of the probe's touches of `{name}`"));
                }
            }
        }
    }

    /// Warns when the touch layout cannot meet the station's tolerance: the contact noise of the
    /// arm's probe, propagated through the fit by a quick seeded Monte Carlo, gives the 95th
    /// percentile of the handover error. Each station and arm is predicted once.
    fn predict_touch(&mut self, station: usize, arm: usize, span: Span) {
        let model = &self.lab.stations[station];
        let Some(Tool::Probe { tip, noise, .. }) = &self.lab.arms[arm].tool else { return };
        let noise = *noise;
        let prediction = *self.predicted.entry((station, arm)).or_insert_with(|| {
            let layout = crate::motion::touch_layout(model)?;
            let handover = model.handover.as_ref().map(|h| h.isometry()).unwrap_or_else(nalgebra::Isometry3::identity);
            labflow_cell::geometry::predict_handover_error(&layout, tip.get() / 2.0, &handover, noise.get(), 200, 0x7ac4).ok()
        });
        let Some(prediction) = prediction else { return };
        let tolerance = model.tolerance.clone().unwrap_or(crate::model::DEFAULT_TOLERANCE);
        let position_bad = prediction.position_95 > tolerance.position.get();
        let angle_bad = tolerance.angle.is_some_and(|a| prediction.angle_95 > a.get());
        if position_bad || angle_bad {
            let angle = tolerance.angle.map(|a| format!(", {} deg", crate::units::format_float(a.get()))).unwrap_or_default();
            self.diagnostics.push(
                Diagnostic::warning(
                    "W0308",
                    format!(
                        "touching `{}` is predicted to place within {} mm and {} deg (95%), outside its tolerance of {} mm{angle}",
                        model.name,
                        fmt2(prediction.position_95),
                        fmt2(prediction.angle_95),
                        crate::units::format_float(tolerance.position.get())
                    ),
                    span,
                    format!("with {} mm contact noise", fmt2(noise.get())),
                )
                .with_hint("spread the touch points further apart on larger faces, bring the handover closer to the touched corner, or use a more precise probe"),
            );
        }
    }

    fn action(&mut self, target: &ast::Path, mut state: State) -> State {
        let [base, action] = target.segments.as_slice() else {
            self.error("E0110", format!("`{}` is not an action: write `STATION.ACTION`", target.display()), target.span, "not an action");
            return state;
        };
        let base_expr = Expr { kind: ExprKind::Name(base.name.clone()), span: base.span };
        let typed = self.eval(&base_expr);
        let Some(station) = self.station_of(&typed, base.span, "an action") else {
            state.forget_instruments();
            return state;
        };
        let station_model = &self.lab.stations[station];
        let Some(action_model) = station_model.action(&action.name) else {
            let names: Vec<&str> = station_model.actions.iter().map(|a| a.name.as_str()).collect();
            let mut d = Diagnostic::error(
                "E0110",
                format!("station `{}` has no action `{}`", station_model.name, action.name),
                action.span,
                "no such action",
            );
            if let Some(near) = did_you_mean(&action.name, names.iter().copied()) {
                d = d.with_hint(format!("did you mean `{near}`?"));
            } else if names.is_empty() {
                d = d.with_hint(format!("declare it in the station: `action {} takes 20 s`", action.name));
            } else {
                d = d.with_hint(format!("its actions are {}", names.join(", ")));
            }
            self.diagnostics.push(d);
            // Whichever action was meant, what the instrument does next is unknown.
            state.forget_instrument(station);
            return state;
        };
        let station_name = station_model.name.clone();
        if let Some(role) = action_model.role {
            let (allowed, next, needs) = match role {
                ActionRole::Receive => (IDLE, RECEIVING, "idle, with nothing inside"),
                ActionRole::Run => (LOADED, DONE, "loaded (an item placed in it)"),
                ActionRole::Give => (if station_model.has_role(ActionRole::Run) { DONE } else { LOADED }, GIVING, "done with its item"),
            };
            let current = state.instrument(station);
            if current & INSTRUMENT_UNKNOWN == 0 && current & !allowed != 0 {
                let may = if current & allowed != 0 { "may be" } else { "is" };
                self.diagnostics.push(
                    Diagnostic::error(
                        "E0404",
                        format!(
                            "`{station_name}.{}` needs the instrument {needs}, but it {may} {}",
                            action.name,
                            instrument_state_names(current & !allowed)
                        ),
                        target.span,
                        "out of order",
                    )
                    .with_hint("an instrument goes receive → place → run → give → pick"),
                );
            }
            self.may_fail("action", target.span, state.clone());
            state.set_instrument(station, next);
            return state;
        }
        self.may_fail("action", target.span, state.clone());
        state
    }

    /// Checks a pose an arm goes to: its frame, the station's localization, and the reach.
    fn arm_target(&mut self, arm: usize, target: &Typed, span: Span, state: &State, verb: &str) {
        let arm_name = self.lab.arms[arm].name.clone();
        let frame = match &target.ty {
            Ty::Unknown => return,
            Ty::Pose(Some(frame)) | Ty::Point(Some(frame)) => frame.clone(),
            Ty::Pose(None) | Ty::Point(None) => {
                self.diagnostics.push(
                    Diagnostic::error("E0304", format!("`{verb}` needs a pose with a frame"), span, "no frame")
                        .with_hint("add the frame, e.g. `in world`"),
                );
                return;
            }
            other => {
                self.error("E0201", format!("`{verb}` needs a pose, not a {other}"), span, "not a pose");
                return;
            }
        };
        if !self.frames.linked(&frame, &Frame::ArmBase(arm_name.clone())) {
            self.diagnostics.push(
                Diagnostic::error("E0301", format!("no known transform links `{frame}` to `{arm_name}.base`"), span, format!("in `{frame}`"))
                    .with_hint(format!("mount `{arm_name}` in a frame linked to `{frame}` (`mount: pose(...) in world`), or give the pose in a frame `{arm_name}` knows")),
            );
            return;
        }
        // Every station the frame's place depends on must be localized, and fresh.
        for station in frames::stations_under(self.lab, &frame) {
            let Some(index) = self.lab.stations.iter().position(|s| s.name == station) else { continue };
            let bits = state.localized(index);
            if bits & LOCALIZATION_UNKNOWN != 0 {
                continue;
            }
            let through = if matches!(&frame, Frame::Inst(s) | Frame::Marker(s) if *s == station) {
                String::new()
            } else {
                format!(" (it is placed through `{station}`)")
            };
            if bits & UNLOCALIZED != 0 {
                let may = if bits & !UNLOCALIZED != 0 { "may not be" } else { "is not" };
                self.diagnostics.push(
                    Diagnostic::error(
                        "E0302",
                        format!("`{frame}` {may} known here{through}: `{station}` is localized later or not on every path"),
                        span,
                        "used before `localize`",
                    )
                    .with_hint(format!("`localize {station} using ...` first")),
                );
            } else if bits & STALE != 0 {
                let may = if bits & FRESH != 0 { "may be" } else { "is" };
                self.diagnostics.push(
                    Diagnostic::error(
                        "E0303",
                        format!("`{frame}` {may} stale here{through}: the base moved after `{station}` was localized"),
                        span,
                        "stale frame",
                    )
                    .with_hint(format!("localize `{station}` again after the base arrives")),
                );
            }
        }
        let (position, pose) = match &target.value {
            Some(Value::Pose(p)) => (nalgebra::Point3::new(p.xyz[0], p.xyz[1], p.xyz[2]), p.to_model().map(|m| m.isometry())),
            Some(Value::Point(p, _)) => (nalgebra::Point3::new(p[0], p[1], p[2]), None),
            _ => return,
        };
        // A 4-axis arm keeps its tool level: a target it would have to tilt to is refused by its
        // limiter, so it is an error here.
        if self.lab.arms[arm].dof == Some(4) {
            if let Some(tilt) = pose.as_ref().and_then(|p| frames::tilt_in_base(self.lab, &arm_name, p, &frame)) {
                if tilt > labflow_cell::limits::LEVEL_TOLERANCE.get() {
                    self.diagnostics.push(
                        Diagnostic::error(
                            "E0503",
                            format!("`{arm_name}` is a 4-axis arm and keeps its tool level, but this target tilts it by {} deg", fmt(tilt)),
                            span,
                            "needs a roll or pitch",
                        )
                        .with_hint("a 4-axis arm can only turn its tool about the vertical: give the target a `yaw` and no `roll` or `pitch` (a camera that looks down takes `mount: pose(roll: 180 deg) in ARM.tool`)"),
                    );
                }
            }
        }
        self.reach_of(arm, position, &frame, span, "the target");
        // A pick or a place comes down from above (the executor's approach): that point must be
        // in reach too.
        if matches!(verb, "pick" | "place") {
            let approach = crate::motion::APPROACH.get();
            if let Some(frames::Anchor::Placed(placed)) = frames::anchor(self.lab, &frame) {
                let world = placed.world_from_frame * position + nalgebra::Vector3::new(0.0, 0.0, approach);
                let above = placed.world_from_frame.inverse() * world;
                self.reach_of(arm, above, &frame, span, &format!("the approach {} mm above the target", fmt(approach)));
            }
        }
    }

    /// Checks that a position is in an arm's reach, where that is known before the run.
    fn reach_of(&mut self, arm: usize, position: nalgebra::Point3<f64>, frame: &Frame, span: Span, what: &str) {
        let arm_name = self.lab.arms[arm].name.clone();
        let Some(check) = frames::reach(self.lab, &arm_name, position, frame) else { return };
        let model = self.lab.arms[arm].model.clone().unwrap_or_else(|| arm_name.clone());
        if check.outside() {
            let too_far = check.nearest > check.reach;
            let (verb, limit) = if too_far { ("reaches", fmt(check.reach)) } else { ("cannot come closer than", fmt(check.min_reach)) };
            let message = match &check.on_tool {
                None => format!("{what} is {} mm from `{arm_name}`'s base; `{model}` {verb} {limit} mm", fmt(check.nearest)),
                Some(carrier) => {
                    let (bound, distance) = if too_far { ("at least", check.nearest) } else { ("at most", check.farthest) };
                    format!(
                        "wherever `{carrier}`'s tool is, {what} is {bound} {} mm from `{arm_name}`'s base; `{model}` {verb} {limit} mm",
                        fmt(distance)
                    )
                }
            };
            if check.nominal {
                self.diagnostics.push(
                    Diagnostic::warning("W0503", format!("{message} (at the station's nominal pose)"), span, "nominally out of reach")
                        .with_hint("the station's real pose comes from localization; check its `at` and `handover`"),
                );
            } else {
                self.diagnostics
                    .push(Diagnostic::error("E0501", message, span, "out of reach").with_hint("move the target, or mount the arm closer"));
            }
        } else if check.near_edge() {
            self.diagnostics.push(
                Diagnostic::warning(
                    "W0502",
                    format!("{what} is {} mm from `{arm_name}`'s base, within 5% of the {} mm reach", fmt(check.nearest), fmt(check.reach)),
                    span,
                    "at the edge of reach",
                )
                .with_hint("near the edge of the envelope the arm moves slowly and the disturbances of a real cell can push it out"),
            );
        }
    }

    /// What `pick ... from X` or `place ... at X` goes to: a pose, and the station if it is one.
    fn target_of(&mut self, expr: &Expr) -> (Typed, Option<usize>) {
        let typed = self.eval(expr);
        let station_of_frame = |lab: &Lab, ty: &Ty| match ty {
            Ty::Pose(Some(Frame::Inst(s))) => lab.stations.iter().position(|st| st.name == *s),
            _ => None,
        };
        match (&typed.ty, &typed.value) {
            (Ty::Entity(Kind::Storage), Some(Value::Entity(_, name))) => {
                let pose = self.lab.storage(name).map(|s| s.at.clone());
                match pose {
                    Some(p) => {
                        (Typed::constant(Ty::Pose(Some(p.frame.clone())), Value::Pose(crate::types::PoseValue::from_model(&p))), None)
                    }
                    None => (Typed::unknown(), None),
                }
            }
            (Ty::Entity(Kind::Station), Some(Value::Entity(_, name))) => {
                let station = self.lab.stations.iter().position(|s| s.name == *name);
                let handover = station.and_then(|i| self.lab.stations[i].handover.clone());
                match handover {
                    Some(p) => {
                        (Typed::constant(Ty::Pose(Some(p.frame.clone())), Value::Pose(crate::types::PoseValue::from_model(&p))), station)
                    }
                    None => {
                        self.diagnostics.push(
                            Diagnostic::error("E0110", format!("station `{name}` has no handover pose"), expr.span, "no handover")
                                .with_hint("add `handover: pose(...) in inst` to the station"),
                        );
                        (Typed::unknown(), None)
                    }
                }
            }
            (Ty::Detection(frame), _) => (Typed::dynamic(Ty::Pose(Some(frame.clone()))), None),
            (ty, _) => {
                let station = station_of_frame(self.lab, ty);
                (typed, station)
            }
        }
    }

    fn gripper_of(&mut self, arm: usize, span: Span) -> Option<Gripper> {
        let arm_model = &self.lab.arms[arm];
        match &arm_model.gripper {
            Some(g) => Some(g.clone()),
            None => {
                self.diagnostics.push(
                    Diagnostic::error("E0405", format!("arm `{}` has no gripper", arm_model.name), span, "no gripper")
                        .with_hint("give the arm `gripper: fingers { open: 130 mm }` or `gripper: vacuum { output: 1 }`"),
                );
                None
            }
        }
    }

    /// Declares or finds the item a `pick` or `grip` takes.
    fn take_item(&mut self, item: &ast::ItemDecl, source_labware: Option<String>) -> Option<String> {
        match &item.labware {
            Some(labware) => {
                let kind = match self.symbols.model(self.module, &labware.name) {
                    Some(model) if model.kind == ModelKind::Labware => {
                        self.references.push(Reference { use_span: labware.span, def_span: model.decl.name.span });
                        Some(model.name.clone())
                    }
                    Some(model) => {
                        self.error(
                            "E0201",
                            format!("`{}` is a {}, not a labware", model.name, model.kind.keyword()),
                            labware.span,
                            "not labware",
                        );
                        None
                    }
                    None => {
                        let labware_names: Vec<&str> = self.lab.labware.iter().map(|l| l.name.as_str()).collect();
                        let mut d = Diagnostic::error("E0101", format!("unknown labware `{}`", labware.name), labware.span, "not found");
                        if let Some(near) = did_you_mean(&labware.name, labware_names.iter().copied()) {
                            d = d.with_hint(format!("did you mean `{near}`?"));
                        } else {
                            d = d.with_hint(format!("import it, e.g. `use std::labware::{}`", labware.name));
                        }
                        self.diagnostics.push(d);
                        None
                    }
                };
                if let (Some(kind), Some(holds)) = (&kind, &source_labware) {
                    if kind != holds {
                        self.error(
                            "E0201",
                            format!("this storage holds `{holds}`, not `{kind}`"),
                            labware.span,
                            format!("expected `{holds}`"),
                        );
                    }
                }
                self.bind(&item.name, Typed::dynamic(Ty::Item), true);
            }
            None => match self.lookup_binding(&item.name.name).map(|b| (b.typed.ty.clone(), b.def)) {
                Some((Ty::Item | Ty::Detection(_) | Ty::Unknown, def)) => {
                    self.references.push(Reference { use_span: item.name.span, def_span: def });
                }
                Some((other, _)) => {
                    self.error(
                        "E0201",
                        format!("`{}` is a {other}, not something a gripper can hold", item.name.name),
                        item.name.span,
                        "not an item",
                    );
                    return None;
                }
                None => {
                    if let Some(entity) = self.symbols.entity(&item.name.name) {
                        self.error(
                            "E0201",
                            format!("`{}` is a {}, not something a gripper can hold", item.name.name, entity.kind.keyword()),
                            item.name.span,
                            "not an item",
                        );
                        return None;
                    }
                    self.bind(&item.name, Typed::dynamic(Ty::Item), true);
                }
            },
        }
        Some(item.name.name.clone())
    }

    fn pick(&mut self, item: &ast::ItemDecl, from: &Expr, arm: &Ident, span: Span, mut state: State) -> State {
        let arm_index = self.arm(arm);
        let source_labware = match self.eval_quiet_storage(from) {
            Some(storage) => self.lab.storage(&storage).and_then(|s| s.holds.as_ref().map(|(_, l)| l.clone())),
            None => None,
        };
        let (target, station) = self.target_of(from);
        let name = self.take_item(item, source_labware);
        if target.ty.is_unknown() && station.is_none() {
            // Picked from somewhere already reported: perhaps a station's handover.
            state.forget_instruments();
        }
        let Some(arm_index) = arm_index else {
            // Some arm, already reported, now holds the item.
            state.forget_holds();
            return state;
        };
        self.arm_target(arm_index, &target, from.span, &state, "pick");
        if self.gripper_of(arm_index, arm.span).is_none() {
            return state;
        }
        let holds = self.holds(&state, arm_index);
        if !holds.contains(&Hold::Unknown) && holds.iter().any(|h| *h != Hold::Empty) {
            let what: Vec<String> = holds.iter().filter(|h| **h != Hold::Empty).map(hold_words).collect();
            let may = if holds.contains(&Hold::Empty) { "may already hold" } else { "already holds" };
            self.diagnostics.push(
                Diagnostic::error("E0402", format!("`{}` {may} {} here", arm.name, what.join(" or ")), span, "gripper not empty")
                    .with_hint("place or release what it holds first"),
            );
        }
        self.may_fail("pick", span, state.clone());
        if let Some(station) = station {
            self.instrument_handover(station, false, name.as_deref(), from.span, &mut state);
        }
        self.set_hold(&mut state, arm_index, name.map(Hold::Item).unwrap_or(Hold::Something));
        state
    }

    /// The storage an expression names, without reporting anything.
    fn eval_quiet_storage(&mut self, expr: &Expr) -> Option<String> {
        match &expr.kind {
            ExprKind::Name(name) if self.lookup_binding(name).is_none() => match self.symbols.entity(name) {
                Some(entity) if entity.kind == Kind::Storage => Some(entity.name.clone()),
                _ => None,
            },
            _ => None,
        }
    }

    /// A place at (or pick from) a station's handover moves its instrument along.
    fn instrument_handover(&mut self, station: usize, placing: bool, item: Option<&str>, span: Span, state: &mut State) {
        let model = &self.lab.stations[station];
        let (allowed, next, needs) = if placing {
            (
                if model.has_role(ActionRole::Receive) { RECEIVING } else { IDLE },
                LOADED,
                if model.has_role(ActionRole::Receive) { "open to receive (after `receive`)" } else { "idle" },
            )
        } else if model.has_role(ActionRole::Give) {
            (GIVING, IDLE, "presenting its item (after `give`)")
        } else if model.has_role(ActionRole::Run) {
            (DONE, IDLE, "done running (after `run`)")
        } else {
            (LOADED, IDLE, "loaded")
        };
        let current = state.instrument(station);
        if current & INSTRUMENT_UNKNOWN == 0 && current & !allowed != 0 {
            let may = if current & allowed != 0 { "may be" } else { "is" };
            // Named as the protocol names it: `tube`, not "a plate".
            let what = item.map(|i| format!("`{i}`")).unwrap_or_else(|| "an item".to_string());
            let (verb, preposition) = if placing { ("place", "at") } else { ("pick", "from") };
            self.diagnostics.push(
                Diagnostic::error(
                    "E0404",
                    format!(
                        "to {verb} {what} {preposition} `{}` it must be {needs}, but it {may} {}",
                        model.name,
                        instrument_state_names(current & !allowed)
                    ),
                    span,
                    "out of order",
                )
                .with_hint("an instrument goes receive → place → run → give → pick"),
            );
        }
        state.set_instrument(station, next);
    }

    fn place(&mut self, item: &Ident, at: &Expr, arm: &Ident, span: Span, mut state: State) -> State {
        let arm_index = self.arm(arm);
        match self.lookup_binding(&item.name).map(|b| (b.typed.ty.clone(), b.def)) {
            Some((Ty::Item | Ty::Detection(_) | Ty::Unknown, def)) => {
                self.references.push(Reference { use_span: item.span, def_span: def })
            }
            Some((other, _)) => {
                self.error("E0201", format!("`{}` is a {other}, not something a gripper holds", item.name), item.span, "not an item")
            }
            None => {
                let mut d = Diagnostic::error("E0101", format!("unknown item `{}`", item.name), item.span, "never picked");
                let candidates: Vec<String> =
                    self.scopes.iter().flat_map(|s| s.iter().filter(|(_, b)| b.item).map(|(n, _)| n.clone())).collect();
                if let Some(near) = did_you_mean(&item.name, candidates.iter().map(String::as_str)) {
                    d = d.with_hint(format!("did you mean `{near}`?"));
                } else {
                    d = d.with_hint("an item gets its name where it is picked: `pick NAME: LABWARE from ...`");
                }
                self.diagnostics.push(d);
            }
        }
        let (target, station) = self.target_of(at);
        if target.ty.is_unknown() && station.is_none() {
            // Placed somewhere already reported: perhaps at a station's handover.
            state.forget_instruments();
        }
        let Some(arm_index) = arm_index else {
            state.forget_holds();
            return state;
        };
        self.arm_target(arm_index, &target, at.span, &state, "place");
        if self.gripper_of(arm_index, arm.span).is_none() {
            return state;
        }
        let holds = self.holds(&state, arm_index);
        let this = Hold::Item(item.name.clone());
        if holds.contains(&Hold::Unknown) {
            // What it holds follows from an earlier mistake: nothing to say.
        } else if holds.contains(&Hold::Empty) {
            let may = if holds.len() > 1 { "may be empty" } else { "is empty" };
            self.diagnostics.push(
                Diagnostic::error(
                    "E0401",
                    format!("`{}`'s gripper {may} here, so there is nothing to place", arm.name),
                    span,
                    "nothing to place",
                )
                .with_hint(format!("`pick {} from ... with {}` first", item.name, arm.name)),
            );
        } else if holds.iter().any(|h| *h != this && *h != Hold::Something) {
            let what: Vec<String> = holds.iter().filter(|h| **h != this).map(hold_words).collect();
            self.diagnostics.push(Diagnostic::error(
                "E0403",
                format!("`{}` holds {}, not `{}`", arm.name, what.join(" or "), item.name),
                item.span,
                "not the item held",
            ));
        }
        // A failed place (a stopped move, a collision) leaves the item in the gripper.
        self.may_fail("place", span, state.clone());
        if let Some(station) = station {
            self.instrument_handover(station, true, Some(&item.name), at.span, &mut state);
        }
        self.set_hold(&mut state, arm_index, Hold::Empty);
        state
    }

    fn grip(&mut self, item: Option<&ast::ItemDecl>, arm: &Ident, span: Span, mut state: State) -> State {
        let name = item.and_then(|i| self.take_item(i, None));
        let Some(arm_index) = self.arm(arm) else {
            state.forget_holds();
            return state;
        };
        if self.gripper_of(arm_index, arm.span).is_none() {
            return state;
        }
        let holds = self.holds(&state, arm_index);
        if !holds.contains(&Hold::Unknown) && holds.iter().any(|h| *h != Hold::Empty) {
            let what: Vec<String> = holds.iter().filter(|h| **h != Hold::Empty).map(hold_words).collect();
            let may = if holds.contains(&Hold::Empty) { "may already hold" } else { "already holds" };
            self.error("E0402", format!("`{}` {may} {} here", arm.name, what.join(" or ")), span, "gripper not empty");
        }
        self.may_fail("grip", span, state.clone());
        self.set_hold(&mut state, arm_index, name.map(Hold::Item).unwrap_or(Hold::Something));
        state
    }

    fn release(&mut self, item: Option<&Ident>, arm: &Ident, span: Span, mut state: State) -> State {
        let Some(arm_index) = self.arm(arm) else {
            state.forget_holds();
            return state;
        };
        if self.gripper_of(arm_index, arm.span).is_none() {
            return state;
        }
        let holds = self.holds(&state, arm_index);
        if holds.contains(&Hold::Unknown) {
        } else if holds.contains(&Hold::Empty) {
            let may = if holds.len() > 1 { "may be empty" } else { "is empty" };
            self.error("E0401", format!("`{}`'s gripper {may} here, so there is nothing to release", arm.name), span, "nothing to release");
        } else if let Some(item) = item {
            let this = Hold::Item(item.name.clone());
            if holds.iter().any(|h| *h != this && *h != Hold::Something) {
                let what: Vec<String> = holds.iter().filter(|h| **h != this).map(hold_words).collect();
                self.error(
                    "E0403",
                    format!("`{}` holds {}, not `{}`", arm.name, what.join(" or "), item.name),
                    item.span,
                    "not the item held",
                );
            }
        }
        self.set_hold(&mut state, arm_index, Hold::Empty);
        state
    }

    fn scan(&mut self, scan: &ast::Scan, state: State) -> (Typed, State) {
        if scan.kind.name != "qr" {
            let mut d = Diagnostic::error("E0101", format!("unknown scan `{}`", scan.kind.name), scan.kind.span, "not a scan kind")
                .with_hint("write `scan qr on ZONE with CAMERA`");
            if let Some(near) = did_you_mean(&scan.kind.name, ["qr"]) {
                d = d.with_hint(format!("did you mean `{near}`?"));
            }
            self.diagnostics.push(d);
        }
        let zone_typed = self.eval(&scan.zone);
        let camera_expr = Expr { kind: ExprKind::Name(scan.camera.name.clone()), span: scan.camera.span };
        let camera_typed = self.eval(&camera_expr);
        let zone = match (&zone_typed.ty, &zone_typed.value) {
            (Ty::Entity(Kind::Zone), Some(Value::Entity(_, name))) => self.lab.zone(name).cloned(),
            (Ty::Unknown, _) => None,
            (other, _) => {
                self.error("E0201", format!("`scan` looks at a zone, not a {other}"), scan.zone.span, "not a zone");
                None
            }
        };
        let camera = match (&camera_typed.ty, &camera_typed.value) {
            (Ty::Entity(Kind::Camera), Some(Value::Entity(_, name))) => Some(name.clone()),
            (Ty::Unknown, _) => None,
            (other, _) => {
                self.error("E0201", format!("`scan ... with` names a camera, not a {other}"), scan.camera.span, "not a camera");
                None
            }
        };
        let Some(zone) = zone else { return (Typed::dynamic(Ty::List(Box::new(Ty::Unknown))), state) };
        if let Some(camera) = &camera {
            if *camera != zone.camera {
                self.diagnostics.push(
                    Diagnostic::error(
                        "E0309",
                        format!("zone `{}` is watched by camera `{}`, not `{camera}`", zone.name, zone.camera),
                        scan.camera.span,
                        "another camera",
                    )
                    .with_hint(format!("scan with `{}`, or change the zone's `camera`", zone.camera)),
                );
            }
            // The camera's arm goes to the observation pose.
            let on = self.lab.camera(camera).and_then(|c| c.on.clone());
            if let Some(Frame::ArmTool(arm)) = on {
                if let Some(arm_index) = self.lab.arms.iter().position(|a| a.name == arm) {
                    let observe = Typed::constant(
                        Ty::Pose(Some(zone.observe.frame.clone())),
                        Value::Pose(crate::types::PoseValue::from_model(&zone.observe)),
                    );
                    self.arm_target(arm_index, &observe, scan.zone.span, &state, "observe");
                }
            }
        }
        self.may_fail("scan", scan.span, state.clone());
        (Typed::dynamic(Ty::List(Box::new(Ty::Detection(zone.frame.clone())))), state)
    }

    fn measure(&mut self, measure: &ast::Measure, state: State) -> (Typed, State) {
        let source = self.eval(&measure.source);
        let frame = match &source.ty {
            Ty::LivePose(frame) => Some(frame.clone()),
            Ty::Unknown => None,
            other => {
                self.diagnostics.push(
                    Diagnostic::error(
                        "E0201",
                        format!("`measure` reads a live pose such as a scanner's, not a {other}"),
                        measure.source.span,
                        "not measurable",
                    )
                    .with_hint("write e.g. `measure pls.pose over 30 frames reject iqr(1.5)`"),
                );
                None
            }
        };
        let frames = self.eval(&measure.frames);
        if self.expect_type(&frames, &Ty::Count, measure.frames.span, "the number of frames") {
            match frames.value.as_ref().and_then(crate::lab::as_count) {
                Some(0) => self.error("E0205", "`measure` needs at least one frame", measure.frames.span, "zero frames"),
                Some(n) if n > crate::bounds::MAX_FRAMES => self.error(
                    "E0205",
                    format!(
                        "`measure` takes at most {} frames, not {}",
                        crate::units::format_count(crate::bounds::MAX_FRAMES),
                        crate::units::format_count(n)
                    ),
                    measure.frames.span,
                    "too many frames",
                ),
                _ => {}
            }
        }
        if let Some(reject) = &measure.reject {
            let filter = self.eval(reject);
            self.expect_type(&filter, &Ty::Filter, reject.span, "the outlier filter");
        }
        self.may_fail("measure", measure.span, state.clone());
        (frame.map(|f| Typed::dynamic(Ty::Pose(Some(f)))).unwrap_or_else(Typed::unknown), state)
    }
}

fn hold_words(hold: &Hold) -> String {
    match hold {
        Hold::Empty => "nothing".to_string(),
        Hold::Unknown => "something unknown".to_string(),
        Hold::Item(name) => format!("`{name}`"),
        Hold::Something => "something".to_string(),
    }
}

/// A duration far beyond any a run takes, as a person reads it.
fn long_duration(seconds: f64) -> String {
    let hours = seconds / 3600.0;
    if hours < 1e7 {
        format!("{} h", crate::units::format_count(hours.round() as u64))
    } else {
        format!("{:.1e} years", hours / 8760.0)
    }
}

fn fmt(value: f64) -> String {
    crate::units::format_float((value * 10.0).round() / 10.0)
}

fn fmt2(value: f64) -> String {
    crate::units::format_float((value * 100.0).round() / 100.0)
}

/// Zones whose `.empty` a condition reads.
fn zones_read(expr: &Expr, out: &mut Vec<(String, Span)>) {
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

/// Whether a body scans the zone anywhere (including nested blocks).
fn body_scans(body: &Body, zone: &str) -> bool {
    body.stmts.iter().any(|stmt| stmt_scans(stmt, zone))
}

fn stmt_scans(stmt: &Stmt, zone: &str) -> bool {
    let scans = |scan: &ast::Scan| matches!(&scan.zone.kind, ExprKind::Name(z) if z == zone);
    let in_rhs = |rhs: &Rhs| matches!(rhs, Rhs::Scan(s) if scans(s));
    let own = match &stmt.kind {
        StmtKind::Scan(scan) => scans(scan),
        StmtKind::Let { value, .. } => in_rhs(value),
        StmtKind::For { iter, body, .. } => in_rhs(iter) || body_scans(body, zone),
        StmtKind::Repeat { body, .. } | StmtKind::RepeatUntil { body, .. } => body_scans(body, zone),
        StmtKind::If { branches, else_body } => {
            branches.iter().any(|(_, b)| body_scans(b, zone)) || else_body.as_ref().is_some_and(|b| body_scans(b, zone))
        }
        _ => false,
    };
    own || stmt.recover.as_ref().is_some_and(|b| body_scans(b, zone))
}
