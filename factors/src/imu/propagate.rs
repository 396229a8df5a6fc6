//! IMU-rate state propagation in the world frame (VINS-Mono's `fastPredict`).

use nalgebra::{UnitQuaternion, Vector3};

use factorgraph::lie::{exp_so3, Se3};

use super::params::{BodyMeasurement, SensorMounting};
use super::{ImuSample, ImuState, PreintegrationParams, Timestamp};

/// One midpoint step of `state` between two bias-free body-frame measurements.
fn step(
    state: &ImuState,
    m0: &BodyMeasurement,
    m1: &BodyMeasurement,
    gravity: &Vector3<f64>,
    dt: f64,
) -> ImuState {
    let w = 0.5 * (m0.omega + m1.omega);
    let q0 = state.t_wb.rotation;
    let q1 = UnitQuaternion::new_normalize((q0 * exp_so3(&(w * dt))).into_inner());
    let a = 0.5 * (q0 * m0.accel + q1 * m1.accel) + gravity;
    let p1 = state.t_wb.translation + state.v_wb * dt + 0.5 * a * dt * dt;
    ImuState::new(Se3::new(q1, p1), state.v_wb + a * dt, state.bias)
}

/// Propagates `state` from sample `s0` to sample `s1` with the midpoint method in the world frame
/// (biases constant; `ω_k`, `a_k` the bias-free body-frame measurements of
/// [`PreintegrationParams`]):
///
/// ```text
/// ω = ½(ω₀ + ω₁),  q' = q ⊗ Exp(ω Δt)
/// ā = ½(q a₀ + q' a₁) + g_w
/// p' = p + v Δt + ½ ā Δt²,  v' = v + ā Δt
/// ```
pub fn propagate_state(
    state: &ImuState,
    s0: &ImuSample,
    s1: &ImuSample,
    params: &PreintegrationParams,
) -> ImuState {
    let mounting = params.mounting();
    let bias = state.bias;
    step(
        state,
        &mounting.correct(s0, &bias),
        &mounting.correct(s1, &bias),
        &params.gravity,
        s1.time.seconds_since(s0.time),
    )
}

/// Streams IMU samples into a state estimate for IMU-rate output (VINS-Mono's `fastPredict`
/// between optimisations).
///
/// ```
/// use factors::imu::{ImuPropagator, ImuSample, ImuState, PreintegrationParams, Timestamp};
/// use nalgebra::Vector3;
/// let hover = |k: i64| ImuSample {
///     time: Timestamp::from_nanos(5_000_000 * k),
///     accel: Vector3::new(0.0, 0.0, 9.81),
///     gyro: Vector3::zeros(),
/// };
/// let mut prop = ImuPropagator::new(ImuState::default(), hover(0), PreintegrationParams::default());
/// for k in 1..=200 {
///     prop.push(&hover(k));
/// }
/// assert!(prop.state().t_wb.translation.norm() < 1e-12);
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct ImuPropagator {
    state: ImuState,
    last: ImuSample,
    params: PreintegrationParams,
    mounting: SensorMounting,
}

impl ImuPropagator {
    /// Starts at `state`, valid at the time of `sample`.
    pub fn new(state: ImuState, sample: ImuSample, params: PreintegrationParams) -> Self {
        Self {
            state,
            last: sample,
            mounting: params.mounting(),
            params,
        }
    }

    /// Resets the state (e.g. after an optimisation) at the time of the last sample.
    pub fn reset(&mut self, state: ImuState) {
        self.state = state;
    }

    /// Propagates to `sample`; samples not after the last one are ignored.
    pub fn push(&mut self, sample: &ImuSample) -> &ImuState {
        if sample.time > self.last.time {
            let bias = self.state.bias;
            self.state = step(
                &self.state,
                &self.mounting.correct(&self.last, &bias),
                &self.mounting.correct(sample, &bias),
                &self.params.gravity,
                sample.time.seconds_since(self.last.time),
            );
            self.last = *sample;
        }
        &self.state
    }

    /// The current state.
    pub fn state(&self) -> &ImuState {
        &self.state
    }

    /// Time of the current state.
    pub fn time(&self) -> Timestamp {
        self.last.time
    }
}
