//! Tests of `labflow_cell::geometry` against independently known values: the poses the touches
//! were generated from, closed-form corners and rotations, and hand-computed quartiles.

use labflow_cell::geometry::{
    average_poses, filtered_mean, fine_pose_least_squares, fine_pose_six_point, handover_in_world, ideal_touches, iqr_inliers, pose_error,
    predict_placement, predict_placement_monte_carlo, quartiles, ArmErrors, FinePose, GeometryError, Method, Placing, Prediction, Probing,
    Rough, Source, TouchLayout, Touches, SAMPLES,
};
use labflow_cell::model::Tolerance;
use labflow_cell::pose::{rotation_from_rpy, rpy_of};
use labflow_cell::twin::ErrorModel;
use labflow_cell::units::Degrees;
use labflow_cell::units::Millimetres;
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::seq::SliceRandom;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

const TIP_RADIUS: f64 = 5.0;

fn p(x: f64, y: f64, z: f64) -> Point3<f64> {
    Point3::new(x, y, z)
}

/// The example layout of the brief; its corner is (65, −5, 0) in the marker frame.
fn example_faces() -> [Vec<Point3<f64>>; 3] {
    [
        vec![p(10.0, 10.0, 0.0), p(50.0, 10.0, 0.0), p(30.0, 50.0, 0.0)],
        vec![p(10.0, -5.0, -15.0), p(50.0, -5.0, -15.0)],
        vec![p(65.0, 20.0, -15.0)],
    ]
}

fn example_layout() -> TouchLayout {
    TouchLayout::new(example_faces()).expect("the example layout is valid")
}

/// 6 + 4 + 2 points: the example's points first (so the six-point method sees the same six), then
/// points spread over the rest of each face.
fn layout_12() -> TouchLayout {
    let [mut top, mut front, mut side] = example_faces();
    top.extend([p(10.0, 50.0, 0.0), p(50.0, 50.0, 0.0), p(30.0, 25.0, 0.0)]);
    front.extend([p(10.0, -5.0, -35.0), p(50.0, -5.0, -35.0)]);
    side.push(p(65.0, 45.0, -35.0));
    TouchLayout::new([top, front, side]).expect("the dense layouts are valid")
}

/// 12 + 8 + 4 points, again starting with the example's six.
fn layout_24() -> TouchLayout {
    let [mut top, mut front, mut side] = example_faces();
    for (x, y) in
        [(10.0, 30.0), (10.0, 50.0), (30.0, 10.0), (30.0, 30.0), (50.0, 30.0), (50.0, 50.0), (20.0, 20.0), (40.0, 40.0), (20.0, 40.0)]
    {
        top.push(p(x, y, 0.0));
    }
    for (x, z) in [(30.0, -15.0), (10.0, -35.0), (30.0, -35.0), (50.0, -35.0), (20.0, -25.0), (40.0, -25.0)] {
        front.push(p(x, -5.0, z));
    }
    side.extend([p(65.0, 45.0, -15.0), p(65.0, 10.0, -35.0), p(65.0, 45.0, -35.0)]);
    TouchLayout::new([top, front, side]).expect("the dense layouts are valid")
}

/// A plate handover 100 mm from the corner, over the top face (the instrument extends towards −x
/// and +y from the corner), so every tilt of the fitted frame moves it.
fn handover() -> Isometry3<f64> {
    Isometry3::translation(-60.0, 80.0, 0.0)
}

fn pose(translation: Vector3<f64>, roll_deg: f64, pitch_deg: f64, yaw_deg: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::from(translation),
        rotation_from_rpy(Degrees::new(roll_deg), Degrees::new(pitch_deg), Degrees::new(yaw_deg)),
    )
}

/// A rough pose like the marker's: a few millimetres and a few degrees off the truth.
fn rough_from(truth: &Isometry3<f64>) -> Isometry3<f64> {
    truth * pose(Vector3::new(3.0, -4.0, 2.0), 2.0, -1.5, 3.0)
}

fn shuffled(touches: &Touches, rng: &mut ChaCha8Rng) -> Touches {
    let mut faces = touches.faces.clone();
    for face in &mut faces {
        face.shuffle(rng);
    }
    Touches { faces }
}

fn noisy(touches: &Touches, noise: &Normal<f64>, rng: &mut ChaCha8Rng) -> Touches {
    let faces = touches
        .faces
        .each_ref()
        .map(|face| face.iter().map(|q| q + Vector3::new(noise.sample(rng), noise.sample(rng), noise.sample(rng))).collect::<Vec<_>>());
    Touches { faces }
}

fn assert_pose_close(fit: &FinePose, truth_marker: &Isometry3<f64>, layout: &TouchLayout, tolerance: f64, what: &str) {
    let truth_inst = truth_marker * layout.marker_from_inst();
    let (dp, da) = pose_error(&fit.world_from_inst, &truth_inst);
    assert!(dp < tolerance && da < tolerance, "{what}: world_from_inst off by {dp:e} mm, {da:e} rad");
    let (dp, da) = pose_error(&fit.world_from_marker, truth_marker);
    assert!(dp < tolerance && da < tolerance, "{what}: world_from_marker off by {dp:e} mm, {da:e} rad");
}

