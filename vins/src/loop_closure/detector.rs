//! The loop-closure pipeline (VINS-Mono's `pose_graph` node): a keyframe leaving the
//! sliding window comes in with its image, its tracked corners (with their 3-D points where
//! the estimator has them) and its VIO pose; then
//!
//! 1. FAST corners ([`fast9`]) on the image, BRIEF descriptors ([`BriefExtractor`]) of the
//!    tracked corners and of the FAST corners;
//! 2. the bag-of-words vector and direct index ([`Vocabulary`]), the loop test against the
//!    database ([`Database::detect`]), then the keyframe is added to it;
//! 3. geometric verification of a candidate ([`verify_loop`]) → `T_lq` (cameras), turned into
//!    the body-frame `T_ij = T_bc T_lq T_bc⁻¹`; VINS-Mono's sanity test: relative yaw below
//!    `max_loop_yaw_deg` and translation below `max_loop_translation`;
//! 4. the keyframe and the loop edge go to the pose graph ([`PoseGraphWorker`], own thread).
//!
//! Tracked corners' 3-D points are given in the VIO world frame (`p_w`) and stored in the
//! keyframe's camera frame, `p_c = T_bc⁻¹ T_wb⁻¹ p_w`, so later drift corrections do not
//! touch them.

use std::sync::Arc;

use factorgraph::lie::{rpy_from_quaternion, Se3};
use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::brief::BriefExtractor;
use super::database::{Database, DatabaseOptions, LoopCandidate};
use super::fast::{fast9, FastOptions};
use super::map::{LoopMap, MapKeyframe};
use super::pose_graph::{LoopEdge, PoseGraphOptions, PoseGraphWorker};
use super::verification::{verify_loop, KeyframeFeatures, VerificationOptions, VerifiedLoop};
use super::vocabulary::Vocabulary;
use super::LoopClosureError;
use crate::camera::Camera;
use crate::image::GrayImage;

/// Options of [`LoopDetector`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct LoopDetectorOptions {
    /// FAST corners of the keyframe image.
    pub fast: FastOptions,
    /// Keep at most this many FAST corners (strongest first; 0 = all, as VINS-Mono).
    pub max_fast_corners: usize,
    /// Level of the direct index (root = 0).
    pub direct_index_level: usize,
    /// Database loop test.
    pub database: DatabaseOptions,
    /// Geometric verification.
    pub verification: VerificationOptions,
    /// Largest relative yaw of an accepted loop (degrees; VINS-Mono: 30).
    pub max_loop_yaw_deg: f64,
    /// Largest relative translation of an accepted loop (m; VINS-Mono: 20).
    pub max_loop_translation: f64,
    /// The global pose graph.
    pub pose_graph: PoseGraphOptions,
}

impl Default for LoopDetectorOptions {
    fn default() -> Self {
        Self {
            fast: FastOptions::default(),
            max_fast_corners: 0,
            direct_index_level: 2,
            database: DatabaseOptions::default(),
            verification: VerificationOptions::default(),
            max_loop_yaw_deg: 30.0,
            max_loop_translation: 20.0,
            pose_graph: PoseGraphOptions::default(),
        }
    }
}

/// A corner tracked by the front end, with its triangulated point (VIO world frame, m) when
/// the estimator has one.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrackedCorner {
    /// Pixel `(x, y)`.
    pub uv: [f32; 2],
    /// `p_w` (VIO world frame).
    pub p_w: Option<[f64; 3]>,
}

/// A keyframe leaving the sliding window.
#[derive(Debug, Clone, Copy)]
pub struct KeyframeInput<'a> {
    /// Time stamp (s).
    pub time: f64,
    /// The image.
    pub image: &'a GrayImage,
    /// The tracked corners.
    pub corners: &'a [TrackedCorner],
    /// VIO position `p_wb` (m).
    pub p_wb: Vector3<f64>,
    /// VIO orientation `q_wb`.
    pub q_wb: UnitQuaternion<f64>,
    /// VIO segment (incremented by the caller at every estimator reset).
    pub segment: usize,
}

/// What happened to one keyframe.
#[derive(Debug, Clone, PartialEq)]
pub struct KeyframeReport {
    /// Keyframe index (database and pose graph).
    pub index: usize,
    /// FAST corners kept.
    pub num_fast: usize,
    /// The database's loop candidate.
    pub candidate: Option<LoopCandidate>,
    /// The verification result of the candidate.
    pub verified: Option<VerifiedLoop>,
    /// The loop edge sent to the pose graph.
    pub loop_edge: Option<LoopEdge>,
    /// Why a candidate was rejected.
    pub rejection: Option<String>,
    /// Whether the loop edge goes to a keyframe of a loaded map (a relocalisation).
    pub relocalization: bool,
}

