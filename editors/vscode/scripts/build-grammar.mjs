#!/usr/bin/env node
// Builds syntaxes/lab.tmLanguage.json, the TextMate grammar of the Lab language.
//
// The grammar is written here rather than as raw JSON so that the word lists (keywords, kinds,
// units) are written once and the regular expressions are composed from named parts instead of
// being repeated with their escapes. `npm run build:grammar` rewrites the JSON;
// `npm test` fails when the committed JSON is not what this script produces.
//
// What it follows, and where: grammar/src/lab.pest (tokens, the unit rule, where a unit may
// stand, `script_decl` and `script_sigs`, where a script body ends), grammar/src/lib.rs
// (KEYWORDS), grammar/src/parser.rs (`///` doc comments) and the README's "The language"
// (declaration kinds, units, frames, script functions).
//
// Usage: node scripts/build-grammar.mjs [--check]

import { readFileSync, writeFileSync } from "node:fs";
import { dirname, join, resolve } from "node:path";
import { fileURLToPath } from "node:url";

const here = dirname(fileURLToPath(import.meta.url));
const OUT = join(here, "..", "syntaxes", "lab.tmLanguage.json");

// ---------------------------------------------------------------------------------------------
// Words

// The language's reserved words, as in `labflow_grammar::KEYWORDS` (a test checks they agree).
// Each belongs to one highlighting group.
export const CONTROL_KEYWORDS = ["repeat", "until", "for", "in", "if", "else", "on", "failure", "retry", "recover", "wait", "abort"];
export const STEP_KEYWORDS = [
  "goto", "localize", "using", "with", "pick", "from", "place", "at", "grip", "release", "move", "to",
  "scan", "measure", "over", "frames", "reject", "log", "assert",
];
export const DECLARATION_KEYWORDS = ["use", "lab", "protocol", "script", "fn", "action", "takes", "as", "of", "let"];
export const OPERATOR_KEYWORDS = ["and", "or", "not"];
export const BOOLEANS = ["true", "false"];
export const KEYWORDS = [...CONTROL_KEYWORDS, ...STEP_KEYWORDS, ...DECLARATION_KEYWORDS, ...OPERATOR_KEYWORDS, ...BOOLEANS];
// `speed` (in `move ARM to POSE speed SPEED`) is a keyword of its statement only: the parser
// lets it be a name elsewhere, so it is highlighted as a keyword only where it is not a field
// key, a member or a `let` name.
export const CONTEXTUAL_KEYWORDS = ["speed"];

// Declaration kinds: inside a `lab` block, and model kinds at the top of a file. They are not
// keywords (the checker knows them, so that a misspelt kind gets a "did you mean").
export const CELL_KINDS = [
  "base", "arm", "camera", "station", "storage", "zone", "bins", "markers", "scanner", "button", "scripts",
];
export const MODEL_KINDS = ["labware", "arm_model", "base_model", "instrument"];
export const KINDS = [...CELL_KINDS, ...MODEL_KINDS];

// Built-in constructors called like functions.
export const BUILTIN_FUNCTIONS = ["pose", "offset", "aruco", "apriltag", "iqr"];

// Units by family (README: "Numbers with units"). The scope of a unit is keyword.other.unit.FAMILY.
export const UNIT_FAMILIES = {
  speed: ["mm/s", "cm/s", "m/s"],
  "angular-speed": ["deg/s", "rad/s"],
  length: ["mm", "cm", "m", "um"],
  angle: ["deg", "rad"],
  time: ["ms", "s", "min", "h"],
  force: ["N"],
  mass: ["g", "kg"],
  pixels: ["px"],
};

// The words that start a top-level item: where a protocol or a script function whose body is
// missing ends.
const TOP_LEVEL = [...KINDS, "use", "lab", "protocol", "script"];

// Rhai, the language of script bodies (https://rhai.rs): its keywords by group. `import` and
// `export` are refused by labflow's sandbox but are still Rhai's words.
export const RHAI_CONTROL_KEYWORDS = [
  "if", "else", "switch", "while", "loop", "for", "in", "do", "until", "break", "continue", "return", "throw", "try", "catch",
];
export const RHAI_STORAGE_KEYWORDS = ["let", "const"];
export const RHAI_MODIFIERS = ["private", "global"];
export const RHAI_MODULE_KEYWORDS = ["import", "export", "as"];

// Frames with a fixed meaning: `world`, and inside a station its `inst` and `marker`.
const LANGUAGE_FRAMES = ["world", "inst", "marker"];
// Frame members of an arm or a station: `ARM.base`, `ARM.tool`, `STATION.inst`, `STATION.marker`.
const FRAME_MEMBERS = ["base", "tool", "inst", "marker"];

// ---------------------------------------------------------------------------------------------
// Regular-expression parts (Oniguruma syntax, as vscode-textmate runs them)

