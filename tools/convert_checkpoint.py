#!/usr/bin/env python3
"""Convert an official MASt3R / DUSt3R / AerialMegaDepth / SkyReg PyTorch checkpoint (.pth) into the
safetensors file skyreg loads: the state dict, with the reference constructor string in the metadata
entry `model` (and optional `head_overrides`, `config`), so `skyreg model info|run` and
`--backbone mast3r --weights OUT` need no Python.

Needs Python with PyTorch (only to unpickle the checkpoint); skyreg itself never needs Python.

    python3 tools/convert_checkpoint.py MASt3R_ViTLarge_BaseDecoder_512_catmlpdpt_metric.pth mast3r.safetensors
    python3 tools/convert_checkpoint.py ckpt.pth out.safetensors --dtype f16
    python3 tools/convert_checkpoint.py ckpt.pth out.safetensors --model "AsymmetricMASt3R(...)"   # no args inside
"""
import argparse
import json
import struct
import sys


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkpoint", help="the .pth file (a dict with 'model' and 'args', or a bare state dict)")
    ap.add_argument("out", help="the .safetensors file to write")
    ap.add_argument("--dtype", choices=["f32", "f16", "bf16"], default="f32", help="stored precision (default f32)")
    ap.add_argument("--model", help="constructor string, when the checkpoint does not carry args.model")
    ap.add_argument("--head-overrides", default="", help="e.g. feature_dim=32,last_dim=16,layer_dims=[16,32,64,128]")
    a = ap.parse_args()
    try:
        import torch
    except ImportError:
        sys.exit("convert_checkpoint.py: PyTorch is needed to read .pth files (pip install torch)")

    ckpt = torch.load(a.checkpoint, map_location="cpu", weights_only=False) if "weights_only" in \
        torch.load.__code__.co_varnames else torch.load(a.checkpoint, map_location="cpu")
    state = ckpt.get("model", ckpt) if isinstance(ckpt, dict) else ckpt
    model = a.model
    if model is None and isinstance(ckpt, dict) and "args" in ckpt:
        args = ckpt["args"]
        model = getattr(args, "model", None) or (args.get("model") if isinstance(args, dict) else None)
    if not model:
        sys.exit("convert_checkpoint.py: the checkpoint has no args.model; give the constructor string with --model")
    model = model.replace("\n", " ").strip()

    to = {"f32": torch.float32, "f16": torch.float16, "bf16": torch.bfloat16}[a.dtype]
    code = {"f32": "F32", "f16": "F16", "bf16": "BF16"}[a.dtype]
    header, blobs, offset = {}, [], 0
    for name in sorted(state):
        t = state[name]
        if not torch.is_tensor(t):
            continue
        t = t.detach().to("cpu").contiguous()
        if t.is_floating_point():
            t, dt = t.to(to), code
        else:
            t, dt = t.to(torch.int64), "I64"
        raw = t.view(torch.int16).numpy().tobytes() if t.dtype == torch.bfloat16 else t.numpy().tobytes()
        header[name] = {"dtype": dt, "shape": list(t.shape), "data_offsets": [offset, offset + len(raw)]}
        blobs.append(raw)
        offset += len(raw)
    meta = {"model": model, "converted_from": a.checkpoint}
    if a.head_overrides:
        meta["head_overrides"] = a.head_overrides
    header["__metadata__"] = meta
    h = json.dumps(header, separators=(",", ":")).encode()
    h += b" " * ((8 - len(h) % 8) % 8)
    with open(a.out + ".tmp", "wb") as f:  # written under a temporary name, then renamed
        f.write(struct.pack("<Q", len(h)))
        f.write(h)
        for b in blobs:
            f.write(b)
    import os
    os.replace(a.out + ".tmp", a.out)
    print(f"{a.out}: {len(blobs)} tensors, {offset / 2**20:.1f} MB ({a.dtype}); model = {model[:80]}...")


if __name__ == "__main__":
    main()