/// The loop-closure pipeline (see the module docs).
#[derive(Debug)]
pub struct LoopDetector {
    options: LoopDetectorOptions,
    camera: Camera,
    t_bc: Se3,
    vocabulary: Arc<Vocabulary>,
    extractor: BriefExtractor,
    database: Database,
    keyframes: Vec<KeyframeFeatures>,
    times: Vec<f64>,
    /// Pose-graph segment of every keyframe.
    segments: Vec<usize>,
    /// The pose every keyframe came with: map keyframes their map pose (held fixed), the
    /// run's keyframes their VIO pose.
    input_poses: Vec<Se3>,
    loops: Vec<LoopEdge>,
    pose_graph: PoseGraphWorker,
    /// Keyframes `0..map_len` come from a loaded map.
    map_len: usize,
    /// Added to the input segments (past the map's segments).
    segment_offset: usize,
}

impl LoopDetector {
    /// A detector for `camera` with extrinsic `T_bc` (camera to body), a vocabulary and a
    /// BRIEF extractor (its pattern must be the vocabulary's).
    pub fn new(
        camera: Camera,
        t_bc: Se3,
        vocabulary: Arc<Vocabulary>,
        extractor: BriefExtractor,
        options: LoopDetectorOptions,
    ) -> Self {
        Self {
            options,
            camera,
            t_bc,
            vocabulary,
            extractor,
            database: Database::new(options.database),
            keyframes: Vec::new(),
            times: Vec::new(),
            segments: Vec::new(),
            input_poses: Vec::new(),
            loops: Vec::new(),
            pose_graph: PoseGraphWorker::spawn(options.pose_graph),
            map_len: 0,
            segment_offset: 0,
        }
    }

    /// Number of keyframes of the loaded map (0 without one); the run's keyframes follow.
    pub fn map_len(&self) -> usize {
        self.map_len
    }

    /// Pose-graph segment of keyframe `k` (a run's segments follow the map's).
    pub fn segment(&self, k: usize) -> Option<usize> {
        self.segments.get(k).copied()
    }

    /// The pose-graph segment of the input segment `segment`.
    pub fn graph_segment(&self, segment: usize) -> usize {
        segment + self.segment_offset
    }

