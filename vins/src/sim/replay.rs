//! Real motion and real IMU with simulated vision: a recorded EuRoC sequence (its IMU and its
//! ground truth) gets feature tracks seen through the real EuRoC cam0 calibration along the
//! ground-truth poses.
//!
//! The IMU stays exactly as recorded (real biases, vibration, timing); only the camera is
//! simulated. At every camera time `t_k = t_0 + k / camera_rate` inside the ground truth:
//!
//! 1. the body pose `T_wb(t_k)` is interpolated from the ground truth (position by cubic
//!    Hermite with the ground-truth velocities, rotation by slerp), the camera pose is
//!    `T_wc = T_wb · T_bc`;
//! 2. every live track's landmark `p_w` is projected, `uv = π(T_wc⁻¹ p_w)` with the
//!    pinhole–radtan model of `cam0/sensor.yaml`, plus `N(0, σ_px²)` noise; a track ends when
//!    its landmark leaves the image or the depth range, or after its length (drawn uniformly in
//!    `track_length`);
//! 3. new tracks replace lost ones up to `features_per_frame`: a random pixel at least
//!    `min_distance_px` from the live features is cast into the scene, a box ("room") around the
//!    whole trajectory whose walls, floor and ceiling carry the landmarks (pulled towards the
//!    camera by up to `clutter` of the wall distance, so that the scene is not piecewise planar),
//!    kept when its depth is inside `depth_range`;
//! 4. a fraction `outlier_fraction` of the new tracks are outliers: their pixels drift by a
//!    constant random velocity (px/frame) and jump once, so that no single 3-D point explains
//!    them.
//!
//! `features0` rows carry the distorted (measured) pixel, the undistorted normalised point
//! `[x, y, 1]` of that pixel, and its velocity `(point_k − point_{k−1}) / Δt` (zero on a
//! track's first frame). Everything is deterministic for `seed`.

use factorgraph::lie::Se3;
use nalgebra::{UnitQuaternion, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::camera::{CameraModel, PinholeRadtan};
use crate::dataset::{CameraFrame, FeatureObservation, GroundTruthState, Sequence};

/// Settings of [`replay_euroc`]. `Default`: 20 Hz, 150 features, 1 px noise, tracks of 5–40
/// frames, 5 % outlier tracks, depths 1–8 m.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayConfig {
    /// Seed of every random draw.
    pub seed: u64,
    /// Camera rate (Hz).
    pub camera_rate: f64,
    /// Only this time span `[start, end]` (s since the sequence origin) is kept: the IMU, the
    /// ground truth and the frames are cropped to it. `None`: the whole ground truth.
    pub time_range: Option<[f64; 2]>,
    /// Target number of features per frame.
    pub features_per_frame: usize,
    /// Pixel noise standard deviation (px).
    pub pixel_sigma: f64,
    /// Track lengths `[min, max]` (frames), drawn uniformly.
    pub track_length: [usize; 2],
    /// Fraction of new tracks that are outliers.
    pub outlier_fraction: f64,
    /// Drift speed of an outlier track `[min, max]` (px/frame).
    pub outlier_drift_px: [f64; 2],
    /// Size of an outlier track's one jump `[min, max]` (px).
    pub outlier_jump_px: [f64; 2],
    /// Depth range of the landmarks (m, along the optical axis).
    pub depth_range: [f64; 2],
    /// Margin of the room around the ground-truth positions' bounding box (m) in x, y, z.
    pub room_margin: [f64; 3],
    /// Largest fraction by which a landmark is pulled from the wall towards the camera.
    pub clutter: f64,
    /// Smallest distance between two features of a frame (px) (VINS-Mono's `min_dist`).
    pub min_distance_px: f64,
    /// Margin of new features from the image border (px).
    pub border_px: f64,
}

impl Default for ReplayConfig {
    fn default() -> Self {
        Self {
            seed: 13,
            camera_rate: 20.0,
            time_range: None,
            features_per_frame: 150,
            pixel_sigma: 1.0,
            track_length: [5, 40],
            outlier_fraction: 0.05,
            outlier_drift_px: [1.0, 3.0],
            outlier_jump_px: [10.0, 30.0],
            depth_range: [1.0, 8.0],
            room_margin: [2.5, 2.5, 1.2],
            clutter: 0.4,
            min_distance_px: 20.0,
            border_px: 5.0,
        }
    }
}

/// The truth behind one simulated track.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayTrack {
    /// The feature id (the index in [`ReplayData::tracks`]).
    pub feature_id: u64,
    /// Landmark in the world frame of the ground truth.
    pub landmark_w: Vector3<f64>,
    /// Drawn length (frames); the track may end earlier when the landmark leaves the view.
    pub planned_length: usize,
    /// Observations written.
    pub length: usize,
    /// Whether the track is an outlier (inconsistent pixels).
    pub outlier: bool,
}

