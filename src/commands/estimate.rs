//! `canekf estimate LOG`: read a log, decode it with a DBC, run the estimator, write the track.

use crate::batch::{self, BatchArgs, Done};
use crate::commands::model::ModelArgs;
use crate::ekf::{BrakeEvent, Summary};
use crate::error::{Error, Result};
use crate::logfmt::{Input, InputArgs, ReadStats};
use crate::output::{ColType, Column, OutFormat};
use crate::pipeline::{Pipeline, Stats};
use crate::plot::{self, ImageFormat, PlotSink, Track, TrackPlot, track_figure};
use crate::progress;
use crate::surface::Surface;
use crate::track::TrackSink;
use crate::track::csv::CsvTrack;
#[cfg(feature = "parquet")]
use crate::track::parquet::ParquetTrack;
use crate::vehicle::Vehicle;
use serde_json::Value;
use std::path::PathBuf;

fn after_help() -> String {
    format!(
        "Examples:
  canekf estimate sample_logs/dry-asphalt.log -o track.csv
  canekf estimate sample_logs/snow.log -o track.csv --plot snow.png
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
    /// CAN log (candump .log, Vector ASC .asc, PEAK TRC .trc or Vector BLF .blf); `-` reads
    /// standard input. Several logs (or --out-dir) run as a batch
    #[arg(value_name = "LOG", required_unless_present = "files_from")]
    pub logs: Vec<String>,
    #[command(flatten)]
    pub batch: BatchArgs,
    #[command(flatten)]
    pub input: InputArgs,
    #[command(flatten)]
    pub model: ModelArgs,
    /// Offline Rauch–Tung–Striebel smoothing: the track rows are the smoothed ones (v, λ, μ, s
    /// consistent with the final mass of each braking event). Each segment of the log between the
    /// points where the filter restarts (stop start, standstill, driven wheel, gap, every 10 s of
    /// coasting) is smoothed and written as soon as it and its braking event are closed, so memory
    /// is bounded by the longest segment, not by the log: a log of N frames whose longest segment
    /// has n frames needs about 2.7 KB × n on top of the forward run with the bank (≈ 0.5 MB per
    /// second of a stop with wheel speeds and brake at 100 Hz), 0.45 KB × n with the paper
    /// filter, whatever N. Measured peak RSS (bank, `bench/smooth_memory.sh`): 12 simulated stops
    /// one after another (13 530 frames) 13.0 MB (4.9 MB without --smooth); one 22 s snow stop
    /// from 40 m/s (4 384 frames, one segment) 16.3 MB.
    #[arg(long)]
    pub smooth: bool,
    /// Write a JSON summary: final mass ± σ, road class, braking events, NIS statistics,
    /// frame counts, wall time.
    #[arg(long, value_name = "FILE.json")]
    pub summary: Option<PathBuf>,
    /// Also draw the track as a figure (PNG or SVG by the suffix): speeds, slip, μ and mass
    /// with ±2σ bands, road-class probabilities, braking events shaded (as `canekf plot`).
    #[arg(long, value_name = "FILE.png|FILE.svg")]
    pub plot: Option<String>,
    /// Output track (CSV, or Parquet with --out-format parquet or a .parquet suffix); `-` is
    /// standard output. With --out-dir, --summary names the summary table.
    #[arg(
        short,
        long,
        value_name = "FILE",
        default_value = "-",
        conflicts_with = "out_dir"
    )]
    pub output: String,
}

