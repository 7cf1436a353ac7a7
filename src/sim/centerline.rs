//! The colon's centerline: a centripetal Catmull–Rom spline through control
//! points, resampled uniformly in arc length, with rotation-minimising frames.
//!
//! Every metric of the paper that needs the anatomy goes through here: the arc
//! length `L_c` (S_nav), the centerline projection `p̂_i` of a tip position
//! (D_geo) and the local frame in which the wall radius `r(s, θ)` is defined.

use glam::Vec3;

/// A point of the centerline with its rotation-minimising (parallel-transport) frame.
///
/// `tangent`, `normal` and `binormal` form a right-handed orthonormal basis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame {
    /// Arc length from the start of the centerline, mm.
    pub s: f32,
    /// Position on the centerline, mm.
    pub pos: Vec3,
    /// Unit tangent (direction of increasing `s`).
    pub tangent: Vec3,
    /// Unit normal; the angle `θ = 0` of the cross-section points along it.
    pub normal: Vec3,
    /// Unit binormal `tangent × normal`; `θ = π/2` points along it.
    pub binormal: Vec3,
}

impl Frame {
    /// The point at polar coordinates `(rho, theta)` (mm, rad) in this cross-section.
    pub fn point_at(&self, rho: f32, theta: f32) -> Vec3 {
        self.pos + rho * (theta.cos() * self.normal + theta.sin() * self.binormal)
    }
}

/// Where a point lies relative to the centerline.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Projection {
    /// Arc length of the closest centerline point, mm, in `[0, L_c]`.
    pub s: f32,
    /// The closest centerline point `p̂`, mm.
    pub closest: Vec3,
    /// Distance `‖p − p̂‖`, mm.
    pub distance: f32,
    /// Polar angle of `p − p̂` in the local frame, rad, in `(-π, π]`.
    pub theta: f32,
}

/// An arc-length parametrised centerline.
#[derive(Debug, Clone)]
pub struct Centerline {
    frames: Vec<Frame>,
    ds: f32,
    length: f32,
    /// The polyline's segments `i → i+1` as structure-of-arrays (built with
    /// the frames, never changed), so that the closest-point search's
    /// per-segment arithmetic runs several segments per instruction.
    segments: Segments,
}

/// Segment `i` of the station polyline: its start `a = pos_i`, its vector
/// `ab = pos_{i+1} − pos_i` and `max(|ab|², 1e-12)`, one array per component.
#[derive(Debug, Clone, Default)]
struct Segments {
    a: [Vec<f32>; 3],
    ab: [Vec<f32>; 3],
    len2: Vec<f32>,
}

impl Segments {
    fn of(frames: &[Frame]) -> Self {
        let mut s = Self::default();
        for w in frames.windows(2) {
            let (a, b) = (w[0].pos, w[1].pos);
            let ab = b - a;
            for (k, (va, vab)) in [(a.x, ab.x), (a.y, ab.y), (a.z, ab.z)].into_iter().enumerate() {
                s.a[k].push(va);
                s.ab[k].push(vab);
            }
            s.len2.push(ab.length_squared().max(1e-12));
        }
        s
    }

    /// Squared distance from `p` to the closest point of segment `i`, and its
    /// parameter `t ∈ [0, 1]`: the operations of `Vec3` (`(p − a)·ab / |ab|²`
    /// clamped, then `|a + ab·t − p|²`, each dot product summed x, y, z in
    /// order; no FMA) on the stored components, so bitwise the same values.
    #[inline(always)]
    fn distance2(&self, i: usize, p: Vec3) -> (f32, f32) {
        let (ax, ay, az) = (self.a[0][i], self.a[1][i], self.a[2][i]);
        let (bx, by, bz) = (self.ab[0][i], self.ab[1][i], self.ab[2][i]);
        let t = (((p.x - ax) * bx + (p.y - ay) * by + (p.z - az) * bz) / self.len2[i]).clamp(0.0, 1.0);
        let (cx, cy, cz) = (ax + bx * t - p.x, ay + by * t - p.y, az + bz * t - p.z);
        (cx * cx + cy * cy + cz * cz, t)
    }
}

