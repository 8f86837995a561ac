//! The quarter-car braking model: the bounded slip, and the model of one road class that the
//! bank (`bank.rs`) runs once per class ([`QuarterModel`], behind [`ClassModel`]).
//!
//! Internal state x = [ω, v, s, κ, b_a, T_b, Ṫ_b]: wheel speed, vehicle speed, friction scale
//! on the class's Burckhardt curve, force coefficient κ = m·s (the mass is κ/s), accelerometer
//! bias, brake torque and its rate. See docs/ESTIMATOR.md.

use super::MeasKind;
use super::bank::{BankConfig, ClassModel, Shared};
use super::core::{Linearization, Matrix, Model, Row, Vector, rk4, rk4_from};
use crate::surface::{Burckhardt, Surface};
use crate::vehicle::Vehicle;
use nalgebra::{Matrix5, Vector5};

/// Standard gravity (m/s²).
pub const G: f64 = 9.81;

/// Braking slip λ = (v − rω)/max(v, rω, v_ε) with ∂λ/∂ω and ∂λ/∂v on the active branch.
/// For ω, v ≥ 0 the result lies in [−1, 1]; it never divides by less than v_ε.
pub fn slip(omega: f64, v: f64, r: f64, v_eps: f64) -> (f64, f64, f64) {
    let rw = r * omega;
    let lam_num = v - rw;
    if v >= rw && v >= v_eps {
        // λ = 1 − rω/v
        (lam_num / v, -r / v, rw / (v * v))
    } else if rw > v && rw >= v_eps {
        // λ = v/(rω) − 1
        (lam_num / rw, -v / (rw * omega), 1.0 / rw)
    } else {
        (lam_num / v_eps, -r / v_eps, 1.0 / v_eps)
    }
}

const W: usize = 0;
const V: usize = 1;
const S: usize = 2;
/// Index of the force coefficient κ = m·s (the mass is κ/s; see [`QuarterModel`]); in the
/// physical coordinates [ω, v, s, m, b_a, T_b, Ṫ_b] of [`to_physical`], the mass.
const K_: usize = 3;
const M: usize = 3;
const B: usize = 4;
const T: usize = 5;
/// Index of the brake-torque rate Ṫ_b (N·m/s).
const R_: usize = 6;
/// State dimension.
pub const N: usize = 7;

/// The quarter-car model of one road class. Internal state [ω, v, s, κ, b_a, T_b, Ṫ_b] with the
/// force coefficient κ = m·s in place of the mass: the wheel equation is linear in κ and the
/// vehicle equation linear in s, which straightens the m–s ridge (m·s is what the wheel
/// "weighs"; s alone is what the deceleration measures). The mass is reported as κ/s.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct QuarterModel {
    pub r: f64,
    pub j: f64,
    pub curve: Burckhardt,
    pub v_eps: f64,
    /// Process noise (ω, v, s, m, b_a, T_b, Ṫ_b) in force for the current interval.
    pub q: [f64; N],
    pub m_scale: f64,
}

fn row(v: [f64; N]) -> Row<N> {
    Row::<N>::from_row_slice(&v)
}

/// Internal [ω, v, s, κ, b_a, T_b, Ṫ_b] → physical [ω, v, s, m, b_a, T_b, Ṫ_b], covariance by the
/// Jacobian (m = κ/s).
pub fn to_physical(x: &Vector<N>, p: &Matrix<N>) -> (Vector<N>, Matrix<N>) {
    let (s, k) = (x[S], x[K_]);
    let mut y = *x;
    y[M] = k / s;
    let mut j = Matrix::<N>::identity();
    j[(M, S)] = -k / (s * s);
    j[(M, K_)] = 1.0 / s;
    (y, j * p * j.transpose())
}

