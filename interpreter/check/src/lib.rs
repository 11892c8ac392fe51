//! Resolution, checking and planning of Lab programs: the pure half of the interpreter (no
//! async runtime, no threads, no clock, no signals; the runtime crate runs what this one plans).
//!
//! The pipeline is `text → Loaded → Checked → Plan`:
//! [`loader::load`] parses the root file and everything it imports; [`check`] resolves names,
//! checks the lab and every protocol and collects all diagnostics; [`Checked::plan`] compiles one
//! protocol of a clean program to a [`plan::Plan`]. Nothing here does I/O except through the
//! [`loader::FileSystem`] the caller passes, and nothing here renders diagnostics.

pub mod bounds;
pub mod check;
pub mod claims;
pub mod codes;
pub mod eval;
pub mod frames;
pub mod generate;
pub mod lab;
pub mod loader;
pub mod lower;
pub mod motion;
pub mod plan;
pub mod reference;
pub mod schema;
pub mod script;
pub mod source;
pub mod stdlib;
pub mod symbols;
pub mod typed;
pub mod types;
pub mod units;
pub mod value;

use labflow_grammar::{Diagnostic, FileId, Severity};
use loader::{FileSystem, Loaded};
use plan::{Plan, PlanError};
use source::SourceMap;
use std::collections::HashMap;
use std::path::Path;
use symbols::{Reference, Symbols};

pub use labflow_cell as cell;
pub use labflow_cell::model;
pub use labflow_grammar as grammar;

/// A program after checking: every diagnostic, and what the checker resolved.
pub struct Checked {
    pub sources: SourceMap,
    pub loaded: Loaded,
    pub symbols: Symbols,
    pub lab: model::Lab,
    /// Sorted by position; each problem once.
    pub diagnostics: Vec<Diagnostic>,
    /// Every use of a name that resolved and its declaration, by position: the typed tree's
    /// names, flattened for find-references when first asked ([`Checked::references`]; the
    /// language server checks on every edit and asks for references far less often).
    references: std::sync::OnceLock<Vec<Reference>>,
    /// What the checker found: every protocol (`symbols.protocols`' order), the tree the plan
    /// is lowered from; every declaration; the imports. Editors read it.
    pub typed: typed::Tree,
    /// Every placement at a station the checker predicted (W0308 warns of those that miss their
    /// station's tolerance), in the order the protocols reach them.
    pub predictions: Vec<check::PlacementPrediction>,
}

impl Checked {
    pub fn errors(&self) -> usize {
        self.diagnostics.iter().filter(|d| d.severity == Severity::Error).count()
    }

    pub fn warnings(&self) -> usize {
        self.diagnostics.iter().filter(|d| d.severity == Severity::Warning).count()
    }

    /// The innermost expression of the typed tree under a byte offset of a file (a protocol's
    /// or a declaration's), with every type it had.
    pub fn type_at(&self, file: FileId, offset: usize) -> Option<(labflow_grammar::Span, Vec<&types::Ty>)> {
        self.typed.expr_at(file, offset).map(|expr| (expr.span, expr.types()))
    }

    /// The name of the typed tree under a byte offset of a file, where it is written, and the
    /// declaration it names.
    pub fn def_at(&self, file: FileId, offset: usize) -> Option<(labflow_grammar::Span, typed::Def)> {
        self.typed.def_at(file, offset)
    }

    /// Every use of a name that resolved and its declaration, by position.
    pub fn references(&self) -> &[Reference] {
        self.references.get_or_init(|| self.typed.references())
    }

    /// The protocols of the root file.
    pub fn protocols(&self) -> Vec<&labflow_grammar::ast::Protocol> {
        self.symbols.protocols.iter().filter(|p| p.module == 0).filter_map(|p| p.protocol(&self.loaded)).collect()
    }

    /// Compiles a protocol of the root file to a plan. `protocol` may be omitted when the file
    /// has one; `params` override defaults, each value written as in the language (`3`, `5 mm`).
    pub fn plan(&self, protocol: Option<&str>, params: &[(String, String)]) -> Result<Plan, PlanError> {
        self.plan_with(protocol, params, false)
    }

