//! Vision-only structure from motion over the initialisation window (VINS-Mono's
//! `Estimator::relativePose` + `GlobalSFM::construct`).
//!
//! # Frames and scale
//!
//! The reconstruction lives in the camera frame `c0` of the **reference frame** `l` (VINS-Mono's
//! `l`, the paper's `c0`): `T_{c0 cl} = I`. Poses are `T_{c0 ck}` (camera `k` → `c0`,
//! `X_c0 = R_{c0 ck} X_ck + p_{c0 ck}`) and points are `X_c0`. The scale is fixed by the relative
//! pose of `l` and the latest frame `L`: `|p_{c0 cL}| ≈ 1`.
//!
//! # Algorithm
//!
//! 1. **Reference frame**: the first frame `l` (oldest first) that shares more than
//!    `min_correspondences` features with the latest frame at an average parallax
//!    `mean_i |x_l,i − x_L,i| · f ≥ min_parallax_px` (normalised coordinates, no rotation
//!    compensation, as VINS-Mono), and whose relative pose succeeds:
//! 2. **Relative pose** `l ↔ L`: five-point essential matrix in RANSAC
//!    ([`EssentialEstimator`], Sampson threshold `ransac_threshold_px / f`), pose by cheirality
//!    ([`recover_pose`]) with at least `min_relative_pose_inliers` points in front; RANSAC
//!    outliers are excluded from the whole reconstruction.
//! 3. **Growing**: triangulate `l`–`L`; for `k = l+1 … L−1`: PnP of `k` (P3P in RANSAC, refined on
//!    the inliers) from the points so far, triangulate `k`–`L`; triangulate `l`–`k` for
//!    `k = l+1 … L−1`; for `k = l−1 … 0`: PnP of `k`, triangulate `k`–`l`; finally every track
//!    still without a point is triangulated from all its views (multi-view DLT). A triangulated
//!    point must be in front of every camera used and reproject within `max_reprojection_px`.
//! 4. **Global BA** on the project's solver: per frame a rotation block `q_{c0 ck}`
//!    ([`QuaternionManifold::vins`], `q ⊗ Exp(δθ)`) and a translation block `p_{c0 ck}`, per
//!    track a point block `X_c0`, and per observation the reprojection residual on the
//!    normalised image plane, in pixels at the focal length ([`SfmReprojectionCost`]):
//!
//!    ```text
//!    r = f · (π(R_{c0 ck}ᵀ (X_c0 − p_{c0 ck})) − x_k),   π(p) = (p_x/p_z, p_y/p_z)
//!    ```
//!
//!    under a Huber loss of scale `ba_huber_px`. The gauge: frame `l` (rotation and translation)
//!    is constant, and so is the largest coordinate of the translation of `L` (this fixes the
//!    scale, `|p_{c0 cL}| ≈ 1`). VINS-Mono holds the whole translation of `L` constant, which also
//!    freezes the noisy two-view direction and tilts the whole reconstruction (0.24° of rotation
//!    error instead of 0.03° on the simulated window of the tests).
//!    Points reprojecting worse than `max_reprojection_px` after the BA are dropped from the
//!    solution; the BA fails if the RMS of the kept residuals exceeds `ba_max_rms_px`.

use std::collections::HashMap;
use std::sync::Arc;

use factorgraph::lie::{hat, Se3};
use factorgraph::loss::HuberLoss;
use factorgraph::manifold::{QuaternionManifold, SubsetManifold};
use factorgraph::{CostFunction, Jacobians, LossFunction, ParameterBlockId, Problem};
use nalgebra::{Matrix2x3, Quaternion, UnitQuaternion, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use super::{EstimatorConfig, InitializationError};
use crate::geometry::{
    ransac, recover_pose, triangulate_dlt, CheiralityOptions, EssentialEstimator, PnPEstimator,
    RansacOptions, RefineOptions,
};
use crate::types::CameraFrame;

/// Options of [`solve_sfm`] (and of [`relative_rotation`](super::relative_rotation)).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SfmOptions {
    /// Focal length (px) that converts pixel thresholds to the normalised plane (VINS-Mono's
    /// `FOCAL_LENGTH`, 460).
    pub focal_length: f64,
    /// A reference frame needs more correspondences than this with the latest frame
    /// (VINS-Mono: 20).
    pub min_correspondences: usize,
    /// Minimum average parallax (px at the focal length) between the reference frame and the
    /// latest frame (VINS-Mono: 30).
    pub min_parallax_px: f64,
    /// Sampson-distance inlier threshold of the essential-matrix RANSAC (px at the focal
    /// length).
    pub ransac_threshold_px: f64,
    /// RANSAC confidence.
    pub ransac_confidence: f64,
    /// Minimum number of inliers in front of both cameras for the relative pose (VINS-Mono: 12
    /// exclusive).
    pub min_relative_pose_inliers: usize,
    /// Minimum number of 2-D–3-D matches (and PnP inliers) to solve a frame by PnP
    /// (VINS-Mono: 10).
    pub min_pnp_points: usize,
    /// Largest reprojection error (px) of an accepted triangulated point, and the PnP RANSAC
    /// threshold.
    pub max_reprojection_px: f64,
    /// Huber scale (px) of the bundle adjustment.
    pub ba_huber_px: f64,
    /// Iteration budget of the bundle adjustment.
    pub ba_max_iterations: usize,
    /// The bundle adjustment fails when the RMS reprojection error (px) of the kept points is
    /// above this.
    pub ba_max_rms_px: f64,
    /// Seed of the RANSAC generators (equal seeds, equal results).
    pub seed: u64,
}

