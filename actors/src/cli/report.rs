//! `colonav report DIR`: the tables and plots of a sweep's output directory.
//!
//! - `report.md`: per evaluation model, the paper's navigation-comparison
//!   layout — one row per variant, `mean ± std` of the paper's D_geo (↓),
//!   S_nav (↑, the printed formula), J (↓) and the success rate, then our
//!   extra columns (D_geo on the true target, the path-excess S_nav, collision
//!   steps, progress); the mean is over seeds of each
//!   seed's episode mean, the std is over seeds (over episodes for a variant
//!   with one seed, e.g. the expert);
//! - `plots/learning_success.png`, `plots/learning_progress.png`: the training
//!   window's success rate and centerline progress against env steps, mean over
//!   seeds with a ± std band;
//! - `plots/trajectories_<model>.png`: top-down tip paths of the first
//!   evaluation episode (first seed) of every variant against the centerline;
//!   `plots/trajectories3d_<model>.png` the same in a 3-D view;
//! - `plots/bars_<model>.png`: per-variant bars of S_nav (paper formula), D_geo, J and success with ± std whiskers.
//!
//! Text is drawn with a TrueType font (`--font`, else DejaVu/Liberation from
//! the usual system folders).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::Args;
use colonav::checkpoint::write_atomic;
use plotters::prelude::*;

use super::sweep::{EvalFile, SUITE_MODEL};

/// Arguments of `colonav report`.
#[derive(Debug, Args)]
pub struct ReportArgs {
    /// A sweep's output directory (holds `results.csv`).
    pub(crate) dir: PathBuf,
    /// TrueType font for plot text (default: a system DejaVu/Liberation Sans).
    #[arg(long)]
    pub(crate) font: Option<PathBuf>,
}

/// One row of `results.csv`.
#[derive(Debug, Clone)]
struct Row {
    variant: String,
    label: String,
    seed: String,
    eval_model: String,
    env_steps: f64,
    train_wall_s: f64,
    v: BTreeMap<String, f64>,
}

fn read_results(path: &Path) -> anyhow::Result<Vec<Row>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("{}: cannot read (run `colonav sweep` first)", path.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().context("results.csv is empty")?.split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).with_context(|| format!("{}: no column `{name}`", path.display()));
    let (iv, il, is, ie, ist, iw) = (col("variant")?, col("label")?, col("seed")?, col("eval_model")?, col("env_steps")?, col("train_wall_s")?);
    let mut rows = Vec::new();
    for (n, line) in lines.enumerate() {
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != header.len() {
            bail!("{}: line {}: {} fields, header has {}", path.display(), n + 2, f.len(), header.len());
        }
        let v = header.iter().zip(&f).filter_map(|(h, x)| x.parse::<f64>().ok().map(|x| (h.to_string(), x))).collect();
        rows.push(Row {
            variant: f[iv].into(),
            label: f[il].into(),
            seed: f[is].into(),
            eval_model: f[ie].into(),
            env_steps: f[ist].parse().unwrap_or(0.0),
            train_wall_s: f[iw].parse().unwrap_or(0.0),
            v,
        });
    }
    Ok(rows)
}

/// Mean and population std.
fn mean_std(x: &[f64]) -> (f64, f64) {
    let x: Vec<f64> = x.iter().copied().filter(|v| v.is_finite()).collect();
    if x.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let n = x.len() as f64;
    let m = x.iter().sum::<f64>() / n;
    (m, (x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / n).sqrt())
}

/// Mean ± std of `metric` over a variant's rows (seeds); one row → its episode std.
fn stat(rows: &[&Row], metric: &str) -> (f64, f64) {
    let vals: Vec<f64> = rows.iter().filter_map(|r| r.v.get(metric).copied()).collect();
    if rows.len() == 1 {
        let std = rows[0].v.get(&format!("{metric}_std")).copied().unwrap_or(f64::NAN);
        return (vals.first().copied().unwrap_or(f64::NAN), std);
    }
    mean_std(&vals)
}

fn fmt(ms: (f64, f64), digits: usize) -> String {
    match ms {
        (m, _) if !m.is_finite() => "—".into(),
        (m, s) if !s.is_finite() => format!("{m:.digits$}"),
        (m, s) => format!("{m:.digits$} ± {s:.digits$}"),
    }
}

/// Variants in their first-appearance order, with labels.
fn variants(rows: &[Row]) -> Vec<(String, String)> {
    let mut out: Vec<(String, String)> = Vec::new();
    for r in rows {
        if !out.iter().any(|(v, _)| *v == r.variant) {
            out.push((r.variant.clone(), r.label.clone()));
        }
    }
    out
}

