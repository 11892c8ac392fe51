//! A run on a real cell: the devices of a cell file connected, surveyed and made ready, and the
//! plan run against them.
//!
//! Every device the cell file marks `simulated` is the simulated lab's, as in a dry-run; every
//! other is its real driver, behind the limiter (with the cell file's narrowed limits) for an
//! arm, and followed by the simulated world ([`labflow_drivers::sim::shadow`]) so the simulated
//! devices beside it see what it did. What a real device says is the run's answer.
//!
//! The order is fixed: [`Cell::connect`] (everything, or nothing moves), [`Cell::survey`] (what
//! each real device is doing and what making it ready will do, moving nothing), the caller's
//! confirmation, [`Cell::prepare`] (power on, release brakes, activate grippers), then
//! [`Cell::run`]. During the run a watchdog asks every real device how it is, every
//! [`HEARTBEAT`]; one that does not answer stops the run and every device. A real device's lost
//! connection is never retried ([`DriverError::Lost`]).

use crate::exec::{Cancel, ExecOptions, Executor, RunReport};
use async_trait::async_trait;
use labflow_check::model::Lab;
use labflow_check::plan::Plan;
use labflow_drivers::cellfile::{CellFile, Driver, GripperDriver};
use labflow_drivers::error::DriverError;
use labflow_drivers::gofa::GofaArm;
use labflow_drivers::limiter::Limits;
use labflow_drivers::mg400::robot_mode as mg400_mode;
use labflow_drivers::mg400::Mg400Arm;
use labflow_drivers::mir::{state as mir_state, MirBase};
use labflow_drivers::onrobot::OnRobotGripper;
use labflow_drivers::operator::{Operator, OperatorInstrument};
use labflow_drivers::robotiq::{Activation, RobotiqGripper};
use labflow_drivers::sim::{SimConfig, SimLab, SimReport};
use labflow_drivers::traits::{Arm, BasePose, Camera, Gripper, Instrument, MobileBase, Pose, TouchProbe, Vision};
use labflow_drivers::units::{Millimetres, MillimetresPerSecond, Newtons};
use labflow_drivers::ur::sim::{robot_mode, runtime_state, safety_mode};
use labflow_drivers::ur::UrArm;
use labflow_drivers::vacuum::{DigitalOutputVacuum, SerialVacuum};
use labflow_drivers::Devices;
use nalgebra::{Point3, Unit, Vector3};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// How often the watchdog asks each real device how it is during a run.
pub const HEARTBEAT: Duration = Duration::from_millis(500);

/// A cell's devices, connected.
pub struct Cell {
    sim: SimLab,
    real: Vec<Real>,
    /// The cameras the cell file gives a real driver, until [`Cell::drive_camera`] is given
    /// each: this crate opens no camera (OpenCV is the caller's).
    cameras: Vec<String>,
}

/// One real device and its driver.
struct Real {
    /// The lab's name of the device (for a gripper, its arm's).
    device: String,
    address: String,
    driver: RealDriver,
}

#[derive(Clone)]
enum RealDriver {
    Ur(Arc<UrArm>),
    Mg400(Arc<Mg400Arm>),
    Gofa(Arc<GofaArm>),
    Mir(Arc<MirBase>),
    Robotiq(Arc<RobotiqGripper>),
    OnRobot(Arc<OnRobotGripper>),
    SerialVacuum(Arc<SerialVacuum>),
    /// A vacuum on a real arm's output: nothing of its own to ask.
    Output,
    /// A person at the terminal.
    Operator,
    /// A camera the caller opened: `usb`, `folder` or `video`, and what it said of its frames.
    Camera {
        driver: &'static str,
        state: String,
    },
}

