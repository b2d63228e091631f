//! Between the science and the wire types of [`guvsort_proto`]: a contour into a
//! [`ContourEvent`], file metadata into a [`MeasurementInfo`] and back, the medium's
//! code, and the clock events are stamped with. The one place these conversions live.

use crate::geometry::Point;
use crate::measurement::RawMeta;
use crate::physics::Medium;
use guvsort_proto::{ContourEvent, MeasurementInfo, MediumCode, PointU16, MAX_POINTS};

impl From<Medium> for MediumCode {
    fn from(m: Medium) -> MediumCode {
        match m {
            Medium::CellCarrier => MediumCode::CellCarrier,
            Medium::CellCarrierB => MediumCode::CellCarrierB,
            Medium::Mc083 => MediumCode::Mc083,
            Medium::Water => MediumCode::Water,
        }
    }
}

impl TryFrom<MediumCode> for Medium {
    /// [`MediumCode::Unknown`] has no medium.
    type Error = MediumCode;
    fn try_from(c: MediumCode) -> Result<Medium, MediumCode> {
        match c {
            MediumCode::CellCarrier => Ok(Medium::CellCarrier),
            MediumCode::CellCarrierB => Ok(Medium::CellCarrierB),
            MediumCode::Mc083 => Ok(Medium::Mc083),
            MediumCode::Water => Ok(Medium::Water),
            MediumCode::Unknown => Err(c),
        }
    }
}

/// Nanoseconds of `CLOCK_MONOTONIC`.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes into the timespec we own; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// The metadata a [`MeasurementInfo`] carries, as [`crate::measurement::Measurement::resolve`] takes it: a
/// NaN number (unknown) and medium 0 (or a code this version does not know) are `None`.
pub fn raw_meta(info: &MeasurementInfo) -> RawMeta {
    let known = |v: f64| (!v.is_nan()).then_some(v);
    RawMeta {
        pixel_size_um: known(info.pixel_size_um),
        flow_rate_ul_s: known(info.flow_rate_ul_s),
        channel_width_um: known(info.channel_width_um),
        medium: info
            .medium()
            .and_then(MediumCode::dclab_name)
            .map(str::to_string),
        temperature_c: known(info.temperature_c),
        viscosity_mpa_s: known(info.viscosity_mpa_s),
        ..RawMeta::default()
    }
}

/// The measurement info an acquisition system would send for `meta`.
pub fn measurement_info(id: u32, meta: &RawMeta, instrument: &str) -> MeasurementInfo {
    let mut m = MeasurementInfo::new(
        id,
        meta.pixel_size_um.unwrap_or(f64::NAN),
        meta.flow_rate_ul_s.unwrap_or(f64::NAN),
        meta.channel_width_um.unwrap_or(f64::NAN),
    );
    m.temperature_c = meta.temperature_c.unwrap_or(f64::NAN);
    m.viscosity_mpa_s = meta.viscosity_mpa_s.unwrap_or(f64::NAN);
    m.medium = meta
        .medium
        .as_deref()
        .and_then(|s| s.parse::<Medium>().ok())
        .map_or(MediumCode::Unknown, MediumCode::from)
        .code();
    let _ = m.set_instrument_id(instrument);
    m
}

/// Fills `ev` with a contour (pixel coordinates clamped into u16; more than
/// [`MAX_POINTS`] points are not truncated: `n_points` says how many there were and the
/// sorter rejects the event with `REJECT_TOO_MANY_POINTS`).
pub fn fill_event(ev: &mut ContourEvent, contour: &[Point]) {
    let n = contour.len().min(MAX_POINTS);
    for (slot, p) in ev.points.iter_mut().zip(&contour[..n]) {
        slot.x = p.x.clamp(0, u16::MAX as i32) as u16;
        slot.y = p.y.clamp(0, u16::MAX as i32) as u16;
    }
    ev.n_points = contour.len().min(u32::MAX as usize) as u32;
}

/// An event's points as [`Point`]s into `out` (cleared first), and their largest x
/// and y (0 for none), for the sorter's check against the ROI.
///
/// With AVX2 eight points at a time (`widen_points_avx2`): on 1024 points 0.10 µs
/// against 0.38 µs for the loop of the generic build (one process, best of 15).
pub fn widen_points(points: &[PointU16], out: &mut Vec<Point>) -> (u16, u16) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2.
        return unsafe { widen_points_avx2(points, out) };
    }
    widen_points_generic(points, out)
}

fn widen_points_generic(points: &[PointU16], out: &mut Vec<Point>) -> (u16, u16) {
    let (mut x_max, mut y_max) = (0u16, 0u16);
    out.clear();
    out.extend(points.iter().map(|p| {
        x_max = x_max.max(p.x);
        y_max = y_max.max(p.y);
        Point::new(i32::from(p.x), i32::from(p.y))
    }));
    (x_max, y_max)
}

