//! Runs split over hosts (issue 18): a learner with `--listen` and a rollout
//! host (`colonav rollout-host --connect`) as two process trees on this
//! machine, each with its own iceoryx2 services, joined over Zenoh on
//! 127.0.0.1. The split run must give the same checkpoint, byte for byte,
//! as the same envs on one host (ground-truth depth).

use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use colonav::checkpoint::Checkpoint;

use crate::common::split::{Split, await_line, ckpt, spawn, wait};
use crate::common::{colonav, scratch, stderr};

/// 4 envs of 32×32 as 2 env actors × 2 envs, horizon 16; checkpoints every 2 updates.
const TINY: &str = r#"
name = "tiny-cluster"
seed = 7
[colon]
model = "c0"
[camera]
width = 32
height = 32
[train]
envs = 4
total_steps = 100000
checkpoint_every = 2
[ppo]
horizon = 16
minibatch_size = 64
[runtime]
env_actors = 2
log_frame_every = 4
"#;

/// The checkpoint's bytes without the `update_row` blob (that update's
/// wall times and steps/s, which differ between any two runs), and that
/// row's training numbers (losses, rewards, counters; not its timings).
fn comparable(path: &Path) -> (Vec<u8>, serde_json::Value) {
    let mut c = Checkpoint::load(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let row = c.blobs.iter().position(|(name, _)| name == "update_row").expect("update_row blob");
    let (_, bytes) = c.blobs.remove(row);
    let mut v: serde_json::Value = serde_json::from_slice(&bytes).unwrap();
    let mut it = v["it"].take();
    // The update's own timing.
    for timing in ["wall_s", "samples_per_s"] {
        it["update"].as_object_mut().expect("update stats").remove(timing);
    }
    let numbers = serde_json::json!({
        "update": it["update"], "steps": it["rollout"]["steps"], "episodes": it["rollout"]["episodes"],
        "mean_reward": it["rollout"]["mean_reward"], "env_steps": it["env_steps"], "window": it["window"],
    });
    (c.to_bytes(), numbers)
}

/// The one-host reference run `train CFG --quiet --out D/one-host ARGS…`,
/// which must succeed; its output directory.
fn one_host_run(d: &Path, cfg: &Path, args: &[&str]) -> PathBuf {
    let one = d.join("one-host");
    let mut all = vec!["train", cfg.to_str().unwrap(), "--quiet", "--out", one.to_str().unwrap()];
    all.extend_from_slice(args);
    let o = colonav(&all);
    assert!(o.status.success(), "one host: {}", stderr(&o));
    one
}

/// The checkpoints at `updates` of the one-host run `one` and of `other`
/// are the same: training numbers first (the readable difference), then
/// every byte but the update's timings ([`comparable`]); `what` names `other`.
fn assert_same_checkpoint(one: &Path, other: &Path, updates: u64, what: &str) {
    let (a, an) = comparable(&ckpt(one, updates));
    let (b, bn) = comparable(&ckpt(other, updates));
    assert_eq!(an, bn, "{what}, update {updates}: training numbers differ");
    assert!(a == b, "{what}, update {updates}: the checkpoint differs from the one-host run's ({} vs {} bytes)", b.len(), a.len());
}

/// Env actor 0 on the learner's host, env actor 1 on a rollout host: the
/// checkpoints are the one-host run's. The learner that reaches its last
/// update releases the host, which exits with status 0 (it is not needed
/// any more).
#[test]
fn a_run_split_over_a_rollout_host_is_bitwise_the_run_on_one_host() {
    let d = scratch("cluster-split");
    let cfg = crate::common::write_tiny_config(&d, TINY);

    // The same envs on one host.
    let one = one_host_run(&d, &cfg, &["--max-updates", "3"]);

    let mut run = Split::learner(&d, "split", &cfg, &["--max-updates", "3"]);
    let host_dir = d.join("host");
    run.host(&["--env-actors", "1", "--envs-per-actor", "2", "--work-dir", host_dir.to_str().unwrap()]);
    let (ls, hosts) = run.finish();
    let hs = &hosts[0].1;
    assert!(ls.contains("joined: env actors 1..2 (envs 2..4)"), "learner: {ls}");
    assert!(hs.contains("env actors 1..2 (envs 2..4)"), "rollout host: {hs}");
    assert!(hs.contains(&format!("the learner at {} finished the run at update 3", run.listen)), "rollout host: {hs}");
    assert!(hs.contains("done: env actors 1..2") && hs.contains("joined 1 time(s)"), "rollout host: {hs}");
    assert!(!hs.contains("waiting up to"), "a host of a finished run waits: {hs}");

    for updates in [2, 3] {
        assert_same_checkpoint(&one, &run.out, updates, "the split run");
    }

    // The learner's own env actor as a child process (`--isolation process`): the same run again.
    let mut procs = Split::learner(&d, "split-process", &cfg, &["--max-updates", "3", "--isolation", "process"]);
    procs.host(&["--env-actors", "1", "--envs-per-actor", "2"]);
    procs.finish();
    // Only the resolved config's runtime.isolation differs from the thread runs.
    let text = std::fs::read_to_string(procs.out.join("config.toml")).unwrap();
    assert!(text.contains("isolation = \"process\""), "{text}");
    let (a, an) = comparable(&ckpt(&one, 3));
    let (b, bn) = comparable(&ckpt(&procs.out, 3));
    assert_eq!(an, bn, "process isolation: training numbers differ");
    let (ca, cb) = (Checkpoint::load(&ckpt(&one, 3)).unwrap(), Checkpoint::load(&ckpt(&procs.out, 3)).unwrap());
    assert_eq!(ca.learner, cb.learner, "process isolation: learner state differs");
    assert_eq!(ca.blob("tasks"), cb.blob("tasks"), "process isolation: env states differ");
    assert_eq!((ca.rngs, ca.counters), (cb.rngs, cb.counters), "process isolation: action streams or counters differ");
    let _ = (a, b);
}

#[test]
fn a_rollout_host_with_the_wrong_layout_or_run_is_refused_on_both_sides() {
    let d = scratch("cluster-refuse");
    let cfg = crate::common::write_tiny_config(&d, TINY);
    let mut run = Split::learner(&d, "run", &cfg, &["--max-updates", "1"]);
    let listen = run.listen.clone();
    let other = d.join("other.toml");
    std::fs::write(&other, TINY.replace("seed = 7", "seed = 8")).unwrap();
    let other_arg = format!("{}", other.display());
    let cases: [(&[&str], &str); 4] = [
        (&["--env-actors", "1", "--envs-per-actor", "2", "--config", &other_arg], "--config"),
        (&["--env-actors", "1", "--envs-per-actor", "3"], "--envs-per-actor"),
        (&["--env-actors", "2", "--envs-per-actor", "2"], "--env-actors"),
        (&["--env-actors", "1", "--envs-per-actor", "2", "--run-id", "another-run"], "--run-id"),
    ];
    for (extra, needle) in cases {
        let mut args = vec!["rollout-host", "--connect", &listen, "--join-timeout", "60"];
        args.extend_from_slice(extra);
        let o = wait(spawn(&args), "a refused rollout host", Duration::from_secs(90));
        let e = stderr(&o);
        assert!(!o.status.success(), "{extra:?} was admitted: {e}");
        assert!(e.contains("refused this rollout host") && e.contains(needle), "{extra:?}: {e}");
        assert_eq!(e.lines().filter(|l| l.contains("refused")).count(), 1, "one line: {e}");
    }
    // The right host (asking for this config and run) completes the run; the learner said why it refused the others.
    let text = run.await_learner("(run id ");
    let run_id = text.split("(run id ").nth(1).unwrap().split(')').next().unwrap().to_string();
    run.host(&["--env-actors", "1", "--envs-per-actor", "2", "--config", cfg.to_str().unwrap(), "--run-id", &run_id]);
    let (ls, _) = run.finish();
    assert_eq!(ls.matches("refused rollout host").count(), 4, "learner: {ls}");
    assert!(ckpt(&run.out, 1).is_file());
}

#[test]
fn cluster_settings_are_checked_and_name_the_field() {
    let d = scratch("cluster-bad-settings");
    let cfg = crate::common::write_tiny_config(&d, TINY);
    let c = cfg.to_str().unwrap();
    let cases: [(&[&str], &str); 4] = [
        (&["--listen", "udp/0.0.0.0:7447", "--local-env-actors", "1"], "runtime.cluster.listen"),
        (&["--listen", "tcp/127.0.0.1:notaport", "--local-env-actors", "1"], "runtime.cluster.listen"),
        (&["--listen", "tcp/127.0.0.1:7447"], "runtime.cluster.local_env_actors"),
        (&["--listen", "tcp/127.0.0.1:7447", "--local-env-actors", "2"], "leaves no env actor"),
    ];
    for (extra, needle) in cases {
        let out = d.join("never");
        let mut args = vec!["train", c, "--quiet", "--out", out.to_str().unwrap(), "--max-updates", "1"];
        args.extend_from_slice(extra);
        let o = colonav(&args);
        let e = stderr(&o);
        assert!(!o.status.success(), "{extra:?} was accepted");
        assert!(e.contains(needle), "{extra:?}: {e}");
        assert!(!e.contains("panicked"), "{e}");
    }
    let bad = d.join("bad.toml");
    std::fs::write(&bad, format!("{TINY}[runtime.cluster]\nlisten = \"tcp/0.0.0.0:7447\"\nlocal_env_actors = 5\n")).unwrap();
    let o = colonav(&["train", bad.to_str().unwrap(), "--quiet", "--out", d.join("never2").to_str().unwrap()]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("runtime.cluster.local_env_actors"), "{}", stderr(&o));
    let o = colonav(&["rollout-host", "--connect", "127.0.0.1:7447", "--env-actors", "1", "--envs-per-actor", "2"]);
    assert!(!o.status.success() && stderr(&o).contains("--connect"), "{}", stderr(&o));
}

/// Starts a long split run (heartbeat timeout 3 s, host `--rejoin-timeout 3`) and waits until it checkpointed update 2.
fn long_split_run(d: &Path, tag: &str) -> Split {
    let cfg = crate::common::write_tiny_config(d, TINY);
    let mut run = Split::learner(d, tag, &cfg, &["--max-updates", "100000", "--set", "runtime.heartbeat_timeout_s=3"]);
    run.host(&["--env-actors", "1", "--envs-per-actor", "2", "--rejoin-timeout", "3"]);
    run.await_checkpoint(2);
    run
}

#[test]
fn a_killed_rollout_host_is_reported_lost_and_a_killed_learner_stops_its_host() {
    let d = scratch("cluster-loss");
    // kill -9 of the rollout host: the learner says so within the heartbeat timeout.
    let mut run = long_split_run(&d, "host-dies");
    run.kill_host(0);
    let text = await_line(&run.llog, "lost: env actors 1..2 sent no heartbeat for 3 s", Duration::from_secs(30));
    assert!(text.contains("rollout host ") && text.contains("rolling the run back to its last checkpoint"), "{text}");
    drop(run);

    // kill -9 of the learner: the host stops by itself, with one clear line.
    let mut run = long_split_run(&d, "learner-dies");
    run.signal_learner("-9");
    let _ = run.wait_learner(Duration::from_secs(30));
    let h = run.wait_host(0, Duration::from_secs(30));
    assert!(!h.status.success(), "{}", h.log);
    assert!(h.log.contains("lost the learner at tcp/127.0.0.1:") && h.log.contains("runtime.heartbeat_timeout_s"), "{}", h.log);
    assert!(h.log.contains("no learner answered") && h.log.contains("(--rejoin-timeout)"), "{}", h.log);
}

/// Ctrl-C on the learner: it drains (a checkpoint holding every env's
/// state, the host's included) and its rollout host stays up, says so and
/// waits; `train --resume latest` on the same `--listen` gets it back
/// without restarting it, its env actors continue from the checkpoint's
/// states, and the run ends with the uninterrupted one-host run's
/// checkpoint, byte for byte; then the finished run releases the host.
#[test]
fn ctrl_c_on_the_learner_checkpoints_and_its_rollout_host_rejoins_the_resumed_run() {
    let d = scratch("cluster-ctrl-c");
    let cfg = crate::common::write_tiny_config(&d, TINY);
    let one = one_host_run(&d, &cfg, &["--max-updates", "60"]);

    let mut run = Split::learner(&d, "split", &cfg, &["--max-updates", "60"]);
    run.host(&["--env-actors", "1", "--envs-per-actor", "2"]);
    run.await_checkpoint(2);
    run.signal_learner("-INT");
    let l = run.wait_learner(Duration::from_secs(120));
    assert!(l.status.success(), "learner: {}", l.log);
    assert!(l.log.contains("interrupted: checkpoint written"), "{}", l.log);
    let text = run.await_host(0, " with a checkpoint; waiting up to 600 s (--rejoin-timeout) for it to resume");
    let line = text.lines().find(|l| l.contains(" with a checkpoint; waiting")).unwrap();
    let stopped: u64 = line.split("stopped at update ").nth(1).unwrap().split(' ').next().unwrap().parse().unwrap();
    assert!(line.starts_with(&format!("the learner at {} stopped at update {stopped} with a checkpoint", run.listen)), "{line}");
    assert!((3..60).contains(&stopped), "{line}");
    // The drain's checkpoint holds every env's state, the host's included.
    let c = Checkpoint::load(&ckpt(&run.out, stopped)).unwrap();
    let tasks: Vec<serde_json::Value> = serde_json::from_slice(c.blob("tasks").expect("env states")).unwrap();
    assert_eq!(tasks.len(), 4, "env states of all 4 envs");
    assert!(c.rng("actions/3").is_some(), "the host's env 3 action stream");
    // The host outlives its learner.
    std::thread::sleep(Duration::from_secs(2));
    assert!(run.host_runs(0), "the rollout host exited: {}", run.host_log(0));

    run.start_learner(&["--max-updates", "60", "--resume", "latest"]);
    let (ls, hosts) = run.finish();
    let hs = &hosts[0].1;
    assert!(ls.contains("joined: env actors 1..2 (envs 2..4)"), "{ls}");
    assert!(hs.contains(&format!("env actors 1..2 (envs 2..4), from update {stopped}")), "{hs}");
    assert!(hs.contains("finished the run at update 60") && hs.contains("joined 2 time(s)"), "{hs}");
    assert_same_checkpoint(&one, &run.out, 60, "the interrupted and resumed split run");
}

/// A rollout host whose learner stopped (Ctrl-C) and does not come back
/// within `--rejoin-timeout` exits with status 1 and one line saying what
/// to do.
#[test]
fn a_host_whose_stopped_learner_does_not_resume_gives_up_after_the_rejoin_timeout() {
    let d = scratch("cluster-ctrl-c-gone");
    let mut run = long_split_run(&d, "gone");
    run.signal_learner("-INT");
    let l = run.wait_learner(Duration::from_secs(120));
    assert!(l.status.success(), "learner: {}", l.log);
    let h = run.wait_host(0, Duration::from_secs(60));
    assert_eq!(h.status.code(), Some(1), "{}", h.log);
    assert!(h.log.contains("with a checkpoint; waiting up to 3 s (--rejoin-timeout) for it to resume"), "{}", h.log);
    let error: Vec<&str> = h.log.lines().filter(|l| l.starts_with("error")).collect();
    assert_eq!(error.len(), 1, "{}", h.log);
    assert!(error[0].contains("with a checkpoint and did not come back within 3 s (--rejoin-timeout)") && error[0].contains("--resume latest"), "{}", h.log);
}

/// Bytes from the network that are not the run's messages — garbage on the
/// fragment, statistics and heartbeat keys, a malformed hello — are dropped
/// and counted: the learner neither panics nor stops, and the run's
/// checkpoint is still the one-host run's byte for byte.
#[test]
fn malformed_messages_from_the_network_are_dropped_and_counted() {
    use zenoh::Wait;
    let d = scratch("cluster-malformed");
    let cfg = crate::common::write_tiny_config(&d, TINY);
    let one = one_host_run(&d, &cfg, &["--max-updates", "2"]);

    let mut run = Split::learner(&d, "split", &cfg, &["--max-updates", "2"]);
    let listen = run.listen.clone();
    let text = run.await_learner("(run id ");
    let run_id = text.split("(run id ").nth(1).unwrap().split(')').next().unwrap().to_string();

    // A rogue peer on the learner's endpoint.
    let mut config = zenoh::Config::default();
    config.insert_json5("mode", "\"peer\"").unwrap();
    config.insert_json5("connect/endpoints", &format!("[\"{listen}\"]")).unwrap();
    config.insert_json5("listen/endpoints", "[]").unwrap();
    config.insert_json5("scouting/multicast/enabled", "false").unwrap();
    let rogue = zenoh::open(config).wait().expect("rogue session");
    // The run's data keys are below its epoch, which the learner's beat names.
    let beats = rogue.declare_subscriber(format!("colonav/run/{run_id}/beat")).wait().unwrap();
    let beat = beats.recv_timeout(Duration::from_secs(30)).expect("a beat").expect("a beat within 30 s");
    let beat: serde_json::Value = serde_json::from_slice(&beat.payload().to_bytes()).unwrap();
    let epoch = beat["epoch"].as_u64().expect("the beat's epoch");
    let garbage: [(&str, Vec<u8>); 5] = [
        ("fragments", vec![0xFF; 13]),
        ("fragments", Vec::new()),
        ("stats", b"\x00\x01not json".to_vec()),
        ("heartbeat", vec![1, 2, 3]),
        ("heartbeat", vec![0; 24]), // env actor 0 is local: no host runs it
    ];
    let t0 = Instant::now();
    // Until the learner's subscriptions are known here, puts go nowhere: repeat until counted.
    loop {
        for (leaf, bytes) in &garbage {
            rogue.put(format!("colonav/run/{run_id}/e{epoch:x}/{leaf}"), bytes.clone()).wait().unwrap();
        }
        rogue.put("colonav/join/hello", b"{\"not\": \"a hello\"}".to_vec()).wait().unwrap();
        std::thread::sleep(Duration::from_millis(200));
        let text = run.learner_log();
        if text.contains("dropped a message on heartbeat") && text.contains("dropped a join message") {
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(60), "garbage not reported: {text}");
    }
    let _ = std::thread::spawn(move || rogue.close().wait()).join();

    run.host(&["--env-actors", "1", "--envs-per-actor", "2"]);
    let (text, _) = run.finish();
    for needle in ["dropped a message on fragments (fragment does not decode", "dropped a message on stats (statistics are not JSON", "dropped a message on heartbeat"] {
        assert!(text.contains(needle), "{needle}: {text}");
    }
    assert!(!text.contains("panicked"), "{text}");
    assert_same_checkpoint(&one, &run.out, 2, "the split run with a rogue peer");
}

/// A split run that ended at update 2 (`--max-updates 2`: its host exits)
/// resumes on the same endpoint with a new rollout host and reaches update
/// 4 byte for byte like the one-host run: the host's envs continue from the
/// checkpoint's env states sent in the welcome.
#[test]
fn a_split_run_resumes_with_its_rollout_host_bitwise() {
    let d = scratch("cluster-resume");
    let cfg = crate::common::write_tiny_config(&d, TINY);
    let one = one_host_run(&d, &cfg, &["--max-updates", "4"]);
    let mut run = Split::learner(&d, "split", &cfg, &["--max-updates", "2"]);
    run.host(&["--env-actors", "1", "--envs-per-actor", "2"]);
    run.finish();
    run.start_learner(&["--max-updates", "4", "--resume", "latest"]);
    run.host(&["--env-actors", "1", "--envs-per-actor", "2"]);
    let (_, hosts) = run.finish();
    assert!(hosts[0].1.contains("from update 2"), "{}", hosts[0].1);
    assert_same_checkpoint(&one, &run.out, 4, "the resumed split run");
}

/// A credentials file with `text`, readable only by its owner.
fn credentials(d: &Path, name: &str, text: &str) -> PathBuf {
    use std::os::unix::fs::PermissionsExt;
    let p = d.join(name);
    std::fs::write(&p, text).unwrap();
    std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o600)).unwrap();
    p
}

