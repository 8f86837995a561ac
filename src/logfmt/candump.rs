//! candump log format. PLACEHOLDER: the log-format work replaces this file.

use crate::error::{Error, LineError, Result};
use crate::frame::Record;

pub struct Reader {}

impl Reader {
    pub fn open(path: &str) -> Result<Reader> {
        Err(Error::input(format!(
            "{path}: candump reader not written yet"
        )))
    }
}

impl Iterator for Reader {
    type Item = std::result::Result<Record, LineError>;
    fn next(&mut self) -> Option<Self::Item> {
        None
    }
}

impl super::FrameReader for Reader {
    fn bytes_read(&self) -> u64 {
        0
    }
    fn total_bytes(&self) -> Option<u64> {
        None
    }
}

pub struct Writer {}

impl Writer {
    pub fn create(path: &str) -> Result<Writer> {
        Err(Error::input(format!(
            "{path}: candump writer not written yet"
        )))
    }
}

impl super::LogWriter for Writer {
    fn write(&mut self, _rec: &Record) -> std::io::Result<()> {
        Ok(())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
    fn finish(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}
