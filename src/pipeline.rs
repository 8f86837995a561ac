//! The stages after the source, shared by `estimate` (files) and `monitor` (live):
//! records → [`Decoder`] → [`Measurement`]s → [`Estimator`] → [`TrackSink`]s.

use crate::dbc::units::{Conversion, Quantity};
use crate::dbc::{Database, SignalHandle};
use crate::ekf::{Estimate, Estimator, MeasKind, Measurement, Summary};
use crate::error::{Error, Result};
use crate::frame::{FrameKind, Record};
use crate::track::TrackSink;

/// The wheel-speed signal when `--wheel-speed` is not given (the bundled DBC's name).
pub const DEFAULT_WHEEL_SPEED: &str = "WheelSpeeds.WheelSpeed_FL";
/// The brake signal when neither `--brake-pressure` nor `--brake-torque` is given.
pub const DEFAULT_BRAKE_PRESSURE: &str = "Brake.BrakePressure";

/// Which DBC signal feeds which measurement, with unit overrides.
#[derive(Clone, Debug, Default)]
pub struct SignalSpec {
    /// `MSG.SIG` of each wheel's speed, wheel 0 first (the quarter car's braked wheel; the
    /// quarter filters use only that one).
    pub wheel_speeds: Vec<String>,
    /// `MSG.SIG` of the brake pressure (multiplied by the brake gain) …
    pub brake_pressure: Option<String>,
    /// … or of the brake torque.
    pub brake_torque: Option<String>,
    pub vehicle_speed: Option<String>,
    pub accel: Option<String>,
    /// `MSG.SIG` of a drive (wheel or engine) torque, N·m.
    pub drive_torque: Option<String>,
    /// Unit overrides, used instead of the DBC's unit string.
    pub wheel_speed_unit: Option<String>,
    pub brake_unit: Option<String>,
    pub vehicle_speed_unit: Option<String>,
    pub accel_unit: Option<String>,
}

#[derive(Clone, Copy, Debug)]
struct Binding {
    handle: SignalHandle,
    kind: MeasKind,
    conv: Conversion,
}

/// What the decoder multiplies signals by on top of the unit conversion.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Gains {
    /// Brake torque per unit brake pressure (N·m/bar).
    pub brake_pressure: f64,
    /// Brake torque per unit of the brake-torque signal (1, or a wheel's share of a total).
    pub brake_torque: f64,
    /// Drive torque at the wheels per unit of the drive-torque signal.
    pub drive_torque: f64,
    /// Rolling radius (m), converting linear wheel-speed units.
    pub wheel_radius: f64,
}

/// Turns frames into SI measurements for the estimator.
pub struct Decoder {
    db: Database,
    /// Per message index of `db`: the signals bound in it (empty for most).
    by_message: Vec<Vec<Binding>>,
}

