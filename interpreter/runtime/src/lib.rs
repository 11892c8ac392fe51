//! Runs Lab plans: the executor ([`exec`]) against any [`labflow_drivers::Devices`], dry-runs and
//! Monte Carlo against the simulated lab ([`dryrun`]), and the differential soundness test that
//! judges the checker's verdicts against exact dry-runs ([`soundness`]); runs are recorded to MCAP
//! by [`record`]. Everything with a clock, tasks or signals lives here; what it runs comes from
//! `labflow-check`'s plan.

pub mod cell;
pub mod dryrun;
pub mod exec;
pub mod journal;
pub mod live;
pub mod record;
pub mod schema;
pub mod scripts;
pub mod soundness;

pub use labflow_check as check;
pub use labflow_drivers as drivers;
