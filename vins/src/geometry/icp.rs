//! Point-to-point ICP (Besl & McKay 1992) with k-d tree correspondences.
//!
//! Finds `T = (R, t)` with `target ≈ R · source + t` (the transform maps the **source
//! frame into the target frame**, `T_target_source`). Each iteration:
//!
//! 1. transform every source point with the current estimate, `q_i = R s_i + t`;
//! 2. find its nearest target point `d_i` (k-d tree, [`super::kdtree`]); pairs farther than
//!    `max_correspondence_distance` are rejected;
//! 3. re-estimate the full transform from the pairs `(s_i, d_i)` with [`kabsch`];
//! 4. `rms = sqrt(mean |d_i − (R s_i + t)|²)` for the new transform.
//!
//! Convergence: `rms ≤ absolute_rms_tolerance`, or `|rms_prev − rms| ≤
//! relative_rms_tolerance · rms_prev`. Stops unconverged after `max_iterations`.

use super::error::{GeometryError, Result};
use super::kabsch::kabsch;
use super::kdtree::KdTree3;
use super::pose::is_finite3;
use factorgraph::lie::Se3;
use nalgebra::Vector3;

/// Options of [`icp_point_to_point`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IcpOptions {
    /// Maximum number of iterations (default 100).
    pub max_iterations: usize,
    /// Stop when the relative RMS change between iterations is at most this (default 1e-10).
    pub relative_rms_tolerance: f64,
    /// Stop when the RMS is at most this (default 1e-12, in the units of the points).
    pub absolute_rms_tolerance: f64,
    /// Correspondences farther than this are rejected (default +∞).
    pub max_correspondence_distance: f64,
    /// Minimum number of accepted correspondences (≥ 3, default 3).
    pub min_correspondences: usize,
}

impl Default for IcpOptions {
    fn default() -> Self {
        Self {
            max_iterations: 100,
            relative_rms_tolerance: 1e-10,
            absolute_rms_tolerance: 1e-12,
            max_correspondence_distance: f64::INFINITY,
            min_correspondences: 3,
        }
    }
}

/// Result of [`icp_point_to_point`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IcpResult {
    /// Estimated `T_target_source`: `target ≈ R source + t`.
    pub transform: Se3,
    /// Number of iterations performed.
    pub iterations: usize,
    /// RMS distance of the last correspondence set under the final transform.
    pub rms: f64,
    /// `true` if a convergence criterion was met before `max_iterations`.
    pub converged: bool,
    /// Number of correspondences used in the last iteration.
    pub num_correspondences: usize,
}