/// Physical → internal (κ = m·s).
pub fn from_physical(y: &Vector<N>, p: &Matrix<N>) -> (Vector<N>, Matrix<N>) {
    let (s, m) = (y[S], y[M]);
    let mut x = *y;
    x[K_] = m * s;
    let mut j = Matrix::<N>::identity();
    j[(K_, S)] = m;
    j[(K_, M)] = s;
    (x, j * p * j.transpose())
}

impl QuarterModel {
    pub fn slip(&self, x: &Vector<N>) -> (f64, f64, f64) {
        slip(x[W].max(0.0), x[V].max(0.0), self.r, self.v_eps)
    }

    /// Whether the brake holds the wheel at rest: ω ≈ 0 and T_b ≥ r F_x.
    fn locked(&self, x: &Vector<N>) -> bool {
        let (lam, _, _) = self.slip(x);
        x[W] <= 1e-9 && x[T].max(0.0) >= self.r * G * self.curve.mu(lam) * x[K_]
    }

    /// μ = s·μ_i(λ) and its gradient with respect to the state.
    pub fn mu(&self, x: &Vector<N>) -> (f64, Row<N>) {
        let (lam, lw, lv) = self.slip(x);
        let mu0 = self.curve.mu(lam);
        let d = x[S] * self.curve.dmu(lam);
        (x[S] * mu0, row([d * lw, d * lv, mu0, 0.0, 0.0, 0.0, 0.0]))
    }
}

/// μ_i(λ) and dμ_i/dλ with one exponential: the arithmetic of [`Burckhardt::mu`] and
/// [`Burckhardt::dmu`].
fn mu_dmu(c: &Burckhardt, slip: f64) -> (f64, f64) {
    let a = slip.abs();
    let e = (-c.c2 * a).exp();
    let m = c.c1 * (1.0 - e) - c.c3 * a;
    (m.copysign(slip), c.c1 * c.c2 * e - c.c3)
}

/// The non-zero entries of the bank's A ([`QuarterModel::linearize`]).
#[derive(Clone, Copy, Debug)]
struct ANonZero {
    ww: f64,
    wv: f64,
    wk: f64,
    wt: f64,
    vw: f64,
    vv: f64,
    vs: f64,
    tr: f64,
}

impl ANonZero {
    fn of(a: &Matrix<N>) -> Self {
        ANonZero {
            ww: a[(W, W)],
            wv: a[(W, V)],
            wk: a[(W, K_)],
            wt: a[(W, T)],
            vw: a[(V, W)],
            vv: a[(V, V)],
            vs: a[(V, S)],
            tr: a[(T, R_)],
        }
    }

    fn scaled(&self, h: f64) -> Self {
        ANonZero {
            ww: self.ww * h,
            wv: self.wv * h,
            wk: self.wk * h,
            wt: self.wt * h,
            vw: self.vw * h,
            vv: self.vv * h,
            vs: self.vs * h,
            tr: self.tr * h,
        }
    }

    /// Whether `a` has no other non-zero entry.
    fn covers(a: &Matrix<N>) -> bool {
        let allowed = [
            (W, W),
            (W, V),
            (W, K_),
            (W, T),
            (V, W),
            (V, V),
            (V, S),
            (T, R_),
        ];
        (0..N).all(|i| (0..N).all(|j| a[(i, j)] == 0.0 || allowed.contains(&(i, j))))
    }
}

/// The non-zero rows of the bank's A.
const ROWS: [usize; 3] = [W, V, T];

impl Model<N> for QuarterModel {
    type Input = ();

    fn f(&self, x: &Vector<N>, _: &()) -> Vector<N> {
        let tb = x[T].max(0.0);
        let (lam, _, _) = self.slip(x);
        let mu0 = self.curve.mu(lam);
        // `locked`, with μ computed once.
        let locked = x[W] <= 1e-9 && tb >= self.r * G * mu0 * x[K_];
        let wdot = if locked {
            0.0
        } else {
            (self.r * G * x[K_] * mu0 - tb) / self.j
        };
        let vdot = if x[V] <= 0.0 { 0.0 } else { -G * x[S] * mu0 };
        Vector::<N>::from([wdot, vdot, 0.0, 0.0, 0.0, x[R_], 0.0])
    }

