//! The read loop every log-reading command shares.
//!
//! ```no_run
//! use canekf::logfmt::{Input, InputArgs};
//! # fn main() -> canekf::Result<()> {
//! let args = InputArgs::default(); // in a command: `#[command(flatten)] input: InputArgs`
//! let mut input = Input::open("run.log", &args)?.with_progress(true);
//! while let Some(rec) = input.next_record()? {
//!     // … use rec (only frames of the selected bus arrive here)
//!     let _ = rec;
//! }
//! let stats = input.finish()?; // prints the rejected-line total, errors if nothing was usable
//! println!("{} frames", stats.frames);
//! # Ok(()) }
//! ```
//!
//! Malformed lines are skipped: the first [`SHOWN_ERRORS`] are printed to stderr as
//! `FILE:LINE: what was wrong`, all are counted in [`ReadStats::rejected`]. With `--strict`
//! the first one is returned as [`Error::Line`] (exit code 2).

use super::{Format, FrameReader};
use crate::error::{Error, LineError, Result};
use crate::frame::{Frame, Record};
use indicatif::ProgressBar;
use std::sync::Arc;

/// How many malformed lines are printed before only counting them.
pub const SHOWN_ERRORS: u64 = 5;

/// Command-line options for reading a log; add to a command with `#[command(flatten)]`.
#[derive(clap::Args, Debug, Clone, Default, PartialEq, Eq)]
pub struct InputArgs {
    /// Log format [default: from the suffix (.log candump, .asc Vector ASC, .trc PEAK TRC, .blf Vector BLF), else detected from the content]
    #[arg(long, value_enum, value_name = "FORMAT")]
    pub format: Option<Format>,
    /// Read only the frames of this interface (candump name such as `can0`; on an ASC or BLF log:
    /// the name canekf recorded for a channel, else `canN` selects channel N+1)
    #[arg(long, value_name = "NAME", conflicts_with = "channel")]
    pub iface: Option<String>,
    /// Read only the frames of this channel (ASC or BLF channel number, 1-based; on a candump log
    /// N selects `can<N-1>`)
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..))]
    pub channel: Option<u32>,
    /// Stop at the first malformed line (exit code 2) instead of skipping it
    #[arg(long)]
    pub strict: bool,
}

impl InputArgs {
    /// The bus selection as a matcher; `None` when every bus is read.
    pub fn selector(&self) -> Option<BusSelector> {
        if let Some(name) = &self.iface {
            Some(BusSelector::Iface(name.clone()))
        } else {
            self.channel.map(BusSelector::Channel)
        }
    }
}

/// `--iface NAME` or `--channel N`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum BusSelector {
    Iface(String),
    Channel(u32),
}

impl BusSelector {
    /// True when a record on `channel` is selected. `named` is the interface name the log
    /// records for an ASC channel, if any. `--iface canK` also selects ASC channel K+1 when
    /// the log records no name; `--channel N` also selects candump interface `can<N-1>`.
    pub fn matches(&self, channel: &str, named: Option<&str>) -> bool {
        let numeric = !channel.is_empty() && channel.bytes().all(|c| c.is_ascii_digit());
        match self {
            BusSelector::Iface(name) => match named {
                Some(n) => n == name,
                None if numeric => {
                    channel == name
                        || name
                            .strip_prefix("can")
                            .and_then(|k| k.parse::<u32>().ok())
                            .and_then(|k| k.checked_add(1))
                            .is_some_and(|k1| channel.parse::<u32>().ok() == Some(k1))
                }
                None => channel == name,
            },
            BusSelector::Channel(n) => {
                if numeric {
                    channel.parse::<u32>().ok() == Some(*n)
                } else {
                    let Some(k) = n.checked_sub(1) else {
                        return false;
                    };
                    channel
                        .strip_prefix("can")
                        .is_some_and(|rest| rest == k.to_string())
                }
            }
        }
    }

    fn label(&self) -> String {
        match self {
            BusSelector::Iface(n) => format!("interface {n}"),
            BusSelector::Channel(n) => format!("channel {n}"),
        }
    }
}

/// The frame ids a command wants: readers that know it skip the frames of every other id right
/// after parsing the id, before the data is parsed ([`FrameReader::set_id_filter`]). Ids are
/// compared as `id & mask` with the standard/extended kind, like the DBC's message lookup.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct IdFilter {
    mask: u32,
    /// Standard ids (`id & mask` below 0x800), one bit each.
    std: [u64; 32],
    /// Extended ids (`id & mask`), sorted.
    ext: Vec<u32>,
}

