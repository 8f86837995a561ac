//! Line-by-line buffered input shared by the text log readers: one reused buffer, 1-based line
//! numbers, a byte counter for progress bars, and the checks every reader wants at open time
//! (missing file, binary file). Memory is constant in the file length: a line longer
//! than [`MAX_LINE`] is cut and reported, never buffered whole.

use crate::error::{Error, LineError, Result};
use crate::frame::Record;
use std::fs::File;
use std::io::{self, BufRead, BufReader, Read};

/// Longest line kept; the rest of a longer line is skipped (and the line reported).
pub const MAX_LINE: usize = 64 * 1024;

/// How much of the start of a file is looked at to sniff the format or spot binary data.
const SNIFF_BYTES: usize = 8 * 1024;

/// One line as read: the text without its line ending.
pub struct Line<'a> {
    /// The bytes of the line, without `\n` / `\r\n`.
    pub text: &'a [u8],
    /// 1-based line number.
    pub number: u64,
    /// The line ended with a newline (false only for a last line cut short).
    pub complete: bool,
}

/// What a text reader made of one line: nothing to hand out (a comment, a header line, a
/// frame the id filter skipped), a record, or a rejected line with what was wrong. Handed out
/// by [`LineSource::outcome`] on the reader's thread, by [`super::parallel::Parsed::push`] in
/// a worker.
pub(crate) enum Outcome {
    Nothing,
    Record(Record),
    Rejected(String),
}

/// A buffered, line-numbered text source: a file, or standard input for `-`.
pub struct LineSource {
    inner: Box<dyn BufRead + Send>,
    buf: Vec<u8>,
    /// Name used in messages (`FILE:LINE: …`); `<stdin>` for `-`.
    name: String,
    line_no: u64,
    bytes: u64,
    total: Option<u64>,
    failed: bool,
    /// Bytes of the reader's buffer still to be consumed: the line last returned when it was
    /// borrowed from the buffer in place (the fast path of [`LineSource::next_line`]).
    pending: usize,
}

/// Read buffer of a file: large reads, and most lines are borrowed from it without a copy.
const READ_BUFFER: usize = 256 * 1024;

/// An opened input before its format is known: buffered bytes, the name used in messages
/// and the size of a regular file. [`LineSource`] reads it as text; the BLF reader as objects.
pub struct RawSource {
    pub inner: Box<dyn BufRead + Send>,
    /// Name used in messages; `<stdin>` for `-`.
    pub name: String,
    /// Size of a regular file.
    pub total: Option<u64>,
}

impl RawSource {
    /// Open `path` (`-` = standard input). Errors: a missing or unreadable file
    /// (`Error::Io`), a directory (`Error::Input`).
    pub fn open(path: &str) -> Result<RawSource> {
        if path == "-" {
            return Ok(RawSource {
                inner: Box::new(BufReader::with_capacity(64 * 1024, io::stdin())),
                name: "<stdin>".to_string(),
                total: None,
            });
        }
        let f = File::open(path).map_err(|e| Error::io(format!("cannot open {path}"), e))?;
        let meta = f
            .metadata()
            .map_err(|e| Error::io(format!("cannot read {path}"), e))?;
        if meta.is_dir() {
            return Err(Error::input(format!(
                "{path}: is a directory, expected a log file"
            )));
        }
        Ok(RawSource {
            inner: Box::new(BufReader::with_capacity(READ_BUFFER, f)),
            name: path.to_string(),
            total: meta.is_file().then_some(meta.len()),
        })
    }

    /// The start of the unread input (up to the buffer, at least what one read gave),
    /// without consuming it. Used for sniffing the format.
    pub fn peek(&mut self) -> io::Result<&[u8]> {
        peek_start(&mut *self.inner)
    }
}

/// The first [`SNIFF_BYTES`] (at most) of what `inner` has not yet consumed, reading once if
/// its buffer is empty.
fn peek_start(inner: &mut dyn BufRead) -> io::Result<&[u8]> {
    loop {
        match inner.fill_buf() {
            Ok(_) => break,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(e),
        }
    }
    let b = inner.fill_buf()?;
    Ok(&b[..b.len().min(SNIFF_BYTES)])
}

impl LineSource {
    /// Open `path` (`-` = standard input) and check that it holds text.
    ///
    /// Errors: a missing or unreadable file (`Error::Io`), a binary file (`Error::Input`,
    /// naming the file and what was found). An empty file is an empty log (a quiet bus).
    pub fn open(path: &str) -> Result<LineSource> {
        LineSource::from_raw(RawSource::open(path)?)
    }

