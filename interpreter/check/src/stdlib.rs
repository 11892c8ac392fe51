//! The standard library, embedded so that `labflow` works from any directory.

/// `(module path, text)`: `use std::labware::microplate_96` reads module `labware`.
pub const MODULES: &[(&str, &str)] = &[
    ("labware", include_str!("../../../stdlib/labware.lab")),
    ("arms", include_str!("../../../stdlib/arms.lab")),
    ("bases", include_str!("../../../stdlib/bases.lab")),
    ("instruments", include_str!("../../../stdlib/instruments.lab")),
];

pub fn module(path: &str) -> Option<&'static str> {
    MODULES.iter().find(|(name, _)| *name == path).map(|(_, text)| *text)
}

pub fn module_names() -> impl Iterator<Item = &'static str> {
    MODULES.iter().map(|(name, _)| *name)
}
