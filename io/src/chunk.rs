//! Stored HDF5 chunks decoded outside the HDF5 reader, with buffers kept from one
//! chunk to the next, on any thread.
//!
//! Why: `rust-hdf5`'s read of a small chunked dataset (a per-event contour, a few
//! hundred bytes) builds a new Zstd decoder with a zero-filled window of 128 KiB or
//! more, and a fresh output vector, for every chunk; on a 20 000-event file that was
//! most of `analyze`'s run time. And its file handle is not `Send`, so nothing it
//! decodes can be spread over cores. Here the reader only hands over the stored
//! bytes ([`rust_hdf5::H5Dataset::read_chunk_raw_at`]) and a [`ChunkDecoder`], which
//! is `Send` and keeps its Zstd context and scratch, reverses the filter pipeline.
//!
//! The pipelines Shape-In and dclab write — Zstd (32015), shuffle, Fletcher-32 — are
//! reversed here; any other filter (gzip, …) goes through the crate's own
//! [`reverse_filters_masked_into`], so every file the crate reads decodes the same.
//! Every stage is bounded by the chunk's image size: a corrupt stream that decodes to
//! more (or less) is an error, never an allocation of what it claims.

use rust_hdf5::format::messages::filter::{
    reverse_filters_masked_into, FilterPipeline, FILTER_FLETCHER32, FILTER_SHUFFLE, FILTER_ZSTD,
};

/// Reverses chunk filter pipelines into a caller buffer, keeping its Zstd context and
/// scratch buffers between chunks (no allocation once they have grown).
#[derive(Default)]
pub struct ChunkDecoder {
    zstd: Option<rust_zstd::Decompressor>,
    a: Vec<u8>,
    b: Vec<u8>,
}

impl std::fmt::Debug for ChunkDecoder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ChunkDecoder").finish_non_exhaustive()
    }
}

/// Whether [`ChunkDecoder`] reverses `pipeline` itself (else it hands the chunk to
/// the crate's reversal).
fn own_pipeline(pipeline: &FilterPipeline) -> bool {
    pipeline.filters.iter().all(|f| {
        matches!(f.id, FILTER_ZSTD | FILTER_FLETCHER32)
            || (f.id == FILTER_SHUFFLE && f.cd_values.first().is_some_and(|&s| s >= 1))
    })
}

impl ChunkDecoder {
    pub fn new() -> Self {
        Self::default()
    }

