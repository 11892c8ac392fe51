//! The real device behind a lab declaration: its `driver`, checked against the drivers labflow
//! knows ([`model::DRIVERS`]), and where the driver reaches it (`address`, a camera's `device`).

use super::contents::Contents;
use super::LabBuilder;
use crate::model::{self, Connection, DeviceKind};
use labflow_grammar::ast::Decl;
use labflow_grammar::{did_you_mean, Diagnostic};

impl LabBuilder<'_> {
    /// The connection a declaration of this kind gives; `address_field` is the field that says
    /// where (`address`, or `device` for a camera).
    pub(super) fn connection(&mut self, kind: DeviceKind, decl: &Decl, c: &Contents, address_field: &str) -> Connection {
        let driver = c.text("driver");
        if let Some(name) = &driver {
            let span = c.span("driver").unwrap_or(decl.name.span);
            match model::driver(name) {
                Some(known) if known.drives.contains(&kind) => {}
                Some(known) => {
                    let drives: Vec<&str> = known.drives.iter().map(|k| k.word()).collect();
                    self.diagnostics.push(
                        Diagnostic::error(
                            "E0113",
                            format!("the driver \"{name}\" drives no {}", kind.word()),
                            span,
                            format!("not a driver of a {}", kind.word()),
                        )
                        .with_hint(format!("\"{name}\" drives a {}; {}", drives.join(", a "), known_drivers(kind))),
                    );
                }
                None => {
                    let names = model::DRIVERS.iter().filter(|d| d.drives.contains(&kind)).map(|d| d.name);
                    let hint = match did_you_mean(name, names) {
                        Some(near) => format!("did you mean \"{near}\"? {}", known_drivers(kind)),
                        None => known_drivers(kind),
                    };
                    self.diagnostics.push(
                        Diagnostic::error("E0113", format!("labflow has no driver \"{name}\""), span, "unknown driver").with_hint(hint),
                    );
                }
            }
        }
        let address = c.text(address_field);
        if let (Some(text), Some(span)) = (&address, c.span(address_field)) {
            if text.trim().is_empty() {
                self.error("E0205", format!("`{address_field}` cannot be empty"), span, "empty");
            }
        }
        Connection { driver, address }
    }
}

/// The drivers of one kind of device, for a hint.
fn known_drivers(kind: DeviceKind) -> String {
    let names: Vec<String> = model::DRIVERS.iter().filter(|d| d.drives.contains(&kind)).map(|d| format!("\"{}\"", d.name)).collect();
    format!("labflow's {} drivers: {}", kind.word(), names.join(", "))
}
