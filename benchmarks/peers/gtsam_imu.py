#!/usr/bin/env python3
"""GTSAM peer of the IMU preintegration bench (`cargo bench -p benchmarks --bench imu`).

Drives GTSAM 4.3's `PreintegratedImuMeasurements` (`pip install gtsam`) sample by sample, as a
new user would, on the real EuRoC V1_01_easy IMU stream, and prints one JSON object:

- `us_per_sample` (wall) and `cpu_us_per_sample` (process CPU time, what the Rust side's
  `imu_push_cpu_time_per_sample` reports): median over --repeats runs of the time of
  `integrateMeasurement` over 1-s windows (200 samples), per sample, including Python's call
  overhead;
- `windows`: for --windows windows of --window-s seconds between ground-truth states (end points
  linearly interpolated, as `ImuPreintegration::between` does), GTSAM's deltas
  (`deltaRij` as a rotation vector, `deltaPij`, `deltaVij`) and their errors against the
  deltas implied by the ground truth (`α = R_iᵀ(p_j − p_i − v_i T − ½ g T²)`,
  `β = R_iᵀ(v_j − v_i − g T)`, `γ = R_iᵀ R_j`), linearised at the ground-truth biases of state i;
- `rms`: RMS of those errors. The Rust side prints the same statistics in
  `factors/tests/imu_euroc.rs` (`imu_euroc_deltas_against_ground_truth`, run with --nocapture).

Timestamps are EuRoC's integer nanoseconds; dt is taken from integer differences. GTSAM integrates
each sample over the following interval (zero-order hold); ours uses the midpoint of both ends.

usage: gtsam_imu.py [--data DIR] [--windows N] [--window-s S] [--repeats R]
"""
import argparse
import json
import os
import statistics
import sys
import time

import numpy as np

import gtsam

G = 9.81
SIGMA_A, SIGMA_G = 2.0e-3, 1.6968e-4  # EuRoC imu0/sensor.yaml densities


def read_csv(path):
    rows = []
    with open(path) as f:
        for line in f:
            if line.startswith("#") or not line.strip():
                continue
            parts = line.strip().split(",")
            rows.append((int(parts[0]), [float(v) for v in parts[1:]]))
    return rows


def params():
    p = gtsam.PreintegrationParams.MakeSharedU(G)
    p.setAccelerometerCovariance(np.eye(3) * SIGMA_A**2)
    p.setGyroscopeCovariance(np.eye(3) * SIGMA_G**2)
    p.setIntegrationCovariance(np.eye(3) * 1e-8)
    return p


def window(imu_t, imu, t0, t1):
    """Samples covering [t0, t1] (ns), end points interpolated: list of (t_ns, acc, gyro)."""
    i0 = np.searchsorted(imu_t, t0, side="right") - 1
    i1 = np.searchsorted(imu_t, t1, side="left")
    if i0 < 0 or i1 >= len(imu_t):
        return None

    def interp(t, a, b):
        s = (t - imu_t[a]) / (imu_t[b] - imu_t[a]) if imu_t[b] > imu_t[a] else 0.0
        v = imu[a] + (imu[b] - imu[a]) * s
        return (t, v[3:6], v[0:3])

    out = [interp(t0, i0, i0 + 1)]
    for k in range(i0 + 1, i1):
        if imu_t[k] > t0:
            out.append((int(imu_t[k]), imu[k][3:6], imu[k][0:3]))
    out.append(interp(t1, i1 - 1, i1))
    return out


def integrate(pim, samples):
    for (t, acc, gyro), (t_next, _, _) in zip(samples, samples[1:]):
        pim.integrateMeasurement(acc, gyro, (t_next - t) * 1e-9)


