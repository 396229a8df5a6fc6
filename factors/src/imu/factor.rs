//! The 15-dimensional IMU residual (VINS-Mono's `IMUFactor`) with analytic tangent-space
//! Jacobians.

use nalgebra::{Matrix3, Quaternion, SMatrix, UnitQuaternion, Vector3};

use factorgraph::lie::{hat, right_jacobian_so3};
use factorgraph::{CostFunction, Jacobians};

use super::preintegration::{DeltaSnapshot, Matrix15, Vector15, O_BA, O_BG, O_P, O_R, O_V};
use super::{ImuError, ImuPreintegration, ImuState};

/// Reads `[p, q_xyzw]` (normalising `q`).
fn read_pose(x: &[f64]) -> Option<(Vector3<f64>, UnitQuaternion<f64>)> {
    let q = Quaternion::new(x[6], x[3], x[4], x[5]);
    let n = q.norm();
    if !(n > 0.0 && n.is_finite()) {
        return None;
    }
    Some((
        Vector3::new(x[0], x[1], x[2]),
        UnitQuaternion::new_unchecked(q / n),
    ))
}

fn vec3(x: &[f64], offset: usize) -> Vector3<f64> {
    Vector3::new(x[offset], x[offset + 1], x[offset + 2])
}

/// Everything the residual and its Jacobians share.
struct Terms {
    residual: Vector15,
    ri_t: Matrix3<f64>,
    dp: Vector3<f64>,
    dv: Vector3<f64>,
    /// `e = γ_c⁻¹ ⊗ q_i⁻¹ ⊗ q_j` with `e_w ≥ 0`.
    e: Quaternion<f64>,
    rc_t: Matrix3<f64>,
    jr_phi: Matrix3<f64>,
}

fn terms(
    d: &DeltaSnapshot,
    (p_i, q_i): (Vector3<f64>, UnitQuaternion<f64>),
    sb_i: &[f64],
    (p_j, q_j): (Vector3<f64>, UnitQuaternion<f64>),
    sb_j: &[f64],
    gravity: &Vector3<f64>,
) -> Terms {
    let v_i = vec3(sb_i, 0);
    let ba_i = vec3(sb_i, 3);
    let bg_i = vec3(sb_i, 6);
    let v_j = vec3(sb_j, 0);
    let ba_j = vec3(sb_j, 3);
    let bg_j = vec3(sb_j, 6);
    let (c, phi) = d.corrected(&ba_i, &bg_i);
    let t = d.sum_dt;
    let ri_t = q_i.to_rotation_matrix().into_inner().transpose();
    let dp = p_j - p_i - v_i * t - 0.5 * gravity * t * t;
    let dv = v_j - v_i - gravity * t;
    let mut e = c.gamma.inverse().into_inner() * q_i.inverse().into_inner() * q_j.into_inner();
    if e.w < 0.0 {
        e = -e;
    }
    let mut r = Vector15::zeros();
    r.fixed_rows_mut::<3>(O_P).copy_from(&(ri_t * dp - c.alpha));
    r.fixed_rows_mut::<3>(O_R)
        .copy_from(&(2.0 * Vector3::new(e.i, e.j, e.k)));
    r.fixed_rows_mut::<3>(O_V).copy_from(&(ri_t * dv - c.beta));
    r.fixed_rows_mut::<3>(O_BA).copy_from(&(ba_j - ba_i));
    r.fixed_rows_mut::<3>(O_BG).copy_from(&(bg_j - bg_i));
    Terms {
        residual: r,
        ri_t,
        dp,
        dv,
        e,
        rc_t: c.gamma.to_rotation_matrix().into_inner().transpose(),
        jr_phi: right_jacobian_so3(&phi),
    }
}

