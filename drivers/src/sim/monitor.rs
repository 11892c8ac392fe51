//! The simulated lab's monitor: it compares what the protocol says each step is about to do (an
//! [`Intent`] from the executor) with what the world sees happen, and records every breach of
//! what `labflow check` proves as a typed [`Violation`] in the report.
//!
//! It only records. No device behaves differently or takes longer because of it, so a correct
//! run's outcome and timing are the same with or without it.

use super::world::World;
use crate::model::{ActionRole, Station};
use crate::traits::{Intent, Monitor};
use serde::Serialize;
use std::sync::{Arc, Mutex};

/// Where an instrument is in its cycle: receive → (a plate placed) → run → give → (picked).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, schemars::JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum Phase {
    /// Nothing inside, not open.
    Idle,
    /// Open to take a plate (`receive` ran).
    Receiving,
    /// A plate was placed in it.
    Loaded,
    /// Done running its plate.
    Done,
    /// Presenting its plate to be picked (`give` ran).
    Giving,
}

/// What an instrument is asked to do, as its cycle sees it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, schemars::JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum Operation {
    /// An action with a role: `receive`, `run` or `give`.
    Action(ActionRole),
    /// A plate let go at its handover.
    Place,
    /// A plate taken from its handover.
    Pick,
}

/// A breach of what the checker proves, seen as it happened. Each names the plan step that was
/// running (the one begun last, when several run at once).
#[derive(Clone, Debug, PartialEq, Serialize, schemars::JsonSchema)]
#[serde(tag = "violation", rename_all = "kebab-case")]
pub enum Violation {
    /// A gripper opened with nothing in it: a `place` or `release` from an empty gripper (E0401).
    ReleasedNothing { arm: String, step: u32 },
    /// A gripper closed while it held something: a `pick` or `grip` into a full one (E0402).
    GrippedWhileHolding {
        arm: String,
        /// The protocol's name for what it held, when it gave one.
        held: Option<String>,
        step: u32,
    },
    /// The protocol names one item and the gripper holds another (E0403).
    WrongItem { arm: String, held: String, named: String, step: u32 },
    /// An instrument was asked to do something out of its order (E0404).
    InstrumentOrder { station: String, operation: Operation, phase: Phase, step: u32 },
    /// A station was localized while the base was not at its dock (E0306).
    NotDocked {
        station: String,
        /// The dock the base was at, if any.
        base_at: Option<String>,
        step: u32,
    },
}

/// The monitor the simulated lab installs in its [`crate::Devices`].
pub struct SimMonitor {
    pub world: Arc<Mutex<World>>,
}

impl Monitor for SimMonitor {
    fn intend(&self, intent: Intent) {
        let mut world = self.world.lock().unwrap_or_else(|p| p.into_inner());
        match intent {
            Intent::Grip { ref arm, .. } | Intent::Release { ref arm, .. } => {
                world.pending.insert(arm.clone(), intent.clone());
            }
            Intent::Localize { station, step } => world.localizing(&station, step),
        }
    }
}

/// The cycle's rule: the phases an operation needs, and the phase it leaves. Which phases an
/// operation needs depends on the actions the station has: a station without `receive` takes a
/// plate when idle, one without `give` is picked from when done (or, without `run`, when loaded).
pub fn transition(station: &Station, operation: Operation) -> (&'static [Phase], Phase) {
    let has = |role| station.has_role(role);
    match operation {
        Operation::Action(ActionRole::Receive) => (&[Phase::Idle], Phase::Receiving),
        Operation::Action(ActionRole::Run) => (&[Phase::Loaded], Phase::Done),
        Operation::Action(ActionRole::Give) => (if has(ActionRole::Run) { &[Phase::Done] } else { &[Phase::Loaded] }, Phase::Giving),
        Operation::Place => (if has(ActionRole::Receive) { &[Phase::Receiving] } else { &[Phase::Idle] }, Phase::Loaded),
        Operation::Pick => (
            if has(ActionRole::Give) {
                &[Phase::Giving]
            } else if has(ActionRole::Run) {
                &[Phase::Done]
            } else {
                &[Phase::Loaded]
            },
            Phase::Idle,
        ),
    }
}
