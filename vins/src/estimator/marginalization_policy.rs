//! What leaves the window after a solve, and how (VINS-Mono's `MARGIN_OLD` / `MARGIN_SECOND_NEW`).
//!
//! - **The second-newest frame is a keyframe → marginalise the oldest frame**: its pose and
//!   speed-bias, and the inverse depths of the features anchored there, are eliminated with every
//!   residual touching them — the IMU factor 0→1, those features' projection factors (their first
//!   observations are the anchors), the previous prior — into a new [`MarginalPrior`] over the
//!   blocks those residuals also touch ([`solvers::marginalize_in_place`]). The features anchored
//!   in the oldest frame are re-anchored in the next one with their depth transferred
//!   ([`FeatureManager::remove_back_shift_depth`]).
//! - **Else drop the second-newest frame**: its visual terms are discarded (no information
//!   kept), its two IMU factors are removed and replaced by one over the merged preintegration
//!   (the samples re-integrated at the linearisation bias of the first), and, if the prior touches
//!   the frame, its blocks are marginalised out of the prior alone.
//!
//! First-estimate Jacobians: the prior keeps its linearisation point `x₀` fixed (`r = r₀ + J (x ⊟
//! x₀)`), so every later solve sees the information of the marginalised terms at the estimate
//! they were marginalised at, as VINS-Mono's `MarginalizationFactor` does; with
//! [`PriorJacobian::FirstEstimate`](solvers::PriorJacobian) the Jacobian is also held fixed.
//!
//! [`MarginalPrior`]: solvers::MarginalPrior

use std::time::Instant;

use factors::imu::ImuPreintegration;
use serde::{Deserialize, Serialize};

use super::feature_manager::FeatureManager;
use super::window::{SlidingWindow, WindowError};

/// Which frame leaves the window.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum MarginalizationKind {
    /// The oldest frame is marginalised (the second-newest was a keyframe).
    Oldest,
    /// The second-newest frame is dropped (not a keyframe).
    SecondNewest,
}

impl MarginalizationKind {
    /// The policy: [`Oldest`](Self::Oldest) when the second-newest frame is a keyframe.
    pub fn for_keyframe(second_newest_is_keyframe: bool) -> Self {
        if second_newest_is_keyframe {
            Self::Oldest
        } else {
            Self::SecondNewest
        }
    }
}

/// What one marginalisation did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MarginalizationReport {
    /// Landmarks eliminated with the oldest frame.
    pub landmarks: usize,
    /// Tangent dimension of the new prior (0 if none).
    pub prior_dimension: usize,
    /// Rank of the new prior.
    pub prior_rank: usize,
    /// Wall time (ms).
    pub ms: f64,
}

/// Merges the preintegrations `a` (frame i → j) and `b` (j → k) into i → k by re-integrating
/// the samples of both at the linearisation bias of `a` (VINS-Mono pushes the samples of `b`
/// into `a`).
pub fn merge_preintegrations(
    a: &ImuPreintegration,
    b: &ImuPreintegration,
) -> Result<ImuPreintegration, factors::imu::ImuError> {
    let mut merged = a.clone();
    let last = a.samples().last().map(|s| s.time);
    for s in b.samples() {
        if Some(s.time) > last {
            merged.push(*s)?;
        }
    }
    Ok(merged)
}

impl SlidingWindow {
    /// Slides the window by `kind` (see the module docs), keeping `features` in step.
    pub fn marginalize(
        &mut self,
        kind: MarginalizationKind,
        features: &mut FeatureManager,
        options: &solvers::MarginalizationOptions,
    ) -> Result<MarginalizationReport, WindowError> {
        let start = Instant::now();
        let mut report = match kind {
            MarginalizationKind::Oldest => self.marginalize_oldest(features, options)?,
            MarginalizationKind::SecondNewest => self.drop_second_newest(features, options)?,
        };
        report.ms = start.elapsed().as_secs_f64() * 1e3;
        Ok(report)
    }

