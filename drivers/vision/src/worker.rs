//! The vision worker: the process that runs OpenCV for `labflow`, which links none of it (a
//! process that links OpenCV and its codecs takes a quarter of a second to start).
//!
//! `labflow-vision serve` answers [`labflow_optics::wire`] requests on standard input with
//! replies on standard output until its input ends: rendered frames detected in (the scene is
//! sent with each request), and real cameras opened, captured from and detected in. Requests are
//! answered on a few threads, each handle's in the order they came; a request the worker cannot
//! read is answered with a `DriverError::Protocol`, and a stream it cannot read ends it with a
//! message on standard error (the parent sees its replies stop and says so).
//! `labflow-vision calibrate ...` runs one calibration ([`crate::command`]).

use crate::camera::CameraModel;
use crate::error::VisionError;
use crate::render::Renderer;
use crate::vision::VisionPipeline;
use crate::{AtEnd, FolderCamera, OpenCvVision, UsbCamera, UsbCameraOptions, VideoCamera};
use labflow_drivers::cellfile::CameraSource;
use labflow_drivers::traits::{Camera, Vision};
use labflow_drivers::units::Millimetres;
use labflow_drivers::DriverError;
use labflow_optics::wire::{self, Detect, Envelope, Reply, Request};
use std::collections::HashMap;
use std::ffi::OsString;
use std::io::{Read, Write};
use std::sync::mpsc;
use std::sync::{Arc, Mutex, MutexGuard};

/// The most handles (rendered visions, cameras) the worker keeps at once: a parent that never
/// closes any is refused before it fills the memory.
const MAX_HANDLES: usize = 4096;

/// The name the worker's own failures are reported under.
const DEVICE: &str = "vision worker";

