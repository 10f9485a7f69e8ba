"""The Closed Loop Primitive's dynamics (eq. 5–10 of the paper).

    ẍ = K (g − x) − D ẋ + w_f K f(z),   z = [x − g, ẋ]                  (eq. 5, 6)
    w_f = exp(−∫ h(ṙ) dt),  h(ṙ) = p0 exp(p1 exp(p2 ṙ))                 (eq. 7, 8)
    ṙ = ẋ · (x − g) / ‖x − g‖                                           (eq. 9)

The state is goal-centred (``z = [x − g, ẋ]``) so one forcing term serves every
goal. Everything here works for any number of spatial dimensions and, where
it says so, for a batch of independent systems (leading axis).

Convergence: h(0) > 0, so w_f decays at least at rate h(0) whenever the system
is not moving towards the goal, and faster when it moves away from it; the
forcing term is also multiplied by a *support* in [0, 1] given by the function
approximator (1 where it has seen data, 0 far away), so outside the
demonstrations the primitive is the critically damped spring K, D to g.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

#: A forcing term: maps goal-centred states z, shape (n, 2·d), to
#: (f, support) with f of shape (n, d) and support of shape (n,) in [0, 1].
Forcing = Callable[[Array], tuple[Array, Array]]


@dataclass(frozen=True)
class PrimitiveConfig:
    """Parameters of the transformation system and of the weighting factor.

    The paper leaves K, D, p0, p1, p2 open; the defaults are justified per field.
    They are written for a 1-s reach: learning scales the time constants by the
    data's time scale (:meth:`time_scaled`, ``clp.learning.prepare``).
    """

    K: float = 25.0
    """Stiffness (1/s²). ω = 5 rad/s: the spring alone settles a reach in ~1 s,
    the time scale of a human reach (same K as the LWPR reach benchmark)."""
    D: float = 10.0
    """Damping (1/s). 2√K: critically damped, so the spring never overshoots g."""
    p0: float = 5.0
    """Upper asymptote of h (1/s): moving away from g steadily removes the
    forcing term with a 0.2-s time constant."""
    p1: float = -3.9
    """Gompertz displacement. h(0) = p0·e^{p1} ≈ 0.1/s: a system at rest (or
    moving tangentially) loses its forcing term with a 10-s time constant, so a
    false fixed point cannot hold it forever, while human reaches (which
    barely move away from their goal) keep w_f above ~0.85 (measured on the
    paper-protocol set)."""
    p2: float = -3.45
    """Gompertz growth rate, in s per length scale (h takes ṙ/ℓ). Negative so
    that h rises with ṙ; h = p0/2 at ṙ = ℓ/2 per second (0.2 m/s for ℓ = 0.4 m)."""
    dt: float = 0.01
    """Integration step (s): the paper's 100-Hz loop."""
    length_scale: float = 0.4
    """ℓ (m): the reach amplitude that p2 and goal_radius refer to. Learning sets
    it from the data (median onset-to-goal distance), which makes the whole
    primitive invariant to the length unit (mm or m)."""
    goal_radius: float = 0.0025
    """ε, in units of ℓ, in ṙ = ẋ·(x − g)/√(‖x − g‖² + ε²): keeps eq. 9 finite
    at the goal (1 mm for ℓ = 0.4 m)."""
    wf_min: float = 0.02
    """Smallest w_f that eq. 10 divides by; samples below it carry no
    information about f (their w_f·f is ~0) and are left out of learning."""

    def time_scaled(self, scale: float) -> PrimitiveConfig:
        """The same dynamics for movements ``scale`` times as long: K/s², D/s, p0/s and
        p2·s (the defaults are written for a 1-s reach), so that x(t/s) of a solution
        is a solution; dt, the control period, is kept."""
        return replace(
            self, K=self.K / scale**2, D=self.D / scale, p0=self.p0 / scale, p2=self.p2 * scale
        )

    def __post_init__(self) -> None:
        if not self.K > 0:
            raise ValueError(f"K must be > 0, got {self.K}")
        if not self.D > 0:
            raise ValueError(f"D must be > 0, got {self.D}")
        if not self.p0 > 0:
            raise ValueError(f"p0 must be > 0, got {self.p0}")
        if not self.p1 < 0:
            raise ValueError(f"p1 must be < 0, got {self.p1}")
        if not self.p2 < 0:
            raise ValueError(f"p2 must be < 0 (h increasing in ṙ), got {self.p2}")
        if not self.dt > 0:
            raise ValueError(f"dt must be > 0, got {self.dt}")
        if not self.length_scale > 0:
            raise ValueError(f"length_scale must be > 0, got {self.length_scale}")
        if not self.goal_radius > 0:
            raise ValueError(f"goal_radius must be > 0, got {self.goal_radius}")
        if not 0 < self.wf_min < 1:
            raise ValueError(f"wf_min must be in (0, 1), got {self.wf_min}")


