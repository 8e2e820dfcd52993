#!/usr/bin/env bash
# tools/convert_checkpoint.py on a PyTorch checkpoint shaped like the official ones ({'model': state
# dict, 'args': Namespace(model=...)}) made from the tiny reference fixture: the converted file must
# load in skyreg and reproduce the fixture. Skipped (77) without Python's torch (python3-torch).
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
torch.save({"model": sd, "args": argparse.Namespace(model=meta["model"]), "epoch": 3}, sys.argv[2])
PY
"$py" "$src/tools/convert_checkpoint.py" "$tmp/ckpt.pth" "$tmp/conv.safetensors" --dtype bf16 \
  --head-overrides "feature_dim=32,last_dim=16,layer_dims=[16,32,64,128]" > /dev/null
"$py" "$src/tools/convert_checkpoint.py" "$tmp/ckpt.pth" "$tmp/conv32.safetensors" \
  --head-overrides "feature_dim=32,last_dim=16,layer_dims=[16,32,64,128]" > /dev/null
"$skyreg" model info --weights "$tmp/conv.safetensors" | grep -q "stored as BF16"
"$skyreg" model run --weights "$tmp/conv32.safetensors" --inputs "$src/tests/data/mast3r_tiny/io.safetensors" \
  --out "$tmp/out.safetensors" > /dev/null
"$py" - "$tmp/out.safetensors" "$src/tests/data/mast3r_tiny/io.safetensors" <<'PY'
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
print("converted checkpoint reproduces the reference fixture")
PY
