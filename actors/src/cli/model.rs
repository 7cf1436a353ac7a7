//! `colonav inspect-model` and `colonav export-model`: what a colon model is,
//! and its wall mesh as a file.

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;
use colonav::config::ColonSource;
use colonav::datagen::{encode_rgb_png, write_atomic};
use colonav::sim::colon::{ColonModel, max_radius};
use colonav::sim::import::{CenterlineSource, ImportReport, import_model, write_mesh_file};
use colonav::sim::preview::top_down_view;

use super::colon::{ColonSpec, MeshOptions, colon_config};

/// Which model a `MODEL` argument names, and how to read a bare mesh file
/// (the same forms and options as `--model` of the other commands).
#[derive(Debug, Args)]
pub struct ModelArg {
    /// A built-in name (c0, c1, c2), an experiment config (.toml: its [colon]
    /// section) or a mesh file (.obj, .stl, .ply).
    #[arg(value_parser = super::colon::parse_spec)]
    model: ColonSpec,
    #[command(flatten)]
    mesh: MeshOptions,
}

/// Arguments of `colonav inspect-model`.
#[derive(Debug, Args)]
pub struct InspectModelArgs {
    #[command(flatten)]
    model: ModelArg,
    /// Where to write the top-down PNG (default: `<model>-top.png`).
    #[arg(long)]
    png: Option<PathBuf>,
    /// Longer side of the PNG, pixels.
    #[arg(long, default_value_t = 800, value_parser = clap::value_parser!(u32).range(64..=8192))]
    size: u32,
}

/// Arguments of `colonav export-model`.
#[derive(Debug, Args)]
pub struct ExportModelArgs {
    #[command(flatten)]
    model: ModelArg,
    /// Output mesh file: .obj, .stl (binary) or .ply (binary).
    #[arg(long)]
    out: PathBuf,
}

/// A model, how it was made, and the import report of a mesh model.
struct Loaded {
    model: ColonModel,
    kind: String,
    report: Option<ImportReport>,
}

fn load(a: &ModelArg) -> anyhow::Result<Loaded> {
    let colon = colon_config(&a.model, &a.mesh, None)?;
    Ok(match colon.source() {
        ColonSource::Builtin(n) => Loaded { model: ColonModel::builtin(n), kind: "built-in".into(), report: None },
        ColonSource::Procedural(p) => Loaded { model: ColonModel::procedural(p)?, kind: "procedural".into(), report: None },
        ColonSource::Mesh(m) => {
            let (model, report) = import_model(m, Path::new(""))?;
            Loaded { model, kind: "imported mesh".into(), report: Some(report) }
        }
    })
}

/// Prints length, radius range, triangles, bounding box (and for a mesh the
/// centerline source and resampling error) and writes the top-down PNG.
pub fn inspect(a: InspectModelArgs) -> anyhow::Result<()> {
    let Loaded { model, kind, report } = load(&a.model)?;
    let len = model.length();
    let mut rmin = f32::INFINITY;
    let mut s = 0.0;
    while s <= len {
        rmin = rmin.min(model.radius.min_radius(s));
        s += 1.0;
    }
    let rmax = max_radius(&model.radius, len);
    let mean = {
        let n = (len.ceil() as usize).max(1);
        (0..=n).map(|i| model.local_radius(i as f32 * len / n as f32)).sum::<f32>() / (n + 1) as f32
    };
    outln!("model {} ({kind})", model.name);
    let source = match report.as_ref().map(|r| &r.centerline) {
        Some(CenterlineSource::File(p)) => format!("from {}", p.display()),
        Some(CenterlineSource::Traced { stations }) => format!("computed from the mesh, {stations} stations"),
        None => "analytic".into(),
    };
    outln!("  centerline length L_c  {len:.1} mm ({source})");
    outln!("  lumen radius           min {rmin:.1} mm, mean {mean:.1} mm, max {rmax:.1} mm");
    let m = &model.mesh;
    outln!("  ring mesh              {} triangles ({} rings × {} vertices + cap)", m.triangle_count(), m.ring_s.len(), m.per_ring);
    let (verts, tris): (&[glam::Vec3], &[[u32; 3]]) = match &report {
        Some(r) => {
            let (lo, hi) = r.surface.bounding_box();
            outln!(
                "  mesh file              {}: {} triangles, {} vertices, {} open end{}",
                r.file.display(),
                r.surface.triangles.len(),
                r.surface.vertices.len(),
                r.open_ends,
                if r.open_ends == 1 { " (far end capped)" } else { "s (far end capped by the simulator)" }
            );
            print_bbox(lo, hi)?;
            outln!("  resampling error       max {:.3} mm, mean {:.3} mm (ring mesh vs file surface)", r.resample_max_mm, r.resample_mean_mm);
            (&r.surface.vertices, &r.surface.triangles)
        }
        None => {
            let (lo, hi) = m.vertices.iter().fold((glam::Vec3::INFINITY, glam::Vec3::NEG_INFINITY), |(a, b), &p| (a.min(p), b.max(p)));
            print_bbox(lo, hi)?;
            (&m.vertices, &m.indices)
        }
    };
    let line: Vec<glam::Vec3> = model.centerline.frames().iter().map(|f| f.pos).collect();
    let img = top_down_view(verts, tris, &line, a.size);
    let out = a.png.unwrap_or_else(|| PathBuf::from(format!("{}-top.png", model.name)));
    let out = super::ensure_parent(&out)?;
    write_atomic(&out, &encode_rgb_png(img.width, img.height, &img.rgb)).with_context(|| format!("writing {}", out.display()))?;
    outln!("  top-down view          {} ({}×{} px; centerline red, entry green, far end blue)", out.display(), img.width, img.height);
    Ok(())
}

fn print_bbox(lo: glam::Vec3, hi: glam::Vec3) -> anyhow::Result<()> {
    let d = hi - lo;
    outln!(
        "  bounding box           ({:.1}, {:.1}, {:.1}) .. ({:.1}, {:.1}, {:.1}) mm, size {:.1} × {:.1} × {:.1} mm",
        lo.x, lo.y, lo.z, hi.x, hi.y, hi.z, d.x, d.y, d.z
    );
    Ok(())
}

/// Writes the model's ring mesh (wall and cap) to `--out`.
pub fn export(a: ExportModelArgs) -> anyhow::Result<()> {
    let Loaded { model, .. } = load(&a.model)?;
    let out = super::ensure_parent(&a.out)?;
    write_mesh_file(&model.mesh.vertices, &model.mesh.indices, &out)?;
    outln!("wrote {} ({} triangles, {} vertices) to {}", model.name, model.mesh.triangle_count(), model.mesh.vertices.len(), out.display());
    Ok(())
}
