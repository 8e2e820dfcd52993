#!/usr/bin/env bash
# Throughput and memory of `skyreg eval` against the NumPy protocol (tests/reference/numpy_protocol.py)
# on the same full-size frames, in the same run. Usage: eval_vs_numpy.sh SKYREG_BINARY [N_FRAMES]
set -euo pipefail
bin=$(realpath "$1")
n=${2:-8}
here=$(cd "$(dirname "$0")" && pwd)
py=/usr/bin/python3
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
export LC_ALL=C

measure() {  # label command... -> "label seconds maxrss_kb"
  local label=$1; shift
  /usr/bin/time -f "%e %M" -o "$work/time.txt" "$@" > /dev/null 2> "$work/err.txt" || { cat "$work/err.txt"; exit 1; }
  echo "$label $(cat "$work/time.txt")"
}

for mode in compressed stored; do
  rm -rf "$work/data"
  flag=""; [ $mode = stored ] && flag=--store
  "$py" "$here/make_eval_frames.py" "$work/data" "$n" $flag
  frame_mb=$("$py" -c "print(round((1080*1920*(8*3+1))/1e6, 1))")
  {
    measure numpy "$py" "$here/../tests/reference/numpy_protocol.py" "$work/data/gt" "$work/data/pred" "$work/ref.json"
    measure skyreg_1_thread "$bin" eval -q --threads 1 --gt "$work/data/gt" --pred "$work/data/pred" --json "$work/a.json"
    measure skyreg_2_threads "$bin" eval -q --threads 2 --gt "$work/data/gt" --pred "$work/data/pred" --json "$work/b.json"
    measure skyreg_1_image "$bin" eval -q --threads 1 --gt "$work/data/gt/frame_000000.npz" --pred "$work/data/pred/frame_000000.npz"
    measure skyreg_base "$bin" --version
  } > "$work/results.txt"
  "$py" - "$work/results.txt" "$n" "$mode" "$frame_mb" "$work/ref.json" "$work/b.json" <<'PY'
import json, sys
rows = {l.split()[0]: (float(l.split()[1]), int(l.split()[2]) / 1024) for l in open(sys.argv[1])}
n, mode, frame_mb = int(sys.argv[2]), sys.argv[3], float(sys.argv[4])
ref, ours = json.load(open(sys.argv[5])), json.load(open(sys.argv[6]))
worst = max(abs(a["dense_median_m"] - b["dense_median_m"]) for a, b in zip(ref["per_image"], ours["per_image"]))
base = rows["numpy"][0] / n
print(f"\n{n} frames of 1080x1920, {mode} NPZ (GT frame arrays: {frame_mb} MB); per-image medians agree to {worst:.2g} m")
print(f"{'run':18s} {'s/image':>8s} {'speed-up':>9s} {'peak RSS MB':>12s}")
for k, (t, rss) in rows.items():
    if k in ("skyreg_1_image", "skyreg_base"):
        continue
    print(f"{k:18s} {t / n:8.3f} {base / (t / n):8.1f}x {rss:12.0f}")
base, one, two = rows["skyreg_base"][1], rows["skyreg_1_image"][1], rows["skyreg_2_threads"][1]
print(f"memory beyond the process base ({base:.0f} MB: libraries): one worker {one - base:.0f} MB, "
      f"two workers {(two - base) / 2:.0f} MB each; one frame's GT arrays are {frame_mb} MB "
      f"(limit: twice that, {2 * frame_mb:.0f} MB)")
PY
done
