//! Homographies between two views of a plane: normalised DLT, RANSAC estimator, refinement on
//! the project's solver and decomposition into rotation, translation and plane normal.
//!
//! # Convention
//!
//! `x2 ~ H x1` for homogeneous points `(x, y, 1)` (pixels or normalised image coordinates; the
//! residuals are in the units of the input). For calibrated views of a plane `nᵀ X1 = d`
//! (`n` the unit normal in camera 1, `d > 0` its distance) and `X2 = R_21 X1 + t_21`:
//!
//! ```text
//! H = R_21 + (t_21 / d) nᵀ          (normalised coordinates, up to scale)
//! ```
//!
//! # Methods
//!
//! * [`homography_dlt`]: Hartley's normalised DLT (each point set translated to its centroid
//!   and scaled to mean distance √2, `A h = 0` solved by SVD, `H = T2⁻¹ Ĥ T1`).
//! * [`HomographyEstimator`]: 4-point samples in [`ransac`](super::ransac()), residual the
//!   transfer error `|π(H x1) − x2|`, refit = DLT on the inliers refined with a Huber loss.
//! * [`refine_homography`]: minimises `½ Σ ρ(|π(H x1) − x2|²)` over `H` on the unit sphere of
//!   ℝ⁹ ([`SphereManifold`], so no entry is fixed to 1) with [`solvers::solve`].
//! * [`decompose_homography`]: Faugeras' SVD decomposition (as ORB-SLAM's `ReconstructH`),
//!   up to 8 `(R, t/d, n)`; [`select_homography_decomposition`] keeps the one that puts the
//!   most points in front of both cameras.

use super::correspondences::{split, PointPair};
use super::error::{GeometryError, Result};
use super::essential::hartley_normalization;
use super::least_squares::{self, Tolerances};
use super::ransac::RansacModel;
use factorgraph::lie::Se3;
use factorgraph::loss::HuberLoss;
use factorgraph::manifold::SphereManifold;
use factorgraph::{AutoDiffCostFunction, CostFunctor, LossFunction, Problem, Scalar};
use nalgebra::{DMatrix, Matrix3, Rotation3, UnitQuaternion, Vector2, Vector3};
use std::sync::Arc;

fn check_pairs(x1: &[Vector2<f64>], x2: &[Vector2<f64>], needed: usize) -> Result<()> {
    if x1.len() < needed {
        return Err(GeometryError::NotEnoughData {
            needed,
            got: x1.len(),
        });
    }
    if !x1
        .iter()
        .chain(x2)
        .all(|p| p.x.is_finite() && p.y.is_finite())
    {
        return Err(GeometryError::InvalidInput("non-finite point"));
    }
    Ok(())
}

/// Scales `H` to unit Frobenius norm with `h33 ≥ 0` (or the largest entry positive).
fn normalize_h(h: Matrix3<f64>) -> Result<Matrix3<f64>> {
    let n = h.norm();
    if !(n > 0.0 && n.is_finite()) {
        return Err(GeometryError::Numerical("zero homography"));
    }
    let s = if h[(2, 2)] < 0.0 { -1.0 } else { 1.0 };
    Ok(h * (s / n))
}