    fn jacobian(&self, x: &Vector<N>, _: &()) -> Matrix<N> {
        let mut a = Matrix::<N>::zeros();
        let (lam, lw, lv) = self.slip(x);
        let mu0 = self.curve.mu(lam);
        let d0 = self.curve.dmu(lam);
        let (_, dmu) = self.mu(x);
        if !self.locked(x) {
            let k = self.r * G / self.j;
            a[(W, W)] = k * x[K_] * d0 * lw;
            a[(W, V)] = k * x[K_] * d0 * lv;
            a[(W, K_)] = k * mu0;
            if x[T] > 0.0 {
                a[(W, T)] = -1.0 / self.j;
            }
        }
        if x[V] > 0.0 {
            for c in 0..3 {
                a[(V, c)] = -G * dmu[c];
            }
        }
        a[(T, R_)] = 1.0;
        a
    }

    /// `q` is given in physical coordinates (…, s, m, …); κ = m·s maps it through
    /// ∂κ/∂(s, m) = (m, s).
    fn q_c(&self, x: &Vector<N>) -> Matrix<N> {
        let qp = Matrix::<N>::from_diagonal(&Vector::<N>::from(self.q));
        let mut j = Matrix::<N>::identity();
        j[(K_, S)] = x[K_] / x[S];
        j[(K_, K_)] = x[S];
        j * qp * j.transpose()
    }

    fn stiffness(&self, x: &Vector<N>, _: &()) -> f64 {
        let (lam, lw, lv) = self.slip(x);
        let d0 = self.curve.dmu(lam).abs();
        self.r * G * x[K_].abs() * d0 * lw.abs() / self.j + G * x[S].abs() * d0 * lv.abs()
    }

    /// `jacobian`, `q_c`, `stiffness` and `f` with one slip and one exponential (the same
    /// arithmetic).
    fn linearize(&self, x: &Vector<N>, _: &()) -> Linearization<N> {
        let (lam, lw, lv) = self.slip(x);
        let (mu0, d0) = mu_dmu(&self.curve, lam);
        let mut a = Matrix::<N>::zeros();
        let tb = x[T].max(0.0);
        let locked = x[W] <= 1e-9 && tb >= self.r * G * mu0 * x[K_];
        // f(x), the arithmetic of `Model::f` (`mu_dmu`'s μ is `Burckhardt::mu`'s).
        let wdot = if locked {
            0.0
        } else {
            (self.r * G * x[K_] * mu0 - tb) / self.j
        };
        let vdot = if x[V] <= 0.0 { 0.0 } else { -G * x[S] * mu0 };
        let f = Vector::<N>::from([wdot, vdot, 0.0, 0.0, 0.0, x[R_], 0.0]);
        if !locked {
            let k = self.r * G / self.j;
            a[(W, W)] = k * x[K_] * d0 * lw;
            a[(W, V)] = k * x[K_] * d0 * lv;
            a[(W, K_)] = k * mu0;
            if x[T] > 0.0 {
                a[(W, T)] = -1.0 / self.j;
            }
        }
        if x[V] > 0.0 {
            let d = x[S] * d0;
            a[(V, W)] = -G * (d * lw);
            a[(V, V)] = -G * (d * lv);
            a[(V, S)] = -G * mu0;
        }
        a[(T, R_)] = 1.0;
        // q_c: diag(q) with the (s, κ) block of κ = m·s.
        let mut q_c = Matrix::<N>::from_diagonal(&Vector::<N>::from(self.q));
        let (jks, jkk) = (x[K_] / x[S], x[S]);
        q_c[(K_, K_)] = jks * self.q[S] * jks + jkk * self.q[K_] * jkk;
        q_c[(K_, S)] = jks * self.q[S];
        q_c[(S, K_)] = self.q[S] * jks;
        let d0a = d0.abs();
        let stiffness =
            self.r * G * x[K_].abs() * d0a * lw.abs() / self.j + G * x[S].abs() * d0a * lv.abs();
        Linearization {
            a,
            q_c,
            stiffness,
            f: Some(f),
        }
    }