/// Writes report.md and the plots.
pub fn run(a: ReportArgs) -> anyhow::Result<()> {
    let rows = read_results(&a.dir.join("results.csv"))?;
    if rows.is_empty() {
        bail!("{}: no finished cells yet", a.dir.join("results.csv").display());
    }
    load_font(a.font.as_deref())?;
    let plots = a.dir.join("plots");
    std::fs::create_dir_all(&plots).with_context(|| format!("cannot create {}", plots.display()))?;
    let vars = variants(&rows);
    let mut models: Vec<String> = Vec::new();
    for r in &rows {
        if !models.contains(&r.eval_model) {
            models.push(r.eval_model.clone());
        }
    }

    let mut md = String::new();
    md.push_str(&format!("# Results of `{}`\n\n", a.dir.display()));
    md.push_str("Generated by `colonav report` from `results.csv`. Mean over seeds of each seed's \
        episode mean; ± is the std over seeds (over episodes for a single-seed row). \
        The headline columns are the paper's formulas: D_geo on the target each method perceives, \
        S_nav = 1 − (0.6·N_col/N_step + 0.4·D_p/L_c) as printed, J, and the success rate. \
        The columns after them are ours: D_geo (true) on the depth-quantile target of the \
        ground-truth depth (the alignment actually reached), S_nav with the path-excess term \
        (DESIGN.md), collision steps and centerline progress.\n\n\
        Episode protocol of the paper's S_nav, per episode: N_col = steps with a wall contact, \
        N_step = steps of the episode, D_p = path length of the tip over the episode, L_c = the \
        centerline length of the colon. An episode that traverses the colon has D_p ≈ L_c and so \
        S_nav ≈ 0.6 at best; an episode that stops early (too many collisions, or standing still \
        to the time-out) has a short D_p and scores higher on the path term. Read it beside success.\n\n");
    for m in &models {
        let what = if m == SUITE_MODEL { " (procedural colons never trained or tuned on; every colon's episodes pooled)" } else { "" };
        md.push_str(&format!("## Evaluation on {}{what}\n\n", m.to_uppercase()));
        md.push_str("| Method | seeds | env steps | D_geo (↓) | S_nav (↑) | J (↓, mm/s³) | success | ours: D_geo true (↓) | ours: S_nav excess (↑) | collision steps | progress |\n");
        md.push_str("|---|---|---|---|---|---|---|---|---|---|---|\n");
        for (v, label) in &vars {
            let rs: Vec<&Row> = rows.iter().filter(|r| &r.variant == v && &r.eval_model == m).collect();
            if rs.is_empty() {
                continue;
            }
            md.push_str(&format!(
                "| {label} | {} | {:.0} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
                rs.len(),
                rs.iter().map(|r| r.env_steps).sum::<f64>() / rs.len() as f64,
                fmt(stat(&rs, "d_geo"), 2),
                fmt(stat(&rs, "s_nav_literal"), 2),
                fmt(stat(&rs, "jerk"), 1),
                fmt(mean_std(&rs.iter().filter_map(|r| r.v.get("success").copied()).collect::<Vec<_>>()), 2),
                fmt(stat(&rs, "d_geo_true"), 2),
                fmt(stat(&rs, if rs[0].v.contains_key("s_nav_excess") { "s_nav_excess" } else { "s_nav" }), 2),
                fmt(stat(&rs, "collisions"), 1),
                fmt(stat(&rs, "progress"), 2),
            ));
        }
        md.push('\n');
        md.push_str(&format!(
            "![bars](plots/bars_{m}.png)\n\n![trajectories](plots/trajectories_{m}.png)\n\n![trajectories 3-D](plots/trajectories3d_{m}.png)\n\n"
        ));
    }
    let wall: f64 = {
        let mut seen = std::collections::BTreeSet::new();
        rows.iter().filter(|r| seen.insert((r.variant.clone(), r.seed.clone()))).map(|r| r.train_wall_s).sum()
    };
    md.push_str(&format!("Training wall time summed over runs: {wall:.0} s.\n\n"));
    md.push_str("![learning: success](plots/learning_success.png)\n\n![learning: progress](plots/learning_progress.png)\n");

    // Learning curves.
    let curves = learning_curves(&a.dir, &vars)?;
    if !curves.is_empty() {
        line_plot(&plots.join("learning_success.png"), "Training success rate (window of 100 episodes)", "env steps", "success rate", &curves, "success_rate")?;
        line_plot(&plots.join("learning_progress.png"), "Training centerline progress (fraction of L_c)", "env steps", "progress", &curves, "progress")?;
    }
    for m in &models {
        bar_plot(&plots.join(format!("bars_{m}.png")), m, &rows, &vars)?;
        trajectory_plot(&plots.join(format!("trajectories_{m}.png")), &a.dir, m, &vars)?;
        trajectory_plot_3d(&plots.join(format!("trajectories3d_{m}.png")), &a.dir, m, &vars)?;
    }
    write_atomic(&a.dir.join("report.md"), md.as_bytes())?;
    outln!("wrote {} and {}", a.dir.join("report.md").display(), plots.display());
    Ok(())
}

