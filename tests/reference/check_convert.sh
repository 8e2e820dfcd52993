#!/usr/bin/env bash
# A PyTorch checkpoint shaped like the official ones ({'model': state dict, 'args': Namespace(model=...),
# ...}), written by Debian's python3-torch from the tiny reference fixture (float32, as released):
#  - skyreg reads the .pth itself: `model info X.pth`, `model run --weights X.pth` reproduces the
#    fixture, and gives the same outputs, value for value, as its `skyreg model convert` safetensors;
#  - tools/convert_checkpoint.py's files load and reproduce the fixture too.
# Skipped (77) without Python's torch (python3-torch).
set -euo pipefail
skyreg=$1; src=$2
py=/usr/bin/python3; [ -x "$py" ] || py=python3
"$py" -c "import torch" 2>/dev/null || { echo "python3-torch missing: skipped"; exit 77; }
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT
"$py" - "$src/tests/data/mast3r_tiny/weights.safetensors" "$tmp/ckpt.pth" <<'PY'
import argparse, json, struct, sys, torch
raw = open(sys.argv[1], "rb").read()
n = struct.unpack("<Q", raw[:8])[0]
header = json.loads(raw[8:8 + n]); meta = header.pop("__metadata__")
sd = {}
for k, v in header.items():
    b, e = v["data_offsets"]
    assert v["dtype"] == "F16"
    sd[k] = torch.frombuffer(bytearray(raw[8 + n + b:8 + n + e]), dtype=torch.float16).reshape(v["shape"]).float()
import numpy as np
args = argparse.Namespace(model=meta["model"], lr=1e-4, batch_size=8, amp=True, resume=None, img_size=(512, 384))
torch.save({"model": sd, "args": args, "epoch": 3, "best_so_far": np.float64(0.25)}, sys.argv[2])
PY
"$py" "$src/tools/convert_checkpoint.py" "$tmp/ckpt.pth" "$tmp/conv.safetensors" --dtype bf16 \
  --head-overrides "feature_dim=32,last_dim=16,layer_dims=[16,32,64,128]" > /dev/null
"$py" "$src/tools/convert_checkpoint.py" "$tmp/ckpt.pth" "$tmp/conv32.safetensors" \
  --head-overrides "feature_dim=32,last_dim=16,layer_dims=[16,32,64,128]" > /dev/null
"$skyreg" model info --weights "$tmp/conv.safetensors" | grep -q "stored as BF16"
# skyreg on the .pth itself, and on its own conversion
"$skyreg" model info "$tmp/ckpt.pth" > "$tmp/info.txt"
grep -q "(pytorch, .* stored as F32)" "$tmp/info.txt"
grep -q "DPT sizes read from the tensor shapes" "$tmp/info.txt"
"$skyreg" info "$tmp/ckpt.pth" | grep -q "PyTorch checkpoint, 657 tensors"
"$skyreg" model run --weights "$tmp/ckpt.pth" --inputs "$src/tests/data/mast3r_tiny/io.safetensors" \
  --out "$tmp/out_pth.safetensors" > /dev/null
"$skyreg" model convert "$tmp/ckpt.pth" "$tmp/native.safetensors" > /dev/null
"$skyreg" model run --weights "$tmp/native.safetensors" --inputs "$src/tests/data/mast3r_tiny/io.safetensors" \
  --out "$tmp/out_native.safetensors" > /dev/null
"$skyreg" model convert "$tmp/ckpt.pth" "$tmp/native_bf16.safetensors" --dtype bf16 > /dev/null
"$skyreg" model info "$tmp/native_bf16.safetensors" | grep -q "(safetensors, .* stored as BF16)"
"$py" - "$tmp/ckpt.pth" "$tmp/noargs.pth" <<'PY'
import sys, torch
torch.save(torch.load(sys.argv[1], weights_only=False)["model"] if "weights_only" in torch.load.__code__.co_varnames
           else torch.load(sys.argv[1])["model"], sys.argv[2])
PY
if "$skyreg" model info "$tmp/noargs.pth" 2> "$tmp/err.txt"; then echo "a .pth without args.model was accepted"; exit 1; fi
grep -q "no args.model" "$tmp/err.txt"
[ "$(wc -l < "$tmp/err.txt")" = 1 ]
model=$("$py" -c "import json,struct,sys; r=open(sys.argv[1],'rb').read(); n=struct.unpack('<Q',r[:8])[0]; print(json.loads(r[8:8+n])['__metadata__']['model'])" "$src/tests/data/mast3r_tiny/weights.safetensors")
"$skyreg" model convert "$tmp/noargs.pth" "$tmp/noargs.safetensors" --model "$model" > /dev/null
"$skyreg" model info "$tmp/noargs.safetensors" > /dev/null
"$skyreg" model run --weights "$tmp/conv32.safetensors" --inputs "$src/tests/data/mast3r_tiny/io.safetensors" \
  --out "$tmp/out.safetensors" > /dev/null
"$py" - "$tmp/out_pth.safetensors" "$src/tests/data/mast3r_tiny/io.safetensors" "$tmp/out_native.safetensors" \
  "$tmp/out.safetensors" <<'PY'
import json, struct, sys
import numpy as np
def load(p):
    raw = open(p, "rb").read(); n = struct.unpack("<Q", raw[:8])[0]; h = json.loads(raw[8:8 + n]); h.pop("__metadata__", None)
    return {k: np.frombuffer(raw[8 + n + v["data_offsets"][0]:8 + n + v["data_offsets"][1]], dtype=np.float32).reshape(v["shape"])
            for k, v in h.items() if v["dtype"] == "F32"}
got, want = load(sys.argv[1]), load(sys.argv[2])
for k in want:
    if k in ("img1", "img2"): continue
    err = np.max(np.abs(got[k] - want[k]) - 1e-4 * np.abs(want[k]))
    assert err <= 1e-4, (k, err)
for extra in sys.argv[3:]:  # the same weights by another route: the same numbers, exactly
    other = load(extra)
    for k in got:
        assert np.array_equal(got[k], other[k]), (extra, k)
print("converted checkpoint reproduces the reference fixture")
PY
