//! Consistency of the window's estimate: the covariance of frame poses from the window problem
//! and the normalised estimation error squared (NEES) against a reference.
//!
//! **Covariance.** At the window's current values, with the Jacobian `J` of every residual in it
//! (IMU factors, projections with their robust loss through Ceres' corrector, the marginal
//! prior), `C = (JᵀJ)⁻¹` ([`solvers::Covariance`]); the pose block of frame `k` has the tangent
//! of [`Se3Manifold::decoupled`](factorgraph::manifold::Se3Manifold::decoupled),
//! `[δp (world, m), δθ (body, rad)]` with `T ⊞ δ = (p + δp, q ⊗ Exp(δθ))`. A constant block (the
//! oldest pose before the first prior) has zero covariance: the others are relative to it.
//!
//! **NEES.** For a reference pose `T_ref` the error is `ε = T_ref ⊟ T̂` in the same tangent
//! ([`pose_error`]), and `NEES = εᵀ C⁻¹ ε` ([`nees`]). For a consistent estimator with Gaussian
//! errors it is χ²-distributed with `dim ε` degrees of freedom (mean `dim ε`, for a pose 6);
//! [`NeesSummary`] reports the mean over time and the fraction inside the two-sided 95 % band.

use factorgraph::lie::{log_so3, Se3};
use factorgraph::stats::chi2_quantile;
use nalgebra::{DMatrix, DVector, Vector6};
use serde::{Deserialize, Serialize};
use solvers::{Covariance, CovarianceOptions};

use super::window::{SlidingWindow, WindowError};

/// `ε = T_ref ⊟ T̂ = [p_ref − p̂ (world), Log(q̂⁻¹ ⊗ q_ref) (body)]` (m, rad), the tangent of the
/// window's pose blocks, so that `T_ref = T̂ ⊞ ε`.
pub fn pose_error(estimate: &Se3, reference: &Se3) -> Vector6<f64> {
    let dp = reference.translation - estimate.translation;
    let dtheta = log_so3(&(estimate.rotation.inverse() * reference.rotation));
    Vector6::new(dp.x, dp.y, dp.z, dtheta.x, dtheta.y, dtheta.z)
}

/// `εᵀ C⁻¹ ε`; `None` when the sizes differ or `C` is not positive definite.
pub fn nees(error: &DVector<f64>, covariance: &DMatrix<f64>) -> Option<f64> {
    if covariance.nrows() != error.len() || covariance.ncols() != error.len() {
        return None;
    }
    let chol = covariance.clone().cholesky()?;
    let v = error.dot(&chol.solve(error));
    v.is_finite().then_some(v)
}

/// NEES values over a run, summarised.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct NeesSummary {
    /// Number of NEES values.
    pub count: usize,
    /// Degrees of freedom of each value (6 for a pose).
    pub dof: usize,
    /// Mean NEES (a consistent estimator: `dof`).
    pub mean: f64,
    /// Median NEES (a consistent estimator: the χ² median, ≈ `dof − 2/3`).
    pub median: f64,
    /// The two-sided 95 % χ² band `[q(2.5 %), q(97.5 %)]`.
    pub band_95: [f64; 2],
    /// Fraction of the values inside `band_95` (a consistent estimator: 0.95).
    pub fraction_in_band_95: f64,
    /// Fraction above the band (an over-confident covariance raises it).
    pub fraction_above_band_95: f64,
}

