#!/usr/bin/env python3
"""Score a room result against a Blender render's truth (issue 22 point 2's measures).

    python3 tests/tools/score_render.py --result OUT/result.json --scene-dir DIR [--json]

Per side: the result's boundary offset minus the truth's (`truth.json`, job frame), or why the
side is missing; the alignment error (angle of R_est · R_trueᵀ, the `room_from_camera` error,
from `camera_truth.json`); every number in the result's room, planes and cuboids farther than
20 m from the camera is counted as absurd. Plain Python, no dependencies.
"""

import argparse
import json
import math
import os

SIDES = ["-x", "+x", "-y", "+y", "-z", "+z"]


def angle_deg(a, b):
    """Angle of the rotation a · bᵀ (3×3 lists)."""
    m = [[sum(a[i][k] * b[j][k] for k in range(3)) for j in range(3)] for i in range(3)]
    c = (m[0][0] + m[1][1] + m[2][2] - 1.0) / 2.0
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def numbers(value):
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        yield float(value)
    elif isinstance(value, list):
        for v in value:
            yield from numbers(v)
    elif isinstance(value, dict):
        for k, v in value.items():
            if k.endswith("_m") or k in ("min_m", "max_m", "offset_m"):
                yield from numbers(v)


def score(result, truth, camera_truth):
    rmin, rmax = truth["room"]["min_m"], truth["room"]["max_m"]
    want = {"-x": rmin[0], "+x": rmax[0], "-y": rmin[1], "+y": rmax[1], "-z": rmin[2],
            "+z": rmax[2]}
    room = result.get("room") or {}
    bounds = room.get("boundaries") or {}
    if isinstance(bounds, list):
        bounds = {b.get("side"): b for b in bounds}
    sides = {}
    for s in SIDES:
        b = bounds.get(s)
        if not b or b.get("offset_m") is None:
            sides[s] = {"error_m": None, "reason": (b or {}).get("reason", "absent")}
        else:
            sides[s] = {"error_m": b["offset_m"] - want[s], "offset_m": b["offset_m"],
                        "materials": b.get("materials"), "bound": b.get("bound")}
    frame = result.get("frame") or {}
    est = frame.get("room_from_camera_rotation")
    align = angle_deg(est, camera_truth["room_from_camera_rotation"]) if est else None
    absurd = sum(1 for part in ("room", "planes", "cuboids") for x in numbers(result.get(part))
                 if abs(x) > 20.0)
    return {"sides": sides, "alignment_deg": align, "absurd": absurd,
            "cuboids": len(result.get("cuboids") or []), "true_boxes": len(truth.get("boxes", []))}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--result", required=True)
    ap.add_argument("--scene-dir", required=True)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    result = json.load(open(args.result))
    truth = json.load(open(os.path.join(args.scene_dir, "truth.json")))
    cam = json.load(open(os.path.join(args.scene_dir, "camera_truth.json")))
    s = score(result, truth, cam)
    if args.json:
        print(json.dumps(s, indent=2))
        return
    mats = cam.get("side_materials_in_scene") or {}
    cells = []
    for side in SIDES:
        e = s["sides"][side]["error_m"]
        cells.append(f"{side} {'null' if e is None else f'{e:+.3f}'}")
    a = s["alignment_deg"]
    print(f"{os.path.basename(os.path.normpath(args.scene_dir))}: align "
          f"{'n/a' if a is None else f'{a:.2f}°'} | " + " ".join(cells)
          + f" | absurd {s['absurd']} | cuboids {s['cuboids']}/{s['true_boxes']}")


if __name__ == "__main__":
    main()