impl RealDriver {
    fn name(&self) -> &'static str {
        match self {
            RealDriver::Ur(_) => "ur",
            RealDriver::Mg400(_) => "mg400",
            RealDriver::Gofa(_) => "gofa",
            RealDriver::Mir(_) => "mir",
            RealDriver::Robotiq(_) => "robotiq",
            RealDriver::OnRobot(_) => "onrobot",
            RealDriver::SerialVacuum(_) => "serial-vacuum",
            RealDriver::Output => "output",
            RealDriver::Operator => "operator",
            RealDriver::Camera { driver, .. } => driver,
        }
    }

    fn is_arm(&self) -> bool {
        matches!(self, RealDriver::Ur(_) | RealDriver::Mg400(_) | RealDriver::Gofa(_))
    }

    /// What the watchdog asks: a question the device answers at once, or the state its stream
    /// last brought (whose own timeout makes a silent stream an error here).
    async fn heartbeat(&self) -> Result<(), DriverError> {
        match self {
            RealDriver::Ur(arm) => arm.state().map(|_| ()),
            RealDriver::Mg400(arm) => arm.state().map(|_| ()),
            // One request on the session; it runs beside a motion's polling.
            RealDriver::Gofa(arm) => arm.opmode().await.map(|_| ()),
            RealDriver::Mir(base) => base.status().await.map(|_| ()),
            // One short exchange; the gripper's calls run one at a time, so this waits for a
            // move in progress (bounded by the driver's own timeouts).
            RealDriver::Robotiq(gripper) => gripper.status().await.map(|_| ()),
            RealDriver::OnRobot(gripper) => gripper.status().await.map(|_| ()),
            RealDriver::SerialVacuum(vacuum) => vacuum.status().await.map(|_| ()),
            // A capture would take a frame a folder or a video keeps for the run.
            RealDriver::Output | RealDriver::Operator | RealDriver::Camera { .. } => Ok(()),
        }
    }
}

/// What a real device is doing before the run, and what making it ready will do.
#[derive(Clone, Debug, PartialEq)]
pub struct Readiness {
    /// `r1`, or `r1's gripper`.
    pub device: String,
    /// `ur`, `robotiq`.
    pub driver: &'static str,
    pub address: String,
    /// Its state, in words.
    pub state: String,
    /// What [`Cell::prepare`] will do to it (power on, release the brakes, activate), each of
    /// which may move it.
    pub will: Vec<String>,
    /// Why it cannot run now (not in remote control, a protective stop, a fault), if it cannot:
    /// a person must act first.
    pub blocked: Option<String>,
}

/// A run on a real cell, as it went.
#[derive(Clone, Debug)]
pub struct CellRun {
    pub run: RunReport,
    /// What the simulated world saw: the placements, picks and sorting of the devices it
    /// simulated, and where it followed the real ones.
    pub world: SimReport,
}

impl Cell {
    /// Connects to every real device of the cell file and builds the simulated lab for the
    /// rest; each real arm behind its model's limits narrowed by the cell file's. Nothing moves.
    /// Every device that cannot be reached is reported, not the first only.
    pub async fn connect(lab: &Lab, file: &CellFile, sim: SimConfig) -> Result<Cell, Vec<(String, DriverError)>> {
        Cell::connect_with(lab, file, sim, Arc::new(Operator::terminal())).await
    }

