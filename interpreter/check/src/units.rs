//! Quantities with units: exact where the arithmetic allows it.
//!
//! A quantity is a number in the canonical unit of its dimension (mm, s, kg, deg, px) with the
//! dimension's exponents. Numbers are exact rationals as long as every step stays exact:
//! `6 min + 20 s` is exactly `380 s`, `1.5 mm + 2 cm` exactly `21.5 mm`. Radians are the one
//! unit whose factor to degrees is irrational (180/π), so a quantity written in radians becomes a
//! double, as does one whose numerator or denominator would overflow 128 bits.

use std::cmp::Ordering;
use std::fmt;

/// An exact fraction with a positive denominator, always in lowest terms.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Ratio {
    num: i128,
    den: i128,
}

fn gcd(mut a: i128, mut b: i128) -> i128 {
    while b != 0 {
        let t = a % b;
        a = b;
        b = t;
    }
    a.abs()
}

impl Ratio {
    pub const ZERO: Ratio = Ratio { num: 0, den: 1 };
    pub const ONE: Ratio = Ratio { num: 1, den: 1 };

    pub fn new(num: i128, den: i128) -> Option<Ratio> {
        if den == 0 {
            return None;
        }
        let g = gcd(num, den).max(1);
        let (mut num, mut den) = (num / g, den / g);
        if den < 0 {
            num = num.checked_neg()?;
            den = den.checked_neg()?;
        }
        Some(Ratio { num, den })
    }

    pub fn integer(n: i128) -> Ratio {
        Ratio { num: n, den: 1 }
    }

    /// Reads a decimal literal such as `12.5`; `None` when it does not fit.
    pub fn from_decimal(text: &str) -> Option<Ratio> {
        let (whole, fraction) = text.split_once('.').unwrap_or((text, ""));
        let digits = format!("{whole}{fraction}");
        let num: i128 = digits.parse().ok()?;
        let den = 10i128.checked_pow(u32::try_from(fraction.len()).ok()?)?;
        Ratio::new(num, den)
    }

    pub fn numer(self) -> i128 {
        self.num
    }

    pub fn denom(self) -> i128 {
        self.den
    }

    pub fn is_integer(self) -> bool {
        self.den == 1
    }

    pub fn to_f64(self) -> f64 {
        self.num as f64 / self.den as f64
    }

    pub fn checked_add(self, other: Ratio) -> Option<Ratio> {
        let g = gcd(self.den, other.den).max(1);
        let den = (self.den / g).checked_mul(other.den)?;
        let num = self.num.checked_mul(other.den / g)?.checked_add(other.num.checked_mul(self.den / g)?)?;
        Ratio::new(num, den)
    }

    pub fn checked_neg(self) -> Option<Ratio> {
        Some(Ratio { num: self.num.checked_neg()?, den: self.den })
    }

    pub fn checked_sub(self, other: Ratio) -> Option<Ratio> {
        self.checked_add(other.checked_neg()?)
    }

    pub fn checked_mul(self, other: Ratio) -> Option<Ratio> {
        let g1 = gcd(self.num, other.den).max(1);
        let g2 = gcd(other.num, self.den).max(1);
        let num = (self.num / g1).checked_mul(other.num / g2)?;
        let den = (self.den / g2).checked_mul(other.den / g1)?;
        Ratio::new(num, den)
    }

    pub fn checked_div(self, other: Ratio) -> Option<Ratio> {
        if other.num == 0 {
            return None;
        }
        self.checked_mul(Ratio::new(other.den, other.num)?)
    }
}

impl PartialOrd for Ratio {
    fn partial_cmp(&self, other: &Ratio) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for Ratio {
    fn cmp(&self, other: &Ratio) -> Ordering {
        // Cross-multiplication can overflow; fall back to doubles only then.
        match (self.num.checked_mul(other.den), other.num.checked_mul(self.den)) {
            (Some(a), Some(b)) => a.cmp(&b),
            _ => self.to_f64().total_cmp(&other.to_f64()),
        }
    }
}

/// A number that stays exact while it can.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Num {
    Exact(Ratio),
    Float(f64),
}

