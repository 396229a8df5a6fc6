//! Solver options: plain data with Ceres' defaults.

use serde::{Deserialize, Serialize};

use crate::SolveError;

/// The trust-region strategy.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum TrustRegionStrategy {
    /// Levenberg-Marquardt: `(JᵀJ + D²/Δ) δ = −Jᵀr`, `D² = diag(JᵀJ)` clamped.
    #[default]
    LevenbergMarquardt,
    /// Powell's dogleg between the Cauchy point and the Gauss-Newton step.
    Dogleg,
}

/// Variant of the dogleg strategy.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum DoglegKind {
    /// Powell's traditional dogleg path.
    #[default]
    Traditional,
    /// Minimise the model over the 2-D subspace spanned by the gradient and the Gauss-Newton step.
    Subspace,
}

/// How the linear system of each step is solved.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum LinearSolverKind {
    /// QR of the dense Jacobian (most accurate; small problems).
    DenseQr,
    /// Dense Cholesky of the normal equations (small problems).
    DenseNormalCholesky,
    /// Sparse Cholesky of the normal equations (faer, fill-reducing ordering, symbolic
    /// factorisation reused across iterations).
    #[default]
    SparseNormalCholesky,
    /// Schur complement onto the non-eliminated blocks, reduced system dense Cholesky.
    DenseSchur,
    /// Schur complement, reduced system block-sparse Cholesky (symbolic analysis reused).
    SparseSchur,
    /// Conjugate gradients on the implicit Schur complement (never formed), preconditioned.
    IterativeSchur,
    /// The user's [`LinearSolver`](crate::LinearSolver), from [`Options::custom_linear_solver`].
    Custom,
}

impl LinearSolverKind {
    /// A short name for reports (`sparse-cholesky`, `dense-qr`, …; the runners' command-line
    /// spelling).
    pub fn name(&self) -> &'static str {
        match self {
            Self::DenseQr => "dense-qr",
            Self::DenseNormalCholesky => "dense-cholesky",
            Self::SparseNormalCholesky => "sparse-cholesky",
            Self::DenseSchur => "dense-schur",
            Self::SparseSchur => "sparse-schur",
            Self::IterativeSchur => "iterative-schur",
            Self::Custom => "custom",
        }
    }

    /// Every built-in solver ([`LinearSolverKind::Custom`] excluded).
    pub const ALL: [LinearSolverKind; 6] = [
        Self::DenseQr,
        Self::DenseNormalCholesky,
        Self::SparseNormalCholesky,
        Self::DenseSchur,
        Self::SparseSchur,
        Self::IterativeSchur,
    ];

    /// Whether the solver eliminates a set of blocks by Schur complement.
    pub fn is_schur(&self) -> bool {
        matches!(
            self,
            Self::DenseSchur | Self::SparseSchur | Self::IterativeSchur
        )
    }
}

/// Fill-reducing ordering of the sparse Cholesky factorisations.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum FillReducingOrdering {
    /// AMD for small systems and for the block factorisation of sparse pose-graph factors
    /// (where nested dissection never won); for other large systems, whichever of AMD and
    /// nested dissection gives the sparser factor (both symbolic analyses are done once).
    #[default]
    Automatic,
    /// Approximate minimum degree (faer).
    Amd,
    /// Nested dissection by recursive level-structure bisection.
    NestedDissection,
}

/// Preconditioner of [`LinearSolverKind::IterativeSchur`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum Preconditioner {
    /// Block diagonal of `H_ff + D²`.
    Jacobi,
    /// Block diagonal of the Schur complement.
    #[default]
    SchurJacobi,
}

