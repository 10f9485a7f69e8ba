"""The marker moved from the keyboard: the glide's closed form, the goal's steps, the thread."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from server.viewer.camera import DRAG_BOUNDS
from server.viewer.keyboard import (
    GLIDE_OMEGA,
    NUDGE_KEYS,
    NUDGE_STEP,
    NUDGES,
    MarkerGlide,
    glide_step,
    nudge_button,
    nudged_goal,
)


def test_the_glide_step_solves_the_critically_damped_spring():
    rng = np.random.default_rng(7)
    w = GLIDE_OMEGA
    for _ in range(10):
        x0, v0, goal = rng.normal(size=(3, 3)) * [[0.2], [0.5], [0.2]]
        dt = rng.uniform(0.001, 0.5)

        def spring(_t, s, goal=goal):
            x, v = s[:3], s[3:]
            return np.concatenate([v, w**2 * (goal - x) - 2 * w * v])

        ode = solve_ivp(spring, (0.0, dt), np.concatenate([x0, v0]), rtol=1e-10, atol=1e-12)
        x, v = glide_step(x0, v0, goal, dt)
        np.testing.assert_allclose(x, ode.y[:3, -1], atol=1e-8)
        np.testing.assert_allclose(v, ode.y[3:, -1], atol=1e-8)
        # exact: two half steps are one step
        half = glide_step(*glide_step(x0, v0, goal, dt / 2), goal, dt / 2)
        np.testing.assert_allclose(half[0], x, atol=1e-12)
        np.testing.assert_allclose(half[1], v, atol=1e-12)


def test_a_step_from_rest_approaches_its_goal_without_overshoot():
    goal = np.array([0.0, -0.02, 0.0])
    x, v = np.zeros(3), np.zeros(3)
    ys, speeds = [], []
    for _ in range(200):  # 2 s at 100 Hz
        x, v = glide_step(x, v, goal, 0.01)
        ys.append(x[1])
        speeds.append(np.linalg.norm(v))
    assert np.all(np.diff(ys) <= 0) and min(ys) >= goal[1]  # monotone, never past it
    assert ys[-1] == pytest.approx(goal[1], abs=1e-5)
    assert (np.argmax(speeds) + 1) * 0.01 == pytest.approx(1 / GLIDE_OMEGA, abs=0.01)
    assert np.allclose(x[[0, 2]], 0.0)


def test_a_nudge_moves_the_goal_one_step_within_the_bounds():
    start = np.array([0.45, -0.15, 0.0])
    for direction, unit in NUDGES.items():
        expected = start + NUDGE_STEP * np.array(unit)
        np.testing.assert_allclose(nudged_goal(start, direction), expected)
    lo, hi = np.array(DRAG_BOUNDS).T
    assert nudged_goal(hi, "Away")[0] == hi[0] and nudged_goal(lo, "Down")[2] == lo[2]
    with pytest.raises(ValueError, match="direction must be one of"):
        nudged_goal(start, "North")
    assert set(NUDGE_KEYS) == set(NUDGES)
    assert len(set(NUDGE_KEYS.values())) == len(NUDGES)
    assert not set(NUDGE_KEYS.values()) & set("WASDQE")  # viser's camera keys
    assert nudge_button("Left") == f"Left ({NUDGE_KEYS['Left']})"


def test_the_glide_moves_the_marker_to_its_goal_then_stops():
    moved: list[np.ndarray] = []
    done = threading.Event()

    def on_move(p: np.ndarray) -> None:
        moved.append(p)
        if np.allclose(p, glide.goal, atol=1e-12):
            done.set()

    start = np.array([0.45, -0.15, 0.0])
    glide = MarkerGlide(start, on_move)
    for _ in range(3):
        glide.nudge("Toward iCub")
    goal = start + np.array([-3 * NUDGE_STEP, 0.0, 0.0])
    np.testing.assert_allclose(glide.goal, goal)
    assert done.wait(10)
    deadline = threading.Event()
    for _ in range(100):
        if not glide.moving:
            break
        deadline.wait(0.01)
    assert not glide.moving
    xs = [p[0] for p in moved]
    assert len(moved) > 10 and np.all(np.diff(xs) <= 1e-12)  # a glide, not a jump
    np.testing.assert_allclose(moved[-1], goal)
    np.testing.assert_allclose(glide.position, goal)
    # reset: at rest where it is put; a nudge after it starts from there
    glide.reset(start)
    np.testing.assert_allclose(glide.goal, start)
    glide.stop()
    glide.nudge("Left")  # stopped for good: the goal moves, nothing glides
    assert not glide.moving
