//! The shared chain `P_ci → P_bi → P_w → P_bj → P_cj` and its Jacobians.

use nalgebra::{Matrix3, SMatrix, Vector3};

use factorgraph::lie::{hat, Se3};
use factorgraph::value::BlockValue;

/// Reads a pose block `[p, q_xyzw]` (normalised; `None` for a short, non-finite or zero-norm
/// block).
pub(crate) fn read_pose(x: &[f64]) -> Option<Se3> {
    x.get(..7).and_then(|x| Se3::read(x).ok())
}

/// A pose with its rotation as a matrix, the form the chain's Jacobians use.
struct Frame {
    p: Vector3<f64>,
    r: Matrix3<f64>,
}

impl Frame {
    fn new(t: &Se3) -> Self {
        Self {
            p: t.translation,
            r: t.rotation_matrix(),
        }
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
    pose_i: &Se3,
    pose_j: &Se3,
    ext: &Se3,
    p_ci: &Vector3<f64>,
    jacobians: bool,
) -> Chain {
    let (pose_i, pose_j, ext) = (Frame::new(pose_i), Frame::new(pose_j), Frame::new(ext));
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
