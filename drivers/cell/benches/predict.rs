//! The checker's prediction of a placement's error (W0308): `SAMPLES` Monte Carlo draws of every
//! error the simulator models, each a least-squares fit of six noisy touches, as `labflow check`
//! runs it once for every station, strategy and pair of arms.

use criterion::{criterion_group, criterion_main, Criterion};
use labflow_cell::geometry::{predict_placement, ArmErrors, Placing, Probing, Rough, TouchLayout, SAMPLES};
use labflow_cell::twin::ErrorModel;
use nalgebra::{Isometry3, Point3, UnitQuaternion};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    // The layout of DESIGN.md: three points on the top face, two on the front, one on the side.
    let layout = TouchLayout::new([
        vec![Point3::new(10.0, 10.0, 0.0), Point3::new(50.0, 10.0, 0.0), Point3::new(30.0, 50.0, 0.0)],
        vec![Point3::new(10.0, -5.0, -15.0), Point3::new(50.0, -5.0, -15.0)],
        vec![Point3::new(65.0, 20.0, -15.0)],
    ])
    .expect("a valid layout");
    let handover = Isometry3::translation(-60.0, 80.0, 0.0);
    let arm = ArmErrors { world_from_base: UnitQuaternion::identity(), sigma: 0.05, level_tool: false };
    let placing = Placing {
        rough: Rough::Cv,
        inst_from_marker: layout.marker_from_inst().inverse(),
        touch: Some(Probing { layout, tip_radius: 5.0, contact_sigma: 0.1, approach: 10.0 }),
        localizer: Some(arm.clone()),
        placer: arm,
        same_arm: false,
        world_from_inst: Isometry3::translation(500.0, 0.0, 0.0),
        inst_from_handover: handover,
        inst_from_target: handover,
    };
    c.bench_function("predict a cv + touch placement (SAMPLES draws, 6 touches, two arms)", |b| {
        b.iter(|| predict_placement(black_box(&placing), &ErrorModel::DEFAULT, None, SAMPLES, 5).map(|p| p.position_95))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
