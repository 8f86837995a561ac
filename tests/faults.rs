//! The estimator under each injected fault (`simulate --fault`, then `estimate`): no NaN, the
//! health flag raised while a corrupting fault lasts, recovery after it ends, benign faults
//! leaving it healthy; and the faults themselves: listed in the faults CSV, reproducible, doing
//! to the frames what they say. The figures are in docs/FAULTS.md.

mod common;

use common::{canekf, col, read_csv, run_ok};
use std::path::Path;

/// Snow, 20 m/s: a 10.8 s stop, faults in [2, 3) s (bursts, stalls and bus-off [2, 2.5)).
const SCENARIO: [&str; 6] = ["--surface", "snow", "--v0", "20", "--seed", "4"];

struct Run {
    /// Track rows: (t, v, health ok, any NaN).
    rows: Vec<(f64, f64, bool, bool)>,
    end: f64,
    faults: (Vec<String>, Vec<Vec<f64>>),
}

fn run(dir: &Path, fault: &[&str]) -> Run {
    let log = dir.join("f.log");
    let truth = dir.join("t.csv");
    let track = dir.join("track.csv");
    let _ = std::fs::remove_file(dir.join("t.faults.csv"));
    run_ok(
        canekf()
            .args(["simulate", "-q"])
            .args(SCENARIO)
            .args(fault)
            .arg("-o")
            .arg(&log)
            .arg("--truth")
            .arg(&truth),
    );
    run_ok(
        canekf()
            .args(["estimate", "-q"])
            .arg(&log)
            .arg("-o")
            .arg(&track),
    );
    let text = std::fs::read_to_string(&track).unwrap();
    let mut r = csv::Reader::from_reader(text.as_bytes());
    let h: Vec<String> = r.headers().unwrap().iter().map(String::from).collect();
    let (it, iv, ih, is) = (
        col(&h, "t"),
        col(&h, "v"),
        col(&h, "health"),
        col(&h, "surface"),
    );
    let rows = r
        .records()
        .map(|rec| {
            let rec = rec.unwrap();
            let nan = rec
                .iter()
                .enumerate()
                .filter(|(i, _)| *i != ih && *i != is)
                .any(|(_, f)| {
                    !f.is_empty() && f.parse::<f64>().map(|x| x.is_nan()).unwrap_or(true)
                });
            (
                rec[it].parse().unwrap(),
                rec[iv].parse().unwrap(),
                &rec[ih] == "ok",
                nan,
            )
        })
        .collect();
    let (th, trows) = read_csv(&truth);
    let end = trows.last().unwrap()[col(&th, "t")];
    let fp = dir.join("t.faults.csv");
    let faults = if fp.exists() {
        read_csv(&fp)
    } else {
        (vec![], vec![])
    };
    Run { rows, end, faults }
}

/// Fraction of rows in [a, b) flagged unhealthy.
fn unhealthy(r: &Run, a: f64, b: f64) -> f64 {
    let w: Vec<_> = r.rows.iter().filter(|x| x.0 >= a && x.0 < b).collect();
    assert!(!w.is_empty(), "no rows in [{a}, {b})");
    w.iter().filter(|x| !x.2).count() as f64 / w.len() as f64
}

/// A fault the estimate must notice: unhealthy for most of the window (or of the second after
/// it, for faults whose effect shows when they end), healthy again in the last 3 s.
/// (A stall is a gap now: `gaps_are_flagged_until_the_filter_reconverges`.)
const CORRUPTING: [(&str, &str); 3] = [
    ("stuck", "stuck@2-3,signal=WheelSpeeds.WheelSpeed_FL"),
    ("saturate", "saturate@2-3,signal=WheelSpeeds.WheelSpeed_FL"),
    ("bitflip", "bitflip@2-3,probability=0.3,message=WheelSpeeds"),
];

/// Faults the filter rides through: healthy throughout.
const BENIGN: [(&str, &str); 6] = [
    ("drop", "drop@2-3,probability=0.3"),
    ("duplicate", "duplicate@2-3,probability=0.3"),
    ("reorder", "reorder@2-3,probability=0.3"),
    ("jitter", "jitter@2-3,sd_us=2000"),
    ("error-frames", "error-frames@2-3,rate_hz=100"),
    (
        "bitflip, brake message",
        "bitflip@2-3,probability=0.05,message=Brake",
    ),
];

