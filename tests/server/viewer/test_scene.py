"""The scene adapter's geometry and colours (the browser test drives the rest)."""

from __future__ import annotations

import numpy as np
import trimesh

from server.robot.robot import Robot
from server.viewer.meshes import decimate, scene_geometry
from server.viewer.nodes import moved_links
from server.viewer.panel import hypothesis_colour


def test_decimation_keeps_the_shape_with_fewer_triangles():
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.05)
    v, f = decimate(np.asarray(sphere.vertices), np.asarray(sphere.faces), cell=0.01)
    assert 0 < len(f) < len(sphere.faces) / 10
    assert f.max() < len(v)
    assert np.all(f[:, 0] != f[:, 1]) and np.all(f[:, 1] != f[:, 2])
    radii = np.linalg.norm(v, axis=1)
    assert np.all(radii <= 0.05 + 1e-9) and np.all(radii > 0.05 - 0.01)
    same_v, same_f = decimate(np.asarray(sphere.vertices), np.asarray(sphere.faces), cell=1e-6)
    assert len(same_f) == len(sphere.faces)


def test_scene_geometry_covers_every_robot_link():
    robot = Robot()
    parts = scene_geometry(robot.model)
    bodies = {p.body for p in parts}
    assert set(robot.kinematic_state().link_names) <= bodies | {"torso_1"}
    assert "world" in bodies  # table, stands, objects, the fixed legs
    assert {"l_eyelid", "r_eyelid", "head"} <= bodies
    faces = sum(len(p.faces) for p in parts)
    raw = int(robot.model.mesh_facenum.sum())
    assert 10_000 < faces < raw
    for p in parts:
        assert p.vertices.dtype == np.float32 and p.faces.dtype == np.uint32
        assert p.faces.max() < len(p.vertices)
        assert all(0 <= c <= 255 for c in p.colour)


def test_moved_links_is_allclose_per_link():
    rng = np.random.default_rng(3)
    n = 400
    p0, q0 = rng.normal(size=(n, 3)), rng.normal(size=(n, 4))
    # steps either side of the tolerance (atol 1e-5 + rtol 1e-5 * |new|), zeros, and NaN
    scale = rng.choice([0.0, 1e-7, 5e-6, 1.5e-5, 1e-3], size=(n, 1))
    p1 = p0 + scale * rng.normal(size=(n, 3))
    q1 = q0 + rng.choice([0.0, 1e-7, 1e-4], size=(n, 1)) * rng.normal(size=(n, 4))
    p1[5, 1] = np.nan
    q1[7, 0] = np.nan
    expected = np.array(
        [
            not (np.allclose(p0[i], p1[i], atol=1e-5) and np.allclose(q0[i], q1[i], atol=1e-5))
            for i in range(n)
        ]
    )
    got = moved_links(p0, q0, p1, q1)
    assert got.dtype == bool and got.shape == (n,)
    np.testing.assert_array_equal(got, expected)
    assert 50 < expected.sum() < n - 50  # both kinds well represented
    assert not moved_links(p0, q0, p0.copy(), q0.copy()).any()


def test_hypothesis_colours_are_distinct():
    labels = [f"{a}({o})" for a in "LRTB" for o in ("LO", "RO")]
    colours = [hypothesis_colour(label) for label in labels]
    assert len(set(colours)) == 8
    assert all(
        sum(c_ro) > sum(c_lo) for c_lo, c_ro in zip(colours[::2], colours[1::2], strict=True)
    )


