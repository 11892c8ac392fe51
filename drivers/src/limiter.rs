//! The safety limiter: wraps an arm (and its probe) and refuses any command outside the arm's
//! envelope or limits before it reaches the wrapped driver.
//!
//! Every arm the executor can command goes through one ([`crate::devices::Devices::add_arm`] wraps
//! it), so nothing unchecked is ever sent to a real robot.

use crate::error::DriverError;
use crate::traits::{Arm, Pose, TouchProbe};
use crate::units::{Millimetres, MillimetresPerSecond, Newtons};
use async_trait::async_trait;
use nalgebra::{Point3, Unit, Vector3};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

pub use labflow_cell::limits::*;

/// An arm (or probe) behind its limits.
pub struct Limited<T: ?Sized> {
    inner: Arc<T>,
    limits: Limits,
    refused: AtomicUsize,
}

impl<T: ?Sized> Limited<T> {
    pub fn new(inner: Arc<T>, limits: Limits) -> Limited<T> {
        Limited { inner, limits, refused: AtomicUsize::new(0) }
    }

    pub fn limits(&self) -> &Limits {
        &self.limits
    }

    /// How many commands were refused.
    pub fn refused(&self) -> usize {
        self.refused.load(Ordering::Relaxed)
    }

    fn refuse(&self, violation: LimitViolation) -> DriverError {
        self.refused.fetch_add(1, Ordering::Relaxed);
        DriverError::Limit(violation)
    }
}

#[async_trait]
impl<T: Arm + ?Sized> Arm for Limited<T> {
    async fn move_to(&self, target: &Pose, speed: MillimetresPerSecond) -> Result<(), DriverError> {
        self.limits.check_pose(target).map_err(|v| self.refuse(v))?;
        self.limits.check_speed(speed).map_err(|v| self.refuse(v))?;
        self.inner.move_to(target, speed).await
    }

    async fn move_joints(&self, joints: &[f64], speed_fraction: f64) -> Result<(), DriverError> {
        if !(speed_fraction.is_finite() && speed_fraction > 0.0 && speed_fraction <= 1.0) {
            return Err(self.refuse(LimitViolation::BadSpeedFraction { arm: self.limits.arm.clone(), fraction: speed_fraction }));
        }
        if !joints.iter().all(|j| j.is_finite()) {
            return Err(self.refuse(LimitViolation::NotFinite { arm: self.limits.arm.clone() }));
        }
        self.inner.move_joints(joints, speed_fraction).await
    }

    async fn current_pose(&self) -> Result<Pose, DriverError> {
        self.inner.current_pose().await
    }

    async fn set_digital_output(&self, index: u32, on: bool) -> Result<(), DriverError> {
        self.inner.set_digital_output(index, on).await
    }

    async fn stop(&self) -> Result<(), DriverError> {
        self.inner.stop().await
    }
}

#[async_trait]
impl<T: TouchProbe + ?Sized> TouchProbe for Limited<T> {
    async fn guarded_move(
        &self,
        start: &Point3<f64>,
        direction: &Unit<Vector3<f64>>,
        travel: Millimetres,
        speed: MillimetresPerSecond,
        force: Newtons,
    ) -> Result<Point3<f64>, DriverError> {
        if !(force.is_finite() && force > Newtons::new(0.0) && force <= self.limits.max_force) {
            return Err(self.refuse(LimitViolation::BadForce { arm: self.limits.arm.clone(), force, limit: self.limits.max_force }));
        }
        if !(travel.is_finite() && travel > Millimetres::new(0.0) && travel <= self.limits.max_probe_travel) {
            return Err(self.refuse(LimitViolation::BadTravel {
                arm: self.limits.arm.clone(),
                travel,
                limit: self.limits.max_probe_travel,
            }));
        }
        self.limits.check_speed(speed).map_err(|v| self.refuse(v))?;
        self.limits.check_position(start).map_err(|v| self.refuse(v))?;
        let end = start + direction.into_inner() * travel.get();
        self.limits.check_position(&end).map_err(|v| self.refuse(v))?;
        self.inner.guarded_move(start, direction, travel, speed, force).await
    }
}
