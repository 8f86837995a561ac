//! DBC unit strings → SI. PLACEHOLDER: the DBC-codec work fills this in.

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

/// SI = value·factor + offset.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Conversion {
    pub factor: f64,
    pub offset: f64,
}

/// The conversion of `unit` for `q`. `wheel_radius_m` is used for linear wheel-speed units.
pub fn to_si(unit: &str, q: Quantity, wheel_radius_m: f64) -> Result<Conversion, String> {
    let _ = (unit, q, wheel_radius_m);
    Ok(Conversion {
        factor: 1.0,
        offset: 0.0,
    })
}
