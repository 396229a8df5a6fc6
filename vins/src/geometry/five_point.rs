//! Five-point relative pose (Stewénius, Engels & Nistér 2006, Gröbner-basis / action-matrix
//! formulation) and its RANSAC estimator.
//!
//! # Method
//!
//! 1. Each correspondence gives `vec(x2 x1ᵀ)ᵀ vec(E) = 0`; for `n ≥ 5` the (least-squares)
//!    4-dimensional null space `X, Y, Z, W` of the `n×9` system gives
//!    `E = x X + y Y + z Z + W`.
//! 2. The ten cubic constraints `det E = 0` and `2 E Eᵀ E − tr(E Eᵀ) E = 0` are expanded in
//!    the 20 monomials of degree ≤ 3 in `(x, y, z)` (10×20 matrix `C`).
//! 3. Gauss–Jordan elimination of the 10 cubic monomials: `C_cubic⁻¹ C` expresses every
//!    cubic monomial through the basis `b = (x², xy, xz, y², yz, z², x, y, z, 1)` of the
//!    quotient ring.
//! 4. The action matrix `A` of multiplication by `x` on `b` (`x b = A b`) has the solution
//!    monomial vectors `b(xₖ, yₖ, zₖ)` as eigenvectors with eigenvalues `xₖ`: real
//!    eigenvalues (nalgebra real Schur form) give up to 10 real solutions; each eigenvector
//!    (null vector of `A − λI`) gives `(x, y, z) = (b₆, b₇, b₈)/b₉`, polished by a few
//!    Gauss–Newton steps on the ten constraint polynomials.
//!
//! Conventions as in [`super::essential`]: `x2ᵀ E x1 = 0`, `E = [t]ₓ R` for `T_21 = (R, t)`.
//!
//! Pure rotation (zero baseline) makes the solution set a continuum; it is detected up front
//! (all correspondences explained by a rotation alone, within 1e-9 rad) and reported as
//! [`GeometryError::Degenerate`]; with noise, use [`super::essential::recover_pose`]'s
//! parallax check. Planar scenes are *not* degenerate for the five-point solver.

use super::error::{GeometryError, Result};
use super::essential::{
    check_pairs, epipolar_matrix, essential_8point, essential_from_pose, mat_from_row_major,
    recover_pose, refine_relative_pose_robust, sampson_distance, split, BearingPair,
    CheiralityOptions, RobustRefitOptions,
};
use super::linalg::{right_singular, svd3};
use super::ransac::{RansacModel, ResidualUnits};
use factorgraph::lie::Se3;
use nalgebra::{DMatrix, Matrix3, SMatrix, Schur, Vector3};

/// Number of monomials of degree ≤ 3 in three variables.
const NMON: usize = 20;

/// Exponents `(a, b, c)` of `xᵃ yᵇ zᶜ`: 10 cubics, then the quotient basis
/// `x², xy, xz, y², yz, z², x, y, z, 1`.
const EXPS: [(u8, u8, u8); NMON] = [
    (3, 0, 0),
    (2, 1, 0),
    (2, 0, 1),
    (1, 2, 0),
    (1, 1, 1),
    (1, 0, 2),
    (0, 3, 0),
    (0, 2, 1),
    (0, 1, 2),
    (0, 0, 3),
    (2, 0, 0),
    (1, 1, 0),
    (1, 0, 1),
    (0, 2, 0),
    (0, 1, 1),
    (0, 0, 2),
    (1, 0, 0),
    (0, 1, 0),
    (0, 0, 1),
    (0, 0, 0),
];

fn mono_index(a: u8, b: u8, c: u8) -> Option<usize> {
    EXPS.iter().position(|e| *e == (a, b, c))
}

/// Polynomial of degree ≤ 3 in `(x, y, z)` with coefficients in [`EXPS`] order.
#[derive(Clone, Copy)]
struct Poly([f64; NMON]);

