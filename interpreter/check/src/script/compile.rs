//! Checking script functions: their signatures, their Rhai sources, the calls inside them.
//!
//! Runs once per check, after the lab (whose `scripts` block sets the limits and whose frames
//! signatures may name). Every problem is a diagnostic in the file the Rhai text is in, at the
//! line and column Rhai reports, mapped through the generated header of an inline body.

use super::sandbox::{self, KEYWORD_FUNCTIONS};
use super::{ScriptError, ScriptRuntime, ScriptSet, ScriptSig, ScriptType, ScriptUnit};
use crate::check::Checker;
use crate::loader::Loaded;
use crate::model;
use crate::source::SourceMap;
use crate::symbols::Symbols;
use crate::types::Ty;
use crate::value::RtValue;
use labflow_grammar::{did_you_mean, Diagnostic, FileId, Severity, Span};
use rhai::ASTNode;
use rhai::{Engine, Expr, Position, Stmt, AST};
use std::collections::{BTreeSet, HashMap, HashSet};
use std::sync::{Arc, Mutex};

/// A script function as the checker sees it.
#[derive(Clone, Debug)]
pub struct Signature {
    pub params: Vec<(String, Ty)>,
    pub ret: Ty,
    /// The function's name where it is declared.
    pub span: Span,
    pub doc: Option<String>,
}

impl Signature {
    /// `fn bin_for(label: text) -> text`, for editors.
    pub fn display(&self, name: &str) -> String {
        let params: Vec<String> = self.params.iter().map(|(n, t)| format!("{n}: {t}")).collect();
        format!("script fn {name}({}) -> {}", params.join(", "), self.ret)
    }
}

/// The most work one call may take when the checker runs it, in operations: Rhai's own, plus one
/// for every element or entry, and every 64 bytes of text, that a builtin builds or a variable
/// holds when the script reads it ([`super::bounded::Sizes::work`]). A count, not a time, so that the checker gives the
/// same answer on any machine; on a slow two-core machine it stays well under half a second.
pub const CHECK_BUDGET: u64 = 100_000;

/// The program's script functions after checking.
#[derive(Debug, Default)]
pub struct Scripts {
    pub set: ScriptSet,
    pub signatures: HashMap<String, Signature>,
    /// Ready to call when every source compiled.
    pub runtime: Option<Arc<ScriptRuntime>>,
    /// Functions that call `random()`, directly or not: never run at check time.
    pub impure: HashSet<String>,
    /// Results of calls run at check time, by function and arguments (`None`: abandoned).
    cache: Mutex<HashMap<String, Option<Result<RtValue, ScriptError>>>>,
}

impl Scripts {
    pub fn is_empty(&self) -> bool {
        self.signatures.is_empty()
    }

    /// Runs a call at check time, if the function is pure and everything compiled; the result
    /// is remembered, since the checker may evaluate one call many times.
    pub fn run_constant(&self, name: &str, args: &[RtValue]) -> Option<Result<RtValue, ScriptError>> {
        if self.impure.contains(name) {
            return None;
        }
        let runtime = self.runtime.as_ref()?;
        let key = format!("{name}({})", args.iter().map(|a| format!("{a:?}")).collect::<Vec<_>>().join(","));
        if let Some(hit) = self.cache.lock().unwrap_or_else(|p| p.into_inner()).get(&key) {
            return hit.clone();
        }
        // The checker runs on every edit in the language server; a call that needs more work than
        // this is left to the run (which applies the lab's own limits, wall time included).
        let result = runtime.call_at_check(name, args, CHECK_BUDGET);
        runtime.take_printed();
        self.cache.lock().unwrap_or_else(|p| p.into_inner()).insert(key, result.clone());
        result
    }
}

