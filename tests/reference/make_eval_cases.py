#!/usr/bin/env python3
"""Writes an evaluation folder pair (gt/, pred/) that exercises every path of the protocol:
noise, NaN holes, partial masks, the resize path (smaller and larger predictions), every prediction
layout, longitudes across +-180, a frame-NPZ ground truth, an empty overlap and a missing prediction.

Usage: make_eval_cases.py OUT_DIR [SEED] [SCALE]   (images are 48*SCALE x 64*SCALE; default 2)
"""
import sys
from pathlib import Path

import numpy as np

R = 6371008.8


def save(path, **arrays):
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **arrays)


def eval_gt(rng, h, w, lat0, lon0, span_m=300.0):
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    lat = lat0 + (v / h - 0.5) * span_m / R * 180 / np.pi
    lon = lon0 + (u / w - 0.5) * span_m / (R * np.cos(np.deg2rad(lat0))) * 180 / np.pi
    lon = (lon + 180.0) % 360.0 - 180.0
    alt = 180.0 + rng.normal(0, 3, (h, w))
    k = np.array([[w, 0, w / 2 - 0.5], [0, w, h / 2 - 0.5], [0, 0, 1]], np.float32)
    return dict(lat_deg=lat, lon_deg=lon, alt_m=alt, valid_mask=np.ones((h, w), bool), intrinsics=k,
                cam2world=np.eye(4, dtype=np.float32), mean_earth_radius_m=np.float64(R))


def noisy(rng, lat, lon, sigma_m, bias_m=0.0):
    dlat = (rng.normal(0, sigma_m, lat.shape) + bias_m) / R * 180 / np.pi
    dlon = rng.normal(0, sigma_m, lat.shape) / (R * np.cos(np.deg2rad(lat))) * 180 / np.pi
    return lat + dlat, (lon + dlon + 180.0) % 360.0 - 180.0


