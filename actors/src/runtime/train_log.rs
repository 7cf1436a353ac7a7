//! The scalar logs of a training run, written the same way by the logger
//! actor and by the synchronous trainer: `metrics.csv` (one row per update)
//! and TensorBoard event files under `tb/` — every `metrics.csv` column as
//! `train/<column>` keyed by env steps, each finished episode's return,
//! length, success, progress and paper metrics as `episode/<name>` at the
//! env step it ended, and an `RGB | depth | target` strip
//! (`frames/rgb_depth_target`) every [`IMAGE_EVERY_UPDATES`] updates.
//!
//! Opening the logs for a resumed run cuts both back to the checkpoint
//! ([`TrainLog::open`]). A write that fails (disk full, file size limit)
//! costs only that file: one line on stderr, no more data to it, training
//! goes on — the checkpoints are what must not be lost.

use std::path::{Path, PathBuf};

use colonav::eval::EpisodeMetrics;
use colonav::train::IterationStats;

use super::metrics_csv::{MetricsCsv, update_scalars};
use super::tensorboard::{self, TbWriter};

/// An image strip goes to TensorBoard at most once per this many updates.
pub const IMAGE_EVERY_UPDATES: u64 = 10;

/// The TensorBoard directory of a run.
pub fn tb_dir(run_dir: &Path) -> PathBuf {
    run_dir.join("tb")
}

/// The `episode/<name>` scalars of one finished episode.
pub fn episode_scalars(episode_return: f64, length: f64, success: bool, progress: f64, m: &EpisodeMetrics) -> Vec<(&'static str, f64)> {
    let mut v = vec![
        ("episode/return", episode_return),
        ("episode/length", length),
        ("episode/success", success as u8 as f64),
        ("episode/progress", progress),
        ("episode/s_nav", m.s_nav),
        ("episode/collision_steps", m.collision_steps as f64),
        ("episode/path_length_mm", m.path_length_mm),
    ];
    if let Some(d) = m.d_geo {
        v.push(("episode/d_geo", d));
    }
    if let Some(d) = m.d_geo_true {
        v.push(("episode/d_geo_true", d));
    }
    if let Some(j) = m.jerk_mm_s3 {
        v.push(("episode/jerk_mm_s3", j));
    }
    v
}