impl Poly {
    fn zero() -> Self {
        Poly([0.0; NMON])
    }
    /// `x·cx + y·cy + z·cz + c1`.
    fn linear(cx: f64, cy: f64, cz: f64, c1: f64) -> Self {
        let mut p = Self::zero();
        p.0[16] = cx;
        p.0[17] = cy;
        p.0[18] = cz;
        p.0[19] = c1;
        p
    }
    fn add(&self, o: &Poly) -> Poly {
        let mut r = *self;
        for (a, b) in r.0.iter_mut().zip(o.0.iter()) {
            *a += b;
        }
        r
    }
    fn scale(&self, s: f64) -> Poly {
        let mut r = *self;
        r.0.iter_mut().for_each(|a| *a *= s);
        r
    }
    /// Product; terms of total degree > 3 cannot occur in this solver (entries of `E` are
    /// affine, products are formed up to degree 3) and are dropped.
    fn mul(&self, o: &Poly) -> Poly {
        let mut r = Poly::zero();
        for (i, a) in self.0.iter().enumerate() {
            if *a == 0.0 {
                continue;
            }
            for (j, b) in o.0.iter().enumerate() {
                if *b == 0.0 {
                    continue;
                }
                let (e1, e2) = (EXPS[i], EXPS[j]);
                if let Some(k) = mono_index(e1.0 + e2.0, e1.1 + e2.1, e1.2 + e2.2) {
                    r.0[k] += a * b;
                }
            }
        }
        r
    }
}

impl Poly {
    /// Value and gradient at `(x, y, z)`.
    fn eval_grad(&self, v: &Vector3<f64>) -> (f64, Vector3<f64>) {
        let pw = |b: f64, e: u8| if e == 0 { 1.0 } else { b.powi(e as i32) };
        let mut val = 0.0;
        let mut grad = Vector3::zeros();
        for (c, e) in self.0.iter().zip(EXPS.iter()) {
            if *c == 0.0 {
                continue;
            }
            let (px, py, pz) = (pw(v.x, e.0), pw(v.y, e.1), pw(v.z, e.2));
            val += c * px * py * pz;
            if e.0 > 0 {
                grad.x += c * f64::from(e.0) * pw(v.x, e.0 - 1) * py * pz;
            }
            if e.1 > 0 {
                grad.y += c * px * f64::from(e.1) * pw(v.y, e.1 - 1) * pz;
            }
            if e.2 > 0 {
                grad.z += c * px * py * f64::from(e.2) * pw(v.z, e.2 - 1);
            }
        }
        (val, grad)
    }
}

/// Gauss–Newton polishing of a root `(x, y, z)` of the ten constraint polynomials; a step
/// is kept only if it lowers the residual norm.
fn polish_root(rows: &[Poly], v: &mut Vector3<f64>) {
    let residual = |v: &Vector3<f64>| rows.iter().map(|p| p.eval_grad(v).0.powi(2)).sum::<f64>();
    let mut cost = residual(v);
    for _ in 0..3 {
        let mut h = Matrix3::zeros();
        let mut g = Vector3::zeros();
        for p in rows {
            let (r, j) = p.eval_grad(v);
            h += j * j.transpose();
            g += j * r;
        }
        let Some(chol) = h.cholesky() else { return };
        let next = *v - chol.solve(&g);
        let c = residual(&next);
        if c.is_nan() || c >= cost || !next.iter().all(|x| x.is_finite()) {
            return;
        }
        *v = next;
        cost = c;
    }
}

type PolyMat = [[Poly; 3]; 3];

fn pm_mul(a: &PolyMat, b: &PolyMat) -> PolyMat {
    let mut r = [[Poly::zero(); 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            let mut acc = Poly::zero();
            for k in 0..3 {
                acc = acc.add(&a[i][k].mul(&b[k][j]));
            }
            r[i][j] = acc;
        }
    }
    r
}

fn pm_transpose(a: &PolyMat) -> PolyMat {
    let mut r = *a;
    for i in 0..3 {
        for j in 0..3 {
            r[i][j] = a[j][i];
        }
    }
    r
}

