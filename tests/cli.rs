//! The command line: help with examples, exit codes, error messages.

mod common;
use common::canekf;

#[test]
fn every_subcommand_help_shows_an_example() {
    let out = canekf().arg("--help").output().unwrap();
    assert!(out.status.success());
    let top = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(top.contains("Examples:"), "{top}");
    // Every listed subcommand has an example in its own help.
    let subs: Vec<String> = top
        .lines()
        .skip_while(|l| !l.starts_with("Commands:"))
        .skip(1)
        .take_while(|l| l.starts_with("  "))
        .filter_map(|l| l.split_whitespace().next().map(String::from))
        .filter(|s| s != "help")
        .collect();
    assert!(subs.len() >= 2, "{subs:?}");
    for s in subs {
        let out = canekf().args([s.as_str(), "--help"]).output().unwrap();
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(out.status.success(), "{s} --help");
        assert!(
            text.contains(&format!("canekf {s}")),
            "`canekf {s} --help` shows no example:\n{text}"
        );
    }
}

#[test]
fn estimate_help_prints_vehicle_defaults() {
    let out = canekf().args(["estimate", "--help"]).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    let d = canekf::vehicle::Vehicle::default();
    for (k, v) in [
        ("wheel_radius_m", d.wheel_radius_m),
        ("wheel_inertia_kg_m2", d.wheel_inertia_kg_m2),
        ("brake_gain_nm_per_bar", d.brake_gain_nm_per_bar),
        ("mass_kg", d.mass_kg),
        ("mass_sd_kg", d.mass_sd_kg),
    ] {
        assert!(
            text.contains(&format!("{k} = {v:?}")),
            "estimate --help lacks `{k} = {v:?}`:\n{text}"
        );
    }
}

#[test]
fn bad_usage_exits_2() {
    let out = canekf().args(["estimate"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let out = canekf()
        .args(["simulate", "--surface", "ice"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("dry-asphalt"), "{err}");
}

#[test]
fn missing_log_is_a_clear_input_error() {
    let out = canekf()
        .args(["estimate", "/nonexistent/run.log"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("/nonexistent/run.log"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn bad_vehicle_file_names_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let v = dir.path().join("car.toml");
    std::fs::write(&v, "mass_kg = 300.0\nwheel_radius_m = \"big\"\n").unwrap();
    let out = canekf()
        .args(["simulate", "-o"])
        .arg(dir.path().join("x.log"))
        .arg("--vehicle")
        .arg(&v)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("car.toml:2:"), "{err}");
}

#[test]
fn bad_sensor_option_is_usage_error() {
    let out = canekf()
        .args(["simulate", "--noise", "wheel-speeds=abc"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("not a number"), "{err}");
}
