//! Triangulation of a 3-D point from two or more calibrated views.
//!
//! # Conventions
//!
//! Each view `i` has a pose `T_cw,i = (R_i, t_i)` mapping world points into the camera
//! (`X_c = R_i X_w + t_i`) and an observation `f_i` — either a unit bearing or the
//! normalised homogeneous image coordinate `(x, y, 1) = K⁻¹ (u, v, 1)`; only the direction
//! matters, except for the reprojection refinement which works on the normalised image
//! plane and needs `f_i.z > 0`.
//!
//! # Methods
//!
//! * Linear DLT ([`triangulate_dlt`]): `f_i × (R_i X + t_i) = 0` gives
//!   `[f_i]ₓ [R_i | t_i] X̃ = 0` (3 rows, rank 2, per view); `X̃` is the right singular vector
//!   of the stacked `3n×4` matrix for the smallest singular value, `X = X̃_{0..3} / X̃_3`.
//! * Parallax ([`parallax_deg`]): the largest angle between two viewing rays expressed in
//!   the world, `∠(R_iᵀ f_i, R_jᵀ f_j)` (rotation-compensated, independent of `X`).
//! * Depth: `d_i = (R_i X + t_i) · f_i / |f_i|` (distance along the ray; must be > 0).
//! * Reprojection refinement ([`refine_point`]) of `½ Σ |π(R_i X + t_i) − π(f_i)|²` over the
//!   3 coordinates of `X` with the project's solver: a `factorgraph::Problem` with one
//!   Euclidean 3-D block and one [`PointReprojectionCost`] per view (2 residuals,
//!   `π(p) = (p_x/p_z, p_y/p_z)`, Jacobian `∂π/∂p · R_i`,
//!   `∂π/∂p = [[1/z, 0, −x/z²], [0, 1/z, −y/z²]]`), minimised by [`solvers::solve`]
//!   (Levenberg–Marquardt, dense QR).

use super::error::{GeometryError, Result};
use super::least_squares::{self, project_with_jacobian, Tolerances};
use super::linalg::right_singular;
use super::pose::{is_finite3, is_valid_bearing};
use factorgraph::lie::{hat, Se3};
use factorgraph::{CostFunction, Jacobians, Problem};
use nalgebra::{DMatrix, Vector2, Vector3};

/// Options of [`triangulate`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TriangulationOptions {
    /// Minimum parallax angle in degrees (default 1°); below it the depth is unobservable
    /// and [`GeometryError::InsufficientParallax`] is returned.
    pub min_parallax_deg: f64,
    /// Require positive depth in every view (default `true`).
    pub check_depth: bool,
    /// Refine the DLT point on the reprojection error ([`refine_point`], default `false`).
    pub refine: bool,
    /// Maximum number of solver iterations of the refinement (default 10).
    pub max_iterations: usize,
}

impl Default for TriangulationOptions {
    fn default() -> Self {
        Self {
            min_parallax_deg: 1.0,
            check_depth: true,
            refine: false,
            max_iterations: 10,
        }
    }
}

/// A triangulated point with its quality measures.
#[derive(Debug, Clone, PartialEq)]
pub struct TriangulatedPoint {
    /// Point in the world frame.
    pub point: Vector3<f64>,
    /// Largest parallax angle between two rays, degrees.
    pub parallax_deg: f64,
    /// Depth along each ray (same order as the views).
    pub depths: Vec<f64>,
}

fn check_views(poses: &[Se3], observations: &[Vector3<f64>]) -> Result<()> {
    if poses.len() != observations.len() {
        return Err(GeometryError::LengthMismatch {
            left: poses.len(),
            right: observations.len(),
        });
    }
    if poses.len() < 2 {
        return Err(GeometryError::NotEnoughData {
            needed: 2,
            got: poses.len(),
        });
    }
    if !observations.iter().all(is_valid_bearing) || !poses.iter().all(Se3::is_finite) {
        return Err(GeometryError::InvalidInput(
            "non-finite pose, or zero, non-finite or out-of-range observation (scale bearings to unit length)",
        ));
    }
    Ok(())
}

