//! The whole-car filter (`src/ekf/car.rs`) on the two-axle car simulator, drawn as
//! `canekf validate --vehicle car` draws its runs (mass guess ±30 %, grade ±6 %, friction
//! scale 0.9–1.1), on a modest run count: issue #10's whole-car targets.

mod bank_draws;
use bank_draws::draw_bank;

use canekf::sim::rng::Rng;
use canekf::sim::{SensorKind, SensorSpec};
use canekf::surface::Surface;
use canekf::validation::car::{CarFilters, CarPlant};
use canekf::validation::{
    Braking, Metrics, PEDAL_TRANSFER_RANGE, RunResult, RunSpec, evaluate, run_with,
};
use canekf::vehicle::{CarVehicle, Vehicle};

fn sensors(accel: bool) -> Vec<SensorSpec> {
    let mut k = vec![SensorKind::WheelSpeeds, SensorKind::Brake];
    if accel {
        k.push(SensorKind::Accel);
    }
    k.into_iter().map(SensorSpec::default_for).collect()
}

fn runs(surface: Surface, braking: Braking, accel: bool, n: usize) -> Vec<RunResult> {
    runs_with(surface, braking, accel, n, PEDAL_TRANSFER_RANGE)
}

/// As [`runs`], with the pedal transfer's coast drawn from `pedal_transfer` (s).
fn runs_with(
    surface: Surface,
    braking: Braking,
    accel: bool,
    n: usize,
    pedal_transfer: (f64, f64),
) -> Vec<RunResult> {
    let c = CarVehicle::default();
    let vehicle = Vehicle {
        mass_kg: c.mass_kg,
        ..Vehicle::default()
    };
    let plant = CarPlant::new(c.sim_params());
    let filters = CarFilters::new(&c);
    let mut rng = Rng::new(1);
    let s = sensors(accel);
    (0..n)
        .map(|_| {
            let spec = RunSpec {
                braking,
                pedal_transfer,
                ..draw_bank(&mut rng, surface, &vehicle, &s)
            };
            run_with(&plant, &filters, &spec).expect("a run")
        })
        .collect()
}

/// End-of-run mass errors (%) of the runs whose summary says the mass was observable.
fn observable_errors(rs: &[RunResult]) -> Vec<f64> {
    rs.iter()
        .filter(|r| r.summary.mass_observable)
        .map(|r| 100.0 * (r.rows.last().unwrap().est.mass / r.spec.mass_true - 1.0))
        .collect()
}

fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
}

fn show(name: &str, m: &Metrics, obs: &[f64]) {
    println!(
        "FIGURE {name}: mass@end RMSE {:.2} % (observable runs {}: {:.2} %), 3σ cover {:.2}, \
         v RMSE {:.3} m/s, μ RMSE {:.4}, nan {}, locked {} moved {:?} %",
        m.mass_rmse_pct[3],
        obs.len(),
        rms(obs),
        m.mass_cover_3sigma,
        m.v_rmse,
        m.mu_rmse,
        m.nan_runs,
        m.locked_runs,
        m.mass_move_locked_pct
    );
}

#[test]
fn decel_with_ax_learns_the_mass_and_speed_without_bias() {
    // Before: the regression on the noisy brake torque pulled the mass up (49–119 % RMSE).
    let rs = runs(Surface::DryAsphalt, Braking::Decel, true, 20);
    let m = evaluate(&rs);
    let obs = observable_errors(&rs);
    show("decel dry + a_x", &m, &obs);
    assert!(obs.len() >= 15, "{} observable runs", obs.len());
    assert!(rms(&obs) <= 3.0, "observable mass RMSE {:.2} %", rms(&obs));
    // A run whose brake barely works (uphill, 1 m/s²) keeps its prior, honestly.
    assert!(m.mass_cover_3sigma >= 0.95, "{m:?}");
    assert!(m.v_rmse <= 0.1, "v RMSE {}", m.v_rmse);
    assert!(m.mu_rmse <= 0.02, "μ RMSE {}", m.mu_rmse);
    assert_eq!(m.nan_runs, 0);
    assert!(
        rs.iter()
            .all(|r| r.rows.iter().all(|x| x.est.surface.is_none()))
    );
}

#[test]
fn decel_without_ax_keeps_an_honest_band() {
    let rs = runs(Surface::WetAsphalt, Braking::Decel, false, 20);
    let m = evaluate(&rs);
    show("decel wet, no a_x", &m, &observable_errors(&rs));
    assert!(m.mass_cover_3sigma >= 0.95, "{m:?}");
    assert!(m.mu_rmse <= 0.05, "μ RMSE {}", m.mu_rmse);
    assert_eq!(m.nan_runs, 0);
}

