//! can-utils candump format: the log format written by `candump -l` / `-L` (and read by
//! canplayer, log2asc), and the screen format `candump can0` prints, so that
//! `candump can0 | canekf … -` works.
//!
//! Log line grammar (can-utils lib.c `parse_canframe`, candump.c):
//!
//! ```text
//! (SECONDS.FRACTION) IFACE ID#DATA[_DLC] [R|T]     classic data, DATA = 0..8 bytes, `.` allowed between bytes
//! (SECONDS.FRACTION) IFACE ID#R[LEN[_DLC]] [R|T]   remote (RTR), `R` or `r`
//! (SECONDS.FRACTION) IFACE ID##FLAGS DATA [R|T]    CAN FD, FLAGS one hex nibble (BRS 1, ESI 2, FDF 4)
//! ```
//!
//! The id *width* decides its kind: 3 hex digits standard, 8 extended (value notwithstanding); an
//! 8-digit id with CAN_ERR_FLAG (0x20000000) is an error frame. Any number of fraction digits is
//! accepted (parsed as an integer, exact to the nanosecond). Lines not starting with `(` are
//! comments.
//!
//! The screen format is recognised when the first frame line of the input is in it (then lines
//! starting with `#` or a tab, such as the `-e` error details, are skipped). Its timestamps:
//! `-ta`/`-tz` seconds as written; `-tA` wall-clock dates are local time without a zone and
//! are read as UTC; `-td` deltas cannot be told from `-tz` and are read as written; without
//! `-t` the time of reading is used (for `candump can0 | canekf … -`).
//!
//! The writer writes exactly what `candump -l` writes: `(%010u.%06u) iface ID#DATA`, uppercase
//! hex, FD as `##` plus the flag nibble with FDF set (as can-utils ≥ 2025.01 does).

use super::input::{IdFilter, Prefiltered};
use super::lines::{LineSource, Outcome, excerpt};
use super::parallel::{ChunkParser, Parsed as Chunk, Split};
use crate::error::{LineError, Result};
use crate::frame::{Direction, Frame, FrameKind, MAX_DATA, Record};
use nom::IResult;
use nom::Parser;
use nom::bytes::complete::take_till1;
use nom::character::complete::{char, digit1, hex_digit1, space1};
use nom::sequence::{delimited, separated_pair};
use std::io::{BufWriter, Write};
use std::sync::Arc;

/// CAN_ERR_FLAG: an 8-digit id with this bit is an error frame.
pub const CAN_ERR_FLAG: u32 = 0x2000_0000;
/// CAN FD flag bits in the `##<nibble>`.
pub const CANFD_BRS: u8 = 0x1;
pub const CANFD_ESI: u8 = 0x2;
pub const CANFD_FDF: u8 = 0x4;

/// The payload lengths a CAN FD frame can have.
pub const FD_LENGTHS: [u8; 16] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];

type R<'a, T> = IResult<&'a [u8], T, ()>;

/// One parsed line: timestamp, interface name, frame, direction.
#[derive(Clone, Debug, PartialEq)]
pub struct Parsed<'a> {
    pub t_ns: u64,
    pub iface: &'a str,
    pub frame: Frame,
    pub dir: Option<Direction>,
}

// ------------------------------------------------------------------------------------------
// Shared small parsers (also used by the ASC reader).

/// The value of each byte as a hex digit, 0xFF for a byte that is not one.
pub(crate) const HEX_DIGIT: [u8; 256] = {
    let mut t = [0xFFu8; 256];
    let mut i = 0;
    while i < 10 {
        t[b'0' as usize + i] = i as u8;
        i += 1;
    }
    let mut i = 0;
    while i < 6 {
        t[b'a' as usize + i] = 10 + i as u8;
        t[b'A' as usize + i] = 10 + i as u8;
        i += 1;
    }
    t
};

/// Value of a run of hex digits (at most 8, checked by the caller).
pub(crate) fn hex_value(h: &[u8]) -> u32 {
    h.iter().fold(0u32, |acc, &c| {
        (acc << 4) | (HEX_DIGIT[c as usize] & 0xF) as u32
    })
}

#[inline]
pub(crate) fn nibble(c: u8) -> Option<u8> {
    let v = HEX_DIGIT[c as usize];
    (v != 0xFF).then_some(v)
}

/// Powers of ten up to 10^9.
pub(crate) const POW10: [u64; 10] = [
    1,
    10,
    100,
    1_000,
    10_000,
    100_000,
    1_000_000,
    10_000_000,
    100_000_000,
    1_000_000_000,
];

/// `SECONDS` and `FRACTION` digit runs to nanoseconds. Fraction digits beyond the ninth are
/// dropped (truncated). `None` when the value does not fit in u64 nanoseconds.
pub(crate) fn seconds_to_ns(secs: &[u8], frac: &[u8]) -> Option<u64> {
    if secs.len() > 11 {
        return None;
    }
    let mut s: u64 = 0;
    for &c in secs {
        s = s * 10 + (c - b'0') as u64;
    }
    let k = frac.len().min(9);
    let mut ns: u64 = 0;
    for &c in &frac[..k] {
        ns = ns * 10 + (c - b'0') as u64;
    }
    s.checked_mul(1_000_000_000)?.checked_add(ns * POW10[9 - k])
}

fn timestamp(i: &[u8]) -> R<'_, (&[u8], &[u8])> {
    delimited(
        char('('),
        separated_pair(digit1, char('.'), digit1),
        char(')'),
    )
    .parse(i)
}

fn token(i: &[u8]) -> R<'_, &[u8]> {
    take_till1(|c: u8| c == b' ' || c == b'\t').parse(i)
}

fn show(c: u8) -> String {
    if c.is_ascii_graphic() {
        format!("`{}`", c as char)
    } else {
        format!("byte 0x{c:02X}")
    }
}

