//! `colonav inspect`: what a checkpoint holds.

use std::path::PathBuf;

use clap::Args;

/// Arguments of `colonav inspect`.
#[derive(Debug, Args)]
pub struct InspectArgs {
    /// Checkpoint file (`.cnav`).
    checkpoint: PathBuf,
}

/// Prints the format version, counters, config hash and the hashes of weights,
/// optimizer state and normalisers.
pub fn run(a: InspectArgs) -> anyhow::Result<()> {
    let s = colonav::checkpoint::inspect(&a.checkpoint)?;
    super::write_stdout(&format!("{s}\n"))
}
