//! Runs split over hosts: the learner's host and rollout hosts
//! (`colonav rollout-host`), joined over Zenoh (DESIGN.md, "Rollout hosts").
//!
//! Each host runs its own env actors and its own inference actor over its
//! local transport (iceoryx2); a gateway per host forwards only the topics
//! that must cross hosts — weights and control (learner → hosts), rollout
//! fragments and statistics (hosts → learner) — through the Zenoh
//! [`Endpoint`](super::transport::Endpoint). Frames never leave a host. The
//! run's layout is one global order of `runtime.env_actors` equal env actors:
//! actors `0 .. runtime.cluster.local_env_actors` run on the learner's host,
//! the rest on rollout hosts in the order they join, so the learner sees the
//! same fragments as on one host and a split run is bitwise the same run.
//!
//! - [`auth`]: Zenoh user/password credentials.
//! - [`join`]: the handshake (a host's hello, the learner's welcome or refusal).
//! - [`admit`]: what the learner accepts from the network (malformed → dropped, counted).
//! - [`pipe`]: a thread that forwards topics from one endpoint to another.
//! - [`gateway`]: the learner's side (listen, admit hosts, forward).
//! - [`host`]: a rollout host (connect, join, run its actors, forward).

pub mod admit;
pub mod auth;
pub mod gateway;
pub mod host;
pub mod join;
pub mod pipe;

use std::path::Path;

use super::transport::Topic;

/// Version of the messages that cross hosts (join handshake, fragments,
/// weights, control, statistics); hosts of another version are refused.
/// Bump it with any change to [`super::wire`] or [`join`] (3: the beat
/// carries how the learner's process ended, [`join::RunEnd`]).
pub const CLUSTER_WIRE_VERSION: u32 = 3;

/// Zenoh key prefix of the join handshake (shared by every run on a learner's endpoint).
pub const JOIN_PREFIX: &str = "colonav/join";

/// Topics the learner's host sends to rollout hosts.
pub const TO_HOSTS: [Topic; 2] = [Topic::Weights, Topic::Control];
/// Topics rollout hosts send to the learner's host.
pub const TO_LEARNER: [Topic; 2] = [Topic::Fragments, Topic::Stats];

/// The run's id: the config name and a hash of the run directory's absolute
/// path, so it is the same on every start and resume of one run and differs
/// between runs (Zenoh key characters only: letters, digits, `-`, `_`).
pub fn run_id(name: &str, run_dir: &Path) -> String {
    let clean: String = name.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' { c } else { '_' }).take(48).collect();
    let dir = std::path::absolute(run_dir).unwrap_or_else(|_| run_dir.to_path_buf());
    format!("{clean}-{:08x}", colonav::ppo::codec::fnv1a64(dir.to_string_lossy().as_bytes()) as u32)
}

/// Zenoh key prefix of the run (its beat: `<prefix>/beat`).
pub fn run_prefix(run_id: &str) -> String {
    format!("colonav/run/{run_id}")
}

/// Zenoh key prefix of the run's data topics in one epoch of the learner
/// (a rollback after a host loss starts a new one, so messages of an older
/// epoch still on the way reach nobody).
pub fn epoch_prefix(run_id: &str, epoch: u64) -> String {
    format!("colonav/run/{run_id}/e{epoch:x}")
}
