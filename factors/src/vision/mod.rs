//! Visual reprojection factors (VINS-Mono's `ProjectionFactor` / VINS-Fusion's
//! `ProjectionTwoFrameOneCamFactor`), all with analytic tangent-space Jacobians.
//!
//! Frames: `w` world, `b` body (IMU), `c` camera. Pose blocks are `T_wb` stored
//! `[p_wb, q_wb (x, y, z, w)]`, the extrinsic block is `T_bc` (camera to body) in the same
//! layout; both on [`Se3Manifold::decoupled`](factorgraph::manifold::Se3Manifold)
//! (`p + δp`, `q ⊗ Exp(δθ)`), for which the Jacobians are written.
//!
//! A feature is anchored in the camera of its first observation `i` by a ray `m_i` (usually the
//! normalised image point `[x, y, 1]`, then `λ` is the inverse depth `1/z`; with a unit bearing
//! `λ` is the inverse range) and its inverse depth `λ`: `P_ci = m_i / λ`. Its position in camera
//! `j` is
//!
//! ```text
//! P_cj = R_bcᵀ (R_wbjᵀ (R_wbi (R_bc P_ci + t_bc) + p_wbi − p_wbj) − t_bc).
//! ```
//!
//! - [`UnitSphereFactor`]: residual on the tangent plane of the observed unit bearing in `j`;
//! - [`UnitSphereTdFactor`]: the same with a camera–IMU time offset `t_d` and feature velocities;
//! - [`PinholeFactor`]: pixel residual through a [`PinholeCamera`];
//! - [`PinholeLandmarkFactor`]: pixel residual of a 3-D world point.

mod chain;
mod pinhole;
mod unit_sphere;

pub use pinhole::{PinholeFactor, PinholeLandmarkFactor};
pub use unit_sphere::{tangent_basis, UnitSphereFactor, UnitSphereTdFactor};

use nalgebra::{Vector2, Vector3};
use serde::{Deserialize, Serialize};

/// A pinhole camera without distortion: `u = f_x x/z + c_x`, `v = f_y y/z + c_y`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PinholeCamera {
    /// Focal length in x (px).
    pub fx: f64,
    /// Focal length in y (px).
    pub fy: f64,
    /// Principal point x (px).
    pub cx: f64,
    /// Principal point y (px).
    pub cy: f64,
}

impl PinholeCamera {
    /// A camera with the given intrinsics.
    pub const fn new(fx: f64, fy: f64, cx: f64, cy: f64) -> Self {
        Self { fx, fy, cx, cy }
    }

    /// Projects a point in the camera frame to pixels; `None` if `z ≤ 0`.
    pub fn project(&self, p_c: &Vector3<f64>) -> Option<Vector2<f64>> {
        if p_c.z.is_nan() || p_c.z <= 0.0 {
            return None;
        }
        Some(Vector2::new(
            self.fx * p_c.x / p_c.z + self.cx,
            self.fy * p_c.y / p_c.z + self.cy,
        ))
    }

    /// The normalised image point `[x, y, 1]` of pixel `uv`.
    pub fn unproject(&self, uv: &Vector2<f64>) -> Vector3<f64> {
        Vector3::new((uv.x - self.cx) / self.fx, (uv.y - self.cy) / self.fy, 1.0)
    }

    /// The mean focal length `(f_x + f_y)/2`.
    pub fn focal_length(&self) -> f64 {
        0.5 * (self.fx + self.fy)
    }
}

/// The scalar square-root information of a residual on the normalised image plane or the unit
/// sphere (angles) for pixel noise of standard deviation `pixel_sigma`: `f / σ_px` (VINS-Mono's
/// `FOCAL_LENGTH / 1.5`). For pixel residuals ([`PinholeFactor`]) use `1 / σ_px`.
///
/// ```
/// assert_eq!(factors::vision::sqrt_information_from_pixel_sigma(460.0, 1.5), 460.0 / 1.5);
/// ```
pub fn sqrt_information_from_pixel_sigma(focal_length: f64, pixel_sigma: f64) -> f64 {
    focal_length / pixel_sigma
}
