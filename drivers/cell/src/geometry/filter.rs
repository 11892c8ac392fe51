//! Pose filters for a window of noisy pose estimates (the hand-held scanner's 30 frames).
//!
//! Rotations cannot be averaged coordinate by coordinate: Euler angles wrap at ±180°, and
//! quaternions q and −q are the same rotation. The mean here is the quaternion that best fits all
//! samples (Markley, Cheng, Crassidis and Oshman, "Averaging Quaternions", 2007), which is blind to
//! both problems.

use nalgebra::{Isometry3, Matrix4, Quaternion, Translation3, UnitQuaternion, Vector3};

/// The iteration limit for the 4×4 eigen decomposition, so that it returns instead of looping.
const EIGEN_ITERATIONS: usize = 1000;

/// A filtered pose and how many samples went into it: one pose and its figures.
#[derive(Debug, Clone, PartialEq)]
pub struct FilteredPose {
    /// The mean of the kept samples.
    pub pose: crate::Pose,
    /// How many samples were kept.
    pub kept: usize,
    /// How many samples were rejected as outliers or for not being finite.
    pub rejected: usize,
}

/// Rotation-aware mean: arithmetic mean of translations, rotation = the eigenvector of Σ q qᵀ with the
/// largest eigenvalue (Markley et al. 2007), sign-consistent. `None` for an empty slice.
///
/// Also `None` if any pose has a coordinate that is not finite, because one NaN would make the whole
/// mean meaningless. "Sign-consistent" means the returned quaternion is the one of the pair ±q that
/// is closer to the first sample's quaternion.
pub fn average_poses(poses: &[Isometry3<f64>]) -> Option<Isometry3<f64>> {
    let first = poses.first()?;
    if !poses.iter().all(is_finite) {
        return None;
    }
    let translation = poses.iter().fold(Vector3::zeros(), |acc, p| acc + p.translation.vector) / poses.len() as f64;
    let moment = poses.iter().fold(Matrix4::zeros(), |acc, p| {
        let q = p.rotation.coords;
        acc + q * q.transpose()
    });
    let eigen = moment.try_symmetric_eigen(f64::EPSILON, EIGEN_ITERATIONS)?;
    let mut best = eigen.eigenvectors.column(eigen.eigenvalues.imax()).into_owned();
    if best.dot(&first.rotation.coords) < 0.0 {
        best = -best;
    }
    let rotation = UnitQuaternion::try_new(Quaternion::from(best), f64::EPSILON)?;
    Some(Isometry3::from_parts(Translation3::from(translation), rotation))
}

/// Indices of the samples kept by IQR outlier rejection with factor k on each translation axis and on
/// the rotation angle from the (rotation-aware) median-ish reference: a sample is rejected if any of
/// its coordinates is outside [Q1 − k·IQR, Q3 + k·IQR]. Quartiles by linear interpolation.
///
/// The reference rotation is the medoid: the sample whose summed angle to all the others is least.
/// Unlike a mean, a few gross outliers cannot drag it. The angle from it is a distance, never
/// negative, so only its upper fence applies. For Gaussian rotation noise the angle follows a
/// χ-distribution with three degrees of freedom, whose Q1 is about 1.19·IQR, so for any k below
/// about 1.2 the lower fence is above zero and would throw out the samples that agree best with the
/// reference, the medoid itself (angle 0) first. Samples with a non-finite
/// coordinate are always rejected and take no part in the quartiles. A negative or NaN `k` counts
/// as 0; an infinite `k` keeps every finite sample.
pub fn iqr_inliers(poses: &[Isometry3<f64>], k: f64) -> Vec<usize> {
    let k = if k.is_nan() { 0.0 } else { k.max(0.0) };
    let finite: Vec<usize> = (0..poses.len()).filter(|&i| is_finite(&poses[i])).collect();
    let Some(reference) = medoid_rotation(poses, &finite) else {
        return Vec::new();
    };
    let angles: Vec<f64> = finite.iter().map(|&i| poses[i].rotation.angle_to(&reference)).collect();
    let mut keep = vec![true; finite.len()];
    for axis in 0..3 {
        let values: Vec<f64> = finite.iter().map(|&i| poses[i].translation.vector[axis]).collect();
        if let Some((low, high)) = fences(&values, k) {
            for (flag, v) in keep.iter_mut().zip(&values) {
                *flag &= low <= *v && *v <= high;
            }
        }
    }
    if let Some((_, high)) = fences(&angles, k) {
        for (flag, v) in keep.iter_mut().zip(&angles) {
            *flag &= *v <= high;
        }
    }
    finite.iter().zip(keep).filter(|(_, kept)| *kept).map(|(&i, _)| i).collect()
}

/// The scanner's filter: a window of frames, IQR rejection with factor k, mean of what remains.
///
/// `None` when nothing survives (an empty window, or no finite sample).
pub fn filtered_mean(poses: &[Isometry3<f64>], k: f64) -> Option<FilteredPose> {
    let inliers = iqr_inliers(poses, k);
    let kept: Vec<Isometry3<f64>> = inliers.iter().map(|&i| poses[i]).collect();
    let pose = average_poses(&kept)?;
    Some(FilteredPose { pose, kept: kept.len(), rejected: poses.len() - kept.len() })
}

/// Q1, median and Q3 by linear interpolation between order statistics: the p-quantile of n sorted
/// values x₀ ≤ … ≤ xₙ₋₁ sits at position h = (n − 1)·p and is x⌊h⌋ + (h − ⌊h⌋)(x⌊h⌋₊₁ − x⌊h⌋). This is
/// Hyndman and Fan's type 7, the default of R and NumPy. `None` for no values or a non-finite value.
pub fn quartiles(values: &[f64]) -> Option<(f64, f64, f64)> {
    if values.is_empty() || !values.iter().all(|v| v.is_finite()) {
        return None;
    }
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    Some((quantile_sorted(&sorted, 0.25), quantile_sorted(&sorted, 0.5), quantile_sorted(&sorted, 0.75)))
}

