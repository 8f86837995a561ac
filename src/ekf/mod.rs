//! Estimators behind one trait. The pipeline feeds [`Measurement`]s in time order; every
//! wheel-speed measurement yields one [`Estimate`] row of the track.

use crate::surface::Surface;

/// What a measurement is. All values in SI units (rad/s, N·m, m/s, m/s²).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum MeasKind {
    /// Braked wheel's angular speed ω (rad/s).
    WheelSpeed,
    /// Brake torque T_b (N·m): an input, held until the next one (zero-order hold).
    BrakeTorque,
    /// Reference vehicle speed v_ref (m/s).
    VehicleSpeed,
    /// Longitudinal specific force a_x (m/s², positive forward).
    Accel,
}

/// One decoded, SI-converted measurement.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Measurement {
    /// Time in seconds (the log's time base).
    pub t: f64,
    pub kind: MeasKind,
    pub value: f64,
}

/// The estimate after a wheel-speed update: one row of the track CSV.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Estimate {
    pub t: f64,
    pub omega: f64,
    pub v: f64,
    pub slip: f64,
    pub mu: f64,
    pub mass: f64,
    pub omega_sd: f64,
    pub v_sd: f64,
    pub slip_sd: f64,
    pub mu_sd: f64,
    pub mass_sd: f64,
    /// Most probable road class (the given one for single-model filters).
    pub surface: Surface,
    /// Class probabilities in [`Surface::ALL`] order.
    pub p_surface: [f64; 4],
    /// Normalised innovation squared of the wheel-speed update.
    pub nis: f64,
    /// False when the consistency monitor says the estimate has not converged.
    pub healthy: bool,
}

/// A filter over the quarter-car braking model.
pub trait Estimator {
    /// Feed one measurement (time-ordered). Returns a track row for wheel-speed measurements.
    fn step(&mut self, m: &Measurement) -> Option<Estimate>;
    /// Short name for summaries (`paper`, `bank`).
    fn name(&self) -> &'static str;
}