    /// Read an opened input as text, after the checks of [`open`](Self::open).
    pub fn from_raw(raw: RawSource) -> Result<LineSource> {
        let mut src = LineSource {
            inner: raw.inner,
            buf: Vec::with_capacity(256),
            name: raw.name,
            line_no: 0,
            bytes: 0,
            total: raw.total,
            failed: false,
            pending: 0,
        };
        let name = src.name.clone();
        let head = src
            .peek()
            .map_err(|e| Error::io(format!("cannot read {name}"), e))?;
        if head.starts_with(super::blf::MAGIC) {
            return Err(Error::input(format!(
                "{name}: a Vector BLF (binary) log, not a text log: give --format blf or leave --format out"
            )));
        }
        if looks_binary(head) {
            return Err(Error::input(format!(
                "{name}: binary data, not a text log (expected a candump, Vector ASC or PEAK TRC text file, or a Vector BLF file)"
            )));
        }
        Ok(src)
    }

    /// A source over any reader (used by tests and by in-memory conversions).
    pub fn from_reader(name: &str, r: impl Read + Send + 'static) -> LineSource {
        LineSource {
            inner: Box::new(BufReader::new(r)),
            buf: Vec::with_capacity(256),
            name: name.to_string(),
            line_no: 0,
            bytes: 0,
            total: None,
            failed: false,
            pending: 0,
        }
    }

    /// The start of the unread input (up to the reader's buffer, at least what one read gave),
    /// without consuming it. Used for sniffing the format.
    pub fn peek(&mut self) -> io::Result<&[u8]> {
        if self.pending > 0 {
            self.inner.consume(self.pending);
            self.pending = 0;
        }
        peek_start(&mut *self.inner)
    }

    /// The rest of the input, unread, from the start of the next line; this source then
    /// reads nothing more (its counts and name stay). For [`super::parallel`].
    pub fn take_inner(&mut self) -> Box<dyn BufRead + Send> {
        if self.pending > 0 {
            self.inner.consume(self.pending);
            self.pending = 0;
        }
        std::mem::replace(&mut self.inner, Box::new(io::empty()))
    }

    /// File name as used in messages.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Bytes consumed so far.
    pub fn bytes_read(&self) -> u64 {
        self.bytes
    }

    /// Total size of a regular file.
    pub fn total_bytes(&self) -> Option<u64> {
        self.total
    }

    /// Number of the last line returned.
    pub fn line_number(&self) -> u64 {
        self.line_no
    }

    /// A rejected line of this source, as every reader reports it: `FILE:LINE: msg`, with a
    /// note when it is the last line and the file ends without a newline (`complete` false).
    pub fn error(&self, number: u64, complete: bool, msg: impl Into<String>) -> LineError {
        let msg = msg.into();
        LineError {
            file: self.name.clone(),
            line: number,
            msg: if complete {
                msg
            } else {
                format!("{msg} (truncated last line: the file ends without a newline)")
            },
            offset: None,
        }
    }

    /// What line `number` gave, as a reader's iterator hands it out: `None` for
    /// [`Outcome::Nothing`] (read on), a rejected line as its [`error`](Self::error).
    #[inline]
    pub(crate) fn outcome(
        &self,
        out: Outcome,
        number: u64,
        complete: bool,
    ) -> Option<std::result::Result<Record, LineError>> {
        match out {
            Outcome::Nothing => None,
            Outcome::Record(r) => Some(Ok(r)),
            Outcome::Rejected(msg) => Some(Err(self.error(number, complete, msg))),
        }
    }

    /// A read error, reported at the line after `lines` (the lines read before it).
    pub fn read_error(&self, lines: u64, e: &io::Error) -> LineError {
        self.error(lines + 1, true, format!("read error: {e}"))
    }

    /// The error for a line longer than [`MAX_LINE`] (its rest is skipped).
    pub fn overlong(&self, number: u64) -> LineError {
        self.error(number, true, format!("line longer than {MAX_LINE} bytes"))
    }

