#!/bin/sh
# Builds the Ceres peer against Debian's libceres-dev (apt-get install -y libceres-dev).
# usage: benchmarks/peers/ceres_pose_graph/build.sh [OUT_DIR]   (default target/peers)
set -e
here=$(cd "$(dirname "$0")" && pwd)
out=${1:-$here/../../../target/peers}
mkdir -p "$out"
g++ -O3 -DNDEBUG -std=c++17 -march=native "$here/ceres_pose_graph.cc" -o "$out/ceres_pose_graph" \
    -I/usr/include/eigen3 $(pkg-config --cflags ceres 2>/dev/null) \
    -lceres -lglog -lgflags -lpthread $(pkg-config --libs ceres 2>/dev/null)
echo "built $out/ceres_pose_graph"