/// Linear (DLT) triangulation, see the module docs. Errors: fewer than 2 views, invalid
/// input, coincident camera centres (zero baseline: every point on the ray fits) or a point
/// at infinity ([`GeometryError::Degenerate`]).
pub fn triangulate_dlt(poses: &[Se3], observations: &[Vector3<f64>]) -> Result<Vector3<f64>> {
    check_views(poses, observations)?;
    let centres: Vec<Vector3<f64>> = poses.iter().map(Se3::center).collect();
    let scale = centres.iter().map(|c| c.norm()).fold(1.0, f64::max);
    let baseline = centres
        .iter()
        .map(|c| (c - centres[0]).norm())
        .fold(0.0, f64::max);
    if baseline <= 1e-12 * scale {
        return Err(GeometryError::Degenerate(
            "coincident camera centres (zero baseline)",
        ));
    }
    let mut a = DMatrix::zeros(3 * poses.len(), 4);
    for (i, (pose, f)) in poses.iter().zip(observations).enumerate() {
        let s = hat(&f.normalize());
        let sr = s * pose.rotation_matrix();
        let st = s * pose.translation;
        for r in 0..3 {
            for c in 0..3 {
                a[(3 * i + r, c)] = sr[(r, c)];
            }
            a[(3 * i + r, 3)] = st[r];
        }
    }
    let (v, _s) = right_singular(&a)?;
    let xh = v.column(3);
    let xyz = Vector3::new(xh[0], xh[1], xh[2]);
    if xh[3].abs() <= 1e-12 * xyz.norm() {
        return Err(GeometryError::Degenerate("point at infinity"));
    }
    Ok(xyz / xh[3])
}

/// Largest angle (degrees) between two viewing rays expressed in the world frame,
/// `max_{i<j} ∠(R_iᵀ f_i, R_jᵀ f_j)`.
pub fn parallax_deg(poses: &[Se3], observations: &[Vector3<f64>]) -> f64 {
    let rays: Vec<Vector3<f64>> = poses
        .iter()
        .zip(observations)
        .map(|(p, f)| p.rotation.inverse_transform_vector(&f.normalize()))
        .collect();
    let mut best: f64 = 0.0;
    for i in 0..rays.len() {
        for j in i + 1..rays.len() {
            let ang = rays[i].cross(&rays[j]).norm().atan2(rays[i].dot(&rays[j]));
            best = best.max(ang);
        }
    }
    best.to_degrees()
}

/// Depth of `point` along the ray `f` of the camera `pose`: `(R X + t) · f / |f|`.
pub fn depth_along_ray(pose: &Se3, observation: &Vector3<f64>, point: &Vector3<f64>) -> f64 {
    pose.transform_point(point).dot(&observation.normalize())
}

/// DLT triangulation with parallax and cheirality checks and optional reprojection
/// refinement (skipped, with `check_depth: false`, for a point behind a camera). Errors:
/// [`GeometryError::InsufficientParallax`] if the parallax is below
/// `options.min_parallax_deg`, [`GeometryError::NegativeDepth`] if `check_depth` and the
/// point is behind a camera, plus the errors of [`triangulate_dlt`] / [`refine_point`].
pub fn triangulate(
    poses: &[Se3],
    observations: &[Vector3<f64>],
    options: &TriangulationOptions,
) -> Result<TriangulatedPoint> {
    check_views(poses, observations)?;
    let parallax = parallax_deg(poses, observations);
    if parallax < options.min_parallax_deg {
        return Err(GeometryError::InsufficientParallax {
            parallax_deg: parallax,
            min_parallax_deg: options.min_parallax_deg,
        });
    }
    let mut point = triangulate_dlt(poses, observations)?;
    let depths_of = |p: &Vector3<f64>| -> Vec<f64> {
        poses
            .iter()
            .zip(observations)
            .map(|(pose, f)| depth_along_ray(pose, f, p))
            .collect()
    };
    if options.check_depth && depths_of(&point).iter().any(|d| *d <= 0.0) {
        return Err(GeometryError::NegativeDepth);
    }
    // The reprojection error is not defined for a point behind a camera: without the depth
    // check such a DLT point is returned unrefined instead of failing.
    let in_front = depths_of(&point).iter().all(|d| *d > 0.0);
    if options.refine && in_front {
        point = refine_point(poses, observations, &point, options.max_iterations)?;
    }
    let depths = depths_of(&point);
    if options.check_depth && depths.iter().any(|d| *d <= 0.0) {
        return Err(GeometryError::NegativeDepth);
    }
    Ok(TriangulatedPoint {
        point,
        parallax_deg: parallax,
        depths,
    })
}

