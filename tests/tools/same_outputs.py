#!/usr/bin/env python3
"""Do two builds of avrecon reconstruct the examples the same? For a refactor that must not change
what the service computes.

    python3 tests/tools/same_outputs.py --old OLD/avrecon --new target/release/avrecon

Each example of examples/ is rendered once by `--old`'s `synth` (so both builds see the same bytes;
the room scenes with both halves are also run with vision alone), then reconstructed by both
builds with `reconstruct`. Every artifact must be byte for byte the same; `result.json` the same
but for `timings_ms` (a room result of schema_version 2 is compared with one keyed by side as
version 1 had it); `model.glb` the same binary chunk and the same JSON but for a boundary's `side`
in its extras. Exits 1 and names what differs.
"""

import argparse
import json
import pathlib
import shutil
import struct
import subprocess
import sys
import tempfile

SIDES = ["-x", "+x", "-y", "+y", "-z", "+z"]
ROOT = pathlib.Path(__file__).resolve().parents[2]


def inputs(capture):
    args = []
    for f in sorted(capture.iterdir(), key=lambda p: (len(p.name), p.name)):
        part = {"rir.wav": "rir", "top.png": "top", "bottom.png": "bottom"}.get(f.name)
        if f.name.startswith("frame_"):
            part = "frame"
        if part:
            args += ["--input", f"{part}={f}"]
    return args


def reconstruct(binary, manifest, args, out):
    shutil.rmtree(out, ignore_errors=True)
    cmd = [binary, "reconstruct", "--quiet", "--manifest", str(manifest), *args, "--out", str(out)]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)


def runs(old, new, work):
    """Render every example with `old`, reconstruct it with both; yields (name, old_dir, new_dir)."""
    for scene in sorted((ROOT / "examples").glob("*/scene.json")):
        name = scene.parent.name
        capture = work / "capture" / name
        if not capture.exists():
            kind = name.split("-")[0]
            subprocess.run([old, "synth", kind, "--scene", str(scene), "--out", str(capture)],
                           check=True, stdout=subprocess.DEVNULL)
        manifest = json.loads((capture / "manifest.json").read_text())
        variants = [(name, capture / "manifest.json", inputs(capture))]
        if "vision" in manifest and "audio" in manifest:
            manifest.pop("audio")
            vision_only = capture / "manifest_vision.json"
            vision_only.write_text(json.dumps(manifest))
            pair = ["--input", f"top={capture / 'top.png'}", "--input", f"bottom={capture / 'bottom.png'}"]
            variants.append((name + " (vision only)", vision_only, pair))
        for label, m, args in variants:
            key = label.replace(" ", "_").replace("(", "").replace(")", "")
            a, b = work / "old" / key, work / "new" / key
            reconstruct(old, m, args, a)
            reconstruct(new, m, args, b)
            yield label, a, b


def result_shape(r):
    r = dict(r)
    r.pop("timings_ms", None)
    room = r.get("room")
    if r.pop("schema_version", 1) == 2 and isinstance(room, dict):
        keyed = {s: None for s in SIDES}
        for b in room.get("boundaries", []):
            b = dict(b)
            keyed[b.pop("side")] = b
        r["room"] = dict(room, boundaries=keyed)
    return r


def glb(path):
    data = path.read_bytes()
    n = struct.unpack_from("<I", data, 12)[0]
    doc = json.loads(data[20:20 + n])
    for node in doc.get("nodes", []):
        if isinstance(node.get("extras"), dict):
            node["extras"].pop("side", None)
    return doc, data[20 + n:]


def differences(a, b):
    found = []
    names_a = {p.name for p in a.iterdir()}
    names_b = {p.name for p in b.iterdir()}
    found += [f"{n} only in the new" for n in sorted(names_b - names_a)]
    found += [f"{n} only in the old" for n in sorted(names_a - names_b)]
    for n in sorted(names_a & names_b):
        if n == "result.json":
            same = result_shape(json.loads((a / n).read_text())) == result_shape(json.loads((b / n).read_text()))
        elif n == "model.glb":
            same = glb(a / n) == glb(b / n)
        else:
            same = (a / n).read_bytes() == (b / n).read_bytes()
        if not same:
            found.append(f"{n} differs")
    return found


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--old", required=True, help="avrecon binary before the change")
    ap.add_argument("--new", required=True, help="avrecon binary after the change")
    ap.add_argument("--work", help="folder for the captures and outputs (default: a temp folder)")
    opts = ap.parse_args()
    work = pathlib.Path(opts.work or tempfile.mkdtemp(prefix="same-outputs-"))
    bad = 0
    for label, a, b in runs(opts.old, opts.new, work):
        found = differences(a, b)
        print(f"{label}: {'the same' if not found else '; '.join(found)}")
        bad += bool(found)
    print(f"{bad} of the runs differ (outputs in {work})")
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
