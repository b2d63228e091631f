//! The wire layout as data (feature `layout`): every type's iceoryx2 type name, size,
//! alignment and field offsets, types and units, the enums and flags with their
//! meanings, the contracts and the services, as JSON ([`layout_json`]) or Markdown
//! tables ([`layout_tables`], the `## Layout` section of this crate's README).
//! `guvsort proto --layout [--json]` prints them; the Python and C mirrors are tested
//! against them (`tests/it/python_layout.rs`, `tests/it/c_layout.rs`).
//!
//! The JSON form ([`layout_json`]) is one object:
//!
//! ```text
//! { "proto_version": 2, "max_points": 4096, ...constants...,
//!   "types": [ { "name", "type_name", "size", "align", "meaning",
//!                "fields": [ { "name", "offset", "size", "type", "unit", "meaning",
//!                              "codes"?, "index"? } ] } ],
//!   "enums": { "ReasonCode": { "SORT": 0, ... }, ... },
//!   "flags": { "decision_flags": { "HAS_LN_K": 1, ... }, ... },
//!   "meanings": { "enums": { "ReasonCode": { "SORT": "…" } }, "flags": { … } },
//!   "enum_types": { "ReasonCode": "u16", ... },
//!   "contracts": { "clock": "…", "contour": "…", ... },
//!   "services": { "default_prefix": "guvsort", "events": "{prefix}/{instrument}/events", ... },
//!   "service_specs": [ { "kind", "name", "payload", "direction", "client",
//!                        "iceoryx2": { "pattern", ...every setting... }, "zenoh": {...} } ],
//!   "iceoryx2_qos": { "events": { "history", "buffer", "safe_overflow",
//!                                 "max_subscribers", "max_publishers", "max_nodes" }, ... },
//!   "iceoryx2_event": { "events_notify": { "max_notifiers", "max_listeners", "max_nodes",
//!                                          "event_id_max_value", "notify_event_id" } } }
//! ```
//!
//! Everything comes from `guvsort_proto` (fields, [`crate::CONTRACTS`],
//! [`crate::SERVICES`], the enum and flag tables), which the transports use too:
//! one definition for the code, the JSON, the Markdown and the mirrors' tests.

use std::fmt::Write as _;

use crate::{
    layouts, DropReason, FlagBit, Iceoryx2Service, MeasurementField, MeasurementState, MediumCode,
    ReasonCode, TypeLayout, Verdict, CLASS_FLAGS, CONTOUR_EVENT_FLAGS, CONTRACTS, DECISION_FLAGS,
    DEFAULT_PREFIX, INSTRUMENT_ID_LEN, MAX_CLASSES, MAX_DROP_REASONS, MAX_POINTS, MAX_REASONS,
    MEASUREMENT_FIELDS, PROTO_VERSION, SERVICES, STATUS_FLAGS, STATUS_MESSAGE_LEN,
};
use serde_json::{json, Map, Value};

fn type_json(t: &TypeLayout) -> Value {
    json!({
        "name": t.name,
        "type_name": t.type_name,
        "size": t.size,
        "align": t.align,
        "meaning": t.meaning,
        "fields": t.fields.iter().map(|f| {
            let mut v = json!({
                "name": f.name,
                "offset": f.offset,
                "size": f.size,
                "type": f.ty,
                "unit": f.unit,
                "meaning": f.meaning,
            });
            if let Some(c) = f.codes {
                v["codes"] = json!(c);
            }
            if let Some(i) = f.index {
                v["index"] = json!(i);
            }
            v
        }).collect::<Vec<_>>(),
    })
}

/// The flag sets: `(JSON name, table)`.
fn flag_sets() -> [(&'static str, &'static [FlagBit]); 5] {
    [
        ("decision_flags", DECISION_FLAGS),
        ("class_flags", CLASS_FLAGS),
        ("contour_event_flags", CONTOUR_EVENT_FLAGS),
        ("measurement_fields", MEASUREMENT_FIELDS),
        ("status_flags", STATUS_FLAGS),
    ]
}

/// One enum: `(name, wire type, [(code name, value, meaning)])`.
type EnumRows = (
    &'static str,
    &'static str,
    Vec<(&'static str, u64, &'static str)>,
);

