//! The two-axle car plant ([`crate::sim::car`]) for the harness: the run's road, mass,
//! grade and braking regime on a car's parameters, the cruise and the pedal transfer's coast
//! before the brake; the four wheel speeds, the total brake torque, a_x and v_ref as
//! measurements.

use super::quarter::Plain;
use super::{Braking, FilterFactory, Plant, RunSpec, ValidatedFilter};
use crate::ekf::car::{CarConfig as CarFilterConfig, CarFilter};
use crate::ekf::quarter::G;
use crate::ekf::{MeasKind, Measurement};
use crate::error::{Error, Result};
use crate::sim::car::{self, BrakeCmd, CarConfig, CarParams, CarSensor, GradeProfile};
use crate::sim::{SensorKind, TruthRow, default_target_slip};
use crate::vehicle::{BrakeSignal, CarVehicle};

/// Step of the simulated wheel-speed signals (rad/s), as the Ford's (0.04 rad/s).
pub const WHEEL_SPEED_QUANTUM: f64 = 0.04;

/// The whole-car filter's force-model error on the simulator (fraction of w·F per a_x
/// sample; 0.1 per 50-ms block of 6 samples).
pub const SIM_FORCE_ERROR: f64 = 0.25;

/// Braking ends after this long at the latest (s), as the quarter car's 30 s: a gentle
/// hold on a low-friction downhill road need not stop the car.
pub const MAX_BRAKING_S: f64 = 30.0;

/// The two-axle car simulator on a car's parameters (`mass_kg` is replaced by each run's).
pub struct CarPlant {
    pub params: CarParams,
}

impl CarPlant {
    pub fn new(params: CarParams) -> CarPlant {
        CarPlant { params }
    }

    /// The simulator settings and car parameters of a run.
    pub fn config(&self, spec: &RunSpec) -> Result<(CarConfig, CarParams)> {
        let road = spec.road();
        let curve = road.curve().ok_or_else(|| {
            Error::input(format!(
                "coefficient set {} has no curve for {}",
                spec.coefficients.name(),
                spec.surface
            ))
        })?;
        let params = CarParams {
            mass_kg: spec.mass_true,
            brake_gain_front_nm_per_bar: self.params.brake_gain_front_nm_per_bar * spec.gain_factor,
            brake_gain_rear_nm_per_bar: self.params.brake_gain_rear_nm_per_bar * spec.gain_factor,
            ..self.params
        };
        let draws = spec.regime_draws();
        let peak = spec.friction_scale * curve.peak_mu() * G;
        let onset = spec.brake_onset_s.unwrap_or(0.2);
        let gain = params.total_brake_gain();
        let (cmd, duration) = match spec.braking {
            Braking::SlipControl => (
                BrakeCmd::Slip {
                    target: default_target_slip(spec.surface),
                },
                None,
            ),
            Braking::Decel => {
                let a = draws.decel_mps2.min(super::DECEL_MAX_OF_PEAK * peak);
                (BrakeCmd::driver(a), Some(0.4 + super::DECEL_HOLD_S))
            }
            Braking::RampHold => {
                let force = draws.hold_fraction * peak * spec.mass_true;
                let hold = force * params.wheel_radius_m / gain;
                (BrakeCmd::ramp_hold(50.0, hold), Some(MAX_BRAKING_S))
            }
            Braking::Lock => (
                BrakeCmd::ramp_hold(100.0, params.p_max_bar),
                Some(MAX_BRAKING_S),
            ),
        };
        let sensors = spec
            .sensors
            .iter()
            .map(|s| {
                let kind = match s.kind {
                    SensorKind::Brake => SensorKind::BrakeTotal,
                    k => k,
                };
                let mut c = CarSensor::new(crate::sim::SensorSpec { kind, ..*s });
                if kind == SensorKind::WheelSpeeds {
                    c.quantum = WHEEL_SPEED_QUANTUM;
                }
                if kind == SensorKind::BrakeTotal {
                    // The quarter sensor's noise is in bar: the same in N·m of the total.
                    c.spec.noise_sd = s.noise_sd * gain;
                }
                c
            })
            .collect();
        let mut cfg = CarConfig::braking(25.0, onset, cmd, duration);
        // The pedal transfer: accelerator released, the car coasts in gear, then the brake.
        if draws.coast_s > 0.0 {
            cfg.phases.insert(
                1,
                car::Phase::new(car::PhaseKind::Coast).for_s(draws.coast_s),
            );
        }
        cfg.road = car::Road {
            curve_left: curve,
            curve_right: curve,
            ..car::Road::uniform(spec.surface, spec.friction_scale)
        };
        cfg.grade = GradeProfile::constant(100.0 * draws.grade);
        cfg.sensors = sensors;
        cfg.seed = spec.seed;
        Ok((cfg, params))
    }
}

