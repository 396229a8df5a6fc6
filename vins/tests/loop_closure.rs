//! Loop closure on rendered sequences (`vins::render`, textures cut from real EuRoC, TUM and
//! KITTI frames) and BRIEF on real EuRoC frames.
//!
//! * Two laps of the same circle in a textured room: loops at the revisits, none false, the
//!   database ranks the true revisit first, and the pose graph fed with drifted odometry
//!   (ground truth + yaw/position random walk) has ATE ≤ 0.5× that of the odometry.
//! * One pass along a wall (no revisit): no loop.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::sync::Arc;

use factorgraph::lie::Se3;
use factorgraph::testing::shared_data;
use nalgebra::{Matrix3, UnitQuaternion, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use vins::camera::{Camera, CameraModel, PinholeRadtan};
use vins::estimator::{Estimator, EstimatorConfig, RelocalizationOptions, TruthInitializer};
use vins::frontend::{good_features_to_track, CornerOptions, FeatureTracker, TrackerOptions};
use vins::image::{warp_affine, GrayImage};
use vins::loop_closure::{
    fast9, BriefExtractor, BriefPattern, Drift, FastOptions, GlobalEstimator, KeyframeInput,
    LoopDetector, LoopDetectorOptions, LoopMap, PoseGraphOptions, TrackedCorner, Vocabulary,
    VocabularyOptions,
};
use vins::render::{
    render_image, render_image_into, synthesize_sequence, PoseSpline, RayTable, RenderOptions,
    RenderWorkspace, Scene, SynthesisOptions,
};

fn crop(img: &GrayImage, x0: usize, w: usize) -> GrayImage {
    let w = w.min(img.width() - x0);
    let data = (0..img.height())
        .flat_map(|y| img.row(y)[x0..x0 + w].to_vec())
        .collect();
    GrayImage::from_raw(w, img.height(), data).unwrap()
}

/// Texture images: crops of real frames (different places, so no wall repeats another).
fn real_images() -> Vec<GrayImage> {
    let euroc = shared_data("vio/euroc_V1_01_easy_micro/mav0/cam0/data");
    let mut euroc_files: Vec<_> = std::fs::read_dir(&euroc)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    euroc_files.sort();
    let e = GrayImage::load(&euroc_files[0]).unwrap();
    let tum = shared_data("vio/tum_rgbd_fr1_desk_excerpt/rgb");
    let mut tum_files: Vec<_> = std::fs::read_dir(&tum)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    tum_files.sort();
    let kitti = shared_data("vio/kitti_odometry_00_excerpt/sequences/00/image_0");
    let kitti_dir = if kitti.is_dir() {
        kitti
    } else {
        shared_data("vio/kitti_odometry_00_excerpt/sequences/00")
    };
    let mut kitti_files: Vec<_> = std::fs::read_dir(&kitti_dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "png"))
        .collect();
    kitti_files.sort();
    let k0 = GrayImage::load(&kitti_files[0]).unwrap();
    let k4 = GrayImage::load(&kitti_files[kitti_files.len() - 1]).unwrap();
    let t0 = GrayImage::load(&tum_files[0]).unwrap();
    let t8 = GrayImage::load(&tum_files[tum_files.len() - 1]).unwrap();
    vec![
        crop(&e, 0, 376),
        crop(&e, 376, 376),
        crop(&k0, 0, 620),
        crop(&k0, 620, 620),
        crop(&t0, 0, 640),
        crop(&k4, 300, 600),
        crop(&t8, 0, 640),
    ]
}

fn camera() -> Camera {
    Camera::PinholeRadtan(
        PinholeRadtan::new(
            380.0,
            380.0,
            320.0,
            240.0,
            [-0.05, 0.01, 0.0, 0.0, 0.0],
            (640, 480),
        )
        .unwrap(),
    )
}

/// Camera to body: the camera looks along body x (camera z = body x, x = −y, y = −z).
fn t_bc() -> Se3 {
    Se3::from_matrix_parts(
        Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0),
        Vector3::new(0.05, -0.02, 0.01),
    )
}

/// Keyframes per lap.
const PER_LAP: usize = 24;

/// Body poses on a circle of radius `r` facing outwards, one every 15°, `laps` laps; the
/// second lap is 0.12 m further out, 5 cm higher and turned by 3°.
fn laps(laps: usize) -> Vec<Se3> {
    let mut out = Vec::new();
    for lap in 0..laps {
        for k in 0..PER_LAP {
            let a = (k as f64 * 360.0 / PER_LAP as f64).to_radians();
            let r = 1.0 + 0.12 * lap as f64;
            let p = Vector3::new(r * a.cos(), r * a.sin(), 1.0 + 0.05 * lap as f64);
            let q = UnitQuaternion::from_euler_angles(
                0.02 * (3.0 * a).sin(),
                0.03 * a.cos(),
                a + (3.0 * lap as f64).to_radians(),
            );
            out.push(Se3::new(q, p));
        }
    }
    out
}

