//! Resource claims prevent collisions: over generated protocols, no two steps ever run at once
//! when one changes what the other reads.
//!
//! Each protocol is checked, planned and dry-run with the run traced: the executor records, per
//! run of a step, what of its own state it read and changed (variables, the arms' last tool
//! poses, the stations' localizations, zones' flags, the base under a carried arm's base frame),
//! and every simulated device is wrapped here in a recorder that notes each command it gets,
//! from inside the step that sent it (`recording`). The judge (`judge`) looks only at that record,
//! never at the plan's claims: two runs of steps (neither inside the other) that overlap in the
//! run's order of events must not have one writing what the other reads or writes. The protocols
//! come from a seeded generator over a two-arm cell (`generator`).
//!
//! The three collisions of the issue, and a recover block's, are fixed cases, each also run with
//! the claims the plan had before (put back by hand), to show the judge sees the collision they let
//! through. 300 generated protocols run in the suite; `LABFLOW_RESOURCE_CASES=N` runs N.
mod generator;
mod judge;
mod recording;

use generator::{cases, cell, faults, generate, plan, try_plan};
use judge::{collisions, concurrent_pairs, describe, unclaimed};
use labflow_check::plan::{Expr, FramePath, Plan, Resource, Rough, StationRef, Step, StepKind};
use labflow_drivers::model::Lab;
use labflow_drivers::sim::{Fault, FaultKind, FaultWhen, SimConfig};
use labflow_runtime::dryrun::{dry_run, DryRun, DryRunOptions};
use labflow_runtime::exec::trace::TraceEntry;
use recording::{recorders, traced_run};
use std::collections::BTreeSet;
use std::path::Path;

#[test]
fn generated_protocols_never_run_a_step_while_another_changes_what_it_reads() {
    let cases = cases();
    let (mut planned, mut mobile, mut ended, mut recovered, mut with_concurrency) = (0u64, 0u64, 0u64, 0u64, 0u64);
    let mut discarded = Vec::new();
    for seed in 0..cases {
        let source = generate(seed);
        let plan = match try_plan(&source) {
            Ok(plan) => plan,
            Err(errors) => {
                discarded.push((seed, errors));
                continue;
            }
        };
        planned += 1;
        mobile += u64::from(!plan.lab.bases.is_empty());
        let result = traced_run(&plan, seed, faults(seed));
        let trace = &result.run.trace;
        let found = collisions(trace);
        assert!(found.is_empty(), "seed {seed}: {}\n{source}", found.iter().map(|c| describe(c, &plan)).collect::<Vec<_>>().join("\n"));
        let missing = unclaimed(&plan, trace);
        assert!(missing.is_empty(), "seed {seed}: {missing:#?}\n{source}");
        ended += u64::from(result.run.failure.is_none());
        recovered += u64::from(result.run.recovered > 0);
        with_concurrency += u64::from(concurrent_pairs(&plan, trace) > 0);
    }
    // The generator writes protocols that check clean (a few may trip a rule it does not model).
    assert!(discarded.len() as u64 * 20 <= cases, "{} of {cases} discarded: {:#?}", discarded.len(), &discarded[..discarded.len().min(3)]);
    // Both cells, runs that end and runs that recover, and real concurrency: the property is not
    // vacuous.
    assert!(mobile * 4 >= planned && (planned - mobile) * 4 >= planned, "{mobile} mobile of {planned}");
    assert!(ended * 2 >= planned, "only {ended} of {planned} runs ended");
    assert!(recovered > 0, "no recover block ran");
    assert!(with_concurrency * 3 >= planned, "only {with_concurrency} of {planned} runs had device steps at once");
}

// --- the collisions of the issue, and one more --------------------------------------------

