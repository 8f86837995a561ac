//! PEAK-System trace files (`.trc`: PCAN-View, PCAN-Explorer, PCAN-Basic tools), file versions
//! 1.0, 1.1, 1.2, 1.3, 2.0 and 2.1 as in PEAK's "PEAK CAN TRC File Format".
//!
//! Reader: `;` lines are comments, except the directives `;$FILEVERSION=`, `;$STARTTIME=`
//! (days since 1899-12-30, fractional) and `;$COLUMNS=` (2.x: the letters of the columns in
//! order, `N,O,T,B,I,d,R,L,l,D`). Without `$FILEVERSION` the file is 1.0 (as python-can
//! assumes); without `$COLUMNS` a 2.x file has its version's columns. Message lines:
//! * 1.0 `N) O I L D…`, 1.1 `N) O T I L D…`, 1.2 `N) O B T I L D…`, 1.3 `N) O B T I - L D…`, with
//!   type `T` `Rx`/`Tx` (a frame), `Error` (an error frame: the id column is the error type),
//!   `Warng` (a bus warning, id `FFFFFFFF`: skipped and counted); the data column holds `RTR`
//!   for a remote frame (and `ERROR` for a 1.0 error frame).
//! * 2.x: `DT` data, `FD` CAN FD, `FB` FD + BRS, `FE` FD + ESI, `BI` FD + BRS + ESI, `RR` remote
//!   request are frames; `ER` is an error frame; `ST` (status), `EC` (error counters), `EV`
//!   (user event) and any other two-letter type are skipped and counted. 2.0 has the data length
//!   (`l`), 2.1 the DLC (`L`).
//!
//! Timestamps: `$STARTTIME` rounded to the microsecond (PEAK writes 10 decimals, 8.64 µs)
//! plus the time offset (ms: 1.0 whole ms, 1.1 0.1 ms, 1.2 and later µs). A start time before
//! 1970 (python-can's test files write `0`) is no start time: times are then offsets. Buses are
//! the TRC bus numbers as text (`"1"`, one bus `"1"` in versions without a bus column); a
//! `;   canekf bus N = NAME` comment (written by our writer for names that are not `can<N-1>`)
//! is reported through `FrameReader::interface_name`.
//!
//! Error frames: a TRC error frame carries an error type (1 bit, 2 form, 4 stuff, 8 other), a
//! direction, the bit position and the two error counters. It is read as a SocketCAN error
//! frame of class `CAN_ERR_BUSERROR`, plus `CAN_ERR_PROT` with data[2] the protocol error type
//! (`CAN_ERR_PROT_BIT`/`FORM`/`STUFF`) for a bit, form or stuff error, plus `CAN_ERR_CNT` with
//! data[6] the Tx and data[7] the Rx error counter when a counter is not 0; writing maps back
//! (the bit position and other classes are not kept). So a plain bus error (`20000080#00…`,
//! what ASC and asc2log hold) survives a TRC round trip.
//!
//! Writer: file version 2.1 by default (what python-can's `TRCWriter` writes), any other with
//! [`Writer::with_version`]; the layout of PEAK's examples, CR LF line ends, message numbers
//! from 1, `$STARTTIME` = the first frame's time (to the µs, 12 decimals), offsets rounded to
//! the version's resolution. Versions without a bus column (1.0, 1.1, 2.0) refuse a second bus;
//! 1.x refuses CAN FD frames (it cannot hold them): the write fails with a message saying so.

use super::candump::{Channels, FD_LENGTHS, nibble};
use super::input::{IdFilter, Prefiltered};
use super::lines::{LineSource, split_tokens};
use crate::error::{LineError, Result};
use crate::frame::{Direction, Frame, FrameKind, MAX_DATA, Record};
use std::collections::HashMap;
use std::io::{BufWriter, Write};
use std::sync::Arc;

/// Days from 1899-12-30 (the `$STARTTIME` epoch) to 1970-01-01.
const EPOCH_DAYS: u64 = 25_569;
const NS_PER_DAY: u64 = 86_400_000_000_000;

/// SocketCAN error classes and protocol error types used for TRC error frames.
pub const CAN_ERR_PROT: u32 = 0x08;
pub const CAN_ERR_BUSERROR: u32 = 0x80;
pub const CAN_ERR_CNT: u32 = 0x200;
const PROT_BIT: u8 = 0x01;
const PROT_FORM: u8 = 0x02;
const PROT_STUFF: u8 = 0x04;
const PROT_BIT0: u8 = 0x08;
const PROT_BIT1: u8 = 0x10;

/// A TRC file version.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, clap::ValueEnum, Default)]
pub enum Version {
    #[value(name = "1.0")]
    V1_0,
    #[value(name = "1.1")]
    V1_1,
    #[value(name = "1.2")]
    V1_2,
    #[value(name = "1.3")]
    V1_3,
    #[value(name = "2.0")]
    V2_0,
    #[default]
    #[value(name = "2.1")]
    V2_1,
}

impl Version {
    /// `"2.1"` etc.
    pub fn name(self) -> &'static str {
        match self {
            Version::V1_0 => "1.0",
            Version::V1_1 => "1.1",
            Version::V1_2 => "1.2",
            Version::V1_3 => "1.3",
            Version::V2_0 => "2.0",
            Version::V2_1 => "2.1",
        }
    }

    fn parse(s: &str) -> Option<Version> {
        Some(match s.trim() {
            "1.0" => Version::V1_0,
            "1.1" => Version::V1_1,
            "1.2" => Version::V1_2,
            "1.3" => Version::V1_3,
            "2.0" => Version::V2_0,
            "2.1" => Version::V2_1,
            _ => return None,
        })
    }

    /// Resolution of the time offset, in ns.
    pub fn resolution_ns(self) -> i64 {
        match self {
            Version::V1_0 => 1_000_000,
            Version::V1_1 => 100_000,
            _ => 1_000,
        }
    }

    fn has_bus(self) -> bool {
        matches!(self, Version::V1_2 | Version::V1_3 | Version::V2_1)
    }

    fn default_columns(self) -> &'static [u8] {
        match self {
            Version::V2_0 => b"NOTIdlD",
            _ => b"NOTBIdRLD",
        }
    }
}

