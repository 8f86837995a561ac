//! Figures over a set of Monte Carlo runs: mass error at fixed times after brake onset,
//! settling time, classification and class claims, μ/v/λ RMSE, NEES and NIS consistency.

use super::RunSpec;
use crate::ekf::core::chi2_mean_band;
use crate::ekf::{Estimate, Summary};
use crate::sim::TruthRow;
use crate::surface::Surface;

/// One wheel-speed instant of a run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Row {
    pub est: Estimate,
    pub truth: TruthRow,
    /// NEES of the bank's reported [ω, v, μ, m] (the class mixture; bank only).
    pub nees: Option<f64>,
    /// The normalised errors e_i²/P_ii of ω, v, μ, m (each 1 on average
    /// for a consistent filter; what `examples/nees_components.rs` prints).
    pub nees_parts: Option<[f64; 4]>,
    /// The most probable class's brake-torque error T̂_b − T_b and its σ (N·m; bank only).
    pub torque: Option<(f64, f64)>,
}

/// A finished run.
#[derive(Clone, Debug, PartialEq)]
pub struct RunResult {
    pub spec: RunSpec,
    pub onset: f64,
    pub rows: Vec<Row>,
    pub summary: Summary,
}

/// Aggregate figures over runs (errors in % of the true mass, RMSE over runs).
#[derive(Clone, Debug, PartialEq, Default, serde::Serialize)]
pub struct Metrics {
    pub runs: usize,
    /// Mass RMSE and 95th percentile of |error| (%) at 0.5, 1, 2 s after brake onset and at
    /// the end of the run.
    pub mass_rmse_pct: [f64; 4],
    pub mass_p95_pct: [f64; 4],
    /// Fraction of runs with the right class at 0.5 s and at the end.
    pub class_ok_05: f64,
    pub class_ok_end: f64,
    /// RMSE of the utilised friction μ = F_x/(m g) after 0.5 s; v and λ RMSE after 0.5 s
    /// while v > 3 m/s.
    pub mu_rmse: f64,
    pub v_rmse: f64,
    pub slip_rmse: f64,
    /// Fraction of instants (after 0.2 s) with the run-averaged NEES inside its 95% band.
    pub nees_pass: f64,
    /// The run-averaged NEES averaged over those instants (4 for a consistent filter; below:
    /// conservative, above: overconfident).
    pub nees_mean: f64,
    /// Fraction of runs whose NIS mean lies inside its 95% band.
    pub nis_pass: f64,
    /// Runs with |e_m| > 3σ at the end that the health flag did not mark.
    pub silent_failures: usize,
    /// Runs with |e_m| > 3σ at the end.
    pub over_3sigma: usize,
    /// Runs with |e_m| ≤ 3σ at the end that the health flag marked (false alarms).
    pub flagged_within_3sigma: usize,
    /// Time from brake onset until the mass error enters ±[`SETTLE_BAND_PCT`] % and stays
    /// there to the end of the run (s): median and 95th percentile over the runs (nearest
    /// rank; a run that never settles counts as infinitely late, so `None` = never), and the
    /// number of runs that never settle.
    pub settle_median_s: Option<f64>,
    pub settle_p95_s: Option<f64>,
    pub settle_never: usize,
    /// Fraction of runs ending with a class claimed at p ≥ [`CLAIM_P`], and of those the
    /// fraction right (`None` without a claim).
    pub class_claimed: f64,
    pub class_claim_precision: Option<f64>,
    /// Fraction of runs whose final mass ±3σ covers the truth.
    pub mass_cover_3sigma: f64,
    /// Runs with a non-finite value in any estimate row (v, ω, λ, μ, m or their σ).
    pub nan_runs: usize,
    /// Of the runs in which the wheel locks (ω = 0 while v > 3 m/s), the largest change of
    /// the mass estimate from the lock to the end of the run, in % of the true mass
    /// (`None`: no run locked). A locked wheel carries no mass information.
    pub mass_move_locked_pct: Option<f64>,
    /// Runs in which the wheel locked.
    pub locked_runs: usize,
    /// Runs whose summary says the mass was observable (`Summary::mass_observable`), and
    /// the mass RMSE at the end over those runs only (%; `None` without one). The others
    /// keep their prior, honestly: their figure is the prior's spread.
    pub mass_observable_runs: usize,
    pub mass_rmse_observable_pct: Option<f64>,
}

