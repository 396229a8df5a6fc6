//! Essential matrix: normalised 8-point estimate, projection onto the essential manifold,
//! decomposition into the four `(R, t)` candidates and selection by cheirality.
//!
//! # Conventions
//!
//! Observations are correspondences [`BearingPair`] `(x1_i, x2_i)` of bearings in cameras 1
//! and 2 — unit vectors or normalised homogeneous image coordinates `K⁻¹(u, v, 1)` (only the
//! direction matters) — the same slice for the solvers here and for
//! [`EssentialEstimator`](super::EssentialEstimator).
//! The relative pose is `T_21 = (R, t)`: `X_2 = R X_1 + t`, and
//!
//! ```text
//! E = [t]ₓ R,      x2ᵀ E x1 = 0.
//! ```
//!
//! `t` is recovered up to scale (`|t| = 1`) and `E` up to scale and sign (returned with unit
//! Frobenius norm).
//!
//! # Degeneracies
//!
//! The linear 8-point system has a null space of dimension ≥ 3 for a pure rotation (zero
//! baseline: every `[t]ₓ R` fits) and for a planar scene; [`essential_8point`] reports both
//! as [`GeometryError::Degenerate`]. With noise the null space is no longer exact; then
//! [`recover_pose`] reports [`GeometryError::InsufficientParallax`] when the
//! rotation-compensated parallax `∠(x1, Rᵀ x2)` of the correspondences is too small.

use super::error::{GeometryError, Result};
use super::least_squares::{self, Tolerances};
use super::linalg::{right_singular, svd3};
use super::pose::{is_finite3, is_valid_bearing};
use super::triangulation::{depth_along_ray, triangulate_dlt};
use factorgraph::lie::{hat, quaternion_to_rotation_matrix, rotation_angle, Se3};
use factorgraph::loss::{LossSpec, TukeyLoss};
use factorgraph::manifold::{QuaternionManifold, SphereManifold};
use factorgraph::value::BlockValue;
use factorgraph::{AutoDiffCostFunction, CostFunctor, Problem, Scalar};
use nalgebra::{DMatrix, Matrix3, UnitQuaternion, Vector2, Vector3};
use std::sync::Arc;

/// Relative singular-value threshold for the rank tests of the linear solvers.
pub(crate) const RANK_TOL: f64 = 1e-10;

pub(crate) use super::correspondences::split;
pub use super::correspondences::BearingPair;

/// Checks two parallel observation slices (`n ≥ needed`, finite, with a norm that neither
/// vanishes nor overflows: see `is_valid_bearing`).
pub(crate) fn check_pairs(x1: &[Vector3<f64>], x2: &[Vector3<f64>], needed: usize) -> Result<()> {
    if x1.len() != x2.len() {
        return Err(GeometryError::LengthMismatch {
            left: x1.len(),
            right: x2.len(),
        });
    }
    if x1.len() < needed {
        return Err(GeometryError::NotEnoughData {
            needed,
            got: x1.len(),
        });
    }
    if !x1.iter().chain(x2).all(is_valid_bearing) {
        return Err(GeometryError::InvalidInput(
            "non-finite, zero or out-of-range observation (|f|² must be a normal float: scale bearings to unit length)",
        ));
    }
    Ok(())
}

/// Builds the `n×9` epipolar constraint matrix: row `i` is `vec(x2_i x1_iᵀ)` (row-major), so
/// that `A vec(E) = (x2_iᵀ E x1_i)_i`. Observations are scaled to unit norm.
pub(crate) fn epipolar_matrix(x1: &[Vector3<f64>], x2: &[Vector3<f64>]) -> DMatrix<f64> {
    let mut a = DMatrix::zeros(x1.len(), 9);
    for (i, (p, q)) in x1.iter().zip(x2).enumerate() {
        let (p, q) = (p.normalize(), q.normalize());
        for r in 0..3 {
            for c in 0..3 {
                a[(i, 3 * r + c)] = q[r] * p[c];
            }
        }
    }
    a
}

/// Reshapes a row-major 9-vector into a 3×3 matrix.
pub(crate) fn mat_from_row_major(v: &[f64]) -> Matrix3<f64> {
    Matrix3::new(v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7], v[8])
}

/// Hartley normalisation of 2-D points: the similarity `T` (3×3, acting on `(x, y, 1)`)
/// moving the centroid to the origin and scaling the mean distance to `√2`.
/// Errors: all points coincident.
pub(crate) fn hartley_normalization(p: &[Vector2<f64>]) -> Result<Matrix3<f64>> {
    let n = p.len().max(1) as f64;
    let c: Vector2<f64> = p.iter().sum::<Vector2<f64>>() / n;
    let mean_dist = p.iter().map(|q| (q - c).norm()).sum::<f64>() / n;
    if !(mean_dist.is_finite() && mean_dist > 1e-300) {
        return Err(GeometryError::Degenerate("coincident image points"));
    }
    let s = std::f64::consts::SQRT_2 / mean_dist;
    Ok(Matrix3::new(
        s,
        0.0,
        -s * c.x,
        0.0,
        s,
        -s * c.y,
        0.0,
        0.0,
        1.0,
    ))
}

/// Essential matrix of a relative pose `T_21`: `E = [t]ₓ R`.
pub fn essential_from_pose(t_21: &Se3) -> Matrix3<f64> {
    hat(&t_21.translation) * t_21.rotation_matrix()
}

/// Closest essential matrix in Frobenius norm: with `M = U diag(σ₁, σ₂, σ₃) Vᵀ`, returns
/// `U diag(1, 1, 0) Vᵀ / √2` (rank 2, two equal singular values, unit Frobenius norm).
pub fn project_to_essential(m: &Matrix3<f64>) -> Result<Matrix3<f64>> {
    let (u, s, v) = svd3(m)?;
    if s[1] <= 0.0 {
        return Err(GeometryError::Degenerate("matrix of rank < 2"));
    }
    let d = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, 0.0));
    Ok(u * d * v.transpose() / std::f64::consts::SQRT_2)
}

/// Normalised 8-point algorithm for `n ≥ 8` correspondences: when every observation has
/// `z > 0` the points are moved to the normalised image plane and Hartley-normalised
/// (`y = T x`, centroid 0, mean distance √2), otherwise unit bearings are used (`T = I`);
/// the least-squares null vector `Ê` of the constraint matrix is de-normalised,
/// `E = T₂ᵀ Ê T₁`, and projected with [`project_to_essential`]. Returns `E` with unit
/// Frobenius norm.
///
/// Errors: fewer than 8 pairs, invalid input, and [`GeometryError::Degenerate`] when the
/// null space is more than one-dimensional (pure rotation, planar scene, repeated points).
pub fn essential_8point(correspondences: &[BearingPair]) -> Result<Matrix3<f64>> {
    let (x1, x2) = split(correspondences);
    let (x1, x2) = (x1.as_slice(), x2.as_slice());
    check_pairs(x1, x2, 8)?;
    let in_front = x1.iter().chain(x2).all(|v| v.z > 1e-12 * v.norm());
    let (t1, t2) = if in_front {
        let p1: Vec<_> = x1
            .iter()
            .map(|v| Vector2::new(v.x / v.z, v.y / v.z))
            .collect();
        let p2: Vec<_> = x2
            .iter()
            .map(|v| Vector2::new(v.x / v.z, v.y / v.z))
            .collect();
        (hartley_normalization(&p1)?, hartley_normalization(&p2)?)
    } else {
        (Matrix3::identity(), Matrix3::identity())
    };
    let y1: Vec<_> = x1.iter().map(|v| t1 * to_image_plane(v)).collect();
    let y2: Vec<_> = x2.iter().map(|v| t2 * to_image_plane(v)).collect();
    let a = epipolar_matrix(&y1, &y2);
    let (v, s) = right_singular(&a)?;
    if s[7] <= RANK_TOL * s[0] {
        return Err(GeometryError::Degenerate(
            "8-point null space has dimension > 1 (pure rotation, planar scene or repeated points)",
        ));
    }
    let col: Vec<f64> = v.column(8).iter().copied().collect();
    let e = t2.transpose() * mat_from_row_major(&col) * t1;
    project_to_essential(&e)
}