    /// The core's substep (RK4 mean, F = Taylor-4 of e^{Ah}, Q_d = the Van Loan series to
    /// sixth order, P ← F P Fᵀ + Q_d, Φ ← F Φ) written out for the bank's A, whose only
    /// non-zero rows are W, V (ω̇, v̇) and T (Ṫ_b): F differs from the identity in those rows,
    /// the Van Loan terms after the first in their rows and columns, and no column B (the
    /// bias has no dynamics). Every entry is the sum of the dense formula's products in its
    /// order, less the products with a structural zero (which cannot change a sum that starts
    /// at 0), so it equals the generic [`Model::propagate`] to rounding
    /// (`tests/ekf_discretize.rs`) and the substep of the first written-out version to the
    /// bit (`tests/ekf_discretize.rs::bank_propagate_is_bit_identical_to_the_reference`).
    /// The first RK4 stage is [`Linearization::f`] when `linearize` gave it.
    fn propagate(
        &self,
        x: &Vector<N>,
        _: &(),
        h: f64,
        lin: &Linearization<N>,
        p: &mut Matrix<N>,
        phi: Option<&mut Matrix<N>>,
    ) -> Vector<N> {
        let a = &lin.a;
        debug_assert!(ANonZero::covers(a), "not the bank's pattern: {a}");
        let xn = match lin.f {
            Some(k1) => rk4_from(self, x, &(), h, k1),
            None => rk4(self, x, &(), h),
        };
        let an = ANonZero::of(a);
        // F's rows W, V, T: I + Ah + (Ah)²/2 + (Ah)³/6 + (Ah)⁴/24. The rows of (Ah)^k,
        // k ≥ 2, are ahWW·row_W + ahWV·row_V + ahWT·row_T (W) and ahVW·row_W + ahVV·row_V (V)
        // of the previous power; row T of (Ah)^k is zero for k ≥ 2, so row T of F is
        // e_T + ahTR·e_R.
        let ah = an.scaled(h);
        let mut ah1 = [[0.0; N]; 2];
        ah1[0][W] = ah.ww;
        ah1[0][V] = ah.wv;
        ah1[0][K_] = ah.wk;
        ah1[0][T] = ah.wt;
        ah1[1][W] = ah.vw;
        ah1[1][V] = ah.vv;
        ah1[1][S] = ah.vs;
        let mut ah2 = [[0.0; N]; 2];
        for c in 0..N {
            let t1 = if c == R_ { ah.tr } else { 0.0 };
            ah2[0][c] = ah.ww * ah1[0][c] + ah.wv * ah1[1][c] + ah.wt * t1;
            ah2[1][c] = ah.vw * ah1[0][c] + ah.vv * ah1[1][c];
        }
        let next = |pw: &[[f64; N]; 2]| {
            let mut o = [[0.0; N]; 2];
            for c in 0..N {
                o[0][c] = ah.ww * pw[0][c] + ah.wv * pw[1][c];
                o[1][c] = ah.vw * pw[0][c] + ah.vv * pw[1][c];
            }
            o
        };
        let ah3 = next(&ah2);
        let ah4 = next(&ah3);
        // fr[r] = row ROWS[r] of F (r = 0, 1); row T is e_T + ahTR·e_R.
        let mut fr = [[0.0; N]; 2];
        for r in 0..2 {
            for c in 0..N {
                let id = if ROWS[r] == c { 1.0 } else { 0.0 };
                fr[r][c] = id + ah1[r][c] + ah2[r][c] * 0.5 + ah3[r][c] / 6.0 + ah4[r][c] / 24.0;
            }
        }
        let ftr = ah.tr;

        // Q_d = Σ_{k=0}^{5} h^{k+1}/(k+1)! L^k(Q_c), L(X) = AX + (AX)ᵀ for symmetric X.
        // The terms after the first are non-zero only in the rows and columns W, V, T (and
        // never in column B), so they are kept as their rows W, V, T (`tr`; the other rows are
        // their transposes). Q_d stays exactly symmetric (Q_c is, and t(i, c) = m_i(c) +
        // m_c(i) = t(c, i)), so each entry outside the block is computed once and mirrored.
        let qcd = &lin.q_c.data.0;
        debug_assert!(
            (0..N).all(|c| (0..N).all(|r| {
                r == c || (r, c) == (S, K_) || (r, c) == (K_, S) || qcd[c][r].to_bits() == 0
            })),
            "not the bank's Q_c pattern: {}",
            lin.q_c
        );
        let mut coef = h;
        // Q_c·h on Q_c's pattern (the diagonal and (s, κ)); the other entries are +0·h = +0.
        let mut q = [[0.0; N]; N];
        for i in 0..N {
            q[i][i] = qcd[i][i] * coef;
        }
        q[K_][S] = qcd[K_][S] * coef;
        q[S][K_] = qcd[S][K_] * coef;
        let mut tr = [[0.0; N]; 3];
        for k in 1..=5 {
            coef *= h / (k as f64 + 1.0);
            let mut m = [[0.0; N]; 3];
            // Column B of A·X is never read (no Van Loan term reaches column B), so it is
            // left at 0.
            if k == 1 {
                // Rows W, V, T of A·Q_c.
                for c in [W, V, S, K_, T, R_] {
                    m[0][c] = an.ww * qcd[c][W]
                        + an.wv * qcd[c][V]
                        + an.wk * qcd[c][K_]
                        + an.wt * qcd[c][T];
                    m[1][c] = an.vw * qcd[c][W] + an.vv * qcd[c][V] + an.vs * qcd[c][S];
                    m[2][c] = an.tr * qcd[c][R_];
                }
            } else {
                // Rows W, V, T of A·X for X given by its rows W, V, T: X(j, c) = tr_c(j) for
                // c in ROWS, 0 for the other c when j is not in ROWS.
                for c in [W, V, S, K_, T, R_] {
                    let (xk, xs, xr) = match c {
                        W => (tr[0][K_], tr[0][S], tr[0][R_]),
                        V => (tr[1][K_], tr[1][S], tr[1][R_]),
                        T => (tr[2][K_], tr[2][S], tr[2][R_]),
                        _ => (0.0, 0.0, 0.0),
                    };
                    m[0][c] = an.ww * tr[0][c] + an.wv * tr[1][c] + an.wk * xk + an.wt * tr[2][c];
                    m[1][c] = an.vw * tr[0][c] + an.vv * tr[1][c] + an.vs * xs;
                    m[2][c] = an.tr * xr;
                }
            }
            // t(i, c) = m_i(c) + m_c(i) for i, c in ROWS; t(i, c) = t(c, i) = m_i(c) for c not.
            let mut t = m;
            for r in 0..3 {
                for r2 in 0..3 {
                    t[r][ROWS[r2]] = m[r][ROWS[r2]] + m[r2][ROWS[r]];
                }
            }
            for (r, &i) in ROWS.iter().enumerate() {
                for c in [W, V, T] {
                    q[c][i] += t[r][c] * coef;
                }
                for c in [S, K_, R_] {
                    let v = q[c][i] + t[r][c] * coef;
                    q[c][i] = v;
                    q[i][c] = v;
                }
            }
            tr = t;
        }

        // G = F P on rows W, V, T (g[r] = row ROWS[r]), then P ← G Fᵀ + Q_d: for symmetric P
        // the entries (r, k) with r outside those rows are G(k, r); the 3×3 block is a
        // product.
        let pd = &mut p.data.0;
        const NZ: [usize; 6] = [W, V, S, K_, T, R_];
        let mut g = [[0.0; N]; 3];
        for c in 0..N {
            let col = &pd[c];
            for r in 0..2 {
                let mut acc = 0.0;
                for j in NZ {
                    acc += fr[r][j] * col[j];
                }
                g[r][c] = acc;
            }
            let mut acc = 0.0;
            acc += 1.0 * col[T];
            acc += ftr * col[R_];
            g[2][c] = acc;
        }
        // The block (rows and columns W, V, T) of G Fᵀ.
        let mut blk = [[0.0; 3]; 3];
        for (ri, row) in g.iter().enumerate() {
            for (rk, frk) in fr.iter().enumerate() {
                let mut acc = 0.0;
                for j in NZ {
                    acc += row[j] * frk[j];
                }
                blk[ri][rk] = acc;
            }
            let mut acc = 0.0;
            acc += row[T] * 1.0;
            acc += row[R_] * ftr;
            blk[ri][2] = acc;
        }
        // P's entries by kind (each is its value + Q_d(i, c), as in the dense sum): the block
        // from G Fᵀ, rows W, V, T outside it from G, their mirrors from G's rows, the rest
        // kept.
        const OTHER: [usize; 4] = [S, K_, B, R_];
        for (rc, &c) in ROWS.iter().enumerate() {
            for (ri, &i) in ROWS.iter().enumerate() {
                pd[c][i] = blk[ri][rc] + q[c][i];
            }
            for i in OTHER {
                pd[c][i] = g[rc][i] + q[c][i];
            }
        }
        for c in OTHER {
            for (ri, &i) in ROWS.iter().enumerate() {
                pd[c][i] = g[ri][c] + q[c][i];
            }
            for i in OTHER {
                pd[c][i] += q[c][i];
            }
        }
        if let Some(phi) = phi {
            let phi0 = *phi;
            for c in 0..N {
                for r in 0..2 {
                    let mut acc = 0.0;
                    for j in NZ {
                        acc += fr[r][j] * phi0[(j, c)];
                    }
                    phi[(ROWS[r], c)] = acc;
                }
                let mut acc = 0.0;
                acc += 1.0 * phi0[(T, c)];
                acc += ftr * phi0[(R_, c)];
                phi[(T, c)] = acc;
            }
        }
        xn
    }

