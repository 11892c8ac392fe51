//! Dry-runs: a plan against the simulated lab, in virtual time, once or many times over.
//!
//! A run uses a current-thread tokio runtime with a paused clock, so every wait of the simulated
//! devices is skipped over instantly while the timeline keeps the virtual times. Monte Carlo runs
//! draw a fresh world (disturbances, noise, faults) from each seed and spread over threads.

use crate::exec::observe::{Observer, RunEvent, RunObserver, Truth};
use crate::exec::{ExecOptions, Executor, RunReport};
use labflow_check::plan::Plan;
use labflow_drivers::model::Seating;
use labflow_drivers::sim::{Pick, Placement, SimConfig, SimLab, SimReport};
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

/// The `format` of a dry-run's JSON ([`DryRun`]): `seed`, `run` (the executor's report),
/// `world` (what the simulated world saw), `stations`, `success`, `problems`, `warnings`.
/// Version 2: a placement says its `outcome` in its nest and its `height`, plates let go into
/// storage are `world.stored` and over nothing `world.loose`, placements are counted a success
/// when seated, and `problems` name the outcomes (version 1 had one `placement-out-of-tolerance`).
/// Version 3: `run.timeline` is in the order the steps started (ties by step id), no longer in
/// the order they ended; each entry says its `action` in words (`sealer.run`, `pick plate from
/// rack with r2`), and its `iteration` names every loop around it (`repeat 2/5`, `s = sealer`,
/// `i = 2`), not only loops with an index.
pub const FORMAT: &str = "labflow-dry-run/3";

/// The `format` of a Monte Carlo's JSON ([`MonteCarlo`]): the fields of [`MonteCarlo`], rates as
/// fractions, intervals as `[low, high]`, errors in mm and degrees, durations in seconds.
/// Version 2: the placement rate counts seated plates (version 1 counted those within
/// tolerance, now `tolerance_rate`), stations count each outcome, `stored` and `loose` plates.
pub const MONTE_CARLO_FORMAT: &str = "labflow-monte-carlo/2";

/// One dry-run: what the executor did and what the simulated world saw.
#[derive(Clone, Debug, Serialize, schemars::JsonSchema)]
pub struct DryRun {
    /// [`FORMAT`].
    pub format: &'static str,
    pub seed: u64,
    pub run: RunReport,
    pub world: SimReport,
    /// The placements of `world` by station (the same figures a Monte Carlo gives per station).
    pub stations: BTreeMap<String, StationStats>,
    /// The protocol did all it set out to: no failure stopped it or sent it into a `recover`
    /// block, every plate let go at a station seated in its nest and none was let go over no
    /// nest or storage, every pick held and every part went into its right bin. Whether each
    /// placement was also within the station's tolerance is reported beside it (and a seated
    /// one outside it in `warnings`), not counted here.
    pub success: bool,
    /// What kept a run that finished from succeeding, each once (empty when it succeeded or
    /// when a failure stopped it: the failure is in `run.failure`).
    pub problems: Vec<Problem>,
    pub warnings: Vec<String>,
}

/// Why a run that finished did not succeed. The placements' are their outcomes
/// (`labflow_drivers::model::Seating`), each a failure of its own kind: a plate that did not seat
/// in its nest is not where the next step expects it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, schemars::JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum Problem {
    /// A plate came to rest on its nest's chamfer, cocked: let go just beyond the capture.
    PlacementPartial,
    /// A plate was let go beside its nest, beyond the capture's lead-in.
    PlacementMissed,
    /// A plate was let go higher above its nest than the nest's walls stand: it fell onto them.
    PlacementDroppedHigh,
    /// A plate was driven into its nest: let go below its seat.
    PlacementCrashed,
    /// A plate was let go over no nest and no storage.
    PlateLoose,
    /// A pick closed on nothing, or away from what it was sent for.
    PickMissed,
    /// A part went into another bin than its label's, or was dropped away from every bin.
    WrongBin,
    /// A zone's last scan saw nothing (`ZONE.empty` was true) while parts were still on it:
    /// outside the camera's view, or not detected. A loop `until ZONE.empty` ended with the work
    /// not done.
    PartsUnseen,
    /// A failure happened and a `recover` block handled it.
    Recovered,
}

impl Problem {
    pub fn describe(self) -> &'static str {
        match self {
            Problem::PlacementPartial => "plates left cocked on their nest's chamfer",
            Problem::PlacementMissed => "plates that missed their nest",
            Problem::PlacementDroppedHigh => "plates let go too high above their nest",
            Problem::PlacementCrashed => "plates driven into their nest",
            Problem::PlateLoose => "plates let go over no nest or storage",
            Problem::PickMissed => "picks that missed",
            Problem::WrongBin => "parts in the wrong bin or dropped",
            Problem::PartsUnseen => "zones taken for empty with parts still on them",
            Problem::Recovered => "failures that recover blocks handled",
        }
    }

    /// Whether the run's result is wrong, not only its path: a part put where it does not
    /// belong, a plate that did not seat. A handled failure is the protocol doing what it says;
    /// the command still exits 0.
    pub fn is_wrong_result(self) -> bool {
        !matches!(self, Problem::Recovered)
    }
}

