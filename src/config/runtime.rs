//! `[runtime]`: how the actor runtime lays out a training run — how many env
//! actors, how they are isolated, how inference batches. None of it changes
//! the maths of an update: with `max_policy_lag = 0` a run is on-policy
//! exactly as the synchronous trainer.

use serde::{Deserialize, Serialize};

use super::check_count;

/// Which engine `colonav train` runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Engine {
    /// Env, inference, learner and logger actors over shared-memory channels (default).
    #[default]
    Actors,
    /// The single-threaded synchronous trainer, bitwise reproducible (`--deterministic`).
    Sync,
}

/// How actors are isolated from each other.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Isolation {
    /// Every actor is a thread of one process (default).
    #[default]
    Thread,
    /// Env actors are child processes of the same binary; inference, learner
    /// and logger stay threads of the supervising process.
    Process,
}

/// The channel implementation between actors.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TransportKind {
    /// iceoryx2 zero-copy shared memory with event wake-ups (default; threads or processes).
    #[default]
    Iceoryx2,
    /// In-process crossbeam channels (threads only; tests and debugging).
    Crossbeam,
}

/// The `[runtime]` section. See the module docs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RuntimeConfig {
    /// Engine of `colonav train` (`--deterministic` selects `sync`).
    pub engine: Engine,
    /// Env actors; `train.envs` is split evenly between them, in [1, 64].
    pub env_actors: usize,
    /// Threads or child processes.
    pub isolation: Isolation,
    /// Channel implementation.
    pub transport: TransportKind,
    /// Most env frames the inference actor batches into one forward pass,
    /// in [1, 4096]; 0 = all envs of the run (of this host, when rollout hosts run some).
    pub max_batch: usize,
    /// Longest the inference actor waits for more rows once it has some, µs,
    /// ≤ 1 s, with learned depth; ground-truth requests are answered at once.
    pub max_wait_us: u64,
    /// Threads the inference actor splits a learned-depth batch over, in
    /// [0, 64]; 0 (default) = one per core. A frame's depth does not depend
    /// on the split (`colonav::depth::engine`), so neither does the run.
    /// Omitted from the resolved config while 0.
    #[serde(skip_serializing_if = "is_zero")]
    pub inference_threads: usize,
    /// How many PPO updates the acting policy may lag the learner, in [0, 8].
    /// 0 = strictly on-policy (env actors wait for the new weights at each
    /// rollout boundary); then a run does not depend on actor counts or timing.
    pub max_policy_lag: u64,
    /// Log every this many steps of env 0's frames (RGB, depth, target, pose)
    /// to the run's MCAP file; 0 = none, ≤ 1e6.
    pub log_frame_every: u64,
    /// An actor that sends no heartbeat for this long is declared dead, s, in (0, 3600].
    pub heartbeat_timeout_s: f32,
    /// Restarts of failed env actors allowed per run before it aborts, ≤ 1000.
    pub max_restarts: u32,
    /// Where the depth source lived before it moved to `[nav]`: read so that
    /// older checkpoints still load (`"ground_truth"`, their only value then
    /// in use, is ignored); never written.
    #[serde(rename = "depth_source", skip_serializing)]
    pub legacy_depth_source: Option<crate::nav::DepthSource>,
    /// Likewise for the old `runtime.depth_weights`; never written.
    #[serde(rename = "depth_weights", skip_serializing)]
    pub legacy_depth_weights: Option<std::path::PathBuf>,
    /// `[runtime.cluster]`: env actors on other machines. A launch setting
    /// like `--listen`: it never changes what is trained (a split run is
    /// bitwise the run on one host), so it is not written into the
    /// resolved config or checkpoints.
    #[serde(skip_serializing)]
    pub cluster: ClusterConfig,
}

/// `[runtime.cluster]`: the learner's side of a run whose env actors are
/// split between this host and rollout hosts (`colonav rollout-host`).
/// Invariant: the run's layout is `runtime.env_actors` env actors of the same
/// size in one global order; actors `0 .. local_env_actors` run here, the
/// rest on rollout hosts, assigned in the order the hosts join.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ClusterConfig {
    /// Zenoh endpoint the learner listens on for rollout hosts, `tcp/HOST:PORT`
    /// (only TCP is built in); unset = a one-host run.
    pub listen: Option<String>,
    /// Env actors of the learner's own host, in [0, runtime.env_actors − 1];
    /// required with `listen`.
    pub local_env_actors: Option<usize>,
    /// A file of `user:password` lines (relative to the working directory):
    /// only rollout hosts that authenticate with one of them get a Zenoh
    /// session (Zenoh user/password). Unset = no authentication. The
    /// passwords are read from the file, never written anywhere.
    pub credentials: Option<std::path::PathBuf>,
    /// What the learner does when a rollout host is lost (no heartbeat for
    /// `runtime.heartbeat_timeout_s`): see [`OnHostLoss`].
    pub on_host_loss: OnHostLoss,
}

/// `runtime.cluster.on_host_loss`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OnHostLoss {
    /// Roll the run back to its last checkpoint and wait until rollout hosts
    /// run every env actor again (a host started again with the same
    /// `--connect` takes over the lost ones); the run stays bitwise the run
    /// resumed from that checkpoint (default).
    #[default]
    Wait,
    /// Go on with the env actors left: each later update trains on their
    /// envs only (the same number of minibatches, each smaller); a host that
    /// joins later takes over the lost env actors from their last saved states.
    Continue,
}

