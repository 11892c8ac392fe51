//! Numbers that carry their unit in their type.
//!
//! Every number that crosses a boundary between the checker, the plan, the executor, the
//! limiter and a driver is one of these, so that a force in thousandths of a newton can never
//! be read as newtons: the only way in is [`Unit::new`] (or `From` a literal in tests), and the
//! checker builds them from its quantities through one conversion that names the unit (see
//! `Quantity::to` in the interpreter). In JSON (the plan, reports) each is a plain number in its
//! unit, as the plan format documents.

use serde::{Deserialize, Serialize};
use std::fmt;

/// A physical unit: its symbol, as the language writes it, and the raw number.
pub trait Unit: Copy + PartialOrd + fmt::Debug {
    /// The unit's symbol in the language (`mm`, `N`, `mm/s`), which is also how the interpreter
    /// finds its conversion factor.
    const SYMBOL: &'static str;
    /// A number in this unit.
    fn new(value: f64) -> Self;
    /// The number, in this unit.
    fn get(self) -> f64;
}

macro_rules! unit_type {
    ($(#[$doc:meta])* $name:ident, $symbol:literal) => {
        $(#[$doc])*
        #[derive(Clone, Copy, Debug, Default, PartialEq, PartialOrd, Serialize, Deserialize, schemars::JsonSchema)]
        #[serde(transparent)]
        pub struct $name(f64);

        impl $name {
            /// A number in this unit.
            pub const fn new(value: f64) -> $name {
                $name(value)
            }

            /// The number, in this unit.
            pub const fn get(self) -> f64 {
                self.0
            }

            pub fn is_finite(self) -> bool {
                self.0.is_finite()
            }

            pub fn max(self, other: $name) -> $name {
                $name(self.0.max(other.0))
            }

            pub fn min(self, other: $name) -> $name {
                $name(self.0.min(other.0))
            }
        }

        impl Unit for $name {
            const SYMBOL: &'static str = $symbol;
            fn new(value: f64) -> $name {
                $name(value)
            }
            fn get(self) -> f64 {
                self.0
            }
        }

        impl fmt::Display for $name {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                match f.precision() {
                    Some(p) => write!(f, "{:.*} {}", p, self.0, $symbol),
                    None => write!(f, "{} {}", self.0, $symbol),
                }
            }
        }

        impl std::ops::Add for $name {
            type Output = $name;
            fn add(self, other: $name) -> $name {
                $name(self.0 + other.0)
            }
        }

        impl std::ops::Sub for $name {
            type Output = $name;
            fn sub(self, other: $name) -> $name {
                $name(self.0 - other.0)
            }
        }

        impl std::ops::Mul<f64> for $name {
            type Output = $name;
            fn mul(self, factor: f64) -> $name {
                $name(self.0 * factor)
            }
        }

        impl std::ops::Div<f64> for $name {
            type Output = $name;
            fn div(self, divisor: f64) -> $name {
                $name(self.0 / divisor)
            }
        }
    };
}

unit_type!(
    /// A length or a distance, millimetres.
    Millimetres,
    "mm"
);
unit_type!(
    /// An angle, degrees.
    Degrees,
    "deg"
);
unit_type!(
    /// A duration, seconds.
    Seconds,
    "s"
);
unit_type!(
    /// A force, newtons.
    Newtons,
    "N"
);
unit_type!(
    /// A mass, kilograms.
    Kilograms,
    "kg"
);
unit_type!(
    /// A linear speed, millimetres per second.
    MillimetresPerSecond,
    "mm/s"
);
unit_type!(
    /// A linear acceleration, millimetres per second squared.
    MillimetresPerSecondSquared,
    "mm/s²"
);
unit_type!(
    /// An angular speed, degrees per second.
    DegreesPerSecond,
    "deg/s"
);
unit_type!(
    /// A size on an image, pixels.
    Pixels,
    "px"
);

impl std::ops::Div<MillimetresPerSecond> for Millimetres {
    type Output = Seconds;
    /// How long a distance takes at a speed.
    fn div(self, speed: MillimetresPerSecond) -> Seconds {
        Seconds(self.0 / speed.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_unit_reads_and_writes_json_as_a_plain_number_in_that_unit() {
        let force = Newtons::new(20.0);
        assert_eq!(serde_json::to_string(&force).ok().as_deref(), Some("20.0"));
        let back: Newtons = serde_json::from_str("20.0").unwrap_or_default();
        assert_eq!(back, force);
    }

    #[test]
    fn display_names_the_unit() {
        assert_eq!(format!("{:.1}", MillimetresPerSecond::new(260.0)), "260.0 mm/s");
        assert_eq!(Newtons::new(20.0).to_string(), "20 N");
    }

    #[test]
    fn distance_over_speed_is_time() {
        // 500 mm at 250 mm/s takes 2 s.
        assert_eq!(Millimetres::new(500.0) / MillimetresPerSecond::new(250.0), Seconds::new(2.0));
    }
}