#[test]
fn the_estimator_flags_corrupting_faults_and_recovers() {
    let tmp = tempfile::tempdir().unwrap();
    let clean = run(tmp.path(), &[]);
    assert!(clean.rows.iter().all(|r| !r.3));
    let clean_window = unhealthy(&clean, 2.0, 4.0);
    assert!(clean_window < 0.02, "no fault: {clean_window}");
    for (name, spec) in CORRUPTING {
        let r = run(tmp.path(), &["--fault", spec]);
        assert!(r.rows.iter().all(|x| !x.3), "{name}: NaN in the track");
        let during = unhealthy(&r, 2.0, 3.0).max(unhealthy(&r, 3.0, 4.0));
        let last = unhealthy(&r, r.end - 3.0, r.end);
        eprintln!("{name}: unhealthy {during:.2} in/after the window, {last:.2} in the last 3 s");
        assert!(during > 0.4, "{name}: health not raised ({during})");
        assert!(last < 0.1, "{name}: not recovered ({last})");
        assert!(r.rows.last().unwrap().2, "{name}: unhealthy at the end");
        // Listed with its window and how many frames it touched.
        let (h, rows) = &r.faults;
        assert_eq!(rows.len(), 1, "{name}");
        assert_eq!(rows[0][col(h, "start")], 2.0);
        assert!(rows[0][col(h, "frames")] > 10.0, "{name}: {rows:?}");
    }
}