/// Point-to-point ICP aligning `source` to `target`, starting from `initial`
/// (`T_target_source`). Errors: fewer than 3 points, non-finite input, too few
/// correspondences within the distance gate, or a degenerate (collinear) correspondence set.
pub fn icp_point_to_point(
    source: &[Vector3<f64>],
    target: &[Vector3<f64>],
    initial: &Se3,
    options: &IcpOptions,
) -> Result<IcpResult> {
    if source.len() < 3 || target.len() < 3 {
        return Err(GeometryError::NotEnoughData {
            needed: 3,
            got: source.len().min(target.len()),
        });
    }
    if !source.iter().all(is_finite3) {
        return Err(GeometryError::InvalidInput("non-finite source point"));
    }
    if options.max_correspondence_distance.is_nan() || options.max_correspondence_distance <= 0.0 {
        return Err(GeometryError::InvalidInput(
            "max_correspondence_distance must be > 0",
        ));
    }
    let tree = KdTree3::build(target)?;
    let min_corr = options.min_correspondences.max(3);
    let mut transform = *initial;
    let mut prev_rms = f64::INFINITY;
    let mut result = IcpResult {
        transform,
        iterations: 0,
        rms: f64::INFINITY,
        converged: false,
        num_correspondences: 0,
    };
    let mut src_pairs = Vec::with_capacity(source.len());
    let mut dst_pairs = Vec::with_capacity(source.len());
    for iteration in 1..=options.max_iterations {
        src_pairs.clear();
        dst_pairs.clear();
        for s in source {
            let q = transform.transform_point(s);
            if let Some((j, _)) = tree.nearest_within(&q, options.max_correspondence_distance) {
                src_pairs.push(*s);
                dst_pairs.push(target[j]);
            }
        }
        if src_pairs.len() < min_corr {
            return Err(GeometryError::NotEnoughData {
                needed: min_corr,
                got: src_pairs.len(),
            });
        }
        let sim = kabsch(&src_pairs, &dst_pairs)?;
        transform = sim.rigid();
        let rms = sim.rms(&src_pairs, &dst_pairs);
        result = IcpResult {
            transform,
            iterations: iteration,
            rms,
            converged: false,
            num_correspondences: src_pairs.len(),
        };
        if rms <= options.absolute_rms_tolerance
            || (prev_rms.is_finite()
                && (prev_rms - rms).abs() <= options.relative_rms_tolerance * prev_rms)
        {
            result.converged = true;
            break;
        }
        prev_rms = rms;
    }
    Ok(result)
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::super::test_util::{gauss3, rng};
    use super::*;
    use factorgraph::lie::{exp_so3_matrix, rotation_angle};
    use rand::Rng;

    /// 500 points on a non-symmetric shape: a bumpy height field plus a tilted "fin".
    fn shape(seed: u64) -> Vec<Vector3<f64>> {
        let mut r = rng(seed);
        (0..500)
            .map(|i| {
                let x: f64 = r.random_range(-1.0..1.5);
                let y: f64 = r.random_range(-0.7..1.0);
                if i % 4 == 0 {
                    // fin: a slanted wall on one side only
                    Vector3::new(1.2 + 0.2 * y, y, r.random_range(0.0..0.8))
                } else {
                    Vector3::new(x, y, 0.3 * (2.0 * x).sin() + 0.2 * x * y + 0.1 * y * y)
                }
            })
            .collect()
    }

    fn truth() -> Se3 {
        // 20° about a generic axis, translation ≈ 10 % of the ~2.5 extent.
        let axis = Vector3::new(0.3, -0.5, 0.8).normalize();
        Se3::from_matrix_parts(
            exp_so3_matrix(&(axis * 20f64.to_radians())),
            Vector3::new(0.15, -0.1, 0.12),
        )
    }

    #[test]
    fn icp_converges_from_20_degrees_noise_free() {
        let src = shape(11);
        let t = truth();
        let dst: Vec<_> = src.iter().map(|p| t.transform_point(p)).collect();
        let res = icp_point_to_point(&src, &dst, &Se3::identity(), &IcpOptions::default()).unwrap();
        let rot_err =
            rotation_angle(&(res.transform.rotation_matrix().transpose() * t.rotation_matrix()));
        let trans_err = (res.transform.translation - t.translation).norm();
        println!(
            "MEASURE icp rot {rot_err:e} trans {trans_err:e} iters {} rms {:e}",
            res.iterations, res.rms
        );
        assert!(res.converged, "{res:?}");
        assert!(
            rot_err < 1e-6 && trans_err < 1e-6,
            "rot {rot_err} trans {trans_err}"
        );
        assert!(res.rms < 1e-6);
        assert_eq!(res.num_correspondences, 500);
        assert!(res.iterations < 100);
    }

    #[test]
    fn icp_with_noise_and_distance_gate() {
        let src = shape(12);
        let t = truth();
        let mut r = rng(5);
        let mut errs = Vec::new();
        for sigma in [0.002, 0.008] {
            let dst: Vec<_> = src
                .iter()
                .map(|p| t.transform_point(p) + gauss3(&mut r, sigma))
                .collect();
            // Start near the truth so that the gate keeps all true pairs.
            let init = Se3::from_matrix_parts(
                exp_so3_matrix(&Vector3::new(0.02, 0.0, -0.02)) * t.rotation_matrix(),
                t.translation,
            );
            let opts = IcpOptions {
                max_correspondence_distance: 0.3,
                ..IcpOptions::default()
            };
            let res = icp_point_to_point(&src, &dst, &init, &opts).unwrap();
            assert!(res.converged);
            // The residual RMS is of the order of the noise (√3 σ for 3-D noise, less after fit).
            assert!(
                res.rms < 2.0 * sigma * 3f64.sqrt() && res.rms > 0.3 * sigma,
                "{} {sigma}",
                res.rms
            );
            errs.push((res.transform.translation - t.translation).norm());
        }
        println!("MEASURE icp noisy trans err sigma 0.002/0.008: {errs:?}");
        assert!(errs[1] > errs[0], "{errs:?}");
        // A gate that rejects everything is reported.
        let dst: Vec<_> = src
            .iter()
            .map(|p| p + Vector3::new(10.0, 0.0, 0.0))
            .collect();
        let opts = IcpOptions {
            max_correspondence_distance: 0.1,
            ..IcpOptions::default()
        };
        assert!(matches!(
            icp_point_to_point(&src, &dst, &Se3::identity(), &opts),
            Err(GeometryError::NotEnoughData { .. })
        ));
    }
}
