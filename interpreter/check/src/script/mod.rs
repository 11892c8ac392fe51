//! Script functions: typed signatures in the language, bodies in Rhai.
//!
//! `script fn bin_for(label: text) -> text { ... }` and `use "rules.rhai" { fn ... }` declare
//! them. The checker compiles every body while it checks ([`compile`]): a Rhai syntax error or a
//! call to a function that does not exist is a diagnostic at its line and column in the `.lab`
//! (or `.rhai`) file, and calls are typed from the signatures. Calls whose arguments are known at
//! check time run then, under the same limits as at run time but for wall time, within a budget of
//! work that does not depend on the machine ([`ScriptRuntime::call_at_check`]). The plan carries the sources
//! ([`ScriptSet`]); the executor compiles them into a [`ScriptRuntime`] and calls it from
//! expressions.

pub mod bounded;
pub mod compile;
pub mod convert;
pub mod memory;
pub mod sandbox;

use crate::model::{Frame, ScriptLimits};
use crate::types::Ty;
use crate::units::{Dim, UNITS};
use crate::value::RtValue;
use rhai::{Dynamic, Engine, EvalAltResult, AST};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::fmt;
use std::sync::Arc;

/// A type that crosses the script boundary.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ScriptType {
    Text,
    Count,
    Number,
    Bool,
    /// A quantity, by the unit its dimension is shown in (`mm`, `deg`, `s`, ...).
    Quantity {
        unit: String,
    },
    Pose {
        frame: Option<Frame>,
    },
    List {
        item: Box<ScriptType>,
    },
    Map {
        item: Box<ScriptType>,
    },
}

impl ScriptType {
    /// The script type of a language type, if values of it can cross.
    pub fn from_ty(ty: &Ty) -> Option<ScriptType> {
        Some(match ty {
            Ty::Text => ScriptType::Text,
            Ty::Count => ScriptType::Count,
            Ty::Number => ScriptType::Number,
            Ty::Bool => ScriptType::Bool,
            Ty::Quantity(dim) => ScriptType::Quantity { unit: dim.canonical_unit() },
            Ty::Pose(frame) => ScriptType::Pose { frame: frame.clone() },
            Ty::List(item) => ScriptType::List { item: Box::new(ScriptType::from_ty(item)?) },
            Ty::Map(item) => ScriptType::Map { item: Box::new(ScriptType::from_ty(item)?) },
            _ => return None,
        })
    }

    pub fn to_ty(&self) -> Ty {
        match self {
            ScriptType::Text => Ty::Text,
            ScriptType::Count => Ty::Count,
            ScriptType::Number => Ty::Number,
            ScriptType::Bool => Ty::Bool,
            ScriptType::Quantity { unit } => dim_of(unit).map(Ty::Quantity).unwrap_or(Ty::Unknown),
            ScriptType::Pose { frame } => Ty::Pose(frame.clone()),
            ScriptType::List { item } => Ty::List(Box::new(item.to_ty())),
            ScriptType::Map { item } => Ty::Map(Box::new(item.to_ty())),
        }
    }
}

impl fmt::Display for ScriptType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.to_ty())
    }
}

/// The dimension of a canonical unit name.
pub fn dim_of(unit: &str) -> Option<Dim> {
    UNITS.iter().find(|u| u.name == unit).map(|u| u.dim)
}

/// One script function as the plan carries it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct ScriptSig {
    pub name: String,
    pub params: Vec<(String, ScriptType)>,
    pub ret: ScriptType,
    /// The unit its body is in, an index into [`ScriptSet::units`].
    pub unit: usize,
}

/// One piece of Rhai source: the body of a `script fn` wrapped as a Rhai function, or a whole
/// `.rhai` file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct ScriptUnit {
    /// The file it was written in, for messages.
    pub file: String,
    pub source: String,
    /// Where the source's text starts in that file (1-based line and column, in characters),
    /// after `header` generated characters on the source's first line.
    pub line: usize,
    pub column: usize,
    pub header: usize,
}

