//! A small, model-agnostic extended Kalman filter core on fixed-size nalgebra matrices.
//!
//! * Prediction: the mean is integrated over adaptive substeps `h ≤ c/a`, where `a` is the
//!   model's fastest rate ([`Model::stiffness`]); the default substep is classical RK4 with the
//!   transition `F ≈ e^{A h}` to fourth order (the RK4 map of the linearised system). The
//!   covariance is propagated substep by substep, `P ← F P Fᵀ + Q_d`, i.e. with the product of
//!   the substep transitions; the whole-interval transition `Φ = Π F` is returned (for RTS).
//! * Process noise: per substep, Van Loan's integral ∫₀ʰ e^{Aτ} Q_c e^{Aᵀτ} dτ by its series to
//!   sixth order in h ([`discretize_q`]); with h ≤ 0.5/a this matches Van Loan's matrix
//!   exponential to < 0.1% (tested), and is exact for the constant-velocity model.
//! * Update: sequential scalar updates in Joseph form (valid for any gain, so gains with zeroed
//!   rows, i.e. Schmidt/consider parameter gating, stay consistent), `S > 0` checked, an NIS gate
//!   that rejects (and counts) outliers, symmetrisation and an eigenvalue floor in scaled
//!   coordinates.
//! * Nothing non-finite is ever accepted: a prediction or update that would produce NaN/Inf is
//!   discarded and counted, and the previous state is kept.

use super::MeasKind;
use nalgebra::{SMatrix, SVector};

pub type Vector<const N: usize> = SVector<f64, N>;
pub type Matrix<const N: usize> = SMatrix<f64, N, N>;
pub type Row<const N: usize> = nalgebra::SMatrix<f64, 1, N>;

/// A continuous-time model ẋ = f(x, u) + w, E[w wᵀ] = Q_c δ(t).
pub trait Model<const N: usize> {
    /// The (zero-order held) input.
    type Input: Copy;

    /// ẋ = f(x, u).
    fn f(&self, x: &Vector<N>, u: &Self::Input) -> Vector<N>;
    /// A = ∂f/∂x at (x, u).
    fn jacobian(&self, x: &Vector<N>, u: &Self::Input) -> Matrix<N>;
    /// Continuous process-noise spectral density Q_c at x.
    fn q_c(&self, x: &Vector<N>) -> Matrix<N>;
    /// The fastest rate of the linearised dynamics at (x, u), in 1/s (0 for non-stiff models).
    fn stiffness(&self, _x: &Vector<N>, _u: &Self::Input) -> f64 {
        0.0
    }
    /// Predicted measurement h(x) and its row H = ∂h/∂x for one measurement kind, or `None`
    /// when the model does not use that kind.
    fn observe(&self, _x: &Vector<N>, _kind: MeasKind) -> Option<(f64, Row<N>)> {
        None
    }
    /// Keep the state inside its physical domain (e.g. ω ≥ 0). Called after every substep.
    fn constrain(&self, _x: &mut Vector<N>) {}
    /// Typical magnitude of each state, used to scale P for the eigenvalue floor.
    fn scales(&self) -> Vector<N> {
        Vector::<N>::repeat(1.0)
    }
    /// One substep of length h: the new mean and the substep transition matrix F.
    /// The default is RK4 on `f` ([`rk4`]) with F = I + Ah + (Ah)²/2 + (Ah)³/6 + (Ah)⁴/24.
    fn substep(&self, x: &Vector<N>, u: &Self::Input, h: f64) -> (Vector<N>, Matrix<N>) {
        let a = self.jacobian(x, u);
        (rk4(self, x, u, h), taylor_expm4(&a, h))
    }
    /// A = ∂f/∂x, Q_c and the stiffness at (x, u): what a substep needs, in one call (a model
    /// can share the work of the three; the default calls them one by one).
    fn linearize(&self, x: &Vector<N>, u: &Self::Input) -> Linearization<N> {
        Linearization {
            a: self.jacobian(x, u),
            q_c: self.q_c(x),
            stiffness: self.stiffness(x, u),
            f: None,
        }
    }
    /// One substep of the prediction from the linearisation `lin` at x (A = ∂f/∂x, Q_c):
    /// returns the new mean, sets P ← F P Fᵀ + Q_d (symmetrised by the caller,
    /// [`symmetrize_in_place`]) and, when asked, Φ ← F Φ,
    /// with (x, F) from [`Model::substep`] and Q_d = [`discretize_q`]`(A, Q_c, h)`. The
    /// default computes exactly that (the products on F's rows that differ from the
    /// identity); a model may override it with the same arithmetic written for its sparsity
    /// (the bank does), which must agree with the default to rounding.
    fn propagate(
        &self,
        x: &Vector<N>,
        u: &Self::Input,
        h: f64,
        lin: &Linearization<N>,
        p: &mut Matrix<N>,
        phi: Option<&mut Matrix<N>>,
    ) -> Vector<N> {
        let qd = discretize_q(&lin.a, &lin.q_c, h);
        let (xn, f) = self.substep(x, u, h);
        let pat = Pattern::non_identity(&f);
        *p = sandwich(&f, p, &pat) + qd;
        if let Some(phi) = phi {
            let phi0 = *phi;
            pat.mul_rows_into(&f, &phi0, phi);
        }
        xn
    }
}

