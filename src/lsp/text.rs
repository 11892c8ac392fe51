//! Positions, ranges and URIs: between LSP's UTF-16 line/column and byte offsets.

use labflow_check::source::SourceFile;
use labflow_grammar::lines;
use lsp_types::{Position, Range, Uri};
use std::path::{Path, PathBuf};
use std::str::FromStr;

pub fn uri_to_path(uri: &Uri) -> PathBuf {
    let text = uri.as_str();
    match text.strip_prefix("file://") {
        Some(rest) => PathBuf::from(percent_decode(rest)),
        None => PathBuf::from(text),
    }
}

pub fn path_to_uri(path: &Path) -> Option<Uri> {
    let absolute = if path.is_absolute() { path.to_path_buf() } else { std::env::current_dir().ok()?.join(path) };
    Uri::from_str(&format!("file://{}", percent_encode(&absolute.to_string_lossy()))).ok()
}

fn percent_decode(text: &str) -> String {
    let bytes = text.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b'%' && i + 2 < bytes.len() {
            if let Ok(byte) = u8::from_str_radix(&text[i + 1..i + 3], 16) {
                out.push(byte);
                i += 3;
                continue;
            }
        }
        out.push(bytes[i]);
        i += 1;
    }
    String::from_utf8_lossy(&out).to_string()
}

fn percent_encode(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for byte in text.bytes() {
        match byte {
            b'A'..=b'Z' | b'a'..=b'z' | b'0'..=b'9' | b'/' | b'-' | b'_' | b'.' | b'~' => out.push(byte as char),
            other => out.push_str(&format!("%{other:02X}")),
        }
    }
    out
}

pub fn position(file: &SourceFile, offset: usize) -> Position {
    let (line, character) = file.utf16_position(offset);
    Position { line: line as u32, character: character as u32 }
}

pub fn range(file: &SourceFile, start: usize, end: usize) -> Range {
    Range { start: position(file, start), end: position(file, end) }
}

pub fn offset(file: &SourceFile, position: Position) -> usize {
    file.utf16_offset(position.line as usize, position.character as usize)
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
        // "🤖" is one scalar but two UTF-16 units and four bytes.
        let file = SourceFile::new("t", "a🤖b\nc", None);
        assert_eq!(position(&file, 5), Position { line: 0, character: 3 });
        assert_eq!(offset(&file, Position { line: 0, character: 3 }), 5);
        assert_eq!(offset(&file, Position { line: 1, character: 0 }), 7);
        // Past the end of a line clamps to the line's end.
        assert_eq!(offset(&file, Position { line: 0, character: 99 }), 6);
    }

    #[test]
    fn every_line_ending_the_protocol_names_ends_a_line() {
        // LF, CRLF and a lone CR: line 1 starts after each of them.
        for text in ["ab\ncd", "ab\r\ncd", "ab\rcd"] {
            let file = SourceFile::new("t", text, None);
            let start = text.len() - 2;
            assert_eq!(position(&file, start), Position { line: 1, character: 0 }, "{text:?}");
            assert_eq!(offset(&file, Position { line: 1, character: 1 }), start + 1, "{text:?}");
            // Past the end of line 0 clamps before its line break, not onto it.
            assert_eq!(offset(&file, Position { line: 0, character: 9 }), 2, "{text:?}");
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
    }
}
