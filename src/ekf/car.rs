//! The whole-car filter (`--filter car`, the default with a car vehicle file): the
//! longitudinal force balance of the total mass, every wheel speed fused, grade and sensor
//! offsets as states. docs/ESTIMATOR.md, "Whole car", gives the model and its departures.
//!
//! State x = [v, w, c, e]: the speed v (m/s), the inverse mass w = 1/m (1/kg), the
//! accelerometer's offset c (m/s²: its bias, the rolling resistance per mass and any
//! unmodelled force per mass such as creep torque) and the offset e between the
//! accelerometer and the speed's derivative (m/s²: its bias plus g·sin θ of the grade).
//!
//! ```text
//! F   = T_b/r + (J_tot/r²)·v̇ + ½ρC_dA v² − T_d/r        (known forces, N)
//! v̇   = −w·F + c − e
//! a_x = −w·F + c   (rolling)          a_x = e   (standing: the brake holds the car)
//! r·ω_i = v        (every wheel, slip in the noise)
//! ```
//! The balance is linear in w given F, so the accelerometer's update is the exact linear
//! regression of a_x on the brake force with an intercept (c): the mass follows from how force
//! and deceleration change together within a braking event, whatever the grade, the bias and
//! a constant creep torque.

use super::core::NisMonitor;
use super::quarter::G;
use super::{BrakeEvent, Estimate, Estimator, MassEvidence, MeasKind, Measurement, Summary};
use crate::vehicle::CarVehicle;
use nalgebra::{SMatrix, SVector};

const N: usize = 5;
const V: usize = 0;
const W: usize = 1;
const C: usize = 2;
const E: usize = 3;
const K: usize = 4;
type Vec4 = SVector<f64, N>;
type Mat4 = SMatrix<f64, N, N>;

fn unit(i: usize) -> Vec4 {
    let mut h = Vec4::zeros();
    h[i] = 1.0;
    h
}

/// Tuning of the whole-car filter.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CarConfig {
    /// White noise of one wheel-speed sample besides its quantisation (m/s at the tyre):
    /// turning, tyre and road irregularity.
    pub wheel_speed_sd: f64,
    /// Slip of a wheel as noise, a fraction of v (gentle braking and driving: 0.1–2 %).
    pub slip_sd: f64,
    /// Accelerometer noise (m/s²).
    pub ax_sd: f64,
    /// Model error of the known forces as a fraction of w·F (torque-signal timing, pitch,
    /// load transfer), in the variance of one accelerometer sample (a block of n: /n).
    pub force_error: f64,
    /// Process noise of v (m/s²)²/s: force timing and unmodelled forces.
    pub q_v: f64,
    /// Random walk of the offset c while braking above the speed gate ((m/s²)²/s: the creep
    /// and the bias are constant within an event) and otherwise (the drive force is unknown).
    pub q_c_braking: f64,
    pub q_c_free: f64,
    /// Random walk of the offset e (grade changes), (m/s²)²/s.
    pub q_e: f64,
    /// Random walk of the inverse mass, as a fraction of w per √s (load changes between stops).
    pub q_w_rel: f64,
    /// Priors of c about −c_rr·g and of e about 0 (m/s²).
    pub c_sd0: f64,
    pub e_sd0: f64,
    /// Mass updates only above this speed (m/s): near standstill the brake torque holds
    /// rather than decelerates, and creep torque varies.
    pub v_gate: f64,
    /// Braking when the total brake torque exceeds this (N·m).
    pub brake_threshold_nm: f64,
    /// A wheel slipping more than this against the car's speed is locking (ABS territory):
    /// the brake torque is then not the tyre force, so its sample is not fused into v and the
    /// mass is closed for 0.3 s.
    pub lock_slip: f64,
    /// Accelerometer bias uncertainty in the utilised friction's σ (m/s²).
    pub bias_sd: f64,
    /// White noise of the brake-torque signal (N·m of the total): the accelerometer's
    /// regression on the brake force is done on block means (`block_s`) so that this noise,
    /// in the regressor, does not bias the mass up (errors in variables).
    pub brake_sd_nm: f64,
    /// Length of the accelerometer/brake-force blocks of the mass regression (s).
    pub block_s: f64,
    /// Slip per utilised friction κ (the tyre's inverse slip stiffness, the wheels read
    /// v·(1 − κ·μ)): prior mean and σ, random walk ((1/s)).
    pub kappa0: f64,
    pub kappa_sd0: f64,
    pub q_kappa: f64,
    /// A wheel slipping more than this beyond κ·μ is in deep slip (past the tyre's linear
    /// region: snow's peak is near 6 %): not fused, and while braking the mass is closed
    /// to the end of the braking event (a locking wheel's brake torque is not its tyre force).
    pub deep_slip: f64,
    /// Process noise of v while it is dead-reckoned from a_x ((m/s)²/s), and while braking
    /// (the wheels slip by κ·μ, so v̂ is held to the dead reckoning more tightly).
    pub q_v_ax: f64,
    pub q_v_ax_braking: f64,
    /// σ added to the offset c when a braking event starts (m/s²).
    pub c_sd_onset: f64,
    /// A lift-off before the brake: the offset c fell by at least `lift_off_drop` (m/s²)
    /// while not braking, within `lift_off_window_s` before the onset and at least
    /// `lift_off_settle_s` before it. The drive force was then already gone at the onset
    /// (the car coasted in gear), c has learnt the coast's level, and only
    /// `c_sd_onset_coasting` is added to it: the force step of the brake then carries the
    /// mass.
    pub lift_off_drop: f64,
    pub lift_off_window_s: f64,
    pub lift_off_settle_s: f64,
    pub c_sd_onset_coasting: f64,
    /// Random walk of c while coasting after a lift-off ((m/s²)²/s; with a brake force
    /// signal only: the coast's c is kept for the brake's force step, and without one there is
    /// no mass to learn); a block whose a_x is more than 3σ off ends the coast (the driver is
    /// back on a pedal), and so does a brake onset.
    pub q_c_coast: f64,
    /// The mass learns only while the brake torque moves: up to this long (s) after the
    /// low-passed torque last left the range it has spanned in this braking event. In a
    /// steady hold the force does not change, the data carry no mass information beyond the
    /// brake signal's noise, and the bias-compensated regression would only random-walk w
    /// (a 30-s hold on snow drifted to 5× the mass).
    pub steady_s: f64,
    /// A braking event ends once the torque has stayed below the threshold this long (s).
    pub release_s: f64,
    /// While braking with a_x (and no wheel in deep slip) the wheels also correct the offset
    /// e: in a steady deceleration the wheels' slope is v̇·(1 − κμ), so e (grade + bias) is
    /// observable, whereas the 0.2 s of free rolling before a brake onset leave it at
    /// σ ≈ 0.1–0.3 m/s² and a drive-to-brake transition can tilt it. On deep slip e goes
    /// back to its value at the onset (the wheels sliding into it have tilted it).
    pub e_while_braking: bool,
    /// The wheels' inertia term from the wheels' own mean speed, block to block, instead of
    /// the body's deceleration a_x − e: a wheel reads v·(1 − s), so it decelerates by
    /// v̇·(1 − s) − v·ṡ, and on a soft tyre (cobblestone: slip 2–4 % at 0.2–0.3 g) the
    /// slip's growth in a brake ramp takes 50–120 N of the brake force into the wheels'
    /// spin-down. Left out, the ramp's blocks read as less deceleration per force than the
    /// hold's and the mass came out 2.7 % low on cobblestone (decel, observable runs).
    pub inertia_from_wheels: bool,
    /// A pedal change while not braking: the offset c moved by more than `pedal_step`
    /// (m/s²) within `pedal_window_s`. The drive force changed, and with it the driven
    /// wheels' slip (2–3 % on a soft tyre climbing a grade against κ·μ's 0.3 %): the wheels
    /// step while a_x does not, which read as a deceleration tilted e by up to 1 m/s²
    /// (cobblestone, uphill). While c moves, e is held at its value from before the change
    /// (the wheels do not correct it) and v's variance gets `pedal_slip`·v for the step.
    pub pedal_step: f64,
    pub pedal_window_s: f64,
    pub pedal_slip: f64,
}

