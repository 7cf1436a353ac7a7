//! The run's MCAP file, readable by Foxglove and the `mcap` readers: JSON
//! messages with JSON-schema schemas — Foxglove's `foxglove.RawImage` for
//! RGB and depth frames, `foxglove.PoseInFrame` / `foxglove.PosesInFrame`
//! for the robot tip and body, `foxglove.ImageAnnotations` for the
//! navigation target, `foxglove.SceneUpdate` for the colon (centerline and
//! wall rings), and colonav's own schemas for scalar metrics and episodes.
//! Chunks are zstd-compressed on the calling thread. 3-D topics are in
//! metres in the frame `colon` (the simulator's mm / 1000), as Foxglove's
//! 3D panel expects.
//!
//! # Crash safety
//!
//! A `kill -9` (or any crash of the process) leaves a file that holds every
//! message up to the last completed chunk and that the reference readers
//! (Python `mcap`'s `make_reader(..).iter_messages()`, the crate's
//! `MessageStream`) open as it is:
//!
//! 1. Between two chunks the file ends in a *provisional end* (`DataEnd` + a
//!    `Footer` without summary + magic, [`PROVISIONAL_END`]): a valid MCAP
//!    file without a summary section, which readers read linearly up to its
//!    first footer. A chunk is built in memory and reaches the file only
//!    when it is complete, with its message indexes and a new provisional
//!    end, over the old provisional end at offset `C`. Linux may cut a
//!    positioned write short when the process is killed inside it (the
//!    kernel checks for a fatal signal before each page), so the bytes `B`
//!    go down in an order that keeps every prefix of every write readable
//!    ([`ChunkCommitFile::write_over_provisional_end`]): (a) a provisional
//!    end where the file will end (the file grows by a hole); (b) `B` but
//!    its first 50 and last 37 bytes, into the hole — the old provisional
//!    end still stops readers before it; (c) `B`'s first 50 bytes over the
//!    old provisional end: readers now read the new chunk, up to the
//!    provisional footer of (a); (d) when the file is being finished, the
//!    real footer (37 bytes). The only writes a kill could tear are the
//!    ≤ 50-byte ones of (a), (c), (d), and only when one straddles a page
//!    boundary and the kill lands between its two page copies. Chunk
//!    writes are not fsynced (only the finished file is): after a power cut
//!    the operating system may have kept the last chunks back, and the file
//!    may need [`recover`].
//! 2. A chunk is closed once its oldest message is [`CHUNK_MAX_AGE`] old
//!    (the logger calls [`McapLog::tick`] at least every 200 ms) or it holds
//!    [`CHUNK_MAX_BYTES`], so a crash loses at most about a second of log.
//! 3. A clean stop ([`McapLog::finish`], also on drop) writes the summary
//!    and index the same way. [`recover`] (run by `--resume` and
//!    `colonav log-recover`) rewrites an unfinished file — provisional, or
//!    torn (a power cut, a file cut by hand) — into a complete indexed one,
//!    keeping every message that still decodes; when it had to stop early,
//!    the original is kept beside it as `<name>.torn`. A file that a running
//!    colonav still writes (it holds an exclusive `flock`) is refused.
//! 4. When a write fails (disk full, `RLIMIT_FSIZE`), the file is cut back
//!    to its last good state and every later write fails at once: the
//!    caller drops log data, the file stays readable.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{self, BufReader, BufWriter, Read, Seek, SeekFrom, Write};
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::os::fd::AsRawFd;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use anyhow::Context;
use base64::Engine as _;
use serde_json::{Value, json};

/// Channels of the run log: `(topic, schema name)`.
pub const CHANNELS: &[(&str, &str)] = &[
    ("/camera/rgb", "foxglove.RawImage"),
    ("/camera/depth", "foxglove.RawImage"),
    ("/camera/target", "foxglove.ImageAnnotations"),
    ("/robot/tip", "foxglove.PoseInFrame"),
    ("/robot/body", "foxglove.PosesInFrame"),
    ("/colon/scene", "foxglove.SceneUpdate"),
    ("/metrics/update", "colonav.UpdateMetrics"),
    ("/metrics/episode", "colonav.Episode"),
    ("/metrics/runtime", "colonav.RuntimeStats"),
];

/// The longest a message waits in an open chunk before the chunk is written.
pub const CHUNK_MAX_AGE: Duration = Duration::from_secs(1);
/// A chunk is closed early once it holds this many bytes (uncompressed).
pub const CHUNK_MAX_BYTES: u64 = 4 << 20;

/// The MCAP magic bytes that open and close every file.
const MAGIC: [u8; 8] = [0x89, b'M', b'C', b'A', b'P', 0x30, b'\r', b'\n'];
/// Opcodes of the records the provisional end is made of (MCAP spec).
const OP_FOOTER: u8 = 0x02;
const OP_DATA_END: u8 = 0x0F;
/// Length of a `Footer` record plus the end magic: opcode, length, body (20 bytes), magic.
const FOOTER_AND_MAGIC: usize = 1 + 8 + 20 + 8;

