"""pytest: every committed Blender render follows SPEC §1 (check_render.py), the check fails
when the truth is turned by 1°, and each scene's truth is the one its scene.json gives.

    python3 -m pytest -q tests/tools/test_blender_renders.py     # needs numpy, Pillow
"""

import glob
import json
import math
import os
import sys

import numpy as np
import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import check_render  # noqa: E402
import render_family  # noqa: E402

SCENES = sorted(d for d in glob.glob(os.path.join(HERE, "..", "fixtures", "blender", "seed*"))
                if os.path.exists(os.path.join(d, "bottom.png")))


def images(d, turn_yaw_deg=0.0):
    truth = json.load(open(os.path.join(d, "truth.json")))
    cam = json.load(open(os.path.join(d, "camera_truth.json")))
    a = math.radians(turn_yaw_deg)
    rz = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
    r = rz @ np.array(cam["room_from_camera_rotation"], float)
    for name, origin in [("top", np.zeros(3)), ("bottom", np.array(cam["bottom_camera_m"]))]:
        img = check_render.load_grey(os.path.join(d, name + ".png"))
        yield name, check_render.check_image(img, origin, r.T, truth, 1.0)


def test_there_are_renders():
    assert SCENES, "no committed Blender renders under tests/fixtures/blender"


@pytest.mark.parametrize("d", SCENES, ids=os.path.basename)
def test_room_edges_fall_on_the_rendered_edges(d):
    for name, (ok, med, found) in images(d):
        assert ok, f"{name}: median offset {med:.2f} px; {found}"


@pytest.mark.parametrize("d", SCENES, ids=os.path.basename)
def test_a_truth_turned_by_one_degree_is_caught(d):
    assert not all(ok for _, (ok, _, _) in images(d, turn_yaw_deg=1.0))


@pytest.mark.parametrize("d", SCENES, ids=os.path.basename)
def test_the_scene_is_the_one_its_seed_draws(d):
    scene = json.load(open(os.path.join(d, "scene.json")))
    look = json.load(open(os.path.join(d, "look.json")))
    drawn, drawn_look = render_family.draw_scene(look["seed"], scene["vision"]["camera"]["width"])
    assert json.loads(json.dumps(drawn)) == scene
    assert json.loads(json.dumps(drawn_look)) == look
