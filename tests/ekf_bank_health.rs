//! Health honest (issue #10): the quarter-car bank must not end a run confident and wrong.
//! Replays the runs of `canekf validate --runs 50 --seed 1 --braking decel|ramp-hold
//! [--sensors wheel-speeds,brake,accel]` that ended with the mass outside its 3σ band while
//! the health column said "ok" before the torque-rate change detection
//! (`Bank::torque_manoeuvre`, docs/ESTIMATOR.md "Consistency"): the torque state ran on past
//! the knee of a ramp at σ ≈ 1 N·m, 20–30 N·m off, and the speed and mass took the error.

mod bank_draws;
use bank_draws::{draw_bank, with_ax};

use canekf::sim::{SensorSpec, SimConfig};
use canekf::surface::Surface;
use canekf::validation::{Braking, RunResult, RunSpec, run_one};
use canekf::vehicle::Vehicle;

/// Runs per surface in one `canekf validate --runs 50` call (the draws follow each other).
const RUNS: usize = 50;

/// Run `index` (0-based) of `surface` as `canekf validate --runs 50 --seed 1` draws it
/// (every surface in `Surface::ALL` order, 50 draws each).
fn validate_run(
    surface: Surface,
    index: usize,
    braking: Braking,
    sensors: &[SensorSpec],
) -> RunSpec {
    let vehicle = Vehicle::default();
    let mut rng = canekf::sim::rng::Rng::new(1);
    let k = Surface::ALL
        .iter()
        .position(|s| *s == surface)
        .expect("a class");
    let mut spec = None;
    for _ in 0..=(k * RUNS + index) {
        spec = Some(draw_bank(&mut rng, surface, &vehicle, sensors));
    }
    let mut spec = spec.expect("drawn");
    spec.braking = braking;
    spec
}

/// (run, |e_m|/σ at the end, health at the end, mean (T̂_b − T_b)²/σ_T² after onset).
fn replay(
    surface: Surface,
    index: usize,
    braking: Braking,
    sensors: &[SensorSpec],
) -> (RunResult, f64, bool, f64) {
    let spec = validate_run(surface, index, braking, sensors);
    let r = run_one(&spec, &Vehicle::default()).expect("valid run");
    let last = r.rows.last().expect("rows");
    let z = (last.est.mass - spec.mass_true).abs() / last.est.mass_sd;
    let t2: Vec<f64> = r
        .rows
        .iter()
        .filter(|row| row.est.t >= r.onset)
        .filter_map(|row| row.torque)
        .filter(|(_, sd)| *sd > 0.0)
        .map(|(e, sd)| (e / sd).powi(2))
        .collect();
    let t2 = t2.iter().sum::<f64>() / t2.len().max(1) as f64;
    let healthy = last.est.healthy;
    (r, z, healthy, t2)
}

#[test]
fn runs_that_ended_confident_and_wrong_are_covered_or_flagged() {
    // (surface, run index, braking, with a_x): every one ended |e_m| > 3σ with health "ok"
    // before (z 3.0–5.3); the torque state's mean e²/σ² over the stop was 17–67 in the seven
    // with a_x (the two without were not traced).
    let cases = [
        (Surface::DryAsphalt, 25, Braking::Decel, true),
        (Surface::WetAsphalt, 35, Braking::Decel, true),
        (Surface::Cobblestone, 9, Braking::Decel, true),
        (Surface::Cobblestone, 26, Braking::Decel, true),
        (Surface::Snow, 27, Braking::Decel, true),
        (Surface::WetAsphalt, 23, Braking::Decel, false),
        (Surface::WetAsphalt, 39, Braking::Decel, false),
        (Surface::WetAsphalt, 32, Braking::RampHold, true),
        (Surface::Cobblestone, 2, Braking::RampHold, true),
    ];
    for (surface, index, braking, ax) in cases {
        let sensors = if ax {
            with_ax()
        } else {
            SimConfig::default_sensors()
        };
        let (r, z, healthy, t2) = replay(surface, index, braking, &sensors);
        eprintln!(
            "{surface} run {index} (seed {}) {braking:?} a_x {ax}: |e_m|/σ {z:.2}, healthy \
             {healthy}, torque e²/σ² {t2:.2}, {} rows",
            r.spec.seed,
            r.rows.len()
        );
        assert!(
            z <= 3.0 || !healthy,
            "{surface} run {index} {braking:?} a_x {ax}: mass {z:.2}σ off with health ok"
        );
        // The torque state's σ covers its error (mean e²/σ² 1 for a consistent filter; 1.4–3.0
        // measured here, 17–67 before).
        assert!(
            t2 <= 4.0,
            "{surface} run {index} {braking:?} a_x {ax}: torque e²/σ² {t2:.2}"
        );
    }
}

