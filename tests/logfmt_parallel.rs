//! A large candump or Vector ASC log read on several threads (`logfmt::parallel`,
//! `candump::Reader::set_threads`, `asc::Reader::set_threads`) gives exactly what one thread
//! gives: the same records in the same order, the same rejected lines with the same line
//! numbers, the same counts — with chunk boundaries everywhere (tiny chunks), malformed and
//! overlong lines, comments, CRLF, a last line without a newline, the id prefilter on or off,
//! and for ASC every header variant (`date`, `base hex|dec`, `timestamps absolute|relative`,
//! `[no] internal events logged`, trigger blocks, channel names), also in the middle of the
//! file. And `canekf decode --jobs 2` writes byte for byte what `--jobs 1` writes.

use canekf::frame::Record;
use canekf::logfmt::candump::Reader;
use canekf::logfmt::{FrameReader, IdFilter, Prefiltered, asc};
use proptest::prelude::*;
use std::io::Write;

/// Everything a whole read gives: records or error texts in order, then the counts.
#[derive(Debug, PartialEq)]
struct Read {
    items: Vec<Result<Record, String>>,
    bytes: u64,
    skipped: u64,
    pre: Prefiltered,
}

/// Read `r` to the end with the id `filter` (if any).
fn read_all(r: &mut impl FrameReader, filter: Option<&IdFilter>) -> Read {
    if let Some(f) = filter {
        r.set_id_filter(f.clone());
    }
    let items = r.by_ref().map(|i| i.map_err(|e| e.to_string())).collect();
    Read {
        items,
        bytes: r.bytes_read(),
        skipped: r.skipped_lines(),
        pre: r.prefiltered(),
    }
}

fn read(path: &str, threads: usize, chunk: usize, filter: Option<&IdFilter>) -> Read {
    let mut r = Reader::open(path).unwrap();
    r.set_threads_and_chunk(threads, chunk);
    read_all(&mut r, filter)
}

/// One line of a test log (without its line ending).
fn line() -> impl Strategy<Value = Vec<u8>> {
    let frame = (
        0u64..2000,
        0usize..4,
        0u32..0x7FF,
        proptest::collection::vec(any::<u8>(), 0..=8),
    )
        .prop_map(|(t, iface, id, data)| {
            let hex: String = data.iter().map(|b| format!("{b:02X}")).collect();
            format!(
                "({t:010}.{:06}) can{iface} {id:03X}#{hex}",
                t * 7 % 1_000_000
            )
            .into_bytes()
        });
    prop_oneof![
        8 => frame,
        1 => Just(b"(0000000001.000000) can0 12#11".to_vec()),
        1 => Just(b"(0000000001.5) vcan0 1FFFFFFF#".to_vec()),
        1 => Just(b"# a comment".to_vec()),
        1 => Just(Vec::new()),
        1 => Just(b"   ".to_vec()),
        1 => Just(b"garbage without a timestamp".to_vec()),
        1 => Just(b"(1.0) can0 123#11 X".to_vec()),
        1 => (65_530usize..65_545).prop_map(|n| {
            let mut l = b"(0000000002.000000) can0 123#".to_vec();
            l.resize(n, b'A');
            l
        }),
        1 => proptest::collection::vec(any::<u8>(), 0..40)
            .prop_map(|v| v.into_iter().filter(|&b| b != b'\n' && b != 0).collect()),
    ]
}

/// A temporary file: `first`, then `lines`, line `i` ended by CRLF when `crlf[i % len]`, the
/// last one without a line ending unless `last_newline`.
fn write_lines(
    suffix: &str,
    first: &[u8],
    lines: &[Vec<u8>],
    crlf: &[bool],
    last_newline: bool,
) -> tempfile::NamedTempFile {
    let mut f = tempfile::Builder::new().suffix(suffix).tempfile().unwrap();
    f.write_all(first).unwrap();
    for (i, l) in lines.iter().enumerate() {
        f.write_all(l).unwrap();
        if i + 1 < lines.len() || last_newline {
            f.write_all(if crlf[i % crlf.len()] { b"\r\n" } else { b"\n" })
                .unwrap();
        }
    }
    f.flush().unwrap();
    f
}

