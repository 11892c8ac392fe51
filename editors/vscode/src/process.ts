// The language server's process. Nothing here imports `vscode`, so that the tests can run it
// under plain Node.

import { ChildProcess, spawn } from "child_process";
import { PassThrough, Readable, Writable } from "stream";

/**
 * A started `labflow lsp`. The client talks to it through `reader` and `writer`: `writer` is a
 * buffer in front of the process's stdin, so that a server that exits at once (a labflow without
 * the `lsp` command) is seen as a closed connection, with its exit code, instead of as a failed
 * write that the client would not catch.
 */
export class ServerProcess {
  readonly reader: Readable;
  readonly writer: Writable;
  private exit: string | undefined;
  private readonly exited: Promise<string>;

  private constructor(readonly child: ChildProcess) {
    this.reader = child.stdout!;
    const writer = new PassThrough();
    writer.pipe(child.stdin!);
    child.stdin!.on("error", () => {
      // The server is gone; its exit tells why.
    });
    this.writer = writer;
    this.exited = new Promise((resolve) => {
      child.once("exit", (code, signal) => {
        this.exit = code !== null ? `exited with code ${code}` : `was stopped by ${signal ?? "a signal"}`;
        writer.unpipe();
        resolve(this.exit);
      });
    });
  }

  /**
   * Starts `command args` in `cwd`, passing what it writes on stderr to `onStderr`. Rejects when
   * the process cannot be started at all (no such file, not executable).
   */
  static start(command: string, args: readonly string[], cwd: string | undefined, onStderr: (text: string) => void): Promise<ServerProcess> {
    return new Promise((resolve, reject) => {
      let child: ChildProcess;
      try {
        child = spawn(command, [...args], { cwd, stdio: ["pipe", "pipe", "pipe"], windowsHide: true });
      } catch (error) {
        reject(error);
        return;
      }
      child.stderr!.setEncoding("utf8");
      child.stderr!.on("data", (text: string) => onStderr(text));
      child.once("error", (error: NodeJS.ErrnoException) => {
        const why = error.code === "ENOENT" ? "not found" : error.code === "EACCES" ? "not executable" : error.message;
        reject(new Error(`cannot run ${command}: ${why}`));
      });
      child.once("spawn", () => resolve(new ServerProcess(child)));
    });
  }

  get running(): boolean {
    return this.exit === undefined;
  }

  /** How the process ended ("exited with code 2"), waiting at most `waitMs` for it to end. */
  async exitReason(waitMs: number): Promise<string | undefined> {
    if (this.exit !== undefined) return this.exit;
    let timer: NodeJS.Timeout | undefined;
    const timeout = new Promise<undefined>((resolve) => (timer = setTimeout(() => resolve(undefined), waitMs)));
    try {
      return await Promise.race([this.exited, timeout]);
    } finally {
      clearTimeout(timer);
    }
  }

  /** Ends the process if it has not ended `graceMs` after being asked to (by `shutdown`/`exit`). */
  async stop(graceMs: number): Promise<void> {
    if (await this.exitReason(graceMs)) return;
    this.child.kill();
    if (await this.exitReason(graceMs)) return;
    this.child.kill("SIGKILL");
  }
}
