//! EPnP (Lepetit, Moreno-Noguer & Fua, IJCV 2009) for `n ≥ 4` non-coplanar points, plus a
//! convenience "EPnP + Levenberg–Marquardt" solver.
//!
//! # Method
//!
//! * Control points: `c₀` = centroid of the world points, `c_k = c₀ + √λ_k v_k` along the
//!   principal axes (`λ_k, v_k` eigenpairs of the point covariance). Every point is an
//!   affine combination `X_i = Σ_j α_ij c_j`, `Σ_j α_ij = 1`.
//! * The camera-frame control points `c_j^c` satisfy, for each normalised observation
//!   `(u_i, v_i)`, `Σ_j α_ij (c_jx^c − u_i c_jz^c) = 0` and `Σ_j α_ij (c_jy^c − v_i c_jz^c)
//!   = 0`: `M x = 0` with `M ∈ ℝ^{2n×12}`, so `x = Σ_k β_k v_k` over the 4 eigenvectors of
//!   `MᵀM` with the smallest eigenvalues.
//! * The `β` follow from the 6 inter-control-point distances `|c_a^c − c_b^c|² = |c_a −
//!   c_b|²` (linear in the 10 products `β_k β_l`: `L β̄ = ρ`), using the three classical
//!   linearisations (N = 4, 2, 3 null vectors) each refined by Gauss–Newton on `β`.
//! * `T_cw` is obtained by aligning the world points to the camera points `Σ_j α_ij c_j^c`
//!   (Kabsch); the candidate with the smallest reprojection error wins. For `n < 6` the
//!   linearisations can miss the solution (4- / 2-dimensional null space), so the
//!   [`p3p`] poses of the first non-collinear triple are added as candidates.
//!
//! Coplanar world points (smallest covariance eigenvalue ≈ 0) are **not handled** by this
//! implementation (the planar variant uses 3 control points) and are reported as
//! [`GeometryError::Degenerate`]; use [`p3p`] + [`super::pose_refinement`] for
//! planar targets.

use super::correspondences::{split, PointObservation};
use super::error::{GeometryError, Result};
use super::kabsch::kabsch;
use super::linalg::{lstsq, sym_eigen_ascending};
use super::p3p::p3p;
use super::pose::is_finite3;
use super::pose_refinement::{refine_pose, reprojection_error, PoseRefinement, RefineOptions};
use factorgraph::lie::Se3;
use nalgebra::{DMatrix, DVector, Matrix3, SymmetricEigen, Vector3};

/// Control-point pairs used by the distance constraints.
const PAIRS: [(usize, usize); 6] = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)];

/// `β̄ = (β₀², β₀β₁, β₁², β₀β₂, β₁β₂, β₂², β₀β₃, β₁β₃, β₂β₃, β₃²)`.
fn beta_products(b: &[f64; 4]) -> [f64; 10] {
    [
        b[0] * b[0],
        b[0] * b[1],
        b[1] * b[1],
        b[0] * b[2],
        b[1] * b[2],
        b[2] * b[2],
        b[0] * b[3],
        b[1] * b[3],
        b[2] * b[3],
        b[3] * b[3],
    ]
}

fn gauss_newton_betas(l: &DMatrix<f64>, rho: &DVector<f64>, betas: &mut [f64; 4]) {
    for _ in 0..10 {
        let mut a = DMatrix::zeros(6, 4);
        let mut r = DVector::zeros(6);
        let bp = beta_products(betas);
        for i in 0..6 {
            let row = |k: usize| l[(i, k)];
            a[(i, 0)] =
                2.0 * row(0) * betas[0] + row(1) * betas[1] + row(3) * betas[2] + row(6) * betas[3];
            a[(i, 1)] =
                row(1) * betas[0] + 2.0 * row(2) * betas[1] + row(4) * betas[2] + row(7) * betas[3];
            a[(i, 2)] =
                row(3) * betas[0] + row(4) * betas[1] + 2.0 * row(5) * betas[2] + row(8) * betas[3];
            a[(i, 3)] =
                row(6) * betas[0] + row(7) * betas[1] + row(8) * betas[2] + 2.0 * row(9) * betas[3];
            r[i] = rho[i] - (0..10).map(|k| row(k) * bp[k]).sum::<f64>();
        }
        let Ok(delta) = lstsq(&a, &r) else { return };
        for k in 0..4 {
            betas[k] += delta[k];
        }
        if delta.norm() <= 1e-15 * (1.0 + betas.iter().map(|b| b * b).sum::<f64>().sqrt()) {
            return;
        }
    }
}

