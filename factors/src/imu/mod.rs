//! IMU preintegration and the IMU factor (VINS-Mono's `IntegrationBase` and `IMUFactor`, in
//! GTSAM's layering: `PreintegrationParams` → `PreintegratedImuMeasurements` → `ImuFactor`).
//!
//! - [`PreintegrationParams`]: noise densities ([`ImuNoise`]), gravity and the sensor mounting
//!   `body_from_sensor` (GTSAM's `body_P_sensor`), and whether to propagate the uncertainty;
//! - [`ImuSample`] at an integer-nanosecond [`Timestamp`], biases as one [`ImuBias`];
//! - [`ImuPreintegration`]: midpoint preintegration between two frames, with covariance and
//!   bias Jacobians propagated in 3×3 blocks, and re-propagation;
//! - [`PreintegratedDelta`]: the preintegrated measurement with its bias correction
//!   (exponential map for the rotation), error and Jacobians — a leaf the factor reads;
//! - [`ImuFactor`] / [`ImuGravityFactor`]: the 15-dimensional residual between the `[p, q]`
//!   pose and `[v, b_a, b_g]` speed-bias blocks of two frames, reading their delta through a
//!   [`SharedPreintegration`] that can be re-linearised in place when the bias estimate moves,
//!   before every evaluation, by an [`ImuRelinearization`] evaluation callback;
//! - [`ImuState`], [`propagate_state`] and [`ImuPropagator`]: IMU-rate state propagation.
//!
//! Frames: `w` world (gravity `g_w`, by default [`DEFAULT_GRAVITY`] `= [0, 0, −9.81]`), `b` body,
//! `s` the IMU sensor (= `b` by default). A pose block is `T_wb` stored
//! `[p_wb, q_wb (x, y, z, w)]`; a speed-bias block is `[v_wb (world frame), b_a, b_g]`. Module
//! dependencies run one way: `relinearization`, `factor` → `shared` → `preintegration` → `delta`.

mod bias;
mod delta;
mod error;
mod factor;
mod noise;
mod params;
mod preintegration;
mod propagate;
mod relinearization;
mod sample;
mod shared;
mod state;
mod storage;
mod time;
mod uncertainty;

pub use bias::ImuBias;
pub use delta::{BiasJacobians, CorrectedDeltas, PreintegratedDelta, ResidualJacobians, Vector15};
pub use error::ImuError;
pub use factor::{ImuFactor, ImuGravityFactor};
pub use noise::ImuNoise;
pub use params::PreintegrationParams;
pub use preintegration::{ImuPreintegration, RelinearizationThresholds};
pub use propagate::{propagate_state, ImuPropagator};
pub use relinearization::ImuRelinearization;
pub use sample::{samples_between, ImuSample};
pub use shared::SharedPreintegration;
pub use state::ImuState;
pub use time::Timestamp;
pub use uncertainty::{Matrix15, O_BA, O_BG, O_P, O_R, O_V};

use nalgebra::Vector3;

/// The default gravity vector in the world frame, `[0, 0, −9.81]` m/s² (z up).
pub const DEFAULT_GRAVITY: Vector3<f64> = Vector3::new(0.0, 0.0, -9.81);
