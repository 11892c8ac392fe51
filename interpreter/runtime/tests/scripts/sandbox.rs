//! The sandbox: every limit of the lab's `scripts` block stops a script with a clear error in
//! check and in dry-run alike (every growing builtin refused before it allocates, the memory peak
//! under `memory_mb`), the check-time budget by operations, and no way out.

use super::*;

/// A program whose `scripts` block is `limits` and whose protocol calls `call` with a known
/// argument (so the checker runs it) or with a parameter (so only the run does).
fn limited(limits: &str, script: &str, call: &str) -> (String, String) {
    let cell = format!("lab cell {{\n  scripts sandbox {{ {limits} }}\n}}\n{script}\n");
    let at_check = format!("{cell}protocol p() {{\n  log {call}\n}}\n");
    // An argument only known during the run: the result of a script that reaches `random()`,
    // which the checker never runs (a parameter's default would be checked as the source is).
    let one = "script fn one() -> count { if random() < 2.0 { 1 } else { 0 } }";
    let at_run = format!("{cell}{one}\nprotocol p() {{\n  log {}\n}}\n", call.replace("(1)", "(one())"));
    (at_check, at_run)
}

/// `f`'s result, and the most memory this thread held while it ran above what it held before.
fn with_peak<T>(f: impl FnOnce() -> T) -> (T, isize) {
    use labflow_check::script::memory;
    let before = memory::reset_peak().expect("the counting allocator is installed");
    let out = f();
    (out, memory::peak().expect("the counting allocator is installed") - before)
}

const MIB: isize = 1 << 20;

/// The check reports the call as `E0804` with `expected` in its message, and the run stops at
/// the call with the same words.
#[track_caller]
fn stopped_in_check_and_run(limits: &str, script: &str, call: &str, expected: &str) {
    let (at_check, at_run) = limited(limits, script, call);
    let checked = check(&at_check);
    let d = checked.diagnostics.iter().find(|d| d.code == "E0804").unwrap_or_else(|| panic!("no E0804: {:#?}", codes(&checked)));
    assert!(d.message.contains(expected), "check: {}", d.message);
    assert_eq!(checked.sources.location(d.primary.span).line, position_of(&at_check, "log ").0);
    stopped_in_run(&at_run, expected);
}

/// The check leaves the call to the run (it needs more than the check-time budget), and the run
/// stops at it with `expected` in its reason.
#[track_caller]
fn left_to_the_run(limits: &str, script: &str, call: &str, expected: &str) {
    let (at_check, at_run) = limited(limits, script, call);
    let checked = check(&at_check);
    assert_eq!(checked.errors(), 0, "{:#?}", codes(&checked));
    // The call stays in the plan for the run.
    stopped_in_run(&at_check, expected);
    stopped_in_run(&at_run, expected);
}

#[track_caller]
fn stopped_in_run(source: &str, expected: &str) {
    let result = run(&plan(source), 1);
    let failure = result.run.failure.expect("the run stops");
    assert!(failure.reason.contains(expected), "run: {}", failure.reason);
    assert_eq!(failure.location.line, position_of(source, "log ").0);
}

/// As [`stopped_in_check_and_run`], under `memory_mb: 16` and the other `limits`, and neither the
/// check nor the run holds 16 MiB at any moment: the builtin that would have built the value too
/// large was refused before it allocated.
#[track_caller]
fn refused_before_allocating(limits: &str, script: &str, call: &str, expected: &str) {
    let limits = format!("memory_mb: 16, {limits}");
    let (at_check, at_run) = limited(&limits, script, call);
    let (checked, peak) = with_peak(|| check(&at_check));
    let d = checked.diagnostics.iter().find(|d| d.code == "E0804").unwrap_or_else(|| panic!("no E0804: {:#?}", codes(&checked)));
    assert!(d.message.contains(expected), "check: {}", d.message);
    assert!(peak < 16 * MIB, "the check held {peak} bytes");
    let plan = plan(&at_run);
    let (result, peak) = with_peak(|| run(&plan, 1));
    let failure = result.run.failure.expect("the run stops");
    assert!(failure.reason.contains(expected), "run: {}", failure.reason);
    assert_eq!(failure.location.line, position_of(&at_run, "log ").0);
    assert!(peak < 16 * MIB, "the run held {peak} bytes");
}

