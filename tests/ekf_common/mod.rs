//! A tiny quarter-car plant for the estimator tests (independent of `canekf::sim`):
//! RK4 at 0.1 ms, Burckhardt tyre, first-order brake actuator, PI slip controller at 100 Hz,
//! ω measured with white noise. Deterministic noise (xorshift + Box–Muller).
#![allow(dead_code)]

use canekf::ekf::core::{Matrix, Model, Row, Vector};
use canekf::ekf::{MeasKind, Measurement};
use canekf::surface::Surface;

/// Constant-velocity model x = [p, v], ṗ = v, v̇ = w, E[w²] = q, measured p (as
/// `MeasKind::WheelSpeed`): a linear model with textbook answers.
pub struct Cv {
    pub q: f64,
}

impl Model<2> for Cv {
    type Input = ();
    fn f(&self, x: &Vector<2>, _: &()) -> Vector<2> {
        Vector::<2>::new(x[1], 0.0)
    }
    fn jacobian(&self, _: &Vector<2>, _: &()) -> Matrix<2> {
        Matrix::<2>::new(0.0, 1.0, 0.0, 0.0)
    }
    fn q_c(&self, _: &Vector<2>) -> Matrix<2> {
        Matrix::<2>::new(0.0, 0.0, 0.0, self.q)
    }
    fn observe(&self, x: &Vector<2>, kind: MeasKind) -> Option<(f64, Row<2>)> {
        (kind == MeasKind::WheelSpeed).then(|| (x[0], Row::<2>::new(1.0, 0.0)))
    }
}

pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
    }
    pub fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        ((self.0 >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
    pub fn normal(&mut self) -> f64 {
        let u1 = self.uniform();
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

pub struct PlantCfg {
    pub surface: Surface,
    pub scale: f64,
    pub mass: f64,
    pub r: f64,
    pub j: f64,
    pub v0: f64,
    pub onset: f64,
    /// Target slip of the PI controller; `None` = open-loop torque `open_tb`.
    pub target_slip: Option<f64>,
    pub open_tb: f64,
    pub omega_sd: f64,
    pub rate: f64,
    /// Keep simulating this long after the car stops.
    pub after_stop: f64,
    pub duration: f64,
    pub seed: u64,
}

impl Default for PlantCfg {
    fn default() -> Self {
        PlantCfg {
            surface: Surface::DryAsphalt,
            scale: 1.0,
            mass: 350.0,
            r: 0.3,
            j: 1.0,
            v0: 25.0,
            onset: 0.2,
            target_slip: Some(0.1),
            open_tb: 0.0,
            omega_sd: 0.2,
            rate: 100.0,
            after_stop: 0.0,
            duration: 6.0,
            seed: 1,
        }
    }
}

pub struct Truth {
    pub t: f64,
    pub omega: f64,
    pub v: f64,
    pub slip: f64,
    pub mu: f64,
}

const G: f64 = 9.81;

/// Simulate; returns the measurements (brake torque then wheel speed at each sample instant)
/// and the truth at each wheel-speed sample.
pub fn simulate(c: &PlantCfg) -> (Vec<Measurement>, Vec<Truth>) {
    let curve = c.surface.burckhardt();
    let mu_of = |w: f64, v: f64| {
        let den = v.max(c.r * w).max(0.1);
        let lam = (v - c.r * w) / den;
        (lam, c.scale * curve.mu(lam))
    };
    let deriv = |w: f64, v: f64, tb: f64| {
        if v <= 0.0 {
            return (0.0, 0.0);
        }
        let (_, mu) = mu_of(w, v);
        let fx = mu * c.mass * G;
        let mut wd = (c.r * fx - tb) / c.j;
        if w <= 0.0 && wd < 0.0 {
            wd = 0.0;
        }
        (wd, -fx / c.mass)
    };
    let mut rng = Rng::new(c.seed);
    let dt = 1e-4;
    let ts = 1.0 / c.rate;
    let mut t = 0.0;
    let (mut w, mut v) = (c.v0 / c.r, c.v0);
    let (mut tb, mut cmd, mut integ) = (0.0f64, 0.0f64, 0.0f64);
    let tau = 0.01;
    let mut meas = Vec::new();
    let mut truth = Vec::new();
    let mut next_sample = 0.0;
    let mut stopped_at: Option<f64> = None;
    let n_max = (c.duration / dt) as usize;
    for _ in 0..n_max {
        if t + 1e-12 >= next_sample {
            let (lam, mu) = mu_of(w, v);
            // controller at the sample rate
            if t >= c.onset && stopped_at.is_none() && v > 2.0 {
                cmd = match c.target_slip {
                    Some(ls) => {
                        let e = ls - lam;
                        integ = (integ + e * ts * 30000.0).clamp(0.0, 3000.0);
                        (4000.0 * e + integ).clamp(0.0, 3000.0)
                    }
                    None => c.open_tb,
                };
            } else if t >= c.onset && c.target_slip.is_none() {
                cmd = c.open_tb;
            } else if c.target_slip.is_some() && v <= 2.0 {
                // Brake released below 2 m/s: the run ends (as in the simulator).
                break;
            }
            meas.push(Measurement {
                t,
                kind: MeasKind::BrakeTorque,
                value: tb,
            });
            meas.push(Measurement {
                t,
                kind: MeasKind::WheelSpeed,
                value: w + c.omega_sd * rng.normal(),
            });
            truth.push(Truth {
                t,
                omega: w,
                v,
                slip: lam,
                mu,
            });
            next_sample += ts;
        }
        // RK4 on (ω, v) with the actuator lag integrated by Euler (exact enough at 0.1 ms).
        let (k1w, k1v) = deriv(w, v, tb);
        let (k2w, k2v) = deriv(w + 0.5 * dt * k1w, v + 0.5 * dt * k1v, tb);
        let (k3w, k3v) = deriv(w + 0.5 * dt * k2w, v + 0.5 * dt * k2v, tb);
        let (k4w, k4v) = deriv(w + dt * k3w, v + dt * k3v, tb);
        w = (w + dt / 6.0 * (k1w + 2.0 * k2w + 2.0 * k3w + k4w)).max(0.0);
        v = (v + dt / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)).max(0.0);
        tb += dt / tau * (cmd - tb);
        t += dt;
        if v <= 0.05 && stopped_at.is_none() {
            stopped_at = Some(t);
            v = 0.0;
            w = 0.0;
        }
        if let Some(ts0) = stopped_at
            && t > ts0 + c.after_stop
        {
            break;
        }
    }
    (meas, truth)
}
