//! One failing fixture per diagnostic code, under `tests/fixtures/CODE.lab`.
//!
//! Every `//~ CODE` annotation must be matched by a diagnostic with that code whose primary span
//! starts on the annotated line, and every diagnostic must be annotated. The rendered output is
//! compared with `CODE.stderr` beside the fixture, so a reviewer sees the source and what the
//! user sees side by side; `BLESS=1 cargo test --test fixtures` rewrites the `.stderr` files.

use labflow::render::{self, Style};
use labflow_check::check_file;
use labflow_check::loader::DiskFileSystem;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

fn fixtures() -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir("tests/fixtures")
        .expect("tests/fixtures exists")
        .map(|e| e.expect("a directory entry").path())
        .filter(|p| p.extension().is_some_and(|e| e == "lab"))
        .collect();
    files.sort();
    files
}

/// `(line, code)` for every `//~ CODE ...` annotation.
fn annotations(text: &str) -> BTreeSet<(usize, String)> {
    let mut out = BTreeSet::new();
    for (i, line) in text.lines().enumerate() {
        if let Some((_, codes)) = line.split_once("//~") {
            for code in codes.split_whitespace() {
                out.insert((i + 1, code.to_string()));
            }
        }
    }
    out
}

#[test]
fn every_fixture_reports_exactly_its_annotations() {
    let bless = std::env::var_os("BLESS").is_some();
    let mut failures = Vec::new();
    let files = fixtures();
    assert!(files.len() >= 40, "expected a fixture per code, found {}", files.len());
    for path in files {
        let relative = Path::new("tests/fixtures").join(path.file_name().expect("a file name"));
        let checked = check_file(&relative, &DiskFileSystem).expect("the fixture is readable");
        let text = std::fs::read_to_string(&relative).expect("readable");
        let expected = annotations(&text);
        let code_of_file = relative.file_stem().and_then(|s| s.to_str()).unwrap_or_default().to_string();
        if !expected.iter().any(|(_, c)| *c == code_of_file) {
            failures.push(format!("{}: no `//~ {code_of_file}` annotation", relative.display()));
        }
        let actual: BTreeSet<(usize, String)> =
            checked.diagnostics.iter().map(|d| (checked.sources.location(d.primary.span).line, d.code.to_string())).collect();
        for missing in expected.difference(&actual) {
            failures.push(format!("{}:{}: expected {} but it was not reported", relative.display(), missing.0, missing.1));
        }
        for extra in actual.difference(&expected) {
            failures.push(format!("{}:{}: {} was reported but not annotated", relative.display(), extra.0, extra.1));
        }
        let mut rendered = Vec::new();
        render::human(&checked.diagnostics, &checked.sources, Style { color: false, unicode: false }, &mut rendered).expect("renders");
        let rendered = String::from_utf8(rendered).expect("utf-8");
        let snapshot = relative.with_extension("stderr");
        if bless {
            std::fs::write(&snapshot, &rendered).expect("writable");
        } else {
            match std::fs::read_to_string(&snapshot) {
                Ok(expected) if expected == rendered => {}
                Ok(expected) => failures.push(format!(
                    "{}: the rendered diagnostics changed (BLESS=1 to accept):\n--- expected\n{expected}\n--- actual\n{rendered}",
                    snapshot.display()
                )),
                Err(_) => failures.push(format!("{}: missing (BLESS=1 to write it)", snapshot.display())),
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
