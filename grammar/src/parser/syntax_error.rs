//! Syntax errors in words: the one diagnostic (`E0001`) for a failed parse.

use super::*;
use crate::lexer::Token;

/// Builds the one diagnostic for a failed parse. The parse is repeated with pest's error detail
/// switched on, which records the tokens expected at the furthest position reached; the first
/// attempt runs without it because it costs time on every successful parse.
pub(super) fn syntax_error(file: FileId, source: &str) -> Diagnostic {
    pest::set_error_detail(true);
    let detailed = LabParser::parse(Rule::file, source);
    pest::set_error_detail(false);
    let Err(error) = detailed else {
        // Cannot happen for a deterministic parser; say something useful anyway.
        return Diagnostic::error("E0001", "syntax error", Span::new(file, 0, 0), "here");
    };
    let (position, mut expected) = match error.parse_attempts() {
        Some(attempts) => {
            let words = attempts.expected_tokens().iter().filter_map(|t| token_words(t.to_string())).collect();
            (attempts.max_position, words)
        }
        None => (error_position(&error), Vec::new()),
    };
    if let pest::error::ErrorVariant::ParsingError { positives, .. } = &error.variant {
        if error_position(&error) == position {
            expected.extend(positives.iter().filter_map(|rule| rule_words(*rule)));
        }
    }
    let position = position.min(source.len());
    // Right after a word, pest also tried to continue that word; those letters and digits are
    // not what the user missed.
    let after_word = source[..position].chars().next_back().is_some_and(|c| c.is_ascii_alphanumeric() || c == '_');
    if after_word {
        expected.retain(|e| !matches!(e, Expected::Name | Expected::Number));
    }
    let expected = summarize(expected);
    // With nothing to say was expected, point at the next token rather than at blank space.
    let position = if expected.is_empty() {
        position + source[position..].bytes().take_while(|b| *b == b' ' || *b == b'\t').count()
    } else {
        position
    };
    if let Some(diagnostic) = unit_on_next_line(file, source, position) {
        return diagnostic;
    }
    let found = found_at(source, position);
    let span = Span::new(file, position, position + found.len().max(1).min(source.len() - position));
    let found_words = if found.is_empty() { "end of file".to_string() } else { format!("`{found}`") };
    let message = if expected.is_empty() {
        format!("unexpected {found_words}")
    } else {
        format!("expected {}, found {found_words}", join_or(&expected))
    };
    let label = if expected.is_empty() { "not expected here".to_string() } else { format!("expected {} here", join_or(&expected)) };
    let mut diagnostic = Diagnostic::error("E0001", message, span, label);
    if let Some(keyword) = similar_keyword(&found, &expected).or_else(|| misspelt_keyword(source, position).map(String::from)) {
        diagnostic = diagnostic.with_hint(format!("did you mean `{keyword}`?"));
    } else if let Some(number) = exponent_number(source, position) {
        diagnostic = diagnostic.with_hint(format!("numbers are written out in full: `{number}` has an exponent, which the language does not read; write e.g. `0.0025 s` or `2.5 ms`, not `2.5e-3 s`"));
    }
    diagnostic
}

/// A parse that failed at a unit written on the line after its number (`10 // tip` then `mm`
/// on the next line, which the grammar reads as a separate name): the error is said there.
fn unit_on_next_line(file: FileId, source: &str, position: usize) -> Option<Diagnostic> {
    // The tokens up to the one starting at the error, comments left out.
    let tokens: Vec<Token> = lexer::lex(source).filter(|t| !t.kind.is_comment()).take_while(|t| t.start <= position).collect();
    // The unit is the token the parse failed at, or the last one it read before failing.
    let at = tokens.iter().rposition(|t| t.start == position && t.kind == TokenKind::Unit);
    let before = tokens.iter().rposition(|t| t.end <= position);
    let index = at.or(before.filter(|&i| tokens[i].kind == TokenKind::Unit))?;
    let unit_token = tokens[index];
    let number = *tokens.get(index.checked_sub(1)?)?;
    // A unit token follows a number or a point's `)`; on the same line the grammar took it.
    if !unit_token.line_break_before {
        return None;
    }
    let unit = unit_token.text(source);
    let (what, written, example) = match number.kind {
        TokenKind::Number => {
            let number = number.text(source);
            (format!("`{number}`"), format!("`{number} {unit}`"), format!("`{number} /* ... */ {unit}`"))
        }
        _ => ("the point before it".to_string(), format!("`(...) {unit}`"), format!("`(...) /* ... */ {unit}`")),
    };
    Some(
        Diagnostic::error(
            "E0001",
            format!("a unit must be on the line of its number: `{unit}` starts a new line after {what}"),
            Span::new(file, unit_token.start, unit_token.end),
            "read as a name, not as a unit",
        )
        .with_label(Span::new(file, number.start, number.end), "its line ends after this")
        .with_hint(format!("write {written} on one line; a comment between them must end on that line too: {example}")),
    )
}

