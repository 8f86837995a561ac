//! DBC loading and the signal codec. [`load`](Database::load) is the only place that sees
//! can-dbc types (in `load.rs`); each message is compiled once into a [`Message`] whose
//! [`Signal`]s carry precomputed bit layouts ([`layout::Layout`]), scale, offset, value table
//! and multiplexer condition, so that decoding a signal from a frame costs a few nanoseconds.
//!
//! Semantics follow cantools (the reference the tests compare against): `phys = raw·factor +
//! offset` computed in `f64` without fused multiply-add; Intel and Motorola (DBC sawtooth)
//! byte orders; two's-complement signed fields; IEEE float/double via `SIG_VALTYPE_`; simple
//! (`M`/`mN`) and extended (`SG_MUL_VAL_`) multiplexing; extended ids by the DBC bit-31
//! convention; payloads up to 64 bytes (CAN FD).

mod args;
pub mod layout;
mod load;
pub mod units;

use crate::error::{Error, Result};
use crate::frame::{Frame, MAX_DATA};
use layout::{Layout, sign_extend};
use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};
use std::path::Path;

pub use args::{DbcArgs, parse_mask};

/// The bundled DBC (`dbc/canekf.dbc`), compiled into the binary.
pub const BUNDLED_DBC: &str = include_str!("../../dbc/canekf.dbc");

/// A signal of a message of a [`Database`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct SignalHandle {
    pub message: usize,
    pub signal: usize,
}

/// How the raw bits of a signal are interpreted.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ValueKind {
    Unsigned,
    Signed,
    /// IEEE 754 single (`SIG_VALTYPE_ … : 1`), 32 bits.
    Float32,
    /// IEEE 754 double (`SIG_VALTYPE_ … : 2`), 64 bits.
    Float64,
}

/// When a multiplexed signal is present: its multiplexor (a signal of the same message) has a
/// raw value inside one of `ranges` (inclusive), and the multiplexor is itself present.
#[derive(Clone, Debug, PartialEq)]
pub struct MuxCondition {
    pub multiplexor: usize,
    pub ranges: Vec<(u64, u64)>,
}

/// A compiled signal.
#[derive(Clone, Debug, PartialEq)]
pub struct Signal {
    pub name: String,
    pub layout: Layout,
    pub kind: ValueKind,
    pub factor: f64,
    pub offset: f64,
    /// `[min|max]` from the DBC; `None` when both are 0 (cantools: "no limits").
    pub min: Option<f64>,
    pub max: Option<f64>,
    pub unit: String,
    /// `VAL_` value table: raw value → text, sorted by raw value.
    pub choices: Vec<(i64, String)>,
    /// `None` for a signal that is always present.
    pub mux: Option<MuxCondition>,
    /// The signal is a multiplexor (`M` or `mNM`).
    pub is_multiplexor: bool,
}

impl Signal {
    /// The raw integer value (sign-extended for signed signals; the bit pattern for floats).
    /// `data` must be at least `layout.bytes_needed()` long.
    #[inline]
    fn raw_bits(&self, data: &[u8]) -> u64 {
        self.layout.extract(data)
    }

    /// Physical value from raw bits.
    #[inline]
    pub fn scale(&self, bits: u64) -> f64 {
        let raw = match self.kind {
            ValueKind::Unsigned => bits as f64,
            ValueKind::Signed => sign_extend(bits, self.layout.len) as f64,
            ValueKind::Float32 => f32::from_bits(bits as u32) as f64,
            ValueKind::Float64 => f64::from_bits(bits),
        };
        raw * self.factor + self.offset
    }

    /// The raw value as an integer for value-table lookup (`None` for float signals).
    #[inline]
    pub fn raw_int(&self, bits: u64) -> Option<i64> {
        match self.kind {
            ValueKind::Unsigned => Some(bits as i64),
            ValueKind::Signed => Some(sign_extend(bits, self.layout.len)),
            ValueKind::Float32 | ValueKind::Float64 => None,
        }
    }

