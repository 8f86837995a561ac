//! The quarter bank's protocol draws as `canekf validate` makes them (mass guess ±30 %,
//! friction scale 0.9–1.1, the bank at tier A), shared by the bank's regime and health tests.
#![allow(dead_code)]

use canekf::ekf::bank::BankConfig;
use canekf::sim::rng::Rng;
use canekf::sim::{SensorKind, SensorSpec};
use canekf::surface::Surface;
use canekf::validation::{FilterChoice, RunSpec, draw_run};
use canekf::vehicle::Vehicle;

/// Wheel speed, brake torque and a_x at their default rates and noise.
pub fn with_ax() -> Vec<SensorSpec> {
    [
        SensorKind::WheelSpeeds,
        SensorKind::Brake,
        SensorKind::Accel,
    ]
    .into_iter()
    .map(SensorSpec::default_for)
    .collect()
}

/// The next draw of `surface` from `rng`, as `canekf validate` draws it for the bank filter.
pub fn draw_bank(
    rng: &mut Rng,
    surface: Surface,
    vehicle: &Vehicle,
    sensors: &[SensorSpec],
) -> RunSpec {
    draw_run(
        rng,
        surface,
        vehicle,
        sensors,
        1.0,
        FilterChoice::Bank(BankConfig::tier_a()),
    )
}
