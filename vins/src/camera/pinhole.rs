//! Pinhole camera with radial-tangential distortion (OpenCV's default model, CamOdoCal's
//! `PINHOLE`, EuRoC's `radial-tangential`).
//!
//! ```text
//! (x, y) = (X/Z, Y/Z),  Z > 0
//! (x_d, y_d) = radtan(x, y; k1, k2, p1, p2, k3)      (see below)
//! u = fx x_d + cx,   v = fy y_d + cy
//! r² = x² + y²,  x_d = x (1 + k1 r² + k2 r⁴ + k3 r⁶) + 2 p1 x y + p2 (r² + 2 x²)
//!                y_d = y (1 + k1 r² + k2 r⁴ + k3 r⁶) + p1 (r² + 2 y²) + 2 p2 x y
//! ```
//!
//! Intrinsics `[fx, fy, cx, cy, k1, k2, p1, p2, k3]`. VINS-Mono / CamOdoCal files carry only
//! `k1 k2 p1 p2` (then `k3 = 0`).

use super::jacobian::{project_f64, project_with_jets};
use super::undistort::{distort_radtan, undistort_radtan};
use super::{check_intrinsics, CameraError, CameraModel, Projection, ProjectionModel};
use factorgraph::Scalar;
use nalgebra::{Vector2, Vector3};
use serde::{Deserialize, Serialize};

const NAME: &str = "PINHOLE";
/// Below this depth a point counts as on the image plane of the camera centre.
pub(crate) const MIN_DEPTH: f64 = 1e-12;

/// Pinhole camera with OpenCV's five-coefficient radial-tangential distortion.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PinholeRadtan {
    /// `[fx, fy, cx, cy, k1, k2, p1, p2, k3]`.
    intrinsics: [f64; 9],
    /// `(width, height)`.
    image_size: (u32, u32),
}

impl PinholeRadtan {
    /// A camera from `fx fy cx cy` and `k1 k2 p1 p2 k3`.
    pub fn new(
        fx: f64,
        fy: f64,
        cx: f64,
        cy: f64,
        distortion: [f64; 5],
        image_size: (u32, u32),
    ) -> Result<Self, CameraError> {
        let [k1, k2, p1, p2, k3] = distortion;
        Self::from_intrinsics(&[fx, fy, cx, cy, k1, k2, p1, p2, k3], image_size)
    }

    /// `[k1, k2, p1, p2, k3]`.
    pub fn distortion(&self) -> [f64; 5] {
        let k = &self.intrinsics;
        [k[4], k[5], k[6], k[7], k[8]]
    }
}

impl CameraModel for PinholeRadtan {
    super::camera_model_accessors!(
        NAME,
        &["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"],
        12
    );

    fn lift(&self, uv: &Vector2<f64>) -> Result<Vector3<f64>, CameraError> {
        let [fx, fy, cx, cy, ..] = self.intrinsics;
        let xd = (uv.x - cx) / fx;
        let yd = (uv.y - cy) / fy;
        let (x, y) = undistort_radtan(NAME, &self.distortion(), xd, yd, fx.abs().max(fy.abs()))?;
        Ok(Vector3::new(x, y, 1.0).normalize())
    }
}

impl ProjectionModel for PinholeRadtan {
    const NUM_INTRINSICS: usize = 9;

    fn project_generic<T: Scalar>(k: &[T], p: &[T; 3]) -> Option<[T; 2]> {
        if !(p[2].value() > MIN_DEPTH) {
            return None;
        }
        let x = p[0] / p[2];
        let y = p[1] / p[2];
        let (xd, yd) = distort_radtan(&k[4..9], x, y);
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

    fn from_pinhole(fx: f64, fy: f64, cx: f64, cy: f64, image_size: (u32, u32)) -> Self {
        Self {
            intrinsics: [fx, fy, cx, cy, 0.0, 0.0, 0.0, 0.0, 0.0],
            image_size,
        }
    }
}
