//! Loading a program: the root file and, transitively, everything it imports.
//!
//! The interpreter does no I/O of its own: files come through a [`FileSystem`], so the command
//! line reads the disk and the language server reads its open buffers first. The standard library
//! is embedded and never read from disk.

use crate::source::{SourceFile, SourceMap};
use crate::stdlib;
use labflow_grammar::ast::{self, Ident, UseTail, UseTarget};
use labflow_grammar::{Diagnostic, FileId, Span};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Files larger than this are refused instead of parsed.
pub const MAX_FILE_BYTES: usize = 64 * 1024 * 1024;

/// Where source text comes from.
pub trait FileSystem {
    fn read(&self, path: &Path) -> std::io::Result<String>;
}

/// The real disk.
pub struct DiskFileSystem;

impl FileSystem for DiskFileSystem {
    fn read(&self, path: &Path) -> std::io::Result<String> {
        let metadata = std::fs::metadata(path)?;
        if metadata.len() > MAX_FILE_BYTES as u64 {
            return Err(std::io::Error::other(format!("the file has {} bytes; the limit is {MAX_FILE_BYTES}", metadata.len())));
        }
        std::fs::read_to_string(path)
    }
}

/// Which items of a module an import brings into scope.
#[derive(Clone, Debug)]
pub enum Imported {
    All,
    Named(Vec<Ident>),
}

#[derive(Clone, Debug)]
pub struct Import {
    /// The module imported, an index into [`Loaded::modules`].
    pub module: usize,
    pub items: Imported,
    pub span: Span,
}

#[derive(Clone, Debug)]
pub struct LoadedModule {
    pub file: FileId,
    /// `std::labware` for the stdlib, the file name otherwise.
    pub name: String,
    pub is_std: bool,
    /// `None` when the file did not parse.
    pub ast: Option<ast::Module>,
    pub imports: Vec<Import>,
    /// `use "f.rhai" { ... }` of this module: the span of the `use` and the index of the file in
    /// [`Loaded::scripts`].
    pub script_uses: Vec<(Span, usize)>,
}

/// A Rhai file imported for its functions. Its text is in the source map; the interpreter
/// compiles it while checking.
#[derive(Clone, Debug)]
pub struct LoadedScript {
    pub file: FileId,
    pub name: String,
}

#[derive(Clone, Debug, Default)]
pub struct Loaded {
    pub sources: SourceMap,
    /// The root is module 0.
    pub modules: Vec<LoadedModule>,
    pub scripts: Vec<LoadedScript>,
    pub diagnostics: Vec<Diagnostic>,
}

#[derive(Clone, PartialEq, Eq, Hash)]
enum ModuleKey {
    Std(String),
    File(PathBuf),
    Script(PathBuf),
}

/// Loads `root_name` with the text `root_text`, then every module it imports.
pub fn load(root_name: &str, root_text: &str, root_path: Option<&Path>, fs: &dyn FileSystem) -> Loaded {
    load_with_tree(root_name, root_text, root_path, fs, None)
}

/// As [`load`], with the root's tree already parsed (an editor's incremental reparse). The
/// tree must be the parse of `root_text` with file id 0.
pub fn load_with_tree(
    root_name: &str,
    root_text: &str,
    root_path: Option<&Path>,
    fs: &dyn FileSystem,
    root_tree: Option<ast::Module>,
) -> Loaded {
    let mut loader = Loader { loaded: Loaded::default(), keys: HashMap::new(), fs };
    let key = match root_path {
        Some(path) => ModuleKey::File(normalize(path)),
        None => ModuleKey::File(PathBuf::from(root_name)),
    };
    let root = match root_tree {
        Some(tree) => loader.add_parsed(key, root_name.to_string(), root_text.to_string(), root_path.map(Path::to_path_buf), tree),
        None => loader.add_module(key, root_name.to_string(), root_text.to_string(), root_path.map(Path::to_path_buf), false),
    };
    let mut queue = vec![root];
    while let Some(index) = queue.pop() {
        let uses = loader.uses_of(index);
        for use_decl in uses {
            if let Some((import, new)) = loader.resolve(index, &use_decl) {
                loader.loaded.modules[index].imports.push(import);
                if let Some(new) = new {
                    queue.push(new);
                }
            }
        }
    }
    loader.loaded
}

struct Loader<'a> {
    loaded: Loaded,
    keys: HashMap<ModuleKey, usize>,
    fs: &'a dyn FileSystem,
}