#[test]
fn a_script_that_loops_forever_is_stopped_by_its_operations() {
    let spin = "script fn spin(n: count) -> count {\n  let i = n;\n  loop { i += 1; }\n  i\n}";
    stopped_in_check_and_run("operations: 20000", spin, "spin(1)", "it ran more than 20,000 operations, the limit (`operations`");
    // The default limit stops it too, in the run: it is more than the checker's budget.
    left_to_the_run("", spin, "spin(1)", "more than 1,000,000 operations");
}

#[test]
fn a_script_that_runs_too_long_is_stopped_by_its_time_in_the_run() {
    let spin = "script fn spin(n: count) -> count {\n  let i = n;\n  loop { i += 1; }\n  i\n}";
    left_to_the_run("operations: 1000000000000, time: 50 ms", spin, "spin(1)", "it ran longer than 0.05 s, the limit (`time`");
}

/// `count_to(n)` runs a few operations per step: far fewer than the checker's budget of 100,000
/// for 1,000 steps, far more for 1,000,000. `at` is where the protocol uses its answer.
fn count_to(limits: &str, steps: u64, at: &str) -> String {
    let cell = CELL.replace("lab cell {", &format!("lab cell {{\n  scripts sandbox {{ {limits} }}"));
    let script =
        "script fn count_to(n: count) -> text {\n  let k = 0;\n  for i in 0..n { k += 1; }\n  if k == n { \"done\" } else { \"lost\" }\n}";
    format!("{cell}{script}\nprotocol p() {{\n  {}\n}}\n", at.replace("STEPS", &steps.to_string()))
}

#[test]
fn the_checker_bounds_a_call_by_operations_and_leaves_longer_ones_to_the_run() {
    // The language server checks on every edit, so the checker gives a call a budget of work, not
    // of time. 1,000 steps fit it: the plan holds the answer, not the call.
    let limits = "operations: 100000000, time: 60 s";
    let short = plan(&count_to(limits, 1_000, "log count_to(STEPS)"));
    let text = serde_json::to_string(&short.steps).expect("json");
    assert!(!text.contains("count_to") && text.contains("done"), "{text}");
    // 1,000,000 steps do not: the call is left to the run, which applies the lab's own limits
    // and gets the same answer.
    let long = plan(&count_to(limits, 1_000_000, "log count_to(STEPS)"));
    assert!(serde_json::to_string(&long.steps).expect("json").contains("count_to"));
    assert_eq!(logs(&run(&long, 1)), vec!["done".to_string()]);
}

#[test]
fn the_check_time_verdict_does_not_depend_on_the_time_limit() {
    // What the checker decides depends on operations only, so it is the same on any machine: a
    // call of 1,000 steps gives its answer ("done", which has no bin) whether the lab allows it
    // 1 ms or a minute (a run allowed 1 ms may not finish it: the checker cannot know that, and
    // says nothing about time), and a call of 1,000,000 steps is left to the run either way.
    let at = "move mg to drop[count_to(STEPS)] recover { log \"x\" }";
    for (steps, expected) in [(1_000, vec!["E0110"]), (1_000_000, vec![])] {
        for time in ["time: 1 ms", "time: 60 s"] {
            let checked = check(&count_to(&format!("operations: 100000000, {time}"), steps, at));
            let found: Vec<&str> = checked.diagnostics.iter().map(|d| d.code).collect();
            assert_eq!(found, expected, "{steps} steps, {time}: {:#?}", codes(&checked));
        }
    }
    // Under a lab limit below the budget, the same call is the lab's failure, whatever the time.
    for time in ["time: 1 ms", "time: 60 s"] {
        let checked = check(&count_to(&format!("operations: 2000, {time}"), 1_000_000, at));
        let d = checked.diagnostics.iter().find(|d| d.code == "E0804").unwrap_or_else(|| panic!("{:#?}", codes(&checked)));
        assert!(d.message.contains("more than 2,000 operations"), "{}", d.message);
    }
}

