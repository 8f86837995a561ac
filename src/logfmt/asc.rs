//! Vector ASC (CANoe/CANalyzer ASCII log).
//!
//! Reader: header lines are optional and may be partial (`date …`, `base hex|dec timestamps
//! absolute|relative`, `[no] internal events logged`, `// …`, `Begin Triggerblock [date]`,
//! `End TriggerBlock`). Classic lines `<t> <ch> <id>[x] Rx|Tx d|r <dlc> <bytes…> [tails]`, CAN FD
//! channel lines `<t> CANFD <ch> Rx|Tx <id>[x] [name] <brs> <esi> <dlc> <len> <bytes…> <dur>
//! <bits> <flags> …` (FD or classic decided by the flags field, 0x1000 = FDF), and `ErrorFrame`
//! lines (classic and CANFD form) are frames; every other event line (statistics, status, LIN,
//! J1939TP, `Start of measurement`, `TxRq`, …) is skipped and counted.
//!
//! Timestamps: `t_ns` = reference date (the `Begin Triggerblock` date, else the `date` line,
//! else 0; read as UTC because ASC dates carry no zone) + the event time; `timestamps relative`
//! files are accumulated. Channels are the ASC numbers as text (`"1"`); a
//! `// canekf channel N = NAME` comment (written by our writer for interface names that are
//! not `can<N-1>`) is reported through `FrameReader::interface_name`.
//!
//! Writer: `date`, `base hex  timestamps absolute`, `internal events logged`, a trigger block,
//! classic and CANFD lines in the layout of CANoe / python-can's ASCWriter; times relative to
//! the first frame (whose time, to the millisecond, is the header date), 6 decimals.

use super::candump::{Channels, FD_LENGTHS, POW10, days_from_civil, nibble, seconds_to_ns};
use super::input::{IdFilter, Prefiltered};
use super::lines::{LineSource, Outcome, split_tokens};
use super::parallel::{self, ChunkParser, Parsed as Chunk, Split};
use crate::error::{LineError, Result};
use crate::frame::{Direction, Frame, FrameKind, MAX_DATA, Record};
use std::collections::HashMap;
use std::io::{BufWriter, Write};
use std::sync::Arc;

/// ASC CANFD `<Flags>` bits (can-utils asc2log.c).
pub const ASC_F_RTR: u32 = 0x0000_0010;
pub const ASC_F_FDF: u32 = 0x0000_1000;
pub const ASC_F_BRS: u32 = 0x0000_2000;
pub const ASC_F_ESI: u32 = 0x0000_4000;

/// The CAN_ERR class an ASC `ErrorFrame` becomes (CAN_ERR_BUSERROR, as asc2log writes it).
pub const ERR_BUSERROR: u32 = 0x80;

const MONTHS_EN: [&str; 12] = [
    "Jan", "Feb", "Mar", "Apr", "May", "Jun", "Jul", "Aug", "Sep", "Oct", "Nov", "Dec",
];
const WEEKDAYS_EN: [&str; 7] = ["Sun", "Mon", "Tue", "Wed", "Thu", "Fri", "Sat"];

/// Month number (1-12) of an English or German month abbreviation.
fn month(tok: &[u8]) -> Option<u32> {
    let t: Vec<u8> = tok.iter().map(|c| c.to_ascii_lowercase()).collect();
    if t.len() < 3 {
        return None;
    }
    let m = match &t[..3] {
        b"jan" => 1,
        b"feb" => 2,
        b"mar" => 3,
        b"apr" => 4,
        b"may" | b"mai" => 5,
        b"jun" => 6,
        b"jul" => 7,
        b"aug" => 8,
        b"sep" => 9,
        b"oct" | b"okt" => 10,
        b"nov" => 11,
        b"dec" | b"dez" => 12,
        // "Mär" in UTF-8 or Latin-1, or "M.r" after a lossy conversion.
        [b'm', _, ..] if t.last() == Some(&b'r') && t.len() <= 4 => 3,
        _ => return None,
    };
    Some(m)
}

/// `<weekday> <month> <day> <HH:MM:SS[.frac]> [am|pm] <year>` to ns since the epoch (as UTC).
pub fn parse_date(toks: &[&[u8]]) -> Option<u64> {
    // The weekday is optional in practice; find the month.
    let start = toks.iter().position(|t| month(t).is_some())?;
    let t = &toks[start..];
    let mo = month(t.first()?)?;
    let day: u32 = std::str::from_utf8(t.get(1)?).ok()?.parse().ok()?;
    let time = std::str::from_utf8(t.get(2)?).ok()?;
    let mut rest = &t[3..];
    let mut pm = None;
    if let Some(ap) = rest.first() {
        if ap.eq_ignore_ascii_case(b"am") {
            pm = Some(false);
            rest = &rest[1..];
        } else if ap.eq_ignore_ascii_case(b"pm") {
            pm = Some(true);
            rest = &rest[1..];
        }
    }
    let year: i64 = std::str::from_utf8(rest.first()?).ok()?.parse().ok()?;
    let (hms, frac) = time.split_once('.').unwrap_or((time, ""));
    let mut p = hms.split(':');
    let mut h: u64 = p.next()?.parse().ok()?;
    let mi: u64 = p.next()?.parse().ok()?;
    let s: u64 = p.next()?.parse().ok()?;
    if !frac.bytes().all(|c| c.is_ascii_digit()) {
        return None;
    }
    match pm {
        Some(true) if h < 12 => h += 12,
        Some(false) if h == 12 => h = 0,
        _ => {}
    }
    if !(1..=31).contains(&day) || h > 23 || mi > 59 || s > 60 {
        return None;
    }
    let days = days_from_civil(year, mo, day)?;
    if days < 0 {
        return None;
    }
    let secs = days as u64 * 86_400 + h * 3600 + mi * 60 + s;
    seconds_to_ns(secs.to_string().as_bytes(), frac.as_bytes())
}

/// Format ns since the epoch as an ASC date: `Sun Dec 13 23:08:44.123 2026` (UTC, 3-digit ms).
pub fn format_date(t_ns: u64) -> String {
    let secs = t_ns / 1_000_000_000;
    let ms = (t_ns % 1_000_000_000) / 1_000_000;
    let days = (secs / 86_400) as i64;
    let sod = secs % 86_400;
    let (y, m, d) = civil_from_days(days);
    let wd = WEEKDAYS_EN[((days + 4).rem_euclid(7)) as usize];
    format!(
        "{wd} {} {d:02} {:02}:{:02}:{:02}.{ms:03} {y}",
        MONTHS_EN[(m - 1) as usize],
        sod / 3600,
        (sod / 60) % 60,
        sod % 60
    )
}

/// Inverse of `days_from_civil` (Howard Hinnant's algorithm).
pub(crate) fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    (if m <= 2 { y + 1 } else { y }, m, d)
}