/// `$STARTTIME` (days since 1899-12-30, decimal) to ns since the Unix epoch, rounded to the
/// microsecond; `Some(0)` for a time before 1970 (no usable start), `None` when unreadable.
pub fn parse_start_time(s: &[u8]) -> Option<u64> {
    let s = s.trim_ascii();
    let s = s.strip_suffix(b";").unwrap_or(s).trim_ascii();
    let (int, frac) = match s.iter().position(|&c| c == b'.') {
        Some(d) => (&s[..d], &s[d + 1..]),
        None => (s, &b""[..]),
    };
    if int.is_empty() || int.len() > 9 || !int.iter().all(u8::is_ascii_digit) {
        return None;
    }
    if !frac.iter().all(u8::is_ascii_digit) {
        return None;
    }
    let days: u64 = std::str::from_utf8(int).ok()?.parse().ok()?;
    let frac = &frac[..frac.len().min(18)];
    let mut num: u128 = 0;
    let mut den: u128 = 1;
    for &c in frac {
        num = num * 10 + u128::from(c - b'0');
        den *= 10;
    }
    let frac_ns = (num * u128::from(NS_PER_DAY) + den / 2) / den;
    if days < EPOCH_DAYS {
        return Some(0);
    }
    let ns = u128::from(days - EPOCH_DAYS) * u128::from(NS_PER_DAY) + frac_ns;
    let us = (ns + 500) / 1000;
    u64::try_from(us * 1000).ok()
}

/// ns since the Unix epoch as `$STARTTIME`: days since 1899-12-30 with 12 decimals (86.4 ns,
/// so that [`parse_start_time`] gives back the same microsecond).
pub fn format_start_time(t_ns: u64) -> String {
    let days = EPOCH_DAYS + t_ns / NS_PER_DAY;
    let rem = u128::from(t_ns % NS_PER_DAY);
    let scale: u128 = 1_000_000_000_000;
    let mut frac = (rem * scale + u128::from(NS_PER_DAY) / 2) / u128::from(NS_PER_DAY);
    let mut days = days;
    if frac >= scale {
        frac -= scale;
        days += 1;
    }
    format!("{days}.{frac:012}")
}

/// A time offset in ms (`1059.900`, `-2.5`, `1841`) to ns.
fn parse_ms(tok: &[u8]) -> Option<i64> {
    let (neg, t) = match tok.strip_prefix(b"-") {
        Some(t) => (true, t),
        None => (false, tok),
    };
    let (int, frac) = match t.iter().position(|&c| c == b'.') {
        Some(d) => (&t[..d], &t[d + 1..]),
        None => (t, &b""[..]),
    };
    if int.is_empty()
        || int.len() > 13
        || !int.iter().all(u8::is_ascii_digit)
        || !frac.iter().all(u8::is_ascii_digit)
    {
        return None;
    }
    let ms: i64 = std::str::from_utf8(int).ok()?.parse().ok()?; // ≤ 13 digits: fits
    let mut sub: i64 = 0;
    for k in 0..6 {
        sub = sub * 10 + frac.get(k).map_or(0, |c| i64::from(c - b'0'));
    }
    let ns = ms.checked_mul(1_000_000)?.checked_add(sub)?;
    Some(if neg { -ns } else { ns })
}

fn hex_u32(tok: &[u8]) -> Option<u32> {
    if tok.is_empty() || tok.len() > 8 {
        return None;
    }
    let mut v: u32 = 0;
    for &c in tok {
        v = (v << 4) | u32::from(nibble(c)?);
    }
    Some(v)
}

fn byte(tok: &[u8]) -> Option<u8> {
    match tok {
        [a, b] => Some((nibble(*a)? << 4) | nibble(*b)?),
        _ => None,
    }
}

fn dec(tok: &[u8], max: u32) -> Option<u32> {
    if tok.is_empty() || tok.len() > 10 || !tok.iter().all(u8::is_ascii_digit) {
        return None;
    }
    let v: u64 = std::str::from_utf8(tok).ok()?.parse().ok()?;
    (v <= u64::from(max)).then_some(v as u32)
}

fn s(tok: &[u8]) -> String {
    super::lines::excerpt(tok)
}

fn dir_of(tok: &[u8]) -> Option<Direction> {
    match tok {
        b"Rx" | b"RX" | b"rx" => Some(Direction::Rx),
        b"Tx" | b"TX" | b"tx" => Some(Direction::Tx),
        _ => None,
    }
}

/// An id column: 4 hex digits (or fewer) standard, more extended (as python-can decides).
fn parse_id(tok: &[u8]) -> std::result::Result<(u32, bool), String> {
    let id = hex_u32(tok).ok_or_else(|| format!("expected a CAN id (hex), found `{}`", s(tok)))?;
    let ext = tok.len() > 4;
    if ext && id > 0x1FFF_FFFF {
        return Err(format!("extended id 0x{id:X} exceeds 29 bits"));
    }
    if !ext && id > 0x7FF {
        return Err(format!(
            "standard id 0x{id:X} exceeds 11 bits (extended ids have 8 digits)"
        ));
    }
    Ok((id, ext))
}

/// Data bytes: exactly `len` hex bytes.
fn parse_data(
    toks: &[&[u8]],
    len: usize,
    payload: &mut [u8; MAX_DATA],
) -> std::result::Result<(), String> {
    if toks.len() < len {
        return Err(format!(
            "length {len} needs {len} data bytes, found {}",
            toks.len()
        ));
    }
    if toks.len() > len {
        return Err(format!("more data bytes than the length {len} says"));
    }
    for (k, t) in toks.iter().enumerate() {
        payload[k] = byte(t).ok_or_else(|| {
            format!(
                "expected data byte {} of {len} (2 hex digits), found `{}`",
                k + 1,
                s(t)
            )
        })?;
    }
    Ok(())
}

/// A TRC error frame (type, Rx and Tx error counter) as a SocketCAN error frame.
fn error_frame(ty: u8, rx_count: u8, tx_count: u8) -> Frame {
    let prot = match ty {
        1 => PROT_BIT,
        2 => PROT_FORM,
        4 => PROT_STUFF,
        _ => 0,
    };
    let mut data = [0u8; 8];
    let mut class = CAN_ERR_BUSERROR;
    if prot != 0 {
        class |= CAN_ERR_PROT;
        data[2] = prot;
    }
    if rx_count != 0 || tx_count != 0 {
        class |= CAN_ERR_CNT;
        data[6] = tx_count;
        data[7] = rx_count;
    }
    Frame {
        kind: FrameKind::Error,
        ..Frame::classic(class, true, &data)
    }
}

/// The TRC error type and counters (rx, tx) of an error frame.
fn error_fields(f: &Frame) -> (u8, u8, u8) {
    let d = f.data();
    let at = |i: usize| d.get(i).copied().unwrap_or(0);
    let ty = if f.id & CAN_ERR_PROT != 0 {
        let p = at(2);
        if p & (PROT_BIT | PROT_BIT0 | PROT_BIT1) != 0 {
            1
        } else if p & PROT_FORM != 0 {
            2
        } else if p & PROT_STUFF != 0 {
            4
        } else {
            8
        }
    } else {
        8
    };
    let (rx, tx) = if f.id & CAN_ERR_CNT != 0 {
        (at(7), at(6))
    } else {
        (0, 0)
    };
    (ty, rx, tx)
}

