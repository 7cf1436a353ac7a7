//! The join handshake. A rollout host publishes a [`Hello`] on
//! `colonav/join/hello` every half second until the learner answers on
//! `colonav/join/reply/<nonce>` with a [`JoinReply`]: a welcome (the run's id,
//! resolved config, the host's env actors, the current weights, and on resume
//! its envs' states) or a refusal with one line saying why. Both sides print
//! that line. A repeated hello with the same nonce gets the same answer, so a
//! lost message costs only a repeat.

use base64::Engine as _;
use serde::{Deserialize, Serialize};

use crate::runtime::env_actor::EnvSnapshot;

/// A rollout host asking to join.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Hello {
    /// [`super::CLUSTER_WIRE_VERSION`] of the host's binary.
    pub wire_version: u32,
    /// Unique per host process (its reply key).
    pub nonce: String,
    /// The run the host wants (`--run-id`); any run when unset.
    pub run_id: Option<String>,
    /// FNV-1a-64 (hex) of the resolved config the host expects (`--config`); any when unset.
    pub config_hash: Option<String>,
    /// Env actors the host runs.
    pub env_actors: usize,
    /// Envs per env actor.
    pub envs_per_actor: usize,
    /// Host name and process, for messages.
    pub host: String,
}

/// The learner's answer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum JoinReply {
    /// Joined: run these actors.
    Welcome(Welcome),
    /// Refused, with the reason (one line).
    Refused(String),
}

/// What a joined host needs to run its part of the run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Welcome {
    /// The run's id (keys of its topics).
    pub run_id: String,
    /// The run's resolved config (TOML).
    pub config_toml: String,
    /// The host's first env actor (global index); it runs `first_actor .. first_actor + env_actors`.
    pub first_actor: u32,
    /// Updates done when the host joins: its first rollout.
    pub start_updates: u64,
    /// The run's last update.
    pub total_updates: u64,
    /// The current weights message ([`crate::runtime::wire::weights_message`]), base64.
    pub weights_b64: String,
    /// Each of the host's env actors' env states, in order, when they
    /// continue from saved states (a resume, or env actors taken over after
    /// a host loss with `on_host_loss = "continue"`).
    pub snapshots: Option<Vec<Vec<EnvSnapshot>>>,
    /// The learner's epoch: the run's data topics live below
    /// [`super::epoch_prefix`]`(run_id, epoch)`; a rollback starts a new one.
    pub epoch: u64,
    /// The [`Beat::seq`] of the last beat before this welcome: later beats
    /// must list the host's nonce, else the learner dropped it.
    pub beat_seq: u64,
}

/// The learner's beat, published every second on `<run>/beat`: it is alive,
/// in `epoch`, and these hosts (nonces) run env actors of the run. A host
/// that is not listed in a beat after its welcome (or sees another epoch)
/// stops its actors and joins again.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Beat {
    /// The learner's epoch.
    pub epoch: u64,
    /// Increases with every beat.
    pub seq: u64,
    /// Nonces of the hosts that hold env actors now.
    pub hosts: Vec<String>,
    /// Set in the learner's last beats: how its process ends (wire version 3).
    #[serde(default)]
    pub end: Option<RunEnd>,
}

/// How the learner's process ended, announced in its last beats: a host
/// of a finished run exits; any other end may be followed by a resume
/// (`colonav train … --resume latest`), so the host waits for it
/// (`--rejoin-timeout`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum RunEnd {
    /// The run reached its last update (and checkpointed it): hosts are done.
    Finished {
        /// The run's last update.
        updates: u64,
    },
    /// Stopped before its last update (Ctrl-C, SIGTERM, a second Ctrl-C).
    Stopped {
        /// Updates done.
        updates: u64,
        /// The update of the run's newest checkpoint, if it has one.
        checkpoint: Option<u64>,
    },
    /// The learner's run failed (an error it reports itself).
    Failed,
}

impl RunEnd {
    /// Whether hosts wait for the learner to come back (everything but a finished run).
    pub fn resumable(&self) -> bool {
        !matches!(self, RunEnd::Finished { .. })
    }