#[test]
fn lock_closes_the_mass_and_keeps_the_speed_from_ax() {
    let rs = runs(Surface::DryAsphalt, Braking::Lock, true, 12);
    let m = evaluate(&rs);
    show("lock dry + a_x", &m, &observable_errors(&rs));
    assert_eq!(m.locked_runs, rs.len(), "every run locks");
    // A locked wheel carries no mass information: the estimate must not move after it.
    let moved = m.mass_move_locked_pct.expect("locked runs");
    assert!(moved <= 0.5, "mass moved {moved:.2} % after the lock");
    assert!(m.mass_rmse_pct[3] <= 6.0, "{:?}", m.mass_rmse_pct);
    assert_eq!(m.nan_runs, 0);
    // Was 5.6 m/s, then 1.13 (50 runs): the wheels sliding into the lock pulled v down;
    // past the tyre's peak they now only bound v from below (0.36 m/s in 50 runs).
    assert!(m.v_rmse <= 0.6, "v RMSE {}", m.v_rmse);
}

#[test]
fn long_hold_on_snow_does_not_diverge() {
    // Before: 30 s holds on snow ended at 2–17 times the mass.
    let rs = runs(Surface::Snow, Braking::RampHold, true, 12);
    let m = evaluate(&rs);
    show("ramp-hold snow + a_x", &m, &observable_errors(&rs));
    assert!(m.mass_rmse_pct[3] <= 30.0, "{:?}", m.mass_rmse_pct);
    assert!(m.mass_cover_3sigma >= 0.9, "{m:?}");
    assert!(m.v_rmse <= 0.1, "v RMSE {}", m.v_rmse);
    assert_eq!(m.nan_runs, 0);
}

/// The `k`-th run of the seed-1 protocol (`canekf validate --runs 50 --seed 1`) on `surface`,
/// drawn without simulating the ones before it.
fn protocol_run(surface: Surface, braking: Braking, k: usize) -> RunSpec {
    let c = CarVehicle::default();
    let vehicle = Vehicle {
        mass_kg: c.mass_kg,
        ..Vehicle::default()
    };
    let s = sensors(true);
    let mut rng = Rng::new(1);
    let mut spec = None;
    for _ in 0..=k {
        spec = Some(draw_bank(&mut rng, surface, &vehicle, &s));
    }
    RunSpec {
        braking,
        ..spec.expect("k + 1 draws")
    }
}

#[test]
fn a_gentle_hold_at_the_brake_threshold_does_not_drive_the_mass_away() {
    // Runs 39 and 49 of the seed-1 ramp-hold snow protocol hold ≈ 150 N·m for 30 s, with
    // the torque signal's noise (23 N·m) crossing the 100 N·m braking threshold: each
    // crossing restarted the braking event and re-opened the offset c, and the hold then
    // read as a force step. They ended at +58.7 % and +455 % of the mass (σ as wide); a
    // steady hold carries no mass information, so the mass must stay near its prior.
    let c = CarVehicle::default();
    let plant = CarPlant::new(c.sim_params());
    let filters = CarFilters::new(&c);
    for k in [39, 49] {
        let spec = protocol_run(Surface::Snow, Braking::RampHold, k);
        let r = run_with(&plant, &filters, &spec).expect("a run");
        let last = r.rows.last().unwrap().est;
        let err = 100.0 * (last.mass / spec.mass_true - 1.0);
        let guess = 100.0 * (spec.mass_guess / spec.mass_true - 1.0);
        println!(
            "FIGURE ramp-hold snow run {k}: guess {guess:+.1} %, end {err:+.2} % ± {:.1} %",
            100.0 * last.mass_sd / spec.mass_true
        );
        assert!(err.abs() <= 35.0, "run {k}: mass {err:+.1} %");
        assert!(
            last.mass_sd <= 1.5 * spec.mass_prior_sd,
            "run {k}: σ {:.0} kg against the prior's {:.0}",
            last.mass_sd,
            spec.mass_prior_sd
        );
        assert!((last.mass - spec.mass_true).abs() <= 3.0 * last.mass_sd);
    }
}

#[test]
fn decel_on_soft_tyres_keeps_the_speed() {
    // Cobblestone (peak slip 40 %: κ ≈ 0.12–0.17 against the prior's 0.04) and snow (near its
    // peak in decel: the slip per μ grows to 0.2). The offset e (grade + bias) has only the
    // 0.2 s of free rolling before the brake, and a drive-to-brake transition on a slipping
    // driven axle tilted it; frozen while braking, it let v̂ drift 0.2–0.4 m/s below the truth
    // (10 runs each: 0.153 and 0.178 m/s). The wheels now also correct e while braking.
    for (surface, n) in [(Surface::Cobblestone, 10), (Surface::Snow, 10)] {
        let rs = runs(surface, Braking::Decel, true, n);
        let m = evaluate(&rs);
        show(
            &format!("decel {surface} + a_x"),
            &m,
            &observable_errors(&rs),
        );
        assert!(m.v_rmse <= 0.1, "{surface}: v RMSE {}", m.v_rmse);
        assert!(m.mass_cover_3sigma >= 0.95, "{surface}: {m:?}");
        assert!(m.mu_rmse <= 0.02, "{surface}: μ RMSE {}", m.mu_rmse);
        assert_eq!(m.nan_runs, 0);
        // The harness's observable-only figure agrees with the test's own split.
        let obs = observable_errors(&rs);
        assert_eq!(m.mass_observable_runs, obs.len());
        if let Some(x) = m.mass_rmse_observable_pct {
            assert!((x - rms(&obs)).abs() < 1e-9, "{x} against {}", rms(&obs));
        }
    }
}

