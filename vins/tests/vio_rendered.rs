//! Images in, states out, on rendered sequences (issue 15): a textured room (real EuRoC frames
//! as textures) rendered at 752×480, 20 Hz through EuRoC cam0 along the real V1_01 / MH_01
//! ground-truth trajectories, the IMU synthesised along the same curve (EuRoC noise and bias
//! walk); the front end tracks the images and the estimator runs on tracks + IMU. Prints the
//! initialisation time, resets, ATE and the speed of front end and estimator.
//!
//! Issue targets: initialises, no reset, ATE ≤ 0.1 m, front end + estimator ≥ 5× real time.
//! Long (rendering and tracking 25 s of images), hence ignored:
//! `cargo test --release -p vins --test vio_rendered -- --ignored --nocapture`.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::time::Instant;

use factorgraph::lie::Se3;
use factorgraph::testing::shared_data;
use vins::dataset::Sequence;
use vins::estimator::{Estimator, EstimatorConfig, EstimatorStatus, TruthInitializer};
use vins::eval::{evaluate, read_trajectory, AlignmentMethod, EvaluationOptions, Trajectory};
use vins::frontend::{FeatureTracker, TrackerOptions};
use vins::image::GrayImage;
use vins::render::{
    render_image_into, synthesize_sequence, PoseSpline, RayTable, RenderOptions, RenderWorkspace,
    Scene, SynthesisOptions,
};

/// CPU time of the calling thread (s) (`/proc/thread-self/schedstat`, ns on the CPU); 0
/// where that file does not exist. Less load-dependent than wall time.
fn thread_cpu_seconds() -> f64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|t| t.split_whitespace().next()?.parse::<f64>().ok())
        .map_or(0.0, |ns| ns * 1e-9)
}

/// Three frames of the static excerpt and their mirror images (as the `render` runner).
fn textures() -> Vec<GrayImage> {
    let dir = shared_data("vio/euroc_V1_01_easy_micro/mav0/cam0/data");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "png"))
        .collect();
    files.sort();
    let mut out = Vec::new();
    for k in [0, files.len() / 2, files.len() - 1] {
        let img = GrayImage::load(&files[k]).unwrap();
        let (w, h) = (img.width(), img.height());
        let mirrored: Vec<u8> = (0..h)
            .flat_map(|y| img.row(y).iter().rev().copied().collect::<Vec<_>>())
            .collect();
        out.push(img);
        out.push(GrayImage::from_raw(w, h, mirrored).unwrap());
    }
    out
}

struct Outcome {
    initialized_at: Option<f64>,
    resets: u32,
    ate: f64,
    path: f64,
    render_ms: f64,
    frontend_ms: f64,
    estimator_ms: f64,
    render_cpu_ms: f64,
    frontend_cpu_ms: f64,
    estimator_cpu_ms: f64,
    duration: f64,
    published: usize,
}