impl Default for CarConfig {
    fn default() -> Self {
        CarConfig {
            wheel_speed_sd: 0.01,
            slip_sd: 0.005,
            ax_sd: 0.05,
            force_error: 0.3,
            q_v: 0.01,
            q_c_braking: 1e-4,
            q_c_free: 1.0,
            q_e: 1e-3,
            q_w_rel: 1e-3,
            c_sd0: 0.3,
            e_sd0: 0.3,
            v_gate: 1.5,
            brake_threshold_nm: 100.0,
            lock_slip: 0.15,
            bias_sd: 0.05,
            brake_sd_nm: 5.0,
            block_s: 0.05,
            kappa0: 0.04,
            kappa_sd0: 0.045,
            q_kappa: 1e-5,
            deep_slip: 0.01,
            q_v_ax: 1e-3,
            q_v_ax_braking: 1e-4,
            c_sd_onset: 0.5,
            lift_off_drop: 0.15,
            lift_off_window_s: 3.0,
            lift_off_settle_s: 0.15,
            c_sd_onset_coasting: 0.0,
            q_c_coast: 0.01,
            steady_s: 1.0,
            release_s: 0.3,
            e_while_braking: true,
            inertia_from_wheels: true,
            pedal_step: 0.15,
            pedal_window_s: 0.1,
            pedal_slip: 0.02,
        }
    }
}

/// Per-wheel bookkeeping: the last value and the smallest step seen (the quantum).
#[derive(Clone, Copy, Debug, Default)]
struct WheelTrack {
    last: Option<f64>,
    quantum: f64,
    value: f64,
}

/// An open braking event.
#[derive(Clone, Debug)]
struct OpenEvent {
    ev: BrakeEvent,
    last_braking: f64,
}

/// Sums of one block of the accelerometer's regression on the known force.
#[derive(Clone, Copy, Debug, Default)]
struct Block {
    t0: f64,
    t1: f64,
    n: usize,
    ax: f64,
    /// Σ of the known force without the wheels' inertia term (N).
    f: f64,
    /// The mass was open for every sample of the block.
    open: bool,
    /// Σ r·ω over the wheel samples within the block, their count and Σ of their variance.
    u: f64,
    nu: usize,
    u_var: f64,
}

