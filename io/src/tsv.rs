//! dclab-style TSV/CSV feature tables.
//!
//! Many labs share RT-DC results as text exports rather than `.rtdc` files (dclab's
//! `export.tsv`, spreadsheets saved as CSV). Such a table carries only scalar
//! features, no contours, which is enough for the K laws: `area_um` and `deform` are
//! required.
//!
//! Accepted layout:
//! * an optional UTF-8 byte-order mark;
//! * any number of `#` comment lines; dclab's `# dc:<section>:<key> = <value>` lines
//!   are kept in [`Table::config`] and the measurement items among them fill
//!   [`Table::meta`];
//! * a header line of feature names (`area_um`, `deform`, …: letters, digits,
//!   underscores), commented (`# area_um\tdeform`, as dclab writes it) or not. It is
//!   the first line whose fields are all such names — at least two fields for a
//!   comment line, so that a lone word in a comment is not taken for a header;
//! * optionally a labels/units line right after it (`Area [µm²]\tDeformation`,
//!   commented or not, no field a number), skipped;
//! * data lines, separated like the header by tabs, semicolons or commas (detected on
//!   the header: the separator that gives the most fields). Decimal commas are not
//!   supported. `nan`/`inf` are accepted. Comment and blank lines in between are
//!   skipped.

use super::IoError;
use guvsort_core::measurement::RawMeta;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// A feature table read from a text file.
#[derive(Debug, Clone, PartialEq)]
pub struct Table {
    /// The file it was read from.
    pub path: PathBuf,
    /// Feature names from the header line, in file order.
    pub columns: Vec<String>,
    /// The values, one vector per column (column-major), all of length [`Table::len`].
    pub data: Vec<Vec<f64>>,
    /// The labels/units line after the header, if there was one.
    pub labels: Option<Vec<String>>,
    /// dclab configuration comment lines, `"section:key"` → value text.
    pub config: BTreeMap<String, String>,
    /// Measurement metadata from [`Table::config`] (`setup:flow rate`, …).
    pub meta: RawMeta,
}

impl Table {
    /// The values of column `name`, if present.
    pub fn column(&self, name: &str) -> Option<&[f64]> {
        self.columns
            .iter()
            .position(|c| c == name)
            .map(|i| self.data[i].as_slice())
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.data.first().map_or(0, Vec::len)
    }