fn write_log(lines: &[Vec<u8>], crlf: &[bool], last_newline: bool) -> tempfile::NamedTempFile {
    // A first frame line so that the reader settles on log format, then the rest.
    let first = b"(0000000000.000000) can0 100#00\n";
    write_lines(".log", first, lines, crlf, last_newline)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn split_reads_equal_one_thread(
        lines in proptest::collection::vec(line(), 1..300),
        crlf in proptest::collection::vec(any::<bool>(), 1..8),
        last_newline in any::<bool>(),
        chunk in 1usize..600,
        threads in 2usize..4,
        filtered in any::<bool>(),
    ) {
        let f = write_log(&lines, &crlf, last_newline);
        let path = f.path().to_str().unwrap();
        let mut filter = IdFilter::new(u32::MAX);
        for id in (0..0x800).step_by(3) {
            filter.allow(id, false);
        }
        let filter = filtered.then_some(&filter);
        let one = read(path, 1, chunk, filter);
        let split = read(path, threads, chunk, filter);
        prop_assert_eq!(&split, &one);
        prop_assert_eq!(one.bytes, std::fs::metadata(path).unwrap().len());
    }
}

/// A log past the split threshold (4 chunks of 256 KiB): the sample stops repeated, with
/// malformed lines among them, so that the warnings carry line numbers far into the file.
fn big_log() -> tempfile::NamedTempFile {
    let sample = std::fs::read("sample_logs/dry-asphalt.log").unwrap();
    let mut f = tempfile::Builder::new().suffix(".log").tempfile().unwrap();
    for i in 0..150 {
        f.write_all(&sample).unwrap();
        if i % 37 == 5 {
            f.write_all(b"(0000000003.000000) can0 1A0#ZZ\n").unwrap();
        }
    }
    f.write_all(b"(0000000009.000000) can0 1A0#95208A207D20")
        .unwrap();
    f.flush().unwrap();
    assert!(f.as_file().metadata().unwrap().len() > 3 << 20);
    f
}

