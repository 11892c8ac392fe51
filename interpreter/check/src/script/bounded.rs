//! What one value holds, and the builtins that build values, checked before they allocate.
//!
//! Rhai measures a string, array or map against the lab's limits after most operations, but only
//! after the operation has built it: `s.replace("a", t)` or `s.split("")` builds its whole result
//! first, however large. Every builtin of the packages the engine registers that can build a value
//! in proportion to an argument, or grow one, is listed here with what holds it:
//!
//! | Builtins | Held by |
//! |---|---|
//! | strings: `+` and `+=` (with a string, a character or any value), `append`, `pad`, `replace`, `split`, `split_rev`, `to_chars` | overridden here: the result is measured before it is built |
//! | arrays: `push`, `insert`, `pad`, `append`, `+`, `+=` (an array or any value), `splice` | overridden here |
//! | maps: `mixin`, `+=`, `+`, `fill_with`, `set` | overridden here |
//! | `sleep` (blocks the thread, whatever the limits), `parse_json`, `to_blob`, `blob` | refused ([`REFUSED`]): a call fails, and the checker reports it as a function scripts do not have |
//! | blob methods | left out: the engine has no blob package, and nothing makes a blob |
//! | `sub_string`, `crop`, `trim`, `truncate`, `chop`, `extract`, `drain`, `retain`, `split` of an array, `map`, `filter`, `zip`, `keys`, `values` | at most as large as a value already within the limits; Rhai measures the result |
//! | `to_string`, `to_debug`, `print`, string interpolation, `to_upper`, `to_lower`, `to_json` | a few times the size of their input at most (quotes, separators, case mapping); Rhai measures the result |
//! | ranges (`0..n`, `range(a, b)`), `chars()`, `bits()` | lazy: every step is an operation |
//! | `m[key] = v`, `m.key = v`, `a[i] = v` (built into Rhai, they cannot be overridden) | one entry per operation; every read of a variable measures its value ([`measure`] in the engine's variable hook), so a map grown this way stops one entry past `map_size` |
//!
//! The measure is Rhai's own: an array counts its elements and those of the arrays and maps in it,
//! a map its entries and those of the maps and arrays in it, and the strings inside count together
//! against `string_size`, in bytes. On top of the lab's limits, arrays and maps may nest at most
//! [`MAX_NESTING`] deep: Rhai formats, compares, copies and frees nested values by recursion, and a
//! value nested thousands deep overflows the stack.

use super::sandbox::{self, Fallible};
use crate::model::ScriptLimits;
use rhai::{Array, Dynamic, Engine, EvalAltResult, FnPtr, FuncRegistration, ImmutableString, Map, NativeCallContext, Position, INT};
use std::any::TypeId;
use std::ops::{Range, RangeInclusive};

/// How deep arrays and maps may nest inside each other.
pub const MAX_NESTING: usize = 64;

/// Builtins a script may not call, with the reason, for messages.
pub const REFUSED: &[(&str, &str)] = &[
    ("sleep", "it would block the thread however short the time limit"),
    ("parse_json", "its result cannot be measured before it is built, and scripts get their values through their parameters"),
    ("to_blob", "labflow leaves Rhai's byte arrays (blobs) out"),
    ("blob", "labflow leaves Rhai's byte arrays (blobs) out"),
];

/// The text of the errors for each limit, as Rhai words its own (`ErrorDataTooLarge`).
pub const STRING_TOO_LARGE: &str = "Length of string";
pub const ARRAY_TOO_LARGE: &str = "Size of array";
pub const MAP_TOO_LARGE: &str = "Size of object map";
pub const NESTED_TOO_DEEP: &str = "Nesting of arrays and maps";

/// What a value holds, counted as Rhai counts it against the limits.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Sizes {
    /// Elements of arrays, nested ones included.
    pub elements: usize,
    /// Entries of maps, nested ones included.
    pub entries: usize,
    /// Bytes of the strings inside.
    pub bytes: usize,
    /// How deep arrays and maps nest: 0 for a scalar or a string, 1 for `[1, 2]`, 2 for `[[1]]`.
    /// Past [`MAX_NESTING`] the count stops (and the other sizes are incomplete).
    pub depth: usize,
}

