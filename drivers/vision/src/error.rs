//! What can go wrong in the vision pipeline, and how it reaches the driver layer.

use labflow_drivers::DriverError;
use std::fmt;
use std::path::{Path, PathBuf};

/// A failure of a vision computation. Every variant carries enough context to tell the operator
/// what to fix without reading the code.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub enum VisionError {
    /// OpenCV itself reported an error; the message is OpenCV's.
    OpenCv { context: &'static str, message: String },
    /// A file could not be read or written.
    Io { path: PathBuf, message: String },
    /// A file or text had the wrong syntax or content (TOML, CSV).
    Parse { what: String, message: String },
    /// A camera model whose numbers cannot describe a real camera.
    InvalidCamera(String),
    /// A marker dictionary name that is not one OpenCV ships.
    UnknownDictionary(String),
    /// A marker id that the dictionary does not contain.
    MarkerIdOutOfRange { dictionary: String, id: u32, count: u32 },
    /// An image with no pixels.
    EmptyImage,
    /// An image of a type or shape the pipeline cannot use.
    BadImage(String),
    /// A number that had to be finite was NaN or infinite.
    NotFinite(String),
    /// An argument outside its valid range (a negative size, a zero grid cell).
    InvalidArgument(String),
    /// Point pairs or poses that do not determine the result (collinear points, no rotation).
    Degenerate(String),
    /// Fewer point pairs than the computation needs.
    TooFewPoints { needed: usize, got: usize },
    /// Fewer hand-eye samples (robot pose and marker observation) than the computation needs.
    TooFewSamples { needed: usize, got: usize },
    /// Fewer calibration views showed the board than the calibration needs.
    TooFewViews { needed: usize, found: usize, total: usize },
    /// A point that cannot be projected or undistorted (behind the camera, outside the lens model).
    Projection(String),
    /// A scene that cannot be rendered.
    Render(String),
    /// The camera the vision pipeline reads from failed.
    Camera(DriverError),
}

impl VisionError {
    /// Wraps an OpenCV error with what was being done when it happened.
    pub(crate) fn cv(context: &'static str) -> impl FnOnce(opencv::Error) -> VisionError {
        move |e| VisionError::OpenCv { context, message: e.message }
    }

    pub(crate) fn io(path: &Path) -> impl FnOnce(std::io::Error) -> VisionError + '_ {
        move |e| VisionError::Io { path: path.to_path_buf(), message: e.to_string() }
    }
}

impl fmt::Display for VisionError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            VisionError::OpenCv { context, message } => write!(f, "OpenCV failed while {context}: {message}"),
            VisionError::Io { path, message } => write!(f, "{}: {message}", path.display()),
            VisionError::Parse { what, message } => write!(f, "{what}: {message}"),
            VisionError::InvalidCamera(m) => write!(f, "invalid camera model: {m}"),
            VisionError::UnknownDictionary(name) => {
                write!(f, "unknown marker dictionary `{name}` (known: {})", crate::markers::DICTIONARY_NAMES.join(", "))
            }
            VisionError::MarkerIdOutOfRange { dictionary, id, count } => {
                write!(f, "marker id {id} is not in dictionary `{dictionary}`, which has ids 0 to {}", count.saturating_sub(1))
            }
            VisionError::EmptyImage => write!(f, "the image is empty"),
            VisionError::BadImage(m) => write!(f, "unusable image: {m}"),
            VisionError::NotFinite(m) => write!(f, "not a finite number: {m}"),
            VisionError::InvalidArgument(m) => write!(f, "invalid argument: {m}"),
            VisionError::Degenerate(m) => write!(f, "degenerate input: {m}"),
            VisionError::TooFewPoints { needed, got } => write!(f, "{got} point pairs given, at least {needed} are needed"),
            VisionError::TooFewSamples { needed, got } => {
                write!(f, "{got} samples (tool pose and marker observation) given, at least {needed} are needed")
            }
            VisionError::TooFewViews { needed, found, total } => {
                write!(f, "the chessboard was found in {found} of {total} images, at least {needed} are needed")
            }
            VisionError::Projection(m) => write!(f, "cannot project: {m}"),
            VisionError::Render(m) => write!(f, "cannot render the scene: {m}"),
            VisionError::Camera(e) => write!(f, "the camera failed: {e}"),
        }
    }
}

impl std::error::Error for VisionError {}

/// The name the driver layer reports vision failures under.
const DEVICE: &str = "vision";

impl From<VisionError> for DriverError {
    /// The driver layer has no general "vision failed" kind, so a dictionary the pipeline does not
    /// know becomes `Unsupported` (a configuration problem), a camera failure passes through
    /// unchanged, and anything else becomes `Unreachable` for the vision device with the full
    /// message, which the executor treats as a lost device and stops safely.
    fn from(e: VisionError) -> Self {
        match e {
            VisionError::Camera(inner) => inner,
            VisionError::UnknownDictionary(name) => {
                DriverError::Unsupported { device: DEVICE.to_string(), what: format!("marker dictionary `{name}`") }
            }
            other => DriverError::Unreachable { device: DEVICE.to_string(), reason: other.to_string() },
        }
    }
}

/// Checks that every number is finite, naming the first that is not.
pub(crate) fn ensure_finite(what: &str, values: &[f64]) -> Result<(), VisionError> {
    if values.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(VisionError::NotFinite(what.to_string()))
    }
}
