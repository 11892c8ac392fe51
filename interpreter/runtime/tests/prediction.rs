//! The checker's prediction of a placement (W0308) against the dry-run's Monte Carlo: for
//! generated cells (arms turned on their mounts, instruments placed and turned, touch layouts
//! spread and cramped, handovers near and far, probes quiet and noisy) and every localization
//! strategy, the 95th percentile of the placement error `labflow check` predicts and the one the
//! simulator's runs measure agree within 10 %.
//!
//! The two are computed apart: the prediction replays the chain of errors in
//! `labflow_cell::geometry::predict_placement`, while the Monte Carlo runs the plan through the
//! executor against the simulated devices, which draw the same errors (`labflow_cell::twin`) in
//! their own places. What they share is the error model's figures and distributions, which is
//! the point: a source one of them leaves out, or a frame one of them gets wrong, moves its
//! figure away from the other's.

use labflow_check::loader::FileSystem;
use labflow_runtime::dryrun::{monte_carlo, DryRunOptions};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;

struct NoFiles;

impl FileSystem for NoFiles {
    fn read(&self, path: &Path) -> std::io::Result<String> {
        Err(std::io::Error::new(std::io::ErrorKind::NotFound, path.display().to_string()))
    }
}

/// A cell drawn from `seed`: a MiR base carrying a probing arm with a camera (`r1`) and a
/// placing arm (`r2`), each turned on its mount, and one sealer placed and turned in `world`,
/// with a touch layout of a drawn spread and depth, a handover at a drawn offset, and a probe of
/// a drawn noise. Every draw keeps the station within both arms' reach.
fn cell(seed: u64) -> String {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut between = |lo: f64, hi: f64| lo + (hi - lo) * rng.random::<f64>();
    let (yaw1, yaw2) = (between(-60.0, 60.0), between(-60.0, 60.0));
    let (x, y, z, yaw) = (between(560.0, 640.0), between(0.0, 120.0), between(50.0, 100.0), between(-25.0, 25.0));
    // The top face's points span `spread` mm, the front and side are `depth` mm below it.
    let (spread, depth) = (between(25.0, 100.0), between(12.0, 25.0));
    let (hx, hy, hz) = (between(60.0, 110.0), between(100.0, 150.0), between(10.0, 20.0));
    let noise = between(0.05, 0.3);
    let r2 = if seed % 2 == 0 { "gofa_crb15000" } else { "ur5e" };
    format!(
        r#"
use std::arms::{{gofa_crb15000, ur5e}}
use std::bases::mir250
use std::labware::microplate_96
use std::instruments::plate_sealer
lab cell {{
  base simo: mir250 {{ arms: [r1, r2] }}
  arm r1: gofa_crb15000 {{ mount: pose(y: 250 mm, yaw: {yaw1:.1} deg) in world, tool: probe {{ tip: 10 mm, noise: {noise:.3} mm }}, camera: wrist }}
  arm r2: {r2} {{ mount: pose(y: -250 mm, yaw: {yaw2:.1} deg) in world, gripper: fingers {{ open: 130 mm }} }}
  camera wrist {{ }}
  storage rack {{ at: pose(x: 300 mm, y: -450 mm, z: 150 mm) in world, holds: 5 of microplate_96 }}
  station s: plate_sealer {{
    dock: "s", vl_marker: 1
    at: pose(x: {x:.1} mm, y: {y:.1} mm, z: {z:.1} mm, yaw: {yaw:.1} deg) in world
    marker: aruco(id: 1, size: 30 mm, dict: "4x4_50")
    touch in marker {{
      top: (10, 10, 0) mm, ({top_x:.1}, 10, 0) mm, ({mid_x:.1}, {top_y:.1}, 0) mm
      front: (10, -5, -{depth:.1}) mm, ({top_x:.1}, -5, -{depth:.1}) mm
      side: ({side_x:.1}, {side_y:.1}, -{depth:.1}) mm
    }}
    handover: pose(x: -{hx:.1} mm, y: -{hy:.1} mm, z: {hz:.1} mm, roll: 180 deg) in inst
  }}
}}
"#,
        top_x = 10.0 + spread,
        mid_x = 10.0 + spread / 2.0,
        top_y = 10.0 + 0.8 * spread,
        side_x = 25.0 + spread,
        side_y = 0.4 * spread,
    )
}

/// One visit of the station: localize it by `strategy`, place a plate at its handover.
fn visit(strategy: &str) -> String {
    let with = if strategy == "vl" { String::new() } else { " with r1".to_string() };
    format!(
        r#"
protocol p() {{
  repeat 1 {{
    pick plate: microplate_96 from rack with r2
    goto s
    localize s using {strategy}{with} on failure retry 2
    s.receive
    place plate at s.handover with r2
  }} recover {{ log "stopped" }}
}}
"#
    )
}

/// Runs a cell's Monte Carlo: independent runs, one placement each, so that every sample draws
/// its own instrument disturbance and mount errors (they are drawn once a run).
const RUNS: usize = 1500;

