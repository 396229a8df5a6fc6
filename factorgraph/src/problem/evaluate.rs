//! Validation and evaluation of a [`Problem`] at its current values (Ceres'
//! `Problem::Evaluate`).

use serde::{Deserialize, Serialize};
use sprs::CsMat;

use super::Problem;
use crate::program::{self, EvaluationFailure, Evaluator, Program, ProgramOptions};
use crate::ProblemError;

/// What [`Problem::evaluate`] computes. The default is the cheap evaluation: cost and
/// residuals only; ask for the gradient and Jacobian with [`EvaluateOptions::with_jacobian`]
/// (or the fields).
///
/// ```
/// use factorgraph::EvaluateOptions;
/// assert!(!EvaluateOptions::default().jacobian);
/// assert!(EvaluateOptions::with_jacobian().jacobian);
/// ```
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default)]
pub struct EvaluateOptions {
    /// Apply robust losses (with Ceres' residual/Jacobian correction). Default `true`.
    pub apply_loss: bool,
    /// Return the residual vector. Default `true`.
    pub residuals: bool,
    /// Compute the gradient `Jᵀ r` in the tangent space of the variable blocks. Default `false`.
    pub gradient: bool,
    /// Compute the Jacobian (tangent space, variable blocks only). Default `false`.
    pub jacobian: bool,
    /// Threads for the evaluation; `0` uses rayon's current pool. Pools are created once per
    /// thread count and shared with the solver.
    pub num_threads: usize,
}

impl Default for EvaluateOptions {
    fn default() -> Self {
        Self {
            apply_loss: true,
            residuals: true,
            gradient: false,
            jacobian: false,
            num_threads: 0,
        }
    }
}

impl EvaluateOptions {
    /// Everything: cost, residuals, gradient and Jacobian.
    pub fn with_jacobian() -> Self {
        Self {
            gradient: true,
            jacobian: true,
            ..Self::default()
        }
    }
}

/// The quantities Ceres' `Problem::Evaluate` returns.
///
/// Columns of the gradient and Jacobian follow [`Problem::variable_parameter_blocks`] (constant
/// blocks have no columns), each block taking its tangent size. Rows follow the residual blocks
/// in [`Problem::residual_block_ids`] order.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Evaluation {
    /// `½ Σ ρ(‖rᵢ‖²)`.
    pub cost: f64,
    /// Residuals (after the loss correction when `apply_loss`); empty unless requested.
    pub residuals: Vec<f64>,
    /// `Jᵀ r`, tangent space; empty unless requested.
    pub gradient: Vec<f64>,
    /// The Jacobian, tangent space, compressed sparse rows (`0 × 0` unless requested). Convert
    /// it to faer with [`csr_to_faer`](crate::csr_to_faer).
    pub jacobian: CsMat<f64>,
}

impl Default for Evaluation {
    fn default() -> Self {
        Self {
            cost: 0.0,
            residuals: Vec::new(),
            gradient: Vec::new(),
            jacobian: CsMat::zero((0, 0)),
        }
    }
}

impl Problem {
    /// Checks that every block is non-empty, finite and within its bounds.
    pub fn validate(&self) -> Result<(), ProblemError> {
        for (id, block) in self.parameter_blocks.iter() {
            if block.size == 0 {
                return Err(ProblemError::EmptyBlock(id));
            }
            let values = &self.values[block.offset..block.offset + block.size];
            for (index, &value) in values.iter().enumerate() {
                if !value.is_finite() {
                    return Err(ProblemError::NonFiniteValue { block: id, index });
                }
                if let Some(bounds) = &block.bounds {
                    let (lower, upper) = bounds[index];
                    if !(lower <= value && value <= upper) {
                        return Err(ProblemError::InfeasibleValue {
                            block: id,
                            index,
                            value,
                            lower,
                            upper,
                        });
                    }
                }
            }
        }
        Ok(())
    }

    /// Evaluates cost and, as `options` ask, residuals, gradient and Jacobian at the current
    /// values (Ceres' `Problem::Evaluate`), after running the evaluation callbacks. See
    /// [`Evaluation`] for the layout.
    pub fn evaluate(&self, options: &EvaluateOptions) -> Result<Evaluation, ProblemError> {
        self.validate()?;
        let want_jacobian = options.jacobian || options.gradient;
        let program = Program::new(self, &ProgramOptions::default())?;
        let mut evaluator = Evaluator::new(&program);
        let mut residuals = vec![0.0; program.num_residuals()];
        let mut jacobian = want_jacobian.then(|| program.jacobian_structure().create_matrix());
        let mut run = || {
            evaluator.evaluate(
                &program,
                &self.values,
                options.apply_loss,
                &mut residuals,
                jacobian.as_mut(),
            )
        };
        let result = if options.num_threads > 0 {
            match program::thread_pool(options.num_threads) {
                Ok(pool) => pool.install(run),
                Err(_) => run(),
            }
        } else {
            run()
        };
        let cost = result.map_err(|failure| match failure {
            EvaluationFailure::Residual(k) | EvaluationFailure::Jacobian(k) => {
                ProblemError::EvaluationFailed(program.residual_block_id(k))
            }
            EvaluationFailure::Manifold(k) => {
                ProblemError::ManifoldFailed(program.blocks()[k].id())
            }
        })?;
        let mut gradient = Vec::new();
        if let (true, Some(j)) = (options.gradient, &jacobian) {
            gradient = vec![0.0; program.num_tangent()];
            j.transpose_multiply(&residuals, &mut gradient);
        }
        Ok(Evaluation {
            cost,
            residuals: if options.residuals {
                residuals
            } else {
                Vec::new()
            },
            gradient,
            jacobian: match (options.jacobian, &jacobian) {
                (true, Some(j)) => j.to_csr(),
                _ => CsMat::zero((0, 0)),
            },
        })
    }
}
