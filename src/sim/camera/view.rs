//! The camera model: pose, pinhole intrinsics, render errors, and the
//! per-frame [`View`] every stage reads (validated once per frame).

use glam::{Mat3, Quat, Vec3};
use thiserror::Error;

use crate::config::CameraConfig;

/// Pose of the tip camera in the world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraPose {
    /// Optical centre in world coordinates, mm.
    pub position: Vec3,
    /// Camera-to-world rotation: the camera looks along `rotation * Z`,
    /// `rotation * X` is image-right and `rotation * Y` is image-down.
    pub rotation: Quat,
}

impl CameraPose {
    /// A pose from its position (mm) and camera-to-world rotation.
    pub fn new(position: Vec3, rotation: Quat) -> Self {
        Self { position, rotation }
    }

    /// A camera at `position` (mm) looking along `forward`, rolled so that the
    /// image-down axis is as close as possible to `down` (any vector not
    /// parallel to `forward`; a parallel one picks an arbitrary roll).
    pub fn looking(position: Vec3, forward: Vec3, down: Vec3) -> Self {
        let z = forward.normalize();
        let mut x = down.cross(z);
        if x.length_squared() < 1e-12 {
            x = z.any_orthonormal_vector().cross(z);
        }
        let x = x.normalize();
        let y = z.cross(x);
        Self { position, rotation: Quat::from_mat3(&Mat3::from_cols(x, y, z)).normalize() }
    }

    /// Unit viewing direction in world coordinates (`rotation * Z`).
    pub fn forward(&self) -> Vec3 {
        self.rotation * Vec3::Z
    }

    /// A world point (mm) in camera coordinates (mm; +Z forward).
    pub fn world_to_camera(&self, p: Vec3) -> Vec3 {
        self.rotation.inverse() * (p - self.position)
    }

    /// A camera-space point (mm) in world coordinates (mm).
    pub fn camera_to_world(&self, p: Vec3) -> Vec3 {
        self.rotation * p + self.position
    }
}

/// Pinhole intrinsics derived from a [`CameraConfig`]: square pixels,
/// principal point at the image centre, pixel `(i, j)` centred at
/// `(i + 0.5, j + 0.5)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    /// Image width, pixels.
    pub width: usize,
    /// Image height, pixels.
    pub height: usize,
    /// Horizontal focal length, pixels: `(W/2) / tan(fov/2)`.
    pub fx: f32,
    /// Vertical focal length, pixels (equal to `fx`).
    pub fy: f32,
    /// Principal point, x, pixels (`W/2`).
    pub cx: f32,
    /// Principal point, y, pixels (`H/2`).
    pub cy: f32,
}

impl Intrinsics {
    /// Intrinsics of `cam` (horizontal FOV `fov_deg` in degrees).
    pub fn from_config(cam: &CameraConfig) -> Self {
        let (w, h) = (cam.width as usize, cam.height as usize);
        let fx = (w as f32 * 0.5) / (cam.fov_deg.to_radians() * 0.5).tan();
        Self { width: w, height: h, fx, fy: fx, cx: w as f32 * 0.5, cy: h as f32 * 0.5 }
    }

    /// Camera-space direction `(x, y, 1)` through the centre of pixel `(i, j)`
    /// (column `i`, row `j`): a point at z-depth `z` on that ray is `z · ray`.
    #[inline]
    pub fn ray(&self, i: usize, j: usize) -> Vec3 {
        Vec3::new((i as f32 + 0.5 - self.cx) / self.fx, (j as f32 + 0.5 - self.cy) / self.fy, 1.0)
    }

    /// Pixel coordinates `(x, y)` of a camera-space point (mm) in front of the
    /// camera, or `None` when `z ≤ 0`. Pixel `(i, j)` spans `[i, i+1) × [j, j+1)`.
    pub fn project(&self, p: Vec3) -> Option<[f32; 2]> {
        (p.z > 0.0).then(|| [self.cx + self.fx * p.x / p.z, self.cy + self.fy * p.y / p.z])
    }
}

/// Why a frame could not be rendered. Rendering never panics on bad input.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum RenderError {
    /// The RGB buffer must hold `3 · width · height` bytes (row-major RGB8).
    #[error("RGB buffer has {got} bytes, expected 3·W·H = {expected}")]
    RgbBufferSize {
        /// Required length, bytes.
        expected: usize,
        /// Supplied length, bytes.
        got: usize,
    },
    /// The depth buffer must hold `width · height` values (row-major f32, mm).
    #[error("depth buffer has {got} values, expected W·H = {expected}")]
    DepthBufferSize {
        /// Required length, values.
        expected: usize,
        /// Supplied length, values.
        got: usize,
    },
    /// The camera configuration cannot be rendered (image side outside
    /// `[1, 16384]` pixels, FOV
    /// outside (0°, 180°), near/far planes not `0 < near < far`, non-finite
    /// lighting parameters).
    #[error("invalid camera configuration: {0}")]
    InvalidCamera(&'static str),
    /// The pose has a non-finite position or rotation.
    #[error("camera pose is not finite")]
    InvalidPose,
}

/// Largest image side, pixels (pixel spans are stored as `i16`).
pub(super) const MAX_SIDE: u32 = 16384;

/// Per-frame camera constants shared by the stages.
#[derive(Debug, Clone, Copy)]
pub(super) struct View {
    pub(super) intr: Intrinsics,
    /// World-to-camera rotation.
    pub(super) to_cam: Mat3,
    /// Camera-to-world rotation.
    pub(super) to_world: Mat3,
    pub(super) position: Vec3,
    pub(super) near: f32,
    pub(super) far: f32,
}

/// Checks buffer sizes, camera parameters and pose; returns the frame's view.
pub(super) fn validate(pose: &CameraPose, cam: &CameraConfig, rgb_len: usize, depth_len: usize) -> Result<View, RenderError> {
    if cam.width == 0 || cam.height == 0 || cam.width > MAX_SIDE || cam.height > MAX_SIDE {
        return Err(RenderError::InvalidCamera("width and height must be in [1, 16384]"));
    }
    if !(cam.fov_deg > 0.0 && cam.fov_deg < 180.0) {
        return Err(RenderError::InvalidCamera("fov_deg must be in (0, 180)"));
    }
    if !(cam.near_mm > 0.0 && cam.far_mm > cam.near_mm && cam.far_mm.is_finite()) {
        return Err(RenderError::InvalidCamera("need 0 < near_mm < far_mm < ∞"));
    }
    let lighting = [cam.light_intensity, cam.vignetting, cam.specular, cam.shininess];
    if !lighting.iter().all(|v| v.is_finite()) {
        return Err(RenderError::InvalidCamera("lighting parameters must be finite"));
    }
    let n = cam.width as usize * cam.height as usize;
    if rgb_len != 3 * n {
        return Err(RenderError::RgbBufferSize { expected: 3 * n, got: rgb_len });
    }
    if depth_len != n {
        return Err(RenderError::DepthBufferSize { expected: n, got: depth_len });
    }
    if !pose.position.is_finite() || !pose.rotation.is_finite() || pose.rotation.length_squared() < 1e-12 {
        return Err(RenderError::InvalidPose);
    }
    let to_world = Mat3::from_quat(pose.rotation.normalize());
    Ok(View { intr: Intrinsics::from_config(cam), to_cam: to_world.transpose(), to_world, position: pose.position, near: cam.near_mm, far: cam.far_mm })
}