/// A pixel rectangle `[x0, x1) × [y0, y1)` of a figure.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Rect {
    pub x0: i32,
    pub y0: i32,
    pub x1: i32,
    pub y1: i32,
}

impl Rect {
    /// Whether two rectangles share any pixel.
    #[cfg(test)]
    pub fn overlaps(&self, o: &Rect) -> bool {
        self.x0 < o.x1 && o.x0 < self.x1 && self.y0 < o.y1 && o.y0 < self.y1
    }
}

/// Where a figure put its data and its legend (for the tests: never on top of each other).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct FigureLayout {
    /// Image size, pixels.
    pub size: (u32, u32),
    /// The plotting area (inside the axes).
    pub plot: Rect,
    /// The legend box.
    pub legend: Rect,
}

/// How one series is drawn: its own colour and one of four dash patterns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct SeriesStyle {
    pub color: RGBColor,
    /// `(dash, gap)` in pixels; `None` = solid.
    pub dash: Option<(u32, u32)>,
}

/// The style of series `i`: colours are Tableau's ten, then golden-angle hues
/// at three lightnesses, so every series of a plot has its own colour however
/// many there are; the dash pattern cycles solid, dashed, dotted, long-dashed,
/// so neighbours differ in both.
pub(crate) fn series_style(i: usize) -> SeriesStyle {
    const TAB10: [RGBColor; 10] = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(127, 127, 127),
        RGBColor(188, 189, 34),
        RGBColor(23, 190, 207),
    ];
    let color = match TAB10.get(i) {
        Some(c) => *c,
        None => {
            let k = i - TAB10.len();
            let hue = (k as f64 * 137.507_764 + 15.0) % 360.0 / 360.0;
            let light = [0.38, 0.52, 0.64][k % 3];
            let (r, g, b) = HSLColor(hue, 0.7, light).rgb();
            RGBColor(r, g, b)
        }
    };
    const DASHES: [Option<(u32, u32)>; 4] = [None, Some((10, 6)), Some((2, 4)), Some((20, 6))];
    SeriesStyle { color, dash: DASHES[i % DASHES.len()] }
}

/// Draws `points` in `style` on `chart` (solid or dashed).
macro_rules! draw_styled {
    ($chart:expr, $points:expr, $style:expr, $width:expr) => {{
        let st: SeriesStyle = $style;
        let stroke = st.color.stroke_width($width);
        match st.dash {
            None => $chart.draw_series(LineSeries::new($points, stroke)).map(|_| ()),
            Some((d, g)) => $chart.draw_series(DashedLineSeries::new($points, d, g, stroke)).map(|_| ()),
        }
        .map_err(pe)
    }};
}

const LEGEND_FONT: u32 = 14;
const LEGEND_ROW: i32 = 20;
const LEGEND_SAMPLE: i32 = 30;

/// Legend entries: a label and how its series is drawn (stroke width).
type Legend = Vec<(String, SeriesStyle, u32)>;

/// Width of the legend column(s) for `entries` in a figure `height` tall, and
/// the rows per column: entries go top to bottom, then into a new column.
fn legend_width(entries: &Legend, height: u32) -> (u32, usize) {
    let probe_buf = &mut [255u8; 3];
    let probe = BitMapBackend::with_buffer(probe_buf, (1, 1)).into_drawing_area();
    let style: TextStyle = ("sans-serif", LEGEND_FONT).into_font().into();
    let text_w = entries.iter().map(|(l, _, _)| probe.estimate_text_size(l, &style).map_or(8 * l.len() as u32, |s| s.0)).max().unwrap_or(0);
    let rows = (((height as i32 - 80) / LEGEND_ROW).max(1)) as usize;
    let cols = entries.len().div_ceil(rows).max(1);
    let col_w = LEGEND_SAMPLE as u32 + 10 + text_w + 14;
    (cols as u32 * col_w + 16, rows)
}

