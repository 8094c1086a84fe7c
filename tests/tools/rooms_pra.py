#!/usr/bin/env python3
"""Room captures from an independent simulator (pyroomacoustics), drawn from seeds (issue 21).

Each room is written as a folder the service accepts as it is:

  manifest.json  kind "room", audio only, no `options`, no inline truth (a new user's upload):
                 the array centre is the origin and the array's axes are the room's (the
                 simulator's x, y, z), `source_position_m` relative to the array centre,
                 `time_zero: "emission"`, `speed_of_sound_mps` the simulator's; the planar array
                 also gives `array_height_m` (its height above the floor).
  rir.wav        one float32 WAV, channel k = microphone k, 48 kHz; sample 0 is the emission
                 (pyroomacoustics delays every arrival by frac_delay_length // 2 samples, the
                 half-length of its fractional-delay filter; those samples are cut, so the
                 direct sound lands at distance / c exactly, see --selfcheck).
  truth.json     our truth format (SPEC §5) in the manifest's room frame: `room` {min_m, max_m}
                 (box rooms only), `boxes` (furniture), `array_centre_m` ([0, 0, 0]),
                 `source_m`; non-box rooms add `planes`: every surface as
                 {label, normal (unit, pointing out of the room), offset_m (normal · p on the
                 plane), polygon_m, absorption, first_order}, `first_order` telling whether its
                 first-order specular echo reaches the array centre. (`Truth` in src refuses
                 unknown fields, so a truth.json with `planes` cannot be inlined in a manifest
                 until it gains that field.)
  pra.json       what was drawn: family, seed, per-surface absorption and scattering, SNR,
                 image-source order, ray tracing, simulator version.

Families (--family):
  shoebox        ShoeBox 2.5-12 m a side, 2.3-5 m high, a Material per wall (energy absorption
                 0.02-0.6), image sources of order 8 (--max-order), no scattering.
  shoebox-rt     the same rooms with per-wall scattering 0.05-0.5 and pyroomacoustics' hybrid
                 simulation (image sources of order 8 for the specular part, ray tracing for the
                 scattered energy).
  furniture      a shoebox room with one or two boxes standing on the floor (a table, a
                 cabinet), built as a general `Room` of walls: the boxes' five faces are walls
                 whose normals point into the box, which pyroomacoustics' image-source model
                 treats as obstructing and reflecting surfaces. A general room's image-source
                 tree is walls^order, so the order is 3 (16 surfaces) and ray tracing adds the
                 later, scattered energy.
  l-shape        an L-shaped room (Room.from_corners + extrude): a rectangle 4-12 m by 4-12 m
                 with one corner rectangle removed; image sources of order 4 plus ray tracing.
  slanted        a four-walled room whose one wall is turned 5-25 degrees off the axes
                 (from_corners + extrude); image sources of order 4 plus ray tracing.

In every family the array centre and the loudspeaker are at least 0.5 m from every surface
(and from furniture), at least 1 m apart, and see each other; the SNR is drawn from 15-45 dB and
defined as our simulator does: mean power of the written response over all channels over the
noise variance.

Arrays (--array): `planar` is our `dual-circle-48` preset (24 mics at r = 0.085 m at angles
2 pi k / 24 and 24 at r = 0.106 m turned by pi / 24, z = 0; the manifest names the preset);
`3d` is the same rings split 6 cm in height (inner +3 cm, outer -3 cm, given as positions_m; the
repository's own 3D test array); `sphere32` is 32 capsules on a 5 cm-radius sphere (a Fibonacci
lattice; positions_m). `spread` is microphones spread over the room, as dEchorate's: six stands
anywhere in the room (0.5 m from every surface and furniture, 0.8-1.8 m high, at least 0.7 m from
each other and from the loudspeaker), each with two capsules 4 cm apart along a random horizontal
direction; the manifest gives them and the loudspeaker in the simulator's frame
(`array.frame: "room"`), and truth.json is in that frame too (origin at the room's corner, where
the simulator has it).

Usage:
  rooms_pra.py --family shoebox --array planar --seeds 1-12 --out DIR
  rooms_pra.py --selfcheck        # first-order echo times and levels against truth.json
"""

from __future__ import annotations

import argparse
import json
import math
import struct
import sys
import zlib
from pathlib import Path

import numpy as np
import pyroomacoustics as pra

