//! End-to-end: the estimator on the real EuRoC V1_01 IMU and ground truth with simulated feature
//! tracks (`vins::sim::replay_euroc`: 1 px noise, 5 % outlier tracks, tracks of 5–40 frames,
//! 150 features per frame at 20 Hz).
//!
//! Issue-13 targets (the `#[ignore]`d full run): initialisation within the first 3 s of motion,
//! no reset, ATE (SE(3)) ≤ 0.05 m, scale error ≤ 1 %. The short run (18 s, 2.3 s of it static)
//! is part of the normal test suite as a regression guard with loose bounds (initialisation within
//! 3 s of motion, no reset, ATE below 5 % of the path, scale error below 20 %). Numbers are
//! printed (`--nocapture`).
//!
//! Rerun: `cargo test --release -p vins --test vio_replay -- --include-ignored --nocapture`.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use factorgraph::lie::Se3;
use factorgraph::testing::shared_data;
use vins::dataset::{read_euroc, Sequence};
use vins::estimator::{Estimator, EstimatorConfig, EstimatorStatus};
use vins::eval::{evaluate, AlignmentMethod, EvaluationOptions, Trajectory};
use vins::sim::{replay_euroc, ReplayConfig};

/// The time (s) the V1_01 ground truth starts to move (speed > 0.1 m/s).
fn motion_start(sequence: &Sequence) -> f64 {
    sequence
        .ground_truth
        .iter()
        .find(|g| g.state.v_wb.norm() > 0.1)
        .map_or(0.0, |g| g.t)
}

/// What one run produced.
struct Outcome {
    initialized_at: Option<f64>,
    resets: u32,
    poses: Vec<(f64, Se3, u32)>,
    events: Vec<String>,
    wall_s: f64,
}

/// Feeds IMU and frames in time order (every IMU sample up to the first one at or after the
/// frame, then the frame), as the `vio` runner does.
fn run(sequence: &Sequence, config: EstimatorConfig) -> Outcome {
    let mut estimator = Estimator::new(config).expect("estimator");
    let mut imu = sequence.imu.iter();
    let mut out = Outcome {
        initialized_at: None,
        resets: 0,
        poses: Vec::new(),
        events: Vec::new(),
        wall_s: 0.0,
    };
    let start = std::time::Instant::now();
    let mut segment = 0;
    for frame in &sequence.frames {
        for s in imu.by_ref() {
            let _ = estimator.push_imu(*s);
            if s.time.as_seconds() >= frame.t {
                break;
            }
        }
        let r = estimator.push_frame(frame);
        if r.segment != segment {
            out.resets += r.segment - segment;
            segment = r.segment;
        }
        if matches!(r.status, EstimatorStatus::Tracking) {
            out.initialized_at.get_or_insert(frame.t);
            if let Some(s) = r.state {
                assert!(
                    s.t_wb.translation.iter().all(|v| v.is_finite()),
                    "non-finite state at {}",
                    frame.t
                );
                out.poses.push((frame.t, s.t_wb, r.segment));
            }
        }
        out.events
            .extend(estimator.drain_events().into_iter().map(|e| e.to_string()));
    }
    out.wall_s = start.elapsed().as_secs_f64();
    out
}

/// ATE SE(3) RMSE (m) and Sim(3) scale error of segment 0.
fn ate_and_scale(sequence: &Sequence, poses: &[(f64, Se3, u32)]) -> (f64, f64, f64) {
    // Segment 0's world frame; after a reset the next segment has its own.
    let (t, p): (Vec<f64>, Vec<Se3>) = sequence
        .ground_truth
        .iter()
        .map(|g| (g.t, g.state.t_wb))
        .unzip();
    let reference = Trajectory::new(t, p).unwrap();
    let (t, p): (Vec<f64>, Vec<Se3>) = poses
        .iter()
        .filter(|x| x.2 == poses[0].2)
        .map(|x| (x.0, x.1))
        .unzip();
    let estimate = Trajectory::new(t, p).unwrap();
    let mut o = EvaluationOptions::default();
    o.association.interpolate = true;
    o.association.max_time_difference = 0.02;
    o.alignment.method = AlignmentMethod::Se3;
    let se3 = evaluate(&reference, &estimate, &o).unwrap();
    o.alignment.method = AlignmentMethod::Sim3;
    let sim3 = evaluate(&reference, &estimate, &o).unwrap();
    (
        se3.ate.translation.rmse,
        (sim3.alignment.scale - 1.0).abs(),
        se3.path_length_m,
    )
}

fn replay(range: Option<[f64; 2]>) -> (Sequence, f64) {
    let recorded = read_euroc(&shared_data("vio/euroc_V1_01_easy_micro")).unwrap();
    let motion = motion_start(&recorded);
    let data = replay_euroc(
        &recorded,
        &ReplayConfig {
            time_range: range,
            ..ReplayConfig::default()
        },
    )
    .unwrap();
    (data.sequence, motion)
}

/// EuRoC defaults with the sequence's `T_bc` and IMU noise densities (`imu0/sensor.yaml`).
fn config_for(sequence: &Sequence) -> EstimatorConfig {
    EstimatorConfig {
        t_bc: sequence.camera.unwrap().t_bc,
        imu_noise: sequence.imu_noise,
        ..EstimatorConfig::default()
    }
}