/// Checks every script function and compiles them.
pub fn compile(loaded: &Loaded, symbols: &Symbols, lab: &model::Lab, diagnostics: &mut Vec<Diagnostic>) -> Scripts {
    let mut scripts = Scripts::default();
    if symbols.scripts.is_empty() {
        return scripts;
    }
    let sources = &loaded.sources;
    let errors_before = count_errors(diagnostics);
    let (engine, _) = sandbox::engine(&lab.script_limits, 0);

    // Signatures.
    let mut file_units: HashMap<usize, usize> = HashMap::new();
    let mut unit_files: Vec<(FileId, usize)> = Vec::new();
    for item in &symbols.scripts {
        let def = &item.def;
        let mut checker = Checker::new(lab, symbols, item.module, 0);
        let mut params = Vec::new();
        let mut script_params = Vec::new();
        for param in &def.params {
            let ty = checker.type_expr(&param.ty).unwrap_or(Ty::Unknown);
            if let Some(st) = script_type(&ty, param.ty.span, &mut checker.diagnostics) {
                script_params.push((param.name.name.clone(), st));
            }
            params.push((param.name.name.clone(), ty));
        }
        let ret = checker.type_expr(&def.ret).unwrap_or(Ty::Unknown);
        let script_ret = script_type(&ret, def.ret.span, &mut checker.diagnostics);
        diagnostics.append(&mut checker.diagnostics);
        scripts.signatures.insert(def.name.name.clone(), Signature { params, ret, span: def.name.span, doc: def.doc.clone() });

        let unit = match (&def.body, item.file) {
            (Some(body), _) => {
                let file = body.span.file;
                let names: Vec<&str> = def.params.iter().map(|p| p.name.name.as_str()).collect();
                let header = format!("fn {}({}) {{", def.name.name, names.join(", "));
                let Some(source_file) = sources.get(file) else { continue };
                let (line, column) = source_file.line_col(body.span.start as usize);
                scripts.set.units.push(ScriptUnit {
                    file: source_file.name.clone(),
                    source: format!("{header}{}}}", body.text),
                    line: line + 1,
                    column: column + 1,
                    header: header.chars().count(),
                });
                unit_files.push((file, body.span.start as usize));
                scripts.set.units.len() - 1
            }
            (None, Some(index)) => match file_units.get(&index) {
                Some(&unit) => unit,
                None => {
                    let Some(script) = loaded.scripts.get(index) else { continue };
                    let Some(source_file) = sources.get(script.file) else { continue };
                    scripts.set.units.push(ScriptUnit {
                        file: source_file.name.clone(),
                        source: source_file.text.clone(),
                        line: 1,
                        column: 1,
                        header: 0,
                    });
                    unit_files.push((script.file, 0));
                    file_units.insert(index, scripts.set.units.len() - 1);
                    scripts.set.units.len() - 1
                }
            },
            // A signature whose file could not be read: the loader said so.
            (None, None) => continue,
        };
        if let (Some(ret), true) = (script_ret, script_params.len() == def.params.len()) {
            scripts.set.functions.push(ScriptSig { name: def.name.name.clone(), params: script_params, ret, unit });
        }
    }

    // Sources.
    let natives = native_functions(&engine);
    let mut asts: Vec<Option<AST>> = Vec::new();
    for (index, unit) in scripts.set.units.iter().enumerate() {
        let (file, _) = unit_files[index];
        match engine.compile(&unit.source) {
            Ok(ast) => asts.push(Some(ast)),
            Err(error) => {
                let span = span_at(sources, file, unit, error.1, 1).unwrap_or_else(|| header_span(symbols, index, &scripts.set));
                diagnostics.push(Diagnostic::error("E0801", format!("Rhai syntax error: {}", error.0), span, "here"));
                asts.push(None);
            }
        }
    }
    let mut script_fns: HashMap<String, BTreeSet<usize>> = HashMap::new();
    for ast in asts.iter().flatten() {
        for f in ast.iter_functions() {
            script_fns.entry(f.name.to_string()).or_default().insert(f.params.len());
        }
    }

    // Functions a Rhai file is said to define.
    for item in &symbols.scripts {
        let (None, Some(index)) = (&item.def.body, item.file) else { continue };
        let Some(&unit) = file_units.get(&index) else { continue };
        let Some(ast) = &asts[unit] else { continue };
        let def = &item.def;
        let found: Vec<usize> = ast.iter_functions().filter(|f| f.name == def.name.name).map(|f| f.params.len()).collect();
        if found.contains(&def.params.len()) {
            continue;
        }
        let file = &scripts.set.units[unit].file;
        let mut d = if found.is_empty() {
            Diagnostic::error("E0803", format!("`{file}` defines no function `{}`", def.name.name), def.name.span, "not in the file")
        } else {
            Diagnostic::error(
                "E0803",
                format!(
                    "`{}` in `{file}` takes {} parameter{}, the signature {}",
                    def.name.name,
                    found[0],
                    if found[0] == 1 { "" } else { "s" },
                    def.params.len()
                ),
                def.name.span,
                "another number of parameters",
            )
        };
        let defined: Vec<String> = ast.iter_functions().map(|f| f.name.to_string()).collect();
        if let Some(near) = did_you_mean(&def.name.name, defined.iter().map(String::as_str)) {
            d = d.with_hint(format!("did you mean `{near}`?"));
        } else if !defined.is_empty() {
            d = d.with_hint(format!("it defines {}", defined.join(", ")));
        }
        diagnostics.push(d);
    }

    // Calls inside the bodies.
    let mut calls_of: HashMap<String, HashSet<String>> = HashMap::new();
    for (index, ast) in asts.iter().enumerate() {
        let Some(ast) = ast else { continue };
        let unit = &scripts.set.units[index];
        let (file, _) = unit_files[index];
        let mut locals: HashSet<String> = HashSet::new();
        for f in ast.iter_functions() {
            locals.extend(f.params.iter().map(|p| p.to_string()));
        }
        let calls = calls_in(ast, &mut locals);
        for call in &calls {
            if locals.contains(&call.name) || KEYWORD_FUNCTIONS.contains(&call.name.as_str()) {
                continue;
            }
            let script = script_fns.get(&call.name);
            let native = natives.get(&call.name);
            let arity_ok = |set: Option<&BTreeSet<usize>>, n: usize| set.is_some_and(|s| s.contains(&n));
            let ok = if call.method {
                arity_ok(native, call.args + 1) || arity_ok(script, call.args) || arity_ok(script, call.args + 1)
            } else {
                arity_ok(native, call.args) || arity_ok(script, call.args)
            };
            if ok {
                continue;
            }
            let span =
                span_at(sources, file, unit, call.position, call.name.len()).unwrap_or_else(|| header_span(symbols, index, &scripts.set));
            let d = match (native.or(script), call.method) {
                (Some(arities), method) => {
                    let shown: Vec<String> =
                        arities.iter().map(|n| if method && native.is_some() { n.saturating_sub(1) } else { *n }.to_string()).collect();
                    Diagnostic::error(
                        "E0802",
                        format!("`{}` does not take {} argument{}", call.name, call.args, if call.args == 1 { "" } else { "s" }),
                        span,
                        "wrong number of arguments",
                    )
                    .with_hint(format!("it takes {}", shown.join(" or ")))
                }
                (None, _) if refused(&call.name).is_some() => {
                    Diagnostic::error("E0802", format!("`{}` is not available in scripts", call.name), span, "not available")
                        .with_hint(refused(&call.name).unwrap_or_default())
                }
                (None, _) => {
                    let mut d = Diagnostic::error("E0802", format!("unknown function `{}` in a script", call.name), span, "not a function");
                    let candidates =
                        natives.keys().chain(script_fns.keys()).filter(|n| n.chars().next().is_some_and(|c| c.is_alphabetic()));
                    if let Some(near) = did_you_mean(&call.name, candidates.map(String::as_str)) {
                        d = d.with_hint(format!("did you mean `{near}`?"));
                    }
                    d
                }
            };
            diagnostics.push(d);
        }
        // Who calls whom, for purity.
        for f in ast.iter_functions() {
            let name = f.name.to_string();
            let arity = f.params.len();
            let only = ast.clone_functions_only_filtered(|_, _, _, n, a| n == name && a == arity);
            let mut ignored = HashSet::new();
            let called = calls_in(&only, &mut ignored).into_iter().map(|c| c.name).collect::<HashSet<_>>();
            calls_of.entry(name).or_default().extend(called);
        }
    }
    scripts.impure = impure(&calls_of);

    if count_errors(diagnostics) == errors_before {
        match ScriptRuntime::new(&scripts.set, &lab.script_limits, 0) {
            Ok(runtime) => scripts.runtime = Some(Arc::new(runtime)),
            Err(error) => {
                let span = symbols.scripts.first().map(|s| s.def.name.span).unwrap_or_default();
                diagnostics.push(Diagnostic::error("E0801", error.to_string(), span, "does not compile"));
            }
        }
    }
    scripts
}

