//! Vector BLF (binary logging format): CANoe/CANalyzer's default log, also read and written by
//! python-can (`BLFReader`/`BLFWriter`). No official specification exists; the layouts below
//! are those python-can and Toby Lorenz's `vector_blf` library use.
//!
//! File: a header (`LOGG`, 144 bytes: sizes, object count, start and stop time as a Windows
//! `SYSTEMTIME`), then objects (`LOBJ` + header size, header version, object size, type).
//! Usually every object is a `LOG_CONTAINER` holding up to 128 KiB of zlib-compressed (or
//! stored) object bytes; an inner object may continue in the next container.
//!
//! Reader: streams in constant memory (one container's data plus one object). Frames are read
//! from `CAN_MESSAGE`, `CAN_MESSAGE2`, `CAN_FD_MESSAGE`, `CAN_FD_MESSAGE_64` and
//! `CAN_ERROR_EXT`; every other object is skipped and counted by type. Errors name the file
//! and the byte offset of the object (inside a container: the container's offset and the
//! place in its uncompressed data) and the rest of the file is still read; a truncated file is
//! read up to its last whole object, then reported. Time: the header's start time (read as
//! UTC, like python-can; 0 when unset) plus the object's time (ns or 10 µs units), as
//! python-can does. Channels are the BLF numbers as text (`"1"`); an `APP_TEXT` object
//! `canekf channel N = NAME` (written by our writer) is reported through
//! [`super::FrameReader::interface_name`].
//!
//! Writer: the layout of python-can's `BLFWriter` (object header version 1 with ns times,
//! 128 KiB containers, zlib level 6 by default, level 0 = stored), with CAN FD frames as
//! `CAN_FD_MESSAGE_64` (as CANoe writes them) and error frames as `CAN_ERROR_EXT` whose id
//! carries our CAN_ERR class bits (python-can's convention). The start time is the first
//! frame's time to the millisecond (left 0 before 1990, so relative logs stay relative).
//! The header is rewritten with the final sizes, count and times by `finish()` (and by each
//! `flush()`) when the output is a file. On standard output it cannot be rewound: the header
//! is written with the first container, with the start time but the object count, sizes and
//! stop time left 0 (canekf and python-can read such a file; `canekf convert x.blf y.blf`
//! fills them in).

use super::candump::{Channels, FD_LENGTHS, days_from_civil};
use super::input::{IdFilter, Prefiltered};
use super::lines::RawSource;
use super::{ChannelNumbers, LogWriter};
use crate::error::{Error, LineError, Result};
use crate::frame::{Direction, Frame, FrameKind, MAX_DATA, Record};
use flate2::{Decompress, FlushDecompress, Status};
use std::collections::{BTreeMap, HashMap};

use std::io::{self, BufRead, Read, Seek, SeekFrom, Write};
use std::sync::Arc;

/// The file signature.
pub const MAGIC: &[u8; 4] = b"LOGG";
const OBJ_MAGIC: &[u8; 4] = b"LOBJ";
/// Header size written (and the usual one).
const FILE_HEADER_SIZE: usize = 144;
/// The part of the header with known fields.
const FILE_HEADER_MIN: usize = 72;
/// Object header base: signature, header size, header version, object size, type.
const BASE: usize = 16;
/// Base header + version 1 header (flags, client, version, timestamp).
const HEADER_V1: usize = 32;
/// LOG_CONTAINER: compression method, reserved, uncompressed size, reserved.
const CONTAINER_HEADER: usize = 16;
/// Uncompressed bytes per container written (python-can's and CANoe's size).
const CONTAINER_DATA: usize = 128 * 1024;
/// Largest object accepted; a bigger size is corrupt data (CAN objects are < 200 bytes).
const MAX_OBJECT: usize = 4 << 20;
/// Largest container accepted.
const MAX_CONTAINER: usize = 64 << 20;

pub const CAN_MESSAGE: u32 = 1;
pub const LOG_CONTAINER: u32 = 10;
pub const APP_TEXT: u32 = 65;
pub const CAN_ERROR_EXT: u32 = 73;
pub const CAN_MESSAGE2: u32 = 86;
pub const CAN_FD_MESSAGE: u32 = 100;
pub const CAN_FD_MESSAGE_64: u32 = 101;

/// CAN_MESSAGE flags.
const MSG_TX: u8 = 0x01;
const MSG_RTR: u8 = 0x80;
/// CAN_FD_MESSAGE `canfdFlags`.
const FD_EDL: u8 = 0x01;
const FD_BRS: u8 = 0x02;
const FD_ESI: u8 = 0x04;
/// CAN_FD_MESSAGE_64 flags (as in ASC's CANFD lines).
const FD64_RTR: u32 = 0x0010;
const FD64_EDL: u32 = 0x1000;
const FD64_BRS: u32 = 0x2000;
const FD64_ESI: u32 = 0x4000;
/// Extended id bit of the id fields.
const ID_EXT: u32 = 0x8000_0000;
/// Object header flags: time in 10 µs units (else ns).
const TIME_TEN_MICS: u32 = 1;
const TIME_ONE_NANS: u32 = 2;

/// The name of an object type, for the skipped counts (`vector_blf`'s names).
pub fn type_name(t: u32) -> String {
    let n = match t {
        1 => "CAN_MESSAGE",
        2 => "CAN_ERROR",
        3 => "CAN_OVERLOAD",
        4 => "CAN_STATISTIC",
        5 => "APP_TRIGGER",
        6 => "ENV_INTEGER",
        7 => "ENV_DOUBLE",
        8 => "ENV_STRING",
        9 => "ENV_DATA",
        10 => "LOG_CONTAINER",
        11 => "LIN_MESSAGE",
        31 => "CAN_DRIVER_ERROR",
        65 => "APP_TEXT",
        71 => "ETHERNET_FRAME",
        72 => "SYS_VARIABLE",
        73 => "CAN_ERROR_EXT",
        74 => "CAN_DRIVER_ERROR_EXT",
        86 => "CAN_MESSAGE2",
        91 => "OVERRUN_ERROR",
        92 => "EVENT_COMMENT",
        96 => "GLOBAL_MARKER",
        100 => "CAN_FD_MESSAGE",
        101 => "CAN_FD_MESSAGE_64",
        104 => "CAN_FD_ERROR_64",
        120 => "ETHERNET_FRAME_EX",
        _ => return format!("type {t}"),
    };
    n.to_string()
}

fn u16_at(b: &[u8], i: usize) -> u16 {
    u16::from_le_bytes([b[i], b[i + 1]])
}
fn u32_at(b: &[u8], i: usize) -> u32 {
    u32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]])
}
fn u64_at(b: &[u8], i: usize) -> u64 {
    u64::from_le_bytes(b[i..i + 8].try_into().unwrap_or([0; 8]))
}

/// A Windows SYSTEMTIME (year, month, weekday, day, hour, minute, second, ms) as ns since
/// the epoch, read as UTC; `None` when unset or invalid (python-can then uses 0).
pub fn systemtime_to_ns(st: [u16; 8]) -> Option<u64> {
    let [y, mo, _, d, h, mi, s, ms] = st;
    if y < 1970 || !(1..=12).contains(&mo) || !(1..=31).contains(&d) || h > 23 || mi > 59 {
        return None;
    }
    if s > 59 || ms > 999 {
        return None;
    }
    let days = u64::try_from(days_from_civil(y as i64, mo as u32, d as u32)?).ok()?;
    let secs = days * 86_400 + h as u64 * 3600 + mi as u64 * 60 + s as u64;
    Some(secs * 1_000_000_000 + ms as u64 * 1_000_000)
}

/// ns since the epoch as a SYSTEMTIME (UTC, to the millisecond); all zero before 1990, as
/// python-can writes it for times that are not wall-clock times.
pub fn ns_to_systemtime(t_ns: u64) -> [u16; 8] {
    let secs = t_ns / 1_000_000_000;
    if secs < 631_152_000 {
        return [0; 8];
    }
    let days = (secs / 86_400) as i64;
    let sod = secs % 86_400;
    let (y, m, d) = super::asc::civil_from_days(days);
    let Ok(y) = u16::try_from(y) else {
        return [0; 8];
    };
    [
        y,
        m as u16,
        ((days + 4).rem_euclid(7)) as u16,
        d as u16,
        (sod / 3600) as u16,
        ((sod / 60) % 60) as u16,
        (sod % 60) as u16,
        ((t_ns / 1_000_000) % 1000) as u16,
    ]
}

/// The fields of the file header that readers use.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct FileHeader {
    pub header_size: u32,
    pub file_size: u64,
    pub uncompressed_size: u64,
    pub object_count: u32,
    /// Measurement start and last object time, ns since the epoch (UTC).
    pub start_ns: Option<u64>,
    pub stop_ns: Option<u64>,
}

