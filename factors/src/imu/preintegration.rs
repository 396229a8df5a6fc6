//! Midpoint IMU preintegration with error-state covariance and bias Jacobians (VINS-Mono's
//! `IntegrationBase`).

use nalgebra::{Matrix3, SMatrix, SVector, UnitQuaternion, Vector3};

use factorgraph::lie::{exp_so3, hat, right_jacobian_so3};

use super::{ImuError, ImuNoise, ImuState};

/// 15×15 matrices of the error state `[δα, δθ, δβ, δb_a, δb_g]`.
pub type Matrix15 = SMatrix<f64, 15, 15>;
/// 15-vectors of the error state / IMU residual.
pub type Vector15 = SVector<f64, 15>;

/// Offset of the position block `α` in the 15-dimensional error state and residual.
pub const O_P: usize = 0;
/// Offset of the rotation block `γ` (a rotation vector, right perturbation).
pub const O_R: usize = 3;
/// Offset of the velocity block `β`.
pub const O_V: usize = 6;
/// Offset of the accelerometer-bias block.
pub const O_BA: usize = 9;
/// Offset of the gyroscope-bias block.
pub const O_BG: usize = 12;

/// One IMU measurement in the body (IMU) frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuSample {
    /// Time [s] (any origin; only differences are used).
    pub t: f64,
    /// Specific force `a_m = R_wbᵀ(a_w − g_w) + b_a + n_a` [m/s²].
    pub accel: Vector3<f64>,
    /// Angular rate `ω_m = ω_b + b_g + n_g` [rad/s].
    pub gyro: Vector3<f64>,
}

impl ImuSample {
    /// A sample at time `t` [s].
    pub fn new(t: f64, accel: Vector3<f64>, gyro: Vector3<f64>) -> Self {
        Self { t, accel, gyro }
    }

    /// Linear interpolation between `a` and `b` at time `t` (`a.t ≤ t ≤ b.t`).
    pub fn interpolate(a: &ImuSample, b: &ImuSample, t: f64) -> ImuSample {
        let span = b.t - a.t;
        let s = if span > 0.0 { (t - a.t) / span } else { 0.0 };
        ImuSample {
            t,
            accel: a.accel + (b.accel - a.accel) * s,
            gyro: a.gyro + (b.gyro - a.gyro) * s,
        }
    }
}

/// The samples covering `[t_start, t_end]` of a time-sorted stream, with the end points linearly
/// interpolated (as VINS-Mono does at image times): the first returned sample is at `t_start`,
/// the last at `t_end`, and every sample strictly inside the interval is kept.
///
/// Fails if the stream does not cover the interval or `t_end ≤ t_start`.
pub fn samples_between(
    samples: &[ImuSample],
    t_start: f64,
    t_end: f64,
) -> Result<Vec<ImuSample>, ImuError> {
    let not_covered = ImuError::IntervalNotCovered {
        start: t_start,
        end: t_end,
    };
    if t_end.partial_cmp(&t_start) != Some(std::cmp::Ordering::Greater) || samples.len() < 2 {
        return Err(not_covered);
    }
    let first = samples.first().map_or(f64::INFINITY, |s| s.t);
    let last = samples.last().map_or(f64::NEG_INFINITY, |s| s.t);
    if t_start < first || t_end > last {
        return Err(not_covered);
    }
    // Index of the last sample at or before t_start.
    let i0 = samples
        .partition_point(|s| s.t <= t_start)
        .saturating_sub(1);
    let mut out = Vec::new();
    let start = if samples[i0].t == t_start || i0 + 1 >= samples.len() {
        samples[i0]
    } else {
        ImuSample::interpolate(&samples[i0], &samples[i0 + 1], t_start)
    };
    out.push(ImuSample {
        t: t_start,
        ..start
    });
    let mut k = i0 + 1;
    while k < samples.len() && samples[k].t < t_end {
        if samples[k].t > t_start {
            out.push(samples[k]);
        }
        k += 1;
    }
    let end = if k < samples.len() && samples[k].t == t_end {
        samples[k]
    } else if k < samples.len() && k > 0 {
        ImuSample::interpolate(&samples[k - 1], &samples[k], t_end)
    } else {
        return Err(not_covered);
    };
    out.push(end);
    Ok(out)
}