/// The variables an expression names.
fn vars(expr: &Expr, out: &mut BTreeSet<Resource>) {
    match expr {
        Expr::Var { name } => {
            out.insert(Resource::Var(name.clone()));
        }
        Expr::Member { base, .. } => vars(base, out),
        Expr::Index { base, index } => {
            vars(base, out);
            vars(index, out);
        }
        Expr::Call { args, .. } => args.iter().for_each(|a| vars(&a.value, out)),
        Expr::List { items } | Expr::Tuple { items, .. } => items.iter().for_each(|i| vars(i, out)),
        Expr::Unary { operand, .. } => vars(operand, out),
        Expr::Binary { lhs, rhs, .. } => {
            vars(lhs, out);
            vars(rhs, out);
        }
        Expr::InFrame { value, frame } => {
            vars(value, out);
            if let FramePath::Of { base, .. } = frame {
                vars(base, out);
            }
        }
        Expr::Const { .. } | Expr::Param { .. } | Expr::Entity { .. } => {}
    }
}

/// Puts back the claims the lowering gave before resources were worked out from what steps read,
/// for the kinds of step the fixed cases use: a move claimed its arm, a localization its station,
/// its arm and the camera the arm names (and the base for `vl`), a `let` its variable, each of
/// them every variable its expressions named, all of it exclusively; a wait claimed nothing, and
/// nothing came from a recover block.
fn old_claims(steps: &mut [Step], lab: &Lab) {
    for step in steps {
        let mut claims = BTreeSet::new();
        match &step.kind {
            StepKind::Move { arm, to, .. } => {
                claims.insert(Resource::Arm(arm.clone()));
                vars(to, &mut claims);
            }
            StepKind::Localize { station, rough, arm, .. } => {
                match station {
                    Expr::Entity { name, .. } => claims.insert(Resource::Station(StationRef::Name(name.clone()))),
                    Expr::Var { name } => claims.insert(Resource::Station(StationRef::Var(name.clone()))),
                    other => panic!("a station, not {other:?}"),
                };
                if let Some(arm) = arm {
                    claims.insert(Resource::Arm(arm.clone()));
                    claims.extend(lab.arm(arm).and_then(|a| a.camera.clone()).map(Resource::Camera));
                }
                if rough.is_some_and(Rough::docks) {
                    claims.extend(lab.bases.first().map(|b| Resource::Base(b.name.clone())));
                }
            }
            StepKind::Let { name, value } => {
                claims.insert(Resource::Var(name.clone()));
                vars(value, &mut claims);
            }
            StepKind::Wait { .. } => {}
            other => panic!("no old claims written down for {other:?}"),
        }
        step.resources = claims.into_iter().collect();
        step.reads.clear();
        step.barrier = false;
        if let Some(recover) = step.on_failure.as_mut().and_then(|h| h.recover.as_mut()) {
            old_claims(recover, lab);
        }
    }
}

/// The id of the step on the first line containing `text`.
fn step_at(plan: &Plan, source: &str, text: &str) -> u32 {
    let line = source.lines().position(|l| l.contains(text)).expect("present") + 1;
    plan.walk().into_iter().find(|s| s.location.line == line).map(|s| s.id).expect("a step there")
}

fn entry(trace: &[TraceEntry], step: u32) -> &TraceEntry {
    trace.iter().find(|e| e.step == step).expect("the step ran")
}

