//! The language server as a subprocess, spoken to over stdio in JSON-RPC as an editor would.

use serde_json::{json, Value};
use std::io::{BufRead, BufReader, Read, Write};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{channel, Receiver};
use std::time::Duration;

struct Client {
    child: Child,
    stdin: ChildStdin,
    messages: Receiver<Value>,
    next_id: i64,
    /// The server's semantic token legend.
    token_types: Vec<String>,
}

impl Client {
    fn start() -> Client {
        let mut child = Command::new(env!("CARGO_BIN_EXE_labflow"))
            .arg("lsp")
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("labflow lsp starts");
        let stdin = child.stdin.take().expect("stdin");
        let stdout = child.stdout.take().expect("stdout");
        let (sender, messages) = channel();
        std::thread::spawn(move || {
            let mut reader = BufReader::new(stdout);
            loop {
                let mut length = 0usize;
                loop {
                    let mut header = String::new();
                    if reader.read_line(&mut header).unwrap_or(0) == 0 {
                        return;
                    }
                    let header = header.trim();
                    if header.is_empty() {
                        break;
                    }
                    if let Some(n) = header.strip_prefix("Content-Length: ") {
                        length = n.parse().unwrap_or(0);
                    }
                }
                let mut body = vec![0u8; length];
                if reader.read_exact(&mut body).is_err() {
                    return;
                }
                if let Ok(value) = serde_json::from_slice(&body) {
                    if sender.send(value).is_err() {
                        return;
                    }
                }
            }
        });
        let mut client = Client { child, stdin, messages, next_id: 1, token_types: Vec::new() };
        let result = client.request("initialize", json!({ "processId": null, "rootUri": null, "capabilities": {} }));
        assert!(result["capabilities"]["hoverProvider"].as_bool().unwrap_or(false));
        let legend = &result["capabilities"]["semanticTokensProvider"]["legend"]["tokenTypes"];
        client.token_types = legend.as_array().into_iter().flatten().filter_map(|t| t.as_str().map(String::from)).collect();
        client.notify("initialized", json!({}));
        client
    }

    fn send(&mut self, message: Value) {
        let body = message.to_string();
        write!(self.stdin, "Content-Length: {}\r\n\r\n{body}", body.len()).expect("writes");
        self.stdin.flush().expect("flushes");
    }

    fn notify(&mut self, method: &str, params: Value) {
        self.send(json!({ "jsonrpc": "2.0", "method": method, "params": params }));
    }

    fn request(&mut self, method: &str, params: Value) -> Value {
        let id = self.next_id;
        self.next_id += 1;
        self.send(json!({ "jsonrpc": "2.0", "id": id, "method": method, "params": params }));
        loop {
            let message = self.messages.recv_timeout(Duration::from_secs(20)).expect("a response within 20 s");
            if message["id"] == json!(id) {
                assert!(message.get("error").is_none(), "{method}: {message}");
                return message["result"].clone();
            }
        }
    }

    /// The next diagnostics published for `uri`.
    /// The document's semantic tokens, decoded: (line, UTF-16 column, length, token type).
    fn semantic_tokens(&mut self, doc: &Value) -> Vec<(u64, u64, u64, String)> {
        let tokens = self.request("textDocument/semanticTokens/full", json!({ "textDocument": doc }));
        let data: Vec<u64> = tokens["data"].as_array().into_iter().flatten().filter_map(Value::as_u64).collect();
        let (mut line, mut column) = (0, 0);
        let mut out = Vec::new();
        for t in data.chunks_exact(5) {
            line += t[0];
            column = if t[0] == 0 { column + t[1] } else { t[1] };
            out.push((line, column, t[2], self.token_types.get(t[3] as usize).cloned().unwrap_or_default()));
        }
        out
    }

