//! The units of work over the cell: an arm's move to a pose, a pick and its place, grip and
//! release, driving and localizing a station, a station's cycle, `for` over stations, a QR scan.

use super::{mm, pose_text, tilt, ArmSpec, BaseAt, Gen, StationSpec, StorageSpec, DYNAMIC};
use labflow_cell::pose::{rotation_from_rpy, rpy_of};
use labflow_cell::units::Degrees;
use nalgebra::{Isometry3, Point3, Vector3};

impl Gen {
    /// A target pose for an arm's move: in `world`, its base, another arm's base or tool.
    pub(super) fn world_move(&mut self) {
        let Some(arm) = self.rng.pick(&self.cell.arms).cloned() else { return };
        let speed = match self.rng.below(5) {
            0 => " speed 100 mm/s".to_string(),
            1 => " speed 25 cm/s".to_string(),
            _ => String::new(),
        };
        let speed = if self.mistake() { [" speed 5 m/s", " speed 5 s", " speed 0 mm/s"][self.rng.below(3)].to_string() } else { speed };
        let level = [0.0, 0.0, *self.rng.pick(&[0.0, 90.0, -45.0]).unwrap_or(&0.0)];
        let tilted = [180.0, 0.0, 0.0];
        let rpy = if arm.four_axis || self.rng.chance(0.5) { level } else { tilted };
        let rpy = if arm.four_axis && self.mistake() { tilted } else { rpy };
        let choice = self.rng.below(6);
        let choice = if choice == 5 && self.cell.storage.is_empty() { 0 } else { choice };
        match choice {
            0 | 1 => {
                // In world, in reach (or far out of it, as a mistake).
                let p = if self.mistake() {
                    self.point_near(&arm, 1.3, 1.6, (0.0, 100.0))
                } else {
                    self.point_near(&arm, 0.3, 0.8, (0.0, 200.0))
                };
                self.step(format!("move {} to {} in world{speed}", arm.name, pose_text([p.x, p.y, p.z], rpy)));
            }
            2 => {
                let d = self.rng.whole(0.3 * arm.reach, 0.8 * arm.reach);
                let a = self.rng.whole(-90.0, 90.0).to_radians();
                let local = [(d * a.cos()).round(), (d * a.sin()).round(), self.rng.whole(0.0, 200.0)];
                self.step(format!("move {} to {} in {}.base{speed}", arm.name, pose_text(local, rpy), arm.name));
            }
            3 => {
                // In another arm's base frame: a world point expressed there.
                let Some(other) = self.rng.pick(&self.cell.arms).cloned() else { return };
                let p = self.point_near(&arm, 0.3, 0.8, (0.0, 200.0));
                let local = other.world_from_base.inverse() * p;
                let r = rotation_from_rpy(Degrees::new(rpy[0]), Degrees::new(0.0), Degrees::new(rpy[2] - other.yaw));
                let (roll, _, yaw) = rpy_of(&r);
                let local_rpy = [roll.get().round(), 0.0, yaw.get().round()];
                self.step(format!(
                    "move {} to {} in {}.base{speed}",
                    arm.name,
                    pose_text([local.x.round(), local.y.round(), local.z.round()], local_rpy),
                    other.name
                ));
            }
            5 => {
                // Above a storage, along its own axes (down its z when it is turned over).
                let Some(storage) = self.rng.pick(&self.cell.storage).cloned() else { return };
                let up = if tilt(&storage.world.rotation) > 90.0 { -60.0 } else { 60.0 };
                let target = storage.world * Isometry3::translation(0.0, 0.0, up);
                let ok = self.reaches(&arm, &Point3::from(target.translation.vector)) && (!arm.four_axis || tilt(&target.rotation) < 1e-6);
                if ok || self.rng.chance(0.1) {
                    self.step(format!("move {} to {}.at + offset(z: {}){speed}", arm.name, storage.name, mm(up)));
                }
            }
            _ => {
                // Relative to an arm's tool: where that is, only the run knows.
                let Some(other) = self.rng.pick(&self.cell.arms).cloned() else { return };
                let offset = [0.0, 0.0, self.rng.whole(-40.0, 40.0)];
                let frame = if other.camera.is_some() && self.rng.chance(0.3) {
                    other.camera.clone().unwrap_or_default()
                } else {
                    format!("{}.tool", other.name)
                };
                self.step(format!("move {} to {} in {frame}{speed}  {DYNAMIC}", arm.name, pose_text(offset, [0.0; 3])));
            }
        }
    }