fn systemtime_at(b: &[u8], i: usize) -> [u16; 8] {
    let mut st = [0u16; 8];
    for (k, v) in st.iter_mut().enumerate() {
        *v = u16_at(b, i + 2 * k);
    }
    st
}

/// Parse the first 72 bytes of a file header.
pub fn parse_header(b: &[u8]) -> std::result::Result<FileHeader, String> {
    if b.len() < FILE_HEADER_MIN || &b[..4] != MAGIC {
        return Err("not a BLF file (no `LOGG` signature)".into());
    }
    Ok(FileHeader {
        header_size: u32_at(b, 4),
        file_size: u64_at(b, 16),
        uncompressed_size: u64_at(b, 24),
        object_count: u32_at(b, 32),
        start_ns: systemtime_to_ns(systemtime_at(b, 40)),
        stop_ns: systemtime_to_ns(systemtime_at(b, 56)),
    })
}

// ------------------------------------------------------------------------------------------
// Reader.

/// What one inner object turned out to be.
enum Parsed {
    Frame(Record),
    /// A known object that is not a frame, or an unknown one: counted as skipped.
    Skipped,
    /// A frame of an id the reader's filter does not want (its time, for `Prefiltered`).
    Unwanted(u64),
    /// Not enough buffered data for the next object.
    NeedMore,
    Error(LineError),
}

/// Streaming BLF reader.
pub struct Reader {
    src: Box<dyn BufRead>,
    name: String,
    total: Option<u64>,
    header: FileHeader,
    start_ns: u64,
    /// File offset of the next unread byte of `src`.
    pos: u64,
    /// Object bytes (decompressed) not yet parsed: `buf[at..]`.
    buf: Vec<u8>,
    at: usize,
    /// Where the bytes of `buf` came from: (index in `buf`, container file offset, offset of
    /// that index in the container's data); the file offset alone for an outer object.
    segs: Vec<(usize, u64, Option<u64>)>,
    /// The input is used up (or unreadable).
    eof: bool,
    /// Errors found while filling `buf`, reported once its whole objects are parsed.
    pending: Option<LineError>,
    /// After corrupt data the next object start is searched for without an error per byte.
    resync: bool,
    /// Bytes already read that belong to the next object header (after a resync).
    pushback: Vec<u8>,
    chans: Channels,
    names: HashMap<u32, Arc<str>>,
    skipped: BTreeMap<u32, u64>,
    skipped_total: u64,
    filter: Option<IdFilter>,
    pre: Prefiltered,
    /// The zlib inflater and a container's compressed bytes, kept from one container to the
    /// next.
    inflater: Decompress,
    zin: Vec<u8>,
}

impl Reader {
    /// Open a file (`-` = standard input).
    pub fn open(path: &str) -> Result<Reader> {
        Reader::new(RawSource::open(path)?)
    }

    /// Read an opened input; errors (exit code 2) when it is empty or has no BLF header.
    pub fn new(raw: RawSource) -> Result<Reader> {
        let RawSource {
            mut inner,
            name,
            total,
        } = raw;
        let mut head = [0u8; FILE_HEADER_MIN];
        let n = read_full(&mut inner, &mut head)
            .map_err(|e| Error::io(format!("cannot read {name}"), e))?;
        if n > 0 && (n < 4 || &head[..4] != MAGIC) {
            return Err(Error::input(format!(
                "{name}: not a Vector BLF file (it does not start with `LOGG`)"
            )));
        }
        if n == 0 {
            // A 0-byte file: an empty log (a quiet bus), as for the text formats.
            return Ok(Reader::empty(inner, name, total));
        }
        if n < FILE_HEADER_MIN {
            return Err(Error::input(format!(
                "{name}: truncated BLF header ({n} of {FILE_HEADER_SIZE} bytes)"
            )));
        }
        let header = parse_header(&head).map_err(|m| Error::input(format!("{name}: {m}")))?;
        let hsize = header.header_size as usize;
        if !(FILE_HEADER_MIN..=64 * 1024).contains(&hsize) {
            return Err(Error::input(format!(
                "{name}: BLF header size {hsize} is out of range (expected {FILE_HEADER_SIZE})"
            )));
        }
        let rest = (hsize - FILE_HEADER_MIN) as u64;
        let skipped = io::copy(&mut (&mut inner).take(rest), &mut io::sink())
            .map_err(|e| Error::io(format!("cannot read {name}"), e))?;
        if skipped < rest {
            return Err(Error::input(format!(
                "{name}: truncated BLF header ({} of {hsize} bytes)",
                FILE_HEADER_MIN as u64 + skipped
            )));
        }
        Ok(Reader {
            src: inner,
            name,
            total,
            start_ns: header.start_ns.unwrap_or(0),
            header,
            pos: hsize as u64,
            buf: Vec::with_capacity(CONTAINER_DATA * 2),
            at: 0,
            segs: Vec::new(),
            eof: false,
            pending: None,
            resync: false,
            pushback: Vec::new(),
            chans: Channels::default(),
            names: HashMap::new(),
            skipped: BTreeMap::new(),
            skipped_total: 0,
            filter: None,
            pre: Prefiltered::default(),
            inflater: Decompress::new(true),
            zin: Vec::new(),
        })
    }

    fn empty(src: Box<dyn BufRead>, name: String, total: Option<u64>) -> Reader {
        Reader {
            src,
            name,
            total,
            header: FileHeader::default(),
            start_ns: 0,
            pos: 0,
            buf: Vec::new(),
            at: 0,
            segs: Vec::new(),
            eof: true,
            pending: None,
            resync: false,
            pushback: Vec::new(),
            chans: Channels::default(),
            names: HashMap::new(),
            skipped: BTreeMap::new(),
            skipped_total: 0,
            filter: None,
            pre: Prefiltered::default(),
            inflater: Decompress::new(true),
            zin: Vec::new(),
        }
    }

    /// The file header as read.
    pub fn header(&self) -> &FileHeader {
        &self.header
    }

    fn err(&self, offset: u64, msg: impl Into<String>) -> LineError {
        LineError::at_byte(&self.name, offset, msg)
    }

    /// An error at `buf[i]`: the file offset of its container and the place inside it.
    fn err_in_buf(&self, i: usize, msg: impl Into<String>) -> LineError {
        let seg = self
            .segs
            .iter()
            .rev()
            .find(|(s, _, _)| *s <= i)
            .copied()
            .unwrap_or((0, self.pos, None));
        match seg.2 {
            Some(inner) => self.err(
                seg.1,
                format!(
                    "{} (object at byte {} of the LOG_CONTAINER's data)",
                    msg.into(),
                    inner + (i - seg.0) as u64
                ),
            ),
            None => self.err(seg.1 + (i - seg.0) as u64, msg),
        }
    }

    fn skip_count(&mut self, t: u32) {
        *self.skipped.entry(t).or_insert(0) += 1;
        self.skipped_total += 1;
    }

    /// Read the next outer object into `buf`. Returns false at the end of the input.
    fn fill(&mut self) -> bool {
        if self.eof {
            return false;
        }
        // Keep only the unparsed tail (an object continuing in the next container).
        if self.at > 0 {
            self.buf.drain(..self.at);
            for s in &mut self.segs {
                let cut = self.at.min(s.0);
                let drop = self.at - cut;
                s.0 -= cut;
                if let Some(inner) = &mut s.2 {
                    *inner += drop as u64;
                } else {
                    s.1 += drop as u64;
                }
            }
            // Segments entirely consumed: keep the last one that starts at 0.
            while self.segs.len() > 1 && self.segs[1].0 == 0 {
                self.segs.remove(0);
            }
            self.at = 0;
        }
        let obj_at = self.pos;
        let mut base = [0u8; BASE];
        let n = match self.read_base(&mut base) {
            Ok(n) => n,
            Err(e) => return self.stop(self.err(obj_at, format!("read error: {e}"))),
        };
        self.pos += n as u64;
        if n == 0 {
            self.eof = true;
            return false;
        }
        if n < BASE {
            if base[..n].iter().all(|&b| b == 0) {
                // Trailing padding.
                self.eof = true;
                return false;
            }
            return self.stop(self.err(
                obj_at,
                format!(
                    "truncated file: it ends inside an object header ({n} of {BASE} bytes); read up to the last whole object"
                ),
            ));
        }
        if &base[..4] != OBJ_MAGIC {
            let msg = base.iter().any(|&b| b != 0).then(|| {
                format!(
                    "expected an object (`LOBJ`), found {}",
                    base[..4]
                        .iter()
                        .map(|b| format!("{b:02X}"))
                        .collect::<String>()
                )
            });
            return self.resync(obj_at, base, msg);
        }
        let size = u32_at(&base, 8) as usize;
        let otype = u32_at(&base, 12);
        if !(BASE..=MAX_CONTAINER).contains(&size) {
            return self.resync(
                obj_at,
                base,
                Some(format!("object size {size} is out of range")),
            );
        }
        if otype == LOG_CONTAINER {
            self.read_container(obj_at, size)
        } else {
            // An object outside any container: parse it like an inner one.
            if size > MAX_OBJECT {
                return self.resync(
                    obj_at,
                    base,
                    Some(format!(
                        "{} object of {size} bytes is too large",
                        type_name(otype)
                    )),
                );
            }
            self.segs.push((self.buf.len(), obj_at, None));
            self.buf.extend_from_slice(&base);
            let want = (size - BASE) as u64;
            let got = match (&mut self.src).take(want).read_to_end(&mut self.buf) {
                Ok(g) => g as u64,
                Err(e) => return self.stop(self.err(obj_at, format!("read error: {e}"))),
            };
            self.pos += got;
            if got < want {
                self.buf.truncate(self.buf.len() - got as usize - BASE);
                return self.stop(self.err(
                    obj_at,
                    format!(
                        "truncated file: it ends inside a {} object ({} of {size} bytes); read up to the last whole object",
                        type_name(otype),
                        BASE as u64 + got
                    ),
                ));
            }
            self.skip_padding(size);
            true
        }
    }

