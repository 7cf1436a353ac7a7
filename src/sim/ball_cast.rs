//! The tip's shape cast against the wall, ball against triangle in closed
//! form.
//!
//! rapier's query pipeline finds the wall triangles a swept sphere may reach
//! (its BVH, best first) and asks a query dispatcher for each triangle's time
//! of impact. parry's default answers a ball against a triangle with GJK on
//! the Minkowski difference (an iterative search, ≈ 1–3 µs per triangle);
//! [`WallDispatcher`] answers it in closed form — the first time the ball's
//! centre comes within `r + d` of the triangle (`d` the cast's target
//! distance) is the earliest entry of the ray `c + t·v` into the triangle
//! dilated by `r + d`: its two face slabs, three edge cylinders and three
//! vertex spheres — and leaves every other query to parry's default. The hit
//! follows parry's conventions for support-map casts
//! (`cast_shapes_support_map_support_map`): a time of impact below `1e-4`
//! reports the contact at the start pose and no hit when the motion leaves
//! the contact; the normal points from the triangle to the ball.
//!
//! Same contacts, not the same bits: GJK stops at its tolerance, the closed
//! form is exact to rounding, so times of impact differ in the last digits
//! (tests bound the difference against parry's own cast).

use glam::Vec3;
use rapier3d::parry::math::{Pose, Real, Vector};
use rapier3d::parry::query::details::{ShapeCastOptions, cast_shapes_composite_shape_shape};
use rapier3d::parry::query::{
    ClosestPoints, Contact, DefaultQueryDispatcher, NonlinearRigidMotion, QueryDispatcher, ShapeCastHit, ShapeCastStatus,
    Unsupported,
};
use rapier3d::parry::shape::{Ball, Shape, Triangle};

/// Below this time of impact parry's support-map cast takes the contact at
/// the start pose instead of GJK's normal; so does [`cast_ball_triangle`].
const SMALL_TOI: Real = 1.0e-4;

/// parry's default query dispatcher with ball–triangle shape casts (also
/// those of a ball against a triangle mesh's triangles) in closed form
/// ([`cast_ball_triangle`]).
#[derive(Debug, Clone, Copy, Default)]
pub struct WallDispatcher;

impl QueryDispatcher for WallDispatcher {
    fn intersection_test(&self, pos12: &Pose, g1: &dyn Shape, g2: &dyn Shape) -> Result<rapier3d::parry::query::ShapeIntersection, Unsupported> {
        DefaultQueryDispatcher.intersection_test(pos12, g1, g2)
    }

    fn distance(&self, pos12: &Pose, g1: &dyn Shape, g2: &dyn Shape) -> Result<rapier3d::parry::query::ShapeDistance, Unsupported> {
        DefaultQueryDispatcher.distance(pos12, g1, g2)
    }

    fn contact(&self, pos12: &Pose, g1: &dyn Shape, g2: &dyn Shape, prediction: Real) -> Result<Option<Contact>, Unsupported> {
        DefaultQueryDispatcher.contact(pos12, g1, g2, prediction)
    }

    fn closest_points(&self, pos12: &Pose, g1: &dyn Shape, g2: &dyn Shape, max_dist: Real) -> Result<ClosestPoints, Unsupported> {
        DefaultQueryDispatcher.closest_points(pos12, g1, g2, max_dist)
    }

    fn cast_shapes(&self, pos12: &Pose, vel12: Vector, g1: &dyn Shape, g2: &dyn Shape, options: ShapeCastOptions) -> Result<Option<ShapeCastHit>, Unsupported> {
        if let Some(ball) = g2.as_ball() {
            if let Some(tri) = g1.as_triangle() {
                return Ok(cast_ball_triangle(pos12, vel12, tri, ball, options));
            }
            if let Some(mesh) = g1.as_trimesh() {
                // parry's traversal, with this dispatcher for the triangles.
                return Ok(cast_shapes_composite_shape_shape(self, pos12, vel12, mesh, g2, options));
            }
        }
        DefaultQueryDispatcher.cast_shapes(pos12, vel12, g1, g2, options)
    }