/// With `--credentials` on the learner, a rollout host with the wrong
/// password or none gets no Zenoh session: it says so (the credentials are
/// the likely cause) and the learner logs the refused attempts; a rogue peer
/// with the wrong password cannot put a single message through; the host
/// with the right credentials joins and the run completes.
#[test]
fn only_rollout_hosts_with_the_right_credentials_get_in() {
    use zenoh::Wait;
    let d = scratch("cluster-auth");
    let cfg = crate::common::write_tiny_config(&d, TINY);
    let good = credentials(&d, "run.credentials", "colonav-host:correct horse\n");
    let wrong = credentials(&d, "wrong.credentials", "colonav-host:battery staple\n");
    let mut run = Split::learner(&d, "run", &cfg, &["--max-updates", "1", "--credentials", good.to_str().unwrap()]);
    let listen = run.listen.clone();
    let text = run.await_learner("(run id ");
    let run_id = text.split("(run id ").nth(1).unwrap().split(')').next().unwrap().to_string();
    assert!(text.contains("rollout hosts must authenticate: 1 user(s)"), "{text}");
    // No host tried yet: nothing refused (Zenoh's own traces of its set-up are not refusals).
    std::thread::sleep(Duration::from_millis(1500));
    let text = run.learner_log();
    assert!(!text.contains("refused a Zenoh session"), "{text}");

    let wrong_arg = wrong.to_str().unwrap().to_string();
    let cases: [(&[&str], &str); 2] =
        [(&["--credentials", &wrong_arg], "the user/password of --credentials are not among the learner's"), (&[], "the learner requires credentials")];
    for (extra, needle) in cases {
        let mut args = vec!["rollout-host", "--connect", &listen, "--env-actors", "1", "--envs-per-actor", "2", "--join-timeout", "8"];
        args.extend_from_slice(extra);
        let o = wait(spawn(&args), "a host with wrong credentials", Duration::from_secs(90));
        let e = stderr(&o);
        assert!(!o.status.success(), "{extra:?} got in: {e}");
        assert!(e.contains("refuses a Zenoh session") && e.contains(needle), "{extra:?}: {e}");
        assert_eq!(e.lines().filter(|l| l.starts_with("error")).count(), 1, "one error line: {e}");
        assert!(!e.contains("correct horse") && !e.contains("battery staple"), "a password was printed: {e}");
    }
    let text = run.learner_log();
    assert!(text.contains("refused a Zenoh session on") && text.contains("runtime.cluster.credentials"), "{text}");
    assert!(text.contains(": wrong password —") || text.contains(": no user/password sent —"), "no reason named: {text}");
    assert!(!text.contains("joined:"), "a host with wrong credentials joined: {text}");

    // A rogue peer with the wrong password: its garbage reaches no gateway (nothing is even dropped).
    let mut config = zenoh::Config::default();
    for (k, v) in [
        ("mode", "\"peer\"".to_string()),
        ("connect/endpoints", format!("[\"{listen}\"]")),
        ("listen/endpoints", "[]".into()),
        ("scouting/multicast/enabled", "false".into()),
        ("transport/auth/usrpwd/user", "\"colonav-host\"".into()),
        ("transport/auth/usrpwd/password", "\"battery staple\"".into()),
    ] {
        config.insert_json5(k, &v).unwrap();
    }
    let rogue = zenoh::open(config).wait().expect("rogue session");
    for _ in 0..15 {
        rogue.put(format!("colonav/run/{run_id}/fragments"), vec![0xFF; 13]).wait().unwrap();
        rogue.put("colonav/join/hello", b"{\"not\": \"a hello\"}".to_vec()).wait().unwrap();
        std::thread::sleep(Duration::from_millis(200));
    }
    assert_eq!(rogue.info().peers_zid().wait().count(), 0, "the rogue peer got a session");
    let _ = std::thread::spawn(move || rogue.close().wait()).join();

    run.host(&["--env-actors", "1", "--envs-per-actor", "2", "--credentials", good.to_str().unwrap()]);
    let (text, _) = run.finish();
    assert_eq!(text.matches("joined: env actors 1..2").count(), 1, "{text}");
    assert!(!text.contains("dropped a message") && !text.contains("dropped a join message"), "the rogue peer's messages arrived: {text}");
    assert!(!text.contains("correct horse"), "the password was printed");
    assert!(ckpt(&run.out, 1).is_file());
    assert!(!std::fs::read_to_string(run.out.join("config.toml")).unwrap().contains("credentials"), "the resolved config names the credentials");
}