/// The four relative poses `T_21` compatible with `E` (`|t| = 1`):
/// `E = U diag(1,1,0) Vᵀ` (with `det U = det V = +1`), `W = [[0,−1,0],[1,0,0],[0,0,1]]`,
/// `R ∈ {U W Vᵀ, U Wᵀ Vᵀ}`, `t = ±u₃`. Order: `(R₁, +t), (R₁, −t), (R₂, +t), (R₂, −t)`.
pub fn decompose_essential(e: &Matrix3<f64>) -> Result<[Se3; 4]> {
    let (mut u, s, mut v) = svd3(e)?;
    if s[0] <= 0.0 || s[1] <= 1e-6 * s[0] {
        return Err(GeometryError::Degenerate("essential matrix of rank < 2"));
    }
    if u.determinant() < 0.0 {
        u = -u;
    }
    if v.determinant() < 0.0 {
        v = -v;
    }
    let w = Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
    let r1 = u * w * v.transpose();
    let r2 = u * w.transpose() * v.transpose();
    let t: Vector3<f64> = u.column(2).into_owned();
    Ok([
        Se3::from_matrix_parts(r1, t),
        Se3::from_matrix_parts(r1, -t),
        Se3::from_matrix_parts(r2, t),
        Se3::from_matrix_parts(r2, -t),
    ])
}

/// Options of [`recover_pose`].
///
/// # Why the parallax bound is relative to the noise
///
/// Whether the baseline is observable depends on how the rotation-compensated parallax
/// `pᵢ = ∠(x1ᵢ, Rᵀx2ᵢ)` compares with the measurement noise, not on its absolute size: a
/// noise-free scene with 0.1° of parallax (a 3 cm baseline at 10 m) gives its pose to
/// 1e-9, while 2 px of noise hides 0.5°. The noise is estimated from the data themselves:
/// `σ̂ = 1.4826 · median sampson(E, x1ᵢ, x2ᵢ)` (robust standard deviation of the epipolar
/// residuals, normalised units ≈ radians near the image centre). For a pure rotation with
/// noise `σ` the parallax is noise alone, `|pᵢ| ~ Rayleigh(√2 σ)` with median `1.67 σ`, so
/// the default requires `median pᵢ ≥ 4 σ̂` — more than twice what noise alone produces —
/// and no absolute bound (the former default of 0.5° rejected small-baseline and far
/// scenes that are solved to machine precision).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CheiralityOptions {
    /// Absolute minimum median rotation-compensated parallax `∠(x1, Rᵀx2)` in degrees
    /// (default 0: none). Below it [`GeometryError::InsufficientParallax`] is returned.
    pub min_median_parallax_deg: f64,
    /// Minimum ratio of the median parallax (rad) to the noise level `σ̂` of the epipolar
    /// residuals (default 4, see the type's docs; 0 disables the test). Below it the
    /// baseline is not observable above the noise (pure rotation) and
    /// [`GeometryError::InsufficientParallax`] is returned.
    pub min_parallax_to_noise: f64,
    /// Points farther than `max_depth · |t|` (with `|t| = 1`) are not counted as in front
    /// (default 1000): they carry no information about the sign of `t`.
    pub max_depth: f64,
}

impl Default for CheiralityOptions {
    fn default() -> Self {
        Self {
            min_median_parallax_deg: 0.0,
            min_parallax_to_noise: 4.0,
            max_depth: 1000.0,
        }
    }
}

impl CheiralityOptions {
    /// The default options without any parallax requirement (for callers that have already
    /// chosen views with enough parallax, e.g. a RANSAC refit).
    pub fn without_parallax_check() -> Self {
        Self {
            min_median_parallax_deg: 0.0,
            min_parallax_to_noise: 0.0,
            ..Self::default()
        }
    }
}

/// Relative pose selected by cheirality.
#[derive(Debug, Clone, PartialEq)]
pub struct RelativePose {
    /// `T_21` with `|t| = 1`.
    pub pose: Se3,
    /// Number of correspondences triangulated in front of both cameras.
    pub num_in_front: usize,
    /// Per-correspondence flag: triangulated with positive depth in both views.
    pub in_front: Vec<bool>,
    /// Triangulated points in camera-1 coordinates (`None` if triangulation failed).
    pub points: Vec<Option<Vector3<f64>>>,
    /// Median rotation-compensated parallax `∠(x1, Rᵀ x2)`, degrees.
    pub median_parallax_deg: f64,
    /// Robust noise level of the epipolar residuals, `σ̂ = 1.4826 · median sampson(E, x1, x2)`
    /// (normalised image units).
    pub residual_sigma: f64,
}

/// Counts the correspondences in front of both cameras for one candidate `T_21`.
fn cheirality(
    cand: &Se3,
    x1: &[Vector3<f64>],
    x2: &[Vector3<f64>],
    max_depth: f64,
) -> (usize, Vec<bool>, Vec<Option<Vector3<f64>>>) {
    let poses = [Se3::identity(), *cand];
    let mut flags = Vec::with_capacity(x1.len());
    let mut points = Vec::with_capacity(x1.len());
    for (p, q) in x1.iter().zip(x2) {
        match triangulate_dlt(&poses, &[*p, *q]) {
            Ok(x) => {
                let d1 = depth_along_ray(&poses[0], p, &x);
                let d2 = depth_along_ray(&poses[1], q, &x);
                flags.push(d1 > 0.0 && d2 > 0.0 && d1 < max_depth && d2 < max_depth);
                points.push(Some(x));
            }
            Err(_) => {
                flags.push(false);
                points.push(None);
            }
        }
    }
    (flags.iter().filter(|f| **f).count(), flags, points)
}

/// Decomposes `E` ([`decompose_essential`]) and selects the candidate with the most
/// correspondences triangulated in front of both cameras.
///
/// Errors: [`GeometryError::InsufficientParallax`] (pure rotation / too small a baseline
/// for the noise, see [`CheiralityOptions`]; `min_parallax_deg` reports the effective bound
/// `max(min_median_parallax_deg, min_parallax_to_noise · σ̂)` in degrees),
/// [`GeometryError::NoSolution`] if no candidate puts any point in front, plus input errors.
pub fn recover_pose(
    e: &Matrix3<f64>,
    correspondences: &[BearingPair],
    options: &CheiralityOptions,
) -> Result<RelativePose> {
    let (x1, x2) = split(correspondences);
    let (x1, x2) = (x1.as_slice(), x2.as_slice());
    check_pairs(x1, x2, 1)?;
    let candidates = decompose_essential(e)?;
    type Candidate = (Se3, usize, Vec<bool>, Vec<Option<Vector3<f64>>>);
    let mut best: Option<Candidate> = None;
    for cand in candidates.iter() {
        let (count, flags, points) = cheirality(cand, x1, x2, options.max_depth);
        if best.as_ref().is_none_or(|b| count > b.1) {
            best = Some((*cand, count, flags, points));
        }
    }
    let (pose, num_in_front, in_front, points) = best.ok_or(GeometryError::NoSolution)?;
    let mut parallax: Vec<f64> = x1
        .iter()
        .zip(x2)
        .map(|(p, q)| {
            let a = p.normalize();
            let b = pose.rotation.inverse_transform_vector(&q.normalize());
            a.cross(&b).norm().atan2(a.dot(&b)).to_degrees()
        })
        .collect();
    parallax.sort_by(f64::total_cmp);
    let median = parallax[parallax.len() / 2];
    let mut sampson: Vec<f64> = x1
        .iter()
        .zip(x2)
        .map(|(p, q)| sampson_distance(e, p, q))
        .collect();
    sampson.sort_by(f64::total_cmp);
    let residual_sigma = 1.4826 * sampson[sampson.len() / 2];
    let noise_bound_deg = if options.min_parallax_to_noise > 0.0 {
        (options.min_parallax_to_noise * residual_sigma).to_degrees()
    } else {
        0.0
    };
    let bound = options.min_median_parallax_deg.max(noise_bound_deg);
    if median < bound {
        return Err(GeometryError::InsufficientParallax {
            parallax_deg: median,
            min_parallax_deg: bound,
        });
    }
    if num_in_front == 0 {
        return Err(GeometryError::NoSolution);
    }
    Ok(RelativePose {
        pose,
        num_in_front,
        in_front,
        points,
        median_parallax_deg: median,
        residual_sigma,
    })
}

