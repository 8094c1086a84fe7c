#!/usr/bin/env python3
"""Fused room jobs on the Blender family (issue 22 point 3): each committed render's shell heard
through pyroomacoustics, the pair and the responses submitted together, every side scored.

    python3 tests/tools/fuse_render.py --binary target/release/avrecon \
        --family tests/fixtures/blender --work /tmp/blender-fused [--json out.json]
    # only the inputs of one scene (manifest.json, rir.wav), as the API test reads them
    python3 tests/tools/fuse_render.py --prepare tests/fixtures/blender/seed015-1024 --out DIR

Per scene (`scene.json`, scene frame): a pyroomacoustics shoebox of the scene's room (image
sources of order 10), each wall's energy absorption `1 − r²` from the scene's amplitude
reflection `r`, the scene's array (`array.centre_m` + `array.mics_m`) and loudspeaker, 0.1 s at
the scene's rate, no furniture (sound hears the shell). The manifest is the render's own (job
frame, origin the top camera) with an `audio` part: the microphones turned into the job frame
(`camera_truth.json`'s `job_from_scene_rotation`), the array centre and loudspeaker from the
render's truth. Scored as `score_render.py` scores (sides against the truth, alignment, numbers
beyond 20 m), plus which half measured each side (`sources`) and its materials.
"""

import argparse
import json
import math
import os
import subprocess
import sys

import numpy as np
import pyroomacoustics as pra

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from rooms_pra import wav_float32  # noqa: E402
from score_render import SIDES, job_side, score  # noqa: E402

PRA_WALLS = {"-x": "west", "+x": "east", "-y": "south", "+y": "north", "-z": "floor",
             "+z": "ceiling"}


def responses(scene: dict) -> np.ndarray:
    """(n_mics, samples) of the scene's shell, sample 0 = emission."""
    lo = np.array(scene["room"]["min_m"], float)
    hi = np.array(scene["room"]["max_m"], float)
    fs = int(scene.get("sample_rate_hz", 48000))
    reflection = scene["room"]["reflection"]
    materials = {PRA_WALLS[s]: pra.Material(float(1.0 - reflection[s] ** 2)) for s in SIDES}
    room = pra.ShoeBox(hi - lo, fs=fs, materials=materials, max_order=10, air_absorption=False)
    room.add_source(np.array(scene["source_m"], float) - lo)
    centre = np.array(scene["array"]["centre_m"], float)
    mics = np.array(scene["array"]["mics_m"], float)
    room.add_microphone_array((centre + mics - lo).T)
    room.compute_rir()
    shift = pra.constants.get("frac_delay_length") // 2
    n = int(round(float(scene.get("length_s", 0.1)) * fs))
    out = np.zeros((len(mics), n))
    for m in range(len(mics)):
        h = np.asarray(room.rir[m][0], float)[shift:shift + n]
        out[m, : len(h)] = h
    return out


def fused_manifest(folder: str, scene: dict, camera: dict) -> dict:
    manifest = json.load(open(os.path.join(folder, "manifest.json")))
    job_from_scene = np.array(camera["job_from_scene_rotation"], float)
    mics = np.array(scene["array"]["mics_m"], float) @ job_from_scene.T
    truth = manifest["truth"]
    manifest["audio"] = {
        "array": {"positions_m": [[round(float(v), 6) for v in m] for m in mics]},
        "array_position_m": truth["array_centre_m"],
        "source_position_m": truth["source_m"],
        "speed_of_sound_mps": float(scene.get("speed_of_sound_mps", 343.0)),
        "time_zero": "emission",
    }
    return manifest


def prepare(folder: str, work: str) -> tuple[str, str]:
    """Writes the fused job's `manifest.json` and `rir.wav` of one render into `work`."""
    scene = json.load(open(os.path.join(folder, "scene.json")))
    camera = json.load(open(os.path.join(folder, "camera_truth.json")))
    os.makedirs(work, exist_ok=True)
    rir = os.path.join(work, "rir.wav")
    with open(rir, "wb") as f:
        f.write(wav_float32(responses(scene), int(scene.get("sample_rate_hz", 48000))))
    manifest = os.path.join(work, "manifest.json")
    json.dump(fused_manifest(folder, scene, camera), open(manifest, "w"), indent=1)
    return manifest, rir