/// Draws the legend in the column `[x0, x1)` of `root`, from `top` down; returns its box.
fn draw_legend_panel<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    entries: &Legend,
    x0: i32,
    x1: i32,
    top: i32,
    rows: usize,
) -> anyhow::Result<Rect> {
    let n = entries.len().max(1);
    let cols = n.div_ceil(rows);
    let used_rows = n.min(rows) as i32;
    let col_w = (x1 - x0 - 16) / cols as i32;
    let b = Rect { x0: x0 + 4, y0: top, x1: x1 - 4, y1: top + used_rows * LEGEND_ROW + 10 };
    root.draw(&Rectangle::new([(b.x0, b.y0), (b.x1, b.y1)], WHITE.filled())).map_err(pe)?;
    root.draw(&Rectangle::new([(b.x0, b.y0), (b.x1, b.y1)], BLACK.stroke_width(1))).map_err(pe)?;
    let font = ("sans-serif", LEGEND_FONT).into_font().color(&BLACK);
    for (k, (label, st, width)) in entries.iter().enumerate() {
        let (c, r) = ((k / rows) as i32, (k % rows) as i32);
        let (x, y) = (b.x0 + 8 + c * col_w, b.y0 + 5 + r * LEGEND_ROW + LEGEND_ROW / 2);
        let stroke = st.color.stroke_width(*width);
        let line = vec![(x, y), (x + LEGEND_SAMPLE, y)];
        match st.dash {
            None => root.draw(&PathElement::new(line, stroke)).map_err(pe)?,
            Some((d, g)) => root.draw(&plotters::element::DashedPathElement::new(line, d, g, stroke)).map_err(pe)?,
        }
        root.draw(&Text::new(label.clone(), (x + LEGEND_SAMPLE + 8, y - LEGEND_FONT as i32 / 2 - 1), font.clone())).map_err(pe)?;
    }
    Ok(b)
}

/// Figure width for a chart at least `chart_w` wide beside its legend.
fn figure_width(chart_w: u32, entries: &Legend, height: u32) -> (u32, u32, usize) {
    let (lw, rows) = legend_width(entries, height);
    (chart_w + lw, lw, rows)
}

fn rect_of<DB: DrawingBackend, CT: plotters::coord::CoordTranslate>(area: &DrawingArea<DB, CT>) -> Rect {
    let (x, y) = area.get_pixel_range();
    Rect { x0: x.start, y0: y.start, x1: x.end, y1: y.end }
}

pub(super) fn pe<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow::anyhow!("plot: {e:?}")
}

pub(super) fn load_font(path: Option<&Path>) -> anyhow::Result<()> {
    let candidates: Vec<PathBuf> = match path {
        Some(p) => vec![p.to_path_buf()],
        None => [
            "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
            "/usr/share/fonts/TTF/DejaVuSans.ttf",
            "/usr/share/fonts/dejavu/DejaVuSans.ttf",
            "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
            "/Library/Fonts/Arial.ttf",
            "C:\\Windows\\Fonts\\arial.ttf",
        ]
        .iter()
        .map(PathBuf::from)
        .collect(),
    };
    for p in &candidates {
        if let Ok(bytes) = std::fs::read(p) {
            let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
            plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
                .map_err(|_| anyhow::anyhow!("{}: not a TrueType font", p.display()))?;
            return Ok(());
        }
    }
    bail!("no TrueType font found for plot text (tried {}); pass --font FILE.ttf", candidates[0].display())
}

/// Encodes an RGB8 buffer as PNG and writes it atomically.
pub(super) fn save_png(path: &Path, buf: &[u8], w: u32, h: u32) -> anyhow::Result<()> {
    let mut bytes = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut bytes, w, h);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        enc.write_header()?.write_image_data(buf)?;
    }
    write_atomic(path, &bytes)?;
    Ok(())
}

/// Per trained variant: its index among all variants (its colour), label, and per
/// seed the `metrics.csv` columns (`env_steps`, `success_rate`, `progress`, …).
type Curves = Vec<(usize, String, Vec<BTreeMap<String, Vec<f64>>>)>;

fn learning_curves(dir: &Path, vars: &[(String, String)]) -> anyhow::Result<Curves> {
    let mut out = Vec::new();
    for (index, (v, label)) in vars.iter().enumerate() {
        let vdir = dir.join("runs").join(v);
        let Ok(entries) = std::fs::read_dir(&vdir) else { continue };
        let mut seeds = Vec::new();
        let mut paths: Vec<PathBuf> = entries.filter_map(|e| e.ok().map(|e| e.path().join("metrics.csv"))).filter(|p| p.exists()).collect();
        paths.sort();
        for p in paths {
            let text = std::fs::read_to_string(&p)?;
            let mut lines = text.lines();
            let header: Vec<String> = lines.next().unwrap_or("").split(',').map(str::to_string).collect();
            let mut cols: BTreeMap<String, Vec<f64>> = header.iter().map(|h| (h.clone(), Vec::new())).collect();
            for l in lines {
                for (h, x) in header.iter().zip(l.split(',')) {
                    cols.get_mut(h).expect("header column").push(x.parse().unwrap_or(f64::NAN));
                }
            }
            seeds.push(cols);
        }
        if !seeds.is_empty() {
            out.push((index, label.clone(), seeds));
        }
    }
    Ok(out)
}

