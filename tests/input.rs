//! Text as it comes: every kind of line ending, byte-order marks, comments between a number and
//! its unit, names of any length. Each reads as the same program, or is refused clearly at its
//! own line.

use labflow::render::{self, Style};
use labflow_check::loader::{DiskFileSystem, FileSystem};
use labflow_check::source::SourceFile;
use labflow_grammar::format::format;
use labflow_grammar::{parse, FileId};
use std::path::{Path, PathBuf};

struct NoFiles;

impl FileSystem for NoFiles {
    fn read(&self, path: &Path) -> std::io::Result<String> {
        Err(std::io::Error::new(std::io::ErrorKind::NotFound, path.display().to_string()))
    }
}

/// `(code, line, column, end line, end column)` of every diagnostic.
type Found = Vec<(String, usize, usize, usize, usize)>;

fn found(checked: &labflow_check::Checked) -> Found {
    checked
        .diagnostics
        .iter()
        .map(|d| {
            let l = checked.sources.location(d.primary.span);
            (d.code.to_string(), l.line, l.column, l.end_line, l.end_column)
        })
        .collect()
}

fn rendered(checked: &labflow_check::Checked) -> String {
    let mut out = Vec::new();
    render::human(&checked.diagnostics, &checked.sources, Style { color: false, unicode: false }, &mut out).expect("renders");
    String::from_utf8(out).expect("utf-8")
}

fn check(text: &str) -> labflow_check::Checked {
    labflow_check::check("input.lab", text, None, &NoFiles)
}

