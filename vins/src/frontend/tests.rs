#![allow(clippy::unwrap_used, clippy::expect_used)]

use super::*;
use crate::camera::{Camera, CameraModel, PinholeRadtan};
use crate::image::{warp_affine, GrayImage};
use nalgebra::Vector2;

/// A smooth random texture (sum of blurred blobs) for tests that need no data.
pub(crate) fn blob_texture(w: usize, h: usize, seed: u64) -> GrayImage {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut f = vec![90.0f32; w * h];
    for _ in 0..(w * h / 150) {
        let (cx, cy) = (
            rng.random_range(0.0..w as f32),
            rng.random_range(0.0..h as f32),
        );
        let r: f32 = rng.random_range(2.0..7.0);
        let a: f32 = rng.random_range(-70.0..70.0);
        let ri = (3.0 * r) as isize;
        for dy in -ri..=ri {
            for dx in -ri..=ri {
                let (x, y) = (cx as isize + dx, cy as isize + dy);
                if x < 0 || y < 0 || x >= w as isize || y >= h as isize {
                    continue;
                }
                let d2 = (x as f32 - cx).powi(2) + (y as f32 - cy).powi(2);
                f[y as usize * w + x as usize] += a * (-d2 / (2.0 * r * r)).exp();
            }
        }
    }
    let data = f
        .iter()
        .map(|v| v.round().clamp(0.0, 255.0) as u8)
        .collect();
    GrayImage::from_raw(w, h, data).unwrap()
}

pub(crate) fn euroc_camera() -> Camera {
    crate::render::euroc_cam0().unwrap().0
}

/// Tracks the corners of `img` into its warps; returns (median error, tracked fraction) per
/// warp over the corners whose warped window stays inside the image.
fn warp_errors(img: &GrayImage, warps: &[([[f64; 2]; 2], [f64; 2])]) -> Vec<(f64, f64)> {
    let opts = KltOptions::default();
    let corners = good_features_to_track(
        img,
        &CornerOptions {
            max_corners: 150,
            min_distance: 20.0,
            ..CornerOptions::default()
        },
        None,
    );
    assert!(corners.len() > 80, "{} corners", corners.len());
    let pts: Vec<[f32; 2]> = corners.iter().map(|c| [c.x, c.y]).collect();
    let prev = klt_pyramid(img, &opts);
    let mut ws = KltWorkspace::default();
    let (w, h) = (img.width() as f64, img.height() as f64);
    warps
        .iter()
        .map(|&(a, t)| {
            let warped = warp_affine(img, a, t).unwrap();
            let next = klt_pyramid(&warped, &opts);
            let res = track_klt(&prev, &next, &pts, None, &opts, &mut ws);
            let mut errs = Vec::new();
            let mut good = 0usize;
            for (p, r) in pts.iter().zip(&res) {
                let (x, y) = (p[0] as f64, p[1] as f64);
                let ex = a[0][0] * x + a[0][1] * y + t[0];
                let ey = a[1][0] * x + a[1][1] * y + t[1];
                let m = 12.0;
                // Good corners: their window is inside both images.
                if ex < m || ey < m || ex > w - m || ey > h - m {
                    continue;
                }
                if x < m || y < m || x > w - m || y > h - m {
                    continue;
                }
                good += 1;
                if r.status {
                    errs.push((r.point[0] as f64 - ex).hypot(r.point[1] as f64 - ey));
                }
            }
            errs.sort_by(f64::total_cmp);
            let median = errs.get(errs.len() / 2).copied().unwrap_or(f64::INFINITY);
            // Count as tracked only points within 0.5 px of the truth.
            let tracked = errs.iter().filter(|&&e| e < 0.5).count() as f64 / good.max(1) as f64;
            (median, tracked)
        })
        .collect()
}

