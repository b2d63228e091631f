//! Synthetic measurements written as `.rtdc` files: the scenes of
//! [`guvsort_core::simulate`] (generation is pure and lives there) through
//! [`crate::rtdc_write`], with the ground truth as dclab user-defined features
//! ([`USERDEF`]).

pub use guvsort_core::simulate::*;

use crate::rtdc_write::{EventFeatures, Log, RtdcWriter, WriteError, WriteMeta};
use guvsort_core::features::FeatureExtractor;
use std::path::Path;

/// The writer metadata of this measurement.
pub fn write_meta(sim: &SimMeasurement, masks: bool) -> WriteMeta {
    let p = &sim.params;
    let mut m = WriteMeta::channel(
        sim.meta.sample.as_deref().unwrap_or("guvsort-sim"),
        PIXEL_SIZE_UM,
        p.channel_width_um,
        p.flow_rate_ul_s,
        medium_name(p.medium),
        p.temperature_c,
    );
    m.roi_size_x = ROI.0 as u32;
    m.roi_size_y = ROI.1 as u32;
    m.frame_rate_hz = FRAME_RATE_HZ;
    m.identifier = format!(
        "guvsort-sim-{}-{}-{}",
        sim.scene.name(),
        sim.events.len(),
        sim.seed
    );
    m.userdef = USERDEF.iter().map(|s| s.to_string()).collect();
    m.masks = masks;
    m.logs.push(Log {
        name: "guvsort-sim".into(),
        lines: vec![
            format!("scene = {}", sim.scene.name()),
            format!("events = {}", sim.events.len()),
            format!("seed = {}", sim.seed),
            format!(
                "k_soft = {} N/m, k_stiff = {} N/m, k_after_step = {:?}",
                p.k_soft, p.k_stiff, p.k_after_step
            ),
            format!("sigma_ln_k = {}, sigma_d = {}", p.sigma_ln_k, SIGMA_D),
            format!(
                "flow rate = {} uL/s, channel width = {} um",
                p.flow_rate_ul_s, p.channel_width_um
            ),
            format!(
                "viscosity = {:.4} mPa s (medium model)",
                sim.viscosity_mpa_s
            ),
        ],
    });
    m
}

/// Writes `sim` as an `.rtdc` file with contours (no masks); see [`write_with_masks`].
///
/// # Errors
/// [`WriteError`] naming the file and dataset.
pub fn write(sim: &SimMeasurement, path: impl AsRef<Path>) -> Result<usize, WriteError> {
    write_inner(sim, path.as_ref(), false)
}

/// Writes `sim` with contours and masks (`events/mask`, 0/255).
///
/// # Errors
/// [`WriteError`] naming the file and dataset.
pub fn write_with_masks(sim: &SimMeasurement, path: impl AsRef<Path>) -> Result<usize, WriteError> {
    write_inner(sim, path.as_ref(), true)
}