    /// Drives to a station (when the cell has a base) and localizes it, if it is not already
    /// fresh. Returns whether the station's frames are known afterwards.
    pub(super) fn reach_station(&mut self, station: &StationSpec) -> bool {
        let needs_drive = self.cell.base.is_some() && station.dock.is_some();
        let docked = match &self.model.base {
            BaseAt::Dock(d) => Some(d) == station.dock.as_ref(),
            _ => false,
        };
        if self.model.fresh.contains(&station.name) && (docked || !needs_drive) {
            return true;
        }
        if self.mistake() {
            // Used without a (fresh) localization.
            return true;
        }
        if needs_drive && (!docked || self.rng.chance(0.2)) && !self.mistake() {
            let h = self.handler();
            self.line(format!("goto {}{h}", station.name));
            self.model.base = BaseAt::Dock(station.dock.clone().unwrap_or_default());
            self.model.fresh.clear();
        } else if self.cell.base.is_some() && station.dock.is_none() && self.mistake() {
            self.line(format!("goto {}", station.name));
        }
        let Some(strategy) = self.strategy(station) else { return false };
        let h = self.handler();
        let dynamic = if station.at.is_none() { format!("  {DYNAMIC}") } else { String::new() };
        self.line(format!("localize {} using {strategy}{h}{dynamic}", station.name));
        self.model.fresh.insert(station.name.clone());
        true
    }

    /// A localization strategy the station and the cell allow, with its arm: `cv with r1`.
    pub(super) fn strategy(&mut self, station: &StationSpec) -> Option<String> {
        let careful = !self.rng.chance(0.1);
        let arms = self.cell.arms.clone();
        let seeing: Vec<&ArmSpec> = arms.iter().filter(|a| if careful { self.can_see(a, station) } else { a.camera.is_some() }).collect();
        let touching: Vec<&ArmSpec> = arms.iter().filter(|a| if careful { self.can_touch(a, station) } else { a.probe }).collect();
        let mut options: Vec<String> = Vec::new();
        let vl = self.cell.base.is_some() && station.vl.is_some() && station.at.is_some() && station.dock.is_some();
        if vl {
            options.push("vl".to_string());
        }
        if station.marker.is_some() {
            for a in &seeing {
                options.push(format!("cv with {}", a.name));
                if station.touch.is_some() && touching.iter().any(|t| t.name == a.name) {
                    options.push(format!("cv + touch with {}", a.name));
                }
            }
        }
        if vl && station.touch.is_some() {
            for a in &touching {
                options.push(format!("vl + touch with {}", a.name));
            }
        }
        if self.mistake() {
            let any = self.rng.pick(&arms).map(|a| a.name.clone()).unwrap_or_default();
            return Some(format!("{}{any}", ["touch with ", "cv + vl with ", "cv with ", "vl + touch with "][self.rng.below(4)]));
        }
        self.rng.pick(&options).cloned()
    }

    /// Arms that can pick and place at a world pose.
    pub(super) fn handlers(&self, target: &Isometry3<f64>) -> Vec<ArmSpec> {
        self.cell.arms.iter().filter(|a| a.gripper.is_some() && self.can_handle(a, target)).cloned().collect()
    }

    /// Where an item can be picked from: a storage the arm reaches, else a grip where it is.
    pub(super) fn source_for(&mut self, arm: &ArmSpec) -> Option<StorageSpec> {
        let storage: Vec<StorageSpec> = self.cell.storage.iter().filter(|s| self.can_handle(arm, &s.world)).cloned().collect();
        self.rng.pick(&storage).cloned()
    }