// ------------------------------------------------------------------------------------------
// Log format.

/// Parse the frame token of a log line (`123#1122`, `12345678##1AB`, `123#R8`, …).
pub fn parse_frame(tok: &[u8]) -> std::result::Result<Frame, String> {
    let (rest, idhex) = hex_digit1::<_, ()>(tok).map_err(|_| {
        format!(
            "expected a hex CAN id at the start of `{}`",
            String::from_utf8_lossy(tok)
        )
    })?;
    let mut f = Frame::default();
    let raw = match idhex.len() {
        3 => {
            let v = hex_value(idhex);
            if v > 0x7FF {
                return Err(format!("standard id 0x{v:03X} exceeds 11 bits (max 7FF)"));
            }
            v
        }
        8 => {
            f.extended = true;
            let v = hex_value(idhex);
            if v & !(CAN_ERR_FLAG | 0x1FFF_FFFF) != 0 {
                return Err(format!(
                    "extended id 0x{v:08X} has bits above 29 set (only CAN_ERR_FLAG 20000000 is allowed)"
                ));
            }
            v
        }
        5 => return Err("CAN XL frames (5-digit id) are not supported".into()),
        n => {
            return Err(format!(
                "id `{}` has {n} hex digits; expected 3 (standard) or 8 (extended)",
                String::from_utf8_lossy(idhex)
            ));
        }
    };
    let is_err = f.extended && raw & CAN_ERR_FLAG != 0;
    f.id = raw & 0x1FFF_FFFF;
    if is_err {
        f.kind = FrameKind::Error;
    }
    let rest = match rest.split_first() {
        Some((b'#', r)) => r,
        Some((&c, _)) => return Err(format!("unexpected {} after id (expected `#`)", show(c))),
        None => return Err("missing `#` after id".into()),
    };
    match rest.first() {
        Some(b'#') => {
            if is_err {
                return Err("an error frame cannot be a CAN FD frame (`##`)".into());
            }
            let flags = rest
                .get(1)
                .and_then(|&c| nibble(c))
                .ok_or("expected a flags nibble (0-F) after `##`")?;
            f.fd = true;
            f.brs = flags & CANFD_BRS != 0;
            f.esi = flags & CANFD_ESI != 0;
            let (n, dlc_rest) = parse_data(&rest[2..], MAX_DATA, &mut f.payload)?;
            if !dlc_rest.is_empty() {
                return Err("a raw DLC (`_`) is only allowed on classic frames".into());
            }
            if !FD_LENGTHS.contains(&(n as u8)) {
                return Err(format!(
                    "CAN FD payload of {n} bytes is not a valid FD length (0-8, 12, 16, 20, 24, 32, 48, 64)"
                ));
            }
            f.len = n as u8;
        }
        Some(b'R') | Some(b'r') => {
            if is_err {
                return Err("an error frame cannot be a remote frame".into());
            }
            f.kind = FrameKind::Remote;
            let mut r = &rest[1..];
            if let Some(&c) = r.first()
                && c != b'_'
            {
                let n = nibble(c)
                    .filter(|&n| n <= 8)
                    .ok_or_else(|| format!("remote frame length must be 0-8, found {}", show(c)))?;
                f.len = n;
                r = &r[1..];
            }
            f.raw_dlc = parse_raw_dlc(r, f.len)?;
        }
        _ => {
            let (n, dlc_rest) = parse_data(rest, 8, &mut f.payload)?;
            f.len = n as u8;
            f.raw_dlc = parse_raw_dlc(dlc_rest, f.len)?;
        }
    }
    Ok(f)
}

/// Hex data bytes with optional `.` separators, up to `max`; stops at `_` (raw DLC follows).
fn parse_data<'a>(
    mut i: &'a [u8],
    max: usize,
    out: &mut [u8; MAX_DATA],
) -> std::result::Result<(usize, &'a [u8]), String> {
    let mut n = 0;
    loop {
        match i {
            [] => return Ok((n, i)),
            [b'_', ..] => return Ok((n, i)),
            [b'.', r @ ..] => i = r,
            [a, r @ ..] => {
                let hi = nibble(*a).ok_or_else(|| format!("unexpected {} in data", show(*a)))?;
                let lo = match r.first() {
                    Some(&b) => nibble(b).ok_or_else(|| {
                        if b == b'.' || b == b'_' {
                            "odd number of hex digits in data".to_string()
                        } else {
                            format!("unexpected {} in data", show(b))
                        }
                    })?,
                    None => return Err("odd number of hex digits in data".into()),
                };
                if n == max {
                    return Err(if max == 8 {
                        "more than 8 data bytes in a classic frame (CAN FD frames use `##`)".into()
                    } else {
                        format!("more than {max} data bytes")
                    });
                }
                out[n] = (hi << 4) | lo;
                n += 1;
                i = &r[1..];
            }
        }
    }
}

/// `_<dlc>` after 8 data bytes: raw DLC 9..F.
fn parse_raw_dlc(i: &[u8], len: u8) -> std::result::Result<Option<u8>, String> {
    match i {
        [] => Ok(None),
        [b'_', c] => {
            let d = nibble(*c)
                .ok_or_else(|| format!("raw DLC must be a hex digit 9-F, found {}", show(*c)))?;
            if len != 8 {
                Err(format!(
                    "a raw DLC (`_{}`) needs exactly 8 data bytes, found {len}",
                    *c as char
                ))
            } else if d < 9 {
                Err(format!("raw DLC must be 9-F, found {d:X}"))
            } else {
                Ok(Some(d))
            }
        }
        [b'_'] => Err("missing raw DLC after `_`".into()),
        [b'_', ..] => Err("raw DLC must be one hex digit 9-F".into()),
        [c, ..] => Err(format!("unexpected {} after data", show(*c))),
    }
}

