"""The phase DMP baseline's dynamics against closed forms and an independent ODE solver."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.polynomial import Polynomial
from scipy.integrate import solve_ivp

from clp.baselines.dmp import (
    DMPConfig,
    PhaseDMP,
    _semi_implicit_euler,
    dmp_rollout,
    fit_phase_dmp,
    semi_implicit_euler,
)
from clp.learning import Demonstration
from clp.primitive import PrimitiveConfig
from tests.helpers import assert_close

K, D = 25.0, 10.0  # critically damped: D = 2√K
#: σ(u) = 10u³ − 15u⁴ + 6u⁵, the minimum-jerk profile (zero velocity and acceleration at both ends).
SIGMA = Polynomial([0, 0, 0, 10, -15, 6])


def curved_demo(x0, bulge, duration: float, rate: float = 1000.0) -> Demonstration:
    """A goal-centred reach from x0 to 0 bulging by ``bulge`` at mid-way, with exact derivatives.

    x(u) = x0 (1 − σ(u)) + 4 bulge σ(u) (1 − σ(u)), u = t / duration.
    """
    x0, bulge = np.asarray(x0, dtype=float), np.asarray(bulge, dtype=float)
    u = np.arange(0.0, duration + 0.5 / rate, 1.0 / rate) / duration
    paths = [x0[c] * (1 - SIGMA) + 4 * bulge[c] * SIGMA * (1 - SIGMA) for c in range(len(x0))]

    def at(order: int):
        return np.stack([p.deriv(order)(u) if order else p(u) for p in paths], 1) / duration**order

    return Demonstration("reach", "o", u * duration, at(0), at(1), at(2), np.zeros(len(x0)))


def random_dmp(rng, d: int, duration: float, n_basis: int = 12) -> PhaseDMP:
    centres = np.sort(rng.uniform(0.01, 1.0, n_basis))
    return PhaseDMP(
        weights=rng.normal(0, 2, (n_basis, d)),
        centres=centres,
        widths=rng.uniform(20, 200, n_basis),
        alpha=float(-np.log(0.01)),
        duration=duration,
        goal_offset=np.zeros(d),
    )


def reference_solution(model, goal, x0, v0, elapsed, times, duration):
    """solve_ivp of τ² ẍ = K (g − x) − D τ ẋ + K (g − x0) f(s), f from its definition."""
    tau = duration / model.duration

    def forcing(t):
        s = np.exp(-model.alpha * (elapsed + t) / duration)
        psi = np.exp(-model.widths * (s - model.centres) ** 2)
        return psi @ model.weights / psi.sum() * s

    def rhs(t, y):
        x, v = y[: len(goal)], y[len(goal) :]
        acc = (K * (goal - x) - D * tau * v + K * (goal - x0) * forcing(t)) / tau**2
        return np.concatenate([v, acc])

    sol = solve_ivp(
        rhs, (0, times[-1]), np.concatenate([x0, v0]), t_eval=times, rtol=1e-11, atol=1e-13
    )
    return sol.y[: len(goal)].T


def test_without_forcing_the_rollout_is_the_critically_damped_spring():
    """f ≡ 0: x − g = (e0 + (ẋ0 + ω e0) t) e^{−ω t} with ω = √K / τ, for τ = 1 and 2."""
    model = PhaseDMP(np.zeros((5, 2)), np.linspace(0.01, 1, 5), np.ones(5), 4.6, 1.0, np.zeros(2))
    goal, x0, v0 = np.array([0.3, -0.2]), np.array([-0.1, 0.25]), np.array([0.4, 0.1])
    for duration in (1.0, 2.0):
        omega = np.sqrt(K) * model.duration / duration
        errors = []
        for dt in (1e-3, 1e-4):
            n = int(round(2.0 / dt))
            t = dt * np.arange(n + 1)[:, None]
            exact = goal + (x0 - goal + (v0 + omega * (x0 - goal)) * t) * np.exp(-omega * t)
            prim = PrimitiveConfig(K=K, D=D, dt=dt)
            x = dmp_rollout([model], goal[None], x0, v0, 0.3, n, prim, duration=duration)
            errors.append(np.abs(x[:, 0] - exact).max())
        # Semi-implicit Euler is first order: a tenth of the step, a tenth of the error.
        assert 9 < errors[0] / errors[1] < 11
        assert errors[1] < 1e-4  # m, on a 45-cm reach


def test_the_rollout_converges_to_an_independent_ode_solution():
    """Random f, τ ≠ 1 and a phase already run: semi-implicit Euler → solve_ivp, at first order."""
    rng = np.random.default_rng(3)
    model = random_dmp(rng, 3, duration=1.2)
    goal, x0, v0 = rng.normal(0, 0.3, 3), rng.normal(0, 0.3, 3), rng.normal(0, 0.3, 3)
    errors = []
    for dt in (2e-4, 1e-4):
        n = int(round(1.5 / dt))
        prim = PrimitiveConfig(K=K, D=D, dt=dt)
        x = dmp_rollout([model], goal[None], x0, v0, 0.2, n, prim, duration=0.9)[:, 0]
        ref = reference_solution(model, goal, x0, v0, 0.2, dt * np.arange(n + 1), 0.9)
        errors.append(np.abs(x - ref).max())
    assert 1.8 < errors[0] / errors[1] < 2.2  # halving the step halves the error
    assert errors[1] < 2e-4  # m, on a 72-cm reach


@pytest.mark.parametrize("seed", range(3))
def test_compiled_integrator_equals_its_numpy_reference(seed):
    rng = np.random.default_rng(seed)
    n, d, steps = 4, 3, 50
    goals, x0, v0 = (rng.normal(size=(n, d)) for _ in range(3))
    drive, tau = rng.normal(size=(steps, n, d)), rng.uniform(0.5, 2.0, n)
    expected = semi_implicit_euler(goals, x0, v0, drive, tau, K, D, 0.01)
    got = _semi_implicit_euler(goals, x0.copy(), v0.copy(), drive, tau, K, D, 0.01)
    assert_close(got, expected, atol=1e-12)


def test_one_demonstration_is_imitated_from_its_own_start():
    demo = curved_demo([0.3, -0.4, 0.1], [0.05, 0.08, -0.06], duration=1.1)
    model = fit_phase_dmp([demo], np.zeros(3), K, D, DMPConfig(n_basis=50))
    prim = PrimitiveConfig(K=K, D=D, dt=1e-3)
    x = dmp_rollout([model], np.zeros((1, 3)), demo.x[0], demo.v[0], 0.0, len(demo.t) - 1, prim)
    assert np.abs(x[:, 0] - demo.x).max() < 1e-3  # within 1 mm of a 50-cm reach
    # At the start f cancels the spring (f(1) ≈ −1): no pull towards anything.
    assert_close(model.forcing(np.array([1.0]))[0], -np.ones(3), atol=0.02)


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    scale=st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3),
)
def test_another_start_and_goal_scale_the_shape_per_dimension(seed, scale):
    """x' − x0' = k (x − x0) with k = (g' − x0') / (g − x0), ẋ0' = k ẋ0 (eq. 1 scaled by g − x0)."""
    rng = np.random.default_rng(seed)
    model = random_dmp(rng, 3, duration=1.0)
    k = np.asarray(scale)
    goal, x0, v0 = rng.normal(0, 0.3, 3), rng.normal(0, 0.3, 3), rng.normal(0, 0.2, 3)
    x0_new = rng.normal(0, 0.3, 3)
    goal_new = x0_new + k * (goal - x0)
    prim = PrimitiveConfig(K=K, D=D, dt=0.01)
    x = dmp_rollout([model], goal[None], x0, v0, 0.1, 150, prim)[:, 0]
    y = dmp_rollout([model], goal_new[None], x0_new, k * v0, 0.1, 150, prim)[:, 0]
    assert_close(y - x0_new, k * (x - x0), atol=1e-12)


