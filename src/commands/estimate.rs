//! `canekf estimate LOG`: read a log, decode it with a DBC, run the estimator, write the track.

use crate::dbc::{Database, DbcArgs};
use crate::ekf::Estimator;
use crate::error::{Error, Result};
use crate::logfmt::{Input, InputArgs, ReadStats};
use crate::pipeline::{Decoder, Pipeline, SignalSpec, Stats};
use crate::surface::Surface;
use crate::track::csv::CsvTrack;
use crate::vehicle::Vehicle;
use std::path::PathBuf;

fn after_help() -> String {
    format!(
        "Examples:
  canekf estimate sample_logs/dry-asphalt.log -o track.csv
  canekf estimate run.asc --dbc car.dbc --wheel-speed WHEEL_SPEEDS.WHEEL_SPEED_FL \\
      --brake-torque BRAKE.TORQUE_FL --vehicle car.toml --surface wet-asphalt

Without --dbc the bundled DBC (dbc/canekf.dbc) and its signal names are used.
Output columns: t,omega,v,slip,mu,mass,omega_sd,v_sd,slip_sd,mu_sd,mass_sd,surface,
p_dry_asphalt,p_wet_asphalt,p_cobblestone,p_snow,nis,health (SI units; one row per
wheel-speed measurement).

Vehicle file (TOML, SI keys; every key optional). The compiled-in defaults:
{}",
        Vehicle::defaults_toml()
    )
}

#[derive(clap::Args, Debug)]
#[command(after_help = after_help())]
pub struct Args {
    /// CAN log (candump .log or Vector ASC .asc); `-` reads standard input
    #[arg(value_name = "LOG")]
    pub log: String,
    #[command(flatten)]
    pub input: InputArgs,
    #[command(flatten)]
    pub dbc: DbcArgs,
    /// Vehicle file (TOML) with the wheel radius, inertia, brake gain and mass prior.
    #[arg(long, value_name = "FILE")]
    pub vehicle: Option<PathBuf>,
    /// Initial mass guess in kg (overrides mass_kg of the vehicle file).
    #[arg(long, value_name = "KG")]
    pub mass: Option<f64>,
    /// Wheel-speed signal of the braked wheel, MSG.SIG.
    #[arg(
        long,
        value_name = "MSG.SIG",
        default_value = "WheelSpeeds.WheelSpeed_FL"
    )]
    pub wheel_speed: String,
    /// Brake-pressure signal, MSG.SIG (times brake_gain_nm_per_bar gives the torque)
    /// [default: Brake.BrakePressure when no --brake-torque is given].
    #[arg(long, value_name = "MSG.SIG", conflicts_with = "brake_torque")]
    pub brake_pressure: Option<String>,
    /// Brake-torque signal, MSG.SIG.
    #[arg(long, value_name = "MSG.SIG")]
    pub brake_torque: Option<String>,
    /// Reference vehicle-speed signal, MSG.SIG (optional measurement).
    #[arg(long, value_name = "MSG.SIG")]
    pub vehicle_speed: Option<String>,
    /// Longitudinal-acceleration signal, MSG.SIG (optional measurement).
    #[arg(long, value_name = "MSG.SIG")]
    pub accel: Option<String>,
    /// Unit of the wheel-speed signal, overriding the DBC (rad/s, rpm, km/h, m/s, mph).
    #[arg(long, value_name = "UNIT")]
    pub wheel_speed_unit: Option<String>,
    /// Unit of the brake signal, overriding the DBC (pressure: bar, kPa, MPa, psi, Pa;
    /// torque: N.m, Nm, kNm).
    #[arg(long, value_name = "UNIT")]
    pub brake_unit: Option<String>,
    /// Unit of the vehicle-speed signal, overriding the DBC (m/s, km/h, mph).
    #[arg(long, value_name = "UNIT")]
    pub vehicle_speed_unit: Option<String>,
    /// Unit of the acceleration signal, overriding the DBC (m/s^2, g).
    #[arg(long, value_name = "UNIT")]
    pub accel_unit: Option<String>,
    /// Road surface the filter assumes.
    #[arg(long, value_enum, default_value = "dry-asphalt")]
    pub surface: Surface,
    /// Output track CSV; `-` is standard output.
    #[arg(short, long, value_name = "FILE", default_value = "-")]
    pub output: String,
    /// No progress bar and no summary (there is no bar when the track goes to standard output).
    #[arg(short, long)]
    pub quiet: bool,
}