// 1. Noiseless exactness, for yaw over ±90°, roll/pitch up to ±20°, and shuffled point orders.
#[test]
fn noiseless_touches_recover_the_true_pose_for_any_rotation_and_point_order() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut rotations: Vec<(f64, f64, f64)> = (-6..=6).map(|i| (0.0, 0.0, 15.0 * i as f64)).collect();
    for yaw in [-90.0, -45.0, 0.0, 30.0, 90.0] {
        for (roll, pitch) in [(20.0, 0.0), (0.0, -20.0), (15.0, -20.0), (-20.0, 20.0)] {
            rotations.push((roll, pitch, yaw));
        }
    }
    let layouts = [example_layout(), layout_12(), layout_24()];
    for (roll, pitch, yaw) in rotations {
        let translation =
            Vector3::new(rng.random_range(-1000.0..1000.0), rng.random_range(-1000.0..1000.0), rng.random_range(-200.0..200.0));
        let truth = pose(translation, roll, pitch, yaw);
        let rough = rough_from(&truth);
        for (index, layout) in layouts.iter().enumerate() {
            let touches = shuffled(&ideal_touches(layout, &truth, TIP_RADIUS), &mut rng);
            let what = format!("layout {index}, roll {roll}°, pitch {pitch}°, yaw {yaw}°");
            let lsq = fine_pose_least_squares(layout, &touches, TIP_RADIUS, &rough).unwrap();
            assert_pose_close(&lsq, &truth, layout, 1e-9, &format!("least squares, {what}"));
            assert!(lsq.rms_residual < 1e-9, "{what}: residual {}", lsq.rms_residual);
            if index == 0 {
                let six = fine_pose_six_point(layout, &touches, TIP_RADIUS, &rough).unwrap();
                assert_pose_close(&six, &truth, layout, 1e-9, &format!("six-point, {what}"));
                assert!(six.rms_residual < 1e-9);
            }
        }
    }
}

#[test]
fn nominal_normals_and_corner_do_not_depend_on_the_listed_order() {
    let reference = layout_24();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    for _ in 0..20 {
        let mut faces = reference.faces().clone();
        for face in &mut faces {
            face.shuffle(&mut rng);
        }
        // Every order is accepted, even one that puts three collinear top points first.
        let layout = TouchLayout::new(faces).expect("any order of a valid layout is valid");
        for (a, b) in layout.nominal_normals().iter().zip(reference.nominal_normals().iter()) {
            assert!((a.into_inner() - b.into_inner()).norm() < 1e-12);
        }
        let (dp, da) = pose_error(&layout.marker_from_inst(), &reference.marker_from_inst());
        assert!(dp < 1e-12 && da < 1e-12);
    }
    // Three collinear points listed first, then one off their line: a valid top face.
    let [_, front, side] = example_faces();
    let top = vec![p(10.0, 10.0, 0.0), p(30.0, 10.0, 0.0), p(50.0, 10.0, 0.0), p(30.0, 50.0, 0.0)];
    let mut reordered = top.clone();
    reordered.rotate_left(1);
    let first = TouchLayout::new([top, front.clone(), side.clone()]).expect("valid in this order");
    let second = TouchLayout::new([reordered, front, side]).expect("and in this one");
    assert_eq!(first.nominal_normals(), second.nominal_normals());
    assert!(pose_error(&first.marker_from_inst(), &second.marker_from_inst()).0 < 1e-12);
    let layout = example_layout();
    assert!((layout.marker_from_inst().translation.vector - Vector3::new(65.0, -5.0, 0.0)).norm() < 1e-12);
}

#[test]
fn a_rough_pose_sixty_degrees_off_still_only_decides_the_signs() {
    let layout = example_layout();
    let truth = pose(Vector3::new(400.0, -250.0, 80.0), 10.0, -5.0, 75.0);
    let rough = truth * pose(Vector3::new(40.0, 30.0, -20.0), 0.0, 0.0, -60.0);
    let touches = ideal_touches(&layout, &truth, TIP_RADIUS);
    for fit in [fine_pose_six_point(&layout, &touches, TIP_RADIUS, &rough), fine_pose_least_squares(&layout, &touches, TIP_RADIUS, &rough)]
    {
        assert_pose_close(&fit.unwrap(), &truth, &layout, 1e-9, "rough pose 60° off");
    }
}

#[test]
fn probe_targets_end_at_the_ideal_touches() {
    let layout = layout_12();
    let truth = pose(Vector3::new(120.0, 40.0, 900.0), 0.0, 0.0, -35.0);
    let targets = layout.probe_targets(&truth, TIP_RADIUS, 20.0);
    let ideal = ideal_touches(&layout, &truth, TIP_RADIUS);
    let flat: Vec<Point3<f64>> = ideal.faces.iter().flatten().copied().collect();
    assert_eq!(targets.len(), flat.len());
    for (target, touch) in targets.iter().zip(&flat) {
        assert!((target.nominal_contact - touch).norm() < 1e-9);
        // Travelling the approach distance along the direction reaches the contact.
        assert!((target.start + target.direction.into_inner() * 20.0 - touch).norm() < 1e-9);
    }
}

