//! Unit tests of the wire types: byte layouts, round trips through the raw bytes, the
//! enum and flag tables, and the contract data.

use super::*;

fn sample_event() -> ContourEvent {
    let mut e = ContourEvent::new(7, 42, 1_000_000_123, 99);
    let pts: Vec<(u16, u16)> = (0..300u16).map(|i| (i, 1000 - i)).collect();
    e.set_points(&pts).unwrap();
    e
}

#[test]
fn event_bytes_round_trip() {
    let e = sample_event();
    let bytes = e.as_bytes();
    assert_eq!(bytes.len(), 16_424);
    let back = ContourEvent::from_bytes(bytes).unwrap();
    assert_eq!(back, e);
    assert_eq!(back.points().len(), 300);
    assert_eq!(back.points()[299], PointU16 { x: 299, y: 701 });
}

#[test]
fn from_bytes_accepts_unaligned_input() {
    let d = SortDecision::new(&sample_event(), Verdict::Sort, ReasonCode::SORT);
    let mut buf = vec![0u8; size_of::<SortDecision>() + 1];
    buf[1..].copy_from_slice(d.as_bytes());
    assert_eq!(SortDecision::from_bytes(&buf[1..]).unwrap(), d);
}

#[test]
fn layout_is_little_endian_at_documented_offsets() {
    let e = sample_event();
    let b = e.as_bytes();
    assert_eq!(u16::from_le_bytes([b[0], b[1]]), PROTO_VERSION);
    assert_eq!(u32::from_le_bytes(b[4..8].try_into().unwrap()), 7);
    assert_eq!(u64::from_le_bytes(b[8..16].try_into().unwrap()), 42);
    assert_eq!(u32::from_le_bytes(b[32..36].try_into().unwrap()), 300);
    // point 1 = (1, 999) at 40 + 4
    assert_eq!(u16::from_le_bytes([b[44], b[45]]), 1);
    assert_eq!(u16::from_le_bytes([b[46], b[47]]), 999);
}

#[test]
fn wrong_length_is_refused() {
    let e = sample_event();
    let b = e.as_bytes();
    assert_eq!(
        ContourEvent::from_bytes(&b[..b.len() - 1]),
        Err(WireError::Length {
            type_name: ContourEvent::TYPE_NAME,
            expected: 16_424,
            got: 16_423
        })
    );
    assert!(matches!(
        MeasurementInfo::from_bytes(&[]),
        Err(WireError::Length { got: 0, .. })
    ));
    let mut long = b.to_vec();
    long.push(0);
    assert!(matches!(
        ContourEvent::from_bytes(&long),
        Err(WireError::Length { .. })
    ));
}

#[test]
fn wrong_version_is_refused() {
    let mut d = SortDecision::new(&sample_event(), Verdict::NoSort, ReasonCode::NOT_TARGET);
    // A peer of the previous protocol (version 1) is refused, as is a newer one.
    for old_or_new in [1, PROTO_VERSION + 1] {
        d.version = old_or_new;
        assert_eq!(
            SortDecision::from_bytes(d.as_bytes()),
            Err(WireError::Version {
                type_name: SortDecision::TYPE_NAME,
                got: old_or_new
            })
        );
    }
    let mut m = MeasurementInfo::new(1, 0.34, 0.04, 20.0);
    m.version = 0;
    assert!(matches!(
        MeasurementInfo::from_bytes(m.as_bytes()),
        Err(WireError::Version { got: 0, .. })
    ));
}

#[test]
fn n_points_beyond_capacity_is_refused() {
    let mut e = sample_event();
    e.n_points = MAX_POINTS as u32 + 1;
    assert_eq!(
        ContourEvent::from_bytes(e.as_bytes()),
        Err(WireError::TooManyPoints { got: 4097 })
    );
    assert_eq!(e.points().len(), MAX_POINTS);
    let mut r = PopulationReport::new(1, 0, 0);
    r.n_classes = 9;
    assert_eq!(r.validate(), Err(WireError::TooManyClasses { got: 9 }));
}

#[test]
fn set_points_never_truncates() {
    let mut e = sample_event();
    let too_many = vec![(1u16, 2u16); MAX_POINTS + 1];
    assert_eq!(
        e.set_points(&too_many),
        Err(TooManyPoints {
            got: MAX_POINTS + 1
        })
    );
    assert_eq!(
        e,
        sample_event(),
        "a refused contour must leave the event unchanged"
    );
    let exactly = vec![(3u16, 4u16); MAX_POINTS];
    e.set_points(&exactly).unwrap();
    assert_eq!(e.points().len(), MAX_POINTS);
}

