//! The estimate track in memory (from a track CSV or straight from the estimator, through
//! [`PlotSink`]) and the figures made of it: the five estimate panels, or one panel per
//! signal of a `decode` CSV.

use super::columns::{Columns, DEFAULT_CAP};
use super::render::{Band, Figure, Line, Panel, Rgb, palette};
use crate::ekf::Estimate;
use crate::error::{Error, Result};
use crate::surface::Surface;
use crate::track::TrackSink;

/// Numeric columns of a track plus the stretches where `health` was not ok (kept exactly,
/// whatever the thinning of the columns).
#[derive(Clone, Debug)]
pub struct Track {
    pub cols: Columns,
    bad: Vec<(f64, f64)>,
    open: Option<f64>,
    last_t: f64,
}

/// The numeric columns of the track CSV, in its order (without `health`; `surface` as the
/// class's index in `Surface::ALL`).
pub const ESTIMATE_COLUMNS: [&str; 16] = [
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
    "p_dry_asphalt",
    "p_wet_asphalt",
    "p_cobblestone",
    "p_snow",
    "nis",
    "surface",
];

impl Track {
    pub fn new(cols: Columns) -> Track {
        Track {
            cols,
            bad: Vec::new(),
            open: None,
            last_t: f64::NAN,
        }
    }

    /// An empty track with the estimator's columns, for [`PlotSink`].
    pub fn for_estimates() -> Track {
        Track::new(Columns::new(
            ESTIMATE_COLUMNS.iter().map(|s| s.to_string()).collect(),
            DEFAULT_CAP,
        ))
    }

    /// One row; `healthy` is the health column (None when the file has none or it is blank).
    pub fn push(&mut self, t: f64, row: &[f64], healthy: Option<bool>) {
        self.cols.push(t, row);
        match (healthy, self.open) {
            (Some(false), None) => self.open = Some(t),
            (Some(true) | None, Some(t0)) => {
                self.bad.push((t0, t));
                self.open = None;
            }
            _ => {}
        }
        self.last_t = t;
    }

    /// Where health was not ok: from the first not-ok row to the next ok row (or the end).
    pub fn bad_stretches(&self) -> Vec<(f64, f64)> {
        let mut v = self.bad.clone();
        if let Some(t0) = self.open {
            v.push((t0, self.last_t));
        }
        v
    }

    /// Keep only the columns at these indices.
    pub fn retain_columns(&mut self, keep: &[usize]) {
        let c = &mut self.cols;
        c.names = keep.iter().map(|&i| c.names[i].clone()).collect();
        c.units = keep.iter().map(|&i| c.units[i].clone()).collect();
        c.data = keep
            .iter()
            .map(|&i| std::mem::take(&mut c.data[i]))
            .collect();
    }

    fn push_estimate(&mut self, e: &Estimate) {
        let surface = Surface::ALL
            .iter()
            .position(|x| Some(*x) == e.surface)
            .map_or(f64::NAN, |i| i as f64);
        let row = [
            e.omega,
            e.v,
            e.slip,
            e.mu,
            e.mass,
            e.omega_sd,
            e.v_sd,
            e.slip_sd,
            e.mu_sd,
            e.mass_sd,
            e.p_surface[0],
            e.p_surface[1],
            e.p_surface[2],
            e.p_surface[3],
            e.nis,
            surface,
        ];
        self.push(e.t, &row, Some(e.healthy));
    }
}

/// A track sink that keeps the rows (thinned, see [`Columns`]) for a figure drawn at the end
/// of the run (`estimate --plot`, `report`).
pub struct PlotSink<'a> {
    pub track: &'a mut Track,
}

impl TrackSink for PlotSink<'_> {
    fn row(&mut self, e: &Estimate) -> std::io::Result<()> {
        self.track.push_estimate(e);
        Ok(())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
    fn finish(&mut self) -> std::io::Result<()> {
        Ok(())
    }
    fn name(&self) -> &str {
        "the figure"
    }
}

