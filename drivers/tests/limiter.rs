#![allow(clippy::unwrap_used)] // Test doubles may unwrap their own locks.
//! The limiter refuses commands outside an arm's limits before they reach the driver.

use async_trait::async_trait;
use labflow_drivers::error::{DriverError, LimitViolation};
use labflow_drivers::limiter::{Limited, Limits};
use labflow_drivers::traits::{Arm, Pose, TouchProbe};
use nalgebra::{Isometry3, Point3, Unit, Vector3};
use std::sync::{Arc, Mutex};

/// An arm that records every command it receives.
#[derive(Default)]
struct Recorder {
    commands: Mutex<Vec<String>>,
}

#[async_trait]
impl Arm for Recorder {
    async fn move_to(&self, target: &Pose, speed: f64) -> Result<(), DriverError> {
        self.commands.lock().unwrap().push(format!("move {:?} at {speed}", target.translation.vector.as_slice()));
        Ok(())
    }
    async fn move_joints(&self, joints: &[f64], _speed_fraction: f64) -> Result<(), DriverError> {
        self.commands.lock().unwrap().push(format!("joints {joints:?}"));
        Ok(())
    }
    async fn current_pose(&self) -> Result<Pose, DriverError> {
        Ok(Isometry3::identity())
    }
    async fn set_digital_output(&self, _index: u32, _on: bool) -> Result<(), DriverError> {
        Ok(())
    }
    async fn stop(&self) -> Result<(), DriverError> {
        self.commands.lock().unwrap().push("stop".to_string());
        Ok(())
    }
}

#[async_trait]
impl TouchProbe for Recorder {
    async fn guarded_move(
        &self,
        start: &Point3<f64>,
        _direction: &Unit<Vector3<f64>>,
        travel: f64,
        _speed: f64,
        _force: f64,
    ) -> Result<Point3<f64>, DriverError> {
        self.commands.lock().unwrap().push(format!("touch from {:?} over {travel}", start.coords.as_slice()));
        Ok(*start)
    }
}

fn limits() -> Limits {
    Limits { arm: "ur".to_string(), reach: 850.0, min_reach: 100.0, max_speed: 250.0, max_probe_travel: 50.0, max_force: 20.0 }
}

fn block<F: std::future::Future>(f: F) -> F::Output {
    tokio::runtime::Builder::new_current_thread().build().unwrap().block_on(f)
}

#[test]
fn commands_inside_the_limits_pass_through() {
    let recorder = Arc::new(Recorder::default());
    let arm = Limited::new(recorder.clone() as Arc<dyn Arm>, limits());
    block(arm.move_to(&Isometry3::translation(600.0, 0.0, 300.0), 200.0)).unwrap();
    assert_eq!(recorder.commands.lock().unwrap().len(), 1);
    assert_eq!(arm.refused(), 0);
}

#[test]
fn commands_outside_the_limits_never_reach_the_driver() {
    let recorder = Arc::new(Recorder::default());
    let arm = Limited::new(recorder.clone() as Arc<dyn Arm>, limits());
    // √(600² + 800²) = 1000 mm > 850 mm.
    let far = block(arm.move_to(&Isometry3::translation(600.0, 800.0, 0.0), 100.0)).unwrap_err();
    assert!(matches!(far, DriverError::Limit(LimitViolation::OutOfReach { distance, .. }) if (distance - 1000.0).abs() < 1e-9), "{far:?}");
    let near = block(arm.move_to(&Isometry3::translation(50.0, 0.0, 0.0), 100.0)).unwrap_err();
    assert!(matches!(near, DriverError::Limit(LimitViolation::TooClose { .. })));
    let fast = block(arm.move_to(&Isometry3::translation(600.0, 0.0, 0.0), 251.0)).unwrap_err();
    assert!(matches!(fast, DriverError::Limit(LimitViolation::TooFast { .. })));
    let nan = block(arm.move_to(&Isometry3::translation(f64::NAN, 0.0, 0.0), 100.0)).unwrap_err();
    assert!(matches!(nan, DriverError::Limit(LimitViolation::NotFinite { .. })));
    let zero = block(arm.move_to(&Isometry3::translation(600.0, 0.0, 0.0), 0.0)).unwrap_err();
    assert!(matches!(zero, DriverError::Limit(LimitViolation::BadSpeed { .. })));
    let joints = block(arm.move_joints(&[0.0, f64::INFINITY], 0.5)).unwrap_err();
    assert!(matches!(joints, DriverError::Limit(_)));
    assert!(recorder.commands.lock().unwrap().is_empty(), "{:?}", recorder.commands.lock().unwrap());
    assert_eq!(arm.refused(), 6);
    // Stopping is always allowed.
    block(arm.stop()).unwrap();
    assert_eq!(recorder.commands.lock().unwrap().as_slice(), ["stop"]);
}

#[test]
fn probe_moves_are_checked_at_both_ends_and_in_length() {
    let recorder = Arc::new(Recorder::default());
    let probe = Limited::new(recorder.clone() as Arc<dyn TouchProbe>, limits());
    let down = Unit::new_normalize(Vector3::new(0.0, 0.0, -1.0));
    block(probe.guarded_move(&Point3::new(600.0, 0.0, 100.0), &down, 30.0, 10.0, 5.0)).unwrap();
    // Ends beyond the reach: 845 mm out, then 30 mm further out.
    let out = Unit::new_normalize(Vector3::new(1.0, 0.0, 0.0));
    assert!(block(probe.guarded_move(&Point3::new(845.0, 0.0, 0.0), &out, 30.0, 10.0, 5.0)).is_err());
    // Longer than the probe may travel.
    assert!(block(probe.guarded_move(&Point3::new(600.0, 0.0, 100.0), &down, 80.0, 10.0, 5.0)).is_err());
    // Pressing harder than the arm's force limit, or with a force that is no force.
    assert!(matches!(
        block(probe.guarded_move(&Point3::new(600.0, 0.0, 100.0), &down, 30.0, 10.0, 25.0)),
        Err(DriverError::Limit(LimitViolation::BadForce { .. }))
    ));
    for force in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        assert!(block(probe.guarded_move(&Point3::new(600.0, 0.0, 100.0), &down, 30.0, 10.0, force)).is_err(), "{force}");
    }
    assert_eq!(recorder.commands.lock().unwrap().len(), 1);
    assert_eq!(probe.refused(), 7);
}
