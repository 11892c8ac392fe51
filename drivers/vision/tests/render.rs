//! The renderer's exposure model, its refusals, and the Mat ↔ Image conversion.

mod common;

use labflow_drivers::traits::Image;
use labflow_vision::opencv::core::{self, Mat, Scalar};
use labflow_vision::opencv::prelude::*;
use labflow_vision::render::{image_to_mat, mat_to_image, render, ItemKind, RenderOptions, Renderer, Scene, SceneItem};
use labflow_vision::{CameraModel, VisionError};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

fn small_camera() -> CameraModel {
    CameraModel { k1: -0.1, ..CameraModel::pinhole(320, 240, 300.0, 300.0, 159.5, 119.5) }
}

fn mean_and_std(image: &Mat) -> (f64, f64) {
    let mut mean = Mat::default();
    let mut std = Mat::default();
    core::mean_std_dev(image, &mut mean, &mut std, &core::no_array()).expect("statistics of an 8-bit image");
    (*mean.at::<f64>(0).expect("one mean"), *std.at::<f64>(0).expect("one deviation"))
}

#[test]
fn exposure_noise_and_seeds_behave_as_asked() {
    let camera = small_camera();
    let renderer = Renderer::new(&camera).unwrap();
    let empty = Scene::default();
    let plain = renderer.render(&empty, &RenderOptions { background: 100, ..RenderOptions::default() }).unwrap();
    assert_eq!(mean_and_std(&plain), (100.0, 0.0));
    let exposed =
        renderer.render(&empty, &RenderOptions { background: 100, gain: 1.5, brightness: 10.0, ..RenderOptions::default() }).unwrap();
    assert_eq!(mean_and_std(&exposed), (160.0, 0.0));
    let noisy =
        |seed| renderer.render(&empty, &RenderOptions { background: 100, noise_sigma: 5.0, seed, ..RenderOptions::default() }).unwrap();
    let (mean, std) = mean_and_std(&noisy(1));
    // 76 800 samples: the mean is within 0.1 and the deviation within 2 % of what was asked,
    // less the rounding to whole grey levels (which adds 1/12 to the variance).
    assert!((mean - 100.0).abs() < 0.1, "mean {mean}");
    assert!((std - (25.0f64 + 1.0 / 12.0).sqrt()).abs() < 0.1, "std {std}");
    let same = noisy(1);
    let other = noisy(2);
    assert_eq!(same.data_bytes().unwrap(), noisy(1).data_bytes().unwrap());
    assert_ne!(same.data_bytes().unwrap(), other.data_bytes().unwrap());
    // Saturation: a gain that pushes white past 255 clips it.
    let bright = renderer.render(&empty, &RenderOptions { background: 200, gain: 2.0, ..RenderOptions::default() }).unwrap();
    assert!(bright.data_bytes().unwrap().iter().all(|&v| v == 255));
}

#[test]
fn blur_spreads_an_edge() {
    let camera = small_camera();
    let item = SceneItem {
        camera_from_item: common::facing(0.0, 0.0, 300.0, 0.0, 0.0, 0.0),
        kind: ItemKind::Marker { dictionary: "4x4_50".into(), id: 1, size_mm: 80.0 },
    };
    let scene = Scene { items: vec![item] };
    // The largest step between neighbouring pixels of a row through the marker's black border.
    let steepest = |image: &Mat| {
        let row = image.at_row::<u8>(120).unwrap();
        row.windows(2).map(|w| (i32::from(w[0]) - i32::from(w[1])).abs()).max().unwrap()
    };
    let sharp = render(&camera, &scene, &RenderOptions::default()).unwrap();
    let blurred = render(&camera, &scene, &RenderOptions { blur_sigma: 2.0, ..RenderOptions::default() }).unwrap();
    // A black-to-white edge blurred by σ = 2 px rises by at most 255 / (σ √(2π)) ≈ 51 per pixel.
    assert!(steepest(&sharp) > 150, "sharp edge step {}", steepest(&sharp));
    assert!(steepest(&blurred) < 60, "blurred edge step {}", steepest(&blurred));
}

#[test]
fn colour_output_has_three_equal_channels() {
    let camera = small_camera();
    let item = SceneItem {
        camera_from_item: common::facing(0.0, 0.0, 300.0, 10.0, 0.0, 0.0),
        kind: ItemKind::Qr { text: "c".into(), size_mm: 40.0 },
    };
    let scene = Scene { items: vec![item] };
    let grey = render(&camera, &scene, &RenderOptions::default()).unwrap();
    let colour = render(&camera, &scene, &RenderOptions { color: true, ..RenderOptions::default() }).unwrap();
    assert_eq!((grey.channels(), colour.channels()), (1, 3));
    let image = mat_to_image(&colour).unwrap();
    assert!(image.data.chunks(3).zip(grey.data_bytes().unwrap()).all(|(bgr, &g)| bgr == [g, g, g]));
}

