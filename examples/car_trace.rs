//! One run of the whole-car filter against its truth, row by row.
//!
//! `cargo run --release --example car_trace -- SURFACE RUN [BRAKING] [EVERY]`: run RUN
//! (0-based) of `canekf validate --vehicle car --runs R --seed 1 --surface SURFACE
//! --braking BRAKING --sensors wheel-speeds,brake,accel`, every EVERY-th wheel-speed row.
//! `NOAX=1`: without a_x.

use canekf::sim::rng::Rng;
use canekf::sim::{SensorKind, SensorSpec};
use canekf::surface::Surface;
use canekf::validation::car::{CarFilters, CarPlant};
use canekf::validation::{Braking, FilterChoice, RunSpec, draw_run, run_with};
use canekf::vehicle::{Vehicle, VehicleFile};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let surface: Surface = clap::ValueEnum::from_str(&args[1], true).expect("a surface");
    let run: usize = args[2].parse().expect("a run index");
    let braking: Braking = args.get(3).map_or(Braking::Lock, |s| {
        clap::ValueEnum::from_str(s, true).expect("a regime")
    });
    let every: usize = args.get(4).map_or(5, |s| s.parse().expect("a stride"));
    let mut kinds = vec![SensorKind::WheelSpeeds, SensorKind::Brake];
    if std::env::var("NOAX").is_err() {
        kinds.push(SensorKind::Accel);
    }
    let sensors: Vec<SensorSpec> = kinds.into_iter().map(SensorSpec::default_for).collect();
    let VehicleFile::Car(car) = VehicleFile::load(Some("car".as_ref())).expect("the car") else {
        panic!("not a car")
    };
    let vehicle = Vehicle {
        mass_kg: car.mass_kg,
        ..Vehicle::default()
    };
    let filter = FilterChoice::Bank(canekf::ekf::bank::BankConfig::tier_a());
    let mut rng = Rng::new(1);
    let mut spec = None;
    for _ in 0..=run {
        spec = Some(draw_run(&mut rng, surface, &vehicle, &sensors, 1.0, filter));
    }
    let spec = RunSpec {
        braking,
        ..spec.expect("a run")
    };
    let plant = CarPlant::new(car.sim_params());
    let filters = CarFilters::new(&car);
    let r = run_with(&plant, &filters, &spec).expect("a run");
    let d = spec.regime_draws();
    println!(
        "# mass {:.1} guess {:.1} grade {:.4} onset {:.3} hold {:.3} decel {:.2} coast {:.2}",
        spec.mass_true, spec.mass_guess, d.grade, r.onset, d.hold_fraction, d.decel_mps2, d.coast_s
    );
    println!("# t v_true v v_sd omega_true mu_true mu mass mass_sd healthy");
    for row in r.rows.iter().step_by(every.max(1)) {
        let (e, t) = (&row.est, &row.truth);
        println!(
            "{:.3} {:.3} {:.3} {:.3} {:.3} {:.4} {:.4} {:.1} {:.1} {}",
            e.t, t.v, e.v, e.v_sd, t.omega, t.mu, e.mu, e.mass, e.mass_sd, e.healthy
        );
    }
    println!("# summary {:?}", r.summary.mass_observable);
}
