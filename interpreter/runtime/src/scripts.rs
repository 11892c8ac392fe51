//! Script calls in a run: the checking crate's [`ScriptRuntime`] runs them, and the runtime lends
//! each call its clock. The limit is wall time (`scripts { time_ms }`), in a dry-run too: it
//! protects the machine running the protocol, whose time is real even when the cell's is virtual.

use labflow_check::script::ScriptRuntime;
use labflow_check::value::RtValue;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Calls a script function as a run does: under the lab's limits, stopped once `time_ms` of wall
/// time have passed since the call began.
pub fn call(scripts: &ScriptRuntime, name: &str, args: &[RtValue]) -> Result<RtValue, String> {
    let deadline = Instant::now() + Duration::from_millis(scripts.limits().time_ms);
    scripts.call(name, args, Arc::new(move || Instant::now() >= deadline)).map_err(|e| e.to_string())
}
