//! The vision worker's protocol. The `labflow` process links no OpenCV: it starts the worker
//! (`labflow-vision serve`) and talks to it over the worker's standard input and output.
//!
//! Every message is one frame: an 8-byte header (the JSON part's length and the binary part's
//! length, each a little-endian `u32`), the JSON text of an [`Envelope`], then the binary part
//! (a captured image's pixels; empty otherwise). Both lengths are bounded ([`MAX_JSON`],
//! [`MAX_BINARY`]) before anything is allocated, so a peer that writes garbage is found out at
//! once. Requests carry an id the parent chooses; each reply carries the id of its request, and
//! replies may come in any order (the worker answers requests on several threads).
//!
//! `labflow calibrate` runs in the worker too, as a command line of its own
//! ([`CalibrateCommand::to_args`]): its report goes straight to the terminal.

use crate::camera::CameraModel;
use crate::scene::{RenderOptions, Scene};
use labflow_drivers::cellfile::CameraSource;
use labflow_drivers::traits::{MarkerDetection, QrDetection};
use labflow_drivers::DriverError;
use serde::{Deserialize, Serialize};
use std::ffi::{OsStr, OsString};
use std::io::{self, Read, Write};
use std::path::PathBuf;

/// The most a frame's JSON part may hold: a scene of thousands of stickers is a few hundred
/// kilobytes.
pub const MAX_JSON: usize = 16 << 20;

/// The most a frame's binary part may hold: an 8K colour frame is 100 MB.
pub const MAX_BINARY: usize = 256 << 20;

/// The first argument of the worker that serves this protocol.
pub const SERVE: &str = "serve";

/// The first argument of the worker that runs a calibration.
pub const CALIBRATE: &str = "calibrate";

/// A message and the id of the request it is, or answers.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Envelope<T> {
    pub id: u64,
    pub body: T,
}

/// What the parent asks the worker. Handles (`vision`, `camera`) are the parent's numbers: a
/// rendered vision's detectors, or an opened camera, kept until [`Request::Close`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Request {
    /// Render `scene` through `model` (the frame's noise seeded by `options.seed`) and detect in
    /// the frame, with the detectors of the rendered vision `vision`.
    Rendered { vision: u64, model: CameraModel, options: RenderOptions, scene: Scene, detect: Detect },
    /// Open a real camera delivering frames of `model`'s size, read with `model`.
    Open { camera: u64, source: CameraSource, model: CameraModel },
    /// The next frame of an opened camera.
    Capture { camera: u64 },
    /// Detect in the next frame of an opened camera.
    Detect { camera: u64, detect: Detect },
    /// Forget a rendered vision or close a camera.
    Close { handle: u64 },
}

/// What to detect in a frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Detect {
    /// Markers of an OpenCV dictionary (`4x4_50`, `apriltag_36h11`) with side `size_mm`.
    Markers {
        dictionary: String,
        size_mm: f64,
    },
    Qr,
}

/// The worker's answer to one request.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Reply {
    Markers(Vec<MarkerDetection>),
    Qr(Vec<QrDetection>),
    /// A camera opened; what it delivers, in words.
    Opened {
        state: String,
    },
    /// A frame; its pixels are the frame's binary part (row-major, `channels` interleaved).
    Image {
        width: u32,
        height: u32,
        channels: u8,
    },
    Closed,
    /// The request failed as a driver fails.
    Failed(DriverError),
    /// A camera could not be opened: why, in words.
    NotOpened(String),
}

