//! Interop with real peers: python-can (through `CANEKF_PYTHON`, or `.venv/bin/python` in the
//! repository root) and can-utils `log2asc` / `asc2log` on PATH. Each test prints a SKIP line
//! and returns when its peer is missing; CI (`.ci/run`) provides them.
//!
//! Frames are compared field by field (id, extended, kind, FD/BRS/ESI, length, data,
//! direction, bus) with times relative to the first frame, exact to the microsecond.

mod common;

use canekf::frame::{Direction, FrameKind, Record};
use canekf::logfmt;
use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn have_tool(name: &str) -> bool {
    Command::new(name).output().is_ok()
}

fn canekf(args: &[&str]) {
    common::run_ok(common::canekf().args(args));
}

/// One frame in a peer-neutral form.
#[derive(Debug, PartialEq, Clone)]
struct Msg {
    rel_us: i64,
    ch: String,
    id: u32,
    ext: bool,
    rtr: bool,
    err: bool,
    fd: bool,
    brs: bool,
    esi: bool,
    len: u8,
    data: String,
    rx: bool,
}

impl Msg {
    /// Error frames: only the fact, the time and the bus are comparable across tools.
    fn normalised(mut self) -> Msg {
        if self.err {
            self.id = 0;
            self.ext = false;
            self.len = 0;
            self.data.clear();
            self.rx = true;
        }
        self
    }
}

fn read_canekf(path: &Path, asc_channel_zero_based: bool) -> Vec<Msg> {
    let recs: Vec<Record> = logfmt::open(path.to_str().unwrap(), None)
        .unwrap()
        .map(|r| r.unwrap())
        .collect();
    let t0 = recs[0].t_ns as i64;
    recs.iter()
        .map(|r| {
            let f = &r.frame;
            let mut ch = r.channel.to_string();
            if asc_channel_zero_based && let Ok(n) = ch.parse::<u32>() {
                ch = (n - 1).to_string();
            }
            Msg {
                rel_us: (r.t_ns as i64 - t0) / 1000,
                ch,
                id: f.id,
                ext: f.extended,
                rtr: f.kind == FrameKind::Remote,
                err: f.kind == FrameKind::Error,
                fd: f.fd,
                brs: f.brs,
                esi: f.esi,
                len: f.len,
                data: f.data().iter().map(|b| format!("{b:02X}")).collect(),
                rx: r.dir != Some(Direction::Tx),
            }
            .normalised()
        })
        .collect()
}

fn from_json(v: &serde_json::Value, t0: f64) -> Msg {
    let mut ch = v["ch"].as_str().unwrap().to_string();
    if v["err"].as_bool().unwrap() && ch == "None" {
        // python-can's CanutilsLogReader sets no channel on error frames.
        ch = "*".into();
    }
    Msg {
        rel_us: ((v["t"].as_f64().unwrap() - t0) * 1e6).round() as i64,
        ch,
        id: v["id"].as_u64().unwrap() as u32,
        ext: v["ext"].as_bool().unwrap(),
        rtr: v["rtr"].as_bool().unwrap(),
        err: v["err"].as_bool().unwrap(),
        fd: v["fd"].as_bool().unwrap(),
        brs: v["brs"].as_bool().unwrap(),
        esi: v["esi"].as_bool().unwrap(),
        len: v["dlc"].as_u64().unwrap() as u8,
        data: v["data"].as_str().unwrap().to_string(),
        rx: v["rx"].as_bool().unwrap(),
    }
    .normalised()
}

fn json_msgs(values: &[serde_json::Value]) -> Vec<Msg> {
    let t0 = values[0]["t"].as_f64().unwrap();
    values.iter().map(|v| from_json(v, t0)).collect()
}

fn read_python(py: &Path, file: &Path) -> Vec<Msg> {
    let out = Command::new(py)
        .arg(root().join("tests/interop/pycan.py"))
        .arg("read")
        .arg(file)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "python-can reading {}: {}",
        file.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    let values: Vec<serde_json::Value> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    json_msgs(&values)
}

