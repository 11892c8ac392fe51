//! The outline: the lab with its declarations and their actions, model declarations, protocols
//! and script functions with their parameters.

use super::common::{analysis, type_text};
use super::text::LineMap;
use super::Server;
use labflow_grammar::ast::{self, Entry, Item};
use labflow_grammar::{FileId, Span};
use lsp_types::{DocumentSymbol, DocumentSymbolParams, DocumentSymbolResponse, Range, SymbolKind};

#[allow(deprecated)]
fn symbol(
    name: &str,
    detail: Option<String>,
    kind: SymbolKind,
    range: Range,
    selection: Range,
    children: Vec<DocumentSymbol>,
) -> DocumentSymbol {
    DocumentSymbol {
        name: name.to_string(),
        detail,
        kind,
        tags: None,
        deprecated: None,
        range,
        selection_range: selection,
        children: (!children.is_empty()).then_some(children),
    }
}

pub fn symbols(server: &Server, params: DocumentSymbolParams) -> Option<DocumentSymbolResponse> {
    let doc = server.document(&params.text_document.uri)?;
    let checked = analysis(doc)?;
    let module = checked.loaded.modules.first()?.ast.as_ref()?;
    let map = LineMap::new(&checked.sources.get(FileId(0))?.text);
    let r = |span: Span| map.range(span.start as usize, span.end as usize);
    let param_symbol = |name: &ast::Ident, ty: &ast::TypeExpr, span: Span| {
        symbol(&name.name, Some(type_text(ty)), SymbolKind::VARIABLE, r(span), r(name.span), Vec::new())
    };
    let decl_symbol = |d: &ast::Decl| {
        let kind = match d.kind.name.as_str() {
            "station" | "instrument" => SymbolKind::CLASS,
            "arm" | "base" | "camera" | "scanner" => SymbolKind::OBJECT,
            "storage" | "zone" | "labware" => SymbolKind::STRUCT,
            "bins" | "markers" => SymbolKind::ENUM,
            "button" => SymbolKind::EVENT,
            _ => SymbolKind::INTERFACE,
        };
        let children: Vec<DocumentSymbol> = d
            .body
            .entries
            .iter()
            .filter_map(|e| match e {
                Entry::Action(a) => {
                    Some(symbol(&a.name.name, Some("action".to_string()), SymbolKind::METHOD, r(a.span), r(a.name.span), Vec::new()))
                }
                _ => None,
            })
            .collect();
        symbol(&d.name.name, Some(d.kind.name.clone()), kind, r(d.span), r(d.name.span), children)
    };
    let mut out = Vec::new();
    for item in &module.items {
        match item {
            Item::Lab(lab) => {
                let children = lab.decls.iter().map(decl_symbol).collect();
                out.push(symbol(&lab.name.name, Some("lab".to_string()), SymbolKind::MODULE, r(lab.span), r(lab.name.span), children));
            }
            Item::Decl(d) => out.push(decl_symbol(d)),
            Item::Protocol(p) => {
                let children = p.params.iter().map(|q| param_symbol(&q.name, &q.ty, q.span)).collect();
                out.push(symbol(&p.name.name, Some("protocol".to_string()), SymbolKind::FUNCTION, r(p.span), r(p.name.span), children));
            }
            Item::Script(f) => {
                let children = f.params.iter().map(|q| param_symbol(&q.name, &q.ty, q.span)).collect();
                let detail = format!("script fn -> {}", type_text(&f.ret));
                out.push(symbol(&f.name.name, Some(detail), SymbolKind::FUNCTION, r(f.span), r(f.name.span), children));
            }
            Item::Use(_) => {}
        }
    }
    Some(DocumentSymbolResponse::Nested(out))
}
