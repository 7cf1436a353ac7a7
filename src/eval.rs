//! The paper's navigation metrics (Table "Navigation metrics used for
//! quantitative assessment") computed from an [`EpisodeRecord`], plus success
//! rate, collisions, path length and centerline progress, and their
//! aggregation over episodes (mean ± std, [`MetricSummary`]).
//!
//! Units: positions, lengths and radii in mm, times in s, jerk in mm/s³;
//! `D_geo`, `S_nav`, rates and progress are dimensionless.
//!
//! # `S_nav`: the literal formula (the headline) and our variant
//!
//! Literal, the paper's printed formula and the headline of every table:
//! `S_nav = 1 − (0.6·N_col/N_step + 0.4·D_p/L_c)`, `D_p` the robot's path
//! length, `L_c` the centerline length ([`EpisodeMetrics::s_nav_literal`]).
//! It assumes episodes that cover a part of the colon: a run that traverses
//! it has `D_p ≈ L_c` and scores at most ≈ 0.6, one that stops early scores
//! higher on the path term (`configs/paper.toml` states the episode protocol
//! the paper's values imply). Ours, labelled as such where shown: the excess
//! path [`SnavPath::Excess`], `S_nav = 1 − (0.6·N_col/N_step + 0.4·e)`,
//! `e = clamp((D_p − ΔS)/ΔS, 0, 1)`, where `ΔS = max_i s_i − s_1` is the
//! centerline distance actually covered (a run without progress,
//! `ΔS ≤ 1e-6 mm`, gets the worst `e = 1`). For a complete traversal
//! (`ΔS = L_c`), `e = (D_p − L_c)/L_c` and literal = variant − 0.4 exactly:
//! both rank such runs identically. Both values are always reported
//! ([`EpisodeMetrics::s_nav_excess`]); [`EvalConfig::s_nav_path`] picks
//! what [`EpisodeMetrics::s_nav`] holds.
//!
//! # `N_col`
//!
//! `N_col` is the number of **steps** in which the tip or any body segment
//! touched the wall (`tip_contacts + body_contacts > 0`), so `N_col/N_step`
//! is the fraction of time in contact, in [0, 1]. The number of contact
//! onsets is reported separately ([`collision_events`]).
//!
//! # Jerk
//!
//! `J = (1/T)∫‖d³x/dt³‖dt` of the tip trajectory, by third-order divided
//! differences at the control step: `x'''_i = 6·x[t_i, t_{i+1}, t_{i+2},
//! t_{i+3}]` (exact for cubics, also for non-uniform steps), integrated by
//! the rectangle rule with weight `t_{i+2} − t_{i+1}` (the window's middle
//! interval) and divided by the total weight `T` (= `(N−3)·Δt` for uniform
//! steps). mm/s³. Arithmetic in f64; note that f32 tip positions of ~1 m
//! carry a noise floor of roughly `5·ulp/Δt³` (≈ 0.1 mm/s³ at Δt = 0.1 s).

use glam::{DVec3, Vec3};
use serde::{Deserialize, Serialize};

use crate::reward::Termination;

/// One control step of an episode, as recorded by the environment.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StepRecord {
    /// Time since the episode start, s (strictly increasing along an episode).
    pub t_s: f64,
    /// Tip position `p_i` in world coordinates, mm.
    pub tip_mm: Vec3,
    /// Navigation target `(t_x, t_y)`, pixels.
    pub target_px: [f32; 2],
    /// Image size `(W, H)`, pixels.
    pub image_size: [u32; 2],
    /// Target–centre distance `d_i`, pixels (`nav::target_centre_distance`),
    /// of the perceived target.
    pub d_px: f32,
    /// The same distance of the truth, the depth-quantile target of the
    /// ground-truth depth ([`crate::perception::Perceived::truth`]); NaN in
    /// records written before it existed (then `D_geo (true)` is undefined).
    #[serde(default = "f32_nan")]
    pub true_d_px: f32,
    /// Normaliser `d_max` = half-diagonal `½√(W² + H²)`, pixels (`nav::half_diagonal`).
    pub d_max_px: f32,
    /// Number of wall contacts of the tip this step.
    pub tip_contacts: u32,
    /// Number of wall contacts of the body segments this step.
    pub body_contacts: u32,
    /// Projection `p̂_i` of the tip onto the centerline, mm.
    pub centerline_point_mm: Vec3,
    /// Arc length `s_i` of that projection along the centerline, mm.
    pub s_mm: f32,
    /// Local colon radius `r_i` at `s_i`, mm (> 0).
    pub radius_mm: f32,
}

