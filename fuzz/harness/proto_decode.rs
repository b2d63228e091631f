//! `proto_decode`: every `Wire::from_bytes` of every guvsort-proto message on arbitrary bytes.
//!
//! Input: one selector byte, then the payload. The payload is decoded as-is (almost
//! always a `Length` error, which is checked to name the right sizes), and also cut
//! or zero-padded to the exact size of the selected type with the version field
//! forced to `PROTO_VERSION` half of the time, so the fuzzer reaches the validation of
//! `n_points` / `n_classes` and the accessors. On `Ok`: re-encoding gives back the
//! exact input bytes, and every accessor stays in bounds.
use guvsort_proto::{
    ContourEvent, DropReason, MeasurementInfo, PopulationReport, PopulationSummary, ReasonCode,
    SortDecision, Wire, WireError, MAX_CLASSES, MAX_POINTS, PROTO_VERSION,
};

fn check<T: Wire + core::fmt::Debug>(bytes: &[u8], extra: impl Fn(&T)) {
    match T::from_bytes(bytes) {
        Ok(v) => {
            assert_eq!(bytes.len(), size_of::<T>());
            assert_eq!(v.as_bytes(), bytes, "{}: re-encoding differs", T::TYPE_NAME);
            assert_eq!(v.version(), PROTO_VERSION);
            v.validate().expect("a decoded value validates");
            // Round trip through the re-encoded bytes.
            let w = T::from_bytes(v.as_bytes()).expect("re-encoded bytes decode");
            assert_eq!(w.as_bytes(), bytes);
            extra(&v);
        }
        Err(e) => {
            // The error names the type and, for lengths, both sizes.
            let msg = e.to_string();
            assert!(!msg.is_empty());
            match e {
                WireError::Length {
                    type_name,
                    expected,
                    got,
                } => {
                    assert_eq!(type_name, T::TYPE_NAME);
                    assert_eq!(expected, size_of::<T>());
                    assert_eq!(got, bytes.len());
                    assert_ne!(got, expected);
                }
                WireError::Version { got, .. } => assert_ne!(got, PROTO_VERSION),
                WireError::TooManyPoints { got } => assert!(got as usize > MAX_POINTS),
                WireError::TooManyClasses { got } => assert!(got as usize > MAX_CLASSES),
                _ => {}
            }
        }
    }
}

fn measurement(v: &MeasurementInfo) {
    let _ = v.medium();
    if let Some(id) = v.instrument_id() {
        assert!(id.is_ascii() && id.len() <= v.instrument_id.len() && !id.contains('\0'));
    }
}

fn event(v: &ContourEvent) {
    assert_eq!(v.points().len(), v.n_points as usize);
    let mut c = *v;
    let pts: Vec<(u16, u16)> = v.points().iter().map(|p| (p.x, p.y)).collect();
    c.set_points(&pts).expect("at most MAX_POINTS");
    assert_eq!(
        c.as_bytes(),
        v.as_bytes(),
        "set_points of the same points changes nothing"
    );
}

fn decision(v: &SortDecision) {
    let _ = (v.verdict(), v.reason());
    let mut d = *v;
    d.set_ln_k(v.ln_k());
    if let Some(x) = v.ln_k() {
        if x.is_finite() {
            assert_eq!(d.ln_k().map(f64::to_bits), Some(x.to_bits()));
        } else {
            assert_eq!(d.ln_k(), None, "a non-finite ln K is never re-sent");
        }
    }
}

fn report(v: &PopulationReport) {
    assert_eq!(v.classes().len(), v.n_classes as usize);
    for &r in ReasonCode::ALL {
        let _ = v.decisions_for(r);
    }
    for &r in DropReason::ALL {
        let _ = v.drops_for(r);
    }
    let s = PopulationSummary::from(v);
    assert!(s.classes.len() <= v.classes().len());
}

/// `bytes` cut or zero-padded to `n`, version forced to PROTO_VERSION if `fix`.
fn sized(bytes: &[u8], n: usize, fix: bool) -> Vec<u8> {
    let mut b = bytes[..bytes.len().min(n)].to_vec();
    b.resize(n, 0);
    if fix {
        b[..2].copy_from_slice(&PROTO_VERSION.to_le_bytes());
    }
    b
}

/// The whole check of one input.
pub fn run(data: &[u8]) {
    let Some((&sel, payload)) = data.split_first() else {
        return;
    };
    let fix = sel & 0x80 != 0;
    match sel & 0x03 {
        0 => {
            check::<MeasurementInfo>(payload, measurement);
            check::<MeasurementInfo>(
                &sized(payload, size_of::<MeasurementInfo>(), fix),
                measurement,
            );
        }
        1 => {
            check::<ContourEvent>(payload, event);
            check::<ContourEvent>(&sized(payload, size_of::<ContourEvent>(), fix), event);
        }
        2 => {
            check::<SortDecision>(payload, decision);
            check::<SortDecision>(&sized(payload, size_of::<SortDecision>(), fix), decision);
        }
        _ => {
            check::<PopulationReport>(payload, report);
            check::<PopulationReport>(&sized(payload, size_of::<PopulationReport>(), fix), report);
        }
    }
}
