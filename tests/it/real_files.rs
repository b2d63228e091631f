//! Real Shape-In files: features computed from stored contours, or from contours
//! traced from the stored masks, must reproduce the values Shape-In stored; the
//! metadata must be read; broken files must give clear errors.
//!
//! The files live beside the repository (`../shared/data/rtdc/`), not in it.

use guvsort::features::{FeatureExtractor, Features};
use guvsort::geometry::Point;
use guvsort::io::{AttrValue, ContourSource, IoError, RtdcFile};
use guvsort::trace::Tracer;
use std::path::{Path, PathBuf};

const DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data/rtdc/");

fn path(name: &str) -> PathBuf {
    Path::new(DIR).join(name)
}

fn col(f: &RtdcFile, name: &str) -> Vec<f64> {
    f.feature(name)
        .unwrap()
        .unwrap_or_else(|| panic!("{} has no events/{name}", f.path().display()))
}

/// Maximum deviations found, printed with `--nocapture` for the report.
#[derive(Default, Debug)]
struct MaxDev {
    deform_abs: f64,
    area_rel: f64,
    area_ratio_abs: f64,
    pos_x_abs: f64,
    size_x_abs: f64,
    area_msd_abs: f64,
}

/// Computes features for every event and checks them against the stored columns.
/// `area_um` is compared where stored, else `area_cvx · px²` against the stored
/// `area_cvx · px²` (relative, so the same as comparing `area_cvx`).
fn check_features(name: &str) -> (MaxDev, usize) {
    let mut f = RtdcFile::open(&path(name)).unwrap();
    let px = f.meta().pixel_size_um.unwrap();
    let n = f.len();
    assert!(n > 0);
    let deform = col(&f, "deform");
    let area_ratio = col(&f, "area_ratio");
    let pos_x = col(&f, "pos_x");
    let size_x = col(&f, "size_x");
    let area_msd = f.feature("area_msd").unwrap();
    let area_um = f.feature("area_um").unwrap();
    let area_cvx = f.feature("area_cvx").unwrap();
    assert!(area_um.is_some() || area_cvx.is_some());
    let mut fx = FeatureExtractor::new();
    let mut c: Vec<Point> = Vec::new();
    let mut d = MaxDev::default();
    for i in 0..n {
        f.contour(i, &mut c).unwrap();
        let g: Features = fx.compute(&c, px).unwrap();
        let ctx = format!("{name} event {i}");
        let dev = (g.deform - deform[i]).abs();
        assert!(
            dev <= 1e-6,
            "{ctx}: deform {} vs stored {}",
            g.deform,
            deform[i]
        );
        d.deform_abs = d.deform_abs.max(dev);
        let (got, want) = match (&area_um, &area_cvx) {
            (Some(a), _) => (g.area_um, a[i]),
            (None, Some(a)) => (g.area_cvx * px * px, a[i] * px * px),
            _ => unreachable!(),
        };
        let rel = ((got - want) / want).abs();
        assert!(rel <= 1e-6, "{ctx}: area {got} vs stored {want}");
        d.area_rel = d.area_rel.max(rel);
        if let Some(a) = &area_cvx {
            let rel = ((g.area_cvx - a[i]) / a[i]).abs();
            assert!(
                rel <= 1e-6,
                "{ctx}: area_cvx {} vs stored {}",
                g.area_cvx,
                a[i]
            );
        }
        let dev = (g.area_ratio - area_ratio[i]).abs();
        assert!(
            dev <= 1e-6,
            "{ctx}: area_ratio {} vs stored {}",
            g.area_ratio,
            area_ratio[i]
        );
        d.area_ratio_abs = d.area_ratio_abs.max(dev);
        let dev = (g.pos_x - pos_x[i]).abs();
        assert!(
            dev <= 1e-5,
            "{ctx}: pos_x {} vs stored {}",
            g.pos_x,
            pos_x[i]
        );
        d.pos_x_abs = d.pos_x_abs.max(dev);
        let dev = (g.size_x - size_x[i]).abs();
        assert!(
            dev <= 1e-5,
            "{ctx}: size_x {} vs stored {}",
            g.size_x,
            size_x[i]
        );
        d.size_x_abs = d.size_x_abs.max(dev);
        if let Some(a) = &area_msd {
            let dev = (g.area_msd - a[i]).abs();
            // Half-pixel areas are exact in float32.
            assert_eq!(g.area_msd, a[i], "{ctx}: area_msd");
            d.area_msd_abs = d.area_msd_abs.max(dev);
        }
    }
    eprintln!("{name}: {n} events, max deviations {d:?}");
    (d, n)
}

#[test]
fn reference_file_features_from_stored_contours() {
    let f = RtdcFile::open(&path("mask_contour_reference.rtdc")).unwrap();
    assert_eq!(f.source(), ContourSource::Contours);
    assert_eq!(f.len(), 8);
    let (_, n) = check_features("mask_contour_reference.rtdc");
    assert_eq!(n, 8);
}