fn count_errors(diagnostics: &[Diagnostic]) -> usize {
    diagnostics.iter().filter(|d| d.severity == Severity::Error).count()
}

fn script_type(ty: &Ty, span: Span, diagnostics: &mut Vec<Diagnostic>) -> Option<ScriptType> {
    if ty.is_unknown() {
        return None;
    }
    let converted = ScriptType::from_ty(ty);
    if converted.is_none() {
        diagnostics.push(Diagnostic::error("E0206", format!("a {ty} cannot cross into a script"), span, "not a script type").with_hint(
            "script functions take and return text, count, number, bool, quantities (length, angle, ...), pose, list<T> and map<T>",
        ));
    }
    converted
}

/// The span of `len` characters at a Rhai position in a unit, in the file the unit is in.
fn span_at(sources: &SourceMap, file: FileId, unit: &ScriptUnit, position: Position, len: usize) -> Option<Span> {
    let (line, column) = unit.file_position(position.line()?, position.position().unwrap_or(1))?;
    let source = sources.get(file)?;
    let start = source.offset(line - 1, column - 1);
    let end = source.offset(line - 1, column - 1 + len.max(1));
    Some(Span::new(file, start, end.max(start)))
}

/// Where to report a problem inside the generated header of a unit: the function's name.
fn header_span(symbols: &Symbols, unit: usize, set: &ScriptSet) -> Span {
    set.functions
        .iter()
        .find(|f| f.unit == unit)
        .and_then(|f| symbols.script(&f.name))
        .or_else(|| symbols.scripts.first())
        .map(|s| s.def.name.span)
        .unwrap_or_default()
}

