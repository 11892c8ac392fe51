//! The Lab language's grammar (pest) and its parser to an AST with byte spans.
//!
//! This crate knows nothing of units, frames, drivers or editors: it turns text into a
//! [`ast::Module`] or into one syntax [`Diagnostic`].

pub mod ast;
pub mod diagnostic;
pub mod format;
pub mod incremental;
mod parser;
pub mod span;

pub use diagnostic::{Diagnostic, Label, Severity};
pub use parser::{parse, parse_expression, parse_statement, MAX_EXPRESSION_DEPTH, MAX_NESTING};
pub use span::{FileId, Span};

/// The generated pest parser. Public so that tools (the formatter, tests) can walk raw pairs.
#[derive(pest_derive::Parser)]
#[grammar = "lab.pest"]
pub struct LabParser;

/// The keywords of the language, which cannot be used as names.
pub const KEYWORDS: &[&str] = &[
    "use", "lab", "protocol", "script", "fn", "let", "goto", "localize", "using", "with", "pick", "from", "place", "at", "grip", "release",
    "move", "to", "repeat", "until", "for", "in", "if", "else", "scan", "on", "wait", "measure", "over", "frames", "reject", "failure",
    "retry", "recover", "log", "assert", "and", "or", "not", "true", "false", "of", "action", "takes", "as",
];

/// Edit distance counting insertions, deletions, substitutions and swaps of neighbours (the
/// optimal string alignment distance), so `rakc` is one edit from `rack`.
pub fn edit_distance(a: &str, b: &str) -> usize {
    let a: Vec<char> = a.chars().collect();
    let b: Vec<char> = b.chars().collect();
    let width = b.len() + 1;
    let mut d = vec![0usize; (a.len() + 1) * width];
    for i in 0..=a.len() {
        d[i * width] = i;
    }
    for (j, slot) in d.iter_mut().enumerate().take(width) {
        *slot = j;
    }
    for i in 1..=a.len() {
        for j in 1..=b.len() {
            let cost = usize::from(a[i - 1] != b[j - 1]);
            let mut best = (d[(i - 1) * width + j] + 1).min(d[i * width + j - 1] + 1).min(d[(i - 1) * width + j - 1] + cost);
            if i > 1 && j > 1 && a[i - 1] == b[j - 2] && a[i - 2] == b[j - 1] {
                best = best.min(d[(i - 2) * width + j - 2] + 1);
            }
            d[i * width + j] = best;
        }
    }
    d[a.len() * width + b.len()]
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

#[cfg(test)]
mod tests {
    use super::{did_you_mean, edit_distance};

    #[test]
    fn distances_count_swaps_as_one_edit() {
        assert_eq!(edit_distance("rakc", "rack"), 1);
        assert_eq!(edit_distance("kitten", "sitting"), 3);
        assert_eq!(edit_distance("", "abc"), 3);
        assert_eq!(edit_distance("same", "same"), 0);
    }

    #[test]
    fn keywords_are_exactly_the_words_names_cannot_be() {
        use super::{LabParser, Rule, KEYWORDS};
        use pest::Parser;
        let is_name = |word: &str| LabParser::parse(Rule::ident, word).is_ok_and(|mut p| p.next().is_some_and(|p| p.as_str() == word));
        for keyword in KEYWORDS {
            assert!(!is_name(keyword), "`{keyword}` parsed as a name");
            // One letter more or less is a name again.
            assert!(is_name(&format!("{keyword}x")), "`{keyword}x` is a name");
            assert!(is_name(&format!("{keyword}_1")), "`{keyword}_1` is a name");
            if keyword.len() > 1 {
                assert!(
                    is_name(&keyword[..keyword.len() - 1]) || KEYWORDS.contains(&&keyword[..keyword.len() - 1]),
                    "`{}`",
                    &keyword[..keyword.len() - 1]
                );
            }
        }
        for name in ["rack", "r1", "_x", "tool", "label", "format", "ask"] {
            assert!(is_name(name), "`{name}` is a name");
        }
    }

    #[test]
    fn suggestions_stay_close() {
        assert_eq!(did_you_mean("pipeting", ["pipetting", "sealer"]), Some("pipetting"));
        assert_eq!(did_you_mean("xyz", ["pipetting", "sealer"]), None);
    }
}
