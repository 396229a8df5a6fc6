//! Levenberg-Marquardt as in Ceres' `LevenbergMarquardtStrategy`.
//!
//! Step: `(JᵀJ + D²) δ = −Jᵀr` with `D² = diag(JᵀJ) / Δ`, the diagonal clamped to
//! `[min_lm_diagonal, max_lm_diagonal]`. Radius update on acceptance with gain ratio ρ:
//! `Δ ← Δ / max(⅓, 1 − (2ρ − 1)³)`; on rejection `Δ ← Δ / ν`, `ν ← 2ν` (Nielsen).

use factorgraph::program::BlockSparseMatrix;

use super::{StepOutcome, Strategy};
use crate::linear::{LinearSolver, LinearSolverError};
use crate::options::Options;

pub(crate) struct LevenbergMarquardtStrategy {
    radius: f64,
    max_radius: f64,
    decrease_factor: f64,
    min_diagonal: f64,
    max_diagonal: f64,
    diagonal: Vec<f64>,
    rhs: Vec<f64>,
}

impl LevenbergMarquardtStrategy {
    pub fn new(options: &Options) -> Self {
        Self {
            radius: options.initial_trust_region_radius,
            max_radius: options.max_trust_region_radius,
            decrease_factor: 2.0,
            min_diagonal: options.min_lm_diagonal,
            max_diagonal: options.max_lm_diagonal,
            diagonal: Vec::new(),
            rhs: Vec::new(),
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
        self.rhs.clear();
        self.rhs.extend(residuals.iter().map(|r| -r));
        match linear_solver.solve(jacobian, &self.rhs, &self.diagonal, step) {
            Ok(s) => StepOutcome::Ok {
                linear_solver_iterations: s.iterations,
            },
            Err(LinearSolverError::Failure(m)) => StepOutcome::Failure(m),
            Err(LinearSolverError::Fatal(m)) => StepOutcome::Fatal(m),
        }
    }

    fn step_accepted(&mut self, quality: f64) {
        let factor = (1.0 - (2.0 * quality - 1.0).powi(3)).max(1.0 / 3.0);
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
