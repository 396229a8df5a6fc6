//! The accelerometer and gyroscope biases as one value (GTSAM's `imuBias::ConstantBias`).

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// Accelerometer and gyroscope biases in the sensor frame (the body frame when
/// [`PreintegrationParams::body_from_sensor`](super::PreintegrationParams) is the identity).
///
/// Named fields keep the two 3-vectors from being swapped silently:
///
/// ```
/// use factors::imu::ImuBias;
/// use nalgebra::Vector3;
/// let b = ImuBias { accel: Vector3::new(-0.02, 0.1, 0.08), gyro: Vector3::new(-0.002, 0.02, 0.08) };
/// assert_eq!(ImuBias::default().accel, Vector3::zeros());
/// # let _ = b;
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ImuBias {
    /// Accelerometer bias `b_a` (m/s²).
    pub accel: Vector3<f64>,
    /// Gyroscope bias `b_g` (rad/s).
    pub gyro: Vector3<f64>,
}

impl ImuBias {
    /// Zero biases.
    pub fn zero() -> Self {
        Self::default()
    }

    /// `self − other`, blockwise.
    pub fn minus(&self, other: &ImuBias) -> ImuBias {
        ImuBias {
            accel: self.accel - other.accel,
            gyro: self.gyro - other.gyro,
        }
    }
}