#[test]
fn a_missing_or_malformed_credentials_file_is_one_line_naming_file_and_field() {
    let d = scratch("cluster-bad-credentials");
    let cfg = crate::common::write_tiny_config(&d, TINY);
    let c = cfg.to_str().unwrap();
    let missing = d.join("missing.credentials");
    let no_colon = credentials(&d, "no-colon.credentials", "just-a-user\n");
    let empty_pw = credentials(&d, "empty.credentials", "user:\n");
    let two = credentials(&d, "two.credentials", "a:b\nc:d\n");
    let listen = ["--listen", "tcp/127.0.0.1:1", "--local-env-actors", "1"];
    let never = d.join("never");
    for (file, needle) in [(&missing, "cannot read the credentials file"), (&no_colon, "line 1: expected `user:password`"), (&empty_pw, "line 1: the password")] {
        let f = file.to_str().unwrap();
        let mut args = vec!["train", c, "--quiet", "--out", never.to_str().unwrap(), "--max-updates", "1", "--credentials", f];
        args.extend_from_slice(&listen);
        let o = colonav(&args);
        let e = stderr(&o);
        assert!(!o.status.success(), "{f} was accepted");
        assert!(e.contains(f) && e.contains(needle) && e.contains("--credentials"), "{f}: {e}");
        assert_eq!(e.trim().lines().count(), 1, "{e}");
        let o = colonav(&["rollout-host", "--connect", "tcp/127.0.0.1:1", "--env-actors", "1", "--envs-per-actor", "2", "--credentials", f]);
        let e = stderr(&o);
        assert!(!o.status.success() && e.contains(f) && e.contains(needle) && e.contains("--credentials"), "host, {f}: {e}");
    }
    let o = colonav(&["rollout-host", "--connect", "tcp/127.0.0.1:1", "--env-actors", "1", "--envs-per-actor", "2", "--credentials", two.to_str().unwrap()]);
    assert!(!o.status.success() && stderr(&o).contains("holds 2 `user:password` lines"), "{}", stderr(&o));
    // In the config: the field's name; without --listen it is refused.
    let bad = d.join("bad.toml");
    std::fs::write(&bad, format!("{TINY}[runtime.cluster]\nlisten = \"tcp/127.0.0.1:1\"\nlocal_env_actors = 1\ncredentials = \"{}\"\n", no_colon.display())).unwrap();
    let o = colonav(&["train", bad.to_str().unwrap(), "--quiet", "--out", d.join("never2").to_str().unwrap()]);
    assert!(!o.status.success() && stderr(&o).contains("runtime.cluster.credentials"), "{}", stderr(&o));
    let o = colonav(&["train", c, "--quiet", "--out", d.join("never3").to_str().unwrap(), "--credentials", two.to_str().unwrap()]);
    assert!(!o.status.success() && stderr(&o).contains("runtime.cluster.credentials") && stderr(&o).contains("--credentials"), "{}", stderr(&o));
}

