//! Runs split over hosts (issue 18): a learner with `--listen` and a rollout
//! host (`colonav rollout-host --connect`) as two process trees on this
//! machine, each with its own iceoryx2 services, joined over Zenoh on
//! 127.0.0.1. The split run must give the same checkpoint, byte for byte,
//! as the same envs on one host (ground-truth depth).

use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Output, Stdio};
use std::time::{Duration, Instant};

use colonav::checkpoint::Checkpoint;

use crate::common::{colonav, colonav_cmd, scratch, stderr};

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

/// A TCP port on 127.0.0.1 that was free a moment ago (tests run in parallel:
/// the OS hands each its own).
fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// Waits for `child` up to `limit`; kills it (and fails) past that.
fn wait(mut child: Child, what: &str, limit: Duration) -> Output {
    let t0 = Instant::now();
    loop {
        if child.try_wait().unwrap().is_some() {
            return child.wait_with_output().unwrap();
        }
        if t0.elapsed() > limit {
            let _ = child.kill();
            let o = child.wait_with_output().unwrap();
            panic!("{what} did not finish within {limit:?}: {}", stderr(&o));
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

fn spawn(args: &[&str]) -> Child {
    colonav_cmd(args).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().expect("start colonav")
}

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

fn ckpt(out: &Path, updates: u64) -> PathBuf {
    out.join(format!("checkpoints/ckpt-{updates:010}.cnav"))
}

#[test]
fn a_run_split_over_a_rollout_host_is_bitwise_the_run_on_one_host() {
    let d = scratch("cluster-split");
    let cfg = crate::common::write_tiny_config(&d, TINY);
    let cfg_s = cfg.to_str().unwrap();

    // The same envs on one host.
    let one = d.join("one-host");
    let o = colonav(&["train", cfg_s, "--quiet", "--out", one.to_str().unwrap(), "--max-updates", "3"]);
    assert!(o.status.success(), "one host: {}", stderr(&o));

    // Env actor 0 on the learner's host, env actor 1 on a rollout host.
    let split = d.join("split");
    let port = free_port();
    let listen = format!("tcp/127.0.0.1:{port}");
    let learner = spawn(&[
        "train", cfg_s, "--quiet", "--out", split.to_str().unwrap(), "--max-updates", "3", "--listen", &listen, "--local-env-actors", "1",
    ]);
    let host_dir = d.join("host");
    let host = spawn(&[
        "rollout-host", "--connect", &listen, "--env-actors", "1", "--envs-per-actor", "2", "--work-dir", host_dir.to_str().unwrap(),
        "--join-timeout", "120",
    ]);
    let lo = wait(learner, "the learner", Duration::from_secs(300));
    let ho = wait(host, "the rollout host", Duration::from_secs(60));
    assert!(lo.status.success(), "learner: {}", stderr(&lo));
    assert!(ho.status.success(), "rollout host: {}", stderr(&ho));
    let (ls, hs) = (stderr(&lo), stderr(&ho));
    assert!(ls.contains("joined: env actors 1..2 (envs 2..4)"), "learner: {ls}");
    assert!(hs.contains("env actors 1..2 (envs 2..4)"), "rollout host: {hs}");
    assert!(String::from_utf8_lossy(&ho.stdout).contains("done: env actors 1..2"), "{}", String::from_utf8_lossy(&ho.stdout));

    for updates in [2, 3] {
        let (a, an) = comparable(&ckpt(&one, updates));
        let (b, bn) = comparable(&ckpt(&split, updates));
        assert_eq!(an, bn, "update {updates}: training numbers differ");
        assert!(a == b, "update {updates}: the split run's checkpoint differs from the one-host run's ({} vs {} bytes)", b.len(), a.len());
    }
}

#[test]
fn a_rollout_host_with_the_wrong_layout_or_run_is_refused_on_both_sides() {
    let d = scratch("cluster-refuse");
    let cfg = crate::common::write_tiny_config(&d, TINY);
    let port = free_port();
    let listen = format!("tcp/127.0.0.1:{port}");
    let out = d.join("run");
    let lo_log = d.join("learner.log");
    let learner = spawn_logged(
        &["train", cfg.to_str().unwrap(), "--quiet", "--out", out.to_str().unwrap(), "--max-updates", "1", "--listen", &listen, "--local-env-actors", "1"],
        &lo_log,
    );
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
    let text = await_line_in(&lo_log, "(run id ");
    let run_id = text.split("(run id ").nth(1).unwrap().split(')').next().unwrap().to_string();
    let host = spawn(&[
        "rollout-host", "--connect", &listen, "--env-actors", "1", "--envs-per-actor", "2", "--join-timeout", "60", "--config",
        cfg.to_str().unwrap(), "--run-id", &run_id,
    ]);
    let ho = wait(host, "the rollout host", Duration::from_secs(300));
    let lo = wait(learner, "the learner", Duration::from_secs(60));
    assert!(ho.status.success(), "rollout host: {}", stderr(&ho));
    assert!(lo.status.success(), "learner failed");
    let ls = std::fs::read_to_string(&lo_log).unwrap();
    assert_eq!(ls.matches("refused rollout host").count(), 4, "learner: {ls}");
    assert!(ckpt(&out, 1).is_file());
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

/// A child whose stderr goes to a file the test can read while it runs.
fn spawn_logged(args: &[&str], log: &Path) -> Child {
    let f = std::fs::File::create(log).unwrap();
    colonav_cmd(args).stdout(Stdio::null()).stderr(Stdio::from(f)).spawn().expect("start colonav")
}

/// Waits until `log` contains `needle`; fails after `limit` with the log.
fn await_line(log: &Path, needle: &str, limit: Duration) -> String {
    let t0 = Instant::now();
    loop {
        let text = std::fs::read_to_string(log).unwrap_or_default();
        if text.contains(needle) {
            return text;
        }
        assert!(t0.elapsed() < limit, "no `{needle}` within {limit:?}: {text}");
        std::thread::sleep(Duration::from_millis(100));
    }
}

fn await_line_in(log: &Path, needle: &str) -> String {
    await_line(log, needle, Duration::from_secs(120))
}

fn signal(child: &Child, sig: &str) {
    let ok = std::process::Command::new("kill").args([sig, &child.id().to_string()]).status().unwrap().success();
    assert!(ok, "kill {sig}");
}

/// Starts a long split run (heartbeat timeout 3 s) and waits until it checkpointed update 2.
fn long_split_run(d: &Path, tag: &str) -> (Child, Child, PathBuf, PathBuf, PathBuf) {
    let cfg = crate::common::write_tiny_config(d, TINY);
    let listen = format!("tcp/127.0.0.1:{}", free_port());
    let out = d.join(tag);
    let (llog, hlog) = (d.join(format!("{tag}-learner.log")), d.join(format!("{tag}-host.log")));
    let learner = spawn_logged(
        &[
            "train", cfg.to_str().unwrap(), "--quiet", "--out", out.to_str().unwrap(), "--max-updates", "100000", "--listen", &listen,
            "--local-env-actors", "1", "--set", "runtime.heartbeat_timeout_s=3",
        ],
        &llog,
    );
    let host = spawn_logged(&["rollout-host", "--connect", &listen, "--env-actors", "1", "--envs-per-actor", "2", "--join-timeout", "120"], &hlog);
    let t0 = Instant::now();
    while !ckpt(&out, 2).is_file() {
        assert!(t0.elapsed() < Duration::from_secs(240), "no checkpoint 2: {}", std::fs::read_to_string(&llog).unwrap_or_default());
        std::thread::sleep(Duration::from_millis(100));
    }
    (learner, host, out, llog, hlog)
}

#[test]
fn a_killed_rollout_host_is_reported_lost_and_a_killed_learner_stops_its_host() {
    let d = scratch("cluster-loss");
    // kill -9 of the rollout host: the learner says so within the heartbeat timeout.
    let (mut learner, mut host, _, llog, _) = long_split_run(&d, "host-dies");
    signal(&host, "-9");
    let _ = host.wait();
    let text = await_line(&llog, "lost: env actor 1 sent no heartbeat for 3 s", Duration::from_secs(30));
    assert!(text.contains("rollout host ") && text.contains("the learner waits for its fragments"), "{text}");
    let _ = learner.kill();
    let _ = learner.wait();

    // kill -9 of the learner: the host stops by itself, with one clear line.
    let (mut learner, host, _, _, hlog) = long_split_run(&d, "learner-dies");
    signal(&learner, "-9");
    let _ = learner.wait();
    let o = wait(host, "the orphaned rollout host", Duration::from_secs(30));
    assert!(!o.status.success());
    let text = std::fs::read_to_string(&hlog).unwrap();
    assert!(text.contains("lost the learner at tcp/127.0.0.1:") && text.contains("runtime.heartbeat_timeout_s"), "{text}");
}

#[test]
fn ctrl_c_on_the_learner_checkpoints_and_stops_its_rollout_host() {
    let d = scratch("cluster-ctrl-c");
    let (learner, host, out, _, hlog) = long_split_run(&d, "drain");
    signal(&learner, "-INT");
    let lo = wait(learner, "the interrupted learner", Duration::from_secs(120));
    let ho = wait(host, "the rollout host", Duration::from_secs(30));
    assert!(lo.status.success(), "learner exit {:?}", lo.status);
    assert!(ho.status.success(), "host: {}", std::fs::read_to_string(&hlog).unwrap_or_default());
    // The drain's checkpoint (after update 2) holds every env's state, the host's included.
    let latest = std::fs::read_dir(out.join("checkpoints")).unwrap().filter_map(|e| e.ok()).map(|e| e.path()).max().unwrap();
    assert!(latest.file_name().unwrap().to_str().unwrap() > "ckpt-0000000002.cnav", "no drain checkpoint after update 2: {}", latest.display());
    let c = Checkpoint::load(&latest).unwrap();
    let tasks: Vec<serde_json::Value> = serde_json::from_slice(c.blob("tasks").expect("env states")).unwrap();
    assert_eq!(tasks.len(), 4, "env states of all 4 envs");
    assert!(c.rng("actions/3").is_some(), "the host's env 3 action stream");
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
    let c = cfg.to_str().unwrap();
    let one = d.join("one-host");
    let o = colonav(&["train", c, "--quiet", "--out", one.to_str().unwrap(), "--max-updates", "2"]);
    assert!(o.status.success(), "one host: {}", stderr(&o));

    let listen = format!("tcp/127.0.0.1:{}", free_port());
    let out = d.join("split");
    let llog = d.join("learner.log");
    let learner = spawn_logged(
        &["train", c, "--quiet", "--out", out.to_str().unwrap(), "--max-updates", "2", "--listen", &listen, "--local-env-actors", "1"],
        &llog,
    );
    let text = await_line(&llog, "(run id ", Duration::from_secs(120));
    let run_id = text.split("(run id ").nth(1).unwrap().split(')').next().unwrap().to_string();

    // A rogue peer on the learner's endpoint.
    let mut config = zenoh::Config::default();
    config.insert_json5("mode", "\"peer\"").unwrap();
    config.insert_json5("connect/endpoints", &format!("[\"{listen}\"]")).unwrap();
    config.insert_json5("listen/endpoints", "[]").unwrap();
    config.insert_json5("scouting/multicast/enabled", "false").unwrap();
    let rogue = zenoh::open(config).wait().expect("rogue session");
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
            rogue.put(format!("colonav/run/{run_id}/{leaf}"), bytes.clone()).wait().unwrap();
        }
        rogue.put("colonav/join/hello", b"{\"not\": \"a hello\"}".to_vec()).wait().unwrap();
        std::thread::sleep(Duration::from_millis(200));
        let text = std::fs::read_to_string(&llog).unwrap_or_default();
        if text.contains("dropped a message on heartbeat") && text.contains("dropped a join message") {
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(60), "garbage not reported: {text}");
    }
    let _ = std::thread::spawn(move || rogue.close().wait()).join();

    let host = spawn(&["rollout-host", "--connect", &listen, "--env-actors", "1", "--envs-per-actor", "2", "--join-timeout", "60"]);
    let ho = wait(host, "the rollout host", Duration::from_secs(300));
    let lo = wait(learner, "the learner", Duration::from_secs(60));
    assert!(ho.status.success(), "rollout host: {}", stderr(&ho));
    assert!(lo.status.success(), "learner failed");
    let text = std::fs::read_to_string(&llog).unwrap();
    for needle in ["dropped a message on fragments (fragment does not decode", "dropped a message on stats (statistics are not JSON", "dropped a message on heartbeat"] {
        assert!(text.contains(needle), "{needle}: {text}");
    }
    assert!(!text.contains("panicked"), "{text}");
    let (a, an) = comparable(&ckpt(&one, 2));
    let (b, bn) = comparable(&ckpt(&out, 2));
    assert_eq!(an, bn, "training numbers differ");
    assert!(a == b, "the checkpoint differs from the one-host run's");
}

/// A split run stopped at update 2 resumes with a (new) rollout host and
/// reaches update 4 byte for byte like the one-host run: the host's envs
/// continue from the checkpoint's env states sent in the welcome.
#[test]
fn a_split_run_resumes_with_its_rollout_host_bitwise() {
    let d = scratch("cluster-resume");
    let cfg = crate::common::write_tiny_config(&d, TINY);
    let c = cfg.to_str().unwrap();
    let one = d.join("one-host");
    let o = colonav(&["train", c, "--quiet", "--out", one.to_str().unwrap(), "--max-updates", "4"]);
    assert!(o.status.success(), "one host: {}", stderr(&o));
    let split = d.join("split");
    for (updates, resume) in [("2", false), ("4", true)] {
        let listen = format!("tcp/127.0.0.1:{}", free_port());
        let mut args = vec!["train", c, "--quiet", "--out", split.to_str().unwrap(), "--max-updates", updates, "--listen", &listen, "--local-env-actors", "1"];
        if resume {
            args.extend_from_slice(&["--resume", "latest"]);
        }
        let learner = spawn(&args);
        let host = spawn(&["rollout-host", "--connect", &listen, "--env-actors", "1", "--envs-per-actor", "2", "--join-timeout", "120"]);
        let lo = wait(learner, "the learner", Duration::from_secs(300));
        let ho = wait(host, "the rollout host", Duration::from_secs(60));
        assert!(lo.status.success(), "learner to {updates}: {}", stderr(&lo));
        assert!(ho.status.success(), "host to {updates}: {}", stderr(&ho));
        if resume {
            assert!(stderr(&ho).contains("from update 2"), "{}", stderr(&ho));
        }
    }
    let (a, an) = comparable(&ckpt(&one, 4));
    let (b, bn) = comparable(&ckpt(&split, 4));
    assert_eq!(an, bn, "training numbers differ");
    assert!(a == b, "the resumed split run's checkpoint differs from the one-host run's");
}
