//! Covariance of the estimate (Ceres' `Covariance`).
//!
//! At the problem's current values, with the Jacobian `J` of all residuals (robust losses applied
//! with Ceres' corrector) in the tangent spaces of the variable blocks, the covariance of the
//! estimate is
//!
//! ```text
//! C = (JᵀJ)⁻¹        (tangent space; the blocks' ambient uncertainty is P · C · Pᵀ)
//! ```
//!
//! and [`Covariance::block`] returns the `tangent(a) × tangent(b)` block `C_ab`, as Ceres'
//! `GetCovarianceBlockInTangentSpace` does. Constant blocks have zero covariance.
//!
//! Like Ceres, `C` is **unscaled**: it is the covariance of the estimate when the residuals are
//! whitened (each divided by its noise standard deviation). When the noise scale is unknown,
//! [`Covariance::scaled_block`] returns `σ̂² C_ab` with the residual variance estimated from the
//! fit, `σ̂² = 2·cost / (m − n)` (`m` residuals, `n` tangent parameters).
//!
//! Two algorithms ([`CovarianceAlgorithm`]):
//! - **Sparse Cholesky** of `JᵀJ` (faer, AMD ordering); only the columns of `C` that the requested
//!   blocks need are computed. A matrix that is not numerically positive definite is reported as
//!   [`CovarianceError::RankDeficient`] (the rank computed densely when the dimension is at most
//!   [`CovarianceOptions::dense_rank_max_dimension`]); a factorisation that succeeds with
//!   `(JᵀJ)ⱼⱼ · Cⱼⱼ > 1 / null_space_tolerance` for a requested column (a lower bound of the
//!   condition number) is reported the same way, instead of returning garbage.
//! - **Dense SVD** of `J = U S Vᵀ`, for small or rank-deficient problems: the rank counts the
//!   singular values with `sᵢ² > null_space_tolerance · s_max²`. A rank-deficient problem is an
//!   error unless [`CovarianceOptions::pseudo_inverse`] is set, in which case
//!   `C = V_k S_k⁻² V_kᵀ` (the Moore-Penrose pseudo-inverse of `JᵀJ`).
//!
//! **Gauge freedom** (e.g. a pose graph without an anchor, bundle adjustment without fixed
//! cameras): either hold the gauge blocks constant (their covariance is zero and the others are
//! relative to them), or use the dense path with `pseudo_inverse: true`, which returns the
//! minimum-norm covariance (the gauge directions projected out).
//!
//! ```
//! use factorgraph::{AutoDiffCostFunction, CostFunctor, Problem, Scalar};
//! use solvers::{Covariance, CovarianceOptions};
//! /// r = (x − 1) / σ with σ = 0.5.
//! struct Measurement;
//! impl CostFunctor for Measurement {
//!     const NUM_RESIDUALS: usize = 1;
//!     const PARAMETER_SIZES: &'static [usize] = &[1];
//!     fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
//!         r[0] = (p[0][0] - 1.0) * 2.0;
//!         true
//!     }
//! }
//! let mut problem = Problem::new();
//! let x = problem.add_parameter_block(&[1.0]);
//! problem.add_residual_block(AutoDiffCostFunction::<_, 1>::new(Measurement), None, &[x]).unwrap();
//! let covariance = Covariance::compute(&problem, &[(x, x)], &CovarianceOptions::default()).unwrap();
//! assert!((covariance.block(x, x).unwrap()[(0, 0)] - 0.25).abs() < 1e-12);
//! ```

use std::collections::HashMap;

use factorgraph::sprs::CsMat;
use factorgraph::{EvaluateOptions, ParameterBlockId, Problem, ProblemError};
use faer::sparse::{SparseColMat, Triplet};
use faer::{Mat, Side};
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// How the covariance is computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum CovarianceAlgorithm {
    /// Sparse Cholesky of `JᵀJ`; requested columns only. For large, full-rank problems.
    #[default]
    SparseCholesky,
    /// Dense SVD of `J`; reports the rank, supports the pseudo-inverse. For small problems.
    /// A full-rank `J` takes a cheaper equivalent: thin QR, the singular values of `R` for the
    /// rank test, then `R⁻¹R⁻ᵀ`.
    DenseSvd,
}

