//! Refinement of a camera pose `T_cw` minimising the reprojection error on the normalised
//! image plane, solved with the project's solver (`factorgraph` + `solvers`).
//!
//! # Problem
//!
//! One parameter block, `T_cw` stored `[t_cw, q_cw]` (`q` an `[x, y, z, w]` unit
//! quaternion) on [`Se3Manifold::decoupled`](factorgraph::manifold::Se3Manifold::decoupled) (`t ⊞ δt = t + δt`, `q ⊞ δθ = q ⊗ Exp(δθ)`), and
//! one residual block per point ([`PoseReprojectionCost`], 2 residuals, analytic Jacobians in
//! the 6-dimensional tangent space), optionally with a Huber loss:
//!
//! ```text
//! cost(T) = ½ Σ_i ρ(|π(R X_i + t) − π(f_i)|²),   π(p) = (p_x/p_z, p_y/p_z)
//! ∂(R X + t)/∂δt = I,   ∂(R X + t)/∂δθ = −R [X]ₓ              (at δ = 0)
//! ∂r/∂δ = ∂π/∂p · [I | −R [X]ₓ],   ∂π/∂p = [[1/z, 0, −x/z²], [0, 1/z, −y/z²]]
//! ```
//!
//! The problem is minimised by [`solvers::solve`] (Levenberg–Marquardt, dense QR); a step that
//! puts a point behind the camera cannot be evaluated and is rejected by the solver.

use super::correspondences::{split, PointObservation};
use super::error::{GeometryError, Result};
use super::least_squares::{self, project_with_jacobian, Tolerances};
use super::pose::is_finite3;
use factorgraph::lie::{hat, Se3};
use factorgraph::loss::HuberLoss;
use factorgraph::value::BlockValue;
use factorgraph::{CostFunction, Jacobians, LossFunction, Problem};
use nalgebra::{Vector2, Vector3};
use std::sync::Arc;

/// Options of [`refine_pose`]; they map onto [`solvers::Options`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RefineOptions {
    /// Maximum number of solver iterations (default 50).
    pub max_iterations: usize,
    /// Initial Marquardt damping `μ₀ > 0` (default 1e-4); the solver's initial trust-region
    /// radius is `1/μ₀`.
    pub initial_damping: f64,
    /// Converged when `‖δ‖ ≤ step_tolerance (‖x‖ + step_tolerance)` (default 1e-12; the
    /// solver's `parameter_tolerance`).
    pub step_tolerance: f64,
    /// Converged when the relative cost decrease is below this (default 1e-14; the solver's
    /// `function_tolerance`).
    pub cost_tolerance: f64,
    /// Converged when the gradient max norm `‖Jᵀr‖∞` is below this (default 1e-16).
    pub gradient_tolerance: f64,
    /// Huber scale `a > 0` of a robust loss on each point's residual norm (normalised image
    /// units, e.g. `2/f` for 2 px), or `None` (default) for plain least squares.
    pub loss: Option<f64>,
}

impl Default for RefineOptions {
    fn default() -> Self {
        let tight = Tolerances::tight(50);
        Self {
            max_iterations: tight.max_iterations,
            initial_damping: 1.0 / tight.initial_radius,
            step_tolerance: tight.parameter,
            cost_tolerance: tight.function,
            gradient_tolerance: tight.gradient,
            loss: None,
        }
    }
}

/// Result of [`refine_pose`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseRefinement {
    /// Refined `T_cw`.
    pub pose: Se3,
    /// RMS reprojection error (normalised image units) of the initial pose.
    pub initial_rms: f64,
    /// RMS reprojection error (normalised image units) of the refined pose.
    pub rms: f64,
    /// Number of solver iterations performed.
    pub iterations: usize,
    /// `true` if the solver stopped on a tolerance ([`solvers::Termination::Convergence`]).
    pub converged: bool,
}

/// Reprojection error `|π(R X + t) − π(f)|` on the normalised image plane; `+∞` if the point
/// or the observation is not in front of the camera (`z ≤ 0`).
pub fn reprojection_error(pose: &Se3, point_w: &Vector3<f64>, observation: &Vector3<f64>) -> f64 {
    let p = pose.transform_point(point_w);
    if p.z <= 0.0 || observation.z <= 0.0 {
        return f64::INFINITY;
    }
    let d = Vector2::new(
        p.x / p.z - observation.x / observation.z,
        p.y / p.z - observation.y / observation.z,
    );
    d.norm()
}

