//! The devices a run uses, by the names the lab gives them.

use crate::error::DriverError;
use crate::limiter::{Limited, Limits};
use crate::traits::{Arm, Camera, Gripper, Instrument, Intent, MobileBase, Monitor, TouchProbe, Trigger, Vision};
use nalgebra::Matrix3;
use std::collections::BTreeMap;
use std::sync::Arc;

/// Every device of a cell. Arms and probes can only be added through their limits, so the
/// executor never holds an unchecked arm.
#[derive(Clone, Default)]
pub struct Devices {
    arms: BTreeMap<String, Arc<Limited<dyn Arm>>>,
    probes: BTreeMap<String, Arc<Limited<dyn TouchProbe>>>,
    pub grippers: BTreeMap<String, Arc<dyn Gripper>>,
    pub cameras: BTreeMap<String, Arc<dyn Camera>>,
    /// By camera name.
    pub vision: BTreeMap<String, Arc<dyn Vision>>,
    pub bases: BTreeMap<String, Arc<dyn MobileBase>>,
    /// By station name.
    pub instruments: BTreeMap<String, Arc<dyn Instrument>>,
    /// By button or scanner name.
    pub triggers: BTreeMap<String, Arc<dyn Trigger>>,
    /// By zone: undistorted pixel → zone frame (mm), homogeneous.
    pub homographies: BTreeMap<String, Matrix3<f64>>,
    /// Told what each step is about to do (the simulated lab's; a real cell has none).
    pub monitor: Option<Arc<dyn Monitor>>,
    /// A cell's real devices, switched to replay on a resume (see [`crate::traits::Replay`]).
    pub replay: Option<Arc<dyn crate::traits::Replay>>,
}

impl Devices {
    pub fn new() -> Devices {
        Devices::default()
    }

    /// Adds an arm behind its limits.
    pub fn add_arm(&mut self, name: &str, arm: Arc<dyn Arm>, limits: Limits) {
        self.arms.insert(name.to_string(), Arc::new(Limited::new(arm, limits)));
    }

    /// Adds the touch probe an arm carries, behind the same limits.
    pub fn add_probe(&mut self, arm: &str, probe: Arc<dyn TouchProbe>, limits: Limits) {
        self.probes.insert(arm.to_string(), Arc::new(Limited::new(probe, limits)));
    }

    pub fn arm(&self, name: &str) -> Result<Arc<Limited<dyn Arm>>, DriverError> {
        self.arms.get(name).cloned().ok_or_else(|| missing(name, "arm"))
    }

    pub fn probe(&self, arm: &str) -> Result<Arc<Limited<dyn TouchProbe>>, DriverError> {
        self.probes.get(arm).cloned().ok_or_else(|| missing(arm, "touch probe"))
    }

    pub fn gripper(&self, arm: &str) -> Result<Arc<dyn Gripper>, DriverError> {
        self.grippers.get(arm).cloned().ok_or_else(|| missing(arm, "gripper"))
    }

    pub fn vision_for(&self, camera: &str) -> Result<Arc<dyn Vision>, DriverError> {
        self.vision.get(camera).cloned().ok_or_else(|| missing(camera, "vision"))
    }

    pub fn base(&self, name: &str) -> Result<Arc<dyn MobileBase>, DriverError> {
        self.bases.get(name).cloned().ok_or_else(|| missing(name, "mobile base"))
    }

    pub fn instrument(&self, station: &str) -> Result<Arc<dyn Instrument>, DriverError> {
        self.instruments.get(station).cloned().ok_or_else(|| missing(station, "instrument"))
    }

    pub fn trigger(&self, name: &str) -> Result<Arc<dyn Trigger>, DriverError> {
        self.triggers.get(name).cloned().ok_or_else(|| missing(name, "trigger"))
    }

    /// Tells the monitor, if there is one, what a step is about to do.
    pub fn intend(&self, intent: Intent) {
        if let Some(monitor) = &self.monitor {
            monitor.intend(intent);
        }
    }

    /// How many commands the limiters refused, over all arms and probes.
    pub fn refused(&self) -> usize {
        self.arms.values().map(|a| a.refused()).sum::<usize>() + self.probes.values().map(|p| p.refused()).sum::<usize>()
    }

    /// Stops every arm, base and instrument; returns the ones that could not be stopped.
    pub async fn stop_all(&self) -> Vec<(String, DriverError)> {
        let mut failures = Vec::new();
        for (name, arm) in &self.arms {
            if let Err(e) = arm.stop().await {
                failures.push((name.clone(), e));
            }
        }
        for (name, base) in &self.bases {
            if let Err(e) = base.stop().await {
                failures.push((name.clone(), e));
            }
        }
        for (name, instrument) in &self.instruments {
            if let Err(e) = instrument.stop().await {
                failures.push((name.clone(), e));
            }
        }
        failures
    }
}

fn missing(name: &str, what: &str) -> DriverError {
    DriverError::Unreachable { device: name.to_string(), reason: format!("no {what} is configured") }
}
