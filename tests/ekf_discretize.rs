//! The prediction's fast paths against the dense formulas they replace: the sparse kernels of
//! the EKF core (Taylor-4 transition, Van Loan series, F P Fᵀ) and the bank model's
//! written-out substep (`BankModel::linearize`, `BankModel::propagate`), on random states
//! that visit every branch of the model (locked wheel, no torque, standstill).

mod ekf_common;

use canekf::ekf::bank::BankModel;
use canekf::ekf::core::{
    CoreConfig, Ekf, Matrix, Model, Pattern, Vector, discretize_q, floor_eigen, rk4, sandwich,
    taylor_expm4,
};
use canekf::surface::Surface;
use ekf_common::Rng;

/// Dense I + Ah + (Ah)²/2 + (Ah)³/6 + (Ah)⁴/24.
fn dense_taylor<const N: usize>(a: &Matrix<N>, h: f64) -> Matrix<N> {
    let ah = a * h;
    let ah2 = ah * ah;
    let ah3 = ah2 * ah;
    let ah4 = ah3 * ah;
    Matrix::<N>::identity() + ah + ah2 / 2.0 + ah3 / 6.0 + ah4 / 24.0
}

/// Dense Σₖ hᵏ⁺¹/(k+1)! Lᵏ(Q_c), L(X) = AX + XAᵀ, k ≤ 5.
fn dense_q<const N: usize>(a: &Matrix<N>, qc: &Matrix<N>, h: f64) -> Matrix<N> {
    let mut term = *qc;
    let mut coef = h;
    let mut q = term * coef;
    for k in 1..=5 {
        term = a * term + term * a.transpose();
        coef *= h / (k as f64 + 1.0);
        q += term * coef;
    }
    (q + q.transpose()) * 0.5
}

fn close<const N: usize>(a: &Matrix<N>, b: &Matrix<N>, tol: f64) -> bool {
    let scale = a.amax().max(b.amax()).max(1e-300);
    (a - b).amax() <= tol * scale
}

fn random_spd<const N: usize>(rng: &mut Rng) -> Matrix<N> {
    let a = Matrix::<N>::from_fn(|_, _| rng.normal());
    a * a.transpose() + Matrix::<N>::identity() * 0.1
}

/// A random N×N matrix with `rows` non-zero rows, each with about half its entries set (one
/// at least).
fn random_sparse<const N: usize>(rng: &mut Rng, rows: &[usize]) -> Matrix<N> {
    let mut a = Matrix::<N>::zeros();
    for &i in rows {
        for j in 0..N {
            if rng.uniform() < 0.5 {
                a[(i, j)] = rng.normal() * 50.0;
            }
        }
        let j = ((rng.uniform() * N as f64) as usize).min(N - 1);
        a[(i, j)] = 1.0 + rng.uniform() * 50.0;
    }
    a
}

#[test]
fn sparse_kernels_equal_the_dense_products() {
    let mut rng = Rng::new(5);
    for case in 0..200 {
        let rows: Vec<usize> = (0..7).filter(|_| rng.uniform() < 0.4).collect();
        let a = random_sparse::<7>(&mut rng, &rows);
        let h = 1e-3 * (0.1 + rng.uniform());
        let qc = random_spd::<7>(&mut rng);
        let f = taylor_expm4(&a, h);
        assert!(close(&f, &dense_taylor(&a, h), 1e-14), "case {case}: F");
        assert!(
            close(&discretize_q(&a, &qc, h), &dense_q(&a, &qc, h), 1e-13),
            "case {case}: Q_d"
        );
        let p = random_spd::<7>(&mut rng);
        let pat = Pattern::non_identity(&f);
        assert_eq!(pat.rows(), &rows[..], "case {case}: F's rows");
        assert!(
            close(&sandwich(&f, &p, &pat), &(f * p * f.transpose()), 1e-14),
            "case {case}: F P Fᵀ"
        );
    }
    // A full matrix (no zero rows) and the zero matrix.
    let a = Matrix::<3>::from_fn(|i, j| (i * 3 + j) as f64 - 4.0);
    let qc = Matrix::<3>::identity();
    assert!(close(
        &taylor_expm4(&a, 0.01),
        &dense_taylor(&a, 0.01),
        1e-15
    ));
    assert!(close(
        &discretize_q(&a, &qc, 0.01),
        &dense_q(&a, &qc, 0.01),
        1e-14
    ));
    let z = Matrix::<3>::zeros();
    assert_eq!(taylor_expm4(&z, 0.01), Matrix::<3>::identity());
    assert_eq!(discretize_q(&z, &qc, 0.01), qc * 0.01);
}

