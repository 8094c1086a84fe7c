#!/usr/bin/env python3
"""Score a room result against a Blender render's truth (issue 22 point 2's measures).

    python3 tests/tools/score_render.py --result OUT/result.json --scene-dir DIR [--json]
    # every committed render, vision only, through a build: one line per scene and a summary
    python3 tests/tools/score_render.py --binary target/release/avrecon \
        --family tests/fixtures/blender --work /tmp/blender-family [--json out.json]

Per side: the result's boundary offset minus the truth's (`truth.json`, job frame), or why the
side is missing; the alignment error (angle of R_est · R_trueᵀ, the `room_from_camera` error,
from `camera_truth.json`); every number in the result's room, planes and cuboids farther than
20 m from the camera is counted as absurd. Plain Python, no dependencies.
"""

import argparse
import json
import math
import os
import subprocess
import time

SIDES = ["-x", "+x", "-y", "+y", "-z", "+z"]


def angle_deg(a, b):
    """Angle of the rotation a · bᵀ (3×3 lists)."""
    m = [[sum(a[i][k] * b[j][k] for k in range(3)) for j in range(3)] for i in range(3)]
    c = (m[0][0] + m[1][1] + m[2][2] - 1.0) / 2.0
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def job_side(side, camera_truth):
    """The job-frame side (e.g. "+y") that the scene-frame side `side` becomes under
    `camera_truth.json`'s `job_from_scene_rotation`."""
    m = camera_truth["job_from_scene_rotation"]
    k = "xyz".index(side[1])
    sign = 1.0 if side[0] == "+" else -1.0
    column = [sign * m[i][k] for i in range(3)]
    i = max(range(3), key=lambda j: abs(column[j]))
    return ("+" if column[i] > 0 else "-") + "xyz"[i]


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
        bound = (b or {}).get("bound")
        if bound and b.get("offset_m") is None:
            # A bound: the wall lies at or beyond `offset_m` seen from the camera; it holds when
            # the true wall is not nearer by more than 2 cm. `error_m` is the bound's distance
            # in front of the wall (positive: the bound is short of the wall, as it should be).
            sign = 1.0 if s[0] == "+" else -1.0
            short = sign * (want[s] - bound["offset_m"])
            sides[s] = {"error_m": None, "bound_m": bound["offset_m"], "short_m": short,
                        "bound_holds": short >= -0.02, "reason": b.get("reason")}
        elif not b or b.get("offset_m") is None:
            sides[s] = {"error_m": None, "reason": (b or {}).get("reason", "absent")}
        else:
            sides[s] = {"error_m": b["offset_m"] - want[s], "offset_m": b["offset_m"],
                        "materials": b.get("materials")}
    frame = result.get("frame") or {}
    est = frame.get("room_from_camera_rotation")
    align = angle_deg(est, camera_truth["room_from_camera_rotation"]) if est else None
    absurd = sum(1 for part in ("room", "planes", "cuboids") for x in numbers(result.get(part))
                 if abs(x) > 20.0)
    return {"sides": sides, "alignment_deg": align, "absurd": absurd,
            "cuboids": len(result.get("cuboids") or []), "true_boxes": len(truth.get("boxes", []))}


def line(name, s):
    cells = []
    for side in SIDES:
        side_score = s["sides"][side]
        e = side_score["error_m"]
        if "bound_m" in side_score:
            held = "" if side_score["bound_holds"] else "!"
            cells.append(f"{side} bound{held}{side_score['short_m']:+.2f}")
        elif e is None:
            cells.append(f"{side} null")
        else:
            cells.append(f"{side} {e:+.3f}")
    a = s["alignment_deg"]
    return (f"{name}: align {'n/a' if a is None else f'{a:.2f}°'} | " + " ".join(cells)
            + f" | absurd {s['absurd']} | cuboids {s['cuboids']}/{s['true_boxes']}")