/// Serde default of fields missing from older files.
fn f32_nan() -> f32 {
    f32::NAN
}

impl StepRecord {
    /// Whether this step counts toward `N_col`: any tip or body wall contact.
    pub fn in_contact(&self) -> bool {
        self.tip_contacts > 0 || self.body_contacts > 0
    }
}

/// One episode: its steps in order plus what the metrics need globally.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct EpisodeRecord {
    /// The steps, in time order.
    pub steps: Vec<StepRecord>,
    /// Centerline length `L_c` of the colon, mm.
    pub colon_length_mm: f32,
    /// Whether the episode reached the end of the colon.
    pub success: bool,
    /// Why the episode ended (`None` if cut for another reason, e.g. shutdown).
    pub termination: Option<Termination>,
}

/// Which path term [`s_nav`] uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SnavPath {
    /// The paper's printed `D_p / L_c` ([`s_nav_literal`]).
    Literal,
    /// Excess path ratio `clamp((D_p − ΔS)/ΔS, 0, 1)` ([`s_nav_excess`]); default.
    Excess,
}

/// `[eval]`: choices in how metrics are computed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvalConfig {
    /// Path term of the headline `S_nav`: `excess` (default) or `literal`.
    pub s_nav_path: SnavPath,
}

impl Default for EvalConfig {
    fn default() -> Self {
        Self { s_nav_path: SnavPath::Excess }
    }
}

impl EvalConfig {
    /// Nothing to range-check today; kept for a uniform config interface.
    pub fn validate(&self) -> Result<(), (String, String)> {
        Ok(())
    }
}

/// Geometry-aware lumen distance (paper, Table of metrics):
/// `D_geo = (1/N) Σ_i (d_i/d_max)(1 + 0.5‖p_i − p̂_i‖/r_i)`; lower is better;
/// `None` for an empty episode.
pub fn d_geo(steps: &[StepRecord]) -> Option<f64> {
    d_geo_by(steps, |s| s.d_px)
}

/// `D_geo` with `d_i` the distance of the truth (the ground-truth-depth
/// target) instead of the perceived target: the alignment actually reached,
/// whatever the agent perceived. Equal to [`d_geo`] with ground-truth depth
/// and the depth-quantile target.
pub fn d_geo_true(steps: &[StepRecord]) -> Option<f64> {
    d_geo_by(steps, |s| s.true_d_px)
}

/// `D_geo` with `d_i = d(step)`.
fn d_geo_by(steps: &[StepRecord], d: impl Fn(&StepRecord) -> f32) -> Option<f64> {
    if steps.is_empty() {
        return None;
    }
    let sum: f64 = steps
        .iter()
        .map(|s| {
            let dev = (s.tip_mm.as_dvec3() - s.centerline_point_mm.as_dvec3()).length();
            (d(s) as f64 / s.d_max_px as f64) * (1.0 + 0.5 * dev / s.radius_mm as f64)
        })
        .sum();
    Some(sum / steps.len() as f64)
}

/// `N_col`: the number of steps with a tip or body wall contact.
pub fn collision_steps(steps: &[StepRecord]) -> usize {
    steps.iter().filter(|s| s.in_contact()).count()
}

/// Number of contact onsets: steps in contact whose previous step was not
/// (the first step counts if in contact).
pub fn collision_events(steps: &[StepRecord]) -> usize {
    let mut prev = false;
    let mut n = 0;
    for s in steps {
        let c = s.in_contact();
        n += (c && !prev) as usize;
        prev = c;
    }
    n
}

