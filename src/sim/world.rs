//! Contacts between the robot and the colon wall, resolved by rapier.
//!
//! The wall is one fixed rapier trimesh collider (friction and restitution from
//! the config). The robot is kinematic — its motion is commanded, as on the real
//! FTL robot — so contacts are resolved as a move-and-slide: the tip sphere is
//! swept along its commanded displacement with rapier's shape cast, stops at the
//! wall, and the remainder slides along the wall, reduced by Coulomb friction
//! and with a small restitution bounce. The tip therefore never passes through
//! the wall. The shape cast's triangles come from rapier's BVH; each ball–
//! triangle time of impact is computed in closed form
//! ([`crate::sim::ball_cast`]) instead of by parry's GJK.

use std::cell::Cell;
use std::sync::Arc;
use std::time::Instant;

use glam::Vec3;
use rapier3d::parry::query::ShapeCastOptions;
use rapier3d::prelude::*;

use crate::sim::colon::ColonModel;

/// The wall mesh could not be turned into a collider.
#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    /// rapier rejected the triangle mesh (e.g. degenerate or empty).
    #[error("colon `{model}`: the wall mesh is not a valid rapier trimesh: {reason}")]
    InvalidMesh {
        /// Model name.
        model: String,
        /// rapier's reason.
        reason: String,
    },
}

/// The wall's collision shape, shareable between the worlds of many envs
/// (a `SharedShape` is reference-counted; its BVH is built once).
pub fn wall_shape(model: &ColonModel) -> Result<SharedShape, WorldError> {
    SharedShape::trimesh(model.mesh.vertices.clone(), model.mesh.indices.clone())
        .map_err(|e| WorldError::InvalidMesh { model: model.name.clone(), reason: e.to_string() })
}

/// Result of sweeping a sphere through the world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sweep {
    /// Where the sphere's centre ended, mm.
    pub end: Vec3,
    /// Whether the sweep touched the wall.
    pub hit: bool,
    /// Wall normal (into the lumen) of the last contact, if any.
    pub normal: Option<Vec3>,
}

/// What the contact queries cost so far (diagnostics for the benches; never
/// read by the simulation).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ContactStats {
    /// Sphere sweeps that went to rapier's shape casts.
    pub sweeps_exact: u64,
    /// Sweeps the analytic bound proved free (no rapier query).
    pub sweeps_skipped: u64,
    /// Time in rapier's shape casts.
    pub sweep_time: std::time::Duration,
    /// Sphere–wall contact tests that went to rapier's point query.
    pub touches_exact: u64,
    /// Contact tests the analytic bound decided (no rapier query).
    pub touches_skipped: u64,
    /// Time in rapier's point queries.
    pub touch_time: std::time::Duration,
    /// Time in the analytic bound (centerline projections).
    pub bound_time: std::time::Duration,
}

/// A rapier collision world holding the colon wall.
pub struct ContactWorld {
    bodies: RigidBodySet,
    colliders: ColliderSet,
    broad_phase: BroadPhaseBvh,
    narrow_phase: NarrowPhase,
    friction: f32,
    restitution: f32,
    bound: Option<AnalyticBound>,
    last_s: Cell<f32>,
    stats: Cell<ContactStats>,
}

/// The analytic clearance bound of [`ContactWorld::with_analytic_bound`].
struct AnalyticBound {
    model: Arc<ColonModel>,
    /// `min_θ r(s_i, θ)` at every centerline station `s_i`, mm.
    station_min_r: Vec<f32>,
    /// Station spacing, mm.
    ds: f32,
    /// Largest ratio of centerline arc length to wall distance (`< 4`).
    arc_factor: f32,
}

/// How far the wall mesh may lie from the model's analytic surface `r(s, θ)`
/// (facet sagitta, interpolation between rings), mm; checked by the tests.
pub const ANALYTIC_BOUND_TOLERANCE_MM: f32 = 1.0;
/// Arc-length window of the cheap centerline projection used by the bound, mm.
const BOUND_WINDOW_MM: f32 = 30.0;

