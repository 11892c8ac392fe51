// Loads the extension's TextMate grammar with the same engine VS Code uses (vscode-textmate and
// the Oniguruma regular expressions compiled to WebAssembly), for the tests and scripts.
import { readFileSync } from "node:fs";
import { createRequire } from "node:module";
import { dirname, join } from "node:path";
import { fileURLToPath } from "node:url";

const require = createRequire(import.meta.url);
const vsctm = require("vscode-textmate");
const oniguruma = require("vscode-oniguruma");

export const ROOT = join(dirname(fileURLToPath(import.meta.url)), "..");
export const GRAMMAR_PATH = join(ROOT, "syntaxes", "lab.tmLanguage.json");

let onigLib;
function onig() {
  if (!onigLib) {
    const wasm = readFileSync(require.resolve("vscode-oniguruma/release/onig.wasm")).buffer;
    onigLib = oniguruma.loadWASM(wasm).then(() => ({
      createOnigScanner: (patterns) => new oniguruma.OnigScanner(patterns),
      createOnigString: (s) => new oniguruma.OnigString(s),
    }));
  }
  return onigLib;
}

export async function loadGrammar(path = GRAMMAR_PATH) {
  const registry = new vsctm.Registry({
    onigLib: onig(),
    loadGrammar: async (scopeName) =>
      scopeName === "source.lab" ? vsctm.parseRawGrammar(readFileSync(path, "utf8"), path) : null,
  });
  const grammar = await registry.loadGrammar("source.lab");
  if (!grammar) throw new Error(`cannot load ${path}`);
  return grammar;
}

/** The tokens of a text, line by line, and the rule stack left at its end. */
export function tokenize(grammar, text) {
  let stack = vsctm.INITIAL;
  const lines = text.split(/\r?\n/).map((line) => {
    const { tokens, ruleStack } = grammar.tokenizeLine(line, stack);
    stack = ruleStack;
    return { line, tokens: tokens.map((t) => ({ text: line.slice(t.startIndex, t.endIndex), ...t })) };
  });
  return { lines, stack, INITIAL: vsctm.INITIAL };
}
