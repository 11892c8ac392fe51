//! The error model of the cell's digital twin: how far a real cell stands from its drawing, as
//! the figures the simulator draws its noise from (`labflow_drivers::sim::SimConfig` takes its
//! defaults here) and the checker predicts placements with (W0308, through
//! [`crate::geometry::predict_placement`]). One set of figures and one way of drawing each, so
//! that a dry-run's Monte Carlo and `labflow check`'s prediction cannot drift apart.
//!
//! Every figure is a default; a lab's own declarations take precedence where it makes them (an
//! arm model's `repeatability`, a probe's `noise`), and a dry-run's flags override the simulator's
//! copy (`--disturbance`, `--touch-noise`). Where each default comes from:
//!
//! | figure | default | source |
//! | --- | --- | --- |
//! | instrument off its nominal pose | ±10 mm in x and y, ±5° about z, uniform | labflow's assumption of how far an instrument is put down from where it was drawn; the published strategy comparison rotated instruments by up to ±90° (`--disturbance`) |
//! | base at a waypoint | ±50 mm, ±2°, uniform | DESIGN.md: SLAM navigation of a MiR-class base, "about ±50 mm at a waypoint" |
//! | base after docking on a VL marker | ±10 mm, ±0.5°, uniform | DESIGN.md: "about ±10 mm after docking on a 3D VL marker" |
//! | a marker's pose from the wrist camera | σ 2 mm per axis, σ 0.5° about each axis, normal | DESIGN.md: the marker gives "a rough pose, about ±4 mm", read as the 95 % bound of a pose estimate's error (2σ), which is not bounded; the angle's ±1° is labflow's estimate for a 30 mm marker seen from 300 mm, taken the same way |
//! | a touch contact | σ 0.1 mm per axis, normal | labflow's default for a probe that declares no `noise:`, a touch under impedance control read where the probe's velocity reaches zero |
//! | where an arm ends a move | σ = the arm's declared repeatability, else σ 0.05 mm, per axis, normal | the arm model's data sheet (`stdlib/arms.lab`), taken as σ; ISO 9283's bench figure is about 3.6 σ ([`RP_PER_SIGMA`]), so this allows an arm in a cell (payload, speed, warm-up) several times its bench scatter, the assumption the QR study's reproduction rests on (`tests/qr_study.rs`); the fallback is the stdlib arms' largest (0.05 mm) for an arm whose data sheet is not given |
//! | each arm's true mount | ±0.5 mm per axis, uniform | labflow's assumption of what calibrating an arm's base against the shared frame leaves; two arms working together see the difference of theirs |

use crate::model;
use crate::pose::rotation_from_rpy;
use crate::units::{Degrees, Millimetres};
use nalgebra::{Isometry3, Translation3, Vector3};
use rand::RngExt;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

/// ISO 9283's pose repeatability RP over the standard deviation per axis of an arm's end
/// position, for scatter that is normal with the same σ along each axis.
///
/// ISO 9283 measures RP as l̄ + 3·S_l: the mean l̄ of the distances l of the attained positions
/// from their barycentre, plus three standard deviations S_l of those distances (over 30 cycles).
/// For normal scatter of σ per axis, l follows a Maxwell distribution, with mean 2σ·√(2/π) and
/// standard deviation σ·√(3 − 8/π), so RP = (2·√(2/π) + 3·√(3 − 8/π))·σ = 3.616·σ. RP is therefore
/// "a 3σ-ish radius": on the bench, a GoFa's 0.05 mm is σ 0.0138 mm.
///
/// The twin does not divide by it: it takes an arm's declared repeatability as σ per axis
/// ([`ErrorModel::arm_sigma`]), a figure for the arm at work in a cell rather than on ISO 9283's
/// bench, and the QR study's pick scatter is not reached with less (with σ = RP / 3.616 the
/// twin's picks scatter by 0.088 mm over 200 runs, under the study's 95 % interval of 0.092 to
/// 0.172 mm).
pub const RP_PER_SIGMA: f64 = 3.616_087_956_4;

/// σ per axis of an arm that declares no repeatability: the largest of the standard library's
/// arms (0.05 mm, the GoFa's and the UR10e's).
pub const DEFAULT_ARM_SIGMA: Millimetres = Millimetres::new(0.05);

/// σ per axis of a touch contact, for a probe that declares no `noise:`.
pub const DEFAULT_CONTACT_SIGMA: Millimetres = Millimetres::new(0.1);

