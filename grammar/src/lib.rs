//! The Lab language's grammar (pest) and its parser to an AST with byte spans.
//!
//! This crate knows nothing of units, frames, drivers or editors: it turns text into a
//! [`ast::Module`] or into one syntax [`Diagnostic`].

pub mod ast;
pub mod diagnostic;
mod parser;
pub mod span;

pub use diagnostic::{Diagnostic, Label, Severity};
pub use parser::{parse, parse_expression, MAX_NESTING};
pub use span::{FileId, Span};

/// The generated pest parser. Public so that tools (the formatter, tests) can walk raw pairs.
#[derive(pest_derive::Parser)]
#[grammar = "lab.pest"]
pub struct LabParser;

/// The keywords of the language, which cannot be used as names.
pub const KEYWORDS: &[&str] = &[
    "use", "lab", "protocol", "script", "fn", "let", "goto", "localize", "using", "with", "pick",
    "from", "place", "at", "grip", "release", "move", "to", "repeat", "until", "for", "in", "if",
    "else", "scan", "on", "wait", "measure", "over", "frames", "reject", "failure", "retry",
    "recover", "log", "assert", "and", "or", "not", "true", "false", "of", "action", "takes", "as",
];

/// Levenshtein distance over characters; used for "did you mean" suggestions.
pub fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut previous: Vec<usize> = (0..=b.len()).collect();
    let mut current = vec![0; b.len() + 1];
    for (i, ca) in a.chars().enumerate() {
        current[0] = i + 1;
        for (j, cb) in b.iter().enumerate() {
            let substitution = previous[j] + usize::from(ca != *cb);
            current[j + 1] = substitution.min(previous[j + 1] + 1).min(current[j] + 1);
        }
        std::mem::swap(&mut previous, &mut current);
    }
    previous[b.len()]
}

/// The closest candidate to `name` within a distance that still reads as a typo.
pub fn did_you_mean<'a>(name: &str, candidates: impl IntoIterator<Item = &'a str>) -> Option<&'a str> {
    let limit = (name.chars().count() / 3).max(1);
    candidates
        .into_iter()
        .filter(|c| *c != name)
        .map(|c| (edit_distance(name, c), c))
        .filter(|(d, _)| *d <= limit)
        .min_by(|a, b| a.0.cmp(&b.0).then(a.1.cmp(b.1)))
        .map(|(_, c)| c)
}