/// Parse one log line (it starts with `(`).
pub fn parse_log_line(line: &[u8]) -> std::result::Result<Parsed<'_>, String> {
    let (rest, (s, fr)) = timestamp(line)
        .map_err(|_| "expected a timestamp `(SECONDS.FRACTION)` at the start".to_string())?;
    let t_ns = seconds_to_ns(s, fr).ok_or("timestamp out of range")?;
    let (rest, _) = space1::<_, ()>(rest).map_err(|_| "expected a space after the timestamp")?;
    let (rest, iface) = token(rest).map_err(|_| "missing interface name after the timestamp")?;
    let iface = std::str::from_utf8(iface).map_err(|_| "interface name is not valid UTF-8")?;
    let (rest, _) = space1::<_, ()>(rest).map_err(|_| "missing frame after the interface name")?;
    let (rest, tok) = token(rest).map_err(|_| "missing frame after the interface name")?;
    let frame = parse_frame(tok)?;
    let tail = rest.trim_ascii();
    let dir = match tail {
        b"" => None,
        b"R" => Some(Direction::Rx),
        b"T" => Some(Direction::Tx),
        _ => {
            return Err(format!(
                "unexpected `{}` after the frame (expected nothing, `R` or `T`)",
                excerpt(tail)
            ));
        }
    };
    Ok(Parsed {
        t_ns,
        iface,
        frame,
        dir,
    })
}

/// A log line read by [`fast_log_line`]: a frame, or only the time of a frame the id filter
/// skipped.
enum LogLine<'a> {
    Frame(Parsed<'a>),
    Skipped(u64),
}

fn blank(c: u8) -> bool {
    c == b' ' || c == b'\t'
}

/// The common case of [`parse_log_line`] by bytes: `None` whenever the line is anything but a
/// well-formed frame (the caller then runs [`parse_log_line`] for its error). With a `filter`,
/// a frame of an unwanted id is skipped as soon as its id is read.
fn fast_log_line<'a>(line: &'a [u8], filter: Option<&IdFilter>) -> Option<LogLine<'a>> {
    // `(SECONDS.FRACTION)`, digits checked and converted in one pass.
    let n = line.len();
    let digit = |i: usize| {
        line.get(i)
            .map(|c| c.wrapping_sub(b'0'))
            .filter(|&d| d < 10)
    };
    let mut i = 1;
    let mut secs: u64 = 0;
    while let Some(d) = digit(i) {
        secs = secs.wrapping_mul(10).wrapping_add(u64::from(d));
        i += 1;
    }
    if i == 1 || i > 12 || line.get(i) != Some(&b'.') {
        return None;
    }
    i += 1;
    let frac_start = i;
    let mut ns: u64 = 0;
    while let Some(d) = digit(i) {
        if i - frac_start < 9 {
            ns = ns * 10 + u64::from(d);
        }
        i += 1;
    }
    let digits = i - frac_start;
    if digits == 0 || line.get(i) != Some(&b')') {
        return None;
    }
    let t_ns = secs
        .checked_mul(1_000_000_000)?
        .checked_add(ns * POW10[9 - digits.min(9)])?;
    let close = i;
    let mut i = close + 1;
    let skip_blanks = |mut i: usize| {
        while i < n && blank(line[i]) {
            i += 1;
        }
        i
    };
    let token_end = |mut i: usize| {
        while i < n && !blank(line[i]) {
            i += 1;
        }
        i
    };
    let j = skip_blanks(i);
    if j == i {
        return None;
    }
    i = token_end(j);
    let iface = &line[j..i];
    let k = skip_blanks(i);
    if k == i || k == n {
        return None;
    }
    i = token_end(k);
    let tok = &line[k..i];
    if let Some(f) = filter {
        let mut raw: u32 = 0;
        let mut h = 0;
        while let Some(&c) = tok.get(h) {
            let v = HEX_DIGIT[c as usize];
            if v == 0xFF || h == 8 {
                break;
            }
            raw = (raw << 4) | u32::from(v);
            h += 1;
        }
        if (h == 3 || h == 8) && tok.get(h) == Some(&b'#') {
            let ext = h == 8;
            let valid = if ext {
                raw & !(CAN_ERR_FLAG | 0x1FFF_FFFF) == 0
            } else {
                raw <= 0x7FF
            };
            if valid && !f.wants(raw & 0x1FFF_FFFF, ext) {
                return Some(LogLine::Skipped(t_ns));
            }
        }
    }
    let iface = std::str::from_utf8(iface).ok()?;
    let frame = parse_frame(tok).ok()?;
    let dir = match line[i..].trim_ascii() {
        b"" => None,
        b"R" => Some(Direction::Rx),
        b"T" => Some(Direction::Tx),
        _ => return None,
    };
    Some(LogLine::Frame(Parsed {
        t_ns,
        iface,
        frame,
        dir,
    }))
}

// ------------------------------------------------------------------------------------------
// Screen format (candump without -l).

/// Days since 1970-01-01 of a proleptic Gregorian date (Howard Hinnant's algorithm).
pub(crate) fn days_from_civil(y: i64, m: u32, d: u32) -> Option<i64> {
    // Years a u64-nanosecond timestamp can hold (and no overflow on absurd ones).
    if !(1970..=2554).contains(&y) {
        return None;
    }
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let mp = (m as i64 + 9) % 12;
    let doy = (153 * mp + 2) / 5 + d as i64 - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    Some(era * 146_097 + doe - 719_468)
}

