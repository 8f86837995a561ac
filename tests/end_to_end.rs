//! simulate → CAN log → DBC decode → estimator → track, through the CLI; and the simulated log
//! read back by independent peers (python-can's candump reader + cantools).

mod common;
use common::{canekf, col, python, read_csv, run_ok};
use std::path::Path;

/// Simulate `surface` (true mass 350 kg) and estimate it with the initial mass guess `guess`,
/// with the paper filter told the road (`known_road`) or the bank finding it.
/// Returns (final mass estimate, final mass sd, true mass, the track's last surface column).
fn simulate_and_estimate(
    dir: &Path,
    surface: &str,
    guess: f64,
    known_road: bool,
) -> (f64, f64, f64, String) {
    let log = dir.join(format!("{surface}.log"));
    let truth = dir.join(format!("{surface}-truth.csv"));
    let track = dir.join(format!("{surface}-track.csv"));
    run_ok(
        canekf()
            .args(["simulate", "--surface", surface, "--seed", "11", "-o"])
            .arg(&log)
            .arg("--truth")
            .arg(&truth),
    );
    let car = dir.join("car.toml");
    std::fs::write(&car, format!("mass_kg = {guess:?}\n")).unwrap();
    let mut cmd = canekf();
    cmd.arg("estimate").arg(&log);
    if known_road {
        cmd.args(["--filter", "paper", "--surface", surface]);
    }
    run_ok(cmd.arg("--vehicle").arg(&car).arg("-o").arg(&track));
    let (h, rows) = read_csv(&track);
    let (th, trows) = read_csv(&truth);
    assert_eq!(
        rows.len(),
        trows.len(),
        "one track row per wheel-speed frame"
    );
    let last = rows.last().unwrap();
    let true_mass = trows.last().unwrap()[col(&th, "mass")];
    // Track and truth share the time base.
    assert_eq!(last[col(&h, "t")], trows.last().unwrap()[col(&th, "t")]);
    let text = std::fs::read_to_string(&track).unwrap();
    let surface_col = text
        .lines()
        .last()
        .unwrap()
        .split(',')
        .nth(col(&h, "surface"))
        .unwrap()
        .to_string();
    (
        last[col(&h, "mass")],
        last[col(&h, "mass_sd")],
        true_mass,
        surface_col,
    )
}

#[test]
fn dry_asphalt_mass_within_2_percent_from_30_percent_off() {
    let dir = tempfile::tempdir().unwrap();
    let (m, sd, truth, _) = simulate_and_estimate(dir.path(), "dry-asphalt", 350.0 * 1.3, true);
    let err = (m - truth) / truth;
    eprintln!(
        "dry-asphalt: mass {m:.2} ± {sd:.2} kg, truth {truth}, error {:+.3}%",
        err * 100.0
    );
    assert!(err.abs() < 0.02, "mass {m} vs {truth}");
}

#[test]
fn every_surface_mass_estimate_from_30_percent_off() {
    let dir = tempfile::tempdir().unwrap();
    for s in ["dry-asphalt", "wet-asphalt", "cobblestone", "snow"] {
        for (guess, known) in [(0.7, true), (1.3, true), (0.7, false), (1.3, false)] {
            let (m, sd, truth, road) = simulate_and_estimate(dir.path(), s, 350.0 * guess, known);
            let err = (m - truth) / truth;
            let filter = if known {
                "paper, road given"
            } else {
                "bank, road unknown"
            };
            eprintln!(
                "{s} ({filter}, guess {:+.0}%): mass {m:.2} ± {sd:.2} kg, truth {truth}, error {:+.3}%, road {road}",
                (guess - 1.0) * 100.0,
                err * 100.0
            );
            assert!(m.is_finite() && sd.is_finite() && sd > 0.0);
            assert!(err.abs() < 0.02, "{s} ({filter}): mass {m} vs {truth}");
            assert_eq!(road, s, "{filter}: road class");
        }
    }
}

#[test]
fn same_seed_gives_byte_identical_output() {
    let dir = tempfile::tempdir().unwrap();
    let mut outs = Vec::new();
    for i in 0..2 {
        let log = dir.path().join(format!("{i}.log"));
        let truth = dir.path().join(format!("{i}.csv"));
        run_ok(
            canekf()
                .args(["simulate", "--seed", "5", "-o"])
                .arg(&log)
                .arg("--truth")
                .arg(&truth),
        );
        outs.push((std::fs::read(&log).unwrap(), std::fs::read(&truth).unwrap()));
    }
    assert!(!outs[0].0.is_empty());
    assert_eq!(outs[0], outs[1]);
    let log = dir.path().join("other.log");
    run_ok(canekf().args(["simulate", "--seed", "6", "-o"]).arg(&log));
    assert_ne!(std::fs::read(&log).unwrap(), outs[0].0);
}