    fn cast_shapes_nonlinear(
        &self,
        motion1: &NonlinearRigidMotion,
        g1: &dyn Shape,
        motion2: &NonlinearRigidMotion,
        g2: &dyn Shape,
        start_time: Real,
        end_time: Real,
        stop_at_penetration: bool,
    ) -> Result<Option<ShapeCastHit>, Unsupported> {
        DefaultQueryDispatcher.cast_shapes_nonlinear(motion1, g1, motion2, g2, start_time, end_time, stop_at_penetration)
    }
}

/// Shape cast of `ball` (at `pos12` in the triangle's frame, moving by
/// `vel12` per unit time) against `tri`: the first `t ∈ [0, max_toi]` at
/// which the ball's surface is within `options.target_distance` of the
/// triangle. Hit conventions as parry's support-map cast (module docs).
pub fn cast_ball_triangle(pos12: &Pose, vel12: Vector, tri: &Triangle, ball: &Ball, options: ShapeCastOptions) -> Option<ShapeCastHit> {
    let c = pos12.translation;
    let (r, d) = (ball.radius, options.target_distance.max(0.0));
    let toi = first_entry(c, vel12, tri, r + d)?;
    if toi > options.max_time_of_impact {
        return None;
    }
    if (options.compute_impact_geometry_on_penetration || !options.stop_at_penetration) && toi < SMALL_TOI {
        // The contact at the start pose; no hit if the motion leaves it.
        let p = closest_point(tri, c);
        let n = contact_normal(tri, c, p, vel12);
        if !options.stop_at_penetration && n.dot(vel12) >= 0.0 {
            return None;
        }
        let dist = (c - p).length() - r;
        return Some(ShapeCastHit {
            time_of_impact: toi,
            normal1: n,
            normal2: pos12.rotation.inverse() * -n,
            witness1: p,
            witness2: pos12.inverse_transform_point(c - n * r),
            status: if dist < d { ShapeCastStatus::PenetratingOrWithinTargetDist } else { ShapeCastStatus::Converged },
            subshape1: 0,
            subshape2: 0,
        });
    }
    let ct = c + vel12 * toi;
    let p = closest_point(tri, ct);
    let n = contact_normal(tri, ct, p, vel12);
    Some(ShapeCastHit {
        time_of_impact: toi,
        normal1: n,
        normal2: pos12.rotation.inverse() * -n,
        witness1: p,
        witness2: pos12.inverse_transform_point(ct - n * r),
        status: ShapeCastStatus::Converged,
        subshape1: 0,
        subshape2: 0,
    })
}

/// Unit normal from the triangle's point `p` towards the ball centre `c`;
/// the face normal facing against the motion when `c` lies on the triangle.
fn contact_normal(tri: &Triangle, c: Vec3, p: Vec3, vel: Vec3) -> Vec3 {
    let n = (c - p).normalize_or_zero();
    if n != Vec3::ZERO {
        return n;
    }
    let f = (tri.b - tri.a).cross(tri.c - tri.a).normalize_or_zero();
    if f.dot(vel) > 0.0 { -f } else { f }
}

/// The earliest `t ≥ 0` at which `c + t·v` is within `radius` of `tri`
/// (`0` if it starts there), or `None` if the ray never comes that close.
fn first_entry(c: Vec3, v: Vec3, tri: &Triangle, radius: f32) -> Option<f32> {
    let p0 = closest_point(tri, c);
    if (c - p0).length_squared() <= radius * radius {
        return Some(0.0);
    }
    let mut best: Option<f32> = None;
    let mut take = |t: Option<f32>| {
        if let Some(t) = t.filter(|t| *t >= 0.0) {
            best = Some(best.map_or(t, |b| b.min(t)));
        }
    };
    take(face_entry(c, v, tri, radius));
    for (a, b) in [(tri.a, tri.b), (tri.b, tri.c), (tri.c, tri.a)] {
        take(edge_entry(c, v, a, b, radius));
        take(sphere_entry(c, v, a, radius));
    }
    best
}

