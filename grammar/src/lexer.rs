//! The one lexer for `.lab` text, with the grammar's rules for comments, texts, numbers and
//! units. The parser reads it for its syntax-error messages and its nesting check, the formatter
//! for the comments it puts back, and the language server for its semantic tokens.
//!
//! The lexer never fails: text the grammar would refuse still lexes (an unterminated text or
//! block comment runs to where it stops, with `terminated: false`; a character the language has
//! no use for is a [`TokenKind::Punct`] of its own). Whitespace is not a token. Token boundaries
//! are always character boundaries, so every token's range slices its source.
//!
//! A script function's body is Rhai, not Lab: callers that know where bodies are lex around them
//! ([`lex_outside`]).

use crate::lines;

/// What a token is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TokenKind {
    /// `// ...` up to (not including) the line break. `doc` for `///` (but not `////`).
    LineComment { doc: bool },
    /// `/* ... */`; comments do not nest. Unterminated, it runs to the end of the text.
    BlockComment { terminated: bool },
    /// `"..."` with `\` escapes; a text ends at its line (unterminated, it stops before the break).
    Text { terminated: bool },
    /// `12` or `1.5`, as the grammar's `number`.
    Number,
    /// A name or a keyword: a letter or `_`, then letters, digits and `_`.
    Word,
    /// A word the grammar reads as a unit here: right after a number or a `)` (of a point),
    /// with only spaces and block comments between, letters only or two runs of letters joined
    /// by `/` (`mm/s`), not a keyword. When a line break stands between (see
    /// [`Token::line_break_before`]) the grammar reads it as a name instead: a unit must be on
    /// the line of its number.
    Unit,
    /// `+ - * / < > = !`, or one of them followed by `=` (`==`, `<=`, `!=`).
    Operator,
    /// Any other single character: brackets, braces, `,`, `:`, `;`, `.`, and characters the
    /// language has no use for.
    Punct,
}

impl TokenKind {
    pub fn is_comment(self) -> bool {
        matches!(self, TokenKind::LineComment { .. } | TokenKind::BlockComment { .. })
    }
}

/// One token: its kind and byte range.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Token {
    pub kind: TokenKind,
    pub start: usize,
    pub end: usize,
    /// Whether a line break stands between this token and the last token before it that is not a
    /// comment (a break inside a block comment between them counts).
    pub line_break_before: bool,
}

impl Token {
    /// The token's text.
    pub fn text(self, source: &str) -> &str {
        source.get(self.start..self.end).unwrap_or("")
    }
}

/// The tokens of `source`, in order.
pub fn lex(source: &str) -> Lexer<'_> {
    Lexer { source, at: 0, broke: false, after_unit_opener: false }
}

/// The tokens of `source` outside the `skip` ranges (sorted, not overlapping, such as script
/// bodies), each lexed on its own; offsets are into `source`. A range that does not slice
/// `source` is not skipped.
pub fn lex_outside(source: &str, skip: &[(usize, usize)]) -> Vec<Token> {
    let mut out = Vec::new();
    let mut from = 0;
    for &(start, end) in skip {
        if start < from || end < start || source.get(start..end).is_none() {
            continue;
        }
        out.extend(lex(&source[from..start]).map(|t| t.shifted(from)));
        from = end;
    }
    out.extend(lex(&source[from..]).map(|t| t.shifted(from)));
    out
}

impl Token {
    fn shifted(self, by: usize) -> Token {
        Token { start: self.start + by, end: self.end + by, ..self }
    }
}

/// The lexer: an iterator over the tokens of one text.
pub struct Lexer<'s> {
    source: &'s str,
    at: usize,
    /// A line break since the last token that is not a comment.
    broke: bool,
    /// The last token that is not a comment was a number or a `)`: a unit may follow.
    after_unit_opener: bool,
}