impl Decoder {
    /// Resolve the signals of `spec` in `db`, with the gains of `g`.
    pub fn new(db: Database, spec: &SignalSpec, g: Gains) -> Result<Self> {
        let wheel_radius = g.wheel_radius;
        let mut by_message: Vec<Vec<Binding>> = vec![Vec::new(); db.messages().len()];
        let mut bind = |flag: &str,
                        name: &str,
                        q: Quantity,
                        kind: MeasKind,
                        unit_override: Option<&String>,
                        gain: f64|
         -> Result<()> {
            let handle = db.signal(name).map_err(|e| {
                // Which flag was being resolved, and what in the DBC could be meant (for the
                // brake: pressure and torque signals, each with its flag).
                let flags: &[(&str, Quantity)] = match q {
                    Quantity::Pressure | Quantity::Torque => &[
                        ("--brake-pressure", Quantity::Pressure),
                        ("--brake-torque", Quantity::Torque),
                    ],
                    _ => &[(flag, q)],
                };
                let default = if name == DEFAULT_WHEEL_SPEED || name == DEFAULT_BRAKE_PRESSURE {
                    " (the default: the bundled DBC's name; with your own --dbc give the signal)"
                } else {
                    ""
                };
                Error::input(format!(
                    "{flag} {name}{default}: {e}{}",
                    crate::suggest::hint(&db, name, flags, wheel_radius)
                ))
            })?;
            let c = db.si_conversion(handle, q, wheel_radius, unit_override.map(String::as_str))?;
            let conv = Conversion {
                factor: c.factor * gain,
                offset: c.offset * gain,
            };
            by_message[handle.message].push(Binding { handle, kind, conv });
            Ok(())
        };
        if spec.wheel_speeds.is_empty() {
            return Err(Error::input(
                "no wheel-speed signal (--wheel-speed MSG.SIG)",
            ));
        }
        if spec.wheel_speeds.len() > usize::from(u8::MAX) {
            return Err(Error::input("too many --wheel-speed signals (at most 255)"));
        }
        for (i, w) in spec.wheel_speeds.iter().enumerate() {
            bind(
                "--wheel-speed",
                w,
                Quantity::WheelSpeed,
                MeasKind::wheel(i as u8),
                spec.wheel_speed_unit.as_ref(),
                1.0,
            )?;
        }
        match (&spec.brake_pressure, &spec.brake_torque) {
            (Some(_), Some(_)) => {
                return Err(Error::input(
                    "give either --brake-pressure or --brake-torque, not both",
                ));
            }
            (Some(p), None) => bind(
                "--brake-pressure",
                p,
                Quantity::Pressure,
                MeasKind::BrakeTorque,
                spec.brake_unit.as_ref(),
                g.brake_pressure,
            )?,
            (None, Some(t)) => bind(
                "--brake-torque",
                t,
                Quantity::Torque,
                MeasKind::BrakeTorque,
                spec.brake_unit.as_ref(),
                g.brake_torque,
            )?,
            // Wheel speeds alone: speed and slip are still estimated; the summary says
            // that the mass is not observable.
            (None, None) => {}
        }
        if let Some(s) = &spec.vehicle_speed {
            bind(
                "--vehicle-speed",
                s,
                Quantity::Speed,
                MeasKind::VehicleSpeed,
                spec.vehicle_speed_unit.as_ref(),
                1.0,
            )?;
        }
        if let Some(s) = &spec.drive_torque {
            bind(
                "--drive-torque",
                s,
                Quantity::Torque,
                MeasKind::DriveTorque,
                None,
                g.drive_torque,
            )?;
        }
        if let Some(s) = &spec.accel {
            bind(
                "--accel",
                s,
                Quantity::Accel,
                MeasKind::Accel,
                spec.accel_unit.as_ref(),
                1.0,
            )?;
        }
        Ok(Decoder { db, by_message })
    }

    /// The messages the bound signals are in: (name, id, extended), in DBC order.
    pub fn bound_messages(&self) -> Vec<(String, u32, bool)> {
        self.by_message
            .iter()
            .enumerate()
            .filter(|(_, b)| !b.is_empty())
            .map(|(mi, _)| {
                let m = self.db.message(mi);
                (m.name.clone(), m.id, m.extended)
            })
            .collect()
    }

    /// The database the signals were bound in.
    pub fn database(&self) -> &Database {
        &self.db
    }

    /// The measurements in one record (none when the frame is not one of the bound messages).
    /// Returns `true` when the frame belonged to a bound message.
    pub fn decode(&self, rec: &Record, out: &mut Vec<Measurement>) -> bool {
        if rec.frame.kind != FrameKind::Data {
            return false;
        }
        let Some(msg) = self.db.message_for(&rec.frame) else {
            return false;
        };
        let bindings = &self.by_message[msg];
        if bindings.is_empty() {
            return false;
        }
        let t = rec.t();
        for b in bindings {
            if let Some(raw) = self.db.decode(b.handle, &rec.frame) {
                let value = raw * b.conv.factor + b.conv.offset;
                if value.is_finite() {
                    out.push(Measurement {
                        t,
                        kind: b.kind,
                        value,
                    });
                }
            }
        }
        true
    }
}

/// Counters of one run, for the summary.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct Stats {
    /// Frames given to the pipeline.
    pub frames_read: u64,
    /// Frames of the bound messages (decoded into measurements).
    pub frames_decoded: u64,
    /// Measurements given to the estimator.
    pub measurements: u64,
    /// Track rows written.
    pub rows: u64,
    /// Measurements whose time ran backwards (dropped).
    pub out_of_order: u64,
    /// Logger clock steps back (more than [`CLOCK_STEP_S`], confirmed by the following
    /// [`CLOCK_STEP_CONFIRM`] frames): the later times were shifted forward to continue the
    /// stream, so the track's `t` is continuous time, not the log's timestamps.
    pub clock_steps: u64,
    /// Measurement gaps (see [`GapMonitor`]): a bound signal silent for much longer than its
    /// own nominal interval. The rows from the gap until the filter has re-converged are
    /// flagged unhealthy.
    pub gaps: u64,
    /// Track rows flagged unhealthy by the gap monitor that the filter itself called healthy.
    pub gap_flagged_rows: u64,
    /// Samples released together after a gap (a logger stall) that were skipped: of a bunch
    /// only the latest sample of each signal is fed.
    pub bunched: u64,
}