impl DryRun {
    /// Whether the run ended wrongly: a failure stopped it, or a plate, a pick or a part ended
    /// where it must not (the dry-run command exits 1 then).
    pub fn failed(&self) -> bool {
        self.run.failure.is_some() || self.problems.iter().any(|p| p.is_wrong_result())
    }
}

/// What kept a run from succeeding, in a fixed order.
fn problems(run: &RunReport, world: &SimReport) -> Vec<Problem> {
    let mut out = Vec::new();
    for (outcome, problem) in [
        (Seating::Partial, Problem::PlacementPartial),
        (Seating::Missed, Problem::PlacementMissed),
        (Seating::DroppedHigh, Problem::PlacementDroppedHigh),
        (Seating::Crashed, Problem::PlacementCrashed),
    ] {
        if world.placements.iter().any(|p| p.outcome == outcome) {
            out.push(problem);
        }
    }
    if !world.loose.is_empty() {
        out.push(Problem::PlateLoose);
    }
    if world.picks.iter().any(|p| !p.held) {
        out.push(Problem::PickMissed);
    }
    if world.sorted.iter().any(|s| !s.correct) {
        out.push(Problem::WrongBin);
    }
    let left = |zone: &String| world.left_on_zones.iter().any(|(z, n)| z == zone && *n > 0);
    if run.seen_empty.iter().any(left) {
        out.push(Problem::PartsUnseen);
    }
    if run.recovered > 0 {
        out.push(Problem::Recovered);
    }
    out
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
            return DryRun {
                format: FORMAT,
                seed: options.sim.seed,
                run,
                world: SimReport::default(),
                stations: BTreeMap::new(),
                success: false,
                problems: Vec::new(),
                warnings: Vec::new(),
            };
        }
    };
    let mut sim = SimLab::new(&plan.lab, options.sim.clone());
    if let Some(customize) = &options.customize {
        (customize.0)(&mut sim);
    }
    let run = runtime.block_on(async {
        let mut exec = options.exec.clone();
        exec.seed = options.sim.seed;
        if let Some(inner) = exec.observer.take() {
            let truth = TruthObserver { inner, world: sim.world.clone(), told: std::sync::Mutex::new(Told::default()) };
            exec.observer = Some(Observer(std::sync::Arc::new(truth)));
        }
        if options.interruptible {
            let cancel = exec.cancel.get_or_insert_with(Default::default).clone();
            tokio::spawn(async move {
                if tokio::signal::ctrl_c().await.is_ok() {
                    cancel.cancel("interrupted (Ctrl-C)");
                }
            });
        }
        let executor = Executor::new(plan, &sim.devices, exec).with_progress(sim.step_started.clone());
        executor.run().await
    });
    let world = sim.report();
    let problems = problems(&run, &world);
    let success = run.failure.is_none() && problems.is_empty();
    let mut warnings = Vec::new();
    for (arm, fraction) in &run.reach_used {
        if *fraction > 0.95 {
            warnings.push(format!("`{arm}` reached {:.1}% of its reach: the margin is under 5%", fraction * 100.0));
        }
    }
    if sim.devices.refused() > 0 {
        warnings.push(format!("the limiter refused {} command(s)", sim.devices.refused()));
    }
    let outside = world.placements.iter().filter(|p| p.outcome == Seating::Seated && !p.within_tolerance).count();
    if outside > 0 {
        warnings.push(format!(
            "{outside} placement(s) seated in the nest but let go outside the station's tolerance: the nest forgave what the protocol asked for"
        ));
    }
    let stations = per_station([&world]);
    DryRun { format: FORMAT, seed: options.sim.seed, run, world, stations, success, problems, warnings }
}

/// Tells the run's observer what the simulated world saw of each pick and place, added to the
/// [`RunEvent::Handled`] as its [`Truth`]: for a place, the plate the world judged let go by that
/// arm (a placement at a station, a plate stored or loose) that no earlier place was told; for a
/// pick, the pick of a part or target the world judged since the last pick. Everything else
/// passes through as it is.
struct TruthObserver {
    inner: Observer,
    world: labflow_drivers::sim::devices::Shared,
    /// Which placements, stored and loose plates were told, and how many picks.
    told: std::sync::Mutex<Told>,
}