/// A random bank state; `branch` picks locked wheels, zero torque and standstill now and then.
fn bank_state(rng: &mut Rng, branch: usize) -> Vector<7> {
    let v = match branch % 5 {
        0 => 0.0,
        _ => 0.3 + 30.0 * rng.uniform(),
    };
    let omega = match branch % 7 {
        0 => 0.0,
        _ => v / 0.3 * (0.5 + 0.6 * rng.uniform()),
    };
    let tb = match branch % 3 {
        0 => -5.0 * rng.uniform(),
        1 => 3000.0 * rng.uniform(),
        _ => 1e5,
    };
    let s = 0.5 + rng.uniform();
    Vector::<7>::from([
        omega,
        v,
        s,
        350.0 * s * (0.7 + 0.6 * rng.uniform()),
        0.1 * rng.normal(),
        tb,
        500.0 * rng.normal(),
    ])
}

fn bank_model(surface: Surface, rng: &mut Rng) -> BankModel {
    BankModel {
        r: 0.3,
        j: 1.0,
        curve: surface.burckhardt(),
        v_eps: 0.5,
        q: [
            1e-3,
            1e-5 * (1.0 + 10.0 * rng.uniform()),
            1e-7,
            1e-6,
            1e-8,
            1.0,
            1.0 + 1e4 * rng.uniform(),
        ],
        m_scale: 350.0,
    }
}

#[test]
fn bank_linearize_equals_jacobian_q_c_and_stiffness() {
    let mut rng = Rng::new(17);
    for case in 0..400 {
        let model = bank_model(Surface::ALL[case % 4], &mut rng);
        let x = bank_state(&mut rng, case);
        let lin = model.linearize(&x, &());
        assert_eq!(lin.a, model.jacobian(&x, &()), "case {case}: A at {x}");
        assert!(
            close(&lin.q_c, &model.q_c(&x), 1e-15),
            "case {case}: Q_c at {x}"
        );
        assert_eq!(lin.stiffness, model.stiffness(&x, &()), "case {case}");
    }
}

#[test]
fn bank_propagate_equals_the_generic_substep() {
    let mut rng = Rng::new(23);
    for case in 0..400 {
        let model = bank_model(Surface::ALL[case % 4], &mut rng);
        let x = bank_state(&mut rng, case);
        let lin = model.linearize(&x, &());
        let h = (0.5 / lin.stiffness.max(1e-9)).min(2e-3) * (0.2 + 0.8 * rng.uniform());
        let p0 = random_spd::<7>(&mut rng);
        let p0 = (p0 + p0.transpose()) * 0.5;
        let phi0 = Matrix::<7>::identity() + random_sparse::<7>(&mut rng, &[0, 1, 5]) * 1e-3;
        // The generic substep, dense.
        let (x_ref, f) = model.substep(&x, &(), h);
        let p_ref = f * p0 * f.transpose() + dense_q(&lin.a, &lin.q_c, h);
        let phi_ref = f * phi0;
        let (mut p, mut phi) = (p0, phi0);
        let xn = model.propagate(&x, &(), h, &lin, &mut p, Some(&mut phi));
        assert_eq!(xn, x_ref, "case {case}: mean at {x}");
        assert!(
            close(&p, &p_ref, 1e-13),
            "case {case}: P at {x}\n{p}\n{p_ref}"
        );
        assert!(close(&phi, &phi_ref, 1e-14), "case {case}: Φ at {x}");
        // Without Φ the covariance is the same.
        let mut p2 = p0;
        model.propagate(&x, &(), h, &lin, &mut p2, None);
        assert_eq!(p2, p, "case {case}");
    }
}

