//! Bundle adjustment in the large (BAL): the Snavely camera residual, the BAL file format, and
//! building a [`Problem`] from a BAL problem.
//!
//! A BAL camera has 9 parameters `[ω (angle-axis, 3), t (3), f, k1, k2]`; a point has 3. An
//! observation of point `X` by camera `c` at pixel `u` gives the residual
//!
//! ```text
//! P = R(ω)·X + t,   p = −P.xy / P.z,   r = f·(1 + k1‖p‖² + k2‖p‖⁴)·p − u
//! ```
//!
//! ([`SnavelyReprojection`], analytic Jacobians; [`SnavelyReprojectionAutoDiff`], the same
//! residual for automatic differentiation).
//!
//! ```no_run
//! use factors::bal::read_bal;
//! let bal = read_bal("data/bal/gtsam-dubrovnik-3-7-pre.txt")?;
//! let (mut problem, cameras, points) = bal.build_problem(None)?;
//! let summary = solvers::solve(&mut problem, &solvers::Options::default())?;
//! let mut solved = bal.clone();
//! solved.update_from_problem(&problem, &cameras, &points)?;
//! println!("{summary}; final cost {:?}", solved.cost());
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod camera;
mod io;

use std::sync::Arc;

use factorgraph::{CostFunction, LossFunction, ParameterBlockId, Problem, ProblemError};
use serde::{Deserialize, Serialize};
use thiserror::Error;

pub use camera::{
    angle_axis_to_matrix, project, SnavelyReprojection, SnavelyReprojectionAutoDiff,
    SnavelyReprojectionAutoDiffCost, CAMERA_SIZE, MIN_ABS_DEPTH, POINT_SIZE, RESIDUAL_SIZE,
};
pub use io::{parse_bal, read_bal, write_bal, BalError, BalItem};

/// One observation: camera `camera` sees point `point` at pixel `xy`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BalObservation {
    /// Camera index (0-based).
    pub camera: usize,
    /// Point index (0-based).
    pub point: usize,
    /// Observed pixel coordinates (BAL convention: origin at the image centre).
    pub xy: [f64; 2],
}

/// A BAL problem: cameras, points and observations, as stored in a BAL file.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct BalProblem {
    /// Number of cameras (`cameras.len()`).
    pub num_cameras: usize,
    /// Number of points (`points.len()`).
    pub num_points: usize,
    /// The observations.
    pub observations: Vec<BalObservation>,
    /// Camera parameters `[ω, t, f, k1, k2]`.
    pub cameras: Vec<[f64; CAMERA_SIZE]>,
    /// Point coordinates.
    pub points: Vec<[f64; POINT_SIZE]>,
}

/// Which implementation of the reprojection residual [`BalProblem::build_problem_with`] uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum BalCost {
    /// [`SnavelyReprojection`] (analytic Jacobians).
    #[default]
    Analytic,
    /// [`SnavelyReprojectionAutoDiff`] in an `AutoDiffCostFunction`.
    AutoDiff,
}

/// Why a [`Problem`] could not be built from a [`BalProblem`].
#[derive(Debug, Error)]
pub enum BalBuildError {
    /// The BAL problem is inconsistent (see [`BalProblem::check`]).
    #[error("inconsistent BAL problem: {0}")]
    Inconsistent(String),
    /// The problem rejected a block.
    #[error(transparent)]
    Problem(#[from] ProblemError),
}

/// A built problem with the ids of its camera blocks (one per BAL camera, in order) and point
/// blocks.
pub type BalBlocks = (Problem, Vec<ParameterBlockId>, Vec<ParameterBlockId>);

impl BalProblem {
    /// Number of observations.
    pub fn num_observations(&self) -> usize {
        self.observations.len()
    }

    /// Checks that the counts match the vectors and every index is in range.
    pub fn check(&self) -> Result<(), String> {
        if self.cameras.len() != self.num_cameras {
            return Err(format!(
                "num_cameras is {} but {} cameras are stored",
                self.num_cameras,
                self.cameras.len()
            ));
        }
        if self.points.len() != self.num_points {
            return Err(format!(
                "num_points is {} but {} points are stored",
                self.num_points,
                self.points.len()
            ));
        }
        for (i, o) in self.observations.iter().enumerate() {
            if o.camera >= self.num_cameras || o.point >= self.num_points {
                return Err(format!(
                    "observation {i} refers to camera {} / point {} of {} / {}",
                    o.camera, o.point, self.num_cameras, self.num_points
                ));
            }
        }
        Ok(())
    }

    /// Builds a [`Problem`] with one 9-parameter block per camera, one 3-parameter block per
    /// point (in that order) and one [`SnavelyReprojection`] residual per observation, each with
    /// `loss` (shared; `None` = plain least squares).
    pub fn build_problem(
        &self,
        loss: Option<Arc<dyn LossFunction>>,
    ) -> Result<BalBlocks, BalBuildError> {
        self.build_problem_with(loss, BalCost::Analytic)
    }