fn report(name: &str, sequence: &Sequence, motion: f64, o: &Outcome) -> (f64, f64, f64) {
    let duration = sequence.frames.last().unwrap().t - sequence.frames[0].t;
    let (ate, scale, path) = if o.poses.len() >= 3 {
        ate_and_scale(sequence, &o.poses)
    } else {
        (f64::NAN, f64::NAN, 0.0)
    };
    println!(
        "{name}: {} frames, initialised at {:?} s (motion {motion:.2} s), resets {}, {} poses, \
         ATE SE(3) {ate:.4} m over {path:.1} m, scale error {:.3} %, {:.1}x real time",
        sequence.frames.len(),
        o.initialized_at,
        o.resets,
        o.poses.len(),
        scale * 100.0,
        duration / o.wall_s
    );
    for e in o.events.iter().take(40) {
        println!("  | {e}");
    }
    (ate, scale, path)
}

#[test]
#[cfg_attr(not(shared_data), ignore = "needs ../shared/data")]
fn vio_replay_short_v1_01_initializes_and_tracks() {
    let (sequence, motion) = replay(Some([3.0, 21.0]));
    let o = run(&sequence, config_for(&sequence));
    let (ate, scale, path) = report("V1_01 replay 3-21 s", &sequence, motion, &o);
    let init = o.initialized_at.expect("never initialised");
    assert!(
        init - motion < 3.0,
        "initialised {:.2} s after motion",
        init - motion
    );
    assert_eq!(o.resets, 0, "resets: {:?}", o.events);
    assert!(ate < 0.05 * path, "ATE {ate} m over {path} m");
    assert!(scale < 0.2, "scale error {scale}");
}

#[test]
#[ignore = "long: the full 145 s of V1_01 (issue-13 targets)"]
fn vio_replay_full_v1_01_meets_issue_targets() {
    let (sequence, motion) = replay(None);
    let o = run(&sequence, config_for(&sequence));
    let (ate, scale, _) = report("V1_01 replay full", &sequence, motion, &o);
    let init = o.initialized_at.expect("never initialised");
    assert!(
        init - motion < 3.0,
        "initialised {:.2} s after motion",
        init - motion
    );
    assert_eq!(o.resets, 0);
    assert!(ate <= 0.05, "ATE {ate} m");
    assert!(scale <= 0.01, "scale error {scale}");
}

/// Diagnostic: is the V1_01 ground truth consistent with the recorded IMU? Integrates the IMU
/// between consecutive ground-truth states (20 Hz) with the ground truth's biases and prints the
/// prediction errors, for several camera–IMU time shifts.
#[test]
#[ignore = "diagnostic: prints numbers"]
fn diagnostic_ground_truth_agrees_with_the_imu() {
    use factors::imu::{ImuBias, ImuNoise, ImuPreintegration, PreintegrationParams, Timestamp};
    let recorded = read_euroc(&shared_data("vio/euroc_V1_01_easy_micro")).unwrap();
    let config = EstimatorConfig::default();
    for g_norm in [9.81007, 9.80665, 9.81, 9.8] {
        for step in [1usize, 20] {
            for shift_ms in [0.0, -5.0, 5.0] {
                let params = PreintegrationParams {
                    gravity: nalgebra::Vector3::new(0.0, 0.0, -g_norm),
                    ..PreintegrationParams::with_noise(ImuNoise::from_vins_mono(
                        config.acc_n,
                        config.gyr_n,
                        config.acc_w,
                        config.gyr_w,
                        0.005,
                    ))
                };
                let gt = &recorded.ground_truth;
                let (mut ep, mut ev, mut eq, mut n) = (0.0, 0.0, 0.0, 0usize);
                let mut k = 0;
                while k + step < gt.len() {
                    let (a, b) = (&gt[k], &gt[k + step]);
                    k += step;
                    if a.t < 6.0 || b.t > 140.0 {
                        continue;
                    }
                    let s = shift_ms * 1e-3;
                    let bias = ImuBias {
                        accel: a.state.bias.accel,
                        gyro: a.state.bias.gyro,
                    };
                    let pre = ImuPreintegration::between(
                        &recorded.imu,
                        Timestamp::from_seconds(a.t + s),
                        Timestamp::from_seconds(b.t + s),
                        bias,
                        params,
                    )
                    .unwrap();
                    let x = pre.predict(&a.state);
                    ep += (x.t_wb.translation - b.state.t_wb.translation).norm_squared();
                    ev += (x.v_wb - b.state.v_wb).norm_squared();
                    eq += x
                        .t_wb
                        .rotation
                        .angle_to(&b.state.t_wb.rotation)
                        .to_degrees()
                        .powi(2);
                    n += 1;
                }
                let n = n as f64;
                println!(
                    "g {g_norm} span {:.2} s shift {shift_ms:+.0} ms: RMS error p {:.5} m, v {:.5} m/s, q {:.4} deg ({n} spans)",
                    step as f64 * 0.05,
                    (ep / n).sqrt(),
                    (ev / n).sqrt(),
                    (eq / n).sqrt()
                );
            }
        }
    }
}