/// The collision between two steps that a fixed case is about: absent with the claims the plan
/// makes now (the second step waits for the first), present with the old ones (the two overlap
/// in the dry-run's timeline and one changes `resource` while the other uses it).
fn collision_is_fixed(source: &str, first: &str, second: &str, resource: Resource, faults: Vec<Fault>) {
    let now = plan(source);
    let (a, b) = (step_at(&now, source, first), step_at(&now, source, second));
    let run = traced_run(&now, 1, faults.clone());
    assert!(run.run.failure.is_none(), "{:?}", run.run.failure);
    let found = collisions(&run.run.trace);
    assert!(found.is_empty(), "{}", found.iter().map(|c| describe(c, &now)).collect::<Vec<_>>().join("\n"));
    assert_eq!(unclaimed(&now, &run.run.trace), Vec::<String>::new());
    let (ea, eb) = (entry(&run.run.trace, a), entry(&run.run.trace, b));
    assert!(eb.began > ea.ended.expect("ended") && eb.start >= ea.end.expect("ended") - 1e-9, "{ea:?}\n{eb:?}");

    let mut before = now.clone();
    old_claims(&mut before.steps, &now.lab);
    let run = traced_run(&before, 1, faults);
    let found = collisions(&run.run.trace);
    let pair = found
        .iter()
        .find(|c| BTreeSet::from([c.first.step, c.second.step]) == BTreeSet::from([a, b]))
        .unwrap_or_else(|| panic!("no collision between steps {a} and {b}: {found:#?}"));
    assert_eq!(pair.resource, resource);
    let (ea, eb) = (entry(&run.run.trace, a), entry(&run.run.trace, b));
    let (end_a, end_b) = (ea.end.unwrap_or(f64::INFINITY), eb.end.unwrap_or(f64::INFINITY));
    assert!(ea.start < end_b && eb.start < end_a, "they overlap in virtual time: {ea:?}\n{eb:?}");
}

fn protocol(mobile: bool, body: &str) -> String {
    format!("{}\nprotocol p() {{\n{body}}}\n", cell(mobile))
}

#[test]
fn a_move_to_a_pose_in_another_arms_tool_frame_waits_for_that_arm() {
    // Before: `move r2 ... in r1.tool` claimed only r2, so it started with r1's second move
    // (nothing shared) and resolved r1's tool pose while r1 was driving away from it. Now it
    // reads r1, which that move writes.
    let source = protocol(
        false,
        "  move r1 to pose(x: 450 mm, y: 0 mm, z: 300 mm, roll: 180 deg) in world
  wait 1 s
  move r1 to pose(x: 550 mm, y: 100 mm, z: 250 mm, roll: 180 deg) in world
  move r2 to pose(z: -60 mm) in r1.tool
",
    );
    collision_is_fixed(&source, "move r1 to pose(x: 550", "move r2", Resource::Arm("r1".to_string()), Vec::new());
}

#[test]
fn a_move_to_a_stations_handover_waits_for_its_localization() {
    // Before: the move claimed only r2 and the second localization its station, r1 and the
    // wrist camera, so after the wait both started at once and the move took `a.inst` from the
    // first localization while the second replaced it. Now it reads `a`'s frames.
    let source = protocol(
        false,
        "  localize a using cv with r1
  wait 1 s
  localize a using cv + touch with r1
  move r2 to a.handover + offset(z: 40 mm)
",
    );
    collision_is_fixed(&source, "localize a using cv + touch", "move r2", Resource::Frames("a".to_string()), Vec::new());
}

#[test]
fn a_move_to_a_pose_in_a_stations_marker_frame_held_in_a_let_waits_for_its_localization() {
    // The same through a `let`: before, the move claimed r2 and the variable; the variable was
    // written before the wait, so nothing held the move back from the second localization. Now
    // the variable carries what its pose is in, and the move reads `a`'s frames through it.
    let source = protocol(
        false,
        "  localize a using cv with r1
  let above = pose(x: 40 mm, y: 40 mm, z: 90 mm, roll: 180 deg) in a.marker
  wait 1 s
  localize a using cv + touch with r1
  move r2 to above
",
    );
    collision_is_fixed(&source, "localize a using cv + touch", "move r2", Resource::Frames("a".to_string()), Vec::new());
}

