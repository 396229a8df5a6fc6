//! Prior factors on SE(2)/SE(3) poses and on Euclidean blocks.

use factorgraph::lie::{hat, rotation_2d, wrap_angle, Se3};
use factorgraph::manifold::{Se2Retraction, Se3Retraction};
use factorgraph::value::BlockValue;
use factorgraph::{CostFunction, Jacobians};
use nalgebra::{Matrix3, UnitQuaternion, Vector3};

use super::linalg::{mat_vec, put3, sqrt_information, whiten_into};
use super::PoseGraphError;

/// A prior `T̄` on an SE(3) pose `[x, y, z, qx, qy, qz, qw]`: the error of `T̄⁻¹·T`,
/// `e = [R̄ᵀ(p − p̄) ; 2·vec(q̄⁻¹ ⊗ q)]`, `r = S·e` with `SᵀS = Λ` (6×6, order `x y z qx qy qz`).
#[derive(Clone, Debug)]
pub struct PosePrior3 {
    p_prior: Vector3<f64>,
    r_prior_t: Matrix3<f64>,
    q_prior_inv: UnitQuaternion<f64>,
    sqrt_info: [[f64; 6]; 6],
    retraction: Se3Retraction,
}

impl PosePrior3 {
    /// A prior at `pose` with 6×6 row-major information, for a block with `retraction`.
    pub fn new(
        pose: &Se3,
        information: &[f64],
        retraction: Se3Retraction,
    ) -> Result<Self, PoseGraphError> {
        let Se3 {
            translation: p_prior,
            rotation: q,
        } = super::edges::finite_se3(pose)?;
        let sqrt_info = sqrt_information::<6>(information)
            .ok_or(PoseGraphError::InvalidInformation { expected: 36 })?;
        Ok(Self {
            p_prior,
            r_prior_t: q.to_rotation_matrix().into_inner().transpose(),
            q_prior_inv: q.inverse(),
            sqrt_info,
            retraction,
        })
    }
}

impl CostFunction for PosePrior3 {
    fn num_residuals(&self) -> usize {
        6
    }

    fn parameter_block_sizes(&self) -> &[usize] {
        &[7]
    }

    fn tangent_sizes(&self) -> Option<&[usize]> {
        Some(&[6])
    }

    fn evaluate(
        &self,
        parameters: &[&[f64]],
        residuals: &mut [f64],
        jacobians: Option<Jacobians<'_, '_>>,
    ) -> bool {
        let Ok(Se3 {
            translation: p,
            rotation: q,
        }) = Se3::read(parameters[0])
        else {
            return false;
        };
        let et = self.r_prior_t * (p - self.p_prior);
        let qe = (self.q_prior_inv * q).into_inner();
        let (w, v) = if qe.w < 0.0 {
            (-qe.w, -qe.imag())
        } else {
            (qe.w, qe.imag())
        };
        let e = [et.x, et.y, et.z, 2.0 * v.x, 2.0 * v.y, 2.0 * v.z];
        residuals[..6].copy_from_slice(&mat_vec(&self.sqrt_info, &e));
        if let Some(j0) = jacobians.and_then(|j| j[0].as_deref_mut()) {
            let mut j = [[0.0; 6]; 6];
            let jt = match self.retraction {
                Se3Retraction::Decoupled => self.r_prior_t,
                Se3Retraction::Group => self.r_prior_t * q.to_rotation_matrix().into_inner(),
            };
            put3(&mut j, 0, 0, &jt);
            put3(&mut j, 3, 3, &(Matrix3::identity() * w + hat(&v)));
            whiten_into(&self.sqrt_info, &j, j0);
        }
        true
    }
}

/// A prior `(p̄, θ̄)` on an SE(2) pose `[x, y, θ]`:
/// `e = [R(θ̄)ᵀ(p − p̄) ; wrap(θ − θ̄)]`, `r = S·e` (3×3 information, order `x y θ`).
#[derive(Clone, Debug)]
pub struct PosePrior2 {
    prior: [f64; 3],
    sqrt_info: [[f64; 3]; 3],
    retraction: Se2Retraction,
}

impl PosePrior2 {
    /// A prior at `pose` with 3×3 row-major information, for a block with `retraction`.
    pub fn new(
        pose: &[f64; 3],
        information: &[f64],
        retraction: Se2Retraction,
    ) -> Result<Self, PoseGraphError> {
        if !pose.iter().all(|v| v.is_finite()) {
            return Err(PoseGraphError::InvalidMeasurement);
        }
        let sqrt_info = sqrt_information::<3>(information)
            .ok_or(PoseGraphError::InvalidInformation { expected: 9 })?;
        Ok(Self {
            prior: *pose,
            sqrt_info,
            retraction,
        })
    }
}

