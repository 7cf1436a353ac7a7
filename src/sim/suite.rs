//! The evaluation suite: seeded procedural colons that no method is trained
//! or tuned on, whose bends and radii span C0 to tighter than C1, so a table
//! over them does not saturate the way C1 and C2 alone can.
//!
//! Colon `k` of a suite of `n` has difficulty `t = k/(n − 1)` (0 for a
//! one-colon suite) and is drawn from a ChaCha8 stream seeded with
//! `derive_seed(seed, "suite", k)`:
//!
//! - a turtle path (`sim::colon::turtle_path`, a control point every 10 mm) of
//!   a 40–70 mm entry straight, then `4 + round(t)` arcs, each followed by a
//!   30–70 mm straight, and a last straight so that `L_c ≈ 700 mm`;
//! - arc radius `ρ(t)·U(0.85, 1.15)` with `ρ` log-interpolated from 260 mm
//!   (C0's bends are 240–300 mm) to 42 mm (C1's are 50–60 mm), arc angle
//!   `U(20°, 30°)` at `t = 0` growing linearly to `U(90°, 130°)` at `t = 1`
//!   (C1: 60–120°), roll `U(−180°, 180°)` about the heading (3-D bends);
//! - base radius knots every ~130 mm, `R = 25.5 + h(t)·U(−1, 1)` mm with
//!   `h` from 1.5 (C0: 24–27 mm) to 6 (C1: 21–29 mm; here 19.5–31.5);
//!   folds every `U(34, 38)` mm, depth `0.16 + 0.04·t`, C0's lobe and jitter;
//! - the mucosa alternates: `pink` (C0/C1) for even `k`, `pale` (C2) for odd.
//!
//! A draw whose wall would fold over (tightest bend within `1.05·r_max`) or
//! whose limbs come close to each other is rejected and drawn again from the
//! same stream, so every colon of a suite is a simple tube and the suite is
//! a pure function of `(seed, n)`.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::config::ProceduralColon;
use crate::sim::colon::{ColonModel, PathPiece, simple_tube_arc_factor, turtle_path};
use crate::sim::texture::MucosaPreset;
use crate::train::derive_seed;

/// Target centerline length of a suite colon, mm (C0: 716, C1: 723).
pub const SUITE_LENGTH_MM: f32 = 700.0;

/// Largest number of rejected draws before a colon is given up on (never
/// reached for the parameter ranges above; a bound, not a tuning knob).
const MAX_DRAWS: usize = 200;

/// The `index`-th colon (0-based) of the suite of `count` colons drawn from
/// `seed`, as a `[colon.procedural]` spec named `suite-<seed>-<index>`.
/// Panics if `index >= count` or no valid tube is found in [`MAX_DRAWS`] draws.
pub fn suite_colon(seed: u64, index: usize, count: usize) -> ProceduralColon {
    assert!(index < count, "colon {index} of a suite of {count}");
    let t = if count > 1 { index as f32 / (count - 1) as f32 } else { 0.0 };
    let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(seed, "suite", index as u64));
    for _ in 0..MAX_DRAWS {
        let spec = draw(&mut rng, t, format!("suite-{seed}-{index}"), index);
        if let Ok(model) = ColonModel::procedural(&spec)
            && simple_tube_arc_factor(&model).is_some()
        {
            return spec;
        }
    }
    panic!("suite colon {index} of seed {seed}: no simple tube in {MAX_DRAWS} draws")
}

/// Every colon of the suite of `count` drawn from `seed`.
pub fn suite(seed: u64, count: usize) -> Vec<ProceduralColon> {
    (0..count).map(|k| suite_colon(seed, k, count)).collect()
}