/// What one message line is.
#[derive(Debug, PartialEq)]
pub enum Event {
    Frame {
        bus: u32,
        offset_ns: i64,
        frame: Frame,
        dir: Option<Direction>,
    },
    /// A status, warning, error-counter or user event: skipped.
    Other,
}

/// Parse a 1.x message line. `version` `None`: no `$FILEVERSION` (1.0, or 1.1 when the third
/// column is a type).
pub fn parse_v1(toks: &[&[u8]], version: Option<Version>) -> std::result::Result<Event, String> {
    let t0 = toks[0];
    let num_ok =
        t0.len() >= 2 && t0.ends_with(b")") && t0[..t0.len() - 1].iter().all(u8::is_ascii_digit);
    if !num_ok {
        return Err(format!(
            "expected a message number like `12)` (TRC 1.x), found `{}`",
            s(t0)
        ));
    }
    let get = |i: usize, what: &str| -> std::result::Result<&[u8], String> {
        toks.get(i)
            .copied()
            .ok_or_else(|| format!("missing {what}"))
    };
    let o = get(1, "time offset")?;
    let offset_ns =
        parse_ms(o).ok_or_else(|| format!("expected the time offset in ms, found `{}`", s(o)))?;
    let is_type = |t: &[u8]| matches!(t, b"Rx" | b"Tx" | b"Warng" | b"Error");
    let v = match version {
        Some(v) => v,
        None if toks.get(2).is_some_and(|t| is_type(t)) => Version::V1_1,
        None => Version::V1_0,
    };
    let mut i = 2;
    let mut bus = 1;
    if v >= Version::V1_2 {
        let b = get(i, "bus number")?;
        bus =
            dec(b, u32::MAX).ok_or_else(|| format!("expected the bus number, found `{}`", s(b)))?;
        i += 1;
    }
    let mut typ: Option<&[u8]> = None;
    if v >= Version::V1_1 {
        let t = get(i, "type (Rx, Tx, Error, Warng)")?;
        if !is_type(t) {
            return Err(format!(
                "expected the type Rx, Tx, Error or Warng, found `{}`",
                s(t)
            ));
        }
        typ = Some(t);
        i += 1;
    }
    let id_t = get(i, "id")?;
    i += 1;
    if v >= Version::V1_3 {
        get(i, "reserved column (`-`)")?;
        i += 1;
    }
    if typ == Some(b"Warng") || id_t == b"FFFFFFFF" {
        return Ok(Event::Other);
    }
    let l = get(i, "data length code")?;
    let dlc = dec(l, 15)
        .ok_or_else(|| format!("expected the data length code 0-15, found `{}`", s(l)))?
        as u8;
    i += 1;
    let rest = &toks[i.min(toks.len())..];
    let dir = match typ {
        Some(b"Tx") => Some(Direction::Tx),
        Some(b"Rx") => Some(Direction::Rx),
        _ => None,
    };
    let error_data = if typ == Some(b"Error") {
        Some(rest)
    } else if rest.first() == Some(&&b"ERROR"[..]) {
        Some(&rest[1..])
    } else {
        None
    };
    if let Some(d) = error_data {
        let ty = hex_u32(id_t).ok_or_else(|| {
            format!(
                "expected the error type (hex) in the id column, found `{}`",
                s(id_t)
            )
        })?;
        let mut payload = [0u8; MAX_DATA];
        parse_data(d, d.len().min(8), &mut payload).map_err(|_| {
            "expected up to 8 hex bytes (direction, position, Rx and Tx error counter) after an error".to_string()
        })?;
        return Ok(Event::Frame {
            bus,
            offset_ns,
            frame: error_frame(ty as u8, payload[2], payload[3]),
            dir,
        });
    }
    let (id, extended) = parse_id(id_t)?;
    let mut f = Frame {
        id,
        extended,
        len: dlc.min(8),
        raw_dlc: (dlc > 8).then_some(dlc),
        ..Frame::default()
    };
    if rest.first() == Some(&&b"RTR"[..]) {
        if rest.len() > 1 {
            return Err("unexpected columns after `RTR`".into());
        }
        f.kind = FrameKind::Remote;
    } else {
        parse_data(rest, f.len as usize, &mut f.payload)?;
    }
    Ok(Event::Frame {
        bus,
        offset_ns,
        frame: f,
        dir,
    })
}

/// Parse a 2.x message line with the columns `cols` (letters in order).
pub fn parse_v2(toks: &[&[u8]], cols: &[u8]) -> std::result::Result<Event, String> {
    let pos = |c: u8| cols.iter().position(|&x| x == c);
    let t_at = pos(b'T').ok_or("the $COLUMNS header has no type column (T)")?;
    let typ = toks
        .get(t_at)
        .copied()
        .ok_or("missing message type column")?;
    let o_at = pos(b'O').ok_or("the $COLUMNS header has no time offset column (O)")?;
    let o = toks.get(o_at).copied().ok_or("missing time offset")?;
    let offset_ns =
        parse_ms(o).ok_or_else(|| format!("expected the time offset in ms, found `{}`", s(o)))?;
    let (fd, brs, esi, remote) = match typ {
        b"DT" => (false, false, false, false),
        b"FD" => (true, false, false, false),
        b"FB" => (true, true, false, false),
        b"FE" => (true, false, true, false),
        b"BI" => (true, true, true, false),
        b"RR" => (false, false, false, true),
        b"ER" => return parse_er(toks, cols, t_at, offset_ns),
        t if t.len() == 2 && t.iter().all(u8::is_ascii_uppercase) => return Ok(Event::Other),
        t => {
            return Err(format!(
                "expected a message type (DT, FD, FB, FE, BI, RR, ER, ST, EC, EV), found `{}`",
                s(t)
            ));
        }
    };
    let col = |c: u8, what: &str| -> std::result::Result<Option<&[u8]>, String> {
        match pos(c) {
            None => Ok(None),
            Some(i) => toks
                .get(i)
                .copied()
                .map(Some)
                .ok_or_else(|| format!("missing {what} column")),
        }
    };
    let bus = match col(b'B', "bus")? {
        None => 1,
        Some(b) => {
            dec(b, u32::MAX).ok_or_else(|| format!("expected the bus number, found `{}`", s(b)))?
        }
    };
    let id_t = col(b'I', "id")?.ok_or("the $COLUMNS header has no id column (I)")?;
    let (id, extended) = parse_id(id_t)?;
    let dir = match col(b'd', "direction")? {
        None => None,
        Some(d) => Some(dir_of(d).ok_or_else(|| format!("expected Rx or Tx, found `{}`", s(d)))?),
    };
    let mut f = Frame {
        id,
        extended,
        fd,
        brs,
        esi,
        ..Frame::default()
    };
    if let Some(l) = col(b'L', "data length code")? {
        let dlc =
            dec(l, 15).ok_or_else(|| format!("expected the DLC 0-15, found `{}`", s(l)))? as u8;
        if fd {
            f.len = FD_LENGTHS[dlc as usize];
        } else {
            f.len = dlc.min(8);
            f.raw_dlc = (dlc > 8).then_some(dlc);
        }
    } else if let Some(l) = col(b'l', "data length")? {
        let len = dec(l, 64)
            .ok_or_else(|| format!("expected the data length 0-64, found `{}`", s(l)))?
            as u8;
        if fd && !FD_LENGTHS.contains(&len) {
            return Err(format!("data length {len} is not a valid CAN FD length"));
        }
        if !fd && len > 8 {
            return Err(format!(
                "{} frame with data length {len} (classic CAN holds 8 bytes)",
                s(typ)
            ));
        }
        f.len = len;
    } else {
        return Err("the $COLUMNS header has no length column (L or l)".into());
    }
    let data_at = pos(b'D').unwrap_or(cols.len());
    let rest = &toks[data_at.min(toks.len())..];
    if remote {
        f.kind = FrameKind::Remote;
        if !rest.is_empty() {
            return Err("a remote request (RR) has no data bytes".into());
        }
    } else {
        parse_data(rest, f.len as usize, &mut f.payload)?;
    }
    Ok(Event::Frame {
        bus,
        offset_ns,
        frame: f,
        dir,
    })
}