#[test]
fn a_step_whose_recover_block_moves_an_arm_claims_that_arm() {
    // Before: a step's recover block added nothing to its claims, so the slow move of r2 started
    // beside the localization (r2 against r1, the camera and `a`); the marker is not seen, the
    // recover block moves r2, and r2 had two moves at once. Now the localization claims r2.
    let source = protocol(
        false,
        "  localize a using cv with r1 recover {
    move r2 to pose(x: 400 mm, y: -100 mm, z: 350 mm, roll: 180 deg) in world
  }
  move r2 to pose(x: 500 mm, y: -50 mm, z: 250 mm, roll: 180 deg) in world speed 20 mm/s
",
    );
    let step = step_at(&plan(&source), &source, "localize a");
    let fault = Fault { kind: FaultKind::MarkerNotSeen, when: FaultWhen::Step(step) };
    // The collision is between the recover block's move and the slow one.
    collision_is_fixed(&source, "move r2 to pose(x: 400", "move r2 to pose(x: 500", Resource::Arm("r2".to_string()), vec![fault]);
}

// --- claims, as the plan states them ----------------------------------------------------------

fn step_of<'p>(plan: &'p Plan, source: &str, text: &str) -> &'p Step {
    let id = step_at(plan, source, text);
    plan.walk().into_iter().find(|s| s.id == id).expect("present")
}

/// (written, only read) as sets.
fn claims_of(step: &Step) -> (BTreeSet<Resource>, BTreeSet<Resource>) {
    let reads: BTreeSet<Resource> = step.reads.iter().cloned().collect();
    (step.resources.iter().filter(|r| !reads.contains(r)).cloned().collect(), reads)
}

fn set<const N: usize>(items: [Resource; N]) -> BTreeSet<Resource> {
    items.into_iter().collect()
}

fn arm(name: &str) -> Resource {
    Resource::Arm(name.to_string())
}

fn frames(name: &str) -> Resource {
    Resource::Frames(name.to_string())
}

fn var(name: &str) -> Resource {
    Resource::Var(name.to_string())
}

fn station(name: &str) -> Resource {
    Resource::Station(StationRef::Name(name.to_string()))
}

#[test]
fn a_step_claims_what_its_targets_resolve_through() {
    let source = format!(
        "{}
/// A pose 10 mm above the one given, in its frame.
script fn lift(p: pose in r1.tool) -> pose in r1.tool {{ p.offset(mm(0), mm(0), mm(10)) }}
/// A point on the instrument `a`.
script fn on_a(x: length) -> pose in a.inst {{ pose(x, mm(0), mm(50)) }}
protocol p(z: length = -60 mm) {{
  move r1 to pose(x: 450 mm, y: 0 mm, z: 300 mm, roll: 180 deg) in world
  let p = pose(z: -60 mm) in r1.tool
  move r2 to p
  let q = pose(z: z) in r1.tool
  move r2 to q
  move r2 to lift(p)
  localize a using cv + touch with r1
  localize b using cv with r1
  for s in [a, b] {{
    move r2 to s.handover + offset(z: 30 mm)
  }}
  let d = -80 mm
  move r2 to on_a(d)
  pick plate: microplate_96 from rack with r2
  place plate at pose(x: 40 mm, y: 40 mm, z: 12 mm) in b.marker with r2
}}
",
        cell(false)
    );
    let plan = plan(&source);
    // The pose `p` holds is in r1's tool frame, which resolves through r1's last pose; with no
    // mobile base, r1's and r2's base frames are fixed. The checker knows `p` (the same pose on
    // every run), so the plan carries the pose itself and the step reads no variable.
    assert_eq!(claims_of(step_of(&plan, &source, "move r2 to p")), (set([arm("r2")]), set([arm("r1")])));
    // A script's pose is in the frame it declares (or, undeclared, that of a pose it was given);
    // `lift(p)` ran at check time, so its pose is a constant of the plan too.
    assert_eq!(claims_of(step_of(&plan, &source, "move r2 to lift(p)")), (set([arm("r2")]), set([arm("r1")])));
    // A parameter's value is only known for the run: `q` stays a variable, and the step reads it.
    assert_eq!(claims_of(step_of(&plan, &source, "move r2 to q")), (set([arm("r2")]), set([arm("r1"), var("q")])));
    // `on_a(d)` with the `d` the checker knows ran at check time: a pose on `a`.
    assert_eq!(claims_of(step_of(&plan, &source, "move r2 to on_a(d)")), (set([arm("r2")]), set([frames("a")])));
    // A localization writes the station's frames and uses the station, the arm and its camera.
    let camera = Resource::Camera("wrist".to_string());
    assert_eq!(claims_of(step_of(&plan, &source, "localize a")), (set([arm("r1"), camera.clone(), frames("a"), station("a")]), set([])));
    // The loop variable names `a` or `b`: the move reads both stations' frames.
    let (written, read) = claims_of(step_of(&plan, &source, "move r2 to s.handover"));
    assert_eq!(read, set([frames("a"), frames("b"), var("s")]));
    assert!(written.contains(&arm("r2")), "{written:?}");
    // A plate put down in `b`'s marker frame goes into `b`.
    assert_eq!(claims_of(step_of(&plan, &source, "place plate")), (set([arm("r2"), station("b")]), set([frames("b")])));
}

