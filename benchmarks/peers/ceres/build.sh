#!/usr/bin/env bash
# Builds bal_ceres against the system Ceres (Debian: apt-get install -y libceres-dev).
# Output: $OUT_DIR/bal_ceres (default: target/peers next to the workspace root).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../../.." && pwd)"
out_dir="${OUT_DIR:-$root/target/peers}"
mkdir -p "$out_dir"
cxx="${CXX:-g++}"
# Debian's Ceres ships CMake files but no pkg-config file; Eigen and glog do have .pc files.
cflags="$(pkg-config --cflags eigen3 2>/dev/null || echo -I/usr/include/eigen3)"
libs="-lceres $(pkg-config --libs libglog 2>/dev/null || echo -lglog) -lgflags -lpthread"
set -x
"$cxx" -O3 -march=native -DNDEBUG -std=c++17 $cflags "$here/bal_ceres.cc" -o "$out_dir/bal_ceres" $libs