/// Reprojection residual of one world point in the camera `T_cw`, for a block `[t_cw, q_cw]`
/// (`q` stored `[x, y, z, w]`) on [`Se3Manifold::decoupled`](factorgraph::manifold::Se3Manifold::decoupled):
/// `r = π(R X + t) − uv` (2 residuals), Jacobian in the tangent space `[δt, δθ]` (2×6, see the
/// module docs). Not evaluable (returns `false`) when the point is not in front of the camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseReprojectionCost {
    /// The world point `X`.
    pub point_w: Vector3<f64>,
    /// The observation on the normalised image plane.
    pub uv: Vector2<f64>,
}

impl CostFunction for PoseReprojectionCost {
    fn num_residuals(&self) -> usize {
        2
    }

    fn parameter_block_sizes(&self) -> &[usize] {
        &[7]
    }

    fn tangent_sizes(&self) -> Option<&[usize]> {
        Some(&[6])
    }

    fn evaluate(
        &self,
        parameters: &[&[f64]],
        residuals: &mut [f64],
        jacobians: Option<Jacobians<'_, '_>>,
    ) -> bool {
        let Some(pose) = parameters.first().and_then(|x| Se3::read(x).ok()) else {
            return false;
        };
        let Some((uv, d_pi)) = project_with_jacobian(&pose.transform_point(&self.point_w)) else {
            return false;
        };
        let r = uv - self.uv;
        residuals[0] = r.x;
        residuals[1] = r.y;
        if let Some(j) = jacobians.and_then(|j| j.get_mut(0)?.as_deref_mut()) {
            // ∂p/∂δt = I (world-frame translation step), ∂p/∂δθ = −R [X]ₓ.
            let j_t = d_pi;
            let j_theta = -(d_pi * pose.rotation_matrix() * hat(&self.point_w));
            for row in 0..2 {
                for c in 0..3 {
                    j[6 * row + c] = j_t[(row, c)];
                    j[6 * row + 3 + c] = j_theta[(row, c)];
                }
            }
        }
        true
    }
}

/// Sum of squared reprojection errors, `None` if a point is not in front of the camera.
fn total_cost(pose: &Se3, pw: &[Vector3<f64>], uv: &[Vector2<f64>]) -> Option<f64> {
    let mut c = 0.0;
    for (x, m) in pw.iter().zip(uv) {
        let p = pose.transform_point(x);
        if p.z <= 0.0 {
            return None;
        }
        c += (Vector2::new(p.x / p.z, p.y / p.z) - m).norm_squared();
    }
    Some(c)
}