    /// [`BalProblem::build_problem`] with a choice of residual implementation.
    pub fn build_problem_with(
        &self,
        loss: Option<Arc<dyn LossFunction>>,
        cost: BalCost,
    ) -> Result<BalBlocks, BalBuildError> {
        self.check().map_err(BalBuildError::Inconsistent)?;
        let mut problem = Problem::new();
        problem.reserve(
            self.cameras.len() + self.points.len(),
            9 * self.cameras.len() + 3 * self.points.len(),
            self.observations.len(),
        );
        let cameras: Vec<_> = self
            .cameras
            .iter()
            .map(|c| problem.add_parameter_block(c))
            .collect();
        let points: Vec<_> = self
            .points
            .iter()
            .map(|p| problem.add_parameter_block(p))
            .collect();
        for o in &self.observations {
            let function: Arc<dyn CostFunction> = match cost {
                BalCost::Analytic => Arc::new(SnavelyReprojection::new(o.xy)),
                BalCost::AutoDiff => Arc::new(SnavelyReprojectionAutoDiff::cost_function(o.xy)),
            };
            problem.add_residual_block_arc(
                function,
                loss.clone(),
                &[cameras[o.camera], points[o.point]],
            )?;
        }
        Ok((problem, cameras, points))
    }

    /// Copies the values of the camera and point blocks of `problem` (as returned by
    /// [`BalProblem::build_problem`]) back into `self`.
    pub fn update_from_problem(
        &mut self,
        problem: &Problem,
        cameras: &[ParameterBlockId],
        points: &[ParameterBlockId],
    ) -> Result<(), ProblemError> {
        for (dst, &id) in self.cameras.iter_mut().zip(cameras) {
            copy_block(problem, id, dst)?;
        }
        for (dst, &id) in self.points.iter_mut().zip(points) {
            copy_block(problem, id, dst)?;
        }
        Ok(())
    }

    /// The residual of observation `o` (`None` if it cannot be evaluated, or an index is out
    /// of range).
    pub fn residual(&self, o: &BalObservation) -> Option<[f64; 2]> {
        let uv = project(self.cameras.get(o.camera)?, self.points.get(o.point)?)?;
        Some([uv[0] - o.xy[0], uv[1] - o.xy[1]])
    }

    /// `½ Σ ‖r‖²` over all observations (no robust loss), or `None` if some observation
    /// cannot be evaluated.
    pub fn cost(&self) -> Option<f64> {
        self.squared_error().map(|s| 0.5 * s)
    }

    /// Root-mean-square reprojection error per pixel coordinate, `√(Σ ‖r‖² / (2·n))`, or `None`
    /// if some observation cannot be evaluated (or there are none).
    pub fn reprojection_rms(&self) -> Option<f64> {
        let n = self.observations.len();
        if n == 0 {
            return None;
        }
        self.squared_error().map(|s| (s / (2.0 * n as f64)).sqrt())
    }

    fn squared_error(&self) -> Option<f64> {
        self.observations.iter().try_fold(0.0, |acc, o| {
            self.residual(o).map(|r| acc + r[0] * r[0] + r[1] * r[1])
        })
    }

