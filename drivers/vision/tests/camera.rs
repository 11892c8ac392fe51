//! The camera model: its file, projection against OpenCV's, and undistortion.

mod common;

use labflow_vision::camera::CalibrationInfo;
use labflow_vision::opencv::core::{Mat, Point3d, Vector};
use labflow_vision::render::{ItemKind, RenderOptions, Renderer, Scene, SceneItem};
use labflow_vision::CvCamera;
use labflow_vision::{CameraModel, VisionError};
use nalgebra::{Point2, Point3};

#[test]
fn the_calibration_file_round_trips_bit_for_bit() {
    // Values that need all 17 significant digits to survive a text round trip.
    let camera = CameraModel {
        width: 1920,
        height: 1080,
        fx: 1400.123456789012_3,
        fy: 1398.987654321098_7,
        cx: 957.333333333333_3,
        cy: 543.1 + 1e-13,
        k1: -0.12 - 1e-17,
        k2: 0.090000000000000_01,
        p1: 6.0e-4 / 7.0,
        p2: -1.0 / 3.0e4,
        k3: 1e-300,
    };
    let info = CalibrationInfo { rms_px: 0.1 / 3.0, views: 12 };
    let text = camera.to_toml_with(Some(&info)).unwrap();
    let (back, back_info) = CameraModel::from_toml_with_info(&text).unwrap();
    let bits = |c: &CameraModel| [c.fx, c.fy, c.cx, c.cy, c.k1, c.k2, c.p1, c.p2, c.k3].map(f64::to_bits);
    assert_eq!(bits(&back), bits(&camera));
    assert_eq!((back.width, back.height), (1920, 1080));
    assert_eq!(back_info.unwrap().rms_px.to_bits(), info.rms_px.to_bits());
    assert_eq!(back_info.unwrap().views, 12);

    let dir = std::env::temp_dir().join(format!("labflow-vision-camera-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("wrist.toml");
    camera.save(&path).unwrap();
    assert_eq!(bits(&CameraModel::load(&path).unwrap()), bits(&camera));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_file_layout_is_the_documented_one() {
    let text = "[camera]\nwidth = 640\nheight = 480\n\n[intrinsics]\nfx = 500\nfy = 501.5\ncx = 319.5\ncy = 239.5\n\n\
                [distortion]\nk1 = -0.1\nk2 = 0.01\np1 = 0.0\np2 = 0.0\nk3 = 0.0\n";
    let camera = CameraModel::from_toml(text).unwrap();
    assert_eq!(camera, CameraModel { k1: -0.1, k2: 0.01, ..CameraModel::pinhole(640, 480, 500.0, 501.5, 319.5, 239.5) });
}

#[test]
fn bad_calibration_files_are_typed_errors() {
    let good = common::camera().to_toml().unwrap();
    let cases = [
        ("garbage", "this is [not toml".to_string()),
        ("a missing field", good.replace("fy = 1398.5\n", "")),
        ("an unknown field", good.replace("[distortion]\n", "[distortion]\nk4 = 0.1\n")),
        ("a string for a number", good.replace("fx = 1400.0", "fx = \"1400\"")),
        ("a negative size", good.replace("width = 1920", "width = -1")),
    ];
    for (what, text) in cases {
        assert!(matches!(CameraModel::from_toml(&text), Err(VisionError::Parse { .. })), "{what} should be a parse error");
    }
    let invalid = [
        ("a zero focal length", good.replace("fx = 1400.0", "fx = 0.0")),
        ("a NaN coefficient", good.replace("k2 = 0.09", "k2 = nan")),
        ("an infinite principal point", good.replace("cx = 957.3", "cx = inf")),
        ("no pixels", good.replace("height = 1080", "height = 0")),
    ];
    for (what, text) in invalid {
        assert!(matches!(CameraModel::from_toml(&text), Err(VisionError::InvalidCamera(_))), "{what} should be an invalid camera");
    }
    let missing = std::env::temp_dir().join("labflow-vision-no-such-calibration.toml");
    assert!(matches!(CameraModel::load(&missing), Err(VisionError::Io { .. })));
    // A model that cannot describe a camera is refused when written, too.
    let nan = CameraModel { fx: f64::NAN, ..common::camera() };
    assert!(matches!(nan.to_toml(), Err(VisionError::InvalidCamera(_))));
}

#[test]
fn projection_matches_opencv() {
    let camera = CameraModel { k3: -0.02, ..common::camera() };
    let points: Vec<Point3<f64>> =
        (0..50).map(|i| Point3::new(-300.0 + 13.0 * i as f64, -200.0 + 7.5 * i as f64, 400.0 + 11.0 * i as f64)).collect();
    let object: Vector<Point3d> = points.iter().map(|p| Point3d::new(p.x, p.y, p.z)).collect();
    let zero = Mat::from_slice_2d(&[[0.0f64], [0.0], [0.0]]).unwrap();
    let mut projected: Vector<labflow_vision::opencv::core::Point2d> = Vector::new();
    labflow_vision::opencv::calib3d::project_points(
        &object,
        &zero,
        &zero,
        &camera.cv_camera_matrix().unwrap(),
        &camera.cv_distortion().unwrap(),
        &mut projected,
        &mut labflow_vision::opencv::core::no_array(),
        0.0,
    )
    .unwrap();
    for (p, cv) in points.iter().zip(projected.iter()) {
        let ours = camera.project(p).unwrap();
        assert!((ours.x - cv.x).abs() < 1e-9 && (ours.y - cv.y).abs() < 1e-9, "{ours:?} vs OpenCV {cv:?}");
    }
}

#[test]
fn undistortion_inverts_projection() {
    let camera = common::camera();
    let mut worst: f64 = 0.0;
    // Normalized points covering the whole 1920 × 1080 image and beyond its corners.
    for i in -10..=10 {
        for j in -6..=6 {
            let n = Point2::new(0.075 * f64::from(i), 0.075 * f64::from(j));
            let pixel = camera.project(&Point3::new(n.x * 800.0, n.y * 800.0, 800.0)).unwrap();
            let back = camera.undistort_normalized(&pixel).unwrap();
            worst = worst.max((back - n).norm());
            let undistorted = camera.undistort_pixel(&pixel).unwrap();
            let expected = Point2::new(camera.fx * n.x + camera.cx, camera.fy * n.y + camera.cy);
            assert!((undistorted - expected).norm() < 1e-6, "undistorted pixel {undistorted:?} vs {expected:?}");
            let ray = camera.ray(&pixel).unwrap();
            assert!((ray.x / ray.z - n.x).abs() < 1e-9 && (ray.y / ray.z - n.y).abs() < 1e-9);
            assert!((camera.distort_pixel(&undistorted) - pixel).norm() < 1e-6);
        }
    }
    assert!(worst < 1e-6, "worst normalized error {worst}");
}

#[test]
fn points_behind_the_camera_and_nan_are_errors() {
    let camera = common::camera();
    assert!(matches!(camera.project(&Point3::new(0.0, 0.0, -10.0)), Err(VisionError::Projection(_))));
    assert!(matches!(camera.project(&Point3::new(f64::NAN, 0.0, 10.0)), Err(VisionError::NotFinite(_))));
    assert!(matches!(camera.undistort_pixel(&Point2::new(f64::INFINITY, 3.0)), Err(VisionError::NotFinite(_))));
}

#[test]
fn undistorting_an_image_straightens_it() {
    // A chessboard seen through the lens: after undistorting the image, its corners must lie where
    // an ideal pinhole camera with the same K sees them.
    let camera = common::camera();
    let pose = common::facing(-60.0, 30.0, 700.0, 10.0, -15.0, 5.0);
    let scene = Scene {
        items: vec![SceneItem { camera_from_item: pose, kind: ItemKind::Chessboard { inner_cols: 9, inner_rows: 6, square_mm: 40.0 } }],
    };
    let image = Renderer::new(&camera).unwrap().render(&scene, &RenderOptions::default()).unwrap();
    let straight = camera.undistort_image(&image).unwrap();
    let board = labflow_vision::calibrate::ChessboardSpec { inner_cols: 9, inner_rows: 6, square_mm: 40.0 };
    let corners = labflow_vision::calibrate::find_chessboard(&straight, &board).unwrap().expect("the board is visible");
    // The board's inner corners in the item frame, row by row from the top-left, in either of the
    // two orders the finder may report.
    let expected: Vec<Point2<f64>> = (0..6)
        .flat_map(|r| (0..9).map(move |c| (c, r)))
        .map(|(c, r)| {
            let p = pose * Point3::new((f64::from(c) - 4.0) * 40.0, (2.5 - f64::from(r)) * 40.0, 0.0);
            camera.project_undistorted(&p).unwrap()
        })
        .collect();
    let forward = corners.iter().zip(&expected).map(|(a, b)| (a - b).norm()).fold(0.0, f64::max);
    let backward = corners.iter().rev().zip(&expected).map(|(a, b)| (a - b).norm()).fold(0.0, f64::max);
    let worst = forward.min(backward);
    assert!(worst < 0.5, "corners of the undistorted image are up to {worst} px from the pinhole projection");
    // Without undistortion the same corners are several pixels off, so the check above is not
    // satisfied by chance.
    let raw = labflow_vision::calibrate::find_chessboard(&image, &board).unwrap().expect("the board is visible");
    let raw_forward = raw.iter().zip(&expected).map(|(a, b)| (a - b).norm()).fold(0.0, f64::max);
    let raw_backward = raw.iter().rev().zip(&expected).map(|(a, b)| (a - b).norm()).fold(0.0, f64::max);
    assert!(raw_forward.min(raw_backward) > 3.0);
    assert!(matches!(camera.undistort_image(&Mat::default()), Err(VisionError::EmptyImage)));
}