/// Starts a split run of `updates` updates (heartbeat timeout 3 s, `extra`
/// learner arguments) with one rollout host per entry of `hosts` (its
/// `--env-actors`, `m` envs per actor), started one after the other; once
/// checkpoint 2 is written, kills the last host with `kill -9`.
fn split_run_losing_a_host(d: &Path, tag: &str, updates: &str, m: &str, hosts: &[&str], extra: &[&str]) -> Split {
    let cfg = crate::common::write_tiny_config(d, TINY);
    let mut args = vec!["--max-updates", updates, "--set", "runtime.heartbeat_timeout_s=3"];
    args.extend_from_slice(extra);
    let mut run = Split::learner(d, tag, &cfg, &args);
    for (i, n) in hosts.iter().enumerate() {
        run.host(&["--env-actors", n, "--envs-per-actor", m]);
        // Joined in this order.
        run.await_learner(&format!("{} env actor(s) still unassigned", hosts[i + 1..].iter().map(|h| h.parse::<usize>().unwrap()).sum::<usize>()));
    }
    run.await_checkpoint(2);
    run.kill_host(hosts.len() - 1);
    run
}

/// `on_host_loss = "wait"` (default), 4 env actors of 1 env: one on the
/// learner's host, two on host A, one on host B. After a `kill -9` of B
/// mid-run the learner rolls back to its last checkpoint; A stops its env
/// actors and joins again by itself, a new host C started with the same
/// `--connect` takes over B's env actor, and the run finishes with the
/// checkpoint of the one-host run, byte for byte (the rollback is a resume
/// from that checkpoint).
#[test]
fn a_rollout_host_killed_mid_run_is_replaced_and_the_run_finishes_bitwise() {
    let d = scratch("cluster-rejoin");
    let cfg = crate::common::write_tiny_config(&d, TINY);
    let layout = ["--env-actors", "4", "--envs-per-actor", "1"];
    // The split run's config differs by its heartbeat timeout only, which is part of the resolved config.
    let one = one_host_run(&d, &cfg, &[&["--max-updates", "30", "--set", "runtime.heartbeat_timeout_s=3"][..], &layout[..]].concat());

    let mut run = split_run_losing_a_host(&d, "split", "30", "1", &["2", "1"], &layout);
    let text = run.await_learner("rolled back to");
    assert!(text.contains("sent no heartbeat for 3 s; rolling the run back to its last checkpoint"), "{text}");
    run.host(&["--env-actors", "1", "--envs-per-actor", "1"]);
    let (text, hosts) = run.finish();
    assert_eq!(hosts.iter().map(|h| h.0).collect::<Vec<_>>(), [0, 2], "host A and host C");
    let a_log = &hosts[0].1;
    assert!(a_log.contains("the learner rolled the run back to its last checkpoint (a rollout host was lost); joining again"), "{a_log}");
    assert_eq!(text.matches(" joined: env actors ").count(), 4, "{text}");
    assert_same_checkpoint(&one, &run.out, 30, "the run with a replaced host");
}

