//! Property tests: for random signal layouts and random payloads, encoding the decoded value
//! gives back exactly the bits the signal covers (and nothing else), and decoding an encoded
//! value gives back the value rounded to the signal's resolution.

use canekf::dbc::{Database, SignalHandle};
use canekf::frame::Frame;
use proptest::prelude::*;

#[derive(Debug, Clone)]
struct Case {
    start: u64,
    len: u64,
    motorola: bool,
    /// 0 unsigned, 1 signed, 2 float32, 3 float64
    kind: u8,
    factor: f64,
    offset: f64,
}

fn dbc(c: &Case) -> String {
    let sign = if c.kind == 0 { '+' } else { '-' };
    let bo = if c.motorola { 0 } else { 1 };
    let mut t = format!(
        "VERSION \"\"\n\nNS_ :\n\nBS_:\n\nBU_: A\n\nBO_ 291 M: 64 A\n SG_ S : {}|{}@{bo}{sign} ({},{}) [0|0] \"\" A\n\n",
        c.start, c.len, c.factor, c.offset
    );
    if c.kind >= 2 {
        t.push_str(&format!("SIG_VALTYPE_ 291 S : {};\n", c.kind - 1));
    }
    t
}

/// Layouts that fit a 64-byte payload. Integer fields with a non-trivial scale stay ≤ 32 bits
/// (beyond that `(raw·f + o − o)/f` can lose the last raw unit in f64); unscaled integers go
/// up to 53 bits, the most an f64 holds exactly; floats are unscaled.
fn case() -> impl Strategy<Value = Case> {
    let scaled = (
        1u64..=32,
        prop::sample::select(vec![0.01, 0.5, 0.1, 0.125, 2.0, 0.0625, 0.001]),
        prop::sample::select(vec![0.0, -40.0, 0.5, 1000.0, 273.15]),
    );
    let unscaled = (1u64..=53).prop_map(|l| (l, 1.0, 0.0));
    let int = (prop_oneof![scaled, unscaled], 0u8..2).prop_map(|((l, f, o), k)| (l, f, o, k));
    let float = prop_oneof![Just((32u64, 1.0, 0.0, 2u8)), Just((64u64, 1.0, 0.0, 3u8))];
    (prop_oneof![3 => int, 1 => float], 0u64..512, any::<bool>()).prop_filter_map(
        "fits in 64 bytes",
        |((len, factor, offset, kind), start, motorola)| {
            let c = Case {
                start,
                len,
                motorola,
                kind,
                factor,
                offset,
            };
            let order = if motorola {
                canekf::dbc::layout::Order::Motorola
            } else {
                canekf::dbc::layout::Order::Intel
            };
            canekf::dbc::layout::Layout::new(start, len, order, 64)
                .ok()
                .map(|_| c)
        },
    )
}

const H: SignalHandle = SignalHandle {
    message: 0,
    signal: 0,
};

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn encode_of_decode_restores_the_covered_bits(c in case(), payload in prop::collection::vec(any::<u8>(), 64)) {
        let db = Database::parse(&dbc(&c), "p.dbc").unwrap();
        let frame = Frame::fd(291, false, &payload, false);
        let bits = db.decode_bits(H, &frame).unwrap();
        // NaN payloads are not preserved through f64 arithmetic; skip them.
        let nan = match c.kind {
            2 => f32::from_bits(bits as u32).is_nan(),
            3 => f64::from_bits(bits).is_nan(),
            _ => false,
        };
        prop_assume!(!nan);
        let v = db.decode(H, &frame).unwrap();
        let enc = db.encode(0, &[(0, v)]).unwrap();
        prop_assert_eq!(db.decode_bits(H, &enc), Some(bits), "value {}", v);
        // Exactly the covered bits: clearing the field in the original leaves the encoded
        // frame's other bits zero, and the two agree inside the field.
        let l = db.signal_def(H).layout;
        let mut cover = [0u8; 64];
        l.insert(&mut cover, u64::MAX);
        for i in 0..64 {
            prop_assert_eq!(enc.payload[i] & !cover[i], 0);
            prop_assert_eq!(enc.payload[i] & cover[i], payload[i] & cover[i]);
        }
    }

    #[test]
    fn decode_of_encode_rounds_to_the_resolution(c in case(), x in -1.0e6f64..1.0e6) {
        prop_assume!(c.kind < 2);
        let db = Database::parse(&dbc(&c), "p.dbc").unwrap();
        let s = db.signal_def(H);
        let enc = db.encode(0, &[(0, x)]).unwrap();
        let v = db.decode(H, &enc).unwrap();
        // The raw range of the field, in physical units.
        let (lo, hi) = if c.kind == 1 {
            (-(2f64.powi(c.len as i32 - 1)), 2f64.powi(c.len as i32 - 1) - 1.0)
        } else {
            (0.0, 2f64.powi(c.len as i32) - 1.0)
        };
        let raw = ((x - s.offset) / s.factor).round().clamp(lo, hi);
        prop_assert_eq!(v, raw * s.factor + s.offset);
    }
}
