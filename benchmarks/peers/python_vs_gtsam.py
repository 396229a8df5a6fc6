#!/usr/bin/env python3
"""Benchmark (not a CI test): this project's Python module against GTSAM's Python wheel.

The same pose graphs (g2o) and BAL problems are solved from Python by `factorgraph` (this
project, PyO3) and by `gtsam` (PyPI), alternating in one loop (ours, GTSAM, ours, …) for
--repeats rounds; the table reports medians of the solve times, the median of the per-round
ratios ours/GTSAM, the final costs, iterations, and the binding overhead of a solve: the wall
time of `factorgraph.solve` from Python minus the wall time of the Rust `solvers::solve` call
measured inside the binding (`summary.call_time_s`): argument conversion, GIL release and
re-acquisition, `Summary` construction.

Matched problems and tolerances:
- pose graphs: g2o edges with their information matrices; GTSAM `readG2o` + BetweenFactors
  and a tight prior on the lowest pose (as benchmarks/peers/gtsam_pose_graph.py); ours fixes
  the same pose (the runner's gauge). Costs are compared in one convention: GTSAM's optimised
  poses are evaluated with our g2o cost (½χ²), next to GTSAM's own error.
- BAL: GTSAM `SfmData.FromBalFile` + `GeneralSFMFactorCal3Bundler` (σ = 1 px), no gauge
  prior (as ours: LM's damping handles the 7-DOF gauge; `--bal-gauge prior` adds the priors of
  GTSAM's example, camera 0 and point 0 at σ = 0.1, which over-constrain the scene); its final
  cost is the reprojection error alone, comparable with ours (½ Σ ‖r‖², px²).
- both: Levenberg-Marquardt, at most --max-iterations, relative cost-decrease tolerance
  --tol (ours `function_tolerance`, GTSAM `relativeErrorTol`, `absoluteErrorTol` = 0).

    target/pyvenv/bin/python benchmarks/peers/python_vs_gtsam.py [--repeats 5] [FILES ...]

Needs `factorgraph` installed (python/run_tests.sh does it) and `pip install gtsam`.
Timings on a shared machine are noisy: compare the alternating ratios, not absolute times.
"""
import argparse
import os
import statistics
import sys
import time

import numpy as np

import factorgraph as fg

try:
    import gtsam
except ImportError:  # pragma: no cover
    print("skipped: `pip install gtsam` first", file=sys.stderr)
    sys.exit(0)

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
SHARED = os.path.join(ROOT, "..", "shared", "data")
DEFAULT_FILES = [
    os.path.join(ROOT, "data", "g2o", "intel.g2o"),
    os.path.join(SHARED, "g2o", "M3500.g2o"),
    os.path.join(SHARED, "g2o", "sphere2500.g2o"),
    os.path.join(SHARED, "g2o", "parking-garage.g2o"),
    os.path.join(ROOT, "data", "bal", "gtsam-dubrovnik-3-7-pre.txt"),
    os.path.join(SHARED, "bal", "problem-21-11315-pre.txt"),
    os.path.join(SHARED, "bal", "problem-49-7776-pre.txt"),
]


# ---------------------------------------------------------------- pose graphs
def ours_pose_graph(path, a):
    g = fg.read_g2o(path)
    built = g.build_problem()
    opts = fg.SolverOptions(max_iterations=a.max_iterations, function_tolerance=a.tol,
                            max_radius_increase=a.max_radius_increase,
                            num_threads=a.threads)
    problem = built.problem
    t0 = time.perf_counter()
    s = fg.solve(problem, opts)
    wall = time.perf_counter() - t0
    return {"time": wall, "overhead": wall - s.call_time_s, "cost": s.final_cost,
            "iterations": s.num_iterations}


def gtsam_pose_graph(path, a, our_graph):
    with open(path) as f:
        is3d = any(l.startswith(("EDGE_SE3", "VERTEX_SE3")) for l in f)
    graph, initial = gtsam.readG2o(path, is3d)
    keys = sorted(initial.keys())
    first = keys[0]
    if is3d:
        prior = gtsam.noiseModel.Diagonal.Variances([1e-8] * 3 + [1e-6] * 3)
        graph.add(gtsam.PriorFactorPose3(first, initial.atPose3(first), prior))
    else:
        prior = gtsam.noiseModel.Diagonal.Variances([1e-6, 1e-6, 1e-8])
        graph.add(gtsam.PriorFactorPose2(first, initial.atPose2(first), prior))
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(a.max_iterations)
    params.setRelativeErrorTol(a.tol)
    params.setAbsoluteErrorTol(0.0)
    t0 = time.perf_counter()
    opt = gtsam.LevenbergMarquardtOptimizer(graph, initial, params)
    result = opt.optimize()
    wall = time.perf_counter() - t0
    values = {}
    for k in keys:
        if is3d:
            p = result.atPose3(k)
            t = p.translation()
            q = p.rotation().toQuaternion()
            values[int(k)] = np.array([t[0], t[1], t[2], q.x(), q.y(), q.z(), q.w()])
        else:
            p = result.atPose2(k)
            values[int(k)] = np.array([p.x(), p.y(), p.theta()])
    return {"time": wall, "cost": our_graph.g2o_cost(values), "own_error": graph.error(result),
            "iterations": opt.iterations()}