    fn observe(&self, x: &Vector<N>, kind: MeasKind) -> Option<(f64, Row<N>)> {
        let unit = |i: usize| {
            let mut h = Row::<N>::zeros();
            h[i] = 1.0;
            h
        };
        match kind {
            MeasKind::WheelSpeed => Some((x[W], unit(W))),
            MeasKind::VehicleSpeed => Some((x[V], unit(V))),
            MeasKind::BrakeTorque => Some((x[T], unit(T))),
            MeasKind::OtherWheelSpeed(_) | MeasKind::DriveTorque => None,
            MeasKind::Accel => {
                // Specific force: −g s μ(λ) + b_a (independent of grade).
                let (mu, dmu) = self.mu(x);
                let moving = x[V] > 0.0;
                let mut h = dmu * if moving { -G } else { 0.0 };
                h[B] = 1.0;
                Some((if moving { -G * mu } else { 0.0 } + x[B], h))
            }
        }
    }

    fn constrain(&self, x: &mut Vector<N>) {
        x[W] = x[W].max(0.0);
        x[V] = x[V].max(0.0);
        x[S] = x[S].clamp(0.05, 2.0);
        x[K_] = x[K_].max(0.0025 * self.m_scale);
    }

    fn scales(&self) -> Vector<N> {
        Vector::<N>::from([1.0, 1.0, 0.01, self.m_scale, 0.01, 10.0, 100.0])
    }
}