/// Normalised DLT homography `x2 ~ H x1` from `n ≥ 4` correspondences [`PointPair`]
/// `(x1, x2)`, scaled to unit Frobenius norm with `h33 ≥ 0`.
///
/// Errors: fewer than 4 pairs, non-finite input; coincident points or a
/// configuration whose null space is not one-dimensional (three of four points collinear)
/// is [`GeometryError::Degenerate`].
pub fn homography_dlt(pairs: &[PointPair]) -> Result<Matrix3<f64>> {
    let (x1, x2) = split(pairs);
    let (x1, x2) = (x1.as_slice(), x2.as_slice());
    check_pairs(x1, x2, 4)?;
    let t1 = hartley_normalization(x1)?;
    let t2 = hartley_normalization(x2)?;
    let n = x1.len();
    let rows = (2 * n).max(9);
    let mut a = DMatrix::<f64>::zeros(rows, 9);
    for (i, (p, q)) in x1.iter().zip(x2).enumerate() {
        let p = t1 * Vector3::new(p.x, p.y, 1.0);
        let q = t2 * Vector3::new(q.x, q.y, 1.0);
        let (u, v) = (q.x / q.z, q.y / q.z);
        for c in 0..3 {
            a[(2 * i, 3 + c)] = -p[c];
            a[(2 * i, 6 + c)] = v * p[c];
            a[(2 * i + 1, c)] = p[c];
            a[(2 * i + 1, 6 + c)] = -u * p[c];
        }
    }
    let svd = a.svd(false, true);
    let vt = svd
        .v_t
        .ok_or(GeometryError::Numerical("SVD of the DLT system"))?;
    let s = &svd.singular_values;
    let mut order: Vec<usize> = (0..9).collect();
    order.sort_by(|&i, &j| s[i].total_cmp(&s[j]));
    let (smallest, second) = (s[order[0]], s[order[1]]);
    if !(second > 1e-10 * s[order[8]]) || second <= smallest {
        return Err(GeometryError::Degenerate(
            "homography not determined (collinear points)",
        ));
    }
    let h = vt.row(order[0]);
    let hn = Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8]);
    let t2_inv = t2
        .try_inverse()
        .ok_or(GeometryError::Numerical("normalisation inverse"))?;
    let hm = t2_inv * hn * t1;
    if hm.determinant().abs() < 1e-12 * hm.norm().powi(3) {
        return Err(GeometryError::Degenerate("singular homography"));
    }
    normalize_h(hm)
}

/// Transfer error `|π(H x1) − x2|` (`+∞` if `H x1` is at infinity).
pub fn homography_transfer_error(h: &Matrix3<f64>, x1: &Vector2<f64>, x2: &Vector2<f64>) -> f64 {
    let p = h * Vector3::new(x1.x, x1.y, 1.0);
    if !(p.z.abs() > 1e-300) {
        return f64::INFINITY;
    }
    let e = Vector2::new(p.x / p.z - x2.x, p.y / p.z - x2.y).norm();
    if e.is_finite() {
        e
    } else {
        f64::INFINITY
    }
}

/// The transfer residual `π(H x1) − x2` over a 9-vector `H` (row-major, any scale).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HomographyTransferCost {
    /// Point in image 1.
    pub x1: Vector2<f64>,
    /// Point in image 2.
    pub x2: Vector2<f64>,
}

impl CostFunctor for HomographyTransferCost {
    const NUM_RESIDUALS: usize = 2;
    const PARAMETER_SIZES: &'static [usize] = &[9];

    fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
        let h = p[0];
        let (x, y) = (self.x1.x, self.x1.y);
        let w = h[6] * x + h[7] * y + h[8];
        if !(w.value().abs() > 1e-300) {
            return false;
        }
        r[0] = (h[0] * x + h[1] * y + h[2]) / w - self.x2.x;
        r[1] = (h[3] * x + h[4] * y + h[5]) / w - self.x2.y;
        true
    }
}

/// Result of [`refine_homography`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HomographyRefinement {
    /// Refined `H` (unit Frobenius norm, `h33 ≥ 0`).
    pub homography: Matrix3<f64>,
    /// RMS transfer error before refinement.
    pub initial_rms: f64,
    /// RMS transfer error after refinement.
    pub rms: f64,
    /// Solver iterations.
    pub iterations: usize,
}

fn rms_transfer(h: &Matrix3<f64>, x1: &[Vector2<f64>], x2: &[Vector2<f64>]) -> f64 {
    let s: f64 = x1
        .iter()
        .zip(x2)
        .map(|(a, b)| homography_transfer_error(h, a, b).powi(2))
        .sum();
    (s / x1.len() as f64).sqrt()
}

