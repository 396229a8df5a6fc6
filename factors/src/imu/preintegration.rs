//! Midpoint IMU preintegration with error-state covariance and bias Jacobians (VINS-Mono's
//! `IntegrationBase`, GTSAM's `PreintegratedImuMeasurements`).

use nalgebra::{Matrix3, UnitQuaternion, Vector3};

use factorgraph::lie::{exp_so3, log_so3, right_jacobian_inverse_so3, right_jacobian_so3};

use super::params::{BodyMeasurement, SensorMounting};
use super::uncertainty::{hat_mul, sym_sum_abt, Matrix15, StepTransition, Uncertainty};
use super::{
    samples_between, BiasJacobians, ImuBias, ImuError, ImuSample, ImuState, PreintegratedDelta,
    PreintegrationParams, Timestamp, Vector15,
};

/// When to re-propagate instead of correcting to first order: a bias change larger than these
/// norms. The defaults are VINS-Mono's (`IMUFactor::Evaluate`): 0.10 m/s² and 0.01 rad/s.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct RelinearizationThresholds {
    /// Threshold on ‖δb_a‖ (m/s²).
    pub accel: f64,
    /// Threshold on ‖δb_g‖ (rad/s).
    pub gyro: f64,
}

impl Default for RelinearizationThresholds {
    fn default() -> Self {
        Self {
            accel: 0.10,
            gyro: 0.01,
        }
    }
}

impl RelinearizationThresholds {
    /// `true` when `bias` is farther from `linearization` than the thresholds.
    pub fn exceeded(&self, bias: &ImuBias, linearization: &ImuBias) -> bool {
        let d = bias.minus(linearization);
        d.accel.norm() > self.accel || d.gyro.norm() > self.gyro
    }
}

/// IMU preintegration between two frames `i` and `j` with the midpoint method (VINS-Mono's
/// `IntegrationBase`), biases held constant at their linearisation values over the interval.
///
/// **Deltas** in the first body frame `b_i` (for samples `k → k+1`, `Δt = t_{k+1} − t_k`, the
/// bias-free body-frame measurements `ω_k`, `a_k` of [`PreintegrationParams`],
/// `ω = ½(ω_k + ω_{k+1})`):
///
/// ```text
/// γ_{k+1} = γ_k ⊗ Exp(ω Δt)
/// ā       = ½(γ_k a_k + γ_{k+1} a_{k+1})
/// α_{k+1} = α_k + β_k Δt + ½ ā Δt²
/// β_{k+1} = β_k + ā Δt
/// ```
///
/// so that, with gravity `g_w` and `T = Σ Δt`,
/// `α = R_wbiᵀ(p_j − p_i − v_i T − ½ g_w T²)`, `β = R_wbiᵀ(v_j − v_i − g_w T)`, `γ = q_wbi⁻¹ ⊗ q_wbj`.
/// Time steps come from integer nanoseconds ([`Timestamp`]), so EuRoC's absolute timestamps are
/// used as they are.
///
/// **Error state** `[δα, δθ, δβ, δb_a, δb_g]` (rotation error a right perturbation
/// `γ ⊗ Exp(δθ)`), propagated as `P ← F P Fᵀ + G Q Gᵀ` and `J ← F J` (`J = ∂x/∂b` w.r.t. the
/// initial biases; `J(0) = I`). `F` and `G` are VINS-Mono's midpoint matrices with the
/// first-order rotation terms replaced by their exact values (`Exp(ω Δt)ᵀ` for `I − [ω]×Δt`,
/// `J_r(ω Δt) Δt` for `I Δt`), so that `J` is the exact derivative of the discrete
/// propagation; the products exploit that `F` is the identity plus a few 3×3 blocks (see the
/// `uncertainty` module). `Q` is documented on [`ImuNoise`](super::ImuNoise).
///
/// **The covariance of `[δα, δθ, δβ]` includes the bias random walk** inside the interval: the
/// bias noise enters `P`'s bias blocks at each step and reaches the motion blocks through `F`'s
/// bias columns (VINS-Mono's choice, and the one a 15-dimensional residual with bias rows
/// needs). GTSAM's `PreintegratedImuMeasurements` keeps a 9×9 motion covariance without it and
/// models the bias drift by a separate between-bias factor; `CombinedImuFactor` matches this.
///
/// **Bias correction** for `δb = b − b̄` ([`PreintegratedDelta::bias_corrected`]):
/// `α ≈ α + J_α,ba δb_a + J_α,bg δb_g`, `β ≈ β + J_β,ba δb_a + J_β,bg δb_g`,
/// `γ ≈ Exp(Log γ + J_r⁻¹(Log γ) J_γ,bg δb_g)` (the exponential map in the tangent coordinates
/// of `γ`, as GTSAM's tangent preintegration); past a threshold
/// [`update_linearization`](Self::update_linearization) re-propagates from the stored samples.
///
/// ```
/// use factors::imu::{ImuBias, ImuPreintegration, ImuSample, PreintegrationParams, Timestamp};
/// use nalgebra::Vector3;
/// let samples: Vec<ImuSample> = (0..=20)
///     .map(|k| ImuSample {
///         time: Timestamp::from_nanos(1_403_715_273_262_142_976 + 5_000_000 * k),
///         accel: Vector3::new(0.0, 0.0, 9.81),
///         gyro: Vector3::zeros(),
///     })
///     .collect();
/// let pre = ImuPreintegration::from_samples(
///     &samples, ImuBias::zero(), PreintegrationParams::default()).unwrap();
/// // At rest: α = −½ g T² in the body frame, i.e. +½·9.81·0.1² upwards.
/// assert!((pre.delta_position().z - 0.5 * 9.81 * 0.01).abs() < 1e-12);
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct ImuPreintegration {
    params: PreintegrationParams,
    mounting: SensorMounting,
    linearization_bias: ImuBias,
    samples: Vec<ImuSample>,
    /// The last sample in the body frame with the linearisation biases removed.
    last: BodyMeasurement,
    sum_dt: f64,
    delta_p: Vector3<f64>,
    delta_v: Vector3<f64>,
    delta_q: UnitQuaternion<f64>,
    /// The rotation matrix of `delta_q`.
    delta_r: Matrix3<f64>,
    uncertainty: Uncertainty,
}