impl Plant for CarPlant {
    fn simulate(
        &self,
        spec: &RunSpec,
        on_meas: &mut dyn FnMut(&Measurement),
        on_truth: &mut dyn FnMut(&TruthRow),
    ) -> Result<f64> {
        let (cfg, params) = self.config(spec)?;
        // The brake onset: the cruise, then the pedal transfer's coast.
        let onset = spec.brake_onset_s.unwrap_or(0.2) + spec.regime_draws().coast_s.max(0.0);
        // The filter reads the torque signal as calibrated: the plant brakes gain_factor
        // harder than the signal says.
        let signal_scale = 1.0 / spec.gain_factor;
        car::run(
            &cfg,
            &params,
            &mut |s| {
                let t = s.t;
                match s.kind {
                    SensorKind::WheelSpeeds => {
                        for (i, w) in s.values.iter().enumerate() {
                            if let Some(kind) = wheel_kind(i) {
                                on_meas(&Measurement { t, kind, value: *w });
                            }
                        }
                    }
                    SensorKind::BrakeTotal => on_meas(&Measurement {
                        t,
                        kind: MeasKind::BrakeTorque,
                        value: s.values[0] * signal_scale,
                    }),
                    SensorKind::Accel => on_meas(&Measurement {
                        t,
                        kind: MeasKind::Accel,
                        value: s.values[0],
                    }),
                    SensorKind::VehicleSpeed => on_meas(&Measurement {
                        t,
                        kind: MeasKind::VehicleSpeed,
                        value: s.values[0],
                    }),
                    SensorKind::Brake | SensorKind::WheelSpeedsKph => {}
                }
            },
            &mut |c| {
                on_truth(&TruthRow {
                    t: c.t,
                    omega: c.omega_fl,
                    v: c.v,
                    slip: c.slip_fl,
                    mu: c.mu,
                    mass: c.mass,
                    brake_torque: c.brake_torque,
                    brake_pressure: c.brake_pressure,
                    surface: c.surface,
                })
            },
        )?;
        Ok(onset)
    }
}

/// The measurement kind of wheel `i` (FL, FR, RL, RR).
fn wheel_kind(i: usize) -> Option<MeasKind> {
    u8::try_from(i).ok().map(MeasKind::wheel)
}

/// The whole-car filter ([`CarFilter`]) on a car vehicle file, told the run's mass prior and
/// the sensors' noise; the brake signal is the simulator's total torque.
pub struct CarFilters {
    pub car: CarVehicle,
    pub cfg: CarFilterConfig,
}

impl CarFilters {
    pub fn new(car: &CarVehicle) -> CarFilters {
        CarFilters {
            car: car.clone(),
            // The simulator's force model is exact but for load transfer and slip: 10 % of
            // w·F per block, where real logs need 30 % per sample (torque-signal timing,
            // pitch).
            cfg: CarFilterConfig {
                force_error: SIM_FORCE_ERROR,
                ..CarFilterConfig::default()
            },
        }
    }
}

impl FilterFactory for CarFilters {
    fn build(&self, spec: &RunSpec) -> Box<dyn ValidatedFilter> {
        let noise = |k: SensorKind| {
            spec.sensors
                .iter()
                .find(|s| s.kind == k)
                .map(|s| s.noise_sd)
        };
        let car = CarVehicle {
            mass_kg: spec.mass_guess,
            mass_sd_kg: spec.mass_prior_sd,
            brake_signal: BrakeSignal::Torque,
            ..self.car.clone()
        };
        let r = car.wheel_radius_m;
        let cfg = CarFilterConfig {
            wheel_speed_sd: noise(SensorKind::WheelSpeeds)
                .map_or(self.cfg.wheel_speed_sd, |sd| sd * r),
            ax_sd: noise(SensorKind::Accel).unwrap_or(self.cfg.ax_sd),
            // The plant's total-torque signal: the quarter sensor's bar noise times the
            // total gain (CarPlant::config).
            brake_sd_nm: noise(SensorKind::Brake).map_or(self.cfg.brake_sd_nm, |sd| {
                sd * crate::sim::car::CarParams {
                    ..self.car.sim_params()
                }
                .total_brake_gain()
            }),
            ..self.cfg
        };
        Box::new(Plain(CarFilter::new(&car, cfg)))
    }
}
