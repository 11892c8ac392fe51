//! Vision runs in the `labflow-vision` worker: `labflow` links no OpenCV and loads none while it
//! serves an editor; the worker does; a worker that is missing, dies, writes garbage or stops
//! answering is a clear error, never a hang or a panic.

use labflow::vision_worker::{Handle, Worker};
use labflow_drivers::DriverError;
use labflow_optics::{CameraModel, RenderOptions, Scene};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const LABFLOW: &str = env!("CARGO_BIN_EXE_labflow");
const WORKER: &str = env!("CARGO_BIN_EXE_labflow-vision");

/// The shared libraries an ELF executable names (its `DT_NEEDED` entries), read from the file.
fn needed(path: &str) -> Vec<String> {
    let data = std::fs::read(path).expect("the executable reads");
    assert_eq!(&data[..4], b"\x7fELF", "an ELF file");
    assert_eq!(data[4], 2, "a 64-bit ELF file");
    assert_eq!(data[5], 1, "a little-endian ELF file");
    let u16_at = |o: usize| u16::from_le_bytes([data[o], data[o + 1]]) as usize;
    let u64_at = |o: usize| u64::from_le_bytes(data[o..o + 8].try_into().expect("8 bytes")) as usize;
    let (phoff, phentsize, phnum) = (u64_at(0x20), u16_at(0x36), u16_at(0x38));
    let headers: Vec<(u32, usize, usize, usize)> = (0..phnum)
        .map(|i| {
            let h = phoff + i * phentsize;
            let kind = u32::from_le_bytes(data[h..h + 4].try_into().expect("4 bytes"));
            (kind, u64_at(h + 8), u64_at(h + 16), u64_at(h + 32))
        })
        .collect();
    // A virtual address in a loaded segment, as an offset in the file.
    let offset_of = |address: usize| {
        headers
            .iter()
            .find(|&&(kind, _, vaddr, filesz)| kind == 1 && (vaddr..vaddr + filesz).contains(&address))
            .map(|&(_, offset, vaddr, _)| address - vaddr + offset)
            .expect("the address is in a loaded segment")
    };
    let &(_, dynamic, _, size) = headers.iter().find(|h| h.0 == 2).expect("a dynamic section");
    let entries: Vec<(usize, usize)> = (0..size / 16).map(|i| (u64_at(dynamic + 16 * i), u64_at(dynamic + 16 * i + 8))).collect();
    let strtab = offset_of(entries.iter().find(|e| e.0 == 5).expect("a string table").1);
    entries
        .iter()
        .filter(|e| e.0 == 1)
        .map(|&(_, name)| {
            let start = strtab + name;
            let end = start + data[start..].iter().position(|&b| b == 0).expect("a terminated name");
            String::from_utf8_lossy(&data[start..end]).to_string()
        })
        .collect()
}

/// The files a running process has mapped (its libraries among them).
#[cfg(target_os = "linux")]
fn mapped(pid: u32) -> String {
    std::fs::read_to_string(format!("/proc/{pid}/maps")).expect("the process's maps read")
}

#[test]
fn labflow_names_no_opencv_library_and_the_worker_does() {
    let ours = needed(LABFLOW);
    assert!(ours.iter().any(|l| l.starts_with("libc.so")), "the reader finds libc: {ours:?}");
    assert!(!ours.iter().any(|l| l.contains("opencv")), "labflow links OpenCV: {ours:?}");
    let worker = needed(WORKER);
    assert!(worker.iter().any(|l| l.contains("opencv")), "the worker links OpenCV: {worker:?}");
}

#[cfg(target_os = "linux")]
#[test]
fn a_language_server_loads_no_opencv_and_a_serving_worker_does() {
    let mut lsp = Command::new(LABFLOW).arg("lsp").stdin(Stdio::piped()).stdout(Stdio::null()).spawn().expect("labflow lsp starts");
    // Long enough for the dynamic loader to have done its work.
    std::thread::sleep(Duration::from_millis(300));
    let maps = mapped(lsp.id());
    let _ = lsp.kill();
    let _ = lsp.wait();
    assert!(maps.contains("libc"), "the maps show the libraries");
    assert!(!maps.contains("opencv"), "labflow lsp loaded OpenCV");

    let mut worker = Command::new(WORKER).arg("serve").stdin(Stdio::piped()).stdout(Stdio::piped()).spawn().expect("the worker starts");
    std::thread::sleep(Duration::from_millis(300));
    let maps = mapped(worker.id());
    drop(worker.stdin.take());
    let status = worker.wait().expect("the worker ends");
    assert!(maps.contains("opencv"), "the worker loaded no OpenCV");
    assert!(status.success(), "the worker ends cleanly when its input ends: {status}");
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("labflow-vision-worker-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("a scratch folder");
    dir
}

/// An executable shell script.
#[cfg(unix)]
fn script(dir: &Path, name: &str, text: &str) -> PathBuf {
    use std::os::unix::fs::PermissionsExt;
    let path = dir.join(name);
    std::fs::write(&path, format!("#!/bin/sh\n{text}\n")).expect("writes the script");
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o755)).expect("makes it executable");
    path
}