/// Event time `[-]SECONDS.FRACTION` to signed ns: `None` when the token is not a time (a
/// header line), `Some(None)` when it is one but does not fit in i64 nanoseconds.
fn event_time(tok: &[u8]) -> Option<Option<i64>> {
    let (neg, t) = match tok.strip_prefix(b"-") {
        Some(t) => (true, t),
        None => (false, tok),
    };
    let dot = t.iter().position(|&c| c == b'.')?;
    let (a, b) = (&t[..dot], &t[dot + 1..]);
    if a.is_empty()
        || b.is_empty()
        || !a.iter().all(u8::is_ascii_digit)
        || !b.iter().all(u8::is_ascii_digit)
    {
        return None;
    }
    let ns = seconds_to_ns(a, b).and_then(|ns| i64::try_from(ns).ok());
    Some(ns.map(|ns| if neg { -ns } else { ns }))
}

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
/// Number base of ids and data bytes (`base hex|dec`).
pub enum Base {
    Hex,
    Dec,
}

fn num(tok: &[u8], base: Base, max: u32) -> Option<u32> {
    if tok.is_empty() || tok.len() > 10 {
        return None;
    }
    let mut v: u64 = 0;
    match base {
        Base::Hex => {
            for &c in tok {
                v = (v << 4) | nibble(c)? as u64;
            }
        }
        Base::Dec => {
            for &c in tok {
                if !c.is_ascii_digit() {
                    return None;
                }
                v = v * 10 + (c - b'0') as u64;
            }
        }
    }
    (v <= max as u64).then_some(v as u32)
}

fn hex_u32(tok: &[u8]) -> Option<u32> {
    num(tok, Base::Hex, u32::MAX)
}

fn dir_of(tok: &[u8]) -> Option<Option<Direction>> {
    match tok {
        b"Rx" | b"rx" | b"RX" => Some(Some(Direction::Rx)),
        b"Tx" | b"tx" | b"TX" => Some(Some(Direction::Tx)),
        b"TxRq" | b"txrq" | b"TXRQ" => Some(None),
        _ => None,
    }
}

fn s(tok: &[u8]) -> String {
    super::lines::excerpt(tok)
}

/// What one event line is.
#[derive(Debug, PartialEq)]
pub enum Event {
    /// A frame on channel `ch`.
    Frame {
        ch: u32,
        frame: Frame,
        dir: Option<Direction>,
    },
    /// A timestamped event that is not a frame (skipped, but counts for relative time).
    Other,
}

fn error_frame() -> Frame {
    Frame {
        kind: FrameKind::Error,
        ..Frame::classic(ERR_BUSERROR, true, &[0; 8])
    }
}

/// The id token `<hex>[x]`; returns (id, extended).
fn parse_id(tok: &[u8], base: Base) -> std::result::Result<(u32, bool), String> {
    let (t, ext) = match tok.strip_suffix(b"x").or_else(|| tok.strip_suffix(b"X")) {
        Some(t) => (t, true),
        None => (tok, false),
    };
    let max = if ext { 0x1FFF_FFFF } else { 0x7FF };
    let id =
        num(t, base, u32::MAX).ok_or_else(|| format!("expected a CAN id, found `{}`", s(tok)))?;
    if id > max {
        return Err(if ext {
            format!("extended id 0x{id:X} exceeds 29 bits")
        } else {
            format!("standard id 0x{id:X} exceeds 11 bits (extended ids end in `x`)")
        });
    }
    Ok((id, ext))
}

/// Parse the tokens of one event line (the first token is the time, already checked).
pub fn parse_event(tok: &[&[u8]], base: Base) -> std::result::Result<Event, String> {
    let second = tok.get(1).copied().unwrap_or(b"");
    if second == b"CANFD" {
        return parse_canfd(tok, base);
    }
    if second.is_empty() || !second.iter().all(u8::is_ascii_digit) {
        return Ok(Event::Other);
    }
    let ch: u32 = std::str::from_utf8(second)
        .ok()
        .and_then(|c| c.parse().ok())
        .ok_or("channel number out of range")?;
    let third = tok.get(2).copied().unwrap_or(b"");
    if third == b"ErrorFrame" {
        return Ok(Event::Frame {
            ch,
            frame: error_frame(),
            dir: None,
        });
    }
    // A classic frame: `<id>[x] <dir> d|r …`; anything else is another event.
    let (Some(dtok), Some(kind)) = (tok.get(3), tok.get(4)) else {
        return Ok(Event::Other);
    };
    let Some(dir) = dir_of(dtok) else {
        return Ok(Event::Other);
    };
    if !matches!(*kind, b"d" | b"r" | b"D" | b"R") {
        return Ok(Event::Other);
    }
    let (id, ext) = parse_id(third, base)?;
    if dir.is_none() {
        // TxRq: a transmit request, not a frame on the bus (skipped like asc2log does).
        return Ok(Event::Other);
    }
    let mut f = Frame {
        id,
        extended: ext,
        ..Frame::default()
    };
    let dlc_tok = tok.get(5).copied();
    if kind.eq_ignore_ascii_case(b"r") {
        f.kind = FrameKind::Remote;
        if let Some(d) = dlc_tok.filter(|t| num(t, base, 15).is_some()) {
            let dlc = num(d, base, 15).unwrap_or(0) as u8;
            f.len = dlc.min(8);
            f.raw_dlc = (dlc > 8).then_some(dlc);
        }
        return Ok(Event::Frame { ch, frame: f, dir });
    }
    let d = dlc_tok.ok_or("missing DLC after `d`")?;
    let dlc = num(d, base, 15).ok_or_else(|| format!("DLC must be 0-F, found `{}`", s(d)))? as u8;
    f.len = dlc.min(8);
    f.raw_dlc = (dlc > 8).then_some(dlc);
    for i in 0..f.len as usize {
        let b = tok
            .get(6 + i)
            .ok_or_else(|| format!("DLC {dlc:X} needs {} data bytes, found {i}", f.len))?;
        f.payload[i] = num(b, base, 255).ok_or_else(|| {
            format!(
                "expected data byte {} of {}, found `{}`",
                i + 1,
                f.len,
                s(b)
            )
        })? as u8;
    }
    if let Some(extra) = tok.get(6 + f.len as usize)
        && extra.len() <= 3
        && num(extra, base, 255).is_some()
    {
        return Err(format!("more data bytes than DLC {dlc:X} says"));
    }
    Ok(Event::Frame { ch, frame: f, dir })
}