impl Default for SfmOptions {
    fn default() -> Self {
        Self {
            focal_length: 460.0,
            min_correspondences: 20,
            min_parallax_px: 30.0,
            ransac_threshold_px: 1.5,
            ransac_confidence: 0.99,
            min_relative_pose_inliers: 12,
            min_pnp_points: 10,
            max_reprojection_px: 4.0,
            ba_huber_px: 1.0,
            ba_max_iterations: 50,
            ba_max_rms_px: 3.0,
            seed: 0,
        }
    }
}

impl From<&EstimatorConfig> for SfmOptions {
    fn from(config: &EstimatorConfig) -> Self {
        Self {
            focal_length: config.focal_length,
            min_correspondences: config.init_min_correspondences,
            min_parallax_px: config.init_min_parallax,
            ransac_threshold_px: config.pixel_sigma.max(1.0),
            max_reprojection_px: (3.0 * config.pixel_sigma).max(config.outlier_reprojection_px),
            ..Self::default()
        }
    }
}

/// The vision-only reconstruction of the window, up to scale (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct SfmSolution {
    /// The reference frame `l` whose camera frame is `c0`.
    pub reference: usize,
    /// `T_{c0 ck}` for every frame of the window (camera `k` → reference camera `c0`);
    /// `poses_c0_ck[reference]` is the identity; for the latest frame `L`, `|p_{c0 cL}| ≈ 1` (the
    /// largest coordinate of the two-view unit translation is held in the BA).
    pub poses_c0_ck: Vec<Se3>,
    /// Triangulated features in `c0`, by feature id.
    pub points_c0: HashMap<u64, Vector3<f64>>,
    /// RMS reprojection error (px at the focal length) of the kept points after the BA.
    pub reprojection_rms_px: f64,
    /// Average parallax (px) between the reference frame and the latest frame.
    pub reference_parallax_px: f64,
}

/// One feature track of the window: its observations `(frame, normalised point)`.
struct Track {
    id: u64,
    observations: Vec<(usize, Vector3<f64>)>,
}

impl Track {
    fn observation_in(&self, frame: usize) -> Option<&Vector3<f64>> {
        self.observations
            .iter()
            .find(|(k, _)| *k == frame)
            .map(|(_, x)| x)
    }
}

/// The tracks of the window, ordered by feature id (the first observation of an id in a frame
/// wins).
fn build_tracks(frames: &[CameraFrame]) -> Vec<Track> {
    let mut index: HashMap<u64, usize> = HashMap::new();
    let mut tracks: Vec<Track> = Vec::new();
    for (k, frame) in frames.iter().enumerate() {
        for o in &frame.observations {
            if !(o.point.iter().all(|v| v.is_finite()) && o.point.z > 0.0) {
                continue;
            }
            let x = o.point / o.point.z;
            let t = *index.entry(o.feature_id).or_insert_with(|| {
                tracks.push(Track {
                    id: o.feature_id,
                    observations: Vec::new(),
                });
                tracks.len() - 1
            });
            let track = &mut tracks[t];
            if track.observations.last().is_none_or(|(f, _)| *f != k) {
                track.observations.push((k, x));
            }
        }
    }
    tracks.sort_by_key(|t| t.id);
    tracks
}

/// Correspondences `(x_a, x_b)` (normalised, `z = 1`) of the features seen in both frames, with
/// their feature ids, ordered by id.
pub(crate) fn correspondences(
    a: &CameraFrame,
    b: &CameraFrame,
) -> Vec<(u64, Vector3<f64>, Vector3<f64>)> {
    let in_b: HashMap<u64, &Vector3<f64>> = b
        .observations
        .iter()
        .filter(|o| o.point.iter().all(|v| v.is_finite()) && o.point.z > 0.0)
        .map(|o| (o.feature_id, &o.point))
        .collect();
    let mut out: Vec<_> = a
        .observations
        .iter()
        .filter(|o| o.point.iter().all(|v| v.is_finite()) && o.point.z > 0.0)
        .filter_map(|o| {
            in_b.get(&o.feature_id)
                .map(|xb| (o.feature_id, o.point / o.point.z, *xb / xb.z))
        })
        .collect();
    out.sort_by_key(|c| c.0);
    out.dedup_by_key(|c| c.0);
    out
}