/// The whole-car EKF behind [`Estimator`].
pub struct CarFilter {
    car: CarVehicle,
    cfg: CarConfig,
    x: Vec4,
    p: Mat4,
    t: f64,
    initialised: bool,
    r: f64,
    j_tot: f64,
    tb: f64,
    td: f64,
    /// Last v̇ of the model (for the wheels' inertia term).
    vdot: f64,
    wheels: Vec<WheelTrack>,
    standstill: bool,
    moving_count: u32,
    nis: NisMonitor,
    last_nis: f64,
    healthy_count: (usize, usize),
    wheel_updates: usize,
    rejected: usize,
    evidence: MassEvidence,
    events: Vec<BrakeEvent>,
    open: Option<OpenEvent>,
    last: Option<Estimate>,
    w0: f64,
    w_sd0: f64,
    have_accel: bool,
    /// The last a_x sample and its time (v is dead-reckoned from it while it is fresh).
    ax_last: f64,
    ax_t: f64,
    /// a_x low-passed (τ 50 ms), for the utilised friction while a wheel locks.
    ax_lp: f64,
    /// Until this time a wheel was seen locking (mass closed).
    locking_until: f64,
    /// A wheel went into deep slip in this braking event: the mass stays closed until the
    /// brake is released.
    lock_latched: bool,
    /// The block being summed (dropped when a wheel is seen locking: its samples are
    /// already past the tyre's peak).
    block: Block,
    /// In a braking event: the torque above the threshold, or below it for less than
    /// `release_s`.
    was_braking: bool,
    below_since: f64,
    /// While braking with a_x: the speed dead-reckoned from a_x alone since the brake
    /// onset with e as it was then (never corrected by the wheels), and the onset's time: a wheel slower than it
    /// by more than the tolerance slips beyond the tyre's linear region.
    v_dr: Option<f64>,
    t_brake0: f64,
    /// Past the tyre's peak in this braking event: the wheels only bound v from below.
    past_peak: bool,
    /// The brake torque low-passed (τ 0.1 s, N·m), the range it has spanned in this braking
    /// event and when it last left that range.
    tb_lp: f64,
    tb_lo: f64,
    tb_hi: f64,
    t_moved: f64,
    tb_t: f64,
    /// The offset e and its σ at the brake onset: the dead reckoning v_dr runs on it.
    e_onset: (f64, f64),
    /// The offset c after each accelerometer block while not braking (time, c), the last
    /// `lift_off_window_s`: a lift-off before the brake onset shows as a drop in it.
    /// With e and its variance after each block, for the pedal-change hold.
    c_hist: std::collections::VecDeque<(f64, f64, f64, f64)>,
    /// Until this time e is held (a pedal change: `pedal_step`).
    e_hold_until: f64,
    /// A lift-off was seen (with a brake force signal) and no block has disagreed since: c
    /// walks at `q_c_coast`.
    coasting: bool,
    /// The last applied block's mid time and its wheels' mean speed r·ω̄ (m/s).
    u_prev: Option<(f64, f64)>,
}

impl CarFilter {
    /// A filter for `car` (mass prior, radius, inertia, resistances from the vehicle file).
    pub fn new(car: &CarVehicle, cfg: CarConfig) -> CarFilter {
        let w0 = 1.0 / car.mass_kg;
        let w_sd0 = car.mass_sd_kg / car.mass_kg.powi(2);
        let mut f = CarFilter {
            car: car.clone(),
            cfg,
            x: Vec4::zeros(),
            p: Mat4::zeros(),
            t: f64::NAN,
            initialised: false,
            r: car.wheel_radius_m,
            j_tot: f64::from(car.wheels) * car.wheel_inertia_kg_m2,
            tb: 0.0,
            td: 0.0,
            vdot: 0.0,
            wheels: Vec::new(),
            standstill: false,
            moving_count: 0,
            nis: NisMonitor::new(100, 2.576),
            last_nis: 0.0,
            healthy_count: (0, 0),
            wheel_updates: 0,
            rejected: 0,
            evidence: MassEvidence::default(),
            events: Vec::new(),
            open: None,
            last: None,
            w0,
            w_sd0,
            have_accel: false,
            ax_last: 0.0,
            ax_t: f64::NEG_INFINITY,
            ax_lp: 0.0,
            locking_until: f64::NEG_INFINITY,
            lock_latched: false,
            block: Block::default(),
            was_braking: false,
            below_since: f64::NAN,
            v_dr: None,
            t_brake0: f64::NAN,
            past_peak: false,
            tb_lp: 0.0,
            tb_lo: 0.0,
            tb_hi: 0.0,
            t_moved: f64::NEG_INFINITY,
            tb_t: f64::NEG_INFINITY,
            e_onset: (0.0, 0.0),
            c_hist: std::collections::VecDeque::new(),
            coasting: false,
            e_hold_until: f64::NEG_INFINITY,
            u_prev: None,
        };
        f.reset_state(0.0);
        f
    }

    fn reset_state(&mut self, v: f64) {
        self.x = Vec4::from_column_slice(&[
            v,
            self.w0,
            -self.car.rolling_resistance * G,
            0.0,
            self.cfg.kappa0,
        ]);
        self.p = Mat4::from_diagonal(&Vec4::from_column_slice(&[
            1.0,
            self.w_sd0.powi(2),
            self.cfg.c_sd0.powi(2),
            self.cfg.e_sd0.powi(2),
            self.cfg.kappa_sd0.powi(2),
        ]));
    }

    fn aero(&self, v: f64) -> (f64, f64) {
        let k = 0.5 * self.car.air_density_kg_m3 * self.car.cd_a_m2;
        (k * v * v, 2.0 * k * v)
    }

    /// The known forces F(v) (N) and ∂F/∂v.
    fn force(&self, v: f64) -> (f64, f64) {
        let (fa, dfa) = self.aero(v);
        let f = self.tb / self.r + self.j_tot / self.r.powi(2) * self.vdot + fa - self.td / self.r;
        (f, dfa)
    }

    fn braking(&self) -> bool {
        self.tb > self.cfg.brake_threshold_nm
    }

    /// Braking for the mass: in a braking event and the torque or its low-passed value above
    /// the threshold. A gentle hold's torque sample crosses the threshold with its noise; a
    /// mass open only on the samples above it would select the blocks whose force reads
    /// high (the mass then walked up by 20–50 % in gentle holds on snow).
    fn braking_steadily(&self) -> bool {
        self.was_braking && (self.braking() || self.tb_lp > self.cfg.brake_threshold_nm)
    }

    /// Whether the mass may learn now: braking with a force signal, rolling above the gate,
    /// no wheel locking in this braking event.
    fn mass_open(&self) -> bool {
        self.braking_steadily()
            && !self.standstill
            && self.x[V] > self.cfg.v_gate
            && self.t > self.locking_until
            && !self.lock_latched
            && self.t - self.t_moved <= self.cfg.steady_s
    }

