//! The cell: arms, cameras, stations, storage and zones drawn at random and written as the `lab`
//! block, and what an arm reaches as the generator sees it.

use super::{
    iso, pose_text, tilt, ArmSpec, Gen, GripKind, Layout, StationSpec, StorageSpec, ZoneSpec, APPROACH, ARM_MODELS, INSTRUMENTS, MARGIN,
    VIEW,
};
use labflow_cell::units::Degrees;
use nalgebra::{Isometry3, Point3, Vector3};
use std::fmt::Write;

impl Gen {
    pub(super) fn cell(&mut self) {
        let mut text = String::new();
        let has_base = self.rng.chance(0.5);
        let n_arms = 1 + self.rng.below(3);
        let mut arm_lines = Vec::new();
        let mut camera_lines = Vec::new();
        for i in 0..n_arms {
            let (model, reach, four_axis) = ARM_MODELS[self.rng.below(ARM_MODELS.len())];
            let name = format!("r{}", i + 1);
            let spread = n_arms as f64 - 1.0;
            let xyz = [
                self.rng.whole(-150.0, 150.0),
                (i as f64 - spread / 2.0) * 500.0 + self.rng.whole(-100.0, 100.0),
                self.rng.whole(0.0, 60.0),
            ];
            let yaw = *self.rng.pick(&[0.0, 90.0, -90.0, 180.0, 45.0]).unwrap_or(&0.0);
            let gripper = if self.rng.chance(0.75) || i == 0 {
                Some(if self.rng.chance(0.35) { GripKind::Vacuum } else { GripKind::Fingers })
            } else {
                None
            };
            let probe = self.rng.chance(0.45);
            let camera = self.rng.chance(0.6).then(|| format!("cam{}", i + 1));
            let camera_down = four_axis || self.rng.chance(0.7);
            let mut fields = vec![format!("mount: {} in world", pose_text(xyz, [0.0, 0.0, yaw]))];
            match gripper {
                Some(GripKind::Fingers) => fields.push("gripper: fingers { open: 130 mm }".to_string()),
                Some(GripKind::Vacuum) => fields.push(format!("gripper: vacuum {{ output: {} }}", i + 1)),
                None => {}
            }
            if probe {
                fields.push("tool: probe { tip: 10 mm, stem: 30 mm }".to_string());
            }
            if let Some(camera) = &camera {
                fields.push(format!("camera: {camera}"));
                camera_lines.push(if camera_down {
                    format!("  camera {camera} {{ mount: pose(roll: 180 deg) in {name}.tool }}\n")
                } else {
                    format!("  camera {camera} {{ }}\n")
                });
            }
            arm_lines.push(format!("  arm {name}: {model} {{ {} }}\n", fields.join(", ")));
            self.cell.arm_models.insert(model);
            self.cell.arms.push(ArmSpec {
                name,
                reach,
                four_axis,
                world_from_base: iso(xyz, [0.0, 0.0, yaw]),
                yaw,
                gripper,
                probe,
                camera,
                camera_down,
            });
        }
        if has_base {
            let arms: Vec<String> = self.cell.arms.iter().map(|a| a.name.clone()).collect();
            text.push_str(&format!("  base mb: mir250 {{ arms: [{}] }}\n", arms.join(", ")));
            self.cell.base = Some("mb".to_string());
        }
        for line in arm_lines.iter().chain(&camera_lines) {
            text.push_str(line);
        }
        let n_stations = 1 + self.rng.below(6);
        let mut docks: Vec<String> = Vec::new();
        let mut marker_id = 10;
        for i in 0..n_stations {
            let station = self.station(i, has_base, &mut docks, &mut marker_id);
            text.push_str(&self.station_text(&station));
            self.cell.stations.push(station);
        }
        let n_storage = self.rng.below(3);
        for i in 0..n_storage {
            let storage = self.storage(i);
            text.push_str(&format!(
                "  storage {} {{ at: {}{} }}\n",
                storage.name,
                storage.text,
                if storage.holds { ", holds: 5 of microplate_96" } else { "" }
            ));
            self.cell.storage.push(storage);
        }
        // A zone of QR-labelled parts, watched by an arm's camera and picked by the same arm.
        let candidates: Vec<usize> =
            (0..self.cell.arms.len()).filter(|&i| self.cell.arms[i].camera.is_some() && self.cell.arms[i].gripper.is_some()).collect();
        if let Some(&i) = self.rng.pick(&candidates) {
            if self.rng.chance(0.35) {
                let arm = self.cell.arms[i].clone();
                let r = arm.reach;
                // Parts lie within ±150 × ±90 mm of the observation point: keep them in reach.
                let d = self.rng.whole(0.25 * r, (MARGIN * r - 180.0).max(0.25 * r));
                let angle = self.rng.whole(-60.0, 60.0).to_radians();
                let (x, y) = ((d * angle.cos()).round(), (d * angle.sin()).round());
                let camera = arm.camera.clone().unwrap_or_default();
                text.push_str(&format!(
                    "  zone table{} {{ camera: {camera}, observe: {} in {}.base, pick_z: 22 mm }}\n",
                    i + 1,
                    pose_text([x, y, 200.0], [0.0, 0.0, 0.0]),
                    arm.name
                ));
                let labels: Vec<String> = ["A", "B", "C"][..1 + self.rng.below(3)].iter().map(|s| s.to_string()).collect();
                let mut bins = Vec::new();
                for (k, label) in labels.iter().enumerate() {
                    let a = (90.0 + 30.0 * k as f64).to_radians() * if k % 2 == 0 { 1.0 } else { -1.0 };
                    let d = 0.6 * r;
                    bins.push(format!(
                        "\"{label}\": {} in {}.base",
                        pose_text([(d * a.cos()).round(), (d * a.sin()).round(), 60.0], [0.0; 3]),
                        arm.name
                    ));
                }
                text.push_str(&format!("  bins drop{} {{ {} }}\n", i + 1, bins.join(", ")));
                self.cell.zones.push(ZoneSpec {
                    name: format!("table{}", i + 1),
                    camera,
                    arm: arm.name.clone(),
                    bins: format!("drop{}", i + 1),
                    labels,
                });
            }
        }
        self.cell.lab_text = text;
    }

