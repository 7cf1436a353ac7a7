//! Versioned, checksummed, atomically written training state.
//!
//! A checkpoint holds everything needed to continue a run bitwise: the learner's
//! weights, Adam moments and step count, normaliser statistics, adaptive learning
//! rate and shuffle RNG ([`LearnerState`]), any further named RNG streams of the
//! trainer (action sampling, env resets, …), named state blobs (every env
//! mid-episode), the step/episode counters, the policy
//! version (= PPO updates) and the experiment config's TOML text with its hash.
//!
//! # File format (version [`FORMAT_VERSION`])
//!
//! ```text
//! offset  size  field
//!      0     8  magic  b"CNAVCKPT"
//!      8     4  format version, u32 LE
//!     12     4  reserved, 0
//!     16     8  payload length L, u64 LE
//!     24     8  FNV-1a-64 of the payload, u64 LE
//!     32     L  payload: little-endian fields in the order of `Checkpoint::encode`
//!               (lengths as u64, floats as raw IEEE-754 bits)
//! ```
//!
//! Files are written to a temporary name in the same directory, fsynced and
//! renamed, so a crash leaves either the old or the new file, never a torn one.
//! Loading checks magic, version, length, checksum and (with
//! [`Checkpoint::load_compatible`]) the network shape, and only reads: a failed
//! load changes nothing on disk or in memory.

#![warn(missing_docs)]

use std::fmt;
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use crate::ppo::codec::{DecodeError, Fnv1a64, Reader, Writer, fnv1a64};
use crate::ppo::{Adam, LearnerState, NetShape, RngState, RunningMeanStd};

/// First 8 bytes of every checkpoint file.
pub const MAGIC: [u8; 8] = *b"CNAVCKPT";
/// The format version this build writes and reads.
pub const FORMAT_VERSION: u32 = 1;
/// Header size in bytes (magic, version, reserved, length, checksum).
pub const HEADER_LEN: usize = 32;
/// File extension of checkpoints written by [`CheckpointDir`].
pub const EXTENSION: &str = "cnav";

/// Why a checkpoint cannot be written, found or used; every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// Reading, writing, renaming or listing failed.
    #[error("{}: cannot {op}: {source}", path.display())]
    Io {
        /// The file or directory concerned.
        path: PathBuf,
        /// What was attempted.
        op: &'static str,
        /// The OS error.
        source: std::io::Error,
    },
    /// The file does not start with [`MAGIC`].
    #[error("{}: not a colonav checkpoint (bad magic bytes)", path.display())]
    NotACheckpoint {
        /// The file.
        path: PathBuf,
    },
    /// Written by a different format version.
    #[error("{}: checkpoint format version {found}, this build reads version {supported}", path.display())]
    UnsupportedVersion {
        /// The file.
        path: PathBuf,
        /// Version in the header.
        found: u32,
        /// [`FORMAT_VERSION`].
        supported: u32,
    },
    /// The file is shorter or longer than its header says.
    #[error("{}: checkpoint is truncated or padded: header says {expected} bytes, file has {found}", path.display())]
    Length {
        /// The file.
        path: PathBuf,
        /// `HEADER_LEN + payload length`.
        expected: u64,
        /// Actual file size.
        found: u64,
    },
    /// The payload does not match its checksum (corruption).
    #[error("{}: checkpoint is corrupt: checksum {computed:#018x} != stored {stored:#018x}", path.display())]
    Checksum {
        /// The file.
        path: PathBuf,
        /// Checksum in the header.
        stored: u64,
        /// Checksum of the payload read.
        computed: u64,
    },
    /// The payload passed the checksum but does not decode (a writer bug or a forged file).
    #[error("{}: malformed checkpoint payload: {reason}", path.display())]
    Malformed {
        /// The file.
        path: PathBuf,
        /// What did not decode.
        reason: String,
    },
    /// The checkpoint's network does not match the one configured.
    #[error("{}: checkpoint is incompatible with the config: `{field}` is {checkpoint} in the checkpoint but {expected} in the config", path.display())]
    Incompatible {
        /// The file.
        path: PathBuf,
        /// The mismatching quantity, e.g. `ppo.hidden`, `obs_dim`.
        field: String,
        /// Value stored in the checkpoint.
        checkpoint: String,
        /// Value the current config implies.
        expected: String,
    },
    /// `latest`/`best` was requested but the directory holds none.
    #[error("{}: no {what} checkpoint in this directory", dir.display())]
    NoCheckpoint {
        /// The checkpoint directory.
        dir: PathBuf,
        /// `latest` or `best`.
        what: &'static str,
    },
}

