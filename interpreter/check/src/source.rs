//! The files of one program: their names, texts and line tables.

use labflow_grammar::{lines, FileId, Span};
use line_index::{LineCol, LineIndex, TextSize};
use serde::Serialize;

#[derive(Clone, Debug)]
pub struct SourceFile {
    /// The name shown to users: the path as given, or `std/labware.lab` for the stdlib.
    pub name: String,
    pub text: String,
    /// Where the file came from, used to resolve its relative imports. `None` for the stdlib.
    pub origin: Option<std::path::PathBuf>,
    /// The line table (the `line-index` crate's, over the text as stored: every line break is
    /// a `\n` there, so its lines are the language's).
    lines: LineIndex,
}

impl SourceFile {
    /// A file with its line table. `\n`, `\r\n` and a lone `\r` each end a line; a lone `\r`
    /// is stored as `\n` (the same byte, so every offset is the original text's), so that what
    /// reads the text later (script bodies compiled by Rhai, the renderer, the line table) sees
    /// the same lines.
    pub fn new(name: impl Into<String>, text: impl Into<String>, origin: Option<std::path::PathBuf>) -> SourceFile {
        let mut text = text.into();
        if let std::borrow::Cow::Owned(fixed) = lines::lone_cr_to_lf(&text) {
            text = fixed;
        }
        // The crate counts in `u32`; loaded files are far smaller (4 MiB), and a longer text
        // is indexed as far as it can be, positions past that clamping to its end.
        let mut indexed = text.len().min(u32::MAX as usize - 1);
        while !text.is_char_boundary(indexed) {
            indexed -= 1;
        }
        let lines = LineIndex::new(&text[..indexed]);
        SourceFile { name: name.into(), text, origin, lines }
    }

    fn indexed_len(&self) -> usize {
        u32::from(self.lines.len()) as usize
    }

    /// The start and end (before its break) of a zero-based line.
    fn line_range(&self, line: usize) -> Option<(usize, usize)> {
        let range = self.lines.line(u32::try_from(line).ok()?)?;
        let (start, end) = (u32::from(range.start()) as usize, u32::from(range.end()) as usize);
        let content = self.text[start..end].trim_end_matches('\n').trim_end_matches('\r');
        Some((start, start + content.len()))
    }

    /// Zero-based line and column (in characters) of a byte offset.
    pub fn line_col(&self, offset: usize) -> (usize, usize) {
        let mut offset = offset.min(self.indexed_len());
        while !self.text.is_char_boundary(offset) {
            offset -= 1;
        }
        let size = TextSize::try_from(offset).unwrap_or_else(|_| self.lines.len());
        let Some(LineCol { line, col }) = self.lines.try_line_col(size) else { return (0, 0) };
        let start = offset - col as usize;
        (line as usize, self.text[start..offset].chars().count())
    }

    /// Byte offset of a zero-based line and character column (clamped to the line and the text).
    pub fn offset(&self, line: usize, column: usize) -> usize {
        let Some((start, end)) = self.line_range(line) else { return self.text.len() };
        let byte = self.text[start..end].char_indices().nth(column).map(|(i, _)| i).unwrap_or(end - start);
        start + byte
    }

    pub fn line_count(&self) -> usize {
        self.lines.line_col(self.lines.len()).line as usize + 1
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
#[derive(Clone, Debug, PartialEq, Eq, Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct Location {
    pub file: String,
    pub line: usize,
    pub column: usize,
    pub end_line: usize,
    pub end_column: usize,
}