/// The model's linearisation at one point ([`Model::linearize`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Linearization<const N: usize> {
    pub a: Matrix<N>,
    pub q_c: Matrix<N>,
    pub stiffness: f64,
    /// ẋ = f(x, u) when the model computes it along (the first RK4 stage, [`rk4_from`]);
    /// `None` otherwise.
    pub f: Option<Vector<N>>,
}

/// One classical RK4 step of ẋ = f(x, u) over h, with [`Model::constrain`] after each stage.
pub fn rk4<const N: usize, M: Model<N> + ?Sized>(
    model: &M,
    x: &Vector<N>,
    u: &M::Input,
    h: f64,
) -> Vector<N> {
    rk4_from(model, x, u, h, model.f(x, u))
}

/// [`rk4`] with its first stage k1 = f(x, u) given (e.g. [`Linearization::f`]).
pub fn rk4_from<const N: usize, M: Model<N> + ?Sized>(
    model: &M,
    x: &Vector<N>,
    u: &M::Input,
    h: f64,
    k1: Vector<N>,
) -> Vector<N> {
    let mut x2 = x + k1 * (h / 2.0);
    model.constrain(&mut x2);
    let k2 = model.f(&x2, u);
    let mut x3 = x + k2 * (h / 2.0);
    model.constrain(&mut x3);
    let k3 = model.f(&x3, u);
    let mut x4 = x + k3 * h;
    model.constrain(&mut x4);
    let k4 = model.f(&x4, u);
    let mut xn = x + (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
    model.constrain(&mut xn);
    xn
}

/// The sparsity pattern of a matrix: its rows with a non-zero entry and, per such row, the
/// columns of its non-zero entries (NaN counts as non-zero). The filter models' Jacobians are
/// sparse (the bank's 7×7 A has 8 non-zeros in three rows), so a product with A costs one
/// multiply-add per non-zero and column instead of N per entry. Products skip only exact
/// zeros and keep the dense summation order, so they round like the dense ones.
#[derive(Clone, Copy, Debug)]
pub struct Pattern<const N: usize> {
    rows: [usize; N],
    nrows: usize,
    /// Per active row (in `rows` order): its non-zero columns, ascending.
    cols: [[usize; N]; N],
    ncols: [usize; N],
    active: [bool; N],
}

impl<const N: usize> Pattern<N> {
    /// The non-zero entries of `a`.
    pub fn nonzero(a: &Matrix<N>) -> Self {
        Self::build(a, |_, _, v| v != 0.0 || v.is_nan())
    }

    /// The entries of `f` that differ from the identity's; a row equal to the identity's is
    /// not active, an active row lists all its non-zero entries (diagonal included).
    pub fn non_identity(f: &Matrix<N>) -> Self {
        let mut pat = Self::build(f, |i, j, v| v != if i == j { 1.0 } else { 0.0 });
        let d = &f.data.0;
        for r in 0..pat.nrows {
            let i = pat.rows[r];
            let mut n = 0;
            for (j, col) in d.iter().enumerate() {
                let v = col[i];
                if v != 0.0 || v.is_nan() {
                    pat.cols[r][n] = j;
                    n += 1;
                }
            }
            pat.ncols[r] = n;
        }
        pat
    }

    fn build(a: &Matrix<N>, pick: impl Fn(usize, usize, f64) -> bool) -> Self {
        let mut pat = Pattern {
            rows: [0; N],
            nrows: 0,
            cols: [[0; N]; N],
            ncols: [0; N],
            active: [false; N],
        };
        let d = &a.data.0;
        for i in 0..N {
            let r = pat.nrows;
            let mut n = 0;
            for (j, col) in d.iter().enumerate() {
                if pick(i, j, col[i]) {
                    pat.cols[r][n] = j;
                    n += 1;
                }
            }
            if n > 0 {
                pat.rows[r] = i;
                pat.ncols[r] = n;
                pat.active[i] = true;
                pat.nrows += 1;
            }
        }
        pat
    }

    /// The active rows.
    pub fn rows(&self) -> &[usize] {
        &self.rows[..self.nrows]
    }

    /// Rows of A·X: `out`'s active rows are overwritten with those of A·X (`a` the matrix this
    /// pattern was built from; with [`Pattern::non_identity`] that is F·X), the others kept.
    pub fn mul_rows_into(&self, a: &Matrix<N>, x: &Matrix<N>, out: &mut Matrix<N>) {
        let (ad, xd) = (&a.data.0, &x.data.0);
        let od = &mut out.data.0;
        for r in 0..self.nrows {
            let i = self.rows[r];
            let cols = &self.cols[r][..self.ncols[r]];
            for c in 0..N {
                let mut acc = 0.0;
                for &j in cols {
                    acc += ad[j][i] * xd[c][j];
                }
                od[c][i] = acc;
            }
        }
    }

    /// A·X (zero outside the active rows).
    pub fn mul_left(&self, a: &Matrix<N>, x: &Matrix<N>) -> Matrix<N> {
        let mut out = Matrix::<N>::zeros();
        self.mul_rows_into(a, x, &mut out);
        out
    }
}

/// I + Ah + (Ah)²/2 + (Ah)³/6 + (Ah)⁴/24, with the powers of A computed on its non-zero rows
/// only (the other rows of every power are zero).
pub fn taylor_expm4<const N: usize>(a: &Matrix<N>, h: f64) -> Matrix<N> {
    let ah = a * h;
    let pat = Pattern::nonzero(&ah);
    let ah2 = pat.mul_left(&ah, &ah);
    let ah3 = pat.mul_left(&ah, &ah2);
    let ah4 = pat.mul_left(&ah, &ah3);
    let mut f = Matrix::<N>::identity();
    for &i in pat.rows() {
        for c in 0..N {
            let id = if i == c { 1.0 } else { 0.0 };
            f[(i, c)] =
                id + ah[(i, c)] + ah2[(i, c)] / 2.0 + ah3[(i, c)] / 6.0 + ah4[(i, c)] / 24.0;
        }
    }
    f
}

/// Discrete process noise over a substep h: Van Loan's integral ∫₀ʰ e^{Aτ} Q_c e^{Aᵀτ} dτ as
/// its series Σₖ hᵏ⁺¹/(k+1)! Lᵏ(Q_c), L(X) = AX + XAᵀ, to k = 5. Relative error ≤ 5e-4 for
/// h·‖A‖ ≤ 0.5 (the substep bound), exact for nilpotent A of index ≤ 3. Computed on A's
/// non-zero entries ([`Pattern`]); for symmetric Q_c every term is symmetric, XAᵀ = (AX)ᵀ,
/// and the terms after the first vanish outside the rows and columns of A's non-zero rows.
pub fn discretize_q<const N: usize>(a: &Matrix<N>, qc: &Matrix<N>, h: f64) -> Matrix<N> {
    let pat = Pattern::nonzero(a);
    let symmetric = qc == &qc.transpose();
    let mut term = *qc;
    let mut coef = h;
    let mut q = term * coef;
    for k in 1..=5 {
        coef *= h / (k as f64 + 1.0);
        if !symmetric {
            term = a * term + term * a.transpose();
            q += term * coef;
            continue;
        }
        let m = pat.mul_left(a, &term);
        let md = &m.data.0;
        let td = &mut term.data.0;
        let qd = &mut q.data.0;
        for c in 0..N {
            for r in 0..N {
                if pat.active[r] || pat.active[c] {
                    let t = md[c][r] + md[r][c];
                    td[c][r] = t;
                    qd[c][r] += t * coef;
                } else {
                    td[c][r] = 0.0;
                }
            }
        }
    }
    if symmetric {
        // Exactly symmetric already (t(r, c) = m(c, r) + m(r, c) = t(c, r)): ½(Q + Qᵀ) = Q.
        return q;
    }
    symmetrize(&q)
}

/// F P Fᵀ for symmetric P and a transition F that differs from the identity in few rows
/// (`pat`, from [`Pattern::non_identity`]): G = F P on those rows (the others are P's), and
/// G Fᵀ, whose columns outside those rows are G's and whose other entries (r, k) with r
/// outside are G(k, r) (= (F P)(k, r) = (P Fᵀ)(r, k) for symmetric P): only the block of the
/// active rows and columns is a new product.
pub fn sandwich<const N: usize>(f: &Matrix<N>, p: &Matrix<N>, pat: &Pattern<N>) -> Matrix<N> {
    let mut g = *p;
    pat.mul_rows_into(f, p, &mut g);
    let mut out = g;
    for r in 0..pat.nrows {
        let k = pat.rows[r];
        let cols = &pat.cols[r][..pat.ncols[r]];
        for row in 0..N {
            if pat.active[row] {
                let mut acc = 0.0;
                for &j in cols {
                    acc += g[(row, j)] * f[(k, j)];
                }
                out[(row, k)] = acc;
            } else {
                out[(row, k)] = g[(k, row)];
            }
        }
    }
    out
}

/// ½(P + Pᵀ).
pub fn symmetrize<const N: usize>(p: &Matrix<N>) -> Matrix<N> {
    (p + p.transpose()) * 0.5
}

/// [`symmetrize`] in place, on one triangle: the same values ((a + b)·½ is (b + a)·½, and a
/// diagonal entry (a + a)·½ is a), without the transpose.
#[allow(clippy::needless_range_loop)] // (r, c) and (c, r) of one array
pub fn symmetrize_in_place<const N: usize>(p: &mut Matrix<N>) {
    let d = &mut p.data.0;
    for c in 0..N {
        for r in c + 1..N {
            let v = (d[c][r] + d[r][c]) * 0.5;
            d[c][r] = v;
            d[r][c] = v;
        }
    }
}

/// Joseph-form covariance update for a scalar measurement with gain k:
/// P⁺ = (I − k H) P (I − k H)ᵀ + k R kᵀ. Valid for any k.
pub fn joseph_update<const N: usize>(
    p: &Matrix<N>,
    h: &Row<N>,
    r: f64,
    k: &Vector<N>,
) -> Matrix<N> {
    let ikh = Matrix::<N>::identity() - k * h;
    ikh * p * ikh.transpose() + k * k.transpose() * r
}

/// The Joseph form expanded for symmetric P, with ph = P Hᵀ and s = H P Hᵀ + R:
/// (I − kH) P (I − kH)ᵀ + k R kᵀ = P − k phᵀ − ph kᵀ + s k kᵀ, in O(N²) instead of two
/// matrix products. Valid for any k (gated rows included), like [`joseph_update`].
pub fn joseph_expanded<const N: usize>(
    p: &Matrix<N>,
    ph: &Vector<N>,
    s: f64,
    k: &Vector<N>,
) -> Matrix<N> {
    Matrix::<N>::from_fn(|i, j| p[(i, j)] - k[i] * ph[j] - ph[i] * k[j] + s * k[i] * k[j])
}

/// Short-form covariance update P⁺ = (I − k H) P; correct only for the optimal gain.
pub fn short_update<const N: usize>(p: &Matrix<N>, h: &Row<N>, k: &Vector<N>) -> Matrix<N> {
    (Matrix::<N>::identity() - k * h) * p
}

/// Filter tuning that is independent of the model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CoreConfig {
    /// Substep length bound h ≤ `stiff_factor / a`.
    pub stiff_factor: f64,
    /// Longest substep (s) regardless of stiffness.
    pub max_substep: f64,
    /// Most substeps per prediction interval (the last ones are stretched to fit).
    pub max_substeps: usize,
    /// NIS above this rejects a measurement (counted in [`Ekf::rejected`]).
    pub nis_gate: f64,
    /// After this many consecutive rejections the next measurement is accepted anyway (so a
    /// filter that has lost track can recover instead of rejecting everything forever).
    pub max_consecutive_rejects: usize,
    /// Eigenvalue floor of the scaled covariance D⁻¹PD⁻¹.
    pub eig_floor: f64,
}

