//! Closed-loop braking simulator: quarter-car plant (Burckhardt tyre), hydraulic brake
//! actuator with lag and delay, discrete 2-DOF PID slip controller, sensors with noise.
//! It produces sensor samples and ground truth; `commands::simulate` turns the samples into
//! CAN frames through the DBC encoder and the log writers.
//! PLACEHOLDER: the simulator work fills this module in behind the same interface.

use crate::surface::Surface;
use crate::vehicle::Vehicle;

/// How the brake is applied.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum BrakeMode {
    /// PID slip controller holding the target slip.
    Pid,
    /// Open-loop pressure ramp at `ramp_bar_per_s` up to `p_max_bar`.
    Ramp,
}

/// Which sensor message a sample belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, clap::ValueEnum)]
pub enum SensorKind {
    /// The four wheel speeds (rad/s): FL (braked), FR, RL, RR.
    WheelSpeeds,
    /// Brake pressure (bar) and brake torque (N·m).
    Brake,
    /// Reference vehicle speed (m/s).
    VehicleSpeed,
    /// Longitudinal specific force (m/s², positive forward).
    Accel,
}

/// One sensor: its rate and white-noise standard deviation (in the sample's SI unit).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorSpec {
    pub kind: SensorKind,
    pub rate_hz: f64,
    pub noise_sd: f64,
}

/// Simulation settings (vehicle parameters come from [`Vehicle`]).
#[derive(Clone, Debug, PartialEq)]
pub struct SimConfig {
    pub surface: Surface,
    /// Scale on the surface's friction curve (1.0 = the table's curve).
    pub friction_scale: f64,
    /// True quarter mass (kg).
    pub mass_kg: f64,
    /// Initial speed (m/s).
    pub v0: f64,
    /// Free rolling before the brake command starts (s).
    pub brake_onset_s: f64,
    pub brake: BrakeMode,
    pub target_slip: f64,
    pub ramp_bar_per_s: f64,
    pub p_max_bar: f64,
    /// Actuator first-order lag τ (s) and transport delay T (s).
    pub actuator_tau_s: f64,
    pub actuator_delay_s: f64,
    /// PID gains (bar per unit slip, …), setpoint weights, derivative filter N, sample time.
    pub pid: PidGains,
    /// Integration step (s), ≤ 1e-4.
    pub dt: f64,
    /// Stop when v falls below this (m/s).
    pub v_stop: f64,
    /// Stop at this time at the latest (s).
    pub duration_s: f64,
    pub sensors: Vec<SensorSpec>,
    pub seed: u64,
}

/// Discrete 2-DOF PID: u = Kp(b·r − y) + Ki∫(r − y) + Kd·D[c·r − y] with a filtered
/// derivative (coefficient N), anti-windup, output limits 0..p_max.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PidGains {
    pub kp: f64,
    pub ki: f64,
    pub kd: f64,
    pub b: f64,
    pub c: f64,
    pub n: f64,
    pub ts: f64,
}

/// One sensor reading. `values` holds the wheel speeds FL, FR, RL, RR for
/// [`SensorKind::WheelSpeeds`]; [pressure_bar, torque_nm] for [`SensorKind::Brake`];
/// the single value in `values[0]` otherwise.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    pub t: f64,
    pub kind: SensorKind,
    pub values: [f64; 4],
}

/// Ground truth at one instant (SI units).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct TruthRow {
    pub t: f64,
    pub omega: f64,
    pub v: f64,
    pub slip: f64,
    pub mu: f64,
    pub mass: f64,
    pub brake_torque: f64,
    pub brake_pressure: f64,
    pub surface: Surface,
}

/// Run the simulation, calling `on_sample` for every sensor reading (in time order) and
/// `on_truth` at every wheel-speed sample instant.
pub fn run(
    cfg: &SimConfig,
    vehicle: &Vehicle,
    on_sample: &mut dyn FnMut(&Sample),
    on_truth: &mut dyn FnMut(&TruthRow),
) {
    let _ = (cfg, vehicle, on_sample, on_truth);
}

impl SimConfig {
    /// PLACEHOLDER defaults for a surface.
    pub fn for_surface(surface: Surface) -> SimConfig {
        SimConfig {
            surface,
            friction_scale: 1.0,
            mass_kg: 350.0,
            v0: 25.0,
            brake_onset_s: 0.2,
            brake: BrakeMode::Pid,
            target_slip: 0.1,
            ramp_bar_per_s: 200.0,
            p_max_bar: 200.0,
            actuator_tau_s: 0.01,
            actuator_delay_s: 0.005,
            pid: PidGains {
                kp: 0.0,
                ki: 0.0,
                kd: 0.0,
                b: 1.0,
                c: 0.0,
                n: 10.0,
                ts: 0.01,
            },
            dt: 1e-4,
            v_stop: 1.0,
            duration_s: 10.0,
            sensors: Self::default_sensors(),
            seed: 1,
        }
    }

    /// PLACEHOLDER default sensors.
    pub fn default_sensors() -> Vec<SensorSpec> {
        vec![]
    }
}
