//! A full inertial state: pose, velocity and biases of the body in the world.

use nalgebra::{UnitQuaternion, Vector3};

use factorgraph::lie::Se3;

use super::{storage, ImuBias};

/// A full inertial state of the body `b` in the world `w`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuState {
    /// Position of the body in the world.
    pub p_wb: Vector3<f64>,
    /// Orientation of the body in the world (body to world).
    pub q_wb: UnitQuaternion<f64>,
    /// Velocity of the body in the world frame.
    pub v_wb: Vector3<f64>,
    /// Accelerometer bias.
    pub bias_accel: Vector3<f64>,
    /// Gyroscope bias.
    pub bias_gyro: Vector3<f64>,
}

impl Default for ImuState {
    fn default() -> Self {
        Self {
            p_wb: Vector3::zeros(),
            q_wb: UnitQuaternion::identity(),
            v_wb: Vector3::zeros(),
            bias_accel: Vector3::zeros(),
            bias_gyro: Vector3::zeros(),
        }
    }
}

impl ImuState {
    /// The pose `T_wb`.
    pub fn pose(&self) -> Se3 {
        Se3::new(self.q_wb, self.p_wb)
    }

    /// The biases.
    pub fn bias(&self) -> ImuBias {
        ImuBias {
            accel: self.bias_accel,
            gyro: self.bias_gyro,
        }
    }

    /// The state from a pose, a velocity and biases.
    pub fn from_parts(pose: &Se3, v_wb: Vector3<f64>, bias: &ImuBias) -> Self {
        Self {
            p_wb: pose.translation,
            q_wb: pose.rotation,
            v_wb,
            bias_accel: bias.accel,
            bias_gyro: bias.gyro,
        }
    }

    /// The pose block `[p_wb, q_wb (x, y, z, w)]` (the layout of `Se3Manifold`).
    pub fn pose_block(&self) -> [f64; 7] {
        storage::write_pose(&self.pose())
    }

    /// The speed-bias block `[v_wb, b_a, b_g]`.
    pub fn speed_bias_block(&self) -> [f64; 9] {
        storage::write_speed_bias(&self.v_wb, &self.bias())
    }

    /// Reads a pose block (≥ 7 values) and a speed-bias block (≥ 9 values); `None` for a zero or
    /// non-finite quaternion or too short slices.
    pub fn from_blocks(pose: &[f64], speed_bias: &[f64]) -> Option<Self> {
        let pose = storage::read_pose(pose)?;
        let (v, bias) = storage::read_speed_bias(speed_bias)?;
        Some(Self::from_parts(&pose, v, &bias))
    }
}
