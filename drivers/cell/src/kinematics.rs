//! Joint-space motion of the arms whose joints labflow models: where the joints are for a tool
//! pose, and how long a move takes when every joint ramps up to its top speed and down again
//! (a trapezoidal profile, the joints synchronised so that they arrive together).
//!
//! Only the level 4-axis arm of the Dobot MG400 class is modelled: a base joint about the
//! vertical (J1), a rear arm and a forearm kept by parallel links (J2, J3) so that the flange stays
//! level, and the flange's own turn (J4). Its tool pose is `x, y, z` and a yaw `R = J1 + J4`: the
//! tool's heading in the base frame is the base joint's plus the flange's, so a move that keeps
//! the tool's heading while the base swings turns J4 back by as much.
//!
//! Other arms are timed from their tool-centre speed (see the simulator).

use crate::units::{Degrees, Millimetres, Seconds};

/// The link geometry of a level parallel-link 4-axis arm, in its base frame (z up, the origin on
/// the base joint's axis at the shoulder's height).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LevelArm {
    /// From the base joint's axis out to the shoulder joint.
    pub shoulder: Millimetres,
    /// The rear arm, shoulder to elbow.
    pub rear: Millimetres,
    /// The forearm, elbow to wrist.
    pub fore: Millimetres,
    /// From the wrist out to the flange's axis, horizontally.
    pub flange_out: Millimetres,
    /// From the wrist down to the flange, vertically (positive down).
    pub flange_down: Millimetres,
    /// The rear arm's range from the vertical, forward positive.
    pub j2: (Degrees, Degrees),
    /// The forearm's range from the horizontal, downward positive.
    pub j3: (Degrees, Degrees),
    /// The forearm's range relative to the rear arm (`J3 − J2`), which the parallel links bound.
    pub j3_minus_j2: (Degrees, Degrees),
    /// The base joint's range.
    pub j1: (Degrees, Degrees),
    /// The flange's range.
    pub j4: (Degrees, Degrees),
}

impl LevelArm {
    /// The Dobot MG400, from Dobot's dimension drawing and data sheet: 43 mm from the base axis
    /// to the shoulder, a 175 mm rear arm and a 175 mm forearm, the flange 66 mm out and 57 mm
    /// down from the wrist; J1 ±160°, J2 −25° to 85°, J3 −25° to 105°, J3 − J2 within ±60°, J4
    /// ±360°.
    pub const MG400: LevelArm = LevelArm {
        shoulder: Millimetres::new(43.0),
        rear: Millimetres::new(175.0),
        fore: Millimetres::new(175.0),
        flange_out: Millimetres::new(66.0),
        flange_down: Millimetres::new(57.0),
        j1: (Degrees::new(-160.0), Degrees::new(160.0)),
        j2: (Degrees::new(-25.0), Degrees::new(85.0)),
        j3: (Degrees::new(-25.0), Degrees::new(105.0)),
        j3_minus_j2: (Degrees::new(-60.0), Degrees::new(60.0)),
        j4: (Degrees::new(-360.0), Degrees::new(360.0)),
    };

    /// The named geometries, as a cell file's `kinematics` field names them.
    pub const NAMES: &'static [&'static str] = &["dobot-mg400"];

    pub fn from_name(name: &str) -> Option<LevelArm> {
        match name {
            "dobot-mg400" => Some(LevelArm::MG400),
            _ => None,
        }
    }

    /// The tool position and yaw (degrees) of joint angles (degrees).
    pub fn forward(&self, q: [f64; 4]) -> ([f64; 3], f64) {
        let [j1, j2, j3, j4] = q.map(f64::to_radians);
        // In the arm's vertical plane: out from the base axis, and up.
        let out = self.shoulder.get() + self.rear.get() * j2.sin() + self.fore.get() * j3.cos() + self.flange_out.get();
        let up = self.rear.get() * j2.cos() - self.fore.get() * j3.sin() - self.flange_down.get();
        ([out * j1.cos(), out * j1.sin(), up], (j1 + j4).to_degrees())
    }

    /// The joint angles (degrees) that put the tool at `position` with heading `yaw` (degrees),
    /// the flange's turn chosen nearest `near_j4` among the equivalent ones (a full turn apart)
    /// inside its range, so that a move never spins the tool round for nothing; `None` when the
    /// point is out of reach or a joint would leave its range.
    pub fn inverse(&self, position: [f64; 3], yaw: f64, near_j4: f64) -> Option<[f64; 4]> {
        let [x, y, z] = position;
        if ![x, y, z, yaw, near_j4].iter().all(|v| v.is_finite()) {
            return None;
        }
        let j1 = y.atan2(x).to_degrees();
        // The wrist in the vertical plane, from the shoulder.
        let out = x.hypot(y) - self.shoulder.get() - self.flange_out.get();
        let up = z + self.flange_down.get();
        let (a, b) = (self.rear.get(), self.fore.get());
        let d2 = out * out + up * up;
        // out = a·sin j2 + b·cos j3, up = a·cos j2 − b·sin j3: with s = sin(j2 − j3)... solve by
        // the elbow's angle: d² = a² + b² + 2ab·sin(j2 − j3).
        let s = (d2 - a * a - b * b) / (2.0 * a * b);
        if !(-1.0..=1.0).contains(&s) {
            return None;
        }
        let elbow = s.asin(); // j2 − j3
                              // With j3 = j2 − elbow: out = a·sin j2 + b·cos(j2 − elbow), up = a·cos j2 − b·sin(j2 − elbow).
                              // Write out = P·sin j2 + Q·cos j2, up = P·cos j2 − Q·sin j2 with P = a + b·sin elbow,
                              // Q = b·cos elbow: then j2 = atan2(out, up) − atan2(Q, P).
        let (p, q) = (a + b * elbow.sin(), b * elbow.cos());
        let j2 = out.atan2(up) - q.atan2(p);
        let j3 = j2 - elbow;
        let (j2, j3) = (j2.to_degrees(), j3.to_degrees());
        let within = |v: f64, (lo, hi): (Degrees, Degrees)| v >= lo.get() - 1e-9 && v <= hi.get() + 1e-9;
        if !within(j1, self.j1) || !within(j2, self.j2) || !within(j3, self.j3) || !within(j3 - j2, self.j3_minus_j2) {
            return None;
        }
        // The flange's turn: R − J1, plus or minus whole turns, nearest where it is.
        let base = yaw - j1;
        let turns = ((near_j4 - base) / 360.0).round();
        let candidates = [turns - 1.0, turns, turns + 1.0].map(|k| base + 360.0 * k);
        let j4 =
            candidates.into_iter().filter(|&v| within(v, self.j4)).min_by(|a, b| (a - near_j4).abs().total_cmp(&(b - near_j4).abs()))?;
        Some([j1, j2, j3, j4])
    }
}