const esc = (w) => w.replace(/[\\^$.*+?()[\]{}|]/g, (c) => "\\" + c);
const alt = (words) => words.map(esc).join("|");
// Longest first, so that an alternative is never cut short by a shorter one (`min` before `m`).
const byLength = (words) => [...words].sort((a, b) => b.length - a.length || a.localeCompare(b));

const WORD_CHAR = "[A-Za-z0-9_]";
const NOT_WORD = `(?!${WORD_CHAR})`;
const RAW_ID = `[A-Za-z_]${WORD_CHAR}*`;
const NOT_KEYWORD = `(?!(?:${alt(byLength(KEYWORDS))})${NOT_WORD})`;
// A name: a word that is not a keyword.
const ID = `\\b${NOT_KEYWORD}${RAW_ID}`;
const kw = (words) => `\\b(?:${alt(byLength(words))})${NOT_WORD}`;
const H = "[ \\t]"; // horizontal space: a unit is written on the line of its number

// A unit after a number or a point tuple, one capture group per family and a last group for any
// other word (the parser reads any non-keyword word there as a unit and the checker rejects the
// unknown ones, so it is still shown as a unit, of an unknown family). A known unit followed by
// `/word` is one unknown unit (`mm/x`), as the pest rule `unit_word ("/" unit_word)?` reads it.
const FAMILY_NAMES = Object.keys(UNIT_FAMILIES);
const UNIT_GROUPS = FAMILY_NAMES.map((family) => {
  const units = UNIT_FAMILIES[family];
  const compound = units.some((u) => u.includes("/"));
  return `(${alt(byLength(units))})${compound ? "" : "(?!/[A-Za-z])"}`;
});
const UNIT = `(?:${UNIT_GROUPS.join("|")}|(${NOT_KEYWORD}[A-Za-z]+(?:/[A-Za-z]+)?))${NOT_WORD}`;
// Captures of UNIT, numbered from `first`.
const unitCaptures = (first) => {
  const captures = {};
  FAMILY_NAMES.forEach((family, i) => {
    captures[first + i] = { name: `keyword.other.unit.${family}.lab` };
  });
  captures[first + FAMILY_NAMES.length] = { name: "keyword.other.unit.other.lab" };
  return captures;
};

const NUMBER = "\\b\\d+(?:\\.\\d+)?";
// A script body (and any brace, string or comment in it) is cut short where a top-level Lab item
// starts at the beginning of a line, so that an unbalanced body cannot swallow the rest of the
// file. The shapes are specific enough not to be Rhai: `protocol NAME(`, `script fn`, `lab NAME {`,
// `use "` or `use a::`, `KIND NAME {` or `KIND NAME:`.
const RHAI_STOP =
  "(?=^(?:" +
  [
    `protocol${H}+${RAW_ID}${H}*\\(`,
    `script${H}+fn${NOT_WORD}`,
    `lab${H}+${RAW_ID}${H}*\\{`,
    `use${H}+(?:"|${RAW_ID}${H}*::)`,
    `(?:${alt(byLength(KINDS))})${H}+${RAW_ID}${H}*[:{]`,
  ].join("|") +
  "))";
// Where a Rhai rule that may span lines ends: at its closing text, or at RHAI_STOP.
const rhaiEnd = (close) => `(${close})|${RHAI_STOP}`;
const STRING_TEXT = '"(?:[^"\\\\]|\\\\.)*"';

// ---------------------------------------------------------------------------------------------
// Rules

const include = (name) => ({ include: `#${name}` });

