// Just enough of the `vscode` module to load the extension's bundle under plain Node and run its
// activation: what the extension itself uses is recorded; everything else vscode-languageclient
// touches is an inert stand-in that accepts any use.
"use strict";

function inert() {
  const target = function () {};
  return new Proxy(target, {
    get(t, key) {
      if (key === "then") return undefined; // not a promise
      if (key === Symbol.iterator) return function* () {};
      if (key === Symbol.toPrimitive) return () => "";
      if (key === "prototype") return t.prototype;
      if (!(key in t)) t[key] = inert();
      return t[key];
    },
    apply: () => inert(),
    construct: () => inert(),
  });
}

function createMock({ settings = {}, folder } = {}) {
  const state = {
    errors: [],
    warnings: [],
    infos: [],
    commands: new Map(),
    configListeners: [],
    channels: [],
    settings,
  };
  const disposable = () => ({ dispose() {} });
  const event = () => () => disposable();
  const uri = (fsPath) => ({ fsPath, scheme: "file", path: fsPath, toString: () => `file://${fsPath}` });

  class EventEmitter {
    constructor() {
      this.listeners = [];
      this.event = (listener) => {
        this.listeners.push(listener);
        return { dispose: () => (this.listeners = this.listeners.filter((l) => l !== listener)) };
      };
    }
    fire(value) {
      for (const l of this.listeners) l(value);
    }
    dispose() {}
  }
  class Disposable {
    constructor(fn) {
      this.fn = fn;
    }
    static from(...items) {
      return new Disposable(() => items.forEach((i) => i && i.dispose && i.dispose()));
    }
    dispose() {
      if (this.fn) this.fn();
    }
  }

  // The oldest VS Code the extension declares (engines.vscode in package.json).
  const engine = require("../package.json").engines.vscode.replace(/^[^\d]*/, "");
  const vscode = {
    version: engine,
    EventEmitter,
    Disposable,
    Uri: { file: uri, parse: (s) => uri(s.replace(/^file:\/\//, "")) },
    window: {
      createOutputChannel(name) {
        const channel = {
          name,
          text: "",
          append(s) {
            channel.text += s;
          },
          appendLine(s) {
            channel.text += s + "\n";
          },
          show() {},
          hide() {},
          clear() {
            channel.text = "";
          },
          replace(s) {
            channel.text = s;
          },
          dispose() {},
        };
        state.channels.push(channel);
        return channel;
      },
      showErrorMessage: async (message) => void state.errors.push(message),
      showWarningMessage: async (message) => void state.warnings.push(message),
      showInformationMessage: async (message) => void state.infos.push(message),
      onDidChangeActiveTextEditor: event(),
      onDidChangeVisibleTextEditors: event(),
      visibleTextEditors: [],
      activeTextEditor: undefined,
    },
    workspace: {
      workspaceFolders: folder ? [{ uri: uri(folder), name: "work", index: 0 }] : undefined,
      textDocuments: [],
      getConfiguration(section) {
        return {
          get(key, fallback) {
            const full = section ? `${section}.${key}` : key;
            return full in state.settings ? state.settings[full] : fallback;
          },
          has: (key) => `${section}.${key}` in state.settings,
        };
      },
      onDidChangeConfiguration(listener) {
        state.configListeners.push(listener);
        return disposable();
      },
      createFileSystemWatcher: () => ({
        onDidCreate: event(),
        onDidChange: event(),
        onDidDelete: event(),
        dispose() {},
      }),
      onDidOpenTextDocument: event(),
      onDidCloseTextDocument: event(),
      onDidChangeTextDocument: event(),
      onDidSaveTextDocument: event(),
      onWillSaveTextDocument: event(),
      onDidChangeWorkspaceFolders: event(),
      onDidCreateFiles: event(),
      onDidRenameFiles: event(),
      onDidDeleteFiles: event(),
      onWillCreateFiles: event(),
      onWillRenameFiles: event(),
      onWillDeleteFiles: event(),
    },
    commands: {
      registerCommand(id, fn) {
        state.commands.set(id, fn);
        return disposable();
      },
      executeCommand: async () => undefined,
    },
  };

  // Anything else: an inert stand-in, created on first use.
  const fallback = (obj) =>
    new Proxy(obj, {
      get(t, key) {
        if (key === "then") return undefined;
        if (!(key in t)) t[key] = inert();
        return t[key];
      },
    });
  vscode.window = fallback(vscode.window);
  vscode.workspace = fallback(vscode.workspace);
  vscode.commands = fallback(vscode.commands);
  /** Changes settings and tells the extension, as VS Code does. */
  state.changeSettings = (changes) => {
    Object.assign(state.settings, changes);
    const keys = Object.keys(changes);
    for (const l of state.configListeners) {
      l({ affectsConfiguration: (s) => keys.some((k) => k === s || k.startsWith(s + ".")) });
    }
  };
  return { vscode: fallback(vscode), state };
}

module.exports = { createMock };