/// Bias-corrected preintegrated deltas (all in the body frame `b_i` of the first sample).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PreintegratedDeltas {
    /// Position delta `α`.
    pub alpha: Vector3<f64>,
    /// Velocity delta `β`.
    pub beta: Vector3<f64>,
    /// Rotation delta `γ = q_bi_bj`.
    pub gamma: UnitQuaternion<f64>,
}

/// The fixed-size part of a preintegration that a factor needs (no samples).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct DeltaSnapshot {
    pub alpha: Vector3<f64>,
    pub beta: Vector3<f64>,
    pub gamma: UnitQuaternion<f64>,
    pub sum_dt: f64,
    pub linearized_bias_accel: Vector3<f64>,
    pub linearized_bias_gyro: Vector3<f64>,
    pub jacobian: Matrix15,
}

impl DeltaSnapshot {
    /// First-order bias correction; also returns `φ = J_γ,bg·δb_g` (the rotation correction).
    pub fn corrected(
        &self,
        bias_accel: &Vector3<f64>,
        bias_gyro: &Vector3<f64>,
    ) -> (PreintegratedDeltas, Vector3<f64>) {
        let dba = bias_accel - self.linearized_bias_accel;
        let dbg = bias_gyro - self.linearized_bias_gyro;
        let j = &self.jacobian;
        let j_pa: Matrix3<f64> = j.fixed_view::<3, 3>(O_P, O_BA).into_owned();
        let j_pg: Matrix3<f64> = j.fixed_view::<3, 3>(O_P, O_BG).into_owned();
        let j_va: Matrix3<f64> = j.fixed_view::<3, 3>(O_V, O_BA).into_owned();
        let j_vg: Matrix3<f64> = j.fixed_view::<3, 3>(O_V, O_BG).into_owned();
        let j_qg: Matrix3<f64> = j.fixed_view::<3, 3>(O_R, O_BG).into_owned();
        let phi = j_qg * dbg;
        (
            PreintegratedDeltas {
                alpha: self.alpha + j_pa * dba + j_pg * dbg,
                beta: self.beta + j_va * dba + j_vg * dbg,
                gamma: self.gamma * exp_so3(&phi),
            },
            phi,
        )
    }
}