/// Gap kept between a swept sphere and the wall, mm.
const SKIN_MM: f32 = 0.05;
/// Iterations of the move-and-slide loop.
const SLIDE_ITERATIONS: usize = 4;

impl ContactWorld {
    /// A world with the wall `shape` and the given contact material.
    ///
    /// # Parameters
    /// - `friction`: Coulomb coefficient μ applied to sliding contact.
    /// - `restitution`: fraction e of the blocked normal motion returned as a bounce.
    pub fn new(shape: SharedShape, friction: f32, restitution: f32) -> Self {
        let bodies = RigidBodySet::new();
        let mut colliders = ColliderSet::new();
        colliders.insert(ColliderBuilder::new(shape).friction(friction).restitution(restitution).build());
        let mut world = Self {
            bodies,
            colliders,
            broad_phase: BroadPhaseBvh::new(),
            narrow_phase: NarrowPhase::new(),
            friction,
            restitution,
            bound: None,
            last_s: Cell::new(0.0),
            stats: Cell::new(ContactStats::default()),
        };
        // One collision-pipeline step indexes the wall in the broad phase.
        let mut islands = IslandManager::new();
        CollisionPipeline::new().step(
            0.0,
            &mut islands,
            &mut world.broad_phase,
            &mut world.narrow_phase,
            &mut world.bodies,
            &mut world.colliders,
            &(),
            &(),
        );
        world
    }

    /// Builds the wall shape of `model` and a world around it.
    pub fn for_model(model: &ColonModel, friction: f32, restitution: f32) -> Result<Self, WorldError> {
        Ok(Self::new(wall_shape(model)?, friction, restitution))
    }

    /// Lets [`Self::touches`] skip rapier's query for spheres that are clearly
    /// clear of the wall by the analytic surface `r(s, θ)` of `model` (whose
    /// mesh `shape` must be): a sphere whose analytic clearance exceeds its
    /// radius by more than [`ANALYTIC_BOUND_TOLERANCE_MM`] cannot touch the
    /// mesh. Only speed changes, never a result: an undecided sphere goes to
    /// rapier. (A point deep inside a tube is near hundreds of wall triangles,
    /// so the exact query costs ~15 µs; the bound costs ~1 µs.)
    ///
    /// The bound: with `d` the distance of the centre from its centerline
    /// projection `s`, every wall point within `radius` of the centre lies at a
    /// station within `k·radius + 2` mm of `s` (arc length shrinks by at most
    /// `k = R_c/(R_c − r_max)` on the inside of the tightest bend `R_c`), and is at least
    /// `min r` of those stations from the centerline. So the sphere is clear if
    /// `min r − d > radius + tolerance`. This assumes a tube whose separate
    /// limbs are more than two radii apart (true of C0, C1 and C2).
    ///
    /// Models that are not simple tubes (see
    /// [`crate::sim::colon::simple_tube_arc_factor`]) get no bound: every
    /// query goes to rapier.
    pub fn with_analytic_bound(mut self, model: Arc<ColonModel>) -> Self {
        let Some(arc_factor) = crate::sim::colon::simple_tube_arc_factor(&model) else { return self };
        let frames = model.centerline.frames();
        let ds = model.centerline.station_spacing();
        let station_min_r = frames.iter().map(|f| model.radius.min_radius(f.s)).collect();
        self.bound = Some(AnalyticBound { model, station_min_r, ds, arc_factor });
        self
    }

