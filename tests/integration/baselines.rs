//! C-PPO and HI-PPO in the synchronous trainer: the multiplier and visit
//! counts travel in checkpoints (bitwise resume), λ reacts to the cost, and
//! behaviour cloning moves the actor mean toward the expert.

use colonav::checkpoint::Checkpoint;
use colonav::config::ExperimentConfig;
use colonav::train::SyncTrainer;

fn cfg() -> ExperimentConfig {
    let mut cfg = ExperimentConfig { name: "baselines-test".into(), seed: 5, ..ExperimentConfig::default() };
    cfg.camera.width = 24;
    cfg.camera.height = 24;
    cfg.train.envs = 4;
    cfg.ppo.horizon = 16;
    cfg.ppo.minibatch_size = 32;
    cfg.reward.horizon_steps = 40;
    cfg.validate().unwrap();
    cfg
}

fn both() -> ExperimentConfig {
    let mut c = cfg();
    c.baseline.constraint.enabled = true;
    c.baseline.constraint.cost_limit = 0.0; // any cost raises λ
    c.baseline.constraint.lambda_lr = 0.5;
    c.baseline.constraint.proximity_frac = 0.0; // any off-centre step costs
    c.baseline.imitation.enabled = true;
    c.baseline.imitation.demo_steps = 64;
    c.baseline.imitation.demo_envs = 2;
    c.baseline.imitation.bc_epochs = 2;
    c.baseline.imitation.bc_minibatch = 32;
    c.validate().unwrap();
    c
}

#[test]
fn constrained_imitation_run_resumes_bitwise_with_lambda_in_the_checkpoint() {
    const K: usize = 2;
    let cfg = both();
    let mut straight = SyncTrainer::new(&cfg).unwrap();
    for _ in 0..2 * K {
        straight.iteration().unwrap();
    }
    let mut first = SyncTrainer::new(&cfg).unwrap();
    for _ in 0..K {
        first.iteration().unwrap();
    }
    let dir = std::env::temp_dir().join(format!("colonav-baselines-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("k.cnav");
    first.checkpoint().save(&path).unwrap();
    let mut resumed = SyncTrainer::resume(&cfg, Checkpoint::load(&path).unwrap()).unwrap();
    for _ in 0..K {
        resumed.iteration().unwrap();
    }
    let (a, b) = (straight.checkpoint(), resumed.checkpoint());
    assert_eq!(a.learner, b.learner);
    assert_eq!(a.blobs, b.blobs);
    assert!(a.blob("baselines").is_some(), "λ and visit counts are checkpointed");
    let lambda = straight.baseline().unwrap().lambda();
    assert!(lambda > 0.0, "a cost limit of 0 must raise λ, got {lambda}");
    assert_eq!(lambda, resumed.baseline().unwrap().lambda());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn plain_config_has_no_baseline_state_and_unchanged_toml() {
    let c = cfg();
    let t = SyncTrainer::new(&c).unwrap();
    assert!(t.baseline().is_none());
    assert!(t.checkpoint().blob("baselines").is_none());
    assert!(!c.to_toml_string().contains("[baseline"), "default baseline section is not serialised");
    let text = both().to_toml_string();
    let back = ExperimentConfig::from_toml_str(&text, std::path::Path::new("x.toml")).unwrap();
    assert_eq!(back, both());
}

#[test]
fn behaviour_cloning_moves_the_actor_mean_toward_the_expert() {
    let mut c = cfg();
    c.baseline.imitation.enabled = true;
    c.baseline.imitation.demo_steps = 256;
    c.baseline.imitation.demo_envs = 4;
    c.baseline.imitation.bc_minibatch = 64;
    c.baseline.expert.noise_std = 0.0;
    let mse = |c: &ExperimentConfig| {
        let t = SyncTrainer::new(c).unwrap();
        let demos = t.baseline().unwrap().demonstrations().clone();
        let mut policy = colonav::ppo::Policy::new(t.policy().weights().clone()).unwrap();
        let mut out = colonav::ppo::ActOut::default();
        policy.act_deterministic(&demos.obs, &mut out).unwrap();
        let mse = out.mus.iter().zip(&demos.actions).map(|(m, a)| ((m - a) as f64).powi(2)).sum::<f64>() / demos.len() as f64;
        // Loss of the best constant prediction: the total variance of the expert actions.
        let var: f64 = (0..3)
            .map(|k| {
                let x: Vec<f64> = demos.actions.iter().skip(k).step_by(3).map(|&v| v as f64).collect();
                let m = x.iter().sum::<f64>() / x.len() as f64;
                x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / x.len() as f64
            })
            .sum();
        eprintln!("mse {mse:.4}, constant-predictor loss {var:.4}");
        (mse, var)
    };
    c.baseline.imitation.bc_epochs = 0;
    let (before, _) = mse(&c);
    c.baseline.imitation.bc_epochs = 60;
    let (after, constant) = mse(&c);
    // The expert acts on the true pose, the policy on the 4-D observation, so
    // the mapping is not exactly learnable; cloning must still beat the best
    // constant prediction and the untrained policy.
    assert!(after < 0.9 * constant && after < 0.9 * before, "BC loss {before} → {after}, constant {constant}");
}

#[test]
fn baseline_fields_are_validated_by_name() {
    let mut c = cfg();
    c.baseline.constraint.proximity_frac = 1.0;
    assert_eq!(c.validate().unwrap_err().0, "baseline.constraint.proximity_frac");
    let mut c = cfg();
    c.baseline.expert.gain = 0.0;
    assert_eq!(c.validate().unwrap_err().0, "baseline.expert.gain");
    let err = ExperimentConfig::from_toml_str("[baseline.imitation]\nbc_lr = 5.0\n", std::path::Path::new("f.toml")).unwrap_err();
    assert!(err.to_string().contains("baseline.imitation.bc_lr"), "{err}");
    let err = ExperimentConfig::from_toml_str("[baseline.constraint]\nlimit = 1\n", std::path::Path::new("f.toml")).unwrap_err();
    assert!(err.to_string().contains("f.toml"), "{err}");
}