/// The bank's substep as first written out (before it skipped structural zeros and took the
/// first RK4 stage from `linearize`), kept as the reference the fast one must equal to the
/// bit: P ← F P Fᵀ + Q_d with F = Taylor-4 and Q_d the Van Loan series, dense sums over j.
fn reference_propagate(
    model: &BankModel,
    x: &Vector<7>,
    h: f64,
    a: &Matrix<7>,
    q_c: &Matrix<7>,
    p: &mut Matrix<7>,
    phi: Option<&mut Matrix<7>>,
) -> Vector<7> {
    const N: usize = 7;
    const ROWS: [usize; 3] = [0, 1, 5];
    let (w, v, s, k_, t, r_) = (0, 1, 2, 3, 5, 6);
    let xn = rk4(model, x, &(), h);
    let (ww, wv, wk, wt, vw, vv, vs, tr_) = (
        a[(w, w)],
        a[(w, v)],
        a[(w, k_)],
        a[(w, t)],
        a[(v, w)],
        a[(v, v)],
        a[(v, s)],
        a[(t, r_)],
    );
    let a_rows = |x: &Matrix<N>| {
        let mut m = [[0.0; N]; 3];
        for c in 0..N {
            m[0][c] = ww * x[(w, c)] + wv * x[(v, c)] + wk * x[(k_, c)] + wt * x[(t, c)];
            m[1][c] = vw * x[(w, c)] + vv * x[(v, c)] + vs * x[(s, c)];
            m[2][c] = tr_ * x[(r_, c)];
        }
        m
    };
    let a_rows_sparse = |xr: &[[f64; N]; 3]| {
        let col = |j: usize, c: usize| match c {
            0 => xr[0][j],
            1 => xr[1][j],
            5 => xr[2][j],
            _ => 0.0,
        };
        let mut m = [[0.0; N]; 3];
        for c in 0..N {
            m[0][c] = ww * xr[0][c] + wv * xr[1][c] + wk * col(k_, c) + wt * xr[2][c];
            m[1][c] = vw * xr[0][c] + vv * xr[1][c] + vs * col(s, c);
            m[2][c] = tr_ * col(r_, c);
        }
        m
    };
    let (hww, hwv, hwk, hwt, hvw, hvv, hvs, htr) = (
        ww * h,
        wv * h,
        wk * h,
        wt * h,
        vw * h,
        vv * h,
        vs * h,
        tr_ * h,
    );
    let mut ah1 = [[0.0; N]; 3];
    ah1[0][w] = hww;
    ah1[0][v] = hwv;
    ah1[0][k_] = hwk;
    ah1[0][t] = hwt;
    ah1[1][w] = hvw;
    ah1[1][v] = hvv;
    ah1[1][s] = hvs;
    ah1[2][r_] = htr;
    let next = |pw: &[[f64; N]; 3]| {
        let mut o = [[0.0; N]; 3];
        for c in 0..N {
            o[0][c] = hww * pw[0][c] + hwv * pw[1][c] + hwt * pw[2][c];
            o[1][c] = hvw * pw[0][c] + hvv * pw[1][c];
        }
        o
    };
    let ah2 = next(&ah1);
    let ah3 = next(&ah2);
    let ah4 = next(&ah3);
    let mut fr = [[0.0; N]; 3];
    for (r, &i) in ROWS.iter().enumerate() {
        for c in 0..N {
            let id = if i == c { 1.0 } else { 0.0 };
            fr[r][c] = id + ah1[r][c] + ah2[r][c] / 2.0 + ah3[r][c] / 6.0 + ah4[r][c] / 24.0;
        }
    }
    let mut coef = h;
    let mut q = q_c * coef;
    let mut tr = [[0.0; N]; 3];
    for k in 1..=5 {
        coef *= h / (k as f64 + 1.0);
        let m = if k == 1 {
            a_rows(q_c)
        } else {
            a_rows_sparse(&tr)
        };
        let mut tt = m;
        for (r, _) in ROWS.iter().enumerate() {
            for (r2, &c) in ROWS.iter().enumerate() {
                tt[r][c] = m[r][c] + m[r2][ROWS[r]];
            }
        }
        for (r, &i) in ROWS.iter().enumerate() {
            for c in 0..N {
                q[(i, c)] += tt[r][c] * coef;
                if !ROWS.contains(&c) {
                    q[(c, i)] += tt[r][c] * coef;
                }
            }
        }
        tr = tt;
    }
    let mut g = *p;
    for (r, &i) in ROWS.iter().enumerate() {
        for c in 0..N {
            let mut acc = 0.0;
            for j in 0..N {
                acc += fr[r][j] * p[(j, c)];
            }
            g[(i, c)] = acc;
        }
    }
    let mut out = g;
    for (r, &k) in ROWS.iter().enumerate() {
        for row in 0..N {
            if ROWS.contains(&row) {
                let mut acc = 0.0;
                for j in 0..N {
                    acc += g[(row, j)] * fr[r][j];
                }
                out[(row, k)] = acc;
            } else {
                out[(row, k)] = g[(k, row)];
            }
        }
    }
    *p = out + q;
    if let Some(phi) = phi {
        let phi0 = *phi;
        for (r, &i) in ROWS.iter().enumerate() {
            for c in 0..N {
                let mut acc = 0.0;
                for j in 0..N {
                    acc += fr[r][j] * phi0[(j, c)];
                }
                phi[(i, c)] = acc;
            }
        }
    }
    xn
}

