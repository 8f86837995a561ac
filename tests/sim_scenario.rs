//! `canekf simulate --scenario`: the flags and their scenario give identical logs; the sample
//! scenarios reproduce the committed logs; cantools decodes them to the truth; bad files name
//! their line.

mod common;
use common::*;
use std::path::Path;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// `canekf simulate --scenario PATH EXTRA… -o -`, which must fail with exit 2: its stderr.
fn scenario_fails(path: &Path, extra: &[&str]) -> String {
    run_fails(
        canekf()
            .args(["simulate", "--scenario"])
            .arg(path)
            .args(extra)
            .args(["-o", "-"]),
        2,
    )
}

#[test]
fn flags_and_the_equivalent_scenario_give_identical_logs() {
    let dir = tempfile::tempdir().unwrap();
    let cases: [(&[&str], &str); 3] = [
        (
            &["--surface", "snow", "--mass", "420", "--seed", "7"],
            r#"plant = "quarter"
seed = 7
mass_kg = 420
[road]
surface = "snow"
[[phase]]
kind = "brake"
mode = "slip"
target_slip = 0.04
"#,
        ),
        (
            &[
                "--brake",
                "ramp",
                "--ramp-rate",
                "60",
                "--brake-onset",
                "0.5",
                "--v0",
                "20",
                "--duration",
                "4",
                "--sensors",
                "wheel-speeds,brake,accel,vehicle-speed",
                "--rate",
                "vehicle-speed=10",
                "--noise",
                "accel=0.2",
                "--friction-scale",
                "0.9",
                "--v-stop",
                "2",
            ],
            r#"plant = "quarter"
seed = 1
v0 = 20
duration_s = 4
[road]
friction_scale = 0.9
[[sensor]]
kind = "wheel-speeds"
[[sensor]]
kind = "brake"
[[sensor]]
kind = "accel"
noise_sd = 0.2
[[sensor]]
kind = "vehicle-speed"
rate_hz = 10
[[phase]]
kind = "cruise"
duration_s = 0.5
[[phase]]
kind = "brake"
mode = "ramp"
rate = 60
until_speed = 2
"#,
        ),
        (
            &[
                "--brake",
                "decel",
                "--decel",
                "3",
                "--surface",
                "wet-asphalt",
            ],
            r#"plant = "quarter"
seed = 1
[road]
surface = "wet-asphalt"
[[phase]]
kind = "brake"
mode = "decel"
decel = 3
"#,
        ),
    ];
    for (i, (flags, scenario)) in cases.iter().enumerate() {
        let a = dir.path().join(format!("flags{i}.log"));
        let at = dir.path().join(format!("flags{i}.csv"));
        run_ok(
            canekf()
                .arg("simulate")
                .args(*flags)
                .arg("-o")
                .arg(&a)
                .arg("--truth")
                .arg(&at),
        );
        let sc = dir.path().join(format!("s{i}.toml"));
        std::fs::write(&sc, scenario).unwrap();
        let b = dir.path().join(format!("scenario{i}.log"));
        let bt = dir.path().join(format!("scenario{i}.csv"));
        run_ok(
            canekf()
                .args(["simulate", "--scenario"])
                .arg(&sc)
                .arg("-o")
                .arg(&b)
                .arg("--truth")
                .arg(&bt),
        );
        let (la, lb) = (std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
        assert!(la.len() > 1000, "case {i}: log too short");
        assert!(
            la == lb,
            "case {i}: the flags' log and the scenario's differ"
        );
        assert!(std::fs::read(&at).unwrap() == std::fs::read(&bt).unwrap());
    }
}

const SAMPLES: [&str; 3] = ["city", "motorway", "split-road"];

#[test]
fn sample_scenarios_reproduce_the_committed_logs() {
    let dir = tempfile::tempdir().unwrap();
    for s in SAMPLES {
        let log = dir.path().join(format!("{s}.log"));
        let truth = dir.path().join(format!("{s}-truth.csv"));
        run_ok(
            canekf()
                .args(["simulate", "--scenario"])
                .arg(root().join(format!("sample_logs/scenarios/{s}.toml")))
                .arg("-o")
                .arg(&log)
                .arg("--truth")
                .arg(&truth),
        );
        for (made, name) in [
            (&log, format!("{s}.log")),
            (&truth, format!("{s}-truth.csv")),
        ] {
            let committed = root().join("sample_logs/scenarios").join(&name);
            assert!(
                std::fs::read(made).unwrap() == std::fs::read(&committed).unwrap(),
                "{} differs from what `canekf simulate --scenario` makes now: run sample_logs/make.sh",
                committed.display()
            );
        }
    }
}

#[test]
fn the_city_drive_has_five_stops_and_its_load_change() {
    let (h, rows) = read_csv(&root().join("sample_logs/scenarios/city-truth.csv"));
    let (v, m) = (col(&h, "v"), col(&h, "mass"));
    let mut stops = 0;
    let mut moving = false;
    for r in &rows {
        if r[v] > 1.0 {
            moving = true;
        } else if moving && r[v] == 0.0 {
            moving = false;
            stops += 1;
        }
    }
    assert_eq!(stops, 5);
    assert_eq!(rows[0][m], 1500.0);
    assert_eq!(rows.last().unwrap()[m], 1740.0);
}

#[test]
fn cantools_decodes_the_scenario_logs_to_the_truth() {
    let Some(py) = python("cantools_decodes_the_scenario_logs_to_the_truth") else {
        return;
    };
    // cantools decodes every frame with the bundled DBC; its mean front-left road speed of the
    // city drive (km/h) and its a_x must match the truth's ω_FL·r·3.6 and a_x + bias.
    let script = r#"
import sys, cantools, csv
db = cantools.database.load_file(sys.argv[1])
for path in sys.argv[2:]:
    n, kph, ax = 0, [], []
    for line in open(path):
        ts, iface, frame = line.split()
        fid, data = frame.split('#')
        m = db.get_message_by_frame_id(int(fid, 16))
        d = m.decode(bytes.fromhex(data))
        n += 1
        if m.name == 'WheelSpeedsKph':
            kph.append(d['WheelSpeedKph_FL'])
        if m.name == 'LongAccel':
            ax.append(d['LongAccel'])
    mean = lambda x: sum(x) / len(x) if x else float('nan')
    print(n, len(kph), mean(kph), len(ax), mean(ax))
"#;
    let logs: Vec<_> = SAMPLES
        .iter()
        .map(|s| root().join(format!("sample_logs/scenarios/{s}.log")))
        .collect();
    let out = run_ok(
        std::process::Command::new(py)
            .arg("-c")
            .arg(script)
            .arg(root().join("dbc/canekf.dbc"))
            .args(&logs),
    );
    let lines: Vec<Vec<f64>> = out
        .lines()
        .map(|l| l.split_whitespace().map(|x| x.parse().unwrap()).collect())
        .collect();
    assert_eq!(lines.len(), 3);
    for (l, path) in lines.iter().zip(&logs) {
        let text = std::fs::read_to_string(path).unwrap();
        assert_eq!(l[0] as usize, text.lines().count(), "{}", path.display());
    }
    let (h, rows) = read_csv(&root().join("sample_logs/scenarios/city-truth.csv"));
    let (w, ax) = (col(&h, "omega_fl"), col(&h, "a_x"));
    let n = rows.len() as f64;
    let kph = rows.iter().map(|r| r[w] * 0.31 * 3.6).sum::<f64>() / n;
    let a = rows.iter().map(|r| r[ax]).sum::<f64>() / n + 0.05;
    // 1 % of the wheel-speed frames dropped: the mean moves by far less than 0.1 km/h.
    assert!((lines[0][2] - kph).abs() < 0.1, "{} vs {kph}", lines[0][2]);
    assert!((lines[0][4] - a).abs() < 0.01, "{} vs {a}", lines[0][4]);
    // The truth has every 10th of the 5895 wheel-speed instants (117.9 s at 50 Hz); 1 % of the
    // frames are dropped.
    assert_eq!(rows.len(), 590);
    let instants = 5895.0;
    assert!(
        lines[0][1] < instants && lines[0][1] > 0.97 * instants,
        "{}",
        lines[0][1]
    );
}

#[test]
fn bad_scenarios_name_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bad.toml");
    std::fs::write(
        &p,
        "plant = \"car\"\n\n[[phase]]\nkind = \"brake\"\nmode = \"decel\"\ndecel = -2\n",
    )
    .unwrap();
    let err = scenario_fails(&p, &[]);
    assert!(
        err.contains(&format!(
            "{}:3: decel must be a positive number",
            p.display()
        )),
        "{err}"
    );
    let err = scenario_fails(&p, &["--surface", "snow"]);
    assert!(err.contains("cannot be used with"), "{err}");
}

