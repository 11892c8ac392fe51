//! Bad input never panics and never hangs: thousands of mutated protocols through parse and
//! check. The mutations are seeded, so a failure names an input that can be replayed.

use labflow_check::grammar::ast::{Body, Rhs, StmtKind};
use labflow_check::loader::FileSystem;
use labflow_check::plan::Plan;
use std::path::Path;

struct NoFiles;

impl FileSystem for NoFiles {
    fn read(&self, path: &Path) -> std::io::Result<String> {
        Err(std::io::Error::new(std::io::ErrorKind::NotFound, format!("{} is not here", path.display())))
    }
}

/// xorshift64*: small, seeded, good enough to pick mutations.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            0
        } else {
            (self.next() % n as u64) as usize
        }
    }
}

/// Fragments that tend to reach deep into the checker when spliced in.
const TOKENS: &[&str] = &[
    "{",
    "}",
    "(",
    ")",
    "[",
    "]",
    ",",
    ":",
    ".",
    "+",
    "-",
    "*",
    "/",
    "==",
    "<",
    " in ",
    " world",
    " mm",
    " deg",
    " s",
    " min",
    " N",
    " mm/s",
    " of ",
    " with ",
    " from ",
    " at ",
    "repeat ",
    "until ",
    "for x in ",
    "if ",
    "else ",
    "let x = ",
    "goto ",
    "localize ",
    " using cv + touch",
    "pick p: microplate_96 ",
    "place p ",
    "grip ",
    "release ",
    "move r1 to ",
    "wait ",
    "wait for ",
    "scan qr on ",
    "measure ",
    " over 30 frames",
    " reject iqr(1.5)",
    " on failure retry 2",
    " recover { }",
    "log ",
    "assert ",
    "pose(",
    "offset(",
    "aruco(",
    "x: ",
    "yaw: ",
    "\"",
    "//",
    "/*",
    "*/",
    "0",
    "1.5",
    "99999999999999999999999999999999999999999",
    "-",
    "not ",
    " and ",
    " or ",
    "true",
    "false",
    "station s { }",
    "arm r { }",
    "lab l { }",
    "protocol q() { }",
    "use std::",
    "use \"",
    "s.handover",
    ".run",
    "r1",
    "r2",
    "rack",
    "pipetting",
    "sealer",
    "table.empty",
    "item.pose",
    "drop[item.label]",
    "\n",
    "\u{e9}",
    "\u{1F916}",
];

/// Replaces one word with another word of the same text: the syntax usually survives, the
/// meaning does not, which is what exercises the checker.
fn swap_words(rng: &mut Rng, text: &[char]) -> Vec<char> {
    let joined: String = text.iter().collect();
    let words: Vec<(usize, usize)> = word_spans(&joined);
    if words.len() < 2 {
        return text.to_vec();
    }
    let (start, end) = words[rng.below(words.len())];
    let (from, to) = words[rng.below(words.len())];
    let replacement = joined[from..to].to_string();
    format!("{}{}{}", &joined[..start], replacement, &joined[end..]).chars().collect()
}

