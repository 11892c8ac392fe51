//! The `labflow` command: the command line and the language server. This is the only
//! crate that knows about terminals, JSON output formats and editors; the pipeline itself lives
//! in `labflow-check` (and, for dry-runs, `labflow-runtime`). It never links OpenCV: vision runs
//! in the `labflow-vision` worker (`vision_worker`). Built without the default `runtime`
//! feature, the command has no `dry-run` or `calibrate` and links no async runtime or simulator:
//! `new`, `check`, `plan`, `fmt`, `explain` and `lsp` need neither.

#[cfg(feature = "runtime")]
mod cameras;
#[cfg(feature = "runtime")]
pub mod cells;
pub mod cli;
pub mod diff;
pub mod doc;
#[cfg(feature = "runtime")]
pub mod dry_run;
#[cfg(feature = "runtime")]
pub mod journaling;
pub mod lsp;
pub mod new;
pub mod output;
pub mod plan_text;
#[cfg(feature = "runtime")]
pub mod recording;
pub mod render;
#[cfg(feature = "runtime")]
pub mod replay;
#[cfg(feature = "runtime")]
pub mod report;
#[cfg(feature = "runtime")]
pub mod run;
#[cfg(feature = "runtime")]
pub mod vision_sim;
#[cfg(feature = "runtime")]
pub mod vision_worker;
