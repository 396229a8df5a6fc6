//! Visual-inertial alignment (VINS-Mono's `initial_alignment.cpp`): gyroscope bias from the
//! rotations of the SfM, then velocities, gravity and metric scale by linear least squares, then
//! gravity refined on the sphere of radius `g`.
//!
//! # Frames
//!
//! `c0` is the SfM reference camera frame ([`SfmSolution`](super::SfmSolution)). With the
//! extrinsic `T_bc = (q_bc, p_bc)` (camera → body) and the up-to-scale camera poses
//! `T_{c0 ck} = (R_{c0 ck}, p̄_{c0 ck})`, the body poses are
//!
//! ```text
//! R_{c0 bk} = R_{c0 ck} R_bcᵀ,     p_{c0 bk} = s p̄_{c0 ck} − R_{c0 bk} p_bc
//! ```
//!
//! # Gyroscope bias (`solveGyroscopeBias`)
//!
//! For each interval `k → k+1` the preintegrated rotation `γ̄` (at its linearisation bias `b̄`)
//! with its right-perturbation bias Jacobian `J = ∂Log(γ̄⁻¹γ)/∂b_g` must match the SfM:
//! `Log(γ̄⁻¹ R_{c0 bk}ᵀ R_{c0 bk+1}) ≈ J (b_g − b̄_g)`. The normal equations
//! `Σ JᵀJ b_g = Σ Jᵀ(Log(…) + J b̄_g)` give `b_g`; every preintegration is then re-propagated at
//! `b_g` ([`ImuPreintegration::repropagate`]; the accelerometer linearisation bias is kept, it is
//! ignored during initialisation as in VINS-Mono). This is repeated `gyro_bias_iterations` times
//! (VINS-Mono: once).
//!
//! # Velocities, gravity and scale (`LinearAlignment`)
//!
//! Unknowns `x = [v_0, …, v_{n−1}, g_c0, s]` with `v_k` the velocity of body `k` in its own frame
//! (`v_k = R_{c0 bk}ᵀ v_{c0 bk}`) and `g_c0` the gravity vector (pointing down) in `c0`. With
//! `T = Σ Δt` of the interval `i → j = i+1`, the preintegrated `α`, `β` of
//! [`ImuPreintegration`] (`α = R_{wbi}ᵀ(p_j − p_i − v_i T − ½ g T²)`, `β = R_{wbi}ᵀ(v_j − v_i − g T)`)
//! give six linear equations per interval:
//!
//! ```text
//! −T v_i − ½T² R_{bi c0} g_c0 + R_{bi c0}(p̄_cj − p̄_ci) s = α + R_{bi c0} R_{c0 bj} p_bc − p_bc
//! −v_i + R_{bi c0} R_{c0 bj} v_j − T R_{bi c0} g_c0       = β
//! ```
//!
//! **Solved in the inverse-scale unknowns** `u = 1/s`, `w_k = v_k / s`, `γ = g_c0 / s` (and
//! `η = δb_a / s`), i.e. each row divided by `s`:
//!
//! ```text
//! −T w_i − ½T² R_{bi c0} γ − u (α + R_{bi c0} R_{c0 bj} p_bc − p_bc) = −R_{bi c0}(p̄_cj − p̄_ci)
//! −w_i + R_{bi c0} R_{c0 bj} w_j − T R_{bi c0} γ − u β             = 0
//! ```
//!
//! (least squares by SVD). VINS-Mono keeps `s` as the unknown, which makes the noisy SfM
//! positions a *regressor*: once the velocities are profiled out the scale is fitted to second
//! differences of the positions, whose noise (≈1 cm from 1 px tracks) dwarfs their signal
//! `½ a T²` (≈1 mm at T = 0.05 s), and least squares with noise in the regressor shrinks the
//! estimate towards zero (regression dilution: −90 % to −99 % of scale on the simulator's
//! 0.5–1 s windows, `tests/vio_initialization.rs`). In the inverse form the positions are on the
//! right-hand side, where noise does not bias the solution (same windows: errors of both signs,
//! ±5–25 %, consistent with the reported standard deviation). The solution is rejected if
//! `u ≤ 0`, `s ≤ min_scale` or `||g_c0| − g| > gravity_norm_tolerance`.
//!
//! The relative standard deviation of the scale, `σ_u / u` from `σ² (AᵀA)⁻¹` with `σ²` the
//! residual variance, is returned ([`VisualInertialAlignment::scale_relative_std`]): it says
//! whether the window observes the scale at all.
//!
//! # Gravity refinement (`RefineGravity`)
//!
//! `g_c0 = g ĝ₀ + B δ` with `B = [b₁ b₂]` a basis of the tangent plane of the sphere at `ĝ₀`
//! (2 unknowns instead of 3); in the inverse unknowns `γ = u g ĝ₀ + B δ'` (`δ' = u δ`, still
//! linear, the known part `g ĝ₀` goes into the `u` column); the system is solved and
//! `ĝ₀ ← normalise(g ĝ₀ + B δ'/u)`, `refine_iterations` times (VINS-Mono: 4). The velocities and
//! the scale of the last solve are returned with the refined gravity.
//!
//! # Accuracy (measured on the simulator's figure-eight, see the tests)
//!
//! The scale is observed only through changes of acceleration over the window (a constant
//! acceleration trades off against the gravity direction). With exact poses: gravity 0.02°,
//! scale 0.5 % (no accelerometer bias); the simulator's ignored 0.11 m/s² accelerometer bias
//! costs about 1° of gravity and 10–30 % of scale over 0.5–2 s windows, recovered by
//! [`AlignmentOptions::estimate_accel_bias`] on exact poses (0.05°, 0.4 %). With SfM poses from
//! 1 px tracks over the estimator's 0.5–1 s windows the scale's standard deviation is 10–100 %;
//! over 2–2.5 s (the [`MotionInitializer`](super::MotionInitializer) with its history) 3–10 %.