#[test]
fn deep_recursion_is_stopped_by_the_call_depth() {
    let deep = "script fn deep(n: count) -> count {\n  deep(n + 1)\n}";
    stopped_in_check_and_run("call_depth: 8", deep, "deep(1)", "it nested calls deeper than 8, the limit (`call_depth`");
}

#[test]
fn the_deepest_call_depth_a_lab_may_allow_fits_in_a_small_thread_stack() {
    // 256 nested calls, the most a lab may allow, on a thread with the 2 MiB stack that test
    // threads and the Monte Carlo workers get: stopped by Rhai's limit, not by a stack overflow.
    let deep = "script fn deep(n: count) -> count {\n  deep(n + 1)\n}";
    std::thread::Builder::new()
        .stack_size(2 << 20)
        .spawn(move || stopped_in_check_and_run("call_depth: 256, operations: 100000000", deep, "deep(1)", "deeper than 256"))
        .expect("a thread")
        .join()
        .expect("no overflow");
    expect_codes("lab cell {\n  scripts sandbox { call_depth: 3000 }\n}\n", &["E0205"]);
    expect_codes("lab cell {\n  scripts sandbox { memory_mb: 100000 }\n}\n", &["E0205"]);
}

#[test]
fn unbounded_strings_arrays_and_maps_are_stopped_by_their_sizes() {
    let string = "script fn grow(n: count) -> text {\n  let s = \"x\";\n  loop { s += s; }\n  s\n}";
    stopped_in_check_and_run("string_size: 1000", string, "grow(1)", "it made a string longer than 1,000 bytes, the limit (`string_size`");
    let array = "script fn grow(n: count) -> count {\n  let a = [];\n  loop { a.push(n); }\n  0\n}";
    stopped_in_check_and_run("array_size: 100", array, "grow(1)", "it made an array larger than 100 elements, the limit (`array_size`");
    let map = "script fn grow(n: count) -> count {\n  let m = #{};\n  let i = 0;\n  loop { m.mixin(#{ last: i }); m[`k${i}`] = n; i += 1; }\n  0\n}";
    stopped_in_check_and_run("map_size: 100", map, "grow(1)", "it made a map larger than 100 entries, the limit (`map_size`");
    // Nested: the strings inside one array count together, as one long string would.
    let nested = "script fn grow(n: count) -> count {\n  let a = [];\n  let s = \"0123456789\";\n  loop { a.push(s); }\n  0\n}";
    stopped_in_check_and_run("string_size: 1000, array_size: 100000", nested, "grow(1)", "a string longer than 1,000 bytes");
}

#[test]
fn pad_is_refused_before_it_allocates() {
    // A billion characters would take a gigabyte; the limit is 65,536 bytes.
    let string = "script fn grow(n: count) -> text {\n  let s = \"x\";\n  s.pad(1000000000, \"y\");\n  s\n}";
    refused_before_allocating("", string, "grow(1)", "it made a string longer than 65,536 bytes, the limit (`string_size`");
    let character = "script fn grow(n: count) -> text {\n  let s = \"x\";\n  s.pad(1000000000, 'y');\n  s\n}";
    refused_before_allocating("", character, "grow(1)", "a string longer than 65,536 bytes");
    // An array of a million one-letter strings is too large an array first: it is what grows.
    let array = "script fn grow(n: count) -> count {\n  let a = [];\n  a.pad(1000000, \"y\");\n  a.len()\n}";
    refused_before_allocating("", array, "grow(1)", "it made an array larger than 10,000 elements, the limit (`array_size`");
    // 2^62 copies of a three-element array: the count must not overflow on the way.
    let huge = "script fn grow(n: count) -> count {\n  let a = [];\n  a.pad(4611686018427387904, [1, 2, 3]);\n  a.len()\n}";
    refused_before_allocating("", huge, "grow(1)", "an array larger than 10,000 elements");
}

