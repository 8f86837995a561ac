//! Reading the CSVs `canekf plot` draws: the track (`estimate -o`), the truth (`simulate
//! --truth`) and `decode` output in its wide (`t,MSG.SIG,…`) or long
//! (`t,message,signal,value,unit`) layout. Every column but a few known text ones is numeric;
//! a malformed line is an error naming the file and the line.

use super::columns::{Columns, DEFAULT_CAP};
use super::track::{ESTIMATE_COLUMNS, Track};
use crate::error::{Error, LineError, Result};
use crate::surface::Surface;

/// What a CSV file held.
pub enum Table {
    /// One time axis and numeric columns (track, truth, wide decode), with the health column's
    /// not-ok stretches when there is one.
    Wide(Track),
    /// `decode --layout long`: one series per `MSG.SIG`, in order of first appearance, each a
    /// single column `value` with its unit.
    Long(Vec<(String, Columns)>),
}

/// Columns known to hold numbers (track and truth): a text in one is an error, not a text
/// column. The track's numeric columns (its `surface` is a class name in the CSV), the time, the
/// truth's brake columns and `decode --layout long`'s `value`.
fn known_numeric(h: &str) -> bool {
    h == "t"
        || (h != "surface" && ESTIMATE_COLUMNS.contains(&h))
        || ["brake_torque", "brake_pressure", "value"].contains(&h)
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Kind {
    Number,
    /// `ok` / anything else; becomes the health stretches, not a column.
    Health,
    /// A road-class name, drawn as the index of [`Surface::ALL`] (NaN for others, e.g. `unknown`).
    Surface,
    /// Decided by its first non-empty cell: a number makes it numeric, else it is skipped.
    Undecided,
    Skip,
}

/// Read `path` (see the module doc).
pub fn read(path: &str) -> Result<Table> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(format!("opening {path}"), e))?;
    read_from(std::io::BufReader::new(file), path)
}

fn line_err(file: &str, line: u64, msg: impl Into<String>) -> Error {
    Error::Line(LineError {
        file: file.to_string(),
        line,
        offset: None,
        msg: msg.into(),
    })
}

fn csv_err(file: &str, e: csv::Error) -> Error {
    let line = e.position().map(|p| p.line()).unwrap_or(0);
    match e.into_kind() {
        csv::ErrorKind::Io(e) => Error::io(format!("reading {file}"), e),
        csv::ErrorKind::Utf8 { .. } => line_err(file, line, "not UTF-8 text (expected a CSV)"),
        other => line_err(file, line, format!("{other:?}")),
    }
}

/// Read a CSV from `r`; `name` is used in messages.
pub fn read_from(r: impl std::io::Read, name: &str) -> Result<Table> {
    let mut rd = csv::ReaderBuilder::new()
        .has_headers(true)
        .flexible(true)
        .from_reader(r);
    let header: Vec<String> = rd
        .headers()
        .map_err(|e| csv_err(name, e))?
        .iter()
        .map(|s| s.trim().to_string())
        .collect();
    if header.first().map(String::as_str) != Some("t") {
        return Err(line_err(
            name,
            1,
            format!(
                "expected a header starting with `t` (a track, truth or decode CSV), found {:?}",
                header.join(",")
            ),
        ));
    }
    if header == ["t", "message", "signal", "value", "unit"] {
        return read_long(rd, name).map(Table::Long);
    }
    let mut kinds: Vec<Kind> = header
        .iter()
        .map(|h| match h.as_str() {
            "health" => Kind::Health,
            "surface" => Kind::Surface,
            h if known_numeric(h) => Kind::Number,
            _ => Kind::Undecided,
        })
        .collect();
    let names: Vec<String> = header
        .iter()
        .zip(&kinds)
        .skip(1)
        .filter(|(_, k)| **k != Kind::Health)
        .map(|(h, _)| h.clone())
        .collect();
    let mut track = Track::new(Columns::new(names, DEFAULT_CAP));
    let mut row: Vec<f64> = Vec::with_capacity(header.len());
    let mut rec = csv::StringRecord::new();
    loop {
        match rd.read_record(&mut rec) {
            Ok(false) => break,
            Ok(true) => {}
            Err(e) => return Err(csv_err(name, e)),
        }
        let line = rec.position().map(|p| p.line()).unwrap_or(0);
        if rec.len() != header.len() {
            return Err(line_err(
                name,
                line,
                format!(
                    "expected {} fields as in the header, found {}",
                    header.len(),
                    rec.len()
                ),
            ));
        }
        row.clear();
        let mut t = f64::NAN;
        let mut healthy = None;
        for (i, cell) in rec.iter().enumerate() {
            let cell = cell.trim();
            let x = match kinds[i] {
                Kind::Health => {
                    if !cell.is_empty() {
                        healthy = Some(cell == "ok");
                    }
                    continue;
                }
                Kind::Surface => Surface::from_name(cell)
                    .and_then(|s| Surface::ALL.iter().position(|x| *x == s))
                    .map_or(f64::NAN, |i| i as f64),
                Kind::Skip => f64::NAN,
                Kind::Undecided if cell.is_empty() => f64::NAN,
                Kind::Undecided => match cell.parse::<f64>() {
                    Ok(x) => {
                        kinds[i] = Kind::Number;
                        x
                    }
                    Err(_) => {
                        kinds[i] = Kind::Skip;
                        f64::NAN
                    }
                },
                Kind::Number if cell.is_empty() => f64::NAN,
                Kind::Number => cell.parse::<f64>().map_err(|_| {
                    line_err(
                        name,
                        line,
                        format!(
                            "column {}: expected a number, found {cell:?}{}",
                            header[i],
                            if known_numeric(&header[i]) {
                                ""
                            } else {
                                " (value-table texts cannot be drawn: decode without --choices)"
                            }
                        ),
                    )
                })?,
            };
            if i == 0 {
                t = x;
            } else {
                row.push(x);
            }
        }
        if !t.is_finite() {
            return Err(line_err(name, line, "column t: expected a time in seconds"));
        }
        track.push(t, &row, healthy);
    }
    // Text columns (skipped) are dropped.
    let keep: Vec<usize> = (1..header.len())
        .filter(|&i| kinds[i] != Kind::Health)
        .enumerate()
        .filter(|&(_, i)| kinds[i] != Kind::Skip)
        .map(|(j, _)| j)
        .collect();
    track.retain_columns(&keep);
    Ok(Table::Wide(track))
}

