//! Deterministic mode: 2·K updates straight give bitwise the same state as
//! K updates, a checkpoint written to disk, a fresh trainer resumed from it,
//! and K more updates — envs mid-episode included.

use colonav::checkpoint::{Checkpoint, inspect};
use colonav::config::ExperimentConfig;
use colonav::train::SyncTrainer;

fn cfg() -> ExperimentConfig {
    let mut cfg = ExperimentConfig::default();
    cfg.name = "resume-test".into();
    cfg.seed = 9;
    cfg.camera.width = 24;
    cfg.camera.height = 24;
    cfg.train.envs = 4;
    cfg.ppo.horizon = 16;
    cfg.ppo.minibatch_size = 32;
    cfg.reward.horizon_steps = 40; // several episode ends, truncations included
    cfg.validate().unwrap();
    cfg
}

#[test]
fn resumed_run_is_bitwise_identical_to_an_uninterrupted_one() {
    const K: usize = 3;
    let cfg = cfg();
    let dir = std::env::temp_dir().join(format!("colonav-resume-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();

    let mut straight = SyncTrainer::new(&cfg).unwrap();
    for _ in 0..2 * K {
        straight.iteration().unwrap();
    }

    let mut first = SyncTrainer::new(&cfg).unwrap();
    for _ in 0..K {
        first.iteration().unwrap();
    }
    let path = dir.join("k.cnav");
    first.checkpoint().save(&path).unwrap();
    drop(first);
    let mut resumed = SyncTrainer::resume(&cfg, Checkpoint::load(&path).unwrap()).unwrap();
    for _ in 0..K {
        resumed.iteration().unwrap();
    }

    let a = straight.checkpoint();
    let b = resumed.checkpoint();
    assert_eq!(a.counters, b.counters);
    assert!(a.counters.episodes > 0, "the test should cross episode boundaries");
    assert_eq!(a.learner, b.learner, "weights, optimizer, normalisers and lr are bitwise equal");
    assert_eq!(a.blobs, b.blobs, "every env is in the same state");
    assert_eq!(a.to_bytes(), b.to_bytes());
    let (pa, pb) = (dir.join("a.cnav"), dir.join("b.cnav"));
    a.save(&pa).unwrap();
    b.save(&pb).unwrap();
    assert_eq!(inspect(&pa).unwrap().weights_hash, inspect(&pb).unwrap().weights_hash);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn resume_with_another_config_is_refused_naming_the_hash() {
    let cfg = cfg();
    let mut t = SyncTrainer::new(&cfg).unwrap();
    t.iteration().unwrap();
    let ckpt = t.checkpoint();
    let mut other = cfg.clone();
    other.seed = 10;
    let err = SyncTrainer::resume(&other, ckpt).err().expect("must refuse").to_string();
    assert!(err.contains("config hash") && err.contains("seed (9 → 10)"), "{err}");
}

/// `nav.depth_source = "model"`: the targets come from a depth network, the
/// run differs from a ground-truth run, resumes bitwise (the restored envs'
/// targets are re-perceived by the network) and evaluates with the network too.
#[test]
fn learned_depth_run_differs_from_ground_truth_and_resumes_bitwise() {
    use colonav::depth::{DepthAnything, DepthModelConfig};
    use colonav::nav::DepthSource;
    const K: usize = 2;
    let dir = std::env::temp_dir().join(format!("colonav-resume-depth-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let device = burn::tensor::Device::flex();
    let net = DepthAnything::init(&DepthModelConfig::tiny(), 3, &device).unwrap();
    let weights = dir.join("tiny-depth.safetensors");
    std::fs::write(&weights, colonav::depth::weights::encode_model(&net, Default::default(), Default::default())).unwrap();
    let gt_cfg = cfg();
    let mut cfg = cfg();
    cfg.nav.depth_source = DepthSource::Model;
    cfg.nav.depth_weights = Some(weights);
    cfg.validate().unwrap();

    let mut straight = SyncTrainer::new(&cfg).unwrap();
    let mut gt = SyncTrainer::new(&gt_cfg).unwrap();
    for _ in 0..2 * K {
        straight.iteration().unwrap();
        gt.iteration().unwrap();
    }
    assert_ne!(straight.checkpoint().learner, gt.checkpoint().learner, "the network's targets must change the run");

    let mut first = SyncTrainer::new(&cfg).unwrap();
    for _ in 0..K {
        first.iteration().unwrap();
    }
    let mut resumed = SyncTrainer::resume(&cfg, first.checkpoint()).unwrap();
    for _ in 0..K {
        resumed.iteration().unwrap();
    }
    assert_eq!(straight.checkpoint().to_bytes(), resumed.checkpoint().to_bytes());

    // Another network at the same path: the run is another MDP, so resume is refused.
    let other = DepthAnything::init(&DepthModelConfig::tiny(), 4, &device).unwrap();
    std::fs::write(cfg.nav.depth_weights.as_ref().unwrap(), colonav::depth::weights::encode_model(&other, Default::default(), Default::default())).unwrap();
    let err = SyncTrainer::resume(&cfg, resumed.checkpoint()).err().expect("other weights must be refused").to_string();
    assert!(err.contains("nav.depth_weights") && err.contains("differ"), "{err}");

    let mut policy = colonav::ppo::Policy::new(resumed.learner().policy_weights()).unwrap();
    let run = colonav::train::evaluate_policy(&cfg, &mut policy, 1, 7, 1).unwrap(); // with the other network
    assert_eq!(run.metrics.len(), 1);
    assert!(run.records[0].steps.iter().all(|s| s.d_px.is_finite()));
    std::fs::remove_dir_all(&dir).ok();
}

/// `evaluate_policy` renders ground-truth-depth episodes without colour; its
/// episodes are those of `evaluate_with` with full frames, record for record.
#[test]
fn policy_evaluation_without_colour_gives_the_same_episodes() {
    let mut c = cfg();
    c.reward.horizon_steps = 60;
    assert!(!c.nav.reads_rgb());
    let trainer = SyncTrainer::new(&c).unwrap();
    let weights = trainer.learner().policy_weights();
    let mut policy = colonav::ppo::Policy::new(weights.clone()).unwrap();
    let lean = colonav::train::evaluate_policy(&c, &mut policy, 3, 21, 3).unwrap();
    let mut policy = colonav::ppo::Policy::new(weights).unwrap();
    let mut out = colonav::ppo::ActOut::default();
    let full = colonav::train::evaluate_with(&c, 3, 21, 3, &mut |task, _| {
        assert!(task.frame().0.iter().any(|&b| b != 0), "full frames carry colour");
        policy.act_deterministic(&task.observation(), &mut out)?;
        Ok([out.actions[0], out.actions[1], out.actions[2]])
    })
    .unwrap();
    assert_eq!(lean.records, full.records);
    assert_eq!(format!("{:?}", lean.metrics), format!("{:?}", full.metrics));
}
