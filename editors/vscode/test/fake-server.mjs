// A stand-in for `labflow lsp` in the extension's tests: a minimal language server over stdio.
// It appends every method it receives (and its own command line) to $FAKE_LSP_LOG as JSON lines.
// FAKE_LSP_MODE=exit makes it fail like a labflow without the `lsp` command; FAKE_LSP_MODE=crash
// makes it exit with code 1 once it is initialized.
import { appendFileSync } from "node:fs";

const logFile = process.env.FAKE_LSP_LOG;
const record = (entry) => logFile && appendFileSync(logFile, JSON.stringify(entry) + "\n");
record({ argv: process.argv.slice(2) });

if (process.env.FAKE_LSP_MODE === "exit") {
  process.stderr.write("error: unrecognized subcommand 'lsp'\n");
  process.exit(2);
}

const send = (message) => {
  const body = JSON.stringify({ jsonrpc: "2.0", ...message });
  process.stdout.write(`Content-Length: ${Buffer.byteLength(body)}\r\n\r\n${body}`);
};

let buffer = Buffer.alloc(0);
process.stdin.on("data", (chunk) => {
  buffer = Buffer.concat([buffer, chunk]);
  for (;;) {
    const headerEnd = buffer.indexOf("\r\n\r\n");
    if (headerEnd < 0) return;
    const length = Number(/Content-Length: *(\d+)/i.exec(buffer.subarray(0, headerEnd).toString())?.[1]);
    if (buffer.length < headerEnd + 4 + length) return;
    const message = JSON.parse(buffer.subarray(headerEnd + 4, headerEnd + 4 + length).toString());
    buffer = buffer.subarray(headerEnd + 4 + length);
    record({ method: message.method, params: message.method === "initialize" ? { rootUri: message.params.rootUri } : undefined });
    if (message.method === "initialize") {
      send({ id: message.id, result: { capabilities: { textDocumentSync: 1 }, serverInfo: { name: "fake-labflow" } } });
    } else if (message.method === "initialized" && process.env.FAKE_LSP_MODE === "crash") {
      setTimeout(() => process.exit(1), 20);
    } else if (message.method === "shutdown") {
      send({ id: message.id, result: null });
    } else if (message.method === "exit") {
      process.exit(0);
    } else if (message.id !== undefined) {
      send({ id: message.id, error: { code: -32601, message: `no ${message.method}` } });
    }
  }
});
process.stdin.on("end", () => process.exit(0));