impl NeesSummary {
    /// The summary of `values` (non-finite values are skipped) of `dof` degrees of freedom.
    pub fn new(values: &[f64], dof: usize) -> Self {
        let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
        v.sort_by(f64::total_cmp);
        let band_95 = [chi2_quantile(dof, 0.025), chi2_quantile(dof, 0.975)];
        let n = v.len();
        if n == 0 {
            return Self {
                dof,
                band_95,
                ..Self::default()
            };
        }
        let inside = v
            .iter()
            .filter(|x| (band_95[0]..=band_95[1]).contains(*x))
            .count();
        let above = v.iter().filter(|x| **x > band_95[1]).count();
        Self {
            count: n,
            dof,
            mean: v.iter().sum::<f64>() / n as f64,
            median: if n % 2 == 1 {
                v[n / 2]
            } else {
                0.5 * (v[n / 2 - 1] + v[n / 2])
            },
            band_95,
            fraction_in_band_95: inside as f64 / n as f64,
            fraction_above_band_95: above as f64 / n as f64,
        }
    }
}

impl SlidingWindow {
    /// The joint covariance (tangent `[δp, δθ]` per pose, in the order of `frames`, `6n × 6n`) of
    /// the poses of `frames` from the window problem as it is now (see the module docs). Call it
    /// after a solve and before the marginalisation, while the visual part is in the problem.
    pub fn pose_covariance(&self, frames: &[usize]) -> Result<DMatrix<f64>, WindowError> {
        let blocks = frames
            .iter()
            .map(|&k| {
                self.frames
                    .get(k)
                    .map(|f| f.pose)
                    .ok_or(WindowError::NoSuchFrame {
                        index: k,
                        len: self.frames.len(),
                    })
            })
            .collect::<Result<Vec<_>, _>>()?;
        let mut pairs = Vec::with_capacity(blocks.len() * (blocks.len() + 1) / 2);
        for (i, a) in blocks.iter().enumerate() {
            for b in &blocks[i..] {
                pairs.push((*a, *b));
            }
        }
        let covariance = Covariance::compute(&self.problem, &pairs, &CovarianceOptions::default())?;
        let n = blocks.len();
        let mut out = DMatrix::zeros(6 * n, 6 * n);
        for (i, (&a, &frame)) in blocks.iter().zip(frames).enumerate() {
            for (j, &b) in blocks.iter().enumerate().skip(i) {
                let c = covariance
                    .block(a, b)
                    .ok_or(WindowError::BadState { index: frame })?;
                out.view_mut((6 * i, 6 * j), (6, 6)).copy_from(&c);
                out.view_mut((6 * j, 6 * i), (6, 6))
                    .copy_from(&c.transpose());
            }
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{UnitQuaternion, Vector3};

    #[test]
    fn pose_error_is_the_decoupled_tangent() {
        let est = Se3::new(
            UnitQuaternion::from_scaled_axis(Vector3::new(0.2, -0.1, 1.0)),
            Vector3::new(1.0, 2.0, 3.0),
        );
        let delta = Vector3::new(0.01, 0.02, -0.03);
        let reference = Se3::new(
            est.rotation * UnitQuaternion::from_scaled_axis(delta),
            est.translation + Vector3::new(0.1, 0.0, -0.2),
        );
        let e = pose_error(&est, &reference);
        assert!((e.fixed_rows::<3>(0) - Vector3::new(0.1, 0.0, -0.2)).norm() < 1e-12);
        assert!((e.fixed_rows::<3>(3) - delta).norm() < 1e-12);
    }

    #[test]
    fn nees_summary_of_exact_chi2_quantiles() {
        let values: Vec<f64> = (1..100)
            .map(|i| chi2_quantile(6, i as f64 / 100.0))
            .collect();
        let s = NeesSummary::new(&values, 6);
        assert_eq!(s.count, 99);
        assert!((s.median - chi2_quantile(6, 0.5)).abs() < 1e-9);
        assert!((s.fraction_in_band_95 - 95.0 / 99.0).abs() < 1e-12);
        let e = DVector::from_vec(vec![1.0, 2.0]);
        let c = DMatrix::from_diagonal(&DVector::from_vec(vec![0.25, 4.0]));
        assert!((nees(&e, &c).unwrap() - 5.0).abs() < 1e-12);
        assert!(nees(&e, &DMatrix::zeros(2, 2)).is_none());
    }
}