impl Sizes {
    fn plus(self, other: Sizes) -> Sizes {
        Sizes {
            elements: self.elements.saturating_add(other.elements),
            entries: self.entries.saturating_add(other.entries),
            bytes: self.bytes.saturating_add(other.bytes),
            depth: self.depth.max(other.depth),
        }
    }

    fn times(self, n: usize) -> Sizes {
        Sizes {
            elements: self.elements.saturating_mul(n),
            entries: self.entries.saturating_mul(n),
            bytes: self.bytes.saturating_mul(n),
            depth: if n == 0 { 0 } else { self.depth },
        }
    }

    /// One element holding a value of these sizes, inside an array.
    fn as_element(self) -> Sizes {
        Sizes { elements: self.elements.saturating_add(1), depth: self.depth.saturating_add(1), ..self }
    }

    /// One entry holding a value of these sizes, inside a map.
    fn as_entry(self) -> Sizes {
        Sizes { entries: self.entries.saturating_add(1), depth: self.depth.saturating_add(1), ..self }
    }

    fn text(bytes: usize) -> Sizes {
        Sizes { bytes, ..Sizes::default() }
    }

    /// A rough upper bound of the bytes a value of these sizes takes: a string is shared and has
    /// a header, an element of an array is a 16-byte value, an entry of a map a key, a value and
    /// its share of a tree node.
    pub fn footprint(self) -> usize {
        self.bytes.saturating_add(self.elements.saturating_mul(64)).saturating_add(self.entries.saturating_mul(96))
    }

    /// The work of going over a value of these sizes, in operations: one per element or entry
    /// and one per 64 bytes of text. Rhai counts one operation however large the value a builtin
    /// builds or goes over (`a.contains(x)` may compare 10,000 elements, each through a function
    /// call); the checker counts this on top (see [`sandbox::charge`]), so that its budget of
    /// operations bounds its time too.
    pub fn work(self) -> u64 {
        let items = self.elements.saturating_add(self.entries).saturating_add(self.bytes / 64);
        u64::try_from(items).unwrap_or(u64::MAX)
    }
}

/// What `value` holds. Shared values (variables a closure captured) are not looked into: reading
/// one could wait for a lock its own script holds.
pub fn measure(value: &Dynamic) -> Sizes {
    let mut sizes = Sizes::default();
    visit(value, 0, &mut sizes);
    sizes
}

fn visit(value: &Dynamic, level: usize, sizes: &mut Sizes) {
    if value.is_shared() {
        return;
    }
    let ty = value.type_id();
    if ty == TypeId::of::<ImmutableString>() {
        if let Ok(text) = value.as_immutable_string_ref() {
            sizes.bytes = sizes.bytes.saturating_add(text.len());
        }
        return;
    }
    let nests = ty == TypeId::of::<Array>() || ty == TypeId::of::<Map>() || ty == TypeId::of::<FnPtr>();
    if !nests {
        return;
    }
    sizes.depth = sizes.depth.max(level + 1);
    if level >= MAX_NESTING {
        return;
    }
    if let Ok(array) = value.as_array_ref() {
        sizes.elements = sizes.elements.saturating_add(array.len());
        for item in array.iter() {
            visit(item, level + 1, sizes);
        }
    } else if let Ok(map) = value.as_map_ref() {
        sizes.entries = sizes.entries.saturating_add(map.len());
        for item in map.values() {
            visit(item, level + 1, sizes);
        }
    } else if let Some(pointer) = value.read_lock::<FnPtr>() {
        // A function pointer's curried arguments are not counted against the sizes (Rhai does not),
        // but they nest like the elements of an array.
        let mut inner = Sizes::default();
        for item in pointer.iter_curry() {
            visit(item, level + 1, &mut inner);
        }
        sizes.depth = sizes.depth.max(inner.depth);
    }
}

fn measure_all<'a>(items: impl IntoIterator<Item = &'a Dynamic>) -> Sizes {
    items.into_iter().fold(Sizes::default(), |sum, item| sum.plus(measure(item).as_element()))
}