def main():
    ap = argparse.ArgumentParser()
    here = os.path.dirname(os.path.abspath(__file__))
    ap.add_argument("--data", default=os.path.join(here, "../../../shared/data/vio/euroc_V1_01_easy_micro/mav0"))
    ap.add_argument("--windows", type=int, default=200)
    ap.add_argument("--window-s", type=float, default=1.0)
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args()
    imu_rows = read_csv(os.path.join(a.data, "imu0/data.csv"))
    gt_rows = read_csv(os.path.join(a.data, "state_groundtruth_estimate0/data.csv"))
    if len(imu_rows) < 400 or len(gt_rows) < 400:
        print("too few rows", file=sys.stderr)
        return 1
    imu_t = np.array([t for t, _ in imu_rows], dtype=np.int64)
    imu = np.array([v for _, v in imu_rows])
    p = params()

    # Timing: consecutive 1-s windows of raw samples, bias of the first ground-truth state.
    gt_bias = gt_rows[0][1]
    bias = gtsam.imuBias.ConstantBias(np.array(gt_bias[13:16]), np.array(gt_bias[10:13]))
    n = 200
    raw = [(int(imu_t[k]), imu[k][3:6].copy(), imu[k][0:3].copy()) for k in range(len(imu_t))]
    per_sample, cpu_per_sample = [], []
    for _ in range(a.repeats):
        total, cpu, count = 0.0, 0.0, 0
        for s in range(0, len(raw) - n - 1, n):
            pim = gtsam.PreintegratedImuMeasurements(p, bias)
            chunk = raw[s : s + n + 1]
            t_start, c_start = time.perf_counter(), time.process_time()
            integrate(pim, chunk)
            total += time.perf_counter() - t_start
            cpu += time.process_time() - c_start
            count += n
        per_sample.append(1e6 * total / count)
        cpu_per_sample.append(1e6 * cpu / count)

    # Accuracy: windows between ground-truth states, at the ground-truth biases.
    gt_dt = statistics.median(b[0] - a_[0] for a_, b in zip(gt_rows, gt_rows[1:])) * 1e-9
    step = max(1, int(round(a.window_s / gt_dt)))
    g = np.array([0.0, 0.0, -G])
    windows, errs = [], {"theta": [], "p": [], "v": []}
    k = 0
    while len(windows) < a.windows and k + step < len(gt_rows):
        (ti, vi), (tj, vj) = gt_rows[k], gt_rows[k + step]
        k += step
        if ti < imu_t[0] or tj > imu_t[-1]:
            continue
        samples = window(imu_t, imu, ti, tj)
        if samples is None:
            continue
        b = gtsam.imuBias.ConstantBias(np.array(vi[13:16]), np.array(vi[10:13]))
        pim = gtsam.PreintegratedImuMeasurements(p, b)
        integrate(pim, samples)
        T = (tj - ti) * 1e-9
        Ri = gtsam.Rot3.Quaternion(vi[3], vi[4], vi[5], vi[6])
        Rj = gtsam.Rot3.Quaternion(vj[3], vj[4], vj[5], vj[6])
        pi, pj = np.array(vi[0:3]), np.array(vj[0:3])
        veli, velj = np.array(vi[7:10]), np.array(vj[7:10])
        Rit = Ri.matrix().T
        alpha = Rit @ (pj - pi - veli * T - 0.5 * g * T * T)
        beta = Rit @ (velj - veli - g * T)
        gamma = Ri.between(Rj)
        dR = pim.deltaRij()
        e_theta = float(np.linalg.norm(gtsam.Rot3.Logmap(gamma.between(dR))))
        e_p = float(np.linalg.norm(pim.deltaPij() - alpha))
        e_v = float(np.linalg.norm(pim.deltaVij() - beta))
        errs["theta"].append(e_theta)
        errs["p"].append(e_p)
        errs["v"].append(e_v)
        if len(windows) < 3:
            windows.append({
                "t_start_ns": ti,
                "t_end_ns": tj,
                "delta_theta": gtsam.Rot3.Logmap(dR).tolist(),
                "delta_p": pim.deltaPij().tolist(),
                "delta_v": pim.deltaVij().tolist(),
                "error_theta": e_theta,
                "error_p": e_p,
                "error_v": e_v,
            })
        else:
            windows.append(None)
    rms = {key: float(np.sqrt(np.mean(np.square(v)))) for key, v in errs.items()}
    print(json.dumps({
        "peer": "gtsam",
        "samples": len(raw),
        "us_per_sample": statistics.median(per_sample),
        "us_per_sample_runs": per_sample,
        "cpu_us_per_sample": statistics.median(cpu_per_sample),
        "window_s": a.window_s,
        "num_windows": len(errs["p"]),
        "rms_error": rms,
        "first_windows": [w for w in windows if w is not None],
    }, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
