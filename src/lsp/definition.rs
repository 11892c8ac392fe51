//! Go to definition: from a name to the declaration it refers to, in this file, another or the
//! standard library. The name under the cursor and what it names come from the typed tree.

use super::common::{analysis, def_at, location, Lines};
use super::Server;
use lsp_types::{GotoDefinitionParams, GotoDefinitionResponse};

pub fn definition(server: &Server, params: GotoDefinitionParams) -> Option<GotoDefinitionResponse> {
    let doc = server.document(&params.text_document_position_params.text_document.uri)?;
    let checked = analysis(doc)?;
    let mut lines = Lines::new(checked);
    let offset = lines.root_offset(params.text_document_position_params.position)?;
    let (_, def) = def_at(checked, offset)?;
    let location = location(&mut lines, def.span, doc, server.stdlib_dir.as_deref())?;
    Some(GotoDefinitionResponse::Scalar(location))
}