    /// Decodes the stored chunk `stored` (filter mask `mask`: bit i set = filter i
    /// was not applied) into `out`, which is resized to `image_len` bytes, the
    /// chunk's decoded size.
    ///
    /// # Errors
    /// A message saying which stage failed: a Zstd stream that does not decode, or
    /// decodes to another size than the stage's bound, a Fletcher-32 mismatch.
    pub fn decode(
        &mut self,
        pipeline: &FilterPipeline,
        stored: &[u8],
        mask: u32,
        image_len: usize,
        out: &mut Vec<u8>,
    ) -> Result<(), String> {
        if !own_pipeline(pipeline) {
            out.clear();
            out.resize(image_len, 0);
            return reverse_filters_masked_into(pipeline, stored, mask, out)
                .map(|_| ())
                .map_err(|e| e.to_string());
        }
        // Stages run last filter first; `cur` is the current stage's input: the
        // stored bytes, then one of the two scratch buffers.
        let live: Vec<usize> = (0..pipeline.filters.len())
            .filter(|&i| i >= 32 || mask & (1 << i) == 0)
            .collect();
        // `cur` holds the current stage's input once it is not `stored`; `spare`
        // the buffer the next stage writes to.
        let mut spare = std::mem::take(&mut self.a);
        let mut cur: Option<Vec<u8>> = None;
        let mut res = Ok(());
        for (k, &i) in live.iter().enumerate().rev() {
            let f = &pipeline.filters[i];
            let input: &[u8] = cur.as_deref().unwrap_or(stored);
            // The last stage writes the image into `out`.
            let last = k == 0;
            let mut dst = if last {
                std::mem::take(out)
            } else {
                std::mem::take(&mut spare)
            };
            // The most this stage's output can be: what the forward stages below
            // it write from the image.
            let bound = live[..k].iter().fold(image_len, |n, &j| {
                match pipeline.filters[j].id {
                    FILTER_FLETCHER32 => n.saturating_add(4),
                    FILTER_SHUFFLE => n,
                    // Zstd's worst case is n + n/256 + a frame header.
                    _ => n.saturating_add(n / 64).saturating_add(1024),
                }
            });
            let r = match f.id {
                FILTER_FLETCHER32 => strip_fletcher32(input, &mut dst),
                FILTER_SHUFFLE => {
                    unshuffle(input, f.cd_values[0] as usize, &mut dst);
                    Ok(())
                }
                _ => {
                    let z = self.zstd.get_or_insert_with(rust_zstd::Decompressor::new);
                    zstd_into(z, input, bound, &mut dst)
                }
            };
            let r = r.and_then(|()| {
                if dst.len() > bound || (last && dst.len() != image_len) {
                    Err(format!(
                        "filter {} decodes to {} bytes, the chunk's image is {image_len}",
                        f.id,
                        dst.len()
                    ))
                } else {
                    Ok(())
                }
            });
            if last {
                *out = dst;
            } else if let Some(old) = cur.replace(dst) {
                spare = old;
            } else {
                spare = std::mem::take(&mut self.b);
            }
            if let Err(e) = r {
                res = Err(e);
                break;
            }
        }
        if res.is_ok() && live.is_empty() {
            // Every filter masked off: the stored bytes are the image.
            if stored.len() == image_len {
                out.clear();
                out.extend_from_slice(stored);
            } else {
                res = Err(format!(
                    "stored chunk has {} bytes, its image is {image_len}",
                    stored.len()
                ));
            }
        }
        self.a = spare;
        self.b = cur.unwrap_or_default();
        res
    }
}

/// Decodes the Zstd frames of `src` into `dst` (resized to what they hold), refusing
/// content beyond `bound` bytes before it is written.
fn zstd_into(
    z: &mut rust_zstd::Decompressor,
    src: &[u8],
    bound: usize,
    dst: &mut Vec<u8>,
) -> Result<(), String> {
    let err = |e: String| format!("zstd: {e}");
    z.reset();
    // One spare byte: content that fills it is past the bound. The decoder writes
    // every byte it returns, so only room the buffer never had is zeroed, not the
    // whole bound of every chunk again.
    dst.resize(bound + 1, 0);
    let (mut ip, mut op) = (0, 0);
    loop {
        let hint = z
            .decompress_stream(src, &mut ip, dst, &mut op)
            .map_err(err)?;
        if hint == 0 && ip < src.len() {
            continue; // another frame follows
        }
        if op > bound || (hint != 0 && op == dst.len()) {
            z.reset();
            return Err(format!("zstd: decodes past the {bound} bytes of the chunk"));
        }
        z.finish().map_err(err)?;
        dst.truncate(op);
        return Ok(());
    }
}

/// HDF5's Fletcher-32 (`H5_checksum_fletcher32`): 16-bit big-endian words, sums
/// folded every 360 words, an odd last byte as the high byte of a word.
pub fn fletcher32(data: &[u8]) -> u32 {
    let (mut s1, mut s2) = (0u32, 0u32);
    let mut words = data.chunks_exact(2);
    loop {
        let mut n = 0;
        for w in words.by_ref().take(360) {
            s1 = s1.wrapping_add(u16::from_be_bytes([w[0], w[1]]) as u32);
            s2 = s2.wrapping_add(s1);
            n += 1;
        }
        if n == 0 {
            break;
        }
        s1 = (s1 & 0xffff) + (s1 >> 16);
        s2 = (s2 & 0xffff) + (s2 >> 16);
    }
    if let [.., last] = data {
        if data.len() % 2 == 1 {
            s1 = s1.wrapping_add((*last as u32) << 8);
            s2 = s2.wrapping_add(s1);
            s1 = (s1 & 0xffff) + (s1 >> 16);
            s2 = (s2 & 0xffff) + (s2 >> 16);
        }
    }
    s1 = (s1 & 0xffff) + (s1 >> 16);
    s2 = (s2 & 0xffff) + (s2 >> 16);
    (s2 << 16) | s1
}