#[test]
fn strings_grown_in_a_loop_are_refused_before_they_allocate() {
    // Doubling: 2^26 bytes on the 26th step, were it allowed.
    for step in ["s += s;", "s = s + s;", "s.append(s);", "s = `${s}${s}`;", "s.replace(\"x\", \"xx\");"] {
        let script = format!("script fn grow(n: count) -> text {{\n  let s = \"x\";\n  loop {{ {step} }}\n  s\n}}");
        refused_before_allocating("", &script, "grow(1)", "it made a string longer than 65,536 bytes");
    }
    // One `replace` of a 60,000-character string by another: 3.6 GB in one call, were it allowed.
    let replace = "script fn grow(n: count) -> count {\n  let s = \"\";\n  s.pad(60000, \"a\");\n  let t = \"\";\n  t.pad(60000, \"b\");\n  s.replace(\"a\", t);\n  s.len()\n}";
    refused_before_allocating("", replace, "grow(1)", "a string longer than 65,536 bytes");
}

#[test]
fn a_huge_string_is_split_only_if_the_pieces_fit_an_array() {
    // 2,000,000 characters fit the limits below; split between every two, they make 2,000,002
    // pieces, some 100 MB of strings had they been built.
    let script =
        "script fn pieces(n: count) -> count {\n  let s = \"\";\n  s.pad(2000000, \"ab\");\n  let p = s.split(\"\");\n  p.len()\n}";
    refused_before_allocating("string_size: 10000000", script, "pieces(1)", "it made an array larger than 10,000 elements");
    for split in
        ["s.split()", "s.split('a')", "s.split(\"a\", 1000000000)", "s.split_rev('a')", "s.split_rev(\"a\", 1000000000)", "s.to_chars()"]
    {
        let script = format!(
            "script fn pieces(n: count) -> count {{\n  let s = \"\";\n  s.pad(2000000, \"a \");\n  let p = {split};\n  p.len()\n}}"
        );
        refused_before_allocating("string_size: 10000000", &script, "pieces(1)", "an array larger than 10,000 elements");
    }
}

#[test]
fn arrays_grown_in_a_loop_are_refused_before_they_allocate() {
    for step in ["a.push(n);", "a += n;", "a.insert(0, n);", "a += a;", "a = a + a;", "a.append(a);", "a.splice(0, 0, a);"] {
        let script = format!("script fn grow(n: count) -> count {{\n  let a = [1];\n  loop {{ {step} }}\n  0\n}}");
        refused_before_allocating(
            "array_size: 300",
            &script,
            "grow(1)",
            "it made an array larger than 300 elements, the limit (`array_size`",
        );
    }
    // No builtin turns a range into an array: building one from a range is a loop like the above.
    let range = "script fn grow(n: count) -> count {\n  let a = [];\n  for i in 0..1000000000 { a.push(i); }\n  0\n}";
    refused_before_allocating("array_size: 300", range, "grow(1)", "an array larger than 300 elements");
}

#[test]
fn maps_grown_in_a_loop_are_refused_before_they_allocate() {
    // `k` is a new map of one entry, `k{i}`.
    let steps = [
        "m.mixin(k);",
        "m += k;",
        "m = m + k;",
        "m.fill_with(k);",
        "m.set(`k${i}`, i);",
        // Rhai's own index assignment cannot be overridden; the next read of `m` measures it.
        "m[`k${i}`] = i;",
    ];
    for step in steps {
        let script = format!(
            "script fn grow(n: count) -> count {{\n  let m = #{{}};\n  let i = 0;\n  loop {{ let k = #{{}}; k[`k${{i}}`] = i; {step} i += 1; }}\n  0\n}}"
        );
        refused_before_allocating("map_size: 200", &script, "grow(1)", "it made a map larger than 200 entries, the limit (`map_size`");
    }
}

