//! Reading the synthetic sets `colonav datagen` writes (RGB PNG + 16-bit depth
//! PNG per sample, `manifest.jsonl`, `dataset.json`) for training and evaluation.

use std::path::{Path, PathBuf};

use crate::datagen::{DatasetHeader, SampleRecord, decode_png_sized, read_header, read_manifest};

use super::error::DepthError;

/// An opened data set.
#[derive(Debug, Clone)]
pub struct DepthSet {
    /// Its directory.
    pub dir: PathBuf,
    /// `dataset.json`.
    pub header: DatasetHeader,
    /// `manifest.jsonl`, sorted by index.
    pub samples: Vec<SampleRecord>,
}

/// One sample: RGB8 `[h, w, 3]` and depth (mm) `[h, w]` (0 = invalid).
#[derive(Debug, Clone)]
pub struct Sample {
    /// Interleaved RGB.
    pub rgb: Vec<u8>,
    /// Depth in mm.
    pub depth_mm: Vec<f32>,
}

impl DepthSet {
    /// Opens `dir`; it must hold at least one sample. A family directory
    /// (`colonav datagen --family`: `family.json` and one set per colon in
    /// `colon-KKK/`) opens as one set: every colon's samples in colon order,
    /// their files relative to `dir`, the header the first colon's with the
    /// summed count (all colons share the camera and depth scale; checked).
    pub fn open(dir: &Path) -> Result<Self, DepthError> {
        if !dir.join("manifest.jsonl").exists() && dir.join("family.json").exists() {
            return Self::open_family(dir);
        }
        let header = read_header(dir)?;
        let mut samples = read_manifest(dir)?;
        samples.sort_by_key(|s| s.index);
        if samples.is_empty() {
            return Err(DepthError::format(dir.join("manifest.jsonl"), "no samples"));
        }
        Ok(Self { dir: dir.to_path_buf(), header, samples })
    }

    fn open_family(dir: &Path) -> Result<Self, DepthError> {
        let mut subdirs: Vec<PathBuf> = std::fs::read_dir(dir)
            .map_err(|e| DepthError::format(dir, format!("cannot list: {e}")))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.is_dir() && p.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.starts_with("colon-")))
            .collect();
        subdirs.sort();
        let mut merged: Option<Self> = None;
        for sub in &subdirs {
            let set = Self::open(sub)?;
            let name = sub.file_name().and_then(|n| n.to_str()).unwrap_or_default().to_string();
            let samples = set.samples.into_iter().map(|mut r| {
                r.rgb = format!("{name}/{}", r.rgb);
                r.depth = format!("{name}/{}", r.depth);
                r
            });
            match &mut merged {
                None => {
                    let mut header = set.header;
                    header.model = dir.file_name().and_then(|n| n.to_str()).unwrap_or("family").to_string();
                    merged = Some(Self { dir: dir.to_path_buf(), header, samples: samples.collect() });
                }
                Some(m) => {
                    let h = &set.header;
                    if (h.width, h.height, h.depth_scale_mm) != (m.header.width, m.header.height, m.header.depth_scale_mm) {
                        return Err(DepthError::format(sub.join("dataset.json"), "image size or depth scale differs from the family's first colon"));
                    }
                    m.header.count += h.count;
                    m.samples.extend(samples);
                }
            }
        }
        merged.ok_or_else(|| DepthError::format(dir, "family.json but no colon-* data sets"))
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// Always false for an opened set.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// Image size `(w, h)`.
    pub fn size(&self) -> (usize, usize) {
        (self.header.width as usize, self.header.height as usize)
    }

    /// Decodes sample `i` (by position in the manifest).
    pub fn load(&self, i: usize) -> Result<Sample, DepthError> {
        let rec = &self.samples[i];
        let (w, h) = self.size();
        let rgb_path = self.dir.join(&rec.rgb);
        let (rw, rh, rc, rgb) = decode_png_sized(&rgb_path, Some((w as u32, h as u32)))?;
        if (rw as usize, rh as usize, rc) != (w, h, 3) {
            return Err(DepthError::format(&rgb_path, format!("expected {w}x{h} RGB, got {rw}x{rh} with {rc} channels")));
        }
        let d_path = self.dir.join(&rec.depth);
        let (dw, dh, dc, d) = decode_png_sized(&d_path, Some((w as u32, h as u32)))?;
        if (dw as usize, dh as usize, dc) != (w, h, 1) {
            return Err(DepthError::format(&d_path, format!("expected {w}x{h} grey, got {dw}x{dh} with {dc} channels")));
        }
        let scale = self.header.depth_scale_mm;
        Ok(Sample {
            rgb: rgb.into_iter().map(|v| v as u8).collect(),
            depth_mm: d.into_iter().map(|v| v as f32 * scale).collect(),
        })
    }
}

/// Nearest-neighbour resize of a `[h, w]` map to `[s_h, s_w]` (pixel centres),
/// used for ground-truth depth so invalid (0) pixels stay invalid.
pub fn resize_nearest(v: &[f32], w: usize, h: usize, sw: usize, sh: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(sw * sh);
    for y in 0..sh {
        let sy = (((y as f64 + 0.5) * h as f64 / sh as f64) as usize).min(h - 1);
        for x in 0..sw {
            let sx = (((x as f64 + 0.5) * w as f64 / sw as f64) as usize).min(w - 1);
            out.push(v[sy * w + sx]);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_resize_keeps_values_and_identity() {
        let v: Vec<f32> = (0..12).map(|i| i as f32).collect();
        assert_eq!(resize_nearest(&v, 4, 3, 4, 3), v);
        let up = resize_nearest(&v, 4, 3, 8, 6);
        assert_eq!(up[0], 0.0);
        assert_eq!(up[8 * 6 - 1], 11.0);
        assert!(up.iter().all(|x| v.contains(x)));
    }
}
