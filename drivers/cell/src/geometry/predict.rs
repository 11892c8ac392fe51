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

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector2, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::filter::quantile_sorted;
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
}

/// Predicts a placement's 95th-percentile error by a seeded Monte Carlo (ChaCha8Rng from `seed`)
/// of `samples` draws of every error the simulator draws for it:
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
/// A sample whose noisy touches cannot be fitted counts as an infinite error. A draw where a touch
/// meets no face is drawn again (the run's localization fails and is retried, or stops, and
/// places nothing); when that happens more often than not, the prediction is refused.
pub fn predict_placement(
    placing: &Placing,
    errors: &ErrorModel,
    tolerance: Option<&Tolerance>,
    samples: usize,
    seed: u64,
) -> Result<Prediction, GeometryError> {
    validate(placing, errors, samples)?;
    let needs_arm = placing.rough != Rough::Vl || placing.touch.is_some();
    // `vl` alone measures nothing through an arm, whichever the statement names.
    let localizer = match (&placing.localizer, needs_arm) {
        (Some(arm), true) => Some(arm),
        (None, true) => return Err(GeometryError::InvalidArgument("localizing with a camera or a probe needs the arm that does".into())),
        (_, false) => None,
    };
    let a = placing.world_from_inst;
    let im = placing.inst_from_marker;
    let (h, t) = (placing.inst_from_handover, placing.inst_from_target);
    if let Some(probing) = &placing.touch {
        // Fitting noise-free touches first reports a degenerate layout (or a bad tip radius) as an
        // error rather than as a sea of failed samples.
        let truth = a * im;
        fine_pose_least_squares(&probing.layout, &ideal_touches(&probing.layout, &truth, probing.tip_radius), probing.tip_radius, &truth)?;
    }
    let r_l = localizer.map(|l| l.world_from_base).unwrap_or_else(UnitQuaternion::identity);
    let r_g = placing.placer.world_from_base;

    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut positions = Vec::with_capacity(samples);
    let mut angles = Vec::with_capacity(samples);
    let mut position_moments: Vec<(Source, f64)> = Vec::new();
    let mut angle_moments: Vec<(Source, f64)> = Vec::new();
    let mut misses = 0usize;
    let mut outside = 0usize;
    while positions.len() < samples {
        // The truth of this draw.
        let disturbance = twin::planar(&mut rng, errors.disturbance_mm, errors.disturbance_deg);
        let docking = match placing.rough {
            Rough::Vl | Rough::VlCv => twin::planar(&mut rng, errors.docking_mm, errors.docking_deg),
            Rough::Cv => Isometry3::identity(),
        };
        let world_from_inst = docking.inverse() * a * disturbance;
        // Where each arm's base truly is, as a displacement in `world`.
        let mount_l = match localizer {
            Some(_) => r_l * twin::mount_error(&mut rng, errors.mount_mm).translation.vector,
            None => Vector3::zeros(),
        };
        let mount_g = if placing.same_arm && localizer.is_some() {
            mount_l
        } else {
            r_g * twin::mount_error(&mut rng, errors.mount_mm).translation.vector
        };
        // What the executor believes: a pose it measures through the localizing arm is off by
        // that arm's mount error, since it reads it through the declared mount.
        let believed = Translation3::from(-mount_l);
        let rough_marker = match placing.rough {
            Rough::Vl => a * im,
            Rough::Cv | Rough::VlCv => believed * world_from_inst * im * twin::jitter(&mut rng, errors.marker_mm, errors.marker_deg),
        };
        let estimate = match &placing.touch {
            None => rough_marker * im.inverse(),
            Some(probing) => {
                let sigma_l = localizer.map(|l| l.sigma).unwrap_or(0.0);
                let Some(touches) = touch(probing, &rough_marker, &(world_from_inst * im), &mount_l, sigma_l, &mut rng) else {
                    misses += 1;
                    if misses > samples {
                        return Err(GeometryError::ProbeMisses { misses, draws: misses + positions.len() });
                    }
                    continue;
                };
                match fine_pose_least_squares(&probing.layout, &touches, probing.tip_radius, &rough_marker) {
                    Ok(fit) => fit.world_from_inst,
                    Err(_) => {
                        positions.push(f64::INFINITY);
                        angles.push(f64::INFINITY);
                        outside += 1;
                        continue;
                    }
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
        let repeat_g = r_g * twin::normal_vector(&mut rng, placing.placer.sigma);
        let tool = Isometry3::from_parts(Translation3::from(target.translation.vector + mount_g + repeat_g), target.rotation);
        let truth = world_from_inst * h;

        // What the simulator reports: the offset in the true handover's x–y plane, and the angle.
        let in_handover = |v: &Vector3<f64>| -> Vector2<f64> { (truth.rotation.inverse() * v).xy() };
        let error = in_handover(&(tool.translation.vector - truth.translation.vector));
        let angle = truth.rotation.angle_to(&tool.rotation);
        positions.push(error.norm());
        angles.push(angle);
        if let Some(tol) = tolerance {
            if error.norm() > tol.position.get() || tol.angle.is_some_and(|a| angle.to_degrees() > a.get()) {
                outside += 1;
            }
        }

        // Each source's part, for the shares: the arms' parts are plain displacements; the target's
        // offset is what it would be with no error at all; the localization's is the rest.
        let mounts = in_handover(&(mount_g - mount_l));
        let placing_arm = in_handover(&repeat_g);
        let nominal_target = world_from_inst * t;
        let offset = in_handover(&(nominal_target.translation.vector - truth.translation.vector));
        let localization = error - mounts - placing_arm - offset;
        let localization_angle = (world_from_inst * t).rotation.angle_to(&(estimate * t).rotation);
        add(&mut position_moments, Source::Mounts, mounts.norm_squared());
        add(&mut position_moments, Source::PlacingArm, placing_arm.norm_squared());
        add(&mut position_moments, Source::Target, offset.norm_squared());
        add(&mut angle_moments, Source::Target, truth.rotation.angle_to(&nominal_target.rotation).powi(2));
        match (&placing.touch, placing.rough) {
            (Some(probing), _) => {
                // Contact noise and the arm's repeatability are both normal per contact and go
                // through the same fit: they share its error as their variances do.
                let sigma_l = localizer.map(|l| l.sigma).unwrap_or(0.0);
                let total = probing.contact_sigma.powi(2) + sigma_l.powi(2);
                let contact = if total > 0.0 { probing.contact_sigma.powi(2) / total } else { 1.0 };
                for (source, share) in [(Source::Contact, contact), (Source::ProbingArm, 1.0 - contact)] {
                    add(&mut position_moments, source, share * localization.norm_squared());
                    add(&mut angle_moments, source, share * localization_angle.powi(2));
                }
            }
            (None, Rough::Cv | Rough::VlCv) => {
                add(&mut position_moments, Source::Marker, localization.norm_squared());
                add(&mut angle_moments, Source::Marker, localization_angle.powi(2));
            }
            (None, Rough::Vl) => {
                // Docking and the disturbance each alone, to share the localization's part between
                // them.
                for (source, alone) in [(Source::Docking, docking.inverse() * a), (Source::Disturbance, a * disturbance)] {
                    let moved = alone * h;
                    let offset = in_handover(&((a * h).translation.vector - moved.translation.vector));
                    add(&mut position_moments, source, offset.norm_squared());
                    add(&mut angle_moments, source, moved.rotation.angle_to(&(a * h).rotation).powi(2));
                }
            }
        }
    }
    positions.sort_by(f64::total_cmp);
    angles.sort_by(f64::total_cmp);
    Ok(Prediction {
        position_95: quantile_sorted(&positions, 0.95),
        angle_95: quantile_sorted(&angles, 0.95).to_degrees(),
        outside: tolerance.map(|_| outside as f64 / samples as f64),
        samples,
        misses,
        position_sources: shares(position_moments),
        angle_sources: shares(angle_moments),
    })
}

/// The touches of one draw: each probe target of the rough pose, started where the truly mounted
/// arm starts it, meets the true instrument; the arm reads the contact with the contact noise
/// and its own repeatability, through its declared mount. `None` when a touch meets no face.
fn touch(
    probing: &Probing,
    rough_marker: &Isometry3<f64>,
    true_marker: &Isometry3<f64>,
    mount: &Vector3<f64>,
    arm_sigma: f64,
    rng: &mut ChaCha8Rng,
) -> Option<Touches> {
    let mut touches = Touches { faces: [Vec::new(), Vec::new(), Vec::new()] };
    for target in probing.layout.probe_targets(rough_marker, probing.tip_radius, probing.approach) {
        let start = target.start + mount;
        let (_, contact) =
            probing.layout.contact(true_marker, &start, &target.direction.into_inner(), 3.0 * probing.approach, probing.tip_radius)?;
        let read = contact + twin::normal_vector(rng, probing.contact_sigma) + twin::normal_vector(rng, arm_sigma);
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
