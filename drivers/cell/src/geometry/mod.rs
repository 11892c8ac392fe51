//! Geometry for localization: fine poses from touch points, pose filters, predicted placement
//! errors.
//!
//! Units are millimetres and radians throughout; only the reported figures of [`Prediction`] are in
//! degrees, because that is how people read an angle error. Poses are `nalgebra::Isometry3<f64>`
//! named `a_from_b`, so that `a_from_b * b_from_c` reads as `a_from_c`.

pub mod filter;
pub mod predict;
pub mod touch;

pub use filter::{average_poses, filtered_mean, iqr_inliers, quartiles, FilteredPose};
pub use predict::{
    predict_placement, predict_placement_monte_carlo, ArmErrors, Method, Placing, Prediction, Probing, Rough, Source, LINEAR_AGREEMENT,
    LINEAR_CHECKS, LINEAR_STRAY, SAMPLES,
};
pub use touch::{
    fine_pose_least_squares, fine_pose_six_point, handover_in_world, ideal_touches, pose_error, FinePose, ProbeTarget, TouchLayout, Touches,
};

use std::fmt;

/// Why a geometric computation could not produce an answer.
///
/// The geometry code never panics on bad input; it reports one of these instead, so that a checker
/// can turn it into a diagnostic and a driver can refuse to move the arm.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum GeometryError {
    /// A face has fewer points than the method needs.
    TooFewPoints {
        /// The face index (0, 1 or 2).
        face: usize,
        /// How many points the face needs at least.
        needed: usize,
        /// How many points it has.
        got: usize,
    },
    /// The points do not determine the answer: collinear or coincident points, parallel faces, a
    /// singular system, or a coordinate that is not a finite number.
    Degenerate(String),
    /// A numeric argument is out of its range, such as a negative tip radius or zero samples.
    InvalidArgument(String),
    /// The predicted touches met no face of the instrument in more than half of the draws: the
    /// rough pose is too far off for the probe's travel, or the faces too small.
    ProbeMisses {
        /// Draws with a touch that met no face.
        misses: usize,
        /// Draws in all.
        draws: usize,
    },
}

impl fmt::Display for GeometryError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            GeometryError::TooFewPoints { face, needed, got } => {
                write!(f, "face {face} has {got} touch point(s) but needs at least {needed}")
            }
            GeometryError::Degenerate(why) => write!(f, "the touch geometry is degenerate: {why}"),
            GeometryError::InvalidArgument(why) => write!(f, "invalid argument: {why}"),
            GeometryError::ProbeMisses { misses, draws } => {
                write!(f, "the probe met no face of the instrument in {misses} of {draws} draws of the rough pose")
            }
        }
    }
}

impl std::error::Error for GeometryError {}

#[cfg(test)]
mod tests {
    use super::GeometryError;

    #[test]
    fn messages_are_plain_words() {
        let e = GeometryError::TooFewPoints { face: 1, needed: 2, got: 0 };
        assert_eq!(e.to_string(), "face 1 has 0 touch point(s) but needs at least 2");
        let e = GeometryError::Degenerate("the first three points of face 0 are collinear".into());
        assert_eq!(e.to_string(), "the touch geometry is degenerate: the first three points of face 0 are collinear");
    }
}
