//! The predicted placement error of a localization followed by a place, for the checker to warn
//! about placements that cannot meet a station's tolerance (W0308).
//!
//! The error of a placement has several sources, and they add: the localization's own (the touch
//! contacts through the fit, the marker pose from the camera, the base's docking and the
//! instrument's offset from its drawing), the mounts of the arm that localizes and of the arm
//! that places (each is off its declared mount, and the placement sees the difference), and where
//! the placing arm ends its move. The seeded Monte Carlo below replays the chain the simulator
//! runs, drawing every error from the same [`ErrorModel`] with the same draws
//! ([`crate::twin`]), touching the instrument with the same [`TouchLayout::contact`] and fitting
//! with the executor's least-squares fit, and measures what the simulator reports of a placement:
//! the distance between the released tool pose and the true handover in the handover frame's
//! x–y plane (height excluded), and the rotation angle between them.

use nalgebra::{Isometry3, Matrix5, Point3, SymmetricEigen, Translation3, UnitQuaternion, Vector2, Vector3, Vector5};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use super::filter::quantile_select;
use super::touch::{fine_pose_least_squares, ideal_touches, TouchLayout, Touches};
use super::GeometryError;
use crate::model::Tolerance;
use crate::twin::{self, ErrorModel};

/// How many samples the checker's prediction draws: enough that the 95th percentile is stable to
/// about 1 % (one standard deviation over seeds; `drivers/cell/tests/geometry.rs` measures it),
/// and few enough that a station costs a few milliseconds.
pub const SAMPLES: usize = 4000;

/// The rough localization before any touches.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Rough {
    /// Docking the base on the station's VL marker: the station is taken to be at its nominal
    /// pose, and the base is where docking leaves it.
    Vl,
    /// The station's marker seen by the localizing arm's camera.
    Cv,
    /// Docking first, then the marker seen by the camera: the base is where docking leaves it,
    /// and the marker measures the station from there (`vl + cv`).
    VlCv,
}

/// An arm's part in a placement.
#[derive(Clone, Debug, PartialEq)]
pub struct ArmErrors {
    /// The rotation of its base in `world`: its mount error and where it ends a move are drawn
    /// along its base's axes.
    pub world_from_base: UnitQuaternion<f64>,
    /// σ per axis of where it ends a move, mm ([`ErrorModel::arm_sigma`]).
    pub sigma: f64,
    /// It keeps its tool level (a 4-axis arm): a target tilted a little is levelled, as the
    /// executor does.
    pub level_tool: bool,
}

/// Touching the instrument after the rough pose.
#[derive(Clone, Debug, PartialEq)]
pub struct Probing {
    pub layout: TouchLayout,
    /// The probe's tip radius, mm.
    pub tip_radius: f64,
    /// σ per axis of a contact, mm ([`ErrorModel::contact_sigma`]).
    pub contact_sigma: f64,
    /// How far outside each face a touch starts, mm; it may travel three times that.
    pub approach: f64,
}

/// A station localized one way and placed at by one arm.
#[derive(Clone, Debug, PartialEq)]
pub struct Placing {
    pub rough: Rough,
    pub touch: Option<Probing>,
    /// The arm whose camera or probe localizes (none for `vl` alone).
    pub localizer: Option<ArmErrors>,
    pub placer: ArmErrors,
    /// The localizing arm is the placing arm: one mount error, which the placement does not see.
    pub same_arm: bool,
    /// The station's nominal instrument frame in `world`.
    pub world_from_inst: Isometry3<f64>,
    pub inst_from_marker: Isometry3<f64>,
    /// The handover the placement is judged at, and the pose the arm is sent to (usually the
    /// handover itself), in the instrument frame.
    pub inst_from_handover: Isometry3<f64>,
    pub inst_from_target: Isometry3<f64>,
}

/// A source of placement error, for saying which dominate.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Source {
    /// The probe's contact noise, through the fit.
    Contact,
    /// The localizing arm's repeatability where it reads each touch, through the fit.
    ProbingArm,
    /// The marker pose from the camera.
    Marker,
    /// Where docking on the VL marker leaves the base.
    Docking,
    /// The instrument's offset from its nominal pose.
    Disturbance,
    /// The difference of the localizing and the placing arms' mount errors (the placing arm's
    /// alone when no arm localizes).
    Mounts,
    /// Where the placing arm ends its move.
    PlacingArm,
    /// The place pose's own offset from the handover.
    Target,
}

