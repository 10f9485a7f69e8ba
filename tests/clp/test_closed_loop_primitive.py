"""The array API: reproduction, invariances, goal offsets, recognition and its refusals."""

from __future__ import annotations

import re

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from clp.closed_loop_primitive import (
    ClosedLoopPrimitive,
    Recognizer,
    assemble_model_set,
    fit_actions,
)
from clp.learning import TrainingConfig
from clp.primitive import no_forcing, rollout
from clp.synthetic import minimum_jerk
from tests.helpers import assert_close

DT = 0.01
OBJECTS = {"cup": np.array([0.1, 0.2, 0.0]), "box": np.array([0.1, -0.2, 0.0])}
SWINGS = {"over": np.array([0.0, 0.0, 0.12]), "around": np.array([0.12, 0.0, 0.0])}
APPROACH = np.array([0.05, 0.0, 0.0])


def reach(start, goal, swing, duration: float, rest: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    """(t, x): minimum-jerk progress from start to goal bent by ``swing`` at mid-reach, rests
    of ``rest`` seconds before and after; x shape (n, d)."""
    t = np.arange(0.0, duration + 2 * rest, DT)
    s = minimum_jerk((t - rest) / duration)[:, None]
    start, goal = np.asarray(start, dtype=float), np.asarray(goal, dtype=float)
    return t, start + s * (goal - start) + np.sin(np.pi * s) * np.asarray(swing, dtype=float)


def path_distance(x: np.ndarray, path: np.ndarray) -> np.ndarray:
    """Distance of each point of x to the nearest point of ``path``, shape (len(x),)."""
    return np.linalg.norm(x[:, None] - path[None], axis=2).min(axis=1)


ONE_REACH = reach([0.45, 0.0, 0.1], [0.1, 0.2, 0.0], [0.0, 0.0, 0.1], 1.0)[1]
"""A 0.51-m reach arcing 10 cm up."""


@pytest.fixture(scope="module")
def one_shape() -> ClosedLoopPrimitive:
    """Fitted to three translated copies of ONE_REACH: one shape in the goal's frame."""
    copies = [ONE_REACH, ONE_REACH + np.array([0.3, -0.1, 0.05]), ONE_REACH - 0.2]
    return ClosedLoopPrimitive().fit(copies, times=DT)


def demonstrations(rng: np.random.Generator, action: str, n: int, objects=OBJECTS):
    """n reaches of ``action`` alternating between the objects, and each one's object."""
    names = list(objects)
    demos, where = [], []
    for i in range(n):
        obj = objects[names[i % len(names)]]
        start = np.array([0.45, 0.0, 0.1]) + rng.normal(0, 0.03, 3)
        goal = obj + APPROACH + rng.normal(0, 0.003, 3)
        _, x = reach(start, goal, SWINGS[action], rng.uniform(0.9, 1.2))
        demos.append(x + rng.normal(0, 0.0005, x.shape))
        where.append(obj)
    return demos, np.array(where)


@pytest.fixture(scope="module")
def two_actions() -> dict[str, ClosedLoopPrimitive]:
    rng = np.random.default_rng(0)
    data = {a: demonstrations(rng, a, 6) for a in SWINGS}
    return fit_actions(
        {a: d for a, (d, _) in data.items()}, times=DT, objects={a: o for a, (_, o) in data.items()}
    )


# ------------------------------------------------------------------ generation


def test_a_reach_is_reproduced_from_its_start_and_the_spring_alone_would_not(one_shape):
    model = one_shape
    x = model.rollout(ONE_REACH[0], ONE_REACH[-1], duration=1.5)
    distance = np.linalg.norm(x - ONE_REACH[-1], axis=1)
    arrival = int(np.argmin(distance))
    assert distance[arrival] < 0.01
    assert abs(arrival * DT - model.mean_duration) < 0.2 * model.mean_duration
    assert path_distance(x[: arrival + 1], ONE_REACH).max() < 0.015
    spring, _, _ = rollout(
        ONE_REACH[0], np.zeros(3), ONE_REACH[-1], no_forcing, model.primitive, 150
    )
    assert path_distance(spring[:, 0], ONE_REACH).max() > 0.08


def test_translated_copies_have_their_own_end_point_as_goal_and_the_reach_as_length_scale(
    one_shape,
):
    assert_close(one_shape.goal_offset, np.zeros(3), atol=0.0)
    onset_distance = one_shape.primitive.length_scale
    reach_length = np.linalg.norm(ONE_REACH[0] - ONE_REACH[-1])
    assert 0.95 * reach_length < onset_distance < reach_length


shifts = st.tuples(*[st.floats(-2.0, 2.0)] * 3).map(np.array)


@settings(
    max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(shift=shifts)
def test_shifting_start_and_goal_together_shifts_the_rollout(one_shape, shift):
    x0, g, v0 = np.array([0.4, -0.05, 0.12]), np.array([0.1, 0.25, 0.0]), np.array([0.1, 0, 0])
    x, v = one_shape.rollout(x0, g, v0, n_steps=120, return_velocities=True)
    xs, vs = one_shape.rollout(x0 + shift, g + shift, v0, n_steps=120, return_velocities=True)
    assert_close(xs, x + shift, atol=1e-9)
    assert_close(vs, v, atol=1e-9)


def test_rollout_starts_at_x0_and_has_the_requested_length(one_shape):
    model = one_shape
    x0, g, v0 = np.array([0.4, 0.0, 0.1]), np.zeros(3), np.array([-0.2, 0.1, 0.0])
    x, v = model.rollout(x0, g, v0, n_steps=7, return_velocities=True)
    assert x.shape == v.shape == (8, 3)
    assert_close(x[0], x0, atol=0.0)
    assert_close(v[0], v0, atol=0.0)
    assert model.rollout(x0, g, duration=0.5).shape == (51, 3)
    assert model.rollout(x0, g).shape == (round(model.mean_duration / DT) + 1, 3)


def test_the_generator_driven_by_its_own_states_is_the_rollout(one_shape):
    x0, g = np.array([0.42, 0.02, 0.13]), np.array([0.08, 0.21, 0.01])
    expected = one_shape.rollout(x0, g, n_steps=100)
    generator = one_shape.generator(g)
    x, v, out = x0.copy(), np.zeros(3), [x0]
    for _ in range(100):
        v = v + generator.acceleration(x, v) * DT
        x = x + v * DT
        out.append(x)
    assert_close(np.array(out), expected, atol=1e-12)


# ------------------------------------------------------------------ learning


@pytest.fixture(scope="module")
def four_reaches() -> list[np.ndarray]:
    rng = np.random.default_rng(4)
    return [
        reach(rng.normal([0.45, 0, 0.1], 0.03), [0.1, 0.2, 0.0], SWINGS["over"], duration)[1]
        for duration in rng.uniform(0.9, 1.2, 4)
    ]


def test_the_same_demonstrations_in_millimetres_give_the_rollout_in_millimetres(four_reaches):
    metres = ClosedLoopPrimitive().fit(four_reaches, times=DT)
    millimetres = ClosedLoopPrimitive().fit([1000 * x for x in four_reaches], times=DT)
    assert_close(millimetres.primitive.length_scale, 1000 * metres.primitive.length_scale)
    x0, g = np.array([0.43, 0.02, 0.11]), np.array([0.1, 0.2, 0.0])
    expected = metres.rollout(x0, g, duration=1.2)
    assert_close(millimetres.rollout(1000 * x0, 1000 * g, duration=1.2) / 1000, expected)


def test_demonstrations_twice_as_slow_give_a_rollout_twice_as_slow(four_reaches):
    normal = ClosedLoopPrimitive().fit(four_reaches, times=DT)
    slow = ClosedLoopPrimitive().fit(four_reaches, times=2 * DT)
    assert abs(slow.time_scale - 2 * normal.time_scale) < 0.05 * normal.time_scale
    x0, g = np.array([0.43, 0.02, 0.11]), np.array([0.1, 0.2, 0.0])
    x = normal.rollout(x0, g, duration=1.2)
    assert_close(slow.rollout(x0, g, duration=2.4)[::2], x, atol=0.003)  # dt stays 0.01 s


def test_time_stamps_per_demonstration_equal_one_sampling_interval():
    copies = [ONE_REACH, ONE_REACH[5:] + 0.1]
    by_interval = ClosedLoopPrimitive().fit(copies, times=DT)
    by_stamps = ClosedLoopPrimitive().fit(copies, times=[np.arange(len(c)) * DT for c in copies])
    z = np.random.default_rng(1).normal(0, 0.2, (50, 6))
    assert_close(by_stamps.forcing()(z)[0], by_interval.forcing()(z)[0], atol=0.0)


def test_goal_offset_is_the_mean_end_point_relative_to_the_objects():
    rng = np.random.default_rng(2)
    offsets = np.array([[0.05, 0.01, 0.0], [0.07, -0.01, 0.02], [0.06, 0.0, 0.01]])
    objects = np.array([[0.1, 0.2, 0.0], [0.1, -0.2, 0.0], [0.2, 0.0, 0.05]])
    demos = [
        reach(rng.normal([0.45, 0, 0.1], 0.02), o + off, SWINGS["over"], 1.0)[1]
        for o, off in zip(objects, offsets, strict=True)
    ]
    model = ClosedLoopPrimitive().fit(demos, times=DT, objects=objects)
    # The movement ends where its speed falls below the onset speed, ~1 mm before the rest.
    assert_close(model.goal_offset, offsets.mean(axis=0), atol=2e-3)
    assert_close(model.goal_for([1.0, 2.0, 3.0]), np.array([1.0, 2.0, 3.0]) + model.goal_offset)


def test_fit_actions_gives_every_action_one_length_scale_and_one_time_scale(two_actions):
    scales = {(p.primitive.length_scale, p.time_scale) for p in two_actions.values()}
    assert len(scales) == 1
    length, time = scales.pop()
    assert 0.3 < length < 0.5  # reaches of ~0.4 m
    assert 0.7 < time < 1.2  # lasting 0.9–1.2 s, cut where the speed is 5 % of its peak


# ------------------------------------------------------------------ recognition


@pytest.mark.parametrize("action", list(SWINGS))
@pytest.mark.parametrize("obj", list(OBJECTS))
def test_held_out_demonstrations_are_recognized(two_actions, action, obj):
    rng = np.random.default_rng(10 + len(action) + len(obj))
    recognizer = Recognizer(two_actions, OBJECTS)
    start = np.array([0.45, 0.0, 0.1]) + rng.normal(0, 0.03, 3)
    t, x = reach(start, OBJECTS[obj] + APPROACH, SWINGS[action], 1.1)
    result = recognizer.recognize(t, x)
    assert result.decision is not None
    assert result.decision.label == f"{action}({obj})"
    assert result.decision.t < 0.3 + 0.6 * 1.1  # before the reach is two-thirds done
    recognizer.reset()
    steps = [recognizer.feed(tk, xk) for tk, xk in zip(t, x, strict=True)]
    fed = steps[-1].decision
    assert fed is not None and (fed.label, fed.t) == (result.decision.label, result.decision.t)
    assert_close(steps[-1].signals, result.signals[-1], atol=1e-12)


def test_a_model_set_of_primitives_has_their_forcing_and_goals(two_actions):
    ms = assemble_model_set(two_actions, ("cup", "box"))
    assert ms.actions == ("over", "around") and ms.objects == ("cup", "box")
    z = np.random.default_rng(3).normal(0, 0.2, (20, 6))
    for name, model in two_actions.items():
        assert_close(ms.forcing(name)(z)[0], model.forcing()(z)[0], atol=0.0)
        assert_close(ms.goal(name, OBJECTS["cup"]), model.goal_for(OBJECTS["cup"]), atol=0.0)
    recognizer = Recognizer(two_actions, OBJECTS)
    goals = [two_actions[a].goal_for(OBJECTS[o]) for a in two_actions for o in OBJECTS]
    assert_close(recognizer.goals(), np.array(goals), atol=0.0)


def test_primitives_fitted_apart_are_refused_for_their_different_scales(two_actions):
    own = ClosedLoopPrimitive().fit([ONE_REACH, ONE_REACH + 0.1], times=DT)
    with pytest.raises(ValueError, match=r"length scale .* time scale .* fit_actions\(\)"):
        Recognizer({"over": two_actions["over"], "own": own}, OBJECTS)


# ------------------------------------------------------------------ refusals


def fit(demos, **kwargs):
    return ClosedLoopPrimitive().fit(demos, **kwargs)


GOOD = [ONE_REACH, ONE_REACH + 0.1]
INF_CELL = np.where(np.arange(160)[:, None] * np.arange(3) == 5, np.inf, 0.0)

BAD_FITS = [
    ("one array", lambda: fit(ONE_REACH), "list of demonstrations"),
    ("one demonstration", lambda: fit([ONE_REACH]), "at least 2 demonstrations .*got 1"),
    ("no demonstration", lambda: fit([]), "at least 2 demonstrations .*got 0"),
    ("1-D", lambda: fit([ONE_REACH[:, 0], ONE_REACH[:, 0]]), re.escape("shape (160,), expected")),
    ("4-D", lambda: fit([np.ones((160, 4))] * 2), "4 dimensions; positions must be 2-D or 3-D"),
    ("mixed", lambda: fit([ONE_REACH, ONE_REACH[:, :2]]), "demonstration 1 has 2 dimensions"),
    ("inf", lambda: fit([ONE_REACH, ONE_REACH + INF_CELL]), "demonstration 1 has infinite"),
    (
        "partly NaN",
        lambda: fit([ONE_REACH, np.where(np.arange(3) == 0, np.nan, ONE_REACH)]),
        "demonstration 1: row 0 is partly NaN",
    ),
    (
        "decreasing t",
        lambda: fit(GOOD, times=[np.arange(160) * DT, np.r_[0, 2, 1, 3:160] * DT]),
        re.escape("demonstration 1: time stamps must be strictly increasing, t[2] = 0.01 after"),
    ),
    (
        "repeated t",
        lambda: fit(GOOD, times=[np.zeros(160), np.arange(160) * DT]),
        "demonstration 0: time stamps must be strictly increasing",
    ),
    (
        "t length",
        lambda: fit(GOOD, times=[np.arange(160) * DT, np.arange(150) * DT]),
        re.escape("demonstration 1: time stamps have shape (150,), expected (160,)"),
    ),
    ("t count", lambda: fit(GOOD, times=[np.arange(160) * DT]), "1 time-stamp arrays for 2"),
    ("one t", lambda: fit(GOOD, times=np.arange(160) * DT), "not a single array of time stamps"),
    ("dt", lambda: fit(GOOD, times=-0.01), "sampling interval must be > 0"),
    ("objects", lambda: fit(GOOD, objects=np.zeros((3, 3))), re.escape("objects has shape (3, 3)")),
    ("short", lambda: fit([ONE_REACH[:10], ONE_REACH[:10]]), "shorter than the 25-sample window"),
    ("still", lambda: fit([ONE_REACH, np.zeros((160, 3))]), "demonstration 1: .*never exceeds"),
]


@pytest.mark.parametrize(("case", "call", "message"), BAD_FITS, ids=[c[0] for c in BAD_FITS])
def test_bad_demonstrations_are_refused_with_the_problem_named(case, call, message):
    with pytest.raises(ValueError, match=message):
        call()


def test_bad_rollouts_are_refused_with_the_problem_named(one_shape):
    with pytest.raises(ValueError, match="not fitted yet"):
        ClosedLoopPrimitive().rollout(np.zeros(3), np.ones(3))
    with pytest.raises(ValueError, match=re.escape("x0 has shape (2,), expected (3,)")):
        one_shape.rollout(np.zeros(2), np.ones(3))
    with pytest.raises(ValueError, match=re.escape("goal has shape (3, 1), expected (3,)")):
        one_shape.rollout(np.zeros(3), np.ones((3, 1)))
    with pytest.raises(ValueError, match="duration or n_steps, not both"):
        one_shape.rollout(np.zeros(3), np.ones(3), duration=1.0, n_steps=10)
    with pytest.raises(ValueError, match="n_steps must be an integer >= 1"):
        one_shape.rollout(np.zeros(3), np.ones(3), n_steps=0)
    with pytest.raises(ValueError, match="length_scale must be > 0"):
        ClosedLoopPrimitive(length_scale=0.0)


def test_bad_recognizers_are_refused_with_the_problem_named(two_actions):
    with pytest.raises(ValueError, match="no primitives"):
        Recognizer({}, OBJECTS)
    with pytest.raises(ValueError, match=re.escape("object 'cup' has shape (2,), expected (3,)")):
        Recognizer(two_actions, {"cup": np.zeros(2)})
    other = ClosedLoopPrimitive(TrainingConfig(max_epochs=5), length_scale=0.4).fit(GOOD, times=DT)
    with pytest.raises(ValueError, match="different TrainingConfigs"):
        assemble_model_set({"over": two_actions["over"], "other": other})
    with pytest.raises(ValueError, match="action 'b': need at least 2 demonstrations"):
        fit_actions({"a": GOOD, "b": [ONE_REACH]}, times=DT)
