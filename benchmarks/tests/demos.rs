//! The bundled demos reach their known answers; their cost functors' autodiff Jacobians agree
//! with numeric differentiation and with hand-written Jacobians.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use benchmarks::demos::{self, curve_fitting, localization_2d, powell, registration_3d};
use factorgraph::manifold::{QuaternionManifold, Se2Manifold};
use factorgraph::testing::check_cost_function_jacobians;
use factorgraph::{
    AutoDiffCostFunction, CostFunction, Manifold, NumericDiffCostFunction, NumericDiffMethod,
};

#[test]
fn powell_cost_below_1e_20() {
    let (x, summary) = powell::solve(&powell::tight_options(false)).unwrap();
    assert!(summary.final_cost < 1e-20, "{}", summary.full_report());
    assert!(x.iter().all(|v| v.abs() < 1e-4));
}

#[test]
fn curve_fit_plain_and_robust() {
    let clean = curve_fitting::generate_data(67, 0.0, 7);
    let fit = curve_fitting::fit(&clean, false, &demos::demo_options(false)).unwrap();
    assert!(
        (fit.m - 0.3).abs() < 0.02 && (fit.c - 0.1).abs() < 0.05,
        "{fit:?}"
    );
    let dirty = curve_fitting::generate_data(67, 0.3, 7);
    let plain = curve_fitting::fit(&dirty, false, &demos::demo_options(false)).unwrap();
    let robust = curve_fitting::fit(&dirty, true, &demos::demo_options(false)).unwrap();
    assert!(
        (robust.m - 0.3).abs() < 0.02 && (robust.c - 0.1).abs() < 0.05,
        "{robust:?}"
    );
    assert!(
        (plain.m - 0.3).abs() > 0.1,
        "outliers should pull plain least squares: {plain:?}"
    );
}

#[test]
fn localization_beats_dead_reckoning() {
    let result = localization_2d::solve(60, 3, &demos::demo_options(false)).unwrap();
    assert!(result.initial_rms > 0.5);
    assert!(result.final_rms < 0.1, "{result:?}");
}

#[test]
fn registration_recovers_the_transform() {
    let result = registration_3d::solve(500, 11, &demos::demo_options(false)).unwrap();
    assert!(
        result.rotation_error < 3e-3 && result.translation_error < 3e-3,
        "{result:?}"
    );
}

#[test]
fn demo_functors_autodiff_matches_numeric_and_analytic() {
    // Curve: analytic ∂r/∂m = −x e^{mx+c}, ∂r/∂c = −e^{mx+c}.
    let f = curve_fitting::ExponentialResidual { x: 1.3, y: 2.0 };
    let auto = AutoDiffCostFunction::<_, 2>::new(f);
    let numeric = NumericDiffCostFunction::new(f, NumericDiffMethod::Central);
    let (m, c) = ([0.4], [-0.2]);
    let params: [&[f64]; 2] = [&m, &c];
    for cost in [&auto as &dyn CostFunction, &numeric] {
        let report = check_cost_function_jacobians(cost, &[None, None], &params, 1e-7);
        assert!(report.ok, "{report}");
    }
    let mut r = [0.0];
    let (mut jm, mut jc) = ([0.0], [0.0]);
    auto.evaluate(
        &params,
        &mut r,
        Some(&mut [Some(&mut jm[..]), Some(&mut jc[..])]),
    );
    let e = (0.4f64 * 1.3 - 0.2).exp();
    assert!((jm[0] + 1.3 * e).abs() < 1e-12 && (jc[0] + e).abs() < 1e-12);

    // Range-bearing and odometry on SE(2) poses.
    let se2 = Se2Manifold::decoupled();
    let rb = AutoDiffCostFunction::<_, 3>::new(localization_2d::RangeBearing {
        landmark: [3.0, 4.0],
        range: 4.5,
        bearing: 0.3,
        sigma_range: 0.1,
        sigma_bearing: 0.02,
    });
    let pose = [0.5, -0.2, 0.7];
    let report = check_cost_function_jacobians(&rb, &[Some(&se2 as &dyn Manifold)], &[&pose], 1e-6);
    assert!(report.ok, "{report}");
    let odo = AutoDiffCostFunction::<_, 6>::new(localization_2d::Odometry {
        motion: [1.0, 0.1, 0.2],
        sigma_translation: 0.05,
        sigma_rotation: 0.02,
    });
    let pose2 = [1.4, 0.3, 0.95];
    let report = check_cost_function_jacobians(
        &odo,
        &[Some(&se2 as &dyn Manifold), Some(&se2)],
        &[&pose, &pose2],
        1e-6,
    );
    assert!(report.ok, "{report}");

    // Point-to-point with the rotation on the quaternion manifold.
    let q = QuaternionManifold::vins();
    let p2p = AutoDiffCostFunction::<_, 7>::new(registration_3d::PointToPoint {
        source: [0.3, -0.7, 0.2],
        target: [1.0, 0.5, -0.4],
    });
    let n = (1.0f64 + 0.04 + 0.09 + 0.01).sqrt();
    let quat = [0.2 / n, -0.3 / n, 0.1 / n, 1.0 / n];
    let t = [0.1, 0.2, 0.3];
    let report =
        check_cost_function_jacobians(&p2p, &[Some(&q as &dyn Manifold), None], &[&quat, &t], 1e-6);
    assert!(report.ok, "{report}");
}
