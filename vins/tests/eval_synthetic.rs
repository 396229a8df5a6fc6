//! Synthetic checks of the evaluation pipeline: known transforms are recovered to 1e-9, known
//! noise gives the expected RMSE, and association copes with offsets, gaps and rates.

use factorgraph::lie::{exp_so3, Se3};
use nalgebra::{UnitQuaternion, Vector3, Vector6};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use vins::eval::{
    evaluate, format_trajectory, parse_trajectory, Alignment, AlignmentMethod, AssociationOptions,
    EvalError, EvaluationOptions, Trajectory, TrajectoryFormat,
};

/// A 60 s figure-of-eight with climbs and turns, sampled at `rate` Hz from `t0`.
fn figure_eight(t0: f64, rate: f64, seconds: f64) -> Trajectory {
    let n = (seconds * rate) as usize;
    let mut stamps = Vec::with_capacity(n);
    let mut poses = Vec::with_capacity(n);
    for k in 0..n {
        let t = k as f64 / rate;
        let w = 2.0 * std::f64::consts::PI / 30.0;
        let p = Vector3::new(
            4.0 * (w * t).sin(),
            2.0 * (2.0 * w * t).sin(),
            1.0 + 0.5 * (0.5 * w * t).sin(),
        );
        let q = exp_so3(&Vector3::new(
            0.1 * (w * t).sin(),
            0.05 * (w * t).cos(),
            w * t,
        ));
        stamps.push(t0 + t);
        poses.push(Se3::new(q, p));
    }
    Trajectory::new(stamps, poses).unwrap_or_else(|e| panic!("{e}"))
}

fn options(method: AlignmentMethod) -> EvaluationOptions {
    let mut o = EvaluationOptions::default();
    o.alignment.method = method;
    o
}

fn run(
    reference: &Trajectory,
    estimate: &Trajectory,
    o: &EvaluationOptions,
) -> vins::eval::Evaluation {
    evaluate(reference, estimate, o).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn recovers_rigid_similarity_and_yaw_transforms_to_1e9() {
    let reference = figure_eight(1000.0, 20.0, 60.0);
    // The estimate lives in its own world frame: T_er = S⁻¹ applied to the reference.
    let cases = [
        (
            AlignmentMethod::Se3,
            Se3::exp(&Vector6::new(3.0, -1.0, 2.0, 0.4, -0.3, 2.2)),
            1.0,
        ),
        (
            AlignmentMethod::Sim3,
            Se3::exp(&Vector6::new(-2.0, 5.0, 0.5, -0.7, 0.2, 1.0)),
            0.37,
        ),
        (
            AlignmentMethod::PosYaw,
            Se3::new(
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 2.9),
                Vector3::new(1.0, 2.0, 3.0),
            ),
            1.0,
        ),
        (
            AlignmentMethod::FirstPose,
            Se3::exp(&Vector6::new(0.1, 0.2, 0.3, 1.0, 1.0, -1.0)),
            1.0,
        ),
    ];
    for (method, transform, scale) in cases {
        let s = Alignment {
            method,
            transform,
            scale,
            poses_used: 0,
        };
        // Estimate = S⁻¹ · reference, so that aligning it gives back S.
        let inverse = Alignment {
            method,
            transform: Se3::new(
                transform.rotation.inverse(),
                -(transform.rotation.inverse() * transform.translation) / scale,
            ),
            scale: 1.0 / scale,
            poses_used: 0,
        };
        let estimate = inverse.apply(&reference);
        let result = run(&reference, &estimate, &options(method));
        assert!((result.alignment.scale - s.scale).abs() < 1e-9, "{method}");
        assert!(
            result
                .alignment
                .transform
                .rotation
                .angle_to(&s.transform.rotation)
                < 1e-9,
            "{method}"
        );
        assert!(
            (result.alignment.transform.translation - s.transform.translation).norm() < 1e-9,
            "{method}"
        );
        assert!(
            result.ate.translation.max < 1e-9,
            "{method}: {}",
            result.ate.translation.max
        );
        assert!(
            result.ate.rotation.max < 1e-7,
            "{method}: {}",
            result.ate.rotation.max
        );
        let rpe = result.rpe.as_ref().unwrap_or_else(|| panic!("rpe"));
        assert!(
            rpe.translation.max < 1e-9 && rpe.rotation.max < 1e-6,
            "{method}"
        );
        assert_eq!(result.association.matched(), reference.len());
    }
}