/// `YYYY-MM-DD HH:MM:SS.frac` (candump -tA, local time without zone: taken as UTC).
fn parse_wallclock(s: &[u8]) -> Option<u64> {
    let s = std::str::from_utf8(s).ok()?;
    let (date, time) = s.trim().split_once(' ')?;
    let mut d = date.split('-');
    let y: i64 = d.next()?.parse().ok()?;
    let mo: u32 = d.next()?.parse().ok()?;
    let da: u32 = d.next()?.parse().ok()?;
    let (hms, frac) = time.split_once('.').unwrap_or((time, "0"));
    let mut t = hms.split(':');
    let h: u64 = t.next()?.parse().ok()?;
    let mi: u64 = t.next()?.parse().ok()?;
    let se: u64 = t.next()?.parse().ok()?;
    if !(1..=12).contains(&mo) || !(1..=31).contains(&da) || h > 23 || mi > 59 || se > 60 {
        return None;
    }
    if !frac.bytes().all(|c| c.is_ascii_digit()) {
        return None;
    }
    let days = days_from_civil(y, mo, da)?;
    if days < 0 {
        return None;
    }
    let secs = days as u64 * 86_400 + h * 3600 + mi * 60 + se;
    seconds_to_ns(secs.to_string().as_bytes(), frac.as_bytes())
}

/// Parse one screen-format line. `now_ns` is used when the line has no timestamp.
pub fn parse_screen_line(line: &[u8], now_ns: u64) -> std::result::Result<Parsed<'_>, String> {
    let mut s = line.trim_ascii_start();
    let mut t_ns = now_ns;
    if let Some(r) = s.strip_prefix(b"(") {
        let close = r
            .iter()
            .position(|&c| c == b')')
            .ok_or("timestamp `(` without `)`")?;
        let inner = &r[..close];
        t_ns = match separated_pair(digit1::<_, ()>, char('.'), digit1).parse(inner) {
            Ok((b"", (a, b))) => seconds_to_ns(a, b).ok_or("timestamp out of range")?,
            _ => parse_wallclock(inner).ok_or_else(|| {
                format!(
                    "unreadable timestamp `({})`",
                    String::from_utf8_lossy(inner)
                )
            })?,
        };
        s = &r[close + 1..];
    }
    let mut toks = s
        .split(|&c| c == b' ' || c == b'\t')
        .filter(|t| !t.is_empty());
    let iface = toks.next().ok_or("missing interface name")?;
    let iface = std::str::from_utf8(iface).map_err(|_| "interface name is not valid UTF-8")?;
    let mut tok = toks
        .next()
        .ok_or("missing CAN id after the interface name")?;
    let mut dir = None;
    let mut brs = false;
    let mut esi = false;
    if tok == b"RX" || tok == b"TX" {
        dir = Some(if tok == b"RX" {
            Direction::Rx
        } else {
            Direction::Tx
        });
        let b = toks.next().ok_or("missing BRS column after RX/TX")?;
        let e = toks.next().ok_or("missing ESI column after RX/TX")?;
        brs = match b {
            b"B" => true,
            b"-" => false,
            _ => {
                return Err(format!(
                    "expected `B` or `-` after RX/TX, found `{}`",
                    excerpt(b)
                ));
            }
        };
        esi = match e {
            b"E" => true,
            b"-" => false,
            _ => {
                return Err(format!(
                    "expected `E` or `-` after RX/TX, found `{}`",
                    excerpt(e)
                ));
            }
        };
        tok = toks.next().ok_or("missing CAN id")?;
    }
    let mut f = Frame::default();
    if !tok.iter().all(|&c| nibble(c).is_some()) {
        return Err(format!("expected a hex CAN id, found `{}`", excerpt(tok)));
    }
    let raw = match tok.len() {
        3 => hex_value(tok),
        8 => {
            f.extended = true;
            hex_value(tok)
        }
        n => return Err(format!("CAN id has {n} hex digits; expected 3 or 8")),
    };
    if !f.extended && raw > 0x7FF {
        return Err(format!("standard id 0x{raw:03X} exceeds 11 bits"));
    }
    if f.extended && raw & !(CAN_ERR_FLAG | 0x1FFF_FFFF) != 0 {
        return Err(format!("extended id 0x{raw:08X} has bits above 29 set"));
    }
    f.id = raw & 0x1FFF_FFFF;
    let is_err = f.extended && raw & CAN_ERR_FLAG != 0;
    let lt = toks.next().ok_or("missing length `[N]` after the id")?;
    let len: u8;
    match lt {
        [b'[', d @ .., b']']
            if !d.is_empty() && d.len() <= 2 && d.iter().all(u8::is_ascii_digit) =>
        {
            let v: u8 = std::str::from_utf8(d).unwrap_or("0").parse().unwrap_or(0);
            if d.len() == 2 {
                if !FD_LENGTHS.contains(&v) {
                    return Err(format!("CAN FD length [{v}] is not a valid FD length"));
                }
                f.fd = true;
                f.brs = brs;
                f.esi = esi;
            } else if v > 8 {
                return Err(format!("classic length [{v}] exceeds 8"));
            }
            len = v;
        }
        [b'{', d, b'}'] if nibble(*d).is_some() => {
            let dlc = nibble(*d).unwrap_or(0);
            len = dlc.min(8);
            if dlc > 8 {
                f.raw_dlc = Some(dlc);
            }
        }
        _ => {
            return Err(format!(
                "expected a length `[N]` after the id, found `{}`",
                excerpt(lt)
            ));
        }
    }
    f.len = len;
    let mut rest: Vec<&[u8]> = Vec::new();
    let mut first = toks.next();
    if first == Some(b"remote") {
        if toks.next() != Some(b"request") {
            return Err("expected `remote request`".into());
        }
        if f.fd {
            return Err("a CAN FD frame cannot be a remote request".into());
        }
        f.kind = FrameKind::Remote;
        first = toks.next();
    } else {
        for i in 0..len as usize {
            let b = if i == 0 { first } else { toks.next() };
            let b = b.ok_or_else(|| format!("expected {len} data bytes, found {i}"))?;
            match b {
                [h, l] if nibble(*h).is_some() && nibble(*l).is_some() => {
                    f.payload[i] = (nibble(*h).unwrap_or(0) << 4) | nibble(*l).unwrap_or(0);
                }
                _ => {
                    return Err(format!(
                        "expected a data byte (2 hex digits), found `{}`",
                        excerpt(b)
                    ));
                }
            }
        }
        if len > 0 {
            first = toks.next();
        }
    }
    if let Some(t) = first {
        rest.push(t);
    }
    match rest.first() {
        None => {}
        Some(t) if t.first() == Some(&b'\'') => {}
        Some(&b"ERRORFRAME") => {}
        Some(t) => {
            return Err(format!(
                "unexpected `{}` after the data (expected {len} bytes)",
                excerpt(t)
            ));
        }
    }
    if is_err {
        if f.kind == FrameKind::Remote || f.fd {
            return Err("an error frame must be a classic data frame".into());
        }
        f.kind = FrameKind::Error;
    }
    Ok(Parsed {
        t_ns,
        iface,
        frame: f,
        dir,
    })
}

