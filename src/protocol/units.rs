//! The units a launcher's DBC may give its signals in, and their factor to SI. A bought sensor
//! reports bar or psi, an encoder mm or counts of µm; the bench computes in Pa and m.

/// What a unit measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dimension {
    Pressure,
    Length,
    Acceleration,
}

/// A unit's dimension and factor to SI (`value_si = value × factor`), or None for a unit this
/// table does not know. Spellings as DBCs write them (`Pa`, `kPa`, `bar`, `mm`, `um`, `µm`,
/// `m/s^2`, `m/s²`, `g`).
pub fn to_si(unit: &str) -> Option<(Dimension, f64)> {
    use Dimension::*;
    Some(match unit.trim() {
        "Pa" => (Pressure, 1.0),
        "kPa" => (Pressure, 1e3),
        "MPa" => (Pressure, 1e6),
        "bar" => (Pressure, 1e5),
        "mbar" => (Pressure, 1e2),
        "psi" => (Pressure, 6_894.757_293_168),
        "m" => (Length, 1.0),
        "mm" => (Length, 1e-3),
        "um" | "µm" => (Length, 1e-6),
        "m/s^2" | "m/s²" | "m/s2" => (Acceleration, 1.0),
        // Standard gravity, by definition (the same as model::STANDARD_GRAVITY_MPS2).
        "g" => (Acceleration, 9.806_65),
        _ => return None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn units_convert_to_si() {
        assert_eq!(to_si("bar"), Some((Dimension::Pressure, 1e5)));
        assert_eq!(to_si(" mm "), Some((Dimension::Length, 1e-3)));
        assert!((to_si("psi").unwrap().1 - 6894.757).abs() < 1e-3);
        assert_eq!(to_si("degC"), None);
        assert_eq!(to_si(""), None);
    }
}
