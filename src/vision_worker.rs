//! The vision worker, from the `labflow` side. This process links no OpenCV (loading it and its
//! codecs took a quarter of a second before `--version` could answer); vision runs in
//! `labflow-vision`, started when something needs it: `dry-run --vision rendered`, a cell file's
//! real cameras, `labflow calibrate`.
//!
//! The worker is found through `LABFLOW_VISION` when it is set, else beside this executable,
//! else on `PATH`. It is spoken to over its standard input and output
//! ([`labflow_optics::wire`]): every request waits at most [`TIMEOUT`] for its reply, and a
//! worker that exits, stops answering or writes what is not the protocol fails that request and
//! every later one with a `DriverError::Unreachable` saying so, never a hang or a panic.

use labflow_drivers::cellfile::CameraSource;
use labflow_drivers::traits::{Camera, Image, MarkerDetection, QrDetection, Vision};
use labflow_drivers::units::Millimetres;
use labflow_drivers::DriverError;
use labflow_optics::wire::{self, CalibrateCommand, Detect, Envelope, Reply, Request};
use labflow_optics::{CameraModel, RenderOptions, Scene};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Mutex, MutexGuard, OnceLock};
use std::time::{Duration, Instant};

/// The worker's executable.
pub const EXECUTABLE: &str = "labflow-vision";

/// The environment variable that names the worker's executable.
pub const ENV: &str = "LABFLOW_VISION";

/// The longest a request waits for its reply. A rendered 1920 × 1080 frame takes a few tens of
/// milliseconds, opening a USB camera a few seconds; a worker silent for this long is taken for
/// hung, and stopped.
pub const TIMEOUT: Duration = Duration::from_secs(60);

/// The device name a failure of the worker itself is reported under.
const DEVICE: &str = "vision";

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// The worker's executable: `LABFLOW_VISION`, else beside this executable, else on `PATH`; or
/// what is missing, in words.
pub fn locate() -> Result<PathBuf, String> {
    if let Some(named) = std::env::var_os(ENV).filter(|v| !v.is_empty()) {
        let path = PathBuf::from(&named);
        return if path.is_file() {
            Ok(path)
        } else {
            Err(format!("{ENV} names {}, which is not a file: it should name the `{EXECUTABLE}` executable", path.display()))
        };
    }
    let file = format!("{EXECUTABLE}{}", std::env::consts::EXE_SUFFIX);
    let beside = std::env::current_exe().ok().and_then(|exe| exe.parent().map(|dir| dir.join(&file)));
    if let Some(path) = beside.as_ref().filter(|p| p.is_file()) {
        return Ok(path.clone());
    }
    if let Some(path) =
        std::env::var_os("PATH").and_then(|paths| std::env::split_paths(&paths).map(|d| d.join(&file)).find(|p| p.is_file()))
    {
        return Ok(path);
    }
    let beside = beside.map(|p| format!("not at {}, ", p.display())).unwrap_or_default();
    Err(format!(
        "vision runs in the `{EXECUTABLE}` worker, which is {beside}not on PATH and not named by {ENV}: \
         `cargo build` or `make build` builds it beside `labflow`, `cargo install --path .` installs both"
    ))
}

/// Runs `labflow calibrate ...` in the worker, its report and errors straight to this process's
/// output; returns its exit code.
pub fn calibrate(command: &CalibrateCommand) -> Result<i32, String> {
    let path = locate()?;
    let status = Command::new(&path)
        .arg(wire::CALIBRATE)
        .args(command.to_args())
        .stdin(Stdio::null())
        .status()
        .map_err(|e| format!("cannot start the vision worker {}: {e}", path.display()))?;
    status.code().ok_or_else(|| format!("the vision worker {} stopped without an exit code ({status})", path.display()))
}

/// A reply and its binary part, or why there is none.
type Answer = Result<(Reply, Vec<u8>), DriverError>;

/// Requests waiting for their replies, and why the worker can answer no more once it cannot.
#[derive(Default)]
struct Pending {
    waiting: HashMap<u64, mpsc::Sender<Answer>>,
    dead: Option<String>,
}