#[test]
fn blobs_sleep_and_json_are_not_in_the_engine() {
    // The checker finds them like unknown functions, saying why.
    for (body, message) in [
        ("blob(1000000000)", "`blob` is not available in scripts"),
        ("x.to_blob()", "`to_blob` is not available in scripts"),
        ("sleep(1000000)", "`sleep` is not available in scripts"),
        ("parse_json(x)", "`parse_json` is not available in scripts"),
    ] {
        let checked = check(&format!("lab cell {{ }}\nscript fn f(x: text) -> text {{\n  {body};\n  x\n}}\n"));
        let d = checked.diagnostics.iter().find(|d| d.code == "E0802").unwrap_or_else(|| panic!("{body}: {:#?}", codes(&checked)));
        assert!(d.message.contains(message), "{body}: {}", d.message);
    }
    // Reached through a function pointer the checker cannot follow, they fail at once in the run
    // (`sleep` would block the thread past any time limit).
    for (name, arg) in [("to_blob", "x"), ("sleep", "1"), ("blob", "100000"), ("parse_json", "x")] {
        let reason = format!("`{name}` is not available in scripts");
        let source = format!(
            "{CELL}script fn f(x: text) -> text {{\n  call(Fn(\"{name}\"), {arg});\n  x\n}}\nprotocol p() {{\n  log f(\"a\")\n}}\n"
        );
        let result = run(&plan(&source), 1);
        let failure = result.run.failure.unwrap_or_else(|| panic!("{name}: the run stops"));
        assert!(failure.reason.contains(&reason), "{name}: {}", failure.reason);
    }
}

#[test]
fn arrays_and_maps_nest_at_most_64_deep() {
    // Rhai formats, compares, copies and frees nested values by recursion: 10,000 levels
    // overflowed the stack. On a thread with a test's 2 MiB stack, every way of nesting stops at
    // 64 levels with an error that says so.
    for step in ["a = [a];", "a = #{ inner: a };", "let b = []; b.push(a); a = b;", "a = [[a]];"] {
        let script = format!("script fn nest(n: count) -> text {{\n  let a = [];\n  loop {{ {step} }}\n  a.to_string()\n}}");
        std::thread::Builder::new()
            .stack_size(2 << 20)
            .spawn(move || stopped_in_check_and_run("", &script, "nest(1)", "it nested arrays and maps more than 64 deep"))
            .expect("a thread")
            .join()
            .expect("no overflow");
    }
}

#[test]
fn values_nested_by_recursion_stay_far_from_the_end_of_the_stack() {
    // A value a function returns is not read from a variable until its caller stores it, so a
    // recursion can nest one deeper than 64 levels: by two levels per call (a body may nest
    // expressions 16 deep, so `[[h(n - 1)]]` compiles and `[[[h(n - 1)]]]` does not), 509 levels
    // at the deepest call depth a lab may allow. Formatting it on a thread with a test's 2 MiB
    // stack gives 509 brackets each way.
    let rules = "fn h(n) {\n  if n == 0 { [] } else { [[h(n - 1)]] }\n}\n\nfn g(n) { h(n).to_string() }\n";
    let source = "use \"rules.rhai\" { fn g(n: count) -> text }\nlab cell {\n  scripts sandbox { call_depth: 256, operations: 100000000 }\n}\nprotocol p(n: count = 254) {\n  log g(n)\n}\n";
    let text = std::thread::Builder::new()
        .stack_size(2 << 20)
        .spawn(move || {
            let checked = check_with(source, &[("rules.rhai", rules)]);
            assert_eq!(checked.errors(), 0, "{:#?}", codes(&checked));
            logs(&run(&checked.plan(None, &[]).expect("plans"), 1))
        })
        .expect("a thread")
        .join()
        .expect("no overflow");
    assert_eq!(text, vec![format!("{}{}", "[".repeat(509), "]".repeat(509))]);
    let deeper = rules.replace("[[h(n - 1)]]", "[[[h(n - 1)]]]");
    let checked = check_with(source, &[("rules.rhai", &deeper)]);
    assert!(checked.diagnostics.iter().any(|d| d.code == "E0801" && d.message.contains("complexity")), "{:#?}", codes(&checked));
}

