//! The follow-the-leader (FTL) continuum robot.
//!
//! Only the tip is actuated (paper, "Action Space"): the action
//! `a = (pitch, yaw, axial) ∈ [-1, 1]³` turns the tip's heading at a bounded
//! rate and moves it along that heading. The body is a chain of segments that
//! follow the tip's past path: segment `k` sits on the recorded tip trajectory
//! at arc length `k·spacing` behind the tip. So the body never sweeps sideways;
//! it only touches the wall where the tip's path came close to it.
//!
//! Optional command filter (extension, off by default): with
//! `robot.command_filter = [α_p, α_y, α_z]` (each in [0, 1)) the robot
//! executes the first-order low-pass command `c_t = α ⊙ c_{t−1} + (1 − α) ⊙ a_t`
//! instead of `a_t` (`c` = `a` at the first step of an episode), i.e. an
//! actuator with time constant `τ_k = Δt·α_k/(1 − α_k)`; see
//! [`FtlRobot::filter_command`]. All α = 0 (default) is the paper's robot,
//! bitwise.
//!
//! Tip frame (the camera frame): local +Z is the heading (view direction),
//! +X is image-right, +Y is image-down. A positive yaw action turns the view
//! toward +X, a positive pitch action toward +Y.

use glam::{Quat, Vec3};
use serde::{Deserialize, Serialize};

use crate::config::RobotConfig;
use crate::sim::colon::ColonModel;
use crate::sim::world::ContactWorld;

/// Contact margin: a sphere closer than this to the wall counts as touching, mm.
pub const CONTACT_MARGIN_MM: f32 = 0.25;
/// Largest number of stored trail points (bounds memory on endless episodes).
const MAX_TRAIL_POINTS: usize = 1 << 20;

/// What one control step did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotStep {
    /// The tip touched the wall during this step.
    pub tip_contact: bool,
    /// Number of body segments touching the wall after this step.
    pub body_contacts: u32,
    /// Signed distance the tip moved along its path this step, mm
    /// (negative when retracting).
    pub advanced_mm: f32,
    /// The commanded axial motion was (partly) blocked by the wall.
    pub blocked: bool,
}

/// The robot's dynamic state, enough to continue bitwise after a restore
/// (the body is derived from the trail).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RobotState {
    /// Tip rotation (tip-to-world).
    pub rotation: Quat,
    /// Recorded tip path, oldest first; the last point is the tip, mm.
    pub trail: Vec<Vec3>,
    /// Trail points that lie before the colon entry (the body's straight
    /// extrapolation at the start): retraction never pulls the tip onto them.
    #[serde(default)]
    pub outside: usize,
    /// The executed (filtered) command `c_{t−1}` of the last step while
    /// `robot.command_filter` is on; `None` before the first step and always
    /// with the filter off (then left out of the serialised state).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub command: Option<[f32; 3]>,
}

/// The FTL robot's state: the tip pose and the path it has traced.
#[derive(Debug, Clone)]
pub struct FtlRobot {
    cfg: RobotConfig,
    /// Tip rotation (tip-to-world).
    rotation: Quat,
    /// Recorded tip path, oldest first; the last point is the tip position.
    trail: Vec<Vec3>,
    /// The first `outside` trail points lie before the colon entry.
    outside: usize,
    /// Last executed command of the command filter (`None`: none yet / filter off).
    command: Option<[f32; 3]>,
    body: Vec<Vec3>,
}

impl FtlRobot {
    /// A robot whose tip sits at `position` with `rotation`, having come along
    /// `trail` (oldest first; the tip position is appended if not last).
    pub fn new(cfg: &RobotConfig, position: Vec3, rotation: Quat, mut trail: Vec<Vec3>) -> Self {
        if trail.last() != Some(&position) {
            trail.push(position);
        }
        let mut robot =
            Self { cfg: cfg.clone(), rotation: rotation.normalize(), trail, outside: 0, command: None, body: Vec::new() };
        robot.place_body();
        robot
    }