fn measure_entries<'a>(items: impl IntoIterator<Item = &'a Dynamic>) -> Sizes {
    items.into_iter().fold(Sizes::default(), |sum, item| sum.plus(measure(item).as_entry()))
}

fn too_large(what: &str) -> Box<EvalAltResult> {
    Box::new(EvalAltResult::ErrorDataTooLarge(what.to_string(), Position::NONE))
}

/// Whether a value of `sizes` is within the lab's limits (a limit of 0 is none, as in Rhai) and
/// the nesting bound. The container is named before the strings inside it: an array of a million
/// one-letter strings breaks `array_size` first.
pub fn within_limits(sizes: Sizes, limits: &ScriptLimits) -> Fallible<()> {
    let over = |size: usize, limit: usize| limit != 0 && size > limit;
    if sizes.depth > MAX_NESTING {
        return Err(too_large(NESTED_TOO_DEEP));
    }
    if over(sizes.elements, limits.array_size) {
        return Err(too_large(ARRAY_TOO_LARGE));
    }
    if over(sizes.entries, limits.map_size) {
        return Err(too_large(MAP_TOO_LARGE));
    }
    if over(sizes.bytes, limits.string_size) {
        return Err(too_large(STRING_TOO_LARGE));
    }
    Ok(())
}

/// Lets a builtin build a value of sizes `result` by adding `added` to what exists: `result`
/// must be within the limits, the memory `added` takes must fit in what is left to the call, and
/// the work of building `added` is charged to the check-time budget. Called before anything is
/// allocated.
fn admit(limits: &ScriptLimits, result: Sizes, added: Sizes) -> Fallible<()> {
    within_limits(result, limits)?;
    sandbox::reserve(added.footprint())?;
    sandbox::charge(added.work())
}

/// Registers a builtin over the standard package's function of the same name and parameter
/// types, which the engine then never reaches. `pure`: whether it leaves its first argument as
/// it is (so it may be called on a constant), as the standard package says of its own.
fn over<A: 'static, const N: usize, const X: bool, R: rhai::Variant + Clone, const F: bool>(
    engine: &mut Engine,
    name: &str,
    pure: bool,
    func: impl rhai::RhaiNativeFunc<A, N, X, R, F> + Send + Sync + 'static,
) {
    FuncRegistration::new(name).with_purity(pure).register_into_engine(engine, func);
}

/// Registers the bounded builtins and the refused ones.
pub fn register(engine: &mut Engine, limits: &ScriptLimits) {
    register_strings(engine, *limits);
    register_splits(engine, *limits);
    register_arrays(engine, *limits);
    register_maps(engine, *limits);
    let why = |name: &str| REFUSED.iter().find(|(n, _)| *n == name).map_or("", |(_, why)| *why);
    let (sleep, json, blob) = (why("sleep"), why("parse_json"), why("to_blob"));
    over(engine, "sleep", true, move |_: INT| -> Fallible<()> { refused("sleep", sleep) });
    over(engine, "sleep", true, move |_: rhai::FLOAT| -> Fallible<()> { refused("sleep", sleep) });
    over(engine, "parse_json", true, move |_: ImmutableString| -> Fallible<Dynamic> { refused("parse_json", json) });
    over(engine, "to_blob", true, move |_: ImmutableString| -> Fallible<Dynamic> { refused("to_blob", blob) });
    over(engine, "blob", true, move || -> Fallible<Dynamic> { refused("blob", blob) });
    over(engine, "blob", true, move |_: INT| -> Fallible<Dynamic> { refused("blob", blob) });
    over(engine, "blob", true, move |_: INT, _: INT| -> Fallible<Dynamic> { refused("blob", blob) });
}

fn refused<T>(name: &str, why: &str) -> Fallible<T> {
    Err(Box::new(EvalAltResult::ErrorRuntime(Dynamic::from(format!("`{name}` is not available in scripts: {why}")), Position::NONE)))
}