    /// What happened, as the start of a host's line (`the learner at … stopped …`).
    pub fn what(&self, connect: &str) -> String {
        match *self {
            RunEnd::Finished { updates } => format!("the learner at {connect} finished the run at update {updates}"),
            RunEnd::Stopped { updates, checkpoint: Some(c) } if c == updates => {
                format!("the learner at {connect} stopped at update {updates} with a checkpoint")
            }
            RunEnd::Stopped { updates, checkpoint: Some(c) } => {
                format!("the learner at {connect} stopped at update {updates} (its newest checkpoint is of update {c})")
            }
            RunEnd::Stopped { updates, checkpoint: None } => format!("the learner at {connect} stopped at update {updates} without a checkpoint"),
            RunEnd::Failed => format!("the learner at {connect} stopped with an error (see its output)"),
        }
    }

    /// What a rollout host prints when it learns of this end (one line):
    /// what happened and, unless the run is finished, how long it waits.
    pub fn host_line(&self, connect: &str, rejoin_timeout_s: f64) -> String {
        let wait = format!("waiting up to {rejoin_timeout_s:.0} s (--rejoin-timeout) for it to");
        let what = self.what(connect);
        match *self {
            RunEnd::Finished { .. } => what,
            RunEnd::Stopped { checkpoint: Some(_), .. } => format!("{what}; {wait} resume (colonav train … --resume latest)"),
            RunEnd::Stopped { checkpoint: None, .. } => format!("{what}; {wait} start again"),
            RunEnd::Failed => format!("{what}; {wait} resume or start again"),
        }
    }
}

impl Beat {
    /// Whether the host `nonce`, welcomed in `epoch` after beat `since`, is still in the run.
    pub fn keeps(&self, nonce: &str, epoch: u64, since: u64) -> bool {
        self.epoch == epoch && (self.seq <= since || self.hosts.iter().any(|h| h == nonce))
    }
}

impl Welcome {
    /// The weights message carried in the welcome.
    pub fn weights(&self) -> Result<Vec<u8>, String> {
        base64::engine::general_purpose::STANDARD.decode(&self.weights_b64).map_err(|e| format!("welcome: weights do not decode: {e}"))
    }
}

/// Encodes `weights` for [`Welcome::weights_b64`].
pub fn encode_weights(weights: &[u8]) -> String {
    base64::engine::general_purpose::STANDARD.encode(weights)
}

/// What the learner checks a hello against.
#[derive(Debug, Clone)]
pub struct RunIdentity {
    /// The run's id.
    pub run_id: String,
    /// FNV-1a-64 (hex) of its resolved config.
    pub config_hash: String,
    /// Envs per env actor of the run.
    pub envs_per_actor: usize,
}

/// Why `hello` may not join the run `me`, as one line; `None` if it may
/// (free actors are checked by the caller).
pub fn refusal(hello: &Hello, me: &RunIdentity) -> Option<String> {
    if hello.wire_version != super::CLUSTER_WIRE_VERSION {
        return Some(format!(
            "wire version {} of the rollout host differs from the learner's {} (run the same colonav build on every host)",
            hello.wire_version,
            super::CLUSTER_WIRE_VERSION
        ));
    }
    if let Some(id) = hello.run_id.as_ref().filter(|id| **id != me.run_id) {
        return Some(format!("the rollout host asks for run {id}, this learner runs {} (--run-id)", me.run_id));
    }
    if let Some(h) = hello.config_hash.as_ref().filter(|h| **h != me.config_hash) {
        return Some(format!("the rollout host's config hash {h} differs from the run's {} (--config)", me.config_hash));
    }
    if hello.envs_per_actor != me.envs_per_actor {
        return Some(format!(
            "the rollout host offers {} envs per env actor, the run's env actors have {} (--envs-per-actor)",
            hello.envs_per_actor, me.envs_per_actor
        ));
    }
    if hello.env_actors == 0 {
        return Some("the rollout host offers no env actors (--env-actors)".into());
    }
    None
}

