//! TensorBoard event files (`runs/<name>/tb/events.out.tfevents.*`), written
//! by the logger actor and the synchronous trainer, read by TensorBoard,
//! `tensorboard`'s `EventAccumulator` and W&B's `sync_tensorboard`.
//!
//! # Format
//!
//! A file is a sequence of records, each
//!
//! ```text
//! u64 LE  length n of the payload
//! u32 LE  masked CRC-32C of those 8 bytes
//! n bytes payload: one `tensorflow.Event` protobuf
//! u32 LE  masked CRC-32C of the payload
//! ```
//!
//! with `masked(c) = ((c >> 15) | (c << 17)) + 0xa282ead8`. The first event
//! holds `file_version = "brain.Event:2"`; every later one a `Summary` of
//! scalars (`simple_value`) or PNG images, at a `step` — colonav's steps are
//! env steps, so curves of runs with different layouts line up. The protobuf
//! messages below are the subset of TensorFlow's `event.proto` /
//! `summary.proto` we write (field numbers as there), encoded by `prost`;
//! the CRCs come from `crc32c`.
//!
//! # Using it
//!
//! ```ignore
//! let mut tb = TbWriter::create(&run_dir.join("tb"))?;
//! tb.scalars(env_steps, &[("train/success_rate", 0.5), ("train/lr", 3e-4)])?;
//! tb.image_rgb("frames/eval", env_steps, width, height, &rgb)?; // RGB8, row-major
//! tb.flush()?; // one write of everything buffered; also on drop
//! ```
//!
//! Events are buffered and reach the file in [`TbWriter::flush`], one write
//! per call. Within a run, write each tag's events in non-decreasing step
//! order (TensorBoard drops earlier events of a tag when a step goes back).
//!
//! # Resume
//!
//! A resumed run first calls [`cut_back`] with the checkpoint's env steps:
//! every event file of the directory is rewritten (temporary file + rename)
//! without the events past that step and without a record torn by a crash,
//! then the resumed run appends a new file, so each curve continues where
//! the checkpoint was, with every step once.

use std::fs::{File, OpenOptions};
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use prost::Message as _;

/// `tensorflow.Event` (event.proto), the fields colonav writes.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Event {
    /// Wall time of the event, s since the Unix epoch.
    #[prost(double, tag = "1")]
    pub wall_time: f64,
    /// Global step (colonav: env steps).
    #[prost(int64, tag = "2")]
    pub step: i64,
    /// What the event carries.
    #[prost(oneof = "event::What", tags = "3, 5")]
    pub what: Option<event::What>,
}

/// Nested types of [`Event`].
pub mod event {
    /// `Event.what`.
    #[derive(Clone, PartialEq, prost::Oneof)]
    pub enum What {
        /// The first event of a file: `"brain.Event:2"`.
        #[prost(string, tag = "3")]
        FileVersion(String),
        /// Scalars and images.
        #[prost(message, tag = "5")]
        Summary(super::Summary),
    }
}

/// `tensorflow.Summary` (summary.proto).
#[derive(Clone, PartialEq, prost::Message)]
pub struct Summary {
    /// The values.
    #[prost(message, repeated, tag = "1")]
    pub value: Vec<summary::Value>,
}

/// Nested types of [`Summary`].
pub mod summary {
    /// `Summary.Value`: one tagged scalar or image.
    #[derive(Clone, PartialEq, prost::Message)]
    pub struct Value {
        /// The tag, e.g. `train/success_rate`.
        #[prost(string, tag = "1")]
        pub tag: String,
        /// Its value.
        #[prost(oneof = "value::Kind", tags = "2, 4")]
        pub kind: Option<value::Kind>,
    }

    /// Nested types of [`Value`].
    pub mod value {
        /// `Summary.Value.value`.
        #[derive(Clone, PartialEq, prost::Oneof)]
        pub enum Kind {
            /// A scalar.
            #[prost(float, tag = "2")]
            SimpleValue(f32),
            /// An encoded image.
            #[prost(message, tag = "4")]
            Image(super::Image),
        }
    }

    /// `Summary.Image`.
    #[derive(Clone, PartialEq, prost::Message)]
    pub struct Image {
        /// Height, pixels.
        #[prost(int32, tag = "1")]
        pub height: i32,
        /// Width, pixels.
        #[prost(int32, tag = "2")]
        pub width: i32,
        /// 1 grey, 2 grey + alpha, 3 RGB, 4 RGBA.
        #[prost(int32, tag = "3")]
        pub colorspace: i32,
        /// PNG bytes.
        #[prost(bytes = "vec", tag = "4")]
        pub encoded_image_string: Vec<u8>,
    }
}

