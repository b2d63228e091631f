//! `guvsort analyze` over a measurement series: several files, a directory or a
//! pattern, analysed in parallel with the same options, summarised as one table (one
//! row per file × population), one JSON document and one plot.
//!
//! Each file is analysed exactly as `guvsort analyze FILE` would (the same
//! [`super::file::analyze_file`]); only the reporting differs. A file that fails
//! is a row with its error and exit code and does not stop the others.

use super::file::analyze_file;
use super::{exit, CliError, CliResult};
use crate::analysis::AnalysisConfig;
use crate::io::series::{rows_of, write_summary, SeriesFile, SeriesReport, SummaryRow};
use crate::options::AnalyzeArgs;
use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

/// The files named on the command line.
#[derive(Debug, Clone, PartialEq)]
pub struct Inputs {
    pub files: Vec<PathBuf>,
    /// More than one input, or a directory or a pattern: the series report.
    pub series: bool,
}

/// Extensions a directory or a pattern picks up.
const MEASUREMENT_EXT: [&str; 3] = ["rtdc", "tsv", "csv"];

fn has_measurement_ext(p: &Path) -> bool {
    p.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| MEASUREMENT_EXT.iter().any(|m| e.eq_ignore_ascii_case(m)))
}

/// `*` (any run, also empty) and `?` (one character) against a whole file name.
pub fn wildcard_match(pattern: &str, name: &str) -> bool {
    let (p, n): (Vec<char>, Vec<char>) = (pattern.chars().collect(), name.chars().collect());
    // Iterative matcher with one backtrack point (the last `*`).
    let (mut i, mut j, mut star, mut mark) = (0, 0, None, 0);
    while j < n.len() {
        if i < p.len() && (p[i] == '?' || p[i] == n[j]) {
            i += 1;
            j += 1;
        } else if i < p.len() && p[i] == '*' {
            star = Some(i);
            mark = j;
            i += 1;
        } else if let Some(s) = star {
            i = s + 1;
            mark += 1;
            j = mark;
        } else {
            return false;
        }
    }
    p[i..].iter().all(|&c| c == '*')
}

fn sorted_dir(dir: &Path, keep: impl Fn(&Path) -> bool) -> Result<Vec<PathBuf>, CliError> {
    let rd = std::fs::read_dir(dir)
        .map_err(|e| CliError::bad_input(anyhow::anyhow!("{}: {e}", dir.display())))?;
    let mut v = Vec::new();
    for entry in rd {
        let p = entry
            .map_err(|e| CliError::bad_input(anyhow::anyhow!("{}: {e}", dir.display())))?
            .path();
        if p.is_file() && keep(&p) {
            v.push(p);
        }
    }
    v.sort();
    Ok(v)
}

/// Expands the command line's inputs, in order: a file as given, a directory to its
/// .rtdc/.tsv/.csv files (sorted by name, not recursive), a file name containing `*`
/// or `?` to the files it matches in its directory (sorted; the pattern is matched
/// here, so it works quoted and on shells that do not expand it).
///
/// # Errors
/// Exit code 3 for a directory that cannot be read, a pattern that matches nothing or
/// a directory without measurements, naming it.
pub fn expand_inputs(inputs: &[PathBuf]) -> Result<Inputs, CliError> {
    let mut files = Vec::new();
    let mut series = inputs.len() > 1;
    for p in inputs {
        let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
        if p.is_dir() {
            series = true;
            let found = sorted_dir(p, has_measurement_ext)?;
            if found.is_empty() {
                return Err(CliError::bad_input(anyhow::anyhow!(
                    "{}: no .rtdc, .tsv or .csv file in this directory",
                    p.display()
                )));
            }
            files.extend(found);
        } else if !p.exists() && (name.contains('*') || name.contains('?')) {
            series = true;
            let dir = match p.parent() {
                Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
                _ => PathBuf::from("."),
            };
            let found = sorted_dir(&dir, |f| {
                f.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| wildcard_match(name, n))
            })?;
            if found.is_empty() {
                return Err(CliError::bad_input(anyhow::anyhow!(
                    "{}: the pattern matches no file",
                    p.display()
                )));
            }
            files.extend(found);
        } else {
            files.push(p.clone());
        }
    }
    Ok(Inputs { files, series })
}