/// How a joint moves: its top speed and the time it takes from rest to that speed (a constant
/// acceleration).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointMotion {
    /// Degrees per second.
    pub top_speed: f64,
    pub ramp: Seconds,
}

impl JointMotion {
    /// The time a joint takes over `angle` from rest to rest: accelerate, cruise at the top speed,
    /// decelerate; a triangle when the angle is too short to reach the top speed.
    pub fn seconds(&self, angle: Degrees) -> Seconds {
        let d = angle.get().abs();
        let v = self.top_speed.max(1e-9);
        let ramp = self.ramp.get().max(0.0);
        if ramp == 0.0 {
            return Seconds::new(d / v);
        }
        let a = v / ramp;
        // Ramping up and down covers v²/a = v·ramp degrees.
        if d <= v * ramp {
            Seconds::new(2.0 * (d / a).sqrt())
        } else {
            Seconds::new(d / v + ramp)
        }
    }

    /// The time of a joint move: the slowest joint's, every joint arriving with it.
    pub fn move_seconds(&self, from: &[f64], to: &[f64]) -> Seconds {
        from.iter().zip(to).map(|(a, b)| self.seconds(Degrees::new(b - a))).fold(Seconds::new(0.0), Seconds::max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn home_is_where_the_links_add_up() {
        // All joints at zero: the rear arm straight up, the forearm level: out 43 + 175 + 66 =
        // 284 mm, up 175 − 57 = 118 mm.
        let (p, yaw) = LevelArm::MG400.forward([0.0; 4]);
        assert!(close(p[0], 284.0, 1e-9) && close(p[1], 0.0, 1e-9) && close(p[2], 118.0, 1e-9), "{p:?}");
        assert!(close(yaw, 0.0, 1e-12));
    }

    #[test]
    fn inverse_undoes_forward_across_the_workspace() {
        let arm = LevelArm::MG400;
        let mut checked = 0;
        for j1 in [-150.0, -60.0, 0.0, 45.0, 150.0] {
            for j2 in [-20.0, 0.0, 30.0, 80.0] {
                for j3 in [-20.0, 10.0, 40.0, 100.0] {
                    if !(-60.0..=60.0).contains(&(j3 - j2)) {
                        continue;
                    }
                    let q = [j1, j2, j3, 30.0];
                    let (p, yaw) = arm.forward(q);
                    let back = arm.inverse(p, yaw, 30.0);
                    let Some(back) = back else { panic!("no solution for {q:?} at {p:?}") };
                    for (a, b) in q.iter().zip(&back) {
                        assert!(close(*a, *b, 1e-6), "{q:?} came back as {back:?}");
                    }
                    checked += 1;
                }
            }
        }
        assert!(checked > 40);
    }

    #[test]
    fn out_of_reach_has_no_joints() {
        // 43 + 350 + 66 = 459 mm is the farthest the wrist can carry the flange out.
        assert_eq!(LevelArm::MG400.inverse([470.0, 0.0, 60.0], 0.0, 0.0), None);
    }

    #[test]
    fn the_flange_turns_the_short_way_and_never_flips() {
        let arm = LevelArm::MG400;
        // The base at 90°, the tool heading −170°: J4 = −260°, or +100° a turn later; from
        // J4 = 80° the nearest is 100°.
        let q = arm.inverse([0.0, 300.0, 60.0], -170.0, 80.0).unwrap_or_default();
        assert!(close(q[0], 90.0, 1e-9) && close(q[3], 100.0, 1e-9), "{q:?}");
        // A level tool keeping its heading while the base swings: J4 = −J1.
        let q = arm.inverse([200.0, 200.0, 60.0], 0.0, 0.0).unwrap_or_default();
        assert!(close(q[3], -45.0, 1e-9), "{q:?}");
    }

    #[test]
    fn a_trapezoid_takes_its_closed_form_time() {
        let joint = JointMotion { top_speed: 300.0, ramp: Seconds::new(0.2) };
        // 300°/s reached in 0.2 s covers 60° ramping up and down: 150° takes 150/300 + 0.2 =
        // 0.7 s; 15° never reaches the top speed: a = 1500°/s², 2·√(15/1500) = 0.2 s.
        assert!(close(joint.seconds(Degrees::new(150.0)).get(), 0.7, 1e-12));
        assert!(close(joint.seconds(Degrees::new(-15.0)).get(), 0.2, 1e-12));
        assert!(close(joint.seconds(Degrees::new(60.0)).get(), 0.4, 1e-12));
        // The slowest joint sets the time.
        assert!(close(joint.move_seconds(&[0.0, 0.0, 0.0, 0.0], &[15.0, 150.0, -5.0, 0.0]).get(), 0.7, 1e-12));
    }
}