/// The predicted 95th-percentile placement error, and where it comes from.
#[derive(Clone, Debug, PartialEq)]
pub struct Prediction {
    /// Position error in the handover frame's x–y plane, mm.
    pub position_95: f64,
    /// Angle error, degrees.
    pub angle_95: f64,
    /// The share of samples outside the tolerance given, if one was.
    pub outside: Option<f64>,
    /// How many samples the figures rest on.
    pub samples: usize,
    /// Draws in which a touch met no face (a localization that fails and would be tried again),
    /// drawn again.
    pub misses: usize,
    /// Each source's share of the position error's second moment, largest first, those with none
    /// left out.
    pub position_sources: Vec<(Source, f64)>,
    /// The same for the angle error.
    pub angle_sources: Vec<(Source, f64)>,
    /// How the figures were computed.
    pub method: Method,
}

/// How a prediction's figures were computed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Method {
    /// The chain linearized about the drawing (each draw moved by one unit both ways: a pair of
    /// evaluations of the whole chain, touches and fit included, per draw), the linear model
    /// sampled `samples` times, and `checked` full draws of the chain found within
    /// [`LINEAR_AGREEMENT`] of it.
    Linear { checked: usize },
    /// `samples` full draws of the chain: the linear model strayed from it, or a touch of the
    /// nominal, perturbed or checked chain met no face.
    MonteCarlo,
}

/// How many full draws of the chain the linear model must agree with before its figures are used.
pub const LINEAR_CHECKS: usize = 64;

/// How far the RMS of the checked draws' errors may be from the linear model's for the same
/// draws, as a share of the larger (position and angle apart), before the prediction falls back
/// to full draws of the chain.
pub const LINEAR_AGREEMENT: f64 = 0.03;

/// How far one checked draw's error may be from the linear model's, as a share of the model's
/// RMS error.
pub const LINEAR_STRAY: f64 = 0.3;

/// Predicts a placement's 95th-percentile error from `samples` seeded draws (ChaCha8Rng from
/// `seed`) of every error the simulator draws for it:
///
/// - the instrument's disturbance, and with `vl` the base's docking error (the waypoint error
///   cancels for `cv` and touches: the arms, the camera and the probe ride on the base with the
///   `world` frame);
/// - each arm's mount error, the same one when one arm localizes and places;
/// - with `cv`, the marker pose's error (in the marker frame); the arm's own error at the
///   camera's view does not count, since the executor reads where the arm is before it uses the
///   camera's pose;
/// - with touches, each contact where the probe line meets the true instrument from where the
///   truly mounted arm starts it, with the contact noise and the localizing arm's repeatability
///   added, read back through the declared mount, and fitted by least squares;
/// - the placing arm's repeatability at the place, along its base's axes.
///
/// The errors are small beside the cell, so the placement error is nearly linear in them: the
/// chain is evaluated at the drawing and with each draw moved one unit (σ, or the half-width of a
/// uniform draw) either way, and the linear model these evaluations give is sampled with the same
/// distributions: a few dozen least-squares fits instead of one per sample. Before its figures
/// are used, [`LINEAR_CHECKS`] full draws of the chain are held to it; when one strays (a target
/// near the tilt a 4-axis arm levels, a touch near a face's edge) or a touch meets no face, every
/// sample is a full draw instead ([`Method::MonteCarlo`]), as [`predict_placement_monte_carlo`].
/// Each source's share of the error comes from the linear model (exact second moments, not
/// sampled ones).
pub fn predict_placement(
    placing: &Placing,
    errors: &ErrorModel,
    tolerance: Option<&Tolerance>,
    samples: usize,
    seed: u64,
) -> Result<Prediction, GeometryError> {
    let chain = Chain::new(placing, errors, samples)?;
    let linear = chain.linearize();
    if let Some(model) = &linear {
        if let Some(prediction) = chain.sample_linear(model, tolerance, samples, seed) {
            return Ok(prediction);
        }
    }
    chain.monte_carlo(linear.as_ref(), tolerance, samples, seed)
}

