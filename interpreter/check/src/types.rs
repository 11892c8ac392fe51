//! What the checker knows about an expression: its type, and its value when it is constant.

use crate::model::{FiducialMarker, Frame, Pose};
use crate::units::{Dim, Num, Quantity};
use std::fmt;

/// The kinds of things a `lab` block declares.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Kind {
    Base,
    Arm,
    Camera,
    Station,
    Storage,
    Zone,
    Bins,
    Markers,
    Scanner,
    Button,
    /// The sandbox limits of script functions.
    Scripts,
}

impl Kind {
    pub const ALL: [Kind; 11] = [
        Kind::Base,
        Kind::Arm,
        Kind::Camera,
        Kind::Station,
        Kind::Storage,
        Kind::Zone,
        Kind::Bins,
        Kind::Markers,
        Kind::Scanner,
        Kind::Button,
        Kind::Scripts,
    ];

    pub fn keyword(self) -> &'static str {
        match self {
            Kind::Base => "base",
            Kind::Arm => "arm",
            Kind::Camera => "camera",
            Kind::Station => "station",
            Kind::Storage => "storage",
            Kind::Zone => "zone",
            Kind::Bins => "bins",
            Kind::Markers => "markers",
            Kind::Scanner => "scanner",
            Kind::Button => "button",
            Kind::Scripts => "scripts",
        }
    }

    pub fn from_keyword(word: &str) -> Option<Kind> {
        Kind::ALL.into_iter().find(|k| k.keyword() == word)
    }
}

/// The kinds of model declarations, which live at the top of a file (usually in the stdlib).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum ModelKind {
    Labware,
    ArmModel,
    BaseModel,
    Instrument,
}

impl ModelKind {
    pub const ALL: [ModelKind; 4] = [ModelKind::Labware, ModelKind::ArmModel, ModelKind::BaseModel, ModelKind::Instrument];

    pub fn keyword(self) -> &'static str {
        match self {
            ModelKind::Labware => "labware",
            ModelKind::ArmModel => "arm_model",
            ModelKind::BaseModel => "base_model",
            ModelKind::Instrument => "instrument",
        }
    }

    pub fn from_keyword(word: &str) -> Option<ModelKind> {
        ModelKind::ALL.into_iter().find(|k| k.keyword() == word)
    }
}

#[derive(Clone, Debug, PartialEq)]
pub enum Ty {
    /// Something already reported as wrong: accepted everywhere, so one mistake is one message.
    Unknown,
    Bool,
    Text,
    /// A whole number, zero or more.
    Count,
    /// Any plain number.
    Number,
    Quantity(Dim),
    /// A pose; `None` until `in FRAME` gives it a frame.
    Pose(Option<Frame>),
    Point(Option<Frame>),
    /// A relative move, `offset(z: 20 mm)`.
    Offset,
    Tuple(Vec<Ty>),
    List(Box<Ty>),
    /// Values by text key; only script functions make them.
    Map(Box<Ty>),
    Entity(Kind),
    Model(ModelKind),
    /// A physical object a gripper can hold.
    Item,
    /// A QR detection: `label` (text) and `pose`, in the frame of its zone.
    Detection(Frame),
    /// An outlier filter such as `iqr(1.5)`.
    Filter,
    /// Something `wait for` can wait on.
    Trigger,
    /// A pose that only `measure` can read (a scanner's live pose).
    LivePose(Frame),
    Marker,
    /// `s.inst`, `r1.base`: only usable after `in`.
    FrameRef(Frame),
}

impl Ty {
    pub fn length() -> Ty {
        Ty::Quantity(Dim::LENGTH)
    }

    pub fn is_unknown(&self) -> bool {
        matches!(self, Ty::Unknown)
    }

    /// Can a value of type `self` go where `expected` is asked for?
    pub fn fits(&self, expected: &Ty) -> bool {
        match (self, expected) {
            (Ty::Unknown, _) | (_, Ty::Unknown) => true,
            (Ty::Count, Ty::Number) => true,
            (Ty::List(a), Ty::List(b)) | (Ty::Map(a), Ty::Map(b)) => a.fits(b),
            (Ty::Pose(_), Ty::Pose(None)) => true,
            (Ty::Detection(_), Ty::Detection(_)) => true,
            (a, b) => a == b,
        }
    }
}

impl fmt::Display for Ty {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Ty::Unknown => write!(f, "unknown"),
            Ty::Bool => write!(f, "bool"),
            Ty::Text => write!(f, "text"),
            Ty::Count => write!(f, "count"),
            Ty::Number => write!(f, "number"),
            Ty::Quantity(dim) => write!(f, "{}", dim.name()),
            Ty::Pose(Some(frame)) => write!(f, "pose in {frame}"),
            Ty::Pose(None) => write!(f, "pose"),
            Ty::Point(Some(frame)) => write!(f, "point in {frame}"),
            Ty::Point(None) => write!(f, "point"),
            Ty::Offset => write!(f, "offset"),
            Ty::Tuple(items) => {
                let parts: Vec<String> = items.iter().map(|t| t.to_string()).collect();
                write!(f, "({})", parts.join(", "))
            }
            Ty::List(item) => write!(f, "list<{item}>"),
            Ty::Map(item) => write!(f, "map<{item}>"),
            Ty::Entity(kind) => write!(f, "{}", kind.keyword()),
            Ty::Model(kind) => write!(f, "{}", kind.keyword()),
            Ty::Item => write!(f, "item"),
            Ty::Detection(frame) => write!(f, "qr detection in {frame}"),
            Ty::Filter => write!(f, "filter"),
            Ty::Trigger => write!(f, "trigger"),
            Ty::LivePose(frame) => write!(f, "live pose in {frame}"),
            Ty::Marker => write!(f, "marker"),
            Ty::FrameRef(frame) => write!(f, "frame {frame}"),
        }
    }
}

/// A constant value.
#[derive(Clone, Debug, PartialEq)]
pub enum Value {
    Bool(bool),
    Text(String),
    Num(Num),
    Quantity(Quantity),
    /// A pose, whose frame may still be missing inside an expression (`pose(x: 1 mm)`).
    Pose(Pose<Option<Frame>>),
    Point([f64; 3], Option<Frame>),
    /// x, y, z (mm), roll, pitch, yaw (deg).
    Offset([f64; 6]),
    Tuple(Vec<Value>),
    List(Vec<Value>),
    Entity(Kind, String),
    Model(ModelKind, String),
    Filter(f64),
    Marker(FiducialMarker),
    Frame(Frame),
}

/// An expression's type with its value when known at check time.
#[derive(Clone, Debug, PartialEq)]
pub struct Typed {
    pub ty: Ty,
    pub value: Option<Value>,
}

impl Typed {
    pub fn unknown() -> Typed {
        Typed { ty: Ty::Unknown, value: None }
    }

    pub fn dynamic(ty: Ty) -> Typed {
        Typed { ty, value: None }
    }

    pub fn constant(ty: Ty, value: Value) -> Typed {
        Typed { ty, value: Some(value) }
    }
}
