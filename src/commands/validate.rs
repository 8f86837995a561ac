//! `canekf validate`: Monte Carlo validation of the estimator against the simulator.
//!
//! For every surface, N runs with independent sensor noise, an initial mass guess drawn
//! uniformly within ±30 % of the truth and a true friction scale drawn from 0.9–1.1; the
//! samples go straight into the filter (no CAN in between). Prints a table (or JSON) of mass
//! RMSE / 95th percentile at 0.5, 1 and 2 s after brake onset and at the end, the time for
//! the mass error to enter and stay within ±2 %, classification accuracy, μ/v/λ RMSE and the NEES/NIS pass fractions.

use crate::commands::simulate::SensorArgs;
use crate::ekf::bank::BankConfig;
use crate::ekf::paper::PaperConfig;
use crate::error::{Error, Result};
use crate::sim::SensorKind;
use crate::sim::rng::Rng;
use crate::surface::{CoefficientSet, Surface};
use crate::validation::car::{CarFilters, CarPlant};
use crate::validation::{
    Braking, FilterChoice, FilterFactory, MASS_TIMES, Metrics, Plant, QuarterFilters, QuarterPlant,
    RunSpec, SETTLE_BAND_PCT, draw_run, evaluate, run_with,
};
use crate::vehicle::{Vehicle, VehicleFile};
use std::path::PathBuf;

const EXAMPLES: &str = "\
Examples:
  canekf validate --runs 50
  canekf validate --runs 20 --surface snow --sensors wheel-speeds,brake,accel --json
  canekf validate --filter paper --vehicle my-car.toml --seed 7
  canekf validate --gain-error 5   # the plant brakes 5 % harder than the vehicle file says

Times are counted from brake onset. Mass errors are in % of the true mass.";

pub use crate::commands::model::FilterKind;

#[derive(clap::Args, Debug)]
#[command(after_help = EXAMPLES)]
pub struct Args {
    /// Runs per surface.
    #[arg(long, default_value_t = 50)]
    pub runs: u64,
    /// Seed of the run generator (noise, initial mass guess, friction scale).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Vehicle file (TOML): the simulator's truth and the filter's prior. A quarter car's
    /// runs the single-tyre simulator and the quarter filters; a car's (`model = "car"`)
    /// the two-axle simulator and the whole-car filter. `car` and `quarter` name the
    /// defaults compiled into the binary.
    #[arg(long)]
    pub vehicle: Option<PathBuf>,
    // The filter is told the sensors' noise.
    #[command(flatten)]
    pub sensors: SensorArgs,
    /// Surfaces to validate (default: all four), comma-separated.
    #[arg(long, value_enum, value_delimiter = ',')]
    pub surface: Vec<Surface>,
    /// Estimator [default: `bank` for a quarter car, `car` for a car vehicle file].
    #[arg(long, value_enum)]
    pub filter: Option<FilterKind>,
    /// Let the bank switch road class within a stop (IMM).
    #[arg(long)]
    pub surface_changes: bool,
    /// True brake gain above the vehicle file's, in % (tier B: model mismatch). With it the
    /// filter keeps its default brake-calibration term in the mass σ.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub gain_error: f64,
    /// Free rolling before the brake is applied, in seconds (the accelerometer bias is learnt
    /// then) [default: the simulator's 0.2].
    #[arg(long, value_name = "S")]
    pub brake_onset: Option<f64>,
    /// How the simulated driver brakes: the slip controller near the curve's peak
    /// (`slip-control`), a deceleration request held 3 s (`decel`, see `--decel-range`), a
    /// pressure ramp held at 15–50 % of the peak friction (`ramp-hold`,
    /// everyday braking), or a ramp through the peak to wheel lock (`lock`).
    #[arg(long, value_enum, default_value = "slip-control")]
    pub braking: Braking,
    /// With `--braking decel`: the range the deceleration request is drawn from, per run
    /// (m/s²).
    #[arg(long, value_name = "LO:HI", default_value = "1:3", value_parser = parse_range)]
    pub decel_range: (f64, f64),
    /// With `--vehicle car`: the pedal transfer, drawn per run from LO:HI (s): the driver
    /// lifts off the accelerator and the car coasts in gear this long before the brake
    /// (`0:0`: the cruise goes straight into the brake, the drive force leaving at the brake
    /// onset).
    #[arg(long, value_name = "LO:HI", default_value = "0.3:0.8", value_parser = parse_transfer)]
    pub pedal_transfer: (f64, f64),
    /// The simulated road's coefficient set (the filter always assumes `table1`, the paper's):
    /// `kiencke` (Burckhardt's full-precision values, Kiencke & Nielsen 2000) or
    /// `magic-formula` (Burckhardt fits to MathWorks' typical Magic Formula road coefficients;
    /// no cobblestone). Tests that a class claim is no artefact of the filter's own curves.
    #[arg(long, value_enum, default_value = "table1")]
    pub coefficients: CoefficientSet,
    /// Friction between the classes: every run's road curve moved a fraction W (0–1) of the
    /// way toward CLASS's, coefficient by coefficient (`--between snow:0.3`). A claim is right
    /// when it names the nearer class.
    #[arg(long, value_name = "CLASS:W", value_parser = parse_between)]
    pub between: Option<(Surface, f64)>,
    /// Print JSON instead of the table.
    #[arg(long)]
    pub json: bool,
}