fn parse_canfd(tok: &[&[u8]], base: Base) -> std::result::Result<Event, String> {
    // <t> CANFD <ch> <dir> <id>[x] [name] <brs> <esi> <dlc> <len> <data…> <dur> <bits> <flags> …
    let Some(ch) = tok
        .get(2)
        .filter(|t| !t.is_empty() && t.iter().all(u8::is_ascii_digit))
    else {
        return Ok(Event::Other);
    };
    let ch: u32 = std::str::from_utf8(ch)
        .ok()
        .and_then(|c| c.parse().ok())
        .ok_or("channel number out of range")?;
    let Some(dir) = tok.get(3).and_then(|t| dir_of(t)) else {
        return Ok(Event::Other);
    };
    let idt = tok.get(4).copied().ok_or("missing id")?;
    if idt == b"ErrorFrame" {
        return Ok(Event::Frame {
            ch,
            frame: error_frame(),
            dir,
        });
    }
    let (id, ext) = parse_id(idt, base)?;
    if dir.is_none() {
        return Ok(Event::Other);
    }
    let bit = |t: Option<&&[u8]>| matches!(t.copied(), Some(b"0") | Some(b"1"));
    let mut i = 5;
    if !(bit(tok.get(5)) && bit(tok.get(6))) {
        i = 6; // a symbolic name
    }
    let brs_t = tok.get(i).copied().ok_or("missing BRS field")?;
    let esi_t = tok.get(i + 1).copied().ok_or("missing ESI field")?;
    if !bit(Some(&brs_t)) || !bit(Some(&esi_t)) {
        return Err(format!(
            "expected BRS and ESI (0 or 1), found `{}` `{}`",
            s(brs_t),
            s(esi_t)
        ));
    }
    let dlc_t = tok.get(i + 2).copied().ok_or("missing DLC field")?;
    let dlc = num(dlc_t, Base::Hex, 15)
        .ok_or_else(|| format!("DLC must be 0-f, found `{}`", s(dlc_t)))? as u8;
    let len_t = tok.get(i + 3).copied().ok_or("missing DataLength field")?;
    let len = num(len_t, Base::Dec, 64)
        .ok_or_else(|| format!("DataLength must be 0-64 (decimal), found `{}`", s(len_t)))?
        as usize;
    let data_at = i + 4;
    let mut payload = [0u8; MAX_DATA];
    for (k, p) in payload.iter_mut().enumerate().take(len) {
        let b = tok
            .get(data_at + k)
            .ok_or_else(|| format!("DataLength {len} needs {len} data bytes, found {k}"))?;
        *p = num(b, base, 255)
            .ok_or_else(|| format!("expected data byte {} of {len}, found `{}`", k + 1, s(b)))?
            as u8;
    }
    let flags_t = tok
        .get(data_at + len + 2)
        .copied()
        .ok_or("missing Flags field after the data (MessageDuration MessageLength Flags …)")?;
    let flags =
        hex_u32(flags_t).ok_or_else(|| format!("Flags must be hex, found `{}`", s(flags_t)))?;
    let mut f = Frame {
        id,
        extended: ext,
        payload,
        ..Frame::default()
    };
    // CANoe writes FD frames whose Flags lack the FDF bit; more than 8 data bytes can only be
    // CAN FD, so such a line is an FD frame too (python-can reads every CANFD line as FD).
    if flags & ASC_F_FDF != 0 || (len > 8 && flags & ASC_F_RTR == 0) {
        if !FD_LENGTHS.contains(&(len as u8)) {
            return Err(format!("DataLength {len} is not a valid CAN FD length"));
        }
        f.fd = true;
        f.brs = brs_t == b"1" || flags & ASC_F_BRS != 0;
        f.esi = esi_t == b"1" || flags & ASC_F_ESI != 0;
        f.len = len as u8;
    } else if flags & ASC_F_RTR != 0 {
        f.kind = FrameKind::Remote;
        f.len = dlc.min(8);
        f.raw_dlc = (dlc > 8).then_some(dlc);
        f.payload = [0; MAX_DATA];
    } else {
        f.len = len as u8;
        f.raw_dlc = (dlc > 8 && len == 8).then_some(dlc);
    }
    Ok(Event::Frame { ch, frame: f, dir })
}

/// Streaming ASC reader.
pub struct Reader {
    src: LineSource,
    st: State,
    filter: Option<IdFilter>,
    pre: Prefiltered,
    /// The rest of a large file on several threads once its first event line has been read,
    /// and the settings at the split (those its workers read every chunk with).
    split: Split,
    split_at: Option<Settings>,
}

/// What the header lines (and, with relative times, the earlier events) have set: everything
/// the reading of an event line depends on besides the line itself.
#[derive(Clone, Debug, PartialEq)]
struct Settings {
    base: Base,
    relative: bool,
    header_date: Option<u64>,
    block_date: Option<u64>,
    last_event: i64,
}

/// What the header and earlier lines have set.
struct State {
    set: Settings,
    /// Interface names from `// canekf channel N = NAME` comments.
    names: HashMap<u32, Arc<str>>,
    chans: Channels,
    skipped: u64,
    /// Lines that are neither ASC header lines, comments nor events.
    foreign: u64,
    /// A line starting with a time (an event) has been read.
    events: bool,
    /// Read classic frame lines by bytes first ([`fast_head`]); false only in tests that
    /// check it against the token-by-token parse.
    fast: bool,
}

const RANGE: &str = "timestamp out of range";

impl Reader {
    /// Open a file (`-` = standard input).
    pub fn open(path: &str) -> Result<Reader> {
        Ok(Reader::new(LineSource::open(path)?))
    }

    /// Read from an opened line source.
    pub fn new(src: LineSource) -> Reader {
        Reader {
            src,
            st: State::new(Settings {
                base: Base::Hex,
                relative: false,
                header_date: None,
                block_date: None,
                last_event: 0,
            }),
            filter: None,
            pre: Prefiltered::default(),
            split: Split::default(),
            split_at: None,
        }
    }

    /// Parse the rest of a large file on `n` worker threads (see [`super::parallel`]): the
    /// records, rejected lines and counts are those of one thread. Only a regular file with at
    /// least four chunks ([`CHUNK`](parallel::CHUNK)) still to read after its first event line
    /// is split, and only when its times are absolute (`timestamps relative` is read on one
    /// thread).
    pub fn set_threads(&mut self, n: usize) {
        self.split.set_threads(n);
    }

    /// [`set_threads`](Self::set_threads) with chunks of `bytes` (at least 1) instead of
    /// [`CHUNK`](parallel::CHUNK): for tests that put chunk boundaries everywhere.
    pub fn set_threads_and_chunk(&mut self, n: usize, bytes: usize) {
        self.split.set_threads(n);
        self.split.set_chunk(bytes);
    }

    /// After the first event line: hand the rest to the workers (see
    /// [`set_threads`](Self::set_threads)), with the settings read so far.
    fn maybe_split(&mut self) {
        let set = &self.st.set;
        let filter = &self.filter;
        if self
            .split
            .start_once(&mut self.src, !set.relative, || AscChunks {
                start: set.clone(),
                st: State::new(set.clone()),
                filter: filter.clone(),
            })
        {
            self.split_at = Some(set.clone());
        }
    }

    fn next_split(&mut self) -> Option<<Self as Iterator>::Item> {
        let Reader {
            src,
            st,
            filter,
            split,
            split_at,
            ..
        } = self;
        let start = split_at.as_ref()?;
        split.next(src, &mut |p| reconcile(st, start, filter.as_ref(), p))
    }
}

/// The lines of a chunk, parsed on a worker thread as [`Reader`] parses them, with the
/// settings at the split.
struct AscChunks {
    start: Settings,
    st: State,
    filter: Option<IdFilter>,
}