/// A signal silent for more than this many of its nominal intervals has a gap …
pub const GAP_FACTOR: f64 = 10.0;
/// … and for at least this long (s): random drops and timestamp jitter of a fast signal are
/// not gaps.
pub const GAP_MIN_S: f64 = 0.1;
/// A signal silent for longer than this (s) has stopped, not paused: its silence no longer
/// flags the rows (its return after it still does).
pub const GAP_SILENT_S: f64 = 2.0;
/// After a gap, the filter has re-converged when its speed σ is back within this factor of its
/// value before the gap …
pub const GAP_RECOVER_SD: f64 = 1.5;
/// … and the wheel-speed innovation is in band (NIS ≤ this, 3σ) …
pub const GAP_RECOVER_NIS: f64 = 9.0;
/// … for this many rows in a row.
pub const GAP_RECOVER_ROWS: usize = 5;
/// Below this speed (m/s, the last row's) a silence is not a gap: cars send their wheel
/// speeds less often at standstill, and a standing car's estimate has nothing to lose.
pub const GAP_STANDSTILL_V: f64 = 0.5;
/// Intervals kept per signal to learn its nominal interval (their median).
const CADENCE_KEPT: usize = 15;

/// The nominal interval of one signal, learnt from its own stream: the median of its recent
/// intervals (gaps and bunched samples excluded).
#[derive(Clone, Debug)]
struct Cadence {
    kind: MeasKind,
    last: f64,
    ring: [f64; CADENCE_KEPT],
    n: usize,
    nominal: f64,
    /// The sample after a gap, or the latest of a bunch after it, not yet fed.
    held: Option<Measurement>,
}

/// What [`Cadence::sample`] found.
enum Arrival {
    Normal,
    /// After a silence (s) longer than the threshold.
    Gap(f64),
    /// Much sooner than the nominal interval right after a gap: frames a logger held during a
    /// stall and released together (old values with new times).
    Bunched,
}

impl Cadence {
    fn new(kind: MeasKind, t: f64) -> Self {
        Cadence {
            kind,
            last: t,
            ring: [0.0; CADENCE_KEPT],
            n: 0,
            nominal: f64::NAN,
            held: None,
        }
    }

    /// Silence longer than this is a gap (infinite until the interval is learnt).
    fn threshold(&self) -> f64 {
        if self.nominal.is_finite() {
            (GAP_FACTOR * self.nominal).max(GAP_MIN_S)
        } else {
            f64::INFINITY
        }
    }

    fn sample(&mut self, t: f64, after_gap: bool) -> Arrival {
        let dt = t - self.last;
        self.last = t;
        if dt.is_nan() || dt < 0.0 {
            return Arrival::Normal;
        }
        if dt > self.threshold() {
            return Arrival::Gap(dt);
        }
        if after_gap && self.nominal.is_finite() && dt < self.nominal / GAP_FACTOR {
            return Arrival::Bunched;
        }
        self.ring[self.n % CADENCE_KEPT] = dt;
        self.n += 1;
        if self.n >= 4 {
            let k = self.n.min(CADENCE_KEPT);
            let mut v = self.ring;
            let v = &mut v[..k];
            v.sort_unstable_by(f64::total_cmp);
            self.nominal = v[k / 2];
        }
        Arrival::Normal
    }

    /// Whether the signal is silent past its gap threshold at `t` (but has not stopped).
    fn overdue(&self, t: f64) -> bool {
        let dt = t - self.last;
        dt > self.threshold() && dt <= GAP_SILENT_S
    }
}