/// Refines `initial` on the transfer error of `n ≥ 4` correspondences [`PointPair`]
/// `(x1, x2)`, optionally with a
/// Huber loss of scale `huber` (in the units of the points), with [`solvers::solve`] on
/// `H ∈ S⁸`.
pub fn refine_homography(
    pairs: &[PointPair],
    initial: &Matrix3<f64>,
    huber: Option<f64>,
) -> Result<HomographyRefinement> {
    let (x1, x2) = split(pairs);
    let (x1, x2) = (x1.as_slice(), x2.as_slice());
    check_pairs(x1, x2, 4)?;
    let h0 = normalize_h(*initial)?;
    let loss: Option<Arc<dyn LossFunction>> = match huber {
        None => None,
        Some(a) => Some(Arc::new(HuberLoss::try_new(a).ok_or(
            GeometryError::InvalidInput("Huber scale must be finite and > 0"),
        )?)),
    };
    let mut problem = Problem::new();
    let hv: Vec<f64> = h0.transpose().iter().copied().collect();
    let block = problem
        .add_parameter_block_on(&hv, SphereManifold::new(9))
        .map_err(|_| GeometryError::Numerical("homography block"))?;
    for (a, b) in x1.iter().zip(x2) {
        problem
            .add_residual_block_arc(
                Arc::new(AutoDiffCostFunction::<_, 9>::new(HomographyTransferCost {
                    x1: *a,
                    x2: *b,
                })),
                loss.clone(),
                &[block],
            )
            .map_err(|_| GeometryError::Numerical("transfer residual block"))?;
    }
    let summary = least_squares::solve(
        &mut problem,
        &least_squares::dense_options(&Tolerances::tight(50)),
    )?;
    let v = problem
        .parameter_values(block)
        .map_err(|_| GeometryError::Numerical("refined homography"))?;
    let h = normalize_h(Matrix3::from_row_slice(v))?;
    Ok(HomographyRefinement {
        homography: h,
        initial_rms: rms_transfer(&h0, x1, x2),
        rms: rms_transfer(&h, x1, x2),
        iterations: summary.num_iterations(),
    })
}

/// RANSAC model for [`homography_dlt`]: data [`PointPair`] `(x1, x2)`, residual the transfer error (units
/// of the input, so a threshold in pixels for pixel input, or `τ_px / f` for normalised
/// input), refit = DLT on the inliers refined with a Huber loss of scale `huber_scale`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HomographyEstimator {
    /// Huber scale of the refit (units of the input), usually the RANSAC threshold.
    pub huber_scale: f64,
}

impl RansacModel for HomographyEstimator {
    type Model = Matrix3<f64>;
    type Datum = PointPair;

    fn sample_size(&self) -> usize {
        4
    }

    fn fit(&self, sample: &[Self::Datum]) -> Vec<Self::Model> {
        homography_dlt(sample).into_iter().collect()
    }

    fn residual(&self, model: &Self::Model, datum: &Self::Datum) -> f64 {
        homography_transfer_error(model, &datum.0, &datum.1)
    }

    fn refit(&self, inliers: &[Self::Datum], model: &Self::Model) -> Option<Self::Model> {
        let start = homography_dlt(inliers).unwrap_or(*model);
        let scale = (self.huber_scale > 0.0).then_some(self.huber_scale);
        refine_homography(inliers, &start, scale)
            .ok()
            .map(|r| r.homography)
    }
}

/// One decomposition `H ∝ R + (t/d) nᵀ` of a calibrated homography.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HomographyDecomposition {
    /// `T_21` with the translation scaled by `1/d` (`t_21 / d`).
    pub pose: Se3,
    /// Unit plane normal `n` in camera 1, oriented with `n_z ≥ 0` (towards the camera's
    /// viewing direction, so that `nᵀ X1 = d > 0` for points in front).
    pub normal: Vector3<f64>,
}