/// Analyses `files` with `jobs` workers; the outcomes in input order. `tick(done,
/// events)` runs after each file.
pub fn analyze_all(
    files: &[PathBuf],
    args: &AnalyzeArgs,
    cfg: &AnalysisConfig,
    jobs: usize,
    tick: &(dyn Fn(usize, usize) + Sync),
) -> Vec<SeriesFile> {
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let events = AtomicUsize::new(0);
    let out: Mutex<Vec<Option<SeriesFile>>> = Mutex::new((0..files.len()).map(|_| None).collect());
    std::thread::scope(|s| {
        for _ in 0..jobs.clamp(1, files.len().max(1)) {
            s.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some(path) = files.get(i) else { break };
                let o = analyze_file(path, args, cfg, false);
                let n = o.analysis.as_ref().map_or(0, |a| a.events.total);
                let f = SeriesFile {
                    file: path.display().to_string(),
                    exit_code: o.error.as_ref().map_or(exit::OK, |e| e.code),
                    error: o.error.as_ref().map(|e| super::error_chain(&e.error)),
                    analysis: o.analysis,
                };
                out.lock().expect("no worker panics holding it")[i] = Some(f);
                let d = done.fetch_add(1, Ordering::Relaxed) + 1;
                let ev = events.fetch_add(n, Ordering::Relaxed) + n;
                tick(d, ev);
            });
        }
    });
    out.into_inner()
        .expect("no worker panicked")
        .into_iter()
        .map(|f| f.expect("every file analysed"))
        .collect()
}

/// `guvsort analyze` on a series (module docs).
pub fn run(args: &AnalyzeArgs, cfg: &AnalysisConfig, files: &[PathBuf]) -> CliResult {
    if args.events.is_some() || args.export.is_some() {
        return Err(CliError {
            code: exit::USAGE,
            error: anyhow::anyhow!(
                "--events and --export write one file's events; {} inputs given (use --summary for the series)",
                files.len()
            ),
        });
    }
    let jobs = match args.jobs {
        Some(0) => {
            return Err(CliError {
                code: exit::USAGE,
                error: anyhow::anyhow!("--jobs 0: give at least 1"),
            })
        }
        Some(j) => j,
        None => crate::options::cores(),
    };
    // The cores divided among the files analysed at once.
    let cfg = &AnalysisConfig {
        threads: (crate::options::cores() / jobs.clamp(1, files.len().max(1))).max(1),
        ..cfg.clone()
    };
    let show = !args.json && std::io::stderr().is_terminal();
    let t0 = Instant::now();
    let total = files.len();
    let progress = Mutex::new(());
    let tick = |done: usize, events: usize| {
        if show {
            let _g = progress.lock();
            let rate = events as f64 / t0.elapsed().as_secs_f64().max(1e-9);
            eprint!("\ranalysing: {done}/{total} files, {rate:.0} events/s");
            if done == total {
                eprintln!();
            }
        }
    };
    let outcomes = analyze_all(files, args, cfg, jobs, &tick);
    let rows: Vec<SummaryRow> = outcomes.iter().flat_map(rows_of).collect();
    let failed = outcomes.iter().filter(|f| f.exit_code != exit::OK).count();
    if let Some(p) = &args.summary {
        write_summary(p, &rows).map_err(|e| anyhow::anyhow!("writing {}: {e}", p.display()))?;
    }
    if let Some(p) = &args.plot {
        let title = format!("{} files, K per population", outcomes.len());
        std::fs::write(p, crate::plot::render_series(&rows, &title))
            .map_err(|e| anyhow::anyhow!("writing {}: {e}", p.display()))?;
    }
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    let first_code = outcomes
        .iter()
        .map(|f| f.exit_code)
        .find(|&c| c != exit::OK);
    if args.json {
        let report = SeriesReport {
            files: outcomes,
            rows,
            failed,
            jobs,
        };
        serde_json::to_writer_pretty(&mut out, &report)?;
        writeln!(out)?;
    } else {
        print_series(&mut out, &rows)?;
        // What each file's numbers should be read with, as `analyze FILE` prints it
        // under its classes.
        for f in &outcomes {
            for w in f.analysis.iter().flat_map(|a| &a.warnings) {
                writeln!(out, "  {}: warning: {w}", short_name(&f.file))?;
            }
        }
        for f in outcomes.iter().filter(|f| f.exit_code != exit::OK) {
            eprintln!(
                "guvsort: {} (exit {})",
                f.error.as_deref().unwrap_or("failed"),
                f.exit_code
            );
        }
    }
    match first_code {
        None => Ok(()),
        Some(code) => Err(CliError {
            code,
            error: anyhow::anyhow!(
                "{failed} of {total} files failed (each is in the report with its error and exit code)"
            ),
        }),
    }
}

