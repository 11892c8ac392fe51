//! Diagnostics at the edge: rendered with ariadne for people, as JSON for scripts.

use ariadne::{CharSet, Color, Config, IndexType, Label, Report, ReportKind};
use labflow_check::source::SourceMap;
use labflow_grammar::{Diagnostic, Severity};
use serde::Serialize;
use std::collections::HashSet;
use std::io::Write;

#[derive(Clone, Copy)]
pub struct Style {
    pub color: bool,
    /// Unicode box drawing, or plain ASCII (used by snapshot tests).
    pub unicode: bool,
}

/// Writes each diagnostic as ariadne draws it.
pub fn human(diagnostics: &[Diagnostic], sources: &SourceMap, style: Style, out: &mut dyn Write) -> std::io::Result<()> {
    let mut used: HashSet<labflow_grammar::FileId> = HashSet::new();
    for d in diagnostics {
        used.insert(d.primary.span.file);
        used.extend(d.labels.iter().map(|l| l.span.file));
    }
    let mut dropped: std::collections::HashMap<labflow_grammar::FileId, Vec<usize>> = std::collections::HashMap::new();
    let mut files: Vec<(String, String)> = Vec::new();
    for (id, f) in sources.files().filter(|(id, _)| used.contains(id)) {
        let (text, removed) = displayed(&f.text);
        dropped.insert(id, removed);
        files.push((f.name.clone(), text));
    }
    let mut cache = ariadne::sources(files);
    // A span in the displayed text: every CR of a CRLF before it is gone.
    let clamp = |span: labflow_grammar::Span| {
        let range = clamp(span, sources);
        let removed = dropped.get(&span.file).map(Vec::as_slice).unwrap_or(&[]);
        let shift = |offset: usize| offset - removed.partition_point(|&at| at < offset);
        shift(range.start)..shift(range.end)
    };
    let name_of = |file| sources.get(file).map(|f| f.name.clone()).unwrap_or_else(|| "?".to_string());
    let config = Config::default().with_color(style.color).with_index_type(IndexType::Byte).with_char_set(if style.unicode {
        CharSet::Unicode
    } else {
        CharSet::Ascii
    });
    for d in diagnostics {
        let (kind, color) = match d.severity {
            Severity::Error => (ReportKind::Error, Color::Red),
            Severity::Warning => (ReportKind::Warning, Color::Yellow),
        };
        let primary = (name_of(d.primary.span.file), clamp(d.primary.span));
        let mut report = Report::build(kind, primary.clone())
            .with_config(config)
            .with_code(d.code)
            .with_message(&d.message)
            .with_label(Label::new(primary).with_message(&d.primary.message).with_color(color).with_priority(1));
        for label in &d.labels {
            report = report
                .with_label(Label::new((name_of(label.span.file), clamp(label.span))).with_message(&label.message).with_color(Color::Blue));
        }
        if let Some(hint) = &d.hint {
            report = report.with_help(hint);
        }
        report.finish().write(&mut cache, &mut *out)?;
    }
    Ok(())
}

/// The text as ariadne is given it, and the byte offsets of the characters left out. ariadne
/// also ends lines at a vertical tab, a form feed, U+0085, U+2028 and U+2029, which the language
/// does not: each is replaced by a character of the same length in bytes and in characters, so
/// ariadne counts the lines and columns the source map does. The CR of a CRLF is left out, so a
/// CRLF file is drawn exactly as the same file with LF (a lone CR is a line break, so it becomes
/// an LF). Other control characters become `?`, so that a file cannot send escape sequences to
/// the terminal.
fn displayed(text: &str) -> (String, Vec<usize>) {
    let mut removed = Vec::new();
    let mut out = String::with_capacity(text.len());
    let mut chars = text.char_indices().peekable();
    while let Some((at, c)) = chars.next() {
        if c == '\r' {
            if chars.peek().is_some_and(|(_, next)| *next == '\n') {
                removed.push(at);
            } else {
                out.push('\n');
            }
            continue;
        }
        out.push(shown(c));
    }
    (out, removed)
}

fn shown(c: char) -> char {
    match c {
        '\t' | '\n' => c,
        '\u{0B}' | '\u{0C}' => ' ',
        c if c.is_ascii_control() => '?',
        // Two bytes, one character.
        '\u{85}' => '\u{A0}',
        c if ('\u{80}'..='\u{9F}').contains(&c) => '\u{BF}',
        // Three bytes, one character.
        '\u{2028}' | '\u{2029}' => '\u{2007}',
        c => c,
    }
}

/// A span's range, kept inside its file so the renderer never indexes out of bounds.
fn clamp(span: labflow_grammar::Span, sources: &SourceMap) -> std::ops::Range<usize> {
    let len = sources.get(span.file).map(|f| f.text.len()).unwrap_or(0);
    let start = (span.start as usize).min(len);
    let end = (span.end as usize).min(len).max(start);
    start..end
}

#[derive(Serialize)]
struct JsonLabel {
    file: String,
    line: usize,
    column: usize,
    end_line: usize,
    end_column: usize,
    start: u32,
    end: u32,
    message: String,
}

#[derive(Serialize)]
struct JsonDiagnostic<'a> {
    code: &'a str,
    severity: Severity,
    message: &'a str,
    file: String,
    line: usize,
    column: usize,
    end_line: usize,
    end_column: usize,
    start: u32,
    end: u32,
    /// The primary label's text.
    label: String,
    labels: Vec<JsonLabel>,
    hint: Option<&'a str>,
}

#[derive(Serialize)]
struct JsonReport<'a> {
    diagnostics: Vec<JsonDiagnostic<'a>>,
    errors: usize,
    warnings: usize,
}

fn json_label(label: &labflow_grammar::Label, sources: &SourceMap) -> JsonLabel {
    let location = sources.location(label.span);
    JsonLabel {
        file: location.file,
        line: location.line,
        column: location.column,
        end_line: location.end_line,
        end_column: location.end_column,
        start: label.span.start,
        end: label.span.end,
        message: label.message.clone(),
    }
}

/// The diagnostics as one JSON document.
pub fn json(diagnostics: &[Diagnostic], sources: &SourceMap) -> String {
    let report = JsonReport {
        diagnostics: diagnostics
            .iter()
            .map(|d| {
                let primary = json_label(&d.primary, sources);
                JsonDiagnostic {
                    code: d.code,
                    severity: d.severity,
                    message: &d.message,
                    file: primary.file,
                    line: primary.line,
                    column: primary.column,
                    end_line: primary.end_line,
                    end_column: primary.end_column,
                    start: primary.start,
                    end: primary.end,
                    label: primary.message,
                    labels: d.labels.iter().map(|l| json_label(l, sources)).collect(),
                    hint: d.hint.as_deref(),
                }
            })
            .collect(),
        errors: diagnostics.iter().filter(|d| d.severity == Severity::Error).count(),
        warnings: diagnostics.iter().filter(|d| d.severity == Severity::Warning).count(),
    };
    serde_json::to_string_pretty(&report).unwrap_or_else(|e| format!("{{\"error\": \"{e}\"}}"))
}

/// `2 errors, 1 warning`.
pub fn summary(errors: usize, warnings: usize) -> String {
    let plural = |n: usize, word: &str| format!("{n} {word}{}", if n == 1 { "" } else { "s" });
    match (errors, warnings) {
        (0, 0) => "no problems".to_string(),
        (e, 0) => plural(e, "error"),
        (0, w) => plural(w, "warning"),
        (e, w) => format!("{}, {}", plural(e, "error"), plural(w, "warning")),
    }
}
