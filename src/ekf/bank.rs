//! The multiple-model bank (`--filter bank`, the default): one EKF per road class, each with
//! state x = [ω, v, s, m, b_a, T_b, Ṫ_b] — s a friction scale on that class's Burckhardt
//! curve, b_a the accelerometer bias, T_b the brake torque and Ṫ_b its rate (the measured
//! torque, smoothed by the filter) — run side by side on the same measurements. Class
//! probabilities come from the innovation likelihoods (floored so that no model dies); with
//! `imm` the models are mixed every step through a Markov switching matrix (roads that change
//! within a stop).
//!
//! Measurements (each a sequential scalar update; all optional except ω): wheel speed ω,
//! vehicle speed v_ref, longitudinal specific force a_x = −g s μ(λ) + b_a, and the brake torque
//! (the input, carried as an integrated random walk so that its sensor noise is filtered
//! rather than integrated into ω and the torque path between samples is a ramp rather than a
//! step). See docs/ESTIMATOR.md.

use super::core::{CoreConfig, Ekf, Matrix, Model, Row, Vector, floor_eigen, rts};
use super::events::{EventEdge, Tally, sanitize};
use super::quarter::G;
pub use super::quarter::{N, QuarterModel, from_physical, to_physical};
use super::{Estimate, Estimator, MeasKind, Measurement, Summary};
use crate::surface::{Burckhardt, Surface};
use crate::vehicle::Vehicle;
use nalgebra::{Matrix5, Vector5};

/// The quarter-car model of one road class (its former name).
pub type BankModel = QuarterModel;

/// The bank over the quarter-car model (`--filter bank`).
pub type BankFilter = Bank<N, QuarterModel>;

/// Number of road classes.
const K: usize = 4;

/// The NIS a torque sample that the gate would reject is given by inflating the torque
/// variance ([`Bank::follow_torque`]).
const TORQUE_FOLLOW_NIS: f64 = 9.0;

/// Torque-rate change detection ([`Bank::torque_manoeuvre`]): the window of torque samples
/// and the threshold (normal quantile) on the sum of their normalised innovations.
const TORQUE_MANOEUVRE_N: usize = 4;
const TORQUE_MANOEUVRE_Z: f64 = 4.5;

/// Relative σ added to every class's friction scale when the wheel locks
/// ([`Bank::open_sliding_scale`]).
const LOCK_SCALE_SD: f64 = 0.25;

/// What the bank needs from the model of one road class, beyond the EKF's [`Model`]: which
/// states mean what, the change between the internal coordinates (force coefficient κ = m·s)
/// and the physical ones (mass m at the same index), and the slip and friction its gating,
/// identification and outputs read. `src/ekf/quarter.rs` is the quarter-car one.
pub trait ClassModel<const N: usize>: Model<N, Input = ()> + Clone + std::fmt::Debug {
    /// Indices of the wheel speed ω, vehicle speed v, friction scale s, force coefficient
    /// κ = m·s (the mass m in physical coordinates), accelerometer bias b_a, brake torque T_b
    /// and its rate Ṫ_b.
    const W: usize;
    const V: usize;
    const S: usize;
    const KAPPA: usize;
    const B: usize;
    const T: usize;
    const R: usize;
    /// The model of `surface`'s class for `vehicle`.
    fn for_class(vehicle: &Vehicle, surface: Surface, cfg: &BankConfig) -> Self;
    /// The class's (unscaled) Burckhardt curve.
    fn curve(&self) -> &Burckhardt;
    /// Slip λ and its partials ∂λ/∂ω, ∂λ/∂v at x.
    fn slip(&self, x: &Vector<N>) -> (f64, f64, f64);
    /// μ = s·μ_class(λ) and its gradient with respect to the state.
    fn mu(&self, x: &Vector<N>) -> (f64, Row<N>);
    /// The process noise of the coming interval for class index `class` (in
    /// [`Surface::ALL`] order), braking or not, with the adapted torque-rate density.
    fn set_noise(&mut self, cfg: &BankConfig, class: usize, braking: bool, q_rate: f64);
    /// Internal → physical coordinates (κ → m), covariance by the Jacobian.
    fn to_physical(x: &Vector<N>, p: &Matrix<N>) -> (Vector<N>, Matrix<N>);
    /// Physical → internal.
    fn from_physical(y: &Vector<N>, p: &Matrix<N>) -> (Vector<N>, Matrix<N>);
    /// The internal state and covariance at a (re)start from a wheel-speed reading ω ≥ 0
    /// (free rolling) with the brake torque `tb` and the states shared across restarts.
    fn initial(
        &self,
        omega: f64,
        tb: f64,
        shared: &Shared,
        cfg: &BankConfig,
    ) -> (Vector<N>, Matrix<N>);
    /// The reported quantities [ω, v, λ, μ, m] and their covariance from the state (without
    /// the brake-calibration term, which the bank adds).
    fn output(&self, x: &Vector<N>, p: &Matrix<N>) -> (Vector5<f64>, Matrix5<f64>);
}

/// The states a restart keeps (or takes from the priors): friction scale, mass and
/// accelerometer bias, with their variances.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Shared {
    pub s: f64,
    pub s_var: f64,
    pub mass: f64,
    pub mass_var: f64,
    pub bias: f64,
    pub bias_var: f64,
}

/// Tuning of the bank. Units: rad/s, m/s, m/s², kg, N·m, s.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BankConfig {
    /// Measurement noise standard deviations (R = σ²).
    pub omega_sd: f64,
    pub vref_sd: f64,
    pub ax_sd: f64,
    /// Brake-torque noise σ_T.
    pub tb_sd: f64,
    /// Relative standard deviation of the brake-torque calibration (k_b of the vehicle file).
    /// The mass is collinear with the brake gain for any sensor set (m̂ ≈ m·k_file/k_true), so
    /// this is added to the reported mass σ as a consider term: σ_m² += (m̂·σ_k)². 0 = the
    /// torque is exact (tier A of the validation).
    pub brake_gain_sd: f64,
    /// Process noise spectral densities (unit²/s) of ω and v.
    pub q_omega: f64,
    pub q_v: f64,
    /// Factor on q_v while braking, per class in [`Surface::ALL`] order: the vehicle-speed
    /// noise stands for the linearisation error of the speed equation, which over a long
    /// stop on a low-friction curve is larger (docs/ESTIMATOR.md, "Consistency").
    pub q_v_braking: [f64; K],
    /// Not braking, a wheel-speed NIS above this with the wheel faster than predicted re-pins
    /// it to free rolling at the measured ω (a driven or accelerating wheel; a slower wheel
    /// is more likely a brake onset whose torque sample has not arrived yet).
    pub drive_nis: f64,
    /// Friction-scale and mass random walks while braking (within a stop) and otherwise
    /// (between stops: the road and the load may change).
    pub q_s_stop: f64,
    pub q_s_drive: f64,
    pub q_m_stop: f64,
    pub q_m_drive: f64,
    /// Accelerometer-bias random walk.
    pub q_bias: f64,
    /// Brake-torque random walk ((N·m)²/s) on top of its rate.
    pub q_torque: f64,
    /// Floor of the torque-rate random walk ((N·m/s)²/s, white torque jerk); above it the
    /// density follows the torque samples' second differences (covariance matching).
    pub q_torque_rate: f64,
    /// Prior σ of the torque rate (N·m/s).
    pub torque_rate_sd: f64,
    /// Smoothing factor of the running means of squared torque first and second differences:
    /// the second ones adapt the torque-rate density (see `q_torque_rate`), the first ones
    /// measure the torque's variability, q_T = max(q_torque, (mean Δz² − 2σ_T²)/Δt), which
    /// only decides excitation (`excitation_q`).
    pub torque_alpha: f64,
    /// Priors: friction scale N(1, s_sd²), bias N(0, bias_sd²), v₀ = rω₀ ± v0_sd.
    pub s_sd: f64,
    pub bias_sd: f64,
    pub v0_sd: f64,
    /// Slip denominator floor v_ε (m/s).
    pub v_eps: f64,
    /// No friction-scale or mass updates below this speed (m/s), with the wheel locked
    /// (slip above `lock_slip`) or with the brake torque below `tb_gate` (N·m).
    pub v_gate: f64,
    pub tb_gate: f64,
    pub lock_slip: f64,
    /// Standstill below this speed (m/s).
    pub v_standstill: f64,
    /// A gap longer than this (s) re-initialises the motion states.
    pub max_gap_s: f64,
    /// Floor of each class probability.
    pub p_floor: f64,
    /// Weight of the class evidence in steady braking (no torque movement beyond noise).
    pub quiet_weight: f64,
    /// Torque variability (q_T above its floor, (N·m)²/s) that counts as excitation, and how
    /// long excitation lasts after the torque last moved (s).
    pub excitation_q: f64,
    pub excitation_hold_s: f64,
    /// Pool the innovation variance over the classes in the class likelihood.
    pub pooled_likelihood: bool,
    /// Interacting multiple model (Markov switching between classes) instead of a static bank.
    pub imm: bool,
    /// Prior class probabilities in [`Surface::ALL`] order (`--surface`, `--surface-prior`):
    /// the probabilities at the start and at the start of every stop, and with `imm` the
    /// Markov switching target (a switch from class i goes to class j in proportion to its
    /// prior). Must sum to 1. A class with prior 0 is excluded: its probability stays 0 (no
    /// floor), so `[0, 1, 0, 0]` holds the bank on wet asphalt whatever the evidence; a
    /// positive prior is only a prior, the evidence can overturn it. Uniform by default.
    pub class_prior: [f64; K],
    /// Mean sojourn time of a road class for the IMM (s): π_ii = 1 − Δt/τ.
    pub sojourn_s: f64,
    /// The reported class changes only when another class exceeds this probability.
    pub map_hysteresis: f64,
    /// Moving NIS window (samples) and its two-sided normal quantile.
    pub nis_window: usize,
    pub nis_z: f64,
    /// Not converged when the slip stays above `beyond_peak_factor` × the most probable
    /// curve's peak slip for longer than `beyond_peak_s` while braking (not locked).
    pub beyond_peak_factor: f64,
    pub beyond_peak_s: f64,
    /// A braking event ends after the brake torque stays below `tb_gate` this long (s).
    pub event_gap_s: f64,
    /// Identification: a road class is reported only after the most probable class's
    /// estimate has spent `ident_samples` wheel-speed samples of the braking event (rolling,
    /// not locked) where its curve has clearly bent — slip ≥ `ident_slip`, μ(λ) ≤
    /// `ident_bend` × μ'(0)·λ — and near its peak: utilised friction ≥ `ident_peak_mu` × the
    /// scaled peak μ. Below that every curve is nearly linear and the classes explain the
    /// data alike (a curve's scale s absorbs its slope).
    pub ident_slip: f64,
    pub ident_bend: f64,
    pub ident_peak_mu: f64,
    pub ident_samples: usize,
    /// The utilised friction that counts for identification is measured, not the filter's:
    /// −r·ω̇/g from a least-squares slope of the wheel speed over this window (s). An event
    /// with the wheel locked while rolling (ω ≈ 0 above the speed gate) identifies nothing:
    /// the sliding friction of the classes overlaps within their scale range.
    pub ident_window_s: f64,
    /// A measured utilised friction above this × the class's scaled peak: the class cannot
    /// deliver it (the filter has lost its way), nothing is identified.
    pub ident_over_mu: f64,
    /// The class's friction scale must lie within 1 ± this: a class that needs a scale far
    /// from its table curve to explain the data is a road between the classes, not it.
    pub ident_scale_tol: f64,
    /// Without a_x and with no class identified, the reported mass σ includes this fraction
    /// of the mass (in quadrature): the mass then follows from a tyre curve the data have not
    /// identified, and a road between the classes or another tyre biases it by 0.2–6 % with
    /// σ's of 0.05–1 % (`BankFilter::curve_sd`, docs/ESTIMATOR.md "Health"). Not in the
    /// NEES state (`reported`): the filter's own consistency.
    pub mass_curve_sd: f64,
    /// The same with a_x (the force balance is curve-free, but the bank's mass still leans on
    /// the class curves: 0.1–0.3 % off at σ ≈ 0.05 % on the roads between the classes).
    pub mass_curve_sd_ax: f64,
    pub core: CoreConfig,
}

