#![allow(clippy::unwrap_used, clippy::expect_used)]

use super::*;
use crate::camera::{Camera, PinholeRadtan};
use crate::frontend::{FeatureTracker, TrackerOptions};
use nalgebra::UnitQuaternion;

fn textures() -> Vec<GrayImage> {
    (0..3)
        .map(|k| crate::frontend::tests::blob_texture(256, 192, 10 + k))
        .collect()
}

fn small_camera() -> Camera {
    Camera::PinholeRadtan(
        PinholeRadtan::new(
            200.0,
            200.0,
            160.0,
            120.0,
            [-0.1, 0.01, 0.0, 0.0, 0.0],
            (320, 240),
        )
        .unwrap(),
    )
}

/// A camera looking along +x (camera z = world x, camera x = −world y, camera y = −world z).
fn pose(p: Vector3<f64>, yaw: f64) -> Se3 {
    let r_wc = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw)
        * UnitQuaternion::from_matrix(&nalgebra::Matrix3::new(
            0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0,
        ));
    Se3::new(r_wc, p)
}

#[test]
fn raycast_hits_room_and_boxes_exactly() {
    let mut scene = Scene::room_around(&[Vector3::zeros()], &textures(), 3.0, 0, 1);
    scene.boxes.push(SceneBox {
        min: [1.0, -0.5, -3.0],
        max: [1.5, 0.5, 0.2],
        texture: 0,
    });
    let h = scene
        .raycast(&Vector3::zeros(), &Vector3::new(1.0, 0.0, 0.0))
        .unwrap();
    assert!((h.t - 1.0).abs() < 1e-12);
    assert_eq!(h.surface, 6);
    let h = scene
        .raycast(&Vector3::zeros(), &Vector3::new(0.0, 1.0, 0.0))
        .unwrap();
    assert!((h.point.y - 3.0).abs() < 1e-12);
    assert_eq!(h.surface, 3);
    // Exact projections round-trip, and an occluded point is rejected.
    let cam = small_camera();
    let t0 = pose(Vector3::new(-1.0, 0.3, 0.0), 0.1);
    let t1 = pose(Vector3::new(-0.9, 0.35, 0.02), 0.12);
    let uv = Vector2::new(100.3, 140.7);
    let back = exact_track(&scene, &cam, &t0, &uv, &t0).unwrap();
    assert!((back - uv).norm() < 1e-6);
    assert!(exact_track(&scene, &cam, &t0, &uv, &t1).is_some());
    let behind_box = Vector3::new(2.9, 0.0, 0.0);
    assert!(exact_projection(&scene, &cam, &behind_box, &pose(Vector3::zeros(), 0.0)).is_none());
}

#[test]
fn rendered_sequence_tracks_match_exact_projections() {
    let traj: Vec<Se3> = (0..12)
        .map(|k| {
            let s = k as f64 * 0.05;
            pose(Vector3::new(0.4 * s, 0.3 * s, 0.1 * s), 0.2 * s)
        })
        .collect();
    let positions: Vec<_> = traj.iter().map(|p| p.translation).collect();
    let scene = Scene::room_around(&positions, &textures(), 2.5, 3, 7);
    let cam = small_camera();
    let rays = RayTable::new(&cam);
    let start = std::time::Instant::now();
    let images: Vec<GrayImage> = traj
        .iter()
        .map(|p| {
            render_image(
                &scene,
                &rays,
                std::slice::from_ref(p),
                &RenderOptions::default(),
            )
        })
        .collect();
    let ms = start.elapsed().as_secs_f64() * 1e3 / images.len() as f64;
    let mut tracker = FeatureTracker::new(
        cam.clone(),
        TrackerOptions {
            max_features: 120,
            min_distance: 15.0,
            // Every image published: the error is measured on every image.
            publish_rate_hz: 0.0,
            ..TrackerOptions::default()
        },
    );
    let mut first: std::collections::HashMap<u64, (usize, Vector2<f64>)> = Default::default();
    let mut errors = Vec::new();
    for (k, img) in images.iter().enumerate() {
        let f = tracker.track(k as f64 * 0.05, img).unwrap();
        for o in &f.observations {
            let (k0, uv0) = *first.entry(o.feature_id).or_insert((k, o.uv));
            if k0 == k {
                continue;
            }
            if let Some(truth) = exact_track(&scene, &cam, &traj[k0], &uv0, &traj[k]) {
                errors.push((o.uv - truth).norm());
            }
        }
    }
    errors.sort_by(f64::total_cmp);
    let median = errors[errors.len() / 2];
    let p90 = errors[errors.len() * 9 / 10];
    eprintln!(
        "rendered 320x240: {ms:.1} ms/frame (test profile); {} track points, median {median:.3} px, p90 {p90:.3} px",
        errors.len()
    );
    assert!(errors.len() > 300);
    assert!(median <= 0.2, "median {median}");
}

