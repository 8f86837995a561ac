//! Codec-only timing for bench/decode_throughput.sh: frames already in memory, no log parsing,
//! no output. Prints `all_ns_per_frame=… three_ns_per_frame=… frames=…`.
//!
//! usage: cargo run --release --example dbc_codec_bench -- BENCH.dbc BENCH.log MSG.SIG…

use canekf::dbc::Database;
use canekf::frame::Frame;
use std::hint::black_box;
use std::time::Instant;

fn parse(line: &str) -> Option<Frame> {
    let (_, rest) = line.split_once(") ")?;
    let (_, frame) = rest.split_once(' ')?;
    let (id, hex) = frame.split_once('#')?;
    let data: Vec<u8> = (0..hex.len() / 2)
        .map(|i| u8::from_str_radix(&hex[2 * i..2 * i + 2], 16))
        .collect::<Result<_, _>>()
        .ok()?;
    Some(Frame::classic(
        u32::from_str_radix(id, 16).ok()?,
        id.len() > 3,
        &data,
    ))
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [dbc, log, sigs @ ..] = args.as_slice() else {
        return Err("usage: dbc_codec_bench BENCH.dbc BENCH.log MSG.SIG...".into());
    };
    let db = Database::load(std::path::Path::new(dbc))?;
    let frames: Vec<Frame> = std::fs::read_to_string(log)?
        .lines()
        .filter_map(parse)
        .collect();
    let handles = sigs
        .iter()
        .map(|s| db.signal(s))
        .collect::<Result<Vec<_>, _>>()?;
    let best = |f: &dyn Fn() -> f64| {
        (0..5)
            .map(|_| {
                let t = Instant::now();
                black_box(f());
                t.elapsed().as_secs_f64()
            })
            .fold(f64::INFINITY, f64::min)
    };
    let all = best(&|| {
        let mut sum = 0.0;
        for f in &frames {
            if let Some(mi) = db.message_for(f) {
                db.decode_all(mi, f, |_, v| sum += v);
            }
        }
        sum
    });
    let three = best(&|| {
        let mut sum = 0.0;
        for f in &frames {
            if let Some(mi) = db.message_for(f) {
                for h in handles.iter().filter(|h| h.message == mi) {
                    if let Some(v) = db.decode(*h, f) {
                        sum += v;
                    }
                }
            }
        }
        sum
    });
    let n = frames.len() as f64;
    println!(
        "all_ns_per_frame={:.1} three_ns_per_frame={:.1} frames={}",
        all / n * 1e9,
        three / n * 1e9,
        frames.len()
    );
    Ok(())
}