/// [`widen_points`] eight points (sixteen `u16`) at a time: zero-extended to `i32`
/// pairs in two stores, their maxima kept per lane (even lanes x, odd lanes y).
///
/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn widen_points_avx2(points: &[PointU16], out: &mut Vec<Point>) -> (u16, u16) {
    use std::arch::x86_64::*;
    let n = points.len();
    out.clear();
    out.reserve(n);
    let src = points.as_ptr().cast::<u16>();
    let dst = out.spare_capacity_mut().as_mut_ptr().cast::<i32>();
    let mut max = _mm256_setzero_si256();
    let mut i = 0;
    while i + 8 <= n {
        // SAFETY: `PointU16` is two `u16` and `Point` two `i32` (both `repr(C)`): points
        // i … i + 7 are 16 values of `src`, and `out` has room for n points.
        unsafe {
            let v = _mm256_loadu_si256(src.add(2 * i).cast::<__m256i>());
            max = _mm256_max_epu16(max, v);
            let lo = _mm256_cvtepu16_epi32(_mm256_castsi256_si128(v));
            let hi = _mm256_cvtepu16_epi32(_mm256_extracti128_si256::<1>(v));
            _mm256_storeu_si256(dst.add(2 * i).cast::<__m256i>(), lo);
            _mm256_storeu_si256(dst.add(2 * i + 8).cast::<__m256i>(), hi);
        }
        i += 8;
    }
    let mut lanes = [0u16; 16];
    // SAFETY: 32 bytes into a 32-byte array.
    unsafe { _mm256_storeu_si256(lanes.as_mut_ptr().cast::<__m256i>(), max) };
    let (mut x_max, mut y_max) = (0u16, 0u16);
    for pair in lanes.chunks_exact(2) {
        (x_max, y_max) = (x_max.max(pair[0]), y_max.max(pair[1]));
    }
    // SAFETY: the first i points were written above.
    unsafe { out.set_len(i) };
    for p in &points[i..] {
        (x_max, y_max) = (x_max.max(p.x), y_max.max(p.y));
        out.push(Point::new(i32::from(p.x), i32::from(p.y)));
    }
    (x_max, y_max)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Every medium goes to its code and back, and the code's dclab name is the
    /// medium's name and parses to it (the wire's names and the viscosity model's
    /// agree).
    #[test]
    fn medium_code_round_trip() {
        for m in [
            Medium::CellCarrier,
            Medium::CellCarrierB,
            Medium::Mc083,
            Medium::Water,
        ] {
            let c = MediumCode::from(m);
            assert_ne!(c, MediumCode::Unknown);
            assert_eq!(Medium::try_from(c), Ok(m));
            // proto cannot depend on core: two tables, held equal here.
            let name = c.dclab_name().unwrap();
            assert_eq!(name, m.to_string());
            assert_eq!(name.parse::<Medium>().unwrap(), m, "{name}");
        }
        assert_eq!(
            Medium::try_from(MediumCode::Unknown),
            Err(MediumCode::Unknown)
        );
    }

    /// A metadata set goes to a MeasurementInfo and back unchanged (NaN = unknown).
    #[test]
    fn measurement_info_round_trip() {
        let meta = RawMeta {
            pixel_size_um: Some(0.34),
            flow_rate_ul_s: Some(0.04),
            channel_width_um: Some(20.0),
            medium: Some("CellCarrierB".into()),
            temperature_c: Some(23.7),
            viscosity_mpa_s: None,
            ..RawMeta::default()
        };
        let back = raw_meta(&measurement_info(3, &meta, "x"));
        assert_eq!(back.pixel_size_um, meta.pixel_size_um);
        assert_eq!(back.flow_rate_ul_s, meta.flow_rate_ul_s);
        assert_eq!(back.channel_width_um, meta.channel_width_um);
        assert_eq!(back.medium, meta.medium);
        assert_eq!(back.temperature_c, meta.temperature_c);
        assert_eq!(back.viscosity_mpa_s, None);
    }

    proptest! {
        /// Any length and values (the edges 0 and 0xFFFF among them): the points and
        /// maxima of the plain loop, from every build.
        #[test]
        fn widen_points_is_the_plain_loop(
            v in prop::collection::vec((prop_oneof![Just(0u16), Just(u16::MAX), prop::num::u16::ANY], prop::num::u16::ANY), 0..70),
        ) {
            let pts: Vec<PointU16> = v.iter().map(|&(x, y)| PointU16 { x, y }).collect();
            let plain: Vec<Point> = pts.iter().map(|p| Point::new(p.x as i32, p.y as i32)).collect();
            let max = (
                pts.iter().map(|p| p.x).max().unwrap_or(0),
                pts.iter().map(|p| p.y).max().unwrap_or(0),
            );
            // A used buffer: it is cleared first.
            let mut out = vec![Point::new(-1, -1); 5];
            prop_assert_eq!(widen_points(&pts, &mut out), max);
            prop_assert_eq!(&out, &plain);
            prop_assert_eq!(widen_points_generic(&pts, &mut out), max);
            prop_assert_eq!(&out, &plain);
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx2") {
                prop_assert_eq!(unsafe { widen_points_avx2(&pts, &mut out) }, max);
                prop_assert_eq!(&out, &plain);
            }
        }
    }
}
