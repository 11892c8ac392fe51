//! Values at run time (the runtime evaluates plan expressions to them; script calls at check
//! time use them too).
//!
//! Quantities are in the canonical units of `units` (mm, s, deg, kg, px, and kg·mm/s² for
//! force), poses are isometries in millimetres with their frame.

use crate::model::Frame;
use crate::plan::PlanValue;
use crate::types::Kind;
use crate::units::{find_unit, Dim};
use nalgebra::{Isometry3, Point3};

/// A pose at run time (the executor's values, and poses inside script functions): an isometry in
/// millimetres and the frame it is in, when it has one. Before the run, poses are
/// [`crate::model::Pose`]s: numbers in their units, as written.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FramedPose {
    pub pose: Isometry3<f64>,
    pub frame: Option<Frame>,
}

impl FramedPose {
    /// As the language writes it, in mm and degrees by the one convention; with `decimals`,
    /// rounded to that many places, else to a millionth and without trailing zeros.
    pub fn describe(&self, decimals: Option<usize>) -> String {
        let t = self.pose.translation.vector;
        let [r, p, y] = rpy_degrees(&self.pose.rotation);
        let show = |v: f64| match decimals {
            Some(d) => format!("{v:.d$}"),
            None => crate::units::format_float((v * 1e6).round() / 1e6),
        };
        let frame = self.frame.as_ref().map(|f| format!(" in {f}")).unwrap_or_default();
        format!(
            "pose(x: {} mm, y: {} mm, z: {} mm, roll: {} deg, pitch: {} deg, yaw: {} deg){frame}",
            show(t.x),
            show(t.y),
            show(t.z),
            show(r),
            show(p),
            show(y)
        )
    }
}

/// Serialized (tagged, in its canonical units) for a run's journal, which keeps the values a
/// step measured so that a resumed run takes the same decisions.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "type", content = "value", rename_all = "snake_case")]
pub enum RtValue {
    Bool(bool),
    Count(u64),
    Number(f64),
    Text(String),
    Quantity {
        value: f64,
        dim: Dim,
    },
    Pose(FramedPose),
    Point {
        point: Point3<f64>,
        frame: Option<Frame>,
    },
    /// x, y, z (mm), roll, pitch, yaw (deg).
    Offset([f64; 6]),
    Tuple(Vec<RtValue>),
    List(Vec<RtValue>),
    /// Values by text key, from a script function.
    Map(std::collections::BTreeMap<String, RtValue>),
    Entity {
        kind: Kind,
        name: String,
    },
    /// A decoded QR code and where to pick it, in its zone's frame.
    Detection {
        label: String,
        pose: Isometry3<f64>,
        frame: Frame,
    },
    Filter(f64),
}

impl RtValue {
    pub fn describe(&self) -> String {
        match self {
            RtValue::Bool(b) => b.to_string(),
            RtValue::Count(n) => n.to_string(),
            RtValue::Number(x) => crate::units::format_float(*x),
            RtValue::Text(t) => t.clone(),
            RtValue::Quantity { value, dim } => {
                let unit = dim.canonical_unit();
                let shown = if *dim == Dim::FORCE { value / 1000.0 } else { *value };
                format!("{} {unit}", crate::units::format_float(shown))
            }
            RtValue::Pose(pose) => pose.describe(Some(2)),
            RtValue::Point { point, frame } => {
                let frame = frame.as_ref().map(|f| format!(" in {f}")).unwrap_or_default();
                format!("({:.2}, {:.2}, {:.2}) mm{frame}", point.x, point.y, point.z)
            }
            RtValue::Offset(o) => format!("offset({:?})", o),
            RtValue::Tuple(items) | RtValue::List(items) => {
                let parts: Vec<String> = items.iter().map(RtValue::describe).collect();
                format!("[{}]", parts.join(", "))
            }
            RtValue::Map(entries) => {
                let parts: Vec<String> = entries.iter().map(|(k, v)| format!("\"{k}\": {}", v.describe())).collect();
                format!("{{{}}}", parts.join(", "))
            }
            RtValue::Entity { name, .. } => name.clone(),
            RtValue::Detection { label, .. } => format!("QR \"{label}\""),
            RtValue::Filter(k) => format!("iqr({k})"),
        }
    }

