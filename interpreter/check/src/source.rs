//! The files of one program: their names, texts and line tables.

use labflow_grammar::{lines, FileId, Span};
use serde::Serialize;

#[derive(Clone, Debug)]
pub struct SourceFile {
    /// The name shown to users: the path as given, or `std/labware.lab` for the stdlib.
    pub name: String,
    pub text: String,
    /// Where the file came from, used to resolve its relative imports. `None` for the stdlib.
    pub origin: Option<std::path::PathBuf>,
    line_starts: Vec<usize>,
}

impl SourceFile {
    /// A file with its line table. `\n`, `\r\n` and a lone `\r` each end a line; a lone `\r`
    /// is stored as `\n` (the same byte, so every offset is the original text's), so that what
    /// reads the text later (script bodies compiled by Rhai, the renderer) sees the same lines.
    pub fn new(name: impl Into<String>, text: impl Into<String>, origin: Option<std::path::PathBuf>) -> SourceFile {
        let mut text = text.into();
        if let std::borrow::Cow::Owned(fixed) = lines::lone_cr_to_lf(&text) {
            text = fixed;
        }
        let line_starts = lines::line_starts(&text);
        SourceFile { name: name.into(), text, origin, line_starts }
    }

    /// Zero-based line and column (in characters) of a byte offset.
    pub fn line_col(&self, offset: usize) -> (usize, usize) {
        let offset = offset.min(self.text.len());
        let line = match self.line_starts.binary_search(&offset) {
            Ok(line) => line,
            Err(next) => next.saturating_sub(1),
        };
        let start = self.line_starts.get(line).copied().unwrap_or(0);
        let column = self.text.get(start..offset).map(|s| s.chars().count()).unwrap_or(0);
        (line, column)
    }

    /// Byte offset of a zero-based line and character column (clamped to the text).
    pub fn offset(&self, line: usize, column: usize) -> usize {
        let Some(&start) = self.line_starts.get(line) else {
            return self.text.len();
        };
        let line_end = lines::line_end(&self.text, start) - start;
        let line_text = &self.text[start..];
        let byte = line_text[..line_end].char_indices().nth(column).map(|(i, _)| i).unwrap_or(line_end);
        start + byte
    }

    pub fn line_count(&self) -> usize {
        self.line_starts.len()
    }

    /// Zero-based line and column in UTF-16 code units (what editors count) of a byte offset.
    pub fn utf16_position(&self, offset: usize) -> (usize, usize) {
        let offset = offset.min(self.text.len());
        let line = match self.line_starts.binary_search(&offset) {
            Ok(line) => line,
            Err(next) => next.saturating_sub(1),
        };
        let start = self.line_starts.get(line).copied().unwrap_or(0);
        let column = self.text.get(start..offset).map(|s| s.encode_utf16().count()).unwrap_or(0);
        (line, column)
    }

    /// The byte offset of a zero-based line and UTF-16 column, clamped to the line and the text.
    pub fn utf16_offset(&self, line: usize, column: usize) -> usize {
        let Some(&start) = self.line_starts.get(line) else {
            return self.text.len();
        };
        let rest = &self.text[start..];
        let line_end = lines::line_end(&self.text, start) - start;
        let mut units = 0;
        for (i, c) in rest[..line_end].char_indices() {
            if units >= column {
                return start + i;
            }
            units += c.len_utf16();
        }
        start + line_end
    }
}

/// All files of a program, indexed by [`FileId`].
#[derive(Clone, Debug, Default)]
pub struct SourceMap {
    files: Vec<SourceFile>,
}

impl SourceMap {
    pub fn new() -> SourceMap {
        SourceMap::default()
    }

    pub fn add(&mut self, file: SourceFile) -> FileId {
        let id = FileId(u32::try_from(self.files.len()).unwrap_or(u32::MAX));
        self.files.push(file);
        id
    }

    pub fn get(&self, id: FileId) -> Option<&SourceFile> {
        self.files.get(id.0 as usize)
    }

    pub fn files(&self) -> impl Iterator<Item = (FileId, &SourceFile)> {
        self.files.iter().enumerate().map(|(i, f)| (FileId(i as u32), f))
    }

    pub fn find(&self, name: &str) -> Option<FileId> {
        self.files.iter().position(|f| f.name == name).map(|i| FileId(i as u32))
    }

    /// Where a span starts, for messages and plans.
    pub fn location(&self, span: Span) -> Location {
        match self.get(span.file) {
            Some(file) => {
                let (line, column) = file.line_col(span.start as usize);
                let (end_line, end_column) = file.line_col(span.end as usize);
                Location { file: file.name.clone(), line: line + 1, column: column + 1, end_line: end_line + 1, end_column: end_column + 1 }
            }
            None => Location { file: String::from("?"), line: 0, column: 0, end_line: 0, end_column: 0 },
        }
    }

    pub fn text(&self, span: Span) -> &str {
        self.get(span.file).and_then(|f| f.text.get(span.range())).unwrap_or("")
    }
}

/// A one-based position, as people read them.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, serde::Deserialize)]
pub struct Location {
    pub file: String,
    pub line: usize,
    pub column: usize,
    pub end_line: usize,
    pub end_column: usize,
}