/// Largest angle (rad) by which the best pure rotation `x2 ≈ R x1` (Wahba / Kabsch on unit
/// bearings) misses the correspondences.
pub(crate) fn pure_rotation_residual(x1: &[Vector3<f64>], x2: &[Vector3<f64>]) -> Result<f64> {
    let mut m = Matrix3::zeros();
    for (p, q) in x1.iter().zip(x2) {
        m += q.normalize() * p.normalize().transpose();
    }
    let (u, _s, v) = svd3(&m)?;
    let mut d = Matrix3::identity();
    if (u * v.transpose()).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let r = u * d * v.transpose();
    Ok(x1
        .iter()
        .zip(x2)
        .map(|(p, q)| {
            let (a, b) = (r * p.normalize(), q.normalize());
            a.cross(&b).norm().atan2(a.dot(&b))
        })
        .fold(0.0, f64::max))
}

/// Five-point essential matrix solver for `n ≥ 5` correspondences (exactly 5 for the
/// minimal problem; more give the least-squares null space). Returns all real solutions
/// (up to 10) with unit Frobenius norm; the list may be empty.
///
/// Errors: fewer than 5 pairs, invalid input, pure rotation ([`GeometryError::Degenerate`]),
/// a rank-deficient constraint system or elimination template
/// ([`GeometryError::Degenerate`] / [`GeometryError::Numerical`]).
pub fn essential_five_point(correspondences: &[BearingPair]) -> Result<Vec<Matrix3<f64>>> {
    let (x1, x2) = split(correspondences);
    let (x1, x2) = (x1.as_slice(), x2.as_slice());
    check_pairs(x1, x2, 5)?;
    if pure_rotation_residual(x1, x2)? < 1e-9 {
        return Err(GeometryError::Degenerate(
            "pure rotation: correspondences explained by a rotation alone (zero baseline)",
        ));
    }
    let a = epipolar_matrix(x1, x2);
    let (v, s) = right_singular(&a)?;
    if s[4] <= 1e-10 * s[0] {
        return Err(GeometryError::Degenerate(
            "epipolar constraints of rank < 5",
        ));
    }
    let basis: Vec<Matrix3<f64>> = (5..9)
        .map(|k| {
            let col: Vec<f64> = v.column(k).iter().copied().collect();
            mat_from_row_major(&col)
        })
        .collect();
    let (bx, by, bz, bw) = (basis[0], basis[1], basis[2], basis[3]);
    let mut e: PolyMat = [[Poly::zero(); 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            e[i][j] = Poly::linear(bx[(i, j)], by[(i, j)], bz[(i, j)], bw[(i, j)]);
        }
    }
    // Constraint rows.
    let mut rows: Vec<Poly> = Vec::with_capacity(10);
    let det = e[0][0]
        .mul(
            &e[1][1]
                .mul(&e[2][2])
                .add(&e[1][2].mul(&e[2][1]).scale(-1.0)),
        )
        .add(
            &e[0][1].mul(
                &e[1][2]
                    .mul(&e[2][0])
                    .add(&e[1][0].mul(&e[2][2]).scale(-1.0)),
            ),
        )
        .add(
            &e[0][2].mul(
                &e[1][0]
                    .mul(&e[2][1])
                    .add(&e[1][1].mul(&e[2][0]).scale(-1.0)),
            ),
        );
    rows.push(det);
    let eet = pm_mul(&e, &pm_transpose(&e));
    let eete = pm_mul(&eet, &e);
    let trace = eet[0][0].add(&eet[1][1]).add(&eet[2][2]);
    for i in 0..3 {
        for j in 0..3 {
            rows.push(eete[i][j].scale(2.0).add(&trace.mul(&e[i][j]).scale(-1.0)));
        }
    }
    let mut c_cubic = SMatrix::<f64, 10, 10>::zeros();
    let mut c_rest = SMatrix::<f64, 10, 10>::zeros();
    for (r, p) in rows.iter().enumerate() {
        for k in 0..10 {
            c_cubic[(r, k)] = p.0[k];
            c_rest[(r, k)] = p.0[10 + k];
        }
    }
    if !c_cubic.iter().chain(c_rest.iter()).all(|x| x.is_finite()) {
        return Err(GeometryError::Numerical(
            "non-finite constraint coefficients",
        ));
    }
    let lu = c_cubic.full_piv_lu();
    // cubic_k = −Σ_j G[k, j] b_j
    let g = lu.solve(&c_rest).ok_or(GeometryError::Degenerate(
        "singular five-point elimination template",
    ))?;
    if !g.iter().all(|x| x.is_finite()) {
        return Err(GeometryError::Numerical(
            "singular five-point elimination template",
        ));
    }
    // Action matrix of multiplication by x on b = (x², xy, xz, y², yz, z², x, y, z, 1).
    let mut act = SMatrix::<f64, 10, 10>::zeros();
    for (k, e) in EXPS[10..].iter().enumerate() {
        let idx =
            mono_index(e.0 + 1, e.1, e.2).ok_or(GeometryError::Numerical("monomial table"))?;
        if idx < 10 {
            for j in 0..10 {
                act[(k, j)] = -g[(idx, j)];
            }
        } else {
            act[(k, idx - 10)] = 1.0;
        }
    }
    let schur = Schur::try_new(act, f64::EPSILON, 10_000).ok_or(GeometryError::Numerical(
        "Schur decomposition did not converge",
    ))?;
    let eigs = schur.complex_eigenvalues();
    let mut out: Vec<Matrix3<f64>> = Vec::new();
    for lam in eigs.iter() {
        if lam.im.abs() > 1e-8 * (1.0 + lam.re.abs()) {
            continue;
        }
        let shifted = DMatrix::from_fn(10, 10, |i, j| {
            act[(i, j)] - if i == j { lam.re } else { 0.0 }
        });
        let (vecs, _) = right_singular(&shifted)?;
        let b = vecs.column(9);
        if b[9].abs() <= 1e-12 * b.norm() {
            continue; // solution at infinity
        }
        let mut xyz = Vector3::new(b[6] / b[9], b[7] / b[9], b[8] / b[9]);
        polish_root(&rows, &mut xyz);
        let em = bx * xyz.x + by * xyz.y + bz * xyz.z + bw;
        let n = em.norm();
        if !(n.is_finite() && n > 0.0) {
            continue;
        }
        let em = em / n;
        if out
            .iter()
            .all(|o| (o - em).norm() > 1e-9 && (o + em).norm() > 1e-9)
        {
            out.push(em);
        }
    }
    Ok(out)
}