fn bits<const N: usize>(m: &Matrix<N>) -> Vec<u64> {
    m.iter().map(|v| v.to_bits()).collect()
}

/// The reference prediction over dt: the core's substep loop with `reference_propagate`,
/// P symmetrised by ½(P + Pᵀ) after every substep, then the eigenvalue floor's fast path
/// by nalgebra's Cholesky (the arithmetic of the core before it was written out).
fn reference_advance(
    model: &BankModel,
    x0: &Vector<7>,
    p0: &Matrix<7>,
    dt: f64,
    cfg: &CoreConfig,
) -> Option<(Vector<7>, Matrix<7>, Matrix<7>)> {
    let (mut x, mut p, mut phi) = (*x0, *p0, Matrix::<7>::identity());
    let mut remaining = dt;
    let h_min = dt / cfg.max_substeps as f64;
    let mut n = 0usize;
    while remaining > 1e-15 {
        let lin = model.linearize(&x, &());
        let a = lin.stiffness.abs();
        let mut h = cfg.max_substep;
        if a > 0.0 && a.is_finite() {
            h = h.min(cfg.stiff_factor / a);
        }
        h = h.max(h_min).min(remaining);
        n += 1;
        if n >= cfg.max_substeps {
            h = remaining;
        }
        x = reference_propagate(model, &x, h, &lin.a, &lin.q_c, &mut p, Some(&mut phi));
        p = (p + p.transpose()) * 0.5;
        remaining -= h;
    }
    if !(x.iter().all(|v| v.is_finite()) && p.iter().all(|v| v.is_finite())) {
        return None;
    }
    let scales = model.scales();
    let inv = scales.map(|s| 1.0 / s);
    let ps = Matrix::<7>::from_fn(|i, j| inv[i] * p[(i, j)] * inv[j]);
    let mut shifted = (ps + ps.transpose()) * 0.5;
    for i in 0..7 {
        shifted[(i, i)] -= cfg.eig_floor;
    }
    let p1 = if shifted.cholesky().is_some() {
        (p + p.transpose()) * 0.5
    } else {
        floor_eigen(&p, &scales, cfg.eig_floor)
    };
    Some((x, p1, phi))
}

#[test]
fn bank_propagate_is_bit_identical_to_the_reference() {
    let mut rng = Rng::new(41);
    for case in 0..2000 {
        let model = bank_model(Surface::ALL[case % 4], &mut rng);
        let x = bank_state(&mut rng, case);
        let lin = model.linearize(&x, &());
        let h = (0.5 / lin.stiffness.max(1e-9)).min(2e-3) * (0.2 + 0.8 * rng.uniform());
        let p0 = random_spd::<7>(&mut rng);
        let p0 = (p0 + p0.transpose()) * 0.5;
        let phi0 = Matrix::<7>::identity() + random_sparse::<7>(&mut rng, &[0, 1, 5]) * 1e-3;
        let (mut p_ref, mut phi_ref) = (p0, phi0);
        let x_ref = reference_propagate(
            &model,
            &x,
            h,
            &lin.a,
            &lin.q_c,
            &mut p_ref,
            Some(&mut phi_ref),
        );
        let (mut p, mut phi) = (p0, phi0);
        let xn = model.propagate(&x, &(), h, &lin, &mut p, Some(&mut phi));
        assert_eq!(
            xn.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            x_ref.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            "case {case}: mean at {x}"
        );
        assert_eq!(
            bits(&p),
            bits(&p_ref),
            "case {case}: P at {x}\n{p}\n{p_ref}"
        );
        assert_eq!(bits(&phi), bits(&phi_ref), "case {case}: Φ at {x}");
    }
}

