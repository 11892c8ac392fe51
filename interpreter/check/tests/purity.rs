//! The checking crate is pure: its dependency tree holds no async runtime, no simulator, no
//! driver and no OpenCV, and its source (with the cell crate under it) starts no thread, reads no
//! clock and handles no signal. These are the invariants ARCHITECTURE.md states for it; this test
//! is how they are enforced.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The direct normal dependencies a manifest declares (`[dependencies]` and target-specific
/// `[target.'…'.dependencies]`; not dev or build dependencies), by package name.
fn manifest_dependencies(manifest: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(manifest).expect("a readable manifest");
    let mut names = Vec::new();
    let mut in_dependencies = false;
    for line in text.lines() {
        let line = line.trim();
        if line.starts_with('[') {
            in_dependencies = line == "[dependencies]" || (line.starts_with("[target.") && line.ends_with(".dependencies]"));
            continue;
        }
        if !in_dependencies || line.is_empty() || line.starts_with('#') {
            continue;
        }
        let Some((name, rest)) = line.split_once('=') else { continue };
        // `alias = { package = "real" }` names the real package.
        let package = rest.split("package").nth(1).and_then(|p| p.split('"').nth(1)).map(str::to_string);
        let name = name.trim();
        names.push(package.unwrap_or_else(|| name.strip_suffix(".workspace").unwrap_or(name).to_string()));
    }
    names
}

/// Each locked package's dependencies, by name. A registry package's entry lists only what it
/// needs to build (its dev-dependencies are never resolved); a workspace member's also lists its
/// dev-dependencies, so members are read from their manifests instead.
fn lockfile() -> BTreeMap<String, Vec<String>> {
    let text = std::fs::read_to_string(workspace().join("Cargo.lock")).expect("a readable Cargo.lock");
    let mut packages = BTreeMap::new();
    for block in text.split("[[package]]").skip(1) {
        let mut name = None;
        let mut dependencies = Vec::new();
        let mut in_list = false;
        for line in block.lines() {
            let line = line.trim();
            if let Some(value) = line.strip_prefix("name = ") {
                name = Some(value.trim_matches('"').to_string());
            } else if line.starts_with("dependencies = [") {
                in_list = true;
            } else if in_list && line == "]" {
                in_list = false;
            } else if in_list {
                // `"name"` or `"name version"` or `"name version (source)"`.
                let entry = line.trim_end_matches(',').trim_matches('"');
                dependencies.push(entry.split(' ').next().unwrap_or(entry).to_string());
            }
        }
        if let Some(name) = name {
            packages.entry(name).or_insert_with(Vec::new).extend(dependencies);
        }
    }
    packages
}

/// Every package `root` builds on, through normal dependencies.
fn dependency_tree(root: &str) -> BTreeSet<String> {
    let members: BTreeMap<&str, &str> = [
        ("labflow-check", "interpreter/check"),
        ("labflow-cell", "drivers/cell"),
        ("labflow-grammar", "grammar"),
        ("labflow-drivers", "drivers"),
        ("labflow-runtime", "interpreter/runtime"),
        ("labflow-vision", "drivers/vision"),
    ]
    .into_iter()
    .collect();
    let lock = lockfile();
    let mut seen = BTreeSet::new();
    let mut queue = vec![root.to_string()];
    while let Some(name) = queue.pop() {
        if !seen.insert(name.clone()) {
            continue;
        }
        let next = match members.get(name.as_str()) {
            Some(dir) => manifest_dependencies(&workspace().join(dir).join("Cargo.toml")),
            None => lock.get(&name).cloned().unwrap_or_default(),
        };
        queue.extend(next);
    }
    seen
}

#[test]
fn the_checking_crate_builds_on_no_runtime_simulator_or_opencv() {
    let tree = dependency_tree("labflow-check");
    // Known independently: what the crate is for needs the grammar, the cell model, the script
    // engine and serde; the tree must at least hold those, or the walk above read nothing.
    for needed in ["labflow-grammar", "labflow-cell", "rhai", "serde", "nalgebra"] {
        assert!(tree.contains(needed), "the walk should find `{needed}`: {tree:?}");
    }
    for forbidden in ["tokio", "futures", "mio", "labflow-drivers", "labflow-runtime", "labflow-vision", "opencv", "async-trait"] {
        assert!(!tree.contains(forbidden), "labflow-check must not build on `{forbidden}`");
    }
}

#[test]
fn the_runtime_does_build_on_tokio_and_the_drivers() {
    // The same walk over the runtime finds what the checker must not have: the walk can fail.
    let tree = dependency_tree("labflow-runtime");
    for expected in ["tokio", "labflow-drivers", "labflow-check"] {
        assert!(tree.contains(expected), "the runtime builds on `{expected}`: {tree:?}");
    }
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).expect("a readable source folder").flatten() {
        let path = entry.path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

#[test]
fn the_checker_and_the_cell_start_no_thread_read_no_clock_and_handle_no_signal() {
    let mut files = Vec::new();
    rust_files(&workspace().join("interpreter/check/src"), &mut files);
    rust_files(&workspace().join("drivers/cell/src"), &mut files);
    assert!(files.len() > 20, "the walk should find the crates' sources: {files:?}");
    let forbidden = ["std::thread", "thread::spawn", "Instant", "SystemTime", "tokio", "signal(", "sigaction", "ctrlc"];
    for file in &files {
        let text = std::fs::read_to_string(file).expect("readable source");
        for (number, line) in text.lines().enumerate() {
            let code = line.split("//").next().unwrap_or("");
            for word in forbidden {
                assert!(!code.contains(word), "{}:{}: `{word}` in the pure checking crate: {line}", file.display(), number + 1);
            }
        }
    }
}
