//! Property tests: for arbitrary frames, write then read gives the same records in both
//! formats; arbitrary bytes never panic the readers.

use canekf::frame::{Direction, Frame, FrameKind, Record};
use canekf::logfmt::lines::LineSource;
use canekf::logfmt::{LogWriter, asc, candump};
use proptest::prelude::*;
use std::io::Write;
use std::sync::{Arc, Mutex};

#[derive(Clone, Default)]
struct Shared(Arc<Mutex<Vec<u8>>>);

impl Write for Shared {
    fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
        self.0.lock().unwrap().extend_from_slice(b);
        Ok(b.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

const FD_LENGTHS: [u8; 16] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];

/// Any frame the candump format can hold.
fn any_frame() -> impl Strategy<Value = Frame> {
    (
        any::<bool>(),
        0u32..0x2000_0000,
        0u8..4,
        any::<bool>(),
        any::<bool>(),
        0usize..16,
        0u8..=8,
        proptest::option::of(9u8..=15),
        proptest::collection::vec(any::<u8>(), 64),
    )
        .prop_map(|(ext, id, kind, brs, esi, fdi, clen, dlc, bytes)| {
            let id = if ext { id } else { id & 0x7FF };
            match kind {
                0 => {
                    let len = FD_LENGTHS[fdi];
                    let mut f = Frame::fd(id, ext, &bytes[..len as usize], brs);
                    f.esi = esi;
                    f
                }
                1 => Frame {
                    kind: FrameKind::Remote,
                    len: clen,
                    raw_dlc: dlc.filter(|_| clen == 8),
                    ..Frame::classic(id, ext, &[])
                },
                2 => Frame {
                    kind: FrameKind::Error,
                    ..Frame::classic(id, true, &bytes[..clen as usize])
                },
                _ => Frame {
                    raw_dlc: dlc.filter(|_| clen == 8),
                    ..Frame::classic(id, ext, &bytes[..clen as usize])
                },
            }
        })
}

fn records(names: &'static [&'static str]) -> impl Strategy<Value = Vec<Record>> {
    proptest::collection::vec(
        (
            0u64..4_000_000_000_000_000,
            0..names.len(),
            any_frame(),
            any::<bool>(),
        ),
        1..40,
    )
    .prop_map(move |v| {
        v.into_iter()
            .map(|(us, ch, frame, tx)| Record {
                t_ns: us * 1000,
                channel: Arc::from(names[ch]),
                frame,
                dir: Some(if tx { Direction::Tx } else { Direction::Rx }),
            })
            .collect()
    })
}

fn read_back(bytes: Vec<u8>, asc_format: bool) -> Vec<Result<Record, canekf::error::LineError>> {
    let src = LineSource::from_reader("mem", std::io::Cursor::new(bytes));
    if asc_format {
        asc::Reader::new(src).collect()
    } else {
        candump::Reader::new(src).collect()
    }
}

proptest! {
    #[test]
    fn candump_write_read_is_identity(recs in records(&["can0", "vcan1", "can-fd.2"])) {
        let buf = Shared::default();
        let mut w = candump::Writer::new(Box::new(buf.clone())).with_direction(true);
        for r in &recs {
            w.write(r).unwrap();
        }
        w.finish().unwrap();
        let bytes = buf.0.lock().unwrap().clone();
        let got: Vec<Record> = read_back(bytes, false).into_iter().map(|r| r.unwrap()).collect();
        prop_assert_eq!(got, recs);
    }

    #[test]
    fn asc_write_read_is_identity(recs in records(&["1", "2", "7"])) {
        // ASC `ErrorFrame` has no class bits: every error frame reads back as a bus error.
        let recs: Vec<Record> = recs
            .into_iter()
            .map(|mut r| {
                if r.frame.kind == FrameKind::Error {
                    r.frame = Frame { kind: FrameKind::Error, ..Frame::classic(0x80, true, &[0; 8]) };
                    r.dir = Some(Direction::Rx);
                }
                r
            })
            .collect();
        let buf = Shared::default();
        let mut w = asc::Writer::new(Box::new(buf.clone()));
        for r in &recs {
            w.write(r).unwrap();
        }
        w.finish().unwrap();
        let bytes = buf.0.lock().unwrap().clone();
        let got: Vec<Record> = read_back(bytes, true)
            .into_iter()
            .map(|r| {
                let mut r = r.unwrap();
                if r.frame.kind == FrameKind::Error {
                    r.dir = Some(Direction::Rx); // `<t> <ch> ErrorFrame` has no direction
                }
                r
            })
            .collect();
        prop_assert_eq!(got, recs);
    }

    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..2000)) {
        let _ = read_back(bytes.clone(), false);
        let _ = read_back(bytes, true);
    }

    #[test]
    fn almost_valid_lines_never_panic(lines in proptest::collection::vec("[ (). 0-9A-Fa-f#Rr_xXTdD:\\[\\]'-]{0,90}", 0..30)) {
        let text = lines.join("\n").into_bytes();
        let _ = read_back(text.clone(), false);
        let _ = read_back(text, true);
        let asc_text = lines.iter().map(|l| format!("1.000 {l}")).collect::<Vec<_>>().join("\n");
        let _ = read_back(asc_text.into_bytes(), true);
        let fd_text = lines.iter().map(|l| format!("1.0 CANFD 1 Rx {l}")).collect::<Vec<_>>().join("\n");
        let _ = read_back(fd_text.into_bytes(), true);
    }
}