// ------------------------------------------------------------------------------------------
// Reader.

/// Interns channel names so that records share one `Arc<str>` per bus (used by every text
/// reader and the BLF reader).
#[derive(Default)]
pub(crate) struct Channels {
    names: Vec<Arc<str>>,
    /// The channel number last asked of [`number`](Self::number) and its name.
    last: Option<(u32, Arc<str>)>,
}

impl Channels {
    pub(crate) fn get(&mut self, name: &str) -> Arc<str> {
        if let Some(a) = self.names.iter().find(|a| &***a == name) {
            return a.clone();
        }
        let a: Arc<str> = Arc::from(name);
        if self.names.len() < 256 {
            self.names.push(a.clone());
        }
        a
    }

    /// [`get`](Self::get) for a numbered channel (ASC, TRC, BLF): the last one's name again,
    /// else formatted on the stack (no allocation once the channel is known).
    #[inline]
    pub(crate) fn number(&mut self, n: u32) -> Arc<str> {
        if let Some((last, name)) = &self.last
            && *last == n
        {
            return name.clone();
        }
        let name = self.format_number(n);
        self.last = Some((n, name.clone()));
        name
    }

    fn format_number(&mut self, n: u32) -> Arc<str> {
        let mut buf = [0u8; 10];
        let mut i = buf.len();
        let mut v = n;
        loop {
            i -= 1;
            buf[i] = b'0' + (v % 10) as u8;
            v /= 10;
            if v == 0 {
                break;
            }
        }
        self.get(std::str::from_utf8(&buf[i..]).unwrap_or("0"))
    }
}

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Mode {
    Unknown,
    Log,
    Screen,
}

/// Streaming candump reader (log or screen format, decided by the first frame line).
pub struct Reader {
    src: LineSource,
    mode: Mode,
    chans: Channels,
    skipped: u64,
    /// Skipped lines that are neither blank, `#` comments nor frames (see
    /// `FrameReader::unrecognised_lines`).
    foreign: u64,
    filter: Option<IdFilter>,
    pre: Prefiltered,
    /// The rest of a large log on several threads once it is known to be in log format.
    split: Split,
}

impl Reader {
    /// Open a file (`-` = standard input).
    pub fn open(path: &str) -> Result<Reader> {
        Ok(Reader::new(LineSource::open(path)?))
    }

    /// Read from an opened line source.
    pub fn new(src: LineSource) -> Reader {
        Reader {
            src,
            mode: Mode::Unknown,
            chans: Channels::default(),
            skipped: 0,
            foreign: 0,
            filter: None,
            pre: Prefiltered::default(),
            split: Split::default(),
        }
    }

    /// Parse the rest of a large log-format file on `n` worker threads (see
    /// [`super::parallel`]): the records, rejected lines and counts are those of one thread.
    /// Only a regular file with at least four chunks ([`super::parallel::CHUNK`]) still to read is split, and
    /// only after its first frame line has shown it is in log (not screen) format.
    pub fn set_threads(&mut self, n: usize) {
        self.split.set_threads(n);
    }

    /// [`set_threads`](Self::set_threads) with chunks of `bytes` (at least 1) instead of
    /// [`super::parallel::CHUNK`]: for tests that put chunk boundaries everywhere.
    pub fn set_threads_and_chunk(&mut self, n: usize, bytes: usize) {
        self.split.set_threads(n);
        self.split.set_chunk(bytes);
    }
}

/// The log-format lines of a chunk, parsed on a worker thread as [`Reader`] parses them in log
/// mode.
struct LogChunks {
    filter: Option<IdFilter>,
    chans: Channels,
}

impl ChunkParser for LogChunks {
    fn line(&mut self, text: &[u8], number: u64, complete: bool, out: &mut Chunk) {
        let o = log_mode_line(
            text,
            self.filter.as_ref(),
            &mut self.chans,
            &mut out.pre,
            &mut out.skipped,
        );
        out.push(o, number, complete);
    }
}

/// A line of a log known to be in log format, as the reader and the chunk workers read it: a
/// frame line `(…)`, or a line skipped on purpose (`skipped` counts the non-blank ones).
fn log_mode_line(
    text: &[u8],
    filter: Option<&IdFilter>,
    chans: &mut Channels,
    pre: &mut Prefiltered,
    skipped: &mut u64,
) -> Outcome {
    if text.first() != Some(&b'(') {
        *skipped += u64::from(!text.trim_ascii().is_empty());
        return Outcome::Nothing;
    }
    let p = match fast_log_line(text, filter) {
        Some(LogLine::Skipped(t)) => {
            pre.saw(t, true);
            return Outcome::Nothing;
        }
        Some(LogLine::Frame(p)) => p,
        None => match parse_log_line(text) {
            Ok(p) => p,
            Err(msg) => return Outcome::Rejected(msg),
        },
    };
    record(p, filter, chans, pre)
}

