// The labflow extension. The Lab language's grammar and editor configuration are declared in
// package.json; this file runs `labflow lsp` (diagnostics, completion, hover, outline, ...) as the
// language server of every `.lab` document, over its stdin and stdout.

import * as vscode from "vscode";
import {
  CloseAction,
  CloseHandlerResult,
  ErrorAction,
  ErrorHandlerResult,
  LanguageClient,
  LanguageClientOptions,
  Message,
  RevealOutputChannelOn,
  ServerOptions,
  StreamInfo,
} from "vscode-languageclient/node";
import { ServerProcess } from "./process";
import { describeCommand, expandVariables, resolveExecutable, validArgs } from "./server";

const SECTION = "labflow.server";
const OUTPUT_NAME = "labflow";
// After this many stops of a running server within CRASH_WINDOW_MS, it is not restarted again.
const MAX_CRASHES = 5;
const CRASH_WINDOW_MS = 3 * 60 * 1000;

let output: vscode.OutputChannel | undefined;
let client: LabflowClient | undefined;
// Starts and stops run one after the other, so that quick setting changes cannot race.
let queue: Promise<void> = Promise.resolve();

export function activate(context: vscode.ExtensionContext): Promise<void> {
  output = vscode.window.createOutputChannel(OUTPUT_NAME);
  context.subscriptions.push(
    output,
    vscode.commands.registerCommand("labflow.restartServer", () => restart()),
    vscode.commands.registerCommand("labflow.showOutput", () => output?.show(true)),
    vscode.workspace.onDidChangeConfiguration((event) => {
      if (event.affectsConfiguration(SECTION)) void restart();
    }),
  );
  return restart();
}

export function deactivate(): Promise<void> {
  return enqueue(stop);
}

function enqueue(task: () => Promise<void>): Promise<void> {
  queue = queue.then(task).catch((error: unknown) => log(`labflow: ${String(error)}`));
  return queue;
}

function restart(): Promise<void> {
  return enqueue(async () => {
    await stop();
    await start();
  });
}

function log(line: string): void {
  output?.appendLine(line);
}

async function stop(): Promise<void> {
  const running = client;
  client = undefined;
  if (running) await running.stopAll();
}

async function start(): Promise<void> {
  const config = vscode.workspace.getConfiguration(SECTION);
  const configuredPath = (config.get<string>("path") ?? "").trim() || "labflow";
  const args = validArgs(config.get<unknown>("args", ["lsp"]));
  if (!args) {
    void showError('the setting `labflow.server.args` must be a list of texts, such as ["lsp"].');
    return;
  }
  const folder = vscode.workspace.workspaceFolders?.[0]?.uri.fsPath;
  const commandLine = describeCommand(configuredPath, args);

  const executable = resolveExecutable(expandVariables(configuredPath, folder), folder);
  if (!executable) {
    log(`labflow: cannot find \`${configuredPath}\` (PATH=${process.env.PATH ?? ""})`);
    void showError(
      `cannot start the language server: \`${configuredPath}\` was not found. ` +
        "Install labflow and put it on the PATH, or set `labflow.server.path` to the labflow executable.",
    );
    return;
  }

  const labflow = new LabflowClient(executable, args, folder);
  client = labflow;
  log(`labflow: starting ${describeCommand(executable, args)}`);
  try {
    await labflow.start();
    labflow.starting = false;
    log("labflow: the language server is running");
  } catch (error) {
    if (client === labflow) client = undefined;
    const reason = await labflow.failure(error);
    log(`labflow: \`${commandLine}\` did not start: ${reason}`);
    void showError(
      `the language server \`${commandLine}\` did not start: ${reason}. ` +
        "Check that labflow is up to date (it needs the `lsp` command); the labflow output has the details.",
    );
    await labflow.stopAll();
  }
}

async function showError(message: string): Promise<void> {
  const choice = await vscode.window.showErrorMessage(`labflow: ${message}`, "Open Settings", "Show Output");
  if (choice === "Open Settings") {
    await vscode.commands.executeCommand("workbench.action.openSettings", SECTION);
  } else if (choice === "Show Output") {
    output?.show(true);
  }
}

/**
 * The client of one configured server. It starts the server process itself (see ServerProcess),
 * so that it knows how the process ended, and while it starts it writes its errors to the output
 * channel only: a start that fails is reported once, by `start()` above, with what to do.
 */