impl ClusterConfig {
    /// Env actors that run on the learner's host, of `env_actors` in the run.
    pub fn local_actors(&self, env_actors: usize) -> usize {
        match self.listen {
            Some(_) => self.local_env_actors.unwrap_or(env_actors).min(env_actors),
            None => env_actors,
        }
    }

    /// Checks `listen` and `local_env_actors` against `env_actors`
    /// (`credentials` and `on_host_loss` are inert without `listen`: the
    /// listen flag may come later; `colonav train` refuses credentials
    /// without it).
    pub(crate) fn validate(&self, env_actors: usize) -> Result<(), (String, String)> {
        let Some(listen) = &self.listen else {
            if self.local_env_actors.is_some() {
                return Err((
                    "runtime.cluster.local_env_actors".into(),
                    "is set but runtime.cluster.listen is not (give the endpoint rollout hosts connect to, e.g. \"tcp/0.0.0.0:7447\")".into(),
                ));
            }
            return Ok(());
        };
        check_tcp_endpoint(listen).map_err(|m| ("runtime.cluster.listen".to_string(), m))?;
        match self.local_env_actors {
            None => Err((
                "runtime.cluster.local_env_actors".into(),
                format!("must be set with runtime.cluster.listen: how many of the runtime.env_actors = {env_actors} env actors run on this host"),
            )),
            Some(l) if l >= env_actors => Err((
                "runtime.cluster.local_env_actors".into(),
                format!("= {l} leaves no env actor for rollout hosts (runtime.env_actors = {env_actors}); it must be in [0, {}]", env_actors - 1),
            )),
            Some(_) => Ok(()),
        }
    }
}

/// Whether `ep` is a Zenoh TCP endpoint `tcp/HOST:PORT` with a numeric port;
/// the message says what is wrong.
pub fn check_tcp_endpoint(ep: &str) -> Result<(), String> {
    let Some(addr) = ep.strip_prefix("tcp/") else {
        return Err(format!("= \"{ep}\" is not a TCP endpoint: expected tcp/HOST:PORT (only TCP is built in)"));
    };
    match addr.rsplit_once(':') {
        Some((host, port)) if !host.is_empty() && port.parse::<u16>().is_ok() => Ok(()),
        _ => Err(format!("= \"{ep}\": expected tcp/HOST:PORT with a port in [0, 65535]")),
    }
}

impl Default for RuntimeConfig {
    fn default() -> Self {
        Self {
            engine: Engine::Actors,
            env_actors: 1,
            isolation: Isolation::Thread,
            transport: TransportKind::Iceoryx2,
            max_batch: 0,
            max_wait_us: 2_000,
            inference_threads: 0,
            max_policy_lag: 0,
            log_frame_every: 50,
            heartbeat_timeout_s: 30.0,
            max_restarts: 3,
            legacy_depth_source: None,
            legacy_depth_weights: None,
            cluster: ClusterConfig::default(),
        }
    }
}

impl RuntimeConfig {
    /// Checks every value against its documented range; `envs` is `train.envs`.
    pub(crate) fn validate(&self, envs: usize) -> Result<(), (String, String)> {
        check_count("runtime.env_actors", self.env_actors, 1, 64)?;
        if envs % self.env_actors != 0 {
            return Err((
                "runtime.env_actors".into(),
                format!("= {} must divide train.envs = {envs} (each env actor runs the same number of envs)", self.env_actors),
            ));
        }
        check_count("runtime.max_batch", self.max_batch, 0, 4096)?;
        if self.max_wait_us > 1_000_000 {
            return Err(("runtime.max_wait_us".into(), format!("= {} is outside [0, 1000000]", self.max_wait_us)));
        }
        check_count("runtime.inference_threads", self.inference_threads, 0, 64)?;
        check_count("runtime.max_policy_lag", self.max_policy_lag as usize, 0, 8)?;
        let moved = "moved to [nav]: set nav.depth_source and nav.depth_weights".to_string();
        if self.legacy_depth_source == Some(crate::nav::DepthSource::Model) {
            return Err(("runtime.depth_source".into(), moved));
        }
        if self.legacy_depth_weights.is_some() {
            return Err(("runtime.depth_weights".into(), moved));
        }
        check_count("runtime.log_frame_every", self.log_frame_every as usize, 0, 1_000_000)?;
        super::check_range("runtime.heartbeat_timeout_s", self.heartbeat_timeout_s, 0.0, 3600.0, false)?;
        check_count("runtime.max_restarts", self.max_restarts as usize, 0, 1000)?;
        self.cluster.validate(self.env_actors)?;
        if self.isolation == Isolation::Process && self.transport == TransportKind::Crossbeam {
            return Err((
                "runtime.transport".into(),
                "= \"crossbeam\" works only between threads; use \"iceoryx2\" with runtime.isolation = \"process\"".into(),
            ));
        }
        Ok(())
    }

    /// Threads of a learned-depth batch: `inference_threads`, or one per core.
    pub fn depth_threads(&self) -> usize {
        match self.inference_threads {
            0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
            n => n,
        }
    }

    /// Envs per env actor.
    pub fn envs_per_actor(&self, envs: usize) -> usize {
        envs / self.env_actors
    }
}

fn is_zero(v: &usize) -> bool {
    *v == 0
}
