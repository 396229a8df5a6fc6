//! Isotropic (chordal) relative-pose edges: the objective SE-Sync certifies.

use factorgraph::lie::{hat, rotation_2d, Se3};
use factorgraph::manifold::{Se2Retraction, Se3Retraction};
use factorgraph::value::BlockValue;
use factorgraph::{CostFunction, Jacobians};
use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};

use super::PoseGraphError;

/// The scalar weights `κ` (rotation) and `τ` (translation) of an isotropic edge.
///
/// From a g2o information matrix as SE-Sync's reader computes them (`SESync_utils.cpp`):
/// - 2-D: `τ = 2 / tr(Λ_t⁻¹)` (2×2 translational block), `κ = Λ_θθ`;
/// - 3-D: `τ = 3 / tr(Λ_t⁻¹)` (3×3 translational block), `κ = 3 / (2·tr(Λ_R⁻¹))` (3×3
///   rotational block).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IsotropicWeights {
    /// Rotational weight `κ`.
    pub kappa: f64,
    /// Translational weight `τ`.
    pub tau: f64,
}

impl IsotropicWeights {
    /// From a 3×3 row-major SE(2) information matrix (order `x y θ`).
    pub fn from_information_2d(information: &[f64]) -> Result<Self, PoseGraphError> {
        if information.len() != 9 {
            return Err(PoseGraphError::InvalidInformation { expected: 9 });
        }
        let t = Matrix2::new(
            information[0],
            information[1],
            information[3],
            information[4],
        );
        let tau = t
            .try_inverse()
            .map(|inv| 2.0 / inv.trace())
            .ok_or(PoseGraphError::InvalidInformation { expected: 9 })?;
        Self::checked(information[8], tau, 9)
    }

    /// From a 6×6 row-major SE(3) information matrix (order `x y z qx qy qz`).
    pub fn from_information_3d(information: &[f64]) -> Result<Self, PoseGraphError> {
        if information.len() != 36 {
            return Err(PoseGraphError::InvalidInformation { expected: 36 });
        }
        let block = |o: usize| Matrix3::from_fn(|r, c| information[(o + r) * 6 + o + c]);
        let bad = PoseGraphError::InvalidInformation { expected: 36 };
        let tau = block(0)
            .try_inverse()
            .map(|m| 3.0 / m.trace())
            .ok_or(bad.clone())?;
        let kappa = block(3)
            .try_inverse()
            .map(|m| 3.0 / (2.0 * m.trace()))
            .ok_or(bad)?;
        Self::checked(kappa, tau, 36)
    }

    fn checked(kappa: f64, tau: f64, expected: usize) -> Result<Self, PoseGraphError> {
        if kappa.is_finite() && tau.is_finite() && kappa >= 0.0 && tau >= 0.0 {
            Ok(Self { kappa, tau })
        } else {
            Err(PoseGraphError::InvalidInformation { expected })
        }
    }
}

/// Isotropic SE(3) edge over blocks `[x, y, z, qx, qy, qz, qw]`, 12 residuals
/// (`vec` column-major):
///
/// ```text
/// r = [ √τ (t_j − t_i − R_i t̃_ij) ;  √κ vec(R_j − R_i R̃_ij) ]
/// ```
///
/// `‖r‖² = τ‖t_j − t_i − R_i t̃‖² + κ‖R_j − R_i R̃‖_F²`, one term of SE-Sync's objective
/// `F` (so the problem's cost `½Σ‖r‖²` is `F/2`). Analytic tangent-space Jacobians
/// (decoupled: `∂/∂δθ_i` of `R_i` is `R_i[e_k]×`; group: translation columns times `R`).
#[derive(Clone, Debug)]
pub struct IsotropicPose3Edge {
    t_meas: Vector3<f64>,
    r_meas: Matrix3<f64>,
    sqrt_kappa: f64,
    sqrt_tau: f64,
    retraction: Se3Retraction,
}

impl IsotropicPose3Edge {
    /// An edge with measurement `T̃_ab` and weights, for blocks with the given retraction.
    pub fn new(
        measurement: &Se3,
        weights: IsotropicWeights,
        retraction: Se3Retraction,
    ) -> Result<Self, PoseGraphError> {
        let Se3 {
            translation: t_meas,
            rotation: q,
        } = super::edges::finite_se3(measurement)?;
        Ok(Self {
            t_meas,
            r_meas: q.to_rotation_matrix().into_inner(),
            sqrt_kappa: weights.kappa.sqrt(),
            sqrt_tau: weights.tau.sqrt(),
            retraction,
        })
    }
}

impl CostFunction for IsotropicPose3Edge {
    fn num_residuals(&self) -> usize {
        12
    }

    fn parameter_block_sizes(&self) -> &[usize] {
        &[7, 7]
    }

    fn tangent_sizes(&self) -> Option<&[usize]> {
        Some(&[6, 6])
    }

