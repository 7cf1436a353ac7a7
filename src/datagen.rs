//! Synthetic depth data, as the paper's Replicator set: views from randomised
//! start poses along the lumen, with randomised light intensity and field of
//! view, each with its ground-truth depth.
//!
//! A data set is a directory:
//! - `dataset.json` — what it is: model, count, seed, resolution, depth scale, config;
//! - `rgb/NNNNNN.png` — 8-bit RGB;
//! - `depth/NNNNNN.png` — 16-bit grey, `depth_mm = value · depth_scale_mm`;
//! - `manifest.jsonl` — one [`SampleRecord`] per line, sorted by index once complete.
//!
//! Sample `i` depends only on `(seed, i)`, so the set is deterministic per seed
//! and can be produced in any order or in parallel. Each image is written to a
//! temporary name and renamed, and its manifest line is appended only after
//! both files exist, so an interrupted run leaves no half files and resumes
//! where it stopped.

use std::fs::{self, File, OpenOptions};
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};

use glam::{Quat, Vec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::config::{CameraConfig, DatagenConfig};
use crate::sim::camera::{CameraPose, RenderError, Renderer};
use crate::sim::colon::ColonModel;

/// Metres of depth per 16-bit step: `depth_mm = value · DEPTH_SCALE_MM` (0.01 mm; max 655 mm).
pub const DEPTH_SCALE_MM: f32 = 0.01;

/// Errors of data-set generation and reading.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A file exists but its content is not what it should be.
    #[error("{path}: {message}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The renderer refused the request.
    #[error("render: {0}")]
    Render(#[from] RenderError),
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> DatasetError + '_ {
    move |source| DatasetError::Io { path: path.to_path_buf(), source }
}

/// The header of a data set (`dataset.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DatasetHeader {
    /// File format version of the data set.
    pub format: u32,
    /// Label of the colon model the views come from (`c0`, `c1`, `c2`, or a
    /// procedural or imported model's name; see `ColonConfig::label`).
    pub model: String,
    /// Number of samples in the complete set.
    pub count: usize,
    /// Seed of the randomisation.
    pub seed: u64,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// `depth_mm = png_value · depth_scale_mm`.
    pub depth_scale_mm: f32,
    /// The camera settings (FOV and light are overridden per sample).
    pub camera: CameraConfig,
    /// The randomisation ranges.
    pub datagen: DatagenConfig,
}

/// Current data-set format version.
pub const DATASET_FORMAT: u32 = 1;

/// One sample's randomised parameters and files (a line of `manifest.jsonl`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SampleRecord {
    /// Sample index, `0..count`.
    pub index: usize,
    /// Seed of the data set.
    pub seed: u64,
    /// Label of the colon model.
    pub model: String,
    /// Arc length of the view's centerline station, mm.
    pub s_mm: f32,
    /// Camera position, mm.
    pub position: [f32; 3],
    /// Camera rotation (camera-to-world) as a quaternion `[x, y, z, w]`.
    pub rotation: [f32; 4],
    /// Light intensity of this view.
    pub light_intensity: f32,
    /// Horizontal FOV of this view, degrees.
    pub fov_deg: f32,
    /// RGB file, relative to the data-set directory.
    pub rgb: String,
    /// Depth file, relative to the data-set directory.
    pub depth: String,
}

/// Randomised view parameters of one sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SampleView {
    /// Arc length of the centerline station, mm.
    pub s_mm: f32,
    /// The camera pose.
    pub pose: CameraPose,
    /// Light intensity.
    pub light_intensity: f32,
    /// Horizontal FOV, degrees.
    pub fov_deg: f32,
}

/// The randomised view of sample `index` of the set with `seed`:
/// a uniform station `s` in `[margin, L_c − margin]`, an offset from the
/// centerline uniform in a disc of `max_offset_frac · r_min(s)`, a view
/// direction tilted from the tangent by up to `max_tilt_deg` (uniform azimuth),
/// a uniform roll, and light intensity and FOV uniform in their ranges.
/// Depends only on `(seed, index)` (ChaCha8 stream `index`).
pub fn sample_view(model: &ColonModel, cfg: &DatagenConfig, seed: u64, index: usize) -> SampleView {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(index as u64);
    let len = model.length();
    let margin = cfg.end_margin_mm.min(0.45 * len);
    let s = rng.random_range(margin..=len - margin);
    let frame = model.frame_at(s);
    let r = model.radius.min_radius(s) * cfg.max_offset_frac;
    let rho = r * rng.random::<f32>().sqrt();
    let phi = rng.random_range(0.0..std::f32::consts::TAU);
    let position = frame.point_at(rho, phi);
    let tilt = rng.random_range(0.0..=cfg.max_tilt_deg).to_radians();
    let azimuth = rng.random_range(0.0..std::f32::consts::TAU);
    let roll = rng.random_range(0.0..std::f32::consts::TAU);
    let base = Quat::from_mat3(&glam::Mat3::from_cols(frame.normal, frame.binormal, frame.tangent));
    let local_tilt = Quat::from_axis_angle(Vec3::new(azimuth.cos(), azimuth.sin(), 0.0), tilt);
    let rotation = (base * local_tilt * Quat::from_rotation_z(roll)).normalize();
    let light_intensity = rng.random_range(cfg.light_range[0]..=cfg.light_range[1]);
    let fov_deg = rng.random_range(cfg.fov_range_deg[0]..=cfg.fov_range_deg[1]);
    SampleView { s_mm: s, pose: CameraPose { position, rotation }, light_intensity, fov_deg }
}