/// Odometry with drift: true increments, a yaw random walk with bias and a position random
/// walk. Roll and pitch stay true (VIO observes them).
fn drifted(truth: &[Se3], seed: u64) -> Vec<Se3> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = vec![truth[0]];
    for k in 1..truth.len() {
        let d = truth[k - 1].inverse().compose(&truth[k]);
        let prev = out[k - 1];
        let dyaw = (0.3 + 0.4 * (rng.random::<f64>() - 0.5)).to_radians();
        let dp = Vector3::new(
            rng.random::<f64>() - 0.5,
            rng.random::<f64>() - 0.5,
            rng.random::<f64>() - 0.5,
        ) * 0.03;
        let q = UnitQuaternion::from_euler_angles(0.0, 0.0, dyaw) * prev.rotation * d.rotation;
        out.push(Se3::new(
            q,
            prev.translation + prev.rotation * d.translation + dp,
        ));
    }
    out
}

fn vocabulary(extractor: &BriefExtractor, images: &[GrayImage]) -> Vocabulary {
    let descs: Vec<_> = images
        .iter()
        .map(|img| {
            let kps: Vec<[f32; 2]> = fast9(img, &FastOptions::default())
                .iter()
                .map(|k| [k.x as f32, k.y as f32])
                .collect();
            extractor.compute(img, &kps)
        })
        .collect();
    let voc = Vocabulary::train(
        &descs,
        &VocabularyOptions {
            branching: 8,
            depth: 4,
            ..Default::default()
        },
    )
    .unwrap();
    // The file form round-trips.
    Vocabulary::from_bytes(&voc.to_bytes().unwrap()).unwrap()
}

struct Run {
    truth: Vec<Se3>,
    odometry: Vec<Se3>,
    loops: Vec<(usize, usize, Se3)>,
    corrected: Vec<Se3>,
    ranks_first: (usize, usize),
}

/// Renders the keyframes, runs the detector on drifted odometry.
fn run(truth: Vec<Se3>, revisit_offset: Option<usize>, texel_size: f64) -> Run {
    let images = real_images();
    let positions: Vec<_> = truth.iter().map(|t| t.translation).collect();
    let mut scene = Scene::room_around(&positions, &images, 2.2, 5, 11);
    scene.texel_size = texel_size;
    let cam = camera();
    let rays = RayTable::new(&cam);
    let extractor = BriefExtractor::new(BriefPattern::generated(0));
    let voc = Arc::new(vocabulary(&extractor, &images));
    let options = LoopDetectorOptions {
        pose_graph: PoseGraphOptions {
            max_iterations: 10,
            ..Default::default()
        },
        ..Default::default()
    };
    let mut det = LoopDetector::new(cam.clone(), t_bc(), voc, extractor, options);
    let odometry = drifted(&truth, 7);
    let start = std::time::Instant::now();
    let mut loops = Vec::new();
    for (k, (t_true, t_odo)) in truth.iter().zip(&odometry).enumerate() {
        let t_wc = t_true.compose(&t_bc());
        let img = render_image(
            &scene,
            &rays,
            std::slice::from_ref(&t_wc),
            &RenderOptions {
                noise_sigma: 1.0,
                seed: k as u64,
                ..Default::default()
            },
        );
        // Front-end corners with their 3-D points (exact: the scene point behind the pixel),
        // given in the drifted odometry frame as an estimator would.
        let t_wc_odo = t_odo.compose(&t_bc());
        let corners: Vec<TrackedCorner> =
            good_features_to_track(&img, &CornerOptions::default(), None)
                .iter()
                .map(|c| {
                    let uv = Vector2::new(c.x as f64, c.y as f64);
                    let p_w = cam
                        .lift(&uv)
                        .ok()
                        .and_then(|b| scene.raycast(&t_wc.translation, &(t_wc.rotation * b)))
                        .map(|h| {
                            t_wc_odo
                                .transform_point(&t_wc.inverse_transform_point(&h.point))
                                .into()
                        });
                    TrackedCorner {
                        uv: [c.x, c.y],
                        p_w,
                    }
                })
                .collect();
        let report = det
            .add_keyframe(&KeyframeInput {
                time: k as f64 * 0.5,
                image: &img,
                corners: &corners,
                p_wb: t_odo.translation,
                q_wb: t_odo.rotation,
                segment: 0,
            })
            .unwrap();
        if let Some(e) = report.loop_edge {
            loops.push((e.i, e.j, e.t_ij));
        } else if report.candidate.is_some() {
            eprintln!(
                "keyframe {k}: candidate {:?} rejected: {:?}",
                report.candidate.map(|c| c.image),
                report.rejection
            );
        }
    }
    eprintln!(
        "MEASURE {} keyframes rendered + processed in {:.2} s",
        truth.len(),
        start.elapsed().as_secs_f64()
    );
    // The database ranks the true revisit first (±1 keyframe: neighbours overlap by 80 %).
    let mut ranks_first = (0, 0);
    if let Some(off) = revisit_offset {
        let db = det.database();
        let below = |j: usize| j - db.options().exclude_recent;
        for j in off..truth.len() {
            let r = db.query(db.bow(j).unwrap(), 3, below(j));
            ranks_first.1 += 1;
            if r.first().is_some_and(|r| r.image.abs_diff(j - off) <= 1) {
                ranks_first.0 += 1;
            }
        }
    }
    let u = det.pose_graph().flush().unwrap();
    assert!(u.error.is_none(), "{:?}", u.error);
    let corrected = u
        .poses
        .iter()
        .map(|(p, q)| {
            Se3::new(
                UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[3], q[0], q[1], q[2])),
                Vector3::from(*p),
            )
        })
        .collect();
    Run {
        truth,
        odometry,
        loops,
        corrected,
        ranks_first,
    }
}