use factorgraph::lie::log_so3;
use factors::imu::{ImuBias, ImuPreintegration};
use nalgebra::{DMatrix, DVector, Matrix3, Matrix3x2, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::InitializationError;
use factorgraph::lie::Se3;

/// Options of [`align_visual_inertial`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct AlignmentOptions {
    /// Gauss–Newton passes of the gyroscope-bias estimation, each followed by re-propagation
    /// (VINS-Mono: 1).
    pub gyro_bias_iterations: usize,
    /// Iterations of the gravity refinement on the sphere (VINS-Mono: 4).
    pub refine_iterations: usize,
    /// Largest accepted `||g_c0| − g|` (m/s²) of the unconstrained linear alignment
    /// (VINS-Mono: 1.0).
    pub gravity_norm_tolerance: f64,
    /// Smallest accepted metric scale.
    pub min_scale: f64,
    /// Largest accepted gyroscope-bias norm (rad/s).
    pub max_bias_gyro: f64,
    /// Estimate the accelerometer bias in the gravity refinement (3 more unknowns, through the
    /// preintegrations' bias Jacobians; beyond VINS-Mono, which ignores it).
    pub estimate_accel_bias: bool,
}

impl Default for AlignmentOptions {
    fn default() -> Self {
        Self {
            gyro_bias_iterations: 2,
            refine_iterations: 4,
            gravity_norm_tolerance: 1.0,
            min_scale: 1e-3,
            max_bias_gyro: 1.0,
            estimate_accel_bias: false,
        }
    }
}

impl From<&super::EstimatorConfig> for AlignmentOptions {
    fn from(config: &super::EstimatorConfig) -> Self {
        Self {
            max_bias_gyro: config.failure_max_bias_gyro,
            ..Self::default()
        }
    }
}

/// The result of [`align_visual_inertial`] (frames in the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct VisualInertialAlignment {
    /// Gyroscope bias (rad/s); the preintegrations were re-propagated with it.
    pub bias_gyro: Vector3<f64>,
    /// Metric scale `s` of the SfM (`p_metric = s p̄`).
    pub scale: f64,
    /// Refined gravity vector in `c0` (pointing down, norm `g`).
    pub gravity_c0: Vector3<f64>,
    /// Velocity of body `k` in `c0` (m/s), `v_{c0 bk}`.
    pub velocities_c0: Vec<Vector3<f64>>,
    /// `|g_c0|` of the unconstrained linear alignment, before the refinement.
    pub gravity_norm_linear: f64,
    /// Accelerometer bias: estimated in the refinement when
    /// [`AlignmentOptions::estimate_accel_bias`], else the preintegrations' linearisation value.
    /// The preintegrations are **not** re-propagated with it.
    pub bias_accel: Vector3<f64>,
    /// Relative standard deviation `σ_s / s` of the scale (least-squares covariance of the last
    /// solve, noise level from its residual): how well the window observes the scale.
    pub scale_relative_std: f64,
}