impl BankConfig {
    /// The defaults for an idealised simulation (tier A): the brake torque is exact.
    pub fn tier_a() -> Self {
        BankConfig {
            brake_gain_sd: 0.0,
            ..BankConfig::default()
        }
    }

    /// Process-noise densities (ω, v, s, m, b_a, T_b, Ṫ_b) of the quarter-car model while
    /// braking or not.
    pub fn q(&self, braking: bool) -> [f64; 7] {
        let (qs, qm) = if braking {
            (self.q_s_stop, self.q_m_stop)
        } else {
            (self.q_s_drive, self.q_m_drive)
        };
        [
            self.q_omega,
            self.q_v,
            qs,
            qm,
            self.q_bias,
            self.q_torque,
            self.q_torque_rate,
        ]
    }
}

impl Default for BankConfig {
    fn default() -> Self {
        BankConfig {
            omega_sd: 0.2,
            vref_sd: 0.1,
            ax_sd: 0.05,
            tb_sd: 5.0,
            brake_gain_sd: 0.02,
            q_omega: 1e-3,
            q_v: 1e-5,
            q_v_braking: [0.1, 0.1, 0.5, 8.0],
            drive_nis: 9.0,
            q_s_stop: 1e-7,
            q_s_drive: 0.05_f64.powi(2),
            q_m_stop: 1e-6,
            q_m_drive: 1.0,
            q_bias: 1e-4_f64.powi(2),
            q_torque: 1.0,
            q_torque_rate: 1.0,
            torque_rate_sd: 500.0,
            torque_alpha: 0.05,
            s_sd: 0.1,
            bias_sd: 0.3,
            v0_sd: 0.5,
            v_eps: 0.5,
            v_gate: 3.0,
            tb_gate: 20.0,
            lock_slip: 0.9,
            v_standstill: 0.3,
            max_gap_s: 1.0,
            p_floor: 1e-12,
            pooled_likelihood: true,
            quiet_weight: 0.1,
            excitation_q: 100.0,
            excitation_hold_s: 0.3,
            imm: false,
            class_prior: [1.0 / K as f64; K],
            sojourn_s: 10.0,
            map_hysteresis: 0.9,
            nis_window: 100,
            nis_z: 2.576,
            beyond_peak_factor: 1.25,
            beyond_peak_s: 0.5,
            event_gap_s: 0.3,
            ident_slip: 0.02,
            ident_bend: 0.8,
            ident_peak_mu: 0.85,
            ident_samples: 5,
            ident_window_s: 0.2,
            ident_over_mu: 1.5,
            ident_scale_tol: 0.15,
            mass_curve_sd: 0.02,
            mass_curve_sd_ax: 0.003,
            core: CoreConfig::default(),
        }
    }
}

/// One member of the bank.
#[derive(Clone, Debug)]
struct Member<const N: usize, Q> {
    model: Q,
    ekf: Ekf<N>,
    /// log of the (unnormalised) class probability.
    logp: f64,
    /// NIS and innovation of the last ω update.
    nis: f64,
    innov: f64,
}

/// The multiple-model bank over the four road classes, generic over the model of one class
/// ([`ClassModel`]; [`BankFilter`] is the quarter-car one).
#[derive(Clone, Debug)]
pub struct Bank<const N: usize, Q> {
    cfg: BankConfig,
    members: Vec<Member<N, Q>>,
    r: f64,
    m0: f64,
    m0_sd: f64,
    initialised: bool,
    t: f64,
    tb: f64,
    tb_jump: f64,
    t_tb: f64,
    dz2: f64,
    q_torque: f64,
    /// The torque sample before the last one, the running mean of squared second
    /// differences, and the adapted torque-rate density.
    tb_prev: f64,
    dt_tb_prev: f64,
    /// The regular spacing of the torque samples and the count of irregular intervals in a
    /// row ([`Self::adapt_torque_noise`]).
    dt_tb_nom: f64,
    irregular: usize,
    d2z2: f64,
    q_rate: f64,
    excited_until: f64,
    beyond_since: Option<f64>,
    /// The estimate was moved to the stable branch in this stop ([`Self::flip_to_stable_branch`]):
    /// reported as not converged until the stop ends.
    flipped: bool,
    /// The reported mass jumped in this stop: it moved, within [`JUMP_WINDOW`] wheel-speed
    /// samples, by more than [`JUMP_SIGMA`] of its own σ then (`recent_mass`), a move the
    /// filter's own model gives no chance (the mass is constant within a stop). Seen when the
    /// class probability passes in a sample or two between hypotheses that both explain the
    /// wheel speed with very different masses, e.g. past the peak on a road no class describes
    /// without a_x: each class's σ is conditional on its class and says nothing about which
    /// is right. Reported as not converged until the stop ends. Not within [`JUMP_QUIET_S`] of
    /// a wheel-speed outlier (`outlier_t`): a sensor fault raises the flag itself and the NIS
    /// monitor lowers it when the filter has re-converged (`tests/faults.rs`); nor across the
    /// bank's own replacements of the mass (the force balance, the stable branch).
    jumped: bool,
    recent_mass: std::collections::VecDeque<(f64, f64)>,
    /// The most probable class and the reported mass ± σ when a quiet period after an
    /// outlier began (braking): a mass that comes out of it > [`JUMP_SIGMA`] of that σ away,
    /// with another most probable class, in a stop whose wheel has locked, has passed
    /// between hypotheses while the wheel went past the peak into the lock (on a road no
    /// class describes, without a_x); a stuck or saturated sensor also moves class and mass
    /// but does not lock the wheel, and recovers (`tests/faults.rs`).
    quiet_from: Option<(usize, f64, f64)>,
    /// The most probable class after the last wheel-speed sample.
    quiet_map: usize,
    /// Time of the last wheel-speed sample beyond the most probable class's NIS gate.
    outlier_t: f64,
    stale: bool,
    smoothing: bool,
    marks: Vec<([usize; K], Estimate)>,
    /// Points where every member's history has a break: (rows of `marks` output before it,
    /// the break's index in each member's history). Ascending.
    cuts: Vec<(usize, [usize; K])>,
    /// Time of the last cut.
    cut_t: f64,
    event_p: Vec<(f64, f64, [f64; 4])>,
    standstill: bool,
    moving: usize,
    map: usize,
    /// Counters, last estimate, mass evidence and braking events.
    tally: Tally,
    /// Class prior (reported while no class is identified; the probabilities return to it
    /// at every stop start).
    prior: [f64; K],
    /// Samples of the current braking event with excitation near each class's peak (counted
    /// while it is the most probable class), and the class they identified (latched until
    /// the next stop starts; reported only while it stays the most probable class with its
    /// friction scale within `ident_scale_tol`).
    ident_count: [usize; K],
    ident_class: Option<usize>,
    /// The event saw a locked wheel while rolling: no identification in it.
    locked_in_event: bool,
    /// Recent wheel-speed samples (t, ω) for the measured deceleration.
    recent: std::collections::VecDeque<(f64, f64)>,
    /// The last wheel-speed sample showed the wheel locked while the car rolls
    /// ([`Bank::lock_gate`]): no friction-scale, mass or class update.
    wheel_locked: bool,
    /// An a_x sample has been received (the sliding friction is then measured at a lock).
    seen_accel: bool,
    /// The most probable class's last torque innovations (ν, ν/√S) for
    /// [`Bank::torque_manoeuvre`].
    torque_innov: std::collections::VecDeque<(f64, f64)>,
    /// The braking event's measured deceleration (a_x) against every class's curve shape
    /// ([`Bank::shape_separates`]).
    shape_ax: ShapeFit,
    /// Wheel inertia J (kg·m²) and the event's curve-free force balance ([`ForceBalance`]).
    j: f64,
    fb: ForceBalance,
    /// Wheel-speed samples in a row beyond every class's NIS gate.
    unexplained: usize,
}

/// Index of the largest value (the first of equals).
fn argmax(p: &[f64; K]) -> usize {
    (0..K).fold(0, |b, i| if p[i] > p[b] { i } else { b })
}

/// A claim needs the measured deceleration to fit the claimed class's curve shape better than
/// every rival's by this much: the difference of their residual sums of squares in units of the
/// measurement's noise variance (twice the log-likelihood ratio; 9.2 = a ratio of 100).
const SHAPE_MARGIN: f64 = 9.2;
/// A rival class blocks a claim only at a plausible friction scale: its least-squares scale
/// within 1 ± this.
const SHAPE_RIVAL_TOL: f64 = 0.3;

/// Least-squares fit of measured deceleration samples y_i against each class's curve
/// shape f_k,i = g·μ_k(λ̂_i) with a free scale c_k: the sums Σy², Σy·f_k, Σf_k² and the count.
/// The residual min_c Σ(y − c·f_k)² = Σy² − (Σy·f_k)²/Σf_k² needs no stored samples.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct ShapeFit {
    n: usize,
    yy: f64,
    yf: [f64; K],
    ff: [f64; K],
}

impl ShapeFit {
    fn add(&mut self, y: f64, f: [f64; K]) {
        if !y.is_finite() || f.iter().any(|v| !v.is_finite()) {
            return;
        }
        self.n += 1;
        self.yy += y * y;
        for ((yf, ff), fk) in self.yf.iter_mut().zip(self.ff.iter_mut()).zip(f) {
            *yf += y * fk;
            *ff += fk * fk;
        }
    }

    /// Class k's least-squares scale and residual sum of squares.
    fn fit(&self, k: usize) -> Option<(f64, f64)> {
        (self.n > 0 && self.ff[k] > 0.0).then(|| {
            let c = self.yf[k] / self.ff[k];
            (c, (self.yy - c * self.yf[k]).max(0.0))
        })
    }
}

/// The running integral of one sampled signal (trapezoid between samples), readable at any
/// instant by extrapolating the last interval's slope, with Σ Δt² for the variance of the
/// integral of its white noise (σ²·Σ Δt²).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Integral {
    t: f64,
    value: f64,
    slope: f64,
    total: f64,
    dt2: f64,
}

impl Default for Integral {
    fn default() -> Self {
        Integral {
            t: f64::NAN,
            value: 0.0,
            slope: 0.0,
            total: 0.0,
            dt2: 0.0,
        }
    }
}

impl Integral {
    fn add(&mut self, t: f64, v: f64) {
        if !v.is_finite() {
            return;
        }
        let dt = t - self.t;
        if dt > 0.0 && dt <= FB_MAX_DT {
            self.total += 0.5 * (self.value + v) * dt;
            self.slope = (v - self.value) / dt;
            self.dt2 += dt * dt;
        } else if dt > 0.0 || dt.is_nan() {
            // The first sample, or after a gap: no interval to integrate.
            self.slope = 0.0;
        }
        self.t = t;
        self.value = v;
    }

