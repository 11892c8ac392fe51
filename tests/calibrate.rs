//! `labflow calibrate camera | homography | hand-eye` and `labflow dry-run --vision rendered`,
//! through the binary. Every input is made here from a known answer: chessboard views rendered
//! through a known camera, point pairs mapped by a known homography, robot poses and marker
//! observations generated from a known camera mount.

use labflow_drivers::pose::{isometry_from_xyz_rpy, rotation_from_rpy, rpy_of};
use labflow_drivers::units::{Degrees, Millimetres};
use labflow_vision::opencv::core::Vector;
use labflow_vision::opencv::imgcodecs;
use labflow_vision::render::{ItemKind, RenderOptions, Renderer, Scene, SceneItem};
use labflow_vision::{CameraModel, Homography};
use nalgebra::{Isometry3, Matrix3, Point2, Translation3, UnitQuaternion, Vector3};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn labflow(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_labflow")).args(args).env("NO_COLOR", "1").output().expect("labflow runs")
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).to_string()
}

/// A fresh folder for one test.
fn folder(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("labflow-calibrate-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("a temp folder");
    dir
}

fn arg(path: &Path) -> &str {
    path.to_str().expect("a UTF-8 path")
}

/// Facing the camera (its z axis back at it), then tilted about its own axes, degrees.
fn facing(x: f64, y: f64, z: f64, roll: f64, pitch: f64, yaw: f64) -> Isometry3<f64> {
    let face = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
    let tilt = rotation_from_rpy(Degrees::new(roll), Degrees::new(pitch), Degrees::new(yaw));
    Isometry3::from_parts(Translation3::new(x, y, z), face * tilt)
}

fn pose(x: f64, y: f64, z: f64, roll: f64, pitch: f64, yaw: f64) -> Isometry3<f64> {
    let mm = Millimetres::new;
    isometry_from_xyz_rpy(mm(x), mm(y), mm(z), Degrees::new(roll), Degrees::new(pitch), Degrees::new(yaw))
}

#[test]
fn calibrate_camera_recovers_the_intrinsics_of_rendered_views() {
    let truth =
        CameraModel { width: 1280, height: 720, fx: 930.0, fy: 928.0, cx: 641.5, cy: 358.2, k1: -0.1, k2: 0.05, p1: 0.0, p2: 0.0, k3: 0.0 };
    let dir = folder("camera");
    let renderer = Renderer::new(&truth).expect("a valid camera");
    let views = [
        (0.0, 0.0, 550.0, 0.0, 0.0, 0.0),
        (-110.0, -60.0, 520.0, 20.0, -15.0, 5.0),
        (120.0, -50.0, 540.0, -15.0, 25.0, -8.0),
        (-120.0, 70.0, 580.0, -25.0, -20.0, 10.0),
        (120.0, 65.0, 560.0, 25.0, 20.0, -12.0),
        (0.0, -90.0, 620.0, 35.0, 0.0, 0.0),
        (0.0, 90.0, 620.0, -35.0, 0.0, 3.0),
        (-60.0, 20.0, 480.0, 10.0, 10.0, 30.0),
    ];
    let mut images = Vec::new();
    for (i, &(x, y, z, r, p, w)) in views.iter().enumerate() {
        let item = SceneItem {
            camera_from_item: facing(x, y, z, r, p, w),
            kind: ItemKind::Chessboard { inner_cols: 9, inner_rows: 6, square_mm: 25.0 },
        };
        let options = RenderOptions { noise_sigma: 1.5, blur_sigma: 0.5, seed: i as u64, ..RenderOptions::default() };
        let frame = renderer.render(&Scene { items: vec![item] }, &options).expect("renders");
        let path = dir.join(format!("view{i}.png"));
        assert!(imgcodecs::imwrite(arg(&path), &frame, &Vector::new()).expect("writes"));
        images.push(path);
    }
    // An image without a board is left out and said so.
    let blank = renderer.render(&Scene { items: Vec::new() }, &RenderOptions::default()).expect("renders");
    let blank_path = dir.join("blank.png");
    assert!(imgcodecs::imwrite(arg(&blank_path), &blank, &Vector::new()).expect("writes"));
    images.push(blank_path);
    let output = dir.join("camera.toml");
    let mut args = vec!["calibrate", "camera", "--board", "9x6", "--square", "25", "-o", arg(&output)];
    args.extend(images.iter().map(|p| arg(p)));
    let out = labflow(&args);
    let stdout = text(&out.stdout);
    assert!(out.status.success(), "{stdout}{}", text(&out.stderr));
    assert!(stdout.contains("RMS reprojection error"), "{stdout}");
    assert!(stdout.contains("blank.png: no board found"), "{stdout}");
    let model = CameraModel::load(&output).expect("the calibration file reads back");
    for (name, got, want) in
        [("fx", model.fx, truth.fx), ("fy", model.fy, truth.fy), ("cx", model.cx, truth.cx), ("cy", model.cy, truth.cy)]
    {
        assert!((got - want).abs() < 0.01 * want, "{name} = {got}, expected {want} within 1 %");
    }
    assert!((model.k1 - truth.k1).abs() < 0.03, "k1 = {}", model.k1);
    assert_eq!((model.width, model.height), (1280, 720));

    // Too few views with a board: nothing is written, exit 1.
    let few = dir.join("few.toml");
    let out = labflow(&["calibrate", "camera", "-o", arg(&few), arg(&images[0]), arg(&images[8])]);
    assert_eq!(out.status.code(), Some(1), "{}", text(&out.stderr));
    assert!(!few.exists());
    // A board that is not a size, or one OpenCV cannot detect, is a usage problem; so is a
    // missing file.
    let out = labflow(&["calibrate", "camera", "--board", "nine", arg(&images[0])]);
    assert_eq!(out.status.code(), Some(2));
    let out = labflow(&["calibrate", "camera", "--board", "2x2", arg(&images[0])]);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("3 to 200 inner corners"), "{}", text(&out.stderr));
    let out = labflow(&["calibrate", "camera", arg(&dir.join("missing.png"))]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out.stderr));
}