/// The output of [`replay_euroc`].
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayData {
    /// The recorded IMU and ground truth (cropped to `time_range`), the simulated frame times
    /// and feature tracks, the camera calibration used.
    pub sequence: Sequence,
    /// One entry per feature id.
    pub tracks: Vec<ReplayTrack>,
}

/// Why a sequence cannot be replayed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReplayError {
    /// The sequence has no (or too little) ground truth.
    #[error("the sequence needs ground truth (state_groundtruth_estimate0) with at least two states in the time range; found {0}")]
    NoGroundTruth(usize),
    /// The sequence has no camera calibration.
    #[error("the sequence has no camera calibration (cam0/sensor.yaml)")]
    NoCamera,
    /// The camera calibration is not a valid pinhole–radtan camera.
    #[error("invalid camera calibration: {0}")]
    InvalidCamera(String),
    /// A setting is out of range.
    #[error("invalid replay configuration: {0}")]
    InvalidConfig(String),
}

impl ReplayConfig {
    /// Checks the ranges.
    pub fn validate(&self) -> Result<(), ReplayError> {
        let bad = |m: &str| Err(ReplayError::InvalidConfig(m.to_string()));
        if !(self.camera_rate > 0.0) {
            return bad("camera_rate must be > 0");
        }
        if self.track_length[0] < 1 || self.track_length[0] > self.track_length[1] {
            return bad("track_length must be 1 <= min <= max");
        }
        if !(0.0..=1.0).contains(&self.outlier_fraction) {
            return bad("outlier_fraction must be in [0, 1]");
        }
        if !(self.depth_range[0] > 0.0 && self.depth_range[0] < self.depth_range[1]) {
            return bad("depth_range must be 0 < min < max");
        }
        if !(0.0..1.0).contains(&self.clutter) {
            return bad("clutter must be in [0, 1)");
        }
        if !(self.pixel_sigma >= 0.0) {
            return bad("pixel_sigma must be >= 0");
        }
        Ok(())
    }
}

/// The ground-truth body pose at `t` (clamped to the ground truth's span): position by cubic
/// Hermite interpolation with the ground-truth velocities, rotation by slerp.
pub fn interpolate_ground_truth(ground_truth: &[GroundTruthState], t: f64) -> Option<Se3> {
    let first = ground_truth.first()?;
    let last = ground_truth.last()?;
    if t <= first.t {
        return Some(first.state.t_wb);
    }
    if t >= last.t {
        return Some(last.state.t_wb);
    }
    let i = ground_truth.partition_point(|g| g.t <= t);
    let (a, b) = (&ground_truth[i - 1], &ground_truth[i]);
    let h = b.t - a.t;
    if h <= 0.0 {
        return Some(a.state.t_wb);
    }
    let s = (t - a.t) / h;
    let (s2, s3) = (s * s, s * s * s);
    let p = a.state.t_wb.translation * (2.0 * s3 - 3.0 * s2 + 1.0)
        + a.state.v_wb * (h * (s3 - 2.0 * s2 + s))
        + b.state.t_wb.translation * (-2.0 * s3 + 3.0 * s2)
        + b.state.v_wb * (h * (s3 - s2));
    let q: UnitQuaternion<f64> = a.state.t_wb.rotation.slerp(&b.state.t_wb.rotation, s);
    Some(Se3::new(q, p))
}

/// A live track while replaying.
struct LiveTrack {
    id: u64,
    landmark_w: Vector3<f64>,
    remaining: usize,
    /// Outlier drift (px/frame) and jump (px, at `jump_at` frames after the start).
    outlier: Option<(Vector2<f64>, Vector2<f64>, usize)>,
    age: usize,
    previous_point: Option<Vector3<f64>>,
}

/// The scene: an axis-aligned box around the trajectory.
struct Room {
    min: Vector3<f64>,
    max: Vector3<f64>,
}

impl Room {
    /// Distance along the unit direction `d` from the inside point `o` to the box.
    fn exit_distance(&self, o: &Vector3<f64>, d: &Vector3<f64>) -> f64 {
        (0..3)
            .filter_map(|i| {
                if d[i] > 1e-12 {
                    Some((self.max[i] - o[i]) / d[i])
                } else if d[i] < -1e-12 {
                    Some((self.min[i] - o[i]) / d[i])
                } else {
                    None
                }
            })
            .fold(f64::INFINITY, f64::min)
    }
}