/// The body rotations `R_{c0 bk} = R_{c0 ck} q_bc⁻¹`.
fn body_rotations(poses_c0_ck: &[Se3], q_bc: &UnitQuaternion<f64>) -> Vec<UnitQuaternion<f64>> {
    poses_c0_ck
        .iter()
        .map(|p| p.rotation * q_bc.inverse())
        .collect()
}

/// Estimates the gyroscope bias from the rotation constraints and re-propagates the
/// preintegrations with it (VINS-Mono's `solveGyroscopeBias`, see the module docs).
pub fn solve_gyroscope_bias(
    q_c0_bk: &[UnitQuaternion<f64>],
    preintegrations: &mut [ImuPreintegration],
    iterations: usize,
) -> Result<Vector3<f64>, InitializationError> {
    if q_c0_bk.len() != preintegrations.len() + 1 {
        return Err(InitializationError::InvalidInput(format!(
            "{} rotations need {} preintegrations, got {}",
            q_c0_bk.len(),
            q_c0_bk.len().saturating_sub(1),
            preintegrations.len()
        )));
    }
    let mut bias = preintegrations
        .first()
        .map_or(Vector3::zeros(), |p| p.linearization_bias().gyro);
    for _ in 0..iterations.max(1) {
        let mut a = Matrix3::zeros();
        let mut b = Vector3::zeros();
        for (k, pre) in preintegrations.iter().enumerate() {
            let d = pre.delta();
            let q_ij = q_c0_bk[k].inverse() * q_c0_bk[k + 1];
            let j = d.jacobians.gamma_gyro;
            let r = log_so3(&(d.gamma.inverse() * q_ij));
            a += j.transpose() * j;
            b += j.transpose() * (r + j * d.linearization_bias.gyro);
        }
        let solved = a
            .cholesky()
            .map(|c| c.solve(&b))
            .filter(|x| x.iter().all(|v| v.is_finite()))
            .ok_or(InitializationError::DegenerateAlignment {
                what: "gyroscope bias",
            })?;
        bias = solved;
        for pre in preintegrations.iter_mut() {
            let accel = pre.linearization_bias().accel;
            pre.repropagate(ImuBias { accel, gyro: bias });
        }
    }
    Ok(bias)
}

/// An orthonormal basis `[b₁ b₂]` of the plane orthogonal to `g` (VINS-Mono's `TangentBasis`,
/// with the helper axis chosen least aligned with `g`).
pub fn tangent_basis(g: &Vector3<f64>) -> Matrix3x2<f64> {
    let a = g.normalize();
    let helper = if a.z.abs() < 0.9 {
        Vector3::z()
    } else {
        Vector3::x()
    };
    let b1 = (helper - a * a.dot(&helper)).normalize();
    let b2 = a.cross(&b1);
    Matrix3x2::from_columns(&[b1, b2])
}

