#!/usr/bin/env python3
"""Independent float64 NumPy implementation of the SkyReg benchmark protocol (shared DESIGN.md),
used only by the test suite and the benchmarks to check `skyreg eval`.

Ground truth: SkyReg eval NPZ (lat_deg/lon_deg/valid_mask) or frame NPZ (depth + camera, lat/lon on
the sphere). Predictions: lat+lon | lat_deg+lon_deg | gps | arr_0, mask valid_mask | valid | finite.
A prediction of another size is resized to the GT size with OpenCV in float32 (lon via sin/cos,
invalid pixels NaN first), the mask with nearest neighbour. Dense GE = median Haversine distance
over pixels valid in both; median-GPS = distance between the per-map median lat/lon points (the
longitudes' median taken where they lie together, across the antimeridian too). Recall counts GE <= tau.

Usage: numpy_protocol.py GT_ROOT PRED_ROOT OUT.json
"""
import json
import math
import sys
from pathlib import Path

import cv2
import numpy as np

R_EARTH = 6371008.8


def rotation_xyz_intrinsic_deg(angles):
    a, b, c = np.deg2rad(np.asarray(angles, dtype=np.float64))
    rx = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    ry = np.array([[math.cos(b), 0, math.sin(b)], [0, 1, 0], [-math.sin(b), 0, math.cos(b)]])
    rz = np.array([[math.cos(c), -math.sin(c), 0], [math.sin(c), math.cos(c), 0], [0, 0, 1]])
    return rx @ ry @ rz


def load_gt(path):
    with np.load(path) as d:
        keys = set(d.files)
        if "depth" in keys:
            depth = d["depth"].astype(np.float64)
            h, w = depth.shape
            fy = (h / 2.0) / np.tan(np.deg2rad(float(d["fov_vertical"])) / 2.0)
            cx, cy = w / 2.0, h / 2.0
            u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
            pc = np.stack([(u - cx) * depth / fy, (v - cy) * depth / fy, depth], axis=-1)
            rot = rotation_xyz_intrinsic_deg(d["rot_euler_xyz_deg"])
            x = pc @ rot.T + d["pos_ecef"].astype(np.float64)
            valid = np.isfinite(depth) & (depth > 0)
            x[~valid] = np.nan
            lat = np.rad2deg(np.arctan2(x[..., 2], np.hypot(x[..., 0], x[..., 1])))  # sphere: geocentric
            lon = np.rad2deg(np.arctan2(x[..., 1], x[..., 0]))
            valid &= np.isfinite(lat) & np.isfinite(lon)
            return lat, lon, valid
        lat = d["lat_deg"].astype(np.float64)
        lon = d["lon_deg"].astype(np.float64)
        valid = d["valid_mask"].astype(bool) if "valid_mask" in keys else np.ones(lat.shape, bool)
        return lat, lon, valid & np.isfinite(lat) & np.isfinite(lon)


def load_pred(path):
    with np.load(path) as d:
        keys = set(d.files)
        if {"lat", "lon"} <= keys:
            lat, lon = d["lat"].astype(np.float64), d["lon"].astype(np.float64)
        elif {"lat_deg", "lon_deg"} <= keys:
            lat, lon = d["lat_deg"].astype(np.float64), d["lon_deg"].astype(np.float64)
        elif "gps" in keys:
            g = d["gps"].astype(np.float64)
            lat, lon = g[..., 0], g[..., 1]
        else:
            g = d["arr_0"].astype(np.float64)
            lat, lon = g[..., 0], g[..., 1]
        if "valid_mask" in keys:
            valid = d["valid_mask"].astype(bool)
        elif "valid" in keys:
            valid = d["valid"].astype(bool)
        else:
            valid = np.isfinite(lat) & np.isfinite(lon)
    return lat, lon, valid


def haversine(lat1, lon1, lat2, lon2):
    p1, l1, p2, l2 = map(np.deg2rad, (lat1, lon1, lat2, lon2))
    a = np.sin((p2 - p1) / 2) ** 2 + np.cos(p1) * np.cos(p2) * np.sin((l2 - l1) / 2) ** 2
    return 2 * R_EARTH * np.arcsin(np.minimum(1.0, np.sqrt(a)))