#[test]
fn memory_held_by_a_call_is_bounded_even_where_rhai_does_not_measure() {
    // Keys of 60,000 characters: Rhai counts neither the keys of a map nor their bytes, so only
    // the memory limit stops this. The checker's budget runs out first (each key is 60 KB of
    // text to build and go over), so the run stops it.
    let hoard = "script fn hoard(n: count) -> count {\n  let m = #{};\n  let big = \"x\";\n  big.pad(60000, \"x\");\n  let i = n;\n  loop { m[big + i] = i; i += 1; }\n  0\n}";
    let limits = "memory_mb: 16, operations: 100000000, time: 20 s";
    left_to_the_run(limits, hoard, "hoard(1)", "it used more than 16 MiB of memory, the limit (`memory_mb`");
    // The run holds 16 MiB then, and not much more: what it held before the call (the simulated
    // world, the compiled scripts) and what one step adds past the progress check (the copy of a
    // key Rhai makes for the map, 60 KB).
    let (_, at_run) = limited(limits, hoard, "hoard(1)");
    let plan = plan(&at_run);
    let (result, peak) = with_peak(|| run(&plan, 1));
    assert!(result.run.failure.is_some());
    assert!(peak > 15 * MIB && peak < 17 * MIB, "held {peak} bytes");
}

