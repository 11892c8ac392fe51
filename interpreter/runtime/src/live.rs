//! A run served live to Foxglove (`--live`): a WebSocket server of Foxglove's protocol (the
//! `foxglove` crate's, subprotocol `foxglove.sdk.v1`) on 127.0.0.1, on the same context the
//! [`Recorder`] logs to, so a viewer gets every message the recording gets as it is logged; and
//! [`Paced`], which holds a dry-run's virtual clock to the wall clock so a person can watch it.
//!
//! The server runs on a runtime of its own (one worker thread), never on the run's: a dry-run's
//! runtime is a paused current-thread one, and a real run's must not wait on a viewer. A viewer
//! that joins late still sees the cell: the recorder sends the scene and the fixed transforms
//! again at each step's end once it is live ([`Recorder::go_live`]).

use crate::exec::observe::{RunEvent, RunObserver};
use crate::record::Recorder;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The port `--live` serves on unless `--live-port` says another.
pub const DEFAULT_PORT: u16 = 8765;

/// A live server; dropping it (or [`LiveServer::stop`]) stops it.
pub struct LiveServer {
    handle: Option<foxglove::WebSocketServerHandle>,
    runtime: Option<tokio::runtime::Runtime>,
    port: u16,
}

#[derive(Debug, thiserror::Error)]
#[error("serving live on 127.0.0.1:{port}: {reason}")]
pub struct LiveError {
    pub port: u16,
    pub reason: String,
}

/// Serves the recorder's messages on 127.0.0.1:`port` (0 for any free port) and makes the
/// recorder live.
pub fn serve(recorder: &Recorder, port: u16) -> Result<LiveServer, LiveError> {
    let fail = |reason: String| LiveError { port, reason };
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .thread_name("labflow-live")
        .enable_all()
        .build()
        .map_err(|e| fail(e.to_string()))?;
    let server = foxglove::WebSocketServer::new()
        .name(format!("labflow {}", env!("CARGO_PKG_VERSION")))
        .bind("127.0.0.1", port)
        .context(recorder.context())
        .tokio_runtime(runtime.handle());
    // Started from a thread of its own: the caller may be on a runtime's thread, where a
    // `block_on` of another runtime is refused.
    let on = &runtime;
    let handle = std::thread::scope(|scope| scope.spawn(move || on.block_on(server.start())).join())
        .map_err(|_| fail("the server's start panicked".to_string()))?
        .map_err(|e| fail(e.to_string()))?;
    recorder.go_live();
    let port = handle.port();
    Ok(LiveServer { handle: Some(handle), runtime: Some(runtime), port })
}

impl LiveServer {
    /// The port it listens on.
    pub fn port(&self) -> u16 {
        self.port
    }

    /// The address a viewer opens (Foxglove's "open connection" with this WebSocket URL).
    pub fn url(&self) -> String {
        format!("ws://127.0.0.1:{}", self.port)
    }

    /// How many viewers are connected.
    pub fn viewers(&self) -> usize {
        self.handle.as_ref().map(|h| h.client_count()).unwrap_or(0)
    }

    /// Stops the server, closing every viewer's connection.
    pub fn stop(self) {
        drop(self);
    }
}

impl Drop for LiveServer {
    fn drop(&mut self) {
        if let Some(handle) = self.handle.take() {
            // Nothing waits on the shutdown: its runtime goes with it.
            drop(handle.stop());
        }
        if let Some(runtime) = self.runtime.take() {
            // The caller may be on another runtime's thread, where only this never blocks.
            runtime.shutdown_background();
        }
    }
}

/// An observer that paces a run to the wall clock: each event waits until `speed` times the
/// wall time since the first event has reached the event's run time, then goes to the inner
/// observer. For a dry-run served live (`--live`, `--speed`): its virtual clock does not move
/// while the executor waits here, so the run plays at `speed` times real time. This is the one
/// observer that does not return at once; it is only for a person watching.
pub struct Paced {
    inner: Arc<dyn RunObserver>,
    speed: f64,
    start: Mutex<Option<Instant>>,
}

impl Paced {
    /// `speed` is run seconds per wall second (1 real time, 10 ten times faster); a speed that
    /// is not a positive number paces nothing.
    pub fn new(inner: Arc<dyn RunObserver>, speed: f64) -> Paced {
        Paced { inner, speed, start: Mutex::new(None) }
    }
}

impl RunObserver for Paced {
    fn event(&self, event: &RunEvent) {
        if self.speed.is_finite() && self.speed > 0.0 {
            let start = match self.start.lock() {
                Ok(mut start) => *start.get_or_insert_with(Instant::now),
                Err(_) => Instant::now(),
            };
            let due = Duration::try_from_secs_f64(time_of(event).max(0.0) / self.speed).unwrap_or(Duration::ZERO);
            if let Some(wait) = due.checked_sub(start.elapsed()) {
                std::thread::sleep(wait);
            }
        }
        self.inner.event(event);
    }
}

fn time_of(event: &RunEvent) -> f64 {
    match event {
        RunEvent::StepStarted { time, .. }
        | RunEvent::StepEnded { time, .. }
        | RunEvent::Log { time, .. }
        | RunEvent::Localized { time, .. }
        | RunEvent::ToolMoved { time, .. }
        | RunEvent::RoughPose { time, .. }
        | RunEvent::Contact { time, .. }
        | RunEvent::FineFit { time, .. } => *time,
        RunEvent::Handled(handling) => handling.end,
        RunEvent::Reading(reading) => reading.time,
    }
}