#[test]
fn calibrate_homography_reproduces_its_pairs_and_keeps_full_precision() {
    // A table seen from above: about 0.28 mm a pixel, slightly rotated and in perspective.
    let truth = Matrix3::new(0.2857, 0.0031, -274.6, -0.0042, -0.2861, 155.3, 2.1e-6, -1.4e-6, 1.0);
    let map = |u: f64, v: f64| {
        let p = truth * Vector3::new(u, v, 1.0);
        Point2::new(p.x / p.z, p.y / p.z)
    };
    let dir = folder("homography");
    let pixels = [(100.0, 80.0), (1800.0, 120.0), (1750.0, 1000.0), (150.0, 950.0), (960.0, 540.0), (400.0, 700.0)];
    let mut csv = String::from("# pixel and robot coordinates\nu,v,x,y\n");
    for (u, v) in pixels {
        let p = map(u, v);
        csv.push_str(&format!("{u},{v},{},{}\n", p.x, p.y));
    }
    let pairs = dir.join("pairs.csv");
    std::fs::write(&pairs, csv).expect("writes");
    let output = dir.join("homography.toml");
    let out = labflow(&["calibrate", "homography", arg(&pairs), "-o", arg(&output)]);
    let stdout = text(&out.stdout);
    assert!(out.status.success(), "{stdout}{}", text(&out.stderr));
    assert!(stdout.contains("6 point pairs, least squares"), "{stdout}");
    let residual_lines = stdout.lines().filter(|l| l.starts_with("  ") && l.ends_with(" mm")).count();
    assert_eq!(residual_lines, 6, "a residual per pair: {stdout}");
    let h = Homography::load(&output).expect("reads back");
    // Pixels that were not among the pairs, out to the image corners, map where the truth does.
    for (u, v) in [(0.0, 0.0), (1919.0, 0.0), (1919.0, 1079.0), (0.0, 1079.0), (1234.5, 321.0)] {
        let got = h.apply(&Point2::new(u, v)).expect("maps");
        assert!((got - map(u, v)).norm() < 1e-6, "({u}, {v}) → {got:?}, expected {:?}", map(u, v));
    }
    // Three pairs do not determine a homography; collinear pairs neither.
    std::fs::write(&pairs, "u,v,x,y\n0,0,0,0\n10,0,1,0\n0,10,0,1\n").expect("writes");
    assert_eq!(labflow(&["calibrate", "homography", arg(&pairs), "-o", arg(&output)]).status.code(), Some(1));
    std::fs::write(&pairs, "u,v,x,y\n0,0,0,0\n10,10,1,1\n20,20,2,2\n30,30,3,3\n").expect("writes");
    assert_eq!(labflow(&["calibrate", "homography", arg(&pairs), "-o", arg(&output)]).status.code(), Some(1));
    std::fs::write(&pairs, "u,v,x\n1,2,3\n").expect("writes");
    assert_eq!(labflow(&["calibrate", "homography", arg(&pairs), "-o", arg(&output)]).status.code(), Some(2));
}

