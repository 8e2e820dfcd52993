#!/usr/bin/env bash
# The learned path on a GPU: builds gpu/ (the network, the loss and the process group; none of the
# registration modules' libraries) against the installed PyTorch's libtorch, then runs
#   1. parity: the tiny reference fixture (tests/data/mast3r_tiny) on the GPU, TF32 off, within 1e-3;
#   2. time:   the official configuration on a 512x384 pair, float32 and bfloat16 autocast;
#   3. train:  two AdamW steps of the official configuration with two processes over NCCL on the one
#              GPU (NCCL refuses two ranks on one device in some versions: then Gloo over the same CUDA
#              tensors, and the refusal is reported), checking every rank ends with rank 0's weights.
# Each check prints one JSON line; all of them go to OUTDIR/gpu_check.jsonl, the log to OUTDIR/gpu_check.log.
#
#   scripts/gpu-check.sh prepare       here: stage header-only Eigen and nlohmann-json into build-gpu/third_party
#   scripts/gpu-check.sh run [OUTDIR]  on the device machine (after prepare, carrying build-gpu/third_party)
#   scripts/gpu-check.sh cpu [OUTDIR]  here: the same reduced build against Debian's libtorch, checks on the CPU
#                                      (official sizes replaced by the tiny configuration), to test the script
# With the device tool: `scripts/gpu-check.sh prepare`, then run `scripts/gpu-check.sh run "$OUT"` with
# carry ["build-gpu/third_party"] and a 600 s limit. Budget on a device: build ~2 min, checks ~2 min;
# each check is cut at 2-4 min (a hung NCCL rendezvous must not eat the device's time).
set -euo pipefail
cd "$(dirname "$0")/.."
mode=${1:-}
work=${SKYREG_GPU_WORK:-build-gpu}  # build folder (the ctest gpu_check_reduced_build uses its own)
out=${2:-$work/out}
third=$work/third_party

stage() {
  rm -rf "$third"
  mkdir -p "$third/eigen3"
  cp -r /usr/include/eigen3/Eigen "$third/eigen3/"
  cp -r /usr/include/nlohmann "$third/"
  echo "gpu-check: staged $(du -sh "$third" | cut -f1) of headers in $third (carry it to the device)"
}

python_for_torch() {
  for py in python3 /usr/bin/python3; do
    if "$py" -c 'import torch' 2>/dev/null; then echo "$py"; return 0; fi
  done
  echo "gpu-check: no python3 with torch: PyTorch's libtorch is found through torch.utils.cmake_prefix_path" >&2
  exit 1
}

build() {
  local py prefix
  py=$(python_for_torch)
  prefix=$("$py" -c 'import torch.utils; print(torch.utils.cmake_prefix_path)')
  "$py" -c 'import torch; print("gpu-check: torch", torch.__version__, "cuda", torch.version.cuda, "available", torch.cuda.is_available())'
  [ -d "$third/eigen3/Eigen" ] || { echo "gpu-check: $third is missing: run 'scripts/gpu-check.sh prepare' here first" >&2; exit 1; }
  local t0=$SECONDS
  cmake -S gpu -B $work/build -DCMAKE_PREFIX_PATH="$prefix" -DSKYREG_THIRD_PARTY="$(cd "$third" && pwd)" \
    -DCMAKE_BUILD_TYPE=Release >$work/cmake.log 2>&1 || { tail -30 $work/cmake.log; exit 1; }
  cmake --build $work/build -j"$(nproc)" >$work/make.log 2>&1 || { grep -m20 -E "error|Error" $work/make.log; exit 1; }
  echo "gpu-check: built gpu_check in $((SECONDS - t0)) s"
}

checks() {  # $1 device, $2 configuration for time and train
  local dev=$1 cfg=$2 bin=$work/build/gpu_check fail=0 port=$((29000 + RANDOM % 1000))
  mkdir -p "$out"
  : >"$out/gpu_check.jsonl"
  run_one() { "$@" | tee -a "$out/gpu_check.jsonl" || fail=1; }
  run_one timeout 120 "$bin" parity tests/data/mast3r_tiny --device "$dev"
  run_one timeout 240 "$bin" time --device "$dev" --config "$cfg" --repeats 10
  local backend=gloo
  [ "$dev" = cuda ] && backend=nccl
  train_pair() {
    local b=$1 pids=() r
    for r in 0 1; do
      SKYREG_DIST_BACKEND=$b WORLD_SIZE=2 RANK=$r MASTER_ADDR=127.0.0.1 MASTER_PORT=$port \
        timeout 240 "$bin" train --device "$dev" --config "$cfg" --steps 2 >"$out/train_${b}_$r.json" 2>"$out/train_${b}_$r.err" &
      pids+=($!)
    done
    local ok=0
    for r in 0 1; do wait "${pids[$r]}" || ok=1; done
    return $ok
  }
  if ! train_pair "$backend"; then
    echo "gpu-check: two-process training over $backend failed:"
    cat "$out/train_${backend}_0.err" "$out/train_${backend}_1.err" | grep -v '^$' | head -5
    if [ "$backend" = nccl ]; then
      port=$((port + 1))
      echo "gpu-check: again over gloo with the same CUDA tensors"
      train_pair gloo || fail=1
      backend=gloo
    else
      fail=1
    fi
  fi
  cat "$out/train_${backend}_0.json" "$out/train_${backend}_1.json" | tee -a "$out/gpu_check.jsonl"
  grep -q '"ok":false' "$out/gpu_check.jsonl" && fail=1
  if [ "$dev" = cuda ] && command -v nvidia-smi >/dev/null; then
    nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | sed 's/^/gpu-check: /'
  fi
  [ $fail = 0 ] && echo "gpu-check: all checks passed" || echo "gpu-check: a check FAILED"
  return $fail
}

case "$mode" in
  prepare) stage ;;
  run)
    mkdir -p "$out"
    { build && checks cuda official; } 2>&1 | tee "$out/gpu_check.log"
    exit "${PIPESTATUS[0]}"
    ;;
  cpu)
    [ -d "$third/eigen3/Eigen" ] || stage
    mkdir -p "$out"
    { build && checks cpu tiny; } 2>&1 | tee "$out/gpu_check.log"
    exit "${PIPESTATUS[0]}"
    ;;
  *)
    sed -n '2,18p' "$0" | sed 's/^# \{0,1\}//'
    exit 2
    ;;
esac
