//! The speed-and-biases block of a visual-inertial state: `[v_wb, b_a, b_g]`.

use std::sync::Arc;

use nalgebra::Vector3;

use super::{check, BlockValue, ValueError};
use crate::Manifold;

/// The velocity and IMU biases of one frame, stored `[v_x, v_y, v_z, b_ax, b_ay, b_az, b_gx,
/// b_gy, b_gz]` (9, Euclidean; VINS-Mono's `para_SpeedBias`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SpeedBias {
    /// `v_wb`: velocity of the body in the world frame (m/s).
    pub v_wb: Vector3<f64>,
    /// `b_a`: accelerometer bias (m/s²).
    pub bias_accel: Vector3<f64>,
    /// `b_g`: gyroscope bias (rad/s).
    pub bias_gyro: Vector3<f64>,
}

impl SpeedBias {
    /// `(v_wb, b_a, b_g)`.
    pub fn new(v_wb: Vector3<f64>, bias_accel: Vector3<f64>, bias_gyro: Vector3<f64>) -> Self {
        Self {
            v_wb,
            bias_accel,
            bias_gyro,
        }
    }
}

impl BlockValue for SpeedBias {
    const SIZE: usize = 9;
    type Storage = [f64; 9];

    fn read(x: &[f64]) -> Result<Self, ValueError> {
        check(9, x)?;
        let v = |i: usize| Vector3::new(x[i], x[i + 1], x[i + 2]);
        Ok(Self::new(v(0), v(3), v(6)))
    }

    fn to_storage(&self) -> [f64; 9] {
        let (v, a, g) = (&self.v_wb, &self.bias_accel, &self.bias_gyro);
        [v.x, v.y, v.z, a.x, a.y, a.z, g.x, g.y, g.z]
    }

    fn manifold() -> Option<Arc<dyn Manifold>> {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn value_speed_bias_round_trip() {
        let sb = SpeedBias::new(
            Vector3::new(1.0, 2.0, 3.0),
            Vector3::new(0.1, 0.2, 0.3),
            Vector3::new(-0.01, 0.02, -0.03),
        );
        let s = sb.to_storage();
        assert_eq!(s, [1.0, 2.0, 3.0, 0.1, 0.2, 0.3, -0.01, 0.02, -0.03]);
        assert_eq!(SpeedBias::read(&s), Ok(sb));
        let mut bad = s;
        bad[8] = f64::INFINITY;
        assert_eq!(
            SpeedBias::read(&bad),
            Err(ValueError::NonFinite { index: 8 })
        );
        assert!(SpeedBias::manifold().is_none());
    }
}