/// Flags the track's health over measurement gaps, for every filter: a bound signal (a wheel
/// speed, the brake, …) silent for more than [`GAP_FACTOR`] times its own nominal interval
/// (and ≥ [`GAP_MIN_S`]) — dropped frames, a bus-off period, a logger stall or a clock step
/// forward; a gap of the whole bus is a gap of every signal. Rows are flagged while a signal
/// is overdue and, from the first measurement after a gap, until the filter has re-converged:
/// its speed σ back within [`GAP_RECOVER_SD`] × its value before the gap (or no longer
/// falling) and the NIS ≤ [`GAP_RECOVER_NIS`] for [`GAP_RECOVER_ROWS`] rows in a row; when the
/// first row after the gap is already in band (the filter rode through), only it is flagged. Below
/// [`GAP_STANDSTILL_V`] a silence is not a gap. The filter's own flag is kept
/// (this only lowers it).
#[derive(Clone, Debug, Default)]
pub struct GapMonitor {
    signals: Vec<Cadence>,
    /// The speed σ of the last row before the current gap episode, rows in band so far, and
    /// whether no row has come since the (last) gap.
    episode: Option<(f64, usize, bool)>,
    /// The last row's speed σ and speed.
    last_v_sd: f64,
    last_v: f64,
    /// Times at which flagged stretches start and end (`end` NaN while one is open), for
    /// rows produced later (smoothing) and for the summary's events.
    spans: Vec<(f64, f64)>,
    /// Rows this monitor flagged in each span (the filter had called them healthy).
    span_rows: Vec<usize>,
    /// Gap episodes (gaps of several signals at once, or while the filter re-converges from
    /// one, count once).
    pub gaps: u64,
    /// Rows this monitor flagged that the filter called healthy.
    pub flagged_rows: u64,
    /// Bunched samples not fed (a later one of the same bunch was).
    pub bunched: u64,
}

impl GapMonitor {
    /// A measurement at `m.t`, before the filter sees it: pushes onto `out` what to feed the
    /// filter now, in order. The first sample of a signal after a gap is held until the next
    /// one shows whether it starts a bunch (a stall's release: old values stamped together);
    /// of a bunch only the latest sample is fed, when the bunch ends.
    pub fn measurement(&mut self, m: &Measurement, out: &mut Vec<Measurement>) {
        let Some(i) = self.signals.iter().position(|c| c.kind == m.kind) else {
            self.signals.push(Cadence::new(m.kind, m.t));
            out.push(*m);
            return;
        };
        let after_gap = self.episode.is_some();
        match self.signals[i].sample(m.t, after_gap) {
            Arrival::Gap(_) if self.last_v < GAP_STANDSTILL_V => {
                out.extend(self.signals[i].held.take());
                out.push(*m);
            }
            Arrival::Gap(dt) => {
                self.open(m.t - dt);
                let c = &mut self.signals[i];
                out.extend(c.held.take());
                c.held = Some(*m);
            }
            Arrival::Bunched => {
                self.bunched += u64::from(self.signals[i].held.is_some());
                self.signals[i].held = Some(*m);
            }
            Arrival::Normal => {
                out.extend(self.signals[i].held.take());
                out.push(*m);
            }
        }
    }

    /// Samples still held (at the end of the log).
    pub fn take_held(&mut self, out: &mut Vec<Measurement>) {
        for c in &mut self.signals {
            out.extend(c.held.take());
        }
        out.sort_by(|a, b| a.t.total_cmp(&b.t));
    }

    fn open(&mut self, t: f64) {
        match &mut self.episode {
            Some(e) => {
                e.1 = 0;
                e.2 = true;
            }
            None => {
                self.gaps += 1;
                self.episode = Some((self.last_v_sd, 0, true));
                self.spans.push((t, f64::NAN));
                self.span_rows.push(0);
            }
        }
    }

    /// A row from the filter (forward pass): flag it while a signal is overdue or the filter
    /// has not re-converged since a gap.
    pub fn row(&mut self, e: &mut Estimate) {
        let t = e.t;
        if self.last_v >= GAP_STANDSTILL_V && self.signals.iter().any(|c| c.overdue(t)) {
            let last = self
                .signals
                .iter()
                .map(|c| c.last)
                .fold(f64::INFINITY, f64::min);
            self.open(last.min(t));
        }
        if let Some((base, n, first)) = &mut self.episode {
            // σ back in band, or no longer falling (at the level the measurements give now:
            // e.g. the car filter's σ that grows while nothing but the wheels is measured).
            let settled = e.v_sd <= GAP_RECOVER_SD * *base || e.v_sd >= self.last_v_sd * 0.999;
            let converged = e.v_sd.is_finite()
                && settled
                && e.nis.is_finite()
                && e.nis <= GAP_RECOVER_NIS
                && !self.signals.iter().any(|c| c.overdue(t));
            *n = if converged { *n + 1 } else { 0 };
            // The first row after a gap is a prediction across it: flagged. If the filter rode
            // through (σ within the band, innovation in band) that is all.
            let rode_through =
                std::mem::take(first) && converged && e.v_sd <= GAP_RECOVER_SD * *base;
            if rode_through {
                self.lower(e);
                self.episode = None;
                if let Some(s) = self.spans.last_mut() {
                    s.1 = t + 1e-9;
                }
            // Stopped: nothing left to re-converge.
            } else if *n >= GAP_RECOVER_ROWS || e.v < GAP_STANDSTILL_V {
                self.episode = None;
                if let Some(s) = self.spans.last_mut() {
                    s.1 = t;
                }
            } else {
                self.lower(e);
            }
        }
        if e.v_sd.is_finite() {
            self.last_v_sd = e.v_sd;
        }
        if e.v.is_finite() {
            self.last_v = e.v;
        }
    }