/// Run counters that are not part of the learner.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Counters {
    /// Environment transitions collected.
    pub env_steps: u64,
    /// Episodes finished.
    pub episodes: u64,
}

/// The complete state of a training run at an update boundary.
#[derive(Debug, Clone, PartialEq)]
pub struct Checkpoint {
    /// The resolved experiment config as TOML text.
    pub config_toml: String,
    /// Step and episode counters.
    pub counters: Counters,
    /// Learner: weights, Adam, normalisers, lr, shuffle RNG, updates (= policy version).
    pub learner: LearnerState,
    /// Further named RNG streams of the trainer, e.g. `("actions", …)`.
    pub rngs: Vec<(String, RngState)>,
    /// Named opaque state blobs of the trainer, e.g. `("tasks", …)`: every
    /// env mid-episode, so a resumed run continues bitwise.
    pub blobs: Vec<(String, Vec<u8>)>,
}

impl Checkpoint {
    /// FNV-1a-64 of the config text.
    pub fn config_hash(&self) -> u64 {
        fnv1a64(self.config_toml.as_bytes())
    }

    /// Policy version = PPO updates done.
    pub fn policy_version(&self) -> u64 {
        self.learner.updates
    }

    /// The named RNG stream, if stored.
    pub fn rng(&self, name: &str) -> Option<RngState> {
        self.rngs.iter().find(|(n, _)| n == name).map(|(_, s)| *s)
    }

    /// The named state blob, if stored.
    pub fn blob(&self, name: &str) -> Option<&[u8]> {
        self.blobs.iter().find(|(n, _)| n == name).map(|(_, b)| b.as_slice())
    }