    /// An arm with a gripper, to place things for.
    pub(super) fn some_gripper_arm(&mut self) -> Option<ArmSpec> {
        let grippers: Vec<ArmSpec> = self.cell.arms.iter().filter(|a| a.gripper.is_some()).cloned().collect();
        self.rng.pick(&grippers).cloned().or_else(|| self.cell.arms.first().cloned())
    }

    /// A point in front of an arm, at a share of its reach, in `world`.
    pub(super) fn point_near(&mut self, arm: &ArmSpec, lo: f64, hi: f64, z: (f64, f64)) -> Point3<f64> {
        let d = self.rng.whole(lo * arm.reach, hi * arm.reach);
        let angle = self.rng.whole(-80.0, 80.0).to_radians();
        let local = Point3::new(d * angle.cos(), d * angle.sin(), self.rng.whole(z.0, z.1));
        let p = arm.world_from_base * local;
        Point3::new(p.x.round(), p.y.round(), p.z.round())
    }

    pub(super) fn station(&mut self, i: usize, has_base: bool, docks: &mut Vec<String>, marker_id: &mut u32) -> StationSpec {
        let name = format!("s{}", i + 1);
        let (model, roles, extra) = if self.rng.chance(0.7) {
            let (model, roles) = INSTRUMENTS[self.rng.below(INSTRUMENTS.len())];
            (Some(model), roles, None)
        } else {
            let mut roles = [self.rng.chance(0.7), self.rng.chance(0.8), self.rng.chance(0.7)];
            if roles == [false; 3] {
                roles[1] = true;
            }
            (None, roles, self.rng.chance(0.4).then(|| "wash".to_string()))
        };
        if let Some(model) = model {
            self.cell.instruments.insert(model);
        }
        let dock = if has_base {
            if !docks.is_empty() && self.rng.chance(0.25) {
                self.rng.pick(docks).cloned()
            } else if self.rng.chance(0.95) {
                let d = format!("d{}", docks.len() + 1);
                docks.push(d.clone());
                Some(d)
            } else {
                None
            }
        } else {
            None
        };
        let vl = (has_base && self.rng.chance(0.5)).then_some(i as u32 + 1);
        let marker = self.rng.chance(0.8).then(|| {
            *marker_id += 1;
            *marker_id
        });
        let touch = (marker.is_some() && self.rng.chance(0.5)).then(|| Layout {
            width: self.rng.whole(70.0, 120.0),
            depth: self.rng.whole(60.0, 100.0),
            height: self.rng.whole(15.0, 30.0),
            front: self.rng.whole(3.0, 8.0),
            side: self.rng.whole(3.0, 8.0),
        });
        // The handover in the instrument frame, and the instrument placed so that the handover
        // is in front of an arm with a gripper.
        let level = self.cell.arms.iter().any(|a| a.four_axis && a.gripper.is_some()) || self.rng.chance(0.4);
        let h_xyz = [self.rng.whole(-130.0, -40.0), self.rng.whole(-160.0, 60.0), self.rng.whole(5.0, 30.0)];
        let h_rpy = [if level { 0.0 } else { 180.0 }, 0.0, 0.0];
        let handover = self.rng.chance(0.95).then(|| iso(h_xyz, h_rpy));
        let yaw = self.rng.whole(-180.0, 180.0);
        let arm = self.some_gripper_arm();
        // Instruments that stand in the cell at once (on one dock, or in a cell without a base)
        // are kept apart, so that a probe touching one never meets another.
        let together: Vec<Vector3<f64>> = self
            .cell
            .stations
            .iter()
            .filter(|s| !has_base || s.dock.is_none() || s.dock == dock || dock.is_none())
            .filter_map(|s| s.at.map(|a| a.translation.vector))
            .collect();
        let at = if self.rng.chance(0.9) {
            arm.and_then(|arm| {
                (0..20).find_map(|_| {
                    let h_world = self.point_near(&arm, 0.4, 0.75, (-20.0, 150.0));
                    let rotation = labflow_cell::pose::rotation_from_rpy(Degrees::new(0.0), Degrees::new(0.0), Degrees::new(yaw));
                    let offset = rotation * Vector3::new(h_xyz[0], h_xyz[1], h_xyz[2]);
                    let p = h_world.coords - offset;
                    let p = Vector3::new(p.x.round(), p.y.round(), p.z.round());
                    together.iter().all(|q| (q - p).norm() >= 350.0).then_some([p.x, p.y, p.z])
                })
            })
        } else {
            None
        };
        let tolerance = self.rng.chance(0.3).then(|| ["1.5 mm, 0.5 deg", "2 mm", "1 mm, 1 deg"][self.rng.below(3)].to_string());
        StationSpec {
            name,
            model,
            roles,
            extra,
            dock,
            vl,
            at: at.map(|p| iso(p, [0.0, 0.0, yaw])),
            at_text: at.map(|p| format!("{} in world", pose_text(p, [0.0, 0.0, yaw]))).unwrap_or_default(),
            marker,
            touch,
            handover,
            handover_text: format!("{} in inst", pose_text(h_xyz, h_rpy)),
            tolerance,
        }
    }

