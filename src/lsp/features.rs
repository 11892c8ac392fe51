//! What the server answers: diagnostics, hover, definitions, references, completion, the
//! outline, formatting and semantic tokens, all read from the checker's results.

use super::text::{self, path_to_uri};
use super::{Document, Server};
use labflow_grammar::ast::{self, Entry, Item};
use labflow_grammar::lexer::{self, TokenKind};
use labflow_grammar::lines::is_break;
use labflow_grammar::{FileId, Severity, Span};
use labflow_interpreter::eval::members_of;
use labflow_interpreter::schema;
use labflow_interpreter::source::SourceFile;
use labflow_interpreter::types::{Kind, ModelKind, Ty};
use labflow_interpreter::units::UNITS;
use labflow_interpreter::Checked;
use lsp_types::*;
use std::path::Path;

// --- diagnostics ----------------------------------------------------------------------------

pub fn diagnostics(doc: &Document, checked: &Checked, stdlib: Option<&Path>) -> Vec<Diagnostic> {
    let Some(root) = checked.sources.get(FileId(0)) else { return Vec::new() };
    let mut out = Vec::new();
    for d in &checked.diagnostics {
        let primary = if d.primary.span.file == FileId(0) {
            d.primary.span
        } else {
            // A problem in an imported file shows on the `use` that brought it in.
            match import_span(checked, d.primary.span.file) {
                Some(span) => span,
                None => continue,
            }
        };
        let mut message = d.message.clone();
        if d.primary.span.file != FileId(0) {
            let name = checked.sources.get(d.primary.span.file).map(|f| f.name.clone()).unwrap_or_default();
            let line = checked.sources.location(d.primary.span).line;
            message = format!("in {name}:{line}: {message}");
        }
        if let Some(hint) = &d.hint {
            message.push_str(&format!("\nhelp: {hint}"));
        }
        let related: Vec<DiagnosticRelatedInformation> = std::iter::once(&d.primary)
            .filter(|_| d.primary.span.file == FileId(0))
            .chain(d.labels.iter())
            .filter_map(|label| {
                let location = location(checked, label.span, doc, stdlib)?;
                Some(DiagnosticRelatedInformation { location, message: label.message.clone() })
            })
            .collect();
        out.push(Diagnostic {
            range: text::range(root, primary.start as usize, primary.end as usize),
            severity: Some(match d.severity {
                Severity::Error => DiagnosticSeverity::ERROR,
                Severity::Warning => DiagnosticSeverity::WARNING,
            }),
            code: Some(NumberOrString::String(d.code.to_string())),
            source: Some("labflow".to_string()),
            message,
            related_information: (!related.is_empty()).then_some(related),
            ..Diagnostic::default()
        });
    }
    out
}

/// The `use` in the root file that (directly) brought a file in.
fn import_span(checked: &Checked, file: FileId) -> Option<Span> {
    let module = checked.loaded.modules.iter().position(|m| m.file == file)?;
    checked.loaded.modules.first()?.imports.iter().find(|i| i.module == module).map(|i| i.span)
}

/// Where a span is, as an LSP location: the open document, a file on disk, or the stdlib copy.
fn location(checked: &Checked, span: Span, doc: &Document, stdlib: Option<&Path>) -> Option<Location> {
    let file = checked.sources.get(span.file)?;
    let uri = if span.file == FileId(0) {
        doc.uri.clone()
    } else if let Some(origin) = &file.origin {
        path_to_uri(origin)?
    } else {
        let name = file.name.strip_prefix("std/")?;
        path_to_uri(&stdlib?.join(name))?
    };
    Some(Location { uri, range: text::range(file, span.start as usize, span.end as usize) })
}

/// The analysis to answer from: the current one when it parsed, else the last that did.
fn analysis(doc: &Document) -> Option<&Checked> {
    match &doc.analysis {
        Some(a) if a.loaded.modules.first().is_some_and(|m| m.ast.is_some()) => Some(a),
        _ => doc.last_good.as_ref().or(doc.analysis.as_ref()),
    }
}

fn root(checked: &Checked) -> Option<&SourceFile> {
    checked.sources.get(FileId(0))
}

fn offset_of(checked: &Checked, position: Position) -> Option<usize> {
    Some(text::offset(root(checked)?, position))
}

