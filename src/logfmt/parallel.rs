//! Several cores for one large text log: the rest of the input is cut into chunks at line
//! boundaries, the chunks are parsed by worker threads, and the reader hands out their records
//! in file order, exactly as the one-thread reader would (same records, same rejected lines
//! with the same line numbers, same counts).
//!
//! One thread reads the file in large reads and cuts it after the last newline of each read;
//! chunk `i` goes to worker `i % W`, and the reader takes the results from the workers in the
//! same round. Every queue holds one chunk, so memory is bounded by about `3 W + 2` chunks
//! ([`CHUNK`] bytes and their records) whatever the file's size. A line longer than
//! [`MAX_LINE`] is cut where the one-thread reader cuts it (and reported the same way).
//!
//! Used by the candump reader in log mode once the first frame line has told the mode
//! ([`super::candump::Reader::set_threads`]) and by the ASC reader after its first event line,
//! both through [`Split`]: the one place that decides when to split and turns the workers'
//! items back into the reader's records and `FILE:LINE` errors.

use super::input::Prefiltered;
use super::lines::{LineSource, MAX_LINE, Outcome};
use crate::error::LineError;
use crate::frame::Record;
use std::any::Any;
use std::io::{self, BufRead, Read};
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};

/// Bytes read per chunk (the chunk then ends at the last newline in it).
pub const CHUNK: usize = 256 * 1024;

/// One item of a parsed chunk, in file order.
pub(crate) enum Item {
    Record(Record),
    /// A rejected line: its number within the chunk (1-based), whether it ended with a
    /// newline, and what was wrong.
    Rejected {
        line: u64,
        complete: bool,
        msg: String,
    },
    /// A line longer than [`MAX_LINE`], by number within the chunk.
    Overlong(u64),
}

/// What a worker made of one chunk.
pub(crate) struct Parsed {
    pub items: Vec<Item>,
    /// Lines in the chunk.
    pub lines: u64,
    /// Bytes of the input the chunk covers (also the skipped rest of overlong lines).
    pub bytes: u64,
    /// Lines skipped on purpose (comments).
    pub skipped: u64,
    pub pre: Prefiltered,
    /// The read failed after this chunk: the reader reports it once, then ends.
    pub read_error: Option<io::Error>,
    /// The chunk's bytes (lines cut as [`for_each_line`] cuts them), for a reader that has to
    /// parse it again on its own thread (an ASC header line earlier changed how it reads).
    pub raw: Vec<u8>,
    /// The chunk is the last one: its last line may lack a newline.
    pub last: bool,
    /// What the format's parser notes at the end of a chunk ([`ChunkParser::end_chunk`]).
    pub state: Option<Box<dyn Any + Send>>,
}

impl Parsed {
    /// Add what line `number` of the chunk gave.
    #[inline]
    pub fn push(&mut self, out: Outcome, number: u64, complete: bool) {
        match out {
            Outcome::Nothing => {}
            Outcome::Record(r) => self.items.push(Item::Record(r)),
            Outcome::Rejected(msg) => self.items.push(Item::Rejected {
                line: number,
                complete,
                msg,
            }),
        }
    }
}

/// The per-line work of a format, done in the workers: parse one line (without its line
/// ending) and push what it gave.
pub(crate) trait ChunkParser: Send + 'static {
    fn line(&mut self, text: &[u8], number: u64, complete: bool, out: &mut Parsed);
    /// Called before the first line of each chunk.
    fn begin_chunk(&mut self) {}
    /// Called after the last line of each chunk (e.g. to note the state it ended in).
    fn end_chunk(&mut self, _out: &mut Parsed) {}
}

/// The bytes the reading thread hands to a worker.
struct Raw {
    data: Vec<u8>,
    /// Bytes dropped from overlong lines (counted in [`Parsed::bytes`]).
    dropped: u64,
    /// The last chunk: its last line may lack a newline.
    last: bool,
    read_error: Option<io::Error>,
}

