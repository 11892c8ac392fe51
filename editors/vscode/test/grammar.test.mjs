// Checks of the TextMate grammar beyond the scope assertions of test/unit and the snapshots of
// test/snap: that it is what scripts/build-grammar.mjs produces, that every rule compiles and
// resolves, that its word lists agree with the language's implementation, and that every Lab file
// of the repository tokenizes cleanly with it.
import assert from "node:assert/strict";
import { existsSync, readdirSync, readFileSync } from "node:fs";
import { createRequire } from "node:module";
import { basename, join } from "node:path";
import { describe, test } from "node:test";
import * as build from "../scripts/build-grammar.mjs";
import { GRAMMAR_PATH, ROOT, loadGrammar, tokenize } from "./tokenizer.mjs";

const require = createRequire(import.meta.url);
const oniguruma = require("vscode-oniguruma");
const REPO = join(ROOT, "..", "..");
const grammarJson = JSON.parse(readFileSync(GRAMMAR_PATH, "utf8"));
const pkg = JSON.parse(readFileSync(join(ROOT, "package.json"), "utf8"));
const grammar = await loadGrammar();

/** The repository's file, or undefined when this checkout does not have it. */
const repoFile = (path) => (existsSync(join(REPO, path)) ? readFileSync(join(REPO, path), "utf8") : undefined);
const labFiles = (dir) =>
  existsSync(join(REPO, dir))
    ? readdirSync(join(REPO, dir))
        .filter((f) => f.endsWith(".lab"))
        .sort()
        .map((f) => join(dir, f))
    : [];

function* rules(node) {
  if (Array.isArray(node)) for (const n of node) yield* rules(n);
  else if (node && typeof node === "object") {
    yield node;
    for (const value of Object.values(node)) yield* rules(value);
  }
}

