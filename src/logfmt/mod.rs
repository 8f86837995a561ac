//! Log formats: one module per format, each with one reader and one writer behind the
//! [`FrameReader`] / [`LogWriter`] traits. The format is chosen by suffix (`.log` candump,
//! `.asc` Vector ASC) or, for stdin and unknown suffixes, by sniffing the first lines.

pub mod candump;

use crate::error::{Error, LineError, Result};
use crate::frame::Record;
use std::path::Path;

/// A log file format.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// can-utils candump log format `(ts) iface id#data`.
    Candump,
    /// Vector ASC.
    Asc,
}

impl Format {
    /// Format from a file name's suffix; `None` when unknown.
    pub fn from_path(path: &str) -> Option<Format> {
        let ext = Path::new(path).extension()?.to_str()?.to_ascii_lowercase();
        match ext.as_str() {
            "log" | "candump" => Some(Format::Candump),
            "asc" => Some(Format::Asc),
            _ => None,
        }
    }
}

/// A streaming source of records. Each item is one frame or one rejected line; a rejected
/// line never stops the stream.
pub trait FrameReader: Iterator<Item = std::result::Result<Record, LineError>> {
    /// Bytes consumed so far (for a progress bar).
    fn bytes_read(&self) -> u64;
    /// Total size when known (a regular file).
    fn total_bytes(&self) -> Option<u64>;
}

/// A sink for records, writing one log format.
pub trait LogWriter {
    fn write(&mut self, rec: &Record) -> std::io::Result<()>;
    /// Flush buffered output (called periodically by live commands).
    fn flush(&mut self) -> std::io::Result<()>;
    /// Write any trailer and flush.
    fn finish(&mut self) -> std::io::Result<()>;
}

/// Open a log for reading; `-` is standard input. `format` overrides the suffix.
pub fn open(path: &str, format: Option<Format>) -> Result<Box<dyn FrameReader>> {
    let fmt = format
        .or_else(|| Format::from_path(path))
        .unwrap_or(Format::Candump);
    match fmt {
        Format::Candump => Ok(Box::new(candump::Reader::open(path)?)),
        Format::Asc => Err(Error::input(format!(
            "{path}: reading Vector ASC is not supported yet"
        ))),
    }
}

/// Create a log writer; `-` is standard output. `format` overrides the suffix.
pub fn create(path: &str, format: Option<Format>) -> Result<Box<dyn LogWriter>> {
    let fmt = match format.or_else(|| Format::from_path(path)) {
        Some(f) => f,
        None if path == "-" => Format::Candump,
        None => {
            return Err(Error::input(format!(
                "{path}: unknown log suffix (expected .log for candump or .asc for Vector ASC)"
            )));
        }
    };
    match fmt {
        Format::Candump => Ok(Box::new(candump::Writer::create(path)?)),
        Format::Asc => Err(Error::input(format!(
            "{path}: writing Vector ASC is not supported yet"
        ))),
    }
}
