//! Diagnostics as plain data: a stable code, a message, a primary span with its label, extra
//! labels and a hint. Rendering happens at the edges (terminal, language server, JSON).

use crate::span::Span;
use serde::Serialize;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Severity {
    Error,
    Warning,
}

#[derive(Clone, Debug, PartialEq, Eq, Hash, Serialize)]
pub struct Label {
    pub span: Span,
    pub message: String,
}

/// A diagnostic is also the error of a parse, so it is an error type: it displays as its code and
/// message (the spans and labels are for a renderer to draw).
#[derive(Clone, Debug, PartialEq, Eq, Hash, Serialize, thiserror::Error)]
#[error("[{code}] {message}")]
pub struct Diagnostic {
    /// A stable code such as `E0301`; documented once in the interpreter's code registry.
    pub code: &'static str,
    pub severity: Severity,
    pub message: String,
    pub primary: Label,
    pub labels: Vec<Label>,
    pub hint: Option<String>,
}

impl Diagnostic {
    pub fn error(code: &'static str, message: impl Into<String>, span: Span, label: impl Into<String>) -> Diagnostic {
        Diagnostic::new(Severity::Error, code, message, span, label)
    }

    pub fn warning(code: &'static str, message: impl Into<String>, span: Span, label: impl Into<String>) -> Diagnostic {
        Diagnostic::new(Severity::Warning, code, message, span, label)
    }

    fn new(severity: Severity, code: &'static str, message: impl Into<String>, span: Span, label: impl Into<String>) -> Diagnostic {
        Diagnostic {
            code,
            severity,
            message: articles(&message.into()),
            primary: Label { span, message: articles(&label.into()) },
            labels: Vec::new(),
            hint: None,
        }
    }

    /// Adds a secondary label.
    pub fn with_label(mut self, span: Span, message: impl Into<String>) -> Diagnostic {
        self.labels.push(Label { span, message: articles(&message.into()) });
        self
    }

    pub fn with_hint(mut self, hint: impl Into<String>) -> Diagnostic {
        self.hint = Some(articles(&hint.into()));
        self
    }

    pub fn is_error(&self) -> bool {
        self.severity == Severity::Error
    }
}

/// Messages are assembled from parts ("a {type}"), so the article is mended here once:
/// "a angle" becomes "an angle"; "a unit" stays.
fn articles(text: &str) -> String {
    let mut out = String::with_capacity(text.len() + 8);
    let mut rest = text;
    let mut at_word_start = true;
    let mut in_code = false;
    while let Some(c) = rest.chars().next() {
        if c == '`' {
            in_code = !in_code;
        }
        if at_word_start && !in_code && rest.starts_with("a ") {
            let next = &rest[2..];
            if takes_an(next) {
                out.push_str("an ");
                rest = next;
                at_word_start = true;
                continue;
            }
        }
        out.push(c);
        at_word_start = !(c.is_alphanumeric() || c == '_' || c == '`' || c == '"');
        rest = &rest[c.len_utf8()..];
    }
    out
}

fn takes_an(word: &str) -> bool {
    let lower: String = word.chars().take(4).collect::<String>().to_lowercase();
    match lower.chars().next() {
        Some('a' | 'e' | 'i' | 'o') => !lower.starts_with("one"),
        Some('u') => !(lower.starts_with("uni") || lower.starts_with("use") || lower.starts_with("usa") || lower.starts_with("uti")),
        _ => false,
    }
}

#[cfg(test)]
mod tests {
    use super::articles;

    #[test]
    fn articles_follow_the_next_word() {
        assert_eq!(articles("a angle"), "an angle");
        assert_eq!(articles("is a item, not a length"), "is an item, not a length");
        assert_eq!(articles("a unit"), "a unit");
        assert_eq!(articles("data angle"), "data angle");
        assert_eq!(articles("a `arm`"), "a `arm`");
        assert_eq!(articles("write `localize a using cv`"), "write `localize a using cv`");
    }
}
