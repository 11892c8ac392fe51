// The extension as it ships (dist/extension.js, the esbuild bundle that goes into the .vsix),
// activated under plain Node against a stand-in `vscode` module and a stand-in language server.
// Run `npm run bundle` first (`npm test` does).
import assert from "node:assert/strict";
import { chmodSync, copyFileSync, existsSync, mkdirSync, mkdtempSync, readFileSync, rmSync, writeFileSync } from "node:fs";
import { createRequire } from "node:module";
import { tmpdir } from "node:os";
import { delimiter, dirname, join } from "node:path";
import { after, before, describe, test } from "node:test";
import { ROOT } from "./tokenizer.mjs";

const require = createRequire(import.meta.url);
const Module = require("node:module");
const { createMock } = require("./vscode-mock.cjs");
const BUNDLE = join(ROOT, "dist", "extension.js");
const skip = process.platform === "win32" ? "the stand-in server is a shell script" : false;

let dir;
let current; // the mock in use
const originalLoad = Module._load;

before(() => {
  assert.ok(existsSync(BUNDLE), `${BUNDLE} is missing: run \`npm run bundle\``);
  dir = mkdtempSync(join(tmpdir(), "labflow-vscode-"));
  // `labflow` on a PATH of its own: the stand-in server.
  const script = join(dir, "labflow");
  writeFileSync(script, `#!/bin/sh\nexec "${process.execPath}" "${join(ROOT, "test", "fake-server.mjs")}" "$@"\n`);
  chmodSync(script, 0o755);
  Module._load = function (request, ...rest) {
    if (request === "vscode") return current.vscode;
    return originalLoad.call(this, request, ...rest);
  };
});

after(() => {
  Module._load = originalLoad;
  if (dir) rmSync(dir, { recursive: true, force: true });
});

/**
 * A fresh copy of the extension, with its own module state, against a fresh mock. The bundle is
 * loaded from a folder of its own, as from the installed .vsix (packaged without node_modules):
 * a module it did not bundle would not be found.
 */
let copies = 0;
function load(settings, env = {}) {
  current = createMock({ settings, folder: dir });
  const copy = join(dir, `extension-${copies++}`, "extension.js");
  mkdirSync(dirname(copy));
  copyFileSync(BUNDLE, copy);
  const extension = require(copy);
  const log = join(dir, `server-${copies}.log`);
  const saved = { ...process.env };
  Object.assign(process.env, { FAKE_LSP_LOG: log, PATH: dir + delimiter + process.env.PATH }, env);
  const context = { subscriptions: [] };
  return {
    extension,
    state: current.state,
    context,
    activate: () => extension.activate(context),
    restore: async () => {
      await extension.deactivate();
      for (const key of Object.keys(process.env)) if (!(key in saved)) delete process.env[key];
      Object.assign(process.env, saved);
    },
    received: () =>
      existsSync(log)
        ? readFileSync(log, "utf8")
            .trim()
            .split("\n")
            .map((l) => JSON.parse(l))
        : [],
    output: () => current.state.channels.find((c) => c.name === "labflow")?.text ?? "",
  };
}

const waitFor = async (condition, what, ms = 10000) => {
  const end = Date.now() + ms;
  while (!condition()) {
    if (Date.now() > end) assert.fail(`timed out waiting for ${what}`);
    await new Promise((r) => setTimeout(r, 20));
  }
};