const repository = {
  comments: {
    patterns: [
      {
        // As the parser reads doc comments: a line whose text starts with exactly `///` (so
        // `////` is a plain comment, and so is a `///` after code).
        match: "^([ \\t]*)(///)(?!/)(.*)$",
        captures: {
          2: { name: "comment.line.documentation.lab punctuation.definition.comment.lab" },
          3: {
            name: "comment.line.documentation.lab",
            patterns: [{ name: "markup.inline.raw.lab", match: "`[^`]*`" }],
          },
        },
      },
      {
        name: "comment.line.double-slash.lab",
        begin: "//",
        beginCaptures: { 0: { name: "punctuation.definition.comment.lab" } },
        end: "$",
      },
      {
        // Block comments do not nest: the first `*/` closes.
        name: "comment.block.lab",
        begin: "/\\*",
        beginCaptures: { 0: { name: "punctuation.definition.comment.begin.lab" } },
        end: "\\*/",
        endCaptures: { 0: { name: "punctuation.definition.comment.end.lab" } },
      },
    ],
  },

  string: {
    // A text does not cross a line break; an unclosed one ends at the end of its line.
    name: "string.quoted.double.lab",
    begin: '"',
    beginCaptures: { 0: { name: "punctuation.definition.string.begin.lab" } },
    end: '(")|$',
    endCaptures: { 1: { name: "punctuation.definition.string.end.lab" } },
    patterns: [
      { name: "constant.character.escape.lab", match: '\\\\["\\\\nt{}]' },
      { name: "invalid.illegal.escape.lab", match: "\\\\." },
    ],
  },

  number: {
    patterns: [
      { name: "constant.numeric.float.lab", match: `\\b\\d+\\.\\d+${NOT_WORD}` },
      { name: "constant.numeric.integer.lab", match: `\\b\\d+${NOT_WORD}` },
    ],
  },

  quantity: {
    // `12.5 mm`, `250 mm/s`, `6min`: a number and, on the same line, its unit.
    name: "meta.quantity.lab",
    match: `(${NUMBER})${H}*${UNIT}`,
    captures: { 1: { patterns: [include("number")] }, ...unitCaptures(2) },
  },

  boolean: {
    match: `\\b(?:(true)|(false))${NOT_WORD}`,
    captures: {
      1: { name: "constant.language.boolean.true.lab" },
      2: { name: "constant.language.boolean.false.lab" },
    },
  },

  keywords: {
    patterns: [
      ...CONTROL_KEYWORDS.map((w) => ({ name: `keyword.control.${w}.lab`, match: kw([w]) })),
      ...STEP_KEYWORDS.map((w) => ({ name: `keyword.other.step.${w}.lab`, match: kw([w]) })),
      {
        name: "keyword.other.step.speed.lab",
        match: `(?<![.\\w])speed${NOT_WORD}(?!${H}*(?::(?!:)|=(?!=)))`,
      },
      ...DECLARATION_KEYWORDS.map((w) => ({ name: `keyword.declaration.${w}.lab`, match: kw([w]) })),
    ],
  },

  operators: {
    patterns: [
      { name: "keyword.operator.logical.lab", match: kw(OPERATOR_KEYWORDS) },
      { name: "keyword.operator.comparison.lab", match: "==|!=|<=|>=|<|>" },
      { name: "keyword.operator.assignment.lab", match: "=" },
      { name: "keyword.operator.arithmetic.lab", match: "[-+*/]" },
    ],
  },

  punctuation: {
    patterns: [
      { name: "punctuation.separator.comma.lab", match: "," },
      { name: "punctuation.terminator.statement.lab", match: ";" },
      { name: "punctuation.separator.namespace.lab", match: "::" },
      { name: "punctuation.separator.colon.lab", match: ":" },
    ],
  },

  // `in FRAME` after a pose: `in world`, `in mg.base`, `in inst`, `in sealer.marker`.
  frame: {
    name: "meta.frame.lab",
    match: `\\b(in)${H}+(${ID})((?:${H}*\\.${H}*${RAW_ID})*)`,
    captures: {
      1: { name: "keyword.control.in.lab" },
      2: { patterns: [include("frame-name")] },
      3: { patterns: [include("frame-member")] },
    },
  },
  "frame-name": {
    patterns: [
      { name: "variable.language.frame.lab", match: `\\b(?:${alt(LANGUAGE_FRAMES)})${NOT_WORD}` },
      { name: "variable.other.frame.lab", match: RAW_ID },
    ],
  },
  "frame-member": {
    patterns: [
      { name: "punctuation.accessor.lab", match: "\\." },
      { name: "variable.language.frame.lab", match: `\\b(?:${alt(FRAME_MEMBERS)})${NOT_WORD}` },
      { name: "variable.other.frame.lab", match: RAW_ID },
    ],
  },

  // `5 of microplate_96`: a count of a labware kind.
  "of-labware": {
    match: `\\b(of)${H}+(${ID})`,
    captures: {
      1: { name: "keyword.declaration.of.lab" },
      2: { name: "entity.name.type.labware.lab" },
    },
  },

  member: {
    // The name is optional so that a half-typed `s.` is not shown as an error.
    match: `(\\.)(?:${H}*(${RAW_ID}))?`,
    captures: {
      1: { name: "punctuation.accessor.lab" },
      2: { name: "variable.other.property.lab" },
    },
  },

  "builtin-call": {
    name: "meta.function-call.lab",
    begin: `\\b(${alt(BUILTIN_FUNCTIONS)})${H}*(\\()`,
    beginCaptures: {
      1: { name: "support.function.$1.lab" },
      2: { name: "punctuation.section.arguments.begin.lab" },
    },
    end: "\\)",
    endCaptures: { 0: { name: "punctuation.section.arguments.end.lab" } },
    patterns: [include("arguments")],
  },
  call: {
    name: "meta.function-call.lab",
    begin: `(${ID})${H}*(\\()`,
    beginCaptures: {
      1: { name: "variable.function.lab" },
      2: { name: "punctuation.section.arguments.begin.lab" },
    },
    end: "\\)",
    endCaptures: { 0: { name: "punctuation.section.arguments.end.lab" } },
    patterns: [include("arguments")],
  },
  arguments: {
    patterns: [
      include("comments"),
      {
        // A named argument: `x: 250 mm`.
        match: `\\b(${RAW_ID})${H}*(:)(?!:)`,
        captures: {
          1: { name: "variable.parameter.lab" },
          2: { name: "punctuation.separator.colon.lab" },
        },
      },
      include("expression"),
    ],
  },

  // `(10, 20, 0) mm` is a point with a unit; `(a + b)` is grouping.
  tuple: {
    name: "meta.tuple.lab",
    begin: "\\(",
    beginCaptures: { 0: { name: "punctuation.section.parens.begin.lab" } },
    end: `(\\))(?:${H}*${UNIT})?`,
    endCaptures: { 1: { name: "punctuation.section.parens.end.lab" }, ...unitCaptures(2) },
    patterns: [include("comments"), include("expression")],
  },

  brackets: {
    name: "meta.brackets.lab",
    begin: "\\[",
    beginCaptures: { 0: { name: "punctuation.section.brackets.begin.lab" } },
    end: "\\]",
    endCaptures: { 0: { name: "punctuation.section.brackets.end.lab" } },
    patterns: [include("comments"), include("expression")],
  },

  identifier: { name: "variable.other.lab", match: RAW_ID },

  expression: {
    patterns: [
      include("comments"),
      include("string"),
      include("of-labware"),
      include("frame"),
      include("builtin-call"),
      include("call"),
      include("tuple"),
      include("brackets"),
      include("quantity"),
      include("number"),
      include("boolean"),
      include("operators"),
      include("keywords"),
      include("member"),
      include("punctuation"),
      include("identifier"),
      // Anything else is not Lab (`@`, `#`, a stray `)`): the parser rejects it.
      { name: "invalid.illegal.character.lab", match: "[^\\s]" },
    ],
  },

  // -------------------------------------------------------------------------------------------
  // Top level and declarations

  use: {
    // `use std::labware::microplate_96`, `use std::arms::{ur5e, mg400}`, `use "cells/common.lab"`.
    name: "meta.use.lab",
    begin: "\\b(use)\\b",
    beginCaptures: { 1: { name: "keyword.declaration.use.lab" } },
    // At the end of its line; or, after an unclosed block of signatures, at the next top-level item.
    end: `(;)|$|(?=^\\s*(?:${alt(byLength(TOP_LEVEL))})${NOT_WORD})`,
    endCaptures: { 1: { name: "punctuation.terminator.statement.lab" } },
    patterns: [
      include("comments"),
      include("string"),
      include("script-signatures"),
      { name: "entity.name.namespace.lab", match: `${RAW_ID}(?=${H}*::)` },
      { name: "punctuation.separator.namespace.lab", match: "::" },
      { name: "keyword.operator.wildcard.lab", match: "\\*" },
      {
        name: "meta.use.group.lab",
        begin: "\\{",
        beginCaptures: { 0: { name: "punctuation.section.braces.begin.lab" } },
        end: "\\}",
        endCaptures: { 0: { name: "punctuation.section.braces.end.lab" } },
        patterns: [
          include("comments"),
          { name: "punctuation.separator.comma.lab", match: "," },
          { name: "entity.name.type.lab", match: RAW_ID },
        ],
      },
      { name: "entity.name.type.lab", match: RAW_ID },
    ],
  },

  "lab-header": {
    match: `\\b(lab)${H}+(${ID})`,
    captures: {
      1: { name: "keyword.declaration.lab.lab" },
      2: { name: "entity.name.namespace.lab" },
    },
  },

  // `KIND NAME[: MODEL]`, then a block. One rule per kind, so that each gets its own scopes.
  declaration: {
    patterns: [
      ...KINDS.map((kind) => {
        const dashed = kind.replace(/_/g, "-");
        return {
          name: "meta.declaration.lab",
          match: `\\b(${kind})${H}+(${ID})(?:${H}*(:)${H}*(${ID})?)?`,
          captures: {
            1: { name: `storage.type.${dashed}.lab` },
            2: { name: `entity.name.type.${dashed}.lab` },
            3: { name: "punctuation.separator.colon.lab" },
            4: { name: "entity.other.inherited-class.lab" },
          },
        };
      }),
      {
        // A kind the grammar does not know (a misspelling, or a kind added later): still a
        // declaration when a block follows on the same line.
        name: "meta.declaration.lab",
        match: `\\b(${ID})${H}+(${ID})(?:${H}*(:)${H}*(${ID}))?(?=${H}*\\{)`,
        captures: {
          1: { name: "storage.type.lab" },
          2: { name: "entity.name.type.lab" },
          3: { name: "punctuation.separator.colon.lab" },
          4: { name: "entity.other.inherited-class.lab" },
        },
      },
    ],
  },

  // The entries of a declaration's block.
  "action-entry": {
    // `action run takes 45 s [as ROLE]`
    match: `\\b(action)${H}+(${ID})(?:${H}+(takes)${NOT_WORD})?`,
    captures: {
      1: { name: "keyword.declaration.action.lab" },
      2: { name: "entity.name.function.action.lab" },
      3: { name: "keyword.declaration.takes.lab" },
    },
  },
  "action-role": {
    match: `\\b(as)${H}+(${ID})`,
    captures: {
      1: { name: "keyword.declaration.as.lab" },
      2: { name: "support.constant.role.lab" },
    },
  },
  field: {
    patterns: [
      {
        // `name: value`, and `tool: probe { ... }` where `probe` is the kind of a sub-structure.
        name: "meta.field.lab",
        match: `\\b(${RAW_ID})${H}*(:)(?!:)(?:${H}*(${ID})(?=${H}*\\{))?`,
        captures: {
          1: { name: "variable.other.property.lab" },
          2: { name: "punctuation.separator.key-value.lab" },
          3: { name: "support.type.lab" },
        },
      },
      {
        // `"A": pose(...)`, `0: pose(...)`
        name: "meta.field.lab",
        match: `(${STRING_TEXT}|\\b\\d+${NOT_WORD})${H}*(:)(?!:)`,
        captures: {
          1: { name: "variable.other.property.lab", patterns: [include("string"), include("number")] },
          2: { name: "punctuation.separator.key-value.lab" },
        },
      },
    ],
  },
  "sub-block": {
    // `touch in marker { ... }`: a named block, optionally in a frame.
    match: `\\b(${ID})(?:${H}+(in)${H}+(${ID})((?:${H}*\\.${H}*${RAW_ID})*))?(?=${H}*\\{)`,
    captures: {
      1: { name: "variable.other.property.lab" },
      2: { name: "keyword.control.in.lab" },
      3: { patterns: [include("frame-name")] },
      4: { patterns: [include("frame-member")] },
    },
  },
  "declaration-block": {
    name: "meta.block.lab",
    begin: "\\{",
    beginCaptures: { 0: { name: "punctuation.section.block.begin.lab" } },
    end: "\\}",
    endCaptures: { 0: { name: "punctuation.section.block.end.lab" } },
    patterns: [
      include("comments"),
      include("declaration"),
      include("action-entry"),
      include("action-role"),
      include("field"),
      include("sub-block"),
      include("declaration-block"),
      include("expression"),
    ],
  },

  // -------------------------------------------------------------------------------------------
  // Script functions: `script fn NAME(PARAMS) -> TYPE { RHAI }`, and the signatures of the
  // functions of a Rhai file, `use "rules.rhai" { fn NAME(PARAMS) -> TYPE ... }`.

  script: {
    name: "meta.function.script.lab",
    begin: `\\b(script)${NOT_WORD}`,
    beginCaptures: { 1: { name: "keyword.declaration.script.lab" } },
    // After its body; or, when the body is missing, where the next top-level item starts.
    end: `(?<=\\})|(?=^\\s*(?:${alt(byLength(TOP_LEVEL))})${NOT_WORD})`,
    patterns: [include("comments"), include("signature"), include("script-body"), include("invalid")],
  },
  "script-signatures": {
    // The block of signatures after `use "rules.rhai"`.
    name: "meta.use.signatures.lab",
    begin: `(?<=")${H}*(\\{)`,
    beginCaptures: { 1: { name: "punctuation.section.braces.begin.lab" } },
    // Unclosed, it ends where the next top-level item starts.
    end: `(\\})|(?=^\\s*(?:${alt(byLength(TOP_LEVEL))})${NOT_WORD})`,
    endCaptures: { 1: { name: "punctuation.section.braces.end.lab" } },
    patterns: [
      include("comments"),
      include("signature"),
      { name: "punctuation.separator.comma.lab", match: "," },
      { name: "punctuation.terminator.statement.lab", match: ";" },
      include("invalid"),
    ],
  },
  signature: {
    // `fn NAME(PARAMS) -> TYPE`, the parameters written as a protocol's.
    patterns: [
      {
        match: `\\b(fn)${NOT_WORD}(?:${H}*(${ID}))?`,
        captures: {
          1: { name: "keyword.declaration.fn.lab" },
          2: { name: "entity.name.function.script.lab" },
        },
      },
      include("parameters"),
      {
        // `-> text`, `-> list<length>`, `-> pose in mg.base`: the type's arguments and frame follow.
        match: `(->)(?:${H}*(${ID}))?`,
        captures: {
          1: { name: "keyword.operator.arrow.lab" },
          2: { name: "entity.name.type.lab" },
        },
      },
      include("type-arguments"),
      include("frame"),
    ],
  },
  "script-body": {
    // The body is Rhai. It ends at the brace that closes it: braces nest, and those in Rhai's
    // strings, characters and comments do not count (as `script_body` in lab.pest reads it).
    begin: "\\{",
    beginCaptures: { 0: { name: "punctuation.section.block.begin.lab" } },
    end: rhaiEnd("\\}"),
    endCaptures: { 1: { name: "punctuation.section.block.end.lab" } },
    contentName: "meta.embedded.block.rhai source.rhai",
    patterns: [include("rhai")],
  },
  invalid: { name: "invalid.illegal.character.lab", match: "[^\\s]" },

  // -------------------------------------------------------------------------------------------
  // Rhai, inside a script body. Its scopes end in `.rhai`.

  rhai: {
    patterns: [
      include("rhai-comments"),
      include("rhai-string"),
      include("rhai-template"),
      include("rhai-char"),
      include("rhai-braces"),
      include("rhai-number"),
      include("rhai-function"),
      include("rhai-keywords"),
      include("rhai-call"),
      include("rhai-operators"),
      include("rhai-punctuation"),
      { name: "variable.other.rhai", match: RAW_ID },
    ],
  },
  "rhai-comments": {
    patterns: [
      {
        name: "comment.line.documentation.rhai",
        begin: "//[/!](?!/)",
        beginCaptures: { 0: { name: "punctuation.definition.comment.rhai" } },
        end: "$",
      },
      {
        name: "comment.line.double-slash.rhai",
        begin: "//",
        beginCaptures: { 0: { name: "punctuation.definition.comment.rhai" } },
        end: "$",
      },
      include("rhai-block-comment"),
    ],
  },
  "rhai-block-comment": {
    // Rhai's block comments nest.
    name: "comment.block.rhai",
    begin: "/\\*",
    beginCaptures: { 0: { name: "punctuation.definition.comment.begin.rhai" } },
    end: rhaiEnd("\\*/"),
    endCaptures: { 1: { name: "punctuation.definition.comment.end.rhai" } },
    patterns: [include("rhai-block-comment")],
  },
  "rhai-string": {
    // "text": it ends at its line's end unless the line ends in `\\` (a continued string).
    name: "string.quoted.double.rhai",
    begin: '"',
    beginCaptures: { 0: { name: "punctuation.definition.string.begin.rhai" } },
    // (vscode-textmate gives each line with its newline, and `$` also matches after it: hence `\\n`.)
    end: `(")|(?<![\\\\\\n])$|${RHAI_STOP}`,
    endCaptures: { 1: { name: "punctuation.definition.string.end.rhai" } },
    // A doubled quote is a quote (Rhai's tokenizer), so the end is tried after the escapes.
    applyEndPatternLast: true,
    patterns: [include("rhai-escape"), { name: "constant.character.escape.rhai", match: '""' }],
  },
  "rhai-escape": {
    // (`[^\\n]`, not `.`: the line's own newline is not escaped, and a `\\` at the end of a line
    // continues the string on the next.)
    name: "constant.character.escape.rhai",
    match: "\\\\(?:x[0-9A-Fa-f]{2}|u[0-9A-Fa-f]{4}|U[0-9A-Fa-f]{8}|[^\\n]|$)",
  },
  "rhai-template": {
    // `text ${expression} text`, over any number of lines; no escapes but a doubled backtick.
    name: "string.template.rhai",
    begin: "`",
    beginCaptures: { 0: { name: "punctuation.definition.string.begin.rhai" } },
    end: rhaiEnd("`"),
    endCaptures: { 1: { name: "punctuation.definition.string.end.rhai" } },
    applyEndPatternLast: true,
    patterns: [
      { name: "constant.character.escape.rhai", match: "``" },
      {
        name: "meta.interpolation.rhai",
        begin: "\\$\\{",
        beginCaptures: { 0: { name: "punctuation.section.interpolation.begin.rhai" } },
        end: rhaiEnd("\\}"),
        endCaptures: { 1: { name: "punctuation.section.interpolation.end.rhai" } },
        contentName: "meta.embedded.line.rhai",
        patterns: [include("rhai")],
      },
    ],
  },
  "rhai-char": {
    name: "string.quoted.single.char.rhai",
    match: "(')((?:\\\\(?:x[0-9A-Fa-f]{2}|u[0-9A-Fa-f]{4}|U[0-9A-Fa-f]{8}|.)|[^'\\\\]))(')",
    captures: {
      1: { name: "punctuation.definition.string.begin.rhai" },
      2: { patterns: [include("rhai-escape")] },
      3: { name: "punctuation.definition.string.end.rhai" },
    },
  },
  "rhai-braces": {
    // A block, or an object map `#{ a: 1 }`.
    name: "meta.braces.rhai",
    begin: "(#)?(\\{)",
    beginCaptures: {
      1: { name: "punctuation.definition.map.rhai" },
      2: { name: "punctuation.section.braces.begin.rhai" },
    },
    end: rhaiEnd("\\}"),
    endCaptures: { 1: { name: "punctuation.section.braces.end.rhai" } },
    patterns: [include("rhai")],
  },
  "rhai-number": {
    patterns: [
      { name: "constant.numeric.integer.hexadecimal.rhai", match: `\\b0x[0-9A-Fa-f_]+${NOT_WORD}` },
      { name: "constant.numeric.integer.octal.rhai", match: `\\b0o[0-7_]+${NOT_WORD}` },
      { name: "constant.numeric.integer.binary.rhai", match: `\\b0b[01_]+${NOT_WORD}` },
      {
        name: "constant.numeric.float.rhai",
        match: `\\b\\d[\\d_]*(?:\\.\\d[\\d_]*(?:[eE][+-]?\\d+)?|[eE][+-]?\\d+)${NOT_WORD}`,
      },
      { name: "constant.numeric.integer.rhai", match: `\\b\\d[\\d_]*${NOT_WORD}` },
    ],
  },
  "rhai-function": {
    // `fn helper(x)`, `private fn helper(x)`: a function of the body's own.
    match: `\\b(fn)${H}+(${RAW_ID})`,
    captures: {
      1: { name: "storage.type.function.rhai" },
      2: { name: "entity.name.function.rhai" },
    },
  },
  "rhai-keywords": {
    patterns: [
      { name: "keyword.control.rhai", match: kw(RHAI_CONTROL_KEYWORDS) },
      { name: "keyword.control.import.rhai", match: kw(RHAI_MODULE_KEYWORDS) },
      { name: "storage.type.rhai", match: kw(RHAI_STORAGE_KEYWORDS) },
      { name: "storage.type.function.rhai", match: kw(["fn"]) },
      { name: "storage.modifier.rhai", match: kw(RHAI_MODIFIERS) },
      { name: "variable.language.this.rhai", match: kw(["this"]) },
      {
        match: `\\b(?:(true)|(false))${NOT_WORD}`,
        captures: {
          1: { name: "constant.language.boolean.true.rhai" },
          2: { name: "constant.language.boolean.false.rhai" },
        },
      },
    ],
  },
  "rhai-call": {
    // `contains(l)`, `l.make_upper()`, `Fn("f")`, `f.call(x)`, `f!(x)`.
    match: `(${RAW_ID})(!)?(?=${H}*\\()`,
    captures: {
      1: { name: "meta.function-call.rhai entity.name.function.rhai" },
      2: { name: "meta.function-call.rhai punctuation.definition.macro.rhai" },
    },
  },
  "rhai-operators": {
    patterns: [
      { name: "keyword.operator.arrow.rhai", match: "=>" },
      { name: "keyword.operator.range.rhai", match: "\\.\\.=?" },
      { name: "keyword.operator.null-coalescing.rhai", match: "\\?\\?" },
      { name: "keyword.operator.comparison.rhai", match: "==|!=|<=|>=|<(?!<)|(?<!>)>(?!>)" },
      { name: "keyword.operator.logical.rhai", match: "&&|\\|\\||!" },
      { name: "keyword.operator.assignment.compound.rhai", match: "(?:\\*\\*|<<|>>|[-+*/%&|^])=" },
      { name: "keyword.operator.assignment.rhai", match: "=" },
      { name: "keyword.operator.bitwise.rhai", match: "<<|>>|[&|^]" },
      { name: "keyword.operator.arithmetic.rhai", match: "\\*\\*|[-+*/%]" },
    ],
  },
  "rhai-punctuation": {
    patterns: [
      { name: "punctuation.separator.namespace.rhai", match: "::" },
      { name: "punctuation.accessor.optional.rhai", match: "\\?[.\\[]" },
      { name: "punctuation.accessor.rhai", match: "\\." },
      { name: "punctuation.separator.comma.rhai", match: "," },
      { name: "punctuation.terminator.statement.rhai", match: ";" },
      { name: "punctuation.separator.colon.rhai", match: ":" },
      { name: "punctuation.section.parens.begin.rhai", match: "\\(" },
      { name: "punctuation.section.parens.end.rhai", match: "\\)" },
      { name: "punctuation.section.brackets.begin.rhai", match: "\\[" },
      { name: "punctuation.section.brackets.end.rhai", match: "\\]" },
    ],
  },

  // -------------------------------------------------------------------------------------------
  // Protocols and statements

  protocol: {
    name: "meta.protocol.lab",
    begin: `\\b(protocol)${NOT_WORD}(?:${H}+(${ID}))?`,
    beginCaptures: {
      1: { name: "keyword.declaration.protocol.lab" },
      2: { name: "entity.name.function.protocol.lab" },
    },
    // After its body; or, when the body is missing, where the next top-level item starts.
    end: `(?<=\\})|(?=^\\s*(?:${alt(byLength(TOP_LEVEL))})${NOT_WORD})`,
    patterns: [include("comments"), include("parameters"), include("statement-block")],
  },
  parameters: {
    name: "meta.parameters.lab",
    begin: "\\(",
    beginCaptures: { 0: { name: "punctuation.section.parameters.begin.lab" } },
    end: "\\)",
    endCaptures: { 0: { name: "punctuation.section.parameters.end.lab" } },
    patterns: [
      include("comments"),
      {
        // `cycles: count`
        match: `\\b(${ID})${H}*(:)(?!:)${H}*(${ID})?`,
        captures: {
          1: { name: "variable.parameter.lab" },
          2: { name: "punctuation.separator.colon.lab" },
          3: { name: "entity.name.type.lab" },
        },
      },
      include("type-arguments"),
      include("expression"),
    ],
  },
  "type-arguments": {
    // `list<station>`, `map<list<length>>`, `list<pose in mg.base>` in a parameter's, a `let`'s or
    // a script function's type.
    begin: `(?<=${WORD_CHAR})${H}*(<)(?=${H}*${RAW_ID}(?:${H}+in${H}+${RAW_ID}(?:${H}*\\.${H}*${RAW_ID})*)?${H}*[,<>])`,
    beginCaptures: { 1: { name: "punctuation.definition.type-arguments.begin.lab" } },
    end: ">",
    endCaptures: { 0: { name: "punctuation.definition.type-arguments.end.lab" } },
    patterns: [
      include("type-arguments"),
      { name: "punctuation.separator.comma.lab", match: "," },
      include("frame"),
      { name: "entity.name.type.lab", match: RAW_ID },
    ],
  },

  "statement-block": {
    name: "meta.block.statements.lab",
    begin: "\\{",
    beginCaptures: { 0: { name: "punctuation.section.block.begin.lab" } },
    end: "\\}",
    endCaptures: { 0: { name: "punctuation.section.block.end.lab" } },
    patterns: [include("comments"), include("statement"), include("statement-block"), include("expression")],
  },
  statement: {
    patterns: [
      {
        // `for s in LIST`: the `in` of a loop, not a frame.
        match: `\\b(for)${H}+(${ID})${H}+(in)${NOT_WORD}`,
        captures: {
          1: { name: "keyword.control.for.lab" },
          2: { name: "variable.other.definition.lab" },
          3: { name: "keyword.control.in.lab" },
        },
      },
      {
        // `let x[: TYPE] = ...`
        match: `\\b(let)${H}+(${ID})(?:${H}*(:)${H}*(${ID}))?`,
        captures: {
          1: { name: "keyword.declaration.let.lab" },
          2: { name: "variable.other.definition.lab" },
          3: { name: "punctuation.separator.colon.lab" },
          4: { name: "entity.name.type.lab" },
        },
      },
      {
        // `pick plate: microplate_96 from ...`, `grip plate: microplate_96 with ...`
        match: `\\b(pick|grip)${H}+(${ID})${H}*(:)${H}*(${ID})`,
        captures: {
          1: { name: "keyword.other.step.$1.lab" },
          2: { name: "variable.other.lab" },
          3: { name: "punctuation.separator.colon.lab" },
          4: { name: "entity.name.type.labware.lab" },
        },
      },
      {
        // `localize s using cv + touch`
        match: `\\b(using)${H}+(${ID}(?:${H}*\\+${H}*${ID})*)`,
        captures: {
          1: { name: "keyword.other.step.using.lab" },
          2: {
            patterns: [
              { name: "keyword.operator.arithmetic.lab", match: "\\+" },
              { name: "support.constant.strategy.lab", match: RAW_ID },
            ],
          },
        },
      },
      {
        // `scan qr on table`
        match: `\\b(scan)${H}+(${ID})`,
        captures: {
          1: { name: "keyword.other.step.scan.lab" },
          2: { name: "support.constant.code.lab" },
        },
      },
      {
        // `STATION.ACTION` standing alone as a statement: `s.run`, `sealer.seal on failure retry 1`.
        name: "meta.function-call.action.lab",
        match:
          `(?:^|(?<=[{;]))${H}*(${ID})((?:${H}*\\.${H}*${RAW_ID})+)` +
          `(?=${H}*(?:$|[;}]|//|/\\*|(?:on|recover)${NOT_WORD}))`,
        captures: {
          1: { name: "variable.other.lab" },
          2: {
            patterns: [
              {
                match: `(\\.)${H}*(${RAW_ID})$`,
                captures: {
                  1: { name: "punctuation.accessor.lab" },
                  2: { name: "entity.name.function.action.lab" },
                },
              },
              include("member"),
            ],
          },
        },
      },
    ],
  },
};

