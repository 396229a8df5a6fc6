//! Levenberg-Marquardt as in Ceres' `LevenbergMarquardtStrategy`.
//!
//! Step: `(JᵀJ + D²) δ = −Jᵀr` with `D² = diag(JᵀJ) / Δ`, the diagonal clamped to
//! `[min_lm_diagonal, max_lm_diagonal]`. Radius update on acceptance with gain ratio ρ:
//! `Δ ← Δ / max(1/κ, 1 − (2ρ − 1)³)` (`κ` = [`Options::max_radius_increase`]; Ceres' ⅓ is
//! `κ = 3`); on rejection `Δ ← Δ / ν`, `ν ← 2ν` (Nielsen).

use factorgraph::program::BlockSparseMatrix;

use super::{StepOutcome, Strategy};
use crate::linear::{LinearSolver, LinearSolverError};
use crate::options::Options;

pub(crate) struct LevenbergMarquardtStrategy {
    radius: f64,
    max_radius: f64,
    min_factor: f64,
    decrease_factor: f64,
    min_diagonal: f64,
    max_diagonal: f64,
    diagonal: Vec<f64>,
}

impl LevenbergMarquardtStrategy {
    pub fn new(options: &Options) -> Self {
        Self {
            radius: options.initial_trust_region_radius,
            max_radius: options.max_trust_region_radius,
            min_factor: 1.0 / options.max_radius_increase,
            decrease_factor: 2.0,
            min_diagonal: options.min_lm_diagonal,
            max_diagonal: options.max_lm_diagonal,
            diagonal: Vec::new(),
        }
    }
}

impl Strategy for LevenbergMarquardtStrategy {
    fn compute_step(
        &mut self,
        jacobian: &BlockSparseMatrix,
        residuals: &[f64],
        column_norms: &[f64],
        linear_solver: &mut dyn LinearSolver,
        step: &mut [f64],
    ) -> StepOutcome {
        self.diagonal.clear();
        self.diagonal.extend(
            column_norms
                .iter()
                .map(|d| (d.clamp(self.min_diagonal, self.max_diagonal) / self.radius).sqrt()),
        );
        // The step solves (JᵀJ + D²) δ = −Jᵀr: solved for b = r and negated (the subproblem
        // is linear in b, and negation is exact), so no negated copy of the residuals (one
        // vector of the residual dimension: 16 MB at a million observations) is kept.
        match linear_solver.solve(jacobian, residuals, &self.diagonal, step) {
            Ok(s) => {
                step.iter_mut().for_each(|v| *v = -*v);
                StepOutcome::Ok {
                    linear_solver_iterations: s.iterations,
                }
            }
            Err(LinearSolverError::Fatal(m)) => StepOutcome::Fatal(m),
            Err(e) => StepOutcome::Failure(e.to_string()),
        }
    }

    fn step_accepted(&mut self, quality: f64) {
        let factor = (1.0 - (2.0 * quality - 1.0).powi(3)).max(self.min_factor);
        self.radius = (self.radius / factor).min(self.max_radius);
        self.decrease_factor = 2.0;
    }

    fn step_rejected(&mut self, _quality: f64) {
        self.radius /= self.decrease_factor;
        self.decrease_factor *= 2.0;
    }

    fn step_is_invalid(&mut self) {
        self.step_rejected(0.0);
    }