    /// No object header at `at` (`base` is what was there): scan forward in constant memory
    /// for the next `LOBJ` signature and continue there, reporting one error. Zeros alone
    /// (padding at the end of some files) are not an error.
    fn resync(&mut self, at: u64, base: [u8; BASE], msg: Option<String>) -> bool {
        let mut nonzero = base.iter().any(|&b| b != 0);
        let mut carry: Vec<u8> = base[1..].to_vec();
        let mut carry_start = at + 1;
        let found = loop {
            if let Some(k) = carry.windows(4).position(|w| w == OBJ_MAGIC) {
                nonzero |= carry[..k].iter().any(|&b| b != 0);
                let mut pb = carry.split_off(k);
                pb.extend_from_slice(&self.pushback);
                self.pushback = pb;
                break Some(carry_start + k as u64);
            }
            nonzero |= carry.iter().any(|&b| b != 0);
            let keep = carry.len().min(3);
            carry_start += (carry.len() - keep) as u64;
            carry.drain(..carry.len() - keep);
            if !self.pushback.is_empty() {
                carry.append(&mut self.pushback);
                continue;
            }
            let buf = match self.src.fill_buf() {
                Ok(b) => b,
                Err(e) => {
                    let m = msg.clone().unwrap_or_default();
                    return self.stop(self.err(at, format!("{m}; read error: {e}")));
                }
            };
            if buf.is_empty() {
                break None;
            }
            let n = buf.len().min(64 * 1024);
            carry.extend_from_slice(&buf[..n]);
            self.src.consume(n);
        };
        let Some(found) = found else {
            self.eof = true;
            self.pos = carry_start + carry.len() as u64;
            if !nonzero && msg.is_none() {
                return false;
            }
            let m = msg.unwrap_or_else(|| "unexpected bytes where an object should start".into());
            return self.stop(self.err(
                at,
                format!(
                    "{m}; no further object in the remaining {} bytes",
                    self.pos - at
                ),
            ));
        };
        self.pos = found;
        if nonzero || msg.is_some() {
            let m = msg.unwrap_or_else(|| "unexpected bytes where an object should start".into());
            self.pending = Some(self.err(
                at,
                format!(
                    "{m}; skipped {} bytes to the next object at byte {found}",
                    found - at
                ),
            ));
        }
        true
    }

    /// Read an object header: the bytes put back by a resync first, then the input.
    fn read_base(&mut self, base: &mut [u8; BASE]) -> io::Result<usize> {
        let k = self.pushback.len().min(BASE);
        base[..k].copy_from_slice(&self.pushback[..k]);
        self.pushback.drain(..k);
        Ok(k + read_full(&mut self.src, &mut base[k..])?)
    }

    /// Record a final error: what is buffered is still parsed, then the error is reported.
    fn stop(&mut self, e: LineError) -> bool {
        self.eof = true;
        self.pending = Some(e);
        true
    }

    fn skip_padding(&mut self, size: usize) {
        // Vector pads an object with `size % 4` bytes; a missing or different padding is
        // tolerated (the next object is found by its signature).
        let pad = (size % 4) as u64;
        if pad == 0 {
            return;
        }
        let Ok(buf) = self.src.fill_buf() else {
            return;
        };
        let n = buf
            .iter()
            .take(pad as usize)
            .take_while(|&&b| b != OBJ_MAGIC[0])
            .count();
        self.src.consume(n);
        self.pos += n as u64;
    }

    fn read_container(&mut self, obj_at: u64, size: usize) -> bool {
        let mut h = [0u8; CONTAINER_HEADER];
        let n = match read_full(&mut self.src, &mut h) {
            Ok(n) => n,
            Err(e) => return self.stop(self.err(obj_at, format!("read error: {e}"))),
        };
        self.pos += n as u64;
        if n < CONTAINER_HEADER || size < BASE + CONTAINER_HEADER {
            return self.stop(self.err(
                obj_at,
                "truncated file: it ends inside a LOG_CONTAINER header; read up to the last whole object",
            ));
        }
        let method = u16_at(&h, 0);
        let declared = u32_at(&h, 8) as usize;
        let data_len = (size - BASE - CONTAINER_HEADER) as u64;
        let start = self.buf.len();
        self.segs.push((start, obj_at, Some(0)));
        let mut taken = (&mut self.src).take(data_len);
        let result: io::Result<()> = match method {
            0 => taken.read_to_end(&mut self.buf).map(|_| ()),
            2 => {
                let limit = declared.clamp(1, MAX_CONTAINER) + 1;
                self.zin.clear();
                match read_all(&mut taken, &mut self.zin) {
                    Ok(()) => inflate_into(&mut self.inflater, &self.zin, &mut self.buf, limit),
                    Err(e) => Err(e),
                }
            }
            m => {
                let _ = io::copy(&mut taken, &mut io::sink());
                let used = data_len - taken.limit();
                self.pos += used;
                self.segs.pop();
                self.resync = true;
                if used < data_len {
                    return self.stop(self.err(
                        obj_at,
                        "truncated file: it ends inside a LOG_CONTAINER; read up to the last whole object",
                    ));
                }
                self.skip_padding(size);
                self.pending = Some(self.err(
                    obj_at,
                    format!("LOG_CONTAINER with unknown compression method {m}: skipped"),
                ));
                return true;
            }
        };
        // Skip what the decoder left (after corrupt data or the end of the zlib stream).
        let left = taken.limit();
        let skipped = io::copy(&mut taken, &mut io::sink()).unwrap_or(0);
        let used = data_len - left + skipped;
        self.pos += used;
        let got = self.buf.len() - start;
        if used < data_len {
            // The file ends inside this container: use what could be decompressed.
            return self.stop(self.err(
                obj_at,
                format!(
                    "truncated file: it ends inside a LOG_CONTAINER ({} of {size} bytes); read up to the last whole object",
                    BASE + CONTAINER_HEADER + used as usize
                ),
            ));
        }
        // More than declared: the original limit (the output stops there, as the inflater
        // would have before meeting any later corruption).
        let over = method == 2 && got > declared.max(1);
        if let (Err(e), false) = (result, over) {
            // Corrupt compressed data: keep what was decompressed, skip the rest.
            self.skip_padding(size);
            self.resync = true;
            self.pending = Some(self.err(
                obj_at,
                format!("LOG_CONTAINER: corrupt zlib data after {got} bytes ({e}); the rest of it is skipped"),
            ));
            return true;
        }
        if over {
            self.buf.truncate(start + declared);
            self.pending = Some(self.err(
                obj_at,
                format!(
                    "LOG_CONTAINER holds more data than its declared {declared} bytes; the rest is skipped"
                ),
            ));
        }
        self.skip_padding(size);
        true
    }