fn model() -> CameraModel {
    CameraModel::pinhole(640, 480, 500.0, 500.0, 320.0, 240.0)
}

/// The failure of one rendered QR request to a worker at `path`, and how long it took.
fn failure(path: &Path, timeout: Duration) -> (String, Duration) {
    let start = Instant::now();
    let worker = Worker::start(path, timeout).expect("the worker starts");
    let handle = Handle::new(std::sync::Arc::new(worker));
    let result = handle.rendered_qr(model(), RenderOptions::default(), Scene::default());
    let Err(error) = result else { panic!("a worker at {} answered", path.display()) };
    assert!(matches!(error, DriverError::Unreachable { ref device, .. } if device == "vision"), "{error:?}");
    // And every later request fails at once.
    let again = Instant::now();
    assert!(handle.rendered_qr(model(), RenderOptions::default(), Scene::default()).is_err());
    assert!(again.elapsed() < Duration::from_secs(1));
    (error.to_string(), start.elapsed())
}

#[cfg(unix)]
#[test]
fn a_worker_that_dies_writes_garbage_or_hangs_is_a_clear_error() {
    let dir = scratch("broken");
    let (dies, _) = failure(&script(&dir, "dies", "exit 3"), Duration::from_secs(30));
    // Gone before the request is written, or after.
    assert!(dies.contains("vision worker") && (dies.contains("exited") || dies.contains("cannot be written to")), "{dies}");
    let (garbage, _) =
        failure(&script(&dir, "garbage", "printf 'Content-Length: 12\\r\\n\\r\\nnot a frame'; exec sleep 5"), Duration::from_secs(30));
    assert!(garbage.contains("broke its protocol"), "{garbage}");
    let (hangs, took) = failure(&script(&dir, "hangs", "exec sleep 30"), Duration::from_millis(500));
    assert!(hangs.contains("did not answer within"), "{hangs}");
    assert!(took < Duration::from_secs(10), "{took:?}");
}

#[test]
fn the_real_worker_answers_a_rendered_request() {
    let worker = Worker::start(Path::new(WORKER), Duration::from_secs(60)).expect("the worker starts");
    let handle = Handle::new(std::sync::Arc::new(worker));
    let found = handle.rendered_qr(model(), RenderOptions::default(), Scene::default()).expect("an empty scene reads");
    assert!(found.is_empty());
    // A camera model that is none is the driver error it was in one process.
    let bad = CameraModel::pinhole(640, 480, -1.0, 500.0, 320.0, 240.0);
    let other = Handle::new(std::sync::Arc::new(Worker::start(Path::new(WORKER), Duration::from_secs(60)).expect("starts")));
    let error = other.rendered_qr(bad, RenderOptions::default(), Scene::default()).expect_err("a negative focal length");
    assert!(error.to_string().contains("focal lengths must be positive"), "{error}");
}

#[test]
fn a_missing_worker_is_named_with_what_to_do() {
    let dir = scratch("missing");
    let missing = dir.join("no-such-worker");
    let output = Command::new(LABFLOW)
        .args(["dry-run", "protocols/qr_sort.lab", "--vision", "rendered"])
        .env("LABFLOW_VISION", &missing)
        .output()
        .expect("labflow runs");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("LABFLOW_VISION") && stderr.contains("labflow-vision"), "{stderr}");
    let output = Command::new(LABFLOW)
        .args(["calibrate", "homography", "pairs.csv"])
        .env("LABFLOW_VISION", &missing)
        .output()
        .expect("labflow runs");
    assert_eq!(output.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&output.stderr).contains("LABFLOW_VISION"));
}
