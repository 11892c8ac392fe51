//! Shared fixtures: a realistic camera and poses built from readable angles.

#![allow(dead_code)]

use labflow_drivers::pose::rotation_from_rpy;
use labflow_drivers::units::Degrees;
use labflow_vision::CameraModel;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

/// A 1920 × 1080 camera with a 1400 px focal length (about 69° across) and the mild barrel
/// distortion of an ordinary machine-vision lens.
pub fn camera() -> CameraModel {
    CameraModel {
        width: 1920,
        height: 1080,
        fx: 1400.0,
        fy: 1398.5,
        cx: 957.3,
        cy: 543.1,
        k1: -0.12,
        k2: 0.09,
        p1: 0.0006,
        p2: -0.0004,
        k3: 0.0,
    }
}

/// The pose of a sticker at (x, y, z) mm in the camera frame that faces the camera and is then
/// tilted by `roll`, `pitch`, `yaw` degrees about its own x, y and z axes.
pub fn facing(x: f64, y: f64, z: f64, roll: f64, pitch: f64, yaw: f64) -> Isometry3<f64> {
    // Facing the camera: the item's z axis points back at it, its y axis up in the image.
    let face = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
    let tilt = rotation_from_rpy(Degrees::new(roll), Degrees::new(pitch), Degrees::new(yaw));
    Isometry3::from_parts(Translation3::new(x, y, z), face * tilt)
}

/// Translation (mm) and rotation (degrees) between two poses.
pub fn pose_error(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    let d = a.inverse() * b;
    ((a.translation.vector - b.translation.vector).norm(), d.rotation.angle().to_degrees())
}