/// Why a frame could not be read.
#[derive(Debug, thiserror::Error)]
pub enum FrameError {
    #[error("{0}")]
    Io(#[from] io::Error),
    #[error("the stream ended in the middle of a message")]
    Truncated,
    #[error("a message of {len} bytes of {part}, more than the {max} allowed")]
    TooLarge { part: &'static str, len: usize, max: usize },
    #[error("a message that is not JSON of the protocol: {0}")]
    Json(#[from] serde_json::Error),
}

/// One frame read off the stream.
#[derive(Debug)]
pub struct Frame {
    pub json: Vec<u8>,
    pub binary: Vec<u8>,
}

/// Writes one frame and flushes it.
pub fn write_frame<T: Serialize>(out: &mut impl Write, message: &Envelope<T>, binary: &[u8]) -> Result<(), FrameError> {
    let json = serde_json::to_vec(message)?;
    if json.len() > MAX_JSON {
        return Err(FrameError::TooLarge { part: "JSON", len: json.len(), max: MAX_JSON });
    }
    if binary.len() > MAX_BINARY {
        return Err(FrameError::TooLarge { part: "binary data", len: binary.len(), max: MAX_BINARY });
    }
    let mut header = [0u8; 8];
    // Both lengths are bounded above by far less than u32::MAX.
    header[..4].copy_from_slice(&(json.len() as u32).to_le_bytes());
    header[4..].copy_from_slice(&(binary.len() as u32).to_le_bytes());
    out.write_all(&header)?;
    out.write_all(&json)?;
    out.write_all(binary)?;
    out.flush()?;
    Ok(())
}

/// Reads one frame; `None` when the stream ends between frames.
pub fn read_frame(input: &mut impl Read) -> Result<Option<Frame>, FrameError> {
    let mut header = [0u8; 8];
    let mut got = 0;
    while got < header.len() {
        match input.read(&mut header[got..]) {
            Ok(0) if got == 0 => return Ok(None),
            Ok(0) => return Err(FrameError::Truncated),
            Ok(n) => got += n,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e.into()),
        }
    }
    let [a, b, c, d, e, f, g, h] = header;
    let json_len = u32::from_le_bytes([a, b, c, d]) as usize;
    let binary_len = u32::from_le_bytes([e, f, g, h]) as usize;
    if json_len > MAX_JSON {
        return Err(FrameError::TooLarge { part: "JSON", len: json_len, max: MAX_JSON });
    }
    if binary_len > MAX_BINARY {
        return Err(FrameError::TooLarge { part: "binary data", len: binary_len, max: MAX_BINARY });
    }
    let mut json = vec![0u8; json_len];
    read_all(input, &mut json)?;
    let mut binary = vec![0u8; binary_len];
    read_all(input, &mut binary)?;
    Ok(Some(Frame { json, binary }))
}

fn read_all(input: &mut impl Read, buffer: &mut [u8]) -> Result<(), FrameError> {
    input.read_exact(buffer).map_err(|e| if e.kind() == io::ErrorKind::UnexpectedEof { FrameError::Truncated } else { e.into() })
}

impl Frame {
    /// The frame's message: its id, and its body or why the body is not one.
    pub fn decode<T: for<'de> Deserialize<'de>>(&self) -> Result<(u64, Result<T, serde_json::Error>), FrameError> {
        // The id first, so that a body the reader cannot take still gets its answer.
        let value: serde_json::Value = serde_json::from_slice(&self.json)?;
        let id = value
            .get("id")
            .and_then(serde_json::Value::as_u64)
            .ok_or_else(|| FrameError::Json(<serde_json::Error as serde::de::Error>::custom("a message without a numeric `id`")))?;
        let body = value.get("body").cloned().unwrap_or(serde_json::Value::Null);
        Ok((id, serde_json::from_value(body)))
    }
}

/// A `labflow calibrate` command line, as the worker takes it after [`CALIBRATE`]: plain
/// arguments, so that any path passes unchanged.
#[derive(Clone, Debug, PartialEq)]
pub enum CalibrateCommand {
    Camera { images: Vec<PathBuf>, board: String, square: f64, free_k3: bool, output: PathBuf },
    Homography { pairs: PathBuf, output: PathBuf },
    HandEye { samples: PathBuf, method: String, arm: String, output: Option<PathBuf> },
}

impl CalibrateCommand {
    /// The worker's arguments after [`CALIBRATE`].
    pub fn to_args(&self) -> Vec<OsString> {
        let mut args: Vec<OsString> = Vec::new();
        match self {
            CalibrateCommand::Camera { images, board, square, free_k3, output } => {
                args.extend(["camera".into(), board.into(), format!("{square:?}").into(), (if *free_k3 { "1" } else { "0" }).into()]);
                args.push(output.into());
                args.extend(images.iter().map(OsString::from));
            }
            CalibrateCommand::Homography { pairs, output } => {
                args.extend(["homography".into(), pairs.into(), output.into()]);
            }
            CalibrateCommand::HandEye { samples, method, arm, output } => {
                args.extend(["hand-eye".into(), samples.into(), method.into(), arm.into()]);
                args.extend(output.iter().map(OsString::from));
            }
        }
        args
    }

    /// Reads what [`CalibrateCommand::to_args`] wrote.
    pub fn from_args(args: &[OsString]) -> Result<CalibrateCommand, String> {
        let text = |a: &OsStr| a.to_str().map(str::to_string).ok_or_else(|| format!("{} is not UTF-8", a.to_string_lossy()));
        let wrong = || "the calibrate arguments are not those labflow gives".to_string();
        match args {
            [kind, board, square, free_k3, output, images @ ..] if kind == "camera" => Ok(CalibrateCommand::Camera {
                images: images.iter().map(PathBuf::from).collect(),
                board: text(board)?,
                square: text(square)?.parse().map_err(|_| wrong())?,
                free_k3: free_k3 == "1",
                output: PathBuf::from(output),
            }),
            [kind, pairs, output] if kind == "homography" => {
                Ok(CalibrateCommand::Homography { pairs: PathBuf::from(pairs), output: PathBuf::from(output) })
            }
            [kind, samples, method, arm, output @ ..] if kind == "hand-eye" && output.len() <= 1 => Ok(CalibrateCommand::HandEye {
                samples: PathBuf::from(samples),
                method: text(method)?,
                arm: text(arm)?,
                output: output.first().map(PathBuf::from),
            }),
            _ => Err(wrong()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_frame_reads_back_and_garbage_is_refused() {
        let mut buffer = Vec::new();
        let message = Envelope { id: 7, body: Request::Close { handle: 3 } };
        write_frame(&mut buffer, &message, b"abc").unwrap_or_else(|e| panic!("{e}"));
        let frame = read_frame(&mut buffer.as_slice()).unwrap_or_else(|e| panic!("{e}")).unwrap_or_else(|| panic!("a frame"));
        assert_eq!(frame.binary, b"abc");
        let (id, body) = frame.decode::<Request>().unwrap_or_else(|e| panic!("{e}"));
        assert_eq!((id, body.ok()), (7, Some(Request::Close { handle: 3 })));
        // The end of the stream between frames, in the middle of one, and a length too large.
        assert!(matches!(read_frame(&mut [].as_slice()), Ok(None)));
        assert!(matches!(read_frame(&mut &buffer[..10]), Err(FrameError::Truncated)));
        assert!(matches!(read_frame(&mut [255u8; 8].as_slice()), Err(FrameError::TooLarge { .. })));
        // A body of another kind still gives its id.
        let mut other = Vec::new();
        write_frame(&mut other, &Envelope { id: 9, body: "what" }, b"").unwrap_or_else(|e| panic!("{e}"));
        let frame = read_frame(&mut other.as_slice()).ok().flatten().unwrap_or_else(|| panic!("a frame"));
        assert!(matches!(frame.decode::<Request>(), Ok((9, Err(_)))));
    }

    #[test]
    fn a_calibrate_command_line_reads_back() {
        let commands = [
            CalibrateCommand::Camera {
                images: vec!["a b.png".into(), "c.png".into()],
                board: "9x6".to_string(),
                square: 0.1 + 0.2,
                free_k3: true,
                output: "out.toml".into(),
            },
            CalibrateCommand::Homography { pairs: "p.csv".into(), output: "h.toml".into() },
            CalibrateCommand::HandEye { samples: "s.json".into(), method: "park".to_string(), arm: "arm".to_string(), output: None },
        ];
        for command in commands {
            assert_eq!(CalibrateCommand::from_args(&command.to_args()), Ok(command));
        }
        assert!(CalibrateCommand::from_args(&["camera".into()]).is_err());
    }
}