    fn marginalize_oldest(
        &mut self,
        features: &mut FeatureManager,
        options: &solvers::MarginalizationOptions,
    ) -> Result<MarginalizationReport, WindowError> {
        if self.frames.len() < 2 {
            return Err(WindowError::NoSuchFrame {
                index: 1,
                len: self.frames.len(),
            });
        }
        let poses = self.camera_poses()?;
        let oldest = self.frames[0].clone();
        let mut to_remove = vec![oldest.pose, oldest.speed_bias];
        let mut landmarks = 0;
        self.visual.retain(|(id, block)| {
            let anchored = features.feature(*id).is_some_and(|f| f.start_frame == 0);
            if anchored {
                to_remove.push(*block);
                landmarks += 1;
            }
            !anchored
        });
        self.relinearization.unlink_block(oldest.speed_bias);
        let step = solvers::marginalize_in_place(&mut self.problem, &to_remove, options)?;
        self.prior = step.residual;
        self.frames.pop_front();
        if let Some(first) = self.frames.front_mut() {
            first.imu = None;
        }
        // The prior now fixes the gauge.
        if let Some(first) = self.frames.front() {
            if self.prior.is_some() && self.problem.is_constant(first.pose)? {
                self.problem.set_variable(first.pose)?;
            } else if self.prior.is_none() {
                self.problem.set_constant(first.pose)?;
            }
        }
        self.clear_visual()?;
        features.remove_back_shift_depth(&poses[0], &poses[1]);
        Ok(MarginalizationReport {
            landmarks,
            prior_dimension: step.prior.tangent_dimension(),
            prior_rank: step.prior.rank(),
            ms: 0.0,
        })
    }

