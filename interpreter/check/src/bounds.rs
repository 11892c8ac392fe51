//! The run's bounds: one table that the checker and the executor both hold a run to, so that a
//! constant that breaks one is a check error (`E0205`) and never a stop in the middle of a run.
//!
//! The checker reports a constant beyond a bound at the construct that has it; the executor
//! stops a run at the step that reaches one with a value only known then (a variable, a count
//! read from the cell). Every run ends: every loop and every wait is bounded.

use labflow_cell::units::Seconds;

/// The most `on failure retry N` may ask for: more retries of a failing physical step are a
/// mistake, and a run must never retry forever.
pub const MAX_RETRIES: u64 = 100;

/// The longest single `wait`: a year.
pub const MAX_WAIT: Seconds = Seconds::new(365.0 * 24.0 * 3600.0);

/// The most frames one `measure` averages.
pub const MAX_FRAMES: u64 = 100_000;

/// The most iterations of a `repeat until` before the run is taken to be stuck.
pub const MAX_ITERATIONS: u64 = 100_000;

/// The most step attempts of a run, retries included: a `repeat` with an enormous count would
/// otherwise never finish.
pub const MAX_STEPS: u64 = 20_000_000;

/// Every bound, for the reference and the README: name, value, what it bounds.
pub fn table() -> Vec<(&'static str, String, &'static str)> {
    use crate::units::format_count;
    vec![
        ("retries", format_count(MAX_RETRIES), "`on failure retry N`: N at most"),
        ("wait", "1 year".to_string(), "one `wait`"),
        ("frames", format_count(MAX_FRAMES), "one `measure ... over N frames`"),
        ("iterations", format_count(MAX_ITERATIONS), "one `repeat until` loop"),
        ("steps", format_count(MAX_STEPS), "step attempts in one run, retries included"),
    ]
}