    fn queries(&self) -> QueryPipeline<'_> {
        // parry's queries, with the tip's ball–triangle casts in closed form.
        self.queries_with(&crate::sim::ball_cast::WallDispatcher)
    }

    fn queries_with<'a>(&'a self, dispatcher: &'a dyn rapier3d::parry::query::QueryDispatcher) -> QueryPipeline<'a> {
        self.broad_phase.as_query_pipeline(
            dispatcher,
            &self.bodies,
            &self.colliders,
            QueryFilter::default(),
        )
    }

    /// Moves a sphere of `radius` from `start` by `delta` (mm), sliding along the
    /// wall on contact:
    ///
    /// 1. shape-cast the sphere along the remaining motion;
    /// 2. on a hit, advance to the time of impact (keeping a small skin);
    /// 3. split what is left into normal and tangential parts; drop the part
    ///    into the wall, add back `e·|v_n|` along the normal (restitution),
    ///    and shorten the tangential part by `μ·|v_n|` (Coulomb friction);
    /// 4. repeat with the tangential remainder, at most a few times.
    ///
    /// With the analytic bound ([`Self::with_analytic_bound`]) a sweep whose
    /// whole swept volume is clear of the wall by more than the skin and
    /// [`ANALYTIC_BOUND_TOLERANCE_MM`] skips rapier: the shape cast could not
    /// hit, so the sphere ends at `start + delta` exactly as after a missed
    /// cast (only speed changes; a test checks this against rapier).
    pub fn sweep_sphere(&self, start: Vec3, delta: Vec3, radius: f32) -> Sweep {
        if delta.length_squared() < 1e-12 {
            return Sweep { end: start, hit: false, normal: None };
        }
        if self.clear_of_wall(start, radius + delta.length() + SKIN_MM, &self.last_s) {
            self.count(|c| c.sweeps_skipped += 1);
            return Sweep { end: start + delta, hit: false, normal: None };
        }
        let t = Instant::now();
        let out = self.sweep_sphere_exact(start, delta, radius);
        let dt = t.elapsed();
        self.count(|c| {
            c.sweeps_exact += 1;
            c.sweep_time += dt;
        });
        out
    }

    /// The query statistics so far.
    pub fn stats(&self) -> ContactStats {
        self.stats.get()
    }

    fn count(&self, f: impl FnOnce(&mut ContactStats)) {
        let mut c = self.stats.get();
        f(&mut c);
        self.stats.set(c);
    }

    /// [`Self::touches_exact`], counted and timed.
    fn touches_counted(&self, centre: Vec3, radius: f32) -> bool {
        let t = Instant::now();
        let out = self.touches_exact(centre, radius);
        let dt = t.elapsed();
        self.count(|c| {
            c.touches_exact += 1;
            c.touch_time += dt;
        });
        out
    }

    /// [`Self::sweep_sphere`] by rapier's shape casts alone (ball–triangle
    /// casts in closed form, [`crate::sim::ball_cast`]).
    pub fn sweep_sphere_exact(&self, start: Vec3, delta: Vec3, radius: f32) -> Sweep {
        self.sweep_sphere_with(&self.queries(), start, delta, radius)
    }

    /// The move-and-slide loop of [`Self::sweep_sphere`] on query pipeline `q`.
    fn sweep_sphere_with(&self, q: &QueryPipeline<'_>, start: Vec3, delta: Vec3, radius: f32) -> Sweep {
        let ball = Ball::new(radius);
        let mut pos = start;
        let mut rem = delta;
        let mut hit = false;
        let mut normal = None;
        for _ in 0..SLIDE_ITERATIONS {
            if rem.length_squared() < 1e-12 {
                break;
            }
            let options = ShapeCastOptions {
                max_time_of_impact: 1.0,
                target_distance: SKIN_MM,
                stop_at_penetration: false,
                compute_impact_geometry_on_penetration: true,
            };
            match q.cast_shape(&Pose::from_translation(pos), rem, &ball, options) {
                None => {
                    pos += rem;
                    break;
                }
                Some((_, h)) => {
                    hit = true;
                    let toi = h.time_of_impact.clamp(0.0, 1.0);
                    pos += rem * toi;
                    let mut n = h.normal1.normalize_or_zero();
                    if n.dot(pos - h.witness1) < 0.0 {
                        n = -n;
                    }
                    normal = Some(n);
                    let left = rem * (1.0 - toi);
                    let vn = left.dot(n);
                    let mut vt = left - vn * n;
                    if vn < 0.0 {
                        let t = vt.length();
                        let f = self.friction * -vn;
                        vt *= if t > f { (t - f) / t } else { 0.0 };
                        vt += n * (self.restitution * -vn);
                    }
                    rem = vt;
                }
            }
        }
        Sweep { end: pos, hit, normal }
    }

    /// Whether a sphere of `radius` at `centre` touches or crosses the wall
    /// surface: the closest wall point is at most `radius` away. A point query
    /// bounded by `radius` lets rapier's BVH prune the rest of the wall, which
    /// an unbounded query (or a ball–trimesh intersection test) cannot do
    /// inside a tube, where much of the wall is at a similar distance.
    pub fn touches(&self, centre: Vec3, radius: f32) -> bool {
        self.touches_hinted(centre, radius, &self.last_s)
    }

    /// [`Self::touches`] with the projection starting from `hint`.
    fn touches_hinted(&self, centre: Vec3, radius: f32, hint: &Cell<f32>) -> bool {
        if self.clear_of_wall(centre, radius, hint) {
            self.count(|c| c.touches_skipped += 1);
            return false;
        }
        self.touches_counted(centre, radius)
    }

    /// How many of the spheres of `radius` at `centres` touch the wall
    /// ([`Self::touches`] of each). The centres should lie along a path (the
    /// body on the tip's trail, tip end first): each one's centerline
    /// projection starts from the previous one's, so the analytic bound's
    /// tracking window follows the chain (the tip's own hint is left alone).
    pub fn count_touching(&self, centres: &[Vec3], radius: f32) -> u32 {
        let hint = Cell::new(self.last_s.get());
        centres.iter().filter(|&&c| self.touches_hinted(c, radius, &hint)).count() as u32
    }

    /// True if the analytic bound proves a sphere of `radius` at `centre`
    /// clear of the wall mesh (its analytic clearance exceeds `radius` by more
    /// than [`ANALYTIC_BOUND_TOLERANCE_MM`]); false when undecided or without
    /// a bound. `hint` is the arc length the projection starts from (updated).
    fn clear_of_wall(&self, centre: Vec3, radius: f32, hint: &Cell<f32>) -> bool {
        let Some(b) = &self.bound else { return false };
        let t = Instant::now();
        // The hint only affects speed: a projection outside the window
        // overestimates the distance, so underestimates the clearance.
        let pr = b.model.centerline.project_near(centre, hint.get(), BOUND_WINDOW_MM);
        hint.set(pr.s);
        let half = b.arc_factor * radius + 2.0;
        let lo = ((pr.s - half) / b.ds).floor().max(0.0) as usize;
        let hi = (((pr.s + half) / b.ds).ceil() as usize).min(b.station_min_r.len() - 1);
        let min_r = b.station_min_r[lo..=hi].iter().copied().fold(f32::INFINITY, f32::min);
        let clear = min_r - pr.distance > radius + ANALYTIC_BOUND_TOLERANCE_MM;
        let dt = t.elapsed();
        self.count(|c| c.bound_time += dt);
        clear
    }

    /// [`Self::touches`] by rapier's query alone.
    pub fn touches_exact(&self, centre: Vec3, radius: f32) -> bool {
        self.queries().project_point(centre, radius, false).is_some_and(|(_, pr)| (pr.point - centre).length() <= radius)
    }

    /// Distance from `p` to the wall surface, mm.
    pub fn distance_to_wall(&self, p: Vec3) -> f32 {
        self.queries().project_point(p, f32::MAX, false).map(|(_, pr)| (pr.point - p).length()).unwrap_or(f32::INFINITY)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tube() -> (ColonModel, ContactWorld) {
        let m = ColonModel::straight_tube(200.0, 20.0);
        let w = ContactWorld::for_model(&m, 0.0, 0.0).unwrap();
        (m, w)
    }

    #[test]
    fn free_motion_is_unobstructed() {
        let (_, w) = tube();
        let s = w.sweep_sphere(Vec3::new(0.0, 0.0, 50.0), Vec3::new(0.0, 0.0, 10.0), 5.0);
        assert!(!s.hit);
        assert!((s.end - Vec3::new(0.0, 0.0, 60.0)).length() < 1e-5);
    }

    #[test]
    fn sphere_stops_at_the_wall() {
        let (_, w) = tube();
        let s = w.sweep_sphere(Vec3::new(0.0, 0.0, 50.0), Vec3::new(40.0, 0.0, 0.0), 5.0);
        assert!(s.hit);
        // 48-gon wall: the facet's middle is at 20·cos(π/48); the sphere's centre stops ≤ r − 5.
        assert!(s.end.x > 14.0 && s.end.x < 15.0, "{}", s.end);
        assert!(w.distance_to_wall(s.end) >= 5.0 - 1e-3);
    }

    #[test]
    fn oblique_motion_slides_and_friction_shortens_it() {
        let m = ColonModel::straight_tube(200.0, 20.0);
        let slide = |mu: f32| {
            let w = ContactWorld::for_model(&m, mu, 0.0).unwrap();
            w.sweep_sphere(Vec3::new(14.0, 0.0, 50.0), Vec3::new(10.0, 0.0, 10.0), 5.0).end
        };
        let free = slide(0.0);
        let rough = slide(0.5);
        assert!(free.z > 59.0, "frictionless slide keeps the tangential motion: {free}");
        assert!(rough.z < free.z - 3.0 && rough.z > 50.0, "friction shortens the slide: {rough} vs {free}");
    }

    #[test]
    fn analytic_bound_never_changes_a_contact_result() {
        use crate::config::ColonModelName;
        use rand::{Rng, SeedableRng};
        let m = Arc::new(ColonModel::builtin(ColonModelName::C1));
        let exact = ContactWorld::for_model(&m, 0.3, 0.0).unwrap();
        let fast = ContactWorld::for_model(&m, 0.3, 0.0).unwrap().with_analytic_bound(Arc::clone(&m));
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut touching = 0;
        for _ in 0..3000 {
            let s = rng.random_range(0.0..m.length());
            let theta = rng.random_range(0.0..std::f32::consts::TAU);
            let rho = m.radius.radius(s, theta) * rng.random_range(0.3f32..1.0);
            let p = m.frame_at(s).point_at(rho, theta);
            let r = rng.random_range(2.0..8.0);
            let t = exact.touches_exact(p, r);
            assert_eq!(fast.touches(p, r), t, "s {s} θ {theta} ρ {rho} r {r}");
            touching += t as u32;
        }
        assert!(touching > 100, "the sample should include contacts ({touching})");
    }

    #[test]
    fn analytic_bound_never_changes_a_sweep_or_a_body_count() {
        use crate::config::ColonModelName;
        use rand::{Rng, SeedableRng};
        let m = Arc::new(ColonModel::builtin(ColonModelName::C1));
        let exact = ContactWorld::for_model(&m, 0.3, 0.05).unwrap();
        let fast = ContactWorld::for_model(&m, 0.3, 0.05).unwrap().with_analytic_bound(Arc::clone(&m));
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let (mut hits, mut skipped) = (0, 0);
        for _ in 0..3000 {
            let s = rng.random_range(0.0..m.length());
            let theta = rng.random_range(0.0..std::f32::consts::TAU);
            let rho = m.radius.radius(s, theta) * rng.random_range(0.0f32..0.8);
            let p = m.frame_at(s).point_at(rho, theta);
            let r = 5.0;
            let d = Vec3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)) * rng.random_range(0.0f32..3.0);
            let a = exact.sweep_sphere_exact(p, d, r);
            let b = fast.sweep_sphere(p, d, r);
            assert_eq!(a, b, "s {s} θ {theta} ρ {rho} Δ {d}");
            hits += a.hit as u32;
            skipped += fast.clear_of_wall(p, r + d.length() + SKIN_MM, &Cell::new(s)) as u32;
            // A body along the centerline behind the point.
            let body: Vec<Vec3> = (1..=12).map(|k| m.frame_at((s - 8.0 * k as f32).max(0.0)).point_at(rho, theta)).collect();
            let want = body.iter().filter(|&&c| exact.touches_exact(c, r + 0.25)).count() as u32;
            assert_eq!(fast.count_touching(&body, r + 0.25), want);
        }
        assert!(hits > 20 && skipped > 300, "the sample should include hits ({hits}) and skipped sweeps ({skipped})");
    }

    /// The closed-form ball–triangle casts move the sphere as parry's GJK
    /// casts do, on C1, sweeps from the lumen into and along the wall (with
    /// friction and restitution): they hit the wall together (but for rare
    /// grazes, which end at the same point), the end points
    /// agree to 0.01 mm on most sweeps (GJK's normals are up to ≈ 0.05 off —
    /// see `ball_cast`'s tests — and a slide carries that into its end point),
    /// no sweep travels farther than its motion (plus the restitution
    /// bounce), and none ends inside the wall.
    #[test]
    fn closed_form_casts_sweep_as_parrys_gjk_casts() {
        use crate::config::ColonModelName;
        use rand::{Rng, SeedableRng};
        let m = ColonModel::builtin(ColonModelName::C1);
        let (mu, e) = (0.3, 0.05);
        let w = ContactWorld::for_model(&m, mu, e).unwrap();
        let gjk = w.queries_with(w.narrow_phase.query_dispatcher());
        let ours = w.queries();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let mut gaps = Vec::new();
        let (mut hits, mut grazes) = (0u32, 0u32);
        let n = 2000;
        for _ in 0..n {
            let s = rng.random_range(10.0..m.length() - 10.0);
            let theta = rng.random_range(0.0..std::f32::consts::TAU);
            let r = 5.0;
            // Start between the centerline and touching the wall.
            let rho = (m.radius.radius(s, theta) - r) * rng.random_range(0.8f32..1.0);
            let p = m.frame_at(s).point_at(rho, theta);
            let d = Vec3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)) * rng.random_range(0.5f32..3.0);
            let a = w.sweep_sphere_with(&ours, p, d, r);
            let b = w.sweep_sphere_with(&gjk, p, d, r);
            if a.hit != b.hit {
                // A graze, which GJK's tolerance may decide either way: the sweeps still end together.
                assert!((a.end - b.end).length() < 0.01, "s {s} θ {theta} ρ {rho} Δ {d}: {a:?} vs {b:?}");
                grazes += 1;
            } else if a.hit {
                gaps.push((a.end - b.end).length());
                hits += 1;
            }
            assert!((a.end - p).length() <= d.length() * (1.0 + e) + 1e-4, "s {s}: travelled {} for a motion of {}", (a.end - p).length(), d.length());
            let start_clear = w.distance_to_wall(p);
            assert!(w.distance_to_wall(a.end) >= (r - 1e-3).min(start_clear - 1e-3), "s {s}: ended {} from the wall", w.distance_to_wall(a.end));
        }
        gaps.sort_by(f32::total_cmp);
        let k = gaps.len();
        let (median, p90, p99) = (gaps[k / 2], gaps[k * 9 / 10], gaps[k * 99 / 100]);
        assert!(grazes <= n as u32 / 50, "{grazes} grazes decided differently");
        println!("{hits} hits of {n} ({grazes} grazes decided differently); end-point gap to GJK over the hits: median {median} mm, 90th percentile {p90}, 99th {p99}, max {}", gaps[k - 1]);
        assert!(hits > n as u32 / 10, "{hits} hits");
        assert!(median < 1e-3 && p90 < 0.01, "median {median}, 90th percentile {p90}");
    }

    #[test]
    fn touches_detects_wall_contact() {
        let (_, w) = tube();
        assert!(!w.touches(Vec3::new(0.0, 0.0, 50.0), 5.0));
        assert!(w.touches(Vec3::new(16.0, 0.0, 50.0), 5.0));
    }
}
