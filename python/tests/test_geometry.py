"""Geometry solvers and trajectory evaluation."""
import numpy as np
import pytest

import factorgraph as fg


def rot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def quat_z(a):
    return np.array([0, 0, np.sin(a / 2), np.cos(a / 2)])


def scene(seed=0, n=40):
    rng = np.random.default_rng(seed)
    return rng.uniform([-2, -2, 4], [2, 2, 8], size=(n, 3))


def test_pnp_and_pnp_ransac():
    pts = scene()
    r = rot_z(0.1)
    t = np.array([0.1, -0.2, 0.3])
    pc = pts @ r.T + t
    obs = pc / pc[:, 2:3]
    pose = fg.epnp(pts, obs)
    np.testing.assert_allclose(pose[:3], t, atol=1e-8)
    np.testing.assert_allclose(np.abs(pose[3:]), np.abs(quat_z(0.1)), atol=1e-8)
    assert any(np.allclose(p[:3], t, atol=1e-6) for p in fg.p3p(pts[:3], obs[:3] / np.linalg.norm(obs[:3], axis=1, keepdims=True)))
    obs_bad = obs.copy()
    obs_bad[:8, :2] += 0.3  # outliers
    res = fg.pnp_ransac(pts, obs_bad, threshold=1e-3, seed=1)
    assert res["num_inliers"] >= 32 and not res["inliers"][:8].any()
    np.testing.assert_allclose(res["pose"][:3], t, atol=1e-6)


def test_essential_and_recover_pose():
    pts = scene(1)
    r = rot_z(0.05)
    t = np.array([1.0, 0.1, 0.0])
    x1 = pts / pts[:, 2:3]
    p2 = pts @ r.T + t
    x2 = p2 / p2[:, 2:3]
    es = fg.essential_five_point(x1[:5], x2[:5])
    assert len(es) >= 1
    assert min(abs(float(x2[10] @ e @ x1[10])) for e in es) < 1e-8
    res = fg.essential_ransac(x1, x2, threshold=1e-4, seed=2)
    assert res["num_inliers"] == len(pts)
    rp = fg.recover_pose(res["E"], x1, x2)
    tn = t / np.linalg.norm(t)
    np.testing.assert_allclose(rp["pose"][:3] / np.linalg.norm(rp["pose"][:3]), tn, atol=1e-6)
    assert rp["num_in_front"] == len(pts)
    e8 = fg.essential_8point(x1, x2)
    e_true = fg.essential_from_pose(np.r_[t, quat_z(0.05)])
    e8n = e8 / np.linalg.norm(e8)
    etn = e_true / np.linalg.norm(e_true)
    assert min(np.linalg.norm(e8n - etn), np.linalg.norm(e8n + etn)) < 1e-6


def test_two_view_ransac_homography_and_fundamental():
    rng = np.random.default_rng(4)
    h = np.array([[1.1, 0.05, 10.0], [-0.03, 0.95, -5.0], [1e-4, 2e-4, 1.0]])
    x1 = rng.uniform(0, 640, size=(60, 2))
    xh = np.c_[x1, np.ones(60)] @ h.T
    x2 = xh[:, :2] / xh[:, 2:3]
    x2[:6] += 40.0  # outliers
    res = fg.two_view_ransac("homography", x1, x2, threshold=1.0, seed=3)
    assert res["num_inliers"] == 54 and not res["inliers"][:6].any()
    est = res["model"] / res["model"][2, 2]
    np.testing.assert_allclose(est, h, rtol=1e-5, atol=1e-7)
    # Fundamental matrix of a general 3-D scene seen by two pinhole cameras.
    k = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    pts = scene(5, 60)
    r, t = rot_z(0.05), np.array([1.0, 0.2, 0.1])
    p1 = pts @ k.T
    p2 = (pts @ r.T + t) @ k.T
    u1, u2 = p1[:, :2] / p1[:, 2:3], p2[:, :2] / p2[:, 2:3]
    res = fg.two_view_ransac("fundamental", u1, u2, threshold=0.5, seed=1)
    assert res["num_inliers"] == 60
    f = res["model"]
    assert max(abs(np.r_[b, 1.0] @ f @ np.r_[a, 1.0]) for a, b in zip(u1, u2)) < 1e-6 * np.linalg.norm(f) * 640**2
    with pytest.raises(fg.FactorGraphError):
        fg.two_view_ransac("affine", u1, u2, threshold=0.5)


def test_triangulate_umeyama_icp():
    X = np.array([0.3, -0.2, 5.0])
    poses = [np.array([0, 0, 0, 0, 0, 0, 1.0]), np.array([-1.0, 0, 0, 0, 0, 0, 1.0])]
    obs = []
    for p in poses:
        pc = X + p[:3]
        obs.append(pc / pc[2])
    np.testing.assert_allclose(fg.triangulate(poses, np.array(obs)), X, atol=1e-9)
    src = scene(2, 60)
    r = rot_z(0.2)
    t = np.array([0.5, 0.1, -0.2])
    dst = 2.0 * src @ r.T + t
    u = fg.umeyama(src, dst, with_scale=True)
    assert u["scale"] == pytest.approx(2.0)
    np.testing.assert_allclose(u["rotation_matrix"], r, atol=1e-10)
    np.testing.assert_allclose(u["translation"], t, atol=1e-10)
    dst_rigid = src @ rot_z(0.02).T + np.array([0.01, 0.0, 0.0])
    res = fg.icp(src, dst_rigid)
    assert res["converged"] and res["rms"] < 1e-6
    np.testing.assert_allclose(res["transform"][:3], [0.01, 0, 0], atol=1e-6)


def test_evaluate_trajectory():
    n = 100
    times = np.linspace(0, 10, n)
    poses = np.zeros((n, 7))
    poses[:, 0] = np.cos(times)
    poses[:, 1] = np.sin(times)
    poses[:, 6] = 1.0
    est = poses.copy()
    est[:, 0] += 0.01  # constant offset: removed by SE(3) alignment
    res = fg.evaluate_trajectory(times, poses, times, est)
    assert res["num_matches"] == n
    assert res["ate"]["translation"]["rmse"] < 1e-9
    assert res["path_length_m"] == pytest.approx(10.0, rel=1e-2)
    res2 = fg.evaluate_trajectory(times, poses, times, est, alignment={"method": "none"})
    assert res2["ate"]["translation"]["rmse"] == pytest.approx(0.01, rel=1e-6)
    with pytest.raises(fg.FactorGraphError):
        fg.evaluate_trajectory(times, poses, times, est, alignment={"method": "Nope"})


def test_calibrate_camera_on_committed_corners():
    import pathlib
    path = pathlib.Path(__file__).resolve().parents[2] / "data" / "calib" / "opencv_left_corners.txt"
    res = fg.calibrate_camera(path)
    assert res["model"] and len(res["intrinsics"]) == len(res["intrinsic_names"])
    assert res["rms_px"] < 1.0 and res["rms_px"] <= res["initial_rms_px"]
    assert len(res["views"]) >= 10
    with pytest.raises(fg.FactorGraphError):
        fg.calibrate_camera(path, model="NoSuchModel")