/// The centripetal Catmull–Rom segment between `p1` and `p2` at `t ∈ [0, 1]`
/// (Barry–Goldman pyramidal form, α = 0.5).
fn catmull_rom(p0: Vec3, p1: Vec3, p2: Vec3, p3: Vec3, t: f32) -> Vec3 {
    let knot = |a: Vec3, b: Vec3| (b - a).length().sqrt().max(1e-4);
    let t0 = 0.0;
    let t1 = t0 + knot(p0, p1);
    let t2 = t1 + knot(p1, p2);
    let t3 = t2 + knot(p2, p3);
    let t = t1 + (t2 - t1) * t;
    let a1 = p0 * ((t1 - t) / (t1 - t0)) + p1 * ((t - t0) / (t1 - t0));
    let a2 = p1 * ((t2 - t) / (t2 - t1)) + p2 * ((t - t1) / (t2 - t1));
    let a3 = p2 * ((t3 - t) / (t3 - t2)) + p3 * ((t - t2) / (t3 - t2));
    let b1 = a1 * ((t2 - t) / (t2 - t0)) + a2 * ((t - t0) / (t2 - t0));
    let b2 = a2 * ((t3 - t) / (t3 - t1)) + a3 * ((t - t1) / (t3 - t1));
    b1 * ((t2 - t) / (t2 - t1)) + b2 * ((t - t1) / (t2 - t1))
}

/// Evaluates the spline through `points` at global parameter `u ∈ [0, n-1]`;
/// the end segments use mirrored phantom points so the curve passes through
/// the first and last control points.
pub fn spline_point(points: &[Vec3], u: f32) -> Vec3 {
    let n = points.len();
    let seg = (u.floor() as usize).min(n - 2);
    let t = u - seg as f32;
    let get = |i: isize| -> Vec3 {
        if i < 0 {
            2.0 * points[0] - points[1]
        } else if i as usize >= n {
            2.0 * points[n - 1] - points[n - 2]
        } else {
            points[i as usize]
        }
    };
    let i = seg as isize;
    catmull_rom(get(i - 1), get(i), get(i + 1), get(i + 2), t)
}

/// Arc length of the spline through `points`, by composite Gauss–Legendre
/// quadrature of `‖dC/du‖` (central differences), `per_segment` panels per segment.
///
/// Independent of [`Centerline`]'s resampling; used to check it.
pub fn spline_arc_length(points: &[Vec3], per_segment: usize) -> f64 {
    // 5-point Gauss–Legendre nodes and weights on [-1, 1].
    const X: [f64; 5] = [0.0, -0.538_469_310_105_683, 0.538_469_310_105_683, -0.906_179_845_938_664, 0.906_179_845_938_664];
    const W: [f64; 5] = [0.568_888_888_888_889, 0.478_628_670_499_366, 0.478_628_670_499_366, 0.236_926_885_056_189, 0.236_926_885_056_189];
    let speed = |u: f64| -> f64 {
        let h = 1e-3;
        let u0 = (u - h).max(0.0);
        let u1 = (u + h).min((points.len() - 1) as f64);
        let a = spline_point(points, u0 as f32).as_dvec3();
        let b = spline_point(points, u1 as f32).as_dvec3();
        (b - a).length() / (u1 - u0)
    };
    let panels = (points.len() - 1) * per_segment;
    let h = (points.len() - 1) as f64 / panels as f64;
    let mut total = 0.0;
    for p in 0..panels {
        let mid = (p as f64 + 0.5) * h;
        for k in 0..5 {
            total += W[k] * speed(mid + X[k] * h * 0.5) * h * 0.5;
        }
    }
    total
}

