//! The feature manager: every feature track seen in the sliding window, its observations, and
//! its inverse depth in the anchor (first) frame (VINS-Mono's `FeatureManager`).
//!
//! A feature seen from window frame `s` (its *start* or anchor frame) on is observed in the
//! consecutive frames `s, s+1, …, s+n−1` (tracks are consecutive: a frame that leaves the window
//! takes its observation with it). Its depth is parameterised by the inverse depth `λ` of the
//! anchor ray `m_s = [x, y, 1]`: `P_cs = m_s / λ`.
//!
//! Keyframe decision ([`FeatureManager::add_frame`], VINS-Mono `addFeatureCheckParallax`): with
//! the frame just added at index `k`, the parallax of a feature tracked in both `k−2` and `k−1`
//! is `|m_{k−1} − m_{k−2}|` on the normalised plane (VINS-Mono's "compensated" parallax, whose
//! rotation compensation is the identity in its code; the same here); the second-newest frame
//! `k−1` is a keyframe when the average parallax times `focal_length` is at least
//! `keyframe_parallax` px, or when fewer than `min_tracked_for_keyframe` features were tracked
//! into the new frame.

use std::collections::BTreeMap;

use factorgraph::lie::Se3;
use nalgebra::{Vector2, Vector3};
use serde::{Deserialize, Serialize};

use crate::geometry::triangulation::triangulate_dlt;
use crate::types::CameraFrame;

/// Options of the [`FeatureManager`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct FeatureManagerOptions {
    /// Focal length (px) that converts normalised-plane distances to pixels.
    pub focal_length: f64,
    /// Average parallax (px) above which the second-newest frame is a keyframe.
    pub keyframe_parallax: f64,
    /// Fewer features tracked into a new frame than this makes the second-newest a keyframe
    /// (VINS-Mono: 20).
    pub min_tracked_for_keyframe: usize,
    /// Minimum number of observations of a feature used in the optimisation (VINS-Mono: 2).
    pub min_track_length: usize,
    /// Depth (m) given to a feature whose triangulation fails or lands closer than
    /// `min_depth` (VINS-Mono's `INIT_DEPTH` = 5).
    pub initial_depth: f64,
    /// Smallest accepted triangulated depth (m) (VINS-Mono: 0.1).
    pub min_depth: f64,
    /// Smallest rotation-compensated parallax (px at `focal_length`) between a feature's anchor
    /// ray and one of its other rays for it to be triangulated and enter the window solve
    /// (beyond VINS-Mono, which triangulates every track of two or more frames). Two rays
    /// `p` px apart with `σ` px noise fix the depth to a relative error of about `√2 σ / p`:
    /// below a few `σ` the depth is noise, and a track seen from a (nearly) static camera
    /// (a stationary start) would enter the solve with an arbitrary depth that the first
    /// motion turns into gross reprojection errors. 0 disables.
    pub min_triangulation_parallax: f64,
}

impl Default for FeatureManagerOptions {
    fn default() -> Self {
        Self {
            focal_length: 460.0,
            keyframe_parallax: 10.0,
            min_tracked_for_keyframe: 20,
            min_track_length: 2,
            initial_depth: 5.0,
            min_depth: 0.1,
            min_triangulation_parallax: 5.0,
        }
    }
}

/// Where a feature's depth stands (VINS-Mono's `solve_flag`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum DepthStatus {
    /// Not triangulated yet.
    Unknown,
    /// Triangulated or optimised, positive.
    Solved,
    /// The optimisation put it behind the anchor camera; removed at the next clean-up.
    Failed,
}

/// One observation of a feature in one window frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackObservation {
    /// Normalised image point `[x, y, 1]`.
    pub point: Vector3<f64>,
    /// Pixel.
    pub uv: Vector2<f64>,
    /// Velocity of the normalised point (1/s).
    pub velocity: Vector2<f64>,
    /// Image time (s, image clock).
    pub t: f64,
    /// Camera–IMU time offset (s) in use when the frame was added.
    pub td: f64,
}