/// Model of [`EssentialEstimator`]: the essential matrix and, once refit on the inliers, the
/// relative pose it was computed from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EssentialModel {
    /// `E` with unit Frobenius norm (`x2ᵀ E x1 = 0`).
    pub essential: Matrix3<f64>,
    /// `T_21` (`|t| = 1`, `E = [t]ₓ R`) selected by cheirality and refined robustly on the
    /// inliers ([`refine_relative_pose_robust`]) or, when no refit was kept
    /// (`RansacOptions::refit == false`, or every refit lost inliers), the cheirality choice
    /// among the decompositions of `E` on the final inliers. `None` only for a hypothesis
    /// inside RANSAC or when no decomposition puts an inlier in front of both cameras.
    pub pose: Option<Se3>,
}

impl EssentialModel {
    /// The model of a relative pose `T_21`: `E = [t]ₓ R / |[t]ₓ R|`, with the pose kept.
    pub fn from_pose(t_21: &Se3) -> Self {
        let e = essential_from_pose(t_21);
        Self {
            essential: e / e.norm(),
            pose: Some(*t_21),
        }
    }
}

/// RANSAC estimator for the essential matrix with the five-point minimal solver.
///
/// Datum: a correspondence `(x1, x2)` of bearings / normalised coordinates; model:
/// [`EssentialModel`]; residual: [`sampson_distance`] (normalised image units: give the
/// threshold as `RansacOptions::pixels(px, f)`); refit: the pose selected by cheirality
/// ([`recover_pose`], no parallax requirement) — or the pose of the previous refit — refined
/// on the Sampson error of all inliers by [`refine_relative_pose_robust`] (Tukey's biweight
/// with a scale re-estimated from the residuals, so that outliers inside the RANSAC threshold
/// do not bias a noise-free answer); falls back to the normalised 8-point solution. RANSAC
/// keeps the refit only if it has at least as many inliers. The refit pose is returned in
/// [`EssentialModel::pose`]: no second [`recover_pose`] is needed for it.
#[derive(Debug, Clone, Copy, Default)]
pub struct EssentialEstimator;

