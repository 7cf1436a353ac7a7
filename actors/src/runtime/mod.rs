//! The actor runtime: env actors, one inference actor, the learner and the
//! logger, exchanging messages over a [`transport`] and started, watched and
//! restarted by the [`supervisor`]. The RL and simulation maths all live in
//! the `colonav` library; this module only moves data between its pieces.
//!
//! One step (DESIGN.md, "Data flow of one step"): an env actor renders its
//! envs' frames into a loaned frame batch → the inference actor perceives
//! them in place, batches the policy forward pass and replies per env → the
//! env actor samples actions, steps and computes rewards → complete rollout
//! fragments go to the learner → new weights go back to inference.

pub mod cluster;
pub mod depth_pool;
pub mod env_actor;
pub mod inference;
pub mod learner;
pub mod logger;
pub mod mcap_log;
pub mod metrics_csv;
pub mod perception;
pub mod supervisor;
pub mod tensorboard;
pub mod train_log;
pub mod transport;
pub mod video;
pub mod wire;

use std::path::PathBuf;

use colonav::config::ExperimentConfig;

/// What every actor of a run knows about it.
#[derive(Debug, Clone)]
pub struct RunPlan {
    /// The resolved config.
    pub cfg: ExperimentConfig,
    /// Its TOML text (hashed into checkpoints).
    pub config_toml: String,
    /// `train.envs / runtime.env_actors`.
    pub envs_per_actor: usize,
    /// Train until this many PPO updates in total.
    pub total_updates: u64,
    /// Updates already done (resume).
    pub start_updates: u64,
    /// The run directory.
    pub run_dir: PathBuf,
    /// Shared-memory service prefix of this run (unique per run and start).
    pub prefix: String,
    /// The resumed checkpoint's [`learner::UPDATE_ROW_BLOB`], if it has one.
    pub resume_row: Option<Vec<u8>>,
    /// Env actors on this host, whose requests this host's inference actor
    /// answers: all of `runtime.env_actors` on one host, fewer in a run split
    /// over rollout hosts ([`cluster`]). The inference actor batches over them
    /// (it does not wait for frames that come to another host's inference).
    pub host_env_actors: usize,
}

impl RunPlan {
    /// The plan of `cfg` in `run_dir`, training until `total_updates`.
    pub fn new(cfg: ExperimentConfig, run_dir: PathBuf, start_updates: u64, total_updates: u64) -> Self {
        let envs_per_actor = cfg.runtime.envs_per_actor(cfg.train.envs);
        let config_toml = cfg.to_toml_string();
        let t = wire::now_ns();
        let prefix = format!("{}-{}", std::process::id(), t % 1_000_000_000_000);
        let host_env_actors = cfg.runtime.cluster.local_actors(cfg.runtime.env_actors);
        Self { cfg, config_toml, envs_per_actor, total_updates, start_updates, run_dir, prefix, resume_row: None, host_env_actors }
    }
}