/// [`predict_placement`] with every sample a full draw of the chain: the reference the linear
/// model is held to (`drivers/cell/tests/geometry.rs`), and what it falls back to.
///
/// A sample whose noisy touches cannot be fitted counts as an infinite error. A draw where a touch
/// meets no face is drawn again (the run's localization fails and is retried, or stops, and
/// places nothing); when that happens more often than not, the prediction is refused.
pub fn predict_placement_monte_carlo(
    placing: &Placing,
    errors: &ErrorModel,
    tolerance: Option<&Tolerance>,
    samples: usize,
    seed: u64,
) -> Result<Prediction, GeometryError> {
    let chain = Chain::new(placing, errors, samples)?;
    chain.monte_carlo(chain.linearize().as_ref(), tolerance, samples, seed)
}

/// One of a sample's draws.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Part {
    /// The instrument's disturbance: x, y (mm), yaw (deg).
    Disturbance(usize),
    /// Where docking leaves the base: x, y, yaw.
    Docking(usize),
    /// The localizing and the placing arms' mount errors along their bases' axes, mm.
    MountL(usize),
    MountG(usize),
    /// The marker pose's error: x, y, z (mm), roll, pitch, yaw (deg).
    Marker(usize),
    /// Touch `n`'s read-out error along axis `k`: the contact noise and the localizing arm's
    /// repeatability, which add as normal deviates.
    Contact(usize, usize),
    /// Where the placing arm ends its move, along its base's axes.
    RepeatG(usize),
}

/// A draw's part, its scale (the half-width of a uniform draw, σ of a normal one) and its law.
#[derive(Clone, Copy, Debug)]
struct Draw {
    part: Part,
    scale: f64,
    uniform: bool,
}

impl Draw {
    /// The variance of the draw in its own unit (a fraction of its scale).
    fn variance(&self) -> f64 {
        if self.uniform {
            1.0 / 3.0
        } else {
            1.0
        }
    }
}

/// The errors of one sample, in mm and degrees.
#[derive(Clone, Debug, Default)]
struct Noise {
    disturbance: [f64; 3],
    docking: [f64; 3],
    mount_l: Vector3<f64>,
    mount_g: Vector3<f64>,
    marker: [f64; 6],
    contacts: Vec<Vector3<f64>>,
    repeat_g: Vector3<f64>,
}

/// What one sample gives: the position error in the true handover's x–y plane (mm) and the
/// rotation from the true handover to the tool (its scaled axis, radians), or why it gives none.
enum Outcome {
    Placed {
        position: Vector2<f64>,
        rotation: Vector3<f64>,
    },
    /// The noisy touches cannot be fitted: an infinite error.
    Unfit,
    /// A touch met no face: the localization fails and places nothing.
    Miss,
}

/// The chain linearized: its outcome at the drawing (position, then rotation) and each draw's
/// column of the Jacobian, in the draw's own unit.
struct LinearModel {
    at_zero: Vector5<f64>,
    columns: Vec<Vector5<f64>>,
}

/// The chain of one placement: what every sample evaluates.
struct Chain<'a> {
    placing: &'a Placing,
    localizer: Option<&'a ArmErrors>,
    draws: Vec<Draw>,
    touches: usize,
    /// σ of the localizing arm's repeatability and of the probe's contact noise: the shares of a
    /// touch's read-out error.
    arm_sigma: f64,
    contact_sigma: f64,
}