impl RansacModel for EssentialEstimator {
    type Model = EssentialModel;
    type Datum = (Vector3<f64>, Vector3<f64>);

    fn sample_size(&self) -> usize {
        5
    }

    fn fit(&self, sample: &[Self::Datum]) -> Vec<Self::Model> {
        essential_five_point(sample)
            .unwrap_or_default()
            .into_iter()
            .map(|essential| EssentialModel {
                essential,
                pose: None,
            })
            .collect()
    }

    fn residual(&self, model: &Self::Model, datum: &Self::Datum) -> f64 {
        sampson_distance(&model.essential, &datum.0, &datum.1)
    }

    fn residual_units(&self) -> ResidualUnits {
        ResidualUnits::NormalizedImagePlane
    }

    fn refit(&self, inliers: &[Self::Datum], model: &Self::Model) -> Option<Self::Model> {
        let refit_from = |e: &Matrix3<f64>, pose: Option<Se3>| -> Result<EssentialModel> {
            let start = match pose {
                Some(pose) => pose,
                None => {
                    recover_pose(e, inliers, &CheiralityOptions::without_parallax_check())?.pose
                }
            };
            let pose =
                refine_relative_pose_robust(&start, inliers, &RobustRefitOptions::default())?;
            Ok(EssentialModel::from_pose(&pose))
        };
        refit_from(&model.essential, model.pose)
            .or_else(|_| refit_from(&essential_8point(inliers)?, None))
            .ok()
    }