/// Checks and removes the trailing Fletcher-32 checksum (stored little-endian, as
/// libhdf5 writes it).
fn strip_fletcher32(src: &[u8], dst: &mut Vec<u8>) -> Result<(), String> {
    let Some(n) = src.len().checked_sub(4) else {
        return Err(format!(
            "fletcher32: chunk of {} bytes has no checksum",
            src.len()
        ));
    };
    let stored = u32::from_le_bytes([src[n], src[n + 1], src[n + 2], src[n + 3]]);
    let computed = fletcher32(&src[..n]);
    if stored != computed {
        return Err(format!(
            "fletcher32: checksum mismatch (stored {stored:#010x}, computed {computed:#010x})"
        ));
    }
    dst.clear();
    dst.extend_from_slice(&src[..n]);
    Ok(())
}

/// Reverses HDF5's byte shuffle of `size`-byte elements (bytes past the last whole
/// element are kept as they are).
fn unshuffle(src: &[u8], size: usize, dst: &mut Vec<u8>) {
    // Every byte is written below: old contents need no zeroing.
    dst.resize(src.len(), 0);
    let n = if size > 1 { src.len() / size } else { 0 };
    if n <= 1 {
        dst.copy_from_slice(src);
        return;
    }
    for (b, plane) in src[..n * size].chunks_exact(n).enumerate() {
        for (e, &v) in plane.iter().enumerate() {
            dst[e * size + b] = v;
        }
    }
    dst[n * size..].copy_from_slice(&src[n * size..]);
}

#[cfg(test)]
mod tests {
    use super::*;
    use rust_hdf5::format::messages::filter::{Filter, FLAG_MANDATORY};
    use rust_hdf5::H5File;

    fn fletcher_filter() -> Filter {
        Filter {
            id: FILTER_FLETCHER32,
            flags: FLAG_MANDATORY,
            cd_values: vec![],
        }
    }

