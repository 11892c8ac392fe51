//! Predicted handover error of touch localization, for the checker to warn about weak layouts.
//!
//! A layout whose touch points are close together measures the face normals over a short
//! baseline, and the handover pose, often a hundred millimetres from the corner, swings with every
//! small tilt. The Monte Carlo below turns that into a number a user can compare with the
//! tolerance of the plate nest.

use nalgebra::{Isometry3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use super::filter::quantile_sorted;
use super::touch::{fine_pose_least_squares, handover_in_world, ideal_touches, pose_error, TouchLayout, Touches};
use super::GeometryError;

/// The predicted 95th-percentile handover error.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prediction {
    /// Position error, mm.
    pub position_95: f64,
    /// Angle error, degrees.
    pub angle_95: f64,
    /// How many Monte Carlo samples the figures rest on.
    pub samples: usize,
}

/// Predicted 95th-percentile handover error of touch localization: seeded Monte Carlo (ChaCha8Rng
/// from `seed`) that perturbs every ideal touch by N(0, σ²) per coordinate, fits with the least-squares
/// method, and measures the handover error against the truth. Returns an error for a degenerate layout.
///
/// The simulated instrument sits at the marker's nominal pose in the world (identity) and the rough
/// pose is exact. Neither choice loses generality: the noise is isotropic and the fit commutes with
/// rigid motions, so the error statistics are the same at any pose, and the rough pose only decides
/// the signs of the normals. A sample whose noisy touches cannot be fitted counts as an infinite
/// error, so a layout that fails more than 5 % of the time predicts an infinite error.
pub fn predict_handover_error(
    layout: &TouchLayout,
    tip_radius: f64,
    inst_from_handover: &Isometry3<f64>,
    sigma: f64,
    samples: usize,
    seed: u64,
) -> Result<Prediction, GeometryError> {
    if samples == 0 {
        return Err(GeometryError::InvalidArgument("the prediction needs at least one Monte Carlo sample".into()));
    }
    let handover_finite =
        inst_from_handover.translation.vector.iter().chain(inst_from_handover.rotation.coords.iter()).all(|v| v.is_finite());
    if !handover_finite {
        return Err(GeometryError::InvalidArgument("the handover offset contains a coordinate that is not a finite number".into()));
    }
    // The range is checked here rather than left to `Normal::new`, which accepts some values (such
    // as an infinite deviation) that would make every sample meaningless.
    let bad_sigma =
        || GeometryError::InvalidArgument(format!("the touch noise must be a finite non-negative number of millimetres, not {sigma}"));
    if !(sigma.is_finite() && sigma >= 0.0) {
        return Err(bad_sigma());
    }
    let noise = Normal::new(0.0, sigma).map_err(|_| bad_sigma())?;

    let truth = Isometry3::identity();
    let ideal = ideal_touches(layout, &truth, tip_radius);
    // Fitting the noise-free touches first reports a degenerate layout (or a bad tip radius) as an
    // error rather than as a sea of failed samples.
    fine_pose_least_squares(layout, &ideal, tip_radius, &truth)?;
    let handover_true = handover_in_world(&(truth * layout.marker_from_inst()), inst_from_handover);

    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut positions = Vec::with_capacity(samples);
    let mut angles = Vec::with_capacity(samples);
    for _ in 0..samples {
        let faces = ideal.faces.each_ref().map(|face| {
            face.iter()
                .map(|p| p + Vector3::new(noise.sample(&mut rng), noise.sample(&mut rng), noise.sample(&mut rng)))
                .collect::<Vec<_>>()
        });
        let noisy = Touches { faces };
        match fine_pose_least_squares(layout, &noisy, tip_radius, &truth) {
            Ok(fit) => {
                let (position, angle) = pose_error(&handover_in_world(&fit.world_from_inst, inst_from_handover), &handover_true);
                positions.push(position);
                angles.push(angle);
            }
            Err(_) => {
                positions.push(f64::INFINITY);
                angles.push(f64::INFINITY);
            }
        }
    }
    positions.sort_by(f64::total_cmp);
    angles.sort_by(f64::total_cmp);
    Ok(Prediction { position_95: quantile_sorted(&positions, 0.95), angle_95: quantile_sorted(&angles, 0.95).to_degrees(), samples })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::touch::tests::example;

    #[test]
    fn noise_free_prediction_is_zero_and_seeds_repeat() {
        let layout = example();
        let handover = Isometry3::translation(-60.0, 80.0, 0.0);
        let p = predict_handover_error(&layout, 5.0, &handover, 0.0, 20, 1).unwrap();
        assert!(p.position_95 < 1e-9 && p.angle_95 < 1e-7, "{p:?}");
        let a = predict_handover_error(&layout, 5.0, &handover, 0.1, 50, 7).unwrap();
        let b = predict_handover_error(&layout, 5.0, &handover, 0.1, 50, 7).unwrap();
        assert_eq!(a, b);
        assert_eq!(a.samples, 50);
    }

    #[test]
    fn bad_arguments_are_typed_errors() {
        let layout = example();
        let handover = Isometry3::identity();
        for (sigma, samples) in [(-0.1, 10), (f64::NAN, 10), (f64::INFINITY, 10), (0.1, 0)] {
            assert!(matches!(predict_handover_error(&layout, 5.0, &handover, sigma, samples, 0), Err(GeometryError::InvalidArgument(_))));
        }
    }
}
