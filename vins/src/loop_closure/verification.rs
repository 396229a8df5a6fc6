//! Geometric verification of a loop candidate (VINS-Mono's `KeyFrame::findConnection`).
//!
//! 1. Descriptor matching accelerated by the direct index: only features under the same
//!    vocabulary node at level `l` are compared; every feature of the loop keyframe that has
//!    a 3-D point takes its nearest query feature by Hamming distance (at most
//!    `max_hamming`, and below `ratio ×` the second nearest), one loop feature per query
//!    feature (the closest).
//! 2. Fundamental-matrix RANSAC on the matches, in the pixels of a virtual pinhole camera
//!    (focal length `virtual_focal`, as VINS-Mono undistorts to `FOCAL_LENGTH = 460`):
//!    at least `min_fundamental_inliers` (VINS-Mono: 12) inliers.
//! 3. PnP RANSAC (P3P + Levenberg–Marquardt refit) on the fundamental inliers: the loop
//!    keyframe's 3-D points `X_l` (its camera frame) against the query's bearings give
//!    `T_ql` (`X_q = R_ql X_l + t_ql`), with at least `min_pnp_inliers` inliers
//!    (VINS-Mono's `MIN_LOOP_NUM = 25`).
//!
//! The result is `T_lq = T_ql⁻¹`: the query camera in the loop keyframe's camera frame.

use factorgraph::lie::Se3;
use nalgebra::{Vector2, Vector3};
use serde::{Deserialize, Serialize};

use super::brief::Descriptor;
use super::vocabulary::FeatureVector;
use crate::camera::{Camera, CameraModel};
use crate::geometry::{ransac, FundamentalEstimator, InlierThreshold, PnPEstimator, RansacOptions};

/// Options of [`verify_loop`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct VerificationOptions {
    /// Largest Hamming distance of a match (VINS-Mono: 80).
    pub max_hamming: u32,
    /// Nearest / second-nearest distance ratio (1 disables the test).
    pub ratio: f64,
    /// Focal length of the virtual pinhole camera (px).
    pub virtual_focal: f64,
    /// Sampson threshold of the fundamental RANSAC (virtual px; VINS-Mono: 3).
    pub fundamental_threshold: f64,
    /// Minimum fundamental inliers (VINS-Mono: 12).
    pub min_fundamental_inliers: usize,
    /// Reprojection threshold of the PnP RANSAC (virtual px).
    pub pnp_threshold: f64,
    /// Minimum PnP inliers (VINS-Mono: 25).
    pub min_pnp_inliers: usize,
    /// RANSAC iteration cap.
    pub max_iterations: usize,
    /// RANSAC seed.
    pub seed: u64,
}

impl Default for VerificationOptions {
    fn default() -> Self {
        Self {
            max_hamming: 80,
            ratio: 0.9,
            virtual_focal: 460.0,
            fundamental_threshold: 3.0,
            min_fundamental_inliers: 12,
            pnp_threshold: 3.0,
            min_pnp_inliers: 25,
            max_iterations: 500,
            seed: 0,
        }
    }
}

/// The features of a keyframe: pixels, descriptors, the direct index over them, and the
/// 3-D point of each feature in the keyframe's camera frame (m) where known.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct KeyframeFeatures {
    /// Pixels `(x, y)`.
    pub keypoints: Vec<[f32; 2]>,
    /// One descriptor per keypoint.
    pub descriptors: Vec<Descriptor>,
    /// `p_c` per keypoint (camera frame), `None` for features without depth.
    pub points_c: Vec<Option<[f64; 3]>>,
    /// Direct index (vocabulary nodes at level `l` → keypoint indices).
    pub direct_index: FeatureVector,
}

