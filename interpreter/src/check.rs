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
use labflow_grammar::ast::{self, Body, Expr, ExprKind, Ident, Rhs, Stmt, StmtKind};
use labflow_grammar::{did_you_mean, Diagnostic, Span};
use std::collections::{BTreeSet, HashMap};

/// Statement visits allowed for one program before the checker gives up (`W0002`). Real
/// protocols use a tiny fraction; this only bounds pathological nesting.
pub const FUEL: u64 = 1_000_000;

/// Lists longer than this are not followed element by element.
const UNROLL_LIMIT: usize = 256;

/// Passes over a loop body before its state is taken as stable.
const MAX_LOOP_PASSES: usize = 6;

#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Hold {
    Empty,
    Item(String),
    /// Gripped without a name (`grip with r`).
    Something,
}

// Instrument states, as bits.
const IDLE: u8 = 1;
const RECEIVING: u8 = 2;
const LOADED: u8 = 4;
const DONE: u8 = 8;
const GIVING: u8 = 16;

// Localization states, as bits.
const UNLOCALIZED: u8 = 1;
const FRESH: u8 = 2;
const STALE: u8 = 4;

/// The abstract state at one point of a protocol, packed into words of bits so that joining
/// two states is one `or` per word: the grippers' possible holds (one word per arm), each
/// instrument's possible states and localization states (a word per station each), and where the
/// base may be docked (one word: bit 0 for "not docked", bit 1 + i for station i).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct State {
    words: Vec<u64>,
    arms: usize,
    stations: usize,
}

// Gripper holds, as bits: empty, something unnamed, then one bit per item name.
const HOLD_EMPTY: u64 = 1;
const HOLD_SOMETHING: u64 = 2;
const FIRST_ITEM_BIT: usize = 2;

impl State {
    fn initial(lab: &Lab) -> State {
        let (arms, stations) = (lab.arms.len(), lab.stations.len());
        let mut words = vec![HOLD_EMPTY; arms];
        words.extend(std::iter::repeat_n(u64::from(IDLE), stations));
        words.extend(std::iter::repeat_n(u64::from(UNLOCALIZED), stations));
        words.push(1);
        State { words, arms, stations }
    }

    fn join(&self, other: &State) -> State {
        let mut out = self.clone();
        out.join_with(other);
        out
    }

    fn join_with(&mut self, other: &State) {
        for (a, b) in self.words.iter_mut().zip(&other.words) {
            *a |= b;
        }
    }

    fn holds_bits(&self, arm: usize) -> u64 {
        self.words[arm]
    }

    fn set_holds_bits(&mut self, arm: usize, bits: u64) {
        self.words[arm] = bits;
    }

    fn instrument(&self, station: usize) -> u8 {
        self.words[self.arms + station] as u8
    }

    fn set_instrument(&mut self, station: usize, bits: u8) {
        self.words[self.arms + station] = u64::from(bits);
    }

    fn localized(&self, station: usize) -> u8 {
        self.words[self.arms + self.stations + station] as u8
    }

    fn set_localized(&mut self, station: usize, bits: u8) {
        self.words[self.arms + self.stations + station] = u64::from(bits);
    }

    /// The base moved: every fresh localization is stale now.
    fn stale_all(&mut self) {
        for station in 0..self.stations {
            let bits = self.localized(station);
            if bits & FRESH != 0 {
                self.set_localized(station, (bits & !FRESH) | STALE);
            }
        }
    }

    /// Where the base may be docked: `None` for nowhere in particular.
    fn base_at(&self) -> Vec<Option<usize>> {
        let word = self.words[self.words.len() - 1];
        let mut out = Vec::new();
        if word & 1 != 0 {
            out.push(None);
        }
        for station in 0..self.stations.min(63) {
            if word & (1 << (station + 1)) != 0 {
                out.push(Some(station));
            }
        }
        out
    }

