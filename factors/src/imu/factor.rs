//! The 15-dimensional IMU factor (VINS-Mono's `IMUFactor`, GTSAM's `ImuFactor`): reads the
//! blocks, asks the preintegrated delta for the error and its Jacobians, whitens and copies.

use nalgebra::{SMatrix, Vector3};

use factorgraph::{CostFunction, Jacobians};

use super::shared::Linearization;
use super::uncertainty::Matrix15;
use super::{storage, ImuError, ImuPreintegration, ImuState, SharedPreintegration};

const SIZES: [usize; 4] = [7, 9, 7, 9];
const TANGENT: [usize; 4] = [6, 9, 6, 9];
const SIZES_G: [usize; 5] = [7, 9, 7, 9, 3];
const TANGENT_G: [usize; 5] = [6, 9, 6, 9, 3];

/// Writes `S · J` (15 × C) row-major into `out`.
fn write_whitened<const C: usize>(s: &Matrix15, j: &SMatrix<f64, 15, C>, out: &mut [f64]) {
    let w = s * j;
    for (r, row) in out.chunks_exact_mut(C).take(15).enumerate() {
        for (c, v) in row.iter_mut().enumerate() {
            *v = w[(r, c)];
        }
    }
}

/// Evaluates the whitened residual of `lin` between the first four blocks of `parameters`,
/// with gravity `gravity` (`None`: the delta's own).
fn evaluate(
    lin: &Linearization,
    parameters: &[&[f64]],
    gravity: Option<&Vector3<f64>>,
    residuals: &mut [f64],
    jacobians: Option<Jacobians<'_, '_>>,
) -> bool {
    let [pose_i, sb_i, pose_j, sb_j, ..] = parameters else {
        return false;
    };
    let (Some(xi), Some(xj)) = (
        ImuState::from_blocks(pose_i, sb_i),
        ImuState::from_blocks(pose_j, sb_j),
    ) else {
        return false;
    };
    if residuals.len() < 15 {
        return false;
    }
    let g = gravity.unwrap_or(&lin.delta.gravity);
    let s = &lin.sqrt_information;
    let Some(jacobians) = jacobians else {
        let whitened = s * lin.delta.error(&xi, &xj, g);
        residuals[..15].copy_from_slice(whitened.as_slice());
        return whitened.iter().all(|v| v.is_finite());
    };
    let (r, j) = lin.delta.error_and_jacobians(&xi, &xj, g);
    let whitened = s * r;
    residuals[..15].copy_from_slice(whitened.as_slice());
    if !whitened.iter().all(|v| v.is_finite()) {
        return false;
    }
    if let Some(Some(out)) = jacobians.get_mut(0) {
        write_whitened(s, &j.pose_i, out);
    }
    if let Some(Some(out)) = jacobians.get_mut(1) {
        write_whitened(s, &j.speed_bias_i, out);
    }
    if let Some(Some(out)) = jacobians.get_mut(2) {
        write_whitened(s, &j.pose_j, out);
    }
    if let Some(Some(out)) = jacobians.get_mut(3) {
        write_whitened(s, &j.speed_bias_j, out);
    }
    if let Some(Some(out)) = jacobians.get_mut(4) {
        write_whitened(s, &j.gravity, out);
    }
    true
}

/// The IMU factor between frames `i` and `j` with gravity a constant of the preintegration's
/// parameters (VINS-Mono's `IMUFactor`, Ceres `SizedCostFunction<15, 7, 9, 7, 9>`).
///
/// **Blocks**: pose `T_wbi` `[p, q_xyzw]` (7), speed-bias `[v_i, b_a,i, b_g,i]` (9), pose `T_wbj`
/// (7), speed-bias `j` (9). **Residual** `S·r` with `r` and its Jacobians from
/// [`PreintegratedDelta::error_and_jacobians`](super::PreintegratedDelta::error_and_jacobians)
/// and `SᵀS = P⁻¹`; the Jacobians are given in the tangent spaces (`tangent_sizes = [6, 9, 6,
/// 9]`) of [`Se3Manifold::decoupled`](factorgraph::manifold::Se3Manifold) and ℝ⁹.
///
/// The deltas are read through a [`SharedPreintegration`] at each evaluation, so
/// [`SharedPreintegration::update_bias`] re-linearises the factor in place.
#[derive(Debug, Clone)]
pub struct ImuFactor {
    shared: SharedPreintegration,
}

impl ImuFactor {
    /// The factor for `preintegration` (copied into a new shared handle). Fails if the
    /// covariance is not positive definite or was not propagated.
    pub fn new(preintegration: &ImuPreintegration) -> Result<Self, ImuError> {
        Ok(Self::from_shared(SharedPreintegration::new(
            preintegration.clone(),
        )?))
    }

    /// The factor reading its deltas through `shared`.
    pub fn from_shared(shared: SharedPreintegration) -> Self {
        Self { shared }
    }

    /// The shared preintegration.
    pub fn shared(&self) -> &SharedPreintegration {
        &self.shared
    }

    /// The current whitening matrix `S` (`SᵀS = P⁻¹`).
    pub fn sqrt_information(&self) -> Matrix15 {
        self.shared.sqrt_information()
    }

    /// The gravity vector used.
    pub fn gravity(&self) -> Vector3<f64> {
        self.shared.read(|l| l.delta.gravity)
    }
}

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
        self.shared
            .read(|lin| evaluate(lin, parameters, None, residuals, jacobians))
    }
}

/// [`ImuFactor`] with gravity `g_w` as a fifth parameter block (3, Euclidean), for estimating
/// gravity (e.g. during initialisation); the parameters' gravity is not used.
/// Jacobians: `∂r_p/∂g = −½T² R_iᵀ`, `∂r_v/∂g = −T R_iᵀ`.
#[derive(Debug, Clone)]
pub struct ImuGravityFactor {
    shared: SharedPreintegration,
}

impl ImuGravityFactor {
    /// The factor for `preintegration`; gravity is the fifth block.
    pub fn new(preintegration: &ImuPreintegration) -> Result<Self, ImuError> {
        Ok(Self::from_shared(SharedPreintegration::new(
            preintegration.clone(),
        )?))
    }

    /// The factor reading its deltas through `shared`.
    pub fn from_shared(shared: SharedPreintegration) -> Self {
        Self { shared }
    }

    /// The shared preintegration.
    pub fn shared(&self) -> &SharedPreintegration {
        &self.shared
    }

    /// The current whitening matrix `S` (`SᵀS = P⁻¹`).
    pub fn sqrt_information(&self) -> Matrix15 {
        self.shared.sqrt_information()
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
        let Some(g) = parameters.get(4).and_then(|g| storage::read_vector3(g)) else {
            return false;
        };
        self.shared
            .read(|lin| evaluate(lin, parameters, Some(&g), residuals, jacobians))
    }
}
