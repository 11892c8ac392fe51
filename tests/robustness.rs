//! Bad input never panics and never hangs: thousands of mutated protocols through parse and
//! check. The mutations are seeded, so a failure names an input that can be replayed.

use labflow_check::loader::FileSystem;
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
            if checked.errors() == 0 {
                for protocol in checked.protocols() {
                    let _ = checked.plan(Some(&protocol.name.name), &[]);
                }
            }
            parsed
        });
        match outcome {
            Ok(parsed) => reached_checker += usize::from(parsed),
            Err(_) => panic!("round {round} panicked on this input:\n{input}"),
        }
    }
    // The mutations are only useful if many of them get past the parser into the checker.
    assert!(reached_checker * 5 > rounds, "only {reached_checker} of {rounds} inputs parsed");
    eprintln!("{reached_checker} of {rounds} mutated inputs parsed and were checked");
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
fn empty_and_binary_input_is_handled() {
    for input in ["", " ", "\0\0\0", "\u{feff}protocol p() { }", "protocol", "lab", "use", "\"", "/*"] {
        let _ = labflow_check::check("odd.lab", input, None, &NoFiles);
    }
}