    /// Parse the object at `buf[at..]`.
    fn parse_one(&mut self) -> Parsed {
        let avail = self.buf.len() - self.at;
        if avail < 4 {
            return Parsed::NeedMore;
        }
        let b = &self.buf[self.at..];
        if &b[..4] != OBJ_MAGIC {
            // Padding (up to 4 bytes, as python-can allows), else corrupt data.
            match b.windows(4).position(|w| w == OBJ_MAGIC) {
                Some(k) if k <= 4 || self.resync => {
                    self.at += k;
                    self.resync = false;
                    return Parsed::Skipped;
                }
                Some(k) => {
                    let e = self.err_in_buf(
                        self.at,
                        format!("expected an object (`LOBJ`); skipped {k} bytes to the next one"),
                    );
                    self.at += k;
                    return Parsed::Error(e);
                }
                None if avail < 8 => return Parsed::NeedMore,
                None => {
                    // Keep 3 bytes in case a signature straddles the containers.
                    let e = (!self.resync).then(|| {
                        self.err_in_buf(
                            self.at,
                            "expected an object (`LOBJ`); searching for the next one",
                        )
                    });
                    self.at = self.buf.len() - 3;
                    self.resync = true;
                    return match e {
                        Some(e) => Parsed::Error(e),
                        None => Parsed::NeedMore,
                    };
                }
            }
        }
        if avail < BASE {
            return Parsed::NeedMore;
        }
        let hsize = u16_at(b, 4) as usize;
        let hver = u16_at(b, 6);
        let size = u32_at(b, 8) as usize;
        let otype = u32_at(b, 12);
        if !(BASE..=MAX_OBJECT).contains(&size) || hsize < BASE || hsize > size {
            let e = self.err_in_buf(
                self.at,
                format!(
                    "{} object: sizes out of range (object {size}, header {hsize} bytes)",
                    type_name(otype)
                ),
            );
            self.at += 4;
            self.resync = true;
            return Parsed::Error(e);
        }
        if avail < size {
            return Parsed::NeedMore;
        }
        let obj_at = self.at;
        self.at += size;
        let obj = &self.buf[obj_at..obj_at + size];
        let (flags, ts) = match hver {
            1 | 2 if hsize >= HEADER_V1 => (u32_at(obj, 16), u64_at(obj, 24)),
            1 | 2 => {
                return Parsed::Error(self.err_in_buf(
                    obj_at,
                    format!(
                        "{} object: header of {hsize} bytes is too short",
                        type_name(otype)
                    ),
                ));
            }
            v => {
                if matches!(
                    otype,
                    CAN_MESSAGE | CAN_MESSAGE2 | CAN_FD_MESSAGE | CAN_FD_MESSAGE_64 | CAN_ERROR_EXT
                ) {
                    return Parsed::Error(self.err_in_buf(
                        obj_at,
                        format!("{} object: unknown header version {v}", type_name(otype)),
                    ));
                }
                self.skip_count(otype);
                return Parsed::Skipped;
            }
        };
        let body = &obj[hsize..];
        let rel = if flags & 3 == TIME_TEN_MICS {
            ts.checked_mul(10_000)
        } else {
            Some(ts)
        };
        let t_ns = rel.and_then(|r| r.checked_add(self.start_ns));
        let frame = match otype {
            CAN_MESSAGE | CAN_MESSAGE2 => can_message(body),
            CAN_FD_MESSAGE => can_fd_message(body),
            CAN_FD_MESSAGE_64 => {
                // The data ends at the extension (extDataOffset, from the object start).
                let ext = body.get(35).copied().unwrap_or(0) as usize;
                let end = if ext > hsize + 40 && ext <= size {
                    ext - hsize
                } else {
                    body.len()
                };
                can_fd_message_64(&body[..end])
            }
            CAN_ERROR_EXT => can_error_ext(body),
            APP_TEXT => {
                if body.len() >= 16 {
                    let n = (u32_at(body, 8) as usize).min(body.len() - 16);
                    let text = String::from_utf8_lossy(&body[16..16 + n]);
                    if let Some((ch, name)) =
                        ChannelNumbers::parse_announcement(text.trim_end_matches('\0'))
                    {
                        self.names.insert(ch, name);
                    }
                }
                self.skip_count(otype);
                return Parsed::Skipped;
            }
            _ => {
                self.skip_count(otype);
                return Parsed::Skipped;
            }
        };
        match frame {
            Ok((ch, frame, dir)) => {
                let Some(t_ns) = t_ns else {
                    return Parsed::Error(self.err_in_buf(
                        obj_at,
                        format!("{}: timestamp out of range", type_name(otype)),
                    ));
                };
                if let Some(f) = &self.filter
                    && !f.wants(frame.id, frame.extended)
                {
                    return Parsed::Unwanted(t_ns);
                }
                let channel = self.chans.number(ch);
                Parsed::Frame(Record {
                    t_ns,
                    channel,
                    frame,
                    dir,
                })
            }
            Err(msg) => {
                Parsed::Error(self.err_in_buf(obj_at, format!("{}: {msg}", type_name(otype))))
            }
        }
    }
}

type Decoded = std::result::Result<(u32, Frame, Option<Direction>), String>;

fn need(body: &[u8], n: usize) -> std::result::Result<(), String> {
    if body.len() < n {
        Err(format!(
            "object too short ({} data bytes, needs {n})",
            body.len()
        ))
    } else {
        Ok(())
    }
}

fn ids(raw: u32) -> std::result::Result<(u32, bool), String> {
    let ext = raw & ID_EXT != 0;
    let id = raw & 0x1FFF_FFFF;
    if !ext && id > 0x7FF {
        return Err(format!("standard id 0x{id:X} exceeds 11 bits"));
    }
    Ok((id, ext))
}

/// A classic frame's length and raw DLC from a DLC 0..15.
fn classic_len(f: &mut Frame, dlc: u8) {
    let dlc = dlc & 0x0F;
    f.len = dlc.min(8);
    f.raw_dlc = (dlc > 8).then_some(dlc);
}

fn dlc_to_len(dlc: u8) -> u8 {
    match dlc & 0x0F {
        d @ 0..=8 => d,
        9 => 12,
        10 => 16,
        11 => 20,
        12 => 24,
        13 => 32,
        14 => 48,
        _ => 64,
    }
}

/// CAN_MESSAGE / CAN_MESSAGE2: channel u16, flags u8, dlc u8, id u32, data[8] (+ frame
/// length u32, bit count u8, reserved in CAN_MESSAGE2).
fn can_message(b: &[u8]) -> Decoded {
    need(b, 16)?;
    let (id, extended) = ids(u32_at(b, 4))?;
    let flags = b[2];
    let mut f = Frame {
        id,
        extended,
        ..Frame::default()
    };
    classic_len(&mut f, b[3]);
    if flags & MSG_RTR != 0 {
        f.kind = FrameKind::Remote;
    } else {
        f.payload[..f.len as usize].copy_from_slice(&b[8..8 + f.len as usize]);
    }
    let dir = if flags & MSG_TX != 0 {
        Direction::Tx
    } else {
        Direction::Rx
    };
    Ok((u16_at(b, 0) as u32, f, Some(dir)))
}

/// CAN_FD_MESSAGE: channel u16, flags u8, dlc u8, id u32, frame length u32, bit count u8,
/// FD flags u8, valid data bytes u8, reserved[5], data[64].
fn can_fd_message(b: &[u8]) -> Decoded {
    need(b, 20)?;
    let (id, extended) = ids(u32_at(b, 4))?;
    let (flags, dlc, fdf, valid) = (b[2], b[3], b[13], b[14] as usize);
    let data = &b[20..];
    let mut f = Frame {
        id,
        extended,
        ..Frame::default()
    };
    if fdf & FD_EDL != 0 {
        fd_payload(&mut f, dlc, valid, data)?;
        f.brs = fdf & FD_BRS != 0;
        f.esi = fdf & FD_ESI != 0;
    } else {
        classic_payload(&mut f, dlc, flags & MSG_RTR != 0, data)?;
    }
    let dir = if flags & MSG_TX != 0 {
        Direction::Tx
    } else {
        Direction::Rx
    };
    Ok((u16_at(b, 0) as u32, f, Some(dir)))
}

/// CAN_FD_MESSAGE_64: channel u8, dlc u8, valid data bytes u8, tx count u8, id u32, frame
/// length u32, flags u32, bit timings and offsets (4 × u32), bit count u16, direction u8,
/// extDataOffset u8, crc u32, data[valid].
fn can_fd_message_64(b: &[u8]) -> Decoded {
    need(b, 40)?;
    let (id, extended) = ids(u32_at(b, 4))?;
    let (dlc, valid, flags) = (b[1], b[2] as usize, u32_at(b, 12));
    let mut data = [0u8; MAX_DATA];
    // Data shorter than `valid` is padded with zeros (as CANoe does; python-can #1905).
    let n = valid.min(MAX_DATA).min(b.len() - 40);
    data[..n].copy_from_slice(&b[40..40 + n]);
    let mut f = Frame {
        id,
        extended,
        ..Frame::default()
    };
    if flags & FD64_EDL != 0 {
        fd_payload(&mut f, dlc, valid, &data)?;
        f.brs = flags & FD64_BRS != 0;
        f.esi = flags & FD64_ESI != 0;
    } else {
        classic_payload(&mut f, dlc, flags & FD64_RTR != 0, &data)?;
    }
    let dir = if b[34] != 0 {
        Direction::Tx
    } else {
        Direction::Rx
    };
    Ok((b[0] as u32, f, Some(dir)))
}

