#!/usr/bin/env python3
"""Labels and materials on the Blender family against the renders' truth (issue 22 point 5):
confusion tables of what each room side and each furniture box was reported as.

    # after score_render.py (vision only) or fuse_render.py (fused) wrote their results
    python3 tests/tools/confusion.py --family tests/fixtures/blender --work /tmp/blender-family
    python3 tests/tools/confusion.py --family tests/fixtures/blender --work /tmp/blender-fused

Sides: the row is the side's surface in the scene (`scene.json`'s name lists each side's
texture, turned into the job frame with `camera_truth.json`'s `job_from_scene_rotation`):
`textured` (wood, noise, tiles, brick), `plain` (paint, plaster), `white`, `glass` with `sky` or
a `scene` outdoors, and `+ mirror` when a mirror panel hangs on it. The column is what the
result's `room.boundaries` entry says: `null`, or the first of `glass`, `mirror` (`glossy` and
`shiny`), `absorbent`, `textured`, `flat` in its materials. Boxes: every truth box but mirror
panels, matched to the result cuboid of the largest IoU (at least 0.1, else `missed`); the
column is that cuboid's label; the IoU ≥ 0.7 count is issue 22 point 2's box target. Plain
Python and numpy.
"""

import argparse
import json
import os
import sys
from collections import Counter

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from score_render import job_side  # noqa: E402

SIDES = ["-x", "+x", "-y", "+y", "-z", "+z"]
TEXTURED = {"wood", "noise", "tiles", "brick"}
PLAIN = {"paint", "plaster"}
SIDE_COLUMNS = ["null", "glass", "mirror", "absorbent", "textured", "flat", "other"]


def scene_sides(scene: dict, camera: dict) -> dict:
    """The side surfaces named in the scene's name, keyed by job-frame side."""
    name = scene["name"]
    words = {}
    for part in name[name.index(":") + 1:].split(","):
        bits = part.split()
        if len(bits) == 2 and bits[0] in SIDES:
            words[bits[0]] = bits[1]
    outdoors = "sky" if "outdoors sky" in name else "scene"
    lo, hi = np.array(scene["room"]["min_m"]), np.array(scene["room"]["max_m"])
    out = {}
    for side, word in words.items():
        if word in TEXTURED:
            kind = "textured"
        elif word in PLAIN:
            kind = "plain"
        elif word == "glass":
            kind = f"glass ({outdoors})"
        else:
            kind = word
        k = "xyz".index(side[1])
        wall = hi[k] if side[0] == "+" else lo[k]
        # A mirror panel is a thin box touching the wall.
        if any(b.get("material") == "mirror"
               and min(abs(b["min_m"][k] - wall), abs(b["max_m"][k] - wall)) < 0.05
               for b in scene.get("boxes", [])):
            kind += " + mirror"
        out[job_side(side, camera)] = kind
    return out


def side_class(boundary: dict | None) -> str:
    if not boundary or boundary.get("offset_m") is None:
        return "null"
    materials = boundary.get("materials") or []
    if "glass" in materials:
        return "glass"
    if "glossy" in materials and "shiny" in materials:
        return "mirror"
    for m in ("absorbent", "textured", "flat"):
        if m in materials:
            return m
    return "other"


def iou(a_min, a_max, b_min, b_max) -> float:
    lo, hi = np.maximum(a_min, b_min), np.minimum(a_max, b_max)
    inter = float(np.prod(np.clip(hi - lo, 0.0, None)))
    union = float(np.prod(np.subtract(a_max, a_min)) + np.prod(np.subtract(b_max, b_min))) - inter
    return inter / union if union > 0 else 0.0


def result_path(work: str, scene: str) -> str | None:
    for p in (os.path.join(work, scene, "result.json"), os.path.join(work, scene, "out", "result.json")):
        if os.path.exists(p):
            return p
    return None


def table(counts: Counter, rows: list, columns: list, corner: str) -> str:
    lines = ["| " + corner + " | " + " | ".join(columns) + " |",
             "|---|" + "---:|" * len(columns)]
    for r in rows:
        lines.append(f"| {r} | " + " | ".join(str(counts.get((r, c), 0) or "·") for c in columns)
                     + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--family", required=True)
    ap.add_argument("--work", required=True, help="the folder score_render/fuse_render wrote")
    ap.add_argument("--min-iou", type=float, default=0.1)
    args = ap.parse_args(argv)
    sides, boxes, box_materials = Counter(), Counter(), Counter()
    ious, scenes = [], 0
    for name in sorted(os.listdir(args.family)):
        folder = os.path.join(args.family, name)
        path = result_path(args.work, name)
        if path is None or not os.path.exists(os.path.join(folder, "scene.json")):
            continue
        scenes += 1
        scene = json.load(open(os.path.join(folder, "scene.json")))
        camera = json.load(open(os.path.join(folder, "camera_truth.json")))
        truth = json.load(open(os.path.join(folder, "truth.json")))
        result = json.load(open(path))
        reported = {b["side"]: b for b in (result.get("room") or {}).get("boundaries") or []}
        for side, kind in scene_sides(scene, camera).items():
            sides[(kind, side_class(reported.get(side)))] += 1
        cuboids = result.get("cuboids") or []
        for box in truth.get("boxes", []):
            if box.get("material") == "mirror":
                continue
            best, best_iou = None, 0.0
            for c in cuboids:
                v = iou(box["min_m"], box["max_m"], c["min_m"], c["max_m"])
                if v > best_iou:
                    best, best_iou = c, v
            row = f"{box['label']} ({box['material']})"
            if best is None or best_iou < args.min_iou:
                boxes[(row, "missed")] += 1
                continue
            ious.append(best_iou)
            boxes[(row, best.get("label") or "none")] += 1
            for m in best.get("materials") or ["none"]:
                box_materials[(box["material"], m)] += 1
    side_rows = sorted({r for r, _ in sides})
    box_rows = sorted({r for r, _ in boxes})
    box_columns = sorted({c for _, c in boxes} - {"missed"}) + ["missed"]
    material_rows = sorted({r for r, _ in box_materials})
    material_columns = sorted({c for _, c in box_materials})
    print(f"{scenes} scenes; sides (truth × reported):\n")
    print(table(sides, side_rows, SIDE_COLUMNS, "side in the scene"))
    print("\nboxes (truth label (material) × the best-IoU cuboid's label):\n")
    print(table(boxes, box_rows, box_columns, "box in the scene"))
    print("\nmatched boxes' materials (truth × reported, a cuboid may report several):\n")
    print(table(box_materials, material_rows, material_columns, "truth material"))
    total = sum(boxes.values())
    print(f"\nboxes: {total}; matched (IoU ≥ {args.min_iou}) {len(ious)}; IoU ≥ 0.7: "
          f"{sum(v >= 0.7 for v in ious)}; median IoU of matched "
          f"{np.median(ious) if ious else float('nan'):.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
