"""Built-in factors (gradient-checked), BAL and g2o I/O, and agreement with the Rust runners."""
import numpy as np
import pytest

import factorgraph as fg
from conftest import run_json, runner

SE3 = fg.Manifold.se3()
SE2 = fg.Manifold.se2()


def random_pose(rng):
    q = rng.standard_normal(4)
    q /= np.linalg.norm(q)
    return np.concatenate([rng.standard_normal(3), q])


def test_pose_edges_and_priors_are_gradient_checked():
    rng = np.random.default_rng(3)
    info6 = np.diag([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    for retraction in ["group", "decoupled"]:
        m = fg.Manifold.se3(retraction)
        e = fg.relative_pose3_edge(random_pose(rng), info6, retraction=retraction)
        assert e.check_jacobians([random_pose(rng), random_pose(rng)], [m, m])["ok"]
        pr = fg.pose_prior3(random_pose(rng), info6, retraction=retraction)
        assert pr.check_jacobians([random_pose(rng)], [m])["ok"]
        m2 = fg.Manifold.se2(retraction)
        e2 = fg.relative_pose2_edge([0.3, -0.2, 0.4], np.diag([1.0, 2.0, 3.0]), retraction=retraction)
        assert e2.check_jacobians([[1.0, 2.0, 0.1], [0.5, 1.0, -0.3]], [m2, m2])["ok"]
        p2 = fg.pose_prior2([0.3, -0.2, 0.4], np.eye(3), retraction=retraction)
        assert p2.check_jacobians([[1.0, 2.0, 0.1]], [m2])["ok"]
    four = fg.four_dof_edge([1.0, 0.2, 0.0], 0.3, 0.01, -0.02, kind="loop_closure")
    r = four.check_jacobians([[0.1, 0.2, 0.3, 0.4], [1.0, 0.5, 0.2, 0.9]], tolerance=1e-5)
    assert r["ok"], r["message"]
    assert fg.four_dof_edge([1.0, 0.2, 0.0], 0.3, 0.01, -0.02).num_residuals == 4


def test_vision_factors_are_gradient_checked():
    rng = np.random.default_rng(5)
    ident = np.array([0, 0, 0, 0, 0, 0, 1.0])
    pose_i = ident.copy()
    pose_j = np.array([0.2, 0.0, 0.0, 0, 0, 0, 1.0])
    ext = np.array([0.01, 0.02, 0.0, 0, 0, 0, 1.0])
    inv_depth = np.array([0.25])
    euc1 = fg.Manifold.euclidean(1)
    f = fg.unit_sphere_factor([0.1, -0.05, 1.0], [0.05, -0.05, 1.0], 300.0)
    assert f.tangent_sizes == [6, 6, 6, 1]
    r = f.check_jacobians([pose_i, pose_j, ext, inv_depth], [SE3, SE3, SE3, euc1])
    assert r["ok"], r["message"]
    ftd = fg.unit_sphere_td_factor([0.1, -0.05, 1.0], [0.05, -0.05, 1.0], [0.01, 0, 0], [0.0, 0.01, 0],
                                   0.0, 0.0, 300.0)
    r = ftd.check_jacobians([pose_i, pose_j, ext, inv_depth, np.array([0.001])],
                            [SE3, SE3, SE3, euc1, euc1])
    assert r["ok"], r["message"]
    cam = (460.0, 460.0, 320.0, 240.0)
    pf = fg.pinhole_factor(cam, [330.0, 250.0], [310.0, 251.0], 1.5)
    r = pf.check_jacobians([pose_i, pose_j, ext, inv_depth], [SE3, SE3, SE3, euc1])
    assert r["ok"], r["message"]
    lf = fg.pinhole_landmark_factor(cam, [330.0, 250.0], 1.5)
    r = lf.check_jacobians([pose_i, ext, np.array([0.1, 0.2, 4.0])], [SE3, SE3, None])
    assert r["ok"], r["message"]
    del rng


def test_snavely_factor_and_bal_problem_agree(dubrovnik):
    bal = fg.read_bal(dubrovnik)
    assert (bal.num_cameras, bal.num_points, bal.num_observations) == (3, 7, 19)
    cams, pts, (ci, pi, xy) = bal.cameras, bal.points, bal.observations
    assert cams.shape == (3, 9) and pts.shape == (7, 3) and xy.shape == (19, 2)
    f = fg.snavely_reprojection(xy[0])
    r = f.evaluate([cams[ci[0]], pts[pi[0]]])
    total = 0.0
    for k in range(len(xy)):
        total += 0.5 * float(np.sum(fg.snavely_reprojection(xy[k]).evaluate([cams[ci[k]], pts[pi[k]]]) ** 2))
    assert total == pytest.approx(bal.cost(), rel=1e-12)
    assert r.shape == (2,)
    assert f.check_jacobians([cams[ci[0]], pts[pi[0]]], tolerance=1e-5)["ok"]


def test_bal_from_python_matches_rust_runner(dubrovnik, tmp_path):
    bal = fg.read_bal(dubrovnik)
    problem, cameras, points = bal.build_problem()
    s = fg.solve(problem, fg.SolverOptions(max_iterations=50, linear_solver="sparse-schur"))
    rust = run_json([runner("bal"), dubrovnik, "--max-iterations", "50"], tmp_path)
    assert s.final_cost == pytest.approx(rust["final_cost"], rel=1e-9)
    assert s.num_iterations == rust["iterations"]
    bal.update_from_problem(problem, cameras, points)
    assert bal.cost() == pytest.approx(s.final_cost, rel=1e-9)
    out = tmp_path / "out.txt"
    bal.write(out)
    again = fg.read_bal(out)
    np.testing.assert_allclose(again.points, bal.points, rtol=1e-12)
    # A robust loss and the autodiff residual build too.
    p2, _, _ = bal.build_problem(loss=fg.Loss.huber(1.0), autodiff=True)
    assert p2.num_residual_blocks == 19


def test_pose_graph_from_python_matches_rust_runner(intel, tmp_path):
    g = fg.read_g2o(intel)
    assert g.dimension == 2 and g.num_edges > 1000
    built = g.build_problem()
    # The runner's Levenberg-Marquardt schedule for pose graphs (--max-radius-increase 10).
    s = fg.solve(built.problem, fg.SolverOptions(max_iterations=100, max_radius_increase=10.0))
    rust = run_json([runner("pose-graph"), intel], tmp_path)
    assert s.initial_cost == pytest.approx(rust["initial_cost"], rel=1e-12)
    assert s.final_cost == pytest.approx(rust["final_cost"], rel=1e-9)
    assert s.num_iterations == rust["iterations"]
    values = built.values()
    assert len(values) == len(g.node_ids())
    assert g.g2o_cost(values) == pytest.approx(rust["final_g2o_cost"], rel=1e-9)
    # Write and read back the optimised graph.
    out = tmp_path / "opt.g2o"
    g.with_values(values).write(out)
    again = fg.read_g2o(out)
    assert again.num_edges == g.num_edges
    assert again.g2o_cost(again.initial_values()) == pytest.approx(s.final_cost, rel=1e-6)
    assert fg.parse_g2o(g.to_g2o()).num_edges == g.num_edges
    assert g.initial_values("odometry") is not None
    assert len(g.edges()) == g.num_edges


def test_small_se3_pose_graph_built_by_hand():
    # A square loop with noisy odometry; first pose fixed by a prior.
    rng = np.random.default_rng(0)
    truth = [np.array([x, y, 0.0, 0, 0, 0, 1.0]) for x, y in [(0, 0), (1, 0), (1, 1), (0, 1)]]
    p = fg.Problem()
    ids = [p.add_parameter_block(t + np.r_[0.05 * rng.standard_normal(3), 0, 0, 0, 0], SE3)
           for t in truth]
    for i in range(4):
        a, b = truth[i], truth[(i + 1) % 4]
        meas = np.r_[b[:3] - a[:3], 0, 0, 0, 1.0]
        p.add_residual_block(fg.relative_pose3_edge(meas, np.eye(6) * 100), [ids[i], ids[(i + 1) % 4]])
    p.add_residual_block(fg.pose_prior3(truth[0], np.eye(6) * 1e4), [ids[0]])
    s = fg.solve(p, fg.SolverOptions(max_iterations=50))
    assert s.final_cost < 1e-10
    for i, t in zip(ids, truth):
        np.testing.assert_allclose(p.values(i)[:3], t[:3], atol=1e-6)
    c = fg.covariance(p, [ids[1]])
    assert c.block(ids[1]).shape == (6, 6)


def test_imu_preintegration_and_factor():
    n = 201
    t = np.linspace(0.0, 1.0, n)
    g = 9.81
    accel = np.tile([0.1, 0.0, g], (n, 1))   # specific force: gravity plus 0.1 m/s² in x
    gyro = np.tile([0.0, 0.0, 0.2], (n, 1))
    pre = fg.ImuPreintegration(t, accel, gyro, params={"gravity": [0.0, 0.0, -g]})
    assert pre.sum_dt == pytest.approx(1.0)
    assert pre.covariance.shape == (15, 15)
    assert pre.delta_rotation.shape == (4,)
    pose_i = np.array([0, 0, 0, 0, 0, 0, 1.0])
    sb_i = np.zeros(9)
    pose_j, sb_j = pre.predict(pose_i, sb_i)
    f = fg.imu_factor(pre)
    assert f.num_residuals == 15 and f.parameter_block_sizes == [7, 9, 7, 9]
    r = f.evaluate([pose_i, sb_i, pose_j, sb_j])
    assert np.max(np.abs(r)) < 1e-6
    # Gradient check away from the prediction.
    rng = np.random.default_rng(2)
    euc9 = fg.Manifold.euclidean(9)
    sb_j2 = sb_j + 0.01 * rng.standard_normal(9)
    rep = f.check_jacobians([pose_i, sb_i, pose_j, sb_j2],
                            [fg.Manifold.se3("decoupled"), euc9, fg.Manifold.se3("decoupled"), euc9],
                            tolerance=1e-4)
    assert rep["ok"], rep["message"]
    with pytest.raises(fg.FactorGraphError):
        fg.ImuPreintegration(t[:1], accel[:1], gyro[:1])
