//! An arm's limits, as pure functions of the resolved cell: the checker proves a protocol inside
//! them before the run, and the driver side's limiter (`labflow_drivers::limiter::Limited`)
//! refuses any command outside them at run time. One definition, so the two can never disagree.

use crate::model;
use crate::units::{Degrees, Millimetres, MillimetresPerSecond, Newtons};
use crate::Pose;
use nalgebra::{Point3, Vector3};

/// An arm's limits: a spherical shell around its base origin (and within it, for an arm whose
/// joints are modelled, what its joints reach), a top speed, the longest probe move,
/// the largest contact force, and whether the tool can tilt at all.
#[derive(Clone, Debug, PartialEq)]
pub struct Limits {
    pub arm: String,
    pub reach: Millimetres,
    pub min_reach: Millimetres,
    pub max_speed: MillimetresPerSecond,
    pub max_probe_travel: Millimetres,
    /// The most a guarded move may press before it counts as contact.
    pub max_force: Newtons,
    /// A 4-axis arm keeps its tool level: its targets may turn about the base's z axis only.
    pub level_tool: bool,
    /// The joints of an arm whose kinematics labflow models (`kinematics` in its model): inside
    /// the shell, only what joint angles within their ranges reach.
    pub joints: Option<crate::kinematics::LevelArm>,
    /// A box in the arm's base frame that every target must lie in: what a cell file narrows
    /// the reach to (`limits.work_box`), for fixtures and walls the model cannot know of.
    pub work_box: Option<WorkBox>,
}

/// An axis-aligned box in an arm's base frame, corners in millimetres.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct WorkBox {
    pub min: [Millimetres; 3],
    pub max: [Millimetres; 3],
}

impl WorkBox {
    /// Whether `position` (mm, the arm's base frame) lies in the box, faces included.
    pub fn contains(&self, position: &Point3<f64>) -> bool {
        (0..3).all(|i| self.min[i].get() <= position[i] && position[i] <= self.max[i].get())
    }
}

/// Speed used when neither the cell nor the model gives a limit: a cautious collaborative speed.
pub const DEFAULT_MAX_SPEED: MillimetresPerSecond = MillimetresPerSecond::new(250.0);
/// Contact force allowed when the cell gives no `max_force`: well under the 140 N that ISO/TS
/// 15066 allows a collaborative robot to press on a hand.
pub const DEFAULT_MAX_FORCE: Newtons = Newtons::new(20.0);
/// The longest guarded move of a touch probe.
pub const MAX_PROBE_TRAVEL: Millimetres = Millimetres::new(100.0);
/// How far a 4-axis arm's target may tilt from level before it is refused: far below anything
/// a protocol means, far above the rounding of a pose carried through a few frames.
pub const LEVEL_TOLERANCE: Degrees = Degrees::new(1e-6);

impl Limits {
    pub fn from_model(arm: &model::Arm) -> Limits {
        Limits {
            arm: arm.name.clone(),
            reach: arm.reach,
            min_reach: arm.min_reach,
            max_speed: arm.max_speed,
            max_probe_travel: MAX_PROBE_TRAVEL,
            max_force: arm.max_force,
            level_tool: arm.dof == Some(4),
            joints: arm.joints().and_then(|j| j.geometry()),
            work_box: None,
        }
    }

    /// Checks a target position (in the arm's base frame).
    pub fn check_position(&self, position: &Point3<f64>) -> Result<(), LimitViolation> {
        if !position.coords.iter().all(|c| c.is_finite()) {
            return Err(LimitViolation::NotFinite { arm: self.arm.clone() });
        }
        let distance = Millimetres::new(position.coords.norm());
        if distance > self.reach {
            return Err(LimitViolation::OutOfReach { arm: self.arm.clone(), distance, reach: self.reach });
        }
        if distance < self.min_reach {
            return Err(LimitViolation::TooClose { arm: self.arm.clone(), distance, min_reach: self.min_reach });
        }
        if let Some(work_box) = &self.work_box {
            if !work_box.contains(position) {
                let at = position.coords.map(Millimetres::new);
                return Err(LimitViolation::OutsideWorkBox {
                    arm: self.arm.clone(),
                    at: [at.x, at.y, at.z],
                    work_box: Box::new(*work_box),
                });
            }
        }
        // The tool's heading does not matter: the flange turns a full turn either way.
        if let Some(joints) = &self.joints {
            let p = position.coords;
            if joints.inverse([p.x, p.y, p.z], 0.0, 0.0).is_none() {
                let at = p.map(Millimetres::new);
                return Err(LimitViolation::OutsideJoints { arm: self.arm.clone(), at: [at.x, at.y, at.z] });
            }
        }
        Ok(())
    }