fn normal2(rng: &mut ChaCha8Rng) -> Vector2<f64> {
    Vector2::new(StandardNormal.sample(rng), StandardNormal.sample(rng))
}

fn random_direction(rng: &mut ChaCha8Rng) -> Vector2<f64> {
    let a = rng.random_range(0.0..std::f64::consts::TAU);
    Vector2::new(a.cos(), a.sin())
}

/// Replays `sequence` (recorded IMU + ground truth + cam0 calibration) with simulated feature
/// tracks (see the module docs).
pub fn replay_euroc(sequence: &Sequence, config: &ReplayConfig) -> Result<ReplayData, ReplayError> {
    config.validate()?;
    let calibration = sequence.camera.ok_or(ReplayError::NoCamera)?;
    let k = calibration.camera;
    let d = calibration.distortion;
    let [w, h] = calibration.resolution;
    let camera = PinholeRadtan::new(
        k.fx,
        k.fy,
        k.cx,
        k.cy,
        [d[0], d[1], d[2], d[3], 0.0],
        (w, h),
    )
    .map_err(|e| ReplayError::InvalidCamera(e.to_string()))?;
    let t_bc = calibration.t_bc;
    let (t0, t1) = match config.time_range {
        Some([a, b]) => (a, b),
        None => (f64::NEG_INFINITY, f64::INFINITY),
    };
    let ground_truth: Vec<GroundTruthState> = sequence
        .ground_truth
        .iter()
        .filter(|g| g.t >= t0 && g.t <= t1)
        .copied()
        .collect();
    if ground_truth.len() < 2 {
        return Err(ReplayError::NoGroundTruth(ground_truth.len()));
    }
    let imu: Vec<_> = sequence
        .imu
        .iter()
        .filter(|s| {
            let t = s.time.as_seconds();
            t >= t0 && t <= t1
        })
        .copied()
        .collect();
    let gt_start = ground_truth[0].t;
    let gt_end = ground_truth[ground_truth.len() - 1].t;
    // Frames only where both the ground truth and the IMU exist.
    let imu_end = imu.last().map_or(gt_end, |s| s.time.as_seconds());
    let end = gt_end.min(imu_end);

    let (mut lo, mut hi) = (
        Vector3::repeat(f64::INFINITY),
        Vector3::repeat(f64::NEG_INFINITY),
    );
    for g in &ground_truth {
        lo = lo.inf(&g.state.t_wb.translation);
        hi = hi.sup(&g.state.t_wb.translation);
    }
    let margin = Vector3::from(config.room_margin);
    let room = Room {
        min: lo - margin,
        max: hi + margin,
    };

    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let dt = 1.0 / config.camera_rate;
    let mut tracks: Vec<ReplayTrack> = Vec::new();
    let mut live: Vec<LiveTrack> = Vec::new();
    let mut frames = Vec::new();
    let mut frame_times = Vec::new();
    let (wf, hf) = (f64::from(w), f64::from(h));
    let inside =
        |uv: &Vector2<f64>| uv.x >= 0.0 && uv.y >= 0.0 && uv.x <= wf - 1.0 && uv.y <= hf - 1.0;
    let mut n = 0usize;
    loop {
        let t = gt_start + n as f64 * dt;
        if t > end + 1e-9 {
            break;
        }
        n += 1;
        let Some(t_wb) = interpolate_ground_truth(&ground_truth, t) else {
            break;
        };
        let t_wc = t_wb * t_bc;
        let mut observations = Vec::with_capacity(config.features_per_frame);
        // 1. Live tracks.
        let mut kept = Vec::with_capacity(live.len());
        for mut track in live.drain(..) {
            let p_c = t_wc.inverse_transform_point(&track.landmark_w);
            let observed = (track.remaining > 0 && p_c.z >= config.depth_range[0] * 0.5)
                .then(|| camera.project(&p_c).ok())
                .flatten()
                .map(|uv| {
                    let mut uv = uv + normal2(&mut rng) * config.pixel_sigma;
                    if let Some((drift, jump, jump_at)) = track.outlier {
                        uv += drift * track.age as f64;
                        if track.age >= jump_at {
                            uv += jump;
                        }
                    }
                    uv
                })
                .filter(|uv| inside(uv));
            let Some(uv) = observed else {
                continue;
            };
            let Ok(point) = camera.pixel_to_normalized(&uv) else {
                continue;
            };
            let point = Vector3::new(point.x, point.y, 1.0);
            let velocity = track
                .previous_point
                .map_or_else(Vector2::zeros, |p| (point - p).xy() / dt);
            observations.push(FeatureObservation {
                feature_id: track.id,
                uv,
                point,
                velocity,
            });
            track.previous_point = Some(point);
            track.remaining -= 1;
            track.age += 1;
            tracks[track.id as usize].length += 1;
            kept.push(track);
        }
        live = kept;
        // 2. New tracks up to the target count.
        let mut attempts = 0;
        let needed = config.features_per_frame.saturating_sub(observations.len());
        let mut added = 0;
        while added < needed && attempts < 30 * needed.max(1) {
            attempts += 1;
            let b = config.border_px;
            let uv0 = Vector2::new(rng.random_range(b..wf - b), rng.random_range(b..hf - b));
            let min_d2 = config.min_distance_px * config.min_distance_px;
            if observations
                .iter()
                .any(|o| (o.uv - uv0).norm_squared() < min_d2)
            {
                continue;
            }
            let Ok(f_c) = camera.lift(&uv0) else {
                continue;
            };
            let d_w = t_wc.rotation * f_c;
            let o_w = t_wc.translation;
            let s = room.exit_distance(&o_w, &d_w);
            if !s.is_finite() || s <= 0.0 {
                continue;
            }
            let s = s * (1.0 - config.clutter * rng.random::<f64>());
            let depth = s * f_c.z;
            if depth < config.depth_range[0] || depth > config.depth_range[1] {
                continue;
            }
            let landmark_w = o_w + d_w * s;
            let id = tracks.len() as u64;
            let planned_length = rng.random_range(config.track_length[0]..=config.track_length[1]);
            let outlier = (rng.random::<f64>() < config.outlier_fraction).then(|| {
                let speed =
                    rng.random_range(config.outlier_drift_px[0]..=config.outlier_drift_px[1]);
                let jump = rng.random_range(config.outlier_jump_px[0]..=config.outlier_jump_px[1]);
                let jump_at = rng.random_range(1..=planned_length.max(1));
                (
                    random_direction(&mut rng) * speed,
                    random_direction(&mut rng) * jump,
                    jump_at,
                )
            });
            let uv = uv0 + normal2(&mut rng) * config.pixel_sigma;
            if !inside(&uv) {
                continue;
            }
            let Ok(point) = camera.pixel_to_normalized(&uv) else {
                continue;
            };
            let point = Vector3::new(point.x, point.y, 1.0);
            tracks.push(ReplayTrack {
                feature_id: id,
                landmark_w,
                planned_length,
                length: 1,
                outlier: outlier.is_some(),
            });
            observations.push(FeatureObservation {
                feature_id: id,
                uv,
                point,
                velocity: Vector2::zeros(),
            });
            live.push(LiveTrack {
                id,
                landmark_w,
                remaining: planned_length - 1,
                outlier,
                age: 1,
                previous_point: Some(point),
            });
            added += 1;
        }
        observations.sort_by_key(|o| o.feature_id);
        frame_times.push(t);
        frames.push(CameraFrame { t, observations });
    }
    Ok(ReplayData {
        sequence: Sequence {
            time_origin_ns: sequence.time_origin_ns,
            imu,
            ground_truth,
            frame_times,
            frames,
            camera: Some(crate::dataset::CameraCalibration {
                rate_hz: config.camera_rate,
                ..calibration
            }),
            imu_noise: sequence.imu_noise,
        },
        tracks,
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::dataset::read_euroc;

    fn micro() -> Sequence {
        read_euroc(&factorgraph::testing::shared_data(
            "vio/euroc_V1_01_easy_micro",
        ))
        .unwrap()
    }

    fn short_config() -> ReplayConfig {
        ReplayConfig {
            time_range: Some([5.0, 25.0]),
            ..ReplayConfig::default()
        }
    }

    #[test]
    fn replay_hermite_interpolation_is_exact_at_samples_and_smooth_between() {
        let gt: Vec<GroundTruthState> = (0..3)
            .map(|i| {
                let t = i as f64 * 0.05;
                GroundTruthState {
                    t,
                    state: factors::imu::ImuState {
                        t_wb: Se3::new(Default::default(), Vector3::new(t * t, 2.0 * t, 0.0)),
                        v_wb: Vector3::new(2.0 * t, 2.0, 0.0),
                        ..Default::default()
                    },
                }
            })
            .collect();
        let p = interpolate_ground_truth(&gt, 0.05).unwrap().translation;
        assert!((p - gt[1].state.t_wb.translation).norm() < 1e-15);
        // A quadratic is reproduced exactly by cubic Hermite.
        let p = interpolate_ground_truth(&gt, 0.07).unwrap().translation;
        assert!((p - Vector3::new(0.0049, 0.14, 0.0)).norm() < 1e-12, "{p}");
    }

    #[test]
    #[cfg_attr(not(shared_data), ignore = "needs ../shared/data")]
    fn replay_projections_agree_with_ground_truth() {
        let seq = micro();
        let data = replay_euroc(&seq, &short_config()).unwrap();
        let s = &data.sequence;
        assert_eq!(
            s.imu.first().map(|m| m.time),
            seq.imu
                .iter()
                .find(|m| m.time.as_seconds() >= 5.0)
                .map(|m| m.time)
        );
        // The IMU is the recorded one, sample for sample.
        let i0 = seq
            .imu
            .iter()
            .position(|m| m.time == s.imu[0].time)
            .unwrap();
        assert_eq!(&seq.imu[i0..i0 + s.imu.len()], &s.imu[..]);
        let cal = s.camera.unwrap();
        let k = cal.camera;
        let dd = cal.distortion;
        let cam = PinholeRadtan::new(
            k.fx,
            k.fy,
            k.cx,
            k.cy,
            [dd[0], dd[1], dd[2], dd[3], 0.0],
            (752, 480),
        )
        .unwrap();
        let mut max_inlier = 0.0f64;
        let mut max_outlier = 0.0f64;
        for frame in s.frames.iter().step_by(37) {
            let t_wc = interpolate_ground_truth(&s.ground_truth, frame.t).unwrap() * cal.t_bc;
            for o in &frame.observations {
                let track = &data.tracks[o.feature_id as usize];
                let uv = cam
                    .project(&t_wc.inverse_transform_point(&track.landmark_w))
                    .unwrap();
                let e = (uv - o.uv).norm();
                if track.outlier {
                    max_outlier = max_outlier.max(e);
                } else {
                    max_inlier = max_inlier.max(e);
                }
                // The normalised point is the undistorted measured pixel.
                let back = cam.project(&o.point).unwrap();
                assert!((back - o.uv).norm() < 1e-6);
                assert_eq!(o.point.z, 1.0);
                let depth = t_wc.inverse_transform_point(&track.landmark_w).z;
                assert!(depth > 0.5 && depth < 8.5, "depth {depth}");
            }
        }
        // 1 px noise: 2-D error beyond 5.5 px has probability ~3e-7 per observation.
        assert!(max_inlier < 5.5, "inlier reprojection {max_inlier}");
        assert!(
            max_outlier > 10.0,
            "outliers must be inconsistent: {max_outlier}"
        );
    }

    #[test]
    #[cfg_attr(not(shared_data), ignore = "needs ../shared/data")]
    fn replay_counts_lengths_and_outliers_as_configured() {
        let seq = micro();
        let config = short_config();
        let data = replay_euroc(&seq, &config).unwrap();
        let s = &data.sequence;
        // 20 s at 20 Hz.
        assert!(
            (s.frames.len() as i64 - 401).abs() <= 1,
            "{}",
            s.frames.len()
        );
        assert_eq!(s.frame_times.len(), s.frames.len());
        let counts: Vec<usize> = s.frames.iter().map(|f| f.observations.len()).collect();
        let mean = counts.iter().sum::<usize>() as f64 / counts.len() as f64;
        assert!(
            mean > 140.0 && counts.iter().all(|&c| c <= 150),
            "mean {mean}"
        );
        for t in &data.tracks {
            assert!(t.length <= t.planned_length && (5..=40).contains(&t.planned_length));
        }
        let finished: Vec<_> = data
            .tracks
            .iter()
            .filter(|t| t.length == t.planned_length)
            .collect();
        assert!(finished.len() as f64 > 0.5 * data.tracks.len() as f64);
        let mean_len =
            data.tracks.iter().map(|t| t.length).sum::<usize>() as f64 / data.tracks.len() as f64;
        assert!(
            mean_len > 8.0 && mean_len < 23.0,
            "mean track length {mean_len}"
        );
        let outliers =
            data.tracks.iter().filter(|t| t.outlier).count() as f64 / data.tracks.len() as f64;
        assert!(
            (outliers - 0.05).abs() < 0.015,
            "outlier fraction {outliers}"
        );
        // Velocities: zero on the first observation, finite difference afterwards.
        let (f0, f1) = (&s.frames[10], &s.frames[11]);
        for o in &f1.observations {
            match f0
                .observations
                .iter()
                .find(|p| p.feature_id == o.feature_id)
            {
                Some(p) => assert!(((o.point - p.point).xy() * 20.0 - o.velocity).norm() < 1e-6),
                None => assert_eq!(o.velocity, Vector2::zeros()),
            }
        }
        // Deterministic.
        assert_eq!(replay_euroc(&seq, &config).unwrap(), data);
    }
}