impl Num {
    pub fn to_f64(self) -> f64 {
        match self {
            Num::Exact(r) => r.to_f64(),
            Num::Float(f) => f,
        }
    }

    pub fn is_exact(self) -> bool {
        matches!(self, Num::Exact(_))
    }

    /// A whole non-negative number, if this is one exactly.
    pub fn as_count(self) -> Option<u64> {
        match self {
            Num::Exact(r) if r.is_integer() && r.numer() >= 0 => u64::try_from(r.numer()).ok(),
            _ => None,
        }
    }

    fn combine(self, other: Num, exact: impl Fn(Ratio, Ratio) -> Option<Ratio>, float: impl Fn(f64, f64) -> f64) -> Num {
        if let (Num::Exact(a), Num::Exact(b)) = (self, other) {
            if let Some(r) = exact(a, b) {
                return Num::Exact(r);
            }
        }
        Num::Float(float(self.to_f64(), other.to_f64()))
    }

    pub fn plus(self, other: Num) -> Num {
        self.combine(other, Ratio::checked_add, |a, b| a + b)
    }

    pub fn minus(self, other: Num) -> Num {
        self.combine(other, Ratio::checked_sub, |a, b| a - b)
    }

    pub fn times(self, other: Num) -> Num {
        self.combine(other, Ratio::checked_mul, |a, b| a * b)
    }

    /// `None` on division by zero.
    pub fn checked_div(self, other: Num) -> Option<Num> {
        if other.to_f64() == 0.0 {
            return None;
        }
        Some(self.combine(other, Ratio::checked_div, |a, b| a / b))
    }

    pub fn negated(self) -> Num {
        match self {
            Num::Exact(r) => r.checked_neg().map(Num::Exact).unwrap_or(Num::Float(-r.to_f64())),
            Num::Float(f) => Num::Float(-f),
        }
    }

    pub fn compare(self, other: Num) -> Ordering {
        match (self, other) {
            (Num::Exact(a), Num::Exact(b)) => a.cmp(&b),
            _ => self.to_f64().total_cmp(&other.to_f64()),
        }
    }
}

impl fmt::Display for Num {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Num::Exact(r) if r.is_integer() => write!(f, "{}", r.numer()),
            other => write!(f, "{}", format_float(other.to_f64())),
        }
    }
}

/// A whole number with thousands separators, as the messages write bounds: `1,000,000`.
pub fn format_count(n: u64) -> String {
    let digits = n.to_string();
    let mut out = String::new();
    for (i, c) in digits.chars().enumerate() {
        if i > 0 && (digits.len() - i) % 3 == 0 {
            out.push(',');
        }
        out.push(c);
    }
    out
}

/// Up to six decimals, without trailing zeros.
pub fn format_float(value: f64) -> String {
    let text = format!("{value:.6}");
    let text = text.trim_end_matches('0').trim_end_matches('.');
    if text == "-0" {
        "0".to_string()
    } else {
        text.to_string()
    }
}

/// Exponents of the base dimensions: length, time, mass, angle, pixels.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct Dim(pub [i8; 5]);

impl Dim {
    pub const NONE: Dim = Dim([0, 0, 0, 0, 0]);
    pub const LENGTH: Dim = Dim([1, 0, 0, 0, 0]);
    pub const DURATION: Dim = Dim([0, 1, 0, 0, 0]);
    pub const MASS: Dim = Dim([0, 0, 1, 0, 0]);
    pub const ANGLE: Dim = Dim([0, 0, 0, 1, 0]);
    pub const PIXELS: Dim = Dim([0, 0, 0, 0, 1]);
    pub const SPEED: Dim = Dim([1, -1, 0, 0, 0]);
    pub const ANGULAR_SPEED: Dim = Dim([0, -1, 0, 1, 0]);
    pub const ACCELERATION: Dim = Dim([1, -2, 0, 0, 0]);
    pub const FORCE: Dim = Dim([1, -2, 1, 0, 0]);