#[test]
fn reason_codes_are_stable() {
    let expected = [
        "SORT",
        "NOT_TARGET",
        "LOW_CONFIDENCE",
        "WARMUP",
        "REJECT_POROSITY",
        "REJECT_AREA",
        "REJECT_DEFORM",
        "REJECT_CONTOUR",
        "OUTSIDE_LAW_RANGE",
        "STIFF_CENSORED",
        "UNKNOWN_MEASUREMENT",
        "DEADLINE",
        "REJECT_TOO_MANY_POINTS",
        "REJECT_VERSION",
        "DUPLICATE_INDEX",
    ];
    assert_eq!(ReasonCode::COUNT, expected.len());
    for (i, name) in expected.iter().enumerate() {
        let c = ReasonCode::from_u16(i as u16).unwrap();
        assert_eq!(c.name(), *name);
        assert_eq!(c.code(), i as u16);
        assert_eq!(ReasonCode::from_name(name), Some(c));
    }
    assert_eq!(ReasonCode::from_u16(expected.len() as u16), None);
    assert_eq!(ReasonCode::from_u16(u16::MAX), None);
    assert_eq!(DropReason::from_repr(0), Some(DropReason::QUEUE_FULL));
    assert_eq!(DropReason::SHUTDOWN.name(), "SHUTDOWN");
    assert_eq!(DropReason::from_repr(200), None);
    assert_eq!(Verdict::from_repr(2), Some(Verdict::Reject));
    assert_eq!(MediumCode::from_repr(4), Some(MediumCode::Water));
}

#[test]
fn no_implicit_padding() {
    for t in layouts() {
        let sum: usize = t.fields.iter().map(|f| f.size).sum();
        assert_eq!(sum, t.size, "{} has implicit padding", t.name);
        let mut end = 0;
        for f in &t.fields {
            assert_eq!(f.offset, end, "{}.{} is not contiguous", t.name, f.name);
            end = f.offset + f.size;
        }
    }
}

/// A stranger reads meanings, not Rust: every field, enum value and flag bit has one,
/// every field holding codes names a set that exists, every array says what its index is.
#[test]
fn every_field_code_and_bit_has_a_meaning() {
    let sets = [
        "decision_flags",
        "class_flags",
        "contour_event_flags",
        "measurement_fields",
        "status_flags",
    ];
    let enums = [
        "ReasonCode",
        "DropReason",
        "Verdict",
        "MediumCode",
        "MeasurementState",
        "MeasurementField",
    ];
    for t in layouts() {
        assert!(!t.meaning.is_empty(), "{}", t.name);
        for f in &t.fields {
            assert!(f.meaning.len() > 3, "{}.{} has no meaning", t.name, f.name);
            if let Some(c) = f.codes {
                assert!(
                    sets.contains(&c) || enums.contains(&c),
                    "{}.{}: codes {c:?} is no set",
                    t.name,
                    f.name
                );
            }
            assert_eq!(
                f.ty.starts_with('['),
                f.index.is_some(),
                "{}.{}: an array says what its index means, a scalar has none",
                t.name,
                f.name
            );
        }
    }
    for r in ReasonCode::ALL {
        assert!(r.meaning().len() > 5, "{r}");
    }
    for m in MediumCode::ALL {
        assert!(!m.meaning().is_empty());
        assert_eq!(m.dclab_name().is_none(), *m == MediumCode::Unknown);
    }
    for b in DECISION_FLAGS
        .iter()
        .chain(CLASS_FLAGS)
        .chain(MEASUREMENT_FIELDS)
        .chain(STATUS_FLAGS)
    {
        assert!(b.value.is_power_of_two(), "{}", b.name);
        assert!(b.meaning().len() > 3, "{}", b.name);
    }
    assert_eq!(
        ReasonCode::DEADLINE.meaning().split_whitespace().next(),
        Some("The")
    );
    assert!(CONTRACTS.iter().any(|(k, _)| *k == "clock"));
}

/// The tables are the modules: a constant without a table row (or the reverse) would be
/// a bit the JSON and the mirrors do not know.
#[test]
fn flag_tables_are_the_module_constants() {
    let names = |t: &[FlagBit]| t.iter().map(|b| (b.name, b.value)).collect::<Vec<_>>();
    assert_eq!(
        names(CLASS_FLAGS),
        vec![
            ("VALID", u64::from(class_flags::VALID)),
            ("CI_LO_UNBOUNDED", u64::from(class_flags::CI_LO_UNBOUNDED)),
            ("CI_HI_UNBOUNDED", u64::from(class_flags::CI_HI_UNBOUNDED)),
            ("NO_DIRECT_MEDIAN", u64::from(class_flags::NO_DIRECT_MEDIAN)),
            ("NO_K_RUNNING", 16),
        ]
    );
    assert_eq!(DECISION_FLAGS.len(), 6);
    assert_eq!(decision_flags::LAW_STIFF_CENSORED, 1 << 9);
    assert!(CONTOUR_EVENT_FLAGS.is_empty());
}