impl Args {
    /// The signal bindings these arguments ask for.
    pub fn signal_spec(&self) -> SignalSpec {
        let brake_pressure = match (&self.brake_pressure, &self.brake_torque) {
            (None, None) => Some("Brake.BrakePressure".to_string()),
            (p, _) => p.clone(),
        };
        SignalSpec {
            wheel_speed: self.wheel_speed.clone(),
            brake_pressure,
            brake_torque: self.brake_torque.clone(),
            vehicle_speed: self.vehicle_speed.clone(),
            accel: self.accel.clone(),
            wheel_speed_unit: self.wheel_speed_unit.clone(),
            brake_unit: self.brake_unit.clone(),
            vehicle_speed_unit: self.vehicle_speed_unit.clone(),
            accel_unit: self.accel_unit.clone(),
        }
    }

    /// The vehicle file with the `--mass` override applied.
    pub fn vehicle(&self) -> Result<Vehicle> {
        let mut v = Vehicle::load(self.vehicle.as_deref())?;
        if let Some(m) = self.mass {
            if !(m.is_finite() && m > 0.0) {
                return Err(Error::input(format!("--mass must be positive, got {m}")));
            }
            v.mass_kg = m;
        }
        Ok(v)
    }

    /// The database: `--dbc` or the bundled one.
    pub fn database(&self) -> Result<Database> {
        self.dbc.load()
    }
}

/// Build the estimator the arguments ask for.
pub fn make_estimator(vehicle: &Vehicle, surface: Surface) -> Result<Box<dyn Estimator>> {
    Ok(Box::new(crate::ekf::paper::PaperFilter::new(
        vehicle,
        surface,
        &crate::ekf::paper::PaperConfig::default(),
    )))
}

pub fn run(a: &Args) -> Result<()> {
    let vehicle = a.vehicle()?;
    let decoder = Decoder::new(
        a.database()?,
        &a.signal_spec(),
        vehicle.brake_gain_nm_per_bar,
        vehicle.wheel_radius_m,
    )?;
    let estimator = make_estimator(&vehicle, a.surface)?;
    let mut input = Input::open(&a.log, &a.input)?.with_progress(!a.quiet && a.output != "-");
    let mut pipe = Pipeline::new(decoder, estimator);
    pipe.sinks.push(Box::new(CsvTrack::create(&a.output)?));

    let result = (|| -> Result<()> {
        while let Some(rec) = input.next_record()? {
            pipe.record(&rec)?;
        }
        Ok(())
    })();
    // Whatever happened, keep what was written.
    let fin = pipe.finish();
    result?;
    fin?;
    // `<stdin>` for `-`, as in the reader's own messages.
    let log = input.name().to_string();
    let read = input.finish()?;
    if pipe.stats.frames_decoded == 0 {
        return Err(Error::input(format!(
            "{log}: no frame of the wheel-speed or brake messages found ({} frames read)",
            read.frames
        )));
    }
    if !a.quiet {
        print_summary(&log, a.surface, &read, &pipe.stats, pipe.last.as_ref());
    }
    Ok(())
}

fn print_summary(
    log: &str,
    surface: Surface,
    r: &ReadStats,
    s: &Stats,
    last: Option<&crate::ekf::Estimate>,
) {
    eprintln!("canekf estimate: {log} (surface {surface})");
    if let Some(e) = last {
        eprintln!("  final mass      {:.1} ± {:.1} kg (1σ)", e.mass, e.mass_sd);
        eprintln!(
            "  final state     t {:.3} s, v {:.2} m/s, slip {:.3}, mu {:.3}{}",
            e.t,
            e.v,
            e.slip,
            e.mu,
            if e.healthy { "" } else { "  (NOT CONVERGED)" }
        );
    }
    eprintln!(
        "  frames read     {}\n  frames decoded  {}\n  lines rejected  {}\n  track rows      {}",
        r.frames, s.frames_decoded, r.rejected, s.rows
    );
    if s.out_of_order > 0 {
        eprintln!(
            "  measurements dropped for running back in time: {}",
            s.out_of_order
        );
    }
}
