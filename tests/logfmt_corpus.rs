//! The hand-written corpus under `tests/data/{candump,asc}/`: every line variant and trap of
//! the formats, each followed by a comment line stating the frame it must give
//! (`#= …` in candump files, `//= …` in ASC files) or the error it must give (`#! …`, `//! …`,
//! a substring of the message; the error must name the line above it).
//!
//! Expectation syntax: `ch=NAME t=SECONDS.NANOS|* id=HEX [ext] [fd] [brs] [esi] [remote|error]
//! len=N [dlc=N] [dir=R|T] [data=HEX]`. The values were written by hand from the format
//! descriptions (can-utils lib.h/lib.c, Vector ASC examples), not produced by canekf.

use canekf::frame::{Direction, Frame, FrameKind, Record};
use canekf::logfmt;
use std::path::Path;

#[derive(Debug)]
enum Expect {
    Frame {
        after_line: u64,
        rec: Record,
        any_time: bool,
    },
    Error {
        line: u64,
        msg: String,
    },
}

fn parse_expect(spec: &str, after_line: u64) -> Expect {
    let mut f = Frame::default();
    let mut ch = String::new();
    let mut t_ns = 0u64;
    let mut any_time = false;
    let mut dir = None;
    let mut data = Vec::new();
    for tok in spec.split_whitespace() {
        let (k, v) = tok.split_once('=').unwrap_or((tok, ""));
        match k {
            "ch" => ch = v.to_string(),
            "t" if v == "*" => any_time = true,
            "t" => {
                let (s, n) = v.split_once('.').expect("t=S.NNNNNNNNN");
                assert_eq!(n.len(), 9, "write expected times with 9 decimals: {spec}");
                t_ns = s.parse::<u64>().unwrap() * 1_000_000_000 + n.parse::<u64>().unwrap();
            }
            "id" => f.id = u32::from_str_radix(v, 16).unwrap(),
            "ext" => f.extended = true,
            "fd" => f.fd = true,
            "brs" => f.brs = true,
            "esi" => f.esi = true,
            "remote" => f.kind = FrameKind::Remote,
            "error" => f.kind = FrameKind::Error,
            "len" => f.len = v.parse().unwrap(),
            "dlc" => f.raw_dlc = Some(v.parse().unwrap()),
            "dir" => {
                dir = Some(if v == "T" {
                    Direction::Tx
                } else {
                    Direction::Rx
                })
            }
            "data" => {
                data = (0..v.len())
                    .step_by(2)
                    .map(|i| u8::from_str_radix(&v[i..i + 2], 16).unwrap())
                    .collect()
            }
            _ => panic!("unknown expectation token `{tok}` in `{spec}`"),
        }
    }
    if f.kind != FrameKind::Remote {
        assert_eq!(
            data.len(),
            f.len as usize,
            "len= and data= disagree in `{spec}`"
        );
    }
    f.payload[..data.len()].copy_from_slice(&data);
    Expect::Frame {
        after_line,
        rec: Record {
            t_ns,
            channel: ch.as_str().into(),
            frame: f,
            dir,
        },
        any_time,
    }
}

/// Expectations in file order, from the comment lines.
fn expectations(path: &Path, frame_tag: &str, error_tag: &str) -> Vec<Expect> {
    let text = std::fs::read(path).unwrap();
    let text = String::from_utf8_lossy(&text);
    let mut out = Vec::new();
    let mut last_line = 0u64;
    for (i, line) in text.lines().enumerate() {
        let n = i as u64 + 1;
        let t = line.trim();
        if let Some(spec) = t.strip_prefix(frame_tag) {
            out.push(parse_expect(spec, last_line));
        } else if let Some(msg) = t.strip_prefix(error_tag) {
            out.push(Expect::Error {
                line: last_line,
                msg: msg.trim().to_string(),
            });
        } else {
            last_line = n;
        }
    }
    out
}

fn check_file(path: &Path) -> usize {
    let asc = path.extension().is_some_and(|e| e == "asc");
    let (ft, et) = if asc { ("//=", "//!") } else { ("#=", "#!") };
    let expected = expectations(path, ft, et);
    assert!(!expected.is_empty(), "{}: no expectations", path.display());
    let reader = logfmt::open(path.to_str().unwrap(), None).unwrap();
    let got: Vec<_> = reader.collect();
    let name = path.display();
    for (k, (e, g)) in expected.iter().zip(got.iter()).enumerate() {
        match (e, g) {
            (
                Expect::Frame {
                    rec,
                    any_time,
                    after_line,
                },
                Ok(r),
            ) => {
                let mut r = r.clone();
                if *any_time {
                    r.t_ns = 0;
                }
                assert_eq!(&r, rec, "{name}: item {k} (line {after_line})");
            }
            (Expect::Error { line, msg }, Err(le)) => {
                assert_eq!(
                    le.line, *line,
                    "{name}: item {k}: error on the wrong line: {le}"
                );
                assert!(
                    le.msg.contains(msg.as_str()),
                    "{name}:{line}: expected error containing `{msg}`, got `{}`",
                    le.msg
                );
                assert!(
                    le.file
                        .ends_with(path.file_name().unwrap().to_str().unwrap())
                );
            }
            (e, g) => panic!("{name}: item {k}: expected {e:?}, got {g:?}"),
        }
    }
    assert_eq!(
        got.len(),
        expected.len(),
        "{name}: reader gave {} items, the file expects {}: {:?}",
        got.len(),
        expected.len(),
        got.get(expected.len())
    );
    expected.len()
}

fn check_dir(dir: &str) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(dir);
    let mut n = 0;
    let mut files: Vec<_> = std::fs::read_dir(&root)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    files.sort();
    for p in files {
        if p.extension()
            .is_some_and(|e| e == "log" || e == "asc" || e == "txt")
        {
            n += check_file(&p);
        }
    }
    assert!(n > 20, "{dir}: only {n} expectations");
}

#[test]
fn candump_corpus() {
    check_dir("candump");
}

#[test]
fn asc_corpus() {
    check_dir("asc");
}
