"""The cumulative errors over a bank of tempos (clp.cumulative_error)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from clp.cumulative_error import accumulate, accumulate_reference, tempo_bank
from clp.evaluation import Condition, evaluate
from clp.recognition import RecognitionConfig
from tests.helpers import assert_close


def _case(seed: int, n_steps: int = 80, m: int = 30, n_hyp: int = 3, d: int = 3):
    rng = np.random.default_rng(seed)
    roll = np.cumsum(rng.normal(0, 0.01, (n_steps, n_hyp, d)), axis=0)
    steps = np.sort(rng.uniform(0, 1.3 * n_steps, m))
    x = rng.normal(0, 0.1, (m, d))
    v = rng.normal(0, 0.5, (m, d))
    w = rng.uniform(0.005, 0.02, m)
    return roll, steps, x, v, w


@settings(max_examples=30, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    path=st.booleans(),
    cv=st.sampled_from([0.0, 0.15, 1.0]),
    count=st.sampled_from([1, 5, 21]),
)
def test_compiled_kernel_equals_the_numpy_reference(seed, path, cv, count):
    roll, steps, x, v, w = _case(seed)
    tempos = tempo_bank(0.25, 4.0, count) if count > 1 else np.array([1.0])
    args = (roll, steps, tempos, x, v, w, 0.01, 0.5, 0.05, cv, path)
    run_a, run_b = np.zeros((3, len(tempos))), np.zeros((3, len(tempos)))
    assert_close(accumulate(*args, run_a), accumulate_reference(*args, run_b), atol=1e-12)
    assert_close(run_a, run_b, atol=1e-12)


def test_the_bank_is_log_spaced_and_holds_its_ends():
    bank = tempo_bank(0.25, 4.0, 5)
    assert_close(bank, [0.25, 0.5, 1.0, 2.0, 4.0], atol=1e-12)
    assert_close(tempo_bank(1.0, 1.0, 1), [1.0])


def test_an_observation_replaying_a_simulation_at_its_tempo_has_no_error():
    roll, _, _, _, _ = _case(1, n_steps=200)
    dt, alpha = 0.01, 2.0
    steps = np.arange(0, 90, dtype=float)  # observer time t = k dt
    x = roll[(alpha * steps).astype(int)]
    v = alpha * (roll[(alpha * steps).astype(int) + 1] - x) / dt
    tempos = np.array([0.5, 1.0, 2.0])
    running = np.zeros((3, 3))
    out = accumulate(
        roll, steps, tempos, x[:, 0], v[:, 0], np.full(90, dt), dt, 1.0, 0.05, 1.0, True, running
    )
    assert running[0, 2] == pytest.approx(0.0, abs=1e-12)  # hypothesis 0 at α = 2
    assert out[-1, 0] == pytest.approx(0.0, abs=1e-12)
    assert running[0, 0] > 0 and running[0, 1] > 0


@pytest.mark.parametrize("speed", [0.5, 2.0])
def test_path_errors_do_not_change_when_the_observer_clock_runs_faster(speed):
    """Time stamps ÷ M, velocities × M, intervals ÷ M and tempos × M: the same sums."""
    roll, steps, x, v, w = _case(7)
    tempos = np.array([0.5, 1.0, 2.0])
    base = accumulate(roll, steps, tempos, x, v, w, 0.01, 0.5, 0.05, 0.3, True, np.zeros((3, 3)))
    fast = accumulate(
        roll, steps / speed, tempos * speed, x, v * speed, w / speed, 0.01, 0.5, 0.05 * speed, 0.3,
        True, np.zeros((3, 3)),
    )  # fmt: skip
    assert_close(fast, base, atol=1e-12)


def test_the_default_recognizer_keeps_its_decisions_at_other_speeds(small_model_set, small_dataset):
    """Replayed 2× faster or slower, the speed-invariant recognizer decides (nearly) the same."""
    recs = small_dataset.test()
    base = evaluate(small_model_set, recs, Condition(), RecognitionConfig())
    for speed in (0.5, 2.0):
        other = evaluate(small_model_set, recs, Condition(speed=speed), RecognitionConfig())
        same = sum(
            a.predicted_label == b.predicted_label
            for a, b in zip(base.outcomes, other.outcomes, strict=True)
        )
        assert same >= 0.85 * len(recs)
        assert abs(other.success_rate - base.success_rate) <= 0.1


def test_a_simulation_gone_nan_is_nan_in_both_forms():
    roll, steps, x, v, w = _case(3)
    roll[30:, 0] = np.nan
    tempos = tempo_bank(0.5, 2.0, 3)
    args = (roll, steps, tempos, x, v, w, 0.01, 0.5, 0.05, 0.3, True)
    a = accumulate(*args, np.zeros((3, 3)))
    b = accumulate_reference(*args, np.zeros((3, 3)))
    np.testing.assert_array_equal(np.isnan(a), np.isnan(b))
    assert np.isnan(a[-1, 0]) and np.isfinite(a[-1, 1:]).all()
    assert_close(a[np.isfinite(a)], b[np.isfinite(b)], atol=1e-12)