impl ScriptUnit {
    /// A Rhai position in this unit as a line and column of its file; `None` inside the
    /// generated header.
    pub fn file_position(&self, line: usize, column: usize) -> Option<(usize, usize)> {
        if line <= 1 {
            let within = column.checked_sub(self.header + 1)?;
            Some((self.line, self.column + within))
        } else {
            Some((self.line + line - 1, column.max(1)))
        }
    }
}

/// Every script function of a program, with their sources.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct ScriptSet {
    pub functions: Vec<ScriptSig>,
    pub units: Vec<ScriptUnit>,
}

impl ScriptSet {
    pub fn is_empty(&self) -> bool {
        self.functions.is_empty()
    }

    pub fn function(&self, name: &str) -> Option<&ScriptSig> {
        self.functions.iter().find(|f| f.name == name)
    }
}

/// Why a script function could not be compiled or called. Each message names the function (or
/// the file) and says what went wrong, and where in its source when Rhai says.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ScriptError {
    /// A source that does not compile (which the checker would have refused), at `FILE:LINE:COL`.
    #[error("script at {at} does not compile: {message}")]
    Compile { at: String, message: String },
    #[error("no script function `{0}`")]
    Unknown(String),
    #[error("script `{name}` takes {expected} arguments, got {given}")]
    Arity { name: String, expected: usize, given: usize },
    #[error("script `{name}`, argument `{param}`: {error}")]
    Argument { name: String, param: String, error: convert::ToScriptError },
    /// The call stopped with an error; `detail` is `" at FILE:LINE:COL: MESSAGE"`.
    #[error("script `{name}` failed{detail}")]
    Failed { name: String, detail: String },
    #[error("script `{name}` returned {found}, but its signature says {expected}")]
    Returned { name: String, found: convert::FromScriptError, expected: ScriptType },
    /// A run's call that ended without a value and without an error of its own.
    #[error("script `{0}` was abandoned")]
    Abandoned(String),
}

/// Script functions compiled and ready to call.
pub struct ScriptRuntime {
    engine: Engine,
    ast: AST,
    set: ScriptSet,
    limits: ScriptLimits,
    /// Which unit defines each Rhai function (signatures' and helpers alike), for positions.
    defined_in: HashMap<String, usize>,
    shared: Arc<sandbox::Shared>,
}

impl fmt::Debug for ScriptRuntime {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("ScriptRuntime").field("functions", &self.set.functions.len()).finish()
    }
}

impl ScriptRuntime {
    /// Compiles the set. Fails only on sources the checker would have refused.
    pub fn new(set: &ScriptSet, limits: &ScriptLimits, seed: u64) -> Result<ScriptRuntime, ScriptError> {
        let (engine, shared) = sandbox::engine(limits, seed);
        let mut ast = AST::empty();
        let mut defined_in = HashMap::new();
        for (index, unit) in set.units.iter().enumerate() {
            let compiled = engine.compile(&unit.source).map_err(|e| {
                let (line, column) = (e.1.line().unwrap_or(1), e.1.position().unwrap_or(1));
                let at = unit.file_position(line, column).map(|(l, c)| format!("{}:{l}:{c}", unit.file)).unwrap_or(unit.file.clone());
                ScriptError::Compile { at, message: e.0.to_string() }
            })?;
            for f in compiled.iter_functions() {
                defined_in.insert(f.name.to_string(), index);
            }
            ast = ast.merge(&compiled);
        }
        Ok(ScriptRuntime { engine, ast, set: set.clone(), limits: *limits, defined_in, shared })
    }

    pub fn set(&self) -> &ScriptSet {
        &self.set
    }

    /// What scripts printed since the last call to this.
    pub fn take_printed(&self) -> Vec<String> {
        std::mem::take(&mut *self.shared.printed.lock().unwrap_or_else(|p| p.into_inner()))
    }

    /// The lab's limits every call runs under (`time_ms` is the runtime's to measure).
    pub fn limits(&self) -> &ScriptLimits {
        &self.limits
    }

