"""Learning CLPs from demonstrations: goal offsets, targets, convergence of learned rollouts."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from clp.learning import demonstration, nmse, training_samples
from clp.primitive import rollout


def test_goal_offsets_lie_on_the_approach_side(small_model_set):
    ms = small_model_set
    side = {"L": (1, -1), "R": (1, 1), "T": (2, 1), "B": (2, -1)}
    for action, (axis, sign) in side.items():
        offset = ms.goal_offset(action)
        assert sign * offset[axis] > 0.04
        assert np.abs(np.delete(offset, [0, axis])).max() < 0.02


def test_demonstrations_end_at_their_goal_and_start_moving(small_dataset, small_model_set):
    ms = small_model_set
    rec = small_dataset.train()[0]
    demo = demonstration(rec, ms.onset_speed, ms.smoothing)
    assert np.allclose(demo.x[-1], 0.0)
    speed = np.linalg.norm(demo.v, axis=1)
    assert speed[0] > ms.onset_speed and speed[-1] > ms.onset_speed
    assert 0.5 < demo.duration < 2.5


def test_learned_forcing_fits_held_out_targets(small_dataset, small_model_set):
    ms = small_model_set
    demos = [demonstration(r, ms.onset_speed, ms.smoothing) for r in small_dataset.test()]
    for action in ms.actions:
        mine = [d for d in demos if d.action == action]
        z, f = training_samples(mine, ms.primitive)
        pred, support = ms.forcing(action)(z)
        assert nmse(pred, f) < 0.5  # small set (2×2×2 grid, 6 epochs); full set ~0.05
        assert np.median(support) > 0.9


def test_forcing_support_vanishes_far_from_the_data(small_model_set):
    far = np.array([[3.0, -3.0, 3.0, 5.0, 5.0, -5.0]])
    _, support = small_model_set.forcing("L")(far)
    assert support[0] == 0.0


workspace = st.tuples(st.floats(0.2, 0.6), st.floats(-0.3, 0.3), st.floats(-0.3, 0.3)).map(np.array)


@settings(
    max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    start=workspace, action=st.sampled_from(["L", "R", "T", "B"]), obj=st.sampled_from(["LO", "RO"])
)
def test_learned_rollouts_from_anywhere_reach_the_goal_and_stay(
    small_model_set, start, action, obj
):
    ms = small_model_set
    objects = {"LO": np.array([0.0, -0.15, 0.0]), "RO": np.array([0.0, 0.15, 0.0])}
    goal = ms.goal(action, objects[obj])
    xs, _, wf = rollout(start, np.zeros(3), goal, ms.forcing(action), ms.primitive, 1500)
    dist = np.linalg.norm(xs[:, 0] - goal, axis=1)
    assert np.all(np.isfinite(xs))
    assert np.all(np.diff(wf[:, 0]) <= 0)
    assert np.all(dist[-300:] < 0.01), f"final distance {dist[-1]:.4f} m"


def assert_same_models(a, b):
    """Every action's forcing model state, goal offset and epoch count equal."""
    for action in a.actions:
        s1 = a.models[action].forcing_model.to_state()
        s2 = b.models[action].forcing_model.to_state()
        assert s1.keys() == s2.keys()
        for k in s1:
            np.testing.assert_array_equal(s1[k], s2[k])
        np.testing.assert_array_equal(a.models[action].goal_offset, b.models[action].goal_offset)
        assert a.models[action].epochs == b.models[action].epochs


def test_training_is_deterministic(small_dataset, small_training_config, small_model_set):
    from clp.learning import train_model_set

    again = train_model_set(small_dataset, small_training_config, seed=0)
    assert_same_models(small_model_set, again)


def test_training_in_worker_processes_gives_the_same_models(
    small_dataset, small_training_config, small_model_set
):
    from clp.learning import train_model_set

    parallel = train_model_set(small_dataset, small_training_config, seed=0, workers=2)
    assert_same_models(small_model_set, parallel)


def test_training_rejects_unlabelled_or_tiny_sets(small_dataset):
    from dataclasses import replace

    from clp.learning import train_model_set

    with pytest.raises(ValueError, match="no training recordings"):
        train_model_set(replace(small_dataset, recordings=(), splits=()))
