// The parts of the extension that do not need VS Code: finding the server, its process.
// They are tested as tsc compiles them (out/); run `npm run compile` first (`npm test` does).
import assert from "node:assert/strict";
import { chmodSync, mkdirSync, mkdtempSync, rmSync, writeFileSync } from "node:fs";
import { createRequire } from "node:module";
import { tmpdir } from "node:os";
import { join } from "node:path";
import { after, describe, test } from "node:test";
import { ROOT } from "./tokenizer.mjs";

const require = createRequire(import.meta.url);
const { describeCommand, expandVariables, resolveExecutable, validArgs } = require(join(ROOT, "out", "server.js"));
const { ServerProcess } = require(join(ROOT, "out", "process.js"));

const dir = mkdtempSync(join(tmpdir(), "labflow-server-"));
after(() => rmSync(dir, { recursive: true, force: true }));
const bin = join(dir, "bin");
mkdirSync(bin);
const exe = join(bin, "labflow");
writeFileSync(exe, "#!/bin/sh\necho hi\n");
chmodSync(exe, 0o755);
const plain = join(bin, "notes");
writeFileSync(plain, "not a program\n");
chmodSync(plain, 0o644);

describe("expandVariables", () => {
  const p = { env: { LABFLOW_HOME: "/opt/labflow" }, home: "/home/ada" };
  test("expands ~, ${userHome}, ${workspaceFolder} and ${env:NAME}", () => {
    assert.equal(expandVariables("~/bin/labflow", "/w", p), "/home/ada/bin/labflow");
    assert.equal(expandVariables("~", "/w", p), "/home/ada");
    assert.equal(expandVariables("${userHome}/labflow", "/w", p), "/home/ada/labflow");
    assert.equal(expandVariables("${workspaceFolder}/target/release/labflow", "/w", p), "/w/target/release/labflow");
    assert.equal(expandVariables("${env:LABFLOW_HOME}/labflow", "/w", p), "/opt/labflow/labflow");
    assert.equal(expandVariables("${env:UNSET}/labflow", "/w", p), "/labflow");
  });
  test("leaves other text alone", () => {
    assert.equal(expandVariables("labflow", undefined, p), "labflow");
    assert.equal(expandVariables("a~b", undefined, p), "a~b");
    assert.equal(expandVariables("${workspaceFolder}/x", undefined, p), "${workspaceFolder}/x");
  });
});

describe("resolveExecutable", { skip: process.platform === "win32" && "POSIX paths" }, () => {
  const env = { PATH: `/nonexistent:${bin}` };
  test("finds a bare name on the PATH", () => {
    assert.equal(resolveExecutable("labflow", undefined, { env, platform: "linux" }), exe);
  });
  test("skips files that are not executable, and missing names", () => {
    assert.equal(resolveExecutable("notes", undefined, { env, platform: "linux" }), undefined);
    assert.equal(resolveExecutable("labflow-missing", undefined, { env, platform: "linux" }), undefined);
    assert.equal(resolveExecutable("labflow", undefined, { env: { PATH: "" }, platform: "linux" }), undefined);
    assert.equal(resolveExecutable("", undefined, { env, platform: "linux" }), undefined);
  });
  test("takes a path with a directory as it is, relative to the workspace folder", () => {
    assert.equal(resolveExecutable(exe, undefined, { env: {}, platform: "linux" }), exe);
    assert.equal(resolveExecutable("bin/labflow", dir, { env: {}, platform: "linux" }), exe);
    assert.equal(resolveExecutable("./labflow", dir, { env, platform: "linux" }), undefined, "not searched on the PATH");
    assert.equal(resolveExecutable(bin, undefined, { env: {}, platform: "linux" }), undefined, "a directory is not a program");
  });
});

test("describeCommand quotes only what needs it", () => {
  assert.equal(describeCommand("labflow", ["lsp"]), "labflow lsp");
  assert.equal(describeCommand("/opt/my labflow/labflow", ["lsp", "--log=debug"]), '"/opt/my labflow/labflow" lsp --log=debug');
});

test("validArgs takes a list of texts only", () => {
  assert.deepEqual(validArgs(["lsp"]), ["lsp"]);
  assert.deepEqual(validArgs([]), []);
  assert.equal(validArgs("lsp"), undefined);
  assert.equal(validArgs(["lsp", 3]), undefined);
  assert.equal(validArgs(undefined), undefined);
});

describe("ServerProcess", { skip: process.platform === "win32" && "POSIX shell", timeout: 30000 }, () => {
  test("passes stdin to stdout and stderr to its callback, and reports the exit", async () => {
    let stderr = "";
    const server = await ServerProcess.start("/bin/sh", ["-c", "echo oops >&2; head -c 5; exit 3"], dir, (t) => (stderr += t));
    const chunks = [];
    server.reader.on("data", (c) => chunks.push(c));
    server.writer.write("hello world");
    assert.equal(await server.exitReason(5000), "exited with code 3");
    assert.equal(server.running, false);
    assert.equal(Buffer.concat(chunks).toString(), "hello");
    assert.match(stderr, /oops/);
  });
  test("writing to a server that already exited is no error", async () => {
    const server = await ServerProcess.start("/bin/sh", ["-c", "exit 2"], dir, () => {});
    assert.equal(await server.exitReason(5000), "exited with code 2");
    await new Promise((resolve) => server.writer.write("Content-Length: 2\r\n\r\n{}", () => resolve()));
  });
  test("refuses a program that does not exist", async () => {
    await assert.rejects(ServerProcess.start(join(dir, "missing"), [], dir, () => {}), /cannot run .*missing: not found/);
  });
  test("refuses a file that is not executable", async () => {
    await assert.rejects(ServerProcess.start(plain, [], dir, () => {}), /not executable/);
  });
  test("stop ends a server that does not exit by itself", async () => {
    const server = await ServerProcess.start("/bin/sh", ["-c", "exec sleep 30"], dir, () => {});
    assert.equal(server.running, true);
    await server.stop(100);
    assert.match(await server.exitReason(5000), /stopped by SIGTERM/);
  });
});
