//! Pose of a calibrated camera from a planar target: homography-based start (Zhang's
//! `K⁻¹ H = λ [r1 r2 t]` for normalised coordinates) refined on the reprojection error with
//! the project's solver. EPnP reports planar scenes as degenerate; this is the planar case.
//!
//! # Method
//!
//! Points `X_w` on a plane are expressed in a plane frame `P` (`z_P = 0`, origin at the
//! centroid, axes from the principal directions; `T_wp`). With normalised observations
//! `x ~ [r1 r2 t] (X_p, Y_p, 1)ᵀ`, the DLT homography `H = λ [r1 r2 t]`:
//!
//! ```text
//! λ = (‖h1‖ + ‖h2‖)/2,  r1 = h1/λ,  r2 = h2/λ,  r3 = r1 × r2,  t = h3/λ  (sign: t_z > 0)
//! R = the closest rotation to [r1 r2 r3] (SVD),   T_cw = T_cp · T_wp⁻¹
//! ```
//!
//! then `½ Σ |π(R_cw X_w + t_cw) − x|²` is minimised over `T_cw` stored as
//! `[ω, t]` (rotation vector, translation) with [`solvers::solve`].

use super::correspondences::{PointObservation, PointPair};
use super::error::{GeometryError, Result};
use super::homography::homography_dlt;
use super::least_squares::{self, Tolerances};
use factorgraph::lie::{angle_axis_rotate_point, exp_so3, log_so3, Se3};
use factorgraph::loss::HuberLoss;
use factorgraph::{AutoDiffCostFunction, CostFunctor, LossFunction, Problem, Scalar};
use nalgebra::{Matrix3, Rotation3, SymmetricEigen, UnitQuaternion, Vector2, Vector3};
use std::sync::Arc;

/// Options of [`planar_pnp`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanarPnPOptions {
    /// Refine the homography start on the reprojection error (default `true`).
    pub refine: bool,
    /// Huber scale of the refinement (normalised units, e.g. `2/f` for 2 px), or `None`.
    pub huber: Option<f64>,
    /// Largest relative out-of-plane spread `√(λ_min/λ_max)` of the points (default 1e-6).
    pub planarity_tolerance: f64,
}

impl Default for PlanarPnPOptions {
    fn default() -> Self {
        Self {
            refine: true,
            huber: None,
            planarity_tolerance: 1e-6,
        }
    }
}

/// Result of [`planar_pnp`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanarPnP {
    /// `T_cw`.
    pub pose: Se3,
    /// RMS reprojection error (normalised units) of the homography start.
    pub initial_rms: f64,
    /// RMS reprojection error (normalised units) of the result.
    pub rms: f64,
}

/// The reprojection residual `π(R(ω) X + t) − x` over `[ω, t]`.
#[derive(Debug, Clone, Copy)]
struct PlanarReprojection {
    point: Vector3<f64>,
    uv: Vector2<f64>,
}

impl CostFunctor for PlanarReprojection {
    const NUM_RESIDUALS: usize = 2;
    const PARAMETER_SIZES: &'static [usize] = &[6];

    fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
        let x = [
            T::from_f64(self.point.x),
            T::from_f64(self.point.y),
            T::from_f64(self.point.z),
        ];
        let mut pc = [T::zero(); 3];
        angle_axis_rotate_point(&p[0][0..3], &x, &mut pc);
        let z = pc[2] + p[0][5];
        if !(z.value() > 0.0) {
            return false;
        }
        r[0] = (pc[0] + p[0][3]) / z - self.uv.x;
        r[1] = (pc[1] + p[0][4]) / z - self.uv.y;
        true
    }
}

fn rms(pose: &Se3, points: &[Vector3<f64>], uv: &[Vector2<f64>]) -> f64 {
    let s: f64 = points
        .iter()
        .zip(uv)
        .map(|(x, m)| {
            let p = pose.act(x);
            if p.z <= 0.0 {
                f64::INFINITY
            } else {
                (Vector2::new(p.x / p.z, p.y / p.z) - m).norm_squared()
            }
        })
        .sum();
    (s / points.len() as f64).sqrt()
}