fn sub_columns(l: &DMatrix<f64>, cols: &[usize]) -> DMatrix<f64> {
    DMatrix::from_fn(6, cols.len(), |i, j| l[(i, cols[j])])
}

/// EPnP pose `T_cw` from `n ≥ 4` correspondences [`PointObservation`] `(X_w, f)` of
/// non-coplanar world points and their observations (bearings / normalised coordinates with
/// `z > 0`).
///
/// Errors: fewer than 4 points, invalid input, coplanar or collinear world
/// points ([`GeometryError::Degenerate`]), numerical failure.
pub fn epnp(correspondences: &[PointObservation]) -> Result<Se3> {
    let (points_w, observations) = split(correspondences);
    let (points_w, observations) = (points_w.as_slice(), observations.as_slice());
    let n = points_w.len();
    if n < 4 {
        return Err(GeometryError::NotEnoughData { needed: 4, got: n });
    }
    if !points_w.iter().chain(observations).all(is_finite3)
        || observations.iter().any(|f| f.z <= 0.0)
    {
        return Err(GeometryError::InvalidInput(
            "non-finite input or observation with z <= 0",
        ));
    }
    // Control points from PCA.
    let c0: Vector3<f64> = points_w.iter().sum::<Vector3<f64>>() / n as f64;
    let mut cov = Matrix3::zeros();
    for p in points_w {
        let d = p - c0;
        cov += d * d.transpose();
    }
    cov /= n as f64;
    let eig = SymmetricEigen::try_new(cov, f64::EPSILON, 1000).ok_or(GeometryError::Numerical(
        "covariance eigen-decomposition failed",
    ))?;
    let lmax = eig.eigenvalues.max();
    let lmin = eig.eigenvalues.min();
    if lmax.is_nan() || lmax <= 0.0 || lmin <= 1e-10 * lmax {
        return Err(GeometryError::Degenerate(
            "coplanar (or collinear) world points: planar EPnP is not implemented",
        ));
    }
    let mut cws = [c0; 4];
    for k in 0..3 {
        cws[k + 1] = c0 + eig.eigenvalues[k].sqrt() * eig.eigenvectors.column(k);
    }
    let cmat = Matrix3::from_columns(&[cws[1] - c0, cws[2] - c0, cws[3] - c0]);
    let cinv = cmat
        .try_inverse()
        .ok_or(GeometryError::Degenerate("singular control points"))?;
    let alphas: Vec<[f64; 4]> = points_w
        .iter()
        .map(|p| {
            let a = cinv * (p - c0);
            [1.0 - a.sum(), a[0], a[1], a[2]]
        })
        .collect();
    // M (2n×12) and MᵀM.
    let mut mtm = DMatrix::<f64>::zeros(12, 12);
    for (al, f) in alphas.iter().zip(observations) {
        let (u, v) = (f.x / f.z, f.y / f.z);
        let mut r1 = [0.0; 12];
        let mut r2 = [0.0; 12];
        for j in 0..4 {
            r1[3 * j] = al[j];
            r1[3 * j + 2] = -al[j] * u;
            r2[3 * j + 1] = al[j];
            r2[3 * j + 2] = -al[j] * v;
        }
        for a in 0..12 {
            for b in 0..12 {
                mtm[(a, b)] += r1[a] * r1[b] + r2[a] * r2[b];
            }
        }
    }
    let (_vals, vecs) = sym_eigen_ascending(&mtm)?;
    let vk = |k: usize, j: usize| -> Vector3<f64> {
        Vector3::new(vecs[(3 * j, k)], vecs[(3 * j + 1, k)], vecs[(3 * j + 2, k)])
    };
    // L (6×10) and ρ.
    let mut l = DMatrix::zeros(6, 10);
    let mut rho = DVector::zeros(6);
    for (i, &(a, b)) in PAIRS.iter().enumerate() {
        let dv: Vec<Vector3<f64>> = (0..4).map(|k| vk(k, a) - vk(k, b)).collect();
        l[(i, 0)] = dv[0].dot(&dv[0]);
        l[(i, 1)] = 2.0 * dv[0].dot(&dv[1]);
        l[(i, 2)] = dv[1].dot(&dv[1]);
        l[(i, 3)] = 2.0 * dv[0].dot(&dv[2]);
        l[(i, 4)] = 2.0 * dv[1].dot(&dv[2]);
        l[(i, 5)] = dv[2].dot(&dv[2]);
        l[(i, 6)] = 2.0 * dv[0].dot(&dv[3]);
        l[(i, 7)] = 2.0 * dv[1].dot(&dv[3]);
        l[(i, 8)] = 2.0 * dv[2].dot(&dv[3]);
        l[(i, 9)] = dv[3].dot(&dv[3]);
        rho[i] = (cws[a] - cws[b]).norm_squared();
    }
    let mut initial_betas: Vec<[f64; 4]> = Vec::with_capacity(3);
    // Approximation 1: β̄ ≈ (β00, β01, β02, β03).
    if let Ok(b4) = lstsq(&sub_columns(&l, &[0, 1, 3, 6]), &rho) {
        let b0 = b4[0].abs().sqrt();
        if b0 > 0.0 {
            let sgn = if b4[0] < 0.0 { -1.0 } else { 1.0 };
            initial_betas.push([b0, sgn * b4[1] / b0, sgn * b4[2] / b0, sgn * b4[3] / b0]);
        }
    }
    // Approximation 2: β̄ ≈ (β00, β01, β11).
    if let Ok(b3) = lstsq(&sub_columns(&l, &[0, 1, 2]), &rho) {
        let mut b0 = b3[0].abs().sqrt();
        let b1 = if b3[0] * b3[2] > 0.0 {
            b3[2].abs().sqrt()
        } else {
            0.0
        };
        if b3[1] * b3[0].signum() < 0.0 {
            b0 = -b0;
        }
        if b0 != 0.0 {
            initial_betas.push([b0, b1, 0.0, 0.0]);
        }
    }
    // Approximation 3: β̄ ≈ (β00, β01, β11, β02, β12).
    if let Ok(b5) = lstsq(&sub_columns(&l, &[0, 1, 2, 3, 4]), &rho) {
        let mut b0 = b5[0].abs().sqrt();
        let b1 = if b5[0] * b5[2] > 0.0 {
            b5[2].abs().sqrt()
        } else {
            0.0
        };
        if b5[1] * b5[0].signum() < 0.0 {
            b0 = -b0;
        }
        if b0 != 0.0 {
            initial_betas.push([b0, b1, b5[3] / b0, 0.0]);
        }
    }
    let mean_error = |pose: &Se3| -> f64 {
        points_w
            .iter()
            .zip(observations)
            .map(|(p, f)| reprojection_error(pose, p, f).min(1e6))
            .sum::<f64>()
            / n as f64
    };
    let mut best: Option<(f64, Se3)> = None;
    let mut consider = |pose: Se3| {
        let err = mean_error(&pose);
        if err.is_finite() && best.as_ref().is_none_or(|b| err < b.0) {
            best = Some((err, pose));
        }
    };
    if n < 6 {
        // With 4 (5) points the null space is 4- (2-) dimensional and the linearised β
        // estimates can miss the solution; add the P3P poses of the first non-collinear
        // triple as candidates.
        'triples: for i in 0..n {
            for j in i + 1..n {
                for k in j + 1..n {
                    let tri = [correspondences[i], correspondences[j], correspondences[k]];
                    if let Ok(sols) = p3p(&tri) {
                        sols.into_iter().for_each(&mut consider);
                        break 'triples;
                    }
                }
            }
        }
    }
    for mut betas in initial_betas {
        gauss_newton_betas(&l, &rho, &mut betas);
        let ccs: Vec<Vector3<f64>> = (0..4)
            .map(|j| (0..4).map(|k| betas[k] * vk(k, j)).sum::<Vector3<f64>>())
            .collect();
        let mut pcs: Vec<Vector3<f64>> = alphas
            .iter()
            .map(|al| (0..4).map(|j| al[j] * ccs[j]).sum::<Vector3<f64>>())
            .collect();
        if pcs.iter().map(|p| p.z).sum::<f64>() < 0.0 {
            pcs.iter_mut().for_each(|p| *p = -*p);
        }
        let Ok(sim) = kabsch(points_w, &pcs) else {
            continue;
        };
        consider(sim.rigid());
    }
    best.map(|b| b.1).ok_or(GeometryError::NoSolution)
}