/// A number with an exponent (`1e300`, `2.5E-3`) at `position` or just before it.
fn exponent_number(source: &str, position: usize) -> Option<&str> {
    let part = |c: char| c.is_ascii_alphanumeric() || c == '.' || c == '-' || c == '+';
    let before = source.get(..position)?;
    let end = if before.ends_with(' ') {
        // The error is at the word after the number (its unit): look at the number before it.
        before.trim_end().len()
    } else {
        position + source[position..].find(|c: char| !part(c)).unwrap_or(source.len() - position)
    };
    // The character that ends the word may be several bytes long (a byte-order mark, `µ`).
    let start = source[..end].char_indices().rev().find(|(_, c)| !part(*c)).map_or(0, |(i, c)| i + c.len_utf8());
    let word = &source[start..end];
    let (mantissa, exponent) = word.split_once(['e', 'E'])?;
    let exponent = exponent.strip_prefix(['-', '+']).unwrap_or(exponent);
    let digits = |t: &str| !t.is_empty() && t.chars().all(|c| c.is_ascii_digit() || c == '.');
    (digits(mantissa) && mantissa.starts_with(|c: char| c.is_ascii_digit()) && exponent.chars().all(|c| c.is_ascii_digit())).then_some(word)
}

pub(super) fn error_position(error: &pest::error::Error<Rule>) -> usize {
    match error.location {
        pest::error::InputLocation::Pos(p) => p,
        pest::error::InputLocation::Span((start, _)) => start,
    }
}

/// What the user could have written, as one phrase per token. Whitespace and comment openers are
/// always possible and never worth saying. pest does not export its token type, so the token is
/// read from its display form: literals print as themselves, character ranges as `a..z`.
fn token_words(token: String) -> Option<Expected> {
    let chars: Vec<char> = token.chars().collect();
    if let [start, '.', '.', _end] = chars.as_slice() {
        return match start {
            c if c.is_ascii_digit() => Some(Expected::Number),
            c if c.is_ascii_alphabetic() => Some(Expected::Name),
            // Whitespace and the `/` that opens a comment.
            _ => None,
        };
    }
    match token.as_str() {
        " " | "\t" | "\n" | "\r" | "//" | "/*" | "BUILTIN_RULE" | "" => None,
        "\"" => Some(Expected::Text),
        "_" => Some(Expected::Name),
        t if t.chars().all(|c| c.is_ascii_alphabetic()) => Some(Expected::Word(t.to_string())),
        t => Some(Expected::Punct(t.to_string())),
    }
}

fn rule_words(rule: Rule) -> Option<Expected> {
    Some(match rule {
        Rule::ident | Rule::raw_ident => Expected::Name,
        Rule::number | Rule::integer => Expected::Number,
        Rule::string => Expected::Text,
        Rule::unit => Expected::Unit,
        Rule::stmt => Expected::Statement,
        Rule::decl => Expected::Declaration,
        Rule::type_expr => Expected::Type,
        Rule::EOI => Expected::EndOfFile,
        Rule::expr | Rule::value => Expected::Expression,
        _ => return None,
    })
}

#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord)]
enum Expected {
    Word(String),
    Punct(String),
    Name,
    Number,
    Text,
    Unit,
    Expression,
    Statement,
    Declaration,
    Type,
    EndOfFile,
}