/// Whole predictions (`Ekf::predict`: substeps, symmetrisation, eigenvalue floor) equal the
/// reference arithmetic to the bit, over 10 ms intervals from states that visit every branch,
/// covariances from well conditioned to nearly singular (the floor's slow path).
#[test]
fn bank_prediction_is_bit_identical_to_the_reference() {
    let mut rng = Rng::new(43);
    let cfg = CoreConfig::default();
    for case in 0..600 {
        let model = bank_model(Surface::ALL[case % 4], &mut rng);
        let x = bank_state(&mut rng, case);
        let mut p0 = random_spd::<7>(&mut rng) * 10f64.powi(-((case % 9) as i32) * 2);
        if case % 11 == 0 {
            // Rank-deficient: the eigenvalue floor's slow path.
            for c in 0..7 {
                p0[(4, c)] = 0.0;
                p0[(c, 4)] = 0.0;
            }
        }
        let p0 = (p0 + p0.transpose()) * 0.5;
        let dt = [0.01, 0.0033, 0.02, 1e-4][case % 4];
        let mut ekf = Ekf::new(x, p0, cfg);
        let phi = ekf.predict(&model, &(), dt);
        match reference_advance(&model, &x, &p0, dt, &cfg) {
            Some((x_ref, p_ref, phi_ref)) => {
                assert_eq!(ekf.bad_predictions, 0, "case {case}");
                assert_eq!(
                    ekf.x.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                    x_ref.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                    "case {case}: mean at {x}"
                );
                assert_eq!(bits(&ekf.p), bits(&p_ref), "case {case}: P at {x}");
                assert_eq!(bits(&phi), bits(&phi_ref), "case {case}: Φ at {x}");
            }
            None => assert_eq!(ekf.bad_predictions, 1, "case {case}"),
        }
    }
}

/// The generic Van Loan series of a symmetric Q_c is exactly symmetric, so `discretize_q`
/// returns it without the final ½(Q + Qᵀ) (which would leave it bit for bit as it is).
#[test]
fn van_loan_series_is_exactly_symmetric() {
    let mut rng = Rng::new(47);
    for case in 0..300 {
        let a = random_sparse::<5>(&mut rng, &[0, 1, 2, 3][..1 + case % 4]);
        let qc = random_spd::<5>(&mut rng);
        let qc = (qc + qc.transpose()) * 0.5;
        let h = 1e-4 + 2e-3 * rng.uniform();
        let q = discretize_q(&a, &qc, h);
        assert_eq!(bits(&q), bits(&q.transpose()), "case {case}");
        assert!(close(&q, &dense_q(&a, &qc, h), 1e-12), "case {case}");
    }
}

/// `Ekf::update_scalar` equals the arithmetic it replaced to the bit: the Joseph form,
/// ½(P + Pᵀ), then `floor_eigen` (now symmetrised in place and floored without a second
/// symmetrisation), for wheel-speed, torque and acceleration rows, gated gains included and
/// covariances down to nearly singular (the floor's slow path).
#[test]
fn update_is_bit_identical_to_the_reference() {
    use canekf::ekf::MeasKind;
    use canekf::ekf::core::{joseph_expanded, symmetrize};
    let mut rng = Rng::new(53);
    let cfg = CoreConfig::default();
    let kinds = [MeasKind::WheelSpeed, MeasKind::BrakeTorque, MeasKind::Accel];
    for case in 0..900 {
        let model = bank_model(Surface::ALL[case % 4], &mut rng);
        let x = bank_state(&mut rng, case);
        let mut p0 = random_spd::<7>(&mut rng) * 10f64.powi(-((case % 9) as i32) * 2);
        if case % 11 == 0 {
            for c in 0..7 {
                p0[(2, c)] = 0.0;
                p0[(c, 2)] = 0.0;
            }
        }
        let p0 = (p0 + p0.transpose()) * 0.5;
        let (zhat, h) = model
            .observe(&x, kinds[case % 3])
            .expect("a bank measurement");
        let r: f64 = [0.04, 25.0, 0.01][case % 3];
        let z = zhat + r.sqrt() * rng.normal();
        let mut mask = Vector::<7>::repeat(1.0);
        if case % 2 == 0 {
            mask[3] = 0.0;
        }
        let mut ekf = Ekf::new(x, p0, cfg);
        let out = ekf.update_scalar(&model, z, zhat, &h, r, &mask);
        // The reference.
        let ph = p0 * h.transpose();
        let s = (h * ph)[(0, 0)] + r;
        let k = (ph / s).component_mul(&mask);
        let mut x_ref = x + k * (z - zhat);
        model.constrain(&mut x_ref);
        let p_ref = floor_eigen(
            &symmetrize(&joseph_expanded(&p0, &ph, s, &k)),
            &model.scales(),
            cfg.eig_floor,
        );
        assert!(out.accepted, "case {case}");
        assert_eq!(
            ekf.x.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            x_ref.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            "case {case}"
        );
        assert_eq!(bits(&ekf.p), bits(&p_ref), "case {case}");
    }
}