// --- hover ------------------------------------------------------------------------------------

pub fn hover(server: &Server, params: HoverParams) -> Option<Hover> {
    let doc = server.document(&params.text_document_position_params.text_document.uri)?;
    let checked = analysis(doc)?;
    let offset = offset_of(checked, params.text_document_position_params.position)?;
    let at = |span: &Span| span.file == FileId(0) && span.start as usize <= offset && offset <= span.end as usize;
    let mut parts: Vec<String> = Vec::new();
    let mut range_span: Option<Span> = None;
    // The smallest expression under the cursor: its type, dimension and frame.
    if let Some((span, ty)) = checked.types.iter().filter(|(s, _)| at(s)).min_by_key(|(s, _)| s.len()) {
        let text = checked.sources.text(*span);
        parts.push(format!("```lab\n{}: {}\n```", shorten(text), describe(ty)));
        range_span = Some(*span);
    }
    // A name: what it refers to and its documentation.
    let target = checked.references.iter().find(|r| at(&r.use_span)).map(|r| r.def_span).or_else(|| declaration_at(checked, offset));
    if let Some(def) = target {
        if let Some(info) = declaration_info(checked, def) {
            parts.push(info);
        }
        range_span = range_span.or(Some(def));
    }
    if parts.is_empty() {
        return None;
    }
    let file = root(checked)?;
    Some(Hover {
        contents: HoverContents::Markup(MarkupContent { kind: MarkupKind::Markdown, value: parts.join("\n\n---\n\n") }),
        range: range_span.filter(|s| s.file == FileId(0)).map(|s| text::range(file, s.start as usize, s.end as usize)),
    })
}

fn shorten(text: &str) -> String {
    let one_line = text.split_whitespace().collect::<Vec<_>>().join(" ");
    if one_line.chars().count() > 60 {
        format!("{}…", one_line.chars().take(59).collect::<String>())
    } else {
        one_line
    }
}

/// A type as a user reads it: dimension with its unit, pose with its frame.
fn describe(ty: &Ty) -> String {
    match ty {
        Ty::Quantity(dim) => format!("{} ({})", dim.name(), dim.canonical_unit()),
        Ty::List(item) => format!("list of {}", describe(item)),
        other => other.to_string(),
    }
}

/// The declaration whose name is at `offset` in the root file.
fn declaration_at(checked: &Checked, offset: usize) -> Option<Span> {
    let contains = |span: &Span| span.file == FileId(0) && span.start as usize <= offset && offset <= span.end as usize;
    checked
        .symbols
        .entities
        .iter()
        .map(|e| e.decl.name.span)
        .chain(checked.symbols.models.iter().map(|m| m.decl.name.span))
        .chain(checked.symbols.protocols.iter().map(|p| p.protocol.name.span))
        .chain(checked.symbols.scripts.iter().map(|s| s.def.name.span))
        .find(contains)
}