/// Gaps (no frame for 0.5 s): the filter predicts across them, its σ grows, and the rows from
/// the first measurement after the gap are flagged until it has re-converged; the speed error
/// stays at the level of a prediction (not the 0.72 m/s of a re-initialisation), for every
/// filter. A stall is a gap whose frames come late, bunched: only the latest are used.
#[test]
fn gaps_are_flagged_until_the_filter_reconverges() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let filters: [&[&str]; 3] = [
        &[],
        &["--filter", "paper", "--surface", "snow"],
        &["--vehicle", "car"],
    ];
    for spec in ["burst@2-2.5", "bus-off@2-2.5", "stall@2-2.5"] {
        let (log, truth) = (d.join("g.log"), d.join("g.csv"));
        run_ok(
            canekf()
                .args(["simulate", "-q"])
                .args(SCENARIO)
                .args(["--fault", spec, "-o"])
                .arg(&log)
                .arg("--truth")
                .arg(&truth),
        );
        let (th, tt) = read_csv(&truth);
        let v_true = |t: f64| {
            let i = tt.partition_point(|r| r[col(&th, "t")] < t - 1e-7);
            tt[i.min(tt.len() - 1)][col(&th, "v")]
        };
        for f in filters {
            let (track, summary) = (d.join("g.track.csv"), d.join("g.json"));
            run_ok(
                canekf()
                    .args(["estimate", "-q"])
                    .args(f)
                    .arg(&log)
                    .arg("-o")
                    .arg(&track)
                    .arg("--summary")
                    .arg(&summary),
            );
            let s: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
            let (h, rows) = read_csv(&track);
            let (it, iv, iw) = (col(&h, "t"), col(&h, "v"), col(&h, "v_sd"));
            let text_cols = [col(&h, "surface"), col(&h, "health")];
            assert!(
                rows.iter().all(|r| r
                    .iter()
                    .enumerate()
                    .all(|(i, x)| text_cols.contains(&i) || !x.is_nan())),
                "{spec} {f:?}: NaN"
            );
            // No row inside the gap; the first after it is flagged.
            assert!(!rows.iter().any(|r| r[it] >= 2.01 && r[it] < 2.5), "{spec}");
            let health = std::fs::read_to_string(&track).unwrap();
            let first_after = health
                .lines()
                .skip(1)
                .find(|l| l.split(',').next().unwrap().parse::<f64>().unwrap() >= 2.5)
                .unwrap();
            assert!(
                first_after.ends_with("not-converged"),
                "{spec} {f:?}: {first_after}"
            );
            let (gaps, flagged) = (
                s["measurement_gaps"].as_u64().unwrap(),
                s["gap_flagged_rows"].as_u64().unwrap(),
            );
            // One gap; re-converged (the monitor's flag released) within 1 s (100 rows; the
            // count leaves out rows the filter flagged itself, as the paper filter does here).
            assert_eq!(gaps, 1, "{spec} {f:?}");
            assert!(flagged < 100, "{spec} {f:?}: {flagged} rows");
            // The braking event across the gap is not converged, and says how much of it: the
            // share of its rows the track flags. (The car filter, given this quarter log's
            // single brake channel, sees no braking event.)
            let across =
                s["events"].as_array().unwrap().iter().find(|e| {
                    e["start"].as_f64().unwrap() <= 2.5 && e["end"].as_f64().unwrap() >= 2.5
                });
            if let Some(ev) = across {
                assert_eq!(ev["health"], "not-converged", "{spec} {f:?}");
                let (a, b) = (ev["start"].as_f64().unwrap(), ev["end"].as_f64().unwrap());
                let in_ev: Vec<&str> = health
                    .lines()
                    .skip(1)
                    .filter(|l| {
                        let t = l.split(',').next().unwrap().parse::<f64>().unwrap();
                        t >= a - 1e-9 && t <= b + 1e-9
                    })
                    .collect();
                let bad = in_ev
                    .iter()
                    .filter(|l| l.ends_with("not-converged"))
                    .count();
                let frac = ev["unhealthy_fraction"].as_f64().unwrap();
                let want = bad as f64 / in_ev.len() as f64;
                eprintln!(
                    "{spec} {f:?}: event {a:.2}–{b:.2} s, {frac:.3} of its rows flagged ({bad} of {})",
                    in_ev.len()
                );
                assert!(
                    frac > 0.0 && (frac - want).abs() <= 0.01,
                    "{spec} {f:?}: {frac} against the track's {want}"
                );
            } else {
                assert!(
                    f.contains(&"car"),
                    "{spec} {f:?}: no event across the gap: {s}"
                );
            }
            // The prediction across the gap is honest: the speed error within 3σ (+ the
            // filter's no-fault error), and small.
            let mut worst: f64 = 0.0;
            for r in rows.iter().filter(|r| r[it] >= 2.5 && r[it] < 3.5) {
                let e = (r[iv] - v_true(r[it])).abs();
                assert!(
                    e < 3.0 * r[iw] + 0.1,
                    "{spec} {f:?}: t {} error {e} σ {}",
                    r[it],
                    r[iw]
                );
                worst = worst.max(e);
            }
            eprintln!(
                "{spec} {f:?}: {flagged} rows flagged, max |v error| {worst:.2} m/s after the gap"
            );
            assert!(worst < 0.35, "{spec} {f:?}: {worst}");
        }
        // The default filter: healthy again from 1 s after the gap to the end.
        let track = d.join("g.track.csv");
        run_ok(
            canekf()
                .args(["estimate", "-q"])
                .arg(&log)
                .arg("-o")
                .arg(&track),
        );
        let text = std::fs::read_to_string(&track).unwrap();
        let late_bad = text
            .lines()
            .skip(1)
            .filter(|l| l.split(',').next().unwrap().parse::<f64>().unwrap() >= 3.5)
            .filter(|l| !l.ends_with(",ok"))
            .count();
        assert_eq!(late_bad, 0, "{spec}: unhealthy after re-converging");
    }
}

#[test]
fn the_estimator_rides_through_benign_faults() {
    let tmp = tempfile::tempdir().unwrap();
    let clean = run(tmp.path(), &[]);
    let v_end = clean.rows.last().unwrap().1;
    for (name, spec) in BENIGN {
        let r = run(tmp.path(), &["--fault", spec]);
        assert!(r.rows.iter().all(|x| !x.3), "{name}: NaN in the track");
        let u = unhealthy(&r, 2.0, 4.0);
        eprintln!("{name}: unhealthy {u:.2} in [2, 4) s");
        assert!(u < 0.05, "{name}: unhealthy {u}");
        let last = r.rows.last().unwrap();
        assert!(last.2, "{name}: unhealthy at the end");
        assert!(
            (last.1 - v_end).abs() < 0.1,
            "{name}: v {} vs {v_end}",
            last.1
        );
        assert!(r.faults.1[0][col(&r.faults.0, "frames")] > 0.0, "{name}");
    }
}