/// Average parallax `mean |x_a − x_b| · f` (px) of correspondences.
fn average_parallax_px(matches: &[(u64, Vector3<f64>, Vector3<f64>)], focal: f64) -> f64 {
    if matches.is_empty() {
        return 0.0;
    }
    let sum: f64 = matches
        .iter()
        .map(|(_, a, b)| (a.xy() - b.xy()).norm())
        .sum();
    focal * sum / matches.len() as f64
}

/// The relative pose `T_ba` (`X_b = R_ba X_a + t_ba`, `|t_ba| = 1`) of two views from their
/// correspondences, with the per-correspondence inlier flags (RANSAC inlier and in front of both
/// cameras).
pub(crate) fn relative_pose_from_matches(
    matches: &[(u64, Vector3<f64>, Vector3<f64>)],
    options: &SfmOptions,
) -> Result<(Se3, Vec<bool>), String> {
    let data: Vec<(Vector3<f64>, Vector3<f64>)> = matches.iter().map(|m| (m.1, m.2)).collect();
    let ransac_options = RansacOptions {
        threshold: crate::geometry::InlierThreshold::Pixels {
            px: options.ransac_threshold_px,
            focal: options.focal_length,
        },
        confidence: options.ransac_confidence,
        max_iterations: 1000,
        seed: options.seed,
        ..RansacOptions::default()
    };
    let result = ransac(&EssentialEstimator, &data, &ransac_options).map_err(|e| e.to_string())?;
    let inliers: Vec<_> = data
        .iter()
        .zip(&result.inliers)
        .filter(|(_, inlier)| **inlier)
        .map(|(d, _)| *d)
        .collect();
    let cheirality = CheiralityOptions {
        min_median_parallax_deg: 0.0,
        min_parallax_to_noise: 0.0,
        ..CheiralityOptions::default()
    };
    let rel =
        recover_pose(&result.model.essential, &inliers, &cheirality).map_err(|e| e.to_string())?;
    if rel.num_in_front < options.min_relative_pose_inliers {
        return Err(format!(
            "{} inliers in front of both cameras, need {}",
            rel.num_in_front, options.min_relative_pose_inliers
        ));
    }
    let mut flags = Vec::with_capacity(matches.len());
    let mut front = rel.in_front.iter();
    for inlier in &result.inliers {
        flags.push(*inlier && front.next().copied().unwrap_or(false));
    }
    Ok((rel.pose, flags))
}

/// Reprojection error (px) of `x_c0` in a camera `T_{ck c0}`; `+∞` behind the camera.
fn reprojection_px(t_ck_c0: &Se3, x_c0: &Vector3<f64>, x: &Vector3<f64>, focal: f64) -> f64 {
    let p = t_ck_c0.transform_point(x_c0);
    if p.z <= 1e-9 {
        return f64::INFINITY;
    }
    focal * (p.xy() / p.z - x.xy()).norm()
}

/// The reconstruction while it grows: poses `T_{ck c0}` (the geometry module's `T_cw`) and points.
struct Reconstruction<'a> {
    tracks: &'a [Track],
    excluded: Vec<bool>,
    points: Vec<Option<Vector3<f64>>>,
    poses_ck_c0: Vec<Option<Se3>>,
    options: &'a SfmOptions,
}