/// Reprojection residual of a world point `X` (a Euclidean block of size 3) in one camera
/// `T_cw = (R, t)`: `r = π(R X + t) − uv` (2 residuals) with the Jacobian `∂π/∂p · R` (2×3,
/// see the module docs). Not evaluable (returns `false`) when the point is not in front of
/// the camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointReprojectionCost {
    /// The camera pose `T_cw`.
    pub pose: Se3,
    /// The observation on the normalised image plane.
    pub uv: Vector2<f64>,
}

impl CostFunction for PointReprojectionCost {
    fn num_residuals(&self) -> usize {
        2
    }

    fn parameter_block_sizes(&self) -> &[usize] {
        &[3]
    }

    fn evaluate(
        &self,
        parameters: &[&[f64]],
        residuals: &mut [f64],
        jacobians: Option<Jacobians<'_, '_>>,
    ) -> bool {
        let Some(&[x, y, z]) = parameters.first().and_then(|p| p.get(..3)) else {
            return false;
        };
        let p = self.pose.transform_point(&Vector3::new(x, y, z));
        let Some((uv, d_pi)) = project_with_jacobian(&p) else {
            return false;
        };
        residuals[0] = uv.x - self.uv.x;
        residuals[1] = uv.y - self.uv.y;
        if let Some(j) = jacobians.and_then(|j| j.get_mut(0)?.as_deref_mut()) {
            let jx = d_pi * self.pose.rotation_matrix();
            for row in 0..2 {
                for c in 0..3 {
                    j[3 * row + c] = jx[(row, c)];
                }
            }
        }
        true
    }
}