const BRAKE_STOP: &str = r#"plant = "quarter"
seed = 5
[[phase]]
kind = "cruise"
duration_s = 0.3
[[phase]]
kind = "brake"
mode = "decel"
decel = 3
"#;

/// A scenario's `[[fault]]` is the `--fault` of the same spec: the same log (same seed), and
/// it is listed in the faults CSV; a bad fault names the scenario's line.
#[test]
fn scenario_faults_equal_the_fault_flag() {
    let dir = tempfile::tempdir().unwrap();
    let plain = dir.path().join("plain.toml");
    std::fs::write(&plain, BRAKE_STOP).unwrap();
    let faulty = dir.path().join("faulty.toml");
    let fault = "\n[[fault]]\nkind = \"drop\"\nstart = 1.0\nend = 3.0\nprobability = 0.3\n";
    std::fs::write(&faulty, format!("{BRAKE_STOP}{fault}")).unwrap();
    let run = |sc: &Path, name: &str, extra: &[&str]| {
        let log = dir.path().join(format!("{name}.log"));
        let truth = dir.path().join(format!("{name}.csv"));
        run_ok(
            canekf()
                .args(["simulate", "-q", "--scenario"])
                .arg(sc)
                .args(extra)
                .arg("-o")
                .arg(&log)
                .arg("--truth")
                .arg(&truth),
        );
        (
            std::fs::read_to_string(&log).unwrap(),
            dir.path().join(format!("{name}.faults.csv")),
        )
    };
    let (clean, _) = run(&plain, "clean", &[]);
    let (a, a_list) = run(&faulty, "a", &[]);
    let (b, b_list) = run(&plain, "b", &["--fault", "drop@1-3,probability=0.3"]);
    assert!(
        a == b,
        "the scenario's fault and --fault give different logs"
    );
    let (n_clean, n_a) = (clean.lines().count(), a.lines().count());
    assert!(
        n_a < n_clean && n_clean - n_a > 20,
        "the fault dropped {} of {n_clean} frames",
        n_clean - n_a
    );
    let list = std::fs::read_to_string(&a_list).unwrap();
    assert_eq!(list, std::fs::read_to_string(&b_list).unwrap());
    let row: Vec<&str> = list.lines().nth(1).unwrap().split(',').collect();
    assert_eq!(row[0], "drop", "{list}");
    assert_eq!(row[4].parse::<usize>().unwrap(), n_clean - n_a, "{list}");
    // With a --fault as well: both run, the scenario's first (both listed).
    let (_, both) = run(&faulty, "both", &["--fault", "jitter@0-1"]);
    let list = std::fs::read_to_string(&both).unwrap();
    let kinds: Vec<&str> = list
        .lines()
        .skip(1)
        .map(|l| &l[..l.find(',').unwrap()])
        .collect();
    assert_eq!(kinds, ["drop", "jitter"], "{list}");
    // A bad fault names its line of the scenario file.
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, format!("{BRAKE_STOP}{}", fault.replace("0.3", "1.5"))).unwrap();
    let err = scenario_fails(&bad, &[]);
    assert!(
        err.contains(&format!(
            "{}:11: fault 1 (drop): probability",
            bad.display()
        )),
        "{err}"
    );
    std::fs::write(&bad, format!("{BRAKE_STOP}{}", fault.replace("end", "ned"))).unwrap();
    let err = scenario_fails(&bad, &[]);
    assert!(err.contains(&format!("{}:14: ", bad.display())), "{err}");
}