impl Reconstruction<'_> {
    /// Triangulates a track from the given views if it passes the depth and reprojection checks.
    fn try_triangulate(&self, views: &[(Se3, Vector3<f64>)]) -> Option<Vector3<f64>> {
        let poses: Vec<Se3> = views.iter().map(|v| v.0).collect();
        let rays: Vec<Vector3<f64>> = views.iter().map(|v| v.1).collect();
        let x = triangulate_dlt(&poses, &rays).ok()?;
        let f = self.options.focal_length;
        views
            .iter()
            .all(|(pose, ray)| {
                reprojection_px(pose, &x, ray, f) <= self.options.max_reprojection_px
            })
            .then_some(x)
    }

    /// Triangulates the not yet triangulated tracks seen in frames `a` and `b` (VINS-Mono's
    /// `triangulateTwoFrames`).
    fn triangulate_two_frames(&mut self, a: usize, b: usize) {
        let (Some(pa), Some(pb)) = (self.poses_ck_c0[a], self.poses_ck_c0[b]) else {
            return;
        };
        for (t, track) in self.tracks.iter().enumerate() {
            if self.excluded[t] || self.points[t].is_some() {
                continue;
            }
            let (Some(xa), Some(xb)) = (track.observation_in(a), track.observation_in(b)) else {
                continue;
            };
            self.points[t] = self.try_triangulate(&[(pa, *xa), (pb, *xb)]);
        }
    }

    /// Triangulates every remaining track from all its views with a known pose.
    fn triangulate_remaining(&mut self) {
        for (t, track) in self.tracks.iter().enumerate() {
            if self.excluded[t] || self.points[t].is_some() {
                continue;
            }
            let views: Vec<(Se3, Vector3<f64>)> = track
                .observations
                .iter()
                .filter_map(|(k, x)| self.poses_ck_c0[*k].map(|p| (p, *x)))
                .collect();
            if views.len() >= 2 {
                self.points[t] = self.try_triangulate(&views);
            }
        }
    }

    /// Solves frame `k` by PnP (P3P in RANSAC, refined on the inliers) from the points so far.
    fn solve_pnp(&mut self, k: usize) -> Result<(), InitializationError> {
        let data: Vec<(Vector3<f64>, Vector3<f64>)> = self
            .tracks
            .iter()
            .zip(&self.points)
            .filter_map(|(track, p)| Some((*p.as_ref()?, *track.observation_in(k)?)))
            .collect();
        let needed = self.options.min_pnp_points.max(4);
        if data.len() < needed {
            return Err(InitializationError::TooFewFeatures {
                frame: k,
                count: data.len(),
                needed,
            });
        }
        let estimator = PnPEstimator {
            refine: RefineOptions {
                max_iterations: 20,
                ..RefineOptions::default()
            },
        };
        let ransac_options = RansacOptions {
            threshold: crate::geometry::InlierThreshold::Pixels {
                px: self.options.max_reprojection_px,
                focal: self.options.focal_length,
            },
            confidence: self.options.ransac_confidence,
            max_iterations: 1000,
            seed: self.options.seed.wrapping_add(k as u64 + 1),
            ..RansacOptions::default()
        };
        let result = ransac(&estimator, &data, &ransac_options).map_err(|e| {
            InitializationError::PnpFailed {
                frame: k,
                reason: e.to_string(),
            }
        })?;
        if result.num_inliers < needed {
            return Err(InitializationError::TooFewFeatures {
                frame: k,
                count: result.num_inliers,
                needed,
            });
        }
        self.poses_ck_c0[k] = Some(result.model);
        Ok(())
    }
}

/// Reprojection residual of the SfM bundle adjustment, in pixels at the focal length, over a
/// rotation block `q_{c0 ck}` (`[x, y, z, w]`, [`QuaternionManifold::vins`]), a translation block
/// `p_{c0 ck}` and a point block `X_c0`:
///
/// ```text
/// p = R_{c0 ck}ᵀ (X − p_{c0 ck}),   r = f · (π(p) − x),   π(p) = (p_x/p_z, p_y/p_z)
/// ∂r/∂δθ = f ∂π/∂p · [p]ₓ     (R ⊞ δθ = R Exp(δθ))
/// ∂r/∂p_{c0 ck} = −f ∂π/∂p · Rᵀ,   ∂r/∂X = f ∂π/∂p · Rᵀ
/// ```
///
/// Jacobians are given in the tangent spaces (3, 3, 3); with `held_translation_coordinate =
/// Some(i)` the translation block lives on a [`SubsetManifold`] holding coordinate `i` (the scale
/// gauge) and its Jacobian has the 2 remaining columns. Not evaluable (returns `false`) for a
/// point less than 1e-9 in front of the camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SfmReprojectionCost {
    /// The observation on the normalised image plane (`x/z`, `y/z`).
    pub observation: Vector2<f64>,
    /// The focal length (px) scaling the residual.
    pub focal_length: f64,
    /// The translation coordinate held constant by the block's subset manifold, if any.
    pub held_translation_coordinate: Option<usize>,
}

impl CostFunction for SfmReprojectionCost {
    fn num_residuals(&self) -> usize {
        2
    }

    fn parameter_block_sizes(&self) -> &[usize] {
        &[4, 3, 3]
    }

    fn tangent_sizes(&self) -> Option<&[usize]> {
        match self.held_translation_coordinate {
            None => Some(&[3, 3, 3]),
            Some(_) => Some(&[3, 2, 3]),
        }
    }