    /// A hypothesis that no refit replaced gets the pose of its `E` selected by cheirality
    /// on the final inliers ([`recover_pose`], no parallax requirement); `E` is unchanged.
    fn finalize(&self, inliers: &[Self::Datum], model: Self::Model) -> Self::Model {
        if model.pose.is_some() {
            return model;
        }
        let pose = recover_pose(
            &model.essential,
            inliers,
            &CheiralityOptions::without_parallax_check(),
        )
        .ok()
        .map(|rel| rel.pose);
        EssentialModel { pose, ..model }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::super::essential::matrix_distance_up_to_scale;
    use super::super::essential::tests::{pose_errors, two_view, two_view_with_truth, PoseCrb};
    use super::super::test_util::{observe, random_rotation, rng, scene_points, zip};
    use super::*;

    #[test]
    fn five_point_true_solution_among_candidates_noise_free() {
        let mut r = rng(51);
        let mut worst: f64 = 0.0;
        for _ in 0..50 {
            let (t21, x1, x2) = two_view(&mut r, 5, 0.0, 1.0);
            let sols = essential_five_point(&zip(&x1, &x2)).unwrap();
            assert!(!sols.is_empty() && sols.len() <= 10);
            let truth = essential_from_pose(&t21);
            let best = sols
                .iter()
                .map(|e| matrix_distance_up_to_scale(e, &truth))
                .fold(f64::INFINITY, f64::min);
            worst = worst.max(best);
            for e in &sols {
                // Every returned solution satisfies the five epipolar constraints.
                for (a, b) in x1.iter().zip(&x2) {
                    assert!((b.normalize().transpose() * e * a.normalize())[0].abs() < 1e-9);
                }
            }
        }
        println!("MEASURE 5pt worst {worst:e}");
        assert!(worst < 1e-9, "worst {worst}");
    }

    #[test]
    fn five_point_planar_scene_and_overdetermined() {
        let mut r = rng(52);
        let rot = random_rotation(&mut r, 0.2);
        let t21 = Se3::from_matrix_parts(rot, Vector3::new(0.5, 0.1, 0.05));
        let plane: Vec<_> = scene_points(&mut r, 5)
            .iter()
            .map(|p| Vector3::new(p.x, p.y, 5.0 + 0.2 * p.x))
            .collect();
        let y1: Vec<_> = plane.iter().map(|p| p / p.z).collect();
        let y2: Vec<_> = plane
            .iter()
            .map(|p| observe(&mut r, &t21, p, 0.0))
            .collect();
        let sols = essential_five_point(&zip(&y1, &y2)).unwrap();
        let truth = essential_from_pose(&t21);
        let best = sols
            .iter()
            .map(|e| matrix_distance_up_to_scale(e, &truth))
            .fold(f64::INFINITY, f64::min);
        assert!(best < 1e-9, "planar {best}");
        // n = 12 noise-free: least-squares null space, still exact.
        let (t21, x1, x2) = two_view(&mut r, 12, 0.0, 1.0);
        let sols = essential_five_point(&zip(&x1, &x2)).unwrap();
        let best = sols
            .iter()
            .map(|e| matrix_distance_up_to_scale(e, &essential_from_pose(&t21)))
            .fold(f64::INFINITY, f64::min);
        assert!(best < 1e-9, "overdetermined {best}");
    }

    #[test]
    fn five_point_error_against_the_cramer_rao_bound() {
        use super::super::test_util::Z_999;
        use factorgraph::stats::chi2_quantile;
        let mut medians = Vec::new();
        for sigma in [1e-5, 0.002, 0.004] {
            let mut r = rng(53);
            let (mut chi2, mut chi2_own, mut k, mut errs) = (0.0, 0.0, 0, Vec::new());
            let mut below_median = 0;
            for _ in 0..200 {
                let (t21, x1, x2, c1, c2) = two_view_with_truth(&mut r, 50, sigma, 1.0);
                let Ok(sols) = essential_five_point(&zip(&x1, &x2)) else {
                    continue;
                };
                // The candidate closest to the truth among those passing cheirality.
                // Without a parallax requirement: the test is about the solver's candidates,
                // not about rejecting poor ones.
                let best = sols
                    .iter()
                    .filter_map(|e| {
                        recover_pose(
                            e,
                            &zip(&x1, &x2),
                            &CheiralityOptions::without_parallax_check(),
                        )
                        .ok()
                    })
                    .min_by(|a, b| {
                        pose_errors(&a.pose, &t21)
                            .0
                            .total_cmp(&pose_errors(&b.pose, &t21).0)
                    });
                if let Some(best) = best {
                    let crb = PoseCrb::new(&t21, &c1, &c2, sigma);
                    chi2 += crb.rotation_chi2(&best.pose);
                    let own = crb.five_point_covariance(&c1, &c2, sigma);
                    let c = crb.chi2_against(&best.pose, &own);
                    chi2_own += c;
                    below_median += usize::from(c < 4.3515);
                    k += 1;
                    errs.push(pose_errors(&best.pose, &t21).0);
                }
            }
            errs.sort_by(f64::total_cmp);
            medians.push(errs[errs.len() / 2]);
            println!(
                "MEASURE 5pt (n=50) σ={sigma}: {k} of 200 solved, rotation χ²/k against the Cramér–Rao bound {:.4}, full χ²/k against its own first-order covariance {:.4}, median rot err {:.3e} rad, {below_median} below the χ²₅ median",
                chi2 / (3 * k) as f64,
                chi2_own / (5 * k) as f64,
                medians.last().unwrap()
            );
            assert!(k >= 190, "only {k} of 200 scenes solved");
            // Rotation error whitened by its Cramér–Rao bound (the 3×3 marginal of the
            // Sampson-residual information): no estimator that is unbiased to first order
            // goes below the χ²₃ₖ lower quantile; the 5-point solver on n = 50 points takes
            // the least-squares 4-D null space of the algebraic system, a consistent but
            // inefficient estimate, far above it.
            let lo3 = chi2_quantile(3 * k, 0.001);
            assert!(
                chi2 > lo3,
                "5-point χ² {chi2} below the Cramér–Rao bound {lo3}"
            );
            // Against its own first-order covariance (derived from the algorithm's
            // definition in `PoseCrb::five_point_covariance`, not from running it), in the
            // first-order regime (σ = 1e-5, 0.005 px at f = 500, as the minimal test): the
            // full 5-dof errors sum to χ² with 5k dof (two-sided 99.8 % window), and the number
            // of scenes below the χ²₅ median is Binomial(k, ½) (±3.09 σ). Measured: χ²/k 1.058,
            // 104 of 200 below (1.005 and 106 at σ = 1e-6). At 1–2 px the solver leaves the
            // linear regime (77 and 65 of 200 below the median; a few scenes whose root
            // changes branch dominate the sum), so there only the Cramér–Rao bound holds.
            if sigma < 1e-4 {
                let (lo, hi) = (chi2_quantile(5 * k, 0.001), chi2_quantile(5 * k, 0.999));
                assert!(
                    chi2_own > lo && chi2_own < hi,
                    "5-point χ² against its first-order covariance {chi2_own} not in [{lo}, {hi}] (k = {k})"
                );
                let half = k as f64 / 2.0;
                let spread = Z_999 * (k as f64).sqrt() / 2.0;
                assert!(
                    (below_median as f64 - half).abs() < spread,
                    "{below_median} of {k} scenes below the χ²₅ median"
                );
            }
        }
        // Linear in the noise: the same draws scaled by 2 double the median error (to first
        // order; the median of 190+ draws moves by a few per cent at most).
        let ratio = medians[2] / medians[1];
        assert!((ratio - 2.0).abs() < 0.1, "{medians:?} {ratio}");
    }

    #[test]
    fn five_point_minimal_error_matches_its_first_order_covariance() {
        use factorgraph::stats::chi2_quantile;
        // Five correspondences: an exact minimal solver returns the root that satisfies the
        // five noisy constraints; to first order its error has the covariance
        // `PoseCrb::minimal_covariance` derives from the constraints alone. Small noise
        // (σ = 1e-5, 0.005 px at f = 500) keeps even poorly conditioned draws linear; the
        // whitened errors then sum to χ² with 5 dof per scene: two-sided 99.8 % window.
        let sigma = 1e-5;
        let mut r = rng(55);
        let (mut chi2, mut k, mut skipped) = (0.0, 0, 0);
        for _ in 0..200 {
            let (t21, x1, x2, c1, c2) = two_view_with_truth(&mut r, 5, sigma, 1.0);
            let crb = PoseCrb::new(&t21, &c1, &c2, sigma);
            let cov = crb.minimal_covariance(&c1, &c2, sigma);
            // Near-degenerate draws (the minimal problem's Jacobian close to singular) leave
            // the linear regime even at this noise: skip them by conditioning, a property of
            // the scene and not of the solver.
            let svals = cov.singular_values();
            if svals.max() > 1e6 * sigma * sigma {
                skipped += 1;
                continue;
            }
            let sols = essential_five_point(&zip(&x1, &x2)).unwrap();
            let best = sols
                .iter()
                .flat_map(|e| super::super::essential::decompose_essential(e).unwrap())
                .min_by(|a, b| {
                    crb.chi2_against(a, &cov)
                        .total_cmp(&crb.chi2_against(b, &cov))
                })
                .unwrap();
            chi2 += crb.chi2_against(&best, &cov);
            k += 5;
        }
        println!(
            "MEASURE 5pt minimal σ={sigma}: {} scenes ({skipped} ill-conditioned skipped), χ²/k {:.4}",
            k / 5,
            chi2 / k as f64
        );
        assert!(k >= 5 * 150, "only {} usable scenes", k / 5);
        let (lo, hi) = (chi2_quantile(k, 0.001), chi2_quantile(k, 0.999));
        assert!(
            chi2 > lo && chi2 < hi,
            "minimal 5-point χ² {chi2} not in [{lo}, {hi}]"
        );
    }

    /// Noise-free inliers plus wrong matches whose Sampson distance to the true geometry is
    /// 0.6–0.95 of the RANSAC threshold, all on the same side of their epipolar lines: they are
    /// RANSAC inliers of the true model, so a least-squares refit over the inlier set is pulled
    /// towards them. Returns `(T_21, data, in-band outlier flags)`.
    fn scene_with_in_band_outliers(
        r: &mut rand_chacha::ChaCha8Rng,
        n_in: usize,
        n_out: usize,
        tau: f64,
    ) -> (Se3, Vec<BearingPair>, Vec<bool>) {
        use rand::Rng;
        let (t21, x1, x2) = two_view(r, n_in + n_out, 0.0, 1.0);
        let e = essential_from_pose(&t21);
        let mut data = Vec::new();
        let mut outlier = Vec::new();
        for (i, (a, b)) in x1.iter().zip(&x2).enumerate() {
            if i < n_out {
                // Move x2 along the normal of its epipolar line l = E x1 to a Sampson
                // distance f·τ (the distance is linear in the move to first order: one
                // secant step, then checked).
                let l = e * a;
                let nrm = Vector3::new(l.x, l.y, 0.0).normalize();
                let want = r.random_range(0.6..0.95) * tau;
                let s1 = sampson_distance(&e, a, &(b + nrm * tau));
                let moved = b + nrm * (tau * want / s1);
                let d = sampson_distance(&e, a, &moved);
                assert!(d < tau && d > 0.5 * tau, "{d} {tau}");
                data.push((*a, moved));
                outlier.push(true);
            } else {
                data.push((*a, *b));
                outlier.push(false);
            }
        }
        (t21, data, outlier)
    }

    #[test]
    fn ransac_refit_is_exact_despite_in_band_outliers() {
        use super::super::essential::{refine_relative_pose, RelativePoseOptions};
        use super::super::ransac::{ransac, RansacOptions};
        let mut r = rng(56);
        let (focal, px) = (460.0, 2.0);
        let tau = px / focal;
        let mut worst_robust: f64 = 0.0;
        let mut best_plain = f64::INFINITY;
        for _ in 0..5 {
            let (t21, data, outlier) = scene_with_in_band_outliers(&mut r, 40, 10, tau);
            let res = ransac(
                &EssentialEstimator,
                &data,
                &RansacOptions {
                    seed: 3,
                    ..RansacOptions::pixels(px, focal)
                },
            )
            .unwrap();
            // Every datum is an inlier of the true model, the in-band outliers included.
            assert_eq!(res.num_inliers, data.len());
            let pose = res.model.pose.expect("the refit returns its pose");
            let (er, et) = pose_errors(&pose, &t21);
            worst_robust = worst_robust.max(er.max(et));
            // The essential matrix is the one of the returned pose.
            let e = essential_from_pose(&pose);
            assert!((res.model.essential - e / e.norm()).norm() < 1e-12);
            // A plain least-squares fit over the same inliers, started at the truth, is biased.
            let (x1, x2): (Vec<_>, Vec<_>) = data.iter().copied().unzip();
            let plain = refine_relative_pose(&t21, &zip(&x1, &x2), &RelativePoseOptions::default())
                .unwrap();
            let (pr, pt) = pose_errors(&plain, &t21);
            best_plain = best_plain.min(pr.max(pt));
            assert_eq!(outlier.iter().filter(|o| **o).count(), 10);
        }
        println!(
            "MEASURE in-band outliers: robust refit worst pose error {worst_robust:e}, plain least squares best {best_plain:e}"
        );
        assert!(worst_robust < 1e-8, "{worst_robust}");
        assert!(best_plain > 1e-5, "{best_plain}");
    }

    #[test]
    fn five_point_reports_pure_rotation_and_too_few_points() {
        let mut r = rng(54);
        let (_, x1, x2) = two_view(&mut r, 5, 0.0, 0.0);
        assert!(matches!(
            essential_five_point(&zip(&x1, &x2)),
            Err(GeometryError::Degenerate(_))
        ));
        assert!(matches!(
            essential_five_point(&zip(&x1[..4], &x2[..4])),
            Err(GeometryError::NotEnoughData { needed: 5, got: 4 })
        ));
    }
}