/// The time of a 2.x frame line (`DT`, `FD`, `FB`, `FE`, `BI`, `RR`) with a readable time
/// offset and id that `filter` does not want: such a line is skipped before the rest of it is
/// parsed. `None` for every other line.
fn v2_unwanted(toks: &[&[u8]], cols: &[u8], start: u64, filter: &IdFilter) -> Option<u64> {
    let at = |c: u8| cols.iter().position(|&x| x == c).and_then(|i| toks.get(i));
    if !matches!(*at(b'T')?, b"DT" | b"FD" | b"FB" | b"FE" | b"BI" | b"RR") {
        return None;
    }
    let offset_ns = parse_ms(at(b'O')?)?;
    let (id, ext) = parse_id(at(b'I')?).ok()?;
    if filter.wants(id, ext) {
        return None;
    }
    u64::try_from((i128::from(start) + i128::from(offset_ns)).max(0)).ok()
}

/// An `ER` line: 2.0 leaves the id and length columns blank, 2.1 writes `-` and the length.
fn parse_er(
    toks: &[&[u8]],
    cols: &[u8],
    t_at: usize,
    offset_ns: i64,
) -> std::result::Result<Event, String> {
    let mut k = t_at + 1;
    let mut bus = 1;
    let mut dir = None;
    let mut blank_id = false;
    let mut len: Option<usize> = None;
    let mut data: &[&[u8]] = &[];
    for &c in &cols[t_at + 1..] {
        let tok = toks.get(k).copied();
        match c {
            b'D' => {
                data = &toks[k.min(toks.len())..];
                break;
            }
            b'I' if tok.and_then(dir_of).is_some() => blank_id = true,
            b'L' | b'l' if blank_id => {}
            b'L' | b'l' => {
                let t = tok.ok_or("missing length column")?;
                len = Some(
                    dec(t, 64)
                        .ok_or_else(|| format!("expected the data length, found `{}`", s(t)))?
                        as usize,
                );
                k += 1;
            }
            b'B' => {
                let t = tok.ok_or("missing bus column")?;
                bus = dec(t, u32::MAX)
                    .ok_or_else(|| format!("expected the bus number, found `{}`", s(t)))?;
                k += 1;
            }
            b'd' => {
                let t = tok.ok_or("missing direction column")?;
                dir =
                    Some(dir_of(t).ok_or_else(|| format!("expected Rx or Tx, found `{}`", s(t)))?);
                k += 1;
            }
            _ => k += 1,
        }
    }
    if data.len() > 8 {
        return Err("an error frame (ER) has at most 8 data bytes".into());
    }
    let mut payload = [0u8; MAX_DATA];
    parse_data(data, len.unwrap_or(data.len()), &mut payload)?;
    Ok(Event::Frame {
        bus,
        offset_ns,
        frame: error_frame(payload[0], payload[3], payload[4]),
        dir,
    })
}

/// Streaming TRC reader.
pub struct Reader {
    src: LineSource,
    version: Option<Version>,
    start: u64,
    cols: Option<Vec<u8>>,
    chans: Channels,
    names: HashMap<u32, Arc<str>>,
    skipped: u64,
    foreign: u64,
    filter: Option<IdFilter>,
    pre: Prefiltered,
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
            version: None,
            start: 0,
            cols: None,
            chans: Channels::default(),
            names: HashMap::new(),
            skipped: 0,
            foreign: 0,
            filter: None,
            pre: Prefiltered::default(),
        }
    }

    /// The file version (`None` before `$FILEVERSION`: a 1.0 file).
    pub fn version(&self) -> Option<Version> {
        self.version
    }

    /// A `;` line: a directive or a comment.
    fn comment(&mut self, t: &[u8]) -> std::result::Result<(), String> {
        self.skipped += 1;
        let Some(d) = t.strip_prefix(b";$") else {
            // `;   canekf bus N = NAME`
            let toks: Vec<&[u8]> = t[1..]
                .split(|c| c.is_ascii_whitespace())
                .filter(|x| !x.is_empty())
                .collect();
            if toks.len() == 5
                && toks[0] == b"canekf"
                && toks[1] == b"bus"
                && toks[3] == b"="
                && let (Some(n), Ok(name)) = (dec(toks[2], u32::MAX), std::str::from_utf8(toks[4]))
            {
                self.names.insert(n, Arc::from(name));
            }
            return Ok(());
        };
        let (key, val) = match d.iter().position(|&c| c == b'=') {
            Some(e) => (&d[..e], &d[e + 1..]),
            None => (d, &b""[..]),
        };
        match key.trim_ascii() {
            b"FILEVERSION" => {
                let v = std::str::from_utf8(val).ok().and_then(Version::parse);
                match v {
                    Some(v) => self.version = Some(v),
                    None => {
                        return Err(format!(
                            "unsupported TRC file version `{}` (expected 1.0, 1.1, 1.2, 1.3, 2.0 or 2.1)",
                            s(val)
                        ));
                    }
                }
            }
            b"STARTTIME" => match parse_start_time(val) {
                Some(t) => self.start = t,
                None => {
                    return Err(format!(
                        "unreadable $STARTTIME `{}` (expected days since 1899-12-30, e.g. 44548.6028595139)",
                        s(val)
                    ));
                }
            },
            b"COLUMNS" => {
                let mut cols = Vec::new();
                for c in val.split(|&c| c == b',') {
                    match c.trim_ascii() {
                        [l] if b"NOTBIdRLlD".contains(l) => cols.push(*l),
                        _ => {
                            return Err(format!(
                                "unreadable $COLUMNS `{}` (expected letters of N,O,T,B,I,d,R,L,l,D separated by commas)",
                                s(val)
                            ));
                        }
                    }
                }
                self.cols = Some(cols);
            }
            _ => {}
        }
        Ok(())
    }
}