/// `metrics.csv` and `tb/` of one start of a run.
pub struct TrainLog {
    csv: Option<MetricsCsv>,
    tb: Option<TbWriter>,
    /// Episodes waiting for the update whose rollout they ended in, so each
    /// tag's steps reach TensorBoard in order.
    pending_episodes: Vec<(u64, Vec<(&'static str, f64)>)>,
    /// Env steps of the newest update logged.
    last_step: u64,
    /// The update of the newest image.
    last_image_update: Option<u64>,
    last_update: u64,
}

impl TrainLog {
    /// Opens the logs of `run_dir` for a run that has done `updates` updates
    /// and `env_steps` env steps (0 and 0 for a fresh run): `metrics.csv`
    /// keeps its rows up to `updates`, `tb/` its events up to `env_steps`,
    /// and a new event file is started. `last_row` is the checkpoint's own
    /// update (`it`, steps/s) when it has one: written again if the file
    /// lacks it (the actor engine's logger writes rows after the learner
    /// checkpoints, so a kill in between loses the row otherwise).
    ///
    /// A log that cannot be opened (read-only directory, file size limit)
    /// costs one line on stderr and that log, never the run.
    pub fn open(run_dir: &Path, updates: u64, env_steps: u64, last_row: Option<(IterationStats, f64)>) -> Self {
        let csv = match MetricsCsv::open_at(&run_dir.join("metrics.csv"), updates) {
            Ok(c) => Some(c),
            Err(e) => {
                eprintln!("warning: {e:#}; no rows go to metrics.csv (training goes on)");
                None
            }
        };
        let dir = tb_dir(run_dir);
        let tb = tensorboard::cut_back(&dir, env_steps).and_then(|cut| {
            if cut.dropped_events > 0 && updates > 0 {
                eprintln!(
                    "TensorBoard: dropped {} events after env step {env_steps} (the checkpoint) from {} file(s) in {}",
                    cut.dropped_events,
                    cut.files + cut.removed,
                    dir.display()
                );
            }
            TbWriter::create(&dir)
        });
        let tb = match tb {
            Ok(tb) => Some(tb),
            Err(e) => {
                eprintln!("warning: {e}; no TensorBoard events are written (training goes on)");
                None
            }
        };
        let missing_row = csv.as_ref().is_some_and(|c| c.last_update() < updates);
        let mut log = Self {
            csv,
            tb,
            pending_episodes: Vec::new(),
            last_step: env_steps,
            // A resumed run's first image comes IMAGE_EVERY_UPDATES after the
            // checkpoint, not at its step again.
            last_image_update: (updates > 0).then_some(updates),
            last_update: updates,
        };
        if let Some((it, sps)) = last_row.filter(|(it, _)| missing_row && it.updates == updates && it.env_steps == env_steps) {
            eprintln!("metrics.csv: wrote the row of update {updates} from the checkpoint (the run had stopped before logging it)");
            log.update(&it, sps);
        }
        log
    }

    /// Logs one update: its `metrics.csv` row, the episodes that ended up to
    /// its env steps, then its `train/*` scalars.
    pub fn update(&mut self, it: &IterationStats, sps: f64) {
        if let Some(csv) = &mut self.csv {
            if let Err(e) = csv.write(it, sps) {
                eprintln!("warning: {e:#}; no more rows go to metrics.csv (training goes on)");
                self.csv = None;
            }
        }
        self.last_step = it.env_steps;
        self.last_update = it.updates;
        self.write_episodes(Some(it.env_steps));
        let mut values: Vec<(String, f64)> = update_scalars(it, sps).iter().map(|&(k, v)| (format!("train/{k}"), v)).collect();
        values.push(("train/updates".into(), it.updates as f64));
        let refs: Vec<(&str, f64)> = values.iter().map(|(k, v)| (k.as_str(), *v)).collect();
        self.with_tb(|tb| {
            tb.scalars(it.env_steps, &refs)?;
            tb.flush()
        });
    }

    /// Queues a finished episode's scalars at `env_steps` (when it ended);
    /// they are written with the update whose rollout holds that step.
    pub fn episode(&mut self, env_steps: u64, values: Vec<(&'static str, f64)>) {
        self.pending_episodes.push((env_steps, values));
    }

    /// Whether an image strip is due (the first update, then every [`IMAGE_EVERY_UPDATES`]).
    pub fn image_due(&self) -> bool {
        self.tb.is_some() && self.last_image_update.is_none_or(|u| self.last_update >= u + IMAGE_EVERY_UPDATES)
    }

    /// Logs an RGB8 image (`width × height`) at the newest update's env steps.
    pub fn image(&mut self, tag: &str, width: u32, height: u32, rgb: &[u8]) {
        self.last_image_update = Some(self.last_update);
        let step = self.last_step;
        self.with_tb(|tb| {
            tb.image_rgb(tag, step, width, height, rgb)?;
            tb.flush()
        });
    }

    /// The TensorBoard writer, while it works (for further tags; write each
    /// tag in step order and flush).
    #[allow(dead_code)] // API for further writers (episode videos)
    pub fn tb(&mut self) -> Option<&mut TbWriter> {
        self.tb.as_mut()
    }

    /// Writes what is still queued (episodes after the last update).
    pub fn finish(&mut self) {
        self.write_episodes(None);
        self.with_tb(|tb| tb.flush());
    }

    fn write_episodes(&mut self, up_to: Option<u64>) {
        self.pending_episodes.sort_by_key(|e| e.0);
        let n = match up_to {
            Some(s) => self.pending_episodes.partition_point(|e| e.0 <= s),
            None => self.pending_episodes.len(),
        };
        let due: Vec<_> = self.pending_episodes.drain(..n).collect();
        for (step, values) in due {
            self.with_tb(|tb| tb.scalars(step, &values));
        }
    }

    /// Runs `f` on the writer; a failure drops it with one line on stderr.
    fn with_tb(&mut self, f: impl FnOnce(&mut TbWriter) -> Result<(), tensorboard::TbError>) {
        if let Some(tb) = &mut self.tb {
            if let Err(e) = f(tb) {
                eprintln!("warning: {e}; no more TensorBoard events are written (training goes on)");
                self.tb = None;
            }
        }
    }
}