impl<'a> Chain<'a> {
    fn new(placing: &'a Placing, errors: &ErrorModel, samples: usize) -> Result<Chain<'a>, GeometryError> {
        validate(placing, errors, samples)?;
        let needs_arm = placing.rough != Rough::Vl || placing.touch.is_some();
        // `vl` alone measures nothing through an arm, whichever the statement names.
        let localizer = match (&placing.localizer, needs_arm) {
            (Some(arm), true) => Some(arm),
            (None, true) => {
                return Err(GeometryError::InvalidArgument("localizing with a camera or a probe needs the arm that does".into()))
            }
            (_, false) => None,
        };
        if let Some(probing) = &placing.touch {
            // Fitting noise-free touches first reports a degenerate layout (or a bad tip radius)
            // as an error rather than as a sea of failed samples.
            let truth = placing.world_from_inst * placing.inst_from_marker;
            fine_pose_least_squares(
                &probing.layout,
                &ideal_touches(&probing.layout, &truth, probing.tip_radius),
                probing.tip_radius,
                &truth,
            )?;
        }
        let mut draws = Vec::new();
        let mut add = |part: &dyn Fn(usize) -> Part, scales: &[f64], uniform: bool| {
            for (k, &scale) in scales.iter().enumerate() {
                // An error of no size is no draw, as the simulator's `twin` draws none.
                if scale > 0.0 {
                    draws.push(Draw { part: part(k), scale, uniform });
                }
            }
        };
        add(&Part::Disturbance, &[errors.disturbance_mm, errors.disturbance_mm, errors.disturbance_deg], true);
        if matches!(placing.rough, Rough::Vl | Rough::VlCv) {
            add(&Part::Docking, &[errors.docking_mm, errors.docking_mm, errors.docking_deg], true);
        }
        if localizer.is_some() {
            add(&Part::MountL, &[errors.mount_mm; 3], true);
        }
        if !(placing.same_arm && localizer.is_some()) {
            add(&Part::MountG, &[errors.mount_mm; 3], true);
        }
        if matches!(placing.rough, Rough::Cv | Rough::VlCv) {
            let (mm, deg) = (errors.marker_mm, errors.marker_deg);
            add(&Part::Marker, &[mm, mm, mm, deg, deg, deg], false);
        }
        let arm_sigma = localizer.map(|l| l.sigma).unwrap_or(0.0);
        let (mut touches, mut contact_sigma) = (0, 0.0);
        if let Some(probing) = &placing.touch {
            touches = probing.layout.faces().iter().map(Vec::len).sum();
            contact_sigma = probing.contact_sigma;
            let read = (contact_sigma.powi(2) + arm_sigma.powi(2)).sqrt();
            for n in 0..touches {
                add(&|k| Part::Contact(n, k), &[read; 3], false);
            }
        }
        add(&Part::RepeatG, &[placing.placer.sigma; 3], false);
        Ok(Chain { placing, localizer, draws, touches, arm_sigma, contact_sigma })
    }

    /// The errors of a sample whose draws, each in its own unit, are `x`.
    fn noise(&self, x: &[f64]) -> Noise {
        let mut noise = Noise { contacts: vec![Vector3::zeros(); self.touches], ..Noise::default() };
        for (draw, &x) in self.draws.iter().zip(x) {
            let value = draw.scale * x;
            match draw.part {
                Part::Disturbance(k) => noise.disturbance[k] = value,
                Part::Docking(k) => noise.docking[k] = value,
                Part::MountL(k) => noise.mount_l[k] = value,
                Part::MountG(k) => noise.mount_g[k] = value,
                Part::Marker(k) => noise.marker[k] = value,
                Part::Contact(n, k) => {
                    if let Some(contact) = noise.contacts.get_mut(n) {
                        contact[k] = value;
                    }
                }
                Part::RepeatG(k) => noise.repeat_g[k] = value,
            }
        }
        noise
    }

    /// One sample's draws, each in its own unit.
    fn draw(&self, rng: &mut ChaCha8Rng) -> Vec<f64> {
        self.draws.iter().map(|d| if d.uniform { rng.random_range(-1.0..=1.0) } else { StandardNormal.sample(rng) }).collect()
    }

    /// The chain the simulator runs, for one sample's errors.
    fn evaluate(&self, noise: &Noise) -> Outcome {
        let placing = self.placing;
        let a = placing.world_from_inst;
        let im = placing.inst_from_marker;
        let (h, t) = (placing.inst_from_handover, placing.inst_from_target);
        let r_l = self.localizer.map(|l| l.world_from_base).unwrap_or_else(UnitQuaternion::identity);
        let r_g = placing.placer.world_from_base;
        // The truth of this sample.
        let [dx, dy, dyaw] = noise.disturbance;
        let disturbance = twin::planar_at(dx, dy, dyaw);
        let docking = match placing.rough {
            Rough::Vl | Rough::VlCv => twin::planar_at(noise.docking[0], noise.docking[1], noise.docking[2]),
            Rough::Cv => Isometry3::identity(),
        };
        let world_from_inst = docking.inverse() * a * disturbance;
        // Where each arm's base truly is, as a displacement in `world`.
        let mount_l = if self.localizer.is_some() { r_l * noise.mount_l } else { Vector3::zeros() };
        let mount_g = if placing.same_arm && self.localizer.is_some() { mount_l } else { r_g * noise.mount_g };
        // What the executor believes: a pose it measures through the localizing arm is off by
        // that arm's mount error, since it reads it through the declared mount.
        let believed = Translation3::from(-mount_l);
        let rough_marker = match placing.rough {
            Rough::Vl => a * im,
            Rough::Cv | Rough::VlCv => believed * world_from_inst * im * twin::jitter_at(noise.marker),
        };
        let estimate = match &placing.touch {
            None => rough_marker * im.inverse(),
            Some(probing) => {
                let Some(touches) = touch(probing, &rough_marker, &(world_from_inst * im), &mount_l, &noise.contacts) else {
                    return Outcome::Miss;
                };
                match fine_pose_least_squares(&probing.layout, &touches, probing.tip_radius, &rough_marker) {
                    Ok(fit) => fit.world_from_inst,
                    Err(_) => return Outcome::Unfit,
                }
            }
        };
        // The place: the arm is sent to the target as the executor computes it, levelled if it
        // keeps its tool level, and ends its move off it by its repeatability and its mount error.
        let mut target = estimate * t;
        if placing.placer.level_tool {
            let in_base = Isometry3::from_parts(Translation3::identity(), r_g.inverse() * target.rotation);
            if crate::limits::tilt(&in_base) <= crate::limits::LEVELLED_TILT {
                target.rotation = r_g * crate::limits::level(&in_base).rotation;
            }
        }
        let repeat_g = r_g * noise.repeat_g;
        let tool = Isometry3::from_parts(Translation3::from(target.translation.vector + mount_g + repeat_g), target.rotation);
        let truth = world_from_inst * h;
        // What the simulator reports: the offset in the true handover's x–y plane, and the angle.
        let position = (truth.rotation.inverse() * (tool.translation.vector - truth.translation.vector)).xy();
        let rotation = (truth.rotation.inverse() * tool.rotation).scaled_axis();
        Outcome::Placed { position, rotation }
    }

    fn evaluate_at(&self, x: &[f64]) -> Option<Vector5<f64>> {
        match self.evaluate(&self.noise(x)) {
            Outcome::Placed { position, rotation } => Some(stack(&position, &rotation)),
            Outcome::Unfit | Outcome::Miss => None,
        }
    }

    /// The chain at the drawing and each draw's central difference over one unit either way;
    /// `None` when a touch of one of these evaluations meets no face or cannot be fitted.
    fn linearize(&self) -> Option<LinearModel> {
        let mut x = vec![0.0; self.draws.len()];
        let at_zero = self.evaluate_at(&x)?;
        let mut columns = Vec::with_capacity(self.draws.len());
        for (i, draw) in self.draws.iter().enumerate() {
            // A normal draw moves by σ; a uniform one by half its half-width, which keeps the
            // touches of a `vl` localization, displaced by docking and the disturbance, on their
            // faces.
            let step = if draw.uniform { 0.5 } else { 1.0 };
            x[i] = step;
            let plus = self.evaluate_at(&x)?;
            x[i] = -step;
            let minus = self.evaluate_at(&x)?;
            x[i] = 0.0;
            columns.push((plus - minus) / (2.0 * step));
        }
        Some(LinearModel { at_zero, columns })
    }

    /// The linear model's figures, once [`LINEAR_CHECKS`] full draws agree with it; `None` when
    /// one does not.
    fn sample_linear(&self, model: &LinearModel, tolerance: Option<&Tolerance>, samples: usize, seed: u64) -> Option<Prediction> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let linear = |x: &[f64]| model.columns.iter().zip(x).fold(model.at_zero, |sum, (column, x)| sum + column * *x);
        // The RMS of the model's position and angle errors, the scale a full draw is held to.
        let rms = |rows: std::ops::Range<usize>| -> f64 {
            let mean = model.at_zero.rows(rows.start, rows.len()).norm_squared();
            let spread: f64 =
                model.columns.iter().zip(&self.draws).map(|(c, d)| c.rows(rows.start, rows.len()).norm_squared() * d.variance()).sum();
            (mean + spread).sqrt()
        };
        let (rms_position, rms_angle) = (rms(0..2), rms(2..5));
        // The figures are lengths: the linear model is held to the lengths of the errors of the
        // same draws, their mean squares over all the checks (the instrument's own turn, a draw of
        // degrees, turns the errors measured in its frame against those of the arms, which stay
        // put, a little differently in each draw, but not the spread of their lengths), and each
        // draw's alone, more loosely, for a step no mean hides (a tool levelled in some draws).
        let mut squares = [[0.0; 2]; 2];
        let (mut checked, mut misses) = (0, 0);
        while checked < LINEAR_CHECKS {
            let x = self.draw(&mut rng);
            let full = match self.evaluate(&self.noise(&x)) {
                Outcome::Placed { position, rotation } => stack(&position, &rotation),
                // A touch that meets no face fails the localization, which places nothing: drawn
                // again, as in the full draws, unless it is common.
                Outcome::Miss if misses < LINEAR_CHECKS / 4 => {
                    misses += 1;
                    continue;
                }
                Outcome::Miss | Outcome::Unfit => return None,
            };
            checked += 1;
            let model = linear(&x);
            for (k, (start, len, rms)) in [(0, 2, rms_position), (2, 3, rms_angle)].into_iter().enumerate() {
                let (full, model) = (full.rows(start, len).norm(), model.rows(start, len).norm());
                if (full - model).abs() > LINEAR_STRAY * rms + 1e-7 {
                    return None;
                }
                squares[k][0] += full * full;
                squares[k][1] += model * model;
            }
        }
        for ([full, model], floor) in squares.into_iter().zip([1e-7, 1e-9]) {
            let (full, model) = ((full / LINEAR_CHECKS as f64).sqrt(), (model / LINEAR_CHECKS as f64).sqrt());
            if (full - model).abs() > LINEAR_AGREEMENT * full.max(model) + floor {
                return None;
            }
        }
        // The normal draws enter only as their sum through the model, itself normal: five deviates
        // through the square root of its covariance stand for all of them. The uniform ones are
        // drawn one by one.
        let mut covariance = Matrix5::zeros();
        let mut uniform = Vec::new();
        for (column, draw) in model.columns.iter().zip(&self.draws) {
            if draw.uniform {
                uniform.push(*column);
            } else {
                covariance += column * column.transpose();
            }
        }
        let eigen = SymmetricEigen::new(covariance);
        let root = eigen.eigenvectors * Matrix5::from_diagonal(&eigen.eigenvalues.map(|v| v.max(0.0).sqrt()));
        let mut positions = Vec::with_capacity(samples);
        let mut angles = Vec::with_capacity(samples);
        let mut outside = 0usize;
        for _ in 0..samples {
            let mut y = model.at_zero;
            for column in &uniform {
                y += column * rng.random_range(-1.0..=1.0);
            }
            let w = Vector5::from_fn(|_, _| StandardNormal.sample(&mut rng));
            y += root * w;
            let (position, angle) = (y.rows(0, 2).norm(), y.rows(2, 3).norm());
            positions.push(position);
            angles.push(angle);
            if tolerance.is_some_and(|tol| outside_tolerance(tol, position, angle)) {
                outside += 1;
            }
        }
        Some(self.figures(positions, angles, outside, tolerance, samples, misses, Some(model), Method::Linear { checked: LINEAR_CHECKS }))
    }