impl ImuPreintegration {
    /// Starts a preintegration at `first` with linearisation biases `bias`.
    pub fn new(
        first: ImuSample,
        bias: ImuBias,
        params: PreintegrationParams,
    ) -> Result<Self, ImuError> {
        params.validate()?;
        let mounting = params.mounting();
        Ok(Self {
            params,
            mounting,
            linearization_bias: bias,
            samples: vec![first],
            last: mounting.correct(&first, &bias),
            sum_dt: 0.0,
            delta_p: Vector3::zeros(),
            delta_v: Vector3::zeros(),
            delta_q: UnitQuaternion::identity(),
            delta_r: Matrix3::identity(),
            uncertainty: Uncertainty::default(),
        })
    }

    /// Preintegrates all `samples` (at least two, strictly increasing times).
    pub fn from_samples(
        samples: &[ImuSample],
        bias: ImuBias,
        params: PreintegrationParams,
    ) -> Result<Self, ImuError> {
        let (Some(first), true) = (samples.first(), samples.len() >= 2) else {
            return Err(ImuError::TooFewSamples {
                count: samples.len(),
            });
        };
        let mut pre = Self::new(*first, bias, params)?;
        pre.samples.reserve(samples.len() - 1);
        for s in &samples[1..] {
            pre.push(*s)?;
        }
        Ok(pre)
    }

    /// Preintegrates the stream `samples` over `[start, end]` (end points interpolated, see
    /// [`samples_between`]).
    pub fn between(
        samples: &[ImuSample],
        start: Timestamp,
        end: Timestamp,
        bias: ImuBias,
        params: PreintegrationParams,
    ) -> Result<Self, ImuError> {
        let window = samples_between(samples, start, end)?;
        Self::from_samples(&window, bias, params)
    }

    /// Appends a sample and propagates deltas (and, unless disabled in the parameters,
    /// covariance and bias Jacobians) by one midpoint step. The time must be strictly after
    /// the previous sample's.
    pub fn push(&mut self, sample: ImuSample) -> Result<(), ImuError> {
        let prev_time = self.samples.last().map_or(sample.time, |s| s.time);
        if sample.time <= prev_time {
            return Err(ImuError::NonIncreasingTime {
                index: self.samples.len(),
            });
        }
        let dt = sample.time.seconds_since(prev_time);
        let next = self.mounting.correct(&sample, &self.linearization_bias);
        self.step(&next, dt);
        self.last = next;
        self.samples.push(sample);
        Ok(())
    }