/// The records of the input after the point it was handed over, in order.
pub(crate) struct ChunkedReader {
    results: Vec<Receiver<Parsed>>,
    next: usize,
    current: std::vec::IntoIter<Item>,
    /// Lines of the chunks taken so far (the line number base of the current chunk is
    /// `lines_before`).
    lines_before: u64,
    current_lines: u64,
    bytes: u64,
    skipped: u64,
    pre: Prefiltered,
    read_error: Option<io::Error>,
    done: bool,
}

impl ChunkedReader {
    /// Start reading `inner` (positioned at a line start, after `lines_before` lines) in
    /// reads of `chunk` bytes with `workers` threads, each with its own parser from `parser`.
    pub fn start<P: ChunkParser>(
        inner: Box<dyn BufRead + Send>,
        workers: usize,
        chunk: usize,
        lines_before: u64,
        mut parser: impl FnMut() -> P,
    ) -> ChunkedReader {
        let workers = workers.max(1);
        let chunk = chunk.max(1);
        let mut inputs: Vec<SyncSender<Raw>> = Vec::with_capacity(workers);
        let mut results = Vec::with_capacity(workers);
        for _ in 0..workers {
            let (tx, rx) = sync_channel::<Raw>(1);
            let (rtx, rrx) = sync_channel::<Parsed>(1);
            let mut p = parser();
            std::thread::spawn(move || {
                for raw in rx {
                    if rtx.send(parse_chunk(&mut p, raw)).is_err() {
                        break;
                    }
                }
            });
            inputs.push(tx);
            results.push(rrx);
        }
        std::thread::spawn(move || split(inner, chunk, &inputs));
        ChunkedReader {
            results,
            next: 0,
            current: Vec::new().into_iter(),
            lines_before,
            current_lines: 0,
            bytes: 0,
            skipped: 0,
            pre: Prefiltered::default(),
            read_error: None,
            done: false,
        }
    }

    /// Bytes of the chunks taken so far.
    pub fn bytes(&self) -> u64 {
        self.bytes
    }

    /// Comment lines of the chunks taken so far.
    pub fn skipped(&self) -> u64 {
        self.skipped
    }

    /// What the id filter skipped in the chunks taken so far.
    pub fn prefiltered(&self) -> Prefiltered {
        self.pre
    }

    /// The next item in file order, its line numbers those of the file; a read error (then the
    /// end); `None` at the end. `fix` is run on each chunk as it is taken (in file order,
    /// before its items and counts are used): the place to check or redo what a worker assumed
    /// about the state at the chunk's start.
    pub fn next_item_with(
        &mut self,
        fix: &mut dyn FnMut(&mut Parsed),
    ) -> Option<Result<Item, io::Error>> {
        loop {
            if let Some(item) = self.current.next() {
                let base = self.lines_before - self.current_lines;
                return Some(Ok(match item {
                    Item::Rejected {
                        line,
                        complete,
                        msg,
                    } => Item::Rejected {
                        line: base + line,
                        complete,
                        msg,
                    },
                    Item::Overlong(line) => Item::Overlong(base + line),
                    record => record,
                }));
            }
            if let Some(e) = self.read_error.take() {
                self.done = true;
                return Some(Err(e));
            }
            if self.done {
                return None;
            }
            let Ok(mut p) = self.results[self.next].recv() else {
                // The reading thread ended: the input is done.
                self.done = true;
                return None;
            };
            self.next = (self.next + 1) % self.results.len();
            fix(&mut p);
            self.lines_before += p.lines;
            self.current_lines = p.lines;
            self.bytes += p.bytes;
            self.skipped += p.skipped;
            merge(&mut self.pre, &p.pre);
            self.read_error = p.read_error;
            self.current = p.items.into_iter();
        }
    }

    /// The line number of the last line of the chunks taken so far.
    pub fn lines(&self) -> u64 {
        self.lines_before
    }
}

/// A file is split across threads only when at least this many chunks of it are still to be
/// read.
const MIN_CHUNKS: u64 = 4;

/// A text reader's split reading: the threads and chunk size it was asked for, and the
/// chunked reader of the rest of its input once started.
pub(crate) struct Split {
    threads: usize,
    chunk: usize,
    par: Option<ChunkedReader>,
    tried: bool,
}

impl Default for Split {
    fn default() -> Split {
        Split {
            threads: 1,
            chunk: CHUNK,
            par: None,
            tried: false,
        }
    }
}