#[derive(Default)]
struct Told {
    placements: std::collections::BTreeSet<usize>,
    stored: std::collections::BTreeSet<usize>,
    loose: std::collections::BTreeSet<usize>,
    picks: usize,
}

/// The first of these, in order, that is this arm's and was not told yet; marked told.
fn untold<'a, T>(items: &'a [T], arm: &str, arm_of: impl Fn(&T) -> &str, told: &mut std::collections::BTreeSet<usize>) -> Option<&'a T> {
    let (index, item) = items.iter().enumerate().find(|(i, item)| !told.contains(i) && arm_of(item) == arm)?;
    told.insert(index);
    Some(item)
}

impl RunObserver for TruthObserver {
    fn event(&self, event: &RunEvent) {
        let RunEvent::Handled(handling) = event else {
            self.inner.0.event(event);
            return;
        };
        let truth = match (self.world.lock(), self.told.lock()) {
            (Ok(world), Ok(mut told)) => {
                let report = &world.report;
                let told = &mut *told;
                let arm = handling.arm.as_str();
                if handling.kind == "place" {
                    if let Some(p) = untold(&report.placements, arm, |p| &p.arm, &mut told.placements) {
                        Some(Truth {
                            judged: "placement",
                            at: Some(p.station.clone()),
                            error: [p.error_x.get(), p.error_y.get(), p.error_z.get()],
                            position_error: p.position_error.get(),
                            angle_error: p.angle_error.get(),
                            outcome: serde_json::to_value(p.outcome).ok().and_then(|v| v.as_str().map(str::to_string)),
                            within_tolerance: Some(p.within_tolerance),
                        })
                    } else if let Some(p) = untold(&report.stored, arm, |p| &p.arm, &mut told.stored) {
                        Some(Truth {
                            judged: "stored",
                            at: Some(p.storage.clone()),
                            error: [p.error_x.get(), p.error_y.get(), p.error_z.get()],
                            position_error: p.position_error.get(),
                            angle_error: p.angle_error.get(),
                            outcome: None,
                            within_tolerance: None,
                        })
                    } else {
                        untold(&report.loose, arm, |p| &p.arm, &mut told.loose).map(|p| Truth {
                            judged: "loose",
                            at: p.nearest.clone(),
                            error: [f64::NAN; 3],
                            position_error: p.distance.get(),
                            angle_error: f64::NAN,
                            outcome: Some("loose".to_string()),
                            within_tolerance: Some(false),
                        })
                    }
                } else if report.picks.len() > told.picks {
                    told.picks = report.picks.len();
                    report.picks.last().map(|p| Truth {
                        judged: "pick",
                        at: Some(p.what.clone()),
                        error: [p.error_x.get(), p.error_y.get(), 0.0],
                        position_error: p.error.get(),
                        angle_error: f64::NAN,
                        outcome: Some(if p.held { "held" } else { "missed" }.to_string()),
                        within_tolerance: None,
                    })
                } else {
                    None
                }
            }
            _ => None,
        };
        let mut handling = handling.clone();
        handling.truth = truth;
        self.inner.0.event(&RunEvent::Handled(handling));
    }
}

/// The errors of the picks that held, named as the studies name them: per axis (the mean of
/// the absolute error along x and along y), Euclidean (the mean distance in the plane), and the
/// repeatability (the spread of picks of one object about that object's own mean, pooled).
#[derive(Clone, Debug, Default, PartialEq, Serialize, schemars::JsonSchema)]
pub struct PickStats {
    pub picks: usize,
    pub held: usize,
    /// Mean |error| along x and along y, mm.
    pub mean_abs_x_mm: f64,
    pub mean_abs_y_mm: f64,
    /// Mean and standard deviation of the Euclidean error in the plane, mm.
    pub mean_mm: f64,
    pub sd_mm: f64,
    /// Pooled standard deviation about each object's mean, along x and y, mm, over the objects
    /// picked more than once (`None` when none was).
    pub repeatability_x_mm: Option<f64>,
    pub repeatability_y_mm: Option<f64>,
}