    /// One midpoint step from `self.last` to `m1`.
    #[inline]
    fn step(&mut self, m1: &BodyMeasurement, dt: f64) {
        let m0 = &self.last;
        let theta = 0.5 * (m0.omega + m1.omega) * dt;
        let dq_step = exp_so3(&theta);
        let q0 = self.delta_q;
        let q1 = UnitQuaternion::new_normalize(q0.into_inner() * dq_step.into_inner());
        let r0 = self.delta_r;
        let r1 = q1.to_rotation_matrix().into_inner();
        let r0_a0 = r0 * m0.accel;
        let r1_a1 = r1 * m1.accel;
        let a_mid = 0.5 * (r0_a0 + r1_a1);

        if self.params.propagate_uncertainty {
            let f = self.transition(m0, m1, &r0, &r1, &r1_a1, &a_mid, &theta, dt);
            self.uncertainty.propagate(&f);
        }

        let dt2 = dt * dt;
        self.delta_p += self.delta_v * dt + 0.5 * a_mid * dt2;
        self.delta_v += a_mid * dt;
        self.delta_q = q1;
        self.delta_r = r1;
        self.sum_dt += dt;
    }

    /// The blocks of `F` and `Q` for one step (the `uncertainty` module), with the rotation
    /// error on the left.
    #[allow(clippy::too_many_arguments)]
    #[inline]
    fn transition(
        &self,
        m0: &BodyMeasurement,
        m1: &BodyMeasurement,
        r0: &Matrix3<f64>,
        r1: &Matrix3<f64>,
        r1_a1: &Vector3<f64>,
        a_mid: &Vector3<f64>,
        theta: &Vector3<f64>,
        dt: f64,
    ) -> StepTransition {
        // R₁ J_r(ωΔt): the step's rotation increment mapped to the left error.
        let m = r1 * right_jacobian_so3(theta);
        let b = -dt * m;
        // ∂ā/∂b_g along the rotation, ½Δt [R₁a₁]× R₁ J_r (each endpoint's noise gives half).
        let rot = (0.5 * dt) * hat_mul(r1_a1, &m);
        let da_dba = -0.5 * (r0 + r1);
        let n = &self.params.noise;
        let var_a = 2.0 * n.accel_noise_density * n.accel_noise_density / dt;
        let var_g = 2.0 * n.gyro_noise_density * n.gyro_noise_density / dt;
        let dt2 = dt * dt;
        // n_φ = ½B(n_g0 + n_g1); n_u = −½Δt(R₀ n_a0 + R₁ n_a1) + Δt(D₀ n_g0 + D₁ n_g1).
        let e = 0.5 * b;
        let q_tt = sym_sum_abt([(&e, &e)]) * (2.0 * var_g);
        let accel_noise = Matrix3::identity() * (0.5 * var_a * dt2);
        let (da_dbg, q_tu, q_uu) = match (m0.d_accel_d_omega, m1.d_accel_d_omega) {
            // Centripetal (lever-arm) path: with ω_k = ω_m − b_g − n_g,k and C_k = ∂a_k/∂ω_k,
            // ∂ā/∂n_g,k gains −½ R_k C_k.
            (Some(c0), Some(c1)) => {
                let (l0, l1) = (-0.5 * (r0 * c0), -0.5 * (r1 * c1));
                let (d0, d1) = (0.5 * rot + l0, 0.5 * rot + l1);
                (
                    rot + l0 + l1,
                    (var_g * dt) * (e * (d0 + d1).transpose()),
                    accel_noise + sym_sum_abt([(&d0, &d0), (&d1, &d1)]) * (var_g * dt2),
                )
            }
            _ => {
                let d = 0.5 * rot;
                (
                    rot,
                    (var_g * dt) * (e * rot.transpose()),
                    accel_noise + sym_sum_abt([(&d, &d)]) * (2.0 * var_g * dt2),
                )
            }
        };
        StepTransition {
            dt,
            b,
            u_phi: -dt * a_mid,
            u_ba: dt * da_dba,
            u_bg: dt * da_dbg,
            q_tt,
            q_tu,
            q_uu,
            var_ba: n.accel_random_walk * n.accel_random_walk * dt,
            var_bg: n.gyro_random_walk * n.gyro_random_walk * dt,
        }
    }

