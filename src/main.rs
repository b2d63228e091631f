//! The `guvsort` binary: the command line (`cli`, private to the binary: argument
//! definitions, the commands, everything that prints) over the library crates, which
//! the `guvsort` library re-exports under their module names (`use guvsort::*` makes
//! them `crate::…` here).

use guvsort::*;

mod cli;

fn main() {
    std::process::exit(cli::run(std::env::args_os()));
}
