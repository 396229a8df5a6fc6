//! [`Camera`]: one of the supported models, as read from a calibration file.

use super::{CameraError, CameraModel, KannalaBrandt, Mei, PinholeRadtan, Projection, Scaramuzza};
use nalgebra::{Vector2, Vector3};
use serde::{Deserialize, Serialize};

/// A camera of any supported model (what the calibration-file readers return).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Camera {
    /// Pinhole with radial-tangential distortion.
    PinholeRadtan(PinholeRadtan),
    /// Kannala–Brandt equidistant fisheye.
    KannalaBrandt(KannalaBrandt),
    /// MEI unified projection.
    Mei(Mei),
    /// Scaramuzza (OCamCalib) omnidirectional polynomial model.
    Scaramuzza(Scaramuzza),
}

impl Camera {
    fn inner(&self) -> &dyn CameraModel {
        match self {
            Camera::PinholeRadtan(c) => c,
            Camera::KannalaBrandt(c) => c,
            Camera::Mei(c) => c,
            Camera::Scaramuzza(c) => c,
        }
    }
}

impl CameraModel for Camera {
    fn model_name(&self) -> &'static str {
        self.inner().model_name()
    }

    fn image_size(&self) -> (u32, u32) {
        self.inner().image_size()
    }

    fn intrinsics(&self) -> &[f64] {
        self.inner().intrinsics()
    }

    fn intrinsic_names(&self) -> &'static [&'static str] {
        self.inner().intrinsic_names()
    }

    fn project(&self, p_c: &Vector3<f64>) -> Result<Vector2<f64>, CameraError> {
        self.inner().project(p_c)
    }

    fn project_with_jacobians(&self, p_c: &Vector3<f64>) -> Result<Projection, CameraError> {
        self.inner().project_with_jacobians(p_c)
    }

    fn lift(&self, uv: &Vector2<f64>) -> Result<Vector3<f64>, CameraError> {
        self.inner().lift(uv)
    }

    fn mean_focal_length(&self) -> f64 {
        self.inner().mean_focal_length()
    }
}
