//! The track CSV: `t,omega,v,slip,mu,mass,omega_sd,v_sd,slip_sd,mu_sd,mass_sd,surface,
//! p_dry_asphalt,p_wet_asphalt,p_cobblestone,p_snow,nis,health` in SI units.

use super::TrackSink;
use crate::ekf::Estimate;
use crate::error::{Error, Result};
use crate::output::Output;

/// Column names of the track CSV, in order.
pub const COLUMNS: [&str; 18] = [
    "t",
    "omega",
    "v",
    "slip",
    "mu",
    "mass",
    "omega_sd",
    "v_sd",
    "slip_sd",
    "mu_sd",
    "mass_sd",
    "surface",
    "p_dry_asphalt",
    "p_wet_asphalt",
    "p_cobblestone",
    "p_snow",
    "nis",
    "health",
];

/// Writes the track CSV to a file or standard output (`-`).
pub struct CsvTrack {
    w: Option<csv::Writer<Output>>,
    name: String,
    /// Scratch text of one numeric field.
    buf: Vec<u8>,
    ryu: ryu::Buffer,
}

impl CsvTrack {
    /// Create the output at once, so that a bad path fails before a long run. The file is
    /// written under a temporary name and renamed into place by `finish`
    /// ([`crate::output::create`]).
    pub fn create(path: &str) -> Result<CsvTrack> {
        Self::from_output(crate::output::create(path)?, path)
    }

    /// Create a file written in place (`monitor -o`, read while it grows).
    pub fn create_streaming(path: &str) -> Result<CsvTrack> {
        Self::from_output(crate::output::create_in_place(path)?, path)
    }

    fn from_output(out: Output, path: &str) -> Result<CsvTrack> {
        let name = if path == "-" { "standard output" } else { path };
        let mut w = csv::WriterBuilder::new().from_writer(out);
        w.write_record(COLUMNS)
            .map_err(|e| Error::io(format!("writing {name}"), csv_io(e)))?;
        Ok(CsvTrack {
            w: Some(w),
            name: name.to_string(),
            buf: Vec::with_capacity(32),
            ryu: ryu::Buffer::new(),
        })
    }
}

/// The I/O error inside a csv error (what `Error::io` wants), else the csv error as one.
pub(crate) fn csv_io(e: csv::Error) -> std::io::Error {
    match e.into_kind() {
        csv::ErrorKind::Io(e) => e,
        other => std::io::Error::other(format!("{other:?}")),
    }
}

impl CsvTrack {
    /// One numeric field: the shortest text that reads back as the same f64, laid out as the
    /// std formatter's `{}` does ([`display_f64`]), empty when not finite. Formatted into a
    /// reused buffer: no allocation per row.
    fn num(&mut self, x: f64) -> csv::Result<()> {
        self.buf.clear();
        if x.is_finite() {
            display_f64(x, &mut self.ryu, &mut self.buf);
        }
        self.w
            .as_mut()
            .expect("row after finish")
            .write_field(&self.buf)
    }
}

/// Append finite `x` as `format!("{x}")` writes it (the shortest digits that read back as
/// the same f64, in positional notation: `25`, `0.1`, `-0`, `0.00000015`,
/// `100000000000000000000`), byte for byte, from ryu's digits (shortest and, among the
/// shortest, closest, as the std formatter's): ryu writes `0.001` and `12.5` as std does, and
/// `1.5e-7` or `1e16`, whose digits and decimal exponent are laid out again (checked against
/// the std formatter in the tests below).
///
/// The two differ only where two shortest candidates are equally close (a tie: ryu rounds
/// it to even, std up; `1658206780088562.25` is `…562.2` against `…562.3`). A tie needs the
/// exact value to have at most 18 significant digits. With x = m·2^q, m odd, and q < 0 it
/// has as many as m·5^(−q), at least 19 for q ≤ −26 (5^26 ≈ 1.5e18): so x with q ≥ −26
/// (integers and short binary fractions: 25, 0.5, 350) goes to the std formatter, and the
/// rest (the estimates' and σs' full 53-bit mantissas) to ryu.
pub fn display_f64(x: f64, ryu: &mut ryu::Buffer, out: &mut Vec<u8>) {
    debug_assert!(x.is_finite());
    if binary_exponent(x) >= -26 {
        use std::io::Write as _;
        let _ = write!(out, "{x}");
        return;
    }
    let s = ryu.format_finite(x).as_bytes();
    if !s.contains(&b'e') {
        // 1e-5 ≤ |x| < 1e16 and not an integer (q < 0): ryu's positional text is std's.
        out.extend_from_slice(s);
        return;
    }
    let (neg, s) = match s.split_first() {
        Some((b'-', rest)) => (true, rest),
        _ => (false, s),
    };
    let (mant, exp) = match s.iter().position(|&b| b == b'e') {
        Some(i) => (&s[..i], parse_exp(&s[i + 1..])),
        None => (s, 0),
    };
    // Digits of the mantissa without the point, and the point's position among them.
    let mut digits = [0u8; 32];
    let mut n = 0;
    let mut point = None;
    for &b in mant {
        if b == b'.' {
            point = Some(n);
        } else {
            digits[n] = b;
            n += 1;
        }
    }
    // value = 0.d₁…dₙ × 10^e
    let mut e = point.unwrap_or(n) as i32 + exp;
    let lead = digits[..n].iter().take_while(|&&d| d == b'0').count();
    if neg {
        out.push(b'-');
    }
    if lead == n {
        out.push(b'0');
        return;
    }
    e -= lead as i32;
    let mut d = &digits[lead..n];
    while let [rest @ .., b'0'] = d {
        d = rest;
    }
    if e <= 0 {
        out.extend_from_slice(b"0.");
        out.extend(std::iter::repeat_n(b'0', (-e) as usize));
        out.extend_from_slice(d);
    } else if (e as usize) < d.len() {
        let (int, frac) = d.split_at(e as usize);
        out.extend_from_slice(int);
        out.push(b'.');
        out.extend_from_slice(frac);
    } else {
        out.extend_from_slice(d);
        out.extend(std::iter::repeat_n(b'0', e as usize - d.len()));
    }
}

