//! The EKF core against closed-form results: Joseph vs short form, the textbook linear Kalman
//! filter, exact discretisation of an Ornstein–Uhlenbeck process, Van Loan's matrix exponential.

mod ekf_common;

use canekf::ekf::MeasKind;
use canekf::ekf::core::{
    CoreConfig, Ekf, Matrix, Model, Row, Vector, discretize_q, joseph_update, short_update,
};
use ekf_common::{Cv, Rng};
use nalgebra::DMatrix;

fn random_spd<const N: usize>(rng: &mut Rng) -> Matrix<N> {
    let a = Matrix::<N>::from_fn(|_, _| rng.normal());
    a * a.transpose() + Matrix::<N>::identity() * 0.1
}

#[test]
fn joseph_and_short_form_agree_with_optimal_gain() {
    let mut rng = Rng::new(7);
    for _ in 0..100 {
        let p = random_spd::<5>(&mut rng);
        let h = Row::<5>::from_fn(|_, _| rng.normal());
        let r = 0.01 + rng.uniform();
        let s = (h * p * h.transpose())[(0, 0)] + r;
        let k = p * h.transpose() / s;
        let j = joseph_update(&p, &h, r, &k);
        let sh = short_update(&p, &h, &k);
        let scale = p.amax();
        assert!(
            (j - sh).amax() <= 1e-12 * scale.max(1.0),
            "{}",
            (j - sh).amax()
        );
    }
}

#[test]
fn joseph_form_stays_psd_with_a_zeroed_gain_row_but_short_form_does_not() {
    // With a modified gain only Joseph is a valid covariance: it equals the true error
    // covariance (I − kH)P(I − kH)ᵀ + kRkᵀ, which is PSD; the short form is not symmetric.
    let mut rng = Rng::new(11);
    let p = random_spd::<3>(&mut rng);
    let h = Row::<3>::new(1.0, 0.0, 0.0);
    let r = 0.04;
    let s = (h * p * h.transpose())[(0, 0)] + r;
    let mut k = p * h.transpose() / s;
    k[2] = 0.0;
    let j = joseph_update(&p, &h, r, &k);
    assert!((j - j.transpose()).amax() < 1e-14);
    assert!(j.cholesky().is_some());
    // The zeroed state keeps its variance exactly.
    assert!((j[(2, 2)] - p[(2, 2)]).abs() < 1e-14);
    let sh = short_update(&p, &h, &k);
    assert!((sh - sh.transpose()).amax() > 1e-6);
}

#[test]
fn linear_model_equals_textbook_kalman_filter() {
    for max_substep in [1.0, 2e-3] {
        let q = 0.3;
        let r: f64 = 0.5;
        let dt = 0.1;
        let model = Cv { q };
        let x0 = Vector::<2>::new(0.0, 1.0);
        let p0 = Matrix::<2>::new(4.0, 0.0, 0.0, 1.0);
        let cfg = CoreConfig {
            max_substep,
            nis_gate: 1e9,
            ..CoreConfig::default()
        };
        let mut ekf = Ekf::new(x0, p0, cfg);
        // Textbook: Φ = [[1, dt], [0, 1]], Q = q [[dt³/3, dt²/2], [dt²/2, dt]].
        let phi = Matrix::<2>::new(1.0, dt, 0.0, 1.0);
        let qd = Matrix::<2>::new(dt.powi(3) / 3.0, dt * dt / 2.0, dt * dt / 2.0, dt) * q;
        let (mut x, mut p) = (x0, p0);
        let mut rng = Rng::new(3);
        let mut truth = Vector::<2>::new(0.5, 1.2);
        for _ in 0..300 {
            truth = phi * truth;
            let z = truth[0] + r.sqrt() * rng.normal();
            // textbook
            x = phi * x;
            p = phi * p * phi.transpose() + qd;
            let h = Row::<2>::new(1.0, 0.0);
            let s = (h * p * h.transpose())[(0, 0)] + r;
            let k = p * h.transpose() / s;
            x += k * (z - x[0]);
            p = (Matrix::<2>::identity() - k * h) * p;
            // core
            let phic = ekf.predict(&model, &(), dt);
            assert!((phic - phi).amax() < 1e-12);
            let (zhat, hr) = model.observe(&ekf.x, MeasKind::WheelSpeed).unwrap();
            let out = ekf.update_scalar(&model, z, zhat, &hr, r, &Vector::<2>::repeat(1.0));
            assert!(out.accepted);
            assert!((ekf.x - x).amax() < 1e-9, "x {} vs {}", ekf.x, x);
            assert!((ekf.p - p).amax() < 1e-9, "P {} vs {}", ekf.p, p);
        }
    }
}

/// Ornstein–Uhlenbeck ẋ = −a x + w: Φ = e^{−aΔt}, Q_d = q (1 − e^{−2aΔt})/(2a).
struct Ou {
    a: f64,
    q: f64,
}

impl Model<1> for Ou {
    type Input = ();
    fn f(&self, x: &Vector<1>, _: &()) -> Vector<1> {
        x * -self.a
    }
    fn jacobian(&self, _: &Vector<1>, _: &()) -> Matrix<1> {
        Matrix::<1>::new(-self.a)
    }
    fn q_c(&self, _: &Vector<1>) -> Matrix<1> {
        Matrix::<1>::new(self.q)
    }
    fn stiffness(&self, _: &Vector<1>, _: &()) -> f64 {
        self.a
    }
}