/// The unwhitened residual between two states.
pub(crate) fn raw_residual(
    d: &DeltaSnapshot,
    state_i: &ImuState,
    state_j: &ImuState,
    gravity: &Vector3<f64>,
) -> Vector15 {
    terms(
        d,
        (state_i.p_wb, state_i.q_wb),
        &state_i.speed_bias_block(),
        (state_j.p_wb, state_j.q_wb),
        &state_j.speed_bias_block(),
        gravity,
    )
    .residual
}

/// Writes `S · J` (15 × C) row-major into `out`.
fn write_whitened<const C: usize>(s: &Matrix15, j: &SMatrix<f64, 15, C>, out: &mut [f64]) {
    let w = s * j;
    for r in 0..15 {
        for c in 0..C {
            out[r * C + c] = w[(r, c)];
        }
    }
}

/// Shared data and evaluation of [`ImuFactor`] and [`ImuGravityFactor`].
#[derive(Debug, Clone, PartialEq)]
struct ImuResidual {
    delta: DeltaSnapshot,
    sqrt_information: Matrix15,
}

impl ImuResidual {
    fn new(preintegration: &ImuPreintegration) -> Result<Self, ImuError> {
        Ok(Self {
            delta: preintegration.snapshot(),
            sqrt_information: preintegration.sqrt_information()?,
        })
    }

    fn evaluate(
        &self,
        parameters: &[&[f64]],
        gravity: &Vector3<f64>,
        residuals: &mut [f64],
        jacobians: Option<Jacobians<'_, '_>>,
    ) -> bool {
        if parameters.len() < 4 || residuals.len() < 15 {
            return false;
        }
        let (pose_i, sb_i, pose_j, sb_j) =
            (parameters[0], parameters[1], parameters[2], parameters[3]);
        if pose_i.len() < 7 || pose_j.len() < 7 || sb_i.len() < 9 || sb_j.len() < 9 {
            return false;
        }
        let (Some(xi), Some(xj)) = (read_pose(pose_i), read_pose(pose_j)) else {
            return false;
        };
        let tm = terms(&self.delta, xi, sb_i, xj, sb_j, gravity);
        let s = &self.sqrt_information;
        let whitened = s * tm.residual;
        residuals[..15].copy_from_slice(whitened.as_slice());
        if !whitened.iter().all(|v| v.is_finite()) {
            return false;
        }
        let Some(jacobians) = jacobians else {
            return true;
        };
        let jac = &self.delta.jacobian;
        let t = self.delta.sum_dt;
        let e_v = Vector3::new(tm.e.i, tm.e.j, tm.e.k);
        // d 2vec(Exp(u) ⊗ e)/du and d 2vec(e ⊗ Exp(u))/du.
        let left = Matrix3::identity() * tm.e.w - hat(&e_v);
        let right = Matrix3::identity() * tm.e.w + hat(&e_v);
        let ri_t = tm.ri_t;

        if let Some(Some(out)) = jacobians.get_mut(0) {
            let mut j = SMatrix::<f64, 15, 6>::zeros();
            j.fixed_view_mut::<3, 3>(O_P, 0).copy_from(&(-ri_t));
            j.fixed_view_mut::<3, 3>(O_P, 3)
                .copy_from(&hat(&(ri_t * tm.dp)));
            j.fixed_view_mut::<3, 3>(O_R, 3)
                .copy_from(&(-left * tm.rc_t));
            j.fixed_view_mut::<3, 3>(O_V, 3)
                .copy_from(&hat(&(ri_t * tm.dv)));
            write_whitened(s, &j, out);
        }
        if let Some(Some(out)) = jacobians.get_mut(1) {
            let mut j = SMatrix::<f64, 15, 9>::zeros();
            let jb =
                |r: usize, c: usize| -> Matrix3<f64> { jac.fixed_view::<3, 3>(r, c).into_owned() };
            j.fixed_view_mut::<3, 3>(O_P, 0).copy_from(&(-ri_t * t));
            j.fixed_view_mut::<3, 3>(O_P, 3)
                .copy_from(&(-jb(O_P, O_BA)));
            j.fixed_view_mut::<3, 3>(O_P, 6)
                .copy_from(&(-jb(O_P, O_BG)));
            j.fixed_view_mut::<3, 3>(O_R, 6)
                .copy_from(&(-left * tm.jr_phi * jb(O_R, O_BG)));
            j.fixed_view_mut::<3, 3>(O_V, 0).copy_from(&(-ri_t));
            j.fixed_view_mut::<3, 3>(O_V, 3)
                .copy_from(&(-jb(O_V, O_BA)));
            j.fixed_view_mut::<3, 3>(O_V, 6)
                .copy_from(&(-jb(O_V, O_BG)));
            j.fixed_view_mut::<3, 3>(O_BA, 3)
                .copy_from(&(-Matrix3::identity()));
            j.fixed_view_mut::<3, 3>(O_BG, 6)
                .copy_from(&(-Matrix3::identity()));
            write_whitened(s, &j, out);
        }
        if let Some(Some(out)) = jacobians.get_mut(2) {
            let mut j = SMatrix::<f64, 15, 6>::zeros();
            j.fixed_view_mut::<3, 3>(O_P, 0).copy_from(&ri_t);
            j.fixed_view_mut::<3, 3>(O_R, 3).copy_from(&right);
            write_whitened(s, &j, out);
        }
        if let Some(Some(out)) = jacobians.get_mut(3) {
            let mut j = SMatrix::<f64, 15, 9>::zeros();
            j.fixed_view_mut::<3, 3>(O_V, 0).copy_from(&ri_t);
            j.fixed_view_mut::<3, 3>(O_BA, 3)
                .copy_from(&Matrix3::identity());
            j.fixed_view_mut::<3, 3>(O_BG, 6)
                .copy_from(&Matrix3::identity());
            write_whitened(s, &j, out);
        }
        if let Some(Some(out)) = jacobians.get_mut(4) {
            let mut j = SMatrix::<f64, 15, 3>::zeros();
            j.fixed_view_mut::<3, 3>(O_P, 0)
                .copy_from(&(-0.5 * t * t * ri_t));
            j.fixed_view_mut::<3, 3>(O_V, 0).copy_from(&(-t * ri_t));
            write_whitened(s, &j, out);
        }
        true
    }
}

