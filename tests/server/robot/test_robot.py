"""Tests of the game behaviour: the eight counter actions, the blink, the phases."""

from __future__ import annotations

import numpy as np
import pytest

from server.robot.controller import ARM_FOR_OBJECT, CounterReach, SpringModels
from server.robot.robot import Robot
from server.robot.scene import (
    OBJECT_NAMES,
    ROBOT_JOINTS,
    SceneLayout,
    arm_joints,
    compile_scene,
)

from .test_controller import OFFSETS, FakeModels

GOAL_TOLERANCE = 0.03  # m
REACH_DEADLINE = 4.0  # s after the decision
PENETRATION_LIMIT = 0.005  # m
REST_TOLERANCE = 0.02  # rad


@pytest.fixture(scope="module")
def robot(scene, layout) -> Robot:
    return Robot(models=FakeModels(), layout=layout, model=scene)


def _limits_ok(robot: Robot) -> bool:
    q = robot.joint_positions
    return bool(((q >= robot.lower - 1e-3) & (q <= robot.upper + 1e-3)).all())


@pytest.mark.parametrize("obj", OBJECT_NAMES)
@pytest.mark.parametrize("action", ["L", "R", "T", "B"])
def test_counter_action_reaches_the_opposite_side_and_returns(robot, layout, action, obj):
    robot.reset()
    robot.run(0.2)
    assert robot.phase == "rest"
    assert robot.decide(action, obj)
    assert robot.phase == "acting"
    side = ARM_FOR_OBJECT[obj]
    centre = layout.object_position(obj)
    goal = robot.goal
    # The goal is on the side of the object opposite to the actor's approach.
    np.testing.assert_allclose(goal - centre, -np.asarray(OFFSETS[action]), atol=1e-12)
    reached_at = None
    for _ in range(round(REACH_DEADLINE / robot.config.dt)):
        robot.step()
        hand = robot.hand_position(side)
        assert np.isfinite(robot.data.qpos).all() and np.isfinite(robot.data.qvel).all()
        assert _limits_ok(robot)
        if reached_at is None and np.linalg.norm(hand - goal) < GOAL_TOLERANCE:
            reached_at = robot.time
    assert reached_at is not None, f"hand {hand} never within 3 cm of {goal}"
    assert np.linalg.norm(robot.hand_position(side) - goal) < GOAL_TOLERANCE
    assert robot.max_table_penetration <= PENETRATION_LIMIT
    # The other arm held its rest posture.
    other = "left" if side == "right" else "right"
    other_arm = [ROBOT_JOINTS.index(n) for n in arm_joints(other)]
    np.testing.assert_allclose(
        robot.joint_positions[other_arm], robot.rest_posture[other_arm], atol=REST_TOLERANCE
    )
    assert robot.phase == "acting"
    robot.actor_left()
    assert robot.phase == "returning"
    for _ in range(300):
        robot.step()
        assert _limits_ok(robot)
        if robot.phase == "rest":
            break
    assert robot.phase == "rest"
    assert np.abs(robot.joint_positions - robot.rest_posture).max() < REST_TOLERANCE
    assert robot.max_table_penetration <= PENETRATION_LIMIT


def test_without_a_decision_the_robot_stays_at_rest(robot):
    robot.reset()
    robot.run(1.0)
    assert robot.phase == "rest"
    assert robot.goal is None
    assert np.abs(robot.joint_positions - robot.rest_posture).max() < 1e-3
    assert np.abs(robot.joint_velocities).max() < 1e-3
    assert robot.eyelid_open == pytest.approx(1.0, abs=1e-3)


def test_decision_blinks_for_about_150_ms(robot):
    robot.reset()
    robot.run(0.1)
    t0 = robot.time
    robot.decide("T", "RO")
    samples = []
    for _ in range(40):
        robot.step()
        samples.append((robot.time - t0, robot.eyelid_open))
    t, open_fraction = np.array(samples).T
    assert open_fraction.min() < 0.05  # fully shut at some point
    closed = t[open_fraction < 0.5]
    assert 0.05 <= closed[-1] - closed[0] + robot.config.dt <= 0.15
    assert 0.1 <= t[open_fraction < 0.95][-1] <= 0.2  # the whole blink
    assert open_fraction[-1] > 0.99


