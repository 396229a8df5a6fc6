//! Camera models: projection of camera-frame points to pixels, with Jacobians with respect to
//! the point and the intrinsics, and lifting of pixels back to unit bearings.
//!
//! # Conventions
//!
//! * A point `p_c = (x, y, z)` is expressed in the camera frame (`z` along the optical axis,
//!   `x` right, `y` down); pixels `(u, v)` have their origin at the centre of the top-left
//!   pixel (OpenCV's convention).
//! * Intrinsics are stored as a flat vector whose first four entries are always the
//!   "focal lengths" and the principal point `[fx, fy, cx, cy]` (for MEI `[γ1, γ2, u0, v0]`,
//!   for Kannala–Brandt `[mu, mv, u0, v0]`), followed by the distortion coefficients — except
//!   [`Scaramuzza`], which has no focal length (`[ac, ad, ae, cx, cy, p0 … p19]`). The
//!   order of each model is given by [`CameraModel::intrinsic_names`].
//! * [`CameraModel::lift`] returns the unit bearing `f` with `project(f) = uv`.
//!
//! # Models (CamOdoCal's set, as VINS-Mono uses it)
//!
//! | type | `model_type` | intrinsics |
//! |---|---|---|
//! | [`PinholeRadtan`] | `PINHOLE` | `fx fy cx cy k1 k2 p1 p2 k3` (OpenCV's five coefficients) |
//! | [`KannalaBrandt`] | `KANNALA_BRANDT` | `mu mv u0 v0 k2 k3 k4 k5` (equidistant fisheye) |
//! | [`Mei`] | `MEI` | `gamma1 gamma2 u0 v0 xi k1 k2 p1 p2` (unified projection + radtan) |
//! | [`Scaramuzza`] | `scaramuzza` | `ac ad ae cx cy p0 … p19` (OCamCalib: affine, centre, inverse polynomial; forward polynomial `a0 … a4` kept for `lift`) |
//!
//! Every projection is written once, generic over [`Scalar`]
//! ([`ProjectionModel::project_generic`]), so that the same code gives `f64` pixels, the
//! Jacobians of [`CameraModel::project_with_jacobians`] (forward-mode jets) and the residuals of
//! the calibration factors.
//!
//! # Readers
//!
//! [`read_camera_yaml`] reads VINS-Mono / CamOdoCal camera files (`model_type`,
//! `projection_parameters`, `distortion_parameters`, `mirror_parameters`, and for
//! `scaramuzza` `poly_parameters`, `inv_poly_parameters`, `affine_parameters`),
//! [`read_euroc_sensor_yaml`] EuRoC's `sensor.yaml`, [`read_kalibr_camchain`] Kalibr's
//! `camchain.yaml`. They use the small OpenCV-YAML parser of [`yaml`] (`%YAML:1.0` headers and
//! `!!opencv-matrix` tags, which generic YAML parsers reject or cannot map) and report
//! malformed files as [`CameraError::Parse`] with `file:line`.

/// The [`CameraModel`] methods every model implements the same way: its name, image size,
/// intrinsics and their names, `project` through [`ProjectionModel::project_generic`], and
/// `project_with_jacobians` with jets of size `JET = 3 + NUM_INTRINSICS`.
macro_rules! camera_model_accessors {
    ($name:expr, $names:expr, $jet:tt) => {
        fn model_name(&self) -> &'static str {
            $name
        }

        fn image_size(&self) -> (u32, u32) {
            self.image_size
        }

        fn intrinsics(&self) -> &[f64] {
            &self.intrinsics
        }

        fn intrinsic_names(&self) -> &'static [&'static str] {
            $names
        }

        fn project(&self, p_c: &Vector3<f64>) -> Result<Vector2<f64>, CameraError> {
            project_f64(self, p_c)
        }

        fn project_with_jacobians(&self, p_c: &Vector3<f64>) -> Result<Projection, CameraError> {
            project_with_jets::<Self, $jet>(self, p_c)
        }
    };
}
pub(crate) use camera_model_accessors;

mod any;
mod error;
mod jacobian;
mod kannala_brandt;
mod mei;
mod pinhole;
mod readers;
mod scaramuzza;
mod undistort;
pub mod yaml;

pub use any::Camera;
pub use error::CameraError;
pub use kannala_brandt::KannalaBrandt;
pub use mei::Mei;
pub use pinhole::PinholeRadtan;
pub(crate) use pinhole::MIN_DEPTH as MIN_PINHOLE_DEPTH;
pub use readers::{
    parse_camera_yaml, read_camera_yaml, read_euroc_sensor_yaml, read_kalibr_camchain,
    EurocCameraSensor, KalibrCamera,
};
pub use scaramuzza::Scaramuzza;
pub(crate) use undistort::distort_with_jacobian as distort_radtan_with_jacobian;

