//! QR stickers rendered with known text and positions, read back.

mod common;

use labflow_drivers::DriverError;
use labflow_vision::opencv::core::{Mat, Rect, Scalar, CV_8UC1};
use labflow_vision::opencv::prelude::*;
use labflow_vision::qr::{QrOptions, QrReader, QrSource};
use labflow_vision::render::{ItemKind, RenderOptions, Renderer, Scene, SceneItem};
use labflow_vision::{VisionError, VisionPipeline};
use nalgebra::{Isometry3, Point2, Point3};

/// Stickers spread over the frame of a camera 0.4 m above a table, with labels of different
/// lengths (so different QR versions) and tilts of up to 15°.
fn stickers() -> Vec<(String, Isometry3<f64>, f64)> {
    vec![
        ("bin-A".to_string(), common::facing(-220.0, -110.0, 400.0, 0.0, 0.0, 0.0), 30.0),
        ("sample 0042 / plate 7".to_string(), common::facing(10.0, -120.0, 420.0, 8.0, -5.0, 30.0), 35.0),
        ("https://example.org/labflow/item/123456".to_string(), common::facing(230.0, 60.0, 390.0, -10.0, 12.0, 75.0), 45.0),
        ("B".to_string(), common::facing(-150.0, 110.0, 410.0, 15.0, 0.0, -140.0), 25.0),
        ("bin-C".to_string(), common::facing(60.0, 100.0, 400.0, 0.0, 0.0, 200.0), 30.0),
    ]
}

fn scene(stickers: &[(String, Isometry3<f64>, f64)]) -> Scene {
    Scene {
        items: stickers
            .iter()
            .map(|(text, pose, size)| SceneItem { camera_from_item: *pose, kind: ItemKind::Qr { text: text.clone(), size_mm: *size } })
            .collect(),
    }
}

/// The sticker's corners as the camera sees them (distorted pixels), in the order the reader
/// reports them: top-left, top-right, bottom-right, bottom-left as printed.
fn true_corners(camera: &labflow_vision::CameraModel, pose: &Isometry3<f64>, size: f64) -> [Point2<f64>; 4] {
    let h = size / 2.0;
    [(-h, h), (h, h), (h, -h), (-h, -h)]
        .map(|(x, y)| camera.project(&(pose * Point3::new(x, y, 0.0))).expect("the sticker is in front of the camera"))
}

#[test]
fn every_sticker_is_decoded_at_its_place() {
    let camera = common::camera();
    let stickers = stickers();
    let options = RenderOptions { noise_sigma: 2.0, blur_sigma: 0.7, seed: 3, ..RenderOptions::default() };
    let frame = Renderer::new(&camera).unwrap().render(&scene(&stickers), &options).unwrap();
    let mut reader = QrReader::new(QrOptions::default()).unwrap().with_camera(camera).unwrap();
    let scan = reader.read(&frame).unwrap();
    assert!(scan.unreadable.is_empty() && scan.unlocated.is_empty(), "{scan:?}");
    assert_eq!(scan.codes.len(), stickers.len(), "{scan:?}");
    for (text, pose, size) in &stickers {
        let code = scan.codes.iter().find(|c| &c.text == text).unwrap_or_else(|| panic!("`{text}` was not read"));
        assert_eq!(code.source, QrSource::FinderPatterns);
        let truth = true_corners(&camera, pose, *size);
        for (found, expected) in code.corners.iter().zip(&truth) {
            assert!((found - expected).norm() < 1.0, "`{text}`: corner {found:?} is not at {expected:?}");
        }
    }
}

