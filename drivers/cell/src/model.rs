//! The cell as the checker resolved it: every device with its numbers in fixed units
//! (millimetres, degrees, seconds, newtons, kilograms), each carried in its unit's type
//! ([`crate::units`]). The interpreter builds it, the plan
//! carries it, and the simulated lab builds its world from it; it lives here, beside the drivers,
//! because it describes the hardware they act on.

use crate::units::{Degrees, DegreesPerSecond, Kilograms, Millimetres, MillimetresPerSecond, Newtons, Pixels, Seconds};
use serde::{Deserialize, Serialize};
use std::fmt;

/// A coordinate frame.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(tag = "kind", content = "of", rename_all = "snake_case")]
pub enum Frame {
    /// The cell's frame. On a mobile base, the base's own frame, shared by the arms it carries.
    World,
    /// An arm's base (`r1.base`).
    ArmBase(String),
    /// An arm's tool flange (`r1.tool`).
    ArmTool(String),
    /// A camera's optical frame (`wrist`).
    Camera(String),
    /// A station's instrument frame, known after `localize` (`sealer.inst`).
    Inst(String),
    /// A station's fiducial marker frame, known after `localize` (`sealer.marker`).
    Marker(String),
    /// One marker of a `markers` map (`ws.3`), at its declared pose.
    Landmark(String, u32),
}

impl fmt::Display for Frame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Frame::World => write!(f, "world"),
            Frame::ArmBase(arm) => write!(f, "{arm}.base"),
            Frame::ArmTool(arm) => write!(f, "{arm}.tool"),
            Frame::Camera(camera) => write!(f, "{camera}"),
            Frame::Inst(station) => write!(f, "{station}.inst"),
            Frame::Marker(station) => write!(f, "{station}.marker"),
            Frame::Landmark(set, id) => write!(f, "{set}.{id}"),
        }
    }
}

/// A pose as the language writes it: position in millimetres, orientation as roll, pitch, yaw in
/// degrees (R = Rz(yaw)·Ry(pitch)·Rx(roll), about the fixed x, y, z axes in that order: the
/// convention of [`crate::pose`]), and the frame it is in. Computations use its
/// [`isometry`](Pose::isometry), a [`crate::Pose`].
///
/// This is the one pose of every stage before the run: the cell model (`Pose`, in a known frame),
/// the checker's values and the plan's constants (`Pose<Option<Frame>>`, whose frame may still be
/// missing inside an expression such as `pose(x: 1 mm)`). At run time poses are isometries with
/// their frame (`labflow_check::value::FramedPose`). In JSON each field is a plain number in its
/// unit and `frame` is the frame (or null).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Pose<F = Frame> {
    pub x: Millimetres,
    pub y: Millimetres,
    pub z: Millimetres,
    pub roll: Degrees,
    pub pitch: Degrees,
    pub yaw: Degrees,
    pub frame: F,
}

impl<F> Pose<F> {
    /// The pose at the frame's origin, not turned.
    pub fn identity(frame: F) -> Pose<F> {
        let (mm, deg) = (Millimetres::new(0.0), Degrees::new(0.0));
        Pose { x: mm, y: mm, z: mm, roll: deg, pitch: deg, yaw: deg, frame }
    }

    /// The pose in its frame, by [`crate::pose::isometry_from_xyz_rpy`].
    pub fn isometry(&self) -> crate::Pose {
        crate::pose::isometry_from_xyz_rpy(self.x, self.y, self.z, self.roll, self.pitch, self.yaw)
    }

    /// The pose of an isometry in `frame`, its angles by [`crate::pose::rpy_of`] (yaw 0 at
    /// gimbal lock).
    pub fn from_isometry(iso: &crate::Pose, frame: F) -> Pose<F> {
        let (roll, pitch, yaw) = crate::pose::rpy_of(&iso.rotation);
        let t = iso.translation.vector;
        Pose { x: Millimetres::new(t.x), y: Millimetres::new(t.y), z: Millimetres::new(t.z), roll, pitch, yaw, frame }
    }

    /// The position, in millimetres.
    pub fn position(&self) -> nalgebra::Point3<f64> {
        nalgebra::Point3::new(self.x.get(), self.y.get(), self.z.get())
    }

    /// x, y, z in millimetres.
    pub fn xyz(&self) -> [f64; 3] {
        [self.x.get(), self.y.get(), self.z.get()]
    }