/// `on_host_loss = "wait"` before the run has any checkpoint (they are
/// written only at its end here): a `kill -9` of the only rollout host after
/// the first update rolls the run back to update 0 — a fresh start, in the
/// same process and on the same endpoint — and once a new host joins the
/// run finishes with the one-host run's checkpoint, byte for byte.
#[test]
fn a_host_lost_before_the_first_checkpoint_restarts_the_run_from_update_0_bitwise() {
    let d = scratch("cluster-rollback-to-start");
    let cfg = crate::common::write_tiny_config(&d, TINY);
    let settings = ["--set", "runtime.heartbeat_timeout_s=3", "--set", "train.checkpoint_every=1000"];
    let one = one_host_run(&d, &cfg, &[&["--max-updates", "60"][..], &settings[..]].concat());
    let ckpts = |out: &Path| std::fs::read_dir(out.join("checkpoints")).map_or(0, |d| d.filter(|e| e.as_ref().unwrap().file_name().to_string_lossy().starts_with("ckpt-")).count());
    assert_eq!(ckpts(&one), 1, "one checkpoint, at the end");

    let mut args = vec!["--max-updates", "60"];
    args.extend_from_slice(&settings);
    let mut run = Split::learner(&d, "split", &cfg, &args);
    run.host(&["--env-actors", "1", "--envs-per-actor", "2"]);
    // Update 1 took the host's fragment: its env actor is up and sends heartbeats.
    run.await_learner("update 1 steps");
    run.kill_host(0);
    let text = run.await_learner("no checkpoint yet: starting the run again from its beginning; waiting for rollout hosts (rollback 1)");
    assert!(text.contains("lost: env actors 1..2 sent no heartbeat for 3 s; rolling the run back to its last checkpoint"), "{text}");
    assert_eq!(ckpts(&run.out), 0, "a checkpoint before the loss: {text}");
    run.host(&["--env-actors", "1", "--envs-per-actor", "2"]);
    let (text, hosts) = run.finish();
    assert!(hosts[0].1.contains("env actors 1..2 (envs 2..4), from update 0"), "{}", hosts[0].1);
    assert_eq!(text.matches("joined: env actors 1..2 (envs 2..4) from rollout 0").count(), 2, "{text}");
    assert_same_checkpoint(&one, &run.out, 60, "the run restarted from update 0");
}

