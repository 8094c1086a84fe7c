#!/usr/bin/env python3
"""Baseline of the audio half of room jobs over families of rooms from pyroomacoustics (issue 21).

For N seeds per family and array it writes the room with tests/tools/rooms_pra.py, runs the
service offline on it exactly as a user would (`avrecon reconstruct --manifest manifest.json
--input rir=rir.wav --out DIR`, nothing in `options`), and scores the result against the room's
truth.json itself (the result's own `evaluation` block is not used: the manifest carries no
truth).

Per box room (shoebox, shoebox-rt, furniture), for each of the six sides: the boundary the
result reports (`room.boundaries[side].offset_m`, a coordinate in the room frame) against the
true wall: within 2 cm, within 5 cm, a phantom (reported more than 10 cm from the true wall), or
missing (null). A floor the service placed from `array_height_m` (the planar array's manifest
gives it) is counted apart as `placed`, not as measured. Azimuth error: for every boundary made
from a reflector, the reflector's azimuth against the azimuth of that side's true first-order
image source seen from the array centre (walls only; SPEC §1 azimuth from +y toward +x).

Per non-box room (l-shape, slanted): each true surface whose first-order echo reaches the array
centre (truth `planes[].first_order`) is found when a result plane lies within 2 cm and 2° of it;
a result plane that matches no true surface within 10 cm and 5° is a phantom.

With --explain, each wrong or missing side prints which echo the service took for it: the
reflector's time of arrival and image source against the true image sources up to order 3
(nearest by image position), and what the true first-order echo of that side was.

Usage (nice -n 10 on a shared machine):
  python tests/bench/audio_families.py --binary /tmp/avrecon-base --families shoebox \
      --arrays planar,3d --seeds 1-12 --work /tmp/families [--explain] [--json out.json]
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
import rooms_pra  # noqa: E402

SIDES = ("-x", "+x", "-y", "+y", "-z", "+z")


def side_index(side: str) -> tuple[int, int]:
    """(axis, 0 for min / 1 for max)."""
    return "xyz".index(side[1]), 0 if side[0] == "-" else 1


def azimuth_deg(v) -> float:
    return math.degrees(math.atan2(v[0], v[1]))


def az_diff(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


def first_order_image(truth: dict, side: str) -> np.ndarray:
    a, k = side_index(side)
    wall = (truth["room"]["min_m"], truth["room"]["max_m"])[k][a]
    img = np.array(truth["source_m"], float)
    img[a] = 2 * wall - img[a]
    return img


def box_images(truth: dict, max_order: int = 3) -> list[tuple[str, int, np.ndarray]]:
    """Image sources of the truth box up to `max_order`, each with a label naming the sides
    it lies beyond (with the reflection count per axis) and its order."""
    lo, hi = np.array(truth["room"]["min_m"]), np.array(truth["room"]["max_m"])
    src = np.array(truth["source_m"], float)
    per_axis = []
    for a in range(3):
        size = hi[a] - lo[a]
        opts = []
        for n in range(-2, 3):
            for i in range(2):
                order = abs(2 * n - i)
                pos = lo[a] + 2 * n * size + (src[a] - lo[a]) * (1 if i == 0 else -1)
                if order <= max_order:
                    side = "" if order == 0 else ("-" if pos < lo[a] else "+") + "xyz"[a]
                    opts.append((order, pos, side + (f"^{order}" if order > 1 else "")))
        per_axis.append(opts)
    out = []
    for (ox, px, lx), (oy, py, ly), (oz, pz, lz) in itertools.product(*per_axis):
        order = ox + oy + oz
        if 1 <= order <= max_order:
            out.append((" ".join(s for s in (lx, ly, lz) if s), order, np.array([px, py, pz])))
    return out


def run_service(binary: str, folder: Path) -> tuple[dict | None, str]:
    out = folder / "out"
    cmd = [binary, "reconstruct", "--manifest", str(folder / "manifest.json"),
           "--input", f"rir={folder / 'rir.wav'}", "--out", str(out), "--quiet"]
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        return None, (p.stderr or p.stdout).strip().splitlines()[-1] if (p.stderr or p.stdout) else f"exit {p.returncode}"
    return json.loads((out / "result.json").read_text()), ""


def score_box(truth: dict, result: dict, c: float) -> dict:
    # Schema 2: a list of {side, offset_m, ...}; a side not measured is absent or null.
    room = {b["side"]: b for b in result["room"]["boundaries"] if b.get("offset_m") is not None}
    planes = result.get("planes", [])
    reflectors = result.get("reflectors", [])
    sides = {}
    for side in SIDES:
        a, k = side_index(side)
        true = (truth["room"]["min_m"], truth["room"]["max_m"])[k][a]
        b = room.get(side)
        entry = {"truth_m": true, "estimate_m": None, "error_m": None, "status": "missing",
                 "reflector": None, "azimuth_error_deg": None}
        if b is not None:
            est = b["offset_m"]
            err = abs(est - true)
            entry.update(estimate_m=est, error_m=err)
            if b.get("placed_from"):
                entry["status"] = "placed"
            elif err <= 0.02:
                entry["status"] = "2cm"
            elif err <= 0.05:
                entry["status"] = "5cm"
            elif err <= 0.10:
                entry["status"] = "10cm"
            else:
                entry["status"] = "phantom"
            plane = next((p for p in planes if p.get("boundary") == side and p.get("reflector") is not None), None)
            if plane is not None and plane["reflector"] < len(reflectors):
                r = reflectors[plane["reflector"]]
                entry["reflector"] = plane["reflector"]
                if side[1] != "z" and r.get("azimuth_deg") is not None:
                    entry["azimuth_error_deg"] = az_diff(r["azimuth_deg"], azimuth_deg(first_order_image(truth, side)))
        sides[side] = entry
    return sides


def plane_match(p_normal, p_offset, t: dict, dist_m: float, angle_deg: float) -> bool:
    n = np.array(p_normal, float)
    n /= np.linalg.norm(n)
    tn = np.array(t["normal"], float)
    ang = math.degrees(math.acos(np.clip(n @ tn, -1.0, 1.0)))
    return ang <= angle_deg and abs(p_offset - t["offset_m"]) <= dist_m


def score_poly(truth: dict, result: dict) -> dict:
    planes = [p for p in result.get("planes", []) if p.get("normal") is not None]
    planes = [p for p in planes if p.get("reflector") is not None]  # measured, not placed
    first = [t for t in truth["planes"] if t["first_order"]]
    found = sum(any(plane_match(p["normal"], p["offset_m"], t, 0.02, 2.0) for p in planes) for t in first)
    phantoms = sum(not any(plane_match(p["normal"], p["offset_m"], t, 0.10, 5.0) for t in truth["planes"])
                   for p in planes)
    return {"first_order_surfaces": len(first), "found_2cm_2deg": found, "reported_planes": len(planes),
            "phantoms": phantoms}


def score_furniture(truth: dict, result: dict) -> dict:
    """Furniture faces whose first-order echo reaches the array centre, found as a result plane
    within 2 cm and 2° (any role), and object planes matching no furniture face within 10 cm."""
    zero = {w: 0.0 for w in rooms_pra.SHOEBOX_WALLS}
    surfaces = rooms_pra.box_surfaces(truth["room"]["min_m"], truth["room"]["max_m"], zero, zero)
    n_room = len(surfaces)
    for b in truth["boxes"]:
        surfaces += rooms_pra.furniture_faces(b["min_m"], b["max_m"], b["label"], 0.0, 0.0)
    src, centre = np.array(truth["source_m"], float), np.zeros(3)
    faces = [s.truth(centre) for k, s in enumerate(surfaces) if k >= n_room
             and rooms_pra.first_order_point(k, surfaces, src, centre) is not None]
    planes = [p for p in result.get("planes", []) if p.get("reflector") is not None]
    found = sum(any(plane_match(p["normal"], p["offset_m"], f, 0.02, 2.0) for p in planes) for f in faces)
    objects = [p for p in planes if p.get("role") == "object"]
    all_faces = [s.truth(centre) for s in surfaces[n_room:]]
    stray = sum(not any(plane_match(p["normal"], p["offset_m"], f, 0.10, 5.0) for f in all_faces) for p in objects)
    return {"faces_heard": len(faces), "faces_found": found, "object_planes": len(objects),
            "object_planes_on_no_face": stray}


def explain(folder: Path, truth: dict, result: dict, sides: dict, c: float) -> list[str]:
    lines = []
    images = box_images(truth)
    reflectors = result.get("reflectors", [])
    for side, e in sides.items():
        if e["status"] in ("2cm", "5cm", "placed"):
            continue
        true_img = first_order_image(truth, side)
        head = (f"  {folder.name} {side}: truth {e['truth_m']:+.3f} m, reported "
                f"{'null' if e['estimate_m'] is None else format(e['estimate_m'], '+.3f') + ' m'}; "
                f"true first-order echo at {1e3 * np.linalg.norm(true_img) / c:.2f} ms "
                f"({1e3 * (np.linalg.norm(true_img) - np.linalg.norm(truth['source_m'])) / c:.1f} ms after the "
                f"direct sound), az {azimuth_deg(true_img):.0f}°")
        r = reflectors[e["reflector"]] if e["reflector"] is not None else None
        if r is None:
            # Was the true echo picked at all? The reflector nearest in time to it.
            near = sorted(reflectors, key=lambda q: abs(q["toa_s"] - np.linalg.norm(true_img) / c))
            if near:
                q = near[0]
                head += (f"; nearest reflector in time: {1e3 * q['toa_s']:.2f} ms az {q['azimuth_deg']:.0f}° "
                         f"accepted={q.get('accepted')} reason={q.get('reason')}")
            else:
                head += "; no reflectors"
            lines.append(head)
            continue
        im = np.array(r["image_source_m"], float) if r.get("image_source_m") else None
        if im is not None:
            label, order, pos = min(images, key=lambda t: np.linalg.norm(t[2] - im))
            head += (f"; taken: reflector {e['reflector']} at {1e3 * r['toa_s']:.2f} ms, az {r['azimuth_deg']:.0f}°"
                     f" el {r['elevation_deg']:.0f}°, image {np.round(im, 2).tolist()}"
                     f" = true image [{label}] (order {order}, {1e3 * np.linalg.norm(pos) / c:.2f} ms,"
                     f" {np.linalg.norm(pos - im):.2f} m off)")
        lines.append(head)
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--binary", default="/tmp/avrecon-base")
    ap.add_argument("--families", default="shoebox")
    ap.add_argument("--arrays", default="planar,3d")
    ap.add_argument("--seeds", default="1-12")
    ap.add_argument("--work", type=Path, default=Path("/tmp/audio-families"))
    ap.add_argument("--explain", action="store_true")
    ap.add_argument("--reuse", action="store_true", help="keep rooms already written under --work")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    seeds = rooms_pra.parse_seeds(args.seeds)
    rows, records = [], []
    for family in args.families.split(","):
        for array in args.arrays.split(","):
            stats = {k: 0 for k in ("rooms", "failed", "sides", "2cm", "5cm", "10cm", "phantom", "missing",
                                    "placed", "rooms_all_2cm")}
            az, poly, furn = [], {"first": 0, "found": 0, "planes": 0, "phantoms": 0}, {}
            t_gen = t_run = 0.0
            for seed in seeds:
                t0 = time.monotonic()
                folder = args.work / f"{family}-{array}-s{seed}"
                if not (args.reuse and (folder / "pra.json").exists()):
                    folder = rooms_pra.write_room(args.work, family, array, seed)
                t1 = time.monotonic()
                result, err = run_service(args.binary, folder)
                t_gen += t1 - t0
                t_run += time.monotonic() - t1
                truth = json.loads((folder / "truth.json").read_text())
                c = json.loads((folder / "manifest.json").read_text())["audio"]["speed_of_sound_mps"]
                stats["rooms"] += 1
                rec = {"room": folder.name, "error": err or None}
                if result is None:
                    stats["failed"] += 1
                    print(f"{folder.name}: job failed: {err}", flush=True)
                elif "room" in truth:
                    sides = score_box(truth, result, c)
                    rec["sides"] = sides
                    if truth.get("boxes"):
                        f = score_furniture(truth, result)
                        rec["furniture"] = f
                        for k in f:
                            furn[k] = furn.get(k, 0) + f[k]
                    for e in sides.values():
                        stats["sides"] += 1
                        stats["2cm" if e["status"] == "2cm" else e["status"]] += 1
                        if e["azimuth_error_deg"] is not None:
                            az.append(e["azimuth_error_deg"])
                    good = all(e["status"] in ("2cm", "placed") for e in sides.values())
                    stats["rooms_all_2cm"] += good
                    print(f"{folder.name}: " + " ".join(
                        f"{s}={e['status']}" + (f"({100 * e['error_m']:.1f}cm)" if e["error_m"] is not None and e["status"] not in ("2cm", "placed") else "")
                        for s, e in sides.items()), flush=True)
                    if args.explain and not good:
                        for line in explain(folder, truth, result, sides, c):
                            print(line, flush=True)
                else:
                    s = score_poly(truth, result)
                    rec["planes"] = s
                    poly["first"] += s["first_order_surfaces"]
                    poly["found"] += s["found_2cm_2deg"]
                    poly["planes"] += s["reported_planes"]
                    poly["phantoms"] += s["phantoms"]
                    print(f"{folder.name}: {s}", flush=True)
                records.append(rec)
            row = {"family": family, "array": array, **stats, "poly": poly, "furniture": furn,
                   "az_median": float(np.median(az)) if az else None, "az_max": max(az) if az else None,
                   "gen_s": t_gen, "run_s": t_run}
            rows.append(row)
    print()
    print("| family | array | rooms | boundaries | within 2 cm | within 5 cm | phantom (>10 cm) | missing | floor placed from height | rooms all right | azimuth error median / max |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        if r["sides"]:
            measured = r["sides"] - r["placed"]
            az = f"{r['az_median']:.2f}° / {r['az_max']:.2f}°" if r["az_median"] is not None else "-"
            print(f"| {r['family']} | {r['array']} | {r['rooms']} ({r['failed']} failed) | {measured} measured |"
                  f" {r['2cm']} | {r['2cm'] + r['5cm']} | {r['phantom']} | {r['missing']} | {r['placed']} |"
                  f" {r['rooms_all_2cm']} | {az} |")
    for r in rows:
        if r["poly"]["first"]:
            p = r["poly"]
            print(f"| {r['family']} | {r['array']} | {r['rooms']} ({r['failed']} failed) | {p['first']} first-order surfaces |"
                  f" {p['found']} (2 cm, 2°) | | {p['phantoms']} of {p['planes']} planes | | | | |")
    for r in rows:
        if r["furniture"]:
            f = r["furniture"]
            print(f"furniture {r['array']}: {f['faces_found']} of {f['faces_heard']} furniture faces with a first-order "
                  f"echo found within 2 cm and 2°; {f['object_planes']} object planes, {f['object_planes_on_no_face']} on no face")
    if args.json:
        args.json.write_text(json.dumps({"rows": rows, "rooms": records}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
