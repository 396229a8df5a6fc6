//! The lean motion-only visual-inertial BA of the newest frame (issue 13's optional camera-rate
//! output): only the newest frame's pose `T_wbn` and speed-bias `[v_wbn, b_a, b_g]` are
//! optimised, against
//!
//! - the IMU factor from frame `n−1`, whose state is held at the last window solve, and
//! - one unit-sphere projection per feature seen in the newest frame whose inverse depth `λ` is
//!   known (anchored in an older window frame; anchor pose, `λ` and `T_bc` held constant),
//!
//! under the window's visual loss:
//!
//! ```text
//! min over (T_wbn, v_n, b_n):  ‖r_imu(x_{n−1}, x_n)‖² + Σ_f ρ(‖r_f(T_wb,anchor, T_wbn, T_bc, λ_f)‖²)
//! ```
//!
//! a 15-dimensional problem (dense normal equations), cheap enough to run at camera rate before
//! the window solve: its result is available one window solve earlier than the window's.

use std::collections::HashMap;
use std::sync::Arc;

use factorgraph::manifold::Se3Manifold;
use factorgraph::{ParameterBlockId, Problem};
use factors::imu::{ImuFactor, ImuState};
use factors::vision::UnitSphereFactor;

use super::feature_manager::{DepthStatus, FeatureManager};
use super::window::{SlidingWindow, WindowError};

/// What one motion-only BA did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionOnlyBaReport {
    /// The optimised state of the newest frame.
    pub state: ImuState,
    /// Projection residuals used.
    pub num_features: usize,
    /// Solver iterations.
    pub iterations: usize,
    /// Cost before and after.
    pub initial_cost: f64,
    /// Cost after.
    pub final_cost: f64,
}

/// Iteration budget of the motion-only BA.
const MOTION_ONLY_ITERATIONS: usize = 10;

impl SlidingWindow {
    /// Runs the motion-only BA of the newest frame (see the module docs) without changing the
    /// window. `None` when the window has fewer than two frames, the newest frame has no IMU
    /// factor, or no feature with a known depth is seen in it.
    pub fn motion_only_ba(
        &self,
        features: &FeatureManager,
    ) -> Result<Option<MotionOnlyBaReport>, WindowError> {
        let n = self.frames.len();
        if n < 2 {
            return Ok(None);
        }
        let newest = n - 1;
        let Some(link) = self.frames[newest].imu.as_ref() else {
            return Ok(None);
        };
        let mut problem = Problem::new();
        let pose_block = |problem: &mut Problem,
                          blocks: &mut HashMap<usize, ParameterBlockId>,
                          k: usize|
         -> Result<ParameterBlockId, WindowError> {
            if let Some(b) = blocks.get(&k) {
                return Ok(*b);
            }
            let x = self.state(k)?;
            let b = problem.add_parameter_block_on(&x.pose_block(), Se3Manifold::decoupled())?;
            if k != newest {
                problem.set_constant(b)?;
            }
            blocks.insert(k, b);
            Ok(b)
        };
        let mut poses = HashMap::new();
        let pose_prev = pose_block(&mut problem, &mut poses, newest - 1)?;
        let pose_new = pose_block(&mut problem, &mut poses, newest)?;
        let sb_prev = problem.add_parameter_block(&self.state(newest - 1)?.speed_bias_block());
        problem.set_constant(sb_prev)?;
        let sb_new = problem.add_parameter_block(&self.state(newest)?.speed_bias_block());
        problem.add_residual_block(
            ImuFactor::from_shared(link.shared.clone()),
            None,
            &[pose_prev, sb_prev, pose_new, sb_new],
        )?;
        let extrinsic = problem.add_parameter_block_on(
            &ImuState {
                t_wb: self.extrinsic(),
                ..ImuState::default()
            }
            .pose_block(),
            Se3Manifold::decoupled(),
        )?;
        problem.set_constant(extrinsic)?;
        let s = self.settings.sqrt_information;
        let mut num_features = 0;
        for f in features.features() {
            if f.status != DepthStatus::Solved
                || f.start_frame >= newest
                || !(f.inverse_depth.is_finite() && f.inverse_depth > 0.0)
            {
                continue;
            }
            let Some(obs) = f.observation(newest) else {
                continue;
            };
            let anchor = pose_block(&mut problem, &mut poses, f.start_frame)?;
            let depth = problem.add_parameter_block(&[f.inverse_depth]);
            problem.set_constant(depth)?;
            problem.add_residual_block_arc(
                Arc::new(UnitSphereFactor::new(f.observations[0].point, obs.point, s)),
                self.settings.loss.clone(),
                &[anchor, pose_new, extrinsic, depth],
            )?;
            num_features += 1;
        }
        if num_features == 0 {
            return Ok(None);
        }
        let options = solvers::Options {
            linear_solver: solvers::LinearSolverKind::DenseNormalCholesky,
            max_iterations: MOTION_ONLY_ITERATIONS,
            max_solver_time_s: self.settings.solver.max_solver_time_s,
            num_threads: 1,
            ..Default::default()
        };
        let summary = solvers::solve(&mut problem, &options)?;
        let state = ImuState::from_blocks(
            problem.parameter_values(pose_new)?,
            problem.parameter_values(sb_new)?,
        )
        .ok_or(WindowError::BadState { index: newest })?;
        Ok(summary.is_solution_usable().then_some(MotionOnlyBaReport {
            state,
            num_features,
            iterations: summary.num_iterations(),
            initial_cost: summary.initial_cost,
            final_cost: summary.final_cost,
        }))
    }
}
