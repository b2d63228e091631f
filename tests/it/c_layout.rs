//! The C header `proto/include/guvsort_proto.h` describes the same bytes as the Rust
//! wire types.
//!
//! Why: C/C++ acquisition code links nothing from Rust, and iceoryx2 would accept a
//! struct with the right size but shuffled fields. So this test asks the C compiler what
//! it made of the header — `sizeof`, `_Alignof`, `offsetof`, and each field's element
//! type (via `_Generic`) and element count — and compares every number with
//! `guvsort_proto::layouts()`. It also compares the header's type-name strings,
//! `GUVSORT_PROTO_VERSION`, array capacities, enum constants, flag bits, service-name
//! patterns and iceoryx2 service settings with the Rust definitions, and compiles the header as C++ (if a C++ compiler exists) so that C++
//! users are not broken by C-only constructs.
//!
//! The C program is generated from `layouts()` (which expressions to print), but every
//! number compared comes from the compiler, never from the generator.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

use guvsort_proto::layout::layout_json;
use guvsort_proto::layouts;

fn header_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("proto/include")
}

/// C spelling of a Rust field name (`class` is a C++ keyword).
fn c_field(name: &str) -> &str {
    if name == "class" {
        "class_"
    } else {
        name
    }
}

/// `MeasurementInfo` -> `MEASUREMENT_INFO`, `PointU16` -> `POINT_U16`.
fn upper_snake(name: &str) -> String {
    let mut s = String::new();
    let cs: Vec<char> = name.chars().collect();
    for (i, &c) in cs.iter().enumerate() {
        let boundary = i > 0 && c.is_ascii_uppercase() && !cs[i - 1].is_ascii_uppercase();
        if boundary {
            s.push('_');
        }
        s.push(c.to_ascii_uppercase());
    }
    s
}

/// Rust `Verdict::NoSort` / `ReasonCode::NOT_TARGET` -> header constant.
fn enum_constant(enum_name: &str, variant: &str) -> String {
    let prefix = match enum_name {
        "ReasonCode" => "GUVSORT_REASON_",
        "DropReason" => "GUVSORT_DROP_",
        "Verdict" => "GUVSORT_VERDICT_",
        "MediumCode" => "GUVSORT_MEDIUM_",
        "MeasurementState" => "GUVSORT_MEASUREMENT_",
        "MeasurementField" => "GUVSORT_FIELD_",
        other => panic!("enum {other} has no header mapping; add one to the header and here"),
    };
    let v = if variant.chars().any(|c| c.is_ascii_lowercase()) {
        upper_snake(variant)
    } else {
        variant.to_owned()
    };
    format!("{prefix}{v}")
}

/// (element type, count) of a Rust layout type string: `u16` -> (u16, 1),
/// `[PointU16; 4096]` -> (PointU16, 4096).
fn element(ty: &str) -> (&str, usize) {
    match ty.strip_prefix('[').and_then(|t| t.strip_suffix(']')) {
        Some(inner) => {
            let (e, n) = inner.split_once(';').expect("[T; N]");
            (e.trim(), n.trim().parse().expect("array length"))
        }
        None => (ty, 1),
    }
}

/// The header's macro prefix of a flag set of the layout JSON.
fn flag_prefix(group: &str) -> &'static str {
    match group {
        "decision_flags" => "GUVSORT_DECISION_",
        "class_flags" => "GUVSORT_CLASS_",
        "contour_event_flags" => "GUVSORT_EVENT_FLAG_",
        "measurement_fields" => "GUVSORT_MFIELD_",
        "status_flags" => "GUVSORT_STATUS_",
        other => panic!("flag set {other} has no header mapping; add one to the header and here"),
    }
}

