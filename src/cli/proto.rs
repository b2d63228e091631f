//! `guvsort proto --layout [--json]`: the wire layout as data.
//!
//! Why: labs write acquisition and gate code in Python or C, not Rust. iceoryx2 matches
//! payloads only by type name, size and alignment, so a foreign mirror whose *fields* are
//! off by a few bytes would connect and misread silently. This command prints the layout
//! computed from the Rust definitions ([`guvsort_proto::layouts`]) so that mirrors
//! (`clients/python/guvsort_client/wire.py`, `proto/include/guvsort_proto.h`) can be
//! checked against it mechanically — and are, by `tests/it/python_layout.rs`,
//! `tests/it/c_layout.rs` and the README drift test in this module.
//!
//! The JSON form and the tables are [`guvsort_proto::layout`]'s (feature `layout`),
//! computed from the same definitions the transports use.

use clap::Args;
use guvsort_proto::layout::{layout_json, layout_tables};

/// Arguments of `guvsort proto`.
#[derive(Debug, Clone, Default, Args)]
pub struct ProtoArgs {
    /// Print every wire type's type name, size, alignment and field offsets/types/units
    /// (what `guvsort proto` prints without a flag too).
    #[arg(long)]
    pub layout: bool,
    /// The layout as one JSON object instead of tables.
    #[arg(long)]
    pub json: bool,
}

/// Runs `guvsort proto`.
///
/// # Errors
///
/// If stdout cannot be written.
pub fn run(args: &ProtoArgs) -> Result<(), anyhow::Error> {
    use std::io::Write as _;
    // The layout is all this command prints: `--layout` only says so.
    let out = if args.json {
        let mut s = serde_json::to_string_pretty(&layout_json())?;
        s.push('\n');
        s
    } else {
        layout_tables()
    };
    let mut stdout = std::io::stdout().lock();
    stdout.write_all(out.as_bytes())?;
    stdout.flush()?;
    Ok(())
}