/// What one estimate run of one log produced.
pub struct Outcome {
    /// The log's name as the reader gives it (`<stdin>` for `-`).
    pub log: String,
    pub read: ReadStats,
    pub stats: Stats,
    pub summary: Summary,
    pub last: Option<crate::ekf::Estimate>,
    pub vehicle: Vehicle,
    /// The bound signals: (role, `MSG.SIG`, unit in the DBC).
    pub signals: Vec<(&'static str, String, String)>,
    /// Times of the first and last record (s, the log's time base).
    pub t_first: Option<f64>,
    pub t_last: Option<f64>,
    /// The first malformed line, as `FILE:LINE: what`.
    pub first_rejected: Option<String>,
    pub wall_s: f64,
}

/// Run one log through the estimate pipeline (decoder → estimator → `sinks`): the loop
/// `estimate`, `estimate --plot` and `report` share. Whatever happens, the sinks keep what was
/// written. `sinks` is called once the log is open (so a missing log creates no output). A log
/// with no frame of the bound messages is an input error.
pub fn run_log<'a>(
    log: &str,
    input: &InputArgs,
    model: &ModelArgs,
    smooth: bool,
    progress: bool,
    sinks: impl FnOnce() -> Result<Vec<Box<dyn TrackSink + 'a>>>,
) -> Result<Outcome> {
    let (vehicle, decoder, mut estimator) = model.build()?;
    let signals = bound_signals(&decoder, model);
    let started = std::time::Instant::now();
    if smooth && !estimator.enable_smoothing() {
        return Err(Error::input("this filter cannot smooth (--smooth)"));
    }
    let mut input = Input::open(log, input)?.with_progress(progress);
    let mut pipe = Pipeline::new(decoder, estimator);
    pipe.smooth = smooth;
    pipe.sinks = sinks()?;

    let mut log_ids: std::collections::BTreeSet<(bool, u32)> = Default::default();
    let (mut t_first, mut t_last) = (None, None);
    let result = (|| -> Result<()> {
        while let Some(rec) = input.next_record()? {
            t_first.get_or_insert(rec.t());
            t_last = Some(rec.t());
            pipe.record(&rec)?;
            // Until a frame decodes, remember the log's ids for the error that nothing did.
            if pipe.stats.frames_decoded == 0 {
                let key = (rec.frame.extended, rec.frame.id);
                if log_ids.len() < MAX_IDS_KEPT {
                    log_ids.insert(key);
                }
            }
        }
        Ok(())
    })();
    // Whatever happened, keep what was written.
    let fin = pipe.finish();
    result?;
    fin?;
    // `<stdin>` for `-`, as in the reader's own messages.
    let log = input.name().to_string();
    let first_rejected = input.first_error().map(|e| e.to_string());
    let read = input.finish()?;
    if read.frames == 0 {
        return Err(Error::input(format!(
            "{log}: there were no frames (an empty log): nothing to estimate"
        )));
    }
    if pipe.stats.frames_decoded == 0 {
        return Err(nothing_decoded(model, &log, read.frames, &log_ids, &pipe));
    }
    Ok(Outcome {
        log,
        read,
        summary: pipe.summary(),
        stats: pipe.stats,
        last: pipe.last,
        vehicle,
        signals,
        t_first,
        t_last,
        first_rejected,
        wall_s: started.elapsed().as_secs_f64(),
    })
}

/// The signals the decoder reads, with their DBC units.
fn bound_signals(
    d: &crate::pipeline::Decoder,
    m: &ModelArgs,
) -> Vec<(&'static str, String, String)> {
    let db = d.database();
    let spec = m.signal_spec(db);
    let brake_role = if spec.brake_torque.is_some() {
        "brake torque"
    } else {
        "brake pressure"
    };
    spec.wheel_speeds
        .iter()
        .map(|w| ("wheel speed", Some(w)))
        .chain([
            (
                brake_role,
                spec.brake_pressure.as_ref().or(spec.brake_torque.as_ref()),
            ),
            ("vehicle speed", spec.vehicle_speed.as_ref()),
            ("acceleration", spec.accel.as_ref()),
            ("drive torque", spec.drive_torque.as_ref()),
        ])
        .filter_map(|(role, name)| {
            let name = name?;
            let unit = db
                .signal(name)
                .map(|h| db.unit(h).to_string())
                .unwrap_or_default();
            Some((role, name.clone(), unit))
        })
        .collect()
}

/// The braking events of a summary as (start, end) times, for the figure's shading.
pub fn event_spans(s: &Summary) -> Vec<(f64, f64)> {
    s.events.iter().map(|e| (e.start, e.end)).collect()
}

