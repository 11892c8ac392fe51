//! Chessboard calibration on rendered views of a camera whose intrinsics are known.

mod common;

use labflow_vision::calibrate::{calibrate, calibrate_files, find_chessboard, CalibrationOptions, ChessboardSpec};
use labflow_vision::opencv::core::{Mat, Scalar, Vector, CV_8UC1};
use labflow_vision::render::{ItemKind, RenderOptions, Renderer, Scene, SceneItem};
use labflow_vision::{CameraModel, VisionError};

/// Twelve views of a 9 × 6 board of 25 mm squares, 0.45 to 0.7 m away, tilted by up to 35° and
/// spread over the frame so the corners see the distortion.
fn views(camera: &CameraModel, count: usize) -> Vec<Mat> {
    let poses = [
        (0.0, 0.0, 550.0, 0.0, 0.0, 0.0),
        (-120.0, -70.0, 500.0, 20.0, -15.0, 5.0),
        (130.0, -60.0, 520.0, -15.0, 25.0, -8.0),
        (-140.0, 80.0, 560.0, -25.0, -20.0, 10.0),
        (140.0, 75.0, 540.0, 25.0, 20.0, -12.0),
        (0.0, -110.0, 600.0, 35.0, 0.0, 0.0),
        (0.0, 110.0, 600.0, -35.0, 0.0, 3.0),
        (-170.0, 0.0, 620.0, 0.0, 35.0, 0.0),
        (170.0, 0.0, 620.0, 0.0, -35.0, 0.0),
        (-60.0, 20.0, 450.0, 10.0, 10.0, 30.0),
        (80.0, -30.0, 700.0, -10.0, -10.0, -25.0),
        (220.0, 120.0, 680.0, 15.0, -25.0, 15.0),
    ];
    let renderer = Renderer::new(camera).expect("a valid camera");
    poses
        .iter()
        .take(count)
        .enumerate()
        .map(|(i, &(x, y, z, roll, pitch, yaw))| {
            let item = SceneItem {
                camera_from_item: common::facing(x, y, z, roll, pitch, yaw),
                kind: ItemKind::Chessboard { inner_cols: 9, inner_rows: 6, square_mm: 25.0 },
            };
            let options = RenderOptions { noise_sigma: 1.5, blur_sigma: 0.5, seed: i as u64, ..RenderOptions::default() };
            renderer.render(&Scene { items: vec![item] }, &options).expect("the view renders")
        })
        .collect()
}

#[test]
fn rendered_views_recover_the_intrinsics() {
    let camera = common::camera();
    let images = views(&camera, 12);
    let result = calibrate(&images, &CalibrationOptions::default()).unwrap();
    assert_eq!(result.views_used(), 12, "{:?}", result.found);
    let m = &result.model;
    for (name, got, want) in [("fx", m.fx, camera.fx), ("fy", m.fy, camera.fy), ("cx", m.cx, camera.cx), ("cy", m.cy, camera.cy)] {
        assert!((got - want).abs() < 0.01 * want, "{name} = {got}, expected {want} within 1 %");
    }
    assert!(result.rms_px < 0.5, "RMS {} px", result.rms_px);
    assert!((m.k1 - camera.k1).abs() < 0.03, "k1 = {}", m.k1);
    assert_eq!((m.width, m.height), (1920, 1080));
    assert_eq!(result.per_view_rms_px.len(), 12);
    assert!(result.per_view_rms_px.iter().all(|&r| r < 0.5));
    // The model reprojects the views as well as the RMS says, which a wrong model would not.
    let overall = (result.per_view_rms_px.iter().map(|r| r * r).sum::<f64>() / 12.0).sqrt();
    assert!((overall - result.rms_px).abs() < 0.05, "per-view {overall} vs overall {}", result.rms_px);

    // The file written for the calibration carries its quality.
    let dir = std::env::temp_dir().join(format!("labflow-vision-calibration-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("wrist.toml");
    result.save(&path).unwrap();
    let (back, info) = CameraModel::from_toml_with_info(&std::fs::read_to_string(&path).unwrap()).unwrap();
    assert_eq!(back, result.model);
    assert_eq!(info.unwrap().views, 12);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn too_few_views_with_the_board_is_a_typed_error() {
    let camera = common::camera();
    let mut images = views(&camera, 2);
    for _ in 0..3 {
        images.push(Mat::new_rows_cols_with_default(1080, 1920, CV_8UC1, Scalar::all(128.0)).unwrap());
    }
    match calibrate(&images, &CalibrationOptions::default()) {
        Err(VisionError::TooFewViews { needed: 3, found: 2, total: 5 }) => {}
        other => panic!("expected too few views, got {other:?}"),
    }
    assert!(matches!(calibrate(&[], &CalibrationOptions::default()), Err(VisionError::TooFewViews { found: 0, total: 0, .. })));
    // A board with other dimensions than the one printed is not found at all.
    let other =
        CalibrationOptions { board: ChessboardSpec { inner_cols: 7, inner_rows: 5, square_mm: 25.0 }, ..CalibrationOptions::default() };
    assert!(find_chessboard(&images[0], &other.board).unwrap().is_none());
}

#[test]
fn bad_images_and_files_are_typed_errors() {
    let camera = common::camera();
    let mut images = views(&camera, 4);
    images.push(Mat::new_rows_cols_with_default(480, 640, CV_8UC1, Scalar::all(128.0)).unwrap());
    assert!(matches!(calibrate(&images, &CalibrationOptions::default()), Err(VisionError::BadImage(_))));
    assert!(matches!(find_chessboard(&Mat::default(), &ChessboardSpec::default()), Err(VisionError::EmptyImage)));
    let bad_board = ChessboardSpec { square_mm: f64::NAN, ..ChessboardSpec::default() };
    assert!(matches!(find_chessboard(&images[0], &bad_board), Err(VisionError::NotFinite(_))));

    let dir = std::env::temp_dir().join(format!("labflow-vision-calibration-files-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut paths = Vec::new();
    for (i, image) in images.iter().take(4).enumerate() {
        let path = dir.join(format!("view-{i}.png"));
        labflow_vision::opencv::imgcodecs::imwrite(path.to_str().unwrap(), image, &Vector::new()).unwrap();
        paths.push(path);
    }
    let from_files = calibrate_files(&paths, &CalibrationOptions::default()).unwrap();
    assert_eq!(from_files.views_used(), 4);
    let garbage = dir.join("not-an-image.png");
    std::fs::write(&garbage, b"this is not a PNG").unwrap();
    let mut with_garbage = paths.clone();
    with_garbage.push(garbage);
    assert!(matches!(calibrate_files(&with_garbage, &CalibrationOptions::default()), Err(VisionError::Io { .. })));
    let mut with_missing = paths.clone();
    with_missing.push(dir.join("missing.png"));
    assert!(matches!(calibrate_files(&with_missing, &CalibrationOptions::default()), Err(VisionError::Io { .. })));
    std::fs::remove_dir_all(&dir).unwrap();
}