    fn monte_carlo(
        &self,
        model: Option<&LinearModel>,
        tolerance: Option<&Tolerance>,
        samples: usize,
        seed: u64,
    ) -> Result<Prediction, GeometryError> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut positions = Vec::with_capacity(samples);
        let mut angles = Vec::with_capacity(samples);
        let mut misses = 0usize;
        let mut outside = 0usize;
        while positions.len() < samples {
            let x = self.draw(&mut rng);
            match self.evaluate(&self.noise(&x)) {
                Outcome::Miss => {
                    misses += 1;
                    if misses > samples {
                        return Err(GeometryError::ProbeMisses { misses, draws: misses + positions.len() });
                    }
                }
                Outcome::Unfit => {
                    positions.push(f64::INFINITY);
                    angles.push(f64::INFINITY);
                    outside += 1;
                }
                Outcome::Placed { position, rotation } => {
                    let (position, angle) = (position.norm(), rotation.norm());
                    positions.push(position);
                    angles.push(angle);
                    if tolerance.is_some_and(|tol| outside_tolerance(tol, position, angle)) {
                        outside += 1;
                    }
                }
            }
        }
        Ok(self.figures(positions, angles, outside, tolerance, samples, misses, model, Method::MonteCarlo))
    }

    #[allow(clippy::too_many_arguments)]
    fn figures(
        &self,
        mut positions: Vec<f64>,
        mut angles: Vec<f64>,
        outside: usize,
        tolerance: Option<&Tolerance>,
        samples: usize,
        misses: usize,
        model: Option<&LinearModel>,
        method: Method,
    ) -> Prediction {
        let (position_sources, angle_sources) = match model {
            Some(model) => (shares(self.moments(model, 0..2)), shares(self.moments(model, 2..5))),
            None => (Vec::new(), Vec::new()),
        };
        Prediction {
            position_95: quantile_select(&mut positions, 0.95),
            angle_95: quantile_select(&mut angles, 0.95).to_degrees(),
            outside: tolerance.map(|_| outside as f64 / samples as f64),
            samples,
            misses,
            position_sources,
            angle_sources,
            method,
        }
    }

    /// Each source's part of the second moment of the model's `rows` (position or rotation): a
    /// draw's column squared times its variance, and the place pose's own offset from the
    /// handover, which is the model at the drawing. A touch's read-out error is the contact noise
    /// and the localizing arm's repeatability, shared as their variances are.
    fn moments(&self, model: &LinearModel, rows: std::ops::Range<usize>) -> Vec<(Source, f64)> {
        let mut moments = Vec::new();
        add(&mut moments, Source::Target, model.at_zero.rows(rows.start, rows.len()).norm_squared());
        let read = self.contact_sigma.powi(2) + self.arm_sigma.powi(2);
        let contact = if read > 0.0 { self.contact_sigma.powi(2) / read } else { 1.0 };
        for (column, draw) in model.columns.iter().zip(&self.draws) {
            let moment = column.rows(rows.start, rows.len()).norm_squared() * draw.variance();
            match draw.part {
                Part::Disturbance(_) => add(&mut moments, Source::Disturbance, moment),
                Part::Docking(_) => add(&mut moments, Source::Docking, moment),
                Part::MountL(_) | Part::MountG(_) => add(&mut moments, Source::Mounts, moment),
                Part::Marker(_) => add(&mut moments, Source::Marker, moment),
                Part::Contact(..) => {
                    add(&mut moments, Source::Contact, contact * moment);
                    add(&mut moments, Source::ProbingArm, (1.0 - contact) * moment);
                }
                Part::RepeatG(_) => add(&mut moments, Source::PlacingArm, moment),
            }
        }
        moments
    }
}

