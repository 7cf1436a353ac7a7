//! Seeded families of procedural colons for depth pretraining and for
//! out-of-distribution evaluation (issue 13: a foundation trained on a broad
//! distribution, none of its colons C0, C1 or C2).
//!
//! Colon `k` of family `f` with seed `seed` is drawn from a ChaCha8 stream
//! seeded with `derive_seed(seed, f.tag(), k)`, so a family is a pure
//! function of `(family, seed)` and colon `k` does not depend on how many
//! colons are drawn.
//!
//! Geometry (both families): a turtle path (`sim::colon::turtle_path`, a
//! control point every 10 mm) of a 30–80 mm entry straight, then 3–7 arcs of
//! radius log-uniform in [45, 400] mm (C1's tightest bends are 50–60 mm, C0's
//! 240–300), angle 20–120°, roll uniform about the heading (3-D bends), each
//! followed by a 20–80 mm straight; base radius knots every 90–150 mm with
//! `R ~ U(17, 33)` mm (C0 24–27, C1 21–29); folds every 25–50 mm, depth
//! 0.08–0.30, sharpness 3–12, triangular lobe 0–0.12, jitter 0–6 mm. A draw
//! whose wall would fold over or whose limbs come close
//! ([`simple_tube_arc_factor`]) is drawn again from the same stream.
//!
//! Texture: [`ColonFamily::Foundation`] mixes the two presets' palettes at a
//! random weight, then scales brightness by U(0.7, 1.2) and each channel by
//! U(0.9, 1.1), with vessel scale U(5, 20) mm, width U(0.03, 0.10) and
//! strength U(0.3, 0.9) — pink-to-pale mucosa with sparse to dense vessels.
//! [`ColonFamily::Foreign`] is another texture family that neither C0–C2
//! nor the foundation contains: grey-blue to grey-green mucosa with purple
//! vessels, either very fine and dense (2.5–4.5 mm) or coarse (25–40 mm).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::config::ProceduralColon;
use crate::sim::colon::{ColonModel, PathPiece, simple_tube_arc_factor, turtle_path};
use crate::sim::texture::{MucosaPalette, MucosaPreset};
use crate::train::derive_seed;

/// Largest number of rejected draws before a colon is given up on (a bound,
/// not a tuning knob: about one draw in three is rejected).
const MAX_DRAWS: usize = 500;

/// Which family a colon is drawn from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ColonFamily {
    /// Broad pretraining distribution (pink-to-pale mucosa).
    Foundation,
    /// Evaluation only: another texture family (grey-blue/green mucosa).
    Foreign,
}

impl std::str::FromStr for ColonFamily {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "foundation" => Ok(Self::Foundation),
            "foreign" => Ok(Self::Foreign),
            _ => Err(format!("unknown colon family `{s}`: expected foundation or foreign")),
        }
    }
}

impl ColonFamily {
    /// The tag of the family's seed stream and of its colons' names.
    pub fn tag(self) -> &'static str {
        match self {
            ColonFamily::Foundation => "foundation",
            ColonFamily::Foreign => "foreign",
        }
    }
}

/// Colon `index` of `family` drawn from `seed`, as a `[colon.procedural]`
/// spec named `<family>-<seed>-<index>`.
/// Panics if no valid tube is found in [`MAX_DRAWS`] draws (never seen for
/// the ranges above).
pub fn family_colon(family: ColonFamily, seed: u64, index: usize) -> ProceduralColon {
    let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(seed, family.tag(), index as u64));
    for _ in 0..MAX_DRAWS {
        let spec = draw(&mut rng, family, format!("{}-{seed}-{index}", family.tag()));
        if let Ok(model) = ColonModel::procedural(&spec)
            && simple_tube_arc_factor(&model).is_some()
        {
            return spec;
        }
    }
    panic!("{} colon {index} of seed {seed}: no simple tube in {MAX_DRAWS} draws", family.tag())
}

fn draw(rng: &mut ChaCha8Rng, family: ColonFamily, name: String) -> ProceduralColon {
    let mut pieces = vec![PathPiece::Straight(rng.random_range(30.0..80.0))];
    for _ in 0..rng.random_range(3..=7) {
        let radius = (45.0f32.ln() + rng.random::<f32>() * (400.0f32 / 45.0).ln()).exp();
        pieces.push(PathPiece::Arc { radius, angle_deg: rng.random_range(20.0..120.0), roll_deg: rng.random_range(-180.0..180.0) });
        pieces.push(PathPiece::Straight(rng.random_range(20.0..80.0)));
    }
    let control_points: Vec<[f32; 3]> = turtle_path(&pieces, 10.0).into_iter().map(|p| p.to_array()).collect();
    let length: f32 = control_points.windows(2).map(|w| glam::Vec3::from_array(w[0]).distance(glam::Vec3::from_array(w[1]))).sum();
    let mut base_radius_mm = Vec::new();
    let mut s = 0.0f32;
    while s < length + 150.0 {
        base_radius_mm.push([s, rng.random_range(17.0..33.0)]);
        s += rng.random_range(90.0..150.0);
    }
    let (texture, palette) = match family {
        ColonFamily::Foundation => foundation_palette(rng),
        ColonFamily::Foreign => foreign_palette(rng),
    };
    ProceduralColon {
        name,
        control_points,
        base_radius_mm,
        fold_spacing_mm: rng.random_range(25.0..50.0),
        fold_depth: rng.random_range(0.08..0.30),
        fold_sharpness: rng.random_range(3.0..12.0),
        lobe_amplitude: rng.random_range(0.0..0.12),
        fold_jitter_mm: rng.random_range(0.0..6.0),
        texture,
        palette: Some(palette),
        seed: rng.random_range(0..1 << 20),
    }
}