fn fd_payload(
    f: &mut Frame,
    dlc: u8,
    valid: usize,
    data: &[u8],
) -> std::result::Result<(), String> {
    let len = if FD_LENGTHS.contains(&(valid.min(255) as u8)) {
        valid
    } else if valid == 0 || valid > MAX_DATA {
        dlc_to_len(dlc) as usize
    } else {
        return Err(format!("{valid} valid data bytes is not a CAN FD length"));
    };
    if data.len() < len {
        return Err(format!(
            "{len} data bytes announced, {} present",
            data.len()
        ));
    }
    f.fd = true;
    f.len = len as u8;
    f.payload[..len].copy_from_slice(&data[..len]);
    Ok(())
}

fn classic_payload(
    f: &mut Frame,
    dlc: u8,
    rtr: bool,
    data: &[u8],
) -> std::result::Result<(), String> {
    classic_len(f, dlc);
    if rtr {
        f.kind = FrameKind::Remote;
        return Ok(());
    }
    let n = f.len as usize;
    if data.len() < n {
        return Err(format!(
            "DLC {dlc} needs {n} data bytes, {} present",
            data.len()
        ));
    }
    f.payload[..n].copy_from_slice(&data[..n]);
    Ok(())
}

/// CAN_ERROR_EXT: channel u16, length u16, flags u32, ecc u8, position u8, dlc u8,
/// reserved u8, frame length u32, id u32, ext flags u16, reserved u16, data[8].
///
/// python-can writes (and reads) our error class in `id` with `flags` 0. CANoe sets `flags`
/// (which error fields are valid) and puts the id of the disturbed frame in `id`: such an
/// error, or one without a class, becomes a bus error (CAN_ERR_BUSERROR), as ASC's
/// `ErrorFrame` lines do.
fn can_error_ext(b: &[u8]) -> Decoded {
    need(b, 32)?;
    let flags = u32_at(b, 4);
    let class = u32_at(b, 16) & 0x1FFF_FFFF;
    let mut f = Frame {
        kind: FrameKind::Error,
        extended: true,
        ..Frame::default()
    };
    if flags == 0 && class != 0 {
        f.id = class;
        f.len = (b[10] & 0x0F).min(8);
        f.payload[..f.len as usize].copy_from_slice(&b[24..24 + f.len as usize]);
    } else {
        f.id = super::asc::ERR_BUSERROR;
        f.len = 8;
    }
    Ok((u16_at(b, 0) as u32, f, None))
}

/// Append the rest of `r` to `out` straight from its buffer (no zeroed spare capacity).
fn read_all(r: &mut impl BufRead, out: &mut Vec<u8>) -> io::Result<()> {
    loop {
        let b = match r.fill_buf() {
            Ok(b) => b,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(e),
        };
        if b.is_empty() {
            return Ok(());
        }
        let n = b.len();
        out.extend_from_slice(b);
        r.consume(n);
    }
}

/// Inflate the zlib stream `input` onto the end of `out`, stopping once `limit` bytes are out
/// (at least `limit`; the caller cuts), at the stream's end or where the input ends (a
/// truncated stream gives what it holds). Written into the vector's spare capacity: no
/// zeroing, no copy through a reader.
fn inflate_into(
    z: &mut Decompress,
    input: &[u8],
    out: &mut Vec<u8>,
    limit: usize,
) -> io::Result<()> {
    z.reset(true);
    let start = out.len();
    loop {
        let produced = out.len() - start;
        if produced >= limit {
            return Ok(());
        }
        out.reserve((limit - produced).min(CONTAINER_DATA));
        let before = (z.total_in(), z.total_out());
        let rest = &input[(z.total_in() as usize).min(input.len())..];
        match z.decompress_vec(rest, out, FlushDecompress::None) {
            Ok(Status::StreamEnd) => return Ok(()),
            Ok(_) if (z.total_in(), z.total_out()) == before => return Ok(()),
            Ok(_) => {}
            Err(_) => {
                return Err(io::Error::new(
                    io::ErrorKind::InvalidInput,
                    "corrupt deflate stream",
                ));
            }
        }
    }
}

/// Read until `buf` is full or the input ends; returns the bytes read.
fn read_full(r: &mut dyn Read, buf: &mut [u8]) -> io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match r.read(&mut buf[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(n)
}

impl Iterator for Reader {
    type Item = std::result::Result<Record, LineError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            match self.parse_one() {
                Parsed::Frame(r) => {
                    if self.filter.is_some() {
                        self.pre.saw(r.t_ns, false);
                    }
                    return Some(Ok(r));
                }
                Parsed::Unwanted(t_ns) => self.pre.saw(t_ns, true),
                Parsed::Skipped => continue,
                Parsed::Error(e) => return Some(Err(e)),
                Parsed::NeedMore => {
                    if let Some(e) = self.pending.take() {
                        // Whole objects before a problem come first, then the problem.
                        if self.eof {
                            self.discard_tail();
                        }
                        return Some(Err(e));
                    }
                    if !self.fill() {
                        let e = self.tail_error();
                        self.discard_tail();
                        return e.map(Err);
                    }
                }
            }
        }
    }
}

impl Reader {
    /// At the end: bytes left that are not a whole object.
    fn tail_error(&self) -> Option<LineError> {
        let rest = &self.buf[self.at.min(self.buf.len())..];
        if rest.iter().all(|&b| b == 0) || self.resync && !rest.starts_with(OBJ_MAGIC) {
            return None;
        }
        Some(self.err_in_buf(
            self.at,
            format!(
                "truncated file: the last object is incomplete ({} bytes); read up to the last whole object",
                rest.len()
            ),
        ))
    }

    fn discard_tail(&mut self) {
        self.at = self.buf.len();
    }
}

impl super::FrameReader for Reader {
    fn bytes_read(&self) -> u64 {
        self.pos
    }
    fn set_id_filter(&mut self, filter: IdFilter) {
        self.filter = Some(filter);
    }
    fn prefiltered(&self) -> Prefiltered {
        self.pre
    }
    fn total_bytes(&self) -> Option<u64> {
        self.total
    }
    fn skipped_lines(&self) -> u64 {
        self.skipped_total
    }
    fn skipped_kinds(&self) -> Vec<(String, u64)> {
        self.skipped
            .iter()
            .map(|(t, n)| (type_name(*t), *n))
            .collect()
    }
    fn interface_name(&self, channel: &str) -> Option<Arc<str>> {
        self.names.get(&channel.parse().ok()?).cloned()
    }
}

// ------------------------------------------------------------------------------------------
// Writer.

enum Sink {
    /// A regular file, written as `NAME.tmp-PID` and renamed into place when the writer is
    /// dropped (see [`crate::output::AtomicFile`]).
    File(crate::output::AtomicFile),
    Stream(Box<dyn Write>),
}

/// BLF writer (`-` = standard output).
pub struct Writer {
    out: Sink,
    level: u32,
    /// Uncompressed object bytes of the container being filled.
    buf: Vec<u8>,
    comp: Vec<u8>,
    start: Option<u64>,
    stop: u64,
    objects: u64,
    file_size: u64,
    uncompressed: u64,
    channels: ChannelNumbers,
    header_written: bool,
    clamped: u64,
    finished: bool,
}

impl Writer {
    /// Create (truncate) a file, or write to standard output for `-`; zlib level 6.
    pub fn create(path: &str) -> Result<Writer> {
        if path == "-" {
            return Ok(Writer::new(Sink::Stream(Box::new(io::stdout()))));
        }
        let f = match crate::output::create(path)? {
            crate::output::Output::Atomic(f) => f,
            // Not a regular file (a FIFO, /dev/null): written as a stream.
            other => return Ok(Writer::new(Sink::Stream(Box::new(other)))),
        };
        let mut w = Writer::new(Sink::File(f));
        w.write_header()
            .map_err(|e| Error::io(format!("writing {path}"), e))?;
        Ok(w)
    }

    /// Write to a stream that cannot seek (the header is written with the first container).
    pub fn to_stream(out: Box<dyn Write>) -> Writer {
        Writer::new(Sink::Stream(out))
    }

    fn new(out: Sink) -> Writer {
        Writer {
            out,
            level: 6,
            buf: Vec::with_capacity(CONTAINER_DATA + 256),
            comp: Vec::with_capacity(CONTAINER_DATA + 1024),
            start: None,
            stop: 0,
            objects: 0,
            file_size: FILE_HEADER_SIZE as u64,
            uncompressed: FILE_HEADER_SIZE as u64,
            channels: ChannelNumbers::default(),
            header_written: false,
            clamped: 0,
            finished: false,
        }
    }

