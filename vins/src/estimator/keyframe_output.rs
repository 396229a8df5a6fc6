//! Keyframes leaving the sliding window: the estimator's output to the global estimator
//! ([`crate::loop_closure`], VINS-Mono's `pose_graph` node).
//!
//! When the second-newest frame was a keyframe, the oldest window frame is marginalised
//! ([`super::MarginalizationKind::Oldest`]). Just before, with the window solved, its state is
//! captured as a [`MarginalizedKeyframe`]: time, `T_wb = (q_wb, p_wb)`, the extrinsic `T_bc`,
//! and every feature it observes with its track id, pixel, normalised point and — when the
//! feature's depth is solved — its 3-D point in that keyframe's camera frame,
//! `p_c = m / λ` (`m = [x, y, 1]` the normalised anchor ray, `λ` its inverse depth: a
//! feature seen in the oldest frame is anchored there, tracks being consecutive).
//!
//! The output is off by default (nothing is kept); [`crate::estimator::Estimator::set_keyframe_output`]
//! turns it on and [`crate::estimator::Estimator::drain_keyframes`] takes the captured keyframes.

use factorgraph::lie::Se3;
use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::feature_manager::{DepthStatus, FeatureManager};
use super::window::{SlidingWindow, WindowError};

/// One feature of a marginalised keyframe.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct KeyframeFeature {
    /// Track id (the front end's feature id).
    pub id: u64,
    /// Pixel `(x, y)` in the keyframe image.
    pub uv: [f64; 2],
    /// Normalised image point `[x, y]` (undistorted, `z = 1`).
    pub normalized: [f64; 2],
    /// 3-D point `p_c` in the keyframe's camera frame (m), when the depth is solved.
    pub p_c: Option<[f64; 3]>,
}

/// A keyframe at the moment it is marginalised out of the window.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MarginalizedKeyframe {
    /// Running number of the keyframes output by this estimator (`0, 1, …`).
    pub index: u64,
    /// Image time (s).
    pub t: f64,
    /// Trajectory segment (incremented at every reset).
    pub segment: u32,
    /// `p_wb` (m, VIO world frame).
    pub p_wb: Vector3<f64>,
    /// `q_wb`.
    pub q_wb: UnitQuaternion<f64>,
    /// The extrinsic `T_bc` (camera to body) of the window.
    pub t_bc: Se3,
    /// The features observed in the keyframe.
    pub features: Vec<KeyframeFeature>,
}

impl MarginalizedKeyframe {
    /// `T_wb`.
    pub fn t_wb(&self) -> Se3 {
        Se3::new(self.q_wb, self.p_wb)
    }

    /// `T_wc = T_wb T_bc`.
    pub fn t_wc(&self) -> Se3 {
        self.t_wb().compose(&self.t_bc)
    }

    /// The 3-D point of feature `f` in the VIO world frame, `p_w = T_wc p_c`.
    pub fn point_world(&self, f: &KeyframeFeature) -> Option<Vector3<f64>> {
        f.p_c
            .map(|p| self.t_wc().transform_point(&Vector3::from(p)))
    }
}

/// The estimator's keyframe output: enabled or not, the running number, the captured keyframes.
#[derive(Debug, Clone, Default)]
pub(crate) struct KeyframeOutput {
    pub(crate) enabled: bool,
    next_index: u64,
    pending: Vec<MarginalizedKeyframe>,
}

impl KeyframeOutput {
    /// Captures the oldest window frame (call before it is marginalised).
    pub(crate) fn capture(
        &mut self,
        window: &SlidingWindow,
        features: &FeatureManager,
        segment: u32,
    ) -> Result<(), WindowError> {
        if !self.enabled || window.is_empty() {
            return Ok(());
        }
        let state = window.state(0)?;
        let t = window.time(0)?;
        let observed = features
            .features()
            .filter(|f| f.start_frame == 0)
            .filter_map(|f| {
                let o = f.observations.first()?;
                let solved = f.status == DepthStatus::Solved
                    && f.inverse_depth.is_finite()
                    && f.inverse_depth > 0.0;
                let p_c = solved.then(|| (o.point / f.inverse_depth).into());
                Some(KeyframeFeature {
                    id: f.id,
                    uv: [o.uv.x, o.uv.y],
                    normalized: [o.point.x / o.point.z, o.point.y / o.point.z],
                    p_c,
                })
            })
            .collect();
        self.pending.push(MarginalizedKeyframe {
            index: self.next_index,
            t,
            segment,
            p_wb: state.t_wb.translation,
            q_wb: state.t_wb.rotation,
            t_bc: window.extrinsic(),
            features: observed,
        });
        self.next_index += 1;
        Ok(())
    }

    /// Takes the captured keyframes (oldest first).
    pub(crate) fn drain(&mut self) -> Vec<MarginalizedKeyframe> {
        std::mem::take(&mut self.pending)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use std::sync::Arc;

    use factors::imu::Timestamp;

    use crate::estimator::window::tests::sim_config;
    use crate::estimator::{Estimator, TruthInitializer};
    use crate::sim::{simulate, SimConfig, SimData};

    fn run(data: &Arc<SimData>, sim: &SimConfig, enabled: bool) -> Estimator {
        let truth = data.clone();
        let mut est = Estimator::with_initializer(
            sim_config(sim),
            Box::new(TruthInitializer(move |t| {
                truth.ground_truth_at(t).map(|g| g.state)
            })),
        )
        .unwrap();
        est.set_keyframe_output(enabled);
        let mut imu = data.sequence.imu.iter().peekable();
        for frame in &data.sequence.frames {
            while let Some(s) = imu.next_if(|s| s.time <= Timestamp::from_seconds(frame.t)) {
                est.push_imu(*s);
            }
            if let Some(s) = imu.next() {
                est.push_imu(*s);
            }
            est.push_frame(frame);
        }
        est
    }

    #[test]
    fn marginalised_keyframes_carry_the_window_pose_and_points() {
        let sim = SimConfig {
            duration: 4.0,
            ..Default::default()
        };
        let data = Arc::new(simulate(&sim));
        let mut est = run(&data, &sim, true);
        let kfs = est.drain_keyframes();
        assert!(kfs.len() >= 10, "{} keyframes", kfs.len());
        assert!(est.drain_keyframes().is_empty());
        let (mut errors, mut with_depth, mut total) = (Vec::new(), 0usize, 0usize);
        let mut worst_pose = 0.0f64;
        for (k, kf) in kfs.iter().enumerate() {
            assert_eq!(kf.index, k as u64);
            assert!(k == 0 || kf.t > kfs[k - 1].t);
            let g = data.ground_truth_at(kf.t).unwrap();
            worst_pose = worst_pose.max((kf.p_wb - g.state.t_wb.translation).norm());
            assert!(!kf.features.is_empty());
            for f in &kf.features {
                total += 1;
                if let Some(p) = kf.point_world(f) {
                    with_depth += 1;
                    errors.push((p - data.landmarks[f.id as usize]).norm());
                }
            }
        }
        errors.sort_by(f64::total_cmp);
        let median = errors[errors.len() / 2];
        println!(
            "{} keyframes, {total} features, {with_depth} with depth, median point error {median:.4} m, \
             largest keyframe position error {worst_pose:.4} m",
            kfs.len()
        );
        assert!(worst_pose < 0.2, "{worst_pose}");
        assert!(with_depth * 2 > total);
        // Triangulated from the window (1 px noise, landmarks metres away): decimetres.
        assert!(median < 0.3, "{median}");
        // Off by default: nothing kept.
        let mut off = run(&data, &sim, false);
        assert!(off.drain_keyframes().is_empty());
    }
}