/// Writes and reads one data set directory.
pub struct DatasetWriter {
    dir: PathBuf,
    header: DatasetHeader,
    done: Vec<bool>,
}

impl DatasetWriter {
    /// Opens `dir` for `header`: creates it, or resumes it if it holds the
    /// same set (same model, seed, resolution and ranges; `count` may grow).
    /// A manifest line cut by a crash is dropped; samples whose files are
    /// missing are redone.
    pub fn open(dir: &Path, header: DatasetHeader) -> Result<Self, DatasetError> {
        fs::create_dir_all(dir.join("rgb")).map_err(io_err(dir))?;
        fs::create_dir_all(dir.join("depth")).map_err(io_err(dir))?;
        let head_path = dir.join("dataset.json");
        if head_path.exists() {
            let old = read_header(dir)?;
            let same = DatasetHeader { count: header.count, ..old.clone() } == header;
            if !same {
                return Err(DatasetError::Invalid {
                    path: head_path,
                    message: format!(
                        "holds a different data set (model {}, seed {}, {}×{}); use another --out directory",
                        old.model, old.seed, old.width, old.height
                    ),
                });
            }
        }
        write_atomic(&head_path, serde_json::to_string_pretty(&header).expect("header serialises").as_bytes())?;
        let mut done = vec![false; header.count];
        let records = read_manifest_lenient(dir)?;
        let mut kept = Vec::new();
        for rec in records {
            if rec.index < header.count && dir.join(&rec.rgb).exists() && dir.join(&rec.depth).exists() && !done[rec.index] {
                done[rec.index] = true;
                kept.push(rec);
            }
        }
        // Rewrite the manifest without torn or stale lines.
        write_manifest(dir, &kept)?;
        Ok(Self { dir: dir.to_path_buf(), header, done })
    }

    /// Indices still to be produced, in order.
    pub fn pending(&self) -> Vec<usize> {
        (0..self.header.count).filter(|&i| !self.done[i]).collect()
    }

    /// The header of the set.
    pub fn header(&self) -> &DatasetHeader {
        &self.header
    }

    /// Writes the images of a rendered sample atomically. Touches only that
    /// sample's files, so workers may call it in parallel; follow it with
    /// [`Self::append`] once it returned.
    pub fn write_images(dir: &Path, header: &DatasetHeader, rec: &SampleRecord, rgb: &[u8], depth: &[f32]) -> Result<(), DatasetError> {
        let (w, h) = (header.width, header.height);
        write_atomic(&dir.join(&rec.rgb), &encode_rgb_png(w, h, rgb))?;
        write_atomic(&dir.join(&rec.depth), &encode_depth_png(w, h, depth, header.depth_scale_mm))
    }

    /// Appends the manifest line of a sample whose images are written.
    pub fn append(&mut self, rec: &SampleRecord) -> Result<(), DatasetError> {
        let path = self.dir.join("manifest.jsonl");
        let mut f = OpenOptions::new().create(true).append(true).open(&path).map_err(io_err(&path))?;
        let line = serde_json::to_string(rec).expect("record serialises");
        writeln!(f, "{line}").map_err(io_err(&path))?;
        self.done[rec.index] = true;
        Ok(())
    }

    /// The data-set directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Sorts the manifest by index (atomically) once every sample is done.
    pub fn finish(&self) -> Result<(), DatasetError> {
        let mut recs = read_manifest_lenient(&self.dir)?;
        recs.sort_by_key(|r| r.index);
        write_manifest(&self.dir, &recs)
    }
}