    /// The complete file image: header + payload.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut w = Writer::default();
        self.encode(&mut w);
        let payload = w.buf;
        let mut out = Vec::with_capacity(HEADER_LEN + payload.len());
        out.extend_from_slice(&MAGIC);
        out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        out.extend_from_slice(&0u32.to_le_bytes());
        out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
        out.extend_from_slice(&fnv1a64(&payload).to_le_bytes());
        out.extend_from_slice(&payload);
        out
    }

    fn encode(&self, w: &mut Writer) {
        w.str(&self.config_toml);
        w.u64(self.config_hash());
        w.u64(self.counters.env_steps);
        w.u64(self.counters.episodes);
        let l = &self.learner;
        crate::ppo::codec::encode_shape(&l.shape, w);
        w.f32s(&l.params);
        w.f32s(&l.adam.m);
        w.f32s(&l.adam.v);
        w.u64(l.adam.step);
        crate::ppo::codec::encode_rms(&l.obs_rms, w);
        crate::ppo::codec::encode_rms(&l.value_rms, w);
        w.f32(l.lr);
        encode_rng(&l.rng, w);
        w.u64(l.updates);
        w.u64(self.rngs.len() as u64);
        for (name, s) in &self.rngs {
            w.str(name);
            encode_rng(s, w);
        }
        w.u64(self.blobs.len() as u64);
        for (name, b) in &self.blobs {
            w.str(name);
            w.bytes(b);
        }
    }

    fn decode(r: &mut Reader<'_>) -> Result<Self, DecodeError> {
        let config_toml = r.string("config_toml")?;
        let stored_hash = r.u64("config_hash")?;
        if stored_hash != fnv1a64(config_toml.as_bytes()) {
            return Err(DecodeError("config hash does not match the config text".into()));
        }
        let counters = Counters { env_steps: r.u64("env_steps")?, episodes: r.u64("episodes")? };
        let shape = crate::ppo::codec::decode_shape(r)?;
        let params = r.f32s("params")?;
        let m = r.f32s("adam.m")?;
        let v = r.f32s("adam.v")?;
        let step = r.u64("adam.step")?;
        let obs_rms: RunningMeanStd = crate::ppo::codec::decode_rms(r, "obs_rms")?;
        let value_rms = crate::ppo::codec::decode_rms(r, "value_rms")?;
        let lr = r.f32("lr")?;
        let rng = decode_rng(r)?;
        let updates = r.u64("updates")?;
        let n_rngs = r.u64("rng count")?;
        // Every stream takes ≥ 8 bytes (its name's length): a count the rest of
        // the file cannot hold is refused before anything is allocated for it.
        if n_rngs > 1 << 16 || n_rngs.saturating_mul(8) > r.remaining() as u64 {
            return Err(DecodeError(format!("{n_rngs} rng streams in {} bytes", r.remaining())));
        }
        let mut rngs = Vec::with_capacity(n_rngs as usize);
        for _ in 0..n_rngs {
            rngs.push((r.string("rng name")?, decode_rng(r)?));
        }
        let n_blobs = r.u64("blob count")?;
        // Every blob takes ≥ 16 bytes (name and payload lengths).
        if n_blobs > 1 << 16 || n_blobs.saturating_mul(16) > r.remaining() as u64 {
            return Err(DecodeError(format!("{n_blobs} state blobs in {} bytes", r.remaining())));
        }
        let mut blobs = Vec::with_capacity(n_blobs as usize);
        for _ in 0..n_blobs {
            blobs.push((r.string("blob name")?, r.bytes("blob")?.to_vec()));
        }
        let n = shape.num_params();
        for (what, len) in [("params", params.len()), ("adam.m", m.len()), ("adam.v", v.len())] {
            if len != n {
                return Err(DecodeError(format!("{what} has {len} values, the network has {n} parameters")));
            }
        }
        if obs_rms.dim() != shape.obs_dim || value_rms.dim() != 1 {
            return Err(DecodeError("normaliser dimensions do not match the network".into()));
        }
        if r.remaining() != 0 {
            return Err(DecodeError(format!("{} unread bytes after the last field", r.remaining())));
        }
        let learner =
            LearnerState { shape, params, adam: Adam { m, v, step }, obs_rms, value_rms, lr, rng, updates };
        Ok(Self { config_toml, counters, learner, rngs, blobs })
    }

    /// Decodes a file image; `path` is only used in errors.
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Self, CheckpointError> {
        let payload = check_header(bytes, path)?;
        let mut r = Reader::new(payload);
        Self::decode(&mut r).map_err(|e| CheckpointError::Malformed { path: path.to_path_buf(), reason: e.0 })
    }

    /// Writes the checkpoint to `path` atomically (temporary file, fsync, rename).
    pub fn save(&self, path: &Path) -> Result<(), CheckpointError> {
        write_atomic(path, &self.to_bytes())
    }

    /// Reads and validates a checkpoint (magic, version, length, checksum, payload).
    pub fn load(path: &Path) -> Result<Self, CheckpointError> {
        let bytes = fs::read(path).map_err(|source| CheckpointError::Io { path: path.to_path_buf(), op: "read checkpoint", source })?;
        Self::from_bytes(&bytes, path)
    }

    /// [`Checkpoint::load`], then [`Checkpoint::check_compatible`] with `expected`.
    pub fn load_compatible(path: &Path, expected: &NetShape) -> Result<Self, CheckpointError> {
        let c = Self::load(path)?;
        c.check_compatible(path, expected)?;
        Ok(c)
    }

    /// Checks that the stored network equals `expected` (observation/action dims,
    /// hidden widths, activation, D2RL), naming the first difference.
    pub fn check_compatible(&self, path: &Path, expected: &NetShape) -> Result<(), CheckpointError> {
        let s = &self.learner.shape;
        let diff = |field: &str, c: String, e: String| {
            Err(CheckpointError::Incompatible { path: path.to_path_buf(), field: field.into(), checkpoint: c, expected: e })
        };
        if s.obs_dim != expected.obs_dim {
            return diff("obs_dim", s.obs_dim.to_string(), expected.obs_dim.to_string());
        }
        if s.act_dim != expected.act_dim {
            return diff("act_dim", s.act_dim.to_string(), expected.act_dim.to_string());
        }
        if s.hidden != expected.hidden {
            return diff("ppo.hidden", format!("{:?}", s.hidden), format!("{:?}", expected.hidden));
        }
        if s.activation != expected.activation {
            return diff("ppo.activation", s.activation.as_str().into(), expected.activation.as_str().into());
        }
        if s.d2rl != expected.d2rl {
            return diff("ppo.d2rl", s.d2rl.to_string(), expected.d2rl.to_string());
        }
        Ok(())
    }

    /// The summary [`inspect`] prints, for an in-memory checkpoint.
    pub fn summary(&self, path: &Path, file_bytes: u64) -> CheckpointSummary {
        let l = &self.learner;
        let mut weights = Fnv1a64::new();
        weights.write_f32s(&l.params);
        let mut optim = Fnv1a64::new();
        optim.write_f32s(&l.adam.m);
        optim.write_f32s(&l.adam.v);
        optim.write(&l.adam.step.to_le_bytes());
        let mut norm = Writer::default();
        crate::ppo::codec::encode_rms(&l.obs_rms, &mut norm);
        crate::ppo::codec::encode_rms(&l.value_rms, &mut norm);
        CheckpointSummary {
            path: path.to_path_buf(),
            format_version: FORMAT_VERSION,
            file_bytes,
            config_hash: self.config_hash(),
            env_steps: self.counters.env_steps,
            episodes: self.counters.episodes,
            updates: l.updates,
            policy_version: self.policy_version(),
            shape: l.shape.clone(),
            num_params: l.params.len(),
            adam_step: l.adam.step,
            lr: l.lr,
            weights_hash: weights.finish(),
            optimizer_hash: optim.finish(),
            normalizer_hash: fnv1a64(&norm.buf),
            rng_streams: self.rngs.iter().map(|(n, _)| n.clone()).collect(),
        }
    }
}

