//! Visual-inertial bundle adjustment of an initialised span, right after the alignment: the
//! linear alignment weighs every equation alike and ignores the accelerometer bias; a
//! maximum-likelihood solve of the same span with the IMU factors (noise-weighted, biases
//! estimated) and the reprojection factors polishes scale, gravity and velocities before the
//! estimator's window takes over (VINS-Mono relies on its first window solves for this).
//!
//! # Problem
//!
//! Blocks: per frame `k` a pose `T_wbk = [p_wb, q_wb]` (7, [`Se3Manifold::decoupled`]) and a
//! speed-bias `[v_wb, b_a, b_g]` (9); the extrinsic `T_bc` (constant); per SfM landmark its
//! inverse depth `λ` in the camera of its first observation. Residuals: the [`ImuFactor`] of
//! every interval, one [`UnitSphereFactor`] per further observation of a landmark under the
//! configured robust loss (as the window does).
//!
//! Gauge: the position and yaw of the span are unobservable; **no** block is held constant (so
//! that gravity's direction, i.e. roll and pitch of every frame, can move) and the
//! Levenberg–Marquardt damping keeps the free directions still. Afterwards the world frame is
//! re-anchored as in [`initialize_window`](super::initialize_window): `p_{w b0} = 0` and the yaw
//! of body 0 zero (roll and pitch as estimated).

use std::collections::HashMap;
use std::sync::Arc;

use factorgraph::lie::{rpy_from_quaternion, Se3};
use factorgraph::loss::{CauchyLoss, HuberLoss};
use factorgraph::manifold::Se3Manifold;
use factorgraph::{LossFunction, ParameterBlockId, Problem};
use factors::imu::{ImuFactor, ImuPreintegration, ImuState};
use factors::vision::{sqrt_information_from_pixel_sigma, UnitSphereFactor};
use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::{EstimatorConfig, InitialWindow, InitializationError, VisualLoss};
use crate::types::CameraFrame;

/// Options of [`refine_initial_window`]. `Default` runs 20 iterations; the
/// [`MotionInitializer`](super::MotionInitializer) does not refine by default (see
/// [`MotionInitializerOptions::refinement`](super::MotionInitializerOptions::refinement)).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct InitialBaOptions {
    /// Iteration budget (0: no refinement).
    pub max_iterations: usize,
    /// Wall-time budget (s).
    pub max_solver_time_s: f64,
}

impl Default for InitialBaOptions {
    fn default() -> Self {
        Self {
            max_iterations: 20,
            max_solver_time_s: 0.5,
        }
    }
}

/// What [`refine_initial_window`] did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct InitialBaReport {
    /// Landmarks in the problem.
    pub landmarks: usize,
    /// Solver iterations.
    pub iterations: usize,
    /// Cost before.
    pub initial_cost: f64,
    /// Cost after.
    pub final_cost: f64,
    /// Scale change `|p_{w bL} − p_{w b0}|` after / before (1: unchanged).
    pub scale_change: f64,
}

fn bad(reason: impl std::fmt::Display) -> InitializationError {
    InitializationError::BundleAdjustmentFailed {
        reason: format!("visual-inertial refinement: {reason}"),
    }
}