/// Solves the linear alignment in the inverse-scale unknowns of the module docs; with
/// `gravity_basis = Some((g0, B))` gravity is `g0 + B δ` (2 unknowns), otherwise `g_c0`
/// (3 unknowns). Returns the body-frame velocities, the gravity, the scale and its relative
/// standard deviation.
fn linear_alignment(
    poses_c0_ck: &[Se3],
    q_c0_bk: &[UnitQuaternion<f64>],
    preintegrations: &[ImuPreintegration],
    p_bc: &Vector3<f64>,
    gravity_basis: Option<(Vector3<f64>, Matrix3x2<f64>)>,
    accel_bias: bool,
) -> Result<LinearSolution, InitializationError> {
    let n = poses_c0_ck.len();
    let ng = if gravity_basis.is_some() { 2 } else { 3 };
    let cols = 3 * n + ng + 1 + if accel_bias { 3 } else { 0 };
    let (g_col, u_col) = (3 * n, 3 * n + ng);
    let ba_col = u_col + 1;
    let rows = 6 * (n - 1);
    let degenerate = InitializationError::DegenerateAlignment {
        what: "velocities, gravity and scale",
    };
    if rows < cols {
        return Err(degenerate);
    }
    let mut a = DMatrix::<f64>::zeros(rows, cols);
    let mut b = DVector::<f64>::zeros(rows);
    for (i, pre) in preintegrations.iter().enumerate() {
        let j = i + 1;
        let t = pre.sum_dt();
        let r_bi_c0 = q_c0_bk[i].inverse().to_rotation_matrix().into_inner();
        let r_c0_bj = q_c0_bk[j].to_rotation_matrix().into_inner();
        let r_ij = r_bi_c0 * r_c0_bj;
        let dp = poses_c0_ck[j].translation - poses_c0_ck[i].translation;
        let row = 6 * i;
        // Gravity coefficient blocks (3×3) of the α and β rows.
        let g_alpha = -0.5 * t * t * r_bi_c0;
        let g_beta = -t * r_bi_c0;
        // The inverse-scale column: −(α + lever arm) and −β (plus the fixed part of gravity on
        // the sphere).
        let mut u_alpha = -(pre.delta_position() + r_ij * p_bc - p_bc);
        let mut u_beta = -pre.delta_velocity();
        a.fixed_view_mut::<3, 3>(row, 3 * i)
            .copy_from(&(-t * Matrix3::identity()));
        a.fixed_view_mut::<3, 3>(row + 3, 3 * i)
            .copy_from(&(-Matrix3::identity()));
        a.fixed_view_mut::<3, 3>(row + 3, 3 * j).copy_from(&r_ij);
        match &gravity_basis {
            None => {
                a.fixed_view_mut::<3, 3>(row, g_col).copy_from(&g_alpha);
                a.fixed_view_mut::<3, 3>(row + 3, g_col).copy_from(&g_beta);
            }
            Some((g0, basis)) => {
                u_alpha += g_alpha * g0;
                u_beta += g_beta * g0;
                a.fixed_view_mut::<3, 2>(row, g_col)
                    .copy_from(&(g_alpha * basis));
                a.fixed_view_mut::<3, 2>(row + 3, g_col)
                    .copy_from(&(g_beta * basis));
            }
        }
        a.fixed_view_mut::<3, 1>(row, u_col).copy_from(&u_alpha);
        a.fixed_view_mut::<3, 1>(row + 3, u_col).copy_from(&u_beta);
        if accel_bias {
            let jac = pre.delta().jacobians;
            a.fixed_view_mut::<3, 3>(row, ba_col)
                .copy_from(&(-jac.alpha_accel));
            a.fixed_view_mut::<3, 3>(row + 3, ba_col)
                .copy_from(&(-jac.beta_accel));
        }
        b.fixed_rows_mut::<3>(row).copy_from(&(-(r_bi_c0 * dp)));
    }
    let svd = a.clone().svd(true, true);
    let smax = svd.singular_values.max();
    let smin = svd.singular_values.min();
    if !(smin > 1e-10 * smax) {
        return Err(degenerate);
    }
    let x = svd.solve(&b, 0.0).map_err(|_| degenerate.clone())?;
    if !x.iter().all(|v| v.is_finite()) {
        return Err(degenerate);
    }
    let u = x[u_col];
    if !(u > 0.0) {
        return Err(InitializationError::NegativeScale {
            scale: if u == 0.0 { 0.0 } else { 1.0 / u },
        });
    }
    // Relative standard deviation of s = 1/u: σ_u / u, cov(x) = σ² V Σ⁻² Vᵀ with σ² from the
    // residual.
    let dof = (rows - cols).max(1) as f64;
    let sigma2 = (&a * &x - &b).norm_squared() / dof;
    let scale_relative_std = svd.v_t.as_ref().map_or(f64::INFINITY, |v_t| {
        let var: f64 = (0..svd.singular_values.len())
            .map(|k| (v_t[(k, u_col)] / svd.singular_values[k]).powi(2))
            .sum();
        (sigma2 * var).sqrt() / u
    });
    let velocities = (0..n)
        .map(|k| Vector3::new(x[3 * k], x[3 * k + 1], x[3 * k + 2]) / u)
        .collect();
    let gravity = match &gravity_basis {
        None => Vector3::new(x[g_col], x[g_col + 1], x[g_col + 2]) / u,
        Some((g0, basis)) => g0 + basis * nalgebra::Vector2::new(x[g_col], x[g_col + 1]) / u,
    };
    let delta_bias_accel = if accel_bias {
        Vector3::new(x[ba_col], x[ba_col + 1], x[ba_col + 2]) / u
    } else {
        Vector3::zeros()
    };
    Ok(LinearSolution {
        velocities_b: velocities,
        gravity,
        scale: 1.0 / u,
        scale_relative_std,
        delta_bias_accel,
    })
}