    /// Raw bits for a physical value: rounded to the resolution, clamped to the raw range.
    pub fn unscale(&self, value: f64) -> u64 {
        let len = self.layout.len as u32;
        match self.kind {
            ValueKind::Float32 => (((value - self.offset) / self.factor) as f32).to_bits() as u64,
            ValueKind::Float64 => ((value - self.offset) / self.factor).to_bits(),
            ValueKind::Unsigned | ValueKind::Signed => {
                let r = ((value - self.offset) / self.factor).round();
                // `as i128` saturates and maps NaN to 0.
                let r = r as i128;
                let (lo, hi) = if self.kind == ValueKind::Signed {
                    (-(1i128 << (len - 1)), (1i128 << (len - 1)) - 1)
                } else {
                    (0, (1i128 << len) - 1)
                };
                (r.clamp(lo, hi) as u64) & self.layout.mask
            }
        }
    }

    /// The value-table text of a raw value, if any.
    pub fn choice(&self, raw: i64) -> Option<&str> {
        self.choices
            .binary_search_by_key(&raw, |c| c.0)
            .ok()
            .map(|i| self.choices[i].1.as_str())
    }
}

/// A compiled message.
#[derive(Clone, Debug, PartialEq)]
pub struct Message {
    pub name: String,
    /// 11- or 29-bit id, without the DBC bit-31 flag.
    pub id: u32,
    pub extended: bool,
    /// Declared payload length in bytes (`BO_ … : <size>`), up to 64.
    pub size: usize,
    /// CAN FD (`VFrameFormat` ending in `CAN_FD`, or a size above 8).
    pub fd: bool,
    pub signals: Vec<Signal>,
}

/// A loaded DBC, compiled for decoding and encoding.
#[derive(Clone, Debug)]
pub struct Database {
    messages: Vec<Message>,
    /// Standard ids (masked) → message index + 1 (0 = none).
    std_index: Vec<u32>,
    /// Extended ids (masked) → message index.
    ext_index: HashMap<u32, usize, BuildHasherDefault<IdHasher>>,
    id_mask: u32,
    /// Load warnings, then the id-collision warnings of the current index.
    warnings: Vec<String>,
    /// How many of `warnings` come from loading (the rest are rebuilt by `reindex`).
    load_warnings: usize,
}

/// A multiplicative hash for CAN ids: they are not attacker-chosen keys, and SipHash would cost
/// more than the rest of a lookup.
#[derive(Default, Clone, Copy, Debug)]
struct IdHasher(u64);

impl Hasher for IdHasher {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0.rotate_left(8) ^ b as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        }
    }
    fn write_u32(&mut self, i: u32) {
        self.0 = (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    }
}

/// Options for [`Database::load_with`] / [`Database::parse_with`].
#[derive(Clone, Copy, Debug, Default)]
pub struct LoadOptions {
    /// Drop lines the strict parser refuses (with a warning each) instead of failing.
    pub lenient: bool,
}

impl Database {
    /// Load a DBC file (UTF-8 or cp1252).
    pub fn load(path: &Path) -> Result<Database> {
        Self::load_with(path, LoadOptions::default())
    }

    /// Load a DBC file with options. Warnings (dropped lines, ignored entries) are in
    /// [`warnings`](Database::warnings).
    pub fn load_with(path: &Path, opts: LoadOptions) -> Result<Database> {
        let bytes = std::fs::read(path)
            .map_err(|e| Error::io(format!("reading DBC {}", path.display()), e))?;
        let text = match std::str::from_utf8(&bytes) {
            Ok(t) => std::borrow::Cow::Borrowed(t),
            Err(_) => can_dbc::decode_cp1252(&bytes).ok_or_else(|| {
                Error::input(format!(
                    "{}: DBC is neither UTF-8 nor cp1252 text",
                    path.display()
                ))
            })?,
        };
        Self::parse_with(&text, &path.display().to_string(), opts)
    }

    /// Parse DBC text; `name` is used in error messages.
    pub fn parse(text: &str, name: &str) -> Result<Database> {
        Self::parse_with(text, name, LoadOptions::default())
    }