impl Default for CoreConfig {
    fn default() -> Self {
        CoreConfig {
            stiff_factor: 0.5,
            max_substep: 2e-3,
            max_substeps: 400,
            nis_gate: 50.0,
            max_consecutive_rejects: 5,
            eig_floor: 1e-14,
        }
    }
}

/// Result of one scalar measurement update.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UpdateOutcome {
    /// Innovation ν = z − h(x⁻).
    pub innovation: f64,
    /// Innovation variance S = H P Hᵀ + R.
    pub s: f64,
    /// ν²/S.
    pub nis: f64,
    /// Whether the state was updated.
    pub accepted: bool,
}

/// The filter state: mean, covariance and counters.
#[derive(Clone, Debug, PartialEq)]
pub struct Ekf<const N: usize> {
    pub x: Vector<N>,
    pub p: Matrix<N>,
    pub cfg: CoreConfig,
    /// Measurements rejected by the NIS gate or because S ≤ 0 / a non-finite result.
    pub rejected: usize,
    /// Predictions discarded because they produced a non-finite value.
    pub bad_predictions: usize,
    /// Scalar updates accepted.
    pub updates: usize,
    /// When `Some`, every prediction is recorded for Rauch–Tung–Striebel smoothing ([`rts`]).
    pub history: Option<Vec<Record<N>>>,
    consecutive_rejects: usize,
}

