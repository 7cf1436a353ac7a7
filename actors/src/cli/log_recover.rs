//! `colonav log-recover RUN_DIR|FILE.mcap`: rewrites MCAP logs that a run
//! left unfinished (crash, `kill -9`, full disk) into complete, indexed
//! files that every reader opens with its index (`mcap info`, Foxglove).
//! Unfinished logs are readable as they are by linear readers; `--resume`
//! does the same rewrite by itself.

use std::path::PathBuf;

use anyhow::bail;
use clap::Args;

use crate::runtime::mcap_log;

/// Arguments of `colonav log-recover`.
#[derive(Debug, Args)]
pub struct LogRecoverArgs {
    /// A run directory (all its `run*.mcap` files) or one MCAP file.
    path: PathBuf,
}

/// Recovers every unfinished log under `path`; prints one line per file.
pub fn run(a: LogRecoverArgs) -> anyhow::Result<()> {
    let files = if a.path.is_dir() {
        mcap_log::run_logs(&a.path)?
    } else if a.path.is_file() {
        vec![a.path.clone()]
    } else {
        bail!("{}: no such run directory or MCAP file", a.path.display());
    };
    if files.is_empty() {
        bail!("{}: holds no run*.mcap file", a.path.display());
    }
    for f in files {
        match mcap_log::recover(&f)? {
            None => outln!("{}: complete", f.display()),
            Some(r) => outln!(
                "{}: recovered {} messages{}",
                f.display(),
                r.messages,
                r.stopped_at.map_or(String::new(), |e| format!("; dropped a torn tail ({e})"))
            ),
        }
    }
    Ok(())
}