/// Renders sample `index` into `rgb` / `depth` and returns its record.
pub fn render_sample(
    model: &ColonModel,
    model_name: &str,
    header: &DatasetHeader,
    renderer: &mut Renderer,
    index: usize,
    rgb: &mut [u8],
    depth: &mut [f32],
) -> Result<SampleRecord, DatasetError> {
    let view = sample_view(model, &header.datagen, header.seed, index);
    let cam = CameraConfig {
        width: header.width,
        height: header.height,
        fov_deg: view.fov_deg,
        light_intensity: view.light_intensity,
        ..header.camera.clone()
    };
    renderer.render(model, &view.pose, &cam, rgb, depth)?;
    let q = view.pose.rotation;
    Ok(SampleRecord {
        index,
        seed: header.seed,
        model: model_name.to_string(),
        s_mm: view.s_mm,
        position: view.pose.position.to_array(),
        rotation: [q.x, q.y, q.z, q.w],
        light_intensity: view.light_intensity,
        fov_deg: view.fov_deg,
        rgb: format!("rgb/{index:06}.png"),
        depth: format!("depth/{index:06}.png"),
    })
}

/// Reads `dataset.json`.
pub fn read_header(dir: &Path) -> Result<DatasetHeader, DatasetError> {
    let path = dir.join("dataset.json");
    let text = fs::read_to_string(&path).map_err(io_err(&path))?;
    serde_json::from_str(&text).map_err(|e| DatasetError::Invalid { path, message: format!("not a colonav data-set header: {e}") })
}

/// Reads `manifest.jsonl` strictly: every line must parse.
pub fn read_manifest(dir: &Path) -> Result<Vec<SampleRecord>, DatasetError> {
    let path = dir.join("manifest.jsonl");
    let f = File::open(&path).map_err(io_err(&path))?;
    let mut out = Vec::new();
    for (i, line) in BufReader::new(f).lines().enumerate() {
        let line = line.map_err(io_err(&path))?;
        if line.trim().is_empty() {
            continue;
        }
        out.push(serde_json::from_str(&line).map_err(|e| DatasetError::Invalid {
            path: path.clone(),
            message: format!("line {}: {e}", i + 1),
        })?);
    }
    Ok(out)
}

/// Reads `manifest.jsonl`, skipping lines that do not parse (a line torn by a crash).
fn read_manifest_lenient(dir: &Path) -> Result<Vec<SampleRecord>, DatasetError> {
    let path = dir.join("manifest.jsonl");
    let text = match fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(DatasetError::Io { path, source: e }),
    };
    Ok(text.lines().filter_map(|l| serde_json::from_str(l).ok()).collect())
}

fn write_manifest(dir: &Path, recs: &[SampleRecord]) -> Result<(), DatasetError> {
    let mut buf = Vec::new();
    for r in recs {
        buf.extend_from_slice(serde_json::to_string(r).expect("record serialises").as_bytes());
        buf.push(b'\n');
    }
    write_atomic(&dir.join("manifest.jsonl"), &buf)
}

/// Writes `bytes` to `path` via a uniquely named temporary file in the same
/// directory, fsync and rename ([`crate::checkpoint::write_atomic`], the one
/// implementation of crash-safe writes).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), DatasetError> {
    crate::checkpoint::write_atomic(path, bytes).map_err(|e| match e {
        crate::checkpoint::CheckpointError::Io { path, source, .. } => DatasetError::Io { path, source },
        other => DatasetError::Invalid { path: path.to_path_buf(), message: other.to_string() },
    })
}

/// PNG bytes of a row-major RGB8 image.
pub fn encode_rgb_png(width: u32, height: u32, rgb: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, width, height);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header().expect("png header to memory");
        w.write_image_data(rgb).expect("png data to memory");
    }
    out
}

/// PNG bytes of a depth map as 16-bit grey: `value = round(depth_mm / scale)`,
/// saturated to `[0, 65535]`; non-finite depth is stored as 0 (invalid).
pub fn encode_depth_png(width: u32, height: u32, depth: &[f32], scale_mm: f32) -> Vec<u8> {
    let mut data = Vec::with_capacity(depth.len() * 2);
    for &d in depth {
        let v = if d.is_finite() { (d / scale_mm).round().clamp(0.0, 65535.0) as u16 } else { 0 };
        data.extend_from_slice(&v.to_be_bytes());
    }
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, width, height);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(png::BitDepth::Sixteen);
        let mut w = enc.write_header().expect("png header to memory");
        w.write_image_data(&data).expect("png data to memory");
    }
    out
}

/// Decodes a PNG file into `(width, height, channels, 8- or 16-bit samples as u16)`.
pub fn decode_png(path: &Path) -> Result<(u32, u32, usize, Vec<u16>), DatasetError> {
    decode_png_sized(path, None)
}