use factorgraph::Scalar;
use nalgebra::{DMatrix, Matrix2x3, Vector2, Vector3};

/// A projection of a camera-frame point with its Jacobians.
#[derive(Debug, Clone, PartialEq)]
pub struct Projection {
    /// The pixel `uv = π(p_c; θ)`.
    pub uv: Vector2<f64>,
    /// `∂uv/∂p_c` (2×3).
    pub d_point: Matrix2x3<f64>,
    /// `∂uv/∂θ` (2×n, columns in the order of [`CameraModel::intrinsic_names`]).
    pub d_intrinsics: DMatrix<f64>,
}

/// A camera: projection of camera-frame points to pixels and its inverse.
pub trait CameraModel: Send + Sync {
    /// The CamOdoCal model name (`PINHOLE`, `KANNALA_BRANDT`, `MEI`, `SCARAMUZZA`).
    fn model_name(&self) -> &'static str;

    /// Image size `(width, height)` in pixels.
    fn image_size(&self) -> (u32, u32);

    /// The intrinsics, in the order of [`CameraModel::intrinsic_names`].
    fn intrinsics(&self) -> &[f64];

    /// Names of the intrinsics.
    fn intrinsic_names(&self) -> &'static [&'static str];

    /// The pixel of a camera-frame point; [`CameraError::OutsideDomain`] if the point cannot be
    /// projected (behind a pinhole camera, on the model's singularity, non-finite).
    fn project(&self, p_c: &Vector3<f64>) -> Result<Vector2<f64>, CameraError>;

    /// [`CameraModel::project`] with the Jacobians with respect to the point and the
    /// intrinsics.
    fn project_with_jacobians(&self, p_c: &Vector3<f64>) -> Result<Projection, CameraError>;

    /// The unit bearing `f` (camera frame) of a pixel, with `project(f) = uv`; distortion is
    /// inverted iteratively to a round-trip error below `1e-10` px.
    fn lift(&self, uv: &Vector2<f64>) -> Result<Vector3<f64>, CameraError>;

    /// The point on the normalised image plane `(x/z, y/z)` of a pixel (pinhole bearing), for
    /// the geometry solvers that work in normalised coordinates. [`CameraError::OutsideDomain`]
    /// for bearings at or beyond 90° from the optical axis.
    fn pixel_to_normalized(&self, uv: &Vector2<f64>) -> Result<Vector2<f64>, CameraError> {
        let f = self.lift(uv)?;
        if f.z <= 1e-12 {
            return Err(CameraError::OutsideDomain {
                model: self.model_name(),
            });
        }
        Ok(Vector2::new(f.x / f.z, f.y / f.z))
    }

    /// The mean focal length `(fx + fy)/2` in pixels: the scale that converts a threshold in
    /// pixels to normalised image units (`τ_n = τ_px / f`). Models without a focal length
    /// ([`Scaramuzza`]) return their image scale at the centre.
    fn mean_focal_length(&self) -> f64 {
        let k = self.intrinsics();
        0.5 * (k[0] + k[1])
    }
}

/// A camera model whose projection is written once for `f64` and for jets; the basis of
/// [`CameraModel::project_with_jacobians`] and of the calibration factors.
pub trait ProjectionModel: CameraModel + Sized + Clone {
    /// Number of intrinsics.
    const NUM_INTRINSICS: usize;

    /// `uv = π(p; θ)` for intrinsics `θ` (length [`ProjectionModel::NUM_INTRINSICS`]);
    /// `None` outside the model's domain.
    fn project_generic<T: Scalar>(intrinsics: &[T], p: &[T; 3]) -> Option<[T; 2]>;

    /// Builds the camera from intrinsics in the model's order.
    fn from_intrinsics(intrinsics: &[f64], image_size: (u32, u32)) -> Result<Self, CameraError>;

    /// A start for calibration from a distortion-free pinhole estimate `(fx, fy, cx, cy)`.
    fn from_pinhole(fx: f64, fy: f64, cx: f64, cy: f64, image_size: (u32, u32)) -> Self;
}

/// Checks the count and finiteness of intrinsics and that the first two (focal lengths) are
/// non-zero.
pub(crate) fn check_intrinsics(
    model: &'static str,
    intrinsics: &[f64],
    expected: usize,
) -> Result<(), CameraError> {
    if intrinsics.len() != expected {
        return Err(CameraError::InvalidIntrinsics {
            model,
            message: format!("expected {expected} values, got {}", intrinsics.len()),
        });
    }
    if let Some(i) = intrinsics.iter().position(|v| !v.is_finite()) {
        return Err(CameraError::InvalidIntrinsics {
            model,
            message: format!("value {i} is not finite"),
        });
    }
    if intrinsics[0] == 0.0 || intrinsics[1] == 0.0 {
        return Err(CameraError::InvalidIntrinsics {
            model,
            message: "zero focal length".to_string(),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests;