fn outside_tolerance(tolerance: &Tolerance, position: f64, angle: f64) -> bool {
    position > tolerance.position.get() || tolerance.angle.is_some_and(|a| angle.to_degrees() > a.get())
}

fn stack(position: &Vector2<f64>, rotation: &Vector3<f64>) -> Vector5<f64> {
    Vector5::new(position.x, position.y, rotation.x, rotation.y, rotation.z)
}

/// The touches of one sample: each probe target of the rough pose, started where the truly
/// mounted arm starts it, meets the true instrument; the arm reads the contact with its read-out
/// error (the contact noise and its own repeatability), through its declared mount. `None` when a
/// touch meets no face.
fn touch(
    probing: &Probing,
    rough_marker: &Isometry3<f64>,
    true_marker: &Isometry3<f64>,
    mount: &Vector3<f64>,
    errors: &[Vector3<f64>],
) -> Option<Touches> {
    let mut touches = Touches { faces: [Vec::new(), Vec::new(), Vec::new()] };
    for (n, target) in probing.layout.probe_targets(rough_marker, probing.tip_radius, probing.approach).into_iter().enumerate() {
        let start = target.start + mount;
        let (_, contact) =
            probing.layout.contact(true_marker, &start, &target.direction.into_inner(), 3.0 * probing.approach, probing.tip_radius)?;
        let read = contact + errors.get(n).copied().unwrap_or_else(Vector3::zeros);
        touches.faces[target.face].push(Point3::from(read.coords - mount));
    }
    Some(touches)
}

