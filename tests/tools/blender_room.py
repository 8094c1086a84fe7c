"""Render one room scene of our format with Blender Cycles: the vertical stereo pair of
equirectangular 360° images, its truth and a manifest the service accepts.

Runs inside Blender (Debian's `blender`, 3.4 here), headless:

    blender -b --factory-startup -P tests/tools/blender_room.py -- \
        --scene DIR/scene.json --look DIR/look.json --out DIR [--width 1024] [--samples 48]

`scene.json` is a room scene exactly as `avrecon synth room` reads it (SPEC §5, the format of
`src/synth/room_audio.rs` with its `vision` block): room box and per-side materials, boxes with a
material and label, the rig (`vision.camera`: top camera position, `ypr_deg` = room_from_camera
as R = Rz(yaw)·Rx(pitch)·Ry(roll), `baseline_m` along the rig's −z axis, width × height). This
script does not read our renderer's lighting or noise: how the scene looks in Blender (which
texture on which side, colours, lamps, a window, the outdoors, exposure, samples) is in
`look.json`, written with the scene by `render_family.py` from a seed.

Writes into `--out`: `top.png`, `bottom.png` (8-bit RGB PNG), `truth.json` (SPEC §5 shape: room
and boxes in the job's frame — origin at the top camera, z up, +y the scene wall axis nearest
the top camera's forward direction), `manifest.json` (a vision-only room job with that truth
inlined) and `camera_truth.json` (the true `room_from_camera` rotation in the job frame, to score
the alignment, and each camera's position).

Image conventions (SPEC §1, checked by `check_render.py` and by a calibration render):
column u has azimuth λ = 2π(u+0.5)/W − π measured from the camera's +y toward its +x, row v
has polar angle θ = π(v+0.5)/H from the camera's +z. A Cycles equirectangular camera looks
along its object's −Z with +Y up and +X to the right, and its image centre is that view
direction, its right half the object's +X side and row 0 its +Y; so the Blender camera object
is our camera rotated by Rx(+90°).
"""

import argparse
import json
import math
import os
import sys
import time

import bpy
from mathutils import Matrix, Vector

SIDES = ["-x", "+x", "-y", "+y", "-z", "+z"]


# ---------------------------------------------------------------------------------------------
# Small rotation helpers (lists, row-major), the same formulas as SPEC §1.


def rot_axis(axis, angle):
    c, s = math.cos(angle), math.sin(angle)
    if axis == "x":
        return [[1, 0, 0], [0, c, -s], [0, s, c]]
    if axis == "y":
        return [[c, 0, s], [0, 1, 0], [-s, 0, c]]
    return [[c, -s, 0], [s, c, 0], [0, 0, 1]]


def matmul(a, b):
    return [[sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3)] for i in range(3)]


def matvec(a, v):
    return [sum(a[i][k] * v[k] for k in range(3)) for i in range(3)]


def transpose(a):
    return [[a[j][i] for j in range(3)] for i in range(3)]


def rotation_from_ypr_deg(ypr):
    yaw, pitch, roll = [math.radians(x) for x in ypr]
    return matmul(matmul(rot_axis("z", yaw), rot_axis("x", pitch)), rot_axis("y", roll))


def aligned_from_scene(camera_forward):
    """Scene room frame → job frame: +y the wall axis nearest the forward direction, z kept."""
    candidates = [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0]]
    fwd = max(candidates, key=lambda c: sum(c[i] * camera_forward[i] for i in range(3)))
    z = [0, 0, 1]
    x = [fwd[1] * z[2] - fwd[2] * z[1], fwd[2] * z[0] - fwd[0] * z[2], fwd[0] * z[1] - fwd[1] * z[0]]
    return [x, fwd, z]


# ---------------------------------------------------------------------------------------------
# Geometry


def mesh_object(name, verts, faces, material):
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata([tuple(v) for v in verts], [], faces)
    mesh.update()
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    if material is not None:
        obj.data.materials.append(material)
    return obj


def side_axes(side):
    """(normal axis, in-plane axis a, in-plane axis b) of a room side."""
    axis = "xyz".index(side[1])
    others = [i for i in range(3) if i != axis]
    return axis, others[0], others[1]