    /// (∫ up to `t`, Σ Δt² up to `t`), or `None` without a recent sample.
    fn at(&self, t: f64) -> Option<(f64, f64)> {
        let dt = t - self.t;
        (dt.abs() <= FB_MAX_DT).then(|| {
            (
                self.total + dt * (self.value + 0.5 * self.slope * dt),
                self.dt2 + dt * dt.abs(),
            )
        })
    }
}

/// At a wheel lock, the bank's mass or speed further than this many σ from the force
/// balance's replaces them ([`Bank::lock_from_force_balance`]).
const FB_GATE_SIGMA: f64 = 2.0;

/// How long after a wheel-speed outlier a jump of the mass is put down to the outlier rather
/// than to hypotheses the data cannot both support (s).
const JUMP_QUIET_S: f64 = 0.5;
/// Wheel-speed samples over which the reported mass is compared with itself, and the move,
/// in its σ then, that counts as a jump (`BankFilter::jumped`).
const JUMP_WINDOW: usize = 10;
const JUMP_SIGMA: f64 = 5.0;

/// Wheel-speed samples in a row that no class explains before the force balance takes over
/// ([`Bank::take_force_balance`]). 2 or 3 (so that one outlier would not) left the bank on
/// its wrong curves through most of the spin-down to a lock: lock + a_x v RMSE on
/// `cobblestone →dry 0.3` 0.052 → 0.331 / 0.461 m/s. An outlier beyond every class's gate
/// costs the curve-free mass and speed in place of the bank's, and ω pinned to it for one
/// sample (the next one, rejected in turn, pins it back).
const FB_TAKE_SAMPLES: usize = 1;

/// Longest sample interval (s) a [`Integral`] integrates across.
const FB_MAX_DT: f64 = 0.1;

/// The force balance of a braking event, curve-free (docs/ESTIMATOR.md, "Regimes and roads"):
/// from the last free-rolling wheel-speed sample (t₀, ω₀, v₀, b̂_a) to the last sample before
/// the wheel locks, the wheel equation integrates to J·Δω + ∫T_b dt = r·m·∫a dt with the
/// deceleration a = b̂_a − a_x measured, whatever the tyre curve; and v = v₀ − ∫a dt.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct ForceBalance {
    torque: Integral,
    accel: Integral,
    /// The free-rolling start: t₀, ω̂₀ and its variance, v̂₀ and its variance, b̂_a and its
    /// variance, ∫T_b and ∫a_x (with their Σ Δt²) at t₀.
    start: Option<FbStart>,
    /// The last braking sample with the wheel rolling.
    last: Option<FbPoint>,
}

/// A braking sample of the force balance: t, ω measured, ∫T_b and ∫a_x (each with Σ Δt²).
type FbPoint = (f64, f64, (f64, f64), (f64, f64));

#[derive(Clone, Copy, Debug, PartialEq)]
struct FbStart {
    t: f64,
    omega: f64,
    omega_var: f64,
    v: f64,
    v_var: f64,
    bias: f64,
    bias_var: f64,
    torque: (f64, f64),
    accel: (f64, f64),
}

impl<const N: usize, Q: ClassModel<N>> Bank<N, Q> {
    /// A bank with the initial mass guess and prior σ from the vehicle file.
    pub fn new(vehicle: &Vehicle, cfg: &BankConfig) -> Self {
        let members = Surface::ALL
            .iter()
            .zip(cfg.class_prior)
            .map(|(s, prior)| {
                let model = Q::for_class(vehicle, *s, cfg);
                Member {
                    model,
                    ekf: Ekf::new(Vector::<N>::zeros(), Matrix::<N>::identity(), cfg.core),
                    logp: prior.ln(),
                    nis: 1.0,
                    innov: 0.0,
                }
            })
            .collect();
        Bank {
            cfg: *cfg,
            members,
            r: vehicle.wheel_radius_m,
            m0: vehicle.mass_kg,
            m0_sd: vehicle.mass_sd_kg,
            initialised: false,
            t: f64::NAN,
            tb: 0.0,
            tb_jump: 0.0,
            t_tb: f64::NAN,
            dz2: 2.0 * cfg.tb_sd.powi(2),
            q_torque: cfg.q_torque,
            tb_prev: f64::NAN,
            dt_tb_prev: 0.0,
            dt_tb_nom: f64::NAN,
            irregular: 0,
            d2z2: 6.0 * cfg.tb_sd.powi(2),
            q_rate: cfg.q_torque_rate,
            excited_until: f64::NEG_INFINITY,
            beyond_since: None,
            flipped: false,
            jumped: false,
            recent_mass: std::collections::VecDeque::with_capacity(JUMP_WINDOW + 1),
            quiet_from: None,
            quiet_map: 0,
            outlier_t: f64::NEG_INFINITY,
            stale: false,
            smoothing: false,
            marks: Vec::new(),
            cuts: Vec::new(),
            cut_t: f64::NEG_INFINITY,
            event_p: Vec::new(),
            standstill: false,
            moving: 0,
            map: argmax(&cfg.class_prior),
            tally: Tally::new(cfg.nis_window, cfg.nis_z, cfg.event_gap_s),
            prior: cfg.class_prior,
            ident_count: [0; K],
            ident_class: None,
            locked_in_event: false,
            recent: std::collections::VecDeque::new(),
            wheel_locked: false,
            seen_accel: false,
            torque_innov: std::collections::VecDeque::new(),
            shape_ax: ShapeFit::default(),
            j: vehicle.wheel_inertia_kg_m2,
            fb: ForceBalance::default(),
            unexplained: 0,
        }
    }

    /// The utilised friction measured from the wheel speed: −r·(least-squares slope of ω over
    /// the last `ident_window_s`)/g; `None` with fewer than 5 samples in the window.
    fn measured_mu(&self) -> Option<f64> {
        let n = self.recent.len();
        if n < 5 {
            return None;
        }
        let t0 = self.recent[0].0;
        let (mut st, mut sw, mut stt, mut stw) = (0.0, 0.0, 0.0, 0.0);
        for &(t, w) in &self.recent {
            let t = t - t0;
            st += t;
            sw += w;
            stt += t * t;
            stw += t * w;
        }
        let nf = n as f64;
        let den = nf * stt - st * st;
        if den <= 0.0 {
            return None;
        }
        let slope = (nf * stw - st * sw) / den;
        Some(-self.r * slope / G)
    }

    /// The bank moved the mass itself (a replacement, the stable branch) or a stop starts:
    /// what the jump rules compare against is gone.
    fn forget_mass_history(&mut self) {
        self.recent_mass.clear();
        self.quiet_from = None;
    }

    /// The curve-shape term of the reported mass σ (kg) while no class is identified:
    /// `mass_curve_sd` of the mass without a_x, `mass_curve_sd_ax` with it; 0 once a class
    /// is identified.
    fn curve_sd(&self, surface: Option<Surface>, mass: f64) -> f64 {
        if surface.is_some() {
            0.0
        } else if self.seen_accel {
            self.cfg.mass_curve_sd_ax * mass.abs()
        } else {
            self.cfg.mass_curve_sd * mass.abs()
        }
    }

    /// The most probable class (internal, whether identified or not).
    pub fn map_class(&self) -> Surface {
        Surface::ALL[self.map]
    }

    /// The reported class and probabilities: the MAP class and the bank's probabilities once
    /// the excitation identified the class in this (or the last) stop, else `unknown` and
    /// the prior.
    pub fn reported_class(&self) -> (Option<Surface>, [f64; 4]) {
        let p = self.probabilities();
        // A class named by the user (`--surface`: a one-hot prior) is reported as given.
        let named = self.prior.iter().any(|&x| x >= 1.0 - 1e-12);
        if named || (self.claim_holds() && p[self.map] >= 0.5) {
            (Some(Surface::ALL[self.map]), p)
        } else {
            (None, self.prior)
        }
    }

    /// Whether the identified class still stands: it is the most probable class and its
    /// friction scale lies within 1 ± `ident_scale_tol` (a class that has since needed its
    /// curve scaled further to explain the data is not the road: a road between the classes,
    /// or another tyre, that looked like it near its peak).
    fn claim_holds(&self) -> bool {
        self.ident_class == Some(self.map)
            && (self.members[self.map].ekf.x[Q::S] - 1.0).abs() <= self.cfg.ident_scale_tol
            && self.shape_separates(self.map)
    }

    /// (ix) Whether the event's measured deceleration separates class `c`'s curve shape from
    /// every other class's: each class's curve is fitted to the a_x samples of the stop
    /// against the most probable class's slip with its own free scale ([`ShapeFit`]), and
    /// every rival whose fitted scale is plausible (within 1 ± `SHAPE_RIVAL_TOL`) must leave a
    /// residual sum of squares larger than c's by `SHAPE_MARGIN` noise variances σ_a². At a
    /// slip controller's operating point the scales make every class fit; what separates
    /// them is the local slope dμ/dλ, seen in the force while the slip sweeps up to it. No
    /// a_x: no test (the wheel-equation force, (T_b + J·ω̇)/r, was tried and rejected:
    /// docs/ESTIMATOR.md, "Regimes and roads").
    fn shape_separates(&self, c: usize) -> bool {
        self.shape_margins(c)
            .iter()
            .all(|m| m.is_none_or(|m| m >= SHAPE_MARGIN))
    }

    /// The shape evidence for class `c` against every rival k: (RSS_k − RSS_c)/σ_a² of the
    /// a_x fit; None for an excluded class, without a_x samples, or when k's fitted scale is
    /// implausible (beyond 1 ± `SHAPE_RIVAL_TOL`).
    fn shape_margins(&self, c: usize) -> [Option<f64>; K] {
        let cfg = &self.cfg;
        let var = cfg.ax_sd.powi(2);
        let mut out = [None; K];
        let Some((_, rc)) = self.shape_ax.fit(c) else {
            return out;
        };
        if var <= 0.0 {
            return out;
        }
        for (k, o) in out.iter_mut().enumerate() {
            if k == c || cfg.class_prior[k] <= 0.0 {
                continue;
            }
            if let Some((sk, rk)) = self.shape_ax.fit(k)
                && (sk - 1.0).abs() <= SHAPE_RIVAL_TOL
            {
                *o = Some((rk - rc) / var);
            }
        }
        out
    }

    /// One a_x sample: the measured deceleration b̂_a − a_x against every class's curve at the
    /// most probable class's slip (braking, rolling above the speed gate, not locked).
    fn shape_accel_sample(&mut self, ax: f64) {
        let mb = &self.members[self.map];
        let (lam, _, _) = mb.model.slip(&mb.ekf.x);
        if !(self.initialised
            && self.braking()
            && !self.standstill
            && !self.wheel_locked
            && mb.ekf.x[Q::V] >= self.cfg.v_gate
            && lam <= self.cfg.lock_slip)
        {
            return;
        }
        let y = mb.ekf.x[Q::B] - ax;
        let f = self.shape_curves(lam);
        self.shape_ax.add(y, f);
    }

    /// g·μ_k(λ) for every class's (unscaled) curve.
    fn shape_curves(&self, lam: f64) -> [f64; K] {
        let mut f = [0.0; K];
        for (o, m) in f.iter_mut().zip(&self.members) {
            *o = G * m.model.curve().mu(lam);
        }
        f
    }

