use super::*;
use crate::dataset::{read_euroc, write_euroc};
use factorgraph::lie::log_so3;
use factorgraph::CostFunction;
use factors::imu::{ImuFactor, ImuPreintegration, PreintegrationParams};

#[test]
fn sim_trajectory_derivatives_are_consistent() {
    let tr = FigureEight::default();
    let h = 1e-5;
    for t in [0.0, 1.7, 4.2, 9.9] {
        let (a, x, b) = (tr.at(t - h), tr.at(t), tr.at(t + h));
        assert!(((b.p_wb - a.p_wb) / (2.0 * h) - x.v_wb).norm() < 1e-8);
        assert!(((b.v_wb - a.v_wb) / (2.0 * h) - x.a_w).norm() < 1e-8);
        let omega = log_so3(&(a.q_wb.inverse() * b.q_wb)) / (2.0 * h);
        assert!((omega - x.omega_b).norm() < 1e-8);
    }
}

#[test]
fn sim_is_deterministic_for_a_seed() {
    let config = SimConfig {
        duration: 1.0,
        ..Default::default()
    };
    let a = simulate(&config);
    let b = simulate(&config);
    assert_eq!(a, b);
    let c = simulate(&SimConfig { seed: 2, ..config });
    assert_ne!(a.sequence.imu, c.sequence.imu);
}

#[test]
fn sim_noise_free_imu_preintegrates_to_ground_truth() {
    let data = simulate(&SimConfig::default().noise_free());
    let seq = &data.sequence;
    let g = DEFAULT_GRAVITY;
    let mut worst: f64 = 0.0;
    for k in (0..seq.ground_truth.len() - 20).step_by(20) {
        let (gi, gj) = (&seq.ground_truth[k], &seq.ground_truth[k + 20]);
        let (xi, xj) = (&gi.state, &gj.state);
        let pre = ImuPreintegration::from_samples(
            &seq.imu[k..=k + 20],
            xi.bias,
            PreintegrationParams::default(),
        )
        .unwrap();
        let t = pre.sum_dt();
        assert!((t - 0.1).abs() < 1e-12);
        let alpha = xi.t_wb.rotation.inverse()
            * (xj.t_wb.translation - xi.t_wb.translation - xi.v_wb * t - 0.5 * g * t * t);
        let beta = xi.t_wb.rotation.inverse() * (xj.v_wb - xi.v_wb - g * t);
        let gamma = xi.t_wb.rotation.inverse() * xj.t_wb.rotation;
        worst = worst
            .max((pre.delta_position() - alpha).norm())
            .max((pre.delta_velocity() - beta).norm())
            .max(pre.delta_rotation().angle_to(&gamma));
    }
    println!("sim noise-free 0.1 s deltas: worst error {worst:.2e}");
    assert!(worst < 1e-6, "{worst:e}");
}

#[test]
fn sim_noisy_imu_is_consistent_with_the_factor_covariance() {
    // The simulator's noise and the preintegration's covariance agree: at ground truth the
    // whitened IMU residual is χ² with 15 degrees of freedom.
    let config = SimConfig::default();
    let data = simulate(&config);
    let seq = &data.sequence;
    let mut chi2 = Vec::new();
    for k in (0..seq.ground_truth.len() - 20).step_by(20) {
        let (xi, xj) = (&seq.ground_truth[k].state, &seq.ground_truth[k + 20].state);
        let params = PreintegrationParams {
            gravity: config.gravity,
            ..PreintegrationParams::with_noise(config.imu_noise)
        };
        let pre = ImuPreintegration::from_samples(&seq.imu[k..=k + 20], xi.bias, params).unwrap();
        let factor = ImuFactor::new(&pre).unwrap();
        let mut r = [0.0; 15];
        assert!(factor.evaluate(
            &[
                &xi.pose_block(),
                &xi.speed_bias_block(),
                &xj.pose_block(),
                &xj.speed_bias_block()
            ],
            &mut r,
            None
        ));
        chi2.push(r.iter().map(|v| v * v).sum::<f64>());
    }
    let mean = chi2.iter().sum::<f64>() / chi2.len() as f64;
    println!(
        "sim: mean whitened IMU residual at ground truth {mean:.2} over {} intervals",
        chi2.len()
    );
    assert!((mean / 15.0 - 1.0).abs() < 0.12, "{mean}");
}

