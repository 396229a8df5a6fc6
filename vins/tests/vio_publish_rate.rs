//! Measurement: the estimator on the simulator's figure-eight with every 20 Hz frame against
//! the frames VINS-Mono's publishing rule passes at 10 Hz (`vins::frontend::PublishRate`, its
//! EuRoC `freq: 10`), same IMU, own initialisation, over several seeds. Prints the ATE (SE(3))
//! of both per seed and their means; asserts only that both track (no reset, ATE below 0.5 % of
//! the path).
//!
//! Rerun: `cargo test --release -p vins --test vio_publish_rate -- --ignored --nocapture`.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use factors::imu::Timestamp;
use vins::estimator::{Estimator, EstimatorConfig, EstimatorStatus, VisualLoss};
use vins::eval::{evaluate, AlignmentMethod, EvaluationOptions, Trajectory};
use vins::frontend::PublishRate;
use vins::sim::{simulate, SimConfig, SimData};

/// The estimator configuration matching the simulator, under a Cauchy loss.
fn config_for(sim: &SimConfig) -> EstimatorConfig {
    EstimatorConfig {
        visual_loss: VisualLoss::Cauchy(1.0),
        ..sim.estimator_config()
    }
}

/// ATE (m), path length (m) and resets of one run at `rate` Hz (0: every frame).
fn run(data: &SimData, sim: &SimConfig, rate: f64) -> (f64, f64, u32) {
    let mut estimator = Estimator::new(config_for(sim)).unwrap();
    let mut gate = PublishRate::new(rate);
    let seq = &data.sequence;
    let mut imu = seq.imu.iter().peekable();
    let (mut times, mut poses, mut gt_times, mut gt_poses) = (vec![], vec![], vec![], vec![]);
    let mut resets = 0;
    for frame in &seq.frames {
        while let Some(s) = imu.next_if(|s| s.time <= Timestamp::from_seconds(frame.t)) {
            estimator.push_imu(*s);
        }
        // The sample after the frame, as a real driver would have before processing it.
        if let Some(s) = imu.next() {
            estimator.push_imu(*s);
        }
        if !gate.accept(frame.t) {
            continue;
        }
        let r = estimator.push_frame(frame);
        resets = r.segment;
        if let (EstimatorStatus::Tracking, Some(x), 0) = (r.status, r.state, r.segment) {
            times.push(frame.t);
            poses.push(x.t_wb);
            let g = data.ground_truth_at(frame.t).unwrap();
            gt_times.push(frame.t);
            gt_poses.push(g.state.t_wb);
        }
    }
    let reference = Trajectory::new(gt_times, gt_poses).unwrap();
    let estimate = Trajectory::new(times, poses).unwrap();
    let mut options = EvaluationOptions::default();
    options.alignment.method = AlignmentMethod::Se3;
    let eval = evaluate(&reference, &estimate, &options).unwrap();
    (eval.ate.translation.rmse, reference.path_length(), resets)
}

#[test]
#[ignore = "measurement: 20 Hz against 10 Hz on the simulator, several seeds (prints numbers)"]
fn publish_rate_10_hz_against_every_frame_on_the_figure_eight() {
    let (mut sum20, mut sum10) = (0.0, 0.0);
    let seeds = 1..=4u64;
    let count = seeds.clone().count() as f64;
    for seed in seeds {
        let sim = SimConfig {
            seed,
            ..Default::default()
        };
        let data = simulate(&sim);
        let (ate20, path, resets20) = run(&data, &sim, 0.0);
        let (ate10, _, resets10) = run(&data, &sim, 10.0);
        println!(
            "seed {seed}: ATE 20 Hz {ate20:.4} m, 10 Hz {ate10:.4} m over {path:.1} m; resets {resets20} / {resets10}"
        );
        assert_eq!((resets20, resets10), (0, 0));
        assert!(ate20 < 0.005 * path && ate10 < 0.005 * path);
        sum20 += ate20;
        sum10 += ate10;
    }
    println!(
        "mean ATE: 20 Hz {:.4} m, 10 Hz {:.4} m",
        sum20 / count,
        sum10 / count
    );
}