    /// A robot at arc length `s` on the centerline of `model`, displaced by
    /// `offset` (world mm), turned by `tilt` relative to the centerline frame
    /// (heading = tangent, image-right = frame normal); its body lies along the
    /// centerline behind it (extrapolated straight before the entry).
    pub fn on_centerline(cfg: &RobotConfig, model: &ColonModel, s: f32, offset: Vec3, tilt: Quat) -> Self {
        let frame = model.frame_at(s);
        let base = Quat::from_mat3(&glam::Mat3::from_cols(frame.normal, frame.tangent.cross(frame.normal), frame.tangent));
        let body_len = cfg.segments as f32 * cfg.segment_spacing_mm + 2.0 * cfg.segment_spacing_mm;
        let start = model.frame_at(0.0);
        let step = 1.0;
        let n = (body_len / step).ceil() as usize;
        let mut trail = Vec::with_capacity(n + 1);
        let mut outside = 0;
        for k in (1..=n).rev() {
            let sk = s - k as f32 * step;
            outside += (sk < 0.0) as usize;
            let p = if sk >= 0.0 { model.frame_at(sk).pos } else { start.pos + start.tangent * sk };
            // Blend the offset in over the last few millimetres so the path is smooth.
            let w = (1.0 - (k as f32 * step) / body_len).clamp(0.0, 1.0);
            trail.push(p + offset * w);
        }
        let mut robot = Self::new(cfg, frame.pos + offset, base * tilt, trail);
        robot.outside = outside;
        robot
    }

    /// The dynamic state (rotation and trail).
    pub fn state(&self) -> RobotState {
        RobotState { rotation: self.rotation, trail: self.trail.clone(), outside: self.outside, command: self.command }
    }

    /// A robot continuing from `state`; `None` if the trail is empty.
    pub fn from_state(cfg: &RobotConfig, state: RobotState) -> Option<Self> {
        let tip = *state.trail.last()?;
        let outside = state.outside.min(state.trail.len().saturating_sub(1));
        let mut r = Self {
            cfg: cfg.clone(),
            rotation: state.rotation,
            trail: state.trail,
            outside,
            command: state.command,
            body: Vec::new(),
        };
        debug_assert_eq!(r.tip_position(), tip);
        r.place_body();
        Some(r)
    }

    /// Tip position, mm.
    pub fn tip_position(&self) -> Vec3 {
        *self.trail.last().expect("trail holds the tip")
    }

    /// Tip rotation (tip-to-world); also the camera's rotation.
    pub fn tip_rotation(&self) -> Quat {
        self.rotation
    }

    /// Unit heading of the tip (local +Z in world).
    pub fn heading(&self) -> Vec3 {
        self.rotation * Vec3::Z
    }

    /// Centres of the body segments, nearest the tip first, mm.
    pub fn body(&self) -> &[Vec3] {
        &self.body
    }

    /// The recorded tip path, oldest first, mm.
    pub fn trail(&self) -> &[Vec3] {
        &self.trail
    }

    /// One control step of `dt_s`:
    ///
    /// 0. [`Self::filter_command`]: the clamped action through the command filter (identity while off);
    /// 1. [`Self::steer`]: turn the heading by the pitch and yaw rates;
    /// 2. [`Self::bend_limit`]: keep the heading within the bending limit of the body behind;
    /// 3. [`Self::axial_speed`]: forward speed while the navigation gate is open, plus the axial action;
    /// 4. advance the tip with wall contacts (move-and-slide) or retract it along its own path;
    /// 5. [`Self::place_body`]: put the segments on the trail and count their contacts.
    pub fn step(&mut self, action: [f32; 3], gate_open: bool, world: &ContactWorld) -> RobotStep {
        let a = self.filter_command(action.map(|x| if x.is_finite() { x.clamp(-1.0, 1.0) } else { 0.0 }));
        self.steer(a[0], a[1]);
        self.bend_limit();
        let v = self.axial_speed(a[2], gate_open);
        let dist = v * self.cfg.dt_s;
        let tip = self.tip_position();
        let r = self.cfg.tip_radius_mm;
        let mut out = RobotStep { tip_contact: false, body_contacts: 0, advanced_mm: 0.0, blocked: false };
        if dist > 0.0 {
            let want = self.heading() * dist;
            let sweep = world.sweep_sphere(tip, want, r);
            let moved = sweep.end - tip;
            out.tip_contact = sweep.hit;
            out.blocked = sweep.hit && moved.dot(self.heading()) < 0.99 * dist;
            out.advanced_mm = moved.length();
            if out.advanced_mm > 1e-6 {
                if self.trail.len() >= MAX_TRAIL_POINTS {
                    self.trail.drain(..MAX_TRAIL_POINTS / 2);
                    self.outside = self.outside.saturating_sub(MAX_TRAIL_POINTS / 2);
                }
                self.trail.push(sweep.end);
            }
        } else if dist < 0.0 {
            out.advanced_mm = -self.retract(-dist);
        }
        out.tip_contact |= world.touches(self.tip_position(), r + CONTACT_MARGIN_MM);
        self.place_body();
        let br = self.cfg.body_radius_mm + CONTACT_MARGIN_MM;
        out.body_contacts = world.count_touching(&self.body, br);
        out
    }