/// A prediction from (x0, P0) to (x1, P1) with transition Φ.
#[derive(Clone, Debug, PartialEq)]
pub struct Prediction<const N: usize> {
    pub x0: Vector<N>,
    pub p0: Matrix<N>,
    pub x1: Vector<N>,
    pub p1: Matrix<N>,
    pub phi: Matrix<N>,
}

/// One entry of the forward pass kept for smoothing.
#[derive(Clone, Debug, PartialEq)]
pub enum Record<const N: usize> {
    /// The latest prediction, in full (input noise may still be added to its P1 by
    /// [`Ekf::add_process_noise`]). Reduced to a [`Record::Gain`] when the next record comes.
    Predict(Box<Prediction<N>>),
    /// An earlier prediction reduced to what the backward pass needs (0.64 of the full
    /// record): with C = P0 Φᵀ P1⁻¹, d = x0 − C x1 and D = P0 − C P1 Cᵀ, the RTS step is
    /// x_s ← d + C x_s, P_s ← D + C P_s Cᵀ.
    Gain {
        d: Vector<N>,
        c: Matrix<N>,
        dp: Matrix<N>,
    },
    /// The state was changed outside the filter equations (re-initialisation, standstill,
    /// mixing); this is the filtered state just before. No information is smoothed across it.
    /// (A prediction whose P1 is not positive definite is reduced to a break at its (x0, P0):
    /// the backward pass restarts there.)
    Break { x: Vector<N>, p: Matrix<N> },
}