/// The config hash of a resolved config text, as carried in [`Hello::config_hash`].
pub fn config_hash(config_toml: &str) -> String {
    format!("{:016x}", colonav::ppo::codec::fnv1a64(config_toml.as_bytes()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hello() -> Hello {
        Hello {
            wire_version: super::super::CLUSTER_WIRE_VERSION,
            nonce: "n".into(),
            run_id: None,
            config_hash: None,
            env_actors: 1,
            envs_per_actor: 2,
            host: "h".into(),
        }
    }

    fn me() -> RunIdentity {
        RunIdentity { run_id: "run-1".into(), config_hash: config_hash("x"), envs_per_actor: 2 }
    }

    #[test]
    fn a_matching_hello_is_admitted_and_each_mismatch_is_named() {
        assert_eq!(refusal(&hello(), &me()), None);
        let cases: [(Hello, &str); 5] = [
            (Hello { wire_version: 99, ..hello() }, "wire version 99"),
            (Hello { run_id: Some("other".into()), ..hello() }, "--run-id"),
            (Hello { config_hash: Some("0".into()), ..hello() }, "--config"),
            (Hello { envs_per_actor: 3, ..hello() }, "--envs-per-actor"),
            (Hello { env_actors: 0, ..hello() }, "--env-actors"),
        ];
        for (h, needle) in cases {
            let r = refusal(&h, &me()).expect("refused");
            assert!(r.contains(needle), "{r}");
        }
    }

    #[test]
    fn replies_round_trip_through_json() {
        let w = JoinReply::Welcome(Welcome {
            run_id: "r".into(),
            config_toml: "name = \"x\"\n".into(),
            first_actor: 1,
            start_updates: 0,
            total_updates: 3,
            weights_b64: encode_weights(&[1, 2, 3]),
            snapshots: None,
            epoch: 5,
            beat_seq: 9,
        });
        let back: JoinReply = serde_json::from_slice(&serde_json::to_vec(&w).unwrap()).unwrap();
        assert_eq!(back, w);
        let JoinReply::Welcome(b) = back else { unreachable!() };
        assert_eq!(b.weights().unwrap(), vec![1, 2, 3]);
    }

    #[test]
    fn a_host_is_kept_while_beats_of_its_epoch_list_it() {
        let beat = |epoch, seq, hosts: &[&str]| Beat { epoch, seq, hosts: hosts.iter().map(|h| h.to_string()).collect(), end: None };
        assert!(beat(1, 3, &[]).keeps("a", 1, 3), "a beat from before the welcome");
        assert!(beat(1, 4, &["b", "a"]).keeps("a", 1, 3));
        assert!(!beat(1, 4, &["b"]).keeps("a", 1, 3), "dropped");
        assert!(!beat(2, 1, &["a"]).keeps("a", 1, 3), "another epoch (a rollback)");
    }

    #[test]
    fn the_end_of_the_run_travels_in_the_beat_and_only_a_finished_run_releases_the_hosts() {
        let ends = [
            (RunEnd::Finished { updates: 30 }, false, "finished the run at update 30"),
            (RunEnd::Stopped { updates: 12, checkpoint: Some(12) }, true, "the learner at tcp/h:1 stopped at update 12 with a checkpoint; waiting up to 600 s (--rejoin-timeout) for it to resume"),
            (RunEnd::Stopped { updates: 13, checkpoint: Some(12) }, true, "newest checkpoint is of update 12"),
            (RunEnd::Stopped { updates: 3, checkpoint: None }, true, "without a checkpoint"),
            (RunEnd::Failed, true, "stopped with an error"),
        ];
        for (end, resumable, needle) in ends {
            assert_eq!(end.resumable(), resumable, "{end:?}");
            let line = end.host_line("tcp/h:1", 600.0);
            assert!(line.contains(needle), "{line}");
            assert_eq!(line.lines().count(), 1);
            let b = Beat { epoch: 1, seq: 2, hosts: vec!["a".into()], end: Some(end) };
            let back: Beat = serde_json::from_slice(&serde_json::to_vec(&b).unwrap()).unwrap();
            assert_eq!(back, b);
        }
        // A beat without the field (no end yet) reads as `end: None`.
        let b: Beat = serde_json::from_str(r#"{"epoch": 1, "seq": 2, "hosts": []}"#).unwrap();
        assert_eq!(b.end, None);
    }
}