fn write_inner(sim: &SimMeasurement, path: &Path, masks: bool) -> Result<usize, WriteError> {
    let mut w = RtdcWriter::create(path, &write_meta(sim, masks))?;
    let mut fx = FeatureExtractor::new();
    let mut frame = Vec::new();
    for (i, e) in sim.events.iter().enumerate() {
        let ef = EventFeatures {
            shape: sim.features(&mut fx, i),
            frame: e.frame,
            time_s: e.time_s,
        };
        let extras = [
            e.true_k,
            e.true_class as f64,
            e.true_deform,
            e.true_area_um,
            e.kind.code() as f64,
        ];
        if masks {
            e.mask.paint(&mut frame);
            w.push_event_with_mask(&e.contour, &ef, &extras, &frame)?;
        } else {
            w.push_event(&e.contour, &ef, &extras)?;
        }
    }
    w.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Written file read back with rust-hdf5: identical contours, features and truth.
    #[test]
    fn write_and_read_back() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("mixed.rtdc");
        let s = simulate(Scene::Mixed, 200, 12);
        assert_eq!(write(&s, &p).unwrap(), 200);
        let f = rust_hdf5::H5File::open(&p).unwrap();
        let mut fx = FeatureExtractor::new();
        let deform = f
            .dataset("events/deform")
            .unwrap()
            .read_raw::<f64>()
            .unwrap();
        let cls = f
            .dataset("events/userdef1")
            .unwrap()
            .read_raw::<f64>()
            .unwrap();
        let tk = f
            .dataset("events/userdef0")
            .unwrap()
            .read_raw::<f64>()
            .unwrap();
        for (i, e) in s.events.iter().enumerate() {
            let c = f
                .dataset(&format!("events/contour/{i}"))
                .unwrap()
                .read_raw::<i32>()
                .unwrap();
            let want: Vec<i32> = e.contour.iter().flat_map(|p| [p.x, p.y]).collect();
            assert_eq!(c, want, "contour {i}");
            assert_eq!(deform[i], s.features(&mut fx, i).deform);
            assert_eq!(cls[i], e.true_class as f64);
            assert!(tk[i] == e.true_k || (tk[i].is_nan() && e.true_k.is_nan()));
        }
        assert_eq!(f.attr_string("setup:medium").unwrap(), "CellCarrierB");
    }

    /// Branch io's reader (`RtdcFile`) reads a written scene back: the same contours,
    /// metadata, masks, features and ground truth.
    #[test]
    fn rtdc_reader_reads_written_file_back() {
        use crate::RtdcFile;
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("dopc.rtdc");
        let s = simulate(Scene::Dopc, 120, 14);
        assert_eq!(write_with_masks(&s, &p).unwrap(), 120);
        let mut f = RtdcFile::open(&p).unwrap();
        assert_eq!(f.len(), 120);
        assert_eq!(f.meta(), &s.meta);
        let area = f.feature("area_um").unwrap().unwrap();
        let class = f.feature("userdef1").unwrap().unwrap();
        let kind = f.feature("userdef4").unwrap().unwrap();
        let mut fx = FeatureExtractor::new();
        let (mut c, mut frame) = (Vec::new(), Vec::new());
        for (i, e) in s.events.iter().enumerate() {
            f.contour(i, &mut c).unwrap();
            assert_eq!(c, e.contour, "contour {i}");
            e.mask.paint(&mut frame);
            let m = f.mask(i).unwrap();
            assert!(
                m.iter().zip(&frame).all(|(&a, &b)| (a != 0) == (b != 0)),
                "mask {i}"
            );
            assert_eq!(area[i], s.features(&mut fx, i).area_um);
            assert_eq!(class[i], e.true_class as f64);
            assert_eq!(kind[i], e.kind.code() as f64);
        }
    }

    /// dclab opens written scenes (with masks) and agrees with them; skipped with a
    /// printed reason when /tmp/venv has no dclab.
    #[test]
    fn dclab_accepts_simulated_files() {
        let dir = tempfile::tempdir().unwrap();
        for (scene, n, masks) in [
            (Scene::Dopc, 150, true),
            (Scene::Extremes, 25, true),
            (Scene::Mixed, 100, false),
        ] {
            let p = dir.path().join(format!("{scene}.rtdc"));
            let s = simulate(scene, n, 13);
            if masks {
                write_with_masks(&s, &p).unwrap()
            } else {
                write(&s, &p).unwrap()
            };
            if let Some(out) = crate::rtdc_write::tests::run_dclab_check(&p) {
                assert!(out.contains(&format!(": {n} events")), "{out}");
                if masks {
                    // dclab's tracer finds nothing in a single-pixel mask; every other mask
                    // is compared.
                    let single = s
                        .events
                        .iter()
                        .filter(|e| e.mask.data.iter().filter(|&&b| b != 0).count() == 1)
                        .count();
                    let k = n - single;
                    assert!(
                        out.contains(&format!(
                            "masks: dclab's tracer agrees with the stored contour on {k} of {k}"
                        )),
                        "{out}"
                    );
                }
            }
        }
    }
}