/// The end of an unfinished file: `DataEnd` (data CRC 0 = not computed),
/// `Footer` with `summary_start = 0` (no summary section) and the magic.
pub const PROVISIONAL_END: [u8; 50] = {
    let mut b = [0u8; 50];
    b[0] = OP_DATA_END;
    b[1] = 4; // record length 4: the u32 data section CRC
    b[13] = OP_FOOTER;
    b[14] = 20; // record length 20: summary_start, summary_offset_start, summary_crc
    let mut i = 0;
    while i < 8 {
        b[42 + i] = MAGIC[i];
        i += 1;
    }
    b
};

fn time_schema() -> Value {
    json!({"type": "object", "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0}}})
}

fn vec3_schema() -> Value {
    json!({"type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}}})
}

fn pose_schema() -> Value {
    let quat = json!({"type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}, "w": {"type": "number"}}});
    json!({"type": "object", "properties": {"position": vec3_schema(), "orientation": quat}})
}

fn color_schema() -> Value {
    json!({"type": "object", "properties": {"r": {"type": "number"}, "g": {"type": "number"}, "b": {"type": "number"}, "a": {"type": "number"}}})
}

/// The JSON schema of `name` (Foxglove's published field layout for the `foxglove.*` ones).
pub fn schema(name: &str) -> Value {
    let t = time_schema();
    match name {
        "foxglove.RawImage" => json!({
            "title": "foxglove.RawImage", "type": "object",
            "properties": {
                "timestamp": t, "frame_id": {"type": "string"},
                "width": {"type": "integer"}, "height": {"type": "integer"},
                "encoding": {"type": "string"}, "step": {"type": "integer"},
                "data": {"type": "string", "contentEncoding": "base64"}
            }
        }),
        "foxglove.PoseInFrame" => json!({
            "title": "foxglove.PoseInFrame", "type": "object",
            "properties": {"timestamp": t, "frame_id": {"type": "string"}, "pose": pose_schema()}
        }),
        "foxglove.PosesInFrame" => json!({
            "title": "foxglove.PosesInFrame", "type": "object",
            "properties": {"timestamp": t, "frame_id": {"type": "string"}, "poses": {"type": "array", "items": pose_schema()}}
        }),
        "foxglove.ImageAnnotations" => json!({
            "title": "foxglove.ImageAnnotations", "type": "object",
            "properties": {"points": {"type": "array", "items": {"type": "object", "properties": {
                "timestamp": t, "type": {"type": "integer"},
                "points": {"type": "array", "items": {"type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}}}},
                "outline_color": color_schema(), "thickness": {"type": "number"}
            }}}}
        }),
        "foxglove.SceneUpdate" => {
            let line = json!({"type": "object", "properties": {
                "type": {"type": "integer"}, "pose": pose_schema(), "thickness": {"type": "number"},
                "scale_invariant": {"type": "boolean"}, "points": {"type": "array", "items": vec3_schema()},
                "color": color_schema(), "colors": {"type": "array", "items": color_schema()},
                "indices": {"type": "array", "items": {"type": "integer"}}
            }});
            let any = json!({"type": "array", "items": {"type": "object"}});
            json!({
                "title": "foxglove.SceneUpdate", "type": "object",
                "properties": {
                    "deletions": any,
                    "entities": {"type": "array", "items": {"type": "object", "properties": {
                        "timestamp": t, "frame_id": {"type": "string"}, "id": {"type": "string"},
                        "lifetime": time_schema(), "frame_locked": {"type": "boolean"},
                        "metadata": any, "arrows": any, "cubes": any, "spheres": any, "cylinders": any,
                        "lines": {"type": "array", "items": line},
                        "triangles": any, "texts": any, "models": any
                    }}}
                }
            })
        }
        other => json!({"title": other, "type": "object", "additionalProperties": true}),
    }
}

/// `{sec, nsec}` of a time in ns.
pub fn stamp(ns: u64) -> Value {
    json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000})
}

/// A `foxglove.RawImage` message.
pub fn raw_image(ns: u64, frame_id: &str, width: u32, height: u32, encoding: &str, step: u32, data: &[u8]) -> Value {
    json!({
        "timestamp": stamp(ns), "frame_id": frame_id, "width": width, "height": height,
        "encoding": encoding, "step": step,
        "data": base64::engine::general_purpose::STANDARD.encode(data),
    })
}

/// The file under an [`mcap::Writer`]: collects the writer's bytes and puts
/// them on disk only when the writer flushes (a chunk is complete), followed
/// by [`PROVISIONAL_END`] — or, once `closing` is set (the writer is
/// finishing the file), without it; in the order of the module docs.
struct ChunkCommitFile {
    file: File,
    /// Bytes of the writer's stream that are on disk (the provisional end starts here).
    committed: u64,
    /// Bytes of the writer's stream not yet on disk.
    pending: Vec<u8>,
    closing: Arc<AtomicBool>,
    /// Set by a failed write: the file was restored to its last good state
    /// and nothing more is written.
    broken: bool,
    /// Largest file size writes may reach (a simulated `RLIMIT_FSIZE` for the tests).
    size_limit: u64,
    /// `pending.len()`, for [`McapLog`] to see (the writer owns the sink).
    pending_len: Arc<AtomicU64>,
}

/// What the test hook [`CRASH_AT`] returns instead of finishing a commit.
#[cfg(test)]
const SIMULATED_CRASH: &str = "simulated crash";

#[cfg(test)]
thread_local! {
    /// Tests: `Some((k, m))` stops this thread's next split commit inside
    /// its write `k` (from 0) after that write's first `m` bytes, and the
    /// sink takes no more: the file a kill at that point leaves.
    static CRASH_AT: std::cell::Cell<Option<(usize, usize)>> = const { std::cell::Cell::new(None) };
}

impl ChunkCommitFile {
    fn broken_error() -> io::Error {
        io::Error::other("an earlier write failed; the log file is closed")
    }

    /// Writes `bytes` at `offset`, as far as `size_limit` allows.
    fn write_at(&self, bytes: &[u8], offset: u64) -> io::Result<()> {
        let room = self.size_limit.saturating_sub(offset) as usize;
        if room < bytes.len() {
            self.file.write_all_at(&bytes[..room], offset)?;
            return Err(io::Error::from_raw_os_error(27)); // EFBIG, as RLIMIT_FSIZE gives
        }
        self.file.write_all_at(bytes, offset)
    }

    /// Writes `b` (the pending bytes, ending in a provisional end or, when
    /// closing, the real footer) over the provisional end at `committed`,
    /// in the order (a)–(d) of the module docs: after every write, and
    /// after every page of each, the file is a valid MCAP file ending in a
    /// footer whose readers stop before anything not yet written.
    fn write_over_provisional_end(&self, b: &[u8]) -> io::Result<()> {
        const PE: usize = PROVISIONAL_END.len();
        const FOOTER: usize = FOOTER_AND_MAGIC;
        let c = self.committed;
        let n = b.len();
        // The file's first bytes (there is no provisional end to keep yet),
        // or a write too short to split (≤ 100 bytes: an empty flush).
        if c == 0 || n < 2 * PE {
            return self.write_at(b, c);
        }
        let mut writes = 0;
        let mut step = |bytes: &[u8], offset: u64| -> io::Result<()> {
            #[cfg(test)]
            if let Some((_, m)) = CRASH_AT.get().filter(|&(k, _)| k == writes) {
                CRASH_AT.set(None);
                self.write_at(&bytes[..m.min(bytes.len())], offset)?;
                return Err(io::Error::other(SIMULATED_CRASH));
            }
            writes += 1;
            self.write_at(bytes, offset)
        };
        // (a) A provisional end where the file will end.
        step(&PROVISIONAL_END, c + (n - PE) as u64)?;
        // (b) All but the head and the footer, into the hole.
        step(&b[PE..n - FOOTER], c + PE as u64)?;
        // (c) The head, over the old provisional end.
        step(&b[..PE], c)?;
        // (d) The real footer, unless (a)'s is already it.
        if b[n - FOOTER..] != PROVISIONAL_END[PE - FOOTER..] {
            step(&b[n - FOOTER..], c + (n - FOOTER) as u64)?;
        }
        Ok(())
    }

    /// Puts the pending bytes on disk (see the type's docs).
    fn commit(&mut self) -> io::Result<()> {
        if self.broken {
            return Err(Self::broken_error());
        }
        let closing = self.closing.load(Ordering::SeqCst);
        let data_len = self.pending.len() as u64;
        if !closing {
            self.pending.extend_from_slice(&PROVISIONAL_END);
        }
        let mut result = self.write_over_provisional_end(&self.pending);
        if result.is_ok() && closing {
            result = self.file.set_len(self.committed + data_len).and_then(|()| self.file.sync_data());
        }
        match result {
            Ok(()) => {
                self.committed += data_len;
                self.pending.clear();
                self.pending_len.store(0, Ordering::Relaxed);
                Ok(())
            }
            #[cfg(test)]
            Err(e) if e.to_string() == SIMULATED_CRASH => {
                self.broken = true;
                Err(e)
            }
            Err(e) => {
                // Back to the last good state: what was on disk before this write.
                self.broken = true;
                self.pending = Vec::new();
                let _ = self.file.set_len(self.committed);
                if self.committed > 0 {
                    let _ = self.file.write_all_at(&PROVISIONAL_END, self.committed);
                }
                Err(e)
            }
        }
    }
}

impl Write for ChunkCommitFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        if self.broken {
            return Err(Self::broken_error());
        }
        self.pending.extend_from_slice(buf);
        self.pending_len.store(self.pending.len() as u64, Ordering::Relaxed);
        Ok(buf.len())
    }

    fn flush(&mut self) -> io::Result<()> {
        self.commit()
    }
}

impl Seek for ChunkCommitFile {
    /// Only reports the position: the writer runs with seeking disabled.
    fn seek(&mut self, pos: SeekFrom) -> io::Result<u64> {
        let here = self.committed + self.pending.len() as u64;
        match pos {
            SeekFrom::Current(0) | SeekFrom::End(0) => Ok(here),
            SeekFrom::Start(p) if p == here => Ok(here),
            _ => Err(io::Error::new(io::ErrorKind::Unsupported, "the MCAP log file is append-only")),
        }
    }
}

/// The run log writer.
pub struct McapLog {
    /// `None` once finished.
    writer: Option<mcap::Writer<ChunkCommitFile>>,
    channels: BTreeMap<&'static str, u16>,
    sequence: u32,
    /// When the oldest message of the open chunk was written.
    chunk_opened: Option<Instant>,
    closing: Arc<AtomicBool>,
    /// Bytes the writer has handed the sink that are not on disk yet.
    pending_len: Arc<AtomicU64>,
    path: PathBuf,
}

/// Takes an exclusive, non-blocking `flock` on `file`: `Ok(false)` when
/// another open file (a running colonav's log) holds it. The lock lasts as
/// long as the file stays open and dies with the process.
fn try_lock(file: &File) -> io::Result<bool> {
    // SAFETY: flock on a file descriptor this `File` owns; no memory is passed.
    if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } == 0 {
        return Ok(true);
    }
    let e = io::Error::last_os_error();
    if e.raw_os_error() == Some(libc::EWOULDBLOCK) { Ok(false) } else { Err(e) }
}

/// [`try_lock`], retried for up to 500 ms: a writer that has just stopped
/// may still be named by a forked child that has not reached its `exec`
/// (the child's copy of the descriptor keeps the `flock` until then), so a
/// lock refused once is not yet proof of a running writer.
fn try_lock_briefly(file: &File) -> io::Result<bool> {
    for _ in 0..50 {
        if try_lock(file)? {
            return Ok(true);
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    try_lock(file)
}

impl McapLog {
    /// Creates `path` with every channel of [`CHANNELS`] declared; the file
    /// is a valid (empty) MCAP file from this moment on.
    pub fn create(path: &Path) -> anyhow::Result<Self> {
        Self::create_limited(path, u64::MAX)
    }

    /// [`McapLog::create`] with writes failing beyond `size_limit` bytes (tests).
    fn create_limited(path: &Path, size_limit: u64) -> anyhow::Result<Self> {
        let file = std::fs::OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(false)
            .open(path)
            .with_context(|| format!("{}: cannot create", path.display()))?;
        // Marks the file as being written (`recover` refuses it meanwhile);
        // truncated only once the lock is ours.
        if !try_lock(&file).with_context(|| format!("{}: cannot lock", path.display()))? {
            anyhow::bail!("{}: another process is writing this log", path.display());
        }
        file.set_len(0).with_context(|| format!("{}: cannot truncate", path.display()))?;
        let closing = Arc::new(AtomicBool::new(false));
        let pending_len = Arc::new(AtomicU64::new(0));
        let sink = ChunkCommitFile {
            file,
            committed: 0,
            pending: Vec::new(),
            closing: Arc::clone(&closing),
            broken: false,
            size_limit,
            pending_len: Arc::clone(&pending_len),
        };
        let opts = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            // zstd would otherwise spawn a thread per core.
            .compression_threads(0)
            // Chunks are built in memory and written whole (see the module docs).
            .disable_seeking(true)
            .chunk_size(Some(CHUNK_MAX_BYTES))
            .profile("")
            .library(concat!("colonav ", env!("CARGO_PKG_VERSION")));
        let mut writer = mcap::Writer::with_options(sink, opts).with_context(|| format!("{}: cannot start the MCAP file", path.display()))?;
        let mut schemas: BTreeMap<&str, u16> = BTreeMap::new();
        let mut channels = BTreeMap::new();
        for &(topic, name) in CHANNELS {
            let schema_id = match schemas.get(name) {
                Some(&id) => id,
                None => {
                    let id = writer.add_schema(name, "jsonschema", schema(name).to_string().as_bytes())?;
                    schemas.insert(name, id);
                    id
                }
            };
            let id = writer.add_channel(schema_id, topic, "json", &BTreeMap::new())?;
            channels.insert(topic, id);
        }
        writer.flush().with_context(|| format!("{}: cannot write", path.display()))?;
        Ok(Self { writer: Some(writer), channels, sequence: 0, chunk_opened: None, closing, pending_len, path: path.to_path_buf() })
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Writes `msg` on `topic` (one of [`CHANNELS`]) at time `ns`.
    pub fn write(&mut self, topic: &str, ns: u64, msg: &Value) -> anyhow::Result<()> {
        let channel_id = *self.channels.get(topic).with_context(|| format!("MCAP: unknown topic {topic}"))?;
        self.sequence += 1;
        let header = mcap::records::MessageHeader { channel_id, sequence: self.sequence, log_time: ns, publish_time: ns };
        self.writer_mut()?
            .write_to_known_channel(&header, msg.to_string().as_bytes())
            .with_context(|| format!("{}: cannot write", self.path.display()))?;
        self.chunk_opened.get_or_insert_with(Instant::now);
        self.tick()
    }

    /// Writes the open chunk if its oldest message is [`CHUNK_MAX_AGE`] old,
    /// or the chunks the writer has closed (at [`CHUNK_MAX_BYTES`]) if they
    /// reach that size: memory stays within about two chunks.
    pub fn tick(&mut self) -> anyhow::Result<()> {
        let full = self.pending_len.load(Ordering::Relaxed) >= CHUNK_MAX_BYTES;
        if full || self.chunk_opened.is_some_and(|t| t.elapsed() >= CHUNK_MAX_AGE) {
            self.flush()?;
        }
        Ok(())
    }

    /// Writes the open chunk now.
    pub fn flush(&mut self) -> anyhow::Result<()> {
        self.chunk_opened = None;
        let path = self.path.display().to_string();
        self.writer_mut()?.flush().with_context(|| format!("{path}: cannot write"))
    }

    fn writer_mut(&mut self) -> anyhow::Result<&mut mcap::Writer<ChunkCommitFile>> {
        let path = &self.path;
        self.writer.as_mut().with_context(|| format!("{}: the MCAP file is finished", path.display()))
    }

    /// What a crash leaves (tests): the file as after its last committed
    /// chunk, closed (so its lock is released) without finishing.
    #[cfg(test)]
    fn abandon(mut self) {
        if let Some(w) = self.writer.take() {
            drop(w.into_inner());
        }
    }

    /// Writes the summary and index; the file is then complete.
    pub fn finish(mut self) -> anyhow::Result<()> {
        self.finish_file()
    }

    /// The open chunk, the summary section, the footer: one commit, no provisional end.
    fn finish_file(&mut self) -> anyhow::Result<()> {
        let Some(mut writer) = self.writer.take() else { return Ok(()) };
        let what = || format!("{}: cannot finish the MCAP file", self.path.display());
        self.closing.store(true, Ordering::SeqCst);
        // `finish` leaves the chunk and the summary in the sink's pending bytes.
        let result = writer.finish().map(drop);
        let mut sink = writer.into_inner();
        result.with_context(what)?;
        sink.commit().with_context(what)
    }
}

impl Drop for McapLog {
    /// Finishes the file (an error on the way out leaves it as it was after its last chunk).
    fn drop(&mut self) {
        let _ = self.finish_file();
    }
}

/// Whether `path` is a complete MCAP file: it ends in a footer that points
/// to a summary section (an unfinished file has a provisional end or none).
pub fn is_complete(path: &Path) -> io::Result<bool> {
    let mut f = File::open(path)?;
    let len = f.metadata()?.len();
    if len < (MAGIC.len() + FOOTER_AND_MAGIC) as u64 {
        return Ok(false);
    }
    let mut tail = [0u8; FOOTER_AND_MAGIC];
    f.seek(SeekFrom::End(-(FOOTER_AND_MAGIC as i64)))?;
    f.read_exact(&mut tail)?;
    let summary_start = u64::from_le_bytes(tail[9..17].try_into().expect("8 bytes"));
    Ok(tail[0] == OP_FOOTER && tail[29..] == MAGIC && summary_start != 0)
}

/// What [`recover`] did to an unfinished file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Recovered {
    /// Messages kept.
    pub messages: u64,
    /// Why reading stopped before the file's end, if it did (a torn tail).
    pub stopped_at: Option<String>,
}

/// Records longer than this are not read back by [`recover`] (the logger's
/// chunks stay near [`CHUNK_MAX_BYTES`]; a longer length is a torn tail).
pub const RECOVER_RECORD_LIMIT: usize = 1 << 30;

/// Rewrites an unfinished MCAP file into a complete, indexed one (temporary
/// file + rename), keeping every channel and every message that decodes, in
/// order; stops at the first record that does not (a tail torn by a crash),
/// and then keeps the original beside it as `<name>.torn`. Returns `None`
/// when the file is complete already. Refuses a file a running colonav still
/// writes. Memory stays within a chunk: the file is streamed.
pub fn recover(path: &Path) -> anyhow::Result<Option<Recovered>> {
    if is_complete(path).with_context(|| format!("{}: cannot read", path.display()))? {
        return Ok(None);
    }
    let file = File::open(path).with_context(|| format!("{}: cannot open", path.display()))?;
    if !try_lock_briefly(&file).with_context(|| format!("{}: cannot lock", path.display()))? {
        anyhow::bail!("{}: a running colonav is still writing this log; recover it after the run stops", path.display());
    }
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp = dir.join(format!(".{name}.recover-{}", std::process::id()));
    let result = (|| -> anyhow::Result<Recovered> {
        let out = File::create(&tmp).with_context(|| format!("{}: cannot create", tmp.display()))?;
        let opts = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_threads(0)
            .profile("")
            .library(concat!("colonav ", env!("CARGO_PKG_VERSION"), " (recovered)"));
        let mut writer = opts.create(BufWriter::new(out))?;
        // A provisional end stops the data section at its DataEnd; a torn tail ends in an error.
        let read_opts = mcap::sans_io::LinearReaderOptions::default().with_skip_end_magic(true).with_record_length_limit(RECOVER_RECORD_LIMIT);
        let mut reader = mcap::io::MessageReader::new_with_options(BufReader::new(file), read_opts);
        let mut messages = 0u64;
        let mut stopped_at = None;
        for m in reader.by_ref() {
            match m {
                Ok(m) => {
                    writer.write(&m)?;
                    messages += 1;
                }
                Err(e) => {
                    stopped_at = Some(e.to_string());
                    break;
                }
            }
        }
        // Channels without messages (e.g. no episode had ended) are kept too.
        for id in 1..=1024u16 {
            if let Some(ch) = reader.get_channel(id) {
                let schema_id = match &ch.schema {
                    Some(s) => writer.add_schema(&s.name, &s.encoding, &s.data)?,
                    None => 0,
                };
                writer.add_channel(schema_id, &ch.topic, &ch.message_encoding, &ch.metadata)?;
            }
        }
        writer.finish()?;
        let out = writer.into_inner().into_inner().map_err(|e| e.into_error())?;
        out.sync_all()?;
        Ok(Recovered { messages, stopped_at })
    })();
    match result {
        Ok(r) => {
            if r.stopped_at.is_some() {
                let torn = dir.join(format!("{name}.torn"));
                std::fs::hard_link(path, &torn)
                    .or_else(|_| std::fs::copy(path, &torn).map(drop))
                    .with_context(|| format!("{}: cannot keep the original as {}", path.display(), torn.display()))?;
            }
            std::fs::rename(&tmp, path).with_context(|| format!("{}: cannot replace with the recovered file", path.display()))?;
            Ok(Some(r))
        }
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            Err(e.context(format!("{}: cannot recover", path.display())))
        }
    }
}

/// The `run*.mcap` files of a run directory, in name order.
pub fn run_logs(run_dir: &Path) -> io::Result<Vec<PathBuf>> {
    let mut out: Vec<PathBuf> = match std::fs::read_dir(run_dir) {
        Ok(rd) => rd
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                let n = p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
                n.starts_with("run") && n.ends_with(".mcap")
            })
            .collect(),
        Err(e) if e.kind() == io::ErrorKind::NotFound => Vec::new(),
        Err(e) => return Err(e),
    };
    out.sort();
    Ok(out)
}

/// [`recover`] for every unfinished `run*.mcap` of `run_dir`; one line per
/// file rewritten on stderr. Returns the files rewritten.
pub fn recover_run_dir(run_dir: &Path) -> anyhow::Result<Vec<(PathBuf, Recovered)>> {
    let mut done = Vec::new();
    for p in run_logs(run_dir).with_context(|| format!("{}: cannot list", run_dir.display()))? {
        if let Some(r) = recover(&p)? {
            eprintln!(
                "recovered {}: {} messages{} (the run had stopped without closing it)",
                p.display(),
                r.messages,
                r.stopped_at.as_ref().map_or(String::new(), |e| format!(", torn tail dropped: {e}"))
            );
            done.push((p, r));
        }
    }
    Ok(done)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("colonav-mcap-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    /// Messages per topic, read with the crate's strict in-memory reader.
    fn read_all(path: &Path) -> mcap::McapResult<BTreeMap<String, u64>> {
        let bytes = std::fs::read(path).unwrap();
        let mut counts = BTreeMap::new();
        for m in mcap::MessageStream::new(&bytes)? {
            *counts.entry(m?.channel.topic.clone()).or_insert(0) += 1;
        }
        Ok(counts)
    }

    fn metric(i: u64) -> Value {
        json!({"timestamp": stamp(i), "i": i, "pad": "x".repeat(200)})
    }

    #[test]
    fn the_provisional_end_is_a_data_end_and_an_empty_footer() {
        assert_eq!(&PROVISIONAL_END[..13], &[OP_DATA_END, 4, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]);
        assert_eq!(PROVISIONAL_END[13], OP_FOOTER);
        assert_eq!(u64::from_le_bytes(PROVISIONAL_END[14..22].try_into().unwrap()), 20);
        assert!(PROVISIONAL_END[22..42].iter().all(|&b| b == 0), "summary_start, summary_offset_start, crc = 0");
        assert_eq!(PROVISIONAL_END[42..], MAGIC);
    }

    #[test]
    fn an_abandoned_log_holds_every_flushed_chunk_and_recovers_to_a_complete_file() {
        let d = scratch("abandon");
        let path = d.join("run.mcap");
        let mut log = McapLog::create(&path).unwrap();
        assert!(!is_complete(&path).unwrap());
        assert_eq!(read_all(&path).unwrap().values().sum::<u64>(), 0, "empty but valid from the start");
        for i in 0..30 {
            log.write("/metrics/update", i, &metric(i)).unwrap();
        }
        log.flush().unwrap();
        for i in 30..40 {
            log.write("/metrics/update", i, &metric(i)).unwrap();
        }
        // A crash: no finish. The ten messages of the open chunk are lost.
        log.abandon();
        assert_eq!(read_all(&path).unwrap()["/metrics/update"], 30);
        let r = recover(&path).unwrap().expect("unfinished");
        assert_eq!(r, Recovered { messages: 30, stopped_at: None });
        assert!(is_complete(&path).unwrap());
        let bytes = std::fs::read(&path).unwrap();
        let summary = mcap::Summary::read(&bytes).unwrap().expect("indexed");
        assert_eq!(summary.channels.len(), CHANNELS.len(), "channels without messages are kept");
        assert_eq!(read_all(&path).unwrap()["/metrics/update"], 30);
        assert_eq!(recover(&path).unwrap(), None, "a complete file is left alone");
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_log_being_written_is_not_recovered() {
        let d = scratch("live");
        let path = d.join("run.mcap");
        let mut log = McapLog::create(&path).unwrap();
        log.write("/metrics/update", 1, &metric(1)).unwrap();
        log.flush().unwrap();
        let e = recover(&path).unwrap_err();
        assert!(format!("{e:#}").contains("still writing this log"), "{e:#}");
        assert!(McapLog::create(&path).is_err(), "a second writer is refused too");
        log.abandon();
        assert_eq!(recover(&path).unwrap().map(|r| r.messages), Some(1));
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_lock_released_within_500_ms_is_waited_for_and_a_longer_one_refused() {
        // A writer that has just stopped can stay locked for a moment (a
        // forked child's copy of its descriptor, until that child's exec).
        let d = scratch("lock-window");
        let path = d.join("run.mcap");
        let mut log = McapLog::create(&path).unwrap();
        log.write("/metrics/update", 1, &metric(1)).unwrap();
        log.flush().unwrap();
        log.abandon();
        let hold = |ms: u64| {
            let f = File::open(&path).unwrap();
            assert!(try_lock(&f).unwrap());
            std::thread::spawn(move || {
                std::thread::sleep(std::time::Duration::from_millis(ms));
                drop(f);
            })
        };
        let long = hold(3000);
        let e = recover(&path).unwrap_err();
        assert!(format!("{e:#}").contains("still writing this log"), "{e:#}");
        long.join().unwrap();
        let short = hold(20);
        assert_eq!(recover(&path).unwrap().map(|r| r.messages), Some(1), "a lock gone after 20 ms is waited for");
        short.join().unwrap();
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn large_messages_reach_the_file_in_chunks_of_at_most_the_size_limit() {
        let d = scratch("size");
        let path = d.join("run.mcap");
        let mut log = McapLog::create(&path).unwrap();
        // Incompressible payloads: the writer closes a chunk once its
        // *compressed* size passes CHUNK_MAX_BYTES.
        let mut x = 0x9E37_79B9_7F4A_7C15u64;
        let mut noise = |n: usize| -> String {
            let bytes: Vec<u8> = (0..n)
                .map(|_| {
                    x ^= x << 13;
                    x ^= x >> 7;
                    x ^= x << 17;
                    x as u8
                })
                .collect();
            base64::engine::general_purpose::STANDARD.encode(bytes)
        };
        let mut big = |i: u64| json!({"i": i, "pad": noise(1 << 20)});
        for i in 0..9 {
            log.write("/metrics/runtime", i, &big(i)).unwrap();
        }
        // 9 MiB written within the chunk age: the chunks the writer closed at
        // 4 MiB are on disk already, without waiting for the age tick.
        let on_disk = read_all(&path).unwrap().get("/metrics/runtime").copied().unwrap_or(0);
        assert!(on_disk >= 4, "only {on_disk} of 9 messages on disk");
        assert!(log.pending_len.load(Ordering::Relaxed) < 2 * CHUNK_MAX_BYTES);
        log.finish().unwrap();
        assert_eq!(read_all(&path).unwrap()["/metrics/runtime"], 9);
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn chunks_are_closed_after_at_most_a_second() {
        let d = scratch("age");
        let path = d.join("run.mcap");
        let mut log = McapLog::create(&path).unwrap();
        log.write("/metrics/update", 1, &metric(1)).unwrap();
        assert_eq!(read_all(&path).unwrap().values().sum::<u64>(), 0);
        std::thread::sleep(CHUNK_MAX_AGE + Duration::from_millis(50));
        log.tick().unwrap();
        assert_eq!(read_all(&path).unwrap()["/metrics/update"], 1);
        log.finish().unwrap();
        assert!(is_complete(&path).unwrap());
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_torn_tail_is_dropped_and_every_earlier_chunk_kept() {
        let d = scratch("torn");
        let path = d.join("run.mcap");
        let mut log = McapLog::create(&path).unwrap();
        let mut boundaries = Vec::new();
        for c in 0..5u64 {
            for i in 0..20 {
                log.write("/metrics/episode", c * 20 + i, &metric(c * 20 + i)).unwrap();
            }
            log.flush().unwrap();
            boundaries.push(std::fs::metadata(&path).unwrap().len() - PROVISIONAL_END.len() as u64);
        }
        log.abandon();
        let full = std::fs::read(&path).unwrap();
        // Cut inside the last chunk, then garble the cut: what a power cut
        // (unsynced pages lost) or a file cut by hand could leave.
        for cut in [boundaries[3] + 7, boundaries[3] + 200, boundaries[4] - 5] {
            let mut torn = full[..cut as usize].to_vec();
            torn.extend_from_slice(&[0xAB; 40]);
            std::fs::write(&path, &torn).unwrap();
            let _ = std::fs::remove_file(d.join("run.mcap.torn"));
            let r = recover(&path).unwrap().expect("unfinished");
            assert!(r.messages >= 80, "cut at {cut}: {r:?}");
            assert!(r.stopped_at.is_some(), "cut at {cut}: the tail is reported");
            assert_eq!(std::fs::read(d.join("run.mcap.torn")).unwrap(), torn, "cut at {cut}: the original is kept");
            assert!(is_complete(&path).unwrap());
            assert!(read_all(&path).unwrap()["/metrics/episode"] >= 80);
        }
        let _ = std::fs::remove_dir_all(&d);
    }

    /// Messages of `bytes` as Python `mcap`'s `make_reader(f).iter_messages()`
    /// reads them: the footer at the file's end; with a summary, the chunks
    /// it indexes; without, a linear read from the start up to the first
    /// footer and its magic (bytes after it are not read).
    fn read_like_the_reference_reader(bytes: &[u8]) -> Result<u64, String> {
        let tail = bytes.get(bytes.len().saturating_sub(FOOTER_AND_MAGIC)..).unwrap_or_default();
        if tail.len() < FOOTER_AND_MAGIC || tail[0] != OP_FOOTER || tail[1..9] != 20u64.to_le_bytes() || tail[29..] != MAGIC {
            return Err(format!("no footer at the end: {:?}", &tail[..tail.len().min(9)]));
        }
        let summary_start = u64::from_le_bytes(tail[9..17].try_into().unwrap());
        let mut n = 0;
        if summary_start == 0 {
            for m in mcap::MessageStream::new(bytes).map_err(|e| e.to_string())? {
                m.map_err(|e| e.to_string())?;
                n += 1;
            }
        } else {
            let summary = mcap::Summary::read(bytes).map_err(|e| e.to_string())?.ok_or("no summary")?;
            for index in &summary.chunk_indexes {
                for m in summary.stream_chunk(bytes, index).map_err(|e| e.to_string())? {
                    m.map_err(|e| e.to_string())?;
                    n += 1;
                }
            }
        }
        Ok(n)
    }

    /// Kills a log (simulated) inside every write of a chunk's commit and of
    /// the finishing commit, after 0, 1, … bytes of the write (page
    /// boundaries and odd offsets of the long write (b); the short writes
    /// whole or not at all): every file left is read by the reference reader
    /// with exactly the messages of the commits that had completed, and
    /// `recover` keeps the same messages.
    #[test]
    fn a_kill_inside_any_commit_leaves_a_file_the_reference_reader_opens() {
        let d = scratch("kill-order");
        let path = d.join("run.mcap");
        let per_chunk = 60u64; // ≈ 12 KB compressed: the write (b) spans several pages
        // Hex noise: zstd cannot shrink it below half.
        let noisy = |i: u64| {
            let pad: String = (0..50u64).map(|k| format!("{:08x}", (i * 50 + k).wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 32)).collect();
            json!({"timestamp": stamp(i), "i": i, "pad": pad})
        };
        let mut cases = 0;
        for finishing in [false, true] {
            for write in 0..4usize {
                let prefixes: Vec<usize> = if write == 1 { (0..6).flat_map(|p| [p * 4096, p * 4096 + 1001]).collect() } else { vec![0, 50] };
                for m in prefixes {
                    if !finishing && write == 3 {
                        continue; // a chunk's commit has no write (d)
                    }
                    let _ = std::fs::remove_file(&path);
                    let mut log = McapLog::create(&path).unwrap();
                    for i in 0..per_chunk {
                        log.write("/metrics/update", i, &noisy(i)).unwrap();
                    }
                    log.flush().unwrap();
                    for i in 0..per_chunk {
                        log.write("/metrics/episode", per_chunk + i, &noisy(per_chunk + i)).unwrap();
                    }
                    CRASH_AT.set(Some((write, m)));
                    let r = if finishing { log.finish_file() } else { log.flush() };
                    CRASH_AT.set(None);
                    let whole = r.is_ok();
                    log.abandon();
                    let case = format!("finishing {finishing}, write {write}, first {m} bytes");
                    // The commit counts as done once its switch (c) is whole.
                    let expected = if write > 2 || (write == 2 && m >= PROVISIONAL_END.len()) || whole { 2 * per_chunk } else { per_chunk };
                    let bytes = std::fs::read(&path).unwrap();
                    assert_eq!(read_like_the_reference_reader(&bytes), Ok(expected), "{case}");
                    let kept = recover(&path).unwrap().map_or(expected, |r| {
                        assert_eq!(r.stopped_at, None, "{case}");
                        r.messages
                    });
                    assert_eq!(kept, expected, "{case}");
                    cases += 1;
                }
            }
        }
        assert_eq!(cases, 2 * 12 + 2 * 2 * 2 + 2);
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_failed_write_leaves_the_last_good_file_and_refuses_more() {
        let d = scratch("fail");
        let path = d.join("run.mcap");
        let mut log = McapLog::create_limited(&path, 6_000).unwrap();
        let mut good = Vec::new();
        let mut failed_at = None;
        for i in 0..200 {
            log.write("/metrics/update", i, &metric(i)).unwrap();
            if i % 5 == 4 {
                match log.flush() {
                    Ok(()) => good = std::fs::read(&path).unwrap(),
                    Err(e) => {
                        assert!(format!("{e:#}").contains("run.mcap: cannot write"), "{e:#}");
                        failed_at = Some(i);
                        break;
                    }
                }
            }
        }
        let failed_at = failed_at.expect("the limit is reached");
        assert!(!good.is_empty());
        assert!(log.write("/metrics/update", 999, &metric(999)).is_err() || log.flush().is_err(), "later writes fail at once");
        drop(log);
        assert_eq!(std::fs::read(&path).unwrap(), good, "the file is as it was after the last good chunk");
        assert_eq!(read_all(&path).unwrap()["/metrics/update"], failed_at - 4);
        let _ = std::fs::remove_dir_all(&d);
    }
}