/// Refines `initial` (`T_cw`) on the reprojection error of `n ≥ 3` correspondences
/// [`PointObservation`] `(X_w, f)` of world points and their observations (bearings or
/// normalised coordinates with `z > 0`), with [`solvers::solve`] (see the module docs).
///
/// Errors: fewer than 3 points, non-finite input, observations with
/// `z ≤ 0` or an invalid option ([`GeometryError::InvalidInput`]), a point behind the initial
/// camera ([`GeometryError::NegativeDepth`]).
pub fn refine_pose(
    correspondences: &[PointObservation],
    initial: &Se3,
    options: &RefineOptions,
) -> Result<PoseRefinement> {
    let (points_w, observations) = split(correspondences);
    let (points_w, observations) = (points_w.as_slice(), observations.as_slice());
    if points_w.len() < 3 {
        return Err(GeometryError::NotEnoughData {
            needed: 3,
            got: points_w.len(),
        });
    }
    if !points_w.iter().chain(observations).all(is_finite3)
        || observations.iter().any(|f| f.z <= 0.0)
    {
        return Err(GeometryError::InvalidInput(
            "non-finite input or observation with z <= 0",
        ));
    }
    if !(options.initial_damping > 0.0 && options.initial_damping.is_finite()) {
        return Err(GeometryError::InvalidInput(
            "initial damping must be finite and > 0",
        ));
    }
    let loss: Option<Arc<dyn LossFunction>> = match options.loss {
        None => None,
        Some(a) => Some(Arc::new(HuberLoss::try_new(a).ok_or(
            GeometryError::InvalidInput("Huber scale must be finite and > 0"),
        )?)),
    };
    let uv: Vec<Vector2<f64>> = observations
        .iter()
        .map(|f| Vector2::new(f.x / f.z, f.y / f.z))
        .collect();
    let n = points_w.len() as f64;
    let initial_cost = total_cost(initial, points_w, &uv).ok_or(GeometryError::NegativeDepth)?;

    let mut problem = Problem::new();
    let block = problem
        .add_value(initial)
        .map_err(|_| GeometryError::Numerical("pose block"))?;
    for (x, m) in points_w.iter().zip(&uv) {
        let cost = PoseReprojectionCost {
            point_w: *x,
            uv: *m,
        };
        problem
            .add_residual_block_arc(Arc::new(cost), loss.clone(), &[block])
            .map_err(|_| GeometryError::Numerical("reprojection residual block"))?;
    }
    let tolerances = Tolerances {
        max_iterations: options.max_iterations,
        function: options.cost_tolerance,
        parameter: options.step_tolerance,
        gradient: options.gradient_tolerance,
        initial_radius: 1.0 / options.initial_damping,
    };
    let summary = least_squares::solve(&mut problem, &least_squares::dense_options(&tolerances))?;
    let pose = problem
        .value::<Se3>(block)
        .map_err(|_| GeometryError::Numerical("refined pose not readable"))?;
    let cost = total_cost(&pose, points_w, &uv).ok_or(GeometryError::NegativeDepth)?;
    Ok(PoseRefinement {
        pose,
        initial_rms: (initial_cost / n).sqrt(),
        rms: (cost / n).sqrt(),
        iterations: summary.num_iterations(),
        converged: least_squares::converged(&summary),
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::super::correspondences::zip;
    use super::super::test_util::{observe, random_camera, rng, scene_points};
    use super::*;
    use factorgraph::lie::{exp_so3_matrix, rotation_angle};
    use rand::Rng;

    #[test]
    fn lm_converges_from_perturbed_pose() {
        let mut errs = Vec::new();
        for sigma in [0.0, 0.002, 0.004] {
            // Same scenes and noise pattern for every σ: the error should scale with σ.
            let mut r = rng(81);
            let mut acc = 0.0;
            for _ in 0..20 {
                let cam = random_camera(&mut r);
                let pw = scene_points(&mut r, 50);
                let f: Vec<_> = pw.iter().map(|p| observe(&mut r, &cam, p, sigma)).collect();
                let init = Se3::from_matrix_parts(
                    exp_so3_matrix(&Vector3::new(0.05, -0.04, 0.03)) * cam.rotation_matrix(),
                    cam.translation + Vector3::new(0.2, -0.1, 0.3),
                );
                let res = refine_pose(&zip(&pw, &f), &init, &RefineOptions::default()).unwrap();
                assert!(res.converged && res.rms <= res.initial_rms);
                let e = rotation_angle(
                    &(res.pose.rotation_matrix().transpose() * cam.rotation_matrix()),
                ) + (res.pose.translation - cam.translation).norm();
                if sigma == 0.0 {
                    assert!(e < 1e-10, "{e}");
                    assert!(res.rms < 1e-12);
                } else {
                    // Residual RMS ≈ σ·√2·√(1 − 6/(2n)) for 2-D noise.
                    assert!(
                        res.rms > 0.8 * sigma && res.rms < 1.7 * sigma,
                        "{} {sigma}",
                        res.rms
                    );
                }
                acc += e;
            }
            errs.push(acc / 20.0);
        }
        println!("MEASURE lm err sigma 0/0.002/0.004: {errs:?}");
        let ratio = errs[2] / errs[1];
        assert!(ratio > 1.6 && ratio < 2.5, "{errs:?}");
    }

    #[test]
    fn lm_rejects_bad_input() {
        let pw = [Vector3::new(0.0, 0.0, 5.0), Vector3::new(1.0, 0.0, 5.0)];
        let f = [Vector3::new(0.0, 0.0, 1.0), Vector3::new(0.2, 0.0, 1.0)];
        assert!(matches!(
            refine_pose(&zip(&pw, &f), &Se3::identity(), &RefineOptions::default()),
            Err(GeometryError::NotEnoughData { .. })
        ));
        let pw3 = [pw[0], pw[1], Vector3::new(0.0, 0.0, -5.0)];
        let f3 = [f[0], f[1], Vector3::new(0.0, 0.0, 1.0)];
        assert_eq!(
            refine_pose(&zip(&pw3, &f3), &Se3::identity(), &RefineOptions::default()),
            Err(GeometryError::NegativeDepth)
        );
    }

    #[test]
    fn reprojection_cost_jacobians_match_numeric_on_se3() {
        use factorgraph::testing::check_cost_function_jacobians;
        use factorgraph::Manifold;
        let mut r = rng(84);
        let manifold = factorgraph::manifold::Se3Manifold::decoupled();
        for _ in 0..10 {
            let cam = random_camera(&mut r);
            let x = scene_points(&mut r, 1)[0];
            let f = observe(&mut r, &cam, &x, 0.01);
            let cost = PoseReprojectionCost {
                point_w: x,
                uv: Vector2::new(f.x, f.y),
            };
            let storage = cam.to_storage();
            let report = check_cost_function_jacobians(
                &cost,
                &[Some(&manifold as &dyn Manifold)],
                &[&storage],
                1e-7,
            );
            assert!(report.ok, "{report}");
        }
        // Behind the camera: not evaluable.
        let cost = PoseReprojectionCost {
            point_w: Vector3::new(0.0, 0.0, -1.0),
            uv: Vector2::zeros(),
        };
        let mut res = [0.0; 2];
        assert!(!cost.evaluate(&[&Se3::identity().to_storage()], &mut res, None));
    }

    #[test]
    fn huber_loss_resists_outliers() {
        let mut r = rng(85);
        let (mut e_l2, mut e_huber) = (0.0, 0.0);
        for _ in 0..10 {
            let cam = random_camera(&mut r);
            let pw = scene_points(&mut r, 60);
            let mut f: Vec<_> = pw.iter().map(|p| observe(&mut r, &cam, p, 0.002)).collect();
            // 10 % gross outliers (≈ 25–50 px at f = 500).
            for fi in f.iter_mut().step_by(10) {
                fi.x += 0.05 + 0.05 * r.random_range(0.0..1.0);
            }
            let init = Se3::from_matrix_parts(
                exp_so3_matrix(&Vector3::new(0.02, -0.01, 0.01)) * cam.rotation_matrix(),
                cam.translation + Vector3::new(0.05, -0.05, 0.1),
            );
            let l2 = refine_pose(&zip(&pw, &f), &init, &RefineOptions::default()).unwrap();
            let huber = refine_pose(
                &zip(&pw, &f),
                &init,
                &RefineOptions {
                    loss: Some(0.004),
                    ..Default::default()
                },
            )
            .unwrap();
            assert!(huber.converged);
            let err = |p: &Se3| {
                rotation_angle(&(p.rotation_matrix().transpose() * cam.rotation_matrix()))
                    + (p.translation - cam.translation).norm()
            };
            e_l2 += err(&l2.pose);
            e_huber += err(&huber.pose);
        }
        println!("MEASURE pose refinement with 10% outliers (l2, huber) err: {e_l2} {e_huber}");
        assert!(e_huber < 0.5 * e_l2, "{e_l2} {e_huber}");
        let pw = scene_points(&mut r, 5);
        let f: Vec<_> = pw
            .iter()
            .map(|p| observe(&mut r, &Se3::identity(), p, 0.0))
            .collect();
        for bad in [
            RefineOptions {
                loss: Some(-1.0),
                ..Default::default()
            },
            RefineOptions {
                initial_damping: 0.0,
                ..Default::default()
            },
        ] {
            assert!(matches!(
                refine_pose(&zip(&pw, &f), &Se3::identity(), &bad),
                Err(GeometryError::InvalidInput(_))
            ));
        }
    }
}
