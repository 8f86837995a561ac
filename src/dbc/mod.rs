//! DBC loading and the signal codec. `load` is the only place that sees can-dbc types;
//! each message is compiled once into a [`MessageCodec`] with precomputed bit layouts.
//! PLACEHOLDER: the DBC-codec work fills this module in behind the same interface.

pub mod units;

use crate::error::{Error, Result};
use crate::frame::Frame;
use std::path::Path;

/// The bundled DBC (`dbc/canekf.dbc`), compiled into the binary.
pub const BUNDLED_DBC: &str = include_str!("../../dbc/canekf.dbc");

/// A signal of a message of a [`Database`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct SignalHandle {
    pub message: usize,
    pub signal: usize,
}

/// A loaded DBC, compiled for decoding and encoding.
pub struct Database {}

impl Database {
    /// Load a DBC file (UTF-8 or cp1252).
    pub fn load(path: &Path) -> Result<Database> {
        let _ = path;
        Err(Error::input("DBC loading is not written yet"))
    }

    /// Parse DBC text; `name` is used in error messages.
    pub fn parse(text: &str, name: &str) -> Result<Database> {
        let _ = (text, name);
        Err(Error::input("DBC loading is not written yet"))
    }

    /// The bundled DBC.
    pub fn bundled() -> Database {
        Database {}
    }

    /// Find `MSG.SIG` (or a bare `SIG` when unique).
    pub fn signal(&self, spec: &str) -> Result<SignalHandle> {
        Err(Error::input(format!("no signal {spec}")))
    }

    /// The message index a frame belongs to (id and standard/extended must both match).
    pub fn message_for(&self, frame: &Frame) -> Option<usize> {
        let _ = frame;
        None
    }

    /// Physical value (raw·factor + offset, in the DBC's unit) of a signal in a frame.
    /// `None` when the frame is too short or the signal's multiplexer value does not match.
    pub fn decode(&self, h: SignalHandle, frame: &Frame) -> Option<f64> {
        let _ = (h, frame);
        None
    }

    /// The DBC unit string of a signal.
    pub fn unit(&self, h: SignalHandle) -> &str {
        let _ = h;
        ""
    }

    /// Encode physical values into a frame of message `message` (other bits zero). Values are
    /// rounded to the signal's resolution and clamped to its raw range.
    pub fn encode(&self, message: usize, values: &[(usize, f64)]) -> Result<Frame> {
        let _ = (message, values);
        Err(Error::other("encoder not written yet"))
    }
}