/// One running worker, shared by everything in this process that needs vision.
pub struct Worker {
    path: PathBuf,
    child: Mutex<Child>,
    stdin: Mutex<Option<ChildStdin>>,
    pending: Arc<Mutex<Pending>>,
    next_id: AtomicU64,
    next_handle: AtomicU64,
    timeout: Duration,
}

impl Worker {
    /// This process's worker, started on first use.
    pub fn shared() -> Result<Arc<Worker>, String> {
        static SHARED: OnceLock<Result<Arc<Worker>, String>> = OnceLock::new();
        SHARED.get_or_init(|| Worker::start(&locate()?, TIMEOUT).map(Arc::new)).clone()
    }

    /// Starts the worker at `path`; each request waits at most `timeout`.
    pub fn start(path: &Path, timeout: Duration) -> Result<Worker, String> {
        let mut child = Command::new(path)
            .arg(wire::SERVE)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .map_err(|e| format!("cannot start the vision worker {}: {e}", path.display()))?;
        let (Some(stdin), Some(mut stdout)) = (child.stdin.take(), child.stdout.take()) else {
            let _ = child.kill();
            return Err(format!("the vision worker {} has no pipes", path.display()));
        };
        let pending = Arc::new(Mutex::new(Pending::default()));
        let reader = pending.clone();
        let name = path.display().to_string();
        std::thread::Builder::new()
            .name("vision worker".to_string())
            .spawn(move || {
                let why = loop {
                    let frame = match wire::read_frame(&mut stdout) {
                        Ok(Some(frame)) => frame,
                        Ok(None) => break "exited".to_string(),
                        Err(e) => break format!("broke its protocol ({e})"),
                    };
                    match frame.decode::<Reply>() {
                        Ok((id, Ok(reply))) => {
                            // A reply nobody waits for (a closed handle, a request that timed
                            // out) is dropped.
                            if let Some(waiter) = lock(&reader).waiting.remove(&id) {
                                let _ = waiter.send(Ok((reply, frame.binary)));
                            }
                        }
                        Ok((_, Err(e))) => break format!("broke its protocol (a reply it cannot be: {e})"),
                        Err(e) => break format!("broke its protocol ({e})"),
                    }
                };
                fail_all(&reader, format!("the vision worker {name} {why}"));
            })
            .map_err(|e| format!("cannot start a thread for the vision worker: {e}"))?;
        Ok(Worker {
            path: path.to_path_buf(),
            child: Mutex::new(child),
            stdin: Mutex::new(Some(stdin)),
            pending,
            next_id: AtomicU64::new(1),
            next_handle: AtomicU64::new(1),
            timeout,
        })
    }

    /// A fresh handle number, for a rendered vision or a camera.
    pub fn handle(&self) -> u64 {
        self.next_handle.fetch_add(1, Ordering::Relaxed)
    }

    fn send(&self, id: u64, request: &Request) -> Result<(), DriverError> {
        let mut stdin = lock(&self.stdin);
        let Some(pipe) = stdin.as_mut() else { return Err(self.dead()) };
        match wire::write_frame(pipe, &Envelope { id, body: request }, &[]) {
            Ok(()) => Ok(()),
            // A request that cannot be written as the protocol (a path that is not UTF-8, a
            // number that is not finite) fails alone.
            Err(wire::FrameError::Json(e)) => Err(DriverError::Unreachable {
                device: DEVICE.to_string(),
                reason: format!("a request the vision worker cannot be sent: {e}"),
            }),
            Err(wire::FrameError::TooLarge { part, len, max }) => Err(DriverError::Unreachable {
                device: DEVICE.to_string(),
                reason: format!("a request of {len} bytes of {part} for the vision worker, more than {max}"),
            }),
            Err(e) => {
                *stdin = None;
                drop(stdin);
                self.stop(format!("the vision worker {} cannot be written to ({e})", self.path.display()));
                Err(self.dead())
            }
        }
    }

