//! DBCs that the strict parser refuses: the error names the file and line; `--lenient-dbc`
//! (LoadOptions { lenient: true }) drops the offending line with a warning naming it and loads
//! the rest. Files in tests/data/dbc/lenient/, one quirk each.

use canekf::dbc::{Database, LoadOptions};
use canekf::frame::Frame;
use std::path::PathBuf;

fn file(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/dbc/lenient")
        .join(name)
}

fn check(name: &str, line: usize, dropped: &str, signals: &[&str]) -> Database {
    let p = file(name);
    let e = Database::load(&p).unwrap_err().to_string();
    assert!(
        e.contains(&format!("{name}:{line}: DBC syntax error")),
        "{e}"
    );
    let db = Database::load_with(&p, LoadOptions { lenient: true }).unwrap();
    let w = db.warnings();
    assert!(
        w.iter()
            .any(|w| w.contains(&format!("{name}:{line}: dropped")) && w.contains(dropped)),
        "{w:?}"
    );
    for s in signals {
        db.signal(s).unwrap_or_else(|e| panic!("{name}: {e}"));
    }
    db
}

#[test]
fn broken_signal_line_drops_only_that_signal() {
    let db = check(
        "broken_signal_line.dbc",
        12,
        "SG_ Bad : 8|8 (1,0)",
        &["M.S", "M.T", "N.U"],
    );
    assert!(db.signal("M.Bad").is_err());
    // The rest of the message still decodes at the right bits.
    let f = Frame::classic(100, false, &[1, 2, 3, 4, 5, 6, 7, 8]);
    assert_eq!(db.decode(db.signal("M.T").unwrap(), &f), Some(3.0));
}

#[test]
fn unsupported_bu_ev_rel_attribute_is_dropped() {
    check("bu_ev_rel_attribute.dbc", 15, "BA_REL_", &["M.S"]);
}

#[test]
fn unknown_section_is_dropped_and_later_entries_kept() {
    let db = check(
        "unknown_section_after_multiline_comment.dbc",
        16,
        "XYZ_ garbage",
        &["M.S"],
    );
    // The VAL_ after the dropped line still applies.
    let f = Frame::classic(100, false, &[0]);
    assert_eq!(db.decode_choice(db.signal("M.S").unwrap(), &f), Some("a"));
    assert!(
        db.warnings()
            .iter()
            .any(|w| w.contains("not a statement the DBC grammar knows")),
        "{:?}",
        db.warnings()
    );
}
