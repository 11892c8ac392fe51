//! ARCHITECTURE.md is a true code map: every file it names exists, and every source file of
//! every crate is named in its crate's section (a module nobody mapped fails here).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The crates' folders and the section of ARCHITECTURE.md that maps each.
const CRATES: [(&str, &str); 8] = [
    ("grammar", "### `grammar/`"),
    ("interpreter/check", "### `interpreter/check/`"),
    ("interpreter/runtime", "### `interpreter/runtime/`"),
    ("drivers", "### `drivers/`"),
    ("drivers/cell", "### `drivers/cell/`"),
    ("drivers/optics", "### `drivers/optics/`"),
    ("drivers/vision", "### `drivers/vision/`"),
    (".", "### Root crate (`src/`)"),
];

fn map() -> String {
    std::fs::read_to_string("ARCHITECTURE.md").expect("ARCHITECTURE.md is readable")
}

/// Each `### ` section's heading and text.
fn sections(map: &str) -> BTreeMap<String, String> {
    let mut out = BTreeMap::new();
    let mut heading = String::new();
    for line in map.lines() {
        if line.starts_with("### ") || line.starts_with("## ") {
            heading = line.to_string();
        }
        let text: &mut String = out.entry(heading.clone()).or_default();
        text.push_str(line);
        text.push('\n');
    }
    out
}

fn section<'a>(sections: &'a BTreeMap<String, String>, heading: &str) -> &'a str {
    sections.iter().find(|(h, _)| h.starts_with(heading)).map(|(_, t)| t.as_str()).unwrap_or_else(|| panic!("a section `{heading}`"))
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for entry in entries.flatten() {
        let path = entry.path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// Every file of the repository but build output, dependencies and history.
fn files_of(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for entry in entries.flatten() {
        let path = entry.path();
        let name = entry.file_name().to_string_lossy().to_string();
        if path.is_dir() {
            if !matches!(name.as_str(), "target" | "node_modules" | ".git" | "artifacts" | "corpus") {
                files_of(&path, out);
            }
        } else {
            out.push(path);
        }
    }
}

/// Whether a path ends with the components of `word` (`check/flow.rs`, `flow.rs`).
fn ends_with(path: &Path, word: &str) -> bool {
    path.ends_with(Path::new(word.trim_end_matches('/')))
}

/// The words between backticks.
fn quoted(text: &str) -> Vec<&str> {
    text.split('`').skip(1).step_by(2).collect()
}

#[test]
fn every_source_file_is_mapped_in_its_crates_section() {
    let map = map();
    let sections = sections(&map);
    let mut unmapped = Vec::new();
    for (root, heading) in CRATES {
        let text = section(&sections, heading);
        let names: Vec<&str> = quoted(text);
        let src = Path::new(root).join("src");
        let mut files = Vec::new();
        rust_files(&src, &mut files);
        assert!(!files.is_empty(), "{root} has sources");
        for file in files {
            let relative = file.strip_prefix(&src).expect("under src").to_string_lossy().replace('\\', "/");
            let name = file.file_name().expect("a name").to_string_lossy().to_string();
            if name == "lib.rs" && relative == "lib.rs" || name == "main.rs" && relative == "main.rs" {
                continue;
            }
            // A folder's `mod.rs` is mapped by the folder (`check/`); any other file by its name
            // or its path within the crate.
            let folder = file.parent().and_then(|p| p.file_name()).map(|f| format!("{}/", f.to_string_lossy())).unwrap_or_default();
            let mapped = names.iter().any(|n| {
                n.contains(&name) && (name != "mod.rs" || n.contains(&folder))
                    || (name == "mod.rs" && (*n == folder || n.ends_with(&format!("/{folder}"))))
            });
            if !mapped {
                unmapped.push(format!("{root}/src/{relative}"));
            }
        }
    }
    assert!(unmapped.is_empty(), "ARCHITECTURE.md does not map: {unmapped:#?}");
}

#[test]
fn every_file_the_map_names_exists() {
    let map = map();
    let sections = sections(&map);
    let roots: BTreeMap<&str, &str> = CRATES.iter().map(|(root, heading)| (*heading, *root)).collect();
    let mut all = Vec::new();
    files_of(Path::new("."), &mut all);
    let mut missing = Vec::new();
    for (heading, text) in &sections {
        let root = roots.iter().find(|(h, _)| heading.starts_with(**h)).map(|(_, r)| *r);
        for word in quoted(text) {
            let looks_like_a_file = [".rs", ".lab", ".pest", ".md", ".py", ".toml", ".mod", ".sh"].iter().any(|e| word.ends_with(e))
                && !word.contains(' ')
                && !word.contains('*')
                && !word.starts_with('.')
                && !word.contains("CODE");
            if !looks_like_a_file {
                continue;
            }
            // A path from the top, or a path or bare name that ends some file of the repository
            // (`check/flow.rs`, `random/cell.rs`, `cmc.lab`), preferring the section's crate.
            let mut exists = Path::new(word).exists();
            if !exists {
                let in_crate = root.map(|r| all.iter().any(|f| f.starts_with(r) && ends_with(f, word))).unwrap_or(false);
                exists = in_crate || all.iter().any(|f| ends_with(f, word));
            }
            if !exists {
                missing.push(format!("{heading}: {word}"));
            }
        }
    }
    assert!(missing.is_empty(), "ARCHITECTURE.md names files that do not exist: {missing:#?}");
}

#[test]
fn the_walk_finds_what_is_there() {
    // The checks above can fail: a made-up file is not found, and a real one is.
    let mut files = Vec::new();
    rust_files(Path::new("interpreter/check/src"), &mut files);
    assert!(files.iter().any(|f| f.ends_with("typed.rs")));
    assert!(!Path::new("interpreter/check/src/no_such_room.rs").exists());
    assert!(quoted("a `b.rs` c `d/` e") == vec!["b.rs", "d/"]);
}

#[test]
fn one_euler_convention_is_implemented_once() {
    // Every conversion between roll, pitch, yaw and a rotation goes through `labflow_cell::pose`.
    let mut files = Vec::new();
    for dir in
        ["grammar/src", "interpreter/check/src", "interpreter/runtime/src", "drivers/src", "drivers/cell/src", "drivers/vision/src", "src"]
    {
        rust_files(Path::new(dir), &mut files);
    }
    let mut offenders = Vec::new();
    for file in &files {
        if file.ends_with("cell/src/pose.rs") {
            continue;
        }
        let text = std::fs::read_to_string(file).expect("readable");
        for (n, line) in text.lines().enumerate() {
            let code = line.split("//").next().unwrap_or("");
            if code.contains("from_euler_angles") || code.contains("euler_angles()") {
                offenders.push(format!("{}:{}", file.display(), n + 1));
            }
        }
    }
    assert!(files.len() > 50, "the walk finds the sources");
    assert!(offenders.is_empty(), "Euler angles converted outside labflow_cell::pose: {offenders:#?}");
}