/// Refinement of a point minimising the normalised-plane reprojection error with
/// [`solvers::solve`] (see module docs), at most `max_iterations` solver iterations; steps
/// that increase the cost or move the point behind a camera are rejected by the solver.
///
/// Errors: observations with `z ≤ 0` ([`GeometryError::InvalidInput`]), the initial point
/// behind a camera ([`GeometryError::NegativeDepth`]), a non-finite initial point
/// ([`GeometryError::InvalidInput`]) or a solver failure ([`GeometryError::Numerical`]).
pub fn refine_point(
    poses: &[Se3],
    observations: &[Vector3<f64>],
    initial: &Vector3<f64>,
    max_iterations: usize,
) -> Result<Vector3<f64>> {
    check_views(poses, observations)?;
    if observations.iter().any(|f| f.z <= 0.0) {
        return Err(GeometryError::InvalidInput(
            "reprojection refinement needs observations with z > 0",
        ));
    }
    if !is_finite3(initial) {
        return Err(GeometryError::InvalidInput("non-finite initial point"));
    }
    if poses.iter().any(|p| p.transform_point(initial).z <= 0.0) {
        return Err(GeometryError::NegativeDepth);
    }
    let mut problem = Problem::new();
    let block = problem.add_parameter_block(initial.as_slice());
    for (pose, f) in poses.iter().zip(observations) {
        let cost = PointReprojectionCost {
            pose: *pose,
            uv: Vector2::new(f.x / f.z, f.y / f.z),
        };
        problem
            .add_residual_block(cost, None, &[block])
            .map_err(|_| GeometryError::Numerical("reprojection residual block"))?;
    }
    let tolerances = Tolerances {
        parameter: 1e-14,
        ..Tolerances::tight(max_iterations)
    };
    let summary = least_squares::solve(&mut problem, &least_squares::dense_options(&tolerances))?;
    if !summary.is_solution_usable() {
        return Err(GeometryError::Numerical("point refinement failed"));
    }
    match problem.parameter_values(block) {
        Ok(&[x, y, z]) => Ok(Vector3::new(x, y, z)),
        _ => Err(GeometryError::Numerical("refined point not readable")),
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::super::test_util::{observe, random_camera, rng, scene_points};
    use super::*;
    use nalgebra::Matrix3;

    #[test]
    fn dlt_recovers_point_noise_free_two_and_many_views() {
        let mut r = rng(31);
        let mut tested = 0;
        for n_views in [2usize, 5] {
            for _ in 0..20 {
                let x = scene_points(&mut r, 1)[0];
                let poses: Vec<Se3> = (0..n_views).map(|_| random_camera(&mut r)).collect();
                let obs: Vec<_> = poses.iter().map(|p| observe(&mut r, p, &x, 0.0)).collect();
                let t = triangulate(
                    &poses,
                    &obs,
                    &TriangulationOptions {
                        min_parallax_deg: 0.5,
                        ..Default::default()
                    },
                );
                let t = match t {
                    Ok(t) => t,
                    Err(GeometryError::InsufficientParallax { .. }) => continue,
                    Err(e) => panic!("{e}"),
                };
                assert!(
                    (t.point - x).norm() < 1e-9 * x.norm(),
                    "{}",
                    (t.point - x).norm()
                );
                assert!(t.depths.iter().all(|d| *d > 0.0));
                let refined = refine_point(&poses, &obs, &t.point, 5).unwrap();
                assert!((refined - x).norm() < 1e-9 * x.norm());
                tested += 1;
            }
        }
        assert!(tested >= 30, "{tested}");
    }

    /// Fisher information of a point seen by calibrated cameras with isotropic noise `σ` on
    /// both normalised coordinates: `I = Σ_c J_cᵀ J_c / σ²`, `J_c = ∂π(R_c X + t_c)/∂X =
    /// [[1/z, 0, −x/z²], [0, 1/z, −y/z²]] R_c` (written out here, independent of the code).
    fn point_information(poses: &[Se3], x: &Vector3<f64>, sigma: f64) -> Matrix3<f64> {
        let mut info = Matrix3::zeros();
        for pose in poses {
            let p = pose.transform_point(x);
            let dpi = nalgebra::Matrix2x3::new(
                1.0 / p.z,
                0.0,
                -p.x / (p.z * p.z),
                0.0,
                1.0 / p.z,
                -p.y / (p.z * p.z),
            );
            let j = dpi * pose.rotation_matrix();
            info += j.transpose() * j / (sigma * sigma);
        }
        info
    }

    #[test]
    fn triangulation_error_matches_the_cramer_rao_bound() {
        use factorgraph::stats::chi2_quantile;
        let trials = 300;
        let mut means = Vec::new();
        for sigma in [0.002, 0.004] {
            let mut r = rng(32);
            let (mut chi2_dlt, mut chi2_gn, mut e_dlt, mut e_gn) = (0.0, 0.0, 0.0, 0.0);
            for _ in 0..trials {
                let x = scene_points(&mut r, 1)[0];
                // Wide baseline stereo-like rig: cameras 2 m apart, looking at the scene.
                let poses = [
                    Se3::from_matrix_parts(Matrix3::identity(), Vector3::new(1.0, 0.0, 0.0)),
                    Se3::from_matrix_parts(Matrix3::identity(), Vector3::new(-1.0, 0.0, 0.0)),
                    Se3::from_matrix_parts(Matrix3::identity(), Vector3::new(0.0, 1.0, 0.0)),
                ];
                let obs: Vec<_> = poses
                    .iter()
                    .map(|p| observe(&mut r, p, &x, sigma))
                    .collect();
                let opts = TriangulationOptions {
                    refine: false,
                    ..Default::default()
                };
                let dlt = triangulate(&poses, &obs, &opts).unwrap();
                let gn = triangulate(
                    &poses,
                    &obs,
                    &TriangulationOptions {
                        refine: true,
                        ..opts
                    },
                )
                .unwrap();
                let info = point_information(&poses, &x, sigma);
                let (d, g) = (dlt.point - x, gn.point - x);
                chi2_dlt += (d.transpose() * info * d)[0];
                chi2_gn += (g.transpose() * info * g)[0];
                e_dlt += d.norm();
                e_gn += g.norm();
            }
            let k = 3 * trials;
            println!(
                "MEASURE triangulation σ={sigma}: χ²/k dlt {:.4} gn {:.4}, mean err dlt {:.3e} gn {:.3e} m",
                chi2_dlt / k as f64,
                chi2_gn / k as f64,
                e_dlt / trials as f64,
                e_gn / trials as f64
            );
            // The Gauss–Newton point is the maximum-likelihood estimate: to first order its
            // error e has covariance I⁻¹, so Σ eᵀ I e over the trials is χ² with 3·trials
            // degrees of freedom. Two-sided 99.8 % window from the χ² quantiles (the
            // second-order bias at σ·depth/baseline ≤ 1.6 % is far inside it).
            let (lo, hi) = (chi2_quantile(k, 0.001), chi2_quantile(k, 0.999));
            assert!(
                chi2_gn > lo && chi2_gn < hi,
                "GN χ² {chi2_gn} not in [{lo}, {hi}]"
            );
            // The DLT is unbiased to first order too, so it cannot beat the Cramér–Rao bound
            // (same lower quantile). Upper bound: the algebraic error weights the views by
            // depth, which varies by < 2× here; a correct DLT stays within 10 % of the bound
            // (measured 1.00–1.02 with the seeds here) and any error in its maths (a wrong
            // row, a missing normalisation) costs far more.
            assert!(
                chi2_dlt > lo && chi2_dlt < 1.1 * hi,
                "DLT χ² {chi2_dlt} (GN {chi2_gn})"
            );
            assert!(chi2_gn <= chi2_dlt * 1.01, "GN {chi2_gn} DLT {chi2_dlt}");
            means.push(e_dlt / trials as f64);
        }
        // The error is linear in the noise: doubling σ doubles the mean error (to first order,
        // the same noise draws scaled: the seed is reused; second-order terms are ~σ·depth/baseline).
        let ratio = means[1] / means[0];
        assert!((ratio - 2.0).abs() < 0.05, "{means:?}");
    }

    #[test]
    fn triangulation_reports_degenerate_cases() {
        let x = Vector3::new(0.3, -0.2, 5.0);
        let mut r = rng(33);
        // Zero baseline: two cameras at the same centre, different orientation.
        let p1 = Se3::identity();
        let rot = factorgraph::lie::exp_so3_matrix(&Vector3::new(0.0, 0.1, 0.0));
        let p2 = Se3::from_matrix_parts(rot, Vector3::zeros());
        let obs = [observe(&mut r, &p1, &x, 0.0), observe(&mut r, &p2, &x, 0.0)];
        match triangulate(&[p1, p2], &obs, &TriangulationOptions::default()) {
            Err(GeometryError::InsufficientParallax { parallax_deg, .. }) => {
                assert!(parallax_deg < 1e-6)
            }
            other => panic!("{other:?}"),
        }
        // Rays that intersect behind the cameras.
        let q1 = Se3::from_matrix_parts(Matrix3::identity(), Vector3::new(0.5, 0.0, 0.0));
        let q2 = Se3::from_matrix_parts(Matrix3::identity(), Vector3::new(-0.5, 0.0, 0.0));
        let behind = Vector3::new(0.0, 0.0, -5.0);
        let fb = [
            q1.transform_point(&behind) * -1.0,
            q2.transform_point(&behind) * -1.0,
        ];
        assert_eq!(
            triangulate(&[q1, q2], &fb, &TriangulationOptions::default()),
            Err(GeometryError::NegativeDepth)
        );
        assert!(matches!(
            triangulate_dlt(&[p1], &obs[..1]),
            Err(GeometryError::NotEnoughData { .. })
        ));
        assert!(matches!(
            triangulate_dlt(&[p1, p2], &obs[..1]),
            Err(GeometryError::LengthMismatch { .. })
        ));
    }

    #[test]
    fn point_reprojection_cost_jacobians_match_numeric() {
        use factorgraph::manifold::Euclidean;
        use factorgraph::testing::check_cost_function_jacobians;
        use factorgraph::Manifold;
        let mut r = rng(34);
        let space = Euclidean::new(3);
        for _ in 0..10 {
            let pose = random_camera(&mut r);
            let x = scene_points(&mut r, 1)[0];
            let f = observe(&mut r, &pose, &x, 0.01);
            let cost = PointReprojectionCost {
                pose,
                uv: Vector2::new(f.x, f.y),
            };
            let report = check_cost_function_jacobians(
                &cost,
                &[Some(&space as &dyn Manifold)],
                &[x.as_slice()],
                1e-7,
            );
            assert!(report.ok, "{report}");
        }
        let cost = PointReprojectionCost {
            pose: Se3::identity(),
            uv: Vector2::zeros(),
        };
        assert!(!cost.evaluate(&[&[0.0, 0.0, -1.0]], &mut [0.0; 2], None));
        // Refinement input errors.
        let poses = [
            Se3::identity(),
            Se3::from_matrix_parts(Matrix3::identity(), Vector3::x()),
        ];
        let obs = [Vector3::new(0.0, 0.0, 1.0), Vector3::new(0.2, 0.0, 1.0)];
        assert_eq!(
            refine_point(&poses, &obs, &Vector3::new(0.0, 0.0, -5.0), 5),
            Err(GeometryError::NegativeDepth)
        );
        assert!(matches!(
            refine_point(&poses, &obs, &Vector3::new(f64::NAN, 0.0, 5.0), 5),
            Err(GeometryError::InvalidInput(_))
        ));
    }
}
