//! Levenberg–Marquardt refinement of a camera pose `T_cw` on SE(3) (right perturbation)
//! minimising the reprojection error on the normalised image plane.
//!
//! ```text
//! cost(T) = Σ_i |π(R X_i + t) − π(f_i)|²,   π(p) = (p_x/p_z, p_y/p_z)
//! T ⊞ δ = T · Exp(δ),  δ = (ρ, φ) ∈ ℝ⁶          (see Pose::retract_right)
//! ∂(R X + t)/∂ρ = R,   ∂(R X + t)/∂φ = −R [X]ₓ   (at δ = 0)
//! (JᵀJ + μ diag(JᵀJ)) δ = −Jᵀ r                   (Marquardt damping)
//! ```
//!
//! A step is accepted when it lowers the cost (then `μ ← μ/10`), otherwise `μ ← 10 μ`.

use super::error::{GeometryError, Result};
use super::pose::{is_finite3, skew, Pose};
use nalgebra::{Matrix2x3, Matrix6, SMatrix, Vector2, Vector3, Vector6};

/// Options of [`refine_pose`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RefineOptions {
    /// Maximum number of LM iterations (default 50).
    pub max_iterations: usize,
    /// Initial Marquardt damping `μ` (default 1e-4).
    pub initial_damping: f64,
    /// Converged when the step norm is below this (default 1e-12).
    pub step_tolerance: f64,
    /// Converged when the relative cost decrease is below this (default 1e-14).
    pub cost_tolerance: f64,
}

impl Default for RefineOptions {
    fn default() -> Self {
        Self {
            max_iterations: 50,
            initial_damping: 1e-4,
            step_tolerance: 1e-12,
            cost_tolerance: 1e-14,
        }
    }
}

/// Result of [`refine_pose`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseRefinement {
    /// Refined `T_cw`.
    pub pose: Pose,
    /// RMS reprojection error (normalised image units) of the initial pose.
    pub initial_rms: f64,
    /// RMS reprojection error (normalised image units) of the refined pose.
    pub rms: f64,
    /// Number of LM iterations performed.
    pub iterations: usize,
    /// `true` if a tolerance was met before `max_iterations`.
    pub converged: bool,
}

/// Reprojection error `|π(R X + t) − π(f)|` on the normalised image plane; `+∞` if the point
/// or the observation is not in front of the camera (`z ≤ 0`).
pub fn reprojection_error(pose: &Pose, point_w: &Vector3<f64>, observation: &Vector3<f64>) -> f64 {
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

fn total_cost(pose: &Pose, pw: &[Vector3<f64>], uv: &[Vector2<f64>]) -> Option<f64> {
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

/// Refines `initial` (`T_cw`) by LM on the reprojection error of `n ≥ 3` world points
/// `points_w` observed as `observations` (bearings or normalised coordinates with `z > 0`).
///
/// Errors: fewer than 3 points, length mismatch, non-finite input or observations with
/// `z ≤ 0` ([`GeometryError::InvalidInput`]), a point behind the initial camera
/// ([`GeometryError::NegativeDepth`]).
pub fn refine_pose(
    points_w: &[Vector3<f64>],
    observations: &[Vector3<f64>],
    initial: &Pose,
    options: &RefineOptions,
) -> Result<PoseRefinement> {
    if points_w.len() != observations.len() {
        return Err(GeometryError::LengthMismatch {
            left: points_w.len(),
            right: observations.len(),
        });
    }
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
    let uv: Vec<Vector2<f64>> = observations
        .iter()
        .map(|f| Vector2::new(f.x / f.z, f.y / f.z))
        .collect();
    let n = points_w.len() as f64;
    let mut pose = *initial;
    let mut cost = total_cost(&pose, points_w, &uv).ok_or(GeometryError::NegativeDepth)?;
    let initial_rms = (cost / n).sqrt();
    let mut mu = options.initial_damping;
    let mut converged = false;
    let mut iterations = 0;
    while iterations < options.max_iterations {
        iterations += 1;
        if cost <= 1e-30 {
            converged = true;
            break;
        }
        let mut h = Matrix6::zeros();
        let mut g = Vector6::zeros();
        for (x, m) in points_w.iter().zip(&uv) {
            let p = pose.transform_point(x);
            let iz = 1.0 / p.z;
            let r = Vector2::new(p.x * iz, p.y * iz) - m;
            let dpi = Matrix2x3::new(iz, 0.0, -p.x * iz * iz, 0.0, iz, -p.y * iz * iz);
            let jr = dpi * pose.rotation;
            let jphi = -(jr * skew(x));
            let mut j = SMatrix::<f64, 2, 6>::zeros();
            j.fixed_view_mut::<2, 3>(0, 0).copy_from(&jr);
            j.fixed_view_mut::<2, 3>(0, 3).copy_from(&jphi);
            h += j.transpose() * j;
            g += j.transpose() * r;
        }
        let mut improved = false;
        while mu < 1e12 {
            let mut damped = h;
            for k in 0..6 {
                damped[(k, k)] += mu * h[(k, k)].max(1e-12);
            }
            let Some(chol) = damped.cholesky() else {
                mu *= 10.0;
                continue;
            };
            let delta = -chol.solve(&g);
            let rho = Vector3::new(delta[0], delta[1], delta[2]);
            let phi = Vector3::new(delta[3], delta[4], delta[5]);
            let candidate = pose.retract_right(&rho, &phi);
            match total_cost(&candidate, points_w, &uv) {
                Some(c) if c < cost => {
                    let rel = (cost - c) / cost;
                    pose = candidate;
                    cost = c;
                    mu = (mu / 10.0).max(1e-12);
                    improved = true;
                    if delta.norm() <= options.step_tolerance || rel <= options.cost_tolerance {
                        converged = true;
                    }
                    break;
                }
                _ => {
                    if delta.norm() <= options.step_tolerance {
                        // No representable improvement left: at the minimum.
                        converged = true;
                        break;
                    }
                    mu *= 10.0;
                }
            }
        }
        if converged || !improved {
            converged = converged || !improved;
            break;
        }
    }
    Ok(PoseRefinement {
        pose,
        initial_rms,
        rms: (cost / n).sqrt(),
        iterations,
        converged,
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::super::pose::{rotation_angle, so3_exp};
    use super::super::test_util::{observe, random_camera, rng, scene_points};
    use super::*;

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
                let init = Pose::new(
                    so3_exp(&Vector3::new(0.05, -0.04, 0.03)) * cam.rotation,
                    cam.translation + Vector3::new(0.2, -0.1, 0.3),
                );
                let res = refine_pose(&pw, &f, &init, &RefineOptions::default()).unwrap();
                assert!(res.converged && res.rms <= res.initial_rms);
                let e = rotation_angle(&(res.pose.rotation.transpose() * cam.rotation))
                    + (res.pose.translation - cam.translation).norm();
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
            refine_pose(&pw, &f, &Pose::identity(), &RefineOptions::default()),
            Err(GeometryError::NotEnoughData { .. })
        ));
        let pw3 = [pw[0], pw[1], Vector3::new(0.0, 0.0, -5.0)];
        let f3 = [f[0], f[1], Vector3::new(0.0, 0.0, 1.0)];
        assert_eq!(
            refine_pose(&pw3, &f3, &Pose::identity(), &RefineOptions::default()),
            Err(GeometryError::NegativeDepth)
        );
    }
}