/// A feature track in the window.
#[derive(Debug, Clone, PartialEq)]
pub struct Feature {
    /// Track id.
    pub id: u64,
    /// Window index of the anchor (first) observation.
    pub start_frame: usize,
    /// Observations in frames `start_frame, start_frame + 1, …`.
    pub observations: Vec<TrackObservation>,
    /// Inverse depth `λ` (1/m) of the anchor ray `[x, y, 1]`.
    pub inverse_depth: f64,
    /// Whether `inverse_depth` is known.
    pub status: DepthStatus,
    /// Window solves whose result was written into `inverse_depth` since it was last
    /// (re-)initialised: a feature with at least two has been consistent with one solved window
    /// already (an *established* feature, see [`FeatureManager::is_established`]).
    pub solves: u32,
}

impl Feature {
    /// Window index of the last observation.
    pub fn end_frame(&self) -> usize {
        self.start_frame + self.observations.len().saturating_sub(1)
    }

    /// Depth (m) of the anchor point along the camera z axis, `1/λ`.
    pub fn depth(&self) -> f64 {
        1.0 / self.inverse_depth
    }

    /// The observation in window frame `frame`, if any.
    pub fn observation(&self, frame: usize) -> Option<&TrackObservation> {
        frame
            .checked_sub(self.start_frame)
            .and_then(|k| self.observations.get(k))
    }
}

/// All feature tracks of the window, by id (a `BTreeMap`: iteration order, hence the
/// optimisation, is deterministic).
#[derive(Debug, Clone, Default)]
pub struct FeatureManager {
    options: FeatureManagerOptions,
    features: BTreeMap<u64, Feature>,
    last_track_count: usize,
}

impl FeatureManager {
    /// An empty manager.
    pub fn new(options: FeatureManagerOptions) -> Self {
        Self {
            options,
            features: BTreeMap::new(),
            last_track_count: 0,
        }
    }

    /// The options.
    pub fn options(&self) -> &FeatureManagerOptions {
        &self.options
    }

    /// Number of features.
    pub fn len(&self) -> usize {
        self.features.len()
    }

    /// Whether there are no features.
    pub fn is_empty(&self) -> bool {
        self.features.is_empty()
    }

    /// Removes everything (a reset).
    pub fn clear(&mut self) {
        self.features.clear();
        self.last_track_count = 0;
    }