impl<const N: usize> Prediction<N> {
    /// The compact form of this prediction for the backward pass.
    pub fn reduce(&self) -> Record<N> {
        match self.p1.cholesky() {
            Some(ch) => {
                let ct = ch.solve(&(self.phi * self.p0));
                let c = ct.transpose();
                Record::Gain {
                    d: self.x0 - c * self.x1,
                    c,
                    dp: symmetrize(&(self.p0 - c * self.p1 * ct)),
                }
            }
            None => Record::Break {
                x: self.x0,
                p: self.p0,
            },
        }
    }
}

/// Append a record, reducing the previous full prediction.
fn push_record<const N: usize>(h: &mut Vec<Record<N>>, r: Record<N>) {
    if let Some(last) = h.last_mut()
        && let Record::Predict(pr) = last
    {
        *last = pr.reduce();
    }
    h.push(r);
}

impl<const N: usize> Ekf<N> {
    pub fn new(x: Vector<N>, p: Matrix<N>, cfg: CoreConfig) -> Self {
        Ekf {
            x,
            p,
            cfg,
            rejected: 0,
            bad_predictions: 0,
            updates: 0,
            history: None,
            consecutive_rejects: 0,
        }
    }

    /// Start recording the forward pass for smoothing.
    pub fn record_history(&mut self) {
        if self.history.is_none() {
            self.history = Some(Vec::new());
        }
    }

    /// Number of records so far (a mark for [`rts`]).
    pub fn history_len(&self) -> usize {
        self.history.as_ref().map_or(0, Vec::len)
    }

    /// Add process noise right after a prediction (e.g. input noise); the recorded
    /// prediction's P1 includes it, so smoothing stays consistent.
    pub fn add_process_noise(&mut self, q: &Matrix<N>) {
        self.p = symmetrize(&(self.p + q));
        if let Some(Record::Predict(pr)) = self.history.as_mut().and_then(|h| h.last_mut()) {
            pr.p1 = self.p;
        }
    }

    /// Remove and return the records up to and including index `j` (a [`Record::Break`] for
    /// [`rts_through_break`]); marks into the rest shift down by `j + 1`.
    pub fn take_history_through(&mut self, j: usize) -> Vec<Record<N>> {
        match self.history.as_mut() {
            Some(h) => h.drain(..=j.min(h.len().saturating_sub(1))).collect(),
            None => Vec::new(),
        }
    }

    /// Call before changing `x`/`p` outside predict/update.
    pub fn mark_break(&mut self) {
        let (x, p) = (self.x, self.p);
        if let Some(h) = self.history.as_mut() {
            push_record(h, Record::Break { x, p });
        }
    }

    /// Propagate mean and covariance over `dt` with input `u` held constant. Returns the
    /// interval transition Φ (identity if dt ≤ 0 or the prediction had to be discarded).
    pub fn predict<M: Model<N>>(&mut self, model: &M, u: &M::Input, dt: f64) -> Matrix<N> {
        self.predict_impl(model, u, dt, true)
    }

    /// [`Ekf::predict`] without returning Φ: the transition is formed only when the history
    /// is recorded (what smoothing needs), which saves a product per substep.
    pub fn advance<M: Model<N>>(&mut self, model: &M, u: &M::Input, dt: f64) {
        let want = self.history.is_some();
        self.predict_impl(model, u, dt, want);
    }