    /// Roll, pitch, yaw in degrees.
    pub fn rpy(&self) -> [f64; 3] {
        [self.roll.get(), self.pitch.get(), self.yaw.get()]
    }

    /// The same numbers in another frame (or with a frame that may be missing).
    pub fn with_frame<G>(&self, frame: G) -> Pose<G> {
        Pose { x: self.x, y: self.y, z: self.z, roll: self.roll, pitch: self.pitch, yaw: self.yaw, frame }
    }
}

impl Pose {
    /// This pose as a value whose frame may be missing (here it is not).
    pub fn loose(&self) -> Pose<Option<Frame>> {
        self.with_frame(Some(self.frame.clone()))
    }
}

impl Pose<Option<Frame>> {
    /// The pose in its frame, when it has one.
    pub fn framed(&self) -> Option<Pose> {
        Some(self.with_frame(self.frame.clone()?))
    }
}

/// Everything the lab block declares.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Lab {
    pub name: String,
    pub bases: Vec<Base>,
    pub arms: Vec<Arm>,
    pub cameras: Vec<Camera>,
    pub stations: Vec<Station>,
    pub storage: Vec<Storage>,
    pub zones: Vec<Zone>,
    pub bins: Vec<Bins>,
    pub markers: Vec<MarkerSet>,
    pub scanners: Vec<Scanner>,
    pub buttons: Vec<Button>,
    pub labware: Vec<Labware>,
    /// The sandbox of the protocol's script functions.
    #[serde(default)]
    pub script_limits: ScriptLimits,
}

/// What a script function may use before it is stopped (`scripts NAME { ... }` in the lab).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct ScriptLimits {
    /// Rhai operations per call.
    pub operations: u64,
    /// Nested function calls.
    pub call_depth: usize,
    /// Characters in one string.
    pub string_size: usize,
    /// Items in one array.
    pub array_size: usize,
    /// Entries in one map.
    pub map_size: usize,
    /// Wall time per call, ms.
    pub time_ms: u64,
    /// Memory one call may allocate, MiB (enforced where the counting allocator is installed).
    #[serde(default = "default_memory_mb")]
    pub memory_mb: u64,
}

fn default_memory_mb() -> u64 {
    64
}

impl Default for ScriptLimits {
    fn default() -> ScriptLimits {
        ScriptLimits {
            operations: 1_000_000,
            call_depth: 32,
            string_size: 65_536,
            array_size: 10_000,
            map_size: 10_000,
            time_ms: 1_000,
            memory_mb: default_memory_mb(),
        }
    }
}

impl Lab {
    pub fn arm(&self, name: &str) -> Option<&Arm> {
        self.arms.iter().find(|a| a.name == name)
    }
    pub fn station(&self, name: &str) -> Option<&Station> {
        self.stations.iter().find(|s| s.name == name)
    }
    pub fn camera(&self, name: &str) -> Option<&Camera> {
        self.cameras.iter().find(|c| c.name == name)
    }
    pub fn zone(&self, name: &str) -> Option<&Zone> {
        self.zones.iter().find(|z| z.name == name)
    }
    pub fn storage(&self, name: &str) -> Option<&Storage> {
        self.storage.iter().find(|s| s.name == name)
    }
    pub fn bins(&self, name: &str) -> Option<&Bins> {
        self.bins.iter().find(|b| b.name == name)
    }
    pub fn marker_set(&self, name: &str) -> Option<&MarkerSet> {
        self.markers.iter().find(|m| m.name == name)
    }
    pub fn scanner(&self, name: &str) -> Option<&Scanner> {
        self.scanners.iter().find(|s| s.name == name)
    }
    pub fn labware(&self, name: &str) -> Option<&Labware> {
        self.labware.iter().find(|l| l.name == name)
    }
    /// The base that carries an arm, if any.
    pub fn base_of(&self, arm: &str) -> Option<&Base> {
        self.bases.iter().find(|b| b.arms.iter().any(|a| a == arm))
    }
}

/// The kinds of device a driver may drive.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum DeviceKind {
    Arm,
    Base,
    Camera,
    Instrument,
}

impl DeviceKind {
    /// The word a lab uses for it.
    pub fn word(self) -> &'static str {
        match self {
            DeviceKind::Arm => "arm",
            DeviceKind::Base => "base",
            DeviceKind::Camera => "camera",
            DeviceKind::Instrument => "station",
        }
    }
}