#[test]
fn trimmed_event_payload_round_trips_and_wrong_lengths_are_refused() {
    let e = sample_event();
    let t = e.trimmed_bytes();
    assert_eq!(t.len(), 40 + 4 * 300);
    let mut back = ContourEvent::new(0, 0, 0, 0);
    back.copy_from_payload(t).unwrap();
    assert_eq!(
        back, e,
        "trimmed bytes carry the whole event (the rest of the slots were zero)"
    );
    let mut full = ContourEvent::new(0, 0, 0, 0);
    full.copy_from_payload(e.as_bytes()).unwrap();
    assert_eq!(full, e);
    let before = back;
    assert_eq!(
        back.copy_from_payload(&t[..t.len() - 4]),
        Err(WireError::TrimmedLength {
            n_points: 300,
            got: 40 + 4 * 299
        })
    );
    assert!(matches!(
        back.copy_from_payload(&t[..39]),
        Err(WireError::Length { got: 39, .. })
    ));
    let mut long = e.as_bytes().to_vec();
    long.push(0);
    assert!(matches!(
        back.copy_from_payload(&long),
        Err(WireError::Length { .. })
    ));
    assert_eq!(back, before, "a refused payload changes nothing");
    let empty = ContourEvent::new(1, 2, 3, 4);
    assert_eq!(empty.trimmed_bytes().len(), 40);
    // A shorter contour after a longer one: the old points do not linger.
    back.copy_from_payload(empty.trimmed_bytes()).unwrap();
    assert_eq!(back, empty);
}

#[test]
fn status_message_is_nul_padded_and_cut_at_a_character() {
    let mut st = MeasurementStatus::new(
        3,
        MeasurementState::REJECTED,
        MeasurementField::TEMPERATURE_C,
    );
    st.set_message("temperature_c is NaN");
    assert_eq!(st.message(), "temperature_c is NaN");
    assert_eq!(st.message[20], 0);
    let long = "é".repeat(200);
    st.set_message(&long);
    assert_eq!(st.message().len(), STATUS_MESSAGE_LEN / 2 * 2);
    assert!(st.message().chars().all(|c| c == 'é'));
    let back = MeasurementStatus::from_bytes(st.as_bytes()).unwrap();
    assert_eq!(
        (back.state(), back.field()),
        (
            Some(MeasurementState::REJECTED),
            Some(MeasurementField::TEMPERATURE_C)
        )
    );
}

#[test]
fn layouts_report_sizes_and_type_names() {
    let ls = layouts();
    let ev = ls.iter().find(|l| l.name == "ContourEvent").unwrap();
    assert_eq!(
        (ev.size, ev.align, ev.type_name),
        (16_424, 8, "guvsort.ContourEvent.v2")
    );
    let pts = ev.fields.iter().find(|f| f.name == "points").unwrap();
    assert_eq!((pts.offset, pts.size), (40, 4 * MAX_POINTS));
    let json = serde_json_like(&ls);
    assert!(json.contains("guvsort.PopulationReport.v2"));
}

// serde is a dependency, serde_json is not: check Serialize through Debug of a tiny
// serializer-free path (the derive compiling is the real check).
fn serde_json_like(ls: &[TypeLayout]) -> String {
    fn assert_ser<T: Serialize>(_: &T) {}
    assert_ser(&ls.to_vec());
    format!("{ls:?}")
}

