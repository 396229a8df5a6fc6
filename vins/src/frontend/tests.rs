#![allow(clippy::unwrap_used, clippy::expect_used)]

use super::*;
use crate::camera::{Camera, PinholeRadtan};
use crate::image::{warp_affine, GrayImage};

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
    Camera::PinholeRadtan(
        PinholeRadtan::new(
            458.654,
            457.296,
            367.215,
            248.375,
            [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05, 0.0],
            (752, 480),
        )
        .unwrap(),
    )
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

fn standard_warps(w: f64, h: f64) -> Vec<([[f64; 2]; 2], [f64; 2])> {
    let id = [[1.0, 0.0], [0.0, 1.0]];
    let c = [w / 2.0, h / 2.0];
    vec![
        (id, [0.37, -0.61]),
        (id, [3.3, 2.7]),
        (id, [12.4, -7.8]),
        (id, [-25.3, 14.6]),
        rotation_about(c, 2f64.to_radians(), 1.0),
        rotation_about(c, -1f64.to_radians(), 1.02),
        ([[1.01, 0.015], [-0.01, 0.99]], [4.2, -3.1]),
    ]
}

#[test]
fn klt_on_synthetic_warps_of_a_texture() {
    let img = blob_texture(320, 240, 3);
    for (k, (median, tracked)) in warp_errors(&img, &standard_warps(320.0, 240.0))
        .into_iter()
        .enumerate()
    {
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
    for (k, (median, tracked)) in warp_errors(&img, &standard_warps(752.0, 480.0))
        .into_iter()
        .enumerate()
    {
        eprintln!("warp {k}: median {median:.4} px, tracked {tracked:.3}");
        assert!(median <= 0.05, "warp {k}: median {median}");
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
            ..TrackerOptions::default()
        },
    );
    let f0 = tracker.track(0.0, &img);
    assert!(f0.observations.len() >= 50, "{}", f0.observations.len());
    assert!(f0
        .observations
        .iter()
        .all(|o| o.velocity == nalgebra::Vector2::zeros()));
    let shifted = warp_affine(&img, [[1.0, 0.0], [0.0, 1.0]], [2.0, 1.0]).unwrap();
    let f1 = tracker.track(0.05, &shifted);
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
    for (p, o) in &common {
        assert!((o.uv - p.uv - nalgebra::Vector2::new(2.0, 1.0)).norm() < 0.1);
        // Velocity of the normalised point: 2 px/0.05 s at f = 230.
        assert!((o.velocity.x - 2.0 / 230.0 / 0.05).abs() < 0.02);
    }
    assert!(f1
        .observations
        .windows(2)
        .all(|w| w[0].feature_id < w[1].feature_id));
    assert!(tracker.debug_image().is_some());
}

#[test]
#[cfg_attr(not(shared_data), ignore = "needs ../shared/data")]
fn static_euroc_tracks_do_not_drift() {
    let dir = factorgraph::testing::shared_data("vio/euroc_V1_01_easy_micro/mav0/cam0/data");
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "png"))
        .collect();
    files.sort();
    let mut tracker = FeatureTracker::new(euroc_camera(), TrackerOptions::default());
    let mut first: std::collections::HashMap<u64, nalgebra::Vector2<f64>> = Default::default();
    let mut max_drift = 0.0f64;
    let mut last_len = 0;
    for (k, f) in files.iter().enumerate() {
        let img = GrayImage::load(f).unwrap();
        let frame = tracker.track(k as f64 * 0.05, &img);
        for o in &frame.observations {
            let p0 = first.entry(o.feature_id).or_insert(o.uv);
            max_drift = max_drift.max((o.uv - *p0).norm());
        }
        last_len = frame.observations.len();
    }
    let survivors = tracker
        .tracks()
        .filter(|t| t.2 as usize == files.len())
        .count();
    eprintln!(
        "{} frames, {survivors} full-length tracks, {last_len} features, max drift {max_drift:.4} px",
        files.len()
    );
    assert!(survivors >= 100, "{survivors}");
    assert!(max_drift <= 0.1, "drift {max_drift}");
}