    fn diagnostics(&mut self, uri: &str) -> Vec<Value> {
        loop {
            let message = self.messages.recv_timeout(Duration::from_secs(20)).expect("diagnostics within 20 s");
            if message["method"] == "textDocument/publishDiagnostics" && message["params"]["uri"] == uri {
                return message["params"]["diagnostics"].as_array().cloned().unwrap_or_default();
            }
        }
    }

    fn stop(mut self) {
        self.request("shutdown", Value::Null);
        self.notify("exit", Value::Null);
        let _ = self.child.wait();
    }
}

fn uri_of(path: &str) -> String {
    format!("file://{}", std::env::current_dir().expect("cwd").join(path).display())
}

/// The position of the first occurrence of `needle` in `text`, plus `plus` characters.
fn position_of(text: &str, needle: &str, plus: usize) -> Value {
    let offset = text.find(needle).expect("present") + plus;
    let line = text[..offset].matches('\n').count();
    let column = offset - text[..offset].rfind('\n').map(|i| i + 1).unwrap_or(0);
    json!({ "line": line, "character": column })
}

#[test]
fn diagnostics_arrive_on_open_and_on_change() {
    let mut client = Client::start();
    let text = std::fs::read_to_string("protocols/cmc.lab").expect("readable");
    let uri = uri_of("protocols/cmc.lab");
    client.notify("textDocument/didOpen", json!({ "textDocument": { "uri": uri, "languageId": "lab", "version": 1, "text": text } }));
    // The example's one diagnostic: the reader's placement is predicted to miss its 1 mm (W0308).
    let codes = |diagnostics: &[Value]| diagnostics.iter().map(|d| d["code"].as_str().unwrap_or_default().to_string()).collect::<Vec<_>>();
    let clean = client.diagnostics(&uri);
    assert_eq!(codes(&clean), ["W0308"], "{clean:?}");
    assert_eq!(clean[0]["severity"], 2);
    // Break it: a place before anything was picked.
    let broken = text.replacen("pick plate: microplate_96 from rack with r2 on failure retry 1", "place plate at rack with r2", 1);
    client
        .notify("textDocument/didChange", json!({ "textDocument": { "uri": uri, "version": 2 }, "contentChanges": [{ "text": broken }] }));
    let diagnostics = client.diagnostics(&uri);
    let line = broken[..broken.find("place plate at rack with r2").expect("present")].matches('\n').count();
    let e0401 = diagnostics.iter().find(|d| d["code"] == "E0401").expect("E0401 reported");
    assert_eq!(e0401["range"]["start"]["line"], line);
    assert_eq!(e0401["severity"], 1);
    assert_eq!(e0401["source"], "labflow");
    // An incremental edit: fix it back.
    let range =
        json!({ "start": { "line": line, "character": 4 }, "end": { "line": line, "character": 4 + "place plate at rack with r2".len() } });
    client.notify("textDocument/didChange", json!({ "textDocument": { "uri": uri, "version": 3 }, "contentChanges": [{ "range": range, "text": "pick plate: microplate_96 from rack with r2" }] }));
    assert_eq!(codes(&client.diagnostics(&uri)), ["W0308"]);
    client.stop();
}

