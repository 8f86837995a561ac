//! The multiple-model bank (`--filter bank`, the default): one EKF per road class, each with
//! state x = [ω, v, s, m, b_a] — s a friction scale on that class's Burckhardt curve, b_a the
//! accelerometer bias — run side by side on the same measurements. Class probabilities come
//! from the innovation likelihoods (floored so that no model dies); with `imm` the models are
//! mixed every step through a Markov switching matrix (roads that change within a stop).
//!
//! Measurements (each a sequential scalar update; all optional except ω): wheel speed ω,
//! vehicle speed v_ref, longitudinal specific force a_x = −g s μ(λ) + b_a. The brake torque is
//! an input. See docs/ESTIMATOR.md.

use super::core::{CoreConfig, Ekf, Matrix, Model, NisMonitor, Row, Vector, floor_eigen};
use super::paper::sanitize;
use super::quarter::{G, slip};
use super::{BrakeEvent, Estimate, Estimator, MeasKind, Measurement, Summary};
use crate::surface::{Burckhardt, Surface};
use crate::vehicle::Vehicle;

const W: usize = 0;
const V: usize = 1;
const S: usize = 2;
const M: usize = 3;
const B: usize = 4;
/// Number of road classes.
const K: usize = 4;

/// Tuning of the bank. Units: rad/s, m/s, m/s², kg, N·m, s.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BankConfig {
    /// Measurement noise standard deviations (R = σ²).
    pub omega_sd: f64,
    pub vref_sd: f64,
    pub ax_sd: f64,
    /// Brake-torque noise σ_T and zero-order-hold error factor (see the paper filter).
    pub tb_sd: f64,
    pub tb_hold_factor: f64,
    /// Process noise spectral densities (unit²/s) of ω and v.
    pub q_omega: f64,
    pub q_v: f64,
    /// Friction-scale and mass random walks while braking (within a stop) and otherwise
    /// (between stops: the road and the load may change).
    pub q_s_stop: f64,
    pub q_s_drive: f64,
    pub q_m_stop: f64,
    pub q_m_drive: f64,
    /// Accelerometer-bias random walk.
    pub q_bias: f64,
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
    /// Interacting multiple model (Markov switching between classes) instead of a static bank.
    pub imm: bool,
    /// Mean sojourn time of a road class for the IMM (s): π_ii = 1 − Δt/τ.
    pub sojourn_s: f64,
    /// The reported class changes only when another class exceeds this probability.
    pub map_hysteresis: f64,
    /// Moving NIS window (samples) and its two-sided normal quantile.
    pub nis_window: usize,
    pub nis_z: f64,
    /// A braking event ends after the brake torque stays below `tb_gate` this long (s).
    pub event_gap_s: f64,
    pub core: CoreConfig,
}

impl Default for BankConfig {
    fn default() -> Self {
        BankConfig {
            omega_sd: 0.2,
            vref_sd: 0.1,
            ax_sd: 0.05,
            tb_sd: 5.0,
            tb_hold_factor: 0.5,
            q_omega: 0.5_f64.powi(2),
            q_v: 0.02_f64.powi(2),
            q_s_stop: 1e-4_f64.powi(2),
            q_s_drive: 0.05_f64.powi(2),
            q_m_stop: 1e-6,
            q_m_drive: 1.0,
            q_bias: 1e-4_f64.powi(2),
            s_sd: 0.1,
            bias_sd: 0.3,
            v0_sd: 0.5,
            v_eps: 0.5,
            v_gate: 3.0,
            tb_gate: 5.0,
            lock_slip: 0.9,
            v_standstill: 0.3,
            max_gap_s: 0.5,
            p_floor: 1e-6,
            imm: false,
            sojourn_s: 1.5,
            map_hysteresis: 0.9,
            nis_window: 100,
            nis_z: 2.576,
            event_gap_s: 0.3,
            core: CoreConfig::default(),
        }
    }
}