#[test]
fn summary_maps_flags_to_options_and_names() {
    let mut r = PopulationReport::new(3, 5, 77);
    r.events_in = 10;
    r.decisions[ReasonCode::SORT.code() as usize] = 4;
    r.decisions[ReasonCode::WARMUP.code() as usize] = 6;
    r.decisions[31] = 1;
    r.drops[DropReason::QUEUE_FULL.code() as usize] = 2;
    r.n_classes = 2;
    r.classes[0] = ClassStats {
        flags: class_flags::VALID | class_flags::CI_HI_UNBOUNDED,
        _pad0: 0,
        n: 4,
        weight: 0.4,
        lnk_mean: -2.0,
        lnk_sd: 0.1,
        k_running: 0.135,
        k_ci_lo: 0.1,
        k_ci_hi: 0.0,
        k_direct_median: 0.13,
    };
    r.classes[1] = ClassStats {
        flags: class_flags::VALID | class_flags::NO_DIRECT_MEDIAN | class_flags::NO_K_RUNNING,
        ..Default::default()
    };
    let s = PopulationSummary::from(&r);
    assert_eq!(
        s.decisions,
        vec![
            ("SORT".into(), 4),
            ("WARMUP".into(), 6),
            ("CODE_31".into(), 1)
        ]
    );
    assert_eq!(s.drops, vec![("QUEUE_FULL".into(), 2)]);
    assert_eq!(s.classes.len(), 2);
    assert_eq!(s.classes[0].k_ci_lo, Some(0.1));
    assert_eq!(s.classes[0].k_ci_hi, None);
    assert_eq!(s.classes[1].k_direct_median, None);
    assert_eq!(s.classes[0].k_running, Some(0.135));
    assert_eq!(
        s.classes[1].k_running, None,
        "NO_K_RUNNING is None, not 0.0 N/m"
    );
}

#[test]
fn decision_ln_k_is_never_nan_on_the_wire() {
    let mut d = SortDecision::new(&sample_event(), Verdict::Reject, ReasonCode::REJECT_AREA);
    assert_eq!(d.ln_k(), None);
    d.set_ln_k(Some(-2.5));
    assert_eq!(d.ln_k(), Some(-2.5));
    d.set_ln_k(Some(f64::NAN));
    assert_eq!(
        (d.ln_k(), d.ln_k, d.flags & decision_flags::HAS_LN_K),
        (None, 0.0, 0)
    );
    assert_eq!(d.acq_timestamp_ns, 1_000_000_123);
    assert_eq!(d.reason(), Some(ReasonCode::REJECT_AREA));
}

#[test]
fn instrument_id_is_nul_padded_ascii() {
    let mut m = MeasurementInfo::new(1, 0.34, 0.04, 20.0);
    m.set_instrument_id("AcCellerator-7").unwrap();
    assert_eq!(m.instrument_id(), Some("AcCellerator-7"));
    assert_eq!(m.instrument_id[14], 0);
    assert!(m.set_instrument_id("ä").is_err());
    assert!(m.set_instrument_id(&"x".repeat(33)).is_err());
    assert_eq!(m.instrument_id(), Some("AcCellerator-7"));
    // NaN travels intact for "unknown"
    let back = MeasurementInfo::from_bytes(m.as_bytes()).unwrap();
    assert!(back.temperature_c.is_nan());
}

#[cfg(feature = "iceoryx2")]
#[test]
fn iceoryx2_type_names_match_wire_names() {
    use iceoryx2::prelude::ZeroCopySend;
    unsafe {
        assert_eq!(
            <ContourEvent as ZeroCopySend>::type_name(),
            ContourEvent::TYPE_NAME
        );
        assert_eq!(
            <MeasurementInfo as ZeroCopySend>::type_name(),
            MeasurementInfo::TYPE_NAME
        );
        assert_eq!(
            <SortDecision as ZeroCopySend>::type_name(),
            SortDecision::TYPE_NAME
        );
        assert_eq!(
            <PopulationReport as ZeroCopySend>::type_name(),
            PopulationReport::TYPE_NAME
        );
        assert_eq!(
            <PointU16 as ZeroCopySend>::type_name(),
            "guvsort.PointU16.v2"
        );
        assert_eq!(
            <ClassStats as ZeroCopySend>::type_name(),
            "guvsort.ClassStats.v2"
        );
        assert_eq!(
            <MeasurementStatus as ZeroCopySend>::type_name(),
            MeasurementStatus::TYPE_NAME
        );
        assert_eq!(
            <ModelChange as ZeroCopySend>::type_name(),
            "guvsort.ModelChange.v2"
        );
        assert_eq!(
            <GateTrigger as ZeroCopySend>::type_name(),
            GateTrigger::TYPE_NAME
        );
    }
}

#[test]
fn copy_from_bytes_checks_length_only() {
    let src = sample_event();
    let mut dst = ContourEvent::new(0, 0, 0, 0);
    dst.copy_from_bytes(src.as_bytes()).unwrap();
    assert_eq!(dst, src);
    let mut bad = src;
    bad.version = 9;
    dst.copy_from_bytes(bad.as_bytes()).unwrap();
    assert_eq!(
        dst.validate(),
        Err(WireError::Version {
            type_name: ContourEvent::TYPE_NAME,
            got: 9
        })
    );
    let before = dst;
    assert!(matches!(
        dst.copy_from_bytes(&[0u8; 3]),
        Err(WireError::Length { got: 3, .. })
    ));
    assert_eq!(dst, before);
}
