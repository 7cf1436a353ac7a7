//! The video actor (`train.video_every = K > 0`): a thread beside the others
//! that subscribes to the learner's weights and, for the first version at or
//! past each multiple of `K`, records one deterministic evaluation episode
//! with its own env (`crate::video::record_episode`) into
//! `videos/update-<version>.gif`. It never sends to, or waits for, an env
//! actor or the learner: weights are a newest-wins topic, so a slow
//! recording only means a later version is recorded next. A failed
//! recording is reported once and ends the videos, not the run.
//!
//! TensorBoard: the run's TensorBoard writer (issue 16, item 1) is not on
//! main yet; once it is, each video's frames belong there too as images.

use std::time::Duration;

use anyhow::Context;
use colonav::ppo::{Policy, PolicyWeights};

use super::RunPlan;
use super::transport::{Endpoint, Topic};
use super::wire::Control;

/// Runs until Stop; records a video for every due weights version.
pub fn run(plan: &RunPlan, ep: &dyn Endpoint, on_ready: &mut dyn FnMut()) -> anyhow::Result<()> {
    let every = plan.cfg.train.video_every.max(1);
    let mut weights = ep.subscriber(Topic::Weights, 2)?;
    let mut control = ep.subscriber(Topic::Control, 16)?;
    on_ready();
    let mut next_due = (plan.start_updates / every + 1) * every;
    let mut policy: Option<Policy> = None;
    let mut failed = false;
    loop {
        let mut stop = false;
        while let Some(msg) = control.recv_bytes()? {
            stop |= Control::from_bytes(&msg) == Some(Control::Stop);
        }
        // The newest weights only; the learner publishes the last version before Stop.
        let mut newest = None;
        while let Some(msg) = weights.recv_bytes()? {
            newest = Some(msg);
        }
        if let Some(msg) = newest.filter(|_| !failed) {
            let version = u64::from_le_bytes(msg.get(..8).and_then(|b| b.try_into().ok()).context("weights message too short")?);
            if version >= next_due {
                let w = PolicyWeights::from_bytes(&msg[8..]).map_err(|e| anyhow::anyhow!("video: weights v{version}: {e}"))?;
                match policy.as_mut() {
                    Some(p) => p.load(&w)?,
                    None => policy = Some(Policy::new(w)?),
                }
                let path = crate::video::update_video_path(&plan.run_dir, version);
                let p = policy.as_mut().expect("loaded above");
                if let Err(e) = crate::video::record_episode(&plan.cfg, p, crate::video::training_video_seed(&plan.cfg), &path) {
                    eprintln!("video of update {version} failed, no more videos in this run: {e:#}");
                    failed = true;
                }
                next_due = (version / every + 1) * every;
            }
        }
        if stop {
            return Ok(());
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}