    /// The features, by increasing id.
    pub fn features(&self) -> impl Iterator<Item = &Feature> + '_ {
        self.features.values()
    }

    /// The features, mutably.
    pub fn features_mut(&mut self) -> impl Iterator<Item = &mut Feature> + '_ {
        self.features.values_mut()
    }

    /// One feature.
    pub fn feature(&self, id: u64) -> Option<&Feature> {
        self.features.get(&id)
    }

    /// Number of features tracked into the last added frame from an earlier one.
    pub fn last_track_count(&self) -> usize {
        self.last_track_count
    }

    /// Whether feature `f` enters the optimisation of a window whose newest frame is `newest`:
    /// at least `min_track_length` observations, anchored before the last two frames
    /// (VINS-Mono: `used_num >= 2 && start_frame < WINDOW_SIZE - 2`), depth solved (triangulated
    /// or optimised: not failed, nor still waiting for parallax).
    pub fn is_usable(&self, f: &Feature, newest: usize) -> bool {
        f.observations.len() >= self.options.min_track_length.max(2)
            && f.start_frame + 2 < newest
            && f.status == DepthStatus::Solved
    }

    /// Whether feature `id` is *established*: its depth went through at least one window solve
    /// before the latest (`solves ≥ 2`), so its track was consistent with an earlier solved
    /// window. A feature triangulated just now, possibly from a short baseline (a stationary
    /// start), is not.
    pub fn is_established(&self, id: u64) -> bool {
        self.features.get(&id).is_some_and(|f| f.solves >= 2)
    }

    /// Number of usable features.
    pub fn usable_count(&self, newest: usize) -> usize {
        self.features
            .values()
            .filter(|f| self.is_usable(f, newest))
            .count()
    }

    /// Adds the observations of `frame` as window frame `frame_index` (the newest) and returns
    /// whether the second-newest frame is a keyframe (see the module docs).
    pub fn add_frame(&mut self, frame_index: usize, frame: &CameraFrame, td: f64) -> bool {
        let mut tracked = 0;
        for o in &frame.observations {
            let obs = TrackObservation {
                point: o.point,
                uv: o.uv,
                velocity: o.velocity,
                t: frame.t,
                td,
            };
            match self.features.get_mut(&o.feature_id) {
                // A continuing track must end in the previous frame; anything else (a
                // duplicated id in one frame, a track re-appearing after a gap) restarts it.
                Some(f) if f.end_frame() + 1 == frame_index => {
                    f.observations.push(obs);
                    tracked += 1;
                }
                Some(f) if f.end_frame() == frame_index => {}
                _ => {
                    self.features.insert(
                        o.feature_id,
                        Feature {
                            id: o.feature_id,
                            start_frame: frame_index,
                            observations: vec![obs],
                            inverse_depth: 1.0 / self.options.initial_depth,
                            status: DepthStatus::Unknown,
                            solves: 0,
                        },
                    );
                }
            }
        }
        self.last_track_count = tracked;
        if frame_index < 2 || tracked < self.options.min_tracked_for_keyframe {
            return true;
        }
        let (i, j) = (frame_index - 2, frame_index - 1);
        let (mut sum, mut count) = (0.0, 0usize);
        for f in self.features.values() {
            if let (Some(a), Some(b)) = (f.observation(i), f.observation(j)) {
                sum += (a.point.xy() - b.point.xy()).norm();
                count += 1;
            }
        }
        if count == 0 {
            return true;
        }
        sum / count as f64 * self.options.focal_length >= self.options.keyframe_parallax
    }

    /// Triangulates every usable feature whose depth is unknown from the camera poses
    /// `T_wc` of the window frames (index = window index), DLT over all its observations
    /// (VINS-Mono `triangulate`), once its rotation-compensated parallax reaches
    /// `min_triangulation_parallax` (until then it stays [`DepthStatus::Unknown`] and out of
    /// the solve). A failed or too close triangulation gets `initial_depth`.
    /// Returns the number of features triangulated.
    pub fn triangulate(&mut self, poses_wc: &[Se3]) -> usize {
        let newest = poses_wc.len().saturating_sub(1);
        let options = self.options;
        let mut count = 0;
        let mut cams: Vec<Se3> = Vec::new();
        let mut rays: Vec<Vector3<f64>> = Vec::new();
        for f in self.features.values_mut() {
            let usable = f.observations.len() >= options.min_track_length.max(2)
                && f.start_frame + 2 < newest.max(2);
            if f.status != DepthStatus::Unknown || !usable || f.end_frame() > newest {
                continue;
            }
            if options.min_triangulation_parallax > 0.0 {
                // Rotation-compensated parallax: the angle between the anchor ray and each
                // other ray, both in the world frame.
                let anchor =
                    (poses_wc[f.start_frame].rotation * f.observations[0].point).normalize();
                let max_angle = f
                    .observations
                    .iter()
                    .enumerate()
                    .skip(1)
                    .map(|(k, o)| {
                        let ray = (poses_wc[f.start_frame + k].rotation * o.point).normalize();
                        anchor.cross(&ray).norm().atan2(anchor.dot(&ray))
                    })
                    .fold(0.0, f64::max);
                if max_angle * options.focal_length < options.min_triangulation_parallax {
                    continue;
                }
            }
            cams.clear();
            rays.clear();
            for (k, o) in f.observations.iter().enumerate() {
                cams.push(poses_wc[f.start_frame + k].inverse());
                rays.push(o.point);
            }
            let depth = triangulate_dlt(&cams, &rays)
                .ok()
                .map(|p| cams[0].transform_point(&p).z)
                .filter(|z| z.is_finite() && *z >= options.min_depth);
            f.inverse_depth = 1.0 / depth.unwrap_or(options.initial_depth);
            f.status = DepthStatus::Solved;
            count += 1;
        }
        count
    }

    /// Sets the inverse depth of feature `id` after an optimisation; a non-positive depth marks
    /// it [`DepthStatus::Failed`].
    pub fn set_inverse_depth(&mut self, id: u64, inverse_depth: f64) {
        if let Some(f) = self.features.get_mut(&id) {
            f.inverse_depth = inverse_depth;
            f.solves = f.solves.saturating_add(1);
            f.status = if inverse_depth > 0.0 && inverse_depth.is_finite() {
                DepthStatus::Solved
            } else {
                DepthStatus::Failed
            };
        }
    }

    /// Removes the features whose depth failed; returns how many.
    pub fn remove_failures(&mut self) -> usize {
        let before = self.features.len();
        self.features.retain(|_, f| f.status != DepthStatus::Failed);
        before - self.features.len()
    }

    /// Removes the given features (outliers).
    pub fn remove_features(&mut self, ids: &[u64]) {
        for id in ids {
            self.features.remove(id);
        }
    }

    /// The oldest frame leaves the window before initialisation: anchors shift down; features
    /// anchored in it lose their first observation (VINS-Mono `removeBack`).
    pub fn remove_back(&mut self) {
        self.features.retain(|_, f| {
            if f.start_frame != 0 {
                f.start_frame -= 1;
                return true;
            }
            f.observations.remove(0);
            f.status = DepthStatus::Unknown;
            f.solves = 0;
            !f.observations.is_empty()
        });
    }

    /// The oldest frame (camera pose `old_wc`) leaves the window; a feature anchored in it is
    /// re-anchored in the next frame (new pose `new_wc`) with its depth transferred, or dropped
    /// when fewer than two observations remain (VINS-Mono `removeBackShiftDepth`):
    ///
    /// ```text
    /// P_w = T_w,old · (m_old / λ),   P_new = T_w,newᵀ P_w,   λ' = 1 / P_new.z
    /// ```
    pub fn remove_back_shift_depth(&mut self, old_wc: &Se3, new_wc: &Se3) {
        let initial_depth = self.options.initial_depth;
        let min_depth = self.options.min_depth;
        self.features.retain(|_, f| {
            if f.start_frame != 0 {
                f.start_frame -= 1;
                return true;
            }
            let anchor = f.observations.remove(0);
            if f.observations.len() < 2 {
                return false;
            }
            if f.status == DepthStatus::Solved {
                let p_w = old_wc.transform_point(&(anchor.point / f.inverse_depth));
                let z = new_wc.inverse_transform_point(&p_w).z;
                if z.is_finite() && z >= min_depth {
                    f.inverse_depth = 1.0 / z;
                } else {
                    f.inverse_depth = 1.0 / initial_depth;
                    f.status = DepthStatus::Unknown;
                    f.solves = 0;
                }
            }
            true
        });
    }

    /// The second-newest frame (index `newest − 1`) leaves the window and the newest takes its
    /// index (VINS-Mono `removeFront`): its observations are erased; features anchored in the
    /// newest frame shift down.
    pub fn remove_front(&mut self, newest: usize) {
        let Some(second) = newest.checked_sub(1) else {
            return;
        };
        self.features.retain(|_, f| {
            if f.start_frame == newest {
                f.start_frame = second;
                return true;
            }
            if f.end_frame() < second {
                return true;
            }
            let j = second - f.start_frame;
            f.observations.remove(j);
            if j == 0 {
                // Anchored in the removed frame: the anchor ray changed, the depth is stale.
                f.status = DepthStatus::Unknown;
                f.solves = 0;
                f.inverse_depth = 1.0 / self.options.initial_depth;
            }
            !f.observations.is_empty()
        });
    }

    /// Drops every observation of window frames `≥ frame` (used when a frame is rejected after
    /// being added).
    pub fn truncate_frames(&mut self, frame: usize) {
        self.features.retain(|_, f| {
            if f.start_frame >= frame {
                return false;
            }
            f.observations.truncate(frame - f.start_frame);
            true
        });
    }

    /// The ids of features seen in both window frames `i` and `j`, with their normalised
    /// points there (for relative-pose estimation).
    pub fn correspondences(&self, i: usize, j: usize) -> Vec<(Vector3<f64>, Vector3<f64>)> {
        self.features
            .values()
            .filter_map(|f| Some((f.observation(i)?.point, f.observation(j)?.point)))
            .collect()
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::types::FeatureObservation;
    use nalgebra::UnitQuaternion;

    fn frame(t: f64, points: &[(u64, Vector3<f64>)]) -> CameraFrame {
        CameraFrame {
            t,
            observations: points
                .iter()
                .map(|(id, p)| FeatureObservation {
                    feature_id: *id,
                    uv: Vector2::new(460.0 * p.x / p.z + 376.0, 460.0 * p.y / p.z + 240.0),
                    point: p / p.z,
                    velocity: Vector2::zeros(),
                })
                .collect(),
        }
    }

    /// Cameras along x looking along z at points 5–8 m away; frame k at x = `step`·k.
    fn scene(step: f64, frames: usize) -> (Vec<Se3>, Vec<Vector3<f64>>, Vec<CameraFrame>) {
        let points: Vec<Vector3<f64>> = (0..40)
            .map(|i| {
                let i = i as f64;
                Vector3::new(
                    (i * 0.37).sin() * 2.0,
                    (i * 0.73).cos(),
                    5.0 + (i * 0.11) % 3.0,
                )
            })
            .collect();
        let poses: Vec<Se3> = (0..frames)
            .map(|k| {
                Se3::new(
                    UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.01 * k as f64, 0.0)),
                    Vector3::new(step * k as f64, 0.0, 0.0),
                )
            })
            .collect();
        let frames = poses
            .iter()
            .enumerate()
            .map(|(k, t_wc)| {
                let obs: Vec<(u64, Vector3<f64>)> = points
                    .iter()
                    .enumerate()
                    .map(|(i, p)| (i as u64, t_wc.inverse_transform_point(p)))
                    .collect();
                frame(0.1 * k as f64, &obs)
            })
            .collect();
        (poses, points, frames)
    }

    #[test]
    fn keyframe_decision_follows_parallax() {
        // Large motion: every frame is a keyframe; tiny motion: none after the first two.
        for (step, expect) in [(0.3, true), (0.001, false)] {
            let (_, _, frames) = scene(step, 5);
            let mut fm = FeatureManager::new(FeatureManagerOptions::default());
            let mut decisions = Vec::new();
            for (k, f) in frames.iter().enumerate() {
                decisions.push(fm.add_frame(k, f, 0.0));
            }
            assert!(decisions[0] && decisions[1]);
            assert!(
                decisions[2..].iter().all(|d| *d == expect),
                "{step}: {decisions:?}"
            );
            assert_eq!(fm.last_track_count(), 40);
        }
    }

    #[test]
    fn triangulation_and_re_anchoring_keep_the_points() {
        let (poses, points, frames) = scene(0.2, 6);
        let mut fm = FeatureManager::new(FeatureManagerOptions::default());
        for (k, f) in frames.iter().enumerate() {
            fm.add_frame(k, f, 0.0);
        }
        assert_eq!(fm.triangulate(&poses), 40);
        let check = |fm: &FeatureManager, anchor: &Se3| {
            for f in fm.features() {
                let p = anchor.transform_point(&(f.observations[0].point * f.depth()));
                assert!((p - points[f.id as usize]).norm() < 1e-6, "{}", f.id);
            }
        };
        check(&fm, &poses[0]);
        fm.remove_back_shift_depth(&poses[0], &poses[1]);
        assert!(fm
            .features()
            .all(|f| f.start_frame == 0 && f.observations.len() == 5));
        check(&fm, &poses[1]);
        // Drop the second-newest frame (index 3 of 0..=4).
        fm.remove_front(4);
        assert!(fm.features().all(|f| f.observations.len() == 4));
        check(&fm, &poses[1]);
    }

    #[test]
    fn failures_outliers_and_short_tracks_are_removed() {
        let (_, _, frames) = scene(0.2, 3);
        let mut fm = FeatureManager::new(FeatureManagerOptions::default());
        for (k, f) in frames.iter().enumerate() {
            fm.add_frame(k, f, 0.0);
        }
        fm.set_inverse_depth(3, -0.2);
        assert_eq!(fm.remove_failures(), 1);
        fm.remove_features(&[4, 5]);
        assert_eq!(fm.len(), 37);
        // A feature seen only in the newest frame shifts with remove_front.
        let mut last = frames[2].clone();
        last.t = 0.3;
        last.observations[0].feature_id = 100;
        fm.add_frame(3, &last, 0.0);
        fm.remove_front(3);
        assert_eq!(fm.feature(100).unwrap().start_frame, 2);
        // Removing the oldest frame twice leaves tracks of length ≤ 2, which then go.
        fm.remove_back();
        fm.remove_back();
        assert!(fm.features().all(|f| f.observations.len() <= 2));
        fm.remove_back_shift_depth(&Se3::identity(), &Se3::identity());
        assert!(fm.features().all(|f| f.start_frame == 0 || f.id == 100));
    }
}
