//! The track CSV: `t,omega,v,slip,mu,mass,omega_sd,v_sd,slip_sd,mu_sd,mass_sd,surface,
//! p_dry_asphalt,p_wet_asphalt,p_cobblestone,p_snow,nis,health` in SI units.

use super::TrackSink;
use crate::ekf::Estimate;
use crate::error::{Error, Result};
use std::io::Write;

/// Column names of the track CSV, in order.
pub const COLUMNS: [&str; 18] = [
    "t",
    "omega",
    "v",
    "slip",
    "mu",
    "mass",
    "omega_sd",
    "v_sd",
    "slip_sd",
    "mu_sd",
    "mass_sd",
    "surface",
    "p_dry_asphalt",
    "p_wet_asphalt",
    "p_cobblestone",
    "p_snow",
    "nis",
    "health",
];

/// Writes the track CSV to a file or standard output (`-`).
pub struct CsvTrack {
    w: csv::Writer<Box<dyn Write>>,
    name: String,
}

impl CsvTrack {
    /// Create the output at once, so that a bad path fails before a long run.
    pub fn create(path: &str) -> Result<CsvTrack> {
        let out: Box<dyn Write> = if path == "-" {
            Box::new(std::io::stdout())
        } else {
            Box::new(
                std::fs::File::create(path)
                    .map_err(|e| Error::io(format!("creating {path}"), e))?,
            )
        };
        Self::from_writer(out, if path == "-" { "standard output" } else { path })
    }

    pub fn from_writer(out: Box<dyn Write>, name: &str) -> Result<CsvTrack> {
        let mut w = csv::WriterBuilder::new().from_writer(out);
        w.write_record(COLUMNS)
            .map_err(|e| Error::io(format!("writing {name}"), csv_io(e)))?;
        Ok(CsvTrack {
            w,
            name: name.to_string(),
        })
    }
}

fn csv_io(e: csv::Error) -> std::io::Error {
    match e.into_kind() {
        csv::ErrorKind::Io(e) => e,
        other => std::io::Error::other(format!("{other:?}")),
    }
}

/// Shortest round-trip text of a float (`ryu` via the std formatter).
fn num(x: f64) -> String {
    if x.is_finite() {
        format!("{x}")
    } else {
        String::new()
    }
}

impl TrackSink for CsvTrack {
    fn row(&mut self, e: &Estimate) -> std::io::Result<()> {
        let fields = [
            num(e.t),
            num(e.omega),
            num(e.v),
            num(e.slip),
            num(e.mu),
            num(e.mass),
            num(e.omega_sd),
            num(e.v_sd),
            num(e.slip_sd),
            num(e.mu_sd),
            num(e.mass_sd),
            e.surface.name().to_string(),
            num(e.p_surface[0]),
            num(e.p_surface[1]),
            num(e.p_surface[2]),
            num(e.p_surface[3]),
            num(e.nis),
            if e.healthy { "ok" } else { "not-converged" }.to_string(),
        ];
        self.w.write_record(&fields).map_err(csv_io)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.w.flush()
    }

    fn finish(&mut self) -> std::io::Result<()> {
        self.w.flush()
    }

    fn name(&self) -> &str {
        &self.name
    }
}
