"""Tests of offscreen rendering and ``clp render-scene`` (skipped without EGL/OSMesa)."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

from server.cli.commands import robot as robot_command
from server.robot.render import SceneRenderer
from server.robot.robot import Robot
from server.robot.scene import scene_model


@pytest.fixture(scope="module")
def renderer(scene):
    try:
        r = SceneRenderer(scene, 160, 120, shadows=False)
    except RuntimeError as exc:
        pytest.skip(f"no offscreen OpenGL: {exc}")
    yield r
    r.close()


def test_the_blink_is_visible_on_the_face_camera(renderer, scene, layout):
    robot = Robot(layout=layout, model=scene)
    open_eyes = renderer.render(robot.data, "face").astype(float)
    robot.set_eyelids(0.0)
    assert robot.eyelid_open == 0.0
    closed_eyes = renderer.render(robot.data, "face").astype(float)
    assert open_eyes.shape == (120, 160, 3)
    changed = np.abs(open_eyes - closed_eyes).max(axis=2) > 40
    # The pupils and whites vanish under the lids: a few % of the close-up changes…
    assert 0.01 < changed.mean() < 0.2
    # …around the eyes (upper middle of the image), nowhere else.
    rows, cols = np.nonzero(changed)
    assert rows.mean() < 0.6 * 120 and abs(cols.mean() - 80) < 20
    robot.set_eyelids(1.0)
    np.testing.assert_array_equal(renderer.render(robot.data, "face"), open_eyes.astype(np.uint8))


def test_unknown_camera_is_rejected(renderer, scene):
    robot = Robot(model=scene)
    with pytest.raises(ValueError, match="camera must be one of"):
        renderer.render(robot.data, "nowhere")


def test_oversized_image_is_rejected(scene):
    with pytest.raises(ValueError, match="image size must be within"):
        SceneRenderer(scene, 5000, 100)


def test_render_scene_command_writes_a_png(renderer, tmp_path, monkeypatch):
    from PIL import Image

    monkeypatch.setenv("CLP_CACHE_DIR", str(tmp_path / "cache"))
    scene_model.cache_clear()
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers()
    robot_command.register(sub)
    out = tmp_path / "scene.png"
    args = parser.parse_args(
        ["render-scene", str(out), "--width", "96", "--height", "72", "--no-shadows"]
    )
    assert args.func(args) == 0
    with Image.open(out) as image:
        assert image.size == (96, 72)
        pixels = np.asarray(image)
    assert pixels.std() > 10  # not a blank frame
    scene_model.cache_clear()