    /// Takes an item into an empty gripper: from storage, or a grip where the arm is.
    pub(super) fn take(&mut self, arm: &ArmSpec, item: &str) {
        let mistake = self.mistake();
        let labware = if mistake && self.rng.chance(0.3) { "microplate_1536" } else { "microplate_96" };
        let h = self.handler();
        match self.source_for(arm) {
            Some(storage) => self.line(format!("pick {item}: {labware} from {} with {}{h}", storage.name, arm.name)),
            None => self.line(format!("grip {item}: {labware} with {}{h}", arm.name)),
        }
        if mistake && self.rng.chance(0.5) {
            // Into a full gripper.
            self.line(format!(
                "pick other{}: microplate_96 from {} with {}",
                self.next_item,
                self.cell.storage.first().map_or("rack1", |s| s.name.as_str()),
                arm.name
            ));
        }
        self.model.holds.insert(arm.name.clone(), Some(item.to_string()));
    }

    /// Puts an item back: into storage, or releases it where the arm is.
    pub(super) fn put_back(&mut self, arm: &ArmSpec, item: &str) {
        let named = if self.mistake() { "ghost".to_string() } else { item.to_string() };
        match self.source_for(arm) {
            Some(storage) => self.line(format!("place {named} at {} with {}", storage.name, arm.name)),
            None => self.line(format!("release {named} with {}", arm.name)),
        }
        if self.mistake() {
            // Again, from an empty gripper.
            self.line(format!("release with {}", arm.name));
        }
        self.model.holds.insert(arm.name.clone(), None);
    }

    /// Pick an item, do something else, put it down.
    pub(super) fn transfer(&mut self, depth: usize) {
        let arms: Vec<ArmSpec> =
            self.cell.arms.iter().filter(|a| a.gripper.is_some() && self.model.holds.get(&a.name) == Some(&None)).cloned().collect();
        let Some(arm) = self.rng.pick(&arms).cloned() else { return self.misc() };
        let item = self.item_name();
        self.take(&arm, &item);
        if self.rng.chance(0.5) && self.budget > 0 {
            self.unit(depth + 1);
        }
        // Down at a world pose in reach, or back.
        if self.rng.chance(0.3) {
            let p = self.point_near(&arm, 0.35, 0.75, (0.0, 150.0));
            let rpy = if arm.four_axis { [0.0; 3] } else { [180.0, 0.0, 0.0] };
            self.next_var += 1;
            let v = self.next_var;
            self.line(format!("let spot{v} = {} in world", pose_text([p.x, p.y, p.z], rpy)));
            let named = if self.mistake() { "ghost".to_string() } else { item.clone() };
            self.line(format!("place {named} at spot{v} with {}", arm.name));
            self.model.holds.insert(arm.name.clone(), None);
        } else if self.model.holds.get(&arm.name) == Some(&Some(item.clone())) {
            self.put_back(&arm, &item);
        }
    }

    /// Grip and release without moving: a named or unnamed item.
    pub(super) fn grip_release(&mut self) {
        let arms: Vec<ArmSpec> =
            self.cell.arms.iter().filter(|a| a.gripper.is_some() && self.model.holds.get(&a.name) == Some(&None)).cloned().collect();
        let Some(arm) = self.rng.pick(&arms).cloned() else { return self.misc() };
        if self.rng.chance(0.5) {
            let item = self.item_name();
            self.line(format!("grip {item} with {}", arm.name));
            let named = if self.mistake() { "other" } else { item.as_str() };
            self.line(format!("release {named} with {}", arm.name));
        } else {
            self.line(format!("grip with {}", arm.name));
            self.line(format!("release with {}", arm.name));
        }
    }

