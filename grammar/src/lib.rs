//! The Lab language's grammar (pest) and its parser to an AST with byte spans.
//!
//! This crate knows nothing of units, frames, drivers or editors: it turns text into a
//! [`ast::Module`] or into one syntax [`Diagnostic`].

pub mod ast;
pub mod diagnostic;
pub mod format;
pub mod incremental;
pub mod lexer;
pub mod lines;
mod parser;
pub mod span;
pub mod visit;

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

/// Names longer than this many characters are not compared for "did you mean": a typo search
/// over them would cost more than it helps (a 100,000-character name gets its diagnostic
/// without a suggestion, at once).
pub const MAX_COMPARED_CHARS: usize = 1_000;

/// The most edits a suggestion may be away from the name, however long the name.
pub const MAX_SUGGESTION_EDITS: usize = 8;

/// How many cells of edit-distance matrices one [`did_you_mean`] may compute; past it the best
/// candidate found so far is the answer.
pub const SUGGESTION_BUDGET: usize = 4_000_000;

/// Edit distance counting insertions, deletions, substitutions and swaps of neighbours (the
/// optimal string alignment distance), so `rakc` is one edit from `rack`.
pub fn edit_distance(a: &str, b: &str) -> usize {
    let a: Vec<char> = a.chars().collect();
    let b: Vec<char> = b.chars().collect();
    let mut unbounded = usize::MAX;
    banded_distance(&a, &b, usize::MAX, &mut unbounded).unwrap_or(usize::MAX)
}

/// The edit distance of [`edit_distance`] if it is at most `limit`, `None` otherwise. Strings
/// whose lengths differ by more than `limit` are refused before anything is computed; otherwise
/// only the band of the matrix within `limit` of its diagonal is computed, and the computation
/// stops once no cell can come back under the limit.
pub fn edit_distance_within(a: &str, b: &str, limit: usize) -> Option<usize> {
    if a.len().max(b.len()) > limit.saturating_add(a.len().min(b.len())).saturating_mul(4) {
        // Even counted in bytes the lengths are too far apart (a character is at most 4 bytes).
        return None;
    }
    let a: Vec<char> = a.chars().collect();
    let b: Vec<char> = b.chars().collect();
    let mut unbounded = usize::MAX;
    banded_distance(&a, &b, limit, &mut unbounded)
}

/// The banded optimal string alignment distance, counting every computed cell against `budget`
/// (when it runs out, the budget is left at 0 and the answer is `None`). Memory is three rows of
/// `b`'s length.
fn banded_distance(a: &[char], b: &[char], limit: usize, budget: &mut usize) -> Option<usize> {
    let (n, m) = (a.len(), b.len());
    if n.abs_diff(m) > limit {
        return None;
    }
    const FAR: usize = usize::MAX / 4;
    // Row `i` holds columns within `limit` of `i`; a cell outside its row's band reads as FAR.
    let in_band = |i: usize, j: usize| j.saturating_add(limit) >= i && j <= i.saturating_add(limit);
    let width = m + 1;
    let mut rows = [vec![FAR; width], vec![FAR; width], vec![FAR; width]];
    let read = |rows: &[Vec<usize>; 3], i: usize, j: usize| if in_band(i, j) { rows[i % 3][j] } else { FAR };
    let mut previous_min = 0;
    for i in 0..=n {
        let low = i.saturating_sub(limit);
        let high = i.saturating_add(limit).min(m);
        let Some(left) = budget.checked_sub(high + 1 - low) else {
            *budget = 0;
            return None;
        };
        *budget = left;
        let mut row_min = FAR;
        for j in low..=high {
            let value = if i == 0 {
                j
            } else if j == 0 {
                i
            } else {
                let cost = usize::from(a[i - 1] != b[j - 1]);
                let mut best = (read(&rows, i - 1, j) + 1).min(read(&rows, i, j - 1) + 1).min(read(&rows, i - 1, j - 1) + cost);
                if i > 1 && j > 1 && a[i - 1] == b[j - 2] && a[i - 2] == b[j - 1] {
                    best = best.min(read(&rows, i - 2, j - 2) + 1);
                }
                best
            };
            rows[i % 3][j] = value;
            row_min = row_min.min(value);
        }
        // Every later cell comes from this row, the one before (by a swap, at one edit more) or
        // from cells of its own row to its left, so none can come back under the limit.
        if row_min > limit && previous_min >= limit {
            return None;
        }
        previous_min = row_min;
    }
    let distance = read(&rows, n, m);
    (distance <= limit).then_some(distance)
}

