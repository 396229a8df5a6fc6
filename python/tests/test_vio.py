"""The visual-inertial estimator from Python: a simulated EuRoC folder run as the `vio` runner
runs it, the streaming `Estimator` fed the same data (same poses), and the real EuRoC excerpt
of ../shared/data (skipped when absent)."""
import subprocess

import numpy as np
import pytest

import factorgraph as fg

from conftest import ROOT, run_json, runner

SHARED_V101 = ROOT.parent / "shared" / "data" / "vio" / "euroc_V1_01_easy_micro"


# No wall-time budget per window solve (VINS-Mono's max_solver_time, 0.04 s by default): the
# results then do not depend on the machine's load, and the folder run and the streaming run
# agree to round-off.
DETERMINISTIC = dict(threads=1, max_solver_time=1e9)


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    folder = tmp_path_factory.mktemp("sim_euroc")
    frames = fg.simulate_euroc(folder, duration=10.0, seed=3)
    assert frames == 201  # 0 … 10 s at 20 Hz, both ends
    return folder


@pytest.fixture(scope="module")
def folder_run(simulated):
    # VINS-Mono's IMU noise values: the EuRoC defaults, as the streaming Estimator() below.
    return fg.run_vio(simulated, vins_mono_noise=True, **DETERMINISTIC)


def test_run_vio_on_a_simulated_folder(folder_run):
    traj, report = folder_run
    assert traj.ndim == 2 and traj.shape[1] == 8 and traj.shape[0] > 100
    assert np.all(np.diff(traj[:, 0]) > 0)
    np.testing.assert_allclose(np.linalg.norm(traj[:, 4:], axis=1), 1.0, atol=1e-12)
    for key in ["sequence", "frames", "resets", "ate_se3_rmse_m", "scale_error",
                "realtime_factor", "mean_solve_ms"]:
        assert key in report, key
    assert report["frames"] == 201
    assert report["resets"] == 0
    assert report["poses"] == traj.shape[0]
    # Measured 0.32 m on these 10 s (VINS-Mono noise values; 0.11-0.14 m on 12 s with the
    # simulator's densities): a bound on the binding, not a target of the estimator.
    assert report["ate_se3_rmse_m"] < 0.6, report["ate_se3_rmse_m"]


def test_run_vio_reports_the_vio_runner_keys(simulated, folder_run, tmp_path):
    ours = run_json([runner("vio"), simulated, "--threads", "1", "--vins-mono-noise"], tmp_path)
    _, report = folder_run
    assert set(report) == set(ours)
    assert report["frames"] == ours["frames"] and report["imu_samples"] == ours["imu_samples"]
    # (The runner keeps the 0.04 s solve budget: its numbers depend on the load, not compared.)
    assert report["simulated_tracks"] is False and ours["simulated_tracks"] is False


def test_run_vio_publish_rate_matches_the_runner(simulated, tmp_path):
    # VINS-Mono's freq rule at 10 Hz on the 20 Hz camera: about every other frame.
    _, report = fg.run_vio(simulated, rate=10.0, vins_mono_noise=True, **DETERMINISTIC)
    ours = run_json([runner("vio"), simulated, "--threads", "1", "--vins-mono-noise",
                     "--rate", "10"], tmp_path)
    assert report["publish_rate_hz"] == 10.0 == ours["publish_rate_hz"]
    assert report["frames"] == ours["frames"]
    assert 95 <= report["frames"] <= 105, report["frames"]
    with pytest.raises(fg.FactorGraphError):
        fg.run_vio(simulated, rate=-1.0)


def test_streaming_estimator_gives_the_folder_run(simulated, folder_run):
    traj, _ = folder_run
    seq = fg.read_euroc_sequence(simulated)
    imu, frames = seq["imu"], seq["frames"]
    assert imu.shape[1] == 7 and len(frames) == 201 and seq["ground_truth"].shape[1] == 17
    est = fg.Estimator(t_bc=seq["t_bc"], **DETERMINISTIC)
    assert est.latest_state is None
    poses, k = [], 0
    for f in frames:
        # As the runner: every IMU sample up to and including the first at or after t.
        while k < len(imu):
            est.push_imu(imu[k, 0], imu[k, 1:4], imu[k, 4:7])
            k += 1
            if imu[k - 1, 0] >= f["t"]:
                break
        out = est.push_frame(f["t"], f["ids"], f["points"], uv=f["uv"], velocity=f["velocity"])
        assert out["tracking"] == (out["state"] is not None)
        if out["tracking"]:
            poses.append(np.concatenate([[f["t"]], out["state"][:7]]))
    assert est.status == "tracking"
    poses = np.array(poses)
    assert poses.shape == traj.shape
    np.testing.assert_allclose(poses, traj, rtol=0, atol=1e-9)
    np.testing.assert_allclose(est.latest_state[:7], traj[-1, 1:], atol=1e-9)
    states = est.window_states()
    assert states.shape[1] == 17 and states.shape[0] >= 2
    assert len(est.extrinsic) == 7
    assert isinstance(est.drain_events(), list)


def test_estimator_input_errors():
    est = fg.Estimator()
    with pytest.raises(fg.FactorGraphError, match="differ in length"):
        est.push_frame(0.0, [1, 2], np.zeros((3, 3)))
    with pytest.raises(fg.FactorGraphError, match="7 columns"):
        est.push_imu_batch(np.zeros((4, 6)))
    assert est.push_imu_batch(np.zeros((0, 7))) == 0
    with pytest.raises(fg.FactorGraphError, match="imu0/data.csv"):
        fg.run_vio("/nonexistent/euroc")
    with pytest.raises(fg.FactorGraphError, match="unknown option"):
        fg.Estimator(no_such_option=1)
    with pytest.raises(fg.FactorGraphError, match="duration"):
        fg.simulate_euroc("/tmp/unused", duration=0.0)


def test_run_vio_on_real_euroc_imu_with_simulated_tracks():
    if not SHARED_V101.exists():
        pytest.skip(f"{SHARED_V101} absent (../shared/data)")
    traj, report = fg.run_vio(SHARED_V101, simulate_tracks=True, time_range=(3.0, 13.0),
                              **DETERMINISTIC)
    assert report["simulated_tracks"] is True
    assert traj.shape[1] == 8 and traj.shape[0] > 50
    assert report["ate_se3_rmse_m"] < 0.5, report["ate_se3_rmse_m"]