/// The IMU factor between frames `i` and `j` with gravity a constant (VINS-Mono's `IMUFactor`,
/// Ceres `SizedCostFunction<15, 7, 9, 7, 9>`).
///
/// **Blocks**: pose `T_wbi` `[p, q_xyzw]` (7), speed-bias `[v_i, b_a,i, b_g,i]` (9), pose `T_wbj`
/// (7), speed-bias `j` (9).
///
/// **Residual** (unwhitened, then multiplied by `S`, `SᵀS = P⁻¹`; `T` the integrated time,
/// `α̂, β̂, γ̂` the deltas corrected for `b_a,i, b_g,i`):
///
/// ```text
/// r_p  = R_iᵀ(p_j − p_i − v_i T − ½ g_w T²) − α̂
/// r_θ  = 2·vec(γ̂⁻¹ ⊗ q_i⁻¹ ⊗ q_j)      (sign chosen so that the scalar part is ≥ 0)
/// r_v  = R_iᵀ(v_j − v_i − g_w T) − β̂
/// r_ba = b_a,j − b_a,i,   r_bg = b_g,j − b_g,i
/// ```
///
/// **Jacobians** are given in the tangent spaces (`tangent_sizes = [6, 9, 6, 9]`) of
/// [`Se3Manifold::decoupled`](factorgraph::manifold::Se3Manifold) (`p + δp` in the world frame,
/// `q ⊗ Exp(δθ)`) and ℝ⁹: with `e = γ̂⁻¹ q_i⁻¹ q_j`, `L(e) = e_w I − [e_v]×`,
/// `R(e) = e_w I + [e_v]×`, `φ = J_γ,bg δb_g`:
/// `∂r_p/∂δθ_i = [R_iᵀ Δp]×`, `∂r_θ/∂δθ_i = −L(e) R(γ̂)ᵀ`, `∂r_θ/∂δθ_j = R(e)`,
/// `∂r_θ/∂b_g,i = −L(e) J_r(φ) J_γ,bg` (exact, where VINS-Mono drops `J_r` and uses `γ` for
/// `γ̂`), and the obvious linear terms.
#[derive(Debug, Clone, PartialEq)]
pub struct ImuFactor {
    inner: ImuResidual,
    gravity: Vector3<f64>,
}