    fn evaluate(
        &self,
        parameters: &[&[f64]],
        residuals: &mut [f64],
        jacobians: Option<Jacobians<'_, '_>>,
    ) -> bool {
        let (Some(q), Some(t), Some(x)) =
            (parameters.first(), parameters.get(1), parameters.get(2))
        else {
            return false;
        };
        if q.len() < 4 || t.len() < 3 || x.len() < 3 || residuals.len() < 2 {
            return false;
        }
        let quat = Quaternion::new(q[3], q[0], q[1], q[2]);
        let n = quat.norm();
        if !(n > 0.0 && n.is_finite()) {
            return false;
        }
        let r = UnitQuaternion::new_unchecked(quat / n)
            .to_rotation_matrix()
            .into_inner();
        let rt = r.transpose();
        let p = rt * (Vector3::new(x[0], x[1], x[2]) - Vector3::new(t[0], t[1], t[2]));
        if !(p.z > 1e-9) {
            return false;
        }
        let f = self.focal_length;
        let iz = 1.0 / p.z;
        residuals[0] = f * (p.x * iz - self.observation.x);
        residuals[1] = f * (p.y * iz - self.observation.y);
        if let Some(jac) = jacobians {
            let d_pi = f * Matrix2x3::new(iz, 0.0, -p.x * iz * iz, 0.0, iz, -p.y * iz * iz);
            let d_point = d_pi * rt;
            let blocks = [d_pi * hat(&p), -d_point, d_point];
            for (b, (out, block)) in jac.iter_mut().zip(blocks.iter()).enumerate() {
                let Some(out) = out.as_deref_mut() else {
                    continue;
                };
                let held = if b == 1 {
                    self.held_translation_coordinate
                } else {
                    None
                };
                let cols = if held.is_some() { 2 } else { 3 };
                for row in 0..2 {
                    for (c, col) in (0..3).filter(|col| Some(*col) != held).enumerate() {
                        out[cols * row + c] = block[(row, col)];
                    }
                }
            }
        }
        true
    }
}

/// `[x, y, z, w]` of a unit quaternion.
fn xyzw(q: &UnitQuaternion<f64>) -> [f64; 4] {
    let c = q.coords;
    [c.x, c.y, c.z, c.w]
}