fn zip_pairs(a: &[Vector2<f64>], b: &[Vector2<f64>]) -> Vec<PointPair> {
    a.iter().copied().zip(b.iter().copied()).collect()
}

/// The pose `T_cp` of a camera seeing plane points `(X_p, Y_p, 0)` at normalised coordinates
/// `uv`, given as correspondences [`PointPair`] `((X_p, Y_p), uv)`, from the DLT homography
/// (see the module docs); no refinement.
pub fn pose_from_plane_homography(pairs: &[PointPair]) -> Result<Se3> {
    let h = homography_dlt(pairs)?;
    pose_from_homography(&h)
}

/// `T_cp` from `H ∝ [r1 r2 t]` (plane `z = 0` to normalised image coordinates).
pub fn pose_from_homography(h: &Matrix3<f64>) -> Result<Se3> {
    let h1 = h.column(0).into_owned();
    let h2 = h.column(1).into_owned();
    let h3 = h.column(2).into_owned();
    let lambda = 0.5 * (h1.norm() + h2.norm());
    if !(lambda > 1e-300 && lambda.is_finite()) {
        return Err(GeometryError::Degenerate("homography with zero columns"));
    }
    let sign = if h3.z < 0.0 { -1.0 } else { 1.0 };
    let r1 = h1 * (sign / lambda);
    let r2 = h2 * (sign / lambda);
    let r3 = r1.cross(&r2);
    let m = Matrix3::from_columns(&[r1, r2, r3]);
    let svd = m.svd(true, true);
    let (u, vt) = match (svd.u, svd.v_t) {
        (Some(u), Some(vt)) => (u, vt),
        _ => return Err(GeometryError::Numerical("SVD of [r1 r2 r3]")),
    };
    let mut r = u * vt;
    if r.determinant() < 0.0 {
        let mut fix = Matrix3::identity();
        fix[(2, 2)] = -1.0;
        r = u * fix * vt;
    }
    let t = h3 * (sign / lambda);
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    Ok(Se3::new(rotation, t))
}

/// The plane frame `T_wp` of coplanar points (origin at the centroid, `z_p` the normal).
fn plane_frame(points: &[Vector3<f64>], tolerance: f64) -> Result<Se3> {
    let n = points.len() as f64;
    let c = points.iter().fold(Vector3::zeros(), |a, p| a + p) / n;
    let mut cov = Matrix3::zeros();
    for p in points {
        let d = p - c;
        cov += d * d.transpose();
    }
    let eig = SymmetricEigen::new(cov);
    let mut idx = [0usize, 1, 2];
    idx.sort_by(|&i, &j| eig.eigenvalues[j].total_cmp(&eig.eigenvalues[i]));
    let (l0, l1, l2) = (
        eig.eigenvalues[idx[0]],
        eig.eigenvalues[idx[1]],
        eig.eigenvalues[idx[2]].max(0.0),
    );
    if !(l1 > 1e-12 * l0) || !(l0 > 0.0) {
        return Err(GeometryError::Degenerate("collinear or coincident points"));
    }
    if (l2 / l0).sqrt() > tolerance {
        return Err(GeometryError::Degenerate("points are not coplanar"));
    }
    let ex = eig.eigenvectors.column(idx[0]).into_owned();
    let ey = eig.eigenvectors.column(idx[1]).into_owned();
    let ez = ex.cross(&ey);
    let r = Matrix3::from_columns(&[ex, ey, ez]);
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    Ok(Se3::new(rotation, c))
}