/// What goes into the estimate figure besides the track.
#[derive(Clone, Debug, Default)]
pub struct TrackPlot<'a> {
    pub title: String,
    /// Ground truth (`simulate --truth`), drawn dashed.
    pub truth: Option<&'a Columns>,
    /// Braking events (start, end) in the log's time, shaded.
    pub events: Vec<(f64, f64)>,
    /// For ω·r (m).
    pub wheel_radius: f64,
}

const CLASS_COLORS: [Rgb; 4] = [
    palette::BROWN,
    palette::BLUE,
    palette::ORANGE,
    palette::CYAN,
];
const WHEEL_COLORS: [Rgb; 4] = [palette::ORANGE, palette::GREEN, palette::RED, palette::PINK];

/// Offset subtracted from times (the first time when the log's clock is absolute, e.g. Unix
/// time in a candump log), and the x-axis title that says so.
fn time_axis(t_first: f64) -> (f64, String) {
    if t_first.abs() >= 1e5 {
        (t_first, format!("time (s) since {t_first:.3}"))
    } else {
        (0.0, "time (s)".to_string())
    }
}

fn shifted(t: &[f64], t0: f64) -> Vec<f64> {
    t.iter().map(|x| x - t0).collect()
}

/// Columns holding wheel speeds: `omega` or `omega_<wheel>`, not their `_sd`.
fn wheel_columns(c: &Columns) -> Vec<(usize, String)> {
    c.names
        .iter()
        .enumerate()
        .filter(|(_, n)| (n.as_str() == "omega" || n.starts_with("omega_")) && !n.ends_with("_sd"))
        .map(|(i, n)| {
            let label = match n.strip_prefix("omega_") {
                Some(w) => format!("ω_{w}·r"),
                None => "ω·r".to_string(),
            };
            (i, label)
        })
        .collect()
}