/// Options of [`Covariance::compute`].
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CovarianceOptions {
    /// The algorithm.
    pub algorithm: CovarianceAlgorithm,
    /// Eigenvalues `λ` of `JᵀJ` with `λ ≤ null_space_tolerance · λ_max` count as zero (Ceres'
    /// `min_reciprocal_condition_number`). Default `1e-14`.
    pub null_space_tolerance: f64,
    /// Return the pseudo-inverse on rank deficiency instead of an error (dense SVD only; with
    /// the sparse algorithm the dense path is used when this is set).
    pub pseudo_inverse: bool,
    /// Apply robust losses to the Jacobian (as Ceres does). Default `true`.
    pub apply_loss: bool,
    /// Largest dimension for which a failed sparse factorisation is diagnosed with a dense
    /// eigen-decomposition (to report the rank). Default 2000.
    pub dense_rank_max_dimension: usize,
}

impl Default for CovarianceOptions {
    fn default() -> Self {
        Self {
            algorithm: CovarianceAlgorithm::default(),
            null_space_tolerance: 1e-14,
            pseudo_inverse: false,
            apply_loss: true,
            dense_rank_max_dimension: 2000,
        }
    }
}

/// Why the covariance could not be computed.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum CovarianceError {
    /// An id is unknown or the problem cannot be evaluated.
    #[error("invalid problem: {0}")]
    Problem(#[from] ProblemError),
    /// An option is out of range.
    #[error("invalid covariance option: {0}")]
    InvalidOption(String),
    /// `JᵀJ` is singular (e.g. gauge freedom): `rank < dimension`.
    #[error("the Jacobian is rank deficient: rank {rank} of {dimension}")]
    RankDeficient {
        /// Numerical rank of `J`.
        rank: usize,
        /// Number of columns (tangent dimension of the variable blocks).
        dimension: usize,
    },
    /// The sparse factorisation failed and the matrix is too large to compute its rank densely.
    #[error("JᵀJ is not numerically positive definite (dimension {dimension})")]
    NotPositiveDefinite {
        /// Number of columns.
        dimension: usize,
    },
    /// A requested variable block is used by no residual: its covariance is unbounded.
    #[error("parameter block {0:?} is used by no residual block")]
    UnconstrainedBlock(ParameterBlockId),
    /// A dense decomposition failed to converge.
    #[error("decomposition failed: {0}")]
    Decomposition(String),
}

/// Covariance blocks computed by [`Covariance::compute`], in the blocks' tangent spaces.
#[derive(Debug, Clone)]
pub struct Covariance {
    blocks: HashMap<(ParameterBlockId, ParameterBlockId), DMatrix<f64>>,
    rank: usize,
    dimension: usize,
    /// `½ Σ ρ(‖rᵢ‖²)` at the point the covariance was computed.
    cost: f64,
    /// Number of scalar residuals `m`.
    num_residuals: usize,
}

impl Covariance {
    /// Computes `C_ab` for every requested pair `(a, b)` at the problem's current values.
    pub fn compute(
        problem: &Problem,
        pairs: &[(ParameterBlockId, ParameterBlockId)],
        options: &CovarianceOptions,
    ) -> Result<Self, CovarianceError> {
        if !(options.null_space_tolerance.is_finite() && options.null_space_tolerance >= 0.0) {
            return Err(CovarianceError::InvalidOption(format!(
                "null_space_tolerance must be finite and non-negative, got {}",
                options.null_space_tolerance
            )));
        }
        for &(a, b) in pairs {
            problem.parameter_block_size(a)?;
            problem.parameter_block_size(b)?;
        }
        let variable = problem.variable_parameter_blocks();
        let mut offset_of: HashMap<ParameterBlockId, (usize, usize)> = HashMap::new();
        let mut dimension = 0;
        for &id in &variable {
            let t = problem.parameter_block_tangent_size(id)?;
            offset_of.insert(id, (dimension, t));
            dimension += t;
        }
        for &(a, b) in pairs {
            for id in [a, b] {
                if !problem.is_constant(id)? && !offset_of.contains_key(&id) {
                    return Err(CovarianceError::UnconstrainedBlock(id));
                }
            }
        }
        let evaluation = problem.evaluate(&EvaluateOptions {
            apply_loss: options.apply_loss,
            residuals: false,
            gradient: false,
            jacobian: true,
            num_threads: 1,
        })?;
        let jacobian = &evaluation.jacobian;
        let use_dense =
            options.algorithm == CovarianceAlgorithm::DenseSvd || options.pseudo_inverse;
        // `column(b)` gives the needed columns of C for block b, `rows × tangent(b)`.
        let (columns, rank) = if use_dense {
            dense_covariance(jacobian, dimension, options)?
        } else {
            let needed: Vec<(usize, usize)> = {
                let mut v: Vec<(usize, usize)> = pairs
                    .iter()
                    .flat_map(|&(a, b)| [a, b])
                    .filter_map(|id| offset_of.get(&id).copied())
                    .collect();
                v.sort_unstable();
                v.dedup();
                v
            };
            (
                sparse_covariance(jacobian, dimension, &needed, options)?,
                dimension,
            )
        };
        let mut blocks = HashMap::new();
        for &(a, b) in pairs {
            let ta = problem.parameter_block_tangent_size(a)?;
            let tb = problem.parameter_block_tangent_size(b)?;
            let block = match (offset_of.get(&a), offset_of.get(&b)) {
                (Some(&(oa, _)), Some(&(ob, _))) => {
                    DMatrix::from_fn(ta, tb, |r, c| columns.entry(oa + r, ob + c))
                }
                _ => DMatrix::zeros(ta, tb),
            };
            blocks.insert((a, b), block);
        }
        Ok(Self {
            blocks,
            rank,
            dimension,
            cost: evaluation.cost,
            num_residuals: problem.num_residuals(),
        })
    }

