//! Claims on a sweep's cells, so that several `colonav sweep` processes —
//! on one machine or on machines sharing the output directory (NFS, a synced
//! folder) — never run the same cell at the same time (issue 18, item 6).
//!
//! A claim is a file created with `O_CREAT | O_EXCL` (atomic on local file
//! systems and on NFSv3+), holding who took it. Its holder refreshes the
//! file's modification time every quarter of the stale limit (a heartbeat
//! thread); a claim not refreshed for the whole limit belongs to a process
//! or a machine that went away and is taken over: renamed aside (only one
//! renamer can succeed), checked to be the file judged stale, removed, and
//! created anew. The machines' clocks must agree to well within the limit.
//!
//! Invariant: while a `Claim` lives and its heartbeat runs, no other
//! `try_take` of the same path returns a claim. Dropping the claim removes
//! its file.

use std::io::{ErrorKind, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant, SystemTime};

use anyhow::{Context, bail};

/// A held claim: its file exists and is refreshed until the claim drops.
#[derive(Debug)]
pub struct Claim {
    path: PathBuf,
    holder: String,
    stop: Arc<AtomicBool>,
    beat: Option<JoinHandle<()>>,
}

/// Who takes a claim: host name, process id and a per-claim nonce, so two
/// claims of one process differ too.
fn holder_id() -> String {
    static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .or_else(|| std::env::var("HOSTNAME").ok())
        .map(|h| h.trim().to_owned())
        .filter(|h| !h.is_empty())
        .unwrap_or_else(|| "unknown-host".into());
    let nanos = SystemTime::now().duration_since(SystemTime::UNIX_EPOCH).map_or(0, |d| d.as_nanos());
    format!("{host}:{}:{nanos}:{}", std::process::id(), NEXT.fetch_add(1, Ordering::Relaxed))
}

/// The holder named in a claim file (its first line), or `None` if unreadable.
pub fn holder_of(path: &Path) -> Option<String> {
    std::fs::read_to_string(path).ok().map(|t| t.lines().next().unwrap_or("").to_owned())
}

impl Claim {
    /// Takes the claim at `path` if it is free or stale (not refreshed for
    /// `stale_after`); `Ok(None)` if another live holder has it.
    pub fn try_take(path: &Path, stale_after: Duration) -> anyhow::Result<Option<Claim>> {
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        }
        for _ in 0..3 {
            let holder = holder_id();
            match std::fs::OpenOptions::new().write(true).create_new(true).open(path) {
                Ok(mut f) => {
                    f.write_all(format!("{holder}\n").as_bytes()).and_then(|()| f.sync_all()).with_context(|| format!("cannot write {}", path.display()))?;
                    return Ok(Some(Claim::start(path, holder, stale_after)));
                }
                Err(e) if e.kind() == ErrorKind::AlreadyExists => {
                    if !Self::take_over_if_stale(path, stale_after)? {
                        return Ok(None);
                    }
                }
                Err(e) => return Err(e).with_context(|| format!("cannot create {}", path.display())),
            }
        }
        Ok(None)
    }

    /// Waits up to `wait` for the claim at `path` (polling every 20–100 ms).
    pub fn take_waiting(path: &Path, stale_after: Duration, wait: Duration) -> anyhow::Result<Claim> {
        let t0 = Instant::now();
        let mut pause = Duration::from_millis(20);
        loop {
            if let Some(c) = Self::try_take(path, stale_after)? {
                return Ok(c);
            }
            if t0.elapsed() > wait {
                bail!("{}: held by {} for over {:.0} s", path.display(), holder_of(path).unwrap_or_default(), wait.as_secs_f64());
            }
            std::thread::sleep(pause);
            pause = (pause * 2).min(Duration::from_millis(100));
        }
    }

    /// Removes a stale claim file at `path`; `true` if it was stale (or
    /// vanished meanwhile), so taking it may be retried.
    fn take_over_if_stale(path: &Path, stale_after: Duration) -> anyhow::Result<bool> {
        let Ok(meta) = std::fs::metadata(path) else { return Ok(true) };
        let age = meta.modified().ok().and_then(|m| SystemTime::now().duration_since(m).ok()).unwrap_or_default();
        if age <= stale_after {
            return Ok(false);
        }
        let judged = holder_of(path);
        let aside = path.with_extension(format!("stale-{}", holder_id().replace([':', '/'], "-")));
        if std::fs::rename(path, &aside).is_err() {
            return Ok(true); // another process took it over first; retry the create
        }
        if holder_of(&aside) != judged {
            // Between the judgement and the rename someone else replaced the
            // stale file with a fresh claim: put it back, leave the cell.
            let _ = std::fs::rename(&aside, path);
            return Ok(false);
        }
        eprintln!("sweep: took over the stale claim {} of {} (not refreshed for {:.0} s)", path.display(), judged.unwrap_or_default(), age.as_secs_f64());
        let _ = std::fs::remove_file(&aside);
        Ok(true)
    }

    fn start(path: &Path, holder: String, stale_after: Duration) -> Claim {
        let stop = Arc::new(AtomicBool::new(false));
        let period = (stale_after / 4).max(Duration::from_millis(50));
        let beat = {
            let (path, holder, stop) = (path.to_path_buf(), holder.clone(), stop.clone());
            std::thread::Builder::new()
                .name("sweep-claim".into())
                .spawn(move || {
                    let mut last = Instant::now();
                    while !stop.load(Ordering::Relaxed) {
                        std::thread::sleep(Duration::from_millis(20).min(period));
                        if last.elapsed() < period {
                            continue;
                        }
                        last = Instant::now();
                        if holder_of(&path).as_deref() != Some(holder.as_str()) {
                            eprintln!("sweep: lost the claim {} (taken over by {})", path.display(), holder_of(&path).unwrap_or_else(|| "nobody".into()));
                            return;
                        }
                        let touched = std::fs::OpenOptions::new().write(true).open(&path).and_then(|f| f.set_modified(SystemTime::now()));
                        if let Err(e) = touched {
                            eprintln!("sweep: cannot refresh the claim {}: {e}", path.display());
                        }
                    }
                })
                .ok()
        };
        Claim { path: path.to_path_buf(), holder, stop, beat }
    }

    /// Who holds this claim (the first line of its file).
    #[cfg(test)]
    pub fn holder(&self) -> &str {
        &self.holder
    }
}

