//! Image-plane (pixel) reprojection factors through a pinhole camera.

use nalgebra::{SMatrix, Vector2, Vector3};

use factorgraph::lie::hat;
use factorgraph::{CostFunction, Jacobians};

use super::chain::{read_pose, transfer, write};
use super::PinholeCamera;

/// Smallest accepted depth in front of the camera (m).
const MIN_DEPTH: f64 = 1e-6;

/// Pixel residual `s (π(P_c) − uv)` and `∂r/∂P_c`; `None` behind the camera.
fn pixel_residual(
    camera: &PinholeCamera,
    p_c: &Vector3<f64>,
    uv: &Vector2<f64>,
    s: f64,
) -> Option<(Vector2<f64>, SMatrix<f64, 2, 3>)> {
    if p_c.z.is_nan() || p_c.z <= MIN_DEPTH {
        return None;
    }
    let iz = 1.0 / p_c.z;
    let r = Vector2::new(
        camera.fx * p_c.x * iz + camera.cx - uv.x,
        camera.fy * p_c.y * iz + camera.cy - uv.y,
    ) * s;
    let d = SMatrix::<f64, 2, 3>::new(
        camera.fx * iz,
        0.0,
        -camera.fx * p_c.x * iz * iz,
        0.0,
        camera.fy * iz,
        -camera.fy * p_c.y * iz * iz,
    ) * s;
    Some((r, d))
}

/// The pixel reprojection factor of an inverse-depth feature anchored in frame `i` and observed
/// at pixel `uv_j` in frame `j` (same blocks as
/// [`UnitSphereFactor`](super::UnitSphereFactor): pose `i`, pose `j`, extrinsic `T_bc`, inverse
/// depth; tangent sizes `[6, 6, 6, 1]`).
///
/// **Residual** (2, pixels): `r = s (π(P_cj) − uv_j)`, `π` the [`PinholeCamera`] projection,
/// `s = 1/σ_px`. The anchor ray is the normalised point of the first observation
/// ([`PinholeCamera::unproject`]), so `λ` is the inverse depth. Evaluation fails for a point at
/// or behind camera `j`, or `λ ≈ 0`.
#[derive(Debug, Clone, PartialEq)]
pub struct PinholeFactor {
    camera: PinholeCamera,
    ray_i: Vector3<f64>,
    uv_j: Vector2<f64>,
    sqrt_information: f64,
}

impl PinholeFactor {
    /// From the pixels of the anchor observation `uv_i` and of the observation `uv_j`, and the
    /// pixel standard deviation `pixel_sigma`.
    pub fn new(
        camera: PinholeCamera,
        uv_i: Vector2<f64>,
        uv_j: Vector2<f64>,
        pixel_sigma: f64,
    ) -> Self {
        Self {
            camera,
            ray_i: camera.unproject(&uv_i),
            uv_j,
            sqrt_information: 1.0 / pixel_sigma,
        }
    }
}

const SIZES: [usize; 4] = [7, 7, 7, 1];
const TANGENT: [usize; 4] = [6, 6, 6, 1];

impl CostFunction for PinholeFactor {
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
        if parameters.len() < 4 || residuals.len() < 2 {
            return false;
        }
        let (Some(pose_i), Some(pose_j), Some(ext)) = (
            read_pose(parameters[0]),
            read_pose(parameters[1]),
            read_pose(parameters[2]),
        ) else {
            return false;
        };
        let Some(&lambda) = parameters[3].first() else {
            return false;
        };
        if !(lambda.is_finite() && lambda.abs() > 1e-12) {
            return false;
        }
        let p_ci = self.ray_i / lambda;
        let chain = transfer(&pose_i, &pose_j, &ext, &p_ci);
        let Some((r, reduce)) =
            pixel_residual(&self.camera, &chain.p_cj, &self.uv_j, self.sqrt_information)
        else {
            return false;
        };
        residuals[0] = r.x;
        residuals[1] = r.y;
        let Some(jacobians) = jacobians else {
            return true;
        };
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
        if let Some(Some(out)) = jacobians.get_mut(3) {
            let d = d.d_p_ci * (-self.ray_i / (lambda * lambda));
            out[0] = d.x;
            out[1] = d.y;
        }
        true
    }
}