    /// As [`Checked::plan`]; with `allow_unchecked`, a program the checker gave up on (`E0003`,
    /// and no other error) is planned all the same, on the user's explicit word.
    pub fn plan_with(&self, protocol: Option<&str>, params: &[(String, String)], allow_unchecked: bool) -> Result<Plan, PlanError> {
        let unchecked_only = self.diagnostics.iter().filter(|d| d.is_error()).all(|d| d.code == "E0003");
        if self.errors() > 0 && !(allow_unchecked && unchecked_only) {
            return Err(if unchecked_only { PlanError::Unchecked } else { PlanError::NotChecked(self.errors()) });
        }
        let candidates = self.protocols();
        let names: Vec<String> = candidates.iter().map(|p| p.name.name.clone()).collect();
        let chosen = match protocol {
            Some(name) => candidates
                .iter()
                .find(|p| p.name.name == name)
                .ok_or_else(|| PlanError::UnknownProtocol { name: name.to_string(), available: names.clone() })?,
            None => match candidates.as_slice() {
                [] => return Err(PlanError::NoProtocol),
                [one] => one,
                _ => return Err(PlanError::Ambiguous(names)),
            },
        };
        let declared: Vec<&str> = chosen.params.iter().map(|p| p.name.name.as_str()).collect();
        for (name, _) in params {
            if !declared.contains(&name.as_str()) {
                return Err(PlanError::UnknownParam { name: name.clone(), available: declared.iter().map(|s| s.to_string()).collect() });
            }
        }
        let mut plan_params = Vec::new();
        let mut values: HashMap<String, types::Typed> = HashMap::new();
        for param in &chosen.params {
            let mut scratch = check::Checker::new(&self.lab, &self.symbols, 0, 0);
            let ty = scratch.type_expr(&param.ty).unwrap_or(types::Ty::Unknown);
            let given = params.iter().rev().find(|(n, _)| *n == param.name.name).map(|(_, v)| v.as_str());
            let typed = match (given, &param.default) {
                (Some(text), _) => {
                    let expr = labflow_grammar::parse_expression(FileId(u32::MAX), text)
                        .map_err(|d| PlanError::BadParam { name: param.name.name.clone(), message: d.message })?;
                    evaluate_constant(&self.lab, &self.symbols, &expr)
                        .map_err(|e| PlanError::BadParam { name: param.name.name.clone(), message: e.to_string() })?
                }
                (None, Some(default)) => evaluate_constant(&self.lab, &self.symbols, default)
                    .map_err(|e| PlanError::BadParam { name: param.name.name.clone(), message: e.to_string() })?,
                (None, None) => {
                    return Err(PlanError::BadParam {
                        name: param.name.name.clone(),
                        message: format!("it has no default; give it with --param {}=VALUE", param.name.name),
                    })
                }
            };
            if !typed.ty.fits(&ty) {
                return Err(PlanError::BadParam { name: param.name.name.clone(), message: format!("expected a {ty}, got a {}", typed.ty) });
            }
            let value = typed
                .value
                .as_ref()
                .and_then(plan::param_value)
                .ok_or_else(|| PlanError::BadParam { name: param.name.name.clone(), message: ConstantError::NotConstant.to_string() })?;
            plan_params.push(plan::Param { name: param.name.name.clone(), ty: plan::type_name(&ty), value });
            values.insert(param.name.name.clone(), typed);
        }
        // The values a run will have go through the same checks as the source: `--param t=-5s`
        // is refused here as `wait -5 s` would be.
        let same = |p: &&symbols::ProtocolItem| p.protocol(&self.loaded).is_some_and(|p| std::ptr::eq(p, *chosen));
        let module = self.symbols.protocols.iter().find(same).map_or(0, |p| p.module);
        let mut checker = check::Checker::new(&self.lab, &self.symbols, module, check::FUEL);
        checker.protocol_with(chosen, &values);
        let rejected: Vec<Diagnostic> = checker
            .diagnostics
            .into_iter()
            .filter(|d| d.is_error() && !(allow_unchecked && d.code == "E0003"))
            .map(|d| {
                let given: Vec<String> = params.iter().map(|(n, v)| format!("{n}={v}")).collect();
                let with =
                    if given.is_empty() { "with the parameters' defaults".to_string() } else { format!("with {}", given.join(", ")) };
                d.with_label(chosen.name.span, with)
            })
            .collect();
        if !rejected.is_empty() {
            return Err(PlanError::Rejected(rejected));
        }
        let index = self.symbols.protocols.iter().position(|p| same(&p));
        let typed = index.and_then(|i| self.typed.protocols.get(i)).ok_or(PlanError::NoProtocol)?;
        let mut lowering = lower::Lowering::new(&self.lab, &self.symbols, &self.sources, 0).with_params(&plan_params);
        let steps = lowering.protocol(typed);
        let source = self.sources.get(FileId(0)).map(|f| f.name.clone()).unwrap_or_default();
        Ok(Plan {
            format: plan::FORMAT.to_string(),
            protocol: chosen.name.name.clone(),
            source,
            params: plan_params,
            lab: self.lab.clone(),
            steps,
            scripts: self.symbols.compiled_scripts.as_ref().map(|s| s.set.clone()).unwrap_or_default(),
        })
    }
}