/// The p-quantile of sorted, non-empty values with the convention of [`quartiles`].
pub(crate) fn quantile_sorted(sorted: &[f64], p: f64) -> f64 {
    let Some(&last) = sorted.last() else {
        return f64::NAN;
    };
    let h = (sorted.len() - 1) as f64 * p.clamp(0.0, 1.0);
    let below = h.floor() as usize;
    match sorted.get(below + 1) {
        Some(&above) => {
            let lower = sorted[below];
            // An infinite neighbour must give an infinite quantile, not ∞ − ∞ = NaN.
            if lower == above {
                lower
            } else {
                lower + (h - below as f64) * (above - lower)
            }
        }
        None => last,
    }
}

/// The p-quantile of non-empty values with the convention of [`quartiles`], without sorting them
/// all: the two order statistics around it are selected (the values are reordered).
pub(crate) fn quantile_select(values: &mut [f64], p: f64) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    let h = (values.len() - 1) as f64 * p.clamp(0.0, 1.0);
    let below = h.floor() as usize;
    let (_, &mut lower, rest) = values.select_nth_unstable_by(below, f64::total_cmp);
    match rest.iter().copied().min_by(f64::total_cmp) {
        // An infinite neighbour must give an infinite quantile, not ∞ − ∞ = NaN.
        Some(above) if above != lower => lower + (h - below as f64) * (above - lower),
        _ => lower,
    }
}

/// [Q1 − k·IQR, Q3 + k·IQR] of the values.
fn fences(values: &[f64], k: f64) -> Option<(f64, f64)> {
    let (q1, _, q3) = quartiles(values)?;
    let iqr = q3 - q1;
    // With no spread at all, k·IQR must stay 0 even for an infinite k.
    let width = if iqr == 0.0 { 0.0 } else { k * iqr };
    Some((q1 - width, q3 + width))
}

/// The rotation of the sample (among `indices`) whose summed angle to all the others is least.
fn medoid_rotation(poses: &[Isometry3<f64>], indices: &[usize]) -> Option<UnitQuaternion<f64>> {
    indices
        .iter()
        .map(|&i| {
            let total: f64 = indices.iter().map(|&j| poses[i].rotation.angle_to(&poses[j].rotation)).sum();
            (total, poses[i].rotation)
        })
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, rotation)| rotation)
}

fn is_finite(pose: &Isometry3<f64>) -> bool {
    pose.translation.vector.iter().chain(pose.rotation.coords.iter()).all(|v| v.is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_of_four_values_by_hand() {
        // n = 4: Q1 at h = 0.75 → 1 + 0.75·(2 − 1) = 1.75; median at h = 1.5 → 2.5; Q3 at h = 2.25 →
        // 3 + 0.25·(4 − 3) = 3.25. Input order must not matter.
        assert_eq!(quartiles(&[4.0, 1.0, 3.0, 2.0]), Some((1.75, 2.5, 3.25)));
        assert_eq!(quartiles(&[7.0]), Some((7.0, 7.0, 7.0)));
        assert_eq!(quartiles(&[]), None);
        assert_eq!(quartiles(&[1.0, f64::NAN]), None);
    }

    #[test]
    fn quantile_with_an_infinite_neighbour_is_infinite() {
        assert_eq!(quantile_sorted(&[1.0, f64::INFINITY, f64::INFINITY], 0.9), f64::INFINITY);
        assert_eq!(quantile_sorted(&[1.0, 3.0], 1.0), 3.0);
        assert_eq!(quantile_select(&mut [f64::INFINITY, 1.0, f64::INFINITY], 0.9), f64::INFINITY);
        assert_eq!(quantile_select(&mut [3.0, 1.0], 1.0), 3.0);
    }

    #[test]
    fn selecting_a_quantile_gives_what_sorting_gives() {
        // n = 5: the 95th percentile at h = 3.8 → 4 + 0.8·(5 − 4) = 4.8, whatever the order.
        assert_eq!(quantile_select(&mut [5.0, 1.0, 4.0, 2.0, 3.0], 0.95), 4.8);
        assert!(quantile_select(&mut [], 0.5).is_nan());
        let values: Vec<f64> = (0..1001).map(|i| ((i * 7919) % 1001) as f64 * 0.37).collect();
        let mut sorted = values.clone();
        sorted.sort_by(f64::total_cmp);
        for p in [0.0, 0.05, 0.5, 0.95, 0.999, 1.0] {
            assert_eq!(quantile_select(&mut values.clone(), p), quantile_sorted(&sorted, p), "p = {p}");
        }
    }

    #[test]
    fn non_finite_samples_are_rejected_and_do_not_poison_the_mean() {
        let mut poses = vec![Isometry3::translation(1.0, 0.0, 0.0), Isometry3::translation(3.0, 0.0, 0.0)];
        poses.push(Isometry3::translation(f64::NAN, 0.0, 0.0));
        assert_eq!(iqr_inliers(&poses, 1.5), vec![0, 1]);
        let filtered = filtered_mean(&poses, 1.5).unwrap();
        assert_eq!((filtered.kept, filtered.rejected), (2, 1));
        assert!((filtered.pose.translation.vector.x - 2.0).abs() < 1e-12);
        assert_eq!(average_poses(&poses), None);
        assert_eq!(filtered_mean(&[], 1.5), None);
    }
}
