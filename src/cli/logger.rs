//! The binary's logger: what the library crates say through the `log` crate
//! (the serve loop's warnings and notes) printed on stderr, one line each, as
//! `guvsort serve: …`; debug lines (each measurement's values, a line per population
//! report) only with `--verbose`, and without the prefix.

use log::{Level, LevelFilter, Log, Metadata, Record};

struct Stderr {
    max: Level,
}

impl Log for Stderr {
    fn enabled(&self, m: &Metadata) -> bool {
        m.target().starts_with("guvsort") && m.level() <= self.max
    }

    fn log(&self, r: &Record) {
        if !self.enabled(r.metadata()) {
            return;
        }
        match r.level() {
            Level::Debug | Level::Trace => eprintln!("{}", r.args()),
            _ => eprintln!("guvsort serve: {}", r.args()),
        }
    }

    fn flush(&self) {}
}

/// Installs the logger once for the process (later calls keep the first).
pub fn install(verbose: bool) {
    let max = if verbose { Level::Debug } else { Level::Info };
    if log::set_boxed_logger(Box::new(Stderr { max })).is_ok() {
        log::set_max_level(if verbose {
            LevelFilter::Debug
        } else {
            LevelFilter::Info
        });
    }
}