fn line_plot(path: &Path, title: &str, xl: &str, yl: &str, curves: &Curves, metric: &str) -> anyhow::Result<FigureLayout> {
    let h = 560u32;
    let entries: Legend = curves.iter().map(|(i, label, seeds)| (format!("{label} ({} seeds)", seeds.len()), series_style(*i), 2)).collect();
    let (w, lw, rows) = figure_width(760, &entries, h);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    let x_max = curves
        .iter()
        .flat_map(|(_, _, s)| s.iter().flat_map(|c| c.get("env_steps").into_iter().flatten().copied()))
        .fold(1.0f64, f64::max);
    let layout;
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(pe)?;
        let (left, _) = root.split_horizontally(w - lw);
        let mut chart = ChartBuilder::on(&left)
            .caption(title, ("sans-serif", 22))
            .margin(14)
            .x_label_area_size(40)
            .y_label_area_size(55)
            .build_cartesian_2d(0f64..x_max, 0f64..1.05f64)
            .map_err(pe)?;
        chart.configure_mesh().x_desc(xl).y_desc(yl).label_style(("sans-serif", 14)).draw().map_err(pe)?;
        for (i, _, seeds) in curves {
            let st = series_style(*i);
            let n = seeds.iter().map(|c| c.get(metric).map_or(0, Vec::len)).min().unwrap_or(0);
            if n == 0 {
                continue;
            }
            let xs = &seeds[0]["env_steps"];
            let stats: Vec<(f64, f64, f64)> = (0..n)
                .map(|k| {
                    let vals: Vec<f64> = seeds.iter().map(|c| c[metric][k]).collect();
                    let (m, s) = mean_std(&vals);
                    (xs[k], m, s)
                })
                .collect();
            let mut band: Vec<(f64, f64)> = stats.iter().map(|&(x, m, s)| (x, (m + s).min(1.05))).collect();
            band.extend(stats.iter().rev().map(|&(x, m, s)| (x, (m - s).max(0.0))));
            chart.draw_series(std::iter::once(Polygon::new(band, st.color.mix(0.12)))).map_err(pe)?;
            draw_styled!(chart, stats.iter().map(|&(x, m, _)| (x, m)).collect::<Vec<_>>(), st, 2)?;
        }
        let plot = rect_of(chart.plotting_area());
        let legend = draw_legend_panel(&root, &entries, (w - lw) as i32, w as i32, plot.y0, rows)?;
        layout = FigureLayout { size: (w, h), plot, legend };
        root.present().map_err(pe)?;
    }
    save_png(path, &buf, w, h)?;
    Ok(layout)
}

fn bar_plot(path: &Path, model: &str, rows: &[Row], vars: &[(String, String)]) -> anyhow::Result<()> {
    let metrics = [("s_nav_literal", "S_nav (↑, paper formula)"), ("d_geo", "D_geo (↓)"), ("jerk", "J (↓, mm/s³)"), ("success", "success rate (↑)")];
    // One full-width panel per metric, stacked, so long method labels fit.
    let (w, h) = (1400u32, 340 * metrics.len() as u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(pe)?;
        let panels = root.split_evenly((metrics.len(), 1));
        for (panel, (key, title)) in panels.iter().zip(metrics) {
            let stats: Vec<(String, f64, f64)> = vars
                .iter()
                .filter_map(|(v, label)| {
                    let rs: Vec<&Row> = rows.iter().filter(|r| &r.variant == v && r.eval_model == model).collect();
                    (!rs.is_empty()).then(|| {
                        let (m, s) = if key == "success" {
                            mean_std(&rs.iter().filter_map(|r| r.v.get("success").copied()).collect::<Vec<_>>())
                        } else {
                            stat(&rs, key)
                        };
                        (label.clone(), m, s)
                    })
                })
                .collect();
            // Rates and scores in [0, 1] keep a full axis; D_geo and J scale to the data.
            let floor = if matches!(key, "s_nav_literal" | "success") { 1.0 } else { 1e-3 };
            let y_max = stats.iter().map(|(_, m, s)| m + s.max(0.0)).filter(|x| x.is_finite()).fold(floor, f64::max) * 1.1;
            let names: Vec<String> = stats.iter().map(|s| s.0.clone()).collect();
            let mut chart = ChartBuilder::on(panel)
                .caption(format!("{title} on {}", model.to_uppercase()), ("sans-serif", 18))
                .margin(12)
                .x_label_area_size(35)
                .y_label_area_size(60)
                .build_cartesian_2d(-0.5f64..(stats.len() as f64 - 0.5), 0f64..y_max)
                .map_err(pe)?;
            chart
                .configure_mesh()
                .disable_x_mesh()
                .x_labels(stats.len().max(1))
                .x_label_formatter(&|x| {
                    let i = x.round();
                    if (x - i).abs() < 1e-6 && i >= 0.0 { names.get(i as usize).cloned().unwrap_or_default() } else { String::new() }
                })
                .label_style(("sans-serif", 14))
                .draw()
                .map_err(pe)?;
            for (i, (_, m, s)) in stats.iter().enumerate() {
                if !m.is_finite() {
                    continue;
                }
                let x = i as f64;
                let c = series_style(i).color;
                chart.draw_series(std::iter::once(Rectangle::new([(x - 0.35, 0.0), (x + 0.35, *m)], c.filled()))).map_err(pe)?;
                if s.is_finite() && *s > 0.0 {
                    let (lo, hi) = ((m - s).max(0.0), m + s);
                    chart
                        .draw_series([
                            PathElement::new(vec![(x, lo), (x, hi)], BLACK.stroke_width(2)),
                            PathElement::new(vec![(x - 0.1, hi), (x + 0.1, hi)], BLACK.stroke_width(2)),
                            PathElement::new(vec![(x - 0.1, lo), (x + 0.1, lo)], BLACK.stroke_width(2)),
                        ])
                        .map_err(pe)?;
                }
            }
        }
        root.present().map_err(pe)?;
    }
    save_png(path, &buf, w, h)
}