// 2. Tip compensation against a closed-form corner.
#[test]
fn tip_compensation_gives_the_same_corner_as_the_surface_points() {
    let layout = example_layout();
    // Yaw 90° maps marker (x, y, z) to world (−y, x, z); then translate by (100, 200, 50). The
    // corner (65, −5, 0) lands on (105, 265, 50); the outward normals +z, −y, +x become +z, +x, +y.
    let world_from_marker = pose(Vector3::new(100.0, 200.0, 50.0), 0.0, 0.0, 90.0);
    let corner = Point3::new(105.0, 265.0, 50.0);
    let normals = [Vector3::z(), Vector3::x(), Vector3::y()];
    let surface = layout.faces().clone().map(|face| face.iter().map(|q| world_from_marker * q).collect::<Vec<_>>());
    // The surface points in closed form, independent of the transform above.
    assert!((surface[0][0] - p(90.0, 210.0, 50.0)).norm() < 1e-12);
    assert!((surface[1][0] - p(105.0, 210.0, 35.0)).norm() < 1e-12);
    assert!((surface[2][0] - p(80.0, 265.0, 35.0)).norm() < 1e-12);
    let r = 5.0;
    let centres: [Vec<Point3<f64>>; 3] = [0, 1, 2].map(|k| surface[k].iter().map(|q| q + normals[k] * r).collect());
    let on_surface = Touches { faces: surface };
    let tip_centres = Touches { faces: centres };
    for (touches, radius) in [(&on_surface, 0.0), (&tip_centres, r)] {
        for fit in [
            fine_pose_six_point(&layout, touches, radius, &world_from_marker).unwrap(),
            fine_pose_least_squares(&layout, touches, radius, &world_from_marker).unwrap(),
        ] {
            assert!((Point3::from(fit.world_from_inst.translation.vector) - corner).norm() < 1e-9, "radius {radius}: {fit:?}");
            assert!(fit.world_from_inst.rotation.angle_to(&world_from_marker.rotation) < 1e-12);
        }
    }
    // Ignoring the tip moves the corner by r along every outward normal, the diagonal (5, 5, 5).
    let ignored = fine_pose_six_point(&layout, &tip_centres, 0.0, &world_from_marker).unwrap();
    assert!((ignored.world_from_inst.translation.vector - (corner.coords + Vector3::new(r, r, r))).norm() < 1e-9);
}

// 3. Least squares against the six-point method on noisy touches, and the gain from more points.
#[test]
fn least_squares_beats_six_point_and_improves_with_more_points() {
    const TRIALS: usize = 500;
    let noise = Normal::new(0.0, 0.1).unwrap();
    let layouts = [example_layout(), layout_12(), layout_24()];
    let mut sum_six = [0.0; 3];
    let mut sum_lsq = [0.0; 3];
    let mut worst_six_vs_lsq_6: f64 = 0.0;
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for _ in 0..TRIALS {
        let truth = pose(
            Vector3::new(rng.random_range(-800.0..800.0), rng.random_range(-800.0..800.0), rng.random_range(0.0..300.0)),
            rng.random_range(-5.0..5.0),
            rng.random_range(-5.0..5.0),
            rng.random_range(-90.0..90.0),
        );
        let rough = rough_from(&truth);
        for (i, layout) in layouts.iter().enumerate() {
            let truth_handover = handover_in_world(&(truth * layout.marker_from_inst()), &handover());
            let touches = noisy(&ideal_touches(layout, &truth, TIP_RADIUS), &noise, &mut rng);
            let six = fine_pose_six_point(layout, &touches, TIP_RADIUS, &rough).unwrap();
            let lsq = fine_pose_least_squares(layout, &touches, TIP_RADIUS, &rough).unwrap();
            let six_error = pose_error(&handover_in_world(&six.world_from_inst, &handover()), &truth_handover).0;
            let lsq_error = pose_error(&handover_in_world(&lsq.world_from_inst, &handover()), &truth_handover).0;
            sum_six[i] += six_error * six_error;
            sum_lsq[i] += lsq_error * lsq_error;
            if i == 0 {
                let (dp, _) = pose_error(&six.world_from_inst, &lsq.world_from_inst);
                let (dm, _) = pose_error(&six.world_from_marker, &lsq.world_from_marker);
                worst_six_vs_lsq_6 = worst_six_vs_lsq_6.max(dp).max(dm);
            }
        }
    }
    let rms = |sum: f64| (sum / TRIALS as f64).sqrt();
    let six = sum_six.map(rms);
    let lsq = sum_lsq.map(rms);
    for (i, points) in [6, 12, 24].iter().enumerate() {
        eprintln!(
            "sigma 0.1 mm, {TRIALS} trials, handover 100 mm from the corner, {points} points: RMS handover position error six-point {:.4} mm, least squares {:.4} mm",
            six[i], lsq[i]
        );
    }
    eprintln!("largest six-point vs least-squares difference with 6 points: {worst_six_vs_lsq_6:e} mm");
    assert!(worst_six_vs_lsq_6 < 1e-6, "with 3+2+1 points both methods must agree");
    assert!(lsq[1] < six[1] && lsq[2] < six[2], "least squares must beat the six-point method on the same points: {six:?} {lsq:?}");
    assert!(lsq[0] > lsq[1] && lsq[1] > lsq[2], "more points must help: {lsq:?}");
}

