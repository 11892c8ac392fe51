//! The judge: looks only at a run's trace, never at the plan's claims.

use labflow_check::claims::overlap;
use labflow_check::plan::{Plan, Resource, Step};
use labflow_runtime::exec::trace::TraceEntry;
use std::collections::{BTreeSet, HashMap};

/// Two runs of steps that were under way at once, and what one changed that the other used.
#[derive(Clone, Debug, PartialEq)]
pub struct Collision {
    pub first: TraceEntry,
    pub second: TraceEntry,
    pub resource: Resource,
}

pub fn ancestors(trace: &[TraceEntry], mut i: usize) -> BTreeSet<usize> {
    let mut out = BTreeSet::new();
    while let Some(parent) = trace.get(i).and_then(|e| e.parent) {
        if !out.insert(parent) {
            break;
        }
        i = parent;
    }
    out
}

/// Every pair of overlapping runs of steps, neither inside the other, where one wrote a resource
/// the other read or wrote. Only the trace is looked at.
pub fn collisions(trace: &[TraceEntry]) -> Vec<Collision> {
    let lineage: Vec<BTreeSet<usize>> = (0..trace.len()).map(|i| ancestors(trace, i)).collect();
    let mut out = Vec::new();
    for (i, a) in trace.iter().enumerate() {
        for (j, b) in trace.iter().enumerate().skip(i + 1) {
            if lineage[i].contains(&j) || lineage[j].contains(&i) || !a.overlaps(b) {
                continue;
            }
            let clash = a
                .writes
                .iter()
                .find(|r| b.reads.contains(r) || b.writes.contains(r))
                .or_else(|| b.writes.iter().find(|r| a.reads.contains(r)));
            if let Some(resource) = clash {
                out.push(Collision { first: a.clone(), second: b.clone(), resource: resource.clone() });
            }
        }
    }
    out
}

/// Every resource a step touched is among its claims, written ones among what it may write: the
/// invariant itself, step by step. (Steps that run alone need no claims.)
pub fn unclaimed(plan: &Plan, trace: &[TraceEntry]) -> Vec<String> {
    let steps: HashMap<u32, &Step> = plan.walk().into_iter().map(|s| (s.id, s)).collect();
    let mut out = Vec::new();
    for entry in trace {
        let Some(step) = steps.get(&entry.step) else { continue };
        if step.barrier || step.resources.is_empty() {
            continue;
        }
        let claimed = |r: &Resource, write: bool| step.resources.iter().any(|c| overlap(c, r) && (!write || !step.reads.contains(c)));
        for r in &entry.reads {
            if !claimed(r, false) {
                out.push(format!("step {} (line {}) read {r:?} without claiming it", step.id, step.location.line));
            }
        }
        for r in &entry.writes {
            if !claimed(r, true) {
                out.push(format!("step {} (line {}) changed {r:?} without claiming to write it", step.id, step.location.line));
            }
        }
    }
    out
}

pub fn describe(c: &Collision, plan: &Plan) -> String {
    let line = |e: &TraceEntry| plan.walk().into_iter().find(|s| s.id == e.step).map_or(0, |s| s.location.line);
    format!(
        "step {} (line {}, {:.2}..{:?} s) and step {} (line {}, {:.2}..{:?} s) ran at once over {:?}",
        c.first.step,
        line(&c.first),
        c.first.start,
        c.first.end,
        c.second.step,
        line(&c.second),
        c.second.start,
        c.second.end,
        c.resource
    )
}

/// Pairs of runs of device steps (neither inside the other) that were under way at once: the
/// concurrency the property is about.
pub fn concurrent_pairs(plan: &Plan, trace: &[TraceEntry]) -> usize {
    let steps: HashMap<u32, &Step> = plan.walk().into_iter().map(|s| (s.id, s)).collect();
    let device = |e: &TraceEntry| steps.get(&e.step).is_some_and(|s| s.kind.bodies().is_empty()) && e.writes.iter().any(|r| r.is_device());
    let lineage: Vec<BTreeSet<usize>> = (0..trace.len()).map(|i| ancestors(trace, i)).collect();
    let mut n = 0;
    for (i, a) in trace.iter().enumerate() {
        for (j, b) in trace.iter().enumerate().skip(i + 1) {
            if device(a) && device(b) && !lineage[i].contains(&j) && !lineage[j].contains(&i) && a.overlaps(b) {
                n += 1;
            }
        }
    }
    n
}