/// Faugeras' decomposition of a homography between **normalised** coordinates into up to 8
/// `(R_21, t_21/d, n)` with `H ∝ R + (t/d) nᵀ` (the scale and sign of `H` are fixed so that
/// the middle singular value is 1 and the reconstruction matches). The physically valid one
/// is usually selected with [`select_homography_decomposition`].
///
/// Errors: non-finite or singular `H`; `H` with (nearly) equal singular values — a pure
/// rotation or a plane seen head-on with `d1 = d2 = d3` — is [`GeometryError::Degenerate`]
/// (the translation is not observable).
pub fn decompose_homography(h: &Matrix3<f64>) -> Result<Vec<HomographyDecomposition>> {
    if !h.iter().all(|v| v.is_finite()) {
        return Err(GeometryError::InvalidInput("non-finite homography"));
    }
    let svd = h.svd(true, true);
    let (u, vt) = match (svd.u, svd.v_t) {
        (Some(u), Some(vt)) => (u, vt),
        _ => return Err(GeometryError::Numerical("SVD of the homography")),
    };
    let d = svd.singular_values;
    // nalgebra sorts singular values in descending order.
    let (d1, d2, d3) = (d[0], d[1], d[2]);
    if !(d3 > 1e-12 * d1) {
        return Err(GeometryError::Degenerate("singular homography"));
    }
    let (d1, d3) = (d1 / d2, d3 / d2);
    if d1 - d3 < 1e-9 {
        return Err(GeometryError::Degenerate(
            "homography of a pure rotation: translation not observable",
        ));
    }
    // With U' = det(U) det(V) U, U' Vᵀ is a rotation and U' D Vᵀ = ±H.
    let u = u * (u.determinant() * vt.determinant());
    let v = vt.transpose();
    let aux1 = ((d1 * d1 - 1.0) / (d1 * d1 - d3 * d3)).max(0.0).sqrt();
    let aux3 = ((1.0 - d3 * d3) / (d1 * d1 - d3 * d3)).max(0.0).sqrt();
    let x1 = [aux1, aux1, -aux1, -aux1];
    let x3 = [aux3, -aux3, aux3, -aux3];
    let mut out = Vec::with_capacity(8);
    let target = h / d2;
    let mut push = |rp: Matrix3<f64>, tp: Vector3<f64>, np: Vector3<f64>| {
        let r = u * rp * vt;
        let t = u * tp;
        let n = v * np;
        // The reconstruction must match ±H/d2 (fixes the overall sign).
        let rec = r + t * n.transpose();
        if (rec - target).norm() > 1e-6 * target.norm()
            && (rec + target).norm() > 1e-6 * target.norm()
        {
            return;
        }
        let (t, n) = if n.z < 0.0 { (-t, -n) } else { (t, n) };
        let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&r));
        out.push(HomographyDecomposition {
            pose: Se3::new(rotation, t),
            normal: n,
        });
    };
    // d' = +d2
    let stheta = ((d1 * d1 - 1.0) * (1.0 - d3 * d3)).max(0.0).sqrt() / (d1 + d3);
    let ctheta = (1.0 + d1 * d3) / (d1 + d3);
    let st = [stheta, -stheta, -stheta, stheta];
    for i in 0..4 {
        let rp = Matrix3::new(ctheta, 0.0, -st[i], 0.0, 1.0, 0.0, st[i], 0.0, ctheta);
        let tp = Vector3::new(x1[i], 0.0, -x3[i]) * (d1 - d3);
        let np = Vector3::new(x1[i], 0.0, x3[i]);
        push(rp, tp, np);
    }
    // d' = −d2
    let sphi = ((d1 * d1 - 1.0) * (1.0 - d3 * d3)).max(0.0).sqrt() / (d1 - d3);
    let cphi = (d1 * d3 - 1.0) / (d1 - d3);
    let sp = [sphi, -sphi, -sphi, sphi];
    for i in 0..4 {
        let rp = Matrix3::new(cphi, 0.0, sp[i], 0.0, -1.0, 0.0, sp[i], 0.0, -cphi);
        let tp = Vector3::new(x1[i], 0.0, x3[i]) * (d1 + d3);
        let np = Vector3::new(x1[i], 0.0, x3[i]);
        // −D = R' + (−t') n'ᵀ
        push(rp, -tp, np);
    }
    if out.is_empty() {
        return Err(GeometryError::NoSolution);
    }
    Ok(out)
}

