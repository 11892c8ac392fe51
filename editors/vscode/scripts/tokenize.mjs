#!/usr/bin/env node
// Prints the TextMate tokens of .lab files (or of standard input), one per line:
//   LINE:START-END  text  scopes
// For looking at what the grammar does: node scripts/tokenize.mjs ../../protocols/cmc.lab
import { readFileSync } from "node:fs";
import { loadGrammar } from "../test/tokenizer.mjs";

const grammar = await loadGrammar();
const files = process.argv.slice(2);
const sources = files.length ? files.map((f) => [f, readFileSync(f, "utf8")]) : [["-", readFileSync(0, "utf8")]];
for (const [name, text] of sources) {
  if (files.length > 1) console.log(`== ${name}`);
  let stack = null;
  text.split(/\r?\n/).forEach((line, i) => {
    const { tokens, ruleStack } = grammar.tokenizeLine(line, stack);
    stack = ruleStack;
    for (const t of tokens) {
      const piece = line.slice(t.startIndex, t.endIndex);
      if (!piece.trim()) continue;
      console.log(`${i + 1}:${t.startIndex}-${t.endIndex}\t${JSON.stringify(piece)}\t${t.scopes.slice(1).join(" ")}`);
    }
  });
}