impl Split {
    /// Parse on up to `n` threads (at least 1).
    pub fn set_threads(&mut self, n: usize) {
        self.threads = n.max(1);
    }

    /// Chunks of `bytes` (at least 1) instead of [`CHUNK`]: for tests that put chunk
    /// boundaries everywhere.
    pub fn set_chunk(&mut self, bytes: usize) {
        self.chunk = bytes.max(1);
    }

    /// The rest of the input is read by the workers.
    #[inline]
    pub fn active(&self) -> bool {
        self.par.is_some()
    }

    /// The first time it is called with more than one thread asked for: hand the rest of
    /// `src` to the workers (each with a parser from `parser`) when `allowed` and at least
    /// [`MIN_CHUNKS`] chunks of a regular file are still to be read. True when it did.
    #[inline]
    pub fn start_once<P: ChunkParser>(
        &mut self,
        src: &mut LineSource,
        allowed: bool,
        parser: impl FnMut() -> P,
    ) -> bool {
        if self.threads == 1 || self.tried {
            return false;
        }
        self.tried = true;
        let left = src
            .total_bytes()
            .map_or(0, |t| t.saturating_sub(src.bytes_read()));
        if !allowed || left < MIN_CHUNKS * self.chunk as u64 {
            return false;
        }
        let lines = src.line_number();
        let inner = src.take_inner();
        self.par = Some(ChunkedReader::start(
            inner,
            self.threads,
            self.chunk,
            lines,
            parser,
        ));
        true
    }

    /// The next record of the split input, or the rejected line as `src` reports it; `None`
    /// at the end (or before the split started). `fix` as in
    /// [`ChunkedReader::next_item_with`].
    pub fn next(
        &mut self,
        src: &LineSource,
        fix: &mut dyn FnMut(&mut Parsed),
    ) -> Option<Result<Record, LineError>> {
        let par = self.par.as_mut()?;
        Some(match par.next_item_with(fix)? {
            Ok(Item::Record(r)) => Ok(r),
            Ok(Item::Rejected {
                line,
                complete,
                msg,
            }) => Err(src.error(line, complete, msg)),
            Ok(Item::Overlong(line)) => Err(src.overlong(line)),
            Err(e) => Err(src.read_error(par.lines(), &e)),
        })
    }

    /// Bytes of the chunks taken so far.
    pub fn bytes(&self) -> u64 {
        self.par.as_ref().map_or(0, ChunkedReader::bytes)
    }

    /// Comment lines of the chunks taken so far.
    pub fn skipped(&self) -> u64 {
        self.par.as_ref().map_or(0, ChunkedReader::skipped)
    }

    /// `before` (what the reader's own thread prefiltered) with what the chunks taken so far
    /// prefiltered.
    pub fn prefiltered(&self, mut before: Prefiltered) -> Prefiltered {
        if let Some(par) = &self.par {
            merge(&mut before, &par.prefiltered());
        }
        before
    }
}

/// Add the prefilter counts of a later chunk.
pub(crate) fn merge(a: &mut Prefiltered, b: &Prefiltered) {
    a.frames += b.frames;
    if a.first_t_ns.is_none() {
        a.first_t_ns = b.first_t_ns;
    }
    if b.last_t_ns.is_some() {
        a.last_t_ns = b.last_t_ns;
    }
}