#[test]
fn the_pipeline_reports_undistorted_corners_and_their_centroid() {
    // What the sorting workflow picks at: the centroid of the undistorted corners, which for a
    // sticker facing the camera lies on the projection of the sticker's centre.
    let camera = common::camera();
    let stickers = stickers();
    let frame = Renderer::new(&camera).unwrap().render(&scene(&stickers), &RenderOptions::default()).unwrap();
    let pipeline = VisionPipeline::new(camera, QrOptions::default()).unwrap();
    let found = pipeline.qr(&frame).unwrap();
    assert_eq!(found.len(), stickers.len());
    let mut face_on = 0;
    for (text, pose, size) in &stickers {
        let d = found.iter().find(|d| &d.text == text).unwrap();
        let h = size / 2.0;
        let ideal =
            [(-h, h), (h, h), (h, -h), (-h, -h)].map(|(x, y)| camera.project_undistorted(&(pose * Point3::new(x, y, 0.0))).unwrap());
        for (c, e) in d.corners.iter().zip(&ideal) {
            assert!((c - e).norm() < 1.0, "`{text}`: undistorted corner {c:?} is not at {e:?}");
        }
        let mean = Point2::from(d.corners.iter().fold(nalgebra::Vector2::zeros(), |a, c| a + c.coords) / 4.0);
        assert!((d.centroid - mean).norm() < 1e-9);
        let ideal_mean = Point2::from(ideal.iter().fold(nalgebra::Vector2::zeros(), |a, c| a + c.coords) / 4.0);
        assert!((d.centroid - ideal_mean).norm() < 0.75, "`{text}`: centroid {:?} vs {ideal_mean:?}", d.centroid);
        // The diagonals of the corners meet at the image of the sticker's centre, whatever the
        // tilt; the mean of the corners only does for a sticker parallel to the image.
        let centre = camera.project_undistorted(&(pose * Point3::origin())).unwrap();
        let crossing = labflow_vision::qr::quad_centre(&d.corners).unwrap();
        assert!((crossing - centre).norm() < 0.75, "`{text}`: diagonals cross {} px from the centre", (crossing - centre).norm());
        let (roll, pitch, _) = labflow_drivers::pose::rpy_of(
            &(nalgebra::UnitQuaternion::from_axis_angle(&nalgebra::Vector3::x_axis(), std::f64::consts::PI).inverse() * pose.rotation),
        );
        if roll.get().abs() < 1e-9 && pitch.get().abs() < 1e-9 {
            assert!((d.centroid - centre).norm() < 1.0, "`{text}`: centroid {} px from the centre", (d.centroid - centre).norm());
            face_on += 1;
        }
    }
    assert_eq!(face_on, 2, "the stickers parallel to the image");
}

#[test]
fn a_frame_without_codes_is_empty_and_a_damaged_code_is_unreadable() {
    let camera = common::camera();
    let pipeline = VisionPipeline::new(camera, QrOptions::default()).unwrap();
    let blank = Mat::new_rows_cols_with_default(1080, 1920, CV_8UC1, Scalar::all(128.0)).unwrap();
    assert_eq!(pipeline.qr(&blank).unwrap(), vec![]);

    // A large code with a grey patch over the middle of its data: its finders are intact (so it
    // is seen), but far more than the error correction can repair is gone.
    let pose = common::facing(0.0, 0.0, 400.0, 0.0, 0.0, 0.0);
    let stickers = vec![("this label will be scratched out".to_string(), pose, 60.0)];
    let mut frame = Renderer::new(&camera).unwrap().render(&scene(&stickers), &RenderOptions::default()).unwrap();
    let centre = camera.project(&(pose * Point3::origin())).unwrap();
    let half = (0.18 * 60.0 / 400.0 * camera.fx) as i32;
    let patch = Rect::new(centre.x as i32 - half, centre.y as i32 - half, 2 * half, 2 * half);
    frame.roi_mut(patch).unwrap().set_to(&Scalar::all(128.0), &labflow_vision::opencv::core::no_array()).unwrap();
    let scan = pipeline.qr_scan(&frame).unwrap();
    assert!(scan.codes.is_empty(), "{scan:?}");
    assert_eq!(scan.unreadable.len(), 1);
    assert_eq!(pipeline.qr(&frame), Err(DriverError::QrUnreadable));
}

