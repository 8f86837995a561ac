//! can-dbc → compiled [`Message`]s. The only file that sees can-dbc types.

use super::layout::{Layout, Order};
use super::{Message, MuxCondition, Signal, ValueKind};
use crate::error::{Error, Result};
use crate::frame::MAX_DATA;
use can_dbc::{
    AttributeDefinition, AttributeValue, AttributeValueType, ByteOrder, Dbc, DbcError, MessageId,
    MultiplexIndicator, NumericValue, SignalExtendedValueType, ValueType,
};
use std::collections::HashMap;

/// Inclusive multiplexer value ranges.
type Ranges = Vec<(u64, u64)>;

/// Most lines lenient mode will drop before giving up.
const MAX_DROPPED: usize = 1000;

/// Parse and compile DBC text. Returns the messages and the warnings.
pub(super) fn compile(
    text: &str,
    name: &str,
    lenient: bool,
) -> Result<(Vec<Message>, Vec<String>)> {
    let mut warnings = Vec::new();
    let mut owned: Option<String> = None;
    let dbc = loop {
        let cur: &str = owned.as_deref().unwrap_or(text);
        match Dbc::try_from(cur) {
            Ok(d) => break d,
            Err(e) => {
                let (line, msg) = locate(cur, &e);
                let Some(line) = line.filter(|_| lenient && warnings.len() < MAX_DROPPED) else {
                    let hint = if lenient {
                        ""
                    } else {
                        " (try --lenient-dbc to drop lines the parser refuses)"
                    };
                    return Err(Error::input(match line {
                        Some(l) => format!("{name}:{l}: DBC syntax error: {msg}{hint}"),
                        None => format!("{name}: DBC syntax error: {msg}{hint}"),
                    }));
                };
                let lines: Vec<&str> = cur.split('\n').collect();
                let dropped = lines.get(line - 1).copied().unwrap_or("").trim_end();
                warnings.push(format!(
                    "{name}:{line}: dropped a line the DBC parser refuses ({msg}): {}",
                    shorten(dropped)
                ));
                // Blank the line but keep the newline, so later line numbers stay true.
                let mut next = String::with_capacity(cur.len());
                for (i, l) in lines.iter().enumerate() {
                    if i > 0 {
                        next.push('\n');
                    }
                    if i + 1 != line {
                        next.push_str(l);
                    }
                }
                if next == cur {
                    return Err(Error::input(format!(
                        "{name}:{line}: DBC syntax error: {msg}"
                    )));
                }
                owned = Some(next);
            }
        }
    };
    let raw_ids = raw_message_ids(owned.as_deref().unwrap_or(text));
    let messages = compile_dbc(&dbc, name, lenient, &raw_ids, &mut warnings)?;
    Ok((messages, warnings))
}

fn shorten(s: &str) -> String {
    if s.chars().count() > 80 {
        let t: String = s.chars().take(77).collect();
        format!("{t}...")
    } else {
        s.to_string()
    }
}

/// The 1-based line of a parse error and a one-line description.
fn locate(text: &str, e: &DbcError) -> (Option<usize>, String) {
    match e {
        DbcError::Pest(p) => {
            // pest prints " --> LINE:COL" on its first line; its variant message is the
            // "expected …" part.
            let full = p.to_string();
            let line = full.lines().find_map(|l| {
                let rest = l.trim_start().strip_prefix("--> ")?;
                rest.split(':').next()?.trim().parse::<usize>().ok()
            });
            let msg = p.variant.message().to_string();
            // At the top level pest lists every statement keyword; say it in words instead.
            let msg = if msg.starts_with("expected EOI") {
                "not a statement the DBC grammar knows".to_string()
            } else {
                msg
            };
            (line, msg)
        }
        other => {
            // Errors raised after the grammar matched carry no position; find the offending
            // token in the text.
            let token = match other {
                DbcError::InvalidFloat(t)
                | DbcError::InvalidInt(t)
                | DbcError::InvalidUint(t)
                | DbcError::UnknownMultiplexIndicator(t)
                | DbcError::InvalidNumericValue(t) => Some(t.clone()),
                DbcError::MessageIdOutOfRange(v) => Some(v.to_string()),
                // "BU_EV_REL_ not yet implemented": the keyword of the refused statement.
                DbcError::NotImplemented(what) => {
                    what.split_whitespace().next().map(str::to_string)
                }
                _ => None,
            };
            // Only statement lines count: the indented symbol list of `NS_` names keywords too.
            let line = token.as_ref().and_then(|t| {
                text.split('\n')
                    .position(|l| {
                        !l.starts_with('\t')
                            && l.split(|c: char| c.is_whitespace() || "|@():[],;".contains(c))
                                .any(|w| w == t)
                    })
                    .map(|i| i + 1)
            });
            (line, other.to_string())
        }
    }
}