    /// [`Cell::connect`], with the stations a person runs asking `operator` instead of the
    /// terminal.
    pub async fn connect_with(
        lab: &Lab,
        file: &CellFile,
        sim: SimConfig,
        operator: Arc<Operator>,
    ) -> Result<Cell, Vec<(String, DriverError)>> {
        let mut lab_sim = SimLab::new(lab, sim);
        let replay = Arc::new(ReplaySwitch::default());
        lab_sim.devices.replay = Some(replay.clone());
        let mut real = Vec::new();
        let mut failures = Vec::new();
        let cameras = file.devices.iter().filter(|d| matches!(d.driver, Driver::Camera(_))).map(|d| d.name.clone()).collect();
        for device in &file.devices {
            if let (Driver::Operator, Some(station)) = (&device.driver, lab.station(&device.name)) {
                let actions = station.actions.iter().map(|a| a.name.clone()).collect();
                let person = OperatorInstrument { station: device.name.clone(), actions, operator: operator.clone() };
                let person = Live { device: device.name.clone(), inner: Arc::new(person), replay: replay.clone() };
                lab_sim.drive_instrument(&device.name, Arc::new(person));
                real.push(Real { device: device.name.clone(), address: "the terminal".into(), driver: RealDriver::Operator });
                continue;
            }
            if let (Driver::Mir(config), true) = (&device.driver, lab.bases.iter().any(|b| b.name == device.name)) {
                let connected = match MirBase::new(config.clone()) {
                    // Ask it something now: a base that cannot be reached, or refuses the
                    // credentials, stops the run before anything moves.
                    Ok(base) => base.status().await.map(|_| Arc::new(base)),
                    Err(e) => Err(e),
                };
                match connected {
                    Ok(base) => {
                        lab_sim.drive_base(
                            &device.name,
                            Arc::new(Live { device: device.name.clone(), inner: base.clone(), replay: replay.clone() }),
                        );
                        real.push(Real { device: device.name.clone(), address: config.base_url.clone(), driver: RealDriver::Mir(base) });
                    }
                    Err(e) => failures.push((device.name.clone(), e)),
                }
                continue;
            }
            let Some(model) = lab.arm(&device.name) else {
                continue;
            };
            let limits = device.limits.apply(Limits::from_model(model));
            // The real arm, behind its limits, for a vacuum on its outputs too.
            let mut arm: Option<Arc<dyn Arm>> = None;
            match &device.driver {
                Driver::Ur(config) => match UrArm::connect(config.clone()).await {
                    Ok(ur) => {
                        let ur = Arc::new(ur);
                        let live: Arc<dyn Arm> = Arc::new(Live { device: device.name.clone(), inner: ur.clone(), replay: replay.clone() });
                        lab_sim.drive_arm(&device.name, live.clone(), limits.clone());
                        arm = Some(live);
                        let address = config.addrs.dashboard.ip().to_string();
                        real.push(Real { device: device.name.clone(), address, driver: RealDriver::Ur(ur) });
                    }
                    Err(e) => failures.push((device.name.clone(), e)),
                },
                Driver::Mg400(config) => match Mg400Arm::connect(config.clone()).await {
                    Ok(mg) => {
                        let mg = Arc::new(mg);
                        let live: Arc<dyn Arm> = Arc::new(Live { device: device.name.clone(), inner: mg.clone(), replay: replay.clone() });
                        lab_sim.drive_arm(&device.name, live.clone(), limits.clone());
                        arm = Some(live);
                        let address = config.addrs.dashboard.ip().to_string();
                        real.push(Real { device: device.name.clone(), address, driver: RealDriver::Mg400(mg) });
                    }
                    Err(e) => failures.push((device.name.clone(), e)),
                },
                Driver::Gofa { config, .. } => {
                    // The driver connects at its first request: ask it something now.
                    let connected = match GofaArm::new(config.clone()) {
                        Ok(gofa) => gofa.state().await.map(|_| Arc::new(gofa)),
                        Err(e) => Err(e),
                    };
                    match connected {
                        Ok(gofa) => {
                            let live = Arc::new(Live { device: device.name.clone(), inner: gofa.clone(), replay: replay.clone() });
                            lab_sim.drive_arm(&device.name, live.clone(), limits.clone());
                            if matches!(model.tool, Some(labflow_check::model::Tool::Probe { .. })) {
                                lab_sim.drive_probe(&device.name, live.clone(), live.clone(), limits.clone());
                            }
                            arm = Some(live);
                            real.push(Real {
                                device: device.name.clone(),
                                address: config.base_url.clone(),
                                driver: RealDriver::Gofa(gofa),
                            });
                        }
                        Err(e) => failures.push((device.name.clone(), e)),
                    }
                }
                Driver::Simulated | Driver::Operator | Driver::Mir(_) | Driver::Camera(_) => {}
            }
            type Connected = Result<(Arc<dyn Gripper>, RealDriver), DriverError>;
            let gripper: Option<(String, String, Connected)> = match &device.gripper {
                None | Some(GripperDriver::Simulated) => None,
                Some(GripperDriver::Robotiq(config)) => {
                    let gripper = Arc::new(RobotiqGripper::new(config.clone()));
                    // The driver connects on first use: ask it something now, so that a gripper
                    // that cannot be reached stops the run before anything moves.
                    let asked = gripper.status().await.map(|_| (gripper.clone() as Arc<dyn Gripper>, RealDriver::Robotiq(gripper)));
                    Some((config.name.clone(), config.address.clone(), asked))
                }
                Some(GripperDriver::OnRobot(config)) => {
                    let gripper = Arc::new(OnRobotGripper::new(config.clone()));
                    let asked = gripper.status().await.map(|_| (gripper.clone() as Arc<dyn Gripper>, RealDriver::OnRobot(gripper)));
                    Some((config.name.clone(), config.address.to_string(), asked))
                }
                Some(GripperDriver::SerialVacuum(config)) => {
                    let opened = SerialVacuum::open(config.clone()).await.map(|v| {
                        let v = Arc::new(v);
                        (v.clone() as Arc<dyn Gripper>, RealDriver::SerialVacuum(v))
                    });
                    Some((config.name.clone(), config.path.clone(), opened))
                }
                // Its arm's output: through the arm's driver (an arm the file leaves simulated
                // cannot have one, the cell file says so).
                Some(GripperDriver::Output { index }) => arm.clone().map(|arm| {
                    let name = format!("{}'s vacuum", device.name);
                    let vacuum: Arc<dyn Gripper> = Arc::new(DigitalOutputVacuum::new(name.clone(), arm, *index));
                    (name, format!("digital output {index}"), Ok((vacuum, RealDriver::Output)))
                }),
            };
            match gripper {
                Some((name, address, Ok((gripper, driver)))) => {
                    lab_sim.drive_gripper(&device.name, Arc::new(Live { device: name.clone(), inner: gripper, replay: replay.clone() }));
                    real.push(Real { device: name, address, driver });
                }
                Some((name, _, Err(e))) => failures.push((name, e)),
                None => {}
            }
        }
        if failures.is_empty() {
            Ok(Cell { sim: lab_sim, real, cameras })
        } else {
            Err(failures)
        }
    }