/// The closest candidate to `name` within a distance that still reads as a typo (a third of its
/// length, at least 1 and at most [`MAX_SUGGESTION_EDITS`]); ties go to the first in sort order.
/// The search is bounded: names over [`MAX_COMPARED_CHARS`] characters are not compared,
/// candidates whose length is too far from the name's are skipped before any work, and at most
/// [`SUGGESTION_BUDGET`] matrix cells are computed.
pub fn did_you_mean<'a>(name: &str, candidates: impl IntoIterator<Item = &'a str>) -> Option<&'a str> {
    // A character is at most 4 bytes: the byte length bounds the character count from both sides.
    if name.len() > 4 * MAX_COMPARED_CHARS {
        return None;
    }
    let name_chars: Vec<char> = name.chars().collect();
    if name_chars.len() > MAX_COMPARED_CHARS {
        return None;
    }
    let limit = (name_chars.len() / 3).clamp(1, MAX_SUGGESTION_EDITS);
    let mut budget = SUGGESTION_BUDGET;
    let mut best: Option<(usize, &'a str)> = None;
    let mut candidate_chars: Vec<char> = Vec::new();
    for candidate in candidates {
        if candidate == name || candidate.len() > 4 * MAX_COMPARED_CHARS || candidate.len() + limit < name_chars.len() {
            continue;
        }
        candidate_chars.clear();
        candidate_chars.extend(candidate.chars());
        if candidate_chars.len().abs_diff(name_chars.len()) > limit {
            continue;
        }
        // Only a candidate at most as far as the best so far can replace it.
        let bound = best.map_or(limit, |(d, _)| d);
        if let Some(distance) = banded_distance(&name_chars, &candidate_chars, bound, &mut budget) {
            if best.is_none_or(|(d, c)| (distance, candidate) < (d, c)) {
                best = Some((distance, candidate));
            }
        }
        if budget == 0 {
            break;
        }
    }
    best.map(|(_, c)| c)
}

#[cfg(test)]
mod tests {
    use super::{did_you_mean, edit_distance, edit_distance_within};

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
        // Ties go to the first in sort order, whatever order the candidates come in.
        assert_eq!(did_you_mean("rackk", ["racky", "racks", "rack"]), Some("rack"));
        assert_eq!(did_you_mean("ab", ["ax", "aa"]), Some("aa"));
    }

    /// The textbook full-matrix distance, to check the banded one against.
    fn reference(a: &str, b: &str) -> usize {
        let (a, b): (Vec<char>, Vec<char>) = (a.chars().collect(), b.chars().collect());
        let mut d = vec![vec![0usize; b.len() + 1]; a.len() + 1];
        for (i, row) in d.iter_mut().enumerate() {
            row[0] = i;
        }
        for (j, cell) in d[0].iter_mut().enumerate() {
            *cell = j;
        }
        for i in 1..=a.len() {
            for j in 1..=b.len() {
                let cost = usize::from(a[i - 1] != b[j - 1]);
                d[i][j] = (d[i - 1][j] + 1).min(d[i][j - 1] + 1).min(d[i - 1][j - 1] + cost);
                if i > 1 && j > 1 && a[i - 1] == b[j - 2] && a[i - 2] == b[j - 1] {
                    d[i][j] = d[i][j].min(d[i - 2][j - 2] + 1);
                }
            }
        }
        d[a.len()][b.len()]
    }

    #[test]
    fn the_banded_distance_is_the_full_one_within_its_limit() {
        let words =
            ["", "a", "ab", "ba", "abc", "acb", "rack", "rakc", "kitten", "sitting", "pipetting", "pipeting", "ééa", "aéé", "xyzzy"];
        for a in words {
            for b in words {
                let full = reference(a, b);
                assert_eq!(edit_distance(a, b), full, "{a} / {b}");
                for limit in 0..6 {
                    assert_eq!(edit_distance_within(a, b, limit), (full <= limit).then_some(full), "{a} / {b} within {limit}");
                }
            }
        }
    }

    #[test]
    fn a_huge_name_is_not_compared() {
        let name = "a".repeat(100_000);
        let near = format!("{name}b");
        // Two names one edit apart, but far over the compared length: no suggestion.
        assert_eq!(did_you_mean(&near, [name.as_str()]), None);
        assert_eq!(edit_distance_within(&name, "a", 5), None);
    }
}