/// Raw `BO_` ids by message name, scanned from the text: can-dbc truncates a standard id above
/// 0xFFFF, and an id above 0x7FF without bit 31 needs a warning.
fn raw_message_ids(text: &str) -> HashMap<String, u64> {
    let mut ids = HashMap::new();
    for l in text.lines() {
        let Some(rest) = l.trim_start().strip_prefix("BO_ ") else {
            continue;
        };
        let mut it = rest.split_whitespace();
        let (Some(id), Some(name)) = (it.next(), it.next()) else {
            continue;
        };
        if let Ok(id) = id.parse::<u64>() {
            ids.insert(name.trim_end_matches(':').to_string(), id);
        }
    }
    ids
}

fn num(v: &NumericValue) -> f64 {
    match *v {
        NumericValue::Uint(u) => u as f64,
        NumericValue::Int(i) => i as f64,
        NumericValue::Double(d) => d,
    }
}

/// Whether a message is CAN FD by its `VFrameFormat` attribute (an enum whose value text ends
/// in `CAN_FD`), when the DBC has one.
fn is_fd_by_attribute(dbc: &Dbc, id: MessageId) -> Option<bool> {
    let values = dbc.attribute_definitions.iter().find_map(|d| match d {
        AttributeDefinition::Message(n, AttributeValueType::Enum(v)) if n == "VFrameFormat" => {
            Some(v)
        }
        _ => None,
    })?;
    let text = match dbc.resolved_message_attribute(id, "VFrameFormat")? {
        AttributeValue::Uint(i) => values.get(*i as usize)?.clone(),
        AttributeValue::Int(i) => values.get(usize::try_from(*i).ok()?)?.clone(),
        AttributeValue::String(s) => s.clone(),
        AttributeValue::Double(_) => return None,
    };
    Some(text.ends_with("CAN_FD"))
}

/// Warn about signals that can be present in the same frame and share bits (cantools refuses
/// such a DBC in its default strict mode; both still decode here, from the same bits).
fn overlap_warnings(file: &str, msg: &str, signals: &[Signal], warnings: &mut Vec<String>) {
    let covers: Vec<[u8; MAX_DATA]> = signals
        .iter()
        .map(|s| {
            let mut c = [0u8; MAX_DATA];
            s.layout.insert(&mut c, u64::MAX);
            c
        })
        .collect();
    let together = |a: &Signal, b: &Signal| match (&a.mux, &b.mux) {
        (None, _) | (_, None) => true,
        (Some(x), Some(y)) => {
            x.multiplexor == y.multiplexor
                && x.ranges
                    .iter()
                    .any(|&(l1, h1)| y.ranges.iter().any(|&(l2, h2)| l1 <= h2 && l2 <= h1))
        }
    };
    let mut shown = 0;
    for i in 0..signals.len() {
        for j in i + 1..signals.len() {
            let shared = covers[i].iter().zip(&covers[j]).any(|(a, b)| a & b != 0);
            if shared && together(&signals[i], &signals[j]) {
                shown += 1;
                if shown <= 3 {
                    warnings.push(format!(
                        "{file}: signals {} and {} of message {msg} share bits",
                        signals[i].name, signals[j].name
                    ));
                }
            }
        }
    }
}

