//! A run split over hosts as processes on this machine, for the cluster
//! tests: a learner (`colonav train CONFIG --listen tcp/127.0.0.1:PORT
//! --local-env-actors 1`) and rollout hosts (`colonav rollout-host
//! --connect …`), each its own process tree with its own iceoryx2 services
//! (the prefix is per process), joined over Zenoh on 127.0.0.1. Every
//! process writes its stdout and stderr to a log file the test reads while
//! it runs.

use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, ExitStatus, Output, Stdio};
use std::time::{Duration, Instant};

use super::colonav_cmd;

/// A TCP port on 127.0.0.1 that was free a moment ago (tests run in parallel:
/// the OS hands each its own).
pub fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// `colonav args…` with stdout and stderr piped (read at the end with [`wait`]).
pub fn spawn(args: &[&str]) -> Child {
    colonav_cmd(args).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().expect("start colonav")
}

/// `colonav args…` whose stdout and stderr go to `log` (readable while it runs).
pub fn spawn_logged(args: &[&str], log: &Path) -> Child {
    let f = std::fs::File::create(log).unwrap();
    let g = f.try_clone().unwrap();
    colonav_cmd(args).stdout(Stdio::from(g)).stderr(Stdio::from(f)).spawn().expect("start colonav")
}

/// Waits for `child` (started by [`spawn`]) up to `limit`; kills it (and fails) past that.
pub fn wait(mut child: Child, what: &str, limit: Duration) -> Output {
    let t0 = Instant::now();
    loop {
        if child.try_wait().unwrap().is_some() {
            return child.wait_with_output().unwrap();
        }
        if t0.elapsed() > limit {
            let _ = child.kill();
            let o = child.wait_with_output().unwrap();
            panic!("{what} did not finish within {limit:?}: {}", super::stderr(&o));
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// Waits for `child` (started by [`spawn_logged`] with `log`) up to `limit`;
/// kills it (and fails, showing the log) past that. Its exit status and log.
pub fn wait_logged(mut child: Child, log: &Path, what: &str, limit: Duration) -> (ExitStatus, String) {
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if t0.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            panic!("{what} did not finish within {limit:?}: {}", std::fs::read_to_string(log).unwrap_or_default());
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    (status, std::fs::read_to_string(log).unwrap_or_default())
}

/// Waits until `log` contains `needle`; fails after `limit` with the log. The log's text.
pub fn await_line(log: &Path, needle: &str, limit: Duration) -> String {
    let t0 = Instant::now();
    loop {
        let text = std::fs::read_to_string(log).unwrap_or_default();
        if text.contains(needle) {
            return text;
        }
        assert!(t0.elapsed() < limit, "no `{needle}` within {limit:?}: {text}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// `kill SIG pid`.
pub fn signal(child: &Child, sig: &str) {
    let ok = std::process::Command::new("kill").args([sig, &child.id().to_string()]).status().unwrap().success();
    assert!(ok, "kill {sig}");
}

/// The checkpoint of update `updates` in the run directory `out`.
pub fn ckpt(out: &Path, updates: u64) -> PathBuf {
    out.join(format!("checkpoints/ckpt-{updates:010}.cnav"))
}

/// A child that ended: its exit status and everything it wrote.
#[derive(Debug)]
pub struct Ended {
    pub status: ExitStatus,
    pub log: String,
}

/// A learner listening on 127.0.0.1 and the rollout hosts started for it.
pub struct Split {
    /// The learner process (`None` once waited for).
    pub learner: Option<Child>,
    /// The learner's log (of its latest start).
    pub llog: PathBuf,
    /// Rollout host processes in start order (`None` once waited for or killed) and their logs.
    pub hosts: Vec<(Option<Child>, PathBuf)>,
    /// The run directory.
    pub out: PathBuf,
    /// The learner's `--listen` (and the hosts' `--connect`).
    pub listen: String,
    dir: PathBuf,
    tag: String,
    cfg: PathBuf,
    starts: u32,
}

impl Split {
    /// Starts `colonav train cfg --quiet --out dir/tag --listen tcp/127.0.0.1:<free port>
    /// --local-env-actors 1 learner_args…`, logging to `dir/tag-learner.log`.
    pub fn learner(dir: &Path, tag: &str, cfg: &Path, learner_args: &[&str]) -> Self {
        let mut s = Self {
            learner: None,
            llog: PathBuf::new(),
            hosts: Vec::new(),
            out: dir.join(tag),
            listen: format!("tcp/127.0.0.1:{}", free_port()),
            dir: dir.to_path_buf(),
            tag: tag.to_string(),
            cfg: cfg.to_path_buf(),
            starts: 0,
        };
        s.start_learner(learner_args);
        s
    }

    /// Starts the learner again on the same endpoint and run directory (the
    /// previous one must have ended), e.g. with `--resume latest`; its log
    /// is `dir/tag-learner<N>.log` for the N-th start.
    pub fn start_learner(&mut self, learner_args: &[&str]) {
        assert!(self.learner.is_none(), "the learner still runs");
        self.starts += 1;
        let suffix = if self.starts == 1 { String::new() } else { self.starts.to_string() };
        self.llog = self.dir.join(format!("{}-learner{suffix}.log", self.tag));
        let (cfg, out) = (self.cfg.to_str().unwrap().to_string(), self.out.to_str().unwrap().to_string());
        let mut args = vec!["train", &cfg, "--quiet", "--out", &out, "--listen", &self.listen, "--local-env-actors", "1"];
        args.extend_from_slice(learner_args);
        self.learner = Some(spawn_logged(&args, &self.llog));
    }

    /// Starts a rollout host `colonav rollout-host --connect <listen>
    /// --join-timeout 120 host_args…` (logging to `dir/tag-host<i>.log`); its index.
    pub fn host(&mut self, host_args: &[&str]) -> usize {
        let listen = self.listen.clone();
        self.host_via(&listen, host_args)
    }

    /// [`Split::host`] connecting to `connect` instead of the learner's endpoint (a relay).
    pub fn host_via(&mut self, connect: &str, host_args: &[&str]) -> usize {
        let i = self.hosts.len();
        let log = self.dir.join(format!("{}-host{i}.log", self.tag));
        let mut args = vec!["rollout-host", "--connect", connect, "--join-timeout", "120"];
        args.extend_from_slice(host_args);
        self.hosts.push((Some(spawn_logged(&args, &log)), log));
        i
    }

    /// The learner's log so far.
    pub fn learner_log(&self) -> String {
        std::fs::read_to_string(&self.llog).unwrap_or_default()
    }

    /// Host `i`'s log so far.
    pub fn host_log(&self, i: usize) -> String {
        std::fs::read_to_string(&self.hosts[i].1).unwrap_or_default()
    }

    /// Waits until the learner's log contains `needle` (120 s at most); the
    /// log. Past that it fails with the learner's and every host's log.
    pub fn await_learner(&self, needle: &str) -> String {
        let t0 = Instant::now();
        loop {
            let text = self.learner_log();
            if text.contains(needle) {
                return text;
            }
            if t0.elapsed() > Duration::from_secs(120) {
                let hosts: String = (0..self.hosts.len()).map(|i| format!("\n--- host {i} ---\n{}", self.host_log(i))).collect();
                panic!("no `{needle}` in the learner's log within 120 s:\n{text}{hosts}");
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// Waits until host `i`'s log contains `needle` (120 s at most); the log.
    pub fn await_host(&self, i: usize, needle: &str) -> String {
        await_line(&self.hosts[i].1, needle, Duration::from_secs(120))
    }

    /// Waits until the run wrote the checkpoint of update `updates` (240 s at most).
    pub fn await_checkpoint(&self, updates: u64) {
        let t0 = Instant::now();
        while !ckpt(&self.out, updates).is_file() {
            assert!(t0.elapsed() < Duration::from_secs(240), "no checkpoint {updates}: {}", self.learner_log());
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Sends `sig` to the learner.
    pub fn signal_learner(&self, sig: &str) {
        signal(self.learner.as_ref().expect("the learner runs"), sig);
    }

    /// `kill -9` of host `i`, and waits for it.
    pub fn kill_host(&mut self, i: usize) {
        let mut c = self.hosts[i].0.take().expect("host runs");
        signal(&c, "-9");
        let _ = c.wait();
    }

    /// Whether host `i` still runs.
    pub fn host_runs(&mut self, i: usize) -> bool {
        self.hosts[i].0.as_mut().is_some_and(|c| c.try_wait().unwrap().is_none())
    }

    /// Waits for the learner up to `limit`.
    pub fn wait_learner(&mut self, limit: Duration) -> Ended {
        let c = self.learner.take().expect("the learner runs");
        let (status, log) = wait_logged(c, &self.llog, "the learner", limit);
        Ended { status, log }
    }

    /// Waits for host `i` up to `limit`.
    pub fn wait_host(&mut self, i: usize, limit: Duration) -> Ended {
        let c = self.hosts[i].0.take().expect("host runs");
        let (status, log) = wait_logged(c, &self.hosts[i].1, &format!("rollout host {i}"), limit);
        Ended { status, log }
    }

    /// Waits for the learner (300 s at most), then for every host still
    /// running (60 s each), and asserts they all exited with status 0. The
    /// learner's log and the logs of the hosts waited for (by index).
    pub fn finish(&mut self) -> (String, Vec<(usize, String)>) {
        let l = self.wait_learner(Duration::from_secs(300));
        assert!(l.status.success(), "learner ({}): {}", l.status, l.log);
        let mut hosts = Vec::new();
        for i in 0..self.hosts.len() {
            if self.hosts[i].0.is_some() {
                let h = self.wait_host(i, Duration::from_secs(60));
                assert!(h.status.success(), "rollout host {i} ({}): {}", h.status, h.log);
                hosts.push((i, h.log));
            }
        }
        (l.log, hosts)
    }
}

impl Drop for Split {
    /// A failed test leaves no process behind.
    fn drop(&mut self) {
        for c in self.learner.iter_mut().chain(self.hosts.iter_mut().filter_map(|(c, _)| c.as_mut())) {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}