def rect_on_side(room_min, room_max, side, a0, a1, b0, b1):
    """A rectangle on the plane of a room side spanning [a0,a1]×[b0,b1] of its in-plane axes."""
    axis, ia, ib = side_axes(side)
    level = room_min[axis] if side[0] == "-" else room_max[axis]
    verts = []
    for a, b in [(a0, b0), (a1, b0), (a1, b1), (a0, b1)]:
        p = [0.0, 0.0, 0.0]
        p[axis], p[ia], p[ib] = level, a, b
        verts.append(p)
    return verts


def add_room_side(room_min, room_max, side, material, window):
    """One side of the shell; with a window, the side minus the window's hole (four quads)."""
    axis, ia, ib = side_axes(side)
    a0, a1 = room_min[ia], room_max[ia]
    b0, b1 = room_min[ib], room_max[ib]
    if window is None:
        rects = [(a0, a1, b0, b1)]
    else:
        wa0, wa1, wb0, wb1 = window["a0_m"], window["a1_m"], window["b0_m"], window["b1_m"]
        rects = [
            (a0, a1, b0, wb0),
            (a0, a1, wb1, b1),
            (a0, wa0, wb0, wb1),
            (wa1, a1, wb0, wb1),
        ]
    verts, faces = [], []
    for r in rects:
        if r[1] - r[0] <= 1e-6 or r[3] - r[2] <= 1e-6:
            continue
        base = len(verts)
        verts += rect_on_side(room_min, room_max, side, *r)
        faces.append((base, base + 1, base + 2, base + 3))
    return mesh_object("side" + side, verts, faces, material)


def add_box(name, bmin, bmax, material):
    x0, y0, z0 = bmin
    x1, y1, z1 = bmax
    verts = [
        (x0, y0, z0), (x1, y0, z0), (x1, y1, z0), (x0, y1, z0),
        (x0, y0, z1), (x1, y0, z1), (x1, y1, z1), (x0, y1, z1),
    ]
    faces = [(0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7)]
    return mesh_object(name, verts, faces, material)


# ---------------------------------------------------------------------------------------------
# Materials (node trees; object coordinates = room coordinates, every object at identity)


def new_material(name):
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    nt = mat.node_tree
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    return mat, nt, out


def plane_coords(nt, axes):
    """A vector whose x, y are the room coordinates along `axes` (the surface's own axes)."""
    tc = nt.nodes.new("ShaderNodeTexCoord")
    sep = nt.nodes.new("ShaderNodeSeparateXYZ")
    comb = nt.nodes.new("ShaderNodeCombineXYZ")
    nt.links.new(tc.outputs["Object"], sep.inputs[0])
    names = ["X", "Y", "Z"]
    order = list(axes) + [i for i in range(3) if i not in axes]
    for k, src in enumerate(order):
        nt.links.new(sep.outputs[names[src]], comb.inputs[k])
    return comb.outputs[0]


def ramp(nt, fac, c0, c1, pos0=0.3, pos1=0.7):
    cr = nt.nodes.new("ShaderNodeValToRGB")
    cr.color_ramp.elements[0].position = pos0
    cr.color_ramp.elements[0].color = tuple(c0) + (1.0,)
    cr.color_ramp.elements[1].position = pos1
    cr.color_ramp.elements[1].color = tuple(c1) + (1.0,)
    nt.links.new(fac, cr.inputs[0])
    return cr.outputs[0]


def diffuse_out(nt, out, colour, roughness=0.7, specular=0.2):
    bsdf = nt.nodes.new("ShaderNodeBsdfPrincipled")
    bsdf.inputs["Roughness"].default_value = roughness
    bsdf.inputs["Specular"].default_value = specular
    if isinstance(colour, (list, tuple)):
        bsdf.inputs["Base Color"].default_value = tuple(colour) + (1.0,)
    else:
        nt.links.new(colour, bsdf.inputs["Base Color"])
    nt.links.new(bsdf.outputs[0], out.inputs[0])