impl IdFilter {
    /// A filter that lets nothing through until ids are added with [`allow`](Self::allow).
    pub fn new(mask: u32) -> IdFilter {
        IdFilter {
            mask,
            std: [0; 32],
            ext: Vec::new(),
        }
    }

    /// Let frames with `id` (standard or extended) through.
    pub fn allow(&mut self, id: u32, extended: bool) {
        let key = id & self.mask;
        if extended {
            if let Err(i) = self.ext.binary_search(&key) {
                self.ext.insert(i, key);
            }
        } else if key < 0x800 {
            self.std[(key >> 6) as usize] |= 1 << (key & 63);
        }
    }

    /// True when a frame with this id is wanted.
    #[inline]
    pub fn wants(&self, id: u32, extended: bool) -> bool {
        let key = id & self.mask;
        if extended {
            self.ext.binary_search(&key).is_ok()
        } else {
            key < 0x800 && self.std[(key >> 6) as usize] & (1 << (key & 63)) != 0
        }
    }
}

/// The frames a reader skipped with its [`IdFilter`]: how many, and the times of the first and
/// last frame it read at all (skipped or not), so that time spans stay those of the whole log.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Prefiltered {
    pub frames: u64,
    pub first_t_ns: Option<u64>,
    pub last_t_ns: Option<u64>,
}

impl Prefiltered {
    /// Note a frame read at `t_ns`; `skipped` when the filter dropped it.
    #[inline]
    pub fn saw(&mut self, t_ns: u64, skipped: bool) {
        self.first_t_ns.get_or_insert(t_ns);
        self.last_t_ns = Some(t_ns);
        self.frames += u64::from(skipped);
    }

    /// Whether a parsed frame read at `t_ns` is wanted: always without a `filter`; with one,
    /// the frame is noted ([`saw`](Self::saw)) and dropped when the filter does not want it.
    #[inline]
    pub fn admit(&mut self, filter: Option<&IdFilter>, t_ns: u64, frame: &Frame) -> bool {
        let Some(f) = filter else {
            return true;
        };
        let wanted = f.wants(frame.id, frame.extended);
        self.saw(t_ns, !wanted);
        wanted
    }
}

/// Counts from one read of one log.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ReadStats {
    /// Frames read (after the bus selection): the records handed to the caller, and the frames
    /// an [`IdFilter`] skipped (see [`Input::with_id_filter`]).
    pub frames: u64,
    /// Frames on other buses, dropped by `--iface` / `--channel`.
    pub other_bus: u64,
    /// Malformed lines (skipped, first few printed).
    pub rejected: u64,
    /// Lines skipped on purpose: comments, non-frame ASC events.
    pub skipped: u64,
    /// Bytes read.
    pub bytes: u64,
}

/// An open log with the read policy of [`InputArgs`]. Also an iterator over `Result<Record>`.
pub struct Input {
    reader: Box<dyn FrameReader>,
    name: String,
    format: Format,
    select: Option<BusSelector>,
    strict: bool,
    quiet: bool,
    stats: ReadStats,
    seen: Vec<Arc<str>>,
    first_error: Option<LineError>,
    progress: Option<ProgressBar>,
    done: bool,
}

impl Input {
    /// Open `path` (`-` = standard input) with the options of `args`.
    pub fn open(path: &str, args: &InputArgs) -> Result<Input> {
        let (reader, format) = super::open_detect(path, args.format)?;
        let name = if path == "-" { "<stdin>" } else { path };
        Ok(Input::from_reader(name, reader, format, args))
    }

    /// Wrap an already open reader.
    pub fn from_reader(
        name: &str,
        reader: Box<dyn FrameReader>,
        format: Format,
        args: &InputArgs,
    ) -> Input {
        Input {
            reader,
            name: name.to_string(),
            format,
            select: args.selector(),
            strict: args.strict,
            quiet: false,
            stats: ReadStats::default(),
            seen: Vec::new(),
            first_error: None,
            progress: None,
            done: false,
        }
    }