    /// Camera `name` of the cell file, opened by the caller (`labflow run` opens it with
    /// OpenCV): its frames, and the detection that reads them, replace the simulated camera's.
    /// Every camera the cell file gives a real driver must be given before [`Cell::prepare`].
    pub fn drive_camera(
        &mut self,
        name: &str,
        driver: &'static str,
        address: String,
        state: String,
        camera: Arc<dyn Camera>,
        vision: Arc<dyn Vision>,
    ) {
        self.cameras.retain(|c| c != name);
        self.sim.devices.cameras.insert(name.to_string(), camera);
        self.sim.devices.vision.insert(name.to_string(), vision);
        self.real.push(Real { device: name.to_string(), address, driver: RealDriver::Camera { driver, state } });
    }

    /// The names of the real devices, in the cell file's order.
    pub fn real_devices(&self) -> Vec<String> {
        self.real.iter().map(|r| r.device.clone()).collect()
    }

    /// The devices a run uses.
    pub fn devices(&self) -> &Devices {
        &self.sim.devices
    }

    /// The limits a real arm's commands pass through (its model's, narrowed by the cell file);
    /// `None` for what is not a real arm.
    pub fn limits(&self, device: &str) -> Option<Limits> {
        let real = self.real.iter().any(|r| r.device == device && r.driver.is_arm());
        real.then(|| self.sim.devices.arm(device).ok().map(|a| a.limits().clone())).flatten()
    }

    /// Where the run publishes the id of the step it started last.
    pub fn progress(&self) -> Arc<std::sync::atomic::AtomicU32> {
        self.sim.step_started.clone()
    }

    /// What each real device is doing, and what making it ready will do. Moves nothing.
    pub async fn survey(&self) -> Vec<Readiness> {
        let mut out = Vec::new();
        for camera in &self.cameras {
            out.push(Readiness {
                device: camera.clone(),
                driver: "camera",
                address: String::new(),
                state: "not opened".into(),
                will: Vec::new(),
                blocked: Some("the cell file gives it a real driver, and no camera was opened for it".into()),
            });
        }
        for real in &self.real {
            let mut readiness = Readiness {
                device: real.device.clone(),
                driver: real.driver.name(),
                address: real.address.clone(),
                state: String::new(),
                will: Vec::new(),
                blocked: None,
            };
            match &real.driver {
                RealDriver::Ur(arm) => survey_ur(&mut readiness, arm).await,
                RealDriver::Mg400(arm) => survey_mg400(&mut readiness, arm).await,
                RealDriver::Gofa(arm) => survey_gofa(&mut readiness, arm).await,
                RealDriver::Mir(base) => match base.status().await {
                    Ok(status) => {
                        readiness.state = status.to_string();
                        match status.state_id {
                            mir_state::READY => {}
                            mir_state::PAUSE => readiness.will.push("set it Ready (it drives only when sent)".into()),
                            mir_state::EMERGENCY_STOP => readiness.blocked = Some("its emergency stop is pressed".into()),
                            mir_state::ERROR => readiness.blocked = Some("it is in its error state: clear it in the MiR interface".into()),
                            mir_state::EXECUTING => readiness.blocked = Some("it is executing a mission: let it finish or pause it".into()),
                            other => readiness.blocked = Some(format!("state {other}: not one a run can start from")),
                        }
                    }
                    Err(e) => {
                        readiness.state = "unknown".into();
                        readiness.blocked = Some(e.to_string());
                    }
                },
                RealDriver::Robotiq(gripper) => survey_robotiq(&mut readiness, gripper).await,
                RealDriver::OnRobot(gripper) => match gripper.status().await {
                    Ok(status) => {
                        readiness.state = status.to_string();
                        if status.safety_error == Some(true) {
                            readiness.blocked = Some("the gripper reports a safety error: clear it on the Compute Box".into());
                        }
                    }
                    Err(e) => readiness.blocked = Some(e.to_string()),
                },
                RealDriver::SerialVacuum(vacuum) => match vacuum.status().await {
                    Ok(status) => readiness.state = format!("{status:?}"),
                    Err(e) => readiness.blocked = Some(e.to_string()),
                },
                RealDriver::Output => readiness.state = "switched by its arm's output; confirms no grip".into(),
                RealDriver::Operator => readiness.state = "run by a person: the terminal asks for each action".into(),
                RealDriver::Camera { state, .. } => readiness.state = state.clone(),
            }
            out.push(readiness);
        }
        out
    }