pub fn run(a: &Args) -> Result<()> {
    let logs = a.batch.logs(&a.logs)?;
    if a.batch.is_batch(&logs) {
        return run_batch(a, logs);
    }
    let log = &logs[0];
    let format = a.batch.format_for(&a.output);
    let line = progress::Summary::start("estimate");
    if let Some(p) = &a.plot {
        ImageFormat::from_path(p)?;
    }
    let mut track = Track::for_estimates();
    let mut summary_file = None;
    let out = run_log(log, &a.input, &a.model, a.smooth, a.output != "-", || {
        let mut sinks: Vec<Box<dyn TrackSink + '_>> =
            vec![make_track(&a.output, format, log, &a.model)?];
        // Create the summary file now, so that a bad path fails before the run.
        if let Some(p) = &a.summary {
            summary_file = Some(crate::output::create(&p.to_string_lossy())?);
        }
        if a.plot.is_some() {
            sinks.push(Box::new(PlotSink { track: &mut track }));
        }
        Ok(sinks)
    })?;
    let fs = &out.summary;
    if let (Some(f), Some(p)) = (summary_file, &a.summary) {
        let json = summary_json(&a.model, &out);
        let werr = |e: std::io::Error| Error::io(format!("writing {}", p.display()), e);
        let mut w = std::io::BufWriter::new(f);
        serde_json::to_writer_pretty(&mut w, &json)
            .map_err(|e| Error::other(format!("writing {}: {e}", p.display())))?;
        w.into_inner()
            .map_err(|e| werr(e.into_error()))?
            .commit()
            .map_err(werr)?;
    }
    if let Some(p) = &a.plot {
        let fig = track_figure(
            &track,
            &TrackPlot {
                title: format!("canekf estimate: {}", out.log),
                truth: None,
                events: event_spans(fs),
                wheel_radius: out.vehicle.wheel_radius_m,
            },
        )?;
        plot::render::write(&fig, p, plot::DEFAULT_SIZE)?;
    }
    if !progress::quiet() {
        print_summary(a, &out.log, &out.stats, fs, out.last.as_ref());
    }
    line.frames_in(out.read.frames)
        .rows_out(out.stats.rows)
        .rejected(out.read.rejected)
        .print();
    Ok(())
}

/// The track sink for `path` in `format`.
fn make_track(
    path: &str,
    format: OutFormat,
    log: &str,
    model: &ModelArgs,
) -> Result<Box<dyn TrackSink>> {
    Ok(match format {
        OutFormat::Csv => Box::new(CsvTrack::create(path)?),
        #[cfg(feature = "parquet")]
        OutFormat::Parquet => Box::new(ParquetTrack::create(
            path,
            &[
                ("log", log.to_string()),
                ("filter", model.filter_name().to_string()),
            ],
        )?),
        #[cfg(not(feature = "parquet"))]
        OutFormat::Parquet => {
            let _ = (log, model);
            return Err(crate::output::no_parquet());
        }
    })
}

/// `estimate` over many logs: [`batch::run`] with [`run_log`] per log, then the summary
/// table.
fn run_batch(a: &Args, logs: Vec<String>) -> Result<()> {
    if a.summary.is_some() && a.batch.out_dir.is_none() {
        return Err(Error::input(
            "several logs need --out-dir DIR (--summary then names the summary table)",
        ));
    }
    // The model once up front: a bad DBC or signal name fails the batch before any log.
    let (_, _, mut est) = a.model.build()?;
    if a.smooth && !est.enable_smoothing() {
        return Err(Error::input("this filter cannot smooth (--smooth)"));
    }
    let plan = batch::plan(&a.batch, logs)?;
    let summary_path = batch::summary_path(&plan, a.summary.as_deref());
    let results = batch::run(&plan, |job, prog| {
        let out = job.output.to_string_lossy();
        if let Some(d) = job.output.parent() {
            std::fs::create_dir_all(d)
                .map_err(|e| Error::io(format!("creating {}", d.display()), e))?;
        }
        let _ = prog;
        run_log(&job.log, &a.input, &a.model, a.smooth, false, || {
            Ok(vec![make_track(&out, plan.format, &job.log, &a.model)?])
        })
    })?;
    let template = summary_json(&a.model, &Outcome::empty());
    let columns = summary_columns(&template, &event_json(&BrakeEvent::default()));
    let mut rows = Vec::new();
    for (job, r) in plan.jobs.iter().zip(&results) {
        summary_rows(a, job, r, &columns, &mut rows);
    }
    batch::write_table(
        &summary_path,
        plan.format,
        columns,
        &rows,
        &[("filter", a.model.filter_name().to_string())],
    )?;
    batch::report("estimate", &plan, &results, &summary_path);
    batch::status(&results, &summary_path)
}

impl Outcome {
    /// An outcome with nothing in it: the summary's template (its keys and value types).
    fn empty() -> Outcome {
        Outcome {
            log: String::new(),
            read: ReadStats::default(),
            stats: Stats::default(),
            summary: Summary::default(),
            last: None,
            vehicle: Vehicle::default(),
            signals: Vec::new(),
            t_first: Some(0.0),
            t_last: Some(0.0),
            first_rejected: None,
            wall_s: 0.0,
        }
    }
}

