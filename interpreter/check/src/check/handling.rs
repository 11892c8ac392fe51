//! Handling: what each arm holds through pick, place, grip and release; instruments' handovers
//! and their receive → place → run → give → pick cycle; actions.

use super::*;

impl Checker<'_> {
    pub(super) fn arm(&mut self, arm: &Ident) -> Option<usize> {
        let Some(entity) = self.symbols.entity(&arm.name) else {
            let candidates: Vec<&str> = self.lab.arms.iter().map(|a| a.name.as_str()).collect();
            let mut d = Diagnostic::error("E0101", format!("unknown arm `{}`", arm.name), arm.span, "not an arm");
            if let Some(near) = did_you_mean(&arm.name, candidates.iter().copied()) {
                d = d.with_hint(format!("did you mean `{near}`?"));
            }
            self.diagnostics.push(d);
            return None;
        };
        self.resolved(arm.span, Target::Entity(entity.kind), entity.decl.name.span);
        if entity.kind != Kind::Arm {
            self.error("E0201", format!("`{}` is a {}, not an arm", arm.name, entity.kind.keyword()), arm.span, "not an arm");
            return None;
        }
        self.lab.arms.iter().position(|a| a.name == arm.name)
    }

    pub(super) fn station_of(&mut self, typed: &Typed, span: Span, what: &str) -> Option<usize> {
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

    pub(super) fn action(&mut self, target: &ast::Path, mut state: State) -> State {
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

    pub(super) fn gripper_of(&mut self, arm: usize, span: Span) -> Option<Gripper> {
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
    pub(super) fn take_item(&mut self, item: &ast::ItemDecl, source_labware: Option<String>) -> Option<String> {
        match &item.labware {
            Some(labware) => {
                let kind = match self.symbols.model(self.module, &labware.name) {
                    Some(model) if model.kind == ModelKind::Labware => {
                        let (def, name) = (model.decl.name.span, model.name.clone());
                        self.resolved(labware.span, Target::Model(ModelKind::Labware), def);
                        Some(name)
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
                    self.resolved(item.name.span, Target::Local, def);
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

    pub(super) fn pick(&mut self, item: &ast::ItemDecl, from: &Expr, arm: &Ident, span: Span, mut state: State) -> State {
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
    pub(super) fn eval_quiet_storage(&mut self, expr: &Expr) -> Option<String> {
        match &expr.kind {
            ExprKind::Name(name) if self.lookup_binding(name).is_none() => match self.symbols.entity(name) {
                Some(entity) if entity.kind == Kind::Storage => Some(entity.name.clone()),
                _ => None,
            },
            _ => None,
        }
    }

    /// A place at (or pick from) a station's handover moves its instrument along.
    pub(super) fn instrument_handover(&mut self, station: usize, placing: bool, item: Option<&str>, span: Span, state: &mut State) {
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

    pub(super) fn place(&mut self, item: &Ident, at: &Expr, arm: &Ident, span: Span, mut state: State) -> State {
        let arm_index = self.arm(arm);
        match self.lookup_binding(&item.name).map(|b| (b.typed.ty.clone(), b.def)) {
            Some((Ty::Item | Ty::Detection(_) | Ty::Unknown, def)) => self.resolved(item.span, Target::Local, def),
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
        if let Some(station) = station {
            self.predict_placements(station, arm_index, &target, at.span, &state);
        }
        // A failed place (a stopped move, a collision) leaves the item in the gripper.
        self.may_fail("place", span, state.clone());
        if let Some(station) = station {
            self.instrument_handover(station, true, Some(&item.name), at.span, &mut state);
        }
        self.set_hold(&mut state, arm_index, Hold::Empty);
        state
    }

    pub(super) fn grip(&mut self, item: Option<&ast::ItemDecl>, arm: &Ident, span: Span, mut state: State) -> State {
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

    pub(super) fn release(&mut self, item: Option<&Ident>, arm: &Ident, span: Span, mut state: State) -> State {
        if let Some((item, def)) = item.and_then(|i| self.lookup_binding(&i.name).map(|b| (i, b.def))) {
            self.resolved(item.span, Target::Local, def);
        }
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
}