    /// Sends a request and waits for its reply.
    pub fn call(&self, request: &Request) -> Answer {
        let id = self.next_id.fetch_add(1, Ordering::Relaxed);
        let (send, receive) = mpsc::channel();
        {
            let mut pending = lock(&self.pending);
            if pending.dead.is_some() {
                drop(pending);
                return Err(self.dead());
            }
            pending.waiting.insert(id, send);
        }
        if let Err(e) = self.send(id, request) {
            lock(&self.pending).waiting.remove(&id);
            return Err(e);
        }
        let deadline = Instant::now() + self.timeout;
        match receive.recv_timeout(deadline.saturating_duration_since(Instant::now())) {
            Ok(answer) => answer,
            Err(mpsc::RecvTimeoutError::Disconnected) => Err(self.dead()),
            Err(mpsc::RecvTimeoutError::Timeout) => {
                lock(&self.pending).waiting.remove(&id);
                self.stop(format!("the vision worker {} did not answer within {} s", self.path.display(), self.timeout.as_secs()));
                Err(self.dead())
            }
        }
    }

    /// Sends a request whose reply nobody waits for (closing a handle).
    fn tell(&self, request: &Request) {
        if lock(&self.pending).dead.is_none() {
            let id = self.next_id.fetch_add(1, Ordering::Relaxed);
            let _ = self.send(id, request);
        }
    }

    /// Stops a worker that cannot be trusted any more, failing every request that waits.
    fn stop(&self, why: String) {
        let _ = lock(&self.child).kill();
        fail_all(&self.pending, why);
    }

    fn dead(&self) -> DriverError {
        let why = lock(&self.pending).dead.clone().unwrap_or_else(|| format!("the vision worker {} exited", self.path.display()));
        DriverError::Unreachable { device: DEVICE.to_string(), reason: why }
    }
}

/// Fails every waiting request with `why`, and every later one (the first reason stays).
fn fail_all(pending: &Mutex<Pending>, why: String) {
    let mut pending = lock(pending);
    let why = pending.dead.get_or_insert(why).clone();
    for (_, waiter) in pending.waiting.drain() {
        let _ = waiter.send(Err(DriverError::Unreachable { device: DEVICE.to_string(), reason: why.clone() }));
    }
}