/// The pixel reprojection factor of a 3-D landmark `P_w` observed at `uv` from pose `T_wb`
/// through the extrinsic `T_bc`: `P_c = R_bcᵀ(R_wbᵀ(P_w − p_wb) − t_bc)`,
/// `r = s (π(P_c) − uv)`, `s = 1/σ_px`.
///
/// **Blocks**: pose (7), extrinsic (7), point (3); tangent sizes `[6, 6, 3]`. Jacobians:
/// `∂P_c/∂δp = −R_bcᵀR_wbᵀ`, `∂P_c/∂δθ = R_bcᵀ[P_b]×`, `∂P_c/∂δt_bc = −R_bcᵀ`,
/// `∂P_c/∂δφ_bc = [P_c]×`, `∂P_c/∂P_w = R_bcᵀR_wbᵀ`.
#[derive(Debug, Clone, PartialEq)]
pub struct PinholeLandmarkFactor {
    camera: PinholeCamera,
    uv: Vector2<f64>,
    sqrt_information: f64,
}

impl PinholeLandmarkFactor {
    /// An observation at pixel `uv` with standard deviation `pixel_sigma`.
    pub fn new(camera: PinholeCamera, uv: Vector2<f64>, pixel_sigma: f64) -> Self {
        Self {
            camera,
            uv,
            sqrt_information: 1.0 / pixel_sigma,
        }
    }
}

const SIZES_L: [usize; 3] = [7, 7, 3];
const TANGENT_L: [usize; 3] = [6, 6, 3];

impl CostFunction for PinholeLandmarkFactor {
    fn num_residuals(&self) -> usize {
        2
    }
    fn parameter_block_sizes(&self) -> &[usize] {
        &SIZES_L
    }
    fn tangent_sizes(&self) -> Option<&[usize]> {
        Some(&TANGENT_L)
    }
    fn evaluate(
        &self,
        parameters: &[&[f64]],
        residuals: &mut [f64],
        jacobians: Option<Jacobians<'_, '_>>,
    ) -> bool {
        if parameters.len() < 3 || residuals.len() < 2 || parameters[2].len() < 3 {
            return false;
        }
        let (Some(pose), Some(ext)) = (read_pose(parameters[0]), read_pose(parameters[1])) else {
            return false;
        };
        let p_w = Vector3::new(parameters[2][0], parameters[2][1], parameters[2][2]);
        let r_wb = pose.rotation_matrix();
        let p_b = r_wb.transpose() * (p_w - pose.translation);
        let r_cb = ext.rotation_matrix().transpose();
        let p_c = r_cb * (p_b - ext.translation);
        let Some((r, reduce)) = pixel_residual(&self.camera, &p_c, &self.uv, self.sqrt_information)
        else {
            return false;
        };
        residuals[0] = r.x;
        residuals[1] = r.y;
        let Some(jacobians) = jacobians else {
            return true;
        };
        let a = r_cb * r_wb.transpose();
        if let Some(Some(out)) = jacobians.get_mut(0) {
            let mut d = SMatrix::<f64, 3, 6>::zeros();
            d.fixed_view_mut::<3, 3>(0, 0).copy_from(&(-a));
            d.fixed_view_mut::<3, 3>(0, 3)
                .copy_from(&(r_cb * hat(&p_b)));
            write(&(reduce * d), out);
        }
        if let Some(Some(out)) = jacobians.get_mut(1) {
            let mut d = SMatrix::<f64, 3, 6>::zeros();
            d.fixed_view_mut::<3, 3>(0, 0).copy_from(&(-r_cb));
            d.fixed_view_mut::<3, 3>(0, 3).copy_from(&hat(&p_c));
            write(&(reduce * d), out);
        }
        if let Some(Some(out)) = jacobians.get_mut(2) {
            write(&(reduce * a), out);
        }
        true
    }
}