impl CostFunction for PosePrior2 {
    fn num_residuals(&self) -> usize {
        3
    }

    fn parameter_block_sizes(&self) -> &[usize] {
        &[3]
    }

    fn tangent_sizes(&self) -> Option<&[usize]> {
        Some(&[3])
    }

    fn evaluate(
        &self,
        parameters: &[&[f64]],
        residuals: &mut [f64],
        jacobians: Option<Jacobians<'_, '_>>,
    ) -> bool {
        let x = parameters[0];
        let rt = rotation_2d(self.prior[2]).transpose();
        let d = nalgebra::Vector2::new(x[0] - self.prior[0], x[1] - self.prior[1]);
        let et = rt * d;
        let e = [et.x, et.y, wrap_angle(x[2] - self.prior[2])];
        if !e.iter().all(|v| v.is_finite()) {
            return false;
        }
        residuals[..3].copy_from_slice(&mat_vec(&self.sqrt_info, &e));
        if let Some(j0) = jacobians.and_then(|j| j[0].as_deref_mut()) {
            let m = match self.retraction {
                Se2Retraction::Decoupled => rt,
                Se2Retraction::Group => rt * rotation_2d(x[2]),
            };
            let j = [
                [m[(0, 0)], m[(0, 1)], 0.0],
                [m[(1, 0)], m[(1, 1)], 0.0],
                [0.0, 0.0, 1.0],
            ];
            whiten_into(&self.sqrt_info, &j, j0);
        }
        true
    }
}

/// A Gaussian prior on a Euclidean block: `r = S·(x − μ)`, `SᵀS = Λ` (`n × n`).
#[derive(Clone, Debug)]
pub struct EuclideanPrior {
    mean: Vec<f64>,
    /// Row-major `n × n`.
    sqrt_info: Vec<f64>,
    sizes: [usize; 1],
}

impl EuclideanPrior {
    /// A prior with mean `mean` (size `n`) and row-major `n × n` information.
    pub fn new(mean: &[f64], information: &[f64]) -> Result<Self, PoseGraphError> {
        let n = mean.len();
        if information.len() != n * n || !information.iter().chain(mean).all(|v| v.is_finite()) {
            return Err(PoseGraphError::InvalidInformation { expected: n * n });
        }
        let m = nalgebra::DMatrix::from_fn(n, n, |r, c| {
            0.5 * (information[r * n + c] + information[c * n + r])
        });
        let s = match m.clone().cholesky() {
            Some(ch) => ch.l().transpose(),
            None => {
                let eig = m.symmetric_eigen();
                let mut s = eig.eigenvectors.transpose();
                for r in 0..n {
                    let l = eig.eigenvalues[r].max(0.0).sqrt();
                    for c in 0..n {
                        s[(r, c)] *= l;
                    }
                }
                s
            }
        };
        let sqrt_info = (0..n * n).map(|i| s[(i / n, i % n)]).collect();
        Ok(Self {
            mean: mean.to_vec(),
            sqrt_info,
            sizes: [n],
        })
    }

    /// A prior with isotropic standard deviation `sigma`.
    pub fn isotropic(mean: &[f64], sigma: f64) -> Result<Self, PoseGraphError> {
        let n = mean.len();
        let w = 1.0 / (sigma * sigma);
        let info: Vec<f64> = (0..n * n)
            .map(|i| if i / n == i % n { w } else { 0.0 })
            .collect();
        Self::new(mean, &info)
    }
}

impl CostFunction for EuclideanPrior {
    fn num_residuals(&self) -> usize {
        self.sizes[0]
    }

    fn parameter_block_sizes(&self) -> &[usize] {
        &self.sizes
    }

    fn evaluate(
        &self,
        parameters: &[&[f64]],
        residuals: &mut [f64],
        jacobians: Option<Jacobians<'_, '_>>,
    ) -> bool {
        let n = self.sizes[0];
        let x = parameters[0];
        for r in 0..n {
            residuals[r] = (0..n)
                .map(|c| self.sqrt_info[r * n + c] * (x[c] - self.mean[c]))
                .sum();
        }
        if let Some(j0) = jacobians.and_then(|j| j[0].as_deref_mut()) {
            j0[..n * n].copy_from_slice(&self.sqrt_info);
        }
        residuals[..n].iter().all(|v| v.is_finite())
    }
}
