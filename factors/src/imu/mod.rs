//! IMU preintegration and the IMU factor (VINS-Mono's `IntegrationBase` and `IMUFactor`).
//!
//! - [`ImuNoise`]: continuous-time noise densities and their discretisation;
//! - [`ImuPreintegration`]: midpoint preintegration of [`ImuSample`]s between two frames, with
//!   covariance, bias Jacobian, first-order bias correction and re-propagation;
//! - [`ImuFactor`] / [`ImuGravityFactor`]: the 15-dimensional residual between the
//!   `[p, q]` pose and `[v, b_a, b_g]` speed-bias blocks of two frames, with analytic
//!   tangent-space Jacobians for [`Se3Manifold::decoupled`](factorgraph::manifold::Se3Manifold);
//! - [`ImuState`], [`propagate_state`] and [`ImuPropagator`]: IMU-rate state propagation.
//!
//! Frames: `w` world (gravity `g_w`, by default [`DEFAULT_GRAVITY`] `= [0, 0, −9.81]`), `b` body
//! = IMU. A pose block is `T_wb` stored `[p_wb, q_wb (x, y, z, w)]`; a speed-bias block is
//! `[v_wb (world frame), b_a, b_g]`.

mod factor;
mod noise;
mod preintegration;
mod propagate;

pub use factor::{ImuFactor, ImuGravityFactor};
pub use noise::ImuNoise;
pub use preintegration::{
    samples_between, ImuPreintegration, ImuSample, Matrix15, PreintegratedDeltas, Vector15, O_BA,
    O_BG, O_P, O_R, O_V,
};
pub use propagate::{propagate_state, ImuPropagator, ImuState};

use nalgebra::Vector3;

/// The default gravity vector in the world frame, `[0, 0, −9.81]` m/s² (z up).
pub const DEFAULT_GRAVITY: Vector3<f64> = Vector3::new(0.0, 0.0, -9.81);

/// Errors of IMU preintegration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ImuError {
    /// Fewer than two samples.
    #[error("need at least two IMU samples, got {count}")]
    TooFewSamples {
        /// Number of samples given.
        count: usize,
    },
    /// A sample's time is not after the previous one's.
    #[error("IMU sample {index} is not later than the previous sample")]
    NonIncreasingTime {
        /// Index of the offending sample.
        index: usize,
    },
    /// A noise density is negative or not finite.
    #[error("IMU noise densities must be finite and non-negative")]
    InvalidNoise,
    /// The covariance is not positive definite (e.g. zero noise), so it cannot whiten.
    #[error("preintegration covariance is not positive definite")]
    NotPositiveDefinite,
    /// The sample stream does not cover the requested interval.
    #[error("IMU samples do not cover the interval [{start}, {end}]")]
    IntervalNotCovered {
        /// Start of the interval [s].
        start: f64,
        /// End of the interval [s].
        end: f64,
    },
}
