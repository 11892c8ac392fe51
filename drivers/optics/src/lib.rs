//! Vision's plain data and the math on it, without OpenCV: what the `labflow` process needs of
//! vision (it links no OpenCV; `labflow-vision` does, in the vision worker).
//!
//! - [`camera`]: the camera model, its calibration file, projection and undistortion of points.
//! - [`sorting`]: same-sticker identity by grid cell, the pixel → table homography, point pairs.
//! - [`scene`]: what a rendered camera sees, and how its image differs from a perfect one.
//! - [`error`]: `VisionError`, and how it reaches the driver layer.
//! - [`wire`]: the vision worker's protocol: framed requests and replies over a pipe.

pub mod camera;
pub mod error;
pub mod scene;
pub mod sorting;
pub mod wire;

pub use camera::{CalibrationInfo, CameraModel};
pub use error::VisionError;
pub use scene::{ItemKind, RenderOptions, Scene, SceneItem};
pub use sorting::{Homography, PointPair, QueuedCells};