def main(out, seed=0, scale=2):
    np.seterr(invalid="ignore")
    rng = np.random.default_rng(seed)
    out = Path(out)
    gt, pred = out / "gt", out / "pred"
    h, w = 48 * scale, 64 * scale

    # 1: same size, Gaussian noise, lat_deg/lon_deg layout with a mask
    g = eval_gt(rng, h, w, 41.8536, -87.6616)
    save(gt / "chicago" / "a_noise.npz", **g)
    la, lo = noisy(rng, g["lat_deg"], g["lon_deg"], 8.0, 15.0)
    save(pred / "chicago" / "a_noise.npz", lat_deg=la, lon_deg=lo, valid_mask=np.ones((h, w), bool))

    # 2: NaN holes, no mask (mask = finite), float32 lat/lon layout, matched by file name only
    g = eval_gt(rng, h, w, 47.6062, -122.3321)
    save(gt / "seattle" / "b_holes.npz", **g)
    la, lo = noisy(rng, g["lat_deg"], g["lon_deg"], 25.0)
    holes = rng.random((h, w)) < 0.2
    la[holes] = np.nan
    lo[rng.random((h, w)) < 0.05] = np.inf
    save(pred / "b_holes.npz", lat=la.astype(np.float32), lon=lo.astype(np.float32))

    # 3: partial masks on both sides, 'valid' key, and GT NaNs outside its mask
    g = eval_gt(rng, h, w, 37.7749, -122.4194)
    gm = rng.random((h, w)) > 0.3
    g["valid_mask"] = gm
    g["lat_deg"][~gm & (rng.random((h, w)) < 0.5)] = np.nan
    save(gt / "sf" / "c_masks.npz", **g)
    la, lo = noisy(rng, np.nan_to_num(g["lat_deg"], nan=37.7749), g["lon_deg"], 40.0, -30.0)
    save(pred / "sf" / "c_masks.npz", lat=la, lon=lo, valid=(rng.random((h, w)) > 0.25).astype(np.uint8))

    # 4: smaller prediction (resize path), gps (H, W, 3) layout, NaN holes that bilinear spreads
    g = eval_gt(rng, h, w, 40.4406, -79.9959)
    save(gt / "pittsburgh" / "d_resize_small.npz", **g)
    la, lo = noisy(rng, g["lat_deg"][::2, ::2], g["lon_deg"][::2, ::2], 5.0)
    la[rng.random(la.shape) < 0.02] = np.nan
    save(pred / "pittsburgh" / "d_resize_small.npz",
         gps=np.stack([la, lo, np.zeros_like(la)], axis=-1).astype(np.float32))

    # 5: larger prediction (downscale path), arr_0 layout, odd size
    g = eval_gt(rng, h, w, 40.4406, -80.0)
    save(gt / "pittsburgh" / "e_resize_large.npz", **g)
    big_h, big_w = int(h * 1.5) + 1, int(w * 1.5) + 3
    v, u = np.mgrid[0:big_h, 0:big_w].astype(np.float64)
    la = 40.4406 + ((v + 0.5) / big_h - 0.5) * 300 / R * 180 / np.pi
    lo = -80.0 + ((u + 0.5) / big_w - 0.5) * 300 / (R * np.cos(np.deg2rad(40.44))) * 180 / np.pi
    la, lo = noisy(rng, la, lo, 12.0)
    save(pred / "pittsburgh" / "e_resize_large.npz", arr_0=np.stack([la, lo], axis=-1))

    # 6: across the antimeridian, same size and resized
    g = eval_gt(rng, h, w, -16.5, 179.9995, span_m=600.0)
    save(gt / "fiji" / "f_dateline.npz", **g)
    la, lo = noisy(rng, g["lat_deg"], g["lon_deg"], 10.0)
    save(pred / "fiji" / "f_dateline.npz", lat_deg=la, lon_deg=lo)
    g2 = eval_gt(rng, h, w, 65.0, -179.9997, span_m=500.0)
    save(gt / "fiji" / "g_dateline_resize.npz", **g2)
    la, lo = noisy(rng, g2["lat_deg"][::2, ::2], g2["lon_deg"][::2, ::2], 6.0)
    save(pred / "fiji" / "g_dateline_resize.npz", lat=la, lon=lo)

    # 7: frame NPZ ground truth (depth + camera), with invalid depth
    fh, fw = h, w
    depth = rng.uniform(90, 250, (fh, fw)).astype(np.float32)
    depth[rng.random((fh, fw)) < 0.1] = 0
    depth[rng.random((fh, fw)) < 0.05] = np.inf
    lat0, lon0 = np.deg2rad(41.88), np.deg2rad(-87.63)
    pos = (R + 300.0) * np.array([np.cos(lat0) * np.cos(lon0), np.cos(lat0) * np.sin(lon0), np.sin(lat0)])
    frame = dict(depth=depth, width=np.int64(fw), height=np.int64(fh), fov_vertical=np.float64(50.0),
                 pos_ecef=pos, rot_euler_xyz_deg=np.array([25.0, -140.0, 60.0]))
    save(gt / "landmark" / "h_frame.npz", **frame)
    sys.path.insert(0, str(Path(__file__).parent))
    from numpy_protocol import load_gt
    flat, flon, fv = load_gt(gt / "landmark" / "h_frame.npz")
    la, lo = noisy(rng, np.nan_to_num(flat, nan=41.88), np.nan_to_num(flon, nan=-87.63), 3.0)
    save(pred / "landmark" / "h_frame.npz", lat_deg=la, lon_deg=lo, valid_mask=fv)

    # 8: empty overlap (masks disjoint): dense fails, median-GPS works
    g = eval_gt(rng, h, w, 41.85, -87.66)
    g["valid_mask"][:, w // 2:] = False
    save(gt / "chicago" / "i_no_overlap.npz", **g)
    pm = np.zeros((h, w), bool)
    pm[:, w // 2:] = True
    save(pred / "chicago" / "i_no_overlap.npz", lat_deg=g["lat_deg"], lon_deg=g["lon_deg"], valid_mask=pm)

    # 9: a ground truth without prediction
    save(gt / "chicago" / "j_missing.npz", **eval_gt(rng, h, w, 41.86, -87.65))

    # 10: a large error beyond every recall threshold
    g = eval_gt(rng, h, w, 41.87, -87.64)
    save(gt / "chicago" / "k_far.npz", **g)
    la, lo = noisy(rng, g["lat_deg"], g["lon_deg"], 20.0, 120.0)
    save(pred / "chicago" / "k_far.npz", lat_deg=la, lon_deg=lo)


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 0, int(sys.argv[3]) if len(sys.argv) > 3 else 2)