/// IMU preintegration between two frames `i` and `j` with the midpoint method (VINS-Mono's
/// `IntegrationBase`), biases held constant at their linearisation values over the interval.
///
/// **Deltas** in the first body frame `b_i` (for samples `k → k+1`, `Δt = t_{k+1} − t_k`,
/// `ω = ½(ω_k + ω_{k+1}) − b_g`):
///
/// ```text
/// γ_{k+1} = γ_k ⊗ Exp(ω Δt)
/// ā       = ½(γ_k (a_k − b_a) + γ_{k+1} (a_{k+1} − b_a))
/// α_{k+1} = α_k + β_k Δt + ½ ā Δt²
/// β_{k+1} = β_k + ā Δt
/// ```
///
/// so that, with gravity `g_w` and `T = Σ Δt`,
/// `α = R_wbiᵀ(p_j − p_i − v_i T − ½ g_w T²)`, `β = R_wbiᵀ(v_j − v_i − g_w T)`, `γ = q_wbi⁻¹ ⊗ q_wbj`.
///
/// **Error state** `[δα, δθ, δβ, δb_a, δb_g]` (rotation error a right perturbation
/// `γ ⊗ Exp(δθ)`), propagated as `P ← F P Fᵀ + G Q Gᵀ` and `J ← F J` (`J = ∂x/∂b` w.r.t. the
/// initial biases; `J(0) = I`). `F` and `G` are VINS-Mono's midpoint matrices with the
/// first-order rotation terms replaced by their exact values (`Exp(ω Δt)ᵀ` for `I − [ω]×Δt`,
/// `J_r(ω Δt) Δt` for `I Δt`), so that `J` is the exact derivative of the discrete
/// propagation. `Q` is documented on [`ImuNoise`].
///
/// **Bias correction** for `δb_a = b_a − b̄_a`, `δb_g = b_g − b̄_g`:
/// `α ≈ α + J_α,ba δb_a + J_α,bg δb_g`, `β ≈ β + J_β,ba δb_a + J_β,bg δb_g`,
/// `γ ≈ γ ⊗ Exp(J_γ,bg δb_g)` ([`corrected`](Self::corrected)); past a threshold
/// [`update_linearization`](Self::update_linearization) re-propagates from the stored samples.
///
/// ```
/// use factors::imu::{ImuNoise, ImuPreintegration, ImuSample};
/// use nalgebra::Vector3;
/// let samples: Vec<ImuSample> = (0..=20)
///     .map(|k| ImuSample::new(0.005 * k as f64, Vector3::new(0.0, 0.0, 9.81), Vector3::zeros()))
///     .collect();
/// let pre = ImuPreintegration::from_samples(
///     &samples, Vector3::zeros(), Vector3::zeros(), ImuNoise::euroc()).unwrap();
/// // At rest: α = −½ g T² in the body frame, i.e. +½·9.81·0.1² upwards.
/// assert!((pre.delta_position().z - 0.5 * 9.81 * 0.01).abs() < 1e-12);
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct ImuPreintegration {
    noise: ImuNoise,
    linearized_bias_accel: Vector3<f64>,
    linearized_bias_gyro: Vector3<f64>,
    samples: Vec<ImuSample>,
    sum_dt: f64,
    delta_p: Vector3<f64>,
    delta_v: Vector3<f64>,
    delta_q: UnitQuaternion<f64>,
    jacobian: Matrix15,
    covariance: Matrix15,
}

impl ImuPreintegration {
    /// Starts a preintegration at `first` with linearisation biases `bias_accel`, `bias_gyro`.
    pub fn new(
        first: ImuSample,
        bias_accel: Vector3<f64>,
        bias_gyro: Vector3<f64>,
        noise: ImuNoise,
    ) -> Result<Self, ImuError> {
        if !noise.is_valid() {
            return Err(ImuError::InvalidNoise);
        }
        Ok(Self {
            noise,
            linearized_bias_accel: bias_accel,
            linearized_bias_gyro: bias_gyro,
            samples: vec![first],
            sum_dt: 0.0,
            delta_p: Vector3::zeros(),
            delta_v: Vector3::zeros(),
            delta_q: UnitQuaternion::identity(),
            jacobian: Matrix15::identity(),
            covariance: Matrix15::zeros(),
        })
    }

    /// Preintegrates all `samples` (at least two, strictly increasing times).
    pub fn from_samples(
        samples: &[ImuSample],
        bias_accel: Vector3<f64>,
        bias_gyro: Vector3<f64>,
        noise: ImuNoise,
    ) -> Result<Self, ImuError> {
        let Some(first) = samples.first() else {
            return Err(ImuError::TooFewSamples { count: 0 });
        };
        if samples.len() < 2 {
            return Err(ImuError::TooFewSamples {
                count: samples.len(),
            });
        }
        let mut pre = Self::new(*first, bias_accel, bias_gyro, noise)?;
        pre.samples.reserve(samples.len() - 1);
        for s in &samples[1..] {
            pre.push(*s)?;
        }
        Ok(pre)
    }