/// The figures of one surface.
#[derive(serde::Serialize)]
struct Row {
    surface: Surface,
    #[serde(flatten)]
    metrics: Metrics,
}

pub fn run(a: &Args) -> Result<()> {
    let summary = crate::progress::Summary::start("validate");
    if a.runs == 0 {
        return Err(Error::input("--runs must be at least 1"));
    }
    if !a.gain_error.is_finite() || a.gain_error <= -100.0 {
        return Err(Error::input(format!(
            "--gain-error must be a percentage above -100, got {}",
            a.gain_error
        )));
    }
    if let Some(x) = a.brake_onset
        && !(x.is_finite() && (0.0..=60.0).contains(&x))
    {
        return Err(Error::input(format!(
            "--brake-onset must be between 0 and 60 s, got {x}"
        )));
    }
    let kinds = &a.sensors.sensors;
    if !kinds.contains(&SensorKind::WheelSpeeds) || !kinds.contains(&SensorKind::Brake) {
        return Err(Error::input(
            "--sensors must include wheel-speeds and brake (the filter needs ω and T_b)",
        ));
    }
    let file = VehicleFile::load(a.vehicle.as_deref())?;
    // The protocol draws the mass guess around the file's mass (the car's total).
    let vehicle = match &file {
        VehicleFile::Quarter(v) => v.clone(),
        VehicleFile::Car(c) => Vehicle {
            mass_kg: c.mass_kg,
            ..Vehicle::default()
        },
    };
    let surfaces = if a.surface.is_empty() {
        a.coefficients.surfaces()
    } else {
        a.surface.clone()
    };
    if let Some(s) = surfaces
        .iter()
        .chain(a.between.iter().map(|(o, _)| o))
        .find(|s| a.coefficients.curve(**s).is_none())
    {
        return Err(Error::input(format!(
            "--coefficients {} has no curve for {s} (it has {})",
            a.coefficients.name(),
            a.coefficients
                .surfaces()
                .iter()
                .map(|s| s.name())
                .collect::<Vec<_>>()
                .join(", ")
        )));
    }
    let sensors = a.sensors.specs()?;
    let gain_factor = 1.0 + a.gain_error / 100.0;
    let (plant, filters): (Box<dyn Plant>, Box<dyn FilterFactory>) = match &file {
        VehicleFile::Quarter(v) => {
            if a.filter == Some(FilterKind::Car) {
                return Err(Error::input(
                    "--filter car needs a car vehicle file (--vehicle car or a file with model = \"car\")",
                ));
            }
            (
                Box::new(QuarterPlant::new(v)),
                Box::new(QuarterFilters::new(v)),
            )
        }
        VehicleFile::Car(c) => {
            if matches!(a.filter, Some(FilterKind::Bank | FilterKind::Paper)) {
                return Err(Error::input(
                    "--filter bank and paper are quarter-car filters: with a car vehicle file \
                     the whole-car filter runs (--filter car, the default)",
                ));
            }
            (
                Box::new(CarPlant::new(c.sim_params())),
                Box::new(CarFilters::new(c)),
            )
        }
    };
    let filter = match a.filter.unwrap_or(FilterKind::Bank) {
        FilterKind::Car => FilterChoice::Bank(BankConfig::tier_a()),
        FilterKind::Paper => FilterChoice::Paper(PaperConfig::default()),
        FilterKind::Bank => {
            let base = if gain_factor != 1.0 {
                BankConfig::default()
            } else {
                BankConfig::tier_a()
            };
            FilterChoice::Bank(BankConfig {
                imm: a.surface_changes,
                ..base
            })
        }
    };
    let total = a.runs * surfaces.len() as u64;
    let pb = crate::progress::bar(total, "runs");
    let mut rng = Rng::new(a.seed);
    let mut rows = Vec::new();
    for &surface in &surfaces {
        let mut results = Vec::with_capacity(a.runs as usize);
        pb.set_message(format!("validate {surface}"));
        for _ in 0..a.runs {
            let spec = RunSpec {
                brake_onset_s: a.brake_onset,
                braking: a.braking,
                coefficients: a.coefficients,
                toward: a.between,
                decel_range: a.decel_range,
                pedal_transfer: a.pedal_transfer,
                ..draw_run(&mut rng, surface, &vehicle, &sensors, gain_factor, filter)
            };
            results.push(run_with(plant.as_ref(), filters.as_ref(), &spec)?);
            pb.inc(1);
        }
        rows.push(Row {
            surface,
            metrics: evaluate(&results),
        });
    }
    pb.finish_and_clear();
    if a.json {
        let s = serde_json::to_string_pretty(&rows)
            .map_err(|e| Error::Other(format!("cannot write JSON: {e}")))?;
        println!("{s}");
    } else {
        let kind = a.filter.unwrap_or(if file.is_car() {
            FilterKind::Car
        } else {
            FilterKind::Bank
        });
        print_table(a, kind, &rows);
    }
    summary.item(total, "run", "").print();
    Ok(())
}

