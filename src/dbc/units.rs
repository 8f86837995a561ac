//! DBC unit strings → the estimator's SI units.
//!
//! Unit strings are matched after trimming and ASCII-lowercasing, with `·`, `*`, `.`, `-` and
//! spaces between the parts of a product ignored (`N·m`, `Nm`, `N.m`, `N*m`) and `²`, `^2`, `2`
//! accepted as the square (`m/s²`, `m/s^2`, `m/s2`). A unit that is not known, or known but of
//! another quantity (a wheel speed in `bar`), is an error that names the flag overriding it.

/// What a signal measures, so that its unit can be converted to the estimator's SI unit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Quantity {
    /// Wheel speed → rad/s. Linear units (km/h, m/s, mph) need the wheel radius.
    WheelSpeed,
    /// Vehicle speed → m/s.
    Speed,
    /// Brake pressure → bar.
    Pressure,
    /// Brake torque → N·m.
    Torque,
    /// Longitudinal acceleration → m/s².
    Accel,
}

impl Quantity {
    /// The command-line flag that overrides the DBC unit of this quantity.
    pub fn override_flag(self) -> &'static str {
        match self {
            Quantity::WheelSpeed => "--wheel-speed-unit",
            Quantity::Speed => "--vehicle-speed-unit",
            // The brake signal is a pressure or a torque; one flag for both (as `estimate`).
            Quantity::Pressure | Quantity::Torque => "--brake-unit",
            Quantity::Accel => "--accel-unit",
        }
    }

    /// The SI unit values are converted to.
    pub fn si_unit(self) -> &'static str {
        match self {
            Quantity::WheelSpeed => "rad/s",
            Quantity::Speed => "m/s",
            Quantity::Pressure => "bar",
            Quantity::Torque => "N·m",
            Quantity::Accel => "m/s^2",
        }
    }

    fn what(self) -> &'static str {
        match self {
            Quantity::WheelSpeed => "wheel speed",
            Quantity::Speed => "vehicle speed",
            Quantity::Pressure => "brake pressure",
            Quantity::Torque => "brake torque",
            Quantity::Accel => "acceleration",
        }
    }
}

/// SI = value·factor + offset.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Conversion {
    pub factor: f64,
    pub offset: f64,
}

impl Conversion {
    #[inline]
    pub fn apply(&self, v: f64) -> f64 {
        v * self.factor + self.offset
    }
}

/// What a unit string is: an angular speed (→ rad/s), a linear speed (→ m/s), …
#[derive(Clone, Copy, Debug, PartialEq)]
enum Kind {
    Angular(f64),
    Linear(f64),
    Pressure(f64),
    Torque(f64),
    Accel(f64),
}

const KMH: f64 = 1.0 / 3.6;
const MPH: f64 = 0.44704; // exact: 1609.344 m / 3600 s
const PSI_BAR: f64 = 6_894.757_293_168_361 / 1e5; // 1 lbf/in² in Pa, / 1e5
const G0: f64 = 9.80665;
const LBF_FT: f64 = 1.355_817_948_331_400_4; // 0.3048 m · 4.4482216152605 N

fn classify(unit: &str) -> Option<Kind> {
    let u: String = unit
        .trim()
        .to_ascii_lowercase()
        .replace('²', "^2")
        .chars()
        .filter(|c| !matches!(c, '·' | '*' | '.' | ' ' | '-' | '_' | '⋅'))
        .collect();
    let u = u.replace("^2", "2").replace("sec", "s");
    use std::f64::consts::PI;
    Some(match u.as_str() {
        "rad/s" | "rads" | "rad/s1" => Kind::Angular(1.0),
        "rpm" | "1/min" | "u/min" | "r/min" | "rev/min" => Kind::Angular(2.0 * PI / 60.0),
        "deg/s" | "°/s" => Kind::Angular(PI / 180.0),
        "rev/s" | "rps" | "1/s" | "hz" => Kind::Angular(2.0 * PI),
        "m/s" | "mps" => Kind::Linear(1.0),
        "km/h" | "kmh" | "kph" | "km/hr" => Kind::Linear(KMH),
        "mph" | "mi/h" => Kind::Linear(MPH),
        "bar" => Kind::Pressure(1.0),
        "mbar" => Kind::Pressure(1e-3),
        "pa" => Kind::Pressure(1e-5),
        "hpa" => Kind::Pressure(1e-3),
        "kpa" => Kind::Pressure(1e-2),
        "mpa" => Kind::Pressure(10.0),
        "psi" | "lbf/in2" => Kind::Pressure(PSI_BAR),
        "nm" | "newtonmeter" | "newtonmetre" => Kind::Torque(1.0),
        "knm" => Kind::Torque(1e3),
        "lbft" | "lbfft" | "ftlb" | "ftlbf" => Kind::Torque(LBF_FT),
        "m/s2" | "m/ss" | "m/s/s" | "mps2" => Kind::Accel(1.0),
        "g" => Kind::Accel(G0),
        "mg" => Kind::Accel(G0 * 1e-3),
        "ft/s2" => Kind::Accel(0.3048),
        _ => return None,
    })
}