// 4. Degenerate layouts and touches, and the predicted error of good and poor layouts.
#[test]
fn degenerate_layouts_are_typed_errors() {
    let [top, front, side] = example_faces();
    let collinear = vec![p(10.0, 10.0, 0.0), p(30.0, 10.0, 0.0), p(50.0, 10.0, 0.0)];
    assert!(matches!(TouchLayout::new([collinear, front.clone(), side.clone()]), Err(GeometryError::Degenerate(_))));
    assert_eq!(TouchLayout::new([top.clone(), vec![], vec![]]), Err(GeometryError::TooFewPoints { face: 1, needed: 2, got: 0 }));
    assert_eq!(
        TouchLayout::new([top[..2].to_vec(), front.clone(), side.clone()]),
        Err(GeometryError::TooFewPoints { face: 0, needed: 3, got: 2 })
    );
    assert_eq!(TouchLayout::new([top.clone(), front.clone(), vec![]]), Err(GeometryError::TooFewPoints { face: 2, needed: 1, got: 0 }));
    // Two front points one above the other span no horizontal direction: face 1 could be parallel to
    // the top face, or any vertical plane through them.
    let vertical = vec![p(10.0, -5.0, -15.0), p(10.0, -5.0, -35.0)];
    assert!(matches!(TouchLayout::new([top.clone(), vertical, side.clone()]), Err(GeometryError::Degenerate(_))));
    let mut with_nan = example_faces();
    with_nan[2][0].z = f64::NAN;
    assert!(matches!(TouchLayout::new(with_nan), Err(GeometryError::Degenerate(_))));
    // A side point level with the middle of the other points leaves "outside" undefined.
    let middle = vec![p(30.0, 20.0, -15.0)];
    let middle_error = TouchLayout::new([top.clone(), front.clone(), middle]);
    assert!(matches!(middle_error, Err(GeometryError::Degenerate(_))), "{middle_error:?}");

    // Measured touches that are collinear on the top face are refused by both fits.
    let layout = example_layout();
    let mut touches = ideal_touches(&layout, &Isometry3::identity(), TIP_RADIUS);
    touches.faces[0] = vec![p(0.0, 0.0, 5.0), p(10.0, 0.0, 5.0), p(20.0, 0.0, 5.0)];
    for result in [
        fine_pose_six_point(&layout, &touches, TIP_RADIUS, &Isometry3::identity()),
        fine_pose_least_squares(&layout, &touches, TIP_RADIUS, &Isometry3::identity()),
    ] {
        let error = result.unwrap_err();
        assert!(matches!(error, GeometryError::Degenerate(_)));
        assert!(error.to_string().contains("collinear"), "{error}");
    }
    let mut missing = ideal_touches(&layout, &Isometry3::identity(), TIP_RADIUS);
    missing.faces[1].pop();
    assert_eq!(
        fine_pose_least_squares(&layout, &missing, TIP_RADIUS, &Isometry3::identity()),
        Err(GeometryError::TooFewPoints { face: 1, needed: 2, got: 1 })
    );
}

/// An arm that neither turns nor scatters.
fn still_arm() -> ArmErrors {
    ArmErrors { world_from_base: UnitQuaternion::identity(), sigma: 0.0, level_tool: false }
}

/// `cv + touch` by the arm that places, at the handover, with the contact noise the only error:
/// what the fit alone does.
fn touching(layout: &TouchLayout, sigma: f64) -> Placing {
    Placing {
        rough: Rough::Cv,
        inst_from_marker: layout.marker_from_inst().inverse(),
        touch: Some(Probing { layout: layout.clone(), tip_radius: TIP_RADIUS, contact_sigma: sigma, approach: 10.0 }),
        localizer: Some(still_arm()),
        placer: still_arm(),
        same_arm: true,
        world_from_inst: Isometry3::translation(600.0, 100.0, 80.0),
        inst_from_handover: handover(),
        inst_from_target: handover(),
    }
}

fn contact_only(layout: &TouchLayout, sigma: f64, samples: usize, seed: u64) -> Prediction {
    predict_placement(&touching(layout, sigma), &ErrorModel::EXACT, None, samples, seed).expect("a valid placement")
}

#[test]
fn predicted_error_is_small_for_the_example_and_large_for_a_cramped_layout() {
    let example = contact_only(&example_layout(), 0.1, 2000, 11);
    // Every point within 5 mm of its neighbours. The face normals are then measured over a 5 mm
    // baseline instead of 40 mm: a 0.1 mm error across 5 mm tilts a normal by about 0.02 rad
    // (1.1°), and a 100 mm lever arm turns that into about 2 mm at the handover, per axis, before
    // taking the 95th percentile. The example's 40 mm baselines give eight times less.
    let cramped_layout = TouchLayout::new([
        vec![p(0.0, 0.0, 0.0), p(5.0, 0.0, 0.0), p(2.5, 4.33, 0.0)],
        vec![p(0.0, -1.0, -3.0), p(5.0, -1.0, -3.0)],
        vec![p(6.0, 2.0, -3.0)],
    ])
    .unwrap();
    assert!((cramped_layout.marker_from_inst().translation.vector - Vector3::new(6.0, -1.0, 0.0)).norm() < 1e-12);
    let cramped = contact_only(&cramped_layout, 0.1, 2000, 11);
    eprintln!(
        "predicted 95% handover error, sigma 0.1 mm, handover 100 mm from the corner: example layout {:.3} mm / {:.3}°, 5 mm layout {:.3} mm / {:.3}°",
        example.position_95, example.angle_95, cramped.position_95, cramped.angle_95
    );
    assert_eq!(example.samples, 2000);
    assert!(example.position_95 < 1.0, "{example:?}");
    assert!(cramped.position_95 > 1.5, "{cramped:?}");
    assert!(cramped.position_95 > 4.0 * example.position_95 && cramped.angle_95 > 4.0 * example.angle_95);
}