/// Statistics of picks, each with the run it was in (repeated picks of one object are those of
/// one run with the same `object`).
pub fn pick_stats<'a>(picks: impl IntoIterator<Item = (u64, &'a Pick)>) -> Option<PickStats> {
    let picks: Vec<(u64, &Pick)> = picks.into_iter().collect();
    if picks.is_empty() {
        return None;
    }
    let held: Vec<&(u64, &Pick)> = picks.iter().filter(|(_, p)| p.held).collect();
    let n = held.len().max(1) as f64;
    let mean_abs = |f: fn(&Pick) -> f64| held.iter().map(|(_, p)| f(p).abs()).sum::<f64>() / n;
    let errors: Vec<f64> = held.iter().map(|(_, p)| p.error.get()).collect();
    let mean_mm = mean(&errors);
    let sd_mm =
        if errors.len() > 1 { (errors.iter().map(|e| (e - mean_mm).powi(2)).sum::<f64>() / (errors.len() - 1) as f64).sqrt() } else { 0.0 };
    // Pooled within-object variance: Σ over objects of Σ (e − ē)², over Σ (n − 1).
    let mut groups: BTreeMap<(u64, usize), Vec<&Pick>> = BTreeMap::new();
    for (run, pick) in &held {
        if let Some(object) = pick.object {
            groups.entry((*run, object)).or_default().push(pick);
        }
    }
    let pooled = |f: fn(&Pick) -> f64| {
        let (mut squares, mut dof) = (0.0, 0usize);
        for group in groups.values().filter(|g| g.len() > 1) {
            let m = group.iter().map(|p| f(p)).sum::<f64>() / group.len() as f64;
            squares += group.iter().map(|p| (f(p) - m).powi(2)).sum::<f64>();
            dof += group.len() - 1;
        }
        (dof > 0).then(|| (squares / dof as f64).sqrt())
    };
    Some(PickStats {
        picks: picks.len(),
        held: held.len(),
        mean_abs_x_mm: mean_abs(|p| p.error_x.get()),
        mean_abs_y_mm: mean_abs(|p| p.error_y.get()),
        mean_mm,
        sd_mm,
        repeatability_x_mm: pooled(|p| p.error_x.get()),
        repeatability_y_mm: pooled(|p| p.error_y.get()),
    })
}

impl DryRun {
    /// The statistics of this run's picks.
    pub fn pick_stats(&self) -> Option<PickStats> {
        pick_stats(self.world.picks.iter().map(|p| (self.seed, p)))
    }
}

/// The placements at one station, over one run or many: how each came to rest, and their errors.
#[derive(Clone, Debug, Default, PartialEq, Serialize, schemars::JsonSchema)]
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
    /// Every placement's position error, mm, in increasing order (a Monte Carlo's histogram);
    /// not in the JSON, whose figures above say it.
    #[serde(skip)]
    pub errors_mm: Vec<f64>,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, schemars::JsonSchema)]
pub struct MonteCarlo {
    /// [`MONTE_CARLO_FORMAT`].
    pub format: &'static str,
    pub runs: usize,
    /// Runs that ended with every plate seated, every pick and part good and no unhandled
    /// failure.
    pub successful_runs: usize,
    pub run_rate: f64,
    pub run_interval: (f64, f64),
    /// Over all placements at stations of all runs: how many, how many seated and how many
    /// within tolerance.
    pub placements: usize,
    pub seated: usize,
    pub within_tolerance: usize,
    /// The success rate of placements and its interval: the plates seated, of every plate let go
    /// but those put into storage (the placements at stations and the `loose` plates, let go
    /// over no nest at all, which are failed placements too).
    pub placement_rate: f64,
    pub placement_interval: (f64, f64),
    /// The share of the same plates let go within their station's tolerance.
    pub tolerance_rate: f64,
    pub stations: BTreeMap<String, StationStats>,
    /// Plates let go into storage, and over no nest or storage, over all runs.
    pub stored: usize,
    pub loose: usize,
    /// Over all picks of all runs (repeated picks of one object within one run).
    pub picks: Option<PickStats>,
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
            errors_mm: mm,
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
    let loose: usize = results.iter().map(|r| r.world.loose.len()).sum();
    let durations: Vec<f64> = results.iter().map(|r| r.run.duration).collect();
    MonteCarlo {
        format: MONTE_CARLO_FORMAT,
        runs,
        successful_runs,
        run_rate: successful_runs as f64 / runs.max(1) as f64,
        run_interval: wilson(successful_runs, runs),
        placements,
        seated,
        within_tolerance,
        placement_rate: seated as f64 / (placements + loose).max(1) as f64,
        placement_interval: wilson(seated, placements + loose),
        tolerance_rate: within_tolerance as f64 / (placements + loose).max(1) as f64,
        stations,
        stored: results.iter().map(|r| r.world.stored.len()).sum(),
        loose,
        picks: pick_stats(results.iter().flat_map(|r| r.world.picks.iter().map(move |p| (r.seed, p)))),
        failures,
        recovered,
        unfired,
        duration_mean: mean(&durations),
        duration_min: if durations.is_empty() { 0.0 } else { durations.iter().copied().fold(f64::INFINITY, f64::min) },
        duration_max: durations.iter().copied().fold(0.0, f64::max),
    }
}

impl MonteCarlo {
    /// Whether the success rate is at least `required` with 95 % confidence: the lower bound of
    /// its Wilson interval is not under it.
    pub fn meets(&self, required: f64) -> bool {
        self.run_interval.0 >= required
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
