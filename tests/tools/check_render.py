#!/usr/bin/env python3
"""Check that a render follows SPEC §1: project the truth's room edges (floor–wall, ceiling–wall
and the vertical wall corners) into the top and bottom images with our equirectangular
conventions and confirm each falls on an edge of the picture.

    python3 tests/tools/check_render.py tests/fixtures/blender/seed004-1024 [--perturb-yaw-deg 1]

Reads `truth.json` (room box in the job frame) and `camera_truth.json` (`room_from_camera_rotation`
and the bottom camera's position, both in the job frame) — the oracle is the scene, not the image.
For every visible stretch of an edge (not hidden by a truth box, away from the poles), the
grey-level gradient across the projected curve is sampled at offsets −3…+3 px along the curve's
normal, its signed mean taken over runs of ~30 points (0.6 m) and the magnitudes averaged (texture stripes
parallel to the edge change sign along it and cancel; the step between two surfaces does not); an edge that lies where the truth says has its peak at offset
0. The check passes when, in each image, the median |offset| (over edges, weighted by their
points) of the floor–wall edges, of the corners, and of all visible edges are each within
`--tolerance-px` (1.0): a texture edge parallel to a room edge can pull a single one away. `--perturb-yaw-deg`
and `--perturb-pitch-deg` turn the truth before projecting: the same check then has to fail (a
negative control; a yaw moves the corners, a pitch the floor edges).
Exit code 0 = pass, 1 = fail. Needs numpy and Pillow.
"""

import argparse
import json
import math
import os
import sys

import numpy as np
from PIL import Image

OFFSETS = np.arange(-3.0, 3.01, 0.25)


def load_grey(path):
    a = np.asarray(Image.open(path).convert("RGB"), dtype=np.float64)
    return a @ np.array([0.299, 0.587, 0.114])


def pixel_of(d, width, height):
    """SPEC §1: azimuth from +y toward +x, polar angle from +z; fractional (u, v)."""
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    lam = np.arctan2(x, y)
    theta = np.arctan2(np.hypot(x, y), z)
    u = (lam + math.pi) * width / (2 * math.pi) - 0.5
    v = theta * height / math.pi - 0.5
    return u, v


def bilinear(img, u, v):
    h, w = img.shape
    u0 = np.floor(u).astype(int)
    v0 = np.floor(v).astype(int)
    fu, fv = u - u0, v - v0
    v0c = np.clip(v0, 0, h - 1)
    v1c = np.clip(v0 + 1, 0, h - 1)
    u0w, u1w = u0 % w, (u0 + 1) % w
    return ((1 - fu) * (1 - fv) * img[v0c, u0w] + fu * (1 - fv) * img[v0c, u1w]
            + (1 - fu) * fv * img[v1c, u0w] + fu * fv * img[v1c, u1w])


def occluded(origin, points, boxes):
    """True where the segment origin→point passes through a truth box (before the point)."""
    hidden = np.zeros(len(points), dtype=bool)
    d = points - origin
    for b in boxes:
        bmin, bmax = np.array(b["min_m"]), np.array(b["max_m"])
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (bmin - origin) / d
            t2 = (bmax - origin) / d
        tmin = np.nanmax(np.minimum(t1, t2), axis=1)
        tmax = np.nanmin(np.maximum(t1, t2), axis=1)
        hidden |= (tmax >= tmin) & (tmin > 1e-3) & (tmin < 1.0 - 0.02 / np.linalg.norm(d, axis=1))
    return hidden


def room_edges(rmin, rmax, step=0.02):
    """Named 3D edges of the room box, sampled every `step` metres (ends trimmed 5 cm)."""
    x0, y0, z0 = rmin
    x1, y1, z1 = rmax
    edges = {}

    def line(a, b):
        a, b = np.array(a, float), np.array(b, float)
        n = max(2, int(np.linalg.norm(b - a) / step))
        t = np.linspace(0.0, 1.0, n)
        pts = a + t[:, None] * (b - a)
        keep = (np.linalg.norm(pts - a, axis=1) > 0.05) & (np.linalg.norm(pts - b, axis=1) > 0.05)
        return pts[keep]

    for z, level in [(z0, "floor"), (z1, "ceiling")]:
        edges[f"{level}/-x"] = line([x0, y0, z], [x0, y1, z])
        edges[f"{level}/+x"] = line([x1, y0, z], [x1, y1, z])
        edges[f"{level}/-y"] = line([x0, y0, z], [x1, y0, z])
        edges[f"{level}/+y"] = line([x0, y1, z], [x1, y1, z])
    for x, sx in [(x0, "-x"), (x1, "+x")]:
        for y, sy in [(y0, "-y"), (y1, "+y")]:
            edges[f"corner/{sx}{sy}"] = line([x, y, z0], [x, y, z1])
    return edges