describe("the grammar file", () => {
  test("is what scripts/build-grammar.mjs produces (run `npm run build:grammar`)", () => {
    assert.equal(readFileSync(GRAMMAR_PATH, "utf8"), build.GRAMMAR_JSON);
  });

  test("is the one package.json contributes, for the language `lab`", () => {
    const [contributed] = pkg.contributes.grammars;
    assert.equal(contributed.scopeName, "source.lab");
    assert.equal(contributed.language, "lab");
    assert.equal(join(ROOT, contributed.path), GRAMMAR_PATH);
    assert.equal(grammarJson.scopeName, "source.lab");
    const [language] = pkg.contributes.languages;
    assert.deepEqual(language.extensions, [".lab"]);
    assert.ok(existsSync(join(ROOT, language.configuration)));
  });

  test("has regular expressions that all compile in Oniguruma", async () => {
    await grammar.tokenizeLine("", null); // the WebAssembly module is loaded by now
    let count = 0;
    for (const rule of rules(grammarJson)) {
      for (const key of ["match", "begin", "end", "while"]) {
        if (typeof rule[key] !== "string") continue;
        count++;
        assert.doesNotThrow(() => new oniguruma.OnigScanner([rule[key]]).dispose(), `${key}: ${rule[key]}`);
      }
    }
    assert.ok(count > 40, `only ${count} expressions`);
  });

  test("includes only rules that exist, and uses every rule", () => {
    const names = new Set(Object.keys(grammarJson.repository));
    const used = new Set();
    for (const rule of rules(grammarJson)) {
      if (typeof rule.include !== "string") continue;
      assert.match(rule.include, /^#/, `only local includes: ${rule.include}`);
      const name = rule.include.slice(1);
      assert.ok(names.has(name), `#${name} is not in the repository`);
      used.add(name);
    }
    assert.deepEqual([...names].filter((n) => !used.has(n)), [], "unused rules");
  });

  test("names every scope with the .lab suffix, and Rhai's with .rhai", () => {
    // (The grammar's own `name` is its display name, not a scope.) The Rhai of script bodies is
    // embedded: its rules are the `rhai*` ones, entered only through `script-body`.
    const scopes = (node) =>
      [...rules(node)].flatMap((rule) =>
        [rule.name, rule.contentName].filter((n) => typeof n === "string").flatMap((n) => n.split(" ")),
      );
    const { "script-body": body, ...lab } = grammarJson.repository;
    const rhai = Object.fromEntries(Object.entries(lab).filter(([key]) => key.startsWith("rhai")));
    for (const key of Object.keys(rhai)) delete lab[key];
    assert.ok(Object.keys(rhai).length > 5, "no Rhai rules");
    for (const scope of scopes([grammarJson.patterns, lab])) assert.match(scope, /\.lab$/, scope);
    for (const scope of scopes(rhai)) assert.match(scope, /\.rhai$/, scope);
    assert.equal(body.contentName, "meta.embedded.block.rhai source.rhai");
    assert.deepEqual(body.patterns, [{ include: "#rhai" }]);
    for (const scope of scopes([{ ...body, contentName: undefined, patterns: undefined }])) assert.match(scope, /\.lab$/, scope);
    // Only the body (and Rhai's own rules) include Rhai.
    for (const [key, rule] of Object.entries(lab)) {
      for (const r of rules(rule)) assert.ok(!(r.include ?? "").startsWith("#rhai"), `${key} includes ${r.include}`);
    }
  });
});

describe("the word lists agree with the implementation", () => {
  test("keywords: labflow_grammar::KEYWORDS (grammar/src/lib.rs)", (t) => {
    const lib = repoFile("grammar/src/lib.rs");
    if (!lib) return t.skip("grammar/src/lib.rs is not in this checkout");
    const list = /pub const KEYWORDS: &\[&str\] = &\[([^\]]*)\]/.exec(lib);
    assert.ok(list, "KEYWORDS not found in grammar/src/lib.rs");
    const keywords = [...list[1].matchAll(/"([^"]+)"/g)].map((m) => m[1]).sort();
    assert.deepEqual([...build.KEYWORDS].sort(), keywords, "update the keyword lists in scripts/build-grammar.mjs");
  });

  test("units: UNITS (interpreter/src/units.rs)", (t) => {
    const units = repoFile("interpreter/src/units.rs");
    if (!units) return t.skip("interpreter/src/units.rs is not in this checkout");
    const table = /pub const UNITS: &\[UnitDef\] = &\[([\s\S]*?)\n\];/.exec(units);
    assert.ok(table, "UNITS not found in interpreter/src/units.rs");
    const names = [...table[1].matchAll(/(?:unit\(|name: )"([^"]+)"/g)].map((m) => m[1]).sort();
    assert.deepEqual(Object.values(build.UNIT_FAMILIES).flat().sort(), names, "update UNIT_FAMILIES in scripts/build-grammar.mjs");
  });

  test("declaration kinds: the schema (interpreter/src/schema.rs)", (t) => {
    const schema = repoFile("interpreter/src/schema.rs");
    if (!schema) return t.skip("interpreter/src/schema.rs is not in this checkout");
    const kinds = [...schema.matchAll(/^\s*keyword: "([a-z_]+)",/gm)].map((m) => m[1]).sort();
    assert.ok(kinds.length > 0, "no kinds found in interpreter/src/schema.rs");
    assert.deepEqual([...build.KINDS].sort(), kinds, "update CELL_KINDS/MODEL_KINDS in scripts/build-grammar.mjs");
  });

  test("every keyword is highlighted as one where a statement may use it", () => {
    for (const word of [...build.KEYWORDS, ...build.CONTEXTUAL_KEYWORDS]) {
      const { lines } = tokenize(grammar, `protocol p() {\n  x ${word} y\n}`);
      const token = lines[1].tokens.find((tk) => tk.text === word);
      assert.ok(token, word);
      assert.ok(
        token.scopes.some((s) => /^(keyword|constant\.language)\./.test(s)),
        `${word}: ${token.scopes.join(" ")}`,
      );
    }
  });
});

describe("the repository's Lab files", () => {
  const examples = [...labFiles("protocols"), ...labFiles("stdlib")];
  const fixtures = labFiles("tests/fixtures");

  test("exist", () => {
    assert.ok(examples.length >= 3, "no examples found in protocols/ and stdlib/");
  });

  for (const file of [...examples, ...fixtures]) {
    // The E00xx fixtures are syntax errors on purpose: they only have to tokenize.
    const wellFormed = !/^E00\d\d/.test(basename(file));
    const what = wellFormed ? "with every part of it scoped, nothing invalid and nothing left open" : "with every part of it scoped";
    test(`${file} tokenizes ${what}`, () => {
      const { lines, stack } = tokenize(grammar, repoFile(file));
      lines.forEach(({ tokens }, i) => {
        for (const tk of tokens) {
          if (!tk.text.trim()) continue;
          const where = `${file}:${i + 1}:${tk.startIndex + 1} ${JSON.stringify(tk.text)}`;
          assert.ok(tk.scopes.some((s) => !s.startsWith("meta.") && s !== "source.lab"), `${where} has no scope`);
          if (wellFormed) assert.ok(!tk.scopes.some((s) => s.startsWith("invalid.")), `${where}: ${tk.scopes.join(" ")}`);
        }
      });
      if (wellFormed) assert.equal(stack.depth, 1, `${file} ends inside an unclosed block, string or comment`);
    });
  }

  test("the snapshot copies in test/snap are the current examples (else `npm run sync-examples`)", (t) => {
    const stale = [];
    for (const file of readdirSync(join(ROOT, "test", "snap")).filter((f) => f.endsWith(".lab"))) {
      const original = repoFile(join("protocols", file)) ?? repoFile(join("stdlib", file));
      if (original !== undefined && original !== readFileSync(join(ROOT, "test", "snap", file), "utf8")) stale.push(file);
    }
    // A changed example should not fail the repository's CI from here; the copies are still
    // valid tests of the grammar. Say so loudly instead.
    if (stale.length > 0) t.diagnostic(`stale snapshot copies: ${stale.join(", ")}; run \`npm run sync-examples\``);
  });

  test("every snapshot test has its committed .snap", () => {
    const dir = join(ROOT, "test", "snap");
    const sources = readdirSync(dir).filter((f) => f.endsWith(".lab"));
    assert.ok(sources.length >= 3);
    for (const f of sources) assert.ok(existsSync(join(dir, `${f}.snap`)), `${f}.snap is missing: run \`npm run test:snap:update\``);
    for (const f of readdirSync(dir).filter((f) => f.endsWith(".snap"))) {
      assert.ok(sources.includes(basename(f, ".snap")), `${f} has no source`);
    }
  });
});
