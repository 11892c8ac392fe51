//! `labflow new NAME`: a starter project in the folder NAME (made when missing, refused when it
//! holds anything): a protocol with its cell (one arm that probes, sees and grips, a rack, a
//! station with a marker and touch points; a localize, picks and places), a cell file mapping
//! the arm to labflow's protocol simulators, an empty `calib/`, the simulators' password and a
//! README that says what to edit first. The templates are `templates/new/`, embedded; the
//! project's name replaces `{{name}}` in them. `tests/new.rs` holds the result to `check` with no
//! warnings, `dry-run`, `fmt --check` and the cell file reader.

use crate::cli::{EXIT_OK, EXIT_USAGE};
use crate::output::{errln, outln};
use std::path::Path;

/// The files of a new project: where each goes, and its template.
const FILES: &[(&str, &str)] = &[
    ("protocol.lab", include_str!("../templates/new/protocol.lab")),
    ("cell.toml", include_str!("../templates/new/cell.toml")),
    ("simulator.password", include_str!("../templates/new/simulator.password")),
    ("README.md", include_str!("../templates/new/README.md")),
];

/// The folders of a new project, made empty.
const FOLDERS: &[&str] = &["calib"];

/// Names the starter declares or imports: a project of one of these names would declare it twice.
const TAKEN: &[&str] = &["arm1", "wrist", "rack", "sealer", "plate", "cycles", "microplate_96", "gofa_crb15000", "plate_sealer", "world"];

/// The longest name taken: a name is a file name too.
const MAX_NAME: usize = 100;

/// Writes a starter project into `dir`; exit 0, or 2 with what is wrong (a name that is not a
/// name, a folder that holds something, a file that cannot be written).
pub fn new(dir: &Path) -> i32 {
    match write(dir) {
        Ok(written) => {
            outln!("{}: a new labflow project", dir.display());
            for file in written {
                outln!("  {file}");
            }
            outln!("Start with its README.md; then `labflow check {}`.", dir.join("protocol.lab").display());
            EXIT_OK
        }
        Err(message) => {
            errln!("error: {message}");
            EXIT_USAGE
        }
    }
}

/// The project's name, from its folder's: a name the language takes for a lab and a protocol.
pub fn project_name(dir: &Path) -> Result<String, String> {
    let Some(last) = dir.file_name() else {
        return Err(format!("`{}` names no folder to make; give the project's name, e.g. `labflow new plates`", dir.display()));
    };
    let Some(name) = last.to_str() else {
        return Err(format!("`{}` is not UTF-8; a project's name is letters, digits and `_`", last.to_string_lossy()));
    };
    is_name(name)?;
    Ok(name.to_string())
}

/// Whether a word can name the project's lab and protocol: ASCII letters, digits and `_`, not
/// starting with a digit, not a keyword, not a name the starter itself uses.
fn is_name(name: &str) -> Result<(), String> {
    let why = if name.is_empty() {
        Some("it is empty".to_string())
    } else if name.chars().count() > MAX_NAME {
        Some(format!("it is longer than {MAX_NAME} characters"))
    } else if let Some(c) = name.chars().find(|c| !(c.is_ascii_alphanumeric() || *c == '_')) {
        Some(format!("`{}` is not a letter, a digit or `_`", c.escape_debug()))
    } else if name.starts_with(|c: char| c.is_ascii_digit()) {
        Some("it starts with a digit".to_string())
    } else if labflow_grammar::KEYWORDS.contains(&name) {
        Some("it is a keyword of the language".to_string())
    } else if TAKEN.contains(&name) {
        Some("the starter protocol already uses it for something else".to_string())
    } else {
        None
    };
    match why {
        Some(why) => Err(format!(
            "`{}` cannot name a project: {why}; the project's folder names its lab and protocol, so it is a name \
             of the language (letters, digits and `_`, not starting with a digit), e.g. `plate_cell`",
            name.escape_debug()
        )),
        None => Ok(()),
    }
}

/// The files and folders written, in the order written, relative to `dir`.
fn write(dir: &Path) -> Result<Vec<String>, String> {
    let name = project_name(dir)?;
    match std::fs::read_dir(dir) {
        Ok(mut entries) => {
            if entries.next().is_some() {
                return Err(format!("{} exists and is not empty: nothing was written (give a new folder)", dir.display()));
            }
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            std::fs::create_dir_all(dir).map_err(|e| format!("cannot make {}: {e}", dir.display()))?;
        }
        Err(e) if dir.exists() && !dir.is_dir() => {
            return Err(format!("{} exists and is not a folder ({e}): nothing was written", dir.display()));
        }
        Err(e) => return Err(format!("cannot read {}: {e}", dir.display())),
    }
    let mut written = Vec::new();
    for (file, template) in FILES {
        let path = dir.join(file);
        // Never over a file that appeared meanwhile.
        let mut out = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&path)
            .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
        std::io::Write::write_all(&mut out, template.replace("{{name}}", &name).as_bytes())
            .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
        written.push(file.to_string());
    }
    for folder in FOLDERS {
        let path = dir.join(folder);
        std::fs::create_dir(&path).map_err(|e| format!("cannot make {}: {e}", path.display()))?;
        written.push(format!("{folder}/"));
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_names_of_the_language() {
        assert_eq!(project_name(Path::new("some/where/plate_cell")).as_deref(), Ok("plate_cell"));
        assert!(project_name(Path::new("_x1")).is_ok());
        for bad in ["my-cell", "1cell", "repeat", "sealer", "café", "a b", ""] {
            assert!(project_name(Path::new(bad)).is_err(), "{bad}");
        }
        assert!(project_name(Path::new("..")).is_err());
        assert!(project_name(&Path::new("x").join("y".repeat(101))).is_err());
    }

    #[test]
    fn every_template_names_the_project() {
        for (file, template) in FILES.iter().filter(|(f, _)| f.ends_with(".lab") || f.ends_with(".md") || f.ends_with(".toml")) {
            assert!(template.contains("{{name}}"), "{file}");
        }
    }
}
