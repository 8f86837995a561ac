//! Monte Carlo validation harness, above `ekf` and `sim`: simulate a run on a [`Plant`],
//! feed its measurements straight into a filter from a [`FilterFactory`] (no CAN in
//! between), compare with the truth ([`metrics`]). Used by `canekf validate` and by the
//! accuracy tests.
//!
//! - [`feed`]: simulator samples → measurements.
//! - [`quarter`]: the single-tyre plant ([`crate::sim`]) and the quarter-car filters
//!   (`paper`, `bank`).
//! - [`car`]: the two-axle car plant ([`crate::sim::car`]) and the whole-car filter.
//! - [`metrics`]: the figures over a set of runs.

pub mod car;
pub mod feed;
pub mod metrics;
pub mod quarter;

pub use metrics::{
    CLAIM_P, MASS_TIMES, Metrics, Row, RunResult, SETTLE_BAND_PCT, claimed, evaluate, nees_band,
    nees_series, settle_time,
};
pub use quarter::{QuarterFilters, QuarterPlant, run_one};

use crate::ekf::bank::BankConfig;
use crate::ekf::paper::PaperConfig;
use crate::ekf::{Estimate, Measurement, Summary};
use crate::error::Result;
use crate::sim::rng::Rng;
use crate::sim::{SensorSpec, SimConfig, TruthRow};
use crate::surface::{CoefficientSet, Road, Surface};
use crate::vehicle::Vehicle;

/// A simulated vehicle the harness can run.
pub trait Plant {
    /// Simulate `spec`: every measurement the filter is given (time-ordered) goes to
    /// `on_meas`, and the truth at every wheel-speed instant to `on_truth`. Returns the
    /// brake onset time (s).
    fn simulate(
        &self,
        spec: &RunSpec,
        on_meas: &mut dyn FnMut(&Measurement),
        on_truth: &mut dyn FnMut(&TruthRow),
    ) -> Result<f64>;
}

/// Builds the filter of one run (told the run's priors and sensor noise).
pub trait FilterFactory {
    fn build(&self, spec: &RunSpec) -> Box<dyn ValidatedFilter>;
}

/// The reported [ω, v, μ, m] and its covariance, with the most probable class's
/// brake-torque estimate and σ: what the NEES and the torque check need.
pub type ReportedState = (nalgebra::Vector4<f64>, nalgebra::Matrix4<f64>, (f64, f64));

/// A filter under validation: an [`crate::ekf::Estimator`] plus what the consistency
/// figures read from it.
pub trait ValidatedFilter {
    fn step(&mut self, m: &Measurement) -> Option<Estimate>;
    /// The state the NEES is computed on (`None`: no NEES for this filter).
    fn reported(&self) -> Option<ReportedState> {
        None
    }
    fn summary(&self) -> Summary;
}

/// Simulate one run on `plant`, filter it with a filter from `filters`, pair every estimate
/// with the truth of its instant.
pub fn run_with(
    plant: &dyn Plant,
    filters: &dyn FilterFactory,
    spec: &RunSpec,
) -> Result<RunResult> {
    let mut filter = filters.build(spec);
    let mut ests: Vec<(Estimate, Option<ReportedState>)> = Vec::new();
    let mut truth: Vec<TruthRow> = Vec::new();
    let onset = plant.simulate(
        spec,
        &mut |m| {
            if let Some(e) = filter.step(m) {
                let st = filter.reported();
                ests.push((e, st));
            }
        },
        &mut |t| truth.push(*t),
    )?;
    let summary = filter.summary();
    let mut j = 0;
    let mut rows = Vec::with_capacity(ests.len());
    for (est, st) in ests {
        // The truth of the estimate's instant: the last row at or before it.
        while j + 1 < truth.len() && truth[j + 1].t <= est.t + 1e-9 {
            j += 1;
        }
        let Some(truth) = truth.get(j).copied() else {
            break;
        };
        let torque = st.map(|(_, _, (tb, sd))| (tb - truth.brake_torque, sd));
        let err = st.map(|(x, p, _)| {
            let t = nalgebra::Vector4::new(truth.omega, truth.v, truth.mu, spec.mass_true);
            (x - t, p)
        });
        let nees = err.and_then(|(e, p4)| p4.cholesky().map(|c| e.dot(&c.solve(&e))));
        let nees_parts = err.map(|(e, p4)| std::array::from_fn(|i| e[i] * e[i] / p4[(i, i)]));
        rows.push(Row {
            est,
            truth,
            nees,
            nees_parts,
            torque,
        });
    }
    Ok(RunResult {
        spec: spec.clone(),
        onset,
        rows,
        summary,
    })
}