    /// Moves an arm in a station's frames: drive and localize first.
    pub(super) fn station_move(&mut self) {
        let Some(station) = self.rng.pick(&self.cell.stations).cloned() else { return self.misc() };
        let Some(arm) = self.rng.pick(&self.cell.arms).cloned() else { return };
        if !self.reach_station(&station) {
            return;
        }
        let dynamic = if station.at.is_none() { format!("  {DYNAMIC}") } else { String::new() };
        let frame = if self.rng.chance(0.7) { "inst" } else { "marker" };
        // 60 mm above the handover (or the instrument frame's origin), in that frame.
        let handover = station.handover.unwrap_or_else(Isometry3::identity);
        let corner = station.touch.map(|l| l.corner()).unwrap_or_else(Vector3::zeros);
        let in_frame = match frame {
            "inst" => handover,
            _ => Isometry3::translation(corner.x, corner.y, corner.z) * handover,
        };
        let in_frame = Isometry3::translation(0.0, 0.0, 60.0) * in_frame;
        let frame_world = match frame {
            "inst" => station.at,
            _ => station.world_from_marker(),
        };
        let world = frame_world.map(|f| f * in_frame);
        let ok =
            world.is_none_or(|w| self.reaches(&arm, &Point3::from(w.translation.vector)) && (!arm.four_axis || tilt(&w.rotation) < 1e-6));
        if !ok && !self.rng.chance(0.1) {
            return;
        }
        let t = in_frame.translation.vector;
        let (roll, pitch, yaw) = rpy_of(&in_frame.rotation);
        let xyz = [t.x.round(), t.y.round(), t.z.round()];
        let rpy = [roll.get().round(), pitch.get().round(), yaw.get().round()];
        let h = self.handler();
        self.step(format!("move {} to {} in {}.{frame}{h}{dynamic}", arm.name, pose_text(xyz, rpy), station.name));
    }

    /// One station's cycle with an item: receive, place, run, give, pick, as its actions allow.
    pub(super) fn station_cycle(&mut self, station: &str, roles: [bool; 3], extra: bool, arm: &ArmSpec, item: &str, dynamic: &str) {
        let [receive, run, give] = roles;
        let skip = |g: &mut Gen| g.mistake();
        if receive && !skip(self) {
            self.line(format!("{station}.receive"));
        }
        let target = match self.rng.below(4) {
            0 => station.to_string(),
            1 => format!("{station}.handover + offset(z: 2 mm)"),
            _ => format!("{station}.handover"),
        };
        let h = self.handler();
        let named = if self.mistake() { "ghost" } else { item };
        self.line(format!("place {named} at {target} with {}{h}{dynamic}", arm.name));
        if extra && self.rng.chance(0.5) {
            self.line(format!("{station}.wash"));
        }
        if run && !skip(self) {
            let h = if self.rng.chance(0.3) { " on failure retry 1" } else { "" };
            self.line(format!("{station}.run{h}"));
        }
        if self.mistake() {
            self.line(format!("{station}.run"));
        }
        if give && !skip(self) {
            self.line(format!("{station}.give"));
        }
        let h = self.handler();
        self.line(format!("pick {item} from {station}.handover with {}{h}{dynamic}", arm.name));
    }

    /// A station visited with an item: drive, localize, then its cycle.
    pub(super) fn cycle(&mut self) {
        let stations: Vec<StationSpec> = self.cell.stations.iter().filter(|s| s.handover.is_some()).cloned().collect();
        let Some(station) = self.rng.pick(&stations).cloned() else { return self.misc() };
        let candidates: Vec<ArmSpec> = match station.world_handover() {
            Some(h) => self.handlers(&h),
            None => self.cell.arms.iter().filter(|a| a.gripper.is_some()).cloned().collect(),
        };
        let free: Vec<ArmSpec> = candidates.into_iter().filter(|a| self.model.holds.get(&a.name) == Some(&None)).collect();
        let Some(arm) = self.rng.pick(&free).cloned() else { return self.misc() };
        let item = self.item_name();
        self.take(&arm, &item);
        if !self.reach_station(&station) {
            self.put_back(&arm, &item);
            return;
        }
        let dynamic = if station.at.is_none() { format!("  {DYNAMIC}") } else { String::new() };
        self.station_cycle(&station.name, station.roles, station.extra.is_some(), &arm, &item, &dynamic);
        // The base may have to drive back to the storage's side: storage rides on the base.
        self.put_back(&arm, &item);
    }

