//! Whole-process wall time of the `labflow` command, as a person or an editor meets it: the
//! executable started, its libraries loaded, the work done, the process gone. `--version`,
//! `check` and `plan` of the CMC protocol, a dry-run of the scanner protocol, and a language
//! server answering `initialize` over stdio (Content-Length framed JSON-RPC, from the spawn to the
//! reply). Run from the repository's root (`cargo bench --bench startup`).

use criterion::{criterion_group, criterion_main, Criterion};
use std::io::{BufRead, BufReader, Write};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const LABFLOW: &str = env!("CARGO_BIN_EXE_labflow");

fn run(args: &[&str]) {
    let status =
        Command::new(LABFLOW).args(args).stdin(Stdio::null()).stdout(Stdio::null()).stderr(Stdio::null()).status().expect("labflow starts");
    assert!(status.code().is_some_and(|c| c <= 1), "labflow {args:?}: {status}");
}

/// One LSP message, framed.
fn frame(json: &str) -> Vec<u8> {
    format!("Content-Length: {}\r\n\r\n{json}", json.len()).into_bytes()
}

/// Reads one framed message.
fn message(reader: &mut impl BufRead) -> String {
    let mut length = 0;
    loop {
        let mut line = String::new();
        assert!(reader.read_line(&mut line).expect("reads a header") > 0, "the server closed its output");
        let line = line.trim_end();
        if line.is_empty() {
            break;
        }
        if let Some(n) = line.strip_prefix("Content-Length:") {
            length = n.trim().parse().expect("a length");
        }
    }
    let mut body = vec![0; length];
    reader.read_exact(&mut body).expect("reads a body");
    String::from_utf8(body).expect("UTF-8")
}

/// From the spawn to the `initialize` reply; then the server is shut down (not timed).
fn lsp_initialize() -> Duration {
    let start = Instant::now();
    let mut child = Command::new(LABFLOW)
        .arg("lsp")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("labflow lsp starts");
    let mut stdin = child.stdin.take().expect("stdin");
    let mut stdout = BufReader::new(child.stdout.take().expect("stdout"));
    stdin
        .write_all(&frame(r#"{"jsonrpc":"2.0","id":1,"method":"initialize","params":{"processId":null,"rootUri":null,"capabilities":{}}}"#))
        .expect("writes initialize");
    loop {
        let reply = message(&mut stdout);
        if reply.contains(r#""id":1"#) {
            break;
        }
    }
    let elapsed = start.elapsed();
    let _ = stdin.write_all(&frame(r#"{"jsonrpc":"2.0","method":"initialized","params":{}}"#));
    let _ = stdin.write_all(&frame(r#"{"jsonrpc":"2.0","id":2,"method":"shutdown"}"#));
    let _ = stdin.write_all(&frame(r#"{"jsonrpc":"2.0","method":"exit"}"#));
    drop(stdin);
    let _ = child.wait();
    elapsed
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("startup");
    group.sample_size(20);
    group.measurement_time(Duration::from_secs(5));
    group.bench_function("--version", |b| b.iter(|| run(&["--version"])));
    group.bench_function("check cmc.lab", |b| b.iter(|| run(&["check", "protocols/cmc.lab"])));
    group.bench_function("plan cmc.lab", |b| b.iter(|| run(&["plan", "protocols/cmc.lab"])));
    group.bench_function("dry-run scanner_pick.lab", |b| b.iter(|| run(&["dry-run", "protocols/scanner_pick.lab"])));
    group.bench_function("lsp initialize", |b| b.iter_custom(|n| (0..n).map(|_| lsp_initialize()).sum()));
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