    fn lower(&mut self, e: &mut Estimate) {
        if e.healthy {
            e.healthy = false;
            self.flagged_rows += 1;
            if let Some(n) = self.span_rows.last_mut() {
                *n += 1;
            }
        }
    }

    /// Whether `t` is in a flagged stretch.
    pub fn flagged_at(&self, t: f64) -> bool {
        self.spans
            .iter()
            .any(|&(a, b)| t >= a && (b.is_nan() || t < b))
    }

    /// A row produced after the fact (smoothed): flagged where the forward rows were (not
    /// counted again).
    pub fn smoothed_row(&self, e: &mut Estimate) {
        if self.flagged_at(e.t) {
            e.healthy = false;
        }
    }

    /// The filter's summary with the flagged rows: the unhealthy fraction counts them, an
    /// event overlapping a flagged stretch is not healthy, `healthy` is the last row's.
    pub fn summary(&self, mut s: Summary, last: Option<&Estimate>, rows: u64) -> Summary {
        let n = (s.wheel_updates as u64).max(rows);
        if n > 0 {
            s.unhealthy_fraction =
                (s.unhealthy_fraction + self.flagged_rows as f64 / n as f64).min(1.0);
        }
        for ev in &mut s.events {
            for (&(a, b), &n) in self.spans.iter().zip(&self.span_rows) {
                if a <= ev.end && (b.is_nan() || b > ev.start) {
                    ev.healthy = false;
                    ev.flagged = (ev.flagged + n).min(ev.rows);
                }
            }
        }
        if let Some(e) = last {
            s.healthy = e.healthy;
        }
        s
    }
}

/// A measurement this far (s) behind the last one may be a logger clock step back.
pub const CLOCK_STEP_S: f64 = 0.2;
/// Frames that must continue from the earlier time before the jump is taken as a clock step.
pub const CLOCK_STEP_CONFIRM: usize = 4;

/// Runs records through the decoder and the estimator into the sinks.
pub struct Pipeline<'a> {
    pub decoder: Decoder,
    pub estimator: Box<dyn Estimator + 'a>,
    pub sinks: Vec<Box<dyn TrackSink + 'a>>,
    pub stats: Stats,
    /// The last estimate produced.
    pub last: Option<Estimate>,
    /// Send the smoothed track to the sinks instead of the forward one (the estimator must
    /// have smoothing enabled): rows are streamed as the estimator closes segments
    /// ([`Estimator::drain_smoothed`]) and the rest is written by [`Pipeline::finish`].
    pub smooth: bool,
    last_t: f64,
    buf: Vec<Measurement>,
    /// Added to every measurement time: the sum of the confirmed clock steps back.
    offset: f64,
    /// Measurements of a possible clock step, held back until confirmed or refuted.
    pending: Vec<Measurement>,
    /// Frames contributing to `pending`.
    pending_frames: usize,
    /// Flags the rows over measurement gaps.
    pub gaps: GapMonitor,
    /// What the gap monitor releases to the estimator for one measurement.
    now: Vec<Measurement>,
    /// The time of the last measurement given to the estimator.
    fed_t: f64,
}

impl<'a> Pipeline<'a> {
    pub fn new(decoder: Decoder, estimator: Box<dyn Estimator + 'a>) -> Self {
        Pipeline {
            decoder,
            estimator,
            sinks: Vec::new(),
            stats: Stats::default(),
            last: None,
            smooth: false,
            last_t: f64::NEG_INFINITY,
            buf: Vec::new(),
            offset: 0.0,
            pending: Vec::new(),
            pending_frames: 0,
            gaps: GapMonitor::default(),
            now: Vec::new(),
            fed_t: f64::NEG_INFINITY,
        }
    }

