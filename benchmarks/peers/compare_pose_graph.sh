#!/bin/sh
# Side-by-side pose-graph comparison: ours vs Ceres (benchmarks/peers/ceres_pose_graph) vs
# GTSAM (benchmarks/peers/gtsam_pose_graph.py), same machine, same run, same start values.
#
# For each dataset the start values are written once (`pose-graph --init file`, falling back
# to odometry chaining for edges-only files, 0 iterations) and all three solvers start from
# that file: first pose fixed, at most 100 iterations, standard (g2o) edges. Every final cost
# is ours (½Σ‖r‖² of the whitened residuals, edge convention of factors::pose_graph):
# Ceres uses the same residual; GTSAM's final poses are re-evaluated with `pose-graph`.
#
# Ours, Ceres and GTSAM with the matched stopping rule (relative error tolerance 1e-6, no
# absolute tolerance: Ceres' function tolerance) alternate REPEATS times (default 5) per
# dataset; times are medians, and the ratios ours/Ceres and ours/GTSAM-matched are medians of
# the per-round ratios. GTSAM with its legacy defaults (looser: 1e-5 relative and absolute)
# runs once, for reference. BASELINE=path/to/pose-graph adds an
# older build of ours as a third contestant (before/after tables).
#
# usage: benchmarks/peers/compare_pose_graph.sh [DATA_DIR] [DATASET ...]
#   THREADS (default 1) sets the thread count of ours and Ceres.
set -e
root=$(cd "$(dirname "$0")/../.." && pwd)
data=${1:-$root/../shared/data/g2o}
[ $# -gt 0 ] && shift
sets=${*:-"intel MIT CSAIL M3500 city10000 kitti_05 parking-garage smallGrid3D sphere2500 torus3D"}
threads=${THREADS:-1}
repeats=${REPEATS:-5}
out=${OUT:-$root/target/pose_graph_compare}
mkdir -p "$out"
(cd "$root" && cargo build --release -q -p benchmarks --bin pose-graph)
[ -x "$root/target/peers/ceres_pose_graph" ] || "$root/benchmarks/peers/ceres_pose_graph/build.sh" "$root/target/peers"
ours="$root/target/release/pose-graph"
for s in $sets; do
  f="$data/$s.g2o"
  [ -f "$f" ] || { echo "skip $s: $f not found"; continue; }
  "$ours" "$f" --quiet --max-iterations 0 --out "$out/$s.start.g2o" > /dev/null
  r=1
  while [ "$r" -le "$repeats" ]; do
    "$ours" "$out/$s.start.g2o" --quiet --threads "$threads" --json "$out/$s.ours.$r.json" > /dev/null
    "$root/target/peers/ceres_pose_graph" "$out/$s.start.g2o" --threads "$threads" > "$out/$s.ceres.$r.json" 2> "$out/$s.ceres.log" || echo '{}' > "$out/$s.ceres.$r.json"
    python3 "$root/benchmarks/peers/gtsam_pose_graph.py" "$out/$s.start.g2o" --relative-tolerance 1e-6 --absolute-tolerance 0 --out "$out/$s.gtsam_matched.g2o" > "$out/$s.gtsam_matched.$r.json" 2> "$out/$s.gtsam_matched.log" || echo '{}' > "$out/$s.gtsam_matched.$r.json"
    if [ -n "${BASELINE:-}" ]; then
      "$BASELINE" "$out/$s.start.g2o" --quiet --threads "$threads" --json "$out/$s.baseline.$r.json" > /dev/null
    fi
    r=$((r + 1))
  done
  if python3 "$root/benchmarks/peers/gtsam_pose_graph.py" "$out/$s.start.g2o" --out "$out/$s.gtsam.g2o" > "$out/$s.gtsam.json" 2> "$out/$s.gtsam.log"; then
    "$ours" "$out/$s.gtsam.g2o" --quiet --max-iterations 0 --json "$out/$s.gtsam_eval.json" > /dev/null || echo "{}" > "$out/$s.gtsam_eval.json"
  else
    echo '{}' > "$out/$s.gtsam.json"; echo '{}' > "$out/$s.gtsam_eval.json"
  fi
  if [ -f "$out/$s.gtsam_matched.g2o" ]; then
    "$ours" "$out/$s.gtsam_matched.g2o" --quiet --max-iterations 0 --json "$out/$s.gtsam_matched_eval.json" > /dev/null || echo "{}" > "$out/$s.gtsam_matched_eval.json"
  else
    echo '{}' > "$out/$s.gtsam_matched_eval.json"
  fi
  echo "done $s"
done
python3 - "$out" "$repeats" "${BASELINE:-}" $sets <<'PY'
import json, sys, os, statistics
out, repeats, baseline, sets = sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4:]
def load(p):
    try:
        return json.load(open(p))
    except Exception:
        return {}