/// The record of a parsed line, unless `filter` does not want it (screen lines and log lines
/// of the slow path meet the filter here).
#[inline]
fn record(
    p: Parsed<'_>,
    filter: Option<&IdFilter>,
    chans: &mut Channels,
    pre: &mut Prefiltered,
) -> Outcome {
    if !pre.admit(filter, p.t_ns, &p.frame) {
        return Outcome::Nothing;
    }
    Outcome::Record(Record {
        t_ns: p.t_ns,
        channel: chans.get(p.iface),
        frame: p.frame,
        dir: p.dir,
    })
}

fn now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

impl Iterator for Reader {
    type Item = std::result::Result<Record, LineError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.split.active()
            || (self.mode == Mode::Log
                && self.split.start_once(&mut self.src, true, || LogChunks {
                    filter: self.filter.clone(),
                    chans: Channels::default(),
                }))
        {
            return self.split.next(&self.src, &mut |_| {});
        }
        loop {
            let line = match self.src.next_line()? {
                Ok(l) => l,
                Err(e) => return Some(Err(e)),
            };
            let (text, number, complete) = (line.text, line.number, line.complete);
            let filter = self.filter.as_ref();
            let p = match self.mode {
                Mode::Log => {
                    let o = log_mode_line(
                        text,
                        filter,
                        &mut self.chans,
                        &mut self.pre,
                        &mut self.skipped,
                    );
                    match self.src.outcome(o, number, complete) {
                        Some(r) => return Some(r),
                        None => continue,
                    }
                }
                Mode::Unknown if text.first() == Some(&b'(') => {
                    match log_mode_line(
                        text,
                        filter,
                        &mut self.chans,
                        &mut self.pre,
                        &mut self.skipped,
                    ) {
                        Outcome::Rejected(e) => match parse_screen_line(text, 0) {
                            Ok(p) => {
                                self.mode = Mode::Screen;
                                p
                            }
                            Err(_) => return Some(Err(self.src.error(number, complete, e))),
                        },
                        o => {
                            self.mode = Mode::Log;
                            match self.src.outcome(o, number, complete) {
                                Some(r) => return Some(r),
                                None => continue,
                            }
                        }
                    }
                }
                mode => {
                    let blank = text.trim_ascii().is_empty();
                    if blank || matches!(text.first(), Some(b'\t' | b'#')) {
                        self.skipped += u64::from(!blank);
                        continue;
                    }
                    match parse_screen_line(text, now_ns()) {
                        Ok(p) => {
                            self.mode = Mode::Screen;
                            p
                        }
                        Err(_) if mode == Mode::Unknown => {
                            self.skipped += 1;
                            self.foreign += 1;
                            continue;
                        }
                        Err(msg) => return Some(Err(self.src.error(number, complete, msg))),
                    }
                }
            };
            let o = record(p, filter, &mut self.chans, &mut self.pre);
            if let Some(r) = self.src.outcome(o, number, complete) {
                return Some(r);
            }
        }
    }
}

impl super::FrameReader for Reader {
    fn bytes_read(&self) -> u64 {
        self.src.bytes_read() + self.split.bytes()
    }
    fn total_bytes(&self) -> Option<u64> {
        self.src.total_bytes()
    }
    fn skipped_lines(&self) -> u64 {
        self.skipped + self.split.skipped()
    }
    fn unrecognised_lines(&self) -> u64 {
        self.foreign
    }
    fn set_id_filter(&mut self, filter: IdFilter) {
        self.filter = Some(filter);
    }
    fn prefiltered(&self) -> Prefiltered {
        self.split.prefiltered(self.pre)
    }
    fn set_threads(&mut self, n: usize) {
        Reader::set_threads(self, n);
    }
}

// ------------------------------------------------------------------------------------------
// Writer.

const HEX: &[u8; 16] = b"0123456789ABCDEF";

fn push_hex(out: &mut Vec<u8>, v: u32, digits: u32) {
    for i in (0..digits).rev() {
        out.push(HEX[((v >> (4 * i)) & 0xF) as usize]);
    }
}

/// Append the frame token as candump writes it (`123#11223344`, `12345678##5AA`, `123#R8`).
pub fn format_frame(f: &Frame, out: &mut Vec<u8>) {
    let (id, digits) = match (f.kind, f.extended) {
        (FrameKind::Error, _) => ((f.id & 0x1FFF_FFFF) | CAN_ERR_FLAG, 8),
        (_, true) => (f.id & 0x1FFF_FFFF, 8),
        (_, false) => (f.id & 0x7FF, 3),
    };
    push_hex(out, id, digits);
    out.push(b'#');
    if f.kind == FrameKind::Remote {
        out.push(b'R');
        let len = f.len.min(8);
        if len > 0 {
            out.push(HEX[len as usize]);
        }
        if let (Some(d), 8) = (f.raw_dlc, len) {
            out.push(b'_');
            out.push(HEX[(d & 0xF) as usize]);
        }
        return;
    }
    if f.fd && f.kind == FrameKind::Data {
        out.push(b'#');
        let flags =
            CANFD_FDF | if f.brs { CANFD_BRS } else { 0 } | if f.esi { CANFD_ESI } else { 0 };
        out.push(HEX[flags as usize]);
    }
    for &b in f.data() {
        out.push(HEX[(b >> 4) as usize]);
        out.push(HEX[(b & 0xF) as usize]);
    }
    if !f.fd
        && f.len == 8
        && let Some(d) = f.raw_dlc
    {
        out.push(b'_');
        out.push(HEX[(d & 0xF) as usize]);
    }
}