fn clamp01(c: [f32; 3]) -> [f32; 3] {
    c.map(|v| v.clamp(0.0, 1.0))
}

fn foundation_palette(rng: &mut ChaCha8Rng) -> (MucosaPreset, MucosaPalette) {
    let (a, b) = (MucosaPreset::Pink.palette(), MucosaPreset::Pale.palette());
    let t: f32 = rng.random();
    let bright = rng.random_range(0.7..1.2f32);
    let tint: [f32; 3] = [rng.random_range(0.9..1.1), rng.random_range(0.9..1.1), rng.random_range(0.9..1.1)];
    // The two presets mixed at `t`, brightened and tinted per channel.
    let shade = |x: [f32; 3], y: [f32; 3]| clamp01([0, 1, 2].map(|i| (x[i] + (y[i] - x[i]) * t) * bright * tint[i]));
    let palette = MucosaPalette {
        base: shade(a.base, b.base),
        mottle: shade(a.mottle, b.mottle),
        vessel: shade(a.vessel, b.vessel),
        vessel_scale_mm: rng.random_range(5.0..20.0),
        vessel_width: rng.random_range(0.03..0.10),
        vessel_strength: rng.random_range(0.3..0.9),
        mottle_scale_mm: rng.random_range(8.0..30.0),
    };
    (if t < 0.5 { MucosaPreset::Pink } else { MucosaPreset::Pale }, palette)
}

fn foreign_palette(rng: &mut ChaCha8Rng) -> (MucosaPreset, MucosaPalette) {
    let g = rng.random_range(0.45..0.75f32);
    let green = rng.random::<f32>();
    let base = [g * 0.85, g * (0.95 + 0.1 * green), g * (1.1 - 0.15 * green)];
    let fine = rng.random::<bool>();
    let palette = MucosaPalette {
        base: clamp01(base),
        mottle: clamp01(base.map(|v| v * rng.random_range(0.8..1.2))),
        vessel: clamp01([rng.random_range(0.3..0.45), rng.random_range(0.05..0.15), rng.random_range(0.35..0.5)]),
        vessel_scale_mm: if fine { rng.random_range(2.5..4.5) } else { rng.random_range(25.0..40.0) },
        vessel_width: rng.random_range(0.05..0.12),
        vessel_strength: rng.random_range(0.5..0.95),
        mottle_scale_mm: rng.random_range(5.0..60.0),
    };
    (MucosaPreset::Pale, palette)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn family_colons_are_valid_seeded_and_varied() {
        let a: Vec<_> = (0..6).map(|k| family_colon(ColonFamily::Foundation, 5, k)).collect();
        // A pure function of (family, seed, index).
        assert_eq!(a[3], family_colon(ColonFamily::Foundation, 5, 3));
        assert_ne!(a[3], family_colon(ColonFamily::Foundation, 6, 3));
        assert_ne!(a[3].control_points, family_colon(ColonFamily::Foreign, 5, 3).control_points);
        let mut lengths = Vec::new();
        for spec in &a {
            spec.validate().unwrap();
            let m = ColonModel::procedural(spec).unwrap();
            assert!(simple_tube_arc_factor(&m).is_some(), "{}", spec.name);
            lengths.push(m.length());
            // Not a built-in: C0/C1 are 716/723 mm with fixed paths.
            assert_ne!(spec.control_points.len(), 0);
        }
        let (lo, hi) = lengths.iter().fold((f32::MAX, 0.0f32), |(l, h), &x| (l.min(x), h.max(x)));
        assert!(hi - lo > 50.0, "lengths {lengths:?} barely vary");
        let bases: Vec<[f32; 3]> = a.iter().map(|s| s.palette.unwrap().base).collect();
        assert!(bases.windows(2).any(|w| w[0] != w[1]));
    }

    #[test]
    fn the_foreign_family_is_blue_grey_and_the_foundation_warm() {
        for k in 0..8 {
            let f = family_colon(ColonFamily::Foundation, 1, k).palette.unwrap().base;
            let g = family_colon(ColonFamily::Foreign, 1, k).palette.unwrap().base;
            assert!(f[0] > f[2], "foundation {k}: {f:?} is not warm");
            assert!(g[2] > g[0], "foreign {k}: {g:?} is not blue-grey");
        }
    }
}
