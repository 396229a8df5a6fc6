#!/usr/bin/env bash
# Builds the Python module into a virtual environment under target/ and runs its tests.
#
#   python/run_tests.sh [pytest args…]
#
# Exits 0 with "skipped: python3 not found" when there is no Python 3 (the Rust-only commands
# keep working without it). Needs network access to PyPI the first time (maturin, pytest,
# numpy); set FG_PY_VENV to reuse another virtual environment.
set -euo pipefail
script_dir="${BASH_SOURCE[0]%/*}"
[ "$script_dir" = "${BASH_SOURCE[0]}" ] && script_dir=.
root="$(cd "$script_dir/.." && pwd)"
cd "$root"
py="${PYTHON:-$(command -v python3 || true)}"
if [ -n "$py" ] && ! "$py" -c 'import sys; sys.exit(sys.version_info < (3, 8))' >/dev/null 2>&1; then
  py=""
fi
if [ -z "$py" ]; then
  echo "skipped: python3 not found"
  exit 0
fi
if ! "$py" -c 'import venv, ensurepip' >/dev/null 2>&1; then
  echo "skipped: $py has no venv/ensurepip module (install python3-venv)"
  exit 0
fi
venv="${FG_PY_VENV:-$root/target/pyvenv}"
if [ ! -x "$venv/bin/python" ]; then
  "$py" -m venv "$venv"
fi
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check maturin pytest numpy
# The Rust runners the tests compare against (same final cost from Python and from Rust).
cargo build --release --quiet -p benchmarks --bin pose-graph --bin bal
# Build the wheel with the workspace's target directory and install it (`maturin develop`
# needs VIRTUAL_ENV; an explicit wheel install works the same everywhere).
rm -rf "$root/target/wheels/factorgraph-"*.whl
(cd python && VIRTUAL_ENV="$venv" "$venv/bin/maturin" build --release --quiet --interpreter "$venv/bin/python" --out "$root/target/wheels")
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check --force-reinstall --no-deps "$root/target/wheels/"factorgraph-*.whl
cd python
exec "$venv/bin/python" -m pytest -q tests "$@"
