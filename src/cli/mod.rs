//! The command line: argument definitions and the commands that wire library parts
//! together. `main.rs` only calls [`run`]; every command's logic lives in the library
//! modules, this module does argument parsing, file I/O at the edges and printing.
//!
//! Exit codes (also in `--help`): 0 success, 1 runtime failure, 2 usage error,
//! 3 bad input (file, metadata, config), 4 nothing to analyse (no event passed).

pub mod analyze;
#[cfg(any(feature = "iceoryx2", feature = "zenoh"))]
pub mod bench;
#[cfg(any(feature = "iceoryx2", feature = "zenoh"))]
pub mod demo;
mod file;
#[cfg(any(feature = "iceoryx2", feature = "zenoh"))]
pub mod gate;
#[cfg(any(feature = "iceoryx2", feature = "zenoh"))]
pub mod live;
mod logger;
pub mod proto;
pub mod series;
// Only the commands that run until stopped (serve, gate, monitor: `live`) need them.
#[cfg(any(feature = "iceoryx2", feature = "zenoh"))]
mod signals;
pub mod simulate;

use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};
use std::path::Path;

/// Exit codes of the `guvsort` binary.
pub mod exit {
    pub const OK: i32 = 0;
    pub const FAILURE: i32 = 1;
    pub const USAGE: i32 = 2;
    pub const BAD_INPUT: i32 = 3;
    pub const NO_EVENTS: i32 = 4;
}

/// An error with the exit code it maps to.
#[derive(Debug)]
pub struct CliError {
    pub code: i32,
    pub error: anyhow::Error,
}

impl CliError {
    pub fn bad_input(e: impl Into<anyhow::Error>) -> Self {
        CliError {
            code: exit::BAD_INPUT,
            error: e.into(),
        }
    }
}

impl<E: Into<anyhow::Error>> From<E> for CliError {
    /// Exit 1, or 3 for a transport configuration that cannot work (an endpoint that
    /// is not one, a client that listens, …: the flags' or the config's fault).
    fn from(e: E) -> Self {
        let error = e.into();
        if error.chain().any(|c| {
            matches!(
                c.downcast_ref::<crate::transport::TransportError>(),
                Some(crate::transport::TransportError::Config(_))
            )
        }) {
            return CliError::bad_input(error);
        }
        CliError {
            code: exit::FAILURE,
            error,
        }
    }
}

pub type CliResult = Result<(), CliError>;

const AFTER_HELP: &str = "\
Start with `guvsort demo` (a simulated mixed DOPC + SM/Chol measurement, replayed through
the live service) or `guvsort analyze FILE.rtdc` (the paper's batch method on a file).

Units: area µm², channel width µm, flow rate µL/s, viscosity mPa·s, K in N/m.
The science (features, pixelation correction, viscosity, both K laws and their unit
convention) is documented in the module docs and in the README.

Exit codes: 0 success, 1 runtime failure, 2 usage error, 3 bad input (file, metadata,
config), 4 nothing to analyse (no event passed the filters).";

/// guvsort — real-time mechanical sorting of giant unilamellar vesicles (RT-DC).
///
/// Turns each vesicle's contour into deformation D and area A, D into the membrane's
/// area expansion modulus K (Kloppe et al.'s direct law), assigns it to a population
/// (Gaussian mixture on ln K) and decides whether to sort it.
#[derive(Debug, Parser)]
#[command(name = "guvsort", version, about, long_about, after_long_help = AFTER_HELP, after_help = AFTER_HELP)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Batch analysis of a measurement (.rtdc, or a TSV/CSV export) or of a series of
    /// them in parallel: features, pixelation correction, direct-law K, Gaussian
    /// mixture, collective K per class.
    // Boxed: 280 bytes, the others (without a transport) are < 50 (large_enum_variant).
    Analyze(Box<analyze::AnalyzeArgs>),
    /// Write a synthetic measurement (.rtdc) with ground truth, built as SCIENCE §8
    /// says: shapes rasterised on the pixel grid and traced, so pixelation is real.
    Simulate(simulate::SimulateArgs),
    /// The live sorter: contours in over iceoryx2 or zenoh, one sort decision per event
    /// out, running population K reports.
    #[cfg(any(feature = "iceoryx2", feature = "zenoh"))]
    Serve(live::ServeArgs),
    /// Publish a recorded (or simulated) measurement's contours as the acquisition
    /// software would, and check that every event gets exactly one decision.
    #[cfg(any(feature = "iceoryx2", feature = "zenoh"))]
    Replay(live::ReplayArgs),
    /// The sort gate: times a pulse per SORT decision to the vesicle's arrival at the
    /// actuator, applies the coincidence rule (purity / yield / single), fires to its
    /// outputs (printed line, serial port), and counts fired, late and aborted sorts.
    #[cfg(any(feature = "iceoryx2", feature = "zenoh"))]
    Gate(Box<gate::GateArgs>),
    /// Live table of the population reports (K per class ± CI, weights, counts, rates).
    #[cfg(any(feature = "iceoryx2", feature = "zenoh"))]
    Monitor(live::MonitorArgs),
    /// The README's main command: a simulated mixed measurement through replay → serve →
    /// gate on this machine, compared with the batch analysis.
    #[cfg(any(feature = "iceoryx2", feature = "zenoh"))]
    Demo(demo::DemoArgs),
    /// The wire format as data: every type's iceoryx2 type name, size, alignment and
    /// each field's offset, type and unit (`--layout [--json]`), for clients in other
    /// languages.
    Proto(proto::ProtoArgs),
    /// Benchmarks: per-event compute, end-to-end latency against the bare transport,
    /// zero-loss throughput, error of the running K against run time; writes a report
    /// with plots (`--quick` for a smoke run).
    #[cfg(any(feature = "iceoryx2", feature = "zenoh"))]
    Bench(bench::BenchArgs),
}