/// The true relative pose `T_ij = T_i⁻¹ T_j` of a loop between the true poses `T_i`, `T_j`,
/// and the error of the measured `t_ij` against it: (translation (m), rotation (deg)).
fn loop_error(truth_i: &Se3, truth_j: &Se3, t_ij: &Se3) -> (Se3, (f64, f64)) {
    let truth = truth_i.inverse().compose(truth_j);
    let e = truth.inverse().compose(t_ij);
    (
        truth,
        (e.translation.norm(), e.rotation.angle().to_degrees()),
    )
}

/// Position RMSE (m); both trajectories start at the true first pose (no alignment).
fn ate(est: &[Se3], truth: &[Se3]) -> f64 {
    let s: f64 = est
        .iter()
        .zip(truth)
        .map(|(a, b)| (a.translation - b.translation).norm_squared())
        .sum();
    (s / truth.len() as f64).sqrt()
}

#[test]
#[cfg_attr(not(shared_data), ignore = "needs ../shared/data")]
fn two_laps_close_loops_without_false_ones_and_halve_the_ate() {
    let r = run(laps(2), Some(PER_LAP), 0.005);
    let mut false_loops = Vec::new();
    let mut worst = (0.0f64, 0.0f64);
    let mut lap2 = std::collections::BTreeSet::new();
    for &(i, j, t_ij) in &r.loops {
        let (truth, (et, er)) = loop_error(&r.truth[i], &r.truth[j], &t_ij);
        worst = (worst.0.max(et), worst.1.max(er));
        // A loop is true when its measured relative pose is right and the two keyframes see
        // the same place (headings within 60°, the field of view is 81°; the end of the
        // first lap legitimately closes on its start).
        let (_, _, dyaw) = factorgraph::lie::rpy_from_quaternion(&truth.rotation);
        if dyaw.abs().to_degrees() > 60.0 || et > 0.1 || er > 2.0 {
            false_loops.push((i, j, et, er));
        } else if j >= PER_LAP && i.abs_diff(j - PER_LAP) <= 1 {
            lap2.insert(j);
        }
    }
    let revisits = PER_LAP;
    let e_odo = ate(&r.odometry, &r.truth);
    let e_loop = ate(&r.corrected, &r.truth);
    eprintln!(
        "MEASURE loops {} (lap-2 keyframes with a loop {}/{revisits}), false {}, worst loop error {:.3} m / {:.2} deg; \
         database ranks the true revisit first {}/{}; ATE odometry {e_odo:.3} m, with loop closure {e_loop:.3} m ({:.2}x)",
        r.loops.len(),
        lap2.len(),
        false_loops.len(),
        worst.0,
        worst.1,
        r.ranks_first.0,
        r.ranks_first.1,
        e_loop / e_odo
    );
    assert!(false_loops.is_empty(), "false loops {false_loops:?}");
    // Every revisit keyframe past the temporal-consistency warm-up (2 queries) gets a loop.
    assert!(lap2.len() >= revisits - 3, "{} of {revisits}", lap2.len());
    assert!(
        r.ranks_first.0 >= r.ranks_first.1 * 9 / 10,
        "{:?}",
        r.ranks_first
    );
    assert!(e_loop <= 0.5 * e_odo, "ATE {e_loop} vs odometry {e_odo}");
}

#[test]
#[cfg_attr(not(shared_data), ignore = "needs ../shared/data")]
fn a_pass_without_revisit_closes_no_loop() {
    // 10.5 m along a long room, looking sideways at one wall (views 3.5 m wide; a keyframe
    // every 0.3 m, so the 20 keyframes the database skips span 6 m): no place twice, only
    // the same textures repeating along the wall.
    let truth: Vec<Se3> = (0..36)
        .map(|k| {
            let s = k as f64 * 0.3;
            Se3::new(
                UnitQuaternion::from_euler_angles(
                    0.0,
                    0.02 * s.sin(),
                    std::f64::consts::FRAC_PI_2 + 0.02 * s.cos(),
                ),
                Vector3::new(-5.0 + s, 0.0, 1.0),
            )
        })
        .collect();
    // Texels of 1 cm: the wall texture (621 px, mirrored repeat) comes back unchanged only
    // every 12.4 m, beyond the path. With 5 mm texels it repeats every 6.2 m, an exact copy
    // of the wall that the detector (rightly, by appearance and geometry) took for a loop.
    let r = run(truth, None, 0.01);
    eprintln!("MEASURE no-revisit sequence: {} loops", r.loops.len());
    assert!(r.loops.is_empty(), "{:?}", r.loops);
}