def median_run(s, k):
    """The run with the median solve time, its time replaced by the median; and all times."""
    runs = [load(os.path.join(out, f"{s}.{k}.{r}.json")) for r in range(1, repeats + 1)]
    runs = [x for x in runs if x.get("solve_time_s") is not None]
    if not runs:
        return {}, []
    times = [x["solve_time_s"] for x in runs]
    m = dict(runs[0])
    m["solve_time_s"] = statistics.median(times)
    return m, times
print("| dataset | ours cost | it | time (s) | Ceres cost | it | time (s) | GTSAM cost | it | time (s) | GTSAM matched cost | it | time (s) | cost ours/Ceres | ours/GTSAM | ours/GTSAM matched | time ours/Ceres | ours/GTSAM | ours/GTSAM matched | SE-Sync F (ours) |" + (" baseline (s) | ours/baseline |" if baseline else ""))
print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|" + ("---|---|" if baseline else ""))
for s in sets:
    (o, ot), (c, ct) = median_run(s, "ours"), median_run(s, "ceres")
    gm, gmt = median_run(s, "gtsam_matched")
    gme = load(os.path.join(out, f"{s}.gtsam_matched_eval.json"))
    g, ge = (load(os.path.join(out, f"{s}.{k}.json")) for k in ("gtsam", "gtsam_eval"))
    if not o:
        continue
    tail = ""
    if baseline:
        b, bt = median_run(s, "baseline")
        if bt:
            tail = f" {b['solve_time_s']:.3f} | {statistics.median(x / y for x, y in zip(ot, bt)):.3f} |"
    gc = ge.get("initial_cost")
    gmc = gme.get("initial_cost")
    def r(a, b):
        return f"{a / b:.3f}" if a is not None and b else "–"
    def v(x, fmt):
        return format(x, fmt) if x is not None else "–"
    print(f"| {s} | {o['final_cost']:.6g} | {o['iterations']} | {o['solve_time_s']:.3f} | "
          f"{v(c.get('final_cost'), '.6g')} | {v(c.get('iterations'), 'd')} | {v(c.get('solve_time_s'), '.3f')} | "
          f"{v(gc, '.6g')} | {v(g.get('iterations'), 'd')} | {v(g.get('solve_time_s'), '.3f')} | "
          f"{v(gmc, '.6g')} | {v(gm.get('iterations'), 'd')} | {v(gm.get('solve_time_s'), '.3f')} | "
          f"{r(o['final_cost'], c.get('final_cost'))} | {r(o['final_cost'], gc)} | {r(o['final_cost'], gmc)} | "
          f"{(f'{statistics.median(x / y for x, y in zip(ot, ct)):.3f}' if ct else '–')} | {r(o['solve_time_s'], g.get('solve_time_s'))} | "
          f"{(f'{statistics.median(x / y for x, y in zip(ot, gmt)):.3f}' if len(gmt) == len(ot) else '–')} | {o['sesync_objective']:.6g} |" + tail)
PY
