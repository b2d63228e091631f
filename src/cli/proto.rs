//! `guvsort proto --layout [--json]`: the wire layout as data.
//!
//! Why: labs write acquisition and gate code in Python or C, not Rust. iceoryx2 matches
//! payloads only by type name, size and alignment, so a foreign mirror whose *fields* are
//! off by a few bytes would connect and misread silently. This command prints the layout
//! computed from the Rust definitions ([`guvsort_proto::layouts`]) so that mirrors
//! (`clients/python/guvsort_client/wire.py`, `proto/include/guvsort_proto.h`) can be
//! checked against it mechanically — and are, by `tests/python_layout.rs`,
//! `tests/c_layout.rs` and the README drift test in this module.
//!
//! The JSON form ([`layout_json`]) is one object:
//!
//! ```text
//! { "proto_version": 1, "max_points": 4096, ...constants...,
//!   "types": [ { "name", "type_name", "size", "align",
//!                "fields": [ { "name", "offset", "size", "type", "unit" } ] } ],
//!   "enums": { "ReasonCode": { "SORT": 0, ... }, "DropReason": ..., "Verdict": ...,
//!              "MediumCode": ... },
//!   "flags": { "decision_flags": { "HAS_LN_K": 1, ... }, "class_flags": ... },
//!   "services": { "default_prefix": "guvsort",
//!                 "events": "{prefix}/{instrument}/events", ... },
//!   "iceoryx2_qos": { "events": { "history", "buffer", "safe_overflow",
//!                                 "max_subscribers" }, ... } }
//! ```
//!
//! Enums and flag bits are included because a mirror must agree on them too (a gate
//! that confuses `SORT` with `NOT_TARGET` is worse than one that does not connect);
//! service names and the iceoryx2 service settings because a client that opens a
//! service with other settings is refused (`IncompatibleQos`). They come from
//! `guvsort::transport`, so a change there shows up here and in the mirrors' tests.
//! `iceoryx2_qos` is present only in builds with the `iceoryx2` feature.

use std::fmt::Write as _;

use clap::Args;
use guvsort_proto::{
    class_flags, decision_flags, layouts, DropReason, MediumCode, ReasonCode, TypeLayout, Verdict,
    INSTRUMENT_ID_LEN, MAX_CLASSES, MAX_DROP_REASONS, MAX_POINTS, MAX_REASONS, PROTO_VERSION,
};
use serde_json::{json, Map, Value};

use crate::transport::{ServiceNames, DEFAULT_PREFIX};

/// Arguments of `guvsort proto`.
#[derive(Debug, Clone, Default, Args)]
pub struct ProtoArgs {
    /// Print every wire type's type name, size, alignment and field offsets/types/units.
    #[arg(long)]
    pub layout: bool,
    /// With `--layout`: one JSON object instead of tables.
    #[arg(long)]
    pub json: bool,
}

/// Runs `guvsort proto`.
///
/// # Errors
///
/// If neither `--layout` is given (nothing to print; say so rather than print nothing),
/// or stdout cannot be written.
pub fn run(args: &ProtoArgs) -> Result<(), anyhow::Error> {
    use std::io::Write as _;
    if !args.layout {
        anyhow::bail!("nothing to do: use `guvsort proto --layout [--json]`");
    }
    let out = if args.json {
        let mut s = serde_json::to_string_pretty(&layout_json())?;
        s.push('\n');
        s
    } else {
        layout_tables()
    };
    let mut stdout = std::io::stdout().lock();
    stdout.write_all(out.as_bytes())?;
    stdout.flush()?;
    Ok(())
}

fn type_json(t: &TypeLayout) -> Value {
    json!({
        "name": t.name,
        "type_name": t.type_name,
        "size": t.size,
        "align": t.align,
        "fields": t.fields.iter().map(|f| json!({
            "name": f.name,
            "offset": f.offset,
            "size": f.size,
            "type": f.ty,
            "unit": f.unit,
        })).collect::<Vec<_>>(),
    })
}

/// The service-name patterns, computed by [`ServiceNames`] itself (placeholders put in
/// as a prefix and instrument it accepts, then renamed).
fn services_json() -> Value {
    let n = ServiceNames::new("PREFIX", "INSTRUMENT").expect("placeholder names are valid");
    let pat = |s: &str| {
        s.replace("PREFIX", "{prefix}")
            .replace("INSTRUMENT", "{instrument}")
    };
    json!({
        "default_prefix": DEFAULT_PREFIX,
        "events": pat(&n.events),
        "measurements": pat(&n.measurements),
        "decisions": pat(&n.decisions),
        "population": pat(&n.population),
    })
}