/// A driver labflow has, by the name a lab's `driver:` field gives it.
#[derive(Debug)]
pub struct DriverInfo {
    pub name: &'static str,
    /// The kinds of device it drives.
    pub drives: &'static [DeviceKind],
    pub doc: &'static str,
}

/// Every driver labflow knows: the one list the checker holds `driver:` fields to, and the one a
/// run picks its drivers from. A real device family's driver is added here when it exists.
pub const DRIVERS: &[DriverInfo] = &[DriverInfo {
    name: "simulated",
    drives: &[DeviceKind::Arm, DeviceKind::Base, DeviceKind::Camera, DeviceKind::Instrument],
    doc: "the simulated lab of `labflow dry-run`; it connects to nothing",
}];

/// The driver of that name, if labflow has it.
pub fn driver(name: &str) -> Option<&'static DriverInfo> {
    DRIVERS.iter().find(|d| d.name == name)
}

/// The real device a run connects to, as the lab declares it: which driver, and where.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Connection {
    /// A name of [`DRIVERS`] that drives this kind of device.
    #[serde(default)]
    pub driver: Option<String>,
    /// The network address of the device's controller (`address:`), or a camera's device path
    /// or address (`device:`).
    #[serde(default)]
    pub address: Option<String>,
}

/// A mobile base carrying arms.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Base {
    pub name: String,
    pub model: Option<String>,
    /// Who makes it (the model's `vendor`).
    #[serde(default)]
    pub vendor: Option<String>,
    pub arms: Vec<String>,
    pub max_speed: Option<MillimetresPerSecond>,
    /// Rated payload (the model's).
    #[serde(default)]
    pub payload: Option<Kilograms>,
    /// Typical position error at a waypoint and after docking (from the model).
    pub waypoint_accuracy: Option<Millimetres>,
    pub docking_accuracy: Option<Millimetres>,
    #[serde(default)]
    pub connection: Connection,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Arm {
    pub name: String,
    pub model: Option<String>,
    /// Who makes it (the model's `vendor`).
    #[serde(default)]
    pub vendor: Option<String>,
    /// Axes: a 4-axis arm (`dof: 4`) cannot roll or pitch its tool.
    pub dof: Option<u32>,
    /// Work envelope: a sphere shell around the base origin.
    pub reach: Millimetres,
    pub min_reach: Millimetres,
    /// Tool-centre speed limit: the cell's `max_speed`, else the model's data-sheet speed, else
    /// a cautious collaborative speed. The checker and the limiter both enforce this one number.
    pub max_speed: MillimetresPerSecond,
    /// Contact force limit: the cell's `max_force`, else 20 N.
    pub max_force: Newtons,
    pub payload: Option<Kilograms>,
    /// Pose repeatability from the model's data sheet: how far apart repeated moves to one
    /// target end (the figure a simulator's arm noise may take).
    #[serde(default)]
    pub repeatability: Option<Millimetres>,
    /// Its joints as its model gives them: the geometry by name
    /// ([`crate::kinematics::LevelArm::NAMES`]), the joints' top speed and the time they take
    /// from rest to it. With all three a dry-run times its moves joint by joint ([`Arm::joints`]).
    #[serde(default)]
    pub kinematics: Option<String>,
    #[serde(default)]
    pub max_joint_speed: Option<DegreesPerSecond>,
    #[serde(default)]
    pub joint_ramp: Option<Seconds>,
    /// The arm base in `world` (or in the frame it names).
    pub mount: Option<Pose>,
    pub tool: Option<Tool>,
    pub gripper: Option<Gripper>,
    pub camera: Option<String>,
    /// Named joint or tool poses (`home`), in the arm's base frame.
    pub home: Option<Pose>,
    #[serde(default)]
    pub connection: Connection,
}

impl Arm {
    /// Its joints, when its model gives a geometry labflow models and both joint figures.
    pub fn joints(&self) -> Option<Joints> {
        let kinematics = self.kinematics.clone().filter(|k| crate::kinematics::LevelArm::from_name(k).is_some())?;
        Some(Joints { kinematics, top_speed: self.max_joint_speed?, ramp: self.joint_ramp? })
    }
}