/// The simulated log, read by python-can's candump reader and decoded by cantools with the
/// bundled DBC, gives the wheel speeds the simulator produced, within the DBC's quantisation.
#[test]
fn simulated_log_reads_back_in_cantools() {
    let Some(py) = python("simulated_log_reads_back_in_cantools") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("run.log");
    let args = [
        "canekf",
        "simulate",
        "--surface",
        "wet-asphalt",
        "--seed",
        "3",
        "-o",
    ];
    run_ok(canekf().args(&args[1..]).arg(&log));

    // What the simulator produced before quantisation, through the library with the same
    // arguments.
    let cli =
        <canekf::cli::Cli as clap::Parser>::try_parse_from(args.iter().copied().chain(["x.log"]))
            .unwrap();
    let canekf::cli::Command::Simulate(a) = cli.command else {
        panic!("not simulate")
    };
    let vehicle = canekf::vehicle::Vehicle::default();
    let cfg = a.config(&vehicle).unwrap();
    let mut wheel = Vec::new();
    canekf::sim::run(
        &cfg,
        &vehicle,
        &mut |s| {
            if s.kind == canekf::sim::SensorKind::WheelSpeeds {
                wheel.push(*s)
            }
        },
        &mut |_| {},
    )
    .unwrap();

    let script = r#"
import sys, can, cantools
db = cantools.database.load_file(sys.argv[1])
msg = db.get_message_by_name("WheelSpeeds")
for m in can.CanutilsLogReader(sys.argv[2]):
    if m.arbitration_id == msg.frame_id and not m.is_extended_id:
        d = msg.decode(m.data)
        print("%.6f,%r,%r,%r,%r" % (m.timestamp, d["WheelSpeed_FL"], d["WheelSpeed_FR"], d["WheelSpeed_RL"], d["WheelSpeed_RR"]))
"#;
    let dbc = Path::new(env!("CARGO_MANIFEST_DIR")).join("dbc/canekf.dbc");
    let out = run_ok(
        std::process::Command::new(py)
            .arg("-c")
            .arg(script)
            .arg(&dbc)
            .arg(&log),
    );
    let rows: Vec<Vec<f64>> = out
        .lines()
        .map(|l| l.split(',').map(|f| f.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), wheel.len(), "frame count");
    let lsb = 0.01;
    for (r, s) in rows.iter().zip(&wheel) {
        assert!((r[0] - s.t).abs() < 1e-6, "timestamp {} vs {}", r[0], s.t);
        for i in 0..4 {
            assert!(
                (r[1 + i] - s.values[i]).abs() <= lsb / 2.0 + 1e-9,
                "t={} wheel {i}: cantools {} vs simulated {}",
                s.t,
                r[1 + i],
                s.values[i]
            );
        }
    }
}

/// The committed sample logs are exactly what `sample_logs/make.sh` makes with this build.
#[test]
fn sample_logs_are_reproducible() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = tempfile::tempdir().unwrap();
    let runs = [
        ("dry-asphalt", 1, "log"),
        ("wet-asphalt", 2, "log"),
        ("cobblestone", 3, "log"),
        ("snow", 4, "log"),
        ("dry-asphalt", 1, "asc"),
    ];
    for (s, seed, ext) in runs {
        let log = dir.path().join(format!("{s}.{ext}"));
        let truth = dir.path().join(format!("{s}-truth.csv"));
        run_ok(
            canekf()
                .args(["simulate", "--surface", s, "--seed", &seed.to_string()])
                .args(["--duration", "20", "-o"])
                .arg(&log)
                .arg("--truth")
                .arg(&truth),
        );
        let committed = root.join("sample_logs").join(format!("{s}.{ext}"));
        assert!(
            std::fs::read(&log).unwrap() == std::fs::read(&committed).unwrap(),
            "{} differs from what `canekf simulate` makes now: run sample_logs/make.sh",
            committed.display()
        );
        let committed = root.join("sample_logs").join(format!("{s}-truth.csv"));
        assert!(std::fs::read(&truth).unwrap() == std::fs::read(&committed).unwrap());
        assert!(std::fs::metadata(&committed).unwrap().len() <= 200_000);
    }
}
