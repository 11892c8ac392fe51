//! The executor and the simulated lab: a dry-run of the five-cycle CMC protocol, the executor's
//! own cost per step, Monte Carlo throughput, and the cost of a script function: one call, and
//! compiling a program's scripts (what each run and each check pays once).

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use labflow_check::loader::DiskFileSystem;
use labflow_check::plan::{Expr, Plan, PlanValue, Resource, Step, StepKind};
use labflow_check::script::ScriptRuntime;
use labflow_check::source::Location;
use labflow_check::value::RtValue;
use labflow_runtime::dryrun::{dry_run, monte_carlo, DryRunOptions};
use std::hint::black_box;
use std::path::Path;

fn cmc() -> Plan {
    // Benches run from the crate's directory.
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../protocols/cmc.lab");
    let checked = labflow_check::check_file(&path, &DiskFileSystem).expect("readable");
    checked.plan(None, &[]).expect("plans")
}

/// A plan of `n` trivial steps: `let x = 1`, one after another.
fn trivial(n: usize) -> Plan {
    let location = Location { file: "generated".to_string(), line: 1, column: 1, end_line: 1, end_column: 1 };
    let steps = (0..n)
        .map(|i| Step {
            id: i as u32,
            location: location.clone(),
            span: (0, 0),
            resources: vec![Resource::Var("x".to_string())],
            reads: Vec::new(),
            barrier: false,
            kind: StepKind::Let { name: "x".to_string(), value: Expr::Const { value: PlanValue::Count { value: 1 } } },
            on_failure: None,
        })
        .collect();
    Plan {
        format: labflow_check::plan::FORMAT.to_string(),
        protocol: "trivial".to_string(),
        source: "generated".to_string(),
        params: Vec::new(),
        lab: Default::default(),
        steps,
        scripts: Default::default(),
    }
}

fn bench(c: &mut Criterion) {
    let plan = cmc();
    let options = DryRunOptions::default();
    let mut group = c.benchmark_group("dry-run");
    group.sample_size(20);
    group.bench_function("five-cycle CMC, one run", |b| b.iter(|| black_box(dry_run(&plan, &options)).run.steps));
    group.finish();

    let mut group = c.benchmark_group("executor");
    group.sample_size(10);
    let steps = 1_000_000;
    let big = trivial(steps);
    let mut quiet = DryRunOptions::default();
    quiet.exec.timeline = false;
    group.throughput(Throughput::Elements(steps as u64));
    group.bench_function("1,000,000 trivial steps", |b| {
        b.iter(|| {
            let result = dry_run(&big, &quiet);
            assert_eq!(result.run.steps, steps as u64);
            result.run.steps
        })
    });
    group.finish();

    let mut group = c.benchmark_group("monte carlo");
    group.sample_size(10);
    group.throughput(Throughput::Elements(1000));
    group.bench_function("1,000 CMC runs on 2 threads", |b| b.iter(|| monte_carlo(&plan, &options, 1000, 2, &|_| {}).runs));
    group.finish();

    let qr = {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../protocols/qr_sort.lab");
        labflow_check::check_file(&path, &DiskFileSystem).expect("readable").plan(None, &[]).expect("plans")
    };
    let limits = qr.lab.script_limits;
    let mut group = c.benchmark_group("scripts");
    group.bench_function("compile the QR protocol's scripts", |b| {
        b.iter(|| ScriptRuntime::new(black_box(&qr.scripts), &limits, 0).expect("compiles"))
    });
    let runtime = ScriptRuntime::new(&qr.scripts, &limits, 0).expect("compiles");
    let label = [RtValue::Text(" c ".to_string())];
    group.bench_function("one call of bin_for", |b| {
        b.iter(|| labflow_runtime::scripts::call(&runtime, "bin_for", black_box(&label)).expect("runs"))
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
