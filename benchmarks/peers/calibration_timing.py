#!/usr/bin/env python3
"""Calibration time, RMS and parameter agreement: our `calibrate` runner against OpenCV's
`cv2.calibrateCameraExtended`, on the same corner file, same model (fx fy cx cy k1 k2 p1 p2 k3).

The two are run alternately in one loop (ours, OpenCV, ours, OpenCV, ...), so that a change of
the machine's load hits both; every round gives one paired ratio ours/OpenCV, and the table
reports medians over the rounds. Timed spans:

* ours: `total_time_s` of the runner's JSON (closed-form Zhang start, per-view planar PnP,
  joint Levenberg-Marquardt, covariance and standard deviations: what calibrateCameraExtended
  does), and `solve_time_s` (the LM alone); process start and file reading are not timed;
* OpenCV: the `calibrateCameraExtended` call (its own initialisation, LM, standard deviations).

Stopping rules: OpenCV's default is 30 iterations or a relative step below DBL_EPSILON
(TermCriteria(COUNT + EPS, 30, DBL_EPSILON)). `--matched` also runs ours with the same rule
(`--max-iterations 30 --parameter-tolerance 2.2e-16 --function-tolerance 0 --gradient-tolerance 0`);
the default row uses our defaults (100 iterations, relative decrease 1e-12, step 1e-10,
gradient 1e-10).

    python3 benchmarks/peers/calibration_timing.py --rounds 7 --matched
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

import cv2
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.abspath(os.path.join(HERE, "..", ".."))
sys.path.insert(0, HERE)
from opencv_calibrate import read_corners  # noqa: E402

NAMES = ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"]
MATCHED = ["--max-iterations", "30", "--parameter-tolerance", "2.220446049250313e-16",
           "--function-tolerance", "0", "--gradient-tolerance", "0"]


def opencv_inputs(path):
    size, (cols, rows, square), views = read_corners(path)
    obj, img = [], []
    for v in sorted(views):
        rows_v = views[v]
        obj.append(np.array([[(k % cols) * square, (k // cols) * square, 0.0] for k, _, _ in rows_v], np.float32))
        img.append(np.array([[u, vv] for _, u, vv in rows_v], np.float32))
    return size, obj, img


def run_opencv(size, obj, img):
    t0 = time.perf_counter()
    out = cv2.calibrateCameraExtended(obj, img, size, None, None)
    dt = time.perf_counter() - t0
    rms, K, dist, _, _, std_intr, _, _ = out
    d = dist.ravel()
    params = [K[0, 0], K[1, 1], K[0, 2], K[1, 2], *[float(x) for x in d[:5]]]
    return {"time_s": dt, "rms_px": float(rms), "params": params, "std": [float(s) for s in std_intr.ravel()[:9]]}


def run_ours(binary, corners, extra):
    with tempfile.NamedTemporaryFile(suffix=".json", delete=False) as f:
        out = f.name
    try:
        subprocess.run([binary, corners, "--model", "pinhole-radtan", "--quiet", "--json", out, *extra],
                       check=True, stdout=subprocess.DEVNULL)
        with open(out) as f:
            r = json.load(f)
    finally:
        os.unlink(out)
    params = [r["fx"], r["fy"], r["cx"], r["cy"], *r["distortion"][:5]]
    return {"time_s": r["total_time_s"], "solve_time_s": r["solve_time_s"], "rms_px": r["rms_px"],
            "params": params, "std": [r["std_devs"][n] for n in NAMES], "iterations": r["iterations"]}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--corners", default=os.path.join(ROOT, "data/calib/opencv_left_corners.txt"))
    ap.add_argument("--binary", default=os.path.join(ROOT, "target/release/calibrate"))
    ap.add_argument("--rounds", type=int, default=7, help="alternating rounds (>= 5)")
    ap.add_argument("--matched", action="store_true", help="also run ours with OpenCV's stopping rule")
    ap.add_argument("--threads", type=int, default=1, help="cv2.setNumThreads (ours runs on 1 thread)")
    ap.add_argument("--json", help="write all rounds here")
    args = ap.parse_args()
    cv2.setNumThreads(args.threads)
    size, obj, img = opencv_inputs(args.corners)
    configs = [("ours (defaults)", [])] + ([("ours (OpenCV's stopping rule)", MATCHED)] if args.matched else [])
    rounds = {name: [] for name, _ in configs}
    cv_runs = []
    # One warm-up of each (page cache, OpenCV's lazy initialisation).
    run_opencv(size, obj, img)
    for _, extra in configs:
        run_ours(args.binary, args.corners, extra)
    load0 = os.getloadavg()
    for _ in range(max(5, args.rounds)):
        for name, extra in configs:
            rounds[name].append(run_ours(args.binary, args.corners, extra))
            cv_runs.append(run_opencv(size, obj, img))
    load1 = os.getloadavg()
    print(f"OpenCV {cv2.__version__} calibrateCameraExtended ({args.threads} thread(s)) vs `calibrate`, "
          f"{len(obj)} views, {sum(len(o) for o in obj)} corners, {len(cv_runs)} OpenCV runs")
    print(f"load average (1, 5, 15 min) before {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}, "
          f"after {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}; {os.cpu_count()} cores")
    cv_ref = cv_runs[-1]
    print()
    print("| run | time (s), median | LM only (s) | ratio ours/OpenCV, median of paired | iterations | RMS (px) | "
          "RMS rel. diff | max rel. diff fx fy cx cy | max rel. diff std devs |")
    print("|---|---|---|---|---|---|---|---|---|")
    print(f"| OpenCV | {statistics.median(r['time_s'] for r in cv_runs):.5f} | – | 1 | ≤ 30 | {cv_ref['rms_px']:.10f} | – | – | – |")
    summary = {"opencv": cv_runs, "load_before": load0, "load_after": load1}
    k = 0
    for ci, (name, _) in enumerate(configs):
        ours = rounds[name]
        paired = [o["time_s"] / cv_runs[i * len(configs) + ci]["time_s"] for i, o in enumerate(ours)]
        last = ours[-1]
        rms_rel = abs(last["rms_px"] - cv_ref["rms_px"]) / cv_ref["rms_px"]
        intr_rel = max(abs(a - b) / abs(b) for a, b in zip(last["params"][:4], cv_ref["params"][:4]))
        std_rel = max(abs(a - b) / abs(b) for a, b in zip(last["std"], cv_ref["std"]))
        print(f"| {name} | {statistics.median(o['time_s'] for o in ours):.5f} | "
              f"{statistics.median(o['solve_time_s'] for o in ours):.5f} | {statistics.median(paired):.3f} "
              f"(min {min(paired):.3f}, max {max(paired):.3f}) | {last['iterations']} | {last['rms_px']:.10f} | "
              f"{rms_rel:.2e} | {intr_rel:.2e} | {std_rel:.2e} |")
        summary[name] = ours
        k += 1
    print()
    print("parameters (last round):")
    print("| | " + " | ".join(NAMES) + " |")
    print("|---|" + "---|" * len(NAMES))
    print("| OpenCV | " + " | ".join(f"{v:.10g}" for v in cv_ref["params"]) + " |")
    for name, _ in configs:
        print(f"| {name} | " + " | ".join(f"{v:.10g}" for v in rounds[name][-1]["params"]) + " |")
    print("| OpenCV std | " + " | ".join(f"{v:.4g}" for v in cv_ref["std"]) + " |")
    for name, _ in configs:
        print(f"| {name} std | " + " | ".join(f"{v:.4g}" for v in rounds[name][-1]["std"]) + " |")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(summary, f, indent=1)


if __name__ == "__main__":
    main()
