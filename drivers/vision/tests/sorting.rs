//! QR sorting: same-sticker identity, the pixel → table homography, its files, and the whole
//! chain on a rendered table.

mod common;

use labflow_drivers::pose::rotation_from_rpy;
use labflow_drivers::traits::QrDetection;
use labflow_drivers::units::Degrees;
use labflow_vision::qr::QrOptions;
use labflow_vision::render::{ItemKind, RenderOptions, Renderer, Scene, SceneItem};
use labflow_vision::sorting::{parse_point_pairs_csv, read_point_pairs_csv, FitSummary};
use labflow_vision::{Homography, PointPair, QueuedCells, VisionError, VisionPipeline};
use nalgebra::{Isometry3, Matrix3, Point2, Translation3, UnitQuaternion, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn detection(u: f64, v: f64) -> QrDetection {
    let p = Point2::new(u, v);
    QrDetection { text: "x".to_string(), corners: [p; 4], centroid: p }
}

#[test]
fn a_sticker_is_queued_once_per_grid_cell() {
    let mut cells = QueuedCells::default();
    assert_eq!(cells.cell_px(), 20.0);
    assert!(cells.admit(&detection(105.0, 47.0)).unwrap());
    // The same sticker in the next frame, a few pixels away but in the same cell.
    assert!(!cells.admit(&detection(101.0, 41.0)).unwrap());
    assert!(!cells.admit(&detection(119.9, 59.9)).unwrap());
    // Cell edges: [100, 120) × [40, 60) is one cell.
    assert!(cells.admit(&detection(120.0, 47.0)).unwrap());
    assert!(cells.admit(&detection(105.0, 39.9)).unwrap());
    assert_eq!(cells.cell(&Point2::new(-0.1, 0.0)).unwrap(), (-1, 0));
    assert_eq!(cells.len(), 3);
    // Once picked, the cell is free for a sticker put there later.
    assert!(cells.release(&detection(110.0, 50.0)).unwrap());
    assert!(!cells.release(&detection(110.0, 50.0)).unwrap());
    assert!(cells.admit(&detection(106.0, 45.0)).unwrap());
    cells.clear();
    assert!(cells.is_empty());

    let mut coarse = QueuedCells::new(50.0).unwrap();
    assert!(coarse.admit_point(&Point2::new(10.0, 10.0)).unwrap());
    assert!(!coarse.admit_point(&Point2::new(45.0, 45.0)).unwrap());
    assert!(coarse.contains(&Point2::new(0.0, 49.0)).unwrap());
}

#[test]
fn bad_cells_and_centroids_are_typed_errors() {
    for size in [0.0, -20.0, f64::NAN, f64::INFINITY] {
        assert!(QueuedCells::new(size).is_err(), "cell size {size}");
    }
    let mut cells = QueuedCells::default();
    assert!(matches!(cells.admit(&detection(f64::NAN, 3.0)), Err(VisionError::NotFinite(_))));
    assert!(cells.is_empty());
}

/// A realistic pixel → table map: a camera 400 mm above the table, slightly tilted.
fn true_homography() -> Matrix3<f64> {
    Matrix3::new(0.2857, 0.0031, -274.6, -0.0042, -0.2861, 155.3, 2.1e-6, -1.4e-6, 1.0)
}

fn apply(h: &Matrix3<f64>, p: &Point2<f64>) -> Point2<f64> {
    let q = h * Vector3::new(p.x, p.y, 1.0);
    Point2::new(q.x / q.z, q.y / q.z)
}

fn pairs_from(h: &Matrix3<f64>, pixels: &[(f64, f64)]) -> Vec<PointPair> {
    pixels
        .iter()
        .map(|&(u, v)| {
            let r = apply(h, &Point2::new(u, v));
            PointPair::new(u, v, r.x, r.y)
        })
        .collect()
}

/// The differences (mm) between two maps over a grid covering a 1920 × 1080 image.
fn differences(a: &Homography, b: &Matrix3<f64>) -> Vec<f64> {
    let mut out = Vec::new();
    for i in 0..=16 {
        for j in 0..=9 {
            let p = Point2::new(120.0 * f64::from(i), 120.0 * f64::from(j));
            out.push((a.apply(&p).expect("the grid is mapped") - apply(b, &p)).norm());
        }
    }
    out
}

fn max_difference(a: &Homography, b: &Matrix3<f64>) -> f64 {
    differences(a, b).into_iter().fold(0.0, f64::max)
}

#[test]
fn four_pairs_give_the_exact_homography() {
    let h = true_homography();
    let pairs = pairs_from(&h, &[(150.0, 120.0), (1780.0, 95.0), (1810.0, 990.0), (120.0, 1010.0)]);
    let fit = Homography::from_pairs(&pairs).unwrap();
    for r in fit.residuals(&pairs).unwrap() {
        assert!(r < 1e-9, "residual {r} mm");
    }
    assert!(max_difference(&fit, &h) < 1e-7);
}

#[test]
fn more_pairs_with_noise_fit_by_least_squares() {
    let h = true_homography();
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let mut gauss = move || {
        let (u1, u2): (f64, f64) = (1.0 - rng.random::<f64>(), rng.random::<f64>());
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    };
    let sigma = 0.1;
    let mut pairs = Vec::new();
    for i in 0..5 {
        for j in 0..4 {
            let p = Point2::new(100.0 + 430.0 * f64::from(i), 80.0 + 300.0 * f64::from(j));
            let r = apply(&h, &p);
            pairs.push(PointPair::new(p.x, p.y, r.x + sigma * gauss(), r.y + sigma * gauss()));
        }
    }
    let fit = Homography::from_pairs(&pairs).unwrap();
    let summary = fit.summary(&pairs).unwrap();
    // Eight parameters fitted to 40 coordinates leave about sqrt(32/40) of the noise.
    assert!(summary.rms_mm > 0.5 * sigma && summary.rms_mm < 1.5 * sigma, "RMS {} mm", summary.rms_mm);
    assert!(summary.max_mm < 4.0 * sigma);
    // The fitted map carries the noise of its points: about σ·√(8/20) ≈ 0.06 mm where the
    // points are, up to three times that at the image corners, outside the points.
    let d = differences(&fit, &h);
    let mean = d.iter().sum::<f64>() / d.len() as f64;
    let worst = d.iter().copied().fold(0.0, f64::max);
    assert!(mean < 0.1 && worst < 0.3, "the fit is {mean:.3} mm (mean) and {worst:.3} mm (worst) from the true map");
}

#[test]
fn degenerate_pairs_are_typed_errors() {
    let h = true_homography();
    let collinear = pairs_from(&h, &[(100.0, 100.0), (500.0, 300.0), (900.0, 500.0), (1300.0, 700.0), (1700.0, 900.0)]);
    assert!(matches!(Homography::from_pairs(&collinear), Err(VisionError::Degenerate(_))));
    let three_of_four = pairs_from(&h, &[(100.0, 100.0), (500.0, 100.0), (900.0, 100.0), (500.0, 800.0)]);
    assert!(matches!(Homography::from_pairs(&three_of_four), Err(VisionError::Degenerate(_))));
    let same = vec![PointPair::new(10.0, 10.0, 5.0, 5.0); 6];
    assert!(matches!(Homography::from_pairs(&same), Err(VisionError::Degenerate(_))));
    let good = pairs_from(&h, &[(150.0, 120.0), (1780.0, 95.0), (1810.0, 990.0), (120.0, 1010.0)]);
    assert!(matches!(Homography::from_pairs(&good[..3]), Err(VisionError::TooFewPoints { needed: 4, got: 3 })));
    let mut nan = good.clone();
    nan[2].robot.y = f64::NAN;
    assert!(matches!(Homography::from_pairs(&nan), Err(VisionError::NotFinite(_))));
    let fit = Homography::from_pairs(&good).unwrap();
    assert!(matches!(fit.apply(&Point2::new(f64::NAN, 0.0)), Err(VisionError::NotFinite(_))));
    assert!(matches!(Homography::from_matrix(Matrix3::zeros()), Err(VisionError::Degenerate(_))));
}

#[test]
fn the_homography_file_reads_back_bit_for_bit() {
    let h = true_homography();
    let pairs = pairs_from(&h, &[(150.0, 120.0), (1780.0, 95.0), (1810.0, 990.0), (120.0, 1010.0), (960.0, 540.0)]);
    let fit = Homography::from_pairs(&pairs).unwrap();
    let summary = fit.summary(&pairs).unwrap();
    let dir = std::env::temp_dir().join(format!("labflow-vision-homography-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("table.toml");
    fit.save(&path, Some(&summary)).unwrap();
    let back = Homography::load(&path).unwrap();
    let bits = |m: &Matrix3<f64>| m.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(back.matrix()), bits(fit.matrix()));
    let (_, fit_back) = Homography::from_toml_with_fit(&std::fs::read_to_string(&path).unwrap()).unwrap();
    assert_eq!(fit_back, Some(FitSummary { points: 5, ..summary }));
    std::fs::remove_dir_all(&dir).unwrap();

    assert!(matches!(Homography::from_toml("[homography]\nmatrix = [[1, 2], [3]]\n"), Err(VisionError::Parse { .. })));
    assert!(matches!(Homography::from_toml("not toml at all ["), Err(VisionError::Parse { .. })));
    let singular = "[homography]\nmatrix = [[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 0.0, 1.0]]\n";
    assert!(matches!(Homography::from_toml(singular), Err(VisionError::Degenerate(_))));
    let nan = "[homography]\nmatrix = [[1.0, 0.0, 0.0], [0.0, nan, 0.0], [0.0, 0.0, 1.0]]\n";
    assert!(matches!(Homography::from_toml(nan), Err(VisionError::NotFinite(_))));
    assert!(matches!(Homography::load(dir.join("missing.toml")), Err(VisionError::Io { .. })));
}

#[test]
fn point_pairs_are_read_from_csv() {
    let text = "# measured with the tool tip\nu,v,x,y\n100.5, 200, 300.25, -12\n\n1800,90,10,20\n1810,1000,-3.5e1,7\n120,990,1,2\n";
    let pairs = parse_point_pairs_csv(text).unwrap();
    assert_eq!(pairs.len(), 4);
    assert_eq!(pairs[0], PointPair::new(100.5, 200.0, 300.25, -12.0));
    assert_eq!(pairs[2], PointPair::new(1810.0, 1000.0, -35.0, 7.0));
    // Columns in another order are read by their names.
    let reordered = parse_point_pairs_csv("X, Y, U, V\n1,2,3,4\n").unwrap();
    assert_eq!(reordered, vec![PointPair::new(3.0, 4.0, 1.0, 2.0)]);

    let bad = [
        ("", "header"),
        ("1,2,3,4\n", "header"),
        ("u,v,x\n1,2,3\n", "header"),
        ("u,v,x,x\n1,2,3,4\n", "twice"),
        ("u,v,x,y\n1,2,3\n", "line 2"),
        ("u,v,x,y\n1,2,3,4\n1,2,three,4\n", "line 3"),
        ("u,v,x,y\n1,2,NaN,4\n", "finite"),
        ("u,v,x,y\n1e308,2,3,4\n", "larger than"),
    ];
    for (text, expected) in bad {
        match parse_point_pairs_csv(text) {
            Err(e @ VisionError::Parse { .. }) => assert!(e.to_string().contains(expected), "`{text}`: {e}"),
            other => panic!("`{text}` gave {other:?}"),
        }
    }
    assert!(matches!(read_point_pairs_csv("/no/such/pairs.csv"), Err(VisionError::Io { .. })));
}

#[test]
fn stickers_on_a_rendered_table_map_to_their_table_positions() {
    // The eye-in-hand camera 400 mm above the table (the robot base's z = 0 plane), looking down,
    // tilted by 2° as a real observation pose is. Stickers lie flat at known base coordinates.
    let camera = common::camera();
    let base_from_camera = Isometry3::from_parts(
        Translation3::new(250.0, -30.0, 400.0),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
            * rotation_from_rpy(Degrees::new(2.0), Degrees::new(-1.0), Degrees::new(0.0)),
    );
    let camera_from_base = base_from_camera.inverse();
    let positions: Vec<(f64, f64, f64)> = vec![
        (80.0, 60.0, 10.0),
        (420.0, 70.0, -35.0),
        (410.0, -120.0, 80.0),
        (90.0, -130.0, 150.0),
        (250.0, -30.0, 0.0),
        (170.0, 10.0, 45.0),
        (330.0, -80.0, -120.0),
        (300.0, 40.0, 200.0),
        (160.0, -90.0, 95.0),
    ];
    let items = positions
        .iter()
        .enumerate()
        .map(|(i, &(x, y, yaw))| SceneItem {
            camera_from_item: camera_from_base
                * Isometry3::from_parts(
                    Translation3::new(x, y, 0.0),
                    rotation_from_rpy(Degrees::new(0.0), Degrees::new(0.0), Degrees::new(yaw)),
                ),
            kind: ItemKind::Qr { text: format!("item-{i}"), size_mm: 30.0 },
        })
        .collect();
    let options = RenderOptions { noise_sigma: 2.0, blur_sigma: 0.6, seed: 11, ..RenderOptions::default() };
    let frame = Renderer::new(&camera).unwrap().render(&Scene { items }, &options).unwrap();
    let found = VisionPipeline::new(camera, QrOptions::default()).unwrap().qr(&frame).unwrap();
    assert_eq!(found.len(), positions.len());
    let centroid_of = |i: usize| found.iter().find(|d| d.text == format!("item-{i}")).unwrap().centroid;
    // Calibrate from the four outer stickers, as an operator would with four reference points.
    let reference: Vec<PointPair> = (0..4)
        .map(|i| {
            let c = centroid_of(i);
            PointPair::new(c.x, c.y, positions[i].0, positions[i].1)
        })
        .collect();
    let h = Homography::from_pairs(&reference).unwrap();
    let mut cells = QueuedCells::default();
    for (i, &(x, y, _)) in positions.iter().enumerate() {
        let table = h.apply(&centroid_of(i)).unwrap();
        let error = (table - Point2::new(x, y)).norm();
        assert!(error < 0.5, "item {i} maps {error:.3} mm from where it lies");
        assert!(cells.admit_point(&centroid_of(i)).unwrap(), "item {i} shares a cell");
    }
}
