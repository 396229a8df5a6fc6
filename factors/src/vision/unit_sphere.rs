//! Unit-sphere reprojection factors (VINS-Mono's `UNIT_SPHERE_ERROR` projection factor).

use nalgebra::{Matrix3, SMatrix, Vector3};

use factorgraph::{CostFunction, Jacobians};

use super::chain::{read_pose, transfer, write};

/// An orthonormal basis `[b₁; b₂]` (2×3, rows) of the plane orthogonal to the unit vector `a`.
pub fn tangent_basis(a: &Vector3<f64>) -> SMatrix<f64, 2, 3> {
    // The coordinate axis least aligned with a.
    let abs = a.abs();
    let tmp = if abs.x <= abs.y && abs.x <= abs.z {
        Vector3::x()
    } else if abs.y <= abs.z {
        Vector3::y()
    } else {
        Vector3::z()
    };
    let b1 = (tmp - a * a.dot(&tmp)).normalize();
    let b2 = a.cross(&b1);
    SMatrix::<f64, 2, 3>::from_rows(&[b1.transpose(), b2.transpose()])
}

/// `n = x/|x|` and `∂n/∂x = (I − n nᵀ)/|x|`; `None` for `x = 0`.
fn normalize_with_jacobian(x: &Vector3<f64>) -> Option<(Vector3<f64>, Matrix3<f64>)> {
    let norm = x.norm();
    if !(norm > 0.0 && norm.is_finite()) {
        return None;
    }
    let n = x / norm;
    Some((n, (Matrix3::identity() - n * n.transpose()) / norm))
}

fn inverse_depth(x: &[f64]) -> Option<f64> {
    let l = *x.first()?;
    (l.is_finite() && l.abs() > 1e-12).then_some(l)
}

/// The unit-sphere reprojection factor of a feature seen in frames `i` (anchor) and `j`
/// (VINS-Mono's projection factor with `UNIT_SPHERE_ERROR`; blocks as
/// `ProjectionTwoFrameOneCamFactor` without the time offset).
///
/// **Blocks**: pose `T_wbi` (7), pose `T_wbj` (7), extrinsic `T_bc` (7), inverse depth `λ` (1);
/// tangent sizes `[6, 6, 6, 1]` (see the [module docs](super) for frames and the transfer).
///
/// **Residual** (2): `r = s · B_j (P_cj/|P_cj| − u_j)` with `u_j` the observed unit bearing in
/// camera `j`, `B_j` an orthonormal basis of its tangent plane ([`tangent_basis`]) and `s` the
/// scalar square-root information (see
/// [`sqrt_information_from_pixel_sigma`](super::sqrt_information_from_pixel_sigma)).
///
/// Evaluation fails (returns `false`) for `λ ≈ 0` or `P_cj = 0`.
#[derive(Debug, Clone, PartialEq)]
pub struct UnitSphereFactor {
    ray_i: Vector3<f64>,
    bearing_j: Vector3<f64>,
    basis_j: SMatrix<f64, 2, 3>,
    sqrt_information: f64,
}

impl UnitSphereFactor {
    /// `ray_i`: the anchor ray in camera `i` (`[x, y, 1]` for an inverse *depth*); `ray_j`: the
    /// observation in camera `j` (any non-zero ray, normalised here).
    pub fn new(ray_i: Vector3<f64>, ray_j: Vector3<f64>, sqrt_information: f64) -> Self {
        let bearing_j = ray_j.normalize();
        Self {
            ray_i,
            bearing_j,
            basis_j: tangent_basis(&bearing_j),
            sqrt_information,
        }
    }
}

const SIZES: [usize; 4] = [7, 7, 7, 1];
const TANGENT: [usize; 4] = [6, 6, 6, 1];
const SIZES_TD: [usize; 5] = [7, 7, 7, 1, 1];
const TANGENT_TD: [usize; 5] = [6, 6, 6, 1, 1];

impl CostFunction for UnitSphereFactor {
    fn num_residuals(&self) -> usize {
        2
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
        evaluate_sphere(
            parameters,
            &self.ray_i,
            None,
            &self.bearing_j,
            &self.basis_j,
            self.sqrt_information,
            residuals,
            jacobians,
        )
    }
}

/// The time-offset data of [`UnitSphereTdFactor`].
#[derive(Debug, Clone, Copy, PartialEq)]
struct TimeOffset {
    velocity_i: Vector3<f64>,
    velocity_j: Vector3<f64>,
    td_i: f64,
    td_j: f64,
    ray_j: Vector3<f64>,
}

