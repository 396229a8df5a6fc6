#!/usr/bin/env bash
# Benchmark (not a CI test): our `bal` runner against Ceres' on every BAL problem of a folder, at
# 1 and 2 threads; prints a Markdown table.
#
#   benchmarks/peers/compare_bal.sh [DATA_DIR]
#
# Environment: DATA_DIR (default ../shared/data/bal relative to the workspace root), THREADS
# ("1 2"), OUR_SOLVER (default sparse-schur when this build has it, else sparse-cholesky),
# CERES_SOLVER (sparse-schur), MAX_ITERATIONS (50), OUR_FLAGS (extra flags for ours, e.g.
# "--autodiff" to use the same autodiff residual as the Ceres runner), SKIP_BUILD=1 to reuse
# the binaries.
# Needs jq, cargo, g++ and libceres-dev.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
data_dir="${1:-${DATA_DIR:-$root/../shared/data/bal}}"
threads_list="${THREADS:-1 2}"
max_iterations="${MAX_ITERATIONS:-50}"
ceres_solver="${CERES_SOLVER:-sparse-schur}"
ours="$root/target/release/bal"
ceres="$root/target/peers/bal_ceres"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT

if [[ "${SKIP_BUILD:-0}" != 1 ]]; then
  (cd "$root" && cargo build --release -q -p benchmarks --bin bal) >&2
  "$here/ceres/build.sh" >&2
fi

if [[ -z "${OUR_SOLVER:-}" ]]; then
  if "$ours" "$root/data/bal/gtsam-dubrovnik-3-7-pre.txt" --quiet --linear-solver sparse-schur >/dev/null 2>&1; then
    OUR_SOLVER=sparse-schur
  else
    OUR_SOLVER=sparse-cholesky
  fi
fi

now() { date +%s.%N; }
fmt_e() { printf '%.6e' "$1"; }
fmt_f() { printf "%.${2:-3}f" "$1"; }

echo "Data: $data_dir; ours: $OUR_SOLVER ${OUR_FLAGS:-}, Ceres: $ceres_solver; max iterations $max_iterations; host: $(nproc) cores"
echo
echo "| problem | solver | threads | initial cost | final cost | iterations | solve time (s) | process wall (s) | peak memory (MB) | time ratio ours/Ceres |"
echo "|---|---|---|---|---|---|---|---|---|---|"
shopt -s nullglob
for file in "$data_dir"/*.txt "$data_dir"/*.bz2; do
  name="$(basename "$file")"
  for threads in $threads_list; do
    t0=$(now)
    "$ours" "$file" --quiet --linear-solver "$OUR_SOLVER" --threads "$threads" \
      --max-iterations "$max_iterations" --json "$work/ours.json" ${OUR_FLAGS:-} >/dev/null
    t1=$(now)
    "$ceres" "$file" --quiet --linear-solver "$ceres_solver" --threads "$threads" \
      --max-iterations "$max_iterations" | tail -n 1 >"$work/ceres.json" || true
    t2=$(now)
    o_time=$(jq -r .solve_time_s "$work/ours.json")
    c_time=$(jq -r .total_time_s "$work/ceres.json")
    ratio=$(awk -v a="$o_time" -v b="$c_time" 'BEGIN { if (b >= 0.01) printf "%.2f", a / b; else print "n/a" }')
    printf '| %s | ours (%s%s) | %s | %s | %s | %s | %s | %s | %s | %s |\n' "$name" "$OUR_SOLVER" "${OUR_FLAGS:+ $OUR_FLAGS}" "$threads" \
      "$(fmt_e "$(jq -r .initial_cost "$work/ours.json")")" "$(fmt_e "$(jq -r .final_cost "$work/ours.json")")" \
      "$(jq -r .iterations "$work/ours.json")" "$(fmt_f "$o_time" 3)" \
      "$(awk -v a="$t0" -v b="$t1" 'BEGIN { printf "%.3f", b - a }')" \
      "$(fmt_f "$(jq -r '.peak_memory_mb // 0' "$work/ours.json")" 1)" "$ratio"
    printf '| %s | Ceres (%s) | %s | %s | %s | %s | %s | %s | %s | |\n' "$name" "$ceres_solver" "$threads" \
      "$(fmt_e "$(jq -r .initial_cost "$work/ceres.json")")" "$(fmt_e "$(jq -r .final_cost "$work/ceres.json")")" \
      "$(jq -r .iterations "$work/ceres.json")" "$(fmt_f "$c_time" 3)" \
      "$(awk -v a="$t1" -v b="$t2" 'BEGIN { printf "%.3f", b - a }')" \
      "$(fmt_f "$(jq -r .peak_memory_mb "$work/ceres.json")" 1)"
  done
done
echo
echo "Solve time: the solver's own total (ours: Summary.times.total_s; Ceres: total_time_in_seconds), file reading excluded. Process wall time includes reading the file and building the problem. Ratios are omitted below 10 ms of Ceres time."
