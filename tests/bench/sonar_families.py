#!/usr/bin/env python3
"""Baseline of the sonar pipeline on scene families from the independent trimesh renderer
(issue 23 point 1): runs `avrecon reconstruct` offline on each scene folder and scores the
result against the scene's own truth — never the result's `evaluation` block.

Per scene, with C = the truth vertices *seen as corners* in at least two views (scene.json
`corners`, see tests/tools/sonar_trimesh.py `corner_flags`):

* measured: vertices of C matched by a result point (truth vertices and result points paired
  one to one, nearest pairs first, within 3 cm);
* error: distance of each matched point, split by how many views the point was measured from
  (2, or 3 and more) and, separately, by how many views the scene has;
* wrong: result points more than 3 cm from every truth vertex;
* nearest vertex: the distance of *every* result point to its nearest truth vertex, without the
  3 cm association gate (median and 90th percentile): how far the wrong points are, and whether
  a change moves points towards the vertices though they are still outside the gate;
* empty views: views in which the service found no feature (a failed run counts all its
  views), with the reason the result gives for each (`no_feature_reason`).

Usage (the scenes are rendered first when --render is given):

    nice -n 10 python3 tests/bench/sonar_families.py --bin /tmp/sonar2-avrecon \\
        --scenes /tmp/sonar2-scenes --render 1:40 --out /tmp/sonar2-runs

Prints a table; writes OUT/scores.json with every scene's numbers.
"""

from __future__ import annotations

import argparse
import glob
import json
import math
import os
import subprocess
import sys

WRONG_M = 0.03


def match_one_to_one(truth, found, within):
    """Nearest pairs first, each truth point and each found point used once."""
    pairs = []
    for i, t in enumerate(truth):
        for j, f in enumerate(found):
            d = math.dist(t, f)
            if d <= within:
                pairs.append((d, i, j))
    pairs.sort()
    used_t, used_f, out = set(), set(), {}
    for d, i, j in pairs:
        if i not in used_t and j not in used_f:
            used_t.add(i)
            used_f.add(j)
            out[i] = (j, d)
    return out


def run_scene(binary, scene_dir, out_dir):
    manifest = os.path.join(scene_dir, "manifest.json")
    frames = sorted(glob.glob(os.path.join(scene_dir, "frame_*.png")), key=lambda p: int(p.rsplit("_", 1)[1][:-4]))
    cmd = [binary, "reconstruct", "--manifest", manifest, "--out", out_dir, "--quiet"]
    for f in frames:
        cmd += ["--input", f"frame={f}"]
    p = subprocess.run(cmd, capture_output=True, text=True)
    result_path = os.path.join(out_dir, "result.json")
    if p.returncode != 0 or not os.path.exists(result_path):
        return None, (p.stderr.strip() or p.stdout.strip())[-400:]
    return json.load(open(result_path)), None


def score(scene_dir, result, error):
    truth = json.load(open(os.path.join(scene_dir, "truth.json")))
    scene = json.load(open(os.path.join(scene_dir, "scene.json")))
    corners = scene["corners"]
    n_views = len(corners)
    vertices = truth["points_m"]
    c_set = [i for i in range(len(vertices)) if sum(corners[k][i] for k in range(n_views)) >= 2]
    row = {
        "scene": os.path.basename(scene_dir),
        "views": n_views,
        "sensor": scene["sensor_model"],
        "seabed": scene["seabed"]["kind"],
        "display": scene["imaging"]["display"],
        "objects": "+".join(o["type"] for o in scene["objects"]),
        "range_m": sum(v["range_m"] for v in scene["views"]) / n_views,
        "corner_vertices": len(c_set),
        "vertices": len(vertices),
        "error": error,
    }
    if result is None:
        row.update(measured=0, points=0, wrong=0, err2=[], err3=[], nearest=[], empty_views=n_views, empty_list=list(range(n_views)), empty_reasons=["failed"] * n_views)
        return row
    found = [p["position_m"] for p in result["points"]]
    match = match_one_to_one(vertices, found, WRONG_M)
    by_found = {j: (i, d) for i, (j, d) in match.items()}
    err2, err3 = [], []
    for j, p in enumerate(result["points"]):
        if j in by_found:
            (err2 if len(p["views"]) <= 2 else err3).append(by_found[j][1])
    nearest = [min(math.dist(f, v) for v in vertices) for f in found] if vertices else []
    wrong = sum(1 for d in nearest if d > WRONG_M)
    with_features = {f["view"] for f in result["features"]}
    empty = [k for k in range(n_views) if k not in with_features]
    # Why each empty view is empty, as the result says it (the code before the colon); a view
    # missing from the result's `views` list is one dropped in silence.
    reported = {v["view"]: v.get("no_feature_reason") for v in result.get("views", [])}
    reasons = [(reported[k] or "unexplained").split(":")[0] if k in reported else "not-reported" for k in empty]
    row.update(
        measured=sum(1 for i in c_set if i in match),
        points=len(found),
        wrong=wrong,
        err2=err2,
        err3=err3,
        nearest=nearest,
        empty_views=len(empty),
        empty_list=empty,
        empty_reasons=reasons,
        features=len(result["features"]),
    )
    return row


