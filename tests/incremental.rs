//! Reparsing one statement after an edit gives the same tree, spans included, as parsing the
//! whole new text.

use labflow_grammar::ast::{Item, Module, Stmt};
use labflow_grammar::incremental::reparse;
use labflow_grammar::{parse, FileId};

fn simple_statements(module: &Module) -> Vec<(u32, u32)> {
    fn visit(stmts: &[Stmt], out: &mut Vec<(u32, u32)>) {
        for s in stmts {
            if let Some(r) = &s.recover {
                visit(&r.stmts, out);
            }
            // Through the tree's own list of a statement's bodies, so a new kind is found too.
            let bodies = s.kind.bodies();
            if bodies.is_empty() {
                if s.recover.is_none() {
                    out.push((s.span.start, s.span.end));
                }
            } else {
                bodies.into_iter().for_each(|b| visit(&b.stmts, out));
            }
        }
    }
    let mut out = Vec::new();
    for item in &module.items {
        if let Item::Protocol(p) = item {
            visit(&p.body.stmts, &mut out);
        }
    }
    out
}

#[test]
fn reparsed_statements_match_a_full_parse() {
    let mut sources: Vec<String> = ["protocols/cmc.lab", "protocols/qr_sort.lab", "protocols/scanner_pick.lab"]
        .iter()
        .map(|p| std::fs::read_to_string(p).expect("readable"))
        .collect();
    sources.push(labflow_check::generate::long_protocol(300));
    let edits = ["1", "0", " mm", ".5", " + 1 s", "x", "\"", ",", " ", "\n", "", "(", " with r1", "s.run", "wait"];
    let mut state = 0x1234_5678_u64;
    let mut next = move |n: usize| {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state % n.max(1) as u64) as usize
    };
    let (mut reparsed, mut declined) = (0, 0);
    for round in 0..3000 {
        let text = &sources[round % sources.len()];
        let module = parse(FileId(0), text).expect("parses");
        let statements = simple_statements(&module);
        let (s, e) = statements[next(statements.len())];
        let start = s as usize + next((e - s) as usize + 1);
        let removed = next(4).min(e as usize - start);
        let insert = edits[next(edits.len())];
        if !text.is_char_boundary(start) || !text.is_char_boundary(start + removed) {
            continue;
        }
        let mut new_text = text.clone();
        new_text.replace_range(start..start + removed, insert);
        let mut incremental = module.clone();
        if reparse(&mut incremental, text, &new_text, start, start + removed) {
            reparsed += 1;
            let full =
                parse(FileId(0), &new_text).unwrap_or_else(|d| panic!("round {round}: reparsed but a full parse fails: {}", d.message));
            assert!(incremental == full, "round {round}: the trees differ for the edit {insert:?} at {start}");
        } else {
            // Declined edits leave the tree as it was, for the caller to keep.
            assert!(incremental == module, "round {round}: a declined edit changed the tree");
            declined += 1;
        }
    }
    assert!(reparsed > 1000, "only {reparsed} edits were reparsed ({declined} declined)");
}
