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

    // The learner's own env actor as a child process (`--isolation process`): the same run again.
    let procs = d.join("split-process");
    let listen = format!("tcp/127.0.0.1:{}", free_port());
    let learner = spawn(&[
        "train", cfg_s, "--quiet", "--out", procs.to_str().unwrap(), "--max-updates", "3", "--listen", &listen, "--local-env-actors", "1",
        "--isolation", "process",
    ]);
    let host = spawn(&["rollout-host", "--connect", &listen, "--env-actors", "1", "--envs-per-actor", "2", "--join-timeout", "120"]);
    let lo = wait(learner, "the learner (process isolation)", Duration::from_secs(300));
    let ho = wait(host, "the rollout host", Duration::from_secs(60));
    assert!(lo.status.success(), "learner (process isolation): {}", stderr(&lo));
    assert!(ho.status.success(), "rollout host: {}", stderr(&ho));
    // Only the resolved config's runtime.isolation differs from the thread runs.
    let text = std::fs::read_to_string(procs.join("config.toml")).unwrap();
    assert!(text.contains("isolation = \"process\""), "{text}");
    let (a, an) = comparable(&ckpt(&one, 3));
    let (b, bn) = comparable(&ckpt(&procs, 3));
    assert_eq!(an, bn, "process isolation: training numbers differ");
    let (ca, cb) = (Checkpoint::load(&ckpt(&one, 3)).unwrap(), Checkpoint::load(&ckpt(&procs, 3)).unwrap());
    assert_eq!(ca.learner, cb.learner, "process isolation: learner state differs");
    assert_eq!(ca.blob("tasks"), cb.blob("tasks"), "process isolation: env states differ");
    assert_eq!((ca.rngs, ca.counters), (cb.rngs, cb.counters), "process isolation: action streams or counters differ");
    let _ = (a, b);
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
    let host = spawn_logged(
        &["rollout-host", "--connect", &listen, "--env-actors", "1", "--envs-per-actor", "2", "--join-timeout", "120", "--rejoin-timeout", "3"],
        &hlog,
    );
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
    let text = await_line(&llog, "lost: env actors 1..2 sent no heartbeat for 3 s", Duration::from_secs(30));
    assert!(text.contains("rollout host ") && text.contains("rolling the run back to its last checkpoint"), "{text}");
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
    assert!(text.contains("no learner answered") && text.contains("(--rejoin-timeout)"), "{text}");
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
    let listen = format!("tcp/127.0.0.1:{}", free_port());
    let out = d.join("run");
    let llog = d.join("learner.log");
    let learner = spawn_logged(
        &[
            "train", cfg.to_str().unwrap(), "--quiet", "--out", out.to_str().unwrap(), "--max-updates", "1", "--listen", &listen,
            "--local-env-actors", "1", "--credentials", good.to_str().unwrap(),
        ],
        &llog,
    );
    let text = await_line(&llog, "(run id ", Duration::from_secs(120));
    let run_id = text.split("(run id ").nth(1).unwrap().split(')').next().unwrap().to_string();
    assert!(text.contains("rollout hosts must authenticate: 1 user(s)"), "{text}");
    // No host tried yet: nothing refused (Zenoh's own traces of its set-up are not refusals).
    std::thread::sleep(Duration::from_millis(1500));
    let text = std::fs::read_to_string(&llog).unwrap();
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
    let text = std::fs::read_to_string(&llog).unwrap();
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

    let host = spawn(&[
        "rollout-host", "--connect", &listen, "--env-actors", "1", "--envs-per-actor", "2", "--join-timeout", "60", "--credentials",
        good.to_str().unwrap(),
    ]);
    let ho = wait(host, "the rollout host", Duration::from_secs(300));
    let lo = wait(learner, "the learner", Duration::from_secs(60));
    assert!(ho.status.success(), "rollout host: {}", stderr(&ho));
    assert!(lo.status.success(), "learner failed");
    let text = std::fs::read_to_string(&llog).unwrap();
    assert_eq!(text.matches("joined: env actors 1..2").count(), 1, "{text}");
    assert!(!text.contains("dropped a message") && !text.contains("dropped a join message"), "the rogue peer's messages arrived: {text}");
    assert!(!text.contains("correct horse"), "the password was printed");
    assert!(ckpt(&out, 1).is_file());
    assert!(!std::fs::read_to_string(out.join("config.toml")).unwrap().contains("credentials"), "the resolved config names the credentials");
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
/// `--env-actors`, 2 envs per actor unless `extra` says otherwise via
/// `m`), started one after the other; once checkpoint 2 is written, kills
/// the last host with `kill -9`. Returns the learner, the surviving hosts,
/// the run directory, the learner's log and the endpoint.
fn split_run_losing_a_host(d: &Path, tag: &str, updates: &str, m: &str, hosts: &[&str], extra: &[&str]) -> (Child, Vec<Child>, PathBuf, PathBuf, String) {
    let cfg = crate::common::write_tiny_config(d, TINY);
    let listen = format!("tcp/127.0.0.1:{}", free_port());
    let out = d.join(tag);
    let llog = d.join(format!("{tag}-learner.log"));
    let mut args = vec![
        "train", cfg.to_str().unwrap(), "--quiet", "--out", out.to_str().unwrap(), "--max-updates", updates, "--listen", &listen,
        "--local-env-actors", "1", "--set", "runtime.heartbeat_timeout_s=3",
    ];
    args.extend_from_slice(extra);
    let learner = spawn_logged(&args, &llog);
    let mut children = Vec::new();
    for (i, n) in hosts.iter().enumerate() {
        let log = d.join(format!("{tag}-host{i}.log"));
        children.push(spawn_logged(&["rollout-host", "--connect", &listen, "--env-actors", n, "--envs-per-actor", m, "--join-timeout", "120"], &log));
        // Joined in this order.
        await_line(&llog, &format!("{} env actor(s) still unassigned", hosts[i + 1..].iter().map(|h| h.parse::<usize>().unwrap()).sum::<usize>()), Duration::from_secs(120));
    }
    let t0 = Instant::now();
    while !ckpt(&out, 2).is_file() {
        assert!(t0.elapsed() < Duration::from_secs(240), "no checkpoint 2: {}", std::fs::read_to_string(&llog).unwrap_or_default());
        std::thread::sleep(Duration::from_millis(20));
    }
    let mut last = children.pop().unwrap();
    signal(&last, "-9");
    let _ = last.wait();
    (learner, children, out, llog, listen)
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
    let one = d.join("one-host");
    let layout = ["--env-actors", "4", "--envs-per-actor", "1"];
    // The split run's config differs by its heartbeat timeout only, which is part of the resolved config.
    let mut args = vec!["train", cfg.to_str().unwrap(), "--quiet", "--out", one.to_str().unwrap(), "--max-updates", "30", "--set", "runtime.heartbeat_timeout_s=3"];
    args.extend_from_slice(&layout);
    let o = colonav(&args);
    assert!(o.status.success(), "one host: {}", stderr(&o));

    let (learner, mut survivors, out, llog, listen) = split_run_losing_a_host(&d, "split", "30", "1", &["2", "1"], &layout);
    let text = await_line(&llog, "rolled back to", Duration::from_secs(60));
    assert!(text.contains("sent no heartbeat for 3 s; rolling the run back to its last checkpoint"), "{text}");
    let host_c = spawn(&["rollout-host", "--connect", &listen, "--env-actors", "1", "--envs-per-actor", "1", "--join-timeout", "120"]);
    let lo = wait(learner, "the learner", Duration::from_secs(300));
    let hc = wait(host_c, "host C", Duration::from_secs(60));
    let ha = wait(survivors.pop().unwrap(), "host A", Duration::from_secs(60));
    let text = std::fs::read_to_string(&llog).unwrap();
    assert!(lo.status.success(), "learner: {text}");
    assert!(hc.status.success(), "host C: {}", stderr(&hc));
    assert!(ha.status.success(), "host A: {}", std::fs::read_to_string(d.join("split-host0.log")).unwrap_or_default());
    let a_log = std::fs::read_to_string(d.join("split-host0.log")).unwrap();
    assert!(a_log.contains("the learner rolled the run back to its last checkpoint (a rollout host was lost); joining again"), "{a_log}");
    assert_eq!(text.matches(" joined: env actors ").count(), 4, "{text}");
    let (a, an) = comparable(&ckpt(&one, 30));
    let (b, bn) = comparable(&ckpt(&out, 30));
    assert_eq!(an, bn, "training numbers differ");
    assert!(a == b, "the run with a replaced host differs from the one-host run's checkpoint");
}

