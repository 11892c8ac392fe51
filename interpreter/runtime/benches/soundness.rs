//! The differential soundness test as a benchmark: generated programs through check, plan and an
//! exact dry-run (see `labflow_runtime::soundness`). Each iteration judges 200 new
//! programs, so a long benchmark run is also a long soundness run: any unsound verdict panics.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use labflow_runtime::soundness::{self, Verdict};
use std::cell::Cell;

const PER_ITERATION: u64 = 200;

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("soundness");
    group.sample_size(10);
    group.throughput(Throughput::Elements(PER_ITERATION));
    let next = Cell::new(1_000_000_000u64);
    group.bench_function("generate, check, plan and dry-run a program", |b| {
        b.iter(|| {
            let first = next.get();
            next.set(first + PER_ITERATION);
            for seed in first..first + PER_ITERATION {
                if let (program, Verdict::Unsound(why)) = soundness::case(seed) {
                    panic!("seed {seed}: {why}\n{}", program.source);
                }
            }
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
