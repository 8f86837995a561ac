//! One run of the quarter bank against its truth, row by row: what each class's filter makes
//! of the stop (speed, slip, friction scale, mass) next to the simulator's truth.
//!
//! `cargo run --release --example bank_trace -- SURFACE RUN [BRAKING] [SET] [TOWARD:W] [EVERY]`
//! e.g. `... -- snow 3 lock magic-formula - 5`: run 3 (0-based) of `canekf validate --runs R
//! --seed 1 --surface snow --braking lock --coefficients magic-formula --sensors
//! wheel-speeds,brake,accel`, every 5th wheel-speed row. `NOAX=1`: without a_x.

use canekf::ekf::Estimator;
use canekf::ekf::bank::{BankConfig, BankFilter};
use canekf::sim::rng::Rng;
use canekf::sim::{SensorKind, SensorSpec, TruthRow};
use canekf::surface::{CoefficientSet, Surface};
use canekf::validation::{Braking, FilterChoice, Plant, QuarterPlant, RunSpec, draw_run};
use canekf::vehicle::Vehicle;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let surface: Surface = clap::ValueEnum::from_str(&args[1], true).expect("a surface");
    let run: usize = args[2].parse().expect("a run index");
    let braking: Braking = args.get(3).map_or(Braking::Lock, |s| {
        clap::ValueEnum::from_str(s, true).expect("a regime")
    });
    let set: CoefficientSet = args.get(4).map_or(CoefficientSet::Table1, |s| {
        clap::ValueEnum::from_str(s, true).expect("a set")
    });
    let toward = args.get(5).filter(|s| *s != "-").map(|s| {
        let (c, w) = s.split_once(':').expect("CLASS:W");
        (
            Surface::from_name(c).expect("a class"),
            w.parse::<f64>().expect("a fraction"),
        )
    });
    let every: usize = args.get(6).map_or(5, |s| s.parse().expect("a stride"));
    let mut kinds = vec![SensorKind::WheelSpeeds, SensorKind::Brake];
    if std::env::var("NOAX").is_err() {
        kinds.push(SensorKind::Accel);
    }
    let sensors: Vec<SensorSpec> = kinds.into_iter().map(SensorSpec::default_for).collect();
    let vehicle = Vehicle::default();
    let mut rng = Rng::new(1);
    let cfg = BankConfig::tier_a();
    let mut spec = None;
    for _ in 0..=run {
        spec = Some(draw_run(
            &mut rng,
            surface,
            &vehicle,
            &sensors,
            1.0,
            FilterChoice::Bank(cfg),
        ));
    }
    let spec = RunSpec {
        braking,
        coefficients: set,
        toward,
        ..spec.expect("a run")
    };
    println!(
        "# scale {:.3} mass {:.1} guess {:.1}",
        spec.friction_scale, spec.mass_true, spec.mass_guess
    );
    let noise = |k: SensorKind| sensors.iter().find(|s| s.kind == k).map(|s| s.noise_sd);
    let mut f = BankFilter::new(
        &Vehicle {
            mass_kg: spec.mass_guess,
            mass_sd_kg: spec.mass_prior_sd,
            ..vehicle.clone()
        },
        &BankConfig {
            omega_sd: noise(SensorKind::WheelSpeeds).unwrap_or(0.2),
            tb_sd: noise(SensorKind::Brake).unwrap_or(0.5) * vehicle.brake_gain_nm_per_bar,
            ax_sd: noise(SensorKind::Accel).unwrap_or(cfg.ax_sd),
            s_sd: spec.scale_prior_sd,
            ..cfg
        },
    );
    let mut truth = Vec::<TruthRow>::new();
    // (estimate, the classes' columns): printed once the run's truth is complete (the
    // simulator reports an instant's truth after its measurements).
    let mut rows = Vec::new();
    let mut n = 0usize;
    let mut last = None;
    QuarterPlant::new(&vehicle)
        .simulate(
            &spec,
            &mut |m| {
                if let Some(e) = f.step(m) {
                    last = Some(e);
                    n += 1;
                    if !n.is_multiple_of(every) {
                        return;
                    }
                    let p = f.probabilities();
                    let mut classes = String::new();
                    for (k, (s, x, c)) in f.states().iter().enumerate() {
                        let r = vehicle.wheel_radius_m;
                        let lam = if x[1] > 0.5 {
                            1.0 - r * x[0] / x[1]
                        } else {
                            0.0
                        };
                        classes += &format!(
                            " | {} {:.2} {:.3} {:.3} {:.1} {:.1} {:.2}",
                            &s.name()[..3],
                            x[1],
                            lam,
                            x[2],
                            x[3],
                            c[(3, 3)].sqrt(),
                            p[k]
                        );
                    }
                    rows.push((e, classes));
                }
            },
            &mut |t| truth.push(*t),
        )
        .expect("a run");
    println!(
        "# t v_true v_est lam_true lam_est mu_true mu_est m_est m_sd nis ok | class: v lam s m m_sd p"
    );
    for (e, classes) in rows {
        let Some(t) = truth.iter().rev().find(|t| t.t <= e.t + 1e-9) else {
            continue;
        };
        println!(
            "{:.2} {:.3} {:.3} {:.3} {:.3} {:.3} {:.3} {:.1} {:.1} {:.1} {}{classes}",
            e.t,
            t.v,
            e.v,
            t.slip,
            e.slip,
            t.mu,
            e.mu,
            e.mass,
            e.mass_sd,
            e.nis,
            if e.healthy { "ok" } else { "NO" }
        );
    }
    println!("# summary {:?}", f.summary().mass);
    if let Some(e) = last {
        println!("# reported {:?} {:?}", e.surface, e.p_surface);
    }
}