/// Why an event file cannot be written or read; every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum TbError {
    /// An I/O operation failed.
    #[error("{}: cannot {op}: {source}", path.display())]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// What was attempted.
        op: &'static str,
        /// The OS error.
        source: io::Error,
    },
    /// An earlier write failed; the file was cut back and is closed.
    #[error("{}: an earlier write failed; the event file is closed", path.display())]
    Closed {
        /// The file.
        path: PathBuf,
    },
}

/// The record mask of TensorFlow's TFRecord format.
fn masked_crc(data: &[u8]) -> u32 {
    let c = crc32c::crc32c(data);
    c.rotate_right(15).wrapping_add(0xa282_ead8)
}

/// Appends the TFRecord framing of `payload` to `out`.
pub fn frame_record(payload: &[u8], out: &mut Vec<u8>) {
    let len = (payload.len() as u64).to_le_bytes();
    out.extend_from_slice(&len);
    out.extend_from_slice(&masked_crc(&len).to_le_bytes());
    out.extend_from_slice(payload);
    out.extend_from_slice(&masked_crc(payload).to_le_bytes());
}

/// The events of a file image, in order, and — if the file does not end at
/// a record boundary with valid CRCs — the byte offset where the valid
/// records end. Memory: one event at a time beside the image.
pub fn parse_records(bytes: &[u8]) -> (Vec<Event>, Option<usize>) {
    let mut events = Vec::new();
    let mut at = 0usize;
    while at < bytes.len() {
        let rest = &bytes[at..];
        if rest.len() < 12 {
            return (events, Some(at));
        }
        let len_bytes = &rest[..8];
        let n = u64::from_le_bytes(len_bytes.try_into().expect("8 bytes"));
        if u32::from_le_bytes(rest[8..12].try_into().expect("4 bytes")) != masked_crc(len_bytes) {
            return (events, Some(at));
        }
        // A length checked by its CRC can still exceed the file: a torn record.
        let Some(end) = usize::try_from(n).ok().and_then(|n| n.checked_add(16)).filter(|&e| e <= rest.len()) else {
            return (events, Some(at));
        };
        let payload = &rest[12..end - 4];
        if u32::from_le_bytes(rest[end - 4..end].try_into().expect("4 bytes")) != masked_crc(payload) {
            return (events, Some(at));
        }
        match Event::decode(payload) {
            Ok(e) => events.push(e),
            Err(_) => return (events, Some(at)),
        }
        at += end;
    }
    (events, None)
}

/// Wall time now, s since the Unix epoch.
fn wall_time() -> f64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64())
}

/// One event file, appended to.
pub struct TbWriter {
    file: File,
    path: PathBuf,
    /// Framed records not yet written.
    buf: Vec<u8>,
    /// File length after the last successful flush.
    good_len: u64,
    closed: bool,
}

