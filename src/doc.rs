//! `labflow doc`: the language reference, printed from the tables the checker itself reads
//! (`labflow_check::schema` for declarations and fields, `units::UNITS`, and
//! `labflow_check::reference` for statements, built-ins, members, frames and the example lab). The whole
//! reference in Markdown is `docs/reference.md`; `tests/doc.rs` holds that file to what
//! [`markdown`] writes now.

use labflow_check::reference::{self, Builtin, Statement, EXAMPLE_LAB};
use labflow_check::schema::{self, FieldSpec, KindSpec};
use labflow_check::types::{Kind, ModelKind};
use labflow_check::units::{self, Dim, Ratio, UnitDef};

/// The command that writes `docs/reference.md`.
pub const REGENERATE: &str = "cargo run -- doc --markdown > docs/reference.md";

/// A topic of `labflow doc TOPIC`, with what it covers in a line.
pub struct Topic {
    pub name: String,
    pub summary: String,
}

/// A declaration kind: lab declarations, then models.
fn kinds() -> Vec<(&'static KindSpec, bool)> {
    let mut out: Vec<(&'static KindSpec, bool)> = Kind::ALL.iter().map(|k| (schema::lab_kind(*k), false)).collect();
    out.extend(ModelKind::ALL.iter().map(|k| (schema::model_kind(*k), true)));
    out
}

fn kind(name: &str) -> Option<(&'static KindSpec, bool)> {
    kinds().into_iter().find(|(spec, _)| spec.keyword == name)
}

/// The first sentence of a text.
fn first_sentence(text: &str) -> &str {
    match text.find(". ") {
        Some(end) => &text[..=end],
        None => text,
    }
}

/// Every topic, in the order `labflow doc` lists them.
pub fn topics() -> Vec<Topic> {
    let topic = |name: &str, summary: &str| Topic { name: name.to_string(), summary: summary.to_string() };
    let mut out = Vec::new();
    for (spec, _) in kinds() {
        out.push(topic(spec.keyword, first_sentence(spec.doc)));
    }
    for nested in schema::STRUCT_KINDS {
        out.push(topic(nested, &format!("The fields of a `{nested} {{ ... }}` block.")));
    }
    out.push(topic("statements", "Every statement."));
    for statement in reference::STATEMENTS {
        out.push(topic(statement.topic, &format!("`{}`", statement.syntax)));
    }
    out.push(topic("builtins", "Every built-in function."));
    for builtin in reference::BUILTINS {
        out.push(topic(builtin.name, &format!("`{}`", builtin.signature)));
    }
    out.push(topic("members", "The members of values: `sealer.handover`, `table.empty`, `item.label`, ..."));
    out.push(topic("units", "Every unit, by dimension."));
    out.push(topic("frames", "The frames a pose may be in."));
    out.push(topic("example", "The example lab every example refers to."));
    out
}

/// What `labflow doc` prints with no topic.
pub fn list() -> String {
    let topics = topics();
    let width = topics.iter().map(|t| t.name.len()).max().unwrap_or(0);
    let mut out = String::from("Topics of `labflow doc TOPIC`:\n\n");
    for topic in &topics {
        out.push_str(&format!("  {:width$}  {}\n", topic.name, topic.summary));
    }
    out.push_str("\n`labflow doc --markdown` prints the whole reference (docs/reference.md).\n");
    out
}

/// A topic in text, or `None` when there is no such topic.
pub fn topic(name: &str) -> Option<String> {
    let mut out = String::new();
    if let Some((spec, model)) = kind(name) {
        kind_text(spec, model, &mut out);
    } else if let Some(fields) = schema::struct_fields(name) {
        out.push_str(&format!("{name} {{ ... }}\n\nFields:\n"));
        fields_text(fields, &mut out);
    } else if name == "statements" {
        for (i, statement) in reference::STATEMENTS.iter().enumerate() {
            if i > 0 {
                out.push('\n');
            }
            statement_text(statement, &mut out);
        }
    } else if !reference::statements_of(name).is_empty() {
        for (i, statement) in reference::statements_of(name).into_iter().enumerate() {
            if i > 0 {
                out.push('\n');
            }
            statement_text(statement, &mut out);
        }
    } else if name == "builtins" {
        for (i, builtin) in reference::BUILTINS.iter().enumerate() {
            if i > 0 {
                out.push('\n');
            }
            builtin_text(builtin, &mut out);
        }
    } else if let Some(builtin) = reference::builtin(name) {
        builtin_text(builtin, &mut out);
    } else if name == "members" {
        for member in reference::MEMBERS {
            out.push_str(&format!(
                "{}.{} -> {}\n    {}\n    e.g. {}\n",
                member.of.to_uppercase(),
                member.name,
                member.gives,
                member.doc,
                use_of(member)
            ));
        }
    } else if name == "units" {
        units_text(&mut out);
    } else if name == "frames" {
        for frame in reference::FRAMES {
            out.push_str(&format!("{}\n    {}\n    e.g. {}\n", frame.syntax, frame.doc, last_line(frame.example)));
        }
    } else if name == "example" {
        out.push_str("The example lab every example of the reference refers to:\n\n");
        out.push_str(&indented(EXAMPLE_LAB.trim_end(), 4));
        out.push('\n');
    } else {
        return None;
    }
    Some(out)
}

/// The topic nearest a name that is none, for "did you mean".
pub fn nearest(name: &str) -> Option<String> {
    let topics = topics();
    labflow_grammar::did_you_mean(name, topics.iter().map(|t| t.name.as_str())).map(str::to_string)
}

fn indented(text: &str, by: usize) -> String {
    let pad = " ".repeat(by);
    text.lines().map(|l| if l.is_empty() { String::new() } else { format!("{pad}{l}") }).collect::<Vec<_>>().join("\n")
}

fn last_line(text: &str) -> &str {
    text.lines().last().unwrap_or(text)
}

/// The line of a member's example that uses it.
fn use_of(member: &reference::Member) -> &'static str {
    let needle = format!(".{}", member.name);
    member.example.lines().find(|l| l.contains(&needle)).map(str::trim).unwrap_or_else(|| last_line(member.example))
}

