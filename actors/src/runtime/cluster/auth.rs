//! Zenoh user/password authentication of rollout hosts (issue 18 item 4).
//!
//! A credentials file holds `user:password` lines (Zenoh's user/password
//! dictionary format: one entry a line, surrounding spaces trimmed, no
//! comments). The learner (`runtime.cluster.credentials` / `--credentials`)
//! accepts a Zenoh session only from a peer that proves it knows the password
//! of one of its entries (Zenoh's `transport.auth.usrpwd.dictionary_file`: an
//! HMAC of the password over a nonce, so the password never crosses the
//! wire); a rollout host's file (`--credentials`) holds exactly one entry, its
//! `user` and `password`. A peer without them never gets a session, so
//! nothing it sends reaches the learner's gateway.
//!
//! Passwords are only ever read from the file: never a flag, never in the
//! resolved config, a checkpoint or a message. Zenoh refuses a session
//! silently (a debug trace), so [`refusal_watch`] counts those traces for the
//! learner's log; a host whose session never comes up says that wrong
//! credentials are the likely cause.

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};

/// One `user:password` entry.
#[derive(Clone, PartialEq, Eq)]
pub struct Entry {
    /// The user name.
    pub user: String,
    password: String,
}

impl std::fmt::Debug for Entry {
    /// Never shows the password.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Entry {{ user: {:?}, password: *** }}", self.user)
    }
}

/// What a Zenoh session of the cluster authenticates with.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Auth {
    /// No authentication (no credentials file given).
    None,
    /// The learner: accept peers that know one of these entries (the file, absolute).
    Accept {
        /// The dictionary file Zenoh reads (checked here first).
        dictionary: PathBuf,
        /// How many entries it holds.
        entries: usize,
    },
    /// A rollout host: open sessions with this entry.
    Open(Entry),
}

impl Auth {
    /// Whether any authentication is configured.
    pub fn is_on(&self) -> bool {
        !matches!(self, Auth::None)
    }
}

/// Parses a credentials file's text; errors name the line. Mirrors Zenoh's
/// own parser (which reads the learner's file again), so whatever passes
/// here is what Zenoh accepts.
pub fn parse(text: &str) -> Result<Vec<Entry>, String> {
    let mut out = Vec::new();
    for (i, l) in text.lines().enumerate() {
        let line = l.trim();
        if line.is_empty() {
            continue;
        }
        let Some((user, password)) = line.split_once(':') else {
            return Err(format!("line {}: expected `user:password`", i + 1));
        };
        let (user, password) = (user.trim(), password.trim());
        if user.is_empty() {
            return Err(format!("line {}: the user name before `:` is empty", i + 1));
        }
        if password.is_empty() {
            return Err(format!("line {}: the password after `:` is empty", i + 1));
        }
        out.push(Entry { user: user.to_string(), password: password.to_string() });
    }
    if out.is_empty() {
        return Err("holds no `user:password` line".into());
    }
    Ok(out)
}

fn read(path: &Path, field: &str) -> anyhow::Result<Vec<Entry>> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| anyhow::anyhow!("{}: cannot read the credentials file ({field}): {e}", path.display()))?;
    let entries = parse(&text).map_err(|m| anyhow::anyhow!("{}: {m} ({field})", path.display()))?;
    warn_if_readable_by_others(path, field);
    Ok(entries)
}

#[cfg(unix)]
fn warn_if_readable_by_others(path: &Path, field: &str) {
    use std::os::unix::fs::PermissionsExt;
    if let Ok(m) = std::fs::metadata(path) {
        if m.permissions().mode() & 0o077 != 0 {
            eprintln!("warning: {} ({field}) is readable by other users; `chmod 600` it", path.display());
        }
    }
}

#[cfg(not(unix))]
fn warn_if_readable_by_others(_: &Path, _: &str) {}

/// The learner's side: every entry of `path` may join. `field` names the
/// setting (`runtime.cluster.credentials` or `--credentials`) in errors.
pub fn accept(path: &Path, field: &str) -> anyhow::Result<Auth> {
    let entries = read(path, field)?.len();
    let dictionary = std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf());
    Ok(Auth::Accept { dictionary, entries })
}

/// A rollout host's side: the one entry of `path`.
pub fn open(path: &Path, field: &str) -> anyhow::Result<Auth> {
    let mut entries = read(path, field)?;
    if entries.len() != 1 {
        anyhow::bail!(
            "{}: holds {} `user:password` lines; a rollout host's credentials file holds one ({field})",
            path.display(),
            entries.len()
        );
    }
    Ok(Auth::Open(entries.remove(0)))
}

/// Zenoh config entries (key, JSON5 value) for `auth`.
pub fn zenoh_settings(auth: &Auth) -> Vec<(&'static str, String)> {
    let json = |s: &str| serde_json::to_string(s).expect("a string serialises");
    match auth {
        Auth::None => Vec::new(),
        Auth::Accept { dictionary, .. } => vec![("transport/auth/usrpwd/dictionary_file", json(&dictionary.to_string_lossy()))],
        Auth::Open(e) => vec![("transport/auth/usrpwd/user", json(&e.user)), ("transport/auth/usrpwd/password", json(&e.password))],
    }
}