    /// zlib compression level 0 (stored, no compression) ..= 9 (best); default 6.
    pub fn with_level(mut self, level: u32) -> Writer {
        self.level = level.min(9);
        self
    }

    fn header_bytes(&self) -> [u8; FILE_HEADER_SIZE] {
        let mut h = [0u8; FILE_HEADER_SIZE];
        h[..4].copy_from_slice(MAGIC);
        h[4..8].copy_from_slice(&(FILE_HEADER_SIZE as u32).to_le_bytes());
        // The application and version bytes python-can's BLFWriter writes.
        h[8..16].copy_from_slice(&[5, 0, 0, 0, 2, 6, 8, 1]);
        let seekable = matches!(self.out, Sink::File(_));
        if seekable {
            h[16..24].copy_from_slice(&self.file_size.to_le_bytes());
            h[24..32].copy_from_slice(&self.uncompressed.to_le_bytes());
            let n = u32::try_from(self.objects).unwrap_or(u32::MAX);
            h[32..36].copy_from_slice(&n.to_le_bytes());
        }
        let start = self.start.unwrap_or(0);
        let st = ns_to_systemtime(start);
        // A stream's header goes out before the last frame is known.
        let sp = if seekable {
            ns_to_systemtime(self.stop.max(start))
        } else {
            [0; 8]
        };
        for k in 0..8 {
            h[40 + 2 * k..42 + 2 * k].copy_from_slice(&st[k].to_le_bytes());
            h[56 + 2 * k..58 + 2 * k].copy_from_slice(&sp[k].to_le_bytes());
        }
        h
    }

    fn write_header(&mut self) -> io::Result<()> {
        let h = self.header_bytes();
        match &mut self.out {
            Sink::File(f) => {
                let end = f.stream_position()?;
                f.seek(SeekFrom::Start(0))?;
                f.write_all(&h)?;
                if end > 0 {
                    f.seek(SeekFrom::Start(end))?;
                }
            }
            Sink::Stream(s) => {
                if !self.header_written {
                    s.write_all(&h)?;
                }
            }
        }
        self.header_written = true;
        Ok(())
    }

    /// Append one object (version 1 header, ns time) to the container being filled.
    fn object(&mut self, otype: u32, t_ns: u64, body: &[u8]) -> io::Result<()> {
        let size = HEADER_V1 + body.len();
        let b = &mut self.buf;
        b.extend_from_slice(OBJ_MAGIC);
        b.extend_from_slice(&(HEADER_V1 as u16).to_le_bytes());
        b.extend_from_slice(&1u16.to_le_bytes());
        b.extend_from_slice(&(size as u32).to_le_bytes());
        b.extend_from_slice(&otype.to_le_bytes());
        b.extend_from_slice(&TIME_ONE_NANS.to_le_bytes());
        b.extend_from_slice(&0u16.to_le_bytes());
        b.extend_from_slice(&0u16.to_le_bytes());
        let start = self.start.unwrap_or(0);
        let rel = match t_ns.checked_sub(start) {
            Some(r) => r,
            None => {
                self.clamped += 1;
                0
            }
        };
        b.extend_from_slice(&rel.to_le_bytes());
        b.extend_from_slice(body);
        // Vector's padding: `size % 4` zero bytes.
        b.resize(b.len() + size % 4, 0);
        self.objects += 1;
        while self.buf.len() >= CONTAINER_DATA {
            self.container(CONTAINER_DATA)?;
        }
        Ok(())
    }

    /// Compress the first `n` buffered bytes into one LOG_CONTAINER and write it.
    fn container(&mut self, n: usize) -> io::Result<()> {
        if n == 0 {
            return Ok(());
        }
        if !self.header_written {
            self.write_header()?;
        }
        self.comp.clear();
        let method: u16 = if self.level == 0 {
            self.comp.extend_from_slice(&self.buf[..n]);
            0
        } else {
            let mut z = flate2::write::ZlibEncoder::new(
                std::mem::take(&mut self.comp),
                flate2::Compression::new(self.level),
            );
            z.write_all(&self.buf[..n])?;
            self.comp = z.finish()?;
            2
        };
        let size = BASE + CONTAINER_HEADER + self.comp.len();
        let mut h = [0u8; BASE + CONTAINER_HEADER];
        h[..4].copy_from_slice(OBJ_MAGIC);
        h[4..6].copy_from_slice(&(BASE as u16).to_le_bytes());
        h[6..8].copy_from_slice(&1u16.to_le_bytes());
        h[8..12].copy_from_slice(&(size as u32).to_le_bytes());
        h[12..16].copy_from_slice(&LOG_CONTAINER.to_le_bytes());
        h[16..18].copy_from_slice(&method.to_le_bytes());
        h[24..28].copy_from_slice(&(n as u32).to_le_bytes());
        let pad = [0u8; 4];
        let out: &mut dyn Write = match &mut self.out {
            Sink::File(f) => f,
            Sink::Stream(s) => s,
        };
        out.write_all(&h)?;
        out.write_all(&self.comp)?;
        out.write_all(&pad[..size % 4])?;
        self.file_size += (size + size % 4) as u64;
        self.uncompressed += (BASE + CONTAINER_HEADER + n) as u64;
        self.buf.drain(..n);
        Ok(())
    }

    fn flush_all(&mut self) -> io::Result<()> {
        let n = self.buf.len();
        self.container(n)?;
        if !self.header_written || matches!(self.out, Sink::File(_)) {
            self.write_header()?;
        }
        match &mut self.out {
            Sink::File(f) => f.flush(),
            Sink::Stream(s) => s.flush(),
        }
    }
}

impl LogWriter for Writer {
    fn write(&mut self, rec: &Record) -> io::Result<()> {
        if self.start.is_none() {
            let s = rec.t_ns - rec.t_ns % 1_000_000;
            // Not a wall-clock time (a relative log): keep the times as they are.
            self.start = Some(if s < 631_152_000_000_000_000 { 0 } else { s });
        }
        self.stop = self.stop.max(rec.t_ns);
        let (ch, announce) = self.channels.number(&rec.channel);
        if announce {
            let text = format!("canekf channel {ch} = {}", rec.channel);
            let mut body = Vec::with_capacity(16 + text.len());
            body.extend_from_slice(&0u32.to_le_bytes()); // source: measurement comment
            body.extend_from_slice(&0u32.to_le_bytes());
            body.extend_from_slice(&(text.len() as u32).to_le_bytes());
            body.extend_from_slice(&0u32.to_le_bytes());
            body.extend_from_slice(text.as_bytes());
            self.object(APP_TEXT, rec.t_ns, &body)?;
        }
        let f = &rec.frame;
        let raw_id = f.id | if f.extended { ID_EXT } else { 0 };
        let tx = rec.dir == Some(Direction::Tx);
        match f.kind {
            FrameKind::Error => {
                let mut b = [0u8; 32];
                b[..2].copy_from_slice(&(ch.min(u16::MAX as u32) as u16).to_le_bytes());
                b[10] = f.len.min(8);
                b[16..20].copy_from_slice(&raw_id.to_le_bytes());
                let n = f.len.min(8) as usize;
                b[24..24 + n].copy_from_slice(&f.payload[..n]);
                self.object(CAN_ERROR_EXT, rec.t_ns, &b)
            }
            FrameKind::Data if f.fd => {
                let len = f.len as usize;
                let mut b = [0u8; 40 + MAX_DATA];
                b[0] = ch.min(u8::MAX as u32) as u8;
                b[1] = super::asc::fd_dlc(f.len);
                b[2] = f.len;
                b[4..8].copy_from_slice(&raw_id.to_le_bytes());
                let mut flags = FD64_EDL;
                if f.brs {
                    flags |= FD64_BRS;
                }
                if f.esi {
                    flags |= FD64_ESI;
                }
                b[12..16].copy_from_slice(&flags.to_le_bytes());
                b[34] = u8::from(tx);
                b[40..40 + len].copy_from_slice(&f.payload[..len]);
                self.object(CAN_FD_MESSAGE_64, rec.t_ns, &b[..40 + len])
            }
            FrameKind::Data | FrameKind::Remote => {
                let mut b = [0u8; 16];
                b[..2].copy_from_slice(&(ch.min(u16::MAX as u32) as u16).to_le_bytes());
                let mut flags = 0u8;
                if tx {
                    flags |= MSG_TX;
                }
                if f.kind == FrameKind::Remote {
                    flags |= MSG_RTR;
                }
                b[2] = flags;
                b[3] = f.raw_dlc.filter(|_| f.len == 8).unwrap_or(f.len.min(8));
                b[4..8].copy_from_slice(&raw_id.to_le_bytes());
                if f.kind == FrameKind::Data {
                    let n = f.len.min(8) as usize;
                    b[8..8 + n].copy_from_slice(&f.payload[..n]);
                }
                self.object(CAN_MESSAGE, rec.t_ns, &b)
            }
        }
    }