/// Path length `D_p = Σ_i ‖p_{i+1} − p_i‖` of the tip, mm.
pub fn path_length(steps: &[StepRecord]) -> f64 {
    steps.windows(2).map(|w| (w[1].tip_mm.as_dvec3() - w[0].tip_mm.as_dvec3()).length()).sum()
}

/// Centerline distance covered `ΔS = max_i s_i − s_1`, mm (≥ 0; 0 when empty).
pub fn centerline_covered(steps: &[StepRecord]) -> f64 {
    let Some(first) = steps.first() else { return 0.0 };
    let max_s = steps.iter().map(|s| s.s_mm as f64).fold(f64::NEG_INFINITY, f64::max);
    (max_s - first.s_mm as f64).max(0.0)
}

/// Centerline progress `max_i s_i / L_c`, in [0, 1] for a tip inside the colon.
pub fn progress(steps: &[StepRecord], colon_length_mm: f32) -> f64 {
    let max_s = steps.iter().map(|s| s.s_mm as f64).fold(0.0, f64::max);
    max_s / colon_length_mm as f64
}

/// Navigation safety score exactly as printed (paper, Table of metrics):
/// `S_nav = 1 − (0.6·N_col/N_step + 0.4·D_p/L_c)`; `N_col/N_step` is taken
/// as 0 when `N_step = 0`. At most 0.6 whenever `D_p ≥ L_c` (module docs).
pub fn s_nav_literal(n_col: usize, n_step: usize, d_p_mm: f64, colon_length_mm: f64) -> f64 {
    1.0 - (0.6 * collision_rate(n_col, n_step) + 0.4 * d_p_mm / colon_length_mm)
}

/// Navigation safety score with the excess-path term (the default variant):
/// `S_nav = 1 − (0.6·N_col/N_step + 0.4·e)`, `e = clamp((D_p − ΔS)/ΔS, 0, 1)`,
/// `e = 1` if `ΔS ≤ 1e-6` mm; in [0, 1].
pub fn s_nav_excess(n_col: usize, n_step: usize, d_p_mm: f64, covered_mm: f64) -> f64 {
    let e = if covered_mm <= 1e-6 { 1.0 } else { ((d_p_mm - covered_mm) / covered_mm).clamp(0.0, 1.0) };
    1.0 - (0.6 * collision_rate(n_col, n_step) + 0.4 * e)
}

/// `S_nav` of an episode with the chosen path term.
pub fn s_nav(rec: &EpisodeRecord, path: SnavPath) -> f64 {
    let (n_col, n) = (collision_steps(&rec.steps), rec.steps.len());
    let d_p = path_length(&rec.steps);
    match path {
        SnavPath::Literal => s_nav_literal(n_col, n, d_p, rec.colon_length_mm as f64),
        SnavPath::Excess => s_nav_excess(n_col, n, d_p, centerline_covered(&rec.steps)),
    }
}

/// `N_col / N_step` (0 when `N_step = 0`).
fn collision_rate(n_col: usize, n_step: usize) -> f64 {
    if n_step == 0 { 0.0 } else { n_col as f64 / n_step as f64 }
}

/// Jerk index `J = (1/T)∫‖d³x/dt³‖dt` of the tip trajectory in mm/s³ by
/// third-order divided differences (module docs); `None` with fewer than 4
/// steps or non-increasing times.
pub fn jerk(steps: &[StepRecord]) -> Option<f64> {
    if steps.len() < 4 {
        return None;
    }
    let (mut acc, mut total_w) = (0.0f64, 0.0f64);
    for w in steps.windows(4) {
        let t: [f64; 4] = std::array::from_fn(|k| w[k].t_s);
        if !(t[0] < t[1] && t[1] < t[2] && t[2] < t[3]) {
            return None;
        }
        let x: [DVec3; 4] = std::array::from_fn(|k| w[k].tip_mm.as_dvec3());
        let d1: [DVec3; 3] = std::array::from_fn(|k| (x[k + 1] - x[k]) / (t[k + 1] - t[k]));
        let d2: [DVec3; 2] = std::array::from_fn(|k| (d1[k + 1] - d1[k]) / (t[k + 2] - t[k]));
        let d3 = (d2[1] - d2[0]) / (t[3] - t[0]);
        let weight = t[2] - t[1];
        acc += 6.0 * d3.length() * weight;
        total_w += weight;
    }
    Some(acc / total_w)
}