    /// Every pipeline the writers use, and one the decoder hands to the crate
    /// (gzip): the decoded chunk equals the crate's own read of the dataset, byte
    /// for byte, for the sizes of contours and mask frames; one decoder serves all.
    #[test]
    fn decodes_as_the_crate_reads() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.h5");
        let mut zf = FilterPipeline::zstd(5);
        zf.filters.push(fletcher_filter());
        let mut szf = FilterPipeline::shuffle(4);
        szf.filters.extend(FilterPipeline::zstd(3).filters);
        szf.filters.push(fletcher_filter());
        let mut gz = FilterPipeline::shuffle_deflate(4, 4);
        gz.filters.push(fletcher_filter());
        let pipelines = [
            ("zstd_fletcher", zf),
            ("shuffle_zstd_fletcher", szf),
            ("gzip", gz),
            ("zstd", FilterPipeline::zstd(1)),
            ("none", FilterPipeline::none()),
        ];
        let sizes = [1usize, 3, 100, 1000, 40_000];
        let data = |n: usize, seed: i32| -> Vec<i32> {
            (0..2 * n as i32)
                .map(|k| (k * 7 + seed) % 301 - (k % 3) * 40)
                .collect()
        };
        {
            let file = H5File::create(&p).unwrap();
            for (name, pl) in &pipelines {
                for (s, &n) in sizes.iter().enumerate() {
                    file.new_dataset::<i32>()
                        .shape([n, 2])
                        .chunk(&[n, 2])
                        .filter_pipeline(pl.clone())
                        .create(&format!("{name}_{n}"))
                        .unwrap()
                        .write_raw(&data(n, s as i32))
                        .unwrap();
                }
            }
            file.close().unwrap();
        }
        let file = H5File::open(&p).unwrap();
        let mut dec = ChunkDecoder::new();
        let mut out = Vec::new();
        for (name, _) in &pipelines {
            for &n in &sizes {
                let ds = file.dataset(&format!("{name}_{n}")).unwrap();
                let pl = FilterPipeline {
                    filters: ds.filters().unwrap(),
                };
                let (stored, mask) = ds.read_chunk_raw_at(&[0, 0]).unwrap();
                dec.decode(&pl, &stored, mask, n * 8, &mut out).unwrap();
                let want: Vec<u8> = ds
                    .read_raw::<i32>()
                    .unwrap()
                    .iter()
                    .flat_map(|v| v.to_le_bytes())
                    .collect();
                assert_eq!(out, want, "{name} {n}");
                // A wrong image size is an error, not a short or long image.
                assert!(dec.decode(&pl, &stored, mask, n * 8 - 1, &mut out).is_err());
                assert!(dec.decode(&pl, &stored, mask, n * 8 + 8, &mut out).is_err());
            }
        }
    }

    /// A flipped byte anywhere in a checksummed chunk is an error (the checksum, or
    /// the stream before it), never a wrong image.
    #[test]
    fn corruption_is_an_error() {
        let mut pl = FilterPipeline::zstd(5);
        pl.filters.push(fletcher_filter());
        let image: Vec<u8> = (0..800u32).map(|k| (k * 31 % 253) as u8).collect();
        let z = rust_zstd::compress(&image, 5);
        let mut stored = z.clone();
        stored.extend_from_slice(&fletcher32(&z).to_le_bytes());
        let mut dec = ChunkDecoder::new();
        let mut out = Vec::new();
        dec.decode(&pl, &stored, 0, image.len(), &mut out).unwrap();
        assert_eq!(out, image);
        for k in 0..stored.len() {
            let mut bad = stored.clone();
            bad[k] ^= 0x5a;
            assert!(
                dec.decode(&pl, &bad, 0, image.len(), &mut out).is_err(),
                "flip at {k}"
            );
        }
        // Masked-off filters are skipped: bit 0 (zstd) set means the bytes before
        // the checksum are the image itself.
        let mut raw = image.clone();
        raw.extend_from_slice(&fletcher32(&image).to_le_bytes());
        dec.decode(&pl, &raw, 1, image.len(), &mut out).unwrap();
        assert_eq!(out, image);
    }

    #[test]
    fn fletcher32_reference_values() {
        // Worked by hand from the definition: one word w gives sums (w, w); zeros
        // give 0; 0xffff words fold to 0xffff.
        assert_eq!(fletcher32(b""), 0);
        assert_eq!(fletcher32(b"hi"), 0x6869_6869);
        assert_eq!(fletcher32(&[0u8; 1000]), 0);
        assert_eq!(fletcher32(&[0xff; 4]), 0xffff_ffff);
        // An odd last byte counts as a word's high byte.
        assert_eq!(fletcher32(b"h"), fletcher32(b"h\0"));
    }

    #[test]
    fn unshuffle_inverts_shuffle() {
        let src: Vec<u8> = (0..27u8).collect();
        // Shuffled by hand for 4-byte elements: 6 whole elements, 3 bytes left.
        let mut sh = Vec::new();
        for b in 0..4 {
            for e in 0..6 {
                sh.push(src[e * 4 + b]);
            }
        }
        sh.extend_from_slice(&src[24..]);
        let mut out = Vec::new();
        unshuffle(&sh, 4, &mut out);
        assert_eq!(out, src);
    }
}
