//! DLS PnP + reprojection refinement reaches the global minimum of the reprojection cost:
//! compared with many local refinements (Levenberg–Marquardt on the project's solver) from
//! random starts, on random scenes with n = 3…100 points and 0–2 px noise; and it is at least
//! as accurate as EPnP + Gauss–Newton.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use factorgraph::lie::Se3;
use nalgebra::{Matrix3, Rotation3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use vins::geometry::{
    dls_pnp_refined, epnp_refined, refine_pose, DlsOptions, PointObservation, RefineOptions,
};

fn zip(pw: &[Vector3<f64>], obs: &[Vector3<f64>]) -> Vec<PointObservation> {
    pw.iter().copied().zip(obs.iter().copied()).collect()
}

const FOCAL: f64 = 500.0;

/// Standard normal sample (the project's test helper).
fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    factorgraph::testing::gaussian(rng, 1.0)
}

fn random_rotation(rng: &mut ChaCha8Rng) -> Matrix3<f64> {
    let q = nalgebra::Quaternion::new(gauss(rng), gauss(rng), gauss(rng), gauss(rng));
    nalgebra::UnitQuaternion::from_quaternion(q)
        .to_rotation_matrix()
        .into_inner()
}

/// Points in the camera frame x, y ∈ [−2, 2], z ∈ [4, 8]; camera at a random orientation.
fn scene(
    rng: &mut ChaCha8Rng,
    n: usize,
    sigma_px: f64,
) -> (Se3, Vec<Vector3<f64>>, Vec<Vector3<f64>>) {
    let r = random_rotation(rng);
    let c = Vector3::new(gauss(rng), gauss(rng), gauss(rng));
    let cam = Se3::from_matrix_parts(r, -(r * c));
    let inv = cam.inverse();
    let mut pw = Vec::new();
    let mut obs = Vec::new();
    for _ in 0..n {
        let pc = Vector3::new(
            rng.random_range(-2.0..2.0),
            rng.random_range(-2.0..2.0),
            rng.random_range(4.0..8.0),
        );
        pw.push(inv.transform_point(&pc));
        let s = sigma_px / FOCAL;
        obs.push(Vector3::new(
            pc.x / pc.z + s * gauss(rng),
            pc.y / pc.z + s * gauss(rng),
            1.0,
        ));
    }
    (cam, pw, obs)
}

fn rot_err(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    Rotation3::from_matrix_unchecked(a.transpose() * b).angle()
}

fn se3_rotation(t: &Se3) -> Matrix3<f64> {
    t.rotation.to_rotation_matrix().into_inner()
}

#[test]
fn dls_refined_reaches_the_global_reprojection_minimum() {
    let mut rng = ChaCha8Rng::seed_from_u64(18);
    let refine = RefineOptions::default();
    for n in [3usize, 4, 5, 6, 10, 20, 50, 100] {
        for sigma_px in [0.0, 0.5, 1.0, 2.0] {
            for _ in 0..3 {
                let (_cam, pw, obs) = scene(&mut rng, n, sigma_px);
                let ours = dls_pnp_refined(&zip(&pw, &obs), &DlsOptions::default(), &refine, 4)
                    .unwrap_or_else(|e| panic!("n {n} σ {sigma_px}: {e}"));
                let mean_b: Vector3<f64> = obs
                    .iter()
                    .map(|o| o.normalize())
                    .sum::<Vector3<f64>>()
                    .normalize();
                let centroid: Vector3<f64> = pw.iter().sum::<Vector3<f64>>() / n as f64;
                let mut best_local = f64::INFINITY;
                for _ in 0..40 {
                    let r = random_rotation(&mut rng);
                    let start = Se3::from_matrix_parts(r, 6.0 * mean_b - r * centroid);
                    if let Ok(res) = refine_pose(&zip(&pw, &obs), &start, &refine) {
                        best_local = best_local.min(res.rms);
                    }
                }
                assert!(
                    ours.rms <= best_local * (1.0 + 1e-6) + 1e-12,
                    "n {n} σ {sigma_px}: ours {} px vs local {} px",
                    ours.rms * FOCAL,
                    best_local * FOCAL
                );
            }
        }
    }
}

#[test]
fn dls_refined_at_least_as_accurate_as_epnp_gauss_newton() {
    let mut rng = ChaCha8Rng::seed_from_u64(19);
    let refine = RefineOptions::default();
    for n in [6usize, 10, 30, 100] {
        let (mut ours_err, mut epnp_err) = (0.0, 0.0);
        let (mut ours_rms, mut epnp_rms) = (0.0, 0.0);
        for _ in 0..20 {
            let (cam, pw, obs) = scene(&mut rng, n, 2.0);
            let ours =
                dls_pnp_refined(&zip(&pw, &obs), &DlsOptions::default(), &refine, 4).unwrap();
            ours_err += rot_err(&se3_rotation(&ours.pose), &cam.rotation_matrix());
            ours_rms += ours.rms;
            match epnp_refined(&zip(&pw, &obs), &refine) {
                Ok(e) => {
                    epnp_err += rot_err(&e.pose.rotation_matrix(), &cam.rotation_matrix());
                    epnp_rms += e.rms;
                }
                Err(_) => {
                    epnp_err += std::f64::consts::PI;
                    epnp_rms += 1.0;
                }
            }
        }
        assert!(
            ours_rms <= epnp_rms * (1.0 + 1e-9),
            "n {n}: rms {ours_rms} vs {epnp_rms}"
        );
        assert!(
            ours_err <= epnp_err * (1.0 + 1e-6) + 1e-12,
            "n {n}: {ours_err} vs {epnp_err}"
        );
    }
}