/// What a declaration is, with its doc comment.
fn declaration_info(checked: &Checked, def: Span) -> Option<String> {
    let symbols = &checked.symbols;
    if let Some(entity) = symbols.entities.iter().find(|e| e.decl.name.span == def) {
        let model = entity.decl.model.as_ref().map(|m| format!(": {}", m.name)).unwrap_or_default();
        let mut text = format!("```lab\n{} {}{model}\n```", entity.kind.keyword(), entity.name);
        if let Some(doc) = &entity.decl.doc {
            text.push_str(&format!("\n\n{doc}"));
        }
        text.push_str(&format!("\n\n*{}*", schema::lab_kind(entity.kind).doc));
        if entity.kind == Kind::Station {
            if let Some(station) = checked.lab.station(&entity.name) {
                let actions: Vec<String> = station
                    .actions
                    .iter()
                    .map(|a| format!("`{}` {} s", a.name, labflow_interpreter::units::format_float(a.duration.get())))
                    .collect();
                if !actions.is_empty() {
                    text.push_str(&format!("\n\nactions: {}", actions.join(", ")));
                }
            }
        }
        return Some(text);
    }
    if let Some(model) = symbols.models.iter().find(|m| m.decl.name.span == def) {
        let mut text = format!("```lab\n{} {}\n```", model.kind.keyword(), model.name);
        if let Some(doc) = &model.decl.doc {
            text.push_str(&format!("\n\n{doc}"));
        }
        return Some(text);
    }
    if let Some(p) = symbols.protocols.iter().find(|p| p.protocol.name.span == def) {
        let params: Vec<String> = p.protocol.params.iter().map(|p| format!("{}: {}", p.name.name, type_text(&p.ty))).collect();
        let mut text = format!("```lab\nprotocol {}({})\n```", p.protocol.name.name, params.join(", "));
        if let Some(doc) = &p.protocol.doc {
            text.push_str(&format!("\n\n{doc}"));
        }
        return Some(text);
    }
    if let Some(script) = symbols.scripts.iter().find(|s| s.def.name.span == def) {
        let params: Vec<String> = script.def.params.iter().map(|p| format!("{}: {}", p.name.name, type_text(&p.ty))).collect();
        let mut text = format!("```lab\nscript fn {}({}) -> {}\n```", script.def.name.name, params.join(", "), type_text(&script.def.ret));
        if let Some(doc) = &script.def.doc {
            text.push_str(&format!("\n\n{doc}"));
        }
        let body = match script.file.and_then(|i| checked.loaded.scripts.get(i)) {
            Some(file) => format!("defined in Rhai in `{}`", file.name),
            None => "written in Rhai".to_string(),
        };
        text.push_str(&format!("\n\n*A script function, {body}; it runs sandboxed with the lab's script limits.*"));
        return Some(text);
    }
    if def.start == 0 && def.end == 0 {
        let file = checked.sources.get(def.file)?;
        return Some(format!("module `{}`", file.name));
    }
    None
}

fn type_text(ty: &ast::TypeExpr) -> String {
    let mut text = if ty.args.is_empty() {
        ty.name.name.clone()
    } else {
        format!("{}<{}>", ty.name.name, ty.args.iter().map(type_text).collect::<Vec<_>>().join(", "))
    };
    if let Some(frame) = &ty.frame {
        text.push_str(&format!(" in {}", frame.display()));
    }
    text
}

// --- definitions and references -----------------------------------------------------------------

pub fn definition(server: &Server, params: GotoDefinitionParams) -> Option<GotoDefinitionResponse> {
    let doc = server.document(&params.text_document_position_params.text_document.uri)?;
    let checked = analysis(doc)?;
    let offset = offset_of(checked, params.text_document_position_params.position)?;
    let reference = checked.references.iter().find(|r| r.use_span.file == FileId(0) && r.use_span.contains(offset))?;
    let location = location(checked, reference.def_span, doc, server.stdlib_dir.as_deref())?;
    Some(GotoDefinitionResponse::Scalar(location))
}

pub fn references(server: &Server, params: ReferenceParams) -> Option<Vec<Location>> {
    let doc = server.document(&params.text_document_position.text_document.uri)?;
    let checked = analysis(doc)?;
    let offset = offset_of(checked, params.text_document_position.position)?;
    let def = checked
        .references
        .iter()
        .find(|r| r.use_span.file == FileId(0) && r.use_span.contains(offset))
        .map(|r| r.def_span)
        .or_else(|| declaration_at(checked, offset))?;
    let mut locations: Vec<Location> = Vec::new();
    if params.context.include_declaration {
        locations.extend(location(checked, def, doc, server.stdlib_dir.as_deref()));
    }
    for r in checked.references.iter().filter(|r| r.def_span == def) {
        if let Some(l) = location(checked, r.use_span, doc, server.stdlib_dir.as_deref()) {
            if !locations.contains(&l) {
                locations.push(l);
            }
        }
    }
    Some(locations)
}

// --- completion ---------------------------------------------------------------------------------

