//! The cell file (`cell.toml`): which driver drives each device of a lab, where it is, and the
//! limits a run narrows the arm models' to. Read and checked against the lab before anything
//! connects; every problem is reported with its line and column, all of them at once.
//!
//! ```toml
//! [devices.r1]                  # a device of the lab, by its name
//! driver = "ur"                 # ur | mg400 | gofa | mir | operator | simulated
//! address = "192.168.0.10"
//! register = 24                 # the output integer register the driver owns (24 to 47)
//! limits = { max_speed_mm_s = 250, max_force_n = 20 }
//! gripper = { driver = "robotiq", address = "192.168.0.10" }   # on the UR's URCap socket
//!
//! [devices.sealer]
//! driver = "simulated"          # any device may be simulated, so a real arm can run
//!                               # against simulated instruments
//! ```
//!
//! A GoFa names its controller's certificate and where its password is (never the password):
//!
//! ```toml
//! [devices.r1]
//! driver = "gofa"
//! address = "192.168.125.1"
//! password_env = "GOFA_PASSWORD"   # or password_file = "gofa.password" (its first line)
//! certificate = "gofa.pem"         # the controller's self-signed certificate, pinned
//! ```
//!
//! A camera is a V4L2 device or stored frames:
//!
//! ```toml
//! [devices.wrist]
//! driver = "usb"                   # or "folder" / "video" with `path = "frames"`, `at_end = "loop"`
//! device = "/dev/video0"
//! ```
//!
//! Relative paths are the cell file's folder's ([`read_with`]).
//!
//! Ports default to the controllers' own (29999, 30004, 30002 for a UR; 63352 for the Robotiq
//! socket; 443 for a GoFa, 80 for a MiR) and can be given (`ports = { dashboard = 29999, rtde = 30004, primary = 30002 }`,
//! `port = 63352`): the protocol simulators of `labflow simulate` listen where a cell file says.

use crate::gofa::GofaConfig;
use crate::limiter::{Limits, WorkBox};
use crate::mg400::{Mg400Addrs, Mg400Config};
use crate::mir::MirConfig;
use crate::model::{Gripper as GripperModel, Lab, Tool};
use crate::onrobot::{Model as OnRobotModel, OnRobotConfig};
use crate::robotiq::RobotiqConfig;
use crate::units::Millimetres;
use crate::units::{MillimetresPerSecond, Newtons};
use crate::ur::{UrAddrs, UrConfig};
use crate::vacuum::SerialVacuumConfig;
use serde::Deserialize;
use std::collections::BTreeMap;
use std::fmt;
use std::net::{IpAddr, SocketAddr};
use std::path::{Path, PathBuf};
use toml::Spanned;

/// A problem of a cell file, where it is.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CellFileError {
    pub message: String,
    /// One-based.
    pub line: usize,
    /// One-based, in characters.
    pub column: usize,
}

impl fmt::Display for CellFileError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}: {}", self.line, self.column, self.message)
    }
}

/// What drives one device.
#[derive(Clone, Debug)]
pub enum Driver {
    Ur(UrConfig),
    Mg400(Mg400Config),
    Mir(MirConfig),
    /// An ABB GoFa on OmniCore, over RWS 2.0 with the LabflowServer RAPID module; it drives the
    /// arm's touch probe too. `certificate` is where the controller's certificate is (its PEM
    /// is in `config.certificate` once read).
    Gofa {
        config: GofaConfig,
        certificate: PathBuf,
    },
    /// A real camera: a V4L2 device, or stored frames (`usb`, `folder`, `video`).
    Camera(CameraSource),
    /// A station whose actions a person runs when the terminal asks (`operator`).
    Operator,
    /// The device is the simulated lab's, as in a dry-run.
    Simulated,
}

/// Where a real camera's frames come from. The frames' size is the lab's `resolution`, which
/// the camera's calibration is for.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum CameraSource {
    /// A V4L2 device (`/dev/video0`, or its index `0`).
    Usb { device: String },
    /// The images of a folder, in natural name order.
    Folder { path: PathBuf, repeat: bool },
    /// The frames of a video file.
    Video { path: PathBuf, repeat: bool },
}