/// `item` as a string, as Rhai's `+` and `+=` turn a value into one: its `to_string`.
fn display(ctx: &NativeCallContext, item: &mut Dynamic) -> ImmutableString {
    match ctx.call_native_fn_raw(rhai::FUNC_TO_STRING, true, &mut [item]) {
        Ok(text) if text.is_string() => text.into_immutable_string().unwrap_or_default(),
        Ok(other) => ctx.engine().map_type_name(other.type_name()).into(),
        Err(_) => ctx.engine().map_type_name(&item.to_string()).into(),
    }
}

fn joined(parts: &[&str]) -> ImmutableString {
    let mut text = String::with_capacity(parts.iter().map(|p| p.len()).sum());
    for part in parts {
        text.push_str(part);
    }
    text.into()
}

/// Admits a string of `bytes`, all of them new.
fn admit_text(limits: &ScriptLimits, bytes: usize) -> Fallible<()> {
    admit(limits, Sizes::text(bytes), Sizes::text(bytes))
}

fn register_strings(engine: &mut Engine, l: ScriptLimits) {
    over(engine, "+", true, move |a: ImmutableString, b: ImmutableString| -> Fallible<ImmutableString> {
        admit_text(&l, a.len().saturating_add(b.len()))?;
        Ok(joined(&[&a, &b]))
    });
    over(engine, "+", true, move |a: ImmutableString, c: char| -> Fallible<ImmutableString> {
        admit_text(&l, a.len().saturating_add(c.len_utf8()))?;
        Ok(joined(&[&a, c.encode_utf8(&mut [0; 4])]))
    });
    over(engine, "+", true, move |c: char, a: ImmutableString| -> Fallible<ImmutableString> {
        admit_text(&l, a.len().saturating_add(c.len_utf8()))?;
        Ok(joined(&[c.encode_utf8(&mut [0; 4]), &a]))
    });
    over(engine, "+", true, move |ctx: NativeCallContext, a: ImmutableString, mut item: Dynamic| -> Fallible<ImmutableString> {
        let b = display(&ctx, &mut item);
        admit_text(&l, a.len().saturating_add(b.len()))?;
        Ok(joined(&[&a, &b]))
    });
    over(engine, "+", true, move |ctx: NativeCallContext, mut item: Dynamic, b: ImmutableString| -> Fallible<ImmutableString> {
        let a = display(&ctx, &mut item);
        admit_text(&l, a.len().saturating_add(b.len()))?;
        Ok(joined(&[&a, &b]))
    });
    over(engine, "+=", false, move |a: &mut ImmutableString, b: ImmutableString| -> Fallible<()> {
        admit(&l, Sizes::text(a.len().saturating_add(b.len())), Sizes::text(b.len()))?;
        *a = joined(&[a, &b]);
        Ok(())
    });
    over(engine, "+=", false, move |a: &mut ImmutableString, c: char| -> Fallible<()> {
        admit(&l, Sizes::text(a.len().saturating_add(c.len_utf8())), Sizes::text(c.len_utf8()))?;
        *a = joined(&[a, c.encode_utf8(&mut [0; 4])]);
        Ok(())
    });
    for name in ["+=", "append"] {
        over(engine, name, false, move |ctx: NativeCallContext, a: &mut ImmutableString, mut item: Dynamic| -> Fallible<()> {
            let b = display(&ctx, &mut item);
            admit(&l, Sizes::text(a.len().saturating_add(b.len())), Sizes::text(b.len()))?;
            *a = joined(&[a, &b]);
            Ok(())
        });
    }
    // `pad(n, c)`: characters appended until the string has `n` characters.
    over(engine, "pad", false, move |s: &mut ImmutableString, len: INT, c: char| -> Fallible<()> {
        let have = s.chars().count();
        let Some(missing) = usize::try_from(len).ok().and_then(|n| n.checked_sub(have)).filter(|&m| m > 0) else { return Ok(()) };
        let added = missing.saturating_mul(c.len_utf8());
        admit(&l, Sizes::text(s.len().saturating_add(added)), Sizes::text(added))?;
        let mut text = String::with_capacity(s.len() + added);
        text.push_str(s);
        text.extend(std::iter::repeat_n(c, missing));
        *s = text.into();
        Ok(())
    });
    // `pad(n, p)`: copies of `p` appended until the string has `n` characters, the last one cut
    // short. An empty `p` adds nothing (Rhai's own would never finish).
    over(engine, "pad", false, move |s: &mut ImmutableString, len: INT, padding: ImmutableString| -> Fallible<()> {
        let have = s.chars().count();
        let per_copy = padding.chars().count();
        let Some(missing) = usize::try_from(len).ok().and_then(|n| n.checked_sub(have)).filter(|&m| m > 0 && per_copy > 0) else {
            return Ok(());
        };
        let (copies, rest) = (missing / per_copy, missing % per_copy);
        let tail: usize = padding.chars().take(rest).map(char::len_utf8).sum();
        let added = copies.saturating_mul(padding.len()).saturating_add(tail);
        admit(&l, Sizes::text(s.len().saturating_add(added)), Sizes::text(added))?;
        let mut text = String::with_capacity(s.len() + added);
        text.push_str(s);
        for _ in 0..copies {
            text.push_str(&padding);
        }
        text.extend(padding.chars().take(rest));
        *s = text.into();
        Ok(())
    });
    // `replace(find, with)`: every occurrence replaced (an empty `find` occurs before every
    // character and at the end, as in Rust).
    fn replaced(l: &ScriptLimits, s: &mut ImmutableString, find: &str, with: &str) -> Fallible<()> {
        let count = if find.is_empty() { s.chars().count() + 1 } else { s.matches(find).count() };
        if count == 0 {
            return Ok(());
        }
        let added = count.saturating_mul(with.len());
        let bytes = (s.len() - count.saturating_mul(find.len()).min(s.len())).saturating_add(added);
        admit(l, Sizes::text(bytes), Sizes::text(bytes))?;
        *s = s.replace(find, with).into();
        Ok(())
    }
    over(engine, "replace", false, move |s: &mut ImmutableString, find: ImmutableString, with: ImmutableString| {
        replaced(&l, s, &find, &with)
    });
    over(engine, "replace", false, move |s: &mut ImmutableString, find: ImmutableString, with: char| {
        replaced(&l, s, &find, with.encode_utf8(&mut [0; 4]))
    });
    over(engine, "replace", false, move |s: &mut ImmutableString, find: char, with: ImmutableString| {
        replaced(&l, s, find.encode_utf8(&mut [0; 4]), &with)
    });
    over(engine, "replace", false, move |s: &mut ImmutableString, find: char, with: char| {
        replaced(&l, s, find.encode_utf8(&mut [0; 4]), with.encode_utf8(&mut [0; 4]))
    });
}