/// How a declaration of the kind is written.
fn header(spec: &KindSpec, model: bool) -> String {
    match spec.model {
        Some(of) => format!("{} NAME[: {}] {{ ... }}", spec.keyword, of.keyword().to_uppercase()),
        None if model => format!("{} NAME {{ ... }}   (at the top of a file)", spec.keyword),
        None => format!("{} NAME {{ ... }}", spec.keyword),
    }
}

/// What a kind takes besides its fields.
fn extras(spec: &KindSpec) -> Vec<String> {
    let mut out = Vec::new();
    if let Some(of) = spec.model {
        out.push(format!("`{} NAME: MODEL` takes what it leaves out from the `{}` MODEL names.", spec.keyword, of.keyword()));
    }
    if spec.actions {
        out.push("Actions: `action NAME takes DURATION`, one a line (`receive`, `run`, `give`, or any other name).".to_string());
    }
    for block in spec.sub_blocks {
        if *block == "touch" {
            out.push(
                "A `touch in marker { top: ..., front: ..., side: ... }` block: the touch points, in the marker's frame, \
                 three on the top face, two on a second face and one on a third."
                    .to_string(),
            );
        } else {
            out.push(format!("A `{block} {{ ... }}` block."));
        }
    }
    match spec.entries {
        schema::EntryKeys::FieldsOnly => {}
        schema::EntryKeys::TextToPose => out.push("Entries `\"LABEL\": POSE`, one a line.".to_string()),
        schema::EntryKeys::IdToPose => out.push("Entries `ID: POSE`, one a line: each marker's pose by its id.".to_string()),
    }
    out
}

fn default_of(field: &FieldSpec) -> String {
    match (field.required, field.default) {
        (true, _) => "required".to_string(),
        (false, Some(default)) => default.to_string(),
        (false, None) => "none".to_string(),
    }
}

