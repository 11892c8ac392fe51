//! Vision with OpenCV, behind the `Vision` and `Camera` traits of `labflow-drivers`, and the
//! vision worker that runs it for the `labflow` process (which links no OpenCV).
//!
//! - [`camera`], [`sorting`], [`error`]: `labflow-optics`' plain types, re-exported (the camera
//!   model; same-sticker identity and the pixel → table homography; `VisionError`).
//! - [`cv`]: what OpenCV adds to them.
//! - [`calibrate`]: intrinsic calibration from chessboard views.
//! - [`markers`]: ArUco and AprilTag detection and marker poses.
//! - [`qr`]: QR detection and decoding.
//! - [`handeye`]: the eye-in-hand camera → tool transform.
//! - [`render`](mod@render): synthetic images of markers, QR codes and chessboards through a real lens.
//! - [`vision`]: the `Vision` and `Camera` drivers over real and rendered frames.
//! - [`capture`]: `Camera` drivers for USB cameras, folders of images and video files.
//! - [`worker`]: the vision worker (`labflow-vision serve`), and `labflow calibrate` in it
//!   ([`command`]).
//!
//! Lengths are millimetres; poses are `Isometry3<f64>` in the camera's optical frame (z forward,
//! x right, y down) unless a name says otherwise (`base_from_tool`).

pub mod calibrate;
pub mod capture;
pub mod command;
pub mod cv;
pub mod handeye;
pub mod markers;
pub mod qr;
pub mod render;
pub mod vision;
pub mod worker;

pub use labflow_optics::{camera, error, sorting};

pub use camera::{CalibrationInfo, CameraModel};
pub use capture::{AtEnd, FolderCamera, UsbCamera, UsbCameraOptions, VideoCamera};
pub use cv::CvCamera;
pub use error::VisionError;
pub use render::{image_to_mat, mat_to_image, render, ItemKind, RenderOptions, Renderer, Scene, SceneItem};
pub use sorting::{Homography, PointPair, QueuedCells};
pub use vision::{OpenCvVision, RenderedCamera, RenderedVision, SceneSource, VisionPipeline};

/// The OpenCV bindings this crate is built against, for callers that handle `Mat`s.
pub use opencv;