def test_a_viewer_leaving_while_its_game_is_built_leaves_no_session(client, monkeypatch):
    import threading
    import types

    import server.viewer.scene as scene_module
    from server.viewer.scene import SceneServer

    state = client.app.state.clp
    building, release = threading.Event(), threading.Event()

    class SlowView:  # stands in for ClientView: building it takes a while
        def __init__(self, client, session, catalogue, settings):
            self.session = session
            building.set()
            release.wait(10)

        def close(self, reason, notify=True):
            pass

    monkeypatch.setattr(scene_module, "ClientView", SlowView)
    scene = SceneServer(state.settings, state.sessions, state.catalogue)
    viewer = types.SimpleNamespace(client_id=7)
    connect = threading.Thread(target=scene._connect, args=(viewer,))
    connect.start()
    assert building.wait(10)
    assert len(state.sessions) == 1
    scene._disconnect(viewer)  # the page is gone before its view exists
    release.set()
    connect.join(10)
    assert len(state.sessions) == 0 and scene.views() == []


def test_curves_follow_their_signal_and_the_decided_one_stands_out():
    from server.viewer.nodes import curve_styles

    signals = np.array([0.1, 0.6, 0.3, 0.0])
    before = curve_styles(signals, None)
    saturation = [s for s, _ in before]
    thickness = [w for _, w in before]
    assert np.argsort(saturation).tolist() == np.argsort(signals).tolist()
    assert np.argsort(thickness).tolist() == np.argsort(signals).tolist()
    assert min(saturation) > 0.3 and max(saturation) == 1.0  # every curve reads as its colour
    after = curve_styles(signals, decided=2)
    assert after[2] == (1.0, max(w for _, w in after))
    assert all(w < after[2][1] and s <= 0.5 for i, (s, w) in enumerate(after) if i != 2)
    assert len(curve_styles(np.zeros(3), None)) == 3


def test_camera_presets_look_at_the_scene():
    import pytest

    from server.viewer.camera import PRESETS, CameraPose

    assert next(iter(PRESETS)) == "Overview" and "iCub's face" in PRESETS
    for pose in PRESETS.values():
        assert np.linalg.norm(np.subtract(pose.position, pose.look_at)) > 0.2
    with pytest.raises(ValueError, match="fov_deg must be within"):
        CameraPose((1.0, 0.0, 0.0), (0.0, 0.0, 0.0), fov_deg=1.0)


def test_a_dragged_marker_follows_the_pointer_on_its_plane():
    from server.viewer.camera import DRAG_BOUNDS, drag_target

    camera = np.array([0.5, -1.0, 0.6])
    offset = np.array([0.0, 0.01, -0.02])
    pointer = np.array([0.3, -0.1, 0.1])
    np.testing.assert_allclose(drag_target(camera, pointer, offset), pointer + offset)
    # Shift: where the pointer's ray meets the horizontal plane of the grabbed point
    flat = drag_target(camera, pointer, offset, keep_height=0.05)
    assert flat is not None and flat[2] == 0.05
    grabbed = flat - offset
    ray = pointer - camera
    np.testing.assert_allclose(np.cross(grabbed - camera, ray), 0.0, atol=1e-12)
    assert drag_target(camera, camera + np.array([1.0, 0.0, 0.0]), offset, keep_height=0.0) is None
    assert drag_target(camera, camera + np.array([0.0, 0.0, 1.0]), offset, keep_height=0.0) is None
    far = drag_target(camera, np.array([9.0, -9.0, 9.0]), offset)
    assert far is not None
    expected = [hi if v > 0 else lo for v, (lo, hi) in zip(far, DRAG_BOUNDS, strict=True)]
    np.testing.assert_array_equal(far, expected)


