//! What a failed step is: its kind, and the reason in words.

use super::eval::{EvalError, EvalErrorKind};
use labflow_check::source::Location;
use labflow_drivers::error::{DeviceFailure, DriverError};
use serde::Serialize;

/// What kind of failure stopped a step, and so whether anything may handle it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum FailureKind {
    /// A device failed in a way the protocol may handle: `on failure retry` retries the step,
    /// `recover { }` runs instead.
    Device(DeviceFailure),
    /// The limiter refused a command before it reached the device: the protocol asked for a
    /// move outside the arm's limits. Never retried or recovered, at any depth.
    Refused,
    /// A device cannot do what it was asked (an action it does not have, a tilt a 4-axis arm
    /// cannot make), or someone stopped it.
    Unsupported,
    /// A frame used where it is not known (a station's before `localize`, an arm's that is not
    /// linked to `world`) or no longer holds (a station's after the base moved): what the
    /// checker's frame rules (E0301, E0302, E0303) rule out.
    Frame(FrameFailure),
    /// A value of the wrong type or dimension, or a name of the wrong kind (a station without a
    /// dock, a speed in seconds): what the checker's names, types and units rule out.
    Type,
    /// A bound of the run broken (the step budget, a wait over a year, too many retries or
    /// frames, a `repeat until` past its iterations).
    Bound,
    /// A mistake found during the run: a value only known then that cannot be used (a label no
    /// bin names, an index past the end, a division by zero), a failed `assert`, a script error.
    Mistake,
    /// The run was interrupted (Ctrl-C).
    Cancelled,
}

/// How a frame failed to resolve.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum FrameFailure {
    /// Not known: its station was never localized, or no transform links it to `world`.
    Unknown,
    /// Known once, but the base moved since its station was localized.
    Stale,
}

impl FailureKind {
    /// Only a device failure may be retried or recovered from.
    pub fn recoverable(self) -> bool {
        matches!(self, FailureKind::Device(_))
    }

    /// The name reports use: the device failure's (`grasp-lost`), or `refused`, `unsupported`,
    /// `unknown-frame`, `stale-frame`, `type`, `bound`, `error`, `cancelled`.
    pub fn name(self) -> &'static str {
        match self {
            FailureKind::Device(d) => d.name(),
            FailureKind::Refused => "refused",
            FailureKind::Unsupported => "unsupported",
            FailureKind::Frame(FrameFailure::Unknown) => "unknown-frame",
            FailureKind::Frame(FrameFailure::Stale) => "stale-frame",
            FailureKind::Type => "type",
            FailureKind::Bound => "bound",
            FailureKind::Mistake => "error",
            FailureKind::Cancelled => "cancelled",
        }
    }

    fn of_driver(error: &DriverError) -> FailureKind {
        match (error.device_failure(), error) {
            (Some(d), _) => FailureKind::Device(d),
            (None, DriverError::Limit(_)) => FailureKind::Refused,
            (None, _) => FailureKind::Unsupported,
        }
    }
}

impl Serialize for FailureKind {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_str(self.name())
    }
}

impl std::fmt::Display for FailureKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Why a run stopped.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Failure {
    pub step: u32,
    pub kind: &'static str,
    pub location: Location,
    /// What failed, in words.
    pub reason: String,
    /// What kind of failure it was (in JSON, its name: `grasp-lost`, `refused`, `error`, ...).
    pub failure: FailureKind,
    /// Whether a retry or a `recover` block could have handled it.
    pub recoverable: bool,
}

#[derive(Debug)]
pub(super) enum ExecError {
    Driver(DriverError),
    /// See [`FailureKind::Mistake`].
    Mistake(String),
    /// See [`FailureKind::Type`].
    Type(String),
    Frame(FrameFailure, String),
    Bound(String),
}

impl ExecError {
    pub(super) fn reason(&self) -> String {
        match self {
            ExecError::Driver(e) => e.to_string(),
            ExecError::Mistake(e) | ExecError::Type(e) | ExecError::Frame(_, e) | ExecError::Bound(e) => e.clone(),
        }
    }

    /// Retries and recover blocks handle device failures; a refusal, or a value that cannot be
    /// computed, is a mistake no retry will mend.
    pub(super) fn kind(&self) -> FailureKind {
        match self {
            ExecError::Driver(e) => FailureKind::of_driver(e),
            ExecError::Mistake(_) => FailureKind::Mistake,
            ExecError::Type(_) => FailureKind::Type,
            ExecError::Frame(f, _) => FailureKind::Frame(*f),
            ExecError::Bound(_) => FailureKind::Bound,
        }
    }
}

impl From<DriverError> for ExecError {
    fn from(e: DriverError) -> ExecError {
        ExecError::Driver(e)
    }
}

impl From<EvalError> for ExecError {
    fn from(e: EvalError) -> ExecError {
        match e.kind {
            EvalErrorKind::Type => ExecError::Type(e.message),
            EvalErrorKind::Value => ExecError::Mistake(e.message),
        }
    }
}

impl From<String> for ExecError {
    fn from(e: String) -> ExecError {
        ExecError::Mistake(e)
    }
}

impl From<&str> for ExecError {
    fn from(e: &str) -> ExecError {
        ExecError::Mistake(e.to_string())
    }
}