fn read_long<R: std::io::Read>(
    mut rd: csv::Reader<R>,
    name: &str,
) -> Result<Vec<(String, Columns)>> {
    let mut series: Vec<(String, Columns)> = Vec::new();
    let mut rec = csv::StringRecord::new();
    loop {
        match rd.read_record(&mut rec) {
            Ok(false) => break,
            Ok(true) => {}
            Err(e) => return Err(csv_err(name, e)),
        }
        let line = rec.position().map(|p| p.line()).unwrap_or(0);
        if rec.len() != 5 {
            return Err(line_err(
                name,
                line,
                format!(
                    "expected 5 fields (t,message,signal,value,unit), found {}",
                    rec.len()
                ),
            ));
        }
        let t: f64 = rec[0].trim().parse().map_err(|_| {
            line_err(
                name,
                line,
                format!("column t: expected a time in seconds, found {:?}", &rec[0]),
            )
        })?;
        let v = rec[3].trim();
        let x: f64 = if v.is_empty() {
            f64::NAN
        } else {
            v.parse().map_err(|_| {
                line_err(
                    name,
                    line,
                    format!(
                        "column value: expected a number, found {v:?} (value-table texts \
                         cannot be drawn: decode without --choices)"
                    ),
                )
            })?
        };
        let key = format!("{}.{}", rec[1].trim(), rec[2].trim());
        let i = match series.iter().position(|(k, _)| *k == key) {
            Some(i) => i,
            None => {
                let mut c = Columns::new(vec!["value".to_string()], DEFAULT_CAP);
                c.units[0] = rec[4].trim().to_string();
                series.push((key, c));
                series.len() - 1
            }
        };
        series[i].1.push(t, &[x]);
    }
    Ok(series)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wide(text: &str) -> Track {
        match read_from(text.as_bytes(), "x.csv").unwrap() {
            Table::Wide(t) => t,
            Table::Long(_) => panic!("long"),
        }
    }

    #[test]
    fn track_columns_health_and_surface() {
        let t = wide(
            "t,v,mu,surface,health,mode\n0,1.5,0.1,snow,ok,a\n0.01,,0.2,unknown,not-converged,b\n\
             0.02,1.4,0.3,dry-asphalt,not-converged,c\n0.03,1.3,0.3,dry-asphalt,ok,d\n",
        );
        let c = &t.cols;
        assert_eq!(c.names, ["v", "mu", "surface"]);
        assert_eq!(c.t, [0.0, 0.01, 0.02, 0.03]);
        assert!(c.get("v").unwrap()[1].is_nan());
        assert_eq!(c.get("surface").unwrap()[0], 3.0);
        assert!(c.get("surface").unwrap()[1].is_nan());
        assert_eq!(t.bad_stretches(), [(0.01, 0.03)]);
    }

    #[test]
    fn bad_lines_are_named() {
        let e = read_from("t,v\n0,1\n0.1\n".as_bytes(), "x.csv")
            .err()
            .unwrap();
        assert_eq!(
            e.to_string(),
            "x.csv:3: expected 2 fields as in the header, found 1"
        );
        let e = read_from("t,v\n0,1\n0.1,fast\n".as_bytes(), "x.csv")
            .err()
            .unwrap();
        assert_eq!(
            e.to_string(),
            "x.csv:3: column v: expected a number, found \"fast\""
        );
        let e = read_from("time,v\n".as_bytes(), "x.csv").err().unwrap();
        assert!(
            e.to_string().starts_with("x.csv:1: expected a header"),
            "{e}"
        );
        let e = read_from("t,W.S\n0,1\n1,Off\n".as_bytes(), "x.csv")
            .err()
            .unwrap();
        assert!(e.to_string().contains("decode without --choices"), "{e}");
    }

    #[test]
    fn long_layout_is_pivoted_by_signal() {
        let t = read_from(
            "t,message,signal,value,unit\n0,A,x,1,km/h\n0,B,y,2,bar\n0.1,A,x,3,km/h\n".as_bytes(),
            "l.csv",
        )
        .unwrap();
        let Table::Long(s) = t else { panic!() };
        assert_eq!(s.len(), 2);
        assert_eq!(s[0].0, "A.x");
        assert_eq!(s[0].1.get("value").unwrap(), [1.0, 3.0]);
        assert_eq!(s[0].1.units[0], "km/h");
        assert_eq!(s[1].1.t, [0.0]);
    }
}