    fn flush(&mut self) -> io::Result<()> {
        self.flush_all()
    }

    fn finish(&mut self) -> io::Result<()> {
        if self.finished {
            return Ok(());
        }
        self.finished = true;
        if self.start.is_none() {
            let now = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_millis() as u64 * 1_000_000);
            self.start = Some(now);
            self.stop = now;
        }
        if self.clamped > 0 {
            eprintln!(
                "warning: {} frames were earlier than the first frame; BLF stores no time before the start, they were written at the start time",
                self.clamped
            );
        }
        self.flush_all()?;
        // Complete: rename the file into place now rather than when the writer is dropped.
        if let Sink::File(f) = std::mem::replace(&mut self.out, Sink::Stream(Box::new(io::sink())))
        {
            f.commit()?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::logfmt::FrameReader;

    /// One object with a version 1 header (`flags` 2 = ns, 1 = 10 µs) or version 2.
    fn obj(otype: u32, hver: u16, flags: u32, ts: u64, body: &[u8]) -> Vec<u8> {
        let hsize: usize = if hver == 2 { 40 } else { 32 };
        let size = hsize + body.len();
        let mut b = Vec::new();
        b.extend_from_slice(b"LOBJ");
        b.extend_from_slice(&(hsize as u16).to_le_bytes());
        b.extend_from_slice(&hver.to_le_bytes());
        b.extend_from_slice(&(size as u32).to_le_bytes());
        b.extend_from_slice(&otype.to_le_bytes());
        b.extend_from_slice(&flags.to_le_bytes());
        if hver == 2 {
            b.extend_from_slice(&[0, 0, 0, 0]);
            b.extend_from_slice(&ts.to_le_bytes());
            b.extend_from_slice(&[0; 8]);
        } else {
            b.extend_from_slice(&[0; 4]);
            b.extend_from_slice(&ts.to_le_bytes());
        }
        b.extend_from_slice(body);
        b.resize(b.len() + size % 4, 0);
        b
    }

    fn container(data: &[u8], method: u16) -> Vec<u8> {
        let payload = if method == 2 {
            let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::new(6));
            z.write_all(data).unwrap();
            z.finish().unwrap()
        } else {
            data.to_vec()
        };
        let size = 32 + payload.len();
        let mut b = Vec::new();
        b.extend_from_slice(b"LOBJ");
        b.extend_from_slice(&16u16.to_le_bytes());
        b.extend_from_slice(&1u16.to_le_bytes());
        b.extend_from_slice(&(size as u32).to_le_bytes());
        b.extend_from_slice(&LOG_CONTAINER.to_le_bytes());
        b.extend_from_slice(&method.to_le_bytes());
        b.extend_from_slice(&[0; 6]);
        b.extend_from_slice(&(data.len() as u32).to_le_bytes());
        b.extend_from_slice(&[0; 4]);
        b.extend_from_slice(&payload);
        b.resize(b.len() + size % 4, 0);
        b
    }

    fn file(start: [u16; 8], rest: &[u8]) -> Vec<u8> {
        let mut h = vec![0u8; 144];
        h[..4].copy_from_slice(b"LOGG");
        h[4..8].copy_from_slice(&144u32.to_le_bytes());
        for (k, v) in start.iter().enumerate() {
            h[40 + 2 * k..42 + 2 * k].copy_from_slice(&v.to_le_bytes());
        }
        h.extend_from_slice(rest);
        h
    }

    fn reader(bytes: Vec<u8>) -> Reader {
        let raw = RawSource {
            inner: Box::new(io::Cursor::new(bytes)),
            name: "t.blf".into(),
            total: None,
        };
        Reader::new(raw).unwrap()
    }

    fn all(bytes: Vec<u8>) -> (Vec<std::result::Result<Record, String>>, Reader) {
        let mut r = reader(bytes);
        let v = r.by_ref().map(|x| x.map_err(|e| e.to_string())).collect();
        (v, r)
    }

    fn can_msg(ch: u16, flags: u8, dlc: u8, id: u32, data: [u8; 8]) -> Vec<u8> {
        let mut b = ch.to_le_bytes().to_vec();
        b.extend_from_slice(&[flags, dlc]);
        b.extend_from_slice(&id.to_le_bytes());
        b.extend_from_slice(&data);
        b
    }

    const START: [u16; 8] = [2023, 11, 2, 14, 22, 13, 20, 250];
    const START_NS: u64 = 1_700_000_000_250_000_000;

    #[test]
    fn systemtime_both_ways() {
        assert_eq!(systemtime_to_ns(START), Some(START_NS));
        assert_eq!(ns_to_systemtime(START_NS + 999_999), START);
        assert_eq!(ns_to_systemtime(5_000_000_000), [0; 8]);
        assert_eq!(systemtime_to_ns([0; 8]), None);
    }

    #[test]
    fn every_frame_object_and_both_time_units() {
        let mut inner = Vec::new();
        // CAN_MESSAGE, extended, Tx, ns time.
        inner.extend(obj(
            1,
            1,
            2,
            1_500,
            &can_msg(1, 0x01, 3, 0x8000_0123, [1, 2, 3, 0, 0, 0, 0, 0]),
        ));
        // CAN_MESSAGE2 (16 + frame length, bit count, reserved), remote, 10 µs units.
        let mut m2 = can_msg(2, 0x80, 4, 0x321, [0; 8]);
        m2.extend_from_slice(&[0; 8]);
        inner.extend(obj(86, 1, 1, 7, &m2));
        // CAN_FD_MESSAGE: EDL|BRS, 12 bytes (DLC 9), header version 2.
        let mut fd = 3u16.to_le_bytes().to_vec();
        fd.extend_from_slice(&[0, 9]);
        fd.extend_from_slice(&0x14Cu32.to_le_bytes());
        fd.extend_from_slice(&[0; 4]);
        fd.extend_from_slice(&[0, FD_EDL | FD_BRS, 12, 0, 0, 0, 0, 0]);
        fd.extend((0..64).map(|i| i as u8));
        inner.extend(obj(100, 2, 2, 2_000, &fd));
        // CAN_FD_MESSAGE_64: EDL|ESI, 8 bytes, Tx, data cut short (padded with zeros).
        let mut f64b = vec![1u8, 8, 8, 0];
        f64b.extend_from_slice(&0x8CD0_2496u32.to_le_bytes());
        f64b.extend_from_slice(&[0; 4]);
        f64b.extend_from_slice(&(FD64_EDL | FD64_ESI).to_le_bytes());
        f64b.extend_from_slice(&[0; 18]);
        f64b.extend_from_slice(&[1, 0]);
        f64b.extend_from_slice(&[0; 4]);
        f64b.extend_from_slice(&[0xAA, 0xBB, 0xCC]);
        inner.extend(obj(101, 1, 2, 3_000, &f64b));
        // CAN_ERROR_EXT as python-can writes it (flags 0, class in id) and as CANoe does.
        let mut e = vec![0u8; 32];
        e[0] = 2;
        e[10] = 8;
        e[16..20].copy_from_slice(&(0x8000_0004u32).to_le_bytes());
        e[24] = 0x10;
        inner.extend(obj(73, 1, 2, 4_000, &e));
        e[4] = 0x0E;
        e[16..20].copy_from_slice(&0x123u32.to_le_bytes());
        inner.extend(obj(73, 1, 2, 5_000, &e));
        // A GLOBAL_MARKER and an APP_TEXT naming channel 3: skipped, counted.
        inner.extend(obj(96, 1, 2, 0, &[0; 40]));
        let text = b"canekf channel 3 = vcan7";
        let mut at = vec![0u8; 8];
        at.extend_from_slice(&(text.len() as u32).to_le_bytes());
        at.extend_from_slice(&[0; 4]);
        at.extend_from_slice(text);
        inner.extend(obj(65, 1, 2, 0, &at));
        // Split over two containers in the middle of an object, one stored, one zlib.
        let cut = 50;
        let mut rest = container(&inner[..cut], 0);
        rest.extend(container(&inner[cut..], 2));
        let (v, r) = all(file(START, &rest));
        let recs: Vec<Record> = v.into_iter().map(|x| x.unwrap()).collect();
        assert_eq!(recs.len(), 6);
        let f = &recs[0].frame;
        assert_eq!((f.id, f.extended, f.data()), (0x123, true, &[1, 2, 3][..]));
        assert_eq!(
            (recs[0].t_ns, recs[0].dir, &*recs[0].channel),
            (START_NS + 1_500, Some(Direction::Tx), "1")
        );
        let f = &recs[1].frame;
        assert_eq!(
            (f.kind, f.len, f.extended, recs[1].t_ns),
            (FrameKind::Remote, 4, false, START_NS + 70_000)
        );
        let f = &recs[2].frame;
        assert!(f.fd && f.brs && !f.esi && f.len == 12 && f.data()[11] == 11);
        assert_eq!(&*recs[2].channel, "3");
        let f = &recs[3].frame;
        assert!(f.fd && !f.brs && f.esi && f.extended && f.id == 0x0CD0_2496);
        assert_eq!(f.data(), &[0xAA, 0xBB, 0xCC, 0, 0, 0, 0, 0][..]);
        assert_eq!(recs[3].dir, Some(Direction::Tx));
        let f = &recs[4].frame;
        assert_eq!(
            (f.kind, f.id, f.len, f.payload[0]),
            (FrameKind::Error, 4, 8, 0x10)
        );
        let f = &recs[5].frame;
        assert_eq!(
            (f.kind, f.id, f.data()),
            (FrameKind::Error, 0x80, &[0u8; 8][..])
        );
        assert_eq!(r.skipped_lines(), 2);
        assert_eq!(
            r.skipped_kinds(),
            vec![
                ("APP_TEXT".to_string(), 1),
                ("GLOBAL_MARKER".to_string(), 1)
            ]
        );
        assert_eq!(r.interface_name("3").as_deref(), Some("vcan7"));
    }

