#!/usr/bin/env bash
# Benchmark (not a CI test): builds our `bal` runner and the Ceres peer, then runs
# compare_bal.py: both alternate REPEATS times on every BAL problem of a folder, at 1 and 2
# threads; prints a Markdown table of medians.
#
#   benchmarks/peers/compare_bal.sh [DATA_DIR]
#
# Environment: DATA_DIR (default ../shared/data/bal relative to the workspace root), THREADS
# ("1 2"), OUR_SOLVER (sparse-schur; the same solver for both), MAX_ITERATIONS (50), REPEATS (5),
# OUR_FLAGS (extra flags for ours, e.g. "--autodiff" to use the same autodiff residual as the
# Ceres runner), BASELINE (path of another `bal` binary, e.g. an older commit's, for a
# before/after column), SKIP_BUILD=1 to reuse the binaries.
# Needs python3, cargo, g++ and libceres-dev. Both sides are built with -O3 -march=native
# (the workspace builds with target-cpu=native).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
data_dir="${1:-${DATA_DIR:-$root/../shared/data/bal}}"
threads_list="${THREADS:-1 2}"
max_iterations="${MAX_ITERATIONS:-50}"

if [[ "${SKIP_BUILD:-0}" != 1 ]]; then
  (cd "$root" && cargo build --release -q -p benchmarks --bin bal) >&2
  "$here/ceres/build.sh" >&2
fi

repeats="${REPEATS:-5}"
# shellcheck disable=SC2086
exec python3 "$here/compare_bal.py" "$data_dir" --repeats "$repeats" --threads $threads_list \
  --solver "${OUR_SOLVER:-sparse-schur}" --max-iterations "$max_iterations" \
  --our-flags "${OUR_FLAGS:-}" ${BASELINE:+--baseline "$BASELINE"}
