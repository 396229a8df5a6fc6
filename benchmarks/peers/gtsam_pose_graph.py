#!/usr/bin/env python3
"""GTSAM peer of the `pose-graph` runner.

readG2o, a prior on the first (lowest-key) pose, Levenberg-Marquardt with GTSAM's legacy
defaults, at most --max-iterations iterations. --relative-tolerance / --absolute-tolerance
replace GTSAM's stopping tolerances (legacy defaults 1e-5 / 1e-5); `--relative-tolerance 1e-6
--absolute-tolerance 0` is Ceres' and ours (stop when |Δcost|/cost ≤ 1e-6). Prints one JSON object (GTSAM's own error, in
its own convention: Pose2/Pose3 BetweenFactor, Logmap errors); --out writes the optimised
vertices followed by the input's edge lines verbatim, so that the final poses can be
evaluated in our convention (`pose-graph OUT --max-iterations 0`).

usage: gtsam_pose_graph.py FILE.g2o [--max-iterations N] [--relative-tolerance T]
                           [--absolute-tolerance T] [--out OUT.g2o]
"""
import argparse
import json
import sys
import time

import gtsam


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("file")
    ap.add_argument("--max-iterations", type=int, default=100)
    ap.add_argument("--relative-tolerance", type=float)
    ap.add_argument("--absolute-tolerance", type=float)
    ap.add_argument("--out")
    a = ap.parse_args()
    with open(a.file) as f:
        lines = f.read().splitlines()
    is3d = any(l.startswith("EDGE_SE3") or l.startswith("VERTEX_SE3") for l in lines)
    graph, initial = gtsam.readG2o(a.file, is3d)
    keys = sorted(initial.keys())
    if not keys:
        print(f"{a.file}: no initial values (edges-only file); give a file with vertices", file=sys.stderr)
        return 1
    first = keys[0]
    if is3d:
        prior = gtsam.noiseModel.Diagonal.Variances([1e-8] * 3 + [1e-6] * 3)
        graph.add(gtsam.PriorFactorPose3(first, initial.atPose3(first), prior))
    else:
        prior = gtsam.noiseModel.Diagonal.Variances([1e-6, 1e-6, 1e-8])
        graph.add(gtsam.PriorFactorPose2(first, initial.atPose2(first), prior))
    params = gtsam.LevenbergMarquardtParams.LegacyDefaults()
    params.setMaxIterations(a.max_iterations)
    if a.relative_tolerance is not None:
        params.setRelativeErrorTol(a.relative_tolerance)
    if a.absolute_tolerance is not None:
        params.setAbsoluteErrorTol(a.absolute_tolerance)
    initial_error = graph.error(initial)
    t0 = time.perf_counter()
    optimizer = gtsam.LevenbergMarquardtOptimizer(graph, initial, params)
    result = optimizer.optimize()
    elapsed = time.perf_counter() - t0
    if a.out:
        with open(a.out, "w") as f:
            for k in keys:
                if is3d:
                    p = result.atPose3(k)
                    t = p.translation()
                    q = p.rotation().toQuaternion()
                    f.write(f"VERTEX_SE3:QUAT {k} {float(t[0])!r} {float(t[1])!r} {float(t[2])!r} {float(q.x())!r} {float(q.y())!r} {float(q.z())!r} {float(q.w())!r}\n")
                else:
                    p = result.atPose2(k)
                    f.write(f"VERTEX_SE2 {k} {float(p.x())!r} {float(p.y())!r} {float(p.theta())!r}\n")
            for l in lines:
                if l.startswith("EDGE"):
                    f.write(l + "\n")
    print(json.dumps({
        "file": a.file,
        "num_poses": len(keys),
        "num_edges": graph.size() - 1,
        "initial_error_gtsam": initial_error,
        "final_error_gtsam": graph.error(result),
        "iterations": optimizer.iterations(),
        "solve_time_s": elapsed,
    }))
    return 0


if __name__ == "__main__":
    sys.exit(main())
