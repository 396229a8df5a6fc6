//! Robustness of the estimator to bad input (issue 13): IMU gaps, duplicated and out-of-order
//! timestamps, NaN samples, frames without features, out-of-order and duplicated frames and a
//! deliberately corrupted window. Expected: clear log lines, no panic, no non-finite output,
//! a reset (not divergence) after the corrupted window.
//!
//! Runs on the simulator's figure-eight (no shared data needed). The window is initialised from
//! the simulator's truth (the subject here is the input handling and the failure recovery, not
//! the initialiser).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::sync::Arc;

use factors::imu::ImuSample;
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use vins::dataset::{CameraFrame, Sequence};
use vins::estimator::{
    Estimator, EstimatorConfig, EstimatorStatus, TruthInitializer, WindowInitializer,
};
use vins::sim::{simulate, SimConfig, SimData};

/// Initial states from the simulator's truth at the frame times (accelerometer bias zero, as
/// VINS-Mono's initialisation ignores it).
fn truth_initializer(data: Arc<SimData>) -> Box<dyn WindowInitializer> {
    Box::new(TruthInitializer(move |t| {
        data.ground_truth_at(t).map(|g| g.state)
    }))
}

struct Outcome {
    events: Vec<String>,
    max_position: f64,
    tracking_frames: usize,
    final_segment: u32,
    initialized_at: Option<f64>,
    last_pose: Option<(f64, Vector3<f64>)>,
}

/// Feeds `imu` (in the given, possibly corrupted, order) and `frames` interleaved: before each
/// frame every IMU sample up to the first one at or after the frame time.
fn feed(
    data: &Arc<SimData>,
    config: EstimatorConfig,
    imu: &[ImuSample],
    frames: &[CameraFrame],
) -> Outcome {
    let mut estimator =
        Estimator::with_initializer(config, truth_initializer(data.clone())).expect("estimator");
    let mut next = 0;
    let mut out = Outcome {
        events: Vec::new(),
        max_position: 0.0,
        tracking_frames: 0,
        final_segment: 0,
        initialized_at: None,
        last_pose: None,
    };
    for frame in frames {
        while let Some(s) = imu.get(next) {
            next += 1;
            if let Some(state) = estimator.push_imu(*s) {
                assert!(
                    state.t_wb.translation.iter().all(|v| v.is_finite()),
                    "non-finite IMU-rate state"
                );
            }
            if s.time.as_seconds() >= frame.t {
                break;
            }
        }
        let r = estimator.push_frame(frame);
        if let Some(s) = r.state {
            assert!(
                s.t_wb
                    .translation
                    .iter()
                    .chain(s.v_wb.iter())
                    .all(|v| v.is_finite()),
                "non-finite state at t = {}",
                frame.t
            );
            out.max_position = out.max_position.max(s.t_wb.translation.norm());
            out.last_pose = Some((frame.t, s.t_wb.translation));
        }
        if matches!(r.status, EstimatorStatus::Tracking) {
            out.tracking_frames += 1;
            out.initialized_at.get_or_insert(frame.t);
        }
        out.final_segment = r.segment;
        out.events
            .extend(estimator.drain_events().into_iter().map(|e| e.to_string()));
    }
    out
}

fn simulated() -> Arc<SimData> {
    Arc::new(simulate(&SimConfig {
        duration: 8.0,
        ..SimConfig::default()
    }))
}

fn config(sequence: &Sequence) -> EstimatorConfig {
    EstimatorConfig {
        t_bc: sequence.camera.unwrap().t_bc,
        ..EstimatorConfig::default()
    }
}

fn print(name: &str, o: &Outcome) {
    println!(
        "{name}: initialised at {:?}, {} tracking frames, segment {}, max |p| {:.1} m, {} events",
        o.initialized_at,
        o.tracking_frames,
        o.final_segment,
        o.max_position,
        o.events.len()
    );
    for e in &o.events {
        println!("  | {e}");
    }
}

