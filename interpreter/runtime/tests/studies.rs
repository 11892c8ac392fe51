//! The twin against the published studies: at each study's conditions, the dry-run's figures fall
//! inside the 95 % intervals of the published ones. The README's table "the twin against the
//! studies" quotes these tests; each interval is derived in the comment of the test that uses it.

use labflow_check::loader::DiskFileSystem;
use labflow_check::plan::Plan;
use labflow_runtime::dryrun::{monte_carlo, DryRunOptions, MonteCarlo, PickStats};
use std::path::Path;

fn plan_with(path: &str, params: &[(&str, &str)]) -> Plan {
    let checked = labflow_check::check_file(Path::new(path), &DiskFileSystem).expect("readable");
    let params: Vec<(String, String)> = params.iter().map(|(n, v)| (n.to_string(), v.to_string())).collect();
    checked.plan(None, &params).expect("plans")
}

fn many(plan: &Plan, runs: usize) -> MonteCarlo {
    monte_carlo(plan, &DryRunOptions::default(), runs, 2, &|_| {})
}

fn inside(what: &str, value: f64, (low, high): (f64, f64)) {
    assert!((low..=high).contains(&value), "{what}: the twin's {value:.3} is outside the study's 95 % interval [{low:.3}, {high:.3}]");
}

/// The study's scanner conditions: 24 targets, each pressed 10 times (240 trials), the pose from
/// the nearest of four 70 mm ArUco markers averaged over 30 frames with IQR rejection.
fn scanner_study(source: &str) -> PickStats {
    let plan = plan_with(source, &[("targets", "240")]);
    // 20 replicas of the study, so that the twin's own sampling error (its four markers are
    // placed afresh in each) is small against the study's interval.
    let mc = many(&plan, 20);
    assert_eq!(mc.successful_runs, 20, "{mc:#?}");
    mc.picks.expect("the runs picked")
}

#[test]
fn the_scanner_reproduces_the_published_errors_and_repeatability() {
    let stats = scanner_study("../../protocols/scanner_pick.lab");
    assert_eq!(stats.picks, 20 * 240);
    // The study: mean error per axis 3.07 mm (x) and 3.22 mm (y), Euclidean 4.88 mm, repeatability
    // σ 1.78 mm (x) and 1.74 mm (y), from 240 trials over 24 targets.
    //
    // Its intervals. The 24 targets are the independent units (the presses at one target share
    // its marker's placement error), so a mean over the study has 24 degrees of freedom of
    // spread. For a zero-mean normal error the absolute error has the standard deviation
    // mean·√(π/2 − 1) (0.756 × the mean) and a planar Euclidean error mean·√(4/π − 1) (0.523 ×
    // the mean), so the 95 % half-widths are 1.96 × that / √24:
    //   x: 3.07 ± 1.96 × 2.32 / 4.90 = 3.07 ± 0.93;  y: 3.22 ± 0.97;  Euclidean: 4.88 ± 1.02.
    // A standard deviation pooled over 24 targets × 9 degrees of freedom (216) has the relative
    // 95 % half-width 1.96 / √(2 × 216) = 0.094: x 1.78 ± 0.17, y 1.74 ± 0.16.
    inside("mean |error| along x, mm", stats.mean_abs_x_mm, (2.14, 4.00));
    inside("mean |error| along y, mm", stats.mean_abs_y_mm, (2.25, 4.19));
    inside("mean Euclidean error, mm", stats.mean_mm, (3.86, 5.90));
    inside("repeatability along x, mm", stats.repeatability_x_mm.expect("targets pressed again"), (1.61, 1.95));
    inside("repeatability along y, mm", stats.repeatability_y_mm.expect("targets pressed again"), (1.58, 1.90));
}

#[test]
fn fusing_every_marker_in_view_averages_out_their_placement_errors() {
    // The same presses with `fuse: "all"`: each frame gives a pose from each of the four markers
    // and they are averaged. The markers' placement errors (σ 3.53 mm per axis,
    // `LANDMARK_SIGMA_MM`) average to σ 3.53 / √4 = 1.77 mm; the press (σ 1.73 mm) stays. Per
    // axis √(1.77² + 1.73²) = 2.47 mm, so the mean Euclidean error is 2.47 × √(π/2) = 3.10 mm,
    // against 4.9 mm from the nearest marker alone.
    let source = std::fs::read_to_string("../../protocols/scanner_pick.lab").expect("the example");
    let fused = source.replace("button: 0, tip:", "button: 0, fuse: \"all\", tip:");
    assert_ne!(fused, source, "the scanner's declaration is as this test expects");
    let path = std::env::temp_dir().join(format!("labflow-fuse-{}.lab", std::process::id()));
    std::fs::write(&path, fused).expect("writable");
    let stats = scanner_study(path.to_str().expect("utf-8"));
    let _ = std::fs::remove_file(&path);
    assert!((stats.mean_mm - 3.10).abs() < 0.31, "fused Euclidean error {:.2} mm, expected 3.10 ± 10 %", stats.mean_mm);
    // What fusing cannot remove: the press itself, σ 1.73 mm, and the frames' noise.
    let repeatability = stats.repeatability_x_mm.expect("pressed again");
    assert!((1.6..2.0).contains(&repeatability), "{repeatability}");
}
