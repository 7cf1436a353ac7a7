//! Episode videos: every step of one deterministic evaluation episode as one
//! frame of three panels — the tip camera's RGB | the depth the target came
//! from (DepthColNet's prediction with `nav.depth_source = "model"`, else the
//! ground truth; Turbo, near = red) | the RGB with the navigation overlay
//! (gate circle: green while open, red while closed; perceived target: yellow
//! cross; its truth, the ground-truth-depth target: cyan ring; centre: white).
//!
//! Written as GIF (the `gif` crate, one NeuQuant palette per frame) or MP4
//! (the system `ffmpeg`, which `scripts/setup.sh` installs), chosen by the
//! file's extension, to a temporary name renamed at the end (a crash leaves
//! no half-written video). Used by `colonav eval --video` and by
//! `train.video_every` (the video actor of the runtime, and a background
//! thread of the synchronous trainer).

use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

use anyhow::{Context, bail};
use colonav::config::ExperimentConfig;
use colonav::depth::colormap::colorize;
use colonav::depth::{DepthModel, OutputKind};
use colonav::nav::{DepthSource, NavTarget, half_diagonal};
use colonav::ppo::{ActOut, Policy};

/// The container a video is written in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VideoFormat {
    /// Animated GIF (always available).
    Gif,
    /// H.264 (or ffmpeg's default MP4 codec) through the system `ffmpeg`.
    Mp4,
}

impl VideoFormat {
    /// The format of `path` by its extension (`.gif`, `.mp4`).
    pub fn of(path: &Path) -> anyhow::Result<Self> {
        match path.extension().map(|e| e.to_string_lossy().to_ascii_lowercase()).as_deref() {
            Some("gif") => Ok(VideoFormat::Gif),
            Some("mp4") => Ok(VideoFormat::Mp4),
            _ => bail!("{}: a video file must end in .gif or .mp4", path.display()),
        }
    }
}

/// Upscale factor of the panels: the camera's frames (64×64 by default) are
/// enlarged by whole pixels to about 256 pixels on their longer side.
pub fn panel_scale(width: usize, height: usize) -> usize {
    (256 / width.max(height).max(1)).max(1)
}

/// What one frame shows, in camera pixels.
#[derive(Debug, Clone, Copy)]
pub struct Overlay {
    /// The perceived target (what the policy sees).
    pub target: (f32, f32),
    /// Its truth (the ground-truth-depth target).
    pub truth: (f32, f32),
    /// Gate radius, pixels: `nav.gate_threshold × half-diagonal`.
    pub gate_radius: f32,
    /// Whether the gate is open (the target inside the circle).
    pub gate_open: bool,
}

impl Overlay {
    /// The overlay of a frame with targets `target` and `truth` under `gate_threshold`.
    pub fn new(target: &NavTarget, truth: &NavTarget, gate_threshold: f32) -> Self {
        let r = gate_threshold * half_diagonal(target.width, target.height);
        let (cx, cy) = (target.width as f32 * 0.5, target.height as f32 * 0.5);
        let open = ((target.x - cx).powi(2) + (target.y - cy).powi(2)).sqrt() < r;
        Self { target: (target.x, target.y), truth: (truth.x, truth.y), gate_radius: r, gate_open: open }
    }
}

/// Composes one video frame `[h·s, 3·w·s]` RGB8 (`s` = [`panel_scale`]) from
/// the camera's RGB `[h, w, 3]`, the depth panel's RGB `[h, w, 3]` and the overlay.
pub fn compose(w: usize, h: usize, rgb: &[u8], depth_rgb: &[u8], overlay: &Overlay) -> Vec<u8> {
    let s = panel_scale(w, h);
    let (pw, ph) = (w * s, h * s);
    let width = 3 * pw;
    let mut out = vec![0u8; 3 * width * ph];
    for (panel, src) in [rgb, depth_rgb, rgb].into_iter().enumerate() {
        for y in 0..ph {
            for x in 0..pw {
                let i = 3 * ((y / s) * w + x / s);
                let o = 3 * (y * width + panel * pw + x);
                out[o..o + 3].copy_from_slice(&src[i..i + 3]);
            }
        }
    }
    // The overlay on the third panel, in scaled pixels (pixel centres at +0.5).
    let mut canvas = Canvas { buf: &mut out, width, x0: 2 * pw, w: pw, h: ph };
    let sc = |v: f32| v * s as f32;
    let (cx, cy) = (sc(w as f32 * 0.5), sc(h as f32 * 0.5));
    let gate = if overlay.gate_open { [40, 220, 60] } else { [230, 40, 40] };
    canvas.circle(cx, cy, sc(overlay.gate_radius), 1.2, gate);
    canvas.cross(cx, cy, 4.0, 1.0, [255, 255, 255]);
    canvas.circle(sc(overlay.truth.0), sc(overlay.truth.1), 5.0, 1.2, [0, 230, 255]);
    canvas.cross(sc(overlay.target.0), sc(overlay.target.1), 7.0, 1.5, [255, 230, 0]);
    // Dark separators between panels.
    for y in 0..ph {
        for px in [pw, 2 * pw] {
            for x in px.saturating_sub(1)..=px {
                let o = 3 * (y * width + x);
                out[o..o + 3].copy_from_slice(&[20, 20, 20]);
            }
        }
    }
    out
}

