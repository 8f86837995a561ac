//! `canekf estimate LOG`: read a log, decode it with a DBC, run the estimator, write the track.

use crate::dbc::Database;
use crate::ekf::Estimator;
use crate::error::{Error, Result};
use crate::logfmt::{self, Format};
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
    /// CAN log: candump (.log) or Vector ASC (.asc); `-` reads standard input.
    pub log: String,
    /// Log format, overriding the file suffix.
    #[arg(long, value_enum)]
    pub format: Option<Format>,
    /// DBC file (default: the bundled dbc/canekf.dbc).
    #[arg(long)]
    pub dbc: Option<PathBuf>,
    /// Vehicle file (TOML) with the wheel radius, inertia, brake gain and mass prior.
    #[arg(long)]
    pub vehicle: Option<PathBuf>,
    /// Initial mass guess in kg (overrides mass_kg of the vehicle file).
    #[arg(long)]
    pub mass: Option<f64>,
    /// Wheel-speed signal of the braked wheel, MSG.SIG.
    #[arg(long, default_value = "WheelSpeeds.WheelSpeed_FL")]
    pub wheel_speed: String,
    /// Brake-pressure signal, MSG.SIG (times brake_gain_nm_per_bar gives the torque)
    /// [default: Brake.BrakePressure when no --brake-torque is given].
    #[arg(long, conflicts_with = "brake_torque")]
    pub brake_pressure: Option<String>,
    /// Brake-torque signal, MSG.SIG.
    #[arg(long)]
    pub brake_torque: Option<String>,
    /// Reference vehicle-speed signal, MSG.SIG (optional measurement).
    #[arg(long)]
    pub vehicle_speed: Option<String>,
    /// Longitudinal-acceleration signal, MSG.SIG (optional measurement).
    #[arg(long)]
    pub accel: Option<String>,
    /// Unit of the wheel-speed signal, overriding the DBC (rad/s, rpm, km/h, m/s, mph).
    #[arg(long)]
    pub wheel_speed_unit: Option<String>,
    /// Unit of the brake signal, overriding the DBC (bar, kPa, MPa, psi, Pa; N.m).
    #[arg(long)]
    pub brake_unit: Option<String>,
    /// Unit of the vehicle-speed signal, overriding the DBC.
    #[arg(long)]
    pub vehicle_speed_unit: Option<String>,
    /// Unit of the acceleration signal, overriding the DBC (m/s^2, g).
    #[arg(long)]
    pub accel_unit: Option<String>,
    /// Road surface the filter assumes.
    #[arg(long, value_enum, default_value = "dry-asphalt")]
    pub surface: Surface,
    /// Output track CSV (`-` = standard output).
    #[arg(short, long, default_value = "-")]
    pub output: String,
    /// Stop at the first malformed log line (exit code 2).
    #[arg(long)]
    pub strict: bool,
    /// No progress bar and no summary.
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
        match &self.dbc {
            Some(p) => Database::load(p),
            None => Ok(Database::bundled()),
        }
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
    let mut reader = logfmt::open(&a.log, a.format)?;
    let mut pipe = Pipeline::new(decoder, estimator);
    pipe.strict = a.strict;
    pipe.sinks.push(Box::new(CsvTrack::create(&a.output)?));

    let bar = progress_bar(a.quiet, reader.total_bytes());
    let mut n = 0u64;
    let result = (|| -> Result<()> {
        while let Some(item) = reader.next() {
            pipe.push(item)?;
            n += 1;
            if n.is_multiple_of(8192) {
                bar.set_position(reader.bytes_read());
            }
        }
        Ok(())
    })();
    bar.finish_and_clear();
    // Whatever happened, keep what was written.
    let fin = pipe.finish();
    result?;
    fin?;
    if pipe.stats.frames_decoded == 0 {
        return Err(Error::input(format!(
            "{}: no frame of the wheel-speed or brake messages found ({} frames read)",
            a.log, pipe.stats.frames_read
        )));
    }
    if !a.quiet {
        print_summary(a, &pipe.stats, pipe.last.as_ref());
    }
    Ok(())
}

/// A byte-progress bar on a terminal; hidden in pipes and with `--quiet`.
pub fn progress_bar(quiet: bool, total: Option<u64>) -> indicatif::ProgressBar {
    if quiet {
        return indicatif::ProgressBar::hidden();
    }
    match total {
        Some(n) => {
            let pb = indicatif::ProgressBar::new(n);
            if let Ok(style) = indicatif::ProgressStyle::with_template(
                "{wide_bar} {bytes}/{total_bytes} {bytes_per_sec} eta {eta}",
            ) {
                pb.set_style(style);
            }
            pb
        }
        None => indicatif::ProgressBar::new_spinner(),
    }
}

fn print_summary(a: &Args, s: &Stats, last: Option<&crate::ekf::Estimate>) {
    eprintln!("canekf estimate: {} (surface {})", a.log, a.surface);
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
        s.frames_read, s.frames_decoded, s.lines_rejected, s.rows
    );
    if s.out_of_order > 0 {
        eprintln!(
            "  measurements dropped for running back in time: {}",
            s.out_of_order
        );
    }
}
