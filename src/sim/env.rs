//! One simulated episode world: a colon, its rapier contact world, the FTL
//! robot and the tip camera.
//!
//! [`ColonEnv::step`] reads as the paper's pipeline, each stage a named,
//! timed function: apply the action to the FTL kinematics with wall contacts,
//! then locate the tip on the centerline. [`ColonEnv::render`] draws the tip
//! camera into caller-supplied buffers (the runtime passes shared memory).
//! The navigation target, reward and termination are computed from the
//! rendered frame elsewhere (`nav`, `reward`), so that ground-truth depth and
//! a depth network are interchangeable.

use std::sync::Arc;
use std::time::{Duration, Instant};

use glam::{Quat, Vec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::SharedShape;

use crate::config::{CameraConfig, EnvConfig, ExperimentConfig, RobotConfig};
use crate::sim::camera::{CameraPose, RenderError, RenderTimes, Renderer};
use crate::sim::centerline::Projection;
use crate::sim::colon::ColonModel;
use crate::sim::robot::{FtlRobot, RobotState, RobotStep};
use crate::ppo::RngState;
use crate::sim::world::{ContactStats, ContactWorld};

/// Wall-clock time spent in each stage since the env was built (diagnostics
/// for `colonav bench`; never used in the simulation itself).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StageTimes {
    /// FTL kinematics and contacts.
    pub robot: Duration,
    /// Centerline projection of the tip.
    pub locate: Duration,
    /// Tip-camera rendering.
    pub render: Duration,
    /// The renderer's split of `render` by stage.
    pub render_stages: RenderTimes,
    /// The contact queries inside `robot` (counts, rapier and bound time).
    pub contacts: ContactStats,
}

/// What one step of the env produced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnvStep {
    /// Contacts and motion of the robot.
    pub robot: RobotStep,
    /// The tip's centerline projection after the step (`s`, `p̂`, distance).
    pub tip: Projection,
    /// Local (θ-averaged) colon radius at the tip's station, mm.
    pub local_radius: f32,
}

/// An env's dynamic state (robot, reset generator, tip tracking): with the
/// same config and model, [`ColonEnv::restore`] continues bitwise.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EnvState {
    /// The robot.
    pub robot: RobotState,
    /// Generator of episode starts.
    pub rng: RngState,
    /// The tip's centerline projection.
    pub tip: Projection,
}

/// A colon world with one FTL robot and its tip camera.
pub struct ColonEnv {
    model: Arc<ColonModel>,
    world: ContactWorld,
    robot: FtlRobot,
    /// This env's share of the thread's renderer time, by stage.
    render_stages: RenderTimes,
    robot_cfg: RobotConfig,
    camera: CameraConfig,
    env_cfg: EnvConfig,
    rng: ChaCha8Rng,
    tip: Projection,
    times: StageTimes,
}

thread_local! {
    /// One renderer per thread, shared by the thread's envs: its scratch
    /// buffers (camera-space vertices, z-buffer, about 0.7 MB for a built-in
    /// colon) stay in cache when an env actor steps its envs one after the
    /// other, instead of one set per env. Rendering is history-free (a
    /// camera test checks it), so sharing changes no pixel.
    static THREAD_RENDERER: std::cell::RefCell<Renderer> = std::cell::RefCell::new(Renderer::new());
}

/// Window of the tip's centerline tracking, mm: the tip moves a few mm a step.
const TRACK_WINDOW_MM: f32 = 40.0;

impl ColonEnv {
    /// An env on `model` whose wall collider is `wall` (shared between envs,
    /// see [`crate::sim::world::wall_shape`]), with resets drawn from `seed`.
    /// Starts already reset.
    pub fn new(cfg: &ExperimentConfig, model: Arc<ColonModel>, wall: SharedShape, seed: u64) -> Self {
        let world =
            ContactWorld::new(wall, cfg.colon.friction, cfg.colon.restitution).with_analytic_bound(Arc::clone(&model));
        let robot = FtlRobot::on_centerline(&cfg.robot, &model, 30.0, Vec3::ZERO, Quat::IDENTITY);
        let tip = model.project(robot.tip_position());
        let mut env = Self {
            model,
            world,
            robot,
            render_stages: RenderTimes::default(),
            robot_cfg: cfg.robot.clone(),
            camera: cfg.camera.clone(),
            env_cfg: cfg.env.clone(),
            rng: ChaCha8Rng::seed_from_u64(seed),
            tip,
            times: StageTimes::default(),
        };
        env.reset();
        env
    }