/// `on_host_loss = "continue"`: after a `kill -9` of the only rollout host
/// the run goes on with the learner's own env actor and finishes; its
/// checkpoints still hold every env (the lost ones from their last states),
/// and the updates after the loss count only the envs left.
#[test]
fn with_on_host_loss_continue_the_run_finishes_without_its_lost_host() {
    let d = scratch("cluster-continue");
    let (learner, _, out, llog, _) = split_run_losing_a_host(&d, "continue", "30", "2", &["1"], &["--set", "runtime.cluster.on_host_loss=\"continue\""]);
    let lo = wait(learner, "the learner", Duration::from_secs(300));
    let text = std::fs::read_to_string(&llog).unwrap();
    assert!(lo.status.success(), "learner: {text}");
    assert!(text.contains("lost: env actors 1..2 sent no heartbeat for 3 s; continuing with 1 of 2 env actors"), "{text}");
    assert!(!text.contains("rolled back"), "{text}");
    let c = Checkpoint::load(&ckpt(&out, 30)).unwrap();
    let tasks: Vec<serde_json::Value> = serde_json::from_slice(c.blob("tasks").expect("env states")).unwrap();
    assert_eq!(tasks.len(), 4, "env states of all 4 envs");
    // 64 env steps per update with both env actors, 32 with one.
    let steps = c.counters.env_steps;
    assert!(steps < 30 * 64 && steps >= 30 * 32 && steps % 32 == 0, "env steps {steps}");
    // The run resumes (one host, all envs) from that checkpoint.
    let cfg = d.join("tiny.toml");
    let o = colonav(&["train", cfg.to_str().unwrap(), "--quiet", "--out", out.to_str().unwrap(), "--max-updates", "31", "--resume", "latest"]);
    assert!(o.status.success(), "resume: {}", stderr(&o));
}

