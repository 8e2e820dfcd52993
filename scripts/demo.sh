#!/usr/bin/env bash
# `make demo`: what skyreg does today, on data it makes itself and the files shipped in tests/data.
set -euo pipefail
build=${1:-build}
bin="$build/skyreg"
out=out/demo
mkdir -p "$out"
step() { printf '\n\033[1m== %s\033[0m\n$ %s\n' "$1" "${*:2}"; "${@:2}"; }

step "A synthetic benchmark scene with exact ground truth (reference tile + drone views)" \
  "$bin" synth --preset demo --scenes 1 --views 3 --seed 1 --out "$out/synth"
step "What is a drone view's annotation?" \
  "$bin" info "$out/synth/scene_000/queries/query_000.npz"
step "What is the reference tile?" \
  "$bin" info "$out/synth/scene_000/reference/tile.tif"
step "The benchmark protocol on ground truth against itself (must be 0 m)" \
  "$bin" eval -q --gt "$out/synth/scene_000/queries" --pred "$out/synth/scene_000/queries"
q="$out/synth/scene_000/queries/query_000"
ref="$out/synth/scene_000/reference"
step "Register a drone view: point-map geometry, geo-anchored (oracle point maps: the geometry alone)" \
  "$bin" register --query "$q.png" --reference "$ref/tile.tif" --dem "$ref/dsm.tif" --method pointmap-anchored \
  --backbone oracle --query-npz "$q.npz" --out "$out/register"
step "Every method on the scene's views, with the paper's two tables" \
  "$bin" bench -q --data "$out/synth" --methods pointmap-anchored,homography,pnp-dem,center --out "$out/bench"
step "The training loop for a few seconds on this scene (logs, checkpoints, validation; far too short to learn)" \
  "$bin" train --data "$out/synth" --split all --val-split all --steps 40 --size 64 --batch 2 --lr 1e-3 --warmup 5 \
  --checkpoint-every 20 --val-every 40 --out "$out/train" --quiet
# The learned model ships once one beats the homography baseline (docs/training.md).
if [ -f models/skyreg-tiny-synth.safetensors ]; then
  step "The learned model (models/skyreg-tiny-synth.safetensors, skyreg train on synthetic urban data) next to the baselines" \
    "$bin" bench -q --data "$out/synth" --methods pointmap-anchored,homography,center --backbone mast3r \
    --weights models/skyreg-tiny-synth.safetensors --out "$out/bench_learned"
fi
step "A real SkyReg-Bench Urban frame (Chicago): which Earth model do its annotations use?" \
  "$bin" info tests/data/skyreg_real/chicago_frame_000496.npz
step "The benchmark protocol on a folder of predictions (noise, holes, other resolutions, a missing and a failed file)" \
  "$bin" eval --gt tests/data/eval_cases/gt --pred tests/data/eval_cases/pred \
  --json "$out/eval.json" --csv "$out/eval_per_image.csv"
printf '\nLook at %s/synth/scene_000/preview.png (reference | drone view), %s/register/overlay.png (the\nregistered view in green on the tile), %s/bench/error_cdf.png; results in %s/eval.json\n' "$out" "$out" "$out" "$out"
