//! The `guvsort` binary: parses arguments and hands over to [`guvsort::cli::run`].
//! All logic lives in the library.

fn main() {
    std::process::exit(guvsort::cli::run(std::env::args_os()));
}