    /// Makes every real device ready to run, as [`Cell::survey`] said: powers arms on and
    /// releases their brakes, activates grippers. Refuses (moving nothing) while any device is
    /// blocked.
    pub async fn prepare(&self) -> Result<(), (String, DriverError)> {
        for readiness in self.survey().await {
            if let Some(why) = readiness.blocked {
                return Err((readiness.device.clone(), DriverError::Fault { device: readiness.device, message: why }));
            }
        }
        for real in &self.real {
            let result = match &real.driver {
                RealDriver::Ur(arm) => arm.power_up().await,
                RealDriver::Mg400(arm) => match arm.robot_mode().await {
                    Ok(mg400_mode::ENABLED) => Ok(()),
                    Ok(_) => arm.enable().await,
                    Err(e) => Err(e),
                },
                RealDriver::Gofa(arm) => arm.prepare().await,
                RealDriver::Mir(base) => base.ready().await.map(|_| ()),
                RealDriver::OnRobot(_)
                | RealDriver::SerialVacuum(_)
                | RealDriver::Output
                | RealDriver::Operator
                | RealDriver::Camera { .. } => Ok(()),
                RealDriver::Robotiq(gripper) => match gripper.status().await {
                    Ok(status) if status.activation == Activation::Active => Ok(()),
                    Ok(_) => gripper.activate().await,
                    Err(e) => Err(e),
                },
            };
            result.map_err(|e| (real.device.clone(), e))?;
        }
        Ok(())
    }

    /// Runs the plan on the cell. `options.cancel` stops it (Ctrl-C); the watchdog stops it too
    /// when a real device stops answering. A failure stops every device.
    pub async fn run(self, plan: &Plan, mut options: ExecOptions) -> CellRun {
        let cancel = options.cancel.get_or_insert_with(|| Arc::new(Cancel::new())).clone();
        options.real_devices = Some(self.real_devices());
        let watched: Vec<(String, RealDriver)> = self.real.iter().map(|r| (r.device.clone(), r.driver.clone())).collect();
        let watchdog = tokio::spawn(async move {
            let mut tick = tokio::time::interval(HEARTBEAT);
            loop {
                tick.tick().await;
                for (device, watched) in &watched {
                    if let Err(why) = watched.heartbeat().await {
                        cancel.cancel(format!("`{device}` stopped answering: {why}"));
                        return;
                    }
                }
            }
        });
        let executor = Executor::new(plan, &self.sim.devices, options).with_progress(self.sim.step_started.clone());
        let run = executor.run().await;
        watchdog.abort();
        CellRun { run, world: self.sim.report() }
    }
}