/// Which filter to validate.
#[derive(Clone, Copy, Debug, PartialEq)]
#[allow(clippy::large_enum_variant)] // one per run, copied a few times: boxing buys nothing
pub enum FilterChoice {
    /// The paper's filter, told the true road class.
    Paper(PaperConfig),
    Bank(BankConfig),
}

/// How the simulated driver brakes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Braking {
    /// The simulator's slip controller at the surface's target slip (near the peak).
    #[default]
    SlipControl,
    /// A deceleration request (reached at the simulator's jerk, then held [`DECEL_HOLD_S`])
    /// at a level drawn per run from the run's `decel_range` (default [`DECEL_RANGE`]):
    /// everyday braking, far below every curve's peak.
    Decel,
    /// Open-loop pressure ramp (50 bar/s), then held at a pressure giving a deceleration of
    /// 15–50 % of the surface's peak friction (drawn per run): everyday braking, below
    /// every curve's peak.
    RampHold,
    /// Pressure ramp at 100 bar/s to 200 bar: through the peak to wheel lock.
    Lock,
}

impl Braking {
    pub fn name(self) -> &'static str {
        match self {
            Braking::SlipControl => "slip-control",
            Braking::Decel => "decel",
            Braking::RampHold => "ramp-hold",
            Braking::Lock => "lock",
        }
    }
}

/// One Monte Carlo run.
#[derive(Clone, Debug, PartialEq)]
pub struct RunSpec {
    pub surface: Surface,
    pub friction_scale: f64,
    pub mass_true: f64,
    /// The estimator's initial mass guess (the vehicle file's `mass_kg`).
    pub mass_guess: f64,
    /// The filter's prior σ of the mass (kg) and of the friction scale: the spread the
    /// Monte Carlo draws the guess and the scale from ([`MASS_GUESS_SPREAD`],
    /// [`FRICTION_SCALE_RANGE`]), so that the NEES measures consistency (it does only when
    /// the truth is drawn from the prior). `canekf estimate` uses the vehicle file's
    /// `mass_sd_kg` and σ_s = 0.1 instead.
    pub mass_prior_sd: f64,
    pub scale_prior_sd: f64,
    pub seed: u64,
    pub sensors: Vec<SensorSpec>,
    /// True brake gain / the vehicle file's gain (1.0 = calibrated). With ≠ 1 the filter gets
    /// T_b = k_file · p_measured while the plant brakes with k_file · factor · p.
    pub gain_factor: f64,
    pub filter: FilterChoice,
    /// Free rolling before the brake is applied (s); `None` = the simulator's default, 0.2 s.
    pub brake_onset_s: Option<f64>,
    pub braking: Braking,
    /// The simulated road's coefficient set and an optional move toward another class
    /// ([`Road`]); the filter always assumes Table 1.
    pub coefficients: CoefficientSet,
    pub toward: Option<(Surface, f64)>,
    /// Road grade (rise over run, + uphill) for plants that model it; `None`: drawn per run
    /// ([`RunSpec::regime_draws`]). The quarter car's road is flat.
    pub grade: Option<f64>,
    /// The range the deceleration request of [`Braking::Decel`] is drawn from (m/s²).
    pub decel_range: (f64, f64),
    /// The range the two-axle car's pedal transfer is drawn from (s): the driver lifts off
    /// the accelerator and coasts this long (engine drag, no drive) before the brake
    /// ([`PEDAL_TRANSFER_RANGE`]; `(0, 0)`: cruise straight into the brake). The quarter
    /// car has no drive and ignores it.
    pub pedal_transfer: (f64, f64),
}

/// The deceleration request levels of [`Braking::Decel`] (m/s²).
pub const DECEL_RANGE: (f64, f64) = (1.0, 3.0);
/// A [`Braking::Decel`] request is capped at this fraction of the road's peak deceleration
/// μ*·g (snow's 1.9 m/s² cannot give 3 m/s²).
pub const DECEL_MAX_OF_PEAK: f64 = 0.7;
/// How long a [`Braking::Decel`] request is held (s).
pub const DECEL_HOLD_S: f64 = 3.0;

/// The two-axle car's pedal transfer, accelerator released to brake applied (s): a driver's
/// foot moves between the pedals in 0.2–1 s, so the car coasts in gear before every brake
/// onset of the protocol.
pub const PEDAL_TRANSFER_RANGE: (f64, f64) = (0.3, 0.8);

/// The grade the two-axle car's runs are drawn from (±6 %).
pub const GRADE_RANGE: f64 = 0.06;

/// The initial mass guess is drawn uniformly within ±this fraction of the true mass.
pub const MASS_GUESS_SPREAD: f64 = 0.3;
/// The true friction scale is drawn uniformly from this range.
pub const FRICTION_SCALE_RANGE: (f64, f64) = (0.9, 1.1);

/// Standard deviation of a uniform distribution over [a, b].
fn uniform_sd(a: f64, b: f64) -> f64 {
    (b - a) / 12f64.sqrt()
}

