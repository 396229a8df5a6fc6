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
# usage: benchmarks/peers/compare_pose_graph.sh [DATA_DIR] [DATASET ...]
#   THREADS (default 1) sets the thread count of ours and Ceres.
set -e
root=$(cd "$(dirname "$0")/../.." && pwd)
data=${1:-$root/../shared/data/g2o}
[ $# -gt 0 ] && shift
sets=${*:-"intel MIT CSAIL M3500 city10000 kitti_05 parking-garage smallGrid3D sphere2500 torus3D"}
threads=${THREADS:-1}
out=${OUT:-$root/target/pose_graph_compare}
mkdir -p "$out"
(cd "$root" && cargo build --release -q -p benchmarks --bin pose-graph)
[ -x "$root/target/peers/ceres_pose_graph" ] || "$root/benchmarks/peers/ceres_pose_graph/build.sh" "$root/target/peers"
ours="$root/target/release/pose-graph"
for s in $sets; do
  f="$data/$s.g2o"
  [ -f "$f" ] || { echo "skip $s: $f not found"; continue; }
  "$ours" "$f" --quiet --max-iterations 0 --out "$out/$s.start.g2o" > /dev/null
  "$ours" "$out/$s.start.g2o" --quiet --threads "$threads" --json "$out/$s.ours.json" > /dev/null
  "$root/target/peers/ceres_pose_graph" "$out/$s.start.g2o" --threads "$threads" > "$out/$s.ceres.json" 2> "$out/$s.ceres.log" || echo '{}' > "$out/$s.ceres.json"
  if python3 "$root/benchmarks/peers/gtsam_pose_graph.py" "$out/$s.start.g2o" --out "$out/$s.gtsam.g2o" > "$out/$s.gtsam.json" 2> "$out/$s.gtsam.log"; then
    "$ours" "$out/$s.gtsam.g2o" --quiet --max-iterations 0 --json "$out/$s.gtsam_eval.json" > /dev/null || echo "{}" > "$out/$s.gtsam_eval.json"
  else
    echo '{}' > "$out/$s.gtsam.json"; echo '{}' > "$out/$s.gtsam_eval.json"
  fi
  echo "done $s"
done
python3 - "$out" $sets <<'PY'
import json, sys, os
out, sets = sys.argv[1], sys.argv[2:]
def load(p):
    try:
        return json.load(open(p))
    except Exception:
        return {}
print("| dataset | ours cost | it | time [s] | Ceres cost | it | time [s] | GTSAM cost | it | time [s] | cost ours/Ceres | ours/GTSAM | time ours/Ceres | ours/GTSAM | SE-Sync F (ours) |")
print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
for s in sets:
    o, c, g, ge = (load(os.path.join(out, f"{s}.{k}.json")) for k in ("ours", "ceres", "gtsam", "gtsam_eval"))
    if not o:
        continue
    gc = ge.get("initial_cost")
    def r(a, b):
        return f"{a / b:.3f}" if a is not None and b else "–"
    def v(x, fmt):
        return format(x, fmt) if x is not None else "–"
    print(f"| {s} | {o['final_cost']:.6g} | {o['iterations']} | {o['solve_time_s']:.3f} | "
          f"{v(c.get('final_cost'), '.6g')} | {v(c.get('iterations'), 'd')} | {v(c.get('solve_time_s'), '.3f')} | "
          f"{v(gc, '.6g')} | {v(g.get('iterations'), 'd')} | {v(g.get('solve_time_s'), '.3f')} | "
          f"{r(o['final_cost'], c.get('final_cost'))} | {r(o['final_cost'], gc)} | "
          f"{r(o['solve_time_s'], c.get('solve_time_s'))} | {r(o['solve_time_s'], g.get('solve_time_s'))} | {o['sesync_objective']:.6g} |")
PY