def textured_material(name, look, axes):
    """Procedural textures in metres: noise (mottled paint), plaster, brick, wood, tiles."""
    mat, nt, out = new_material(name)
    kind = look["kind"]
    c0, c1 = look["colours"]
    scale = look.get("scale_m", 0.2)
    vec = plane_coords(nt, axes)
    if kind in ("noise", "plaster", "fabric"):
        noise = nt.nodes.new("ShaderNodeTexNoise")
        noise.inputs["Scale"].default_value = 1.0 / scale
        noise.inputs["Detail"].default_value = 10.0
        noise.inputs["Roughness"].default_value = 0.6
        nt.links.new(vec, noise.inputs["Vector"])
        lo, hi = (0.35, 0.65) if kind == "noise" else (0.42, 0.58)
        colour = ramp(nt, noise.outputs["Fac"], c0, c1, lo, hi)
    elif kind == "brick":
        brick = nt.nodes.new("ShaderNodeTexBrick")
        brick.inputs["Scale"].default_value = 1.0
        brick.inputs["Brick Width"].default_value = scale
        brick.inputs["Row Height"].default_value = scale * 0.35
        brick.inputs["Mortar Size"].default_value = 0.01
        brick.inputs["Color1"].default_value = tuple(c0) + (1.0,)
        brick.inputs["Color2"].default_value = tuple(c1) + (1.0,)
        brick.inputs["Mortar"].default_value = (0.75, 0.73, 0.7, 1.0)
        brick.offset_frequency = 2
        brick.squash_frequency = 2
        nt.links.new(vec, brick.inputs["Vector"])
        # Per-brick colour plus fine grain so the faces of the bricks are not flat.
        noise = nt.nodes.new("ShaderNodeTexNoise")
        noise.inputs["Scale"].default_value = 25.0
        noise.inputs["Detail"].default_value = 6.0
        nt.links.new(vec, noise.inputs["Vector"])
        mix = nt.nodes.new("ShaderNodeMixRGB")
        mix.blend_type = "MULTIPLY"
        mix.inputs["Fac"].default_value = 0.5
        nt.links.new(brick.outputs["Color"], mix.inputs[1])
        nt.links.new(noise.outputs["Color"], mix.inputs[2])
        colour = mix.outputs[0]
    elif kind == "wood":
        wave = nt.nodes.new("ShaderNodeTexWave")
        wave.wave_type = "BANDS"
        wave.bands_direction = "X"
        wave.inputs["Scale"].default_value = 1.0 / scale
        wave.inputs["Distortion"].default_value = 6.0
        wave.inputs["Detail"].default_value = 4.0
        wave.inputs["Detail Scale"].default_value = 2.0
        nt.links.new(vec, wave.inputs["Vector"])
        grain = ramp(nt, wave.outputs["Fac"], c0, c1, 0.2, 0.8)
        # Planks: a brick pattern of long thin boards modulating the grain.
        planks = nt.nodes.new("ShaderNodeTexBrick")
        planks.inputs["Scale"].default_value = 1.0
        planks.inputs["Brick Width"].default_value = 1.2
        planks.inputs["Row Height"].default_value = 0.15
        planks.inputs["Mortar Size"].default_value = 0.004
        planks.inputs["Color1"].default_value = (1.0, 1.0, 1.0, 1.0)
        planks.inputs["Color2"].default_value = (0.75, 0.75, 0.75, 1.0)
        planks.inputs["Mortar"].default_value = (0.2, 0.2, 0.2, 1.0)
        nt.links.new(vec, planks.inputs["Vector"])
        mix = nt.nodes.new("ShaderNodeMixRGB")
        mix.blend_type = "MULTIPLY"
        mix.inputs["Fac"].default_value = 1.0
        nt.links.new(grain, mix.inputs[1])
        nt.links.new(planks.outputs["Color"], mix.inputs[2])
        colour = mix.outputs[0]
    elif kind == "tiles":
        checker = nt.nodes.new("ShaderNodeTexChecker")
        checker.inputs["Scale"].default_value = 1.0 / scale
        checker.inputs["Color1"].default_value = tuple(c0) + (1.0,)
        checker.inputs["Color2"].default_value = tuple(c1) + (1.0,)
        nt.links.new(vec, checker.inputs["Vector"])
        noise = nt.nodes.new("ShaderNodeTexNoise")
        noise.inputs["Scale"].default_value = 12.0
        noise.inputs["Detail"].default_value = 8.0
        nt.links.new(vec, noise.inputs["Vector"])
        mix = nt.nodes.new("ShaderNodeMixRGB")
        mix.blend_type = "MULTIPLY"
        mix.inputs["Fac"].default_value = 0.6
        nt.links.new(checker.outputs["Color"], mix.inputs[1])
        nt.links.new(noise.outputs["Color"], mix.inputs[2])
        colour = mix.outputs[0]
    else:
        raise ValueError(f"unknown texture kind {kind!r}")
    diffuse_out(nt, out, colour, roughness=0.75 if kind != "tiles" else 0.35)
    return mat