    /// `for s in [stations] { ... }` over stations alike enough for one body.
    pub(super) fn for_stations(&mut self) {
        let first = self.rng.pick(&self.cell.stations).cloned();
        let Some(first) = first else { return self.misc() };
        let same: Vec<StationSpec> = self
            .cell
            .stations
            .iter()
            .filter(|s| {
                s.roles == first.roles
                    && s.handover.is_some() == first.handover.is_some()
                    && s.dock.is_some() == first.dock.is_some()
                    && s.marker.is_some() == first.marker.is_some()
            })
            .cloned()
            .collect();
        let mut list: Vec<StationSpec> = same.into_iter().filter(|_| self.rng.chance(0.7)).collect();
        if list.is_empty() {
            list.push(first.clone());
        }
        let names: Vec<String> = list.iter().map(|s| s.name.clone()).collect();
        // A strategy every listed station allows, with an arm that can see (and touch) them all.
        let arms = self.cell.arms.clone();
        let mut strategies = Vec::new();
        if list.iter().all(|s| s.marker.is_some()) {
            for a in &arms {
                if list.iter().all(|s| self.can_see(a, s)) {
                    strategies.push(format!("cv with {}", a.name));
                    if list.iter().all(|s| self.can_touch(a, s)) {
                        strategies.push(format!("cv + touch with {}", a.name));
                    }
                }
            }
        }
        if self.cell.base.is_some() && list.iter().all(|s| s.vl.is_some() && s.at.is_some() && s.dock.is_some()) {
            strategies.push("vl".to_string());
        }
        let Some(strategy) = self.rng.pick(&strategies).cloned() else { return self.misc() };
        let dynamic = if list.iter().any(|s| s.at.is_none()) { format!("  {DYNAMIC}") } else { String::new() };
        // An arm that reaches every handover.
        let handler: Option<ArmSpec> = if first.handover.is_some() {
            let ok: Vec<ArmSpec> = arms
                .iter()
                .filter(|a| {
                    a.gripper.is_some()
                        && self.model.holds.get(&a.name) == Some(&None)
                        && list.iter().all(|s| s.world_handover().is_none_or(|h| self.can_handle(a, &h)))
                })
                .cloned()
                .collect();
            self.rng.pick(&ok).cloned()
        } else {
            None
        };
        let item = handler.as_ref().map(|_| self.item_name());
        if let (Some(arm), Some(item)) = (&handler, &item) {
            self.take(arm, item);
        }
        self.open(format!("for s in [{}]", names.join(", ")));
        if self.cell.base.is_some() && first.dock.is_some() {
            let h = self.handler();
            self.line(format!("goto s{h}"));
        }
        let h = self.handler();
        self.line(format!("localize s using {strategy}{h}{dynamic}"));
        match (&handler, &item) {
            (Some(arm), Some(item)) => {
                let arm = arm.clone();
                let item = item.clone();
                self.station_cycle("s", first.roles, false, &arm, &item, &dynamic);
            }
            _ => self.line("log \"localized\", s"),
        }
        self.close("");
        self.model.base = BaseAt::Unknown;
        self.model.fresh.clear();
        if let (Some(arm), Some(item)) = (&handler, &item) {
            let arm = arm.clone();
            self.put_back(&arm, item);
        }
    }

    /// Scans a zone and sorts what it finds.
    pub(super) fn scan(&mut self) {
        let Some(zone) = self.rng.pick(&self.cell.zones).cloned() else { return self.misc() };
        if self.model.holds.get(&zone.arm) != Some(&None) {
            return self.misc();
        }
        self.next_var += 1;
        let v = self.next_var;
        self.line(format!("let found{v} = scan qr on {} with {} on failure retry 1", zone.name, zone.camera));
        self.open(format!("for part in found{v}"));
        self.line(format!("pick part from part.pose with {} on failure retry 1  {DYNAMIC}", zone.arm));
        let label =
            if zone.labels.len() == 3 || self.rng.chance(0.7) { "part.label".to_string() } else { format!("\"{}\"", zone.labels[0]) };
        self.line(format!("place part at {}[{label}] with {}", zone.bins, zone.arm));
        self.close("");
    }
}