def run_scene(binary: str, folder: str, work: str) -> dict:
    scene = json.load(open(os.path.join(folder, "scene.json")))
    camera = json.load(open(os.path.join(folder, "camera_truth.json")))
    manifest, rir = prepare(folder, work)
    out = os.path.join(work, "out")
    cmd = [binary, "reconstruct", "--manifest", manifest, "--input",
           f"top={os.path.join(folder, 'top.png')}", "--input",
           f"bottom={os.path.join(folder, 'bottom.png')}", "--input", f"rir={rir}", "--out", out,
           "--quiet"]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        return {"error": done.stderr.strip()[-400:]}
    result = json.load(open(os.path.join(out, "result.json")))
    truth = json.load(open(os.path.join(folder, "truth.json")))
    scored = score(result, truth, camera)
    bounds = {b["side"]: b for b in result["room"]["boundaries"]}
    for s in SIDES:
        scored["sides"][s]["sources"] = bounds.get(s, {}).get("sources", [])
        scored["sides"][s]["materials"] = bounds.get(s, {}).get("materials", [])
    scored["scene_materials"] = scene_materials(scene, camera)
    return scored


def scene_materials(scene: dict, camera: dict) -> dict:
    """The scene's per-side material names, in the job frame's sides."""
    named = camera.get("side_materials_in_scene", scene["room"].get("materials", {}))
    return {job_side(s, camera): m for s, m in named.items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--binary")
    ap.add_argument("--family", help="folder of render folders")
    ap.add_argument("--work", default="/tmp/blender-fused")
    ap.add_argument("--json", help="write every scene's scores here")
    ap.add_argument("--prepare", help="one render folder: write its fused inputs to --out")
    ap.add_argument("--out", help="with --prepare")
    args = ap.parse_args(argv)
    if args.prepare:
        prepare(args.prepare, args.out or args.work)
        return 0
    if not (args.binary and args.family):
        ap.error("--binary and --family, or --prepare")
    scenes = sorted(d for d in os.listdir(args.family)
                    if os.path.exists(os.path.join(args.family, d, "top.png")))
    all_scores = {}
    totals = {"sides": 0, "given": 0, "within_2cm": 0, "off_over_10cm": 0, "null": 0,
              "absurd": 0, "failed": 0}
    for name in scenes:
        s = run_scene(args.binary, os.path.join(args.family, name), os.path.join(args.work, name))
        all_scores[name] = s
        if "error" in s:
            totals["failed"] += 1
            print(f"{name}: failed: {s['error']}")
            continue
        cells = []
        for side in SIDES:
            c = s["sides"][side]
            mat = s["scene_materials"].get(side, "?")[:5]
            src = "+".join(x[0] for x in c["sources"]) or "-"
            totals["sides"] += 1
            if c["error_m"] is None:
                totals["null"] += 1
                cells.append(f"{side}[{mat}] null")
                continue
            totals["given"] += 1
            totals["within_2cm"] += abs(c["error_m"]) <= 0.02
            totals["off_over_10cm"] += abs(c["error_m"]) > 0.10
            labels = ",".join(m for m in c["materials"] if m in ("glass", "glossy", "absorbent"))
            cells.append(f"{side}[{mat}] {c['error_m']:+.3f} {src}{'/' + labels if labels else ''}")
        totals["absurd"] += s["absurd"]
        a = s["alignment_deg"]
        print(f"{name}: align {'n/a' if a is None else f'{a:.2f}°'} | " + " ".join(cells))
    print(json.dumps(totals))
    if args.json:
        json.dump(all_scores, open(args.json, "w"), indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