impl RunSpec {
    /// Prior σ of the mass matched to the guess spread (17.3 % of the mass).
    pub fn protocol_mass_sd(mass: f64) -> f64 {
        mass * uniform_sd(-MASS_GUESS_SPREAD, MASS_GUESS_SPREAD)
    }

    /// Prior σ of the friction scale matched to [`FRICTION_SCALE_RANGE`] (0.058).
    pub fn protocol_scale_sd() -> f64 {
        uniform_sd(FRICTION_SCALE_RANGE.0, FRICTION_SCALE_RANGE.1)
    }

    /// The simulated road of this run.
    pub fn road(&self) -> Road {
        Road {
            surface: self.surface,
            set: self.coefficients,
            toward: self.toward,
        }
    }

    /// The draws of a run's braking regime, from their own stream of the run's seed (so that
    /// the protocol's draws, and the slip-controlled runs, stay as they were): the hold
    /// fraction of ramp-hold braking (15–50 % of the peak friction), the deceleration request
    /// of decel braking (m/s², uniform on `decel_range`), the grade (uniform on
    /// ±[`GRADE_RANGE`]), the pedal transfer (s, uniform on `pedal_transfer`; drawn last, so
    /// the draws before it are those of the runs without it).
    pub fn regime_draws(&self) -> RegimeDraws {
        let decel = self.decel_range;
        let mut rng = Rng::new(self.seed ^ 0x5eed_4a11);
        let hold_fraction = 0.15 + 0.35 * rng.uniform();
        let decel_mps2 = decel.0 + (decel.1 - decel.0) * rng.uniform();
        let drawn = GRADE_RANGE * (2.0 * rng.uniform() - 1.0);
        let (lo, hi) = self.pedal_transfer;
        let coast_s = lo + (hi - lo) * rng.uniform();
        RegimeDraws {
            hold_fraction,
            decel_mps2,
            grade: self.grade.unwrap_or(drawn),
            coast_s,
        }
    }
}

/// See [`RunSpec::regime_draws`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RegimeDraws {
    pub hold_fraction: f64,
    pub decel_mps2: f64,
    pub grade: f64,
    /// The two-axle car's coast between accelerator and brake (s).
    pub coast_s: f64,
}

impl RunSpec {
    /// The default scenario on `surface` with the default sensors and the bank, tier A (the
    /// filter's torque is exact, so no brake-calibration term in the mass σ).
    pub fn new(surface: Surface, seed: u64) -> RunSpec {
        RunSpec {
            surface,
            friction_scale: 1.0,
            mass_true: Vehicle::default().mass_kg,
            mass_guess: Vehicle::default().mass_kg,
            mass_prior_sd: RunSpec::protocol_mass_sd(Vehicle::default().mass_kg),
            scale_prior_sd: RunSpec::protocol_scale_sd(),
            seed,
            sensors: SimConfig::default_sensors(),
            gain_factor: 1.0,
            filter: FilterChoice::Bank(BankConfig::tier_a()),
            brake_onset_s: None,
            braking: Braking::SlipControl,
            coefficients: CoefficientSet::Table1,
            toward: None,
            grade: None,
            decel_range: DECEL_RANGE,
            pedal_transfer: PEDAL_TRANSFER_RANGE,
        }
    }
}

/// The next run of the `canekf validate` protocol on `surface`: friction scale uniform on
/// [`FRICTION_SCALE_RANGE`], initial mass guess uniform within ±[`MASS_GUESS_SPREAD`] of the
/// vehicle file's mass (the truth), the filter's priors matched to those spreads, and a
/// fresh noise seed, all drawn from `rng` in that order.
pub fn draw_run(
    rng: &mut Rng,
    surface: Surface,
    vehicle: &Vehicle,
    sensors: &[SensorSpec],
    gain_factor: f64,
    filter: FilterChoice,
) -> RunSpec {
    let (lo, hi) = FRICTION_SCALE_RANGE;
    RunSpec {
        surface,
        friction_scale: lo + (hi - lo) * rng.uniform(),
        mass_true: vehicle.mass_kg,
        mass_guess: vehicle.mass_kg * (1.0 + MASS_GUESS_SPREAD * (2.0 * rng.uniform() - 1.0)),
        mass_prior_sd: RunSpec::protocol_mass_sd(vehicle.mass_kg),
        scale_prior_sd: RunSpec::protocol_scale_sd(),
        seed: rng.next_u64(),
        sensors: sensors.to_vec(),
        gain_factor,
        filter,
        brake_onset_s: None,
        braking: Braking::SlipControl,
        coefficients: CoefficientSet::Table1,
        toward: None,
        grade: None,
        decel_range: DECEL_RANGE,
        pedal_transfer: PEDAL_TRANSFER_RANGE,
    }
}