/// The unknowns of one linear alignment solve.
struct LinearSolution {
    velocities_b: Vec<Vector3<f64>>,
    gravity: Vector3<f64>,
    scale: f64,
    /// `σ_s / s` from the least-squares covariance.
    scale_relative_std: f64,
    /// Accelerometer-bias change from the linearisation value (zero unless estimated).
    delta_bias_accel: Vector3<f64>,
}

/// Visual-inertial alignment of an up-to-scale SfM window (see the module docs).
///
/// `poses_c0_ck` are the `n ≥ 4` camera poses of the SfM, `preintegrations[k]` the IMU
/// preintegration from frame `k` to `k+1` (re-propagated in place with the estimated gyroscope
/// bias), `t_bc` the camera-to-body extrinsic, `g_norm` the gravity magnitude (m/s²).
///
/// Errors: shapes ([`InitializationError::InvalidInput`]), a singular system
/// ([`InitializationError::DegenerateAlignment`]), a non-positive scale
/// ([`InitializationError::NegativeScale`]), a gravity norm off by more than the tolerance
/// ([`InitializationError::GravityNormOff`]).
pub fn align_visual_inertial(
    poses_c0_ck: &[Se3],
    preintegrations: &mut [ImuPreintegration],
    t_bc: &Se3,
    g_norm: f64,
    options: &AlignmentOptions,
) -> Result<VisualInertialAlignment, InitializationError> {
    let n = poses_c0_ck.len();
    if n < 4 {
        return Err(InitializationError::InvalidInput(format!(
            "the alignment needs at least 4 frames, got {n}"
        )));
    }
    if preintegrations.len() != n - 1 {
        return Err(InitializationError::InvalidInput(format!(
            "{n} frames need {} preintegrations, got {}",
            n - 1,
            preintegrations.len()
        )));
    }
    if !(g_norm > 0.0 && g_norm.is_finite() && poses_c0_ck.iter().all(Se3::is_finite)) {
        return Err(InitializationError::InvalidInput(
            "non-finite pose or non-positive gravity norm".into(),
        ));
    }
    if let Some(k) = preintegrations.iter().position(|p| !(p.sum_dt() > 0.0)) {
        return Err(InitializationError::Preintegration(format!(
            "preintegration {k} spans no time"
        )));
    }
    let q_c0_bk = body_rotations(poses_c0_ck, &t_bc.rotation);
    let bias_gyro = solve_gyroscope_bias(&q_c0_bk, preintegrations, options.gyro_bias_iterations)?;
    if !(bias_gyro.norm() <= options.max_bias_gyro) {
        return Err(InitializationError::DegenerateAlignment {
            what: "gyroscope bias (estimate above the plausible maximum)",
        });
    }
    let p_bc = t_bc.translation;
    let linear = linear_alignment(poses_c0_ck, &q_c0_bk, preintegrations, &p_bc, None, false)?;
    let (g_linear, s_linear) = (linear.gravity, linear.scale);
    let gravity_norm_linear = g_linear.norm();
    if !(s_linear > options.min_scale) {
        return Err(InitializationError::NegativeScale { scale: s_linear });
    }
    if !((gravity_norm_linear - g_norm).abs() <= options.gravity_norm_tolerance) {
        return Err(InitializationError::GravityNormOff {
            norm: gravity_norm_linear,
            expected: g_norm,
            tolerance: options.gravity_norm_tolerance,
        });
    }
    let mut g0 = g_linear * (g_norm / gravity_norm_linear);
    let mut velocities_b = Vec::new();
    let mut scale = s_linear;
    let mut delta_bias_accel = Vector3::zeros();
    let mut scale_relative_std = linear.scale_relative_std;
    for _ in 0..options.refine_iterations.max(1) {
        let basis = tangent_basis(&g0);
        let sol = linear_alignment(
            poses_c0_ck,
            &q_c0_bk,
            preintegrations,
            &p_bc,
            Some((g0, basis)),
            options.estimate_accel_bias,
        )?;
        g0 = sol.gravity.normalize() * g_norm;
        velocities_b = sol.velocities_b;
        scale = sol.scale;
        scale_relative_std = sol.scale_relative_std;
        delta_bias_accel = sol.delta_bias_accel;
    }
    let bias_accel = preintegrations
        .first()
        .map_or(Vector3::zeros(), |p| p.linearization_bias().accel)
        + delta_bias_accel;
    if !(scale > options.min_scale) {
        return Err(InitializationError::NegativeScale { scale });
    }
    let velocities_c0 = velocities_b
        .iter()
        .zip(&q_c0_bk)
        .map(|(v, q)| q * v)
        .collect();
    Ok(VisualInertialAlignment {
        bias_gyro,
        scale,
        gravity_c0: g0,
        velocities_c0,
        gravity_norm_linear,
        bias_accel,
        scale_relative_std,
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
pub(crate) mod tests {
    use super::*;
    use crate::sim::{simulate, SimConfig, SimData};
    use factors::imu::{ImuState, PreintegrationParams};

    /// A window of `n` frames `stride` frames apart from `first`: exact camera poses in the frame
    /// of camera 0 scaled by `1/scale`, the preintegrations at zero bias, and the truth.
    pub(crate) struct Window {
        pub poses_c0_ck: Vec<Se3>,
        pub preintegrations: Vec<ImuPreintegration>,
        pub truth: Vec<ImuState>,
        pub t_w_c0: Se3,
    }

    pub(crate) fn preintegrations_for(
        data: &SimData,
        config: &SimConfig,
        frame_indices: &[usize],
    ) -> Vec<ImuPreintegration> {
        let seq = &data.sequence;
        let params = PreintegrationParams {
            gravity: config.gravity,
            ..PreintegrationParams::with_noise(config.imu_noise)
        };
        frame_indices
            .windows(2)
            .map(|w| {
                let (a, b) = (seq.frames[w[0]].t, seq.frames[w[1]].t);
                ImuPreintegration::between(
                    &seq.imu,
                    factors::imu::Timestamp::from_seconds(a),
                    factors::imu::Timestamp::from_seconds(b),
                    ImuBias::zero(),
                    params,
                )
                .unwrap()
            })
            .collect()
    }

    pub(crate) fn window(
        data: &SimData,
        config: &SimConfig,
        indices: &[usize],
        scale: f64,
    ) -> Window {
        let seq = &data.sequence;
        let truth: Vec<ImuState> = indices
            .iter()
            .map(|&f| data.ground_truth_at(seq.frames[f].t).unwrap().state)
            .collect();
        let t_wc: Vec<Se3> = truth.iter().map(|s| s.t_wb * config.t_bc).collect();
        let t_w_c0 = t_wc[0];
        let poses_c0_ck = t_wc
            .iter()
            .map(|t| {
                let rel = t_w_c0.inverse() * *t;
                Se3::new(rel.rotation, rel.translation / scale)
            })
            .collect();
        Window {
            poses_c0_ck,
            preintegrations: preintegrations_for(data, config, indices),
            truth,
            t_w_c0,
        }
    }

    #[test]
    fn tangent_basis_is_orthonormal_and_orthogonal_to_g() {
        for g in [Vector3::new(0.0, 0.0, -9.8), Vector3::new(1.0, -2.0, 0.3)] {
            let b = tangent_basis(&g);
            assert!((b.transpose() * b - nalgebra::Matrix2::identity()).norm() < 1e-12);
            assert!((b.transpose() * g).norm() < 1e-12);
        }
    }

    /// Errors of an alignment against the truth of the window: (b_g, gravity deg, scale, velocity).
    fn alignment_errors(
        result: &VisualInertialAlignment,
        w: &Window,
        gravity: &Vector3<f64>,
        true_scale: f64,
    ) -> (f64, f64, f64, f64) {
        let bg_err = (result.bias_gyro - w.truth[0].bias.gyro).norm();
        let g_true_c0 = w.t_w_c0.rotation.inverse() * gravity;
        let g_err_deg = result.gravity_c0.angle(&g_true_c0).to_degrees();
        let s_err = (result.scale / true_scale - 1.0).abs();
        let v_err = result
            .velocities_c0
            .iter()
            .zip(&w.truth)
            .map(|(v, t)| (w.t_w_c0.rotation * v - t.v_wb).norm())
            .fold(0.0, f64::max);
        (bg_err, g_err_deg, s_err, v_err)
    }

    #[test]
    fn alignment_recovers_gyro_bias_gravity_scale_and_velocities() {
        // VINS-Mono's alignment ignores the accelerometer bias: simulate without one (EuRoC IMU
        // noise, gyro bias and random walks kept), 11 frames 0.1 s apart, exact SfM poses.
        let config = SimConfig {
            duration: 3.0,
            initial_bias_accel: Vector3::zeros(),
            ..SimConfig::default()
        };
        let data = simulate(&config);
        let indices: Vec<usize> = (0..11).map(|k| 2 * k).collect();
        let true_scale = 3.7;
        let mut w = window(&data, &config, &indices, true_scale);
        let result = align_visual_inertial(
            &w.poses_c0_ck,
            &mut w.preintegrations,
            &config.t_bc,
            config.gravity.norm(),
            &AlignmentOptions::default(),
        )
        .unwrap();
        let (bg_err, g_err_deg, s_err, v_err) =
            alignment_errors(&result, &w, &config.gravity, true_scale);
        println!(
            "alignment: b_g error {bg_err:.2e} rad/s (|b_g| {:.2e}), gravity {g_err_deg:.4} deg, \
             scale {:.4} %, max velocity error {v_err:.4} m/s, |g| linear {:.3}",
            w.truth[0].bias.gyro.norm(),
            100.0 * s_err,
            result.gravity_norm_linear
        );
        assert!(bg_err < 5e-4, "gyro bias error {bg_err}");
        assert!(g_err_deg < 0.5, "gravity {g_err_deg} deg");
        assert!(s_err < 0.02, "scale {s_err}");
        assert!(v_err < 0.05, "velocity {v_err}");
        // Re-propagated at the estimated bias.
        assert_eq!(
            w.preintegrations[3].linearization_bias().gyro,
            result.bias_gyro
        );
    }

    #[test]
    fn alignment_with_accelerometer_bias_estimation() {
        // The simulator's accelerometer bias (|b_a| = 0.11 m/s²) ignored: ~1° of gravity and ~10 %
        // of scale error over 1–2 s windows. Estimated in the refinement over a 2 s window
        // (11 frames 0.2 s apart) it is recovered and gravity and scale are within the targets.
        let config = SimConfig {
            duration: 3.0,
            ..SimConfig::default()
        };
        let data = simulate(&config);
        let indices: Vec<usize> = (0..11).map(|k| 4 * k).collect();
        let true_scale = 0.8;
        let run = |estimate_accel_bias: bool| {
            let mut w = window(&data, &config, &indices, true_scale);
            let options = AlignmentOptions {
                estimate_accel_bias,
                ..AlignmentOptions::default()
            };
            let result = align_visual_inertial(
                &w.poses_c0_ck,
                &mut w.preintegrations,
                &config.t_bc,
                config.gravity.norm(),
                &options,
            )
            .unwrap();
            let errors = alignment_errors(&result, &w, &config.gravity, true_scale);
            let ba_err = (result.bias_accel - w.truth[0].bias.accel).norm();
            (errors, ba_err)
        };
        let ((_, g_ignored, s_ignored, _), _) = run(false);
        let ((bg_err, g_err_deg, s_err, v_err), ba_err) = run(true);
        println!(
            "alignment, b_a ignored: gravity {g_ignored:.3} deg, scale {:.2} %; b_a estimated: \
             gravity {g_err_deg:.4} deg, scale {:.3} %, velocity {v_err:.4} m/s, b_a error \
             {ba_err:.4} m/s², b_g error {bg_err:.2e} rad/s",
            100.0 * s_ignored,
            100.0 * s_err
        );
        assert!(
            g_err_deg < 0.5 && g_err_deg < g_ignored,
            "gravity {g_err_deg} deg"
        );
        assert!(s_err < 0.02 && s_err < s_ignored, "scale {s_err}");
        assert!(v_err < 0.05, "velocity {v_err}");
        assert!(ba_err < 0.03, "accel bias {ba_err}");
    }

    #[test]
    fn alignment_rejects_bad_shapes() {
        let config = SimConfig {
            duration: 1.0,
            ..SimConfig::default()
        };
        let data = simulate(&config);
        let indices: Vec<usize> = (0..5).map(|k| 2 * k).collect();
        let mut w = window(&data, &config, &indices, 1.0);
        let err = align_visual_inertial(
            &w.poses_c0_ck[..4],
            &mut w.preintegrations,
            &config.t_bc,
            9.81,
            &AlignmentOptions::default(),
        )
        .unwrap_err();
        assert!(matches!(err, InitializationError::InvalidInput(_)), "{err}");
    }
}