    /// Starts a new episode: the tip at a random station in `env.start_s_mm`,
    /// offset from the centerline by up to `start_offset_frac` of the local
    /// radius, heading tilted by up to `start_tilt_deg`, its body along the
    /// centerline behind it.
    pub fn reset(&mut self) {
        let len = self.model.length();
        let [lo, hi] = self.env_cfg.start_s_mm;
        let hi = hi.min(len - 50.0).max(0.0);
        let lo = lo.min(hi);
        let s = if hi > lo { self.rng.random_range(lo..=hi) } else { lo };
        let frame = self.model.frame_at(s);
        let rho = self.env_cfg.start_offset_frac * self.model.radius.min_radius(s) * self.rng.random::<f32>().sqrt();
        let phi = self.rng.random_range(0.0..std::f32::consts::TAU);
        let offset = frame.point_at(rho, phi) - frame.pos;
        let tilt = self.rng.random_range(0.0..=self.env_cfg.start_tilt_deg).to_radians();
        let azimuth = self.rng.random_range(0.0..std::f32::consts::TAU);
        let tilt = Quat::from_axis_angle(Vec3::new(azimuth.cos(), azimuth.sin(), 0.0), tilt);
        self.robot = FtlRobot::on_centerline(&self.robot_cfg, &self.model, s, offset, tilt);
        self.tip = self.model.centerline.project_near(self.robot.tip_position(), s, TRACK_WINDOW_MM);
    }

    /// One control step: [`Self::apply_action`], then [`Self::locate_tip`].
    ///
    /// `action = (pitch, yaw, axial) ∈ [-1, 1]³`; `gate_open` allows insertion
    /// (the navigation gate, paper: target–centre ratio < 0.35).
    pub fn step(&mut self, action: [f32; 3], gate_open: bool) -> EnvStep {
        let robot = self.apply_action(action, gate_open);
        self.locate_tip();
        EnvStep { robot, tip: self.tip, local_radius: self.model.local_radius(self.tip.s) }
    }

    /// FTL kinematics with rapier wall contacts.
    fn apply_action(&mut self, action: [f32; 3], gate_open: bool) -> RobotStep {
        let t = Instant::now();
        let out = self.robot.step(action, gate_open, &self.world);
        self.times.robot += t.elapsed();
        out
    }

    /// Tracks the tip's centerline projection.
    fn locate_tip(&mut self) {
        let t = Instant::now();
        self.tip = self.model.centerline.project_near(self.robot.tip_position(), self.tip.s, TRACK_WINDOW_MM);
        self.times.locate += t.elapsed();
    }

    /// Renders the tip camera: RGB8 `[H·W·3]` and z-depth in mm `[H·W]`.
    pub fn render(&mut self, rgb: &mut [u8], depth: &mut [f32]) -> Result<(), RenderError> {
        self.with_renderer(|r, model, pose, cam| r.render(model, pose, cam, rgb, depth))
    }

    /// Renders only the tip camera's z-depth in mm `[H·W]`: bitwise the
    /// `depth` of [`ColonEnv::render`], without the colour (see
    /// [`Renderer::render_depth`]).
    pub fn render_depth(&mut self, depth: &mut [f32]) -> Result<(), RenderError> {
        self.with_renderer(|r, model, pose, cam| r.render_depth(model, pose, cam, depth))
    }