/// The rows of a three-column numeric CSV with a header line (centerlines,
/// trajectories, the soak's `memory.csv`); rows that are not three numbers are skipped.
pub(super) fn read_xyz(path: &Path) -> anyhow::Result<Vec<[f64; 3]>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    Ok(text
        .lines()
        .skip(1)
        .filter_map(|l| {
            let v: Vec<f64> = l.split(',').filter_map(|x| x.parse().ok()).collect();
            (v.len() == 3).then(|| [v[0], v[1], v[2]])
        })
        .collect())
}

/// The first evaluation episode's tip path on `model` of each variant's
/// first seed that has one: (variant index for the colour, label, path).
fn first_trajectories(dir: &Path, model: &str, vars: &[(String, String)]) -> anyhow::Result<Vec<(usize, String, Vec<[f32; 3]>)>> {
    let mut out = Vec::new();
    for (index, (v, label)) in vars.iter().enumerate() {
        let vdir = dir.join("runs").join(v);
        let Ok(entries) = std::fs::read_dir(&vdir) else { continue };
        let mut seeds: Vec<PathBuf> = entries.filter_map(|e| e.ok().map(|e| e.path())).collect();
        seeds.sort();
        if let Some(f) = seeds.iter().map(|s| s.join(format!("eval-{model}.json"))).find(|p| p.exists()) {
            let e: EvalFile = serde_json::from_str(&std::fs::read_to_string(&f)?).with_context(|| format!("{}: corrupt", f.display()))?;
            if let Some(t) = e.trajectories.into_iter().next() {
                out.push((index, label.clone(), t));
            }
        }
    }
    Ok(out)
}

/// The legend of a trajectory plot: the centerline, then each variant's path.
fn trajectory_legend(paths: &[(usize, String, Vec<[f32; 3]>)]) -> Legend {
    let mut entries: Legend = vec![("centerline".into(), SeriesStyle { color: BLACK, dash: None }, 3)];
    entries.extend(paths.iter().map(|(i, label, _)| (label.clone(), series_style(*i), 2)));
    entries
}

