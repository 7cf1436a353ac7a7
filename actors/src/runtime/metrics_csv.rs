//! `metrics.csv` of a run: one row per PPO update, the same columns for both engines.

use std::fs::OpenOptions;
use std::io::Write;
use std::path::Path;

use anyhow::Context;
use colonav::train::IterationStats;

/// `metrics.csv`: one row per PPO update, appended (a resumed run continues the file).
pub struct MetricsCsv {
    file: std::fs::File,
}

impl MetricsCsv {
    /// The column names.
    pub const HEADER: &'static str = "update,env_steps,episodes,steps_per_s,mean_return,mean_length,success_rate,progress,mean_reward,pg_loss,v_loss,entropy,kl,clip_frac,lr,explained_variance,rollout_s,update_s";

    /// Opens (appends to) `path`, writing the header if the file is new.
    pub fn open(path: &Path) -> anyhow::Result<Self> {
        let new = !path.exists();
        let mut file = OpenOptions::new().create(true).append(true).open(path).with_context(|| format!("cannot open {}", path.display()))?;
        if new {
            writeln!(file, "{}", Self::HEADER)?;
        }
        Ok(Self { file })
    }

    /// Appends the row of one update.
    pub fn write(&mut self, it: &IterationStats, sps: f64) -> anyhow::Result<()> {
        let (w, u, r) = (&it.window, &it.update, &it.rollout);
        writeln!(
            self.file,
            "{},{},{},{:.1},{:.4},{:.1},{:.4},{:.4},{:.5},{:.5},{:.5},{:.4},{:.5},{:.4},{:.3e},{:.4},{:.3},{:.3}",
            it.updates, it.env_steps, it.episodes, sps, w.mean_return, w.mean_length, w.success_rate, w.mean_progress, r.mean_reward,
            u.pg_loss, u.v_loss, u.entropy, u.kl, u.clip_frac, u.lr, u.explained_variance, r.wall_s, u.wall_s
        )?;
        Ok(())
    }
}