def radial_velocity(x: Array, v: Array, g: Array, goal_radius: float) -> Array:
    """ṙ, the rate of change of the distance to the goal (eq. 9), made finite at g.

    Args:
        x: positions, shape (..., d).
        v: velocities, shape (..., d).
        g: goal, shape (d,) or (..., d).
        goal_radius: ε of the regularised norm, in the units of x.

    Returns:
        ṙ, shape (...,).
    """
    e = np.asarray(x) - np.asarray(g)
    return np.sum(np.asarray(v) * e, axis=-1) / np.sqrt(np.sum(e * e, axis=-1) + goal_radius**2)


def penalty_rate(rdot: Array | float, config: PrimitiveConfig) -> Array:
    """The instantaneous penalty h(ṙ) = p0 exp(p1 exp(p2 ṙ/ℓ)) of eq. 8 (1/s)."""
    # Clip the inner exponent: far negative ṙ would overflow exp(p2 ṙ); h is ~0 there.
    scaled = config.p2 * np.asarray(rdot, dtype=float) / config.length_scale
    inner = np.exp(np.minimum(scaled, 50.0))
    return config.p0 * np.exp(config.p1 * inner)


def weighting_factor(t: Array, x: Array, v: Array, g: Array, config: PrimitiveConfig) -> Array:
    """w_f(t) along an observed trajectory (eq. 7), trapezoidal ∫h dt from t[0].

    Args:
        t: time stamps, shape (n,).
        x: positions, shape (n, d).
        v: velocities, shape (n, d).
        g: goal, shape (d,).

    Returns:
        w_f, shape (n,), with w_f[0] = 1, non-increasing.
    """
    h = penalty_rate(radial_velocity(x, v, g, config.goal_radius * config.length_scale), config)
    integral = np.concatenate([[0.0], np.cumsum(0.5 * (h[1:] + h[:-1]) * np.diff(t))])
    return np.exp(-integral)


def acceleration(
    x: Array, v: Array, g: Array, wf: Array | float, f: Array, config: PrimitiveConfig
) -> Array:
    """ẍ of eq. 5 for positions x, velocities v and forcing values f, shape (..., d)."""
    wf = np.asarray(wf, dtype=float)[..., None] if np.ndim(wf) else wf
    return config.K * (g - x) - config.D * v + wf * config.K * f


def forcing_targets(
    x: Array, v: Array, a: Array, g: Array, wf: Array, config: PrimitiveConfig
) -> Array:
    """The forcing term observed in a demonstration (eq. 10).

    f = K⁻¹ [ẍ − K (g − x) + D ẋ] / w_f, with w_f floored at ``config.wf_min``.

    Args:
        x, v, a: positions, velocities, accelerations, shape (n, d).
        g: goal, shape (d,).
        wf: weighting factor along the demonstration, shape (n,).

    Returns:
        f, shape (n, d).
    """
    spring = a - config.K * (g - x) + config.D * v
    return spring / (config.K * np.maximum(wf, config.wf_min)[:, None])


def goal_centred_state(x: Array, v: Array, g: Array) -> Array:
    """z = [x − g, ẋ] (eq. 6), shape (..., 2·d)."""
    return np.concatenate([np.asarray(x) - g, np.asarray(v)], axis=-1)


def no_forcing(z: Array) -> tuple[Array, Array]:
    """f ≡ 0: the primitive reduces to a damped spring to g."""
    d = z.shape[-1] // 2
    return np.zeros((*z.shape[:-1], d)), np.zeros(z.shape[:-1])