/// All metrics of one episode.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EpisodeMetrics {
    /// `N_step`.
    pub steps: usize,
    /// Episode duration `t_N − t_1`, s.
    #[serde(deserialize_with = "nan_from_null")]
    pub duration_s: f64,
    /// Reached the end of the colon.
    pub success: bool,
    /// `D_geo` (`None` for an empty episode).
    pub d_geo: Option<f64>,
    /// `D_geo` of the truth ([`d_geo_true`]).
    #[serde(default)]
    pub d_geo_true: Option<f64>,
    /// Headline `S_nav` by [`EvalConfig::s_nav_path`].
    #[serde(deserialize_with = "nan_from_null")]
    pub s_nav: f64,
    /// `S_nav` as printed in the paper.
    #[serde(deserialize_with = "nan_from_null")]
    pub s_nav_literal: f64,
    /// `S_nav` with the excess-path term.
    #[serde(deserialize_with = "nan_from_null")]
    pub s_nav_excess: f64,
    /// Jerk index `J`, mm/s³ (`None` with fewer than 4 steps).
    pub jerk_mm_s3: Option<f64>,
    /// `N_col`: steps with a wall contact.
    pub collision_steps: usize,
    /// Number of contact onsets.
    pub collision_events: usize,
    /// `D_p`, mm.
    #[serde(deserialize_with = "nan_from_null")]
    pub path_length_mm: f64,
    /// `ΔS`, mm.
    #[serde(deserialize_with = "nan_from_null")]
    pub centerline_covered_mm: f64,
    /// `max s / L_c`.
    #[serde(deserialize_with = "nan_from_null")]
    pub progress: f64,
}

/// Computes every metric of `rec`.
pub fn episode_metrics(rec: &EpisodeRecord, cfg: &EvalConfig) -> EpisodeMetrics {
    let steps = &rec.steps;
    let (n_col, n) = (collision_steps(steps), steps.len());
    let d_p = path_length(steps);
    let covered = centerline_covered(steps);
    let lit = s_nav_literal(n_col, n, d_p, rec.colon_length_mm as f64);
    let exc = s_nav_excess(n_col, n, d_p, covered);
    EpisodeMetrics {
        steps: n,
        duration_s: match (steps.first(), steps.last()) {
            (Some(a), Some(b)) => b.t_s - a.t_s,
            _ => 0.0,
        },
        success: rec.success,
        d_geo: d_geo(steps),
        d_geo_true: d_geo_true(steps),
        s_nav: match cfg.s_nav_path {
            SnavPath::Literal => lit,
            SnavPath::Excess => exc,
        },
        s_nav_literal: lit,
        s_nav_excess: exc,
        jerk_mm_s3: jerk(steps),
        collision_steps: n_col,
        collision_events: collision_events(steps),
        path_length_mm: d_p,
        centerline_covered_mm: covered,
        progress: progress(steps, rec.colon_length_mm),
    }
}

/// Reads a JSON number, or `null` as NaN: JSON has no NaN, so serde_json
/// writes a NaN `f64` (the summary of no values) as `null`; without this an
/// evaluation file with such a summary could not be read back.
fn nan_from_null<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// Mean ± standard deviation of a metric over episodes. `std` is the
/// population standard deviation `√(Σ(x − mean)²/n)` (numpy's default);
/// `n` counts the finite values used (others are skipped); `mean = std = NaN`
/// when `n = 0`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MetricSummary {
    /// Mean.
    #[serde(deserialize_with = "nan_from_null")]
    pub mean: f64,
    /// Population standard deviation.
    #[serde(deserialize_with = "nan_from_null")]
    pub std: f64,
    /// Number of values.
    pub n: usize,
}