    pub(super) fn station_text(&self, s: &StationSpec) -> String {
        let mut fields = Vec::new();
        if let Some(dock) = &s.dock {
            fields.push(format!("dock: \"{dock}\""));
        }
        if let Some(vl) = s.vl {
            fields.push(format!("vl_marker: {vl}"));
        }
        if s.at.is_some() {
            fields.push(format!("at: {}", s.at_text));
        }
        if let Some(id) = s.marker {
            fields.push(format!("marker: aruco(id: {id}, size: 30 mm, dict: \"4x4_50\")"));
        }
        if let Some(layout) = &s.touch {
            let faces = layout.faces();
            let points = |face: &Vec<[f64; 3]>| -> String {
                face.iter().map(|p| format!("({}, {}, {}) mm", p[0], p[1], p[2])).collect::<Vec<_>>().join(", ")
            };
            fields.push(format!(
                "touch in marker {{ top: {}\n front: {}\n side: {} }}",
                points(&faces[0]),
                points(&faces[1]),
                points(&faces[2])
            ));
        }
        if s.handover.is_some() {
            fields.push(format!("handover: {}", s.handover_text));
        }
        if let Some(t) = &s.tolerance {
            fields.push(format!("tolerance: {t}"));
        }
        if s.model.is_none() {
            for (role, name) in s.roles.iter().zip(["receive", "run", "give"]) {
                if *role {
                    fields.push(format!("action {name} takes {} s", 5 + self.seed % 20));
                }
            }
        }
        if let Some(extra) = &s.extra {
            fields.push(format!("action {extra} takes 3 s"));
        }
        let model = s.model.map(|m| format!(": {m}")).unwrap_or_default();
        format!("  station {}{model} {{\n    {}\n  }}\n", s.name, fields.join("\n    "))
    }

