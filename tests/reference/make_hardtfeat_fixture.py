#!/usr/bin/env python3
"""Makes models/hardtfeat/hardtfeat.pth and tests/data/hardtfeat/: HardTFeat's weights in a format
skyreg reads, and the authors' network's descriptors of a few patches, for the C++ parity test.

Run once, by hand, outside CI (the authors' code is imported from a checkout, never copied here):

  git --git-dir=<ducha-aiki/affnet mirror> show da7cf51:HardNet.py > /tmp/hardtfeat_ref/HardNet.py
  /usr/bin/python3 tests/reference/make_hardtfeat_fixture.py /tmp/hardtfeat_ref \
      <affnet checkout>/HardTFeat.pth models/hardtfeat tests/data/hardtfeat

The released HardTFeat.pth is a pre-1.6 PyTorch pickle ({'epoch', 'state_dict'}), which skyreg's
checkpoint reader refuses; its state_dict's tensors are saved again here, unchanged, as a plain
dict in the current format, without the unused SIFT.* buffers of the training-time SIFT module.
The fixture: patches.npy [N,1,32,32] float32 (drawn here from a fixed seed: gradients, edges,
blobs, noise, and a few constant patches, where the per-patch std is 0) and descriptors.npy [N,128]
from the authors' HardTFeatNet.forward in eval mode.
"""
import os
import sys

import numpy as np
import torch

ref_dir, weights, model_dir, out_dir = sys.argv[1:5]
sys.path.insert(0, ref_dir)
from HardNet import HardTFeatNet  # noqa: E402  (the authors' code)

os.makedirs(model_dir, exist_ok=True)
os.makedirs(out_dir, exist_ok=True)

state = torch.load(weights, map_location="cpu")["state_dict"]
kept = {k: v.clone().float().contiguous() for k, v in state.items() if not k.startswith("SIFT.")}
torch.save(kept, os.path.join(model_dir, "hardtfeat.pth"))

net = HardTFeatNet(sm=None)
net.load_state_dict(kept, strict=True)
net.eval()

rng = np.random.default_rng(20261221)
yy, xx = np.mgrid[0:32, 0:32].astype(np.float32)
patches = []
for i in range(60):
    p = rng.uniform(0, 1) * xx + rng.uniform(-1, 1) * yy + rng.normal(0, 4, (32, 32))
    for _ in range(rng.integers(1, 5)):  # discs and half-planes
        cx, cy, r = rng.uniform(0, 32, 2).tolist() + [rng.uniform(2, 10)]
        p[(xx - cx) ** 2 + (yy - cy) ** 2 < r * r] += rng.uniform(-80, 80)
        a = rng.uniform(0, np.pi)
        p[np.cos(a) * (xx - cx) + np.sin(a) * (yy - cy) > 0] += rng.uniform(-40, 40)
    patches.append(p + 128)
patches += [np.full((32, 32), 0.0, np.float32), np.full((32, 32), 77.0, np.float32)]  # constant
patches = np.stack(patches).astype(np.float32)[:, None]
with torch.no_grad():
    desc = net(torch.from_numpy(patches)).numpy()
np.save(os.path.join(out_dir, "patches.npy"), patches)
np.save(os.path.join(out_dir, "descriptors.npy"), desc.astype(np.float32))
print(patches.shape, desc.shape, np.abs(np.linalg.norm(desc, axis=1) - 1).max())