/// What a worker notes at the end of a chunk: the settings it ended with when its header
/// lines changed them, interface names and unrecognised lines.
struct ChunkEnd {
    set: Option<Settings>,
    names: HashMap<u32, Arc<str>>,
    foreign: u64,
}

impl ChunkParser for AscChunks {
    fn begin_chunk(&mut self) {
        if self.st.set != self.start {
            self.st.set.clone_from(&self.start);
        }
        self.st.skipped = 0;
        self.st.foreign = 0;
    }

    fn line(&mut self, text: &[u8], number: u64, complete: bool, out: &mut Chunk) {
        let o = self.st.line(text, self.filter.as_ref(), &mut out.pre);
        out.push(o, number, complete);
    }

    fn end_chunk(&mut self, out: &mut Chunk) {
        out.skipped = self.st.skipped;
        out.state = Some(Box::new(ChunkEnd {
            set: (self.st.set != self.start).then(|| self.st.set.clone()),
            names: std::mem::take(&mut self.st.names),
            foreign: self.st.foreign,
        }));
    }
}

/// Take a chunk a worker parsed, in file order: when the settings before it are those the
/// workers assumed, adopt what it ended with; else (a header line in an earlier chunk changed
/// them) parse it again here with the real ones.
fn reconcile(st: &mut State, start: &Settings, filter: Option<&IdFilter>, p: &mut Chunk) {
    let end = p.state.take().and_then(|b| b.downcast::<ChunkEnd>().ok());
    if let Some(end) = end
        && st.set == *start
    {
        if let Some(set) = end.set {
            st.set = set;
        }
        st.names.extend(end.names);
        st.foreign += end.foreign;
        return;
    }
    p.items.clear();
    p.skipped = 0;
    p.pre = Prefiltered::default();
    let raw = std::mem::take(&mut p.raw);
    let last = p.last;
    parallel::parse_lines(&raw, last, p, |text, number, complete, out| {
        let o = st.line(text, filter, &mut out.pre);
        out.push(o, number, complete);
    });
}

impl State {
    fn new(set: Settings) -> State {
        State {
            set,
            names: HashMap::new(),
            chans: Channels::default(),
            skipped: 0,
            foreign: 0,
            events: false,
            fast: true,
        }
    }
}

impl Settings {
    fn reference(&self) -> u64 {
        self.block_date.or(self.header_date).unwrap_or(0)
    }
}

impl State {
    /// Read one line (without its line ending). Frames the id `filter` does not want are
    /// noted in `pre` and skipped.
    fn line(&mut self, text: &[u8], filter: Option<&IdFilter>, pre: &mut Prefiltered) -> Outcome {
        // The common classic data frame line by bytes, up to its kind field.
        let head = if self.fast {
            fast_head(text, self.set.base)
        } else {
            None
        };
        let t = match &head {
            Some(h) => h.t,
            None => {
                let mut toks: [&[u8]; 100] = [b""; 100];
                let (n, i) = split_tokens(text, 0, &mut toks, 0, 1);
                if n == 0 {
                    return Outcome::Nothing;
                }
                match event_time(toks[0]) {
                    None => {
                        let (n, _) = split_tokens(text, i, &mut toks, n, 100);
                        return match self.header(&toks[..n]) {
                            Ok(()) => Outcome::Nothing,
                            Err(msg) => Outcome::Rejected(msg),
                        };
                    }
                    Some(None) => {
                        self.events = true;
                        return Outcome::Rejected(RANGE.into());
                    }
                    Some(Some(t)) => t,
                }
            }
        };
        self.events = true;
        let set = &mut self.set;
        let t = if set.relative {
            match set.last_event.checked_add(t) {
                Some(sum) => {
                    set.last_event = sum;
                    sum
                }
                None => return Outcome::Rejected(RANGE.into()),
            }
        } else {
            t
        };
        if let Some(h) = head
            && let Ok(t_ns) = u64::try_from((set.reference() as i128 + t as i128).max(0))
        {
            if let Some(f) = filter
                && !f.wants(h.id, h.ext)
            {
                pre.saw(t_ns, true);
                return Outcome::Nothing;
            }
            if let Some(frame) = fast_data(text, h.rest, set.base, h.id, h.ext) {
                if filter.is_some() {
                    pre.saw(t_ns, false);
                }
                return Outcome::Record(Record {
                    t_ns,
                    channel: self.chans.number(h.ch),
                    frame,
                    dir: Some(h.dir),
                });
            }
        }
        self.event(text, t, filter, pre)
    }

    /// An event line at event time `t` (relative times already added up), token by token.
    fn event(
        &mut self,
        text: &[u8],
        t: i64,
        filter: Option<&IdFilter>,
        pre: &mut Prefiltered,
    ) -> Outcome {
        let mut toks: [&[u8]; 100] = [b""; 100];
        // The first five tokens (time, channel, id, direction, kind) first: enough to skip
        // a frame the id filter does not want before the rest of the line is split.
        let (n, i) = split_tokens(text, 0, &mut toks, 0, 5);
        let t_ns = u64::try_from((self.set.reference() as i128 + t as i128).max(0));
        if let Some(f) = filter
            && let Some((id, ext)) = frame_id(&toks[..n], self.set.base)
            && let Ok(t_ns) = t_ns
            && !f.wants(id, ext)
        {
            pre.saw(t_ns, true);
            return Outcome::Nothing;
        }
        let (n, _) = split_tokens(text, i, &mut toks, n, 100);
        match parse_event(&toks[..n], self.set.base) {
            Ok(Event::Other) => {
                self.skipped += 1;
                Outcome::Nothing
            }
            Ok(Event::Frame { ch, frame, dir }) => {
                let Ok(t_ns) = t_ns else {
                    return Outcome::Rejected(RANGE.into());
                };
                // Lines the id check above leaves to the full parse (error frames).
                if !pre.admit(filter, t_ns, &frame) {
                    return Outcome::Nothing;
                }
                Outcome::Record(Record {
                    t_ns,
                    channel: self.chans.number(ch),
                    frame,
                    dir,
                })
            }
            Err(msg) => Outcome::Rejected(msg),
        }
    }