    /// Re-propagates from the stored samples with new linearisation biases.
    pub fn repropagate(&mut self, bias: ImuBias) {
        self.linearization_bias = bias;
        self.sum_dt = 0.0;
        self.delta_p = Vector3::zeros();
        self.delta_v = Vector3::zeros();
        self.delta_q = UnitQuaternion::identity();
        self.delta_r = Matrix3::identity();
        self.uncertainty = Uncertainty::default();
        let Some(first) = self.samples.first() else {
            return;
        };
        self.last = self.mounting.correct(first, &bias);
        for k in 1..self.samples.len() {
            let (t0, s1) = (self.samples[k - 1].time, self.samples[k]);
            let next = self.mounting.correct(&s1, &bias);
            self.step(&next, s1.time.seconds_since(t0));
            self.last = next;
        }
    }

    /// Re-propagates (and returns `true`) when `bias` moved from the linearisation point by more
    /// than the thresholds; otherwise keeps the first-order correction and returns `false`.
    pub fn update_linearization(
        &mut self,
        bias: &ImuBias,
        thresholds: &RelinearizationThresholds,
    ) -> bool {
        let moved = thresholds.exceeded(bias, &self.linearization_bias);
        if moved {
            self.repropagate(*bias);
        }
        moved
    }

    /// The preintegrated measurement: deltas, bias Jacobians, covariance (biases in the sensor
    /// frame) and gravity — everything a factor needs, without the samples.
    pub fn delta(&self) -> PreintegratedDelta {
        let u = &self.uncertainty;
        let to_sensor = |m| self.mounting.sensor_bias_block(m);
        let gamma_gyro = to_sensor(u.right_gamma_gyro(&self.delta_r));
        PreintegratedDelta {
            sum_dt: self.sum_dt,
            alpha: self.delta_p,
            beta: self.delta_v,
            gamma: self.delta_q,
            linearization_bias: self.linearization_bias,
            jacobians: BiasJacobians {
                alpha_accel: to_sensor(u.j_pa),
                alpha_gyro: to_sensor(u.j_pg),
                beta_accel: to_sensor(u.j_va),
                beta_gyro: to_sensor(u.j_vg),
                gamma_gyro,
                gamma_tangent_gyro: right_jacobian_inverse_so3(&log_so3(&self.delta_q))
                    * gamma_gyro,
            },
            covariance: u.covariance(&self.delta_r, to_sensor),
            gravity: self.params.gravity,
        }
    }

    /// Predicts the state at `t_j` from the state at `t_i` (see [`PreintegratedDelta::predict`]).
    pub fn predict(&self, state_i: &ImuState) -> ImuState {
        self.delta().predict(state_i, &self.params.gravity)
    }

    /// The unwhitened 15-dimensional residual between two states (see
    /// [`ImuFactor`](super::ImuFactor)).
    pub fn residual(&self, state_i: &ImuState, state_j: &ImuState) -> Vector15 {
        self.delta().error(state_i, state_j, &self.params.gravity)
    }

    /// Position delta `α` at the linearisation biases.
    pub fn delta_position(&self) -> Vector3<f64> {
        self.delta_p
    }

    /// Velocity delta `β` at the linearisation biases.
    pub fn delta_velocity(&self) -> Vector3<f64> {
        self.delta_v
    }

    /// Rotation delta `γ = q_bi_bj` at the linearisation biases.
    pub fn delta_rotation(&self) -> UnitQuaternion<f64> {
        self.delta_q
    }

    /// The integrated time `T = t_last − t_first` (s).
    pub fn sum_dt(&self) -> f64 {
        self.sum_dt
    }

    /// Covariance `P` of the error state `[δα, δθ, δβ, δb_a, δb_g]` (zero when the parameters
    /// disable uncertainty propagation).
    pub fn covariance(&self) -> Matrix15 {
        self.uncertainty
            .covariance(&self.delta_r, |m| self.mounting.sensor_bias_block(m))
    }

    /// The linearisation biases `b̄`.
    pub fn linearization_bias(&self) -> ImuBias {
        self.linearization_bias
    }

    /// The stored samples (first to last).
    pub fn samples(&self) -> &[ImuSample] {
        &self.samples
    }

    /// The parameters.
    pub fn params(&self) -> &PreintegrationParams {
        &self.params
    }
}