/// Refines `window` (states and landmarks of `frames`, `preintegrations[k]` from frame `k` to
/// `k+1`) by the visual-inertial bundle adjustment of the module docs, in place.
///
/// Errors ([`InitializationError::BundleAdjustmentFailed`]): shapes that do not match, a solver
/// that fails or returns non-finite states. On error `window` is unchanged.
pub fn refine_initial_window(
    frames: &[CameraFrame],
    preintegrations: &[ImuPreintegration],
    window: &mut InitialWindow,
    config: &EstimatorConfig,
    options: &InitialBaOptions,
) -> Result<InitialBaReport, InitializationError> {
    let n = frames.len();
    if window.states.len() != n || preintegrations.len() + 1 != n || n < 2 {
        return Err(bad(format!(
            "{n} frames, {} states, {} preintegrations",
            window.states.len(),
            preintegrations.len()
        )));
    }
    if options.max_iterations == 0 {
        return Ok(InitialBaReport {
            scale_change: 1.0,
            ..InitialBaReport::default()
        });
    }
    let e = |e: factorgraph::ProblemError| bad(e);
    let mut problem = Problem::new();
    let t_bc = config.t_bc;
    let extrinsic = problem
        .add_parameter_block_on(
            &ImuState {
                t_wb: t_bc,
                ..ImuState::default()
            }
            .pose_block(),
            Se3Manifold::decoupled(),
        )
        .map_err(e)?;
    problem.set_constant(extrinsic).map_err(e)?;
    let mut poses = Vec::with_capacity(n);
    let mut speed_biases = Vec::with_capacity(n);
    for s in &window.states {
        poses.push(
            problem
                .add_parameter_block_on(&s.pose_block(), Se3Manifold::decoupled())
                .map_err(e)?,
        );
        speed_biases.push(problem.add_parameter_block(&s.speed_bias_block()));
    }
    for (k, pre) in preintegrations.iter().enumerate() {
        let factor = ImuFactor::new(pre).map_err(bad)?;
        problem
            .add_residual_block(
                factor,
                None,
                &[poses[k], speed_biases[k], poses[k + 1], speed_biases[k + 1]],
            )
            .map_err(e)?;
    }
    // Landmarks: inverse depth in the camera of the first observation.
    let loss: Option<Arc<dyn LossFunction>> = match config.visual_loss {
        VisualLoss::Cauchy(a) => Some(Arc::new(CauchyLoss::new(a))),
        VisualLoss::Huber(a) => Some(Arc::new(HuberLoss::new(a))),
        VisualLoss::None => None,
    };
    let sqrt_info = sqrt_information_from_pixel_sigma(config.focal_length, config.pixel_sigma);
    let mut observations: HashMap<u64, Vec<(usize, Vector3<f64>)>> = HashMap::new();
    for (k, f) in frames.iter().enumerate() {
        for o in &f.observations {
            if window.landmarks_w.contains_key(&o.feature_id)
                && o.point.iter().all(|v| v.is_finite())
                && o.point.z > 0.0
            {
                let list = observations.entry(o.feature_id).or_default();
                if list.last().is_none_or(|(j, _)| *j != k) {
                    list.push((k, o.point / o.point.z));
                }
            }
        }
    }
    let mut ids: Vec<u64> = observations.keys().copied().collect();
    ids.sort_unstable();
    let mut landmark_blocks: Vec<(u64, usize, Vector3<f64>, ParameterBlockId)> = Vec::new();
    for id in ids {
        let obs = &observations[&id];
        let (Some(x_w), Some((anchor, ray))) = (window.landmarks_w.get(&id), obs.first()) else {
            continue;
        };
        if obs.len() < 2 {
            continue;
        }
        let t_wc = window.states[*anchor].t_wb * t_bc;
        let depth = t_wc.inverse().transform_point(x_w).z;
        if !(depth > 1e-3 && depth.is_finite()) {
            continue;
        }
        let block: ParameterBlockId = problem.add_parameter_block(&[1.0 / depth]);
        for (k, point) in obs.iter().skip(1) {
            problem
                .add_residual_block_arc(
                    Arc::new(UnitSphereFactor::new(*ray, *point, sqrt_info)),
                    loss.clone(),
                    &[poses[*anchor], poses[*k], extrinsic, block],
                )
                .map_err(e)?;
        }
        landmark_blocks.push((id, *anchor, *ray, block));
    }
    let landmarks = landmark_blocks.len();
    let solver_options = solvers::Options {
        linear_solver: solvers::LinearSolverKind::DenseNormalCholesky,
        max_iterations: options.max_iterations,
        max_solver_time_s: options.max_solver_time_s,
        num_threads: config.num_threads.max(1),
        ..solvers::Options::default()
    };
    let summary = solvers::solve(&mut problem, &solver_options).map_err(bad)?;
    if !summary.is_solution_usable() {
        return Err(bad(summary.message));
    }
    let mut states = Vec::with_capacity(n);
    for k in 0..n {
        let state = ImuState::from_blocks(
            problem.parameter_values(poses[k]).map_err(e)?,
            problem.parameter_values(speed_biases[k]).map_err(e)?,
        )
        .ok_or_else(|| bad(format!("frame {k} is not finite")))?;
        states.push(state);
    }
    // Re-anchor: p_{w b0} = 0, yaw of body 0 zero.
    let (_, _, yaw) = rpy_from_quaternion(&states[0].t_wb.rotation);
    let q_fix = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -yaw);
    let origin = states[0].t_wb.translation;
    let anchor = Se3::new(q_fix, -(q_fix * origin));
    for s in &mut states {
        s.t_wb.translation = anchor.transform_point(&s.t_wb.translation);
        s.t_wb.rotation = q_fix * s.t_wb.rotation;
        s.v_wb = q_fix * s.v_wb;
    }
    let before = (window.states[n - 1].t_wb.translation - window.states[0].t_wb.translation).norm();
    let after = (states[n - 1].t_wb.translation - states[0].t_wb.translation).norm();
    // Landmarks: the refined inverse depths along the anchor rays.
    let mut landmarks_w = HashMap::with_capacity(landmark_blocks.len());
    for (id, anchor_frame, ray, block) in &landmark_blocks {
        let lambda = problem.parameter_values(*block).map_err(e)?[0];
        if lambda > 0.0 && lambda.is_finite() {
            let t_wc = states[*anchor_frame].t_wb * t_bc;
            landmarks_w.insert(*id, t_wc.transform_point(&(ray / lambda)));
        }
    }
    window.landmarks_w = landmarks_w;
    window.states = states;
    window.scale *= if before > 0.0 { after / before } else { 1.0 };
    Ok(InitialBaReport {
        landmarks,
        iterations: summary.num_iterations(),
        initial_cost: summary.initial_cost,
        final_cost: summary.final_cost,
        scale_change: if before > 0.0 { after / before } else { 1.0 },
    })
}