/// The summary table's columns, in order: the ones every row has, then every other scalar of
/// the `--summary` JSON (nested objects flattened as `key_subkey`), so that a field added to
/// the estimator's summary becomes a column without a change here.
pub const CORE_COLUMNS: [(&str, ColType); 24] = [
    ("file", ColType::Str),
    ("row", ColType::Str),
    ("event", ColType::I64),
    ("start", ColType::F64),
    ("end", ColType::F64),
    ("duration", ColType::F64),
    ("v_start", ColType::F64),
    ("v_end", ColType::F64),
    ("mass", ColType::F64),
    ("mass_sd", ColType::F64),
    ("surface", ColType::Str),
    ("p_surface", ColType::F64),
    ("peak_mu", ColType::F64),
    ("events", ColType::I64),
    ("health", ColType::Str),
    ("frames_read", ColType::I64),
    ("frames_decoded", ColType::I64),
    ("lines_rejected", ColType::I64),
    ("first_rejected", ColType::Str),
    ("track_rows", ColType::I64),
    ("wall_time_s", ColType::F64),
    ("track", ColType::Str),
    ("filter", ColType::Str),
    ("error", ColType::Str),
];

/// Keys of the log JSON that the core columns already show (under another name or form).
const CONSUMED: [&str; 6] = [
    "log",
    "t_start",
    "t_end",
    "duration_s",
    "events",
    "p_surface",
];

fn summary_columns(template: &Value, event: &Value) -> Vec<Column> {
    let mut cols: Vec<Column> = CORE_COLUMNS
        .iter()
        .map(|(n, ty)| Column::new(*n, *ty, batch::unit_of(n, *ty)))
        .collect();
    // The p_surface object of the log JSON, flattened, stays (p_surface_<class>).
    for (k, v) in batch::flatten(template) {
        if CONSUMED.contains(&k.as_str()) || cols.iter().any(|c| c.name == k) {
            continue;
        }
        let ty = batch::json_type(&v);
        cols.push(Column::new(&k, ty, batch::unit_of(&k, ty)));
    }
    for (k, v) in batch::flatten(event) {
        if !cols.iter().any(|c| c.name == k) {
            let ty = batch::json_type(&v);
            cols.push(Column::new(&k, ty, batch::unit_of(&k, ty)));
        }
    }
    cols
}

/// The rows of one log: its log row, then one row per braking event.
fn summary_rows(
    a: &Args,
    job: &batch::Job,
    r: &Done<Outcome>,
    columns: &[Column],
    rows: &mut Vec<Vec<Value>>,
) {
    let cell = |row: &mut Vec<Value>, name: &str, v: Value| {
        if let Some(i) = columns.iter().position(|c| c.name == name) {
            row[i] = v;
        }
    };
    let mut row = vec![Value::Null; columns.len()];
    cell(&mut row, "file", job.log.clone().into());
    cell(&mut row, "row", "log".into());
    cell(&mut row, "filter", a.model.filter_name().into());
    let o = match r {
        Done::Failed { msg, .. } => {
            cell(&mut row, "error", msg.clone().into());
            rows.push(row);
            return;
        }
        Done::Ok(o) => o,
    };
    let json = summary_json(&a.model, o);
    for (k, v) in batch::flatten(&json) {
        if !CONSUMED.contains(&k.as_str()) {
            cell(&mut row, &k, v);
        }
    }
    cell(&mut row, "start", json["t_start"].clone());
    cell(&mut row, "end", json["t_end"].clone());
    cell(&mut row, "duration", json["duration_s"].clone());
    let events = json["events"].as_array().cloned().unwrap_or_default();
    cell(&mut row, "events", events.len().into());
    if let Some(s) = json["surface"].as_str() {
        cell(&mut row, "p_surface", json["p_surface"][s].clone());
    }
    cell(&mut row, "track", job.rel_output.clone().into());
    rows.push(row);
    for (i, e) in events.iter().enumerate() {
        let mut row = vec![Value::Null; columns.len()];
        cell(&mut row, "file", job.log.clone().into());
        cell(&mut row, "row", "event".into());
        cell(&mut row, "event", (i + 1).into());
        cell(&mut row, "filter", a.model.filter_name().into());
        for (k, v) in batch::flatten(e) {
            cell(&mut row, &k, v);
        }
        if let (Some(s), Some(t)) = (e["start"].as_f64(), e["end"].as_f64()) {
            cell(&mut row, "duration", (t - s).into());
        }
        rows.push(row);
    }
}

