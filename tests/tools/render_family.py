#!/usr/bin/env python3
"""The Blender room family (issue 22 point 1): draw each scene from its seed, write its
`scene.json` (our scene format, SPEC §5) and `look.json` (how Blender shows it), and render it
with `blender_room.py` under `nice -n 19`.

    python3 tests/tools/render_family.py --out tests/fixtures/blender [--seeds 1-16]
        [--width 1024] [--samples 48] [--draw-only] [--order area]

Everything a scene is comes from `random.Random(seed)` in `draw_scene` (Python's Mersenne
Twister is the same on every platform), so a seed and this file make the scene again; the
renders then differ only by Cycles' own sampling (its seed is in look.json too).

The family (issue 22): rooms 2.5–10 m across, 2.3–4 m high; the rig anywhere inside (kept
0.35 m from walls and furniture), any yaw, pitch and roll within ±5°, baseline 0.15–0.3 m;
walls textured (noise, plaster, brick, wood, tiles), plain paint, white, or glass (the outdoors
behind it: a garden scene, or only sky); mirror panels on walls; 0–6 furniture boxes; 1–3 lamps
and, where there is a window or a glass wall, daylight; exposure −1…+1 EV.
"""

import argparse
import json
import math
import os
import random
import shutil
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
SIDES = ["-x", "+x", "-y", "+y", "-z", "+z"]
WALLS = ["-x", "+x", "-y", "+y"]
REFLECTION = {"textured": 0.8, "featureless": 0.9, "glass": 0.95, "mirror": 0.95,
              "absorbent": 0.3}


def r3(v):
    return [round(x, 4) for x in v]


def colour(rng, lo=0.15, hi=0.85, sat=0.35):
    base = rng.uniform(lo, hi)
    return r3([min(1.0, max(0.0, base + rng.uniform(-sat, sat) * base)) for _ in range(3)])


def texture_look(rng, kinds):
    kind = rng.choice(kinds)
    c0 = colour(rng, 0.1, 0.5)
    c1 = colour(rng, 0.45, 0.9)
    scale = {"noise": (0.08, 0.3), "plaster": (0.04, 0.12), "brick": (0.2, 0.3),
             "wood": (0.1, 0.3), "tiles": (0.2, 0.5), "fabric": (0.03, 0.08)}[kind]
    return {"kind": kind, "colours": [c0, c1], "scale_m": round(rng.uniform(*scale), 3)}


def paint_look(rng, white):
    c = r3([rng.uniform(0.82, 0.9)] * 3) if white else colour(rng, 0.3, 0.8)
    return {"kind": "white" if white else "paint", "colours": [c, c]}


def dual_circle_48():
    mics = []
    for k in range(24):
        a = 2 * math.pi * k / 24
        mics.append([0.085 * math.cos(a), 0.085 * math.sin(a), 0.0])
    for k in range(24):
        a = 2 * math.pi * k / 24 + math.pi / 24
        mics.append([0.106 * math.cos(a), 0.106 * math.sin(a), 0.0])
    return mics


def overlaps(a_min, a_max, b_min, b_max, margin=0.0):
    return all(a_min[i] < b_max[i] + margin and b_min[i] < a_max[i] + margin for i in range(3))


FURNITURE = {  # label: (size x/y range, height range)
    "table": ((0.7, 1.6), (0.7, 0.78)),
    "desk": ((0.6, 1.4), (0.72, 0.76)),
    "cabinet": ((0.4, 1.2), (0.8, 1.9)),
    "sofa": ((0.8, 2.2), (0.4, 0.85)),
    "bed": ((1.4, 2.1), (0.45, 0.6)),
    "shelf": ((0.3, 1.0), (1.0, 2.1)),
}