/// An arm's joints as its data sheet gives them: the geometry by name
/// ([`crate::kinematics::LevelArm::NAMES`]), the joints' top speed and the time they take from
/// rest to it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Joints {
    pub kinematics: String,
    pub top_speed: DegreesPerSecond,
    pub ramp: Seconds,
}

impl Joints {
    /// The link geometry the name stands for.
    pub fn geometry(&self) -> Option<crate::kinematics::LevelArm> {
        crate::kinematics::LevelArm::from_name(&self.kinematics)
    }

    /// How the joints move at a fraction (0, 1] of their top speed (the ramp keeps its time, so
    /// a slower move also accelerates more gently, as Dobot's speed ratio does).
    pub fn motion(&self, fraction: f64) -> crate::kinematics::JointMotion {
        let fraction = if fraction.is_finite() { fraction.clamp(1e-3, 1.0) } else { 1.0 };
        crate::kinematics::JointMotion { top_speed: self.top_speed.get() * fraction, ramp: self.ramp }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Tool {
    /// A touch probe with a spherical tip: tip diameter and stem length, and the standard
    /// deviation of a contact (what the checker predicts localization errors from).
    Probe { tip: Millimetres, stem: Millimetres, noise: Millimetres },
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Gripper {
    /// Parallel fingers: opening width and grip force.
    Fingers { open: Millimetres, force: Option<Newtons> },
    /// A suction cup switched by a digital output.
    Vacuum { output: u32 },
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Camera {
    pub name: String,
    /// The frame the camera is fixed to (`r1.tool`, `world`); `None` for a hand-held camera.
    pub on: Option<Frame>,
    /// The camera's pose in `on` (hand-eye result); identity when not given.
    pub mount: Option<Pose>,
    pub intrinsics: Option<String>,
    pub resolution: Option<(u32, u32)>,
    #[serde(default)]
    pub connection: Connection,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Station {
    pub name: String,
    /// The instrument model it was declared from, if any.
    pub model: Option<String>,
    /// Who makes the instrument (the model's `vendor`).
    #[serde(default)]
    pub vendor: Option<String>,
    /// The base's waypoint name for this station.
    pub dock: Option<String>,
    pub vl_marker: Option<u32>,
    /// Nominal pose of the instrument frame in `world` when the base is docked.
    pub at: Option<Pose>,
    pub marker: Option<FiducialMarker>,
    pub touch: Option<TouchPoints>,
    /// Handover pose in the instrument frame.
    pub handover: Option<Pose>,
    /// The precision the protocol needs of a placement (see [`Tolerance`]).
    pub tolerance: Option<Tolerance>,
    /// What the station's nest forgives (see [`Capture`]); [`DEFAULT_CAPTURE`] when neither the
    /// station nor its model declares one.
    #[serde(default)]
    pub capture: Option<Capture>,
    pub actions: Vec<InstrumentAction>,
    #[serde(default)]
    pub connection: Connection,
}

impl Station {
    pub fn action(&self, name: &str) -> Option<&InstrumentAction> {
        self.actions.iter().find(|a| a.name == name)
    }
    pub fn has_role(&self, role: ActionRole) -> bool {
        self.actions.iter().any(|a| a.role == Some(role))
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum ActionRole {
    /// Opens the instrument to take a plate.
    Receive,
    /// Processes the plate.
    Run,
    /// Presents the plate for pick-up.
    Give,
}

impl ActionRole {
    pub fn from_name(name: &str) -> Option<ActionRole> {
        match name {
            "receive" => Some(ActionRole::Receive),
            "run" => Some(ActionRole::Run),
            "give" => Some(ActionRole::Give),
            _ => None,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct InstrumentAction {
    pub name: String,
    pub duration: Seconds,
    pub role: Option<ActionRole>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct FiducialMarker {
    /// `aruco` or `apriltag`.
    pub family: String,
    /// Dictionary name such as `4x4_50`.
    pub dict: String,
    pub id: u32,
    /// Side length.
    pub size: Millimetres,
}

/// Touch points in the marker frame on three mutually perpendicular faces: the first face has
/// at least three points, the second at least two, the third at least one.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct TouchPoints {
    pub frame: Frame,
    pub faces: Vec<TouchFace>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct TouchFace {
    pub name: String,
    /// mm, in the marker frame.
    pub points: Vec<[f64; 3]>,
}

/// The tolerance of a station that declares none (its model's, else this).
pub const DEFAULT_TOLERANCE: Tolerance = Tolerance { position: Millimetres::new(1.5), angle: None };

/// How precisely a plate must be let go at a station's handover: the precision the user needs
/// (a reader that images wells, a pipetting head over a deck), judged on the placement's
/// `position_error` (in the handover's x–y plane) and `angle_error`. A placement outside it may
/// still seat: the nest's [`Capture`] says that.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Tolerance {
    pub position: Millimetres,
    pub angle: Option<Degrees>,
}

/// What a station's nest forgives: a chamfered lead-in (corner posts or walls with a bevel) guides
/// a plate let go off its seat down into it, within `lateral` of the seat in the nest's plane and
/// `angle` of its orientation (`capture: 4 mm, 2 deg`). Beyond that, up to [`PARTIAL_SEATING`] ×
/// both, the plate comes to rest on the chamfer, cocked: [`Seating::Partial`]; beyond that it
/// misses the nest. A placement is judged against it by [`Capture::judge`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Capture {
    pub lateral: Millimetres,
    /// When not declared, the turn that moves the plate's corners by `lateral` (see
    /// [`Capture::angle`]).
    pub angle: Option<Degrees>,
}

/// The capture of a station that declares none and whose model declares none: 3 mm and 2°. An
/// engineering estimate, not a measured figure: the smallest lead-in of the standard library's
/// instruments but the reader's (`stdlib/instruments.lab` argues each), a plain pocket a little
/// larger than the ANSI/SLAS 1-2004 footprint (127.76 × 85.48 mm, ±0.25 mm) with a bevel of a
/// few millimetres on its walls. It is at least every tolerance a station gets by default, so a
/// station with neither declared never warns W0115.
pub const DEFAULT_CAPTURE: Capture = Capture { lateral: Millimetres::new(3.0), angle: Some(Degrees::new(2.0)) };

/// The band of partial seating beyond the capture, as a factor of it: a plate let go within
/// 1.25 × the lateral capture (and 1.25 × the angle) lands with one edge on the chamfer and
/// rests there, cocked, rather than sliding down into the nest or off it. The width is an
/// engineering estimate: a bevel of a few millimetres is rounded off at its top over about a
/// quarter of its width, where a plate's skirt catches instead of sliding.
pub const PARTIAL_SEATING: f64 = 1.25;

/// The highest a plate may be let go above its seat (measured along the nest's upward normal)
/// and still be guided into the nest: 10 mm. A nest's locating walls or corner posts stand about
/// 6 to 12 mm above its floor; a plate let go lower than their top falls between them and is
/// guided by the chamfer, one let go higher falls freely onto their tops, bounces and lands where
/// it will. A deliberate approach height of a few millimetres (`offset(z: 5 mm)`) is within it.
/// An engineering estimate from typical nest drawings, not a measured figure.
pub const NEST_MAX_DROP: Millimetres = Millimetres::new(10.0);

/// The deepest a plate may be let go below its seat and still seat: 1 mm, which the fingers'
/// compliance and the plate's skirt take up as the gripper presses it onto the nest floor. Any
/// deeper, the arm has driven the plate into the nest: [`Seating::Crashed`].
pub const NEST_MAX_PRESS: Millimetres = Millimetres::new(1.0);

/// How far from a seat, in the nest's plane, a release is still a placement at that nest (and
/// not beside it): half the ANSI/SLAS 1-2004 footprint's short side, 42.74 mm, where half the
/// plate still lies over the nest. A plate let go further from every nest and every storage is
/// let go nowhere the cell knows.
pub const NEST_REACH: Millimetres = Millimetres::new(42.74);

/// Half the diagonal of the ANSI/SLAS 1-2004 footprint, mm: √(63.88² + 42.74²). A plate turned by
/// θ about its centre moves its corners by up to this × θ (radians).
pub const PLATE_HALF_DIAGONAL_MM: f64 = 76.859;

impl Capture {
    /// The angle within which the plate seats: the declared one, else the turn that moves the
    /// plate's corners by `lateral` (`lateral` / [`PLATE_HALF_DIAGONAL_MM`] radians: 2.98° for
    /// 4 mm).
    pub fn angle(&self) -> Degrees {
        self.angle.unwrap_or_else(|| Degrees::new((self.lateral.get() / PLATE_HALF_DIAGONAL_MM).to_degrees()))
    }

    /// How a plate let go `lateral` off its seat in the nest's plane, turned by `angle`, at
    /// `height` above the seat (negative below) comes to rest. The height is judged first: a
    /// release more than [`NEST_MAX_PRESS`] below the seat is `Crashed`, one more than
    /// [`NEST_MAX_DROP`] above it `DroppedHigh`, wherever it is in the plane; then the plane: within
    /// the capture (lateral and angle) `Seated`, within [`PARTIAL_SEATING`] × both `Partial`, else
    /// `Missed`.
    pub fn judge(&self, lateral: Millimetres, angle: Degrees, height: Millimetres) -> Seating {
        let (l, a) = (lateral.get(), angle.get());
        let (cl, ca) = (self.lateral.get(), self.angle().get());
        if height.get() < -NEST_MAX_PRESS.get() {
            Seating::Crashed
        } else if height.get() > NEST_MAX_DROP.get() {
            Seating::DroppedHigh
        } else if l <= cl && a <= ca {
            Seating::Seated
        } else if l <= PARTIAL_SEATING * cl && a <= PARTIAL_SEATING * ca {
            Seating::Partial
        } else {
            Seating::Missed
        }
    }
}

/// How a plate let go at a station's nest came to rest (see [`Capture::judge`]). Written in
/// kebab case in JSON: `seated`, `partial`, `missed`, `dropped-high`, `crashed`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum Seating {
    /// In the nest: the lead-in pulled it onto its seat.
    Seated,
    /// On the chamfer, cocked: neither in the nest nor off it.
    Partial,
    /// Beside the nest, beyond its lead-in.
    Missed,
    /// Let go more than [`NEST_MAX_DROP`] above the seat: it fell onto the nest.
    DroppedHigh,
    /// Let go more than [`NEST_MAX_PRESS`] below the seat: driven into the nest.
    Crashed,
}

impl Seating {
    pub const ALL: [Seating; 5] = [Seating::Seated, Seating::Partial, Seating::Missed, Seating::DroppedHigh, Seating::Crashed];

    /// The name JSON and the dry-run's text use.
    pub fn name(self) -> &'static str {
        match self {
            Seating::Seated => "seated",
            Seating::Partial => "partial",
            Seating::Missed => "missed",
            Seating::DroppedHigh => "dropped-high",
            Seating::Crashed => "crashed",
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Storage {
    pub name: String,
    pub at: Pose,
    /// How many items of which labware it holds at the start.
    pub holds: Option<(u32, String)>,
}

/// A work surface watched by a camera, e.g. a table with QR-labelled parts.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Zone {
    pub name: String,
    pub camera: String,
    /// Where the camera's arm goes to look at the zone.
    pub observe: Pose,
    /// The frame the zone's pixel-to-surface homography maps into (usually an arm base).
    pub frame: Frame,
    /// Height of the pick point in `frame`.
    pub pick_z: Millimetres,
    pub homography: Option<String>,
    /// Size of the grid cell that identifies one object across frames.
    pub grid: Pixels,
}

/// A map from label to drop pose.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Bins {
    pub name: String,
    pub entries: Vec<(String, Pose)>,
}

/// Fiducial markers at known poses (the scanner workflow's landmarks).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct MarkerSet {
    pub name: String,
    pub family: String,
    pub dict: String,
    pub size: Millimetres,
    pub markers: Vec<(u32, Pose)>,
}

/// A hand-held camera with a button, localised from a marker set.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Scanner {
    pub name: String,
    pub camera: String,
    pub markers: String,
    /// Offset from the camera to the scanner's tip (the point put on the object).
    pub tip: Option<Pose>,
    pub button: Option<String>,
    /// Which of the markers seen in a frame give the scanner's pose.
    #[serde(default)]
    pub fuse: Fuse,
}

/// Which markers a scanner's pose comes from, in each frame (`fuse: "nearest"` or `"all"`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Fuse {
    /// The nearest marker of the set (the study's method): its placement error is the
    /// scanner's, for every press near it.
    #[default]
    Nearest,
    /// Every marker of the set in view: each gives a pose and they are averaged, so the markers'
    /// placement errors average out (by about √n over n markers).
    All,
}

impl Fuse {
    pub const NAMES: [&'static str; 2] = ["nearest", "all"];

    pub fn from_name(name: &str) -> Option<Fuse> {
        match name {
            "nearest" => Some(Fuse::Nearest),
            "all" => Some(Fuse::All),
            _ => None,
        }
    }
}

/// A digital input used as a trigger.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Button {
    pub name: String,
    pub input: Option<u32>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Labware {
    pub name: String,
    /// Length × width.
    pub footprint: Option<(Millimetres, Millimetres)>,
    pub height: Option<Millimetres>,
    pub wells: Option<u32>,
    /// The grid of wells: rows (A, B, ...) along the width, columns (1, 2, ...) along the length.
    #[serde(default)]
    pub rows: Option<u32>,
    #[serde(default)]
    pub columns: Option<u32>,
    /// Distance between neighbouring well centres, in rows and columns alike.
    #[serde(default)]
    pub well_pitch: Option<Millimetres>,
    /// Centre of well A1 from the left and the top edge of the footprint.
    #[serde(default)]
    pub a1_offset: Option<(Millimetres, Millimetres)>,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn judge(capture: &Capture, lateral: f64, angle: f64, height: f64) -> Seating {
        capture.judge(Millimetres::new(lateral), Degrees::new(angle), Millimetres::new(height))
    }

    #[test]
    fn a_nest_seats_within_its_capture_partly_within_a_quarter_more_and_misses_beyond() {
        // 4 mm, 2 deg: seated to 4 mm and 2 deg, partial to 5 mm and 2.5 deg, missed beyond.
        let nest = Capture { lateral: Millimetres::new(4.0), angle: Some(Degrees::new(2.0)) };
        assert_eq!(judge(&nest, 0.0, 0.0, 0.0), Seating::Seated);
        assert_eq!(judge(&nest, 3.0, 0.0, 0.0), Seating::Seated);
        assert_eq!(judge(&nest, 4.0, 2.0, 0.0), Seating::Seated);
        assert_eq!(judge(&nest, 4.5, 0.0, 0.0), Seating::Partial);
        assert_eq!(judge(&nest, 5.0, 2.5, 0.0), Seating::Partial);
        assert_eq!(judge(&nest, 1.0, 2.2, 0.0), Seating::Partial);
        assert_eq!(judge(&nest, 5.1, 0.0, 0.0), Seating::Missed);
        assert_eq!(judge(&nest, 8.0, 0.0, 0.0), Seating::Missed);
        assert_eq!(judge(&nest, 0.0, 2.6, 0.0), Seating::Missed);
    }

    #[test]
    fn the_height_of_a_release_is_judged_before_its_place_in_the_plane() {
        let nest = Capture { lateral: Millimetres::new(4.0), angle: Some(Degrees::new(2.0)) };
        // A deliberate drop of 5 mm is within the nest's 10 mm; 30 mm is not, however well aimed.
        assert_eq!(judge(&nest, 0.0, 0.0, 5.0), Seating::Seated);
        assert_eq!(judge(&nest, 0.0, 0.0, 10.0), Seating::Seated);
        assert_eq!(judge(&nest, 0.0, 0.0, 30.0), Seating::DroppedHigh);
        assert_eq!(judge(&nest, 8.0, 0.0, 30.0), Seating::DroppedHigh);
        // Pressed 1 mm onto the seat is still seated; 3 mm into it is a crash.
        assert_eq!(judge(&nest, 0.0, 0.0, -1.0), Seating::Seated);
        assert_eq!(judge(&nest, 0.0, 0.0, -3.0), Seating::Crashed);
    }

    #[test]
    fn a_capture_without_an_angle_forgives_the_turn_that_moves_the_corners_by_its_length() {
        // The footprint's half diagonal: √(63.88² + 42.74²) = √5907.36 = 76.859 mm.
        assert!((63.88f64.hypot(42.74) - PLATE_HALF_DIAGONAL_MM).abs() < 1e-3);
        // 4 mm at 76.859 mm is 0.052044 rad, 2.9819 deg.
        let nest = Capture { lateral: Millimetres::new(4.0), angle: None };
        assert!((nest.angle().get() - 2.9819).abs() < 1e-3, "{}", nest.angle().get());
        assert_eq!(judge(&nest, 0.0, 2.9, 0.0), Seating::Seated);
        assert_eq!(judge(&nest, 0.0, 3.1, 0.0), Seating::Partial);
    }
}