def paint_material(name, colour):
    mat, nt, out = new_material(name)
    diffuse_out(nt, out, colour, roughness=0.8, specular=0.1)
    return mat


def glass_material(name, tint=(0.96, 0.98, 0.97)):
    """A thin pane: straight transmission plus a Fresnel-weighted sharp reflection."""
    mat, nt, out = new_material(name)
    transparent = nt.nodes.new("ShaderNodeBsdfTransparent")
    transparent.inputs[0].default_value = tuple(tint) + (1.0,)
    glossy = nt.nodes.new("ShaderNodeBsdfGlossy")
    glossy.inputs["Roughness"].default_value = 0.0
    fresnel = nt.nodes.new("ShaderNodeFresnel")
    fresnel.inputs["IOR"].default_value = 1.5
    mix = nt.nodes.new("ShaderNodeMixShader")
    nt.links.new(fresnel.outputs[0], mix.inputs[0])
    nt.links.new(transparent.outputs[0], mix.inputs[1])
    nt.links.new(glossy.outputs[0], mix.inputs[2])
    nt.links.new(mix.outputs[0], out.inputs[0])
    return mat


def mirror_material(name):
    mat, nt, out = new_material(name)
    glossy = nt.nodes.new("ShaderNodeBsdfGlossy")
    glossy.inputs["Color"].default_value = (0.92, 0.92, 0.92, 1.0)
    glossy.inputs["Roughness"].default_value = 0.0
    diffuse = nt.nodes.new("ShaderNodeBsdfDiffuse")
    diffuse.inputs["Color"].default_value = (0.5, 0.5, 0.5, 1.0)
    mix = nt.nodes.new("ShaderNodeMixShader")
    mix.inputs[0].default_value = 0.04
    nt.links.new(glossy.outputs[0], mix.inputs[1])
    nt.links.new(diffuse.outputs[0], mix.inputs[2])
    nt.links.new(mix.outputs[0], out.inputs[0])
    return mat


def emission_material(name, colour, strength):
    mat, nt, out = new_material(name)
    e = nt.nodes.new("ShaderNodeEmission")
    e.inputs[0].default_value = tuple(colour) + (1.0,)
    e.inputs[1].default_value = strength
    nt.links.new(e.outputs[0], out.inputs[0])
    return mat


def material_for(name, material, look, axes):
    """Our scene material (SPEC §5) in the look the family drew for it."""
    if material == "glass":
        return glass_material(name)
    if material == "mirror":
        return mirror_material(name)
    if material == "textured":
        return textured_material(name, look, axes)
    if material == "absorbent":
        return textured_material(name, dict(look, kind="fabric"), axes)
    # featureless: plain paint or white
    return paint_material(name, look["colours"][0])


# ---------------------------------------------------------------------------------------------
# World, outdoors, lights


def sky_world(look):
    """Sky: a horizon-to-zenith gradient (no ground in it) and, by day, a sun lamp."""
    world = bpy.data.worlds.new("sky")
    bpy.context.scene.world = world
    world.use_nodes = True
    nt = world.node_tree
    bg = nt.nodes["Background"]
    tc = nt.nodes.new("ShaderNodeTexCoord")
    sep = nt.nodes.new("ShaderNodeSeparateXYZ")
    nt.links.new(tc.outputs["Generated"], sep.inputs[0])
    sky = look["sky"]
    colour = ramp(nt, sep.outputs["Z"], sky["horizon"], sky["zenith"], 0.0, 0.6)
    nt.links.new(colour, bg.inputs["Color"])
    bg.inputs["Strength"].default_value = sky["strength"]


def add_outdoors(look, room_min, room_max):
    out = look["outdoors"]
    if out["kind"] != "scene":
        return
    z0 = room_min[2] - 0.05  # just below the floor, so the two never fight
    grass = textured_material("grass", {"kind": "noise", "colours": out["ground_colours"],
                                        "scale_m": 0.4}, (0, 1))
    r = 80.0
    mesh_object("ground", [(-r, -r, z0), (r, -r, z0), (r, r, z0), (-r, r, z0)],
                [(0, 1, 2, 3)], grass)
    for i, b in enumerate(out["boxes"]):
        m = textured_material(f"outdoor{i}", b["look"], (0, 2))
        add_box(f"outdoor{i}", b["min_m"], b["max_m"], m)


