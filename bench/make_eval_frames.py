#!/usr/bin/env python3
"""Benchmark data: N full-size (1080x1920) SkyReg eval NPZ frames and float32/float64 predictions.
Usage: make_eval_frames.py OUT_DIR N [--store]   (np.savez_compressed by default, like the dataset)"""
import sys
from pathlib import Path

import numpy as np

R = 6371008.8
out, n = Path(sys.argv[1]), int(sys.argv[2])
save = np.savez if "--store" in sys.argv else np.savez_compressed
rng = np.random.default_rng(0)
h, w = 1080, 1920
v, u = np.mgrid[0:h, 0:w].astype(np.float64)
for i in range(n):
    lat0, lon0 = 41.85 + 0.01 * i, -87.66
    lat = lat0 + (v / h - 0.5) * 300 / R * 180 / np.pi
    lon = lon0 + (u / w - 0.5) * 300 / (R * np.cos(np.deg2rad(lat0))) * 180 / np.pi
    (out / "gt").mkdir(parents=True, exist_ok=True)
    (out / "pred").mkdir(parents=True, exist_ok=True)
    mask = np.ones((h, w), bool)
    mask[: h // 10] = False  # sky
    save(out / "gt" / f"frame_{i:06d}.npz", lat_deg=lat, lon_deg=lon,
         alt_m=180 + rng.normal(0, 2, (h, w)), valid_mask=mask,
         intrinsics=np.eye(3, dtype=np.float32), cam2world=np.eye(4, dtype=np.float32),
         mean_earth_radius_m=np.float64(R))
    noise = 10.0 + 5 * i
    plat = lat + rng.normal(0, noise, (h, w)) / R * 180 / np.pi
    plon = lon + rng.normal(0, noise, (h, w)) / (R * np.cos(np.deg2rad(lat0))) * 180 / np.pi
    pmask = rng.random((h, w)) > 0.05
    save(out / "pred" / f"frame_{i:06d}.npz", lat_deg=plat, lon_deg=plon, valid_mask=pmask)
