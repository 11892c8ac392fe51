//! The typed tree: each expression carries what the checker found (its type, the value it folded
//! for every run it followed), the plan is lowered from it without evaluating anything again,
//! and editors find the node under the cursor in it.

use labflow_check::loader::FileSystem;
use labflow_check::model::Frame;
use labflow_check::plan::{Expr, PlanValue, Step, StepKind};
use labflow_check::typed::{self, ExprKind};
use labflow_check::types::Ty;
use labflow_check::Checked;
use labflow_grammar::FileId;
use std::path::Path;

struct NoFiles;

impl FileSystem for NoFiles {
    fn read(&self, path: &Path) -> std::io::Result<String> {
        Err(std::io::Error::new(std::io::ErrorKind::NotFound, format!("{} is not here", path.display())))
    }
}

const CELL: &str = r#"
use std::arms::ur5e
lab cell {
  arm r1: ur5e { mount: pose() in world, gripper: fingers { open: 130 mm } }
  storage a { at: pose(x: 340 mm, z: 100 mm) in world }
  storage b { at: pose(y: 340 mm, z: 100 mm) in world }
}
"#;

fn checked(protocol: &str) -> (String, Checked) {
    let source = format!("{CELL}{protocol}");
    let checked = labflow_check::check("typed.lab", &source, None, &NoFiles);
    let messages: Vec<String> = checked.diagnostics.iter().map(|d| format!("{} {}", d.code, d.message)).collect();
    assert!(checked.errors() == 0, "{messages:#?}");
    (source, checked)
}

/// The typed expression whose source text is `text` (its first occurrence).
fn node<'a>(source: &str, checked: &'a Checked, text: &str) -> &'a typed::Expr {
    node_in(source, checked, text, text)
}

/// The typed expression whose source text is `text`, where `context` (starting with it) first
/// occurs.
fn node_in<'a>(source: &str, checked: &'a Checked, text: &str, context: &str) -> &'a typed::Expr {
    let start = source.find(context).unwrap_or_else(|| panic!("`{context}` is in the source"));
    checked
        .typed
        .iter()
        .flat_map(|p| p.exprs())
        .find(|e| e.span.start as usize == start && e.span.end as usize == start + text.len())
        .unwrap_or_else(|| panic!("a node spans `{text}`"))
}

fn steps(checked: &Checked) -> Vec<Step> {
    let plan = checked.plan(None, &[]).expect("plans");
    fn all(steps: &[Step], out: &mut Vec<Step>) {
        for step in steps {
            out.push(step.clone());
            match &step.kind {
                StepKind::Repeat { body, .. } | StepKind::ForEach { body, .. } | StepKind::RepeatUntil { body, .. } => all(body, out),
                _ => {}
            }
        }
    }
    let mut out = Vec::new();
    all(&plan.steps, &mut out);
    out
}

/// The durations of the plan's waits, as lowered.
fn waits(checked: &Checked) -> Vec<Expr> {
    steps(checked)
        .into_iter()
        .filter_map(|s| match s.kind {
            StepKind::Wait { duration } => Some(duration),
            _ => None,
        })
        .collect()
}

#[test]
fn a_value_the_same_on_every_run_is_folded_on_its_node() {
    let (source, checked) = checked("protocol p() {\n  let d = 2 s\n  wait d + 500 ms\n}\n");
    // 2 s + 0.5 s, by hand: 2.5 s, whatever the run.
    let sum = node(&source, &checked, "d + 500 ms");
    assert_eq!(sum.ty, Ty::Quantity(labflow_check::units::Dim::DURATION));
    assert_eq!(sum.types().len(), 1);
    let waits = waits(&checked);
    assert_eq!(waits, vec![Expr::Const { value: PlanValue::Quantity { value: 2.5, unit: "s".to_string() } }]);
}

#[test]
fn a_value_that_differs_between_iterations_is_not_folded() {
    let (source, checked) = checked("protocol p() {\n  for s in [a, b] {\n    move r1 to s.at\n  }\n}\n");
    let handover = node(&source, &checked, "s.at");
    // Once per station: a pose in the world each time, but not the same pose.
    assert_eq!(handover.types(), vec![&Ty::Pose(Some(Frame::World))]);
    assert_eq!(handover.value, None);
    let moves: Vec<Expr> = steps(&checked)
        .into_iter()
        .filter_map(|s| match s.kind {
            StepKind::Move { to, .. } => Some(to),
            _ => None,
        })
        .collect();
    assert!(matches!(moves.as_slice(), [Expr::Member { member, .. }] if member == "at"), "{moves:?}");
}