fn fixtures() -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir("tests/fixtures")
        .expect("fixtures")
        .map(|e| e.expect("entry").path())
        // The fuel fixture is slow on purpose and tested by itself.
        .filter(|p| p.extension().is_some_and(|e| e == "lab") && !p.ends_with("E0003.lab"))
        .collect();
    files.sort();
    files
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("labflow-input-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

// --- line endings ---------------------------------------------------------------------------

#[test]
fn every_fixture_reads_the_same_with_any_line_ending() {
    // A fixture written with CRLF or with old Mac CRs is the same program: the same diagnostics
    // at the same lines and columns, rendered with the same snippets. Each fixture reports at
    // least one diagnostic, and most sit after a `//` comment, so a comment that ran past a CR
    // to the end of the file would change what is found.
    let files = fixtures();
    assert!(files.len() >= 40, "{} fixtures", files.len());
    for path in files {
        let text = std::fs::read_to_string(&path).expect("readable");
        let name = path.display().to_string();
        let lf = labflow_check::check(&name, &text, Some(&path), &DiskFileSystem);
        assert!(!lf.diagnostics.is_empty(), "{name} reports nothing");
        for ending in ["\r\n", "\r"] {
            let converted = text.replace('\n', ending);
            let other = labflow_check::check(&name, &converted, Some(&path), &DiskFileSystem);
            assert_eq!(found(&other), found(&lf), "{name} with {ending:?}");
            assert_eq!(rendered(&other), rendered(&lf), "{name} with {ending:?}");
        }
    }
}

#[test]
fn a_lone_carriage_return_ends_comments_and_texts() {
    // Line 3 is `  wait 3`: the `3` is at column 8 and lacks its unit. A `//` comment on line 2
    // that ran on past the CR would swallow it and the closing brace (an E0001 at the end).
    let checked = check("protocol p() {\r  wait 5 s // settle\r  wait 3\r}\r");
    assert_eq!(found(&checked), vec![("E0208".to_string(), 3, 8, 3, 9)]);
    // A text ends at a CR like at a LF: the unclosed one is refused on its own line 2.
    let checked = check("protocol p() {\r  log \"open\r  wait 1 s\r}\r");
    let lines: Vec<usize> = found(&checked).iter().map(|f| f.1).collect();
    assert_eq!(lines, vec![2], "{}", rendered(&checked));
    // `///` doc comments are read line by line after CRs too.
    let module = parse(FileId(0), "/// first\r/// second\rlabware plate { rows: 8 }\r").expect("parses");
    let labflow_grammar::ast::Item::Decl(decl) = &module.items[0] else { panic!("a declaration") };
    assert_eq!(decl.doc.as_deref(), Some("first\nsecond"));
}

#[test]
fn nesting_is_counted_after_a_comment_that_ends_at_a_carriage_return() {
    // The nesting scan must end the comment at the CR too, or it would skip the brackets and
    // leave them to the recursive parser.
    let text = format!("// deep\rprotocol p() {{ log {} }}\r", "(".repeat(10_000));
    let error = parse(FileId(0), &text).expect_err("too deep");
    assert_eq!(error.code, "E0002");
    // At level 101: byte 8 starts line 2 and `protocol p() { log ` is 19 bytes, its `{` is
    // level 1, so the 100th parenthesis (at 27 + 99) is one too many.
    assert_eq!(error.primary.span.start as usize, 8 + 19 + 99);
}

#[test]
fn the_source_map_counts_lines_as_editors_do() {
    // "a" LF "b" CRLF "c" CR "d": d is on the fourth line, first column.
    let file = SourceFile::new("t.lab", "a\nb\r\nc\rd", None);
    assert_eq!(file.line_count(), 4);
    assert_eq!(file.line_col(7), (3, 0));
    assert_eq!(file.line_col(5), (2, 0));
    // A column past the end of a CRLF line stops before its CR.
    assert_eq!(file.offset(1, 9), 3);
    // The lone CR is kept as a LF, at the same offset.
    assert_eq!(file.text.len(), 8);
    assert_eq!(&file.text[6..7], "\n");
}

#[test]
fn lines_ariadne_would_break_elsewhere_are_shown_where_they_are() {
    // U+2028 and a form feed in a comment are not line breaks in the language: the error stays
    // on line 2, column 8, in the renderer's header as in the source map.
    let checked = check("// a\u{2028}b\u{c}c\nprotocol p() { wait 3 }\n");
    assert_eq!(found(&checked), vec![("E0208".to_string(), 2, 21, 2, 22)]);
    let text = rendered(&checked);
    assert!(text.contains("input.lab:2:21"), "{text}");
    // Control characters never reach the terminal as they are.
    let checked = check("// \u{1b}[31m red\nprotocol p() { wait 3 }\n");
    assert!(!rendered(&checked).contains('\u{1b}'));
}

#[test]
fn the_formatter_keeps_the_line_ending_of_the_file() {
    // `labflow fmt` writes the line ending of the file's first line break everywhere, so a CRLF
    // or CR file formats to the LF layout with its own breaks, and stays formatted.
    let mut sources: Vec<String> = fixtures().iter().map(|p| std::fs::read_to_string(p).expect("readable")).collect();
    sources.push(std::fs::read_to_string("protocols/qr_sort.lab").expect("readable"));
    for text in sources {
        let Ok(lf) = format(&text) else { continue };
        for ending in ["\r\n", "\r"] {
            let converted = text.replace('\n', ending);
            let formatted = format(&converted).expect("formats");
            assert_eq!(formatted, lf.replace('\n', ending));
            assert_eq!(format(&formatted).expect("formats"), formatted, "formatting twice changed it");
        }
    }
    // A mixed file takes its first break's style everywhere, script bodies included.
    let mixed = "script fn f() -> count {\n  1\r\n}\r\n";
    assert_eq!(format(mixed).expect("formats"), "script fn f() -> count {\n  1\n}\n");
}

// --- byte-order marks -----------------------------------------------------------------------

#[test]
fn a_byte_order_mark_is_skipped_and_columns_stay_right() {
    let dir = temp_dir("bom");
    // `use std::` is 9 characters, so the unknown module starts at column 10 (as in the
    // E0108 fixture, which has no mark).
    let root = dir.join("root.lab");
    std::fs::write(&root, "\u{FEFF}use std::labwear::microplate_96\nuse \"imported.lab\"\n").expect("writable");
    // `lab cell { ` is 11 characters: the `?` is at column 12 of the import's first line.
    std::fs::write(dir.join("imported.lab"), "\u{FEFF}lab cell { ? }\n").expect("writable");
    let checked = labflow_check::check_file(&root, &DiskFileSystem).expect("readable");
    let locations: Vec<(String, String, usize, usize)> = checked
        .diagnostics
        .iter()
        .map(|d| {
            let l = checked.sources.location(d.primary.span);
            (d.code.to_string(), l.file.rsplit('/').next().unwrap_or_default().to_string(), l.line, l.column)
        })
        .collect();
    assert_eq!(
        locations,
        vec![("E0108".to_string(), "root.lab".to_string(), 1, 10), ("E0001".to_string(), "imported.lab".to_string(), 1, 12)]
    );
    assert!(rendered(&checked).contains("root.lab:1:10"));
    // The grammar takes a mark at the start of a text that did not come through a reader.
    assert!(parse(FileId(0), "\u{FEFF}lab cell { }").is_ok());
    // The formatter keeps it.
    assert_eq!(format("\u{FEFF}lab  cell {}").expect("formats"), "\u{FEFF}lab cell {\n}\n");
    let _ = std::fs::remove_dir_all(&dir);
}

// --- a comment between a number and its unit ------------------------------------------------

#[test]
fn a_comment_on_the_line_may_stand_between_a_number_and_its_unit() {
    // The same program as `wait 5 s` and `(1, 2, 3) mm`: no diagnostics, and the same tree.
    let plain = "protocol p() {\n  wait 5 s\n  log (1, 2, 3) mm\n}\n";
    let commented = "protocol p() {\n  wait 5 /* settle */ s\n  log (1, 2, 3) /* tip */ mm\n}\n";
    assert_eq!(found(&check(commented)), Vec::new());
    // Spans differ by the comments' length; everything else is equal.
    assert_eq!(strip_spans(commented), strip_spans(plain));
    // The formatter keeps the comment (on a line of its own) and the meaning.
    let formatted = format(commented).expect("formats");
    assert!(formatted.contains("/* settle */") && formatted.contains("/* tip */"), "{formatted}");
    assert_eq!(strip_spans(&formatted), strip_spans(plain));
}

/// The tree as JSON with every span removed.
fn strip_spans(source: &str) -> serde_json::Value {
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
    let mut value = serde_json::to_value(parse(FileId(0), source).expect("parses")).expect("serializes");
    strip(&mut value);
    value
}

#[test]
fn a_unit_after_the_line_of_its_number_is_refused_at_its_own_line() {
    // Each unit is on line 3; its number on line 2. Columns count from 1: `  s` puts `s` at 3.
    let cases = [
        ("protocol p() {\n  wait 5 // settle\n  s\n}\n", "s", 3, 3),
        ("protocol p() {\n  wait 5 /* settle\n  */ s\n}\n", "s", 3, 6),
        ("protocol p() {\n  wait 5\n  s\n}\n", "s", 3, 3),
        ("lab c {\n  arm r1: ur5e { tool: probe { tip: 10 // the tip\n    mm } }\n}\n", "mm", 3, 5),
        ("protocol p() {\n  log [5 // five\n  mm]\n}\n", "mm", 3, 3),
        ("protocol p() {\n  log (1, 2, 3) // a point\n  mm\n}\n", "mm", 3, 3),
    ];
    for (text, unit, line, column) in cases {
        let checked = check(text);
        assert_eq!(checked.diagnostics.len(), 1, "{text:?}: {}", rendered(&checked));
        let d = &checked.diagnostics[0];
        let l = checked.sources.location(d.primary.span);
        assert_eq!((d.code, l.line, l.column), ("E0001", line, column), "{text:?}: {}", rendered(&checked));
        assert!(d.message.starts_with("a unit must be on the line of its number"), "{}", d.message);
        assert!(d.message.contains(&format!("`{unit}`")), "{}", d.message);
        // The second label points at the number (or point) on line 2.
        assert_eq!(d.labels.first().map(|label| checked.sources.location(label.span).line), Some(2));
    }
    // `let n = 5` then `s.run` on the next line is two statements, as always.
    let checked = labflow_check::check(
        "protocols/cmc.lab",
        &std::fs::read_to_string("protocols/cmc.lab").expect("readable"),
        Some(Path::new("protocols/cmc.lab")),
        &DiskFileSystem,
    );
    // (Its one diagnostic is the reader's predicted placement, W0308, on a line of its own.)
    let found: Found = found(&checked).into_iter().filter(|f| f.0 != "W0308").collect();
    assert_eq!(found, Vec::new());
}

// --- long names -----------------------------------------------------------------------------

#[test]
fn a_misspelt_name_of_100000_characters_gets_its_diagnostic() {
    // One name of 100,000 characters, used with one more: unknown, at line 3, column 8. It is
    // too long to search for a near miss, so there is no hint.
    let name = "a".repeat(100_000);
    let text = format!("protocol p() {{\n  let {name} = 5 s\n  wait {name}b\n}}\n");
    let checked = check(&text);
    assert_eq!(checked.diagnostics.len(), 1);
    let d = &checked.diagnostics[0];
    let l = checked.sources.location(d.primary.span);
    assert_eq!((d.code, l.line, l.column, l.end_column), ("E0101", 3, 8, 100_009));
    assert_eq!(d.hint, None);
}

#[test]
fn a_near_miss_among_1000_names_of_1000_characters_is_found() {
    // 1,000 distinct names of 1,000 seeded letters each (1 MB of names); the use misspells
    // number 617 by one letter, which is one edit from it and hundreds from every other.
    let mut state = 0x9e37_79b9_7f4a_7c15_u64;
    let mut letter = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        char::from(b'a' + (state % 26) as u8)
    };
    let names: Vec<String> = (0..1000).map(|_| (0..1000).map(|_| letter()).collect()).collect();
    let mut misspelt: Vec<char> = names[617].chars().collect();
    misspelt[500] = if misspelt[500] == 'z' { 'y' } else { 'z' };
    let misspelt: String = misspelt.into_iter().collect();
    let mut text = String::from("protocol p() {\n");
    for name in &names {
        text.push_str(&format!("  let {name} = 5 s\n"));
    }
    text.push_str(&format!("  wait {misspelt}\n}}\n"));
    let checked = check(&text);
    assert_eq!(checked.diagnostics.len(), 1, "{:?}", checked.diagnostics.iter().map(|d| d.code).collect::<Vec<_>>());
    let d = &checked.diagnostics[0];
    assert_eq!(d.code, "E0101");
    assert_eq!(checked.sources.location(d.primary.span).line, 1002);
    assert_eq!(d.hint.as_deref(), Some(format!("did you mean `{}`?", names[617]).as_str()));
}