/// Pose `T_cw` of a calibrated camera from `n ≥ 4` correspondences [`PointObservation`]
/// `(X_w, f)` of coplanar world points and their observations: bearings or normalised
/// homogeneous coordinates `K⁻¹(u, v, 1)` (distortion removed) with `f_z > 0`; the
/// reprojection error is measured at `(f_x, f_y)/f_z` on the normalised image plane.
///
/// Errors: fewer than 4 points, non-finite input or `f_z ≤ 0`
/// ([`GeometryError::InvalidInput`]), collinear or
/// non-coplanar points ([`GeometryError::Degenerate`]), a start that puts points behind the
/// camera ([`GeometryError::NegativeDepth`]).
pub fn planar_pnp(
    correspondences: &[PointObservation],
    options: &PlanarPnPOptions,
) -> Result<PlanarPnP> {
    if correspondences.iter().any(|(_, f)| !(f.z > 0.0)) {
        return Err(GeometryError::InvalidInput(
            "observation with f_z <= 0 (or NaN): planar PnP needs points in front of the camera",
        ));
    }
    let points_w: Vec<Vector3<f64>> = correspondences.iter().map(|c| c.0).collect();
    let uv: Vec<Vector2<f64>> = correspondences
        .iter()
        .map(|(_, f)| Vector2::new(f.x / f.z, f.y / f.z))
        .collect();
    let (points_w, uv) = (points_w.as_slice(), uv.as_slice());
    if points_w.len() < 4 {
        return Err(GeometryError::NotEnoughData {
            needed: 4,
            got: points_w.len(),
        });
    }
    if !points_w.iter().all(|p| p.iter().all(|v| v.is_finite()))
        || !uv.iter().all(|p| p.x.is_finite() && p.y.is_finite())
    {
        return Err(GeometryError::InvalidInput("non-finite input"));
    }
    let t_wp = plane_frame(points_w, options.planarity_tolerance)?;
    let t_pw = t_wp.inverse();
    let plane_xy: Vec<Vector2<f64>> = points_w
        .iter()
        .map(|p| {
            let q = t_pw.act(p);
            Vector2::new(q.x, q.y)
        })
        .collect();
    let t_cp = pose_from_plane_homography(&zip_pairs(&plane_xy, uv))?;
    let start = t_cp.compose(&t_pw);
    let initial_rms = rms(&start, points_w, uv);
    if !initial_rms.is_finite() {
        return Err(GeometryError::NegativeDepth);
    }
    if !options.refine {
        return Ok(PlanarPnP {
            pose: start,
            initial_rms,
            rms: initial_rms,
        });
    }
    let loss: Option<Arc<dyn LossFunction>> = match options.huber {
        None => None,
        Some(a) => Some(Arc::new(HuberLoss::try_new(a).ok_or(
            GeometryError::InvalidInput("Huber scale must be finite and > 0"),
        )?)),
    };
    let w = log_so3(&start.rotation);
    let t = start.translation;
    let mut problem = Problem::new();
    let block = problem.add_parameter_block(&[w.x, w.y, w.z, t.x, t.y, t.z]);
    for (x, m) in points_w.iter().zip(uv) {
        problem
            .add_residual_block_arc(
                Arc::new(AutoDiffCostFunction::<_, 6>::new(PlanarReprojection {
                    point: *x,
                    uv: *m,
                })),
                loss.clone(),
                &[block],
            )
            .map_err(|_| GeometryError::Numerical("reprojection residual block"))?;
    }
    least_squares::solve(
        &mut problem,
        &least_squares::dense_options(&Tolerances::tight(50)),
    )?;
    let v = problem
        .parameter_values(block)
        .map_err(|_| GeometryError::Numerical("refined pose"))?;
    let pose = Se3::new(
        exp_so3(&Vector3::new(v[0], v[1], v[2])),
        Vector3::new(v[3], v[4], v[5]),
    );
    let refined = rms(&pose, points_w, uv);
    Ok(PlanarPnP {
        pose,
        initial_rms,
        rms: refined,
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn observations(pts: &[Vector3<f64>], uv: &[Vector2<f64>]) -> Vec<PointObservation> {
        pts.iter()
            .zip(uv)
            .map(|(p, m)| (*p, Vector3::new(m.x, m.y, 1.0)))
            .collect()
    }
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    fn board(rng: &mut ChaCha8Rng, tilted: bool) -> Vec<Vector3<f64>> {
        let t_wb = if tilted {
            Se3::new(
                exp_so3(&Vector3::new(0.4, -0.3, 1.1)),
                Vector3::new(0.5, -0.2, 0.3),
            )
        } else {
            Se3::identity()
        };
        let mut pts = Vec::new();
        for r in 0..6 {
            for c in 0..9 {
                let jitter = rng.random_range(-0.001..0.001);
                pts.push(t_wb.act(&Vector3::new(
                    c as f64 * 0.05 + jitter,
                    r as f64 * 0.05,
                    0.0,
                )));
            }
        }
        pts
    }

    #[test]
    fn recovers_the_pose_exactly_and_under_noise() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for k in 0..30 {
            let pts = board(&mut rng, k % 2 == 1);
            let centre = pts.iter().fold(Vector3::zeros(), |a, p| a + p) / pts.len() as f64;
            let rot = exp_so3(&Vector3::new(
                rng.random_range(-0.6..0.6),
                rng.random_range(-0.6..0.6),
                rng.random_range(-3.0..3.0),
            ));
            let t_cw = Se3::new(
                rot,
                Vector3::new(0.0, 0.0, rng.random_range(0.4..1.5)) - rot * centre,
            );
            let uv: Vec<_> = pts
                .iter()
                .map(|p| {
                    let q = t_cw.act(p);
                    Vector2::new(q.x / q.z, q.y / q.z)
                })
                .collect();
            let est = planar_pnp(&observations(&pts, &uv), &PlanarPnPOptions::default()).unwrap();
            assert!(est.pose.rotation.angle_to(&t_cw.rotation) < 1e-9);
            assert!((est.pose.translation - t_cw.translation).norm() < 1e-9);
            assert!(est.rms < 1e-12);

            let sigma = 1.0 / 500.0;
            let noise = Normal::new(0.0, sigma).unwrap();
            let noisy: Vec<_> = uv
                .iter()
                .map(|m| m + Vector2::new(noise.sample(&mut rng), noise.sample(&mut rng)))
                .collect();
            let est =
                planar_pnp(&observations(&pts, &noisy), &PlanarPnPOptions::default()).unwrap();
            assert!(est.rms <= est.initial_rms + 1e-15);
            // 2n residuals, 6 parameters: E[rms²] = σ² (2n − 6)/n; a 5σ window of the χ².
            let n = pts.len() as f64;
            let dof = 2.0 * n - 6.0;
            let chi2 = est.rms * est.rms * n / (sigma * sigma);
            assert!(
                (chi2 - dof).abs() < 5.0 * (2.0 * dof).sqrt(),
                "{chi2} vs {dof}"
            );
        }
    }

    #[test]
    fn degenerate_inputs_are_errors() {
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let pts = board(&mut rng, false);
        let uv: Vec<_> = pts.iter().map(|p| Vector2::new(p.x, p.y)).collect();
        let opts = PlanarPnPOptions::default();
        assert!(planar_pnp(&observations(&pts[..3], &uv[..3]), &opts).is_err());
        let mut behind = observations(&pts, &uv);
        behind[2].1.z = -1.0;
        assert!(matches!(
            planar_pnp(&behind, &opts),
            Err(GeometryError::InvalidInput(_))
        ));
        let mut bumpy = pts.clone();
        bumpy[7].z = 0.1;
        assert!(matches!(
            planar_pnp(&observations(&bumpy, &uv), &opts),
            Err(GeometryError::Degenerate(_))
        ));
        let line: Vec<_> = (0..6).map(|i| Vector3::new(i as f64, 0.0, 0.0)).collect();
        assert!(planar_pnp(&observations(&line, &uv[..6]), &opts).is_err());
    }
}