/// The estimate figure: (1) v and ω·r, (2) slip λ, (3) μ ± 2σ, (4) mass ± 2σ, (5) road-class
/// probabilities; truth dashed, events shaded, health not-ok marked. Panels whose columns are
/// missing are left out; none at all is an error.
pub fn track_figure(track: &Track, p: &TrackPlot) -> Result<Figure> {
    let c = &track.cols;
    if c.is_empty() {
        return Err(Error::input(format!(
            "{}: no rows to draw",
            if p.title.is_empty() {
                "the track"
            } else {
                &p.title
            }
        )));
    }
    let (t0, x_label) = time_axis(c.t[0]);
    let x = shifted(&c.t, t0);
    let truth = p.truth.map(|tc| (tc, shifted(&tc.t, t0)));
    let line = |label: &str, y: &[f64], color: Rgb, dashed: bool, x: &[f64]| Line {
        label: label.to_string(),
        x: x.to_vec(),
        y: y.to_vec(),
        color,
        dashed,
    };
    let band = |label: &str, mid: &[f64], sd: &[f64], color: Rgb| Band {
        label: label.to_string(),
        x: x.clone(),
        lo: mid.iter().zip(sd).map(|(m, s)| m - 2.0 * s).collect(),
        hi: mid.iter().zip(sd).map(|(m, s)| m + 2.0 * s).collect(),
        color,
    };
    let r = p.wheel_radius;
    let truth_line = |name: &str, label: &str, scale: f64| -> Option<Line> {
        let (tc, tx) = truth.as_ref()?;
        let y: Vec<f64> = tc.get(name)?.iter().map(|v| v * scale).collect();
        Some(line(label, &y, palette::BLACK, true, tx))
    };
    let mut panels = Vec::new();

    // (1) speeds
    let mut speed = Panel {
        y_label: "speed (m/s)".into(),
        ..Panel::default()
    };
    if let Some(v) = c.get("v") {
        if let Some(sd) = c.get("v_sd") {
            speed.bands.push(band("", v, sd, palette::BLUE));
        }
        speed.lines.push(line("v", v, palette::BLUE, false, &x));
    }
    for (k, (i, label)) in wheel_columns(c).into_iter().enumerate() {
        let y: Vec<f64> = c.data[i].iter().map(|w| w * r).collect();
        speed
            .lines
            .push(line(&label, &y, WHEEL_COLORS[k % 4], false, &x));
    }
    speed.lines.extend(truth_line("v", "true v", 1.0));
    if let Some(tc) = p.truth {
        for (i, label) in wheel_columns(tc) {
            let (_, tx) = truth.as_ref().expect("truth");
            let y: Vec<f64> = tc.data[i].iter().map(|w| w * r).collect();
            let mut l = line(&format!("true {label}"), &y, palette::GREY, true, tx);
            l.dashed = true;
            speed.lines.push(l);
        }
    }
    panels.push(speed);

    // (2)–(4): one estimate ± 2σ each
    for (name, y_label, color, label, limits) in [
        ("slip", "slip λ", palette::PURPLE, "λ", (-0.2, 1.0)),
        ("mu", "friction μ", palette::GREEN, "μ", (-0.2, 1.6)),
        ("mass", "mass (kg)", palette::BLUE, "m", (0.0, 1e6)),
    ] {
        let Some(y) = c.get(name) else { continue };
        let mut panel = Panel {
            y_label: y_label.into(),
            y_limits: Some(limits),
            ..Panel::default()
        };
        if let Some(sd) = c.get(&format!("{name}_sd")) {
            let lbl = if name == "slip" { "" } else { "±2σ" };
            panel.bands.push(band(lbl, y, sd, color));
        }
        panel.lines.push(line(label, y, color, false, &x));
        panel
            .lines
            .extend(truth_line(name, &format!("true {label}"), 1.0));
        panels.push(panel);
    }

    // (5) road-class probabilities
    let mut classes = Panel {
        y_label: "road class p".into(),
        y_range: Some((-0.03, 1.05)),
        ..Panel::default()
    };
    for (k, s) in Surface::ALL.iter().enumerate() {
        let col = format!("p_{}", s.name().replace('-', "_"));
        if let Some(y) = c.get(&col) {
            classes
                .lines
                .push(line(s.name(), y, CLASS_COLORS[k], false, &x));
        }
    }
    if !classes.lines.is_empty() {
        if let Some((tc, tx)) = &truth
            && let Some(cls) = tc.get("surface")
        {
            for (k, s) in Surface::ALL.iter().enumerate() {
                let y: Vec<f64> = cls
                    .iter()
                    .map(|&v| if v == k as f64 { 1.0 } else { f64::NAN })
                    .collect();
                if y.iter().any(|v| v.is_finite()) {
                    classes
                        .lines
                        .push(line(&format!("true {s}"), &y, palette::BLACK, true, tx));
                }
            }
        }
        panels.push(classes);
    }
    panels.retain(|p| !p.lines.is_empty());
    if panels.is_empty() {
        return Err(Error::input(format!(
            "{}: none of the track columns (v, omega, slip, mu, mass, p_*) to draw",
            p.title
        )));
    }
    Ok(Figure {
        title: p.title.clone(),
        x_label,
        panels,
        events: p.events.iter().map(|(a, b)| (a - t0, b - t0)).collect(),
        bad: track
            .bad_stretches()
            .into_iter()
            .map(|(a, b)| (a - t0, b - t0))
            .collect(),
        note: thinning_note(c),
    })
}

fn thinning_note(c: &Columns) -> String {
    if c.stride() > 1 {
        format!(
            "{} rows, one in {} drawn",
            crate::progress::thousands(c.rows_seen()),
            c.stride()
        )
    } else {
        String::new()
    }
}

/// One signal of a `decode` CSV: its name, unit (may be empty) and values.
pub struct Signal<'a> {
    pub name: String,
    pub unit: String,
    pub cols: &'a Columns,
    pub index: usize,
}