    /// Low-pass the brake torque and note when it leaves the range it has spanned in this
    /// braking event by more than 4σ of the low-passed signal's noise.
    fn track_brake_motion(&mut self, t: f64, tb: f64, onset: bool, dt: f64) {
        let a = 1.0 - (-dt.clamp(0.0, 1.0) / 0.1).exp();
        self.tb_lp += a * (tb - self.tb_lp);
        if onset {
            self.tb_lo = self.tb_lp;
            self.tb_hi = self.tb_lp;
            self.t_moved = t;
        }
        let tol = 4.0 * self.cfg.brake_sd_nm * (a / (2.0 - a)).sqrt();
        if self.tb_lp > self.tb_hi + tol {
            self.tb_hi = self.tb_lp;
            self.t_moved = t;
        } else if self.tb_lp < self.tb_lo - tol {
            self.tb_lo = self.tb_lp;
            self.t_moved = t;
        }
    }

    /// Deep slip: the wheels sliding into it have tilted e since the onset; back to e at
    /// the onset, its cross-covariances dropped (the block-diagonal P stays positive).
    fn restore_e_onset(&mut self) {
        let (e, sd) = self.e_onset;
        let pee = self.p[(E, E)].max(sd * sd);
        for k in 0..N {
            self.p[(E, k)] = 0.0;
            self.p[(k, E)] = 0.0;
        }
        self.x[E] = e;
        self.p[(E, E)] = pee;
    }

    /// Whether v is dead-reckoned from a fresh a_x sample.
    fn ax_mode(&self) -> bool {
        self.have_accel && self.t - self.ax_t < 0.2
    }

    fn predict_to(&mut self, t: f64) {
        if !self.t.is_finite() {
            self.t = t;
            return;
        }
        let dt = t - self.t;
        if dt.is_nan() || dt <= 0.0 {
            return;
        }
        let ax_mode = self.ax_mode();
        self.t = t;
        let mut left = dt.min(5.0);
        while left > 1e-12 {
            let h = left.min(0.01);
            left -= h;
            let (f, df) = self.force(self.x[V]);
            let w = self.x[W];
            let mut a = Mat4::zeros();
            let model_vdot = -w * f + self.x[C] - self.x[E];
            let vdot = if self.standstill {
                0.0
            } else if ax_mode {
                a[(V, E)] = -1.0;
                self.ax_last - self.x[E]
            } else {
                a[(V, V)] = -w * df;
                a[(V, W)] = -f;
                a[(V, C)] = 1.0;
                a[(V, E)] = -1.0;
                model_vdot
            };
            self.x[V] = (self.x[V] + h * vdot).max(0.0);
            if let Some(vd) = &mut self.v_dr
                && ax_mode
                && !self.standstill
            {
                *vd = (*vd + h * (self.ax_last - self.e_onset.0)).max(0.0);
            }
            let phi = Mat4::identity() + a * h;
            let q_c = if self.mass_open() {
                self.cfg.q_c_braking
            } else if self.coasting && !self.was_braking {
                self.cfg.q_c_coast
            } else {
                self.cfg.q_c_free
            };
            let q_w = (self.cfg.q_w_rel * w).powi(2);
            let q_v = if self.standstill {
                0.0
            } else if ax_mode && self.braking() {
                self.cfg.q_v_ax_braking
            } else if ax_mode {
                self.cfg.q_v_ax
            } else {
                self.cfg.q_v
            };
            let q = Mat4::from_diagonal(&Vec4::from_column_slice(&[
                q_v,
                q_w,
                q_c,
                self.cfg.q_e,
                self.cfg.q_kappa,
            ])) * h;
            self.p = phi * self.p * phi.transpose() + q;
            // The wheels' inertia term follows the body's deceleration while the wheels roll.
            self.vdot = if self.standstill || self.lock_latched {
                0.0
            } else {
                vdot
            };
        }
        self.p = 0.5 * (self.p + self.p.transpose());
    }

    /// One scalar update z = h + H·δx with variance `r`; the mass row is gated unless
    /// `mass` (and the mass is open). Returns NIS.
    fn update_gated(&mut self, z: f64, h: f64, hr: Vec4, r: f64, mass: bool) -> Option<f64> {
        let ph = self.p * hr;
        let s = hr.dot(&ph) + r;
        if !(s > 0.0 && s.is_finite()) {
            self.rejected += 1;
            return None;
        }
        let nu = z - h;
        let nis = nu * nu / s;
        if !nis.is_finite() || nis > 50.0 {
            self.rejected += 1;
            return Some(nis.min(1e6));
        }
        let mut k = ph / s;
        if !mass {
            k[W] = 0.0;
        }
        if self.t < self.e_hold_until && !self.standstill {
            // A pedal change: the wheels' slip steps, e is held.
            k[E] = 0.0;
        }
        let x = self.x + k * nu;
        // Joseph form (valid with the gated gain).
        let ikh = Mat4::identity() - k * hr.transpose();
        let p = ikh * self.p * ikh.transpose() + k * k.transpose() * r;
        if x.iter().chain(p.iter()).all(|v| v.is_finite()) {
            self.x = x;
            self.x[V] = self.x[V].max(0.0);
            self.x[W] = self.x[W].max(self.w0 * 0.05);
            self.x[K] = self.x[K].clamp(0.0, 0.5);
            self.p = 0.5 * (p + p.transpose());
        } else {
            self.rejected += 1;
        }
        Some(nis)
    }

    fn update(&mut self, z: f64, h: f64, hr: Vec4, r: f64) -> Option<f64> {
        // Without a_x the mass learns from the wheels' deceleration against the force.
        let mass = self.mass_open() && !self.ax_mode();
        self.update_gated(z, h, hr, r, mass)
    }

    fn push_nis(&mut self, nis: f64) {
        self.nis.push(nis);
        self.last_nis = nis;
    }

    /// Healthy unless the recent innovations are larger than the noise model allows (the
    /// noise model bounds slip and quantisation, so a smaller NIS is expected).
    fn healthy(&self) -> bool {
        self.nis.consistent() || self.nis.mean() < 1.0
    }