#[test]
fn beads_features_from_traced_masks() {
    let f = RtdcFile::open(&path("calibration_beads.rtdc")).unwrap();
    assert_eq!(
        f.source(),
        ContourSource::Masks {
            width: 250,
            height: 80
        }
    );
    assert_eq!(f.len(), 7);
    assert_eq!(
        f.feature("area_um").unwrap(),
        None,
        "this file stores no area_um"
    );
    let (_, n) = check_features("calibration_beads.rtdc");
    assert_eq!(n, 7);
}

#[test]
fn traced_masks_reproduce_stored_contours() {
    let mut f = RtdcFile::open(&path("mask_contour_reference.rtdc")).unwrap();
    let area_msd = col(&f, "area_msd");
    let mut stored = Vec::new();
    let mut traced = Vec::new();
    let mut tracer = Tracer::new();
    let mut revisits = 0;
    for (i, &msd) in area_msd.iter().enumerate() {
        f.contour(i, &mut stored).unwrap();
        let mask = f.mask(i).unwrap().to_vec();
        let info = tracer.trace(&mask, 250, 80, &mut traced).unwrap();
        let set = |v: &[Point]| {
            let mut s = v.to_vec();
            s.sort();
            s.dedup();
            s
        };
        assert_eq!(set(&traced), set(&stored), "event {i}: vertex sets differ");
        // Same sequence, so the same shoelace area.
        assert_eq!(traced, stored, "event {i}: sequence differs");
        assert_eq!(guvsort::geometry::shoelace_area(&traced), msd, "event {i}");
        assert_eq!(info.other_blobs, 0);
        revisits += stored.len() - set(&stored).len();
        // The pixel count of the blob is not area_msd (SCIENCE §2).
        assert_eq!(info.blob_pixels, mask.iter().filter(|&&v| v != 0).count());
    }
    // Event 0 has 51 points on 49 pixels (one-pixel necks).
    f.contour(0, &mut stored).unwrap();
    assert_eq!(stored.len(), 51);
    assert!(revisits >= 2);
}

#[test]
fn metadata_is_read() {
    let a = RtdcFile::open(&path("mask_contour_reference.rtdc")).unwrap();
    let m = a.meta();
    assert!((m.pixel_size_um.unwrap() - 0.34).abs() < 1e-7);
    assert_eq!(m.channel_width_um, Some(20.0));
    assert!((m.flow_rate_ul_s.unwrap() - 0.19).abs() < 1e-7);
    assert_eq!(m.medium.as_deref(), Some("CellCarrier"));
    assert_eq!(m.chip_region.as_deref(), Some("channel"));
    assert_eq!(m.frame_rate_hz, Some(4000.0));
    assert_eq!(m.sample.as_deref(), Some("20180411_Hdf5_tests"));
    assert_eq!(m.temperature_c, None);
    assert_eq!(a.attrs()["experiment:event count"], AttrValue::Int(8));
    assert_eq!(
        a.attrs()["online_contour:no absdiff"],
        AttrValue::Bool(true)
    );
    assert_eq!(
        a.attrs()["online_filter:size_x soft limit"],
        AttrValue::Bool(false)
    );
    assert_eq!(
        a.attrs()["setup:identifier"],
        AttrValue::Str("ZMDD-AcC-8ecba5-cd57e2".into())
    );

    let b = RtdcFile::open(&path("calibration_beads.rtdc")).unwrap();
    let m = b.meta();
    assert!((m.pixel_size_um.unwrap() - 0.34).abs() < 1e-7);
    assert_eq!(m.channel_width_um, Some(20.0));
    assert!((m.flow_rate_ul_s.unwrap() - 0.06).abs() < 1e-7);
    assert_eq!(m.medium.as_deref(), Some("CellCarrierB"));
    assert_eq!(m.frame_rate_hz, Some(1600.0));
    assert_eq!(b.attrs()["imaging:roi size x"], AttrValue::Int(250));
    assert_eq!(
        b.attrs()["setup:software version"],
        AttrValue::Str("ShapeIn 2.0.5 | dclab 0.10.3".into())
    );
}

#[test]
fn feature_columns_of_any_numeric_type() {
    let a = RtdcFile::open(&path("mask_contour_reference.rtdc")).unwrap();
    let b = RtdcFile::open(&path("calibration_beads.rtdc")).unwrap();
    // float32 in one file, int64 in the other: both 1-based event indices.
    assert_eq!(col(&a, "index"), (1..=8).map(f64::from).collect::<Vec<_>>());
    assert_eq!(col(&b, "index"), (1..=7).map(f64::from).collect::<Vec<_>>());
    // float64 column.
    assert_eq!(col(&a, "volume").len(), 8);
    assert_eq!(col(&b, "size_x")[1], 6.8f32 as f64);
    let names = b.feature_names();
    assert!(names.iter().any(|n| n == "fl3_width"));
    assert!(!names
        .iter()
        .any(|n| n == "mask" || n == "image" || n == "trace"));
    assert_eq!(b.feature("no_such_feature").unwrap(), None);
    let e = b.feature("mask").unwrap_err();
    assert!(
        e.to_string().contains("events/mask") && e.to_string().contains("not a scalar feature"),
        "{e}"
    );
}

