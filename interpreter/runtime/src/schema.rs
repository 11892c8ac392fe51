//! The JSON Schemas of a dry-run's JSON ([`crate::dryrun::FORMAT`]) and a Monte Carlo's
//! ([`crate::dryrun::MONTE_CARLO_FORMAT`]), generated from the types that serialize them
//! (`schemars` derives beside `Serialize`), as the plan's is (`labflow_check::plan::json_schema`).
//! `docs/schema/` holds them; the root crate's `tests/schemas.rs` holds the files to these and
//! the command's output to the files.
//!
//! The executor's report (`exec::RunReport`, its timeline and log entries) is described here by
//! hand rather than derived in `exec/mod.rs`, which another change is reworking: each of these
//! objects takes no property but those listed (`additionalProperties: false`), so a field added
//! there and not here fails the validation of the examples' output.

use crate::dryrun::{DryRun, MonteCarlo};
use crate::exec::trace::TraceEntry;
use crate::exec::{Failure, FailureKind, FrameFailure};
use crate::exec::{LogEntry, RunReport, TimelineEntry};
use labflow_drivers::error::DeviceFailure;
use schemars::{JsonSchema, Schema, SchemaGenerator};
use serde_json::{json, Value};
use std::borrow::Cow;

/// A schema from a JSON object (anything else is the schema that takes everything).
fn schema(value: Value) -> Schema {
    match value {
        Value::Object(map) => Schema::from(map),
        _ => Schema::from(true),
    }
}

fn sub<T: JsonSchema>(generator: &mut SchemaGenerator) -> Value {
    generator.subschema_for::<T>().to_value()
}

impl JsonSchema for TimelineEntry {
    fn schema_name() -> Cow<'static, str> {
        "TimelineEntry".into()
    }

    fn json_schema(_: &mut SchemaGenerator) -> Schema {
        schema(json!({
            "description": "One step as it ran.",
            "type": "object",
            "properties": {
                "step": { "type": "integer", "minimum": 0 },
                "kind": { "type": "string" },
                "action": { "description": "What it did, in the words a recording uses for the step (`sealer.run`, `pick plate from rack with r2`, `localize reader`, `wait 5 s`), a resolved target by its name.", "type": "string" },
                "line": { "type": "integer", "minimum": 0 },
                "start": { "description": "Seconds from the start of the run.", "type": "number" },
                "duration": { "type": "number" },
                "devices": { "type": "string" },
                "iteration": { "description": "The iterations of the loops around the step, outermost first: `repeat 2/5` (the second of five), `repeat 3` (the third of a `repeat until`), `i = 2` (an index), `s = reader` (a `for` over a list, by its element; `item 3/12` when the element has no short name); left out outside loops.", "type": "string" }
            },
            "required": ["step", "kind", "action", "line", "start", "duration", "devices"],
            "additionalProperties": false
        }))
    }
}

impl JsonSchema for LogEntry {
    fn schema_name() -> Cow<'static, str> {
        "LogEntry".into()
    }

    fn json_schema(_: &mut SchemaGenerator) -> Schema {
        schema(json!({
            "type": "object",
            "properties": {
                "time": { "type": "number" },
                "step": { "type": "integer", "minimum": 0 },
                "text": { "type": "string" }
            },
            "required": ["time", "step", "text"],
            "additionalProperties": false
        }))
    }
}

impl JsonSchema for RunReport {
    fn schema_name() -> Cow<'static, str> {
        "RunReport".into()
    }

    fn json_schema(generator: &mut SchemaGenerator) -> Schema {
        schema(json!({
            "description": "What the executor did.",
            "type": "object",
            "properties": {
                "duration": { "description": "Seconds from start to end (virtual in a dry-run).", "type": "number" },
                "steps": { "type": "integer", "minimum": 0 },
                "timeline": { "type": "array", "items": sub::<TimelineEntry>(generator) },
                "logs": { "type": "array", "items": sub::<LogEntry>(generator) },
                "retries": { "type": "integer", "minimum": 0 },
                "recovered": { "type": "integer", "minimum": 0 },
                "recovered_failures": { "description": "The kinds of the failures a `recover` block handled.", "type": "array", "items": sub::<FailureKind>(generator) },
                "failure": { "anyOf": [sub::<Failure>(generator), { "type": "null" }] },
                "stop_failures": { "description": "Devices that could not be stopped after a failure.", "type": "array", "items": { "type": "string" } },
                "reach_used": { "description": "For each arm, the largest share of its reach a move used.", "type": "object", "additionalProperties": { "type": "number" } },
                "seen_empty": { "description": "The zones whose last scan saw nothing.", "type": "array", "items": { "type": "string" } },
                "trace": { "description": "What each step touched, when the run was traced.", "type": "array", "items": sub::<TraceEntry>(generator) }
            },
            "required": ["duration", "steps", "timeline", "logs", "retries", "recovered", "recovered_failures", "failure", "stop_failures", "reach_used", "seen_empty"],
            "additionalProperties": false
        }))
    }
}

impl FailureKind {
    /// Every failure kind, in the order of the variants.
    pub fn all() -> Vec<FailureKind> {
        let mut out: Vec<FailureKind> = DeviceFailure::ALL.iter().map(|d| FailureKind::Device(*d)).collect();
        out.extend([
            FailureKind::Refused,
            FailureKind::Unsupported,
            FailureKind::Frame(FrameFailure::Unknown),
            FailureKind::Frame(FrameFailure::Stale),
            FailureKind::Type,
            FailureKind::Bound,
            FailureKind::Mistake,
            FailureKind::DeviceFault,
            FailureKind::Cancelled,
            FailureKind::Aborted,
        ]);
        out
    }
}

/// A failure kind is written as its name (`grasp-lost`, `aborted`).
impl JsonSchema for FailureKind {
    fn schema_name() -> Cow<'static, str> {
        "FailureKind".into()
    }

    fn json_schema(_: &mut SchemaGenerator) -> Schema {
        let names: Vec<&str> = FailureKind::all().into_iter().map(FailureKind::name).collect();
        schema(json!({ "type": "string", "enum": names }))
    }
}

/// The schema of a type as it serializes, with its `format` fixed to `format`.
pub fn root_schema<T: JsonSchema>(format: &str) -> Value {
    labflow_check::plan::schema_of::<T>(format)
}

/// The schema of `labflow dry-run --format json`.
pub fn dry_run_schema() -> Value {
    root_schema::<DryRun>(crate::dryrun::FORMAT)
}

/// The schema of `labflow dry-run --runs N --format json`.
pub fn monte_carlo_schema() -> Value {
    root_schema::<MonteCarlo>(crate::dryrun::MONTE_CARLO_FORMAT)
}
