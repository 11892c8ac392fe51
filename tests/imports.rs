//! What `use "PATH"` reads and what it refuses: only regular files of UTF-8 text up to the size
//! limit, with the `.lab` (or, for script functions, `.rhai`) extension; everything else is
//! E0108 at the `use`, and nothing refused is ever quoted. Import cycles are reported once, at
//! the `use` that closes them.

use labflow::render::{self, Style};
use labflow_check::loader::{DiskFileSystem, FileSystem, MAX_FILE_BYTES};
use labflow_check::Checked;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// A directory of its own under the system's temporary directory, removed when dropped.
struct TempDir(PathBuf);

impl TempDir {
    fn new(name: &str) -> TempDir {
        let dir = std::env::temp_dir().join(format!("labflow-imports-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("temp dir");
        TempDir(dir)
    }

    fn write(&self, name: &str, contents: impl AsRef<[u8]>) -> PathBuf {
        let path = self.0.join(name);
        std::fs::write(&path, contents).expect("writable");
        path
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

#[cfg(unix)]
fn mkfifo(path: &Path) {
    use std::os::unix::ffi::OsStrExt;
    let name = std::ffi::CString::new(path.as_os_str().as_bytes()).expect("no NUL in the path");
    // SAFETY: `name` is a valid NUL-terminated path that lives across the call.
    let result = unsafe { libc::mkfifo(name.as_ptr(), 0o600) };
    assert_eq!(result, 0, "mkfifo {}", path.display());
}

fn rendered(checked: &Checked) -> String {
    let mut out = Vec::new();
    render::human(&checked.diagnostics, &checked.sources, Style { color: false, unicode: false }, &mut out).expect("renders");
    String::from_utf8(out).expect("utf-8")
}

/// `(code, line, column, message)` of every diagnostic.
fn found(checked: &Checked) -> Vec<(String, usize, usize, String)> {
    checked
        .diagnostics
        .iter()
        .map(|d| {
            let l = checked.sources.location(d.primary.span);
            (d.code.to_string(), l.line, l.column, d.message.clone())
        })
        .collect()
}

/// Checks a root file that holds one `use` of `target` (a path relative to the root).
fn import_one(dir: &TempDir, target: &str) -> Checked {
    let root = dir.write("root.lab", format!("use \"{target}\"\n"));
    labflow_check::check_file(&root, &DiskFileSystem).expect("the root is readable")
}

/// The one diagnostic of an import that must be refused: E0108 at line 1, column 5 (the quoted
/// path after `use `), its message naming what was found.
fn assert_refused(checked: &Checked, target: &str, says: &str) {
    let found = found(checked);
    assert_eq!(found.len(), 1, "{found:?}");
    let (code, line, column, message) = &found[0];
    assert_eq!((code.as_str(), *line, *column), ("E0108", 1, 5), "{message}");
    assert!(message.starts_with(&format!("cannot import `{target}`: ")) && message.contains(says), "{message}");
    // Only the root is in the program: nothing refused can be quoted.
    assert_eq!(checked.sources.files().count(), 1);
}

#[cfg(unix)]
#[test]
fn a_named_pipe_is_refused_without_being_opened() {
    // Opening a FIFO for reading waits for a writer that never comes: if the loader opened it,
    // this test would never end.
    let dir = TempDir::new("fifo");
    mkfifo(&dir.0.join("pipe.lab"));
    assert_refused(&import_one(&dir, "pipe.lab"), "pipe.lab", "it is a named pipe (FIFO), not a file");
    mkfifo(&dir.0.join("pipe.rhai"));
    let root = dir.write("scripts.lab", "use \"pipe.rhai\" { fn f() -> count }\n");
    let checked = labflow_check::check_file(&root, &DiskFileSystem).expect("readable");
    assert_refused(&checked, "pipe.rhai", "named pipe");
}

#[cfg(unix)]
#[test]
fn devices_and_directories_are_refused() {
    let dir = TempDir::new("devices");
    std::os::unix::fs::symlink("/dev/zero", dir.0.join("zero.lab")).expect("symlink");
    std::os::unix::fs::symlink("/dev/null", dir.0.join("null.rhai")).expect("symlink");
    std::fs::create_dir(dir.0.join("folder.lab")).expect("mkdir");
    assert_refused(&import_one(&dir, "zero.lab"), "zero.lab", "it is a character device, not a file");
    assert_refused(&import_one(&dir, "folder.lab"), "folder.lab", "it is a directory, not a file");
    let root = dir.write("scripts.lab", "use \"null.rhai\" { fn f() -> count }\n");
    let checked = labflow_check::check_file(&root, &DiskFileSystem).expect("readable");
    assert_refused(&checked, "null.rhai", "it is a character device, not a file");
}

#[test]
fn files_over_the_limit_are_refused_and_files_at_it_are_read() {
    let dir = TempDir::new("size");
    // A sparse file one byte over 4 MiB: refused from its size alone.
    let big = std::fs::File::create(dir.0.join("big.lab")).expect("creatable");
    big.set_len(MAX_FILE_BYTES as u64 + 1).expect("sized");
    assert_eq!(MAX_FILE_BYTES, 4 * 1024 * 1024);
    assert_refused(&import_one(&dir, "big.lab"), "big.lab", "it has 4194305 bytes; a file may have at most 4194304 (4 MiB)");
    // Exactly 4 MiB: one comment line and its line break. It is read, and has nothing in it.
    let mut text = String::from("// ");
    text.push_str(&"x".repeat(MAX_FILE_BYTES - 4));
    text.push('\n');
    assert_eq!(text.len(), MAX_FILE_BYTES);
    dir.write("full.lab", &text);
    let checked = import_one(&dir, "full.lab");
    assert_eq!(found(&checked), Vec::new());
    assert_eq!(checked.sources.files().count(), 2);
}

#[test]
fn what_is_not_protocol_text_is_refused_and_never_quoted() {
    let dir = TempDir::new("text");
    // The first line of a password file, where a protocol was expected.
    dir.write("passwd", "root:x:0:0:root:/root:/bin/bash\n");
    dir.write("binary.lab", b"lab cell { }\0\0\n");
    dir.write("latin1.lab", b"// caf\xe9\nlab cell { }\n");
    dir.write("notes.rhai.txt", "fn f() { 1 }\n");
    for (target, says) in [
        ("passwd", "only `.lab` files (modules) and `.rhai` files (script functions) are imported"),
        // `lab cell { }` is 12 bytes: the first NUL is at offset 12.
        ("binary.lab", "it contains a NUL byte (at offset 12), so it is not text"),
        // `// caf` is 6 bytes: the Latin-1 é is at offset 6.
        ("latin1.lab", "it is not UTF-8 text (byte 0xe9 at offset 6)"),
    ] {
        let checked = import_one(&dir, target);
        assert_refused(&checked, target, says);
        let text = rendered(&checked);
        assert!(!text.contains("root:x") && !text.contains("caf") && !text.contains("cell"), "{text}");
    }
    // Script functions come only from `.rhai` files.
    let root = dir.write("scripts.lab", "use \"notes.rhai.txt\" { fn f() -> count }\n");
    let checked = labflow_check::check_file(&root, &DiskFileSystem).expect("readable");
    assert_refused(&checked, "notes.rhai.txt", "only `.lab` files");
    assert!(!rendered(&checked).contains("fn f() { 1 }"));
    // The fixture's refused imports: none of their text is rendered.
    let fixture = Path::new("tests/fixtures/E0108.lab");
    let checked = labflow_check::check_file(fixture, &DiskFileSystem).expect("readable");
    let text = rendered(&checked);
    for secret in ["This line is not a protocol", "fn secret() { 42 }", "directory named like a module", "caf"] {
        assert!(!text.contains(secret), "`{secret}` was quoted:\n{text}");
    }
}

#[test]
fn a_lab_import_with_a_syntax_error_is_shown() {
    // A `.lab` file is a protocol: its syntax error is quoted at its own line.
    let dir = TempDir::new("syntax");
    dir.write("broken.lab", "lab cell {\n  arm ? \n}\n");
    let checked = import_one(&dir, "broken.lab");
    let found = found(&checked);
    assert_eq!(found.iter().map(|f| (f.0.as_str(), f.1, f.2)).collect::<Vec<_>>(), vec![("E0001", 2, 7)]);
    assert!(rendered(&checked).contains("arm ?"));
}

/// Files in memory, by path.
struct Files(HashMap<PathBuf, String>);

impl FileSystem for Files {
    fn read(&self, path: &Path) -> std::io::Result<String> {
        self.0.get(path).cloned().ok_or_else(|| std::io::Error::new(std::io::ErrorKind::NotFound, "no such file"))
    }
}

fn check_files(files: &[(&str, &str)]) -> Checked {
    let fs = Files(files.iter().map(|(p, t)| (PathBuf::from(p), t.to_string())).collect());
    let (root, text) = files[0];
    labflow_check::check(root, text, Some(Path::new(root)), &fs)
}

/// `(file, line, message)` of every E0108.
fn cycles(checked: &Checked) -> Vec<(String, usize, String)> {
    checked
        .diagnostics
        .iter()
        .filter(|d| d.code == "E0108")
        .map(|d| {
            let l = checked.sources.location(d.primary.span);
            (l.file, l.line, d.message.clone())
        })
        .collect()
}

#[test]
fn an_import_cycle_is_reported_once_where_it_closes() {
    // a imports b, b imports a: the walk from a reaches b, whose second line closes the cycle.
    let checked = check_files(&[("m/a.lab", "use \"b.lab\"\n"), ("m/b.lab", "// b\nuse \"a.lab\"\n")]);
    assert_eq!(
        cycles(&checked),
        vec![("m/b.lab".to_string(), 2, "import cycle: `m/a.lab` imports `m/b.lab` imports `m/a.lab`".to_string())]
    );
    // Three files in a circle, entered from outside it: reported at c's `use "b.lab"`.
    let checked = check_files(&[
        ("m/root.lab", "use \"a.lab\"\n"),
        ("m/a.lab", "use \"b.lab\"\n"),
        ("m/b.lab", "use \"c.lab\"\n"),
        ("m/c.lab", "use \"a.lab\"\n"),
    ]);
    assert_eq!(
        cycles(&checked),
        vec![("m/c.lab".to_string(), 1, "import cycle: `m/a.lab` imports `m/b.lab` imports `m/c.lab` imports `m/a.lab`".to_string())]
    );
    // A file that imports itself.
    let checked = check_files(&[("m/a.lab", "use \"a.lab\"\n")]);
    assert_eq!(cycles(&checked), vec![("m/a.lab".to_string(), 1, "`m/a.lab` imports itself".to_string())]);
    // Two files importing one third file (a diamond) is no cycle.
    let checked = check_files(&[
        ("m/a.lab", "use \"b.lab\"\nuse \"c.lab\"\n"),
        ("m/b.lab", "use \"d.lab\"\n"),
        ("m/c.lab", "use \"d.lab\"\n"),
        ("m/d.lab", "labware plate_x { }\n"),
    ]);
    assert_eq!(cycles(&checked), Vec::new());
}
