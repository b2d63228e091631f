//! `guvsort analyze`: the paper's batch method on one file, or on a series of files
//! ([`super::series`]: several files, a directory or a pattern).

use super::file::analyze_file;
use super::{CliError, CliResult};
use crate::analysis::Analysis;
use crate::io::export::{export, write_events};
use crate::io::load::is_table;
use crate::io::ContourSource;
pub use crate::options::{config, AnalyzeArgs};
use std::io::Write;
use std::path::Path;

pub fn run(args: &AnalyzeArgs) -> CliResult {
    let cfg = config(args).map_err(CliError::bad_input)?;
    for (flag, p) in [
        ("--summary", &args.summary),
        ("--events", &args.events),
        ("--plot", &args.plot),
        ("--export", &args.export),
    ] {
        if let Some(p) = p {
            super::check_output(flag, p)?;
        }
    }
    // The figure is SVG: a .png (or .pdf) name would hold text no viewer opens.
    if let Some(p) = args.plot.as_deref().filter(|p| {
        p.extension()
            .is_some_and(|e| !e.eq_ignore_ascii_case("svg"))
    }) {
        return Err(CliError::bad_input(anyhow::anyhow!(
            "--plot {}: the figure is SVG; give a .svg file name",
            p.display()
        )));
    }
    let inputs = super::series::expand_inputs(&args.files)?;
    // A --summary makes a series of one file too (a pattern may match one file).
    if inputs.series || args.summary.is_some() {
        return super::series::run(args, &cfg, &inputs.files);
    }
    let file = &inputs.files[0];
    if args.export.is_some() && is_table(file) {
        return Err(CliError::bad_input(anyhow::anyhow!(
            "--export needs an .rtdc input (with contours or masks); {} is a table",
            file.display()
        )));
    }
    // (A file that cannot be opened is reported by the analysis below.)
    if args.export.is_some()
        && crate::io::RtdcFile::open(file).is_ok_and(|f| f.source() == ContourSource::None)
    {
        return Err(CliError::bad_input(anyhow::anyhow!(
            "--export needs an .rtdc input with contours or masks; {} stores features only",
            file.display()
        )));
    }
    let out = analyze_file(file, args, &cfg, true);
    // --events and --export are written whenever the events were read, also when none
    // passed the filters.
    if let Some(a) = &out.analysis {
        if let Some(p) = &args.events {
            write_events(p, a).map_err(|e| anyhow::anyhow!("writing {}: {e}", p.display()))?;
        }
        if let (Some(p), Some(meas)) = (&args.export, &out.measurement) {
            export(file, p, a, meas, args.meta.overrides().pixel_size_um)
                .map_err(|e| anyhow::anyhow!("writing {}: {e:#}", p.display()))?;
        }
    }
    if let Some(e) = out.error {
        return Err(e);
    }
    let a = out.analysis.expect("an analysis when there is no error");
    if let Some(p) = &args.plot {
        let title = format!(
            "{} — {} events used",
            file.file_name().map_or_else(
                || file.display().to_string(),
                |n| n.to_string_lossy().into_owned()
            ),
            a.events.used
        );
        std::fs::write(p, crate::plot::render(&a, &title))
            .map_err(|e| anyhow::anyhow!("writing {}: {e}", p.display()))?;
    }
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    if args.json {
        serde_json::to_writer_pretty(&mut out, &a)?;
        writeln!(out)?;
    } else {
        print_table(&mut out, file, &a)?;
    }
    Ok(())
}

/// `x` to six significant digits, for the table's metadata line: Shape-In stores
/// float32 values as doubles (0.3400000035762787 for 0.34); the JSON keeps every digit.
fn six_digits(x: f64) -> String {
    crate::analysis::significant(x, 6)
}

fn print_table(out: &mut impl Write, file: &Path, a: &Analysis) -> std::io::Result<()> {
    let m = &a.measurement;
    writeln!(out, "{}", file.display())?;
    writeln!(
        out,
        "  pixel {} µm, flow {} µL/s, channel {} µm, viscosity {:.3} mPa·s{}",
        six_digits(m.pixel_size_um),
        six_digits(m.flow_rate_ul_s),
        six_digits(m.channel_width_um),
        m.viscosity_mpa_s,
        m.temperature_c
            .map_or(String::new(), |t| format!(", {} °C", six_digits(t)))
    )?;
    let rej: Vec<String> = a
        .events
        .rejected
        .iter()
        .map(|(k, v)| format!("{k} {v}"))
        .collect();
    writeln!(
        out,
        "  events: {} read, {} used ({} censored stiff, {} outside the law's range), rejected: {}",
        a.events.total,
        a.events.used,
        a.events.censored,
        a.events.outside_law_range,
        if rej.is_empty() {
            "none".to_string()
        } else {
            rej.join(", ")
        }
    )?;
    writeln!(out)?;
    writeln!(out, "  class role     weight     n  ln K mean  ln K sd  K direct median  K direct mean  K collective [95 % CI]        N/m")?;
    for (i, p) in a.populations.iter().enumerate() {
        let f3 = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{x:.3}"));
        let end = |v: Option<f64>, none: &str| v.map_or(none.to_string(), |x| format!("{x:.3}"));
        let ci = p.k_collective_ci.map_or(String::new(), |[lo, hi]| {
            format!("[{}, {}]", end(lo, "0"), end(hi, "unbounded"))
        });
        writeln!(
            out,
            "  {i:>5} {:<8} {:>6.3} {:>5} {:>10.3} {:>8.3} {:>16} {:>14} {:>13} {:<18} {}",
            format!("{:?}", p.role).to_lowercase(),
            p.weight,
            p.n,
            p.lnk_mean,
            p.lnk_sd,
            f3(p.k_direct_median),
            f3(p.k_direct_mean),
            f3(p.k_collective),
            ci,
            p.flags.join(",")
        )?;
    }
    for w in &a.warnings {
        writeln!(out, "  warning: {w}")?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::six_digits;

    /// Shape-In's float32 metadata print as the values they are; exact ones unchanged.
    #[test]
    fn metadata_to_six_digits() {
        for (x, want) in [
            (0.3400000035762787, "0.34"),
            (0.05999999865889549, "0.06"),
            (0.1899999976158142, "0.19"),
            (20.0, "20"),
            (23.7, "23.7"),
            (0.0001, "0.0001"),
            (123456789.0, "123456789"),
            (0.68, "0.68"),
            (-5.25, "-5.25"),
            (0.0, "0"),
        ] {
            assert_eq!(six_digits(x), want, "{x}");
        }
    }
}
