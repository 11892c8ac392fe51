//! Positions, ranges and URIs: between LSP's UTF-16 line/column and byte offsets, and between
//! `file:` URIs and paths.
//!
//! Lines and UTF-16 columns come from the `line-index` crate, which ends lines at `\n` only. The
//! language ends them at `\n`, `\r\n` and a lone `\r` too (`labflow_grammar::lines`), so the
//! index is built over the text with every lone `\r` made a `\n` (the source map stores files
//! that way): one byte for one byte, so every offset means the same in both.

use labflow_grammar::lines;
use line_index::{LineCol, LineIndex, TextSize, WideEncoding, WideLineCol};
use lsp_types::{Position, Range, Uri};
use std::borrow::Cow;
use std::path::{Path, PathBuf};
use std::str::FromStr;

/// The path a `file:` URI names; any other URI is taken as a path as it is written.
pub fn uri_to_path(uri: &Uri) -> PathBuf {
    match url::Url::parse(uri.as_str()) {
        Ok(url) if url.scheme() == "file" => url.to_file_path().unwrap_or_else(|()| PathBuf::from(url.path())),
        _ => PathBuf::from(uri.as_str()),
    }
}

/// The `file:` URI of a path (made absolute against the current directory).
pub fn path_to_uri(path: &Path) -> Option<Uri> {
    let absolute = if path.is_absolute() { path.to_path_buf() } else { std::env::current_dir().ok()?.join(path) };
    let url = url::Url::from_file_path(&absolute).ok()?;
    Uri::from_str(url.as_str()).ok()
}

/// One text's lines, for converting between byte offsets and LSP positions.
pub struct LineMap<'t> {
    /// The text with lone `\r` made `\n`; at most `u32::MAX - 1` bytes of it are indexed.
    text: Cow<'t, str>,
    index: LineIndex,
}

