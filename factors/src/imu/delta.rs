//! The preintegrated measurement and its error with Jacobians (GTSAM's
//! `PreintegrationBase::biasCorrectedDelta` and `computeErrorAndJacobians`). A leaf: the
//! preintegration produces it, the factors read it.

use nalgebra::{Matrix3, Quaternion, SMatrix, SVector, UnitQuaternion, Vector3};

use factorgraph::lie::{exp_so3, hat, log_so3, right_jacobian_so3, Se3};

use super::uncertainty::{Matrix15, O_BA, O_BG, O_P, O_R, O_V};
use super::{ImuBias, ImuError, ImuState};

/// 15-vectors of the error state / IMU residual.
pub type Vector15 = SVector<f64, 15>;

/// The bias Jacobians of the deltas at the end of the interval, `∂[α, γ, β]/∂[b_a, b_g]` (the
/// rotation does not depend on `b_a`). Biases in the sensor frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BiasJacobians {
    /// `J_α,ba = ∂α/∂b_a`.
    pub alpha_accel: Matrix3<f64>,
    /// `J_α,bg = ∂α/∂b_g`.
    pub alpha_gyro: Matrix3<f64>,
    /// `J_β,ba = ∂β/∂b_a`.
    pub beta_accel: Matrix3<f64>,
    /// `J_β,bg = ∂β/∂b_g`.
    pub beta_gyro: Matrix3<f64>,
    /// `J_γ,bg = ∂Log(γ̄⁻¹γ)/∂b_g` (right perturbation: `γ(b̄ + δb) ≈ γ̄ ⊗ Exp(J_γ,bg δb_g)`).
    pub gamma_gyro: Matrix3<f64>,
    /// `H_γ,bg = J_r⁻¹(Log γ̄) J_γ,bg = ∂Log(γ)/∂b_g`, the same derivative in the tangent
    /// coordinates of `γ` itself (GTSAM's `preintegrated_H_biasOmega` rotation rows).
    pub gamma_tangent_gyro: Matrix3<f64>,
}

/// Bias-corrected deltas (all in the body frame `b_i` of the first sample).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CorrectedDeltas {
    /// Position delta `α̂`.
    pub alpha: Vector3<f64>,
    /// Velocity delta `β̂`.
    pub beta: Vector3<f64>,
    /// Rotation delta `γ̂ = Exp(Log γ + H_γ,bg δb_g)`.
    pub gamma: UnitQuaternion<f64>,
    /// `∂γ̂/∂b_g` as a right perturbation of `γ̂`: `J_r(Log γ + H_γ,bg δb_g) H_γ,bg`.
    pub gamma_gyro_jacobian: Matrix3<f64>,
}

/// A preintegrated IMU measurement between frames `i` and `j`: what an IMU factor needs, without
/// the samples (GTSAM's `PreintegrationBase` state).
#[derive(Debug, Clone, PartialEq)]
pub struct PreintegratedDelta {
    /// Integrated time `T` (s).
    pub sum_dt: f64,
    /// Position delta `α` at the linearisation biases.
    pub alpha: Vector3<f64>,
    /// Velocity delta `β` at the linearisation biases.
    pub beta: Vector3<f64>,
    /// Rotation delta `γ = q_bi_bj` at the linearisation biases.
    pub gamma: UnitQuaternion<f64>,
    /// The linearisation biases `b̄`.
    pub linearization_bias: ImuBias,
    /// Bias Jacobians at `b̄`.
    pub jacobians: BiasJacobians,
    /// Covariance of `[δα, δθ, δβ, δb_a, δb_g]` (the motion blocks include the bias random walk
    /// inside the interval; see [`ImuPreintegration`](super::ImuPreintegration)).
    pub covariance: Matrix15,
    /// Gravity `g_w` of the parameters.
    pub gravity: Vector3<f64>,
}

/// The Jacobians of the unwhitened residual in the tangent spaces of the blocks (pose: `δp` in
/// the world frame then `δθ` right-multiplied; speed-bias and gravity: ℝⁿ).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ResidualJacobians {
    /// `∂r/∂[δp_i, δθ_i]`.
    pub pose_i: SMatrix<f64, 15, 6>,
    /// `∂r/∂[v_i, b_a,i, b_g,i]`.
    pub speed_bias_i: SMatrix<f64, 15, 9>,
    /// `∂r/∂[δp_j, δθ_j]`.
    pub pose_j: SMatrix<f64, 15, 6>,
    /// `∂r/∂[v_j, b_a,j, b_g,j]`.
    pub speed_bias_j: SMatrix<f64, 15, 9>,
    /// `∂r/∂g_w`.
    pub gravity: SMatrix<f64, 15, 3>,
}