/// The pieces `split` makes of `s`, counted before any is made: an array of them, each a string.
fn pieces<'a, I: Iterator<Item = &'a str>>(l: &ScriptLimits, split: impl Fn() -> I) -> Fallible<Array> {
    let (count, bytes) = split().fold((0usize, 0usize), |(n, b), piece| (n + 1, b + piece.len()));
    let sizes = Sizes { elements: count, bytes, depth: 1, ..Sizes::default() };
    admit(l, sizes, sizes)?;
    Ok(split().map(|piece| Dynamic::from(ImmutableString::from(piece))).collect())
}

/// The whole string as the one piece, as Rhai's `split` gives an empty string or one without
/// the delimiter.
fn whole(s: &ImmutableString) -> Array {
    vec![Dynamic::from(s.clone())]
}

fn segments(n: INT) -> Option<usize> {
    (n > 1).then(|| usize::try_from(n).unwrap_or(usize::MAX))
}

fn register_splits(engine: &mut Engine, l: ScriptLimits) {
    over(engine, "split", true, move |s: &mut ImmutableString| -> Fallible<Array> {
        if s.is_empty() {
            return Ok(whole(s));
        }
        pieces(&l, || s.split_whitespace())
    });
    over(engine, "split", true, move |s: &mut ImmutableString, d: ImmutableString| -> Fallible<Array> {
        if s.is_empty() || (!d.is_empty() && !s.contains(d.as_str())) {
            return Ok(whole(s));
        }
        pieces(&l, || s.split(d.as_str()))
    });
    over(engine, "split", true, move |s: &mut ImmutableString, d: ImmutableString, n: INT| -> Fallible<Array> {
        match segments(n) {
            Some(n) if !s.is_empty() && (d.is_empty() || s.contains(d.as_str())) => pieces(&l, || s.splitn(n, d.as_str())),
            _ => Ok(whole(s)),
        }
    });
    over(engine, "split", true, move |s: &mut ImmutableString, d: char| -> Fallible<Array> {
        if s.is_empty() || !s.contains(d) {
            return Ok(whole(s));
        }
        pieces(&l, || s.split(d))
    });
    over(engine, "split", true, move |s: &mut ImmutableString, d: char, n: INT| -> Fallible<Array> {
        match segments(n) {
            Some(n) if !s.is_empty() && s.contains(d) => pieces(&l, || s.splitn(n, d)),
            _ => Ok(whole(s)),
        }
    });
    over(engine, "split_rev", true, move |s: &mut ImmutableString, d: ImmutableString| -> Fallible<Array> {
        if s.is_empty() || (!d.is_empty() && !s.contains(d.as_str())) {
            return Ok(whole(s));
        }
        pieces(&l, || s.rsplit(d.as_str()))
    });
    over(engine, "split_rev", true, move |s: &mut ImmutableString, d: ImmutableString, n: INT| -> Fallible<Array> {
        match segments(n) {
            Some(n) if !s.is_empty() && (d.is_empty() || s.contains(d.as_str())) => pieces(&l, || s.rsplitn(n, d.as_str())),
            _ => Ok(whole(s)),
        }
    });
    over(engine, "split_rev", true, move |s: &mut ImmutableString, d: char| -> Fallible<Array> {
        if s.is_empty() || !s.contains(d) {
            return Ok(whole(s));
        }
        pieces(&l, || s.rsplit(d))
    });
    over(engine, "split_rev", true, move |s: &mut ImmutableString, d: char, n: INT| -> Fallible<Array> {
        match segments(n) {
            Some(n) if !s.is_empty() && s.contains(d) => pieces(&l, || s.rsplitn(n, d)),
            _ => Ok(whole(s)),
        }
    });
    over(engine, "to_chars", true, move |s: ImmutableString| -> Fallible<Array> {
        let sizes = Sizes { elements: s.chars().count(), depth: 1, ..Sizes::default() };
        admit(&l, sizes, sizes)?;
        Ok(s.chars().map(Dynamic::from_char).collect())
    });
}