    fn evaluate(
        &self,
        parameters: &[&[f64]],
        residuals: &mut [f64],
        jacobians: Option<Jacobians<'_, '_>>,
    ) -> bool {
        let (Ok(pose_i), Ok(pose_j)) = (Se3::read(parameters[0]), Se3::read(parameters[1])) else {
            return false;
        };
        let (ti, tj) = (pose_i.translation, pose_j.translation);
        let (ri, rj) = (pose_i.rotation_matrix(), pose_j.rotation_matrix());
        let et = (tj - ti - ri * self.t_meas) * self.sqrt_tau;
        let er = (rj - ri * self.r_meas) * self.sqrt_kappa;
        residuals[..3].copy_from_slice(et.as_slice());
        residuals[3..12].copy_from_slice(er.as_slice());
        let Some(jacobians) = jacobians else {
            return true;
        };
        let group = self.retraction == Se3Retraction::Group;
        if let Some(ja) = jacobians[0].as_deref_mut() {
            ja[..72].fill(0.0);
            let jt = if group { -ri } else { -Matrix3::identity() } * self.sqrt_tau;
            let jr = ri * hat(&self.t_meas) * self.sqrt_tau;
            for r in 0..3 {
                for c in 0..3 {
                    ja[r * 6 + c] = jt[(r, c)];
                    ja[r * 6 + 3 + c] = jr[(r, c)];
                }
            }
            for k in 0..3 {
                let m = ri * hat(&Vector3::ith(k, 1.0)) * self.r_meas * (-self.sqrt_kappa);
                for (idx, v) in m.iter().enumerate() {
                    ja[(3 + idx) * 6 + 3 + k] = *v;
                }
            }
        }
        if let Some(jb) = jacobians[1].as_deref_mut() {
            jb[..72].fill(0.0);
            let jt = if group { rj } else { Matrix3::identity() } * self.sqrt_tau;
            for r in 0..3 {
                for c in 0..3 {
                    jb[r * 6 + c] = jt[(r, c)];
                }
            }
            for k in 0..3 {
                let m = rj * hat(&Vector3::ith(k, 1.0)) * self.sqrt_kappa;
                for (idx, v) in m.iter().enumerate() {
                    jb[(3 + idx) * 6 + 3 + k] = *v;
                }
            }
        }
        true
    }
}

/// Isotropic SE(2) edge over blocks `[x, y, θ]`, 6 residuals (`vec` column-major):
/// `r = [ √τ (t_j − t_i − R_i t̃_ij) ; √κ vec(R_j − R_i R̃_ij) ]` with 2×2 rotations.
#[derive(Clone, Debug)]
pub struct IsotropicPose2Edge {
    t_meas: Vector2<f64>,
    r_meas: Matrix2<f64>,
    sqrt_kappa: f64,
    sqrt_tau: f64,
    retraction: Se2Retraction,
}

impl IsotropicPose2Edge {
    /// An edge with measurement `[dx, dy, dθ]` and weights, for blocks with the given
    /// retraction.
    pub fn new(
        measurement: &[f64; 3],
        weights: IsotropicWeights,
        retraction: Se2Retraction,
    ) -> Result<Self, PoseGraphError> {
        if !measurement.iter().all(|v| v.is_finite()) {
            return Err(PoseGraphError::InvalidMeasurement);
        }
        Ok(Self {
            t_meas: Vector2::new(measurement[0], measurement[1]),
            r_meas: rotation_2d(measurement[2]),
            sqrt_kappa: weights.kappa.sqrt(),
            sqrt_tau: weights.tau.sqrt(),
            retraction,
        })
    }
}

impl CostFunction for IsotropicPose2Edge {
    fn num_residuals(&self) -> usize {
        6
    }

    fn parameter_block_sizes(&self) -> &[usize] {
        &[3, 3]
    }

    fn tangent_sizes(&self) -> Option<&[usize]> {
        Some(&[3, 3])
    }

    fn evaluate(
        &self,
        parameters: &[&[f64]],
        residuals: &mut [f64],
        jacobians: Option<Jacobians<'_, '_>>,
    ) -> bool {
        let (a, b) = (parameters[0], parameters[1]);
        let (ri, rj) = (rotation_2d(a[2]), rotation_2d(b[2]));
        let ti = Vector2::new(a[0], a[1]);
        let tj = Vector2::new(b[0], b[1]);
        let et = (tj - ti - ri * self.t_meas) * self.sqrt_tau;
        let er = (rj - ri * self.r_meas) * self.sqrt_kappa;
        residuals[..2].copy_from_slice(et.as_slice());
        residuals[2..6].copy_from_slice(er.as_slice());
        if !residuals[..6].iter().all(|v| v.is_finite()) {
            return false;
        }
        let Some(jacobians) = jacobians else {
            return true;
        };
        let gen = Matrix2::new(0.0, -1.0, 1.0, 0.0);
        let group = self.retraction == Se2Retraction::Group;
        if let Some(ja) = jacobians[0].as_deref_mut() {
            let jt = if group { -ri } else { -Matrix2::identity() } * self.sqrt_tau;
            let jth = ri * gen * self.t_meas * (-self.sqrt_tau);
            let jr = ri * gen * self.r_meas * (-self.sqrt_kappa);
            for r in 0..2 {
                ja[r * 3] = jt[(r, 0)];
                ja[r * 3 + 1] = jt[(r, 1)];
                ja[r * 3 + 2] = jth[r];
            }
            for (idx, v) in jr.iter().enumerate() {
                ja[(2 + idx) * 3] = 0.0;
                ja[(2 + idx) * 3 + 1] = 0.0;
                ja[(2 + idx) * 3 + 2] = *v;
            }
        }
        if let Some(jb) = jacobians[1].as_deref_mut() {
            let jt = if group { rj } else { Matrix2::identity() } * self.sqrt_tau;
            let jr = rj * gen * self.sqrt_kappa;
            for r in 0..2 {
                jb[r * 3] = jt[(r, 0)];
                jb[r * 3 + 1] = jt[(r, 1)];
                jb[r * 3 + 2] = 0.0;
            }
            for (idx, v) in jr.iter().enumerate() {
                jb[(2 + idx) * 3] = 0.0;
                jb[(2 + idx) * 3 + 1] = 0.0;
                jb[(2 + idx) * 3 + 2] = *v;
            }
        }
        true
    }
}