impl TbWriter {
    /// Creates a new event file `events.out.tfevents.<unix s>.<host>.<pid>` in
    /// `dir` (created if needed) and writes its `file_version` event.
    pub fn create(dir: &Path) -> Result<Self, TbError> {
        std::fs::create_dir_all(dir).map_err(|source| TbError::Io { path: dir.to_path_buf(), op: "create directory", source })?;
        let secs = SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_secs());
        let host = std::fs::read_to_string("/proc/sys/kernel/hostname").map_or_else(|_| "localhost".into(), |h| h.trim().to_string());
        let base = format!("events.out.tfevents.{secs:010}.{host}.{}", std::process::id());
        let path = (0..)
            .map(|i| dir.join(if i == 0 { base.clone() } else { format!("{base}.{i}") }))
            .find(|p| !p.exists())
            .expect("a free name");
        let file = OpenOptions::new()
            .create_new(true)
            .append(true)
            .open(&path)
            .map_err(|source| TbError::Io { path: path.clone(), op: "create", source })?;
        let mut w = Self { file, path, buf: Vec::new(), good_len: 0, closed: false };
        w.push(Event { wall_time: wall_time(), step: 0, what: Some(event::What::FileVersion("brain.Event:2".into())) });
        w.flush()?;
        Ok(w)
    }

    /// The file.
    #[allow(dead_code)] // API for further writers (episode videos, evaluation)
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn push(&mut self, e: Event) {
        frame_record(&e.encode_to_vec(), &mut self.buf);
    }

    fn summary(&mut self, step: u64, value: Vec<summary::Value>) -> Result<(), TbError> {
        if self.closed {
            return Err(TbError::Closed { path: self.path.clone() });
        }
        let step = i64::try_from(step).unwrap_or(i64::MAX);
        self.push(Event { wall_time: wall_time(), step, what: Some(event::What::Summary(Summary { value })) });
        Ok(())
    }

    /// Buffers one scalar `tag = value` at `step`.
    #[allow(dead_code)] // API for further writers (episode videos, evaluation)
    pub fn scalar(&mut self, tag: &str, step: u64, value: f64) -> Result<(), TbError> {
        self.scalars(step, &[(tag, value)])
    }

    /// Buffers several scalars at `step`, as one event.
    pub fn scalars(&mut self, step: u64, values: &[(&str, f64)]) -> Result<(), TbError> {
        let value = values
            .iter()
            .map(|&(tag, v)| summary::Value { tag: tag.to_string(), kind: Some(summary::value::Kind::SimpleValue(v as f32)) })
            .collect();
        self.summary(step, value)
    }

    /// Buffers an RGB8 image (`width × height`, row-major, 3 bytes a pixel) at `step`, PNG-encoded.
    pub fn image_rgb(&mut self, tag: &str, step: u64, width: u32, height: u32, rgb: &[u8]) -> Result<(), TbError> {
        assert_eq!(rgb.len(), 3 * (width * height) as usize, "image_rgb: {width}×{height} needs {} bytes", 3 * width * height);
        let png = colonav::datagen::encode_rgb_png(width, height, rgb);
        self.image_png(tag, step, width, height, png)
    }

    /// Buffers an already PNG-encoded RGB image at `step`.
    pub fn image_png(&mut self, tag: &str, step: u64, width: u32, height: u32, png: Vec<u8>) -> Result<(), TbError> {
        let image = summary::Image { height: height as i32, width: width as i32, colorspace: 3, encoded_image_string: png };
        self.summary(step, vec![summary::Value { tag: tag.to_string(), kind: Some(summary::value::Kind::Image(image)) }])
    }

    /// Writes everything buffered, in one write. On failure (disk full, file
    /// size limit) the file is cut back to its last good length and closed:
    /// later calls fail at once.
    pub fn flush(&mut self) -> Result<(), TbError> {
        if self.closed {
            return Err(TbError::Closed { path: self.path.clone() });
        }
        if self.buf.is_empty() {
            return Ok(());
        }
        match self.file.write_all(&self.buf) {
            Ok(()) => {
                self.good_len += self.buf.len() as u64;
                self.buf.clear();
                Ok(())
            }
            Err(source) => {
                self.closed = true;
                self.buf = Vec::new();
                let _ = self.file.set_len(self.good_len);
                Err(TbError::Io { path: self.path.clone(), op: "write", source })
            }
        }
    }
}

impl Drop for TbWriter {
    fn drop(&mut self) {
        let _ = self.flush();
    }
}

/// What [`cut_back`] did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct CutBack {
    /// Files rewritten.
    pub files: usize,
    /// Summary events dropped (past the step, or torn).
    pub dropped_events: usize,
    /// Files removed because nothing but their header was left.
    pub removed: usize,
}

/// The event files of `dir`, in name order (= start order).
pub fn event_files(dir: &Path) -> Result<Vec<PathBuf>, TbError> {
    let rd = match std::fs::read_dir(dir) {
        Ok(rd) => rd,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(source) => return Err(TbError::Io { path: dir.to_path_buf(), op: "list", source }),
    };
    let mut out: Vec<PathBuf> = rd
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.file_name().is_some_and(|n| n.to_string_lossy().starts_with("events.out.tfevents.")))
        .collect();
    out.sort();
    Ok(out)
}