    pub fn check_pose(&self, pose: &Pose) -> Result<(), LimitViolation> {
        let q = pose.rotation.quaternion();
        if ![q.w, q.i, q.j, q.k].iter().all(|c| c.is_finite()) {
            return Err(LimitViolation::NotFinite { arm: self.arm.clone() });
        }
        if self.level_tool {
            let tilt = tilt(pose);
            if tilt > LEVEL_TOLERANCE {
                return Err(LimitViolation::Tilted { arm: self.arm.clone(), tilt });
            }
        }
        self.check_position(&Point3::from(pose.translation.vector))
    }

    pub fn check_speed(&self, speed: MillimetresPerSecond) -> Result<(), LimitViolation> {
        if !(speed.is_finite() && speed > MillimetresPerSecond::new(0.0)) {
            return Err(LimitViolation::BadSpeed { arm: self.arm.clone(), speed });
        }
        if speed > self.max_speed {
            return Err(LimitViolation::TooFast { arm: self.arm.clone(), speed, limit: self.max_speed });
        }
        Ok(())
    }
}

/// Why the limiter refused a command.
#[derive(Clone, Debug, PartialEq, thiserror::Error, serde::Serialize, serde::Deserialize)]
#[non_exhaustive]
pub enum LimitViolation {
    #[error("`{arm}`: the target is {distance:.1} from the base, beyond its reach of {reach:.1}")]
    OutOfReach { arm: String, distance: Millimetres, reach: Millimetres },
    #[error("`{arm}`: the target is {distance:.1} from the base, inside its minimum reach of {min_reach:.1}")]
    TooClose { arm: String, distance: Millimetres, min_reach: Millimetres },
    #[error("`{arm}`: {speed:.1} is above the limit of {limit:.1}")]
    TooFast { arm: String, speed: MillimetresPerSecond, limit: MillimetresPerSecond },
    #[error("`{arm}`: a speed must be positive and finite, not {speed}")]
    BadSpeed { arm: String, speed: MillimetresPerSecond },
    #[error("`{arm}`: a joint speed is a fraction in (0, 1] of the top speed, not {fraction}")]
    BadSpeedFraction { arm: String, fraction: f64 },
    #[error("`{arm}`: the target pose is not finite")]
    NotFinite { arm: String },
    #[error("`{arm}`: a probe travel of {travel:.1} is outside (0, {limit:.1}]")]
    BadTravel { arm: String, travel: Millimetres, limit: Millimetres },
    #[error("`{arm}`: a contact force of {force:.1} is outside (0, {limit:.1}]")]
    BadForce { arm: String, force: Newtons, limit: Newtons },
    #[error("`{arm}` keeps its tool level (a 4-axis arm), but the target tilts it by {tilt:.1}")]
    Tilted { arm: String, tilt: Degrees },
    #[error(
        "`{arm}`: ({:.1}, {:.1}, {:.1}) in its base is outside the cell file's work box ({:.0}, {:.0}, {:.0}) to ({:.0}, {:.0}, {:.0}) mm",
        at[0].get(), at[1].get(), at[2].get(),
        work_box.min[0].get(), work_box.min[1].get(), work_box.min[2].get(),
        work_box.max[0].get(), work_box.max[1].get(), work_box.max[2].get()
    )]
    OutsideWorkBox { arm: String, at: [Millimetres; 3], work_box: Box<WorkBox> },
    #[error("`{arm}`: no joint angles within their ranges reach ({:.1}, {:.1}, {:.1}) in its base", at[0].get(), at[1].get(), at[2].get())]
    OutsideJoints { arm: String, at: [Millimetres; 3] },
}

