//! What the learner's gateway lets in from the network. A message from a
//! rollout host reaches the learner only if it decodes and fits the run:
//! a fragment must come from an env actor assigned to a joined host, have the
//! run's sizes in every array and finite numbers; statistics must be JSON.
//! Anything else is dropped and counted — never a panic, never an error that
//! stops the run (the learner itself treats a bad fragment as fatal, which
//! is right on one host but not for bytes from another machine).

use colonav::nav::OBS_DIM;

use crate::runtime::transport::Topic;
use crate::runtime::wire::{ACT, Fragment};

/// The run's fragment layout and which env actors are remote and joined.
#[derive(Debug, Clone)]
pub struct FragmentRules {
    /// Envs per env actor.
    pub envs_per_actor: usize,
    /// Steps per fragment.
    pub horizon: usize,
    /// Per global env actor: whether a joined rollout host runs it.
    pub remote_joined: Vec<bool>,
}

/// Why the message `bytes` on `topic` from the network is refused; `None` if it may pass.
pub fn refusal(topic: Topic, bytes: &[u8], rules: &FragmentRules) -> Option<String> {
    match topic {
        Topic::Fragments => match Fragment::from_bytes(bytes) {
            Ok(f) => fragment_refusal(&f, rules),
            Err(e) => Some(format!("fragment does not decode: {}", e.0)),
        },
        Topic::Stats => serde_json::from_slice::<serde_json::Value>(bytes).err().map(|e| format!("statistics are not JSON: {e}")),
        other => Some(format!("topic {} does not come from rollout hosts", other.name())),
    }
}

fn fragment_refusal(f: &Fragment, r: &FragmentRules) -> Option<String> {
    let k = f.actor as usize;
    if !r.remote_joined.get(k).copied().unwrap_or(false) {
        return Some(format!("fragment of env actor {k}, which no joined rollout host runs"));
    }
    let (m, h) = (r.envs_per_actor, r.horizon);
    if f.n_envs as usize != m || f.horizon as usize != h || f.first_env as usize != k * m {
        return Some(format!(
            "fragment of env actor {k} has {} envs from {} over {} steps; the run's layout is {m} envs from {} over {h}",
            f.n_envs,
            f.first_env,
            f.horizon,
            k * m
        ));
    }
    let hm = h * m;
    let sizes = [
        ("obs", f.obs.len(), hm * OBS_DIM),
        ("actions", f.actions.len(), hm * ACT),
        ("mus", f.mus.len(), hm * ACT),
        ("log_stds", f.log_stds.len(), hm * ACT),
        ("log_probs", f.log_probs.len(), hm),
        ("values", f.values.len(), hm),
        ("rewards", f.rewards.len(), hm),
        ("terminated", f.terminated.len(), hm),
        ("truncated", f.truncated.len(), hm),
        ("bootstrap", f.bootstrap.len(), hm),
        ("last_obs", f.last_obs.len(), m * OBS_DIM),
        ("last_values", f.last_values.len(), m),
    ];
    if let Some((name, got, want)) = sizes.iter().find(|(_, got, want)| got != want) {
        return Some(format!("fragment of env actor {k}: {name} has {got} values, expected {want}"));
    }
    let floats: [(&str, &[f32]); 10] = [
        ("obs", &f.obs),
        ("actions", &f.actions),
        ("mus", &f.mus),
        ("log_stds", &f.log_stds),
        ("log_probs", &f.log_probs),
        ("values", &f.values),
        ("rewards", &f.rewards),
        ("bootstrap", &f.bootstrap),
        ("last_obs", &f.last_obs),
        ("last_values", &f.last_values),
    ];
    if let Some((name, _)) = floats.iter().find(|(_, v)| v.iter().any(|x| !x.is_finite())) {
        return Some(format!("fragment of env actor {k}: {name} holds a NaN or infinity"));
    }
    if let Some(s) = &f.states {
        if serde_json::from_slice::<serde_json::Value>(s).is_err() {
            return Some(format!("fragment of env actor {k}: env states are not JSON"));
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rules() -> FragmentRules {
        FragmentRules { envs_per_actor: 2, horizon: 3, remote_joined: vec![false, true] }
    }

    fn good() -> Fragment {
        let hm = 6;
        Fragment {
            actor: 1,
            first_env: 2,
            n_envs: 2,
            horizon: 3,
            rollout: 0,
            sent_ns: 0,
            obs: vec![0.5; hm * OBS_DIM],
            actions: vec![0.1; hm * ACT],
            mus: vec![0.0; hm * ACT],
            log_stds: vec![0.0; hm * ACT],
            log_probs: vec![-1.0; hm],
            values: vec![0.0; hm],
            rewards: vec![0.0; hm],
            terminated: vec![false; hm],
            truncated: vec![false; hm],
            bootstrap: vec![0.0; hm],
            last_obs: vec![0.0; 2 * OBS_DIM],
            last_values: vec![0.0; 2],
            ..Default::default()
        }
    }

    #[test]
    fn a_fitting_fragment_passes_and_every_defect_is_refused() {
        assert_eq!(refusal(Topic::Fragments, &good().to_bytes(), &rules()), None);
        let bytes = good().to_bytes();
        let defects: Vec<(Vec<u8>, &str)> = vec![
            (bytes[..bytes.len() / 2].to_vec(), "does not decode"),
            (Vec::new(), "does not decode"),
            (Fragment { actor: 0, first_env: 0, ..good() }.to_bytes(), "no joined rollout host"),
            (Fragment { actor: 7, ..good() }.to_bytes(), "no joined rollout host"),
            (Fragment { first_env: 4, ..good() }.to_bytes(), "layout"),
            (Fragment { n_envs: 3, ..good() }.to_bytes(), "expected"),
            (Fragment { rewards: vec![0.0; 5], ..good() }.to_bytes(), "rewards has 5"),
            (Fragment { values: vec![f32::NAN; 6], ..good() }.to_bytes(), "NaN"),
            (Fragment { states: Some(b"{not json".to_vec()), ..good() }.to_bytes(), "not JSON"),
        ];
        for (b, needle) in defects {
            let r = refusal(Topic::Fragments, &b, &rules()).expect("refused");
            assert!(r.contains(needle), "{needle}: {r}");
        }
        assert!(refusal(Topic::Stats, b"{\"kind\":\"episode\"}", &rules()).is_none());
        assert!(refusal(Topic::Stats, b"\xff\x00", &rules()).is_some());
        assert!(refusal(Topic::Weights, b"x", &rules()).is_some());
    }
}