    /// The dimension of a product; `None` when an exponent would leave the range the language
    /// keeps (−128 to 127), never a wrapped or clamped one (`mm^200 / mm^126` is no length).
    pub fn times(self, other: Dim) -> Option<Dim> {
        let mut out = [0i8; 5];
        for (i, slot) in out.iter_mut().enumerate() {
            *slot = self.0[i].checked_add(other.0[i])?;
        }
        Some(Dim(out))
    }

    /// The dimension of a quotient; `None` as for [`Dim::times`].
    pub fn per(self, other: Dim) -> Option<Dim> {
        let mut out = [0i8; 5];
        for (i, slot) in out.iter_mut().enumerate() {
            *slot = self.0[i].checked_sub(other.0[i])?;
        }
        Some(Dim(out))
    }

    pub fn is_none(self) -> bool {
        self == Dim::NONE
    }

    /// The word a user knows the dimension by.
    pub fn name(self) -> String {
        let named = [
            (Dim::NONE, "plain number"),
            (Dim::LENGTH, "length"),
            (Dim::DURATION, "duration"),
            (Dim::MASS, "mass"),
            (Dim::ANGLE, "angle"),
            (Dim::PIXELS, "pixel size"),
            (Dim::SPEED, "speed"),
            (Dim::ANGULAR_SPEED, "angular speed"),
            (Dim::ACCELERATION, "acceleration"),
            (Dim::FORCE, "force"),
            (Dim([2, 0, 0, 0, 0]), "area"),
        ];
        if let Some((_, name)) = named.iter().find(|(d, _)| *d == self) {
            return (*name).to_string();
        }
        format!("quantity in {}", self.canonical_unit())
    }

    /// The unit quantities of this dimension are shown in.
    pub fn canonical_unit(self) -> String {
        let preferred = [
            (Dim::LENGTH, "mm"),
            (Dim::DURATION, "s"),
            (Dim::MASS, "kg"),
            (Dim::ANGLE, "deg"),
            (Dim::PIXELS, "px"),
            (Dim::SPEED, "mm/s"),
            (Dim::ANGULAR_SPEED, "deg/s"),
            (Dim::ACCELERATION, "mm/s^2"),
            (Dim::FORCE, "N"),
        ];
        if let Some((_, unit)) = preferred.iter().find(|(d, _)| *d == self) {
            return (*unit).to_string();
        }
        let names = ["mm", "s", "kg", "deg", "px"];
        let mut up = Vec::new();
        let mut down = Vec::new();
        for (i, exp) in self.0.iter().enumerate() {
            match exp.cmp(&0) {
                Ordering::Greater if *exp == 1 => up.push(names[i].to_string()),
                Ordering::Greater => up.push(format!("{}^{exp}", names[i])),
                Ordering::Less if *exp == -1 => down.push(names[i].to_string()),
                Ordering::Less => down.push(format!("{}^{}", names[i], -exp)),
                Ordering::Equal => {}
            }
        }
        let up = if up.is_empty() { "1".to_string() } else { up.join("·") };
        if down.is_empty() {
            up
        } else {
            format!("{up}/{}", down.join("·"))
        }
    }
}

/// A unit the language knows: its name, dimension and factor to the canonical unit.
pub struct UnitDef {
    pub name: &'static str,
    pub dim: Dim,
    /// Canonical = written × numerator / denominator, unless `radian` says otherwise.
    pub factor: (i128, i128),
    pub radian: bool,
}

impl UnitDef {
    /// A number written in this unit, in the canonical unit.
    pub fn apply(&self, written: Num) -> Num {
        if self.radian {
            return Num::Float(written.to_f64().to_degrees());
        }
        match Ratio::new(self.factor.0, self.factor.1) {
            Some(factor) => written.times(Num::Exact(factor)),
            None => written,
        }
    }
}

const fn unit(name: &'static str, dim: Dim, num: i128, den: i128) -> UnitDef {
    UnitDef { name, dim, factor: (num, den), radian: false }
}