/// A panel of a frame buffer to draw on.
struct Canvas<'a> {
    buf: &'a mut [u8],
    width: usize,
    x0: usize,
    w: usize,
    h: usize,
}

impl Canvas<'_> {
    fn put(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as usize) < self.w && (y as usize) < self.h {
            let o = 3 * (y as usize * self.width + self.x0 + x as usize);
            self.buf[o..o + 3].copy_from_slice(&c);
        }
    }

    /// A ring of radius `r` and half-thickness `t` around `(cx, cy)`.
    fn circle(&mut self, cx: f32, cy: f32, r: f32, t: f32, c: [u8; 3]) {
        let (lo_x, hi_x) = ((cx - r - t).floor() as i64, (cx + r + t).ceil() as i64);
        let (lo_y, hi_y) = ((cy - r - t).floor() as i64, (cy + r + t).ceil() as i64);
        for y in lo_y..=hi_y {
            for x in lo_x..=hi_x {
                let d = ((x as f32 + 0.5 - cx).powi(2) + (y as f32 + 0.5 - cy).powi(2)).sqrt();
                if (d - r).abs() <= t {
                    self.put(x, y, c);
                }
            }
        }
    }

    /// A `+` of half-length `r` and half-thickness `t` at `(cx, cy)`.
    fn cross(&mut self, cx: f32, cy: f32, r: f32, t: f32, c: [u8; 3]) {
        let (lo, hi) = ((-r - t).floor() as i64, (r + t).ceil() as i64);
        for d in lo..=hi {
            for e in (-t.ceil() as i64)..=(t.ceil() as i64) {
                let (x, y) = ((cx + d as f32).floor() as i64, (cy + e as f32).floor() as i64);
                self.put(x, y, c);
                let (x, y) = ((cx + e as f32).floor() as i64, (cy + d as f32).floor() as i64);
                self.put(x, y, c);
            }
        }
    }
}

/// Receives a video's frames (all of one size) and writes the file.
pub struct VideoWriter {
    path: PathBuf,
    tmp: PathBuf,
    width: usize,
    height: usize,
    frames: u64,
    sink: Sink,
}

enum Sink {
    Gif(Box<gif::Encoder<BufWriter<std::fs::File>>>, u16),
    Mp4(Child),
}