/// Adds to a source's second moment.
fn add(moments: &mut Vec<(Source, f64)>, source: Source, value: f64) {
    match moments.iter_mut().find(|(s, _)| *s == source) {
        Some(entry) => entry.1 += value,
        None => moments.push((source, value)),
    }
}

/// Each source's share of the total, largest first, those with none left out.
fn shares(moments: Vec<(Source, f64)>) -> Vec<(Source, f64)> {
    let total: f64 = moments.iter().map(|(_, m)| m).filter(|m| m.is_finite()).sum();
    if total <= 0.0 {
        return Vec::new();
    }
    let mut out: Vec<(Source, f64)> = moments.into_iter().filter(|(_, m)| m.is_finite() && *m > 0.0).map(|(s, m)| (s, m / total)).collect();
    out.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
    out
}

fn validate(placing: &Placing, errors: &ErrorModel, samples: usize) -> Result<(), GeometryError> {
    if samples == 0 {
        return Err(GeometryError::InvalidArgument("the prediction needs at least one Monte Carlo sample".into()));
    }
    let finite = |iso: &Isometry3<f64>| iso.translation.vector.iter().chain(iso.rotation.coords.iter()).all(|v| v.is_finite());
    let poses = [placing.world_from_inst, placing.inst_from_marker, placing.inst_from_handover, placing.inst_from_target];
    if !poses.iter().all(finite) {
        return Err(GeometryError::InvalidArgument("a pose of the placement contains a coordinate that is not a finite number".into()));
    }
    // The ranges are checked here rather than left to the draws, which take a bad figure (a NaN
    // or an infinite deviation) as no error at all or as every sample meaningless.
    let mut figures = vec![
        ("an instrument's disturbance", errors.disturbance_mm),
        ("an instrument's disturbance", errors.disturbance_deg),
        ("the docking error", errors.docking_mm),
        ("the docking error", errors.docking_deg),
        ("the marker pose's error", errors.marker_mm),
        ("the marker pose's error", errors.marker_deg),
        ("the mount error", errors.mount_mm),
        ("the placing arm's repeatability", placing.placer.sigma),
    ];
    if let Some(arm) = &placing.localizer {
        figures.push(("the localizing arm's repeatability", arm.sigma));
    }
    if let Some(probing) = &placing.touch {
        figures.push(("the touch noise", probing.contact_sigma));
        figures.push(("the probe's approach", probing.approach));
    }
    for (what, value) in figures {
        if !(value.is_finite() && value >= 0.0) {
            return Err(GeometryError::InvalidArgument(format!("{what} must be a finite non-negative number, not {value}")));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::touch::tests::example;

    fn touching(layout: TouchLayout, sigma: f64) -> Placing {
        let arm = ArmErrors { world_from_base: UnitQuaternion::identity(), sigma: 0.0, level_tool: false };
        Placing {
            rough: Rough::Cv,
            inst_from_marker: layout.marker_from_inst().inverse(),
            touch: Some(Probing { layout, tip_radius: 5.0, contact_sigma: sigma, approach: 10.0 }),
            localizer: Some(arm.clone()),
            placer: arm,
            same_arm: true,
            world_from_inst: Isometry3::translation(500.0, 0.0, 0.0),
            inst_from_handover: Isometry3::translation(-60.0, 80.0, 0.0),
            inst_from_target: Isometry3::translation(-60.0, 80.0, 0.0),
        }
    }

    #[test]
    fn noise_free_prediction_is_zero_and_seeds_repeat() {
        let exact = predict_placement(&touching(example(), 0.0), &ErrorModel::EXACT, None, 20, 1).unwrap();
        assert!(exact.position_95 < 1e-9 && exact.angle_95 < 1e-7, "{exact:?}");
        let a = predict_placement(&touching(example(), 0.1), &ErrorModel::EXACT, None, 50, 7).unwrap();
        let b = predict_placement(&touching(example(), 0.1), &ErrorModel::EXACT, None, 50, 7).unwrap();
        assert_eq!(a, b);
        assert_eq!(a.samples, 50);
        // Touches alone: the contact noise is the one source.
        assert_eq!(a.position_sources, vec![(Source::Contact, 1.0)]);
    }

    #[test]
    fn bad_arguments_are_typed_errors() {
        for (sigma, samples) in [(-0.1, 10), (f64::NAN, 10), (f64::INFINITY, 10), (0.1, 0)] {
            let result = predict_placement(&touching(example(), sigma), &ErrorModel::EXACT, None, samples, 0);
            assert!(matches!(result, Err(GeometryError::InvalidArgument(_))), "{result:?}");
        }
        let mut nowhere = touching(example(), 0.1);
        nowhere.localizer = None;
        assert!(matches!(predict_placement(&nowhere, &ErrorModel::EXACT, None, 10, 0), Err(GeometryError::InvalidArgument(_))));
    }
}