async fn survey_ur(readiness: &mut Readiness, arm: &UrArm) {
    let remote = arm.dashboard("is in remote control").await.map(|r| r.trim() == "true");
    let state = arm.state();
    match (&remote, &state) {
        (Err(e), _) | (_, Err(e)) => {
            readiness.state = "unknown".into();
            readiness.blocked = Some(e.to_string());
        }
        (Ok(remote), Ok(s)) => {
            let t = s.tcp.to_pose().translation.vector;
            readiness.state = format!(
                "robot mode {}, safety {}, {}, flange at ({:.1}, {:.1}, {:.1}) mm",
                match s.robot_mode {
                    robot_mode::POWER_OFF => "powered off",
                    robot_mode::IDLE => "idle (brakes on)",
                    robot_mode::RUNNING => "running",
                    _ => "other",
                },
                if s.safety_mode == safety_mode::NORMAL { "normal" } else { "STOPPED" },
                if *remote { "remote control" } else { "local control" },
                t.x,
                t.y,
                t.z
            );
            if !remote {
                readiness.blocked = Some("the teach pendant is in local control: switch it to remote control".into());
            } else if s.safety_mode != safety_mode::NORMAL {
                readiness.blocked = Some("a protective or emergency stop is active: clear it on the pendant".into());
            } else if s.runtime_state == runtime_state::PLAYING {
                readiness.blocked = Some("a program is running on the controller: stop it first".into());
            }
            match s.robot_mode {
                robot_mode::POWER_OFF => readiness.will.push("power on and release the brakes (the joints may jerk slightly)".into()),
                robot_mode::IDLE => readiness.will.push("release the brakes (the joints may jerk slightly)".into()),
                robot_mode::RUNNING => {}
                other if readiness.blocked.is_none() => {
                    readiness.blocked = Some(format!("robot mode {other}: not one a run can start from"))
                }
                _ => {}
            }
        }
    }
}

async fn survey_mg400(readiness: &mut Readiness, arm: &Mg400Arm) {
    match arm.fresh_state().await {
        Ok(state) => {
            readiness.state = state.to_string();
            match state.robot_mode {
                mg400_mode::ENABLED => {}
                mg400_mode::DISABLED => readiness.will.push("enable the arm (its brakes release)".into()),
                mg400_mode::ERROR => {
                    let codes = arm.error_ids().await.map(|c| format!("{c:?}")).unwrap_or_else(|e| e.to_string());
                    readiness.blocked = Some(format!("an alarm is active (codes {codes}): clear it on the controller"));
                }
                other => {
                    readiness.blocked = Some(format!("robot mode {other} ({}): not one a run can start from", mg400_mode::name(other)))
                }
            }
        }
        Err(e) => {
            readiness.state = "unknown".into();
            readiness.blocked = Some(e.to_string());
        }
    }
}

async fn survey_gofa(readiness: &mut Readiness, arm: &GofaArm) {
    match arm.state().await {
        Ok(state) => {
            readiness.state = state.to_string();
            if state.opmode != "AUTO" {
                readiness.blocked = Some(format!("the controller is in opmode {}: turn the key to AUTO", state.opmode));
            } else if matches!(state.ctrl_state.as_str(), "emergencystop" | "emergencystopreset" | "guardstop" | "sysfail") {
                readiness.blocked = Some(format!("the controller is in {}: clear it on the FlexPendant", state.ctrl_state));
            } else if state.ctrl_state != "motoron" {
                readiness.will.push("switch the motors on".into());
            }
            if state.execution != "running" {
                readiness.will.push("reset RAPID to main and start it (the LabflowServer module waits for commands)".into());
            }
        }
        Err(e) => {
            readiness.state = "unknown".into();
            readiness.blocked = Some(e.to_string());
        }
    }
}

async fn survey_robotiq(readiness: &mut Readiness, gripper: &RobotiqGripper) {
    match gripper.status().await {
        Ok(status) => {
            readiness.state = status.to_string();
            if status.fault.is_fault() {
                readiness.blocked = Some(format!("the gripper reports {}", status.fault));
            } else if status.activation != Activation::Active {
                readiness.will.push("activate (the fingers open and close their full stroke)".into());
            }
        }
        Err(e) => {
            readiness.state = "unknown".into();
            readiness.blocked = Some(e.to_string());
        }
    }
}

/// The real devices replaying now (see [`labflow_drivers::traits::Replay`]): by the name of the
/// arm, base or station; an arm's gripper (`r1's gripper`) replays with its arm.
#[derive(Default)]
struct ReplaySwitch(Mutex<std::collections::BTreeSet<String>>);

impl labflow_drivers::traits::Replay for ReplaySwitch {
    fn replaying(&self, device: &str, on: bool) {
        let mut set = self.0.lock().unwrap_or_else(|p| p.into_inner());
        if on {
            set.insert(device.to_string());
        } else {
            set.remove(device);
        }
    }
}

