//! The frame type every stage shares: what a log line, a socket read or the
//! simulator produces, and what the decoder and the log writers consume.

use std::sync::Arc;

/// Largest CAN FD payload.
pub const MAX_DATA: usize = 64;

/// Data, remote (RTR) or error frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum FrameKind {
    #[default]
    Data,
    Remote,
    /// An error frame; `id` holds the CAN_ERR_* class bits (without CAN_ERR_FLAG).
    Error,
}

/// Direction of a frame as recorded by the logger (candump ` R`/` T`, ASC `Rx`/`Tx`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Direction {
    Rx,
    Tx,
}

/// One CAN or CAN FD frame. `Copy`, no heap: the payload lives inline.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct Frame {
    /// 11-bit or 29-bit identifier (no flag bits).
    pub id: u32,
    /// The id is a 29-bit extended id. Decided by how it was written, not by its value.
    pub extended: bool,
    pub kind: FrameKind,
    /// CAN FD frame (FDF).
    pub fd: bool,
    /// CAN FD bit-rate switch.
    pub brs: bool,
    /// CAN FD error-state indicator.
    pub esi: bool,
    /// Payload length in bytes (for a remote frame: the requested length).
    pub len: u8,
    /// Raw DLC of a classic frame when it is 9..=15 (candump `_<dlc>`), else `None`.
    pub raw_dlc: Option<u8>,
    pub payload: [u8; MAX_DATA],
}

impl Default for Frame {
    fn default() -> Self {
        Frame {
            id: 0,
            extended: false,
            kind: FrameKind::Data,
            fd: false,
            brs: false,
            esi: false,
            len: 0,
            raw_dlc: None,
            payload: [0; MAX_DATA],
        }
    }
}

impl Frame {
    /// A classic data frame. `data` longer than 8 bytes is truncated.
    pub fn classic(id: u32, extended: bool, data: &[u8]) -> Self {
        let n = data.len().min(8);
        let mut f = Frame {
            id,
            extended,
            len: n as u8,
            ..Frame::default()
        };
        f.payload[..n].copy_from_slice(&data[..n]);
        f
    }

    /// A CAN FD data frame. `data` longer than 64 bytes is truncated.
    pub fn fd(id: u32, extended: bool, data: &[u8], brs: bool) -> Self {
        let n = data.len().min(MAX_DATA);
        let mut f = Frame {
            id,
            extended,
            fd: true,
            brs,
            len: n as u8,
            ..Frame::default()
        };
        f.payload[..n].copy_from_slice(&data[..n]);
        f
    }

    /// The payload bytes (empty for remote frames).
    pub fn data(&self) -> &[u8] {
        if self.kind == FrameKind::Remote {
            &[]
        } else {
            &self.payload[..self.len as usize]
        }
    }
}

impl std::fmt::Debug for Frame {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "Frame({:0w$X}{} {:?}{}{}{} len={} dlc={:?} [",
            self.id,
            if self.extended { "x" } else { "" },
            self.kind,
            if self.fd { " FD" } else { "" },
            if self.brs { " BRS" } else { "" },
            if self.esi { " ESI" } else { "" },
            self.len,
            self.raw_dlc,
            w = if self.extended { 8 } else { 3 }
        )?;
        for (i, b) in self.data().iter().enumerate() {
            if i > 0 {
                write!(f, " ")?;
            }
            write!(f, "{b:02X}")?;
        }
        write!(f, "])")
    }
}

/// A timestamped frame on a named bus: one log line, one socket read.
#[derive(Clone, Debug, PartialEq)]
pub struct Record {
    /// Timestamp in nanoseconds (candump: since the Unix epoch; ASC: since the start of the log,
    /// plus the header date where the reader knows it).
    pub t_ns: u64,
    /// Interface (candump `can0`) or channel (ASC `1`), as text.
    pub channel: Arc<str>,
    pub frame: Frame,
    pub dir: Option<Direction>,
}

impl Record {
    /// Timestamp in seconds.
    pub fn t(&self) -> f64 {
        self.t_ns as f64 * 1e-9
    }
}
