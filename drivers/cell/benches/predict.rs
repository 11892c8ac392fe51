//! The checker's prediction of a touch layout's handover error (W0308): 200 Monte Carlo samples,
//! each a least-squares fit of six noisy touches, as `labflow check` runs it for every station.

use criterion::{criterion_group, criterion_main, Criterion};
use labflow_cell::geometry::{predict_handover_error, TouchLayout};
use nalgebra::{Isometry3, Point3};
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
    c.bench_function("predict handover error (200 samples, 6 touches)", |b| {
        b.iter(|| predict_handover_error(black_box(&layout), 5.0, &handover, 0.1, 200, 5).map(|p| p.position_95))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