    #[test]
    fn bad_objects_are_reported_with_offsets_and_skipped() {
        let good = obj(1, 1, 2, 10, &can_msg(1, 0, 1, 0x100, [7; 8]));
        let mut inner = good.clone();
        inner.extend_from_slice(b"garbage!garbage!");
        inner.extend(good.clone());
        // A standard id beyond 11 bits.
        inner.extend(obj(1, 1, 2, 20, &can_msg(1, 0, 1, 0x900, [0; 8])));
        inner.extend(good.clone());
        let mut rest = container(&inner, 2);
        // Junk between containers, then a container whose zlib data is corrupt, then a good one.
        rest.extend_from_slice(b"JUNKJUNK");
        let mut bad = container(&inner, 2);
        let n = bad.len();
        bad[40..n - 8].iter_mut().for_each(|b| *b ^= 0x5A);
        rest.extend(bad);
        rest.extend(container(&good, 2));
        let (v, _) = all(file(START, &rest));
        let msgs: Vec<String> = v
            .iter()
            .map(|x| match x {
                Ok(r) => format!("ok {:X}", r.frame.id),
                Err(e) => e.clone(),
            })
            .collect();
        let c2 = 144 + container(&inner, 2).len() as u64;
        assert_eq!(msgs[0], "ok 100");
        assert_eq!(
            msgs[1],
            format!(
                "t.blf: byte 144: expected an object (`LOBJ`); skipped 16 bytes to the next one (object at byte {} of the LOG_CONTAINER's data)",
                good.len()
            )
        );
        assert_eq!(msgs[2], "ok 100");
        assert!(
            msgs[3].contains("CAN_MESSAGE: standard id 0x900 exceeds 11 bits"),
            "{}",
            msgs[3]
        );
        assert_eq!(msgs[4], "ok 100");
        assert!(
            msgs[5].starts_with(&format!(
                "t.blf: byte {c2}: expected an object (`LOBJ`), found 4A554E4B; skipped 8 bytes"
            )),
            "{}",
            msgs[5]
        );
        assert!(msgs[6].contains("corrupt zlib data"), "{msgs:?}");
        assert_eq!(msgs.last().unwrap(), "ok 100", "{msgs:?}");
    }

    #[test]
    fn truncated_file_is_read_to_its_last_whole_object() {
        let mut inner = Vec::new();
        for i in 0..200u32 {
            inner.extend(obj(1, 1, 2, i as u64, &can_msg(1, 0, 8, i, [i as u8; 8])));
        }
        for method in [0, 2] {
            let full = file(START, &container(&inner, method));
            let cut = full.len() - 100;
            let (v, _) = all(full[..cut].to_vec());
            let ok = v.iter().filter(|x| x.is_ok()).count();
            assert!(ok > 150 && ok < 200, "method {method}: {ok}");
            let last = v.last().unwrap().as_ref().unwrap_err();
            assert!(
                last.starts_with("t.blf: byte 144: truncated file: it ends inside a LOG_CONTAINER"),
                "{last}"
            );
            assert_eq!(v.iter().filter(|x| x.is_err()).count(), 1);
        }
    }

    #[test]
    fn writer_round_trip_keeps_every_field() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("w.blf");
        let chans: Vec<Arc<str>> = ["can0", "vcan5", "can1", "2"]
            .iter()
            .map(|c| Arc::from(*c))
            .collect();
        let mut recs = Vec::new();
        for i in 0..5000u32 {
            let mut f = match i % 5 {
                0 => Frame::classic(i % 0x800, false, &[i as u8; 5]),
                1 => Frame::fd(i, true, &[(i >> 3) as u8; 48], i % 2 == 0),
                2 => Frame {
                    kind: FrameKind::Remote,
                    len: 3,
                    ..Frame::classic(0x7FF, false, &[])
                },
                3 => Frame {
                    kind: FrameKind::Error,
                    ..Frame::classic(0x04, true, &[0, 1, 2, 3, 4, 5, 6, 7])
                },
                _ => Frame {
                    raw_dlc: Some(13),
                    ..Frame::classic(0x1FFF_FFFF, true, &[9; 8])
                },
            };
            f.esi = f.fd && i % 3 == 0;
            recs.push(Record {
                t_ns: START_NS + 123_456 + i as u64 * 1_234_567,
                channel: chans[i as usize % 4].clone(),
                frame: f,
                dir: Some(if i % 7 == 0 {
                    Direction::Tx
                } else {
                    Direction::Rx
                }),
            });
        }
        for level in [0, 9] {
            let mut w = Writer::create(p.to_str().unwrap())
                .unwrap()
                .with_level(level);
            for r in &recs {
                w.write(r).unwrap();
            }
            w.finish().unwrap();
            let r = Reader::open(p.to_str().unwrap()).unwrap();
            assert_eq!(r.header().object_count, 5003);
            assert_eq!(r.header().start_ns, Some(START_NS));
            assert_eq!(r.header().file_size, std::fs::metadata(&p).unwrap().len());
            let mut r = r;
            let back: Vec<Record> = r.by_ref().map(|x| x.unwrap()).collect();
            assert_eq!(back.len(), recs.len());
            for (a, b) in recs.iter().zip(&back) {
                assert_eq!(a.frame, b.frame);
                // CAN_ERROR_EXT records no direction.
                let dir = a.dir.filter(|_| a.frame.kind != FrameKind::Error);
                assert_eq!((a.t_ns, dir), (b.t_ns, b.dir));
                let name = r.interface_name(&b.channel);
                // As the ASC writer numbers them: can0 → 1, then the lowest free numbers.
                let want = match &*a.channel {
                    "can0" => ("1", None),
                    "vcan5" => ("2", Some("vcan5")),
                    "can1" => ("3", Some("can1")),
                    _ => ("4", Some("2")),
                };
                assert_eq!((&*b.channel, name.as_deref()), want);
            }
        }
    }

    #[test]
    fn stream_output_has_start_time_and_no_counts() {
        let mut buf = Vec::new();
        let (tx, rx) = std::sync::mpsc::channel::<Vec<u8>>();
        struct Chan(std::sync::mpsc::Sender<Vec<u8>>);
        impl Write for Chan {
            fn write(&mut self, b: &[u8]) -> io::Result<usize> {
                let _ = self.0.send(b.to_vec());
                Ok(b.len())
            }
            fn flush(&mut self) -> io::Result<()> {
                Ok(())
            }
        }
        let mut w = Writer::to_stream(Box::new(Chan(tx)));
        w.write(&Record {
            t_ns: START_NS + 5,
            channel: Arc::from("can0"),
            frame: Frame::classic(0x10, false, &[1]),
            dir: None,
        })
        .unwrap();
        w.finish().unwrap();
        drop(w);
        buf.extend(rx.iter().flatten());
        let h = parse_header(&buf).unwrap();
        assert_eq!(
            (h.start_ns, h.object_count, h.file_size),
            (Some(START_NS), 0, 0)
        );
        let (v, _) = all(buf);
        assert_eq!(v.len(), 1);
        assert_eq!(v[0].as_ref().unwrap().t_ns, START_NS + 5);
    }
}