/// Bus names replaced by their order of first appearance (tools number buses differently).
fn by_appearance(mut v: Vec<Msg>) -> Vec<Msg> {
    let mut seen: Vec<String> = Vec::new();
    for m in &mut v {
        let i = match seen.iter().position(|s| *s == m.ch) {
            Some(i) => i,
            None => {
                seen.push(m.ch.clone());
                seen.len() - 1
            }
        };
        m.ch = format!("bus{i}");
    }
    v
}

fn assert_same(what: &str, a: &[Msg], b: &[Msg]) {
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        let (mut x, mut y) = (x.clone(), y.clone());
        if x.ch == "*" {
            x.ch = y.ch.clone();
        }
        if y.ch == "*" {
            y.ch = x.ch.clone();
        }
        assert_eq!(x, y, "{what}: frame {i} differs");
    }
    assert_eq!(a.len(), b.len(), "{what}: frame counts differ");
    assert!(a.len() >= 20, "{what}: only {} frames", a.len());
}

/// python-can's writers (`tests/interop/pycan.py write DIR`): the messages they wrote to DIR,
/// from its `pc.json`.
fn pycan_write(py: &Path, dir: &Path) -> Vec<serde_json::Value> {
    let mut cmd = Command::new(py);
    common::run_ok(
        cmd.arg(root().join("tests/interop/pycan.py"))
            .arg("write")
            .arg(dir),
    );
    serde_json::from_str(&std::fs::read_to_string(dir.join("pc.json")).unwrap()).unwrap()
}

/// can-utils' `log2asc` / `asc2log`: `TOOL -I INPUT -O OUTPUT EXTRA…`, which must succeed.
fn can_utils(tool: &str, input: &Path, output: &Path, extra: &[&str]) {
    let mut cmd = Command::new(tool);
    common::run_ok(cmd.arg("-I").arg(input).arg("-O").arg(output).args(extra));
}

fn interop_set() -> PathBuf {
    root().join("tests/data/candump/interop.candump")
}

#[test]
fn python_can_writers_are_read_identically() {
    let Some(py) = common::python("python_can_writers_are_read_identically") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let written = json_msgs(&pycan_write(&py, dir.path()));

    // ASCWriter: canekf reads exactly the messages python-can wrote (channel 0 → ASC 1), and
    // what python-can's own ASCReader reads.
    let asc = dir.path().join("pc.asc");
    let ours = read_canekf(&asc, true);
    assert_same("ASCWriter vs canekf", &written, &ours);
    assert_same("ASCReader vs canekf", &read_python(&py, &asc), &ours);

    // CanutilsLogWriter: what python-can's CanutilsLogReader reads of it. (The writer itself
    // drops the length of remote frames, `321#R`, so compare with the file, not the messages.)
    let log = dir.path().join("pc.log");
    let ours = read_canekf(&log, false);
    assert_same(
        "CanutilsLogReader vs canekf",
        &read_python(&py, &log),
        &ours,
    );
    let remote_lens: Vec<u8> = ours.iter().filter(|m| m.rtr).map(|m| m.len).collect();
    assert_eq!(remote_lens, [0, 0]);
}

#[test]
fn canekf_files_are_read_identically_by_python_can() {
    let Some(py) = common::python("canekf_files_are_read_identically_by_python_can") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("ours.log");
    let asc = dir.path().join("ours.asc");
    let set = interop_set();
    canekf(&[
        "convert",
        set.to_str().unwrap(),
        log.to_str().unwrap(),
        "--direction",
    ]);
    canekf(&["convert", set.to_str().unwrap(), asc.to_str().unwrap()]);
    let from_log = read_canekf(&log, false);
    assert_same(
        "candump: python-can vs canekf",
        &read_python(&py, &log),
        &from_log,
    );
    let from_asc = read_canekf(&asc, true);
    assert_same(
        "ASC: python-can vs canekf",
        &read_python(&py, &asc),
        &from_asc,
    );
    // And the two files hold the same frames.
    assert_same(
        "candump vs ASC",
        &by_appearance(from_log),
        &by_appearance(from_asc),
    );
}