fn rotation_about(c: [f64; 2], angle: f64, scale: f64) -> ([[f64; 2]; 2], [f64; 2]) {
    let (s, co) = angle.sin_cos();
    let a = [[scale * co, -scale * s], [scale * s, scale * co]];
    let t = [
        c[0] - a[0][0] * c[0] - a[0][1] * c[1],
        c[1] - a[1][0] * c[0] - a[1][1] * c[1],
    ];
    (a, t)
}

/// Shifts (sub-pixel to 29 px) and small rotations / scale / affine changes: the deformations
/// that a translational LK window follows to ≤ 0.05 px (OpenCV gives the same errors).
fn small_warps(w: f64, h: f64) -> Vec<([[f64; 2]; 2], [f64; 2])> {
    let id = [[1.0, 0.0], [0.0, 1.0]];
    let c = [w / 2.0, h / 2.0];
    vec![
        (id, [0.37, -0.61]),
        (id, [3.3, 2.7]),
        (id, [12.4, -7.8]),
        (id, [-25.3, 14.6]),
        rotation_about(c, 0.5f64.to_radians(), 1.0),
        rotation_about(c, -0.3f64.to_radians(), 1.005),
        ([[1.003, 0.002], [-0.002, 0.997]], [2.6, -1.4]),
    ]
}

/// Larger in-window deformations (2° rotation, 2 % scale, 1–1.5 % affine): translational LK
/// is biased there (OpenCV 5.1 on the same warps: median 0.134, 0.085, 0.056 px).
fn large_warps(w: f64, h: f64) -> Vec<([[f64; 2]; 2], [f64; 2])> {
    let c = [w / 2.0, h / 2.0];
    vec![
        rotation_about(c, 2f64.to_radians(), 1.0),
        rotation_about(c, -1f64.to_radians(), 1.02),
        ([[1.01, 0.015], [-0.01, 0.99]], [4.2, -3.1]),
    ]
}

#[test]
fn klt_on_synthetic_warps_of_a_texture() {
    let img = blob_texture(320, 240, 3);
    let warps = &small_warps(320.0, 240.0)[..3];
    for (k, (median, tracked)) in warp_errors(&img, warps).into_iter().enumerate() {
        assert!(median <= 0.05, "warp {k}: median {median}");
        assert!(tracked >= 0.95, "warp {k}: tracked {tracked}");
    }
}

#[test]
#[cfg_attr(not(shared_data), ignore = "needs ../shared/data")]
fn klt_on_synthetic_warps_of_a_real_euroc_frame() {
    let path = factorgraph::testing::shared_data(
        "vio/euroc_V1_01_easy_micro/mav0/cam0/data/1403715273262142976.png",
    );
    let img = GrayImage::load(path).unwrap();
    for (k, (median, tracked)) in warp_errors(&img, &small_warps(752.0, 480.0))
        .into_iter()
        .enumerate()
    {
        eprintln!("small warp {k}: median {median:.4} px, tracked {tracked:.3}");
        assert!(median <= 0.05, "warp {k}: median {median}");
        assert!(tracked >= 0.95, "warp {k}: tracked {tracked}");
    }
    for (k, (median, tracked)) in warp_errors(&img, &large_warps(752.0, 480.0))
        .into_iter()
        .enumerate()
    {
        eprintln!("large warp {k}: median {median:.4} px, tracked {tracked:.3}");
        assert!(median <= 0.15, "warp {k}: median {median}");
        assert!(tracked >= 0.95, "warp {k}: tracked {tracked}");
    }
}

