//! # factorgraph — stating nonlinear least-squares problems on manifolds
//!
//! A [`Problem`] owns parameter blocks (contiguous storage, typed [`ParameterBlockId`]s), each
//! optionally living on a [`Manifold`], and residual blocks: a [`CostFunction`], an optional
//! robust [`LossFunction`] and the blocks it touches. The problem is
//!
//! ```text
//! minimise   ½ Σᵢ ρᵢ(‖rᵢ(x_i1, …, x_ik)‖²)   subject to  lᵢ ≤ x ≤ uᵢ
//! ```
//!
//! This crate knows nothing about solvers; the `solvers` crate minimises a `Problem`. The solver
//! engine (ordered programs and the parallel evaluator) is internal: it is reachable from the
//! `solvers` crate through a hidden, unstable module, never through `Problem`'s public API.
//!
//! ```
//! use factorgraph::{AutoDiffCostFunction, CostFunctor, Problem, Scalar};
//! struct Line { x: f64, y: f64 }
//! impl CostFunctor for Line {
//!     const NUM_RESIDUALS: usize = 1;
//!     const PARAMETER_SIZES: &'static [usize] = &[2];
//!     fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
//!         r[0] = p[0][0] * self.x + p[0][1] - self.y;
//!         true
//!     }
//! }
//! let mut problem = Problem::new();
//! let ab = problem.add_parameter_block(&[0.0, 0.0]);
//! for (x, y) in [(0.0, 1.0), (1.0, 3.0), (2.0, 5.0)] {
//!     problem
//!         .add_residual_block(AutoDiffCostFunction::<_, 2>::new(Line { x, y }), None, &[ab])
//!         .unwrap();
//! }
//! let eval = problem.evaluate(&Default::default()).unwrap();
//! assert!((eval.cost - 0.5 * (1.0 + 9.0 + 25.0)).abs() < 1e-12);
//! ```
#![warn(missing_docs)]

mod cost;
mod error;
mod jet;
pub mod lie;
pub mod loss;
pub mod manifold;
mod problem;
#[doc(hidden)]
pub mod program;
mod scalar;
mod sparse;
pub mod stats;
pub mod testing;
pub mod value;

pub use cost::{
    AnalyticCostFunction, AutoDiffCostFunction, CostFunction, CostFunctor, DynResidualFn,
    Jacobians, NumericDiffCostFunction, NumericDiffMethod, SizedCostFunction,
};
pub use error::ProblemError;
pub use jet::Jet;
pub use loss::LossFunction;
pub use manifold::Manifold;
pub use problem::{
    EvaluateOptions, Evaluation, EvaluationCallback, EvaluationPoint, ParameterBlockId, Problem,
    ResidualBlockId, ResidualBlockRef, StateSnapshot,
};
pub use program::{BlockSparseMatrix, BlockStructure};
pub use scalar::{F64Ops, Scalar};
pub use sparse::{csr_to_dense, csr_to_faer};
/// The sparse-matrix crate of [`Evaluation::jacobian`] (re-exported so users need not pin it).
pub use sprs;