/// Ids kept and listed in the error for a log where nothing decoded.
const MAX_IDS_KEPT: usize = 512;
const MAX_IDS_SHOWN: usize = 80;

fn hex_id(extended: bool, id: u32) -> String {
    if extended {
        format!("0x{id:08X}")
    } else {
        format!("0x{id:03X}")
    }
}

/// The error for a log in which no frame of the bound messages appeared: which messages were
/// looked for, which ids the log has, and (without --dbc) that the bundled DBC is not the car's.
fn nothing_decoded(
    model: &ModelArgs,
    log: &str,
    frames: u64,
    log_ids: &std::collections::BTreeSet<(bool, u32)>,
    pipe: &Pipeline<'_>,
) -> Error {
    let wanted: Vec<String> = pipe
        .decoder
        .bound_messages()
        .iter()
        .map(|(n, id, ext)| format!("{n} ({})", hex_id(*ext, *id)))
        .collect();
    let mut have: Vec<String> = log_ids
        .iter()
        .take(MAX_IDS_SHOWN)
        .map(|(e, i)| hex_id(*e, *i))
        .collect();
    if log_ids.len() > MAX_IDS_SHOWN {
        have.push("…".to_string());
    }
    let mut msg = format!(
        "{log}: no frame of the wheel-speed or brake messages found ({}): looked for {}; the log has {}: {}",
        progress::count(frames, "frame"),
        wanted.join(", "),
        progress::count(log_ids.len() as u64, "id"),
        have.join(", ")
    );
    if model.dbc.dbc.is_none() {
        msg.push_str(concat!(
            "\n  without --dbc the bundled DBC (dbc/canekf.dbc, the ids `canekf simulate` writes)",
            " is used: give the car's DBC with --dbc FILE and its signals with --wheel-speed",
            " MSG.SIG and --brake-pressure or --brake-torque MSG.SIG (a wrong name lists the",
            " DBC's signals that fit)"
        ));
    } else {
        msg.push_str(
            "\n  check --iface/--channel (a multi-bus log), --id-mask, and that the DBC is this car's",
        );
    }
    Error::input(msg)
}

fn event_json(e: &BrakeEvent) -> serde_json::Value {
    serde_json::json!({
        "start": e.start,
        "end": e.end,
        "v_start": e.v_start,
        "v_end": e.v_end,
        "surface": crate::surface::class_name(e.surface),
        "p_surface": e.p_surface,
        "peak_mu": e.peak_mu,
        "max_utilised_mu": e.max_mu,
        "mass": e.mass,
        "mass_sd": e.mass_sd,
        "health": if e.healthy { "ok" } else { "not-converged" },
        "unhealthy_fraction": e.flagged_fraction(),
    })
}

/// The `--summary` JSON document (also what `report` shows of each log).
pub fn summary_json(model: &ModelArgs, o: &Outcome) -> serde_json::Value {
    let (r, s, f) = (&o.read, &o.stats, &o.summary);
    let p: serde_json::Map<String, serde_json::Value> = Surface::ALL
        .iter()
        .zip(f.p_surface)
        .map(|(k, v)| (k.name().to_string(), serde_json::json!(v)))
        .collect();
    serde_json::json!({
        "log": o.log,
        "t_start": o.t_first,
        "t_end": o.t_last,
        "duration_s": o.t_first.zip(o.t_last).map(|(s, e)| e - s),
        "filter": model.filter_name(),
        "mass": f.mass,
        "mass_sd": f.mass_sd,
        "mass_observable": f.mass_observable,
        "mass_reason": f.mass_reason,
        "surface": crate::surface::class_name(f.surface),
        "p_surface": p,
        "health": if f.healthy { "ok" } else { "not-converged" },
        "unhealthy_fraction": f.unhealthy_fraction,
        "nis_mean": f.nis_mean,
        "wheel_updates": f.wheel_updates,
        "measurements_rejected": f.rejected,
        "events": f.events.iter().map(event_json).collect::<Vec<_>>(),
        "frames_read": r.frames,
        "frames_decoded": s.frames_decoded,
        "lines_rejected": r.rejected,
        "first_rejected": o.first_rejected,
        "track_rows": s.rows,
        "measurement_gaps": s.gaps,
        "gap_flagged_rows": s.gap_flagged_rows,
        "wall_time_s": o.wall_s,
    })
}

