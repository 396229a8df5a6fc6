//! Kannala–Brandt equidistant fisheye model (CamOdoCal's `KANNALA_BRANDT`, Kalibr's
//! `pinhole-equi`, OpenCV's `fisheye`).
//!
//! ```text
//! θ = atan2(√(X² + Y²), Z),   φ = atan2(Y, X)
//! θ_d = θ + k2 θ³ + k3 θ⁵ + k4 θ⁷ + k5 θ⁹
//! u = mu θ_d cos φ + u0,   v = mv θ_d sin φ + v0
//! ```
//!
//! Intrinsics `[mu, mv, u0, v0, k2, k3, k4, k5]` (CamOdoCal names; Kalibr/OpenCV call the
//! coefficients `k1…k4`). Points behind the camera (`θ > 90°`) project as long as `θ_d(θ)` is
//! increasing; [`CameraModel::lift`] inverts `θ_d` by Newton's method.

use super::jacobian::{project_f64, project_with_jets};
use super::{check_intrinsics, CameraError, CameraModel, Projection, ProjectionModel};
use factorgraph::Scalar;
use nalgebra::{Vector2, Vector3};
use serde::{Deserialize, Serialize};

const NAME: &str = "KANNALA_BRANDT";
/// Below this `r² = X² + Y²` (relative to `Z²`) the series `θ/r → 1/Z` is used.
const SMALL_R2: f64 = 1e-20;

/// Kannala–Brandt equidistant fisheye camera.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KannalaBrandt {
    /// `[mu, mv, u0, v0, k2, k3, k4, k5]`.
    intrinsics: [f64; 8],
    /// `(width, height)`.
    image_size: (u32, u32),
}

impl KannalaBrandt {
    /// A camera from `mu mv u0 v0` and `k2 k3 k4 k5`.
    pub fn new(
        mu: f64,
        mv: f64,
        u0: f64,
        v0: f64,
        k: [f64; 4],
        image_size: (u32, u32),
    ) -> Result<Self, CameraError> {
        Self::from_intrinsics(&[mu, mv, u0, v0, k[0], k[1], k[2], k[3]], image_size)
    }

    /// `θ_d(θ)` and `dθ_d/dθ`.
    fn theta_d(&self, theta: f64) -> (f64, f64) {
        let k = &self.intrinsics[4..8];
        let t2 = theta * theta;
        let poly = 1.0 + t2 * (k[0] + t2 * (k[1] + t2 * (k[2] + t2 * k[3])));
        let dpoly =
            1.0 + t2 * (3.0 * k[0] + t2 * (5.0 * k[1] + t2 * (7.0 * k[2] + t2 * 9.0 * k[3])));
        (theta * poly, dpoly)
    }
}

impl CameraModel for KannalaBrandt {
    super::camera_model_accessors!(NAME, &["mu", "mv", "u0", "v0", "k2", "k3", "k4", "k5"], 11);

    fn lift(&self, uv: &Vector2<f64>) -> Result<Vector3<f64>, CameraError> {
        let [mu, mv, u0, v0, ..] = self.intrinsics;
        let outside = CameraError::OutsideDomain { model: NAME };
        let mx = (uv.x - u0) / mu;
        let my = (uv.y - v0) / mv;
        if !(mx.is_finite() && my.is_finite()) {
            return Err(outside);
        }
        let theta_d = mx.hypot(my);
        if theta_d < 1e-300 {
            return Ok(Vector3::new(0.0, 0.0, 1.0));
        }
        // Newton on θ_d(θ) = θ_d*, from θ = θ_d*, kept in [0, π].
        let scale = mu.abs().max(mv.abs());
        let mut theta = theta_d.min(std::f64::consts::PI);
        let mut err = f64::INFINITY;
        for _ in 0..100 {
            let (td, dtd) = self.theta_d(theta);
            err = (td - theta_d).abs() * scale;
            if err < 1e-12 {
                break;
            }
            if !(dtd > 0.0) {
                return Err(outside);
            }
            theta = (theta - (td - theta_d) / dtd).clamp(0.0, std::f64::consts::PI);
        }
        let (td, _) = self.theta_d(theta);
        err = err.min((td - theta_d).abs() * scale);
        if !(err <= 1e-10) {
            return Err(CameraError::NotConverged {
                model: NAME,
                residual_px: err,
            });
        }
        let (s, c) = theta.sin_cos();
        Ok(Vector3::new(s * mx / theta_d, s * my / theta_d, c))
    }
}

impl ProjectionModel for KannalaBrandt {
    const NUM_INTRINSICS: usize = 8;

    fn project_generic<T: Scalar>(k: &[T], p: &[T; 3]) -> Option<[T; 2]> {
        let r2 = p[0] * p[0] + p[1] * p[1];
        let z = p[2];
        // θ_d / r, with θ = atan2(r, z); near the axis θ/r → 1/z (first order, exact value and
        // derivative at r = 0 for z > 0).
        let (t2, theta_over_r) = if r2.value() > SMALL_R2 * z.value() * z.value() {
            let r = r2.sqrt();
            let theta = r.atan2(z);
            (theta * theta, theta / r)
        } else if z.value() > 0.0 {
            (r2 / (z * z), T::one() / z)
        } else {
            return None;
        };
        let poly = T::one() + t2 * (k[4] + t2 * (k[5] + t2 * (k[6] + t2 * k[7])));
        let s = theta_over_r * poly;
        Some([k[0] * s * p[0] + k[2], k[1] * s * p[1] + k[3]])
    }

    fn from_intrinsics(intrinsics: &[f64], image_size: (u32, u32)) -> Result<Self, CameraError> {
        check_intrinsics(NAME, intrinsics, 8)?;
        let mut k = [0.0; 8];
        k.copy_from_slice(intrinsics);
        Ok(Self {
            intrinsics: k,
            image_size,
        })
    }

    fn from_pinhole(fx: f64, fy: f64, cx: f64, cy: f64, image_size: (u32, u32)) -> Self {
        Self {
            intrinsics: [fx, fy, cx, cy, 0.0, 0.0, 0.0, 0.0],
            image_size,
        }
    }
}