/// The first `n` runs of the seed-1 protocol on `surface` with `sensors`, each changed by
/// `change`.
fn protocol(
    surface: Surface,
    sensors: &[SensorSpec],
    n: usize,
    change: impl Fn(&mut RunSpec),
) -> Vec<RunSpec> {
    let vehicle = Vehicle::default();
    let mut rng = canekf::sim::rng::Rng::new(1);
    (0..n)
        .map(|_| {
            let mut spec = draw_bank(&mut rng, surface, &vehicle, sensors);
            change(&mut spec);
            spec
        })
        .collect()
}

/// The last estimate of a run.
fn end(spec: &RunSpec) -> canekf::ekf::Estimate {
    let r = run_one(spec, &Vehicle::default()).expect("valid run");
    r.rows.last().expect("rows").est
}

/// A ramp to lock on the Magic Formula dry road (no Table 1 class).
fn lock_magic_formula(spec: &mut RunSpec) {
    spec.braking = Braking::Lock;
    spec.coefficients = canekf::surface::CoefficientSet::MagicFormula;
}

#[test]
fn a_mass_that_jumps_between_hypotheses_is_not_reported_converged() {
    // A ramp to lock without a_x on the Magic Formula dry road (no Table 1 class): past the
    // peak the class probability passes in a sample or two from dry (≈ 345 ± 2 kg, truth
    // 350) to cobblestone (≈ 1000 kg), the wheel locks and the NIS is small again. Before the
    // jump rule every one of the 50 runs of `canekf validate --runs 50 --seed 1 --braking
    // lock --coefficients magic-formula --surface dry-asphalt` ended 300 % off, beyond 3σ,
    // with health "ok" (docs/ESTIMATOR.md, "Health").
    let specs = protocol(
        Surface::DryAsphalt,
        &SimConfig::default_sensors(),
        4,
        lock_magic_formula,
    );
    let (mut over, mut silent) = (0, 0);
    for (index, spec) in specs.iter().enumerate() {
        let last = end(spec);
        let z = (last.mass - spec.mass_true).abs() / last.mass_sd;
        eprintln!(
            "run {index}: mass {:.1} ± {:.1} (truth {:.1}), healthy {}",
            last.mass, last.mass_sd, spec.mass_true, last.healthy
        );
        assert!(last.mass.is_finite(), "run {index}");
        if z > 3.0 {
            over += 1;
            silent += last.healthy as usize;
        }
    }
    // Still wrong (the data without a_x cannot tell), but not confident.
    assert!(
        over >= 2,
        "the runs no longer end wrong: rewrite this test ({over})"
    );
    assert!(
        silent < over,
        "{silent} of {over} runs wrong with health ok"
    );
}

#[test]
fn a_jump_during_the_outliers_of_a_lock_is_not_reported_converged() {
    // Runs 4 and 27 of the same protocol (lock, no a_x, Magic Formula dry): the class passes
    // from dry (≈ 343 ± 1 kg) to cobblestone (≈ 1000 ± 20 kg) in the samples where the wheel
    // goes past the peak, whose NIS is 7–660, i.e. inside the 0.5 s after an outlier in which
    // the jump rule is off (a stuck sensor's outliers move the mass too, and it recovers).
    // They ended 190 % off with health "ok", 18 of the 50 runs like them. A jump across that
    // quiet period, to another class, in a stop whose wheel locked, now flags the stop.
    let specs = protocol(
        Surface::DryAsphalt,
        &SimConfig::default_sensors(),
        28,
        lock_magic_formula,
    );
    for index in [4, 27] {
        let spec = &specs[index];
        let last = end(spec);
        let z = (last.mass - spec.mass_true).abs() / last.mass_sd;
        eprintln!(
            "FIGURE lock MF dry no a_x, run {index}: mass {:.1} ± {:.1} (truth {:.1}), healthy {}",
            last.mass, last.mass_sd, spec.mass_true, last.healthy
        );
        assert!(z > 3.0, "run {index} is no longer wrong: rewrite this test");
        assert!(!last.healthy, "run {index}: {z:.1}σ off with health ok");
    }
}