# ---------------------------------------------------------------- BAL
def ours_bal(path, a):
    bal = fg.read_bal(path)
    problem, _, _ = bal.build_problem()
    opts = fg.SolverOptions(max_iterations=a.max_iterations, function_tolerance=a.tol,
                            max_radius_increase=a.max_radius_increase,
                            linear_solver="sparse-schur", num_threads=a.threads)
    t0 = time.perf_counter()
    s = fg.solve(problem, opts)
    wall = time.perf_counter() - t0
    return {"time": wall, "overhead": wall - s.call_time_s, "cost": s.final_cost,
            "iterations": s.num_iterations}


def gtsam_bal(path, a):
    C, P = gtsam.symbol_shorthand.C, gtsam.symbol_shorthand.P
    scene = gtsam.SfmData.FromBalFile(path)
    graph = gtsam.NonlinearFactorGraph()
    noise = gtsam.noiseModel.Isotropic.Sigma(2, 1.0)
    for j in range(scene.numberTracks()):
        track = scene.track(j)
        for m in range(track.numberMeasurements()):
            i, uv = track.measurement(m)
            graph.add(gtsam.GeneralSFMFactorCal3Bundler(uv, noise, C(i), P(j)))
    reprojection = gtsam.NonlinearFactorGraph(graph)
    if a.bal_gauge == "prior":
        graph.push_back(gtsam.PriorFactorPinholeCameraCal3Bundler(
            C(0), scene.camera(0), gtsam.noiseModel.Isotropic.Sigma(9, 0.1)))
        graph.push_back(gtsam.PriorFactorPoint3(
            P(0), scene.track(0).point3(), gtsam.noiseModel.Isotropic.Sigma(3, 0.1)))
    initial = gtsam.Values()
    for i in range(scene.numberCameras()):
        initial.insert(C(i), scene.camera(i))
    for j in range(scene.numberTracks()):
        initial.insert(P(j), scene.track(j).point3())
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(a.max_iterations)
    params.setRelativeErrorTol(a.tol)
    params.setAbsoluteErrorTol(0.0)
    t0 = time.perf_counter()
    opt = gtsam.LevenbergMarquardtOptimizer(graph, initial, params)
    result = opt.optimize()
    wall = time.perf_counter() - t0
    return {"time": wall, "cost": reprojection.error(result), "own_error": graph.error(result),
            "iterations": opt.iterations()}


def overhead_tiny(repeats=2000):
    """Binding overhead of `solve` on a one-block problem (no iterations)."""
    p = fg.Problem()
    b = p.add_parameter_block([1.0])
    p.add_residual_block(fg.euclidean_prior([1.0], [[1.0]]), [b])
    o = fg.SolverOptions(max_iterations=1, num_threads=1)
    diffs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        s = fg.solve(p, o)
        diffs.append(time.perf_counter() - t0 - s.call_time_s)
    return statistics.median(diffs)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("files", nargs="*", default=DEFAULT_FILES)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--max-iterations", type=int, default=100)
    ap.add_argument("--tol", type=float, default=1e-6)
    ap.add_argument("--bal-gauge", choices=["none", "prior"], default="none")
    ap.add_argument("--max-radius-increase", type=float, default=3.0,
                    help="ours: LM radius growth per step (3 as Ceres; 10 as GTSAM's lambda factor)")
    ap.add_argument("--threads", type=int, default=0, help="ours (0 = all cores); GTSAM uses its own")
    a = ap.parse_args()
    files = [f for f in a.files if os.path.exists(f)]
    try:
        from importlib.metadata import version
        gtsam_version = version("gtsam")
    except Exception:  # pragma: no cover
        gtsam_version = "?"
    print(f"factorgraph {fg.__version__} vs gtsam {gtsam_version}; "
          f"{a.repeats} alternating rounds, medians; tol {a.tol}, ≤ {a.max_iterations} iterations; "
          f"{os.cpu_count()} cores (shared: timings under load)")
    print(f"binding overhead of solve() on a 1-block problem: {overhead_tiny() * 1e6:.1f} µs (median)")
    print()
    print("| problem | ours (s) | GTSAM (s) | ours/GTSAM | overhead/solve (ms) | final cost ours | "
          "GTSAM result in our cost | GTSAM own error | iterations ours / GTSAM |")
    print("|---|---|---|---|---|---|---|---|---|")
    for f in files:
        is_bal = f.endswith((".txt", ".bz2")) and not f.endswith(".g2o")
        our_graph = None if is_bal else fg.read_g2o(f)
        o_t, g_t, ratio, over = [], [], [], []
        o = g = None
        for _ in range(a.repeats):
            o = ours_bal(f, a) if is_bal else ours_pose_graph(f, a)
            g = gtsam_bal(f, a) if is_bal else gtsam_pose_graph(f, a, our_graph)
            o_t.append(o["time"])
            g_t.append(g["time"])
            ratio.append(o["time"] / g["time"])
            over.append(o["overhead"])
        med = statistics.median
        print(f"| {os.path.basename(f)} | {med(o_t):.4f} | {med(g_t):.4f} | {med(ratio):.3f} | "
              f"{med(over) * 1e3:.3f} | {o['cost']:.6e} | {g['cost']:.6e} | {g['own_error']:.6e} | "
              f"{o['iterations']} / {g['iterations']} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