#[test]
fn vio_robustness_bad_imu_and_frames_are_logged_not_fatal() {
    let data = simulated();
    let seq = &data.sequence;
    let mut imu = seq.imu.clone();
    // A 0.3 s IMU gap at 5 s.
    imu.retain(|s| !(5.0..5.3).contains(&s.time.as_seconds()));
    // A duplicated timestamp, an out-of-order pair, NaN and inf samples.
    let dup = imu[400];
    imu.insert(401, dup);
    imu.swap(700, 701);
    imu[900].accel.x = f64::NAN;
    imu[1300].gyro.z = f64::INFINITY;
    let mut frames = seq.frames.clone();
    // Empty frames, an out-of-order pair, a duplicated frame, a NaN observation.
    frames[30].observations.clear();
    frames[150].observations.clear();
    frames.swap(60, 61);
    let again = frames[90].clone();
    frames.insert(91, again);
    frames[120].observations[0].point.x = f64::NAN;
    frames[121].observations[0].uv.y = f64::NAN;
    let o = feed(&data, config(seq), &imu, &frames);
    print("corrupted input", &o);
    assert!(o.initialized_at.is_some(), "never initialised");
    assert!(
        o.max_position < 1e3,
        "diverged: max |p| = {}",
        o.max_position
    );
    // Every kind of bad input is said in the log (the input guard's lines).
    let said = |words: &[&str]| {
        o.events
            .iter()
            .any(|e| words.iter().all(|w| e.to_lowercase().contains(w)))
    };
    assert!(said(&["imu", "gap"]), "no IMU-gap line");
    // The 0.3 s gap is bridged (interpolated samples, the covariance of the span): no reset.
    let reset_at = |e: &String| {
        e.contains("reset")
            .then(|| {
                e.trim_start_matches('[')
                    .split_whitespace()
                    .next()?
                    .parse::<f64>()
                    .ok()
            })
            .flatten()
    };
    let gap_resets: Vec<&String> = o
        .events
        .iter()
        .filter(|e| reset_at(e).is_some_and(|t| (5.0..5.6).contains(&t)))
        .collect();
    assert!(gap_resets.is_empty(), "the IMU gap reset: {gap_resets:?}");
    assert!(said(&["duplicated imu"]), "no duplicated-IMU line");
    assert!(said(&["imu", "out of order"]), "no IMU out-of-order line");
    assert!(said(&["nan"]), "no NaN line");
    assert!(said(&["frame", "0 valid features"]), "no empty-frame line");
    assert!(said(&["frame out of order"]), "no frame out-of-order line");
    assert!(said(&["duplicated frame"]), "no duplicated-frame line");
}

#[test]
fn vio_robustness_corrupted_window_is_rejected_or_reset_not_diverging() {
    let data = simulated();
    let seq = &data.sequence;
    // 15 frames (0.75 s) of garbage from 2.5 s on: every observation moved to a random
    // normalised point, keeping the ids (a tracker gone mad).
    let mut frames = seq.frames.clone();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let start = frames.iter().position(|f| f.t >= 2.5).unwrap();
    for f in &mut frames[start..start + 15] {
        for o in &mut f.observations {
            o.point = Vector3::new(
                rng.random_range(-0.6..0.6),
                rng.random_range(-0.4..0.4),
                1.0,
            );
            o.uv = o.point.xy() * 460.0 + nalgebra::Vector2::new(376.0, 240.0);
        }
    }
    let o = feed(&data, config(seq), &seq.imu, &frames);
    print("corrupted window", &o);
    assert!(
        o.initialized_at.is_some_and(|t| t < 2.5),
        "not tracking before the corruption"
    );
    assert!(
        o.max_position < 50.0,
        "diverged: max |p| = {}",
        o.max_position
    );
    let reset = o.final_segment >= 1;
    // Without a reset the estimate must still be right: the truth initialiser puts segment 0
    // in the simulator's world frame.
    let (t, p) = o.last_pose.expect("no output");
    let error = (p - data.ground_truth_at(t).unwrap().state.t_wb.translation).norm();
    println!("reset: {reset}, final position error {error:.3} m at t = {t:.2} s");
    assert!(
        reset || error < 0.5,
        "no reset and a final error of {error} m"
    );
}
