// Finding the language server's executable. Nothing here imports `vscode`, so that the tests can
// run it under plain Node.

import * as fs from "fs";
import * as os from "os";
import * as path from "path";

export interface Platform {
  /** `process.platform` by default. */
  platform?: NodeJS.Platform;
  /** `process.env` by default. */
  env?: NodeJS.ProcessEnv;
  /** The home directory, `os.homedir()` by default. */
  home?: string;
}

/**
 * Expands what a setting may hold besides a plain path: a leading `~`, `${userHome}`,
 * `${workspaceFolder}` and `${env:NAME}`.
 */
export function expandVariables(value: string, workspaceFolder: string | undefined, p: Platform = {}): string {
  const env = p.env ?? process.env;
  const home = p.home ?? os.homedir();
  let out = value.replace(/\$\{(userHome|workspaceFolder|env:([A-Za-z_][A-Za-z0-9_]*))\}/g, (whole, name: string, envName?: string) => {
    if (name === "userHome") return home;
    if (name === "workspaceFolder") return workspaceFolder ?? whole;
    return env[envName ?? ""] ?? "";
  });
  if (out === "~" || out.startsWith("~/") || out.startsWith("~\\")) {
    out = home + out.slice(1);
  }
  return out;
}

function isExecutableFile(file: string, win: boolean): boolean {
  try {
    if (!fs.statSync(file).isFile()) return false;
    if (!win) fs.accessSync(file, fs.constants.X_OK);
    return true;
  } catch {
    return false;
  }
}

/**
 * Resolves a command the way a shell would, without running it: a name without a directory is
 * looked up on `PATH` (with the `PATHEXT` extensions on Windows); a path is taken relative to
 * `cwd` (the workspace folder). Returns the executable's path, or `undefined` when there is none.
 */
export function resolveExecutable(command: string, cwd: string | undefined, p: Platform = {}): string | undefined {
  const platform = p.platform ?? process.platform;
  const env = p.env ?? process.env;
  const win = platform === "win32";
  const paths = win ? path.win32 : path.posix;
  if (command.length === 0) return undefined;

  const extensions = win ? (env.PATHEXT ?? ".COM;.EXE;.BAT;.CMD").split(";").filter((e) => e.length > 0) : [];
  const candidates = (base: string): string[] => (win ? [base, ...extensions.map((e) => base + e.toLowerCase())] : [base]);

  const hasDirectory = win ? /[\\/]/.test(command) : command.includes("/");
  if (hasDirectory || paths.isAbsolute(command)) {
    const base = paths.isAbsolute(command) ? command : paths.resolve(cwd ?? process.cwd(), command);
    return candidates(base).find((c) => isExecutableFile(c, win));
  }
  const searchPath = (win ? (env.Path ?? env.PATH) : env.PATH) ?? "";
  for (const dir of searchPath.split(win ? ";" : ":")) {
    if (dir.length === 0) continue;
    const found = candidates(paths.join(dir, command)).find((c) => isExecutableFile(c, win));
    if (found) return found;
  }
  return undefined;
}

/** A command line for messages: `labflow lsp`. */
export function describeCommand(command: string, args: readonly string[]): string {
  const quote = (s: string) => (/^[\w@%+=:,./\\-]+$/.test(s) ? s : JSON.stringify(s));
  return [command, ...args].map(quote).join(" ");
}

/** Reads `labflow.server.args`, which must be a list of texts; anything else is refused. */
export function validArgs(value: unknown): string[] | undefined {
  if (!Array.isArray(value) || !value.every((a) => typeof a === "string")) return undefined;
  return value as string[];
}
