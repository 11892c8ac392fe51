//! The reference cannot be wrong or short: every example it shows (each declaration kind's, each
//! field's, each statement's, each built-in's, each frame's, each unit) checks with no error in
//! the example lab, every statement kind of the syntax tree has an entry, and every built-in and
//! member the evaluator accepts has one.

use labflow_check::loader::FileSystem;
use labflow_check::reference::{self, example_program, EXAMPLE_LAB};
use labflow_check::schema::{self, FieldSpec, KindSpec};
use labflow_check::types::{Kind, ModelKind};
use labflow_grammar::visit::{walk_stmt, Visitor};
use std::collections::BTreeSet;
use std::path::Path;

struct NoFiles;

impl FileSystem for NoFiles {
    fn read(&self, path: &Path) -> std::io::Result<String> {
        Err(std::io::Error::new(std::io::ErrorKind::NotFound, format!("{} is not here", path.display())))
    }
}

/// The errors of a program, as `CODE: message` lines.
fn errors(source: &str) -> Vec<String> {
    let checked = labflow_check::check("reference.lab", source, None, &NoFiles);
    checked
        .diagnostics
        .iter()
        .filter(|d| d.severity == labflow_grammar::Severity::Error)
        .map(|d| format!("{}: {}", d.code, d.message))
        .collect()
}

#[track_caller]
fn assert_checks(what: &str, source: &str) {
    let errors = errors(source);
    assert!(errors.is_empty(), "{what} does not check:\n{errors:#?}\n\n{source}");
}

fn indent(text: &str) -> String {
    text.lines().map(|l| if l.is_empty() { String::new() } else { format!("  {l}") }).collect::<Vec<_>>().join("\n")
}

/// The example lab with a declaration of a kind in it: in place of the kind's example when the
/// lab holds that (a lab has one base), else added (a model at the top of the file).
fn lab_with(spec: &KindSpec, model: bool, declaration: &str) -> String {
    if model {
        let at = EXAMPLE_LAB.find("lab example_cell").expect("the example lab's block");
        return format!("{}{declaration}\n\n{}", &EXAMPLE_LAB[..at], &EXAMPLE_LAB[at..]);
    }
    let original = indent(spec.example);
    if EXAMPLE_LAB.contains(&original) {
        return EXAMPLE_LAB.replacen(&original, &indent(declaration), 1);
    }
    let lab = EXAMPLE_LAB.find("lab example_cell").expect("the example lab's block");
    let end = lab + EXAMPLE_LAB[lab..].find("\n}\n").expect("the lab's closing brace");
    format!("{}\n{}{}", &EXAMPLE_LAB[..end], indent(declaration), &EXAMPLE_LAB[end..])
}

/// A declaration with one field set: its line replaced, or a line added before the closing brace.
fn with_field(declaration: &str, name: &str, value: &str) -> String {
    let mut lines: Vec<String> = declaration.lines().map(str::to_string).collect();
    let line = format!("  {name}: {value}");
    match lines.iter().position(|l| l.starts_with(&format!("  {name}:"))) {
        Some(i) => lines[i] = line,
        None => {
            let last = lines.len() - 1;
            lines.insert(last, line);
        }
    }
    lines.join("\n")
}

