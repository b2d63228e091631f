//! The `guvsort` binary: the command line (`cli`, private to the binary: argument
//! definitions, the commands, everything that prints) over the library crates, which
//! the `guvsort` library re-exports under their module names (`use guvsort::*` makes
//! them `crate::…` here).

use guvsort::*;

mod cli;

/// The heap of the binary (feature `mimalloc`, on by default): mimalloc, not the C
/// library's malloc. `analyze` of 20 000 stored contours spends about a tenth of its
/// CPU time in malloc and free under glibc, most of it in the HDF5 reader's per-dataset
/// records, which cannot be reused from here; with mimalloc the command is ≈ 15 %
/// faster (README "Speed"). The sorter's hot path allocates nothing either way.
#[cfg(feature = "mimalloc")]
#[global_allocator]
static HEAP: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() {
    std::process::exit(cli::run(std::env::args_os()));
}