#[test]
fn known_noise_gives_the_expected_rmse() {
    // Isotropic position noise σ per axis: E|e|² = 3σ², so the ATE RMSE → √3 σ.
    let reference = figure_eight(0.0, 100.0, 60.0);
    let sigma = 0.02;
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let normal = Normal::new(0.0, sigma).unwrap_or_else(|e| panic!("{e}"));
    let mut estimate = reference.clone();
    for p in &mut estimate.poses {
        p.translation += Vector3::new(
            normal.sample(&mut rng),
            normal.sample(&mut rng),
            normal.sample(&mut rng),
        );
    }
    let result = run(&reference, &estimate, &options(AlignmentMethod::None));
    let expected = 3.0f64.sqrt() * sigma;
    let rmse = result.ate.translation.rmse;
    // 6,000 samples: the RMSE's relative standard error is ≈ 1/√(2·3·6000) ≈ 0.5 %.
    assert!(
        (rmse - expected).abs() < 0.02 * expected,
        "{rmse} vs {expected}"
    );
    // SE(3) alignment can only lower it, and only a little for zero-mean noise.
    let aligned = run(&reference, &estimate, &options(AlignmentMethod::Se3));
    assert!(aligned.ate.translation.rmse <= rmse && aligned.ate.translation.rmse > 0.99 * rmse);
    // Consecutive-frame RPE of independent noise: the difference of two samples, √6 σ.
    let rpe = result
        .rpe
        .as_ref()
        .unwrap_or_else(|| panic!("rpe"))
        .translation
        .rmse;
    assert!(
        (rpe - 6.0f64.sqrt() * sigma).abs() < 0.03 * 6.0f64.sqrt() * sigma,
        "{rpe}"
    );
}

#[test]
fn association_handles_offsets_gaps_and_rates() {
    // Reference at 200 Hz, estimate at 20 Hz on a clock 0.5 s ahead (t_est = t_ref + 0.5),
    // with a 5 s gap in the reference.
    let mut reference = figure_eight(100.0, 200.0, 60.0);
    // Reference poses 3998 ..< 5000 (19.99 s ..< 25 s) are missing.
    let keep: Vec<usize> = (0..reference.len())
        .filter(|&k| !(3998..5000).contains(&k))
        .collect();
    reference = reference.select(&keep);
    let mut estimate = figure_eight(100.0, 20.0, 60.0);
    for t in &mut estimate.timestamps {
        *t += 0.5;
    }
    // Without the offset nothing lines up in time but the rates make stamps coincide: the
    // poses are paired 0.5 s apart, which shows up as a large error.
    let mut o = options(AlignmentMethod::None);
    let wrong = run(&reference, &estimate, &o);
    assert!(wrong.ate.translation.rmse > 0.1);
    o.association.time_offset = -0.5;
    let result = run(&reference, &estimate, &o);
    // 1200 estimate poses, 100 of them (20 s ..< 25 s) fall into the gap: the nearest
    // reference pose of the one at 20 s is 15 ms away.
    let matched = result.association.matched();
    assert_eq!(matched, 1200 - 100, "matched {matched}");
    assert!(
        result.ate.translation.max < 1e-9,
        "{}",
        result.ate.translation.max
    );

    // Jittered estimate stamps (±3 ms): nearest matching pairs poses up to 2.5 ms apart
    // (200 Hz grid); interpolation removes that error.
    let mut jittered = figure_eight(100.0, 20.0, 60.0);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let jitter = Normal::new(0.0, 0.001).unwrap_or_else(|e| panic!("{e}"));
    let full = figure_eight(100.0, 200.0, 60.0);
    for k in 0..jittered.len() {
        let dt: f64 = Distribution::<f64>::sample(&jitter, &mut rng).clamp(-0.003, 0.003);
        let t = jittered.timestamps[k] + dt;
        jittered.timestamps[k] = t;
        jittered.poses[k] = vins::eval::interpolate_at(&full, t).unwrap_or(jittered.poses[k]);
    }
    let nearest = run(&full, &jittered, &options(AlignmentMethod::None));
    let mut interp_options = options(AlignmentMethod::None);
    interp_options.association = AssociationOptions {
        interpolate: true,
        ..Default::default()
    };
    let interpolated = run(&full, &jittered, &interp_options);
    assert!(nearest.ate.translation.max > 1e-4);
    // The estimate was sampled with the same interpolation, so the error vanishes.
    assert!(
        interpolated.ate.translation.max < 1e-4,
        "{}",
        interpolated.ate.translation.max
    );
    assert!(interpolated.ate.translation.rmse < 0.1 * nearest.ate.translation.rmse);

    let far = AssociationOptions {
        time_offset: 1000.0,
        ..Default::default()
    };
    let mut o = options(AlignmentMethod::None);
    o.association = far;
    assert!(matches!(
        evaluate(&full, &jittered, &o),
        Err(EvalError::NoMatches { .. })
    ));
}

#[test]
fn files_round_trip_through_the_evaluation() {
    let reference = figure_eight(1403715273.0, 20.0, 10.0);
    for format in [
        TrajectoryFormat::Tum,
        TrajectoryFormat::EurocPose,
        TrajectoryFormat::RpgWithId,
        TrajectoryFormat::Kitti,
    ] {
        let text = format_trajectory(&reference, format).unwrap_or_else(|e| panic!("{e}"));
        let back = parse_trajectory(&text, None, std::path::Path::new("x"))
            .unwrap_or_else(|e| panic!("{e}"));
        let gt = if format == TrajectoryFormat::Kitti {
            Trajectory::from_poses(reference.poses.clone())
        } else {
            reference.clone()
        };
        let result = run(&gt, &back, &options(AlignmentMethod::None));
        assert_eq!(result.association.matched(), reference.len(), "{format}");
        assert!(result.ate.translation.max < 1e-12, "{format}");
    }
}