impl ClassModel<N> for QuarterModel {
    const W: usize = W;
    const V: usize = V;
    const S: usize = S;
    const KAPPA: usize = K_;
    const B: usize = B;
    const T: usize = T;
    const R: usize = R_;

    fn for_class(vehicle: &Vehicle, surface: Surface, cfg: &BankConfig) -> Self {
        QuarterModel {
            r: vehicle.wheel_radius_m,
            j: vehicle.wheel_inertia_kg_m2,
            curve: surface.burckhardt(),
            v_eps: cfg.v_eps,
            q: cfg.q(false),
            m_scale: vehicle.mass_kg,
        }
    }

    fn curve(&self) -> &Burckhardt {
        &self.curve
    }

    fn slip(&self, x: &Vector<N>) -> (f64, f64, f64) {
        QuarterModel::slip(self, x)
    }

    fn mu(&self, x: &Vector<N>) -> (f64, Row<N>) {
        QuarterModel::mu(self, x)
    }

    fn set_noise(&mut self, cfg: &BankConfig, class: usize, braking: bool, q_rate: f64) {
        self.q = cfg.q(braking);
        if braking {
            self.q[V] *= cfg.q_v_braking[class];
        }
        self.q[R_] = q_rate;
    }

    fn to_physical(x: &Vector<N>, p: &Matrix<N>) -> (Vector<N>, Matrix<N>) {
        to_physical(x, p)
    }