impl ImuFactor {
    /// The factor for `preintegration` with the constant `gravity` (world frame, e.g.
    /// [`DEFAULT_GRAVITY`](super::DEFAULT_GRAVITY)). Fails if the covariance is not positive
    /// definite.
    pub fn new(
        preintegration: &ImuPreintegration,
        gravity: Vector3<f64>,
    ) -> Result<Self, ImuError> {
        Ok(Self {
            inner: ImuResidual::new(preintegration)?,
            gravity,
        })
    }

    /// The whitening matrix `S` (`SᵀS = P⁻¹`).
    pub fn sqrt_information(&self) -> &Matrix15 {
        &self.inner.sqrt_information
    }

    /// The gravity vector used.
    pub fn gravity(&self) -> Vector3<f64> {
        self.gravity
    }
}

const SIZES: [usize; 4] = [7, 9, 7, 9];
const TANGENT: [usize; 4] = [6, 9, 6, 9];
const SIZES_G: [usize; 5] = [7, 9, 7, 9, 3];
const TANGENT_G: [usize; 5] = [6, 9, 6, 9, 3];

impl CostFunction for ImuFactor {
    fn num_residuals(&self) -> usize {
        15
    }
    fn parameter_block_sizes(&self) -> &[usize] {
        &SIZES
    }
    fn tangent_sizes(&self) -> Option<&[usize]> {
        Some(&TANGENT)
    }
    fn evaluate(
        &self,
        parameters: &[&[f64]],
        residuals: &mut [f64],
        jacobians: Option<Jacobians<'_, '_>>,
    ) -> bool {
        self.inner
            .evaluate(parameters, &self.gravity, residuals, jacobians)
    }
}

/// [`ImuFactor`] with gravity `g_w` as a fifth parameter block (3, Euclidean), for estimating
/// gravity (e.g. during initialisation). Jacobians: `∂r_p/∂g = −½T² R_iᵀ`, `∂r_v/∂g = −T R_iᵀ`.
#[derive(Debug, Clone, PartialEq)]
pub struct ImuGravityFactor {
    inner: ImuResidual,
}

impl ImuGravityFactor {
    /// The factor for `preintegration`; gravity is the fifth block.
    pub fn new(preintegration: &ImuPreintegration) -> Result<Self, ImuError> {
        Ok(Self {
            inner: ImuResidual::new(preintegration)?,
        })
    }

    /// The whitening matrix `S` (`SᵀS = P⁻¹`).
    pub fn sqrt_information(&self) -> &Matrix15 {
        &self.inner.sqrt_information
    }
}

impl CostFunction for ImuGravityFactor {
    fn num_residuals(&self) -> usize {
        15
    }
    fn parameter_block_sizes(&self) -> &[usize] {
        &SIZES_G
    }
    fn tangent_sizes(&self) -> Option<&[usize]> {
        Some(&TANGENT_G)
    }
    fn evaluate(
        &self,
        parameters: &[&[f64]],
        residuals: &mut [f64],
        jacobians: Option<Jacobians<'_, '_>>,
    ) -> bool {
        let Some(g) = parameters.get(4).filter(|g| g.len() >= 3) else {
            return false;
        };
        let gravity = vec3(g, 0);
        self.inner
            .evaluate(parameters, &gravity, residuals, jacobians)
    }
}