/// The reported probability at which a class counts as claimed.
pub const CLAIM_P: f64 = 0.9;

/// The class a row claims at p ≥ [`CLAIM_P`], if any.
pub fn claimed(e: &Estimate) -> Option<Surface> {
    let s = e.surface?;
    let k = Surface::ALL.iter().position(|x| *x == s)?;
    (e.p_surface[k] >= CLAIM_P).then_some(s)
}

/// The mass error band (%) of [`settle_time`] in [`evaluate`].
pub const SETTLE_BAND_PCT: f64 = 2.0;

/// The time points of the mass figures, seconds after brake onset.
pub const MASS_TIMES: [f64; 3] = [0.5, 1.0, 2.0];

fn at(r: &RunResult, dt: f64) -> &Row {
    let t = r.onset + dt - 1e-9;
    r.rows
        .iter()
        .find(|row| row.est.t >= t)
        .unwrap_or_else(|| r.rows.last().expect("a run has rows"))
}

/// Whether every value and σ of an estimate row is finite.
fn finite(e: &Estimate) -> bool {
    [
        e.omega, e.v, e.slip, e.mu, e.mass, e.omega_sd, e.v_sd, e.slip_sd, e.mu_sd, e.mass_sd,
    ]
    .iter()
    .all(|x| x.is_finite())
}