pub fn completion(server: &Server, params: CompletionParams) -> Option<CompletionResponse> {
    let doc = server.document(&params.text_document_position.text_document.uri)?;
    let checked = analysis(doc)?;
    // The cursor in the current text (the analysis may be of an older one).
    let current = SourceFile::new("", doc.text.clone(), None);
    let offset = text::offset(&current, params.text_document_position.position);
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
            for s in ["cv + touch", "cv", "vl", "vl + touch"] {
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
            .types
            .iter()
            .rfind(|(s, _)| s.file == FileId(0) && (s.end as usize) <= offset && checked.sources.text(*s) == name)
            .map(|(_, t)| t.clone()),
    };
    let Some(ty) = ty else { return Vec::new() };
    let mut out: Vec<CompletionItem> = members_of(&ty).iter().map(|m| member(m, &ty.to_string())).collect();
    if ty == Ty::Entity(Kind::Station) {
        let stations: Vec<&labflow_interpreter::model::Station> = match checked.lab.station(name) {
            Some(s) => vec![s],
            None => checked.lab.stations.iter().collect(),
        };
        for station in stations {
            for action in &station.actions {
                let mut c = member(&action.name, &format!("action, {} s", labflow_interpreter::units::format_float(action.duration.get())));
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

// --- outline ------------------------------------------------------------------------------------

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
    let file = root(checked)?;
    let module = checked.loaded.modules.first()?.ast.as_ref()?;
    let r = |span: Span| text::range(file, span.start as usize, span.end as usize);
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

// --- formatting ---------------------------------------------------------------------------------

pub fn formatting(server: &Server, params: DocumentFormattingParams) -> Option<Vec<TextEdit>> {
    let doc = server.document(&params.text_document.uri)?;
    let formatted = labflow_grammar::format::format(&doc.text).ok()?;
    if formatted == doc.text {
        return Some(Vec::new());
    }
    let file = SourceFile::new("", doc.text.clone(), None);
    Some(vec![TextEdit { range: text::range(&file, 0, doc.text.len()), new_text: formatted }])
}

// --- semantic tokens ------------------------------------------------------------------------------

const TOKEN_TYPES: [SemanticTokenType; 12] = [
    SemanticTokenType::KEYWORD,
    SemanticTokenType::TYPE,
    SemanticTokenType::VARIABLE,
    SemanticTokenType::PARAMETER,
    SemanticTokenType::PROPERTY,
    SemanticTokenType::FUNCTION,
    SemanticTokenType::NUMBER,
    SemanticTokenType::STRING,
    SemanticTokenType::COMMENT,
    SemanticTokenType::OPERATOR,
    SemanticTokenType::NAMESPACE,
    SemanticTokenType::MACRO,
];

pub fn legend() -> SemanticTokensLegend {
    SemanticTokensLegend {
        token_types: TOKEN_TYPES.to_vec(),
        token_modifiers: vec![SemanticTokenModifier::DECLARATION, SemanticTokenModifier::DOCUMENTATION],
    }
}

fn token_index(t: SemanticTokenType) -> u32 {
    TOKEN_TYPES.iter().position(|x| *x == t).unwrap_or(0) as u32
}

pub fn semantic_tokens(server: &Server, params: SemanticTokensParams) -> Option<SemanticTokensResult> {
    let doc = server.document(&params.text_document.uri)?;
    let checked = analysis(doc)?;
    let file = SourceFile::new("", doc.text.clone(), None);
    let mut tokens: Vec<(usize, usize, u32, u32)> = Vec::new();
    // Script bodies are Rhai: they get Rhai's tokens, and the Lab lexer sees only the rest.
    let bodies = script_bodies(checked, &doc.text);
    let ranges: Vec<(usize, usize)> = bodies.iter().map(|(start, end, _)| (*start, *end)).collect();
    let lab_tokens = lexer::lex_outside(&doc.text, &ranges);
    for (body_start, body_end, params) in &bodies {
        for (a, b, kind) in lex_rhai(&doc.text[*body_start..*body_end]) {
            let (a, b) = (a + body_start, b + body_start);
            let ty = match kind {
                RhaiToken::Comment => SemanticTokenType::COMMENT,
                RhaiToken::Text => SemanticTokenType::STRING,
                RhaiToken::Number => SemanticTokenType::NUMBER,
                RhaiToken::Keyword => SemanticTokenType::KEYWORD,
                RhaiToken::Operator => SemanticTokenType::OPERATOR,
                RhaiToken::Call => SemanticTokenType::FUNCTION,
                RhaiToken::Word if params.iter().any(|p| p == &doc.text[a..b]) => SemanticTokenType::PARAMETER,
                RhaiToken::Word => continue,
            };
            tokens.push((a, b, token_index(ty), 0));
        }
    }
    for token in lab_tokens {
        let (start, end) = (token.start, token.end);
        let (ty, modifiers) = match token.kind {
            TokenKind::LineComment { doc: true } => (SemanticTokenType::COMMENT, 2),
            TokenKind::LineComment { doc: false } | TokenKind::BlockComment { .. } => (SemanticTokenType::COMMENT, 0),
            TokenKind::Text { .. } => (SemanticTokenType::STRING, 0),
            TokenKind::Number => (SemanticTokenType::NUMBER, 0),
            // A unit on the line of its number; on a later line the grammar reads it as a name.
            TokenKind::Unit if !token.line_break_before => (SemanticTokenType::MACRO, 0),
            TokenKind::Operator => (SemanticTokenType::OPERATOR, 0),
            TokenKind::Punct => continue,
            TokenKind::Word | TokenKind::Unit => {
                let word = &doc.text[start..end];
                let next = doc.text[end..].trim_start();
                if labflow_grammar::KEYWORDS.contains(&word) {
                    (SemanticTokenType::KEYWORD, 0)
                } else if schema::all_keywords().contains(&word) && next.starts_with(|c: char| c.is_ascii_alphabetic()) {
                    (SemanticTokenType::TYPE, 0)
                } else if next.starts_with('(') && ["pose", "offset", "aruco", "apriltag", "iqr"].contains(&word) {
                    (SemanticTokenType::FUNCTION, 0)
                } else if next.starts_with(':') && !next.starts_with("::") && !is_reference(checked, start) {
                    (SemanticTokenType::PROPERTY, 0)
                } else {
                    match reference_kind(checked, start) {
                        Some(Referent::Model) => (SemanticTokenType::TYPE, 0),
                        Some(Referent::Module) => (SemanticTokenType::NAMESPACE, 0),
                        Some(Referent::Parameter) => (SemanticTokenType::PARAMETER, 0),
                        Some(Referent::Other) => (SemanticTokenType::VARIABLE, 0),
                        None if is_declaration(checked, start) => (SemanticTokenType::VARIABLE, 1),
                        None => continue,
                    }
                }
            }
        };
        tokens.push((start, end, token_index(ty), modifiers));
    }
    tokens.sort_by_key(|t| t.0);
    let mut data = Vec::with_capacity(tokens.len());
    let (mut last_line, mut last_col) = (0u32, 0u32);
    for (start, end, ty, modifiers) in tokens {
        // Multi-line tokens (block comments) are sent one line at a time.
        let mut piece_start = start;
        while piece_start < end {
            let line_end = labflow_grammar::lines::line_end(&doc.text, piece_start).min(end);
            let p = text::position(&file, piece_start);
            let length = doc.text[piece_start..line_end].encode_utf16().count() as u32;
            if length > 0 {
                let delta_line = p.line - last_line;
                let delta_start = if delta_line == 0 { p.character - last_col } else { p.character };
                data.push(SemanticToken { delta_line, delta_start, length, token_type: ty, token_modifiers_bitset: modifiers });
                last_line = p.line;
                last_col = p.character;
            }
            piece_start = line_end + labflow_grammar::lines::break_len(doc.text.as_bytes(), line_end).max(1);
        }
    }
    Some(SemanticTokensResult::Tokens(SemanticTokens { result_id: None, data }))
}

enum Referent {
    Model,
    Module,
    Parameter,
    Other,
}

fn is_reference(checked: &Checked, offset: usize) -> bool {
    checked.references.iter().any(|r| r.use_span.file == FileId(0) && r.use_span.start as usize == offset)
}

fn reference_kind(checked: &Checked, offset: usize) -> Option<Referent> {
    let r = checked.references.iter().find(|r| r.use_span.file == FileId(0) && r.use_span.start as usize == offset)?;
    if checked.symbols.models.iter().any(|m| m.decl.name.span == r.def_span) {
        return Some(Referent::Model);
    }
    if r.def_span.start == 0 && r.def_span.end == 0 {
        return Some(Referent::Module);
    }
    let is_param = checked.protocols().iter().any(|p| p.params.iter().any(|param| param.name.span == r.def_span));
    Some(if is_param { Referent::Parameter } else { Referent::Other })
}

fn is_declaration(checked: &Checked, offset: usize) -> bool {
    declaration_at(checked, offset).is_some_and(|s| s.start as usize == offset)
}

/// The byte ranges of the open file's script bodies, in order, each with its parameters' names.
fn script_bodies(checked: &Checked, text: &str) -> Vec<(usize, usize, Vec<String>)> {
    let Some(module) = checked.loaded.modules.first().and_then(|m| m.ast.as_ref()) else { return Vec::new() };
    let mut out: Vec<(usize, usize, Vec<String>)> = module
        .items
        .iter()
        .filter_map(|item| match item {
            Item::Script(f) => {
                let body = f.body.as_ref()?;
                let params = f.params.iter().map(|p| p.name.name.clone()).collect();
                Some((body.span.start as usize, body.span.end as usize, params))
            }
            _ => None,
        })
        .collect();
    out.sort_by_key(|b| b.0);
    // Bodies never overlap; a stale analysis of an edited buffer must not make them.
    let mut end = 0;
    out.retain(|b| {
        let keep = b.0 >= end && b.0 <= b.1 && text.get(b.0..b.1).is_some();
        if keep {
            end = b.1;
        }
        keep
    });
    out
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum RhaiToken {
    Comment,
    Text,
    Number,
    Keyword,
    Operator,
    /// A name followed by `(`.
    Call,
    Word,
}

/// Rhai's reserved words that scripts here can use.
const RHAI_KEYWORDS: &[&str] = &[
    "let", "const", "if", "else", "switch", "do", "while", "until", "loop", "for", "in", "break", "continue", "return", "throw", "try",
    "catch", "fn", "private", "true", "false", "this", "global",
];

/// A small lexer for Rhai bodies: comments (block comments nest), strings with escapes,
/// back-tick strings (which may span lines), character literals, numbers, names and operators.
fn lex_rhai(source: &str) -> Vec<(usize, usize, RhaiToken)> {
    let bytes = source.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < bytes.len() {
        let c = bytes[i];
        let start = i;
        if c == b'/' && bytes.get(i + 1) == Some(&b'/') {
            while i < bytes.len() && !is_break(bytes[i]) {
                i += 1;
            }
            out.push((start, i, RhaiToken::Comment));
        } else if c == b'/' && bytes.get(i + 1) == Some(&b'*') {
            let mut depth = 0;
            while i < bytes.len() {
                if bytes[i] == b'/' && bytes.get(i + 1) == Some(&b'*') {
                    depth += 1;
                    i += 2;
                } else if bytes[i] == b'*' && bytes.get(i + 1) == Some(&b'/') {
                    depth -= 1;
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    i += 1;
                }
            }
            out.push((start, i.min(bytes.len()), RhaiToken::Comment));
        } else if c == b'"' || c == b'`' || c == b'\'' {
            i += 1;
            while i < bytes.len() && bytes[i] != c && (c == b'`' || !is_break(bytes[i])) {
                if bytes[i] == b'\\' {
                    i += 1;
                }
                i += 1;
            }
            i = (i + 1).min(bytes.len());
            out.push((start, i, RhaiToken::Text));
        } else if c.is_ascii_digit() {
            while i < bytes.len()
                && (bytes[i].is_ascii_alphanumeric()
                    || bytes[i] == b'_'
                    || (bytes[i] == b'.' && bytes.get(i + 1).is_some_and(u8::is_ascii_digit)))
            {
                i += 1;
            }
            out.push((start, i, RhaiToken::Number));
        } else if c.is_ascii_alphabetic() || c == b'_' {
            while i < bytes.len() && (bytes[i].is_ascii_alphanumeric() || bytes[i] == b'_') {
                i += 1;
            }
            let word = &source[start..i];
            let kind = if RHAI_KEYWORDS.contains(&word) {
                RhaiToken::Keyword
            } else if source[i..].trim_start().starts_with('(') {
                RhaiToken::Call
            } else {
                RhaiToken::Word
            };
            out.push((start, i, kind));
        } else if b"+-*/%<>=!&|^?".contains(&c) {
            while i < bytes.len()
                && b"+-*/%<>=!&|^?".contains(&bytes[i])
                && !(bytes[i] == b'/' && matches!(bytes.get(i + 1), Some(b'/' | b'*')))
            {
                i += 1;
            }
            out.push((start, i, RhaiToken::Operator));
        } else {
            i += source[i..].chars().next().map(char::len_utf8).unwrap_or(1);
        }
    }
    out
}