fn kind_text(spec: &KindSpec, model: bool, out: &mut String) {
    out.push_str(&format!("{}\n\n{}\n", header(spec, model), spec.doc));
    for extra in extras(spec) {
        out.push_str(&format!("{extra}\n"));
    }
    if !spec.fields.is_empty() {
        out.push_str("\nFields:\n");
        fields_text(spec.fields, out);
    }
    out.push_str(&format!("\nExample:\n\n{}\n", indented(spec.example, 4)));
}

fn fields_text(fields: &[FieldSpec], out: &mut String) {
    for field in fields {
        out.push_str(&format!("  {}: {} (default: {})\n", field.name, field.ty.name(), default_of(field)));
        out.push_str(&format!("      {}\n      e.g. {}: {}\n", field.doc, field.name, field.example));
    }
}

fn statement_text(statement: &Statement, out: &mut String) {
    out.push_str(&format!("{}\n\n{}\n\nExample:\n\n{}\n", statement.syntax, statement.doc, indented(statement.example, 4)));
}

fn builtin_text(builtin: &Builtin, out: &mut String) {
    out.push_str(&format!(
        "{} -> {}\n\n{}\n\nExample:\n\n{}\n",
        builtin.signature,
        builtin.returns,
        builtin.doc,
        indented(builtin.example, 4)
    ));
}