/// What `colonav inspect` shows about a checkpoint file.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckpointSummary {
    /// The file.
    pub path: PathBuf,
    /// Format version of the file.
    pub format_version: u32,
    /// File size in bytes.
    pub file_bytes: u64,
    /// FNV-1a-64 of the config text.
    pub config_hash: u64,
    /// Environment transitions collected.
    pub env_steps: u64,
    /// Episodes finished.
    pub episodes: u64,
    /// PPO updates done.
    pub updates: u64,
    /// Policy version (= updates).
    pub policy_version: u64,
    /// Network architecture.
    pub shape: NetShape,
    /// Number of parameters.
    pub num_params: usize,
    /// Adam steps taken.
    pub adam_step: u64,
    /// Learning rate at save time.
    pub lr: f32,
    /// FNV-1a-64 of the parameters' little-endian bytes.
    pub weights_hash: u64,
    /// FNV-1a-64 of Adam's `m`, `v` and step count.
    pub optimizer_hash: u64,
    /// FNV-1a-64 of the observation and return statistics.
    pub normalizer_hash: u64,
    /// Names of the stored trainer RNG streams.
    pub rng_streams: Vec<String>,
}

impl fmt::Display for CheckpointSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let s = &self.shape;
        writeln!(f, "checkpoint      {}", self.path.display())?;
        writeln!(f, "format version  {} ({} bytes)", self.format_version, self.file_bytes)?;
        writeln!(f, "config hash     {:016x}", self.config_hash)?;
        writeln!(f, "env steps       {}", self.env_steps)?;
        writeln!(f, "episodes        {}", self.episodes)?;
        writeln!(f, "updates         {} (policy version {})", self.updates, self.policy_version)?;
        writeln!(
            f,
            "network         obs {} → {:?} {}{} → act {} + value ({} params)",
            s.obs_dim,
            s.hidden,
            s.activation.as_str(),
            if s.d2rl { " D2RL" } else { "" },
            s.act_dim,
            self.num_params
        )?;
        writeln!(f, "optimizer       Adam, step {}, lr {:e}", self.adam_step, self.lr)?;
        writeln!(f, "weights hash    {:016x}", self.weights_hash)?;
        writeln!(f, "optimizer hash  {:016x}", self.optimizer_hash)?;
        writeln!(f, "normalizer hash {:016x}", self.normalizer_hash)?;
        write!(f, "rng streams     learner{}", self.rng_streams.iter().map(|n| format!(", {n}")).collect::<String>())
    }
}

/// Loads and validates `path` and summarises it (format, counters, config hash,
/// hashes of weights, optimizer state and normalisers).
pub fn inspect(path: &Path) -> Result<CheckpointSummary, CheckpointError> {
    let bytes = fs::read(path).map_err(|source| CheckpointError::Io { path: path.to_path_buf(), op: "read checkpoint", source })?;
    let c = Checkpoint::from_bytes(&bytes, path)?;
    Ok(c.summary(path, bytes.len() as u64))
}

