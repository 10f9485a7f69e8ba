"""Tests of the MuJoCo scene: loading, placement, contacts, cache."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from server.robot import scene as scene_module
from server.robot.scene import (
    HAND_SITES,
    LEG_JOINTS,
    LID_JOINTS,
    OBJECT_NAMES,
    ROBOT_JOINTS,
    SceneLayout,
    compile_scene,
    rest_qpos,
)


def _hold_rest(model: mujoco.MjModel) -> mujoco.MjData:
    data = mujoco.MjData(model)
    data.qpos[:] = rest_qpos(model)
    for i in range(model.nu):
        data.ctrl[i] = data.qpos[model.jnt_qposadr[model.actuator_trnid[i, 0]]]
    mujoco.mj_forward(model, data)
    return data


def test_one_second_of_simulation_raises_no_warning(scene):
    data = _hold_rest(scene)
    mujoco.mj_step(scene, data, nstep=round(1.0 / scene.opt.timestep))
    assert data.time == pytest.approx(1.0)
    assert [int(w.number) for w in data.warning] == [0] * len(data.warning)
    assert np.isfinite(data.qpos).all() and np.isfinite(data.qvel).all()
    # Gravity compensation and the servos hold the rest posture.
    assert np.abs(data.qpos - rest_qpos(scene)).max() < 1e-3


def test_joints_are_the_upper_body_and_the_eyelids(scene):
    joints = {scene.joint(i).name for i in range(scene.njnt)}
    assert joints == set(ROBOT_JOINTS) | set(LID_JOINTS)
    assert not joints & set(LEG_JOINTS)
    actuated = [scene.joint(scene.actuator_trnid[i, 0]).name for i in range(scene.nu)]
    assert actuated == [*ROBOT_JOINTS, *LID_JOINTS]
    assert all(scene.body_gravcomp[scene.joint(n).bodyid[0]] == 1 for n in ROBOT_JOINTS)


def test_servo_gains_are_positive_and_critically_damped(scene):
    kp = scene.actuator_gainprm[:, 0]
    assert (kp > 0).all()
    np.testing.assert_allclose(scene.actuator_biasprm[:, 1], -kp)
    assert (scene.actuator_biasprm[:, 2] < 0).all()


def test_objects_table_and_robot_are_placed_from_the_layout(scene, layout):
    data = _hold_rest(scene)
    for name in OBJECT_NAMES:
        np.testing.assert_allclose(data.body(name).xpos, layout.object_position(name))
        np.testing.assert_allclose(data.site(f"{name}_centre").xpos, layout.object_position(name))
    table = data.geom("table")
    top = table.xpos[2] + scene.geom("table").size[2]
    assert top == pytest.approx(layout.table_height)
    # Every goal 7 cm around the objects, the hand below included, is above the table.
    assert min(layout.left_object[2], layout.right_object[2]) - 0.07 - top > 0.1
    # The robot stands behind the objects (−x) and faces the actor (+x).
    head = data.body("head")
    assert head.xpos[0] < layout.midpoint[0] - 0.2
    assert head.xmat.reshape(3, 3)[0, 2] > 0.5  # the face's normal (+z of the head) points +x
    # Its right hand is on the actor's left (−y), next to LO.
    right, left = data.site(HAND_SITES["right"]).xpos, data.site(HAND_SITES["left"]).xpos
    assert right[1] < 0 < left[1]


def test_only_the_arms_touch_only_the_table(scene):
    robot_bodies = {scene.joint(n).bodyid[0] for n in ROBOT_JOINTS}
    for g in range(scene.ngeom):
        colliding = scene.geom_contype[g] or scene.geom_conaffinity[g]
        body = scene.body(scene.geom_bodyid[g]).name
        if scene.geom_bodyid[g] in robot_bodies and colliding:
            assert body in scene_module.ARM_BODIES
            assert scene.geom_contype[g] == 0  # robot geoms never collide with each other
    # Props the hand may pass through.
    for name in ("LO", "RO", "LO_post", "RO_arm", "actor_wrist"):
        assert scene.geom(name).contype == 0 and scene.geom(name).conaffinity == 0


def test_arm_collides_with_a_table_it_rests_in():
    # A table raised to the hands' height at rest: the arms are in contact at once.
    model = compile_scene(SceneLayout(stand_height=0.1))
    data = _hold_rest(model)
    table = model.geom("table").id
    arm = {model.body(b).id for b in scene_module.ARM_BODIES}
    touching = [
        c
        for c in data.contact[: data.ncon]
        if table in (c.geom1, c.geom2)
        and model.geom_bodyid[c.geom2 if c.geom1 == table else c.geom1] in arm
    ]
    assert touching and all(c.dist < 0 for c in touching)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"object_size": 0.0}, "object_size must be in (0, 0.2), got 0.0"),
        ({"stand_height": 0.04}, "stand_height must exceed object_size, got 0.04 <= 0.05"),
        (
            {"left_object": (0.0, 0.2, 0.0)},
            "left_object must be on the actor's left (smaller y) of right_object, "
            "got y = 0.2 and 0.15",
        ),
        ({"robot_offset": (0.0, 0.0)}, "robot_offset must have 3 coordinates, got (0.0, 0.0)"),
    ],
)
def test_layout_rejects_bad_values(kwargs, message):
    with pytest.raises(ValueError) as excinfo:
        SceneLayout(**kwargs)
    assert str(excinfo.value) == message


def test_layout_places_the_robot_relative_to_the_objects_midpoint():
    layout = SceneLayout.from_objects(np.array([0.5, 0.0, 1.0]), np.array([0.5, 0.4, 1.0]))
    np.testing.assert_allclose(layout.midpoint, [0.5, 0.2, 1.0])
    np.testing.assert_allclose(layout.root_position, [0.18, 0.2, 0.95])
    assert layout.table_height == pytest.approx(1.0 - layout.stand_height)
    with pytest.raises(ValueError, match="object must be one of"):
        layout.object_position("XO")


def test_compiled_scene_is_cached_on_disk(tmp_path, monkeypatch, scene, layout):
    monkeypatch.setenv("CLP_CACHE_DIR", str(tmp_path))
    monkeypatch.chdir(tmp_path)  # MuJoCo logs the corrupt file's warning to ./MUJOCO_LOG.TXT
    scene_module.scene_model.cache_clear()
    try:
        # A cache entry written earlier (here: the session's compiled scene) is loaded.
        path = tmp_path / f"scene-{scene_module._cache_key(layout)}.mjb"
        mujoco.mj_saveModel(scene, str(path), None)
        loaded = scene_module.scene_model(layout)
        assert loaded is scene_module.scene_model(layout)  # in-process cache
        assert (loaded.nq, loaded.nu, loaded.ngeom) == (scene.nq, scene.nu, scene.ngeom)
        np.testing.assert_array_equal(loaded.actuator_gainprm, scene.actuator_gainprm)
        # A corrupt entry is ignored and rewritten.
        scene_module.scene_model.cache_clear()
        path.write_bytes(b"not an mjb file")
        rebuilt = scene_module.scene_model(layout)
        assert rebuilt.nq == scene.nq
        assert mujoco.MjModel.from_binary_path(str(path)).nq == scene.nq
    finally:
        scene_module.scene_model.cache_clear()


def test_cache_can_be_disabled(monkeypatch):
    monkeypatch.setenv("CLP_CACHE_DIR", "off")
    assert scene_module.cache_dir() is None
