//! Diagnostics: the checker's, as LSP diagnostics of the open file. A problem in an imported
//! file shows on the `use` that brought it in.

use super::common::pipeline::Checked;
use super::common::{location, Lines};
use super::Document;
use labflow_grammar::{FileId, Severity, Span};
use lsp_types::{Diagnostic, DiagnosticRelatedInformation, DiagnosticSeverity, NumberOrString};
use std::path::Path;

pub fn diagnostics(doc: &Document, checked: &Checked, stdlib: Option<&Path>) -> Vec<Diagnostic> {
    let mut lines = Lines::new(checked);
    let mut out = Vec::new();
    for d in &checked.diagnostics {
        let primary = if d.primary.span.file == FileId(0) {
            d.primary.span
        } else {
            // A problem in an imported file shows on the `use` that brought it in.
            match import_span(checked, d.primary.span.file) {
                Some(span) => span,
                None => continue,
            }
        };
        let mut message = d.message.clone();
        if d.primary.span.file != FileId(0) {
            let name = checked.sources.get(d.primary.span.file).map(|f| f.name.clone()).unwrap_or_default();
            let line = checked.sources.location(d.primary.span).line;
            message = format!("in {name}:{line}: {message}");
        }
        if let Some(hint) = &d.hint {
            message.push_str(&format!("\nhelp: {hint}"));
        }
        let related: Vec<DiagnosticRelatedInformation> = std::iter::once(&d.primary)
            .filter(|_| d.primary.span.file == FileId(0))
            .chain(d.labels.iter())
            .filter_map(|label| {
                let location = location(&mut lines, label.span, doc, stdlib)?;
                Some(DiagnosticRelatedInformation { location, message: label.message.clone() })
            })
            .collect();
        let Some(range) = lines.range(primary) else { continue };
        out.push(Diagnostic {
            range,
            severity: Some(match d.severity {
                Severity::Error => DiagnosticSeverity::ERROR,
                Severity::Warning => DiagnosticSeverity::WARNING,
            }),
            code: Some(NumberOrString::String(d.code.to_string())),
            source: Some("labflow".to_string()),
            message,
            related_information: (!related.is_empty()).then_some(related),
            ..Diagnostic::default()
        });
    }
    out
}

/// The `use` in the root file that (directly) brought a file in.
fn import_span(checked: &Checked, file: FileId) -> Option<Span> {
    let module = checked.loaded.modules.iter().position(|m| m.file == file)?;
    checked.loaded.modules.first()?.imports.iter().find(|i| i.module == module).map(|i| i.span)
}