/// A real device in a run: its lost connection is [`DriverError::Lost`], never retried. While
/// it replays, it sends nothing: a command succeeds at once, and it cannot say where it is (so
/// the world that follows it goes to the command's target).
struct Live<T: ?Sized> {
    device: String,
    inner: Arc<T>,
    replay: Arc<ReplaySwitch>,
}

impl<T: ?Sized> Live<T> {
    fn replaying(&self) -> bool {
        let set = self.replay.0.lock().unwrap_or_else(|p| p.into_inner());
        set.iter().any(|d| *d == self.device || self.device.strip_prefix(d.as_str()).is_some_and(|rest| rest.starts_with("'s ")))
    }

    fn not_now<V>(&self) -> Result<V, DriverError> {
        Err(DriverError::Unsupported { device: self.device.clone(), what: "reading it while a resume replays it".to_string() })
    }

    fn lost<V>(&self, result: Result<V, DriverError>) -> Result<V, DriverError> {
        result.map_err(|e| match e {
            DriverError::Unreachable { reason, .. } => DriverError::Lost { device: self.device.clone(), reason },
            other => other,
        })
    }
}

#[async_trait]
impl<T: Arm + ?Sized> Arm for Live<T> {
    async fn move_to(&self, target: &Pose, speed: MillimetresPerSecond) -> Result<(), DriverError> {
        if self.replaying() {
            return Ok(());
        }
        self.lost(self.inner.move_to(target, speed).await)
    }

    async fn move_joints(&self, joints: &[f64], speed_fraction: f64) -> Result<(), DriverError> {
        if self.replaying() {
            return Ok(());
        }
        self.lost(self.inner.move_joints(joints, speed_fraction).await)
    }

    async fn current_pose(&self) -> Result<Pose, DriverError> {
        if self.replaying() {
            return self.not_now();
        }
        self.lost(self.inner.current_pose().await)
    }

    async fn set_digital_output(&self, index: u32, on: bool) -> Result<(), DriverError> {
        if self.replaying() {
            return Ok(());
        }
        self.lost(self.inner.set_digital_output(index, on).await)
    }

    async fn stop(&self) -> Result<(), DriverError> {
        self.lost(self.inner.stop().await)
    }
}

#[async_trait]
impl<T: TouchProbe + ?Sized> TouchProbe for Live<T> {
    async fn guarded_move(
        &self,
        start: &Point3<f64>,
        direction: &Unit<Vector3<f64>>,
        travel: Millimetres,
        speed: MillimetresPerSecond,
        force: Newtons,
    ) -> Result<Point3<f64>, DriverError> {
        if self.replaying() {
            return self.not_now();
        }
        self.lost(self.inner.guarded_move(start, direction, travel, speed, force).await)
    }
}

#[async_trait]
impl<T: MobileBase + ?Sized> MobileBase for Live<T> {
    async fn navigate(&self, waypoint: &str) -> Result<(), DriverError> {
        if self.replaying() {
            return Ok(());
        }
        self.lost(self.inner.navigate(waypoint).await)
    }

    async fn dock(&self, marker: u32) -> Result<(), DriverError> {
        if self.replaying() {
            return Ok(());
        }
        self.lost(self.inner.dock(marker).await)
    }

    async fn current_pose(&self) -> Result<BasePose, DriverError> {
        if self.replaying() {
            return self.not_now();
        }
        self.lost(self.inner.current_pose().await)
    }

    async fn stop(&self) -> Result<(), DriverError> {
        self.lost(self.inner.stop().await)
    }
}

#[async_trait]
impl<T: Gripper + ?Sized> Gripper for Live<T> {
    async fn grip(&self) -> Result<(), DriverError> {
        if self.replaying() {
            return Ok(());
        }
        self.lost(self.inner.grip().await)
    }

    async fn release(&self) -> Result<(), DriverError> {
        if self.replaying() {
            return Ok(());
        }
        self.lost(self.inner.release().await)
    }

    async fn holding(&self) -> Result<bool, DriverError> {
        self.lost(self.inner.holding().await)
    }
}

#[async_trait]
impl<T: Instrument + ?Sized> Instrument for Live<T> {
    async fn action(&self, name: &str) -> Result<(), DriverError> {
        if self.replaying() {
            return Ok(());
        }
        self.inner.action(name).await
    }

    async fn stop(&self) -> Result<(), DriverError> {
        self.inner.stop().await
    }
}