    /// Handle a line that does not start with a time. Returns an error message for a header
    /// line that is present but unreadable.
    fn header(&mut self, toks: &[&[u8]]) -> std::result::Result<(), String> {
        let first = toks[0];
        if first.starts_with(b"//") {
            // `// canekf channel N = NAME`
            if toks.len() == 6
                && toks[1] == b"canekf"
                && toks[2] == b"channel"
                && toks[4] == b"="
                && let (Some(n), Ok(name)) = (
                    std::str::from_utf8(toks[3])
                        .ok()
                        .and_then(|n| n.parse().ok()),
                    std::str::from_utf8(toks[5]),
                )
            {
                self.names.insert(n, Arc::from(name));
            }
            self.skipped += 1;
            return Ok(());
        }
        let set = &mut self.set;
        if first.eq_ignore_ascii_case(b"date") {
            self.skipped += 1;
            set.header_date = parse_date(&toks[1..]);
            return match set.header_date {
                Some(_) => Ok(()),
                None => Err("unreadable `date` line (expected e.g. `date Mon Jan 01 12:00:00.000 2024`); times are read as relative".into()),
            };
        }
        if first.eq_ignore_ascii_case(b"base") {
            self.skipped += 1;
            match toks.get(1).map(|t| t.to_ascii_lowercase()) {
                Some(b) if b == b"hex" => set.base = Base::Hex,
                Some(b) if b == b"dec" => set.base = Base::Dec,
                _ => return Err("`base` must be followed by `hex` or `dec`".into()),
            }
            if let Some(k) = toks
                .iter()
                .position(|t| t.eq_ignore_ascii_case(b"timestamps"))
            {
                match toks.get(k + 1).map(|t| t.to_ascii_lowercase()) {
                    Some(t) if t == b"absolute" => set.relative = false,
                    Some(t) if t == b"relative" => set.relative = true,
                    _ => {
                        return Err(
                            "`timestamps` must be followed by `absolute` or `relative`".into()
                        );
                    }
                }
            }
            return Ok(());
        }
        if first.eq_ignore_ascii_case(b"begin")
            && toks
                .get(1)
                .is_some_and(|t| t.eq_ignore_ascii_case(b"triggerblock"))
        {
            self.skipped += 1;
            if toks.len() > 2 {
                set.block_date = parse_date(&toks[2..]).or(set.block_date);
            }
            set.last_event = 0;
            return Ok(());
        }
        // `End TriggerBlock`, `[no] internal events logged`, anything else.
        self.skipped += 1;
        let known = |w: &[&[u8]]| {
            toks.len() >= w.len() && w.iter().zip(toks).all(|(a, b)| a.eq_ignore_ascii_case(b))
        };
        if !(known(&[b"end", b"triggerblock"])
            || known(&[b"internal", b"events", b"logged"])
            || known(&[b"no", b"internal", b"events", b"logged"]))
        {
            self.foreign += 1;
        }
        Ok(())
    }
}

impl Iterator for Reader {
    type Item = std::result::Result<Record, LineError>;

    fn next(&mut self) -> Option<Self::Item> {
        if !self.split.active() && self.st.events {
            self.maybe_split();
        }
        if self.split.active() {
            return self.next_split();
        }
        loop {
            let line = match self.src.next_line()? {
                Ok(l) => l,
                Err(e) => return Some(Err(e)),
            };
            let (number, complete) = (line.number, line.complete);
            let o = self.st.line(line.text, self.filter.as_ref(), &mut self.pre);
            if let Some(r) = self.src.outcome(o, number, complete) {
                return Some(r);
            }
        }
    }
}

/// The fields of a classic data frame line up to its kind (`<t> <ch> <id>[x] Rx|Tx d`), read
/// by [`fast_head`].
struct Head {
    t: i64,
    ch: u32,
    id: u32,
    ext: bool,
    dir: Direction,
    /// Where the line goes on after the kind field.
    rest: usize,
}

fn ws(c: u8) -> bool {
    c.is_ascii_whitespace()
}

/// The common case of a frame line by bytes, without splitting it into tokens: a classic
/// data frame `<SECONDS.FRACTION> <ch> <id>[x] Rx|Tx d`, each field as [`parse_event`] would
/// accept it, and an id in range. `None` for every other line (and for unusual spellings of
/// these fields): the caller then reads it token by token. Tokens end at ASCII whitespace, as
/// [`split_tokens`] cuts them.
fn fast_head(text: &[u8], base: Base) -> Option<Head> {
    let n = text.len();
    let mut i = 0;
    while i < n && ws(text[i]) {
        i += 1;
    }
    let digit = |i: usize| {
        text.get(i)
            .map(|c| c.wrapping_sub(b'0'))
            .filter(|&d| d < 10)
    };
    // The time.
    let s0 = i;
    let mut secs: u64 = 0;
    while let Some(d) = digit(i) {
        secs = secs * 10 + u64::from(d);
        i += 1;
        if i - s0 > 11 {
            return None;
        }
    }
    if i == s0 || text.get(i) != Some(&b'.') {
        return None;
    }
    i += 1;
    let f0 = i;
    let mut ns: u64 = 0;
    while let Some(d) = digit(i) {
        if i - f0 < 9 {
            ns = ns * 10 + u64::from(d);
        }
        i += 1;
    }
    let fd = i - f0;
    if fd == 0 || i == n || !ws(text[i]) {
        return None;
    }
    let t = secs
        .checked_mul(1_000_000_000)?
        .checked_add(ns * POW10[9 - fd.min(9)])?;
    let t = i64::try_from(t).ok()?;
    // The channel.
    while i < n && ws(text[i]) {
        i += 1;
    }
    let c0 = i;
    let mut ch: u32 = 0;
    while let Some(d) = digit(i) {
        ch = ch * 10 + u32::from(d);
        i += 1;
        if i - c0 > 9 {
            return None;
        }
    }
    if i == c0 || i == n || !ws(text[i]) {
        return None;
    }
    // The id.
    while i < n && ws(text[i]) {
        i += 1;
    }
    let d0 = i;
    let mut id: u32 = 0;
    match base {
        Base::Hex => {
            while let Some(v) = text.get(i).and_then(|&c| nibble(c)) {
                id = (id << 4) | u32::from(v);
                i += 1;
                if i - d0 > 8 {
                    return None;
                }
            }
        }
        Base::Dec => {
            while let Some(d) = digit(i) {
                id = id * 10 + u32::from(d);
                i += 1;
                if i - d0 > 9 {
                    return None;
                }
            }
        }
    }
    if i == d0 {
        return None;
    }
    let ext = matches!(text.get(i), Some(b'x' | b'X'));
    i += usize::from(ext);
    if id > if ext { 0x1FFF_FFFF } else { 0x7FF } || i == n || !ws(text[i]) {
        return None;
    }
    // The direction and the kind.
    while i < n && ws(text[i]) {
        i += 1;
    }
    let dir = match text.get(i..i + 2)? {
        b"Rx" | b"rx" | b"RX" => Direction::Rx,
        b"Tx" | b"tx" | b"TX" => Direction::Tx,
        _ => return None,
    };
    i += 2;
    if i == n || !ws(text[i]) {
        return None;
    }
    while i < n && ws(text[i]) {
        i += 1;
    }
    if !matches!(text.get(i), Some(b'd' | b'D')) || text.get(i + 1).is_some_and(|&c| !ws(c)) {
        return None;
    }
    Some(Head {
        t,
        ch,
        id,
        ext,
        dir,
        rest: i + 1,
    })
}