/// `canekf decode PATH --jobs JOBS EXTRA…`, which must succeed.
fn decode_jobs(path: &str, jobs: &str, extra: &[&str]) -> std::process::Output {
    let out = assert_cmd::Command::cargo_bin("canekf")
        .unwrap()
        .args(["decode", path, "--jobs", jobs])
        .args(extra)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// A run's stderr without its summary line (whose time differs from run to run): the warnings
/// and rejected lines.
fn warnings(stderr: &[u8]) -> String {
    String::from_utf8_lossy(stderr)
        .lines()
        .filter(|l| !l.starts_with("canekf decode:"))
        .collect::<Vec<_>>()
        .join("\n")
}

/// Two signals to a wide CSV, and the long layout.
const DECODES: [&[&str]; 2] = [
    &[
        "--signal",
        "WheelSpeeds.WheelSpeed_FL",
        "--signal",
        "Brake.BrakePressure",
    ],
    &["--layout", "long"],
];

/// `canekf decode PATH --jobs 1` and `--jobs 2` with each of `extras`: the same output byte for
/// byte (over 100 kB of it), the same warnings and rejected lines (the summary line's time
/// aside), and the rejected lines reported with the line numbers in `at`.
fn assert_jobs_agree(path: &str, extras: &[&[&str]], at: &[&str]) {
    for extra in extras {
        let one = decode_jobs(path, "1", extra);
        let two = decode_jobs(path, "2", extra);
        assert!(
            one.stdout.len() > 100_000,
            "{extra:?}: {} bytes",
            one.stdout.len()
        );
        assert!(one.stdout == two.stdout, "{extra:?}: outputs differ");
        assert_eq!(warnings(&one.stderr), warnings(&two.stderr), "{extra:?}");
        let err = warnings(&one.stderr);
        for a in at {
            assert!(err.contains(a), "{extra:?}: no `{a}` in {err}");
        }
    }
}

#[test]
fn decode_on_two_threads_writes_what_one_writes() {
    let log = big_log();
    let path = log.path().to_str().unwrap();
    let wide = &["--message", "WheelSpeeds", "--fill", "empty", "--relative"][..];
    // The rejected lines far into the file: after 6 copies of the 494-line sample, and after
    // 43 copies and one rejected line.
    assert_jobs_agree(
        path,
        &[DECODES[0], DECODES[1], wide],
        &[":2965: ", ":21244: "],
    );
}

// ------------------------------------------------------------------------------------------
// Vector ASC.

/// An ASC read: [`Read`] plus the unrecognised lines and the channel names noted.
#[derive(Debug, PartialEq)]
struct AscRead {
    read: Read,
    foreign: u64,
    names: Vec<Option<String>>,
}

fn read_asc(path: &str, threads: usize, chunk: usize, filter: Option<&IdFilter>) -> AscRead {
    let mut r = asc::Reader::open(path).unwrap();
    r.set_threads_and_chunk(threads, chunk);
    AscRead {
        read: read_all(&mut r, filter),
        foreign: r.unrecognised_lines(),
        names: ["1", "2", "3"]
            .iter()
            .map(|c| r.interface_name(c).map(|n| n.to_string()))
            .collect(),
    }
}

/// A header line of every kind ASC files have (and some broken ones).
fn asc_header() -> impl Strategy<Value = Vec<u8>> {
    proptest::sample::select(
        &[
            "date Tue Nov 14 22:13:20.001 2023",
            "date Sam Sep 30 15:06:13.191 2017",
            "date Tue Nov 14 10:13:20 pm 2023",
            "date not a date",
            "base hex  timestamps absolute",
            "base dec  timestamps absolute",
            "base hex  timestamps relative",
            "BASE HEX TIMESTAMPS ABSOLUTE",
            "base oct timestamps absolute",
            "base hex timestamps sideways",
            "internal events logged",
            "no internal events logged",
            "// version 9.0.0",
            "// canekf channel 2 = vcan7",
            "// canekf channel 3 = can_fd",
            "Begin Triggerblock Tue Nov 14 22:13:21.500 2023",
            "Begin TriggerBlock",
            "End TriggerBlock",
            "something foreign",
        ][..],
    )
    .prop_map(|s| s.as_bytes().to_vec())
}

/// One event line of a test ASC file.
fn asc_event() -> impl Strategy<Value = Vec<u8>> {
    let classic = (
        0u64..2000,
        1u32..4,
        0u32..0x7FF,
        any::<bool>(),
        proptest::collection::vec(any::<u8>(), 0..=8),
        0usize..3,
    )
        .prop_map(|(t, ch, id, ext, data, pad)| {
            let id = if ext {
                format!("{:X}x", id * 0x3FFF)
            } else {
                format!("{id:X}")
            };
            let mut l = format!(
                "{}{t}.{:06} {ch}  {id:<15} Rx   d {}",
                " ".repeat(pad),
                t * 7 % 1_000_000,
                data.len()
            );
            for b in &data {
                l.push_str(&format!(" {b:02X}"));
            }
            l.into_bytes()
        });
    prop_oneof![
        12 => classic,
        1 => Just(b"   2.000000 1  123             Tx   d 2 01 02   Length = 1 BitCount = 2 ID = 291".to_vec()),
        1 => Just(b"   2.500000 CANFD   2 Rx        300  Name                             1 0 9 12 01 02 03 04 05 06 07 08 09 0A 0B 0C   102203  133   303000 e0006659 0 0 0 0".to_vec()),
        1 => Just(b"   2.600000 1  ErrorFrame".to_vec()),
        1 => Just(b"   2.700000 1  300             Rx   r 8".to_vec()),
        1 => Just(b"   0.000000 Start of measurement".to_vec()),
        1 => Just(b"   1.015991 1  Statistic: D 0 R 0 XD 0 XR 0 E 0 O 0 B 0.00%".to_vec()),
        1 => Just(b"   1.0 1 123 TxRq d 1 00".to_vec()),
        1 => Just(b"   3.000000 1  123             Rx   d 4 01 02".to_vec()),
        1 => Just(b"   3.000000 1  923             Rx   d 0".to_vec()),
        1 => Just(b"   3.000000 1  123             Rx   d 2 01 02 03".to_vec()),
        1 => Just(b"   3.000000 1  1A0             Rx   d 8 ZZ 00 00 00 00 00 00 00".to_vec()),
        1 => Just(b"184467440737.000000 1  123             Rx   d 1 01".to_vec()),
        1 => Just(Vec::new()),
        1 => Just(b"   ".to_vec()),
        1 => (65_530usize..65_545).prop_map(|n| {
            let mut l = b"   4.000000 1  123             Rx   d 8".to_vec();
            l.resize(n, b' ');
            l.extend_from_slice(b"01");
            l
        }),
        1 => proptest::collection::vec(any::<u8>(), 0..40)
            .prop_map(|v| v.into_iter().filter(|&b| b != b'\n' && b != 0).collect()),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    #[test]
    fn asc_split_reads_equal_one_thread(
        header in proptest::collection::vec(asc_header(), 0..6),
        lines in proptest::collection::vec(
            prop_oneof![12 => asc_event(), 1 => asc_header()], 1..300),
        crlf in proptest::collection::vec(any::<bool>(), 1..8),
        last_newline in any::<bool>(),
        chunk in 1usize..600,
        threads in 2usize..4,
        filtered in any::<bool>(),
    ) {
        // The header lines, then a first event line (the reader splits the rest after it).
        let mut all = header;
        all.push(b"   0.000000 1  100             Rx   d 1 00".to_vec());
        all.extend(lines);
        let f = write_lines(".asc", b"", &all, &crlf, last_newline);
        let path = f.path().to_str().unwrap();
        let mut filter = IdFilter::new(u32::MAX);
        for id in (0..0x800).step_by(3) {
            filter.allow(id, false);
            filter.allow(id * 0x3FFF, true);
        }
        let filter = filtered.then_some(&filter);
        let one = read_asc(path, 1, chunk, filter);
        let split = read_asc(path, threads, chunk, filter);
        prop_assert_eq!(&split, &one);
        prop_assert_eq!(one.read.bytes, std::fs::metadata(path).unwrap().len());
    }
}

/// `canekf decode --jobs 1` and `--jobs 2` on a large ASC file (the sample stops, converted,
/// with malformed lines among them): the same CSV byte for byte, the same warnings with the
/// same line numbers.
#[test]
fn asc_decode_on_two_threads_writes_what_one_writes() {
    let log = big_log();
    let asc_path = log.path().with_extension("asc");
    let out = assert_cmd::Command::cargo_bin("canekf")
        .unwrap()
        .args(["convert", log.path().to_str().unwrap()])
        .arg(&asc_path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // Bad lines far into the file, and a second trigger block with the same date.
    let text = std::fs::read_to_string(&asc_path).unwrap();
    let mut bad = String::new();
    for (i, l) in text.lines().enumerate() {
        bad.push_str(l);
        bad.push('\n');
        if i % 9001 == 4000 {
            bad.push_str("   1.000000 1  1A0             Rx   d 8 ZZ 00 00 00 00 00 00 00\n");
        }
    }
    std::fs::write(&asc_path, bad).unwrap();
    let _cleanup = Cleanup(asc_path.clone());
    let path = asc_path.to_str().unwrap();
    // The rejected lines keep their numbers: the 4002nd and 13004th line of the file.
    assert_jobs_agree(path, &DECODES, &[".asc:4002: ", ".asc:13004: "]);
}

/// Removes a file when dropped.
struct Cleanup(std::path::PathBuf);

impl Drop for Cleanup {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}
