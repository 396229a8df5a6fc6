//! From pixels to the geometry's correspondences: the bearings of matched pixels through
//! their cameras, and a RANSAC threshold in pixels for those cameras.
//!
//! The two-view estimators ([`EssentialEstimator`](super::EssentialEstimator)) take a slice of
//! correspondences `(x1, x2)` of bearings in camera 1 and camera 2. A pixel `uv` of a
//! calibrated camera becomes its unit bearing `f = lift(uv)` ([`CameraModel::lift`], the
//! distortion inverted iteratively), valid for every model (pinhole, fisheye, omnidirectional);
//! the Sampson residual of the estimator lives on the normalised image plane, so its pixel
//! threshold is `τ = px / f̄` with the mean focal length `f̄ = (fx + fy)/2` of the camera.

use super::error::{GeometryError, Result};
use super::essential::BearingPair;
use super::ransac::InlierThreshold;
use crate::camera::CameraModel;
use nalgebra::Vector2;

/// The bearing correspondences `(lift₁(uv1), lift₂(uv2))` of matched pixels `(uv1, uv2)` seen
/// by `camera1` and `camera2` (the same camera for a monocular sequence): the data of
/// [`EssentialEstimator`](super::EssentialEstimator).
///
/// Errors: [`GeometryError::InvalidInput`] naming the first pixel that a camera cannot lift
/// (outside its domain, non-finite).
pub fn bearing_pairs(
    camera1: &dyn CameraModel,
    camera2: &dyn CameraModel,
    pixels: &[(Vector2<f64>, Vector2<f64>)],
) -> Result<Vec<BearingPair>> {
    pixels
        .iter()
        .map(|(a, b)| match (camera1.lift(a), camera2.lift(b)) {
            (Ok(f1), Ok(f2)) => Ok((f1, f2)),
            _ => Err(GeometryError::InvalidInput(
                "a pixel cannot be lifted to a bearing by its camera (outside the model's domain or non-finite)",
            )),
        })
        .collect()
}

/// The inlier threshold of `px` pixels for residuals on the normalised image plane of
/// `camera`: [`InlierThreshold::Pixels`] with the camera's mean focal length.
pub fn pixel_threshold(px: f64, camera: &dyn CameraModel) -> InlierThreshold {
    InlierThreshold::Pixels {
        px,
        focal: camera.mean_focal_length(),
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::super::essential::tests::{pose_errors, two_view};
    use super::super::ransac::{ransac, RansacOptions};
    use super::super::test_util::rng;
    use super::super::EssentialEstimator;
    use super::*;

    #[test]
    fn pixels_through_a_distorted_camera_give_the_pose() {
        // EuRoC cam0's intrinsics and distortion.
        let camera = crate::render::euroc_cam0().unwrap().0;
        let mut r = rng(57);
        let (t21, x1, x2) = two_view(&mut r, 60, 0.0, 1.0);
        let pixels: Vec<_> = x1
            .iter()
            .zip(&x2)
            .map(|(a, b)| (camera.project(a).unwrap(), camera.project(b).unwrap()))
            .collect();
        let data = bearing_pairs(&camera, &camera, &pixels).unwrap();
        for ((f1, f2), (a, b)) in data.iter().zip(x1.iter().zip(&x2)) {
            assert!((f1 - a.normalize()).norm() < 1e-9 && (f2 - b.normalize()).norm() < 1e-9);
        }
        let threshold = pixel_threshold(1.0, &camera);
        let res = ransac(
            &EssentialEstimator,
            &data,
            &RansacOptions {
                threshold,
                ..RansacOptions::default()
            },
        )
        .unwrap();
        assert_eq!(res.threshold, 1.0 / (0.5 * (458.654 + 457.296)));
        assert_eq!(res.num_inliers, 60);
        let (er, et) = pose_errors(&res.model.pose.unwrap(), &t21);
        assert!(er < 1e-8 && et < 1e-8, "{er} {et}");
        let bad = [(Vector2::new(f64::NAN, 0.0), Vector2::new(1.0, 1.0))];
        assert!(matches!(
            bearing_pairs(&camera, &camera, &bad),
            Err(GeometryError::InvalidInput(_))
        ));
    }
}