#[test]
fn calibrate_hand_eye_recovers_the_camera_mount() {
    let tool_from_camera = pose(32.0, -5.5, 61.0, 1.5, -2.0, 90.0);
    let base_from_marker = pose(450.0, 120.0, 5.0, 0.0, 0.0, 30.0);
    let tools = [
        pose(400.0, 100.0, 350.0, 180.0, 0.0, 0.0),
        pose(420.0, 60.0, 330.0, 170.0, 10.0, 20.0),
        pose(380.0, 150.0, 360.0, -170.0, -8.0, -15.0),
        pose(460.0, 90.0, 340.0, 175.0, 15.0, 40.0),
        pose(430.0, 140.0, 370.0, -165.0, 5.0, -35.0),
        pose(410.0, 110.0, 320.0, 180.0, -12.0, 10.0),
    ];
    let mut samples = Vec::new();
    for (i, base_from_tool) in tools.iter().enumerate() {
        let camera_from_marker = (base_from_tool * tool_from_camera).inverse() * base_from_marker;
        let (r, p, y) = rpy_of(&base_from_tool.rotation);
        let t = base_from_tool.translation.vector;
        let m = camera_from_marker.translation.vector;
        let q = camera_from_marker.rotation;
        samples.push(serde_json::json!({
            "tool": { "x": t.x, "y": t.y, "z": t.z, "roll": r.get(), "pitch": p.get(), "yaw": y.get() },
            // Half the samples give the marker as a quaternion.
            "marker": if i % 2 == 0 {
                serde_json::json!({ "x": m.x, "y": m.y, "z": m.z, "qw": q.w, "qx": q.i, "qy": q.j, "qz": q.k })
            } else {
                let (mr, mp, my) = rpy_of(&q);
                serde_json::json!({ "x": m.x, "y": m.y, "z": m.z, "roll": mr.get(), "pitch": mp.get(), "yaw": my.get() })
            },
        }));
    }
    let dir = folder("handeye");
    let file = dir.join("samples.json");
    std::fs::write(&file, serde_json::to_string_pretty(&serde_json::json!({ "samples": samples })).expect("json")).expect("writes");
    let result_file = dir.join("handeye.json");
    let out = labflow(&["calibrate", "hand-eye", arg(&file), "--arm", "r1", "-o", arg(&result_file)]);
    let stdout = text(&out.stdout);
    assert!(out.status.success(), "{stdout}{}", text(&out.stderr));
    assert_eq!(stdout.matches("  sample ").count(), 6, "{stdout}");
    assert!(stdout.contains("mount: pose(x: 32.000 mm, y: -5.500 mm, z: 61.000 mm"), "{stdout}");
    assert!(stdout.contains(") in r1.tool"), "{stdout}");
    let result: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&result_file).expect("written")).expect("json");
    let x = &result["tool_from_camera"];
    let got = Isometry3::from_parts(
        Translation3::new(x["x"].as_f64().expect("x"), x["y"].as_f64().expect("y"), x["z"].as_f64().expect("z")),
        UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            x["qw"].as_f64().expect("qw"),
            x["qx"].as_f64().expect("qx"),
            x["qy"].as_f64().expect("qy"),
            x["qz"].as_f64().expect("qz"),
        )),
    );
    let error = got.inverse() * tool_from_camera;
    assert!(error.translation.vector.norm() < 0.01, "{error:?}");
    assert!(error.rotation.angle().to_degrees() < 0.01, "{error:?}");
    assert!(result["rms_translation_mm"].as_f64().expect("rms") < 0.01);

    // Motions about one axis only do not determine the mount.
    let one_axis: Vec<serde_json::Value> = (0..4)
        .map(|i| {
            serde_json::json!({
                "tool": { "x": 400.0, "y": 100.0, "z": 350.0, "roll": 180.0, "yaw": 20.0 * f64::from(i) },
                "marker": { "x": 0.0, "y": 0.0, "z": 300.0, "yaw": -20.0 * f64::from(i) },
            })
        })
        .collect();
    std::fs::write(&file, serde_json::to_string(&one_axis).expect("json")).expect("writes");
    assert_eq!(labflow(&["calibrate", "hand-eye", arg(&file)]).status.code(), Some(1));
    std::fs::write(&file, "[{\"tool\": {\"x\": 1}}]").expect("writes");
    assert_eq!(labflow(&["calibrate", "hand-eye", arg(&file)]).status.code(), Some(2));
    // A coordinate no cell has is refused before it can overflow the fit.
    std::fs::write(&file, "[{\"tool\": {\"x\": 1e308, \"y\": 0, \"z\": 0}, \"marker\": {\"x\": 0, \"y\": 0, \"z\": 300}}]")
        .expect("writes");
    let out = labflow(&["calibrate", "hand-eye", arg(&file)]);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("sample 1 tool: a coordinate beyond 100,000 mm"), "{}", text(&out.stderr));
    // A pose with both kinds of rotation is ambiguous; the message names the sample and the pose.
    std::fs::write(
        &file,
        "[{\"tool\": {\"x\": 0, \"y\": 0, \"z\": 0}, \"marker\": {\"x\": 0, \"y\": 0, \"z\": 300, \"yaw\": 5, \"qw\": 1}}]",
    )
    .expect("writes");
    let out = labflow(&["calibrate", "hand-eye", arg(&file)]);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("error: sample 1 marker: give roll/pitch/yaw or qw/qx/qy/qz, not both"), "{}", text(&out.stderr));
}