def add_lights(look):
    for i, lamp in enumerate(look["lamps"]):
        data = bpy.data.lights.new(f"lamp{i}", type="POINT")
        data.energy = lamp["power_w"]
        data.color = lamp["colour"]
        data.shadow_soft_size = lamp.get("radius_m", 0.08)
        obj = bpy.data.objects.new(f"lamp{i}", data)
        obj.location = lamp["position_m"]
        bpy.context.scene.collection.objects.link(obj)
    sun = look.get("sun")
    if sun:
        data = bpy.data.lights.new("sun", type="SUN")
        data.energy = sun["strength"]
        data.angle = math.radians(1.0)
        obj = bpy.data.objects.new("sun", data)
        # A sun lamp shines along its −Z: point −Z at the given direction of travel.
        d = Vector(sun["direction"]).normalized()
        obj.rotation_euler = d.to_track_quat("-Z", "Y").to_euler()
        bpy.context.scene.collection.objects.link(obj)


# ---------------------------------------------------------------------------------------------
# Scene assembly, cameras, render


def build(scene, look):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    room = scene["room"]
    rmin, rmax = room["min_m"], room["max_m"]
    materials = room.get("materials") or {s: "textured" for s in SIDES}
    window = look.get("window")
    for side in SIDES:
        axis, ia, ib = side_axes(side)
        mat = material_for("m" + side, materials[side], look["sides"][side], (ia, ib))
        add_room_side(rmin, rmax, side, mat,
                      window if window and window["side"] == side else None)
    for i, b in enumerate(scene.get("boxes", [])):
        bl = look["boxes"][i]
        material = b.get("material", "textured")
        # Boxes take their texture in plan (x, y); wood grain and noise are 3D enough.
        mat = material_for(f"box{i}", material, bl, (0, 1))
        add_box(f"box{i}", b["min_m"], b["max_m"], mat)
    sky_world(look)
    add_outdoors(look, rmin, rmax)
    add_lights(look)


def camera_object(position, room_from_camera):
    data = bpy.data.cameras.new("cam")
    data.type = "PANO"
    data.cycles.panorama_type = "EQUIRECTANGULAR"
    data.clip_start = 0.01
    data.clip_end = 1000.0
    obj = bpy.data.objects.new("cam", data)
    bpy.context.scene.collection.objects.link(obj)
    r = Matrix(room_from_camera) @ Matrix.Rotation(math.radians(90.0), 3, "X")
    m = r.to_4x4()
    m.translation = Vector(position)
    obj.matrix_world = m
    return obj


def configure_render(width, height, samples, exposure_ev, seed):
    s = bpy.context.scene
    s.render.engine = "CYCLES"
    s.cycles.device = "CPU"
    s.cycles.samples = samples
    s.cycles.use_adaptive_sampling = True
    s.cycles.adaptive_threshold = 0.02
    s.cycles.use_denoising = False  # Debian's 3.4 build has no OpenImageDenoise
    s.cycles.seed = seed
    # Few bounces and a clamp on indirect light keep a low sample count usable; a slightly
    # wider pixel filter (a softer lens) takes the edge off the remaining noise.
    s.cycles.max_bounces = 4
    s.cycles.diffuse_bounces = 1
    s.cycles.glossy_bounces = 3
    s.cycles.transmission_bounces = 3
    s.cycles.transparent_max_bounces = 8
    s.cycles.sample_clamp_indirect = 3.0
    s.cycles.filter_width = 2.0
    s.render.resolution_x = width
    s.render.resolution_y = height
    s.render.resolution_percentage = 100
    s.render.threads_mode = "FIXED"
    s.render.threads = 2
    s.render.use_persistent_data = True
    s.view_settings.view_transform = "Standard"
    s.view_settings.look = "None"
    s.view_settings.exposure = exposure_ev
    s.view_settings.gamma = 1.0
    s.render.image_settings.file_format = "PNG"
    s.render.image_settings.color_mode = "RGB"
    s.render.image_settings.color_depth = "8"
    s.render.image_settings.compression = 100


