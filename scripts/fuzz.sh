#!/usr/bin/env bash
# `make fuzz`: builds the libFuzzer targets with clang (ASan + UBSan) and runs each for FUZZ_SECONDS
# (default 60) or FUZZ_RUNS executions, whichever comes first, from seed corpora made of tests/data;
# FUZZ_TARGETS="las npy" picks targets, FUZZ_PARALLEL=2 runs that many at once. Per-target figures land in
# build-fuzz/stats/<target>.txt, crashes in build-fuzz/crashes/<target>/;
# minimise them (`build-fuzz/fuzz/fuzz_<t> -minimize_crash=1 FILE`) and keep them in
# tests/data/fuzz-regressions/<t>/, which ctest replays on every build.
set -euo pipefail
seconds=${FUZZ_SECONDS:-60}
runs=${FUZZ_RUNS:--1}
parallel=${FUZZ_PARALLEL:-1}
build=build-fuzz
command -v clang++ >/dev/null || { echo "make fuzz needs clang (apt-get install clang libclang-rt-14-dev)" >&2; exit 1; }
CC=clang CXX=clang++ cmake -S . -B $build -DSKYREG_FUZZ=ON -DSKYREG_WITH_TORCH=OFF -DSKYREG_BUILD_TESTS=OFF -DSKYREG_BUILD_BENCH=OFF \
  -DCMAKE_BUILD_TYPE=RelWithDebInfo > /dev/null
read -r -a targets <<< "${FUZZ_TARGETS:-npy npz safetensors pth pickle eval_json las mast3r_config json_files}"
cmake --build $build -j "$(nproc)" --target "${targets[@]/#/fuzz_}"
corpus=$build/corpus
mkdir -p $corpus/{npy,npz,safetensors,pth,pickle,eval_json,las,mast3r_config,json_files}
cp tests/data/numpy/*.npy $corpus/npy/
find tests/data/eval_cases tests/data/numpy -name '*.npz' -size -400k -exec cp {} $corpus/npz/ \;
python3 - "$corpus/safetensors" <<'PY'
import json, struct, sys
def write(path, header, payload):
    h = json.dumps(header).encode(); h += b" " * ((8 - len(h) % 8) % 8)
    open(path, "wb").write(struct.pack("<Q", len(h)) + h + payload)
d = sys.argv[1]
write(f"{d}/f32.safetensors", {"__metadata__": {"model": "Tiny(x=1)"}, "w": {"dtype": "F32", "shape": [2, 2], "data_offsets": [0, 16]}}, bytes(16))
write(f"{d}/mixed.safetensors", {"a": {"dtype": "F16", "shape": [3], "data_offsets": [0, 6]}, "b": {"dtype": "BF16", "shape": [1], "data_offsets": [6, 8]}}, bytes(8))
PY
cp tests/data/pytorch/*.pth $corpus/pth/  # torch.save's own files (make_fixtures.py), odd ones included
cp tests/data/pytorch/pickles/*.pkl $corpus/pickle/
python3 -c "import sys, zipfile; sys.stdout.buffer.write(zipfile.ZipFile(sys.argv[1]).read('released_style/data.pkl'))" tests/data/pytorch/released_style.pth > $corpus/pickle/checkpoint.pkl
cp tests/data/fuzz-regressions/mast3r_config/* $corpus/mast3r_config/  # the fixture's and the official strings
cp tests/data/fuzz-regressions/json_files/* $corpus/json_files/  # a manifest, a camera file, wrong types
cp tests/data/fuzz-regressions/las/* $corpus/las/  # tiny LAS 1.2/1.4 files from our writer, and a truncated one
cp tests/data/eval_cases/expected_numpy.json $corpus/eval_json/ 2>/dev/null || true
printf '{"tool":"skyreg eval","radius_m":6371008.8,"total":2,"per_image":[{"index":0,"name":"a","status":"ok","dense_median_m":1.5,"median_gps_m":2,"gt_shape":[4,5]},{"index":1,"name":"b","status":"missing"}]}' > $corpus/eval_json/small.json
mkdir -p $build/crashes $build/stats
fuzz_one() {
  local t=$1
  mkdir -p $build/crashes/$t $build/corpus-out/$t
  local start=$SECONDS
  ASAN_OPTIONS=detect_leaks=1:allocator_may_return_null=1 UBSAN_OPTIONS=print_stacktrace=1 \
    $build/fuzz/fuzz_$t -max_total_time="$seconds" -runs="$runs" -rss_limit_mb=2048 -malloc_limit_mb=1024 \
    -max_len=262144 -artifact_prefix=$build/crashes/$t/ -print_final_stats=1 $build/corpus-out/$t $corpus/$t \
    > $build/stats/$t.log 2>&1 || true
  { echo "target $t: $((SECONDS - start)) s"
    grep -E "stat::number_of_executed_units|stat::peak_rss_mb|ERROR|SUMMARY|crash-|leak-" $build/stats/$t.log
    grep -E "^#[0-9]+.*(DONE|INITED|REDUCE|NEW|pulse)" $build/stats/$t.log | tail -1
    echo "crashes kept: $(find $build/crashes/$t -type f | wc -l)"; } > $build/stats/$t.txt
  cat $build/stats/$t.txt
}
echo "== fuzzing ${targets[*]}: ${seconds}s or ${runs} runs each, ${parallel} at a time"
for t in "${targets[@]}"; do
  while [ "$(jobs -rp | wc -l)" -ge "$parallel" ]; do wait -n; done
  fuzz_one "$t" &
done
wait