impl Centerline {
    /// Builds the centerline through `points` (at least 2, no two consecutive
    /// equal), sampled every `ds` mm of arc length.
    ///
    /// 1. the spline is sampled densely in its parameter (64 sub-steps per segment)
    ///    and the cumulative chord length is tabulated;
    /// 2. uniform arc-length stations `s_i = i·ds` are located by inverting the
    ///    table and refined on the spline;
    /// 3. frames are propagated by parallel transport (rotation-minimising),
    ///    starting from an initial normal perpendicular to the first tangent.
    pub fn from_control_points(points: &[Vec3], ds: f32) -> Self {
        assert!(points.len() >= 2, "a centerline needs at least two control points");
        assert!(ds > 0.0, "ds must be positive");
        // 1. dense table u -> cumulative length.
        let sub = 256usize;
        let nu = (points.len() - 1) * sub;
        let mut us = Vec::with_capacity(nu + 1);
        let mut cum = Vec::with_capacity(nu + 1);
        let mut prev = spline_point(points, 0.0);
        let mut acc = 0.0f64;
        for k in 0..=nu {
            let u = k as f32 / sub as f32;
            let p = spline_point(points, u);
            acc += (p - prev).length() as f64;
            prev = p;
            us.push(u);
            cum.push(acc);
        }
        let length = acc as f32;
        // 2. uniform stations.
        let n = (length / ds).ceil().max(1.0) as usize;
        let ds = length / n as f32;
        let mut pos = Vec::with_capacity(n + 1);
        let mut j = 0usize;
        for i in 0..=n {
            let target = (i as f64 * ds as f64).min(acc);
            while j + 1 < cum.len() && cum[j + 1] < target {
                j += 1;
            }
            let j1 = (j + 1).min(cum.len() - 1);
            let span = cum[j1] - cum[j];
            let f = if span > 0.0 { ((target - cum[j]) / span) as f32 } else { 0.0 };
            let u = us[j] + (us[j1] - us[j]) * f;
            pos.push(spline_point(points, u));
        }
        // 3. tangents by central differences, frames by parallel transport.
        let tangent = |i: usize| -> Vec3 {
            let a = pos[i.saturating_sub(1)];
            let b = pos[(i + 1).min(n)];
            (b - a).normalize()
        };
        let t0 = tangent(0);
        let helper = if t0.x.abs() < 0.9 { Vec3::X } else { Vec3::Y };
        let mut normal = (helper - t0 * t0.dot(helper)).normalize();
        let mut frames = Vec::with_capacity(n + 1);
        let mut prev_t = t0;
        for (i, &p) in pos.iter().enumerate() {
            let t = tangent(i);
            // Rotate the normal by the rotation taking prev_t to t.
            let axis = prev_t.cross(t);
            let sin = axis.length();
            if sin > 1e-7 {
                let angle = sin.atan2(prev_t.dot(t));
                normal = glam::Quat::from_axis_angle(axis / sin, angle) * normal;
            }
            normal = (normal - t * t.dot(normal)).normalize();
            let binormal = t.cross(normal);
            frames.push(Frame { s: i as f32 * ds, pos: p, tangent: t, normal, binormal });
            prev_t = t;
        }
        frames.last_mut().expect("at least one frame").s = length;
        let segments = Segments::of(&frames);
        Self { frames, ds, length, segments }
    }

    /// Arc length `L_c` of the centerline, mm.
    pub fn length(&self) -> f32 {
        self.length
    }

    /// Spacing of the stored stations, mm.
    pub fn station_spacing(&self) -> f32 {
        self.ds
    }

    /// The stored stations, every [`Self::station_spacing`] mm from 0 to `L_c`.
    pub fn frames(&self) -> &[Frame] {
        &self.frames
    }

    /// The frame at arc length `s` (clamped to `[0, L_c]`), linearly
    /// interpolated between stations and re-orthonormalised.
    pub fn frame_at(&self, s: f32) -> Frame {
        let s = s.clamp(0.0, self.length);
        let x = s / self.ds;
        let i = (x.floor() as usize).min(self.frames.len() - 2);
        let f = (x - i as f32).clamp(0.0, 1.0);
        let a = &self.frames[i];
        let b = &self.frames[i + 1];
        let tangent = a.tangent.lerp(b.tangent, f).normalize();
        let n = a.normal.lerp(b.normal, f);
        let normal = (n - tangent * tangent.dot(n)).normalize();
        Frame { s, pos: a.pos.lerp(b.pos, f), tangent, normal, binormal: tangent.cross(normal) }
    }

    /// Closest point of the centerline polyline to `p` over all stations.
    pub fn project(&self, p: Vec3) -> Projection {
        self.project_in(p, 0, self.frames.len() - 1)
    }

    /// Closest point of the centerline to `p`, searching only arc lengths within
    /// `window` mm of `s_hint` (cheap tracking of a point that moves slowly).
    pub fn project_near(&self, p: Vec3, s_hint: f32, window: f32) -> Projection {
        let lo = ((s_hint - window) / self.ds).floor().max(0.0) as usize;
        let hi = (((s_hint + window) / self.ds).ceil() as usize).min(self.frames.len() - 1);
        self.project_in(p, lo.min(hi.saturating_sub(1)), hi.max(1))
    }

