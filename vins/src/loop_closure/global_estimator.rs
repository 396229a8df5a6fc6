//! The global estimator fed by the live VIO estimator: every keyframe marginalised out of
//! the sliding window ([`MarginalizedKeyframe`], with its tracked features and their 3-D
//! points) comes in with its image; it goes through the [`LoopDetector`] (FAST + BRIEF, BoW
//! query, verification, pose graph on its worker thread), and the run's trajectory is
//! corrected with the optimised keyframes.
//!
//! Correction of a VIO pose at time `t` in segment `s`: the 4-DOF drift
//! ([`Drift::from_poses`]) of the nearest keyframe of segment `s` at or before `t` (the first
//! one after `t` when there is none before), between its VIO and optimised poses; poses of a
//! segment without keyframes are returned unchanged.
//!
//! A verified loop also gives a [`RelocalizationRequest`] for the estimator's window
//! ([`GlobalEstimator::relocalization_request`], see `vins::estimator`'s relocalisation): the
//! loop keyframe's 3-D points matched to the query keyframe's tracked features, whose tracks
//! are still in the window when the query keyframe has just left it.

use factorgraph::lie::Se3;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::detector::{KeyframeInput, KeyframeReport, LoopDetector, TrackedCorner};
use super::pose_graph::{Drift, PoseGraphUpdate};
use super::LoopClosureError;
use crate::estimator::{MarginalizedKeyframe, RelocalizationMatch, RelocalizationRequest};
use crate::image::GrayImage;

/// Counts of a run (for reports).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct GlobalEstimatorSummary {
    /// Keyframes of this run given to the detector.
    pub keyframes: usize,
    /// Keyframes of the loaded map (0 without one).
    pub map_keyframes: usize,
    /// Loop edges accepted (relocalisations included).
    pub loops: usize,
    /// Loop edges to keyframes of the loaded map.
    pub relocalizations: usize,
    /// Image time (s) of the first keyframe relocalised against the map (the relocalisation
    /// is made when it leaves the sliding window, `window_size` frames or more later).
    pub first_relocalization_t: Option<f64>,
    /// Candidates rejected by verification or by the yaw / translation test.
    pub rejected_candidates: usize,
    /// Keyframes skipped (no image, or an invalid pose).
    pub skipped_keyframes: usize,
    /// Pose-graph updates seen while running (those polled, distinct in keyframes or loops).
    pub pose_graph_updates: usize,
    /// Largest pose-graph update time (s).
    pub max_pose_graph_update_s: f64,
    /// Relocalisation requests made for the estimator's window (loops with matched tracks).
    pub window_requests: usize,
}

/// A keyframe of this run: time, input segment, VIO pose, detector index.
#[derive(Debug, Clone, Copy, PartialEq)]
struct RunKeyframe {
    t: f64,
    segment: u32,
    t_wb: Se3,
    index: usize,
}

/// The detector fed with marginalised keyframes (see the module docs).
#[derive(Debug)]
pub struct GlobalEstimator {
    detector: LoopDetector,
    keyframes: Vec<RunKeyframe>,
    summary: GlobalEstimatorSummary,
    last_update_key: Option<(usize, usize)>,
    /// The newest pose-graph update polled.
    latest: Option<PoseGraphUpdate>,
}

fn se3(p: &[f64; 3], q: &[f64; 4]) -> Se3 {
    Se3::new(
        UnitQuaternion::from_quaternion(Quaternion::new(q[3], q[0], q[1], q[2])),
        Vector3::from(*p),
    )
}

impl GlobalEstimator {
    /// Around a detector (with a map already loaded into it, if any).
    pub fn new(detector: LoopDetector) -> Self {
        let summary = GlobalEstimatorSummary {
            map_keyframes: detector.map_len(),
            ..Default::default()
        };
        Self {
            detector,
            keyframes: Vec::new(),
            summary,
            last_update_key: None,
            latest: None,
        }
    }

    /// The detector.
    pub fn detector(&self) -> &LoopDetector {
        &self.detector
    }

    /// The detector, mutably (e.g. to save the map).
    pub fn detector_mut(&mut self) -> &mut LoopDetector {
        &mut self.detector
    }

    /// The counts so far.
    pub fn summary(&self) -> &GlobalEstimatorSummary {
        &self.summary
    }

    /// Records a keyframe that could not be processed (no image).
    pub fn skip_keyframe(&mut self) {
        self.summary.skipped_keyframes += 1;
    }

    /// Processes a marginalised keyframe with its image. The features' 3-D points go to the
    /// detector in the VIO world frame (`p_w = T_wb T_bc p_c` with the keyframe's own `T_bc`).
    pub fn add_keyframe(
        &mut self,
        keyframe: &MarginalizedKeyframe,
        image: &GrayImage,
    ) -> Result<KeyframeReport, LoopClosureError> {
        let corners: Vec<TrackedCorner> = keyframe
            .features
            .iter()
            .map(|f| TrackedCorner {
                uv: [f.uv[0] as f32, f.uv[1] as f32],
                p_w: keyframe.point_world(f).map(Into::into),
            })
            .collect();
        let report = self.detector.add_keyframe(&KeyframeInput {
            time: keyframe.t,
            image,
            corners: &corners,
            p_wb: keyframe.p_wb,
            q_wb: keyframe.q_wb,
            segment: keyframe.segment as usize,
        });
        let report = match report {
            Ok(r) => r,
            Err(e) => {
                self.summary.skipped_keyframes += 1;
                return Err(e);
            }
        };
        self.keyframes.push(RunKeyframe {
            t: keyframe.t,
            segment: keyframe.segment,
            t_wb: keyframe.t_wb(),
            index: report.index,
        });
        self.summary.keyframes += 1;
        if report.loop_edge.is_some() {
            self.summary.loops += 1;
            if report.relocalization {
                self.summary.relocalizations += 1;
                self.summary
                    .first_relocalization_t
                    .get_or_insert(keyframe.t);
            }
        } else if report.candidate.is_some() {
            self.summary.rejected_candidates += 1;
        }
        self.poll();
        Ok(report)
    }

