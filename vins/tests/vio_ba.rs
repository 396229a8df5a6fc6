//! A small visual-inertial bundle adjustment from the IMU and unit-sphere factors on simulated
//! data: 10 keyframes 0.3 s apart, first pose fixed, poses/velocities/biases/inverse depths
//! initialised away from the truth; recovers the states within the noise.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::HashMap;

use factorgraph::lie::Se3;
use factorgraph::manifold::Se3Manifold;
use factorgraph::testing::{gaussian, gaussian_vector3};
use factorgraph::{ParameterBlockId, Problem};
use factors::imu::{
    ImuBias, ImuFactor, ImuPreintegration, ImuState, PreintegrationParams,
    RelinearizationThresholds, SharedPreintegration,
};
use factors::vision::{sqrt_information_from_pixel_sigma, UnitSphereFactor};
use nalgebra::{UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use vins::sim::{simulate, SimConfig};

struct Errors {
    position: f64,
    rotation_deg: f64,
    velocity: f64,
    bias_accel: f64,
    bias_gyro: f64,
}

fn errors(estimates: &[ImuState], truth: &[ImuState]) -> Errors {
    let mut e = Errors {
        position: 0.0,
        rotation_deg: 0.0,
        velocity: 0.0,
        bias_accel: 0.0,
        bias_gyro: 0.0,
    };
    for (x, t) in estimates.iter().zip(truth) {
        e.position = e
            .position
            .max((x.t_wb.translation - t.t_wb.translation).norm());
        e.rotation_deg = e
            .rotation_deg
            .max(x.t_wb.rotation.angle_to(&t.t_wb.rotation).to_degrees());
        e.velocity = e.velocity.max((x.v_wb - t.v_wb).norm());
        e.bias_accel = e.bias_accel.max((x.bias.accel - t.bias.accel).norm());
        e.bias_gyro = e.bias_gyro.max((x.bias.gyro - t.bias.gyro).norm());
    }
    e
}

#[test]
fn vio_ba_recovers_poses_velocities_and_biases() {
    let config = SimConfig {
        duration: 3.0,
        ..Default::default()
    };
    let data = simulate(&config);
    let seq = &data.sequence;
    let stride = 6; // keyframes every 0.3 s
    let keyframes: Vec<usize> = (0..10).map(|k| k * stride).collect();
    let frame_imu = |f: usize| (seq.frames[f].t * config.imu_rate).round() as usize;
    let truth: Vec<ImuState> = keyframes
        .iter()
        .map(|&f| seq.ground_truth[frame_imu(f)].state)
        .collect();

    // Initial guess: truth perturbed, biases zero.
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let initial: Vec<ImuState> = truth
        .iter()
        .enumerate()
        .map(|(k, t)| {
            if k == 0 {
                return ImuState {
                    bias: ImuBias::zero(),
                    ..*t
                };
            }
            let p_wb = t.t_wb.translation + gaussian_vector3(&mut rng, 0.05);
            let q_wb = t.t_wb.rotation
                * UnitQuaternion::from_scaled_axis(gaussian_vector3(&mut rng, 0.02));
            ImuState::new(
                Se3::new(q_wb, p_wb),
                t.v_wb + gaussian_vector3(&mut rng, 0.1),
                ImuBias::zero(),
            )
        })
        .collect();

    let mut problem = Problem::new();
    let mut poses = Vec::new();
    let mut speed_biases = Vec::new();
    for x in &initial {
        poses.push(
            problem
                .add_parameter_block_on(&x.pose_block(), Se3Manifold::decoupled())
                .unwrap(),
        );
        speed_biases.push(problem.add_parameter_block(&x.speed_bias_block()));
    }
    problem.set_constant(poses[0]).unwrap();
    let t_bc = config.t_bc;
    let q = t_bc.rotation.quaternion();
    let p = t_bc.translation;
    let extrinsic = problem
        .add_parameter_block_on(
            &[p.x, p.y, p.z, q.i, q.j, q.k, q.w],
            Se3Manifold::decoupled(),
        )
        .unwrap();
    problem.set_constant(extrinsic).unwrap();

    // IMU factors, linearised at the initial (zero) biases, read through shared handles.
    let params = PreintegrationParams {
        gravity: config.gravity,
        ..PreintegrationParams::with_noise(config.imu_noise)
    };
    let mut preintegrations = Vec::new();
    for w in keyframes.windows(2) {
        let (a, b) = (frame_imu(w[0]), frame_imu(w[1]));
        let pre =
            ImuPreintegration::from_samples(&seq.imu[a..=b], ImuBias::zero(), params).unwrap();
        preintegrations.push(SharedPreintegration::new(pre).unwrap());
    }
    for (k, shared) in preintegrations.iter().enumerate() {
        problem
            .add_residual_block(
                ImuFactor::from_shared(shared.clone()),
                None,
                &[poses[k], speed_biases[k], poses[k + 1], speed_biases[k + 1]],
            )
            .unwrap();
    }

    // Features seen in ≥ 3 keyframes, anchored at the first, inverse depth from the truth ±10 %.
    let s = sqrt_information_from_pixel_sigma(config.camera.focal_length(), config.pixel_sigma);
    let mut tracks: HashMap<u64, Vec<(usize, Vector3<f64>)>> = HashMap::new();
    for (k, &f) in keyframes.iter().enumerate() {
        for o in &seq.frames[f].observations {
            tracks.entry(o.feature_id).or_default().push((k, o.point));
        }
    }
    let mut ids: Vec<u64> = tracks
        .iter()
        .filter(|(_, obs)| obs.len() >= 3)
        .map(|(id, _)| *id)
        .collect();
    ids.sort_unstable();
    let mut depth_blocks: Vec<(ParameterBlockId, f64)> = Vec::new();
    let mut num_visual = 0;
    for id in &ids {
        let obs = &tracks[id];
        let (k0, ray0) = obs[0];
        let x0 = &truth[k0];
        let t_wc = x0.t_wb * t_bc;
        let z = t_wc
            .inverse_transform_point(&data.landmarks[*id as usize])
            .z;
        let noise = gaussian(&mut rng, 1.0);
        let lambda0 = (1.0 / z) * (1.0 + 0.1 * noise);
        let block = problem.add_parameter_block(&[lambda0]);
        depth_blocks.push((block, 1.0 / z));
        for &(k, ray) in &obs[1..] {
            problem
                .add_residual_block(
                    UnitSphereFactor::new(ray0, ray, s),
                    None,
                    &[poses[k0], poses[k], extrinsic, block],
                )
                .unwrap();
            num_visual += 1;
        }
    }

    let read_states = |problem: &Problem| -> Vec<ImuState> {
        poses
            .iter()
            .zip(&speed_biases)
            .filter_map(|(p, b)| {
                ImuState::from_blocks(
                    problem.parameter_values(*p).ok()?,
                    problem.parameter_values(*b).ok()?,
                )
            })
            .collect()
    };
    let before = errors(&read_states(&problem), &truth);
    let options = solvers::Options {
        max_iterations: 30,
        num_threads: 2,
        ..Default::default()
    };
    let summary = solvers::solve(&mut problem, &options).unwrap();
    // Re-linearise the IMU factors at the estimated biases (they moved past the threshold) in
    // place, and solve again.
    let estimated = read_states(&problem);
    let thresholds = RelinearizationThresholds {
        accel: 1e-3,
        gyro: 1e-4,
    };
    for (k, shared) in preintegrations.iter().enumerate() {
        assert!(shared.update_bias(&estimated[k].bias, &thresholds).unwrap());
    }
    let summary2 = solvers::solve(&mut problem, &options).unwrap();
    let after = errors(&read_states(&problem), &truth);
    let mut depth_errors: Vec<f64> = depth_blocks
        .iter()
        .map(|(b, truth)| (problem.parameter_values(*b).unwrap()[0] / truth - 1.0).abs())
        .collect();
    depth_errors.sort_by(f64::total_cmp);
    let depth_error = depth_errors[depth_errors.len() / 2];
    println!(
        "VIO BA: {} features, {} visual + {} IMU residuals; cost {:.3e} -> {:.3e} -> {:.3e} ({} + {} iterations)",
        ids.len(),
        num_visual,
        preintegrations.len(),
        summary.initial_cost,
        summary.final_cost,
        summary2.final_cost,
        summary.iterations.len(),
        summary2.iterations.len()
    );
    for (name, e) in [("before", &before), ("after", &after)] {
        println!(
            "  {name:6}: max position {:.4} m, rotation {:.4} deg, velocity {:.4} m/s, b_a {:.4} m/s², b_g {:.5} rad/s",
            e.position, e.rotation_deg, e.velocity, e.bias_accel, e.bias_gyro
        );
    }
    println!("  median relative inverse-depth error {depth_error:.4}");
    // The anchor observation's noise is not modelled (as in VINS-Mono), so the visual residuals
    // carry about twice the nominal variance: the final cost is near the number of residuals
    // rather than half of it.
    let m = (2 * num_visual + 15 * preintegrations.len()) as f64;
    assert!(
        summary2.final_cost < m,
        "final cost {} for {m} residuals",
        summary2.final_cost
    );
    assert!(
        after.position < 0.04 && after.position < 0.3 * before.position,
        "position {}",
        after.position
    );
    assert!(after.rotation_deg < 0.2, "rotation {}", after.rotation_deg);
    assert!(after.velocity < 0.04, "velocity {}", after.velocity);
    assert!(after.bias_gyro < 1.5e-3, "b_g {}", after.bias_gyro);
    assert!(after.bias_accel < 0.05, "b_a {}", after.bias_accel);
    assert!(depth_error < 0.05, "inverse depth {depth_error}");
}