    /// The estimator's summary, with the rows the gap monitor flagged (see [`GapMonitor`]).
    pub fn summary(&self) -> Summary {
        self.gaps.summary(
            self.estimator.summary(),
            self.last.as_ref(),
            self.stats.rows,
        )
    }

    /// Feed one record.
    pub fn record(&mut self, rec: &Record) -> Result<()> {
        self.stats.frames_read += 1;
        self.buf.clear();
        if !self.decoder.decode(rec, &mut self.buf) {
            return Ok(());
        }
        self.stats.frames_decoded += 1;
        self.admit_frame()
    }

    /// Feed the measurements of one decoded frame (in `buf`), watching for clock steps.
    fn admit_frame(&mut self) -> Result<()> {
        let mut counted = false;
        for i in 0..self.buf.len() {
            let mut m = self.buf[i];
            m.t += self.offset;
            if m.t >= self.last_t {
                // On the old time line: a pending jump was a lone frame in the past.
                self.drop_pending();
                self.feed(&m)?;
            } else if let Some(p) = self.pending.last() {
                if m.t >= p.t {
                    self.pending.push(m);
                    if !counted {
                        counted = true;
                        self.pending_frames += 1;
                    }
                } else {
                    self.stats.out_of_order += 1;
                }
            } else if m.t < self.last_t - CLOCK_STEP_S {
                self.pending.push(m);
                counted = true;
                self.pending_frames = 1;
            } else {
                self.stats.out_of_order += 1;
            }
        }
        if self.pending_frames >= CLOCK_STEP_CONFIRM {
            self.apply_step()?;
        }
        Ok(())
    }

    /// The pending measurements are a logger clock step: shift them (and all later ones) so
    /// the first lands on the last time before the step, and feed them.
    fn apply_step(&mut self) -> Result<()> {
        let shift = self.last_t - self.pending[0].t;
        self.offset += shift;
        self.stats.clock_steps += 1;
        self.pending_frames = 0;
        for mut m in std::mem::take(&mut self.pending) {
            m.t += shift;
            self.feed(&m)?;
        }
        Ok(())
    }

    fn drop_pending(&mut self) {
        self.stats.out_of_order += self.pending.len() as u64;
        self.pending.clear();
        self.pending_frames = 0;
    }

    fn feed(&mut self, m: &Measurement) -> Result<()> {
        self.last_t = m.t;
        let mut now = std::mem::take(&mut self.now);
        now.clear();
        self.gaps.measurement(m, &mut now);
        let r = now.iter().try_for_each(|x| self.step(x));
        self.now = now;
        r
    }

    /// One measurement into the estimator (times never go back: a held sample is fed at the
    /// time of the last one fed if that is later).
    fn step(&mut self, m: &Measurement) -> Result<()> {
        let mut m = *m;
        m.t = m.t.max(self.fed_t);
        self.fed_t = m.t;
        self.stats.measurements += 1;
        if let Some(mut e) = self.estimator.step(&m) {
            self.gaps.row(&mut e);
            if self.smooth {
                let mut rows = self.estimator.drain_smoothed();
                for r in &mut rows {
                    self.gaps.smoothed_row(r);
                }
                self.write(&rows)?;
            } else {
                self.write(std::slice::from_ref(&e))?;
            }
            self.stats.gaps = self.gaps.gaps;
            self.stats.gap_flagged_rows = self.gaps.flagged_rows;
            self.stats.bunched = self.gaps.bunched;
            self.stats.rows += 1;
            self.last = Some(e);
        }
        Ok(())
    }

    fn write(&mut self, rows: &[Estimate]) -> Result<()> {
        for s in &mut self.sinks {
            for e in rows {
                s.row(e)
                    .map_err(|err| Error::io(format!("writing {}", s.name()), err))?;
            }
        }
        Ok(())
    }

    /// Flush every sink (live commands call this periodically).
    pub fn flush(&mut self) -> Result<()> {
        for s in &mut self.sinks {
            s.flush()
                .map_err(|err| Error::io(format!("writing {}", s.name()), err))?;
        }
        Ok(())
    }

