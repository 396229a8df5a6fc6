//! The EuRoC MAV cam0 camera the renderer writes sequences for by default.

use crate::camera::{Camera, CameraError, PinholeRadtan};
use crate::dataset::CameraCalibration;
use crate::estimator::EstimatorConfig;

/// EuRoC cam0 (the V1_01 calibration of its `sensor.yaml`: pinhole with radial-tangential
/// distortion, 752×480 at 20 Hz) as a camera model and as the sequence calibration, with
/// `T_bc` as in VINS-Mono's `euroc_config.yaml` (the estimator's default). The constant
/// intrinsics are valid, so the error does not occur in practice.
pub fn euroc_cam0() -> Result<(Camera, CameraCalibration), CameraError> {
    let (fx, fy, cx, cy) = (458.654, 457.296, 367.215, 248.375);
    let dist = [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05];
    let camera = PinholeRadtan::new(
        fx,
        fy,
        cx,
        cy,
        [dist[0], dist[1], dist[2], dist[3], 0.0],
        (752, 480),
    )?;
    let calib = CameraCalibration {
        camera: factors::vision::PinholeCamera::new(fx, fy, cx, cy),
        distortion: dist,
        resolution: [752, 480],
        t_bc: EstimatorConfig::default().t_bc,
        rate_hz: 20.0,
    };
    Ok((Camera::PinholeRadtan(camera), calib))
}
