//! The quarter-car bank in everyday braking (issue #10): a pressure ramp then held, a ramp to
//! wheel lock, a deceleration request. Reduced Monte Carlo runs drawn as `canekf validate`
//! draws them (docs/ESTIMATOR.md, "Regimes and roads", has the 50-run figures).

mod bank_draws;
use bank_draws::{draw_bank, with_ax};

use canekf::sim::{SensorSpec, SimConfig};
use canekf::surface::Surface;
use canekf::validation::{Braking, Metrics, RunResult, evaluate, run_one};
use canekf::vehicle::Vehicle;

/// `n` protocol runs per surface (the validate draws: mass guess ±30 %, friction scale
/// 0.9–1.1) with `braking` and `sensors`.
fn runs(braking: Braking, sensors: &[SensorSpec], n: u64) -> Vec<(Surface, Vec<RunResult>)> {
    let vehicle = Vehicle::default();
    let mut rng = canekf::sim::rng::Rng::new(1);
    Surface::ALL
        .iter()
        .map(|&s| {
            let results = (0..n)
                .map(|_| {
                    let mut spec = draw_bank(&mut rng, s, &vehicle, sensors);
                    spec.braking = braking;
                    run_one(&spec, &vehicle).expect("valid run")
                })
                .collect();
            (s, results)
        })
        .collect()
}

fn metrics(s: Surface, results: &[RunResult]) -> Metrics {
    let m = evaluate(results);
    eprintln!("{s}: {m:?}");
    m
}

#[test]
fn ramp_hold_with_ax_weighs_the_car_within_two_percent() {
    for (s, results) in runs(Braking::RampHold, &with_ax(), 3) {
        let m = metrics(s, &results);
        assert_eq!(m.nan_runs, 0, "{s}");
        // Target ≤ 2 % (measured 0.06–0.35 % RMSE over 50 runs; 49–63 % before the torque
        // state was made to follow the measured torque).
        assert!(m.mass_rmse_pct[3] <= 2.0, "{s}: mass {:?}", m.mass_rmse_pct);
        assert_eq!(m.silent_failures, 0, "{s}");
        // The most probable class's torque follows the measured torque to the end of the
        // hold (it had fallen 110 N·m behind a 209 N·m hold).
        for r in &results {
            let (err, sd) = r.rows.last().and_then(|row| row.torque).expect("a torque");
            assert!(err.abs() <= 20.0, "{s}: torque error {err} ± {sd} N·m");
        }
    }
}

#[test]
fn a_locked_wheel_does_not_move_the_mass_learnt_in_the_ramp() {
    for (s, results) in runs(Braking::Lock, &with_ax(), 3) {
        let m = metrics(s, &results);
        assert_eq!(m.nan_runs, 0, "{s}");
        assert_eq!(m.locked_runs, results.len(), "{s}: every run locks");
        // Learnt in the ramp before the lock, within 2 % ...
        assert!(m.mass_rmse_pct[3] <= 2.0, "{s}: mass {:?}", m.mass_rmse_pct);
        // ... and not moved while the wheel is locked (it moved 27–91 % before).
        let moved = m.mass_move_locked_pct.expect("locked runs");
        assert!(moved <= 0.1, "{s}: mass moved {moved} % after the lock");
    }
}

#[test]
fn a_lock_on_a_road_no_class_fits_weighs_the_car_by_the_force_balance() {
    use canekf::surface::CoefficientSet;
    // A ramp to lock on roads whose curve is no Table 1 class: Magic Formula snow (peak 0.30
    // at slip 0.37 against Table 1's 0.19 at 0.06) and cobblestone 30 % of the way toward
    // dry. The bank learnt the mass and speed along the wrong curves (50-run mass / v RMSE
    // 34.87 % / 2.110 m/s and 2.19 % / 0.854 m/s before); the curve-free force balance of
    // the ramp (`Bank::force_balance`) now replaces them where the curves stop fitting.
    for (surface, set, toward) in [
        (Surface::Snow, CoefficientSet::MagicFormula, None),
        (
            Surface::Cobblestone,
            CoefficientSet::Table1,
            Some((Surface::DryAsphalt, 0.3)),
        ),
    ] {
        let vehicle = Vehicle::default();
        let mut rng = canekf::sim::rng::Rng::new(1);
        let results: Vec<RunResult> = (0..4)
            .map(|_| {
                let mut spec = draw_bank(&mut rng, surface, &vehicle, &with_ax());
                spec.braking = Braking::Lock;
                spec.coefficients = set;
                spec.toward = toward;
                run_one(&spec, &vehicle).expect("valid run")
            })
            .collect();
        let m = metrics(surface, &results);
        assert_eq!(m.nan_runs, 0, "{surface} {set:?}");
        assert_eq!(m.locked_runs, results.len(), "{surface}: every run locks");
        assert!(
            m.mass_rmse_pct[3] <= 2.0,
            "{surface} {set:?} {toward:?}: mass {:?}",
            m.mass_rmse_pct
        );
        assert!(
            m.v_rmse <= 0.1,
            "{surface} {set:?} {toward:?}: v {}",
            m.v_rmse
        );
        let moved = m.mass_move_locked_pct.expect("locked runs");
        assert!(
            moved <= 0.1,
            "{surface}: mass moved {moved} % after the lock"
        );
        assert!(m.mass_cover_3sigma >= 0.75, "{surface}: {m:?}");
    }
}