    /// The map of everything added so far (keyframes with their features, BoW vectors and
    /// corrected poses, loop edges); waits for a pose-graph update.
    pub fn to_map(&mut self) -> Result<LoopMap, LoopClosureError> {
        let update = self.pose_graph.flush()?;
        let keyframes = (0..self.keyframes.len())
            .map(|k| {
                let (p, q) = update
                    .poses
                    .get(k)
                    .ok_or_else(|| LoopClosureError::Solve(format!("no pose for keyframe {k}")))?;
                let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                    q[3], q[0], q[1], q[2],
                ));
                Ok(MapKeyframe {
                    time: self.times[k],
                    segment: self.segments[k],
                    t_wb: Se3::new(q, Vector3::from(*p)),
                    features: self.keyframes[k].clone(),
                    bow: self.database.bow(k).cloned().unwrap_or_default(),
                })
            })
            .collect::<Result<Vec<_>, LoopClosureError>>()?;
        Ok(LoopMap {
            vocabulary_words: self.vocabulary.num_words(),
            brief_pattern: self.extractor.pattern().clone(),
            keyframes,
            loops: self.loops.clone(),
        })
    }

    /// Loads a map into an empty detector: its keyframes enter the database (candidates from
    /// the first keyframe of the run on) and the pose graph, held fixed in the map frame; the
    /// run's segments follow the map's. Fails when keyframes were added already, or when the
    /// map was made with another vocabulary size or BRIEF pattern.
    pub fn load_map(&mut self, map: &LoopMap) -> Result<(), LoopClosureError> {
        if !self.keyframes.is_empty() {
            return Err(LoopClosureError::InvalidInput(
                "load the map before adding keyframes".into(),
            ));
        }
        if map.vocabulary_words != self.vocabulary.num_words()
            || &map.brief_pattern != self.extractor.pattern()
        {
            return Err(LoopClosureError::InvalidInput(format!(
                "the map was made with a vocabulary of {} words and another BRIEF pattern or \
                 vocabulary (this detector: {} words); use the same files as the run that saved it",
                map.vocabulary_words,
                self.vocabulary.num_words()
            )));
        }
        for kf in &map.keyframes {
            self.database
                .add(kf.bow.clone(), kf.features.direct_index.clone());
            self.keyframes.push(kf.features.clone());
            self.times.push(kf.time);
            self.segments.push(kf.segment);
            self.input_poses.push(kf.t_wb);
            self.pose_graph.add_fixed_keyframe(
                kf.segment,
                kf.t_wb.translation,
                kf.t_wb.rotation,
            )?;
        }
        for e in &map.loops {
            self.loops.push(*e);
        }
        self.database.start_session();
        self.map_len = map.keyframes.len();
        self.segment_offset = map
            .keyframes
            .iter()
            .map(|k| k.segment + 1)
            .max()
            .unwrap_or(0);
        Ok(())
    }

    /// The database.
    pub fn database(&self) -> &Database {
        &self.database
    }

    /// The features of a keyframe.
    pub fn keyframe(&self, k: usize) -> Option<&KeyframeFeatures> {
        self.keyframes.get(k)
    }

    /// Number of keyframes.
    pub fn len(&self) -> usize {
        self.keyframes.len()
    }

    /// Whether no keyframe was added.
    pub fn is_empty(&self) -> bool {
        self.keyframes.is_empty()
    }

    /// The pose keyframe `k` was added with: a map keyframe's map pose, a run keyframe's VIO
    /// pose `T_wb`.
    pub fn input_pose(&self, k: usize) -> Option<Se3> {
        self.input_poses.get(k).copied()
    }

    /// The camera–body extrinsic `T_bc` of the detector.
    pub fn t_bc(&self) -> Se3 {
        self.t_bc
    }

    /// Time stamp of a keyframe (s).
    pub fn time(&self, k: usize) -> Option<f64> {
        self.times.get(k).copied()
    }

    /// The loop edges accepted so far.
    pub fn loops(&self) -> &[LoopEdge] {
        &self.loops
    }

    /// The pose-graph worker (poll it for the drift correction).
    pub fn pose_graph(&mut self) -> &mut PoseGraphWorker {
        &mut self.pose_graph
    }

    /// The features of an image: tracked corners first (with `p_c`), then FAST corners.
    pub fn extract(
        &self,
        image: &GrayImage,
        corners: &[TrackedCorner],
        t_wc: &Se3,
    ) -> KeyframeFeatures {
        let mut fast = fast9(image, &self.options.fast);
        if self.options.max_fast_corners > 0 && fast.len() > self.options.max_fast_corners {
            fast.sort_by_key(|k| std::cmp::Reverse(k.score));
            fast.truncate(self.options.max_fast_corners);
        }
        let mut keypoints: Vec<[f32; 2]> = corners.iter().map(|c| c.uv).collect();
        let mut points_c: Vec<Option<[f64; 3]>> = corners
            .iter()
            .map(|c| {
                c.p_w
                    .filter(|p| p.iter().all(|v| v.is_finite()))
                    .map(|p| t_wc.inverse_transform_point(&Vector3::from(p)).into())
            })
            .collect();
        keypoints.extend(fast.iter().map(|k| [k.x as f32, k.y as f32]));
        points_c.resize(keypoints.len(), None);
        let descriptors = self.extractor.compute(image, &keypoints);
        let (_, direct_index) = self
            .vocabulary
            .transform_with_direct_index(&descriptors, self.options.direct_index_level);
        KeyframeFeatures {
            keypoints,
            descriptors,
            points_c,
            direct_index,
        }
    }

    /// Processes a keyframe (see the module docs). Errors only on invalid input (non-finite
    /// pose) or a stopped pose-graph worker; rejected candidates are reported.
    pub fn add_keyframe(
        &mut self,
        input: &KeyframeInput<'_>,
    ) -> Result<KeyframeReport, LoopClosureError> {
        let t_wb = Se3::new(input.q_wb, input.p_wb);
        if !t_wb.is_finite() {
            return Err(LoopClosureError::InvalidInput(
                "keyframe pose is not finite".into(),
            ));
        }
        let t_wc = t_wb.compose(&self.t_bc);
        let features = self.extract(input.image, input.corners, &t_wc);
        let bow = self.vocabulary.transform(&features.descriptors);
        let candidate = self.database.detect(&bow);
        let index = self.database.add(bow, features.direct_index.clone());
        let num_fast = features.keypoints.len() - input.corners.len();
        let mut report = KeyframeReport {
            index,
            num_fast,
            candidate,
            verified: None,
            loop_edge: None,
            rejection: None,
            relocalization: false,
        };
        if let Some(c) = candidate {
            match verify_loop(
                &self.camera,
                &self.keyframes[c.image],
                &features,
                &self.options.verification,
            ) {
                Ok(v) => {
                    let t_ij = self.t_bc.compose(&v.t_lq).compose(&self.t_bc.inverse());
                    let (_, _, yaw) = rpy_from_quaternion(&t_ij.rotation);
                    if yaw.abs().to_degrees() > self.options.max_loop_yaw_deg
                        || t_ij.translation.norm() > self.options.max_loop_translation
                    {
                        report.rejection = Some(format!(
                            "relative yaw {:.1} deg / translation {:.2} m too large",
                            yaw.to_degrees(),
                            t_ij.translation.norm()
                        ));
                    } else {
                        report.loop_edge = Some(LoopEdge {
                            i: c.image,
                            j: index,
                            t_ij,
                        });
                        report.relocalization = c.image < self.map_len;
                    }
                    report.verified = Some(v);
                }
                Err(e) => report.rejection = Some(e.to_string()),
            }
        }
        let segment = self.graph_segment(input.segment);
        self.keyframes.push(features);
        self.times.push(input.time);
        self.segments.push(segment);
        self.input_poses.push(t_wb);
        self.pose_graph
            .add_keyframe(segment, input.p_wb, input.q_wb)?;
        if let Some(e) = report.loop_edge {
            self.loops.push(e);
            self.pose_graph.add_loop(e)?;
        }
        Ok(report)
    }
}
