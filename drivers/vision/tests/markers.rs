//! Marker poses from rendered frames against the poses they were rendered at.

mod common;

use labflow_vision::markers::{marker_object_points, marker_pose, Dictionary, MarkerDetector, DICTIONARY_NAMES};
use labflow_vision::opencv::core::{Mat, Scalar, CV_32FC1, CV_8UC1};
use labflow_vision::render::{ItemKind, RenderOptions, Renderer, Scene, SceneItem};
use labflow_vision::VisionError;
use nalgebra::Point2;

fn marker(dictionary: &str, id: u32, pose: nalgebra::Isometry3<f64>) -> SceneItem {
    SceneItem { camera_from_item: pose, kind: ItemKind::Marker { dictionary: dictionary.to_string(), id, size_mm: 70.0 } }
}

/// Poses about half a metre away, facing the camera and tilted by up to 40°, spread over the
/// image (including its distorted outer parts).
fn poses() -> Vec<nalgebra::Isometry3<f64>> {
    vec![
        common::facing(0.0, 0.0, 500.0, 0.0, 0.0, 0.0),
        common::facing(35.0, -20.0, 480.0, 20.0, -15.0, 10.0),
        common::facing(-150.0, 80.0, 520.0, -30.0, 25.0, -35.0),
        common::facing(180.0, 120.0, 500.0, 40.0, 0.0, 60.0),
        common::facing(-200.0, -110.0, 550.0, 0.0, -40.0, 170.0),
        common::facing(250.0, -60.0, 450.0, 28.0, 28.0, -100.0),
    ]
}

#[test]
fn poses_are_recovered_within_a_millimetre_and_half_a_degree() {
    let camera = common::camera();
    let renderer = Renderer::new(&camera).unwrap();
    // A little sensor noise and optical blur, as a real frame has.
    let options = RenderOptions { noise_sigma: 1.5, blur_sigma: 0.6, seed: 7, ..RenderOptions::default() };
    for dictionary in ["4x4_50", "6x6_250", "apriltag_36h11"] {
        let detector = MarkerDetector::new(dictionary).unwrap();
        for (i, pose) in poses().into_iter().enumerate() {
            let id = 3 + 2 * i as u32;
            let frame = renderer.render(&Scene { items: vec![marker(dictionary, id, pose)] }, &options).unwrap();
            let found = detector.detect_with_pose(&frame, &camera, 70.0).unwrap();
            assert_eq!(found.len(), 1, "{dictionary}, pose {i}: {found:?}");
            assert_eq!(found[0].id, id);
            let (dt, dr) = common::pose_error(&pose, &found[0].camera_from_marker);
            assert!(dt < 1.0 && dr < 0.5, "{dictionary}, pose {i}: off by {dt:.3} mm and {dr:.3}°");
            assert!(found[0].reprojection_error.get() < 0.5, "{dictionary}, pose {i}: reprojection {}", found[0].reprojection_error);
        }
    }
}

#[test]
fn several_markers_in_one_frame_each_get_their_own_pose() {
    let camera = common::camera();
    // The same tilts as above, moved apart on a grid so that no two stickers overlap.
    let items: Vec<SceneItem> = poses()
        .into_iter()
        .enumerate()
        .map(|(i, p)| {
            let mut p = p;
            p.translation.x = -250.0 + 250.0 * (i % 3) as f64;
            p.translation.y = if i < 3 { -120.0 } else { 120.0 };
            marker("4x4_50", 10 + i as u32, p)
        })
        .collect();
    let frame = Renderer::new(&camera).unwrap().render(&Scene { items: items.clone() }, &RenderOptions::default()).unwrap();
    let found = MarkerDetector::new("4x4_50").unwrap().detect_with_pose(&frame, &camera, 70.0).unwrap();
    assert_eq!(found.iter().map(|d| d.id).collect::<Vec<_>>(), vec![10, 11, 12, 13, 14, 15]);
    for d in &found {
        let (dt, dr) = common::pose_error(&items[(d.id - 10) as usize].camera_from_item, &d.camera_from_marker);
        assert!(dt < 1.0 && dr < 0.5, "marker {}: off by {dt:.3} mm and {dr:.3}°", d.id);
    }
    // Markers of another dictionary are not reported as these.
    assert!(MarkerDetector::new("apriltag_36h11").unwrap().detect(&frame).unwrap().is_empty());
}