#[test]
fn tracker_keeps_ids_and_spreads_features() {
    let img = blob_texture(376, 240, 5);
    let camera = Camera::PinholeRadtan(
        PinholeRadtan::new(230.0, 230.0, 188.0, 120.0, [0.0; 5], (376, 240)).unwrap(),
    );
    let mut tracker = FeatureTracker::new(
        camera,
        TrackerOptions {
            max_features: 60,
            min_distance: 15.0,
            publish_rate_hz: 0.0,
            ..TrackerOptions::default()
        },
    );
    let f0 = tracker.track(0.0, &img).unwrap();
    assert!(f0.observations.len() >= 50, "{}", f0.observations.len());
    assert!(f0
        .observations
        .iter()
        .all(|o| o.velocity == nalgebra::Vector2::zeros()));
    let shifted = warp_affine(&img, [[1.0, 0.0], [0.0, 1.0]], [2.0, 1.0]).unwrap();
    let f1 = tracker.track(0.05, &shifted).unwrap();
    let common: Vec<_> = f1
        .observations
        .iter()
        .filter_map(|o| {
            f0.observations
                .iter()
                .find(|p| p.feature_id == o.feature_id)
                .map(|p| (p, o))
        })
        .collect();
    assert!(common.len() as f64 >= 0.9 * f0.observations.len() as f64);
    let mut errs: Vec<f64> = common
        .iter()
        .map(|(p, o)| (o.uv - p.uv - nalgebra::Vector2::new(2.0, 1.0)).norm())
        .collect();
    errs.sort_by(f64::total_cmp);
    assert!(errs[errs.len() / 2] < 0.01, "{errs:?}");
    // A few weak corners of the smooth texture slide along an edge by ~1 px (parallel to the
    // motion, so neither the forward-backward check nor the F test can see it).
    assert!(errs[errs.len() * 8 / 10] < 0.05, "{errs:?}");
    for (p, o) in &common {
        // Velocity of the normalised point: 2 px/0.05 s at f = 230.
        let v = (o.uv.x - p.uv.x) / 230.0 / 0.05;
        assert!((o.velocity.x - v).abs() < 1e-6);
    }
    assert!(f1
        .observations
        .windows(2)
        .all(|w| w[0].feature_id < w[1].feature_id));
    assert!(tracker.debug_image().is_some());
}

/// VINS-Mono's publish rate: at 10 Hz of a 20 Hz stream every second image is published;
/// the images in between are tracked (the tracks move on with them) but get no RANSAC and no
/// new corners, and their velocities are image to image.
#[test]
fn tracker_publishes_at_its_rate_and_tracks_every_image() {
    let img = blob_texture(376, 240, 5);
    let camera = Camera::PinholeRadtan(
        PinholeRadtan::new(230.0, 230.0, 188.0, 120.0, [0.0; 5], (376, 240)).unwrap(),
    );
    let options = TrackerOptions {
        max_features: 60,
        min_distance: 15.0,
        ..TrackerOptions::default()
    };
    assert_eq!(options.publish_rate_hz, 10.0);
    let mut tracker = FeatureTracker::new(camera, options);
    let mut published = Vec::new();
    let mut last_ids = Vec::new();
    for k in 0..8 {
        let shift = [0.5 * k as f64, 0.25 * k as f64];
        let image = warp_affine(&img, [[1.0, 0.0], [0.0, 1.0]], shift).unwrap();
        let before: Vec<u64> = tracker.tracks().map(|t| t.0).collect();
        let out = tracker.track(k as f64 * 0.05, &image);
        let stats = tracker.last_stats();
        if let Some(frame) = out {
            published.push(k);
            let mut vx: Vec<f64> = frame
                .observations
                .iter()
                .filter(|o| before.contains(&o.feature_id))
                .map(|o| o.velocity.x)
                .collect();
            vx.sort_by(f64::total_cmp);
            if k > 0 {
                // 0.5 px per 0.05 s image step at f = 230, whatever the published spacing.
                let median = vx[vx.len() / 2];
                assert!((median - 0.5 / 230.0 / 0.05).abs() < 1e-3, "{median}");
            }
            last_ids = frame.observations.iter().map(|o| o.feature_id).collect();
        } else {
            assert_eq!(stats.new, 0);
            assert_eq!(stats.lost_ransac + stats.lost_mask, 0);
            // The tracks moved on: every surviving id was there before.
            assert!(tracker.tracks().all(|t| before.contains(&t.0)));
            assert!(tracker.tracks().count() + 3 >= last_ids.len());
        }
    }
    assert_eq!(published, vec![0, 2, 4, 6]);
    // Rate 0 publishes every image.
    let mut every = FeatureTracker::new(
        tracker.camera().clone(),
        TrackerOptions {
            publish_rate_hz: 0.0,
            ..options
        },
    );
    assert!((0..4).all(|k| every.track(k as f64 * 0.05, &img).is_some()));
}