    /// [`Covariance::compute`] for the diagonal blocks `(b, b)` of `blocks`.
    pub fn compute_blocks(
        problem: &Problem,
        blocks: &[ParameterBlockId],
        options: &CovarianceOptions,
    ) -> Result<Self, CovarianceError> {
        let pairs: Vec<_> = blocks.iter().map(|&b| (b, b)).collect();
        Self::compute(problem, &pairs, options)
    }

    /// `C_ab` (`tangent(a) × tangent(b)`) of the *unscaled* covariance `(JᵀJ)⁻¹`, if `(a, b)`
    /// or `(b, a)` was requested. As in Ceres, this is the covariance when the residuals are
    /// whitened (unit noise); for residuals with an unknown common noise scale use
    /// [`Covariance::scaled_block`].
    pub fn block(&self, a: ParameterBlockId, b: ParameterBlockId) -> Option<DMatrix<f64>> {
        if let Some(m) = self.blocks.get(&(a, b)) {
            return Some(m.clone());
        }
        self.blocks.get(&(b, a)).map(|m| m.transpose())
    }

    /// `σ̂² = 2·cost / (m − n)`: the residual variance estimated from the fit (`m` residuals,
    /// `n` = [`Covariance::dimension`] tangent parameters; the cost includes the robust losses
    /// when [`CovarianceOptions::apply_loss`] is set). `None` when `m ≤ n`.
    pub fn residual_variance(&self) -> Option<f64> {
        (self.num_residuals > self.dimension)
            .then(|| 2.0 * self.cost / (self.num_residuals - self.dimension) as f64)
    }

    /// `σ̂² · C_ab`: the covariance block scaled by [`Covariance::residual_variance`] (what
    /// `scipy.optimize.curve_fit` returns by default), for residuals whose noise scale is not
    /// known. `None` if the pair was not requested or `m ≤ n`.
    pub fn scaled_block(&self, a: ParameterBlockId, b: ParameterBlockId) -> Option<DMatrix<f64>> {
        let variance = self.residual_variance()?;
        self.block(a, b).map(|m| m * variance)
    }

    /// Numerical rank of `J` (equal to [`Covariance::dimension`] unless a pseudo-inverse was
    /// returned).
    pub fn rank(&self) -> usize {
        self.rank
    }

    /// Tangent dimension of the variable blocks (columns of `J`).
    pub fn dimension(&self) -> usize {
        self.dimension
    }
}

/// Columns of `C` that were computed.
enum Columns {
    /// The full `n × n` covariance.
    Dense(Mat<f64>),
    /// Some columns: `start → (n × width)`.
    Sparse(Vec<(usize, Mat<f64>)>),
}

impl Columns {
    fn entry(&self, r: usize, c: usize) -> f64 {
        match self {
            Columns::Dense(m) => m[(r, c)],
            Columns::Sparse(blocks) => {
                for (start, m) in blocks {
                    if c >= *start && c < start + m.ncols() {
                        return m[(r, c - start)];
                    }
                }
                // Unreachable by construction (every requested block's columns are solved);
                // the symmetric entry is then.
                for (start, m) in blocks {
                    if r >= *start && r < start + m.ncols() {
                        return m[(c, r - start)];
                    }
                }
                f64::NAN
            }
        }
    }
}