/// Among `candidates`, the decomposition under which the most correspondences (normalised
/// coordinates) have positive depth in both cameras (`nᵀ X1 = 1` gives
/// `X1 = x1 / (nᵀ x1)`, `X2 = R X1 + t/d`); ties keep the first.
///
/// Errors: no candidate puts any point in front of both cameras
/// ([`GeometryError::NegativeDepth`]).
pub fn select_homography_decomposition(
    candidates: &[HomographyDecomposition],
    x1: &[Vector2<f64>],
) -> Result<HomographyDecomposition> {
    let mut best: Option<(usize, HomographyDecomposition)> = None;
    for c in candidates {
        let mut count = 0;
        for p in x1 {
            let ray = Vector3::new(p.x, p.y, 1.0);
            let denom = c.normal.dot(&ray);
            if denom <= 1e-12 {
                continue;
            }
            let x_1 = ray / denom;
            let x_2 = c.pose.act(&x_1);
            if x_2.z > 0.0 {
                count += 1;
            }
        }
        if count > 0 && best.as_ref().is_none_or(|(b, _)| count > *b) {
            best = Some((count, *c));
        }
    }
    best.map(|(_, c)| c).ok_or(GeometryError::NegativeDepth)
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::super::correspondences::zip;
    use super::super::ransac::{ransac, RansacOptions};
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    /// A plane `nᵀ X1 = d` seen by two cameras; returns (H, R, t, n, d, x1, x2).
    /// (H, T_21, n, d, x1, x2).
    type Scene = (
        Matrix3<f64>,
        Se3,
        Vector3<f64>,
        f64,
        Vec<Vector2<f64>>,
        Vec<Vector2<f64>>,
    );

    fn scene(rng: &mut ChaCha8Rng, n_points: usize) -> Scene {
        let axis = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        let rot = factorgraph::lie::exp_so3(&(axis.normalize() * rng.random_range(0.05..0.4)));
        let t = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-0.5..0.5),
            rng.random_range(-0.3..0.3),
        );
        let n = Vector3::new(
            rng.random_range(-0.4..0.4),
            rng.random_range(-0.4..0.4),
            1.0,
        )
        .normalize();
        let d = rng.random_range(3.0..8.0);
        let pose = Se3::new(rot, t);
        let mut x1 = Vec::new();
        let mut x2 = Vec::new();
        while x1.len() < n_points {
            let ray = Vector3::new(
                rng.random_range(-0.5..0.5),
                rng.random_range(-0.4..0.4),
                1.0,
            );
            let x_1 = ray * (d / n.dot(&ray));
            let x_2 = pose.act(&x_1);
            if x_2.z <= 0.1 {
                continue;
            }
            x1.push(Vector2::new(x_1.x / x_1.z, x_1.y / x_1.z));
            x2.push(Vector2::new(x_2.x / x_2.z, x_2.y / x_2.z));
        }
        let h = rot.to_rotation_matrix().into_inner() + t * n.transpose() / d;
        (normalize_h(h).unwrap(), pose, n, d, x1, x2)
    }

    #[test]
    fn dlt_is_exact_on_noise_free_data_and_rejects_degenerate_input() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for _ in 0..20 {
            let (h, _, _, _, x1, x2) = scene(&mut rng, 30);
            let est = homography_dlt(&zip(&x1, &x2)).unwrap();
            assert!((est - h).norm() < 1e-10, "{}", (est - h).norm());
            let min = homography_dlt(&zip(&x1[..4], &x2[..4])).unwrap();
            assert!((min - h).norm() < 1e-9);
        }
        let line: Vec<_> = (0..6)
            .map(|i| Vector2::new(i as f64, 2.0 * i as f64))
            .collect();
        assert!(matches!(
            homography_dlt(&zip(&line, &line)),
            Err(GeometryError::Degenerate(_))
        ));
        let same = vec![Vector2::new(1.0, 1.0); 5];
        assert!(homography_dlt(&zip(&same, &same)).is_err());
        assert!(homography_dlt(&zip(&line[..3], &line[..3])).is_err());
    }

    #[test]
    fn refinement_reaches_the_noise_floor_and_gradient_checks() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let sigma = 1e-3;
        let noise = Normal::new(0.0, sigma).unwrap();
        let n = 200;
        let (h, _, _, _, x1, mut x2) = scene(&mut rng, n);
        for p in &mut x2 {
            p.x += noise.sample(&mut rng);
            p.y += noise.sample(&mut rng);
        }
        let dlt = homography_dlt(&zip(&x1, &x2)).unwrap();
        let refined = refine_homography(&zip(&x1, &x2), &dlt, None).unwrap();
        assert!(refined.rms <= refined.initial_rms + 1e-15);
        // One-sided transfer error with 8 parameters: E[rms²] = σ² (2n − 8)/n.
        let expected = sigma * ((2.0 * n as f64 - 8.0) / n as f64).sqrt();
        assert!(
            (refined.rms / expected - 1.0).abs() < 0.15,
            "{} vs {expected}",
            refined.rms
        );
        assert!((refined.homography - h).norm() < 20.0 * sigma);

        let cost = AutoDiffCostFunction::<_, 9>::new(HomographyTransferCost {
            x1: x1[0],
            x2: x2[0],
        });
        let hv: Vec<f64> = h.transpose().iter().copied().collect();
        let report = factorgraph::testing::check_cost_function_jacobians(
            &cost,
            &[Some(&SphereManifold::new(9))],
            &[&hv],
            1e-7,
        );
        assert!(report.ok, "{report:?}");
    }

    #[test]
    fn ransac_finds_the_plane_among_outliers() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let (h, _, _, _, x1, mut x2) = scene(&mut rng, 200);
        let mut outlier = vec![false; x2.len()];
        for (i, p) in x2.iter_mut().enumerate() {
            if i % 3 == 0 {
                *p += Vector2::new(rng.random_range(0.05..0.3), rng.random_range(-0.3..0.3));
                outlier[i] = true;
            }
        }
        let data: Vec<_> = x1.iter().copied().zip(x2.iter().copied()).collect();
        let threshold = 2.0 / 460.0;
        let res = ransac(
            &HomographyEstimator {
                huber_scale: threshold,
            },
            &data,
            &RansacOptions::residual(threshold),
        )
        .unwrap();
        for (i, &o) in outlier.iter().enumerate() {
            assert_eq!(res.inliers[i], !o, "datum {i}");
        }
        assert!((res.model - h).norm() < 1e-9, "{}", (res.model - h).norm());
    }

    #[test]
    fn decomposition_recovers_motion_and_plane() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        for _ in 0..50 {
            let (h, pose, n, d, x1, _) = scene(&mut rng, 20);
            // Any scale and sign of H.
            let sols = decompose_homography(&(h * -3.7)).unwrap();
            assert!(sols.len() >= 2 && sols.len() <= 8);
            let found = sols.iter().any(|s| {
                (s.pose.rotation.angle_to(&pose.rotation)) < 1e-9
                    && (s.pose.translation - pose.translation / d).norm() < 1e-9
                    && (s.normal - n).norm() < 1e-9
            });
            assert!(found, "true decomposition not among {sols:?}");
            let best = select_homography_decomposition(&sols, &x1).unwrap();
            // At most two decompositions satisfy cheirality; the selected one must be
            // physically valid for every point.
            let ok = x1.iter().all(|p| {
                let ray = Vector3::new(p.x, p.y, 1.0);
                let x_1 = ray / best.normal.dot(&ray);
                x_1.z > 0.0 && best.pose.act(&x_1).z > 0.0
            });
            assert!(ok);
        }
        let rot = Matrix3::from(
            factorgraph::lie::exp_so3(&Vector3::new(0.1, 0.2, 0.0)).to_rotation_matrix(),
        );
        assert!(matches!(
            decompose_homography(&rot),
            Err(GeometryError::Degenerate(_))
        ));
        assert!(decompose_homography(&Matrix3::zeros()).is_err());
    }
}