    /// Preintegrates the stream `samples` over `[t_start, t_end]` (end points interpolated, see
    /// [`samples_between`]).
    pub fn between(
        samples: &[ImuSample],
        t_start: f64,
        t_end: f64,
        bias_accel: Vector3<f64>,
        bias_gyro: Vector3<f64>,
        noise: ImuNoise,
    ) -> Result<Self, ImuError> {
        let window = samples_between(samples, t_start, t_end)?;
        Self::from_samples(&window, bias_accel, bias_gyro, noise)
    }

    /// Appends a sample and propagates deltas, covariance and bias Jacobian by one midpoint
    /// step. The time must be strictly after the previous sample's.
    pub fn push(&mut self, sample: ImuSample) -> Result<(), ImuError> {
        let prev = self.samples.last().copied().unwrap_or(sample);
        let dt = sample.t - prev.t;
        if !(dt.is_finite() && dt > 0.0) {
            return Err(ImuError::NonIncreasingTime {
                index: self.samples.len(),
            });
        }
        self.step(&prev, &sample, dt);
        self.samples.push(sample);
        Ok(())
    }

    /// One midpoint step from `s0` to `s1`.
    fn step(&mut self, s0: &ImuSample, s1: &ImuSample, dt: f64) {
        let ba = self.linearized_bias_accel;
        let bg = self.linearized_bias_gyro;
        let w = 0.5 * (s0.gyro + s1.gyro) - bg;
        let theta = w * dt;
        let dq_step = exp_so3(&theta);
        let q0 = self.delta_q;
        let q1 = q0 * dq_step;
        let a0b = s0.accel - ba;
        let a1b = s1.accel - ba;
        let r0 = q0.to_rotation_matrix().into_inner();
        let r1 = q1.to_rotation_matrix().into_inner();
        let a_mid = 0.5 * (r0 * a0b + r1 * a1b);

        // ---- transition F and noise Jacobian G (VINS-Mono, exact rotation terms) ----
        let rs_t = dq_step.to_rotation_matrix().into_inner().transpose();
        let jr_dt = right_jacobian_so3(&theta) * dt;
        let r0_a0 = r0 * hat(&a0b);
        let r1_a1 = r1 * hat(&a1b);
        let i3 = Matrix3::identity();
        let dt2 = dt * dt;
        // Derivatives of ā.
        let da_dtheta = -0.5 * (r0_a0 + r1_a1 * rs_t);
        let da_dba = -0.5 * (r0 + r1);
        let da_dbg = 0.5 * r1_a1 * jr_dt;

        let mut f = Matrix15::identity();
        f.fixed_view_mut::<3, 3>(O_P, O_R)
            .copy_from(&(0.5 * dt2 * da_dtheta));
        f.fixed_view_mut::<3, 3>(O_P, O_V).copy_from(&(i3 * dt));
        f.fixed_view_mut::<3, 3>(O_P, O_BA)
            .copy_from(&(0.5 * dt2 * da_dba));
        f.fixed_view_mut::<3, 3>(O_P, O_BG)
            .copy_from(&(0.5 * dt2 * da_dbg));
        f.fixed_view_mut::<3, 3>(O_R, O_R).copy_from(&rs_t);
        f.fixed_view_mut::<3, 3>(O_R, O_BG).copy_from(&(-jr_dt));
        f.fixed_view_mut::<3, 3>(O_V, O_R)
            .copy_from(&(dt * da_dtheta));
        f.fixed_view_mut::<3, 3>(O_V, O_BA)
            .copy_from(&(dt * da_dba));
        f.fixed_view_mut::<3, 3>(O_V, O_BG)
            .copy_from(&(dt * da_dbg));

        // Noise [n_a0, n_g0, n_a1, n_g1, n_ba, n_bg].
        let mut g = SMatrix::<f64, 15, 18>::zeros();
        let dtheta_dng = 0.5 * jr_dt; // for each of n_g0, n_g1
        let da_dng = -0.5 * r1_a1 * dtheta_dng;
        g.fixed_view_mut::<3, 3>(O_P, 0)
            .copy_from(&(0.25 * dt2 * r0));
        g.fixed_view_mut::<3, 3>(O_P, 3)
            .copy_from(&(0.5 * dt2 * da_dng));
        g.fixed_view_mut::<3, 3>(O_P, 6)
            .copy_from(&(0.25 * dt2 * r1));
        g.fixed_view_mut::<3, 3>(O_P, 9)
            .copy_from(&(0.5 * dt2 * da_dng));
        g.fixed_view_mut::<3, 3>(O_R, 3).copy_from(&dtheta_dng);
        g.fixed_view_mut::<3, 3>(O_R, 9).copy_from(&dtheta_dng);
        g.fixed_view_mut::<3, 3>(O_V, 0).copy_from(&(0.5 * dt * r0));
        g.fixed_view_mut::<3, 3>(O_V, 3).copy_from(&(dt * da_dng));
        g.fixed_view_mut::<3, 3>(O_V, 6).copy_from(&(0.5 * dt * r1));
        g.fixed_view_mut::<3, 3>(O_V, 9).copy_from(&(dt * da_dng));
        g.fixed_view_mut::<3, 3>(O_BA, 12).copy_from(&(i3 * dt));
        g.fixed_view_mut::<3, 3>(O_BG, 15).copy_from(&(i3 * dt));

        let n = &self.noise;
        let var_a = 2.0 * n.accel_noise_density.powi(2) / dt;
        let var_g = 2.0 * n.gyro_noise_density.powi(2) / dt;
        let var_ba = n.accel_random_walk.powi(2) / dt;
        let var_bg = n.gyro_random_walk.powi(2) / dt;
        let mut gq = g;
        for (block, var) in [var_a, var_g, var_a, var_g, var_ba, var_bg]
            .into_iter()
            .enumerate()
        {
            for c in 3 * block..3 * block + 3 {
                for r in 0..15 {
                    gq[(r, c)] *= var;
                }
            }
        }
        let cov = f * self.covariance * f.transpose() + gq * g.transpose();
        self.covariance = 0.5 * (cov + cov.transpose());
        self.jacobian = f * self.jacobian;

        // ---- deltas ----
        self.delta_p += self.delta_v * dt + 0.5 * a_mid * dt2;
        self.delta_v += a_mid * dt;
        self.delta_q = UnitQuaternion::new_normalize(q1.into_inner());
        self.sum_dt += dt;
    }