impl Iterator for Lexer<'_> {
    type Item = Token;

    fn next(&mut self) -> Option<Token> {
        let bytes = self.source.as_bytes();
        // Whitespace.
        while let Some(&b) = bytes.get(self.at) {
            if lines::is_break(b) {
                self.broke = true;
            } else if !(b == b' ' || b == b'\t') {
                break;
            }
            self.at += 1;
        }
        let start = self.at;
        let &c = bytes.get(start)?;
        let mut i = start + 1;
        let kind = match c {
            b'/' if bytes.get(i) == Some(&b'/') => {
                let doc = bytes.get(i + 1) == Some(&b'/') && bytes.get(i + 2) != Some(&b'/');
                i = lines::line_end(self.source, i);
                TokenKind::LineComment { doc }
            }
            b'/' if bytes.get(i) == Some(&b'*') => {
                i += 1;
                let terminated = loop {
                    match bytes.get(i) {
                        None => break false,
                        Some(b'*') if bytes.get(i + 1) == Some(&b'/') => {
                            i += 2;
                            break true;
                        }
                        Some(&b) => {
                            self.broke |= lines::is_break(b);
                            i += 1;
                        }
                    }
                };
                // Bytes were skipped one at a time: come back to a character boundary (only an
                // unterminated comment can end inside a character, at the text's end).
                i = i.min(bytes.len());
                TokenKind::BlockComment { terminated }
            }
            b'"' => {
                let terminated = loop {
                    match bytes.get(i) {
                        None => break false,
                        Some(b'"') => {
                            i += 1;
                            break true;
                        }
                        Some(&b) if lines::is_break(b) => break false,
                        Some(b'\\') => {
                            // An escape takes the next character, unless that ends the line.
                            i += 1;
                            match self.source.get(i..).and_then(|rest| rest.chars().next()) {
                                Some(next) if next != '\n' && next != '\r' => i += next.len_utf8(),
                                _ => {}
                            }
                        }
                        Some(_) => i += 1,
                    }
                };
                TokenKind::Text { terminated }
            }
            b'0'..=b'9' => {
                while bytes.get(i).is_some_and(u8::is_ascii_digit) {
                    i += 1;
                }
                if bytes.get(i) == Some(&b'.') && bytes.get(i + 1).is_some_and(u8::is_ascii_digit) {
                    i += 1;
                    while bytes.get(i).is_some_and(u8::is_ascii_digit) {
                        i += 1;
                    }
                }
                TokenKind::Number
            }
            b'a'..=b'z' | b'A'..=b'Z' | b'_' => match self.after_unit_opener.then(|| unit_end(self.source, start)).flatten() {
                Some(end) => {
                    i = end;
                    TokenKind::Unit
                }
                None => {
                    while bytes.get(i).is_some_and(|b| b.is_ascii_alphanumeric() || *b == b'_') {
                        i += 1;
                    }
                    TokenKind::Word
                }
            },
            b'+' | b'-' | b'*' | b'/' | b'<' | b'>' | b'=' | b'!' => {
                if bytes.get(i) == Some(&b'=') {
                    i += 1;
                }
                TokenKind::Operator
            }
            _ => {
                i = start + self.source[start..].chars().next().map_or(1, char::len_utf8);
                TokenKind::Punct
            }
        };
        // Inside a text or a comment the scan went byte by byte; every stop is at an ASCII byte
        // or at the end, so `i` is a character boundary. Keep it one whatever happens.
        while !self.source.is_char_boundary(i) {
            i += 1;
        }
        self.at = i;
        let token = Token { kind, start, end: i, line_break_before: self.broke };
        if !kind.is_comment() {
            self.broke = false;
            self.after_unit_opener = kind == TokenKind::Number || (kind == TokenKind::Punct && c == b')');
        }
        Some(token)
    }
}

/// The end of a unit starting at `start` by the grammar's `unit` rule (letters, optionally `/`
/// and letters, not followed by a name character or `/`, not a keyword), if one does.
fn unit_end(source: &str, start: usize) -> Option<usize> {
    let bytes = source.as_bytes();
    let letters = |from: usize| from + bytes[from..].iter().take_while(|b| b.is_ascii_alphabetic()).count();
    let first = letters(start);
    if first == start {
        return None;
    }
    let mut end = first;
    if bytes.get(first) == Some(&b'/') {
        let second = letters(first + 1);
        if second > first + 1 {
            end = second;
        }
    }
    let continues = bytes.get(end).is_some_and(|b| b.is_ascii_alphanumeric() || *b == b'_' || *b == b'/');
    // The grammar refuses a keyword as a unit by its first word (`5 of x`, `30 frames`).
    (!continues && !crate::KEYWORDS.contains(&&source[start..first])).then_some(end)
}

#[cfg(test)]
mod tests {
    use super::TokenKind::*;
    use super::*;

    fn kinds(source: &str) -> Vec<(TokenKind, &str, bool)> {
        lex(source).map(|t| (t.kind, t.text(source), t.line_break_before)).collect()
    }

