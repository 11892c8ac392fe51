//! Script calls in a run: the checking crate's [`ScriptRuntime`] runs them, and the runtime lends
//! each call its clock. The limit is wall time (`scripts { time_ms }`), in a dry-run too: it
//! protects the machine running the protocol, whose time is real even when the cell's is virtual.

use labflow_check::model::ScriptLimits;
use labflow_check::script::{ScriptRuntime, ScriptSet};
use labflow_check::value::RtValue;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Why a plan's script functions could not be used in a run.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ScriptError {
    /// The plan's script functions do not compile (a plan changed after it was checked); the
    /// message names the function's file, line and column.
    #[error("{0}")]
    Compile(String),
    /// A call failed: an error in its body, a limit of the lab's `scripts` block reached, an
    /// argument or a result not of the declared type.
    #[error("{message}")]
    Call { function: String, message: String },
}

/// Compiles a plan's script functions for a run, `random()` seeded by `seed`.
pub fn compile(set: &ScriptSet, limits: &ScriptLimits, seed: u64) -> Result<ScriptRuntime, ScriptError> {
    ScriptRuntime::new(set, limits, seed).map_err(|error| ScriptError::Compile(error.to_string()))
}

/// Calls a script function as a run does: under the lab's limits, stopped once `time_ms` of wall
/// time have passed since the call began.
pub fn call(scripts: &ScriptRuntime, name: &str, args: &[RtValue]) -> Result<RtValue, ScriptError> {
    let deadline = Instant::now() + Duration::from_millis(scripts.limits().time_ms);
    scripts
        .call(name, args, Arc::new(move || Instant::now() >= deadline))
        .map_err(|error| ScriptError::Call { function: name.to_string(), message: error.to_string() })
}