    /// Re-propagates from the stored samples with new linearisation biases.
    pub fn repropagate(&mut self, bias_accel: Vector3<f64>, bias_gyro: Vector3<f64>) {
        self.linearized_bias_accel = bias_accel;
        self.linearized_bias_gyro = bias_gyro;
        self.sum_dt = 0.0;
        self.delta_p = Vector3::zeros();
        self.delta_v = Vector3::zeros();
        self.delta_q = UnitQuaternion::identity();
        self.jacobian = Matrix15::identity();
        self.covariance = Matrix15::zeros();
        for k in 1..self.samples.len() {
            let (s0, s1) = (self.samples[k - 1], self.samples[k]);
            self.step(&s0, &s1, s1.t - s0.t);
        }
    }

    /// Re-propagates (and returns `true`) when the biases moved from the linearisation point by
    /// more than `accel_threshold` (‖δb_a‖) or `gyro_threshold` (‖δb_g‖); otherwise keeps the
    /// first-order correction and returns `false`.
    pub fn update_linearization(
        &mut self,
        bias_accel: Vector3<f64>,
        bias_gyro: Vector3<f64>,
        accel_threshold: f64,
        gyro_threshold: f64,
    ) -> bool {
        let moved = (bias_accel - self.linearized_bias_accel).norm() > accel_threshold
            || (bias_gyro - self.linearized_bias_gyro).norm() > gyro_threshold;
        if moved {
            self.repropagate(bias_accel, bias_gyro);
        }
        moved
    }