/// How the real cell differs from its drawing: the simulator's noise and disturbances, and what
/// the checker predicts placements from. Half-widths (±) are of uniform draws, σ of normal ones;
/// millimetres and degrees.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ErrorModel {
    /// How far each instrument stands from its nominal pose: ±mm along x and y, ±deg about z.
    pub disturbance_mm: f64,
    pub disturbance_deg: f64,
    /// The base's error on arrival at a waypoint (SLAM navigation): ±mm in x and y, ±deg in heading.
    pub waypoint_mm: f64,
    pub waypoint_deg: f64,
    /// The base's error after docking on a VL marker.
    pub docking_mm: f64,
    pub docking_deg: f64,
    /// The error of a marker's pose from the camera: σ mm along each of the marker's axes, σ deg
    /// about each (normal).
    pub marker_mm: f64,
    pub marker_deg: f64,
    /// σ of a touch contact, mm; `None` uses each probe's declared `noise` (which is
    /// [`DEFAULT_CONTACT_SIGMA`] unless the lab gives one).
    pub touch_sigma_mm: Option<f64>,
    /// σ of where an arm ends a move, mm, for every arm; `None` uses each arm's declared
    /// repeatability ([`ErrorModel::arm_sigma`]).
    pub arm_sigma_mm: Option<f64>,
    /// How far each arm's true mount is from its declared one: ±mm along each of its base's axes.
    pub mount_mm: f64,
}

impl ErrorModel {
    /// The defaults (see the module's table).
    pub const DEFAULT: ErrorModel = ErrorModel {
        disturbance_mm: 10.0,
        disturbance_deg: 5.0,
        waypoint_mm: 50.0,
        waypoint_deg: 2.0,
        docking_mm: 10.0,
        docking_deg: 0.5,
        marker_mm: 2.0,
        marker_deg: 0.5,
        touch_sigma_mm: None,
        arm_sigma_mm: None,
        mount_mm: 0.5,
    };

    /// The drawing, exactly: every figure zero.
    pub const EXACT: ErrorModel = ErrorModel {
        disturbance_mm: 0.0,
        disturbance_deg: 0.0,
        waypoint_mm: 0.0,
        waypoint_deg: 0.0,
        docking_mm: 0.0,
        docking_deg: 0.0,
        marker_mm: 0.0,
        marker_deg: 0.0,
        touch_sigma_mm: Some(0.0),
        arm_sigma_mm: Some(0.0),
        mount_mm: 0.0,
    };

    /// σ per axis of where this arm ends a move, mm: the model's figure for every arm if it has
    /// one, else the arm's declared repeatability (see [`RP_PER_SIGMA`] for why not less), else
    /// [`DEFAULT_ARM_SIGMA`].
    pub fn arm_sigma(&self, arm: &model::Arm) -> f64 {
        self.arm_sigma_mm.unwrap_or_else(|| arm.repeatability.unwrap_or(DEFAULT_ARM_SIGMA).get())
    }

    /// σ per axis of a contact of a probe that declares `noise`, mm.
    pub fn contact_sigma(&self, noise: Millimetres) -> f64 {
        self.touch_sigma_mm.unwrap_or(noise.get())
    }
}

impl Default for ErrorModel {
    fn default() -> ErrorModel {
        ErrorModel::DEFAULT
    }
}

// --- the draws --------------------------------------------------------------------------------
//
// The simulator and the prediction draw every error through these, so both have the same
// distributions. A zero half-width or σ draws nothing from the generator.

/// Uniform in ±`half_width`; zero without a draw when the half-width is not positive.
pub fn uniform<R: RngExt + ?Sized>(rng: &mut R, half_width: f64) -> f64 {
    if half_width > 0.0 {
        rng.random_range(-half_width..=half_width)
    } else {
        0.0
    }
}

/// Normal with standard deviation `sigma`; zero without a draw when σ is not positive (or not a
/// number a normal distribution takes).
pub fn normal<R: RngExt + ?Sized>(rng: &mut R, sigma: f64) -> f64 {
    match Normal::new(0.0, sigma) {
        Ok(n) if sigma > 0.0 => n.sample(rng),
        _ => 0.0,
    }
}

/// Three independent normal deviates of σ, x first.
pub fn normal_vector<R: RngExt + ?Sized>(rng: &mut R, sigma: f64) -> Vector3<f64> {
    let x = normal(rng, sigma);
    let y = normal(rng, sigma);
    let z = normal(rng, sigma);
    Vector3::new(x, y, z)
}

/// A planar displacement: ±mm in x and y, ±deg about z, drawn in that order (an instrument's
/// disturbance, the base's error at a waypoint or a dock).
pub fn planar<R: RngExt + ?Sized>(rng: &mut R, mm: f64, deg: f64) -> Isometry3<f64> {
    let x = uniform(rng, mm);
    let y = uniform(rng, mm);
    let yaw = uniform(rng, deg);
    planar_at(x, y, yaw)
}

/// The planar displacement of [`planar`] with its draws given: mm in x and y, deg about z.
pub fn planar_at(x: f64, y: f64, yaw: f64) -> Isometry3<f64> {
    let zero = Degrees::new(0.0);
    Isometry3::from_parts(Translation3::new(x, y, 0.0), rotation_from_rpy(zero, zero, Degrees::new(yaw)))
}

