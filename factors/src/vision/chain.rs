//! The shared chain `P_ci → P_bi → P_w → P_bj → P_cj` and its Jacobians.

use nalgebra::{Matrix3, Quaternion, SMatrix, UnitQuaternion, Vector3};

use factorgraph::lie::hat;

/// A rigid transform read from `[p, q_xyzw]`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Pose {
    pub p: Vector3<f64>,
    pub r: Matrix3<f64>,
}

impl Pose {
    /// Reads and normalises; `None` for a zero or non-finite quaternion or a short slice.
    pub fn read(x: &[f64]) -> Option<Self> {
        if x.len() < 7 {
            return None;
        }
        let q = Quaternion::new(x[6], x[3], x[4], x[5]);
        let n = q.norm();
        if !(n > 0.0 && n.is_finite()) {
            return None;
        }
        Some(Self {
            p: Vector3::new(x[0], x[1], x[2]),
            r: UnitQuaternion::new_unchecked(q / n)
                .to_rotation_matrix()
                .into_inner(),
        })
    }
}

/// `P_cj` and its Jacobians with respect to the tangent spaces of pose `i`, pose `j`, the
/// extrinsic, and `P_ci` itself.
pub(crate) struct Chain {
    pub p_cj: Vector3<f64>,
    pub d_pose_i: SMatrix<f64, 3, 6>,
    pub d_pose_j: SMatrix<f64, 3, 6>,
    pub d_extrinsic: SMatrix<f64, 3, 6>,
    pub d_p_ci: Matrix3<f64>,
}

/// Transfers `p_ci` (camera `i`) to camera `j`; Jacobians only when `jacobians` is `true`.
pub(crate) fn transfer(
    pose_i: &Pose,
    pose_j: &Pose,
    ext: &Pose,
    p_ci: &Vector3<f64>,
    jacobians: bool,
) -> Chain {
    let p_bi = ext.r * p_ci + ext.p;
    let p_w = pose_i.r * p_bi + pose_i.p;
    let p_bj = pose_j.r.transpose() * (p_w - pose_j.p);
    let p_cj = ext.r.transpose() * (p_bj - ext.p);
    let mut chain = Chain {
        p_cj,
        d_pose_i: SMatrix::zeros(),
        d_pose_j: SMatrix::zeros(),
        d_extrinsic: SMatrix::zeros(),
        d_p_ci: Matrix3::zeros(),
    };
    if !jacobians {
        return chain;
    }
    let r_cb = ext.r.transpose();
    // ∂P_cj/∂P_w.
    let a = r_cb * pose_j.r.transpose();
    let a_ri = a * pose_i.r;
    chain.d_pose_i.fixed_view_mut::<3, 3>(0, 0).copy_from(&a);
    chain
        .d_pose_i
        .fixed_view_mut::<3, 3>(0, 3)
        .copy_from(&(-a_ri * hat(&p_bi)));
    chain.d_pose_j.fixed_view_mut::<3, 3>(0, 0).copy_from(&(-a));
    chain
        .d_pose_j
        .fixed_view_mut::<3, 3>(0, 3)
        .copy_from(&(r_cb * hat(&p_bj)));
    chain
        .d_extrinsic
        .fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&(a_ri - r_cb));
    chain
        .d_extrinsic
        .fixed_view_mut::<3, 3>(0, 3)
        .copy_from(&(hat(&p_cj) - a_ri * ext.r * hat(p_ci)));
    chain.d_p_ci = a_ri * ext.r;
    chain
}

/// Writes a 2×C matrix row-major.
pub(crate) fn write<const C: usize>(m: &SMatrix<f64, 2, C>, out: &mut [f64]) {
    for r in 0..2 {
        for c in 0..C {
            out[r * C + c] = m[(r, c)];
        }
    }
}