    /// Parse DBC text with options.
    pub fn parse_with(text: &str, name: &str, opts: LoadOptions) -> Result<Database> {
        let (messages, warnings) = load::compile(text, name, opts.lenient)?;
        let mut db = Database {
            messages,
            std_index: Vec::new(),
            ext_index: HashMap::default(),
            id_mask: u32::MAX,
            load_warnings: warnings.len(),
            warnings,
        };
        db.reindex();
        Ok(db)
    }

    /// The bundled DBC.
    pub fn bundled() -> Database {
        Self::parse(BUNDLED_DBC, "dbc/canekf.dbc").expect("the bundled DBC is valid")
    }

    /// Warnings from loading (dropped lines, ignored entries, messages shadowed by `--id-mask`).
    pub fn warnings(&self) -> &[String] {
        &self.warnings
    }

    /// All messages, in DBC order.
    pub fn messages(&self) -> &[Message] {
        &self.messages
    }

    /// One message.
    pub fn message(&self, index: usize) -> &Message {
        &self.messages[index]
    }

    /// One signal.
    pub fn signal_def(&self, h: SignalHandle) -> &Signal {
        &self.messages[h.message].signals[h.signal]
    }

    /// The index of the message called `name`.
    pub fn message_by_name(&self, name: &str) -> Option<usize> {
        self.messages.iter().position(|m| m.name == name)
    }

    /// Match frames on `id & mask` (J1939-style, e.g. `0x00FFFF00` ignores priority and source
    /// address). When two messages collide under the mask the first wins and a warning is kept.
    pub fn set_id_mask(&mut self, mask: u32) {
        self.id_mask = mask;
        self.reindex();
    }

    fn reindex(&mut self) {
        self.warnings.truncate(self.load_warnings);
        self.std_index = vec![0; 0x800];
        self.ext_index.clear();
        let mask = self.id_mask;
        for (i, m) in self.messages.iter().enumerate() {
            let key = m.id & mask;
            let prev = if m.extended {
                match self.ext_index.get(&key) {
                    Some(&p) => Some(p),
                    None => {
                        self.ext_index.insert(key, i);
                        None
                    }
                }
            } else {
                let slot = &mut self.std_index[(key & 0x7FF) as usize];
                if *slot == 0 {
                    *slot = i as u32 + 1;
                    None
                } else {
                    Some(*slot as usize - 1)
                }
            };
            if let Some(p) = prev {
                self.warnings.push(format!(
                    "message {} (id 0x{:X}) has the same id as {} under mask 0x{:X}; frames go to {}",
                    m.name, m.id, self.messages[p].name, mask, self.messages[p].name
                ));
            }
        }
    }

    /// Find `MSG.SIG` (or a bare `SIG` when unique).
    pub fn signal(&self, spec: &str) -> Result<SignalHandle> {
        if let Some((msg, sig)) = spec.split_once('.') {
            let Some(mi) = self.message_by_name(msg) else {
                return Err(Error::input(format!(
                    "no message {msg} in the DBC (signal spec {spec})"
                )));
            };
            match self.messages[mi].signals.iter().position(|s| s.name == sig) {
                Some(si) => Ok(SignalHandle {
                    message: mi,
                    signal: si,
                }),
                None => {
                    let names: Vec<&str> = self.messages[mi]
                        .signals
                        .iter()
                        .map(|s| s.name.as_str())
                        .collect();
                    Err(Error::input(format!(
                        "message {msg} has no signal {sig} (it has: {})",
                        names.join(", ")
                    )))
                }
            }
        } else {
            let found: Vec<SignalHandle> = self
                .messages
                .iter()
                .enumerate()
                .flat_map(|(mi, m)| {
                    m.signals
                        .iter()
                        .enumerate()
                        .filter(|(_, s)| s.name == spec)
                        .map(move |(si, _)| SignalHandle {
                            message: mi,
                            signal: si,
                        })
                })
                .collect();
            match found.as_slice() {
                [h] => Ok(*h),
                [] => Err(Error::input(format!("no signal {spec} in the DBC"))),
                many => Err(Error::input(format!(
                    "signal {spec} is ambiguous: write one of {}",
                    many.iter()
                        .map(|h| format!("{}.{spec}", self.messages[h.message].name))
                        .collect::<Vec<_>>()
                        .join(", ")
                ))),
            }
        }
    }