#[test]
fn can_utils_log2asc_and_asc2log_agree() {
    if !have_tool("log2asc") || !have_tool("asc2log") {
        println!("SKIP can_utils_log2asc_and_asc2log_agree: can-utils log2asc/asc2log not on PATH");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let d = |n: &str| dir.path().join(n);
    let set = interop_set();
    canekf(&[
        "convert",
        set.to_str().unwrap(),
        d("ours.log").to_str().unwrap(),
    ]);
    canekf(&[
        "convert",
        set.to_str().unwrap(),
        d("ours.asc").to_str().unwrap(),
    ]);
    let reference = by_appearance(read_canekf(&d("ours.log"), false));

    // log2asc reads the candump file canekf wrote; canekf reads log2asc's ASC.
    can_utils("log2asc", &d("ours.log"), &d("l2a.asc"), &["can0", "can1"]);
    assert_same(
        "log2asc output read by canekf",
        &reference,
        &by_appearance(read_canekf(&d("l2a.asc"), false)),
    );
    // `canekf convert` and log2asc agree on the frames.
    assert_same(
        "canekf convert vs log2asc",
        &by_appearance(read_canekf(&d("ours.asc"), false)),
        &by_appearance(read_canekf(&d("l2a.asc"), false)),
    );

    // asc2log reads the ASC canekf wrote; canekf reads asc2log's candump file.
    can_utils("asc2log", &d("ours.asc"), &d("a2l.log"), &[]);
    assert_same(
        "asc2log output read by canekf",
        &reference,
        &by_appearance(read_canekf(&d("a2l.log"), false)),
    );
}

#[test]
fn asc_with_interface_name_comments_is_read_by_peers() {
    // Interface names that are not can<N> are kept in `// canekf channel N = NAME` comments;
    // the peers must skip those lines and read the same frames.
    let dir = tempfile::tempdir().unwrap();
    let d = |n: &str| dir.path().join(n);
    let mut text = String::new();
    for i in 0..30u32 {
        let ch = ["vcan0", "vcan10", "can-fd.2"][i as usize % 3];
        text.push_str(&format!(
            "(1700000000.{:06}) {ch} {:03X}#{:02X}{:02X}\n",
            i * 1000 + 7,
            0x100 + i,
            i,
            255 - i
        ));
    }
    std::fs::write(d("named.log"), text).unwrap();
    canekf(&[
        "convert",
        d("named.log").to_str().unwrap(),
        d("named.asc").to_str().unwrap(),
    ]);
    let asc_text = std::fs::read_to_string(d("named.asc")).unwrap();
    assert!(asc_text.contains("// canekf channel 2 = vcan10"));
    let reference = by_appearance(read_canekf(&d("named.log"), false));
    // canekf itself restores the names when converting back.
    canekf(&[
        "convert",
        d("named.asc").to_str().unwrap(),
        d("back.log").to_str().unwrap(),
    ]);
    assert_eq!(
        std::fs::read_to_string(d("back.log")).unwrap(),
        std::fs::read_to_string(d("named.log")).unwrap()
    );
    if let Some(py) =
        common::python("asc_with_interface_name_comments_is_read_by_peers (python-can part)")
    {
        assert_same(
            "python-can ASCReader on named ASC",
            &reference,
            &by_appearance(read_python(&py, &d("named.asc"))),
        );
    }
    if have_tool("asc2log") {
        can_utils("asc2log", &d("named.asc"), &d("a2l.log"), &[]);
        assert_same(
            "asc2log on named ASC",
            &reference,
            &by_appearance(read_canekf(&d("a2l.log"), false)),
        );
    } else {
        println!("SKIP asc2log part: can-utils not on PATH");
    }
}

/// The messages python-can's `TRCWriter` keeps: classic data frames (it skips FD, remote and
/// error frames with a warning).
fn trc_writer_keeps(m: &Msg) -> bool {
    !m.fd && !m.rtr && !m.err
}

/// python-can's `TRCReader` quirks on CAN FD frames: it stores the DLC code, not the length,
/// and it reads `FE` (ESI, PEAK's spec) as BRS + ESI and `BI` (BRS + ESI) as ESI only, so
/// the BRS bit of a frame with ESI set is not comparable.
fn pycan_trc_fd_quirks(mut v: Vec<Msg>) -> Vec<Msg> {
    for m in &mut v {
        if m.fd && !m.rtr {
            m.len = (m.data.len() / 2) as u8;
        }
        if m.esi {
            m.brs = false;
        }
    }
    v
}

#[test]
fn python_can_trc_files_are_read_identically() {
    let Some(py) = common::python("python_can_trc_files_are_read_identically") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let written: Vec<Msg> = json_msgs(&pycan_write(&py, dir.path()))
        .into_iter()
        .filter(trc_writer_keeps)
        .collect();
    let rel_of_first = written[0].rel_us;
    let written: Vec<Msg> = written
        .into_iter()
        .map(|mut m| {
            m.rel_us -= rel_of_first;
            m
        })
        .collect();

    // TRCWriter (2.1): canekf reads the messages python-can wrote (channel 0 → TRC bus 1),
    // to the microsecond, and the same as python-can's own TRCReader.
    let trc = dir.path().join("pc.trc");
    let ours = read_canekf(&trc, true);
    assert_same("TRCWriter 2.1 vs canekf", &written, &ours);
    assert_same(
        "TRCReader 2.1 vs canekf",
        &read_python(&py, &trc),
        &read_canekf(&trc, false),
    );

    // TRCWriter set to 1.0 (whole milliseconds, no direction, no start time).
    let trc = dir.path().join("pc_v1_0.trc");
    let ours = read_canekf(&trc, true);
    let to_ms: Vec<Msg> = written
        .iter()
        .map(|m| Msg {
            rel_us: (m.rel_us as f64 / 1000.0).round() as i64 * 1000,
            rx: true,
            ..m.clone()
        })
        .collect();
    assert_same("TRCWriter 1.0 vs canekf", &to_ms, &ours);
    assert_same(
        "TRCReader 1.0 vs canekf",
        &read_python(&py, &trc),
        &read_canekf(&trc, false),
    );
}

/// The interop set without what a TRC version (or python-can's reader of it) cannot hold:
/// error frames always (python-can skips `ER` lines and fails on 1.0 `ERROR` lines), CAN FD
/// below 2.0, the second bus where there is no bus column.
fn interop_subset(dir: &Path, version: &str) -> PathBuf {
    use canekf::logfmt::LogWriter;
    let fd_ok = version.starts_with('2');
    let one_bus = matches!(version, "1.0" | "1.1" | "2.0");
    let out = dir.join(format!("subset-{version}.log"));
    let mut w = logfmt::candump::Writer::create(out.to_str().unwrap()).unwrap();
    for r in logfmt::open(interop_set().to_str().unwrap(), None).unwrap() {
        let r = r.unwrap();
        if r.frame.kind == FrameKind::Error
            || (r.frame.fd && !fd_ok)
            || (one_bus && &*r.channel != "can0")
        {
            continue;
        }
        w.write(&r).unwrap();
    }
    w.finish().unwrap();
    out
}

#[test]
fn canekf_trc_files_are_read_identically_by_python_can() {
    let Some(py) = common::python("canekf_trc_files_are_read_identically_by_python_can") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    // python-can reads 1.0, 1.1, 1.3, 2.0 and 2.1 (not 1.2).
    for (version, res_us) in [
        ("1.0", 1000),
        ("1.1", 100),
        ("1.3", 1),
        ("2.0", 1),
        ("2.1", 1),
    ] {
        let subset = interop_subset(dir.path(), version);
        let trc = dir.path().join(format!("ours-{version}.trc"));
        canekf(&[
            "convert",
            subset.to_str().unwrap(),
            trc.to_str().unwrap(),
            "--trc-version",
            version,
        ]);
        let ours = read_canekf(&trc, false);
        assert_same(
            &format!("TRC {version}: python-can vs canekf"),
            &pycan_trc_fd_quirks(read_python(&py, &trc)),
            &pycan_trc_fd_quirks(ours.clone()),
        );
        // And canekf reads back the frames it converted, times to the version's resolution
        // (1.0 has no direction column).
        let reference: Vec<Msg> = read_canekf(&subset, false)
            .into_iter()
            .map(|m| Msg {
                rel_us: (m.rel_us as f64 / res_us as f64).round() as i64 * res_us,
                rx: m.rx || version == "1.0",
                ..m
            })
            .collect();
        assert_same(
            &format!("TRC {version}: canekf round trip"),
            &by_appearance(reference),
            &by_appearance(ours),
        );
    }
}