#[test]
fn a_dim_noisy_blurred_frame_still_gives_poses() {
    // Under-exposed (half the light, contrast from 40 to 167 grey levels), with four times the
    // noise and a soft focus.
    let camera = common::camera();
    let options = RenderOptions { gain: 0.5, brightness: 40.0, noise_sigma: 4.0, blur_sigma: 1.2, seed: 5, ..RenderOptions::default() };
    let renderer = Renderer::new(&camera).unwrap();
    let detector = MarkerDetector::new("4x4_50").unwrap();
    for (i, pose) in poses().into_iter().enumerate() {
        let frame = renderer.render(&Scene { items: vec![marker("4x4_50", 20 + i as u32, pose)] }, &options).unwrap();
        let found = detector.detect_with_pose(&frame, &camera, 70.0).unwrap();
        assert_eq!(found.len(), 1, "pose {i}");
        let (dt, dr) = common::pose_error(&pose, &found[0].camera_from_marker);
        assert!(dt < 2.0 && dr < 1.0, "pose {i}: off by {dt:.3} mm and {dr:.3}°");
    }
}

#[test]
fn a_small_marker_alone_is_found_at_full_resolution() {
    // 15 mm at 0.6 m is about 35 px across: too small for the half-size search, so this exercises
    // the full-size fallback.
    let camera = common::camera();
    let pose = common::facing(40.0, 30.0, 600.0, 10.0, 10.0, 0.0);
    let item = SceneItem { camera_from_item: pose, kind: ItemKind::Marker { dictionary: "4x4_50".into(), id: 9, size_mm: 15.0 } };
    let frame = Renderer::new(&camera).unwrap().render(&Scene { items: vec![item] }, &RenderOptions::default()).unwrap();
    let found = MarkerDetector::new("4x4_50").unwrap().detect_with_pose(&frame, &camera, 15.0).unwrap();
    assert_eq!(found.len(), 1);
    let (dt, dr) = common::pose_error(&pose, &found[0].camera_from_marker);
    // A 35 px marker gives a coarser pose; these bounds scale the 70 mm ones by the size ratio.
    assert!(dt < 5.0 && dr < 3.0, "off by {dt:.3} mm and {dr:.3}°");
}

#[test]
fn every_dictionary_name_of_the_language_is_known() {
    for name in DICTIONARY_NAMES {
        let d = Dictionary::new(name).unwrap();
        assert!(d.count() >= 30, "{name} has {} markers", d.count());
    }
    assert_eq!(Dictionary::new("4x4_50").unwrap().count(), 50);
    assert_eq!(Dictionary::new("7x7_1000").unwrap().count(), 1000);
    assert_eq!(Dictionary::new("apriltag_36h11").unwrap().count(), 587);
    // OpenCV's own spelling is accepted too.
    assert_eq!(Dictionary::new("DICT_6X6_250").unwrap().count(), 250);
}

#[test]
fn bad_input_is_a_typed_error() {
    let camera = common::camera();
    assert!(matches!(MarkerDetector::new("5x5_51"), Err(VisionError::UnknownDictionary(_))));
    assert!(matches!(Dictionary::new("4x4_50").unwrap().draw(50, 100), Err(VisionError::MarkerIdOutOfRange { id: 50, count: 50, .. })));
    let detector = MarkerDetector::new("4x4_50").unwrap();
    assert!(matches!(detector.detect(&Mat::default()), Err(VisionError::EmptyImage)));
    let float_image = Mat::new_rows_cols_with_default(100, 100, CV_32FC1, Scalar::all(0.5)).unwrap();
    assert!(matches!(detector.detect(&float_image), Err(VisionError::BadImage(_))));
    let blank = Mat::new_rows_cols_with_default(1080, 1920, CV_8UC1, Scalar::all(128.0)).unwrap();
    assert!(detector.detect_with_pose(&blank, &camera, 70.0).unwrap().is_empty());
    for size in [0.0, -70.0, f64::NAN, f64::INFINITY] {
        assert!(detector.detect_with_pose(&blank, &camera, size).is_err(), "size {size} should be refused");
    }
    let corners = [Point2::new(900.0, 500.0), Point2::new(1000.0, 500.0), Point2::new(1000.0, f64::NAN), Point2::new(900.0, 600.0)];
    assert!(matches!(marker_pose(&camera, 7, &corners, 70.0), Err(VisionError::NotFinite(_))));
}

#[test]
fn a_marker_pose_from_exact_corners_is_the_pose_they_were_projected_from() {
    // The corners of a 70 mm marker projected (with the lens distortion) from a known tilted
    // pose: the pose comes back, under the id it was asked for, with no reprojection error to
    // speak of.
    let camera = common::camera();
    let truth = common::facing(60.0, -40.0, 480.0, 15.0, -10.0, 30.0);
    let corners = marker_object_points(70.0).map(|p| camera.project(&(truth * p)).unwrap());
    let detection = marker_pose(&camera, 7, &corners, 70.0).unwrap();
    assert_eq!(detection.id, 7);
    let (dt, dr) = common::pose_error(&truth, &detection.camera_from_marker);
    assert!(dt < 1e-3 && dr < 1e-3, "off by {dt} mm and {dr}°");
    assert!(detection.reprojection_error.get() < 1e-6, "{:?}", detection.reprojection_error);
}
