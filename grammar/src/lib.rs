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
    "retry", "recover", "log", "assert", "abort", "and", "or", "not", "true", "false", "of", "action", "takes", "as",
];

/// Names longer than this many characters are not compared for "did you mean": a typo search
/// over them would cost more than it helps (a 100,000-character name gets its diagnostic
/// without a suggestion, at once).
pub const MAX_COMPARED_CHARS: usize = 1_000;

/// The most edits a suggestion may be away from the name, however long the name.
pub const MAX_SUGGESTION_EDITS: usize = 8;

/// How much work one [`did_you_mean`] may do, in cells of edit-distance matrices (a distance of
/// `n` and `m` characters costs `(n + 1) × (m + 1)`) and characters counted (`n + m` for the
/// lower bound of a candidate); once the next step would go past it, the best candidate found so
/// far is the answer.
pub const SUGGESTION_BUDGET: usize = 4_000_000;

/// Edit distance counting insertions, deletions, substitutions and swaps of neighbours (the
/// optimal string alignment distance, `strsim::osa_distance`), so `rakc` is one edit from `rack`.
pub fn edit_distance(a: &str, b: &str) -> usize {
    strsim::osa_distance(a, b)
}

/// The edit distance of [`edit_distance`] if it is at most `limit`, `None` otherwise. Strings
/// whose lengths differ by more than `limit` are refused before any distance is computed.
pub fn edit_distance_within(a: &str, b: &str, limit: usize) -> Option<usize> {
    if a.len().max(b.len()) > limit.saturating_add(a.len().min(b.len())).saturating_mul(4) {
        // Even counted in bytes the lengths are too far apart (a character is at most 4 bytes).
        return None;
    }
    if a.chars().count().abs_diff(b.chars().count()) > limit {
        return None;
    }
    let distance = strsim::osa_distance(a, b);
    (distance <= limit).then_some(distance)
}

/// The closest candidate to `name` within a distance that still reads as a typo (a third of its
/// length, at least 1 and at most [`MAX_SUGGESTION_EDITS`]); ties go to the first in sort order.
/// The search is bounded: names over [`MAX_COMPARED_CHARS`] characters are not compared,
/// candidates whose length is too far from the name's are skipped before any work, and at most
/// [`SUGGESTION_BUDGET`] of work is done. A candidate's distance is computed only when a lower
/// bound of it (the letters one name has more of than the other, `Letters::difference`) is
/// within reach, so most candidates cost a count of their letters, not a matrix.
pub fn did_you_mean<'a>(name: &str, candidates: impl IntoIterator<Item = &'a str>) -> Option<&'a str> {
    // A character is at most 4 bytes: the byte length bounds the character count from both sides.
    if name.len() > 4 * MAX_COMPARED_CHARS {
        return None;
    }
    let name_chars = name.chars().count();
    if name_chars > MAX_COMPARED_CHARS {
        return None;
    }
    let limit = (name_chars / 3).clamp(1, MAX_SUGGESTION_EDITS);
    let mut budget = SUGGESTION_BUDGET;
    let mut best: Option<(usize, &'a str)> = None;
    let letters = Letters::of(name);
    for candidate in candidates {
        if candidate == name || candidate.len() > 4 * MAX_COMPARED_CHARS || candidate.len() + limit < name_chars {
            continue;
        }
        let candidate_chars = candidate.chars().count();
        if candidate_chars.abs_diff(name_chars) > limit {
            continue;
        }
        // Only a candidate at most as far as the best so far can replace it.
        let bound = best.map_or(limit, |(d, _)| d);
        let Some(left) = budget.checked_sub(name_chars + candidate_chars) else { break };
        budget = left;
        if letters.difference(candidate) > bound {
            continue;
        }
        // Both are at most MAX_COMPARED_CHARS long, so the product cannot overflow.
        let cells = (name_chars + 1) * (candidate_chars + 1);
        let Some(left) = budget.checked_sub(cells) else { break };
        budget = left;
        let distance = strsim::osa_distance(name, candidate);
        if distance <= bound && best.is_none_or(|(d, c)| (distance, candidate) < (d, c)) {
            best = Some((distance, candidate));
        }
    }
    best.map(|(_, c)| c)
}

/// How many letters of each kind a name has, to bound its edit distance from another from below.
struct Letters {
    ascii: [usize; 128],
    other: std::collections::HashMap<char, usize>,
}