impl CameraSource {
    /// `usb`, `folder` or `video`.
    pub fn driver(&self) -> &'static str {
        match self {
            CameraSource::Usb { .. } => "usb",
            CameraSource::Folder { .. } => "folder",
            CameraSource::Video { .. } => "video",
        }
    }

    /// The device or the path, for people.
    pub fn address(&self) -> String {
        match self {
            CameraSource::Usb { device } => device.clone(),
            CameraSource::Folder { path, .. } | CameraSource::Video { path, .. } => path.display().to_string(),
        }
    }
}

/// An arm's gripper, when a driver of its own drives it.
#[derive(Clone, Debug)]
pub enum GripperDriver {
    Robotiq(RobotiqConfig),
    OnRobot(OnRobotConfig),
    /// A vacuum switched by a microcontroller on a serial port (`vacuum`).
    SerialVacuum(SerialVacuumConfig),
    /// A vacuum on one of the arm's own digital outputs (the lab's `vacuum { output: N }`).
    Output {
        index: u32,
    },
    Simulated,
}

/// Limits a run narrows an arm model's to (never widens).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RunLimits {
    pub max_speed: Option<MillimetresPerSecond>,
    pub max_force: Option<Newtons>,
    /// Every target of the arm (and both ends of every probe move) inside this box.
    pub work_box: Option<WorkBox>,
}

impl RunLimits {
    /// An arm model's limits, narrowed by these.
    pub fn apply(&self, mut limits: Limits) -> Limits {
        if let Some(speed) = self.max_speed {
            limits.max_speed = limits.max_speed.min(speed);
        }
        if let Some(force) = self.max_force {
            limits.max_force = limits.max_force.min(force);
        }
        if self.work_box.is_some() {
            limits.work_box = self.work_box;
        }
        limits
    }
}

/// One device of the lab and what drives it.
#[derive(Clone, Debug)]
pub struct CellDevice {
    pub name: String,
    pub driver: Driver,
    pub gripper: Option<GripperDriver>,
    pub limits: RunLimits,
}