/// A small rigid motion: normal with σ `mm` along each axis, then σ `deg` of roll, pitch and
/// yaw, drawn in that order (a marker pose's error, applied in the marker's frame).
pub fn jitter<R: RngExt + ?Sized>(rng: &mut R, mm: f64, deg: f64) -> Isometry3<f64> {
    let x = normal(rng, mm);
    let y = normal(rng, mm);
    let z = normal(rng, mm);
    let roll = normal(rng, deg);
    let pitch = normal(rng, deg);
    let yaw = normal(rng, deg);
    jitter_at([x, y, z, roll, pitch, yaw])
}

/// The small rigid motion of [`jitter`] with its draws given: mm along x, y and z, then deg of
/// roll, pitch and yaw.
pub fn jitter_at([x, y, z, roll, pitch, yaw]: [f64; 6]) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::new(x, y, z), rotation_from_rpy(Degrees::new(roll), Degrees::new(pitch), Degrees::new(yaw)))
}

/// An arm's true mount relative to its declared one: ±mm along each of its base's axes, no turn.
pub fn mount_error<R: RngExt + ?Sized>(rng: &mut R, mm: f64) -> Isometry3<f64> {
    let x = uniform(rng, mm);
    let y = uniform(rng, mm);
    let z = uniform(rng, mm);
    Isometry3::translation(x, y, z)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn the_repeatability_ratio_is_the_maxwell_mean_plus_three_deviations() {
        let pi = std::f64::consts::PI;
        let ratio = 2.0 * (2.0 / pi).sqrt() + 3.0 * (3.0 - 8.0 / pi).sqrt();
        assert!((ratio - RP_PER_SIGMA).abs() < 1e-9, "{ratio}");
        // A GoFa's RP of 0.05 mm is σ 0.0138 mm per axis on the bench.
        assert!((0.05 / RP_PER_SIGMA - 0.013_827).abs() < 1e-6);
    }

    #[test]
    fn the_repeatability_ratio_matches_iso_9283_on_simulated_cycles() {
        // RP measured as ISO 9283 does, over many cycles of normal scatter with σ 1 per axis:
        // the mean distance from the barycentre plus three standard deviations of it.
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let points: Vec<Vector3<f64>> = (0..200_000).map(|_| normal_vector(&mut rng, 1.0)).collect();
        let centre = points.iter().sum::<Vector3<f64>>() / points.len() as f64;
        let l: Vec<f64> = points.iter().map(|p| (p - centre).norm()).collect();
        let mean = l.iter().sum::<f64>() / l.len() as f64;
        let sd = (l.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / (l.len() - 1) as f64).sqrt();
        assert!((mean + 3.0 * sd - RP_PER_SIGMA).abs() < 0.01, "{}", mean + 3.0 * sd);
    }

    #[test]
    fn an_arm_takes_its_declared_repeatability_unless_the_model_says_otherwise() {
        let mut arm = model::Arm {
            name: "a".into(),
            model: None,
            vendor: None,
            dof: None,
            reach: Millimetres::new(900.0),
            min_reach: Millimetres::new(0.0),
            max_speed: crate::limits::DEFAULT_MAX_SPEED,
            max_force: crate::limits::DEFAULT_MAX_FORCE,
            payload: None,
            repeatability: None,
            kinematics: None,
            max_joint_speed: None,
            joint_ramp: None,
            mount: None,
            tool: None,
            gripper: None,
            camera: None,
            home: None,
            connection: Default::default(),
        };
        assert_eq!(ErrorModel::DEFAULT.arm_sigma(&arm), DEFAULT_ARM_SIGMA.get());
        arm.repeatability = Some(Millimetres::new(0.03));
        assert_eq!(ErrorModel::DEFAULT.arm_sigma(&arm), 0.03);
        assert_eq!(ErrorModel { arm_sigma_mm: Some(0.2), ..ErrorModel::DEFAULT }.arm_sigma(&arm), 0.2);
        assert_eq!(ErrorModel::EXACT.arm_sigma(&arm), 0.0);
        assert_eq!(ErrorModel::DEFAULT.contact_sigma(Millimetres::new(0.3)), 0.3);
        assert_eq!(ErrorModel::EXACT.contact_sigma(Millimetres::new(0.3)), 0.0);
    }

    #[test]
    fn zero_figures_draw_nothing() {
        let mut a = ChaCha8Rng::seed_from_u64(9);
        let mut b = a.clone();
        assert_eq!(planar(&mut a, 0.0, 0.0), Isometry3::identity());
        assert_eq!(jitter(&mut a, 0.0, 0.0), Isometry3::identity());
        assert_eq!(normal_vector(&mut a, 0.0), Vector3::zeros());
        assert_eq!(uniform(&mut a, 3.0), uniform(&mut b, 3.0));
    }
}
