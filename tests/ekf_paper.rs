//! The paper's 5-state filter (corrected): Jacobian, robustness, accuracy on a tiny plant.

mod ekf_common;

use canekf::ekf::core::{Matrix, Model, Vector};
use canekf::ekf::paper::{PaperConfig, PaperFilter, PaperModel};
use canekf::ekf::{Estimate, Estimator, MeasKind};
use canekf::surface::Surface;
use canekf::vehicle::Vehicle;
use ekf_common::{PlantCfg, simulate};

fn model(surface: Surface) -> PaperModel {
    PaperModel {
        r: 0.3,
        j: 1.0,
        curve: surface.burckhardt(),
        v_eps: 0.5,
        q: [0.25, 4e-4, 1e-10, 1e-10, 1e-6],
        m_scale: 350.0,
    }
}

#[test]
fn substep_jacobian_is_the_corrected_one_of_section_1_5() {
    // F must be the exact derivative of the substep map (consistent indices, chain rule
    // through the new ω_k, v_k): compare with central differences.
    let m = model(Surface::DryAsphalt);
    let h = 1e-3;
    for &(w, v, tb) in &[
        (75.0, 25.0, 1000.0),
        (60.0, 20.0, 1500.0),
        (9.0, 3.0, 800.0),
    ] {
        let lam = 1.0 - 0.3 * w / v;
        let x = Vector::<5>::from([w, v, lam, m.curve.mu(lam), 420.0]);
        let (_, f) = m.substep(&x, &tb, h);
        for c in 0..5 {
            let e = 1e-6 * x[c].abs().max(1e-3);
            let mut xp = x;
            let mut xm = x;
            xp[c] += e;
            xm[c] -= e;
            let (yp, _) = m.substep(&xp, &tb, h);
            let (ym, _) = m.substep(&xm, &tb, h);
            for r in 0..5 {
                let fd = (yp[r] - ym[r]) / (2.0 * e);
                assert!(
                    (fd - f[(r, c)]).abs() < 1e-5 * (1.0 + fd.abs()),
                    "F[{r}][{c}] = {} vs {fd} at ω={w} v={v}",
                    f[(r, c)]
                );
            }
        }
        // The paper prints F[2][*] = [−r/v, rω/v², 0, 0, 0] and F[3][*] with a(b e^{−bλ} − c)
        // in the λ column: the corrected rows have the μ and m chain-rule terms instead.
        assert!(f[(2, 3)].abs() > 1e-6 && f[(2, 4)].abs() > 1e-9);
        assert_eq!(f[(3, 2)], 0.0);
    }
}

fn check_finite(e: &Estimate) {
    for (name, v) in [
        ("t", e.t),
        ("omega", e.omega),
        ("v", e.v),
        ("slip", e.slip),
        ("mu", e.mu),
        ("mass", e.mass),
        ("omega_sd", e.omega_sd),
        ("v_sd", e.v_sd),
        ("slip_sd", e.slip_sd),
        ("mu_sd", e.mu_sd),
        ("mass_sd", e.mass_sd),
        ("nis", e.nis),
    ] {
        assert!(v.is_finite(), "{name} = {v} at t = {}", e.t);
    }
    assert!(e.slip.abs() <= 1.0 + 1e-9, "slip {}", e.slip);
    assert!(e.v >= 0.0 && e.omega >= 0.0);
}

fn check_cov(f: &PaperFilter) {
    let (_, p): (Vector<5>, Matrix<5>) = f.state().expect("initialised");
    assert!((p - p.transpose()).amax() <= 1e-9 * p.amax());
    let d = Matrix::<5>::from_diagonal(&Vector::<5>::from([1.0, 1.0, 0.01, 0.01, 350.0]));
    let di = d.try_inverse().unwrap();
    assert!((di * p * di).cholesky().is_some(), "P not PD: {p}");
}