    /// Class probabilities in [`Surface::ALL`] order.
    pub fn probabilities(&self) -> [f64; 4] {
        let mx = self
            .members
            .iter()
            .map(|m| m.logp)
            .fold(f64::NEG_INFINITY, f64::max);
        let mut p = [0.0; 4];
        let mut sum = 0.0;
        for (i, m) in self.members.iter().enumerate() {
            p[i] = (m.logp - mx).exp();
            sum += p[i];
        }
        for v in p.iter_mut() {
            *v /= sum;
        }
        p
    }

    /// The state and covariance of each class's filter in physical coordinates
    /// [ω, v, s, m, b_a, T_b, Ṫ_b] (m = κ/s, covariance by the Jacobian).
    pub fn states(&self) -> Vec<(Surface, Vector<N>, Matrix<N>)> {
        Surface::ALL
            .iter()
            .zip(&self.members)
            .map(|(s, m)| {
                let (x, p) = Q::to_physical(&m.ekf.x, &m.ekf.p);
                (*s, x, p)
            })
            .collect()
    }

    /// The reported estimate of [ω, v, μ, m] as one Gaussian: the mixture over the classes
    /// (probability-weighted covariances plus the spread of the means), each class's
    /// covariance mapped from its state by the Jacobian of (ω, v, s·μ_class(λ), κ/s), the
    /// brake-calibration consider term on the mass. These four mean the same in every class
    /// (s does not: it scales a different curve in each), so this is what the validation's
    /// NEES checks.
    pub fn reported(&self) -> (nalgebra::Vector4<f64>, nalgebra::Matrix4<f64>) {
        let states = self.member_states();
        let (mean, cov) = self.mixture(&states, &self.probabilities());
        let pick = [0, 1, 3, 4];
        (
            nalgebra::Vector4::from_fn(|i, _| mean[pick[i]]),
            nalgebra::Matrix4::from_fn(|i, j| cov[(pick[i], pick[j])]),
        )
    }

    /// NIS of each class's last wheel-speed update.
    pub fn member_nis(&self) -> [f64; 4] {
        let mut out = [0.0; 4];
        for (o, m) in out.iter_mut().zip(&self.members) {
            *o = m.nis;
        }
        out
    }

    /// Normalise the log-probabilities and apply the floor.
    fn normalise(&mut self) {
        let mut p = self.probabilities();
        let floor = self.cfg.p_floor;
        let mut sum = 0.0;
        for (v, prior) in p.iter_mut().zip(self.cfg.class_prior) {
            if prior <= 0.0 {
                // Excluded by the prior: no floor brings it back.
                *v = 0.0;
                continue;
            }
            if !v.is_finite() {
                *v = floor;
            }
            *v = v.max(floor);
            sum += *v;
        }
        for (m, v) in self.members.iter_mut().zip(p) {
            m.logp = (v / sum).ln();
        }
    }

    fn init(&mut self, omega: f64) {
        let w = omega.max(0.0);
        let cfg = self.cfg;
        let keep = self.initialised;
        self.break_all();
        for m in self.members.iter_mut() {
            let shared = if keep {
                let (y, py) = Q::to_physical(&m.ekf.x, &m.ekf.p);
                let (s, k, b) = (Q::S, Q::KAPPA, Q::B);
                Shared {
                    s: y[s],
                    s_var: py[(s, s)],
                    mass: y[k],
                    mass_var: py[(k, k)],
                    bias: y[b],
                    bias_var: py[(b, b)],
                }
            } else {
                Shared {
                    s: 1.0,
                    s_var: cfg.s_sd.powi(2),
                    mass: self.m0,
                    mass_var: self.m0_sd.powi(2),
                    bias: 0.0,
                    bias_var: cfg.bias_sd.powi(2),
                }
            };
            let (x, p) = m.model.initial(w, self.tb, &shared, &cfg);
            let (rej, upd) = (m.ekf.rejected, m.ekf.updates);
            let hist = m.ekf.history.take();
            m.ekf = Ekf::new(x, p, cfg.core);
            m.ekf.rejected = rej;
            m.ekf.updates = upd;
            m.ekf.history = hist;
        }
        self.initialised = true;
        self.tally.monitor.reset();
        self.torque_innov.clear();
    }

    /// Braking: the measured torque is clearly above its noise.
    /// Not braking and the ω innovation is beyond `drive_nis` (a driven or accelerating wheel
    /// the braking model cannot explain): ω is reset to the measurement (variance R) and the
    /// wheel taken as free rolling, v = rω, in mean and covariance (the v row of P becomes
    /// r × the ω row, plus a little v process noise).
    fn pin_free_rolling(&mut self, z: f64) {
        let r = self.r;
        let q_v = self.cfg.q_v * 0.01;
        let r_w = self.cfg.omega_sd.powi(2);
        self.break_all();
        for mb in self.members.iter_mut() {
            let e = &mut mb.ekf;
            e.x[Q::W] = z.max(0.0);
            for c in 0..N {
                e.p[(Q::W, c)] = 0.0;
                e.p[(c, Q::W)] = 0.0;
            }
            e.p[(Q::W, Q::W)] = r_w;
            e.x[Q::V] = r * e.x[Q::W];
            let mut t = Matrix::<N>::identity();
            t[(Q::V, Q::V)] = 0.0;
            t[(Q::V, Q::W)] = r;
            let mut p = t * e.p * t.transpose();
            p[(Q::V, Q::V)] += q_v.max(1e-8);
            e.p = floor_eigen(&p, &mb.model.scales(), self.cfg.core.eig_floor);
        }
    }

    /// Lock gate: the measured wheel speed `z` is at rest (r·ω below 0.5 m/s, or 3 σ_ω of
    /// road speed if that is more) while the car still rolls above the speed gate (`v_mix`,
    /// the class mixture's speed). A locked wheel's force is its sliding friction, whatever
    /// the mass and the class's curve below the peak: it carries no mass information and
    /// hardly any about the class, so neither moves while it lasts (each class's own slip
    /// gate, λ̂ > `lock_slip`, does the same once its speed estimate has caught up).
    fn lock_gate(&self, z: f64, v_mix: f64) -> bool {
        let cfg = &self.cfg;
        let rest = 0.5_f64.max(3.0 * cfg.omega_sd * self.r);
        !self.standstill && z * self.r < rest && v_mix >= cfg.v_gate
    }

    /// Note the force balance's free-rolling start (not braking: every wheel-speed sample
    /// restarts it) or its last rolling braking sample ([`ForceBalance`]).
    fn force_balance_sample(&mut self, t: f64, z: f64) {
        let (torque, accel) = (self.fb.torque.at(t), self.fb.accel.at(t));
        if !self.braking() || self.standstill {
            let mb = &self.members[self.map];
            let (y, p) = Q::to_physical(&mb.ekf.x, &mb.ekf.p);
            self.fb.last = None;
            self.fb.start = match (torque, accel) {
                (Some(torque), Some(accel)) if !self.standstill => Some(FbStart {
                    t,
                    omega: y[Q::W],
                    omega_var: p[(Q::W, Q::W)],
                    v: y[Q::V],
                    v_var: p[(Q::V, Q::V)],
                    bias: y[Q::B],
                    bias_var: p[(Q::B, Q::B)],
                    torque,
                    accel,
                }),
                _ => None,
            };
        } else if !self.wheel_locked {
            self.fb.last = match (torque, accel) {
                (Some(torque), Some(accel)) => Some((t, z, torque, accel)),
                _ => None,
            };
        }
    }

    /// The force balance from the free-rolling start to the last rolling sample: the mass
    /// and its variance, and the speed at `t` and its variance (`None` without a start, a
    /// rolling braking sample, or with less than 0.05 m/s of measured deceleration).
    fn force_balance(&self, t: f64) -> Option<(f64, f64, f64, f64)> {
        let cfg = &self.cfg;
        let st = self.fb.start?;
        let (tl, zl, (it, it2), (ia, ia2)) = self.fb.last?;
        let d = tl - st.t;
        if d <= 0.0 {
            return None;
        }
        let y = self.j * (zl - st.omega) + (it - st.torque.0);
        let y_var = self.j.powi(2) * (cfg.omega_sd.powi(2) + st.omega_var)
            + cfg.tb_sd.powi(2) * (it2 - st.torque.1);
        let a = st.bias * d - (ia - st.accel.0);
        let a_var = cfg.ax_sd.powi(2) * (ia2 - st.accel.1) + st.bias_var * d * d;
        if !(a > 0.05 && y > 0.0) {
            return None;
        }
        let m = y / (self.r * a);
        let m_var = (y_var + (self.r * m).powi(2) * a_var) / (self.r * a).powi(2);
        let (iat, iat2) = self.fb.accel.at(t)?;
        let dv = t - st.t;
        let v = st.v - (st.bias * dv - (iat - st.accel.0));
        let v_var = st.v_var + cfg.ax_sd.powi(2) * (iat2 - st.accel.1) + st.bias_var * dv * dv;
        (m.is_finite() && v.is_finite()).then_some((m, m_var, v.max(0.0), v_var))
    }

    /// At a wheel lock with a_x: the ramp's force balance ([`Self::force_balance`]) gives the
    /// mass and the speed whatever the tyre curve. Where the bank's reported mass or speed
    /// lies beyond [`FB_GATE_SIGMA`] of the force balance's σ from it, or is less precise
    /// than it (the class mixture spread over classes that disagree), the class curves did
    /// not fit the ramp (a road none of them is: another tyre, friction between the classes)
    /// and what the bank learnt along them is not the car: every class takes the force
    /// balance's mass and speed, with their variances, and the wheel at rest (its
    /// measurement, which a class still rolling would reject at its NIS gate). Otherwise the
    /// bank's own estimate, the more precise where its curve fits, is kept (on the Table 1
    /// roads it always is: their figures are unchanged to the printed digit).
    fn lock_from_force_balance(&mut self, t: f64) {
        let Some((m, m_var, v, v_var)) = self.force_balance(t) else {
            return;
        };
        let (x, p) = self.reported();
        // Without the brake-calibration consider term: a gain error moves both alike.
        let bank_m_var = (p[(3, 3)] - (x[3] * self.cfg.brake_gain_sd).powi(2)).max(0.0);
        let gate = FB_GATE_SIGMA.powi(2);
        let fits = (x[3] - m).powi(2) <= gate * m_var
            && (x[1] - v).powi(2) <= gate * v_var
            && bank_m_var <= m_var
            && p[(1, 1)] <= v_var;
        if fits {
            return;
        }
        self.replace_by_force_balance((m, m_var, v, v_var), 0.0);
    }

    /// Every class no longer explains the rolling wheel (its ω beyond every class's NIS
    /// gate while braking, [`FB_TAKE_SAMPLES`] samples in a row): the curves have stopped
    /// fitting, so the force balance's mass and
    /// speed replace the bank's, with the wheel at its measurement `z`.
    fn take_force_balance(&mut self, t: f64, z: f64) {
        if let Some(fb) = self.force_balance(t) {
            self.replace_by_force_balance(fb, z.max(0.0));
        }
        self.unexplained = 0;
    }

    /// Every class takes the force balance's mass and speed (with their variances) and the
    /// wheel speed `omega` (with the measurement's variance), uncorrelated with the rest.
    fn replace_by_force_balance(&mut self, (m, m_var, v, v_var): (f64, f64, f64, f64), omega: f64) {
        let r_w = self.cfg.omega_sd.powi(2);
        let eig_floor = self.cfg.core.eig_floor;
        // A replacement, not a jump (`jumped`).
        self.forget_mass_history();
        self.break_all();
        for mb in self.members.iter_mut() {
            let (mut y, mut c) = Q::to_physical(&mb.ekf.x, &mb.ekf.p);
            y[Q::W] = omega;
            y[Q::V] = v;
            y[Q::KAPPA] = m;
            for (k, var) in [(Q::W, r_w), (Q::V, v_var), (Q::KAPPA, m_var)] {
                for i in 0..N {
                    c[(i, k)] = 0.0;
                    c[(k, i)] = 0.0;
                }
                c[(k, k)] = var;
            }
            let (xi, pi) = Q::from_physical(&y, &c);
            mb.ekf.x = xi;
            mb.ekf.p = floor_eigen(&pi, &mb.model.scales(), eig_floor);
        }
    }