    /// Whether the table has no rows.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Columns every table must have.
pub const REQUIRED: [&str; 2] = ["area_um", "deform"];

const SEPARATORS: [char; 3] = ['\t', ';', ','];

fn is_name(s: &str) -> bool {
    let mut c = s.chars();
    matches!(c.next(), Some(ch) if ch.is_ascii_alphabetic() || ch == '_')
        && c.all(|ch| ch.is_ascii_alphanumeric() || ch == '_')
}

fn split(line: &str, sep: char) -> Vec<&str> {
    line.split(sep).map(str::trim).collect()
}

/// If `body` is a header line, its separator and names.
fn header_of(body: &str, comment: bool) -> Option<(char, Vec<String>)> {
    let mut best: Option<(char, Vec<String>)> = None;
    for sep in SEPARATORS {
        let f = split(body, sep);
        if f.iter().all(|s| is_name(s)) && best.as_ref().is_none_or(|(_, b)| f.len() > b.len()) {
            best = Some((sep, f.into_iter().map(String::from).collect()));
        }
    }
    best.filter(|(_, f)| f.len() >= if comment { 2 } else { 1 })
}

fn parse_number(s: &str) -> Option<f64> {
    s.parse::<f64>().ok()
}

/// Reads a TSV/CSV feature table (see the module docs for the layout).
///
/// # Errors
/// [`IoError::Os`] if the file cannot be read, [`IoError::Table`] for text that is
/// not UTF-8, no header line, a row with the wrong number of fields or a value that
/// is not a number (naming line and column), [`IoError::MissingColumn`] if
/// `area_um` or `deform` is absent.
pub fn read_table(path: &Path) -> Result<Table, IoError> {
    let p = path.to_path_buf();
    let bytes = std::fs::read(path).map_err(|source| IoError::Os {
        path: p.clone(),
        source,
    })?;
    let text = String::from_utf8(bytes).map_err(|e| IoError::Table {
        path: p.clone(),
        line: 0,
        column: None,
        what: format!("not UTF-8 text ({e})"),
    })?;
    parse_table(&p, &text)
}

fn parse_table(p: &Path, text: &str) -> Result<Table, IoError> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let terr = |line: usize, column: Option<&str>, what: String| IoError::Table {
        path: p.to_path_buf(),
        line,
        column: column.map(String::from),
        what,
    };
    let mut config = BTreeMap::new();
    let mut header: Option<(char, Vec<String>)> = None;
    let mut labels: Option<Vec<String>> = None;
    let mut after_header = false; // the next non-blank line may be the labels line
    let mut data: Vec<Vec<f64>> = Vec::new();
    for (k, raw) in text.lines().enumerate() {
        let line_no = k + 1;
        let line = raw.trim_end_matches('\r');
        if line.trim().is_empty() {
            continue;
        }
        let (comment, body) = match line.trim_start().strip_prefix('#') {
            Some(rest) => (true, rest.trim()),
            None => (false, line),
        };
        if comment {
            if let Some(kv) = body.strip_prefix("dc:") {
                if let Some((key, value)) = kv.split_once('=') {
                    config.insert(key.trim().to_string(), value.trim().to_string());
                }
            }
        }
        let Some((sep, names)) = &header else {
            if let Some(h) = header_of(body, comment) {
                header = Some(h);
                after_header = true;
            } else if !comment {
                return Err(terr(line_no, None, "expected a header line of feature names (e.g. area_um<TAB>deform) before the data".into()));
            }
            continue;
        };
        let fields = split(body, *sep);
        if after_header {
            after_header = false;
            if fields.iter().all(|f| parse_number(f).is_none()) {
                labels = Some(fields.into_iter().map(String::from).collect());
                continue;
            }
        }
        if comment {
            continue;
        }
        if fields.len() != names.len() {
            return Err(terr(
                line_no,
                None,
                format!(
                    "{} fields, the header has {} ({})",
                    fields.len(),
                    names.len(),
                    names.join(", ")
                ),
            ));
        }
        if data.is_empty() {
            data = vec![Vec::new(); names.len()];
        }
        for (j, f) in fields.iter().enumerate() {
            let v = parse_number(f)
                .ok_or_else(|| terr(line_no, Some(&names[j]), format!("{f:?} is not a number")))?;
            data[j].push(v);
        }
    }
    let Some((_, columns)) = header else {
        return Err(terr(
            0,
            None,
            if text.trim().is_empty() {
                "the file is empty: no header line of feature names".into()
            } else {
                "no header line of feature names found".into()
            },
        ));
    };
    if data.is_empty() {
        data = vec![Vec::new(); columns.len()];
    }
    for req in REQUIRED {
        if !columns.iter().any(|c| c == req) {
            return Err(IoError::MissingColumn {
                path: p.to_path_buf(),
                column: req.into(),
                found: columns.join(", "),
            });
        }
    }
    let num = |key: &str| -> Result<Option<f64>, IoError> {
        match config.get(key) {
            None => Ok(None),
            Some(v) => v.parse::<f64>().map(Some).map_err(|_| IoError::Attribute {
                path: p.to_path_buf(),
                attribute: format!("dc:{key}"),
                what: format!("expected a number, found {v:?}"),
            }),
        }
    };
    let meta = RawMeta {
        pixel_size_um: num("imaging:pixel size")?,
        flow_rate_ul_s: num("setup:flow rate")?,
        channel_width_um: num("setup:channel width")?,
        medium: config.get("setup:medium").cloned(),
        temperature_c: num("setup:temperature")?,
        viscosity_mpa_s: num("setup:viscosity")?,
        chip_region: config.get("setup:chip region").cloned(),
        frame_rate_hz: num("imaging:frame rate")?,
        sample: config.get("experiment:sample").cloned(),
    };
    Ok(Table {
        path: p.to_path_buf(),
        columns,
        data,
        labels,
        config,
        meta,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn write(text: &[u8]) -> tempfile::NamedTempFile {
        let mut f = tempfile::NamedTempFile::new().unwrap();
        f.write_all(text).unwrap();
        f
    }

    /// Verbatim head (config shortened) and data of `dclab` 0.73.4's `export.tsv` of
    /// `calibration_beads.rtdc` with features area_ratio, area_um, deform.
    const DCLAB_EXPORT: &str =
        "\u{feff}# dclab version: 0.73.4\n#\n# Original dataset configuration:\n\
# dc:experiment:sample = calibration_beads\n\
# dc:imaging:pixel size = 0.3400000035762787\n\
# dc:online_filter:area_ratio max = 1.0499999523162842\n\
# dc:setup:channel width = 20.0\n\
# dc:setup:chip region = channel\n\
# dc:setup:flow rate = 0.05999999865889549\n\
# dc:setup:medium = CellCarrierB\n\
# dc:setup:module composition = AcCellerator,FluorescenceModule\n\
# dc:setup:software version = ShapeIn 2.0.5 | dclab 0.10.3\n\
#\n\
# area_ratio\tarea_um\tdeform\n\
# Porosity (convex to measured area ratio)\tArea [µm²]\tDeformation\n\
1.0329217911e+00\t2.9015602112e+01\t9.7419386730e-03\n\
1.0304659605e+00\t3.3235000610e+01\t8.8024064898e-03\n\
1.0251938105e+00\t3.0576200485e+01\t9.0179638937e-03\n\
1.0262582302e+00\t2.7108201981e+01\t1.1948397383e-02\n\
1.0275735855e+00\t3.2310199738e+01\t9.2966426164e-03\n\
1.0338983536e+00\t2.8206401825e+01\t1.1436632834e-02\n\
1.0296127796e+00\t2.6125600815e+01\t1.4356325381e-02\n";

    #[test]
    fn reads_a_dclab_export() {
        let f = write(DCLAB_EXPORT.as_bytes());
        let t = read_table(f.path()).unwrap();
        assert_eq!(t.columns, ["area_ratio", "area_um", "deform"]);
        assert_eq!(t.len(), 7);
        assert_eq!(t.column("area_um").unwrap()[1], 33.235000610);
        assert_eq!(t.column("deform").unwrap()[6], 1.4356325381e-2);
        assert_eq!(t.column("area_ratio").unwrap()[0], 1.0329217911);
        assert_eq!(t.labels.as_ref().unwrap()[1], "Area [µm²]");
        assert_eq!(t.meta.pixel_size_um, Some(0.3400000035762787));
        assert_eq!(t.meta.flow_rate_ul_s, Some(0.05999999865889549));
        assert_eq!(t.meta.channel_width_um, Some(20.0));
        assert_eq!(t.meta.medium.as_deref(), Some("CellCarrierB"));
        assert_eq!(t.meta.sample.as_deref(), Some("calibration_beads"));
        assert_eq!(
            t.config["setup:module composition"],
            "AcCellerator,FluorescenceModule"
        );
        assert!(t.column("area_msd").is_none());
    }

    #[test]
    fn comma_and_semicolon_separated_with_plain_header_and_units() {
        let f = write(b"area_um,deform,pos_x\num^2,,um\n100.5,0.01,12\n\n200,0.02,-3.5\r\n");
        let t = read_table(f.path()).unwrap();
        assert_eq!(t.columns, ["area_um", "deform", "pos_x"]);
        assert_eq!(
            t.data,
            vec![vec![100.5, 200.0], vec![0.01, 0.02], vec![12.0, -3.5]]
        );
        let f = write(b"# exported by hand\ndeform;area_um\n0.5;nan\n1e-3;7\n");
        let t = read_table(f.path()).unwrap();
        assert_eq!(t.column("deform").unwrap(), &[0.5, 1e-3]);
        assert!(t.column("area_um").unwrap()[0].is_nan());
        assert!(t.labels.is_none());
    }

    #[test]
    fn missing_required_column_names_file_and_column() {
        let f = write(b"area_um\tpos_x\n1\t2\n");
        let e = read_table(f.path()).unwrap_err();
        let msg = e.to_string();
        assert!(
            matches!(e, IoError::MissingColumn { ref column, .. } if column == "deform"),
            "{msg}"
        );
        assert!(
            msg.contains(&f.path().display().to_string()) && msg.contains("\"deform\""),
            "{msg}"
        );
    }

    #[test]
    fn bad_number_names_line_and_column() {
        let f = write(b"# c\narea_um\tdeform\n1\t0.1\n2\tx0.2\n");
        let e = read_table(f.path()).unwrap_err();
        let msg = e.to_string();
        assert!(
            matches!(e, IoError::Table { line: 4, column: Some(ref c), .. } if c == "deform"),
            "{msg}"
        );
        assert!(
            msg.contains("line 4") && msg.contains("\"deform\"") && msg.contains("x0.2"),
            "{msg}"
        );
        // A bad value in the first data row is not mistaken for a units line.
        let f = write(b"area_um\tdeform\n1\tbad\n");
        assert!(matches!(
            read_table(f.path()).unwrap_err(),
            IoError::Table { line: 2, .. }
        ));
    }

    #[test]
    fn wrong_field_count_and_no_header() {
        let f = write(b"area_um\tdeform\n1\t2\t3\n");
        let e = read_table(f.path()).unwrap_err();
        assert!(
            matches!(
                e,
                IoError::Table {
                    line: 2,
                    column: None,
                    ..
                }
            ),
            "{e}"
        );
        let f = write(b"1\t2\n");
        assert!(matches!(
            read_table(f.path()).unwrap_err(),
            IoError::Table { line: 1, .. }
        ));
        let f = write(b"# only comments\n");
        let e = read_table(f.path()).unwrap_err();
        assert!(matches!(e, IoError::Table { line: 0, .. }), "{e}");
        assert!(
            e.to_string()
                .ends_with(": no header line of feature names found"),
            "{e}"
        );
        // An empty file says so; a whole-file problem names no line ("line 0").
        let f = write(b"");
        let e = read_table(f.path()).unwrap_err().to_string();
        assert!(
            e.ends_with(": the file is empty: no header line of feature names"),
            "{e}"
        );
        let f = write(b"\xff\xfearea_um\n");
        let e = read_table(f.path()).unwrap_err().to_string();
        assert!(e.contains(": not UTF-8 text") && !e.contains("line"), "{e}");
        let e = read_table(Path::new("/nonexistent/x.tsv")).unwrap_err();
        assert!(matches!(e, IoError::Os { .. }) && e.to_string().contains("/nonexistent/x.tsv"));
    }

    proptest::proptest! {
        /// Any table written with any of the separators, with or without a comment
        /// header and a units line, reads back exactly (Rust's float formatting
        /// round-trips).
        #[test]
        fn round_trip(
            rows in proptest::collection::vec(proptest::collection::vec(-1e6f64..1e6, 3), 0..20),
            sep in 0usize..3, commented in proptest::bool::ANY, units in proptest::bool::ANY,
        ) {
            let sep = SEPARATORS[sep];
            let names = ["deform", "area_um", "pos_x"];
            let mut text = String::from("# written by a test\n");
            if commented { text.push_str("# "); }
            text.push_str(&names.join(&sep.to_string()));
            text.push('\n');
            if units { text.push_str(&["", "um^2", "um"].join(&sep.to_string())); text.push('\n'); }
            for r in &rows {
                let f: Vec<String> = r.iter().map(|v| format!("{v:?}")).collect();
                text.push_str(&f.join(&sep.to_string()));
                text.push('\n');
            }
            let t = parse_table(Path::new("mem.tsv"), &text).unwrap();
            proptest::prop_assert_eq!(&t.columns, &names);
            for (j, _) in names.iter().enumerate() {
                let col: Vec<f64> = rows.iter().map(|r| r[j]).collect();
                proptest::prop_assert_eq!(&t.data[j], &col);
            }
            proptest::prop_assert_eq!(t.labels.is_some(), units);
        }
    }

    #[test]
    fn header_only_gives_an_empty_table() {
        let f = write(b"area_um\tdeform\n");
        let t = read_table(f.path()).unwrap();
        assert!(t.is_empty());
        assert_eq!(t.column("deform").unwrap().len(), 0);
    }
}