fn enum_rows() -> Vec<EnumRows> {
    fn rows<T: Copy>(
        all: &[T],
        f: impl Fn(T) -> (&'static str, u64, &'static str),
    ) -> Vec<(&'static str, u64, &'static str)> {
        all.iter().map(|&c| f(c)).collect()
    }
    vec![
        (
            "ReasonCode",
            "u16",
            rows(ReasonCode::ALL, |c| {
                (c.name(), u64::from(c.code()), c.meaning())
            }),
        ),
        (
            "DropReason",
            "u8",
            rows(DropReason::ALL, |c| {
                (c.name(), u64::from(c.code()), c.meaning())
            }),
        ),
        (
            "Verdict",
            "u8",
            rows(Verdict::ALL, |c| {
                (c.name(), u64::from(c.code()), c.meaning())
            }),
        ),
        (
            "MediumCode",
            "u8",
            rows(MediumCode::ALL, |c| {
                (c.name(), u64::from(c.code()), c.meaning())
            }),
        ),
        (
            "MeasurementState",
            "u8",
            rows(MeasurementState::ALL, |c| {
                (c.name(), u64::from(c.code()), c.meaning())
            }),
        ),
        (
            "MeasurementField",
            "u8",
            rows(MeasurementField::ALL, |c| {
                (c.name(), u64::from(c.code()), c.meaning())
            }),
        ),
    ]
}

/// The service-name patterns of the publish-subscribe services, by kind.
fn services_json() -> Value {
    let mut m = Map::new();
    m.insert("default_prefix".into(), json!(DEFAULT_PREFIX));
    for s in SERVICES {
        if s.payload.is_some() {
            m.insert(s.kind.into(), json!(s.name));
        }
    }
    Value::Object(m)
}

/// `(iceoryx2_qos, iceoryx2_event)`: every setting a client must request, by service.
fn iceoryx2_json() -> (Value, Value) {
    let (mut ps, mut ev) = (Map::new(), Map::new());
    for s in SERVICES {
        let mut v = serde_json::to_value(s.iceoryx2).expect("plain data serializes");
        v.as_object_mut().expect("an object").remove("pattern");
        match s.iceoryx2 {
            Iceoryx2Service::PublishSubscribe { .. } => ps.insert(s.kind.into(), v),
            Iceoryx2Service::Event { .. } => ev.insert(s.kind.into(), v),
        };
    }
    (Value::Object(ps), Value::Object(ev))
}

/// The layout of every wire type with units and meanings, the protocol constants, enum
/// codes and flag bits with meanings, the contracts, and every service and key
/// expression with the settings a client must use, as one JSON object (see the module
/// docs for the shape). Pure: computed from `guvsort_proto`, nothing read from disk.
pub fn layout_json() -> Value {
    let (mut enums, mut enum_meanings, mut enum_types) = (Map::new(), Map::new(), Map::new());
    for (name, ty, rows) in enum_rows() {
        enums.insert(
            name.into(),
            Value::Object(
                rows.iter()
                    .map(|(n, v, _)| ((*n).to_owned(), json!(v)))
                    .collect(),
            ),
        );
        enum_meanings.insert(
            name.into(),
            Value::Object(
                rows.iter()
                    .map(|(n, _, m)| ((*n).to_owned(), json!(m)))
                    .collect(),
            ),
        );
        enum_types.insert(name.into(), json!(ty));
    }
    let (mut flags, mut flag_meanings) = (Map::new(), Map::new());
    for (name, bits) in flag_sets() {
        flags.insert(
            name.into(),
            Value::Object(
                bits.iter()
                    .map(|b| (b.name.to_owned(), json!(b.value)))
                    .collect(),
            ),
        );
        flag_meanings.insert(
            name.into(),
            Value::Object(
                bits.iter()
                    .map(|b| (b.name.to_owned(), json!(b.meaning())))
                    .collect(),
            ),
        );
    }
    let (qos, event) = iceoryx2_json();
    json!({
        "proto_version": PROTO_VERSION,
        "max_points": MAX_POINTS,
        "max_classes": MAX_CLASSES,
        "max_reasons": MAX_REASONS,
        "max_drop_reasons": MAX_DROP_REASONS,
        "instrument_id_len": INSTRUMENT_ID_LEN,
        "status_message_len": STATUS_MESSAGE_LEN,
        "contour_header_len": crate::CONTOUR_HEADER_LEN,
        "types": layouts().iter().map(type_json).collect::<Vec<_>>(),
        "enums": enums,
        "enum_types": enum_types,
        "flags": flags,
        "meanings": { "enums": enum_meanings, "flags": flag_meanings },
        "contracts": Value::Object(CONTRACTS.iter().map(|(k, v)| ((*k).to_owned(), json!(v))).collect()),
        "services": services_json(),
        "service_specs": serde_json::to_value(SERVICES).expect("plain data serializes"),
        "iceoryx2_qos": qos,
        "iceoryx2_event": event,
    })
}