fn dense_covariance(
    jacobian: &CsMat<f64>,
    n: usize,
    options: &CovarianceOptions,
) -> Result<(Columns, usize), CovarianceError> {
    if n == 0 {
        return Ok((Columns::Dense(Mat::zeros(0, 0)), 0));
    }
    let rows = jacobian.rows();
    let mut j = Mat::<f64>::zeros(rows.max(1), n);
    for (&value, (row, col)) in jacobian.iter() {
        j[(row, col)] += value;
    }
    if rows >= n {
        if let Some(full_rank) = full_rank_covariance(&j, n, options)? {
            return Ok((Columns::Dense(full_rank), n));
        }
    }
    let svd = j
        .thin_svd()
        .map_err(|e| CovarianceError::Decomposition(format!("{e:?}")))?;
    let s: Vec<f64> = svd.S().column_vector().iter().copied().collect();
    let v = svd.V();
    let s_max = s.iter().fold(0.0f64, |a, &b| a.max(b));
    let threshold = options.null_space_tolerance * s_max * s_max;
    let keep: Vec<usize> = (0..s.len())
        .filter(|&i| s[i] > 0.0 && s[i] * s[i] > threshold)
        .collect();
    let rank = keep.len();
    if rank < n && !options.pseudo_inverse {
        return Err(CovarianceError::RankDeficient { rank, dimension: n });
    }
    let w = Mat::from_fn(n, rank, |r, c| v[(r, keep[c])] / s[keep[c]]);
    let c = &w * w.transpose();
    let symmetric = Mat::from_fn(n, n, |r, k| 0.5 * (c[(r, k)] + c[(k, r)]));
    Ok((Columns::Dense(symmetric), rank))
}

/// The full-rank case of [`dense_covariance`] without singular vectors: `J = QR` (thin), the
/// singular values of `R` (those of `J`) decide the rank with the same threshold as the SVD
/// path, and for full rank `C = (JᵀJ)⁻¹ = R⁻¹R⁻ᵀ` by one triangular solve. `None` when `J`
/// is rank-deficient by the threshold (the caller then takes the SVD path). On a calibration
/// Jacobian (1404 × 87) this costs a quarter of the thin SVD with vectors.
fn full_rank_covariance(
    j: &Mat<f64>,
    n: usize,
    options: &CovarianceOptions,
) -> Result<Option<Mat<f64>>, CovarianceError> {
    use faer::dyn_stack::{MemBuffer, MemStack};
    use faer::linalg::qr::no_pivoting::factor::{
        qr_in_place, qr_in_place_scratch, recommended_block_size,
    };
    use faer::linalg::svd::{svd, svd_scratch, ComputeSvdVectors};
    // Sequential throughout: these are small dense problems, and faer's global parallelism
    // spin-waits on other cores (measured: a tenth of a calibration's wall time).
    let par = faer::Par::Seq;
    let m = j.nrows();
    let mut a = j.clone();
    let block_size = recommended_block_size::<f64>(m, n);
    let mut q_coeff = Mat::<f64>::zeros(block_size, n.min(m));
    let mut buffer = MemBuffer::new(qr_in_place_scratch::<f64>(
        m,
        n,
        block_size,
        par,
        Default::default(),
    ));
    qr_in_place(
        a.as_mut(),
        q_coeff.as_mut(),
        par,
        MemStack::new(&mut buffer),
        Default::default(),
    );
    let r = Mat::<f64>::from_fn(
        n,
        n,
        |row, col| if row <= col { a[(row, col)] } else { 0.0 },
    );
    let mut singular = faer::diag::Diag::<f64>::zeros(n);
    let mut buffer = MemBuffer::new(svd_scratch::<f64>(
        n,
        n,
        ComputeSvdVectors::No,
        ComputeSvdVectors::No,
        par,
        Default::default(),
    ));
    svd(
        r.as_ref(),
        singular.as_mut(),
        None,
        None,
        par,
        MemStack::new(&mut buffer),
        Default::default(),
    )
    .map_err(|e| CovarianceError::Decomposition(format!("{e:?}")))?;
    let s: Vec<f64> = singular.column_vector().iter().copied().collect();
    let s_max = s.iter().fold(0.0f64, |acc, &v| acc.max(v));
    let threshold = options.null_space_tolerance * s_max * s_max;
    if s.len() < n || s.iter().any(|&v| !(v > 0.0 && v * v > threshold)) {
        return Ok(None);
    }
    // R⁻¹ column by column: R X = I; then C = R⁻¹ R⁻ᵀ.
    let mut r_inv = Mat::<f64>::identity(n, n);
    faer::linalg::triangular_solve::solve_upper_triangular_in_place(
        r.as_ref(),
        r_inv.as_mut(),
        par,
    );
    let mut c = Mat::<f64>::zeros(n, n);
    faer::linalg::matmul::matmul(
        c.as_mut(),
        faer::Accum::Replace,
        r_inv.as_ref(),
        r_inv.transpose(),
        1.0,
        par,
    );
    Ok(Some(Mat::from_fn(n, n, |row, col| {
        0.5 * (c[(row, col)] + c[(col, row)])
    })))
}

