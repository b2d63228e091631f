//! `rtdc_open`: `RtdcFile::open` on arbitrary bytes (written to a temporary file), then, if it
//! opens, every contour, mask and feature — bounded: at most `MAX_EVENTS` events and
//! `MAX_FEATURES` features are visited, so an input that claims 10⁹ events does not
//! make the harness itself slow. The reader must not allocate without bound for
//! huge claimed dimensions (libFuzzer's `-rss_limit_mb`/`-malloc_limit_mb` turn that
//! into a crash).
//!
//! Seed the corpus with real files and the small synthetic ones that
//! `cargo run --example fuzz_seeds_rtdc -- DIR` writes (see README.md).
//!
//! Panics: the reader wraps every `rust-hdf5` call in `catch_unwind` (a panic inside
//! the HDF5 crate becomes an `IoError::Hdf5`), which is its documented contract.
//! libFuzzer's default panic hook aborts on *any* panic, even a caught one, so this
//! target installs a hook that only prints each distinct panic location once;
//! a panic that escapes `RtdcFile` still reaches libfuzzer-sys' own `catch_unwind`
//! and aborts — a crash. Set `GUVSORT_FUZZ_STRICT_PANICS=1` to abort on caught
//! panics too (to hunt bugs in rust-hdf5 itself).
use guvsort::io::{ContourSource, IoError, RtdcFile};
use std::collections::HashSet;
use std::io::Write;
use std::path::Path;
use std::sync::Mutex;

/// At most this many events are visited (from both ends of the file).
pub const MAX_EVENTS: usize = 64;
/// At most this many features are read.
pub const MAX_FEATURES: usize = 64;

/// Installs the panic hook described above (call once, before the first input).
pub fn install_hook() {
    if std::env::var_os("GUVSORT_FUZZ_STRICT_PANICS").is_some() {
        return;
    }
    static SEEN: Mutex<Option<HashSet<String>>> = Mutex::new(None);
    std::panic::set_hook(Box::new(|info| {
        let loc = info
            .location()
            .map(|l| format!("{}:{}", l.file(), l.line()))
            .unwrap_or_default();
        let mut seen = SEEN.lock().unwrap_or_else(|e| e.into_inner());
        if seen.get_or_insert_with(HashSet::new).insert(loc.clone()) {
            eprintln!("rtdc_open: caught-or-not panic at {loc}: {info}");
        }
    }));
}

/// The whole check of one input, using `p` as the scratch file.
pub fn run_at(data: &[u8], p: &Path) {
    std::fs::File::create(p)
        .and_then(|mut f| f.write_all(data))
        .expect("temp file");
    let mut f = match RtdcFile::open(p) {
        Ok(f) => f,
        Err(e) => {
            let msg = e.to_string();
            assert!(
                msg.contains(&*p.to_string_lossy()),
                "error does not name the file: {msg}"
            );
            return;
        }
    };
    let _ = (f.meta(), f.attrs().len(), f.path());
    let n = f.len();
    assert_eq!(f.is_empty(), n == 0);
    let mut c = Vec::new();
    // Past the end: an index error, never a panic.
    assert!(matches!(
        f.contour(n, &mut c),
        Err(IoError::EventIndex { .. })
    ));
    assert!(c.is_empty());
    assert!(matches!(f.mask(n), Err(IoError::EventIndex { .. })));
    // Events from both ends (the last chunk row is often the odd one).
    let idx: Vec<usize> = (0..n.min(MAX_EVENTS / 2))
        .chain(n.saturating_sub(MAX_EVENTS / 2).max(MAX_EVENTS / 2)..n)
        .collect();
    for &i in &idx {
        match f.contour(i, &mut c) {
            Ok(()) => assert!(!c.is_empty(), "event {i}: Ok with an empty contour"),
            Err(e) => {
                assert!(c.is_empty(), "event {i}: error but contour left filled");
                assert!(
                    !matches!(e, IoError::EventIndex { .. }),
                    "event {i} < len {n}: {e}"
                );
            }
        }
        match (f.source(), f.mask(i)) {
            (ContourSource::Masks { width, height }, Ok(m)) => assert_eq!(m.len(), width * height),
            (_, Ok(m)) => assert!(!m.is_empty()),
            (_, Err(e)) => assert!(
                !matches!(e, IoError::EventIndex { .. }),
                "event {i} < len {n}: {e}"
            ),
        }
    }
    for name in f.feature_names().into_iter().take(MAX_FEATURES) {
        match f.feature(&name) {
            Ok(Some(v)) => assert_eq!(v.len(), n, "feature {name}"),
            Ok(None) => panic!("listed feature {name} is missing"),
            Err(_) => {}
        }
    }
    let _ = f.feature("no such feature");
    let _ = f.feature("contour");
}