    /// The closest point over segments `lo..hi`: the first segment of the
    /// smallest squared distance (NaN distances never win). The distances of
    /// a block of segments are computed first (a loop without branches, so
    /// it vectorises), then scanned in order.
    fn project_in(&self, p: Vec3, lo: usize, hi: usize) -> Projection {
        const BLOCK: usize = 64;
        let mut best = (f32::INFINITY, 0usize, 0.0f32);
        let mut d2 = [0f32; BLOCK];
        let mut start = lo;
        while start < hi {
            let n = (hi - start).min(BLOCK);
            for (j, d) in d2[..n].iter_mut().enumerate() {
                *d = self.segments.distance2(start + j, p).0;
            }
            for (j, &d) in d2[..n].iter().enumerate() {
                if d < best.0 {
                    best = (d, start + j, 0.0);
                }
            }
            start += n;
        }
        if best.0 < f32::INFINITY {
            best.2 = self.segments.distance2(best.1, p).1;
        }
        let (_, i, t) = best;
        let s = (self.frames[i].s + t * (self.frames[i + 1].s - self.frames[i].s)).clamp(0.0, self.length);
        let frame = self.frame_at(s);
        let d = p - frame.pos;
        let dn = d - frame.tangent * frame.tangent.dot(d);
        let theta = dn.dot(frame.binormal).atan2(dn.dot(frame.normal));
        Projection { s, closest: frame.pos, distance: d.length(), theta }
    }

