//! The formatter: the examples are formatted, formatting is idempotent, keeps every comment and
//! never changes what a file means.

use labflow_grammar::format::format;
use labflow_grammar::{parse, FileId};

fn lab_files() -> Vec<(String, String)> {
    let mut files = Vec::new();
    for dir in ["protocols", "stdlib", "tests/fixtures"] {
        for entry in std::fs::read_dir(dir).expect("directory") {
            let path = entry.expect("entry").path();
            if path.extension().is_some_and(|e| e == "lab") {
                files.push((path.display().to_string(), std::fs::read_to_string(&path).expect("readable")));
            }
        }
    }
    files.sort();
    files
}

/// The tree as JSON with every span removed, so that two layouts of one program compare equal.
fn meaning(source: &str) -> Option<serde_json::Value> {
    let module = parse(FileId(0), source).ok()?;
    let mut value = serde_json::to_value(&module).expect("serializes");
    strip(&mut value);
    Some(value)
}

fn strip(value: &mut serde_json::Value) {
    match value {
        serde_json::Value::Object(map) => {
            map.remove("span");
            map.remove("head_span");
            map.values_mut().for_each(strip);
        }
        serde_json::Value::Array(items) => items.iter_mut().for_each(strip),
        _ => {}
    }
}

/// Comment texts in order, whitespace inside them normalized.
fn comment_words(source: &str) -> Vec<String> {
    let mut out = Vec::new();
    for line in source.lines() {
        // Strings in the examples never contain `//`, so a plain split finds the comments.
        if let Some((_, comment)) = line.split_once("//") {
            out.push(comment.split_whitespace().collect::<Vec<_>>().join(" "));
        }
    }
    out
}

#[test]
fn the_examples_and_the_stdlib_are_formatted() {
    for (name, text) in lab_files() {
        if name.starts_with("tests/") {
            continue;
        }
        let formatted = format(&text).expect("parses");
        assert!(formatted == text, "{name} is not formatted; run `labflow fmt {name}`");
    }
}

#[test]
fn formatting_is_idempotent_keeps_comments_and_meaning() {
    for (name, text) in lab_files() {
        let Ok(once) = format(&text) else { continue };
        let twice = format(&once).expect("formatted text parses");
        assert_eq!(once, twice, "{name}: formatting twice changed it");
        assert_eq!(meaning(&text), meaning(&once), "{name}: formatting changed the meaning");
        assert_eq!(comment_words(&text), comment_words(&once), "{name}: comments changed");
    }
}

/// Seeded edits of the examples that still parse: formatting them is idempotent too.
#[test]
fn formatting_mutated_protocols_is_idempotent() {
    let files = lab_files();
    let mut state = 0x5eed_f0e7_u64;
    let mut next = move |n: usize| {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state % n.max(1) as u64) as usize
    };
    let snippets = [
        " // note\n",
        "\n\n\n",
        " /* c */ ",
        "wait 1 s\n",
        "log \"x\", 1 + 2 * 3\n",
        "if true { wait 1 s }\n",
        "(1 + 2)",
        "-",
        "not ",
        "abort \"stop\"\n",
        "for i in 0..n - 1 { log i }\n",
        "for (i, x) in enumerate([1, 2]) { log i, x }\n",
    ];
    let mut checked = 0;
    for round in 0..1500 {
        let (name, text) = &files[round % files.len()];
        let mut mutated = text.clone();
        let at = next(mutated.len() + 1);
        let at = (0..=at).rev().find(|i| mutated.is_char_boundary(*i)).unwrap_or(0);
        mutated.insert_str(at, snippets[next(snippets.len())]);
        let Ok(once) = format(&mutated) else { continue };
        checked += 1;
        let twice =
            format(&once).unwrap_or_else(|d| panic!("{name} round {round}: the formatted text does not parse: {}\n{once}", d.message));
        assert_eq!(once, twice, "{name} round {round}: not idempotent for\n{mutated}");
        assert_eq!(meaning(&mutated), meaning(&once), "{name} round {round}: meaning changed for\n{mutated}");
    }
    assert!(checked > 300, "only {checked} mutations parsed");
}

#[test]
fn abort_ranges_and_enumerate_round_trip() {
    let text = "protocol p(n: count = 2) {\n  for i in 0..n - 1 { log i }\n  for j in 1..=n {\n    log j\n  }\n  for (k, x) in enumerate([1, 2]) {\n    abort   \"stop\" // why\n  }\n}\n";
    let once = format(text).expect("parses");
    assert_eq!(
        once,
        "protocol p(n: count = 2) {\n  for i in 0..n - 1 {\n    log i\n  }\n  for j in 1..=n {\n    log j\n  }\n  for (k, x) in enumerate([1, 2]) {\n    abort \"stop\"  // why\n  }\n}\n"
    );
    assert_eq!(format(&once).expect("parses"), once);
    assert_eq!(meaning(text), meaning(&once));
}