/// A logger clock stepping forward by 0.5 s looks like a 0.5 s gap: the filter predicts 0.5 s
/// of braking that did not happen and flags itself (NIS far out of band) — flagged, no NaN.
/// Its recovery is slow (the bank stays flagged for most of the rest of the stop:
/// docs/FAULTS.md), so it is not asserted here.
#[test]
fn a_forward_clock_step_is_flagged() {
    let tmp = tempfile::tempdir().unwrap();
    let r = run(tmp.path(), &["--fault", "clock-step@2,step_s=0.5"]);
    assert!(r.rows.iter().all(|x| !x.3));
    let u = unhealthy(&r, 2.5, 3.5);
    assert!(u > 0.9, "{u}");
}

/// A logger clock stepping back by 0.5 s: the pipeline drops the measurements whose time runs
/// backwards, and then the filter does not become healthy again (docs/FAULTS.md).
#[test]
fn the_estimator_recovers_from_a_backward_clock_step() {
    let tmp = tempfile::tempdir().unwrap();
    let r = run(tmp.path(), &["--fault", "clock-step@2,step_s=-0.5"]);
    assert!(r.rows.iter().all(|x| !x.3));
    assert!(unhealthy(&r, r.end - 3.5, r.end - 0.5) < 0.1);
}

#[test]
fn a_backward_clock_step_gives_no_nan() {
    let tmp = tempfile::tempdir().unwrap();
    let r = run(tmp.path(), &["--fault", "clock-step@2,step_s=-0.5"]);
    assert!(r.rows.len() > 500 && r.rows.iter().all(|x| !x.3));
}

/// candump lines → (t, id, data).
fn frames(p: &Path) -> Vec<(f64, String, String)> {
    std::fs::read_to_string(p)
        .unwrap()
        .lines()
        .map(|l| {
            let mut it = l.split_whitespace();
            let t = it.next().unwrap().trim_matches(|c| c == '(' || c == ')');
            let f = it.nth(1).unwrap();
            let (id, d) = f.split_once('#').unwrap();
            (t.parse().unwrap(), id.to_string(), d.to_string())
        })
        .collect()
}

#[test]
fn faults_do_what_they_say_and_are_reproducible() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let sim = |name: &str, extra: &[&str]| {
        let p = d.join(name);
        run_ok(
            canekf()
                .args(["simulate", "-q", "--duration", "4"])
                .args(extra)
                .arg("-o")
                .arg(&p),
        );
        p
    };
    let clean = frames(&sim("clean.log", &[]));
    // A burst removes every frame of its window, and nothing else.
    let burst = frames(&sim("burst.log", &["--fault", "burst@1-1.5"]));
    let inside = |f: &&(f64, String, String)| f.0 >= 1.0 && f.0 < 1.5;
    assert_eq!(burst.iter().filter(inside).count(), 0);
    assert_eq!(
        burst.len(),
        clean.len() - clean.iter().filter(inside).count()
    );
    // A stall releases its frames at the end, 20 µs apart, in their order.
    let stall = frames(&sim("stall.log", &["--fault", "stall@1-1.5"]));
    assert_eq!(stall.len(), clean.len());
    let held: Vec<_> = clean.iter().filter(inside).collect();
    let k = stall.iter().position(|f| f.0 >= 1.5).unwrap();
    for (j, h) in held.iter().enumerate() {
        let s = &stall[k + j];
        assert_eq!((&s.1, &s.2), (&h.1, &h.2));
        assert!((s.0 - (1.5 + 20e-6 * j as f64)).abs() < 1e-6, "{s:?}");
    }
    // A clock step shifts everything after it by the step.
    let step = frames(&sim("step.log", &["--fault", "clock-step@1,step_s=2.5"]));
    for (a, b) in clean.iter().zip(&step) {
        let want = if a.0 >= 1.0 { a.0 + 2.5 } else { a.0 };
        assert!((b.0 - want).abs() < 1e-6 && a.2 == b.2);
    }
    // Random faults: the same seed gives the same log, another seed another.
    let f = ["--fault", "drop@0-4,probability=0.2"];
    let a = std::fs::read(sim("a.log", &f)).unwrap();
    let b = std::fs::read(sim("b.log", &f)).unwrap();
    let c = std::fs::read(sim("c.log", &[&f[..], &["--seed", "9"]].concat())).unwrap();
    assert_eq!(a, b);
    assert_ne!(a, c);
    let n = frames(&d.join("a.log")).len() as f64;
    let dropped = 1.0 - n / clean.len() as f64;
    assert!((dropped - 0.2).abs() < 0.03, "{dropped}");
}