    /// The command filter: `c_t = α_k·c_{t−1,k} + (1 − α_k)·a_{t,k}` per
    /// component `k` (pitch, yaw, axial) with `α = robot.command_filter`,
    /// `c_t = a_t` at the first step; returns `c_t` (in [−1, 1] like `a`) and
    /// remembers it. With every `α_k = 0` it returns `a` unchanged and
    /// remembers nothing (the paper's robot).
    ///
    /// Why a filter and what it costs: the tip's lateral jerk is
    /// `≈ v·ω_max·|Δc_steer|/Δt` and its axial jerk `v_axial·|Δ²c_z|/Δt²`, so
    /// a step-to-step alternation of the command is damped by
    /// `(1 − α)/(1 + α)` (in `Δc` and `Δ²c`); a constant command passes
    /// unchanged. The price is lag (`τ = Δt·α/(1 − α)`) and a hidden state
    /// `c_{t−1}` the 4-D observation does not show; the navigation gate still
    /// acts on the filtered axial command at once (no insertion while closed).
    pub fn filter_command(&mut self, a: [f32; 3]) -> [f32; 3] {
        let alpha = self.cfg.command_filter;
        if alpha == [0.0; 3] {
            return a;
        }
        let c = match self.command {
            None => a,
            Some(prev) => std::array::from_fn(|k| alpha[k] * prev[k] + (1.0 - alpha[k]) * a[k]),
        };
        self.command = Some(c);
        c
    }

    /// Rotates the tip by `pitch·ω_p·Δt` about its +X axis (toward image-down for
    /// positive pitch) and `yaw·ω_y·Δt` about its +Y axis (toward image-right).
    fn steer(&mut self, pitch: f32, yaw: f32) {
        let dt = self.cfg.dt_s;
        let yaw_angle = yaw * self.cfg.max_yaw_rate_deg_s.to_radians() * dt;
        let pitch_angle = pitch * self.cfg.max_pitch_rate_deg_s.to_radians() * dt;
        // R_y(+α) takes +Z toward +X; R_x(−β) takes +Z toward +Y.
        self.rotation = (self.rotation * Quat::from_rotation_y(yaw_angle) * Quat::from_rotation_x(-pitch_angle)).normalize();
    }

    /// Direction of the body just behind the tip: from the trail point one
    /// segment spacing back to the tip.
    fn body_direction(&self) -> Option<Vec3> {
        let tip = self.tip_position();
        let behind = point_behind(&self.trail, self.cfg.segment_spacing_mm)?;
        (tip - behind).try_normalize()
    }

    /// Rotates the heading back toward the body direction when the angle
    /// between them exceeds `max_bend_deg`.
    fn bend_limit(&mut self) {
        let Some(body) = self.body_direction() else { return };
        let h = self.heading();
        let angle = h.dot(body).clamp(-1.0, 1.0).acos();
        let max = self.cfg.max_bend_deg.to_radians();
        if angle > max {
            let axis = h.cross(body).try_normalize().unwrap_or_else(|| h.any_orthonormal_vector());
            self.rotation = (Quat::from_axis_angle(axis, angle - max) * self.rotation).normalize();
        }
    }

    /// Axial speed, mm/s: `v = g·v_fwd + a_z·v_axial`, where `g = 1` while the
    /// navigation gate is open; insertion (`v > 0`) is suppressed while it is
    /// closed, and retraction too with `robot.retract_while_gated = false`
    /// (the paper's "the translational component is suppressed").
    pub fn axial_speed(&self, a_axial: f32, gate_open: bool) -> f32 {
        let v = if gate_open { self.cfg.forward_speed_mm_s } else { 0.0 } + a_axial * self.cfg.axial_speed_mm_s;
        match (gate_open, self.cfg.retract_while_gated) {
            (true, _) => v,
            (false, true) => v.min(0.0),
            (false, false) => 0.0,
        }
    }