/// Why a candidate was rejected.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum VerificationFailure {
    /// The keyframes' feature lists are inconsistent (lengths differ).
    #[error("inconsistent keyframe features: {0}")]
    InvalidInput(&'static str),
    /// Too few descriptor matches.
    #[error("{found} descriptor matches, {needed} needed")]
    NotEnoughMatches {
        /// Matches found.
        found: usize,
        /// Needed.
        needed: usize,
    },
    /// Too few fundamental-matrix inliers.
    #[error("{inliers} fundamental inliers, {needed} needed")]
    Fundamental {
        /// Inliers found.
        inliers: usize,
        /// Needed.
        needed: usize,
    },
    /// Too few PnP inliers.
    #[error("{inliers} PnP inliers, {needed} needed")]
    Pnp {
        /// Inliers found.
        inliers: usize,
        /// Needed.
        needed: usize,
    },
}

/// A verified loop.
#[derive(Debug, Clone, PartialEq)]
pub struct VerifiedLoop {
    /// `T_lq`: the query camera in the loop keyframe's camera frame.
    pub t_lq: Se3,
    /// Descriptor matches.
    pub matches: usize,
    /// Fundamental inliers.
    pub fundamental_inliers: usize,
    /// PnP inliers.
    pub pnp_inliers: usize,
    /// `(loop feature, query feature)` of the PnP inliers.
    pub inlier_pairs: Vec<(usize, usize)>,
}

fn check(f: &KeyframeFeatures) -> Result<(), VerificationFailure> {
    if f.descriptors.len() != f.keypoints.len() || f.points_c.len() != f.keypoints.len() {
        return Err(VerificationFailure::InvalidInput(
            "keypoints, descriptors and points_c must have one entry per feature",
        ));
    }
    let n = f.keypoints.len() as u32;
    if f.direct_index
        .0
        .iter()
        .flat_map(|x| x.1.iter())
        .any(|&i| i >= n)
    {
        return Err(VerificationFailure::InvalidInput(
            "the direct index names a feature that does not exist",
        ));
    }
    Ok(())
}

/// Descriptor matches `(loop feature, query feature, distance)` through the direct index
/// (see the module docs).
pub fn match_features(
    loop_kf: &KeyframeFeatures,
    query: &KeyframeFeatures,
    options: &VerificationOptions,
) -> Vec<(usize, usize, u32)> {
    let (a, b) = (&loop_kf.direct_index.0, &query.direct_index.0);
    let (mut i, mut j) = (0, 0);
    // Best loop feature per query feature.
    let mut best_for_query: std::collections::HashMap<usize, (usize, u32)> =
        std::collections::HashMap::new();
    while i < a.len() && j < b.len() {
        match a[i].0.cmp(&b[j].0) {
            std::cmp::Ordering::Less => i += 1,
            std::cmp::Ordering::Greater => j += 1,
            std::cmp::Ordering::Equal => {
                for &l in &a[i].1 {
                    let l = l as usize;
                    if loop_kf.points_c.get(l).is_none_or(|p| p.is_none()) {
                        continue;
                    }
                    let dl = &loop_kf.descriptors[l];
                    let (mut best, mut second) = ((u32::MAX, 0usize), u32::MAX);
                    for &q in &b[j].1 {
                        let d = dl.distance(&query.descriptors[q as usize]);
                        if d < best.0 {
                            second = best.0;
                            best = (d, q as usize);
                        } else if d < second {
                            second = d;
                        }
                    }
                    let ratio_ok =
                        second == u32::MAX || (best.0 as f64) < options.ratio * second as f64;
                    if best.0 <= options.max_hamming && ratio_ok {
                        let e = best_for_query.entry(best.1).or_insert((l, best.0));
                        if best.0 < e.1 {
                            *e = (l, best.0);
                        }
                    }
                }
                i += 1;
                j += 1;
            }
        }
    }
    let mut out: Vec<(usize, usize, u32)> = best_for_query
        .into_iter()
        .map(|(q, (l, d))| (l, q, d))
        .collect();
    out.sort_unstable();
    out
}