    fn radius(&self) -> f64 {
        self.radius
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    //! The LM step against the normal equations written out densely here, and the radius rules.
    use std::sync::Arc;

    use factorgraph::program::{BlockSparseMatrix, BlockStructure};

    use super::*;
    use crate::linear::DenseQrSolver;

    fn dense(m: usize, n: usize, values: &[f64]) -> BlockSparseMatrix {
        let structure = Arc::new(BlockStructure::new(&[n], [(m, [0])]));
        let mut j = structure.create_matrix();
        j.values.copy_from_slice(values);
        j
    }

    fn column_norms(j: &BlockSparseMatrix) -> Vec<f64> {
        let mut out = vec![0.0; j.num_cols()];
        j.squared_column_norms(&mut out);
        out
    }

    /// `(JᵀJ + D²) δ + Jᵀr` for `D² = diag(clamp(‖Jⱼ‖², lo, hi)) / Δ`, written out densely.
    fn normal_equation_residual(
        j: &BlockSparseMatrix,
        r: &[f64],
        step: &[f64],
        radius: f64,
        lo: f64,
        hi: f64,
    ) -> Vec<f64> {
        let a = j.to_dense();
        let (m, n) = (j.num_rows(), j.num_cols());
        (0..n)
            .map(|p| {
                let mut v = 0.0;
                let mut d = 0.0;
                for i in 0..m {
                    v += a[i * n + p] * r[i];
                    d += a[i * n + p] * a[i * n + p];
                    for q in 0..n {
                        v += a[i * n + p] * a[i * n + q] * step[q];
                    }
                }
                v + d.clamp(lo, hi) / radius * step[p]
            })
            .collect()
    }

    #[test]
    fn step_solves_the_damped_normal_equations() {
        // The second column is zero: J is rank deficient, the clamped diagonal regularises it.
        let j = dense(3, 2, &[2.0, 0.0, -1.0, 0.0, 0.5, 0.0]);
        let r = [1.0, -2.0, 0.5];
        for radius in [1e-3, 0.1, 1.0, 1e4] {
            let options = Options {
                initial_trust_region_radius: radius,
                min_lm_diagonal: 1e-3,
                ..Default::default()
            };
            let mut lm = LevenbergMarquardtStrategy::new(&options);
            let mut step = [0.0; 2];
            let outcome = lm.compute_step(&j, &r, &column_norms(&j), &mut DenseQrSolver, &mut step);
            assert!(matches!(outcome, StepOutcome::Ok { .. }));
            let e = normal_equation_residual(&j, &r, &step, radius, 1e-3, 1e32);
            assert!(e.iter().all(|v| v.abs() < 1e-12), "Δ {radius}: {e:?}");
            // No gradient along the zero column: no step along it.
            assert!(step[1].abs() < 1e-15, "{step:?}");
        }
    }

    #[test]
    fn step_tends_to_gauss_newton_and_to_scaled_gradient() {
        let (a, b, c, d) = (3.0, 1.0, 1.0, 2.0);
        let j = dense(2, 2, &[a, b, c, d]);
        let r = [1.0, -1.0];
        // Gauss-Newton: J δ = −r, δ = −J⁻¹ r (Cramer).
        let det = a * d - b * c;
        let gn = [-(d * r[0] - b * r[1]) / det, -(a * r[1] - c * r[0]) / det];
        let step_at = |radius: f64| {
            let mut lm = LevenbergMarquardtStrategy::new(&Options {
                initial_trust_region_radius: radius,
                ..Default::default()
            });
            let mut step = [0.0; 2];
            lm.compute_step(&j, &r, &column_norms(&j), &mut DenseQrSolver, &mut step);
            step
        };
        let big = step_at(1e12);
        for k in 0..2 {
            assert!((big[k] - gn[k]).abs() < 1e-10, "{big:?} vs {gn:?}");
        }
        // Small Δ: δ → −Δ D⁻² Jᵀr with D² = diag(JᵀJ) = [10, 5].
        let radius = 1e-8;
        let small = step_at(radius);
        let g = [a * r[0] + c * r[1], b * r[0] + d * r[1]];
        let expected = [-radius * g[0] / 10.0, -radius * g[1] / 5.0];
        for k in 0..2 {
            assert!(
                (small[k] - expected[k]).abs() < 1e-6 * expected[k].abs(),
                "{small:?} vs {expected:?}"
            );
        }
    }

    #[test]
    fn diagonal_is_clamped_from_above() {
        let j = dense(1, 1, &[1e3]);
        let r = [1.0];
        let options = Options {
            initial_trust_region_radius: 1.0,
            max_lm_diagonal: 10.0,
            ..Default::default()
        };
        let mut lm = LevenbergMarquardtStrategy::new(&options);
        let mut step = [0.0];
        lm.compute_step(&j, &r, &column_norms(&j), &mut DenseQrSolver, &mut step);
        // (1e6 + 10) δ = −1e3.
        assert!((step[0] + 1e3 / (1e6 + 10.0)).abs() < 1e-15, "{step:?}");
    }

    #[test]
    fn radius_follows_the_gain_ratio_and_nielsen_rejections() {
        // Ceres' rule (κ = 3, the default).
        let mut lm = LevenbergMarquardtStrategy::new(&Options {
            initial_trust_region_radius: 1.0,
            max_trust_region_radius: 100.0,
            ..Default::default()
        });
        // Δ ← Δ / max(⅓, 1 − (2ρ − 1)³).
        lm.step_accepted(1.0);
        assert!((lm.radius() - 3.0).abs() < 1e-12);
        lm.step_accepted(0.5);
        assert!((lm.radius() - 3.0).abs() < 1e-12);
        lm.step_accepted(0.25); // 1 − (−½)³ = 9/8
        assert!((lm.radius() - 3.0 / 1.125).abs() < 1e-12);
        lm.step_accepted(1e-3); // ≈ 1 − (−1)³ = 2
        let r = lm.radius();
        let factor = 1.0 - (2.0 * 1e-3 - 1.0f64).powi(3);
        assert!((r - 3.0 / 1.125 / factor).abs() < 1e-12);
        // Rejections: Δ/2, then Δ/4 more (ν doubles), then Δ/8 more.
        lm.step_rejected(0.0);
        assert!((lm.radius() - r / 2.0).abs() < 1e-12);
        lm.step_rejected(0.0);
        assert!((lm.radius() - r / 8.0).abs() < 1e-12);
        lm.step_is_invalid();
        assert!((lm.radius() - r / 64.0).abs() < 1e-12);
        // An acceptance resets ν to 2.
        lm.step_accepted(0.5);
        lm.step_rejected(0.0);
        assert!((lm.radius() - r / 128.0).abs() < 1e-12);
        for _ in 0..20 {
            lm.step_accepted(1.0);
        }
        assert_eq!(lm.radius(), 100.0, "capped at max_trust_region_radius");
        // κ = 10 grows by at most 10 per step, and as Ceres' rule below ρ ≈ 0.78.
        let mut lm = LevenbergMarquardtStrategy::new(&Options {
            initial_trust_region_radius: 1.0,
            max_radius_increase: 10.0,
            ..Default::default()
        });
        lm.step_accepted(1.0);
        assert!((lm.radius() - 10.0).abs() < 1e-12);
        lm.step_accepted(0.75); // 1 − (½)³ = 7/8
        assert!((lm.radius() - 10.0 / 0.875).abs() < 1e-12);
        for bad in [0.0, 0.5, f64::NAN] {
            let options = Options {
                max_radius_increase: bad,
                ..Default::default()
            };
            assert!(options.validate().is_err(), "{bad}");
        }
    }
}