#[test]
fn nan_free_from_30_mps_to_standstill_with_locked_wheel_and_10x_noise() {
    for (sd, open_tb, slip) in [
        (2.0, 3000.0, None), // open loop: locks the wheel, slides to a stop
        (0.2, 3000.0, None),
        (2.0, 0.0, Some(0.1)), // slip control with 10× the ω noise
        (2.0, 600.0, None),    // gentle, no lock, down to standstill
    ] {
        for surface in Surface::ALL {
            let cfg = PlantCfg {
                surface,
                v0: 30.0,
                target_slip: slip,
                open_tb,
                omega_sd: sd,
                after_stop: 1.0,
                duration: 40.0,
                ..PlantCfg::default()
            };
            let (meas, truth) = simulate(&cfg);
            let vehicle = Vehicle {
                mass_kg: 455.0,
                ..Vehicle::default()
            };
            let mut f = PaperFilter::new(
                &vehicle,
                surface,
                &PaperConfig {
                    omega_sd: sd,
                    ..PaperConfig::default()
                },
            );
            let mut n = 0;
            let mut last = None;
            for m in &meas {
                if let Some(e) = f.step(m) {
                    check_finite(&e);
                    check_cov(&f);
                    n += 1;
                    last = Some(e);
                }
            }
            assert_eq!(n, truth.len());
            let last = last.unwrap();
            if slip.is_none() {
                // Ended at standstill: the filter says so.
                assert!(truth.last().unwrap().v == 0.0);
                assert!(last.v < 0.5, "{surface} sd {sd}: v̂ = {}", last.v);
            }
        }
    }
}

#[test]
fn non_finite_and_out_of_order_input_is_ignored() {
    let mut f = PaperFilter::new(
        &Vehicle::default(),
        Surface::DryAsphalt,
        &PaperConfig::default(),
    );
    let mk = |t, kind, value| canekf::ekf::Measurement { t, kind, value };
    assert!(f.step(&mk(0.0, MeasKind::WheelSpeed, 80.0)).is_some());
    assert!(f.step(&mk(0.01, MeasKind::WheelSpeed, f64::NAN)).is_none());
    assert!(
        f.step(&mk(f64::INFINITY, MeasKind::BrakeTorque, 1.0))
            .is_none()
    );
    let e = f.step(&mk(0.005, MeasKind::WheelSpeed, 80.0)).unwrap();
    check_finite(&e);
    let e = f.step(&mk(100.0, MeasKind::WheelSpeed, 50.0)).unwrap();
    check_finite(&e);
    assert!(
        (e.v - 15.0).abs() < 1.0,
        "re-initialised after a gap: {}",
        e.v
    );
    assert_eq!(f.summary().rejected, 2);
}

/// Feed the plant's measurements; return (estimates, truth).
pub fn run_paper(
    cfg: &PlantCfg,
    mass_guess: f64,
    fcfg: &PaperConfig,
) -> (Vec<Estimate>, Vec<ekf_common::Truth>) {
    let (meas, truth) = simulate(cfg);
    let vehicle = Vehicle {
        mass_kg: mass_guess,
        ..Vehicle::default()
    };
    let mut f = PaperFilter::new(&vehicle, cfg.surface, fcfg);
    let est: Vec<Estimate> = meas.iter().filter_map(|m| f.step(m)).collect();
    (est, truth)
}

#[test]
fn mass_converges_on_the_tiny_plant_with_known_road() {
    for (surface, slip) in [
        (Surface::DryAsphalt, 0.1),
        (Surface::WetAsphalt, 0.08),
        (Surface::Cobblestone, 0.2),
        (Surface::Snow, 0.04),
    ] {
        for guess in [0.7, 1.3] {
            let cfg = PlantCfg {
                surface,
                target_slip: Some(slip),
                ..PlantCfg::default()
            };
            let (est, truth) = run_paper(&cfg, 350.0 * guess, &PaperConfig::default());
            let last = est.last().unwrap();
            let err = (last.mass - 350.0) / 350.0;
            eprintln!(
                "{surface} guess {guess}: m̂ = {:.2} ± {:.2} ({:+.2}%), v̂ {:.2} vs {:.2}, t {:.2}",
                last.mass,
                last.mass_sd,
                100.0 * err,
                last.v,
                truth.last().unwrap().v,
                last.t
            );
            assert!(
                err.abs() < 0.02,
                "{surface}: mass error {:.2}%",
                100.0 * err
            );
            // σ covers the error (3σ).
            assert!((last.mass - 350.0).abs() < 3.0 * last.mass_sd + 1.0);
        }
    }
}