struct Call {
    name: String,
    args: usize,
    position: Position,
    method: bool,
}

/// Every named call in a syntax tree; `locals` gains the variables it declares.
fn calls_in(ast: &AST, locals: &mut HashSet<String>) -> Vec<Call> {
    let mut calls = Vec::new();
    ast.walk(&mut |path: &[ASTNode]| {
        let Some(node) = path.last() else { return true };
        let (call, position, method) = match node {
            ASTNode::Expr(Expr::FnCall(call, position)) | ASTNode::Stmt(Stmt::FnCall(call, position)) => (call, *position, false),
            ASTNode::Expr(Expr::MethodCall(call, position)) => (call, *position, true),
            ASTNode::Stmt(Stmt::Var(var, ..)) => {
                locals.insert(var.0.name.to_string());
                return true;
            }
            _ => return true,
        };
        let name = call.name.to_string();
        if call.is_operator_call() || !name.chars().next().is_some_and(|c| c.is_alphabetic() || c == '_') {
            return true;
        }
        calls.push(Call { name, args: call.args.len(), position, method });
        true
    });
    calls
}

/// Why a builtin a script may not call is refused, if it is one.
fn refused(name: &str) -> Option<&'static str> {
    super::bounded::REFUSED.iter().find(|(n, _)| *n == name).map(|(_, why)| *why)
}

/// The functions the engine has, by name, with the numbers of parameters they take (the refused
/// ones left out).
fn native_functions(engine: &Engine) -> HashMap<String, BTreeSet<usize>> {
    let mut out: HashMap<String, BTreeSet<usize>> = HashMap::new();
    for signature in engine.gen_fn_signatures(true) {
        let Some(open) = signature.find('(') else { continue };
        let name = signature[..open].trim().trim_start_matches("fn ").to_string();
        if refused(&name).is_some() {
            continue;
        }
        let rest = &signature[open + 1..];
        let mut depth = 0i32;
        let mut count = 0usize;
        let mut any = false;
        for c in rest.chars() {
            match c {
                '(' | '<' | '[' => depth += 1,
                ')' | '>' | ']' if depth > 0 => depth -= 1,
                ')' => break,
                ',' if depth == 0 => count += 1,
                c if !c.is_whitespace() => any = true,
                _ => {}
            }
        }
        let arity = if any { count + 1 } else { 0 };
        out.entry(name).or_default().insert(arity);
    }
    out
}

/// Functions that reach `random()`, or may: a function pointer (`Fn("ran" + "dom")`) can name any
/// function, so whatever makes or calls one is impure too.
fn impure(calls_of: &HashMap<String, HashSet<String>>) -> HashSet<String> {
    const DYNAMIC: [&str; 4] = ["random", "Fn", "call", "curry"];
    let mut impure: HashSet<String> =
        calls_of.iter().filter(|(_, c)| DYNAMIC.iter().any(|d| c.contains(*d))).map(|(n, _)| n.clone()).collect();
    loop {
        let before = impure.len();
        for (name, calls) in calls_of {
            if !impure.contains(name) && calls.iter().any(|c| impure.contains(c)) {
                impure.insert(name.clone());
            }
        }
        if impure.len() == before {
            return impure;
        }
    }
}