/// `on_host_loss = "continue"`: after a `kill -9` of the only rollout host
/// the run goes on with the learner's own env actor and finishes; its
/// checkpoints still hold every env (the lost ones from their last states),
/// and the updates after the loss count only the envs left.
#[test]
fn with_on_host_loss_continue_the_run_finishes_without_its_lost_host() {
    let d = scratch("cluster-continue");
    let mut run = split_run_losing_a_host(&d, "continue", "30", "2", &["1"], &["--set", "runtime.cluster.on_host_loss=\"continue\""]);
    let (text, _) = run.finish();
    assert!(text.contains("lost: env actors 1..2 sent no heartbeat for 3 s; continuing with 1 of 2 env actors"), "{text}");
    assert!(!text.contains("rolled back"), "{text}");
    let c = Checkpoint::load(&ckpt(&run.out, 30)).unwrap();
    let tasks: Vec<serde_json::Value> = serde_json::from_slice(c.blob("tasks").expect("env states")).unwrap();
    assert_eq!(tasks.len(), 4, "env states of all 4 envs");
    // 64 env steps per update with both env actors, 32 with one.
    let steps = c.counters.env_steps;
    assert!(steps < 30 * 64 && steps >= 30 * 32 && steps % 32 == 0, "env steps {steps}");
    // The run resumes (one host, all envs) from that checkpoint.
    let cfg = d.join("tiny.toml");
    let o = colonav(&["train", cfg.to_str().unwrap(), "--quiet", "--out", run.out.to_str().unwrap(), "--max-updates", "31", "--resume", "latest"]);
    assert!(o.status.success(), "resume: {}", stderr(&o));
}

