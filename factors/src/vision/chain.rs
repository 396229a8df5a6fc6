//! The shared chain `P_ci → P_bi → P_w → P_bj → P_cj` and its Jacobians.

use nalgebra::{Matrix3, SMatrix, Vector3};

use factorgraph::lie::Se3;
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

/// `P_cj` of the chain and what its Jacobians need (the poses as matrices, the intermediate
/// points).
pub(crate) struct Chain {
    pub p_cj: Vector3<f64>,
    p_ci: Vector3<f64>,
    p_bi: Vector3<f64>,
    p_bj: Vector3<f64>,
    r_i: Matrix3<f64>,
    r_j: Matrix3<f64>,
    r_bc: Matrix3<f64>,
}

/// `G · ∂P_cj/∂(·)` for a 2×3 `G` (the residual's derivative with respect to `P_cj`), with
/// respect to the tangent spaces of pose `i`, pose `j`, the extrinsic, and `P_ci` itself.
pub(crate) struct Reduced {
    pub d_pose_i: SMatrix<f64, 2, 6>,
    pub d_pose_j: SMatrix<f64, 2, 6>,
    /// Zero unless asked for.
    pub d_extrinsic: SMatrix<f64, 2, 6>,
    pub d_p_ci: SMatrix<f64, 2, 3>,
}

/// Transfers `p_ci` (camera `i`) to camera `j`:
/// `P_cj = R_bcᵀ (R_jᵀ (R_i (R_bc P_ci + p_bc) + p_i − p_j) − p_bc)`.
pub(crate) fn transfer(pose_i: &Se3, pose_j: &Se3, ext: &Se3, p_ci: &Vector3<f64>) -> Chain {
    let (pose_i, pose_j, ext) = (Frame::new(pose_i), Frame::new(pose_j), Frame::new(ext));
    let p_bi = ext.r * p_ci + ext.p;
    let p_w = pose_i.r * p_bi + pose_i.p;
    let p_bj = pose_j.r.tr_mul(&(p_w - pose_j.p));
    let p_cj = ext.r.tr_mul(&(p_bj - ext.p));
    Chain {
        p_cj,
        p_ci: *p_ci,
        p_bi,
        p_bj,
        r_i: pose_i.r,
        r_j: pose_j.r,
        r_bc: ext.r,
    }
}

/// `g · hat(v)` row by row: row `k` is `(g_k × v)ᵀ`.
#[inline(always)]
fn mul_hat(g: &SMatrix<f64, 2, 3>, v: &Vector3<f64>) -> SMatrix<f64, 2, 3> {
    let mut out = SMatrix::<f64, 2, 3>::zeros();
    for k in 0..2 {
        let (a, b, c) = (g[(k, 0)], g[(k, 1)], g[(k, 2)]);
        out[(k, 0)] = b * v.z - c * v.y;
        out[(k, 1)] = c * v.x - a * v.z;
        out[(k, 2)] = a * v.y - b * v.x;
    }
    out
}

impl Chain {
    /// The Jacobians of `g · P_cj` (see [`Reduced`]), `g` pushed through the chain from the
    /// left so that every product is 2×3 · 3×3:
    ///
    /// ```text
    /// g_c = g R_bcᵀ,  g_w = g_c R_jᵀ,  g_i = g_w R_i,  g_p = g_i R_bc
    /// ∂/∂(δp_i, δθ_i) = [g_w, −g_i hat(P_bi)]       ∂/∂(δp_j, δθ_j) = [−g_w, g_c hat(P_bj)]
    /// ∂/∂(δp_bc, δθ_bc) = [g_i − g_c, g hat(P_cj) − g_p hat(P_ci)]    ∂/∂P_ci = g_p
    /// ```
    ///
    /// (`δθ` right-multiplied rotation increments, as [`Se3Manifold::decoupled`](factorgraph::manifold::Se3Manifold)).
    /// The extrinsic block is computed only when `extrinsic` is `true`.
    pub(crate) fn reduced(&self, g: &SMatrix<f64, 2, 3>, extrinsic: bool) -> Reduced {
        let g_c = g * self.r_bc.transpose();
        let g_w = g_c * self.r_j.transpose();
        let g_i = g_w * self.r_i;
        let g_p = g_i * self.r_bc;
        let mut out = Reduced {
            d_pose_i: SMatrix::zeros(),
            d_pose_j: SMatrix::zeros(),
            d_extrinsic: SMatrix::zeros(),
            d_p_ci: g_p,
        };
        out.d_pose_i.fixed_view_mut::<2, 3>(0, 0).copy_from(&g_w);
        out.d_pose_i
            .fixed_view_mut::<2, 3>(0, 3)
            .copy_from(&(-mul_hat(&g_i, &self.p_bi)));
        out.d_pose_j.fixed_view_mut::<2, 3>(0, 0).copy_from(&(-g_w));
        out.d_pose_j
            .fixed_view_mut::<2, 3>(0, 3)
            .copy_from(&mul_hat(&g_c, &self.p_bj));
        if extrinsic {
            out.d_extrinsic
                .fixed_view_mut::<2, 3>(0, 0)
                .copy_from(&(g_i - g_c));
            out.d_extrinsic
                .fixed_view_mut::<2, 3>(0, 3)
                .copy_from(&(mul_hat(g, &self.p_cj) - mul_hat(&g_p, &self.p_ci)));
        }
        out
    }
}

/// Writes a 2×C matrix row-major.
pub(crate) fn write<const C: usize>(m: &SMatrix<f64, 2, C>, out: &mut [f64]) {
    let (row0, row1) = out[..2 * C].split_at_mut(C);
    for (c, column) in m.column_iter().enumerate() {
        row0[c] = column[0];
        row1[c] = column[1];
    }
}
