//! `canekf validate` from the command line.

use assert_cmd::Command;

#[test]
fn validate_json_reports_every_figure() {
    let out = Command::cargo_bin("canekf")
        .unwrap()
        .args([
            "validate",
            "--runs",
            "2",
            "--surface",
            "dry-asphalt",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON on stdout");
    let rows = v.as_array().unwrap();
    assert_eq!(rows.len(), 1);
    let r = &rows[0];
    assert_eq!(r["surface"], "dry-asphalt");
    assert_eq!(r["runs"], 2);
    assert_eq!(r["class_ok_end"], 1.0);
    let rmse = r["mass_rmse_pct"].as_array().unwrap();
    assert_eq!(rmse.len(), 4);
    assert!(rmse[2].as_f64().unwrap() < 0.5, "{r}");
    for k in ["mu_rmse", "v_rmse", "slip_rmse", "nees_pass", "nis_pass"] {
        assert!(r[k].as_f64().unwrap().is_finite(), "{k}: {r}");
    }
}

#[test]
fn validate_table_and_bad_arguments() {
    let out = Command::cargo_bin("canekf")
        .unwrap()
        .args([
            "validate",
            "--runs",
            "1",
            "--surface",
            "snow",
            "--filter",
            "paper",
        ])
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("filter Paper"), "{text}");
    assert!(text.lines().any(|l| l.starts_with("snow ")), "{text}");

    let out = Command::cargo_bin("canekf")
        .unwrap()
        .args(["validate", "--runs", "0"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--runs"));

    let out = Command::cargo_bin("canekf")
        .unwrap()
        .args(["validate", "--sensors", "accel"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("wheel-speeds"));
}
