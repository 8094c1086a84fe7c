#!/usr/bin/env python3
"""A second, independent imaging-sonar renderer: seeded scenes ray cast with trimesh.

Written from the physics of a forward-looking imaging sonar (ARIS / DIDSON "acoustic camera",
Ji et al., papers/acoustic-camera-3d-measurement.txt §II), not from the service's simulator,
so that the service can be checked on frames it was not tuned on (issue 23, point 1).

Imaging model
-------------
Sonar frame (SPEC §1): +y boresight, +x right, +z up; a direction of azimuth θ and elevation φ
is d = (cos φ sin θ, cos φ cos θ, sin φ). For one view:

* Rays are cast from the sonar origin on a grid that is fine in azimuth (``AZ_PER_BEAM`` per
  beam spacing, over the fan plus a margin for the side lobes) and covers the whole elevation
  aperture [−φ_fov/2, +φ_fov/2] (stratified, seeded jitter). Each ray stops at its first
  surface (objects and seabed), so what lies behind an object gets no echo: the acoustic shadow.
* A hit at range r, incidence α and elevation φ returns the intensity
  ``ρ · (cos α + k_s cos^m α) · b_el(φ) · r^-2 · 10^(-2 a r / 10)`` (Lambert backscatter —
  ray density supplies the foreshortening —, a specular term, the vertical beam pattern,
  spreading for an extended target and two-way absorption), as a phasor whose phase is the
  two-way path (4π r / λ) plus the surface's random roughness phase.
* Phasors are summed per (azimuth sample, range bin): every hit at the same range and azimuth
  lands in one cell whatever its elevation — the elevation ambiguity of paper Fig. 4 —, then
  smeared in range by the pulse envelope (Gaussian), and beamformed: beam j is the coherent sum
  over azimuth samples weighted by the horizontal beam pattern (a Gaussian main lobe of the
  model's beam width plus side lobes at ``sidelobe_db`` with random phase that fall off slowly
  across the fan: the side-lobe smear of bright returns along a range row).
* The intensity |·|² is therefore Rayleigh-speckled (fully developed where many scatterers
  share a cell); receiver noise is an additive complex Gaussian (Rayleigh amplitude) floor.
* Gain and time-varied gain (``tvg_db_per_decade`` · log10 r + a partial absorption
  compensation) scale the intensity, then the display maps it to [0, 1]: linear (clipped) or
  log (``dynamic_range_db`` below full scale), quantised to 8 or 16 bit.

Geometry (SPEC §3): ``rows`` range bins, row 0 nearest, row i covers
[r_min + iΔ, r_min + (i+1)Δ); ``beams`` columns, column 0 the most negative azimuth, uniform beam
centres −fov/2 + j·fov/(N−1).

Output per scene folder: ``frame_{k}.png``, ``manifest.json`` (a sonar job manifest with
world_from_sensor poses and the truth), ``truth.json`` (the service's truth format: points_m =
every object vertex, edges = the objects' sharp mesh edges, objects, per-view projections with
``in_fan`` and ``visible``), and ``scene.json`` (what was drawn, and per view which truth points
are *seen as corners*, see :func:`corner_flags`).

Usage::

    python3 tests/tools/sonar_trimesh.py --seed 1 --count 30 --out /tmp/sonar2-scenes
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys

import numpy as np
import trimesh
from PIL import Image

SOUND_SPEED_M_S = 1480.0
AZ_PER_BEAM = 4
ELEVATION_RAYS = 320
LINE_OF_SIGHT_TOLERANCE_M = 2e-3

# Public facts (approximate) of the ARIS Explorer models: frequency, beams, fan width, beam
# width; elevation aperture 14° for both. ARIS 3000: 128 beams at 3.0 MHz (0.25° beams, fan
# given as 28–32°), 64 beams at 1.8 MHz; ARIS 1800: 96 beams at 1.8 MHz (0.3°), 48 beams at
# 1.1 MHz (0.6°), 28° × 14°.
ARIS_MODES = {
    "ARIS3000-3.0MHz": {"freq_hz": 3.0e6, "beams": 128, "fov_deg": 30.0, "beam_width_deg": 0.25},
    "ARIS3000-1.8MHz": {"freq_hz": 1.8e6, "beams": 64, "fov_deg": 30.0, "beam_width_deg": 0.5},
    "ARIS1800-1.8MHz": {"freq_hz": 1.8e6, "beams": 96, "fov_deg": 28.0, "beam_width_deg": 0.3},
    "ARIS1800-1.1MHz": {"freq_hz": 1.1e6, "beams": 48, "fov_deg": 28.0, "beam_width_deg": 0.6},
}
ELEVATION_FOV_DEG = 14.0

# ---------------------------------------------------------------------------------------------
# Rotations (SPEC §1: R = Rz(yaw) · Rx(pitch) · Ry(roll), world_from_sensor)


def rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rotation_from_ypr_deg(yaw, pitch, roll):
    return rz(math.radians(yaw)) @ rx(math.radians(pitch)) @ ry(math.radians(roll))


def quaternion_wxyz(r):
    """Unit quaternion of rotation matrix r (Shepperd's method), w ≥ 0."""
    t = np.trace(r)
    if t > 0:
        s = math.sqrt(t + 1.0) * 2
        q = [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(r)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = math.sqrt(1.0 + r[i, i] - r[j, j] - r[k, k]) * 2
        q = [0.0, 0.0, 0.0, 0.0]
        q[0] = (r[k, j] - r[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (r[j, i] + r[i, j]) / s
        q[1 + k] = (r[k, i] + r[i, k]) / s
    q = np.array(q)
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def rotation_from_quaternion(q):
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def rotation_between(a, b):
    """Smallest rotation taking unit vector a to unit vector b."""
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    v, c = np.cross(a, b), float(np.dot(a, b))
    if np.linalg.norm(v) < 1e-12:
        return np.eye(3)
    k = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + k + k @ k * (1.0 / (1.0 + c))


# ---------------------------------------------------------------------------------------------
# Solids: local frame, base centred on the origin, z up


def solid_mesh(kind, size):
    if kind == "prism":  # equilateral triangle of side s, height h
        s, h = size["side_m"], size["height_m"]
        rad = s / math.sqrt(3.0)
        ring = [(rad * math.cos(a), rad * math.sin(a)) for a in (0.0, 2 * math.pi / 3, 4 * math.pi / 3)]
        v = [(x, y, 0.0) for x, y in ring] + [(x, y, h) for x, y in ring]
        f = [(0, 2, 1), (3, 4, 5)]
        for i in range(3):
            j = (i + 1) % 3
            f += [(i, j, 3 + j), (i, 3 + j, 3 + i)]
    elif kind == "box":
        w, d, h = size["width_m"], size["depth_m"], size["height_m"]
        v = [(sx * w / 2, sy * d / 2, z) for z in (0.0, h) for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
        f = [(0, 2, 1), (0, 3, 2), (4, 5, 6), (4, 6, 7)]
        for i in range(4):
            j = (i + 1) % 4
            f += [(i, j, 4 + j), (i, 4 + j, 4 + i)]
    elif kind == "cylinder":
        r, h, n = size["radius_m"], size["height_m"], size["sections"]
        ring = [(r * math.cos(2 * math.pi * i / n), r * math.sin(2 * math.pi * i / n)) for i in range(n)]
        v = [(x, y, 0.0) for x, y in ring] + [(x, y, h) for x, y in ring]
        f = []
        for i in range(1, n - 1):
            f += [(0, i + 1, i), (n, n + i, n + i + 1)]
        for i in range(n):
            j = (i + 1) % n
            f += [(i, j, n + j), (i, n + j, n + i)]
    elif kind == "pyramid":  # square base of side s, apex at height h
        s, h = size["side_m"], size["height_m"]
        v = [(sx * s / 2, sy * s / 2, 0.0) for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))] + [(0.0, 0.0, h)]
        f = [(0, 2, 1), (0, 3, 2)] + [(i, (i + 1) % 4, 4) for i in range(4)]
    else:
        raise ValueError(kind)
    mesh = trimesh.Trimesh(np.array(v, float), np.array(f), process=False)
    mesh.fix_normals()
    return mesh


def sharp_edges(mesh):
    """Mesh edges between faces that are not coplanar (the object's edges, not diagonals)."""
    keep = mesh.face_adjacency_angles > 1e-3
    return sorted({tuple(sorted(map(int, e))) for e in mesh.face_adjacency_edges[keep]})


# ---------------------------------------------------------------------------------------------
# Scene drawing


def draw_scene(seed):
    rng = np.random.default_rng(seed)
    mode_name = str(rng.choice(sorted(ARIS_MODES)))
    mode = ARIS_MODES[mode_name]
    n_objects = int(rng.integers(1, 4))
    seabed_kind = str(rng.choice(["flat", "tilted", "absent"], p=[0.45, 0.35, 0.2]))
    seabed_normal = np.array([0.0, 0.0, 1.0])
    if seabed_kind == "tilted":
        tilt = math.radians(rng.uniform(4.0, 15.0))
        heading = rng.uniform(0, 2 * math.pi)
        seabed_normal = np.array([math.sin(tilt) * math.cos(heading), math.sin(tilt) * math.sin(heading), math.cos(tilt)])
    base_range = float(rng.uniform(0.8, 5.0))
    scale = 1.0 if base_range < 2.5 else base_range / 2.5  # bigger objects far away
    objects, footprints = [], []
    cluster = 0.12 + 0.12 * n_objects * scale
    for _ in range(n_objects):
        kind = str(rng.choice(["prism", "box", "cylinder", "pyramid"]))
        u = lambda lo, hi: float(rng.uniform(lo, hi)) * scale  # noqa: E731
        if kind == "prism":
            size = {"side_m": u(0.08, 0.2), "height_m": u(0.08, 0.25)}
            radius = size["side_m"] / math.sqrt(3)
        elif kind == "box":
            size = {"width_m": u(0.06, 0.2), "depth_m": u(0.06, 0.2), "height_m": u(0.05, 0.2)}
            radius = math.hypot(size["width_m"], size["depth_m"]) / 2
        elif kind == "cylinder":
            size = {"radius_m": u(0.03, 0.09), "height_m": u(0.06, 0.25), "sections": int(rng.choice([12, 16]))}
            radius = size["radius_m"]
        else:
            size = {"side_m": u(0.08, 0.2), "height_m": u(0.08, 0.22)}
            radius = size["side_m"] / math.sqrt(2)
        for _attempt in range(50):
            xy = rng.uniform(-cluster, cluster, 2) if objects or n_objects > 1 else np.zeros(2)
            if all(np.linalg.norm(xy - c) > radius + r + 0.02 for c, r in footprints):
                break
        footprints.append((xy, radius))
        objects.append(
            {
                "type": kind,
                "size": size,
                "xy_m": [float(xy[0]), float(xy[1])],
                "yaw_deg": float(rng.uniform(0, 360)),
                "reflectivity": float(rng.uniform(0.6, 1.0)),
                "roughness_phase": True,
            }
        )
    n_views = int(rng.integers(2, 6))
    centre_height = float(np.mean([o["size"].get("height_m", 0.1) for o in objects])) / 2
    views = []
    while len(views) < n_views:
        v = {
            "azimuth_deg": float(rng.uniform(0, 360)),
            "pitch_deg": float(rng.uniform(-70, -10)),
            "roll_deg": float(rng.uniform(-90, 90)),
            "range_m": float(np.clip(base_range * rng.uniform(0.85, 1.15), 0.8, 5.0)),
            "aim_jitter_m": [float(a) for a in rng.normal(0, 0.02 * scale, 3)],
        }
        # On a tilted seabed a shallow view up the slope would put the sonar under it: redraw.
        r = rotation_from_ypr_deg(v["azimuth_deg"], v["pitch_deg"], v["roll_deg"])
        position = -v["range_m"] * (r @ np.array([0.0, 1.0, 0.0]))
        if float(position @ seabed_normal) > 0.1 + 0.1 * v["range_m"]:
            views.append(v)
    rmin_all = min(v["range_m"] for v in views)
    rmax_all = max(v["range_m"] for v in views)
    extent = cluster + 0.3 * scale
    range_min = max(0.3, rmin_all - extent - float(rng.uniform(0.1, 0.4)))
    range_max = rmax_all + extent + float(rng.uniform(0.1, 0.6))
    return {
        "seed": seed,
        "sensor_model": mode_name,
        "sensor": {
            "frequency_hz": mode["freq_hz"],
            "beams": mode["beams"],
            "azimuth_fov_deg": mode["fov_deg"],
            "beam_width_deg": mode["beam_width_deg"],
            "elevation_fov_deg": ELEVATION_FOV_DEG,
            "range_min_m": round(range_min, 4),
            "range_max_m": round(range_max, 4),
            "rows": int(rng.choice([512, 800, 1200])),
            "bit_depth": int(rng.choice([8, 16])),
        },
        "seabed": {
            "kind": seabed_kind,
            "normal": [float(a) for a in seabed_normal],
            # Sand and mud backscatter less than hard objects, a rough or shelly bed nearly as much.
            "reflectivity": float(10 ** (rng.uniform(-16.0, -2.0) / 10)),
        },
        "objects": objects,
        "target_centre_height_m": centre_height,
        "views": views,
        "imaging": {
            "absorption_db_per_m": float(rng.uniform(0.5, 1.5)) * mode["freq_hz"] / 1e6,
            "specular_weight": float(rng.uniform(0.0, 0.6)),
            "specular_exponent": float(rng.uniform(10, 60)),
            "elevation_edge_db": float(rng.uniform(-6, -1)),
            "sidelobe_db": float(rng.uniform(-35, -18)),
            "pulse_sigma_m": float(rng.uniform(0.002, 0.006)),
            "noise_db": float(rng.uniform(-30, -12)),
            "gain_db": float(rng.uniform(-6, 6)),
            "tvg_db_per_decade": float(rng.choice([0.0, 10.0, 20.0, 30.0, 40.0])),
            "display": str(rng.choice(["linear", "log"])),
            "dynamic_range_db": float(rng.uniform(25, 50)),
            "pose_format": str(rng.choice(["ypr_deg", "quaternion_wxyz"])),
        },
    }


# ---------------------------------------------------------------------------------------------
# Building the world


def build_world(scene):
    n = np.array(scene["seabed"]["normal"])
    tilt = rotation_between(np.array([0.0, 0.0, 1.0]), n)
    meshes, labels = [], []
    truth_points, truth_edges, truth_objects = [], [], []
    for i, o in enumerate(scene["objects"]):
        m = solid_mesh(o["type"], o["size"])
        xy = np.array(o["xy_m"])
        # The seabed passes through the origin with normal n; an object stands on it, tilted with it.
        z0 = -(n[0] * xy[0] + n[1] * xy[1]) / n[2]
        r = tilt @ rz(math.radians(o["yaw_deg"]))
        v = m.vertices @ r.T + np.array([xy[0], xy[1], z0])
        m = trimesh.Trimesh(v, m.faces, process=False)
        base = len(truth_points)
        truth_points += [list(map(float, p)) for p in v]
        truth_edges += [[base + a, base + b] for a, b in sharp_edges(m)]
        truth_objects.append({"object": i, "type": o["type"], "points": list(range(base, len(truth_points)))})
        meshes.append(m)
        labels.append(i)
    if scene["seabed"]["kind"] != "absent":
        half = 12.0
        u = np.cross(n, [1.0, 0.0, 0.0])
        u /= np.linalg.norm(u)
        w = np.cross(n, u)
        corners = [s * half * u + t * half * w for s, t in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
        meshes.append(trimesh.Trimesh(np.array(corners), np.array([[0, 1, 2], [0, 2, 3]]), process=False))
        labels.append(-1)
    face_owner = np.concatenate([np.full(len(m.faces), lab) for m, lab in zip(meshes, labels)])
    world = trimesh.util.concatenate(meshes)
    truth = {"points_m": truth_points, "edges": truth_edges, "objects": truth_objects}
    return world, face_owner, truth


def view_poses(scene):
    """world_from_sensor (R, t) per view: the sonar `range_m` back from the target along its
    boresight, which points at the object cluster's centre (plus a small aim jitter)."""
    n = np.array(scene["seabed"]["normal"])
    target = n * scene["target_centre_height_m"]
    poses = []
    for v in scene["views"]:
        r = rotation_from_ypr_deg(v["azimuth_deg"], v["pitch_deg"], v["roll_deg"])
        boresight = r @ np.array([0.0, 1.0, 0.0])
        aim = target + np.array(v["aim_jitter_m"])
        poses.append((r, aim - v["range_m"] * boresight))
    return poses


# ---------------------------------------------------------------------------------------------
# Rendering one view


def beam_azimuths_rad(sensor):
    n, fov = sensor["beams"], math.radians(sensor["azimuth_fov_deg"])
    return -fov / 2 + np.arange(n) * fov / (n - 1)


def render_view(scene, world, face_owner, pose, rng):
    s, im = scene["sensor"], scene["imaging"]
    rows, beams = s["rows"], s["beams"]
    r_min, r_max = s["range_min_m"], s["range_max_m"]
    dr = (r_max - r_min) / rows
    az_beams = beam_azimuths_rad(s)
    spacing = az_beams[1] - az_beams[0]
    bw = math.radians(s["beam_width_deg"])
    margin = 6 * spacing
    n_az = int(math.ceil((az_beams[-1] - az_beams[0] + 2 * margin) / (spacing / AZ_PER_BEAM)))
    az = az_beams[0] - margin + (np.arange(n_az) + rng.uniform(0.2, 0.8, n_az)) * (spacing / AZ_PER_BEAM)
    half_el = math.radians(s["elevation_fov_deg"]) / 2
    el_edges = np.linspace(-half_el, half_el, ELEVATION_RAYS + 1)
    el = el_edges[:-1][None, :] + rng.uniform(0, 1, (n_az, ELEVATION_RAYS)) * np.diff(el_edges)[None, :]
    az_grid = np.repeat(az[:, None], ELEVATION_RAYS, axis=1)
    d_sensor = np.stack([np.cos(el) * np.sin(az_grid), np.cos(el) * np.cos(az_grid), np.sin(el)], -1).reshape(-1, 3)
    r_wfs, t_wfs = pose
    d_world = d_sensor @ r_wfs.T
    origins = np.repeat(t_wfs[None, :], len(d_world), axis=0)
    locs, ray_idx, tri_idx = world.ray.intersects_location(origins, d_world, multiple_hits=False)
    rng_hit = np.linalg.norm(locs - t_wfs, axis=1)
    normals = world.face_normals[tri_idx]
    cos_inc = np.abs(np.einsum("ij,ij->i", normals, d_world[ray_idx]))
    owner = face_owner[tri_idx]
    refl = np.where(owner < 0, scene["seabed"]["reflectivity"], 0.0)
    for i, o in enumerate(scene["objects"]):
        refl = np.where(owner == i, o["reflectivity"], refl)
    el_hit = el.reshape(-1)[ray_idx]
    edge_pow = 10 ** (im["elevation_edge_db"] / 10)
    b_el = np.exp(np.log(edge_pow) * (el_hit / half_el) ** 2)
    intensity = (
        refl
        * (cos_inc + im["specular_weight"] * cos_inc ** im["specular_exponent"])
        * b_el
        * rng_hit ** -2.0
        * 10 ** (-2 * im["absorption_db_per_m"] * rng_hit / 10)
    )
    az_idx = ray_idx // ELEVATION_RAYS
    row_f = (rng_hit - r_min) / dr
    ok = (row_f >= 0) & (row_f < rows)
    wavelength = SOUND_SPEED_M_S / s["frequency_hz"]
    phase = 4 * math.pi * rng_hit / wavelength + rng.uniform(0, 2 * math.pi, len(rng_hit))
    amp = np.sqrt(intensity) * np.exp(1j * phase)
    cell = az_idx[ok] * rows + row_f[ok].astype(int)
    field = np.zeros(n_az * rows, complex)
    np.add.at(field, cell, amp[ok])
    power = np.zeros(n_az * rows)
    np.add.at(power, cell, intensity[ok])
    field, power = field.reshape(n_az, rows), power.reshape(n_az, rows)
    # Object footprint (for the truth's corner flags): object hits per (range bin, azimuth
    # sample), finer than the beams so that the outline's shape is not the beams' staircase.
    obj = ok & (owner >= 0)
    footprint = np.zeros((rows, n_az), bool)
    footprint[row_f[obj].astype(int), az_idx[obj]] = True
    sample_cols = (az - az_beams[0]) / spacing
    # Pulse envelope along range.
    sig = im["pulse_sigma_m"] / dr
    k = np.arange(-int(4 * sig) - 1, int(4 * sig) + 2)
    pulse = np.exp(-0.5 * (k / sig) ** 2)
    field = np.apply_along_axis(lambda x: np.convolve(x, pulse, "same"), 1, field)
    power = np.apply_along_axis(lambda x: np.convolve(x, pulse ** 2, "same"), 1, power)
    # Horizontal beam pattern: main lobe + side lobes with random phase.
    delta = az[None, :] - az_beams[:, None]
    main = np.exp(-0.5 * (delta / (bw / 2.3548)) ** 2)
    side = 10 ** (im["sidelobe_db"] / 20) / (1 + np.abs(delta) / bw)
    side_phase = np.exp(1j * rng.uniform(0, 2 * math.pi, delta.shape))
    pattern = main + side * side_phase
    pattern /= np.sqrt((np.abs(main) ** 2).sum(axis=1, keepdims=True))
    beams_field = pattern @ field  # (beams, rows)
    expected = (np.abs(pattern) ** 2) @ power
    # Scale: the brightest object returns near full scale before gain.
    ref = np.percentile(expected[expected > 0], 99.5) if np.any(expected > 0) else 1.0
    noise = 10 ** (im["noise_db"] / 10) * ref
    beams_field = beams_field + math.sqrt(noise / 2) * (rng.normal(size=beams_field.shape) + 1j * rng.normal(size=beams_field.shape))
    inten = np.abs(beams_field) ** 2
    ranges = r_min + (np.arange(rows) + 0.5) * dr
    r_ref = max(ranges.mean(), 1e-3)
    tvg_db = im["tvg_db_per_decade"] * np.log10(ranges / r_ref) + im["absorption_db_per_m"] * (ranges - r_ref)
    gain = 10 ** ((im["gain_db"] + tvg_db) / 10) / ref
    img = (inten * gain[None, :]).T  # rows = range, cols = beams
    exp_img = (expected * gain[None, :]).T
    if im["display"] == "linear":
        disp = np.clip(img * 0.8, 0, 1)
    else:
        dbv = 10 * np.log10(np.maximum(img, 1e-12))
        disp = np.clip((dbv + im["dynamic_range_db"]) / im["dynamic_range_db"], 0, 1)
    return disp, exp_img, (footprint, sample_cols)


# ---------------------------------------------------------------------------------------------
# Truth


def project(points, pose, sensor):
    r_wfs, t_wfs = pose
    p = (np.asarray(points) - t_wfs) @ r_wfs  # R^T (p - t)
    rng_ = np.linalg.norm(p, axis=1)
    az = np.arctan2(p[:, 0], p[:, 1])
    el = np.arcsin(np.clip(p[:, 2] / np.maximum(rng_, 1e-12), -1, 1))
    s = sensor
    dr = (s["range_max_m"] - s["range_min_m"]) / s["rows"]
    azb = beam_azimuths_rad(s)
    row = (rng_ - s["range_min_m"]) / dr - 0.5
    col = (az - azb[0]) / (azb[1] - azb[0])
    in_fan = (
        (rng_ >= s["range_min_m"]) & (rng_ < s["range_max_m"]) & (az >= azb[0]) & (az <= azb[-1])
        & (np.abs(el) <= math.radians(s["elevation_fov_deg"]) / 2)
    )
    return row, col, rng_, az, el, in_fan


def line_of_sight(world, origin, points):
    points = np.asarray(points)
    to = points - origin
    dist = np.linalg.norm(to, axis=1)
    dirs = to / dist[:, None]
    locs, ray_idx, _ = world.ray.intersects_location(np.repeat(origin[None], len(points), 0), dirs, multiple_hits=False)
    seen = np.ones(len(points), bool)
    t = np.linalg.norm(locs - origin, axis=1)
    seen[ray_idx] = t >= dist[ray_idx] - LINE_OF_SIGHT_TOLERANCE_M
    return seen


def corner_flags(row, col, rng_, visible, in_fan, footprint, exp_img, sensor):
    """Whether each truth point is *seen as a corner* in this view: in the fan, in line of sight,
    its image on the outline of the objects' footprint (where any object surface returns, at
    the ray grid's sub-beam azimuth resolution) where that outline bends — the footprint fills
    3–36 % (a convex corner of up to about 130°) or 64–94 % (a concave one) of a disk around the
    image, a straight edge filling about half, a curved one (radius of curvature at least the
    disk's) at least 39 % and the inside of another face's image all of it —, and the outline
    has contrast there (the mean expected intensity outside the footprint in the disk at most
    half of that inside). Two disks are tried, of metric radius ρ = max(1.5 cm, 1.5 beam spacings
    across, 3 range bins) and 2ρ: a corner blurred by the range pulse shows only at the larger."""
    fp_fine, sample_cols = footprint
    s = sensor
    rows, beams = exp_img.shape
    dr = (s["range_max_m"] - s["range_min_m"]) / rows
    dth = math.radians(s["azimuth_fov_deg"]) / (beams - 1)
    out = []
    for i in range(len(row)):
        if not (visible[i] and in_fan[i]):
            out.append(False)
            continue
        across = rng_[i] * dth  # metres per beam at this range
        small = max(0.015, 1.5 * across, 3 * dr)
        out.append(any(bent_outline(fp_fine, sample_cols, exp_img, row[i], col[i], dr, across, rad) for rad in (small, 2 * small)))
    return out


def bent_outline(fp_fine, sample_cols, exp_img, r0, c0, dr, across, radius):
    """corner_flags' test at one disk radius."""
    rows, beams = exp_img.shape
    hr = int(math.ceil(radius / dr))
    rr = np.arange(int(math.floor(r0)) - hr, int(math.ceil(r0)) + hr + 1)
    rr = rr[(rr >= 0) & (rr < rows)]
    ss = np.nonzero(np.abs(sample_cols - c0) * across <= radius)[0]
    if len(rr) == 0 or len(ss) == 0:
        return False
    gr, gs = np.meshgrid(rr, ss, indexing="ij")
    inside = ((gr - r0) * dr) ** 2 + ((sample_cols[gs] - c0) * across) ** 2 <= radius ** 2
    if inside.sum() < 8:
        return False
    fp = fp_fine[gr[inside], gs[inside]]
    near = (np.abs(gr - r0) <= 1.5) & (np.abs(sample_cols[gs] - c0) <= 1.0)
    frac = fp.mean()
    bent = (0.03 <= frac <= 0.36) or (0.64 <= frac <= 0.94)
    beam = np.clip(np.rint(sample_cols[gs[inside]]).astype(int), 0, beams - 1)
    e = exp_img[gr[inside], beam]
    contrast = (not np.any(~fp)) or (e[~fp].mean() <= 0.5 * e[fp].mean() if np.any(fp) else False)
    return bool(fp_fine[gr[near], gs[near]].any() and bent and contrast)


# ---------------------------------------------------------------------------------------------
# Writing a scene


def close_range_gaps(footprint):
    """Fill gaps of up to two bins along range left by the discrete elevation rays."""
    fp, cols = footprint
    f = fp.copy()
    f[1:-1] |= fp[:-2] & fp[2:]
    f[1:-2] |= fp[:-3] & fp[3:]
    f[2:-1] |= fp[:-3] & fp[3:]
    return f, cols


def write_png(path, disp, bit_depth):
    if bit_depth == 16:
        Image.fromarray(np.rint(disp * 65535).astype(np.uint16)).save(path)
    else:
        Image.fromarray(np.rint(disp * 255).astype(np.uint8), mode="L").save(path)


def render_scene(scene, out_dir):
    os.makedirs(out_dir, exist_ok=True)
    world, face_owner, truth = build_world(scene)
    poses = view_poses(scene)
    s = scene["sensor"]
    rng = np.random.default_rng([scene["seed"], 7])
    views_truth, manifest_views, corners, unlit = [], [], [], []
    for k, pose in enumerate(poses):
        disp, exp_img, footprint = render_view(scene, world, face_owner, pose, rng)
        footprint = close_range_gaps(footprint)
        write_png(os.path.join(out_dir, f"frame_{k}.png"), disp, s["bit_depth"])
        row, col, rng_, az, el, in_fan = project(truth["points_m"], pose, s)
        visible = line_of_sight(world, pose[1], truth["points_m"])
        views_truth.append(
            {
                "frame": k,
                "points": [
                    {
                        "row": float(row[i]),
                        "col": float(col[i]),
                        "range_m": float(rng_[i]),
                        "azimuth_deg": math.degrees(az[i]),
                        "elevation_deg": math.degrees(el[i]),
                        "in_fan": bool(in_fan[i]),
                        "visible": bool(visible[i]),
                    }
                    for i in range(len(row))
                ],
            }
        )
        corners.append(corner_flags(row, col, rng_, visible, in_fan, footprint, exp_img, s))
        # Self-check: a vertex in sight and in the fan must have a return where truth puts it.
        fp_fine, cols = footprint
        for i in np.nonzero(visible & in_fan)[0]:
            rr = slice(max(0, int(round(row[i])) - 2), int(round(row[i])) + 3)
            if not fp_fine[rr, np.abs(cols - col[i]) <= 1.0].any():
                unlit.append((k, int(i)))
        r_wfs, t_wfs = pose
        if scene["imaging"]["pose_format"] == "ypr_deg":
            v = scene["views"][k]
            rot = {"ypr_deg": [v["azimuth_deg"], v["pitch_deg"], v["roll_deg"]]}
        else:
            rot = {"quaternion_wxyz": [float(a) for a in quaternion_wxyz(r_wfs)]}
        manifest_views.append({"frame": k, "pose": {"position_m": [float(a) for a in t_wfs], "rotation": rot}})
    truth["views"] = views_truth
    manifest = {
        "kind": "sonar",
        "name": f"sonar_trimesh seed {scene['seed']}: {len(scene['objects'])} object(s) "
        f"({', '.join(o['type'] for o in scene['objects'])}), {len(poses)} views, {scene['sensor_model']}, "
        f"seabed {scene['seabed']['kind']}, {scene['imaging']['display']} display",
        "sensor": {
            "range_min_m": s["range_min_m"],
            "range_max_m": s["range_max_m"],
            "azimuth_fov_deg": s["azimuth_fov_deg"],
            "elevation_fov_deg": s["elevation_fov_deg"],
            "beam_azimuths_deg": None,
        },
        "views": manifest_views,
        "truth": truth,
        "options": {},
    }
    scene_out = dict(scene)
    scene_out["corners"] = corners  # corners[view][point]
    scene_out["unlit"] = unlit  # (view, point) in sight and in the fan with no return there
    for name, value in (("manifest.json", manifest), ("truth.json", truth), ("scene.json", scene_out)):
        with open(os.path.join(out_dir, name), "w") as fh:
            json.dump(value, fh, indent=1)
            fh.write("\n")
    return manifest


def overlay(scene_dir, k, out_path, col_scale=None):
    """A colour picture of frame k for a person: each column widened to about as many pixels as
    the image has rows over the fan, truth points marked (green: seen as a corner, yellow: in
    the fan and in sight, red: hidden), and the row/col printed on stderr."""
    img = np.asarray(Image.open(os.path.join(scene_dir, f"frame_{k}.png"))).astype(float)
    img /= 65535.0 if img.max() > 255 else 255.0
    rows, beams = img.shape
    cs = col_scale or max(1, int(round(rows / beams)))
    rgb = np.repeat(np.repeat(img[:, :, None], 3, axis=2), cs, axis=1)
    truth = json.load(open(os.path.join(scene_dir, "truth.json")))
    corners = json.load(open(os.path.join(scene_dir, "scene.json")))["corners"][k]
    for i, p in enumerate(truth["views"][k]["points"]):
        if not p["in_fan"]:
            continue
        colour = (0.1, 1.0, 0.1) if corners[i] else ((1.0, 1.0, 0.0) if p["visible"] else (1.0, 0.1, 0.1))
        r, c = int(round(p["row"])), int(round((p["col"] + 0.5) * cs))
        for dr_, dc in [(a, 0) for a in range(-6, 7)] + [(0, a) for a in range(-6, 7)]:
            if abs(dr_) + abs(dc) >= 3 and 0 <= r + dr_ < rows and 0 <= c + dc < beams * cs:
                rgb[r + dr_, c + dc] = colour
        print(f"frame {k} point {i}: row {p['row']:.1f} col {p['col']:.2f} corner {corners[i]} visible {p['visible']}", file=sys.stderr)
    Image.fromarray(np.rint(rgb * 255).astype(np.uint8)).save(out_path)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seed", type=int, default=1, help="first scene seed")
    ap.add_argument("--count", type=int, default=1, help="how many scenes (seeds seed, seed+1, …)")
    ap.add_argument("--out", required=True, help="folder; each scene goes into OUT/seed-NNNN")
    ap.add_argument("--overlay", action="store_true", help="also write overlay_{k}.png (truth marked) per frame")
    args = ap.parse_args(argv)
    for seed in range(args.seed, args.seed + args.count):
        scene = draw_scene(seed)
        d = os.path.join(args.out, f"seed-{seed:04d}")
        m = render_scene(scene, d)
        if args.overlay:
            for k in range(len(m["views"])):
                overlay(d, k, os.path.join(d, f"overlay_{k}.png"))
        print(f"{d}: {m['name']}", file=sys.stderr)


if __name__ == "__main__":
    main()