/// Why a parameter's value is not a constant of its type.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
enum ConstantError {
    /// The first diagnostic its evaluation reported, in its words.
    #[error("{0}")]
    Invalid(String),
    #[error("the value must be known before the run")]
    NotConstant,
}

/// Evaluates an expression that must be constant (a parameter value).
fn evaluate_constant(lab: &model::Lab, symbols: &Symbols, expr: &labflow_grammar::ast::Expr) -> Result<types::Typed, ConstantError> {
    let mut diagnostics = Vec::new();
    let mut names = lab::LabNames { symbols, module: 0, station: None, nodes: None };
    let typed = eval::Eval { lab, names: &mut names, diagnostics: &mut diagnostics }.expr(expr);
    if let Some(first) = diagnostics.first() {
        return Err(ConstantError::Invalid(first.message.clone()));
    }
    if typed.value.is_none() {
        return Err(ConstantError::NotConstant);
    }
    Ok(typed)
}

/// A protocol run with its parameters' defaults, checked with those values: the errors that only
/// the values show (a negative wait, a reach), each labelled with the default that causes it. A
/// protocol with a parameter that has no default has no such run.
fn check_defaults(
    lab: &model::Lab,
    symbols: &Symbols,
    item: &symbols::ProtocolItem,
    protocol: &labflow_grammar::ast::Protocol,
) -> Vec<Diagnostic> {
    if protocol.params.is_empty() {
        return Vec::new();
    }
    let mut values = HashMap::new();
    for param in &protocol.params {
        let Some(default) = &param.default else { return Vec::new() };
        match evaluate_constant(lab, symbols, default) {
            Ok(typed) => {
                values.insert(param.name.name.clone(), typed);
            }
            Err(_) => return Vec::new(),
        }
    }
    let mut checker = check::Checker::new(lab, symbols, item.module, check::FUEL);
    checker.protocol_with(protocol, &values);
    let spans: Vec<_> = protocol.params.iter().filter_map(|p| p.default.as_ref().map(|d| d.span)).collect();
    checker
        .diagnostics
        .into_iter()
        .filter(|d| d.is_error() && d.code != "E0003")
        .map(|d| spans.iter().fold(d, |d, span| d.with_label(*span, "with this default")))
        .collect()
}

/// Checks a program whose root file has already been read.
pub fn check(root_name: &str, root_text: &str, root_path: Option<&Path>, fs: &dyn FileSystem) -> Checked {
    let loaded = loader::load(root_name, root_text, root_path, fs);
    check_loaded(loaded)
}

/// Checks a program whose root file is already parsed (see [`loader::load_with_tree`]).
pub fn check_tree(root_name: &str, root_text: &str, root_path: Option<&Path>, fs: &dyn FileSystem, tree: grammar::ast::Module) -> Checked {
    check_loaded(loader::load_with_tree(root_name, root_text, root_path, fs, Some(tree)))
}

/// As [`check_tree`] (or [`check`], without a tree), running the check's independent parts
/// through `join`.
pub fn check_tree_with(
    root_name: &str,
    root_text: &str,
    root_path: Option<&Path>,
    fs: &dyn FileSystem,
    tree: Option<grammar::ast::Module>,
    join: &impl Join,
) -> Checked {
    check_loaded_with(loader::load_with_tree(root_name, root_text, root_path, fs, tree), join)
}

