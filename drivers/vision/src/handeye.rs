//! Eye-in-hand calibration: where the camera sits on the tool.
//!
//! Each sample pairs the robot's pose of its tool flange (`base_from_tool`) with the camera's
//! observation of a marker that does not move (`camera_from_marker`). OpenCV's
//! `calibrateHandEye` solves AX = XB for X = `tool_from_camera` (OpenCV's `cam2gripper`). The
//! residual of a sample is how far its `base_from_marker = base_from_tool · tool_from_camera ·
//! camera_from_marker` lies from the mean over all samples: for exact data every sample sees the
//! marker in the same place.

use crate::cv::CvError;
use crate::error::{ensure_finite, VisionError};
use crate::markers::vec3_from_mat;
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use opencv::calib3d::{self, HandEyeCalibrationMethod};
use opencv::core::{Mat, Vector};
use opencv::prelude::*;

/// One robot pose and what the camera saw there, both in mm.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HandEyeSample {
    pub base_from_tool: Isometry3<f64>,
    pub camera_from_marker: Isometry3<f64>,
}

/// The solver OpenCV uses.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum HandEyeMethod {
    Tsai,
    /// Park and Martin's least squares on the rotation group; robust with noisy rotations.
    #[default]
    Park,
    Horaud,
    Andreff,
    Daniilidis,
}

impl HandEyeMethod {
    fn cv(self) -> HandEyeCalibrationMethod {
        match self {
            HandEyeMethod::Tsai => HandEyeCalibrationMethod::CALIB_HAND_EYE_TSAI,
            HandEyeMethod::Park => HandEyeCalibrationMethod::CALIB_HAND_EYE_PARK,
            HandEyeMethod::Horaud => HandEyeCalibrationMethod::CALIB_HAND_EYE_HORAUD,
            HandEyeMethod::Andreff => HandEyeCalibrationMethod::CALIB_HAND_EYE_ANDREFF,
            HandEyeMethod::Daniilidis => HandEyeCalibrationMethod::CALIB_HAND_EYE_DANIILIDIS,
        }
    }
}

/// How far one sample's view of the marker lies from the mean.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HandEyeResidual {
    pub translation_mm: f64,
    pub rotation_deg: f64,
}

/// The calibration and how consistent the samples are with it.
#[derive(Clone, Debug, PartialEq)]
pub struct HandEyeCalibration {
    /// The camera's optical frame in the tool flange frame.
    pub tool_from_camera: Isometry3<f64>,
    /// The mean pose of the marker in the robot base frame.
    pub base_from_marker: Isometry3<f64>,
    /// One per sample, in order.
    pub residuals: Vec<HandEyeResidual>,
    pub rms_translation_mm: f64,
    pub max_rotation_deg: f64,
}

/// The smallest relative rotation (degrees) between two samples that counts as a motion.
const MIN_MOTION_DEG: f64 = 1.0;
/// The smallest angle (degrees) between two motions' rotation axes for them to count as two axes.
const MIN_AXIS_ANGLE_DEG: f64 = 5.0;

/// Solves for `tool_from_camera`. Needs three or more samples whose tool rotations turn about at
/// least two different axes; otherwise the problem has no unique answer.
pub fn calibrate_eye_in_hand(samples: &[HandEyeSample], method: HandEyeMethod) -> Result<HandEyeCalibration, VisionError> {
    if samples.len() < 3 {
        return Err(VisionError::TooFewSamples { needed: 3, got: samples.len() });
    }
    for (i, s) in samples.iter().enumerate() {
        check_pose(&format!("sample {} base_from_tool", i + 1), &s.base_from_tool)?;
        check_pose(&format!("sample {} camera_from_marker", i + 1), &s.camera_from_marker)?;
    }
    check_motion(samples)?;
    let mut r_tool: Vector<Mat> = Vector::new();
    let mut t_tool: Vector<Mat> = Vector::new();
    let mut r_marker: Vector<Mat> = Vector::new();
    let mut t_marker: Vector<Mat> = Vector::new();
    for s in samples {
        r_tool.push(rotation_mat(&s.base_from_tool)?);
        t_tool.push(translation_mat(&s.base_from_tool)?);
        r_marker.push(rotation_mat(&s.camera_from_marker)?);
        t_marker.push(translation_mat(&s.camera_from_marker)?);
    }
    let mut r = Mat::default();
    let mut t = Mat::default();
    calib3d::calibrate_hand_eye(&r_tool, &t_tool, &r_marker, &t_marker, &mut r, &mut t, method.cv())
        .map_err(VisionError::cv("calibrating hand-eye"))?;
    let rot = matrix3_from_mat(&r)?;
    let trans = vec3_from_mat(&t)?;
    ensure_finite("the hand-eye result", rot.as_slice())?;
    ensure_finite("the hand-eye result", trans.as_slice())?;
    // OpenCV returns a rotation matrix; projecting it onto SO(3) removes round-off before it
    // becomes a quaternion.
    let rotation = UnitQuaternion::from_rotation_matrix(&nearest_rotation(&rot));
    let tool_from_camera = Isometry3::from_parts(Translation3::from(trans), rotation);
    let (base_from_marker, residuals) = hand_eye_residuals(samples, &tool_from_camera)?;
    let rms_translation_mm = (residuals.iter().map(|r| r.translation_mm.powi(2)).sum::<f64>() / residuals.len() as f64).sqrt();
    let max_rotation_deg = residuals.iter().map(|r| r.rotation_deg).fold(0.0, f64::max);
    Ok(HandEyeCalibration { tool_from_camera, base_from_marker, residuals, rms_translation_mm, max_rotation_deg })
}