/// Verifies a loop between the older keyframe `loop_kf` and `query`, both seen by `camera`
/// (see the module docs).
pub fn verify_loop(
    camera: &Camera,
    loop_kf: &KeyframeFeatures,
    query: &KeyframeFeatures,
    options: &VerificationOptions,
) -> Result<VerifiedLoop, VerificationFailure> {
    check(loop_kf)?;
    check(query)?;
    let matches = match_features(loop_kf, query, options);
    let needed = options.min_fundamental_inliers.max(8);
    // Bearings of both sides (pixels the camera cannot lift are dropped).
    let lift = |k: &[f32; 2]| -> Option<Vector3<f64>> {
        let b = camera.lift(&Vector2::new(k[0] as f64, k[1] as f64)).ok()?;
        (b.z > 1e-6 && b.iter().all(|v| v.is_finite())).then(|| b / b.z)
    };
    let (w, h) = camera.image_size();
    let centre = Vector2::new(w as f64 / 2.0, h as f64 / 2.0);
    let virt = |b: &Vector3<f64>| Vector2::new(b.x, b.y) * options.virtual_focal + centre;
    let mut pairs = Vec::new();
    for &(l, q, _) in &matches {
        if let (Some(bl), Some(bq), Some(Some(p))) = (
            lift(&loop_kf.keypoints[l]),
            lift(&query.keypoints[q]),
            loop_kf.points_c.get(l),
        ) {
            pairs.push((l, q, bl, bq, Vector3::from(*p)));
        }
    }
    if pairs.len() < needed {
        return Err(VerificationFailure::NotEnoughMatches {
            found: pairs.len(),
            needed,
        });
    }
    let data: Vec<(Vector2<f64>, Vector2<f64>)> =
        pairs.iter().map(|p| (virt(&p.2), virt(&p.3))).collect();
    let ropts = RansacOptions {
        threshold: InlierThreshold::Pixels {
            px: options.fundamental_threshold,
            focal: options.virtual_focal,
        },
        max_iterations: options.max_iterations,
        seed: options.seed,
        ..Default::default()
    };
    let f = ransac(&FundamentalEstimator, &data, &ropts).map_err(|_| {
        VerificationFailure::Fundamental {
            inliers: 0,
            needed: options.min_fundamental_inliers,
        }
    })?;
    if f.num_inliers < options.min_fundamental_inliers {
        return Err(VerificationFailure::Fundamental {
            inliers: f.num_inliers,
            needed: options.min_fundamental_inliers,
        });
    }
    let kept: Vec<_> = pairs
        .iter()
        .zip(&f.inliers)
        .filter(|(_, &inl)| inl)
        .map(|(p, _)| p)
        .collect();
    let pnp_data: Vec<(Vector3<f64>, Vector3<f64>)> = kept.iter().map(|p| (p.4, p.3)).collect();
    let popts = RansacOptions {
        threshold: InlierThreshold::Pixels {
            px: options.pnp_threshold,
            focal: options.virtual_focal,
        },
        ..ropts
    };
    let pnp = ransac(&PnPEstimator::default(), &pnp_data, &popts).map_err(|_| {
        VerificationFailure::Pnp {
            inliers: 0,
            needed: options.min_pnp_inliers,
        }
    })?;
    if pnp.num_inliers < options.min_pnp_inliers {
        return Err(VerificationFailure::Pnp {
            inliers: pnp.num_inliers,
            needed: options.min_pnp_inliers,
        });
    }
    let inlier_pairs = kept
        .iter()
        .zip(&pnp.inliers)
        .filter(|(_, &inl)| inl)
        .map(|(p, _)| (p.0, p.1))
        .collect();
    Ok(VerifiedLoop {
        t_lq: pnp.model.inverse(),
        matches: matches.len(),
        fundamental_inliers: f.num_inliers,
        pnp_inliers: pnp.num_inliers,
        inlier_pairs,
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::camera::PinholeRadtan;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn camera() -> Camera {
        Camera::PinholeRadtan(
            PinholeRadtan::new(400.0, 400.0, 320.0, 240.0, [0.0; 5], (640, 480)).unwrap(),
        )
    }

    fn random_descriptor(rng: &mut ChaCha8Rng) -> Descriptor {
        Descriptor([rng.random(), rng.random(), rng.random(), rng.random()])
    }

    /// Loop keyframe with 150 points (120 with depth), the query seeing them from `t_lq`
    /// with 8 flipped bits per descriptor, plus 80 unrelated query features.
    fn scene(t_lq: &Se3, rng: &mut ChaCha8Rng) -> (KeyframeFeatures, KeyframeFeatures) {
        let cam = camera();
        let mut lk = KeyframeFeatures::default();
        let mut qk = KeyframeFeatures::default();
        while lk.keypoints.len() < 150 {
            let p = Vector3::new(
                rng.random_range(-2.0..2.0),
                rng.random_range(-1.5..1.5),
                rng.random_range(2.0..6.0),
            );
            let q = t_lq.inverse_transform_point(&p);
            let (Ok(ul), Ok(uq)) = (cam.project(&p), cam.project(&q)) else {
                continue;
            };
            if q.z < 0.5 || uq.x < 0.0 || uq.y < 0.0 || uq.x > 639.0 || uq.y > 479.0 {
                continue;
            }
            let d = random_descriptor(rng);
            let mut dq = d;
            for _ in 0..8 {
                let b = rng.random_range(0..256);
                dq.0[b / 64] ^= 1 << (b % 64);
            }
            let n = lk.keypoints.len();
            lk.keypoints.push([ul.x as f32, ul.y as f32]);
            lk.descriptors.push(d);
            lk.points_c.push((n < 120).then(|| p.into()));
            qk.keypoints.push([uq.x as f32, uq.y as f32]);
            qk.descriptors.push(dq);
            qk.points_c.push(None);
        }
        for _ in 0..80 {
            qk.keypoints
                .push([rng.random_range(0.0..639.0), rng.random_range(0.0..479.0)]);
            qk.descriptors.push(random_descriptor(rng));
            qk.points_c.push(None);
        }
        lk.direct_index = FeatureVector(vec![(0, (0..lk.keypoints.len() as u32).collect())]);
        qk.direct_index = FeatureVector(vec![(0, (0..qk.keypoints.len() as u32).collect())]);
        (lk, qk)
    }

    #[test]
    fn recovers_the_relative_pose_of_a_true_loop() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let t_lq = Se3::new(
            nalgebra::UnitQuaternion::from_euler_angles(0.02, -0.1, 0.05),
            Vector3::new(0.3, -0.05, 0.2),
        );
        let (lk, qk) = scene(&t_lq, &mut rng);
        let v = verify_loop(&camera(), &lk, &qk, &VerificationOptions::default()).unwrap();
        let e = v.t_lq.inverse().compose(&t_lq);
        assert!(
            e.translation.norm() < 1e-3 && e.rotation.angle() < 1e-3,
            "{e:?}"
        );
        assert!(v.pnp_inliers >= 110, "{v:?}");
        assert!(v.inlier_pairs.iter().all(|&(l, q)| l == q));
    }

    #[test]
    fn rejects_unrelated_frames_and_bad_input() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let (lk, _) = scene(&Se3::identity(), &mut rng);
        let (_, other) = scene(&Se3::identity(), &mut rng);
        let r = verify_loop(&camera(), &lk, &other, &VerificationOptions::default());
        assert!(
            matches!(r, Err(VerificationFailure::NotEnoughMatches { .. })),
            "{r:?}"
        );
        // Geometrically inconsistent matches: the query's pixels shuffled.
        let (lk, mut qk) = scene(&Se3::identity(), &mut rng);
        let n = qk.keypoints.len();
        for i in 0..n {
            qk.keypoints.swap(i, rng.random_range(0..n));
        }
        let r = verify_loop(&camera(), &lk, &qk, &VerificationOptions::default());
        assert!(
            matches!(
                r,
                Err(VerificationFailure::Fundamental { .. } | VerificationFailure::Pnp { .. })
            ),
            "{r:?}"
        );
        let mut broken = lk.clone();
        broken.points_c.pop();
        assert!(matches!(
            verify_loop(&camera(), &broken, &lk, &VerificationOptions::default()),
            Err(VerificationFailure::InvalidInput(_))
        ));
    }
}
