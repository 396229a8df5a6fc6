//! MEI unified projection model with radial-tangential distortion (CamOdoCal's `MEI`,
//! Kalibr's `omni-radtan`; Mei & Rives 2007).
//!
//! ```text
//! ρ = ‖p‖,   (x, y) = (X, Y) / (Z + ξ ρ),   Z + ξ ρ > 0
//! (x_d, y_d) = radtan(x, y; k1, k2, p1, p2, 0)
//! u = γ1 x_d + u0,   v = γ2 y_d + v0
//! ```
//!
//! Intrinsics `[gamma1, gamma2, u0, v0, xi, k1, k2, p1, p2]`. The inverse of the unified
//! projection of an undistorted point `m = (x, y)`, `r² = x² + y²`, is
//! `λ = (ξ + √(1 + (1 − ξ²) r²)) / (1 + r²)`, `p ∝ (λ x, λ y, λ − ξ)`.

use super::jacobian::{project_f64, project_with_jets};
use super::undistort::{distort_radtan, undistort_radtan};
use super::{check_intrinsics, CameraError, CameraModel, Projection, ProjectionModel};
use factorgraph::Scalar;
use nalgebra::{Vector2, Vector3};
use serde::{Deserialize, Serialize};

const NAME: &str = "MEI";
/// Smallest `(Z + ξρ)/ρ` accepted by the projection.
const MIN_DENOMINATOR: f64 = 1e-12;

/// MEI unified (omnidirectional) camera.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Mei {
    /// `[gamma1, gamma2, u0, v0, xi, k1, k2, p1, p2]`.
    intrinsics: [f64; 9],
    /// `(width, height)`.
    image_size: (u32, u32),
}

impl Mei {
    /// A camera from `ξ`, `k1 k2 p1 p2` and `γ1 γ2 u0 v0`.
    pub fn new(
        xi: f64,
        distortion: [f64; 4],
        gamma1: f64,
        gamma2: f64,
        u0: f64,
        v0: f64,
        image_size: (u32, u32),
    ) -> Result<Self, CameraError> {
        let [k1, k2, p1, p2] = distortion;
        Self::from_intrinsics(&[gamma1, gamma2, u0, v0, xi, k1, k2, p1, p2], image_size)
    }

    /// The mirror parameter `ξ`.
    pub fn xi(&self) -> f64 {
        self.intrinsics[4]
    }
}

impl CameraModel for Mei {
    super::camera_model_accessors!(
        NAME,
        &["gamma1", "gamma2", "u0", "v0", "xi", "k1", "k2", "p1", "p2"],
        12
    );

    fn lift(&self, uv: &Vector2<f64>) -> Result<Vector3<f64>, CameraError> {
        let [g1, g2, u0, v0, xi, k1, k2, p1, p2] = self.intrinsics;
        let xd = (uv.x - u0) / g1;
        let yd = (uv.y - v0) / g2;
        let (x, y) =
            undistort_radtan(NAME, &[k1, k2, p1, p2, 0.0], xd, yd, g1.abs().max(g2.abs()))?;
        let r2 = x * x + y * y;
        let disc = 1.0 + (1.0 - xi * xi) * r2;
        if !(disc >= 0.0) {
            return Err(CameraError::OutsideDomain { model: NAME });
        }
        let lambda = (xi + disc.sqrt()) / (1.0 + r2);
        let p = Vector3::new(lambda * x, lambda * y, lambda - xi);
        let n = p.norm();
        if !(n > 0.0 && n.is_finite()) {
            return Err(CameraError::OutsideDomain { model: NAME });
        }
        Ok(p / n)
    }
}

impl ProjectionModel for Mei {
    const NUM_INTRINSICS: usize = 9;

    fn project_generic<T: Scalar>(k: &[T], p: &[T; 3]) -> Option<[T; 2]> {
        let rho2 = p[0] * p[0] + p[1] * p[1] + p[2] * p[2];
        if !(rho2.value() > 0.0) {
            return None;
        }
        let rho = rho2.sqrt();
        let denom = p[2] + k[4] * rho;
        if !(denom.value() > MIN_DENOMINATOR * rho.value()) {
            return None;
        }
        let x = p[0] / denom;
        let y = p[1] / denom;
        let dist = [k[5], k[6], k[7], k[8], T::zero()];
        let (xd, yd) = distort_radtan(&dist, x, y);
        Some([k[0] * xd + k[2], k[1] * yd + k[3]])
    }

    fn from_intrinsics(intrinsics: &[f64], image_size: (u32, u32)) -> Result<Self, CameraError> {
        check_intrinsics(NAME, intrinsics, 9)?;
        let mut k = [0.0; 9];
        k.copy_from_slice(intrinsics);
        Ok(Self {
            intrinsics: k,
            image_size,
        })
    }

    /// `ξ = 1` and `γ = 2f` (CamOdoCal's start: near the axis `x/(z + ρ) ≈ x/(2z)`, so the
    /// image scale matches the pinhole's), no distortion.
    fn from_pinhole(fx: f64, fy: f64, cx: f64, cy: f64, image_size: (u32, u32)) -> Self {
        Self {
            intrinsics: [2.0 * fx, 2.0 * fy, cx, cy, 1.0, 0.0, 0.0, 0.0, 0.0],
            image_size,
        }
    }
}