def render_to(cam, path, seed):
    s = bpy.context.scene
    s.camera = cam
    s.cycles.seed = seed
    s.render.filepath = path
    bpy.ops.render.render(write_still=True)


# ---------------------------------------------------------------------------------------------
# Truth


def truth_files(scene):
    cam = scene["vision"]["camera"]
    r = rotation_from_ypr_deg(cam.get("ypr_deg", [0, 0, 0]))
    forward = matvec(r, [0, 1, 0])
    aligned = aligned_from_scene(forward)
    origin = cam["position_m"]

    def to_job(p):
        return matvec(aligned, [p[i] - origin[i] for i in range(3)])

    def aabb(bmin, bmax):
        a, b = to_job(bmin), to_job(bmax)
        return [min(a[i], b[i]) for i in range(3)], [max(a[i], b[i]) for i in range(3)]

    rmin, rmax = aabb(scene["room"]["min_m"], scene["room"]["max_m"])
    boxes = []
    for b in scene.get("boxes", []):
        bmin, bmax = aabb(b["min_m"], b["max_m"])
        boxes.append({"min_m": bmin, "max_m": bmax, "label": b.get("label"),
                      "material": b.get("material", "textured")})
    truth = {
        "room": {"min_m": rmin, "max_m": rmax},
        "boxes": boxes,
        "array_centre_m": to_job(scene["array"]["centre_m"]),
        "source_m": to_job(scene["source_m"]),
    }
    bottom_scene = [origin[i] - matvec(r, [0, 0, cam["baseline_m"]])[i] for i in range(3)]
    camera_truth = {
        "room_from_camera_rotation": matmul(aligned, r),
        "job_from_scene_rotation": aligned,
        "top_camera_in_scene_m": origin,
        "bottom_camera_in_scene_m": bottom_scene,
        "bottom_camera_m": to_job(bottom_scene),
        "ypr_deg_in_scene": cam.get("ypr_deg", [0, 0, 0]),
        "baseline_m": cam["baseline_m"],
        "side_materials_in_scene": scene["room"].get("materials"),
    }
    manifest = {"kind": "room", "vision": {"baseline_m": cam["baseline_m"]}, "truth": truth}
    if scene.get("name"):
        manifest["name"] = scene["name"]
    return truth, manifest, camera_truth


def main():
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    ap = argparse.ArgumentParser(prog="blender_room.py")
    ap.add_argument("--scene", required=True)
    ap.add_argument("--look", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--width", type=int, help="image width (default: the scene's)")
    ap.add_argument("--samples", type=int, help="Cycles samples (default: the look's)")
    ap.add_argument("--truth-only", action="store_true", help="write the JSON files alone")
    args = ap.parse_args(argv)
    with open(args.scene) as f:
        scene = json.load(f)
    with open(args.look) as f:
        look = json.load(f)
    os.makedirs(args.out, exist_ok=True)
    truth, manifest, camera_truth = truth_files(scene)
    width = args.width or scene["vision"]["camera"]["width"]
    if width % 2:
        sys.exit("width must be even")
    for name, value in [("truth.json", truth), ("manifest.json", manifest),
                        ("camera_truth.json", camera_truth)]:
        with open(os.path.join(args.out, name), "w") as f:
            json.dump(value, f, indent=2)
            f.write("\n")
    if args.truth_only:
        return
    build(scene, look)
    samples = args.samples or look["samples"]
    configure_render(width, width // 2, samples, look["exposure_ev"], look["seed"])
    cam = scene["vision"]["camera"]
    r = rotation_from_ypr_deg(cam.get("ypr_deg", [0, 0, 0]))
    top = cam["position_m"]
    bottom = [top[i] - matvec(r, [0, 0, cam["baseline_m"]])[i] for i in range(3)]
    for k, (name, pos) in enumerate([("top", top), ("bottom", bottom)]):
        t0 = time.time()
        render_to(camera_object(pos, r), os.path.join(os.path.abspath(args.out), name + ".png"),
                  look["seed"] * 2 + k)
        print(f"blender_room: {name} {width}x{width // 2} {samples} spp in "
              f"{time.time() - t0:.0f} s", flush=True)


if __name__ == "__main__":
    main()