/// Scales a bearing to the normalised image plane (`z = 1`) when `z > 0`; otherwise returns
/// the unit vector.
pub(crate) fn to_image_plane(v: &Vector3<f64>) -> Vector3<f64> {
    if v.z > 1e-12 * v.norm() {
        v / v.z
    } else {
        v.normalize()
    }
}

/// Sampson distance of a correspondence to the epipolar geometry of `E` (first-order
/// geometric error on the normalised image plane):
/// `(x2ᵀ E x1)² / ((E x1)₀² + (E x1)₁² + (Eᵀ x2)₀² + (Eᵀ x2)₁²)`, returned as its square
/// root (same units as the normalised image coordinates, e.g. 1 px ≈ 1/f). `+∞` when the
/// denominator vanishes (a zero matrix, or a point at both epipoles).
pub fn sampson_distance(e: &Matrix3<f64>, x1: &Vector3<f64>, x2: &Vector3<f64>) -> f64 {
    let (p, q) = (to_image_plane(x1), to_image_plane(x2));
    let ep = e * p;
    let etq = e.transpose() * q;
    let num = q.dot(&ep);
    let den = ep.x * ep.x + ep.y * ep.y + etq.x * etq.x + etq.y * etq.y;
    // A zero (or rank-deficient at this point) matrix gives no first-order distance: report
    // the correspondence as infinitely far rather than as a perfect fit.
    if !(den > 0.0) {
        return f64::INFINITY;
    }
    num.abs() / den.sqrt()
}

/// Signed Sampson residual of one correspondence for the relative pose `T_21 = (R, t)`, over
/// a rotation block `q` (4, stored `[x, y, z, w]`, on
/// [`QuaternionManifold::vins`](factorgraph::manifold::QuaternionManifold::vins)) and a
/// translation-direction block `t` (3, on
/// [`SphereManifold`]`::new(3)`):
///
/// ```text
/// E = [t]ₓ R(q),   r = x2ᵀ E x1 / sqrt((E x1)₀² + (E x1)₁² + (Eᵀ x2)₀² + (Eᵀ x2)₁²)
/// ```
///
/// with `x1`, `x2` on the normalised image plane (`z = 1` when `z > 0`, unit vectors otherwise). `R(q)` is the
/// homogeneous (degree-2) quaternion formula and `r` is invariant to the scale of `E`, so the
/// residual does not depend on the norms of `q` and `t`. Written once for `f64` and jets;
/// use it through [`AutoDiffCostFunction`]`<SampsonCost, 7>`. Not evaluable (returns `false`)
/// where the denominator vanishes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SampsonCost {
    /// Observation in camera 1 (normalised image plane, or a unit vector if `z ≤ 0`).
    pub x1: Vector3<f64>,
    /// Observation in camera 2.
    pub x2: Vector3<f64>,
}

impl CostFunctor for SampsonCost {
    const NUM_RESIDUALS: usize = 1;
    const PARAMETER_SIZES: &'static [usize] = &[4, 3];

    fn evaluate<T: Scalar>(&self, parameters: &[&[T]], residuals: &mut [T]) -> bool {
        let (Some(q), Some(t)) = (parameters.first(), parameters.get(1)) else {
            return false;
        };
        if q.len() < 4 || t.len() < 3 || residuals.is_empty() {
            return false;
        }
        let mut r = [T::zero(); 9];
        quaternion_to_rotation_matrix(q, &mut r);
        // E = [t]ₓ R: row i of E is (t × column j of R)_i, written out.
        let mut e = [T::zero(); 9];
        for c in 0..3 {
            let (r0, r1, r2) = (r[c], r[3 + c], r[6 + c]);
            e[c] = t[1] * r2 - t[2] * r1;
            e[3 + c] = t[2] * r0 - t[0] * r2;
            e[6 + c] = t[0] * r1 - t[1] * r0;
        }
        let (p, x) = (&self.x1, &self.x2);
        let ep = |i: usize| e[3 * i] * p.x + e[3 * i + 1] * p.y + e[3 * i + 2] * p.z;
        let etx = |j: usize| e[j] * x.x + e[3 + j] * x.y + e[6 + j] * x.z;
        let (ep0, ep1, ep2) = (ep(0), ep(1), ep(2));
        let (etx0, etx1) = (etx(0), etx(1));
        let num = ep0 * x.x + ep1 * x.y + ep2 * x.z;
        let den = ep0 * ep0 + ep1 * ep1 + etx0 * etx0 + etx1 * etx1;
        if den.value().is_nan() || den.value() <= 0.0 {
            return false;
        }
        residuals[0] = num / den.sqrt();
        true
    }
}

/// Options of [`refine_relative_pose`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RelativePoseOptions {
    /// Maximum number of solver iterations (default 20).
    pub max_iterations: usize,
    /// Robust kernel `ρ` on each squared Sampson residual (normalised image units, e.g.
    /// `LossSpec::Huber(HuberLoss::new(2.0 / f))` for 2 px), or `None` (default) for plain
    /// least squares. A redescending kernel (Tukey) gives correspondences beyond its scale no
    /// influence at all; Huber and Cauchy bound it.
    pub loss: Option<LossSpec>,
}

impl Default for RelativePoseOptions {
    fn default() -> Self {
        Self {
            max_iterations: 20,
            loss: None,
        }
    }
}

/// Refinement of a relative pose `T_21` (`|t| = 1`) minimising
/// `½ Σ ρ(sampson(E(R, t), x1_i, x2_i)²)` (`ρ(s) = s` without a loss) over its 5 degrees of
/// freedom, with the project's solver: a `factorgraph::Problem` with a rotation block on
/// `QuaternionManifold::vins()` (right perturbation `R Exp(φ)`), a translation-direction
/// block on `SphereManifold::new(3)` and one [`SampsonCost`] (automatic differentiation) per
/// correspondence with the optional kernel of [`RelativePoseOptions::loss`], minimised by
/// [`solvers::solve`] (Levenberg–Marquardt, dense QR) in at most
/// [`RelativePoseOptions::max_iterations`] iterations.
///
/// Errors: fewer than 5 pairs, invalid input, zero translation
/// ([`GeometryError::InvalidInput`]), a Sampson residual that cannot be evaluated at `initial`
/// or a solver failure ([`GeometryError::Numerical`]).
pub fn refine_relative_pose(
    initial: &Se3,
    correspondences: &[BearingPair],
    options: &RelativePoseOptions,
) -> Result<Se3> {
    let (x1, x2) = split(correspondences);
    let (x1, x2) = (x1.as_slice(), x2.as_slice());
    check_pairs(x1, x2, 5)?;
    if !(initial.translation.norm() > 0.0 && is_finite3(&initial.translation)) {
        return Err(GeometryError::InvalidInput(
            "relative pose needs a non-zero translation",
        ));
    }
    if !initial.is_finite() {
        return Err(GeometryError::InvalidInput("non-finite rotation"));
    }
    let mut problem = Problem::new();
    let rotation = problem
        .add_parameter_block_on(&initial.rotation.to_storage(), QuaternionManifold::vins())
        .map_err(|_| GeometryError::Numerical("rotation block"))?;
    let direction = problem
        .add_parameter_block_on(
            initial.translation.normalize().as_slice(),
            SphereManifold::new(3),
        )
        .map_err(|_| GeometryError::Numerical("translation block"))?;
    let loss = options.loss.map(|l| l.build_arc());
    for (a, b) in x1.iter().zip(x2) {
        let cost = SampsonCost {
            x1: to_image_plane(a),
            x2: to_image_plane(b),
        };
        problem
            .add_residual_block_arc(
                Arc::new(AutoDiffCostFunction::<_, 7>::new(cost)),
                loss.clone(),
                &[rotation, direction],
            )
            .map_err(|_| GeometryError::Numerical("Sampson residual block"))?;
    }
    let options = least_squares::dense_options(&Tolerances::tight(options.max_iterations));
    let summary = least_squares::solve(&mut problem, &options)?;
    if !summary.is_solution_usable() {
        return Err(GeometryError::Numerical("relative pose refinement failed"));
    }
    let r = problem
        .parameter_values(rotation)
        .ok()
        .and_then(|x| UnitQuaternion::read(x).ok());
    let t = match problem.parameter_values(direction) {
        Ok(&[x, y, z]) => Some(Vector3::new(x, y, z)),
        _ => None,
    };
    match (r, t) {
        (Some(r), Some(t)) if t.norm() > 0.0 => Ok(Se3::new(r, t.normalize())),
        _ => Err(GeometryError::Numerical(
            "refined relative pose not readable",
        )),
    }
}

