//! `metrics.csv` of a run: one row per PPO update, the same columns for both
//! engines (and the same values as the `train/*` TensorBoard scalars,
//! [`update_scalars`]).
//!
//! A resumed run first cuts the file back to the checkpoint's update
//! ([`MetricsCsv::open_at`]), so every update appears once, in order, even
//! when the run that wrote it died after its last checkpoint; each row is
//! written with one `write`, and a row torn by a crash is dropped then too.

use std::fs::OpenOptions;
use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::Context;
use colonav::train::IterationStats;

/// The columns after `update, env_steps` with their values for one update:
/// the `train/<column>` TensorBoard scalars, keyed by env steps.
pub fn update_scalars(it: &IterationStats, sps: f64) -> [(&'static str, f64); 16] {
    let (w, u, r) = (&it.window, &it.update, &it.rollout);
    [
        ("episodes", it.episodes as f64),
        ("steps_per_s", sps),
        ("mean_return", w.mean_return),
        ("mean_length", w.mean_length),
        ("success_rate", w.success_rate),
        ("progress", w.mean_progress),
        ("mean_reward", r.mean_reward),
        ("pg_loss", u.pg_loss as f64),
        ("v_loss", u.v_loss as f64),
        ("entropy", u.entropy as f64),
        ("kl", u.kl as f64),
        ("clip_frac", u.clip_frac as f64),
        ("lr", u.lr as f64),
        ("explained_variance", u.explained_variance as f64),
        ("rollout_s", r.wall_s),
        ("update_s", u.wall_s as f64),
    ]
}

/// `metrics.csv`: one row per PPO update, appended.
pub struct MetricsCsv {
    file: std::fs::File,
    path: PathBuf,
    /// Length of the file after the last complete row.
    len: u64,
    /// Update of the last row (0: none).
    last_update: u64,
}

impl MetricsCsv {
    /// The column names.
    pub const HEADER: &'static str = "update,env_steps,episodes,steps_per_s,mean_return,mean_length,success_rate,progress,mean_reward,pg_loss,v_loss,entropy,kl,clip_frac,lr,explained_variance,rollout_s,update_s";

    /// Opens `path` for a run at `updates` updates: rows past that update
    /// and a row torn by a crash are dropped first (atomically; a fresh run
    /// passes 0 and starts from the header). A file with other columns (an
    /// older build's) is kept as `metrics.csv.old`.
    pub fn open_at(path: &Path, updates: u64) -> anyhow::Result<Self> {
        let kept = Self::rows_up_to(path, updates)?;
        let mut text = String::with_capacity(Self::HEADER.len() + 1 + kept.iter().map(|l| l.len() + 1).sum::<usize>());
        text.push_str(Self::HEADER);
        text.push('\n');
        for l in &kept {
            text.push_str(l);
            text.push('\n');
        }
        colonav::checkpoint::write_atomic(path, text.as_bytes())?;
        let file = OpenOptions::new().append(true).open(path).with_context(|| format!("{}: cannot open", path.display()))?;
        let last_update = kept.last().and_then(|l| l.split(',').next()).and_then(|u| u.parse().ok()).unwrap_or(0);
        Ok(Self { file, path: path.to_path_buf(), len: text.len() as u64, last_update })
    }

    /// The update of the last row in the file (0 when it has none).
    pub fn last_update(&self) -> u64 {
        self.last_update
    }

    /// The complete rows of `path` (same header) with `update ≤ updates`.
    fn rows_up_to(path: &Path, updates: u64) -> anyhow::Result<Vec<String>> {
        let text = match std::fs::read_to_string(path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
            Err(e) => return Err(e).with_context(|| format!("{}: cannot read", path.display())),
        };
        let mut lines = text.split_inclusive('\n');
        if lines.next().map(str::trim_end) != Some(Self::HEADER) {
            let old = path.with_extension("csv.old");
            std::fs::rename(path, &old).with_context(|| format!("{}: cannot rename to {}", path.display(), old.display()))?;
            eprintln!("{} has other columns than this build writes; kept as {}", path.display(), old.display());
            return Ok(Vec::new());
        }
        let columns = Self::HEADER.split(',').count();
        // One row per update, in update order: a later row of the same
        // update (a run resumed by a build that did not cut the file back)
        // replaces the earlier one.
        let mut rows: std::collections::BTreeMap<u64, &str> = std::collections::BTreeMap::new();
        for l in lines.filter(|l| l.ends_with('\n')).map(str::trim_end).filter(|l| l.split(',').count() == columns) {
            if let Some(u) = l.split(',').next().and_then(|u| u.parse::<u64>().ok()).filter(|&u| u >= 1 && u <= updates) {
                rows.insert(u, l);
            }
        }
        Ok(rows.into_values().map(str::to_string).collect())
    }

    /// Appends the row of one update, in one write; a failed write is cut
    /// back to the last complete row.
    pub fn write(&mut self, it: &IterationStats, sps: f64) -> anyhow::Result<()> {
        let (w, u, r) = (&it.window, &it.update, &it.rollout);
        let row = format!(
            "{},{},{},{:.1},{:.4},{:.1},{:.4},{:.4},{:.5},{:.5},{:.5},{:.4},{:.5},{:.4},{:.3e},{:.4},{:.3},{:.3}\n",
            it.updates, it.env_steps, it.episodes, sps, w.mean_return, w.mean_length, w.success_rate, w.mean_progress, r.mean_reward,
            u.pg_loss, u.v_loss, u.entropy, u.kl, u.clip_frac, u.lr, u.explained_variance, r.wall_s, u.wall_s
        );
        match self.file.write_all(row.as_bytes()) {
            Ok(()) => {
                self.len += row.len() as u64;
                self.last_update = it.updates;
                Ok(())
            }
            Err(e) => {
                // No half row left behind (a full disk may take part of one).
                let _ = self.file.set_len(self.len);
                Err(e).with_context(|| format!("{}: cannot write", self.path.display()))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn open_at_keeps_complete_rows_up_to_the_checkpoint() {
        let d = std::env::temp_dir().join(format!("colonav-csv-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let p = d.join("metrics.csv");
        let row = |u: u64| format!("{u},{}{}", u * 64, ",0".repeat(16));
        let mut text = format!("{}\n", MetricsCsv::HEADER);
        for u in 1..=7 {
            text.push_str(&row(u));
            text.push('\n');
        }
        text.push_str(&row(3).replace(",0,", ",9,")); // update 3 again, out of order (an older build's resume)
        text.push('\n');
        text.push_str("8,512,0,0"); // torn by a crash
        std::fs::write(&p, &text).unwrap();
        drop(MetricsCsv::open_at(&p, 5).unwrap());
        let got = std::fs::read_to_string(&p).unwrap();
        let want: String = std::iter::once(MetricsCsv::HEADER.to_string())
            .chain((1..=5).map(|u| if u == 3 { row(3).replace(",0,", ",9,") } else { row(u) }))
            .map(|l| l + "\n")
            .collect();
        assert_eq!(got, want, "one row per update, the later one of a repeated update, in order");
        assert_eq!(MetricsCsv::open_at(&p, 5).unwrap().last_update(), 5);
        drop(MetricsCsv::open_at(&p, 0).unwrap());
        assert_eq!(std::fs::read_to_string(&p).unwrap(), format!("{}\n", MetricsCsv::HEADER), "a fresh run starts over");
        // Another header (an older build's columns): kept aside, not mixed in.
        std::fs::write(&p, "update,other\n1,2\n").unwrap();
        drop(MetricsCsv::open_at(&p, 9).unwrap());
        assert_eq!(std::fs::read_to_string(&p).unwrap(), format!("{}\n", MetricsCsv::HEADER));
        assert_eq!(std::fs::read_to_string(d.join("metrics.csv.old")).unwrap(), "update,other\n1,2\n");
        let _ = std::fs::remove_dir_all(&d);
    }
}