fn c_program() -> String {
    let mut p = String::new();
    p.push_str(
        r#"#include <stdio.h>
#include "guvsort_proto.h"
#define TY(x) _Generic((x), \
    uint8_t: "u8", int8_t: "i8", uint16_t: "u16", int16_t: "i16", \
    uint32_t: "u32", int32_t: "i32", uint64_t: "u64", int64_t: "i64", \
    float: "f32", double: "f64", \
    guvsort_PointU16: "PointU16", guvsort_ClassStats: "ClassStats", \
    guvsort_ModelChange: "ModelChange", \
    default: "?")
int main(void) {
"#,
    );
    for t in layouts() {
        let ct = format!("guvsort_{}", t.name);
        let _ = writeln!(
            p,
            "  printf(\"T %s %zu %zu %s\\n\", \"{}\", sizeof({ct}), (size_t)_Alignof({ct}), GUVSORT_TYPE_NAME_{});",
            t.name,
            upper_snake(t.name)
        );
        for f in &t.fields {
            let cf = c_field(f.name);
            let (elem_expr, count_expr) = if f.ty.starts_with('[') {
                (
                    format!("((({ct}*)0)->{cf}[0])"),
                    format!("(sizeof((({ct}*)0)->{cf}) / sizeof((({ct}*)0)->{cf}[0]))"),
                )
            } else {
                (format!("((({ct}*)0)->{cf})"), "(size_t)1".to_owned())
            };
            let _ = writeln!(
                p,
                "  printf(\"F %s %s %zu %zu %s %zu\\n\", \"{}\", \"{}\", offsetof({ct}, {cf}), sizeof((({ct}*)0)->{cf}), TY({elem_expr}), {count_expr});",
                t.name, f.name
            );
        }
    }
    for (k, m) in [
        ("proto_version", "GUVSORT_PROTO_VERSION"),
        ("max_points", "GUVSORT_MAX_POINTS"),
        ("max_classes", "GUVSORT_MAX_CLASSES"),
        ("max_reasons", "GUVSORT_MAX_REASONS"),
        ("max_drop_reasons", "GUVSORT_MAX_DROP_REASONS"),
        ("instrument_id_len", "GUVSORT_INSTRUMENT_ID_LEN"),
    ] {
        let _ = writeln!(p, "  printf(\"C {k} %lld\\n\", (long long)({m}));");
    }
    let j = layout_json();
    for (enum_name, codes) in j["enums"].as_object().unwrap() {
        for (variant, _) in codes.as_object().unwrap() {
            let c = enum_constant(enum_name, variant);
            let _ = writeln!(
                p,
                "  printf(\"E {enum_name} {variant} %lld\\n\", (long long)({c}));"
            );
        }
    }
    for (group, bits) in j["flags"].as_object().unwrap() {
        let prefix = flag_prefix(group);
        for (bit, _) in bits.as_object().unwrap() {
            let _ = writeln!(
                p,
                "  printf(\"B {group} {bit} %lld\\n\", (long long)({prefix}{bit}));"
            );
        }
    }
    // Service names: the header's printf patterns applied to a prefix and an instrument.
    let _ = writeln!(
        p,
        "  printf(\"S default_prefix %s\\n\", GUVSORT_DEFAULT_PREFIX);"
    );
    for kind in [
        "events",
        "measurements",
        "decisions",
        "population",
        "measurement_status",
    ] {
        let m = format!("GUVSORT_SERVICE_{}_FMT", kind.to_ascii_uppercase());
        let _ = writeln!(
            p,
            "  printf(\"S {kind} \"); printf({m}, \"lab/guvsort\", \"inst-1\"); printf(\"\\n\");"
        );
    }
    for part in ["iceoryx2_qos", "iceoryx2_event"] {
        for (svc, settings) in j[part].as_object().unwrap() {
            for (k, _) in settings.as_object().unwrap() {
                let m = format!(
                    "GUVSORT_IOX_{}_{}",
                    svc.to_ascii_uppercase(),
                    k.to_ascii_uppercase()
                );
                let _ = writeln!(
                    p,
                    "  printf(\"Q {part} {svc} {k} %lld\\n\", (long long)({m}));"
                );
            }
        }
    }
    p.push_str("  return 0;\n}\n");
    p
}