#[test]
fn enhancement_is_only_tried_when_decoding_fails() {
    let camera = common::camera();
    let stickers = stickers();
    let frame = Renderer::new(&camera).unwrap().render(&scene(&stickers), &RenderOptions::default()).unwrap();
    let options = QrOptions { enhance_on_failure: true, ..QrOptions::default() };
    let mut reader = QrReader::new(options).unwrap().with_camera(camera).unwrap();
    let scan = reader.read(&frame).unwrap();
    assert_eq!(scan.codes.len(), stickers.len());
    assert!(scan.codes.iter().all(|c| !c.enhanced));
    // A dim, flat frame: the enhanced pass runs and still finds nothing that is not there.
    let dim = Mat::new_rows_cols_with_default(1080, 1920, CV_8UC1, Scalar::all(40.0)).unwrap();
    let scan = reader.read(&dim).unwrap();
    assert!(scan.codes.is_empty() && scan.unreadable.is_empty());
}

#[test]
fn bad_input_is_a_typed_error() {
    let camera = common::camera();
    let mut reader = QrReader::new(QrOptions::default()).unwrap();
    assert!(matches!(reader.read(&Mat::default()), Err(VisionError::EmptyImage)));
    let two_channels = Mat::new_rows_cols_with_default(10, 10, labflow_vision::opencv::core::CV_8UC2, Scalar::all(0.0)).unwrap();
    assert!(matches!(reader.read(&two_channels), Err(VisionError::BadImage(_))));
    assert!(matches!(QrReader::new(QrOptions { enhance_sigma_r: f32::NAN, ..QrOptions::default() }), Err(VisionError::NotFinite(_))));
    assert!(matches!(QrReader::new(QrOptions { enhance_sigma_s: 500.0, ..QrOptions::default() }), Err(VisionError::InvalidArgument(_))));
    // A frame of another size than the camera model's is refused rather than misread.
    let pipeline = VisionPipeline::new(camera, QrOptions::default()).unwrap();
    let small = Mat::new_rows_cols_with_default(480, 640, CV_8UC1, Scalar::all(128.0)).unwrap();
    assert!(matches!(pipeline.qr_scan(&small), Err(VisionError::BadImage(_))));
    assert!(matches!(pipeline.qr(&small), Err(DriverError::Unreachable { .. })));
}

/// The QR-sorting scene: 28 stickers 20 mm wide in rows 40 mm apart, 178 mm below a wide-angle
/// eye-in-hand camera (f = 864 px at 1920 × 1080, so a module is under 4 px). Here the top-left
/// finders of three neighbouring stickers form as good an L as a code's own three, so a reader
/// that pairs finders by shape alone assembles codes across stickers and decodes few of them.
/// Every sticker must be read, at its own place, whether the rows are aligned or each sticker is
/// turned differently.
#[test]
fn a_table_of_small_stickers_in_rows_is_read_sticker_by_sticker() {
    let mut camera = labflow_vision::CameraModel::pinhole(1920, 1080, 864.0, 864.0, 960.0, 540.0);
    camera.k1 = -0.05;
    camera.k2 = 0.01;
    for turn in [0.0, 1.0] {
        let mut stickers = Vec::new();
        for i in 0..7 {
            for j in 0..4 {
                let (x, y) = ((i as f64 - 3.0) * 40.0, (j as f64 - 1.5) * 40.0);
                let yaw = turn * f64::from(i * 17 + j * 31);
                stickers.push((format!("item-{i}{j}"), common::facing(x, y, 178.0, 0.0, 0.0, yaw), 20.0));
            }
        }
        let options = RenderOptions { noise_sigma: 1.5, blur_sigma: 0.6, seed: 3, ..RenderOptions::default() };
        let frame = Renderer::new(&camera).unwrap().render(&scene(&stickers), &options).unwrap();
        let mut reader = QrReader::new(QrOptions::default()).unwrap().with_camera(camera).unwrap();
        let scan = reader.read(&frame).unwrap();
        assert!(scan.unreadable.is_empty() && scan.unlocated.is_empty(), "turn {turn}: {scan:?}");
        assert_eq!(scan.codes.len(), stickers.len(), "turn {turn}: {scan:?}");
        for (text, pose, size) in &stickers {
            let code = scan.codes.iter().find(|c| &c.text == text).unwrap_or_else(|| panic!("`{text}` was not read"));
            let truth = true_corners(&camera, pose, *size);
            for (found, expected) in code.corners.iter().zip(&truth) {
                assert!((found - expected).norm() < 1.0, "`{text}`: corner {found:?} is not at {expected:?}");
            }
        }
    }
}
