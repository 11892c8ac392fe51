//! Every diagnostic code is documented exactly once, emitted somewhere, and has a fixture.

use labflow_check::codes::CODES;
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// Every `"E1234"` or `"W1234"` string literal in the sources (and subfolders) of the crates that
/// emit diagnostics.
fn emitted_codes() -> BTreeSet<String> {
    let mut codes = BTreeSet::new();
    let mut dirs: Vec<std::path::PathBuf> = vec!["grammar/src".into(), "interpreter/check/src".into(), "interpreter/runtime/src".into()];
    while let Some(dir) = dirs.pop() {
        for entry in std::fs::read_dir(&dir).expect("source directory") {
            let path = entry.expect("entry").path();
            if path.is_dir() {
                dirs.push(path);
                continue;
            }
            if path.extension().is_none_or(|e| e != "rs") || path.ends_with("codes.rs") {
                continue;
            }
            let text = std::fs::read_to_string(&path).expect("readable");
            let bytes = text.as_bytes();
            for i in 0..bytes.len().saturating_sub(6) {
                let candidate = &bytes[i..i + 7];
                if candidate[0] == b'"'
                    && (candidate[1] == b'E' || candidate[1] == b'W')
                    && candidate[2..6].iter().all(u8::is_ascii_digit)
                    && candidate[6] == b'"'
                {
                    codes.insert(String::from_utf8_lossy(&candidate[1..6]).to_string());
                }
            }
        }
    }
    codes
}

#[test]
fn every_code_is_documented_once() {
    let mut count: BTreeMap<&str, usize> = BTreeMap::new();
    for doc in CODES {
        *count.entry(doc.code).or_default() += 1;
        assert!(
            !doc.title.is_empty() && !doc.explanation.is_empty() && !doc.example.is_empty() && !doc.fix.is_empty(),
            "{} is incomplete",
            doc.code
        );
    }
    let twice: Vec<&&str> = count.iter().filter(|(_, n)| **n > 1).map(|(c, _)| c).collect();
    assert!(twice.is_empty(), "documented more than once: {twice:?}");
    let documented: BTreeSet<String> = count.keys().map(|c| c.to_string()).collect();
    let emitted = emitted_codes();
    let undocumented: Vec<&String> = emitted.difference(&documented).collect();
    let unused: Vec<&String> = documented.difference(&emitted).collect();
    assert!(undocumented.is_empty(), "emitted but not documented in codes.rs: {undocumented:?}");
    assert!(unused.is_empty(), "documented but never emitted: {unused:?}");
}

#[test]
fn every_code_has_a_fixture() {
    let missing: Vec<&str> =
        CODES.iter().map(|d| d.code).filter(|code| !Path::new(&format!("tests/fixtures/{code}.lab")).exists()).collect();
    assert!(missing.is_empty(), "no fixture for {missing:?}");
}