/// Parses the arguments and runs the command; returns the process exit code.
pub fn run<I, T>(args: I) -> i32
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    let cli = match command()
        .try_get_matches_from(args)
        .and_then(|m| Cli::from_arg_matches(&m))
    {
        Ok(c) => c,
        Err(e) => {
            let _ = e.print();
            return if e.use_stderr() {
                exit::USAGE
            } else {
                exit::OK
            };
        }
    };
    // What the library says (log) goes to stderr; the serve loop's detail lines only
    // with `serve --verbose`.
    #[cfg(any(feature = "iceoryx2", feature = "zenoh"))]
    logger::install(matches!(&cli.command, Command::Serve(a) if a.verbose));
    #[cfg(not(any(feature = "iceoryx2", feature = "zenoh")))]
    logger::install(false);
    let r = match cli.command {
        Command::Analyze(a) => analyze::run(&a),
        Command::Simulate(a) => simulate::run(&a),
        #[cfg(any(feature = "iceoryx2", feature = "zenoh"))]
        Command::Serve(a) => live::run_serve(&a),
        #[cfg(any(feature = "iceoryx2", feature = "zenoh"))]
        Command::Replay(a) => live::run_replay(&a),
        #[cfg(any(feature = "iceoryx2", feature = "zenoh"))]
        Command::Gate(a) => gate::run_gate(&a),
        #[cfg(any(feature = "iceoryx2", feature = "zenoh"))]
        Command::Monitor(a) => live::run_monitor(&a),
        #[cfg(any(feature = "iceoryx2", feature = "zenoh"))]
        Command::Demo(a) => demo::run(&a),
        Command::Proto(a) => proto::run(&a).map_err(CliError::from),
        #[cfg(any(feature = "iceoryx2", feature = "zenoh"))]
        Command::Bench(a) => bench::run(&a).map_err(CliError::from),
    };
    match r {
        Ok(()) => exit::OK,
        Err(e) => {
            eprintln!("guvsort: error: {}", error_chain(&e.error));
            e.code
        }
    }
}

/// The command line, every option taking negative numbers
/// ([`crate::options::with_negative_values`]).
fn command() -> clap::Command {
    crate::options::with_negative_values(Cli::command())
}

/// Refuses, before any work, an output file that cannot be written where it is asked
/// for: its directory does not exist (or is not a directory), or the path is a
/// directory. Exit 3, naming the option (`what`) and the path. Run at the start of a
/// command, so that a long analysis or a live run does not end (or go on) without
/// its output.
pub fn check_output(what: &str, path: &Path) -> Result<(), CliError> {
    let bad = |why: String| {
        Err(CliError::bad_input(anyhow::anyhow!(
            "{what} {}: {why}",
            path.display()
        )))
    };
    if path.is_dir() {
        return bad("is a directory; give a file name".into());
    }
    match path.parent() {
        Some(d) if !d.as_os_str().is_empty() && !d.is_dir() => bad(format!(
            "directory {} {}",
            d.display(),
            if d.exists() {
                "is not a directory"
            } else {
                "does not exist"
            }
        )),
        _ => Ok(()),
    }
}

/// An error and its causes joined by ": ", leaving out a cause whose text the message
/// already holds (library errors often print their source themselves).
pub fn error_chain(e: &anyhow::Error) -> String {
    let mut out = e.to_string();
    for cause in e.chain().skip(1) {
        let c = cause.to_string();
        if !out.contains(&c) {
            out.push_str(": ");
            out.push_str(&c);
        }
    }
    out
}

/// A progress bar on stderr for long work (indicatif), shown only when stderr is a
/// terminal and the work has at least 5000 steps.
pub struct Progress {
    bar: Option<indicatif::ProgressBar>,
}

impl Progress {
    pub fn new(label: &'static str, total: usize) -> Self {
        use std::io::IsTerminal;
        let shown = total >= 5000 && std::io::stderr().is_terminal();
        let bar = shown.then(|| {
            let bar = indicatif::ProgressBar::new(total as u64);
            bar.set_style(
                indicatif::ProgressStyle::with_template(
                    "{msg}: {pos}/{len} ({percent} %) [{elapsed}, about {eta} left]",
                )
                .expect("a valid template"),
            );
            bar.set_message(label);
            bar
        });
        Progress { bar }
    }
    pub fn tick(&mut self, done: usize) {
        if let Some(bar) = &self.bar {
            bar.set_position(done as u64);
            if bar.length().is_some_and(|n| done as u64 >= n) {
                bar.finish();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::error_chain;

    #[test]
    fn error_chain_names_each_cause_once() {
        // IoError::Os prints its OS error itself and also gives it as its source.
        let e = crate::io::RtdcFile::open(std::path::Path::new("/nonexistent/m.rtdc"))
            .expect_err("missing file");
        let s = error_chain(&anyhow::Error::from(e));
        assert_eq!(s.matches("No such file or directory").count(), 1, "{s}");
        assert!(s.starts_with("/nonexistent/m.rtdc: "), "{s}");
        // A context line above a cause keeps both.
        let e = anyhow::anyhow!("disk full").context("writing /tmp/out.rtdc");
        assert_eq!(error_chain(&e), "writing /tmp/out.rtdc: disk full");
    }
}