    /// Smallest radius of curvature along the centerline, mm (from the turning
    /// angle of the tangent between stations); `f32::INFINITY` for a straight line.
    pub fn min_curvature_radius(&self) -> f32 {
        let mut best = f32::INFINITY;
        let step = ((4.0 / self.ds).round() as usize).max(1);
        for w in (0..self.frames.len().saturating_sub(step)).step_by(1) {
            let a = self.frames[w].tangent;
            let b = self.frames[w + step].tangent;
            let angle = a.dot(b).clamp(-1.0, 1.0).acos();
            if angle > 1e-6 {
                best = best.min(step as f32 * self.ds / angle);
            }
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_line_has_exact_length_and_constant_frame() {
        let c = Centerline::from_control_points(&[Vec3::ZERO, Vec3::new(0.0, 0.0, 100.0)], 0.5);
        assert!((c.length() - 100.0).abs() < 1e-3, "{}", c.length());
        for f in c.frames() {
            assert!((f.tangent - Vec3::Z).length() < 1e-5);
            assert!(f.normal.dot(f.tangent).abs() < 1e-5);
        }
        let pr = c.project(Vec3::new(3.0, 4.0, 40.0));
        assert!((pr.s - 40.0).abs() < 1e-3);
        assert!((pr.distance - 5.0).abs() < 1e-4);
    }

    #[test]
    fn length_matches_numeric_arc_length_of_spline() {
        let pts = [
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(30.0, 10.0, 60.0),
            Vec3::new(-20.0, 40.0, 130.0),
            Vec3::new(10.0, 10.0, 200.0),
            Vec3::new(80.0, -30.0, 230.0),
        ];
        let c = Centerline::from_control_points(&pts, 0.5);
        let reference = spline_arc_length(&pts, 64);
        let rel = ((c.length() as f64 - reference) / reference).abs();
        assert!(rel < 1e-4, "centerline {} vs quadrature {reference} (rel {rel})", c.length());
    }

    #[test]
    fn frames_are_orthonormal_and_rotation_minimising() {
        let pts = [Vec3::ZERO, Vec3::new(50.0, 0.0, 50.0), Vec3::new(50.0, 50.0, 100.0), Vec3::new(0.0, 60.0, 160.0)];
        let c = Centerline::from_control_points(&pts, 0.5);
        for w in c.frames().windows(2) {
            let (a, b) = (&w[0], &w[1]);
            assert!((a.tangent.length() - 1.0).abs() < 1e-4);
            assert!(a.tangent.dot(a.normal).abs() < 1e-4);
            assert!((a.tangent.cross(a.normal) - a.binormal).length() < 1e-4);
            // Parallel transport: the normal has no component of twist about the tangent.
            let twist = b.normal.dot(a.binormal) - b.tangent.dot(a.binormal) * b.tangent.dot(a.normal);
            assert!(twist.abs() < 1e-2, "twist {twist}");
        }
    }

    #[test]
    fn projection_with_hint_agrees_with_global_search() {
        let pts = [Vec3::ZERO, Vec3::new(40.0, 0.0, 60.0), Vec3::new(0.0, 0.0, 120.0)];
        let c = Centerline::from_control_points(&pts, 0.5);
        let f = c.frame_at(70.0);
        let p = f.point_at(8.0, 1.0);
        let a = c.project(p);
        let b = c.project_near(p, 65.0, 20.0);
        assert!((a.s - 70.0).abs() < 0.1, "{}", a.s);
        assert!((a.s - b.s).abs() < 1e-4);
        assert!((a.theta - 1.0).abs() < 1e-2, "{}", a.theta);
    }

    /// The search before the structure-of-arrays segments: `Vec3`
    /// arithmetic over the frames, one segment at a time.
    fn reference_closest(c: &Centerline, p: Vec3, lo: usize, hi: usize) -> (f32, usize, f32) {
        let mut best = (f32::INFINITY, 0usize, 0.0f32);
        for i in lo..hi {
            let a = c.frames[i].pos;
            let b = c.frames[i + 1].pos;
            let ab = b - a;
            let t = ((p - a).dot(ab) / ab.length_squared().max(1e-12)).clamp(0.0, 1.0);
            let d2 = (a + ab * t - p).length_squared();
            if d2 < best.0 {
                best = (d2, i, t);
            }
        }
        best
    }

    #[test]
    fn closest_point_search_is_bitwise_the_vec3_search() {
        let pts = [Vec3::ZERO, Vec3::new(50.0, 0.0, 50.0), Vec3::new(50.0, 50.0, 100.0), Vec3::new(0.0, 60.0, 160.0), Vec3::new(-30.0, 20.0, 260.0)];
        let c = Centerline::from_control_points(&pts, 0.5);
        let n = c.frames.len();
        let mut next = crate::test_rng::unit_floats(0x9e37_79b9_7f4a_7c15u64);
        for k in 0..5_000 {
            // Points near the curve, far from it, and exactly on stations.
            let f = c.frame_at(next() * c.length());
            let p = match k % 3 {
                0 => f.point_at(40.0 * next(), 6.3 * next()),
                1 => Vec3::new(400.0 * next() - 200.0, 400.0 * next() - 200.0, 400.0 * next() - 100.0),
                _ => c.frames[(next() * (n - 1) as f32) as usize].pos,
            };
            let (lo, hi) = if k % 2 == 0 { (0, n - 1) } else {
                let lo = (next() * (n - 2) as f32) as usize;
                (lo, (lo + 1 + (next() * 300.0) as usize).min(n - 1))
            };
            let (d2, i, t) = reference_closest(&c, p, lo, hi);
            let pr = c.project_in(p, lo, hi);
            let s = (c.frames[i].s + t * (c.frames[i + 1].s - c.frames[i].s)).clamp(0.0, c.length);
            assert_eq!(pr.s.to_bits(), s.to_bits(), "point {p:?} segments {lo}..{hi}: best {i} (d² {d2})");
            assert_eq!((pr.distance.to_bits(), pr.closest.to_array().map(f32::to_bits)), {
                let fr = c.frame_at(s);
                ((p - fr.pos).length().to_bits(), fr.pos.to_array().map(f32::to_bits))
            });
        }
        // The block boundary (64 segments) and empty windows.
        for (lo, hi) in [(0, 64), (0, 65), (63, 129), (10, 10)] {
            let p = c.frames[hi.max(1) - 1].pos + Vec3::new(0.3, -0.2, 0.1);
            let (_, i, t) = reference_closest(&c, p, lo, hi);
            let s = (c.frames[i].s + t * (c.frames[i + 1].s - c.frames[i].s)).clamp(0.0, c.length);
            assert_eq!(c.project_in(p, lo, hi).s.to_bits(), s.to_bits(), "{lo}..{hi}");
        }
    }
}