def test_the_blink_is_held_in_the_heads_frame():
    from server.viewer.nodes import compose_pose, quat_multiply, relative_pose

    rng = np.random.default_rng(5)
    for _ in range(20):
        q1, q2 = (q / np.linalg.norm(q) for q in rng.normal(size=(2, 4)))
        parent, child = (rng.normal(size=3), q1), (rng.normal(size=3), q2)
        rel = relative_pose(parent, child)
        back = compose_pose(parent, rel)
        np.testing.assert_allclose(back[0], child[0], atol=1e-12)
        np.testing.assert_allclose(back[1], child[1], atol=1e-12)
    identity = np.array([1.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(quat_multiply(identity, q1), q1)


def _ndc(pose, aspect, point):
    """Normalized device coordinates of ``point`` seen by ``pose`` on a canvas of
    ``aspect`` (x right, y up, both within ±1 on the canvas)."""
    position = np.asarray(pose.position)
    forward = np.subtract(pose.look_at, position)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    d = np.asarray(point) - position
    tan = np.tan(np.radians(pose.fov_deg) / 2)
    depth = d @ forward
    return np.array([(d @ right) / (depth * tan * aspect), (d @ up) / (depth * tan)])


def test_a_preset_fitted_to_a_narrow_canvas_frames_as_much_across():
    import pytest

    from server.viewer.camera import (
        FRAMED_ASPECT,
        PORTRAIT_TARGET_FROM_TOP,
        PRESETS,
        fit_to_aspect,
    )

    for pose in PRESETS.values():
        assert fit_to_aspect(pose, FRAMED_ASPECT) == pose
        assert fit_to_aspect(pose, 16 / 9) == pose
        # narrower, still landscape: moved back along its line of sight
        fitted = fit_to_aspect(pose, 0.9 * FRAMED_ASPECT)
        assert fitted.look_at == pose.look_at and fitted.fov_deg == pose.fov_deg
        sight, new_sight = (np.subtract(p.look_at, p.position) for p in (pose, fitted))
        np.testing.assert_allclose(new_sight, sight / 0.9)
        # a point at the framed canvas' right edge, at the target's depth, is at the
        # narrow canvas' right edge too
        edge = _ndc(pose, FRAMED_ASPECT, pose.look_at) + np.array([1.0, 0.0])
        forward = sight / np.linalg.norm(sight)
        right = np.cross(forward, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        half_width = np.linalg.norm(sight) * np.tan(np.radians(pose.fov_deg) / 2) * FRAMED_ASPECT
        point = np.asarray(pose.look_at) + half_width * right
        np.testing.assert_allclose(_ndc(pose, FRAMED_ASPECT, point), edge, atol=1e-9)
        np.testing.assert_allclose(_ndc(fitted, 0.9 * FRAMED_ASPECT, point), edge, atol=1e-9)
    # upright (a phone): the framed point shows 20 % of the height from the top
    for name in ("Overview", "Actor's view", "Side view", "iCub's face"):
        pose = PRESETS[name]
        fitted = fit_to_aspect(pose, 420 / 860)
        x, y = _ndc(fitted, 420 / 860, pose.look_at)
        assert x == pytest.approx(0.0, abs=1e-9)
        assert (1 - y) / 2 == pytest.approx(PORTRAIT_TARGET_FROM_TOP)
        np.testing.assert_allclose(  # the same view direction, only further and lower
            np.subtract(fitted.look_at, fitted.position),
            np.subtract(pose.look_at, pose.position) * FRAMED_ASPECT / (420 / 860),
        )
    with pytest.raises(ValueError, match="aspect must be positive"):
        fit_to_aspect(PRESETS["Overview"], 0.0)


def test_the_wrist_trace_draws_a_still_hand_once():
    from server.viewer.nodes import wrist_trace

    reach = np.linspace([0.45, -0.15, 0.0], [0.02, -0.22, 0.0], 50)
    still = np.repeat(reach[-1:], 80, axis=0)  # the hand rests: a sample a tick, one point
    before = np.repeat(reach[:1], 30, axis=0)
    trace = wrist_trace(np.concatenate([before, reach, still]))
    np.testing.assert_array_equal(trace, reach)
    # the same drawing however long the hand stays still
    longer = wrist_trace(np.concatenate([before, reach, still, still]))
    assert trace.tobytes() == longer.tobytes()
    assert len(wrist_trace(np.linspace([0, 0, 0], [1, 1, 1], 1000), max_points=150)) <= 200
    assert len(wrist_trace(np.zeros((1, 3)))) == 1 and len(wrist_trace(np.zeros((0, 3)))) == 0
