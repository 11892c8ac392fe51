//! `labflow doc`: the reference printed from the checker's tables, and `docs/reference.md`,
//! which must be what the code writes now.

use std::process::{Command, Output};

fn labflow(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_labflow")).args(args).env("NO_COLOR", "1").output().expect("labflow runs")
}

fn stdout(out: &Output) -> String {
    String::from_utf8(out.stdout.clone()).expect("utf-8")
}

#[test]
fn the_committed_reference_is_what_the_code_writes() {
    let committed = std::fs::read_to_string("docs/reference.md").unwrap_or_default();
    let now = labflow::doc::markdown();
    assert!(
        committed == now,
        "docs/reference.md is not what `labflow doc --markdown` writes now; regenerate it with `{}`",
        labflow::doc::REGENERATE
    );
    let out = labflow(&["doc", "--markdown"]);
    assert_eq!(out.status.code(), Some(0));
    assert_eq!(stdout(&out), now, "the command prints what the function writes");
}

#[test]
fn with_no_topic_it_lists_the_topics() {
    let out = labflow(&["doc"]);
    assert_eq!(out.status.code(), Some(0));
    let text = stdout(&out);
    for topic in ["station", "arm_model", "probe", "statements", "for", "for-range", "builtins", "pose", "units", "frames"] {
        assert!(text.lines().any(|l| l.trim_start().starts_with(&format!("{topic} "))), "lists `{topic}`:\n{text}");
    }
}

#[test]
fn a_kind_prints_its_fields_with_type_default_and_example() {
    let out = labflow(&["doc", "station"]);
    assert_eq!(out.status.code(), Some(0));
    let text = stdout(&out);
    for field in labflow_check::schema::STATION.fields {
        assert!(text.contains(&format!("  {}: {}", field.name, field.ty.name())), "`{}`:\n{text}", field.name);
        assert!(text.contains(&format!("e.g. {}: {}", field.name, field.example)), "`{}`'s example:\n{text}", field.name);
    }
    assert!(text.contains("capture: capture (default: the model's `capture`, else 3 mm, 2 deg)"), "{text}");
    assert!(text.contains("action NAME takes DURATION") && text.contains("touch in marker"), "{text}");
}

#[test]
fn statements_units_and_builtins_print() {
    let text = stdout(&labflow(&["doc", "for"]));
    assert!(text.contains("for NAME in LIST") && text.contains("START..=END"), "`for` and `for-range`:\n{text}");
    let text = stdout(&labflow(&["doc", "statements"]));
    for statement in labflow_check::reference::STATEMENTS {
        assert!(text.contains(statement.syntax), "`{}`", statement.topic);
    }
    let text = stdout(&labflow(&["doc", "units"]));
    assert!(text.contains("1 cm = 10 mm") && text.contains("1 min = 60 s") && text.contains("1 g = 0.001 kg"), "{text}");
    assert!(text.contains("1 N\n") && text.contains("1 rad = 180/π deg"), "{text}");
    let text = stdout(&labflow(&["doc", "builtins"]));
    for builtin in labflow_check::reference::BUILTINS {
        assert!(text.contains(builtin.signature), "`{}`", builtin.name);
    }
}

#[test]
fn every_topic_prints() {
    for topic in labflow::doc::topics() {
        let text = labflow::doc::topic(&topic.name).unwrap_or_else(|| panic!("`{}` prints", topic.name));
        assert!(!text.trim().is_empty(), "`{}`", topic.name);
    }
}

#[test]
fn an_unknown_topic_exits_two_with_the_nearest() {
    let out = labflow(&["doc", "statoin"]);
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("no topic `statoin`") && stderr.contains("did you mean `station`?"), "{stderr}");
    let out = labflow(&["doc", "zzzzzzzzzzzz"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("`labflow doc` lists the topics"));
}