#[test]
fn prediction_is_zero_without_noise_and_scales_with_it() {
    let layout = example_layout();
    // Without contact noise every sample fits the ideal touches, which give the true pose: the
    // predicted error is zero but for rounding.
    let exact = contact_only(&layout, 0.0, 200, 5);
    assert!(exact.position_95 < 1e-9 && exact.angle_95 < 1e-9, "{exact:?}");
    // The same seed draws the same standard normal deviates, and N(0, σ²) scales them by σ: at
    // 2σ every touch moves exactly twice as far. The least-squares fit is linear in the touches
    // to first order, so every sample's error, and the 95th percentile of them, doubles; the
    // second-order terms are of relative size σ over the layout's 40 mm baseline (0.5 % at
    // 0.2 mm), well inside the 3 % allowed here.
    let one = contact_only(&layout, 0.1, 200, 5);
    let two = contact_only(&layout, 0.2, 200, 5);
    assert!(one.position_95 > 0.0 && one.angle_95 > 0.0, "{one:?}");
    let position = two.position_95 / one.position_95;
    let angle = two.angle_95 / one.angle_95;
    assert!((position - 2.0).abs() < 0.06, "position error ×{position} for twice the noise ({one:?}, {two:?})");
    assert!((angle - 2.0).abs() < 0.06, "angle error ×{angle} for twice the noise ({one:?}, {two:?})");
    // Twice as many samples do not change what is predicted beyond sampling error (the seeded
    // figures differ, but the 95th percentile of 400 and of 200 draws of one distribution stay
    // within a fifth of each other).
    let more = contact_only(&layout, 0.1, 400, 6);
    assert_eq!(more.samples, 400);
    assert!((more.position_95 / one.position_95 - 1.0).abs() < 0.2, "{one:?} vs {more:?}");
}