impl PreintegratedDelta {
    /// The deltas corrected for biases `bias` (`δb = b − b̄`):
    ///
    /// ```text
    /// α̂ = α + J_α,ba δb_a + J_α,bg δb_g,   β̂ = β + J_β,ba δb_a + J_β,bg δb_g,
    /// γ̂ = Exp(Log γ + H_γ,bg δb_g),        H_γ,bg = J_r⁻¹(Log γ) J_γ,bg
    /// ```
    ///
    /// The rotation is corrected through the exponential map in the tangent coordinates of `γ`
    /// (GTSAM's `TangentPreintegration::biasCorrectedDelta`). To first order this equals the
    /// right-multiplied `γ ⊗ Exp(J_γ,bg δb_g)` and VINS-Mono's quaternion
    /// `γ ⊗ [1, ½ J_γ,bg δb_g]`, but where the rotation keeps its axis (the common case over one
    /// interval) `Log γ` is linear in the bias and the correction is exact: over 1 s with a
    /// 0.08 rad/s bias change it is 20–100× closer to re-propagation than the right-multiplied
    /// form (`imu_rotation_bias_correction_in_tangent_coordinates`). Valid while `|Log γ| < π`.
    pub fn bias_corrected(&self, bias: &ImuBias) -> CorrectedDeltas {
        let d = bias.minus(&self.linearization_bias);
        let j = &self.jacobians;
        let xi = log_so3(&self.gamma) + j.gamma_tangent_gyro * d.gyro;
        CorrectedDeltas {
            alpha: self.alpha + j.alpha_accel * d.accel + j.alpha_gyro * d.gyro,
            beta: self.beta + j.beta_accel * d.accel + j.beta_gyro * d.gyro,
            gamma: exp_so3(&xi),
            gamma_gyro_jacobian: right_jacobian_so3(&xi) * j.gamma_tangent_gyro,
        }
    }

    /// Predicts the state at `t_j` from the state at `t_i` (biases carried over; the deltas are
    /// corrected for the state's biases):
    /// `p_j = p_i + v_i T + ½ g T² + R_i α̂`, `v_j = v_i + g T + R_i β̂`, `q_j = q_i ⊗ γ̂`.
    pub fn predict(&self, state_i: &ImuState, gravity: &Vector3<f64>) -> ImuState {
        let d = self.bias_corrected(&state_i.bias);
        let t = self.sum_dt;
        let (p_i, q_i) = (state_i.t_wb.translation, state_i.t_wb.rotation);
        ImuState::new(
            Se3::new(
                q_i * d.gamma,
                p_i + state_i.v_wb * t + 0.5 * gravity * t * t + q_i * d.alpha,
            ),
            state_i.v_wb + gravity * t + q_i * d.beta,
            state_i.bias,
        )
    }

    /// The unwhitened residual (see [`error_and_jacobians`](Self::error_and_jacobians)).
    pub fn error(
        &self,
        state_i: &ImuState,
        state_j: &ImuState,
        gravity: &Vector3<f64>,
    ) -> Vector15 {
        self.terms(state_i, state_j, gravity).residual
    }

    /// The unwhitened 15-dimensional residual between two states and, if asked, its Jacobians
    /// (`T` the integrated time, `α̂, β̂, γ̂` the deltas corrected for `b_a,i, b_g,i`):
    ///
    /// ```text
    /// r_p  = R_iᵀ(p_j − p_i − v_i T − ½ g_w T²) − α̂
    /// r_θ  = 2·vec(γ̂⁻¹ ⊗ q_i⁻¹ ⊗ q_j)      (sign chosen so that the scalar part is ≥ 0)
    /// r_v  = R_iᵀ(v_j − v_i − g_w T) − β̂
    /// r_ba = b_a,j − b_a,i,   r_bg = b_g,j − b_g,i
    /// ```
    ///
    /// Jacobians in the tangent spaces (pose `p + δp` in the world frame and `q ⊗ Exp(δθ)`, the
    /// rest Euclidean): with `e = γ̂⁻¹ q_i⁻¹ q_j`, `L(e) = e_w I − [e_v]×`,
    /// `R(e) = e_w I + [e_v]×`, `ξ = Log γ + H_γ,bg δb_g`:
    /// `∂r_p/∂δθ_i = [R_iᵀ Δp]×`, `∂r_θ/∂δθ_i = −L(e) R(γ̂)ᵀ`, `∂r_θ/∂δθ_j = R(e)`,
    /// `∂r_θ/∂b_g,i = −L(e) J_r(ξ) H_γ,bg` (the exact derivative of the bias correction),
    /// `∂r_p/∂g = −½T² R_iᵀ`, `∂r_v/∂g = −T R_iᵀ`, and the obvious linear terms.
    pub fn error_and_jacobians(
        &self,
        state_i: &ImuState,
        state_j: &ImuState,
        gravity: &Vector3<f64>,
    ) -> (Vector15, ResidualJacobians) {
        let tm = self.terms(state_i, state_j, gravity);
        let jac = &self.jacobians;
        let t = self.sum_dt;
        let e_v = Vector3::new(tm.e.i, tm.e.j, tm.e.k);
        // d 2vec(Exp(u) ⊗ e)/du and d 2vec(e ⊗ Exp(u))/du.
        let left = Matrix3::identity() * tm.e.w - hat(&e_v);
        let right = Matrix3::identity() * tm.e.w + hat(&e_v);
        let ri_t = tm.ri_t;
        let i3 = Matrix3::identity();
        let mut pose_i = SMatrix::<f64, 15, 6>::zeros();
        put(&mut pose_i, O_P, 0, &(-ri_t));
        put(&mut pose_i, O_P, 3, &hat(&(ri_t * tm.dp)));
        put(&mut pose_i, O_R, 3, &(-left * tm.rc_t));
        put(&mut pose_i, O_V, 3, &hat(&(ri_t * tm.dv)));

        let mut sb_i = SMatrix::<f64, 15, 9>::zeros();
        put(&mut sb_i, O_P, 0, &(-ri_t * t));
        put(&mut sb_i, O_P, 3, &(-jac.alpha_accel));
        put(&mut sb_i, O_P, 6, &(-jac.alpha_gyro));
        put(&mut sb_i, O_R, 6, &(-left * tm.d_gamma_d_bg));
        put(&mut sb_i, O_V, 0, &(-ri_t));
        put(&mut sb_i, O_V, 3, &(-jac.beta_accel));
        put(&mut sb_i, O_V, 6, &(-jac.beta_gyro));
        put(&mut sb_i, O_BA, 3, &(-i3));
        put(&mut sb_i, O_BG, 6, &(-i3));

        let mut pose_j = SMatrix::<f64, 15, 6>::zeros();
        put(&mut pose_j, O_P, 0, &ri_t);
        put(&mut pose_j, O_R, 3, &right);

        let mut sb_j = SMatrix::<f64, 15, 9>::zeros();
        put(&mut sb_j, O_V, 0, &ri_t);
        put(&mut sb_j, O_BA, 3, &i3);
        put(&mut sb_j, O_BG, 6, &i3);

        let mut g = SMatrix::<f64, 15, 3>::zeros();
        put(&mut g, O_P, 0, &(-0.5 * t * t * ri_t));
        put(&mut g, O_V, 0, &(-t * ri_t));
        (
            tm.residual,
            ResidualJacobians {
                pose_i,
                speed_bias_i: sb_i,
                pose_j,
                speed_bias_j: sb_j,
                gravity: g,
            },
        )
    }

