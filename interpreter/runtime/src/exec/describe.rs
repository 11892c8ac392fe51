//! A step in words: what a recording's step events say it did, and what a replay compares.
//!
//! Two names per step run:
//! - its subject, the device or place a reading is counted by in a replay (`localize reader`
//!   is the second reading of `reader` when one localization of it came before, whichever line
//!   asked for it);
//! - what it did, with what it resolved as it ran: the station, storage, QR code or pose a pick
//!   or place went to and where that was in `world`, an arm's target, the action of which
//!   station. Only expressions without a function call are evaluated for the words (a script
//!   function is never run twice for a description); a target is the one the step itself
//!   resolved.
//!
//! The same words name a step in the timeline ([`super::TimelineEntry::action`]), there with a
//! resolved target by its name alone ([`Detail::Named`]: `place plate at rack with r2`, not
//! where the rack is in `world`), so people read one vocabulary in every output.

use super::Executor;
use labflow_check::plan::{Expr, FramePath, Step, StepKind};
use labflow_check::value::RtValue;
use nalgebra::Isometry3;

/// Whether evaluating the expression runs no function: a name, a member, a constant.
fn plain(expr: &Expr) -> bool {
    match expr {
        Expr::Const { .. } | Expr::Param { .. } | Expr::Var { .. } | Expr::Entity { .. } => true,
        Expr::Member { base, .. } => plain(base),
        Expr::Index { base, index } => plain(base) && plain(index),
        Expr::Call { .. } => false,
        Expr::List { items } | Expr::Tuple { items, .. } => items.iter().all(plain),
        Expr::Unary { operand, .. } => plain(operand),
        Expr::Binary { lhs, rhs, .. } => plain(lhs) && plain(rhs),
        Expr::InFrame { value, frame } => {
            plain(value)
                && match frame {
                    FramePath::Known { .. } => true,
                    FramePath::Of { base, .. } => plain(base),
                }
        }
    }
}

/// What a running step resolved its target to: its name (empty for a bare pose) and where that
/// is in `world`.
#[derive(Clone, Debug)]
pub(super) struct Resolved {
    name: String,
    at: String,
}

/// How much of a resolved target a step's words say.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Detail {
    /// The name and where it is in `world` (`rack (300.0, -450.0, 150.0) mm in world`): a
    /// recording's and a replay's words, where two runs are told apart by where they went.
    Resolved,
    /// The name alone, or where it is when it has none: the timeline's words.
    Named,
}

impl Resolved {
    fn words(&self, detail: Detail) -> String {
        if self.name.is_empty() {
            return self.at.clone();
        }
        match detail {
            Detail::Named => self.name.clone(),
            Detail::Resolved => format!("{} {}", self.name, self.at),
        }
    }
}

