//! The QR sorting study (MG400, eye-in-hand, 22 parts) against the twin: the position error of a
//! pick, with the homography's calibration error drawn from the example cell's calibration file
//! (its nine pairs' residuals), falls inside the 95 % intervals of the published figure.

use std::process::Command;

#[test]
fn the_qr_picks_err_as_the_study_measured_with_the_calibration_files_residuals() {
    let out = Command::new(env!("CARGO_BIN_EXE_labflow"))
        .args(["dry-run", "protocols/qr_sort.lab", "--format", "json", "--runs", "100"])
        .env("NO_COLOR", "1")
        .output()
        .expect("labflow runs");
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    let picks = &json["picks"];
    let (mean, sd) = (picks["mean_mm"].as_f64().unwrap_or(f64::NAN), picks["sd_mm"].as_f64().unwrap_or(f64::NAN));
    // The study: 0.20 ± 0.12 mm over 22 picks. The 95 % interval of its mean is
    // 0.20 ± 1.96 × 0.12 / √22 = 0.20 ± 0.050; of its standard deviation (21 degrees of
    // freedom, χ² quantiles 10.28 and 35.48) 0.12 × √(21/35.48) to 0.12 × √(21/10.28):
    // 0.092 to 0.172 mm.
    assert!((0.150..=0.250).contains(&mean), "mean Euclidean pick error {mean:.3} mm is outside [0.150, 0.250]");
    assert!((0.092..=0.172).contains(&sd), "its standard deviation {sd:.3} mm is outside [0.092, 0.172]");
    // Without the calibration error the same picks err by the arm's repeatability and the QR
    // corners' noise alone: a planar normal error of √(0.05² + (0.25/4.8)²) = 0.072 mm per axis,
    // a Euclidean mean of 0.072 × √(π/2) = 0.090 mm, which the study's interval excludes: the
    // calibration's part is what brings the twin to the study.
    assert!(mean > 0.12, "the calibration error did not reach the picks: {mean:.3} mm");
}