#[test]
fn on_a_mobile_base_the_base_is_claimed_by_what_it_carries() {
    let source = protocol(
        true,
        "  goto a
  localize a using vl + touch with r1
  move r2 to pose(x: 450 mm, y: 0 mm, z: 300 mm, roll: 180 deg) in world
  goto b
",
    );
    let plan = plan(&source);
    let base = Resource::Base("simo".to_string());
    // The base carries both arms: it moves them, and every station's localization goes stale.
    assert_eq!(
        claims_of(step_of(&plan, &source, "goto b")),
        (set([arm("r1"), arm("r2"), base.clone(), frames("a"), frames("b"), station("b")]), set([]))
    );
    // A move reads where the base is, under the arm's base frame; docking on the VL marker
    // moves the base and everything on it. (The camera of the arm named is claimed whatever the
    // strategy.)
    assert_eq!(claims_of(step_of(&plan, &source, "move r2")), (set([arm("r2")]), set([base.clone()])));
    assert_eq!(
        claims_of(step_of(&plan, &source, "localize a")),
        (set([arm("r1"), arm("r2"), base, Resource::Camera("wrist".to_string()), frames("a"), station("a")]), set([]))
    );
}

// --- what still runs at once, and what no longer does -----------------------------------------

fn timeline_entry<'r>(run: &'r DryRun, plan: &Plan, source: &str, text: &str) -> &'r labflow_runtime::exec::TimelineEntry {
    let id = step_at(plan, source, text);
    run.run.timeline.iter().find(|e| e.step == id).expect("in the timeline")
}

fn overlap_in_time(a: &labflow_runtime::exec::TimelineEntry, b: &labflow_runtime::exec::TimelineEntry) -> bool {
    a.start < b.start + b.duration && b.start < a.start + a.duration
}

#[test]
fn steps_that_only_read_the_same_variable_run_at_once() {
    // Both moves read `p` and change nothing the other uses: they share it.
    let source = protocol(
        false,
        "  let p = pose(x: 450 mm, y: 0 mm, z: 300 mm, roll: 180 deg) in world
  move r1 to p + offset(y: 100 mm)
  move r2 to p + offset(y: -100 mm)
",
    );
    let plan = plan(&source);
    let run = traced_run(&plan, 1, Vec::new());
    assert!(overlap_in_time(timeline_entry(&run, &plan, &source, "move r1"), timeline_entry(&run, &plan, &source, "move r2")));
    assert!(collisions(&run.run.trace).is_empty());
}

#[test]
fn an_instrument_runs_while_the_base_drives_to_the_next() {
    // The base leaving makes `a`'s frames stale but does not touch the instrument: its six-minute
    // run and the drive to `b` overlap.
    let source = protocol(
        true,
        "  pick plate: microplate_96 from rack with r2
  goto a
  localize a using cv + touch with r1
  a.receive
  place plate at a.handover with r2
  a.run
  goto b
",
    );
    let plan = plan(&source);
    let run = traced_run(&plan, 1, Vec::new());
    assert!(run.run.failure.is_none(), "{:?}", run.run.failure);
    let (running, driving) = (timeline_entry(&run, &plan, &source, "a.run"), timeline_entry(&run, &plan, &source, "goto b"));
    assert!((running.duration - 360.0).abs() < 1e-6);
    assert!(overlap_in_time(running, driving), "{running:?} {driving:?}");
    assert!(collisions(&run.run.trace).is_empty());
}