/// Mean of the values.
fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

#[test]
fn a_brake_from_a_coast_gives_the_mass_on_snow() {
    // A driver lifts off 0.3–0.8 s before the brake: the drive force leaves then, c learns
    // the coast, and the hold's force step carries the mass. Cruising straight into the
    // brake (the drive leaving at the onset) the step carries none, c is re-opened, and the
    // runs keep their prior (session 8: 47–50 of 50 "not observable", 13.4 %).
    let coast = runs(Surface::Snow, Braking::RampHold, true, 12);
    let m = evaluate(&coast);
    let obs = observable_errors(&coast);
    show("ramp-hold snow + a_x, from a coast", &m, &obs);
    assert!(obs.len() >= 4, "{} observable runs", obs.len());
    assert!(rms(&obs) <= 6.0, "observable mass RMSE {:.2} %", rms(&obs));
    assert!(m.mass_rmse_pct[3] <= 8.0, "{:?}", m.mass_rmse_pct);
    assert!(m.mass_cover_3sigma >= 0.9, "{m:?}");
    assert_eq!(m.nan_runs, 0);
    let cruise = runs_with(Surface::Snow, Braking::RampHold, true, 12, (0.0, 0.0));
    let mc = evaluate(&cruise);
    show(
        "ramp-hold snow + a_x, cruise into the brake",
        &mc,
        &observable_errors(&cruise),
    );
    assert!(
        observable_errors(&cruise).len() <= 2,
        "the drive leaving at the onset must not read as mass"
    );
    assert!(mc.mass_cover_3sigma >= 0.9, "{mc:?}");
}

#[test]
fn soft_tyres_spin_down_without_biasing_the_mass() {
    // On cobblestone (slip 2–4 % at 0.2–0.3 g) the slip's growth in the brake ramp takes
    // 50–120 N of the brake torque into the wheels' spin-down; with the wheels' inertia at
    // the body's deceleration the observable runs came out 2.7 % low (dry 0.7 %, 50 runs).
    // The inertia term now follows the wheels' own speed.
    let dry = observable_errors(&runs(Surface::DryAsphalt, Braking::Decel, true, 20));
    let cob = observable_errors(&runs(Surface::Cobblestone, Braking::Decel, true, 20));
    println!(
        "FIGURE decel + a_x, observable runs: dry mean {:+.2} % ({}), cobblestone mean {:+.2} % ({})",
        mean(&dry),
        dry.len(),
        mean(&cob),
        cob.len()
    );
    assert!(dry.len() >= 15 && cob.len() >= 15);
    assert!(
        mean(&cob).abs() <= 1.5,
        "cobblestone mean {:+.2} %",
        mean(&cob)
    );
    assert!(
        (mean(&cob) - mean(&dry)).abs() <= 1.0,
        "cobblestone {:+.2} % against dry {:+.2} %",
        mean(&cob),
        mean(&dry)
    );
    assert!(
        rms(&cob) <= 3.0,
        "cobblestone observable RMSE {:.2} %",
        rms(&cob)
    );
}

#[test]
fn a_lift_off_on_a_soft_tyre_does_not_tilt_the_grade() {
    // Runs 3 and 6 of the seed-1 lock cobblestone protocol climb ≈ 5 %: the driven wheels
    // slip 2–3 % under the drive force (κ·μ's model says 0.3 %), and at the lift-off they
    // step down by ≈ 0.6 m/s while a_x does not. Read as a deceleration, the step tilted
    // the offset e (grade + bias) to 1.36 m/s² against the truth's 0.48, and e at the brake
    // onset was still 0.25–0.33 m/s² high: the speed dead-reckoned through the lock fell
    // 0.26–0.36 m/s below the truth within a second. e is now held while c moves.
    let c = CarVehicle::default();
    let plant = CarPlant::new(c.sim_params());
    let filters = CarFilters::new(&c);
    let rs: Vec<RunResult> = [3, 6]
        .iter()
        .map(|&k| {
            let spec = protocol_run(Surface::Cobblestone, Braking::Lock, k);
            run_with(&plant, &filters, &spec).expect("a run")
        })
        .collect();
    for r in &rs {
        // The locked slide (every wheel stopped, the car above 3 m/s): v from a_x − e alone.
        let slide: Vec<f64> = r
            .rows
            .iter()
            .filter(|x| x.truth.omega == 0.0 && x.truth.v > 3.0)
            .map(|x| x.est.v - x.truth.v)
            .collect();
        let worst = slide.iter().fold(0.0_f64, |a, x| a.max(x.abs()));
        println!(
            "FIGURE lock cobblestone uphill: slide {} rows, v error max {worst:.3} m/s",
            slide.len()
        );
        assert!(slide.len() > 50, "{} locked rows", slide.len());
        assert!(worst <= 0.2, "v error in the slide up to {worst:.3} m/s");
    }
}