/// The DLC and data bytes of a classic data frame line from `i` (after the kind field), as
/// [`parse_event`] reads them; `None` for anything else (then the caller's token-by-token
/// parse gives the line's error).
fn fast_data(text: &[u8], mut i: usize, base: Base, id: u32, ext: bool) -> Option<Frame> {
    let n = text.len();
    // One token of at most `max_len` digits of `base`, value at most `max`.
    let token = |i: &mut usize, max_len: usize, max: u32| -> Option<u32> {
        while *i < n && ws(text[*i]) {
            *i += 1;
        }
        let t0 = *i;
        let mut v: u32 = 0;
        while *i < n && !ws(text[*i]) {
            if *i - t0 == max_len {
                return None;
            }
            let c = text[*i];
            v = match base {
                Base::Hex => (v << 4) | u32::from(nibble(c)?),
                Base::Dec => v * 10 + u32::from(c.wrapping_sub(b'0')).min(10),
            };
            if v > 0xFFFF {
                return None;
            }
            *i += 1;
        }
        if base == Base::Dec && !text[t0..*i].iter().all(u8::is_ascii_digit) {
            return None;
        }
        (*i > t0 && v <= max).then_some(v)
    };
    let dlc = token(&mut i, 2, 15)? as u8;
    let mut f = Frame {
        id,
        extended: ext,
        len: dlc.min(8),
        raw_dlc: (dlc > 8).then_some(dlc),
        ..Frame::default()
    };
    for k in 0..f.len as usize {
        f.payload[k] = token(&mut i, 3, 255)? as u8;
    }
    // What follows the data: nothing, or a tail that is not one more data byte.
    while i < n && ws(text[i]) {
        i += 1;
    }
    let t0 = i;
    while i < n && !ws(text[i]) {
        i += 1;
    }
    let extra = &text[t0..i];
    if !extra.is_empty() && extra.len() <= 3 && num(extra, base, 255).is_some() {
        return None;
    }
    Some(f)
}

/// The id of a classic or CAN FD frame line from its first five tokens, when [`parse_event`]
/// would read the line as a frame with that id (`None` for every other line: those are parsed
/// in full).
fn frame_id(tok: &[&[u8]], base: Base) -> Option<(u32, bool)> {
    let digits = |t: &[u8]| !t.is_empty() && t.len() <= 9 && t.iter().all(u8::is_ascii_digit);
    match tok {
        [_, b"CANFD", ch, dir, id, ..] if digits(ch) => {
            matches!(dir_of(dir), Some(Some(_))).then_some(())?;
            parse_id(id, base).ok()
        }
        [_, ch, id, dir, kind, ..] if digits(ch) && *id != b"ErrorFrame" => {
            matches!(dir_of(dir), Some(Some(_))).then_some(())?;
            matches!(*kind, b"d" | b"r" | b"D" | b"R").then_some(())?;
            parse_id(id, base).ok()
        }
        _ => None,
    }
}

impl super::FrameReader for Reader {
    fn set_id_filter(&mut self, filter: IdFilter) {
        self.filter = Some(filter);
    }
    fn prefiltered(&self) -> Prefiltered {
        self.split.prefiltered(self.pre)
    }
    fn set_threads(&mut self, n: usize) {
        Reader::set_threads(self, n);
    }
    fn bytes_read(&self) -> u64 {
        self.src.bytes_read() + self.split.bytes()
    }
    fn total_bytes(&self) -> Option<u64> {
        self.src.total_bytes()
    }
    fn skipped_lines(&self) -> u64 {
        self.st.skipped + self.split.skipped()
    }
    fn unrecognised_lines(&self) -> u64 {
        self.st.foreign
    }
    fn interface_name(&self, channel: &str) -> Option<Arc<str>> {
        self.st.names.get(&channel.parse().ok()?).cloned()
    }
}

// ------------------------------------------------------------------------------------------
// Writer.

/// ASC writer (`-` = standard output).
pub struct Writer {
    out: BufWriter<Box<dyn Write>>,
    line: String,
    start: Option<u64>,
    channels: super::ChannelNumbers,
    finished: bool,
}

/// The DLC of a CAN FD payload length.
pub fn fd_dlc(len: u8) -> u8 {
    match len {
        0..=8 => len,
        9..=12 => 9,
        13..=16 => 10,
        17..=20 => 11,
        21..=24 => 12,
        25..=32 => 13,
        33..=48 => 14,
        _ => 15,
    }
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
            line: String::with_capacity(256),
            start: None,
            channels: super::ChannelNumbers::default(),
            finished: false,
        }
    }

    fn header(&mut self, start: u64) -> std::io::Result<()> {
        let date = format_date(start);
        write!(
            self.out,
            "date {date}\nbase hex  timestamps absolute\ninternal events logged\n// version 9.0.0\nBegin Triggerblock {date}\n   0.000000 Start of measurement\n"
        )
    }

    /// ASC channel number for a record's channel (see [`super::ChannelNumbers`]); a name
    /// that is not `can<N-1>` is announced in a `// canekf channel N = NAME` comment.
    fn channel(&mut self, name: &Arc<str>) -> std::io::Result<u32> {
        let (n, announce) = self.channels.number(name);
        if announce {
            writeln!(self.out, "// canekf channel {n} = {name}")?;
        }
        Ok(n)
    }
}

impl super::LogWriter for Writer {
    fn write(&mut self, rec: &Record) -> std::io::Result<()> {
        use std::fmt::Write as _;
        let start = match self.start {
            Some(s) => s,
            None => {
                let s = rec.t_ns - rec.t_ns % 1_000_000;
                self.header(s)?;
                self.start = Some(s);
                s
            }
        };
        let ch = self.channel(&rec.channel)?;
        let l = &mut self.line;
        l.clear();
        let (neg, d) = if rec.t_ns >= start {
            (false, rec.t_ns - start)
        } else {
            (true, start - rec.t_ns)
        };
        let secs = d / 1_000_000_000;
        let us = (d % 1_000_000_000) / 1000;
        let ts = format!("{}{secs}.{us:06}", if neg { "-" } else { "" });
        let f = &rec.frame;
        let dir = if rec.dir == Some(Direction::Tx) {
            "Tx"
        } else {
            "Rx"
        };
        let id = if f.extended {
            format!("{:X}x", f.id)
        } else {
            format!("{:X}", f.id)
        };
        let _ = write!(l, "{ts:>11} ");
        match f.kind {
            FrameKind::Error => {
                let _ = write!(l, "{ch} ErrorFrame");
            }
            FrameKind::Remote => {
                let dlc = f.raw_dlc.filter(|_| f.len == 8).unwrap_or(f.len.min(8));
                let _ = write!(l, "{ch}  {id:<15} {dir:<4} r {dlc:X}");
            }
            FrameKind::Data if f.fd => {
                let mut flags = ASC_F_FDF;
                if f.brs {
                    flags |= ASC_F_BRS;
                }
                if f.esi {
                    flags |= ASC_F_ESI;
                }
                let _ = write!(
                    l,
                    "CANFD {ch:>3} {dir:<4} {id:>8}  {:>32} {} {} {:x} {:>2}",
                    "",
                    u8::from(f.brs),
                    u8::from(f.esi),
                    fd_dlc(f.len),
                    f.len
                );
                for b in f.data() {
                    let _ = write!(l, " {b:02X}");
                }
                let _ = write!(
                    l,
                    " {:>8} {:>4} {flags:>8X} {:>8} {:>8} {:>8} {:>8} {:>8}",
                    0, 0, 0, 0, 0, 0, 0
                );
            }
            FrameKind::Data => {
                let dlc = f.raw_dlc.filter(|_| f.len == 8).unwrap_or(f.len);
                let _ = write!(l, "{ch}  {id:<15} {dir:<4} d {dlc:X}");
                for b in f.data() {
                    let _ = write!(l, " {b:02X}");
                }
            }
        }
        l.push('\n');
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
                .map_or(0, |d| d.as_millis() as u64 * 1_000_000);
            self.header(now)?;
            self.start = Some(now);
        }
        self.out.write_all(b"End TriggerBlock\n")?;
        self.out.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ev(line: &str, base: Base) -> std::result::Result<Event, String> {
        let toks: Vec<&[u8]> = line.split_ascii_whitespace().map(str::as_bytes).collect();
        parse_event(&toks, base)
    }