    /// Calls a script function, as a run does: under the lab's limits, and stopped once
    /// `expired` says its time is up (the runtime's clock: this crate has none). Arguments and
    /// the result are checked against its signature; an error says which function, what went
    /// wrong and where in its source.
    pub fn call(&self, name: &str, args: &[RtValue], expired: sandbox::Expired) -> Result<RtValue, ScriptError> {
        let bounds = sandbox::Bounds { expired: Some(expired), budget: None };
        match self.call_with(name, args, bounds) {
            Ok(value) => Ok(value),
            Err(CallFailure::Other(error)) => Err(error),
            Err(CallFailure::OverBudget) => Err(ScriptError::Abandoned(name.to_string())),
        }
    }

    /// Calls a script function as the checker does: under the lab's limits but for wall time,
    /// and within `budget` operations of work (Rhai's operations plus what builtins do over whole
    /// strings, arrays and maps, see [`bounded::Sizes::work`]). `None` when the budget ran out
    /// first, which says nothing about the script; the answer is the same on any machine.
    pub fn call_at_check(&self, name: &str, args: &[RtValue], budget: u64) -> Option<Result<RtValue, ScriptError>> {
        match self.call_with(name, args, sandbox::Bounds { expired: None, budget: Some(budget) }) {
            Ok(value) => Some(Ok(value)),
            Err(CallFailure::Other(error)) => Some(Err(error)),
            Err(CallFailure::OverBudget) => None,
        }
    }

    fn call_with(&self, name: &str, args: &[RtValue], bounds: sandbox::Bounds) -> Result<RtValue, CallFailure> {
        let sig = self.set.function(name).ok_or_else(|| ScriptError::Unknown(name.to_string()))?;
        if args.len() != sig.params.len() {
            return Err(ScriptError::Arity { name: name.to_string(), expected: sig.params.len(), given: args.len() }.into());
        }
        let mut values = Vec::with_capacity(args.len());
        for (arg, (param, ty)) in args.iter().zip(&sig.params) {
            values.push(convert::to_script(arg, ty).map_err(|error| ScriptError::Argument {
                name: name.to_string(),
                param: param.clone(),
                error,
            })?);
        }
        let options = rhai::CallFnOptions::new().eval_ast(false).rewind_scope(true);
        let result = sandbox::within(&self.limits, bounds, || {
            let value = self.engine.call_fn_with_options::<Dynamic>(options, &mut rhai::Scope::new(), &self.ast, name, values)?;
            // What the function returns is measured too: Rhai's own index and property
            // assignments can grow a map it holds without any builtin seeing it.
            bounded::within_limits(bounded::measure(&value), &self.limits)?;
            Ok(value)
        });
        let value = result.map_err(|e: Box<EvalAltResult>| {
            if matches!(innermost(&e), EvalAltResult::ErrorTerminated(v, _) if v.to_string() == sandbox::BUDGET_UP) {
                CallFailure::OverBudget
            } else {
                CallFailure::Other(ScriptError::Failed { name: name.to_string(), detail: self.explain(name, &e) })
            }
        })?;
        Ok(convert::from_script(value, &sig.ret).map_err(|found| ScriptError::Returned {
            name: name.to_string(),
            found,
            expected: sig.ret.clone(),
        })?)
    }

    /// `" at FILE:LINE:COL: MESSAGE"` for a Rhai error, the position mapped to the source file.
    fn explain(&self, name: &str, error: &EvalAltResult) -> String {
        let mut function = name.to_string();
        let mut error = error;
        while let EvalAltResult::ErrorInFunctionCall(inner_name, _, inner, _) = error {
            function = inner_name.clone();
            error = inner;
        }
        let position = error.position();
        let at = self
            .defined_in
            .get(&function)
            .and_then(|&u| self.set.units.get(u))
            .and_then(|unit| {
                let (line, column) = unit.file_position(position.line()?, position.position().unwrap_or(1))?;
                Some(format!(" at {}:{line}:{column}", unit.file))
            })
            .unwrap_or_default();
        format!("{at}: {}", self.message(error))
    }