/// BRIEF is stable under small warps: ≥ 90 % of nearest-neighbour matches correct on real
/// EuRoC frames rotated by up to 3°, scaled by up to 3 % and shifted.
#[test]
#[cfg_attr(not(shared_data), ignore = "needs ../shared/data")]
fn brief_matches_survive_small_warps_of_real_frames() {
    let dir = shared_data("vio/euroc_V1_01_easy_micro/mav0/cam0/data");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    files.sort();
    let ex = BriefExtractor::default();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let (mut correct, mut total) = (0usize, 0usize);
    for f in files.iter().step_by(30) {
        let img = GrayImage::load(f).unwrap();
        let angle: f64 = rng.random_range(-3.0f64..3.0).to_radians();
        let s = rng.random_range(0.97..1.03);
        let a = [
            [s * angle.cos(), -s * angle.sin()],
            [s * angle.sin(), s * angle.cos()],
        ];
        let t = [rng.random_range(-8.0..8.0), rng.random_range(-8.0..8.0)];
        let warped = warp_affine(&img, a, t).unwrap();
        let mut corners = fast9(&img, &FastOptions::default());
        corners.sort_by_key(|k| std::cmp::Reverse(k.score));
        let (w, h) = (img.width() as f64, img.height() as f64);
        let pts: Vec<([f32; 2], [f32; 2])> = corners
            .iter()
            .map(|k| {
                let (x, y) = (k.x as f64, k.y as f64);
                let wx = a[0][0] * x + a[0][1] * y + t[0];
                let wy = a[1][0] * x + a[1][1] * y + t[1];
                ([x as f32, y as f32], [wx as f32, wy as f32])
            })
            .filter(|(p, q)| {
                let inside = |v: &[f32; 2]| {
                    v[0] as f64 > 40.0
                        && (v[0] as f64) < w - 40.0
                        && v[1] as f64 > 40.0
                        && (v[1] as f64) < h - 40.0
                };
                inside(p) && inside(q)
            })
            .take(300)
            .collect();
        let da = ex.compute(&img, &pts.iter().map(|p| p.0).collect::<Vec<_>>());
        let db = ex.compute(&warped, &pts.iter().map(|p| p.1).collect::<Vec<_>>());
        for (i, d) in da.iter().enumerate() {
            let nn = (0..db.len()).min_by_key(|&j| d.distance(&db[j])).unwrap();
            // Correct: the nearest neighbour is the warped point itself (or a corner within
            // 2 px of it).
            let (p, q) = (pts[i].1, pts[nn].1);
            if ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt() <= 2.0 {
                correct += 1;
            }
            total += 1;
        }
    }
    let rate = correct as f64 / total as f64;
    eprintln!("MEASURE BRIEF nearest-neighbour matches correct under small warps: {correct}/{total} = {:.1} %", 100.0 * rate);
    assert!(total > 500);
    assert!(rate >= 0.9, "{rate}");
}

// ---------------------------------------------------------------------------------------------
// Live: rendered images → front end → estimator → marginalised keyframes → global estimator.
// ---------------------------------------------------------------------------------------------

/// Camera rate of the live runs (Hz).
const LIVE_RATE: f64 = 10.0;
/// Seconds per lap of the live circle.
const LIVE_PERIOD: f64 = 8.0;

/// Body poses on a circle of radius 1 m around `(0, 0, 1.2)` with the camera (extrinsic
/// `t_bc`) looking radially outward, one lap every `LIVE_PERIOD` s from angle `phase`, with
/// small roll / pitch / height oscillations; knots every 20 ms. The speed along the circle
/// varies (0.4–1.6× the mean): at constant speed the centripetal acceleration is constant in
/// the body frame, where it cannot be told from an accelerometer bias (a scale error of ~10 %
/// over a lap).
fn live_circle(t_bc: &Se3, duration: f64, phase: f64) -> PoseSpline {
    let ts: Vec<f64> = (0..=(duration * 50.0).ceil() as usize + 10)
        .map(|k| k as f64 * 0.02)
        .collect();
    let poses: Vec<Se3> = ts
        .iter()
        .map(|&t| {
            let w = std::f64::consts::TAU / LIVE_PERIOD;
            let a = phase + w * t + 0.3 * (2.0 * w * t).sin();
            let radial = Vector3::new(a.cos(), a.sin(), 0.0);
            let down = -Vector3::z();
            let r_wc = nalgebra::Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[
                down.cross(&radial),
                down,
                radial,
            ]));
            let wobble = UnitQuaternion::from_euler_angles(
                0.05 * (2.0 * a).sin(),
                0.04 * (3.0 * a).cos(),
                0.0,
            );
            let q_wc = wobble * UnitQuaternion::from_rotation_matrix(&r_wc);
            let q_wb = q_wc * t_bc.rotation.inverse();
            let p_wc = Vector3::new(a.cos(), a.sin(), 1.2 + 0.15 * (3.0 * w * t).sin());
            Se3::new(q_wb, p_wc - q_wb * t_bc.translation)
        })
        .collect();
    PoseSpline::new(&ts, &poses).unwrap()
}