impl Iterator for Reader {
    type Item = std::result::Result<Record, LineError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            let line = match self.src.next_line()? {
                Ok(l) => l,
                Err(e) => return Some(Err(e)),
            };
            let (number, complete) = (line.number, line.complete);
            let text = line.text.trim_ascii();
            if text.is_empty() {
                continue;
            }
            if text[0] == b';' {
                let text = text.to_vec();
                if let Err(msg) = self.comment(&text) {
                    return Some(Err(self.src.error(number, complete, msg)));
                }
                continue;
            }
            let mut toks: [&[u8]; 100] = [b""; 100];
            let (mut n, mut i) = (0, 0);
            // A 2.x line with an id filter: the columns up to the type, time and id first, and
            // a frame of an id nobody asked for is skipped before the rest is split.
            if let (Some(v @ (Version::V2_0 | Version::V2_1)), Some(f)) =
                (self.version, &self.filter)
            {
                let cols = self.cols.as_deref().unwrap_or(v.default_columns());
                let need = b"TOI"
                    .iter()
                    .filter_map(|c| cols.iter().position(|x| x == c))
                    .max()
                    .map_or(0, |m| m + 1);
                (n, i) = split_tokens(text, 0, &mut toks, 0, need.min(100));
                if let Some(t_ns) = v2_unwanted(&toks[..n], cols, self.start, f) {
                    self.pre.saw(t_ns, true);
                    continue;
                }
            }
            (n, i) = split_tokens(text, i, &mut toks, n, 100);
            if i < text.len() && !text[i..].trim_ascii().is_empty() {
                return Some(Err(self.src.error(number, complete, "too many columns")));
            }
            let toks = &toks[..n];
            let ev = match self.version {
                Some(v @ (Version::V2_0 | Version::V2_1)) => {
                    let cols = self.cols.as_deref().unwrap_or(v.default_columns());
                    parse_v2(toks, cols)
                }
                None if self.cols.is_some() => parse_v2(toks, self.cols.as_deref().unwrap_or(b"")),
                v => parse_v1(toks, v),
            };
            match ev {
                Ok(Event::Other) => {
                    self.skipped += 1;
                    continue;
                }
                Ok(Event::Frame {
                    bus,
                    offset_ns,
                    frame,
                    dir,
                }) => {
                    let t = i128::from(self.start) + i128::from(offset_ns);
                    let Ok(t_ns) = u64::try_from(t.max(0)) else {
                        return Some(Err(self.src.error(
                            number,
                            complete,
                            "timestamp out of range",
                        )));
                    };
                    if !self.pre.admit(self.filter.as_ref(), t_ns, &frame) {
                        continue;
                    }
                    let channel = self.chans.number(bus);
                    return Some(Ok(Record {
                        t_ns,
                        channel,
                        frame,
                        dir,
                    }));
                }
                Err(msg) => {
                    if self.version.is_none() && self.cols.is_none() && number <= 50 {
                        // Not even the first message line of a TRC file.
                        self.foreign += 1;
                    }
                    return Some(Err(self.src.error(number, complete, msg)));
                }
            }
        }
    }
}

impl super::FrameReader for Reader {
    fn bytes_read(&self) -> u64 {
        self.src.bytes_read()
    }
    fn set_id_filter(&mut self, filter: IdFilter) {
        self.filter = Some(filter);
    }
    fn prefiltered(&self) -> Prefiltered {
        self.pre
    }
    fn total_bytes(&self) -> Option<u64> {
        self.src.total_bytes()
    }
    fn skipped_lines(&self) -> u64 {
        self.skipped
    }
    fn unrecognised_lines(&self) -> u64 {
        self.foreign
    }
    fn interface_name(&self, channel: &str) -> Option<Arc<str>> {
        self.names.get(&channel.parse().ok()?).cloned()
    }
    fn format_detail(&self) -> Option<String> {
        Some(format!(
            "file version {}",
            self.version.map_or("1.0 (no $FILEVERSION)", Version::name)
        ))
    }
}

// ------------------------------------------------------------------------------------------
// Writer.

/// TRC writer (`-` = standard output).
pub struct Writer {
    out: BufWriter<Box<dyn Write>>,
    version: Version,
    line: String,
    start: Option<u64>,
    number: u64,
    channels: Vec<(Arc<str>, u32)>,
    finished: bool,
}

/// ns since the epoch as `DD.MM.YYYY HH:MM:SS.mmm.u` (UTC), PEAK's `Start time:` comment.
fn human_time(t_ns: u64) -> String {
    let date = super::asc::format_date(t_ns);
    // `Wed Dec 16 21:06:13.191 2026` → pieces.
    let p: Vec<&str> = date.split(' ').collect();
    let month = [
        "Jan", "Feb", "Mar", "Apr", "May", "Jun", "Jul", "Aug", "Sep", "Oct", "Nov", "Dec",
    ]
    .iter()
    .position(|m| *m == p[1])
    .map_or(1, |i| i + 1);
    let tenth = (t_ns % 1_000_000) / 100_000;
    format!("{}.{month:02}.{} {}.{tenth}", p[2], p[4], p[3])
}

impl Writer {
    /// Create (truncate) a file, or standard output for `-`; version 2.1.
    pub fn create(path: &str) -> Result<Writer> {
        Ok(Writer::new(super::create_output(path)?))
    }

    /// Write to any sink; version 2.1.
    pub fn new(out: Box<dyn Write>) -> Writer {
        Writer {
            out: BufWriter::with_capacity(64 * 1024, out),
            version: Version::V2_1,
            line: String::with_capacity(256),
            start: None,
            number: 0,
            channels: Vec::new(),
            finished: false,
        }
    }

    /// Write this file version instead of 2.1.
    pub fn with_version(mut self, v: Version) -> Writer {
        self.version = v;
        self
    }