def draw_scene(seed, width):
    """The scene of one seed: (scene.json, look.json) as dicts."""
    rng = random.Random(seed)
    dx, dy = rng.uniform(2.5, 10.0), rng.uniform(2.5, 10.0)
    dz = rng.uniform(2.3, 4.0)
    rmin = [-dx / 2, -dy / 2, 0.0]
    rmax = [dx / 2, dy / 2, dz]
    # Sides: at most one glass wall; the floor and ceiling never glass.
    materials, looks = {}, {}
    glass_done = False
    for side in WALLS:
        p = rng.random()
        if p < 0.5:
            m, look = "textured", texture_look(rng, ["noise", "plaster", "brick", "wood", "tiles"])
        elif p < 0.7:
            m, look = "featureless", paint_look(rng, white=False)
        elif p < 0.85 or glass_done:
            m, look = "featureless", paint_look(rng, white=True)
        else:
            m, look = "glass", {"kind": "glass", "colours": [[0.96, 0.98, 0.97]] * 2}
            glass_done = True
        materials[side], looks[side] = m, look
    if rng.random() < 0.85:
        materials["-z"], looks["-z"] = "textured", texture_look(rng, ["wood", "tiles", "noise"])
    else:
        materials["-z"], looks["-z"] = "featureless", paint_look(rng, white=False)
    p = rng.random()
    if p < 0.6:
        materials["+z"], looks["+z"] = "featureless", paint_look(rng, white=True)
    elif p < 0.75:
        materials["+z"], looks["+z"] = "featureless", paint_look(rng, white=False)
    else:
        materials["+z"], looks["+z"] = "textured", texture_look(rng, ["plaster", "noise", "wood"])

    # Rig: top camera anywhere inside, kept off the walls, floor and ceiling.
    baseline = rng.uniform(0.15, 0.3)
    ypr = [rng.uniform(-180.0, 180.0), rng.uniform(-5.0, 5.0), rng.uniform(-5.0, 5.0)]
    margin = 0.35
    top = [rng.uniform(rmin[0] + margin, rmax[0] - margin),
           rng.uniform(rmin[1] + margin, rmax[1] - margin),
           rng.uniform(baseline + 0.5, min(dz - 0.3, 2.0))]
    rig_min = [top[0] - margin, top[1] - margin, 0.0]
    rig_max = [top[0] + margin, top[1] + margin, top[2] + 0.2]

    # Window (daylight) on one non-glass wall, half the time.
    window = None
    if rng.random() < 0.5:
        side = rng.choice([s for s in WALLS if materials[s] != "glass"])
        axis = "xyz".index(side[1])
        ia = [i for i in range(3) if i != axis][0]
        span = rmax[ia] - rmin[ia]
        w = rng.uniform(0.8, min(2.0, span - 0.6))
        a0 = rng.uniform(rmin[ia] + 0.3, rmax[ia] - 0.3 - w)
        b0 = rng.uniform(0.8, 1.0)
        h = rng.uniform(0.8, min(1.5, dz - b0 - 0.2))
        window = {"side": side, "a0_m": a0, "a1_m": a0 + w, "b0_m": b0, "b1_m": b0 + h}

    boxes, box_looks = [], []
    # A mirror panel on a wall, a third of the time (not on glass, not over the window).
    if rng.random() < 0.35:
        side = rng.choice([s for s in WALLS if materials[s] != "glass"
                           and not (window and window["side"] == s)])
        axis = "xyz".index(side[1])
        ia = [i for i in range(3) if i != axis][0]
        span = rmax[ia] - rmin[ia]
        w = rng.uniform(0.8, min(2.0, span - 0.4))
        a0 = rng.uniform(rmin[ia] + 0.2, rmax[ia] - 0.2 - w)
        z0 = rng.uniform(0.4, 1.0)
        h = rng.uniform(1.0, min(1.8, dz - z0 - 0.1))
        bmin, bmax = [0.0] * 3, [0.0] * 3
        wall = rmin[axis] if side[0] == "-" else rmax[axis]
        t = 0.02
        bmin[axis], bmax[axis] = (wall, wall + t) if side[0] == "-" else (wall - t, wall)
        bmin[ia], bmax[ia] = a0, a0 + w
        bmin[2], bmax[2] = z0, z0 + h
        if not overlaps(bmin, bmax, rig_min, rig_max):
            boxes.append({"min_m": r3(bmin), "max_m": r3(bmax), "reflection": 0.95,
                          "material": "mirror", "label": "mirror"})
            box_looks.append({"kind": "mirror", "colours": [[0.9] * 3] * 2})
    # Furniture: 0–6 boxes on the floor, half of them against a wall.
    n = rng.randint(0, 6)
    placed = 0
    for _ in range(60):
        if placed == n:
            break
        label = rng.choice(list(FURNITURE))
        (s0, s1), (h0, h1) = FURNITURE[label]
        sx, sy = rng.uniform(s0, s1), rng.uniform(0.4, s1) if label != "bed" else rng.uniform(
            1.9, 2.1)
        if rng.random() < 0.5:
            sx, sy = sy, sx
        sx, sy = min(sx, dx - 0.2), min(sy, dy - 0.2)
        h = min(rng.uniform(h0, h1), dz - 0.3)
        x0 = rng.uniform(rmin[0], rmax[0] - sx)
        y0 = rng.uniform(rmin[1], rmax[1] - sy)
        if rng.random() < 0.5:  # against a wall
            side = rng.choice(WALLS)
            if side == "-x":
                x0 = rmin[0]
            elif side == "+x":
                x0 = rmax[0] - sx
            elif side == "-y":
                y0 = rmin[1]
            else:
                y0 = rmax[1] - sy
        bmin, bmax = [x0, y0, 0.0], [x0 + sx, y0 + sy, h]
        if overlaps(bmin, bmax, rig_min, rig_max):
            continue
        if any(overlaps(bmin, bmax, b["min_m"], b["max_m"], 0.05) for b in boxes):
            continue
        if window and overlaps(bmin, bmax, *window_box(window, rmin, rmax), 0.05):
            continue
        p = rng.random()
        if p < 0.7:
            material, bl = "textured", texture_look(rng, ["wood", "noise", "plaster"])
        elif p < 0.9:
            material, bl = "featureless", paint_look(rng, white=rng.random() < 0.3)
        else:
            material, bl = ("glass", {"kind": "glass", "colours": [[0.96, 0.98, 0.97]] * 2}) \
                if label in ("table", "desk") else ("absorbent", texture_look(rng, ["fabric"]))
        boxes.append({"min_m": r3(bmin), "max_m": r3(bmax), "reflection": REFLECTION[material],
                      "material": material, "label": label})
        box_looks.append(bl)
        placed += 1

    # Lamps near the ceiling; daylight where the outdoors can come in.
    lamps = []
    for _ in range(rng.randint(1, 3)):
        lamps.append({
            "position_m": r3([rng.uniform(rmin[0] + 0.3, rmax[0] - 0.3),
                              rng.uniform(rmin[1] + 0.3, rmax[1] - 0.3), dz - 0.25]),
            "power_w": round(rng.uniform(150, 400) * (dx * dy / 20.0) ** 0.5, 1),
            "colour": r3([1.0, rng.uniform(0.85, 1.0), rng.uniform(0.7, 0.95)]),
            "radius_m": 0.08,
        })
    open_side = window["side"] if window else next((s for s in WALLS if materials[s] == "glass"),
                                                  None)
    outdoors_kind = rng.choice(["scene", "sky"])
    sun = None
    if open_side is not None:
        normal = {"-x": [1, 0, 0], "+x": [-1, 0, 0], "-y": [0, 1, 0], "+y": [0, -1, 0]}[open_side]
        elev = math.radians(rng.uniform(20, 45))
        turn = math.radians(rng.uniform(-35, 35))
        c, s = math.cos(turn), math.sin(turn)
        hx, hy = c * normal[0] - s * normal[1], s * normal[0] + c * normal[1]
        sun = {"direction": r3([hx * math.cos(elev), hy * math.cos(elev), -math.sin(elev)]),
               "strength": round(rng.uniform(2.0, 4.0), 2)}
    outdoor_boxes = []
    if outdoors_kind == "scene":
        for _ in range(rng.randint(4, 8)):
            ang = rng.uniform(0, 2 * math.pi)
            dist = rng.uniform(3.0, 20.0) + max(dx, dy) / 2
            cx, cy = dist * math.cos(ang), dist * math.sin(ang)
            sx, sy, sz = rng.uniform(1, 6), rng.uniform(1, 6), rng.uniform(1, 8)
            outdoor_boxes.append({"min_m": r3([cx - sx / 2, cy - sy / 2, 0.0]),
                                  "max_m": r3([cx + sx / 2, cy + sy / 2, sz]),
                                  "look": texture_look(rng, ["noise", "brick", "plaster"])})
    look = {
        "seed": seed,
        "sides": looks,
        "boxes": box_looks,
        "window": window and {k: (round(v, 4) if isinstance(v, float) else v)
                              for k, v in window.items()},
        "lamps": lamps,
        "sun": sun,
        "sky": {"horizon": [0.75, 0.82, 0.9], "zenith": [0.3, 0.5, 0.85],
                "strength": round(rng.uniform(0.8, 1.5), 2) if open_side else 0.05},
        "outdoors": {"kind": outdoors_kind, "ground_colours": [[0.12, 0.22, 0.06],
                                                               [0.3, 0.42, 0.15]],
                     "boxes": outdoor_boxes},
        "exposure_ev": round(rng.uniform(-1.0, 1.0), 2),
        "samples": 20,
    }
    # The sound half (issue 22 point 3): array and loudspeaker inside, not drawn.
    array_c = [rng.uniform(rmin[0] + 0.4, rmax[0] - 0.4), rng.uniform(rmin[1] + 0.4,
                                                                      rmax[1] - 0.4),
               rng.uniform(0.8, 1.5)]
    source = [rng.uniform(rmin[0] + 0.3, rmax[0] - 0.3), rng.uniform(rmin[1] + 0.3,
                                                                     rmax[1] - 0.3),
              rng.uniform(0.8, 1.5)]
    kinds = {s: materials[s] for s in SIDES}
    name = (f"blender family seed {seed}: {dx:.2f}×{dy:.2f}×{dz:.2f} m, "
            + ", ".join(f"{s} {looks[s]['kind']}"
                        for s in SIDES)
            + f", {len(boxes)} boxes" + (f", window {window['side']}" if window else "")
            + f", outdoors {outdoors_kind}")
    scene = {
        "name": name,
        "room": {"min_m": r3(rmin), "max_m": r3(rmax),
                 "reflection": {s: REFLECTION[materials[s]] for s in SIDES},
                 "materials": materials},
        "boxes": boxes,
        "array": {"centre_m": r3(array_c), "rotation": {"ypr_deg": [0, 0, 0]},
                  "mics_m": dual_circle_48()},
        "source_m": r3(source),
        "sample_rate_hz": 48000,
        "length_s": 0.1,
        "speed_of_sound_mps": 343.0,
        "vision": {"camera": {"position_m": r3(top), "ypr_deg": r3(ypr),
                              "baseline_m": round(baseline, 4), "width": width,
                              "height": width // 2}},
    }
    return scene, look


def window_box(window, rmin, rmax):
    """The window's hole as a thin box (to keep furniture out of its way)."""
    side = window["side"]
    axis = "xyz".index(side[1])
    ia = [i for i in range(3) if i != axis][0]
    bmin, bmax = [0.0] * 3, [0.0] * 3
    wall = rmin[axis] if side[0] == "-" else rmax[axis]
    bmin[axis], bmax[axis] = wall - 0.3, wall + 0.3
    bmin[ia], bmax[ia] = window["a0_m"], window["a1_m"]
    bmin[2], bmax[2] = 0.0, window["b1_m"]
    return bmin, bmax


def parse_seeds(text):
    seeds = []
    for part in text.split(","):
        if "-" in part:
            a, b = part.split("-")
            seeds += list(range(int(a), int(b) + 1))
        else:
            seeds.append(int(part))
    return seeds


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="tests/fixtures/blender")
    ap.add_argument("--seeds", default="1-16")
    ap.add_argument("--width", type=int, default=1024)
    ap.add_argument("--samples", type=int)
    ap.add_argument("--draw-only", action="store_true", help="write scene.json/look.json only")
    ap.add_argument("--order", choices=["seed", "area"], default="area",
                    help="render order: by seed, or smallest floor area first")
    ap.add_argument("--skip-done", action="store_true", help="skip scenes with both PNGs")
    args = ap.parse_args()
    blender = shutil.which("blender")
    jobs = []
    for seed in parse_seeds(args.seeds):
        scene, look = draw_scene(seed, args.width)
        d = os.path.join(args.out, f"seed{seed:03d}-{args.width}")
        os.makedirs(d, exist_ok=True)
        for name, value in [("scene.json", scene), ("look.json", look)]:
            with open(os.path.join(d, name), "w") as f:
                json.dump(value, f, indent=2, ensure_ascii=False)
                f.write("\n")
        size = [scene["room"]["max_m"][i] - scene["room"]["min_m"][i] for i in range(3)]
        jobs.append((size[0] * size[1], seed, d))
        print(f"seed {seed}: {scene['name']}")
    if args.draw_only:
        return
    if blender is None:
        sys.exit("blender not found (apt-get install -y blender)")
    if args.order == "area":
        jobs.sort()
    for _, seed, d in jobs:
        if args.skip_done and all(os.path.exists(os.path.join(d, f)) for f in
                                  ("top.png", "bottom.png")):
            continue
        cmd = ["nice", "-n", "19", blender, "-b", "--factory-startup", "-noaudio", "-P",
               os.path.join(HERE, "blender_room.py"), "--", "--scene",
               os.path.join(d, "scene.json"), "--look", os.path.join(d, "look.json"),
               "--out", d]
        if args.samples:
            cmd += ["--samples", str(args.samples)]
        t0 = time.time()
        log = os.path.join("/tmp", f"blender-seed{seed}.log")
        with open(log, "w") as f:
            rc = subprocess.call(cmd, stdout=f, stderr=subprocess.STDOUT)
        print(f"seed {seed}: rendered in {time.time() - t0:.0f} s (rc {rc}, log {log})",
              flush=True)
        if rc != 0:
            sys.exit(rc)


if __name__ == "__main__":
    main()
