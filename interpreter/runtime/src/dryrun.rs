//! Dry-runs: a plan against the simulated lab, in virtual time, once or many times over.
//!
//! A run uses a current-thread tokio runtime with a paused clock, so every wait of the simulated
//! devices is skipped over instantly while the timeline keeps the virtual times. Monte Carlo runs
//! draw a fresh world (disturbances, noise, faults) from each seed and spread over threads.

use crate::exec::{ExecOptions, Executor, RunReport};
use labflow_check::plan::Plan;
use labflow_drivers::model::Seating;
use labflow_drivers::sim::{Placement, SimConfig, SimLab, SimReport};
use serde::Serialize;
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicUsize, Ordering};

#[derive(Clone, Debug, Default)]
pub struct DryRunOptions {
    pub sim: SimConfig,
    pub exec: ExecOptions,
    /// Stop the run (and every simulated device) on Ctrl-C.
    pub interruptible: bool,
    /// Changes the simulated lab's devices before the run, e.g. vision that renders each frame
    /// and runs the real detection on it instead of the noise model.
    pub customize: Option<SimCustomizer>,
}

/// A change to the simulated lab's devices, made once the lab is built and before it runs.
#[derive(Clone)]
pub struct SimCustomizer(pub std::sync::Arc<dyn Fn(&mut SimLab) + Send + Sync>);

impl std::fmt::Debug for SimCustomizer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("SimCustomizer")
    }
}

/// One dry-run: what the executor did and what the simulated world saw.
#[derive(Clone, Debug, Serialize)]
pub struct DryRun {
    pub seed: u64,
    pub run: RunReport,
    pub world: SimReport,
    /// The placements of `world` by station (the same figures a Monte Carlo gives per station).
    pub stations: BTreeMap<String, StationStats>,
    /// The protocol did all it set out to: no failure stopped it or sent it into a `recover`
    /// block, every plate let go at a station seated in its nest and none was let go over no
    /// nest or storage, every pick held and every part went into its right bin. Whether each
    /// placement was also within the station's tolerance is reported beside it, not counted here.
    pub success: bool,
    pub warnings: Vec<String>,
}

/// Runs the plan once against a simulated lab built from its own lab description.
pub fn dry_run(plan: &Plan, options: &DryRunOptions) -> DryRun {
    let runtime = tokio::runtime::Builder::new_current_thread().enable_all().start_paused(true).build();
    let runtime = match runtime {
        Ok(rt) => rt,
        Err(e) => {
            // Without a runtime nothing can run; report it as the run's failure.
            let failure = crate::exec::Failure {
                step: 0,
                kind: "start",
                location: labflow_check::source::Location { file: plan.source.clone(), line: 0, column: 0, end_line: 0, end_column: 0 },
                reason: format!("the simulator could not start: {e}"),
                failure: crate::exec::FailureKind::Mistake,
                recoverable: false,
            };
            let run = RunReport { failure: Some(failure), ..RunReport::default() };
            let world = SimReport::default();
            return DryRun { seed: options.sim.seed, run, world, stations: BTreeMap::new(), success: false, warnings: Vec::new() };
        }
    };
    let mut sim = SimLab::new(&plan.lab, options.sim.clone());
    if let Some(customize) = &options.customize {
        (customize.0)(&mut sim);
    }
    let run = runtime.block_on(async {
        let mut exec = options.exec.clone();
        exec.seed = options.sim.seed;
        if options.interruptible {
            let cancel = exec.cancel.get_or_insert_with(Default::default).clone();
            tokio::spawn(async move {
                if tokio::signal::ctrl_c().await.is_ok() {
                    cancel.notify_one();
                }
            });
        }
        let executor = Executor::new(plan, &sim.devices, exec).with_progress(sim.step_started.clone());
        executor.run().await
    });
    let world = sim.report();
    let success = run.failure.is_none()
        && run.recovered == 0
        && world.placements.iter().all(|p| p.outcome == Seating::Seated)
        && world.loose.is_empty()
        && world.picks.iter().all(|p| p.held)
        && world.sorted.iter().all(|s| s.correct);
    let mut warnings = Vec::new();
    for (arm, fraction) in &run.reach_used {
        if *fraction > 0.95 {
            warnings.push(format!("`{arm}` reached {:.1}% of its reach: the margin is under 5%", fraction * 100.0));
        }
    }
    if sim.devices.refused() > 0 {
        warnings.push(format!("the limiter refused {} command(s)", sim.devices.refused()));
    }
    let stations = per_station([&world]);
    DryRun { seed: options.sim.seed, run, world, stations, success, warnings }
}