/// The largest decoded image [`decode_png`] accepts, bytes (a 4096 × 4096
/// RGB image with 16-bit samples; far above any view colonav renders).
pub const PNG_MAX_DECODED_BYTES: usize = 4096 * 4096 * 3 * 2;

/// [`decode_png`], refusing before decoding a file whose header declares
/// other dimensions than `expect` (`width, height`), or a decoded size above
/// [`PNG_MAX_DECODED_BYTES`]: a forged header cannot make it allocate more
/// than the image it should hold.
pub fn decode_png_sized(path: &Path, expect: Option<(u32, u32)>) -> Result<(u32, u32, usize, Vec<u16>), DatasetError> {
    let f = File::open(path).map_err(io_err(path))?;
    let dec = png::Decoder::new(BufReader::new(f));
    let invalid = |m: String| DatasetError::Invalid { path: path.to_path_buf(), message: m };
    let mut reader = dec.read_info().map_err(|e| invalid(format!("not a PNG: {e}")))?;
    let (w, h) = (reader.info().width, reader.info().height);
    if let Some((ew, eh)) = expect.filter(|&e| e != (w, h)) {
        return Err(invalid(format!("expected a {ew}x{eh} image, the file declares {w}x{h}")));
    }
    let size = reader.output_buffer_size().filter(|&n| n <= PNG_MAX_DECODED_BYTES).ok_or_else(|| {
        invalid(format!("PNG declares {w}x{h}: larger than the {} MB this reader decodes", PNG_MAX_DECODED_BYTES >> 20))
    })?;
    let mut buf = vec![0; size];
    let info = reader.next_frame(&mut buf).map_err(|e| invalid(format!("corrupt PNG: {e}")))?;
    let channels = info.color_type.samples();
    let data = match info.bit_depth {
        png::BitDepth::Eight => buf[..info.buffer_size()].iter().map(|&b| b as u16).collect(),
        png::BitDepth::Sixteen => buf[..info.buffer_size()].chunks_exact(2).map(|c| u16::from_be_bytes([c[0], c[1]])).collect(),
        d => return Err(invalid(format!("unsupported bit depth {d:?}"))),
    };
    Ok((info.width, info.height, channels, data))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ColonModelName;

    #[test]
    fn views_are_deterministic_per_seed_and_index() {
        let m = ColonModel::builtin(ColonModelName::C0);
        let cfg = DatagenConfig::default();
        assert_eq!(sample_view(&m, &cfg, 3, 17), sample_view(&m, &cfg, 3, 17));
        assert_ne!(sample_view(&m, &cfg, 3, 17), sample_view(&m, &cfg, 4, 17));
        assert_ne!(sample_view(&m, &cfg, 3, 17), sample_view(&m, &cfg, 3, 18));
    }

    #[test]
    fn views_stay_inside_the_lumen_and_within_ranges() {
        let m = ColonModel::builtin(ColonModelName::C1);
        let cfg = DatagenConfig::default();
        for i in 0..200 {
            let v = sample_view(&m, &cfg, 0, i);
            assert!(m.wall_clearance(v.pose.position, Some(v.s_mm)) > 5.0, "sample {i}");
            assert!((cfg.light_range[0]..=cfg.light_range[1]).contains(&v.light_intensity));
            assert!((cfg.fov_range_deg[0]..=cfg.fov_range_deg[1]).contains(&v.fov_deg));
            let tangent = m.frame_at(v.s_mm).tangent;
            let tilt = (v.pose.rotation * Vec3::Z).dot(tangent).clamp(-1.0, 1.0).acos().to_degrees();
            assert!(tilt <= cfg.max_tilt_deg + 0.01, "sample {i}: tilt {tilt}");
        }
    }

    #[test]
    fn depth_png_round_trips_at_its_scale() {
        let dir = std::env::temp_dir().join(format!("colonav-depthpng-{}", std::process::id()));
        fs::create_dir_all(&dir).unwrap();
        let depth = [0.0, 12.345, 299.99, f32::NAN, 700.0, 1.0, 2.0, 3.0];
        let p = dir.join("d.png");
        write_atomic(&p, &encode_depth_png(4, 2, &depth, DEPTH_SCALE_MM)).unwrap();
        let (w, h, c, data) = decode_png(&p).unwrap();
        assert_eq!((w, h, c), (4, 2, 1));
        assert!((data[1] as f32 * DEPTH_SCALE_MM - 12.345).abs() <= 0.005 + 1e-4);
        assert_eq!(data[3], 0, "NaN is stored as invalid 0");
        assert_eq!(data[4], 65535, "saturates");
        fs::remove_dir_all(&dir).ok();
    }
}
