//! What the filters share around their equations: braking events (where a stop starts and
//! ends, what it showed), the evidence for the mass, the run's counters and the summary built
//! from them, and the clean-up of a non-finite estimate. Both `paper` and `bank` (whatever its
//! class model) use these, so an event or a summary means the same in every filter.

use super::core::NisMonitor;
use super::{Estimate, Measurement, Summary};
use crate::surface::Surface;

/// What a filter saw that bears on the mass, for the summary's `mass_observable`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MassEvidence {
    /// Brake-force measurements received.
    pub brake_samples: usize,
    /// Wheel-speed updates with the mass update open (braking, rolling above the speed gate,
    /// wheel not locked).
    pub informative: usize,
}

impl MassEvidence {
    /// Whether the mass was observable, and why (not), in words. `sd` is the final mass σ
    /// without the brake-calibration term, `sd_prior` the prior's, `v_gate` the speed gate.
    pub fn verdict(&self, sd: f64, sd_prior: f64, v_gate: f64) -> (bool, String) {
        if self.brake_samples == 0 {
            return (
                false,
                "no brake force signal: the mass enters only through the brake force \
                 (--brake-torque or --brake-pressure)"
                    .to_string(),
            );
        }
        if self.informative == 0 {
            return (
                false,
                format!(
                    "no braking while rolling above {v_gate:.1} m/s: the mass is learnt only \
                     from a brake force acting on a turning wheel"
                ),
            );
        }
        if !(sd.is_finite() && sd <= 0.5 * sd_prior) {
            return (
                false,
                format!(
                    "the braking did not halve the prior's uncertainty (σ {sd:.0} of \
                     {sd_prior:.0} kg): too little change in brake force and deceleration"
                ),
            );
        }
        (
            true,
            format!(
                "braking with a brake force ({} informative samples)",
                self.informative
            ),
        )
    }
}

/// One braking event of a long log.
#[derive(Clone, Debug, PartialEq)]
pub struct BrakeEvent {
    pub start: f64,
    pub end: f64,
    pub v_start: f64,
    pub v_end: f64,
    /// The identified class (`None`: the event's excitation did not separate the classes).
    pub surface: Option<Surface>,
    /// Reported probability of `surface` (of the most probable class's prior when unknown).
    pub p_surface: f64,
    /// Peak friction of the identified class's curve (NaN when no class is identified).
    pub peak_mu: f64,
    /// Largest utilised friction F_x/(m g) in the event.
    pub max_mu: f64,
    pub mass: f64,
    pub mass_sd: f64,
    pub healthy: bool,
    /// Track rows in the event, and how many of them were flagged unhealthy.
    pub rows: usize,
    pub flagged: usize,
}

impl BrakeEvent {
    /// The share of the event's track rows flagged unhealthy (0 for an event without rows).
    pub fn flagged_fraction(&self) -> f64 {
        if self.rows == 0 {
            0.0
        } else {
            (self.flagged.min(self.rows)) as f64 / self.rows as f64
        }
    }

    /// Count one track row of the event.
    pub fn count_row(&mut self, healthy: bool) {
        self.rows += 1;
        self.flagged += usize::from(!healthy);
    }
}

/// An empty event (zeros, the first road class): the template from which the batch summary
/// learns the event columns (`src/commands/estimate.rs`), so give a new field its zero here.
impl Default for BrakeEvent {
    fn default() -> Self {
        BrakeEvent {
            start: 0.0,
            end: 0.0,
            v_start: 0.0,
            v_end: 0.0,
            surface: Some(Surface::ALL[0]),
            p_surface: 0.0,
            peak_mu: 0.0,
            max_mu: 0.0,
            mass: 0.0,
            mass_sd: 0.0,
            healthy: true,
            rows: 0,
            flagged: 0,
        }
    }
}

/// A braking event not yet closed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OpenEvent {
    pub start: f64,
    pub v_start: f64,
    /// Time of the last braking row.
    pub last_brake: f64,
    /// Peak friction of the class curve at the last braking row.
    pub peak_mu: f64,
    /// Largest utilised friction so far.
    pub max_mu: f64,
    /// Rows so far and how many were flagged unhealthy.
    pub rows: usize,
    pub flagged: usize,
}

impl OpenEvent {
    /// The event as closed at `end`, with the reported probability `p` of its class.
    fn closed_at(&self, end: &Estimate, p: f64) -> BrakeEvent {
        BrakeEvent {
            start: self.start,
            end: end.t,
            v_start: self.v_start,
            v_end: end.v,
            surface: end.surface,
            p_surface: p,
            peak_mu: if end.surface.is_some() {
                self.peak_mu
            } else {
                f64::NAN
            },
            max_mu: self.max_mu,
            mass: end.mass,
            mass_sd: end.mass_sd,
            healthy: end.healthy,
            rows: self.rows,
            flagged: self.flagged,
        }
    }
}

/// What a track row did to the braking events ([`EventTracker::track`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EventEdge {
    None,
    /// A new event starts at this row (a filter resets what a stop's start resets).
    Started,
    /// The open event ends at this row: call [`EventTracker::close`].
    Ended,
}

/// Segments a track into braking events: an event starts at the first braking row and ends
/// at standstill or after `gap_s` without braking.
#[derive(Clone, Debug, PartialEq)]
pub struct EventTracker {
    gap_s: f64,
    open: Option<OpenEvent>,
    closed: Vec<BrakeEvent>,
}