/// The radius within which 95 % of points (x, y) fall when x and y are independent and each the
/// difference of two uniform draws in ±h, i.e. triangular on [−2h, 2h] with density
/// (2h − |t|) / (4h²): the probability inside radius r integrated on a grid (midpoint rule,
/// 800 × 800 cells over the quarter square, by symmetry), then r found by bisection.
fn triangular_radius_95(h: f64) -> f64 {
    let w = 2.0 * h;
    let n = 800;
    let cell = w / n as f64;
    let density = |t: f64| (w - t.abs()) / (w * w);
    let inside = |r: f64| {
        let mut total = 0.0;
        for i in 0..n {
            let x = (i as f64 + 0.5) * cell;
            for j in 0..n {
                let y = (j as f64 + 0.5) * cell;
                if x * x + y * y <= r * r {
                    total += density(x) * density(y) * cell * cell;
                }
            }
        }
        4.0 * total
    };
    let (mut lo, mut hi) = (0.0, w * std::f64::consts::SQRT_2);
    for _ in 0..30 {
        let mid = 0.5 * (lo + hi);
        if inside(mid) < 0.95 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

#[test]
fn two_arms_see_the_difference_of_their_mounts_and_one_arm_none() {
    // Only the mounts are off (±0.5 mm per axis), the touches exact. The arm that touches reads
    // the instrument shifted by its own mount error, and the arm that places puts the plate off
    // by its own: the placement is off by the difference of two uniform draws per axis, and the
    // 95th percentile of its x–y length is that of two triangular components on ±1 mm.
    let errors = ErrorModel { mount_mm: 0.5, ..ErrorModel::EXACT };
    let mut two = touching(&example_layout(), 0.0);
    two.same_arm = false;
    let expected = triangular_radius_95(0.5);
    let predicted = predict_placement(&two, &errors, None, SAMPLES, 3).unwrap();
    assert!((predicted.position_95 / expected - 1.0).abs() < 0.03, "{} against {expected}", predicted.position_95);
    assert!(predicted.angle_95 < 1e-9, "a mount error is a shift: {predicted:?}");
    assert_eq!(predicted.position_sources.first().map(|s| s.0), Some(Source::Mounts));
    // One arm touches and places: its mount error shifts the instrument it finds and the plate it
    // puts down alike.
    let one = predict_placement(&touching(&example_layout(), 0.0), &errors, None, 200, 3).unwrap();
    assert!(one.position_95 < 1e-9, "{one:?}");
}

#[test]
fn the_placing_arms_scatter_alone_is_rayleigh_and_shares_add_as_variances() {
    // Normal scatter of σ per axis along a turned base, seen in a handover frame turned upside
    // down: the x–y error is still two independent N(0, σ²) components, whose length has the
    // Rayleigh 95th percentile σ·√(−2 ln 0.05) = 2.4477σ.
    let sigma = 0.2;
    let mut placing = touching(&example_layout(), 0.0);
    placing.placer = ArmErrors {
        world_from_base: rotation_from_rpy(Degrees::new(0.0), Degrees::new(0.0), Degrees::new(90.0)),
        sigma,
        level_tool: false,
    };
    placing.same_arm = false;
    placing.inst_from_handover = handover() * Isometry3::rotation(Vector3::x() * std::f64::consts::PI);
    placing.inst_from_target = placing.inst_from_handover;
    let rayleigh = sigma * (-2.0 * 0.05f64.ln()).sqrt();
    let alone = predict_placement(&placing, &ErrorModel::EXACT, None, SAMPLES, 4).unwrap();
    assert!((alone.position_95 / rayleigh - 1.0).abs() < 0.03, "{} against {rayleigh}", alone.position_95);
    // With the mounts too: per axis the mounts' difference has variance 2 × 0.5²/3 = 1/6 mm², the
    // arm's σ² = 0.04 mm², so the mounts hold (1/6) / (1/6 + 0.04) = 80.6 % of the spread.
    let errors = ErrorModel { mount_mm: 0.5, ..ErrorModel::EXACT };
    let both = predict_placement(&placing, &errors, None, SAMPLES, 4).unwrap();
    let mounts = both.position_sources.iter().find(|s| s.0 == Source::Mounts).map(|s| s.1).unwrap_or(0.0);
    let arm = both.position_sources.iter().find(|s| s.0 == Source::PlacingArm).map(|s| s.1).unwrap_or(0.0);
    assert!((mounts - 0.806).abs() < 0.02 && (arm - 0.194).abs() < 0.02, "{:?}", both.position_sources);
    // The share outside a tolerance: a 0.1 mm circle holds 1 − e^(−0.1²/(2·0.2²)) = 11.75 % of the
    // arm's scatter alone.
    let tolerance = Tolerance { position: Millimetres::new(0.1), angle: None };
    let outside = predict_placement(&placing, &ErrorModel::EXACT, Some(&tolerance), SAMPLES, 4).unwrap().outside.unwrap();
    assert!((outside - 0.8825).abs() < 0.02, "{outside}");
}

#[test]
fn the_checkers_sample_count_keeps_the_95th_percentile_stable_over_seeds() {
    // The CMC reader's layout with every default error: the figure the checker warns with must
    // not move by more than a few percent with the seed. The 95th percentile of 4,000 draws has a
    // relative standard error of about 1.2 % for an error whose length is Rayleigh-like (√(0.95 ×
    // 0.05 / 4000) over the density at the 95th percentile, 0.122/σ, over 2.45σ); eight seeds stay
    // within ±4 % of their mean.
    let layout = TouchLayout::new([
        vec![p(10.0, 10.0, 0.0), p(95.0, 10.0, 0.0), p(50.0, 90.0, 0.0)],
        vec![p(10.0, -5.0, -20.0), p(95.0, -5.0, -20.0)],
        vec![p(110.0, 45.0, -20.0)],
    ])
    .unwrap();
    let arm = |sigma| ArmErrors { world_from_base: UnitQuaternion::identity(), sigma, level_tool: false };
    let handover = Isometry3::from_parts(
        Translation3::new(-105.0, -150.0, 15.0),
        rotation_from_rpy(Degrees::new(180.0), Degrees::new(0.0), Degrees::new(0.0)),
    );
    let placing = Placing {
        rough: Rough::Cv,
        inst_from_marker: layout.marker_from_inst().inverse(),
        touch: Some(Probing { layout, tip_radius: TIP_RADIUS, contact_sigma: 0.1, approach: 10.0 }),
        localizer: Some(arm(0.05)),
        placer: arm(0.05),
        same_arm: false,
        world_from_inst: Isometry3::translation(580.0, 120.0, 90.0),
        inst_from_handover: handover,
        inst_from_target: handover,
    };
    let runs: Vec<Prediction> =
        (0..8).map(|seed| predict_placement(&placing, &ErrorModel::DEFAULT, None, SAMPLES, seed).unwrap()).collect();
    for figure in [|p: &Prediction| p.position_95, |p: &Prediction| p.angle_95] {
        let values: Vec<f64> = runs.iter().map(figure).collect();
        let mean = values.iter().sum::<f64>() / values.len() as f64;
        let spread = values.iter().map(|v| (v / mean - 1.0).abs()).fold(0.0, f64::max);
        eprintln!("95th percentiles over seeds: {values:.4?}, at most {:.1} % from their mean", spread * 100.0);
        assert!(spread < 0.04, "{values:?}");
    }
}

// 5. Rotation-aware averaging.
#[test]
fn averaging_is_rotation_aware() {
    let theta = 0.4;
    let axis = Vector3::new(1.0, -2.0, 0.5);
    let plus = Isometry3::new(Vector3::new(1.0, 2.0, 3.0), axis.normalize() * theta);
    let minus = Isometry3::new(Vector3::new(3.0, -2.0, 5.0), -axis.normalize() * theta);
    let mean = average_poses(&[plus, minus]).unwrap();
    assert!(mean.rotation.angle() < 1e-12, "{mean:?}");
    assert!((mean.translation.vector - Vector3::new(2.0, 0.0, 4.0)).norm() < 1e-12);

    // Yaw 179° and −179° are 2° apart across the ±180° seam; their mean is 180°. Averaging the yaw
    // angles as numbers would give 0°, the opposite direction.
    let a = pose(Vector3::zeros(), 0.0, 0.0, 179.0);
    let b = pose(Vector3::zeros(), 0.0, 0.0, -179.0);
    let naive_yaw = (rpy_of(&a.rotation).2.get() + rpy_of(&b.rotation).2.get()) / 2.0;
    assert!(naive_yaw.abs() < 1e-9);
    let mean = average_poses(&[a, b]).unwrap();
    let half_turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI);
    assert!(mean.rotation.angle_to(&half_turn) < 1e-12, "{:?}", rpy_of(&mean.rotation));

    // q and −q are one rotation; the mean must not cancel them.
    let q = rotation_from_rpy(Degrees::new(6.0), Degrees::new(11.0), Degrees::new(17.0));
    let negated = UnitQuaternion::new_unchecked(-q.into_inner());
    let mean =
        average_poses(&[Isometry3::from_parts(Translation3::identity(), q), Isometry3::from_parts(Translation3::identity(), negated)])
            .unwrap();
    assert!(mean.rotation.angle_to(&q) < 1e-12);
    // The sign follows the first sample.
    assert!(mean.rotation.coords.dot(&q.coords) > 0.0);

    assert_eq!(average_poses(&[]), None);
}

// 6. IQR rejection and quartiles.
#[test]
fn iqr_rejects_exactly_the_gross_outliers_in_a_window_of_thirty() {
    // 27 good samples spread evenly (a different stride per coordinate mixes them), so no tail can
    // reach a fence: evenly spread values over a width w have IQR ≈ w/2 and fences ≈ w/4 beyond the
    // ends. Yaw spreads by ±0.2°, so its angles from the medoid are spread evenly too.
    let good = |i: usize, stride: usize| ((i * stride) % 27) as f64 / 26.0 - 0.5;
    let mut window: Vec<Isometry3<f64>> = (0..27)
        .map(|i| pose(Vector3::new(500.0 + good(i, 1), 200.0 + 0.5 * good(i, 5), 30.0 + good(i, 11)), 0.0, 0.0, 45.0 + 0.4 * good(i, 13)))
        .collect();
    let outliers = [
        (4, pose(Vector3::new(540.0, 200.0, 30.0), 0.0, 0.0, 45.0)),
        (17, pose(Vector3::new(500.0, 200.0, 0.0), 0.0, 0.0, 45.0)),
        (25, pose(Vector3::new(500.0, 200.0, 30.0), 15.0, 0.0, 45.0)),
    ];
    for (index, outlier) in outliers {
        window.insert(index, outlier);
    }
    assert_eq!(window.len(), 30);
    let kept = iqr_inliers(&window, 1.5);
    let expected: Vec<usize> = (0..30).filter(|i| ![4, 17, 25].contains(i)).collect();
    assert_eq!(kept, expected);
    let filtered = filtered_mean(&window, 1.5).unwrap();
    assert_eq!((filtered.kept, filtered.rejected), (27, 3));
    // The good samples are symmetric about (500, 200, 30) and yaw 45°, so that is their mean.
    let centre = pose(Vector3::new(500.0, 200.0, 30.0), 0.0, 0.0, 45.0);
    let (dp, da) = pose_error(&filtered.pose, &centre);
    assert!(dp < 1e-9 && da < 1e-9, "{dp} mm, {da} rad");
}

#[test]
fn quartiles_use_linear_interpolation_between_order_statistics() {
    // Convention: the p-quantile of n sorted values sits at zero-based position (n − 1)·p. For 1..=9
    // that is positions 2, 4 and 6 exactly.
    let values: Vec<f64> = (1..=9).map(f64::from).collect();
    assert_eq!(quartiles(&values), Some((3.0, 5.0, 7.0)));
    // Hand-computed with interpolation, n = 6 of 10, 20, …, 60 (unsorted): Q1 at 1.25 → 20 + 0.25·10
    // = 22.5, median at 2.5 → 35, Q3 at 3.75 → 40 + 0.75·10 = 47.5.
    assert_eq!(quartiles(&[60.0, 10.0, 40.0, 20.0, 50.0, 30.0]), Some((22.5, 35.0, 47.5)));
}

// 7. Handover and pose error in closed form.
#[test]
fn handover_and_pose_error_in_closed_form() {
    // The instrument corner at (100, 0, 0), turned 90° about z: the inst x axis points along world
    // y. A handover 10 mm along inst x and 5 mm up is at (100, 10, 5), turned the same way.
    let world_from_inst = pose(Vector3::new(100.0, 0.0, 0.0), 0.0, 0.0, 90.0);
    let handover = handover_in_world(&world_from_inst, &Isometry3::translation(10.0, 0.0, 5.0));
    assert!((handover.translation.vector - Vector3::new(100.0, 10.0, 5.0)).norm() < 1e-12);
    assert!(handover.rotation.angle_to(&world_from_inst.rotation) < 1e-12);

    let a = Isometry3::identity();
    let b = Isometry3::new(Vector3::new(3.0, 4.0, 0.0), Vector3::x() * 0.25);
    let (dp, da) = pose_error(&a, &b);
    assert!((dp - 5.0).abs() < 1e-12 && (da - 0.25).abs() < 1e-12);
    // A tiny angle must come out accurately, not rounded to zero or to 1e-8.
    let (_, tiny) = pose_error(&b, &(b * Isometry3::rotation(Vector3::y() * 1e-10)));
    assert!((tiny - 1e-10).abs() < 1e-15, "{tiny:e}");
    assert_eq!(pose_error(&b, &b), (0.0, 0.0));
}

/// Placements of every strategy over drawn cells (arms turned on their mounts, a 4-axis placing
/// arm, one arm or two, quiet and noisy probes, spread and cramped layouts, the default errors),
/// each predicted by the linear model and by full draws of the chain.
fn drawn_placings() -> Vec<(String, Placing)> {
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    let mut out = Vec::new();
    for case in 0..12 {
        let mut between = |lo: f64, hi: f64| lo + (hi - lo) * rng.random::<f64>();
        let spread = between(6.0, 90.0);
        let depth = between(4.0, 25.0);
        let layout = TouchLayout::new([
            vec![p(0.0, 0.0, 0.0), p(spread, 0.0, 0.0), p(spread / 2.0, 0.8 * spread, 0.0)],
            vec![p(0.0, -1.0, -depth), p(spread, -1.0, -depth)],
            vec![p(spread + 1.0, 0.4 * spread, -depth)],
        ])
        .expect("a valid layout");
        let turned = |yaw: f64| rotation_from_rpy(Degrees::new(0.0), Degrees::new(0.0), Degrees::new(yaw));
        let localizer = ArmErrors { world_from_base: turned(between(-60.0, 60.0)), sigma: between(0.02, 0.1), level_tool: false };
        let placer = ArmErrors { world_from_base: turned(between(-60.0, 60.0)), sigma: between(0.02, 0.1), level_tool: case % 3 == 2 };
        let (rough, touch) =
            [(Rough::Cv, true), (Rough::Vl, true), (Rough::VlCv, true), (Rough::Cv, false), (Rough::Vl, false), (Rough::VlCv, false)]
                [case % 6];
        let handover = Isometry3::from_parts(
            Translation3::new(-between(40.0, 120.0), -between(60.0, 160.0), between(5.0, 20.0)),
            rotation_from_rpy(Degrees::new(180.0), Degrees::new(0.0), Degrees::new(between(-30.0, 30.0))),
        );
        let placing = Placing {
            rough,
            inst_from_marker: layout.marker_from_inst().inverse(),
            touch: touch.then(|| Probing { layout, tip_radius: TIP_RADIUS, contact_sigma: between(0.05, 0.3), approach: 10.0 }),
            localizer: Some(localizer),
            placer,
            same_arm: case % 4 == 1,
            world_from_inst: Isometry3::from_parts(
                Translation3::new(between(450.0, 650.0), between(-100.0, 150.0), 80.0),
                turned(between(-25.0, 25.0)),
            ),
            inst_from_handover: handover,
            inst_from_target: handover * Isometry3::translation(0.0, 0.0, between(0.0, 10.0)),
        };
        out.push((format!("case {case}: {rough:?}{} spread {spread:.0} mm", if touch { " + touch" } else { "" }), placing));
    }
    out
}

#[test]
fn the_linear_model_agrees_with_full_draws_of_the_chain() {
    // The prediction linearizes the chain (a few dozen fits) where the Monte Carlo fits every one
    // of its draws. The Monte Carlo's own figures move by about 0.6 % over seeds at 20,000 draws
    // and the linear model's by 1.2 % at SAMPLES; the two stay within 5 % of each other, for the
    // figure and for the share outside a tolerance set near it. A chain the linear model does not
    // follow (a `vl` localization whose touches, displaced by docking and the disturbance, land
    // on the wrong face now and then: gross errors no linear model has) is drawn in full, and
    // agrees all the same.
    let mut linearized = 0;
    for (name, placing) in drawn_placings() {
        let linear = predict_placement(&placing, &ErrorModel::DEFAULT, None, SAMPLES, 1).unwrap();
        let full = predict_placement_monte_carlo(&placing, &ErrorModel::DEFAULT, None, 20_000, 2).unwrap();
        eprintln!(
            "{name}: linear {:.3} mm {:.3} deg ({:?}), full draws {:.3} mm {:.3} deg",
            linear.position_95, linear.angle_95, linear.method, full.position_95, full.angle_95
        );
        assert_eq!(full.method, Method::MonteCarlo);
        if linear.method != Method::MonteCarlo {
            linearized += 1;
        }
        for (a, b, what) in [(linear.position_95, full.position_95, "position"), (linear.angle_95, full.angle_95, "angle")] {
            assert!((a / b - 1.0).abs() < 0.05, "{name}: {what} {a} against {b}");
        }
        let tolerance = Tolerance { position: Millimetres::new(full.position_95 * 0.8), angle: None };
        let linear = predict_placement(&placing, &ErrorModel::DEFAULT, Some(&tolerance), SAMPLES, 3).unwrap().outside.unwrap();
        let full = predict_placement_monte_carlo(&placing, &ErrorModel::DEFAULT, Some(&tolerance), 20_000, 4).unwrap().outside.unwrap();
        assert!((linear - full).abs() < 0.015, "{name}: {linear} outside against {full}");
    }
    assert!(linearized >= 8, "only {linearized} of 12 placements linearized");
}

#[test]
fn a_chain_the_linear_model_cannot_follow_is_drawn_in_full() {
    // A placing arm that levels its tool, sent to a target tilted right at the tilt it levels:
    // half of the draws are levelled and half are not, a step no linear model follows. The
    // checked draws see it, and every sample is a full draw.
    let mut placing = touching(&example_layout(), 0.1);
    placing.placer = ArmErrors { world_from_base: UnitQuaternion::identity(), sigma: 0.05, level_tool: true };
    placing.same_arm = false;
    let tilt = labflow_cell::limits::LEVELLED_TILT.get().to_radians();
    placing.inst_from_target = handover() * Isometry3::rotation(Vector3::x() * tilt);
    let prediction = predict_placement(&placing, &ErrorModel::DEFAULT, None, SAMPLES, 5).unwrap();
    assert_eq!(prediction.method, Method::MonteCarlo, "{prediction:?}");
    let full = predict_placement_monte_carlo(&placing, &ErrorModel::DEFAULT, None, SAMPLES, 5).unwrap();
    assert_eq!(prediction.position_95, full.position_95);
}
