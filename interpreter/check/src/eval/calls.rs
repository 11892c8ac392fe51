//! Calls: the built-in functions (`pose`, `offset`, `aruco`, ...), and script functions, run here
//! when their arguments are known.

use super::*;
use crate::cell::units::{Degrees, Millimetres};

impl Eval<'_> {
    pub(super) fn call(&mut self, callee: &Expr, args: &[Arg], span: Span) -> Typed {
        let ExprKind::Name(function) = &callee.kind else {
            return self.error("E0201", "only named functions can be called", callee.span, "not a function");
        };
        match function.as_str() {
            "pose" | "offset" => {
                let specs = [
                    ("x", Dim::LENGTH),
                    ("y", Dim::LENGTH),
                    ("z", Dim::LENGTH),
                    ("roll", Dim::ANGLE),
                    ("pitch", Dim::ANGLE),
                    ("yaw", Dim::ANGLE),
                ];
                let mut out = [0.0f64; 6];
                let mut known = true;
                let mut seen = [false; 6];
                for arg in args {
                    let typed = self.expr(&arg.value);
                    let Some(name) = &arg.name else {
                        self.diagnostics.push(
                            Diagnostic::error("E0109", format!("`{function}` takes named arguments"), arg.value.span, "name this argument")
                                .with_hint(format!("write e.g. `{function}(x: 10 mm, yaw: 90 deg)`")),
                        );
                        known = false;
                        continue;
                    };
                    let Some(slot) = specs.iter().position(|(n, _)| *n == name.name) else {
                        let mut d = Diagnostic::error(
                            "E0109",
                            format!("`{function}` has no argument `{}`", name.name),
                            name.span,
                            "unknown argument",
                        )
                        .with_hint("its arguments are x, y, z (lengths) and roll, pitch, yaw (angles)");
                        if let Some(near) = did_you_mean(&name.name, specs.iter().map(|(n, _)| *n)) {
                            d = d.with_hint(format!("did you mean `{near}`?"));
                        }
                        self.diagnostics.push(d);
                        known = false;
                        continue;
                    };
                    if seen[slot] {
                        self.diagnostics.push(Diagnostic::error(
                            "E0109",
                            format!("`{}` is given twice", name.name),
                            name.span,
                            "given again",
                        ));
                        continue;
                    }
                    seen[slot] = true;
                    let dim = specs[slot].1;
                    match self.require_quantity(&typed, dim, arg.value.span, &format!("`{}`", name.name)) {
                        Some(Some(v)) => out[slot] = v,
                        Some(None) => known = false,
                        None => known = false,
                    }
                }
                if function == "pose" {
                    let value = known.then(|| {
                        let [x, y, z, roll, pitch, yaw] = out;
                        let (mm, deg) = (Millimetres::new, Degrees::new);
                        Value::Pose(Pose { x: mm(x), y: mm(y), z: mm(z), roll: deg(roll), pitch: deg(pitch), yaw: deg(yaw), frame: None })
                    });
                    Typed { ty: Ty::Pose(None), value }
                } else {
                    Typed { ty: Ty::Offset, value: known.then_some(Value::Offset(out)) }
                }
            }
            "aruco" | "apriltag" => self.marker(function, args, span),
            "iqr" => {
                if args.len() != 1 || args[0].name.as_ref().is_some_and(|n| n.name != "k") {
                    return self.error("E0109", "`iqr` takes one factor, e.g. `iqr(1.5)`", span, "expected one number");
                }
                let typed = self.expr(&args[0].value);
                match (&typed.ty, numeric(&typed.value)) {
                    (Ty::Unknown, _) => Typed::unknown(),
                    (Ty::Count | Ty::Number, Some(k)) if k.to_f64() > 0.0 => Typed::constant(Ty::Filter, Value::Filter(k.to_f64())),
                    (Ty::Count | Ty::Number, Some(_)) => {
                        self.error("E0205", "the IQR factor must be positive", args[0].value.span, "not positive")
                    }
                    (Ty::Count | Ty::Number, None) => Typed::dynamic(Ty::Filter),
                    (other, _) => self.error(
                        "E0201",
                        format!("the IQR factor is a plain number, not a {other}"),
                        args[0].value.span,
                        "expected a number",
                    ),
                }
            }
            other => {
                let scripts = self.names.scripts();
                if let Some(scripts) = &scripts {
                    if let Some(signature) = scripts.signatures.get(other) {
                        self.names.reference(callee.span, signature.span);
                        return self.script_call(other, signature, scripts, args, span);
                    }
                }
                let mut d = Diagnostic::error("E0101", format!("unknown function `{other}`"), callee.span, "not a function");
                let mut functions: Vec<String> = crate::symbols::BUILTIN_FUNCTIONS.iter().map(|f| f.to_string()).collect();
                if let Some(scripts) = &scripts {
                    let mut names: Vec<String> = scripts.signatures.keys().cloned().collect();
                    names.sort();
                    functions.extend(names);
                }
                if other == "enumerate" {
                    // Only a `for` takes it, with a pair of names.
                    d = d.with_hint("`enumerate` belongs to a `for` with two names: `for (i, x) in enumerate(LIST) { ... }`");
                } else if let Some(near) = did_you_mean(other, functions.iter().map(String::as_str)) {
                    d = d.with_hint(format!("did you mean `{near}`?"));
                } else {
                    let (init, last) = functions.split_at(functions.len() - 1);
                    d = d.with_hint(format!("the functions are {} and {}", init.join(", "), last.join("")));
                }
                self.push(d)
            }
        }
    }

    /// A call of a script function: typed from its signature, and run now if its arguments are
    /// known and it does not use `random()`.
    pub(super) fn script_call(&mut self, name: &str, signature: &Signature, scripts: &Scripts, args: &[Arg], span: Span) -> Typed {
        let ret = signature.ret.clone();
        let mut values = Vec::new();
        let mut known = true;
        let mut ok = true;
        for (i, arg) in args.iter().enumerate() {
            let typed = self.expr(&arg.value);
            if let Some(arg_name) = &arg.name {
                self.diagnostics.push(
                    Diagnostic::error("E0109", "script functions take their arguments in order, without names", arg_name.span, "named")
                        .with_hint(format!("write `{}`", signature.display(name).trim_start_matches("script fn "))),
                );
                ok = false;
                continue;
            }
            let Some((param, expected)) = signature.params.get(i) else { continue };
            if !typed.ty.fits(expected) {
                let what = format!("argument `{param}` of `{name}`");
                let d = match (&typed.ty, expected) {
                    (Ty::Count | Ty::Number, Ty::Quantity(d)) => {
                        Diagnostic::error("E0208", format!("{what} is a {} and needs a unit", d.name()), arg.value.span, "no unit")
                            .with_hint(format!("write e.g. `{}`", example_unit(*d)))
                    }
                    (Ty::Quantity(found), Ty::Quantity(want)) => Diagnostic::error(
                        "E0202",
                        format!("{what} must be a {}, not a {}", want.name(), found.name()),
                        arg.value.span,
                        format!("a {}", found.name()),
                    ),
                    (found, want) => {
                        Diagnostic::error("E0201", format!("{what} must be a {want}, not a {found}"), arg.value.span, format!("a {found}"))
                    }
                };
                self.diagnostics.push(d);
                ok = false;
                continue;
            }
            match typed.value.as_ref().and_then(crate::plan::PlanValue::from_value) {
                Some(value) => values.push(crate::value::from_plan(&value)),
                None => known = false,
            }
        }
        if args.len() != signature.params.len() {
            let n = signature.params.len();
            self.diagnostics.push(
                Diagnostic::error(
                    "E0109",
                    format!("`{name}` takes {n} argument{}, not {}", if n == 1 { "" } else { "s" }, args.len()),
                    span,
                    "wrong number of arguments",
                )
                .with_hint(signature.display(name)),
            );
            return Typed::dynamic(ret);
        }
        if !ok || !known {
            return Typed::dynamic(ret);
        }
        match scripts.run_constant(name, &values) {
            Some(Ok(result)) => match crate::script::constant(&result) {
                Some(value) => Typed::constant(ret, value),
                None => Typed::dynamic(ret),
            },
            Some(Err(message)) => {
                self.diagnostics.push(
                    Diagnostic::error("E0804", format!("this call fails when the checker runs it: {message}"), span, "fails")
                        .with_hint("its arguments are known before the run, so the checker ran it with the run's limits"),
                );
                Typed::unknown()
            }
            None => Typed::dynamic(ret),
        }
    }

    pub(super) fn marker(&mut self, family: &str, args: &[Arg], span: Span) -> Typed {
        let mut id = None;
        let mut size = None;
        let mut dict = if family == "apriltag" { Some("36h11".to_string()) } else { None };
        let mut ok = true;
        for arg in args {
            let typed = self.expr(&arg.value);
            let name = arg.name.as_ref().map(|n| n.name.as_str());
            match name {
                Some("id") => match (&typed.ty, numeric(&typed.value).and_then(Num::as_count)) {
                    (Ty::Unknown, _) => ok = false,
                    (_, Some(n)) => id = u32::try_from(n).ok(),
                    _ => {
                        self.error("E0201", "a marker id is a whole number", arg.value.span, "expected a count");
                        ok = false;
                    }
                },
                Some("size") => match self.require_quantity(&typed, Dim::LENGTH, arg.value.span, "the marker size") {
                    Some(Some(v)) if v > 0.0 => {
                        size = match &typed.value {
                            Some(Value::Quantity(q)) => q.to::<labflow_cell::units::Millimetres>(),
                            _ => None,
                        }
                    }
                    Some(Some(_)) => {
                        self.error("E0205", "a marker size must be positive", arg.value.span, "not positive");
                        ok = false;
                    }
                    _ => ok = false,
                },
                Some("dict") => match &typed.value {
                    Some(Value::Text(t)) => dict = Some(t.clone()),
                    _ if typed.ty.is_unknown() => ok = false,
                    _ => {
                        self.error("E0201", "a marker dictionary is a text such as \"4x4_50\"", arg.value.span, "expected text");
                        ok = false;
                    }
                },
                Some(other) => {
                    self.diagnostics.push(
                        Diagnostic::error("E0109", format!("`{family}` has no argument `{other}`"), arg.value.span, "unknown argument")
                            .with_hint("its arguments are id, size and dict"),
                    );
                    ok = false;
                }
                None => {
                    self.diagnostics.push(Diagnostic::error(
                        "E0109",
                        format!("`{family}` takes named arguments: id, size, dict"),
                        arg.value.span,
                        "name this argument",
                    ));
                    ok = false;
                }
            }
        }
        if !ok {
            return Typed::unknown();
        }
        let (Some(id), Some(size), Some(dict)) = (id, size, dict) else {
            let missing: Vec<&str> =
                [("id", id.is_none()), ("size", size.is_none()), ("dict", false)].iter().filter(|(_, m)| *m).map(|(n, _)| *n).collect();
            let missing = if missing.is_empty() { vec!["dict"] } else { missing };
            return self.error("E0109", format!("`{family}(...)` needs {}", missing.join(" and ")), span, "incomplete marker");
        };
        if family == "aruco" && !crate::lab::ARUCO_DICTIONARIES.contains(&dict.as_str()) {
            let mut d = Diagnostic::error("E0205", format!("unknown ArUco dictionary \"{dict}\""), span, "no such dictionary");
            if let Some(near) = did_you_mean(&dict, crate::lab::ARUCO_DICTIONARIES.iter().copied()) {
                d = d.with_hint(format!("did you mean \"{near}\"?"));
            }
            return self.push(d);
        }
        Typed::constant(Ty::Marker, Value::Marker(FiducialMarker { family: family.to_string(), dict, id, size }))
    }
}
