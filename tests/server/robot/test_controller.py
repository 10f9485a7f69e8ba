"""Tests of the counter-action mapping and the CLP velocity command."""

from __future__ import annotations

import numpy as np
import pytest

from clp.primitive import PrimitiveConfig
from server.robot.controller import (
    ARM_FOR_OBJECT,
    COUNTER_ACTIONS,
    ROBOT_FROM_SCENE,
    ControllerConfig,
    CounterReach,
    SpringModels,
    counter_action,
    counter_goal,
)

OFFSETS = {"L": (0, -0.07, 0), "R": (0, 0.07, 0), "T": (0, 0, 0.07), "B": (0, 0, -0.07)}


class FakeModels:
    """Hand-chosen goal offsets and no forcing: the Protocol's minimum."""

    actions = ("L", "R", "T", "B")
    config = PrimitiveConfig()

    def goal_offset(self, action):
        return np.asarray(OFFSETS[action], dtype=float)

    def forcing(self, action):
        return SpringModels().forcing(action)


@pytest.mark.parametrize("action", ["L", "R", "T", "B"])
@pytest.mark.parametrize("obj", [np.array([0.0, -0.15, 0.0]), np.array([0.3, 0.15, 0.9])])
def test_counter_goal_is_on_the_opposite_side(action, obj):
    models = FakeModels()
    actor_goal = obj + models.goal_offset(action)
    robot_goal = counter_goal(models, action, obj)
    np.testing.assert_allclose(robot_goal - obj, -(actor_goal - obj), atol=1e-12)


def test_counter_action_is_the_learned_action_whose_turned_offset_opposes():
    """Derive the table: the action A' whose offset, turned into the scene, is most opposite."""
    models = FakeModels()
    for action in models.actions:
        score = {
            a: float(models.goal_offset(action) @ (ROBOT_FROM_SCENE @ models.goal_offset(a)))
            for a in models.actions
        }
        assert counter_action(action) == min(score, key=score.get)
    assert COUNTER_ACTIONS == {"L": "L", "R": "R", "T": "B", "B": "T"}


def test_each_arm_acts_on_the_object_on_its_side():
    # LO is on the actor's left (−y); seen from the robot (y' = −y) it is on the
    # robot's right (+y' in the root frame, whose y points to the robot's right).
    lo_in_robot_frame = ROBOT_FROM_SCENE @ np.array([0.0, -0.15, 0.0])
    assert lo_in_robot_frame[1] > 0
    assert ARM_FOR_OBJECT == {"LO": "right", "RO": "left"}


def test_unknown_action_is_rejected():
    with pytest.raises(ValueError, match="action must be one of"):
        counter_action("X")
    with pytest.raises(ValueError, match="action must be one of"):
        SpringModels().goal_offset("X")


def test_spring_models_match_the_hand_chosen_offsets():
    springs = SpringModels()
    for a in springs.actions:
        np.testing.assert_allclose(springs.goal_offset(a), OFFSETS[a])
        f, support = springs.forcing(a)(np.ones((4, 6)))
        assert f.shape == (4, 3) and not f.any() and not support.any()


def test_reach_on_a_perfect_plant_is_the_critically_damped_spring():
    """Hand = integral of the command: the closed form (1 + ωt) e^{−ωt} of the spring."""
    config = PrimitiveConfig()
    goal = np.array([0.1, -0.2, 0.05])
    x0 = np.zeros(3)
    reach = CounterReach("L", "right", goal, FakeModels(), np.zeros(3), max_speed=10.0)
    x, dt = x0.copy(), 0.001
    for _ in range(1000):  # 1 s
        x = x + reach.velocity_command(x, dt) * dt
    omega = np.sqrt(config.K)
    expected = goal + (x0 - goal) * (1 + omega) * np.exp(-omega)
    np.testing.assert_allclose(x, expected, atol=2e-3)
    assert reach.wf <= 1.0


def test_velocity_command_is_bounded():
    reach = CounterReach("L", "right", np.array([5.0, 0, 0]), FakeModels(), np.zeros(3), 0.3)
    for _ in range(100):
        v = reach.velocity_command(np.zeros(3), 0.01)
    assert np.linalg.norm(v) == pytest.approx(0.3)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"dt": 0.0}, "dt must be > 0, got 0.0"),
        ({"substeps": 0}, "substeps must be >= 1, got 0"),
        ({"max_hand_speed": 0.0}, "max_hand_speed must be > 0, got 0.0"),
        (
            {"return_damping": 0.0},
            "return_stiffness and return_damping must be > 0, got 16.0 and 0.0",
        ),
        ({"rest_tolerance": 0.0}, "rest_tolerance must be > 0, got 0.0"),
        (
            {"lid_closing_time": 0.2},
            "lid_closing_time must be in (0, blink_duration), got 0.2 and 0.15",
        ),
        ({"near_radius": 0.3}, "need 0 < near_radius < leave_radius, got 0.3 and 0.2"),
    ],
)
def test_controller_config_rejects_bad_values(kwargs, message):
    with pytest.raises(ValueError) as excinfo:
        ControllerConfig(**kwargs)
    assert str(excinfo.value) == message