/// `on_host_loss = "continue"`, then a new rollout host: it takes over the
/// lost env actor from its parked states at the next open rollout, and the
/// updates after that train on all four envs again.
#[test]
fn with_on_host_loss_continue_a_new_host_takes_over_the_lost_env_actors() {
    let d = scratch("cluster-continue-rejoin");
    let mut run = split_run_losing_a_host(&d, "continue", "400", "2", &["1"], &["--set", "runtime.cluster.on_host_loss=\"continue\""]);
    run.await_learner("continuing with 1 of 2 env actors");
    run.host(&["--env-actors", "1", "--envs-per-actor", "2"]);
    let l = run.wait_learner(Duration::from_secs(600));
    let h = run.wait_host(1, Duration::from_secs(60));
    let text = l.log;
    assert!(l.status.success(), "learner: {text}");
    assert!(h.status.success(), "new host: {}", h.log);
    let rejoin = text.lines().filter(|l| l.contains("joined: env actors 1..2")).nth(1).unwrap_or_else(|| panic!("no second join: {text}"));
    let from: u64 = rejoin.split("from rollout ").nth(1).unwrap().split(';').next().unwrap().parse().unwrap();
    assert!((2..400).contains(&from), "{rejoin}");
    assert!(!text.contains("is back"), "the taken-over env actor was reported as back: {text}");
    // Updates of both env actors count 64 env steps, those of one 32: both
    // until the loss (at update 2 or later), one until `from`, both after.
    let c = Checkpoint::load(&ckpt(&run.out, 400)).unwrap();
    let steps = c.counters.env_steps;
    assert!(steps % 32 == 0 && steps <= 400 * 64 && steps >= 400 * 64 - (from - 2) * 32, "env steps {steps}, back from rollout {from}");
    assert!(steps >= (400 - from) * 64, "env steps {steps}: fewer than the updates after the rejoin with both env actors");
    assert!(h.log.contains("from update"), "{}", h.log);
}

