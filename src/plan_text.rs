//! A plan for people: one line per step, indented as the protocol is, with its resources.

use labflow_check::plan::{Plan, PlanValue, Resource, StationRef, Step};
use labflow_check::source::SourceMap;
use std::fmt::Write;

pub fn render(plan: &Plan, sources: &SourceMap) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "plan `{}` from {} ({})", plan.protocol, plan.source, plan.format);
    if !plan.params.is_empty() {
        let params: Vec<String> = plan.params.iter().map(|p| format!("{} = {}", p.name, value_text(&p.value))).collect();
        let _ = writeln!(out, "parameters: {}", params.join(", "));
    }
    let count = plan.walk().len();
    let _ = writeln!(out, "{count} steps\n");
    steps(&plan.steps, 0, sources, &mut out);
    out
}

fn steps(list: &[Step], depth: usize, sources: &SourceMap, out: &mut String) {
    for step in list {
        let text = source_line(step, sources);
        // What it uses, then what it only reads.
        let (read, used): (Vec<&Resource>, Vec<&Resource>) = step.resources.iter().partition(|r| step.reads.contains(r));
        let mut resources: Vec<String> = used.into_iter().filter_map(resource_text).collect();
        resources.extend(read.into_iter().filter_map(resource_text).map(|r| format!("reads {r}")));
        if step.barrier {
            resources.insert(0, "alone".to_string());
        }
        let head = format!("{:>4}  {}{}", step.id, "  ".repeat(depth), text);
        if resources.is_empty() {
            let _ = writeln!(out, "{head}");
        } else {
            let _ = writeln!(out, "{head:<72} [{}]", resources.join(", "));
        }
        for body in step.kind.bodies() {
            steps(body, depth + 1, sources, out);
        }
        if let Some(handler) = &step.on_failure {
            if let Some(recover) = &handler.recover {
                let _ = writeln!(out, "      {}recover:", "  ".repeat(depth + 1));
                steps(recover, depth + 2, sources, out);
            }
        }
    }
}

/// The first line of the step's source, trimmed.
fn source_line(step: &Step, sources: &SourceMap) -> String {
    let text = sources
        .find(&step.location.file)
        .and_then(|id| sources.get(id))
        .and_then(|f| f.text.get(step.span.0 as usize..step.span.1 as usize))
        .unwrap_or("");
    let first = text.lines().next().unwrap_or("").trim_end_matches('{').trim();
    first.to_string()
}

fn resource_text(resource: &Resource) -> Option<String> {
    Some(match resource {
        Resource::Arm(a) => format!("arm {a}"),
        Resource::Base(b) => format!("base {b}"),
        Resource::Camera(c) => format!("camera {c}"),
        Resource::Scanner(s) => format!("scanner {s}"),
        Resource::Station(StationRef::Name(s)) => format!("station {s}"),
        Resource::Station(StationRef::Var(v)) => format!("station ${v}"),
        Resource::Frames(s) => format!("frames of {s}"),
        Resource::Zone(z) => format!("zone {z}"),
        Resource::Var(_) => return None,
    })
}

fn value_text(value: &PlanValue) -> String {
    match value {
        PlanValue::Bool { value } => value.to_string(),
        PlanValue::Text { value } => format!("\"{value}\""),
        PlanValue::Count { value } => value.to_string(),
        PlanValue::Number { value } => value.to_string(),
        PlanValue::Quantity { value, unit } => format!("{value} {unit}"),
        other => format!("{other:?}"),
    }
}