#[test]
fn sim_observations_are_tracked_and_consistent() {
    let config = SimConfig {
        duration: 3.0,
        pixel_sigma: 0.0,
        ..Default::default()
    };
    let data = simulate(&config);
    let seq = &data.sequence;
    assert_eq!(seq.frames.len(), 61);
    let mut seen: HashMap<u64, usize> = HashMap::new();
    for f in &seq.frames {
        assert!(
            f.observations.len() > 40,
            "only {} features",
            f.observations.len()
        );
        let gt = data.ground_truth_at(f.t).unwrap();
        assert!((gt.t - f.t).abs() < 1e-12);
        let t_wc = gt.state.t_wb * config.t_bc;
        for o in &f.observations {
            *seen.entry(o.feature_id).or_default() += 1;
            let p_c = t_wc.inverse_transform_point(&data.landmarks[o.feature_id as usize]);
            assert!((p_c / p_c.z - o.point).norm() < 1e-12);
        }
    }
    let long_tracks = seen.values().filter(|n| **n >= 10).count();
    assert!(long_tracks > 50, "{long_tracks} tracks of ≥ 10 frames");
}

#[test]
fn sim_euroc_round_trip() {
    let config = SimConfig {
        duration: 0.5,
        ..Default::default()
    };
    let data = simulate(&config);
    let dir = std::env::temp_dir().join(format!("vins_sim_euroc_{}", std::process::id()));
    write_euroc(&dir, &data.sequence).unwrap();
    let back = read_euroc(&dir).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    let seq = &data.sequence;
    assert_eq!(back.time_origin_ns, seq.time_origin_ns);
    assert_eq!(back.imu.len(), seq.imu.len());
    for (a, b) in back.imu.iter().zip(&seq.imu) {
        assert_eq!(a.time, b.time);
        assert_eq!((a.accel, a.gyro), (b.accel, b.gyro));
    }
    assert_eq!(back.ground_truth.len(), seq.ground_truth.len());
    for (a, b) in back.ground_truth.iter().zip(&seq.ground_truth) {
        assert!((a.state.t_wb.translation - b.state.t_wb.translation).norm() < 1e-15);
        assert!(a.state.t_wb.rotation.angle_to(&b.state.t_wb.rotation) < 1e-12);
        assert_eq!(a.state.v_wb, b.state.v_wb);
        assert_eq!(a.state.bias.accel, b.state.bias.accel);
        assert_eq!(a.state.bias.gyro, b.state.bias.gyro);
    }
    assert_eq!(back.frame_times.len(), seq.frame_times.len());
    assert_eq!(back.frames.len(), seq.frames.len());
    for (a, b) in back.frames.iter().zip(&seq.frames) {
        assert!((a.t - b.t).abs() < 1e-9);
        assert_eq!(a.observations.len(), b.observations.len());
        for (oa, ob) in a.observations.iter().zip(&b.observations) {
            assert_eq!(oa.feature_id, ob.feature_id);
            assert_eq!(oa.uv, ob.uv);
            assert!((oa.point - ob.point).norm() < 1e-15);
            assert_eq!(oa.velocity, ob.velocity);
        }
    }
    assert_eq!(back.imu_noise, seq.imu_noise);
    let (Some(ca), Some(cb)) = (back.camera, seq.camera) else {
        panic!("camera calibration written and read");
    };
    assert_eq!(ca.camera, cb.camera);
    assert_eq!(ca.resolution, cb.resolution);
    assert!((ca.t_bc.translation - cb.t_bc.translation).norm() < 1e-15);
    assert!(ca.t_bc.rotation.angle_to(&cb.t_bc.rotation) < 1e-12);
}
