#!/usr/bin/env bash
# `make bench`: every benchmark, with the machine's reference figures printed first.
set -euo pipefail
build=${1:-build}
here=$(cd "$(dirname "$0")" && pwd)
echo "== machine: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs)"
echo "== protocol pieces (Google Benchmark)"
"$build/bench/bench_eval" --benchmark_min_time=0.5
echo "== recon post-processing, one thread (Google Benchmark)"
"$build/bench/bench_recon" --benchmark_min_time=0.5
echo "== synthetic renderer (Google Benchmark)"
"$build/bench/bench_synth" --benchmark_min_time=0.5
echo "== dataset builder: LiDAR surface, depth maps, query files (Google Benchmark)"
"$build/bench/bench_build" --benchmark_min_time=0.5
if [ -x "$build/bench/bench_model" ]; then
  echo "== the MASt3R network on the CPU: tiny and official configurations (about 2 minutes)"
  "$build/bench/bench_model"
fi
if [ -x "$build/bench/bench_train" ]; then
  echo "== training steps per second: tiny and official configurations (about 3 minutes)"
  "$build/bench/bench_train"
fi
echo "== skyreg synth --preset demo, end to end"
/usr/bin/time -f "demo preset: %e s wall" "$build/skyreg" synth -q --preset demo --out "$(mktemp -d)/demo"
echo "== a 20000 x 20000 px orthophoto read around a prior (about 5 minutes; LARGE_TILE=0 skips it)"
if [ "${LARGE_TILE:-1}" != 0 ]; then bash "$here/large_tile.sh" "$build"; fi
echo "== skyreg eval against the NumPy protocol"
bash "$here/eval_vs_numpy.sh" "$build/skyreg" "${BENCH_FRAMES:-24}"
