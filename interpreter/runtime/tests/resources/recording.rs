//! The recording devices: every simulated device wrapped in a recorder that notes each command
//! it gets (what of the cell it reads and changes) from inside the step that sent it.

use async_trait::async_trait;
use labflow_check::claims::Access;
use labflow_check::plan::{Plan, Resource, StationRef};
use labflow_drivers::error::DriverError;
use labflow_drivers::limiter::Limits;
use labflow_drivers::model::{Frame, Lab};
use labflow_drivers::sim::devices::{Shared, SimArm, SimProbe};
use labflow_drivers::sim::{Fault, SimConfig, SimLab};
use labflow_drivers::traits::{
    Arm, BasePose, Gripper, Instrument, MarkerDetection, MobileBase, Pose, QrDetection, TouchProbe, Trigger, Vision,
};
use labflow_drivers::units::{Millimetres, MillimetresPerSecond, Newtons};
use labflow_runtime::dryrun::{dry_run, DryRun, DryRunOptions, SimCustomizer};
use labflow_runtime::exec::trace::touch;
use nalgebra::{Point3, Unit, Vector3};
use std::sync::Arc;

/// What a device's own state depends on besides itself: whatever carries it. An arm on a mobile
/// base moves with the base; a camera on an arm's tool moves with the arm (and its base).
pub fn carriers(lab: &Lab, frame: Option<&Frame>) -> Vec<Resource> {
    match frame {
        Some(Frame::ArmTool(arm)) | Some(Frame::ArmBase(arm)) => {
            let mut out = vec![Resource::Arm(arm.clone())];
            out.extend(lab.base_of(arm).map(|b| Resource::Base(b.name.clone())));
            out
        }
        _ => Vec::new(),
    }
}

pub fn note(access: Access, resources: &[Resource]) {
    for r in resources {
        touch(access, || r.clone());
    }
}

/// The arm itself (written by every command, read by a pose query) and what carries it.
pub struct RecArm {
    inner: Arc<dyn Arm>,
    arm: RecArmInfo,
}

#[async_trait]
impl Arm for RecArm {
    async fn move_to(&self, target: &Pose, speed: MillimetresPerSecond) -> Result<(), DriverError> {
        self.arm.commanded();
        self.inner.move_to(target, speed).await
    }
    async fn move_joints(&self, joints: &[f64], speed_fraction: f64) -> Result<(), DriverError> {
        self.arm.commanded();
        self.inner.move_joints(joints, speed_fraction).await
    }
    async fn current_pose(&self) -> Result<Pose, DriverError> {
        note(Access::Read, std::slice::from_ref(&self.arm.me));
        self.inner.current_pose().await
    }
    async fn set_digital_output(&self, index: u32, on: bool) -> Result<(), DriverError> {
        self.arm.commanded();
        self.inner.set_digital_output(index, on).await
    }
    async fn stop(&self) -> Result<(), DriverError> {
        self.inner.stop().await
    }
}

/// A gripper is part of its arm. In the simulator a grip takes a part from a zone in the arm's
/// base frame, and a plate let go is taken by the station at whose nest it is let go.
pub struct RecGripper {
    inner: Arc<dyn Gripper>,
    /// The arm's name, as the world keeps where its last plate went.
    name: String,
    arm: RecArmInfo,
    zones: Vec<Resource>,
    world: Shared,
}

#[derive(Clone)]
pub struct RecArmInfo {
    me: Resource,
    carried_by: Vec<Resource>,
}

impl RecArmInfo {
    fn commanded(&self) {
        note(Access::Write, std::slice::from_ref(&self.me));
        note(Access::Read, &self.carried_by);
    }
}

impl RecGripper {
    /// The station whose nest took the plate this arm let go last, if any.
    fn placed_at(&self) -> Option<String> {
        self.world.lock().unwrap_or_else(|p| p.into_inner()).placed_at.get(&self.name).cloned().flatten()
    }
}

#[async_trait]
impl Gripper for RecGripper {
    async fn grip(&self) -> Result<(), DriverError> {
        self.arm.commanded();
        note(Access::Write, &self.zones);
        self.inner.grip().await
    }
    async fn release(&self) -> Result<(), DriverError> {
        self.arm.commanded();
        let result = self.inner.release().await;
        // The station whose nest took the plate now holds it.
        let stations: Vec<Resource> = self.placed_at().into_iter().map(|s| Resource::Station(StationRef::Name(s))).collect();
        note(Access::Write, &stations);
        result
    }
    async fn holding(&self) -> Result<bool, DriverError> {
        note(Access::Read, std::slice::from_ref(&self.arm.me));
        self.inner.holding().await
    }
}

pub struct RecProbe {
    inner: Arc<dyn TouchProbe>,
    arm: RecArmInfo,
}

#[async_trait]
impl TouchProbe for RecProbe {
    async fn guarded_move(
        &self,
        start: &Point3<f64>,
        direction: &Unit<Vector3<f64>>,
        travel: Millimetres,
        speed: MillimetresPerSecond,
        force: Newtons,
    ) -> Result<Point3<f64>, DriverError> {
        self.arm.commanded();
        self.inner.guarded_move(start, direction, travel, speed, force).await
    }
}

/// A camera is used by each detection; what it sees depends on where its carrier put it, and a
/// QR detection reads the parts on its zones.
pub struct RecVision {
    inner: Arc<dyn Vision>,
    me: Resource,
    carried_by: Vec<Resource>,
    zones: Vec<Resource>,
}