/// The placements at one station, over one run or many: how each came to rest, and their errors.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct StationStats {
    pub placements: usize,
    /// By outcome (`Placement::outcome`): in the nest, cocked on its chamfer, beside it, let go
    /// too high above it, driven into it.
    pub seated: usize,
    pub partial: usize,
    pub missed: usize,
    pub dropped_high: usize,
    pub crashed: usize,
    /// Within the station's tolerance (the precision asked for), whatever the outcome.
    pub within_tolerance: usize,
    /// Success rate, the share `seated`, and its 95 % Wilson interval.
    pub rate: f64,
    pub interval: (f64, f64),
    /// The share within tolerance.
    pub tolerance_rate: f64,
    /// Position error (in the nest's plane), mm: mean, 95th percentile, largest.
    pub mean_mm: f64,
    pub p95_mm: f64,
    pub max_mm: f64,
    /// Angle error, deg: mean and 95th percentile.
    pub mean_deg: f64,
    pub p95_deg: f64,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct MonteCarlo {
    pub runs: usize,
    /// Runs that ended with every plate seated, every pick and part good and no unhandled
    /// failure.
    pub successful_runs: usize,
    pub run_rate: f64,
    pub run_interval: (f64, f64),
    /// Over all placements at stations of all runs: how many, how many seated (the success
    /// rate and its interval count those) and how many within tolerance.
    pub placements: usize,
    pub seated: usize,
    pub within_tolerance: usize,
    pub placement_rate: f64,
    pub placement_interval: (f64, f64),
    pub tolerance_rate: f64,
    pub stations: BTreeMap<String, StationStats>,
    /// Plates let go into storage, and over no nest or storage, over all runs.
    pub stored: usize,
    pub loose: usize,
    /// Runs stopped by an unhandled failure, by failure kind.
    pub failures: BTreeMap<String, usize>,
    /// Failures `recover` blocks handled, by kind.
    pub recovered: BTreeMap<String, usize>,
    /// Requested faults that never fired, by fault (as the flag writes it): in how many runs.
    pub unfired: BTreeMap<String, usize>,
    /// Predicted duration, s: mean, smallest, largest.
    pub duration_mean: f64,
    pub duration_min: f64,
    pub duration_max: f64,
}

/// The placements of these runs' worlds, by station.
pub fn per_station<'a>(worlds: impl IntoIterator<Item = &'a SimReport>) -> BTreeMap<String, StationStats> {
    let mut by_station: BTreeMap<String, Vec<&Placement>> = BTreeMap::new();
    for world in worlds {
        for p in &world.placements {
            by_station.entry(p.station.clone()).or_default().push(p);
        }
    }
    let mut stations = BTreeMap::new();
    for (station, placements) in by_station {
        let n = placements.len();
        let count = |outcome: Seating| placements.iter().filter(|p| p.outcome == outcome).count();
        let seated = count(Seating::Seated);
        let within_tolerance = placements.iter().filter(|p| p.within_tolerance).count();
        let mut mm: Vec<f64> = placements.iter().map(|p| p.position_error.get()).collect();
        let mut deg: Vec<f64> = placements.iter().map(|p| p.angle_error.get()).collect();
        mm.sort_by(f64::total_cmp);
        deg.sort_by(f64::total_cmp);
        let stats = StationStats {
            placements: n,
            seated,
            partial: count(Seating::Partial),
            missed: count(Seating::Missed),
            dropped_high: count(Seating::DroppedHigh),
            crashed: count(Seating::Crashed),
            within_tolerance,
            rate: seated as f64 / n.max(1) as f64,
            interval: wilson(seated, n),
            tolerance_rate: within_tolerance as f64 / n.max(1) as f64,
            mean_mm: mean(&mm),
            p95_mm: percentile(&mm, 0.95),
            max_mm: mm.last().copied().unwrap_or(0.0),
            mean_deg: mean(&deg),
            p95_deg: percentile(&deg, 0.95),
        };
        stations.insert(station, stats);
    }
    stations
}

/// `runs` dry-runs with seeds `first_seed..first_seed + runs`, on `threads` threads.
/// `progress` is called after each run with the number done so far.
pub fn monte_carlo(plan: &Plan, options: &DryRunOptions, runs: usize, threads: usize, progress: &(dyn Fn(usize) + Sync)) -> MonteCarlo {
    let done = AtomicUsize::new(0);
    let next = AtomicUsize::new(0);
    let threads = threads.clamp(1, runs.max(1));
    let first_seed = options.sim.seed;
    let mut results: Vec<DryRun> = std::thread::scope(|scope| {
        let workers: Vec<_> = (0..threads)
            .map(|_| {
                scope.spawn(|| {
                    let mut mine = Vec::new();
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        if i >= runs {
                            break;
                        }
                        let mut run_options = options.clone();
                        run_options.sim.seed = first_seed.wrapping_add(i as u64);
                        run_options.exec.timeline = false;
                        mine.push(dry_run(plan, &run_options));
                        progress(done.fetch_add(1, Ordering::Relaxed) + 1);
                    }
                    mine
                })
            })
            .collect();
        workers.into_iter().flat_map(|w| w.join().unwrap_or_default()).collect()
    });
    results.sort_by_key(|r| r.seed);
    summarize(&results)
}