    /// At a wheel lock: the friction is now the tyre's sliding friction, which each class's
    /// curve at λ = 1 knows only roughly (Table 1's classes and other published sets differ
    /// there by up to 2×). Each class's friction scale gets `LOCK_SCALE_SD`² more variance in
    /// physical coordinates (the mass and its variance as they were), so that a_x can pull it
    /// to the sliding friction it measures. Only with a_x: without it nothing measures the
    /// sliding friction, and the wider scale only loosened the speed (v RMSE 0.05–0.10 →
    /// 0.09–0.16 m/s on the Table 1 roads).
    fn open_sliding_scale(&mut self) {
        self.break_all();
        for mb in self.members.iter_mut() {
            let (y, mut p) = Q::to_physical(&mb.ekf.x, &mb.ekf.p);
            p[(Q::S, Q::S)] += LOCK_SCALE_SD.powi(2) * y[Q::S].powi(2);
            let (x, pi) = Q::from_physical(&y, &p);
            mb.ekf.x = x;
            mb.ekf.p = floor_eigen(&pi, &mb.model.scales(), self.cfg.core.eig_floor);
        }
    }

    /// The measured brake torque is the input the mass is weighed against: a torque state
    /// that has fallen behind it (the other measurements pulled it through their
    /// correlations, or a ramp outran its rate) would otherwise have the NIS gate reject every
    /// torque sample while the wheel speed and a_x are accepted and explained by a wrong mass
    /// (seen as the mass collapsing to a quarter of the truth in steady braking with a_x).
    /// Where a member's torque sample would be rejected (NIS above the core's gate), its torque
    /// variance grows until the NIS is [`TORQUE_FOLLOW_NIS`] (and its rate's by as much per
    /// sample interval), so that the update follows the measurement.
    fn follow_torque(&mut self, z: f64) {
        let r = self.cfg.tb_sd.powi(2);
        let gate = self.cfg.core.nis_gate;
        let dt = if self.dt_tb_nom.is_finite() && self.dt_tb_nom > 0.0 {
            self.dt_tb_nom
        } else {
            0.01
        };
        let lagging: Vec<f64> = self
            .members
            .iter()
            .map(|mb| {
                let nu = z - mb.ekf.x[Q::T];
                let s = mb.ekf.p[(Q::T, Q::T)] + r;
                if nu * nu > gate * s {
                    nu * nu / TORQUE_FOLLOW_NIS - s
                } else {
                    0.0
                }
            })
            .collect();
        if lagging.iter().all(|&e| e <= 0.0) {
            return;
        }
        self.break_all();
        for (mb, add) in self.members.iter_mut().zip(lagging) {
            if add > 0.0 {
                mb.ekf.p[(Q::T, Q::T)] += add;
                mb.ekf.p[(Q::R, Q::R)] += add / (dt * dt);
            }
        }
    }

    /// A change of the torque's rate (the knee at the end of a ramp, a ramp starting from a
    /// hold) that the integrated random walk cannot follow: its prediction runs on at the old
    /// rate with a σ of about 1 N·m while the samples bend away, and the wheel-speed and a_x
    /// updates then explain the torque error with the speed, the friction scale and the mass
    /// (overconfident by 10–100 in NEES in ramp-hold and decel braking, docs/ESTIMATOR.md
    /// "Consistency"). Detected as in manoeuvre detection for target tracking: the sum of the
    /// most probable class's last [`TORQUE_MANOEUVRE_N`] normalised torque innovations beyond
    /// ±[`TORQUE_MANOEUVRE_Z`]·√n. Then every class's torque variance grows by the mean
    /// innovation squared and its rate's by the rate change that builds that error over the
    /// window, and the window restarts.
    fn torque_manoeuvre(&mut self, z: f64) {
        let r = self.cfg.tb_sd.powi(2);
        let mb = &self.members[self.map];
        let nu = z - mb.ekf.x[Q::T];
        let s = mb.ekf.p[(Q::T, Q::T)] + r;
        if !(nu.is_finite() && s > 0.0) {
            return;
        }
        self.torque_innov.push_back((nu, nu / s.sqrt()));
        while self.torque_innov.len() > TORQUE_MANOEUVRE_N {
            self.torque_innov.pop_front();
        }
        let n = self.torque_innov.len();
        if n < TORQUE_MANOEUVRE_N {
            return;
        }
        let sum: f64 = self.torque_innov.iter().map(|(_, e)| e).sum();
        if sum.abs() <= TORQUE_MANOEUVRE_Z * (n as f64).sqrt() {
            return;
        }
        let mean = self.torque_innov.iter().map(|(v, _)| v).sum::<f64>() / n as f64;
        let dt = if self.dt_tb_nom.is_finite() && self.dt_tb_nom > 0.0 {
            self.dt_tb_nom
        } else {
            0.01
        };
        let rate = mean / (0.5 * n as f64 * dt);
        self.break_all();
        for mb in self.members.iter_mut() {
            mb.ekf.p[(Q::T, Q::T)] += mean * mean;
            mb.ekf.p[(Q::R, Q::R)] += rate * rate;
        }
        self.torque_innov.clear();
    }

    /// Covariance matching on the torque samples (`tb` the new one, `dt` since the last):
    /// the torque's variability from the first differences, var(Δz) = q_T Δt + 2σ_T² (decides
    /// excitation), and the torque-rate density from the second differences, var(Δ²z) =
    /// (2/3) q_Ṫ h³ + 6σ_T² for spacing h (with jitter: the difference of the two slopes times
    /// their mean interval, and its noise term to match). The noise is subtracted with a 3σ
    /// margin for the running mean's own scatter, so that pure sensor noise leaves both at
    /// their floors. Only samples at the regular spacing count: a live bus can deliver frames
    /// bunched after a stall, and one second difference over a 20 µs interval would blow the
    /// density up for a second. The regular spacing is a running mean of the intervals within
    /// a factor 2 of it; five irregular intervals in a row restart it (the rate changed).
    fn adapt_torque_noise(&mut self, tb: f64, dt: f64) {
        let cfg = self.cfg;
        let a = cfg.torque_alpha;
        let regular = |nom: f64, d: f64| d >= 0.5 * nom && d <= 2.0 * nom;
        if !self.dt_tb_nom.is_finite() || self.irregular >= 5 {
            self.dt_tb_nom = dt;
            self.irregular = 0;
        } else if regular(self.dt_tb_nom, dt) {
            self.dt_tb_nom += a * (dt - self.dt_tb_nom);
            self.irregular = 0;
        } else {
            self.irregular += 1;
        }
        let nom = self.dt_tb_nom;
        let prev_dt = self.dt_tb_prev;
        let prev_regular = self.tb_prev.is_finite() && regular(nom, prev_dt);
        self.dt_tb_prev = dt;
        if !regular(nom, dt) {
            return;
        }
        let margin = 1.0 + 3.0 * (2.0 * a / (2.0 - a)).sqrt();
        let var = cfg.tb_sd.powi(2);
        let dz = tb - self.tb;
        self.dz2 += a * (dz * dz - self.dz2);
        self.q_torque = ((self.dz2 - margin * 2.0 * var) / nom).max(cfg.q_torque);
        if prev_regular {
            let (i1, i0) = (dt, prev_dt);
            let h = 0.5 * (i1 + i0);
            let d2 = ((tb - self.tb) / i1 - (self.tb - self.tb_prev) / i0) * h;
            let noise =
                var * h * h * (1.0 / (i1 * i1) + (1.0 / i1 + 1.0 / i0).powi(2) + 1.0 / (i0 * i0));
            self.d2z2 += a * (d2 * d2 - self.d2z2);
            self.q_rate =
                ((self.d2z2 - margin * noise) / (2.0 / 3.0 * h.powi(3))).max(cfg.q_torque_rate);
        }
    }