    fn drop_second_newest(
        &mut self,
        features: &mut FeatureManager,
        options: &solvers::MarginalizationOptions,
    ) -> Result<MarginalizationReport, WindowError> {
        let n = self.frames.len();
        if n < 3 {
            return Err(WindowError::NoSuchFrame { index: 2, len: n });
        }
        let (newest, second) = (n - 1, n - 2);
        self.clear_visual()?;
        let prev = self.frames[second - 1].clone();
        let dropped = self.frames[second].clone();
        let last = self.frames[newest].clone();
        // The two IMU factors around the dropped frame.
        self.relinearization.unlink_block(prev.speed_bias);
        self.relinearization.unlink_block(dropped.speed_bias);
        for link in [&dropped.imu, &last.imu].into_iter().flatten() {
            if let Some(r) = link.residual {
                self.problem.remove_residual_block(r)?;
            }
        }
        // Only the prior can still touch the dropped frame's blocks.
        let mut report = MarginalizationReport::default();
        let touched = self.problem.num_residual_blocks_of(dropped.pose)?
            + self.problem.num_residual_blocks_of(dropped.speed_bias)?
            > 0;
        if touched {
            let step = solvers::marginalize_in_place(
                &mut self.problem,
                &[dropped.pose, dropped.speed_bias],
                options,
            )?;
            self.prior = step.residual;
            report.prior_dimension = step.prior.tangent_dimension();
            report.prior_rank = step.prior.rank();
        } else {
            self.problem.remove_parameter_block(dropped.pose)?;
            self.problem.remove_parameter_block(dropped.speed_bias)?;
        }
        let merged = match (&dropped.imu, &last.imu) {
            (Some(a), Some(b)) => Some(merge_preintegrations(
                &a.shared.preintegration(),
                &b.shared.preintegration(),
            )?),
            _ => None,
        };
        let link = match merged {
            Some(pre) => Some(self.add_imu_link(
                pre,
                prev.pose,
                prev.speed_bias,
                last.pose,
                last.speed_bias,
            )?),
            None => None,
        };
        self.frames[newest].imu = link;
        self.frames.remove(second);
        features.remove_front(newest);
        Ok(report)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::estimator::window::tests::{params, sim_config, truth_window};
    use crate::estimator::EstimatorConfig;
    use crate::sim::{simulate, SimConfig};
    use factors::imu::{ImuState, Timestamp};

    #[test]
    fn merged_preintegration_equals_the_direct_one() {
        let sim = SimConfig {
            duration: 1.0,
            ..Default::default()
        };
        let data = simulate(&sim);
        let p = params(&EstimatorConfig::default(), 0.005);
        let imu = &data.sequence.imu;
        let t = |s: f64| Timestamp::from_seconds(s);
        let bias = Default::default();
        let a = ImuPreintegration::between(imu, t(0.1), t(0.3), bias, p).unwrap();
        let b = ImuPreintegration::between(imu, t(0.3), t(0.55), bias, p).unwrap();
        let direct = ImuPreintegration::between(imu, t(0.1), t(0.55), bias, p).unwrap();
        let merged = merge_preintegrations(&a, &b).unwrap();
        assert!((merged.delta_position() - direct.delta_position()).norm() < 1e-12);
        assert!((merged.sum_dt() - direct.sum_dt()).abs() < 1e-12);
    }

    /// Slides a window of 11 over `frames` frames (perturbed start), returns the last states.
    fn run_window(
        config: &EstimatorConfig,
        data: &crate::sim::SimData,
        frames: usize,
    ) -> (Vec<(f64, ImuState)>, usize, f64, f64) {
        let seq = &data.sequence;
        let p = params(config, 0.005);
        // Both runs start from the same 11 frames at the truth.
        let n0 = 11;
        let (mut window, mut fm) = truth_window(data, config, 0..n0);
        fm.triangulate(&window.camera_poses().unwrap());
        let opts = solvers::MarginalizationOptions::default();
        let (mut solve_ms, mut marg_ms, mut solves) = (0.0, 0.0, 0usize);
        let mut keyframe = true;
        for f in n0..=frames {
            let report = window.solve(&mut fm).unwrap();
            solve_ms += report.solve_ms + report.build_ms;
            solves += 1;
            window.reject_outliers(&mut fm).unwrap();
            if f == frames {
                break;
            }
            // Slide: oldest/second-newest as the keyframe decision of the last added frame.
            if window.len() > config.window_size {
                let r = window
                    .marginalize(MarginalizationKind::for_keyframe(keyframe), &mut fm, &opts)
                    .unwrap();
                marg_ms += r.ms;
            }
            // Add frame f, predicted by the IMU from the newest.
            let frame = &seq.frames[f];
            let last = window.state(window.len() - 1).unwrap();
            let t0 = window.time(window.len() - 1).unwrap();
            let pre = ImuPreintegration::between(
                &seq.imu,
                Timestamp::from_seconds(t0),
                Timestamp::from_seconds(frame.t),
                last.bias,
                p,
            )
            .unwrap();
            let guess = pre.predict(&last);
            window.push_frame(frame.t, &guess, Some(pre)).unwrap();
            keyframe = fm.add_frame(window.len() - 1, frame, 0.0);
            fm.triangulate(&window.camera_poses().unwrap());
        }
        (
            window.states().unwrap(),
            window.problem().num_parameter_blocks(),
            solve_ms / solves as f64,
            marg_ms / solves as f64,
        )
    }

    #[test]
    fn marginalised_window_stays_bounded_and_agrees_with_the_batch_solve() {
        let sim = SimConfig {
            duration: 3.2,
            ..Default::default()
        };
        let data = simulate(&sim);
        let config = sim_config(&sim);
        let frames = 60;
        let (sliding, blocks, solve_ms, marg_ms) = run_window(&config, &data, frames);
        // Bounded: 11 frames × 2 blocks + extrinsic + td + the features.
        assert_eq!(sliding.len(), config.window_size + 1);
        assert!(blocks < 2 * 11 + 2 + 400, "{blocks} blocks");
        // Batch: every frame in one window, no marginalisation.
        let batch_config = EstimatorConfig {
            window_size: frames + 5,
            max_num_iterations: 30,
            max_solver_time: 30.0,
            // All tracks: a bound on the number would favour the long, old ones.
            max_window_features: 0,
            ..config.clone()
        };
        let (batch, _, _, _) = run_window(&batch_config, &data, frames);
        let (t_s, x_s) = sliding.last().unwrap();
        let (t_b, x_b) = batch.last().unwrap();
        assert_eq!(t_s, t_b);
        let gt = data.ground_truth_at(*t_s).unwrap().state;
        let dp = (x_s.t_wb.translation - x_b.t_wb.translation).norm();
        let dq = x_s.t_wb.rotation.angle_to(&x_b.t_wb.rotation).to_degrees();
        let e_s = (x_s.t_wb.translation - gt.t_wb.translation).norm();
        let e_b = (x_b.t_wb.translation - gt.t_wb.translation).norm();
        println!(
            "sliding vs batch at t = {t_s:.2}: |Δp| = {dp:.4} m, Δq = {dq:.4}°; errors to truth: sliding {e_s:.4} m, batch {e_b:.4} m; {solve_ms:.2} ms/solve, {marg_ms:.2} ms/marginalisation"
        );
        assert!(dp < 0.05 && dq < 0.3, "Δp {dp}, Δq {dq}");
        assert!(e_s < 0.1, "sliding error {e_s}");
    }
}
