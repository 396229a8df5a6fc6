//! A synthetic ground truth and a drifting, noisy, differently-framed estimate of it.

use factorgraph::lie::{exp_so3, Se3};
use nalgebra::{UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use vins::eval::Trajectory;

/// A ground truth of `reference_poses` poses at 200 Hz on a looping 3-D path, and an estimate of
/// `estimate_poses` poses at a tenth of the rate covering the same time span: expressed in a
/// yawed, shifted world frame, with a 0.5 % scale error, a slow drift and 1 cm noise
/// (seeded, deterministic).
pub fn synthetic_pair(
    reference_poses: usize,
    estimate_poses: usize,
    seed: u64,
) -> (Trajectory, Trajectory) {
    let rate = 200.0;
    let pose_at = |t: f64| {
        let w = 2.0 * std::f64::consts::PI / 40.0;
        let p = Vector3::new(
            6.0 * (w * t).sin(),
            3.0 * (2.0 * w * t).sin(),
            1.5 + 0.5 * (0.3 * w * t).sin(),
        );
        let q = exp_so3(&Vector3::new(
            0.1 * (3.0 * w * t).sin(),
            0.08 * (2.0 * w * t).cos(),
            w * t,
        ));
        Se3::new(q, p)
    };
    let t0 = 1_400_000_000.0;
    let ref_stamps: Vec<f64> = (0..reference_poses).map(|k| t0 + k as f64 / rate).collect();
    let reference = Trajectory {
        poses: ref_stamps.iter().map(|&t| pose_at(t - t0)).collect(),
        timestamps: ref_stamps,
        indexed: false,
    };
    let step = reference_poses
        .checked_div(estimate_poses)
        .unwrap_or(1)
        .max(1);
    let frame = Se3::new(
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.8),
        Vector3::new(2.0, -1.0, 0.3),
    );
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut noise = || -> f64 {
        let z: f64 = StandardNormal.sample(&mut rng);
        0.01 * z
    };
    let mut stamps = Vec::with_capacity(estimate_poses);
    let mut poses = Vec::with_capacity(estimate_poses);
    for k in 0..estimate_poses.min(reference_poses) {
        let i = k * step;
        let t = reference.timestamps[i] - t0;
        let truth = reference.poses[i];
        let drift = Vector3::new(0.002 * t, -0.001 * t, 0.0005 * t);
        let n = Vector3::new(noise(), noise(), noise());
        let p = truth.translation * 1.005 + drift + n;
        let q = truth.rotation * exp_so3(&Vector3::new(0.0, 0.0, 0.0002 * t));
        stamps.push(reference.timestamps[i] + 0.001);
        poses.push(frame.compose(&Se3::new(q, p)));
    }
    let estimate = Trajectory {
        timestamps: stamps,
        poses,
        indexed: false,
    };
    (reference, estimate)
}