#[test]
fn hover_definition_references_completion_symbols_formatting() {
    let mut client = Client::start();
    let text = std::fs::read_to_string("protocols/cmc.lab").expect("readable");
    let uri = uri_of("protocols/cmc.lab");
    client.notify("textDocument/didOpen", json!({ "textDocument": { "uri": uri, "languageId": "lab", "version": 1, "text": text } }));
    client.diagnostics(&uri);
    let doc = json!({ "uri": uri });

    // Hover on `s.handover`: a pose in the station's instrument frame.
    let hover = client.request("textDocument/hover", json!({ "textDocument": doc, "position": position_of(&text, "s.handover", 3) }));
    let value = hover["contents"]["value"].as_str().expect("markdown");
    assert!(value.contains("pose in") && value.contains(".inst"), "{value}");
    // Hover on a station name: its kind and doc.
    let hover =
        client.request("textDocument/hover", json!({ "textDocument": doc, "position": position_of(&text, "[pipetting, sealer", 2) }));
    let value = hover["contents"]["value"].as_str().expect("markdown");
    assert!(value.contains("station pipetting: pipetting_station"), "{value}");
    // Hover on a quantity: its dimension and unit.
    let hover = client.request("textDocument/hover", json!({ "textDocument": doc, "position": position_of(&text, "250 mm/s", 1) }));
    assert!(hover["contents"]["value"].as_str().is_some_and(|v| v.contains("speed (mm/s)")), "{hover}");

    // Definition of `rack` in a statement: the storage declaration.
    let def = client.request("textDocument/definition", json!({ "textDocument": doc, "position": position_of(&text, "from rack", 6) }));
    let decl_line = text[..text.find("storage rack").expect("declared")].matches('\n').count();
    assert_eq!(def["uri"], uri);
    assert_eq!(def["range"]["start"]["line"], decl_line);
    // Definition of an imported model: into the standard library.
    let def =
        client.request("textDocument/definition", json!({ "textDocument": doc, "position": position_of(&text, "r1: gofa_crb15000", 5) }));
    assert!(def["uri"].as_str().is_some_and(|u| u.ends_with("arms.lab")), "{def}");

    // References of `r2`: its declaration and every use.
    let refs = client.request(
        "textDocument/references",
        json!({ "textDocument": doc, "position": position_of(&text, "arm r2", 5), "context": { "includeDeclaration": true } }),
    );
    let uses = text.matches("with r2").count() + text.matches("[r1, r2]").count();
    assert_eq!(refs.as_array().map(Vec::len), Some(uses + 1), "{refs}");

    // Completion: stations after `goto`, units after a number, fields in a declaration.
    let goto_line = text[..text.find("      goto s").expect("present")].matches('\n').count();
    let names = |result: &Value| -> Vec<String> {
        result.as_array().into_iter().flatten().filter_map(|i| i["label"].as_str().map(String::from)).collect()
    };
    let mut edited = text.clone();
    edited = edited.replacen("      goto s on failure retry 2", "      goto ", 1);
    client
        .notify("textDocument/didChange", json!({ "textDocument": { "uri": uri, "version": 2 }, "contentChanges": [{ "text": edited }] }));
    client.diagnostics(&uri);
    let stations = names(
        &client.request("textDocument/completion", json!({ "textDocument": doc, "position": { "line": goto_line, "character": 11 } })),
    );
    assert_eq!(stations, ["pipetting", "reader", "sealer"]);
    let units =
        names(&client.request("textDocument/completion", json!({ "textDocument": doc, "position": position_of(&edited, "250 mm/s", 5) })));
    assert!(units.contains(&"mm".to_string()) && units.contains(&"mm/s".to_string()) && !units.contains(&"deg".to_string()), "{units:?}");
    let members = {
        let with_dot = edited.replacen("      s.receive", "      s.", 1);
        client.notify(
            "textDocument/didChange",
            json!({ "textDocument": { "uri": uri, "version": 3 }, "contentChanges": [{ "text": with_dot.clone() }] }),
        );
        client.diagnostics(&uri);
        names(
            &client.request("textDocument/completion", json!({ "textDocument": doc, "position": position_of(&with_dot, "      s.\n", 8) })),
        )
    };
    assert!(members.contains(&"handover".to_string()) && members.contains(&"receive".to_string()), "{members:?}");

    // The outline: the lab with its declarations, the protocol.
    client.notify(
        "textDocument/didChange",
        json!({ "textDocument": { "uri": uri, "version": 4 }, "contentChanges": [{ "text": text.clone() }] }),
    );
    client.diagnostics(&uri);
    let symbols = client.request("textDocument/documentSymbol", json!({ "textDocument": doc }));
    let top: Vec<&str> = symbols.as_array().into_iter().flatten().filter_map(|s| s["name"].as_str()).collect();
    assert_eq!(top, ["simo_lab", "cmc"]);
    let lab_children = symbols[0]["children"].as_array().map(Vec::len).unwrap_or(0);
    assert_eq!(lab_children, 8);

    // Formatting: the example is formatted; a messy version gets one edit back to it.
    let formatted =
        client.request("textDocument/formatting", json!({ "textDocument": doc, "options": { "tabSize": 2, "insertSpaces": true } }));
    assert_eq!(formatted, json!([]));
    let messy = text.replacen("  repeat cycles {", "  repeat   cycles{", 1);
    client.notify("textDocument/didChange", json!({ "textDocument": { "uri": uri, "version": 5 }, "contentChanges": [{ "text": messy }] }));
    client.diagnostics(&uri);
    let edits =
        client.request("textDocument/formatting", json!({ "textDocument": doc, "options": { "tabSize": 2, "insertSpaces": true } }));
    assert_eq!(edits[0]["newText"].as_str(), Some(text.as_str()));

    // Semantic tokens: something for every line that has a keyword.
    let tokens = client.request("textDocument/semanticTokens/full", json!({ "textDocument": doc }));
    assert!(tokens["data"].as_array().is_some_and(|d| d.len() > 500 && d.len() % 5 == 0));
    client.stop();
}