fn print_summary(a: &Args, log: &str, s: &Stats, f: &Summary, last: Option<&crate::ekf::Estimate>) {
    eprintln!("canekf estimate: {} ({})", log, a.model.filter_label());
    if let Some(e) = last {
        if f.mass_observable {
            eprintln!("  final mass      {:.1} ± {:.1} kg (1σ)", f.mass, f.mass_sd);
        } else {
            eprintln!(
                "  mass            not observable: {} (no estimate; the vehicle file's prior is kept)",
                f.mass_reason
            );
        }
        match f.surface {
            Some(k) => {
                let i = Surface::ALL.iter().position(|x| *x == k).unwrap_or(0);
                eprintln!("  road class      {k} (p = {:.3})", f.p_surface[i]);
            }
            None if a.model.filter_name() == "car" => eprintln!(
                "  road class      unknown: the car filter reports the utilised friction \
                 F_x/(m g), not a road class (everyday braking cannot tell the classes apart)"
            ),
            None if f.events.is_empty() => {
                eprintln!("  road class      unknown: no braking event in the log")
            }
            None => eprintln!(
                "  road class      unknown: the braking stayed below the tyre curves' peaks, \
                 where the classes cannot be told apart"
            ),
        }
        eprintln!(
            "  final state     t {:.3} s, v {:.2} m/s, slip {:.3}, mu {:.3}",
            e.t, e.v, e.slip, e.mu
        );
        eprintln!(
            "  health          {} (NIS mean {:.2}, {:.1}% of updates flagged)",
            if f.healthy { "ok" } else { "NOT CONVERGED" },
            f.nis_mean,
            100.0 * f.unhealthy_fraction
        );
    }
    if !f.events.is_empty() {
        eprintln!("  braking events:");
        eprintln!(
            "    {:>9} {:>9} {:>13}  {:<12} {:>6} {:>7} {:>16}",
            "start s", "end s", "v m/s", "road", "p", "max μ", "mass kg"
        );
        for e in &f.events {
            eprintln!(
                "    {:>9.3} {:>9.3} {:>6.2}→{:<6.2}  {:<12} {:>6.3} {:>7.3} {:>8.1} ± {:<5.1}{}",
                e.start,
                e.end,
                e.v_start,
                e.v_end,
                crate::surface::class_name(e.surface),
                e.p_surface,
                e.max_mu,
                e.mass,
                e.mass_sd,
                if e.healthy {
                    String::new()
                } else {
                    format!(
                        " not converged ({:.0} % of its rows flagged)",
                        100.0 * e.flagged_fraction()
                    )
                }
            );
        }
    }
    eprintln!("  frames decoded  {}", s.frames_decoded);
    if s.out_of_order > 0 {
        eprintln!(
            "  measurements dropped for running back in time: {}",
            s.out_of_order
        );
    }
    if s.clock_steps > 0 {
        eprintln!(
            "  logger clock steps back (later times shifted to keep the track continuous): {}",
            s.clock_steps
        );
    }
    if s.gaps > 0 {
        eprintln!(
            "  measurement gaps (rows flagged until the filter re-converged): {} ({} rows)",
            s.gaps, s.gap_flagged_rows
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn new_summary_fields_become_typed_columns() {
        let mut log = serde_json::json!({"mass": 1.0, "surface": "snow",
            "p_surface": {"snow": 0.5}, "events": [], "wheel_updates": 3});
        log["mass_observable"] = true.into();
        log["mass_reason"] = "no braking".into();
        let ev = serde_json::json!({"start": 0.0, "mass": 1.0, "slip_peak": 0.1});
        let cols = summary_columns(&log, &ev);
        let get = |n: &str| cols.iter().find(|c| c.name == n).cloned();
        assert_eq!(get("mass_observable").unwrap().ty, ColType::Bool);
        assert_eq!(get("mass_reason").unwrap().ty, ColType::Str);
        assert_eq!(get("wheel_updates").unwrap().ty, ColType::I64);
        assert_eq!(get("p_surface_snow").unwrap().unit, "1");
        assert_eq!(get("slip_peak").unwrap().ty, ColType::F64);
        assert_eq!(get("mass").unwrap().unit, "kg");
        assert!(get("events").is_some_and(|c| c.ty == ColType::I64));
        assert!(get("log").is_none() && get("p_surface").unwrap().ty == ColType::F64);
        // The core columns come first, in their order.
        assert_eq!(cols[0].name, "file");
        assert_eq!(cols[CORE_COLUMNS.len() - 1].name, "error");
    }
}
