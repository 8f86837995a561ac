//! Bit layouts: where a signal's raw bits sit in a payload, precomputed once per signal so that
//! extracting or inserting a field is a short loop over at most nine bytes.
//!
//! Intel (`@1`): `start` is the least significant bit, numbered `8·byte + bit` (bit 0 = LSB).
//! Motorola (`@0`): `start` is the most significant bit in the same "sawtooth" numbering; the
//! field then runs towards the LSB of the byte and on into the next bytes (the DBC convention,
//! as in cantools `utils.py`).

/// Intel (little-endian) or Motorola (big-endian).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Order {
    Intel,
    Motorola,
}

/// A compiled bit field of 1..=64 bits.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Layout {
    pub order: Order,
    /// First payload byte the field touches.
    pub first: u8,
    /// Number of bytes it touches (1..=9).
    pub nbytes: u8,
    /// Right shift that brings the field's LSB to bit 0 of the assembled bytes.
    pub shift: u8,
    /// Field length in bits (1..=64).
    pub len: u8,
    /// Mask of `len` low bits.
    pub mask: u64,
}

impl Layout {
    /// Compile a DBC field; `Err` says why the layout is impossible within `max_bytes` bytes.
    pub fn new(start: u64, len: u64, order: Order, max_bytes: usize) -> Result<Layout, String> {
        if len == 0 || len > 64 {
            return Err(format!("length {len} is outside 1..=64 bits"));
        }
        let max_bits = 8 * max_bytes as u64;
        if start >= max_bits {
            return Err(format!(
                "start bit {start} is beyond a {max_bytes}-byte payload"
            ));
        }
        let (first, last, shift) = match order {
            Order::Intel => {
                let end = start + len - 1;
                if end >= max_bits {
                    return Err(format!(
                        "bits {start}..={end} run past the end of a {max_bytes}-byte payload"
                    ));
                }
                (start / 8, end / 8, start % 8)
            }
            Order::Motorola => {
                // Big-endian linear index: 0 is the MSB of byte 0.
                let msb = 8 * (start / 8) + (7 - start % 8);
                let lsb = msb + len - 1;
                if lsb >= max_bits {
                    return Err(format!(
                        "a {len}-bit big-endian field starting at bit {start} runs past the end of a {max_bytes}-byte payload"
                    ));
                }
                (msb / 8, lsb / 8, 7 - lsb % 8)
            }
        };
        let mask = if len == 64 {
            u64::MAX
        } else {
            (1u64 << len) - 1
        };
        Ok(Layout {
            order,
            first: first as u8,
            nbytes: (last - first + 1) as u8,
            shift: shift as u8,
            len: len as u8,
            mask,
        })
    }

    /// Payload bytes needed to hold the field.
    #[inline]
    pub fn bytes_needed(&self) -> usize {
        self.first as usize + self.nbytes as usize
    }

    /// The raw field bits (zero-extended). `data` must be at least `bytes_needed()` long.
    #[inline]
    pub fn extract(&self, data: &[u8]) -> u64 {
        let bytes = &data[self.first as usize..self.bytes_needed()];
        let mut acc: u128 = 0;
        match self.order {
            Order::Intel => {
                for (i, &b) in bytes.iter().enumerate() {
                    acc |= (b as u128) << (8 * i);
                }
            }
            Order::Motorola => {
                for &b in bytes {
                    acc = (acc << 8) | b as u128;
                }
            }
        }
        ((acc >> self.shift) as u64) & self.mask
    }

    /// Write the low `len` bits of `raw` into the field, leaving all other bits alone.
    #[inline]
    pub fn insert(&self, data: &mut [u8], raw: u64) {
        let val = ((raw & self.mask) as u128) << self.shift;
        let msk = (self.mask as u128) << self.shift;
        let n = self.nbytes as usize;
        let bytes = &mut data[self.first as usize..self.bytes_needed()];
        for (i, b) in bytes.iter_mut().enumerate() {
            let sh = match self.order {
                Order::Intel => 8 * i,
                Order::Motorola => 8 * (n - 1 - i),
            };
            let bm = (msk >> sh) as u8;
            let bv = (val >> sh) as u8;
            *b = (*b & !bm) | (bv & bm);
        }
    }
}