    /// Move each class whose slip estimate lies beyond `beyond_peak_factor` × its curve's
    /// peak to the slip λ_l < peak with μ(λ_l) = μ(λ̂) (same force, stable branch): v = ωr/(1 −
    /// λ_l), and the speed variance grows by the square of the move. The mass was learnt
    /// along the wrong speed trajectory: a speed error δv built up over the time t since the
    /// stop began means a deceleration error δv/t, i.e. a relative mass error δv/(a t), whose
    /// square is added to the mass variance.
    fn flip_to_stable_branch(&mut self) {
        let cfg = self.cfg;
        let r = self.r;
        let since = self
            .tally
            .events
            .open()
            .map_or(1.0, |ev| (self.t - ev.start).max(0.5));
        self.break_all();
        for mb in self.members.iter_mut() {
            let curve = *mb.model.curve();
            let peak = curve.peak_slip();
            let x = &mut mb.ekf.x;
            let (lam, _, _) = mb.model.slip(x);
            if !(lam > cfg.beyond_peak_factor * peak && lam < cfg.lock_slip) || x[Q::W] <= 0.0 {
                continue;
            }
            let target = curve.mu(lam);
            // μ rises monotonically on [0, peak]: bisect for μ(λ_l) = target.
            let (mut lo, mut hi) = (0.0, peak);
            for _ in 0..60 {
                let mid = 0.5 * (lo + hi);
                if curve.mu(mid) < target {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            let lam_l = 0.5 * (lo + hi);
            let v_new = x[Q::W] * r / (1.0 - lam_l);
            let dv = v_new - x[Q::V];
            x[Q::V] = v_new;
            let decel = (G * x[Q::S] * curve.mu(lam_l)).max(0.1);
            let dk = x[Q::KAPPA] * dv.abs() / (decel * since);
            mb.ekf.p[(Q::V, Q::V)] += dv * dv;
            mb.ekf.p[(Q::KAPPA, Q::KAPPA)] += dk * dk;
        }
    }

    /// Start of a stop: every class gets the mixture's mass (the load is shared, a class
    /// that was improbable in the last stop carries a meaningless one), its friction scale
    /// goes back to the prior and the class probabilities to their prior (`class_prior`).
    fn resync(&mut self) {
        let p = self.probabilities();
        let phys: Vec<(Vector<N>, Matrix<N>)> = self
            .members
            .iter()
            .map(|m| Q::to_physical(&m.ekf.x, &m.ekf.p))
            .collect();
        let m_mix: f64 = phys.iter().zip(p).map(|((x, _), p)| p * x[Q::KAPPA]).sum();
        let v_mix: f64 = phys
            .iter()
            .zip(p)
            .map(|((x, c), p)| p * (c[(Q::KAPPA, Q::KAPPA)] + (x[Q::KAPPA] - m_mix).powi(2)))
            .sum();
        let s_var = self.cfg.s_sd.powi(2);
        self.break_all();
        for (mb, (mut x, mut c)) in self.members.iter_mut().zip(phys) {
            x[Q::KAPPA] = m_mix;
            x[Q::S] = 1.0;
            for i in 0..N {
                for k in [Q::KAPPA, Q::S] {
                    if i != k {
                        c[(i, k)] = 0.0;
                        c[(k, i)] = 0.0;
                    }
                }
            }
            c[(Q::KAPPA, Q::KAPPA)] = v_mix;
            c[(Q::S, Q::S)] = s_var;
            let (xi, pi) = Q::from_physical(&x, &c);
            mb.ekf.x = xi;
            mb.ekf.p = floor_eigen(&pi, &mb.model.scales(), self.cfg.core.eig_floor);
        }
        for (mb, prior) in self.members.iter_mut().zip(self.cfg.class_prior) {
            mb.logp = prior.ln();
        }
    }

    fn braking(&self) -> bool {
        self.tb >= self.cfg.tb_gate.max(4.0 * self.cfg.tb_sd)
    }

    /// IMM mixing of the shared states [ω, v, m, b_a]; each s_i stays local (it scales a
    /// different curve in each model).
    fn mix(&mut self, dt: f64) {
        let p = self.probabilities();
        let stay = (1.0 - dt / self.cfg.sojourn_s).clamp(0.5, 1.0);
        // Switching from i goes to j ≠ i in proportion to j's prior (uniform: (1 − stay)/3);
        // a class alone in the prior stays.
        let prior = self.cfg.class_prior;
        let others = |i: usize| -> f64 { (0..K).filter(|&k| k != i).map(|k| prior[k]).sum() };
        let pi = |i: usize, j: usize| {
            let rest = others(i);
            match (i == j, rest > 0.0) {
                (true, true) => stay,
                (true, false) => 1.0,
                (false, true) => (1.0 - stay) * prior[j] / rest,
                (false, false) => 0.0,
            }
        };
        // Mixed in physical coordinates (the mass is shared, κ = m·s is not).
        let shared = [Q::W, Q::V, Q::KAPPA, Q::B, Q::T, Q::R];
        let old: Vec<(Vector<N>, Matrix<N>)> = self
            .members
            .iter()
            .map(|m| Q::to_physical(&m.ekf.x, &m.ekf.p))
            .collect();
        let mut cbar = [0.0; K];
        for (j, c) in cbar.iter_mut().enumerate() {
            *c = (0..K).map(|i| pi(i, j) * p[i]).sum();
        }
        self.break_all();
        for j in 0..K {
            if cbar[j] <= 0.0 {
                // Excluded by the prior (nothing switches into it): left as it is.
                continue;
            }
            let w: Vec<f64> = (0..K).map(|i| pi(i, j) * p[i] / cbar[j]).collect();
            let mut x0 = old[j].0;
            for &a in &shared {
                x0[a] = (0..K).map(|i| w[i] * old[i].0[a]).sum();
            }
            let mut p0 = old[j].1;
            for &a in &shared {
                for &b in &shared {
                    p0[(a, b)] = (0..K)
                        .map(|i| {
                            w[i] * (old[i].1[(a, b)]
                                + (old[i].0[a] - x0[a]) * (old[i].0[b] - x0[b]))
                        })
                        .sum();
                }
            }
            if p0.cholesky().is_none() {
                for &a in &shared {
                    p0[(a, Q::S)] = 0.0;
                    p0[(Q::S, a)] = 0.0;
                }
            }
            let (x0, p0) = Q::from_physical(&x0, &p0);
            let m = &mut self.members[j];
            m.ekf.x = x0;
            m.ekf.p = floor_eigen(&p0, &m.model.scales(), self.cfg.core.eig_floor);
        }
        for ((m, c), prior) in self.members.iter_mut().zip(cbar).zip(prior) {
            m.logp = if prior > 0.0 {
                c.max(1e-300).ln()
            } else {
                f64::NEG_INFINITY
            };
        }
    }

    fn predict_to(&mut self, t: f64) {
        let dt = t - self.t;
        if dt.is_nan() || dt <= 0.0 {
            return;
        }
        self.t = t;
        if !self.initialised {
            return;
        }
        if dt > self.cfg.max_gap_s {
            // A gap in the log: do not integrate across it; the next wheel speed re-initialises.
            self.stale = true;
            return;
        }
        let cfg = self.cfg;
        if self.standstill {
            self.break_all();
            for m in self.members.iter_mut() {
                m.ekf.p[(Q::W, Q::W)] += cfg.q_omega * dt;
                m.ekf.p[(Q::V, Q::V)] += cfg.q_v * dt;
                m.ekf.p[(Q::B, Q::B)] += cfg.q_bias * dt;
            }
            return;
        }
        if cfg.imm {
            // Switching is counted in informative time, with the same weight as the class
            // evidence: a road change cannot show in the data while nothing excites the
            // classes' differences, and without evidence to hold it the Markov leak alone
            // would spread the probability over the classes (snow right at the end of 18 %
            // of the stops with the leak in real time).
            self.mix(dt * self.evidence_weight());
        }
        let braking = self.braking();
        for (k, m) in self.members.iter_mut().enumerate() {
            if cfg.class_prior[k] <= 0.0 {
                // Excluded by the prior: its probability is 0 and stays 0, so its filter
                // weighs nothing anywhere; it is not run.
                continue;
            }
            m.model.set_noise(&cfg, k, braking, self.q_rate);
            m.ekf.advance(&m.model, &(), dt);
        }
    }

    /// One scalar measurement in every member; returns the MAP member's NIS.
    fn update_all(&mut self, kind: MeasKind, z: f64, r: f64) -> f64 {
        let cfg = self.cfg;
        let braking = self.braking();
        let probs = self.probabilities();
        let mut outs: [Option<(f64, f64)>; K] = [None; K];
        for (k, m) in self.members.iter_mut().enumerate() {
            if cfg.class_prior[k] <= 0.0 {
                continue;
            }
            let Some((zhat, h)) = m.model.observe(&m.ekf.x, kind) else {
                continue;
            };
            let (lam, _, _) = m.model.slip(&m.ekf.x);
            let mut mask = Vector::<N>::repeat(1.0);
            // A locked wheel slides: a_x measures the sliding friction, which the class's
            // curve at λ = 1 does not know (the classes' and the published sets' sliding
            // friction differ by up to 2×). Let a_x move the friction scale (and through it
            // the speed the bank dead-reckons), with the mass held where the ramp left it.
            let sliding = kind == MeasKind::Accel
                && self.wheel_locked
                && braking
                && !self.standstill
                && m.ekf.x[Q::V] >= cfg.v_gate;
            if sliding {
                let (y0, p0) = Q::to_physical(&m.ekf.x, &m.ekf.p);
                mask[Q::B] = 0.0;
                let out = m.ekf.update_scalar(&m.model, z, zhat, &h, r, &mask);
                outs[k] = Some((out.innovation, out.s));
                let (mut y1, mut p1) = Q::to_physical(&m.ekf.x, &m.ekf.p);
                y1[Q::KAPPA] = y0[Q::KAPPA];
                for i in 0..N {
                    p1[(i, Q::KAPPA)] = 0.0;
                    p1[(Q::KAPPA, i)] = 0.0;
                }
                p1[(Q::KAPPA, Q::KAPPA)] = p0[(Q::KAPPA, Q::KAPPA)];
                let (xi, pi) = Q::from_physical(&y1, &p1);
                m.ekf.x = xi;
                m.ekf.p = floor_eigen(&pi, &m.model.scales(), cfg.core.eig_floor);
                continue;
            }
            if m.ekf.x[Q::V] < cfg.v_gate
                || lam > cfg.lock_slip
                || !braking
                || self.standstill
                || self.wheel_locked
            {
                mask[Q::S] = 0.0;
                mask[Q::KAPPA] = 0.0;
            }
            if braking && !self.standstill {
                // The bias is learnt while free rolling or standing only.
                mask[Q::B] = 0.0;
            }
            if self.standstill {
                mask[Q::W] = 0.0;
                mask[Q::V] = 0.0;
            }
            let out = m.ekf.update_scalar(&m.model, z, zhat, &h, r, &mask);
            outs[k] = Some((out.innovation, out.s));
            if kind == MeasKind::WheelSpeed {
                m.nis = out.nis;
                m.innov = out.innovation;
            }
        }
        // Class likelihood with the innovation variance pooled over the classes: only the
        // classes' different *predictions* are evidence, not their different confidence
        // (a stiffer wheel model would otherwise win on noise alone; docs/ESTIMATOR.md).
        // A measurement no class explains (every class's NIS beyond the core's gate: past
        // every curve's peak on a road none of them is, the wheel spinning down to a lock)
        // is no evidence for one class against another: with the likelihood clipped the
        // probabilities would only thrash between classes that are all wrong.
        let explained = outs
            .iter()
            .any(|o| o.is_some_and(|(nu, s)| s > 0.0 && nu * nu <= cfg.core.nis_gate * s));
        if kind == MeasKind::WheelSpeed {
            self.unexplained = if explained { 0 } else { self.unexplained + 1 };
        }
        if !self.standstill && explained {
            // Evidence weight: full while the brake torque moves (the classes differ in their
            // transient response), `quiet_weight` in steady braking, where the classes
            // explain the data equally well and only the noise models differ.
            let w_ev = self.evidence_weight();
            let (mut s_pool, mut wsum) = (0.0, 0.0);
            for (o, p) in outs.iter().zip(probs) {
                if let Some((_, s)) = o
                    && *s > 0.0
                    && s.is_finite()
                {
                    s_pool += p * s;
                    wsum += p;
                }
            }
            if wsum > 0.0 && cfg.pooled_likelihood {
                s_pool /= wsum;
            }
            for (m, o) in self.members.iter_mut().zip(outs) {
                if let Some((nu, s)) = o
                    && s > 0.0
                    && s.is_finite()
                {
                    let sv = if cfg.pooled_likelihood && wsum > 0.0 {
                        s_pool
                    } else {
                        s
                    };
                    m.logp +=
                        -0.5 * w_ev * ((nu * nu / sv).min(1e4) + (std::f64::consts::TAU * sv).ln());
                }
            }
        }
        self.normalise();
        self.members[self.map].nis
    }

    /// Weight of the class evidence (and of the IMM's switching time): full while the brake
    /// torque moves (the classes differ in their transient response), `quiet_weight` in
    /// steady braking, where the classes explain the data equally well and only the noise
    /// models differ, 0 while not braking (the braking model says nothing about the road).
    fn evidence_weight(&self) -> f64 {
        if !self.braking() || self.wheel_locked {
            0.0
        } else if self.t <= self.excited_until {
            1.0
        } else {
            self.cfg.quiet_weight
        }
    }

    fn update_map(&mut self) {
        let p = self.probabilities();
        let (best, pb) = p.iter().enumerate().fold(
            (0, -1.0),
            |acc, (i, &v)| if v > acc.1 { (i, v) } else { acc },
        );
        if best != self.map && (pb >= self.cfg.map_hysteresis || p[self.map] < 0.5) {
            self.map = best;
        }
    }

    /// Count the excitation of this braking event near the MAP curve's peak (see
    /// `BankConfig::ident_slip`) and the samples that carry mass information.
    fn update_identification(&mut self) {
        let cfg = self.cfg;
        if !self.braking() || self.standstill {
            return;
        }
        let measured = self.measured_mu();
        let mb = &self.members[self.map];
        let x = &mb.ekf.x;
        let (lam, _, _) = mb.model.slip(x);
        if x[Q::V] >= cfg.v_gate && self.recent.back().is_some_and(|&(_, w)| w * self.r < 0.5) {
            self.locked_in_event = true;
            self.ident_class = None;
        }
        if x[Q::V] < cfg.v_gate || lam > cfg.lock_slip {
            return;
        }
        self.tally.evidence.informative += 1;
        let curve = *mb.model.curve();
        let peak = x[Q::S] * curve.peak_mu();
        // The wheel decelerates by (1 − λ) of the car at steady slip.
        let measured = measured.map(|m| m / (1.0 - lam.clamp(0.0, 0.5)));
        let near_peak = !self.locked_in_event
            && self.t <= self.excited_until
            && (x[Q::S] - 1.0).abs() <= cfg.ident_scale_tol
            && lam >= cfg.ident_slip
            && curve.mu(lam) <= cfg.ident_bend * curve.dmu(0.0) * lam
            && x[Q::S] * curve.mu(lam) >= cfg.ident_peak_mu * peak
            && measured
                .is_some_and(|m| m >= cfg.ident_peak_mu * peak && m <= cfg.ident_over_mu * peak);
        if near_peak && !self.neighbour_fits(lam, x[Q::S] * curve.mu(lam)) {
            self.ident_count[self.map] += 1;
            if self.ident_count[self.map] >= cfg.ident_samples {
                self.ident_class = Some(self.map);
            }
        }
    }

    /// Whether another class (with a positive prior) explains the most probable class's
    /// operating point as well: its curve, scaled within 1 ± `ident_scale_tol` (what the
    /// claimed class is allowed), gives the utilised friction `mu` at a slip within ±2σ of
    /// the most probable class's λ̂, on the stable side of its peak (below
    /// `beyond_peak_factor` × its peak slip). Then the data do not separate the two here —
    /// below a curve's peak a higher-friction class at a little less slip, or a lower one
    /// near its peak, fits the same wheel — and the sample does not count toward a claim.
    fn neighbour_fits(&self, lam: f64, mu: f64) -> bool {
        let cfg = &self.cfg;
        let mb = &self.members[self.map];
        let (_, cov) = mb.model.output(&mb.ekf.x, &mb.ekf.p);
        let sd = cov[(2, 2)].max(0.0).sqrt();
        let (lo, hi) = ((lam - 2.0 * sd).max(0.0), lam + 2.0 * sd);
        let tol = cfg.ident_scale_tol;
        self.members.iter().enumerate().any(|(k, other)| {
            if k == self.map || cfg.class_prior[k] <= 0.0 {
                return false;
            }
            let c = other.model.curve();
            let stable = cfg.beyond_peak_factor * c.peak_slip();
            if lo > stable {
                return false;
            }
            // μ_k rises on [0, peak]: its range over [lo, min(hi, stable)].
            let top = c.mu(hi.min(c.peak_slip()));
            let bottom = c.mu(lo);
            mu >= (1.0 - tol) * bottom && mu <= (1.0 + tol) * top
        })
    }

    fn wheel_update(&mut self, t: f64, z: f64) -> Estimate {
        self.recent.push_back((t, z));
        while self
            .recent
            .front()
            .is_some_and(|&(t0, _)| t - t0 > self.cfg.ident_window_s)
        {
            self.recent.pop_front();
        }
        let gap = t - self.t;
        if !self.initialised || self.stale || gap.is_nan() || gap > self.cfg.max_gap_s {
            self.stale = false;
            // A gap in the log ends any open braking event (at the last estimate).
            if let Some(last) = self.tally.last {
                self.close_event(&last);
            }
            self.t = t;
            self.init(z);
        } else {
            self.predict_to(t);
        }
        let cfg = self.cfg;
        let r = self.r;
        let v_mix: f64 = {
            let p = self.probabilities();
            self.members
                .iter()
                .zip(p)
                .map(|(m, p)| p * m.ekf.x[Q::V])
                .sum()
        };
        let enter = cfg.v_standstill.max(3.0 * cfg.omega_sd * r);
        let leave = (2.0 * cfg.v_standstill).max(4.0 * cfg.omega_sd * r);
        if self.standstill {
            if z * r > leave {
                self.moving += 1;
            } else {
                self.moving = 0;
            }
            if self.moving >= 3 {
                self.standstill = false;
                self.moving = 0;
                self.init(z);
            }
        } else if v_mix < cfg.v_standstill && z.abs() * r < enter {
            self.standstill = true;
            self.moving = 0;
            self.break_all();
            for m in self.members.iter_mut() {
                let e = &mut m.ekf;
                e.x[Q::W] = 0.0;
                e.x[Q::V] = 0.0;
                for i in [Q::W, Q::V] {
                    for c in 0..N {
                        e.p[(i, c)] = 0.0;
                        e.p[(c, i)] = 0.0;
                    }
                }
                e.p[(Q::W, Q::W)] = cfg.omega_sd.powi(2);
                e.p[(Q::V, Q::V)] = cfg.v_standstill.powi(2);
            }
        }
        let was_locked = self.wheel_locked;
        self.wheel_locked = self.lock_gate(z, v_mix);
        if self.wheel_locked && !was_locked && self.seen_accel {
            self.lock_from_force_balance(t);
            self.open_sliding_scale();
        }
        let nis = if self.standstill {
            z * z / (2.0 * cfg.omega_sd.powi(2))
        } else {
            self.update_all(MeasKind::WheelSpeed, z, cfg.omega_sd.powi(2))
        };
        if self.unexplained >= FB_TAKE_SAMPLES
            && self.braking()
            && !self.standstill
            && !self.wheel_locked
            && self.seen_accel
        {
            self.take_force_balance(t, z);
        }
        if !self.standstill
            && !self.braking()
            && nis > cfg.drive_nis
            && self.members[self.map].innov > 0.0
        {
            // Not braking and the wheel does something the braking model cannot explain
            // (driven, accelerating): take the measured ω and free rolling.
            self.pin_free_rolling(z);
        }
        if nis > cfg.core.nis_gate {
            self.outlier_t = t;
        }
        self.update_map();
        self.update_identification();
        self.force_balance_sample(t, z);
        // Consistency is judged on braking samples: while coasting or driving the filter
        // follows ω loosely on purpose (q_omega_drive) and its NIS is small by design.
        if self.braking() && !self.standstill {
            self.tally.monitor.push(nis);
        }
        // Plausibility: steady braking beyond the peak of the most probable curve is an
        // unstable wheel mode; a filter that sits there for long has most likely converged to
        // the wrong branch of a flat curve (seen on snow), so it is reported as not converged.
        let mb = &self.members[self.map];
        let (lam, _, _) = mb.model.slip(&mb.ekf.x);
        let peak = mb.model.curve().peak_slip();
        let beyond = self.braking()
            && !self.standstill
            && mb.ekf.x[Q::V] > cfg.v_gate
            && lam > cfg.beyond_peak_factor * peak
            && lam < cfg.lock_slip;
        if beyond {
            self.beyond_since.get_or_insert(t);
        } else {
            self.beyond_since = None;
        }
        let implausible = self
            .beyond_since
            .is_some_and(|t0| t - t0 > cfg.beyond_peak_s);
        if implausible {
            // The force there equals the force at a slip on the stable side of the peak
            // (μ(λ_l) = μ(λ̂)), which the measurements cannot tell apart: move every class
            // that sits beyond its peak to that branch, with the speed change as variance.
            self.flip_to_stable_branch();
            self.beyond_since = None;
            self.flipped = true;
        }
        if implausible {
            self.forget_mass_history();
        }
        let mut healthy = self.tally.monitor.consistent() && !implausible && !self.flipped;
        let mut est = self.estimate(t, nis, healthy);
        let quiet = t - self.outlier_t <= JUMP_QUIET_S;
        if self.braking() && !self.standstill && quiet && self.quiet_from.is_none() {
            self.quiet_from = self
                .recent_mass
                .back()
                .map(|&(m, sd)| (self.quiet_map, m, sd));
        }
        // (The quiet period's note is taken whether or not it shows a jump.)
        if !quiet
            && let Some((k, m, sd)) = self.quiet_from.take()
            && self.braking()
            && !self.standstill
            && k != self.map
            && self.locked_in_event
            && (est.mass - m).abs() > JUMP_SIGMA * sd
        {
            self.jumped = true;
        }
        self.quiet_map = self.map;
        if self.braking() && !self.standstill && t - self.outlier_t > JUMP_QUIET_S {
            if self
                .recent_mass
                .iter()
                .any(|&(m, sd)| (est.mass - m).abs() > JUMP_SIGMA * sd)
            {
                self.jumped = true;
            }
            if self.recent_mass.len() == JUMP_WINDOW {
                self.recent_mass.pop_front();
            }
            self.recent_mass.push_back((est.mass, est.mass_sd));
        } else {
            self.recent_mass.clear();
        }
        if self.jumped {
            healthy = false;
            est.healthy = false;
        }
        est.mass_sd = est.mass_sd.hypot(self.curve_sd(est.surface, est.mass));
        self.tally.count(healthy);
        let est = sanitize(est, self.tally.last.as_ref());
        self.track_event(&est);
        if self.smoothing {
            let mut mk = [0; K];
            for (o, m) in mk.iter_mut().zip(&self.members) {
                *o = m.ekf.history_len();
            }
            self.marks.push((mk, est));
            if self.tally.events.open().is_none() && t - self.cut_t > super::SMOOTH_COAST_SEGMENT_S
            {
                // Long coasting: cut here so that the stretch can be smoothed and dropped.
                self.break_all();
            }
        }
        est
    }

    /// Mixture output: probability-weighted means, variances with the spread of the means.
    fn estimate(&self, t: f64, nis: f64, healthy: bool) -> Estimate {
        let p = self.probabilities();
        let states = self.member_states();
        let (mean, cov) = self.mixture(&states, &p);
        let sd = |i: usize| cov[(i, i)].max(0.0).sqrt();
        let (surface, p_surface) = self.reported_class();
        Estimate {
            t,
            omega: mean[0],
            v: mean[1],
            slip: mean[2],
            mu: mean[3],
            mass: mean[4],
            omega_sd: sd(0),
            v_sd: sd(1),
            slip_sd: sd(2),
            mu_sd: sd(3),
            mass_sd: sd(4),
            surface,
            p_surface,
            nis: if nis.is_finite() { nis.min(1e6) } else { 1e6 },
            healthy,
        }
    }

    /// Mixture of [ω, v, λ, μ, m] over the classes' internal states as one Gaussian: each
    /// class's covariance mapped from its state by the Jacobian of (ω, v, λ(ω, v),
    /// s·μ_class(λ), κ/s) with the brake-calibration consider term on the mass, then
    /// probability-weighted covariances plus the spread of the means.
    fn mixture(
        &self,
        states: &[(Vector<N>, Matrix<N>); K],
        p: &[f64; 4],
    ) -> (Vector5<f64>, Matrix5<f64>) {
        let per: [(Vector5<f64>, Matrix5<f64>); K] = std::array::from_fn(|k| {
            let (x, pm) = &states[k];
            let (y, mut c) = self.members[k].model.output(x, pm);
            c[(4, 4)] += (y[4] * self.cfg.brake_gain_sd).powi(2);
            (y, c)
        });
        let mean: Vector5<f64> = per.iter().zip(p).map(|((x, _), w)| x * *w).sum();
        let cov = per
            .iter()
            .zip(p)
            .map(|((x, c), w)| (c + (x - mean) * (x - mean).transpose()) * *w)
            .sum();
        (mean, cov)
    }

    /// The members' internal states.
    fn member_states(&self) -> [(Vector<N>, Matrix<N>); K] {
        std::array::from_fn(|k| (self.members[k].ekf.x, self.members[k].ekf.p))
    }

    /// Keep the forward pass of every class for [`BankFilter::smoothed`]. Call before the
    /// first measurement.
    pub fn enable_smoothing(&mut self) {
        self.smoothing = true;
        for m in self.members.iter_mut() {
            m.ekf.record_history();
        }
    }

    /// The track so far, smoothed: each class's filter by RTS between the points where the
    /// bank changed its state from outside (stop start, free-rolling pin, standstill, IMM
    /// mixing), mixed with the class probabilities at the end of the braking event the sample
    /// belongs to (the forward probabilities outside events). Class, NIS and health are the
    /// forward pass's. Empty unless [`BankFilter::enable_smoothing`] was called.
    pub fn smoothed(&self) -> Vec<Estimate> {
        if !self.smoothing {
            return Vec::new();
        }
        let per_member: Vec<Vec<(Vector<N>, Matrix<N>)>> = self
            .members
            .iter()
            .enumerate()
            .map(|(k, m)| {
                let marks: Vec<usize> = self.marks.iter().map(|(mk, _)| mk[k]).collect();
                let hist = m.ekf.history.as_deref().unwrap_or(&[]);
                rts(hist, (m.ekf.x, m.ekf.p), &marks)
            })
            .collect();
        let mut event_p = self.event_p.clone();
        if let (Some(ev), Some(l)) = (self.tally.events.open(), &self.tally.last) {
            event_p.push((ev.start, l.t, self.probabilities()));
        }
        self.smoothed_rows(&self.marks, &per_member, &event_p)
    }

    /// Streaming form of [`BankFilter::smoothed`]: smooth and return the rows before the
    /// last cut (a break in every member) whose class weights are known (all rows before an
    /// open braking event), and drop their records. Rows equal those of `smoothed()` over
    /// the whole run.
    pub fn drain_smoothed(&mut self) -> Vec<Estimate> {
        if !self.smoothing {
            return Vec::new();
        }
        let ready = match self.tally.events.open() {
            Some(ev) => self.marks.partition_point(|(_, f)| f.t < ev.start),
            None => self.marks.len(),
        };
        let c = self.cuts.partition_point(|(n, _)| *n <= ready);
        if c == 0 {
            return Vec::new();
        }
        let (n, jb) = self.cuts[c - 1];
        self.cuts.drain(..c);
        let mut per_member = Vec::with_capacity(K);
        for (k, m) in self.members.iter_mut().enumerate() {
            let hist = m.ekf.take_history_through(jb[k]);
            let marks: Vec<usize> = self.marks[..n].iter().map(|(mk, _)| mk[k]).collect();
            per_member.push(
                super::core::rts_through_break(&hist, &marks)
                    .expect("a cut is at a break in every member"),
            );
        }
        let rows = self.smoothed_rows(&self.marks[..n], &per_member, &self.event_p);
        self.marks.drain(..n);
        for (mk, _) in self.marks.iter_mut() {
            for k in 0..K {
                mk[k] -= jb[k] + 1;
            }
        }
        for (_, cj) in self.cuts.iter_mut() {
            for k in 0..K {
                cj[k] -= jb[k] + 1;
            }
        }
        for (cn, _) in self.cuts.iter_mut() {
            *cn -= n;
        }
        if let Some(last) = rows.last() {
            self.event_p.retain(|(_, end, _)| *end >= last.t);
        }
        rows
    }

    /// Records of the forward pass currently stored for smoothing (all classes).
    pub fn stored_records(&self) -> usize {
        self.members.iter().map(|m| m.ekf.history_len()).sum()
    }

    /// Mark a break in every member's history (before changing the states from outside the
    /// filter equations) and remember it as a cut for [`BankFilter::drain_smoothed`].
    fn break_all(&mut self) {
        if !self.smoothing {
            return;
        }
        let mut jb = [0; K];
        for (j, m) in jb.iter_mut().zip(self.members.iter_mut()) {
            *j = m.ekf.history_len();
            m.ekf.mark_break();
        }
        let n = self.marks.len();
        self.cut_t = self.t;
        match self.cuts.last_mut() {
            Some(last) if last.0 == n => *last = (n, jb),
            _ => self.cuts.push((n, jb)),
        }
    }

    /// Smoothed rows from the members' smoothed states at `marks`, mixed with the class
    /// probabilities at the end of each row's braking event (forward ones outside events).
    fn smoothed_rows(
        &self,
        marks: &[([usize; K], Estimate)],
        per_member: &[Vec<(Vector<N>, Matrix<N>)>],
        event_p: &[(f64, f64, [f64; 4])],
    ) -> Vec<Estimate> {
        marks
            .iter()
            .enumerate()
            .map(|(i, (_, f))| {
                let p = event_p
                    .iter()
                    .find(|(a, b, _)| f.t >= *a && f.t <= *b)
                    .map(|(_, _, p)| *p)
                    .unwrap_or(f.p_surface);
                let mut states: [(Vector<N>, Matrix<N>); K] =
                    std::array::from_fn(|k| per_member[k][i]);
                for (m, (x, _)) in self.members.iter().zip(states.iter_mut()) {
                    m.model.constrain(x);
                }
                let (mean, cov) = self.mixture(&states, &p);
                let sd = |i: usize| cov[(i, i)].max(0.0).sqrt();
                sanitize(
                    Estimate {
                        omega: mean[0],
                        v: mean[1],
                        slip: mean[2],
                        mu: mean[3],
                        mass: mean[4],
                        omega_sd: sd(0),
                        v_sd: sd(1),
                        slip_sd: sd(2),
                        mu_sd: sd(3),
                        mass_sd: sd(4).hypot(self.curve_sd(f.surface, mean[4])),
                        ..*f
                    },
                    Some(f),
                )
            })
            .collect()
    }

    /// The peak μ of the MAP class's scaled curve, ŝ·μ*_class.
    fn peak_mu(&self) -> f64 {
        let m = &self.members[self.map];
        m.ekf.x[Q::S] * m.model.curve().peak_mu()
    }

    fn track_event(&mut self, e: &Estimate) {
        let braking = self.braking() && !self.standstill;
        let peak = self.peak_mu();
        match self.tally.events.track(e, braking, self.standstill, peak) {
            EventEdge::Started => {
                // A new stop: the road may differ from the last one.
                self.resync();
                self.flipped = false;
                self.jumped = false;
                self.forget_mass_history();
                self.ident_class = None;
                self.ident_count = [0; K];
                self.locked_in_event = false;
                self.shape_ax = ShapeFit::default();
            }
            EventEdge::Ended => self.close_event(e),
            EventEdge::None => {}
        }
    }

    fn close_event(&mut self, e: &Estimate) {
        if let Some(start) = self.tally.events.open().map(|ev| ev.start) {
            self.event_p.push((start, e.t, self.probabilities()));
            self.tally.events.close(e, e.p_surface[self.map]);
        }
    }
}

impl<const N: usize, Q: ClassModel<N>> Estimator for Bank<N, Q> {
    fn step(&mut self, m: &Measurement) -> Option<Estimate> {
        if !self.tally.accept(m) {
            return None;
        }
        let cfg = self.cfg;
        match m.kind {
            MeasKind::BrakeTorque => {
                self.predict_to(m.t);
                let tb = m.value.max(0.0);
                self.tally.evidence.brake_samples += 1;
                // A jump between samples beyond the noise: let the torque state follow it.
                let noise = 3.0 * std::f64::consts::SQRT_2 * cfg.tb_sd;
                let dz = tb - self.tb;
                self.tb_jump = (dz.abs() - noise).max(0.0);
                let dt_t = m.t - self.t_tb;
                if self.t_tb.is_finite() && dt_t > 0.0 {
                    self.adapt_torque_noise(tb, dt_t);
                }
                self.fb.torque.add(m.t, m.value);
                self.tb_prev = self.tb;
                self.t_tb = m.t;
                self.tb = tb;
                if self.tb_jump > 0.0 || self.q_torque > cfg.q_torque + cfg.excitation_q {
                    self.excited_until = m.t + cfg.excitation_hold_s;
                }
                if self.initialised && !self.stale {
                    if self.tb_jump > 0.0 {
                        // The torque and its rate may have changed by as much.
                        let rate_var = if self.dt_tb_nom.is_finite() {
                            (self.tb_jump / self.dt_tb_nom).powi(2)
                        } else {
                            0.0
                        };
                        self.break_all();
                        for mb in self.members.iter_mut() {
                            mb.ekf.p[(Q::T, Q::T)] += self.tb_jump.powi(2);
                            mb.ekf.p[(Q::R, Q::R)] += rate_var;
                        }
                    }
                    self.torque_manoeuvre(m.value);
                    self.follow_torque(m.value);
                    self.update_all(MeasKind::BrakeTorque, m.value, cfg.tb_sd.powi(2));
                }
                None
            }
            MeasKind::WheelSpeed => {
                let e = self.wheel_update(m.t, m.value);
                self.tally.last = Some(e);
                Some(e)
            }
            MeasKind::VehicleSpeed => {
                if self.initialised && !self.standstill {
                    self.predict_to(m.t);
                    if !self.stale {
                        self.update_all(MeasKind::VehicleSpeed, m.value, cfg.vref_sd.powi(2));
                    }
                }
                None
            }
            MeasKind::Accel => {
                self.seen_accel = true;
                self.fb.accel.add(m.t, m.value);
                if self.initialised {
                    self.predict_to(m.t);
                    if !self.stale {
                        self.update_all(MeasKind::Accel, m.value, cfg.ax_sd.powi(2));
                        self.shape_accel_sample(m.value);
                    }
                }
                None
            }
            // The quarter car uses wheel 0 only and has no drive torque.
            MeasKind::OtherWheelSpeed(_) | MeasKind::DriveTorque => None,
        }
    }

    fn name(&self) -> &'static str {
        "bank"
    }

    fn enable_smoothing(&mut self) -> bool {
        Bank::enable_smoothing(self);
        true
    }

    fn smoothed(&self) -> Vec<Estimate> {
        Bank::smoothed(self)
    }

    fn drain_smoothed(&mut self) -> Vec<Estimate> {
        Bank::drain_smoothed(self)
    }

    fn summary(&self) -> Summary {
        let (mass, mass_sd) = match &self.tally.last {
            Some(l) => (l.mass, l.mass_sd),
            None => (self.m0, self.m0_sd),
        };
        let (surface, p_surface) = self.reported_class();
        // The σ without the brake-calibration and curve-shape terms: what the data did.
        let curve = self
            .tally
            .last
            .as_ref()
            .map_or(0.0, |l| self.curve_sd(l.surface, l.mass));
        let sd_data = (mass_sd.powi(2) - (mass * self.cfg.brake_gain_sd).powi(2) - curve.powi(2))
            .max(0.0)
            .sqrt();
        let (mass_observable, mass_reason) = if self.tally.last.is_some() {
            self.tally
                .evidence
                .verdict(sd_data, self.m0_sd, self.cfg.v_gate)
        } else {
            (false, "no wheel-speed measurement".to_string())
        };
        // Not observable: the prior is what the filter knows, whatever its random walk
        // between stops did to the variance.
        let (mass, mass_sd) = if mass_observable {
            (mass, mass_sd)
        } else {
            (self.m0, self.m0_sd)
        };
        let p_event = self.tally.last.map_or(0.0, |l| l.p_surface[self.map]);
        // The most probable class's filter counts the rejections: the other classes' filters
        // reject the samples their curve cannot explain, which says nothing about the log.
        self.tally.summary(
            (mass, mass_sd),
            surface,
            p_surface,
            (mass_observable, mass_reason),
            self.members.get(self.map).map_or(0, |m| m.ekf.rejected),
            p_event,
        )
    }
}