/// One draw of the parameters at difficulty `t` (see the module docs).
fn draw(rng: &mut ChaCha8Rng, t: f32, name: String, index: usize) -> ProceduralColon {
    let lerp = |a: f32, b: f32| a + (b - a) * t;
    let bend_radius = 260.0f32 * (42.0f32 / 260.0).powf(t);
    let arcs = 4 + t.round() as usize;
    let mut pieces = vec![PathPiece::Straight(rng.random_range(40.0..70.0))];
    let mut length = match pieces[0] {
        PathPiece::Straight(l) => l,
        PathPiece::Arc { .. } => unreachable!(),
    };
    for _ in 0..arcs {
        let radius = bend_radius * rng.random_range(0.85..1.15);
        let angle_deg = rng.random_range(lerp(20.0, 90.0)..lerp(30.0, 130.0));
        let roll_deg = rng.random_range(-180.0..180.0);
        let straight = rng.random_range(30.0..70.0);
        length += radius * angle_deg.to_radians() + straight;
        pieces.push(PathPiece::Arc { radius, angle_deg, roll_deg });
        pieces.push(PathPiece::Straight(straight));
    }
    if length < SUITE_LENGTH_MM - 5.0 {
        pieces.push(PathPiece::Straight(SUITE_LENGTH_MM - length));
        length = SUITE_LENGTH_MM;
    }
    let control_points = turtle_path(&pieces, 10.0).into_iter().map(|p| p.to_array()).collect();
    let half_width = lerp(1.5, 6.0);
    let knots = (length / 130.0).ceil() as usize;
    let base_radius_mm = (0..=knots).map(|i| [i as f32 * length / knots as f32, 25.5 + half_width * rng.random_range(-1.0..1.0)]).collect();
    ProceduralColon {
        name,
        control_points,
        base_radius_mm,
        fold_spacing_mm: rng.random_range(34.0..38.0),
        fold_depth: lerp(0.16, 0.20),
        fold_sharpness: 6.0,
        lobe_amplitude: 0.05,
        fold_jitter_mm: 3.0,
        texture: if index % 2 == 0 { MucosaPreset::Pink } else { MucosaPreset::Pale },
        palette: None,
        seed: rng.random_range(0..u32::MAX as u64),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::colon::max_radius;

    #[test]
    fn the_suite_is_seeded_valid_and_spans_c0_to_tighter_than_c1() {
        let a = suite(7, 20);
        assert_eq!(a, suite(7, 20), "a pure function of the seed");
        assert_ne!(a[3], suite(8, 20)[3], "another seed, other colons");
        let c0 = ColonModel::builtin(crate::config::ColonModelName::C0);
        let c1 = ColonModel::builtin(crate::config::ColonModelName::C1);
        let (c0_bend, c1_bend) = (c0.centerline.min_curvature_radius(), c1.centerline.min_curvature_radius());
        let mut bends = Vec::new();
        for (k, spec) in a.iter().enumerate() {
            assert_eq!(spec.name, format!("suite-7-{k}"));
            let mut cfg = crate::config::ExperimentConfig::default();
            cfg.colon.procedural = Some(spec.clone());
            cfg.validate().unwrap_or_else(|e| panic!("colon {k}: {e:?}"));
            let m = ColonModel::procedural(spec).unwrap();
            assert!((0.9 * SUITE_LENGTH_MM..1.6 * SUITE_LENGTH_MM).contains(&m.length()), "colon {k}: L_c {}", m.length());
            assert!(simple_tube_arc_factor(&m).is_some(), "colon {k} is a simple tube");
            assert!(max_radius(&m.radius, m.length()) < 35.0);
            bends.push(m.centerline.min_curvature_radius());
        }
        // The easiest colon bends no tighter than half of C0's tightest
        // bend; the hardest is tighter than C1.
        assert!(bends[0] > 0.5 * c0_bend, "easiest {} vs C0 {c0_bend}", bends[0]);
        assert!(bends[19] < c1_bend, "hardest {} vs C1 {c1_bend}", bends[19]);
        assert!(bends[..5].iter().all(|&b| b > c1_bend), "{bends:?}");
        assert!(a.iter().step_by(2).all(|s| s.texture == MucosaPreset::Pink));
        assert!(a.iter().skip(1).step_by(2).all(|s| s.texture == MucosaPreset::Pale));
    }
}
