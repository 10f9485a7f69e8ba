"""Smoothing, derivatives and the onset rule."""

from __future__ import annotations

import numpy as np
import pytest

from clp.preprocess import (
    CausalEstimator,
    SmoothingConfig,
    causal_states,
    fill_gaps,
    movement_segment,
    smooth_derivatives,
    smooth_velocity,
    speed_threshold,
)
from tests.helpers import assert_close


def test_derivatives_of_a_cubic_are_exact_everywhere():
    t = np.arange(0, 1.5, 0.01)
    x = np.stack([t**3 - t, 2 * t**2], axis=1)
    xs, v, a = smooth_derivatives(t, x, SmoothingConfig())
    assert_close(xs, x, atol=1e-9)
    assert_close(v, np.stack([3 * t**2 - 1, 4 * t], axis=1), atol=1e-8)
    assert_close(a, np.stack([6 * t, 4 + 0 * t], axis=1), atol=1e-6)


@pytest.mark.parametrize("seed", range(5))
def test_compiled_velocity_equals_the_offline_filter(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(30, 300))
    t = np.cumsum(rng.uniform(0.008, 0.012, n))  # irregular sampling
    x = np.cumsum(rng.normal(0, 0.01, (n, 3)), axis=0)
    x[rng.random(n) < 0.1] = np.nan  # occluded samples
    _, v, _ = smooth_derivatives(t, x, SmoothingConfig())
    assert_close(smooth_velocity(t, x, SmoothingConfig()), v, atol=1e-11)


def test_compiled_velocity_refuses_a_trajectory_shorter_than_the_window():
    t = np.arange(10) * 0.01
    with pytest.raises(ValueError, match="shorter than the 25-sample window"):
        smooth_velocity(t, np.zeros((10, 3)), SmoothingConfig())


def test_offline_smoothing_does_not_shift_time():
    t = np.arange(0, 2, 0.01)
    bell = np.exp(-(((t - 1.0) / 0.15) ** 2))[:, None]
    noisy = bell + np.random.default_rng(0).normal(0, 0.002, bell.shape)
    xs, _, _ = smooth_derivatives(t, noisy, SmoothingConfig())
    assert abs(t[np.argmax(xs[:, 0])] - 1.0) <= 0.01


def test_causal_estimate_is_exact_for_a_quadratic_and_uses_only_the_past():
    t = np.arange(0, 1, 0.01)
    x = np.stack([1 + 2 * t - 3 * t**2], axis=1)
    xs, vs = causal_states(t, x, SmoothingConfig(causal_order=2))
    ok = ~np.isnan(xs[:, 0])
    assert ok[16:].all()
    assert_close(xs[ok], x[ok], atol=1e-9)
    assert_close(vs[ok, 0], 2 - 6 * t[ok], atol=1e-8)
    # Changing the future leaves the present estimate unchanged.
    x2 = x.copy()
    x2[60:] += 1.0
    xs2, _ = causal_states(t, x2, SmoothingConfig(causal_order=2))
    assert_close(xs2[:60], xs[:60])


def test_causal_estimator_skips_missing_samples():
    est = CausalEstimator(SmoothingConfig())
    outs = [est.add(0.01 * i, np.array([0.5 * 0.01 * i])) for i in range(30) if i != 20]
    assert outs[0] is None
    assert outs[10] is None  # the window is not yet 3/4 full
    assert outs[-1] is not None
    assert outs[-1][1][0] == pytest.approx(0.5)


def test_fill_gaps_interpolates():
    t = np.arange(5.0)
    x = np.array([[0.0], [np.nan], [2.0], [np.nan], [np.nan]])
    assert_close(fill_gaps(t, x)[:, 0], [0, 1, 2, 2, 2])
    with pytest.raises(ValueError, match="no observed sample"):
        fill_gaps(t, np.full((5, 1), np.nan))


def test_fill_gaps_without_gaps_is_a_copy_of_the_samples():
    t = np.arange(4.0)
    x = np.array([[0.3, -1.0], [0.1, 2.0], [0.7, 0.5], [0.2, 0.25]])
    out = fill_gaps(t, x)
    assert out is not x
    np.testing.assert_array_equal(out, x)
    np.testing.assert_array_equal(out[:, 1], np.interp(t, t, x[:, 1]))