    /// The next line, `None` at the end of input. A read error ([`read_error`](Self::read_error))
    /// is returned once; after it the source reports end of input. A line longer than
    /// [`MAX_LINE`] is returned as its error ([`overlong`](Self::overlong)); the next call
    /// goes on after it.
    pub fn next_line(&mut self) -> Option<std::result::Result<Line<'_>, LineError>> {
        if self.failed {
            return None;
        }
        if self.pending > 0 {
            self.inner.consume(self.pending);
            self.pending = 0;
        }
        // Fast path: the whole line is in the reader's buffer; borrow it there.
        let found = loop {
            match self.inner.fill_buf() {
                Ok(b) => {
                    break (
                        b.is_empty(),
                        memchr::memchr(b'\n', &b[..b.len().min(MAX_LINE + 1)]),
                    );
                }
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(e) => {
                    self.failed = true;
                    return Some(Err(self.read_error(self.line_no, &e)));
                }
            }
        };
        if found.0 {
            return None;
        }
        if let Some(p) = found.1 {
            // The buffer is not empty: this returns it again without reading.
            let avail = match self.inner.fill_buf() {
                Ok(b) if b.len() > p => b,
                _ => return None,
            };
            self.pending = p + 1;
            self.bytes += p as u64 + 1;
            self.line_no += 1;
            let mut text = &avail[..p];
            if let Some(t) = text.strip_suffix(b"\r") {
                text = t;
            }
            return Some(Ok(Line {
                text,
                number: self.line_no,
                complete: true,
            }));
        }
        self.buf.clear();
        let mut overlong = false;
        let limit = MAX_LINE as u64 + 1;
        let n = match (&mut self.inner)
            .take(limit)
            .read_until(b'\n', &mut self.buf)
        {
            Ok(n) => n,
            Err(e) => {
                self.failed = true;
                return Some(Err(self.read_error(self.line_no, &e)));
            }
        };
        if n == 0 {
            return None;
        }
        self.bytes += n as u64;
        let mut complete = self.buf.last() == Some(&b'\n');
        if !complete && self.buf.len() > MAX_LINE {
            // Skip the rest of the overlong line without buffering it.
            overlong = true;
            self.buf.truncate(MAX_LINE);
            let mut scratch = Vec::with_capacity(4096);
            loop {
                scratch.clear();
                match (&mut self.inner).take(4096).read_until(b'\n', &mut scratch) {
                    Ok(0) => break,
                    Ok(m) => {
                        self.bytes += m as u64;
                        if scratch.last() == Some(&b'\n') {
                            complete = true;
                            break;
                        }
                    }
                    Err(e) => {
                        self.failed = true;
                        return Some(Err(self.read_error(self.line_no, &e)));
                    }
                }
            }
        }
        self.line_no += 1;
        if overlong {
            return Some(Err(self.overlong(self.line_no)));
        }
        let mut text: &[u8] = &self.buf;
        if let Some(t) = text.strip_suffix(b"\n") {
            text = t;
        }
        if let Some(t) = text.strip_suffix(b"\r") {
            text = t;
        }
        Some(Ok(Line {
            text,
            number: self.line_no,
            complete,
        }))
    }
}

/// Split `text` from byte `i` into whitespace-separated tokens, stored from `toks[n]` on until
/// `toks` holds `limit`; returns the new count and where the split stopped. Tokens end at
/// ASCII whitespace (the ASC and TRC readers' columns).
#[inline]
pub(crate) fn split_tokens<'a>(
    text: &'a [u8],
    mut i: usize,
    toks: &mut [&'a [u8]; 100],
    mut n: usize,
    limit: usize,
) -> (usize, usize) {
    while i < text.len() && n < limit {
        while i < text.len() && text[i].is_ascii_whitespace() {
            i += 1;
        }
        let start = i;
        while i < text.len() && !text[i].is_ascii_whitespace() {
            i += 1;
        }
        if i > start {
            toks[n] = &text[start..i];
            n += 1;
        }
    }
    (n, i)
}

/// NUL bytes, or many control bytes, in the first chunk: not a text log.
pub fn looks_binary(head: &[u8]) -> bool {
    if head.contains(&0) {
        return true;
    }
    let ctrl = head
        .iter()
        .filter(|&&b| b < 0x20 && !matches!(b, b'\n' | b'\r' | b'\t' | 0x0c))
        .count();
    ctrl * 20 > head.len()
}

/// Text for a rejected line: show at most 60 characters, lossily decoded.
pub fn excerpt(text: &[u8]) -> String {
    let s = String::from_utf8_lossy(text);
    let s = s.trim();
    if s.chars().count() > 60 {
        let cut: String = s.chars().take(57).collect();
        format!("{cut}...")
    } else {
        s.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_lines_and_strips_endings() {
        let mut s = LineSource::from_reader("t", &b"a\r\nb\n\nc"[..]);
        let l = s.next_line().unwrap().unwrap();
        assert_eq!((l.text, l.number, l.complete), (&b"a"[..], 1, true));
        let l = s.next_line().unwrap().unwrap();
        assert_eq!((l.text, l.number), (&b"b"[..], 2));
        let l = s.next_line().unwrap().unwrap();
        assert_eq!((l.text, l.number), (&b""[..], 3));
        let l = s.next_line().unwrap().unwrap();
        assert_eq!((l.text, l.number, l.complete), (&b"c"[..], 4, false));
        assert!(s.next_line().is_none());
        assert_eq!(s.bytes_read(), 7);
    }

    #[test]
    fn overlong_line_is_cut_and_skipped() {
        let mut data = vec![b'x'; MAX_LINE * 3];
        data.extend_from_slice(b"\nnext\n");
        let mut s = LineSource::from_reader("t", std::io::Cursor::new(data));
        let e = s.next_line().unwrap().err().unwrap();
        assert_eq!(
            (e.line, e.msg.as_str()),
            (1, "line longer than 65536 bytes")
        );
        assert_eq!(s.bytes_read(), MAX_LINE as u64 * 3 + 1);
        let l = s.next_line().unwrap().unwrap();
        assert_eq!((l.text, l.number), (&b"next"[..], 2));
    }

    #[test]
    fn binary_detection() {
        assert!(looks_binary(b"LOGG\0\0\x01"));
        assert!(!looks_binary(b"(1.0) can0 123#\n"));
    }
}