/// The renderer's own consistency: the same view rendered at sub-pixel-shifted poses
/// (rotations of 0.1–0.6 px and a small translation) is tracked by plain two-frame KLT to
/// within a few hundredths of a pixel of the exact projections, so the texture sampling
/// (bilinear, trilinear mip blending) adds no bias of its own at that scale.
#[test]
fn subpixel_shifted_renders_agree_with_exact_projections() {
    use crate::frontend::{good_features_to_track, klt_pyramid, track_klt, CornerOptions};
    use crate::frontend::{KltOptions, KltWorkspace};
    let p0 = pose(Vector3::new(-0.2, 0.1, 0.0), 0.15);
    let scene = Scene::room_around(&[p0.translation], &textures(), 2.5, 3, 7);
    let cam = small_camera();
    let rays = RayTable::new(&cam);
    let img0 = render_image(&scene, &rays, &[p0], &RenderOptions::default());
    let corners = good_features_to_track(
        &img0,
        &CornerOptions {
            max_corners: 120,
            min_distance: 12.0,
            ..CornerOptions::default()
        },
        None,
    );
    let pts: Vec<[f32; 2]> = corners.iter().map(|c| [c.x, c.y]).collect();
    let opts = KltOptions::default();
    let pyr0 = klt_pyramid(&img0, &opts);
    let mut ws = KltWorkspace::default();
    let mut all = Vec::new();
    for (k, &(ax, ay)) in [(0.1, 0.0), (0.0, 0.25), (0.4, -0.3), (-0.6, 0.2)]
        .iter()
        .enumerate()
    {
        // A rotation of `a` pixels about the camera axes (f = 200 px) and 1 cm of translation.
        let d = UnitQuaternion::from_scaled_axis(Vector3::new(ay / 200.0, -ax / 200.0, 0.0));
        let p1 = Se3::new(
            p0.rotation * d,
            p0.translation + Vector3::new(0.004, -0.003, 0.002) * k as f64,
        );
        let img1 = render_image(&scene, &rays, &[p1], &RenderOptions::default());
        let pyr1 = klt_pyramid(&img1, &opts);
        let res = track_klt(&pyr0, &pyr1, &pts, None, &opts, &mut ws);
        for (p, r) in pts.iter().zip(&res) {
            let uv = Vector2::new(p[0] as f64, p[1] as f64);
            let Some(truth) = exact_track(&scene, &cam, &p0, &uv, &p1) else {
                continue;
            };
            if r.status && truth.x > 12.0 && truth.y > 12.0 && truth.x < 308.0 && truth.y < 228.0 {
                all.push((Vector2::new(r.point[0] as f64, r.point[1] as f64) - truth).norm());
            }
        }
    }
    all.sort_by(f64::total_cmp);
    let median = all[all.len() / 2];
    let p90 = all[all.len() * 9 / 10];
    eprintln!(
        "sub-pixel re-renders: {} points, median {median:.4} px, p90 {p90:.4} px",
        all.len()
    );
    assert!(all.len() > 200);
    assert!(median < 0.05, "median {median}");
}

#[test]
fn lane_sampling_equals_the_scalar_trilinear_sample() {
    use rand::{Rng, SeedableRng};
    let texs: Vec<Texture> = textures().iter().map(Texture::from_gray).collect();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    for round in 0..200 {
        let mut refs = [&texs[0]; LANES];
        let mut active = [false; LANES];
        let (mut u, mut v, mut lod) = ([0f32; LANES], [0f32; LANES], [0f32; LANES]);
        for i in 0..LANES {
            refs[i] = &texs[rng.random_range(0..texs.len())];
            active[i] = rng.random_bool(0.9);
            // Coordinates over several mirrored periods, on both sides of zero, with some
            // exactly on texel centres and period edges.
            u[i] = rng.random_range(-1500.0..1500.0);
            v[i] = rng.random_range(-1000.0..1000.0);
            if round % 4 == 0 {
                u[i] = u[i].round();
                v[i] = (2 * 192 * (i as i32 - 8)) as f32;
            }
            lod[i] = rng.random_range(-0.5..7.0);
            if round % 3 == 1 {
                // One texture and one level pair in every lane (the renderer's fast path).
                refs[i] = &texs[round % texs.len()];
                lod[i] = (round % 4) as f32 + rng.random_range(0.0..0.99);
            }
        }
        let mut out = [0f32; LANES];
        sample_lanes(&refs, &active, &u, &v, &lod, &mut out);
        for i in 0..LANES {
            let want = if active[i] {
                refs[i].sample(u[i], v[i], lod[i])
            } else {
                0.0
            };
            assert_eq!(out[i].to_bits(), want.to_bits(), "lane {i} round {round}");
        }
    }
}

#[test]
fn polynomial_log2_is_accurate() {
    for k in 0..2000 {
        let x = 1.0 + k as f32 * 0.37;
        assert!(
            (log2_above_one(x) - x.log2()).abs() < 3e-7 * x.log2().max(1.0),
            "{x}"
        );
    }
}
