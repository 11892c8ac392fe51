//! What a failed step is: its kind, and the reason in words.

use super::eval::{EvalError, EvalErrorKind};
use crate::scripts::ScriptError;
use labflow_check::source::Location;
use labflow_drivers::error::{DeviceFailure, DriverError};
use labflow_drivers::geometry::GeometryError;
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
    /// A real device reported a fault (a protective or emergency stop, an alarm), broke its
    /// protocol, or was lost mid-run: never retried or recovered, since what it did is not
    /// known; a person must look before it moves again.
    DeviceFault,
    /// The run was interrupted (Ctrl-C, or a device that stopped answering between steps).
    Cancelled,
    /// The protocol stopped the run on purpose (`abort "why"`): nothing failed, and no retry or
    /// `recover` catches it, at any depth.
    Aborted,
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
    /// `unknown-frame`, `stale-frame`, `type`, `bound`, `error`, `device-fault`, `cancelled`,
    /// `aborted`.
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
            FailureKind::DeviceFault => "device-fault",
            FailureKind::Cancelled => "cancelled",
            FailureKind::Aborted => "aborted",
        }
    }

    fn of_driver(error: &DriverError) -> FailureKind {
        match (error.device_failure(), error) {
            (Some(d), _) => FailureKind::Device(d),
            (None, DriverError::Limit(_)) => FailureKind::Refused,
            (None, DriverError::Fault { .. } | DriverError::Protocol { .. } | DriverError::Lost { .. }) => FailureKind::DeviceFault,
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
#[derive(Clone, Debug, PartialEq, Serialize, schemars::JsonSchema)]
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

/// Why a step failed, inside the executor. Each variant says the failure's kind
/// ([`ExecError::kind`]); its message is the reason a [`Failure`] gives.
#[derive(Debug, thiserror::Error)]
pub(super) enum ExecError {
    /// A device's error, or the limiter's refusal.
    #[error(transparent)]
    Driver(#[from] DriverError),
    /// See [`FailureKind::Mistake`].
    #[error("{0}")]
    Mistake(String),
    /// See [`FailureKind::Type`].
    #[error("{0}")]
    Type(String),
    /// See [`FailureKind::Frame`].
    #[error("{1}")]
    Frame(FrameFailure, String),
    /// See [`FailureKind::Bound`].
    #[error("{0}")]
    Bound(String),
    /// The plan's script functions do not compile: a mistake (the plan was changed after it was
    /// checked).
    #[error(transparent)]
    Script(#[from] ScriptError),
    /// The touches of a localization do not determine a pose: a mistake.
    #[error("the touch points do not fit: {0}")]
    TouchFit(#[source] GeometryError),
    /// A zone scanned with no pixel-to-table homography among the devices: a mistake.
    #[error("zone `{zone}` has no homography")]
    NoHomography { zone: String },
    /// A QR code's centroid the zone's homography sends to infinity: a mistake.
    #[error("the homography maps this pixel to infinity")]
    HomographyAtInfinity,
    /// A scanner whose landmark markers the lab does not have: a mistake.
    #[error("no markers `{set}`")]
    NoMarkers { set: String },
    /// A resumed run's step whose attempt failed in the run before: the failure it had, handled
    /// as it was then.
    #[error("{reason}")]
    Replayed { failure: DeviceFailure, reason: String },
    /// The journal could not be written: without it a crash could repeat or skip a step, so the
    /// run stops, as for a device fault.
    #[error("the journal could not be written ({0}); the run stopped before going on unjournaled")]
    Journal(String),
    /// A resumed step nobody could say was done or not: a person must look.
    #[error("{0}")]
    InDoubt(String),
    /// `abort`, with its reason.
    #[error("aborted: {0}")]
    Aborted(String),
}

impl ExecError {
    /// A failure a journal or a recording says a step met, by its kind's name: met again as it
    /// was, or, for a name this labflow does not know, a step in doubt (`source`: where it was
    /// read, `the journal`, `the recording`).
    pub(super) fn replayed(source: &str, step: u32, failure: &str, reason: String) -> ExecError {
        match DeviceFailure::from_name(failure) {
            Some(failure) => ExecError::Replayed { failure, reason },
            None => ExecError::InDoubt(format!("{source} says step {step} failed with `{failure}`, which this labflow does not know")),
        }
    }

    pub(super) fn reason(&self) -> String {
        self.to_string()
    }

    /// Retries and recover blocks handle device failures; a refusal, or a value that cannot be
    /// computed, is a mistake no retry will mend.
    pub(super) fn kind(&self) -> FailureKind {
        match self {
            ExecError::Driver(e) => FailureKind::of_driver(e),
            ExecError::Type(_) => FailureKind::Type,
            ExecError::Frame(f, _) => FailureKind::Frame(*f),
            ExecError::Bound(_) => FailureKind::Bound,
            ExecError::Mistake(_)
            | ExecError::Script(_)
            | ExecError::TouchFit(_)
            | ExecError::NoHomography { .. }
            | ExecError::HomographyAtInfinity
            | ExecError::NoMarkers { .. } => FailureKind::Mistake,
            ExecError::Replayed { failure, .. } => FailureKind::Device(*failure),
            ExecError::Journal(_) | ExecError::InDoubt(_) => FailureKind::DeviceFault,
            ExecError::Aborted(_) => FailureKind::Aborted,
        }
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

#[cfg(test)]
mod tests {
    use super::*;
    use labflow_drivers::geometry::GeometryError;

    /// The typed errors say what the strings they replaced said, word for word, and are the kind
    /// those strings were (a stringly error was a mistake).
    #[test]
    fn typed_errors_keep_their_messages_and_kinds() {
        let cases: Vec<(ExecError, &str, FailureKind)> = vec![
            (ExecError::NoHomography { zone: "table".into() }, "zone `table` has no homography", FailureKind::Mistake),
            (ExecError::HomographyAtInfinity, "the homography maps this pixel to infinity", FailureKind::Mistake),
            (ExecError::NoMarkers { set: "ws".into() }, "no markers `ws`", FailureKind::Mistake),
            (
                ExecError::TouchFit(GeometryError::Degenerate("the first three points of face 0 are collinear".into())),
                "the touch points do not fit: the touch geometry is degenerate: the first three points of face 0 are collinear",
                FailureKind::Mistake,
            ),
            (ExecError::Script(ScriptError::Compile("line 3: bad".into())), "line 3: bad", FailureKind::Mistake),
            (
                ExecError::Frame(FrameFailure::Stale, "`a.inst` is stale".into()),
                "`a.inst` is stale",
                FailureKind::Frame(FrameFailure::Stale),
            ),
            (ExecError::Bound("too long".into()), "too long", FailureKind::Bound),
            (ExecError::Aborted("no tips left".into()), "aborted: no tips left", FailureKind::Aborted),
            (ExecError::Type("not a count".into()), "not a count", FailureKind::Type),
            (ExecError::Driver(DriverError::NoMarkerSeen), "no marker was seen", FailureKind::Device(DeviceFailure::MarkerNotSeen)),
        ];
        for (error, message, kind) in cases {
            assert_eq!(error.reason(), message);
            assert_eq!(error.kind(), kind, "{message}");
        }
        // Only the device's failure may be retried or recovered from.
        assert!(ExecError::Driver(DriverError::NoMarkerSeen).kind().recoverable());
        assert!(!ExecError::NoHomography { zone: "t".into() }.kind().recoverable());
        // An abort is intended: nothing may catch it.
        assert!(!ExecError::Aborted("stop".into()).kind().recoverable());
    }

    #[test]
    fn an_evaluation_error_keeps_its_kind() {
        assert_eq!(ExecError::from(EvalError::ty("a speed in seconds")).kind(), FailureKind::Type);
        let value = ExecError::from(EvalError::value("division by zero"));
        assert_eq!((value.kind(), value.reason().as_str()), (FailureKind::Mistake, "division by zero"));
    }
}