def rmse(values):
    return math.sqrt(sum(v * v for v in values) / len(values)) * 1000 if values else float("nan")


def percentile(values, q):
    """The q-quantile (0..1) of values, nearest rank; NaN when there are none."""
    if not values:
        return float("nan")
    v = sorted(values)
    return v[min(len(v) - 1, max(0, math.ceil(q * len(v)) - 1))]


def summarise(rows, label):
    c = sum(r["corner_vertices"] for r in rows)
    m = sum(r["measured"] for r in rows)
    pts = sum(r["points"] for r in rows)
    wrong = sum(r["wrong"] for r in rows)
    e2 = [e for r in rows for e in r["err2"]]
    e3 = [e for r in rows for e in r["err3"]]
    views = sum(r["views"] for r in rows)
    empty = sum(r["empty_views"] for r in rows)
    failed = sum(1 for r in rows if r["error"])
    near = [d for r in rows for d in r["nearest"]]
    frac = f"{m}/{c} ({100 * m / c:.0f} %)" if c else "0/0"
    wrong_pct = f" ({100 * wrong / pts:.0f} %)" if pts else ""
    return (
        f"| {label} | {len(rows)} | {frac} | {rmse(e2):.1f} (n={len(e2)}) | {rmse(e3):.1f} (n={len(e3)}) "
        f"| {wrong}/{pts}{wrong_pct} | {1000 * percentile(near, 0.5):.0f} / {1000 * percentile(near, 0.9):.0f} "
        f"| {empty}/{views} | {failed} |"
    )


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--bin", required=True, help="avrecon binary (a copy of the release build)")
    ap.add_argument("--scenes", required=True, help="folder of seed-NNNN scene folders")
    ap.add_argument("--render", help="FIRST:LAST seeds to render into --scenes first")
    ap.add_argument("--out", required=True, help="folder for the runs' outputs and scores.json")
    args = ap.parse_args(argv)
    if args.render:
        first, last = map(int, args.render.split(":"))
        tool = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tools", "sonar_trimesh.py")
        subprocess.run([sys.executable, tool, "--seed", str(first), "--count", str(last - first + 1), "--out", args.scenes], check=True)
    rows = []
    for scene_dir in sorted(glob.glob(os.path.join(args.scenes, "seed-*"))):
        out_dir = os.path.join(args.out, os.path.basename(scene_dir))
        result, error = run_scene(args.bin, scene_dir, out_dir)
        r = score(scene_dir, result, error)
        rows.append(r)
        print(
            f"{r['scene']}: {r['views']} views {r['sensor']} seabed {r['seabed']} {r['display']} {r['objects']} "
            f"at {r['range_m']:.2f} m: measured {r['measured']}/{r['corner_vertices']}, points {r['points']}, "
            f"wrong {r['wrong']}, empty views {list(zip(r['empty_list'], r['empty_reasons']))}"
            + (f", FAILED: {error}" if error else ""),
            file=sys.stderr,
        )
    os.makedirs(args.out, exist_ok=True)
    json.dump(rows, open(os.path.join(args.out, "scores.json"), "w"), indent=1)
    print("| family | scenes | corner vertices (≥2 views) measured | RMSE mm, 2-view points | RMSE mm, ≥3-view points | wrong/points | nearest vertex mm, median / p90 (no gate) | views with no feature | failed runs |")
    print("|---|---|---|---|---|---|---|---|---|")
    print(summarise(rows, "all"))
    groups = [
        ("2 views", lambda r: r["views"] == 2),
        ("≥3 views", lambda r: r["views"] >= 3),
        ("range < 2 m", lambda r: r["range_m"] < 2),
        ("range ≥ 2 m", lambda r: r["range_m"] >= 2),
    ]
    for kind in ("prism", "box", "cylinder", "pyramid"):
        groups.append((f"with a {kind}", lambda r, kind=kind: kind in r["objects"].split("+")))
    groups.append(("1 object", lambda r: "+" not in r["objects"]))
    groups.append(("2–3 objects", lambda r: "+" in r["objects"]))
    for key in ("sensor", "seabed", "display"):
        for value in sorted({r[key] for r in rows}):
            groups.append((f"{key} {value}", lambda r, key=key, value=value: r[key] == value))
    for label, pred in groups:
        sub = [r for r in rows if pred(r)]
        if sub:
            print(summarise(sub, label))
    reasons = {}
    for r in rows:
        for why in r["empty_reasons"]:
            reasons[why] = reasons.get(why, 0) + 1
    print()
    print("views with no feature, by the reason the result gives: " + (", ".join(f"{k} {v}" for k, v in sorted(reasons.items())) or "none"))


if __name__ == "__main__":
    main()