/// The quarter-car model of one road class, state [ω, v, s, m, b_a].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BankModel {
    pub r: f64,
    pub j: f64,
    pub curve: Burckhardt,
    pub v_eps: f64,
    /// Process noise (ω, v, s, m, b_a) in force for the current interval.
    pub q: [f64; 5],
    pub m_scale: f64,
}

impl BankModel {
    fn slip(&self, x: &Vector<5>) -> (f64, f64, f64) {
        slip(x[W].max(0.0), x[V].max(0.0), self.r, self.v_eps)
    }

    /// Tyre force per unit mass and gravity, s·μ_i(λ), and its partials.
    fn locked(&self, x: &Vector<5>, tb: f64) -> bool {
        let (lam, _, _) = self.slip(x);
        x[W] <= 1e-9 && tb >= self.r * G * x[S] * self.curve.mu(lam) * x[M]
    }

    /// μ = s·μ_i(λ) and its gradient with respect to the state.
    pub fn mu(&self, x: &Vector<5>) -> (f64, Row<5>) {
        let (lam, lw, lv) = self.slip(x);
        let mu0 = self.curve.mu(lam);
        let d = x[S] * self.curve.dmu(lam);
        (x[S] * mu0, Row::<5>::new(d * lw, d * lv, mu0, 0.0, 0.0))
    }
}

impl Model<5> for BankModel {
    type Input = f64;

    fn f(&self, x: &Vector<5>, tb: &f64) -> Vector<5> {
        let tb = tb.max(0.0);
        let (mu, _) = self.mu(x);
        let wdot = if self.locked(x, tb) {
            0.0
        } else {
            (self.r * G * mu * x[M] - tb) / self.j
        };
        let vdot = if x[V] <= 0.0 { 0.0 } else { -G * mu };
        Vector::<5>::from([wdot, vdot, 0.0, 0.0, 0.0])
    }

    fn jacobian(&self, x: &Vector<5>, tb: &f64) -> Matrix<5> {
        let mut a = Matrix::<5>::zeros();
        let (mu, dmu) = self.mu(x);
        if !self.locked(x, tb.max(0.0)) {
            let k = self.r * G / self.j;
            for c in 0..3 {
                a[(W, c)] = k * x[M] * dmu[c];
            }
            a[(W, M)] = k * mu;
        }
        if x[V] > 0.0 {
            for c in 0..3 {
                a[(V, c)] = -G * dmu[c];
            }
        }
        a
    }

    fn q_c(&self, _x: &Vector<5>) -> Matrix<5> {
        Matrix::<5>::from_diagonal(&Vector::<5>::from(self.q))
    }

    fn stiffness(&self, x: &Vector<5>, _tb: &f64) -> f64 {
        let (_, dmu) = self.mu(x);
        self.r * G * x[M].abs() * dmu[W].abs() / self.j + G * dmu[V].abs()
    }

    fn observe(&self, x: &Vector<5>, kind: MeasKind) -> Option<(f64, Row<5>)> {
        match kind {
            MeasKind::WheelSpeed => Some((x[W], Row::<5>::new(1.0, 0.0, 0.0, 0.0, 0.0))),
            MeasKind::VehicleSpeed => Some((x[V], Row::<5>::new(0.0, 1.0, 0.0, 0.0, 0.0))),
            MeasKind::Accel => {
                // Specific force: −g s μ(λ) + b_a (independent of grade).
                let (mu, dmu) = self.mu(x);
                let moving = x[V] > 0.0;
                let mut h = dmu * if moving { -G } else { 0.0 };
                h[B] = 1.0;
                Some((if moving { -G * mu } else { 0.0 } + x[B], h))
            }
            MeasKind::BrakeTorque => None,
        }
    }

    fn constrain(&self, x: &mut Vector<5>) {
        x[W] = x[W].max(0.0);
        x[V] = x[V].max(0.0);
        x[S] = x[S].clamp(0.05, 2.0);
        x[M] = x[M].max(0.05 * self.m_scale);
    }