/// Where Rhai puts a `start` (negative: from the end) and how many of `len` fit, in an array of
/// `length` elements.
fn offset_len(length: usize, start: INT, len: INT) -> (usize, usize) {
    let start = if start < 0 {
        length - usize::try_from(start.unsigned_abs()).map_or(length, |back| back.min(length))
    } else {
        usize::try_from(start).map_or(length, |s| s.min(length))
    };
    let len = if len <= 0 { 0 } else { usize::try_from(len).map_or(length - start, |n| n.min(length - start)) };
    (start, len)
}

fn splice(l: &ScriptLimits, array: &mut Array, start: INT, len: INT, replace: Array) -> Fallible<()> {
    let (start, len) = if array.is_empty() { (0, 0) } else { offset_len(array.len(), start, len) };
    let kept = measure_all(array[..start].iter().chain(&array[start + len..]));
    let added = measure_all(&replace);
    admit(l, kept.plus(added).plus(Sizes { depth: 1, ..Sizes::default() }), added)?;
    array.splice(start..start + len, replace);
    Ok(())
}

fn register_arrays(engine: &mut Engine, l: ScriptLimits) {
    let push = move |array: &mut Array, item: Dynamic| -> Fallible<()> {
        let added = measure(&item).as_element();
        admit(&l, measure_all(array.iter()).plus(added), added)?;
        array.push(item);
        Ok(())
    };
    over(engine, "push", false, push);
    // `a += x` for anything but an array pushes it, as Rhai's own operator does.
    over(engine, "+=", false, push);
    over(engine, "insert", false, move |array: &mut Array, index: INT, item: Dynamic| -> Fallible<()> {
        let added = measure(&item).as_element();
        admit(&l, measure_all(array.iter()).plus(added), added)?;
        let at = offset_len(array.len(), index, 0).0;
        array.insert(at, item);
        Ok(())
    });
    // `pad(n, x)`: copies of `x` appended until the array has `n` elements.
    over(engine, "pad", false, move |array: &mut Array, len: INT, item: Dynamic| -> Fallible<()> {
        let Some(missing) = usize::try_from(len).ok().and_then(|n| n.checked_sub(array.len())).filter(|&m| m > 0) else {
            return Ok(());
        };
        let added = measure(&item).as_element().times(missing);
        admit(&l, measure_all(array.iter()).plus(added), added)?;
        array.resize(array.len() + missing, item);
        Ok(())
    });
    let append = move |array: &mut Array, more: Array| -> Fallible<()> {
        let added = measure_all(&more);
        admit(&l, measure_all(array.iter()).plus(added), added)?;
        array.extend(more);
        Ok(())
    };
    over(engine, "append", false, append);
    over(engine, "+=", false, append);
    over(engine, "+", true, move |a: Array, b: Array| -> Fallible<Array> {
        let sizes = measure_all(&a).plus(measure_all(&b));
        admit(&l, sizes, sizes)?;
        let mut joined = Array::with_capacity(a.len() + b.len());
        joined.extend(a);
        joined.extend(b);
        Ok(joined)
    });
    over(engine, "splice", false, move |array: &mut Array, start: INT, len: INT, replace: Array| splice(&l, array, start, len, replace));
    over(engine, "splice", false, move |array: &mut Array, range: Range<INT>, replace: Array| {
        let start = range.start.max(0);
        let end = range.end.max(start);
        splice(&l, array, start, end - start, replace)
    });
    over(engine, "splice", false, move |array: &mut Array, range: RangeInclusive<INT>, replace: Array| {
        let start = (*range.start()).max(0);
        let end = (*range.end()).max(start).min(INT::MAX - 1);
        splice(&l, array, start, end - start + 1, replace)
    });
}