    fn frame(line: &str) -> (u32, Frame, Option<Direction>) {
        match ev(line, Base::Hex) {
            Ok(Event::Frame { ch, frame, dir }) => (ch, frame, dir),
            other => panic!("{line}: {other:?}"),
        }
    }

    #[test]
    fn classic_lines() {
        let (ch, f, d) = frame(
            "   3.098426 1  18EBFF00x       Rx d 8 01 A0 0F A6 60 3B D1 40    Length = 273910 BitCount = 141 ID = 418119424x",
        );
        assert_eq!((ch, d), (1, Some(Direction::Rx)));
        assert_eq!(
            f,
            Frame::classic(
                0x18EBFF00,
                true,
                &[1, 0xA0, 0x0F, 0xA6, 0x60, 0x3B, 0xD1, 0x40]
            )
        );
        let (_, f, _) =
            frame("   2.584921 4 300 Tx r 8 Length = 1704000 BitCount = 145 ID = 88888888x");
        assert_eq!(
            (f.kind, f.len, f.id, f.extended),
            (FrameKind::Remote, 8, 0x300, false)
        );
        let (_, f, _) = frame(
            "  13.258671 1  3FF             Tx   d D 55 AA 01 02 03 04 05 06  Length = 232016 BitCount = 119 ID = 1023",
        );
        assert_eq!((f.len, f.raw_dlc), (8, Some(13)));
        // In base hex `255` is no byte; in base dec it is (asc2log turns this into 123#0102FF).
        assert_eq!(
            ev("1.0 1 291 Rx d 3 1 2 255", Base::Hex).unwrap_err(),
            "expected data byte 3 of 3, found `255`"
        );
        match ev("1.0 1 291 Rx d 3 1 2 255", Base::Dec) {
            Ok(Event::Frame { frame, .. }) => {
                assert_eq!((frame.id, frame.data()), (291, &[1, 2, 255][..]))
            }
            e => panic!("{e:?}"),
        }
        assert_eq!(
            ev("2.501000 1 ErrorFrame", Base::Hex).unwrap(),
            Event::Frame {
                ch: 1,
                frame: error_frame(),
                dir: None
            }
        );
        assert_eq!(
            ev(
                "1.015991 1  Statistic: D 0 R 0 XD 0 XR 0 E 0 O 0 B 0.00%",
                Base::Hex
            )
            .unwrap(),
            Event::Other
        );
        assert_eq!(
            ev("0.015991 CAN 1 Status:chip status error passive", Base::Hex).unwrap(),
            Event::Other
        );
        assert_eq!(
            ev("0.000000 Start of measurement", Base::Hex).unwrap(),
            Event::Other
        );
        assert_eq!(
            ev("1.0 1 123 TxRq d 1 00", Base::Hex).unwrap(),
            Event::Other
        );
    }

    #[test]
    fn canfd_lines() {
        let (ch, f, _) = frame(
            "  30.005071 CANFD   2 Rx        300  Generic_Name_12                  1 0 8  8 01 02 03 04 05 06 07 08   102203  133   303000 e0006659 46500250 4b140250 20011736 2001040d",
        );
        assert_eq!(ch, 2);
        assert!(f.fd && f.brs && !f.esi);
        assert_eq!(f.data(), &[1, 2, 3, 4, 5, 6, 7, 8][..]);
        let (_, f, _) = frame(
            "  30.300981 CANFD   3 Tx     50005x                                0 0 5 0 140000 73 200050 7a60 46500250 460a0250 20011736 20010205",
        );
        assert_eq!(
            (f.kind, f.len, f.id, f.extended, f.fd),
            (FrameKind::Remote, 5, 0x50005, true, false)
        );
        let (_, f, _) = frame(
            "   0.001132 CANFD   1 Rx        14e  A0058_Unknown                    0 0 8  8 00 00 00 00 00 00 00 00   242136  125   200000      dbc 46500250 460a0250 20011736 20010205",
        );
        assert!(!f.fd && f.len == 8 && f.id == 0x14E);
        let (_, f, _) = frame(
            "  21.671796 CANFD   1 Tx         11  msgCanFdFr1                      1 0 a 16 00 00 00 00 00 00 00 00 00 00 00 00 00 00 59 c0 100000  214   223040 80000000 46500250 460a0250 20011736 20010205",
        );
        assert!(f.fd && f.brs && f.len == 16 && f.payload[14] == 0x59);
        let (_, f, _) = frame(
            "   0.030000 CANFD   1 Rx          123                                   1 0 3  3 11 22 33   130000  130     3000 0 0 0 0 0",
        );
        assert!(f.fd && f.brs && f.data() == [0x11, 0x22, 0x33]);
        // DataLength 16 with Flags lacking FDF (CANoe writes such lines): an FD frame.
        let (_, f, _) = frame(
            "   1.500000 CANFD   1 Rx        1a0                                   0 1 a 16 00 01 02 03 04 05 06 07 08 09 0a 0b 0c 0d 0e 0f   130000  130     4000 0 0 0 0 0",
        );
        assert!(f.fd && !f.brs && f.esi && f.len == 16 && f.payload[15] == 0x0F);
        assert_eq!(
            ev(
                "1.0 CANFD 1 Rx 1a0 0 0 9 10 00 01 02 03 04 05 06 07 08 09 0 0 0 0 0 0 0 0",
                Base::Hex
            )
            .unwrap_err(),
            "DataLength 10 is not a valid CAN FD length"
        );
        assert!(matches!(
            ev(
                "30.8 CANFD   5 Tx ErrorFrame Not Acknowledge error",
                Base::Hex
            ),
            Ok(Event::Frame { .. })
        ));
        assert_eq!(
            ev("0.0 CANFD Start of measurement", Base::Hex).unwrap(),
            Event::Other
        );
    }

    fn read(text: &str) -> Vec<std::result::Result<Record, LineError>> {
        let src = LineSource::from_reader("t.asc", std::io::Cursor::new(text.as_bytes().to_vec()));
        Reader::new(src).collect()
    }