struct Live {
    /// `(t, truth, VIO, corrected)` of the run's keyframes (final pose graph).
    keyframes: Vec<(f64, Se3, Se3, Se3)>,
    /// Loop edges of the run: `(i, j, T_ij, relocalisation)` with run keyframe indices (`i`
    /// of a relocalisation is a map keyframe).
    loops: Vec<(usize, usize, Se3, bool)>,
    /// First relocalisation: (data time (s) when it was made, keyframe time (s), map
    /// keyframe, position error (m) of the corrected keyframe right after it).
    first_relocalization: Option<(f64, f64, usize, f64)>,
    /// With the relocalisation in the window: the first window solve with a request to the
    /// map: (data time (s), position error (m) of the query keyframe corrected with the
    /// window's drift, of the newest frame corrected with it).
    first_window_relocalization: Option<(f64, f64, f64)>,
    /// Window solves that used a relocalisation request.
    window_relocalizations: usize,
    /// Position RMSE (m) of the live output corrected with the window's newest drift, over the
    /// frames from the first window relocalisation on.
    live_corrected_rmse: Option<f64>,
    /// Position RMSE (m) of the live output corrected with the newest pose-graph update polled
    /// (`GlobalEstimator::correct`), over the frames from the first relocalisation on.
    live_pose_graph_rmse: Option<f64>,
    global: GlobalEstimator,
    frames: usize,
    wall_s: f64,
}