/// Rewrites every event file of `dir` without summary events past
/// `max_step` and without a torn tail; a file left with no summary event is
/// removed. Atomic per file (temporary file + rename).
pub fn cut_back(dir: &Path, max_step: u64) -> Result<CutBack, TbError> {
    let mut done = CutBack::default();
    // A crash inside an earlier cut-back leaves its temporary file; its name
    // holds "tfevents", which TensorBoard would read as an event file.
    if let Ok(rd) = std::fs::read_dir(dir) {
        for p in rd.filter_map(|e| e.ok().map(|e| e.path())) {
            let n = p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            if n.starts_with(".events.out.tfevents.") && n.contains(".tmp-") {
                std::fs::remove_file(&p).map_err(|source| TbError::Io { path: p.clone(), op: "remove", source })?;
            }
        }
    }
    for path in event_files(dir)? {
        let bytes = std::fs::read(&path).map_err(|source| TbError::Io { path: path.clone(), op: "read", source })?;
        let (events, torn) = parse_records(&bytes);
        let keep = |e: &Event| !matches!(e.what, Some(event::What::Summary(_))) || e.step <= max_step as i64;
        let kept: Vec<&Event> = events.iter().filter(|e| keep(e)).collect();
        let dropped = events.len() - kept.len();
        if dropped == 0 && torn.is_none() {
            continue;
        }
        done.dropped_events += dropped;
        if !kept.iter().any(|e| matches!(e.what, Some(event::What::Summary(_)))) {
            std::fs::remove_file(&path).map_err(|source| TbError::Io { path: path.clone(), op: "remove", source })?;
            done.removed += 1;
            continue;
        }
        let mut out = Vec::with_capacity(bytes.len());
        for e in kept {
            frame_record(&e.encode_to_vec(), &mut out);
        }
        colonav::checkpoint::write_atomic(&path, &out).map_err(|e| match e {
            colonav::checkpoint::CheckpointError::Io { path, op, source } => TbError::Io { path, op, source },
            other => TbError::Io { path: path.clone(), op: "rewrite", source: io::Error::other(other.to_string()) },
        })?;
        done.files += 1;
    }
    Ok(done)
}