/// Every declaration kind: the lab's, then the models'.
fn kinds() -> Vec<(&'static KindSpec, bool)> {
    let mut out: Vec<(&'static KindSpec, bool)> = Kind::ALL.iter().map(|k| (schema::lab_kind(*k), false)).collect();
    out.extend(ModelKind::ALL.iter().map(|k| (schema::model_kind(*k), true)));
    out
}

#[test]
fn the_example_lab_checks() {
    assert_checks("the example lab", EXAMPLE_LAB);
    assert_checks("the example protocol", &example_program("log n"));
}

#[test]
fn every_kind_has_an_example_that_checks() {
    for (spec, model) in kinds() {
        assert!(spec.example.starts_with(&format!("{} ", spec.keyword)), "`{}`'s example declares one: {}", spec.keyword, spec.example);
        assert_checks(&format!("`{}`'s example", spec.keyword), &lab_with(spec, model, spec.example));
        if !model {
            // The lab declarations the example lab has are its own, written the same way.
            let in_lab = EXAMPLE_LAB.contains(&indent(spec.example));
            assert!(in_lab || spec.keyword == "scripts", "the example lab declares `{}`'s example as written", spec.keyword);
        }
    }
}

#[test]
fn every_field_has_an_example_that_checks() {
    for (spec, model) in kinds() {
        for field in spec.fields {
            assert!(!field.example.is_empty(), "`{}.{}` has an example", spec.keyword, field.name);
            let declaration = with_field(spec.example, field.name, field.example);
            assert_checks(&format!("`{}.{}: {}`", spec.keyword, field.name, field.example), &lab_with(spec, model, &declaration));
        }
    }
}

#[test]
fn every_nested_field_has_an_example_that_checks() {
    for kind in schema::STRUCT_KINDS {
        let fields: &[FieldSpec] = schema::struct_fields(kind).expect("a nested kind");
        // The example lab's block of this kind, on the line of its field.
        let open = format!("{kind} {{");
        let start = EXAMPLE_LAB.find(&open).unwrap_or_else(|| panic!("the example lab has a `{kind}` block"));
        let end = start + EXAMPLE_LAB[start..].find('}').expect("its closing brace") + 1;
        for field in fields {
            assert!(!field.example.is_empty(), "`{kind}.{}` has an example", field.name);
            let mut parts: Vec<String> =
                fields.iter().filter(|f| f.required && f.name != field.name).map(|f| format!("{}: {}", f.name, f.example)).collect();
            parts.push(format!("{}: {}", field.name, field.example));
            let block = format!("{kind} {{ {} }}", parts.join(", "));
            let source = format!("{}{block}{}", &EXAMPLE_LAB[..start], &EXAMPLE_LAB[end..]);
            assert_checks(&format!("`{kind} {{ {}: {} }}`", field.name, field.example), &source);
        }
    }
}

/// The variants of the syntax tree's `StmtKind`, read from its source.
fn statement_variants() -> BTreeSet<String> {
    let ast = include_str!("../../../grammar/src/ast.rs");
    let start = ast.find("pub enum StmtKind {").expect("the statement kinds");
    let body = &ast[start..];
    let body = &body[..body.find("\n}").expect("its end")];
    body.lines()
        .filter_map(|line| {
            // A variant's line is indented by four and starts with its capitalised name.
            let rest = line.strip_prefix("    ")?;
            let name: String = rest.chars().take_while(|c| c.is_ascii_alphanumeric()).collect();
            (name.starts_with(|c: char| c.is_ascii_uppercase()) && !rest.starts_with(' ')).then_some(name)
        })
        .collect()
}

#[test]
fn every_statement_kind_has_an_entry() {
    let variants = statement_variants();
    assert!(variants.len() >= 20 && variants.contains("Let") && variants.contains("Action"), "{variants:?}");
    let documented: BTreeSet<String> = reference::STATEMENTS.iter().filter_map(|s| s.variant).map(str::to_string).collect();
    let missing: Vec<&String> = variants.difference(&documented).collect();
    let unknown: Vec<&String> = documented.difference(&variants).collect();
    assert!(missing.is_empty(), "statement kinds with no entry in reference::STATEMENTS: {missing:?}");
    assert!(unknown.is_empty(), "entries of reference::STATEMENTS for no statement kind: {unknown:?}");
    let topics: BTreeSet<&str> = reference::STATEMENTS.iter().map(|s| s.topic).collect();
    assert_eq!(topics.len(), reference::STATEMENTS.len(), "each statement topic once");
}

/// The variant names of every statement in a program, nested ones included.
struct Kinds(BTreeSet<String>);

impl Visitor<'_> for Kinds {
    fn visit_stmt(&mut self, stmt: &labflow_grammar::ast::Stmt) {
        if let Ok(serde_json::Value::Object(map)) = serde_json::to_value(&stmt.kind) {
            self.0.extend(map.keys().cloned());
        }
        walk_stmt(self, stmt);
    }
}

fn statement_kinds(source: &str) -> BTreeSet<String> {
    let module = labflow_grammar::parse(labflow_grammar::FileId(0), source).unwrap_or_else(|d| panic!("{}:\n{source}", d.message));
    let mut kinds = Kinds(BTreeSet::new());
    kinds.visit_module(&module);
    kinds.0
}

#[test]
fn every_statement_example_checks_and_is_of_its_kind() {
    for statement in reference::STATEMENTS {
        let source = example_program(statement.example);
        assert_checks(&format!("the example of `{}`", statement.topic), &source);
        if let Some(variant) = statement.variant {
            assert!(statement_kinds(&source).contains(variant), "the example of `{}` has a `{variant}` statement", statement.topic);
        }
    }
}