    fn set_base_at(&mut self, at: Option<usize>) {
        let last = self.words.len() - 1;
        // Stations past the 63rd are not told apart from "anywhere".
        self.words[last] = match at {
            Some(station) if station < 63 => 1 << (station + 1),
            _ => 1,
        };
    }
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

fn instrument_state_names(bits: u8) -> String {
    let names =
        [(IDLE, "idle"), (RECEIVING, "open to receive"), (LOADED, "loaded"), (DONE, "done running"), (GIVING, "presenting the plate")];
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
    out_of_fuel: bool,
    /// For each enclosing handler, innermost last: the join of the states its failures leave.
    collectors: Vec<Option<State>>,
    /// The predicted touch localization error of each station and arm pair (`None` when it
    /// cannot be predicted), computed once: a loop's body is checked more than once, and the
    /// diagnostics of all but its last pass are dropped, so the warning is issued on every
    /// pass and duplicates are removed with the others at the end.
    predicted: HashMap<(usize, usize), Option<labflow_drivers::geometry::Prediction>>,
    /// Item names, by the bit they have in a gripper's holds.
    items: Vec<String>,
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
            out_of_fuel: false,
            collectors: Vec::new(),
            predicted: HashMap::new(),
            items: Vec::new(),
        }
    }

    pub fn fuel_left(&self) -> u64 {
        self.fuel
    }

    fn error(&mut self, code: &'static str, message: impl Into<String>, span: Span, label: impl Into<String>) {
        self.diagnostics.push(Diagnostic::error(code, message, span, label));
    }

    /// The bit of a hold. Past 62 item names, further names share the "something" bit: the
    /// checker then cannot tell them apart, but never reports a wrong error because of it.
    fn hold_bit(&mut self, hold: &Hold) -> u64 {
        match hold {
            Hold::Empty => HOLD_EMPTY,
            Hold::Something => HOLD_SOMETHING,
            Hold::Item(name) => {
                let index = match self.items.iter().position(|n| n == name) {
                    Some(i) => i,
                    None => {
                        self.items.push(name.clone());
                        self.items.len() - 1
                    }
                };
                if index + FIRST_ITEM_BIT < 64 {
                    1 << (index + FIRST_ITEM_BIT)
                } else {
                    HOLD_SOMETHING
                }
            }
        }
    }

    /// What a gripper may hold, decoded.
    fn holds(&self, state: &State, arm: usize) -> BTreeSet<Hold> {
        let bits = state.holds_bits(arm);
        let mut out = BTreeSet::new();
        if bits & HOLD_EMPTY != 0 {
            out.insert(Hold::Empty);
        }
        if bits & HOLD_SOMETHING != 0 {
            out.insert(Hold::Something);
        }
        for (i, name) in self.items.iter().enumerate().take(64 - FIRST_ITEM_BIT) {
            if bits & (1 << (i + FIRST_ITEM_BIT)) != 0 {
                out.insert(Hold::Item(name.clone()));
            }
        }
        out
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
            if !self.out_of_fuel {
                self.out_of_fuel = true;
                self.diagnostics.push(
                    Diagnostic::warning("W0002", "this protocol is too complex to check completely", span, "checking stopped here")
                        .with_hint("deeply nested loops multiply the work; the rest of the protocol was not checked"),
                );
            }
            return false;
        }
        self.fuel -= 1;
        true
    }

    // --- protocols ----------------------------------------------------------------------------

    /// Checks one protocol.
    pub fn protocol(&mut self, protocol: &ast::Protocol) {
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
            // Parameters can be changed for a run, so their values are not known here.
            self.bind(&param.name, Typed::dynamic(ty.unwrap_or(Ty::Unknown)), false);
        }
        let state = State::initial(self.lab);
        self.block(&protocol.body, state);
        self.scopes.pop();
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

    fn stmt(&mut self, stmt: &Stmt, state: State) -> State {
        if !self.use_fuel(stmt.head_span) {
            return state;
        }
        let handled = stmt.retry.is_some() || stmt.recover.is_some();
        if let Some(retry) = &stmt.retry {
            let typed = self.eval(retry);
            if self.expect_type(&typed, &Ty::Count, retry.span, "the number of retries") {
                if let Some(Value::Num(n)) = &typed.value {
                    if n.as_count() == Some(0) {
                        self.diagnostics.push(Diagnostic::warning("W0603", "`retry 0` never retries", retry.span, "zero retries"));
                    }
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
            let mut passes = 0;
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
                passes += 1;
                if next == entry || passes >= MAX_LOOP_PASSES {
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
                if let Some(speed) = speed {
                    let typed = self.eval(speed);
                    if let Some(Some(value)) = self.require_quantity(&typed, Dim::SPEED, speed.span, "the speed") {
                        let limit = self.lab.arms[arm_index].max_speed;
                        if value <= 0.0 {
                            self.error("E0205", "a speed must be larger than zero", speed.span, "not positive");
                        } else if let Some(limit) = limit.filter(|l| value > *l) {
                            self.diagnostics.push(
                                Diagnostic::error(
                                    "E0205",
                                    format!("{} mm/s is above `{}`'s limit of {} mm/s", fmt(value), arm.name, fmt(limit)),
                                    speed.span,
                                    "too fast",
                                )
                                .with_hint("lower the speed, or raise the arm's `max_speed` if the cell allows it"),
                            );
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
                        state
                    }
                    Some(n) => self.repeat_known(body, state, n),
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
                    Some(Value::List(items)) if items.len() <= UNROLL_LIMIT => {
                        let mut state = state;
                        for item in items {
                            state = self.block_with(body, state, var, Typed::constant(item_ty.clone(), item.clone()));
                        }
                        state
                    }
                    _ => self.loop_body(body, state, false, Some((var, Typed::dynamic(item_ty)))),
                }
            }
            StmtKind::If { branches, else_body } => {
                let mut outs = Vec::new();
                let mut always_taken = false;
                for (cond, body) in branches {
                    let typed = self.eval(cond);
                    self.expect_type(&typed, &Ty::Bool, cond.span, "the condition");
                    let out = self.block(body, state.clone());
                    match typed.value {
                        Some(Value::Bool(false)) => {}
                        Some(Value::Bool(true)) => {
                            outs.push(out);
                            always_taken = true;
                            break;
                        }
                        _ => outs.push(out),
                    }
                }
                if !always_taken {
                    match else_body {
                        Some(body) => outs.push(self.block(body, state.clone())),
                        None => outs.push(state.clone()),
                    }
                }
                join_all(&outs).unwrap_or(state)
            }
            StmtKind::Wait { duration } => {
                let typed = self.eval(duration);
                if let Some(Some(v)) = self.require_quantity(&typed, Dim::DURATION, duration.span, "`wait`") {
                    if v < 0.0 {
                        self.error("E0205", "cannot wait a negative time", duration.span, "negative");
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
        let mut passes = 0;
        loop {
            let mark = self.diagnostics.len();
            let out = match &var {
                Some((ident, typed)) => self.block_with(body, head.clone(), ident, typed.clone()),
                None => self.block(body, head.clone()),
            };
            let next = head.join(&out);
            passes += 1;
            if next == head || passes >= MAX_LOOP_PASSES || self.out_of_fuel {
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
            if done as usize >= UNROLL_LIMIT || self.out_of_fuel {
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
        let Some(station) = self.station_of(&typed, target.span, "`goto`") else { return state };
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
        failed.set_base_at(None);
        self.may_fail("goto", span, failed);
        state.set_base_at(Some(station));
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
        let Some(station) = station else { return state };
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
        // On a mobile base, the station must be where the base is.
        let base_at = state.base_at();
        if !self.lab.bases.is_empty() && station_model.dock.is_some() && !base_at.iter().all(|at| *at == Some(station)) {
            let elsewhere: Vec<String> = base_at
                .iter()
                .filter(|at| **at != Some(station))
                .map(|at| match at {
                    Some(other) => format!("at `{}`", self.lab.stations[*other].name),
                    None => "not docked".to_string(),
                })
                .collect();
            let may = if base_at.contains(&Some(station)) { "may be" } else { "is" };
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
        self.may_fail("localize", span, state.clone());
        state.set_localized(station, FRESH);
        state
    }

    /// Warns when the touch layout cannot meet the station's tolerance: the contact noise of the
    /// arm's probe, propagated through the fit by a quick seeded Monte Carlo, gives the 95th
    /// percentile of the handover error. Each station and arm is predicted once.
    fn predict_touch(&mut self, station: usize, arm: usize, span: Span) {
        let model = &self.lab.stations[station];
        let Some(Tool::Probe { tip, noise, .. }) = &self.lab.arms[arm].tool else { return };
        let noise = *noise;
        let prediction = *self.predicted.entry((station, arm)).or_insert_with(|| {
            let layout = crate::exec::touch_layout(model)?;
            let handover = model.handover.as_ref().map(|h| h.isometry()).unwrap_or_else(nalgebra::Isometry3::identity);
            labflow_drivers::geometry::predict_handover_error(&layout, tip / 2.0, &handover, noise, 200, 0x7ac4).ok()
        });
        let Some(prediction) = prediction else { return };
        let tolerance = model.tolerance.clone().unwrap_or(crate::model::Tolerance { position: 1.5, angle: None });
        let position_bad = prediction.position_95 > tolerance.position;
        let angle_bad = tolerance.angle.is_some_and(|a| prediction.angle_95 > a);
        if position_bad || angle_bad {
            let angle = tolerance.angle.map(|a| format!(", {} deg", crate::units::format_float(a))).unwrap_or_default();
            self.diagnostics.push(
                Diagnostic::warning(
                    "W0308",
                    format!(
                        "touching `{}` is predicted to place within {} mm and {} deg (95%), outside its tolerance of {} mm{angle}",
                        model.name,
                        fmt2(prediction.position_95),
                        fmt2(prediction.angle_95),
                        crate::units::format_float(tolerance.position)
                    ),
                    span,
                    format!("with {} mm contact noise", fmt2(noise)),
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
        let Some(station) = self.station_of(&typed, base.span, "an action") else { return state };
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
            return state;
        };
        let station_name = station_model.name.clone();
        if let Some(role) = action_model.role {
            let (allowed, next, needs) = match role {
                ActionRole::Receive => (IDLE, RECEIVING, "idle, with no plate inside"),
                ActionRole::Run => (LOADED, DONE, "loaded with a plate"),
                ActionRole::Give => (if station_model.has_role(ActionRole::Run) { DONE } else { LOADED }, GIVING, "done with its plate"),
            };
            let current = state.instrument(station);
            if current & !allowed != 0 {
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
        if let Frame::Inst(station) | Frame::Marker(station) = &frame {
            if let Some(index) = self.lab.stations.iter().position(|s| s.name == *station) {
                let bits = state.localized(index);
                if bits & UNLOCALIZED != 0 {
                    let may = if bits & !UNLOCALIZED != 0 { "may not be" } else { "is not" };
                    self.diagnostics.push(
                        Diagnostic::error(
                            "E0302",
                            format!("`{frame}` {may} known here: `{station}` is localized later or not on every path"),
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
                            format!("`{frame}` {may} stale: the base moved after `{station}` was localized"),
                            span,
                            "stale frame",
                        )
                        .with_hint(format!("localize `{station}` again after the base arrives")),
                    );
                }
            }
        }
        let position = match &target.value {
            Some(Value::Pose(p)) => nalgebra::Point3::new(p.xyz[0], p.xyz[1], p.xyz[2]),
            Some(Value::Point(p, _)) => nalgebra::Point3::new(p[0], p[1], p[2]),
            _ => return,
        };
        let Some(check) = frames::reach(self.lab, &arm_name, position, &frame) else { return };
        let model = self.lab.arms[arm].model.clone().unwrap_or_else(|| arm_name.clone());
        if check.outside() {
            let (what, limit) = if check.distance > check.reach {
                ("reaches", format!("{} mm", fmt(check.reach)))
            } else {
                ("cannot come closer than", format!("{} mm", fmt(check.min_reach)))
            };
            let message = format!("the target is {} mm from `{arm_name}`'s base; `{model}` {what} {limit}", fmt(check.distance));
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
                    format!(
                        "the target is {} mm from `{arm_name}`'s base, within 5% of the {} mm reach",
                        fmt(check.distance),
                        fmt(check.reach)
                    ),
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
        let Some(arm_index) = arm_index else { return state };
        self.arm_target(arm_index, &target, from.span, &state, "pick");
        if self.gripper_of(arm_index, arm.span).is_none() {
            return state;
        }
        let holds = self.holds(&state, arm_index);
        if holds.iter().any(|h| *h != Hold::Empty) {
            let what: Vec<String> = holds.iter().filter(|h| **h != Hold::Empty).map(hold_words).collect();
            let may = if holds.contains(&Hold::Empty) { "may already hold" } else { "already holds" };
            self.diagnostics.push(
                Diagnostic::error("E0402", format!("`{}` {may} {} here", arm.name, what.join(" or ")), span, "gripper not empty")
                    .with_hint("place or release what it holds first"),
            );
        }
        self.may_fail("pick", span, state.clone());
        if let Some(station) = station {
            self.instrument_handover(station, false, from.span, &mut state);
        }
        let bits = self.hold_bit(&name.map(Hold::Item).unwrap_or(Hold::Something));
        state.set_holds_bits(arm_index, bits);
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
    fn instrument_handover(&mut self, station: usize, placing: bool, span: Span, state: &mut State) {
        let model = &self.lab.stations[station];
        let (allowed, next, needs) = if placing {
            (
                if model.has_role(ActionRole::Receive) { RECEIVING } else { IDLE },
                LOADED,
                if model.has_role(ActionRole::Receive) { "open to receive (after `receive`)" } else { "idle" },
            )
        } else if model.has_role(ActionRole::Give) {
            (GIVING, IDLE, "presenting the plate (after `give`)")
        } else if model.has_role(ActionRole::Run) {
            (DONE, IDLE, "done running (after `run`)")
        } else {
            (LOADED, IDLE, "loaded")
        };
        let current = state.instrument(station);
        if current & !allowed != 0 {
            let may = if current & allowed != 0 { "may be" } else { "is" };
            self.diagnostics.push(
                Diagnostic::error(
                    "E0404",
                    format!(
                        "to {} a plate at `{}` it must be {needs}, but it {may} {}",
                        if placing { "place" } else { "pick" },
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
        let Some(arm_index) = arm_index else { return state };
        self.arm_target(arm_index, &target, at.span, &state, "place");
        if self.gripper_of(arm_index, arm.span).is_none() {
            return state;
        }
        let holds = self.holds(&state, arm_index);
        let this = Hold::Item(item.name.clone());
        if holds.contains(&Hold::Empty) {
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
            self.instrument_handover(station, true, at.span, &mut state);
        }
        state.set_holds_bits(arm_index, HOLD_EMPTY);
        state
    }

    fn grip(&mut self, item: Option<&ast::ItemDecl>, arm: &Ident, span: Span, mut state: State) -> State {
        let name = item.and_then(|i| self.take_item(i, None));
        let Some(arm_index) = self.arm(arm) else { return state };
        if self.gripper_of(arm_index, arm.span).is_none() {
            return state;
        }
        let holds = self.holds(&state, arm_index);
        if holds.iter().any(|h| *h != Hold::Empty) {
            let what: Vec<String> = holds.iter().filter(|h| **h != Hold::Empty).map(hold_words).collect();
            let may = if holds.contains(&Hold::Empty) { "may already hold" } else { "already holds" };
            self.error("E0402", format!("`{}` {may} {} here", arm.name, what.join(" or ")), span, "gripper not empty");
        }
        self.may_fail("grip", span, state.clone());
        let bits = self.hold_bit(&name.map(Hold::Item).unwrap_or(Hold::Something));
        state.set_holds_bits(arm_index, bits);
        state
    }

    fn release(&mut self, item: Option<&Ident>, arm: &Ident, span: Span, mut state: State) -> State {
        let Some(arm_index) = self.arm(arm) else { return state };
        if self.gripper_of(arm_index, arm.span).is_none() {
            return state;
        }
        let holds = self.holds(&state, arm_index);
        if holds.contains(&Hold::Empty) {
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
        state.set_holds_bits(arm_index, HOLD_EMPTY);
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
            if let Some(0) = frames.value.as_ref().and_then(crate::lab::as_count) {
                self.error("E0205", "`measure` needs at least one frame", measure.frames.span, "zero frames");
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
        Hold::Item(name) => format!("`{name}`"),
        Hold::Something => "something".to_string(),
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