/// Options of [`refine_relative_pose_robust`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobustRefitOptions {
    /// Maximum number of re-scaling rounds (default 5).
    pub max_rounds: usize,
    /// Solver iterations per round (default 20).
    pub max_iterations: usize,
    /// Tukey scale in units of the robust standard deviation, `c = k σ̂` (default 4.685: 95 %
    /// asymptotic efficiency for Gaussian residuals).
    pub tukey_k: f64,
    /// Lower bound of the Tukey scale `c` in normalised image units (default 1e-12, about
    /// 5e-10 px): keeps the kernel defined when the inliers fit exactly.
    pub min_scale: f64,
}

impl Default for RobustRefitOptions {
    fn default() -> Self {
        Self {
            max_rounds: 5,
            max_iterations: 20,
            tukey_k: 4.685,
            min_scale: 1e-12,
        }
    }
}

/// Robust refinement of `T_21` on correspondences that may still hold outliers — e.g. the
/// inliers of a RANSAC threshold, among which wrong matches lie *inside* the threshold — by
/// M-estimation with a re-estimated scale (iteratively re-scaled Tukey biweight). Each round:
///
/// ```text
/// rᵢ = sampson(E(R, t), x1ᵢ, x2ᵢ),    σ̂ = 1.4826 · median |rᵢ|    (MAD: σ for Gaussian rᵢ)
/// c  = max(k σ̂, c_min),               (R, t) ← argmin ½ Σ ρ_Tukey,c(rᵢ²)  (refine_relative_pose)
/// ```
///
/// until the pose stops moving (1e-14) or [`RobustRefitOptions::max_rounds`]. Tukey's kernel
/// is redescending: a correspondence with `|r| > c` has no influence at all, so with a majority
/// of noise-free inliers `σ̂ → 0` and the answer is their exact pose, whatever the outliers
/// (a least-squares or Huber fit is pulled by every one of them). With Gaussian noise it is
/// 95 % efficient. Needs more than half of the correspondences to be inliers (the median).
///
/// Errors: those of [`refine_relative_pose`], and [`GeometryError::InvalidInput`] for
/// invalid options.
pub fn refine_relative_pose_robust(
    initial: &Se3,
    correspondences: &[BearingPair],
    options: &RobustRefitOptions,
) -> Result<Se3> {
    let (x1, x2) = split(correspondences);
    let (x1, x2) = (x1.as_slice(), x2.as_slice());
    check_pairs(x1, x2, 5)?;
    let valid = options.tukey_k.is_finite()
        && options.tukey_k > 0.0
        && options.min_scale.is_finite()
        && options.min_scale > 0.0;
    if !valid {
        return Err(GeometryError::InvalidInput(
            "robust refit: tukey_k and min_scale must be finite and > 0",
        ));
    }
    let mut pose = *initial;
    let mut residuals = Vec::with_capacity(x1.len());
    for _ in 0..options.max_rounds.max(1) {
        let e = essential_from_pose(&pose);
        residuals.clear();
        residuals.extend(x1.iter().zip(x2).map(|(a, b)| sampson_distance(&e, a, b)));
        residuals.sort_by(f64::total_cmp);
        let sigma = 1.4826 * residuals[residuals.len() / 2];
        let scale = (options.tukey_k * sigma).max(options.min_scale);
        let loss = TukeyLoss::try_new(scale).ok_or(GeometryError::Numerical(
            "robust refit: no finite residual scale (most correspondences unexplained)",
        ))?;
        let next = refine_relative_pose(
            &pose,
            correspondences,
            &RelativePoseOptions {
                max_iterations: options.max_iterations,
                loss: Some(LossSpec::Tukey(loss)),
            },
        )?;
        let moved = rotation_angle(&(pose.rotation_matrix().transpose() * next.rotation_matrix()))
            + (next.translation - pose.translation).norm();
        pose = next;
        if moved <= 1e-14 {
            break;
        }
    }
    Ok(pose)
}