/// `on_host_loss = "continue"`, then a new rollout host: it takes over the
/// lost env actor from its parked states at the next open rollout, and the
/// updates after that train on all four envs again.
#[test]
fn with_on_host_loss_continue_a_new_host_takes_over_the_lost_env_actors() {
    let d = scratch("cluster-continue-rejoin");
    let (learner, _, out, llog, listen) =
        split_run_losing_a_host(&d, "continue", "400", "2", &["1"], &["--set", "runtime.cluster.on_host_loss=\"continue\""]);
    await_line(&llog, "continuing with 1 of 2 env actors", Duration::from_secs(60));
    let host = spawn(&["rollout-host", "--connect", &listen, "--env-actors", "1", "--envs-per-actor", "2", "--join-timeout", "120"]);
    let text = await_line(&llog, "still unassigned", Duration::from_secs(120));
    let lo = wait(learner, "the learner", Duration::from_secs(600));
    let ho = wait(host, "the new rollout host", Duration::from_secs(60));
    let text = std::fs::read_to_string(&llog).unwrap_or(text);
    assert!(lo.status.success(), "learner: {text}");
    assert!(ho.status.success(), "new host: {}", stderr(&ho));
    let rejoin = text.lines().filter(|l| l.contains("joined: env actors 1..2")).nth(1).unwrap_or_else(|| panic!("no second join: {text}"));
    let from: u64 = rejoin.split("from rollout ").nth(1).unwrap().split(';').next().unwrap().parse().unwrap();
    assert!((2..400).contains(&from), "{rejoin}");
    assert!(!text.contains("is back"), "the taken-over env actor was reported as back: {text}");
    // Updates of both env actors count 64 env steps, those of one 32: both
    // until the loss (at update 2 or later), one until `from`, both after.
    let c = Checkpoint::load(&ckpt(&out, 400)).unwrap();
    let steps = c.counters.env_steps;
    assert!(steps % 32 == 0 && steps <= 400 * 64 && steps >= 400 * 64 - (from - 2) * 32, "env steps {steps}, back from rollout {from}");
    assert!(steps >= (400 - from) * 64, "env steps {steps}: fewer than the updates after the rejoin with both env actors");
    assert!(stderr(&ho).contains("from update"), "{}", stderr(&ho));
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
    let c = cfg.to_str().unwrap();
    let one = d.join("one-host");
    let o = colonav(&["train", c, "--quiet", "--out", one.to_str().unwrap(), "--max-updates", "30", "--set", "runtime.heartbeat_timeout_s=3"]);
    assert!(o.status.success(), "one host: {}", stderr(&o));

    let port = free_port();
    let listen = format!("tcp/127.0.0.1:{port}");
    let relay = Relay::start(port);
    let out = d.join("split");
    let (llog, hlog) = (d.join("learner.log"), d.join("host.log"));
    let learner = spawn_logged(
        &[
            "train", c, "--quiet", "--out", out.to_str().unwrap(), "--max-updates", "30", "--listen", &listen, "--local-env-actors", "1",
            "--set", "runtime.heartbeat_timeout_s=3",
        ],
        &llog,
    );
    let via = format!("tcp/127.0.0.1:{}", relay.port);
    let host = spawn_logged(&["rollout-host", "--connect", &via, "--env-actors", "1", "--envs-per-actor", "2", "--join-timeout", "120"], &hlog);
    let t0 = Instant::now();
    while !ckpt(&out, 2).is_file() {
        assert!(t0.elapsed() < Duration::from_secs(240), "no checkpoint 2: {}", std::fs::read_to_string(&llog).unwrap_or_default());
        std::thread::sleep(Duration::from_millis(20));
    }
    relay.cut();
    await_line(&llog, "rolled back to", Duration::from_secs(60));
    await_line(&hlog, "lost the learner at", Duration::from_secs(60));
    relay.heal();
    let lo = wait(learner, "the learner", Duration::from_secs(300));
    let ho = wait(host, "the rollout host", Duration::from_secs(60));
    let (ltext, htext) = (std::fs::read_to_string(&llog).unwrap(), std::fs::read_to_string(&hlog).unwrap());
    assert!(lo.status.success(), "learner: {ltext}");
    assert!(ho.status.success(), "host: {htext}");
    assert!(htext.contains("waiting up to 600 s for it to answer again (--rejoin-timeout)"), "{htext}");
    assert_eq!(ltext.matches("joined: env actors 1..2").count(), 2, "{ltext}");
    let (a, an) = comparable(&ckpt(&one, 30));
    let (b, bn) = comparable(&ckpt(&out, 30));
    assert_eq!(an, bn, "training numbers differ");
    assert!(a == b, "the run with a dropped connection differs from the one-host run's checkpoint");
}

