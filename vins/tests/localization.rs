//! Localisation from point features through the public API: ranges (2-D, 3-D, with the pose
//! from known moves), relative positions, and probabilistic ICP against point-to-point ICP.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use factorgraph::lie::{exp_so3, Se2, Se3};
use nalgebra::{Vector2, Vector3};
use vins::geometry::{
    disambiguate_pose_2d, localize_ranges_and_moves_3d, localize_relative_positions_3d,
    localize_relative_positions_kabsch, probabilistic_icp, trilaterate_3d, MixtureModel,
    ProbabilisticIcpOptions, RangeLocalizationOptions,
};

fn ranges(landmarks: &[Vector3<f64>], p: &Vector3<f64>) -> [f64; 3] {
    [0, 1, 2].map(|i| (landmarks[i] - p).norm())
}

#[test]
fn robot_pose_from_ranges_and_odometry() {
    // 2-D: two beacons, one move; the truth is among the (mirror) hypotheses.
    let beacons = [Vector2::new(0.0, 5.0), Vector2::new(6.0, 5.0)];
    let pose = Se2::new(1.0, 0.5, 0.4);
    let odometry = Se2::new(1.0, 0.2, -0.3);
    let next = pose.compose(&odometry);
    let r_t = beacons.map(|b| (b - pose.translation).norm());
    let r_t1 = beacons.map(|b| (b - next.translation).norm());
    let hyps = disambiguate_pose_2d(&beacons, r_t, r_t1, &odometry, &Default::default()).unwrap();
    assert!(hyps
        .iter()
        .any(|h| (h.pose.translation - pose.translation).norm() < 1e-9
            && (h.pose.angle - pose.angle).abs() < 1e-9));

    // 3-D: three beacons on the ceiling, two moves; keep the hypothesis below the ceiling.
    let lm = [
        Vector3::new(0.0, 0.0, 3.0),
        Vector3::new(4.0, 0.5, 3.2),
        Vector3::new(1.0, 5.0, 2.9),
    ];
    let t0 = Se3::new(
        exp_so3(&Vector3::new(0.1, -0.2, 1.0)),
        Vector3::new(1.0, 1.0, 0.5),
    );
    let moves = [
        Se3::new(
            exp_so3(&Vector3::new(0.0, 0.0, 0.3)),
            Vector3::new(0.8, 0.1, 0.0),
        ),
        Se3::new(
            exp_so3(&Vector3::new(0.0, 0.1, -0.2)),
            Vector3::new(0.2, 0.9, 0.1),
        ),
    ];
    let t1 = t0.compose(&moves[0]);
    let t2 = t1.compose(&moves[1]);
    let rg = [t0, t1, t2].map(|t| ranges(&lm, &t.translation));
    let hyps = localize_ranges_and_moves_3d(&lm, &rg, &moves, &RangeLocalizationOptions::default())
        .unwrap();
    let below = hyps.iter().find(|h| h.pose.translation.z < 2.9).unwrap();
    assert!((below.pose.translation - t0.translation).norm() < 1e-9);
    assert!(below.pose.rotation.angle_to(&t0.rotation) < 1e-9);

    // A fourth, off-plane beacon makes the fix unique (least squares on the solver).
    let mut lm4 = lm.to_vec();
    lm4.push(Vector3::new(2.0, 2.0, 0.0));
    let r4: Vec<f64> = lm4.iter().map(|l| (l - t0.translation).norm()).collect();
    let fix = trilaterate_3d(&lm4, &r4).unwrap();
    assert!((fix.position - t0.translation).norm() < 1e-9);
}

#[test]
fn pose_from_relative_positions_closed_form_and_kabsch() {
    let t_wb = Se3::new(
        exp_so3(&Vector3::new(-0.5, 2.0, 0.3)),
        Vector3::new(3.0, -1.0, 0.2),
    );
    let lm: Vec<Vector3<f64>> = (0..6)
        .map(|i| Vector3::new(i as f64, (i * i) as f64 * 0.3, (i as f64).sin()))
        .collect();
    let z: Vec<Vector3<f64>> = lm.iter().map(|l| t_wb.inverse().act(l)).collect();
    let a = localize_relative_positions_3d(&[lm[0], lm[1], lm[2]], &[z[0], z[1], z[2]]).unwrap();
    let b = localize_relative_positions_kabsch(&lm, &z).unwrap();
    for e in [a, b] {
        assert!((e.translation - t_wb.translation).norm() < 1e-9);
        assert!(e.rotation.angle_to(&t_wb.rotation) < 1e-9);
    }
}

#[test]
fn probabilistic_icp_registers_with_outliers_and_a_large_rotation() {
    // A curved sheet; the source is 70 of its points seen from T (50° rotation) plus 30
    // outliers.
    let model: Vec<Vector3<f64>> = (0..150)
        .map(|k| {
            let u = -1.0 + 2.0 * ((k * 37) % 150) as f64 / 150.0;
            let v = -0.6 + 1.2 * ((k * 61) % 150) as f64 / 150.0;
            Vector3::new(u, v, 0.3 * (2.0 * u).sin() * v)
        })
        .collect();
    let truth = Se3::new(
        exp_so3(
            &Vector3::new(0.5, -0.5, 0.4)
                .normalize()
                .scale(50f64.to_radians()),
        ),
        Vector3::new(0.1, 0.1, -0.1),
    );
    let inv = truth.inverse();
    let mut source: Vec<Vector3<f64>> = model.iter().take(70).map(|m| inv.act(m)).collect();
    for k in 0..30 {
        let f = k as f64;
        source.push(Vector3::new(
            (f * 0.37).sin(),
            (f * 0.71).cos(),
            (f * 1.3).sin() * 0.8,
        ));
    }
    let res = probabilistic_icp(
        &source,
        &MixtureModel::isotropic(&model).unwrap(),
        &Se3::identity(),
        &ProbabilisticIcpOptions {
            outlier_weight: 0.3,
            ..Default::default()
        },
    )
    .unwrap();
    assert!(
        res.transform
            .rotation
            .angle_to(&truth.rotation)
            .to_degrees()
            < 1.0
    );
    assert!((res.transform.translation - truth.translation).norm() < 0.02);
}