    /// The message index a frame belongs to (id and standard/extended must both match).
    #[inline]
    pub fn message_for(&self, frame: &Frame) -> Option<usize> {
        let key = frame.id & self.id_mask;
        if frame.extended {
            self.ext_index.get(&key).copied()
        } else if key < 0x800 {
            match self.std_index[key as usize] {
                0 => None,
                i => Some(i as usize - 1),
            }
        } else {
            None
        }
    }

    /// Raw bits of a signal in a frame of its message, or `None` when the frame is too short or
    /// the signal's multiplexer value does not match.
    #[inline]
    pub fn decode_bits(&self, h: SignalHandle, frame: &Frame) -> Option<u64> {
        let m = &self.messages[h.message];
        let data = frame.data();
        self.bits_in(m, h.signal, data, 0)
    }

    fn bits_in(&self, m: &Message, si: usize, data: &[u8], depth: u8) -> Option<u64> {
        let s = &m.signals[si];
        if data.len() < s.layout.bytes_needed() {
            return None;
        }
        if let Some(c) = &s.mux {
            // Cycles are refused at load time; depth is a second guard.
            if depth > 16 {
                return None;
            }
            let sel = self.bits_in(m, c.multiplexor, data, depth + 1)?;
            if !c.ranges.iter().any(|&(lo, hi)| lo <= sel && sel <= hi) {
                return None;
            }
        }
        Some(s.raw_bits(data))
    }

    /// Physical value (raw·factor + offset, in the DBC's unit) of a signal in a frame of its
    /// message. `None` when the frame is too short or the signal's multiplexer value does not
    /// match. The frame is not checked against the message id: match it with
    /// [`message_for`](Database::message_for) first.
    #[inline]
    pub fn decode(&self, h: SignalHandle, frame: &Frame) -> Option<f64> {
        let bits = self.decode_bits(h, frame)?;
        Some(self.messages[h.message].signals[h.signal].scale(bits))
    }

    /// The value-table text of a signal in a frame, when it has one for the raw value.
    pub fn decode_choice(&self, h: SignalHandle, frame: &Frame) -> Option<&str> {
        let bits = self.decode_bits(h, frame)?;
        let s = self.signal_def(h);
        s.choice(s.raw_int(bits)?)
    }

    /// Call `f(signal_index, value)` for every signal of message `message` present in `frame`.
    pub fn decode_all(&self, message: usize, frame: &Frame, mut f: impl FnMut(usize, f64)) {
        let m = &self.messages[message];
        let data = frame.data();
        for (si, s) in m.signals.iter().enumerate() {
            if let Some(bits) = self.bits_in(m, si, data, 0) {
                f(si, s.scale(bits));
            }
        }
    }

    /// The DBC unit string of a signal.
    pub fn unit(&self, h: SignalHandle) -> &str {
        &self.messages[h.message].signals[h.signal].unit
    }

    /// The conversion of a signal's values to the estimator's SI unit for `q`, from
    /// `unit_override` when given (the `--wheel-speed-unit`-style flag), else from the DBC unit.
    /// The error names the signal, the unit and the flag that overrides it.
    pub fn si_conversion(
        &self,
        h: SignalHandle,
        q: units::Quantity,
        wheel_radius_m: f64,
        unit_override: Option<&str>,
    ) -> Result<units::Conversion> {
        let unit = unit_override.unwrap_or(self.unit(h));
        units::to_si(unit, q, wheel_radius_m).map_err(|e| {
            Error::input(format!(
                "signal {}.{}: {e}",
                self.messages[h.message].name,
                self.signal_def(h).name
            ))
        })
    }