/// Renders `duration` s along `spline`, tracks, estimates (initialised from the truth moved
/// by `vio_frame`: the run's unknown VIO world frame) and feeds the marginalised keyframes
/// with their images to a global estimator (with `map` loaded); with `tight`, every verified
/// loop also goes back to the estimator's window (tightly coupled relocalisation).
fn live_run(
    scene: &Scene,
    spline: &PoseSpline,
    duration: f64,
    vio_frame: Se3,
    voc: &Arc<Vocabulary>,
    map: Option<&LoopMap>,
    tight: bool,
) -> Live {
    let started = std::time::Instant::now();
    let (camera, calib) = vins::render::euroc_cam0().unwrap();
    let t_bc = calib.t_bc;
    let start = spline.start();
    let seq = synthesize_sequence(
        |t| spline.at(t),
        &SynthesisOptions {
            start,
            duration,
            camera_rate: LIVE_RATE,
            ..Default::default()
        },
        Some(calib),
    );
    let gt = seq.ground_truth.clone();
    let truth = move |t: f64| {
        let i = gt.partition_point(|g| g.t < t - 1e-6);
        gt.get(i).filter(|g| (g.t - t).abs() < 1e-6).map(|g| {
            let mut s = g.state;
            s.t_wb = vio_frame * s.t_wb;
            s.v_wb = vio_frame.rotation * s.v_wb;
            s
        })
    };
    let config = EstimatorConfig {
        t_bc,
        ..EstimatorConfig::default()
    };
    let mut estimator =
        Estimator::with_initializer(config, Box::new(TruthInitializer(truth))).unwrap();
    estimator.set_keyframe_output(true);
    estimator.set_relocalization(RelocalizationOptions {
        enabled: tight,
        ..Default::default()
    });
    let mut tracker = FeatureTracker::new(
        camera.clone(),
        TrackerOptions {
            publish_rate_hz: 0.0,
            ..TrackerOptions::default()
        },
    );
    let mut detector = LoopDetector::new(
        camera.clone(),
        t_bc,
        voc.clone(),
        BriefExtractor::new(BriefPattern::generated(0)),
        LoopDetectorOptions {
            max_fast_corners: 500,
            ..Default::default()
        },
    );
    if let Some(m) = map {
        detector.load_map(m).unwrap();
    }
    let map_len = detector.map_len();
    let mut global = GlobalEstimator::new(detector);
    let rays = RayTable::new(&camera);
    let (mut workspace, mut image) = (RenderWorkspace::default(), GrayImage::default());
    let mut images: std::collections::BTreeMap<i64, GrayImage> = Default::default();
    let key = |t: f64| (t * 1e6).round() as i64;
    let mut imu = seq.imu.iter();
    let mut loops = Vec::new();
    let mut first_relocalization = None;
    let mut first_window_relocalization = None;
    let mut window_relocalizations = 0;
    let mut live_drift: Option<Drift> = None;
    let (mut live_sq, mut live_n) = (0.0, 0usize);
    let (mut graph_sq, mut graph_n) = (0.0, 0usize);
    let mut latest_update = None;
    let mut keyframe_poses: Vec<(f64, Se3)> = Vec::new();
    for (k, &t) in seq.frame_times.iter().enumerate() {
        let t_wc = spline.pose(start + t).compose(&t_bc);
        render_image_into(
            scene,
            &rays,
            std::slice::from_ref(&t_wc),
            &RenderOptions {
                noise_sigma: 1.0,
                seed: k as u64,
                ..Default::default()
            },
            &mut workspace,
            &mut image,
        );
        let frame = tracker
            .track(t, &image)
            .expect("rate 0 publishes every image");
        for s in imu.by_ref() {
            let _ = estimator.push_imu(*s);
            if s.time.as_seconds() >= t {
                break;
            }
        }
        let out = estimator.push_frame(&frame);
        let _ = estimator.drain_events();
        let truth_now = spline.pose(start + t).translation;
        for r in estimator.drain_relocalizations() {
            window_relocalizations += 1;
            if r.to_map {
                live_drift = Some(r.drift);
            }
            if !r.to_map || first_window_relocalization.is_some() {
                continue;
            }
            let Some(x) = out.state.filter(|_| (r.t - t).abs() < 1e-9) else {
                continue;
            };
            let (p_live, _) = r.drift.apply(&x.t_wb.translation, &x.t_wb.rotation);
            let query_err = keyframe_poses
                .iter()
                .find(|k| (k.0 - r.query_t).abs() < 1e-9)
                .map_or(f64::NAN, |k| {
                    let (p, _) = r.drift.apply(&k.1.translation, &k.1.rotation);
                    (p - spline.pose(start + k.0).translation).norm()
                });
            first_window_relocalization = Some((t, query_err, (p_live - truth_now).norm()));
        }
        if let (Some(d), Some(x)) = (live_drift, out.state) {
            let (p, _) = d.apply(&x.t_wb.translation, &x.t_wb.rotation);
            live_sq += (p - truth_now).norm_squared();
            live_n += 1;
        }
        if let Some(u) = global.poll() {
            latest_update = Some(u);
        }
        // The drift of the newest keyframe the update covers (`GlobalEstimator::correct` takes
        // the newest keyframe before `t`, which the last update may not cover yet).
        let covered =
            latest_update
                .as_ref()
                .map_or(0, |u: &vins::loop_closure::PoseGraphUpdate| {
                    u.poses
                        .len()
                        .saturating_sub(map_len)
                        .min(keyframe_poses.len())
                });
        if let (Some(u), Some(x), true) =
            (&latest_update, out.state, first_relocalization.is_some())
        {
            if covered > 0 {
                let (p, q) = u.poses[map_len + covered - 1];
                let optimised = Se3::new(
                    UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                        q[3], q[0], q[1], q[2],
                    )),
                    Vector3::from(p),
                );
                let d = Drift::from_poses(&keyframe_poses[covered - 1].1, &optimised);
                let (p, _) = d.apply(&x.t_wb.translation, &x.t_wb.rotation);
                graph_sq += (p - truth_now).norm_squared();
                graph_n += 1;
            }
        }
        images.insert(key(t), image.clone());
        for kf in estimator.drain_keyframes() {
            let Some(img) = images.get(&key(kf.t)) else {
                global.skip_keyframe();
                continue;
            };
            let r = global.add_keyframe(&kf, img).unwrap();
            keyframe_poses.push((kf.t, kf.t_wb()));
            if tight {
                if let Some(request) = global.relocalization_request(&kf, &r) {
                    estimator.relocalize(request);
                }
            }
            if let Some(e) = r.loop_edge {
                loops.push((e.i, e.j - map_len, e.t_ij, r.relocalization));
                if r.relocalization && first_relocalization.is_none() {
                    let u = global.detector_mut().pose_graph().flush().unwrap();
                    let corrected = global.correct(&u, kf.t, kf.segment, &kf.t_wb());
                    let err =
                        (corrected.translation - spline.pose(start + kf.t).translation).norm();
                    first_relocalization = Some((t, kf.t, e.i, err));
                }
            }
            images.retain(|&k, _| k > key(kf.t));
        }
    }
    let update = global.finish().unwrap();
    let keyframes = global
        .keyframe_poses(&update)
        .into_iter()
        .map(|(t, _, vio, corrected)| (t, spline.pose(start + t), vio, corrected))
        .collect();
    Live {
        keyframes,
        loops,
        first_relocalization,
        first_window_relocalization,
        window_relocalizations,
        live_corrected_rmse: (live_n > 0).then(|| (live_sq / live_n as f64).sqrt()),
        live_pose_graph_rmse: (graph_n > 0).then(|| (graph_sq / graph_n as f64).sqrt()),
        global,
        frames: seq.frame_times.len(),
        wall_s: started.elapsed().as_secs_f64(),
    }
}

/// Position RMSE (m) of `(truth, estimate)` pairs, no alignment.
fn rmse(pairs: impl Iterator<Item = (Se3, Se3)>) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for (a, b) in pairs {
        s += (a.translation - b.translation).norm_squared();
        n += 1;
    }
    (s / n.max(1) as f64).sqrt()
}

