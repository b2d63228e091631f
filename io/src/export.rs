//! Files written from a batch analysis: the per-event table (`analyze --events`) and
//! the dclab-readable export (`analyze --export`): every event's contour and Shape-In
//! features with the analysis' per-event results as user-defined features
//! ([`EXPORT_USERDEF`]) and the analysis JSON as a log.

use crate::rtdc::RtdcFile;
use crate::rtdc_write::WriteError;
use crate::IoError;
use guvsort_core::analysis::{self, Analysis};
use guvsort_core::features::FeatureExtractor;
use guvsort_core::geometry::Point;
use guvsort_core::measurement::Measurement;
use std::io::Write;
use std::path::Path;

/// Writing an export failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ExportError {
    /// Reading the input back.
    #[error(transparent)]
    Read(#[from] IoError),
    /// Writing the output.
    #[error(transparent)]
    Write(#[from] WriteError),
    /// The analysis JSON (its log).
    #[error("the analysis as JSON: {0}")]
    Json(#[from] serde_json::Error),
}

/// Meaning of `userdef0..9` in an `analyze --export` file. `userdef0..8` are laid out
/// as the live recorder's ([`crate::record::USERDEF`], same indices
/// [`crate::record::userdef`]) so one reader serves both; what a batch analysis has no
/// value for gets a "not applicable" code:
///
/// | feature | content |
/// |---|---|
/// | `userdef0` | ln K, direct law (N/m); NaN when none (rejected, degenerate) — a lower bound when censored (see `userdef9`) |
/// | `userdef1` | K = exp(`userdef0`), N/m |
/// | `userdef2` | class (index into the JSON's `populations`, sorted by mean ln K); −1 none |
/// | `userdef3` | posterior probability of that class; NaN none |
/// | `userdef4` | verdict: 2 reject (the event failed a filter), 255 = not applicable (nothing is sorted in a batch analysis) |
/// | `userdef5` | reason: the `guvsort_proto::ReasonCode` of the filter that rejected it (REJECT_CONTOUR, REJECT_POROSITY, REJECT_AREA, REJECT_DEFORM), 65535 = not applicable (accepted) |
/// | `userdef6` | D after pixelation correction; NaN when absent |
/// | `userdef7` | event index (0-based, row of the input) |
/// | `userdef8` | decision latency: always NaN (no live decision) |
/// | `userdef9` | law flags (bits): 1 outside the law's range, 2 stiff-censored (K is a lower bound) |
pub const EXPORT_USERDEF: [&str; 10] = [
    crate::record::USERDEF[0],
    crate::record::USERDEF[1],
    "class (index into the analysis JSON's populations); -1 = none",
    crate::record::USERDEF[3],
    "verdict code: 2 reject (filtered out), 255 = not applicable (batch analysis sorts nothing)",
    "reason code (guvsort_proto::ReasonCode) of the rejecting filter; 65535 = not applicable (accepted)",
    crate::record::USERDEF[6],
    "event index (0-based, row of the input file)",
    "decision latency: NaN (not applicable to a batch analysis)",
    "law flags (bits): 1 outside the law's range, 2 stiff-censored (K is a lower bound)",
];

/// `userdef4` of an accepted event in an export: no verdict applies.
pub const VERDICT_NOT_APPLICABLE: f64 = 255.0;
/// `userdef5` of an accepted event in an export: no reason applies.
pub const REASON_NOT_APPLICABLE: f64 = 65535.0;

/// The `userdef0..9` values of one analysed event ([`EXPORT_USERDEF`]).
pub fn export_extras(r: &analysis::EventResult) -> [f64; 10] {
    use guvsort_proto::ReasonCode;
    let nan = f64::NAN;
    let ln_k = r.ln_k.unwrap_or(nan);
    let (verdict, reason) = match r.reject {
        None => (VERDICT_NOT_APPLICABLE, REASON_NOT_APPLICABLE),
        Some(x) => {
            let code = match x {
                analysis::RejectReason::Porosity => ReasonCode::REJECT_POROSITY,
                analysis::RejectReason::Area => ReasonCode::REJECT_AREA,
                analysis::RejectReason::Deform => ReasonCode::REJECT_DEFORM,
                analysis::RejectReason::Contour | analysis::RejectReason::NotFinite => {
                    ReasonCode::REJECT_CONTOUR
                }
            };
            (
                f64::from(guvsort_proto::Verdict::Reject.code()),
                f64::from(code.code()),
            )
        }
    };
    [
        ln_k,
        ln_k.exp(),
        r.class.map_or(-1.0, |c| c as f64),
        r.posterior.unwrap_or(nan),
        verdict,
        reason,
        r.deform_corrected.unwrap_or(nan),
        r.index as f64,
        nan,
        f64::from(r.flags.0),
    ]
}

/// Writes `--export`: every event of `input` (contour, Shape-In features computed at
/// the analysis' pixel size) with [`export_extras`], the input's metadata, and the
/// analysis JSON as `logs/guvsort-analysis`.
pub fn export(
    input: &Path,
    out: &Path,
    a: &Analysis,
    meas: &Measurement,
    pixel_size_um: Option<f64>,
) -> Result<(), ExportError> {
    use crate::rtdc_write::{EventFeatures, Log, RtdcWriter, WriteMeta};
    let mut f = RtdcFile::open(input)?;
    let src_meta = f.meta().clone();
    let mut meta = crate::record::meta_from_attrs(input, f.attrs()).unwrap_or_else(|_| {
        let sample = src_meta.sample.clone().unwrap_or_else(|| {
            input
                .file_stem()
                .map_or_else(|| "guvsort".into(), |s| s.to_string_lossy().into_owned())
        });
        WriteMeta::channel(
            &sample,
            meas.pixel_size_um,
            meas.channel_width_um,
            meas.flow_rate_ul_s,
            src_meta.medium.as_deref().unwrap_or("other"),
            meas.temperature_c.unwrap_or(f64::NAN),
        )
    });
    // What the analysis used wins over what the file says.
    meta.pixel_size_um = meas.pixel_size_um;
    meta.channel_width_um = meas.channel_width_um;
    meta.masks = false;
    meta.userdef = EXPORT_USERDEF.iter().map(|s| s.to_string()).collect();
    meta.user
        .retain(|(k, _)| !k.starts_with("guvsort analysis"));
    meta.user.push((
        "guvsort analysis source".into(),
        input.display().to_string(),
    ));
    meta.user.push((
        "guvsort analysis viscosity mPa s".into(),
        meas.viscosity_mpa_s.to_string(),
    ));
    let json = serde_json::to_string_pretty(a)?;
    meta.logs = vec![Log {
        name: "guvsort-analysis".into(),
        lines: json.lines().map(str::to_string).collect(),
    }];
    meta.software_version = format!("guvsort {} (analyze --export)", env!("CARGO_PKG_VERSION"));
    let px = pixel_size_um.unwrap_or(meas.pixel_size_um);
    let mut w = RtdcWriter::create(out, &meta)?;
    let frames = f.feature("frame")?;
    let times = f.feature("time")?;
    let mut fx = FeatureExtractor::new();
    let mut contour: Vec<Point> = Vec::new();
    let nan = f64::NAN;
    let no_shape = guvsort_core::features::Features::NAN;
    for r in &a.per_event {
        let i = r.index;
        f.contour(i, &mut contour)?;
        let shape = fx.compute(&contour, px).unwrap_or(no_shape);
        let frame = frames
            .as_ref()
            .and_then(|v| v.get(i))
            .copied()
            .filter(|x| x.is_finite() && *x >= 0.0)
            .map_or(i as u64, |x| x as u64);
        let time_s = times
            .as_ref()
            .and_then(|v| v.get(i))
            .copied()
            .unwrap_or(nan);
        w.push_event(
            &contour,
            &EventFeatures {
                shape,
                frame,
                time_s,
            },
            &export_extras(r),
        )?;
    }
    w.finish()?;
    Ok(())
}

fn opt(v: Option<f64>) -> String {
    v.filter(|x| x.is_finite())
        .map_or(String::new(), |x| format!("{x}"))
}

/// Writes the per-event table: header first, tab-separated, empty where a value does
/// not exist (never NaN).
pub fn write_events(path: &Path, a: &Analysis) -> std::io::Result<()> {
    let mut w = std::io::BufWriter::new(std::fs::File::create(path)?);
    writeln!(w, "index\tarea_um\tdeform\tdeform_corrected\tarea_ratio\tarea_msd\tpos_x\tsize_x\tk_direct\tclass\tposterior\tflags\treject")?;
    for r in &a.per_event {
        let m = r.measured;
        writeln!(
            w,
            "{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}",
            r.index,
            opt(m.map(|m| m.area_um)),
            opt(m.map(|m| m.deform)),
            opt(r.deform_corrected),
            opt(m.and_then(|m| m.area_ratio)),
            opt(m.and_then(|m| m.area_msd)),
            opt(m.and_then(|m| m.pos_x)),
            opt(m.and_then(|m| m.size_x)),
            opt(r.ln_k.map(f64::exp)),
            r.class.map_or(String::new(), |c| c.to_string()),
            opt(r.posterior),
            r.flags.to_list(),
            r.reject.map_or("-", |x| x.name()),
        )?;
    }
    w.flush()
}