/// Sign-extend the low `len` bits of `raw`.
#[inline]
pub fn sign_extend(raw: u64, len: u8) -> i64 {
    if len >= 64 {
        raw as i64
    } else {
        let sh = 64 - len as u32;
        ((raw << sh) as i64) >> sh
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn intel_byte_aligned_16_bit() {
        let l = Layout::new(16, 16, Order::Intel, 8).unwrap();
        let d = [0, 0, 0x34, 0x12, 0, 0, 0, 0];
        assert_eq!(l.extract(&d), 0x1234);
        assert_eq!(l.bytes_needed(), 4);
    }

    #[test]
    fn intel_odd_start_crosses_bytes() {
        // bits 3..=14: byte0 bits 3-7 are the low 5 bits, byte1 bits 0-6 the high 7 bits.
        let l = Layout::new(3, 12, Order::Intel, 8).unwrap();
        let d = [0b1010_1000, 0b0101_0101];
        // raw = (0x55 & 0x7F) << 5 | (0xA8 >> 3) = 0x55<<5 | 0x15 = 0xAA0 | 0x15 = 0xAB5
        assert_eq!(l.extract(&d), 0xAB5);
    }

    #[test]
    fn motorola_16_bit_at_7_is_big_endian_bytes_0_1() {
        // The bundled LongAccel: 7|16@0 covers byte 0 (MSB) and byte 1.
        let l = Layout::new(7, 16, Order::Motorola, 8).unwrap();
        assert_eq!(l.extract(&[0x12, 0x34]), 0x1234);
        assert_eq!(l.bytes_needed(), 2);
    }

    #[test]
    fn motorola_sawtooth_mid_byte() {
        // 12|8@0: MSB is bit 4 of byte 1, the field runs through bit 0 of byte 1 and then
        // bits 7..5 of byte 2.  byte1 = 0b000_1_0110 -> top 5 bits of the field = 10110;
        // byte2 = 0b101_00000 -> low 3 bits = 101.  raw = 0b10110_101 = 0xB5.
        let l = Layout::new(12, 8, Order::Motorola, 8).unwrap();
        let d = [0x00, 0b0001_0110, 0b1010_0000];
        assert_eq!(l.extract(&d), 0xB5);
    }

    #[test]
    fn sixty_four_bits_both_orders() {
        let d = [1, 2, 3, 4, 5, 6, 7, 8];
        let i = Layout::new(0, 64, Order::Intel, 8).unwrap();
        assert_eq!(i.extract(&d), 0x0807060504030201);
        let m = Layout::new(7, 64, Order::Motorola, 8).unwrap();
        assert_eq!(m.extract(&d), 0x0102030405060708);
    }

    #[test]
    fn unaligned_64_bits_touch_nine_bytes() {
        let l = Layout::new(4, 64, Order::Intel, 16).unwrap();
        assert_eq!(l.nbytes, 9);
        let mut d = [0u8; 16];
        l.insert(&mut d, 0xFEDC_BA98_7654_3210);
        assert_eq!(l.extract(&d), 0xFEDC_BA98_7654_3210);
        assert_eq!(d[0], 0x00);
        assert_eq!(d[8] & 0xF0, 0x00);
    }

    #[test]
    fn insert_leaves_other_bits() {
        let l = Layout::new(12, 8, Order::Motorola, 8).unwrap();
        let mut d = [0xFF; 8];
        l.insert(&mut d, 0);
        assert_eq!(
            d,
            [0xFF, 0b1110_0000, 0b0001_1111, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF]
        );
    }

    #[test]
    fn out_of_range_layouts_are_refused() {
        assert!(Layout::new(60, 8, Order::Intel, 8).is_err());
        assert!(Layout::new(0, 0, Order::Intel, 8).is_err());
        assert!(Layout::new(0, 65, Order::Intel, 16).is_err());
        // 7|16@0 needs 2 bytes; 63|16@0 would start at byte 7 and need byte 8.
        assert!(Layout::new(63, 16, Order::Motorola, 8).is_err());
        assert!(Layout::new(63, 8, Order::Motorola, 8).is_ok());
    }

    #[test]
    fn sign_extension() {
        assert_eq!(sign_extend(0xFFF, 12), -1);
        assert_eq!(sign_extend(0x800, 12), -2048);
        assert_eq!(sign_extend(0x7FF, 12), 2047);
        assert_eq!(sign_extend(u64::MAX, 64), -1);
        assert_eq!(sign_extend(1, 1), -1);
    }
}
