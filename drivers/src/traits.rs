//! The driver traits: one per kind of device, object-safe, `Send + Sync`, async.
//!
//! Every pose an arm takes or reports is its tool flange in the arm's own base frame, in
//! millimetres; every other number carries its unit in its type ([`crate::units`]). The executor
//! converts between frames; drivers never see `world`.

use crate::error::DriverError;
use crate::units::{Degrees, Millimetres, MillimetresPerSecond, Newtons, Pixels};
use async_trait::async_trait;
use nalgebra::{Point2, Point3, Unit, Vector3};

pub use labflow_cell::Pose;

/// A robot arm.
#[async_trait]
pub trait Arm: Send + Sync {
    /// Moves the tool flange to `target` (in the arm's base frame) at `speed`, returning when the
    /// motion is done.
    async fn move_to(&self, target: &Pose, speed: MillimetresPerSecond) -> Result<(), DriverError>;
    /// Moves to joint positions (radians) at a fraction (0, 1] of the joints' top speed.
    async fn move_joints(&self, joints: &[f64], speed_fraction: f64) -> Result<(), DriverError>;
    /// Where the tool flange is now, in the arm's base frame.
    async fn current_pose(&self) -> Result<Pose, DriverError>;
    async fn set_digital_output(&self, index: u32, on: bool) -> Result<(), DriverError>;
    /// Stops any motion now. Must succeed whenever the arm is reachable at all.
    async fn stop(&self) -> Result<(), DriverError>;
}

/// A parallel gripper or a vacuum cup.
#[async_trait]
pub trait Gripper: Send + Sync {
    /// Closes (or switches the vacuum on) and confirms the grasp.
    async fn grip(&self) -> Result<(), DriverError>;
    async fn release(&self) -> Result<(), DriverError>;
    /// Whether something is held right now.
    async fn holding(&self) -> Result<bool, DriverError>;
}

/// An image: 8-bit, row-major, `channels` interleaved.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub channels: u8,
    pub data: Vec<u8>,
}

#[async_trait]
pub trait Camera: Send + Sync {
    async fn capture(&self) -> Result<Image, DriverError>;
}

/// A fiducial marker seen by a camera.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MarkerDetection {
    pub id: u32,
    /// The marker's pose in the camera's optical frame (z forward), mm.
    pub camera_from_marker: Pose,
    /// RMS reprojection error of the marker's corners.
    pub reprojection_error: Pixels,
}

/// A decoded QR code.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct QrDetection {
    pub text: String,
    /// Corners in undistorted pixel coordinates.
    pub corners: [Point2<f64>; 4],
    /// The centroid of the corners: where to pick.
    pub centroid: Point2<f64>,
}

pub use labflow_cell::MARKER_DICTIONARIES;

/// What one camera sees: detections in its current image.
#[async_trait]
pub trait Vision: Send + Sync {
    /// Fiducial markers of a dictionary (`4x4_50`) with side `size`.
    async fn detect_markers(&self, dictionary: &str, size: Millimetres) -> Result<Vec<MarkerDetection>, DriverError>;
    /// Every QR code in view, decoded. A code seen but not decodable is `QrUnreadable`.
    async fn detect_qr(&self) -> Result<Vec<QrDetection>, DriverError>;
}

/// A touch probe on an arm: guarded moves that stop at contact.
#[async_trait]
pub trait TouchProbe: Send + Sync {
    /// Moves the probe's tip centre from `start` along `direction` (both in the arm's base frame,
    /// millimetres) by at most `travel` at `speed` until the contact force reaches `force`, and
    /// returns the tip centre at contact (where the probe's velocity reached zero).
    async fn guarded_move(
        &self,
        start: &Point3<f64>,
        direction: &Unit<Vector3<f64>>,
        travel: Millimetres,
        speed: MillimetresPerSecond,
        force: Newtons,
    ) -> Result<Point3<f64>, DriverError>;
}

/// Where a mobile base is in its map: a pose in the plane, which is all a base's navigation
/// knows (as a [`Pose`], it is `labflow_cell::pose::isometry_from_xyz_rpy(x, y, 0, 0, 0, heading)`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BasePose {
    pub x: Millimetres,
    pub y: Millimetres,
    /// Anticlockwise from the map's x axis: the yaw of the convention of `labflow_cell::pose`.
    pub heading: Degrees,
}

/// A mobile base.
#[async_trait]
pub trait MobileBase: Send + Sync {
    /// Drives to a named waypoint (SLAM navigation).
    async fn navigate(&self, waypoint: &str) -> Result<(), DriverError>;
    /// Docks on the VL marker with this number, from near it.
    async fn dock(&self, marker: u32) -> Result<(), DriverError>;
    /// The base's pose in its map.
    async fn current_pose(&self) -> Result<BasePose, DriverError>;
    async fn stop(&self) -> Result<(), DriverError>;
}

/// An instrument with named actions (`receive`, `run`, `give`, ...).
#[async_trait]
pub trait Instrument: Send + Sync {
    /// Runs an action and returns when it is done.
    async fn action(&self, name: &str) -> Result<(), DriverError>;
    async fn stop(&self) -> Result<(), DriverError>;
}

/// Something to wait for: a button, a digital input.
#[async_trait]
pub trait Trigger: Send + Sync {
    /// Returns at the next press.
    async fn wait(&self) -> Result<(), DriverError>;
}

/// What the protocol says a step is about to do, in the protocol's own words: the item a gripper
/// is to take or let go (as the protocol names it), the station whose handover it is at, the
/// station about to be localized. A device cannot know these; a monitor compares them with what
/// happens.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Intent {
    /// The arm's gripper is about to close (a `pick` or a `grip`).
    Grip { arm: String, item: Option<String>, station: Option<String>, step: u32 },
    /// The arm's gripper is about to open (a `place` or a `release`).
    Release { arm: String, item: Option<String>, station: Option<String>, step: u32 },
    /// A station is about to be localized.
    Localize { station: String, step: u32 },
}

/// Lets a resumed run bring the simulated world back to where it was without sending anything
/// to a real device: while a device replays, its real driver answers every command at once,
/// having sent nothing, and the simulated world follows as if it had been done.
pub trait Replay: Send + Sync {
    /// Starts (`on`) or ends a replay of the real devices of `device` (an arm, with its gripper;
    /// a base; a station's instrument).
    fn replaying(&self, device: &str, on: bool);
}

/// An observer of a run's intents. It only records: it never changes what a device does or how
/// long it takes. A real cell has none; the simulated lab has one, which compares each intent
/// with its world and records every breach of what `labflow check` proves.
pub trait Monitor: Send + Sync {
    fn intend(&self, intent: Intent);
}