/// The worker's command line: `serve`, or `calibrate ...`. Returns the exit code.
pub fn main(args: Vec<OsString>) -> i32 {
    match args.get(1).and_then(|a| a.to_str()) {
        Some(wire::SERVE) if args.len() == 2 => serve(std::io::stdin().lock(), std::io::stdout()),
        Some(wire::CALIBRATE) => crate::command::run(&args[2..]),
        _ => {
            let _ = writeln!(
                std::io::stderr(),
                "labflow-vision is labflow's vision worker: `labflow` starts it for `dry-run --vision rendered`, real cameras and `calibrate`"
            );
            2
        }
    }
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// What a handle holds.
enum Handle {
    /// A rendered vision's renderer and detectors, or why they could not be made (told at each
    /// detection, as the in-process rendered vision did).
    Rendered(Result<(Renderer, VisionPipeline), VisionError>),
    /// An opened camera and the pipeline over it.
    Camera { camera: Arc<dyn Camera>, vision: OpenCvVision },
}

/// Every handle, each behind its own lock so that one handle's requests run in order.
type Handles = Mutex<HashMap<u64, Arc<Mutex<Handle>>>>;

/// Serves requests from `input` until it ends; returns the exit code.
pub fn serve(mut input: impl Read, output: impl Write + Send + 'static) -> i32 {
    let output = Arc::new(Mutex::new(output));
    let handles: Arc<Handles> = Arc::new(Mutex::new(HashMap::new()));
    let threads = std::thread::available_parallelism().map_or(2, |n| n.get()).clamp(1, 8);
    // One queue per thread, a handle always on the same one: its requests run in order.
    let mut queues = Vec::new();
    let mut joins = Vec::new();
    for n in 0..threads {
        let (send, receive) = mpsc::channel::<(u64, Request)>();
        let (output, handles) = (output.clone(), handles.clone());
        let spawned = std::thread::Builder::new().name(format!("vision {n}")).spawn(move || {
            for (id, request) in receive {
                let (reply, binary) = answer(&handles, request);
                let mut out = lock(&output);
                if wire::write_frame(&mut *out, &Envelope { id, body: reply }, &binary).is_err() {
                    // The parent is gone; the reader finds its input ended.
                    return;
                }
            }
        });
        match spawned {
            Ok(join) => {
                queues.push(send);
                joins.push(join);
            }
            Err(e) => {
                let _ = writeln!(std::io::stderr(), "labflow-vision: cannot start a thread: {e}");
                return 2;
            }
        }
    }
    let code = loop {
        let frame = match wire::read_frame(&mut input) {
            Ok(Some(frame)) => frame,
            Ok(None) => break 0,
            Err(e) => {
                let _ = writeln!(std::io::stderr(), "labflow-vision: {e}");
                break 2;
            }
        };
        match frame.decode::<Request>() {
            Ok((id, Ok(request))) => {
                let handle = match &request {
                    Request::Rendered { vision: h, .. }
                    | Request::Open { camera: h, .. }
                    | Request::Capture { camera: h }
                    | Request::Detect { camera: h, .. }
                    | Request::Close { handle: h } => *h,
                };
                let queue = &queues[(handle % queues.len() as u64) as usize];
                if queue.send((id, request)).is_err() {
                    break 2;
                }
            }
            Ok((id, Err(e))) => {
                let reply =
                    Reply::Failed(DriverError::Protocol { device: DEVICE.to_string(), message: format!("a request it cannot read: {e}") });
                if wire::write_frame(&mut *lock(&output), &Envelope { id, body: reply }, &[]).is_err() {
                    break 0;
                }
            }
            Err(e) => {
                let _ = writeln!(std::io::stderr(), "labflow-vision: {e}");
                break 2;
            }
        }
    };
    drop(queues);
    for join in joins {
        let _ = join.join();
    }
    code
}

/// One request's reply, and the reply's binary part.
fn answer(handles: &Handles, request: Request) -> (Reply, Vec<u8>) {
    match request {
        Request::Rendered { vision, model, options, scene, detect } => {
            let handle = match handle(handles, vision, || Handle::Rendered(rendered(model))) {
                Ok(h) => h,
                Err(reply) => return (reply, Vec::new()),
            };
            let guard = lock(&handle);
            let Handle::Rendered(state) = &*guard else { return (not_this(vision, "a rendered vision"), Vec::new()) };
            let (renderer, pipeline) = match state {
                Ok(state) => state,
                Err(e) => {
                    return (Reply::Failed(DriverError::Unreachable { device: "vision".to_string(), reason: e.to_string() }), Vec::new())
                }
            };
            let frame = match renderer.render(&scene, &options) {
                Ok(frame) => frame,
                Err(e) => return (Reply::Failed(e.into()), Vec::new()),
            };
            let reply = match detect {
                Detect::Markers { dictionary, size_mm } => match pipeline.markers(&frame, &dictionary, size_mm) {
                    Ok(found) => Reply::Markers(found),
                    Err(e) => Reply::Failed(e.into()),
                },
                Detect::Qr => match pipeline.qr(&frame) {
                    Ok(found) => Reply::Qr(found),
                    Err(e) => Reply::Failed(e),
                },
            };
            (reply, Vec::new())
        }
        Request::Open { camera, source, model } => {
            if lock(handles).contains_key(&camera) {
                return (Reply::NotOpened(format!("the vision worker already has a handle {camera}")), Vec::new());
            }
            match futures::executor::block_on(open(&source, model)) {
                Ok((state, opened)) => match handle(handles, camera, || opened) {
                    Ok(_) => (Reply::Opened { state }, Vec::new()),
                    Err(reply) => (reply, Vec::new()),
                },
                Err(why) => (Reply::NotOpened(why), Vec::new()),
            }
        }
        Request::Capture { camera } => {
            let Some(handle) = lock(handles).get(&camera).cloned() else { return (not_this(camera, "a camera"), Vec::new()) };
            let guard = lock(&handle);
            let Handle::Camera { camera: frames, .. } = &*guard else { return (not_this(camera, "a camera"), Vec::new()) };
            match futures::executor::block_on(frames.capture()) {
                Ok(image) => (Reply::Image { width: image.width, height: image.height, channels: image.channels }, image.data),
                Err(e) => (Reply::Failed(e), Vec::new()),
            }
        }
        Request::Detect { camera, detect } => {
            let Some(handle) = lock(handles).get(&camera).cloned() else { return (not_this(camera, "a camera"), Vec::new()) };
            let guard = lock(&handle);
            let Handle::Camera { vision, .. } = &*guard else { return (not_this(camera, "a camera"), Vec::new()) };
            let reply = match detect {
                Detect::Markers { dictionary, size_mm } => {
                    match futures::executor::block_on(vision.detect_markers(&dictionary, Millimetres::new(size_mm))) {
                        Ok(found) => Reply::Markers(found),
                        Err(e) => Reply::Failed(e),
                    }
                }
                Detect::Qr => match futures::executor::block_on(vision.detect_qr()) {
                    Ok(found) => Reply::Qr(found),
                    Err(e) => Reply::Failed(e),
                },
            };
            (reply, Vec::new())
        }
        Request::Close { handle } => {
            lock(handles).remove(&handle);
            (Reply::Closed, Vec::new())
        }
    }
}

fn not_this(handle: u64, what: &str) -> Reply {
    Reply::Failed(DriverError::Protocol { device: DEVICE.to_string(), message: format!("handle {handle} is not {what} it has open") })
}

/// The handle `id`, made by `make` when the worker has none of that number.
fn handle(handles: &Handles, id: u64, make: impl FnOnce() -> Handle) -> Result<Arc<Mutex<Handle>>, Reply> {
    if let Some(h) = lock(handles).get(&id) {
        return Ok(h.clone());
    }
    if lock(handles).len() >= MAX_HANDLES {
        return Err(Reply::Failed(DriverError::Unreachable {
            device: DEVICE.to_string(),
            reason: format!("it already keeps {MAX_HANDLES} cameras and rendered visions"),
        }));
    }
    // Made outside the lock: a pipeline takes a moment to build.
    let made = Arc::new(Mutex::new(make()));
    Ok(lock(handles).entry(id).or_insert(made).clone())
}

/// A rendered vision's renderer and detectors.
fn rendered(model: CameraModel) -> Result<(Renderer, VisionPipeline), VisionError> {
    Ok((Renderer::new(&model)?, VisionPipeline::new(model, crate::qr::QrOptions::default())?))
}

/// A real camera, opened at the size of its calibration, with the pipeline over it.
async fn open(source: &CameraSource, model: CameraModel) -> Result<(String, Handle), String> {
    let (w, h) = (model.width, model.height);
    let at_end = |repeat: bool| if repeat { AtEnd::Loop } else { AtEnd::Stop };
    let (frames, state): (Arc<dyn Camera>, String) = match source {
        CameraSource::Usb { device } => {
            let usb = UsbCamera::open(UsbCameraOptions::new(device.clone(), w, h)).await.map_err(|e| e.to_string())?;
            (Arc::new(usb), format!("delivers {w} × {h} frames"))
        }
        CameraSource::Folder { path, repeat } => {
            let folder = FolderCamera::open(path, w, h, at_end(*repeat)).map_err(|e| e.to_string())?;
            let state = format!("{} stored images of {w} × {h}{}", folder.files().len(), if *repeat { ", looped" } else { "" });
            (Arc::new(folder), state)
        }
        CameraSource::Video { path, repeat } => {
            let video = VideoCamera::open(path, w, h, at_end(*repeat)).map_err(|e| e.to_string())?;
            let state = format!("a video of {w} × {h}{}", if *repeat { ", looped" } else { "" });
            (Arc::new(video), state)
        }
    };
    let vision = OpenCvVision::new(frames.clone(), model).map_err(|e| e.to_string())?;
    Ok((state, Handle::Camera { camera: frames, vision }))
}
