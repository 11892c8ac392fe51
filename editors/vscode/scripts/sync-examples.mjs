#!/usr/bin/env node
// Copies the repository's example protocols into test/snap, the whole-file snapshot tests.
// Then `npm run test:snap:update` renews their .snap files; review the diff before committing it.
import { copyFileSync, existsSync, readdirSync } from "node:fs";
import { dirname, join } from "node:path";
import { fileURLToPath } from "node:url";

const root = join(dirname(fileURLToPath(import.meta.url)), "..");
const protocols = join(root, "..", "..", "protocols");
const snap = join(root, "test", "snap");
if (!existsSync(protocols)) {
  console.error(`${protocols} not found`);
  process.exit(1);
}
for (const file of readdirSync(protocols).filter((f) => f.endsWith(".lab")).sort()) {
  copyFileSync(join(protocols, file), join(snap, file));
  console.log(`test/snap/${file}`);
}
