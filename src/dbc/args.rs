//! The clap flags every DBC-using command shares; add with `#[command(flatten)]`.

use super::{Database, LoadOptions};
use crate::error::Result;
use std::path::PathBuf;

/// `--dbc`, `--lenient-dbc`, `--id-mask`.
#[derive(clap::Args, Debug, Clone, Default, PartialEq, Eq)]
pub struct DbcArgs {
    /// DBC file describing the signals [default: the bundled canekf DBC, as written by
    /// `canekf simulate`]
    #[arg(long, value_name = "FILE")]
    pub dbc: Option<PathBuf>,
    /// Drop DBC lines the parser refuses (unknown sections, broken entries) with a warning
    /// each, instead of failing
    #[arg(long)]
    pub lenient_dbc: bool,
    /// Match frames to messages on `id & MASK` (J1939: 0x00FFFF00 ignores priority and
    /// source address); hex with 0x or decimal
    #[arg(long, value_name = "MASK", value_parser = parse_mask)]
    pub id_mask: Option<u32>,
}

impl DbcArgs {
    /// Load the DBC (or the bundled one), apply `--id-mask`, and print the load warnings to
    /// stderr as `canekf: warning: …`.
    pub fn load(&self) -> Result<Database> {
        let mut db = match &self.dbc {
            Some(p) => Database::load_with(
                p,
                LoadOptions {
                    lenient: self.lenient_dbc,
                },
            )?,
            None => Database::bundled(),
        };
        if let Some(m) = self.id_mask {
            db.set_id_mask(m);
        }
        for w in db.warnings() {
            eprintln!("canekf: warning: {w}");
        }
        Ok(db)
    }
}

/// Parse a mask: `0x…` hex or decimal, `_` separators allowed.
pub fn parse_mask(s: &str) -> std::result::Result<u32, String> {
    let t = s.trim();
    let r = match t.strip_prefix("0x").or_else(|| t.strip_prefix("0X")) {
        Some(h) => u32::from_str_radix(&h.replace('_', ""), 16),
        None => t.replace('_', "").parse::<u32>(),
    };
    r.map_err(|_| format!("{s:?} is not a 32-bit mask (write it as 0x00FFFF00 or in decimal)"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn masks_parse_in_hex_and_decimal() {
        assert_eq!(parse_mask("0x00FFFF00"), Ok(0x00FF_FF00));
        assert_eq!(parse_mask("255"), Ok(255));
        assert!(parse_mask("0xZZ").is_err());
        assert!(parse_mask("0x1_0000_0000").is_err());
    }
}