    /// The utilised friction the wheels' slip follows (braking positive), from the state.
    fn slip_mu(&self) -> f64 {
        let (fa, _) = self.aero(self.x[V]);
        let (f, _) = self.force(self.x[V]);
        let mu = (self.x[W] * (f - fa) - self.x[C] - self.car.rolling_resistance * G) / G;
        mu.clamp(-0.3, 1.0)
    }

    fn wheel(&mut self, t: f64, i: usize, omega: f64) -> Option<Estimate> {
        if self.wheels.len() <= i {
            self.wheels.resize(i + 1, WheelTrack::default());
        }
        let wt = &mut self.wheels[i];
        if let Some(l) = wt.last {
            let d = (omega - l).abs();
            if d > 1e-9 && (wt.quantum == 0.0 || d < wt.quantum) {
                wt.quantum = d;
            }
        }
        wt.last = Some(omega);
        wt.value = omega;
        let q = wt.quantum * self.r;
        let z = self.r * omega.max(0.0);
        if self.block.n > 0 {
            self.block.u += z;
            self.block.nu += 1;
            self.block.u_var += q * q / 12.0 + self.cfg.wheel_speed_sd.powi(2);
        }
        if !self.initialised {
            self.reset_state(z);
            self.t = t;
            self.initialised = true;
        }
        // A gap: the speed is re-learnt from the wheels.
        if self.t.is_finite() && t - self.t > 1.0 {
            self.p[(V, V)] += 1.0;
        }
        self.predict_to(t);
        // Standstill: every wheel at zero and the speed estimate low.
        let all_zero = self
            .wheels
            .iter()
            .all(|w| w.last.is_none_or(|x| x.abs() * self.r < 0.05));
        if self.standstill {
            if all_zero {
                self.moving_count = 0;
            } else {
                self.moving_count += 1;
                if self.moving_count >= 2 {
                    self.standstill = false;
                }
            }
        } else if all_zero && self.x[V] < 0.3 {
            self.standstill = true;
            self.moving_count = 0;
            self.x[V] = 0.0;
            self.p[(V, V)] = 1e-6;
            for k in 1..N {
                self.p[(V, k)] = 0.0;
                self.p[(k, V)] = 0.0;
            }
            self.flush_block();
        }
        if !self.was_braking {
            self.lock_latched = false;
        }
        let v = self.x[V];
        let r = q * q / 12.0 + self.cfg.wheel_speed_sd.powi(2) + (self.cfg.slip_sd * v).powi(2);
        // The wheel reads v·(1 − κ·μ): the tyre's slip in its linear region.
        let mu = self.slip_mu();
        let kappa = self.x[K];
        let h = v * (1.0 - kappa * mu);
        let hr = Vec4::from_column_slice(&[1.0 - kappa * mu, 0.0, 0.0, 0.0, -v * mu]);
        // Deep slip beyond the linear region: with a_x the speed is dead-reckoned and a
        // slipping wheel is recognised whatever the others do; without it, only against a
        // well-known speed.
        // Deep slip: with a_x, against the speed dead-reckoned since the brake onset (which
        // the wheels do not pull along), beyond the sample's noise, κ·μ's error and the
        // dead reckoning's drift; without, against a well-known speed.
        let locking = if let (Some(vd), true) = (self.v_dr, self.ax_mode()) {
            let reference = vd * (1.0 - kappa * mu);
            let tol = 3.0 * r.sqrt()
                + self.cfg.deep_slip * reference
                + (3.0 * self.e_onset.1 + 0.02) * (t - self.t_brake0).max(0.0);
            !self.standstill && vd > self.cfg.v_gate && reference - z > tol
        } else {
            let excess = (h - z) / v.max(0.5);
            !self.standstill
                && v > self.cfg.v_gate
                && self.p[(V, V)].sqrt() < 0.05 * v
                && excess > self.cfg.lock_slip
        };
        if locking {
            self.locking_until = t + 0.3;
            if self.braking() {
                if !self.lock_latched {
                    // The samples just before were already past the tyre's peak.
                    self.block = Block::default();
                    if self.cfg.e_while_braking {
                        self.restore_e_onset();
                    }
                }
                self.lock_latched = true;
            }
        }
        // Past the tyre's peak (deep slip in this braking event, with a_x, and a wheel at
        // half the car's speed or less: the wheels are locking): every wheel slips by an
        // unknown amount, so they only bound v from below (a wheel faster than v̂ says v̂ is
        // too low) and v is dead-reckoned from a_x. On entering it v is reset to the speed
        // dead-reckoned from a_x since the brake onset, which no wheel pulled, the difference
        // added to its variance: the wheels sliding into the lock have moved v with their
        // slip beyond κ·μ, mostly up (κ and e absorb the curve's bend: 0.2–0.6 m/s high on
        // wet and cobblestone), sometimes down.
        let past_peak = self.lock_latched
            && self.ax_mode()
            && self.braking()
            && self
                .wheels
                .iter()
                .any(|w| w.last.is_some_and(|x| self.r * x < 0.5 * self.x[V]));
        if past_peak
            && !self.past_peak
            && let Some(vd) = self.v_dr
        {
            let d = vd - self.x[V];
            self.x[V] = vd;
            self.p[(V, V)] += d * d;
        }
        self.past_peak = past_peak || (self.past_peak && self.lock_latched);
        let past_peak = self.past_peak;
        let v = self.x[V];
        let nis = if self.standstill || locking {
            None
        } else if past_peak {
            if z > v + 3.0 * r.sqrt() {
                self.update_gated(z, v, unit(V), r, false)
            } else {
                None
            }
        } else if self.ax_mode() && self.braking() {
            // While braking the wheels slip by an uncertain amount (the tyre's curve bends
            // toward its peak): they correct v, κ and (`e_while_braking`, no deep slip in
            // this event) the offset e, never the mass or c.
            let ph = self.p * hr;
            let s = hr.dot(&ph) + r;
            let nu = z - h;
            let nis = nu * nu / s;
            if s > 0.0 && nis.is_finite() && nis <= 50.0 {
                let mut k = ph / s;
                k[W] = 0.0;
                if !(self.cfg.e_while_braking && self.braking() && !self.lock_latched) {
                    k[E] = 0.0;
                }
                k[C] = 0.0;
                let ikh = Mat4::identity() - k * hr.transpose();
                let p = ikh * self.p * ikh.transpose() + k * k.transpose() * r;
                let x = self.x + k * nu;
                if x.iter().chain(p.iter()).all(|v| v.is_finite()) {
                    self.x = x;
                    self.x[V] = self.x[V].max(0.0);
                    self.x[K] = self.x[K].clamp(0.0, 0.5);
                    self.p = 0.5 * (p + p.transpose());
                }
                Some(nis)
            } else {
                self.rejected += 1;
                Some(nis.min(1e6))
            }
        } else {
            self.update(z, h, hr, r)
        };
        if let Some(n) = nis {
            self.push_nis(n);
        }
        if self.mass_open() && i == 0 {
            self.evidence.informative += 1;
        }
        if i != 0 {
            return None;
        }
        self.wheel_updates += 1;
        let e = self.estimate(t, omega);
        self.healthy_count.0 += 1;
        if !e.healthy {
            self.healthy_count.1 += 1;
        }
        self.track_event(&e);
        self.last = Some(e);
        Some(e)
    }