def test_actor_leaving_the_objects_sends_the_robot_home(robot, layout):
    robot.reset()
    lo = layout.object_position("LO")
    far = lo + np.array([0.4, 0.0, 0.1])
    robot.update_actor(far)
    # Recognized early, while the actor's hand is still on its way: keep acting.
    assert robot.decide("L", "LO")
    robot.run(0.5)
    robot.update_actor(far)
    assert robot.phase == "acting"
    np.testing.assert_allclose(
        robot.data.mocap_pos[robot.model.body("actor_wrist").mocapid[0]], far
    )
    robot.update_actor(lo + np.array([0.02, -0.07, 0.0]))  # the hand at the object
    robot.run(0.5)
    assert robot.phase == "acting"
    robot.update_actor(lo + np.array([0.18, 0.0, 0.0]))  # between the radii: still there
    assert robot.phase == "acting"
    robot.update_actor(far)
    assert robot.phase == "returning"
    robot.update_actor(None)


def test_decisions_are_ignored_while_acting_and_taken_while_returning(robot):
    robot.reset()
    assert robot.decide("B", "LO")
    robot.run(0.5)
    assert not robot.decide("T", "RO")
    assert robot.decision == ("B", "LO")
    robot.actor_left()
    robot.run(0.2)
    assert robot.phase == "returning"
    assert robot.decide("R", "RO")
    assert robot.acting_side == "left"
    robot.run(2.5)
    assert np.linalg.norm(robot.hand_position("left") - robot.goal) < GOAL_TOLERANCE


def test_bad_decisions_are_rejected(robot):
    robot.reset()
    with pytest.raises(ValueError, match="object must be one of"):
        robot.decide("L", "XO")
    with pytest.raises(ValueError, match="action must be one of"):
        robot.decide("X", "LO")
    assert robot.phase == "rest"


def test_hand_pushed_into_the_table_is_stopped_by_it(robot, layout):
    """A goal 5 cm inside the table: the contact holds the hand and the simulation is stable."""
    robot.reset()
    robot.decide("T", "LO")
    target = layout.object_position("LO").copy()
    target[2] = layout.table_height - 0.05
    robot.reach = CounterReach(
        "B", "right", robot._to_root(target), SpringModels(), np.zeros(3), 0.8
    )
    robot.run(3.0)
    assert np.isfinite(robot.data.qpos).all()
    assert robot.max_table_penetration > 0.0  # the contact is measured…
    assert robot.max_table_penetration < 0.02  # …and the table holds
    assert all(int(w.number) == 0 for w in robot.data.warning)


def test_kinematic_state_for_a_viewer(robot, layout):
    robot.reset()
    robot.decide("R", "LO")
    robot.run(1.0)
    state = robot.kinematic_state()
    assert state.joint_names[: len(ROBOT_JOINTS)] == ROBOT_JOINTS
    assert state.joint_positions.shape == (len(state.joint_names),)
    np.testing.assert_allclose(state.joint_positions[:20], robot.joint_positions)
    assert {"r_hand", "l_hand", "head", "chest"} <= set(state.link_names)
    assert state.link_positions.shape == (len(state.link_names), 3)
    np.testing.assert_allclose(np.linalg.norm(state.link_wxyz, axis=1), 1.0)
    hand = state.link_names.index("r_hand")
    np.testing.assert_allclose(state.link_positions[hand], robot.data.body("r_hand").xpos)
    np.testing.assert_allclose(state.root_position, layout.root_position)
    assert 0.0 <= state.eyelid_open <= 1.0


def test_objects_anywhere_work(robot):
    """A data set whose objects are elsewhere: the robot follows their midpoint."""
    layout = SceneLayout.from_objects(np.array([0.6, 0.1, 0.9]), np.array([0.6, 0.42, 0.92]))
    moved = Robot(models=FakeModels(), layout=layout, model=compile_scene(layout))
    assert moved.decide("B", "RO")
    moved.run(2.5)
    assert np.linalg.norm(moved.hand_position("left") - moved.goal) < GOAL_TOLERANCE
    assert moved.goal[2] > layout.object_position("RO")[2]
