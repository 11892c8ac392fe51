//! Completion: units after a number, members after a dot, the entities a keyword takes (stations
//! after `goto`, arms after `with`, ...), a declaration's missing fields, and otherwise keywords
//! and the names in scope.

use super::common::analysis;
use super::common::pipeline::{format_float, members_of, schema, Checked, Kind, ModelKind, Station, Ty, UNITS};
use super::text::LineMap;
use super::Server;
use labflow_grammar::ast::{self, Entry, Item};
use labflow_grammar::FileId;
use lsp_types::{CompletionItem, CompletionItemKind, CompletionParams, CompletionResponse, Documentation};

pub fn completion(server: &Server, params: CompletionParams) -> Option<CompletionResponse> {
    let doc = server.document(&params.text_document_position.text_document.uri)?;
    let checked = analysis(doc)?;
    // The cursor in the current text (the analysis may be of an older one).
    let offset = LineMap::new(&doc.text).offset(params.text_document_position.position);
    let before = &doc.text[..offset];
    let line = before.rsplit(['\n', '\r']).next().unwrap_or("");
    let word_start = line.trim_end_matches(|c: char| c.is_ascii_alphanumeric() || c == '_' || c == '/').len();
    let partial = &line[word_start..];
    let head = line[..word_start].trim_end();
    let mut items: Vec<CompletionItem> = Vec::new();
    let item = |label: &str, kind: CompletionItemKind, detail: String| CompletionItem {
        label: label.to_string(),
        kind: Some(kind),
        detail: (!detail.is_empty()).then_some(detail),
        ..CompletionItem::default()
    };
    let entities = |kinds: &[Kind]| -> Vec<CompletionItem> {
        checked
            .symbols
            .entities
            .iter()
            .filter(|e| kinds.contains(&e.kind))
            .map(|e| item(&e.name, CompletionItemKind::VARIABLE, e.kind.keyword().to_string()))
            .collect()
    };
    // A unit right after a number.
    if line[..word_start].ends_with(|c: char| c.is_ascii_digit() || c == ' ') && head.ends_with(|c: char| c.is_ascii_digit() || c == ')') {
        for unit in UNITS {
            items.push(item(unit.name, CompletionItemKind::UNIT, unit.dim.name()));
        }
        return Some(CompletionResponse::Array(filter(items, partial)));
    }
    // A member after a dot.
    if let Some(base) = head.strip_suffix('.').or_else(|| line[..word_start].strip_suffix('.')) {
        let name = base.rsplit(|c: char| !(c.is_ascii_alphanumeric() || c == '_')).next().unwrap_or("");
        items.extend(members(checked, name, offset));
        return Some(CompletionResponse::Array(filter(items, partial)));
    }
    let last_word = head.rsplit(|c: char| c.is_whitespace()).next().unwrap_or("");
    match last_word {
        "goto" | "localize" => {
            return Some(CompletionResponse::Array(filter(entities(&[Kind::Station]), partial)));
        }
        "with" => {
            let mut list = entities(&[Kind::Arm]);
            if head.contains("scan ") {
                list = entities(&[Kind::Camera]);
            }
            return Some(CompletionResponse::Array(filter(list, partial)));
        }
        "on" if head.contains("scan") => return Some(CompletionResponse::Array(filter(entities(&[Kind::Zone]), partial))),
        "using" => {
            for s in ["cv + touch", "cv", "vl", "vl + touch", "vl + cv + touch", "vl + cv"] {
                items.push(item(s, CompletionItemKind::ENUM_MEMBER, "localization strategy".to_string()));
            }
            return Some(CompletionResponse::Array(filter(items, partial)));
        }
        "from" | "at" => {
            let mut list = entities(&[Kind::Storage, Kind::Station]);
            list.extend(entities(&[Kind::Bins]));
            return Some(CompletionResponse::Array(filter(list, partial)));
        }
        _ => {}
    }
    // A field name at the start of a line inside a declaration.
    if head.is_empty() {
        if let Some((kind_fields, present)) = enclosing_block(checked, offset) {
            for f in kind_fields.fields {
                if !present.contains(&f.name.to_string()) {
                    let mut c = item(f.name, CompletionItemKind::FIELD, f.ty.describe());
                    c.documentation = Some(Documentation::String(f.doc.to_string()));
                    c.insert_text = Some(format!("{}: ", f.name));
                    items.push(c);
                }
            }
            if kind_fields.actions {
                items.push(item("action", CompletionItemKind::KEYWORD, "action NAME takes DURATION".to_string()));
            }
            for sub in kind_fields.sub_blocks {
                items.push(item(sub, CompletionItemKind::KEYWORD, format!("{sub} in marker {{ ... }}")));
            }
            return Some(CompletionResponse::Array(filter(items, partial)));
        }
    }
    // Anything else: keywords and the names in scope.
    for keyword in labflow_grammar::KEYWORDS {
        items.push(item(keyword, CompletionItemKind::KEYWORD, String::new()));
    }
    for kind in Kind::ALL {
        items.push(item(kind.keyword(), CompletionItemKind::KEYWORD, "declaration".to_string()));
    }
    for f in ["pose", "offset", "aruco", "apriltag", "iqr"] {
        items.push(item(f, CompletionItemKind::FUNCTION, String::new()));
    }
    for e in &checked.symbols.entities {
        items.push(item(&e.name, CompletionItemKind::VARIABLE, e.kind.keyword().to_string()));
    }
    if let Some(scope) = checked.symbols.scopes.first() {
        for name in scope.keys() {
            items.push(item(name, CompletionItemKind::STRUCT, String::new()));
        }
    }
    for p in checked.protocols() {
        for param in &p.params {
            items.push(item(&param.name.name, CompletionItemKind::VARIABLE, "parameter".to_string()));
        }
    }
    Some(CompletionResponse::Array(filter(items, partial)))
}