fn sparse_covariance(
    jacobian: &CsMat<f64>,
    n: usize,
    needed: &[(usize, usize)],
    options: &CovarianceOptions,
) -> Result<Columns, CovarianceError> {
    if n == 0 || needed.is_empty() {
        return Ok(Columns::Sparse(Vec::new()));
    }
    // Lower triangle of JᵀJ (duplicates are summed).
    let mut triplets = Vec::new();
    for row in jacobian.outer_iterator() {
        for (cp, &vp) in row.iter() {
            for (cq, &vq) in row.iter() {
                if cp >= cq {
                    triplets.push(Triplet::new(cp, cq, vp * vq));
                }
            }
        }
    }
    let h = SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &triplets)
        .map_err(|e| CovarianceError::Decomposition(format!("{e:?}")))?;
    let mut diagonal = vec![0.0; n];
    for t in &triplets {
        if t.row == t.col {
            diagonal[t.row] += t.val;
        }
    }
    let rank_deficient = || -> CovarianceError {
        if n <= options.dense_rank_max_dimension {
            match dense_rank(&h, n, options.null_space_tolerance) {
                Ok(rank) if rank < n => CovarianceError::RankDeficient { rank, dimension: n },
                Ok(_) => CovarianceError::NotPositiveDefinite { dimension: n },
                Err(e) => e,
            }
        } else {
            CovarianceError::NotPositiveDefinite { dimension: n }
        }
    };
    let Ok(llt) = h.sp_cholesky(Side::Lower) else {
        return Err(rank_deficient());
    };
    let mut out = Vec::with_capacity(needed.len());
    for &(start, width) in needed {
        let mut rhs = Mat::<f64>::zeros(n, width);
        for c in 0..width {
            rhs[(start + c, c)] = 1.0;
        }
        faer::linalg::solvers::Solve::solve_in_place(&llt, rhs.as_mut());
        for c in 0..width {
            let cjj = rhs[(start + c, c)];
            let bound = diagonal[start + c] * cjj;
            let finite = (0..n).all(|r| rhs[(r, c)].is_finite());
            if !finite || !(cjj > 0.0) || bound * options.null_space_tolerance > 1.0 {
                return Err(rank_deficient());
            }
        }
        out.push((start, rhs));
    }
    Ok(Columns::Sparse(out))
}

/// Numerical rank of the symmetric matrix (lower triangle stored) by a dense eigen-decomposition.
fn dense_rank(
    h: &SparseColMat<usize, f64>,
    n: usize,
    tolerance: f64,
) -> Result<usize, CovarianceError> {
    let mut dense = Mat::<f64>::zeros(n, n);
    let col_ptr = h.symbolic().col_ptr();
    let row_idx = h.symbolic().row_idx();
    let values = h.val();
    for c in 0..n {
        for k in col_ptr[c]..col_ptr[c + 1] {
            let r = row_idx[k];
            dense[(r, c)] = values[k];
            dense[(c, r)] = values[k];
        }
    }
    let eigenvalues = dense
        .self_adjoint_eigenvalues(Side::Lower)
        .map_err(|e| CovarianceError::Decomposition(format!("{e:?}")))?;
    let max = eigenvalues.iter().fold(0.0f64, |a, &b| a.max(b));
    Ok(eigenvalues
        .iter()
        .filter(|&&l| l > tolerance * max && l > 0.0)
        .count())
}
