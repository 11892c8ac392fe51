//! The JSON Schemas of `docs/schema/`: each is what the types generate now (`BLESS=1` writes
//! them), and the command's JSON of the three example protocols (a plan, a dry-run and a small
//! Monte Carlo each) is valid under them, while a document with a field of the wrong type is not.

use serde_json::Value;
use std::process::Command;

const EXAMPLES: [&str; 3] = ["protocols/cmc.lab", "protocols/qr_sort.lab", "protocols/scanner_pick.lab"];

/// Each schema's file, named by its format and version, and the schema the types give now.
fn schemas() -> Vec<(String, Value)> {
    [
        (labflow_check::plan::FORMAT, labflow_check::plan::json_schema()),
        (labflow_runtime::dryrun::FORMAT, labflow_runtime::schema::dry_run_schema()),
        (labflow_runtime::dryrun::MONTE_CARLO_FORMAT, labflow_runtime::schema::monte_carlo_schema()),
    ]
    .into_iter()
    .map(|(format, schema)| (format!("docs/schema/{}.schema.json", format.replace('/', "-")), schema))
    .collect()
}

fn text_of(schema: &Value) -> String {
    serde_json::to_string_pretty(schema).expect("a schema is JSON") + "\n"
}

#[test]
fn the_committed_schemas_are_what_the_types_generate() {
    let bless = std::env::var_os("BLESS").is_some();
    for (path, schema) in schemas() {
        let now = text_of(&schema);
        if bless {
            std::fs::create_dir_all("docs/schema").expect("docs/schema");
            std::fs::write(&path, &now).expect("writable");
            continue;
        }
        let committed = std::fs::read_to_string(&path).unwrap_or_default();
        assert!(
            committed == now,
            "{path} is not what the types generate now; regenerate with `BLESS=1 cargo test -p labflow --test schemas`"
        );
    }
}

fn validator(path: &str) -> jsonschema::Validator {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let schema: Value = serde_json::from_str(&text).expect("a schema is JSON");
    jsonschema::validator_for(&schema).unwrap_or_else(|e| panic!("{path} is a schema: {e}"))
}

#[track_caller]
fn assert_valid(validator: &jsonschema::Validator, document: &Value, what: &str) {
    let errors: Vec<String> = validator.iter_errors(document).take(10).map(|e| format!("{} at {}", e, e.instance_path())).collect();
    assert!(errors.is_empty(), "{what} is not valid under its schema:\n{errors:#?}");
}

fn json_of(args: &[&str]) -> Value {
    let out = Command::new(env!("CARGO_BIN_EXE_labflow")).args(args).env("NO_COLOR", "1").output().expect("labflow runs");
    assert!(out.status.code().is_some_and(|c| c == 0 || c == 1), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{args:?} prints JSON: {e}"))
}

fn path(format: &str) -> String {
    format!("docs/schema/{}.schema.json", format.replace('/', "-"))
}

#[test]
fn every_schema_carries_its_format() {
    for (file, schema) in schemas() {
        let format = &schema["properties"]["format"]["const"];
        assert!(format.is_string() && file.contains(&format.as_str().unwrap_or_default().replace('/', "-")), "{file}: {format}");
        assert!(schema["required"].as_array().is_some_and(|r| r.contains(&Value::from("format"))), "{file} requires its format");
    }
}

#[test]
fn the_examples_plans_are_valid() {
    let plans = validator(&path(labflow_check::plan::FORMAT));
    for example in EXAMPLES {
        let plan = json_of(&["plan", example, "--json"]);
        assert_valid(&plans, &plan, &format!("the plan of {example}"));
    }
}

#[test]
fn the_examples_dry_runs_and_monte_carlos_are_valid() {
    let runs = validator(&path(labflow_runtime::dryrun::FORMAT));
    let monte_carlos = validator(&path(labflow_runtime::dryrun::MONTE_CARLO_FORMAT));
    for example in EXAMPLES {
        let run = json_of(&["dry-run", example, "--format", "json"]);
        assert_valid(&runs, &run, &format!("the dry-run of {example}"));
        let many = json_of(&["dry-run", example, "--runs", "3", "--format", "json"]);
        assert_valid(&monte_carlos, &many, &format!("the Monte Carlo of {example}"));
    }
}

#[test]
fn a_failed_run_is_valid() {
    // A grasp lost where nothing handles it: the run stops with a failure, which the schema
    // describes too.
    let runs = validator(&path(labflow_runtime::dryrun::FORMAT));
    let run = json_of(&["dry-run", "tests/fixtures/W0601.lab", "--format", "json", "--fault", "grasp-lost@n=1"]);
    assert!(run["run"]["failure"].is_object(), "the run failed: {run}");
    assert_valid(&runs, &run, "a failed dry-run");
}

#[test]
fn a_field_of_the_wrong_type_is_refused() {
    let plans = validator(&path(labflow_check::plan::FORMAT));
    let mut plan = json_of(&["plan", "protocols/qr_sort.lab", "--json"]);
    assert!(plans.is_valid(&plan));
    plan["steps"][0]["id"] = Value::from("one");
    assert!(!plans.is_valid(&plan), "a step id that is text");
    let mut other = json_of(&["plan", "protocols/qr_sort.lab", "--json"]);
    other["format"] = Value::from("labflow-plan/2");
    assert!(!plans.is_valid(&other), "another format");

    let runs = validator(&path(labflow_runtime::dryrun::FORMAT));
    let mut run = json_of(&["dry-run", "protocols/scanner_pick.lab", "--format", "json"]);
    assert!(runs.is_valid(&run));
    run["run"]["timeline"][0]["start"] = Value::from("soon");
    assert!(!runs.is_valid(&run), "a start that is text");

    let monte_carlos = validator(&path(labflow_runtime::dryrun::MONTE_CARLO_FORMAT));
    let mut many = json_of(&["dry-run", "protocols/scanner_pick.lab", "--runs", "3", "--format", "json"]);
    assert!(monte_carlos.is_valid(&many));
    many["runs"] = Value::from(-3);
    assert!(!monte_carlos.is_valid(&many), "a negative count of runs");
}