impl Drop for Claim {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(b) = self.beat.take() {
            let _ = b.join();
        }
        // Only our own file: a claim taken over meanwhile is the new holder's.
        if holder_of(&self.path).as_deref() == Some(self.holder.as_str()) {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

/// `--shard i/N`: this process runs the cells whose index `k` (in sweep
/// order over every variant and seed of the sweep file) has `k % N == i - 1`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// 1-based index of this shard.
    pub index: usize,
    /// Number of shards.
    pub count: usize,
}

impl Shard {
    /// Whether cell `k` (0-based, sweep order) belongs to this shard.
    pub fn owns(&self, k: usize) -> bool {
        k % self.count == self.index - 1
    }
}

impl std::str::FromStr for Shard {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("`{s}`: expected i/N with 1 ≤ i ≤ N ≤ 1000 (e.g. 1/2 and 2/2 on two machines)");
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let (index, count): (usize, usize) = (i.trim().parse().map_err(|_| bad())?, n.trim().parse().map_err(|_| bad())?);
        if index == 0 || index > count || count > 1000 {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("colonav-claim-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn a_claim_excludes_others_until_dropped() {
        let d = scratch("excl");
        let p = d.join("cell/claim.lock");
        let a = Claim::try_take(&p, Duration::from_secs(600)).unwrap().expect("free: taken");
        assert_eq!(holder_of(&p).as_deref(), Some(a.holder()));
        assert!(Claim::try_take(&p, Duration::from_secs(600)).unwrap().is_none(), "held: refused");
        drop(a);
        assert!(!p.exists(), "dropping removes the file");
        let b = Claim::try_take(&p, Duration::from_secs(600)).unwrap().expect("free again");
        assert_ne!(b.holder(), "", "a holder id");
        drop(b);
        std::fs::remove_dir_all(&d).ok();
    }

    #[test]
    fn a_stale_claim_is_taken_over_and_its_old_holder_does_not_remove_the_new_one() {
        let d = scratch("stale");
        let p = d.join("claim.lock");
        std::fs::write(&p, "deadhost:1:0:0\n").unwrap();
        let old = SystemTime::now() - Duration::from_secs(3600);
        std::fs::OpenOptions::new().write(true).open(&p).unwrap().set_modified(old).unwrap();
        assert!(Claim::try_take(&p, Duration::from_secs(7200)).unwrap().is_none(), "an hour old, limit two hours: live");
        let c = Claim::try_take(&p, Duration::from_secs(60)).unwrap().expect("an hour without refresh: stale");
        assert_eq!(holder_of(&p).as_deref(), Some(c.holder()));
        assert_eq!(std::fs::read_dir(&d).unwrap().count(), 1, "nothing left aside");
        // A claim whose file was taken over meanwhile leaves the new file alone.
        std::fs::write(&p, "otherhost:2:0:0\n").unwrap();
        drop(c);
        assert_eq!(holder_of(&p).as_deref(), Some("otherhost:2:0:0"));
        std::fs::remove_dir_all(&d).ok();
    }

    #[test]
    fn the_heartbeat_keeps_a_live_claim_from_going_stale() {
        let d = scratch("beat");
        let p = d.join("claim.lock");
        let limit = Duration::from_secs(2);
        let c = Claim::try_take(&p, limit).unwrap().unwrap();
        std::thread::sleep(Duration::from_secs(3));
        assert!(Claim::try_take(&p, limit).unwrap().is_none(), "refreshed every 0.5 s: never older than 2 s");
        drop(c);
        std::fs::remove_dir_all(&d).ok();
    }

    #[test]
    fn racing_takers_get_one_claim() {
        let d = scratch("race");
        let p = d.join("claim.lock");
        let won = std::sync::atomic::AtomicUsize::new(0);
        let barrier = std::sync::Barrier::new(8);
        std::thread::scope(|s| {
            for _ in 0..8 {
                s.spawn(|| {
                    barrier.wait();
                    if let Some(c) = Claim::try_take(&p, Duration::from_secs(600)).unwrap() {
                        won.fetch_add(1, Ordering::SeqCst);
                        std::thread::sleep(Duration::from_millis(200));
                        drop(c);
                    }
                });
            }
        });
        assert_eq!(won.load(Ordering::SeqCst), 1);
        std::fs::remove_dir_all(&d).ok();
    }

    #[test]
    fn shards_partition_the_cells_and_bad_specs_say_what_is_expected() {
        let shards: Vec<Shard> = ["1/3", "2/3", "3/3"].iter().map(|s| s.parse().unwrap()).collect();
        for k in 0..10 {
            assert_eq!(shards.iter().filter(|s| s.owns(k)).count(), 1, "cell {k} has one owner");
        }
        assert!(shards[0].owns(0) && shards[1].owns(1) && shards[2].owns(2) && shards[0].owns(3));
        for bad in ["0/2", "3/2", "2", "a/b", "1/0", "", "1/2000"] {
            let e = bad.parse::<Shard>().unwrap_err();
            assert!(e.contains("expected i/N"), "{bad}: {e}");
        }
    }
}
