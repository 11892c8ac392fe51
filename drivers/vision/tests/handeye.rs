//! Eye-in-hand calibration on poses generated from a known camera → tool transform.

mod common;

use labflow_drivers::pose::rotation_from_rpy;
use labflow_drivers::units::Degrees;
use labflow_vision::handeye::{calibrate_eye_in_hand, hand_eye_residuals, HandEyeMethod, HandEyeSample};
use labflow_vision::VisionError;
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn deg(angle: f64) -> Degrees {
    Degrees::new(angle)
}

/// The camera 60 mm in front of the flange and 35 mm off its axis, looking along the tool's z
/// axis with a small mounting error.
fn tool_from_camera() -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::new(35.0, -12.0, 60.0), rotation_from_rpy(deg(1.7), deg(-1.1), deg(91.7)))
}

/// A marker on the table in front of the robot.
fn base_from_marker() -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::new(450.0, 80.0, 5.0), rotation_from_rpy(deg(0.0), deg(0.0), deg(23.0)))
}

/// Tool poses above the marker looking down at it from varied angles, and what the camera sees
/// from each: camera_from_marker = (base_from_tool · tool_from_camera)⁻¹ · base_from_marker.
fn samples(count: usize, seed: u64) -> Vec<HandEyeSample> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let down = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
    (0..count)
        .map(|_| {
            let tilt = rotation_from_rpy(
                deg(rng.random_range(-28.0..28.0)),
                deg(rng.random_range(-28.0..28.0)),
                deg(rng.random_range(-180.0..180.0)),
            );
            let position = Vector3::new(rng.random_range(350.0..550.0), rng.random_range(-20.0..180.0), rng.random_range(300.0..450.0));
            let base_from_tool = Isometry3::from_parts(Translation3::from(position), down * tilt);
            let camera_from_marker = (base_from_tool * tool_from_camera()).inverse() * base_from_marker();
            HandEyeSample { base_from_tool, camera_from_marker }
        })
        .collect()
}

#[test]
fn exact_samples_recover_the_transform() {
    for method in [HandEyeMethod::Tsai, HandEyeMethod::Park] {
        let result = calibrate_eye_in_hand(&samples(12, 1), method).unwrap();
        let (dt, dr) = common::pose_error(&tool_from_camera(), &result.tool_from_camera);
        assert!(dt < 0.5 && dr < 0.1, "{method:?}: off by {dt:.4} mm and {dr:.4}°");
        let (mt, mr) = common::pose_error(&base_from_marker(), &result.base_from_marker);
        assert!(mt < 0.5 && mr < 0.1, "{method:?}: marker off by {mt:.4} mm and {mr:.4}°");
        assert_eq!(result.residuals.len(), 12);
        for r in &result.residuals {
            assert!(r.translation_mm < 1e-3 && r.rotation_deg < 1e-4, "{method:?}: residual {r:?} on exact data");
        }
    }
}

#[test]
fn residuals_measure_a_wrong_transform() {
    // The residual computation itself, against a transform off by 5 mm: every sample then sees
    // the marker somewhere else, and the spread is millimetres.
    let data = samples(10, 2);
    let (_, exact) = hand_eye_residuals(&data, &tool_from_camera()).unwrap();
    assert!(exact.iter().all(|r| r.translation_mm < 1e-9));
    let wrong = Isometry3::from_parts(Translation3::new(5.0, 0.0, 0.0), UnitQuaternion::identity()) * tool_from_camera();
    let (_, off) = hand_eye_residuals(&data, &wrong).unwrap();
    let rms = (off.iter().map(|r| r.translation_mm.powi(2)).sum::<f64>() / off.len() as f64).sqrt();
    assert!(rms > 1.0 && rms < 10.0, "RMS {rms} mm");
}

#[test]
fn noisy_samples_stay_close() {
    // 0.3 mm and 0.05° of noise on each marker observation, as a good marker pose has.
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let noisy: Vec<HandEyeSample> = samples(20, 3)
        .into_iter()
        .map(|s| {
            let dt = Vector3::new(rng.random_range(-0.3..0.3), rng.random_range(-0.3..0.3), rng.random_range(-0.3..0.3));
            let dr = UnitQuaternion::from_scaled_axis(Vector3::new(
                rng.random_range(-0.05f64..0.05).to_radians(),
                rng.random_range(-0.05f64..0.05).to_radians(),
                rng.random_range(-0.05f64..0.05).to_radians(),
            ));
            HandEyeSample { camera_from_marker: Isometry3::from_parts(Translation3::from(dt), dr) * s.camera_from_marker, ..s }
        })
        .collect();
    let result = calibrate_eye_in_hand(&noisy, HandEyeMethod::Park).unwrap();
    let (dt, dr) = common::pose_error(&tool_from_camera(), &result.tool_from_camera);
    assert!(dt < 1.5 && dr < 0.2, "off by {dt:.3} mm and {dr:.3}°");
    assert!(result.rms_translation_mm > 0.05 && result.rms_translation_mm < 3.0, "RMS {}", result.rms_translation_mm);
}

#[test]
fn bad_samples_are_typed_errors() {
    let good = samples(6, 4);
    assert!(matches!(calibrate_eye_in_hand(&good[..2], HandEyeMethod::Park), Err(VisionError::TooFewSamples { needed: 3, got: 2 })));
    let mut nan = good.clone();
    nan[3].base_from_tool.translation.vector.y = f64::NAN;
    assert!(matches!(calibrate_eye_in_hand(&nan, HandEyeMethod::Park), Err(VisionError::NotFinite(_))));
    let mut not_unit = good.clone();
    not_unit[1].camera_from_marker.rotation = UnitQuaternion::new_unchecked(Quaternion::new(2.0, 0.0, 0.0, 0.0));
    assert!(matches!(calibrate_eye_in_hand(&not_unit, HandEyeMethod::Park), Err(VisionError::InvalidArgument(_))));
    // Rotating only about the vertical axis leaves the camera's height on the tool unobservable.
    let flat: Vec<HandEyeSample> = (0..6)
        .map(|i| {
            let base_from_tool = Isometry3::from_parts(
                Translation3::new(400.0 + 10.0 * f64::from(i), 50.0, 350.0),
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.5 * f64::from(i)),
            );
            HandEyeSample { base_from_tool, camera_from_marker: (base_from_tool * tool_from_camera()).inverse() * base_from_marker() }
        })
        .collect();
    assert!(matches!(calibrate_eye_in_hand(&flat, HandEyeMethod::Tsai), Err(VisionError::Degenerate(_))));
    assert!(matches!(hand_eye_residuals(&[], &tool_from_camera()), Err(VisionError::TooFewSamples { .. })));
}