    /// `S` with `SᵀS = P⁻¹` (lower triangular, the inverse of the Cholesky factor of `P`), the
    /// whitening of the IMU residual.
    pub fn sqrt_information(&self) -> Result<Matrix15, ImuError> {
        let chol = self
            .covariance
            .cholesky()
            .ok_or(ImuError::NotPositiveDefinite)?;
        chol.l()
            .solve_lower_triangular(&Matrix15::identity())
            .ok_or(ImuError::NotPositiveDefinite)
    }

    fn terms(&self, xi: &ImuState, xj: &ImuState, gravity: &Vector3<f64>) -> Terms {
        let c = self.bias_corrected(&xi.bias);
        let t = self.sum_dt;
        let ri_t = xi
            .t_wb
            .rotation
            .to_rotation_matrix()
            .into_inner()
            .transpose();
        let dp = xj.t_wb.translation - xi.t_wb.translation - xi.v_wb * t - 0.5 * gravity * t * t;
        let dv = xj.v_wb - xi.v_wb - gravity * t;
        let mut e: Quaternion<f64> = c.gamma.inverse().into_inner()
            * xi.t_wb.rotation.inverse().into_inner()
            * xj.t_wb.rotation.into_inner();
        if e.w < 0.0 {
            e = -e;
        }
        let mut r = Vector15::zeros();
        r.fixed_rows_mut::<3>(O_P).copy_from(&(ri_t * dp - c.alpha));
        r.fixed_rows_mut::<3>(O_R)
            .copy_from(&(2.0 * Vector3::new(e.i, e.j, e.k)));
        r.fixed_rows_mut::<3>(O_V).copy_from(&(ri_t * dv - c.beta));
        r.fixed_rows_mut::<3>(O_BA)
            .copy_from(&(xj.bias.accel - xi.bias.accel));
        r.fixed_rows_mut::<3>(O_BG)
            .copy_from(&(xj.bias.gyro - xi.bias.gyro));
        Terms {
            residual: r,
            ri_t,
            dp,
            dv,
            e,
            rc_t: c.gamma.to_rotation_matrix().into_inner().transpose(),
            d_gamma_d_bg: c.gamma_gyro_jacobian,
        }
    }
}

/// Writes the 3×3 block `b` at `(r, c)`.
fn put<const C: usize>(m: &mut SMatrix<f64, 15, C>, r: usize, c: usize, b: &Matrix3<f64>) {
    m.fixed_view_mut::<3, 3>(r, c).copy_from(b);
}

/// Everything the residual and its Jacobians share.
struct Terms {
    residual: Vector15,
    ri_t: Matrix3<f64>,
    dp: Vector3<f64>,
    dv: Vector3<f64>,
    /// `e = γ̂⁻¹ ⊗ q_i⁻¹ ⊗ q_j` with `e_w ≥ 0`.
    e: Quaternion<f64>,
    rc_t: Matrix3<f64>,
    /// `∂γ̂/∂b_g` (right perturbation).
    d_gamma_d_bg: Matrix3<f64>,
}