class LabflowClient extends LanguageClient {
  starting = true;
  private server: ServerProcess | undefined;
  private stderrTail = "";
  private readonly crashes: number[] = [];

  constructor(executable: string, args: string[], folder: string | undefined) {
    const serverOptions: ServerOptions = async (): Promise<StreamInfo> => {
      this.stderrTail = "";
      const server = await ServerProcess.start(executable, args, folder, (text) => {
        this.stderrTail = (this.stderrTail + text).slice(-4000);
        output?.append(text);
      });
      this.server = server;
      return { reader: server.reader, writer: server.writer, detached: false };
    };
    const clientOptions: LanguageClientOptions = {
      documentSelector: [{ language: "lab" }],
      outputChannel: output,
      revealOutputChannelOn: RevealOutputChannelOn.Never,
      synchronize: { fileEvents: vscode.workspace.createFileSystemWatcher("**/*.lab") },
      // A failed initialize is reported by `start()` above, not by a second message.
      initializationFailedHandler: () => false,
      errorHandler: {
        error: (_error: Error, _message: Message | undefined, count: number | undefined): ErrorHandlerResult => ({
          action: (count ?? 0) <= 3 ? ErrorAction.Continue : ErrorAction.Shutdown,
        }),
        closed: (): CloseHandlerResult => this.closed(),
      },
    };
    super("labflow", "labflow language server", serverOptions, clientOptions);
  }

  private closed(): CloseHandlerResult {
    if (this.starting) return { action: CloseAction.DoNotRestart, handled: true };
    const now = Date.now();
    this.crashes.push(now);
    while (this.crashes.length > 0 && now - this.crashes[0] > CRASH_WINDOW_MS) this.crashes.shift();
    if (this.crashes.length >= MAX_CRASHES) {
      return {
        action: CloseAction.DoNotRestart,
        message:
          `The labflow language server stopped ${MAX_CRASHES} times in 3 minutes and will not be restarted. ` +
          `Its output is in the "${OUTPUT_NAME}" channel; run "labflow: Restart Language Server" to try again.`,
      };
    }
    log("labflow: the language server stopped; restarting it");
    return { action: CloseAction.Restart, handled: true };
  }

  override error(message: string, data?: unknown, showNotification: boolean | "force" = true): void {
    super.error(message, data, this.starting ? false : showNotification);
  }

  override start(): Promise<void> {
    const started = super.start();
    // vscode-languageclient 9.0.1: when the connection closes while the client starts (a
    // labflow without `lsp` exits at once), the client forgets its start promise, so `start()`
    // resolves although nothing runs, and the forgotten promise is rejected with nobody
    // listening. It is set before `super.start()` first waits: wait for it as well.
    const pending = (this as unknown as { _onStart?: Promise<void> })._onStart;
    return Promise.all([started, pending]).then(() => {
      if (!this.isRunning()) throw new Error("the server stopped while starting");
    });
  }

  override async stop(timeout?: number): Promise<void> {
    // The client also stops itself after a failed start, without waiting for it
    // (`void this.stop()`), and stopping a client that never ran is refused. Nothing is left to
    // stop then.
    try {
      await super.stop(timeout);
    } catch (error) {
      const message = error instanceof Error ? error.message : String(error);
      if (!/is not running/.test(message)) log(`labflow: ${message}`);
    }
  }

  /** Stops the client, then the process if it did not end by itself. */
  async stopAll(): Promise<void> {
    await this.stop(2000);
    try {
      await this.dispose(2000);
    } catch {
      // already stopped
    }
    await this.server?.stop(2000);
  }

  /** Why the start failed, in words for the error message. */
  async failure(error: unknown): Promise<string> {
    // The process's exit is seen a moment after its output closes.
    const exit = await this.server?.exitReason(1000);
    // What the server said: its error line if it wrote one (`error: unrecognized subcommand`).
    const lines = this.stderrTail.split("\n").map((l) => l.trim()).filter((l) => l.length > 0);
    const said = lines.find((l) => /error/i.test(l)) ?? lines[lines.length - 1];
    if (exit) return `it ${exit}` + (said ? ` and said "${said}"` : "");
    return error instanceof Error ? error.message : String(error);
  }
}