    /// A Rhai error in the language's words: a limit is named with its number and its field.
    fn message(&self, error: &EvalAltResult) -> String {
        let limits = &self.limits;
        let limit = |what: String, field: &str| format!("{what}, the limit (`{field}` in the lab's `scripts` block)");
        match error {
            EvalAltResult::ErrorTooManyOperations(_) => {
                limit(format!("it ran more than {} operations", thousands(limits.operations)), "operations")
            }
            EvalAltResult::ErrorTerminated(value, _) if value.to_string() == sandbox::TIME_UP => {
                limit(format!("it ran longer than {} s", crate::units::format_float(limits.time_ms as f64 / 1000.0)), "time")
            }
            EvalAltResult::ErrorTerminated(value, _) if value.to_string() == sandbox::MEMORY_UP => {
                limit(format!("it used more than {} MiB of memory", thousands(limits.memory_mb)), "memory_mb")
            }
            EvalAltResult::ErrorStackOverflow(_) => {
                limit(format!("it nested calls deeper than {}", thousands(limits.call_depth as u64)), "call_depth")
            }
            EvalAltResult::ErrorDataTooLarge(what, _) if what == bounded::NESTED_TOO_DEEP => format!(
                "it nested arrays and maps more than {} deep, the most a script may (Rhai handles nested values by recursion)",
                bounded::MAX_NESTING
            ),
            // Rhai's own words: "Length of string", "Size of array/BLOB", "Size of object map".
            EvalAltResult::ErrorDataTooLarge(what, _) if what.contains("string") => {
                limit(format!("it made a string longer than {} bytes", thousands(limits.string_size as u64)), "string_size")
            }
            EvalAltResult::ErrorDataTooLarge(what, _) if what.contains("array") => {
                limit(format!("it made an array larger than {} elements", thousands(limits.array_size as u64)), "array_size")
            }
            EvalAltResult::ErrorDataTooLarge(_, _) => {
                limit(format!("it made a map larger than {} entries", thousands(limits.map_size as u64)), "map_size")
            }
            EvalAltResult::ErrorRuntime(value, _) => value.to_string(),
            other => {
                // Without the position Rhai appends, which is relative to the generated source.
                let text = other.to_string();
                match text.rfind(" (line ") {
                    Some(cut) => text[..cut].to_string(),
                    None => text,
                }
            }
        }
    }
}

/// `1234567` as `1,234,567`.
pub fn thousands(n: u64) -> String {
    let digits = n.to_string();
    let mut out = String::with_capacity(digits.len() + digits.len() / 3);
    for (i, digit) in digits.chars().enumerate() {
        if i > 0 && (digits.len() - i) % 3 == 0 {
            out.push(',');
        }
        out.push(digit);
    }
    out
}

/// Why a call produced no value: the checker's budget ran out, or anything else.
enum CallFailure {
    OverBudget,
    Other(ScriptError),
}

impl From<ScriptError> for CallFailure {
    fn from(error: ScriptError) -> CallFailure {
        CallFailure::Other(error)
    }
}

/// The error inside any nesting of function-call errors.
fn innermost(error: &EvalAltResult) -> &EvalAltResult {
    let mut error = error;
    while let EvalAltResult::ErrorInFunctionCall(_, _, inner, _) = error {
        error = inner;
    }
    error
}

/// A value a script returned, as a constant of the checker, when it has that form (maps do not).
pub fn constant(value: &RtValue) -> Option<crate::types::Value> {
    use crate::types::Value;
    use crate::units::{Num, Quantity, Ratio};
    Some(match value {
        RtValue::Bool(b) => Value::Bool(*b),
        RtValue::Text(t) => Value::Text(t.clone()),
        RtValue::Count(n) => Value::Num(Num::Exact(Ratio::integer(i128::from(*n)))),
        RtValue::Number(x) => Value::Num(Num::Float(*x)),
        RtValue::Quantity { value, dim } => Value::Quantity(Quantity { value: Num::Float(*value), dim: *dim }),
        RtValue::Pose(p) => Value::Pose(crate::model::Pose::from_isometry(&p.pose, p.frame.clone())),
        RtValue::List(items) => Value::List(items.iter().map(constant).collect::<Option<Vec<_>>>()?),
        _ => return None,
    })
}