#[test]
fn gentle_braking_claims_no_wrong_road_class() {
    // Far below every curve's peak the wheel cannot tell the classes apart: a class claimed
    // at p ≥ 0.9 there must still be right (ramp-hold claimed a wrong class in 4–22 % of
    // runs before, precision 0–0.2).
    for (braking, sensors) in [
        (Braking::RampHold, SimConfig::default_sensors()),
        (Braking::Decel, SimConfig::default_sensors()),
        (Braking::Decel, with_ax()),
    ] {
        for (s, results) in runs(braking, &sensors, 4) {
            let m = metrics(s, &results);
            assert_eq!(m.nan_runs, 0, "{braking:?} {s}");
            if let Some(p) = m.class_claim_precision {
                assert!(p >= 0.99, "{braking:?} {s}: claim precision {p}");
            }
            assert!(
                m.mass_rmse_pct[3] <= 2.0,
                "{braking:?} {s}: {:?}",
                m.mass_rmse_pct
            );
        }
    }
}

/// The first `n` protocol runs on `surface` alone (as `canekf validate --surface S` draws
/// them), slip-controlled, on the road `coefficients` / `toward` gives.
fn slip_runs_on(
    surface: Surface,
    coefficients: canekf::surface::CoefficientSet,
    toward: Option<(Surface, f64)>,
    sensors: &[SensorSpec],
    n: usize,
) -> Vec<RunResult> {
    let vehicle = Vehicle::default();
    let mut rng = canekf::sim::rng::Rng::new(1);
    (0..n)
        .map(|_| {
            let mut spec = draw_bank(&mut rng, surface, &vehicle, sensors);
            spec.coefficients = coefficients;
            spec.toward = toward;
            run_one(&spec, &vehicle).expect("valid run")
        })
        .collect()
}

#[test]
fn a_class_that_stops_fitting_is_not_claimed() {
    use canekf::surface::CoefficientSet;
    // Snow from another published set (Magic Formula fits: peak 0.30 at slip 0.37, against
    // Table 1's 0.19 at 0.06): runs 6, 13 and 14 of `canekf validate --surface snow
    // --coefficients magic-formula` ended "cobblestone, p ≥ 0.96" — snow was identified near
    // its peak early in the stop, then cobblestone (scale 0.43–0.48) became the most
    // probable class and inherited the claim. A dry road 30 % of the way toward cobblestone:
    // runs 5 and 16 ended "cobblestone" at scale 1.9 after dry (scale 1.02) was identified.
    for (surface, set, toward, sensors) in [
        (
            Surface::Snow,
            CoefficientSet::MagicFormula,
            None,
            SimConfig::default_sensors(),
        ),
        (
            Surface::DryAsphalt,
            CoefficientSet::Table1,
            Some((Surface::Cobblestone, 0.3)),
            with_ax(),
        ),
    ] {
        let results = slip_runs_on(surface, set, toward, &sensors, 17);
        let m = metrics(surface, &results);
        if let Some(p) = m.class_claim_precision {
            assert_eq!(p, 1.0, "{surface} {set:?} {toward:?}: claim precision {p}");
        }
    }
}

/// The protocol runs among the first `n` draws on `surface` (as `canekf validate --surface S`
/// draws them) whose friction scale lies in `scales`, slip-controlled on the road `toward`
/// gives (Table 1 coefficients).
fn slip_runs_scaled(
    surface: Surface,
    toward: Option<(Surface, f64)>,
    sensors: &[SensorSpec],
    n: usize,
    scales: std::ops::RangeInclusive<f64>,
) -> Vec<RunResult> {
    let vehicle = Vehicle::default();
    let mut rng = canekf::sim::rng::Rng::new(1);
    (0..n)
        .map(|_| draw_bank(&mut rng, surface, &vehicle, sensors))
        .filter(|spec| scales.contains(&spec.friction_scale))
        .map(|mut spec| {
            spec.toward = Some(toward).flatten();
            run_one(&spec, &vehicle).expect("valid run")
        })
        .collect()
}

#[test]
fn a_road_between_wet_and_dry_is_not_claimed_dry_with_ax() {
    // A wet road 30 % of the way toward dry at friction scale 1.06–1.10 fits Table 1 dry at
    // scale ≈ 0.89 at the slip controller's operating point (λ 0.08) as well as wet at
    // ≈ 1.21: `canekf validate --surface wet-asphalt --between dry-asphalt:0.3 --sensors
    // wheel-speeds,brake,accel` claimed dry in 5 of its 31 claims (precision 0.84), all at
    // these scales. What separates them is the curve's shape below the operating point (the
    // local slope dμ/dλ: 2.3 for the road, 3.6 for dry at 0.89), which rule (ix) weighs in
    // the a_x samples: 1 wrong claim of 27 is left (0.96). Here, 14 draws: dry claimed in 5
    // without rule (ix) (measured with `SHAPE_MARGIN` = −∞), 0–1 with it. The counterpart,
    // Table 1 dry at scale 0.90–0.92 (where wet fits at ≈ 1.25), must still be claimed dry.
    let sensors = with_ax();
    let between = slip_runs_scaled(
        Surface::WetAsphalt,
        Some((Surface::DryAsphalt, 0.3)),
        &sensors,
        50,
        1.06..=1.10,
    );
    assert!(between.len() >= 5, "{} between runs", between.len());
    let wrong = between
        .iter()
        .filter(|r| {
            r.rows
                .last()
                .and_then(|row| canekf::validation::metrics::claimed(&row.est))
                == Some(Surface::DryAsphalt)
        })
        .count();
    assert!(
        wrong <= 1,
        "dry claimed in {wrong} of {} runs",
        between.len()
    );
    let dry = slip_runs_scaled(Surface::DryAsphalt, None, &sensors, 50, 0.90..=0.92);
    assert!(dry.len() >= 3, "{} dry runs", dry.len());
    let m = metrics(Surface::DryAsphalt, &dry);
    assert_eq!(m.class_claimed, 1.0, "Table 1 dry claims {m:?}");
    assert_eq!(m.class_claim_precision, Some(1.0));
}
