//! The cell every part of labflow agrees on, with nothing that runs: the unit types every number
//! that changes hands carries ([`units`]), the resolved cell ([`model`]), the one Euler convention
//! and pose arithmetic ([`pose`]), the localization math ([`geometry`]), the joints of the arms
//! labflow models ([`kinematics`]), an arm's limits ([`limits`]) and the error model of the
//! cell's digital twin ([`twin`]). The checker builds on this crate alone; the drivers, the
//! simulator and the executor build on it too. No async, no threads, no clock, no I/O.

pub mod geometry;
pub mod kinematics;
pub mod limits;
pub mod model;
pub mod pose;
pub mod twin;
pub mod units;

/// A pose: the tool flange (or any frame) in a parent frame, millimetres. This is the pose every
/// computation uses; [`model::Pose`] is the same pose as the language writes it (roll, pitch, yaw
/// in degrees, and its frame), converted by [`pose`].
pub type Pose = nalgebra::Isometry3<f64>;

/// The fiducial dictionaries a [`Vision`] may be asked for, by name: ArUco's and the AprilTag
/// families OpenCV has, in OpenCV's order. The checker accepts these names and the vision driver
/// maps them to OpenCV's dictionaries.
pub const MARKER_DICTIONARIES: &[&str] = &[
    "4x4_50",
    "4x4_100",
    "4x4_250",
    "4x4_1000",
    "5x5_50",
    "5x5_100",
    "5x5_250",
    "5x5_1000",
    "6x6_50",
    "6x6_100",
    "6x6_250",
    "6x6_1000",
    "7x7_50",
    "7x7_100",
    "7x7_250",
    "7x7_1000",
    "original",
    "apriltag_16h5",
    "apriltag_25h9",
    "apriltag_36h10",
    "apriltag_36h11",
];