impl VideoWriter {
    /// Starts `path` (`.gif` or `.mp4`) for frames of `width × height` shown
    /// for `frame_s` seconds each.
    pub fn create(path: &Path, width: usize, height: usize, frame_s: f32) -> anyhow::Result<Self> {
        let format = VideoFormat::of(path)?;
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        }
        let tmp = path.with_extension(format!("{}.tmp", path.extension().unwrap_or_default().to_string_lossy()));
        let sink = match format {
            VideoFormat::Gif => {
                let (w, h) = (u16::try_from(width), u16::try_from(height));
                let (Ok(w), Ok(h)) = (w, h) else { bail!("{}: {width}×{height} is too large for a GIF", path.display()) };
                let file = std::fs::File::create(&tmp).with_context(|| format!("cannot create {}", tmp.display()))?;
                let mut enc = gif::Encoder::new(BufWriter::new(file), w, h, &[]).with_context(|| format!("writing {}", path.display()))?;
                enc.set_repeat(gif::Repeat::Infinite).with_context(|| format!("writing {}", path.display()))?;
                let delay = (frame_s * 100.0).round().clamp(2.0, 65535.0) as u16;
                Sink::Gif(Box::new(enc), delay)
            }
            VideoFormat::Mp4 => {
                let fps = format!("{:.4}", 1.0 / frame_s.max(1e-3));
                let child = Command::new("ffmpeg")
                    .args(["-hide_banner", "-loglevel", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24"])
                    .args(["-s", &format!("{width}x{height}"), "-framerate", &fps, "-i", "-"])
                    .args(["-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-pix_fmt", "yuv420p", "-movflags", "+faststart", "-f", "mp4"])
                    .arg(&tmp)
                    .stdin(Stdio::piped())
                    .stdout(Stdio::null())
                    .stderr(Stdio::piped())
                    .spawn();
                match child {
                    Ok(c) => Sink::Mp4(c),
                    Err(e) if e.kind() == std::io::ErrorKind::NotFound => bail!(
                        "{}: writing MP4 needs `ffmpeg` on the PATH (bash scripts/setup.sh installs it); or write a .gif",
                        path.display()
                    ),
                    Err(e) => return Err(e).with_context(|| format!("{}: cannot start ffmpeg", path.display())),
                }
            }
        };
        Ok(Self { path: path.to_path_buf(), tmp, width, height, frames: 0, sink })
    }

    /// Appends one RGB8 frame `[height, width, 3]`.
    pub fn push(&mut self, rgb: &[u8]) -> anyhow::Result<()> {
        anyhow::ensure!(rgb.len() == 3 * self.width * self.height, "video frame of {} bytes, expected {}", rgb.len(), 3 * self.width * self.height);
        match &mut self.sink {
            Sink::Gif(enc, delay) => {
                let mut frame = gif::Frame::from_rgb_speed(self.width as u16, self.height as u16, rgb, 20);
                frame.delay = *delay;
                enc.write_frame(&frame).with_context(|| format!("writing {}", self.path.display()))?;
            }
            Sink::Mp4(child) => {
                let stdin = child.stdin.as_mut().context("ffmpeg's input is closed")?;
                if let Err(e) = stdin.write_all(rgb) {
                    let why = ffmpeg_error(child);
                    bail!("{}: ffmpeg stopped ({e}){why}", self.path.display());
                }
            }
        }
        self.frames += 1;
        Ok(())
    }

    /// Finishes the file (atomically renamed into place); returns the frame count.
    pub fn finish(self) -> anyhow::Result<u64> {
        let Self { path, tmp, frames, sink, .. } = self;
        match sink {
            Sink::Gif(enc, _) => {
                let file = enc.into_inner().with_context(|| format!("writing {}", path.display()))?;
                let file = file.into_inner().map_err(|e| anyhow::anyhow!("writing {}: {}", path.display(), e.error()))?;
                file.sync_all().ok();
            }
            Sink::Mp4(mut child) => {
                drop(child.stdin.take());
                let status = child.wait().context("waiting for ffmpeg")?;
                if !status.success() {
                    let why = ffmpeg_error(&mut child);
                    let _ = std::fs::remove_file(&tmp);
                    bail!("{}: ffmpeg failed ({status}){why}", path.display());
                }
            }
        }
        std::fs::rename(&tmp, &path).with_context(|| format!("cannot move {} to {}", tmp.display(), path.display()))?;
        Ok(frames)
    }
}

fn ffmpeg_error(child: &mut Child) -> String {
    let mut text = String::new();
    if let Some(mut e) = child.stderr.take() {
        use std::io::Read;
        let _ = e.read_to_string(&mut text);
    }
    let line = text.lines().map(str::trim).filter(|l| !l.is_empty()).last().unwrap_or("").to_string();
    if line.is_empty() { String::new() } else { format!(": {line}") }
}

/// What a recorded episode was.
#[derive(Debug, Clone, PartialEq)]
pub struct Recorded {
    /// Frames written (= steps of the episode).
    pub frames: u64,
    /// Whether the episode reached the end of the colon.
    pub success: bool,
}

/// Records episode 0 of `colonav::train::evaluate_with(cfg, 1, seed, ..)`
/// (the policy's mean action) into `path`: one frame per step.
pub fn record_episode(cfg: &ExperimentConfig, policy: &mut Policy, seed: u64, path: &Path) -> anyhow::Result<Recorded> {
    // The same packed engine, precision and head size as the navigation
    // itself (`colonav::perception::DepthNet`): the middle panel is the depth
    // the target came from.
    let net = match (cfg.nav.depth_source, &cfg.nav.depth_weights) {
        (DepthSource::Model, Some(w)) => Some(colonav::perception::DepthNet::new(&DepthModel::load(w)?, &cfg.nav)?),
        _ => None,
    };
    let mut ws = colonav::depth::engine::Workspace::default();
    let (w, h) = (cfg.camera.width as usize, cfg.camera.height as usize);
    let s = panel_scale(w, h);
    let mut writer = VideoWriter::create(path, 3 * w * s, h * s, cfg.robot.dt_s)?;
    let mut out = ActOut::default();
    let mut pred = vec![0.0f32; w * h];
    let mut failure: Option<anyhow::Error> = None;
    let run = colonav::train::evaluate_with(cfg, 1, seed, 0, &mut |task, _| {
        let (rgb, depth) = task.frame();
        let depth_rgb = match &net {
            Some(net) => {
                net.engine.predict(&[rgb], w, h, &mut pred, &mut ws);
                colorize(&pred, net.output == OutputKind::Depth)
            }
            None => colorize(depth, true),
        };
        let frame = compose(w, h, rgb, &depth_rgb, &Overlay::new(task.target(), task.truth(), cfg.nav.gate_threshold));
        if let Err(e) = writer.push(&frame) {
            failure = Some(e);
            return Err(colonav::train::TrainError::Incompatible("the video could not be written".into()));
        }
        policy.act_deterministic(&task.observation(), &mut out)?;
        Ok([out.actions[0], out.actions[1], out.actions[2]])
    });
    if let Some(e) = failure {
        return Err(e);
    }
    let run = run?;
    let frames = writer.finish()?;
    Ok(Recorded { frames, success: run.summary.success_rate.mean > 0.5 })
}

/// Where `train.video_every` puts the video of update `u`: `videos/update-<u>.gif`.
pub fn update_video_path(run_dir: &Path, updates: u64) -> PathBuf {
    run_dir.join("videos").join(format!("update-{updates:07}.gif"))
}

/// The episode start every `train.video_every` video of a run shows (the same
/// one each time, so the videos show what training changed).
pub fn training_video_seed(cfg: &ExperimentConfig) -> u64 {
    colonav::train::derive_seed(cfg.seed, "video", 0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_are_three_scaled_panels_with_the_overlay_on_the_third() {
        let (w, h) = (8, 8);
        let rgb = vec![100u8; 3 * w * h];
        let depth = vec![50u8; 3 * w * h];
        let t = NavTarget::centre(8, 8, colonav::nav::TargetSource::DepthLevel, 0);
        let f = compose(w, h, &rgb, &depth, &Overlay::new(&t, &t, 0.35));
        let s = panel_scale(w, h);
        assert_eq!(s, 32);
        assert_eq!(f.len(), 3 * (3 * w * s) * (h * s));
        let px = |x: usize, y: usize| &f[3 * (y * 3 * w * s + x)..3 * (y * 3 * w * s + x) + 3];
        assert_eq!(px(10, 10), [100, 100, 100], "RGB panel untouched");
        assert_eq!(px(w * s + 10, 10), [50, 50, 50], "depth panel");
        // The perceived target's cross sits at the centre of the third panel, drawn over the centre mark.
        let c = (2 * w * s + w * s / 2, h * s / 2);
        assert_eq!(px(c.0 + 6, c.1), [255, 230, 0]);
        // The gate circle (target at the centre: open, green) at radius 0.35 × half-diagonal.
        let r = (0.35 * half_diagonal(8, 8) * s as f32) as usize;
        assert_eq!(px(c.0, c.1 - r), [40, 220, 60]);
        assert_eq!(px(2 * w * s + 5, 5), [100, 100, 100], "outside the overlay the RGB shows");
    }

    #[test]
    fn the_format_follows_the_extension() {
        assert_eq!(VideoFormat::of(Path::new("a/b.GIF")).unwrap(), VideoFormat::Gif);
        assert_eq!(VideoFormat::of(Path::new("b.mp4")).unwrap(), VideoFormat::Mp4);
        let e = VideoFormat::of(Path::new("b.avi")).unwrap_err().to_string();
        assert!(e.contains(".gif or .mp4"), "{e}");
    }

    #[test]
    fn a_gif_decodes_with_every_frame() {
        let dir = std::env::temp_dir().join(format!("colonav-video-{}", std::process::id()));
        let path = dir.join("v.gif");
        let mut v = VideoWriter::create(&path, 12, 6, 0.1).unwrap();
        for k in 0..5u8 {
            v.push(&vec![40 * k; 3 * 12 * 6]).unwrap();
        }
        assert_eq!(v.finish().unwrap(), 5);
        let mut opts = gif::DecodeOptions::new();
        opts.set_color_output(gif::ColorOutput::RGBA);
        let mut dec = opts.read_info(std::fs::File::open(&path).unwrap()).unwrap();
        let mut n = 0;
        while let Some(f) = dec.read_next_frame().unwrap() {
            assert_eq!((f.width, f.height, f.delay), (12, 6, 10));
            n += 1;
        }
        assert_eq!(n, 5);
        assert!(!path.with_extension("gif.tmp").exists());
        std::fs::remove_dir_all(&dir).ok();
    }
}