    pub(super) fn storage(&mut self, i: usize) -> StorageSpec {
        let name = format!("rack{}", i + 1);
        let arm = self.some_gripper_arm();
        let level = self.cell.arms.iter().any(|a| a.four_axis && a.gripper.is_some()) || self.rng.chance(0.5);
        let rpy = [if level { 0.0 } else { 180.0 }, 0.0, self.rng.whole(-90.0, 90.0)];
        let holds = self.rng.chance(0.7);
        match arm {
            Some(arm) if self.rng.chance(0.3) => {
                // In the arm's own base frame.
                let d = self.rng.whole(0.4 * arm.reach, 0.75 * arm.reach);
                let a = self.rng.whole(-70.0, 70.0).to_radians();
                let local = [(d * a.cos()).round(), (d * a.sin()).round(), self.rng.whole(0.0, 150.0)];
                StorageSpec {
                    name,
                    world: arm.world_from_base * iso(local, rpy),
                    text: format!("{} in {}.base", pose_text(local, rpy), arm.name),
                    holds,
                }
            }
            Some(arm) => {
                let p = self.point_near(&arm, 0.4, 0.75, (0.0, 150.0));
                let xyz = [p.x, p.y, p.z];
                StorageSpec { name, world: iso(xyz, rpy), text: format!("{} in world", pose_text(xyz, rpy)), holds }
            }
            None => StorageSpec {
                name,
                world: iso([300.0, 0.0, 100.0], rpy),
                text: format!("{} in world", pose_text([300.0, 0.0, 100.0], rpy)),
                holds,
            },
        }
    }

    pub(super) fn header(&self) -> String {
        let mut text = String::from("use std::labware::microplate_96\n");
        let arms: Vec<&str> = self.cell.arm_models.iter().copied().collect();
        let _ = writeln!(text, "use std::arms::{{{}}}", arms.join(", "));
        if self.cell.base.is_some() {
            text.push_str("use std::bases::mir250\n");
        }
        if !self.cell.instruments.is_empty() {
            let instruments: Vec<&str> = self.cell.instruments.iter().copied().collect();
            let _ = writeln!(text, "use std::instruments::{{{}}}", instruments.join(", "));
        }
        let _ = write!(text, "\nlab cell{} {{\n{}}}\n\n", self.seed % 1000, self.cell.lab_text);
        text
    }

    // --- reach, as the generator sees it ---------------------------------------------------------

    /// Whether an arm reaches a world point comfortably.
    pub(super) fn reaches(&self, arm: &ArmSpec, p: &Point3<f64>) -> bool {
        (arm.world_from_base.inverse() * p).coords.norm() <= MARGIN * arm.reach
    }

    /// Whether an arm can pick or place at a world pose: it and the approach above it in reach,
    /// and level for a 4-axis arm.
    pub(super) fn can_handle(&self, arm: &ArmSpec, target: &Isometry3<f64>) -> bool {
        let p = Point3::from(target.translation.vector);
        let above = p + Vector3::new(0.0, 0.0, APPROACH);
        self.reaches(arm, &p) && self.reaches(arm, &above) && (!arm.four_axis || tilt(&target.rotation) < 1e-6)
    }

    /// Whether an arm can look at a station's marker from above with its camera.
    pub(super) fn can_see(&self, arm: &ArmSpec, station: &StationSpec) -> bool {
        let Some(marker) = station.world_from_marker() else { return arm.camera.is_some() };
        let above = Point3::from(marker.translation.vector) + Vector3::new(0.0, 0.0, VIEW);
        arm.camera.is_some() && self.reaches(arm, &above) && (!arm.four_axis || arm.camera_down)
    }

    /// Whether an arm's probe reaches every start and end of a station's touches.
    pub(super) fn can_touch(&self, arm: &ArmSpec, station: &StationSpec) -> bool {
        let (Some(layout), Some(marker)) = (station.touch, station.world_from_marker()) else { return false };
        arm.probe
            && layout.faces().iter().zip(Layout::NORMALS).all(|(face, n)| {
                face.iter().all(|p| {
                    let n = Vector3::from(n);
                    let p = Vector3::from(*p);
                    [p + n * 15.0, p - n * 15.0].iter().all(|q| self.reaches(arm, &(marker * Point3::from(*q))))
                })
            })
    }
}