/// Reads and checks a file. Fails only when the root file cannot be read.
pub fn check_file(path: &Path, fs: &dyn FileSystem) -> std::io::Result<Checked> {
    let text = fs.read(path)?;
    Ok(check(&path.display().to_string(), &text, Some(path), fs))
}

pub fn check_loaded(loaded: Loaded) -> Checked {
    check_loaded_with(loaded, &InOrder)
}

/// Runs two independent parts of a check, at once where the caller can: the checker starts no
/// thread of its own (it stays pure); the language server lends it one ([`check_tree_with`]).
pub trait Join {
    fn join<A: Send, B: Send>(&self, a: impl FnOnce() -> A + Send, b: impl FnOnce() -> B + Send) -> (A, B);
}

/// One part after the other.
pub struct InOrder;

impl Join for InOrder {
    fn join<A: Send, B: Send>(&self, a: impl FnOnce() -> A + Send, b: impl FnOnce() -> B + Send) -> (A, B) {
        (a(), b())
    }
}

/// As [`check_loaded`], running its independent parts through `join`.
pub fn check_loaded_with(loaded: Loaded, join: &impl Join) -> Checked {
    let mut diagnostics = loaded.diagnostics.clone();
    let mut imports = Vec::new();
    let mut symbols = symbols::collect(&loaded, &mut diagnostics, &mut imports);
    let mut nodes = typed::Nodes::default();
    let lab = lab::LabBuilder { symbols: &symbols, diagnostics: &mut diagnostics, nodes: &mut nodes }.build();
    let decls = typed::decls(&symbols, &nodes);
    drop(nodes);
    let scripts = script::compile::compile(&loaded, &symbols, &lab, &mut diagnostics);
    symbols.compiled_scripts = Some(std::sync::Arc::new(scripts));
    // The checks with the parameters' defaults depend on nothing the main checks find, so the
    // two can run at once where the caller lends a thread.
    let (lab_ref, symbols_ref, loaded_ref) = (&lab, &symbols, &loaded);
    let main = || {
        let mut fuel = check::FUEL;
        let mut protocols = Vec::new();
        let mut predictions = Vec::new();
        let mut diagnostics = Vec::new();
        for item in &symbols_ref.protocols {
            let Some(protocol) = item.protocol(loaded_ref) else { continue };
            let mut checker = check::Checker::new(lab_ref, symbols_ref, item.module, fuel);
            checker.record = true;
            checker.predict = true;
            checker.protocol(protocol);
            predictions.append(&mut checker.predictions);
            fuel = checker.fuel_left();
            protocols.push(typed::protocol(protocol, item.module, !checker.gave_up(), &checker.nodes));
            diagnostics.append(&mut checker.diagnostics);
        }
        (protocols, predictions, diagnostics)
    };
    let defaults = || {
        let items = symbols_ref.protocols.iter().filter_map(|item| Some((item, item.protocol(loaded_ref)?)));
        items.flat_map(|(item, protocol)| check_defaults(lab_ref, symbols_ref, item, protocol)).collect::<Vec<_>>()
    };
    let ((protocols, predictions, mut found), mut with_defaults) = join.join(main, defaults);
    diagnostics.append(&mut found);
    diagnostics.append(&mut with_defaults);
    diagnostics.sort_by(|a, b| {
        (a.primary.span.file, a.primary.span.start, a.severity, a.code).cmp(&(
            b.primary.span.file,
            b.primary.span.start,
            b.severity,
            b.code,
        ))
    });
    // One problem at one place is reported once, however often a loop's passes or its elements
    // met it; a placement's prediction is one problem per station, so a loop over stations keeps
    // each station's.
    diagnostics.dedup_by(|a, b| a.code == b.code && a.primary.span == b.primary.span && (a.code != "W0308" || a.message == b.message));
    let typed = typed::Tree { protocols, decls, imports };
    let references = std::sync::OnceLock::new();
    Checked { sources: loaded.sources.clone(), loaded, symbols, lab, diagnostics, references, typed, predictions }
}