/// The mean `base_from_marker` over the samples for a given `tool_from_camera`, and each
/// sample's distance from it.
pub fn hand_eye_residuals(
    samples: &[HandEyeSample],
    tool_from_camera: &Isometry3<f64>,
) -> Result<(Isometry3<f64>, Vec<HandEyeResidual>), VisionError> {
    if samples.is_empty() {
        return Err(VisionError::TooFewSamples { needed: 1, got: 0 });
    }
    check_pose("tool_from_camera", tool_from_camera)?;
    let markers: Vec<Isometry3<f64>> = samples.iter().map(|s| s.base_from_tool * tool_from_camera * s.camera_from_marker).collect();
    let n = markers.len() as f64;
    let mean_t = markers.iter().fold(Vector3::zeros(), |acc, m| acc + m.translation.vector) / n;
    // The chordal mean: the rotation nearest to the mean of the rotation matrices.
    let sum = markers.iter().fold(Matrix3::zeros(), |acc, m| acc + m.rotation.to_rotation_matrix().into_inner());
    let mean_r = UnitQuaternion::from_rotation_matrix(&nearest_rotation(&sum));
    let mean = Isometry3::from_parts(Translation3::from(mean_t), mean_r);
    let residuals = markers
        .iter()
        .map(|m| HandEyeResidual {
            translation_mm: (m.translation.vector - mean_t).norm(),
            rotation_deg: m.rotation.angle_to(&mean_r).to_degrees(),
        })
        .collect();
    Ok((mean, residuals))
}

fn check_pose(what: &str, pose: &Isometry3<f64>) -> Result<(), VisionError> {
    let q = pose.rotation.coords;
    let t = pose.translation.vector;
    ensure_finite(what, &[q.x, q.y, q.z, q.w, t.x, t.y, t.z])?;
    if (q.norm() - 1.0).abs() > 1e-6 {
        return Err(VisionError::InvalidArgument(format!("{what}: the rotation is not a unit quaternion")));
    }
    Ok(())
}

/// Refuses sample sets whose tool rotations all share one axis (or do not rotate): then the
/// camera's offset along that axis cannot be observed, and OpenCV would return an arbitrary one.
fn check_motion(samples: &[HandEyeSample]) -> Result<(), VisionError> {
    let mut axes: Vec<Vector3<f64>> = Vec::new();
    for i in 0..samples.len() {
        for j in i + 1..samples.len() {
            let relative = samples[i].base_from_tool.rotation.inverse() * samples[j].base_from_tool.rotation;
            if let Some((axis, angle)) = relative.axis_angle() {
                if angle.to_degrees() >= MIN_MOTION_DEG {
                    axes.push(axis.into_inner());
                }
            }
        }
    }
    let min_sin = MIN_AXIS_ANGLE_DEG.to_radians().sin();
    let two_axes = axes.iter().enumerate().any(|(i, a)| axes[i + 1..].iter().any(|b| a.cross(b).norm() >= min_sin));
    if two_axes {
        Ok(())
    } else {
        Err(VisionError::Degenerate(format!(
            "the tool must rotate about at least two different axes (by {MIN_MOTION_DEG}° or more) between samples"
        )))
    }
}

/// The rotation nearest (in the Frobenius norm) to a 3 × 3 matrix.
fn nearest_rotation(m: &Matrix3<f64>) -> Rotation3<f64> {
    let svd = m.svd(true, true);
    match (svd.u, svd.v_t) {
        (Some(u), Some(v_t)) => {
            let d = (u * v_t).determinant().signum();
            let fix = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d));
            Rotation3::from_matrix_unchecked(u * fix * v_t)
        }
        // nalgebra computes both factors when asked; the identity only covers the impossible case.
        _ => Rotation3::identity(),
    }
}

fn rotation_mat(pose: &Isometry3<f64>) -> Result<Mat, VisionError> {
    let r = pose.rotation.to_rotation_matrix();
    let m = r.matrix();
    let rows = [[m[(0, 0)], m[(0, 1)], m[(0, 2)]], [m[(1, 0)], m[(1, 1)], m[(1, 2)]], [m[(2, 0)], m[(2, 1)], m[(2, 2)]]];
    Mat::from_slice_2d(&rows).map_err(VisionError::cv("building a rotation"))
}

fn translation_mat(pose: &Isometry3<f64>) -> Result<Mat, VisionError> {
    let t = pose.translation.vector;
    Mat::from_slice_2d(&[[t.x], [t.y], [t.z]]).map_err(VisionError::cv("building a translation"))
}

fn matrix3_from_mat(m: &Mat) -> Result<Matrix3<f64>, VisionError> {
    let mut as_f64 = Mat::default();
    m.convert_to(&mut as_f64, opencv::core::CV_64F, 1.0, 0.0).map_err(VisionError::cv("reading a rotation"))?;
    let flat = as_f64.reshape(1, 1).map_err(VisionError::cv("reading a rotation"))?;
    let d = flat.data_typed::<f64>().map_err(VisionError::cv("reading a rotation"))?;
    if d.len() != 9 {
        return Err(VisionError::OpenCv { context: "reading a rotation", message: format!("expected 9 values, got {}", d.len()) });
    }
    Ok(Matrix3::new(d[0], d[1], d[2], d[3], d[4], d[5], d[6], d[7], d[8]))
}