fn encode_rng(s: &RngState, w: &mut Writer) {
    w.buf.extend_from_slice(&s.seed);
    w.u64(s.stream);
    w.u128(s.word_pos);
}

fn decode_rng(r: &mut Reader<'_>) -> Result<RngState, DecodeError> {
    let mut seed = [0u8; 32];
    for b in &mut seed {
        *b = r.u8("rng seed")?;
    }
    Ok(RngState { seed, stream: r.u64("rng stream")?, word_pos: r.u128("rng word position")? })
}

/// Validates the header of a file image and returns its payload.
fn check_header<'a>(bytes: &'a [u8], path: &Path) -> Result<&'a [u8], CheckpointError> {
    let path_buf = || path.to_path_buf();
    if bytes.len() < MAGIC.len() || bytes[..MAGIC.len()] != MAGIC {
        return Err(CheckpointError::NotACheckpoint { path: path_buf() });
    }
    if bytes.len() < HEADER_LEN {
        return Err(CheckpointError::Length { path: path_buf(), expected: HEADER_LEN as u64, found: bytes.len() as u64 });
    }
    let u32_at = |o: usize| u32::from_le_bytes(bytes[o..o + 4].try_into().expect("4 bytes"));
    let u64_at = |o: usize| u64::from_le_bytes(bytes[o..o + 8].try_into().expect("8 bytes"));
    let version = u32_at(8);
    if version != FORMAT_VERSION {
        return Err(CheckpointError::UnsupportedVersion { path: path_buf(), found: version, supported: FORMAT_VERSION });
    }
    let payload_len = u64_at(16);
    let expected = (HEADER_LEN as u64).saturating_add(payload_len);
    if expected != bytes.len() as u64 {
        return Err(CheckpointError::Length { path: path_buf(), expected, found: bytes.len() as u64 });
    }
    let payload = &bytes[HEADER_LEN..];
    let stored = u64_at(24);
    let computed = fnv1a64(payload);
    if stored != computed {
        return Err(CheckpointError::Checksum { path: path_buf(), stored, computed });
    }
    Ok(payload)
}

/// Writes `bytes` to `path` via a unique temporary file in the same directory,
/// fsync, rename, and an fsync of the directory; the temporary file is removed on error.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), CheckpointError> {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "checkpoint".into());
    let tmp = dir.join(format!(".{name}.tmp-{}-{}", std::process::id(), COUNTER.fetch_add(1, Ordering::Relaxed)));
    let io = |p: &Path, op: &'static str| {
        let p = p.to_path_buf();
        move |source| CheckpointError::Io { path: p, op, source }
    };
    // Errors name the file being written; the temporary one is an implementation detail.
    let result = (|| {
        let mut f = fs::File::create(&tmp).map_err(io(path, "create (temporary file)"))?;
        f.write_all(bytes).map_err(io(path, "write (temporary file)"))?;
        f.sync_all().map_err(io(path, "fsync (temporary file)"))?;
        drop(f);
        fs::rename(&tmp, path).map_err(io(path, "rename the temporary file onto"))
    })();
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
        return result;
    }
    // Make the rename durable; not every platform can open a directory for fsync.
    if let Ok(d) = fs::File::open(&dir) {
        let _ = d.sync_all();
    }
    Ok(())
}

/// A run's checkpoint directory: `ckpt-<updates>.cnav` files (the newest `keep_last`
/// kept) plus `best.cnav`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CheckpointDir {
    dir: PathBuf,
    keep_last: usize,
}

/// File name of the best checkpoint in a [`CheckpointDir`].
pub const BEST_NAME: &str = "best.cnav";

impl CheckpointDir {
    /// Opens (creating if needed) `dir`, keeping the newest `keep_last ≥ 1` checkpoints.
    pub fn new(dir: impl Into<PathBuf>, keep_last: usize) -> Result<Self, CheckpointError> {
        let dir = dir.into();
        fs::create_dir_all(&dir).map_err(|source| CheckpointError::Io { path: dir.clone(), op: "create checkpoint directory", source })?;
        Ok(Self { dir, keep_last: keep_last.max(1) })
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.dir
    }