impl<'t> LineMap<'t> {
    pub fn new(text: &'t str) -> LineMap<'t> {
        let text = lines::lone_cr_to_lf(text);
        // The crate counts in `u32` and refuses longer texts; positions past that clamp to it.
        let mut indexed = text.len().min(u32::MAX as usize - 1);
        while !text.is_char_boundary(indexed) {
            indexed -= 1;
        }
        let index = LineIndex::new(&text[..indexed]);
        LineMap { text, index }
    }

    fn indexed_len(&self) -> usize {
        u32::from(self.index.len()) as usize
    }

    /// The position of a byte offset (clamped to the text, and back to a character's start).
    pub fn position(&self, offset: usize) -> Position {
        let mut offset = offset.min(self.indexed_len());
        while !self.text.is_char_boundary(offset) {
            offset -= 1;
        }
        let size = TextSize::try_from(offset).unwrap_or_else(|_| self.index.len());
        let wide = self.index.try_line_col(size).and_then(|line_col| self.index.to_wide(WideEncoding::Utf16, line_col));
        wide.map_or(Position { line: 0, character: 0 }, |w| Position { line: w.line, character: w.col })
    }

    pub fn range(&self, start: usize, end: usize) -> Range {
        Range { start: self.position(start), end: self.position(end) }
    }

    /// The byte offset of a position, clamped to its line (before the line break) and to the
    /// text; a column inside a character (half of a surrogate pair) goes to the character's end.
    pub fn offset(&self, position: Position) -> usize {
        let Some(line) = self.index.line(position.line) else { return self.indexed_len() };
        let (start, end) = (u32::from(line.start()) as usize, u32::from(line.end()) as usize);
        // The line's text without its break (`\r\n` or `\n`; lone `\r` is `\n` here).
        let content_end = start + self.text[start..end].trim_end_matches('\n').trim_end_matches('\r').len();
        let utf8 = self.index.to_utf8(WideEncoding::Utf16, WideLineCol { line: position.line, col: position.character });
        let column = utf8.map_or(usize::MAX, |LineCol { col, .. }| col as usize);
        let mut offset = start.saturating_add(column).min(content_end);
        while !self.text.is_char_boundary(offset) {
            offset += 1;
        }
        offset
    }
}

/// Applies an incremental change to a buffer; returns the byte range it replaced.
pub fn apply_change(text: &mut String, range: Range, replacement: &str) -> (usize, usize) {
    let start = offset_in(text, range.start);
    let end = offset_in(text, range.end).max(start);
    text.replace_range(start..end, replacement);
    (start, end)
}

/// A position's byte offset, without building a line table (one edit touches one place). Lines
/// end at `\n`, `\r\n` or a lone `\r`, as the protocol counts them.
fn offset_in(text: &str, position: Position) -> usize {
    let mut line_start = 0;
    for _ in 0..position.line {
        let end = lines::line_end(text, line_start);
        if end == text.len() {
            return text.len();
        }
        line_start = end + lines::break_len(text.as_bytes(), end);
    }
    let rest = &text[line_start..];
    let line_end = lines::line_end(text, line_start) - line_start;
    let mut units = 0;
    for (i, c) in rest[..line_end].char_indices() {
        if units >= position.character as usize {
            return line_start + i;
        }
        units += c.len_utf16();
    }
    line_start + line_end
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utf16_columns_count_surrogate_pairs() {
        // "🤖" is one scalar but two UTF-16 units and four bytes: `b` is byte 5, column 3.
        let map = LineMap::new("a🤖b\nc");
        assert_eq!(map.position(5), Position { line: 0, character: 3 });
        assert_eq!(map.offset(Position { line: 0, character: 3 }), 5);
        assert_eq!(map.offset(Position { line: 1, character: 0 }), 7);
        // Past the end of a line clamps to the line's end; inside the pair goes past it.
        assert_eq!(map.offset(Position { line: 0, character: 99 }), 6);
        assert_eq!(map.offset(Position { line: 0, character: 2 }), 5);
        // An offset inside a character is that character's position; past the text, its end.
        assert_eq!(map.position(3), Position { line: 0, character: 1 });
        assert_eq!(map.position(99), Position { line: 1, character: 1 });
        assert_eq!(map.offset(Position { line: 7, character: 0 }), 8);
    }

    #[test]
    fn every_line_ending_the_protocol_names_ends_a_line() {
        // LF, CRLF and a lone CR: line 1 starts after each of them.
        for text in ["ab\ncd", "ab\r\ncd", "ab\rcd"] {
            let map = LineMap::new(text);
            let start = text.len() - 2;
            assert_eq!(map.position(start), Position { line: 1, character: 0 }, "{text:?}");
            assert_eq!(map.offset(Position { line: 1, character: 1 }), start + 1, "{text:?}");
            // Past the end of line 0 clamps before its line break, not onto it.
            assert_eq!(map.offset(Position { line: 0, character: 9 }), 2, "{text:?}");
            let mut edited = text.to_string();
            apply_change(&mut edited, Range { start: Position { line: 1, character: 0 }, end: Position { line: 1, character: 1 } }, "X");
            assert_eq!(&edited[start..], "Xd", "{text:?}");
        }
    }

    #[test]
    fn changes_apply_by_range() {
        let mut text = "wait 1 s\nlog \"x\"\n".to_string();
        apply_change(&mut text, Range { start: Position { line: 0, character: 5 }, end: Position { line: 0, character: 6 } }, "20");
        assert_eq!(text, "wait 20 s\nlog \"x\"\n");
    }

    #[test]
    fn paths_survive_a_round_trip_through_uris() {
        let path = Path::new("/tmp/a dir/cmc.lab");
        let uri = path_to_uri(path).expect("a uri");
        assert_eq!(uri.as_str(), "file:///tmp/a%20dir/cmc.lab");
        assert_eq!(uri_to_path(&uri), path);
        // Characters outside ASCII are percent-encoded as UTF-8 and decoded back.
        let path = Path::new("/tmp/é#x/a.lab");
        let uri = path_to_uri(path).expect("a uri");
        assert_eq!(uri.as_str(), "file:///tmp/%C3%A9%23x/a.lab");
        assert_eq!(uri_to_path(&uri), path);
        // A URI of another scheme is taken as written.
        let other = Uri::from_str("untitled:Untitled-1").expect("a uri");
        assert_eq!(uri_to_path(&other), PathBuf::from("untitled:Untitled-1"));
    }
}