#[async_trait]
impl Vision for RecVision {
    async fn detect_markers(&self, dictionary: &str, size: Millimetres) -> Result<Vec<MarkerDetection>, DriverError> {
        note(Access::Write, std::slice::from_ref(&self.me));
        note(Access::Read, &self.carried_by);
        self.inner.detect_markers(dictionary, size).await
    }
    async fn detect_qr(&self) -> Result<Vec<QrDetection>, DriverError> {
        note(Access::Write, std::slice::from_ref(&self.me));
        note(Access::Read, &self.carried_by);
        note(Access::Read, &self.zones);
        self.inner.detect_qr().await
    }
}

pub struct RecBase {
    inner: Arc<dyn MobileBase>,
    me: Resource,
}

#[async_trait]
impl MobileBase for RecBase {
    async fn navigate(&self, waypoint: &str) -> Result<(), DriverError> {
        note(Access::Write, std::slice::from_ref(&self.me));
        self.inner.navigate(waypoint).await
    }
    async fn dock(&self, marker: u32) -> Result<(), DriverError> {
        note(Access::Write, std::slice::from_ref(&self.me));
        self.inner.dock(marker).await
    }
    async fn current_pose(&self) -> Result<BasePose, DriverError> {
        note(Access::Read, std::slice::from_ref(&self.me));
        self.inner.current_pose().await
    }
    async fn stop(&self) -> Result<(), DriverError> {
        self.inner.stop().await
    }
}

pub struct RecInstrument {
    inner: Arc<dyn Instrument>,
    me: Resource,
}

#[async_trait]
impl Instrument for RecInstrument {
    async fn action(&self, name: &str) -> Result<(), DriverError> {
        note(Access::Write, std::slice::from_ref(&self.me));
        self.inner.action(name).await
    }
    async fn stop(&self) -> Result<(), DriverError> {
        self.inner.stop().await
    }
}

/// A press moves the scanner (the person puts it on the next target).
pub struct RecTrigger {
    inner: Arc<dyn Trigger>,
    me: Vec<Resource>,
}

#[async_trait]
impl Trigger for RecTrigger {
    async fn wait(&self) -> Result<(), DriverError> {
        note(Access::Write, &self.me);
        self.inner.wait().await
    }
}

/// Wraps every device of the simulated lab in its recorder.
pub fn recorders(lab: &Lab) -> SimCustomizer {
    let lab = lab.clone();
    SimCustomizer(Arc::new(move |sim: &mut SimLab| {
        for arm in &lab.arms {
            let info = RecArmInfo {
                me: Resource::Arm(arm.name.clone()),
                carried_by: lab.base_of(&arm.name).map(|b| Resource::Base(b.name.clone())).into_iter().collect(),
            };
            let inner = Arc::new(SimArm { name: arm.name.clone(), world: sim.world.clone() });
            sim.devices.add_arm(&arm.name, Arc::new(RecArm { inner, arm: info.clone() }), Limits::from_model(arm));
            if let Some(labflow_drivers::model::Tool::Probe { tip, noise, .. }) = &arm.tool {
                let inner = Arc::new(SimProbe { arm: arm.name.clone(), tip_radius: *tip / 2.0, noise: *noise, world: sim.world.clone() });
                sim.devices.add_probe(&arm.name, Arc::new(RecProbe { inner, arm: info.clone() }), Limits::from_model(arm));
            }
            if let Some(inner) = sim.devices.grippers.get(&arm.name).cloned() {
                let zones = lab
                    .zones
                    .iter()
                    .filter(|z| z.frame == Frame::ArmBase(arm.name.clone()))
                    .map(|z| Resource::Zone(z.name.clone()))
                    .collect();
                let world = sim.world.clone();
                sim.devices
                    .grippers
                    .insert(arm.name.clone(), Arc::new(RecGripper { inner, name: arm.name.clone(), arm: info, zones, world }));
            }
        }
        for camera in &lab.cameras {
            if let Some(inner) = sim.devices.vision.get(&camera.name).cloned() {
                let zones = lab.zones.iter().filter(|z| z.camera == camera.name).map(|z| Resource::Zone(z.name.clone())).collect();
                let rec =
                    RecVision { inner, me: Resource::Camera(camera.name.clone()), carried_by: carriers(&lab, camera.on.as_ref()), zones };
                sim.devices.vision.insert(camera.name.clone(), Arc::new(rec));
            }
        }
        for (name, inner) in sim.devices.bases.clone() {
            sim.devices.bases.insert(name.clone(), Arc::new(RecBase { inner, me: Resource::Base(name) }));
        }
        for (name, inner) in sim.devices.instruments.clone() {
            let me = Resource::Station(StationRef::Name(name.clone()));
            sim.devices.instruments.insert(name, Arc::new(RecInstrument { inner, me }));
        }
        for (name, inner) in sim.devices.triggers.clone() {
            let me = lab.scanner(&name).map(|s| vec![Resource::Scanner(s.name.clone())]).unwrap_or_default();
            sim.devices.triggers.insert(name, Arc::new(RecTrigger { inner, me }));
        }
    }))
}

/// A dry-run with every step's touches recorded.
pub fn traced_run(plan: &Plan, seed: u64, faults: Vec<Fault>) -> DryRun {
    let mut options = DryRunOptions { sim: SimConfig { seed, faults, ..SimConfig::default() }, ..DryRunOptions::default() };
    options.exec.trace = true;
    options.customize = Some(recorders(&plan.lab));
    dry_run(plan, &options)
}
