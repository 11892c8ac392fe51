//! Formatting: the whole document in the formatter's layout, as one edit.

use super::text::LineMap;
use super::Server;
use lsp_types::{DocumentFormattingParams, TextEdit};

pub fn formatting(server: &Server, params: DocumentFormattingParams) -> Option<Vec<TextEdit>> {
    let doc = server.document(&params.text_document.uri)?;
    let formatted = labflow_grammar::format::format(&doc.text).ok()?;
    if formatted == doc.text {
        return Some(Vec::new());
    }
    let range = LineMap::new(&doc.text).range(0, doc.text.len());
    Some(vec![TextEdit { range, new_text: formatted }])
}
