//! A unified diff for `labflow fmt --check`.

use similar::TextDiff;

pub fn unified(name: &str, old: &str, new: &str) -> String {
    TextDiff::from_lines(old, new)
        .unified_diff()
        .context_radius(2)
        .header(&format!("{name} (as written)"), &format!("{name} (formatted)"))
        .to_string()
}