    /// Encode physical values into a frame of message `message` (other bits zero). Values are
    /// rounded to the signal's resolution and clamped to its raw range. The frame has the
    /// message's id, id type and declared length (an FD frame when the message is CAN FD).
    pub fn encode(&self, message: usize, values: &[(usize, f64)]) -> Result<Frame> {
        let m = self
            .messages
            .get(message)
            .ok_or_else(|| Error::other(format!("no message with index {message}")))?;
        let mut payload = [0u8; MAX_DATA];
        for &(si, v) in values {
            let s = m.signals.get(si).ok_or_else(|| {
                Error::other(format!("message {} has no signal index {si}", m.name))
            })?;
            s.layout.insert(&mut payload, s.unscale(v));
        }
        let data = &payload[..m.size];
        Ok(if m.fd {
            Frame::fd(m.id, m.extended, data, false)
        } else {
            Frame::classic(m.id, m.extended, data)
        })
    }

    /// Write raw bits of signals into an existing frame's payload (the exact inverse of
    /// [`decode_bits`](Database::decode_bits)).
    pub fn encode_bits(&self, message: usize, frame: &mut Frame, bits: &[(usize, u64)]) {
        let m = &self.messages[message];
        for &(si, b) in bits {
            m.signals[si].layout.insert(&mut frame.payload, b);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DBC: &str = r#"VERSION ""

NS_ :

BS_:

BU_: A B

BO_ 100 Intel: 8 A
 SG_ U16 : 0|16@1+ (0.01,0) [0|655.35] "rad/s" B
 SG_ S12 : 20|12@1- (0.5,-10) [0|0] "bar" B
 SG_ Bit : 63|1@1+ (1,0) [0|1] "" B

BO_ 200 Moto: 8 A
 SG_ M16 : 7|16@0+ (1,0) [0|65535] "" B
 SG_ MS10 : 21|10@0- (0.25,1) [0|0] "km/h" B
 SG_ Gear : 39|3@0+ (1,0) [0|7] "" B

BO_ 2147484160 Ext: 8 A
 SG_ F32 : 0|32@1- (1,0) [0|0] "" B
 SG_ Sel M : 32|8@1+ (1,0) [0|0] "" B
 SG_ A m1 : 40|8@1+ (1,0) [0|0] "" B
 SG_ B m2 : 40|16@1+ (2,0) [0|0] "" B

SIG_VALTYPE_ 2147484160 F32 : 1;
VAL_ 200 Gear 0 "P" 1 "R" 2 "N" 3 "D" ;
"#;

    fn db() -> Database {
        Database::parse(DBC, "t.dbc").unwrap()
    }

    fn h(db: &Database, s: &str) -> SignalHandle {
        db.signal(s).unwrap()
    }

    #[test]
    fn intel_unsigned_and_signed_hand_vectors() {
        let db = db();
        // U16 = 0x1234 = 4660 -> 46.60 rad/s
        // S12 at bits 20..31: raw 0xF9C = -100 -> -100*0.5 - 10 = -60
        // byte2 bits 4..7 = low nibble of raw (0xC), byte3 = 0xF9
        let f = Frame::classic(100, false, &[0x34, 0x12, 0xC0, 0xF9, 0, 0, 0, 0x80]);
        assert_eq!(db.message_for(&f), Some(0));
        assert_eq!(db.decode(h(&db, "Intel.U16"), &f), Some(4660.0 * 0.01));
        assert_eq!(db.decode(h(&db, "S12"), &f), Some(-60.0));
        assert_eq!(db.decode(h(&db, "Bit"), &f), Some(1.0));
    }

    #[test]
    fn motorola_hand_vectors() {
        let db = db();
        // M16 7|16@0: bytes 0,1 big-endian = 0xABCD.
        // MS10 21|10@0: MSB at byte 2 bit 5; bits byte2[5..0] (6 bits) then byte3[7..4] (4 bits).
        //   raw = 0b10_0000_0001 (-511 as 10-bit signed) -> byte2 = 0b0010_0000, byte3 = 0b0001_0000
        //   phys = -511*0.25 + 1 = -126.75
        // Gear 39|3@0: byte 4 bits 7..5 = 0b011 -> 3 "D"
        let f = Frame::classic(200, false, &[0xAB, 0xCD, 0x20, 0x10, 0x60, 0, 0, 0]);
        assert_eq!(db.decode(h(&db, "M16"), &f), Some(43981.0));
        assert_eq!(db.decode(h(&db, "MS10"), &f), Some(-126.75));
        assert_eq!(db.decode(h(&db, "Gear"), &f), Some(3.0));
        assert_eq!(db.decode_choice(h(&db, "Gear"), &f), Some("D"));
    }

    #[test]
    fn extended_id_float_and_mux() {
        let db = db();
        let m = db.message_by_name("Ext").unwrap();
        assert!(db.messages()[m].extended);
        assert_eq!(db.messages()[m].id, 512);
        let mut data = [0u8; 8];
        data[..4].copy_from_slice(&1.5f32.to_le_bytes());
        data[4] = 2; // Sel = 2 -> B present, A absent
        data[5] = 0x10;
        data[6] = 0x01;
        let f = Frame::classic(512, true, &data);
        assert_eq!(db.message_for(&f), Some(m));
        // Same id as a standard frame is a different message (none here).
        assert_eq!(db.message_for(&Frame::classic(512, false, &data)), None);
        assert_eq!(db.decode(h(&db, "F32"), &f), Some(1.5));
        assert_eq!(db.decode(h(&db, "Ext.A"), &f), None);
        assert_eq!(db.decode(h(&db, "Ext.B"), &f), Some(2.0 * 0x0110 as f64));
    }

    #[test]
    fn short_frame_decodes_only_covered_signals() {
        let db = db();
        let f = Frame::classic(100, false, &[0x34, 0x12]);
        assert_eq!(db.decode(h(&db, "U16"), &f), Some(46.6));
        assert_eq!(db.decode(h(&db, "S12"), &f), None);
    }

    #[test]
    fn encode_then_decode_round_trips() {
        let db = db();
        let m = db.message_by_name("Moto").unwrap();
        let hs = ["M16", "MS10", "Gear"].map(|s| h(&db, s));
        let f = db
            .encode(
                m,
                &[
                    (hs[0].signal, 43981.0),
                    (hs[1].signal, -126.75),
                    (hs[2].signal, 3.0),
                ],
            )
            .unwrap();
        assert_eq!(f.data(), &[0xAB, 0xCD, 0x20, 0x10, 0x60, 0, 0, 0]);
        // Out of range values clamp to the raw range.
        let f = db.encode(m, &[(hs[2].signal, 99.0)]).unwrap();
        assert_eq!(db.decode(hs[2], &f), Some(7.0));
    }

    #[test]
    fn id_collisions_warn_once_per_index() {
        let text =
            "VERSION \"\"\nNS_ :\nBS_:\nBU_:\nBO_ 2364540158 A: 8 X\nBO_ 2364540160 B: 8 X\n";
        let mut db = Database::parse(text, "c.dbc").unwrap();
        assert!(db.warnings().is_empty());
        // 0x0CF004FE and 0x0CF00500 are equal under 0x00FF0000 (both 0xF0 there).
        db.set_id_mask(0x00FF0000);
        assert_eq!(db.warnings().len(), 1, "{:?}", db.warnings());
        db.set_id_mask(0x00FF0000);
        assert_eq!(db.warnings().len(), 1, "{:?}", db.warnings());
        db.set_id_mask(u32::MAX);
        assert!(db.warnings().is_empty());
    }

    #[test]
    fn signal_lookup_errors_are_helpful() {
        let db = db();
        let e = db.signal("Intel.Nope").unwrap_err().to_string();
        assert!(e.contains("U16"), "{e}");
        assert!(db.signal("Nope.U16").is_err());
        assert!(db.signal("Missing").is_err());
    }

    #[test]
    fn id_mask_matches_j1939_style() {
        let text = r#"VERSION ""
NS_ :
BS_:
BU_:
BO_ 2364540158 EEC1: 8 Vector__XXX
 SG_ Rpm : 24|16@1+ (0.125,0) [0|8031.875] "rpm" Vector__XXX
"#;
        let mut db = Database::parse(text, "j.dbc").unwrap();
        // 0x0CF004FE; the same PGN from source address 0x00 does not match without a mask.
        let f = Frame::classic(0x0CF00400, true, &[0, 0, 0, 0x40, 0x1F, 0, 0, 0]);
        assert_eq!(db.message_for(&f), None);
        db.set_id_mask(0x00FFFF00);
        assert_eq!(db.message_for(&f), Some(0));
        assert!(db.warnings().is_empty(), "{:?}", db.warnings());
        assert_eq!(db.decode(db.signal("Rpm").unwrap(), &f), Some(1000.0));
    }

    #[test]
    fn bundled_dbc_loads_with_the_expected_signals() {
        let db = Database::bundled();
        for (s, u) in [
            ("WheelSpeeds.WheelSpeed_FL", "rad/s"),
            ("WheelSpeeds.WheelSpeed_FR", "rad/s"),
            ("WheelSpeeds.WheelSpeed_RL", "rad/s"),
            ("WheelSpeeds.WheelSpeed_RR", "rad/s"),
            ("Brake.BrakePressure", "bar"),
            ("Brake.BrakeTorque", "N.m"),
            ("VehicleSpeed.VehicleSpeed", "m/s"),
            ("LongAccel.LongAccel", "m/s^2"),
        ] {
            let h = db.signal(s).unwrap();
            assert_eq!(db.unit(h), u, "{s}");
        }
        assert!(db.warnings().is_empty(), "{:?}", db.warnings());
    }

    #[test]
    fn si_conversion_names_signal_and_flag() {
        let db = db();
        let h = db.signal("Moto.MS10").unwrap(); // km/h
        let c = db
            .si_conversion(h, units::Quantity::WheelSpeed, 0.3, None)
            .unwrap();
        assert!((c.apply(36.0) - 10.0 / 0.3).abs() < 1e-12);
        let e = db
            .si_conversion(
                db.signal("M16").unwrap(),
                units::Quantity::Pressure,
                0.3,
                None,
            )
            .unwrap_err()
            .to_string();
        assert!(e.contains("Moto.M16") && e.contains("--brake-unit"), "{e}");
        let c = db
            .si_conversion(
                db.signal("M16").unwrap(),
                units::Quantity::Pressure,
                0.3,
                Some("kPa"),
            )
            .unwrap();
        assert_eq!(c.factor, 0.01);
    }

    #[test]
    fn cp1252_dbc_files_load() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("cp.dbc");
        // "°C" in cp1252 is 0xB0 0x43, which is not valid UTF-8.
        let mut bytes = b"VERSION \"\"\n\nNS_ :\n\nBS_:\n\nBU_: A\n\nBO_ 1 T: 1 A\n SG_ Temp : 0|8@1+ (1,-40) [0|0] \"".to_vec();
        bytes.extend_from_slice(&[0xB0, b'C']);
        bytes.extend_from_slice(b"\" A\n");
        std::fs::write(&p, &bytes).unwrap();
        let db = Database::load(&p).unwrap();
        assert_eq!(db.unit(db.signal("Temp").unwrap()), "°C");
    }

    #[test]
    fn bundled_dbc_encode_decode_round_trip() {
        let db = Database::bundled();
        let la = db.signal("LongAccel.LongAccel").unwrap();
        let f = db.encode(la.message, &[(la.signal, -9.81)]).unwrap();
        // -9810 = 0xD9AE, big-endian in bytes 0..2
        assert_eq!(f.data(), &[0xD9, 0xAE]);
        assert_eq!(db.decode(la, &f), Some(-9810.0 * 0.001));
        let ws = db.signal("WheelSpeeds.WheelSpeed_RR").unwrap();
        let f = db.encode(ws.message, &[(ws.signal, 123.45)]).unwrap();
        assert_eq!(f.id, 416);
        assert_eq!(f.len, 8);
        assert_eq!(db.decode(ws, &f), Some(12345.0 * 0.01));
    }
}
