//! `colonav actor-env` (hidden): one env actor as a child process of a
//! supervisor (`runtime.isolation = "process"`). It reads the run's resolved
//! config from the run directory and joins the run's iceoryx2 services.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use colonav::config::ExperimentConfig;

use crate::runtime::RunPlan;
use crate::runtime::env_actor::{self, EnvActorSpec, EnvSnapshot, FaultMode};
use crate::runtime::transport::ice::IceTransport;
use crate::runtime::transport::{ActorId, Transport};

/// Arguments the supervisor passes to an env actor process.
#[derive(Debug, Args)]
pub struct ActorEnvArgs {
    /// The run directory (holds `config.toml`).
    #[arg(long)]
    run_dir: PathBuf,
    /// The run's service prefix.
    #[arg(long)]
    prefix: String,
    /// Env actor index.
    #[arg(long)]
    actor: u32,
    /// First rollout to collect.
    #[arg(long)]
    start_rollout: u64,
    /// The run's last update.
    #[arg(long)]
    total_updates: u64,
    /// Restarts of this actor so far.
    #[arg(long, default_value_t = 0)]
    generation: u32,
    /// Env states to continue from (JSON written by the supervisor).
    #[arg(long)]
    restore: Option<PathBuf>,
    /// Fault injection: abort at this rollout.
    #[arg(long)]
    fault_at_rollout: Option<u64>,
}

/// Runs one env actor until the run's `Stop`.
pub fn run(a: ActorEnvArgs) -> anyhow::Result<()> {
    // Ctrl-C in the terminal reaches the whole process group: the supervisor
    // coordinates shutdown, so this process ignores it.
    ctrlc::set_handler(|| {}).context("cannot install the interrupt handler")?;
    // If the supervisor is killed (kill -9), this process is re-parented: end it.
    let parent = std::os::unix::process::parent_id();
    std::thread::spawn(move || {
        loop {
            std::thread::sleep(std::time::Duration::from_millis(200));
            if std::os::unix::process::parent_id() != parent {
                eprintln!("env actor: supervisor is gone; exiting");
                std::process::exit(3);
            }
        }
    });
    let cfg = ExperimentConfig::load(&a.run_dir.join("config.toml"))?;
    let mut plan = RunPlan::new(cfg, a.run_dir.clone(), a.start_rollout, a.total_updates);
    plan.prefix = a.prefix.clone();
    let restore = match &a.restore {
        Some(p) => {
            let bytes = std::fs::read(p).with_context(|| format!("cannot read {}", p.display()))?;
            Some(serde_json::from_slice::<Vec<EnvSnapshot>>(&bytes).with_context(|| format!("{}: env states do not decode", p.display()))?)
        }
        None => None,
    };
    let spec = EnvActorSpec {
        actor: a.actor,
        start_rollout: a.start_rollout,
        restore,
        generation: a.generation,
        fault_at_rollout: a.fault_at_rollout,
        fault_mode: FaultMode::Abort,
    };
    let transport = IceTransport::new(&plan.prefix, plan.cfg.runtime.env_actors);
    let ep = transport.endpoint(ActorId::Env(a.actor))?;
    env_actor::run(&plan, spec, &*ep, &mut || {})
}