fn word_spans(text: &str) -> Vec<(usize, usize)> {
    let mut spans = Vec::new();
    let mut start = None;
    for (i, c) in text.char_indices() {
        let word = c.is_ascii_alphanumeric() || c == '_' || c == '.';
        match (word, start) {
            (true, None) => start = Some(i),
            (false, Some(s)) => {
                spans.push((s, i));
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        spans.push((s, text.len()));
    }
    spans
}

fn mutate(rng: &mut Rng, input: &str) -> String {
    let mut text: Vec<char> = input.chars().collect();
    for _ in 0..=rng.below(2) {
        let mut at = rng.below(text.len() + 1);
        // Most edits land between tokens, as a person's would.
        while rng.below(4) != 0 && at < text.len() && !text[at].is_whitespace() {
            at += 1;
        }
        match rng.below(10) {
            7..=9 => text = swap_words(rng, &text),
            0 => {
                let len = rng.below(40).min(text.len().saturating_sub(at));
                text.drain(at..at + len);
            }
            1 | 2 => {
                let token = TOKENS[rng.below(TOKENS.len())];
                for (i, c) in token.chars().enumerate() {
                    text.insert(at + i, c);
                }
            }
            3 => {
                if at < text.len() {
                    text[at] = char::from(rng.below(95) as u8 + 32);
                }
            }
            4 => {
                // Duplicate a span, as a copy-paste slip would.
                let len = rng.below(80).min(text.len().saturating_sub(at));
                let copy: Vec<char> = text[at..at + len].to_vec();
                let to = rng.below(text.len() + 1);
                for (i, c) in copy.into_iter().enumerate() {
                    text.insert(to + i, c);
                }
            }
            5 => text.truncate(at),
            _ => {
                // Swap two lines.
                let joined: String = text.iter().collect();
                let mut lines: Vec<&str> = joined.lines().collect();
                if lines.len() > 1 {
                    let (a, b) = (rng.below(lines.len()), rng.below(lines.len()));
                    lines.swap(a, b);
                }
                text = lines.join("\n").chars().collect();
            }
        }
    }
    text.into_iter().collect()
}

/// The steps a body lowers to, counted from the tree: one per statement, one more before a loop
/// over a `scan` or a `measure` (the list is taken in a step of its own), and those of every
/// nested body and `recover` block.
fn statements(body: &Body) -> usize {
    body.stmts
        .iter()
        .map(|stmt| {
            let hidden = usize::from(matches!(&stmt.kind, StmtKind::For { iter: Rhs::Scan(_) | Rhs::Measure(_), .. }));
            // Through the tree's own list of a statement's bodies, so a new kind is counted too.
            let nested: usize = stmt.kind.bodies().into_iter().map(statements).sum();
            1 + hidden + nested + stmt.recover.as_ref().map_or(0, statements)
        })
        .sum()
}

/// What a plan of a clean program must be: JSON that reads back as the same plan, one step for
/// every statement lowered (see [`statements`]), each with its own id.
fn check_plan(plan: &Plan, body: &Body) -> Result<(), String> {
    let text = serde_json::to_string(plan).map_err(|e| format!("does not serialize: {e}"))?;
    let back = Plan::from_json(&text).map_err(|e| format!("does not read back: {e}"))?;
    if back != *plan {
        return Err("changed through JSON".to_string());
    }
    let steps = plan.walk();
    if steps.len() != statements(body) {
        return Err(format!("{} steps for {} statements", steps.len(), statements(body)));
    }
    let mut ids: Vec<u32> = steps.iter().map(|s| s.id).collect();
    ids.sort_unstable();
    ids.dedup();
    if ids.len() != steps.len() {
        return Err("two steps share an id".to_string());
    }
    Ok(())
}

fn corpus() -> Vec<String> {
    let mut inputs = Vec::new();
    for dir in ["protocols", "tests/fixtures", "stdlib"] {
        for entry in std::fs::read_dir(dir).expect("corpus directory") {
            let path = entry.expect("entry").path();
            if path.extension().is_some_and(|e| e == "lab") {
                let text = std::fs::read_to_string(&path).expect("readable");
                // The nesting and fuel fixtures are slow on purpose; they are tested elsewhere.
                if !path.ends_with("E0003.lab") {
                    inputs.push(text);
                }
            }
        }
    }
    inputs
}

#[test]
fn mutated_protocols_never_panic() {
    let corpus = corpus();
    let mut rng = Rng(0x1ab_f10e);
    let rounds = 3000;
    let mut reached_checker = 0;
    let mut planned = 0;
    for round in 0..rounds {
        let base = &corpus[round % corpus.len()];
        let input = mutate(&mut rng, base);
        let outcome = std::panic::catch_unwind(|| {
            let checked = labflow_check::check("fuzz.lab", &input, None, &NoFiles);
            let parsed = checked.diagnostics.iter().all(|d| d.code != "E0001" && d.code != "E0002");
            // Rendering must cope with every span the checker produced.
            let mut out = Vec::new();
            labflow::render::human(
                &checked.diagnostics,
                &checked.sources,
                labflow::render::Style { color: false, unicode: true },
                &mut out,
            )
            .expect("renders");
            let _ = labflow::render::json(&checked.diagnostics, &checked.sources);
            // A clean program plans, unless a parameter's value only shows its mistake when
            // the protocol is checked with it (the plan's own check), and its plan must hold up.
            let mut plans = 0;
            if checked.errors() == 0 {
                for protocol in checked.protocols() {
                    match checked.plan(Some(&protocol.name.name), &[]) {
                        Ok(plan) => {
                            if let Err(problem) = check_plan(&plan, &protocol.body) {
                                return Err(format!("the plan of `{}` {problem}", protocol.name.name));
                            }
                            plans += 1;
                        }
                        Err(labflow_check::plan::PlanError::Rejected(_) | labflow_check::plan::PlanError::BadParam { .. }) => {}
                        Err(other) => return Err(format!("a clean program did not plan `{}`: {other}", protocol.name.name)),
                    }
                }
            }
            Ok((parsed, plans))
        });
        match outcome {
            Ok(Ok((parsed, plans))) => {
                reached_checker += usize::from(parsed);
                planned += plans;
            }
            Ok(Err(problem)) => panic!("round {round}: {problem}, on this input:\n{input}"),
            Err(_) => panic!("round {round} panicked on this input:\n{input}"),
        }
    }
    // The mutations are only useful if many of them get past the parser into the checker.
    assert!(reached_checker * 5 > rounds, "only {reached_checker} of {rounds} inputs parsed");
    // And the plans are only tested if some mutations stay clean: most of the corpus is
    // fixtures, wrong on purpose, so clean programs come from the few protocols and stdlib
    // files a mutation leaves correct (70 with this seed); far fewer means the test lost them.
    assert!(planned >= 30, "only {planned} plans of {rounds} inputs");
    eprintln!("{reached_checker} of {rounds} mutated inputs parsed and were checked; {planned} plans held up");
}

#[test]
fn deep_nesting_is_refused_not_overflowed() {
    for opener in ["(", "[", "{", "repeat 1 {"] {
        let input = format!("protocol p() {{ let x = {} }}", opener.repeat(100_000));
        let checked = labflow_check::check("deep.lab", &input, None, &NoFiles);
        assert_eq!(checked.diagnostics.len(), 1, "{opener}");
        assert_eq!(checked.diagnostics[0].code, "E0002");
    }
}

#[test]
fn long_operator_chains_are_refused_before_they_nest_too_deep() {
    for chain in [
        "-".repeat(100_000) + "1",
        "not ".repeat(100_000) + "true",
        "1".to_string() + " + 1".repeat(100_000).as_str(),
        "x".to_string() + ".y".repeat(100_000).as_str(),
    ] {
        let input = format!("protocol p() {{ let x = {chain} }}");
        let checked = labflow_check::check("chain.lab", &input, None, &NoFiles);
        assert_eq!(checked.diagnostics.len(), 1, "{}", &chain[..20]);
        assert_eq!(checked.diagnostics[0].code, "E0002");
    }
    // A long but reasonable sum is fine.
    let input = format!("protocol p() {{ wait 1 s{} }}", " + 1 s".repeat(150));
    let checked = labflow_check::check("sum.lab", &input, None, &NoFiles);
    assert!(checked.diagnostics.is_empty(), "{:?}", checked.diagnostics);
}

#[test]
fn inputs_the_fuzzer_found_are_handled() {
    // A syntax error just after a multi-byte character that ends a word: the exponent hint
    // looked one byte past it, inside the character (found by the fuzz target).
    let inputs = [
        "use std::labware::microplate_96\n\nlab cell {\n  storage rack { holds: 5 of microplate_96 }  //~ E0104\u{feff}",
        "protocol p() { wait 5\u{feff} s }",
        "protocol p() { wait 2\u{b5}e3 }",
    ];
    for input in inputs {
        let checked = labflow_check::check("found.lab", input, None, &NoFiles);
        assert!(!checked.diagnostics.is_empty(), "{input:?}");
    }
}

#[test]
fn plans_have_a_step_for_every_statement() {
    // The QR cell with a protocol that has each kind of nesting. Counted by hand: `log` (1);
    // `for item in scan ...` (2: the scan in a step of its own, then the loop) with `pick` and
    // `place` inside (2); `if` (1) with `wait` in its branch and `log` in its `else` (2);
    // `repeat 2` (1) with `wait` (1), and its `recover` block's `log` (1): 11 steps.
    let qr = std::fs::read_to_string("protocols/qr_sort.lab").expect("readable");
    let lab = &qr[..qr.find("/// The bin for a label").expect("the lab ends there")];
    let source = format!(
        "{lab}
protocol nested() {{
  log \"start\"
  for item in scan qr on table with eye {{
    pick item from item.pose with mg
    place item at drop[\"reject\"] with mg
  }}
  if table.empty {{ wait 1 s }} else {{ log \"parts left\" }}
  repeat 2 {{ wait 1 s }} recover {{ log \"stopped\" }}
}}
"
    );
    let checked = labflow_check::check("nested.lab", &source, None, &NoFiles);
    assert_eq!(checked.errors(), 0, "{:?}", checked.diagnostics.iter().map(|d| &d.message).collect::<Vec<_>>());
    let protocol = checked.protocols()[0];
    assert_eq!(statements(&protocol.body), 11);
    let plan = checked.plan(Some("nested"), &[]).expect("plans");
    assert_eq!(check_plan(&plan, &protocol.body), Ok(()));
    // And the reference workflows, as they are.
    for file in ["protocols/cmc.lab", "protocols/qr_sort.lab", "protocols/scanner_pick.lab"] {
        let text = std::fs::read_to_string(file).expect("readable");
        let checked = labflow_check::check(file, &text, None, &NoFiles);
        for protocol in checked.protocols() {
            let plan = checked.plan(Some(&protocol.name.name), &[]).expect("plans");
            assert_eq!(check_plan(&plan, &protocol.body), Ok(()), "{file}");
        }
    }
}

/// The first diagnostic of an input: code, byte range, message.
fn first(input: &str) -> Option<(&'static str, usize, usize, String)> {
    let checked = labflow_check::check("odd.lab", input, None, &NoFiles);
    assert!(checked.diagnostics.len() <= 1, "{input:?}: one problem, said once: {:?}", checked.diagnostics);
    checked.diagnostics.first().map(|d| (d.code, d.primary.span.start as usize, d.primary.span.end as usize, d.message.clone()))
}

#[test]
fn empty_and_binary_input_is_handled() {
    // Nothing, or only blank space, is a program with nothing in it: nothing wrong, no protocol
    // (`plan` then says "the file declares no protocol").
    for blank in ["", " ", "\n\n", "// only a comment\n"] {
        let checked = labflow_check::check("odd.lab", blank, None, &NoFiles);
        assert!(checked.diagnostics.is_empty(), "{blank:?}: {:?}", checked.diagnostics);
        assert!(checked.protocols().is_empty());
        assert_eq!(checked.plan(None, &[]), Err(labflow_check::plan::PlanError::NoProtocol));
    }
    // NUL bytes mean a binary file, not text: one E0001 on the first of them, in words (a NUL
    // printed as it is would be invisible).
    let (code, start, end, message) = first("\0\0\0").expect("refused");
    assert_eq!((code, start, end), ("E0001", 0, 1));
    assert_eq!(message, "the file contains a NUL byte (at offset 0), so it is not text");
    let (code, start, _, _) = first("protocol p() { wait 1 s }\0").expect("refused");
    assert_eq!((code, start), ("E0001", 25));
    // A byte-order mark may open a file: what follows is an ordinary empty protocol, and its
    // plan has no steps.
    let checked = labflow_check::check("odd.lab", "\u{feff}protocol p() { }", None, &NoFiles);
    assert!(checked.diagnostics.is_empty(), "{:?}", checked.diagnostics);
    assert_eq!(checked.plan(None, &[]).expect("plans").steps.len(), 0);
    // A keyword alone stops where the file does: the error is at its end (offset = its length),
    // not on the keyword.
    for keyword in ["protocol", "lab", "use"] {
        let (code, start, end, _) = first(keyword).expect("an error");
        assert_eq!((code, start, end), ("E0001", keyword.len(), keyword.len()), "{keyword}");
    }
    // `use` needs what it imports: a quoted path (or `std::...`), which the message asks for.
    assert!(first("use").expect("an error").3.contains("a text in quotes"));
    // A quote cannot start a file: the error is on it, and names it.
    let (code, start, end, message) = first("\"").expect("an error");
    assert_eq!((code, start, end), ("E0001", 0, 1));
    assert!(message.ends_with("found `\"`"), "{message}");
    // A block comment never closed: the error is at the end, and says what would close it.
    let (code, start, _, message) = first("/*").expect("an error");
    assert_eq!((code, start), ("E0001", 2));
    assert!(message.contains("`*/`"), "{message}");
}