def run_family(binary, family, work):
    """Runs every scene folder of `family` that has both images through `binary reconstruct`
    (vision only, the manifest as committed) and scores it; returns {scene: score or error}."""
    scores = {}
    for scene in sorted(os.listdir(family)):
        folder = os.path.join(family, scene)
        if not all(os.path.exists(os.path.join(folder, f)) for f in ("top.png", "bottom.png")):
            continue
        out = os.path.join(work, scene)
        cmd = [binary, "reconstruct", "--quiet", "--manifest", os.path.join(folder, "manifest.json"),
               "--input", f"top={folder}/top.png", "--input", f"bottom={folder}/bottom.png",
               "--out", out]
        started = time.monotonic()
        done = subprocess.run(cmd, capture_output=True, text=True)
        seconds = time.monotonic() - started
        if done.returncode != 0:
            scores[scene] = {"error": (done.stderr or done.stdout).strip()[-400:]}
            print(f"{scene}: failed: {scores[scene]['error']}")
            continue
        result = json.load(open(os.path.join(out, "result.json")))
        truth = json.load(open(os.path.join(folder, "truth.json")))
        cam = json.load(open(os.path.join(folder, "camera_truth.json")))
        scores[scene] = score(result, truth, cam)
        scores[scene]["seconds"] = seconds
        print(line(scene, scores[scene]), flush=True)
    return scores


def summary(scores):
    """Counts over a family: sides within 2 / 10 cm, sides off by more than 10 cm (reported
    numbers only), bounds and bounds the true wall is nearer than, nulls, absurd numbers,
    alignment."""
    errors, bounds, broken, nulls, aligns, absurd = [], 0, 0, 0, [], 0
    for s in scores.values():
        if "error" in s:
            continue
        absurd += s["absurd"]
        if s["alignment_deg"] is not None:
            aligns.append(s["alignment_deg"])
        for side in s["sides"].values():
            if "bound_m" in side:
                bounds += 1
                broken += not side["bound_holds"]
            elif side["error_m"] is None:
                nulls += 1
            else:
                errors.append(abs(side["error_m"]))
    within = lambda t: sum(e <= t for e in errors)
    aligns.sort()
    return {"scenes": len(scores), "failed": sum("error" in s for s in scores.values()),
            "measured_sides": len(errors), "within_2cm": within(0.02), "within_10cm": within(0.10),
            "off_over_10cm": len(errors) - within(0.10), "bounds": bounds,
            "bounds_broken": broken, "nulls": nulls,
            "absurd_numbers": absurd,
            "alignment_deg_median": aligns[len(aligns) // 2] if aligns else None,
            "alignment_deg_max": aligns[-1] if aligns else None}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--result")
    ap.add_argument("--scene-dir")
    ap.add_argument("--binary", help="with --family: the avrecon build to run")
    ap.add_argument("--family", help="a folder of scene folders (tests/fixtures/blender)")
    ap.add_argument("--work", default="/tmp/blender-family")
    ap.add_argument("--json", nargs="?", const="-", help="print (or, with a path, write) JSON")
    args = ap.parse_args()
    if args.family:
        scores = run_family(args.binary or "target/release/avrecon", args.family, args.work)
        total = summary(scores)
        print(json.dumps(total))
        if args.json and args.json != "-":
            with open(args.json, "w") as f:
                json.dump({"scenes": scores, "summary": total}, f, indent=2)
        return
    if not (args.result and args.scene_dir):
        ap.error("give --result and --scene-dir, or --family")
    result = json.load(open(args.result))
    truth = json.load(open(os.path.join(args.scene_dir, "truth.json")))
    cam = json.load(open(os.path.join(args.scene_dir, "camera_truth.json")))
    s = score(result, truth, cam)
    if args.json:
        print(json.dumps(s, indent=2))
        return
    print(line(os.path.basename(os.path.normpath(args.scene_dir)), s))


if __name__ == "__main__":
    main()
