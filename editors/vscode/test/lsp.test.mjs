// The real language server, `labflow lsp`, driven over stdio the way the extension drives it:
// found with the extension's resolveExecutable, started with its ServerProcess (out/, so run
// `npm run compile` first; `npm test` does) and the default `labflow.server.args` of package.json,
// then spoken to in LSP's JSON-RPC. It opens protocols/qr_sort.lab, which has a script function,
// and checks the diagnostics, a hover on the script call and the diagnostic of a broken script.
//
// The server is the binary of this checkout, ../../target/debug/labflow (build it with
// `cargo build` at the repository root), or the one LABFLOW_BIN names. Without it the test is
// skipped, saying so.
import assert from "node:assert/strict";
import { existsSync, readFileSync } from "node:fs";
import { createRequire } from "node:module";
import { join } from "node:path";
import { test } from "node:test";
import { pathToFileURL } from "node:url";
import { ROOT } from "./tokenizer.mjs";

const require = createRequire(import.meta.url);
const { resolveExecutable } = require(join(ROOT, "out", "server.js"));
const { ServerProcess } = require(join(ROOT, "out", "process.js"));

const REPO = join(ROOT, "..", "..");
const configured = process.env.LABFLOW_BIN;
const wanted = configured || join(REPO, "target", "debug", "labflow");
const executable = resolveExecutable(wanted, REPO);
const PROTOCOL = join(REPO, "protocols", "qr_sort.lab");
const pkg = JSON.parse(readFileSync(join(ROOT, "package.json"), "utf8"));
const ARGS = pkg.contributes.configuration.properties["labflow.server.args"].default;

// How long one exchange with the server may take.
const STEP_MS = 5000;

const skip = !executable
  ? `no labflow binary at ${wanted}` +
    (configured ? " (from LABFLOW_BIN)" : ": build it with `cargo build` at the repository root, or set LABFLOW_BIN")
  : !existsSync(PROTOCOL)
    ? `${PROTOCOL} is not in this checkout`
    : false;

/** A minimal LSP client over a started ServerProcess: Content-Length framing, requests, notifications. */
class Client {
  constructor(server) {
    this.server = server;
    this.nextId = 1;
    this.pending = new Map();
    this.notifications = [];
    this.waiters = [];
    this.buffer = Buffer.alloc(0);
    server.reader.on("data", (chunk) => this.receive(chunk));
    server.reader.on("close", () => {
      for (const { reject } of this.pending.values()) reject(new Error("the server closed its output"));
      this.pending.clear();
    });
  }

  receive(chunk) {
    this.buffer = Buffer.concat([this.buffer, chunk]);
    for (;;) {
      const headerEnd = this.buffer.indexOf("\r\n\r\n");
      if (headerEnd < 0) return;
      const header = this.buffer.subarray(0, headerEnd).toString("ascii");
      const length = /^Content-Length: *(\d+)$/im.exec(header);
      assert.ok(length, `a message without Content-Length: ${JSON.stringify(header)}`);
      const start = headerEnd + 4;
      const end = start + Number(length[1]);
      if (this.buffer.length < end) return;
      const message = JSON.parse(this.buffer.subarray(start, end).toString("utf8"));
      this.buffer = this.buffer.subarray(end);
      this.dispatch(message);
    }
  }

  dispatch(message) {
    if (message.id !== undefined && message.method === undefined) {
      const call = this.pending.get(message.id);
      if (!call) return;
      this.pending.delete(message.id);
      if (message.error) call.reject(new Error(`${call.method}: ${message.error.message} (${message.error.code})`));
      else call.resolve(message.result);
    } else if (message.id !== undefined) {
      // A request from the server (none is expected): answer it, as a client must.
      this.write({ id: message.id, error: { code: -32601, message: `the test client does not handle ${message.method}` } });
    } else {
      this.notifications.push(message);
      for (const waiter of [...this.waiters]) waiter();
    }
  }

  write(message) {
    const body = JSON.stringify({ jsonrpc: "2.0", ...message });
    this.server.writer.write(`Content-Length: ${Buffer.byteLength(body, "utf8")}\r\n\r\n${body}`);
  }

  request(method, params) {
    const id = this.nextId++;
    const answer = new Promise((resolve, reject) => this.pending.set(id, { method, resolve, reject }));
    this.write({ id, method, params });
    return within(answer, `the answer to ${method}`);
  }

  notify(method, params) {
    this.write({ method, params });
  }

  /** The first notification from index `from` on that `match` accepts. */
  waitForNotification(from, match, what) {
    const found = () => this.notifications.slice(from).find(match);
    return within(
      new Promise((resolve) => {
        const check = () => {
          const hit = found();
          if (!hit) return;
          this.waiters = this.waiters.filter((w) => w !== check);
          resolve(hit);
        };
        this.waiters.push(check);
        check();
      }),
      what,
    );
  }
}

