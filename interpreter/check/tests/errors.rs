//! The typed errors read as the messages users saw before they were types: each expected text
//! here is the sentence the command printed, written out by hand.

use labflow_check::plan::{Plan, PlanError, PlanReadError, FORMAT};
use labflow_check::script::convert::{FromScriptError, ToScriptError};
use labflow_check::script::{ScriptError, ScriptType};

#[test]
fn plan_errors_read_as_sentences() {
    assert_eq!(PlanError::NotChecked(1).to_string(), "the program has 1 error; fix them first");
    assert_eq!(PlanError::NotChecked(3).to_string(), "the program has 3 errors; fix them first");
    assert_eq!(PlanError::NoProtocol.to_string(), "the file declares no protocol");
    let names = vec!["a".to_string(), "b".to_string()];
    assert_eq!(PlanError::UnknownProtocol { name: "c".into(), available: names.clone() }.to_string(), "no protocol `c`; the file has a, b");
    assert_eq!(PlanError::Ambiguous(names.clone()).to_string(), "the file has several protocols (a, b); choose one with --protocol");
    assert_eq!(
        PlanError::UnknownParam { name: "n".into(), available: Vec::new() }.to_string(),
        "the protocol has no parameter `n`; it takes none"
    );
    assert_eq!(
        PlanError::UnknownParam { name: "n".into(), available: names }.to_string(),
        "the protocol has no parameter `n`; it has a, b"
    );
    assert_eq!(PlanError::Rejected(Vec::new()).to_string(), "with these parameter values the protocol has 0 errors");
}

#[test]
fn a_text_that_is_no_plan_says_why() {
    assert!(matches!(Plan::from_json("{"), Err(PlanReadError::NotJson(_))));
    let no_format = Plan::from_json("{}").expect_err("no format");
    assert_eq!(no_format.to_string(), "not a plan: it has no `format` field");
    let other = Plan::from_json(r#"{"format": "labflow-plan/1"}"#).expect_err("another format");
    assert_eq!(other.to_string(), format!("this plan has format `labflow-plan/1`; this labflow reads `{FORMAT}`"));
    let invalid = Plan::from_json(&format!(r#"{{"format": "{FORMAT}"}}"#)).expect_err("no steps");
    assert!(matches!(invalid, PlanReadError::Invalid(_)), "{invalid}");
    assert!(invalid.to_string().starts_with("not a valid plan: "), "{invalid}");
}

#[test]
fn script_errors_nest_what_the_script_gave() {
    // A list of texts whose second item was an integer: the words say where, inside out.
    let found = FromScriptError::Item { index: 1, item: Box::new(FromScriptError::Other("3, an integer".into())) };
    let error = ScriptError::Returned { name: "bins".into(), found, expected: ScriptType::List { item: Box::new(ScriptType::Text) } };
    assert_eq!(error.to_string(), "script `bins` returned an array whose item 1 is 3, an integer, but its signature says list<text>");
    let error = ScriptError::Argument { name: "f".into(), param: "n".into(), error: ToScriptError::CountTooLarge(u64::MAX) };
    assert_eq!(error.to_string(), format!("script `f`, argument `n`: the count {} is too large for a script", u64::MAX));
    assert_eq!(ScriptError::Arity { name: "f".into(), expected: 2, given: 1 }.to_string(), "script `f` takes 2 arguments, got 1");
    assert_eq!(ScriptError::Abandoned("f".into()).to_string(), "script `f` was abandoned");
}