impl Executor<'_> {
    /// An expression's value in words when it runs no function, else `…`.
    fn words(&self, expr: &Expr) -> String {
        if !plain(expr) {
            return "…".to_string();
        }
        match self.eval(expr) {
            Ok(RtValue::Entity { name, .. }) => name,
            Ok(value) => value.describe(),
            Err(_) => "?".to_string(),
        }
    }

    /// The scanner a `measure` reads (`pls` of `pls.pose`).
    fn scanner_words(&self, source: &Expr) -> String {
        match source {
            Expr::Member { base, .. } => self.words(base),
            other => self.words(other),
        }
    }

    /// The device or place a step's readings are counted by in a replay (empty for a step with
    /// none: a wait, a `let`).
    pub(super) fn subject(&self, step: &Step) -> String {
        match &step.kind {
            StepKind::Localize { station, .. } => self.words(station),
            StepKind::Action { station, action } => format!("{}.{action}", self.words(station)),
            StepKind::Pick { arm, .. }
            | StepKind::Place { arm, .. }
            | StepKind::Grip { arm, .. }
            | StepKind::Release { arm, .. }
            | StepKind::Move { arm, .. } => arm.clone(),
            StepKind::Goto { base, .. } => base.clone(),
            StepKind::Scan { zone, .. } => zone.clone(),
            StepKind::Measure { source, .. } => self.scanner_words(source),
            StepKind::WaitFor { trigger } => self.words(trigger),
            StepKind::Wait { .. }
            | StepKind::Let { .. }
            | StepKind::Log { .. }
            | StepKind::Assert { .. }
            | StepKind::Repeat { .. }
            | StepKind::RepeatUntil { .. }
            | StepKind::ForEach { .. }
            | StepKind::ForRange { .. }
            | StepKind::Abort { .. }
            | StepKind::If { .. } => String::new(),
        }
    }

    /// Keeps what a running step resolved its target to, and where that is in `world`.
    pub(super) fn resolved(&self, step: u32, what: String, world: &Isometry3<f64>) {
        let t = world.translation.vector;
        let at = format!("({:.1}, {:.1}, {:.1}) mm in world", t.x, t.y, t.z);
        self.state().resolved.insert(step, Resolved { name: what, at });
    }

    /// What a step resolved as it ran, taken (the next run of the step resolves again).
    pub(super) fn take_resolved(&self, step: u32) -> Option<Resolved> {
        self.state().resolved.remove(&step)
    }

    /// Resolves a pick's, place's or move's target without running the step (a replay's step
    /// that the recording says failed), for its description.
    pub(super) fn resolve_target(&self, step: &Step) {
        match &step.kind {
            StepKind::Pick { from: expr, .. } | StepKind::Place { at: expr, .. } => {
                if let Ok((world, _, text)) = self.target(expr) {
                    self.resolved(step.id, text, &world);
                }
            }
            StepKind::Move { to, .. } => {
                if let Ok(world) = self.move_target(to) {
                    self.resolved(step.id, String::new(), &world);
                }
            }
            StepKind::Let { .. }
            | StepKind::Goto { .. }
            | StepKind::Localize { .. }
            | StepKind::Grip { .. }
            | StepKind::Release { .. }
            | StepKind::Action { .. }
            | StepKind::Wait { .. }
            | StepKind::WaitFor { .. }
            | StepKind::Scan { .. }
            | StepKind::Measure { .. }
            | StepKind::Log { .. }
            | StepKind::Assert { .. }
            | StepKind::Repeat { .. }
            | StepKind::RepeatUntil { .. }
            | StepKind::ForEach { .. }
            | StepKind::ForRange { .. }
            | StepKind::Abort { .. }
            | StepKind::If { .. } => {}
        }
    }

    /// The step in words, with what it resolved as it ran ([`Executor::take_resolved`]) told as
    /// `detail` says.
    pub(super) fn what(&self, step: &Step, resolved: Option<&Resolved>, detail: Detail) -> String {
        let at = |expr: &Expr| resolved.map(|r| r.words(detail)).unwrap_or_else(|| self.words(expr));
        match &step.kind {
            StepKind::Let { name, .. } => format!("let {name}"),
            StepKind::Goto { base, station } => format!("goto {base} to {}", self.words(station)),
            StepKind::Localize { station, .. } => format!("localize {}", self.words(station)),
            StepKind::Pick { item, from, arm, .. } => format!("pick {item} from {} with {arm}", at(from)),
            StepKind::Place { item, at: to, arm } => format!("place {item} at {} with {arm}", at(to)),
            StepKind::Grip { item, arm } => format!("grip {}with {arm}", item.as_ref().map(|i| format!("{i} ")).unwrap_or_default()),
            StepKind::Release { arm, item } => {
                format!("release {}with {arm}", item.as_ref().map(|i| format!("{i} ")).unwrap_or_default())
            }
            StepKind::Move { arm, to, .. } => format!("move {arm} to {}", at(to)),
            StepKind::Action { station, action } => format!("{}.{action}", self.words(station)),
            StepKind::Wait { duration } => format!("wait {}", self.words(duration)),
            StepKind::WaitFor { trigger } => format!("wait for {}", self.words(trigger)),
            StepKind::Scan { zone, camera, into } => match into {
                Some(var) => format!("scan {zone} with {camera} into {var}"),
                None => format!("scan {zone} with {camera}"),
            },
            StepKind::Measure { into, source, .. } => match into {
                Some(var) => format!("measure {}.pose into {var}", self.scanner_words(source)),
                None => format!("measure {}.pose", self.scanner_words(source)),
            },
            StepKind::Log { .. } => "log".to_string(),
            StepKind::Assert { .. } => "assert".to_string(),
            StepKind::Repeat { count, .. } => format!("repeat {}", self.words(count)),
            StepKind::RepeatUntil { .. } => "repeat until".to_string(),
            StepKind::ForEach { var, index: Some(index), .. } => format!("for ({index}, {var})"),
            StepKind::ForEach { var, index: None, .. } => format!("for {var}"),
            StepKind::ForRange { var, start, end, inclusive, .. } => {
                format!("for {var} in {}{}{}", self.words(start), if *inclusive { "..=" } else { ".." }, self.words(end))
            }
            StepKind::Abort { message } => format!("abort {}", self.words(message)),
            StepKind::If { .. } => "if".to_string(),
        }
    }
}