/// `plots/trajectories3d_<model>.png`: the same paths as [`trajectory_plot`]
/// in a 3-D view against the centerline (C1 bends in all three axes).
fn trajectory_plot_3d(path: &Path, dir: &Path, model: &str, vars: &[(String, String)]) -> anyhow::Result<Option<FigureLayout>> {
    let center = read_xyz(&dir.join("centerlines").join(format!("{model}.csv")))?;
    if center.is_empty() {
        return Ok(None);
    }
    let paths = first_trajectories(dir, model, vars)?;
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in center.iter().copied().chain(paths.iter().flat_map(|(_, _, t)| t.iter().map(|q| q.map(f64::from)))) {
        for k in 0..3 {
            (lo[k], hi[k]) = (lo[k].min(p[k]), hi[k].max(p[k]));
        }
    }
    let pad = 0.05 * (0..3).map(|k| hi[k] - lo[k]).fold(0.0, f64::max);
    let h = 800u32;
    let entries = trajectory_legend(&paths);
    let (w, lw, rows) = figure_width(860, &entries, h);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    let layout;
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(pe)?;
        let (left, _) = root.split_horizontally(w - lw);
        let mut chart = ChartBuilder::on(&left)
            .caption(format!("Tip trajectories on {} (3-D, first evaluation episode; mm)", model.to_uppercase()), ("sans-serif", 20))
            .margin(14)
            .build_cartesian_3d((lo[0] - pad)..(hi[0] + pad), (lo[1] - pad)..(hi[1] + pad), (lo[2] - pad)..(hi[2] + pad))
            .map_err(pe)?;
        chart.with_projection(|mut p| {
            p.yaw = 0.6;
            p.pitch = 0.35;
            p.scale = 0.8;
            p.into_matrix()
        });
        chart.configure_axes().label_style(("sans-serif", 12)).draw().map_err(pe)?;
        chart.draw_series(LineSeries::new(center.iter().map(|p| (p[0], p[1], p[2])), BLACK.stroke_width(3))).map_err(pe)?;
        for (i, _, t) in &paths {
            draw_styled!(chart, t.iter().map(|p| (p[0] as f64, p[1] as f64, p[2] as f64)).collect::<Vec<_>>(), series_style(*i), 2)?;
        }
        let plot = rect_of(chart.plotting_area());
        let legend = draw_legend_panel(&root, &entries, (w - lw) as i32, w as i32, plot.y0 + 40, rows)?;
        layout = FigureLayout { size: (w, h), plot, legend };
        root.present().map_err(pe)?;
    }
    save_png(path, &buf, w, h)?;
    Ok(Some(layout))
}