/// `LO:HI` of `--decel-range`: 0 < LO ≤ HI ≤ 10 m/s².
fn parse_range(s: &str) -> std::result::Result<(f64, f64), String> {
    parse_lo_hi(
        s,
        "m/s² with 0 < LO ≤ HI ≤ 10 (e.g. 0.5:4)",
        |lo, hi| lo > 0.0 && lo <= hi && hi <= 10.0,
    )
}

/// `LO:HI` of `--pedal-transfer` (s, 0 ≤ LO ≤ HI ≤ 5).
fn parse_transfer(s: &str) -> std::result::Result<(f64, f64), String> {
    parse_lo_hi(
        s,
        "s with 0 ≤ LO ≤ HI ≤ 5 (e.g. 0.3:0.8)",
        |lo, hi| lo >= 0.0 && lo <= hi && hi <= 5.0,
    )
}

/// Two numbers `LO:HI` that satisfy `ok`; the error says what was expected (`expected`: the
/// unit and the bounds).
fn parse_lo_hi(
    s: &str,
    expected: &str,
    ok: impl Fn(f64, f64) -> bool,
) -> std::result::Result<(f64, f64), String> {
    let bad = || format!("expected LO:HI in {expected}, got {s:?}");
    let (lo, hi) = s.split_once(':').ok_or_else(bad)?;
    let (lo, hi): (f64, f64) = (
        lo.trim().parse().map_err(|_| bad())?,
        hi.trim().parse().map_err(|_| bad())?,
    );
    if !ok(lo, hi) {
        return Err(bad());
    }
    Ok((lo, hi))
}

/// `CLASS:W` of `--between`.
fn parse_between(s: &str) -> std::result::Result<(Surface, f64), String> {
    let (c, w) = s
        .split_once(':')
        .ok_or_else(|| format!("expected CLASS:W (e.g. snow:0.3), got {s:?}"))?;
    let class = Surface::from_name(c).ok_or_else(|| {
        format!(
            "unknown class {c:?}: expected one of {}",
            Surface::ALL.map(|s| s.name()).join(", ")
        )
    })?;
    let w: f64 = w
        .parse()
        .map_err(|_| format!("W must be a number from 0 to 1, got {w:?}"))?;
    if !(0.0..=1.0).contains(&w) {
        return Err(format!("W must be a number from 0 to 1, got {w}"));
    }
    Ok((class, w))
}

