//! A full inertial state: pose, velocity and biases of the body in the world.

use nalgebra::Vector3;

use factorgraph::lie::Se3;

use super::{storage, ImuBias};

/// A full inertial state of the body `b` in the world `w`: the pose `T_wb`, the velocity `v_wb`
/// and the IMU biases (VINS-Mono's `Ps, Rs, Vs, Bas, Bgs` of one frame).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ImuState {
    /// `T_wb`: pose of the body in the world (body to world; `t_wb.translation` is `p_wb`,
    /// `t_wb.rotation` is `q_wb`).
    pub t_wb: Se3,
    /// `v_wb`: velocity of the body in the world frame (m/s).
    pub v_wb: Vector3<f64>,
    /// Accelerometer and gyroscope biases.
    pub bias: ImuBias,
}

impl ImuState {
    /// The state from a pose `T_wb`, a velocity `v_wb` and biases.
    pub fn new(t_wb: Se3, v_wb: Vector3<f64>, bias: ImuBias) -> Self {
        Self { t_wb, v_wb, bias }
    }

    /// The pose block `[p_wb, q_wb (x, y, z, w)]` (the layout of `Se3Manifold`).
    pub fn pose_block(&self) -> [f64; 7] {
        storage::write_pose(&self.t_wb)
    }

    /// The speed-bias block `[v_wb, b_a, b_g]`.
    pub fn speed_bias_block(&self) -> [f64; 9] {
        storage::write_speed_bias(&self.v_wb, &self.bias)
    }

    /// Reads a pose block (≥ 7 values) and a speed-bias block (≥ 9 values); `None` for a zero or
    /// non-finite quaternion or too short slices.
    pub fn from_blocks(pose: &[f64], speed_bias: &[f64]) -> Option<Self> {
        let t_wb = storage::read_pose(pose)?;
        let (v_wb, bias) = storage::read_speed_bias(speed_bias)?;
        Some(Self::new(t_wb, v_wb, bias))
    }
}