    /// Pulls the tip back along its own path by up to `dist` mm (FTL retraction),
    /// never past the colon entry (the first trail point inside it); returns
    /// the distance actually retracted.
    fn retract(&mut self, mut dist: f32) -> f32 {
        let mut done = 0.0;
        while dist > 0.0 && self.trail.len() >= 2 && self.trail.len() > self.outside + 1 {
            let n = self.trail.len();
            let (a, b) = (self.trail[n - 2], self.trail[n - 1]);
            let seg = (b - a).length();
            if seg <= dist {
                self.trail.pop();
                dist -= seg;
                done += seg;
            } else {
                self.trail[n - 1] = b + (a - b) * (dist / seg);
                done += dist;
                dist = 0.0;
            }
        }
        done
    }

    /// Places segment `k` (1-based) at arc length `k·spacing` behind the tip on the trail.
    fn place_body(&mut self) {
        self.body.clear();
        let spacing = self.cfg.segment_spacing_mm;
        for k in 1..=self.cfg.segments {
            match point_behind(&self.trail, k as f32 * spacing) {
                Some(p) => self.body.push(p),
                None => break,
            }
        }
    }
}

/// The point at arc length `d` behind the last point of `trail`, or `None`
/// if the trail is shorter than `d`.
fn point_behind(trail: &[Vec3], d: f32) -> Option<Vec3> {
    let mut left = d;
    for w in trail.windows(2).rev() {
        let (a, b) = (w[0], w[1]);
        let seg = (b - a).length();
        if seg >= left {
            return Some(if seg > 0.0 { b + (a - b) * (left / seg) } else { b });
        }
        left -= seg;
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ColonModelName;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn cfg() -> RobotConfig {
        RobotConfig::default()
    }

    #[test]
    fn straight_forward_motion_advances_at_constant_speed() {
        let m = ColonModel::straight_tube(300.0, 20.0);
        let w = ContactWorld::for_model(&m, 0.3, 0.0).unwrap();
        let mut r = FtlRobot::on_centerline(&cfg(), &m, 100.0, Vec3::ZERO, Quat::IDENTITY);
        let before = r.tip_position();
        for _ in 0..10 {
            let st = r.step([0.0, 0.0, 0.0], true, &w);
            assert!(!st.tip_contact && st.body_contacts == 0);
        }
        let expected = 10.0 * cfg().forward_speed_mm_s * cfg().dt_s;
        assert!(((r.tip_position() - before).z - expected).abs() < 1e-3);
        assert_eq!(r.body().len(), cfg().segments);
    }

    #[test]
    fn closed_gate_stops_insertion_but_allows_retraction() {
        let m = ColonModel::straight_tube(300.0, 20.0);
        let w = ContactWorld::for_model(&m, 0.3, 0.0).unwrap();
        let mut r = FtlRobot::on_centerline(&cfg(), &m, 100.0, Vec3::ZERO, Quat::IDENTITY);
        let z0 = r.tip_position().z;
        r.step([0.0, 0.0, 1.0], false, &w);
        assert_eq!(r.tip_position().z, z0);
        let st = r.step([0.0, 0.0, -1.0], false, &w);
        assert!(st.advanced_mm < 0.0);
        assert!((r.tip_position().z - (z0 - cfg().axial_speed_mm_s * cfg().dt_s)).abs() < 1e-3);
    }

    /// The paper's gate (`robot.retract_while_gated = false`): no axial
    /// motion at all while closed; the constant forward speed while open.
    #[test]
    fn the_papers_gate_suppresses_every_translation() {
        let m = ColonModel::straight_tube(300.0, 20.0);
        let w = ContactWorld::for_model(&m, 0.3, 0.0).unwrap();
        // An axial speed that would retract while gated if the flag were ignored.
        let c = RobotConfig { retract_while_gated: false, forward_speed_mm_s: 1.0, axial_speed_mm_s: 5.0, ..cfg() };
        let mut r = FtlRobot::on_centerline(&c, &m, 100.0, Vec3::ZERO, Quat::IDENTITY);
        let z0 = r.tip_position().z;
        for a in [1.0, -1.0, 0.0] {
            let st = r.step([0.0, 0.0, a], false, &w);
            assert_eq!((r.tip_position().z, st.advanced_mm), (z0, 0.0), "a_z = {a}");
        }
        // The same robot with retraction allowed does retract while gated.
        let mut back = FtlRobot::on_centerline(&RobotConfig { retract_while_gated: true, ..c.clone() }, &m, 100.0, Vec3::ZERO, Quat::IDENTITY);
        let st = back.step([0.0, 0.0, -1.0], false, &w);
        assert!(st.advanced_mm < 0.0 && back.tip_position().z < z0 - 0.1, "retracted {}", st.advanced_mm);
        r.step([0.0, 0.0, 0.0], true, &w);
        assert!((r.tip_position().z - (z0 + 0.1)).abs() < 1e-4, "1 mm/s for 0.1 s: {}", r.tip_position().z - z0);
    }

    #[test]
    fn positive_yaw_turns_toward_image_right_and_pitch_toward_image_down() {
        let m = ColonModel::straight_tube(300.0, 20.0);
        let w = ContactWorld::for_model(&m, 0.3, 0.0).unwrap();
        let mut r = FtlRobot::on_centerline(&cfg(), &m, 100.0, Vec3::ZERO, Quat::IDENTITY);
        let right = r.tip_rotation() * Vec3::X;
        let down = r.tip_rotation() * Vec3::Y;
        r.step([0.0, 1.0, 0.0], false, &w);
        assert!(r.heading().dot(right) > 0.05);
        let mut r = FtlRobot::on_centerline(&cfg(), &m, 100.0, Vec3::ZERO, Quat::IDENTITY);
        r.step([1.0, 0.0, 0.0], false, &w);
        assert!(r.heading().dot(down) > 0.05);
    }

    #[test]
    fn bending_is_limited() {
        let m = ColonModel::straight_tube(300.0, 20.0);
        let w = ContactWorld::for_model(&m, 0.3, 0.0).unwrap();
        let mut r = FtlRobot::on_centerline(&cfg(), &m, 100.0, Vec3::ZERO, Quat::IDENTITY);
        for _ in 0..100 {
            r.step([0.0, 1.0, 0.0], false, &w);
        }
        let angle = r.heading().dot(Vec3::Z).acos().to_degrees();
        assert!((angle - cfg().max_bend_deg).abs() < 0.5, "{angle}");
    }

    /// Distance from `p` to the polyline `path`.
    fn distance_to_path(p: Vec3, path: &[Vec3]) -> f32 {
        path.windows(2)
            .map(|w| {
                let ab = w[1] - w[0];
                let t = ((p - w[0]).dot(ab) / ab.length_squared().max(1e-12)).clamp(0.0, 1.0);
                (w[0] + ab * t - p).length()
            })
            .fold(f32::INFINITY, f32::min)
    }

    #[test]
    fn retraction_stops_at_the_colon_entry_also_after_a_restore() {
        let m = ColonModel::straight_tube(300.0, 20.0);
        let w = ContactWorld::for_model(&m, 0.3, 0.0).unwrap();
        // The tube's entry is z = 0; the body starts 10 mm inside.
        let mut r = FtlRobot::on_centerline(&cfg(), &m, 10.0, Vec3::ZERO, Quat::IDENTITY);
        for _ in 0..20 {
            r.step([0.0, 0.0, 1.0], true, &w);
        }
        let inserted = r.tip_position().z;
        assert!(inserted > 10.0);
        let mut r2 = FtlRobot::from_state(&cfg(), r.state()).unwrap();
        for robot in [&mut r, &mut r2] {
            let mut moved = 0.0;
            for _ in 0..500 {
                moved += robot.step([0.0, 0.0, -1.0], false, &w).advanced_mm;
            }
            let z = robot.tip_position().z;
            assert!((0.0..=1.0).contains(&z), "tip retracted to z = {z}, outside the entry");
            assert!((moved + (inserted - z)).abs() < 1e-3, "reported retraction {moved} vs moved {}", inserted - z);
        }
    }

    #[test]
    fn random_actions_in_c1_never_leave_the_lumen_and_body_follows_the_tip() {
        let m = ColonModel::builtin(ColonModelName::C1);
        let w = ContactWorld::for_model(&m, 0.3, 0.05).unwrap();
        let c = cfg();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let spawn = |rng: &mut ChaCha8Rng| {
            let s0 = rng.random_range(30.0..m.length() - 100.0);
            let off = Vec3::new(rng.random_range(-5.0..5.0), rng.random_range(-5.0..5.0), 0.0);
            let f = m.frame_at(s0);
            let offset = f.normal * off.x + f.binormal * off.y;
            (FtlRobot::on_centerline(&c, &m, s0, offset, Quat::IDENTITY), s0)
        };
        let (mut robot, mut s_hint) = spawn(&mut rng);
        let mut path: Vec<Vec3> = robot.trail().to_vec();
        let mut contacts = 0;
        let mut episodes = 1;
        for step in 0..10_000 {
            // Random steering; every third step steers toward the centerline ahead
            // so the walk travels through the bends instead of dithering in place.
            let mut a = [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)];
            if step % 3 == 0 {
                let ahead = m.frame_at(s_hint + 30.0).pos - robot.tip_position();
                let local = robot.tip_rotation().inverse() * ahead.normalize();
                a[0] = (local.y * 3.0).clamp(-1.0, 1.0);
                a[1] = (local.x * 3.0).clamp(-1.0, 1.0);
            }
            let st = robot.step(a, true, &w);
            contacts += st.tip_contact as u32;
            if st.advanced_mm != 0.0 {
                path.push(robot.tip_position());
            }
            let tip = robot.tip_position();
            s_hint = m.centerline.project_near(tip, s_hint, 60.0).s;
            let clearance = m.wall_clearance(tip, Some(s_hint));
            assert!(clearance > 0.0, "step {step}: tip left the lumen (clearance {clearance} mm) at {tip}");
            assert!(w.distance_to_wall(tip) > c.tip_radius_mm - 0.05, "step {step}: tip penetrates the wall");
            for (k, &b) in robot.body().iter().enumerate() {
                let d = distance_to_path(b, &path[path.len().saturating_sub(400)..]);
                assert!(d < 1e-3, "step {step}: segment {k} is {d} mm off the tip path");
            }
            if s_hint > m.length() - 40.0 {
                (robot, s_hint) = spawn(&mut rng);
                path = robot.trail().to_vec();
                episodes += 1;
            }
        }
        assert!(episodes >= 3, "the walk should reach the end of C1 several times, did {episodes}");
        assert!(contacts > 0, "the random walk should touch the wall sometimes");
    }

    #[test]
    fn command_filter_hand_values_and_off_is_identity() {
        let m = ColonModel::straight_tube(300.0, 20.0);
        let w = ContactWorld::for_model(&m, 0.3, 0.0).unwrap();
        // Off: identity, nothing remembered, state serialises without `command`.
        let mut off = FtlRobot::on_centerline(&cfg(), &m, 100.0, Vec3::ZERO, Quat::IDENTITY);
        assert_eq!(off.filter_command([0.3, -1.0, 1.0]), [0.3, -1.0, 1.0]);
        assert_eq!(off.state().command, None);
        assert!(!serde_json::to_string(&off.state()).unwrap().contains("command"));
        // On, α = (0.5, 0.5, 0.75): first command passes, then
        // c = α·c_prev + (1 − α)·a. Axial 1 → −1: 0.75·1 + 0.25·(−1) = 0.5,
        // then 0.75·0.5 − 0.25 = 0.125; pitch 1 → −1: 0, then −0.5.
        let fcfg = RobotConfig { command_filter: [0.5, 0.5, 0.75], ..cfg() };
        let mut r = FtlRobot::on_centerline(&fcfg, &m, 100.0, Vec3::ZERO, Quat::IDENTITY);
        assert_eq!(r.filter_command([1.0, 0.0, 1.0]), [1.0, 0.0, 1.0]);
        assert_eq!(r.filter_command([-1.0, 0.0, -1.0]), [0.0, 0.0, 0.5]);
        assert_eq!(r.filter_command([-1.0, 0.0, -1.0]), [-0.5, 0.0, 0.125]);
        // The executed axial command sets the speed: a straight step with
        // a_z = 1 after c_z = 0.125 moves (15 + 5·(0.75·0.125 + 0.25))·0.1 mm.
        let z0 = r.tip_position().z;
        r.step([0.0, 0.0, 1.0], true, &w);
        let want = (15.0 + 5.0 * (0.75 * 0.125 + 0.25)) * 0.1;
        assert!(((r.tip_position() - Vec3::new(0.0, 0.0, z0)).length() - want).abs() < 1e-3);
        // The filter state travels in RobotState (checkpoints), bitwise.
        let st: RobotState = serde_json::from_str(&serde_json::to_string(&r.state()).unwrap()).unwrap();
        assert_eq!(st, r.state());
        let mut r2 = FtlRobot::from_state(&fcfg, st).unwrap();
        for k in 0..5 {
            let a = [if k % 2 == 0 { 1.0 } else { -1.0 }, 0.3, -0.2];
            r.step(a, true, &w);
            r2.step(a, true, &w);
            assert_eq!(r.state(), r2.state(), "step {k}");
        }
    }
}
