//! A measurement series' summary: one row per file × population, as `analyze`
//! prints it for several files (`--json`'s `rows`, `--summary`'s table) and the
//! series plot draws it ([`crate::plot::render_series`]).

use guvsort_core::analysis::{Analysis, MeasurementSummary};
use serde::Serialize;
use std::io::Write;
use std::path::Path;

/// One file of a series in `--json`.
#[derive(Debug, Serialize)]
pub struct SeriesFile {
    pub file: String,
    /// 0 analysed; else the exit code `guvsort analyze FILE` would give (3 bad input,
    /// 4 no event passed the filters, 1 other failure).
    pub exit_code: i32,
    pub error: Option<String>,
    /// The analysis, as `analyze --json` prints it (without populations when no event
    /// passed the filters; absent when the file could not be read).
    pub analysis: Option<Analysis>,
}

/// One row of the summary: a file × population, or a file without population (its
/// error, or no vesicle found).
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct SummaryRow {
    pub file: String,
    pub pixel_size_um: Option<f64>,
    pub flow_rate_ul_s: Option<f64>,
    pub channel_width_um: Option<f64>,
    pub viscosity_mpa_s: Option<f64>,
    pub temperature_c: Option<f64>,
    /// `outlier` or `vesicle`; absent on a row without population.
    pub role: Option<String>,
    pub n: Option<usize>,
    pub weight: Option<f64>,
    pub lnk_mean: Option<f64>,
    pub lnk_sd: Option<f64>,
    pub k_direct_median: Option<f64>,
    pub k_collective: Option<f64>,
    pub k_collective_lo: Option<f64>,
    pub k_collective_hi: Option<f64>,
    pub n_censored: Option<usize>,
    /// The population's flags, comma-separated.
    pub flags: String,
    pub exit_code: i32,
    pub error: Option<String>,
}

/// The columns of `--summary`, in order (the [`SummaryRow`] fields).
pub const SUMMARY_COLUMNS: [&str; 19] = [
    "file",
    "pixel_size_um",
    "flow_rate_ul_s",
    "channel_width_um",
    "viscosity_mpa_s",
    "temperature_c",
    "role",
    "n",
    "weight",
    "lnk_mean",
    "lnk_sd",
    "k_direct_median",
    "k_collective",
    "k_collective_lo",
    "k_collective_hi",
    "n_censored",
    "flags",
    "exit_code",
    "error",
];

/// The whole series in `--json`.
#[derive(Debug, Serialize)]
pub struct SeriesReport {
    pub files: Vec<SeriesFile>,
    pub rows: Vec<SummaryRow>,
    /// Files that failed (exit code ≠ 0).
    pub failed: usize,
    /// Files analysed at once.
    pub jobs: usize,
}

/// The summary rows of one file.
pub fn rows_of(f: &SeriesFile) -> Vec<SummaryRow> {
    let m: Option<MeasurementSummary> = f.analysis.as_ref().map(|a| a.measurement);
    let base = SummaryRow {
        file: f.file.clone(),
        pixel_size_um: m.map(|m| m.pixel_size_um),
        flow_rate_ul_s: m.map(|m| m.flow_rate_ul_s),
        channel_width_um: m.map(|m| m.channel_width_um),
        viscosity_mpa_s: m.map(|m| m.viscosity_mpa_s),
        temperature_c: m.and_then(|m| m.temperature_c),
        role: None,
        n: None,
        weight: None,
        lnk_mean: None,
        lnk_sd: None,
        k_direct_median: None,
        k_collective: None,
        k_collective_lo: None,
        k_collective_hi: None,
        n_censored: None,
        flags: String::new(),
        exit_code: f.exit_code,
        error: f.error.clone(),
    };
    let pops = f.analysis.as_ref().map_or(&[][..], |a| &a.populations[..]);
    if pops.is_empty() {
        return vec![base];
    }
    pops.iter()
        .map(|p| {
            let ci = p.k_collective_ci.unwrap_or([None, None]);
            SummaryRow {
                role: serde_json::to_value(p.role)
                    .ok()
                    .and_then(|v| v.as_str().map(str::to_string)),
                n: Some(p.n),
                weight: Some(p.weight),
                lnk_mean: Some(p.lnk_mean),
                lnk_sd: Some(p.lnk_sd),
                k_direct_median: p.k_direct_median,
                k_collective: p.k_collective,
                k_collective_lo: ci[0],
                k_collective_hi: ci[1],
                n_censored: Some(p.n_censored),
                flags: p.flags.join(","),
                ..base.clone()
            }
        })
        .collect()
}

/// `--summary`: a header of [`SUMMARY_COLUMNS`], then one line per row, each cell
/// the row's JSON value of that column (so the table and `--json`'s `rows` cannot
/// disagree); empty cells for absent values; tabs and newlines in a text become
/// spaces.
pub fn write_summary(path: &Path, rows: &[SummaryRow]) -> std::io::Result<()> {
    let mut w = std::io::BufWriter::new(std::fs::File::create(path)?);
    writeln!(w, "{}", SUMMARY_COLUMNS.join("\t"))?;
    for r in rows {
        let v = serde_json::to_value(r).map_err(std::io::Error::other)?;
        let cells: Vec<String> = SUMMARY_COLUMNS
            .iter()
            .map(|c| match &v[*c] {
                serde_json::Value::Null => String::new(),
                serde_json::Value::String(t) => t.replace(['\t', '\n', '\r'], " "),
                other => other.to_string(),
            })
            .collect();
        writeln!(w, "{}", cells.join("\t"))?;
    }
    w.flush()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn summary_columns_are_the_rows_fields() {
        let row = rows_of(&SeriesFile {
            file: "x.rtdc".into(),
            exit_code: 3,
            error: Some("bad".into()),
            analysis: None,
        });
        let v = serde_json::to_value(&row[0]).unwrap();
        let mut keys: Vec<&str> = v.as_object().unwrap().keys().map(String::as_str).collect();
        let mut cols = SUMMARY_COLUMNS.to_vec();
        keys.sort_unstable();
        cols.sort_unstable();
        assert_eq!(keys, cols);
    }
}