impl EventTracker {
    pub fn new(gap_s: f64) -> Self {
        EventTracker {
            gap_s,
            open: None,
            closed: Vec::new(),
        }
    }

    /// The event in progress.
    pub fn open(&self) -> Option<&OpenEvent> {
        self.open.as_ref()
    }

    /// One track row: `braking` whether the brake acts on a rolling wheel, `standstill`
    /// whether the filter holds the car at rest, `peak` the peak friction of the class curve.
    pub fn track(&mut self, e: &Estimate, braking: bool, standstill: bool, peak: f64) -> EventEdge {
        match self.open.as_mut() {
            None if braking => {
                self.open = Some(OpenEvent {
                    start: e.t,
                    v_start: e.v,
                    last_brake: e.t,
                    peak_mu: peak,
                    max_mu: e.mu,
                    rows: 1,
                    flagged: usize::from(!e.healthy),
                });
                EventEdge::Started
            }
            Some(ev) => {
                ev.rows += 1;
                ev.flagged += usize::from(!e.healthy);
                if braking {
                    ev.last_brake = e.t;
                    ev.peak_mu = peak;
                    ev.max_mu = ev.max_mu.max(e.mu);
                }
                if standstill || e.t - ev.last_brake > self.gap_s {
                    EventEdge::Ended
                } else {
                    EventEdge::None
                }
            }
            None => EventEdge::None,
        }
    }

    /// Close the open event (if any) at row `e`, with the reported probability `p` of its
    /// class.
    pub fn close(&mut self, e: &Estimate, p: f64) {
        if let Some(ev) = self.open.take() {
            self.closed.push(ev.closed_at(e, p));
        }
    }

    /// The closed events, and the open one as it stands at `last` (with its class's
    /// probability `p`).
    pub fn events(&self, last: Option<&Estimate>, p: f64) -> Vec<BrakeEvent> {
        let mut out = self.closed.clone();
        if let (Some(ev), Some(l)) = (&self.open, last) {
            out.push(ev.closed_at(l, p));
        }
        out
    }
}

/// The counters every filter keeps over a run, and the summary made from them.
#[derive(Clone, Debug)]
pub struct Tally {
    /// Consistency of the wheel-speed NIS (braking samples only).
    pub monitor: NisMonitor,
    pub wheel_updates: usize,
    pub unhealthy: usize,
    /// Measurements refused before the filter (non-finite time or value).
    pub input_rejected: usize,
    pub last: Option<Estimate>,
    pub evidence: MassEvidence,
    pub events: EventTracker,
}

impl Tally {
    /// NIS window and its two-sided normal quantile; the braking-event gap (s).
    pub fn new(nis_window: usize, nis_z: f64, event_gap_s: f64) -> Self {
        Tally {
            monitor: NisMonitor::new(nis_window, nis_z),
            wheel_updates: 0,
            unhealthy: 0,
            input_rejected: 0,
            last: None,
            evidence: MassEvidence::default(),
            events: EventTracker::new(event_gap_s),
        }
    }

    /// Whether the measurement can enter a filter (finite time and value); counts the others.
    pub fn accept(&mut self, m: &Measurement) -> bool {
        let ok = m.t.is_finite() && m.value.is_finite();
        if !ok {
            self.input_rejected += 1;
        }
        ok
    }

    /// Count one wheel-speed update and the monitor's verdict on it.
    pub fn count(&mut self, healthy: bool) {
        self.wheel_updates += 1;
        if !healthy {
            self.unhealthy += 1;
        }
    }

    /// The summary: the given conclusion (mass, class, observability) with the run's
    /// counters; `filter_rejected` the measurements the filter itself rejected, `p_event`
    /// the reported probability of the open event's class.
    #[allow(clippy::too_many_arguments)]
    pub fn summary(
        &self,
        (mass, mass_sd): (f64, f64),
        surface: Option<Surface>,
        p_surface: [f64; 4],
        (mass_observable, mass_reason): (bool, String),
        filter_rejected: usize,
        p_event: f64,
    ) -> Summary {
        Summary {
            mass,
            mass_sd,
            surface,
            p_surface,
            healthy: self.last.map(|l| l.healthy).unwrap_or(false),
            unhealthy_fraction: if self.wheel_updates > 0 {
                self.unhealthy as f64 / self.wheel_updates as f64
            } else {
                0.0
            },
            nis_mean: self.monitor.run_mean(),
            wheel_updates: self.wheel_updates,
            rejected: self.input_rejected + filter_rejected,
            events: self.events.events(self.last.as_ref(), p_event),
            mass_observable,
            mass_reason,
        }
    }
}

/// Replace any non-finite field by the previous estimate's value (or 0) and mark unhealthy.
pub fn sanitize(mut e: Estimate, last: Option<&Estimate>) -> Estimate {
    let mut bad = false;
    macro_rules! fix {
        ($f:ident) => {
            if !e.$f.is_finite() {
                e.$f = last.map(|l| l.$f).filter(|v| v.is_finite()).unwrap_or(0.0);
                bad = true;
            }
        };
    }
    fix!(t);
    fix!(omega);
    fix!(v);
    fix!(slip);
    fix!(mu);
    fix!(mass);
    fix!(omega_sd);
    fix!(v_sd);
    fix!(slip_sd);
    fix!(mu_sd);
    fix!(mass_sd);
    fix!(nis);
    for p in e.p_surface.iter_mut() {
        if !p.is_finite() {
            *p = 0.25;
            bad = true;
        }
    }
    if bad {
        e.healthy = false;
    }
    e
}