pub fn summarize(results: &[DryRun]) -> MonteCarlo {
    let runs = results.len();
    let successful_runs = results.iter().filter(|r| r.success).count();
    let mut failures: BTreeMap<String, usize> = BTreeMap::new();
    let mut recovered: BTreeMap<String, usize> = BTreeMap::new();
    for result in results {
        if let Some(f) = &result.run.failure {
            *failures.entry(f.failure.name().to_string()).or_default() += 1;
        }
        for kind in &result.run.recovered_failures {
            *recovered.entry(kind.name().to_string()).or_default() += 1;
        }
    }
    // Each line of a run's `unfired` starts with the fault in backticks.
    let mut unfired: BTreeMap<String, usize> = BTreeMap::new();
    for result in results {
        for line in &result.world.unfired {
            if let Some(fault) = line.split('`').nth(1) {
                *unfired.entry(fault.to_string()).or_default() += 1;
            }
        }
    }
    let stations = per_station(results.iter().map(|r| &r.world));
    let placements: usize = stations.values().map(|s| s.placements).sum();
    let seated: usize = stations.values().map(|s| s.seated).sum();
    let within_tolerance: usize = stations.values().map(|s| s.within_tolerance).sum();
    let durations: Vec<f64> = results.iter().map(|r| r.run.duration).collect();
    MonteCarlo {
        runs,
        successful_runs,
        run_rate: successful_runs as f64 / runs.max(1) as f64,
        run_interval: wilson(successful_runs, runs),
        placements,
        seated,
        within_tolerance,
        placement_rate: seated as f64 / placements.max(1) as f64,
        placement_interval: wilson(seated, placements),
        tolerance_rate: within_tolerance as f64 / placements.max(1) as f64,
        stations,
        stored: results.iter().map(|r| r.world.stored.len()).sum(),
        loose: results.iter().map(|r| r.world.loose.len()).sum(),
        failures,
        recovered,
        unfired,
        duration_mean: mean(&durations),
        duration_min: if durations.is_empty() { 0.0 } else { durations.iter().copied().fold(f64::INFINITY, f64::min) },
        duration_max: durations.iter().copied().fold(0.0, f64::max),
    }
}

fn mean(values: &[f64]) -> f64 {
    if values.is_empty() {
        0.0
    } else {
        values.iter().sum::<f64>() / values.len() as f64
    }
}

/// Nearest-rank percentile of sorted values.
fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let rank = (p * sorted.len() as f64).ceil() as usize;
    sorted[rank.clamp(1, sorted.len()) - 1]
}

/// The Wilson score interval for `successes` out of `n` at 95 % (z = 1.96).
pub fn wilson(successes: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let z = 1.959_963_984_540_054;
    let n_f = n as f64;
    let p = successes as f64 / n_f;
    let denominator = 1.0 + z * z / n_f;
    let centre = (p + z * z / (2.0 * n_f)) / denominator;
    let half = z * ((p * (1.0 - p) / n_f) + z * z / (4.0 * n_f * n_f)).sqrt() / denominator;
    ((centre - half).max(0.0), (centre + half).min(1.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_matches_the_published_formula() {
        // Hand-computed with z = 1.96: 95 of 100 gives (0.8883, 0.9785).
        let (lo, hi) = wilson(95, 100);
        assert!((lo - 0.8883).abs() < 5e-4 && (hi - 0.9785).abs() < 5e-4, "{lo} {hi}");
        // 0 of 10: the upper bound is z²/(n + z²) = 3.8416/13.8416.
        let (lo, hi) = wilson(0, 10);
        assert_eq!(lo, 0.0);
        assert!((hi - 3.8416 / 13.8416).abs() < 1e-4);
    }

    #[test]
    fn percentiles_use_the_nearest_rank() {
        let values: Vec<f64> = (1..=20).map(f64::from).collect();
        assert_eq!(percentile(&values, 0.95), 19.0);
        assert_eq!(percentile(&values, 0.5), 10.0);
        assert_eq!(percentile(&[], 0.5), 0.0);
    }
}