    /// A quantity in a unit type, when it has that unit's dimension (`speed 25 cm/s` is 250 mm/s).
    pub fn in_unit<U: labflow_cell::units::Unit>(&self) -> Option<U> {
        match self {
            RtValue::Quantity { value, dim } => crate::units::Quantity { value: crate::units::Num::Float(*value), dim: *dim }.to::<U>(),
            _ => None,
        }
    }

    pub fn as_f64(&self) -> Option<f64> {
        match self {
            RtValue::Count(n) => Some(*n as f64),
            RtValue::Number(x) => Some(*x),
            RtValue::Quantity { value, .. } => Some(*value),
            _ => None,
        }
    }
}

/// Converts a plan constant.
pub fn from_plan(value: &PlanValue) -> RtValue {
    match value {
        PlanValue::Bool { value } => RtValue::Bool(*value),
        PlanValue::Text { value } => RtValue::Text(value.clone()),
        PlanValue::Count { value } => RtValue::Count(*value),
        PlanValue::Number { value } => RtValue::Number(*value),
        PlanValue::Quantity { value, unit } => match find_unit(unit) {
            Some(u) => RtValue::Quantity { value: value * u.factor.0 as f64 / u.factor.1 as f64, dim: u.dim },
            None => RtValue::Quantity { value: *value, dim: Dim::NONE },
        },
        PlanValue::Pose { pose } => RtValue::Pose(FramedPose { pose: pose.isometry(), frame: pose.frame.clone() }),
        PlanValue::Point { x, y, z, frame } => RtValue::Point { point: Point3::new(*x, *y, *z), frame: frame.clone() },
        PlanValue::Offset { x, y, z, roll, pitch, yaw } => RtValue::Offset([*x, *y, *z, *roll, *pitch, *yaw]),
        PlanValue::Tuple { items } => RtValue::Tuple(items.iter().map(from_plan).collect()),
        PlanValue::List { items } => RtValue::List(items.iter().map(from_plan).collect()),
        PlanValue::Entity { kind, name } => RtValue::Entity { kind: *kind, name: name.clone() },
        PlanValue::Filter { iqr } => RtValue::Filter(*iqr),
    }
}

/// mm and degrees, in the one convention (`labflow_cell::pose`).
pub fn isometry(x: f64, y: f64, z: f64, roll: f64, pitch: f64, yaw: f64) -> Isometry3<f64> {
    use labflow_cell::units::{Degrees, Millimetres};
    labflow_cell::pose::isometry_from_xyz_rpy(
        Millimetres::new(x),
        Millimetres::new(y),
        Millimetres::new(z),
        Degrees::new(roll),
        Degrees::new(pitch),
        Degrees::new(yaw),
    )
}

/// Roll, pitch and yaw in degrees, by the one convention (`labflow_cell::pose::rpy_of`).
pub fn rpy_degrees(rotation: &nalgebra::UnitQuaternion<f64>) -> [f64; 3] {
    let (roll, pitch, yaw) = labflow_cell::pose::rpy_of(rotation);
    [roll.get(), pitch.get(), yaw.get()]
}

/// An offset as the values carry it (x, y, z in mm, roll, pitch, yaw in degrees), times `sign`.
pub fn offset(offset: &[f64; 6], sign: f64) -> labflow_cell::pose::Offset {
    use labflow_cell::units::{Degrees, Millimetres};
    let [x, y, z, roll, pitch, yaw] = offset.map(|v| v * sign);
    labflow_cell::pose::Offset {
        x: Millimetres::new(x),
        y: Millimetres::new(y),
        z: Millimetres::new(z),
        roll: Degrees::new(roll),
        pitch: Degrees::new(pitch),
        yaw: Degrees::new(yaw),
    }
}

/// `pose + offset` (`sign` 1) or `pose - offset` (`sign` -1), by `labflow_cell::pose::apply_offset`.
pub fn apply_offset(pose: &Isometry3<f64>, offset_values: &[f64; 6], sign: f64) -> Isometry3<f64> {
    labflow_cell::pose::apply_offset(pose, &offset(offset_values, sign))
}