#[test]
fn items_out_of_view_are_not_drawn_and_impossible_ones_are_errors() {
    let camera = small_camera();
    let renderer = Renderer::new(&camera).unwrap();
    let marker = |pose: Isometry3<f64>| SceneItem {
        camera_from_item: pose,
        kind: ItemKind::Marker { dictionary: "4x4_50".into(), id: 0, size_mm: 50.0 },
    };
    let behind = Scene { items: vec![marker(Isometry3::translation(0.0, 0.0, -300.0))] };
    assert_eq!(mean_and_std(&renderer.render(&behind, &RenderOptions::default()).unwrap()), (128.0, 0.0));
    let aside = Scene { items: vec![marker(common::facing(5000.0, 0.0, 300.0, 0.0, 0.0, 0.0))] };
    assert_eq!(mean_and_std(&renderer.render(&aside, &RenderOptions::default()).unwrap()), (128.0, 0.0));
    // A sticker standing across the lens plane cannot be imaged by a pinhole.
    let across = Isometry3::from_parts(Translation3::new(0.0, 0.0, 5.0), UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 1.5));
    assert!(matches!(renderer.render(&Scene { items: vec![marker(across)] }, &RenderOptions::default()), Err(VisionError::Render(_))));

    let bad_kinds = [
        ItemKind::Marker { dictionary: "9x9_1".into(), id: 0, size_mm: 50.0 },
        ItemKind::Marker { dictionary: "4x4_50".into(), id: 50, size_mm: 50.0 },
        ItemKind::Marker { dictionary: "4x4_50".into(), id: 0, size_mm: -1.0 },
        ItemKind::Qr { text: String::new(), size_mm: 30.0 },
        ItemKind::Qr { text: "x".into(), size_mm: f64::NAN },
        ItemKind::Chessboard { inner_cols: 1, inner_rows: 6, square_mm: 20.0 },
    ];
    for kind in bad_kinds {
        let scene =
            Scene { items: vec![SceneItem { camera_from_item: common::facing(0.0, 0.0, 300.0, 0.0, 0.0, 0.0), kind: kind.clone() }] };
        assert!(renderer.render(&scene, &RenderOptions::default()).is_err(), "{kind:?} should be refused");
    }
    let mut nan_pose = common::facing(0.0, 0.0, 300.0, 0.0, 0.0, 0.0);
    nan_pose.translation.vector.x = f64::NAN;
    assert!(matches!(renderer.render(&Scene { items: vec![marker(nan_pose)] }, &RenderOptions::default()), Err(VisionError::NotFinite(_))));
    for options in [
        RenderOptions { noise_sigma: f64::NAN, ..RenderOptions::default() },
        RenderOptions { blur_sigma: -1.0, ..RenderOptions::default() },
        RenderOptions { supersample: 0, ..RenderOptions::default() },
    ] {
        assert!(renderer.render(&Scene::default(), &options).is_err(), "{options:?} should be refused");
    }
    assert!(matches!(Renderer::new(&CameraModel { fx: 0.0, ..camera }), Err(VisionError::InvalidCamera(_))));
}

#[test]
fn a_rendered_point_lands_where_the_model_projects_it() {
    // The centre of a large QR code's top-left finder pattern, far out in the distorted corner of
    // the frame: its dark centre must be where `project` says.
    let camera = common::camera();
    let pose = common::facing(-280.0, -140.0, 500.0, 0.0, 0.0, 0.0);
    let scene = Scene { items: vec![SceneItem { camera_from_item: pose, kind: ItemKind::Qr { text: "A".into(), size_mm: 84.0 } }] };
    let image = render(&camera, &scene, &RenderOptions::default()).unwrap();
    // "A" encodes as version 1: 21 modules of 4 mm; the finder's centre is 3.5 modules in.
    let p = camera.project(&(pose * Point3::new(-42.0 + 14.0, 42.0 - 14.0, 0.0))).unwrap();
    let (u, v) = (p.x.round() as i32, p.y.round() as i32);
    for (du, dv) in [(0, 0), (-3, 0), (3, 0), (0, -3), (0, 3)] {
        assert_eq!(*image.at_2d::<u8>(v + dv, u + du).unwrap(), 0, "pixel ({}, {}) should be black", u + du, v + dv);
    }
    // Two modules out from the centre is the white ring.
    let ring = camera.project(&(pose * Point3::new(-42.0 + 14.0 + 8.0, 42.0 - 14.0, 0.0))).unwrap();
    assert_eq!(*image.at_2d::<u8>(ring.y.round() as i32, ring.x.round() as i32).unwrap(), 255);
}

#[test]
fn images_convert_both_ways() {
    for channels in [1u8, 3, 4] {
        let data: Vec<u8> = (0..(7 * 5 * u32::from(channels))).map(|i| (i * 37 % 251) as u8).collect();
        let image = Image { width: 7, height: 5, channels, data };
        let mat = image_to_mat(&image).unwrap();
        assert_eq!((mat.cols(), mat.rows(), mat.channels()), (7, 5, i32::from(channels)));
        assert_eq!(mat_to_image(&mat).unwrap(), image);
    }
    // A region of a larger Mat is not contiguous; the conversion copies it row by row.
    let big = image_to_mat(&Image { width: 10, height: 10, channels: 1, data: (0..100).map(|i| i as u8).collect() }).unwrap();
    let part = Mat::roi(&big, core::Rect::new(2, 3, 4, 2)).unwrap();
    assert!(!part.is_continuous());
    assert_eq!(mat_to_image(&part).unwrap().data, vec![32, 33, 34, 35, 42, 43, 44, 45]);

    assert!(matches!(image_to_mat(&Image { width: 0, height: 5, channels: 1, data: vec![] }), Err(VisionError::EmptyImage)));
    assert!(matches!(image_to_mat(&Image { width: 2, height: 2, channels: 2, data: vec![0; 8] }), Err(VisionError::BadImage(_))));
    assert!(matches!(image_to_mat(&Image { width: 2, height: 2, channels: 3, data: vec![0; 11] }), Err(VisionError::BadImage(_))));
    assert!(matches!(mat_to_image(&Mat::default()), Err(VisionError::EmptyImage)));
    let float = Mat::new_rows_cols_with_default(2, 2, core::CV_32FC1, Scalar::all(1.0)).unwrap();
    assert!(matches!(mat_to_image(&float), Err(VisionError::BadImage(_))));
}