impl Drop for Worker {
    fn drop(&mut self) {
        // Its input ends: the worker finishes what it has and exits.
        lock(&self.stdin).take();
        let mut child = lock(&self.child);
        let deadline = Instant::now() + Duration::from_secs(2);
        while Instant::now() < deadline {
            if !matches!(child.try_wait(), Ok(None)) {
                return;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        let _ = child.kill();
        let _ = child.wait();
    }
}

/// A reply of the wrong kind.
fn unexpected(reply: Reply, wanted: &str) -> DriverError {
    match reply {
        Reply::Failed(e) => e,
        other => DriverError::Protocol { device: "vision worker".to_string(), message: format!("{wanted} asked, {other:?} answered") },
    }
}

/// A handle of the worker's, closed when the last of its users is dropped.
pub struct Handle {
    worker: Arc<Worker>,
    id: u64,
}

impl Handle {
    pub fn new(worker: Arc<Worker>) -> Handle {
        let id = worker.handle();
        Handle { worker, id }
    }

    pub fn id(&self) -> u64 {
        self.id
    }

    pub fn worker(&self) -> &Worker {
        &self.worker
    }

    /// Markers in a frame the worker renders from `scene` through `model`.
    pub fn rendered_markers(
        &self,
        model: CameraModel,
        options: RenderOptions,
        scene: Scene,
        dictionary: &str,
        size: Millimetres,
    ) -> Result<Vec<MarkerDetection>, DriverError> {
        let detect = Detect::Markers { dictionary: dictionary.to_string(), size_mm: size.get() };
        match self.worker.call(&Request::Rendered { vision: self.id, model, options, scene, detect })?.0 {
            Reply::Markers(found) => Ok(found),
            other => Err(unexpected(other, "markers")),
        }
    }

    /// QR codes in a frame the worker renders from `scene` through `model`.
    pub fn rendered_qr(&self, model: CameraModel, options: RenderOptions, scene: Scene) -> Result<Vec<QrDetection>, DriverError> {
        match self.worker.call(&Request::Rendered { vision: self.id, model, options, scene, detect: Detect::Qr })?.0 {
            Reply::Qr(found) => Ok(found),
            other => Err(unexpected(other, "QR codes")),
        }
    }
}

impl Drop for Handle {
    fn drop(&mut self) {
        self.worker.tell(&Request::Close { handle: self.id });
    }
}

/// A real camera opened in the worker: what it said of its frames, its `Camera` and its
/// `Vision`.
pub struct OpenedCamera {
    pub state: String,
    pub camera: Arc<dyn Camera>,
    pub vision: Arc<dyn Vision>,
}

/// Opens a real camera in the worker, at the size of `model`, read with `model`.
pub async fn open_camera(source: &CameraSource, model: CameraModel) -> Result<OpenedCamera, String> {
    let worker = Worker::shared()?;
    let handle = Arc::new(Handle::new(worker));
    let request = Request::Open { camera: handle.id, source: source.clone(), model };
    let asking = handle.clone();
    let answer = tokio::task::spawn_blocking(move || asking.worker.call(&request))
        .await
        .unwrap_or_else(|e| Err(DriverError::Unreachable { device: DEVICE.to_string(), reason: e.to_string() }));
    match answer.map_err(|e| e.to_string())?.0 {
        Reply::Opened { state } => {
            Ok(OpenedCamera { state, camera: Arc::new(WorkerCamera(handle.clone())), vision: Arc::new(WorkerVision(handle)) })
        }
        Reply::NotOpened(why) => Err(why),
        other => Err(unexpected(other, "a camera opened").to_string()),
    }
}

/// A request to a real camera, on tokio's blocking threads: a real run's clock goes on meanwhile.
async fn ask(handle: &Arc<Handle>, request: Request) -> Answer {
    let handle = handle.clone();
    tokio::task::spawn_blocking(move || handle.worker.call(&request))
        .await
        .unwrap_or_else(|e| Err(DriverError::Unreachable { device: DEVICE.to_string(), reason: e.to_string() }))
}

/// A real camera's frames, from the worker.
struct WorkerCamera(Arc<Handle>);

#[async_trait::async_trait]
impl Camera for WorkerCamera {
    async fn capture(&self) -> Result<Image, DriverError> {
        match ask(&self.0, Request::Capture { camera: self.0.id }).await? {
            (Reply::Image { width, height, channels }, data) => {
                if data.len() as u64 != u64::from(width) * u64::from(height) * u64::from(channels) {
                    return Err(DriverError::Protocol {
                        device: "vision worker".to_string(),
                        message: format!("a {width} × {height} × {channels} frame of {} bytes", data.len()),
                    });
                }
                Ok(Image { width, height, channels, data })
            }
            (other, _) => Err(unexpected(other, "a frame")),
        }
    }
}

/// The OpenCV pipeline over a real camera, in the worker, taking the language's dictionary names
/// (`36h11` for AprilTag).
struct WorkerVision(Arc<Handle>);

#[async_trait::async_trait]
impl Vision for WorkerVision {
    async fn detect_markers(&self, dictionary: &str, size: Millimetres) -> Result<Vec<MarkerDetection>, DriverError> {
        let detect = Detect::Markers { dictionary: crate::vision_sim::dictionary_name(dictionary), size_mm: size.get() };
        match ask(&self.0, Request::Detect { camera: self.0.id, detect }).await?.0 {
            Reply::Markers(found) => Ok(found),
            other => Err(unexpected(other, "markers")),
        }
    }

    async fn detect_qr(&self) -> Result<Vec<QrDetection>, DriverError> {
        match ask(&self.0, Request::Detect { camera: self.0.id, detect: Detect::Qr }).await?.0 {
            Reply::Qr(found) => Ok(found),
            other => Err(unexpected(other, "QR codes")),
        }
    }
}