/// Entry of the ray into the face slab `|n·(x − a)| ≤ radius` at a point
/// whose projection lies inside the triangle.
fn face_entry(c: Vec3, v: Vec3, tri: &Triangle, radius: f32) -> Option<f32> {
    let n = (tri.b - tri.a).cross(tri.c - tri.a).normalize_or_zero();
    if n == Vec3::ZERO {
        return None; // degenerate: its edges and vertices cover it
    }
    let sd = n.dot(c - tri.a);
    let side = if sd >= 0.0 { 1.0 } else { -1.0 };
    let approach = -side * n.dot(v);
    if approach <= 0.0 {
        return None;
    }
    let t = (sd.abs() - radius) / approach;
    let x = c + v * t - n * (n.dot(c + v * t - tri.a));
    inside_triangle(tri, n, x).then_some(t)
}

/// Whether `x` (in the triangle's plane) lies inside the triangle of normal `n`.
fn inside_triangle(tri: &Triangle, n: Vec3, x: Vec3) -> bool {
    let e = |a: Vec3, b: Vec3| (b - a).cross(x - a).dot(n) >= 0.0;
    e(tri.a, tri.b) && e(tri.b, tri.c) && e(tri.c, tri.a)
}

/// Entry of the ray into the cylinder of `radius` around segment `a b`, at
/// a point whose foot lies between `a` and `b`.
fn edge_entry(c: Vec3, v: Vec3, a: Vec3, b: Vec3, radius: f32) -> Option<f32> {
    let e = b - a;
    let ee = e.dot(e);
    if ee <= 0.0 {
        return None;
    }
    // Components perpendicular to the edge.
    let m = c - a;
    let vp = v - e * (v.dot(e) / ee);
    let mp = m - e * (m.dot(e) / ee);
    let t = first_root(mp, vp, radius)?;
    let u = (m + v * t).dot(e) / ee;
    (0.0..=1.0).contains(&u).then_some(t)
}

/// Entry of the ray into the sphere of `radius` around `p`.
fn sphere_entry(c: Vec3, v: Vec3, p: Vec3, radius: f32) -> Option<f32> {
    first_root(c - p, v, radius)
}

/// The smaller root `t` of `|m + t·v| = radius` (where the ray from offset
/// `m` enters the sphere of `radius` around the origin); `None` if `v = 0`
/// or the ray misses it.
fn first_root(m: Vec3, v: Vec3, radius: f32) -> Option<f32> {
    let qa = v.dot(v);
    if qa <= 0.0 {
        return None;
    }
    let qb = m.dot(v);
    let qc = m.dot(m) - radius * radius;
    let disc = qb * qb - qa * qc;
    if disc < 0.0 {
        return None;
    }
    Some((-qb - disc.sqrt()) / qa)
}

/// The point of `tri` closest to `p` (Ericson, *Real-Time Collision
/// Detection*, 5.1.5).
pub fn closest_point(tri: &Triangle, p: Vec3) -> Vec3 {
    let (a, b, c) = (tri.a, tri.b, tri.c);
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(ap), ac.dot(ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return a;
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(bp), ac.dot(bp));
    if d3 >= 0.0 && d4 <= d3 {
        return b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return a + ab * (d1 / (d1 - d3));
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(cp), ac.dot(cp));
    if d6 >= 0.0 && d5 <= d6 {
        return c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return a + ac * (d2 / (d2 - d6));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
    }
    let denom = 1.0 / (va + vb + vc);
    a + ab * (vb * denom) + ac * (vc * denom)
}

#[cfg(test)]
mod tests {
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rapier3d::parry::query::details::cast_shapes_support_map_support_map;

    use super::*;

    fn options(d: f32) -> ShapeCastOptions {
        ShapeCastOptions { max_time_of_impact: 1.0, target_distance: d, stop_at_penetration: false, compute_impact_geometry_on_penetration: true }
    }

    fn v3(rng: &mut ChaCha8Rng, s: f32) -> Vec3 {
        Vec3::new(rng.random_range(-s..s), rng.random_range(-s..s), rng.random_range(-s..s))
    }

