//! What can go wrong with a device, in words an operator understands.

use crate::units::Millimetres;
pub use labflow_cell::limits::LimitViolation;

/// A driver's failure. New kinds may be added; match with a wildcard.
#[derive(Clone, Debug, PartialEq, thiserror::Error, serde::Serialize, serde::Deserialize)]
#[non_exhaustive]
pub enum DriverError {
    #[error("marker {id} was not seen")]
    MarkerNotSeen { id: u32 },
    #[error("no marker was seen")]
    NoMarkerSeen,
    #[error("the probe found no contact within {travel:.1}")]
    NoContact { travel: Millimetres },
    #[error("a QR code was seen but could not be read")]
    QrUnreadable,
    #[error("the grasp failed: nothing was held")]
    GraspFailed,
    #[error("the grasp was lost")]
    GraspLost,
    #[error("instrument `{instrument}` reported an error: {message}")]
    Instrument { instrument: String, message: String },
    #[error("the base did not reach `{waypoint}`: {reason}")]
    Navigation { waypoint: String, reason: String },
    #[error("docking on marker {marker} failed")]
    Docking { marker: u32 },
    #[error("device `{device}` is unreachable: {reason}")]
    Unreachable { device: String, reason: String },
    #[error("refused before sending: {0}")]
    Limit(#[from] LimitViolation),
    #[error("`{device}` does not support {what}")]
    Unsupported { device: String, what: String },
    #[error("stopped")]
    Stopped,
    /// A device said something its protocol does not allow (a reply that does not parse, a
    /// packet of the wrong length, an answer to another question), or stopped answering in
    /// the middle of one: the connection can no longer be trusted.
    #[error("`{device}` broke its protocol: {message}")]
    Protocol { device: String, message: String },
    /// A device reported a fault of its own (a protective stop, an emergency stop, an alarm
    /// code): a person must look before it moves again.
    #[error("`{device}` reported a fault: {message}")]
    Fault { device: String, message: String },
    /// A real device's connection was lost during a run (it stopped answering, or closed the
    /// connection): what it did meanwhile is not known, so the run stops rather than retry.
    /// A dry-run's simulated drop is `Unreachable`, which a protocol may retry.
    #[error("lost the connection to `{device}`: {reason}")]
    Lost { device: String, reason: String },
}

/// A device failure a protocol can handle: what `on failure retry` and `recover { }` are for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum DeviceFailure {
    MarkerNotSeen,
    NoContact,
    QrUnreadable,
    GraspLost,
    Instrument,
    Navigation,
    Disconnected,
}

impl DeviceFailure {
    pub const ALL: [DeviceFailure; 7] = [
        DeviceFailure::MarkerNotSeen,
        DeviceFailure::NoContact,
        DeviceFailure::QrUnreadable,
        DeviceFailure::GraspLost,
        DeviceFailure::Instrument,
        DeviceFailure::Navigation,
        DeviceFailure::Disconnected,
    ];

    /// The failure a [`DeviceFailure::name`] names.
    pub fn from_name(name: &str) -> Option<DeviceFailure> {
        DeviceFailure::ALL.into_iter().find(|f| f.name() == name)
    }

    pub fn name(self) -> &'static str {
        match self {
            DeviceFailure::MarkerNotSeen => "marker-not-seen",
            DeviceFailure::NoContact => "no-contact",
            DeviceFailure::QrUnreadable => "qr-unreadable",
            DeviceFailure::GraspLost => "grasp-lost",
            DeviceFailure::Instrument => "instrument-error",
            DeviceFailure::Navigation => "navigation",
            DeviceFailure::Disconnected => "disconnect",
        }
    }
}

impl DriverError {
    /// The device failure this is, when a protocol may handle it (retry it, recover from it);
    /// `None` for what no retry mends: a command the limiter refused, one the device does not
    /// support, a device someone stopped.
    pub fn device_failure(&self) -> Option<DeviceFailure> {
        Some(match self {
            DriverError::MarkerNotSeen { .. } | DriverError::NoMarkerSeen => DeviceFailure::MarkerNotSeen,
            DriverError::NoContact { .. } => DeviceFailure::NoContact,
            DriverError::QrUnreadable => DeviceFailure::QrUnreadable,
            DriverError::GraspFailed | DriverError::GraspLost => DeviceFailure::GraspLost,
            DriverError::Instrument { .. } => DeviceFailure::Instrument,
            DriverError::Navigation { .. } | DriverError::Docking { .. } => DeviceFailure::Navigation,
            DriverError::Unreachable { .. } => DeviceFailure::Disconnected,
            // A device that broke its protocol or reports a fault stops the run: no retry
            // mends a connection that cannot be trusted, or a protective stop.
            DriverError::Limit(_)
            | DriverError::Unsupported { .. }
            | DriverError::Stopped
            | DriverError::Protocol { .. }
            | DriverError::Fault { .. }
            | DriverError::Lost { .. } => return None,
        })
    }

    /// A short name of the failure kind, for reports and fault injection.
    pub fn kind(&self) -> &'static str {
        match self {
            DriverError::MarkerNotSeen { .. } | DriverError::NoMarkerSeen => "marker-not-seen",
            DriverError::NoContact { .. } => "no-contact",
            DriverError::QrUnreadable => "qr-unreadable",
            DriverError::GraspFailed | DriverError::GraspLost => "grasp-lost",
            DriverError::Instrument { .. } => "instrument-error",
            DriverError::Navigation { .. } | DriverError::Docking { .. } => "navigation",
            DriverError::Unreachable { .. } => "disconnect",
            DriverError::Limit(_) => "limit",
            DriverError::Unsupported { .. } => "unsupported",
            DriverError::Stopped => "stopped",
            DriverError::Protocol { .. } => "protocol",
            DriverError::Fault { .. } => "fault",
            DriverError::Lost { .. } => "lost",
        }
    }
}