fn filter(mut items: Vec<CompletionItem>, partial: &str) -> Vec<CompletionItem> {
    items.retain(|i| i.label.starts_with(partial));
    items.sort_by(|a, b| a.label.cmp(&b.label));
    items.dedup_by(|a, b| a.label == b.label);
    items
}

/// Members of what `name` is: a station's frames, handover and actions, an arm's frames, ...
fn members(checked: &Checked, name: &str, offset: usize) -> Vec<CompletionItem> {
    let member = |label: &str, detail: &str| CompletionItem {
        label: label.to_string(),
        kind: Some(CompletionItemKind::FIELD),
        detail: Some(detail.to_string()),
        ..CompletionItem::default()
    };
    // The type of the name: a lab entity, or what the checker found for a variable.
    let ty = match checked.symbols.entity(name) {
        Some(e) => Some(Ty::Entity(e.kind)),
        None => checked
            .typed
            .protocols
            .iter()
            .flat_map(|p| p.exprs())
            .filter(|e| e.span.file == FileId(0) && (e.span.end as usize) <= offset)
            .filter(|e| matches!(&e.kind, labflow_check::typed::ExprKind::Name { name: n, .. } if n == name))
            .max_by_key(|e| e.span.end)
            .map(|e| e.ty.clone()),
    };
    let Some(ty) = ty else { return Vec::new() };
    let mut out: Vec<CompletionItem> = members_of(&ty).iter().map(|m| member(m, &ty.to_string())).collect();
    if ty == Ty::Entity(Kind::Station) {
        let stations: Vec<&Station> = match checked.lab.station(name) {
            Some(s) => vec![s],
            None => checked.lab.stations.iter().collect(),
        };
        for station in stations {
            for action in &station.actions {
                let mut c = member(&action.name, &format!("action, {} s", format_float(action.duration.get())));
                c.kind = Some(CompletionItemKind::METHOD);
                out.push(c);
            }
        }
    }
    out
}

/// The declaration kind whose block contains `offset`, and the fields it already has.
fn enclosing_block(checked: &Checked, offset: usize) -> Option<(&'static schema::KindSpec, Vec<String>)> {
    let module = checked.loaded.modules.first()?.ast.as_ref()?;
    let inside = |block: &ast::Block| block.span.start as usize <= offset && offset <= block.span.end as usize;
    let present = |block: &ast::Block| -> Vec<String> {
        block
            .entries
            .iter()
            .filter_map(|e| match e {
                Entry::Field(f) => Some(f.key.display()),
                _ => None,
            })
            .collect()
    };
    for item in &module.items {
        let decls: Vec<&ast::Decl> = match item {
            Item::Lab(lab) => lab.decls.iter().collect(),
            Item::Decl(d) => vec![d],
            _ => Vec::new(),
        };
        for decl in decls {
            if !inside(&decl.body) {
                continue;
            }
            let spec = Kind::from_keyword(&decl.kind.name)
                .map(schema::lab_kind)
                .or_else(|| ModelKind::from_keyword(&decl.kind.name).map(schema::model_kind))?;
            return Some((spec, present(&decl.body)));
        }
    }
    None
}
