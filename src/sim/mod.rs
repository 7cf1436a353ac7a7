//! The colon simulator: anatomy, FTL robot, contacts and the tip camera.

pub mod camera;
pub mod ball_cast;
pub mod centerline;
pub mod colon;
pub mod env;
pub mod family;
pub mod import;
pub mod preview;
pub mod mesh;
pub mod robot;
pub mod suite;
pub mod texture;
pub mod world;

pub use camera::{CameraPose, Intrinsics, RenderError, RenderTimes, Renderer, SimdLevel};
pub use centerline::{Centerline, Frame, Projection};
pub use colon::{ColonModel, RadiusProfile};
pub use env::{ColonEnv, EnvState, EnvStep, StageTimes};
pub use mesh::TubeMesh;
pub use robot::{FtlRobot, RobotState, RobotStep};
pub use texture::{MucosaPreset, MucosaTexture};
pub use world::{ContactStats, ContactWorld, Sweep, WorldError};