#[test]
fn completion_and_the_outline_keep_working_through_incremental_edits_that_break_the_parse() {
    // An editor sends each keystroke as a ranged change. Deleting back to `goto ` one character
    // at a time passes through texts that do not parse (`goto s on failure retry `).
    let mut client = Client::start();
    let text = std::fs::read_to_string("protocols/cmc.lab").expect("readable");
    let uri = uri_of("protocols/cmc.lab");
    client.notify("textDocument/didOpen", json!({ "textDocument": { "uri": uri, "languageId": "lab", "version": 1, "text": text } }));
    client.diagnostics(&uri);
    let doc = json!({ "uri": uri });
    let line = text[..text.find("      goto s on failure retry 2").expect("present")].matches('\n').count();
    let tail = "s on failure retry 2".len();
    let mut saw_errors = false;
    for (version, end) in (11..11 + tail).rev().enumerate() {
        let range = json!({ "start": { "line": line, "character": end }, "end": { "line": line, "character": end + 1 } });
        client.notify(
            "textDocument/didChange",
            json!({ "textDocument": { "uri": uri, "version": version + 2 }, "contentChanges": [{ "range": range, "text": "" }] }),
        );
        saw_errors |= !client.diagnostics(&uri).is_empty();
    }
    assert!(saw_errors, "some of the texts on the way do not parse");
    let completion =
        client.request("textDocument/completion", json!({ "textDocument": doc, "position": { "line": line, "character": 11 } }));
    let stations: Vec<&str> = completion.as_array().into_iter().flatten().filter_map(|i| i["label"].as_str()).collect();
    assert_eq!(stations, ["pipetting", "reader", "sealer"]);
    let symbols = client.request("textDocument/documentSymbol", json!({ "textDocument": doc }));
    let top: Vec<&str> = symbols.as_array().into_iter().flatten().filter_map(|s| s["name"].as_str()).collect();
    assert_eq!(top, ["simo_lab", "cmc"]);
    client.stop();
}