/// Residuals (px) of `pairs` (pixel in the first image, pixel in a later one) after the
/// affine image motion fitted to them by least squares.
fn affine_residuals(pairs: &[(Vector2<f64>, Vector2<f64>)]) -> Vec<f64> {
    let x = nalgebra::DMatrix::from_fn(pairs.len(), 3, |i, j| match j {
        0 => pairs[i].0.x,
        1 => pairs[i].0.y,
        _ => 1.0,
    });
    let y = nalgebra::DMatrix::from_fn(pairs.len(), 2, |i, j| pairs[i].1[j]);
    let m = (x.transpose() * &x)
        .lu()
        .solve(&(x.transpose() * &y))
        .unwrap();
    let r = &x * m - y;
    (0..pairs.len())
        .map(|i| (r[(i, 0)].powi(2) + r[(i, 1)].powi(2)).sqrt())
        .collect()
}

/// Residuals (px) of `pairs` after the image motion of a rotating camera: the homography
/// `x₁ ~ H x₀` between the undistorted normalised points (DLT, exact for a pure rotation
/// `H = R₁₀` whatever the depths), mapped back through the camera's distortion. An affine
/// fit in distorted pixels is not: under EuRoC's radial distortion a 0.15° tilt alone leaves
/// p95 ≈ 0.2 px (`rotation_residual_is_exact_where_affine_is_not`).
fn rotation_residuals(camera: &Camera, pairs: &[(Vector2<f64>, Vector2<f64>)]) -> Vec<f64> {
    let n: Vec<_> = pairs
        .iter()
        .map(|(a, b)| {
            (
                camera.pixel_to_normalized(a).unwrap(),
                camera.pixel_to_normalized(b).unwrap(),
            )
        })
        .collect();
    let mut a = nalgebra::DMatrix::<f64>::zeros(2 * n.len(), 9);
    for (i, (p, q)) in n.iter().enumerate() {
        let x = [p.x, p.y, 1.0];
        for k in 0..3 {
            a[(2 * i, k)] = x[k];
            a[(2 * i, 6 + k)] = -q.x * x[k];
            a[(2 * i + 1, 3 + k)] = x[k];
            a[(2 * i + 1, 6 + k)] = -q.y * x[k];
        }
    }
    let eig = (a.transpose() * &a).symmetric_eigen();
    let k = eig.eigenvalues.imin();
    let h = nalgebra::Matrix3::from_fn(|r, c| eig.eigenvectors[(3 * r + c, k)]);
    n.iter()
        .zip(pairs)
        .map(|((p, _), (_, uv1))| {
            let x = h * nalgebra::Vector3::new(p.x, p.y, 1.0);
            let uv = camera.project(&(x / x.z)).unwrap();
            (uv - uv1).norm()
        })
        .collect()
}

#[test]
fn rotation_residual_is_exact_where_affine_is_not() {
    use nalgebra::{UnitQuaternion, Vector3};
    let cam = euroc_camera();
    let r = UnitQuaternion::from_scaled_axis(Vector3::new(0.15f64.to_radians(), 0.0, 0.0));
    let pairs: Vec<_> = (0..150)
        .map(|k| {
            let uv0 = Vector2::new(20.0 + (k * 97 % 712) as f64, 20.0 + (k * 61 % 440) as f64);
            let b = cam.lift(&uv0).unwrap();
            (uv0, cam.project(&(r * b)).unwrap())
        })
        .collect();
    let q = |mut v: Vec<f64>, p: f64| {
        v.sort_by(f64::total_cmp);
        v[((v.len() - 1) as f64 * p) as usize]
    };
    let affine = q(affine_residuals(&pairs), 0.95);
    let rotation = q(rotation_residuals(&cam, &pairs), 1.0);
    assert!(affine > 0.1, "affine p95 {affine}");
    assert!(rotation < 1e-6, "rotation max {rotation}");
}