    fn accel(&mut self, t: f64, ax: f64) {
        self.have_accel = true;
        if !self.initialised {
            return;
        }
        self.predict_to(t);
        let dt = (t - self.ax_t).clamp(0.0, 1.0);
        let a = 1.0 - (-dt / 0.05).exp();
        self.ax_lp += a * (ax - self.ax_lp);
        self.ax_last = ax;
        self.ax_t = t;
        if self.standstill {
            // The brake holds the car: the accelerometer reads grade and bias only.
            let h = self.x[E];
            if let Some(n) = self.update_gated(ax, h, unit(E), self.cfg.ax_sd.powi(2), false) {
                self.push_nis(n);
            }
            return;
        }
        if self.lock_latched {
            // A locking wheel's brake torque is not its tyre force: no regression.
            self.flush_block();
            return;
        }
        // Sum into the block; a block ends after block_s or when the mass gate changes.
        let (fa, _) = self.aero(self.x[V]);
        let f = self.tb / self.r + fa - self.td / self.r;
        let open = self.mass_open();
        if self.block.n > 0 && self.block.open != open {
            self.flush_block();
        }
        let b = &mut self.block;
        if b.n == 0 {
            *b = Block {
                t0: t,
                open,
                ..Block::default()
            };
        }
        b.n += 1;
        b.t1 = t;
        b.ax += ax;
        b.f += f;
        if t - b.t0 >= self.cfg.block_s - 1e-9 {
            let done = std::mem::take(&mut self.block);
            self.complete_block(done);
        }
    }

    /// A block is complete: apply it.
    fn complete_block(&mut self, b: Block) {
        self.apply_block(&b);
    }

    /// End the current block (gate change, standstill, lock): the partial one is applied
    /// unless a lock closed it.
    fn flush_block(&mut self) {
        let b = std::mem::take(&mut self.block);
        if b.n > 0 && !self.lock_latched && !self.standstill {
            self.apply_block(&b);
        }
    }

    /// The accelerometer's regression on the known force, on a block's means:
    /// ā_x = −w·F̄ + c, F̄ with the wheels' inertia from their mean speed's change.
    fn apply_block(&mut self, b: &Block) {
        if b.n == 0 {
            return;
        }
        let n = b.n as f64;
        let ax = b.ax / n;
        let f_known = b.f / n;
        let t_mid = 0.5 * (b.t0 + b.t1);
        // The wheels' inertia: from their own mean speed's change since the last block (their
        // slip's growth included; the noise of the wheel means, ≈ 20–40 N, added to the
        // force's variance and to the errors-in-variables term), else at the body's
        // deceleration v̇ = a_x − e. A wheel sliding into a lock latches deep slip, and its
        // blocks are dropped.
        let mut wheel_vdot = ax - self.x[E];
        let mut inertia_var = 0.0;
        if b.nu > 0 {
            let u = b.u / b.nu as f64;
            let var_u = b.u_var / (b.nu as f64).powi(2);
            if self.cfg.inertia_from_wheels
                && let Some((tp, up)) = self.u_prev
                && t_mid - tp > 1e-3
                && t_mid - tp < 0.2
            {
                let dt = t_mid - tp;
                wheel_vdot = (u - up) / dt;
                inertia_var = 2.0 * var_u / (dt * dt);
            }
            self.u_prev = Some((t_mid, u));
        } else {
            self.u_prev = None;
        }
        let jr = self.j_tot / self.r.powi(2);
        let inertia = jr * wheel_vdot;
        inertia_var *= jr * jr;
        let f = f_known + inertia;
        let w = self.x[W];
        let h = -w * f + self.x[C];
        let hr = Vec4::from_column_slice(&[0.0, -f, 1.0, 0.0, 0.0]);
        let r = self.cfg.ax_sd.powi(2) / n
            + (w * self.cfg.brake_sd_nm / self.r).powi(2) / n
            + w * w * inertia_var
            + (self.cfg.force_error * w * f).powi(2) / n;
        let mass = b.open && self.mass_open();
        let sf2 = (self.cfg.brake_sd_nm / self.r).powi(2) / n + inertia_var;
        let s_pred = hr.dot(&(self.p * hr)) + r;
        if let Some(nis) = self.update_gated(ax, h, hr, r, mass) {
            self.push_nis(nis);
            if mass && nis <= 50.0 {
                self.compensate_eiv(sf2 / s_pred);
            }
        }
        if !self.was_braking {
            let nu = ax - h;
            if self.coasting && nu * nu > 9.0 * s_pred {
                self.coasting = false;
            } else if !self.coasting && self.evidence.brake_samples > 0 && self.lifted_off(b.t1) {
                self.coasting = true;
            }
            self.hold_e_on_pedal_change(b.t1);
            self.c_hist
                .push_back((b.t1, self.x[C], self.x[E], self.p[(E, E)]));
            while self
                .c_hist
                .front()
                .is_some_and(|&(t, ..)| b.t1 - t > self.cfg.lift_off_window_s)
            {
                self.c_hist.pop_front();
            }
        }
    }