#[test]
fn script_functions_show_their_signature_and_script_errors_their_place() {
    let mut client = Client::start();
    let text = std::fs::read_to_string("protocols/qr_sort.lab").expect("readable");
    let uri = uri_of("protocols/qr_sort.lab");
    client.notify("textDocument/didOpen", json!({ "textDocument": { "uri": uri, "languageId": "lab", "version": 1, "text": text } }));
    assert!(client.diagnostics(&uri).is_empty(), "the example is clean");
    let doc = json!({ "uri": uri });
    // Hover on the call: its type, and the signature with the function's documentation.
    let hover =
        client.request("textDocument/hover", json!({ "textDocument": doc, "position": position_of(&text, "bin_for(item.label)", 2) }));
    let value = hover["contents"]["value"].as_str().expect("markdown");
    assert!(value.contains("script fn bin_for(label: text) -> text"), "{value}");
    assert!(value.contains("reject bin"), "{value}");
    // Go to definition from the call lands on the declaration.
    let definition =
        client.request("textDocument/definition", json!({ "textDocument": doc, "position": position_of(&text, "bin_for(item.label)", 2) }));
    assert_eq!(definition["range"]["start"], position_of(&text, "bin_for(label", 0));
    // Semantic tokens inside the body are Rhai's: its keywords, strings, the parameter, calls.
    let tokens = client.semantic_tokens(&doc);
    let token_at = |needle: &str, plus: usize| {
        let p = position_of(&text, needle, plus);
        let (line, column) = (p["line"].as_u64().expect("line"), p["character"].as_u64().expect("column"));
        tokens.iter().find(|t| t.0 == line && t.1 == column).map(|t| (t.2, t.3.clone()))
    };
    assert_eq!(token_at("let known", 0), Some((3, "keyword".to_string())));
    assert_eq!(token_at("\"A\", \"B\"", 0), Some((3, "string".to_string())));
    assert_eq!(token_at("label;", 0), Some((5, "parameter".to_string())));
    assert_eq!(token_at("make_upper", 0), Some((10, "function".to_string())));
    assert_eq!(token_at("\"reject\" }", 0), Some((8, "string".to_string())));
    // Outside the body the Lab tokens go on: the signature's types and the protocol's keywords.
    assert_eq!(token_at("script fn bin_for", 0), Some((6, "keyword".to_string())));
    assert_eq!(token_at("repeat until", 0), Some((6, "keyword".to_string())));
    // A Rhai mistake in the body is a diagnostic where it is.
    let broken = text.replacen("l.make_upper();", "l.make_uper();", 1);
    client
        .notify("textDocument/didChange", json!({ "textDocument": { "uri": uri, "version": 2 }, "contentChanges": [{ "text": broken }] }));
    let diagnostics = client.diagnostics(&uri);
    let e0802 = diagnostics.iter().find(|d| d["code"] == "E0802").expect("E0802 reported");
    assert_eq!(e0802["range"]["start"], position_of(&broken, "make_uper", 0));
    client.stop();
}

#[test]
fn abort_and_ranges_are_highlighted_and_diagnosed() {
    let mut client = Client::start();
    let text = "protocol p(n: count = 2) {\n  for i in 0..n {\n    log i\n  }\n  for j in 3..3 {\n  }\n  for (k, x) in enumerate([1]) {\n    abort \"stop\"\n  }\n}\n";
    let uri = uri_of("ranges.lab");
    client.notify("textDocument/didOpen", json!({ "textDocument": { "uri": uri, "languageId": "lab", "version": 1, "text": text } }));
    let diagnostics = client.diagnostics(&uri);
    let codes: Vec<&str> = diagnostics.iter().filter_map(|d| d["code"].as_str()).collect();
    assert_eq!(codes, ["W0707"], "{diagnostics:?}");
    let tokens = client.semantic_tokens(&json!({ "uri": uri }));
    let token_at = |needle: &str| {
        let p = position_of(text, needle, 0);
        let (line, column) = (p["line"].as_u64().expect("line"), p["character"].as_u64().expect("column"));
        tokens.iter().find(|t| t.0 == line && t.1 == column).map(|t| (t.2, t.3.clone()))
    };
    assert_eq!(token_at("abort"), Some((5, "keyword".to_string())));
    assert_eq!(token_at("for i"), Some((3, "keyword".to_string())));
    client.stop();
}

