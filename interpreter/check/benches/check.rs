//! Parse and check a generated 100,000-line protocol (see `labflow_check::generate`).

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use labflow_check::loader::FileSystem;
use std::hint::black_box;
use std::path::Path;

struct NoFiles;

impl FileSystem for NoFiles {
    fn read(&self, path: &Path) -> std::io::Result<String> {
        Err(std::io::Error::new(std::io::ErrorKind::NotFound, format!("{}", path.display())))
    }
}

fn bench(c: &mut Criterion) {
    let source = labflow_check::generate::long_protocol(100_000);
    let lines = source.lines().count();
    let mut group = c.benchmark_group("100k-line protocol");
    group.sample_size(10);
    group.throughput(Throughput::Bytes(source.len() as u64));
    group.bench_function(format!("parse ({lines} lines)"), |b| {
        b.iter(|| labflow_check::grammar::parse(labflow_check::grammar::FileId(0), black_box(&source)).map(|m| m.items.len()))
    });
    group.bench_function(format!("parse + check ({lines} lines)"), |b| {
        b.iter(|| {
            let checked = labflow_check::check("long.lab", black_box(&source), None, &NoFiles);
            assert_eq!(checked.diagnostics.len(), 0, "{:?}", checked.diagnostics.first());
            checked.diagnostics.len()
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
