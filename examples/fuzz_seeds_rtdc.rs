//! Writes small synthetic `.rtdc` files into a directory, as seeds for the
//! `rtdc_open` fuzz target (`fuzz/README.md`): a few kilobytes each, so libFuzzer's
//! mutations reach every structure of the file quickly (the real Shape-In files are
//! ~200 kB, mostly image data).
//!
//! ```text
//! cargo run --example fuzz_seeds_rtdc -- fuzz/corpus/rtdc_open
//! ```
//!
//! Layouts: stored int32 contours with float, integer and bool features and
//! metadata attributes; masks in deflate-compressed chunks of 2 events (traced
//! contours) with a chunked, compressed feature; masks stored contiguously with u16 contours; an empty `events` group.

use rust_hdf5::types::HBool;
use rust_hdf5::H5File;
use std::path::Path;

fn square(x0: i32, y0: i32, k: i32) -> Vec<i32> {
    let mut v = Vec::new();
    for y in 0..k {
        v.extend([x0, y0 + y]);
    }
    for x in 1..k {
        v.extend([x0 + x, y0 + k - 1]);
    }
    for y in (0..k - 1).rev() {
        v.extend([x0 + k - 1, y0 + y]);
    }
    for x in (1..k - 1).rev() {
        v.extend([x0 + x, y0]);
    }
    v
}

fn attrs(f: &H5File, n: i64) -> rust_hdf5::Result<()> {
    f.set_attr_numeric("imaging:pixel size", &0.34f64)?;
    f.set_attr_numeric("setup:flow rate", &0.04f64)?;
    f.set_attr_numeric("setup:channel width", &20i64)?;
    f.set_attr_numeric("setup:temperature", &23.5f32)?;
    f.set_attr_string("setup:medium", "CellCarrierB")?;
    f.set_attr_numeric("experiment:event count", &n)?;
    f.set_attr_numeric("online_contour:no absdiff", &HBool(1))?;
    Ok(())
}

fn masks(n: usize, h: usize, w: usize) -> Vec<u8> {
    let mut data = vec![0u8; n * h * w];
    for k in 0..n {
        let side = 1 + k % 4;
        for y in 0..side {
            for x in 0..side {
                data[k * h * w + (1 + y) * w + (1 + k % 3 + x)] = 255;
            }
        }
    }
    data
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = std::env::args()
        .nth(1)
        .ok_or("usage: fuzz_seeds_rtdc DIR")?;
    let dir = Path::new(&dir);
    std::fs::create_dir_all(dir)?;

    // 1. Stored int32 contours, features of three types.
    let f = H5File::create(dir.join("seed_contours.rtdc"))?;
    attrs(&f, 3)?;
    let ev = f.create_group("events")?;
    ev.new_dataset::<f32>()
        .shape([3])
        .create("deform")?
        .write_raw(&[0.01f32, 0.02, 0.03])?;
    ev.new_dataset::<f64>()
        .shape([3])
        .create("area_um")?
        .write_raw(&[10.0f64, 20.0, 30.0])?;
    ev.new_dataset::<u16>()
        .shape([3])
        .create("index")?
        .write_raw(&[0u16, 1, 2])?;
    ev.new_dataset::<HBool>()
        .shape([3])
        .create("userdef_flag")?
        .write_raw(&[HBool(0), HBool(1), HBool(0)])?;
    let cg = ev.create_group("contour")?;
    for (i, k) in [3, 4, 2].into_iter().enumerate() {
        let v = square(2, 3, k);
        cg.new_dataset::<i32>()
            .shape([v.len() / 2, 2])
            .create(&i.to_string())?
            .write_raw(&v)?;
    }
    f.close()?;

    // 2. Masks only, deflate chunks of 2 events (the last chunk row is partial).
    let (n, h, w) = (5usize, 6usize, 8usize);
    let f = H5File::create(dir.join("seed_masks_chunked.rtdc"))?;
    attrs(&f, n as i64)?;
    let ev = f.create_group("events")?;
    let d: Vec<f32> = (0..n).map(|i| i as f32 * 0.01).collect();
    ev.new_dataset::<f32>()
        .shape([n])
        .chunk(&[3])
        .deflate(4)
        .create("deform")?
        .write_raw(&d)?;
    ev.new_dataset::<u8>()
        .shape([n, h, w])
        .chunk(&[2, h, w])
        .deflate(4)
        .create("mask")?
        .write_raw(&masks(n, h, w))?;
    f.close()?;

    // 3. Contiguous masks and u16 contours.
    let (n, h, w) = (2usize, 5usize, 7usize);
    let f = H5File::create(dir.join("seed_masks_contiguous.rtdc"))?;
    attrs(&f, n as i64)?;
    let ev = f.create_group("events")?;
    ev.new_dataset::<u8>()
        .shape([n, h, w])
        .create("mask")?
        .write_raw(&masks(n, h, w))?;
    let cg = ev.create_group("contour")?;
    for i in 0..n {
        let v: Vec<u16> = square(1, 1, 2 + i as i32)
            .into_iter()
            .map(|x| x as u16)
            .collect();
        cg.new_dataset::<u16>()
            .shape([v.len() / 2, 2])
            .create(&i.to_string())?
            .write_raw(&v)?;
    }
    f.close()?;

    // 4. No events at all.
    let f = H5File::create(dir.join("seed_empty.rtdc"))?;
    f.create_group("events")?;
    f.close()?;

    for e in std::fs::read_dir(dir)? {
        let e = e?;
        if e.file_name().to_string_lossy().starts_with("seed_") {
            println!("{} ({} bytes)", e.path().display(), e.metadata()?.len());
        }
    }
    Ok(())
}