    /// Show a progress bar (bytes read) on stderr when it is a terminal, `-q` is not given and
    /// the size is known ([`crate::progress::bytes`]).
    pub fn with_progress(mut self, on: bool) -> Input {
        if on && let Some(total) = self.reader.total_bytes() {
            let pb = crate::progress::bytes(total, &self.name);
            if !pb.is_hidden() {
                self.progress = Some(pb);
            }
        }
        self
    }

    /// Do not print malformed lines to stderr (they are still counted).
    pub fn quiet(mut self, on: bool) -> Input {
        self.quiet = on;
        self
    }

    /// The format being read.
    pub fn format(&self) -> Format {
        self.format
    }

    /// More about the format, once read (see [`FrameReader::format_detail`]).
    pub fn format_detail(&self) -> Option<String> {
        self.reader.format_detail()
    }

    /// The file name as used in messages.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Skip the frames of ids `filter` does not want inside the reader, before their data is
    /// parsed (malformed data of such frames goes unnoticed). They are still counted in
    /// [`ReadStats::frames`]. Not applied with a bus selection (`--iface`/`--channel`), whose
    /// counts are per bus; readers without the hook deliver every frame as before.
    pub fn with_id_filter(mut self, filter: IdFilter) -> Input {
        if self.select.is_none() {
            self.reader.set_id_filter(filter);
        }
        self
    }

    /// Parse a large log on up to `n` threads where its format allows it
    /// ([`FrameReader::set_threads`]); what is read is the same as with one.
    pub fn with_threads(mut self, n: usize) -> Input {
        self.reader.set_threads(n);
        self
    }

    /// The frames the reader skipped by id, and the first and last time it read.
    pub fn prefiltered(&self) -> Prefiltered {
        self.reader.prefiltered()
    }

    /// Counts so far.
    pub fn stats(&self) -> ReadStats {
        let mut s = self.stats.clone();
        s.frames += self.reader.prefiltered().frames;
        s.skipped = self.reader.skipped_lines();
        s.bytes = self.reader.bytes_read();
        s
    }

    /// Every channel name seen so far (selected or not), in order of first appearance.
    pub fn channels_seen(&self) -> &[Arc<str>] {
        &self.seen
    }

    /// Bytes read so far and the total size when known.
    pub fn progress_bytes(&self) -> (u64, Option<u64>) {
        (self.reader.bytes_read(), self.reader.total_bytes())
    }

    /// The interface name the log records for `channel` (see [`FrameReader::interface_name`]).
    pub fn interface_name(&self, channel: &str) -> Option<Arc<str>> {
        self.reader.interface_name(channel)
    }

    /// Skipped counts by kind (BLF object types), see [`FrameReader::skipped_kinds`].
    pub fn skipped_kinds(&self) -> Vec<(String, u64)> {
        self.reader.skipped_kinds()
    }

    /// The first malformed line, if any.
    pub fn first_error(&self) -> Option<&LineError> {
        self.first_error.as_ref()
    }

    /// The next selected record; `Ok(None)` at the end. Malformed lines are counted and
    /// reported, or returned as an error with `--strict`.
    pub fn next_record(&mut self) -> Result<Option<Record>> {
        if self.done {
            return Ok(None);
        }
        loop {
            let item = match self.reader.next() {
                Some(i) => i,
                None => {
                    self.done = true;
                    if let Some(pb) = &self.progress {
                        pb.finish_and_clear();
                    }
                    return Ok(None);
                }
            };
            match item {
                Ok(rec) => {
                    if !self.seen.iter().any(|c| Arc::ptr_eq(c, &rec.channel))
                        && !self.seen.contains(&rec.channel)
                        && self.seen.len() < 1024
                    {
                        self.seen.push(rec.channel.clone());
                    }
                    if let Some(sel) = &self.select
                        && !sel.matches(
                            &rec.channel,
                            self.reader.interface_name(&rec.channel).as_deref(),
                        )
                    {
                        self.stats.other_bus += 1;
                        continue;
                    }
                    self.stats.frames += 1;
                    if self.stats.frames.is_multiple_of(8192)
                        && let Some(pb) = &self.progress
                    {
                        pb.set_position(self.reader.bytes_read());
                    }
                    return Ok(Some(rec));
                }
                Err(e) => {
                    self.stats.rejected += 1;
                    if self.strict {
                        self.done = true;
                        if let Some(pb) = &self.progress {
                            pb.finish_and_clear();
                        }
                        return Err(Error::Line(e));
                    }
                    if self.stats.rejected <= SHOWN_ERRORS && !self.quiet {
                        match &self.progress {
                            Some(pb) => pb.suspend(|| eprintln!("{e}")),
                            None => eprintln!("{e}"),
                        }
                    }
                    if self.first_error.is_none() {
                        self.first_error = Some(e);
                    }
                }
            }
        }
    }