/// The sizes of `map` with the entries of `other` added: all of them (`replace`), or only those
/// whose keys it does not have.
fn union(map: &Map, other: &Map, replace: bool) -> (Sizes, Sizes) {
    let kept = measure_entries(map.iter().filter(|(k, _)| !replace || !other.contains_key(*k)).map(|(_, v)| v));
    let added = measure_entries(other.iter().filter(|(k, _)| replace || !map.contains_key(*k)).map(|(_, v)| v));
    (kept.plus(added).plus(Sizes { depth: 1, ..Sizes::default() }), added)
}

fn register_maps(engine: &mut Engine, l: ScriptLimits) {
    let mixin = move |map: &mut Map, other: Map| -> Fallible<()> {
        let (result, added) = union(map, &other, true);
        admit(&l, result, added)?;
        map.extend(other);
        Ok(())
    };
    over(engine, "mixin", false, mixin);
    over(engine, "+=", false, mixin);
    over(engine, "+", true, move |mut map: Map, other: Map| -> Fallible<Map> {
        let (result, _) = union(&map, &other, true);
        admit(&l, result, result)?;
        map.extend(other);
        Ok(map)
    });
    over(engine, "fill_with", false, move |map: &mut Map, other: Map| -> Fallible<()> {
        let (result, added) = union(map, &other, false);
        admit(&l, result, added)?;
        for (key, value) in other {
            map.entry(key).or_insert(value);
        }
        Ok(())
    });
    over(engine, "set", false, move |map: &mut Map, key: ImmutableString, value: Dynamic| -> Fallible<()> {
        let added = measure(&value).as_entry();
        let kept = measure_entries(map.iter().filter(|(k, _)| k.as_str() != key.as_str()).map(|(_, v)| v));
        admit(&l, kept.plus(added), added)?;
        map.insert(key.as_str().into(), value);
        Ok(())
    });
}