/// A cell file, checked against its lab.
#[derive(Clone, Debug)]
pub struct CellFile {
    pub devices: Vec<CellDevice>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Raw {
    #[serde(default)]
    devices: BTreeMap<Spanned<String>, Spanned<RawDevice>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawDevice {
    driver: Spanned<String>,
    address: Option<Spanned<String>>,
    /// A MiR's HTTP port (80), a GoFa's HTTPS port (443).
    port: Option<u16>,
    /// A MiR's or a GoFa's user, and where its password is: the name of an environment
    /// variable, or a file (its first line). Never the password itself.
    user: Option<Spanned<String>>,
    password_env: Option<Spanned<String>>,
    password_file: Option<Spanned<String>>,
    ports: Option<Spanned<RawPorts>>,
    register: Option<Spanned<i64>>,
    /// A GoFa controller's self-signed certificate (PEM), the only one the driver trusts.
    certificate: Option<Spanned<String>>,
    /// A USB camera's V4L2 device.
    device: Option<Spanned<String>>,
    /// A folder of frames or a video file.
    path: Option<Spanned<String>>,
    /// What a camera of stored frames does after the last: `stop` (the default) or `loop`.
    at_end: Option<Spanned<String>>,
    limits: Option<Spanned<RawLimits>>,
    gripper: Option<Spanned<RawGripper>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPorts {
    dashboard: Option<u16>,
    rtde: Option<u16>,
    primary: Option<u16>,
    motion: Option<u16>,
    feedback: Option<u16>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLimits {
    max_speed_mm_s: Option<Spanned<f64>>,
    max_force_n: Option<Spanned<f64>>,
    work_box: Option<Spanned<RawBox>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBox {
    min_mm: [f64; 3],
    max_mm: [f64; 3],
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawGripper {
    driver: Spanned<String>,
    address: Option<Spanned<String>>,
    port: Option<u16>,
    /// An OnRobot gripper's model: `rg2` or `2fg7`.
    model: Option<Spanned<String>>,
    /// A serial vacuum board's port (`/dev/ttyACM0`).
    path: Option<Spanned<String>>,
}

/// The drivers a cell file may name, with the devices each drives.
pub const CELL_DRIVERS: [(&str, &str); 13] = [
    ("ur", "Universal Robots e-Series arms"),
    ("mg400", "Dobot MG400 arms"),
    ("gofa", "ABB GoFa arms on OmniCore (RWS 2.0), with their touch probe"),
    ("mir", "MiR mobile bases (REST API 2.0.0)"),
    ("robotiq", "Robotiq 2F-85 grippers (an arm's `gripper`)"),
    ("onrobot", "OnRobot RG2 and 2FG7 grippers through the Compute Box (an arm's `gripper`)"),
    ("serial-vacuum", "a vacuum switched by a serial board (an arm's `gripper`)"),
    ("output", "a vacuum on the arm's digital output the lab gives (an arm's `gripper`)"),
    ("usb", "USB (V4L2) cameras, through OpenCV"),
    ("folder", "a camera that reads a folder of images, in name order"),
    ("video", "a camera that reads a video file"),
    ("operator", "a station whose actions a person runs when asked"),
    ("simulated", "any device"),
];

/// The gripper drivers, as a sentence.
const GRIPPER_DRIVERS: &str = "`robotiq`, `onrobot`, `serial-vacuum`, `output` and `simulated`";

struct Errors<'t> {
    text: &'t str,
    list: Vec<CellFileError>,
}

impl Errors<'_> {
    fn at(&mut self, offset: usize, message: impl Into<String>) {
        let before = self.text.get(..offset.min(self.text.len())).unwrap_or("");
        let line = before.matches('\n').count() + 1;
        let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
        self.list.push(CellFileError { message: message.into(), line, column });
    }
}

/// How a cell file is read.
#[derive(Clone, Debug)]
pub struct ReadOptions {
    /// What the file's relative paths (password files, certificates) are relative to: the cell
    /// file's folder.
    pub dir: PathBuf,
    /// Whether a certificate the file names must exist already: for a run and `devices`, yes;
    /// `labflow simulate` makes it.
    pub need_certificates: bool,
}

impl Default for ReadOptions {
    fn default() -> ReadOptions {
        ReadOptions { dir: PathBuf::new(), need_certificates: true }
    }
}

/// Reads a cell file and checks it against the lab: every device it names is the lab's, every
/// device of the lab (arms, bases, cameras, stations) has an entry, each driver drives that kind
/// of device, and every address and limit is one. Relative paths are the working folder's.
pub fn read(text: &str, lab: &Lab) -> Result<CellFile, Vec<CellFileError>> {
    read_with(text, lab, &ReadOptions::default())
}

/// [`read`], with its paths relative to `options.dir`.
pub fn read_with(text: &str, lab: &Lab, options: &ReadOptions) -> Result<CellFile, Vec<CellFileError>> {
    let mut errors = Errors { text, list: Vec::new() };
    let raw: Raw = match toml::from_str(text) {
        Ok(raw) => raw,
        Err(e) => {
            let offset = e.span().map_or(0, |s| s.start);
            errors.at(offset, e.message().to_string());
            return Err(errors.list);
        }
    };
    let arms: Vec<&str> = lab.arms.iter().map(|a| a.name.as_str()).collect();
    let others: Vec<(&str, &str)> = lab
        .bases
        .iter()
        .map(|b| (b.name.as_str(), "base"))
        .chain(lab.cameras.iter().map(|c| (c.name.as_str(), "camera")))
        .chain(lab.stations.iter().map(|s| (s.name.as_str(), "station")))
        .collect();
    let mut devices = Vec::new();
    for (name, entry) in &raw.devices {
        let at = name.span().start;
        let name = name.get_ref();
        let kind = if arms.contains(&name.as_str()) {
            "arm"
        } else if let Some((_, kind)) = others.iter().find(|(n, _)| n == name) {
            kind
        } else {
            let all: Vec<&str> = arms.iter().copied().chain(others.iter().map(|(n, _)| *n)).collect();
            let near = all.iter().map(|n| (strsim::levenshtein(n, name), n)).min().filter(|(d, _)| *d <= 2).map(|(_, n)| n);
            let hint = match near {
                Some(n) => format!("; did you mean `{n}`?"),
                None => format!("; its devices are {}", all.iter().map(|n| format!("`{n}`")).collect::<Vec<_>>().join(", ")),
            };
            errors.at(at, format!("the lab has no device `{name}`{hint}"));
            continue;
        };
        let entry = entry.get_ref();
        let address = |errors: &mut Errors, address: &Option<Spanned<String>>, at: usize| -> Option<IpAddr> {
            match address {
                None => {
                    errors.at(at, format!("`{name}` needs an `address` (the controller's IP address)"));
                    None
                }
                Some(a) => match a.get_ref().parse::<IpAddr>() {
                    Ok(ip) => Some(ip),
                    Err(_) => {
                        errors.at(a.span().start, format!("`{}` is not an IP address", a.get_ref()));
                        None
                    }
                },
            }
        };
        let driver_at = entry.driver.span().start;
        let driver = match (entry.driver.get_ref().as_str(), kind) {
            ("simulated", _) => Some(Driver::Simulated),
            ("operator", "station") => Some(Driver::Operator),
            ("operator", kind) => {
                errors.at(driver_at, format!("the driver `operator` runs a station's actions, and `{name}` is {}", article(kind)));
                None
            }
            ("ur", "arm") => address(&mut errors, &entry.address, driver_at).and_then(|ip| {
                let mut addrs = UrAddrs::standard(ip);
                if let Some(ports) = &entry.ports {
                    let p = ports.get_ref();
                    if p.motion.is_some() || p.feedback.is_some() {
                        errors.at(ports.span().start, "a UR's ports are `dashboard`, `rtde` and `primary`");
                    }
                    addrs.dashboard.set_port(p.dashboard.unwrap_or(29999));
                    addrs.rtde.set_port(p.rtde.unwrap_or(30004));
                    addrs.primary.set_port(p.primary.unwrap_or(30002));
                }
                let mut config = UrConfig::new(name.clone(), addrs);
                if let Some(register) = &entry.register {
                    match usize::try_from(*register.get_ref()) {
                        Ok(r) if (24..48).contains(&r) => config.register = r,
                        _ => {
                            errors.at(
                                register.span().start,
                                format!("register {} is not one of 24 to 47 (an enabled fieldbus holds 0 to 23)", register.get_ref()),
                            );
                            return None;
                        }
                    }
                }
                Some(Driver::Ur(config))
            }),
            ("mg400", "arm") => address(&mut errors, &entry.address, driver_at).map(|ip| {
                let mut addrs = Mg400Addrs::standard(ip);
                if let Some(ports) = &entry.ports {
                    let p = ports.get_ref();
                    if p.rtde.is_some() || p.primary.is_some() {
                        errors.at(ports.span().start, "an MG400's ports are `dashboard`, `motion` and `feedback`");
                    }
                    addrs.dashboard.set_port(p.dashboard.unwrap_or(29999));
                    addrs.motion.set_port(p.motion.unwrap_or(30003));
                    addrs.feedback.set_port(p.feedback.unwrap_or(30004));
                }
                if let Some(register) = &entry.register {
                    errors.at(register.span().start, "`register` is a UR's; the MG400 reports a motion's end by `Sync()`");
                }
                Driver::Mg400(Mg400Config::new(name.clone(), addrs))
            }),
            ("mir", "base") => {
                let ip = address(&mut errors, &entry.address, driver_at);
                let user = entry.user.as_ref().map_or_else(|| "distributor".to_string(), |u| u.get_ref().clone());
                let password = password(&mut errors, entry, name, driver_at, "MIR_PASSWORD", &options.dir);
                match (ip, password) {
                    (Some(ip), Some(password)) => {
                        let host = SocketAddr::new(ip, entry.port.unwrap_or(80)).to_string();
                        Some(Driver::Mir(MirConfig::new(name, &host, &user, &password)))
                    }
                    _ => None,
                }
            }
            ("gofa", "arm") => {
                let ip = address(&mut errors, &entry.address, driver_at);
                let password = password(&mut errors, entry, name, driver_at, "GOFA_PASSWORD", &options.dir);
                if entry.ports.is_some() || entry.register.is_some() {
                    errors.at(
                        driver_at,
                        "a GoFa has one HTTPS `port` (443) and no `ports` or `register`: its RAPID server answers in `nDone`",
                    );
                }
                let certificate = match &entry.certificate {
                    None => {
                        errors.at(
                            driver_at,
                            format!("`{name}` needs its controller's `certificate` (a PEM file; the driver trusts that one only)"),
                        );
                        None
                    }
                    Some(path) => {
                        let file = options.dir.join(path.get_ref());
                        match std::fs::read_to_string(&file) {
                            Ok(pem) if pem.contains("-----BEGIN CERTIFICATE-----") => Some((file, pem)),
                            Ok(_) => {
                                errors.at(path.span().start, format!("`{}` holds no PEM certificate", path.get_ref()));
                                None
                            }
                            Err(_) if !options.need_certificates => Some((file, String::new())),
                            Err(e) => {
                                errors.at(path.span().start, format!("cannot read the certificate `{}`: {e}", path.get_ref()));
                                None
                            }
                        }
                    }
                };
                match (ip, password, certificate) {
                    (Some(ip), Some(password), Some((file, pem))) => {
                        let host = match entry.port {
                            None | Some(443) => ip_host(ip),
                            Some(port) => SocketAddr::new(ip, port).to_string(),
                        };
                        let mut config = GofaConfig::new(name, &host, &password, &pem);
                        if let Some(user) = &entry.user {
                            config.user = user.get_ref().clone();
                        }
                        Some(Driver::Gofa { config, certificate: file })
                    }
                    _ => None,
                }
            }
            ("usb", "camera") => match &entry.device {
                Some(device) => Some(Driver::Camera(CameraSource::Usb { device: device.get_ref().clone() })),
                None => {
                    errors.at(driver_at, format!("`{name}` needs its `device` (`/dev/video0`, or its index `0`)"));
                    None
                }
            },
            (driver @ ("folder" | "video"), "camera") => {
                let repeat = match entry.at_end.as_ref().map(|a| (a.get_ref().as_str(), a.span().start)) {
                    None | Some(("stop", _)) => Some(false),
                    Some(("loop", _)) => Some(true),
                    Some((other, at)) => {
                        errors.at(at, format!("`at_end` is `stop` or `loop`, not `{other}`"));
                        None
                    }
                };
                let path = match &entry.path {
                    Some(path) => Some(options.dir.join(path.get_ref())),
                    None => {
                        let what = if driver == "folder" { "the folder of its images" } else { "its video file" };
                        errors.at(driver_at, format!("`{name}` needs its `path` ({what})"));
                        None
                    }
                };
                match (path, repeat) {
                    (Some(path), Some(repeat)) if driver == "folder" => Some(Driver::Camera(CameraSource::Folder { path, repeat })),
                    (Some(path), Some(repeat)) => Some(Driver::Camera(CameraSource::Video { path, repeat })),
                    _ => None,
                }
            }
            (driver @ ("usb" | "folder" | "video"), kind) => {
                errors.at(driver_at, format!("the driver `{driver}` drives cameras, and `{name}` is {}", article(kind)));
                None
            }
            ("mir", kind) => {
                errors.at(driver_at, format!("the driver `mir` drives mobile bases, and `{name}` is {}", article(kind)));
                None
            }
            (driver @ ("ur" | "mg400" | "gofa"), kind) => {
                errors.at(driver_at, format!("the driver `{driver}` drives arms, and `{name}` is {}", article(kind)));
                None
            }
            (driver @ ("robotiq" | "onrobot" | "serial-vacuum" | "output"), _) => {
                errors.at(
                    driver_at,
                    format!("the driver `{driver}` drives grippers: give it as `{name}`'s `gripper = {{ driver = \"{driver}\", ... }}`"),
                );
                None
            }
            (other, _) => {
                let known: Vec<String> = CELL_DRIVERS.iter().map(|(n, what)| format!("`{n}` ({what})")).collect();
                errors.at(driver_at, format!("no driver `{other}`; the drivers are {}", known.join(", ")));
                None
            }
        };
        if kind == "arm" && entry.certificate.is_some() && entry.driver.get_ref() != "gofa" {
            errors.at(at, format!("`certificate` is a GoFa controller's, and `{name}` is not driven by `gofa`"));
        }
        if kind != "camera" {
            for (field, present) in [("device", entry.device.is_some()), ("path", entry.path.is_some()), ("at_end", entry.at_end.is_some())]
            {
                if present {
                    errors.at(at, format!("`{field}` is a camera's, and `{name}` is {}", article(kind)));
                }
            }
        }
        if kind != "arm" {
            for (field, present) in [
                ("certificate", entry.certificate.is_some()),
                ("ports", entry.ports.is_some()),
                ("register", entry.register.is_some()),
                ("limits", entry.limits.is_some()),
                ("gripper", entry.gripper.is_some()),
            ] {
                if present {
                    errors.at(at, format!("`{field}` is an arm's, and `{name}` is {}", article(kind)));
                }
            }
        }
        let mut limits = RunLimits::default();
        if let (Some(raw_limits), Some(arm)) = (&entry.limits, lab.arm(name)) {
            let l = raw_limits.get_ref();
            limits.max_speed =
                narrowed(&mut errors, &l.max_speed_mm_s, "max_speed_mm_s", arm.max_speed.get(), "mm/s").map(MillimetresPerSecond::new);
            limits.max_force = narrowed(&mut errors, &l.max_force_n, "max_force_n", arm.max_force.get(), "N").map(Newtons::new);
            if let Some(raw_box) = &l.work_box {
                let b = raw_box.get_ref();
                let finite = b.min_mm.iter().chain(&b.max_mm).all(|v| v.is_finite());
                if finite && (0..3).all(|i| b.min_mm[i] < b.max_mm[i]) {
                    limits.work_box = Some(WorkBox { min: b.min_mm.map(Millimetres::new), max: b.max_mm.map(Millimetres::new) });
                } else {
                    errors.at(
                        raw_box.span().start,
                        "a `work_box` is `{ min_mm = [x, y, z], max_mm = [x, y, z] }` in the arm's base frame, each min below its max",
                    );
                }
            }
        }
        let mut gripper = None;
        if let (Some(raw_gripper), true) = (&entry.gripper, kind == "arm") {
            let g = raw_gripper.get_ref();
            if lab.arm(name).is_some_and(|a| a.gripper.is_none()) {
                errors.at(raw_gripper.span().start, format!("the lab gives `{name}` no gripper"));
            }
            let model = lab.arm(name).and_then(|a| a.gripper.clone());
            let driver_at = g.driver.span().start;
            gripper = match g.driver.get_ref().as_str() {
                "simulated" => Some(GripperDriver::Simulated),
                "robotiq" => address(&mut errors, &g.address, driver_at).map(|ip| {
                    let socket = SocketAddr::new(ip, g.port.unwrap_or(crate::robotiq::PORT));
                    GripperDriver::Robotiq(RobotiqConfig::new(&format!("{name}'s gripper"), &socket.to_string()))
                }),
                "onrobot" => {
                    let which = match g.model.as_ref().map(|m| (m.get_ref().to_ascii_lowercase(), m.span().start)) {
                        Some((m, _)) if m == "rg2" => Some(OnRobotModel::Rg2),
                        Some((m, _)) if m == "2fg7" => Some(OnRobotModel::TwoFg7),
                        Some((m, at)) => {
                            errors.at(at, format!("no OnRobot model `{m}`; the models are `rg2` and `2fg7`"));
                            None
                        }
                        None => {
                            errors.at(driver_at, "an OnRobot gripper needs its `model` (`rg2` or `2fg7`)");
                            None
                        }
                    };
                    let ip = address(&mut errors, &g.address, driver_at);
                    match (which, ip) {
                        (Some(which), Some(ip)) => {
                            let mut config = OnRobotConfig::new(&format!("{name}'s gripper"), ip, which);
                            config.address.set_port(g.port.unwrap_or(crate::onrobot::PORT));
                            Some(GripperDriver::OnRobot(config))
                        }
                        _ => None,
                    }
                }
                "serial-vacuum" => match &g.path {
                    Some(path) => {
                        Some(GripperDriver::SerialVacuum(SerialVacuumConfig::new(format!("{name}'s vacuum"), path.get_ref().clone())))
                    }
                    None => {
                        errors.at(driver_at, "a serial vacuum board needs its `path` (the serial port, `/dev/ttyACM0`)");
                        None
                    }
                },
                "output" => match model {
                    Some(GripperModel::Vacuum { output }) => Some(GripperDriver::Output { index: output }),
                    _ => {
                        errors.at(driver_at, format!("the driver `output` switches the vacuum on the output the lab gives, and the lab gives `{name}` no `vacuum {{ output: N }}`"));
                        None
                    }
                },
                other => {
                    errors.at(driver_at, format!("no gripper driver `{other}`; the gripper drivers are {GRIPPER_DRIVERS}"));
                    None
                }
            };
            if matches!(gripper, Some(GripperDriver::Output { .. }))
                && !matches!(driver, Some(Driver::Mg400(_) | Driver::Ur(_) | Driver::Gofa { .. }))
            {
                errors.at(driver_at, format!("the driver `output` switches one of a real arm's outputs, and `{name}` is simulated"));
            }
        }
        let real = matches!(driver, Some(Driver::Ur(_) | Driver::Mg400(_) | Driver::Gofa { .. }));
        if let (true, Some(arm)) = (real, lab.arm(name)) {
            if arm.gripper.is_some() && entry.gripper.is_none() {
                errors.at(
                    at,
                    format!(
                        "`{name}` is a real arm with a gripper: say what drives the gripper (`gripper = {{ driver = \"robotiq\", address = ... }}`, or `\"simulated\"`)"
                    ),
                );
            }
            if matches!(arm.tool, Some(Tool::Probe { .. })) && !matches!(driver, Some(Driver::Gofa { .. })) {
                errors.at(
                    driver_at,
                    format!("`{name}` carries a touch probe, which its driver does not drive (the `gofa` driver does): leave `{name}` simulated"),
                );
            }
        }
        if let Some(driver) = driver {
            devices.push(CellDevice { name: name.clone(), driver, gripper, limits });
        }
    }
    for name in arms.iter().copied().chain(others.iter().map(|(n, _)| *n)) {
        if !raw.devices.keys().any(|k| k.get_ref() == name) {
            errors.at(0, format!("the cell file says nothing of `{name}`: give it a driver (`[devices.{name}]`, `driver = \"simulated\"` to leave it simulated)"));
        }
    }
    if errors.list.is_empty() {
        Ok(CellFile { devices })
    } else {
        Err(errors.list)
    }
}

/// A MiR's or GoFa's password, from where the entry says (never the file itself).
fn password(errors: &mut Errors, entry: &RawDevice, name: &str, driver_at: usize, example: &str, dir: &Path) -> Option<String> {
    match (&entry.password_env, &entry.password_file) {
        (Some(var), None) => match std::env::var(var.get_ref()) {
            Ok(p) => Some(p),
            Err(_) => {
                errors.at(var.span().start, format!("the environment variable `{}` that `password_env` names is not set", var.get_ref()));
                None
            }
        },
        (None, Some(path)) => match std::fs::read_to_string(dir.join(path.get_ref())) {
            Ok(text) => Some(text.lines().next().unwrap_or("").to_string()),
            Err(e) => {
                errors.at(path.span().start, format!("cannot read the password file `{}`: {e}", path.get_ref()));
                None
            }
        },
        (Some(var), Some(_)) => {
            errors.at(var.span().start, "give the password in `password_env` or in `password_file`, not both");
            None
        }
        (None, None) => {
            errors.at(
                driver_at,
                format!("`{name}` needs its password: `password_env = \"{example}\"` (an environment variable) or `password_file = \"...\"`; never the password itself"),
            );
            None
        }
    }
}

/// An IP address as the host of a URL (an IPv6 address in brackets).
fn ip_host(ip: IpAddr) -> String {
    match ip {
        IpAddr::V4(v4) => v4.to_string(),
        IpAddr::V6(v6) => format!("[{v6}]"),
    }
}

/// A limit of the cell file, when it is over 0 and at most the model's: a cell file narrows
/// limits, never widens them.
fn narrowed(errors: &mut Errors, value: &Option<Spanned<f64>>, field: &str, model: f64, unit: &str) -> Option<f64> {
    let value = value.as_ref()?;
    let v = *value.get_ref();
    if v.is_finite() && v > 0.0 && v <= model {
        Some(v)
    } else {
        errors.at(
            value.span().start,
            format!("`{field}` must be over 0 and at most the model's {model} {unit}: a cell file narrows limits, never widens them"),
        );
        None
    }
}

/// `a station`, `an arm`: a kind of device with its article.
fn article(kind: &str) -> String {
    if kind.starts_with(['a', 'e', 'i', 'o', 'u']) {
        format!("an {kind}")
    } else {
        format!("a {kind}")
    }
}