/// The units of each dimension, in the order of `units::UNITS`, with the unit the dimension is
/// shown in.
fn unit_groups() -> Vec<(Dim, Vec<&'static UnitDef>)> {
    let mut groups: Vec<(Dim, Vec<&'static UnitDef>)> = Vec::new();
    for unit in units::UNITS {
        match groups.iter_mut().find(|(dim, _)| *dim == unit.dim) {
            Some((_, group)) => group.push(unit),
            None => groups.push((unit.dim, vec![unit])),
        }
    }
    groups
}

/// One unit in the unit its dimension is shown in: `1 cm = 10 mm`.
fn conversion(unit: &UnitDef) -> String {
    let shown = unit.dim.canonical_unit();
    if unit.name == shown {
        return format!("1 {shown}");
    }
    if unit.radian {
        return format!("1 {} = 180/π {shown} (≈ {})", unit.name, units::format_float(1f64.to_degrees()));
    }
    let factor = match units::find_unit(&shown) {
        Some(base) => Ratio::new(unit.factor.0 * base.factor.1, unit.factor.1 * base.factor.0),
        None => Ratio::new(unit.factor.0, unit.factor.1),
    };
    match factor {
        Some(f) if f.is_integer() => format!("1 {} = {} {shown}", unit.name, f.numer()),
        Some(f) => format!("1 {} = {} {shown}", unit.name, units::format_float(f.to_f64())),
        None => format!("1 {}", unit.name),
    }
}

const UNITS_DOC: &str = "Every length, angle, duration, force, speed, mass and pixel size carries a unit, written on the line of its \
                         number (`12.5 mm`). Arithmetic keeps units and is exact where it can be (`6 min + 20 s` is exactly \
                         `380 s`); only compatible dimensions add or compare (E0203), and a number where a quantity is needed \
                         is E0208.";

fn units_text(out: &mut String) {
    out.push_str(&format!("{UNITS_DOC}\n"));
    for (dim, group) in unit_groups() {
        out.push_str(&format!("\n{} (shown in {}):\n", dim.name(), dim.canonical_unit()));
        for unit in group {
            out.push_str(&format!("  {:6} {}\n", unit.name, conversion(unit)));
        }
    }
}

/// A table cell: no line breaks, and `|` escaped.
fn cell(text: &str) -> String {
    text.replace('|', "\\|").replace('\n', " ")
}

fn code(text: &str) -> String {
    if text.contains('`') {
        format!("`` {text} ``")
    } else {
        format!("`{text}`")
    }
}

fn fields_markdown(fields: &[FieldSpec], out: &mut String) {
    out.push_str("| field | type | default | example | what it is |\n| --- | --- | --- | --- | --- |\n");
    for field in fields {
        let default = match (field.required, field.default) {
            (true, _) => "required".to_string(),
            // A default in words ("the model's `reach`") stays words; a value is code.
            (false, Some(d)) if d.starts_with("the ") || d == "nothing" => d.to_string(),
            (false, Some(d)) => code(d),
            (false, None) => "none".to_string(),
        };
        out.push_str(&format!(
            "| `{}` | {} | {} | {} | {} |\n",
            field.name,
            cell(&field.ty.name()),
            cell(&default),
            cell(&code(&format!("{}: {}", field.name, field.example))),
            cell(field.doc)
        ));
    }
}

fn lab_block(text: &str) -> String {
    format!("```\n{}\n```\n", text.trim_end())
}

/// The whole reference in Markdown: `docs/reference.md`.
pub fn markdown() -> String {
    let mut out = String::new();
    out.push_str("# The Lab language reference\n\n");
    out.push_str(&format!(
        "<!-- Generated by `labflow doc --markdown` from the checker's own tables; do not edit. Regenerate with `{REGENERATE}`. -->\n\n"
    ));
    out.push_str(
        "Every declaration kind with its fields (type, default, an example), every statement, built-in function, \
         member, frame and unit. Each example is checked against the checker (`interpreter/check/tests/reference.rs`) in the \
         example lab below; `labflow doc TOPIC` prints one topic.\n\n",
    );
    out.push_str("## The example lab\n\n");
    out.push_str(&lab_block(EXAMPLE_LAB));
    out.push_str("\nStatement examples stand in `protocol example(n: count = 3) { ... }` after it.\n\n");
    out.push_str("## Declarations\n\n");
    for (spec, model) in kinds() {
        out.push_str(&format!("### `{}`\n\n`{}`\n\n{}\n\n", spec.keyword, header(spec, model), spec.doc));
        for extra in extras(spec) {
            out.push_str(&format!("- {extra}\n"));
        }
        if !extras(spec).is_empty() {
            out.push('\n');
        }
        if !spec.fields.is_empty() {
            fields_markdown(spec.fields, &mut out);
            out.push('\n');
        }
        out.push_str(&lab_block(spec.example));
        out.push('\n');
    }
    out.push_str("### Nested blocks\n\n");
    for nested in schema::STRUCT_KINDS {
        out.push_str(&format!("`{nested} {{ ... }}`\n\n"));
        if let Some(fields) = schema::struct_fields(nested) {
            fields_markdown(fields, &mut out);
        }
        out.push('\n');
    }
    out.push_str("## Statements\n\nAny statement may end in `on failure retry N` and `recover { ... }` (see `on-failure`).\n\n");
    for statement in reference::STATEMENTS {
        out.push_str(&format!(
            "### `{}`\n\n{}\n\n{}\n\n{}\n",
            statement.topic,
            code(statement.syntax),
            statement.doc,
            lab_block(statement.example)
        ));
    }
    out.push_str("## Built-in functions\n\n");
    for builtin in reference::BUILTINS {
        out.push_str(&format!(
            "### `{}`\n\n{} gives {}.\n\n{}\n\n{}\n",
            builtin.name,
            code(builtin.signature),
            builtin.returns,
            builtin.doc,
            lab_block(builtin.example)
        ));
    }
    out.push_str("## Members\n\n| member | gives | what it is | example |\n| --- | --- | --- | --- |\n");
    for member in reference::MEMBERS {
        out.push_str(&format!(
            "| `{}.{}` | {} | {} | {} |\n",
            member.of.to_uppercase(),
            member.name,
            cell(member.gives),
            cell(member.doc),
            cell(&code(use_of(member)))
        ));
    }
    out.push_str("\n## Frames\n\n| frame | what it is | example |\n| --- | --- | --- |\n");
    for frame in reference::FRAMES {
        out.push_str(&format!("| `{}` | {} | {} |\n", frame.syntax, cell(frame.doc), cell(&code(last_line(frame.example)))));
    }
    out.push_str(&format!("\n## Units\n\n{UNITS_DOC}\n\n| unit | dimension | value |\n| --- | --- | --- |\n"));
    for (dim, group) in unit_groups() {
        for unit in group {
            out.push_str(&format!("| `{}` | {} | {} |\n", unit.name, dim.name(), cell(&conversion(unit))));
        }
    }
    out
}