/// Tokens that only continue an expression already written. When something else is expected
/// too, they are left out: after `from rack` the interesting news is `with`, not `+`.
const CONTINUATIONS: &[&str] = &["in", "and", "or", "!=", "(", "*", "+", "-", ".", "/", "<", "<=", "==", ">", ">=", "["];

/// Tokens that start an expression.
const STARTERS: &[&str] = &["(", "-", "[", "true", "false", "not"];

fn summarize(mut expected: Vec<Expected>) -> Vec<String> {
    expected.sort();
    expected.dedup();
    let has = |e: &Expected| expected.contains(e);
    let starts_expression = (has(&Expected::Name) && has(&Expected::Number)) || has(&Expected::Expression);
    let mut kept: Vec<Expected> = Vec::new();
    if starts_expression {
        kept.push(Expected::Expression);
        for e in &expected {
            let is_starter = match e {
                Expected::Word(w) | Expected::Punct(w) => STARTERS.contains(&w.as_str()),
                Expected::Name | Expected::Number | Expected::Text | Expected::Expression => true,
                _ => false,
            };
            if !is_starter {
                kept.push(e.clone());
            }
        }
    } else {
        kept = expected.clone();
    }
    let is_continuation = |e: &Expected| match e {
        Expected::Word(w) | Expected::Punct(w) => CONTINUATIONS.contains(&w.as_str()),
        _ => false,
    };
    let has_other = kept.iter().any(|e| !is_continuation(e));
    if has_other {
        let had_continuations = kept.iter().any(is_continuation);
        kept.retain(|e| !is_continuation(e));
        if had_continuations && kept.len() < 3 {
            kept.push(Expected::Word(String::new()));
        }
    }
    kept.iter()
        .map(|e| match e {
            Expected::Word(w) if w.is_empty() => "an operator".to_string(),
            Expected::Word(w) | Expected::Punct(w) => format!("`{w}`"),
            Expected::Name => "a name".to_string(),
            Expected::Number => "a number".to_string(),
            Expected::Text => "a text in quotes".to_string(),
            Expected::Unit => "a unit".to_string(),
            Expected::Expression => "an expression".to_string(),
            Expected::Statement => "a statement".to_string(),
            Expected::Declaration => "a declaration".to_string(),
            Expected::Type => "a type".to_string(),
            Expected::EndOfFile => "end of file".to_string(),
        })
        .collect()
}

fn join_or(words: &[String]) -> String {
    match words {
        [] => String::new(),
        [one] => one.clone(),
        [init @ .., last] => format!("{} or {last}", init.join(", ")),
    }
}

/// The word or symbol at `position`, for "found `...`".
pub(super) fn found_at(source: &str, position: usize) -> String {
    let rest = source.get(position..).unwrap_or("");
    let word: String = rest.chars().take_while(|c| c.is_ascii_alphanumeric() || *c == '_').collect();
    if !word.is_empty() {
        return word;
    }
    rest.chars().next().map(|c| if c == '\n' || c == '\r' { "end of line".to_string() } else { c.to_string() }).unwrap_or_default()
}

fn similar_keyword(found: &str, expected: &[String]) -> Option<String> {
    if found.is_empty() || !found.chars().all(|c| c.is_ascii_alphabetic()) {
        return None;
    }
    expected
        .iter()
        .filter_map(|e| e.strip_prefix('`').and_then(|e| e.strip_suffix('`')))
        .filter(|w| w.chars().all(|c| c.is_ascii_alphabetic()) && *w != found)
        .filter_map(|w| Some((crate::edit_distance_within(found, w, 2)?, w)))
        .filter(|(d, w)| *d < w.len())
        .min()
        .map(|(_, w)| w.to_string())
}

/// A word just before the error that looks like a misspelt keyword (`protocl`, `reapeat`).
fn misspelt_keyword(source: &str, position: usize) -> Option<&'static str> {
    let before = source.get(..position)?;
    let words = before.rsplit(|c: char| !(c.is_ascii_alphanumeric() || c == '_')).filter(|w| !w.is_empty()).take(3);
    for word in words {
        if crate::KEYWORDS.contains(&word) {
            return None;
        }
        if let Some(keyword) = crate::did_you_mean(word, crate::KEYWORDS.iter().copied()) {
            if word.len() >= 3 {
                return Some(keyword);
            }
        }
    }
    None
}