    /// Path of the checkpoint after `updates` updates.
    pub fn path_for(&self, updates: u64) -> PathBuf {
        self.dir.join(format!("ckpt-{updates:010}.{EXTENSION}"))
    }

    /// Saves `ckpt` as `ckpt-<updates>.cnav` (and as `best.cnav` when `is_best`), then
    /// deletes all but the newest `keep_last` numbered checkpoints. Returns the path written.
    pub fn save(&self, ckpt: &Checkpoint, is_best: bool) -> Result<PathBuf, CheckpointError> {
        let bytes = ckpt.to_bytes();
        let path = self.path_for(ckpt.learner.updates);
        write_atomic(&path, &bytes)?;
        if is_best {
            write_atomic(&self.dir.join(BEST_NAME), &bytes)?;
        }
        let list = self.list()?;
        if list.len() > self.keep_last {
            for (_, old) in &list[..list.len() - self.keep_last] {
                fs::remove_file(old).map_err(|source| CheckpointError::Io { path: old.clone(), op: "remove old checkpoint", source })?;
            }
        }
        Ok(path)
    }

    /// Numbered checkpoints `(updates, path)`, oldest first.
    pub fn list(&self) -> Result<Vec<(u64, PathBuf)>, CheckpointError> {
        let rd = fs::read_dir(&self.dir).map_err(|source| CheckpointError::Io { path: self.dir.clone(), op: "list checkpoint directory", source })?;
        let mut out = Vec::new();
        for entry in rd {
            let entry = entry.map_err(|source| CheckpointError::Io { path: self.dir.clone(), op: "list checkpoint directory", source })?;
            let name = entry.file_name();
            let name = name.to_string_lossy();
            let n = name.strip_prefix("ckpt-").and_then(|r| r.strip_suffix(&format!(".{EXTENSION}"))).and_then(|n| n.parse::<u64>().ok());
            if let Some(n) = n {
                out.push((n, entry.path()));
            }
        }
        out.sort();
        Ok(out)
    }

    /// The newest numbered checkpoint, if any.
    pub fn latest(&self) -> Result<Option<PathBuf>, CheckpointError> {
        Ok(self.list()?.pop().map(|(_, p)| p))
    }

    /// `best.cnav`, if it exists.
    pub fn best(&self) -> Option<PathBuf> {
        let p = self.dir.join(BEST_NAME);
        p.is_file().then_some(p)
    }