    fn from_physical(y: &Vector<N>, p: &Matrix<N>) -> (Vector<N>, Matrix<N>) {
        from_physical(y, p)
    }

    fn initial(
        &self,
        omega: f64,
        tb: f64,
        sh: &Shared,
        cfg: &BankConfig,
    ) -> (Vector<N>, Matrix<N>) {
        let x = Vector::<N>::from([omega, self.r * omega, sh.s, sh.mass, sh.bias, tb, 0.0]);
        let p = Matrix::<N>::from_diagonal(&Vector::<N>::from([
            cfg.omega_sd.powi(2),
            cfg.v0_sd.powi(2),
            sh.s_var,
            sh.mass_var,
            sh.bias_var,
            cfg.tb_sd.powi(2),
            cfg.torque_rate_sd.powi(2),
        ]));
        from_physical(&x, &p)
    }

    /// The Jacobian of (ω, v, λ(ω, v), s·μ_class(λ), κ/s).
    fn output(&self, x: &Vector<N>, pm: &Matrix<N>) -> (Vector5<f64>, Matrix5<f64>) {
        let (lam, lw, lv) = QuarterModel::slip(self, x);
        let (mu, dmu) = QuarterModel::mu(self, x);
        let mass = x[K_] / x[S];
        let mut g = nalgebra::SMatrix::<f64, 5, N>::zeros();
        g[(0, W)] = 1.0;
        g[(1, V)] = 1.0;
        g[(2, W)] = lw;
        g[(2, V)] = lv;
        for c in 0..N {
            g[(3, c)] = dmu[c];
        }
        g[(4, S)] = -x[K_] / (x[S] * x[S]);
        g[(4, K_)] = 1.0 / x[S];
        (
            Vector5::new(x[W], x[V], lam, mu, mass),
            g * pm * g.transpose(),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slip_partials_match_finite_differences() {
        let r = 0.3;
        for &(w, v) in &[
            (70.0, 25.0),
            (90.0, 25.0),
            (1.0, 0.2),
            (0.0, 10.0),
            (2.0, 0.4),
        ] {
            let (l, lw, lv) = slip(w, v, r, 0.5);
            assert!((-1.0..=1.0).contains(&l));
            let e = 1e-7;
            let fw = (slip(w + e, v, r, 0.5).0 - slip(w - e, v, r, 0.5).0) / (2.0 * e);
            let fv = (slip(w, v + e, r, 0.5).0 - slip(w, v - e, r, 0.5).0) / (2.0 * e);
            assert!((fw - lw).abs() < 1e-5, "{w} {v}: {fw} vs {lw}");
            assert!((fv - lv).abs() < 1e-5, "{w} {v}: {fv} vs {lv}");
        }
        assert_eq!(slip(0.0, 0.0, r, 0.5).0, 0.0);
    }
}