/// The live scene (a room around the circle) and a vocabulary of its textures.
fn live_scene() -> (Scene, Arc<Vocabulary>) {
    let images = real_images();
    let (_, calib) = vins::render::euroc_cam0().unwrap();
    let circle = live_circle(&calib.t_bc, LIVE_PERIOD, 0.0);
    let positions: Vec<Vector3<f64>> = (0..80)
        .map(|k| circle.pose(k as f64 * 0.1).translation)
        .collect();
    let mut scene = Scene::room_around(&positions, &images, 2.0, 5, 11);
    scene.texel_size = 0.005;
    let extractor = BriefExtractor::new(BriefPattern::generated(0));
    (scene, Arc::new(vocabulary(&extractor, &images)))
}

/// What [`live_loops_and_relocalisation`] measured.
struct LiveMeasure {
    keyframes: usize,
    loops: usize,
    vio_ate: f64,
    loop_ate: f64,
    /// (detection time (s) since the start of the second run, position error (m), error (m)
    /// of the map keyframe it matched).
    relocalization: (f64, f64, f64),
    second_run_ate: f64,
    /// With the relocalisation in the window: (time (s) of the first window solve with a
    /// request to the map, query keyframe error (m), live frame error (m)).
    tight: (f64, f64, f64),
    /// Live output RMSE (m) with the window's drift, from the first window relocalisation on.
    tight_live_rmse: f64,
}

/// The tightly coupled relocalisation of the second run: within 2 s, the live frame it
/// corrects within `live_tolerance` of the truth and as good as the matched map keyframe
/// (plus 5 cm), and the live output corrected from then on as well.
fn assert_tight_relocalization(m: &LiveMeasure, live_tolerance: f64) {
    let (t, _, live_err) = m.tight;
    let map_err = m.relocalization.2;
    assert!(t <= 2.0, "first window relocalisation at {t} s");
    assert!(live_err <= live_tolerance, "{live_err} m");
    assert!(
        live_err <= map_err + 0.05,
        "{live_err} m, map keyframe {map_err} m"
    );
    assert!(
        m.tight_live_rmse <= map_err + 0.05,
        "{} m, map keyframe {map_err} m",
        m.tight_live_rmse
    );
}