/// Distance between two essential (or fundamental) matrices up to scale and sign:
/// `min(|A/|A| − B/|B||, |A/|A| + B/|B||)` (Frobenius norms).
pub fn matrix_distance_up_to_scale(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    let (na, nb) = (a.norm(), b.norm());
    if na == 0.0 || nb == 0.0 {
        return f64::INFINITY;
    }
    let (a, b) = (a / na, b / nb);
    (a - b).norm().min((a + b).norm())
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
pub(crate) mod tests {
    use super::super::test_util::{observe, random_rotation, rng, scene_points, zip};
    use super::*;
    use rand_chacha::ChaCha8Rng;

    /// Two-view scene: `T_21` and correspondences with noise `sigma` (normalised units).
    pub(crate) fn two_view(
        r: &mut ChaCha8Rng,
        n: usize,
        sigma: f64,
        baseline: f64,
    ) -> (Se3, Vec<Vector3<f64>>, Vec<Vector3<f64>>) {
        let rot = random_rotation(r, 0.3);
        let c2 = super::super::test_util::uniform3(
            r,
            Vector3::new(-1.0, -1.0, -0.5),
            Vector3::new(1.0, 1.0, 0.5),
        )
        .normalize()
            * baseline;
        let t21 = Se3::from_matrix_parts(rot, -(rot * c2));
        let pts = scene_points(r, n);
        let x1 = pts
            .iter()
            .map(|p| observe(r, &Se3::identity(), p, sigma))
            .collect();
        let x2 = pts.iter().map(|p| observe(r, &t21, p, sigma)).collect();
        (t21, x1, x2)
    }

    /// Plain least-squares refinement options with `max_iterations`.
    fn opts(max_iterations: usize) -> RelativePoseOptions {
        RelativePoseOptions {
            max_iterations,
            ..RelativePoseOptions::default()
        }
    }

    pub(crate) fn pose_errors(est: &Se3, truth: &Se3) -> (f64, f64) {
        let rot = rotation_angle(&(est.rotation_matrix().transpose() * truth.rotation_matrix()));
        let t = est.translation.normalize() - truth.translation.normalize();
        (rot, t.norm())
    }

    /// Signed Sampson residual of `x2ᵀ E x1 = 0`, written out here (independent of
    /// [`sampson_distance`]): `x2ᵀEx1 / √((Ex1)₀² + (Ex1)₁² + (Eᵀx2)₀² + (Eᵀx2)₁²)`. With
    /// isotropic noise `σ` on both normalised coordinates of both views it has variance `σ²`
    /// to first order, so minimising its square is maximum likelihood to first order.
    fn signed_sampson(e: &Matrix3<f64>, x1: &Vector3<f64>, x2: &Vector3<f64>) -> f64 {
        let (a, b) = (e * x1, e.transpose() * x2);
        x2.dot(&a) / (a.x * a.x + a.y * a.y + b.x * b.x + b.y * b.y).sqrt()
    }

    /// Relative-pose error coordinates `(ω, β)` at the truth `T_21 = (R, t)`, `|t| = 1`:
    /// `R̂ = R exp(ω)`, `t̂/|t̂| = t + Bβ` to first order, `B` an orthonormal basis of `t⊥`.
    pub(crate) struct PoseCrb {
        truth: Se3,
        basis: nalgebra::Matrix3x2<f64>,
        /// `σ² (JᵀJ)⁻¹`, `J = ∂r/∂(ω, β)` of the signed Sampson residuals at the truth.
        covariance: nalgebra::SMatrix<f64, 5, 5>,
    }

    impl PoseCrb {
        /// The Cramér–Rao bound of `(ω, β)` from noise-free correspondences `x1 ↔ x2` of the
        /// scene and the noise `σ` (normalised units) added to every coordinate; the Jacobian
        /// by central differences of [`signed_sampson`].
        pub(crate) fn new(
            truth: &Se3,
            x1: &[Vector3<f64>],
            x2: &[Vector3<f64>],
            sigma: f64,
        ) -> Self {
            let t = truth.translation.normalize();
            let a = if t.x.abs() < 0.9 {
                Vector3::x()
            } else {
                Vector3::y()
            };
            let b1 = t.cross(&a).normalize();
            let b2 = t.cross(&b1);
            let basis = nalgebra::Matrix3x2::from_columns(&[b1, b2]);
            let rot = truth.rotation_matrix();
            let essential = |p: &nalgebra::SVector<f64, 5>| {
                let r = rot * factorgraph::lie::exp_so3_matrix(&Vector3::new(p[0], p[1], p[2]));
                let tt = t + basis * nalgebra::Vector2::new(p[3], p[4]);
                factorgraph::lie::hat(&tt) * r
            };
            let h = 1e-6;
            let mut info = nalgebra::SMatrix::<f64, 5, 5>::zeros();
            for (a, b) in x1.iter().zip(x2) {
                let mut row = nalgebra::SVector::<f64, 5>::zeros();
                for k in 0..5 {
                    let mut d = nalgebra::SVector::<f64, 5>::zeros();
                    d[k] = h;
                    row[k] = (signed_sampson(&essential(&d), a, b)
                        - signed_sampson(&essential(&-d), a, b))
                        / (2.0 * h);
                }
                info += row * row.transpose();
            }
            let covariance =
                info.try_inverse().expect("pose information is regular") * sigma * sigma;
            PoseCrb {
                truth: *truth,
                basis,
                covariance,
            }
        }

        /// `(ω̂, β̂)` of an estimate: `ω̂ = log(Rᵀ R̂)`, `β̂ = Bᵀ (t̂/|t̂| − t)`.
        fn error(&self, est: &Se3) -> nalgebra::SVector<f64, 5> {
            let w = factorgraph::lie::log_so3_matrix(
                &(self.truth.rotation_matrix().transpose() * est.rotation_matrix()),
            );
            let b = self.basis.transpose()
                * (est.translation.normalize() - self.truth.translation.normalize());
            nalgebra::SVector::<f64, 5>::new(w.x, w.y, w.z, b.x, b.y)
        }

        /// `eᵀ Σ⁻¹ e` of the full error (χ²₅ for an efficient estimator, to first order).
        pub(crate) fn chi2(&self, est: &Se3) -> f64 {
            let e = self.error(est);
            let inv = self.covariance.try_inverse().expect("regular");
            (e.transpose() * inv * e)[0]
        }

        /// `ωᵀ Σ_ωω⁻¹ ω` of the rotation error alone (χ²₃ for an efficient estimator).
        pub(crate) fn rotation_chi2(&self, est: &Se3) -> f64 {
            let w = self.error(est).fixed_rows::<3>(0).into_owned();
            let inv = self
                .covariance
                .fixed_view::<3, 3>(0, 0)
                .into_owned()
                .try_inverse()
                .expect("regular");
            (w.transpose() * inv * w)[0]
        }
    }

    /// Hartley normalisation written out here (centroid to 0, mean distance to √2).
    pub(crate) fn hartley(p: &[Vector2<f64>]) -> Matrix3<f64> {
        let c = p.iter().sum::<Vector2<f64>>() / p.len() as f64;
        let d = p.iter().map(|q| (q - c).norm()).sum::<f64>() / p.len() as f64;
        let s = std::f64::consts::SQRT_2 / d;
        Matrix3::new(s, 0.0, -s * c.x, 0.0, s, -s * c.y, 0.0, 0.0, 1.0)
    }

    /// First-order covariance of a normalised 8-point estimate, as the algorithm defines it
    /// (Hartley normalisation, null vector of `A`, linear de-normalisation), derived here and
    /// not run through the code: for noise-free homogeneous points `p̃` (noise `σ` on their
    /// first two coordinates), `yᵢ = T p̃ᵢ`, rows `aᵢ = wᵢ vec(y2ᵢ y1ᵢᵀ)` (row-major,
    /// `wᵢ = 1/(|y1ᵢ||y2ᵢ|)` as the code builds its rows from unit vectors) and true null
    /// vector `ê`, perturbation theory of the smallest singular vector gives
    /// `δê = −(AᵀA)⁺ Aᵀ (δA ê)` with independent `(δA ê)ᵢ` of variance `σ² wᵢ² dᵢ²`,
    /// `dᵢ² = |(Êᵀy2ᵢ)ᵀ T1[:, :2]|² + |(Ê y1ᵢ)ᵀ T2[:, :2]|²`, so
    /// `Cov(δê) = σ² (AᵀA)⁺ (Σ wᵢ²dᵢ² aᵢaᵢᵀ) (AᵀA)⁺`. Returns the covariance of
    /// `vec(T2ᵀ δÊ T1)` (row-major) and the de-normalised truth `T2ᵀ Ê T1`; the projection onto
    /// the essential (or rank-2) matrices is to first order the orthogonal projection onto their
    /// tangent space, which the callers' coordinates already apply.
    pub(crate) fn eight_point_covariance(
        m_true: &Matrix3<f64>,
        p1: &[Vector2<f64>],
        p2: &[Vector2<f64>],
        sigma: f64,
    ) -> (nalgebra::SMatrix<f64, 9, 9>, Matrix3<f64>) {
        use nalgebra::{SMatrix, SVector};
        let (t1, t2) = (hartley(p1), hartley(p2));
        // Ê = T2⁻ᵀ M T1⁻¹: the null vector in normalised coordinates.
        let e_hat = t2.try_inverse().unwrap().transpose() * m_true * t1.try_inverse().unwrap();
        let e_hat = e_hat / e_hat.norm();
        let rm = |m: &Matrix3<f64>| SVector::<f64, 9>::from_row_slice(m.transpose().as_slice());
        let (mut n, mut meat) = (SMatrix::<f64, 9, 9>::zeros(), SMatrix::<f64, 9, 9>::zeros());
        for (a, b) in p1.iter().zip(p2) {
            let y1 = t1 * Vector3::new(a.x, a.y, 1.0);
            let y2 = t2 * Vector3::new(b.x, b.y, 1.0);
            // The constraint rows are built from unit vectors (`epipolar_matrix` documents
            // this): a per-row weight 1/(|y1||y2|).
            let w = 1.0 / (y1.norm() * y2.norm());
            let row = rm(&(y2 * y1.transpose())) * w;
            let (g1, g2) = (e_hat.transpose() * y2, e_hat * y1);
            let d2 = (g1.dot(&t1.column(0))).powi(2)
                + (g1.dot(&t1.column(1))).powi(2)
                + (g2.dot(&t2.column(0))).powi(2)
                + (g2.dot(&t2.column(1))).powi(2);
            n += row * row.transpose();
            meat += row * row.transpose() * d2 * w * w;
        }
        let eig = n.symmetric_eigen();
        let smallest = (0..9)
            .min_by(|a, b| eig.eigenvalues[*a].total_cmp(&eig.eigenvalues[*b]))
            .unwrap();
        let mut pinv = SMatrix::<f64, 9, 9>::zeros();
        for k in (0..9).filter(|k| *k != smallest) {
            let v = eig.eigenvectors.column(k);
            pinv += v * v.transpose() / eig.eigenvalues[k];
        }
        let cov_hat = pinv * meat * pinv * (sigma * sigma);
        // L: vec(Ê) ↦ vec(T2ᵀ Ê T1), column by column.
        let mut l = SMatrix::<f64, 9, 9>::zeros();
        for k in 0..9 {
            let mut unit = Matrix3::zeros();
            unit[(k / 3, k % 3)] = 1.0;
            l.set_column(k, &rm(&(t2.transpose() * unit * t1)));
        }
        (l * cov_hat * l.transpose(), t2.transpose() * e_hat * t1)
    }

    impl PoseCrb {
        /// First-order covariance of the normalised 8-point pose (see
        /// [`eight_point_covariance`]) in the `(ω, β)` coordinates: with `E = s[t]ₓR`,
        /// `dE = s(M (ω, β)) + ds·[t]ₓR`, `M = [vec([t]ₓR[eₖ]ₓ), vec([bₖ]ₓR)]`, orthogonal to
        /// `E`, so `(ω, β) = M⁺ δE / s`.
        pub(crate) fn eight_point_covariance(
            &self,
            x1: &[Vector3<f64>],
            x2: &[Vector3<f64>],
            sigma: f64,
        ) -> nalgebra::SMatrix<f64, 5, 5> {
            use factorgraph::lie::hat;
            use nalgebra::{SMatrix, SVector};
            let planar = |v: &[Vector3<f64>]| -> Vec<Vector2<f64>> {
                v.iter()
                    .map(|v| Vector2::new(v.x / v.z, v.y / v.z))
                    .collect()
            };
            let r = self.truth.rotation_matrix();
            let t = self.truth.translation.normalize();
            let e = hat(&t) * r;
            let (cov, e_denorm) = eight_point_covariance(&e, &planar(x1), &planar(x2), sigma);
            let rm = |m: &Matrix3<f64>| SVector::<f64, 9>::from_row_slice(m.transpose().as_slice());
            let scale = rm(&e_denorm).dot(&rm(&e)) / rm(&e).norm_squared();
            let mut m = SMatrix::<f64, 9, 5>::zeros();
            for k in 0..3 {
                m.set_column(k, &rm(&(e * hat(&Vector3::ith(k, 1.0)))));
            }
            for k in 0..2 {
                m.set_column(3 + k, &rm(&(hat(&self.basis.column(k).into_owned()) * r)));
            }
            let g = (m.transpose() * m).try_inverse().unwrap() * m.transpose() / scale;
            g * cov * g.transpose()
        }

        /// First-order covariance of the pose from a minimal solver on exactly five noise-free
        /// correspondences plus noise `σ`: the solution near the truth keeps the five
        /// constraints `x2ᵢᵀ E(θ) x1ᵢ = 0`, so `J δθ = −(gᵢ · noiseᵢ)` with
        /// `Jᵢₖ = x2ᵢᵀ Mₖ x1ᵢ` (the `M` of [`PoseCrb::eight_point_covariance`]) and
        /// `|gᵢ|² = |(Eᵀx2ᵢ)[:2]|² + |(E x1ᵢ)[:2]|²`: `C = σ² J⁻¹ diag(|gᵢ|²) J⁻ᵀ`. Any exact
        /// minimal solver has it, whatever its algebra.
        pub(crate) fn minimal_covariance(
            &self,
            x1: &[Vector3<f64>],
            x2: &[Vector3<f64>],
            sigma: f64,
        ) -> nalgebra::SMatrix<f64, 5, 5> {
            use factorgraph::lie::hat;
            use nalgebra::SMatrix;
            let r = self.truth.rotation_matrix();
            let e = hat(&self.truth.translation.normalize()) * r;
            let mut dirs = Vec::new();
            for k in 0..3 {
                dirs.push(e * hat(&Vector3::ith(k, 1.0)));
            }
            for k in 0..2 {
                dirs.push(hat(&self.basis.column(k).into_owned()) * r);
            }
            let mut j = SMatrix::<f64, 5, 5>::zeros();
            let mut d = SMatrix::<f64, 5, 5>::zeros();
            for (i, (a, b)) in x1.iter().zip(x2).enumerate().take(5) {
                for (k, m) in dirs.iter().enumerate() {
                    j[(i, k)] = b.dot(&(m * a));
                }
                let (g1, g2) = (e.transpose() * b, e * a);
                d[(i, i)] = g1.x * g1.x + g1.y * g1.y + g2.x * g2.x + g2.y * g2.y;
            }
            let ji = j.try_inverse().expect("minimal configuration is regular");
            ji * d * ji.transpose() * (sigma * sigma)
        }

        /// First-order covariance of the five-point pose on `n > 5` correspondences, as the
        /// algorithm defines it (the root on the essential manifold inside the least-squares
        /// 4-D null space of the unit-row system `A`), derived here and not run through the
        /// code. With `N = AᵀA` at the noise-free points, `ê = vec(E)/|E|` its null vector,
        /// `S` the span of its four smallest eigenvectors and `V⊥, Λ⊥` the other five
        /// eigenpairs: the perturbed subspace moves `ê` by `δP_S ê = −V⊥Λ⊥⁻¹V⊥ᵀ Aᵀ r`,
        /// `r = δA ê` (independent entries of variance `σ² wᵢ² dᵢ²`, as in
        /// [`eight_point_covariance`]). The root `ê + Mθ/|E|` (tangent directions `M` of
        /// [`PoseCrb::eight_point_covariance`], orthogonal to `E`) must lie in the perturbed
        /// subspace: `V⊥ᵀ M θ/|E| = −Λ⊥⁻¹ V⊥ᵀ Aᵀ r`, so `θ = −|E| (V⊥ᵀM)⁻¹ Λ⊥⁻¹ V⊥ᵀ Aᵀ r` and
        /// `C = σ² K (Σ wᵢ²dᵢ² aᵢaᵢᵀ) Kᵀ`. For `n = 5` the subspace is the exact null space
        /// and this reduces to [`PoseCrb::minimal_covariance`].
        pub(crate) fn five_point_covariance(
            &self,
            x1: &[Vector3<f64>],
            x2: &[Vector3<f64>],
            sigma: f64,
        ) -> nalgebra::SMatrix<f64, 5, 5> {
            use factorgraph::lie::hat;
            use nalgebra::{SMatrix, SVector};
            let rm = |m: &Matrix3<f64>| SVector::<f64, 9>::from_row_slice(m.transpose().as_slice());
            let r = self.truth.rotation_matrix();
            let e = hat(&self.truth.translation.normalize()) * r;
            let e_norm = e.norm();
            let e_hat = e / e_norm;
            let (mut n, mut meat) = (SMatrix::<f64, 9, 9>::zeros(), SMatrix::<f64, 9, 9>::zeros());
            for (a, b) in x1.iter().zip(x2) {
                // Rows from unit vectors (`epipolar_matrix`): weight 1/(|x1||x2|).
                let w = 1.0 / (a.norm() * b.norm());
                let row = rm(&(b * a.transpose())) * w;
                let (g1, g2) = (e_hat.transpose() * b, e_hat * a);
                let d2 = g1.x * g1.x + g1.y * g1.y + g2.x * g2.x + g2.y * g2.y;
                n += row * row.transpose();
                meat += row * row.transpose() * d2 * w * w;
            }
            let eig = n.symmetric_eigen();
            let mut order: Vec<usize> = (0..9).collect();
            order.sort_by(|a, b| eig.eigenvalues[*a].total_cmp(&eig.eigenvalues[*b]));
            let mut m = SMatrix::<f64, 9, 5>::zeros();
            for k in 0..3 {
                m.set_column(k, &rm(&(e * hat(&Vector3::ith(k, 1.0)))));
            }
            for k in 0..2 {
                m.set_column(3 + k, &rm(&(hat(&self.basis.column(k).into_owned()) * r)));
            }
            // Rows of `Λ⊥⁻¹ V⊥ᵀ` and of `V⊥ᵀ M` over the five largest eigenpairs.
            let (mut lv, mut vm) = (SMatrix::<f64, 5, 9>::zeros(), SMatrix::<f64, 5, 5>::zeros());
            for (row, &k) in order[4..].iter().enumerate() {
                let v = eig.eigenvectors.column(k);
                lv.set_row(row, &(v.transpose() / eig.eigenvalues[k]));
                vm.set_row(row, &(v.transpose() * m));
            }
            let k = vm
                .try_inverse()
                .expect("tangent transversal to the subspace")
                * lv
                * e_norm;
            k * meat * k.transpose() * (sigma * sigma)
        }

        /// `eᵀ C⁻¹ e` of the full 5-dof error against a covariance `C`.
        pub(crate) fn chi2_against(&self, est: &Se3, c: &nalgebra::SMatrix<f64, 5, 5>) -> f64 {
            let e = self.error(est);
            (e.transpose() * c.try_inverse().expect("regular") * e)[0]
        }
    }

    /// [`two_view`] with noise, and the same scene's noise-free correspondences (the scene
    /// is drawn from a clone of the generator; noise draws come after the scene's).
    #[allow(clippy::type_complexity)]
    pub(crate) fn two_view_with_truth(
        r: &mut ChaCha8Rng,
        n: usize,
        sigma: f64,
        baseline: f64,
    ) -> (
        Se3,
        Vec<Vector3<f64>>,
        Vec<Vector3<f64>>,
        Vec<Vector3<f64>>,
        Vec<Vector3<f64>>,
    ) {
        let (_, c1, c2) = two_view(&mut r.clone(), n, 0.0, baseline);
        let (t21, x1, x2) = two_view(r, n, sigma, baseline);
        (t21, x1, x2, c1, c2)
    }

    #[test]
    fn eight_point_recovers_truth_noise_free() {
        let mut r = rng(41);
        for _ in 0..10 {
            let (t21, x1, x2) = two_view(&mut r, 20, 0.0, 1.0);
            let e = essential_8point(&zip(&x1, &x2)).unwrap();
            let dist = matrix_distance_up_to_scale(&e, &essential_from_pose(&t21));
            println!("MEASURE 8pt E dist {dist:e}");
            assert!(dist < 1e-9, "{dist}");
            let svals = e.singular_values();
            assert!(
                (svals.max()
                    - svals
                        .iter()
                        .copied()
                        .filter(|s| *s > 1e-6)
                        .fold(f64::INFINITY, f64::min))
                .abs()
                    < 1e-12
            );
            let rel = recover_pose(&e, &zip(&x1, &x2), &CheiralityOptions::default()).unwrap();
            assert_eq!(rel.num_in_front, 20);
            let (er, et) = pose_errors(&rel.pose, &t21);
            assert!(er < 1e-9 && et < 1e-9, "{er} {et}");
            // The triangulated points in camera 1 reproject onto x1.
            let p = rel.points[0].unwrap();
            assert!((p / p.z - x1[0]).norm() < 1e-9);
            for (a, b) in x1.iter().zip(&x2) {
                assert!(sampson_distance(&e, a, b) < 1e-12);
            }
        }
    }

    #[test]
    fn eight_point_and_lm_errors_against_the_cramer_rao_bound() {
        use factorgraph::stats::chi2_quantile;
        let trials = 100;
        for sigma in [0.002, 0.004] {
            let mut r = rng(42);
            let (mut chi2_8pt, mut chi2_lm, mut rot_8pt, mut rot_lm) = (0.0, 0.0, 0.0, 0.0);
            let mut chi2_8pt_own = 0.0;
            for _ in 0..trials {
                let (t21, x1, x2, c1, c2) = two_view_with_truth(&mut r, 100, sigma, 1.0);
                let crb = PoseCrb::new(&t21, &c1, &c2, sigma);
                let e = essential_8point(&zip(&x1, &x2)).unwrap();
                let rel = recover_pose(&e, &zip(&x1, &x2), &CheiralityOptions::default()).unwrap();
                let refined = refine_relative_pose(&rel.pose, &zip(&x1, &x2), &opts(30)).unwrap();
                chi2_8pt += crb.chi2(&rel.pose);
                let own = crb.eight_point_covariance(&c1, &c2, sigma);
                chi2_8pt_own += crb.chi2_against(&rel.pose, &own);
                chi2_lm += crb.chi2(&refined);
                rot_8pt += pose_errors(&rel.pose, &t21).0;
                rot_lm += pose_errors(&refined, &t21).0;
            }
            let k = 5 * trials;
            println!(
                "MEASURE σ={sigma}: χ²/k 8pt {:.4} (own first-order covariance {:.4}) LM {:.4}; mean rot err 8pt {:.3e} LM {:.3e} rad",
                chi2_8pt / k as f64,
                chi2_8pt_own / k as f64,
                chi2_lm / k as f64,
                rot_8pt / trials as f64,
                rot_lm / trials as f64
            );
            // LM on the Sampson error is maximum likelihood to first order: its 5-dof pose
            // error, whitened by the Cramér–Rao bound, sums to χ² with 5·trials dof.
            // Two-sided 99.8 % window from the χ² quantiles.
            let (lo, hi) = (chi2_quantile(k, 0.001), chi2_quantile(k, 0.999));
            assert!(
                chi2_lm > lo && chi2_lm < hi,
                "LM χ² {chi2_lm} not in [{lo}, {hi}]"
            );
            // The linear 8-point estimate cannot beat the bound (same lower quantile), and is
            // far from it here (χ²/k ≈ 62: its error lies along directions the data fix well).
            assert!(
                chi2_8pt > lo,
                "8-point χ² {chi2_8pt} below the Cramér–Rao bound"
            );
            // Against its own first-order covariance (derived from the algorithm's definition
            // in `eight_point_covariance`, not from running it) the same two-sided window
            // holds: measured χ²/k 1.015 at σ = 1e-4 (first-order regime), 1.05 at 1 px and
            // 1.14 at 2 px, where second-order terms (∝ σ²) start to show. A missing Hartley
            // normalisation or a different rank projection changes that covariance by far more.
            assert!(
                chi2_8pt_own > lo && chi2_8pt_own < hi,
                "8-point χ² against its first-order covariance {chi2_8pt_own} not in [{lo}, {hi}]"
            );
        }
        // Noise-free: LM stays at the truth.
        let mut r = rng(45);
        let (t21, x1, x2) = two_view(&mut r, 20, 0.0, 1.0);
        let refined = refine_relative_pose(&t21, &zip(&x1, &x2), &opts(10)).unwrap();
        let (er, et) = pose_errors(&refined, &t21);
        assert!(er < 1e-9 && et < 1e-9, "{er} {et}");
    }

    #[test]
    fn refine_relative_pose_with_a_robust_loss_ignores_gross_outliers() {
        use factorgraph::loss::{CauchyLoss, HuberLoss};
        let mut r = rng(47);
        let (t21, mut x1, mut x2) = two_view(&mut r, 40, 0.0, 1.0);
        let e = essential_from_pose(&t21);
        // Ten wrong matches, each at least 0.05 (23 px at f = 460) from its epipolar line.
        let (_, y1, y2) = two_view(&mut r, 200, 0.0, 1.0);
        let mut added = 0;
        for k in 0..200 {
            let (a, b) = (y1[k], y2[(k + 7) % 200]);
            if added < 10 && sampson_distance(&e, &a, &b) > 0.05 {
                x1.push(a);
                x2.push(b);
                added += 1;
            }
        }
        assert_eq!(added, 10);
        let start = Se3::from_matrix_parts(
            t21.rotation_matrix()
                * factorgraph::lie::exp_so3_matrix(&Vector3::new(0.01, -0.01, 0.005)),
            (t21.translation + Vector3::new(0.02, 0.0, -0.01)).normalize(),
        );
        let error = |loss: Option<LossSpec>| {
            let options = RelativePoseOptions {
                max_iterations: 50,
                loss,
            };
            let p = refine_relative_pose(&start, &zip(&x1, &x2), &options).unwrap();
            let (er, et) = pose_errors(&p, &t21);
            er.max(et)
        };
        let plain = error(None);
        let huber = error(Some(LossSpec::Huber(HuberLoss::new(0.005))));
        let cauchy = error(Some(LossSpec::Cauchy(CauchyLoss::new(0.005))));
        let tukey = error(Some(LossSpec::Tukey(TukeyLoss::new(0.01))));
        println!("MEASURE relative pose with 10/50 gross outliers: plain {plain:e} huber {huber:e} cauchy {cauchy:e} tukey {tukey:e}");
        // 20 % of gross outliers: least squares and Huber (bounded but non-vanishing
        // influence, measured 0.60 and 0.64 rad) are dragged away, Cauchy's decaying influence
        // leaves a small bias (measured 1.2e-2), and the redescending Tukey kernel none.
        assert!(plain > 0.1, "{plain}");
        assert!(cauchy < 0.1 * plain, "{cauchy} {plain}");
        assert!(tukey < 1e-9, "{tukey}");
    }

    #[test]
    fn small_baseline_and_far_scenes_are_solved_and_pure_rotation_is_not() {
        let old_default = CheiralityOptions {
            min_median_parallax_deg: 0.5,
            min_parallax_to_noise: 0.0,
            ..CheiralityOptions::default()
        };
        let mut r = rng(48);
        // 3 cm baseline sideways at 4–8 m, and 25 cm mostly forward at 40–80 m: both well
        // under 0.5° of median parallax.
        for (c2, depth_scale) in [
            (Vector3::new(0.03, 0.005, 0.0), 1.0),
            (Vector3::new(0.1, 0.0, 0.23), 10.0),
        ] {
            for sigma in [0.0, 1e-4] {
                let rot = random_rotation(&mut r, 0.3);
                let t21 = Se3::from_matrix_parts(rot, -(rot * c2));
                let pts: Vec<Vector3<f64>> = scene_points(&mut r, 100)
                    .iter()
                    .map(|p| p * depth_scale)
                    .collect();
                let x1: Vec<_> = pts
                    .iter()
                    .map(|p| observe(&mut r, &Se3::identity(), p, sigma))
                    .collect();
                let x2: Vec<_> = pts
                    .iter()
                    .map(|p| observe(&mut r, &t21, p, sigma))
                    .collect();
                let c1: Vec<_> = pts.iter().map(|p| p / p.z).collect();
                let c2s: Vec<_> = pts
                    .iter()
                    .map(|p| {
                        let q = t21.transform_point(p);
                        q / q.z
                    })
                    .collect();
                let baseline = c2.norm();
                let e = if sigma == 0.0 {
                    essential_from_pose(&t21)
                } else {
                    let start = recover_pose(
                        &essential_8point(&zip(&x1, &x2)).unwrap(),
                        &zip(&x1, &x2),
                        &CheiralityOptions::without_parallax_check(),
                    )
                    .unwrap();
                    essential_from_pose(
                        &refine_relative_pose(&start.pose, &zip(&x1, &x2), &opts(20)).unwrap(),
                    )
                };
                let rel = recover_pose(&e, &zip(&x1, &x2), &CheiralityOptions::default()).unwrap();
                let (er, et) = pose_errors(&rel.pose, &t21);
                println!(
                    "MEASURE baseline {baseline} depth ×{depth_scale} σ {sigma}: median parallax {:.3}°, σ̂ {:.2e}, rot err {er:.2e}, t err {et:.2e}",
                    rel.median_parallax_deg, rel.residual_sigma
                );
                assert!(rel.median_parallax_deg < 0.5);
                assert!(matches!(
                    recover_pose(&e, &zip(&x1, &x2), &old_default),
                    Err(GeometryError::InsufficientParallax { .. })
                ));
                if sigma == 0.0 {
                    assert!(er < 1e-9 && et < 1e-9, "{er} {et}");
                } else {
                    // As accurate as the data allow: the 5-dof error whitened by the
                    // Cramér–Rao bound is χ²₅ (measured 2.4–6.4 on such scenes); 99.9 %
                    // quantile 20.5.
                    let chi2 = PoseCrb::new(&t21, &c1, &c2s, sigma).chi2(&rel.pose);
                    println!("MEASURE   χ²₅ against the Cramér–Rao bound {chi2:.2}");
                    assert!(chi2 < 20.5, "{chi2}");
                }
            }
        }
        // Pure rotation with 1 px of noise: the parallax is noise alone, rejected.
        let mut rejected = 0;
        for _ in 0..20 {
            let (_, x1, x2) = two_view(&mut r, 100, 0.002, 0.0);
            let e = essential_8point(&zip(&x1, &x2)).unwrap();
            match recover_pose(&e, &zip(&x1, &x2), &CheiralityOptions::default()) {
                Err(GeometryError::InsufficientParallax { .. }) => rejected += 1,
                Ok(rel) => println!(
                    "MEASURE pure rotation accepted: parallax {:.4}° σ̂ {:.2e}",
                    rel.median_parallax_deg, rel.residual_sigma
                ),
                Err(e) => panic!("{e}"),
            }
        }
        assert_eq!(rejected, 20);
    }

    #[test]
    fn decomposition_gives_four_candidates_one_in_front() {
        let mut r = rng(43);
        let (t21, x1, x2) = two_view(&mut r, 30, 0.0, 1.0);
        let cands = decompose_essential(&essential_from_pose(&t21)).unwrap();
        let counts: Vec<usize> = cands
            .iter()
            .map(|c| cheirality(c, &x1, &x2, 1000.0).0)
            .collect();
        assert_eq!(counts.iter().filter(|c| **c == 30).count(), 1, "{counts:?}");
        for c in cands.iter() {
            assert!((c.rotation_matrix().determinant() - 1.0).abs() < 1e-12);
            assert!((c.translation.norm() - 1.0).abs() < 1e-12);
            assert!(
                matrix_distance_up_to_scale(&essential_from_pose(c), &essential_from_pose(&t21))
                    < 1e-12
            );
        }
    }

    #[test]
    fn pure_rotation_and_planar_scenes_are_reported() {
        let mut r = rng(44);
        // Zero baseline, noise-free: the 8-point null space is 3-dimensional.
        let (_, x1, x2) = two_view(&mut r, 30, 0.0, 0.0);
        assert!(matches!(
            essential_8point(&zip(&x1, &x2)),
            Err(GeometryError::Degenerate(_))
        ));
        // Tiny baseline with noise: E is garbage but recover_pose reports low parallax.
        let (_, x1, x2) = two_view(&mut r, 50, 0.002, 1e-4);
        let e = essential_8point(&zip(&x1, &x2)).unwrap();
        assert!(matches!(
            recover_pose(&e, &zip(&x1, &x2), &CheiralityOptions::default()),
            Err(GeometryError::InsufficientParallax { .. })
        ));
        // Planar scene: the linear 8-point system is rank deficient too.
        let rot = random_rotation(&mut r, 0.2);
        let t21 = Se3::from_matrix_parts(rot, Vector3::new(0.5, 0.1, 0.05));
        let plane: Vec<_> = scene_points(&mut r, 20)
            .iter()
            .map(|p| Vector3::new(p.x, p.y, 5.0 + 0.2 * p.x))
            .collect();
        let y1: Vec<_> = plane.iter().map(|p| p / p.z).collect();
        let y2: Vec<_> = plane
            .iter()
            .map(|p| observe(&mut r, &t21, p, 0.0))
            .collect();
        assert!(matches!(
            essential_8point(&zip(&y1, &y2)),
            Err(GeometryError::Degenerate(_))
        ));
        assert!(matches!(
            essential_8point(&zip(&y1[..7], &y2[..7])),
            Err(GeometryError::NotEnoughData { needed: 8, got: 7 })
        ));
    }

    #[test]
    fn sampson_cost_jacobians_match_numeric_on_manifolds() {
        use factorgraph::testing::check_cost_function_jacobians;
        use factorgraph::{CostFunction, Manifold};
        let mut r = rng(46);
        let rotations = QuaternionManifold::vins();
        let sphere = SphereManifold::new(3);
        let manifolds = [
            Some(&rotations as &dyn Manifold),
            Some(&sphere as &dyn Manifold),
        ];
        for _ in 0..10 {
            let (t21, x1, x2) = two_view(&mut r, 3, 0.01, 1.0);
            let q = t21.rotation.to_storage();
            let t = t21.translation.normalize();
            for (a, b) in x1.iter().zip(&x2) {
                let functor = SampsonCost {
                    x1: to_image_plane(a),
                    x2: to_image_plane(b),
                };
                // The residual is the signed Sampson distance of the public helper.
                let mut res = [0.0];
                let cost = AutoDiffCostFunction::<_, 7>::new(functor);
                assert!(cost.evaluate(&[&q, t.as_slice()], &mut res, None));
                let d = sampson_distance(&essential_from_pose(&t21), a, b);
                assert!((res[0].abs() - d).abs() < 1e-12 * (1.0 + d), "{res:?} {d}");
                let report =
                    check_cost_function_jacobians(&cost, &manifolds, &[&q, t.as_slice()], 1e-7);
                assert!(report.ok, "{report}");
            }
        }
        // Degenerate: E = 0 (zero translation) gives a zero denominator.
        let cost = AutoDiffCostFunction::<_, 7>::new(SampsonCost {
            x1: Vector3::new(0.1, 0.2, 1.0),
            x2: Vector3::new(0.0, 0.1, 1.0),
        });
        assert!(!cost.evaluate(&[&[0.0, 0.0, 0.0, 1.0], &[0.0; 3]], &mut [0.0], None));
        let (_, x1, x2) = two_view(&mut r, 10, 0.0, 1.0);
        assert!(matches!(
            refine_relative_pose(&Se3::identity(), &zip(&x1, &x2), &opts(5)),
            Err(GeometryError::InvalidInput(_))
        ));
    }
}