/// Vision-only SfM of the window `frames` (oldest first, the last one is the latest frame); see
/// the module docs for the algorithm and the frames.
///
/// Errors: fewer than 3 frames ([`InitializationError::InvalidInput`]), no reference frame
/// ([`InitializationError::NotEnoughParallax`]), a failed PnP
/// ([`InitializationError::TooFewFeatures`], [`InitializationError::PnpFailed`]), a failed BA
/// ([`InitializationError::BundleAdjustmentFailed`]).
pub fn solve_sfm(
    frames: &[CameraFrame],
    options: &SfmOptions,
) -> Result<SfmSolution, InitializationError> {
    let n = frames.len();
    if n < 3 {
        return Err(InitializationError::InvalidInput(format!(
            "the SfM needs at least 3 frames, got {n}"
        )));
    }
    if !(options.focal_length > 0.0 && options.focal_length.is_finite()) {
        return Err(InitializationError::InvalidInput(format!(
            "focal length must be positive, got {}",
            options.focal_length
        )));
    }
    let latest = n - 1;

    // 1–2. Reference frame and relative pose.
    let mut best = (0usize, 0.0f64);
    let mut found = None;
    let mut last_failure = None;
    for l in 0..latest {
        let matches = correspondences(&frames[l], &frames[latest]);
        let parallax = average_parallax_px(&matches, options.focal_length);
        if parallax > best.1 || (best.0 == 0 && !matches.is_empty()) {
            best = (matches.len(), parallax);
        }
        if matches.len() <= options.min_correspondences || parallax < options.min_parallax_px {
            continue;
        }
        match relative_pose_from_matches(&matches, options) {
            Ok((t_latest_l, flags)) => {
                found = Some((l, t_latest_l, matches, flags, parallax));
                break;
            }
            Err(reason) => last_failure = Some((l, reason)),
        }
    }
    let Some((l, t_latest_l, matches, flags, reference_parallax_px)) = found else {
        if let Some((reference, reason)) = last_failure {
            return Err(InitializationError::RelativePoseFailed {
                reference,
                latest,
                reason,
            });
        }
        return Err(InitializationError::NotEnoughParallax {
            correspondences: best.0,
            parallax_px: best.1,
            min_correspondences: options.min_correspondences + 1,
            min_parallax_px: options.min_parallax_px,
        });
    };

    // 3. Grow the reconstruction.
    let tracks = build_tracks(frames);
    let mut excluded = vec![false; tracks.len()];
    let outlier_ids: Vec<u64> = matches
        .iter()
        .zip(&flags)
        .filter(|(_, ok)| !**ok)
        .map(|(m, _)| m.0)
        .collect();
    for id in outlier_ids {
        if let Ok(t) = tracks.binary_search_by_key(&id, |t| t.id) {
            excluded[t] = true;
        }
    }
    let mut rec = Reconstruction {
        tracks: &tracks,
        excluded,
        points: vec![None; tracks.len()],
        poses_ck_c0: vec![None; n],
        options,
    };
    rec.poses_ck_c0[l] = Some(Se3::identity());
    rec.poses_ck_c0[latest] = Some(t_latest_l);
    for k in l..latest {
        if k > l {
            rec.solve_pnp(k)?;
        }
        rec.triangulate_two_frames(k, latest);
    }
    for k in l + 1..latest {
        rec.triangulate_two_frames(l, k);
    }
    for k in (0..l).rev() {
        rec.solve_pnp(k)?;
        rec.triangulate_two_frames(k, l);
    }
    rec.triangulate_remaining();

    // 4. Global BA.
    let poses_c0_ck: Vec<Se3> = rec
        .poses_ck_c0
        .iter()
        .map(|p| p.map(|p| p.inverse()).unwrap_or_else(Se3::identity))
        .collect();
    let mut problem = Problem::new();
    let mut rotation_blocks: Vec<ParameterBlockId> = Vec::with_capacity(n);
    let mut translation_blocks: Vec<ParameterBlockId> = Vec::with_capacity(n);
    let block_error = |e: factorgraph::ProblemError| InitializationError::BundleAdjustmentFailed {
        reason: e.to_string(),
    };
    for pose in &poses_c0_ck {
        rotation_blocks.push(
            problem
                .add_parameter_block_on(&xyzw(&pose.rotation), QuaternionManifold::vins())
                .map_err(block_error)?,
        );
        let t = pose.translation;
        translation_blocks.push(problem.add_parameter_block(&[t.x, t.y, t.z]));
    }
    problem
        .set_constant(rotation_blocks[l])
        .map_err(block_error)?;
    problem
        .set_constant(translation_blocks[l])
        .map_err(block_error)?;
    // Scale gauge: the largest coordinate of the latest translation (VINS-Mono holds the whole
    // translation, which also freezes the noisy direction of the two-view estimate).
    let t_latest = poses_c0_ck[latest].translation;
    let dominant = t_latest.iamax();
    let subset = SubsetManifold::new(3, &[dominant]).ok_or_else(|| {
        InitializationError::BundleAdjustmentFailed {
            reason: "scale gauge".into(),
        }
    })?;
    problem
        .set_manifold(translation_blocks[latest], subset)
        .map_err(block_error)?;
    let loss: Option<Arc<dyn LossFunction>> =
        HuberLoss::try_new(options.ba_huber_px).map(|h| Arc::new(h) as Arc<dyn LossFunction>);
    let mut point_blocks: Vec<Option<ParameterBlockId>> = vec![None; tracks.len()];
    for (t, track) in tracks.iter().enumerate() {
        let Some(x) = rec.points[t] else { continue };
        let block = problem.add_parameter_block(&[x.x, x.y, x.z]);
        point_blocks[t] = Some(block);
        for (k, obs) in &track.observations {
            let cost = SfmReprojectionCost {
                observation: obs.xy(),
                focal_length: options.focal_length,
                held_translation_coordinate: (*k == latest).then_some(dominant),
            };
            problem
                .add_residual_block_arc(
                    Arc::new(cost),
                    loss.clone(),
                    &[rotation_blocks[*k], translation_blocks[*k], block],
                )
                .map_err(block_error)?;
        }
    }
    let num_points = point_blocks.iter().flatten().count();
    if num_points < options.min_pnp_points {
        return Err(InitializationError::BundleAdjustmentFailed {
            reason: format!("only {num_points} points triangulated"),
        });
    }
    let solver_options = solvers::Options {
        max_iterations: options.ba_max_iterations,
        num_threads: 1,
        ..solvers::Options::default()
    };
    let summary = solvers::solve(&mut problem, &solver_options).map_err(|e| {
        InitializationError::BundleAdjustmentFailed {
            reason: e.to_string(),
        }
    })?;
    if matches!(
        summary.termination,
        solvers::Termination::Failure | solvers::Termination::UserFailure
    ) {
        return Err(InitializationError::BundleAdjustmentFailed {
            reason: summary.message.clone(),
        });
    }

    // Read back, drop badly reprojecting points.
    let mut poses = Vec::with_capacity(n);
    for k in 0..n {
        let q = problem
            .parameter_values(rotation_blocks[k])
            .map_err(block_error)?;
        let t = problem
            .parameter_values(translation_blocks[k])
            .map_err(block_error)?;
        let rotation = UnitQuaternion::from_quaternion(Quaternion::new(q[3], q[0], q[1], q[2]));
        poses.push(Se3::new(rotation, Vector3::new(t[0], t[1], t[2])));
    }
    let inverse: Vec<Se3> = poses.iter().map(Se3::inverse).collect();
    let mut points_c0 = HashMap::with_capacity(num_points);
    let (mut sum_sq, mut count) = (0.0, 0usize);
    for (t, track) in tracks.iter().enumerate() {
        let Some(block) = point_blocks[t] else {
            continue;
        };
        let v = problem.parameter_values(block).map_err(block_error)?;
        let x = Vector3::new(v[0], v[1], v[2]);
        let errors: Vec<f64> = track
            .observations
            .iter()
            .map(|(k, obs)| reprojection_px(&inverse[*k], &x, obs, options.focal_length))
            .collect();
        if errors.iter().all(|e| *e <= options.max_reprojection_px) {
            sum_sq += errors.iter().map(|e| e * e).sum::<f64>();
            count += errors.len();
            points_c0.insert(track.id, x);
        }
    }
    let rms = if count > 0 {
        (sum_sq / count as f64).sqrt()
    } else {
        f64::INFINITY
    };
    if points_c0.len() < options.min_pnp_points || !(rms <= options.ba_max_rms_px) {
        return Err(InitializationError::BundleAdjustmentFailed {
            reason: format!(
                "{} points kept, RMS reprojection error {rms:.2} px (limit {:.2} px)",
                points_c0.len(),
                options.ba_max_rms_px
            ),
        });
    }
    Ok(SfmSolution {
        reference: l,
        poses_c0_ck: poses,
        points_c0,
        reprojection_rms_px: rms,
        reference_parallax_px,
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::geometry::umeyama;
    use crate::sim::{simulate, SimConfig, SimData};
    use factorgraph::manifold::Euclidean;
    use factorgraph::testing::check_cost_function_jacobians;
    use factorgraph::Manifold;

    /// Window frames `stride` apart starting at `first`, and the true `T_wc` of each.
    pub(crate) fn window(
        data: &SimData,
        first: usize,
        stride: usize,
        n: usize,
    ) -> (Vec<CameraFrame>, Vec<Se3>) {
        let seq = &data.sequence;
        let t_bc = seq.camera.as_ref().unwrap().t_bc;
        let mut frames = Vec::new();
        let mut t_wc = Vec::new();
        for k in 0..n {
            let f = &seq.frames[first + k * stride];
            let gt = data.ground_truth_at(f.t).unwrap();
            t_wc.push(gt.state.t_wb * t_bc);
            frames.push(f.clone());
        }
        (frames, t_wc)
    }

    #[test]
    fn reprojection_cost_jacobians_match_numeric_differentiation() {
        let cost = SfmReprojectionCost {
            observation: Vector2::new(0.1, -0.2),
            focal_length: 460.0,
            held_translation_coordinate: None,
        };
        let q = UnitQuaternion::from_scaled_axis(Vector3::new(0.3, -0.2, 0.5));
        let q = xyzw(&q);
        let t = [0.2, -0.1, 0.3];
        let x = [1.0, 0.5, 4.0];
        let quat = QuaternionManifold::vins();
        let e3 = Euclidean::new(3);
        let manifolds: [Option<&dyn Manifold>; 3] = [Some(&quat), Some(&e3), Some(&e3)];
        let report = check_cost_function_jacobians(&cost, &manifolds, &[&q, &t, &x], 1e-6);
        assert!(report.ok, "{report:?}");
        let held = SfmReprojectionCost {
            held_translation_coordinate: Some(1),
            ..cost
        };
        let subset = SubsetManifold::new(3, &[1]).unwrap();
        let manifolds: [Option<&dyn Manifold>; 3] = [Some(&quat), Some(&subset), Some(&e3)];
        let report = check_cost_function_jacobians(&held, &manifolds, &[&q, &t, &x], 1e-6);
        assert!(report.ok, "{report:?}");
    }

    #[test]
    fn sfm_recovers_a_simulated_window_up_to_scale() {
        let data = simulate(&SimConfig {
            duration: 3.0,
            ..SimConfig::default()
        });
        let (frames, t_wc) = window(&data, 0, 2, 11);
        let options = SfmOptions::default();
        let sol = solve_sfm(&frames, &options).unwrap();
        let l = sol.reference;
        // Truth in the reference camera frame.
        let truth: Vec<Se3> = t_wc.iter().map(|t| t_wc[l].inverse() * *t).collect();
        let mut rot_err: f64 = 0.0;
        for (e, t) in sol.poses_c0_ck.iter().zip(&truth) {
            rot_err = rot_err.max(e.rotation.angle_to(&t.rotation).to_degrees());
        }
        let est: Vec<Vector3<f64>> = sol.poses_c0_ck.iter().map(|p| p.translation).collect();
        let tru: Vec<Vector3<f64>> = truth.iter().map(|p| p.translation).collect();
        let sim = umeyama(&est, &tru, true).unwrap();
        let extent = tru
            .iter()
            .flat_map(|a| tru.iter().map(move |b| (a - b).norm()))
            .fold(0.0, f64::max);
        let pos_err = est
            .iter()
            .zip(&tru)
            .map(|(e, t)| (sim.transform_point(e) - t).norm())
            .fold(0.0, f64::max);
        println!(
            "SfM: reference {l}, parallax {:.1} px, {} points, rms {:.3} px, rotation error {rot_err:.4} deg, position error {:.4} % of {extent:.3} m",
            sol.reference_parallax_px,
            sol.points_c0.len(),
            sol.reprojection_rms_px,
            100.0 * pos_err / extent
        );
        assert!(sol.reprojection_rms_px < 1.5);
        // The BA reaches the maximum-likelihood solution (its reprojection SSE, 4.7e3 over 2940
        // observations, is below the truth's 5.7e3 ≈ 2·2940·σ²); the remaining rotation error is
        // the noise-limited precision of this geometry (depths 5–11 m, 2.3 m of travel) and
        // scales with the pixel noise: 0.10° at 0.5 px, 0.22° at 1 px, 0.46° at 2 px. The bound
        // is 0.3° per px of noise.
        let sigma = 1.0;
        assert!(rot_err < 0.3 * sigma, "rotation error {rot_err} deg");
        assert!(
            pos_err < 0.01 * extent,
            "position error {pos_err} of {extent}"
        );
        assert!((sol.poses_c0_ck[10].translation.norm() - 1.0).abs() < 0.05);
    }

    #[test]
    fn sfm_survives_five_percent_outlier_tracks() {
        let data = simulate(&SimConfig {
            duration: 3.0,
            ..SimConfig::default()
        });
        let (mut frames, t_wc) = window(&data, 0, 2, 11);
        // 5 % of the tracks (ids ≡ 0 mod 20) jump by 25 px in every other frame: a wrong
        // association, as a tracker produces.
        let mut corrupted = 0;
        for (k, frame) in frames.iter_mut().enumerate() {
            for o in &mut frame.observations {
                if o.feature_id % 20 == 0 && k % 2 == 1 {
                    o.point.x += 25.0 / 460.0;
                    o.uv.x += 25.0;
                    corrupted += 1;
                }
            }
        }
        let start = std::time::Instant::now();
        let sol = solve_sfm(&frames, &SfmOptions::default()).unwrap();
        let elapsed = start.elapsed();
        let l = sol.reference;
        let truth: Vec<Se3> = t_wc.iter().map(|t| t_wc[l].inverse() * *t).collect();
        let rot_err = sol
            .poses_c0_ck
            .iter()
            .zip(&truth)
            .map(|(e, t)| e.rotation.angle_to(&t.rotation).to_degrees())
            .fold(0.0, f64::max);
        let est: Vec<Vector3<f64>> = sol.poses_c0_ck.iter().map(|p| p.translation).collect();
        let tru: Vec<Vector3<f64>> = truth.iter().map(|p| p.translation).collect();
        let sim = umeyama(&est, &tru, true).unwrap();
        let extent = (tru[10] - tru[0]).norm();
        let pos_err = est
            .iter()
            .zip(&tru)
            .map(|(e, t)| (sim.transform_point(e) - t).norm())
            .fold(0.0, f64::max);
        // Tracks seen in both even and odd frames are inconsistent (a track seen only in odd
        // frames is shifted consistently and is a valid, slightly wrong point).
        let mixed = |id: u64| {
            let frames_of: Vec<usize> = (0..frames.len())
                .filter(|&k| frames[k].observations.iter().any(|o| o.feature_id == id))
                .collect();
            frames_of.iter().any(|k| k % 2 == 0) && frames_of.iter().any(|k| k % 2 == 1)
        };
        let kept_outliers = sol
            .points_c0
            .keys()
            .filter(|id| *id % 20 == 0 && mixed(**id))
            .count();
        let mut ids: Vec<u64> = frames
            .iter()
            .flat_map(|f| f.observations.iter().map(|o| o.feature_id))
            .filter(|id| id % 20 == 0)
            .collect();
        ids.sort_unstable();
        ids.dedup();
        let outlier_tracks = ids.into_iter().filter(|id| mixed(*id)).count();
        println!(
            "SfM with {corrupted} corrupted observations: {} points ({kept_outliers} of \
             {outlier_tracks} outlier tracks kept), rms {:.3} px, rotation error {rot_err:.4} deg, position error {:.3} %, {:.1} ms \
             (debug-info release build, machine under load)",
            sol.points_c0.len(),
            sol.reprojection_rms_px,
            100.0 * pos_err / extent,
            elapsed.as_secs_f64() * 1e3
        );
        // A jump along the epipolar lines of a short track is absorbed by its depth and cannot be
        // detected by the reprojection error (as in VINS-Mono): a few such tracks may stay.
        assert!(
            kept_outliers * 4 <= outlier_tracks,
            "{kept_outliers} of {outlier_tracks} outlier tracks kept"
        );
        assert!(rot_err < 0.3, "rotation error {rot_err} deg");
        assert!(pos_err < 0.01 * extent, "position error {pos_err}");
    }

    #[test]
    fn sfm_reports_not_enough_parallax_on_a_static_window() {
        let data = simulate(&SimConfig {
            duration: 1.0,
            ..SimConfig::default()
        });
        // The same frame repeated: no parallax at all.
        let frames = vec![data.sequence.frames[0].clone(); 5];
        let err = solve_sfm(&frames, &SfmOptions::default()).unwrap_err();
        assert!(
            matches!(err, InitializationError::NotEnoughParallax { .. }),
            "{err}"
        );
        assert!(solve_sfm(&frames[..2], &SfmOptions::default()).is_err());
    }
}