def _segment_reference(speed, threshold):
    """The run around the peak, in numpy (how movement_segment defines it)."""
    peak = int(np.nanargmax(speed)) if np.isfinite(speed).any() else 0
    if not speed[peak] > threshold:
        return None
    below = np.flatnonzero(~(speed > threshold))
    before, after = below[below < peak], below[below > peak]
    return (
        int(before[-1]) + 1 if before.size else 0,
        int(after[0]) - 1 if after.size else len(speed) - 1,
    )


def test_movement_segment_equals_its_numpy_definition_with_nan_and_inf():
    rng = np.random.default_rng(3)
    for trial in range(3000):
        speed = np.round(rng.random(int(rng.integers(1, 25))), 1)
        for value, p in ((np.nan, 0.3), (np.inf, 0.15), (-np.inf, 0.15)):
            if trial % 4 == 0:
                speed[rng.random(len(speed)) < p] = value
        threshold = float(rng.random())
        expected = _segment_reference(speed, threshold)
        if expected is None:
            with pytest.raises(ValueError, match="never exceeds"):
                movement_segment(speed, threshold)
        else:
            assert movement_segment(speed, threshold) == expected
    with pytest.raises(ValueError, match="non-empty 1-D"):
        movement_segment(np.zeros(0), 0.1)


def test_movement_segment_and_threshold():
    speed = np.array([0.0, 0.01, 0.2, 0.5, 0.2, 0.04, 0.0])
    assert movement_segment(speed, 0.05) == (2, 4)
    # A noisy sample in the rest is not the movement's start or end.
    speed = np.array([0.07, 0.01, 0.2, 0.5, 0.2, 0.04, 0.06, 0.0])
    assert movement_segment(speed, 0.05) == (2, 4)
    with pytest.raises(ValueError, match="never exceeds"):
        movement_segment(speed, 1.0)
    cfg = SmoothingConfig()  # relative: 5 % of the median peak, in any unit
    assert speed_threshold(np.array([1.0, 1.2]), cfg) == pytest.approx(0.055)
    assert speed_threshold(np.array([1000.0, 1200.0]), cfg) == pytest.approx(55.0)
    assert speed_threshold(np.array([0.1, 0.1]), cfg) == pytest.approx(0.005)
    paper = SmoothingConfig(onset_speed=0.05)  # an absolute threshold caps it
    assert speed_threshold(np.array([1.0, 1.2]), paper) == 0.05
    assert speed_threshold(np.array([0.1, 0.1]), paper) == pytest.approx(0.005)


def test_time_scaling_scales_the_windows():
    cfg = SmoothingConfig().time_scaled(2.0)
    assert (cfg.window_s, cfg.causal_window_s) == (0.5, 0.3)


def test_compiled_velocity_of_a_single_sample_is_refused():
    with pytest.raises(ValueError, match="1 samples has no velocity"):
        smooth_velocity(np.zeros(1), np.zeros((1, 3)), SmoothingConfig())


@pytest.mark.parametrize("n", [2, 3])
def test_unrolled_normal_equations_equal_the_generic_cholesky(n):
    """The unrolled 2×2 and 3×3 solves of the causal fits are the generic Cholesky, bit for
    bit, and solve the normal equations of a polynomial fit."""
    from clp.preprocess import _cholesky_solve, _solve_hankel

    rng = np.random.default_rng(n)
    for _ in range(50):
        u = -np.sort(rng.uniform(0.0, 1.0, rng.integers(n + 2, 40)))
        x = rng.normal(size=(len(u), 3))
        moments = np.array([np.sum(u**k) for k in range(2 * n - 1)])
        rhs = np.stack([np.sum(u[:, None] ** k * x, axis=0) for k in range(n)])
        low = np.empty((n, n))
        unrolled, generic = np.empty((n, 3)), np.empty((n, 3))
        _solve_hankel(moments, rhs, n, low, unrolled)
        _cholesky_solve(moments, rhs, n, low, generic)
        np.testing.assert_array_equal(unrolled, generic)
        gram = moments[np.add.outer(np.arange(n), np.arange(n))]
        np.testing.assert_allclose(unrolled, np.linalg.solve(gram, rhs), rtol=1e-8, atol=1e-10)