    fn predict_impl<M: Model<N>>(
        &mut self,
        model: &M,
        u: &M::Input,
        dt: f64,
        want_phi: bool,
    ) -> Matrix<N> {
        let mut phi = Matrix::<N>::identity();
        if dt.is_nan() || dt <= 0.0 {
            return phi;
        }
        let mut x = self.x;
        let mut p = self.p;
        let mut remaining = dt;
        let h_min = dt / self.cfg.max_substeps as f64;
        let mut n = 0usize;
        while remaining > 1e-15 {
            let lin = model.linearize(&x, u);
            let a = lin.stiffness.abs();
            let mut h = self.cfg.max_substep;
            if a > 0.0 && a.is_finite() {
                h = h.min(self.cfg.stiff_factor / a);
            }
            h = h.max(h_min).min(remaining);
            n += 1;
            if n >= self.cfg.max_substeps {
                h = remaining;
            }
            x = model.propagate(&x, u, h, &lin, &mut p, want_phi.then_some(&mut phi));
            symmetrize_in_place(&mut p);
            remaining -= h;
        }
        if x.iter().all(|v| v.is_finite()) && p.iter().all(|v| v.is_finite()) {
            let (x0, p0) = (self.x, self.p);
            self.x = x;
            // After a substep P is exactly symmetric (`symmetrize_in_place`).
            self.p = if n > 0 {
                floor_eigen_symmetric(p, &model.scales(), self.cfg.eig_floor)
            } else {
                floor_eigen(&p, &model.scales(), self.cfg.eig_floor)
            };
            if let Some(h) = self.history.as_mut() {
                let pr = Prediction {
                    x0,
                    p0,
                    x1: self.x,
                    p1: self.p,
                    phi,
                };
                push_record(h, Record::Predict(Box::new(pr)));
            }
            phi
        } else {
            self.bad_predictions += 1;
            Matrix::<N>::identity()
        }
    }

    /// Sequential scalar update with measurement z, prediction `zhat = h(x⁻)`, row H, variance
    /// R. `gain_mask[i] = 0` zeroes row i of the gain (Schmidt/consider update: the state is not
    /// corrected but its correlations stay consistent thanks to the Joseph form).
    pub fn update_scalar<M: Model<N>>(
        &mut self,
        model: &M,
        z: f64,
        zhat: f64,
        h: &Row<N>,
        r: f64,
        gain_mask: &Vector<N>,
    ) -> UpdateOutcome {
        let nu = z - zhat;
        let ph = self.p * h.transpose();
        let s = (h * ph)[(0, 0)] + r;
        let nis = if s > 0.0 { nu * nu / s } else { f64::INFINITY };
        let mut out = UpdateOutcome {
            innovation: nu,
            s,
            nis,
            accepted: false,
        };
        if !(s > 0.0 && s.is_finite() && nu.is_finite() && r > 0.0) {
            self.rejected += 1;
            return out;
        }
        if nis > self.cfg.nis_gate && self.consecutive_rejects < self.cfg.max_consecutive_rejects {
            self.rejected += 1;
            self.consecutive_rejects += 1;
            return out;
        }
        let k = (ph / s).component_mul(gain_mask);
        let mut x = self.x + k * nu;
        model.constrain(&mut x);
        let mut p = joseph_expanded(&self.p, &ph, s, &k);
        symmetrize_in_place(&mut p);
        if x.iter().all(|v| v.is_finite()) && p.iter().all(|v| v.is_finite()) {
            self.x = x;
            self.p = floor_eigen_symmetric(p, &model.scales(), self.cfg.eig_floor);
            self.updates += 1;
            self.consecutive_rejects = 0;
            out.accepted = true;
        } else {
            self.rejected += 1;
        }
        out
    }
}

/// Rauch–Tung–Striebel smoothing of a recorded forward pass. `end` is the final filtered
/// (x, P); `marks` are history lengths (ascending) at which the smoothed state is wanted (the
/// value of [`Ekf::history_len`] when that estimate was output). Returns one (x, P) per mark.
///
/// Per prediction: C = P0 Φᵀ P1⁻¹ (by Cholesky), x_s ← x0 + C (x_s − x1),
/// P_s ← P0 + C (P_s − P1) Cᵀ (symmetrised; for a reduced [`Record::Gain`] the same as
/// x_s ← d + C x_s, P_s ← D + C P_s Cᵀ). At a [`Record::Break`] the smoothed state restarts
/// from the filtered one; so does a prediction whose P1 is not positive definite.
pub fn rts<const N: usize>(
    history: &[Record<N>],
    end: (Vector<N>, Matrix<N>),
    marks: &[usize],
) -> Vec<(Vector<N>, Matrix<N>)> {
    let mut out = vec![end; marks.len()];
    let (mut xs, mut ps) = end;
    let mut m = marks.len();
    let mut j = history.len();
    loop {
        while m > 0 && marks[m - 1] >= j {
            m -= 1;
            out[m] = (xs, ps);
        }
        if j == 0 || m == 0 {
            break;
        }
        j -= 1;
        match &history[j] {
            Record::Break { x, p } => {
                xs = *x;
                ps = *p;
            }
            Record::Gain { d, c, dp } => {
                xs = d + c * xs;
                ps = symmetrize(&(dp + c * ps * c.transpose()));
            }
            Record::Predict(pr) => match pr.p1.cholesky() {
                Some(ch) => {
                    let ct = ch.solve(&(pr.phi * pr.p0));
                    let c = ct.transpose();
                    xs = pr.x0 + c * (xs - pr.x1);
                    ps = symmetrize(&(pr.p0 + c * (ps - pr.p1) * ct));
                }
                None => {
                    xs = pr.x0;
                    ps = pr.p0;
                }
            },
        }
    }
    out
}