    /// A ball dropped straight onto a face, an edge and a vertex: the
    /// times of impact by hand.
    #[test]
    fn hand_computed_impacts_on_face_edge_and_vertex() {
        let tri = Triangle::new(Vec3::new(0.0, 0.0, 0.0), Vec3::new(4.0, 0.0, 0.0), Vec3::new(0.0, 4.0, 0.0));
        let ball = Ball::new(1.0);
        // Face: centre at z = 3 moving −z by 4: touches at z = 1 + 0.05 → t = (3 − 1.05) / 4.
        let h = cast_ball_triangle(&Pose::from_translation(Vec3::new(1.0, 1.0, 3.0)), Vec3::new(0.0, 0.0, -4.0), &tri, &ball, options(0.05)).unwrap();
        assert!((h.time_of_impact - 1.95 / 4.0).abs() < 1e-6, "{h:?}");
        assert!((h.normal1 - Vec3::Z).length() < 1e-6);
        assert!((h.witness1 - Vec3::new(1.0, 1.0, 0.0)).length() < 1e-5);
        // Edge y = 0 from below (y = −3, z = 0) moving +y by 4: touches at y = −1 → t = 0.5.
        let h = cast_ball_triangle(&Pose::from_translation(Vec3::new(2.0, -3.0, 0.0)), Vec3::new(0.0, 4.0, 0.0), &tri, &ball, options(0.0)).unwrap();
        assert!((h.time_of_impact - 0.5).abs() < 1e-6, "{h:?}");
        assert!((h.normal1 + Vec3::Y).length() < 1e-6);
        // Vertex a from (−3, −3, 0) along (1, 1, 0): distance 3√2 − 1 at a speed 3√2.
        let v = Vec3::new(3.0, 3.0, 0.0);
        let h = cast_ball_triangle(&Pose::from_translation(Vec3::new(-3.0, -3.0, 0.0)), v, &tri, &ball, options(0.0)).unwrap();
        let want = (3.0 * 2f32.sqrt() - 1.0) / v.length();
        assert!((h.time_of_impact - want).abs() < 1e-6, "{} vs {want}", h.time_of_impact);
        // Missing beside it, stopping short of it, and moving away from a contact.
        assert!(cast_ball_triangle(&Pose::from_translation(Vec3::new(9.0, 9.0, 3.0)), Vec3::new(0.0, 0.0, -9.0), &tri, &ball, options(0.0)).is_none());
        assert!(cast_ball_triangle(&Pose::from_translation(Vec3::new(1.0, 1.0, 3.0)), Vec3::new(0.0, 0.0, -1.0), &tri, &ball, options(0.0)).is_none());
        assert!(cast_ball_triangle(&Pose::from_translation(Vec3::new(1.0, 1.0, 1.02)), Vec3::new(0.3, 0.0, 0.5), &tri, &ball, options(0.05)).is_none());
        // Within the target distance and moving in: a hit at t = 0 with the contact normal.
        let h = cast_ball_triangle(&Pose::from_translation(Vec3::new(1.0, 1.0, 1.02)), Vec3::new(0.3, 0.0, -0.5), &tri, &ball, options(0.05)).unwrap();
        assert_eq!(h.time_of_impact, 0.0);
        assert_eq!(h.status, ShapeCastStatus::PenetratingOrWithinTargetDist);
        assert!((h.normal1 - Vec3::Z).length() < 1e-6);
    }

