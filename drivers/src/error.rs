//! What can go wrong with a device, in words an operator understands.

/// A driver's failure. New kinds may be added; match with a wildcard.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum DriverError {
    #[error("marker {id} was not seen")]
    MarkerNotSeen { id: u32 },
    #[error("no marker was seen")]
    NoMarkerSeen,
    #[error("the probe found no contact within {travel:.1} mm")]
    NoContact { travel: f64 },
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
}

impl DriverError {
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
        }
    }
}

/// Why the limiter refused a command.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum LimitViolation {
    #[error("`{arm}`: the target is {distance:.1} mm from the base, beyond its reach of {reach:.1} mm")]
    OutOfReach { arm: String, distance: f64, reach: f64 },
    #[error("`{arm}`: the target is {distance:.1} mm from the base, inside its minimum reach of {min_reach:.1} mm")]
    TooClose { arm: String, distance: f64, min_reach: f64 },
    #[error("`{arm}`: {speed:.1} mm/s is above the limit of {limit:.1} mm/s")]
    TooFast { arm: String, speed: f64, limit: f64 },
    #[error("`{arm}`: a speed must be positive and finite, not {speed}")]
    BadSpeed { arm: String, speed: f64 },
    #[error("`{arm}`: the target pose is not finite")]
    NotFinite { arm: String },
    #[error("`{arm}`: a probe travel of {travel:.1} mm is outside (0, {limit:.1}] mm")]
    BadTravel { arm: String, travel: f64, limit: f64 },
    #[error("`{arm}`: a contact force of {force:.1} N is outside (0, {limit:.1}] N")]
    BadForce { arm: String, force: f64, limit: f64 },
}