    /// Normalises the scene as Ceres' `bundle_adjuster` does: translates the points so that
    /// their coordinate-wise median is at the origin and scales them so that the median
    /// L1 distance to it is 100; camera centres `c = −Rᵀt` are transformed alike and
    /// `t = −R·c` recomputed. The reprojection residuals are unchanged (up to rounding).
    ///
    /// Does nothing when there are no points or the points coincide.
    pub fn normalize(&mut self) {
        if self.points.is_empty() {
            return;
        }
        let mut median = [0.0; 3];
        let mut scratch: Vec<f64> = Vec::with_capacity(self.points.len());
        for (k, m) in median.iter_mut().enumerate() {
            scratch.clear();
            scratch.extend(self.points.iter().map(|p| p[k]));
            *m = median_of(&mut scratch);
        }
        scratch.clear();
        scratch.extend(self.points.iter().map(|p| {
            (p[0] - median[0]).abs() + (p[1] - median[1]).abs() + (p[2] - median[2]).abs()
        }));
        let deviation = median_of(&mut scratch);
        if !(deviation > 0.0 && deviation.is_finite()) {
            return;
        }
        let scale = 100.0 / deviation;
        for p in &mut self.points {
            for k in 0..3 {
                p[k] = scale * (p[k] - median[k]);
            }
        }
        for c in &mut self.cameras {
            let r = angle_axis_to_matrix(&[c[0], c[1], c[2]]);
            // c = −Rᵀ t.
            let mut center = [0.0; 3];
            for (j, cj) in center.iter_mut().enumerate() {
                *cj = -(r[0][j] * c[3] + r[1][j] * c[4] + r[2][j] * c[5]);
            }
            for k in 0..3 {
                center[k] = scale * (center[k] - median[k]);
            }
            for i in 0..3 {
                c[3 + i] = -(r[i][0] * center[0] + r[i][1] * center[1] + r[i][2] * center[2]);
            }
        }
    }
}

/// Copies a parameter block's values into a fixed-size array.
fn copy_block<const N: usize>(
    problem: &Problem,
    id: ParameterBlockId,
    dst: &mut [f64; N],
) -> Result<(), ProblemError> {
    let values = problem.parameter_values(id)?;
    if values.len() != N {
        return Err(ProblemError::WrongValueCount {
            expected: N,
            actual: values.len(),
        });
    }
    dst.copy_from_slice(values);
    Ok(())
}

/// The median (upper median for an even count) of a non-empty slice; reorders it.
fn median_of(values: &mut [f64]) -> f64 {
    let mid = values.len() / 2;
    let (_, m, _) = values.select_nth_unstable_by(mid, f64::total_cmp);
    *m
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use factorgraph::testing::{bundled_data, shared_data};

    fn bundled(name: &str) -> std::path::PathBuf {
        bundled_data(&format!("bal/{name}"))
    }

    fn assert_cost(bal: &BalProblem, expected: f64) {
        let cost = bal.cost().unwrap();
        assert!(
            ((cost - expected) / expected).abs() < 5e-7,
            "cost {cost:e}, expected {expected:e}"
        );
        // The problem's own evaluation agrees (both residual implementations).
        for kind in [BalCost::Analytic, BalCost::AutoDiff] {
            let (problem, _, _) = bal.build_problem_with(None, kind).unwrap();
            let options = factorgraph::EvaluateOptions {
                gradient: false,
                jacobian: false,
                ..Default::default()
            };
            let eval = problem.evaluate(&options).unwrap();
            assert!(((eval.cost - cost) / cost).abs() < 1e-12);
        }
    }

    #[test]
    #[cfg_attr(not(shared_data), ignore = "needs ../shared/data")]
    fn initial_cost_problem_21_11315() {
        let path = shared_data("bal/problem-21-11315-pre.txt");
        let start = std::time::Instant::now();
        let bal = read_bal(&path).unwrap();
        println!("read {} in {:?}", path.display(), start.elapsed());
        assert_eq!(
            (bal.num_cameras, bal.num_points, bal.num_observations()),
            (21, 11315, 36455)
        );
        assert_cost(&bal, 4.413239e6);
    }

    #[test]
    #[cfg_attr(not(shared_data), ignore = "needs ../shared/data")]
    fn initial_cost_dubrovnik_3_7() {
        let path = shared_data("bal/gtsam-dubrovnik-3-7-pre.txt");
        let bal = read_bal(path).unwrap();
        assert_eq!(
            (bal.num_cameras, bal.num_points, bal.num_observations()),
            (3, 7, 19)
        );
        assert_cost(&bal, 2.764220e3);
    }

    #[test]
    fn bundled_file_has_the_published_cost() {
        let bundled = read_bal(bundled("gtsam-dubrovnik-3-7-pre.txt")).unwrap();
        assert_cost(&bundled, 2.764220e3);
    }

    #[test]
    #[cfg_attr(not(shared_data), ignore = "needs ../shared/data")]
    fn bundled_file_matches_shared_copy() {
        let bundled = read_bal(bundled("gtsam-dubrovnik-3-7-pre.txt")).unwrap();
        let path = shared_data("bal/gtsam-dubrovnik-3-7-pre.txt");
        assert_eq!(read_bal(path).unwrap(), bundled);
    }

    #[test]
    fn normalize_keeps_residuals() {
        let mut bal = read_bal(bundled("gtsam-dubrovnik-3-7-pre.txt")).unwrap();
        let before: Vec<_> = bal
            .observations
            .iter()
            .map(|o| bal.residual(o).unwrap())
            .collect();
        bal.normalize();
        for (o, r0) in bal.observations.iter().zip(&before) {
            let r = bal.residual(o).unwrap();
            for k in 0..2 {
                assert!(
                    (r[k] - r0[k]).abs() < 1e-8 * (1.0 + r0[k].abs()),
                    "{r:?} vs {r0:?}"
                );
            }
        }
        let mut d: Vec<f64> = bal
            .points
            .iter()
            .map(|p| p[0].abs() + p[1].abs() + p[2].abs())
            .collect();
        assert!((median_of(&mut d) - 100.0).abs() < 1e-9);
    }

    #[test]
    fn build_and_update_round_trip() {
        let bal = read_bal(bundled("gtsam-dubrovnik-3-7-pre.txt")).unwrap();
        let (mut problem, cameras, points) = bal.build_problem(None).unwrap();
        assert_eq!(problem.num_residual_blocks(), 19);
        assert_eq!(problem.num_parameters(), 3 * 9 + 7 * 3);
        problem.parameter_values_mut(points[2]).unwrap()[1] = 42.0;
        let mut updated = bal.clone();
        updated
            .update_from_problem(&problem, &cameras, &points)
            .unwrap();
        assert_eq!(updated.points[2][1], 42.0);
        assert_eq!(updated.cameras, bal.cameras);
        let mut broken = bal.clone();
        broken.observations[0].camera = 3;
        assert!(matches!(
            broken.build_problem(None),
            Err(BalBuildError::Inconsistent(_))
        ));
    }
}