/// A learner waiting for rollout hosts that never come stops on a second
/// Ctrl-C (the learner leaves on the supervisor's `Stop`; it used to wait for
/// fragments forever).
#[test]
fn a_learner_waiting_for_rollout_hosts_stops_on_a_second_ctrl_c() {
    let d = scratch("cluster-second-ctrl-c");
    let cfg = crate::common::write_tiny_config(&d, TINY);
    let listen = format!("tcp/127.0.0.1:{}", free_port());
    let llog = d.join("learner.log");
    let out = d.join("run");
    let learner = spawn_logged(
        &["train", cfg.to_str().unwrap(), "--quiet", "--out", out.to_str().unwrap(), "--listen", &listen, "--local-env-actors", "1"],
        &llog,
    );
    // Printed from the supervisor's loop, where signals are handled.
    await_line(&llog, "waiting for rollout hosts on", Duration::from_secs(120));
    signal(&learner, "-INT");
    await_line(&llog, "interrupt: finishing the current rollout", Duration::from_secs(30));
    signal(&learner, "-INT");
    let o = wait(learner, "the learner after a second Ctrl-C", Duration::from_secs(60));
    let text = std::fs::read_to_string(&llog).unwrap();
    assert!(o.status.success(), "{text}");
    assert!(text.contains("second interrupt: stopping now"), "{text}");
}