    fn msg(r: &std::result::Result<Record, LineError>) -> String {
        match r {
            Ok(rec) => format!("ok {}", rec.t_ns),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn timestamps_beyond_u64_nanoseconds_are_line_errors() {
        // A time that does not fit is reported (it used to be skipped as a header line).
        let r = read("18446744073.709552 1 123 Rx d 1 01\n1.0 1 123 Rx d 1 02\n");
        assert_eq!(msg(&r[0]), "t.asc:1: timestamp out of range");
        assert_eq!(msg(&r[1]), "ok 1000000000");
        // Relative times that add up beyond i64 ns (used to overflow).
        let r = read(
            "base hex timestamps relative\n9000000000.0 1 123 Rx d 1 01\n9000000000.0 1 123 Rx d 1 01\n",
        );
        assert_eq!(msg(&r[0]), "ok 9000000000000000000");
        assert_eq!(msg(&r[1]), "t.asc:3: timestamp out of range");
        // Header date plus event time beyond u64 ns (used to wrap around).
        let r = read("date Mon Jan 1 00:00:00.000 am 2554\n9000000000.0 1 123 Rx d 1 01\n");
        assert_eq!(msg(&r[0]), "t.asc:2: timestamp out of range");
    }

    #[test]
    fn absurd_header_years_are_unreadable_dates_not_panics() {
        for y in ["9223372036854775807", "100000000000000", "3000000"] {
            let r = read(&format!(
                "date Mon Jan 1 00:00:00.000 am {y}\n1.0 1 123 Rx d 1 01\n"
            ));
            assert!(
                msg(&r[0]).starts_with("t.asc:1: unreadable `date` line"),
                "{y}: {r:?}"
            );
            assert_eq!(msg(&r[1]), "ok 1000000000");
        }
    }

    #[test]
    fn malformed_lines() {
        assert_eq!(
            ev("1.0 1 123 Rx d 4 01 02", Base::Hex).unwrap_err(),
            "DLC 4 needs 4 data bytes, found 2"
        );
        assert_eq!(
            ev("1.0 1 123 Rx d 2 01 02 03", Base::Hex).unwrap_err(),
            "more data bytes than DLC 2 says"
        );
        assert_eq!(
            ev("1.0 1 923 Rx d 0", Base::Hex).unwrap_err(),
            "standard id 0x923 exceeds 11 bits (extended ids end in `x`)"
        );
        assert_eq!(
            ev("1.0 1 123 Rx d 1 0G", Base::Hex).unwrap_err(),
            "expected data byte 1 of 1, found `0G`"
        );
        assert_eq!(
            ev("1.0 CANFD 1 Rx 123 1 0 9 12 00", Base::Hex).unwrap_err(),
            "DataLength 12 needs 12 data bytes, found 1"
        );
    }

    /// The byte-level fast path reads every line as the token-by-token parse does: the same
    /// records, errors, skipped-frame notes and counts, for lines built from the fields of a
    /// classic frame line with odd spellings, whitespace and tails mixed in.
    #[test]
    fn fast_path_reads_what_the_token_parse_reads() {
        use proptest::prelude::*;
        let field = |opts: &'static [&'static str]| proptest::sample::select(opts);
        let line = (
            field(&["", " ", "   ", "\t", " \x0c"]),
            field(&[
                "0.000000",
                "1.5",
                "12.0000000001",
                "-1.0",
                "99999999999.9",
                "184467440737.0",
                "1.",
                ".5",
                "1.0x",
                "3",
            ]),
            field(&[" ", "  ", "\t", "\x0b"]),
            field(&["1", "2", "0", "12345678901", "CANFD", "x1"]),
            field(&[" ", "  "]),
            field(&[
                "123",
                "7FF",
                "800",
                "1FFFFFFFx",
                "20000000x",
                "0000000123",
                "12x",
                "ErrorFrame",
                "1g",
                "291",
                "",
                "Statistic:",
            ]),
            field(&[" ", "   "]),
            field(&["Rx", "Tx", "rx", "TX", "TxRq", "Rxx", "R"]),
            field(&[" ", "  "]),
            field(&["d", "D", "r", "dd", "x"]),
            field(&[
                " 8 01 02 03 04 05 06 07 08",
                " 3 1 2 255",
                " 2 0F F0",
                " 2 0F",
                " 2 0F F0 01",
                " 0",
                " F 01 02 03 04 05 06 07 08",
                " 08 01 02 03 04 05 06 07 08",
                " 1 0G",
                " 1 001",
                " 1 1FF",
                "",
                " G",
                " 1 01\x0c02",
                " 16 1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 16",
            ]),
            field(&[
                "",
                "   Length = 273910 BitCount = 141 ID = 418119424x",
                " 11",
                " 1234",
                "\r",
                " \x0c 01",
            ]),
        )
            .prop_map(|t| {
                format!(
                    "{}{}{}{}{}{}{}{}{}{}{}{}",
                    t.0, t.1, t.2, t.3, t.4, t.5, t.6, t.7, t.8, t.9, t.10, t.11
                )
            });
        let mut filter = IdFilter::new(u32::MAX);
        filter.allow(0x123, false);
        filter.allow(0x1FFF_FFFF, true);
        let config = ProptestConfig {
            cases: 2000,
            ..ProptestConfig::default()
        };
        proptest!(config, |(lines in proptest::collection::vec(line, 1..20), dec in any::<bool>(), relative in any::<bool>(), filtered in any::<bool>())| {
            let set = Settings {
                base: if dec { Base::Dec } else { Base::Hex },
                relative,
                header_date: Some(1_700_000_000_000_000_000),
                block_date: None,
                last_event: 0,
            };
            let f = filtered.then_some(&filter);
            let (mut fast, mut slow) = (State::new(set.clone()), State::new(set));
            slow.fast = false;
            let (mut pf, mut ps) = (Prefiltered::default(), Prefiltered::default());
            let show = |o: Outcome| match o {
                Outcome::Nothing => "nothing".to_string(),
                Outcome::Record(r) => format!("{r:?}"),
                Outcome::Rejected(m) => m,
            };
            for l in &lines {
                let a = show(fast.line(l.as_bytes(), f, &mut pf));
                let b = show(slow.line(l.as_bytes(), f, &mut ps));
                prop_assert_eq!(a, b, "{:?}", l);
            }
            prop_assert_eq!(pf, ps);
            prop_assert_eq!((fast.skipped, fast.foreign), (slow.skipped, slow.foreign));
        });
    }

    #[test]
    fn dates() {
        let t =
            parse_date(&["Sam", "Sep", "30", "15:06:13.191", "2017"].map(str::as_bytes)).unwrap();
        assert_eq!(t, 1_506_783_973_191_000_000);
        let t =
            parse_date(&["Tue", "Nov", "14", "10:13:20", "pm", "2023"].map(str::as_bytes)).unwrap();
        assert_eq!(t, 1_700_000_000_000_000_000);
        assert_eq!(
            format_date(1_700_000_000_123_000_000),
            "Tue Nov 14 22:13:20.123 2023"
        );
        assert_eq!(format_date(0), "Thu Jan 01 00:00:00.000 1970");
        let t = parse_date(&["Mi", "Mär", "06", "08:00:00", "2024"].map(str::as_bytes)).unwrap();
        assert_eq!(format_date(t), "Wed Mar 06 08:00:00.000 2024");
    }
}