/// Renders `duration` s of `file` from `offset` s after its first pose, tracks and estimates.
fn run(file: &str, offset: f64, duration: f64, truth_init: bool) -> Outcome {
    let gt = read_trajectory(
        &shared_data("vio/euroc_groundtruth_openvins/ov_data/euroc_mav").join(file),
        None,
    )
    .unwrap();
    let spline = PoseSpline::from_trajectory(&gt).unwrap();
    let start = spline.start() + offset;
    let (camera, calib) = vins::render::euroc_cam0().unwrap();
    let t_bc = calib.t_bc;
    let sequence: Sequence = synthesize_sequence(
        |t| spline.at(t),
        &SynthesisOptions {
            start,
            duration,
            ..SynthesisOptions::default()
        },
        Some(calib),
    );
    let positions: Vec<_> = sequence
        .ground_truth
        .iter()
        .map(|g| g.state.t_wb.translation)
        .collect();
    let scene = Scene::room_around(&positions, &textures(), 2.5, 6, 1);
    let rays = RayTable::new(&camera);
    let mut tracker = FeatureTracker::new(camera, TrackerOptions::default());
    // As the `vio` runner on a EuRoC folder: the IMU weighted with the noise densities the
    // IMU was synthesised with (the folder's imu0/sensor.yaml), not VINS-Mono's stiffer values.
    // The solve's wall-time budget is lifted (the iteration cap still holds) so that the
    // outcome does not depend on the machine's load.
    let config = EstimatorConfig {
        t_bc,
        imu_noise: sequence.imu_noise,
        max_solver_time: 10.0,
        ..EstimatorConfig::default()
    };
    let mut estimator = if truth_init {
        // The frame times are IMU sample times: the nearest ground-truth state is exact.
        let gt = sequence.ground_truth.clone();
        let truth = move |t: f64| {
            let i = gt.partition_point(|g| g.t < t - 1e-6);
            gt.get(i)
                .filter(|g| (g.t - t).abs() < 1e-6)
                .map(|g| g.state)
        };
        Estimator::with_initializer(config, Box::new(TruthInitializer(truth)))
    } else {
        Estimator::new(config)
    }
    .unwrap();
    let (mut render_s, mut frontend_s, mut estimator_s) = (0.0, 0.0, 0.0);
    let mut cpu = [0.0f64; 3];
    let mut workspace = RenderWorkspace::default();
    let mut image = GrayImage::default();
    let mut imu = sequence.imu.iter();
    let mut out = Outcome {
        initialized_at: None,
        resets: 0,
        ate: f64::NAN,
        path: 0.0,
        render_ms: 0.0,
        frontend_ms: 0.0,
        estimator_ms: 0.0,
        render_cpu_ms: 0.0,
        frontend_cpu_ms: 0.0,
        estimator_cpu_ms: 0.0,
        duration,
        published: 0,
    };
    let (mut segment, mut poses) = (0, Vec::new());
    for &t in &sequence.frame_times {
        let clock = Instant::now();
        let c0 = thread_cpu_seconds();
        let t_wc = spline.pose(start + t).compose(&t_bc);
        render_image_into(
            &scene,
            &rays,
            std::slice::from_ref(&t_wc),
            &RenderOptions::default(),
            &mut workspace,
            &mut image,
        );
        render_s += clock.elapsed().as_secs_f64();
        let c1 = thread_cpu_seconds();
        cpu[0] += c1 - c0;
        let clock = Instant::now();
        let published = tracker.track(t, &image);
        frontend_s += clock.elapsed().as_secs_f64();
        let c2 = thread_cpu_seconds();
        cpu[1] += c2 - c1;
        // As VINS-Mono: every image is tracked, the estimator gets the published ones (10 Hz).
        let Some(frame) = published else {
            continue;
        };
        out.published += 1;
        let clock = Instant::now();
        for s in imu.by_ref() {
            let _ = estimator.push_imu(*s);
            if s.time.as_seconds() >= t {
                break;
            }
        }
        let r = estimator.push_frame(&frame);
        estimator_s += clock.elapsed().as_secs_f64();
        cpu[2] += thread_cpu_seconds() - c2;
        if r.segment != segment {
            out.resets += r.segment - segment;
            segment = r.segment;
        }
        if matches!(r.status, EstimatorStatus::Tracking) {
            out.initialized_at.get_or_insert(t);
            if let Some(s) = r.state {
                assert!(
                    s.t_wb.translation.iter().all(|v| v.is_finite()),
                    "non-finite at {t}"
                );
                poses.push((t, s.t_wb, r.segment));
            }
        }
        let _ = estimator.drain_events();
    }
    let n = sequence.frame_times.len().max(1) as f64;
    out.render_ms = render_s * 1e3 / n;
    out.frontend_ms = frontend_s * 1e3 / n;
    out.estimator_ms = estimator_s * 1e3 / n;
    out.render_cpu_ms = cpu[0] * 1e3 / n;
    out.frontend_cpu_ms = cpu[1] * 1e3 / n;
    out.estimator_cpu_ms = cpu[2] * 1e3 / n;
    if poses.len() >= 3 {
        let (t, p): (Vec<f64>, Vec<Se3>) = sequence
            .ground_truth
            .iter()
            .map(|g| (g.t, g.state.t_wb))
            .unzip();
        let reference = Trajectory::new(t, p).unwrap();
        let first = poses[0].2;
        let (t, p): (Vec<f64>, Vec<Se3>) = poses
            .iter()
            .filter(|x| x.2 == first)
            .map(|x| (x.0, x.1))
            .unzip();
        let estimate = Trajectory::new(t, p).unwrap();
        let mut o = EvaluationOptions::default();
        o.association.interpolate = true;
        o.association.max_time_difference = 0.02;
        o.alignment.method = AlignmentMethod::Se3;
        let e = evaluate(&reference, &estimate, &o).unwrap();
        out.ate = e.ate.translation.rmse;
        out.path = e.path_length_m;
    }
    println!(
        "{file} {duration:.0} s from {start:.1} s (truth init {truth_init}): initialised at {:?} s, \
         resets {}, ATE SE(3) {:.3} m over {:.1} m; {} of {} images published; render {:.1} ms, \
         front end {:.1} ms, estimator {:.1} ms per image (wall; CPU {:.1}, {:.1}, {:.1} ms); \
         front end + estimator {:.1}x real time (wall), {:.1}x (CPU)",
        out.initialized_at,
        out.resets,
        out.ate,
        out.path,
        out.published,
        sequence.frame_times.len(),
        out.render_ms,
        out.frontend_ms,
        out.estimator_ms,
        out.render_cpu_ms,
        out.frontend_cpu_ms,
        out.estimator_cpu_ms,
        50.0 / (out.frontend_ms + out.estimator_ms),
        50.0 / (out.frontend_cpu_ms + out.estimator_cpu_ms),
    );
    out
}

/// V1_01 stands still for its first ~5 s; the excerpt starts 1 s before the motion.
const V1_01_START: f64 = 4.0;
/// MH_01 is carried by hand for 20 s, stands still from 21 s to 44 s, then flies; the excerpt
/// starts 1 s before the flight.
const MH_01_START: f64 = 43.0;

fn check(o: &Outcome) {
    assert!(o.initialized_at.is_some(), "never initialised");
    assert_eq!(o.resets, 0, "resets");
    assert!(o.ate <= 0.1, "ATE {} m", o.ate);
    assert!(o.duration > 0.0);
}

#[test]
#[ignore = "long: renders, tracks and estimates 25 s of images"]
fn vio_on_rendered_v1_01() {
    let a = run("V1_01_easy.txt", V1_01_START, 25.0, true);
    let b = run("V1_01_easy.txt", V1_01_START, 25.0, false);
    check(&a);
    check(&b);
}

#[test]
#[ignore = "long: renders, tracks and estimates 25 s of images"]
fn vio_on_rendered_mh_01() {
    let a = run("MH_01_easy.txt", MH_01_START, 25.0, true);
    let b = run("MH_01_easy.txt", MH_01_START, 25.0, false);
    check(&a);
    check(&b);
}