#[test]
fn stiff_linear_model_matches_exact_discretisation() {
    // a Δt = 50: one RK4 step would blow up (|1 − aΔt + …| ≫ 1); the substeps must not.
    let (a, q, dt) = (5000.0, 2.0, 0.01);
    let model = Ou { a, q };
    let mut ekf = Ekf::new(
        Vector::<1>::new(3.0),
        Matrix::<1>::new(0.7),
        CoreConfig::default(),
    );
    let phi = ekf.predict(&model, &(), dt);
    let phi_exact = (-a * dt).exp();
    let q_exact = q * (1.0 - (-2.0 * a * dt).exp()) / (2.0 * a);
    let p_exact = phi_exact * phi_exact * 0.7 + q_exact;
    assert!(phi[(0, 0)].abs() < 1e-15 + 1e-6, "{phi}");
    // P after 50 time constants is the stationary q/(2a) to 1%.
    assert!(
        (ekf.p[(0, 0)] - p_exact).abs() < 0.01 * p_exact,
        "{} vs {p_exact}",
        ekf.p[(0, 0)]
    );
    // Non-stiff case: tight agreement.
    let model = Ou { a: 2.0, q };
    let mut ekf = Ekf::new(
        Vector::<1>::new(3.0),
        Matrix::<1>::new(0.7),
        CoreConfig::default(),
    );
    ekf.predict(&model, &(), 0.1);
    let e = (-0.2f64).exp();
    assert!((ekf.x[0] - 3.0 * e).abs() < 1e-9);
    let pq = e * e * 0.7 + q * (1.0 - e * e) / 4.0;
    assert!(
        (ekf.p[(0, 0)] - pq).abs() < 1e-8,
        "{} vs {pq}",
        ekf.p[(0, 0)]
    );
}

/// Linear 3-state model with a full A, for Van Loan's method.
struct Lin {
    a: Matrix<3>,
    qc: Matrix<3>,
}

impl Model<3> for Lin {
    type Input = ();
    fn f(&self, x: &Vector<3>, _: &()) -> Vector<3> {
        self.a * x
    }
    fn jacobian(&self, _: &Vector<3>, _: &()) -> Matrix<3> {
        self.a
    }
    fn q_c(&self, _: &Vector<3>) -> Matrix<3> {
        self.qc
    }
}

#[test]
fn process_noise_matches_van_loan() {
    let mut rng = Rng::new(5);
    let a = Matrix::<3>::from_fn(|_, _| 3.0 * rng.normal());
    let qc = random_spd::<3>(&mut rng);
    let dt = 0.05;
    // Van Loan: M = [[−A, Qc], [0, Aᵀ]] Δt, E = e^M, Φ = E22ᵀ, Qd = Φ E12.
    let mut m = DMatrix::<f64>::zeros(6, 6);
    for i in 0..3 {
        for j in 0..3 {
            m[(i, j)] = -a[(i, j)] * dt;
            m[(i, j + 3)] = qc[(i, j)] * dt;
            m[(i + 3, j + 3)] = a[(j, i)] * dt;
        }
    }
    let e = m.exp();
    let e22t = Matrix::<3>::from_fn(|i, j| e[(j + 3, i + 3)]);
    let e12 = Matrix::<3>::from_fn(|i, j| e[(i, j + 3)]);
    let qd = e22t * e12;
    let model = Lin { a, qc };
    let mut ekf = Ekf::new(
        Vector::<3>::zeros(),
        Matrix::<3>::zeros(),
        CoreConfig {
            eig_floor: 0.0,
            ..CoreConfig::default()
        },
    );
    let phi = ekf.predict(&model, &(), dt);
    assert!((phi - e22t).amax() < 1e-9, "{phi} vs {e22t}");
    assert!((ekf.p - qd).amax() < 1e-7 * qd.amax(), "{} vs {qd}", ekf.p);
    // One-step formula: third-order accurate (error O(h⁴)).
    let q1 = discretize_q(&a, &qc, 1e-3);
    let mut ekf1 = Ekf::new(
        Vector::<3>::zeros(),
        Matrix::<3>::zeros(),
        CoreConfig {
            eig_floor: 0.0,
            ..CoreConfig::default()
        },
    );
    ekf1.predict(&model, &(), 1e-3);
    assert!((q1 - ekf1.p).amax() < 1e-12);
}

#[test]
fn gate_rejects_outliers_and_counts_them_then_recovers() {
    let model = Cv { q: 0.1 };
    let cfg = CoreConfig {
        nis_gate: 25.0,
        max_consecutive_rejects: 3,
        ..CoreConfig::default()
    };
    let mut ekf = Ekf::new(
        Vector::<2>::new(0.0, 0.0),
        Matrix::<2>::identity() * 0.01,
        cfg,
    );
    let h = Row::<2>::new(1.0, 0.0);
    let mask = Vector::<2>::repeat(1.0);
    for i in 0..3 {
        let out = ekf.update_scalar(&model, 100.0, ekf.x[0], &h, 0.01, &mask);
        assert!(!out.accepted, "{i}");
        assert!(out.nis > 25.0);
    }
    assert_eq!(ekf.rejected, 3);
    assert_eq!(ekf.x[0], 0.0);
    let out = ekf.update_scalar(&model, 100.0, ekf.x[0], &h, 0.01, &mask);
    assert!(out.accepted);
    assert!(ekf.x[0] > 10.0);
    // Non-positive R or non-finite data never enter.
    let out = ekf.update_scalar(&model, f64::NAN, 0.0, &h, 0.01, &mask);
    assert!(!out.accepted);
    let out = ekf.update_scalar(&model, 1.0, 0.0, &h, 0.0, &mask);
    assert!(!out.accepted);
    assert!(ekf.x.iter().all(|v| v.is_finite()));
}