@dataclass
class PrimitiveState:
    """State of a batch of primitives: positions, velocities and ∫h dt.

    Attributes:
        x: positions, shape (n, d).
        v: velocities, shape (n, d).
        g: goals, shape (n, d).
        penalty_integral: ∫h dt, shape (n,); w_f = exp(−penalty_integral).
    """

    x: Array
    v: Array
    g: Array
    penalty_integral: Array = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self) -> None:
        self.x = np.atleast_2d(np.asarray(self.x, dtype=float)).copy()
        self.v = np.atleast_2d(np.asarray(self.v, dtype=float)).copy()
        self.g = np.broadcast_to(np.asarray(self.g, dtype=float), self.x.shape).copy()
        if self.penalty_integral.size == 0:
            self.penalty_integral = np.zeros(self.x.shape[0])
        if self.x.shape != self.v.shape:
            raise ValueError(f"x has shape {self.x.shape} but v has shape {self.v.shape}")

    @property
    def wf(self) -> Array:
        """The weighting factor w_f = exp(−∫h dt), shape (n,)."""
        return np.exp(-self.penalty_integral)


def step(
    state: PrimitiveState, forcing: Forcing, config: PrimitiveConfig, dt: float | None = None
) -> Array:
    """Advance a batch of primitives by one step of semi-implicit Euler (in place).

    w_f is updated with the penalty at the current state before the velocity
    and position; the returned acceleration is the one applied.

    Returns:
        ẍ applied during the step, shape (n, d).
    """
    dt = config.dt if dt is None else dt
    f, support = forcing(goal_centred_state(state.x, state.v, state.g))
    rdot = radial_velocity(state.x, state.v, state.g, config.goal_radius * config.length_scale)
    a = acceleration(state.x, state.v, state.g, state.wf * support, f, config)
    state.penalty_integral = state.penalty_integral + penalty_rate(rdot, config) * dt
    state.v = state.v + a * dt
    state.x = state.x + state.v * dt
    return a


def rollout(
    x0: Array,
    v0: Array,
    g: Array,
    forcing: Forcing,
    config: PrimitiveConfig,
    n_steps: int,
) -> tuple[Array, Array, Array]:
    """Simulate a batch of primitives forward ("mental simulation").

    Args:
        x0, v0: initial positions and velocities, shape (n, d) or (d,).
        g: goals, shape (n, d) or (d,).
        forcing: the forcing term, see :data:`Forcing`.
        n_steps: number of steps of ``config.dt``.

    Returns:
        (x, v, w_f) with shapes (n_steps + 1, n, d), (n_steps + 1, n, d),
        (n_steps + 1, n); index 0 is the initial state.
    """
    state = PrimitiveState(x0, v0, g)
    n, d = state.x.shape
    xs = np.empty((n_steps + 1, n, d))
    vs = np.empty((n_steps + 1, n, d))
    ws = np.empty((n_steps + 1, n))
    xs[0], vs[0], ws[0] = state.x, state.v, state.wf
    for k in range(1, n_steps + 1):
        step(state, forcing, config)
        xs[k], vs[k], ws[k] = state.x, state.v, state.wf
    return xs, vs, ws


class Generator:
    """Closed-loop generation: the primitive driven by measured states.

    Each call to :meth:`acceleration` takes the measured hand state (closing
    the loop, §VII) and returns the commanded acceleration; w_f integrates the
    penalty of the measured radial velocity.
    """

    def __init__(self, goal: Array, forcing: Forcing, config: PrimitiveConfig) -> None:
        self.goal = np.asarray(goal, dtype=float).copy()
        self.forcing = forcing
        self.config = config
        self.penalty_integral = 0.0

    @property
    def wf(self) -> float:
        """Current weighting factor."""
        return float(np.exp(-self.penalty_integral))

    def acceleration(self, x: Array, v: Array, dt: float | None = None) -> Array:
        """Commanded ẍ for measured position x and velocity v, shape (d,)."""
        dt = self.config.dt if dt is None else dt
        x = np.asarray(x, dtype=float)
        v = np.asarray(v, dtype=float)
        f, support = self.forcing(goal_centred_state(x, v, self.goal)[None])
        rdot = float(
            radial_velocity(x, v, self.goal, self.config.goal_radius * self.config.length_scale)
        )
        a = acceleration(x, v, self.goal, self.wf * float(support[0]), f[0], self.config)
        self.penalty_integral += float(penalty_rate(rdot, self.config)) * dt
        return a