    /// Feed the measurements held back as a possible clock step (see [`Stats::clock_steps`]),
    /// write the rest of the smoothed track (with `smooth`; once), flush and close every sink.
    pub fn finish(&mut self) -> Result<()> {
        // A jump back at the end of the log: nothing contradicts it if more than one frame
        // continues from the earlier time; a lone frame is dropped as out of order.
        if self.pending_frames >= 2 {
            self.apply_step()?;
        } else {
            self.drop_pending();
        }
        let mut held = Vec::new();
        self.gaps.take_held(&mut held);
        for m in &held {
            self.step(m)?;
        }
        if std::mem::take(&mut self.smooth) {
            let mut rows = self.estimator.smoothed();
            for r in &mut rows {
                self.gaps.smoothed_row(r);
            }
            self.write(&rows)?;
        }
        for s in &mut self.sinks {
            s.finish()
                .map_err(|err| Error::io(format!("writing {}", s.name()), err))?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::cell::RefCell;

    /// Records the times it is given.
    struct Times<'a>(&'a RefCell<Vec<f64>>);
    impl Estimator for Times<'_> {
        fn step(&mut self, m: &Measurement) -> Option<Estimate> {
            self.0.borrow_mut().push(m.t);
            None
        }
        fn name(&self) -> &'static str {
            "times"
        }
    }

    /// Feed one measurement per frame at each time of `ts`; the times fed on, and the stats.
    fn run(ts: &[f64]) -> (Vec<f64>, Stats) {
        let seen = RefCell::new(Vec::new());
        let db = Database::parse("VERSION \"\"\n", "t.dbc").unwrap();
        let decoder = Decoder {
            db,
            by_message: Vec::new(),
        };
        let mut p = Pipeline::new(decoder, Box::new(Times(&seen)));
        for &t in ts {
            p.buf = vec![Measurement {
                t,
                kind: MeasKind::WheelSpeed,
                value: 1.0,
            }];
            p.admit_frame().unwrap();
        }
        p.finish().unwrap();
        let stats = p.stats.clone();
        drop(p);
        (seen.into_inner(), stats)
    }

    fn close(a: &[f64], b: &[f64]) -> bool {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-9)
    }

    #[test]
    fn a_confirmed_clock_step_back_is_shifted_out() {
        // 10 ms frames; at 0.04 the clock goes back 0.5 s.
        let ts = [0.0, 0.01, 0.02, 0.03, -0.47, -0.46, -0.45, -0.44, -0.43];
        let (seen, s) = run(&ts);
        assert_eq!(s.clock_steps, 1);
        assert_eq!(s.out_of_order, 0);
        assert!(close(
            &seen,
            &[0.0, 0.01, 0.02, 0.03, 0.03, 0.04, 0.05, 0.06, 0.07]
        ));
    }

    #[test]
    fn a_lone_frame_in_the_past_is_dropped() {
        let ts = [0.0, 0.01, 0.02, -0.98, 0.03, 0.04];
        let (seen, s) = run(&ts);
        assert_eq!((s.clock_steps, s.out_of_order), (0, 1));
        assert!(close(&seen, &[0.0, 0.01, 0.02, 0.03, 0.04]));
    }

    #[test]
    fn a_small_step_back_is_dropped_not_shifted() {
        let ts = [0.0, 0.1, 0.2, 0.05, 0.06, 0.07, 0.08, 0.09, 0.3];
        let (seen, s) = run(&ts);
        assert_eq!((s.clock_steps, s.out_of_order), (0, 5));
        assert!(close(&seen, &[0.0, 0.1, 0.2, 0.3]));
    }

    #[test]
    fn a_step_at_the_end_of_the_log_is_flushed_by_finish() {
        let (seen, s) = run(&[0.0, 0.01, 0.02, -0.5, -0.49]);
        assert_eq!((s.clock_steps, s.out_of_order), (1, 0));
        assert!(close(&seen, &[0.0, 0.01, 0.02, 0.02, 0.03]));
        // A single frame at the end stays a lone frame.
        let (seen, s) = run(&[0.0, 0.01, 0.02, -0.5]);
        assert_eq!((s.clock_steps, s.out_of_order), (0, 1));
        assert_eq!(seen.len(), 3);
    }

    fn row(t: f64, v_sd: f64) -> Estimate {
        Estimate {
            t,
            omega: 0.0,
            v: 10.0,
            slip: 0.0,
            mu: 0.0,
            mass: 0.0,
            omega_sd: 0.0,
            v_sd,
            slip_sd: 0.0,
            mu_sd: 0.0,
            mass_sd: 0.0,
            surface: None,
            p_surface: [0.25; 4],
            nis: 1.0,
            healthy: true,
        }
    }

    /// Wheel samples at `ts` through a monitor, each giving a row with v_sd from `sd(t)`:
    /// (fed time, healthy) of the rows.
    fn monitor(ts: &[f64], sd: impl Fn(f64) -> f64) -> (Vec<(f64, bool)>, GapMonitor) {
        let mut g = GapMonitor::default();
        let mut out = Vec::new();
        let mut rows = Vec::new();
        for &t in ts {
            out.clear();
            let m = Measurement {
                t,
                kind: MeasKind::WheelSpeed,
                value: 1.0,
            };
            g.measurement(&m, &mut out);
            for m in &out {
                let mut e = row(m.t, sd(m.t));
                g.row(&mut e);
                rows.push((m.t, e.healthy));
            }
        }
        (rows, g)
    }

    #[test]
    fn a_gap_is_flagged_until_the_filter_reconverges() {
        // 10 ms samples with a 0.5 s gap at 2 s; v_sd 0.04, 0.4 after the gap, decaying back
        // below 1.5 × 0.04 at 3 s.
        let ts: Vec<f64> = (0..400)
            .map(|i| i as f64 * 0.01)
            .filter(|t| !(2.0..2.5).contains(t))
            .collect();
        let sd = |t: f64| {
            if t < 2.25 {
                0.04
            } else {
                0.04 + 0.4 * (3.0 - t).max(0.0)
            }
        };
        let (rows, g) = monitor(&ts, sd);
        assert_eq!(g.gaps, 1);
        let bad: Vec<f64> = rows.iter().filter(|r| !r.1).map(|r| r.0).collect();
        // From the first sample after the gap until v_sd has been back in band for 5 rows.
        let first = *bad.first().unwrap();
        let last = *bad.last().unwrap();
        assert!((first - 2.5).abs() < 1e-9, "{first}");
        assert!(last > 2.9 && last < 3.1, "{last}");
        assert_eq!(bad.len() as u64, g.flagged_rows);
        assert!(g.flagged_at(2.7) && !g.flagged_at(1.9) && !g.flagged_at(3.5));
        // Every sample is fed once, in order.
        assert_eq!(rows.len(), ts.len());
        assert!(rows.windows(2).all(|w| w[1].0 > w[0].0));
    }

    #[test]
    fn random_drops_and_jitter_are_not_gaps() {
        // Every third sample missing, ±2 ms jitter: never 10 nominal intervals.
        let ts: Vec<f64> = (0..1000)
            .filter(|i| i % 3 != 1)
            .map(|i| i as f64 * 0.01 + 0.002 * ((i * 7919 % 13) as f64 / 6.0 - 1.0))
            .collect();
        let (rows, g) = monitor(&ts, |_| 0.05);
        assert_eq!(g.gaps, 0);
        assert!(rows.iter().all(|r| r.1));
    }

    #[test]
    fn a_stall_feeds_only_the_latest_of_its_bunch() {
        // 10 ms samples; 2.0–2.5 s held and released at 2.5 s 20 µs apart.
        let mut ts: Vec<f64> = (0..200).map(|i| i as f64 * 0.01).collect();
        ts.extend((0..50).map(|j| 2.5 + 20e-6 * j as f64));
        ts.extend((51..100).map(|i| 2.0 + i as f64 * 0.01));
        let (rows, g) = monitor(&ts, |_| 0.05);
        assert_eq!(g.gaps, 1);
        assert_eq!(g.bunched, 49);
        // The bunch gives one row, at its last time.
        let after: Vec<f64> = rows.iter().map(|r| r.0).filter(|&t| t > 2.0).collect();
        assert!((after[0] - (2.5 + 49.0 * 20e-6)).abs() < 1e-9, "{after:?}");
        assert!((after[1] - 2.51).abs() < 1e-9);
        assert!(!rows.iter().find(|r| r.0 > 2.0).unwrap().1);
    }

    #[test]
    fn times_fed_never_go_backwards() {
        let ts = [
            0.0, 0.01, 0.02, -0.5, 0.03, -0.49, -0.48, -0.47, -0.46, -0.45, 0.5, 0.51,
        ];
        let (seen, _) = run(&ts);
        assert!(seen.windows(2).all(|w| w[1] >= w[0]), "{seen:?}");
    }
}