/// Options of [`solve`](crate::solve). Defaults are Ceres' except the thread count, which
/// defaults to all available cores.
///
/// ```
/// let options = solvers::Options { max_iterations: 100, ..Default::default() };
/// assert!(options.validate().is_ok());
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Options {
    /// Trust-region strategy.
    pub trust_region_strategy: TrustRegionStrategy,
    /// Dogleg variant (with [`TrustRegionStrategy::Dogleg`]).
    pub dogleg_kind: DoglegKind,
    /// Linear solver.
    pub linear_solver: LinearSolverKind,
    /// Maximum number of iterations.
    pub max_iterations: usize,
    /// Maximum wall time of the solve, in seconds.
    pub max_solver_time_s: f64,
    /// Stop when `|Δcost| / cost < function_tolerance`.
    pub function_tolerance: f64,
    /// Stop when `‖x − Π(x ⊞ −g)‖∞ < gradient_tolerance` (unscaled gradient).
    pub gradient_tolerance: f64,
    /// Stop when `‖δ‖ < parameter_tolerance (‖x‖ + parameter_tolerance)`.
    pub parameter_tolerance: f64,
    /// Initial trust-region radius.
    pub initial_trust_region_radius: f64,
    /// Largest trust-region radius.
    pub max_trust_region_radius: f64,
    /// Largest factor `κ` by which Levenberg–Marquardt's radius grows after one step:
    /// `Δ ← Δ / max(1/κ, 1 − (2ρ − 1)³)` for the gain ratio `ρ`. The default 3 is Ceres' (after
    /// Nielsen). 10 (GTSAM's λ factor) reaches the Gauss–Newton step sooner on ill-conditioned
    /// problems whose model stays good (`ρ ≈ 1`), to the same cost: parking-garage 9
    /// iterations instead of 14, sphere2500 8/10, intel 5/7, M3500 14/16. It is not the default
    /// because a budgeted solve (the VIO window's 8 iterations) then travels further along
    /// weakly observable directions before it stops. Must be ≥ 1.
    pub max_radius_increase: f64,
    /// Stop when the radius falls below this.
    pub min_trust_region_radius: f64,
    /// A step is accepted when the gain ratio exceeds this.
    pub min_relative_decrease: f64,
    /// Lower clamp of the LM diagonal `diag(JᵀJ)`.
    pub min_lm_diagonal: f64,
    /// Upper clamp of the LM diagonal.
    pub max_lm_diagonal: f64,
    /// Stop after this many consecutive steps that could not be evaluated.
    pub max_num_consecutive_invalid_steps: usize,
    /// Scale the Jacobian's columns to unit norm (`1 / (1 + ‖Jⱼ‖)`) before solving.
    pub jacobi_scaling: bool,
    /// Fill-reducing ordering for sparse Cholesky and sparse Schur.
    pub fill_reducing_ordering: FillReducingOrdering,
    /// Elimination groups, in elimination order (Ceres' `linear_solver_ordering`). Schur
    /// solvers eliminate the first group, which must be an independent set (no residual touches
    /// two of its blocks); `None` chooses a maximal independent set automatically (all points in
    /// bundle adjustment). For the other solvers the groups, concatenated, give the Jacobian's
    /// column order and must name every variable block (`None`: slot order); a custom solver is
    /// told the group sizes ([`LinearSolverContext`](crate::LinearSolverContext)).
    pub linear_solver_ordering: Option<Vec<Vec<factorgraph::ParameterBlockId>>>,
    /// The solver of [`LinearSolverKind::Custom`] (not serialised).
    #[serde(skip)]
    pub custom_linear_solver: Option<crate::CustomLinearSolver>,
    /// Preconditioner of the iterative Schur solver.
    pub preconditioner: Preconditioner,
    /// Largest number of conjugate-gradient iterations per step.
    pub max_linear_solver_iterations: usize,
    /// Smallest number of conjugate-gradient iterations per step.
    pub min_linear_solver_iterations: usize,
    /// Forcing sequence of the inexact step: CG stops when the model decrease stalls below `eta`.
    pub eta: f64,
    /// Threads for evaluation and linear algebra; `0` means all available cores.
    pub num_threads: usize,
    /// Print a per-iteration line (Ceres' `minimizer_progress_to_stdout`).
    pub progress_to_stdout: bool,
    /// Evaluate the Jacobian together with the residuals at every candidate point, so that an
    /// accepted step costs one evaluation instead of two (residuals, then residuals and Jacobian
    /// at the same point); a rejected step wastes its Jacobian. Worth it when nearly every step
    /// is accepted (a sliding window solved from the previous estimate); costs one more
    /// Jacobian's memory. The iterates are the same either way. Default `false` (Ceres).
    pub jacobian_with_candidate: bool,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            trust_region_strategy: TrustRegionStrategy::LevenbergMarquardt,
            dogleg_kind: DoglegKind::Traditional,
            linear_solver: LinearSolverKind::SparseNormalCholesky,
            max_iterations: 50,
            max_solver_time_s: 1e9,
            function_tolerance: 1e-6,
            gradient_tolerance: 1e-10,
            parameter_tolerance: 1e-8,
            initial_trust_region_radius: 1e4,
            max_trust_region_radius: 1e16,
            max_radius_increase: 3.0,
            min_trust_region_radius: 1e-32,
            min_relative_decrease: 1e-3,
            min_lm_diagonal: 1e-6,
            max_lm_diagonal: 1e32,
            max_num_consecutive_invalid_steps: 5,
            jacobi_scaling: true,
            fill_reducing_ordering: FillReducingOrdering::Automatic,
            linear_solver_ordering: None,
            custom_linear_solver: None,
            preconditioner: Preconditioner::SchurJacobi,
            max_linear_solver_iterations: 500,
            min_linear_solver_iterations: 0,
            eta: 0.1,
            num_threads: 0,
            progress_to_stdout: false,
            jacobian_with_candidate: false,
        }
    }
}