/// Shared evaluation of both unit-sphere factors. With a time offset, block 4 is `t_d`.
fn evaluate_sphere(
    parameters: &[&[f64]],
    ray_i: &Vector3<f64>,
    td: Option<&TimeOffset>,
    bearing_j: &Vector3<f64>,
    basis_j: &SMatrix<f64, 2, 3>,
    s: f64,
    residuals: &mut [f64],
    jacobians: Option<Jacobians<'_, '_>>,
) -> bool {
    let num_blocks = if td.is_some() { 5 } else { 4 };
    if parameters.len() < num_blocks || residuals.len() < 2 {
        return false;
    }
    let (Some(pose_i), Some(pose_j), Some(ext), Some(lambda)) = (
        read_pose(parameters[0]),
        read_pose(parameters[1]),
        read_pose(parameters[2]),
        inverse_depth(parameters[3]),
    ) else {
        return false;
    };
    // Time-offset-corrected observations.
    let (ray_i, observed_j, d_obs_j) = match td {
        Some(t) => {
            let Some(&td_now) = parameters[4].first() else {
                return false;
            };
            let ri = ray_i - (td_now - t.td_i) * t.velocity_i;
            let rj = t.ray_j - (td_now - t.td_j) * t.velocity_j;
            let Some((uj, duj)) = normalize_with_jacobian(&rj) else {
                return false;
            };
            (ri, uj, Some(duj))
        }
        None => (*ray_i, *bearing_j, None),
    };
    let p_ci = ray_i / lambda;
    let chain = transfer(&pose_i, &pose_j, &ext, &p_ci);
    let Some((n, dn)) = normalize_with_jacobian(&chain.p_cj) else {
        return false;
    };
    let r = basis_j * (n - observed_j) * s;
    residuals[0] = r.x;
    residuals[1] = r.y;
    if !(r.x.is_finite() && r.y.is_finite()) {
        return false;
    }
    let Some(jacobians) = jacobians else {
        return true;
    };
    // ∂r/∂P_cj, pushed through the chain.
    let reduce: SMatrix<f64, 2, 3> = basis_j * dn * s;
    let wants_extrinsic = matches!(jacobians.get(2), Some(Some(_)));
    let d = chain.reduced(&reduce, wants_extrinsic);
    if let Some(Some(out)) = jacobians.get_mut(0) {
        write(&d.d_pose_i, out);
    }
    if let Some(Some(out)) = jacobians.get_mut(1) {
        write(&d.d_pose_j, out);
    }
    if let Some(Some(out)) = jacobians.get_mut(2) {
        write(&d.d_extrinsic, out);
    }
    let reduce_ci = d.d_p_ci;
    if let Some(Some(out)) = jacobians.get_mut(3) {
        let d = reduce_ci * (-ray_i / (lambda * lambda));
        out[0] = d.x;
        out[1] = d.y;
    }
    if let (Some(t), Some(duj)) = (td, d_obs_j) {
        if let Some(Some(out)) = jacobians.get_mut(4) {
            // ∂P_ci/∂t_d = −v_i/λ; ∂u_j/∂t_d = −∂n(r_j)/∂r_j · v_j.
            let d = reduce_ci * (-t.velocity_i / lambda) + basis_j * (duj * t.velocity_j) * s;
            out[0] = d.x;
            out[1] = d.y;
        }
    }
    true
}

/// [`UnitSphereFactor`] with a camera–IMU time offset `t_d` (VINS-Fusion's
/// `ProjectionTwoFrameOneCamFactor`): the observations are moved along their image velocities,
/// `m_i(t_d) = m_i − (t_d − t_d,i) v_i`, `m_j(t_d) = m_j − (t_d − t_d,j) v_j` (`t_d,i`, `t_d,j`
/// the offsets the features were time-stamped with, `v` the velocities of the rays, e.g. on the
/// normalised plane `[ẋ, ẏ, 0]`).
///
/// **Blocks**: pose `i` (7), pose `j` (7), extrinsic (7), inverse depth (1), `t_d` (1); tangent
/// sizes `[6, 6, 6, 1, 1]`. **Residual**: `s · B_j (P_cj/|P_cj| − m_j(t_d)/|m_j(t_d)|)` with `B_j`
/// fixed at the uncorrected bearing (so the residual stays a 2-vector on one plane).
#[derive(Debug, Clone, PartialEq)]
pub struct UnitSphereTdFactor {
    ray_i: Vector3<f64>,
    bearing_j: Vector3<f64>,
    basis_j: SMatrix<f64, 2, 3>,
    offset: TimeOffset,
    sqrt_information: f64,
}

impl UnitSphereTdFactor {
    /// Rays and ray velocities of the two observations, and the time offsets `td_i`, `td_j`
    /// used when they were stamped.
    pub fn new(
        ray_i: Vector3<f64>,
        ray_j: Vector3<f64>,
        velocity_i: Vector3<f64>,
        velocity_j: Vector3<f64>,
        td_i: f64,
        td_j: f64,
        sqrt_information: f64,
    ) -> Self {
        let bearing_j = ray_j.normalize();
        Self {
            ray_i,
            bearing_j,
            basis_j: tangent_basis(&bearing_j),
            offset: TimeOffset {
                velocity_i,
                velocity_j,
                td_i,
                td_j,
                ray_j,
            },
            sqrt_information,
        }
    }
}

impl CostFunction for UnitSphereTdFactor {
    fn num_residuals(&self) -> usize {
        2
    }
    fn parameter_block_sizes(&self) -> &[usize] {
        &SIZES_TD
    }
    fn tangent_sizes(&self) -> Option<&[usize]> {
        Some(&TANGENT_TD)
    }
    fn evaluate(
        &self,
        parameters: &[&[f64]],
        residuals: &mut [f64],
        jacobians: Option<Jacobians<'_, '_>>,
    ) -> bool {
        evaluate_sphere(
            parameters,
            &self.ray_i,
            Some(&self.offset),
            &self.bearing_j,
            &self.basis_j,
            self.sqrt_information,
            residuals,
            jacobians,
        )
    }
}