fn compile_dbc(
    dbc: &Dbc,
    name: &str,
    lenient: bool,
    raw_ids: &HashMap<String, u64>,
    warnings: &mut Vec<String>,
) -> Result<Vec<Message>> {
    let mut out = Vec::with_capacity(dbc.messages.len());
    for m in &dbc.messages {
        if m.name == "VECTOR__INDEPENDENT_SIG_MSG" {
            continue;
        }
        let (id, extended) = match m.id {
            MessageId::Extended(id) => (id, true),
            MessageId::Standard(id) => match raw_ids.get(&m.name) {
                Some(&raw) if raw > 0x7FF && raw <= 0x1FFF_FFFF => {
                    warnings.push(format!(
                        "{name}: message {} has id {raw} (0x{raw:X}) above 0x7FF without the extended-id bit 31; treated as the extended id 0x{raw:X}",
                        m.name
                    ));
                    (raw as u32, true)
                }
                Some(&raw) if raw > 0x1FFF_FFFF => {
                    return Err(Error::input(format!(
                        "{name}: message {} has id {raw}, which is neither an 11-bit id nor a 29-bit id with bit 31 set",
                        m.name
                    )));
                }
                _ => (u32::from(id), false),
            },
        };
        let size = usize::try_from(m.size).unwrap_or(usize::MAX);
        if size > MAX_DATA {
            let msg = format!(
                "{name}: message {} declares {} bytes; CAN FD frames carry at most {MAX_DATA}",
                m.name, m.size
            );
            if lenient {
                warnings.push(format!("{msg}; message dropped"));
                continue;
            }
            return Err(Error::input(msg));
        }
        let fd = is_fd_by_attribute(dbc, m.id).unwrap_or(false) || size > 8;

        // Extended multiplexing: signal name → (multiplexor name, ranges).
        let mut ext_mux: HashMap<&str, (&str, Ranges)> = HashMap::new();
        for x in dbc
            .extended_multiplex
            .iter()
            .filter(|x| x.message_id == m.id)
        {
            let e = ext_mux
                .entry(x.signal_name.as_str())
                .or_insert((x.multiplexor_signal_name.as_str(), Vec::new()));
            e.1.extend(x.mappings.iter().map(|r| (r.min_value, r.max_value)));
        }

        let mut signals = Vec::with_capacity(m.signals.len());
        let mut indicators = Vec::with_capacity(m.signals.len());
        for s in &m.signals {
            let order = match s.byte_order {
                ByteOrder::LittleEndian => Order::Intel,
                ByteOrder::BigEndian => Order::Motorola,
            };
            let fail = |why: String, warnings: &mut Vec<String>| -> Result<()> {
                let msg = format!("{name}: signal {}.{}: {why}", m.name, s.name);
                if lenient {
                    warnings.push(format!("{msg}; signal dropped"));
                    Ok(())
                } else {
                    Err(Error::input(msg))
                }
            };
            let layout = match Layout::new(s.start_bit, s.size, order, MAX_DATA) {
                Ok(l) => l,
                Err(why) => {
                    fail(why, warnings)?;
                    continue;
                }
            };
            if layout.bytes_needed() > size {
                warnings.push(format!(
                    "{name}: signal {}.{} needs {} bytes but message {} declares {size}; it decodes only from frames long enough",
                    m.name,
                    s.name,
                    layout.bytes_needed(),
                    m.name
                ));
            }
            let kind = match dbc.extended_value_type_for_signal(m.id, &s.name) {
                Some(SignalExtendedValueType::IEEEfloat32Bit) => ValueKind::Float32,
                Some(SignalExtendedValueType::IEEEdouble64bit) => ValueKind::Float64,
                _ => match s.value_type {
                    ValueType::Signed => ValueKind::Signed,
                    ValueType::Unsigned => ValueKind::Unsigned,
                },
            };
            let want = match kind {
                ValueKind::Float32 => Some(32),
                ValueKind::Float64 => Some(64),
                _ => None,
            };
            if let Some(w) = want
                && s.size != w
            {
                fail(
                    format!(
                        "SIG_VALTYPE_ makes it an IEEE float of {w} bits but it is {} bits long",
                        s.size
                    ),
                    warnings,
                )?;
                continue;
            }
            let (min, max) = (num(&s.min), num(&s.max));
            let (min, max) = if min == 0.0 && max == 0.0 {
                (None, None)
            } else {
                (Some(min), Some(max))
            };
            let mut choices: Vec<(i64, String)> = dbc
                .value_descriptions_for_signal(m.id, &s.name)
                .map(|v| v.iter().map(|d| (d.id, d.description.clone())).collect())
                .unwrap_or_default();
            choices.sort_by_key(|c| c.0);
            choices.dedup_by_key(|c| c.0);
            signals.push(Signal {
                name: s.name.clone(),
                layout,
                kind,
                factor: s.factor,
                offset: s.offset,
                min,
                max,
                unit: s.unit.clone(),
                choices,
                mux: None,
                is_multiplexor: matches!(
                    s.multiplexer_indicator,
                    MultiplexIndicator::Multiplexor
                        | MultiplexIndicator::MultiplexorAndMultiplexedSignal(_)
                ),
            });
            indicators.push(s.multiplexer_indicator);
        }

        // Multiplexer conditions.
        let index: HashMap<&str, usize> = signals
            .iter()
            .enumerate()
            .map(|(i, s)| (s.name.as_str(), i))
            .collect();
        let plain_mux: Vec<usize> = indicators
            .iter()
            .enumerate()
            .filter(|(_, ind)| **ind == MultiplexIndicator::Multiplexor)
            .map(|(i, _)| i)
            .collect();
        let mut conds = vec![None; signals.len()];
        for (i, ind) in indicators.iter().enumerate() {
            let sname = signals[i].name.as_str();
            let cond = if let Some((mux_name, ranges)) = ext_mux.get(sname) {
                match index.get(mux_name) {
                    Some(&mi) => Some(MuxCondition {
                        multiplexor: mi,
                        ranges: ranges.clone(),
                    }),
                    None => {
                        return Err(Error::input(format!(
                            "{name}: SG_MUL_VAL_ of {}.{sname} names multiplexor {mux_name}, which the message does not have",
                            m.name
                        )));
                    }
                }
            } else {
                match ind {
                    MultiplexIndicator::MultiplexedSignal(n)
                    | MultiplexIndicator::MultiplexorAndMultiplexedSignal(n) => {
                        match plain_mux.as_slice() {
                            [mi] if *mi != i => Some(MuxCondition {
                                multiplexor: *mi,
                                ranges: vec![(*n, *n)],
                            }),
                            _ => {
                                return Err(Error::input(format!(
                                    "{name}: signal {}.{sname} is multiplexed (m{n}) but the message has {} plain multiplexor (M) signals and no SG_MUL_VAL_ for it",
                                    m.name,
                                    plain_mux.len()
                                )));
                            }
                        }
                    }
                    _ => None,
                }
            };
            conds[i] = cond;
        }
        for (s, c) in signals.iter_mut().zip(conds) {
            s.mux = c;
        }
        // Refuse multiplexer cycles.
        for start in 0..signals.len() {
            let mut cur = start;
            let mut steps = 0;
            while let Some(c) = &signals[cur].mux {
                cur = c.multiplexor;
                steps += 1;
                if steps > signals.len() {
                    return Err(Error::input(format!(
                        "{name}: message {}: multiplexors of signal {} form a cycle",
                        m.name, signals[start].name
                    )));
                }
            }
        }

        overlap_warnings(name, &m.name, &signals, warnings);

        out.push(Message {
            name: m.name.clone(),
            id,
            extended,
            size,
            fd,
            signals,
        });
    }

    // Value tables and value types for signals the DBC does not define.
    let known = |id: MessageId, sig: &str| dbc.signal_by_name(id, sig).is_some();
    for v in &dbc.value_descriptions {
        if let can_dbc::ValueDescription::Signal {
            message_id,
            name: sig,
            ..
        } = v
            && !known(*message_id, sig)
        {
            warnings.push(format!(
                "{name}: VAL_ for signal {sig} of message id {} ignored: no such signal",
                message_id.raw()
            ));
        }
    }
    for v in &dbc.signal_extended_value_type_list {
        if !known(v.message_id, &v.signal_name) {
            warnings.push(format!(
                "{name}: SIG_VALTYPE_ for signal {} of message id {} ignored: no such signal",
                v.signal_name,
                v.message_id.raw()
            ));
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    const HEAD: &str = "VERSION \"\"\n\nNS_ :\n\nBS_:\n\nBU_: A\n\n";

    #[test]
    fn syntax_error_names_the_line() {
        let text =
            format!("{HEAD}BO_ 100 M: 8 A\n SG_ S : 0|8@1+ (1,0) [0|0] \"\" A\n\nFOO_BAR 1 2 3;\n");
        let e = compile(&text, "bad.dbc", false).unwrap_err().to_string();
        assert!(e.starts_with("bad.dbc:12: DBC syntax error"), "{e}");
        assert!(e.contains("--lenient-dbc"), "{e}");
    }

    #[test]
    fn lenient_mode_drops_the_bad_line_and_keeps_the_rest() {
        let text = format!(
            "{HEAD}BO_ 100 M: 8 A\n SG_ S : 0|8@1+ (1,0) [0|0] \"\" A\n\nFOO_BAR 1 2 3;\n\nBO_ 200 N: 8 A\n SG_ T : 0|8@1+ (1,0) [0|0] \"\" A\n\nVAL_ 100 Missing 0 \"zero\" ;\n"
        );
        let (msgs, w) = compile(&text, "bad.dbc", true).unwrap();
        assert_eq!(msgs.len(), 2, "{w:?}");
        assert!(
            w.iter()
                .any(|w| w.starts_with("bad.dbc:12: dropped") && w.contains("FOO_BAR")),
            "{w:?}"
        );
        assert!(
            w.iter().any(|w| w.contains("VAL_ for signal Missing")),
            "{w:?}"
        );
    }

    #[test]
    fn standard_id_above_0x7ff_becomes_extended_with_a_warning() {
        let text = format!("{HEAD}BO_ 419361278 J: 8 A\n SG_ S : 0|8@1+ (1,0) [0|0] \"\" A\n");
        let (msgs, w) = compile(&text, "x.dbc", false).unwrap();
        assert_eq!((msgs[0].id, msgs[0].extended), (419361278, true));
        assert_eq!(w.len(), 1, "{w:?}");
    }

    #[test]
    fn overlapping_signals_warn_but_muxed_alternatives_do_not() {
        let text = format!(
            "{HEAD}BO_ 100 M: 8 A\n SG_ Sel M : 0|8@1+ (1,0) [0|0] \"\" A\n SG_ X m0 : 8|8@1+ (1,0) [0|0] \"\" A\n SG_ Y m1 : 8|8@1+ (1,0) [0|0] \"\" A\n SG_ P : 12|8@1+ (1,0) [0|0] \"\" A\n"
        );
        let (_, w) = compile(&text, "o.dbc", false).unwrap();
        // P overlaps X and Y (both can be present with P); X and Y never appear together.
        assert_eq!(w.len(), 2, "{w:?}");
        assert!(
            w.iter()
                .all(|w| w.contains(" P ") || w.ends_with("P of message M share bits")),
            "{w:?}"
        );
        assert!(!w.iter().any(|w| w.contains("X and Y")), "{w:?}");
    }

    #[test]
    fn float_with_wrong_length_is_refused() {
        let text = format!(
            "{HEAD}BO_ 100 M: 8 A\n SG_ F : 0|16@1+ (1,0) [0|0] \"\" A\n\nSIG_VALTYPE_ 100 F : 1;\n"
        );
        let e = compile(&text, "f.dbc", false).unwrap_err().to_string();
        assert!(e.contains("M.F") && e.contains("32 bits"), "{e}");
    }

    #[test]
    fn fd_by_attribute_and_by_size() {
        let text = format!(
            "{HEAD}BO_ 100 Small: 8 A\n SG_ S : 0|8@1+ (1,0) [0|0] \"\" A\n\nBO_ 101 Big: 64 A\n SG_ S : 0|8@1+ (1,0) [0|0] \"\" A\n\nBA_DEF_ BO_ \"VFrameFormat\" ENUM \"StandardCAN\",\"ExtendedCAN\",\"reserved\",\"J1939PG\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"reserved\",\"StandardCAN_FD\",\"ExtendedCAN_FD\";\nBA_DEF_DEF_ \"VFrameFormat\" \"StandardCAN\";\nBA_ \"VFrameFormat\" BO_ 100 14;\n"
        );
        let (msgs, w) = compile(&text, "fd.dbc", false).unwrap();
        assert!(w.is_empty(), "{w:?}");
        assert!(msgs[0].fd, "attribute says StandardCAN_FD");
        assert!(msgs[1].fd, "64 bytes");
    }
}
