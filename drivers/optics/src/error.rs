//! What can go wrong in the vision pipeline, and how it reaches the driver layer.

use labflow_drivers::DriverError;
use std::path::{Path, PathBuf};

/// A failure of a vision computation. Every variant carries enough context to tell the operator
/// what to fix without reading the code.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum VisionError {
    /// OpenCV itself reported an error; the message is OpenCV's (`labflow-vision` makes these).
    #[error("OpenCV failed while {context}: {message}")]
    OpenCv { context: &'static str, message: String },
    /// A file could not be read or written.
    #[error("{}: {message}", path.display())]
    Io { path: PathBuf, message: String },
    /// A file or text had the wrong syntax or content (TOML, CSV).
    #[error("{what}: {message}")]
    Parse { what: String, message: String },
    /// A camera model whose numbers cannot describe a real camera.
    #[error("invalid camera model: {0}")]
    InvalidCamera(String),
    /// A marker dictionary name that is not one OpenCV ships.
    #[error("unknown marker dictionary `{0}` (known: {known})", known = labflow_drivers::traits::MARKER_DICTIONARIES.join(", "))]
    UnknownDictionary(String),
    /// A marker id that the dictionary does not contain.
    #[error("marker id {id} is not in dictionary `{dictionary}`, which has ids 0 to {}", count.saturating_sub(1))]
    MarkerIdOutOfRange { dictionary: String, id: u32, count: u32 },
    /// An image with no pixels.
    #[error("the image is empty")]
    EmptyImage,
    /// An image of a type or shape the pipeline cannot use.
    #[error("unusable image: {0}")]
    BadImage(String),
    /// A number that had to be finite was NaN or infinite.
    #[error("not a finite number: {0}")]
    NotFinite(String),
    /// An argument outside its valid range (a negative size, a zero grid cell).
    #[error("invalid argument: {0}")]
    InvalidArgument(String),
    /// Point pairs or poses that do not determine the result (collinear points, no rotation).
    #[error("degenerate input: {0}")]
    Degenerate(String),
    /// Fewer point pairs than the computation needs.
    #[error("{got} point pairs given, at least {needed} are needed")]
    TooFewPoints { needed: usize, got: usize },
    /// Fewer hand-eye samples (robot pose and marker observation) than the computation needs.
    #[error("{got} samples (tool pose and marker observation) given, at least {needed} are needed")]
    TooFewSamples { needed: usize, got: usize },
    /// Fewer calibration views showed the board than the calibration needs.
    #[error("the chessboard was found in {found} of {total} images, at least {needed} are needed")]
    TooFewViews { needed: usize, found: usize, total: usize },
    /// A point that cannot be projected or undistorted (behind the camera, outside the lens model).
    #[error("cannot project: {0}")]
    Projection(String),
    /// A scene that cannot be rendered.
    #[error("cannot render the scene: {0}")]
    Render(String),
    /// The camera the vision pipeline reads from failed.
    #[error("the camera failed: {0}")]
    Camera(DriverError),
}

impl VisionError {
    pub fn io(path: &Path) -> impl FnOnce(std::io::Error) -> VisionError + '_ {
        move |e| VisionError::Io { path: path.to_path_buf(), message: e.to_string() }
    }
}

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
pub fn ensure_finite(what: &str, values: &[f64]) -> Result<(), VisionError> {
    if values.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(VisionError::NotFinite(what.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_say_what_to_fix() {
        let e = VisionError::MarkerIdOutOfRange { dictionary: "4x4_50".to_string(), id: 50, count: 50 };
        assert_eq!(e.to_string(), "marker id 50 is not in dictionary `4x4_50`, which has ids 0 to 49");
        let e = VisionError::Io { path: PathBuf::from("/cell/eye.toml"), message: "not found".to_string() };
        assert_eq!(e.to_string(), "/cell/eye.toml: not found");
        let e = VisionError::UnknownDictionary("5x5_9".to_string());
        assert!(e.to_string().starts_with("unknown marker dictionary `5x5_9` (known: 4x4_50, 4x4_100,"), "{e}");
        assert_eq!(VisionError::TooFewPoints { needed: 4, got: 3 }.to_string(), "3 point pairs given, at least 4 are needed");
    }

    #[test]
    fn the_driver_layer_sees_a_configuration_problem_or_a_lost_device() {
        let unknown = DriverError::from(VisionError::UnknownDictionary("5x5_9".to_string()));
        assert!(matches!(unknown, DriverError::Unsupported { ref device, .. } if device == "vision"), "{unknown:?}");
        let lost = DriverError::from(VisionError::EmptyImage);
        assert!(matches!(lost, DriverError::Unreachable { ref reason, .. } if reason == "the image is empty"), "{lost:?}");
        let camera = DriverError::QrUnreadable;
        assert_eq!(DriverError::from(VisionError::Camera(camera.clone())), camera);
    }
}
