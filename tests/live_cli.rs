//! `canekf monitor` / `canekf replay` on the command line, where no CAN interface is needed:
//! clear errors for missing interfaces and bad flags, and the stdin/file monitor source.

mod common;

use common::{canekf, read_csv, run_ok};
use std::io::Write;
use std::process::Stdio;

fn fails_with(args: &[&str], code: i32, needles: &[&str]) {
    let out = canekf().args(args).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(code), "{args:?}: {err}");
    for n in needles {
        assert!(err.contains(n), "{args:?}: '{n}' not in: {err}");
    }
}

#[test]
fn missing_interface_is_named() {
    fails_with(
        &["monitor", "--iface", "nosuchcan3"],
        1,
        &["'nosuchcan3'", "no such network interface"],
    );
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("a.log");
    std::fs::write(&log, "(1.000000) can0 123#11\n").unwrap();
    let log = log.to_str().unwrap();
    fails_with(
        &["replay", log, "--iface", "nosuchcan4"],
        1,
        &["'nosuchcan4'"],
    );
}

#[test]
fn bad_replay_flags_are_input_errors() {
    fails_with(
        &["replay", "-", "--iface", "vcan0", "--loop", "2"],
        2,
        &["--loop needs a file"],
    );
    fails_with(
        &["replay", "x.log", "--iface", "vcan0", "--loop", "zero"],
        2,
        &["--loop"],
    );
    fails_with(
        &["replay", "x.log", "--iface", "vcan0", "--speed", "0"],
        2,
        &["--speed"],
    );
    fails_with(
        &["replay", "x.log", "--iface", "vcan0", "--ids", "xyz"],
        2,
        &["--ids", "xyz"],
    );
    fails_with(
        &["replay", "x.log", "--map", "can0"],
        2,
        &["LOG_IFACE=IFACE"],
    );
    fails_with(
        &["monitor", "--iface", "vcan0", "--ids", "12G"],
        2,
        &["--ids"],
    );
}

#[test]
fn monitor_reads_stdin_like_estimate() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("run.log");
    run_ok(canekf().args(["simulate", "--seed", "3", "-o"]).arg(&log));
    let est = dir.path().join("est.csv");
    run_ok(
        canekf()
            .arg("estimate")
            .arg(&log)
            .arg("-q")
            .arg("-o")
            .arg(&est),
    );
    let mon = dir.path().join("mon.csv");
    let rec = dir.path().join("rec.log");
    let mut child = canekf()
        .args(["monitor", "-", "-o"])
        .arg(&mon)
        .arg("--record")
        .arg(&rec)
        .stdin(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let text = std::fs::read(&log).unwrap();
    child.stdin.take().unwrap().write_all(&text).unwrap();
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("end of input"), "{err}");
    // Same frames with the same timestamps: the very same track, row for row.
    assert_eq!(std::fs::read(&mon).unwrap(), std::fs::read(&est).unwrap());
    let (_, rows) = read_csv(&mon);
    assert!(rows.len() > 10);
    assert_eq!(
        std::fs::read(&rec).unwrap(),
        text,
        "the record is the input again"
    );
}