    fn scales(&self) -> Vector<5> {
        Vector::<5>::from([1.0, 1.0, 0.01, self.m_scale, 0.01])
    }
}

/// One member of the bank.
#[derive(Clone, Debug)]
struct Member {
    model: BankModel,
    ekf: Ekf<5>,
    /// log of the (unnormalised) class probability.
    logp: f64,
    /// NIS of the last ω update.
    nis: f64,
}

/// An open braking event.
#[derive(Clone, Debug)]
struct OpenEvent {
    start: f64,
    v_start: f64,
    last_brake: f64,
    peak_mu: f64,
}

/// The multiple-model bank over the four road classes.
#[derive(Clone, Debug)]
pub struct BankFilter {
    cfg: BankConfig,
    members: Vec<Member>,
    r: f64,
    m0: f64,
    m0_sd: f64,
    initialised: bool,
    t: f64,
    tb: f64,
    dtb: f64,
    standstill: bool,
    moving: usize,
    map: usize,
    monitor: NisMonitor,
    wheel_updates: usize,
    unhealthy: usize,
    input_rejected: usize,
    last: Option<Estimate>,
    event: Option<OpenEvent>,
    events: Vec<BrakeEvent>,
}

impl BankFilter {
    /// A bank with the initial mass guess and prior σ from the vehicle file.
    pub fn new(vehicle: &Vehicle, cfg: &BankConfig) -> Self {
        let members = Surface::ALL
            .iter()
            .map(|s| {
                let model = BankModel {
                    r: vehicle.wheel_radius_m,
                    j: vehicle.wheel_inertia_kg_m2,
                    curve: s.burckhardt(),
                    v_eps: cfg.v_eps,
                    q: [
                        cfg.q_omega,
                        cfg.q_v,
                        cfg.q_s_drive,
                        cfg.q_m_drive,
                        cfg.q_bias,
                    ],
                    m_scale: vehicle.mass_kg,
                };
                Member {
                    model,
                    ekf: Ekf::new(Vector::<5>::zeros(), Matrix::<5>::identity(), cfg.core),
                    logp: (1.0 / K as f64).ln(),
                    nis: 1.0,
                }
            })
            .collect();
        BankFilter {
            cfg: *cfg,
            members,
            r: vehicle.wheel_radius_m,
            m0: vehicle.mass_kg,
            m0_sd: vehicle.mass_sd_kg,
            initialised: false,
            t: f64::NAN,
            tb: 0.0,
            dtb: 0.0,
            standstill: false,
            moving: 0,
            map: 0,
            monitor: NisMonitor::new(cfg.nis_window, cfg.nis_z),
            wheel_updates: 0,
            unhealthy: 0,
            input_rejected: 0,
            last: None,
            event: None,
            events: Vec::new(),
        }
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

    /// The state and covariance of each class's filter.
    pub fn states(&self) -> Vec<(Surface, Vector<5>, Matrix<5>)> {
        Surface::ALL
            .iter()
            .zip(&self.members)
            .map(|(s, m)| (*s, m.ekf.x, m.ekf.p))
            .collect()
    }

    /// Normalise the log-probabilities and apply the floor.
    fn normalise(&mut self) {
        let mut p = self.probabilities();
        let floor = self.cfg.p_floor;
        let mut sum = 0.0;
        for v in p.iter_mut() {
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
        for m in self.members.iter_mut() {
            let (s, ps, mass, pm, b, pb) = if keep {
                let e = &m.ekf;
                (
                    e.x[S],
                    e.p[(S, S)],
                    e.x[M],
                    e.p[(M, M)],
                    e.x[B],
                    e.p[(B, B)],
                )
            } else {
                (
                    1.0,
                    cfg.s_sd.powi(2),
                    self.m0,
                    self.m0_sd.powi(2),
                    0.0,
                    cfg.bias_sd.powi(2),
                )
            };
            let x = Vector::<5>::from([w, self.r * w, s, mass, b]);
            let p = Matrix::<5>::from_diagonal(&Vector::<5>::from([
                cfg.omega_sd.powi(2),
                cfg.v0_sd.powi(2),
                ps,
                pm,
                pb,
            ]));
            let (rej, upd) = (m.ekf.rejected, m.ekf.updates);
            m.ekf = Ekf::new(x, p, cfg.core);
            m.ekf.rejected = rej;
            m.ekf.updates = upd;
        }
        self.initialised = true;
        self.monitor.reset();
    }

    fn braking(&self) -> bool {
        self.tb >= self.cfg.tb_gate
    }

    /// IMM mixing of the shared states [ω, v, m, b_a]; each s_i stays local (it scales a
    /// different curve in each model).
    fn mix(&mut self, dt: f64) {
        let p = self.probabilities();
        let stay = (1.0 - dt / self.cfg.sojourn_s).clamp(0.5, 1.0);
        let off = (1.0 - stay) / (K as f64 - 1.0);
        let pi = |i: usize, j: usize| if i == j { stay } else { off };
        let shared = [W, V, M, B];
        let old: Vec<(Vector<5>, Matrix<5>)> =
            self.members.iter().map(|m| (m.ekf.x, m.ekf.p)).collect();
        let mut cbar = [0.0; K];
        for (j, c) in cbar.iter_mut().enumerate() {
            *c = (0..K).map(|i| pi(i, j) * p[i]).sum();
        }
        for j in 0..K {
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
                    p0[(a, S)] = 0.0;
                    p0[(S, a)] = 0.0;
                }
            }
            let m = &mut self.members[j];
            m.ekf.x = x0;
            m.ekf.p = floor_eigen(&p0, &m.model.scales(), self.cfg.core.eig_floor);
        }
        for (m, c) in self.members.iter_mut().zip(cbar) {
            m.logp = c.max(1e-300).ln();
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
        let cfg = self.cfg;
        if self.standstill {
            for m in self.members.iter_mut() {
                m.ekf.p[(W, W)] += cfg.q_omega * dt;
                m.ekf.p[(V, V)] += cfg.q_v * dt;
                m.ekf.p[(B, B)] += cfg.q_bias * dt;
            }
            return;
        }
        if cfg.imm {
            self.mix(dt);
        }
        let braking = self.braking();
        let tb = self.tb;
        let var_t = cfg.tb_sd.powi(2) + (cfg.tb_hold_factor * self.dtb).powi(2);
        for m in self.members.iter_mut() {
            m.model.q = if braking {
                [cfg.q_omega, cfg.q_v, cfg.q_s_stop, cfg.q_m_stop, cfg.q_bias]
            } else {
                [
                    cfg.q_omega,
                    cfg.q_v,
                    cfg.q_s_drive,
                    cfg.q_m_drive,
                    cfg.q_bias,
                ]
            };
            m.ekf.predict(&m.model, &tb, dt);
            let mut b = Vector::<5>::zeros();
            b[W] = -dt / m.model.j;
            m.ekf.p += b * b.transpose() * var_t;
        }
    }

    /// One scalar measurement in every member; returns the MAP member's NIS.
    fn update_all(&mut self, kind: MeasKind, z: f64, r: f64) -> f64 {
        let cfg = self.cfg;
        let braking = self.braking();
        for m in self.members.iter_mut() {
            let Some((zhat, h)) = m.model.observe(&m.ekf.x, kind) else {
                continue;
            };
            let (lam, _, _) = m.model.slip(&m.ekf.x);
            let mut mask = Vector::<5>::repeat(1.0);
            if m.ekf.x[V] < cfg.v_gate || lam > cfg.lock_slip || !braking || self.standstill {
                mask[S] = 0.0;
                mask[M] = 0.0;
            }
            if braking && !self.standstill {
                // The bias is learnt while free rolling or standing only.
                mask[B] = 0.0;
            }
            if self.standstill {
                mask[W] = 0.0;
                mask[V] = 0.0;
            }
            let out = m.ekf.update_scalar(&m.model, z, zhat, &h, r, &mask);
            if out.s > 0.0 && out.s.is_finite() {
                let ll = -0.5 * (out.nis.min(1e4) + (std::f64::consts::TAU * out.s).ln());
                if !self.standstill {
                    m.logp += ll;
                }
            }
            if kind == MeasKind::WheelSpeed {
                m.nis = out.nis;
            }
        }
        self.normalise();
        self.members[self.map].nis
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

    fn wheel_update(&mut self, t: f64, z: f64) -> Estimate {
        let gap = t - self.t;
        if !self.initialised || gap.is_nan() || gap > self.cfg.max_gap_s {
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
                .map(|(m, p)| p * m.ekf.x[V])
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
            for m in self.members.iter_mut() {
                let e = &mut m.ekf;
                e.x[W] = 0.0;
                e.x[V] = 0.0;
                for i in [W, V] {
                    for c in 0..5 {
                        e.p[(i, c)] = 0.0;
                        e.p[(c, i)] = 0.0;
                    }
                }
                e.p[(W, W)] = cfg.omega_sd.powi(2);
                e.p[(V, V)] = cfg.v_standstill.powi(2);
            }
        }
        let nis = if self.standstill {
            z * z / (2.0 * cfg.omega_sd.powi(2))
        } else {
            self.update_all(MeasKind::WheelSpeed, z, cfg.omega_sd.powi(2))
        };
        self.update_map();
        self.monitor.push(nis);
        self.wheel_updates += 1;
        let healthy = self.monitor.consistent();
        if !healthy {
            self.unhealthy += 1;
        }
        let est = sanitize(self.estimate(t, nis, healthy), self.last.as_ref());
        self.track_event(&est);
        est
    }

    /// Mixture output: probability-weighted means, variances with the spread of the means.
    fn estimate(&self, t: f64, nis: f64, healthy: bool) -> Estimate {
        let p = self.probabilities();
        // Per member: [ω, v, λ, μ, m] and their variances.
        let mut mean = [0.0; 5];
        let mut rows = Vec::with_capacity(K);
        for m in &self.members {
            let x = &m.ekf.x;
            let pm = &m.ekf.p;
            let (lam, lw, lv) = m.model.slip(x);
            let (mu, dmu) = m.model.mu(x);
            let gl = Row::<5>::new(lw, lv, 0.0, 0.0, 0.0);
            let var_l = (gl * pm * gl.transpose())[(0, 0)];
            let var_mu = (dmu * pm * dmu.transpose())[(0, 0)];
            let vals = [x[W], x[V], lam, mu, x[M]];
            let vars = [pm[(W, W)], pm[(V, V)], var_l, var_mu, pm[(M, M)]];
            rows.push((vals, vars));
        }
        for (k, (vals, _)) in rows.iter().enumerate() {
            for i in 0..5 {
                mean[i] += p[k] * vals[i];
            }
        }
        let mut var = [0.0; 5];
        for (k, (vals, vars)) in rows.iter().enumerate() {
            for i in 0..5 {
                var[i] += p[k] * (vars[i].max(0.0) + (vals[i] - mean[i]).powi(2));
            }
        }
        Estimate {
            t,
            omega: mean[0],
            v: mean[1],
            slip: mean[2],
            mu: mean[3],
            mass: mean[4],
            omega_sd: var[0].sqrt(),
            v_sd: var[1].sqrt(),
            slip_sd: var[2].sqrt(),
            mu_sd: var[3].sqrt(),
            mass_sd: var[4].sqrt(),
            surface: Surface::ALL[self.map],
            p_surface: p,
            nis: if nis.is_finite() { nis.min(1e6) } else { 1e6 },
            healthy,
        }
    }

    /// The peak μ of the MAP class's scaled curve, ŝ·μ*_class.
    fn peak_mu(&self) -> f64 {
        let m = &self.members[self.map];
        m.ekf.x[S] * m.model.curve.peak_mu()
    }

    fn track_event(&mut self, e: &Estimate) {
        let braking = self.braking() && !self.standstill;
        let peak = self.peak_mu();
        match self.event.as_mut() {
            None if braking => {
                self.event = Some(OpenEvent {
                    start: e.t,
                    v_start: e.v,
                    last_brake: e.t,
                    peak_mu: peak,
                });
            }
            Some(ev) => {
                if braking {
                    ev.last_brake = e.t;
                    ev.peak_mu = peak;
                }
                if self.standstill || e.t - ev.last_brake > self.cfg.event_gap_s {
                    self.close_event(e);
                }
            }
            None => {}
        }
    }

    fn close_event(&mut self, e: &Estimate) {
        if let Some(ev) = self.event.take() {
            let p = e.p_surface[self.map];
            self.events.push(BrakeEvent {
                start: ev.start,
                end: e.t,
                v_start: ev.v_start,
                v_end: e.v,
                surface: e.surface,
                p_surface: p,
                peak_mu: ev.peak_mu,
                mass: e.mass,
                mass_sd: e.mass_sd,
                healthy: e.healthy,
            });
        }
    }
}

impl Estimator for BankFilter {
    fn step(&mut self, m: &Measurement) -> Option<Estimate> {
        if !(m.t.is_finite() && m.value.is_finite()) {
            self.input_rejected += 1;
            return None;
        }
        let cfg = self.cfg;
        match m.kind {
            MeasKind::BrakeTorque => {
                self.predict_to(m.t);
                let tb = m.value.max(0.0);
                self.dtb = (tb - self.tb).abs();
                self.tb = tb;
                None
            }
            MeasKind::WheelSpeed => {
                let e = self.wheel_update(m.t, m.value);
                self.last = Some(e);
                Some(e)
            }
            MeasKind::VehicleSpeed => {
                if self.initialised && !self.standstill {
                    self.predict_to(m.t);
                    self.update_all(MeasKind::VehicleSpeed, m.value, cfg.vref_sd.powi(2));
                }
                None
            }
            MeasKind::Accel => {
                if self.initialised {
                    self.predict_to(m.t);
                    self.update_all(MeasKind::Accel, m.value, cfg.ax_sd.powi(2));
                }
                None
            }
        }
    }

    fn name(&self) -> &'static str {
        "bank"
    }

    fn summary(&self) -> Summary {
        let mut events = self.events.clone();
        if let (Some(ev), Some(l)) = (&self.event, &self.last) {
            events.push(BrakeEvent {
                start: ev.start,
                end: l.t,
                v_start: ev.v_start,
                v_end: l.v,
                surface: l.surface,
                p_surface: l.p_surface[self.map],
                peak_mu: ev.peak_mu,
                mass: l.mass,
                mass_sd: l.mass_sd,
                healthy: l.healthy,
            });
        }
        let (mass, mass_sd) = match &self.last {
            Some(l) => (l.mass, l.mass_sd),
            None => (self.m0, self.m0_sd),
        };
        Summary {
            mass,
            mass_sd,
            surface: Some(Surface::ALL[self.map]),
            p_surface: self.probabilities(),
            healthy: self.last.map(|l| l.healthy).unwrap_or(false),
            unhealthy_fraction: if self.wheel_updates > 0 {
                self.unhealthy as f64 / self.wheel_updates as f64
            } else {
                0.0
            },
            nis_mean: self.monitor.run_mean(),
            wheel_updates: self.wheel_updates,
            rejected: self.input_rejected
                + self
                    .members
                    .iter()
                    .map(|m| m.ekf.rejected)
                    .max()
                    .unwrap_or(0),
            events,
        }
    }
}