/// The scenario's `seed` drives its faults (and bus) too; `--seed` overrides it.
#[test]
fn the_scenario_seed_drives_the_faults_and_the_flag_overrides_it() {
    let dir = tempfile::tempdir().unwrap();
    let body = |seed: u64| {
        format!(
            "plant = \"quarter\"\nseed = {seed}\nduration_s = 3\n[[phase]]\nkind = \"brake\"\nmode = \"slip\"\ntarget_slip = 0.04\n\
             [[fault]]\nkind = \"drop\"\nstart = 0\nprobability = 0.3\n"
        )
    };
    let sim = |name: &str, seed: u64, flag: Option<&str>| {
        let sc = dir.path().join(format!("{name}.toml"));
        std::fs::write(&sc, body(seed)).unwrap();
        let log = dir.path().join(format!("{name}.log"));
        let mut c = canekf();
        c.args(["simulate", "-q", "--scenario"]).arg(&sc);
        if let Some(s) = flag {
            c.args(["--seed", s]);
        }
        run_ok(c.arg("-o").arg(&log));
        std::fs::read(&log).unwrap()
    };
    let a5 = sim("a5", 5, None);
    let b5 = sim("b5", 5, None);
    let a6 = sim("a6", 6, None);
    assert_eq!(a5, b5);
    assert_ne!(a5, a6, "the scenario's seed must change the faults");
    // The flag wins: seed 6 in the file, --seed 5 given, the log of seed 5.
    assert_eq!(sim("f", 6, Some("5")), a5);
}