    fn header(&mut self, start: u64) -> std::io::Result<()> {
        let v = self.version;
        let mut h = String::new();
        if v >= Version::V1_1 {
            h.push_str(&format!(";$FILEVERSION={}\r\n", v.name()));
            h.push_str(&format!(";$STARTTIME={}\r\n", format_start_time(start)));
        } else {
            h.push_str(
                ";##########################################################################\r\n",
            );
        }
        match v {
            Version::V2_0 => h.push_str(";$COLUMNS=N,O,T,I,d,l,D\r\n"),
            Version::V2_1 => h.push_str(";$COLUMNS=N,O,T,B,I,d,R,L,D\r\n"),
            _ => {}
        }
        h.push_str(&format!(
            ";\r\n;   Start time: {} (UTC)\r\n;   Generated by canekf {}\r\n;\r\n",
            human_time(start),
            env!("CARGO_PKG_VERSION")
        ));
        let cols = match v {
            Version::V1_0 => {
                ";   Message Number, Time Offset (ms), ID (hex), Data Length Code, Data Bytes (hex) ...\r\n;----+-   ---+---  ----+---  +  -+ -- -- ..."
            }
            Version::V1_1 => {
                ";   Message Number, Time Offset (ms), Type, ID (hex), Data Length Code, Data Bytes (hex) ...\r\n;---+--   ----+----  --+--  ----+---  +  -+ -- -- -- -- -- -- --"
            }
            Version::V1_2 => {
                ";   Message Number, Time Offset (ms), Bus, Type, ID (hex), Data Length Code, Data Bytes (hex) ...\r\n;---+--   ----+------  +  --+--  ----+---  +  -+ -- -- -- -- -- -- --"
            }
            Version::V1_3 => {
                ";   Message Number, Time Offset (ms), Bus, Type, ID (hex), Reserved, Data Length Code, Data Bytes (hex) ...\r\n;---+-- ------+------ +- --+-- ----+--- +- -+-- -+ -- -- -- -- -- -- --"
            }
            Version::V2_0 => {
                ";   Message Number, Time Offset (ms), Type, ID (hex), Rx/Tx, Data Length, Data (hex) ...\r\n;---+-- ------+------ +- --+----- +- +- +- -- -- -- -- -- -- --"
            }
            Version::V2_1 => {
                ";   Message Number, Time Offset (ms), Type, Bus, ID (hex), Rx/Tx, Reserved, Data Length Code, Data (hex) ...\r\n;---+-- ------+------ +- +- --+----- +- +- +--- +- -- -- -- -- -- -- --"
            }
        };
        h.push_str(cols);
        h.push_str("\r\n");
        self.out.write_all(h.as_bytes())
    }

    /// TRC bus number for a record's channel: a number stays; `can<K>` is K+1; other names get
    /// the lowest free number (announced in a `;   canekf bus N = NAME` comment).
    fn bus(&mut self, name: &Arc<str>) -> std::io::Result<u32> {
        if let Some((_, n)) = self
            .channels
            .iter()
            .find(|(c, _)| Arc::ptr_eq(c, name) || c == name)
        {
            return Ok(*n);
        }
        if !self.version.has_bus() && !self.channels.is_empty() {
            return Err(std::io::Error::other(format!(
                "TRC {} has no bus column: cannot write a second bus (`{name}` after `{}`); write TRC 2.1 or 1.3, or select one bus with --iface/--channel",
                self.version.name(),
                self.channels[0].0
            )));
        }
        let taken = |n: u32, ch: &[(Arc<str>, u32)]| ch.iter().any(|(_, m)| *m == n);
        let wanted = name
            .parse::<u32>()
            .ok()
            .filter(|&n| n >= 1)
            .or_else(|| {
                name.strip_prefix("can")
                    .and_then(|k| k.parse::<u32>().ok())
                    .filter(|k| k.to_string() == name[3..])
                    .and_then(|k| k.checked_add(1))
            })
            .filter(|&n| !taken(n, &self.channels));
        let mut n = match wanted {
            Some(n) => n,
            None => (1..).find(|&n| !taken(n, &self.channels)).unwrap_or(1),
        };
        if !self.version.has_bus() {
            n = 1;
        }
        let canonical = name.parse::<u32>().ok() == Some(n) || **name == *format!("can{}", n - 1);
        if !canonical && !name.chars().any(char::is_whitespace) && !name.is_empty() {
            write!(self.out, ";   canekf bus {n} = {name}\r\n")?;
        }
        self.channels.push((name.clone(), n));
        Ok(n)
    }
}

/// An offset in ns, rounded to `res` ns, as ms with the decimals of that resolution.
fn format_offset(d: i128, res: i64, out: &mut String) {
    use std::fmt::Write as _;
    let res = i128::from(res);
    let r = (d + res / 2).div_euclid(res) * res;
    let neg = r < 0;
    let a = r.unsigned_abs();
    let ms = a / 1_000_000;
    let sub = a % 1_000_000;
    let sign = if neg { "-" } else { "" };
    let _ = match res {
        1_000_000 => write!(out, "{sign}{ms}"),
        100_000 => write!(out, "{sign}{ms}.{}", sub / 100_000),
        _ => write!(out, "{sign}{ms}.{:03}", sub / 1000),
    };
}

impl super::LogWriter for Writer {
    fn write(&mut self, rec: &Record) -> std::io::Result<()> {
        use std::fmt::Write as _;
        let v = self.version;
        let f = &rec.frame;
        if f.fd && v < Version::V2_0 {
            return Err(std::io::Error::other(format!(
                "TRC {} cannot hold CAN FD frames (id 0x{:X}); write TRC 2.0 or 2.1",
                v.name(),
                f.id
            )));
        }
        let start = match self.start {
            Some(s) => s,
            None => {
                let s = rec.t_ns - rec.t_ns % 1000;
                self.header(s)?;
                self.start = Some(s);
                s
            }
        };
        let bus = self.bus(&rec.channel)?;
        self.number += 1;
        let mut off = String::with_capacity(16);
        format_offset(
            i128::from(rec.t_ns) - i128::from(start),
            v.resolution_ns(),
            &mut off,
        );
        let id = if f.extended {
            format!("{:08X}", f.id)
        } else {
            format!("{:04X}", f.id)
        };
        let dir = if rec.dir == Some(Direction::Tx) {
            "Tx"
        } else {
            "Rx"
        };
        let n = self.number;
        let l = &mut self.line;
        l.clear();
        let bytes = |l: &mut String, d: &[u8]| {
            for b in d {
                let _ = write!(l, " {b:02X}");
            }
        };
        // The DLC column of a classic or remote frame (the raw DLC 9-15 when recorded).
        let cdlc = f.raw_dlc.filter(|_| f.len == 8).unwrap_or(f.len.min(8));
        if v < Version::V2_0 {
            let _ = write!(l, "{:>6}) {off:>13}", format!("{n}"));
            if v >= Version::V1_2 {
                let _ = write!(l, " {bus:<2}");
            }
            let (typ, idc) = match f.kind {
                FrameKind::Error => {
                    let (ty, _, _) = error_fields(f);
                    ("Error", format!("{ty:04X}"))
                }
                _ => (dir, id),
            };
            if v >= Version::V1_1 {
                let _ = write!(l, " {typ:<5}");
            }
            let _ = write!(l, " {idc:>8}");
            if v >= Version::V1_3 {
                l.push_str(" -");
            }
            match f.kind {
                FrameKind::Error => {
                    let (_, rx, tx) = error_fields(f);
                    let dirb = u8::from(rec.dir != Some(Direction::Tx));
                    let _ = write!(l, "  4 ");
                    if v == Version::V1_0 {
                        l.push_str(" ERROR");
                    }
                    bytes(l, &[dirb, 0, rx, tx]);
                }
                FrameKind::Remote => {
                    let _ = write!(l, "  {cdlc}  RTR");
                }
                FrameKind::Data => {
                    let _ = write!(l, "  {cdlc} ");
                    bytes(l, f.data());
                }
            }
        } else {
            let _ = write!(l, "{n:>7} {off:>13}");
            match f.kind {
                FrameKind::Error => {
                    let (ty, rx, tx) = error_fields(f);
                    let dirb = u8::from(rec.dir != Some(Direction::Tx));
                    if v == Version::V2_1 {
                        let _ = write!(l, " ER {bus:<2} {:>8} {dir} -  5   ", "-");
                    } else {
                        let _ = write!(l, " ER          {dir}   ");
                    }
                    bytes(l, &[ty, dirb, 0, rx, tx]);
                }
                kind => {
                    let typ = match (kind, f.fd, f.brs, f.esi) {
                        (FrameKind::Remote, ..) => "RR",
                        (_, false, ..) => "DT",
                        (_, true, false, false) => "FD",
                        (_, true, true, false) => "FB",
                        (_, true, false, true) => "FE",
                        (_, true, true, true) => "BI",
                    };
                    let _ = write!(l, " {typ}");
                    if v == Version::V2_1 {
                        let _ = write!(l, " {bus:<2}");
                    }
                    let _ = write!(l, " {id:>8} {dir}");
                    let len = if v == Version::V2_1 {
                        if f.fd {
                            super::asc::fd_dlc(f.len)
                        } else {
                            cdlc
                        }
                    } else {
                        f.len
                    };
                    if v == Version::V2_1 {
                        let _ = write!(l, " -  {len:<4}");
                    } else {
                        let _ = write!(l, " {len:<2}");
                    }
                    if kind == FrameKind::Data {
                        bytes(l, f.data());
                    }
                }
            }
        }
        while l.ends_with(' ') {
            l.pop();
        }
        l.push_str("\r\n");
        self.out.write_all(l.as_bytes())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }

    fn finish(&mut self) -> std::io::Result<()> {
        if self.finished {
            return self.out.flush();
        }
        self.finished = true;
        if self.start.is_none() {
            let now = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_micros() as u64 * 1000);
            self.header(now)?;
            self.start = Some(now);
        }
        self.out.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn read(text: &str) -> Vec<std::result::Result<Record, LineError>> {
        let src = LineSource::from_reader("t.trc", std::io::Cursor::new(text.as_bytes().to_vec()));
        Reader::new(src).collect()
    }

    fn ok(text: &str) -> Vec<Record> {
        read(text).into_iter().map(|r| r.unwrap()).collect()
    }

    #[test]
    fn start_time_is_days_since_1899_12_30() {
        // 2021-12-18 14:28:07.062 (UTC) is day 44548 after 1899-12-30 plus 0.6028595139 day:
        // 10 decimals = 8.64 µs resolution, rounded to the µs.
        let t = parse_start_time(b"44548.6028595139").unwrap();
        assert_eq!(t, 1_639_837_687_062_001_000);
        assert_eq!(parse_start_time(b"25569").unwrap(), 0);
        assert_eq!(parse_start_time(b"0").unwrap(), 0);
        assert_eq!(
            parse_start_time(b"39878.6772258947;"),
            parse_start_time(b"39878.6772258947")
        );
        assert!(parse_start_time(b"x").is_none() && parse_start_time(b"1.2.3").is_none());
        for t in [
            0u64,
            1_700_000_000_250_000_000,
            1_700_000_000_999_999_000,
            4_102_444_799_999_999_000,
        ] {
            assert_eq!(parse_start_time(format_start_time(t).as_bytes()), Some(t));
        }
        assert_eq!(
            format_start_time(1_700_000_000_000_000_000),
            "45244.925925925926"
        );
    }

    #[test]
    fn version_1_0_lines() {
        let r = ok(
            "     1)      1841  0001  8  00 01 02 03 04 05 06 07\r\n     2)      1842  0008  4  ERROR 00 19 08 07\r\n     3)      1843  FFFFFFFF  4  00 00 00 04 -- -- -- --  BUSLIGHT\r\n     4)      1844  0100  3  RTR\r\n     5)      1845  18EFC034  1  AA\r\n",
        );
        assert_eq!(r.len(), 4);
        assert_eq!(r[0].t_ns, 1_841_000_000);
        assert_eq!(
            r[0].frame,
            Frame::classic(1, false, &[0, 1, 2, 3, 4, 5, 6, 7])
        );
        assert_eq!(&*r[0].channel, "1");
        assert_eq!(r[0].dir, None);
        assert_eq!(r[1].frame.kind, FrameKind::Error);
        assert_eq!(r[1].frame.data(), &[0, 0, 0, 0, 0, 0, 7, 8]); // other error, Tx 7 Rx 8
        assert_eq!(r[1].frame.id, CAN_ERR_BUSERROR | CAN_ERR_CNT);
        assert_eq!(
            (r[2].frame.kind, r[2].frame.len, r[2].frame.id),
            (FrameKind::Remote, 3, 0x100)
        );
        assert_eq!(r[3].frame, Frame::classic(0x18EF_C034, true, &[0xAA]));
    }

    #[test]
    fn version_1_1_to_1_3_lines() {
        let r = ok(
            ";$FILEVERSION=1.1\n;$STARTTIME=45244.925925925926\n     1)      1059.9  Rx         0300  2  00 04\n     2)      1346.8  Warng  FFFFFFFF  4  00 00 00 04  BUSLIGHT\n     3)      1349.2  Error      0001  4  00 19 08 09\n     4)      1352.7  Tx         0100  3  RTR\n",
        );
        assert_eq!(r.len(), 3);
        assert_eq!(r[0].t_ns, 1_700_000_001_059_900_000);
        assert_eq!(
            (r[0].dir, r[0].frame.data()),
            (Some(Direction::Rx), &[0, 4][..])
        );
        assert_eq!(r[1].frame.data(), &[0, 0, PROT_BIT, 0, 0, 0, 9, 8]);
        assert_eq!(
            (r[2].dir, r[2].frame.kind),
            (Some(Direction::Tx), FrameKind::Remote)
        );
        let r = ok(";$FILEVERSION=1.2\n     1)      1059.901  2  Rx         0300  1  07\n");
        assert_eq!((r[0].t_ns, &*r[0].channel), (1_059_901_000, "2"));
        let r = ok(";$FILEVERSION=1.3\n     1)      1059.901 3  Tx    18EFC034 -  1    07\n");
        assert_eq!(
            (&*r[0].channel, r[0].frame.extended, r[0].dir),
            ("3", true, Some(Direction::Tx))
        );
    }