/// Every unit, in the order completion offers them.
pub const UNITS: &[UnitDef] = &[
    unit("mm", Dim::LENGTH, 1, 1),
    unit("cm", Dim::LENGTH, 10, 1),
    unit("m", Dim::LENGTH, 1000, 1),
    unit("um", Dim::LENGTH, 1, 1000),
    unit("deg", Dim::ANGLE, 1, 1),
    UnitDef { name: "rad", dim: Dim::ANGLE, factor: (1, 1), radian: true },
    unit("ms", Dim::DURATION, 1, 1000),
    unit("s", Dim::DURATION, 1, 1),
    unit("min", Dim::DURATION, 60, 1),
    unit("h", Dim::DURATION, 3600, 1),
    // Force: the canonical unit is kg·mm/s², a thousandth of a newton.
    unit("N", Dim::FORCE, 1000, 1),
    unit("mm/s", Dim::SPEED, 1, 1),
    unit("cm/s", Dim::SPEED, 10, 1),
    unit("m/s", Dim::SPEED, 1000, 1),
    unit("deg/s", Dim::ANGULAR_SPEED, 1, 1),
    UnitDef { name: "rad/s", dim: Dim::ANGULAR_SPEED, factor: (1, 1), radian: true },
    unit("g", Dim::MASS, 1, 1000),
    unit("kg", Dim::MASS, 1, 1),
    unit("px", Dim::PIXELS, 1, 1),
];

pub fn find_unit(name: &str) -> Option<&'static UnitDef> {
    UNITS.iter().find(|u| u.name == name)
}

/// A number with a dimension, in canonical units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Quantity {
    pub value: Num,
    pub dim: Dim,
}

/// Why a literal could not become a quantity.
#[derive(Debug, PartialEq)]
pub enum LiteralError {
    UnknownUnit,
    TooLarge,
}

impl Quantity {
    pub fn number(value: Num) -> Quantity {
        Quantity { value, dim: Dim::NONE }
    }

    /// `12.5` with unit `mm`.
    pub fn from_literal(number: &str, unit_name: &str) -> Result<Quantity, LiteralError> {
        let unit = find_unit(unit_name).ok_or(LiteralError::UnknownUnit)?;
        let value = unit.apply(parse_number(number)?);
        if !value.to_f64().is_finite() {
            return Err(LiteralError::TooLarge);
        }
        Ok(Quantity { value, dim: unit.dim })
    }

    /// The value in the canonical unit, as a double.
    pub fn canonical(self) -> f64 {
        self.value.to_f64()
    }

    /// The value expressed in `unit_name` (which must have this dimension).
    pub fn in_unit(self, unit_name: &str) -> Option<f64> {
        let unit = find_unit(unit_name)?;
        if unit.dim != self.dim {
            return None;
        }
        let v = self.canonical();
        Some(if unit.radian { v.to_radians() } else { v * unit.factor.1 as f64 / unit.factor.0 as f64 })
    }

    /// The value in a unit type (`Newtons`, `Millimetres`, ...): the one place where the
    /// checker's quantities become the numbers the plan, the limiter and the drivers carry.
    /// `None` when the quantity is not of that unit's dimension.
    pub fn to<U: labflow_cell::units::Unit>(self) -> Option<U> {
        self.in_unit(U::SYMBOL).map(U::new)
    }

    /// The value in the dimension's display unit (mm, s, N, ...).
    pub fn display_value(self) -> f64 {
        let unit = self.dim.canonical_unit();
        self.in_unit(&unit).unwrap_or_else(|| self.canonical())
    }
}

impl fmt::Display for Quantity {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.dim.is_none() {
            return write!(f, "{}", self.value);
        }
        let unit = self.dim.canonical_unit();
        // Canonical and display units coincide for every dimension but force.
        if self.dim == Dim::FORCE {
            return write!(f, "{} {unit}", format_float(self.display_value()));
        }
        write!(f, "{} {unit}", self.value)
    }
}

