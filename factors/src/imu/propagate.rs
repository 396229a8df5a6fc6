//! IMU-rate state propagation (VINS-Mono's `fastPredict`).

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use factorgraph::lie::exp_so3;

use super::ImuSample;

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
    /// The pose block `[p_wb, q_wb (x, y, z, w)]` (the layout of `Se3Manifold`).
    pub fn pose_block(&self) -> [f64; 7] {
        let q = self.q_wb.quaternion();
        [self.p_wb.x, self.p_wb.y, self.p_wb.z, q.i, q.j, q.k, q.w]
    }

    /// The speed-bias block `[v_wb, b_a, b_g]`.
    pub fn speed_bias_block(&self) -> [f64; 9] {
        let mut out = [0.0; 9];
        out[..3].copy_from_slice(self.v_wb.as_slice());
        out[3..6].copy_from_slice(self.bias_accel.as_slice());
        out[6..].copy_from_slice(self.bias_gyro.as_slice());
        out
    }

    /// Reads a pose block (≥ 7 values) and a speed-bias block (≥ 9 values); `None` for a zero or
    /// non-finite quaternion or too short slices.
    pub fn from_blocks(pose: &[f64], speed_bias: &[f64]) -> Option<Self> {
        if pose.len() < 7 || speed_bias.len() < 9 {
            return None;
        }
        let q = Quaternion::new(pose[6], pose[3], pose[4], pose[5]);
        let n = q.norm();
        if !(n > 0.0 && n.is_finite()) {
            return None;
        }
        Some(Self {
            p_wb: Vector3::new(pose[0], pose[1], pose[2]),
            q_wb: UnitQuaternion::new_unchecked(q / n),
            v_wb: Vector3::new(speed_bias[0], speed_bias[1], speed_bias[2]),
            bias_accel: Vector3::new(speed_bias[3], speed_bias[4], speed_bias[5]),
            bias_gyro: Vector3::new(speed_bias[6], speed_bias[7], speed_bias[8]),
        })
    }
}

/// Propagates `state` from sample `s0` to sample `s1` with the midpoint method in the world frame
/// (biases constant):
///
/// ```text
/// ω = ½(ω₀ + ω₁) − b_g,  q' = q ⊗ Exp(ω Δt)
/// ā = ½(q (a₀ − b_a) + q' (a₁ − b_a)) + g_w
/// p' = p + v Δt + ½ ā Δt²,  v' = v + ā Δt
/// ```
pub fn propagate_state(
    state: &ImuState,
    s0: &ImuSample,
    s1: &ImuSample,
    gravity: &Vector3<f64>,
) -> ImuState {
    let dt = s1.t - s0.t;
    let w = 0.5 * (s0.gyro + s1.gyro) - state.bias_gyro;
    let q1 = UnitQuaternion::new_normalize((state.q_wb * exp_so3(&(w * dt))).into_inner());
    let a = 0.5 * (state.q_wb * (s0.accel - state.bias_accel) + q1 * (s1.accel - state.bias_accel))
        + gravity;
    ImuState {
        p_wb: state.p_wb + state.v_wb * dt + 0.5 * a * dt * dt,
        q_wb: q1,
        v_wb: state.v_wb + a * dt,
        bias_accel: state.bias_accel,
        bias_gyro: state.bias_gyro,
    }
}

/// Streams IMU samples into a state estimate for IMU-rate output (VINS-Mono's `fastPredict`
/// between optimisations).
///
/// ```
/// use factors::imu::{ImuPropagator, ImuSample, ImuState, DEFAULT_GRAVITY};
/// use nalgebra::Vector3;
/// let hover = |t| ImuSample::new(t, Vector3::new(0.0, 0.0, 9.81), Vector3::zeros());
/// let mut prop = ImuPropagator::new(ImuState::default(), hover(0.0), DEFAULT_GRAVITY);
/// for k in 1..=200 {
///     prop.push(&hover(0.005 * k as f64));
/// }
/// assert!(prop.state().p_wb.norm() < 1e-12);
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct ImuPropagator {
    state: ImuState,
    last: ImuSample,
    gravity: Vector3<f64>,
}

impl ImuPropagator {
    /// Starts at `state`, valid at the time of `sample`.
    pub fn new(state: ImuState, sample: ImuSample, gravity: Vector3<f64>) -> Self {
        Self {
            state,
            last: sample,
            gravity,
        }
    }

    /// Resets the state (e.g. after an optimisation) at the time of the last sample.
    pub fn reset(&mut self, state: ImuState) {
        self.state = state;
    }

    /// Propagates to `sample`; samples not after the last one are ignored.
    pub fn push(&mut self, sample: &ImuSample) -> &ImuState {
        if sample.t > self.last.t {
            self.state = propagate_state(&self.state, &self.last, sample, &self.gravity);
            self.last = *sample;
        }
        &self.state
    }

    /// The current state.
    pub fn state(&self) -> &ImuState {
        &self.state
    }

    /// Time of the current state [s].
    pub fn time(&self) -> f64 {
        self.last.t
    }
}
