#!/usr/bin/python3
"""Writes the PyTorch checkpoint fixtures of tests/io/test_checkpoint.cpp with Debian's python3-torch
(torch.save, the real writer) and the values they hold as .npy files (read by numpy, not by the code
under test). Run from this folder: /usr/bin/python3 make_fixtures.py
"""
import argparse
import collections
import io
import os
import zipfile

import numpy as np
import torch

torch.manual_seed(7)
base = torch.arange(12, dtype=torch.float32) * 0.25 - 1.0
state = collections.OrderedDict()
state["f32"] = torch.randn(2, 3)
state["f16"] = torch.randn(4).half()
state["bf16"] = torch.randn(3, 2).bfloat16()
state["f64"] = torch.randn(2, 2, dtype=torch.float64)
state["i64"] = torch.tensor([[-3, 5], [2**40, -(2**35)]], dtype=torch.int64)
state["i32"] = torch.tensor([7, -9], dtype=torch.int32)
state["u8"] = torch.tensor([0, 255, 17], dtype=torch.uint8)
state["flag"] = torch.tensor([True, False, True])
state["transposed"] = torch.randn(3, 4).t()             # non-contiguous: strides (1, 4)
state["head"] = base[0:4]                               # three views of one storage ...
state["tail"] = base[4:12].view(2, 4)                   # ... at offset 4
state["strided"] = base[1::3]                           # ... with stride 3
state["scalar"] = torch.tensor(2.5)                     # 0-d
state["empty"] = torch.zeros(0, 4)
state["param"] = torch.nn.Parameter(torch.randn(2, 2))  # torch._utils._rebuild_parameter
state["num_batches_tracked"] = torch.tensor(11)
state["not_a_tensor"] = [1, 2, 3]                       # left out by the reader

expect = {k: (v.detach().float() if v.dtype == torch.bfloat16 else v.detach()).contiguous().numpy()
          for k, v in state.items() if torch.is_tensor(v)}
os.makedirs("expected", exist_ok=True)
for k, v in expect.items():
    np.save(f"expected/{k}.npy", v)

args = argparse.Namespace(model="AsymmetricMASt3R(enc_depth=2, dec_depth=2)", lr=1e-4, batch_size=8,
                          amp=True, resume=None, dataset="1000 @ Habitat(...)", img_size=(512, 384))


class Evil:  # unpickling this would run a shell command; a reader must never call it
    def __reduce__(self):
        return (os.system, ("touch /tmp/skyreg_pickle_executed",))


torch.save({"model": state, "args": args, "epoch": 12, "best_so_far": np.float64(0.125), "evil": Evil()},
           "released_style.pth")
torch.save(state, "bare_state_dict.pth")
torch.save({"state_dict": {"w": torch.ones(2)}, "args": {"model": "AsymmetricMASt3R(enc_depth=1)"}},
           "state_dict_key.pth")
torch.save({"model": {"w": torch.ones(3)}}, "legacy.pth", _use_new_zipfile_serialization=False)
torch.save({"model": torch.nn.Linear(2, 2)}, "pickled_module.pth")
torch.save({"model": {"c": torch.ones(2, dtype=torch.complex64)}}, "complex.pth")

# The same checkpoint as a big-endian machine writes it: byteorder "big", every storage byte-swapped.
# torch.save numbers storages "0", "1", ... in the order it meets them (the state dict comes first).
element_size = {}
for t in state.values():
    if torch.is_tensor(t):
        element_size.setdefault(t.storage().data_ptr() if t.numel() else id(t), t.element_size())
sizes = list(element_size.values())
with zipfile.ZipFile("released_style.pth") as z, zipfile.ZipFile("big_endian.pth", "w", zipfile.ZIP_STORED) as out:
    names = z.namelist()
    prefix = names[0].split("/")[0]
    for name in names:
        data = z.read(name)
        if name == f"{prefix}/byteorder":
            data = b"big"
        elif name.startswith(f"{prefix}/data/"):
            size = sizes[int(name.split("/")[-1])]
            data = np.frombuffer(data, dtype=np.uint8).reshape(-1, size)[:, ::-1].tobytes()
        out.writestr(name, data)
    if f"{prefix}/byteorder" not in names:  # PyTorch < 2.1 writes none (and means little-endian)
        out.writestr(f"{prefix}/byteorder", b"big")
assert torch.load("bare_state_dict.pth")["f64"].equal(state["f64"])  # (never torch.load the Evil one)
print("wrote", sorted(f for f in os.listdir(".") if f.endswith(".pth")))

# A hand-made record whose tensor claims 10 elements of a 6-element storage (a reader must refuse it).
import pickle


class Overreach:
    def __reduce__(self):
        return (torch._utils._rebuild_tensor_v2, (FakeStorage(), 0, (10,), (1,), False, collections.OrderedDict()))


class FakeStorage:
    pass


class RecordPickler(pickle.Pickler):
    def persistent_id(self, obj):
        return ("storage", torch.FloatStorage, "0", "cpu", 6) if isinstance(obj, FakeStorage) else None


buf = io.BytesIO()
RecordPickler(buf, protocol=2).dump({"model": {"w": Overreach()}})
with zipfile.ZipFile("overreach.pth", "w", zipfile.ZIP_STORED) as out:
    out.writestr("overreach/data.pkl", buf.getvalue())
    out.writestr("overreach/data/0", np.zeros(6, np.float32).tobytes())

# Plain pickles of every protocol, for the pickle reader itself.
os.makedirs("pickles", exist_ok=True)
loop = []
loop.append(loop)
value = {"a": [1, 2.5, "x", None, True, -(2**31)], "b": (b"by", -7, 2**70, 1e-300), "c": {1, 2},
         "n": argparse.Namespace(model="M(x=1)"), "loop": loop, "o": collections.OrderedDict(k=1)}
for proto in range(6):
    with open(f"pickles/protocol{proto}.pkl", "wb") as f:
        pickle.dump(value, f, protocol=proto)

# A zip that is no checkpoint (an .npz-like archive).
with zipfile.ZipFile("arrays.npz", "w") as out:
    buf = io.BytesIO()
    np.save(buf, np.arange(3))
    out.writestr("a.npy", buf.getvalue())