/// Tracks the static EuRoC excerpt with `options`; returns the residuals of the tracks alive
/// since the first image after the affine and after the rotation image motion fitted per
/// image (see [`rotation_residuals`]), sorted, the full-length tracks and the mean features.
fn static_drift(options: TrackerOptions) -> Option<(Vec<f64>, Vec<f64>, usize, f64)> {
    let dir = factorgraph::testing::shared_data("vio/euroc_V1_01_easy_micro/mav0/cam0/data");
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .ok()?
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "png"))
        .collect();
    files.sort();
    let cam = euroc_camera();
    // Every image is published: the drift is measured on all 95 images.
    let options = TrackerOptions {
        publish_rate_hz: 0.0,
        ..options
    };
    let mut tracker = FeatureTracker::new(cam.clone(), options);
    let mut first: std::collections::HashMap<u64, Vector2<f64>> = Default::default();
    let (mut affine, mut rotation) = (Vec::new(), Vec::new());
    let mut total = 0usize;
    for (k, f) in files.iter().enumerate() {
        let img = GrayImage::load(f).unwrap();
        let frame = tracker
            .track(k as f64 * 0.05, &img)
            .expect("rate 0 publishes every image");
        total += frame.observations.len();
        if k == 0 {
            first = frame
                .observations
                .iter()
                .map(|o| (o.feature_id, o.uv))
                .collect();
            continue;
        }
        let pairs: Vec<_> = frame
            .observations
            .iter()
            .filter_map(|o| first.get(&o.feature_id).map(|p0| (*p0, o.uv)))
            .collect();
        if pairs.len() < 10 {
            continue;
        }
        affine.extend(affine_residuals(&pairs));
        rotation.extend(rotation_residuals(&cam, &pairs));
    }
    affine.sort_by(f64::total_cmp);
    rotation.sort_by(f64::total_cmp);
    let survivors = tracker
        .tracks()
        .filter(|t| t.2 as usize == files.len())
        .count();
    Some((
        affine,
        rotation,
        survivors,
        total as f64 / files.len().max(1) as f64,
    ))
}

#[test]
#[cfg_attr(not(shared_data), ignore = "needs ../shared/data")]
fn static_euroc_tracks_do_not_drift() {
    // The "static" excerpt still rotates by ~0.15° (≈ 1.2 px) over its 4.7 s (ground truth),
    // so drift is measured after removing the image motion of a rotating camera fitted per
    // image to the tracks alive since the first image (the affine fit of earlier sessions is
    // printed too; it is floored by the lens distortion).
    let q = |v: &[f64], p: f64| v[((v.len() - 1) as f64 * p) as usize];
    for (name, options) in [
        ("default (template)", TrackerOptions::default()),
        (
            "KLT only",
            TrackerOptions {
                template: None,
                ..TrackerOptions::default()
            },
        ),
    ] {
        let Some((affine, rotation, survivors, features)) = static_drift(options) else {
            eprintln!("skipping: ../shared/data/vio/euroc_V1_01_easy_micro is absent");
            return;
        };
        eprintln!(
            "{name}: {features:.1} features/frame, {survivors} full-length tracks; drift after \
             the rotation: median {:.4} px, p95 {:.4} px, max {:.4} px; after the affine: \
             median {:.4} px, p95 {:.4} px",
            q(&rotation, 0.5),
            q(&rotation, 0.95),
            q(&rotation, 1.0),
            q(&affine, 0.5),
            q(&affine, 0.95),
        );
        assert!(survivors >= 60, "{name}: {survivors}");
        assert!(
            q(&rotation, 0.5) <= 0.1,
            "{name}: median drift {}",
            q(&rotation, 0.5)
        );
    }
}