/// A TCP relay on 127.0.0.1 to a port, that can cut every connection and
/// drop new ones (a network partition) and heal.
struct Relay {
    port: u16,
    cut: std::sync::Arc<std::sync::atomic::AtomicBool>,
    conns: std::sync::Arc<std::sync::Mutex<Vec<std::net::TcpStream>>>,
}

impl Relay {
    fn start(target: u16) -> Self {
        use std::sync::atomic::Ordering;
        let l = TcpListener::bind("127.0.0.1:0").unwrap();
        let port = l.local_addr().unwrap().port();
        let cut = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let conns = std::sync::Arc::new(std::sync::Mutex::new(Vec::<std::net::TcpStream>::new()));
        let (c2, k2) = (cut.clone(), conns.clone());
        std::thread::spawn(move || {
            for client in l.incoming() {
                let Ok(client) = client else { continue };
                if c2.load(Ordering::SeqCst) {
                    continue; // dropped: refused by the partition
                }
                let Ok(server) = std::net::TcpStream::connect(("127.0.0.1", target)) else { continue };
                for (mut a, mut b) in [(client.try_clone().unwrap(), server.try_clone().unwrap()), (server.try_clone().unwrap(), client.try_clone().unwrap())] {
                    std::thread::spawn(move || {
                        let _ = std::io::copy(&mut a, &mut b);
                        let _ = b.shutdown(std::net::Shutdown::Both);
                    });
                }
                k2.lock().unwrap().extend([client, server]);
            }
        });
        Self { port, cut, conns }
    }

    fn cut(&self) {
        self.cut.store(true, std::sync::atomic::Ordering::SeqCst);
        for c in self.conns.lock().unwrap().drain(..) {
            let _ = c.shutdown(std::net::Shutdown::Both);
        }
    }

    fn heal(&self) {
        self.cut.store(false, std::sync::atomic::Ordering::SeqCst);
    }
}

/// A dropped connection: the rollout host reaches the learner through a
/// relay that cuts every connection mid-run. Both sides notice within the
/// heartbeat timeout; the learner rolls back to its last checkpoint and
/// waits, the host stops its env actors and waits for the learner; once the
/// network is back the same host joins again by itself, and the run ends
/// with the one-host run's checkpoint, byte for byte.
#[test]
fn after_a_dropped_connection_the_host_rejoins_by_itself_and_the_run_is_bitwise() {
    let d = scratch("cluster-partition");
    let cfg = crate::common::write_tiny_config(&d, TINY);
    let one = one_host_run(&d, &cfg, &["--max-updates", "30", "--set", "runtime.heartbeat_timeout_s=3"]);

    let mut run = Split::learner(&d, "split", &cfg, &["--max-updates", "30", "--set", "runtime.heartbeat_timeout_s=3"]);
    let port: u16 = run.listen.rsplit(':').next().unwrap().parse().unwrap();
    let relay = Relay::start(port);
    run.host_via(&format!("tcp/127.0.0.1:{}", relay.port), &["--env-actors", "1", "--envs-per-actor", "2"]);
    run.await_checkpoint(2);
    relay.cut();
    run.await_learner("rolled back to");
    run.await_host(0, "lost the learner at");
    relay.heal();
    let (ltext, hosts) = run.finish();
    let htext = &hosts[0].1;
    assert!(htext.contains("waiting up to 600 s for it to answer again (--rejoin-timeout)"), "{htext}");
    assert_eq!(ltext.matches("joined: env actors 1..2").count(), 2, "{ltext}");
    assert_same_checkpoint(&one, &run.out, 30, "the run with a dropped connection");
}

/// A learner waiting for rollout hosts that never come stops on a second
/// Ctrl-C (the learner leaves on the supervisor's `Stop`; it used to wait for
/// fragments forever).
#[test]
fn a_learner_waiting_for_rollout_hosts_stops_on_a_second_ctrl_c() {
    let d = scratch("cluster-second-ctrl-c");
    let cfg = crate::common::write_tiny_config(&d, TINY);
    let mut run = Split::learner(&d, "run", &cfg, &[]);
    // Printed from the supervisor's loop, where signals are handled.
    run.await_learner("waiting for rollout hosts on");
    run.signal_learner("-INT");
    run.await_learner("interrupt: finishing the current rollout");
    run.signal_learner("-INT");
    let l = run.wait_learner(Duration::from_secs(60));
    assert!(l.status.success(), "{}", l.log);
    assert!(l.log.contains("second interrupt: stopping now"), "{}", l.log);
}