impl Letters {
    fn of(name: &str) -> Letters {
        let mut letters = Letters { ascii: [0; 128], other: std::collections::HashMap::new() };
        for c in name.chars() {
            match usize::try_from(u32::from(c)).ok().filter(|&i| i < 128) {
                Some(i) => letters.ascii[i] += 1,
                None => *letters.other.entry(c).or_default() += 1,
            }
        }
        letters
    }

    /// A lower bound of [`edit_distance`]: the letters this name has more of than `other`, or
    /// `other` more of than this one, whichever are more. An insertion, deletion or substitution
    /// changes each count by at most one and a swap of neighbours changes neither, so no fewer
    /// edits can turn one into the other.
    fn difference(&self, other: &str) -> usize {
        let theirs = Letters::of(other);
        let (mut mine_more, mut theirs_more) = (0, 0);
        for (a, b) in self.ascii.iter().zip(&theirs.ascii) {
            mine_more += a.saturating_sub(*b);
            theirs_more += b.saturating_sub(*a);
        }
        for (c, a) in &self.other {
            mine_more += a.saturating_sub(theirs.other.get(c).copied().unwrap_or(0));
        }
        for (c, b) in &theirs.other {
            theirs_more += b.saturating_sub(self.other.get(c).copied().unwrap_or(0));
        }
        mine_more.max(theirs_more)
    }
}

#[cfg(test)]
mod tests {
    use super::{did_you_mean, edit_distance, edit_distance_within, Letters};

    fn letter_difference(a: &str, b: &str) -> usize {
        Letters::of(a).difference(b)
    }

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

    /// The textbook full-matrix distance, to check the library's against.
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
    fn the_bounded_distance_is_the_full_one_within_its_limit() {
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

    #[test]
    fn the_letter_difference_never_exceeds_the_distance() {
        let words =
            ["", "a", "ab", "ba", "abc", "acb", "rack", "rakc", "kitten", "sitting", "pipetting", "pipeting", "ééa", "aéé", "xyzzy"];
        for a in words {
            for b in words {
                assert!(letter_difference(a, b) <= reference(a, b), "{a} / {b}");
            }
        }
        // `kitten` has k, e, n where `sitting` has s, i, g, and one letter fewer: three.
        assert_eq!(letter_difference("kitten", "sitting"), 3);
        // The same letters in another order: nothing to count, though the distance is 2.
        assert_eq!((letter_difference("abcd", "badc"), edit_distance("abcd", "badc")), (0, 2));
    }

    #[test]
    fn the_budget_stops_the_search() {
        use super::{MAX_COMPARED_CHARS, SUGGESTION_BUDGET};
        // A name of the longest compared length, and candidates with its very letters in another
        // order (no lower bound rules them out, so each costs its count, 2,000, and its matrix,
        // 1,001 × 1,001 = 1,002,001): the budget of 4,000,000 pays for three and not a fourth.
        let half = MAX_COMPARED_CHARS / 2;
        let name = format!("{}{}", "a".repeat(half), "b".repeat(half));
        let near = format!("{}{}c", "a".repeat(half), "b".repeat(half - 1));
        let far = "ab".repeat(half);
        let each = 2 * MAX_COMPARED_CHARS + (MAX_COMPARED_CHARS + 1) * (MAX_COMPARED_CHARS + 1);
        assert!(3 * each <= SUGGESTION_BUDGET);
        assert!(4 * each > SUGGESTION_BUDGET);
        assert!(edit_distance(&name, &far) > 8);
        let mut third = vec![far.as_str(); 2];
        third.push(near.as_str());
        assert_eq!(did_you_mean(&name, third), Some(near.as_str()));
        // The fourth distance is never computed: the search gives up and suggests nothing.
        let mut fourth = vec![far.as_str(); 3];
        fourth.push(near.as_str());
        assert_eq!(did_you_mean(&name, fourth), None);
        // Candidates a count rules out cost no matrix: a thousand of them leave the budget for the
        // near one (1,000 × 2,000 + 1,004,001 is under 4,000,000).
        let other = "c".repeat(MAX_COMPARED_CHARS);
        let mut many = vec![other.as_str(); 1000];
        many.push(near.as_str());
        assert_eq!(did_you_mean(&name, many), Some(near.as_str()));
    }
}