#[test]
fn rendered_vision_runs_the_real_pipeline_in_a_dry_run() {
    // CMC: the wrist camera's frames of the stations' markers through ArUco detection and pose.
    let out = labflow(&["dry-run", "protocols/cmc.lab", "--vision", "rendered", "--param", "cycles=1", "--format", "json"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).expect("the report is JSON alone on stdout");
    assert_eq!(report["success"], true, "{report}");
    assert_eq!(report["world"]["placements"].as_array().map(Vec::len), Some(3));
    // QR sorting: the table camera's frames through QR location and decoding, the homography
    // from the camera model; every part ends in its bin.
    let out = labflow(&["dry-run", "protocols/qr_sort.lab", "--vision", "rendered", "--format", "json"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).expect("the report is JSON alone on stdout");
    let sorted = report["world"]["sorted"].as_array().expect("sorted parts");
    assert_eq!(sorted.len(), 22, "{report}");
    assert!(sorted.iter().all(|s| s["correct"] == true), "{report}");
    assert!(report["world"]["picks"].as_array().expect("picks").iter().all(|p| p["held"] == true && p["error"].as_f64() < Some(5.0)));
    // The human output says which cameras render.
    let out = labflow(&["dry-run", "protocols/qr_sort.lab", "--vision", "rendered", "--no-timeline"]);
    assert!(text(&out.stderr).contains("camera `eye`: default model 1920 × 1080"), "{}", text(&out.stderr));
}