fn trajectory_plot(path: &Path, dir: &Path, model: &str, vars: &[(String, String)]) -> anyhow::Result<Option<FigureLayout>> {
    let center = read_xyz(&dir.join("centerlines").join(format!("{model}.csv")))?;
    if center.is_empty() {
        return Ok(None);
    }
    // Top-down: the two axes along which the centerline extends most.
    let ext: Vec<f64> = (0..3)
        .map(|k| center.iter().map(|p| p[k]).fold(f64::NEG_INFINITY, f64::max) - center.iter().map(|p| p[k]).fold(f64::INFINITY, f64::min))
        .collect();
    let mut axes = [0usize, 1, 2];
    axes.sort_by(|&a, &b| ext[b].partial_cmp(&ext[a]).unwrap_or(std::cmp::Ordering::Equal));
    let (ax, ay) = (axes[0], axes[1]);
    let raw = first_trajectories(dir, model, vars)?;
    let entries = trajectory_legend(&raw);
    let paths: Vec<(usize, Vec<(f64, f64)>)> = raw.into_iter().map(|(i, _, t)| (i, t.iter().map(|p| (p[ax] as f64, p[ay] as f64)).collect())).collect();
    let pts = center.iter().map(|p| (p[ax], p[ay])).chain(paths.iter().flat_map(|(_, t)| t.iter().copied()));
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for (x, y) in pts {
        (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
    }
    let pad = 0.05 * (x1 - x0).max(y1 - y0);
    let h = 800u32;
    let (w, lw, rows) = figure_width(860, &entries, h);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    let layout;
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(pe)?;
        let (left, _) = root.split_horizontally(w - lw);
        let names = ["x", "y", "z"];
        let mut chart = ChartBuilder::on(&left)
            .caption(format!("Tip trajectories on {} (top-down, first evaluation episode)", model.to_uppercase()), ("sans-serif", 20))
            .margin(14)
            .x_label_area_size(40)
            .y_label_area_size(55)
            .build_cartesian_2d((x0 - pad)..(x1 + pad), (y0 - pad)..(y1 + pad))
            .map_err(pe)?;
        chart
            .configure_mesh()
            .x_desc(format!("{} (mm)", names[ax]))
            .y_desc(format!("{} (mm)", names[ay]))
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(pe)?;
        chart.draw_series(LineSeries::new(center.iter().map(|p| (p[ax], p[ay])), BLACK.stroke_width(3))).map_err(pe)?;
        for (i, t) in &paths {
            draw_styled!(chart, t.clone(), series_style(*i), 2)?;
        }
        let plot = rect_of(chart.plotting_area());
        let legend = draw_legend_panel(&root, &entries, (w - lw) as i32, w as i32, plot.y0, rows)?;
        layout = FigureLayout { size: (w, h), plot, legend };
        root.present().map_err(pe)?;
    }
    save_png(path, &buf, w, h)?;
    Ok(Some(layout))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_series_has_its_own_colour_and_neighbours_differ_in_dash() {
        let styles: Vec<SeriesStyle> = (0..40).map(series_style).collect();
        for i in 0..styles.len() {
            for j in 0..i {
                assert_ne!(styles[i].color, styles[j].color, "series {i} and {j} share a colour");
            }
            if i > 0 {
                assert_ne!(styles[i].dash, styles[i - 1].dash, "series {i} has its neighbour's dash");
            }
        }
    }

    /// Many series with long labels: the legend sits beside the data, not on it.
    #[test]
    fn legends_never_cover_the_plotting_area() {
        load_font(None).unwrap();
        let dir = std::env::temp_dir().join(format!("colonav-report-legend-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for n in [1usize, 12, 60] {
            let curves: Curves = (0..n)
                .map(|i| {
                    let xs: Vec<f64> = (0..20).map(|k| 1000.0 * k as f64).collect();
                    let ys: Vec<f64> = (0..20).map(|k| (k as f64 / 20.0 + i as f64 * 0.01).min(1.0)).collect();
                    let seed: BTreeMap<String, Vec<f64>> = [("env_steps".to_string(), xs), ("success_rate".to_string(), ys)].into_iter().collect();
                    (i, format!("variant number {i} with a long descriptive label"), vec![seed])
                })
                .collect();
            let l = line_plot(&dir.join(format!("l{n}.png")), "t", "x", "y", &curves, "success_rate").unwrap();
            assert!(!l.plot.overlaps(&l.legend), "{n} series: {l:?}");
            let (w, h) = (l.size.0 as i32, l.size.1 as i32);
            for r in [l.plot, l.legend] {
                assert!(r.x0 >= 0 && r.y0 >= 0 && r.x1 <= w && r.y1 <= h && r.x1 > r.x0 && r.y1 > r.y0, "{n} series: {r:?} outside {w}×{h}");
            }
            assert!(l.plot.x1 - l.plot.x0 > 500, "the data keep their room: {l:?}");
        }
        // The trajectory plots too (top-down and 3-D).
        let sweep = dir.join("sweep");
        std::fs::create_dir_all(sweep.join("centerlines")).unwrap();
        std::fs::write(sweep.join("centerlines/c1.csv"), "x,y,z\n0,0,0\n0,10,100\n5,20,200\n").unwrap();
        let episode = colonav::eval::EpisodeMetrics {
            steps: 2,
            duration_s: 0.1,
            success: false,
            d_geo: Some(1.0),
            d_geo_true: Some(1.0),
            s_nav: 0.5,
            s_nav_literal: 0.5,
            s_nav_excess: 0.5,
            // A summary of None is NaN, which serde_json writes as null and
            // the eval reader refuses (see /work/notes/ux.md).
            jerk_mm_s3: Some(3.0),
            collision_steps: 0,
            collision_events: 0,
            path_length_mm: 120.0,
            centerline_covered_mm: 100.0,
            progress: 0.5,
        };
        let vars: Vec<(String, String)> = (0..15).map(|i| (format!("v{i}"), format!("a long method label {i}"))).collect();
        for (v, _) in &vars {
            let run = sweep.join("runs").join(v).join("seed-1");
            std::fs::create_dir_all(&run).unwrap();
            let e = serde_json::json!({"model": "c1", "summary": colonav::eval::summarize(&[episode]), "episodes": [episode], "trajectories": [[[0.0, 1.0, 2.0], [1.0, 11.0, 120.0]]]});
            std::fs::write(run.join("eval-c1.json"), e.to_string()).unwrap();
        }
        let l = trajectory_plot(&dir.join("t.png"), &sweep, "c1", &vars).unwrap().unwrap();
        assert!(!l.plot.overlaps(&l.legend), "{l:?}");
        let l = trajectory_plot_3d(&dir.join("t3.png"), &sweep, "c1", &vars).unwrap().unwrap();
        assert!(!l.plot.overlaps(&l.legend), "{l:?}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn stats_use_seed_spread_or_episode_spread_for_one_seed() {
        let row = |seed: &str, v: f64, s: f64| Row {
            variant: "a".into(),
            label: "a".into(),
            seed: seed.into(),
            eval_model: "c1".into(),
            env_steps: 0.0,
            train_wall_s: 0.0,
            v: [("d_geo".to_string(), v), ("d_geo_std".to_string(), s)].into_iter().collect(),
        };
        let (a, b) = (row("1", 1.0, 0.5), row("2", 3.0, 0.5));
        assert_eq!(stat(&[&a, &b], "d_geo"), (2.0, 1.0));
        assert_eq!(stat(&[&a], "d_geo"), (1.0, 0.5));
        assert_eq!(fmt((2.0, 1.0), 2), "2.00 ± 1.00");
        assert_eq!(fmt((f64::NAN, 1.0), 2), "—");
    }
}