#[cfg(feature = "iceoryx2")]
fn iceoryx2_qos_json() -> Option<Value> {
    use crate::transport::iceoryx2::{
        Qos, DECISIONS_QOS, EVENTS_QOS, MEASUREMENTS_QOS, POPULATION_QOS,
    };
    let q = |q: Qos| {
        json!({
            "history": q.history,
            "buffer": q.buffer,
            "safe_overflow": q.safe_overflow,
            "max_subscribers": q.max_subscribers,
        })
    };
    Some(json!({
        "events": q(EVENTS_QOS),
        "measurements": q(MEASUREMENTS_QOS),
        "decisions": q(DECISIONS_QOS),
        "population": q(POPULATION_QOS),
    }))
}

#[cfg(not(feature = "iceoryx2"))]
fn iceoryx2_qos_json() -> Option<Value> {
    None
}

fn codes<T: Copy>(all: &[T], name: impl Fn(T) -> &'static str, code: impl Fn(T) -> u64) -> Value {
    let mut m = Map::new();
    for &c in all {
        m.insert(name(c).to_owned(), json!(code(c)));
    }
    Value::Object(m)
}

/// The layout of every wire type, the protocol constants, enum codes, flag bits,
/// service-name patterns and iceoryx2 service settings as one JSON object (see the module docs for the shape). Pure: computed from
/// `guvsort_proto`, nothing read from disk.
pub fn layout_json() -> Value {
    let mut v = json!({
        "proto_version": PROTO_VERSION,
        "max_points": MAX_POINTS,
        "max_classes": MAX_CLASSES,
        "max_reasons": MAX_REASONS,
        "max_drop_reasons": MAX_DROP_REASONS,
        "instrument_id_len": INSTRUMENT_ID_LEN,
        "types": layouts().iter().map(type_json).collect::<Vec<_>>(),
        "enums": {
            "ReasonCode": codes(ReasonCode::ALL, ReasonCode::name, |c| u64::from(c.code())),
            "DropReason": codes(DropReason::ALL, DropReason::name, |c| u64::from(c.code())),
            "Verdict": codes(Verdict::ALL, Verdict::name, |c| u64::from(c.code())),
            "MediumCode": codes(MediumCode::ALL, MediumCode::name, |c| u64::from(c.code())),
        },
        "flags": {
            "decision_flags": {
                "HAS_LN_K": decision_flags::HAS_LN_K,
                "HAS_DEFORM": decision_flags::HAS_DEFORM,
                "HAS_AREA": decision_flags::HAS_AREA,
                "HAS_POSTERIOR": decision_flags::HAS_POSTERIOR,
            },
            "class_flags": {
                "VALID": class_flags::VALID,
                "CI_LO_UNBOUNDED": class_flags::CI_LO_UNBOUNDED,
                "CI_HI_UNBOUNDED": class_flags::CI_HI_UNBOUNDED,
                "NO_DIRECT_MEDIAN": class_flags::NO_DIRECT_MEDIAN,
            },
        },
        "services": services_json(),
    });
    if let Some(q) = iceoryx2_qos_json() {
        v["iceoryx2_qos"] = q;
    }
    v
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
    for t in layouts() {
        let _ = writeln!(s);
        let _ = writeln!(
            s,
            "### `{}` — `{}`, {} bytes, align {}",
            t.name, t.type_name, t.size, t.align
        );
        let _ = writeln!(s);
        let _ = writeln!(s, "| offset | field | size | type | unit |");
        let _ = writeln!(s, "|---:|---|---:|---|---|");
        for f in &t.fields {
            let _ = writeln!(
                s,
                "| {} | `{}` | {} | `{}` | {} |",
                f.offset, f.name, f.size, f.ty, f.unit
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

    /// `GUVSORT_BLESS=1 cargo test --lib cli::proto` rewrites the section instead.
    #[test]
    fn readme_layout_table_is_the_generated_one() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/proto/README.md");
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

    #[test]
    fn run_needs_layout() {
        assert!(run(&ProtoArgs::default()).is_err());
        assert!(run(&ProtoArgs {
            layout: true,
            json: true
        })
        .is_ok());
    }
}