    /// A pedal change (`pedal_step`): on its first block e goes back to its value from
    /// before it (the oldest block within the window), its cross-covariances dropped, v's
    /// variance widened for the wheels' slip step; e is then held while c moves.
    fn hold_e_on_pedal_change(&mut self, t: f64) {
        if self.cfg.pedal_step <= 0.0 || !self.ax_mode() {
            return;
        }
        let c = self.x[C];
        let w = self.cfg.pedal_window_s;
        let within = || self.c_hist.iter().filter(|h| t - h.0 <= w + 1e-9);
        if !within().any(|h| (h.1 - c).abs() > self.cfg.pedal_step) {
            return;
        }
        if t >= self.e_hold_until
            && let Some(&(_, _, e, pee)) = within().next()
        {
            let pee = self.p[(E, E)].max(pee);
            for k in 0..N {
                self.p[(E, k)] = 0.0;
                self.p[(k, E)] = 0.0;
            }
            self.x[E] = e;
            self.p[(E, E)] = pee;
            self.p[(V, V)] += (self.cfg.pedal_slip * self.x[V]).powi(2);
        }
        self.e_hold_until = t + w;
    }

    /// Whether the driver lifted off the accelerator before this brake onset at `t`: the
    /// offset c was higher by `lift_off_drop` within the window, the last time at least
    /// `lift_off_settle_s` ago (c has learnt the coast's level since).
    fn lifted_off(&self, t: f64) -> bool {
        let c = self.x[C];
        self.c_hist
            .iter()
            .rev()
            .filter(|&&(tc, ..)| t - tc <= self.cfg.lift_off_window_s)
            .find(|&&(_, ch, ..)| ch >= c + self.cfg.lift_off_drop)
            .is_some_and(|&(tc, ..)| t - tc >= self.cfg.lift_off_settle_s)
    }

    /// Bias compensation of the regression (errors in variables): the regressor −F̄ carries
    /// the brake signal's noise, so the update added σ_F̄²/S too much information on w and
    /// pulled w toward 0 (the mass up). Take that information out again, the information
    /// vector Σ H·a_x/S being unbiased: I' = I − g·e_w e_wᵀ, x' = x + g·w·P'e_w.
    fn compensate_eiv(&mut self, g: f64) {
        let pw = self.p.column(W).into_owned();
        let d = 1.0 - g * pw[W];
        if !(g > 0.0 && d > 0.1 && g.is_finite()) {
            return;
        }
        let p = self.p + pw * pw.transpose() * (g / d);
        let x = self.x + p.column(W) * (g * self.x[W]);
        if x.iter().chain(p.iter()).all(|v| v.is_finite()) {
            self.x = x;
            self.x[W] = self.x[W].max(self.w0 * 0.05);
            self.p = 0.5 * (p + p.transpose());
        }
    }

    /// The mass and its σ from the filter alone (without the calibration terms).
    pub fn mass_filter(&self) -> (f64, f64) {
        let w = self.x[W];
        (1.0 / w, self.p[(W, W)].max(0.0).sqrt() / (w * w))
    }

    /// The relative σ the brake calibration and the rolling radius add to the mass.
    fn calibration_rel_sd(&self) -> f64 {
        let k = self.car.brake_scale_sd / self.car.brake_scale;
        let r = self.car.wheel_radius_sd_m / self.car.wheel_radius_m;
        (k * k + r * r).sqrt()
    }

    /// The mass and σ as reported: the calibration folded in.
    fn mass_reported(&self) -> (f64, f64) {
        let (m, sd) = self.mass_filter();
        (
            m,
            (sd * sd + (m * self.calibration_rel_sd()).powi(2)).sqrt(),
        )
    }

    fn estimate(&self, t: f64, omega: f64) -> Estimate {
        let v = self.x[V];
        let rel_r = self.car.wheel_radius_sd_m / self.car.wheel_radius_m;
        let v_sd = (self.p[(V, V)].max(0.0) + (v * rel_r).powi(2)).sqrt();
        // Utilised friction F_x/(m g): the tyres' force (brake minus drive minus unmodelled
        // forward forces) over the weight.
        let (f, df) = self.force(v);
        let k = 0.5 * self.car.air_density_kg_m3 * self.car.cd_a_m2;
        let f_tyre = f - k * v * v;
        let w = self.x[W];
        let (mu, hmu) = if self.standstill {
            (0.0, Vec4::zeros())
        } else if self.lock_latched && self.ax_mode() {
            // Locking: the brake torque is not the tyre force; a_x gives it.
            let mu = (-self.ax_lp - w * k * v * v - self.car.rolling_resistance * G) / G;
            (mu, Vec4::zeros())
        } else {
            let mu = (w * f_tyre - self.x[C] - self.car.rolling_resistance * G) / G;
            let hmu = Vec4::from_column_slice(&[
                w * (df - 2.0 * k * v) / G,
                f_tyre / G,
                -1.0 / G,
                0.0,
                0.0,
            ]);
            (mu, hmu)
        };
        let mu_sd = (hmu.dot(&(self.p * hmu)).max(0.0) + (self.cfg.bias_sd / G).powi(2)).sqrt();
        // Slip of wheel 0 against the car's speed; its σ carries the radius uncertainty,
        // which in gentle braking is larger than the slip itself.
        let rw = self.r * omega;
        let den = v.max(rw).max(0.5);
        let slip = if self.standstill { 0.0 } else { (v - rw) / den };
        let slip_sd = ((v_sd / den).powi(2) + rel_r.powi(2)).sqrt();
        let (mass, mass_sd) = self.mass_reported();
        Estimate {
            t,
            omega: v / self.r,
            v,
            slip,
            mu,
            mass,
            omega_sd: v_sd / self.r,
            v_sd,
            slip_sd,
            mu_sd,
            mass_sd,
            surface: None,
            p_surface: [0.25; 4],
            nis: self.last_nis,
            healthy: self.healthy(),
        }
    }