/// A quarter-car drive of several phases: cruise → brake to a stop → stand → accelerate →
/// cruise → brake. The truth speed follows the phases (constant in cruise, 0 while standing,
/// rising at the requested acceleration, falling under the brake), the wheel rolls freely
/// outside braking, and `canekf estimate` finds the two braking events in the log.
#[test]
fn the_quarter_car_runs_a_sequence_of_phases() {
    let dir = tempfile::tempdir().unwrap();
    let sc = dir.path().join("drive.toml");
    std::fs::write(
        &sc,
        r#"plant = "quarter"
seed = 3
v0 = 15
[[sensor]]
kind = "wheel-speeds"
[[sensor]]
kind = "brake"
[[sensor]]
kind = "accel"
[[phase]]
kind = "cruise"
duration_s = 1
[[phase]]
kind = "brake"
mode = "decel"
decel = 4
[[phase]]
kind = "stand"
duration_s = 2
[[phase]]
kind = "accelerate"
accel = 2
until_speed = 12
[[phase]]
kind = "cruise"
duration_s = 2
[[phase]]
kind = "brake"
mode = "slip"
target_slip = 0.1
"#,
    )
    .unwrap();
    let log = dir.path().join("drive.log");
    let truth = dir.path().join("truth.csv");
    run_ok(
        canekf()
            .args(["simulate", "--scenario"])
            .arg(&sc)
            .arg("-o")
            .arg(&log)
            .arg("--truth")
            .arg(&truth),
    );
    let (h, rows) = read_csv(&truth);
    let (t, v, w, p) = (
        col(&h, "t"),
        col(&h, "v"),
        col(&h, "omega"),
        col(&h, "brake_pressure"),
    );
    let r = canekf::vehicle::Vehicle::default().wheel_radius_m;
    let at = |x: f64| rows.iter().find(|row| row[t] >= x - 1e-9).unwrap();
    // Cruise at v0, wheel rolling.
    for row in rows.iter().filter(|row| row[t] <= 1.0) {
        assert!((row[v] - 15.0).abs() < 1e-6, "{row:?}");
        assert!((row[w] * r - row[v]).abs() < 1e-3, "{row:?}");
    }
    // Braking at 4 m/s² from 15 m/s: stopped (v < v_stop 1 m/s) after ≈ 3.5 s + the onset.
    let stop = rows.iter().find(|row| row[v] == 0.0).unwrap()[t];
    assert!((4.3..5.2).contains(&stop), "stop at {stop}");
    // Standing still for 2 s.
    for row in rows
        .iter()
        .filter(|row| row[t] > stop && row[t] < stop + 1.99)
    {
        assert_eq!((row[v], row[w]), (0.0, 0.0), "{row:?}");
    }
    // Accelerating at 2 m/s² to 12 m/s (≈ 6 s), the wheel ahead of the car by a traction slip.
    let mid = at(stop + 2.0 + 3.0);
    assert!((mid[v] - 6.0).abs() < 0.6, "{mid:?}");
    assert!(mid[w] * r > mid[v] && mid[w] * r < mid[v] * 1.05, "{mid:?}");
    let go = rows
        .iter()
        .find(|row| row[t] > stop && row[v] >= 12.0)
        .unwrap()[t];
    assert!((go - stop - 2.0 - 6.0).abs() < 0.7, "12 m/s at {go}");
    // Cruising at ≈ 12 m/s with the brake released, then the last stop.
    for row in rows
        .iter()
        .filter(|row| row[t] > go + 0.5 && row[t] < go + 2.0)
    {
        assert!((row[v] - 12.0).abs() < 0.1, "{row:?}");
        assert!((row[w] * r - row[v]).abs() < 0.05 * row[v], "{row:?}");
        assert!(row[p].abs() < 1e-6, "{row:?}");
    }
    let last = rows.last().unwrap();
    assert!(last[v] < 1.2 && last[t] > go + 2.5, "{last:?}");
    // The estimator finds the two braking events.
    let js = dir.path().join("s.json");
    run_ok(
        canekf()
            .arg("estimate")
            .arg(&log)
            .arg("--summary")
            .arg(&js)
            .arg("-o")
            .arg(dir.path().join("track.csv")),
    );
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&js).unwrap()).unwrap();
    let ev = s["events"].as_array().unwrap();
    assert_eq!(ev.len(), 2, "two braking events: {ev:?}");
    let start2 = ev[1]["start"].as_f64().unwrap();
    assert!((start2 - go - 2.0).abs() < 0.3, "{start2} vs {}", go + 2.0);
}

/// What a single tyre cannot do keeps a clear error naming the line.
#[test]
fn the_quarter_car_refuses_what_needs_two_axles() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("split.toml");
    std::fs::write(
        &p,
        "plant = \"quarter\"\n[road]\nsurface = \"dry-asphalt\"\nsurface_right = \"snow\"\n[[phase]]\nkind = \"brake\"\n[[phase]]\nkind = \"stand\"\nduration_s = 1\n",
    )
    .unwrap();
    let err = scenario_fails(&p, &[]);
    assert!(
        err.contains(&format!("{}:2: a split road", p.display())) && err.contains("one tyre"),
        "{err}"
    );
}