/// The range of `needle`'s first occurrence in `text` from `plus` characters in, `len` long.
fn range_of(text: &str, needle: &str, plus: usize, len: usize) -> Value {
    json!({ "start": position_of(text, needle, plus), "end": position_of(text, needle, plus + len) })
}

#[test]
fn definition_lands_on_the_exact_name_it_names_in_protocols_the_lab_and_the_standard_library() {
    let mut client = Client::start();
    let text = std::fs::read_to_string("protocols/cmc.lab").expect("readable");
    let uri = uri_of("protocols/cmc.lab");
    client.notify("textDocument/didOpen", json!({ "textDocument": { "uri": uri, "languageId": "lab", "version": 1, "text": text } }));
    // Clean but for the reader's predicted placement (W0308).
    let codes: Vec<Value> = client.diagnostics(&uri).iter().map(|d| d["code"].clone()).collect();
    assert_eq!(codes, [json!("W0308")]);
    let doc = json!({ "uri": uri });
    let mut definition = |needle: &str, plus: usize| {
        client.request("textDocument/definition", json!({ "textDocument": doc, "position": position_of(&text, needle, plus) }))
    };
    // In this file: (where the cursor is, the declaration's name it must land on).
    let here = [
        // A protocol's names: the loop variable, the parameter, a storage, the item picked.
        (("goto s on", 5), ("for s in", 4, 1)),
        (("localize s using", 9), ("for s in", 4, 1)),
        (("s.handover with r2", 0), ("for s in", 4, 1)),
        (("repeat cycles", 9), ("cmc(cycles", 4, 6)),
        (("from rack", 7), ("storage rack", 8, 4)),
        (("place plate at s", 7), ("pick plate:", 5, 5)),
        // Names outside expressions: a statement's arm, an action's station.
        (("with r1 on failure", 6), ("arm r1:", 4, 2)),
        (("s.receive", 0), ("for s in", 4, 1)),
        // The lab block: a base's arms, an arm's camera.
        (("arms: [r1, r2]", 11), ("arm r2:", 4, 2)),
        (("camera: wrist", 9), ("camera wrist", 7, 5)),
    ];
    for ((needle, plus), (decl, at, len)) in here {
        let def = definition(needle, plus);
        assert_eq!(def["uri"], uri, "`{needle}`: {def}");
        assert_eq!(def["range"], range_of(&text, decl, at, len), "`{needle}` lands on `{decl}`");
    }
    // Across an import, into the standard library the server wrote out: an import's name, a
    // declaration's model, a count's labware, an item's labware, a station's instrument model.
    let std = [
        (("std::arms::gofa_crb15000", 11), "arms.lab", "arm_model gofa_crb15000", 10, 13),
        (("r1: gofa_crb15000", 5), "arms.lab", "arm_model gofa_crb15000", 10, 13),
        (("5 of microplate_96", 6), "labware.lab", "labware microplate_96", 8, 13),
        (("plate: microplate_96", 8), "labware.lab", "labware microplate_96", 8, 13),
        (("pipetting: pipetting_station", 12), "instruments.lab", "instrument pipetting_station", 11, 17),
    ];
    for ((needle, plus), file, decl, at, len) in std {
        let def = definition(needle, plus);
        let target = def["uri"].as_str().unwrap_or_default();
        assert!(target.ends_with(&format!("/{file}")), "`{needle}` goes to {file}: {def}");
        let written = std::fs::read_to_string(target.trim_start_matches("file://")).expect("the server wrote the stdlib out");
        let shipped = std::fs::read_to_string(format!("stdlib/{file}")).expect("readable");
        assert_eq!(written, shipped);
        assert_eq!(def["range"], range_of(&shipped, decl, at, len), "`{needle}` lands on `{decl}`");
    }
    // A keyword is no name: nothing to go to.
    assert_eq!(definition("repeat cycles", 2), Value::Null);
    client.stop();
}