/// The layout as Markdown tables: one `###` section per type with its type name, size
/// and alignment, then `offset | field | size | type | unit` rows. This is what
/// `guvsort proto --layout` prints and what `proto/README.md` contains under
/// `## Layout` (checked by a test).
pub fn layout_tables() -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "Protocol version {PROTO_VERSION}. Offsets and sizes in bytes, little-endian."
    );
    let _ = writeln!(s, "\n### Contracts\n");
    for (k, v) in CONTRACTS {
        let _ = writeln!(s, "- **{k}**: {v}");
    }
    for t in layouts() {
        let _ = writeln!(s);
        let _ = writeln!(
            s,
            "### `{}` — `{}`, {} bytes, align {}",
            t.name, t.type_name, t.size, t.align
        );
        let _ = writeln!(s);
        let _ = writeln!(s, "{}.", t.meaning);
        let _ = writeln!(s);
        let _ = writeln!(s, "| offset | field | size | type | unit | meaning |");
        let _ = writeln!(s, "|---:|---|---:|---|---|---|");
        for f in &t.fields {
            let mut m = f.meaning.to_owned();
            if let Some(c) = f.codes {
                let _ = write!(m, " — values: `{c}`");
            }
            if let Some(i) = f.index {
                let _ = write!(m, " — index: {i}");
            }
            let _ = writeln!(
                s,
                "| {} | `{}` | {} | `{}` | {} | {} |",
                f.offset,
                f.name,
                f.size,
                f.ty,
                f.unit,
                m.replace('|', "\\|")
            );
        }
    }
    for (name, ty, rows) in enum_rows() {
        let _ = writeln!(s, "\n### Enum `{name}` ({ty})\n");
        let _ = writeln!(s, "| value | name | meaning |");
        let _ = writeln!(s, "|---:|---|---|");
        for (n, v, m) in rows {
            let _ = writeln!(s, "| {v} | `{n}` | {m} |");
        }
    }
    for (name, bits) in flag_sets() {
        let _ = writeln!(s, "\n### Flags `{name}`\n");
        if bits.is_empty() {
            let _ = writeln!(s, "No bits are defined: send 0.");
            continue;
        }
        let _ = writeln!(s, "| bit | value | name | meaning |");
        let _ = writeln!(s, "|---:|---:|---|---|");
        for b in bits {
            let _ = writeln!(
                s,
                "| {} | {} | `{}` | {} |",
                b.value.trailing_zeros(),
                b.value,
                b.name,
                b.meaning()
            );
        }
    }
    let _ = writeln!(s, "\n### Services and key expressions\n");
    let _ = writeln!(s, "Names are patterns: `{{prefix}}` (default `{DEFAULT_PREFIX}`) and `{{instrument}}` are ASCII letters, digits, `-`, `_`, `.` (the prefix may hold `/` between non-empty segments). The same name is the iceoryx2 service name and the zenoh key expression.\n");
    for sp in SERVICES {
        let _ = writeln!(
            s,
            "- `{}` (**{}**, payload {}): {}; {}.",
            sp.name,
            sp.kind,
            sp.payload.map_or_else(
                || "none: iceoryx2 event service".to_owned(),
                |p| format!("`{p}`")
            ),
            sp.direction,
            sp.client
        );
        match sp.iceoryx2 {
            Iceoryx2Service::PublishSubscribe {
                history,
                buffer,
                safe_overflow,
                max_subscribers,
                max_publishers,
                max_nodes,
            } => {
                let _ = writeln!(s, "  iceoryx2 publish-subscribe: history_size {history}, subscriber_max_buffer_size {buffer} (and subscriber buffer_size {buffer}), enable_safe_overflow {safe_overflow}, max_subscribers {max_subscribers}, max_publishers {max_publishers}, max_nodes {max_nodes}.");
            }
            Iceoryx2Service::Event {
                max_notifiers,
                max_listeners,
                max_nodes,
                event_id_max_value,
                notify_event_id,
            } => {
                let _ = writeln!(s, "  iceoryx2 event: max_notifiers {max_notifiers}, max_listeners {max_listeners}, max_nodes {max_nodes}, event_id_max_value {event_id_max_value}; notify with event id {notify_event_id}.");
            }
        }
        if let Some(z) = sp.zenoh {
            let _ = writeln!(
                s,
                "  zenoh: {}, congestion control {}, priority {}, express {}; {}.",
                z.reliability, z.congestion_control, z.priority, z.express, z.note
            );
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The part of `proto/README.md` between `## Layout` and the next `## ` heading.
    fn readme_layout_section(readme: &str) -> Option<String> {
        let start = readme.find("\n## Layout\n")? + "\n## Layout\n".len();
        let rest = &readme[start..];
        let end = rest.find("\n## ").map_or(rest.len(), |i| i + 1);
        Some(rest[..end].trim().to_owned())
    }

    /// `GUVSORT_BLESS=1 cargo test -p guvsort-proto --features layout layout::` rewrites the section instead.
    #[test]
    fn readme_layout_table_is_the_generated_one() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/README.md");
        let readme = std::fs::read_to_string(path).expect("proto/README.md");
        if std::env::var_os("GUVSORT_BLESS").is_some() {
            let start = readme.find("\n## Layout\n").expect("a `## Layout` heading")
                + "\n## Layout\n".len();
            let rest = &readme[start..];
            let end = rest.find("\n## ").map_or(rest.len(), |i| i + 1);
            let new = format!(
                "{}\n{}\n{}",
                &readme[..start],
                layout_tables(),
                &rest[end..]
            );
            std::fs::write(path, new).expect("write proto/README.md");
            return;
        }
        let section = readme_layout_section(&readme).expect("a `## Layout` section");
        assert!(
            section == layout_tables().trim(),
            "proto/README.md `## Layout` differs from `guvsort proto --layout`; regenerate it \
             (the section is exactly that command's output)\n--- generated ---\n{}",
            layout_tables()
        );
    }

    #[test]
    fn json_has_every_type_and_field_from_layouts() {
        let v = layout_json();
        let types = v["types"].as_array().unwrap();
        let ls = layouts();
        assert_eq!(types.len(), ls.len());
        for (j, t) in types.iter().zip(&ls) {
            assert_eq!(j["type_name"], t.type_name);
            assert_eq!(j["size"], t.size);
            assert_eq!(j["align"], t.align);
            let fields = j["fields"].as_array().unwrap();
            assert_eq!(fields.len(), t.fields.len());
            // Fields tile the type exactly: no implicit padding hides between them.
            let mut end = 0;
            for (jf, f) in fields.iter().zip(&t.fields) {
                assert_eq!(jf["offset"], f.offset);
                assert_eq!(jf["size"], f.size);
                assert_eq!(f.offset, end, "{}.{}", t.name, f.name);
                end = f.offset + f.size;
            }
            assert_eq!(end, t.size, "{} trailing padding", t.name);
        }
        assert_eq!(v["enums"]["ReasonCode"]["SORT"], 0);
        assert_eq!(
            v["enums"]["ReasonCode"].as_object().unwrap().len(),
            ReasonCode::COUNT
        );
        assert_eq!(v["enums"]["Verdict"]["Sort"], 1);
        assert_eq!(v["proto_version"], PROTO_VERSION);
        assert_eq!(v["services"]["events"], "{prefix}/{instrument}/events");
        assert_eq!(v["services"]["default_prefix"], "guvsort");
        #[cfg(feature = "iceoryx2")]
        assert_eq!(v["iceoryx2_qos"]["decisions"]["safe_overflow"], false);
    }
}