/// q of x = m·2^q with m odd (i32::MAX for ±0).
fn binary_exponent(x: f64) -> i32 {
    let bits = x.to_bits();
    let e = ((bits >> 52) & 0x7ff) as i32;
    let frac = bits & ((1 << 52) - 1);
    let (m, q) = if e == 0 {
        (frac, -1074)
    } else {
        (frac | 1 << 52, e - 1075)
    };
    if m == 0 {
        return i32::MAX;
    }
    q + m.trailing_zeros() as i32
}

/// ryu's exponent text (`-7`, `16`).
fn parse_exp(s: &[u8]) -> i32 {
    let (neg, digits) = match s.split_first() {
        Some((b'-', rest)) => (true, rest),
        _ => (false, s),
    };
    let v = digits
        .iter()
        .fold(0i32, |acc, &b| acc * 10 + i32::from(b - b'0'));
    if neg { -v } else { v }
}

impl TrackSink for CsvTrack {
    fn row(&mut self, e: &Estimate) -> std::io::Result<()> {
        (|| -> csv::Result<()> {
            for x in [
                e.t, e.omega, e.v, e.slip, e.mu, e.mass, e.omega_sd, e.v_sd, e.slip_sd, e.mu_sd,
                e.mass_sd,
            ] {
                self.num(x)?;
            }
            self.w
                .as_mut()
                .expect("row after finish")
                .write_field(crate::surface::class_name(e.surface))?;
            for x in [
                e.p_surface[0],
                e.p_surface[1],
                e.p_surface[2],
                e.p_surface[3],
                e.nis,
            ] {
                self.num(x)?;
            }
            let w = self.w.as_mut().expect("row after finish");
            w.write_field(if e.healthy { "ok" } else { "not-converged" })?;
            w.write_record(None::<&[u8]>)
        })()
        .map_err(csv_io)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        match &mut self.w {
            Some(w) => w.flush(),
            None => Ok(()),
        }
    }

    /// Flush; an output made by [`CsvTrack::create`] is renamed into place (once).
    fn finish(&mut self) -> std::io::Result<()> {
        let Some(w) = self.w.take() else {
            return Ok(());
        };
        w.into_inner().map_err(|e| e.into_error())?.commit()
    }

    fn name(&self) -> &str {
        &self.name
    }
}

#[cfg(test)]
mod tests {
    use super::display_f64;

    fn check(x: f64) {
        let mut out = Vec::new();
        display_f64(x, &mut ryu::Buffer::new(), &mut out);
        assert_eq!(
            String::from_utf8(out).unwrap(),
            format!("{x}"),
            "{x:e} ({:#x})",
            x.to_bits()
        );
    }

    #[test]
    fn display_f64_matches_the_std_formatter() {
        for x in [
            0.0,
            -0.0,
            1.0,
            -1.0,
            25.0,
            0.1,
            0.5,
            1e-7,
            1.5e-7,
            1e15,
            1e16,
            1.25e16,
            1e20,
            1e21,
            1e22,
            1e23,
            123456.0,
            0.001,
            0.030000000000000002,
            83.33333333333334,
            -1.4210854715202002e-16,
            5e-324,
            2.2250738585072014e-308,
            f64::MAX,
            f64::MIN,
            f64::EPSILON,
            9007199254740993.0,
            0.3,
            2.0f64.powi(60),
            2.0f64.powi(-60),
        ] {
            check(x);
        }
        // Every binade, pseudo-random mantissas (xorshift), and the track's ranges.
        let mut s = 0x9E37_79B9_7F4A_7C15u64;
        let mut next = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            s
        };
        // Ties (an exact value with a 5 just past the 17th digit) and short binary
        // fractions, around the q = −26 boundary.
        check(f64::from_bits(0x4317_9085_685d_83c9)); // 1658206780088562.25
        for q in -40..12 {
            for m in [
                1u64,
                3,
                5,
                7,
                (1 << 53) - 1,
                6_004_799_503_160_661,
                0x1_9085_685d_83c9,
            ] {
                check(m as f64 * 2f64.powi(q));
            }
        }
        for _ in 0..100_000 {
            let bits = next();
            let x = f64::from_bits(bits);
            if x.is_finite() {
                check(x);
            }
            // Values like the track's: 1e-12 .. 1e5, with short and long digit strings.
            let y = (next() >> 11) as f64 / (1u64 << 53) as f64;
            let scale = 10f64.powi((next() % 18) as i32 - 12);
            check(y * scale);
            check((y * scale * 1e4).round() / 1e4);
        }
    }
}