impl MetricSummary {
    /// The summary of no values (`mean = std = NaN`, `n = 0`).
    pub fn missing() -> Self {
        Self { mean: f64::NAN, std: f64::NAN, n: 0 }
    }

    /// Summary of the finite values of `values` (two-pass, f64).
    pub fn from_values(values: impl IntoIterator<Item = f64>) -> Self {
        let v: Vec<f64> = values.into_iter().filter(|x| x.is_finite()).collect();
        if v.is_empty() {
            return Self { mean: f64::NAN, std: f64::NAN, n: 0 };
        }
        let n = v.len() as f64;
        let mean = v.iter().sum::<f64>() / n;
        let var = v.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n;
        Self { mean, std: var.sqrt(), n: v.len() }
    }
}

impl std::fmt::Display for MetricSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:.2} ± {:.2}", self.mean, self.std)
    }
}

/// The metrics of a set of episodes, each as mean ± std.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EvalSummary {
    /// Number of episodes.
    pub episodes: usize,
    /// Success indicator (1/0): its mean is the success rate.
    pub success_rate: MetricSummary,
    /// `D_geo`.
    pub d_geo: MetricSummary,
    /// `D_geo` of the truth (NaN in summaries written before it existed).
    #[serde(default = "MetricSummary::missing")]
    pub d_geo_true: MetricSummary,
    /// Headline `S_nav`.
    pub s_nav: MetricSummary,
    /// Literal `S_nav`.
    pub s_nav_literal: MetricSummary,
    /// Excess-path `S_nav`.
    pub s_nav_excess: MetricSummary,
    /// Jerk index, mm/s³.
    pub jerk_mm_s3: MetricSummary,
    /// `N_col` per episode.
    pub collision_steps: MetricSummary,
    /// Contact onsets per episode.
    pub collision_events: MetricSummary,
    /// `D_p`, mm.
    pub path_length_mm: MetricSummary,
    /// Centerline progress `max s / L_c`.
    pub progress: MetricSummary,
}

impl std::fmt::Display for EvalSummary {
    /// The paper's table layout, one metric per line as `mean ± std`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "episodes            {}", self.episodes)?;
        writeln!(f, "success rate        {}", self.success_rate)?;
        writeln!(f, "D_geo (↓)           {}   (of the ground-truth-depth target: {})", self.d_geo, self.d_geo_true)?;
        writeln!(f, "S_nav (↑)           {}   (paper's formula; ours, excess path: {})", self.s_nav_literal, self.s_nav_excess)?;
        writeln!(f, "J (↓, mm/s³)        {}", self.jerk_mm_s3)?;
        writeln!(f, "collision steps     {}", self.collision_steps)?;
        writeln!(f, "path length (mm)    {}", self.path_length_mm)?;
        write!(f, "progress (of L_c)   {}", self.progress)
    }
}

