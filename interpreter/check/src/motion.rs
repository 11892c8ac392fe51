//! How the executor moves for a statement, where the checker must know it too: the approach
//! above a pick or place, how a camera looks at a marker, where a probe starts a touch. The
//! checker proves these targets in reach and level before the run; the runtime's
//! `ExecOptions::default()` takes its figures from here, so the two cannot drift apart.

use crate::model::Station;
use labflow_cell::geometry::TouchLayout;
use labflow_cell::units::{Millimetres, MillimetresPerSecond, Newtons};

/// How far above a pick or place the arm approaches from.
pub const APPROACH: Millimetres = Millimetres::new(50.0);
/// How far before a face a touch starts (a touch may travel three times this).
pub const PROBE_APPROACH: Millimetres = Millimetres::new(10.0);
/// The speed of a guarded move.
pub const PROBE_SPEED: MillimetresPerSecond = MillimetresPerSecond::new(10.0);
/// The contact force at which a guarded move stops.
pub const PROBE_FORCE: Newtons = Newtons::new(5.0);
/// The camera's distance above a marker it localizes, looking straight down.
pub const VIEW_DISTANCE: Millimetres = Millimetres::new(300.0);
/// Frames per second of a `measure`.
pub const FRAME_RATE: f64 = 30.0;

/// Where the camera is when it looks at a marker at `marker` (a point in the world): straight
/// down from `distance` above it ([`VIEW_DISTANCE`] unless the run says otherwise), its optical
/// axis along the world's −z (roll 180°). The checker and the executor both place it here.
pub fn camera_view(marker: nalgebra::Point3<f64>, distance: Millimetres) -> labflow_cell::Pose {
    use labflow_cell::units::Degrees;
    let above = marker + nalgebra::Vector3::new(0.0, 0.0, distance.get());
    labflow_cell::Pose::from_parts(
        nalgebra::Translation3::from(above.coords),
        labflow_cell::pose::rotation_from_rpy(Degrees::new(180.0), Degrees::new(0.0), Degrees::new(0.0)),
    )
}

/// The touch layout of a station, if it declares touch points.
pub fn touch_layout(station: &Station) -> Option<TouchLayout> {
    TouchLayout::of_station(station)
}