/// The tilt a localization may leave in a 4-axis arm's target, which the executor levels: a
/// station found tilted by less than this is still reached level (the arm cannot follow the
/// tilt), a target tilted by more is the protocol's mistake and refused.
pub const LEVELLED_TILT: Degrees = Degrees::new(1.0);

/// The same position, turned about z only: yaw the heading of the pose's x axis (or, for a pose
/// whose x axis points straight up or down, the heading of its y axis less 90°), with no roll or
/// pitch.
pub fn level(pose: &Pose) -> Pose {
    let x = pose.rotation * Vector3::x();
    let heading = if x.xy().norm() > 1e-9 {
        x.y.atan2(x.x).to_degrees()
    } else {
        let y = pose.rotation * Vector3::y();
        y.y.atan2(y.x).to_degrees() - 90.0
    };
    let zero = Degrees::new(0.0);
    Pose::from_parts(pose.translation, crate::pose::rotation_from_rpy(zero, zero, Degrees::new(heading)))
}

/// How far a pose's tool axis is tilted from the base's z axis: zero for a pose that only turns
/// about z (what a 4-axis arm can do), 180° for one turned upside down.
pub fn tilt(pose: &Pose) -> Degrees {
    let z = pose.rotation * Vector3::z();
    Degrees::new(z.z.clamp(-1.0, 1.0).acos().to_degrees())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pose::{isometry_from_xyz_rpy, rpy_of};

    fn at(roll: f64, pitch: f64, yaw: f64) -> Pose {
        let mm = Millimetres::new;
        isometry_from_xyz_rpy(mm(300.0), mm(20.0), mm(100.0), Degrees::new(roll), Degrees::new(pitch), Degrees::new(yaw))
    }

    #[test]
    fn levelling_keeps_the_position_and_the_heading_and_drops_the_tilt() {
        // Rolled 0.5° and pitched −0.3°, yawed 30°: the tool's x axis still heads at 30° (a roll
        // leaves x alone and a pitch only lifts it), so the level pose is yaw 30° alone.
        let levelled = level(&at(0.5, -0.3, 30.0));
        assert_eq!(levelled.translation, at(0.0, 0.0, 0.0).translation);
        assert!(levelled.rotation.angle_to(&at(0.0, 0.0, 30.0).rotation) < 1e-12);
        assert!(tilt(&levelled) < LEVEL_TOLERANCE);
    }

    #[test]
    fn a_tool_whose_x_axis_is_vertical_is_levelled_by_its_y_axis() {
        // Pitch 90°, roll 30°: R's columns are x = (0, 0, −1), y = (sin 30°, cos 30°, 0) (worked out
        // from Ry(90°)·Rx(30°)). The y axis heads at 60°, so the level pose is yaw 60° − 90° = −30°.
        let levelled = level(&at(30.0, 90.0, 0.0));
        let (roll, pitch, yaw) = rpy_of(&levelled.rotation);
        assert!(roll.get().abs() < 1e-9 && pitch.get().abs() < 1e-9, "{roll} {pitch}");
        assert!((yaw.get() + 30.0).abs() < 1e-9, "{yaw}");
    }

    #[test]
    fn tilt_is_the_angle_of_the_tool_axis_from_vertical() {
        // Roll about x and pitch about y each tilt z by their own angle; yaw does not.
        assert!((tilt(&at(12.0, 0.0, 75.0)).get() - 12.0).abs() < 1e-9);
        assert!((tilt(&at(0.0, -40.0, -10.0)).get() - 40.0).abs() < 1e-9);
        assert!((tilt(&at(180.0, 0.0, 0.0)).get() - 180.0).abs() < 1e-9);
    }
}