/// Append one whole log line (with `\n`). `with_dir` adds ` R` / ` T` like `candump -x`.
pub fn format_line(rec: &Record, with_dir: bool, out: &mut Vec<u8>) {
    let secs = rec.t_ns / 1_000_000_000;
    let us = (rec.t_ns % 1_000_000_000) / 1000;
    // `write!` into a Vec cannot fail.
    let _ = write!(out, "({secs:010}.{us:06}) {} ", rec.channel);
    format_frame(&rec.frame, out);
    if with_dir {
        match rec.dir {
            Some(Direction::Tx) => out.extend_from_slice(b" T"),
            _ => out.extend_from_slice(b" R"),
        }
    }
    out.push(b'\n');
}

/// candump log writer (`-` = standard output).
pub struct Writer {
    out: BufWriter<Box<dyn Write>>,
    line: Vec<u8>,
    with_dir: bool,
}

impl Writer {
    /// Create (truncate) a file, or standard output for `-`.
    pub fn create(path: &str) -> Result<Writer> {
        Ok(Writer::new(super::create_output(path)?))
    }

    /// Write to any sink.
    pub fn new(out: Box<dyn Write>) -> Writer {
        Writer {
            out: BufWriter::with_capacity(64 * 1024, out),
            line: Vec::with_capacity(256),
            with_dir: false,
        }
    }

    /// Append ` R` / ` T` to every line, as `candump -x -l` does (off by default).
    pub fn with_direction(mut self, on: bool) -> Writer {
        self.with_dir = on;
        self
    }
}

impl super::LogWriter for Writer {
    fn write(&mut self, rec: &Record) -> std::io::Result<()> {
        self.line.clear();
        format_line(rec, self.with_dir, &mut self.line);
        self.out.write_all(&self.line)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }
    fn finish(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn log(s: &str) -> Parsed<'_> {
        parse_log_line(s.as_bytes()).unwrap_or_else(|e| panic!("{s}: {e}"))
    }

    fn err(s: &str) -> String {
        parse_log_line(s.as_bytes()).expect_err(s)
    }

    fn line_of(rec: &Record) -> String {
        let mut v = Vec::new();
        format_line(rec, false, &mut v);
        String::from_utf8(v).unwrap()
    }

    #[test]
    fn classic_standard_and_extended_by_width() {
        let p = log("(1609779922.655421) vcan0 00000343#B204B9049C049C04");
        assert_eq!(p.t_ns, 1_609_779_922_655_421_000);
        assert_eq!(p.iface, "vcan0");
        assert_eq!(
            p.frame,
            Frame::classic(
                0x343,
                true,
                &[0xB2, 0x04, 0xB9, 0x04, 0x9C, 0x04, 0x9C, 0x04]
            )
        );
        let p = log("(1579857014.345944) can2 486#82967A6B006B07F8");
        assert_eq!(
            p.frame,
            Frame::classic(
                0x486,
                false,
                &[0x82, 0x96, 0x7A, 0x6B, 0x00, 0x6B, 0x07, 0xF8]
            )
        );
        let p = log("(1469439874.299654) can1 104#");
        assert_eq!(p.frame, Frame::classic(0x104, false, &[]));
    }

    #[test]
    fn fd_flags_any_nibble() {
        let p = log("(1735270588.936508) can0 120##500112233445566778899AABB");
        let data: Vec<u8> = (0..12).map(|i| i * 0x11).collect();
        assert_eq!(p.frame, Frame::fd(0x120, false, &data, true));
        let p = log("(1.000000) can0 120##3");
        assert!(p.frame.fd && p.frame.brs && p.frame.esi && p.frame.len == 0);
        let p = log("(1.000000) can0 120##C11");
        assert!(p.frame.fd && !p.frame.brs && !p.frame.esi);
        assert_eq!(
            err("(1.0) can0 120##511223344556677889900"),
            "CAN FD payload of 10 bytes is not a valid FD length (0-8, 12, 16, 20, 24, 32, 48, 64)"
        );
    }

    #[test]
    fn remote_raw_dlc_separators_case() {
        let p = log("(1735279048.349278) can1 110#R4");
        assert_eq!(
            (p.frame.kind, p.frame.len, p.frame.data()),
            (FrameKind::Remote, 4, &[][..])
        );
        let p = log("(1.0) can1 7a1#r");
        assert_eq!(
            (p.frame.id, p.frame.kind, p.frame.len),
            (0x7A1, FrameKind::Remote, 0)
        );
        let p = log("(1.0) can1 123#R8_9");
        assert_eq!((p.frame.len, p.frame.raw_dlc), (8, Some(9)));
        let p = log("(1.0) can1 123#1122334455667788_E");
        assert_eq!((p.frame.len, p.frame.raw_dlc), (8, Some(14)));
        let p = log("(1.0) can1 123#11.2233.44556677.88");
        assert_eq!(
            p.frame,
            Frame::classic(
                0x123,
                false,
                &[0x11, 0x22, 0x33, 0x44, 0x55, 0x66, 0x77, 0x88]
            )
        );
        let p = log("(1.0) can1 1ab#aabbCc");
        assert_eq!(p.frame, Frame::classic(0x1AB, false, &[0xAA, 0xBB, 0xCC]));
    }