impl Options {
    /// Checks that every option is in range (Ceres' `Solver::Options::IsValid`).
    pub fn validate(&self) -> Result<(), SolveError> {
        let positive = [
            ("max_solver_time_s", self.max_solver_time_s),
            (
                "initial_trust_region_radius",
                self.initial_trust_region_radius,
            ),
            ("max_trust_region_radius", self.max_trust_region_radius),
            ("min_trust_region_radius", self.min_trust_region_radius),
            ("min_lm_diagonal", self.min_lm_diagonal),
            ("max_lm_diagonal", self.max_lm_diagonal),
        ];
        for (name, value) in positive {
            if !(value > 0.0) {
                return Err(SolveError::InvalidOption(format!(
                    "{name} must be positive, got {value}"
                )));
            }
        }
        let non_negative = [
            ("function_tolerance", self.function_tolerance),
            ("gradient_tolerance", self.gradient_tolerance),
            ("parameter_tolerance", self.parameter_tolerance),
            ("min_relative_decrease", self.min_relative_decrease),
        ];
        for (name, value) in non_negative {
            if !(value >= 0.0) {
                return Err(SolveError::InvalidOption(format!(
                    "{name} must be non-negative, got {value}"
                )));
            }
        }
        if self.initial_trust_region_radius > self.max_trust_region_radius {
            return Err(SolveError::InvalidOption(
                "initial_trust_region_radius exceeds max_trust_region_radius".into(),
            ));
        }
        if self.min_trust_region_radius > self.initial_trust_region_radius {
            return Err(SolveError::InvalidOption(
                "min_trust_region_radius exceeds initial_trust_region_radius".into(),
            ));
        }
        if !(self.eta > 0.0) {
            return Err(SolveError::InvalidOption(format!(
                "eta must be positive, got {}",
                self.eta
            )));
        }
        if self.min_linear_solver_iterations > self.max_linear_solver_iterations {
            return Err(SolveError::InvalidOption(
                "min_linear_solver_iterations exceeds max_linear_solver_iterations".into(),
            ));
        }
        if self.linear_solver == LinearSolverKind::Custom && self.custom_linear_solver.is_none() {
            return Err(SolveError::InvalidOption(
                "linear_solver is Custom but custom_linear_solver is None".into(),
            ));
        }
        if !(self.max_radius_increase >= 1.0) {
            return Err(SolveError::InvalidOption(format!(
                "max_radius_increase must be at least 1, got {}",
                self.max_radius_increase
            )));
        }
        if self.min_lm_diagonal > self.max_lm_diagonal {
            return Err(SolveError::InvalidOption(
                "min_lm_diagonal exceeds max_lm_diagonal".into(),
            ));
        }
        Ok(())
    }

    /// The thread count actually used (resolving `0` to the number of cores).
    pub fn resolved_threads(&self) -> usize {
        if self.num_threads == 0 {
            std::thread::available_parallelism().map_or(1, |n| n.get())
        } else {
            self.num_threads
        }
    }
}