#[test]
fn the_predicted_95th_percentile_agrees_with_the_monte_carlos_within_ten_percent() {
    let mut failures = Vec::new();
    for seed in 0..3u64 {
        for strategy in ["vl", "cv", "cv + touch", "vl + touch", "vl + cv + touch"] {
            let source = format!("{}{}", cell(seed), visit(strategy));
            let checked = labflow_check::check("generated.lab", &source, None, &NoFiles);
            let errors: Vec<String> =
                checked.diagnostics.iter().filter(|d| d.is_error()).map(|d| format!("{} {}", d.code, d.message)).collect();
            assert!(errors.is_empty(), "cell {seed}, {strategy}: {errors:#?}");
            let [predicted] = checked.predictions.as_slice() else {
                panic!("cell {seed}, {strategy}: one placement predicted, not {:?}", checked.predictions)
            };
            assert_eq!((predicted.station.as_str(), predicted.strategy.as_str()), ("s", strategy));
            let plan = checked.plan(None, &[]).expect("plans");
            let mut options = DryRunOptions::default();
            options.sim.seed = 1_000 * (seed + 1);
            let mc = monte_carlo(&plan, &options, RUNS, 2, &|_| {});
            let station = &mc.stations["s"];
            let p = &predicted.prediction;
            let (position, angle) = (p.position_95 / station.p95_mm - 1.0, p.angle_95 / station.p95_deg - 1.0);
            eprintln!(
                "cell {seed}, {strategy:>10}: p95 predicted {:.3} mm / {:.3}°, Monte Carlo {:.3} mm / {:.3}° over {} placements ({:+.1} %, {:+.1} %)",
                p.position_95,
                p.angle_95,
                station.p95_mm,
                station.p95_deg,
                station.placements,
                position * 100.0,
                angle * 100.0
            );
            // Enough placements for the Monte Carlo's 95th percentile to be good to about 3 %.
            // A run whose touches miss on all three tries places nothing (the prediction draws
            // such a localization again): with `vl + touch`, docking's error and the instrument's
            // together leave a face beyond the probe's travel in about a tenth of the runs.
            if station.placements < 1_000 {
                failures.push(format!("cell {seed}, {strategy}: only {} placements of {RUNS} runs", station.placements));
            }
            if position.abs() > 0.10 || angle.abs() > 0.10 {
                failures.push(format!(
                    "cell {seed}, {strategy}: predicted {:.3} mm / {:.3}°, Monte Carlo {:.3} mm / {:.3}°",
                    p.position_95, p.angle_95, station.p95_mm, station.p95_deg
                ));
            }
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
}

/// `protocols/cmc.lab`, one cycle, localized every way: each station's predicted 95th
/// percentile against the Monte Carlo's, within 10 %, and the warning where the Monte Carlo
/// misses the tolerance. (The README quotes these figures.)
#[test]
fn the_cmc_stations_are_predicted_as_the_monte_carlo_places_them_by_every_strategy() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../protocols/cmc.lab");
    let source = std::fs::read_to_string(path).expect("readable");
    let written = "localize s using vl + cv + touch with r1";
    assert!(source.contains(written));
    let mut failures = Vec::new();
    for strategy in ["vl", "cv", "cv + touch", "vl + touch", "vl + cv + touch"] {
        let with = if strategy == "vl" { String::new() } else { " with r1".to_string() };
        let localized = source.replacen(written, &format!("localize s using {strategy}{with}"), 1);
        let checked = labflow_check::check("cmc.lab", &localized, None, &NoFiles);
        assert_eq!(checked.errors(), 0, "{strategy}: {:?}", checked.diagnostics);
        let plan = checked.plan(None, &[("cycles".to_string(), "1".to_string())]).expect("plans");
        let mc = monte_carlo(&plan, &DryRunOptions::default(), 1_000, 2, &|_| {});
        let stations: Vec<&str> = checked.predictions.iter().map(|p| p.station.as_str()).collect();
        assert_eq!(stations, ["pipetting", "sealer", "reader"], "{strategy}");
        for predicted in &checked.predictions {
            let station = &mc.stations[&predicted.station];
            let p = &predicted.prediction;
            let position = p.position_95 / station.p95_mm - 1.0;
            let outside = 1.0 - station.tolerance_rate;
            let warned = checked
                .diagnostics
                .iter()
                .any(|d| d.code == "W0308" && d.message.starts_with(&format!("placing at `{}`", predicted.station)));
            eprintln!(
                "{strategy:>10} {:>9}: p95 predicted {:.2} mm / {:.2}°, Monte Carlo {:.2} mm / {:.2}° ({:+.1} %); outside the tolerance: predicted {:.1} %, Monte Carlo {:.1} %; {}",
                predicted.station,
                p.position_95,
                p.angle_95,
                station.p95_mm,
                station.p95_deg,
                position * 100.0,
                p.outside.unwrap_or(0.0) * 100.0,
                outside * 100.0,
                if warned { "W0308" } else { "no warning" }
            );
            if position.abs() > 0.10 {
                failures.push(format!("{strategy} at {}: {:.3} mm against {:.3} mm", predicted.station, p.position_95, station.p95_mm));
            }
            // The warning stands where the Monte Carlo's 95th percentile misses the tolerance
            // (and not where it is clearly within it).
            let tolerance = predicted.tolerance.position.get();
            let mc_misses = station.p95_mm > tolerance * 1.1 || predicted.tolerance.angle.is_some_and(|a| station.p95_deg > a.get() * 1.1);
            let mc_meets = station.p95_mm < tolerance * 0.9 && predicted.tolerance.angle.is_none_or(|a| station.p95_deg < a.get() * 0.9);
            if (mc_misses && !warned) || (mc_meets && warned) {
                failures.push(format!("{strategy} at {}: warned {warned}, Monte Carlo p95 {:.3} mm", predicted.station, station.p95_mm));
            }
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
}
