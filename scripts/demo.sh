#!/usr/bin/env bash
# `make demo`: what skyreg does today, on the files shipped in tests/data (no download, < 1 minute).
set -euo pipefail
build=${1:-build}
bin="$build/skyreg"
out=out/demo
mkdir -p "$out"
step() { printf '\n\033[1m== %s\033[0m\n$ %s\n' "$1" "${*:2}"; "${@:2}"; }

step "What is this file? (a real SkyReg-Bench Urban frame, Chicago)" \
  "$bin" info tests/data/skyreg_real/chicago_frame_000496.npz
step "Per-pixel lat/lon/alt as a prediction file" \
  "$bin" gps --frame tests/data/skyreg_real/chicago_frame_000496.npz --out "$out/chicago_gps.npz"
step "The benchmark protocol on the ground truth itself (must be 0 m)" \
  "$bin" eval -q --gt tests/data/skyreg_real/chicago_frame_000496.npz --pred "$out/chicago_gps.npz"
step "The benchmark protocol on a folder of predictions (noise, holes, other resolutions, a missing and a failed file)" \
  "$bin" eval --gt tests/data/eval_cases/gt --pred tests/data/eval_cases/pred \
  --json "$out/eval.json" --csv "$out/eval_per_image.csv"
printf '\nWrote %s/eval.json and %s/eval_per_image.csv\n' "$out" "$out"