/// The road in the table's title when it is not Table 1's curves.
fn road_note(a: &Args) -> String {
    let mut s = String::new();
    if a.coefficients != CoefficientSet::Table1 {
        s += &format!(", coefficients {}", a.coefficients.name());
    }
    if let Some((c, w)) = a.between {
        s += &format!(", curves {w} of the way toward {c}");
    }
    s
}

fn print_table(a: &Args, kind: FilterKind, rows: &[Row]) {
    let names: Vec<&str> = a.sensors.sensors.iter().map(|s| s.name()).collect();
    println!(
        "canekf validate: filter {:?}, braking {}, {} runs per surface, seed {}, sensors {}{}{}",
        kind,
        a.braking.name(),
        a.runs,
        a.seed,
        names.join(","),
        if a.gain_error != 0.0 {
            format!(", brake gain {:+}%", a.gain_error)
        } else {
            String::new()
        },
        road_note(a),
    );
    println!(
        "{:<12} {:>22} {:>22} {:>22} {:>22} {:>18} {:>6} {:>6} {:>6} {:>6} {:>7} {:>11} {:>5} {:>6} {:>11}",
        "surface",
        format!("mass@{}s RMSE/p95 %", MASS_TIMES[0]),
        format!("mass@{}s", MASS_TIMES[1]),
        format!("mass@{}s", MASS_TIMES[2]),
        "mass@end",
        format!("±{SETTLE_BAND_PCT}% s med/p95/nev"),
        "cls.5",
        "clsEnd",
        "μ RMSE",
        "v RMSE",
        "λ RMSE",
        "NEES pass/x̄",
        "NIS",
        "silent",
        "claim/prec"
    );
    for r in rows {
        let m = &r.metrics;
        let mass = |k: usize| format!("{:.3} / {:.3}", m.mass_rmse_pct[k], m.mass_p95_pct[k]);
        let time = |t: Option<f64>| t.map_or_else(|| "never".to_string(), |t| format!("{t:.2}"));
        let settle = format!(
            "{} / {} / {}",
            time(m.settle_median_s),
            time(m.settle_p95_s),
            m.settle_never
        );
        println!(
            "{:<12} {:>22} {:>22} {:>22} {:>22} {:>18} {:>6.3} {:>6.3} {:>6.4} {:>6.3} {:>7.4} {:>11} {:>5.2} {:>3}/{:<2} {:>11}",
            r.surface.name(),
            mass(0),
            mass(1),
            mass(2),
            mass(3),
            settle,
            m.class_ok_05,
            m.class_ok_end,
            m.mu_rmse,
            m.v_rmse,
            m.slip_rmse,
            format!("{:.2} / {:.2}", m.nees_pass, m.nees_mean),
            m.nis_pass,
            m.silent_failures,
            m.over_3sigma,
            format!(
                "{:.2} / {}",
                m.class_claimed,
                m.class_claim_precision
                    .map_or_else(|| "-".to_string(), |p| format!("{p:.2}"))
            ),
        );
    }
    println!(
        "±{SETTLE_BAND_PCT}%: time after onset until the mass error enters the band and stays \
         there (median / 95th percentile over runs / runs that never settle); \
         cls: fraction of runs with the right road class; NEES: fraction of instants (after \
         0.2 s) with the run-averaged NEES (and its mean over them, 4 if consistent) of the reported [ω, v, μ, m] in its 95% χ² band \
         (bank only; the filter's mass and friction priors are the draws' spread); \
         NIS: fraction of runs with their NIS mean in its 95% band; silent: runs with \
         |e_m| > 3σ at the end not flagged by the health column / all runs with |e_m| > 3σ; \
         claim/prec: fraction of runs ending with a road class claimed at p ≥ 0.9 / of those, \
         the fraction right (- without a claim)."
    );
}