/// `laps` laps (plus 1 s): the estimator's marginalised keyframes close loops on the revisit
/// (none false: measured `T_ij` within 0.1 m / 2° of the truth); then the map is saved,
/// reloaded, and a second run of `second` s from another place on the circle (120° on), in a
/// VIO frame turned by 0.8 rad and shifted by 1.7 m, relocalises against it.
fn live_loops_and_relocalisation(laps: f64, second: f64) -> LiveMeasure {
    let (scene, voc) = live_scene();
    let (_, calib) = vins::render::euroc_cam0().unwrap();
    let duration = laps * LIVE_PERIOD + 1.0;
    let first = live_circle(&calib.t_bc, duration, 0.0);
    let a = live_run(&scene, &first, duration, Se3::identity(), &voc, None, false);
    let mut false_loops = Vec::new();
    for &(i, j, t_ij, _) in &a.loops {
        let (_, (et, er)) = loop_error(&a.keyframes[i].1, &a.keyframes[j].1, &t_ij);
        if et > 0.1 || er > 2.0 {
            false_loops.push((i, j, et, er));
        }
    }
    let vio = rmse(a.keyframes.iter().map(|k| (k.1, k.2)));
    let corrected = rmse(a.keyframes.iter().map(|k| (k.1, k.3)));
    let s = a.global.summary().clone();
    eprintln!(
        "MEASURE live {laps} laps: {} frames, {} keyframes, {} loops ({} false), {} rejected candidates, \
         {} skipped; keyframe ATE (no alignment) VIO {vio:.4} m, loop-corrected {corrected:.4} m; \
         pose-graph max {:.1} ms; {:.1} s wall",
        a.frames,
        s.keyframes,
        a.loops.len(),
        false_loops.len(),
        s.rejected_candidates,
        s.skipped_keyframes,
        s.max_pose_graph_update_s * 1e3,
        a.wall_s
    );
    for k in a.keyframes.iter().step_by(10) {
        eprintln!(
            "  t {:5.1} s: VIO error {:.3} m, corrected {:.3} m",
            k.0,
            (k.1.translation - k.2.translation).norm(),
            (k.1.translation - k.3.translation).norm()
        );
    }
    assert_eq!(s.skipped_keyframes, 0);
    assert!(false_loops.is_empty(), "{false_loops:?}");
    assert!(!a.loops.is_empty(), "no loop");

    // Save and reload the map.
    let mut global = a.global;
    let map = global.detector_mut().to_map().unwrap();
    let dir = std::env::temp_dir().join(format!("vins-live-map-{}-{laps}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("map.vlmp");
    map.save(&path).unwrap();
    let bytes = std::fs::metadata(&path).unwrap().len();
    let loaded = LoopMap::load(&path).unwrap();
    assert_eq!(loaded, map);
    let _ = std::fs::remove_dir_all(&dir);

    // Second run: another start on the circle, an unknown VIO frame.
    let second_spline = live_circle(&calib.t_bc, second, 2.1);
    let vio_frame = Se3::new(
        UnitQuaternion::from_euler_angles(0.0, 0.0, 0.8),
        Vector3::new(1.5, -0.7, 0.2),
    );
    let b = live_run(
        &scene,
        &second_spline,
        second,
        vio_frame,
        &voc,
        Some(&loaded),
        false,
    );
    // The same second run with the loops also in the window (tightly coupled).
    let c = live_run(
        &scene,
        &second_spline,
        second,
        vio_frame,
        &voc,
        Some(&loaded),
        true,
    );
    let s2 = b.global.summary().clone();
    let second_run_ate = rmse(b.keyframes.iter().map(|k| (k.1, k.3)));
    let (t, _, i, err) = b.first_relocalization.expect("no relocalisation");
    let m = &map.keyframes[i];
    let map_err = (m.t_wb.translation - first.pose(first.start() + m.time).translation).norm();
    eprintln!(
        "MEASURE map {} keyframes, {} loops, {bytes} bytes; second run: {} keyframes, {} relocalisations, \
         first made at {t:.2} s (data time of the run), position error {err:.4} m (the matched map keyframe \
         itself is {map_err:.4} m off the truth); keyframe ATE in the map frame {second_run_ate:.4} m; \
         live output corrected with the newest pose-graph update: RMSE {:.4} m from then on",
        map.keyframes.len(),
        map.loops.len(),
        s2.keyframes,
        s2.relocalizations,
        b.live_pose_graph_rmse.unwrap_or(f64::NAN),
    );
    let (tc, tc_query_err, tc_live_err) = c
        .first_window_relocalization
        .expect("no relocalisation in the window");
    let tight_pose_graph = c.first_relocalization.map(|r| (r.0, r.3));
    let tight_ate = rmse(c.keyframes.iter().map(|k| (k.1, k.3)));
    eprintln!(
        "MEASURE second run with the relocalisation in the window: {} window solves used a request; first at \
         {tc:.2} s: query keyframe error {tc_query_err:.4} m, live frame error {tc_live_err:.4} m (corrected \
         with the window's drift); live output corrected with the newest window drift: RMSE {:.4} m from then \
         on; pose-graph path of this run: first relocalisation {tight_pose_graph:?} (s, m); keyframe ATE in \
         the map frame {tight_ate:.4} m",
        c.window_relocalizations,
        c.live_corrected_rmse.unwrap_or(f64::NAN),
    );
    LiveMeasure {
        tight: (tc, tc_query_err, tc_live_err),
        tight_live_rmse: c.live_corrected_rmse.unwrap_or(f64::NAN),
        keyframes: s.keyframes,
        loops: a.loops.len(),
        vio_ate: vio,
        loop_ate: corrected,
        relocalization: (t, err, map_err),
        second_run_ate,
    }
}

/// One lap and a revisit of its first second, then a 2 s second run (about 40 s in release
/// on two shared cores, hence ignored):
/// `cargo test --release -p vins --test loop_closure -- --ignored --nocapture live_`.
#[test]
#[ignore = "long: renders, tracks, estimates and closes loops over 9 s + 2 s of images"]
fn live_estimator_closes_a_loop_and_a_second_run_relocalises_against_the_saved_map() {
    let m = live_loops_and_relocalisation(1.0, 2.0);
    assert!(m.keyframes >= 40, "{} keyframes", m.keyframes);
    assert!(m.loops >= 1, "{} loops", m.loops);
    assert!(
        m.loop_ate <= m.vio_ate + 0.01,
        "{} vs VIO {}",
        m.loop_ate,
        m.vio_ate
    );
    let (t, err, map_err) = m.relocalization;
    assert!(t <= 2.0, "first relocalisation at {t} s");
    // The relocalised pose is as good as the map it matched (plus 5 cm).
    assert!(err <= map_err + 0.05, "{err} m, map keyframe {map_err} m");
    assert!(m.second_run_ate.is_finite());
    assert_tight_relocalization(&m, 0.15);
}

/// Two laps and a 4 s second run (about a minute in release):
/// `cargo test --release -p vins --test loop_closure -- --ignored --nocapture live_`.
#[test]
#[ignore = "long: renders, tracks, estimates and closes loops over 17 s + 4 s of images"]
fn live_estimator_two_laps_and_relocalisation() {
    let m = live_loops_and_relocalisation(2.0, 4.0);
    assert!(m.loops >= 20, "{} loops", m.loops);
    // Issue target: ATE with loop closure ≤ 0.5× VIO alone.
    assert!(
        m.loop_ate <= 0.5 * m.vio_ate,
        "{} vs VIO {}",
        m.loop_ate,
        m.vio_ate
    );
    let (t, err, map_err) = m.relocalization;
    assert!(t <= 2.0, "first relocalisation at {t} s");
    assert!(err <= map_err + 0.05, "{err} m, map keyframe {map_err} m");
    // Issue target: first relocalisation within 2 s, pose error ≤ 0.1 m.
    assert!(err <= 0.1, "{err} m");
    assert_tight_relocalization(&m, 0.1);
}