    fn track_event(&mut self, e: &Estimate) {
        let braking = self.braking();
        let t = e.t;
        if let Some(o) = &mut self.open {
            if braking {
                o.last_braking = t;
            }
            o.ev.end = t;
            o.ev.v_end = e.v;
            o.ev.max_mu = o.ev.max_mu.max(e.mu);
            o.ev.mass = e.mass;
            o.ev.mass_sd = e.mass_sd;
            o.ev.healthy &= e.healthy;
            o.ev.count_row(e.healthy);
            if t - o.last_braking > 0.3 || self.standstill {
                let o = self.open.take().unwrap_or_else(|| unreachable!());
                self.events.push(o.ev);
            }
        } else if braking && !self.standstill {
            self.open = Some(OpenEvent {
                ev: BrakeEvent {
                    start: t,
                    end: t,
                    v_start: e.v,
                    v_end: e.v,
                    surface: None,
                    p_surface: 0.25,
                    peak_mu: f64::NAN,
                    max_mu: e.mu,
                    mass: e.mass,
                    mass_sd: e.mass_sd,
                    healthy: e.healthy,
                    rows: 1,
                    flagged: usize::from(!e.healthy),
                },
                last_braking: t,
            });
        }
    }
}

impl Estimator for CarFilter {
    fn step(&mut self, m: &Measurement) -> Option<Estimate> {
        if !(m.t.is_finite() && m.value.is_finite()) {
            self.rejected += 1;
            return None;
        }
        match m.kind {
            MeasKind::WheelSpeed => self.wheel(m.t, 0, m.value),
            MeasKind::OtherWheelSpeed(i) => self.wheel(m.t, usize::from(i), m.value),
            MeasKind::BrakeTorque => {
                if self.initialised {
                    self.predict_to(m.t);
                }
                self.evidence.brake_samples += 1;
                let dt = m.t - self.tb_t;
                self.tb_t = m.t;
                self.tb = m.value.max(0.0);
                let braking = self.braking();
                // The braking event (debounced): a torque hovering at the threshold in a
                // gentle hold must not restart it sample by sample (each start re-opens the
                // offset c, and the next blocks then read the hold's level as a force step:
                // that drove w to 0 on snow).
                let onset = braking && !self.was_braking;
                if braking {
                    self.below_since = f64::NAN;
                    self.was_braking = true;
                } else if self.was_braking {
                    if self.below_since.is_nan() {
                        self.below_since = m.t;
                    }
                    if m.t - self.below_since >= self.cfg.release_s {
                        self.was_braking = false;
                    }
                }
                self.track_brake_motion(m.t, self.tb, onset, dt);
                if onset {
                    // A braking event starts: the drive force before it (an automatic
                    // gearbox's creep, the engine) is gone, so the offset c is re-learnt
                    // with the mass from how force and a_x change together, unless the
                    // driver had lifted off before (c fell then, and has learnt the coast).
                    self.flush_block();
                    let coasting = self.lifted_off(m.t);
                    self.coasting = false;
                    let sd = if coasting {
                        self.cfg.c_sd_onset_coasting
                    } else {
                        self.cfg.c_sd_onset
                    };
                    self.p[(C, C)] += sd * sd;
                    self.v_dr = (self.have_accel && !self.standstill).then_some(self.x[V]);
                    self.e_onset = (self.x[E], self.p[(E, E)].max(0.0).sqrt());
                    self.t_brake0 = m.t;
                }
                if !self.was_braking {
                    self.v_dr = None;
                }
                None
            }
            MeasKind::DriveTorque => {
                if self.initialised {
                    self.predict_to(m.t);
                }
                self.td = m.value;
                None
            }
            MeasKind::Accel => {
                self.accel(m.t, m.value);
                None
            }
            MeasKind::VehicleSpeed => {
                if self.initialised && !self.standstill {
                    self.predict_to(m.t);
                    let v = self.x[V];
                    if let Some(n) = self.update(m.value, v, unit(V), 0.01) {
                        self.push_nis(n);
                    }
                }
                None
            }
        }
    }

    fn name(&self) -> &'static str {
        "car"
    }

    fn summary(&self) -> Summary {
        let mut events = self.events.clone();
        if let Some(o) = &self.open {
            events.push(o.ev.clone());
        }
        let (_, sd_f) = self.mass_filter();
        let (observable, reason) =
            self.evidence
                .verdict(sd_f, self.car.mass_sd_kg, self.cfg.v_gate);
        let (mass, mass_sd) = if observable {
            self.mass_reported()
        } else {
            (self.car.mass_kg, self.car.mass_sd_kg)
        };
        let (n, bad) = self.healthy_count;
        Summary {
            mass,
            mass_sd,
            surface: None,
            p_surface: [0.25; 4],
            healthy: self.last.is_none_or(|e| e.healthy),
            unhealthy_fraction: if n == 0 { 0.0 } else { bad as f64 / n as f64 },
            nis_mean: self.nis.run_mean(),
            wheel_updates: self.wheel_updates,
            rejected: self.rejected,
            events,
            mass_observable: observable,
            mass_reason: reason,
        }
    }
}