def test_a_dimension_without_net_displacement_neither_blows_up_nor_weighs():
    """A demonstration ending at its start height (g − x0 = 0 there) adds nothing to that f."""
    arc = curved_demo([0.3, 0.0, -0.2], [0.0, 0.1, 0.0], duration=1.0)
    rise = curved_demo([0.2, -0.3, -0.1], [0.02, 0.05, 0.0], duration=1.0)
    both = fit_phase_dmp([arc, rise], np.zeros(3), K, D, DMPConfig())
    alone = fit_phase_dmp([rise], np.zeros(3), K, D, DMPConfig())
    assert np.all(np.isfinite(both.weights))
    assert_close(both.weights[:, 1], alone.weights[:, 1], atol=1e-9)
    # No demonstration moves along a dimension: its f is 0.
    flat = fit_phase_dmp([arc], np.zeros(3), K, D, DMPConfig())
    assert np.all(flat.weights[:, 1] == 0)
    # A goal level with the start, from rest, keeps the rollout level along it.
    prim = PrimitiveConfig(K=K, D=D, dt=0.01)
    goal, x0 = np.array([[0.0, 0.1, 0.0]]), np.array([0.2, 0.1, -0.1])
    x = dmp_rollout([both], goal, x0, np.zeros(3), 0.0, 200, prim)
    assert np.all(x[:, 0, 1] == 0.1)


def test_time_scaled_demonstrations_are_one_dmp_run_at_their_tempo():
    """The same path in 0.8 s and 1.6 s: run with either duration, the DMP follows that demo."""
    fast = curved_demo([0.3, -0.4], [0.05, 0.08], duration=0.8)
    slow = curved_demo([0.3, -0.4], [0.05, 0.08], duration=1.6)
    model = fit_phase_dmp([fast, slow], np.zeros(2), K, D, DMPConfig(n_basis=50))
    assert model.duration == pytest.approx(1.2)
    prim = PrimitiveConfig(K=K, D=D, dt=1e-3)
    for demo in (fast, slow):
        x = dmp_rollout(
            [model], np.zeros((1, 2)), demo.x[0], demo.v[0], 0.0, len(demo.t) - 1, prim,
            duration=demo.duration,
        )  # fmt: skip
        assert np.abs(x[:, 0] - demo.x).max() < 1e-3


def test_twice_the_duration_runs_the_same_path_at_half_the_tempo():
    """Duration 2T from ẋ0 / 2: x_2T(t) = x_T(t / 2) (checked at the shared time stamps)."""
    rng = np.random.default_rng(7)
    model = random_dmp(rng, 2, duration=1.0)
    goal, x0, v0 = np.array([0.3, 0.1]), np.array([-0.2, 0.2]), np.array([0.2, -0.1])
    prim = PrimitiveConfig(K=K, D=D, dt=1e-4)
    x1 = dmp_rollout([model], goal[None], x0, v0, 0.0, 10_000, prim, duration=1.0)[:, 0]
    x2 = dmp_rollout([model], goal[None], x0, v0 / 2, 0.0, 20_000, prim, duration=2.0)[:, 0]
    assert np.abs(x2[::2] - x1).max() < 1e-4