#[test]
fn event_index_past_the_end_is_an_error() {
    let mut f = RtdcFile::open(&path("calibration_beads.rtdc")).unwrap();
    let mut c = Vec::new();
    let e = f.contour(7, &mut c).unwrap_err();
    assert!(
        matches!(
            e,
            IoError::EventIndex {
                index: 7,
                len: 7,
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("calibration_beads.rtdc"));
    // Random access across mask chunks works after the error.
    f.contour(6, &mut c).unwrap();
    let last = c.clone();
    f.contour(0, &mut c).unwrap();
    f.contour(6, &mut c).unwrap();
    assert_eq!(c, last);
}

#[test]
fn missing_file_is_an_os_error_naming_it() {
    let p = path("does_not_exist.rtdc");
    let e = RtdcFile::open(&p).unwrap_err();
    assert!(matches!(e, IoError::Os { .. }), "{e}");
    assert!(e.to_string().contains("does_not_exist.rtdc"), "{e}");
}

#[test]
fn non_hdf5_file_is_an_hdf5_error_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("notes.rtdc");
    std::fs::write(&p, "area_um\tdeform\n1\t2\n".repeat(100)).unwrap();
    let e = RtdcFile::open(&p).unwrap_err();
    assert!(matches!(e, IoError::Hdf5 { .. }), "{e}");
    assert!(e.to_string().contains("notes.rtdc"), "{e}");
    let p = dir.path().join("empty.rtdc");
    std::fs::write(&p, b"").unwrap();
    assert!(matches!(
        RtdcFile::open(&p).unwrap_err(),
        IoError::Hdf5 { .. }
    ));
}

/// Opens and reads everything; the first error is returned.
fn read_all(p: &Path) -> Result<usize, IoError> {
    let mut f = RtdcFile::open(p)?;
    let mut c = Vec::new();
    for name in f.feature_names() {
        f.feature(&name)?;
    }
    for i in 0..f.len() {
        f.contour(i, &mut c)?;
    }
    Ok(f.len())
}

#[test]
fn truncated_copies_give_errors_not_panics() {
    let dir = tempfile::tempdir().unwrap();
    for name in ["mask_contour_reference.rtdc", "calibration_beads.rtdc"] {
        let bytes = std::fs::read(path(name)).unwrap();
        assert!(read_all(&path(name)).unwrap() > 0, "the intact file reads");
        for frac in [0.02, 0.25, 0.5, 0.75, 0.98] {
            let cut = (bytes.len() as f64 * frac) as usize;
            let p = dir.path().join(format!("cut_{cut}_{name}"));
            std::fs::write(&p, &bytes[..cut]).unwrap();
            let e = read_all(&p).expect_err(&format!(
                "{name} cut at {cut} of {} bytes read without error",
                bytes.len()
            ));
            let msg = e.to_string();
            assert!(
                msg.contains(&p.display().to_string()),
                "message does not name the file: {msg}"
            );
            eprintln!("{name} cut at {cut}: {msg}");
        }
    }
}

/// Overwrites 16 bytes at many places of each real file (same length, so the
/// truncation check passes): every read must end in `Ok` or an `IoError` that names
/// the file — never a panic out of the reader.
#[test]
fn corrupted_copies_never_panic() {
    let dir = tempfile::tempdir().unwrap();
    let (mut errors, mut total) = (0, 0);
    for name in ["mask_contour_reference.rtdc", "calibration_beads.rtdc"] {
        let bytes = std::fs::read(path(name)).unwrap();
        let mut rng = guvsort::rng::Rng::new(20261213);
        let p = dir.path().join(format!("corrupt_{name}"));
        let mut at = 0;
        while at + 16 < bytes.len() {
            let mut b = bytes.clone();
            for v in &mut b[at..at + 16] {
                *v = rng.below(256) as u8;
            }
            std::fs::write(&p, &b).unwrap();
            total += 1;
            if let Err(e) = read_all(&p) {
                errors += 1;
                let msg = e.to_string();
                assert!(msg.contains(&p.display().to_string()), "offset {at}: {msg}");
            }
            at += if at < 8192 { 97 } else { 1499 };
        }
    }
    eprintln!("corrupted copies: {errors} of {total} gave an IoError, the rest read without error");
    assert!(errors > 0);
}