fn run_ok(cmd: &mut Command) -> String {
    let out = cmd
        .output()
        .unwrap_or_else(|e| panic!("cannot run {cmd:?}: {e}"));
    assert!(
        out.status.success(),
        "{cmd:?} failed ({}):\n{}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

#[test]
fn c_compiler_sees_the_rust_layout() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("layout.c");
    let exe = dir.path().join("layout");
    std::fs::write(&src, c_program()).unwrap();
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".to_owned());
    run_ok(
        Command::new(&cc)
            .args(["-std=c11", "-Wall", "-Wextra", "-Werror", "-pedantic", "-I"])
            .arg(header_dir())
            .arg(&src)
            .arg("-o")
            .arg(&exe),
    );
    let out = run_ok(&mut Command::new(&exe));

    let j = layout_json();
    let mut checked_fields = 0;
    let mut types_seen = Vec::new();
    let mut checked_consts = 0;
    let mut checked_services = 0;
    let mut checked_qos = 0;
    for line in out.lines() {
        let w: Vec<&str> = line.split(' ').collect();
        match w[0] {
            "T" => {
                let t = layouts().into_iter().find(|t| t.name == w[1]).unwrap();
                assert_eq!(
                    (
                        w[2].parse::<usize>().unwrap(),
                        w[3].parse::<usize>().unwrap(),
                        w[4]
                    ),
                    (t.size, t.align, t.type_name),
                    "C {} (size, align, type name)",
                    t.name
                );
                types_seen.push(t.name);
            }
            "F" => {
                let t = layouts().into_iter().find(|t| t.name == w[1]).unwrap();
                let f = t.fields.iter().find(|f| f.name == w[2]).unwrap();
                let (elem, count) = element(f.ty);
                assert_eq!(
                    (
                        w[3].parse::<usize>().unwrap(),
                        w[4].parse::<usize>().unwrap(),
                        w[5],
                        w[6].parse::<usize>().unwrap()
                    ),
                    (f.offset, f.size, elem, count),
                    "C {}.{} (offset, size, element type, count)",
                    t.name,
                    f.name
                );
                checked_fields += 1;
            }
            "C" => {
                assert_eq!(
                    j[w[1]].as_i64().unwrap(),
                    w[2].parse::<i64>().unwrap(),
                    "constant {}",
                    w[1]
                );
                checked_consts += 1;
            }
            "E" => {
                assert_eq!(
                    j["enums"][w[1]][w[2]].as_i64().unwrap(),
                    w[3].parse::<i64>().unwrap(),
                    "{}::{}",
                    w[1],
                    w[2]
                );
                checked_consts += 1;
            }
            "B" => {
                assert_eq!(
                    j["flags"][w[1]][w[2]].as_i64().unwrap(),
                    w[3].parse::<i64>().unwrap(),
                    "{}::{}",
                    w[1],
                    w[2]
                );
                checked_consts += 1;
            }
            "S" => {
                let want = if w[1] == "default_prefix" {
                    guvsort::transport::DEFAULT_PREFIX.to_owned()
                } else {
                    let n = guvsort::transport::ServiceNames::new("lab/guvsort", "inst-1").unwrap();
                    match w[1] {
                        "events" => n.events,
                        "measurements" => n.measurements,
                        "decisions" => n.decisions,
                        "population" => n.population,
                        "measurement_status" => n.measurement_status,
                        other => panic!("service {other}"),
                    }
                };
                assert_eq!(w[2], want, "service name {}", w[1]);
                checked_services += 1;
            }
            "Q" => {
                let v = &j[w[1]][w[2]][w[3]];
                let want = v.as_i64().or_else(|| v.as_bool().map(i64::from)).unwrap();
                assert_eq!(
                    w[4].parse::<i64>().unwrap(),
                    want,
                    "iceoryx2 {} {}",
                    w[2],
                    w[3]
                );
                checked_qos += 1;
            }
            other => panic!("unexpected line {other:?}"),
        }
    }
    let ls = layouts();
    assert_eq!(types_seen, ls.iter().map(|t| t.name).collect::<Vec<_>>());
    assert_eq!(
        checked_fields,
        ls.iter().map(|t| t.fields.len()).sum::<usize>()
    );
    assert!(
        checked_consts > 30,
        "only {checked_consts} constants compared"
    );
    assert_eq!(checked_services, 6, "service names compared");
    let settings: usize = ["iceoryx2_qos", "iceoryx2_event"]
        .iter()
        .flat_map(|p| j[p].as_object().unwrap().values())
        .map(|v| v.as_object().unwrap().len())
        .sum();
    assert_eq!(checked_qos, settings, "iceoryx2 settings compared");
    assert!(
        checked_qos >= 35,
        "every setting of 5 publish-subscribe and 1 event service"
    );
}

/// The other way round: every flag bit the header defines is one of proto's, with the
/// same value (a bit only C knows would be as wrong as a missing one).
#[test]
fn header_flag_lists_equal_proto() {
    let header = std::fs::read_to_string(header_dir().join("guvsort_proto.h")).unwrap();
    let j = layout_json();
    for (group, bits) in j["flags"].as_object().unwrap() {
        let prefix = flag_prefix(group);
        let mut in_header: Vec<(String, u64)> = header
            .lines()
            .filter_map(|l| l.strip_prefix("#define "))
            .filter_map(|l| l.strip_prefix(prefix))
            .filter_map(|l| {
                let (name, val) = l.split_once(' ')?;
                let shift = val.trim().strip_prefix("(1u << ")?.strip_suffix(')')?;
                Some((name.to_owned(), 1u64 << shift.parse::<u32>().ok()?))
            })
            .collect();
        in_header.sort();
        let mut want: Vec<(String, u64)> = bits
            .as_object()
            .unwrap()
            .iter()
            .map(|(k, v)| (k.clone(), v.as_u64().unwrap()))
            .collect();
        want.sort();
        assert_eq!(
            in_header, want,
            "{group}: header {prefix}* vs guvsort_proto"
        );
    }
    // And every enum constant of the header is one of proto's.
    for (name, prefix) in [
        ("MeasurementState", "GUVSORT_MEASUREMENT_"),
        ("MeasurementField", "GUVSORT_FIELD_"),
        ("ReasonCode", "GUVSORT_REASON_"),
        ("DropReason", "GUVSORT_DROP_"),
    ] {
        let n = header
            .lines()
            .filter(|l| l.trim_start().starts_with(prefix) && l.contains(" = "))
            .count();
        assert_eq!(
            n,
            j["enums"][name].as_object().unwrap().len(),
            "{name}: enum constants in the header"
        );
    }
}

#[test]
fn header_enum_counts_match() {
    // The *_COUNT macros let C code size tables; they must follow the Rust enums. The
    // compiler evaluates them, so they go through the same print-and-compare path.
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("counts.c");
    let exe = dir.path().join("counts");
    std::fs::write(
        &src,
        "#include <stdio.h>\n#include \"guvsort_proto.h\"\nint main(void){printf(\"%d %d %d %d %d %d\\n\", \
         GUVSORT_REASON_COUNT, GUVSORT_DROP_REASON_COUNT, GUVSORT_VERDICT_COUNT, GUVSORT_MEDIUM_COUNT, \
         GUVSORT_MEASUREMENT_STATE_COUNT, GUVSORT_MEASUREMENT_FIELD_COUNT);return 0;}\n",
    )
    .unwrap();
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".to_owned());
    run_ok(
        Command::new(&cc)
            .args(["-std=c11", "-I"])
            .arg(header_dir())
            .arg(&src)
            .arg("-o")
            .arg(&exe),
    );
    let out = run_ok(&mut Command::new(&exe));
    let got: Vec<usize> = out.split_whitespace().map(|s| s.parse().unwrap()).collect();
    use guvsort_proto::{
        DropReason, MeasurementField, MeasurementState, MediumCode, ReasonCode, Verdict,
    };
    assert_eq!(
        got,
        vec![
            ReasonCode::COUNT,
            DropReason::COUNT,
            Verdict::COUNT,
            MediumCode::COUNT,
            MeasurementState::COUNT,
            MeasurementField::COUNT
        ]
    );
}

#[test]
fn header_compiles_as_cpp() {
    let cxx = std::env::var("CXX").ok().or_else(|| {
        ["c++", "g++", "clang++"]
            .into_iter()
            .find(|c| Command::new(c).arg("--version").output().is_ok())
            .map(str::to_owned)
    });
    let Some(cxx) = cxx else {
        println!("SKIPPED: no C++ compiler (c++, g++, clang++) found and CXX not set");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("use.cpp");
    let exe = dir.path().join("use");
    // Uses the types the way a C++ gate would, so that the header is not only parsed but
    // its static_asserts and constants work in C++ too.
    std::fs::write(
        &src,
        r#"#include "guvsort_proto.h"
#include <cstdio>
#include <cstring>
int main() {
    guvsort_SortDecision d;
    std::memset(&d, 0, sizeof d);
    d.version = GUVSORT_PROTO_VERSION;
    d.verdict = GUVSORT_VERDICT_SORT;
    d.class_ = -1;
    static_assert(sizeof(guvsort_ContourEvent) == 16424, "event size");
    std::printf("%zu %s\n", sizeof d, GUVSORT_TYPE_NAME_SORT_DECISION);
    return d.verdict == 1 ? 0 : 1;
}
"#,
    )
    .unwrap();
    run_ok(
        Command::new(&cxx)
            .args([
                "-std=c++11",
                "-Wall",
                "-Wextra",
                "-Werror",
                "-pedantic",
                "-I",
            ])
            .arg(header_dir())
            .arg(&src)
            .arg("-o")
            .arg(&exe),
    );
    let out = run_ok(&mut Command::new(&exe));
    assert_eq!(out.trim(), "72 guvsort.SortDecision.v2");
}