let stderr = "";
function within(promise, what, ms = STEP_MS) {
  let timer;
  const timeout = new Promise((_, reject) => {
    timer = setTimeout(() => reject(new Error(`timed out after ${ms} ms waiting for ${what}; the server said: ${stderr.slice(-2000) || "nothing"}`)), ms);
  });
  return Promise.race([promise, timeout]).finally(() => clearTimeout(timer));
}

test(`labflow lsp (the real server): diagnostics, hover and a broken script in qr_sort.lab`, { skip, timeout: 60000 }, async () => {
  const server = await within(
    ServerProcess.start(executable, ARGS, REPO, (text) => (stderr += text)),
    `${executable} to start`,
  );
  try {
    const client = new Client(server);
    const uri = pathToFileURL(PROTOCOL).href;
    const text = readFileSync(PROTOCOL, "utf8");
    const lines = text.split(/\r?\n/);
    const diagnosticsOf = (from, what) =>
      client
        .waitForNotification(from, (n) => n.method === "textDocument/publishDiagnostics" && n.params.uri === uri, what)
        .then((n) => n.params.diagnostics);

    const init = await client.request("initialize", {
      processId: process.pid,
      clientInfo: { name: "labflow-vscode-tests" },
      rootUri: pathToFileURL(REPO).href,
      workspaceFolders: [{ uri: pathToFileURL(REPO).href, name: "labflow" }],
      capabilities: {
        general: { positionEncodings: ["utf-16"] },
        textDocument: {
          synchronization: { didSave: true },
          hover: { contentFormat: ["markdown", "plaintext"] },
          publishDiagnostics: { relatedInformation: true },
        },
      },
    });
    assert.ok(init.capabilities.hoverProvider, "the server offers hover");
    assert.ok(init.capabilities.textDocumentSync, "the server takes the documents' text");
    client.notify("initialized", {});

    // Open: the example is clean.
    let seen = client.notifications.length;
    client.notify("textDocument/didOpen", { textDocument: { uri, languageId: "lab", version: 1, text } });
    const opened = await diagnosticsOf(seen, "the diagnostics of qr_sort.lab");
    assert.deepEqual(opened, [], `qr_sort.lab has no diagnostics: ${JSON.stringify(opened)}`);

    // Hover on the call of the script function, in the protocol.
    const callLine = lines.findIndex((l) => /\bbin_for\(/.test(l) && !/^\s*script\b/.test(l));
    assert.ok(callLine >= 0, "qr_sort.lab calls bin_for(...)");
    const hover = await client.request("textDocument/hover", {
      textDocument: { uri },
      position: { line: callLine, character: lines[callLine].indexOf("bin_for(") + 1 },
    });
    assert.ok(hover, "a hover on the call");
    assert.equal(hover.contents.kind, "markdown");
    assert.ok(
      hover.contents.value.includes("script fn bin_for(label: text) -> text"),
      `the hover shows the signature: ${JSON.stringify(hover.contents.value)}`,
    );

    // Break the script body, as typing would: one edit of one line.
    const bodyLine = lines.findIndex((l) => l.includes("l.make_upper();"));
    assert.ok(bodyLine >= 0, "the body of bin_for calls l.make_upper()");
    const column = lines[bodyLine].indexOf("make_upper");
    const edit = (version, from, to) => {
      seen = client.notifications.length;
      client.notify("textDocument/didChange", {
        textDocument: { uri, version },
        contentChanges: [
          {
            range: { start: { line: bodyLine, character: column }, end: { line: bodyLine, character: column + from.length } },
            text: to,
          },
        ],
      });
    };
    edit(2, "make_upper", "make_uper");
    const broken = await diagnosticsOf(seen, "the diagnostics of the broken script");
    const e0802 = broken.find((d) => d.code === "E0802");
    assert.ok(e0802, `an E0802 diagnostic: ${JSON.stringify(broken)}`);
    assert.equal(e0802.range.start.line, bodyLine, `at the line of the call (${bodyLine + 1}): ${JSON.stringify(e0802)}`);
    assert.ok(
      e0802.range.start.character >= lines[bodyLine].indexOf("l.make_upper") && e0802.range.start.character <= column,
      `on the call: ${JSON.stringify(e0802.range)}`,
    );
    assert.match(e0802.message, /make_uper/);
    assert.equal(e0802.severity, 1, "an error");

    // Mending it clears it.
    edit(3, "make_uper", "make_upper");
    assert.deepEqual(await diagnosticsOf(seen, "the diagnostics of the mended script"), []);

    assert.equal(await client.request("shutdown", null), null);
    client.notify("exit", null);
    assert.equal(await server.exitReason(STEP_MS), "exited with code 0", "the server exits after `exit`");
  } finally {
    if (server.running) server.child.kill("SIGKILL");
  }
});