FS = 48_000
LENGTH_S = 0.16
FAMILIES = ("shoebox", "shoebox-rt", "furniture", "l-shape", "slanted")
ARRAYS = ("planar", "3d", "sphere32", "spread")
SPREAD_STATIONS = 6
SPREAD_PAIR_M = 0.04
SHOEBOX_WALLS = ("west", "east", "south", "north", "floor", "ceiling")
# pyroomacoustics' ShoeBox wall name -> our side (room frame = the simulator's axes).
SIDE_OF_WALL = {"west": "-x", "east": "+x", "south": "-y", "north": "+y", "floor": "-z", "ceiling": "+z"}
CLEARANCE_M = 0.5
MIN_SEPARATION_M = 1.0


# ---------------------------------------------------------------- arrays


def dual_circle_48() -> np.ndarray:
    """Our preset `dual-circle-48` (SPEC §3; src/jobs/manifest/room.rs ArraySpec::positions_m)."""
    rings = []
    for radius, offset in ((0.085, 0.0), (0.106, math.pi / 24.0)):
        for k in range(24):
            a = 2.0 * math.pi * k / 24.0 + offset
            rings.append([radius * math.cos(a), radius * math.sin(a), 0.0])
    return np.array(rings)


def array_mics(kind: str) -> np.ndarray:
    """Microphone positions about the array centre, (n, 3), channel order."""
    if kind == "planar":
        return dual_circle_48()
    if kind == "3d":
        mics = dual_circle_48()
        mics[:24, 2] = 0.03
        mics[24:, 2] = -0.03
        return mics
    if kind == "sphere32":
        n, radius = 32, 0.05
        k = np.arange(n) + 0.5
        z = 1.0 - 2.0 * k / n
        phi = math.pi * (1.0 + math.sqrt(5.0)) * k
        rho = np.sqrt(1.0 - z * z)
        return radius * np.stack([rho * np.cos(phi), rho * np.sin(phi), z], axis=1)
    raise ValueError(f"unknown array {kind!r}")


# ---------------------------------------------------------------- geometry helpers