    #[test]
    fn closest_point_is_nearer_than_any_point_of_the_triangle() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..2000 {
            let tri = Triangle::new(v3(&mut rng, 5.0), v3(&mut rng, 5.0), v3(&mut rng, 5.0));
            let p = v3(&mut rng, 8.0);
            let q = closest_point(&tri, p);
            let d = (p - q).length();
            for _ in 0..50 {
                let (u, w) = (rng.random_range(0.0..1.0f32), rng.random_range(0.0..1.0f32));
                let (u, w) = if u + w > 1.0 { (1.0 - u, 1.0 - w) } else { (u, w) };
                let x = tri.a + (tri.b - tri.a) * u + (tri.c - tri.a) * w;
                assert!((p - x).length() >= d - 1e-4, "{p} {x} {q}");
            }
        }
    }

    /// On random balls, triangles and motions: at the reported time of
    /// impact the ball is exactly at the target distance and nowhere before
    /// it (sampled), its normal points from the closest point to the centre;
    /// and parry's GJK cast agrees — the same hits, times of impact within
    /// 0.01 mm of travel, normals within 0.05 (GJK stops within its
    /// tolerance, ≈ 1e-4 mm early) — except casts that graze the dilated
    /// triangle, which either may decide either way (counted).
    #[test]
    fn casts_are_exact_and_agree_with_parrys_gjk_cast() {
        let mut rng = ChaCha8Rng::seed_from_u64(17);
        let (mut hits, mut grazes) = (0, 0);
        let n = 20_000;
        for k in 0..n {
            let tri = Triangle::new(v3(&mut rng, 3.0), v3(&mut rng, 3.0), v3(&mut rng, 3.0));
            let ball = Ball::new(rng.random_range(0.5..5.0));
            let c = v3(&mut rng, 8.0);
            let vel = v3(&mut rng, 8.0);
            let d = if k % 2 == 0 { 0.05 } else { 0.0 };
            let pos = Pose::from_translation(c);
            let ours = cast_ball_triangle(&pos, vel, &tri, &ball, options(d));
            let theirs = cast_shapes_support_map_support_map(&pos, vel, &tri, &ball, options(d));
            let gap = |t: f32| (closest_point(&tri, c + vel * t) - (c + vel * t)).length() - ball.radius - d;
            let speed = vel.length();
            // How near the whole motion passes to the decision boundary, in mm.
            let nearest = (0..=400).map(|i| gap(i as f32 / 400.0)).fold(f32::MAX, f32::min);
            let graze = nearest.abs() < 0.02 * speed.max(1.0);
            if let Some(a) = &ours {
                let t = a.time_of_impact;
                if t > 0.0 {
                    assert!(gap(t).abs() < 1e-4 * (1.0 + c.length()), "cast {k}: gap {} at t {t}", gap(t));
                    for i in 0..50 {
                        let before = t * i as f32 / 50.0;
                        assert!(gap(before) > -1e-4, "cast {k}: gap {} at {before} before the impact at {t}", gap(before));
                    }
                    let ct = c + vel * t;
                    let p = closest_point(&tri, ct);
                    assert!((a.normal1 - (ct - p).normalize()).length() < 1e-3, "cast {k}");
                } else {
                    assert!(gap(0.0) <= 1e-5 && a.normal1.dot(vel) < 0.0, "cast {k}: {a:?}");
                }
            } else if nearest < -1e-3 {
                // No hit although the motion reaches the boundary: only when it starts inside, moving away.
                let p = closest_point(&tri, c);
                assert!(gap(0.0) <= 1e-5 && (c - p).dot(vel) >= 0.0, "cast {k}: missed a contact (nearest gap {nearest})");
            }
            match (&ours, &theirs) {
                (Some(a), Some(b)) => {
                    hits += 1;
                    let dt = (a.time_of_impact - b.time_of_impact).abs() * speed;
                    // At a start inside the target distance parry's normal comes from EPA, looser still.
                    let normal_tol = if b.time_of_impact < SMALL_TOI { 0.15 } else { 0.05 };
                    if dt > 0.01 || (a.normal1 - b.normal1).length() > normal_tol {
                        assert!(graze, "cast {k}: ours {a:?} parry {b:?}");
                        grazes += 1;
                    }
                }
                (None, None) => {}
                _ => {
                    assert!(graze, "cast {k}: ours {ours:?} parry {theirs:?} (nearest gap {nearest})");
                    grazes += 1;
                }
            }
        }
        assert!(hits > n / 10, "{hits} hits");
        assert!(grazes < n / 100, "{grazes} grazing casts of {n}");
    }
}
