//! `colonav render`: one view of a colon model, RGB and depth side by side.

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;
use colonav::datagen::{encode_rgb_png, write_atomic};
use colonav::sim::camera::{CameraPose, Renderer};
use colonav::sim::colon::ColonModel;
use glam::{Mat3, Quat};

/// Arguments of `colonav render`.
#[derive(Debug, Args)]
pub struct RenderArgs {
    // The colon (overrides the config's [colon]).
    #[command(flatten)]
    colon: super::colon::ColonArgs,
    /// Where along the colon, as a fraction of the centerline length in [0, 1].
    #[arg(long, default_value_t = 0.3, value_parser = parse_fraction)]
    at: f32,
    /// Output PNG (RGB on the left, depth on the right, near = bright).
    #[arg(long)]
    out: PathBuf,
    /// Experiment config (camera settings); defaults if omitted.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Image width in pixels (overrides camera.width).
    #[arg(long, default_value_t = 256)]
    width: u32,
    /// Image height in pixels (overrides camera.height).
    #[arg(long, default_value_t = 256)]
    height: u32,
}

fn parse_fraction(s: &str) -> Result<f32, String> {
    let v: f32 = s.parse().map_err(|_| format!("`{s}` is not a number"))?;
    if (0.0..=1.0).contains(&v) { Ok(v) } else { Err(format!("{v} is outside [0, 1]")) }
}

/// Renders the centerline view at `--at` and writes the side-by-side PNG.
pub fn run(a: RenderArgs) -> anyhow::Result<()> {
    let mut cfg = super::load_config(a.config.as_deref(), &[])?;
    super::override_resolution(&mut cfg, Some(a.width), Some(a.height))?;
    a.colon.apply(&mut cfg)?;
    let name = cfg.colon.label();
    let model = ColonModel::from_config(&cfg.colon, Path::new(""))?;
    let s = a.at * model.length();
    let f = model.frame_at(s);
    let pose = CameraPose {
        position: f.pos,
        rotation: Quat::from_mat3(&Mat3::from_cols(f.normal, f.binormal, f.tangent)),
    };
    let (w, h) = (cfg.camera.width as usize, cfg.camera.height as usize);
    let mut rgb = vec![0u8; 3 * w * h];
    let mut depth = vec![0f32; w * h];
    Renderer::new().render(&model, &pose, &cfg.camera, &mut rgb, &mut depth)?;
    let side = side_by_side(w, h, &rgb, &depth, cfg.camera.far_mm);
    let out = super::ensure_parent(&a.out)?;
    write_atomic(&out, &encode_rgb_png((2 * w) as u32, h as u32, &side)).with_context(|| format!("writing {}", out.display()))?;
    let centre = depth[(h / 2) * w + w / 2];
    outln!("{name} at s = {s:.1} mm of {:.1} mm: centre depth {centre:.1} mm -> {}", model.length(), out.display());
    Ok(())
}

/// RGB and a grey depth visualisation (log scale, near = bright) side by side.
fn side_by_side(w: usize, h: usize, rgb: &[u8], depth: &[f32], far: f32) -> Vec<u8> {
    let mut out = vec![0u8; 2 * 3 * w * h];
    let (lo, hi) = (1.0f32.ln(), far.max(2.0).ln());
    for y in 0..h {
        for x in 0..w {
            let src = 3 * (y * w + x);
            let dst = 3 * (y * 2 * w + x);
            out[dst..dst + 3].copy_from_slice(&rgb[src..src + 3]);
            let d = depth[y * w + x].max(1.0).ln();
            let v = (255.0 * (1.0 - (d - lo) / (hi - lo))).clamp(0.0, 255.0) as u8;
            let dst = 3 * (y * 2 * w + w + x);
            out[dst..dst + 3].copy_from_slice(&[v, v, v]);
        }
    }
    out
}