/// One panel per signal, like `cantools plot` with one subplot each; the unit is the y label.
pub fn signals_figure(title: &str, signals: &[Signal]) -> Result<Figure> {
    let first = signals
        .iter()
        .filter_map(|s| s.cols.t.first().copied())
        .fold(f64::INFINITY, f64::min);
    if !first.is_finite() {
        return Err(Error::input(format!("{title}: no rows to draw")));
    }
    let (t0, x_label) = time_axis(first);
    let panels = signals
        .iter()
        .enumerate()
        .map(|(k, s)| Panel {
            y_label: if s.unit.is_empty() {
                s.name.clone()
            } else {
                s.unit.clone()
            },
            lines: vec![Line {
                label: s.name.clone(),
                x: shifted(&s.cols.t, t0),
                y: s.cols.data[s.index].clone(),
                color: palette::CYCLE[k % palette::CYCLE.len()],
                dashed: false,
            }],
            ..Panel::default()
        })
        .collect();
    let note = signals
        .iter()
        .find(|s| s.cols.stride() > 1)
        .map(|s| thinning_note(s.cols))
        .unwrap_or_default();
    Ok(Figure {
        title: title.to_string(),
        x_label,
        panels,
        note,
        ..Figure::default()
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plot::csv::{Table, read_from};

    fn track(text: &str) -> Track {
        match read_from(text.as_bytes(), "t.csv").unwrap() {
            Table::Wide(t) => t,
            Table::Long(_) => panic!("long"),
        }
    }

    #[test]
    fn draws_what_is_there_each_wheel_and_no_empty_panel() {
        // A track of a later version: several wheels, a text column, no μ, mass or classes.
        let t = track(
            "t,v,omega_fl,omega_fr,omega_fl_sd,mode,slip\n0,10,33,33.3,0.1,a,0\n1,9,29,30,0.1,b,0.05\n",
        );
        let f = track_figure(
            &t,
            &TrackPlot {
                title: "x".into(),
                wheel_radius: 0.3,
                ..TrackPlot::default()
            },
        )
        .unwrap();
        assert_eq!(f.panels.len(), 2, "speeds and slip only");
        let labels: Vec<&str> = f.panels[0].lines.iter().map(|l| l.label.as_str()).collect();
        assert_eq!(labels, ["v", "ω_fl·r", "ω_fr·r"]);
        assert!((f.panels[0].lines[1].y[0] - 9.9).abs() < 1e-12);
        assert_eq!(f.panels[1].y_label, "slip λ");
        assert!(f.note.is_empty());
        // Nothing drawable at all is an error, not an empty figure.
        let t = track("t,nis\n0,1\n");
        assert!(track_figure(&t, &TrackPlot::default()).is_err());
    }

    #[test]
    fn absolute_times_are_shifted_and_the_axis_says_from_when() {
        let t = track("t,v\n1484869959.5,1\n1484869960.5,2\n");
        let f = track_figure(
            &t,
            &TrackPlot {
                events: vec![(1484869960.0, 1484869960.5)],
                ..TrackPlot::default()
            },
        )
        .unwrap();
        assert_eq!(f.panels[0].lines[0].x, [0.0, 1.0]);
        assert_eq!(f.events, [(0.5, 1.0)]);
        assert_eq!(f.x_label, "time (s) since 1484869959.500");
    }

    #[test]
    fn the_sink_keeps_a_bounded_track_and_every_bad_stretch() {
        let mut t = Track::for_estimates();
        {
            let mut s = PlotSink { track: &mut t };
            let mut e = Estimate {
                t: 0.0,
                omega: 1.0,
                v: 0.3,
                slip: 0.0,
                mu: 0.0,
                mass: 350.0,
                omega_sd: 0.1,
                v_sd: 0.1,
                slip_sd: 0.0,
                mu_sd: 0.1,
                mass_sd: 10.0,
                surface: Some(Surface::Snow),
                p_surface: [0.0, 0.0, 0.0, 1.0],
                nis: 1.0,
                healthy: true,
            };
            for i in 0..200_000 {
                e.t = i as f64 * 0.01;
                // One unhealthy row only: thinning must not lose it.
                e.healthy = i != 123_457;
                s.row(&e).unwrap();
            }
        }
        assert!(t.cols.len() <= DEFAULT_CAP);
        assert_eq!(t.cols.rows_seen(), 200_000);
        assert_eq!(t.bad_stretches().len(), 1);
        let (a, b) = t.bad_stretches()[0];
        assert!((a - 1234.57).abs() < 1e-9 && (b - 1234.58).abs() < 1e-9);
        assert_eq!(t.cols.get("surface").unwrap()[0], 3.0);
        let f = track_figure(&t, &TrackPlot::default()).unwrap();
        assert!(f.note.starts_with("200,000 rows, one in "), "{}", f.note);
    }
}