/// The conversion of `unit` for `q`. `wheel_radius_m` is used for linear wheel-speed units
/// (a wheel's circumferential speed `v` in m/s is `ω = v / r`).
pub fn to_si(unit: &str, q: Quantity, wheel_radius_m: f64) -> Result<Conversion, String> {
    let lin = |f: f64| Conversion {
        factor: f,
        offset: 0.0,
    };
    let Some(kind) = classify(unit) else {
        return Err(format!(
            "unknown {} unit {unit:?}; give the unit with {} (e.g. {} {})",
            q.what(),
            q.override_flag(),
            q.override_flag(),
            q.si_unit()
        ));
    };
    let conv = match (q, kind) {
        (Quantity::WheelSpeed, Kind::Angular(f)) => lin(f),
        (Quantity::WheelSpeed, Kind::Linear(f)) => {
            if !(wheel_radius_m.is_finite() && wheel_radius_m > 0.0) {
                return Err(format!(
                    "wheel speed unit {unit:?} is a linear speed; converting it to rad/s needs a positive wheel radius (got {wheel_radius_m})"
                ));
            }
            lin(f / wheel_radius_m)
        }
        (Quantity::Speed, Kind::Linear(f)) => lin(f),
        (Quantity::Pressure, Kind::Pressure(f)) => lin(f),
        (Quantity::Torque, Kind::Torque(f)) => lin(f),
        (Quantity::Accel, Kind::Accel(f)) => lin(f),
        _ => {
            return Err(format!(
                "unit {unit:?} is not a {} unit; give the unit with {} (e.g. {} {})",
                q.what(),
                q.override_flag(),
                q.override_flag(),
                q.si_unit()
            ));
        }
    };
    Ok(conv)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn conv(u: &str, q: Quantity) -> f64 {
        to_si(u, q, 0.3)
            .unwrap_or_else(|e| panic!("{u}: {e}"))
            .apply(1.0)
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-12 * b.abs().max(1.0)
    }

    #[test]
    fn wheel_speeds() {
        use Quantity::WheelSpeed as W;
        assert_eq!(conv("rad/s", W), 1.0);
        // 60 rpm = 1 rev/s = 2π rad/s
        assert!(close(to_si("rpm", W, 0.3).unwrap().apply(60.0), 2.0 * PI));
        assert!(close(to_si("1/min", W, 0.3).unwrap().apply(60.0), 2.0 * PI));
        // 36 km/h = 10 m/s; at r = 0.3 m, ω = 33.33 rad/s
        assert!(close(
            to_si("km/h", W, 0.3).unwrap().apply(36.0),
            10.0 / 0.3
        ));
        assert!(close(to_si("kph", W, 0.3).unwrap().apply(36.0), 10.0 / 0.3));
        assert!(close(conv("m/s", W), 1.0 / 0.3));
        // 1 mph = 0.44704 m/s exactly
        assert!(close(conv("mph", W), 0.44704 / 0.3));
        assert!(to_si("km/h", W, 0.0).is_err());
    }

    #[test]
    fn speeds() {
        use Quantity::Speed as S;
        assert_eq!(conv("m/s", S), 1.0);
        assert!(close(to_si("km/h", S, 0.0).unwrap().apply(90.0), 25.0));
        assert!(close(to_si("MPH", S, 0.0).unwrap().apply(100.0), 44.704));
        assert!(to_si("rpm", S, 0.3).is_err());
    }

    #[test]
    fn pressures() {
        use Quantity::Pressure as P;
        assert_eq!(conv("bar", P), 1.0);
        assert!(close(to_si("kPa", P, 0.0).unwrap().apply(100.0), 1.0));
        assert!(close(to_si("KPA", P, 0.0).unwrap().apply(100.0), 1.0));
        assert!(close(to_si("MPa", P, 0.0).unwrap().apply(1.0), 10.0));
        assert!(close(to_si("Pa", P, 0.0).unwrap().apply(1e5), 1.0));
        // 1 psi = 6894.757 Pa = 0.06894757 bar; 14.5038 psi ≈ 1 bar
        assert!(close(conv("psi", P), 0.068_947_572_931_683_6));
        assert!((to_si("psi", P, 0.0).unwrap().apply(14.503_773_773) - 1.0).abs() < 1e-9);
    }

    #[test]
    fn torques() {
        use Quantity::Torque as T;
        for u in ["N·m", "Nm", "N.m", "N*m", "N m", "nm", "N-m"] {
            assert_eq!(conv(u, T), 1.0, "{u}");
        }
        assert_eq!(conv("kNm", T), 1000.0);
    }

    #[test]
    fn accelerations() {
        use Quantity::Accel as A;
        for u in ["m/s^2", "m/s²", "m/s2", "m/s/s", "m/sec^2"] {
            assert_eq!(conv(u, A), 1.0, "{u}");
        }
        assert_eq!(conv("g", A), 9.80665);
    }

    #[test]
    fn unknown_or_wrong_units_name_the_flag() {
        let e = to_si("furlong/fortnight", Quantity::WheelSpeed, 0.3).unwrap_err();
        assert!(e.contains("--wheel-speed-unit"), "{e}");
        let e = to_si("", Quantity::Pressure, 0.3).unwrap_err();
        assert!(e.contains("--brake-unit"), "{e}");
        let e = to_si("bar", Quantity::WheelSpeed, 0.3).unwrap_err();
        assert!(
            e.contains("not a wheel speed unit") && e.contains("--wheel-speed-unit"),
            "{e}"
        );
        let e = to_si("km/h", Quantity::Torque, 0.3).unwrap_err();
        assert!(e.contains("--brake-unit"), "{e}");
        let e = to_si("rpm", Quantity::Speed, 0.3).unwrap_err();
        assert!(e.contains("--vehicle-speed-unit"), "{e}");
    }
}
