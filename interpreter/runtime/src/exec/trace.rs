//! What each step actually touched while it ran: the record a step's claims are checked against.
//!
//! With [`ExecOptions::trace`](super::ExecOptions::trace) on, every time a step runs (its
//! attempts, retries and recover block together) it gets a [`TraceEntry`]: when it began and
//! ended, in virtual time and in the order of the run's events, the entry of the step it ran
//! inside, and every resource it read or changed. The executor records what it reads and changes
//! of its own state (variables, the arms' last tool poses, the stations' localizations, the
//! zones' `empty`, the base under a carried arm's base frame); a device records what it touches
//! by calling [`touch`] while the step drives it. Outside a traced run, [`touch`] does nothing
//! and costs one thread-local look-up.

use labflow_check::claims::Access;
use labflow_check::plan::Resource;
use serde::Serialize;
use std::collections::BTreeSet;
use std::future::Future;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};

/// One run of one step, as it happened.
#[derive(Clone, Debug, Default, PartialEq, Serialize, schemars::JsonSchema)]
pub struct TraceEntry {
    pub step: u32,
    /// The entry of the step this one ran inside: a loop or branch, or the step whose recover
    /// block it is in.
    pub parent: Option<usize>,
    /// Seconds from the start of the run (virtual in a dry-run).
    pub start: f64,
    pub end: Option<f64>,
    /// The run's event count when the step began and when it ended. Unlike the clock it orders
    /// what happens at one virtual instant: two entries ran at once exactly when each began before
    /// the other ended. `None` when the run stopped before the step ended.
    pub began: u64,
    pub ended: Option<u64>,
    pub reads: BTreeSet<Resource>,
    pub writes: BTreeSet<Resource>,
}

impl TraceEntry {
    /// Whether this entry and `other` ran at once; one that never ended runs to the end of the run.
    pub fn overlaps(&self, other: &TraceEntry) -> bool {
        self.began < other.ended.unwrap_or(u64::MAX) && other.began < self.ended.unwrap_or(u64::MAX)
    }
}

/// The record of one run.
#[derive(Debug, Default)]
pub struct Trace {
    entries: Mutex<Vec<TraceEntry>>,
    events: AtomicU64,
}

#[derive(Clone)]
struct Current {
    trace: Arc<Trace>,
    entry: usize,
}

tokio::task_local! {
    static CURRENT: Current;
}

impl Trace {
    fn entries_mut(&self) -> MutexGuard<'_, Vec<TraceEntry>> {
        self.entries.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn event(&self) -> u64 {
        self.events.fetch_add(1, Ordering::Relaxed)
    }

    /// A step begins, inside whichever traced step is running here.
    pub(crate) fn begin(self: &Arc<Trace>, step: u32, start: f64) -> usize {
        let parent = CURRENT.try_with(|c| Arc::ptr_eq(&c.trace, self).then_some(c.entry)).ok().flatten();
        let began = self.event();
        let mut entries = self.entries_mut();
        entries.push(TraceEntry { step, parent, start, began, ..TraceEntry::default() });
        entries.len() - 1
    }

    pub(crate) fn end(&self, entry: usize, end: f64) {
        let ended = self.event();
        if let Some(e) = self.entries_mut().get_mut(entry) {
            e.end = Some(end);
            e.ended = Some(ended);
        }
    }

    /// Runs `future` as the step of `entry`: what it touches is recorded there.
    pub(crate) async fn scope<F: Future>(self: Arc<Trace>, entry: usize, future: F) -> F::Output {
        CURRENT.scope(Current { trace: self, entry }, future).await
    }

    fn record(&self, entry: usize, resource: Resource, access: Access) {
        if let Some(e) = self.entries_mut().get_mut(entry) {
            match access {
                Access::Read => e.reads.insert(resource),
                Access::Write => e.writes.insert(resource),
            };
        }
    }

    pub fn entries(&self) -> Vec<TraceEntry> {
        self.entries_mut().clone()
    }
}

/// Records that the step running here read or changed a resource. Does nothing (and never builds
/// the resource) outside a traced step.
pub fn touch(access: Access, resource: impl FnOnce() -> Resource) {
    let _ = CURRENT.try_with(|c| c.trace.record(c.entry, resource(), access));
}
