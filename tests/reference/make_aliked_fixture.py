#!/usr/bin/env python3
"""Makes tests/data/aliked/: the authors' ALIKED outputs on two small images, for the C++ parity test.

Run once, by hand, outside CI (nothing of the authors' code enters this repository; it is imported
from a checkout given on the command line):

  git --git-dir=<Shiaoming/ALIKED mirror> archive 683d7c6 nets | tar -x -C /tmp/aliked_ref
  apt-get install python3-torchvision          # Debian 0.14.1: its compiled CPU deform_conv2d
  /usr/bin/python3 tests/reference/make_aliked_fixture.py /tmp/aliked_ref models/aliked tests/data/aliked

The image is drawn here from a fixed seed (shapes, gradients and noise, so that the detector finds
a few dozen keypoints) and saved as PNG; each variant x image gives one .npz:
  score_map [H,W], keypoints [N,2] (pixels, threshold mode), scores [N], dispersity [N],
  descriptors [N,dim], topk_keypoints [K,2] / topk_descriptors [K,dim] (top_k = 64),
  x4 [C4,Hp/32,Wp/32] (the deepest block's output), feature_samples [S,dim] at fixed pixels
  (sample_yx [S,2]), so a mismatch can be traced to the dense map or to detection / SDDH.
"""
import os
import sys

import numpy as np
import torch
from PIL import Image

ref_dir, weights_dir, out_dir = sys.argv[1:4]
sys.modules["custom_ops"] = None  # the fallback patch extraction, as LightGlue's (see docs/notes/aliked_architecture.md)
sys.path.insert(0, ref_dir)
from nets.aliked import ALIKED  # noqa: E402  (the authors' code)

os.makedirs(out_dir, exist_ok=True)


def draw_image(w, h, seed):
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    img = np.stack([40 + 0.8 * xx, 60 + 0.9 * yy, 120 + 0.3 * (xx - yy)], axis=-1)
    for _ in range(14):  # rectangles ("roofs")
        x0, y0 = rng.integers(0, w - 8), rng.integers(0, h - 8)
        x1, y1 = x0 + rng.integers(6, 30), y0 + rng.integers(6, 24)
        img[y0:y1, x0:x1] = rng.integers(0, 256, 3)
    for _ in range(8):  # discs ("trees")
        cx, cy, r = rng.integers(0, w), rng.integers(0, h), rng.integers(3, 9)
        img[(xx - cx) ** 2 + (yy - cy) ** 2 < r * r] = rng.integers(0, 256, 3)
    img += rng.normal(0, 6, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def dump(variant, name, rgb):
    net = ALIKED(variant, device="cpu", top_k=-1, scores_th=0.2, n_limit=5000, load_pretrained=False)
    net.load_state_dict(torch.load(os.path.join(weights_dir, variant + ".pth"), map_location="cpu"), strict=True)
    net.eval()
    taps = {}
    net.block4.register_forward_hook(lambda m, i, o: taps.__setitem__("x4", o.detach().clone()))
    h, w = rgb.shape[:2]
    img = torch.from_numpy(rgb).permute(2, 0, 1).float().div(255).unsqueeze(0)
    with torch.no_grad():  # not net.run / forward: they call torch.cuda.synchronize()
        feature_map, score_map = net.extract_dense_map(img)
        kpts, scores, disp = net.dkd(score_map)
        descs, _ = net.desc_head(feature_map, kpts)
        net.dkd.top_k = 64
        tk, _, _ = net.dkd(score_map)
        tdescs, _ = net.desc_head(feature_map, tk)
    wh = torch.tensor([w - 1, h - 1], dtype=torch.float32)
    rng = np.random.default_rng(7)
    sample_yx = np.stack([rng.integers(0, h, 12), rng.integers(0, w, 12)], axis=1)
    fm = feature_map[0].numpy()
    np.savez_compressed(
        os.path.join(out_dir, f"{variant}_{name}.npz"),
        score_map=score_map[0, 0].numpy(),
        keypoints=(wh * (kpts[0] + 1) / 2).numpy(),
        scores=scores[0].numpy(),
        dispersity=disp[0].numpy(),
        descriptors=descs[0].numpy(),
        topk_keypoints=(wh * (tk[0] + 1) / 2).numpy(),
        topk_descriptors=tdescs[0].numpy(),
        x4=taps["x4"][0].numpy(),
        sample_yx=sample_yx.astype(np.int64),
        feature_samples=fm[:, sample_yx[:, 0], sample_yx[:, 1]].T.copy(),
    )
    print(variant, name, rgb.shape, "keypoints", kpts[0].shape[0])


images = {"128x96": draw_image(128, 96, 1), "120x90": draw_image(120, 90, 2)}  # 120x90: replicate padding
for name, rgb in images.items():
    Image.fromarray(rgb).save(os.path.join(out_dir, f"image_{name}.png"))
for variant in ["aliked-t16", "aliked-n16", "aliked-n16rot"]:
    for name, rgb in images.items():
        dump(variant, name, rgb)
