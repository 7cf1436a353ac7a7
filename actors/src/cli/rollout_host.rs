//! `colonav rollout-host`: runs env actors (and their inference actor) of a
//! run whose learner was started with `colonav train … --listen`, on this
//! machine ([`crate::runtime::cluster::host`]).

use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context;
use clap::Args;

use crate::runtime::cluster::host::{self, HostOptions};

/// Arguments of `colonav rollout-host`.
#[derive(Debug, Args)]
pub struct RolloutHostArgs {
    /// The learner's endpoint, `tcp/HOST:PORT` (its `--listen`).
    #[arg(long, value_name = "ENDPOINT")]
    connect: String,
    /// Env actors to run here.
    #[arg(long, value_name = "N")]
    env_actors: usize,
    /// Envs per env actor (must equal the run's train.envs / runtime.env_actors).
    #[arg(long, value_name = "M")]
    envs_per_actor: usize,
    /// Join only the run with this id (the learner prints it).
    #[arg(long)]
    run_id: Option<String>,
    /// Join only a run with this config (compared by the hash of its resolved config).
    #[arg(long, value_name = "CONFIG")]
    config: Option<PathBuf>,
    /// Where this host keeps its files (default: a directory under the system's temporary directory).
    #[arg(long)]
    work_dir: Option<PathBuf>,
    /// A file holding this host's `user:password` (one line), when the
    /// learner requires credentials (its runtime.cluster.credentials); the
    /// password is never given on the command line.
    #[arg(long, value_name = "FILE")]
    credentials: Option<PathBuf>,
    /// Give up if no learner answers within this many seconds.
    #[arg(long, default_value_t = 300.0)]
    join_timeout: f64,
    /// When the learner stops before the end of its run (Ctrl-C, an error)
    /// or is lost (its beat stopped), stop this host's env actors and wait
    /// this many seconds for it to answer again (restarted with --resume
    /// latest, connection back) before giving up with exit status 1. A
    /// learner that finishes its run ends the host (status 0).
    #[arg(long, default_value_t = 600.0)]
    rejoin_timeout: f64,
}

/// Runs the rollout host until the learner finishes the run (or does not
/// come back within `--rejoin-timeout`).
pub fn run(a: RolloutHostArgs) -> anyhow::Result<()> {
    colonav::config::check_tcp_endpoint(&a.connect).map_err(|m| anyhow::anyhow!("--connect {m}"))?;
    if !(1..=64).contains(&a.env_actors) {
        anyhow::bail!("--env-actors = {} is outside [1, 64]", a.env_actors);
    }
    if !(1..=4096).contains(&a.envs_per_actor) {
        anyhow::bail!("--envs-per-actor = {} is outside [1, 4096]", a.envs_per_actor);
    }
    for (flag, v) in [("--join-timeout", a.join_timeout), ("--rejoin-timeout", a.rejoin_timeout)] {
        if !(v.is_finite() && v > 0.0) {
            anyhow::bail!("{flag} = {v} must be a positive number of seconds");
        }
    }
    let config_hash = match &a.config {
        Some(p) => {
            let cfg = colonav::config::ExperimentConfig::load(p)?;
            Some(crate::runtime::cluster::join::config_hash(&cfg.to_toml_string()))
        }
        None => None,
    };
    // Ctrl-C ends the host; the learner notices the silence (its heartbeats stop).
    // A learner's Ctrl-C does not: the host waits for the resumed learner.
    let work_dir = a.work_dir.clone().unwrap_or_else(|| std::env::temp_dir().join(format!("colonav-rollout-host-{}", std::process::id())));
    let opts = HostOptions {
        connect: a.connect.clone(),
        env_actors: a.env_actors,
        envs_per_actor: a.envs_per_actor,
        run_id: a.run_id.clone(),
        config_hash,
        work_dir,
        join_timeout: Duration::from_secs_f64(a.join_timeout),
        rejoin_timeout: Duration::from_secs_f64(a.rejoin_timeout),
        auth: match &a.credentials {
            Some(p) => crate::runtime::cluster::auth::open(p, "--credentials")?,
            None => crate::runtime::cluster::auth::Auth::None,
        },
    };
    let s = host::run(&opts).with_context(|| format!("rollout host for {}", a.connect))?;
    outln!(
        "run {} done: env actors {}..{}; sent {} messages ({} bytes) to the learner, received {} ({} bytes); joined {} time(s)",
        s.run_id, s.actors.start, s.actors.end, s.sent.0, s.sent.1, s.received.0, s.received.1, s.joins
    );
    Ok(())
}