const grammar = {
  information_for_contributors: [
    "This file is generated by scripts/build-grammar.mjs: edit that script, then run `npm run build:grammar`.",
  ],
  $schema: "https://raw.githubusercontent.com/martinring/tmlanguage/master/tmlanguage.json",
  name: "Lab",
  scopeName: "source.lab",
  fileTypes: ["lab"],
  patterns: [
    include("comments"),
    include("use"),
    include("lab-header"),
    include("protocol"),
    include("script"),
    include("declaration"),
    include("declaration-block"),
    include("expression"),
  ],
  repository,
};

const text = JSON.stringify(grammar, null, 2) + "\n";

if (process.argv[1] && resolve(process.argv[1]) === fileURLToPath(import.meta.url)) {
  if (process.argv.includes("--check")) {
    let current = "";
    try {
      current = readFileSync(OUT, "utf8");
    } catch {
      // missing: reported below
    }
    if (current !== text) {
      console.error(`${OUT} is not what scripts/build-grammar.mjs produces: run \`npm run build:grammar\`.`);
      process.exit(1);
    }
    console.log("syntaxes/lab.tmLanguage.json is up to date");
  } else {
    writeFileSync(OUT, text);
    console.log(`wrote ${OUT}`);
  }
}

export { text as GRAMMAR_JSON };