/// An RGB8 strip `RGB | depth | RGB with the target` (`3·width × height`):
/// depth is drawn with colonav's depth colour map, the target
/// (pixel coordinates) as a green cross on the third panel.
pub fn frame_strip(width: usize, height: usize, rgb: &[u8], depth: &[f32], target: (f32, f32)) -> Vec<u8> {
    let (w, h) = (width, height);
    let depth_rgb = colonav::depth::colormap::colorize(depth, true);
    let mut marked = rgb.to_vec();
    let (tx, ty) = (target.0.round() as i64, target.1.round() as i64);
    let arm = (w.min(h) / 8).max(2) as i64;
    for d in -arm..=arm {
        for (x, y) in [(tx + d, ty), (tx, ty + d)] {
            if (0..w as i64).contains(&x) && (0..h as i64).contains(&y) {
                let i = 3 * (y as usize * w + x as usize);
                marked[i..i + 3].copy_from_slice(&[40, 255, 60]);
            }
        }
    }
    let mut strip = vec![0u8; 3 * 3 * w * h];
    for (k, p) in [rgb, depth_rgb.as_slice(), marked.as_slice()].iter().enumerate() {
        for y in 0..h {
            strip[3 * (y * 3 * w + k * w)..3 * (y * 3 * w + (k + 1) * w)].copy_from_slice(&p[3 * y * w..3 * (y + 1) * w]);
        }
    }
    strip
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("colonav-tb-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn scalar_steps(dir: &Path, tag: &str) -> Vec<(i64, f32)> {
        let mut out = Vec::new();
        for p in event_files(dir).unwrap() {
            let (events, torn) = parse_records(&std::fs::read(&p).unwrap());
            assert_eq!(torn, None);
            for e in events {
                if let Some(event::What::Summary(s)) = e.what {
                    for v in s.value {
                        if let (true, Some(summary::value::Kind::SimpleValue(x))) = (v.tag == tag, v.kind) {
                            out.push((e.step, x));
                        }
                    }
                }
            }
        }
        out
    }

    #[test]
    fn the_record_crc_is_tensorflows_masked_crc32c() {
        // CRC-32C("123456789") = 0xE3069283 (the standard check value).
        assert_eq!(crc32c::crc32c(b"123456789"), 0xE306_9283);
        let c = 0xE306_9283u32;
        assert_eq!(masked_crc(b"123456789"), ((c >> 15) | (c << 17)).wrapping_add(0xa282_ead8));
        let mut rec = Vec::new();
        frame_record(b"abc", &mut rec);
        assert_eq!(rec.len(), 8 + 4 + 3 + 4);
        assert_eq!(&rec[..8], &3u64.to_le_bytes());
        assert_eq!(&rec[12..15], b"abc");
    }

    #[test]
    fn events_round_trip_and_a_torn_tail_is_found() {
        let d = scratch("roundtrip");
        let mut w = TbWriter::create(&d).unwrap();
        for step in 1..=5u64 {
            w.scalars(step * 64, &[("train/a", step as f64), ("train/b", -0.5)]).unwrap();
        }
        w.image_rgb("frames/x", 320, 2, 1, &[255, 0, 0, 0, 255, 0]).unwrap();
        w.flush().unwrap();
        let path = w.path().to_path_buf();
        drop(w);
        assert_eq!(scalar_steps(&d, "train/a"), (1..=5).map(|s| (s * 64, s as f32)).collect::<Vec<_>>());
        let bytes = std::fs::read(&path).unwrap();
        let (events, torn) = parse_records(&bytes);
        assert_eq!((events.len(), torn), (7, None));
        assert!(matches!(&events[0].what, Some(event::What::FileVersion(v)) if v == "brain.Event:2"));
        for cut in [bytes.len() - 1, bytes.len() - 30, 13] {
            let (ev, torn) = parse_records(&bytes[..cut]);
            assert!(torn.is_some() && ev.len() < 7, "cut {cut}");
        }
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn cut_back_drops_later_steps_and_torn_records_so_a_resume_continues_the_curve() {
        let d = scratch("cut");
        let mut w = TbWriter::create(&d).unwrap();
        for step in 1..=8u64 {
            w.scalar("train/a", step * 10, step as f64).unwrap();
        }
        w.flush().unwrap();
        let path = w.path().to_path_buf();
        drop(w);
        // A crash tore the last record.
        let len = std::fs::metadata(&path).unwrap().len();
        OpenOptions::new().write(true).open(&path).unwrap().set_len(len - 3).unwrap();
        // And an earlier cut-back's temporary file, left by a crash.
        let leftover = d.join(format!(".{}.tmp-1-0", path.file_name().unwrap().to_string_lossy()));
        std::fs::write(&leftover, b"partial").unwrap();
        let c = cut_back(&d, 50).unwrap();
        assert!(!leftover.exists(), "the temporary file is removed");
        assert_eq!(c, CutBack { files: 1, dropped_events: 2, removed: 0 }, "steps 60, 70 dropped; 80 was torn");
        // The resumed run appends a new file from step 60 on.
        std::thread::sleep(std::time::Duration::from_millis(10));
        let mut w = TbWriter::create(&d).unwrap();
        for step in 6..=9u64 {
            w.scalar("train/a", step * 10, step as f64 + 0.5).unwrap();
        }
        drop(w);
        let got = scalar_steps(&d, "train/a");
        let steps: Vec<i64> = got.iter().map(|g| g.0).collect();
        assert_eq!(steps, (1..=9).map(|s| s * 10).collect::<Vec<_>>(), "every step once, in order");
        assert_eq!(got[5].1, 6.5);
        // Cutting back to 0 removes files with nothing left.
        let c = cut_back(&d, 0).unwrap();
        assert_eq!(c.removed, 2);
        assert!(event_files(&d).unwrap().is_empty());
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn the_strip_holds_rgb_depth_and_the_marked_target() {
        let (w, h) = (16, 8);
        let rgb: Vec<u8> = (0..w * h).flat_map(|i| [(i % 251) as u8, 10, 20]).collect();
        let depth: Vec<f32> = (0..w * h).map(|i| 10.0 + i as f32).collect();
        let s = frame_strip(w, h, &rgb, &depth, (4.0, 3.0));
        assert_eq!(s.len(), 3 * 3 * w * h);
        let px = |x: usize, y: usize| &s[3 * (y * 3 * w + x)..3 * (y * 3 * w + x) + 3];
        assert_eq!(px(5, 2), &rgb[3 * (2 * w + 5)..3 * (2 * w + 5) + 3], "panel 1 is the RGB frame");
        assert_eq!(px(2 * w + 4, 3), &[40, 255, 60], "panel 3 marks the target");
        assert_eq!(px(2 * w + 5, 2), &rgb[3 * (2 * w + 5)..3 * (2 * w + 5) + 3], "off the cross, panel 3 is the RGB frame");
        assert_ne!(px(w, 0), px(w + w - 1, h - 1), "panel 2 shows the depth ramp");
    }
}