    #[test]
    fn error_frames_direction_fractions_padding() {
        let p = log("(1.0) can0 20000080#0000000000000000");
        assert_eq!(
            (p.frame.kind, p.frame.id, p.frame.len),
            (FrameKind::Error, 0x80, 8)
        );
        let p = log("(1.000000) can0 3FF#55AA010203040506_D T");
        assert_eq!((p.dir, p.frame.raw_dlc), (Some(Direction::Tx), Some(13)));
        assert_eq!(log("(1.5) can0 123# R").dir, Some(Direction::Rx));
        assert_eq!(
            log("(1624997419.19263101) can1 218#").t_ns,
            1_624_997_419_192_631_010
        );
        assert_eq!(log("(1.123456789) can1 218#").t_ns, 1_123_456_789);
        assert_eq!(log("(1.12) can1 218#").t_ns, 1_120_000_000);
        assert_eq!(log("(000.000123) vcan0 0667BAF6#89").t_ns, 123_000);
        let p = log("(1.000000)   can0 123#");
        assert_eq!(p.iface, "can0");
    }

    #[test]
    fn malformed_lines_say_what_is_wrong() {
        assert_eq!(
            err("(1.0 can0 123#"),
            "expected a timestamp `(SECONDS.FRACTION)` at the start"
        );
        assert_eq!(err("(1.0) can0"), "missing frame after the interface name");
        assert_eq!(
            err("(1.0) can0 1234#11"),
            "id `1234` has 4 hex digits; expected 3 (standard) or 8 (extended)"
        );
        assert_eq!(
            err("(1.0) can0 800#11"),
            "standard id 0x800 exceeds 11 bits (max 7FF)"
        );
        assert_eq!(
            err("(1.0) can0 123#112"),
            "odd number of hex digits in data"
        );
        assert_eq!(err("(1.0) can0 123#11G2"), "unexpected `G` in data");
        assert_eq!(
            err("(1.0) can0 123#112233445566778899"),
            "more than 8 data bytes in a classic frame (CAN FD frames use `##`)"
        );
        assert_eq!(
            err("(1.0) can0 123#1122_9"),
            "a raw DLC (`_9`) needs exactly 8 data bytes, found 2"
        );
        assert_eq!(
            err("(1.0) can0 123#R9"),
            "remote frame length must be 0-8, found `9`"
        );
        assert_eq!(err("(1.0) can0 123 11"), "missing `#` after id");
    }

    #[test]
    fn writer_matches_candump() {
        let ch: Arc<str> = Arc::from("can0");
        let mut rec = Record {
            t_ns: 1_609_779_922_655_421_999,
            channel: ch,
            frame: Frame::classic(0x343, true, &[0xB2, 0x04]),
            dir: None,
        };
        assert_eq!(line_of(&rec), "(1609779922.655421) can0 00000343#B204\n");
        rec.frame = Frame::fd(0x14C, false, &[0xAB; 12], true);
        rec.t_ns = 5_000;
        assert_eq!(
            line_of(&rec),
            "(0000000000.000005) can0 14C##5ABABABABABABABABABABABAB\n"
        );
        rec.frame = Frame {
            kind: FrameKind::Remote,
            len: 8,
            raw_dlc: Some(9),
            ..Frame::classic(0x7A1, false, &[])
        };
        assert_eq!(line_of(&rec), "(0000000000.000005) can0 7A1#R8_9\n");
        rec.frame = Frame {
            kind: FrameKind::Error,
            ..Frame::classic(0x80, true, &[0; 8])
        };
        assert_eq!(
            line_of(&rec),
            "(0000000000.000005) can0 20000080#0000000000000000\n"
        );
    }

    #[test]
    fn absurd_wallclock_years_are_errors_not_panics() {
        for y in ["9223372036854775807", "100000000000000", "3000"] {
            let line = format!("({y}-01-01 00:00:00.000000)  can0  123   [1]  01");
            let e = parse_screen_line(line.as_bytes(), 0).err();
            assert!(
                e.as_deref()
                    .is_some_and(|e| e.starts_with("unreadable timestamp")),
                "{y}: {e:?}"
            );
        }
        let p = parse_screen_line(b"(2024-01-01 00:00:01.500000)  can0  123   [1]  01", 0);
        assert_eq!(p.map(|p| p.t_ns), Ok(1_704_067_201_500_000_000));
    }

    #[test]
    fn screen_lines() {
        let p = parse_screen_line(b"  can0       311   [8]  89 DF 24 92 49 25 FD FB", 7).unwrap();
        assert_eq!((p.t_ns, p.iface), (7, "can0"));
        assert_eq!(
            p.frame,
            Frame::classic(
                0x311,
                false,
                &[0x89, 0xDF, 0x24, 0x92, 0x49, 0x25, 0xFD, 0xFB]
            )
        );
        let p = parse_screen_line(b"  can0       314   [8]  remote request", 0).unwrap();
        assert_eq!((p.frame.kind, p.frame.len), (FrameKind::Remote, 8));
        let p = parse_screen_line(b" (2020-12-19 12:04:45.485261)  vcan0  0C8   [8]  31 30 30 2E 35 20 46 4D   '100.5 FM'", 0).unwrap();
        assert_eq!(p.t_ns, 1_608_379_485_485_261_000);
        let p = parse_screen_line(
            b"  vcan0  20000004   [8]  00 00 00 00 00 00 00 00   ERRORFRAME",
            0,
        )
        .unwrap();
        assert_eq!((p.frame.kind, p.frame.id), (FrameKind::Error, 4));
        let p = parse_screen_line(
            b" (000.000000)  can0  RX B -  581  [12]  00 00 FF FF FF FF FF FF 00 00 00 01",
            0,
        )
        .unwrap();
        assert!(p.frame.fd && p.frame.brs && !p.frame.esi && p.frame.len == 12);
        assert_eq!(p.dir, Some(Direction::Rx));
        assert!(parse_screen_line(b"  can0  123   [3]  11 22", 0).is_err());
    }
}