    #[test]
    fn every_kind_of_token_at_its_offsets() {
        // Offsets by hand: `let` 0..3, `d` 4..5, `=` 6..7, `1.5` 8..11, `mm/s` 12..16, `+` 17..18,
        // `(` 19..20, `2` 20..21, `)` 21..22, `cm` 23..25 (a point's unit), the comment 26..30
        // (`/**/`), `"t"` 31..34; 34 is a line break, `/// doc` 35..42, 42 a break, `x` 43..44,
        // `<=` 45..47, `;` 47..48.
        let source = "let d = 1.5 mm/s + (2) cm /**/ \"t\"\n/// doc\nx <=;";
        let tokens: Vec<Token> = lex(source).collect();
        let expected = [
            (Word, 0, 3, false),
            (Word, 4, 5, false),
            (Operator, 6, 7, false),
            (Number, 8, 11, false),
            (Unit, 12, 16, false),
            (Operator, 17, 18, false),
            (Punct, 19, 20, false),
            (Number, 20, 21, false),
            (Punct, 21, 22, false),
            (Unit, 23, 25, false),
            (BlockComment { terminated: true }, 26, 30, false),
            (Text { terminated: true }, 31, 34, false),
            (LineComment { doc: true }, 35, 42, true),
            (Word, 43, 44, true),
            (Operator, 45, 47, false),
            (Punct, 47, 48, false),
        ];
        let got: Vec<(TokenKind, usize, usize, bool)> = tokens.iter().map(|t| (t.kind, t.start, t.end, t.line_break_before)).collect();
        assert_eq!(got, expected);
    }

    #[test]
    fn units_are_read_where_the_grammar_reads_them() {
        // After a number on its line, with a block comment between: a unit.
        assert_eq!(kinds("5 /* settle */ s")[2], (Unit, "s", false));
        // A keyword is never a unit; a word with a digit is not one either.
        assert_eq!(kinds("5 of rack")[1], (Word, "of", false));
        assert_eq!(kinds("5 r1")[1], (Word, "r1", false));
        // `a/b` away from a number is a division, not a unit.
        assert_eq!(kinds("a/b").iter().map(|t| t.0).collect::<Vec<_>>(), [Word, Operator, Word]);
        // On the next line (after a `//` comment or not) the word is a name: it stays a unit in
        // shape, marked with the break so that the parser can say why.
        let next_line = kinds("let n = 10 // tip\nmm");
        assert_eq!(next_line[4], (LineComment { doc: false }, "// tip", false));
        assert_eq!(next_line[5], (Unit, "mm", true));
        // A `////` line is a plain comment, not documentation.
        assert_eq!(kinds("//// x")[0].0, LineComment { doc: false });
    }

    #[test]
    fn unterminated_texts_and_comments_stop_where_they_must() {
        // A text ends at its line: the next line lexes again.
        assert_eq!(kinds("\"open\nx"), [(Text { terminated: false }, "\"open", false), (Word, "x", true)]);
        // An escaped quote does not end a text; an escape before a line break does not take it.
        assert_eq!(kinds(r#""a\"b" c"#)[0], (Text { terminated: true }, r#""a\"b""#, false));
        assert_eq!(kinds("\"a\\\nb")[0], (Text { terminated: false }, "\"a\\", false));
        // A block comment runs to the end of the text, even inside a character.
        assert_eq!(kinds("x /* é"), [(Word, "x", false), (BlockComment { terminated: false }, "/* é", false)]);
        assert_eq!(kinds("\"é"), [(Text { terminated: false }, "\"é", false)]);
        // A character the language has no use for is one token, whole.
        assert_eq!(kinds("\u{FEFF}µ"), [(Punct, "\u{FEFF}", false), (Punct, "µ", false)]);
    }

    #[test]
    fn every_line_ending_is_a_break() {
        for source in ["a\nb", "a\r\nb", "a\rb"] {
            assert_eq!(kinds(source)[1], (Word, "b", true), "{source:?}");
        }
        // A `//` comment stops before `\r\n`, and a block comment spanning one carries the break.
        assert_eq!(kinds("x // c\r\ny")[1], (LineComment { doc: false }, "// c", false));
        let across = kinds("5 /* a\r\n */ mm");
        assert_eq!(across[2], (Unit, "mm", true));
        // A text stops at a lone `\r` as at `\n`.
        assert_eq!(kinds("\"a\rb\"")[0], (Text { terminated: false }, "\"a", false));
    }

    #[test]
    fn lexing_around_skipped_ranges_keeps_offsets() {
        let source = "a { \"x\" // } \n} b";
        // Skip `{ ... }` (offsets 2..15: the `}` on the second line is byte 14) as a script body
        // would be; `b` is byte 16.
        let tokens = lex_outside(source, &[(2, 15)]);
        let words: Vec<(&str, usize)> = tokens.iter().map(|t| (t.text(source), t.start)).collect();
        assert_eq!(words, [("a", 0), ("b", 16)]);
        // A range that does not slice the text is not skipped.
        assert_eq!(lex_outside("é", &[(1, 2)]).len(), 1);
    }
}
