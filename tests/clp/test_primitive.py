"""The CLP dynamics against closed forms and invariants (eq. 5–10)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from clp.primitive import (
    Generator,
    PrimitiveConfig,
    acceleration,
    forcing_targets,
    no_forcing,
    penalty_rate,
    radial_velocity,
    rollout,
    weighting_factor,
)
from tests.helpers import assert_close

coords = st.floats(-0.6, 0.6, allow_nan=False)
vecs3 = st.tuples(coords, coords, coords).map(np.array)


def bounded_forcing(gain: float):
    """A smooth, bounded, non-trivial forcing term with full support."""

    def forcing(z):
        d = z.shape[-1] // 2
        f = gain * np.tanh(3 * z[:, d:] + np.roll(z[:, :d], 1, axis=1))
        return f, np.ones(z.shape[0])

    return forcing


def test_zero_forcing_is_the_critically_damped_spring():
    cfg = PrimitiveConfig(dt=1e-4)
    x0, v0, g = np.array([0.3, -0.2]), np.array([0.5, 0.1]), np.array([0.05, 0.02])
    xs, _, _ = rollout(x0, v0, g, no_forcing, cfg, n_steps=20000)
    t = np.arange(20001) * cfg.dt
    w = np.sqrt(cfg.K)
    e0 = x0 - g
    closed = g + (e0 + (v0 + w * e0) * t[:, None]) * np.exp(-w * t)[:, None]
    assert_close(xs[:, 0], closed, atol=2e-4)


@settings(max_examples=25, deadline=None)
@given(x0=vecs3, v0=vecs3, g=vecs3, gain=st.floats(0.0, 0.5))
def test_any_rollout_converges_and_wf_never_increases(x0, v0, g, gain):
    cfg = PrimitiveConfig()
    xs, vs, wf = rollout(x0, v0, g, bounded_forcing(gain), cfg, n_steps=3000)
    assert np.all(np.isfinite(xs))
    assert np.all(np.diff(wf[:, 0]) <= 0)
    assert np.linalg.norm(xs[-1, 0] - g) < 0.01
    assert np.all(np.linalg.norm(xs[-200:, 0] - g, axis=1) < 0.01)


@settings(max_examples=20, deadline=None)
@given(x0=vecs3, g=vecs3, shift=vecs3)
def test_shifting_the_goal_shifts_the_rollout(x0, g, shift):
    cfg = PrimitiveConfig()
    v0 = np.array([0.2, -0.1, 0.3])
    a, _, _ = rollout(x0, v0, g, bounded_forcing(0.3), cfg, 150)
    b, _, _ = rollout(x0 + shift, v0, g + shift, bounded_forcing(0.3), cfg, 150)
    assert_close(b, a + shift, atol=1e-9)


def test_eq10_inverts_eq5():
    cfg = PrimitiveConfig()
    rng = np.random.default_rng(0)
    x, v, f = rng.normal(size=(3, 50, 3))
    g = rng.normal(size=3)
    wf = rng.uniform(cfg.wf_min, 1, size=50)
    a = acceleration(x, v, g, wf, f, cfg)
    assert_close(forcing_targets(x, v, a, g, wf, cfg), f, atol=1e-12)


def test_radial_velocity_sign_and_finiteness_at_goal():
    g = np.zeros(3)
    assert radial_velocity(np.array([1.0, 0, 0]), np.array([-2.0, 0, 0]), g, 1e-3) < 0
    assert radial_velocity(np.array([1.0, 0, 0]), np.array([2.0, 0, 0]), g, 1e-3) > 0
    assert radial_velocity(g, np.array([1.0, 1.0, 1.0]), g, 1e-3) == 0.0


def test_penalty_is_increasing_and_bounded():
    cfg = PrimitiveConfig()
    rdot = np.linspace(-5, 5, 1001)
    h = penalty_rate(rdot, cfg)
    assert np.all(np.diff(h) >= 0)
    assert np.all((h >= 0) & (h <= cfg.p0))
    assert penalty_rate(0.0, cfg) == pytest.approx(cfg.p0 * np.exp(cfg.p1))


def test_weighting_factor_starts_at_one_and_decays():
    cfg = PrimitiveConfig()
    t = np.linspace(0, 2, 201)
    x = np.stack([np.cos(3 * t), np.sin(3 * t), t], axis=1)
    v = np.gradient(x, t, axis=0)
    wf = weighting_factor(t, x, v, np.zeros(3), cfg)
    assert wf[0] == 1.0
    assert np.all(np.diff(wf) <= 0)


def test_generator_matches_rollout_when_fed_its_own_state():
    cfg = PrimitiveConfig()
    forcing = bounded_forcing(0.3)
    x0, v0, g = np.array([0.4, 0.1, 0.2]), np.zeros(3), np.array([0.0, -0.1, 0.0])
    xs, vs, _ = rollout(x0, v0, g, forcing, cfg, 100)
    gen = Generator(g, forcing, cfg)
    x, v = x0.copy(), v0.copy()
    for _ in range(100):
        v = v + gen.acceleration(x, v) * cfg.dt
        x = x + v * cfg.dt
    assert_close(x, xs[-1, 0], atol=1e-12)


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("K", 0.0, "K must be > 0"),
        ("p1", 1.0, "p1 must be < 0"),
        ("p2", 1.0, "p2 must be < 0"),
        ("wf_min", 1.5, "wf_min must be in (0, 1)"),
    ],
)
def test_config_validation(field, value, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        PrimitiveConfig(**{field: value})


def test_time_scaled_dynamics_replay_the_same_path_slower():
    """K/s², D/s, p0/s, p2·s: with f ≡ 0, the rollout from (x0, v0/s) is x(t/s)."""
    cfg = PrimitiveConfig(dt=0.001)
    slow = cfg.time_scaled(2.0)
    assert (slow.K, slow.D, slow.p0, slow.p2) == (cfg.K / 4, cfg.D / 2, cfg.p0 / 2, cfg.p2 * 2)
    x0, v0, g = np.array([0.3, -0.1, 0.2]), np.array([0.2, 0.1, 0.0]), np.zeros(3)
    fast_path, _, _ = rollout(x0, v0, g, no_forcing, cfg, 1000)
    slow_path, _, _ = rollout(x0, v0 / 2, g, no_forcing, slow, 2000)
    assert_close(slow_path[::2], fast_path, atol=2e-3)