/// A plain number literal: exact when it fits in 128 bits.
pub fn parse_number(text: &str) -> Result<Num, LiteralError> {
    if let Some(r) = Ratio::from_decimal(text) {
        return Ok(Num::Exact(r));
    }
    match text.parse::<f64>() {
        Ok(f) if f.is_finite() => Ok(Num::Float(f)),
        _ => Err(LiteralError::TooLarge),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn q(n: &str, u: &str) -> Quantity {
        Quantity::from_literal(n, u).expect("a valid literal")
    }

    #[test]
    fn minutes_and_seconds_add_exactly() {
        let sum = q("6", "min").value.plus(q("20", "s").value);
        assert_eq!(sum, Num::Exact(Ratio::integer(380)));
    }

    #[test]
    fn decimal_lengths_convert_exactly() {
        // 1.5 mm + 2 cm = 21.5 mm = 43/2 mm, with no rounding.
        let sum = q("1.5", "mm").value.plus(q("2", "cm").value);
        assert_eq!(sum, Num::Exact(Ratio::new(43, 2).expect("nonzero")));
        // 0.1 + 0.2 is exactly 0.3 here, unlike in binary floating point.
        let tenth = q("0.1", "m").value.plus(q("0.2", "m").value);
        assert_eq!(tenth, q("0.3", "m").value);
    }

    #[test]
    fn newtons_display_as_newtons() {
        assert_eq!(q("5", "N").to_string(), "5 N");
        assert_eq!(q("5", "N").in_unit("N"), Some(5.0));
    }

    #[test]
    fn quantities_become_unit_types_in_that_unit() {
        use labflow_cell::units::{Millimetres, MillimetresPerSecond, Newtons, Seconds};
        // 20 N is 20 newtons (the canonical unit is a thousandth of a newton).
        assert_eq!(q("20", "N").to::<Newtons>(), Some(Newtons::new(20.0)));
        assert_eq!(q("25", "cm/s").to::<MillimetresPerSecond>(), Some(MillimetresPerSecond::new(250.0)));
        assert_eq!(q("2", "min").to::<Seconds>(), Some(Seconds::new(120.0)));
        assert_eq!(q("1.5", "m").to::<Millimetres>(), Some(Millimetres::new(1500.0)));
        // A force is not a length.
        assert_eq!(q("20", "N").to::<Millimetres>(), None);
    }

    #[test]
    fn radians_become_degrees() {
        let half_turn = q("3.141592653589793", "rad");
        assert!((half_turn.canonical() - 180.0).abs() < 1e-9);
        assert!(!half_turn.value.is_exact());
    }

    #[test]
    fn speeds_and_dimensions_compose() {
        assert_eq!(Dim::LENGTH.per(Dim::DURATION), Some(Dim::SPEED));
        assert_eq!(q("0.25", "m/s").canonical(), 250.0);
        assert_eq!(Dim::MASS.times(Dim::ACCELERATION), Some(Dim::FORCE));
        assert_eq!(Dim::LENGTH.times(Dim::LENGTH).map(Dim::name).as_deref(), Some("area"));
    }

    #[test]
    fn exponents_never_wrap_or_clamp() {
        // mm^127 · mm is past the range: refused, not clamped to mm^127.
        let most = Dim([127, 0, 0, 0, 0]);
        assert_eq!(most.times(Dim::LENGTH), None);
        // mm^-128 / mm likewise.
        assert_eq!(Dim([-128, 0, 0, 0, 0]).per(Dim::LENGTH), None);
        // A saturating product would make mm^200 / mm^126 a length: 127 − 126 = 1.
        let mut power = Dim::LENGTH;
        let mut overflowed = false;
        for _ in 1..200 {
            match power.times(Dim::LENGTH) {
                Some(p) => power = p,
                None => {
                    overflowed = true;
                    break;
                }
            }
        }
        assert!(overflowed && power == most);
    }

    #[test]
    fn overflow_degrades_to_a_double() {
        let big = Num::Exact(Ratio::integer(i128::MAX / 2));
        let product = big.times(big);
        assert!(!product.is_exact());
        assert!(product.to_f64() > 1e70);
    }

    #[test]
    fn huge_literals_are_refused() {
        let digits = "9".repeat(400);
        assert_eq!(parse_number(&digits), Err(LiteralError::TooLarge));
        assert!(matches!(parse_number(&"9".repeat(60)), Ok(Num::Float(_))));
    }

    #[test]
    fn ratios_stay_reduced() {
        let r = Ratio::new(10, -4).expect("nonzero");
        assert_eq!((r.numer(), r.denom()), (-5, 2));
        assert!(Ratio::new(1, 0).is_none());
    }
}
