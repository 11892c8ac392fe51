//! The `scripts` block: the sandbox limits of the program's script functions.

use super::contents::Contents;
use super::LabBuilder;
use crate::model;
use crate::symbols::Entity;
use labflow_cell::units::Seconds;
use labflow_grammar::Diagnostic;

/// The deepest script call nesting a lab may allow (see `scripts { call_depth }`).
pub const MAX_CALL_DEPTH: u64 = 256;
/// The largest memory limit a lab may give its scripts, MiB.
pub const MAX_MEMORY_MB: u64 = 4096;

impl LabBuilder<'_> {
    /// The limits of the lab's one `scripts` block; `first` is the name of the one already read.
    /// A second block is refused and leaves the limits as the first set them.
    pub(super) fn scripts(&mut self, entity: &Entity, contents: &Contents, first: &mut Option<String>, limits: &mut model::ScriptLimits) {
        if let Some(first) = first {
            self.error(
                "E0112",
                format!("the lab has two script sandboxes, `{first}` and `{}`", entity.name),
                entity.decl.name.span,
                "second sandbox",
            );
            return;
        }
        *first = Some(entity.name.clone());
        let defaults = model::ScriptLimits::default();
        let positive = |this: &mut Self, name: &str, default: u64| -> u64 {
            match contents.count(name) {
                Some(0) => {
                    let span = contents.span(name).unwrap_or(entity.decl.name.span);
                    this.error("E0205", format!("`{name}` must be at least 1"), span, "zero");
                    default
                }
                Some(n) => n,
                None => default,
            }
        };
        // Each nested Rhai call takes native stack; deeper than this could overflow a
        // thread's stack (2 MiB by default) before Rhai's own limit stops it. So could
        // a memory limit larger than a machine has.
        let at_most = |this: &mut Self, name: &str, value: u64, max: u64, why: &str| -> u64 {
            if value > max {
                let span = contents.span(name).unwrap_or(entity.decl.name.span);
                this.diagnostics.push(
                    Diagnostic::error("E0205", format!("`{name}` must be at most {max}, not {value}"), span, "too large")
                        .with_hint(why.to_string()),
                );
                return max;
            }
            value
        };
        let mut set = defaults;
        set.operations = positive(self, "operations", defaults.operations);
        let depth = positive(self, "call_depth", defaults.call_depth as u64);
        let depth = at_most(self, "call_depth", depth, MAX_CALL_DEPTH, "each nested call takes stack; deeper recursion could overflow it");
        set.call_depth = usize::try_from(depth).unwrap_or(usize::MAX);
        set.string_size = usize::try_from(positive(self, "string_size", defaults.string_size as u64)).unwrap_or(usize::MAX);
        set.array_size = usize::try_from(positive(self, "array_size", defaults.array_size as u64)).unwrap_or(usize::MAX);
        set.map_size = usize::try_from(positive(self, "map_size", defaults.map_size as u64)).unwrap_or(usize::MAX);
        let memory = positive(self, "memory_mb", defaults.memory_mb);
        set.memory_mb = at_most(self, "memory_mb", memory, MAX_MEMORY_MB, "a script needing more than this is a mistake");
        if let Some(time) = contents.quantity::<Seconds>("time") {
            if time.get() <= 0.0 {
                let span = contents.span("time").unwrap_or(entity.decl.name.span);
                self.error("E0205", "the script time limit must be longer than zero", span, "not positive");
            } else {
                set.time_ms = ((time.get() * 1000.0).round() as u64).max(1);
            }
        }
        *limits = set;
    }
}