/// Sessions Zenoh refused in this process because a peer's user/password
/// did not check out (or it sent none), and the last reason Zenoh gave.
#[derive(Debug, Default)]
pub struct Refusals {
    /// Refused session attempts so far.
    pub count: AtomicU64,
    /// Zenoh's reason for the last one.
    pub last: Mutex<String>,
}

static REFUSALS: Refusals = Refusals { count: AtomicU64::new(0), last: Mutex::new(String::new()) };

/// Installs (once per process) a `tracing` subscriber that sees only Zenoh's
/// session-establishment traces and counts the user/password refusals among
/// them; returns the counters. If another subscriber is installed already,
/// refusals are not counted (the counters stay 0).
pub fn refusal_watch() -> &'static Refusals {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let _ = tracing::subscriber::set_global_default(RefusalSubscriber);
    });
    &REFUSALS
}

/// Target of Zenoh's traces of a failed accept handshake (its own
/// user/password module also traces its configuration, which is no refusal).
const ACCEPT: &str = "zenoh_transport::unicast::establishment::accept";

struct RefusalSubscriber;

struct Message(String);

impl tracing::field::Visit for Message {
    fn record_debug(&mut self, field: &tracing::field::Field, value: &dyn std::fmt::Debug) {
        if field.name() == "message" {
            self.0 = format!("{value:?}");
        }
    }
}

impl tracing::Subscriber for RefusalSubscriber {
    fn enabled(&self, m: &tracing::Metadata<'_>) -> bool {
        m.is_event() && m.target() == ACCEPT && *m.level() <= tracing::Level::DEBUG
    }

    fn new_span(&self, _: &tracing::span::Attributes<'_>) -> tracing::span::Id {
        tracing::span::Id::from_u64(1)
    }

    fn record(&self, _: &tracing::span::Id, _: &tracing::span::Record<'_>) {}

    fn record_follows_from(&self, _: &tracing::span::Id, _: &tracing::span::Id) {}

    fn event(&self, event: &tracing::Event<'_>) {
        let mut msg = Message(String::new());
        event.record(&mut msg);
        if event.metadata().target() == ACCEPT && msg.0.contains("UsrPwd") {
            REFUSALS.count.fetch_add(1, Ordering::SeqCst);
            let reason = if msg.0.contains("Invalid password") {
                "wrong password".to_string()
            } else if msg.0.contains("Invalid user") {
                "unknown user".to_string()
            } else if msg.0.contains("Expected extension") {
                "no user/password sent".to_string()
            } else {
                msg.0.split(" - ").nth(1).unwrap_or(&msg.0).trim().to_string()
            };
            *REFUSALS.last.lock().expect("refusals lock") = reason;
        }
    }

    fn enter(&self, _: &tracing::span::Id) {}

    fn exit(&self, _: &tracing::span::Id) {}
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn credentials_files_parse_like_zenohs_dictionary_and_errors_name_the_line() {
        let e = parse("  alice : s3cr:et \n\nbob:pw\n").unwrap();
        assert_eq!(e.len(), 2);
        assert_eq!((e[0].user.as_str(), e[0].password.as_str()), ("alice", "s3cr:et"));
        assert!(!format!("{:?}", e[0]).contains("s3cr"), "Debug shows no password");
        for (text, needle) in [
            ("alice\n", "line 1: expected `user:password`"),
            ("a:b\n:pw\n", "line 2: the user name"),
            ("a:  \n", "line 1: the password"),
            ("\n  \n", "no `user:password` line"),
        ] {
            assert!(parse(text).unwrap_err().contains(needle), "{text:?}");
        }
    }

    #[test]
    fn a_host_file_holds_one_entry_and_errors_name_the_file_and_field() {
        let dir = std::env::temp_dir().join(format!("colonav-auth-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let two = dir.join("two");
        std::fs::write(&two, "a:b\nc:d\n").unwrap();
        let e = open(&two, "--credentials").unwrap_err().to_string();
        assert!(e.contains("two") && e.contains("holds 2") && e.contains("--credentials"), "{e}");
        assert!(matches!(accept(&two, "x").unwrap(), Auth::Accept { entries: 2, .. }));
        let missing = dir.join("missing");
        let e = accept(&missing, "runtime.cluster.credentials").unwrap_err().to_string();
        assert!(e.contains("missing") && e.contains("cannot read") && e.contains("runtime.cluster.credentials"), "{e}");
        let one = dir.join("one");
        std::fs::write(&one, "u:p\n").unwrap();
        let Auth::Open(entry) = open(&one, "--credentials").unwrap() else { panic!() };
        assert_eq!(zenoh_settings(&Auth::Open(entry))[1], ("transport/auth/usrpwd/password", "\"p\"".to_string()));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