#[test]
fn without_ax_an_unidentified_curve_widens_the_mass_band() {
    // Without a_x the mass follows from the tyre curve. In a ramp to lock on a road 30 % of
    // the way from dry to wet (`canekf validate --braking lock --sensors wheel-speeds,brake
    // --between wet-asphalt:0.3 --surface dry-asphalt`) the dry curve fits at scale ≈ 0.9
    // and ends 3–4 % heavy at σ ≈ 0.4 %: 47 of 50 runs beyond 3σ with health "ok". No class
    // is identified there, so the reported σ now has a curve-shape term (2 % of the mass).
    let sensors = SimConfig::default_sensors();
    let n = 10;
    let specs = protocol(Surface::DryAsphalt, &sensors, n, |spec| {
        spec.braking = Braking::Lock;
        spec.toward = Some((Surface::WetAsphalt, 0.3));
    });
    let mut covered = 0;
    for (index, spec) in specs.iter().enumerate() {
        let last = end(spec);
        let err = (last.mass - spec.mass_true).abs();
        eprintln!(
            "FIGURE lock dry →wet 0.3, no a_x, run {index}: mass {:.1} ± {:.1} (truth {:.1})",
            last.mass, last.mass_sd, spec.mass_true
        );
        assert!(last.surface.is_none());
        assert!(
            last.mass_sd >= 0.02 * last.mass,
            "run {index}: σ {}",
            last.mass_sd
        );
        covered += (err <= 3.0 * last.mass_sd) as usize;
    }
    assert!(covered >= 9, "3σ covers {covered} of {n}");
    // Where the data identify the class (Table 1 dry, slip control) the term is not added.
    let last = end(&protocol(Surface::DryAsphalt, &sensors, 1, |_| {})[0]);
    assert_eq!(last.surface, Some(Surface::DryAsphalt));
    assert!(
        last.mass_sd < 0.01 * last.mass,
        "slip control, class identified: σ {:.2} kg",
        last.mass_sd
    );
}

#[test]
fn with_ax_an_unidentified_curve_widens_the_mass_band_a_little() {
    // With a_x the bank's mass still leans on the class curves: slip control on cobblestone
    // moved 30 % of the way to dry (no class claimed) ends ≈ 0.3 % off at σ ≈ 0.05 %, and 17
    // of the 50 runs of `canekf validate --between dry-asphalt:0.3 --surface
    // wet-asphalt,cobblestone --sensors wheel-speeds,brake,accel` ended beyond 3σ with health
    // "ok". With no class identified the σ now has 0.3 % of the mass.
    let n = 8;
    let specs = protocol(Surface::Cobblestone, &with_ax(), n, |spec| {
        spec.toward = Some((Surface::DryAsphalt, 0.3));
    });
    let mut covered = 0;
    for (index, spec) in specs.iter().enumerate() {
        let last = end(spec);
        let err = (last.mass - spec.mass_true).abs();
        eprintln!(
            "FIGURE slip control cobblestone →dry 0.3 + a_x, run {index}: mass {:.2} ± {:.2} (truth {:.1}), class {:?}",
            last.mass, last.mass_sd, spec.mass_true, last.surface
        );
        if last.surface.is_none() {
            assert!(
                last.mass_sd >= 0.003 * last.mass,
                "run {index}: σ {}",
                last.mass_sd
            );
        }
        covered += (err <= 3.0 * last.mass_sd) as usize;
    }
    assert!(covered == n, "3σ covers {covered} of {n}");
}