    /// Read to the end (if not done), print the total of rejected lines when more were
    /// rejected than shown, and return the counts. Errors (exit code 2) when the log holds no
    /// frame at all but malformed lines, or lines its format does not know (probably another
    /// format), or when `--iface`/`--channel` matched nothing. A log with no frames and nothing
    /// else (an empty file, a header only: a quiet bus) is an empty log: a warning, `Ok`.
    pub fn finish(mut self) -> Result<ReadStats> {
        while self.next_record()?.is_some() {}
        let stats = self.stats();
        if stats.rejected > SHOWN_ERRORS && !self.quiet {
            eprintln!(
                "{}: {} malformed {} skipped in total (first {SHOWN_ERRORS} shown)",
                self.name,
                stats.rejected,
                self.format.unit()
            );
        }
        self.check(&stats)?;
        Ok(stats)
    }

    /// The end-of-file checks of [`Input::finish`], for callers that drive the loop themselves.
    pub fn check(&self, stats: &ReadStats) -> Result<()> {
        if stats.frames == 0 && stats.other_bus == 0 && stats.rejected > 0 {
            let first = self
                .first_error
                .as_ref()
                .map(|e| format!(" (first: {e})"))
                .unwrap_or_default();
            return Err(Error::input(format!(
                "{}: no frame could be read, {} malformed {}{first}",
                self.name,
                stats.rejected,
                self.format.unit()
            )));
        }
        if stats.frames == 0
            && stats.other_bus == 0
            && stats.rejected == 0
            && self.reader.unrecognised_lines() == 0
        {
            // A quiet bus: nothing but the format's own header, comments and events.
            if !self.quiet {
                eprintln!(
                    "canekf: warning: {}: an empty log: no CAN frames ({} header, comment or non-frame lines)",
                    self.name, stats.skipped
                );
            }
            return Ok(());
        }
        if stats.frames == 0 && stats.other_bus == 0 && stats.rejected == 0 {
            return Err(Error::input(format!(
                "{}: no CAN frames found ({} {} skipped as comments or non-frame events); if this is not a {} log, give --format",
                self.name,
                stats.skipped,
                self.format.unit(),
                self.format.name()
            )));
        }
        if stats.frames == 0
            && stats.other_bus > 0
            && let Some(sel) = &self.select
        {
            let names: Vec<&str> = self.seen.iter().map(|c| &**c).collect();
            return Err(Error::input(format!(
                "{}: no frames on {} (the log has: {})",
                self.name,
                sel.label(),
                names.join(", ")
            )));
        }
        Ok(())
    }
}

impl Iterator for Input {
    type Item = Result<Record>;
    fn next(&mut self) -> Option<Self::Item> {
        self.next_record().transpose()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn selectors_map_between_iface_and_channel() {
        let a = InputArgs {
            iface: Some("can1".into()),
            ..InputArgs::default()
        };
        let s = a.selector().unwrap();
        assert!(s.matches("can1", None) && s.matches("2", None));
        assert!(!s.matches("1", None) && !s.matches("can2", None));
        // An ASC channel the log names: the name decides.
        assert!(!s.matches("2", Some("vcan1")) && s.matches("3", Some("can1")));
        let a = InputArgs {
            channel: Some(1),
            ..InputArgs::default()
        };
        let s = a.selector().unwrap();
        assert!(s.matches("1", None) && s.matches("can0", None) && s.matches("1", Some("x")));
        assert!(!s.matches("can1", None) && !s.matches("can01", None) && !s.matches("2", None));
        assert!(InputArgs::default().selector().is_none());
        // Names at the end of the u32 range: no overflow, no false match.
        let top = BusSelector::Iface("can4294967295".into());
        assert!(top.matches("can4294967295", None));
        assert!(!top.matches("4294967295", None) && !top.matches("0", None));
        assert!(!top.matches("4294967296", None));
        let s = BusSelector::Iface("can4294967294".into());
        assert!(s.matches("4294967295", None));
        assert!(!BusSelector::Channel(0).matches("can0", None));
    }
}