/// [`rts`] over a history that ends with a [`Record::Break`] (from
/// [`Ekf::take_history_through`]): no information crosses a break, so the smoothed states
/// at `marks` (all ≤ the break's index) equal those of the pass over the whole history.
/// Returns `None` if the history does not end with a break.
pub fn rts_through_break<const N: usize>(
    history: &[Record<N>],
    marks: &[usize],
) -> Option<Vec<(Vector<N>, Matrix<N>)>> {
    match history.last() {
        Some(Record::Break { x, p }) => Some(rts(history, (*x, *p), marks)),
        _ => None,
    }
}

/// [`floor_eigen`] of an exactly symmetric P (as the prediction and the update leave it):
/// the same result, without copying and re-symmetrising P on the fast path (½(a + a) = a).
pub fn floor_eigen_symmetric<const N: usize>(
    p: Matrix<N>,
    scales: &Vector<N>,
    floor: f64,
) -> Matrix<N> {
    debug_assert!(p == p.transpose(), "not exactly symmetric: {p}");
    let inv = scales.map(|s| 1.0 / s);
    if shifted_is_pd(&p, &inv, floor) {
        return p;
    }
    floor_eigen(&p, scales, floor)
}

/// Eigenvalue floor in scaled coordinates: with D = diag(scales), raise every eigenvalue of
/// D⁻¹PD⁻¹ below `floor` to `floor`, and map back. Also symmetrises.
pub fn floor_eigen<const N: usize>(p: &Matrix<N>, scales: &Vector<N>, floor: f64) -> Matrix<N> {
    let inv = scales.map(|s| 1.0 / s);
    // Fast path: D⁻¹PD⁻¹ − floor·I positive definite.
    if shifted_is_pd(p, &inv, floor) {
        let mut out = *p;
        symmetrize_in_place(&mut out);
        return out;
    }
    // D⁻¹PD⁻¹ entry by entry (D diagonal).
    let ps = symmetrize(&Matrix::<N>::from_fn(|i, j| inv[i] * p[(i, j)] * inv[j]));
    let d = Matrix::<N>::from_diagonal(scales);
    let Some(eig) =
        nalgebra::DMatrix::from_column_slice(N, N, ps.as_slice()).try_symmetric_eigen(1e-15, 1000)
    else {
        // No convergence (non-finite input): fall back to the floored diagonal.
        let diag = p.diagonal().zip_map(scales, |v, s| {
            if v.is_finite() {
                v.max(floor * s * s)
            } else {
                floor * s * s
            }
        });
        return Matrix::<N>::from_diagonal(&diag);
    };
    let lam = eig
        .eigenvalues
        .map(|l| if l.is_finite() { l.max(floor) } else { floor });
    let v = &eig.eigenvectors;
    let full = v * nalgebra::DMatrix::from_diagonal(&lam) * v.transpose();
    let ps2 = Matrix::<N>::from_column_slice(full.as_slice());
    symmetrize(&(d * ps2 * d))
}

/// Whether S − floor·I has a Cholesky factor, S = ½(D⁻¹PD⁻¹ + (D⁻¹PD⁻¹)ᵀ) with D⁻¹ = diag(inv):
/// nalgebra's `Cholesky::new(..).is_some()` on that matrix, with its arithmetic (column by
/// column, L(i, j) += (−L(j, k))·L(i, k) for k < j, a pivot that is 0 or not ≥ 0 fails),
/// on the lower triangle only and without building the matrices.
#[allow(clippy::needless_range_loop)] // the index arithmetic of the factorisation
fn shifted_is_pd<const N: usize>(p: &Matrix<N>, inv: &Vector<N>, floor: f64) -> bool {
    let pd = &p.data.0;
    // l[j][i] = entry (i, j), i ≥ j (column-major like nalgebra).
    let mut l = [[0.0; N]; N];
    for j in 0..N {
        for i in j..N {
            let a = inv[i] * pd[j][i] * inv[j];
            let b = inv[j] * pd[i][j] * inv[i];
            l[j][i] = (a + b) * 0.5;
        }
        l[j][j] -= floor;
    }
    for j in 0..N {
        for k in 0..j {
            let factor = -l[k][j];
            for i in j..N {
                l[j][i] += factor * l[k][i];
            }
        }
        let diag = l[j][j];
        // `try_sqrt` fails below 0 and on NaN.
        if diag == 0.0 || diag.is_nan() || diag < 0.0 {
            return false;
        }
        let denom = diag.sqrt();
        l[j][j] = denom;
        for i in j + 1..N {
            l[j][i] /= denom;
        }
    }
    true
}