/// The file name of a series file, for the table (its path is in the summary).
fn short_name(file: &str) -> String {
    Path::new(file)
        .file_name()
        .map_or(file.to_owned(), |n| n.to_string_lossy().into_owned())
}

fn print_series(out: &mut impl Write, rows: &[SummaryRow]) -> std::io::Result<()> {
    writeln!(
        out,
        "{:<40} {:>8} {:>6} {:>7} {:>10} {:>22}  error",
        "file", "role", "n", "weight", "K [mN/m]", "K coll. (95 % CI)"
    )?;
    let mn = |v: Option<f64>| v.map_or("-".to_string(), |k| format!("{:.1}", k * 1e3));
    for r in rows {
        let name = short_name(&r.file);
        writeln!(
            out,
            "{:<40} {:>8} {:>6} {:>7} {:>10} {:>22}  {}",
            name,
            r.role.as_deref().unwrap_or("-"),
            r.n.map_or("-".into(), |n| n.to_string()),
            r.weight.map_or("-".into(), |w| format!("{w:.3}")),
            mn(r.k_direct_median),
            match (r.k_collective_lo, r.k_collective_hi) {
                (None, None) => mn(r.k_collective),
                (lo, hi) => format!("{} ({}–{})", mn(r.k_collective), mn(lo), mn(hi)),
            },
            r.error.as_deref().unwrap_or("")
        )?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wildcards() {
        for (p, n, want) in [
            ("*.rtdc", "a.rtdc", true),
            ("*.rtdc", "a.rtdc.bak", false),
            ("dopc_?.rtdc", "dopc_1.rtdc", true),
            ("dopc_?.rtdc", "dopc_12.rtdc", false),
            ("*", "", true),
            ("a*b*c", "aXbYc", true),
            ("a*b*c", "aXbYd", false),
            ("**x", "x", true),
            ("", "a", false),
        ] {
            assert_eq!(wildcard_match(p, n), want, "{p:?} vs {n:?}");
        }
    }

    #[test]
    fn expands_directories_and_patterns_in_order() {
        let d = tempfile::tempdir().unwrap();
        for f in ["b.rtdc", "a.tsv", "c.txt", "d.CSV"] {
            std::fs::write(d.path().join(f), "").unwrap();
        }
        let one = d.path().join("b.rtdc");
        let r = expand_inputs(std::slice::from_ref(&one)).unwrap();
        assert_eq!(
            r,
            Inputs {
                files: vec![one.clone()],
                series: false
            }
        );
        let r = expand_inputs(&[d.path().to_path_buf()]).unwrap();
        let names: Vec<_> = r
            .files
            .iter()
            .map(|p| p.file_name().unwrap().to_str().unwrap().to_string())
            .collect();
        assert_eq!(names, ["a.tsv", "b.rtdc", "d.CSV"]);
        assert!(r.series);
        let r = expand_inputs(&[d.path().join("*.rtdc"), d.path().join("a.tsv")]).unwrap();
        assert_eq!(r.files, vec![one, d.path().join("a.tsv")]);
        let e = expand_inputs(&[d.path().join("*.h5")]).unwrap_err();
        assert_eq!(e.code, exit::BAD_INPUT);
        assert!(
            e.error.to_string().contains("matches no file"),
            "{}",
            e.error
        );
    }
}