/// EPnP followed by Levenberg–Marquardt refinement ([`refine_pose`]) of the reprojection
/// error. Same errors as [`epnp`] and [`refine_pose`].
pub fn epnp_refined(
    correspondences: &[PointObservation],
    options: &RefineOptions,
) -> Result<PoseRefinement> {
    let init = epnp(correspondences)?;
    refine_pose(correspondences, &init, options)
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::super::correspondences::zip;
    use super::super::test_util::{observe, random_camera, rng, scene_points};
    use super::*;
    use factorgraph::lie::rotation_angle;

    fn err(a: &Se3, b: &Se3) -> f64 {
        rotation_angle(&(a.rotation_matrix().transpose() * b.rotation_matrix()))
            + (a.translation - b.translation).norm()
    }

    #[test]
    fn epnp_recovers_truth_noise_free() {
        let mut r = rng(91);
        let mut worst: f64 = 0.0;
        for n in [4usize, 5, 6, 10, 50, 200] {
            for _ in 0..10 {
                let cam = random_camera(&mut r);
                let pw = scene_points(&mut r, n);
                let f: Vec<_> = pw.iter().map(|p| observe(&mut r, &cam, p, 0.0)).collect();
                let pose = epnp(&zip(&pw, &f)).unwrap();
                worst = worst.max(err(&pose, &cam));
            }
        }
        println!("MEASURE epnp worst {worst:e}");
        assert!(worst < 1e-9, "worst {worst}");
    }

    #[test]
    fn epnp_error_grows_with_noise_and_lm_improves() {
        let mut errs = Vec::new();
        for sigma in [0.002, 0.004] {
            let mut r = rng(92);
            let (mut e_epnp, mut e_lm) = (0.0, 0.0);
            for _ in 0..50 {
                let cam = random_camera(&mut r);
                let pw = scene_points(&mut r, 50);
                let f: Vec<_> = pw.iter().map(|p| observe(&mut r, &cam, p, sigma)).collect();
                e_epnp += err(&epnp(&zip(&pw, &f)).unwrap(), &cam);
                e_lm += err(
                    &epnp_refined(&zip(&pw, &f), &RefineOptions::default())
                        .unwrap()
                        .pose,
                    &cam,
                );
            }
            errs.push((e_epnp / 50.0, e_lm / 50.0));
        }
        println!("MEASURE epnp (epnp, lm) err sigma 0.002/0.004: {errs:?}");
        let ratio = errs[1].0 / errs[0].0;
        assert!(ratio > 1.6 && ratio < 2.5, "{errs:?}");
        assert!(errs[0].1 <= errs[0].0 && errs[1].1 <= errs[1].0, "{errs:?}");
        assert!(errs[0].1 < 0.05, "{errs:?}");
    }

    #[test]
    fn epnp_reports_planar_and_too_few_points() {
        let mut r = rng(93);
        let cam = random_camera(&mut r);
        let pw: Vec<_> = scene_points(&mut r, 20)
            .iter()
            .map(|p| Vector3::new(p.x, p.y, 6.0 + 0.1 * p.x))
            .collect();
        let f: Vec<_> = pw.iter().map(|p| observe(&mut r, &cam, p, 0.0)).collect();
        assert!(matches!(
            epnp(&zip(&pw, &f)),
            Err(GeometryError::Degenerate(_))
        ));
        assert!(matches!(
            epnp(&zip(&pw[..3], &f[..3])),
            Err(GeometryError::NotEnoughData { needed: 4, got: 3 })
        ));
    }
}