#[test]
fn a_parameter_stays_a_parameter() {
    let (source, checked) = checked("protocol p(t: duration = 1 s) {\n  wait t\n}\n");
    // The default is known, but a run may give another value.
    let t = node_in(&source, &checked, "t", "t\n}");
    assert_eq!(t.value, None);
    assert!(matches!(t.kind, ExprKind::Name(ref n) if n == "t"));
    let waits = waits(&checked);
    assert_eq!(waits, vec![Expr::Param { name: "t".to_string() }]);
}

#[test]
fn a_script_call_with_known_arguments_is_a_constant_of_the_plan() {
    let (_, checked) = checked("script fn twice(x: duration) -> duration { x * 2 }\nprotocol p() {\n  wait twice(1500 ms)\n}\n");
    let waits = waits(&checked);
    assert_eq!(waits, vec![Expr::Const { value: PlanValue::Quantity { value: 3.0, unit: "s".to_string() } }]);
}

#[test]
fn the_node_under_the_cursor_is_the_innermost_one() {
    let (source, checked) = checked("protocol p() {\n  let d = 2 s\n  wait d + 500 ms\n}\n");
    let at = source.find("500 ms").expect("in the source") + 1;
    let (span, types) = checked.type_at(FileId(0), at).expect("a node");
    assert_eq!(&source[span.range()], "500 ms");
    assert_eq!(types, vec![&Ty::Quantity(labflow_check::units::Dim::DURATION)]);
    let at = source.find("+ 500").expect("in the source");
    let (span, _) = checked.type_at(FileId(0), at).expect("a node");
    assert_eq!(&source[span.range()], "d + 500 ms");
}

#[test]
fn the_lowering_evaluates_nothing() {
    // The lowering reads the typed tree only: it has no evaluator and no script runtime.
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/src/lower.rs")).expect("readable");
    for word in ["Eval", "eval::", "ScriptRuntime", "call_at_check", "ast::Expr"] {
        assert!(!text.contains(word), "lower.rs mentions `{word}`");
    }
}

#[test]
fn types_of_several_evaluations_join_to_what_they_all_are() {
    let inst = |s: &str| Ty::Pose(Some(Frame::Inst(s.to_string())));
    // A pose in one of two frames is a pose; a count or a number is a number; lists join
    // element types; nothing in common is unknown; an evaluation that found nothing adds nothing.
    assert_eq!(typed::join(&inst("a"), &inst("b")), Ty::Pose(None));
    assert_eq!(typed::join(&inst("a"), &inst("a")), inst("a"));
    assert_eq!(typed::join(&Ty::Count, &Ty::Number), Ty::Number);
    assert_eq!(typed::join(&Ty::List(Box::new(inst("a"))), &Ty::List(Box::new(inst("b")))), Ty::List(Box::new(Ty::Pose(None))));
    assert_eq!(typed::join(&Ty::Text, &Ty::Bool), Ty::Unknown);
    assert_eq!(typed::join(&Ty::Unknown, &Ty::Text), Ty::Text);
}

#[test]
fn every_distinct_type_of_a_node_is_kept_in_order() {
    // In the CMC protocol `s.handover` is evaluated once per station of
    // `for s in [pipetting, sealer, reader]`: a pose in each station's instrument frame, in that
    // order; the join of the three is a pose.
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../protocols/cmc.lab");
    let source = std::fs::read_to_string(path).expect("readable");
    let checked = labflow_check::check_file(Path::new(path), &labflow_check::loader::DiskFileSystem).expect("readable");
    assert_eq!(checked.errors(), 0);
    let handover = node_in(&source, &checked, "s.handover", "s.handover with r2");
    let inst = |s: &str| Ty::Pose(Some(Frame::Inst(s.to_string())));
    assert_eq!(handover.types(), vec![&inst("pipetting"), &inst("sealer"), &inst("reader")]);
    assert_eq!(handover.ty, Ty::Pose(None));
}
