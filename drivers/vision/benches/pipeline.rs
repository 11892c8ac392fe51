//! Per-frame latency of the detection pipeline at 1920 × 1080: markers with poses, and QR codes
//! decoded with undistorted corners, on rendered frames with a few of each.
//!
//! The frames are written as PNG (with the camera's calibration file) so the Python pipeline in
//! `bench/python_pipeline.py` can run on the very same pixels: to `$LABFLOW_BENCH_FRAMES`, or a
//! `labflow-bench` folder in the OS temp dir.

use criterion::{criterion_group, criterion_main, Criterion};
use labflow_drivers::pose::rotation_from_rpy;
use labflow_drivers::units::Degrees;
use labflow_vision::opencv::core::{Mat, Vector};
use labflow_vision::qr::QrOptions;
use labflow_vision::render::{ItemKind, RenderOptions, Renderer, Scene, SceneItem};
use labflow_vision::{CameraModel, VisionPipeline};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use std::hint::black_box;
use std::path::PathBuf;
use std::time::Duration;

fn camera() -> CameraModel {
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

fn facing(x: f64, y: f64, z: f64, roll: f64, pitch: f64, yaw: f64) -> Isometry3<f64> {
    let face = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
    let tilt = rotation_from_rpy(Degrees::new(roll), Degrees::new(pitch), Degrees::new(yaw));
    Isometry3::from_parts(Translation3::new(x, y, z), face * tilt)
}

/// Four 70 mm markers about half a metre away, as the hand-held scanner sees its workspace.
fn marker_scene() -> Scene {
    let poses = [
        (-250.0, -100.0, 520.0, 15.0, -10.0, 5.0),
        (0.0, 60.0, 480.0, -25.0, 20.0, 40.0),
        (240.0, -80.0, 550.0, 30.0, 0.0, -20.0),
        (180.0, 150.0, 600.0, 0.0, 35.0, 90.0),
    ];
    Scene {
        items: poses
            .iter()
            .enumerate()
            .map(|(i, &(x, y, z, r, p, w))| SceneItem {
                camera_from_item: facing(x, y, z, r, p, w),
                kind: ItemKind::Marker { dictionary: "4x4_50".into(), id: 3 + i as u32, size_mm: 70.0 },
            })
            .collect(),
    }
}

/// Five 30 mm QR stickers on a table 0.4 m below the eye-in-hand camera.
fn qr_scene() -> Scene {
    let stickers = [(-220.0, -110.0, 10.0), (10.0, -120.0, 35.0), (230.0, 60.0, 75.0), (-150.0, 110.0, -140.0), (60.0, 100.0, 200.0)];
    Scene {
        items: stickers
            .iter()
            .enumerate()
            .map(|(i, &(x, y, yaw))| SceneItem {
                camera_from_item: facing(x, y, 400.0, 0.0, 0.0, yaw),
                kind: ItemKind::Qr { text: format!("bin-{}", (b'A' + i as u8) as char), size_mm: 30.0 },
            })
            .collect(),
    }
}

fn frames_dir() -> PathBuf {
    std::env::var_os("LABFLOW_BENCH_FRAMES").map(PathBuf::from).unwrap_or_else(|| std::env::temp_dir().join("labflow-bench"))
}

fn frame(scene: &Scene, name: &str) -> Mat {
    let camera = camera();
    let options = RenderOptions { noise_sigma: 1.5, blur_sigma: 0.6, seed: 1, ..RenderOptions::default() };
    let image = Renderer::new(&camera).expect("camera model").render(scene, &options).expect("render");
    let dir = frames_dir();
    std::fs::create_dir_all(&dir).expect("frames folder");
    let path = dir.join(name);
    labflow_vision::opencv::imgcodecs::imwrite(path.to_str().expect("utf-8 path"), &image, &Vector::new()).expect("write PNG");
    camera.save(dir.join("camera.toml")).expect("write calibration");
    image
}

fn bench(c: &mut Criterion) {
    let pipeline = VisionPipeline::new(camera(), QrOptions::default()).expect("pipeline");
    let markers = frame(&marker_scene(), "markers.png");
    let qr = frame(&qr_scene(), "qr.png");
    // The frames must show what they are meant to, or the timings mean nothing.
    assert_eq!(pipeline.markers(&markers, "4x4_50", 70.0).expect("markers").len(), 4);
    assert_eq!(pipeline.qr(&qr).expect("qr").len(), 5);
    eprintln!("frames written to {}", frames_dir().display());

    let mut group = c.benchmark_group("1920x1080");
    group.sample_size(20).measurement_time(Duration::from_secs(5));
    group.bench_function("markers detect + pose (4 markers)", |b| {
        b.iter(|| pipeline.markers(black_box(&markers), "4x4_50", 70.0).expect("markers"))
    });
    group.bench_function("qr detect + decode (5 codes)", |b| b.iter(|| pipeline.qr(black_box(&qr)).expect("qr")));
    // A frame with no code at all (an emptied table) runs every fallback: the price of not
    // missing a code the first pass cannot locate.
    let empty = frame(&Scene::default(), "empty.png");
    group.bench_function("qr on an empty frame (all fallbacks)", |b| b.iter(|| pipeline.qr(black_box(&empty)).expect("qr")));
    let fast = VisionPipeline::new(camera(), QrOptions { opencv_detector_fallback: false, wechat_fallback: false, ..QrOptions::default() })
        .expect("pipeline");
    group.bench_function("qr on an empty frame (no fallbacks)", |b| b.iter(|| fast.qr(black_box(&empty)).expect("qr")));
    // The QR-sorting table as the simulator's eye-in-hand camera sees it: 28 stickers 20 mm wide
    // in rows 40 mm apart, 178 mm away, through a wide lens (f = 864 px), so a module is under
    // 4 px and neighbouring stickers' finders line up.
    let mut table_camera = CameraModel::pinhole(1920, 1080, 864.0, 864.0, 960.0, 540.0);
    table_camera.k1 = -0.05;
    table_camera.k2 = 0.01;
    let table = Scene {
        items: (0..28)
            .map(|n| SceneItem {
                camera_from_item: facing(
                    f64::from(n % 7) * 40.0 - 120.0,
                    f64::from(n / 7) * 40.0 - 60.0,
                    178.0,
                    0.0,
                    0.0,
                    f64::from(n * 23),
                ),
                kind: ItemKind::Qr { text: format!("item-{n:02}"), size_mm: 20.0 },
            })
            .collect(),
    };
    let options = RenderOptions { noise_sigma: 1.5, blur_sigma: 0.6, seed: 1, ..RenderOptions::default() };
    let table_frame = Renderer::new(&table_camera).expect("camera model").render(&table, &options).expect("render");
    let table_pipeline = VisionPipeline::new(table_camera, QrOptions::default()).expect("pipeline");
    assert_eq!(table_pipeline.qr(&table_frame).expect("qr").len(), 28);
    group.bench_function("qr detect + decode (28 stickers of 20 mm, f 864 px)", |b| {
        b.iter(|| table_pipeline.qr(black_box(&table_frame)).expect("qr"))
    });
    let renderer = Renderer::new(&camera()).expect("camera model");
    let scene = marker_scene();
    group.bench_function("render (4 markers, noise, blur)", |b| {
        b.iter(|| {
            renderer
                .render(black_box(&scene), &RenderOptions { noise_sigma: 1.5, blur_sigma: 0.6, ..RenderOptions::default() })
                .expect("render")
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