/// Read to the end in `chunk`-sized reads and hand out chunks ending at a newline, in turn
/// to each worker. Ends when the input does or a worker is gone (the reader was dropped).
fn split(mut inner: Box<dyn BufRead + Send>, chunk: usize, workers: &[SyncSender<Raw>]) {
    let mut carry: Vec<u8> = Vec::new();
    // Inside an overlong line: its first MAX_LINE + 1 bytes are in `carry`, the rest is dropped
    // up to its newline.
    let mut dropping = false;
    let mut dropped = 0u64;
    let mut k = 0usize;
    let mut send = |raw: Raw| -> bool {
        let ok = workers[k].send(raw).is_ok();
        k = (k + 1) % workers.len();
        ok
    };
    loop {
        let mut data = std::mem::take(&mut carry);
        let start = data.len();
        data.reserve(chunk);
        let (n, err) = read_up_to(&mut inner, &mut data, chunk);
        let eof = n == 0 || err.is_some();
        if dropping {
            match memchr::memchr(b'\n', &data[start..]) {
                Some(p) => {
                    dropped += p as u64;
                    data.drain(start..start + p);
                    dropping = false;
                }
                None => {
                    dropped += (data.len() - start) as u64;
                    data.truncate(start);
                    if !eof {
                        carry = data;
                        continue;
                    }
                }
            }
        }
        if eof {
            send(Raw {
                data,
                dropped: std::mem::take(&mut dropped),
                last: true,
                read_error: err,
            });
            return;
        }
        match memchr::memrchr(b'\n', &data) {
            Some(p) => {
                carry = data.split_off(p + 1);
                if !send(Raw {
                    data,
                    dropped: std::mem::take(&mut dropped),
                    last: false,
                    read_error: None,
                }) {
                    return;
                }
            }
            None => carry = data,
        }
        if carry.len() > MAX_LINE + 1 && memchr::memchr(b'\n', &carry).is_none() {
            dropped += (carry.len() - (MAX_LINE + 1)) as u64;
            carry.truncate(MAX_LINE + 1);
            dropping = true;
        }
    }
}

/// Append up to `limit` bytes to `buf`: the count, and the error that stopped it, if any.
fn read_up_to(r: &mut dyn BufRead, buf: &mut Vec<u8>, limit: usize) -> (usize, Option<io::Error>) {
    let mut got = 0;
    while got < limit {
        match (&mut *r).take((limit - got) as u64).read_to_end(buf) {
            Ok(0) => break,
            Ok(n) => got += n,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
            Err(e) => return (got, Some(e)),
        }
    }
    (got, None)
}

/// Cut a chunk into lines as [`super::lines::LineSource`] does: `f(Some(text), number,
/// complete)` for each line within [`MAX_LINE`] (text without its line ending, number 1-based
/// within the chunk), `f(None, number, complete)` for a longer one. Returns the number of
/// lines. `last`: the chunk ends the input, so its last line may lack a newline.
pub(crate) fn for_each_line(
    data: &[u8],
    last: bool,
    mut f: impl FnMut(Option<&[u8]>, u64, bool),
) -> u64 {
    let mut lines = 0;
    let mut at = 0;
    while at < data.len() {
        let (end, next, complete) = match memchr::memchr(b'\n', &data[at..]) {
            Some(q) => (at + q, at + q + 1, true),
            None => (data.len(), data.len(), !last),
        };
        lines += 1;
        if end - at > MAX_LINE {
            f(None, lines, complete);
        } else {
            let mut text = &data[at..end];
            if let Some(t) = text.strip_suffix(b"\r") {
                text = t;
            }
            f(Some(text), lines, complete);
        }
        at = next;
    }
    lines
}

/// Cut `data` into lines ([`for_each_line`]) into `out`: `line(text, number, complete, out)`
/// for each line within [`MAX_LINE`], an [`Item::Overlong`] for a longer one; sets
/// [`Parsed::lines`].
pub(crate) fn parse_lines(
    data: &[u8],
    last: bool,
    out: &mut Parsed,
    mut line: impl FnMut(&[u8], u64, bool, &mut Parsed),
) {
    out.lines = for_each_line(data, last, |text, number, complete| match text {
        Some(text) => line(text, number, complete, out),
        None => out.items.push(Item::Overlong(number)),
    });
}

/// Cut a chunk into lines and parse them.
fn parse_chunk(p: &mut impl ChunkParser, raw: Raw) -> Parsed {
    let mut out = Parsed {
        items: Vec::new(),
        lines: 0,
        bytes: raw.data.len() as u64 + raw.dropped,
        skipped: 0,
        pre: Prefiltered::default(),
        read_error: raw.read_error,
        raw: Vec::new(),
        last: raw.last,
        state: None,
    };
    p.begin_chunk();
    parse_lines(
        &raw.data,
        raw.last,
        &mut out,
        |text, number, complete, out| p.line(text, number, complete, out),
    );
    p.end_chunk(&mut out);
    out.raw = raw.data;
    out
}