describe("the bundled extension", { skip, timeout: 60000 }, () => {
  test("declares activate and deactivate", async () => {
    const run = load({});
    try {
      assert.equal(typeof run.extension.activate, "function");
      assert.equal(typeof run.extension.deactivate, "function");
    } finally {
      await run.restore();
    }
  });

  test("starts `labflow lsp` from the PATH over stdio and stops it", async () => {
    const run = load({});
    try {
      await run.activate();
      assert.deepEqual(run.state.errors, []);
      assert.ok(run.state.commands.has("labflow.restartServer"));
      await waitFor(() => run.received().some((e) => e.method === "initialized"), "initialized");
      const got = run.received();
      assert.deepEqual(got[0], { argv: ["lsp"] }, "the default command line is `labflow lsp`, without --stdio");
      const methods = got.map((e) => e.method).filter(Boolean);
      assert.deepEqual(methods.slice(0, 2), ["initialize", "initialized"]);
      assert.equal(got[1].params.rootUri, `file://${dir}`);
      assert.match(run.output(), /the language server is running/);
      await run.extension.deactivate();
      await waitFor(() => run.received().some((e) => e.method === "exit"), "exit");
      assert.ok(run.received().some((e) => e.method === "shutdown"));
    } finally {
      await run.restore();
    }
  });

  test("restarts the server with the new command line when the settings change", async () => {
    const run = load({});
    try {
      await run.activate();
      run.state.changeSettings({ "labflow.server.args": ["lsp", "--verbose"] });
      await waitFor(() => run.received().some((e) => e.argv && e.argv.length === 2), "a second server");
      await waitFor(() => run.received().filter((e) => e.method === "initialized").length === 2, "its start");
      const got = run.received();
      assert.deepEqual(got.filter((e) => e.argv).map((e) => e.argv), [["lsp"], ["lsp", "--verbose"]]);
      const firstExit = got.findIndex((e) => e.method === "exit");
      const secondStart = got.findIndex((e, i) => i > 0 && e.argv);
      assert.ok(firstExit >= 0 && firstExit < secondStart, "the old server is stopped before the new one starts");
      assert.deepEqual(run.state.errors, []);
      await run.extension.deactivate();
    } finally {
      await run.restore();
    }
  });

  test("says clearly when the labflow binary cannot be found", async () => {
    const run = load({ "labflow.server.path": "labflow-not-installed" });
    try {
      await run.activate();
      assert.equal(run.state.errors.length, 1, JSON.stringify(run.state.errors));
      assert.match(run.state.errors[0], /`labflow-not-installed` was not found/);
      assert.match(run.state.errors[0], /PATH/);
      assert.match(run.state.errors[0], /labflow\.server\.path/);
      assert.deepEqual(run.received(), []);
      await run.extension.deactivate();
    } finally {
      await run.restore();
    }
  });

  test("says clearly, once, when the binary starts but the server does not", async () => {
    const run = load({}, { FAKE_LSP_MODE: "exit" });
    try {
      await run.activate();
      assert.equal(run.state.errors.length, 1, JSON.stringify(run.state.errors));
      assert.match(run.state.errors[0], /`labflow lsp` did not start: it exited with code 2/);
      assert.match(run.state.errors[0], /said "error: unrecognized subcommand 'lsp'"/);
      assert.match(run.state.errors[0], /`lsp` command/);
      await waitFor(() => /unrecognized subcommand/.test(run.output()), "the server's stderr in the output");
      assert.equal(run.received().filter((e) => e.argv).length, 1, "no restart loop");
      await run.extension.deactivate();
    } finally {
      await run.restore();
    }
  });

  test("restarts a server that stops, and gives up after 5 stops in 3 minutes", async () => {
    const run = load({}, { FAKE_LSP_MODE: "crash" });
    try {
      await run.activate();
      await waitFor(() => run.state.errors.length > 0, "the message that it gave up");
      assert.equal(run.state.errors.length, 1, JSON.stringify(run.state.errors));
      assert.match(run.state.errors[0], /stopped 5 times in 3 minutes and will not be restarted/);
      assert.equal(run.received().filter((e) => e.argv).length, 5);
      await run.extension.deactivate();
    } finally {
      await run.restore();
    }
  });

  test("refuses server arguments that are not a list of texts", async () => {
    const run = load({ "labflow.server.args": "lsp" });
    try {
      await run.activate();
      assert.equal(run.state.errors.length, 1);
      assert.match(run.state.errors[0], /must be a list of texts/);
      assert.deepEqual(run.received(), []);
    } finally {
      await run.restore();
    }
  });
});