    #[test]
    fn version_2_lines() {
        let r = ok(
            ";$FILEVERSION=2.0\n;$COLUMNS=N,O,T,I,d,l,D\n      1      1059.900 DT     0300 Rx 2  00 04\n      2      1334.416 FD     0500 Tx 12 01 02 03 04 05 06 07 08 09 0A 0B 0C\n      3      1334.522 ER          Rx    04 00 02 05 06\n      4      1334.531 ST          Rx    00 00 00 08\n      5      1334.643 EC          Rx    02 02\n      6      1336.543 RR     0100 Rx 3\n",
        );
        assert_eq!(r.len(), 4);
        assert!(r[1].frame.fd && !r[1].frame.brs && r[1].frame.len == 12);
        assert_eq!(r[2].frame.data(), &[0, 0, PROT_STUFF, 0, 0, 0, 6, 5]);
        assert_eq!(r[2].frame.id, CAN_ERR_BUSERROR | CAN_ERR_PROT | CAN_ERR_CNT);
        assert_eq!((r[3].frame.kind, r[3].frame.len), (FrameKind::Remote, 3));
        let r = ok(
            ";$FILEVERSION=2.1\n;$COLUMNS=N,O,T,B,I,d,R,L,D\n      5      1334.416 FB 2      0500 Tx -  9    01 02 03 04 05 06 07 08 09 0A 0B 0C\n      6      1334.222 ER 1         - Rx -  5    02 00 02 00 00\n      7      1334.224 EV 1  User-defined event for bus 1\n      8      1334.225 EV -  User-defined event for all busses\n      9      1335.000 BI 1      0501 Rx -  15   00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00\n     10      1335.100 FE 1      0502 Rx -  1    00\n     11      1335.200 DT 1      0503 Rx -  13   01 02 03 04 05 06 07 08\n",
        );
        assert_eq!(r.len(), 5);
        assert!(r[0].frame.fd && r[0].frame.brs && !r[0].frame.esi && &*r[0].channel == "2");
        assert_eq!(r[1].frame.data()[2], PROT_FORM);
        assert_eq!(r[1].frame.id, CAN_ERR_BUSERROR | CAN_ERR_PROT);
        assert!(r[2].frame.brs && r[2].frame.esi && r[2].frame.len == 64);
        assert!(!r[3].frame.brs && r[3].frame.esi);
        assert_eq!((r[4].frame.len, r[4].frame.raw_dlc), (8, Some(13)));
    }

    #[test]
    fn malformed_lines_name_what_was_expected() {
        let r = read(
            ";$FILEVERSION=2.1\n      1      x DT 1  0300 Rx -  1  00\n      2      1.0 DT 1  0900 Rx -  1  00\n      3      1.0 DT 1  0300 Rx -  2  00\n      4      1.0 DT 1  0300 Rx -  1  00 01\n      5      1.0 ZZZ 1\n      6      1.0 DT 1  0300 Qx -  1  00\n      7      1.0 DT 1  0300 Rx -  1  0G\n;$FILEVERSION=9.9\n      9      2.0 DT 1  0300 Rx -  1  00\n",
        );
        let msgs: Vec<String> = r
            .iter()
            .map(|x| match x {
                Ok(rec) => format!("ok {}", rec.t_ns),
                Err(e) => e.to_string(),
            })
            .collect();
        assert_eq!(
            msgs,
            [
                "t.trc:2: expected the time offset in ms, found `x`",
                "t.trc:3: standard id 0x900 exceeds 11 bits (extended ids have 8 digits)",
                "t.trc:4: length 2 needs 2 data bytes, found 1",
                "t.trc:5: more data bytes than the length 1 says",
                "t.trc:6: expected a message type (DT, FD, FB, FE, BI, RR, ER, ST, EC, EV), found `ZZZ`",
                "t.trc:7: expected Rx or Tx, found `Qx`",
                "t.trc:8: expected data byte 1 of 1 (2 hex digits), found `0G`",
                "t.trc:9: unsupported TRC file version `9.9` (expected 1.0, 1.1, 1.2, 1.3, 2.0 or 2.1)",
                "ok 2000000",
            ]
        );
        let r = read("     1)      1841  0001  2  00\n     x      1841  0001  1  00\n");
        assert_eq!(
            r[0].as_ref().unwrap_err().to_string(),
            "t.trc:1: length 2 needs 2 data bytes, found 1"
        );
        assert_eq!(
            r[1].as_ref().unwrap_err().to_string(),
            "t.trc:2: expected a message number like `12)` (TRC 1.x), found `x`"
        );
    }

    #[test]
    fn writer_versions_and_limits() {
        use super::super::LogWriter;
        #[derive(Clone, Default)]
        struct Buf(std::sync::Arc<std::sync::Mutex<Vec<u8>>>);
        impl Write for Buf {
            fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
                self.0.lock().unwrap().extend_from_slice(b);
                Ok(b.len())
            }
            fn flush(&mut self) -> std::io::Result<()> {
                Ok(())
            }
        }
        let rec = |ch: &str, t_ns: u64, frame: Frame| Record {
            t_ns,
            channel: Arc::from(ch),
            frame,
            dir: Some(Direction::Tx),
        };
        let b = Buf::default();
        let mut w = Writer::new(Box::new(b.clone())).with_version(Version::V1_1);
        w.write(&rec(
            "can0",
            1_700_000_000_000_000_000,
            Frame::classic(0x123, false, &[1]),
        ))
        .unwrap();
        w.write(&rec(
            "can0",
            1_700_000_000_000_149_999,
            Frame::classic(0x123, false, &[2]),
        ))
        .unwrap();
        let e = w
            .write(&rec(
                "can1",
                1_700_000_000_001_000_000,
                Frame::classic(1, false, &[]),
            ))
            .unwrap_err();
        assert!(e.to_string().contains("TRC 1.1 has no bus column"), "{e}");
        let e = w
            .write(&rec(
                "can0",
                1_700_000_000_001_000_000,
                Frame::fd(1, false, &[1], true),
            ))
            .unwrap_err();
        assert!(
            e.to_string().contains("TRC 1.1 cannot hold CAN FD frames"),
            "{e}"
        );
        w.finish().unwrap();
        let text = String::from_utf8(b.0.lock().unwrap().clone()).unwrap();
        assert!(
            text.starts_with(";$FILEVERSION=1.1\r\n;$STARTTIME=45244.925925925926\r\n"),
            "{text}"
        );
        assert!(text.contains("\r\n     1)           0.0 Tx        0123  1  01\r\n     2)           0.1 Tx        0123  1  02\r\n"), "{text}");
        // An empty log is a header only, and reads as no frames.
        let b = Buf::default();
        let mut w = Writer::new(Box::new(b.clone()));
        w.finish().unwrap();
        let text = String::from_utf8(b.0.lock().unwrap().clone()).unwrap();
        assert!(text.starts_with(";$FILEVERSION=2.1\r\n"));
        assert!(ok(&text).is_empty());
    }
}