def resize(arr, hw, interp):
    return cv2.resize(arr.astype(np.float32), (hw[1], hw[0]), interpolation=interp).astype(np.float64)


def dense(gt, pred):
    glat, glon, gv = gt
    plat, plon, pv = pred
    if plat.shape != glat.shape:
        hw = glat.shape
        # invalid pixels as NaN first, so that numbers stored there (0, say) are not blended into the
        # valid ones (the published tool resizes the raw arrays)
        plat = np.where(pv, plat, np.nan)
        plon = np.where(pv, plon, np.nan)
        rad = np.deg2rad(plon)
        s = resize(np.sin(rad), hw, cv2.INTER_LINEAR)
        c = resize(np.cos(rad), hw, cv2.INTER_LINEAR)
        plat = resize(plat, hw, cv2.INTER_LINEAR)
        plon = np.rad2deg(np.arctan2(s, c))
        pv = cv2.resize(pv.astype(np.uint8), (hw[1], hw[0]), interpolation=cv2.INTER_NEAREST).astype(bool)
    ok = gv & pv & np.isfinite(glat) & np.isfinite(glon) & np.isfinite(plat) & np.isfinite(plon)
    if not ok.any():
        raise ValueError("empty overlap")
    d = haversine(glat[ok], glon[ok], plat[ok], plon[ok])
    return {"median": float(np.median(d)), "mean": float(np.mean(d)), "p95": float(np.percentile(d, 95)),
            "num_valid": int(ok.sum())}


def median_point(lat, lon, valid):
    ok = valid & np.isfinite(lat) & np.isfinite(lon)
    if not ok.any():
        raise ValueError("no valid pixels")
    lon = lon[ok]
    if lon.max() - lon.min() > 180:
        # across the antimeridian (or, in 0..360, the prime meridian): the median where the
        # longitudes lie together, in whichever of -180..180 and 0..360 spans less (the published
        # tool takes the raw median, half the world away)
        a, b = (lon + 180) % 360 - 180, lon % 360
        w = a if a.max() - a.min() <= b.max() - b.min() else b
        m = float(np.median(w))
        return float(np.median(lat[ok])), m - 360 if m > 180 else m
    return float(np.median(lat[ok])), float(np.median(lon))


def main(gt_root, pred_root, out):
    gt_root, pred_root = Path(gt_root), Path(pred_root)
    rows, medians, points = [], [], []
    files = sorted(gt_root.rglob("*.npz"))
    for gt_path in files:
        rel = gt_path.relative_to(gt_root)
        pred_path = pred_root / rel
        if not pred_path.exists():
            pred_path = pred_root / gt_path.name
        row = {"name": str(rel), "status": "missing"}
        if pred_path.exists():
            gt, pred = load_gt(gt_path), load_pred(pred_path)
            row["status"] = "ok"
            try:
                r = dense(gt, pred)
                row.update(dense_median_m=r["median"], dense_mean_m=r["mean"], dense_p95_m=r["p95"],
                           num_valid=r["num_valid"])
                medians.append(r["median"])
            except ValueError:
                row["status"] = "partial"
            try:
                g, p = median_point(*gt), median_point(*pred)
                row["median_gps_m"] = float(haversine(g[0], g[1], p[0], p[1]))
                points.append(row["median_gps_m"])
            except ValueError:
                row["status"] = "failed" if row["status"] == "partial" else "partial"
        rows.append(row)
    total = len(files)

    def summary(ge):
        return {"evaluated": len(ge), "mean_ge_m": float(np.mean(ge)) if ge else None,
                "recall": {str(t): sum(g <= t for g in ge) / total for t in (20, 30, 40, 50)}}

    json.dump({"total": total, "dense": summary(medians), "median_gps": summary(points), "per_image": rows},
              open(out, "w"), indent=1)


if __name__ == "__main__":
    with np.errstate(invalid="ignore"):
        main(*sys.argv[1:4])