#[test]
fn the_builtins_that_are_bounded_keep_their_meaning() {
    // Each value worked out from Rhai's documentation of the builtin.
    let script = r#"
script fn probe(x: text) -> list<text> {
  let out = [];
  let s = "ab"; s.pad(5, "xy"); out.push(s);
  let s = "ab"; s.pad(4, 'z'); out.push(s);
  let s = "ab"; s.pad(1, 'z'); out.push(s);
  let s = "ab"; s.pad(9, ""); out.push(s);
  let s = "a-b-c"; s.replace("-", "+"); out.push(s);
  let s = "abc"; s.replace("", "-"); out.push(s);
  let s = "abc"; s.replace('b', "BB"); out.push(s);
  let s = "abc"; s.replace("c", 'C'); out.push(s);
  let s = "abc"; s.replace('a', 'A'); out.push(s);
  out.push("a b  c".split().to_string());
  out.push("a,b,,c".split(",").to_string());
  out.push("a,b,c".split(",", 2).to_string());
  out.push("a,b,c".split(',').to_string());
  out.push("a,b,c".split(',', 2).to_string());
  out.push("a,b,c".split_rev(",").to_string());
  out.push("a,b,c".split_rev(",", 2).to_string());
  out.push("a,b,c".split_rev(',').to_string());
  out.push("a,b,c".split_rev(',', 2).to_string());
  out.push("".split(",").to_string());
  out.push("abc".split("").to_string());
  out.push("héllo".to_chars().len().to_string());
  out.push("a" + 1);
  out.push(1 + "a");
  out.push("a" + 'b');
  out.push('a' + "b");
  let s = "s"; s += 't'; s += "u"; s += 1; s.append([2]); out.push(s);
  let a = [1, 2]; a.pad(4, 0); out.push(a.to_string());
  let a = [1, 2, 3]; a.insert(-1, 9); a.insert(10, 8); a.insert(-10, 7); out.push(a.to_string());
  let a = [1, 2, 3]; a.splice(1, 1, [8, 9]); out.push(a.to_string());
  let a = [1, 2, 3]; a.splice(1..3, []); out.push(a.to_string());
  let a = [1, 2, 3]; a.splice(0..=0, [7]); out.push(a.to_string());
  let a = [1, 2, 3]; a.splice(-1, 5, [4]); out.push(a.to_string());
  let a = [1]; a += [2]; a += 3; a.append([4]); a.push(5); out.push((a + [6]).to_string());
  let m = #{a: 1}; m.mixin(#{a: 2, b: 3}); out.push(m.to_string());
  let m = #{a: 1}; m.fill_with(#{a: 2, b: 3}); out.push(m.to_string());
  let m = #{a: 1}; m += #{c: 4}; m.set("a", 5); out.push((m + #{d: 6}).to_string());
  out
}
"#;
    let checked = check(&format!("lab cell {{ }}\n{script}"));
    assert_eq!(checked.errors(), 0, "{:#?}", codes(&checked));
    let runtime = checked.symbols.compiled_scripts.as_ref().and_then(|s| s.runtime.clone()).expect("a runtime");
    let out = labflow_runtime::scripts::call(&runtime, "probe", &[labflow_check::value::RtValue::Text(String::new())]).expect("runs");
    use labflow_check::value::RtValue;
    let RtValue::List(items) = out else { panic!("a list: {out:?}") };
    let texts: Vec<&str> = items.iter().map(|v| if let RtValue::Text(t) = v { t.as_str() } else { panic!("a text: {v:?}") }).collect();
    let expected = [
        "abxyx",
        "abzz",
        "ab",
        "ab",
        "a+b+c",
        "-a-b-c-",
        "aBBc",
        "abC",
        "Abc",
        r#"["a", "b", "c"]"#,
        r#"["a", "b", "", "c"]"#,
        r#"["a", "b,c"]"#,
        r#"["a", "b", "c"]"#,
        r#"["a", "b,c"]"#,
        r#"["c", "b", "a"]"#,
        r#"["c", "a,b"]"#,
        r#"["c", "b", "a"]"#,
        r#"["c", "a,b"]"#,
        r#"[""]"#,
        r#"["", "a", "b", "c", ""]"#,
        "5",
        "a1",
        "1a",
        "ab",
        "ab",
        "stu1[2]",
        "[1, 2, 0, 0]",
        "[7, 1, 2, 9, 3, 8]",
        "[1, 8, 9, 3]",
        "[1]",
        "[7, 2, 3]",
        "[1, 2, 4]",
        "[1, 2, 3, 4, 5, 6]",
        "#{\"a\": 2, \"b\": 3}",
        "#{\"a\": 1, \"b\": 3}",
        "#{\"a\": 5, \"c\": 4, \"d\": 6}",
    ];
    assert_eq!(texts, expected);
}

#[test]
fn a_script_cannot_reach_the_outside() {
    let attempts = [
        // No module system: no `import`, so no reading of files through it.
        ("import \"os\" as os; x", "E0801"),
        // No `eval` of text built at run time.
        ("eval(\"x\")", "E0801"),
        // No file, process, network or environment functions exist.
        ("open_file(\"/etc/passwd\")", "E0802"),
        ("read_file(\"/etc/passwd\")", "E0802"),
        ("system(\"ls\")", "E0802"),
        ("exec(\"ls\")", "E0802"),
        ("env(\"HOME\")", "E0802"),
        ("http_get(\"http://127.0.0.1/\")", "E0802"),
        ("connect(\"127.0.0.1:80\")", "E0802"),
        // No clock: a script gives the same answer whenever it runs.
        ("timestamp()", "E0802"),
        // No global state to reach: a body sees only its parameters.
        ("HOME", "E0801"),
    ];
    for (body, code) in attempts {
        let source = format!("lab cell {{ }}\nscript fn f(x: text) -> text {{\n  {body}\n}}\n");
        let checked = check(&source);
        let found: Vec<&str> = checked.diagnostics.iter().map(|d| d.code).collect();
        assert!(found.contains(&code), "{body}: {:#?}", codes(&checked));
    }
}