def edge_profile(img, u, v):
    """Mean |d grey / d s| across the curve (u, v) at OFFSETS; None if too few points."""
    h, w = img.shape
    du = np.gradient(u)
    dv = np.gradient(v)
    du = (du + w / 2) % w - w / 2  # across the seam
    norm = np.hypot(du, dv)
    ok = (norm > 1e-6) & (norm < 5.0) & (v > 0.08 * h) & (v < 0.92 * h)
    if ok.sum() < 10:
        return None
    nu, nv = -dv[ok] / norm[ok], du[ok] / norm[ok]
    uu, vv = u[ok], v[ok]
    samples = np.array([bilinear(img, uu + s * nu, vv + s * nv) for s in OFFSETS])
    grad = np.gradient(samples, OFFSETS, axis=0)
    # Signed gradient averaged over stretches of ~30 points (0.6 m), then |·| summed: the step
    # between two surfaces keeps its sign along a stretch, a texture's stripes parallel to the
    # edge (tiles, bricks, planks) change sign along it and cancel.
    chunks = np.array_split(np.arange(grad.shape[1]), max(1, grad.shape[1] // 30))
    profile = sum(np.abs(grad[:, c].mean(axis=1)) * len(c) for c in chunks) / grad.shape[1]
    return profile, int(ok.sum())


def weighted_median(values, weights):
    if not values:
        return float("inf")
    order = np.argsort(values)
    cum = np.cumsum(np.array(weights, float)[order])
    return float(np.array(values)[order][np.searchsorted(cum, 0.5 * cum[-1])])


def check_image(img, origin, camera_from_room, truth, tolerance):
    rmin, rmax = truth["room"]["min_m"], truth["room"]["max_m"]
    h, w = img.shape
    found = {}
    for name, pts in room_edges(rmin, rmax).items():
        vis = ~occluded(origin, pts, truth.get("boxes", []))
        pts = pts[vis]
        if len(pts) < 10:
            continue
        d = (pts - origin) @ camera_from_room.T
        u, v = pixel_of(d, w, h)
        res = edge_profile(img, u, v)
        if res is None:
            continue
        profile, n = res
        k = int(np.argmax(profile))
        # Parabolic refinement of the peak.
        peak = OFFSETS[k]
        if 0 < k < len(profile) - 1:
            a, b, c = profile[k - 1], profile[k], profile[k + 1]
            den = a - 2 * b + c
            if den < 0:
                peak += 0.5 * (a - c) / den * (OFFSETS[1] - OFFSETS[0])
        contrast = float(profile[k] / max(np.median(profile), 1e-9))
        found[name] = {"offset_px": float(peak), "contrast": contrast, "points": n}
    def wmed(prefix):
        es = [e for k, e in found.items() if k.startswith(prefix)]
        return weighted_median([abs(e["offset_px"]) for e in es], [e["points"] for e in es])

    med = wmed("")
    ok = wmed("floor/") <= tolerance and wmed("corner/") <= tolerance and med <= tolerance
    return ok, med, found


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("dirs", nargs="+")
    ap.add_argument("--tolerance-px", type=float, default=1.0)
    ap.add_argument("--perturb-yaw-deg", type=float, default=0.0)
    ap.add_argument("--perturb-pitch-deg", type=float, default=0.0)
    ap.add_argument("--verbose", "-v", action="store_true")
    args = ap.parse_args()
    failures = 0
    for d in args.dirs:
        truth = json.load(open(os.path.join(d, "truth.json")))
        cam = json.load(open(os.path.join(d, "camera_truth.json")))
        r = np.array(cam["room_from_camera_rotation"], float)
        a = math.radians(args.perturb_yaw_deg)
        rz = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
        b = math.radians(args.perturb_pitch_deg)
        rx = np.array([[1, 0, 0], [0, math.cos(b), -math.sin(b)], [0, math.sin(b), math.cos(b)]])
        r = rx @ rz @ r
        for name, origin in [("top", np.zeros(3)), ("bottom", np.array(cam["bottom_camera_m"]))]:
            path = os.path.join(d, name + ".png")
            if not os.path.exists(path):
                print(f"{d} {name}: no image")
                failures += 1
                continue
            ok, med, found = check_image(load_grey(path), origin, r.T, truth, args.tolerance_px)
            failures += 0 if ok else 1
            print(f"{d} {name}: {'PASS' if ok else 'FAIL'} median |offset| {med:.2f} px over "
                  f"{len(found)} visible edges")
            if args.verbose:
                for k, e in sorted(found.items()):
                    print(f"    {k:14s} offset {e['offset_px']:+5.2f} px  contrast "
                          f"{e['contrast']:4.1f}  points {e['points']}")
    print(f"{len(args.dirs) * 2 - failures} passed, {failures} failed")
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
