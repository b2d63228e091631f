//! `tsv_read`: `read_table` on arbitrary bytes, written to a file so that the UTF-8
//! check and the byte-order mark are exercised too.
//!
//! Checked: never panics; on `Ok` the table is rectangular (one column vector per
//! header name, all of one length) and has the required columns; an error names the
//! file and is never an OS error (the file exists).
use guvsort::io::{read_table, IoError};
use std::io::Write;
use std::path::Path;

/// The whole check of one input, using `p` as the scratch file.
pub fn run_at(data: &[u8], p: &Path) {
    std::fs::File::create(p)
        .and_then(|mut f| f.write_all(data))
        .expect("scratch file");
    match read_table(p) {
        Ok(t) => {
            assert_eq!(t.data.len(), t.columns.len());
            let n = t.len();
            assert!(t.data.iter().all(|c| c.len() == n), "ragged table");
            for req in guvsort::io::tsv::REQUIRED {
                assert_eq!(t.column(req).map(<[f64]>::len), Some(n), "{req}");
            }
        }
        Err(e) => {
            let msg = e.to_string();
            assert!(
                msg.contains(&*p.to_string_lossy()),
                "error does not name the file: {msg}"
            );
            assert!(!matches!(e, IoError::Os { .. }), "{msg}");
        }
    }
}