    /// The newest pose-graph update (non-blocking).
    pub fn poll(&mut self) -> Option<PoseGraphUpdate> {
        let u = self.detector.pose_graph().poll()?.clone();
        let key = (u.num_keyframes, u.num_loops);
        if self.last_update_key != Some(key) {
            self.last_update_key = Some(key);
            self.summary.pose_graph_updates += 1;
            self.summary.max_pose_graph_update_s =
                self.summary.max_pose_graph_update_s.max(u.solve_time_s);
            self.latest = Some(u.clone());
        }
        Some(u)
    }

    /// The loop of `report` (made for `keyframe` by [`Self::add_keyframe`]) as a request for
    /// the estimator's window, or `None` without a loop edge or without a PnP inlier on a
    /// tracked feature.
    ///
    /// The loop keyframe `i` is held at its global pose `T_gb,i`: its optimised pose in the
    /// newest pose-graph update polled, else the pose it came with (a map keyframe's map pose,
    /// fixed). `T_gc,i = T_gb,i T_bc`. The PnP inliers `(loop feature l, query feature q)` with
    /// `q` one of the keyframe's tracked features (they come first, in order) give the
    /// matches `(track id of q, X_l)`. The initial drift takes the query's VIO pose `T_vb,j`
    /// to `T_gb,i T_ij` ([`Drift::from_poses`]).
    pub fn relocalization_request(
        &mut self,
        keyframe: &MarginalizedKeyframe,
        report: &KeyframeReport,
    ) -> Option<RelocalizationRequest> {
        let (edge, verified) = (report.loop_edge?, report.verified.as_ref()?);
        let loop_kf = self.detector.keyframe(edge.i)?;
        let matches: Vec<RelocalizationMatch> = verified
            .inlier_pairs
            .iter()
            .filter_map(|&(l, q)| {
                let f = keyframe.features.get(q)?;
                let p_l = (*loop_kf.points_c.get(l)?)?;
                Some(RelocalizationMatch {
                    track_id: f.id,
                    p_l,
                })
            })
            .collect();
        if matches.is_empty() {
            return None;
        }
        let t_gb = self
            .latest
            .as_ref()
            .and_then(|u| u.poses.get(edge.i))
            .map(|(p, q)| se3(p, q))
            .or_else(|| self.detector.input_pose(edge.i))?;
        let request = RelocalizationRequest {
            query_t: keyframe.t,
            t_gc_loop: t_gb.compose(&self.detector.t_bc()),
            matches,
            initial_drift: Drift::from_poses(&keyframe.t_wb(), &t_gb.compose(&edge.t_ij)),
            to_map: report.relocalization,
        };
        self.summary.window_requests += 1;
        Some(request)
    }

    /// Waits for a final pose-graph update over every keyframe.
    pub fn finish(&mut self) -> Result<PoseGraphUpdate, LoopClosureError> {
        let u = self.detector.pose_graph().flush()?;
        if let Some(e) = &u.error {
            return Err(LoopClosureError::Solve(e.clone()));
        }
        Ok(u)
    }

    /// This run's keyframes as `(t, segment, VIO T_wb, corrected T_wb)` after `update`.
    pub fn keyframe_poses(&self, update: &PoseGraphUpdate) -> Vec<(f64, u32, Se3, Se3)> {
        self.keyframes
            .iter()
            .filter_map(|k| {
                let (p, q) = update.poses.get(k.index)?;
                Some((k.t, k.segment, k.t_wb, se3(p, q)))
            })
            .collect()
    }

    /// The corrected pose of a VIO pose at `t` in `segment` (see the module docs): the drift of
    /// the newest keyframe at or before `t` that `update` covers (an update computed before
    /// the newest keyframes were added still corrects the live pose by the drift it knows).
    pub fn correct(&self, update: &PoseGraphUpdate, t: f64, segment: u32, t_wb: &Se3) -> Se3 {
        let of_segment = |k: &&RunKeyframe| k.segment == segment && k.index < update.poses.len();
        let before = self
            .keyframes
            .iter()
            .filter(of_segment)
            .take_while(|k| k.t <= t)
            .last();
        let Some(k) = before.or_else(|| self.keyframes.iter().find(of_segment)) else {
            return *t_wb;
        };
        let Some((p, q)) = update.poses.get(k.index) else {
            return *t_wb;
        };
        let drift = Drift::from_poses(&k.t_wb, &se3(p, q));
        let (p, q) = drift.apply(&t_wb.translation, &t_wb.rotation);
        Se3::new(q, p)
    }
}