    /// Runs `draw` with this thread's renderer, the model, the tip camera's
    /// pose and config, adding its time to the env's and the stages' timers.
    fn with_renderer(
        &mut self,
        draw: impl FnOnce(&mut Renderer, &ColonModel, &CameraPose, &CameraConfig) -> Result<(), RenderError>,
    ) -> Result<(), RenderError> {
        let t = Instant::now();
        let pose = self.camera_pose();
        let r = THREAD_RENDERER.with_borrow_mut(|renderer| {
            let before = renderer.stage_times();
            let r = draw(renderer, &self.model, &pose, &self.camera);
            self.render_stages.add_since(&renderer.stage_times(), &before);
            r
        });
        self.times.render += t.elapsed();
        r
    }

    /// The dynamic state, for checkpoints.
    pub fn state(&self) -> EnvState {
        EnvState { robot: self.robot.state(), rng: RngState::capture(&self.rng), tip: self.tip }
    }

    /// Continues from `state` (taken from an env with the same config and model).
    /// Returns `false`, leaving the env unchanged, if the state is unusable.
    pub fn restore(&mut self, state: EnvState) -> bool {
        match FtlRobot::from_state(&self.robot_cfg, state.robot) {
            Some(robot) => {
                self.robot = robot;
                self.rng = state.rng.restore();
                self.tip = state.tip;
                true
            }
            None => false,
        }
    }

    /// The tip camera's pose (the tip frame).
    pub fn camera_pose(&self) -> CameraPose {
        CameraPose { position: self.robot.tip_position(), rotation: self.robot.tip_rotation() }
    }

    /// The camera settings frames are rendered with.
    pub fn camera(&self) -> &CameraConfig {
        &self.camera
    }

    /// The robot.
    pub fn robot(&self) -> &FtlRobot {
        &self.robot
    }

    /// The colon model.
    pub fn model(&self) -> &Arc<ColonModel> {
        &self.model
    }

    /// The tip's current centerline projection.
    pub fn tip(&self) -> Projection {
        self.tip
    }

    /// Time spent per stage so far.
    pub fn stage_times(&self) -> StageTimes {
        StageTimes { render_stages: self.render_stages, contacts: self.world.stats(), ..self.times }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ColonModelName;
    use crate::sim::world::wall_shape;

    fn env(seed: u64) -> ColonEnv {
        let cfg = ExperimentConfig::default();
        let model = Arc::new(ColonModel::builtin(ColonModelName::C0));
        let wall = wall_shape(&model).unwrap();
        ColonEnv::new(&cfg, model, wall, seed)
    }

    fn frames(e: &mut ColonEnv, steps: usize) -> (Vec<u8>, Vec<f32>) {
        let (w, h) = (e.camera().width as usize, e.camera().height as usize);
        let mut rgb = vec![0u8; 3 * w * h];
        let mut depth = vec![0f32; w * h];
        let mut all_rgb = Vec::new();
        let mut all_depth = Vec::new();
        for k in 0..steps {
            let a = [((k as f32) * 0.37).sin(), ((k as f32) * 0.23).cos(), 0.0];
            e.step(a, true);
            e.render(&mut rgb, &mut depth).unwrap();
            all_rgb.extend_from_slice(&rgb);
            all_depth.extend_from_slice(&depth);
        }
        (all_rgb, all_depth)
    }

    #[test]
    fn same_seed_gives_bitwise_same_frames_and_different_seed_does_not() {
        let (r1, d1) = frames(&mut env(5), 20);
        let (r2, d2) = frames(&mut env(5), 20);
        assert_eq!(r1, r2);
        assert_eq!(d1.iter().map(|d| d.to_bits()).collect::<Vec<_>>(), d2.iter().map(|d| d.to_bits()).collect::<Vec<_>>());
        let (r3, _) = frames(&mut env(6), 20);
        assert_ne!(r1, r3);
    }

    #[test]
    fn forward_steps_make_progress_along_the_centerline() {
        let mut e = env(1);
        let s0 = e.tip().s;
        for _ in 0..50 {
            e.step([0.0, 0.0, 0.0], true);
        }
        assert!(e.tip().s > s0 + 40.0, "from {s0} to {}", e.tip().s);
    }
}