    /// `"latest"` → the newest checkpoint here, `"best"` → `best.cnav`; anything else is a
    /// path: a directory resolves to its newest checkpoint, a file to itself.
    pub fn resolve(&self, reference: &str) -> Result<PathBuf, CheckpointError> {
        match reference {
            "latest" => self.latest()?.ok_or_else(|| CheckpointError::NoCheckpoint { dir: self.dir.clone(), what: "latest" }),
            "best" => self.best().ok_or_else(|| CheckpointError::NoCheckpoint { dir: self.dir.clone(), what: "best" }),
            other => {
                let p = PathBuf::from(other);
                if p.is_dir() {
                    let d = CheckpointDir { dir: p.clone(), keep_last: self.keep_last };
                    d.latest()?.ok_or(CheckpointError::NoCheckpoint { dir: p, what: "latest" })
                } else if p.is_file() {
                    Ok(p)
                } else {
                    Err(CheckpointError::Io {
                        path: p,
                        op: "find checkpoint",
                        source: std::io::Error::from(std::io::ErrorKind::NotFound),
                    })
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ppo::tests::{PointEnv, collect};
    use crate::ppo::{PpoConfig, PpoLearner, Policy};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn tmp_dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("colonav-ckpt-{name}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&d);
        fs::create_dir_all(&d).unwrap();
        d
    }

    fn small_cfg() -> PpoConfig {
        PpoConfig { hidden: vec![16, 16], horizon: 8, minibatch_size: 64, ..PpoConfig::default() }
    }

    const ENVS: usize = 16;

    /// Trainer state of the toy run: learner, policy, env and two RNG streams.
    /// Envs are reset at the start of every rollout, so RNG states capture the env.
    struct Run {
        learner: PpoLearner,
        env_rng: ChaCha8Rng,
        act_rng: ChaCha8Rng,
        steps: u64,
    }

    impl Run {
        fn new() -> Self {
            Self {
                learner: PpoLearner::new(&small_cfg(), 2, 2, ENVS, 21).unwrap(),
                env_rng: ChaCha8Rng::seed_from_u64(22),
                act_rng: ChaCha8Rng::seed_from_u64(23),
                steps: 0,
            }
        }

        fn updates(&mut self, k: usize) {
            let mut buf = self.learner.new_buffer();
            for _ in 0..k {
                let mut env = PointEnv::new(ENVS, &mut self.env_rng);
                let mut policy: Policy = self.learner.policy();
                collect(&mut policy, &mut env, &mut buf, &mut self.env_rng, &mut self.act_rng);
                self.steps += buf.batch_size() as u64;
                self.learner.update(&buf).unwrap();
            }
        }

        fn checkpoint(&self) -> Checkpoint {
            Checkpoint {
                config_toml: "[ppo]\nhidden = [16, 16]\n".into(),
                counters: Counters { env_steps: self.steps, episodes: 3 },
                learner: self.learner.state(),
                rngs: vec![
                    ("env".into(), RngState::capture(&self.env_rng)),
                    ("actions".into(), RngState::capture(&self.act_rng)),
                ],
                blobs: vec![("note".into(), b"toy".to_vec())],
            }
        }

        fn from_checkpoint(c: &Checkpoint) -> Self {
            Self {
                learner: PpoLearner::from_state(&small_cfg(), ENVS, c.learner.clone()).unwrap(),
                env_rng: c.rng("env").unwrap().restore(),
                act_rng: c.rng("actions").unwrap().restore(),
                steps: c.counters.env_steps,
            }
        }
    }

    #[test]
    fn resume_is_bitwise_identical_to_an_uninterrupted_run() {
        let k = 3;
        let mut straight = Run::new();
        straight.updates(2 * k);

        let dir = CheckpointDir::new(tmp_dir("resume"), 2).unwrap();
        let mut first = Run::new();
        first.updates(k);
        let path = dir.save(&first.checkpoint(), false).unwrap();
        drop(first);
        let loaded = Checkpoint::load_compatible(&dir.resolve("latest").unwrap(), first_shape()).unwrap();
        assert_eq!(dir.resolve("latest").unwrap(), path);
        let mut resumed = Run::from_checkpoint(&loaded);
        resumed.updates(k);

        let (a, b) = (straight.checkpoint(), resumed.checkpoint());
        let (sa, sb) = (a.summary(Path::new("a"), 0), b.summary(Path::new("b"), 0));
        assert_eq!(sa.weights_hash, sb.weights_hash);
        assert_eq!(sa.optimizer_hash, sb.optimizer_hash);
        assert_eq!(sa.normalizer_hash, sb.normalizer_hash);
        assert_eq!(a, b, "full state differs after resume");
        assert_eq!(a.to_bytes(), b.to_bytes());
        assert_eq!(b.learner.updates, 2 * k as u64);
        let _ = fs::remove_dir_all(dir.path());
    }

    fn first_shape() -> &'static NetShape {
        static SHAPE: std::sync::OnceLock<NetShape> = std::sync::OnceLock::new();
        SHAPE.get_or_init(|| NetShape::from_config(&small_cfg(), 2, 2))
    }

    #[test]
    fn damaged_or_foreign_checkpoints_fail_with_typed_errors_and_change_nothing() {
        let d = tmp_dir("damaged");
        let mut run = Run::new();
        run.updates(1);
        let ckpt = run.checkpoint();
        let good = d.join("good.cnav");
        ckpt.save(&good).unwrap();
        let bytes = fs::read(&good).unwrap();
        assert_eq!(Checkpoint::load(&good).unwrap(), ckpt);
        let before = run.learner.state();

        let write = |name: &str, b: &[u8]| {
            let p = d.join(name);
            fs::write(&p, b).unwrap();
            p
        };
        let mut flipped = bytes.clone();
        let mid = HEADER_LEN + (bytes.len() - HEADER_LEN) / 2;
        flipped[mid] ^= 0x40;
        let mut wrong_version = bytes.clone();
        wrong_version[8..12].copy_from_slice(&(FORMAT_VERSION + 1).to_le_bytes());
        let cases = [
            (write("corrupt.cnav", &flipped), "checksum"),
            (write("truncated.cnav", &bytes[..bytes.len() - 7]), "truncated"),
            (write("short.cnav", &bytes[..20]), "truncated"),
            (write("version.cnav", &wrong_version), "version"),
            (write("foreign.cnav", b"PK\x03\x04 not a checkpoint at all, just some bytes"), "magic"),
        ];
        for (p, what) in &cases {
            let on_disk = fs::read(p).unwrap();
            let err = Checkpoint::load(p).unwrap_err();
            let ok = match (what, &err) {
                (&"checksum", CheckpointError::Checksum { .. }) => true,
                (&"truncated", CheckpointError::Length { .. }) => true,
                (&"version", CheckpointError::UnsupportedVersion { found, .. }) => *found == FORMAT_VERSION + 1,
                (&"magic", CheckpointError::NotACheckpoint { .. }) => true,
                _ => false,
            };
            assert!(ok, "{what}: unexpected error {err}");
            assert!(err.to_string().contains(&p.display().to_string()), "error names the file: {err}");
            assert!(inspect(p).is_err());
            assert_eq!(fs::read(p).unwrap(), on_disk, "a failed load modified {}", p.display());
        }
        let missing = Checkpoint::load(&d.join("missing.cnav")).unwrap_err();
        assert!(matches!(missing, CheckpointError::Io { .. }), "{missing}");

        // A checkpoint of another network is refused with the field named.
        let other = NetShape { hidden: vec![128, 64], ..first_shape().clone() };
        let err = Checkpoint::load_compatible(&good, &other).unwrap_err();
        match &err {
            CheckpointError::Incompatible { field, checkpoint, expected, .. } => {
                assert_eq!(field, "ppo.hidden");
                assert_eq!(checkpoint, "[16, 16]");
                assert_eq!(expected, "[128, 64]");
            }
            e => panic!("unexpected {e}"),
        }
        let other = NetShape { obs_dim: 4, ..first_shape().clone() };
        assert!(matches!(Checkpoint::load_compatible(&good, &other), Err(CheckpointError::Incompatible { field, .. }) if field == "obs_dim"));

        // Nothing was overwritten: the good file and the in-memory learner are unchanged.
        assert_eq!(fs::read(&good).unwrap(), bytes);
        assert_eq!(run.learner.state(), before);
        let _ = fs::remove_dir_all(&d);
    }

    #[test]
    fn directory_keeps_the_last_k_plus_best_and_resolves_references() {
        let d = tmp_dir("dir");
        let dir = CheckpointDir::new(&d, 2).unwrap();
        assert!(matches!(dir.resolve("latest"), Err(CheckpointError::NoCheckpoint { .. })));
        assert!(matches!(dir.resolve("best"), Err(CheckpointError::NoCheckpoint { .. })));
        let mut ckpt = Run::new().checkpoint();
        for u in 1..=4u64 {
            ckpt.learner.updates = u;
            dir.save(&ckpt, u == 2).unwrap();
        }
        let kept: Vec<u64> = dir.list().unwrap().into_iter().map(|(u, _)| u).collect();
        assert_eq!(kept, vec![3, 4]);
        assert_eq!(Checkpoint::load(&dir.resolve("best").unwrap()).unwrap().learner.updates, 2);
        assert_eq!(dir.resolve("latest").unwrap(), dir.path_for(4));
        assert_eq!(dir.resolve(d.to_str().unwrap()).unwrap(), dir.path_for(4));
        let p3 = dir.path_for(3);
        assert_eq!(dir.resolve(p3.to_str().unwrap()).unwrap(), p3);
        assert!(matches!(dir.resolve("/nonexistent/ckpt.cnav"), Err(CheckpointError::Io { .. })));
        // No temporary files are left behind.
        let names: Vec<String> = fs::read_dir(&d).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
        assert!(names.iter().all(|n| !n.starts_with('.')), "{names:?}");

        let s = inspect(&dir.path_for(4)).unwrap();
        assert_eq!(s.format_version, FORMAT_VERSION);
        assert_eq!(s.updates, 4);
        assert_eq!(s.policy_version, 4);
        assert_eq!(s.config_hash, ckpt.config_hash());
        assert_eq!(s.rng_streams, vec!["env".to_string(), "actions".to_string()]);
        assert!(s.to_string().contains("weights hash"));
        let _ = fs::remove_dir_all(&d);
    }
}