impl Loader<'_> {
    fn add_module(&mut self, key: ModuleKey, name: String, text: String, origin: Option<PathBuf>, is_std: bool) -> usize {
        let display = if is_std { format!("std/{}.lab", name.trim_start_matches("std::").replace("::", "/")) } else { name.clone() };
        let file = self.loaded.sources.add(SourceFile::new(display, text, origin));
        let text = self.loaded.sources.get(file).map(|f| f.text.as_str()).unwrap_or("");
        let ast = match labflow_grammar::parse(file, text) {
            Ok(module) => Some(module),
            Err(diagnostic) => {
                self.loaded.diagnostics.push(*diagnostic);
                None
            }
        };
        let index = self.loaded.modules.len();
        self.loaded.modules.push(LoadedModule { file, name, is_std, ast, imports: Vec::new(), script_uses: Vec::new() });
        self.keys.insert(key, index);
        index
    }

    fn add_parsed(&mut self, key: ModuleKey, name: String, text: String, origin: Option<PathBuf>, tree: ast::Module) -> usize {
        let file = self.loaded.sources.add(SourceFile::new(name.clone(), text, origin));
        let index = self.loaded.modules.len();
        self.loaded.modules.push(LoadedModule { file, name, is_std: false, ast: Some(tree), imports: Vec::new(), script_uses: Vec::new() });
        self.keys.insert(key, index);
        index
    }

    fn uses_of(&self, index: usize) -> Vec<ast::Use> {
        let Some(ast) = &self.loaded.modules[index].ast else { return Vec::new() };
        ast.items
            .iter()
            .filter_map(|item| match item {
                ast::Item::Use(u) => Some(u.clone()),
                _ => None,
            })
            .collect()
    }

    /// Resolves one `use`: the import, and the index of a module loaded for the first time.
    fn resolve(&mut self, from: usize, use_decl: &ast::Use) -> Option<(Import, Option<usize>)> {
        match &use_decl.target {
            UseTarget::Path { segments, tail } => self.resolve_std(segments, tail, use_decl.span),
            UseTarget::File { path, span } if is_rhai(path) => {
                if use_decl.functions.is_empty() {
                    self.loaded.diagnostics.push(
                        Diagnostic::error(
                            "E0108",
                            "a Rhai file is imported with the signatures of its functions",
                            use_decl.span,
                            "no signatures",
                        )
                        .with_hint(format!(
                            "write e.g. `use {} {{ fn bin_for(label: text) -> text }}`",
                            labflow_grammar::format::quote(path)
                        )),
                    );
                }
                if let Some(script) = self.load_script(from, path, *span) {
                    self.loaded.modules[from].script_uses.push((use_decl.span, script));
                }
                None
            }
            UseTarget::File { path, span } => {
                if let Some(first) = use_decl.functions.first() {
                    self.loaded.diagnostics.push(
                        Diagnostic::error(
                            "E0108",
                            "only a Rhai file (`.rhai`) provides script functions",
                            first.span,
                            "not in a Rhai file",
                        )
                        .with_hint("declare the function with `script fn ... { }` in the Lab file, or move it to a `.rhai` file"),
                    );
                }
                self.resolve_file(from, path, *span, use_decl.span)
            }
        }
    }

    /// Reads a Rhai file once, however many `use`s name it.
    fn load_script(&mut self, from: usize, path: &str, path_span: Span) -> Option<usize> {
        let full = self.path_from(from, path);
        let key = ModuleKey::Script(full.clone());
        if let Some(&index) = self.keys.get(&key) {
            return Some(index);
        }
        let text = self.read(&full, path, path_span)?;
        let name = full.to_string_lossy().to_string();
        let file = self.loaded.sources.add(SourceFile::new(name.clone(), text, Some(full)));
        let index = self.loaded.scripts.len();
        self.loaded.scripts.push(LoadedScript { file, name });
        self.keys.insert(key, index);
        Some(index)
    }

    fn path_from(&self, from: usize, path: &str) -> PathBuf {
        let importer = &self.loaded.modules[from];
        let origin = self.loaded.sources.get(importer.file).and_then(|f| f.origin.clone());
        let base = origin.as_deref().and_then(Path::parent).map(Path::to_path_buf).unwrap_or_default();
        normalize(&base.join(path))
    }

    /// Reads an imported file, reporting why it cannot be read at the path that names it.
    fn read(&mut self, full: &Path, path: &str, path_span: Span) -> Option<String> {
        match self.fs.read(full) {
            Ok(text) if text.len() > MAX_FILE_BYTES => {
                self.loaded.diagnostics.push(Diagnostic::error(
                    "E0108",
                    format!("cannot import `{path}`: the file is larger than {MAX_FILE_BYTES} bytes"),
                    path_span,
                    "too large",
                ));
                None
            }
            Ok(text) => Some(text),
            Err(error) => {
                self.loaded.diagnostics.push(
                    Diagnostic::error("E0108", format!("cannot import `{path}`: {error}"), path_span, "cannot read this file")
                        .with_hint(format!("the path is relative to the importing file; it resolved to `{}`", full.display())),
                );
                None
            }
        }
    }

    fn resolve_std(&mut self, segments: &[Ident], tail: &UseTail, use_span: Span) -> Option<(Import, Option<usize>)> {
        let first = segments.first()?;
        if first.name != "std" {
            self.loaded.diagnostics.push(
                Diagnostic::error("E0108", format!("unknown module `{}`", first.name), first.span, "not a module")
                    .with_hint("standard modules start with `std::`; import your own files by path, e.g. `use \"cell.lab\"`"),
            );
            return None;
        }
        let names: Vec<&str> = segments[1..].iter().map(|s| s.name.as_str()).collect();
        if names.is_empty() {
            self.loaded.diagnostics.push(Diagnostic::error(
                "E0108",
                "`use std` needs a module, e.g. `use std::labware::microplate_96`",
                use_span,
                "incomplete import",
            ));
            return None;
        }
        // `std::a::b` is module `a/b` if there is one, else item `b` of module `a` (unless a glob
        // or a group follows, in which case every segment is the module).
        let whole = names.join("/");
        let (module_path, items) = match tail {
            UseTail::All(_) => (whole, Imported::All),
            UseTail::Group(group) => (whole, Imported::Named(group.clone())),
            UseTail::Single if stdlib::module(&whole).is_some() => (whole, Imported::All),
            UseTail::Single if names.len() >= 2 => {
                let item = segments.last().cloned()?;
                (names[..names.len() - 1].join("/"), Imported::Named(vec![item]))
            }
            UseTail::Single => (whole, Imported::All),
        };
        let Some(text) = stdlib::module(&module_path) else {
            let module_span = segments[1].span.to(segments[segments.len() - 1].span);
            let mut diagnostic = Diagnostic::error(
                "E0108",
                format!("the standard library has no module `std::{}`", module_path.replace('/', "::")),
                module_span,
                "no such module",
            );
            if let Some(near) = labflow_grammar::did_you_mean(&module_path, stdlib::module_names()) {
                diagnostic = diagnostic.with_hint(format!("did you mean `std::{}`?", near.replace('/', "::")));
            } else {
                let all: Vec<String> = stdlib::module_names().map(|m| format!("std::{m}")).collect();
                diagnostic = diagnostic.with_hint(format!("the standard modules are {}", all.join(", ")));
            }
            self.loaded.diagnostics.push(diagnostic);
            return None;
        };
        let key = ModuleKey::Std(module_path.clone());
        if let Some(&index) = self.keys.get(&key) {
            return Some((Import { module: index, items, span: use_span }, None));
        }
        let name = format!("std::{}", module_path.replace('/', "::"));
        let index = self.add_module(key, name, text.to_string(), None, true);
        Some((Import { module: index, items, span: use_span }, Some(index)))
    }

    fn resolve_file(&mut self, from: usize, path: &str, path_span: Span, use_span: Span) -> Option<(Import, Option<usize>)> {
        let full = self.path_from(from, path);
        let key = ModuleKey::File(full.clone());
        if let Some(&index) = self.keys.get(&key) {
            return Some((Import { module: index, items: Imported::All, span: use_span }, None));
        }
        let text = self.read(&full, path, path_span)?;
        let name = full.to_string_lossy().to_string();
        let index = self.add_module(key, name, text, Some(full), false);
        Some((Import { module: index, items: Imported::All, span: use_span }, Some(index)))
    }
}

fn is_rhai(path: &str) -> bool {
    Path::new(path).extension().is_some_and(|e| e.eq_ignore_ascii_case("rhai"))
}

/// Removes `.` and `..` components without touching the disk, so that one file imported along
/// two paths is loaded once.
fn normalize(path: &Path) -> PathBuf {
    let mut out = PathBuf::new();
    for component in path.components() {
        match component {
            std::path::Component::CurDir => {}
            std::path::Component::ParentDir => {
                if out.file_name().is_some() && !out.ends_with("..") {
                    out.pop();
                } else {
                    out.push("..");
                }
            }
            other => out.push(other.as_os_str()),
        }
    }
    out
}