#[test]
fn a_wait_inside_a_loop_waits_for_the_steps_before_the_loop() {
    // The slow move takes about 10 s (its distance at 20 mm/s). The loop holds a wait, so the
    // loop is a barrier: its wait starts once the move is done, not beside it.
    let source = protocol(
        false,
        "  move r2 to pose(x: 500 mm, y: -100 mm, z: 250 mm, roll: 180 deg) in world speed 20 mm/s
  repeat 1 {
    wait 1 s
    move r1 to pose(x: 450 mm, y: 100 mm, z: 300 mm, roll: 180 deg) in world
  }
",
    );
    let plan = plan(&source);
    assert!(step_of(&plan, &source, "repeat 1").barrier);
    let run = traced_run(&plan, 1, Vec::new());
    let (slow, wait) = (timeline_entry(&run, &plan, &source, "move r2"), timeline_entry(&run, &plan, &source, "wait 1 s"));
    assert!(slow.duration > 5.0, "{slow:?}");
    assert!(wait.start >= slow.start + slow.duration - 1e-9, "{slow:?} {wait:?}");
}

#[test]
fn a_localization_the_run_turns_into_docking_runs_alone() {
    // With `cv`, the localization and the slow move of r2 share only the base, which both read:
    // they overlap. `--strategy vl` makes the localization dock, which moves the base: it then
    // runs alone, and the move waits for it.
    let source = protocol(
        true,
        "  goto a
  localize a using cv with r1
  move r2 to pose(x: 500 mm, y: -100 mm, z: 250 mm, roll: 180 deg) in world speed 20 mm/s
",
    );
    let plan = plan(&source);
    let run = traced_run(&plan, 1, Vec::new());
    assert!(overlap_in_time(timeline_entry(&run, &plan, &source, "localize"), timeline_entry(&run, &plan, &source, "move r2")));

    let mut options = DryRunOptions { sim: SimConfig { seed: 1, ..SimConfig::default() }, ..DryRunOptions::default() };
    options.exec.trace = true;
    options.exec.strategy = Some((Some(Rough::Vl), false));
    options.customize = Some(recorders(&plan.lab));
    let run = dry_run(&plan, &options);
    assert!(run.run.failure.is_none(), "{:?}", run.run.failure);
    let (docking, moving) = (timeline_entry(&run, &plan, &source, "localize"), timeline_entry(&run, &plan, &source, "move r2"));
    assert!(moving.start >= docking.start + docking.duration - 1e-9, "{docking:?} {moving:?}");
    assert!(collisions(&run.run.trace).is_empty());
}

#[test]
fn the_reference_workflows_claim_everything_they_touch() {
    for file in [
        concat!(env!("CARGO_MANIFEST_DIR"), "/../../protocols/cmc.lab"),
        concat!(env!("CARGO_MANIFEST_DIR"), "/../../protocols/qr_sort.lab"),
        concat!(env!("CARGO_MANIFEST_DIR"), "/../../protocols/scanner_pick.lab"),
    ] {
        let checked = labflow_check::check_file(Path::new(file), &labflow_check::loader::DiskFileSystem).expect("readable");
        let plan = checked.plan(None, &[]).expect("plans");
        let run = traced_run(&plan, 3, Vec::new());
        assert!(run.run.failure.is_none(), "{file}: {:?}", run.run.failure);
        let found = collisions(&run.run.trace);
        assert!(found.is_empty(), "{file}: {}", found.iter().map(|c| describe(c, &plan)).collect::<Vec<_>>().join("\n"));
        assert_eq!(unclaimed(&plan, &run.run.trace), Vec::<String>::new(), "{file}");
    }
}