/// The names `eval/calls.rs` matches a call's function against: its match arms of texts, and
/// the names it compares one with.
fn accepted_builtins() -> BTreeSet<String> {
    let calls = include_str!("../src/eval/calls.rs");
    let mut names = BTreeSet::new();
    for line in calls.lines() {
        let line = line.trim();
        let arm = line.starts_with('"') && line.contains("=>");
        let compared = line.contains("other == \"");
        if !(arm || compared) {
            continue;
        }
        let text = if arm { &line[..line.find("=>").unwrap_or(line.len())] } else { &line[line.find("other == ").unwrap_or(0)..] };
        names.extend(text.split('"').skip(1).step_by(2).map(str::to_string));
    }
    names
}

#[test]
fn every_builtin_has_an_entry() {
    let accepted = accepted_builtins();
    assert!(accepted.contains("pose") && accepted.contains("iqr"), "{accepted:?}");
    let documented: BTreeSet<String> = reference::BUILTINS.iter().map(|b| b.name.to_string()).collect();
    let missing: Vec<&String> = accepted.difference(&documented).collect();
    assert!(missing.is_empty(), "built-ins eval/calls.rs accepts with no entry in reference::BUILTINS: {missing:?}");
    for name in labflow_check::symbols::BUILTIN_FUNCTIONS {
        assert!(documented.contains(name), "`{name}` has an entry");
    }
    let unknown: Vec<&String> = documented.difference(&accepted).collect();
    assert!(unknown.is_empty(), "entries of reference::BUILTINS eval/calls.rs does not accept: {unknown:?}");
}

#[test]
fn every_builtin_example_checks_and_calls_it() {
    for builtin in reference::BUILTINS {
        assert!(builtin.example.contains(&format!("{}(", builtin.name)), "the example of `{}` calls it", builtin.name);
        assert_checks(&format!("the example of `{}`", builtin.name), &example_program(builtin.example));
    }
}

#[test]
fn every_frame_example_checks() {
    for frame in reference::FRAMES {
        assert_checks(&format!("the example of `{}`", frame.syntax), &example_program(frame.example));
    }
}

#[test]
fn every_unit_reads_as_its_dimension() {
    for unit in labflow_check::units::UNITS {
        let source = example_program(&format!("let q = 2 {}\nlog q", unit.name));
        assert_checks(&format!("`2 {}`", unit.name), &source);
        let quantity = labflow_check::units::Quantity::from_literal("2", unit.name).expect("a quantity");
        assert_eq!(quantity.dim, unit.dim, "`{}`", unit.name);
    }
}

/// The members `eval/members.rs` knows, as `of.name`: the match arms of its `member` function
/// that name a member in quotes, of a declaration kind (`Ty::Entity(Kind::Zone)`) or a type
/// (`Ty::Detection`).
fn known_members() -> BTreeSet<String> {
    let members = include_str!("../src/eval/members.rs");
    let start = members.find("fn member(").expect("the member function");
    let body = &members[start..];
    let body = &body[..body.find("\n    }\n").expect("its end")];
    let mut out = BTreeSet::new();
    for line in body.lines() {
        let line = line.trim();
        let Some(pattern) = line.strip_prefix("(Ty::").and_then(|l| l.split_once("=>")).map(|(p, _)| p) else { continue };
        let of = match pattern.split_once("(Kind::") {
            Some((_, kind)) => kind.chars().take_while(|c| c.is_ascii_alphanumeric()).collect::<String>(),
            None => pattern.chars().take_while(|c| c.is_ascii_alphanumeric()).collect::<String>(),
        };
        for name in pattern.split('"').skip(1).step_by(2) {
            out.insert(format!("{}.{name}", of.to_lowercase()));
        }
    }
    out
}

#[test]
fn every_member_has_an_entry_and_an_example_that_checks() {
    let known = known_members();
    assert!(known.contains("zone.empty") && known.contains("detection.label") && known.contains("arm.home"), "{known:?}");
    let documented: BTreeSet<String> = reference::MEMBERS.iter().map(|m| format!("{}.{}", m.of, m.name)).collect();
    let missing: Vec<&String> = known.difference(&documented).collect();
    assert!(missing.is_empty(), "members eval/members.rs knows with no entry in reference::MEMBERS: {missing:?}");
    for member in reference::MEMBERS {
        if member.name != "ACTION" {
            assert!(member.example.contains(&format!(".{}", member.name)), "the example of `{}.{}` uses it", member.of, member.name);
            assert!(known.contains(&format!("{}.{}", member.of, member.name)), "`{}.{}` is a member", member.of, member.name);
        }
        assert_checks(&format!("the example of `{}.{}`", member.of, member.name), &example_program(member.example));
    }
}