    pub(crate) fn snapshot(&self) -> DeltaSnapshot {
        DeltaSnapshot {
            alpha: self.delta_p,
            beta: self.delta_v,
            gamma: self.delta_q,
            sum_dt: self.sum_dt,
            linearized_bias_accel: self.linearized_bias_accel,
            linearized_bias_gyro: self.linearized_bias_gyro,
            jacobian: self.jacobian,
        }
    }

    /// The deltas corrected to first order for biases `bias_accel`, `bias_gyro`.
    pub fn corrected(
        &self,
        bias_accel: &Vector3<f64>,
        bias_gyro: &Vector3<f64>,
    ) -> PreintegratedDeltas {
        self.snapshot().corrected(bias_accel, bias_gyro).0
    }

    /// Predicts the state at `t_j` from the state at `t_i` (biases carried over; the deltas are
    /// corrected for the state's biases):
    /// `p_j = p_i + v_i T + ½ g T² + R_i α`, `v_j = v_i + g T + R_i β`, `q_j = q_i ⊗ γ`.
    pub fn predict(&self, state_i: &ImuState, gravity: &Vector3<f64>) -> ImuState {
        let d = self.corrected(&state_i.bias_accel, &state_i.bias_gyro);
        let t = self.sum_dt;
        ImuState {
            p_wb: state_i.p_wb + state_i.v_wb * t + 0.5 * gravity * t * t + state_i.q_wb * d.alpha,
            q_wb: state_i.q_wb * d.gamma,
            v_wb: state_i.v_wb + gravity * t + state_i.q_wb * d.beta,
            bias_accel: state_i.bias_accel,
            bias_gyro: state_i.bias_gyro,
        }
    }

    /// The unwhitened 15-dimensional residual between two states (see
    /// [`ImuFactor`](super::ImuFactor)).
    pub fn residual(
        &self,
        state_i: &ImuState,
        state_j: &ImuState,
        gravity: &Vector3<f64>,
    ) -> Vector15 {
        super::factor::raw_residual(&self.snapshot(), state_i, state_j, gravity)
    }

    /// `S` with `SᵀS = P⁻¹` (lower triangular, the inverse of the Cholesky factor of `P`), the
    /// whitening of the IMU residual.
    pub fn sqrt_information(&self) -> Result<Matrix15, ImuError> {
        let chol = self
            .covariance
            .cholesky()
            .ok_or(ImuError::NotPositiveDefinite)?;
        let l = chol.l();
        l.solve_lower_triangular(&Matrix15::identity())
            .ok_or(ImuError::NotPositiveDefinite)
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

    /// The integrated time `T = t_last − t_first` [s].
    pub fn sum_dt(&self) -> f64 {
        self.sum_dt
    }

    /// Covariance `P` of the error state `[δα, δθ, δβ, δb_a, δb_g]`.
    pub fn covariance(&self) -> &Matrix15 {
        &self.covariance
    }

    /// `J = ∂[α, γ, β, b_a, b_g]/∂[b_a, b_g]` at the end of the interval, as a 15×15 error-state
    /// transition (columns 9..15 are the bias Jacobians).
    pub fn jacobian(&self) -> &Matrix15 {
        &self.jacobian
    }

    /// Linearisation accelerometer bias `b̄_a`.
    pub fn linearized_bias_accel(&self) -> Vector3<f64> {
        self.linearized_bias_accel
    }

    /// Linearisation gyroscope bias `b̄_g`.
    pub fn linearized_bias_gyro(&self) -> Vector3<f64> {
        self.linearized_bias_gyro
    }

    /// The stored samples (first to last).
    pub fn samples(&self) -> &[ImuSample] {
        &self.samples
    }

    /// The noise densities.
    pub fn noise(&self) -> &ImuNoise {
        &self.noise
    }
}