fn rms(v: &[f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
}

fn p95(v: &[f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut a: Vec<f64> = v.iter().map(|x| x.abs()).collect();
    a.sort_by(f64::total_cmp);
    a[((a.len() as f64 * 0.95).ceil() as usize).clamp(1, a.len()) - 1]
}

/// Time after brake onset (s) from which the mass error stays within ±`band_pct` % to the
/// end of the run: the time of the first row after the last row at or after onset outside
/// the band (0 if none is outside), `None` if the last row is outside.
pub fn settle_time(r: &RunResult, band_pct: f64) -> Option<f64> {
    let mt = r.spec.mass_true;
    let t0 = r.onset - 1e-9;
    let outside = |row: &Row| (100.0 * (row.est.mass / mt - 1.0)).abs() > band_pct;
    let rows: Vec<&Row> = r.rows.iter().filter(|row| row.est.t >= t0).collect();
    match rows.iter().rposition(|row| outside(row)) {
        None => Some(0.0),
        Some(i) => rows.get(i + 1).map(|row| (row.est.t - r.onset).max(0.0)),
    }
}

/// Nearest-rank quantile of times where `None` is +∞.
fn quantile_time(v: &[Option<f64>], q: f64) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mut a: Vec<f64> = v.iter().map(|t| t.unwrap_or(f64::INFINITY)).collect();
    a.sort_by(f64::total_cmp);
    let x = a[((a.len() as f64 * q).ceil() as usize).clamp(1, a.len()) - 1];
    x.is_finite().then_some(x)
}

/// The two-sided 95 % band of the NEES of [ω, v, μ, m] averaged over `runs` runs.
pub fn nees_band(runs: usize) -> (f64, f64) {
    chi2_mean_band(runs, 4.0, 1.959964)
}

/// The NEES averaged over the runs at each wheel-speed instant (by sample index) from 0.2 s
/// after brake onset: (time after onset, mean). Instants where a run has no NEES are left out.
pub fn nees_series(results: &[RunResult]) -> Vec<(f64, f64)> {
    let Some(first) = results.first() else {
        return Vec::new();
    };
    let n_min = results.iter().map(|r| r.rows.len()).min().unwrap_or(0);
    (0..n_min)
        .filter(|&i| first.rows[i].est.t >= first.onset + 0.2)
        .filter_map(|i| {
            let vals: Vec<f64> = results.iter().filter_map(|r| r.rows[i].nees).collect();
            (vals.len() == results.len()).then(|| {
                (
                    first.rows[i].est.t - first.onset,
                    vals.iter().sum::<f64>() / vals.len() as f64,
                )
            })
        })
        .collect()
}

/// Figures over a set of runs.
pub fn evaluate(results: &[RunResult]) -> Metrics {
    let mut m = Metrics {
        runs: results.len(),
        ..Metrics::default()
    };
    if results.is_empty() {
        return m;
    }
    let mut errs: [Vec<f64>; 4] = Default::default();
    let (mut ok05, mut okend) = (0usize, 0usize);
    let (mut claims, mut claims_right) = (0usize, 0usize);
    let (mut mu, mut v, mut lam) = (Vec::new(), Vec::new(), Vec::new());
    let mut nis_ok = 0;
    let mut covered = 0usize;
    let mut lock_move = None;
    let mut settle = Vec::with_capacity(results.len());
    let mut observable = Vec::new();
    for r in results {
        settle.push(settle_time(r, SETTLE_BAND_PCT));
        let mt = r.spec.mass_true;
        for (k, dt) in MASS_TIMES.iter().enumerate() {
            errs[k].push(100.0 * (at(r, *dt).est.mass / mt - 1.0));
        }
        let last = r.rows.last().expect("a run has rows");
        errs[3].push(100.0 * (last.est.mass / mt - 1.0));
        if r.summary.mass_observable {
            observable.push(100.0 * (last.est.mass / mt - 1.0));
        }
        let right = r.spec.road().right_classes();
        let is_right = |s: Option<Surface>| s.is_some_and(|s| right.contains(&s));
        ok05 += is_right(at(r, 0.5).est.surface) as usize;
        okend += is_right(last.est.surface) as usize;
        if let Some(c) = claimed(&last.est) {
            claims += 1;
            claims_right += is_right(Some(c)) as usize;
        }
        if r.rows.iter().any(|row| !finite(&row.est)) {
            m.nan_runs += 1;
        }
        if let Some(lock) = r
            .rows
            .iter()
            .find(|row| row.truth.omega == 0.0 && row.truth.v > 3.0)
        {
            m.locked_runs += 1;
            let moved = 100.0 * (last.est.mass - lock.est.mass).abs() / mt;
            lock_move = Some(lock_move.map_or(moved, |x: f64| x.max(moved)));
        }
        for row in &r.rows {
            if row.est.t >= r.onset + 0.5 {
                mu.push(row.est.mu - row.truth.mu);
                if row.truth.v > 3.0 {
                    v.push(row.est.v - row.truth.v);
                    lam.push(row.est.slip - row.truth.slip);
                }
            }
        }
        let n = r.rows.len();
        let (lo, hi) = chi2_mean_band(n, 1.0, 1.959964);
        if (lo..=hi).contains(&r.summary.nis_mean) {
            nis_ok += 1;
        }
        let e = (last.est.mass - mt).abs();
        covered += (e <= 3.0 * last.est.mass_sd) as usize;
        if e > 3.0 * last.est.mass_sd {
            m.over_3sigma += 1;
            if last.est.healthy {
                m.silent_failures += 1;
            }
        } else if !last.est.healthy {
            m.flagged_within_3sigma += 1;
        }
    }
    for (k, e) in errs.iter().enumerate() {
        m.mass_rmse_pct[k] = rms(e);
        m.mass_p95_pct[k] = p95(e);
    }
    m.class_ok_05 = ok05 as f64 / results.len() as f64;
    m.class_ok_end = okend as f64 / results.len() as f64;
    m.class_claimed = claims as f64 / results.len() as f64;
    m.class_claim_precision = (claims > 0).then(|| claims_right as f64 / claims as f64);
    m.mass_cover_3sigma = covered as f64 / results.len() as f64;
    m.mass_move_locked_pct = lock_move;
    m.mass_observable_runs = observable.len();
    m.mass_rmse_observable_pct = (!observable.is_empty()).then(|| rms(&observable));
    m.mu_rmse = rms(&mu);
    m.v_rmse = rms(&v);
    m.slip_rmse = rms(&lam);
    m.nis_pass = nis_ok as f64 / results.len() as f64;
    m.settle_median_s = quantile_time(&settle, 0.5);
    m.settle_p95_s = quantile_time(&settle, 0.95);
    m.settle_never = settle.iter().filter(|t| t.is_none()).count();
    let series = nees_series(results);
    let (lo, hi) = nees_band(results.len());
    let total = series.len();
    let pass = series.iter().filter(|(_, x)| (lo..=hi).contains(x)).count();
    let sum: f64 = series.iter().map(|(_, x)| x).sum();
    (m.nees_pass, m.nees_mean) = if total > 0 {
        (pass as f64 / total as f64, sum / total as f64)
    } else {
        (f64::NAN, f64::NAN)
    };
    m
}