/// Bit flips on a Toyota DBC: with `checksum = stale` every flipped frame fails opendbc's
/// checksum (computed here), with `fixed` none does; the faults CSV counts the noticed ones.
#[test]
fn bit_flips_are_noticed_by_the_checksum_only_when_stale() {
    use canekf::sim::bus::ChecksumScheme;
    let tmp = tempfile::tempdir().unwrap();
    let dbc = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/real/toyota_rav4_2019.dbc");
    let faults_toml = tmp.path().join("faults.toml");
    for (mode, expect_bad) in [("stale", true), ("fixed", false)] {
        std::fs::write(
            &faults_toml,
            format!(
                "[[fault]]\nkind = \"bitflip\"\nstart = 0.5\nend = 1.5\nprobability = 1.0\nmessage = \"STEERING_LKA\"\nchecksum = \"{mode}\"\n"
            ),
        )
        .unwrap();
        let log = tmp.path().join("flip.log");
        let list = tmp.path().join("flip.faults.csv");
        run_ok(
            canekf()
                .args(["simulate", "-q", "--dbc"])
                .arg(&dbc)
                .args([
                    "--wheel-speed",
                    "WHEEL_SPEEDS.WHEEL_SPEED_FL",
                    "--duration",
                    "2",
                    "--faults",
                ])
                .arg(&faults_toml)
                .arg("--faults-out")
                .arg(&list)
                .arg("-o")
                .arg(&log),
        );
        let mut bad = 0;
        let mut total = 0;
        for (_, id, data) in frames(&log) {
            if id != "2E4" {
                continue;
            }
            let bytes: Vec<u8> = (0..data.len() / 2)
                .map(|i| u8::from_str_radix(&data[2 * i..2 * i + 2], 16).unwrap())
                .collect();
            total += 1;
            if ChecksumScheme::Toyota.compute(0x2E4, &bytes) as u8 != *bytes.last().unwrap() {
                bad += 1;
            }
        }
        let (h, rows) = read_csv(&list);
        let (flipped, noticed) = (rows[0][col(&h, "frames")], rows[0][col(&h, "noticed")]);
        eprintln!("{mode}: {flipped} flipped, {noticed} noticed, {bad} of {total} frames bad");
        assert!(flipped > 3.0, "{flipped}");
        if expect_bad {
            assert_eq!(bad as f64, flipped);
            assert_eq!(noticed, flipped);
        } else {
            assert_eq!((bad, noticed), (0, 0.0));
        }
    }
}

/// Bad fault specifications are input errors (exit 2) that say what is wrong, before any file
/// is written.
#[test]
fn bad_faults_are_refused_with_what_was_expected() {
    let tmp = tempfile::tempdir().unwrap();
    let log = tmp.path().join("bad.log");
    let toml = tmp.path().join("bad.toml");
    let cases: [(&[&str], &str); 6] = [
        (&["--fault", "smoke@1-2"], "bus-off"),
        (&["--fault", "drop@2-1"], "before start"),
        (&["--fault", "drop@1-2,probability=3"], "probability"),
        (&["--fault", "stuck@1-2"], "signal"),
        (&["--fault", "stuck@1-2,signal=WheelSpeeds.Nope"], "Nope"),
        (
            &["--fault", "burst@1-2,message=NoSuchMessage"],
            "NoSuchMessage",
        ),
    ];
    for (args, want) in cases {
        let err = common::run_fails(canekf().arg("simulate").args(args).arg("-o").arg(&log), 2);
        assert!(err.contains(want), "{args:?}: {err}");
        assert!(!log.exists(), "{args:?} left {log:?}");
    }
    std::fs::write(
        &toml,
        "[[fault]]\nkind = \"drop\"\nstart = 1\nprobability = \"x\"\n",
    )
    .unwrap();
    let err = common::run_fails(
        canekf()
            .args(["simulate", "--faults"])
            .arg(&toml)
            .arg("-o")
            .arg(&log),
        2,
    );
    assert!(err.contains("bad.toml:4"), "{err}");
    assert!(!log.exists());
}