/// Two-sided χ² quantile by the Wilson–Hilferty approximation (relative error < 1e-3 for
/// k ≥ 10 at the 95–99% levels): χ²_p(k) ≈ k (1 − 2/(9k) + z_p √(2/(9k)))³.
pub fn chi2_quantile(k: f64, z: f64) -> f64 {
    let c = 2.0 / (9.0 * k);
    let b = 1.0 - c + z * c.sqrt();
    k * b.max(0.0).powi(3)
}

/// Band for the mean of n χ²(dof) samples at the two-sided level given by the normal
/// quantile z (1.96 → 95%, 2.576 → 99%).
pub fn chi2_mean_band(n: usize, dof: f64, z: f64) -> (f64, f64) {
    let k = n as f64 * dof;
    (
        chi2_quantile(k, -z) / n as f64,
        chi2_quantile(k, z) / n as f64,
    )
}

/// A moving window of NIS values with its χ² consistency band.
#[derive(Clone, Debug, PartialEq)]
pub struct NisMonitor {
    buf: Vec<f64>,
    next: usize,
    sum: f64,
    cap: usize,
    z: f64,
    /// Sum and count over the whole run.
    pub total: f64,
    pub count: usize,
}

impl NisMonitor {
    /// Window of `cap` samples; two-sided level given by the normal quantile z.
    pub fn new(cap: usize, z: f64) -> Self {
        NisMonitor {
            buf: Vec::with_capacity(cap),
            next: 0,
            sum: 0.0,
            cap: cap.max(1),
            z,
            total: 0.0,
            count: 0,
        }
    }

    pub fn push(&mut self, nis: f64) {
        let v = if nis.is_finite() { nis.min(1e6) } else { 1e6 };
        self.total += v;
        self.count += 1;
        if self.buf.len() < self.cap {
            self.buf.push(v);
            self.sum += v;
        } else {
            self.sum += v - self.buf[self.next];
            self.buf[self.next] = v;
            self.next = (self.next + 1) % self.cap;
            // Re-sum now and then to stop rounding drift.
            if self.next == 0 {
                self.sum = self.buf.iter().sum();
            }
        }
    }

    /// Mean NIS over the window.
    pub fn mean(&self) -> f64 {
        if self.buf.is_empty() {
            1.0
        } else {
            self.sum / self.buf.len() as f64
        }
    }

    /// Mean NIS over the whole run.
    pub fn run_mean(&self) -> f64 {
        if self.count == 0 {
            1.0
        } else {
            self.total / self.count as f64
        }
    }

    /// Whether the window mean lies inside its χ² band (true until 20 samples are in).
    pub fn consistent(&self) -> bool {
        let n = self.buf.len();
        if n < 20 {
            return true;
        }
        let (lo, hi) = chi2_mean_band(n, 1.0, self.z);
        let m = self.mean();
        m >= lo && m <= hi
    }

    pub fn reset(&mut self) {
        self.buf.clear();
        self.next = 0;
        self.sum = 0.0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chi2_band_matches_scipy() {
        // scipy.stats.chi2.ppf([0.025, 0.975], 100) / 100 = [0.7422, 1.2956] (notes §3.3).
        let (lo, hi) = chi2_mean_band(100, 1.0, 1.959964);
        assert!((lo - 0.742).abs() < 0.002, "{lo}");
        assert!((hi - 1.296).abs() < 0.002, "{hi}");
        // N = 1000: [0.914, 1.090].
        let (lo, hi) = chi2_mean_band(1000, 1.0, 1.959964);
        assert!((lo - 0.914).abs() < 0.001, "{lo}");
        assert!((hi - 1.090).abs() < 0.001, "{hi}");
    }

    #[test]
    fn eigen_floor_repairs_indefinite() {
        let p = Matrix::<2>::new(1.0, 2.0, 2.0, 1.0); // eigenvalues 3, −1
        let q = floor_eigen(&p, &Vector::<2>::repeat(1.0), 1e-9);
        let e = q.symmetric_eigen().eigenvalues;
        assert!(e.min() >= 1e-9 * 0.999, "{e}");
        // A PD matrix is left alone.
        let p = Matrix::<2>::new(2.0, 0.5, 0.5, 1.0);
        assert_eq!(floor_eigen(&p, &Vector::<2>::repeat(1.0), 1e-9), p);
    }

    #[test]
    fn nis_monitor_window() {
        let mut m = NisMonitor::new(50, 1.96);
        for _ in 0..200 {
            m.push(1.0);
        }
        assert!((m.mean() - 1.0).abs() < 1e-12);
        assert!(m.consistent());
        for _ in 0..50 {
            m.push(3.0);
        }
        assert!((m.mean() - 3.0).abs() < 1e-12);
        assert!(!m.consistent());
        assert!((m.run_mean() - 1.4).abs() < 1e-12);
    }
}