/// Aggregates per-episode metrics (mean ± population std of each).
pub fn summarize(m: &[EpisodeMetrics]) -> EvalSummary {
    let s = |f: &dyn Fn(&EpisodeMetrics) -> f64| MetricSummary::from_values(m.iter().map(f));
    EvalSummary {
        episodes: m.len(),
        success_rate: s(&|e| e.success as u8 as f64),
        d_geo: s(&|e| e.d_geo.unwrap_or(f64::NAN)),
        d_geo_true: s(&|e| e.d_geo_true.unwrap_or(f64::NAN)),
        s_nav: s(&|e| e.s_nav),
        s_nav_literal: s(&|e| e.s_nav_literal),
        s_nav_excess: s(&|e| e.s_nav_excess),
        jerk_mm_s3: s(&|e| e.jerk_mm_s3.unwrap_or(f64::NAN)),
        collision_steps: s(&|e| e.collision_steps as f64),
        collision_events: s(&|e| e.collision_events as f64),
        path_length_mm: s(&|e| e.path_length_mm),
        progress: s(&|e| e.progress),
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_nan_summary_written_as_null_reads_back_as_nan() {
        let s = MetricSummary::missing();
        let json = serde_json::to_string(&s).unwrap();
        assert_eq!(json, r#"{"mean":null,"std":null,"n":0}"#);
        let back: MetricSummary = serde_json::from_str(&json).unwrap();
        assert!(back.mean.is_nan() && back.std.is_nan() && back.n == 0);
        let finite: MetricSummary = serde_json::from_str(r#"{"mean":1.5,"std":0.25,"n":2}"#).unwrap();
        assert_eq!(finite, MetricSummary { mean: 1.5, std: 0.25, n: 2 });
    }

    use super::*;

    /// A step at time `t` with the tip at `p` on a straight centerline along
    /// +Z (p̂ = (0, 0, p.z), s = p.z, r = 10), target at the centre of 64×64.
    fn step(t: f64, p: Vec3) -> StepRecord {
        StepRecord {
            t_s: t,
            tip_mm: p,
            target_px: [32.0, 32.0],
            image_size: [64, 64],
            d_px: 0.0,
            true_d_px: 0.0,
            d_max_px: 0.5 * 64f32.hypot(64.0),
            tip_contacts: 0,
            body_contacts: 0,
            centerline_point_mm: Vec3::new(0.0, 0.0, p.z),
            s_mm: p.z,
            radius_mm: 10.0,
        }
    }

    fn straight_run(n: usize) -> Vec<StepRecord> {
        (0..n).map(|i| step(0.1 * i as f64, Vec3::new(0.0, 0.0, 10.0 * i as f32))).collect()
    }

    #[test]
    fn d_geo_is_zero_for_a_straight_centred_run() {
        assert_eq!(d_geo(&straight_run(20)), Some(0.0));
        assert_eq!(d_geo(&[]), None);
    }

    #[test]
    fn d_geo_hand_value() {
        // Step 1: d/d_max = 0.5, ‖p − p̂‖ = 2, r = 10 → 0.5·1.1 = 0.55.
        // Step 2: d/d_max = 0.2, on the centerline → 0.2. Mean 0.375.
        let mut a = step(0.0, Vec3::new(2.0, 0.0, 0.0));
        a.d_px = 10.0;
        a.d_max_px = 20.0;
        let mut b = step(0.1, Vec3::new(0.0, 0.0, 1.0));
        b.d_px = 4.0;
        b.d_max_px = 20.0;
        assert!((d_geo(&[a, b]).unwrap() - 0.375).abs() < 1e-12);
        // The truth at the centre on step 1, d/d_max = 0.6 on step 2 → (0 + 0.6)/2.
        (a.true_d_px, b.true_d_px) = (0.0, 12.0);
        assert!((d_geo_true(&[a, b]).unwrap() - 0.3).abs() < 1e-12);
        assert!((d_geo(&[a, b]).unwrap() - 0.375).abs() < 1e-12, "the perceived D_geo is unchanged");
    }

    #[test]
    fn s_nav_literal_and_excess_hand_values() {
        // 10 steps along z = 0, 10, …, 90: D_p = 90, ΔS = 90, L_c = 100.
        // Contacts at steps 2 (tip), 3 (body), 7 (both) → N_col = 3, 2 onsets.
        let mut steps = straight_run(10);
        steps[2].tip_contacts = 1;
        steps[3].body_contacts = 2;
        steps[7].tip_contacts = 1;
        steps[7].body_contacts = 1;
        let rec = EpisodeRecord { steps, colon_length_mm: 100.0, success: false, termination: None };
        assert_eq!(collision_steps(&rec.steps), 3);
        assert_eq!(collision_events(&rec.steps), 2);
        assert!((path_length(&rec.steps) - 90.0).abs() < 1e-9);
        // Literal: 1 − (0.6·0.3 + 0.4·0.9) = 1 − (0.18 + 0.36) = 0.46.
        assert!((s_nav(&rec, SnavPath::Literal) - 0.46).abs() < 1e-12);
        // Excess: path = covered → e = 0 → 1 − 0.18 = 0.82.
        assert!((s_nav(&rec, SnavPath::Excess) - 0.82).abs() < 1e-12);
        let m = episode_metrics(&rec, &EvalConfig::default());
        assert_eq!(m.s_nav, m.s_nav_excess);
        assert!((m.progress - 0.9).abs() < 1e-9 && (m.duration_s - 0.9).abs() < 1e-12);
        // Direct formula values; complete traversal: literal = excess − 0.4.
        assert!((s_nav_literal(0, 100, 120.0, 100.0) - 0.52).abs() < 1e-12);
        assert!((s_nav_excess(0, 100, 120.0, 100.0) - 0.92).abs() < 1e-12);
        assert_eq!(s_nav_excess(0, 10, 0.0, 0.0), 0.6, "no progress = worst path term");
    }

    #[test]
    fn jerk_of_a_cubic_is_six_a() {
        // x(t) = a·t³ with dyadic times: every value exact → J = 6‖a‖ exactly.
        let a = Vec3::new(2.0, 0.0, 0.0);
        let steps: Vec<StepRecord> = (0..12)
            .map(|i| {
                let t = 0.5 * i as f32;
                step(t as f64, a * t * t * t)
            })
            .collect();
        assert_eq!(jerk(&steps), Some(12.0));
        // Non-uniform steps, 3-D a and a lower-order part: still 6‖a‖.
        let a = Vec3::new(0.5, -1.0, 0.25);
        let ts = [0.0f64, 0.1, 0.25, 0.3, 0.5, 0.65, 0.7, 0.9];
        let steps: Vec<StepRecord> = ts
            .iter()
            .map(|&t| {
                let tt = t as f32;
                step(t, a * tt * tt * tt + Vec3::new(1.0, 2.0, 3.0) * tt * tt + Vec3::splat(5.0))
            })
            .collect();
        let j = jerk(&steps).unwrap();
        let want = 6.0 * a.as_dvec3().length();
        assert!((j - want).abs() < 1e-3 * want, "{j} vs {want}");
        // Straight constant-velocity run: zero jerk; too short: None.
        assert!(jerk(&straight_run(10)).unwrap() < 1e-9);
        assert_eq!(jerk(&straight_run(3)), None);
    }

    #[test]
    fn summary_mean_and_population_std() {
        let s = MetricSummary::from_values([1.0, 2.0, 3.0, 4.0, f64::NAN]);
        assert_eq!(s.n, 4);
        assert_eq!(s.mean, 2.5);
        assert!((s.std - 1.25f64.sqrt()).abs() < 1e-12);
        assert_eq!(s.to_string(), "2.50 ± 1.12");
        let rec = EpisodeRecord { steps: straight_run(10), colon_length_mm: 100.0, success: true, termination: None };
        let m = episode_metrics(&rec, &EvalConfig::default());
        let mut m2 = m;
        m2.success = false;
        let sum = summarize(&[m, m2]);
        assert_eq!((sum.episodes, sum.success_rate.mean, sum.success_rate.std), (2, 0.5, 0.5));
        assert_eq!(sum.d_geo.mean, 0.0);
    }

    #[test]
    fn records_round_trip_through_json() {
        let rec = EpisodeRecord {
            steps: straight_run(3),
            colon_length_mm: 100.0,
            success: true,
            termination: Some(Termination::ReachedEnd),
        };
        let s = serde_json::to_string(&rec).unwrap();
        assert!(s.contains("\"reached_end\""));
        assert_eq!(serde_json::from_str::<EpisodeRecord>(&s).unwrap(), rec);
        let c: EvalConfig = serde_json::from_str("{\"s_nav_path\": \"literal\"}").unwrap();
        assert_eq!(c.s_nav_path, SnavPath::Literal);
    }
}