class Surface:
    """A planar polygon with its outward normal (pointing out of the air volume)."""

    def __init__(self, label: str, polygon: np.ndarray, normal: np.ndarray, absorption: float,
                 scattering: float):
        self.label = label
        self.polygon = np.asarray(polygon, dtype=float)  # (k, 3)
        self.normal = np.asarray(normal, dtype=float) / np.linalg.norm(normal)
        self.offset = float(self.normal @ self.polygon[0])
        self.absorption = absorption
        self.scattering = scattering

    def mirror(self, p: np.ndarray) -> np.ndarray:
        return p - 2.0 * (self.normal @ p - self.offset) * self.normal

    def distance(self, p: np.ndarray) -> float:
        """Distance from p to the polygon (not just its plane)."""
        q = p - (self.normal @ p - self.offset) * self.normal
        if self.contains(q):
            return abs(float(self.normal @ p - self.offset))
        best = math.inf
        k = len(self.polygon)
        for i in range(k):
            a, b = self.polygon[i], self.polygon[(i + 1) % k]
            t = np.clip((p - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
            best = min(best, float(np.linalg.norm(p - (a + t * (b - a)))))
        return best

    def contains(self, q: np.ndarray, eps: float = 1e-9) -> bool:
        """q (on the plane) lies inside the polygon (convex or not; even-odd rule in-plane)."""
        u = self.polygon[1] - self.polygon[0]
        u /= np.linalg.norm(u)
        v = np.cross(self.normal, u)
        pts = [((p - self.polygon[0]) @ u, (p - self.polygon[0]) @ v) for p in self.polygon]
        x, y = (q - self.polygon[0]) @ u, (q - self.polygon[0]) @ v
        inside = False
        k = len(pts)
        for i in range(k):
            (x1, y1), (x2, y2) = pts[i], pts[(i + 1) % k]
            if (y1 > y) != (y2 > y):
                xc = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
                if xc > x - eps:
                    inside = not inside
        return inside

    def crossing(self, p0: np.ndarray, p1: np.ndarray, eps: float = 1e-7):
        """Where the open segment p0-p1 crosses the polygon, or None."""
        d0, d1 = self.normal @ p0 - self.offset, self.normal @ p1 - self.offset
        if d0 * d1 >= 0.0 or abs(d0 - d1) < 1e-15:
            return None
        t = d0 / (d0 - d1)
        if t < eps or t > 1.0 - eps:
            return None
        q = p0 + t * (p1 - p0)
        return q if self.contains(q) else None

    def truth(self, origin: np.ndarray) -> dict:
        return {
            "label": self.label,
            "normal": rounded(self.normal),
            "offset_m": round(float(self.normal @ (self.polygon[0] - origin)), 6),
            "polygon_m": [rounded(p - origin) for p in self.polygon],
            "absorption": round(self.absorption, 4),
        }


def rounded(v) -> list:
    return [round(float(x), 6) for x in v]


def visible(p0: np.ndarray, p1: np.ndarray, surfaces: list[Surface], skip=()) -> bool:
    return all(s.crossing(p0, p1) is None for i, s in enumerate(surfaces) if i not in skip)


def first_order_point(k: int, surfaces: list[Surface], source: np.ndarray, receiver: np.ndarray):
    """The specular point of surface k between source and receiver, or None when that
    first-order path does not exist (misses the polygon, or something is in the way)."""
    s = surfaces[k]
    if s.normal @ source - s.offset >= 0 or s.normal @ receiver - s.offset >= 0:
        return None
    image = s.mirror(source)
    q = s.crossing(image, receiver)
    if q is None:
        return None
    if not (visible(source, q, surfaces, skip=(k,)) and visible(q, receiver, surfaces, skip=(k,))):
        return None
    return q


# ---------------------------------------------------------------- rooms


def rng_for(*parts) -> np.random.Generator:
    key = [zlib.crc32(str(p).encode()) for p in parts]
    return np.random.default_rng(key)


def box_surfaces(lo, hi, absorb: dict, scatter: dict) -> list[Surface]:
    """The six faces of the room box [lo, hi], normals out of the room."""
    (x0, y0, z0), (x1, y1, z1) = lo, hi
    faces = {
        "west": ([[x0, y0, z0], [x0, y1, z0], [x0, y1, z1], [x0, y0, z1]], [-1, 0, 0]),
        "east": ([[x1, y0, z0], [x1, y0, z1], [x1, y1, z1], [x1, y1, z0]], [1, 0, 0]),
        "south": ([[x0, y0, z0], [x0, y0, z1], [x1, y0, z1], [x1, y0, z0]], [0, -1, 0]),
        "north": ([[x0, y1, z0], [x1, y1, z0], [x1, y1, z1], [x0, y1, z1]], [0, 1, 0]),
        "floor": ([[x0, y0, z0], [x1, y0, z0], [x1, y1, z0], [x0, y1, z0]], [0, 0, -1]),
        "ceiling": ([[x0, y0, z1], [x0, y1, z1], [x1, y1, z1], [x1, y0, z1]], [0, 0, 1]),
    }
    return [Surface(n, np.array(c), np.array(nv, float), absorb[n], scatter[n])
            for n, (c, nv) in faces.items()]


def furniture_faces(lo, hi, label: str, absorption: float, scattering: float) -> list[Surface]:
    """A box standing on the floor: its top and four sides (the bottom rests on the floor),
    normals pointing into the box (out of the air)."""
    (x0, y0, z0), (x1, y1, z1) = lo, hi
    faces = [
        ("top", [[x0, y0, z1], [x1, y0, z1], [x1, y1, z1], [x0, y1, z1]], [0, 0, -1]),
        ("-x face", [[x0, y0, z0], [x0, y0, z1], [x0, y1, z1], [x0, y1, z0]], [1, 0, 0]),
        ("+x face", [[x1, y0, z0], [x1, y1, z0], [x1, y1, z1], [x1, y0, z1]], [-1, 0, 0]),
        ("-y face", [[x0, y0, z0], [x1, y0, z0], [x1, y0, z1], [x0, y0, z1]], [0, 1, 0]),
        ("+y face", [[x0, y1, z0], [x0, y1, z1], [x1, y1, z1], [x1, y1, z0]], [0, -1, 0]),
    ]
    return [Surface(f"{label} {n}", np.array(c, float), np.array(nv, float), absorption, scattering)
            for n, c, nv in faces]


def extruded_surfaces(corners2d: np.ndarray, height: float, absorb: list, scatter: list,
                      floor_ceiling: tuple) -> list[Surface]:
    """Side walls of a counter-clockwise floor polygon extruded to `height`, floor, ceiling."""
    k = len(corners2d)
    out = []
    for i in range(k):
        a, b = corners2d[i], corners2d[(i + 1) % k]
        edge = b - a
        normal = np.array([edge[1], -edge[0], 0.0])  # right of a CCW edge = outside
        poly = np.array([[a[0], a[1], 0], [b[0], b[1], 0], [b[0], b[1], height], [a[0], a[1], height]],
                        float)
        out.append(Surface(f"wall {i}", poly, normal, absorb[i], scatter[i]))
    floor = np.array([[c[0], c[1], 0.0] for c in corners2d])
    ceiling = np.array([[c[0], c[1], height] for c in corners2d])
    (fa, fs), (ca, cs) = floor_ceiling
    out.append(Surface("floor", floor, np.array([0, 0, -1.0]), fa, fs))
    out.append(Surface("ceiling", ceiling, np.array([0, 0, 1.0]), ca, cs))
    return out


def inside_polygon_2d(p, corners2d) -> bool:
    inside = False
    k = len(corners2d)
    for i in range(k):
        (x1, y1), (x2, y2) = corners2d[i], corners2d[(i + 1) % k]
        if (y1 > p[1]) != (y2 > p[1]):
            if p[0] < x1 + (p[1] - y1) * (x2 - x1) / (y2 - y1):
                inside = not inside
    return inside


def place(rng, lo, hi, surfaces: list[Surface], inside, obstacles=()) -> tuple[np.ndarray, np.ndarray]:
    """Array centre and loudspeaker: clear of every surface and obstacle, 1 m apart, in sight."""
    for _ in range(10_000):
        a = rng.uniform(lo + CLEARANCE_M, hi - CLEARANCE_M)
        s = rng.uniform(lo + CLEARANCE_M, hi - CLEARANCE_M)
        if np.linalg.norm(a - s) < MIN_SEPARATION_M:
            continue
        ok = True
        for p in (a, s):
            if not inside(p) or min(f.distance(p) for f in surfaces) < CLEARANCE_M:
                ok = False
                break
            if any(np.all(p > olo - CLEARANCE_M) and np.all(p < ohi + CLEARANCE_M) for olo, ohi in obstacles):
                ok = False
                break
        if ok and visible(a, s, surfaces):
            return a, s
    raise RuntimeError("no placement found")


def draw_room(family: str, seed: int) -> dict:
    """The room of (family, seed): surfaces, positions, simulator settings. The array kind
    does not change the room, so the arrays are compared on the same rooms."""
    rng = rng_for("room", family, seed)
    rt = family != "shoebox"
    spec: dict = {"family": family, "seed": seed, "boxes": []}
    if family in ("shoebox", "shoebox-rt", "furniture"):
        dims = np.array([rng.uniform(2.5, 12.0), rng.uniform(2.5, 12.0), rng.uniform(2.3, 5.0)])
        absorb = {w: float(rng.uniform(0.02, 0.6)) for w in SHOEBOX_WALLS}
        scatter = {w: (float(rng.uniform(0.05, 0.5)) if rt else 0.0) for w in SHOEBOX_WALLS}
        surfaces = box_surfaces([0, 0, 0], dims, absorb, scatter)
        obstacles = []
        if family == "furniture":
            for label in ["table", "cabinet"][: int(rng.integers(1, 3))]:
                for _ in range(1000):
                    size = np.array([rng.uniform(0.6, 2.0), rng.uniform(0.5, 1.2),
                                     rng.uniform(0.5, min(1.5, dims[2] - 1.2))])
                    if np.any(size[:2] > dims[:2] - 2.5):
                        continue
                    blo = np.array([rng.uniform(0.3, dims[0] - size[0] - 0.3),
                                    rng.uniform(0.3, dims[1] - size[1] - 0.3), 0.0])
                    bhi = blo + size
                    if all(np.any(blo > ohi + 0.3) or np.any(bhi < olo - 0.3) for olo, ohi in obstacles):
                        break
                else:
                    continue
                obstacles.append((blo, bhi))
                surfaces += furniture_faces(blo, bhi, label, float(rng.uniform(0.05, 0.5)),
                                            float(rng.uniform(0.05, 0.5)))
                spec["boxes"].append({"min_m": blo, "max_m": bhi, "label": label})
        lo, hi = np.zeros(3), dims
        array_c, source = place(rng, lo, hi, surfaces, lambda p: True, obstacles)
        spec.update(kind="box", dims=dims, absorb=absorb, scatter=scatter)
        spec["max_order"] = 8 if family != "furniture" else 3
    else:
        height = rng.uniform(2.3, 5.0)
        if family == "l-shape":
            w, d = rng.uniform(4.0, 12.0), rng.uniform(4.0, 12.0)
            cw, cd = rng.uniform(0.3, 0.6) * w, rng.uniform(0.3, 0.6) * d
            corners = np.array([[0, 0], [w, 0], [w, d - cd], [w - cw, d - cd], [w - cw, d], [0, d]])
        else:
            w, d = rng.uniform(3.0, 12.0), rng.uniform(3.0, 12.0)
            slant = math.radians(rng.uniform(5.0, 25.0)) * rng.choice([-1.0, 1.0])
            shift = d * math.tan(slant)
            corners = np.array([[0, 0], [w, 0], [w + shift, d], [0, d]])
            spec["slant_deg"] = math.degrees(slant)
        n = len(corners)
        absorb = [float(rng.uniform(0.02, 0.6)) for _ in range(n)]
        scatter = [float(rng.uniform(0.05, 0.5)) for _ in range(n)]
        fc = tuple((float(rng.uniform(0.02, 0.6)), float(rng.uniform(0.05, 0.5))) for _ in range(2))
        surfaces = extruded_surfaces(corners, height, absorb, scatter, fc)
        lo = np.array([corners[:, 0].min(), corners[:, 1].min(), 0.0])
        hi = np.array([corners[:, 0].max(), corners[:, 1].max(), height])
        array_c, source = place(rng, lo, hi, surfaces, lambda p: inside_polygon_2d(p[:2], corners))
        spec.update(kind="poly", corners=corners, height=height, max_order=4)
    spec.update(surfaces=surfaces, array_centre=array_c, source=source, ray_tracing=rt,
                snr_db=float(rng.uniform(15.0, 45.0)))
    return spec


def material(s: Surface) -> pra.Material:
    return pra.Material(s.absorption, s.scattering) if s.scattering > 0 else pra.Material(s.absorption)


def build_pra_room(spec: dict, mics: np.ndarray) -> pra.Room:
    surfaces: list[Surface] = spec["surfaces"]
    rt = spec["ray_tracing"]
    if spec["family"] in ("shoebox", "shoebox-rt"):
        mats = {s.label: material(s) for s in surfaces}
        room = pra.ShoeBox(spec["dims"], fs=FS, materials=mats, max_order=spec["max_order"],
                           air_absorption=False, ray_tracing=rt)
        for w in room.walls:  # the name-to-plane mapping we rely on, checked every time
            ours = next(s for s in surfaces if s.label == w.name)
            assert np.allclose(w.normal, ours.normal, atol=1e-6), (w.name, w.normal)
    else:
        walls = []
        for s in surfaces:
            corners = s.polygon.T.copy()
            wall = pra.wall_factory(corners, [s.absorption], [s.scattering], s.label)
            if np.dot(wall.normal, s.normal) < 0:  # pyroomacoustics takes the normal from the order
                wall = pra.wall_factory(corners[:, ::-1].copy(), [s.absorption], [s.scattering], s.label)
            assert np.allclose(wall.normal, s.normal, atol=1e-6), (s.label, wall.normal, s.normal)
            walls.append(wall)
        room = pra.Room(walls, fs=FS, max_order=spec["max_order"], air_absorption=False,
                        ray_tracing=rt)
    if rt:
        room.set_ray_tracing(receiver_radius=0.5, energy_thres=1e-7, time_thres=LENGTH_S + 0.05)
    room.add_source(spec["source"])
    room.add_microphone_array((spec["array_centre"] + mics).T)
    return room


def render(spec: dict, mics: np.ndarray, noise: np.random.Generator | None) -> np.ndarray:
    """Responses (n_mics, samples), sample 0 = emission, with noise at the drawn SNR."""
    room = build_pra_room(spec, mics)
    room.compute_rir()
    shift = pra.constants.get("frac_delay_length") // 2
    n = int(round(LENGTH_S * FS))
    out = np.zeros((len(mics), n))
    for m in range(len(mics)):
        h = np.asarray(room.rir[m][0], dtype=float)[shift:shift + n]
        out[m, : len(h)] = h
    if noise is not None:
        power = float(np.mean(out ** 2))
        sigma = math.sqrt(power / 10 ** (spec["snr_db"] / 10.0))
        out += sigma * noise.standard_normal(out.shape)
    return out


# ---------------------------------------------------------------- files


def wav_float32(channels: np.ndarray, fs: int) -> bytes:
    """IEEE-float 32-bit WAV, interleaved, channel k = row k."""
    n_ch, n = channels.shape
    data = np.ascontiguousarray(channels.T, dtype="<f4").tobytes()
    fmt = struct.pack("<HHIIHHH", 3, n_ch, fs, fs * n_ch * 4, n_ch * 4, 32, 0)
    fact = struct.pack("<I", n)
    body = (b"WAVE" + b"fmt " + struct.pack("<I", len(fmt)) + fmt
            + b"fact" + struct.pack("<I", 4) + fact + b"data" + struct.pack("<I", len(data)) + data)
    return b"RIFF" + struct.pack("<I", len(body)) + body


def truth_of(spec: dict, origin: np.ndarray | None = None) -> dict:
    """Truth in the frame whose origin is `origin` (default: the array centre)."""
    origin = spec["array_centre"] if origin is None else origin
    truth: dict = {
        "boxes": [
            {"min_m": rounded(b["min_m"] - origin), "max_m": rounded(b["max_m"] - origin),
             "label": b["label"], "material": None}
            for b in spec["boxes"]
        ],
        "array_centre_m": [0.0, 0.0, 0.0],
        "source_m": rounded(spec["source"] - origin),
    }
    if spec["kind"] == "box":
        truth = {"room": {"min_m": rounded(-origin), "max_m": rounded(spec["dims"] - origin)}, **truth}
    else:
        surfaces = spec["surfaces"]
        planes = []
        for k, s in enumerate(surfaces):
            p = s.truth(origin)
            p["first_order"] = first_order_point(k, surfaces, spec["source"], spec["array_centre"]) is not None
            planes.append(p)
        truth["planes"] = planes
    return truth


def manifest_of(spec: dict, array: str, c: float) -> dict:
    origin = spec["array_centre"]
    mics = array_mics(array)
    audio: dict = {
        "array": {"preset": "dual-circle-48"} if array == "planar" else {"positions_m": [rounded(m) for m in mics]},
        "source_position_m": rounded(spec["source"] - origin),
        "speed_of_sound_mps": c,
        "time_zero": "emission",
    }
    if array == "planar":
        audio["array_height_m"] = round(float(origin[2]), 6)
    return {"kind": "room", "name": f"pyroomacoustics {spec['family']} seed {spec['seed']}, {array} array",
            "audio": audio}


def spread_mics(spec: dict, seed: int) -> np.ndarray:
    """Six stands of two capsules (module docs), absolute positions, channel order: stand k's
    capsules are channels 2k and 2k + 1."""
    rng = rng_for("spread", spec["family"], seed)
    surfaces = spec["surfaces"]
    if spec["kind"] == "box":
        lo, hi = np.zeros(3), np.asarray(spec["dims"], dtype=float)
        inside = lambda p: True  # noqa: E731
    else:
        corners = spec["corners"]
        lo = np.array([corners[:, 0].min(), corners[:, 1].min(), 0.0])
        hi = np.array([corners[:, 0].max(), corners[:, 1].max(), spec["height"]])
        inside = lambda p: inside_polygon_2d(p[:2], corners)  # noqa: E731
    boxes = [(np.asarray(b["min_m"]), np.asarray(b["max_m"])) for b in spec["boxes"]]
    for _ in range(1000):
        stands = []
        for _ in range(20_000):
            p = rng.uniform(lo + CLEARANCE_M, hi - CLEARANCE_M)
            p[2] = rng.uniform(0.8, min(1.8, hi[2] - CLEARANCE_M))
            if not inside(p) or min(f.distance(p) for f in surfaces) < CLEARANCE_M:
                continue
            if any(np.all(p > blo - CLEARANCE_M) and np.all(p < bhi + CLEARANCE_M) for blo, bhi in boxes):
                continue
            if np.linalg.norm(p - spec["source"]) < 0.7 or any(np.linalg.norm(p - q) < 0.7 for q in stands):
                continue
            if not visible(p, spec["source"], surfaces):
                continue
            stands.append(p)
            if len(stands) == SPREAD_STATIONS:
                break
        if len(stands) == SPREAD_STATIONS:
            mics = []
            for p in stands:
                a = rng.uniform(0.0, 2.0 * math.pi)
                d = 0.5 * SPREAD_PAIR_M * np.array([math.cos(a), math.sin(a), 0.0])
                mics += [p - d, p + d]
            return np.array(mics)
    raise RuntimeError("no placement of the stands found")


def write_room(out: Path, family: str, array: str, seed: int, noisy: bool = True) -> Path:
    spec = draw_room(family, seed)
    spread = array == "spread"
    mics = spread_mics(spec, seed) - spec["array_centre"] if spread else array_mics(array)
    noise = rng_for("noise", family, array, seed) if noisy else None
    rir = render(spec, mics, noise)
    folder = out / f"{family}-{array}-s{seed}"
    folder.mkdir(parents=True, exist_ok=True)
    c = float(pra.constants.get("c"))
    (folder / "rir.wav").write_bytes(wav_float32(rir, FS))
    if spread:
        absolute = mics + spec["array_centre"]
        manifest = {
            "kind": "room", "name": f"pyroomacoustics {spec['family']} seed {spec['seed']}, spread microphones",
            "audio": {"array": {"positions_m": [rounded(m) for m in absolute], "frame": "room"},
                      "source_position_m": rounded(spec["source"]), "speed_of_sound_mps": c,
                      "time_zero": "emission"},
        }
        truth = truth_of(spec, origin=np.zeros(3))
        truth["array_centre_m"] = rounded(absolute.mean(axis=0))
    else:
        manifest, truth = manifest_of(spec, array, c), truth_of(spec)
    (folder / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")
    (folder / "truth.json").write_text(json.dumps(truth, indent=2) + "\n")
    info = {
        "generator": f"pyroomacoustics {pra.__version__}",
        "family": family, "array": array, "seed": seed,
        "sample_rate_hz": FS, "length_s": LENGTH_S, "speed_of_sound_mps": c,
        "max_order": spec["max_order"], "ray_tracing": spec["ray_tracing"],
        "snr_db": round(spec["snr_db"], 3) if noisy else None,
        "cut_samples": pra.constants.get("frac_delay_length") // 2,
        "surfaces": [{"label": s.label, "side": SIDE_OF_WALL.get(s.label), "absorption": round(s.absorption, 4),
                      "scattering": round(s.scattering, 4)} for s in spec["surfaces"]],
        "array_centre_in_simulator_m": rounded(spec["array_centre"]),
    }
    if "slant_deg" in spec:
        info["slant_deg"] = round(spec["slant_deg"], 3)
    (folder / "pra.json").write_text(json.dumps(info, indent=2) + "\n")
    return folder


# ---------------------------------------------------------------- self-check


def read_wav_float32(path: Path) -> tuple[np.ndarray, int]:
    b = path.read_bytes()
    assert b[:4] == b"RIFF" and b[8:12] == b"WAVE"
    pos, fs, n_ch, data = 12, None, None, None
    while pos + 8 <= len(b):
        cid, size = b[pos:pos + 4], struct.unpack("<I", b[pos + 4:pos + 8])[0]
        body = b[pos + 8:pos + 8 + size]
        if cid == b"fmt ":
            tag, n_ch, fs = struct.unpack("<HHI", body[:8])
            assert tag == 3
        elif cid == b"data":
            data = np.frombuffer(body, dtype="<f4")
        pos += 8 + size + (size & 1)
    return data.reshape(-1, n_ch).T.astype(float), fs


def peak_near(h: np.ndarray, at: float, search: float = 1.5) -> tuple[float, float]:
    """Arrival time (samples) and amplitude of a band-limited impulse near `at`: the delay
    within ±search samples that maximises the match with a Hann-windowed sinc of 81 taps, and
    the least-squares amplitude of that kernel there."""
    n = np.arange(int(at) - 60, int(at) + 61)
    seg = h[n]

    def kernel(t):
        x = n - t
        return np.sinc(x) * np.where(np.abs(x) < 40.5, 0.5 + 0.5 * np.cos(np.pi * x / 40.5), 0.0)

    grid = np.arange(at - search, at + search, 0.002)
    scores = [abs(seg @ kernel(t)) / math.sqrt(kernel(t) @ kernel(t)) for t in grid]
    t = float(grid[int(np.argmax(scores))])
    g = kernel(t)
    return t, float(seg @ g / (g @ g))


def selfcheck(out: Path, family: str = "shoebox", seed: int = 1) -> bool:
    """Renders one room without noise, then, from truth.json and the WAV alone: the direct
    sound and every first-order echo at every microphone land at |image - mic| / c (within
    0.1 sample) with level sqrt(1 - absorption) / distance relative to the direct 1 / distance
    (median error within 2 %: a wall given another wall's material would be off by tens of
    per cent), wherever no other image arrival (orders 0-6) is within 12 samples."""
    folder = write_room(out, family, "planar", seed, noisy=False)
    truth = json.loads((folder / "truth.json").read_text())
    info = json.loads((folder / "pra.json").read_text())
    manifest = json.loads((folder / "manifest.json").read_text())
    rir, fs = read_wav_float32(folder / "rir.wav")
    c = manifest["audio"]["speed_of_sound_mps"]
    lo, hi = np.array(truth["room"]["min_m"]), np.array(truth["room"]["max_m"])
    src = np.array(truth["source_m"])
    mics = dual_circle_48() + np.array(truth["array_centre_m"])
    absorb = {s["side"]: s["absorption"] for s in info["surfaces"]}
    # All image sources up to order 3 from the truth box (their arrival times, to find
    # isolated arrivals), and the six first-order ones with their wall.
    images = []
    for nx in range(-3, 4):
        for ny in range(-3, 4):
            for nz in range(-3, 4):
                pos = []
                for a, n in zip(range(3), (nx, ny, nz)):
                    size = hi[a] - lo[a]
                    # mirror images along one axis: lattice position 2 n L ± (s - lo)
                    pos.append([lo[a] + 2 * n * size + (src[a] - lo[a]), lo[a] + 2 * n * size - (src[a] - lo[a])])
                for ix in range(2):
                    for iy in range(2):
                        for iz in range(2):
                            orders = [abs(2 * n - i) for n, i in zip((nx, ny, nz), (ix, iy, iz))]
                            if sum(orders) <= 6:
                                images.append(np.array([pos[0][ix], pos[1][iy], pos[2][iz]]))
    first = {}
    for a, axis in enumerate("xyz"):
        for sign, wall in (("-", lo[a]), ("+", hi[a])):
            p = src.copy()
            p[a] = 2 * wall - src[a]
            first[f"{sign}{axis}"] = p
    worst_t, level_errors, checked, skipped = 0.0, [], 0, 0
    for m, mic in enumerate(mics):
        h = rir[m]
        times = np.array([np.linalg.norm(i - mic) / c * fs for i in images])
        d0 = np.linalg.norm(src - mic)
        t0, a0 = peak_near(h, d0 / c * fs)
        worst_t = max(worst_t, abs(t0 - d0 / c * fs))
        for side, img in first.items():
            d = np.linalg.norm(img - mic)
            t = d / c * fs
            if np.sum(np.abs(times - t) < 12) > 1:
                skipped += 1
                continue
            tm, am = peak_near(h, t)
            expected = math.sqrt(1 - absorb[side]) * d0 / d
            worst_t = max(worst_t, abs(tm - t))
            level_errors.append(abs(am / a0 / expected - 1))
            checked += 1
            if m == 0:
                print(f"  mic 0 {side}: image {d:.4f} m -> {t:.2f} samples, WAV peak at {tm:.2f}; "
                      f"level {am / a0:.4f} of the direct, expected {expected:.4f}")
    median_a = float(np.median(level_errors))
    ok = worst_t < 0.1 and median_a < 0.02 and checked >= 2 * len(mics)
    print(f"selfcheck {folder.name}: {checked} first-order echoes checked over {len(mics)} mics "
          f"({skipped} skipped: another arrival within 12 samples); worst time error {worst_t:.4f} "
          f"samples; level error median {100 * median_a:.2f} %, worst {100 * max(level_errors):.2f} % "
          f"(the worst where later arrivals' sinc tails overlap): {'PASS' if ok else 'FAIL'}")
    return ok


# ---------------------------------------------------------------- CLI


def parse_seeds(text: str) -> list[int]:
    seeds = []
    for part in text.split(","):
        if "-" in part:
            a, b = part.split("-")
            seeds += list(range(int(a), int(b) + 1))
        else:
            seeds.append(int(part))
    return seeds


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--family", choices=FAMILIES, default="shoebox")
    ap.add_argument("--array", choices=ARRAYS, default="planar")
    ap.add_argument("--seeds", default="1", help="e.g. 1-12 or 1,4,9")
    ap.add_argument("--out", type=Path, default=Path("/tmp/rooms-pra"))
    ap.add_argument("--selfcheck", action="store_true",
                    help="render one noise-free shoebox room and check its echo times against truth")
    args = ap.parse_args(argv)
    if args.selfcheck:
        return 0 if selfcheck(args.out, seed=parse_seeds(args.seeds)[0]) else 1
    for seed in parse_seeds(args.seeds):
        print(write_room(args.out, args.family, args.array, seed))
    return 0


if __name__ == "__main__":
    sys.exit(main())
