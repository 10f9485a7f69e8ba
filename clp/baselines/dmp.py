"""DMP-based recognition with the phase variable (§II.A, eq. 1–4).

ẍ = K (g − x) − D ẋ + K f(s),  s = exp(−α (t − t0) / T),  α = −ln s_f

One f(s) per action, learned from every demonstration in its goal-centred
frame with normalised Gaussian basis functions and ridge regression (the
paper's "regression in the cited work"). Each demonstration's phase uses its
own duration. For recognition the DMP is given what it needs and a CLP does
not: the true start time t0 of the observed movement and, as duration T, the
training set's mean duration of the action. Errors and the Υ rule are the
CLP recognizer's (``clp.recognition``), so decisions are comparable.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from clp.baselines._causal import causal_samples, forward_fill
from clp.evaluation import Condition, Trace, apply_condition, movement_bounds
from clp.learning import Demonstration, ModelSet, demonstration
from clp.primitive import PrimitiveConfig
from clp.recognition import RecognitionConfig
from clp.recordings import Recording

Array = NDArray[np.float64]


@dataclass(frozen=True)
class DMPConfig:
    """Parameters of the phase-based DMP."""

    n_basis: int = 30
    """Gaussian basis functions over the phase."""
    final_phase: float = 0.01
    """s_f: phase at the end of the demonstrated duration."""
    ridge: float = 1e-6
    """Ridge regularisation of the weights (relative to the Gram matrix trace)."""
    horizon_s: float = 6.0
    """Length of the simulated trajectory (s)."""

    def __post_init__(self) -> None:
        if self.n_basis < 2:
            raise ValueError(f"n_basis must be >= 2, got {self.n_basis}")
        if not 0 < self.final_phase < 1:
            raise ValueError(f"final_phase must be in (0, 1), got {self.final_phase}")
        if not self.ridge >= 0:
            raise ValueError(f"ridge must be >= 0, got {self.ridge}")
        if not self.horizon_s > 0:
            raise ValueError(f"horizon_s must be > 0, got {self.horizon_s}")


@dataclass(frozen=True)
class PhaseDMP:
    """A learned f(s) for one action."""

    weights: Array
    """Shape (n_basis, d)."""
    centres: Array
    """Basis centres in phase, shape (n_basis,)."""
    widths: Array
    """Basis widths h_i of exp(−h_i (s − c_i)²), shape (n_basis,)."""
    alpha: float
    """Decay rate α = −ln s_f of the phase over one duration."""
    duration: float
    """Mean training duration T (s)."""
    goal_offset: Array
    """Goal relative to the acted object, shape (d,)."""

    def phase(self, t: ArrayLike) -> Array:
        """s = exp(−α t / T) for times t since the start (eq. 4)."""
        return np.exp(-self.alpha * np.asarray(t, dtype=float) / self.duration)

    def forcing(self, s: ArrayLike) -> Array:
        """f(s) = Σ ψ_i w_i / Σ ψ_i · s, shape (n, d) for phases of shape (n,)."""
        s = np.asarray(s, dtype=float)
        return _features(s, self.centres, self.widths) @ self.weights


def _features(s: Array, centres: Array, widths: Array) -> Array:
    psi = np.exp(-widths * (s[:, None] - centres) ** 2)
    return psi / np.maximum(psi.sum(axis=1, keepdims=True), 1e-300) * s[:, None]


def _basis(n: int, alpha: float) -> tuple[Array, Array]:
    centres = np.exp(-alpha * np.linspace(0, 1, n))
    gaps = np.abs(np.diff(centres))
    widths = 1.0 / np.append(gaps, gaps[-1]) ** 2
    return centres, widths


def fit_phase_dmp(
    demos: Sequence[Demonstration], goal_offset: Array, K: float, D: float, config: DMPConfig
) -> PhaseDMP:
    """Learn one action's f(s) from its demonstrations (goal-centred, eq. 1).

    With the goal at the origin, eq. 1 gives f = (ẍ + K x + D ẋ) / K.
    """
    if not demos:
        raise ValueError("no demonstrations to learn from")
    alpha = -np.log(config.final_phase)
    centres, widths = _basis(config.n_basis, alpha)
    rows, targets = [], []
    for d in demos:
        s = np.exp(-alpha * d.t / max(d.duration, 1e-6))
        rows.append(_features(s, centres, widths))
        targets.append((d.a + K * d.x + D * d.v) / K)
    a = np.concatenate(rows)
    b = np.concatenate(targets)
    gram = a.T @ a
    reg = config.ridge * np.trace(gram) / len(gram) + 1e-12
    weights = np.linalg.solve(gram + reg * np.eye(len(gram)), a.T @ b)
    return PhaseDMP(
        weights=weights,
        centres=centres,
        widths=widths,
        alpha=float(alpha),
        duration=float(np.mean([d.duration for d in demos])),
        goal_offset=np.asarray(goal_offset, dtype=float),
    )


def dmp_rollout(
    models: Sequence[PhaseDMP],
    goals: Array,
    x0: Array,
    v0: Array,
    elapsed: float,
    n_steps: int,
    primitive: PrimitiveConfig,
) -> Array:
    """Simulate a batch of DMPs from (x0, v0) with semi-implicit Euler (as CLPs).

    Args:
        models: the DMP of each system, length n.
        goals: shape (n, d).
        x0, v0: shape (d,) or (n, d).
        elapsed: time (s) since the movement's start at step 0 (sets the phase).
        n_steps: steps of ``primitive.dt``.

    Returns:
        positions, shape (n_steps + 1, n, d); index 0 is x0.
    """
    goals = np.asarray(goals, dtype=float)
    n, d = goals.shape
    times = elapsed + primitive.dt * np.arange(n_steps)
    forcing = np.stack([m.forcing(m.phase(times)) for m in models], axis=1)  # (steps, n, d)
    x = np.broadcast_to(np.asarray(x0, dtype=float), (n, d)).copy()
    v = np.broadcast_to(np.asarray(v0, dtype=float), (n, d)).copy()
    return _integrate(goals, x, v, forcing, primitive.K, primitive.D, primitive.dt)


@njit(cache=True)
def _integrate(goals, x, v, forcing, K, D, dt):  # pragma: no cover - compiled
    n_steps, n, d = forcing.shape
    out = np.empty((n_steps + 1, n, d))
    out[0] = x
    for k in range(n_steps):
        for i in range(n):
            for c in range(d):
                acc = K * (goals[i, c] - x[i, c]) - D * v[i, c] + K * forcing[k, i, c]
                v[i, c] += acc * dt
                x[i, c] += v[i, c] * dt
        out[k + 1] = x
    return out


@dataclass(frozen=True)
class DMPModelSet:
    """One phase DMP per action, learned from the same data as a CLP model set."""

    models: Mapping[str, PhaseDMP]
    clp: ModelSet = field(repr=False)
    """The CLP model set whose preprocessing, objects and normalisation are shared."""
    config: DMPConfig = field(default_factory=DMPConfig)


def train_dmp(
    model_set: ModelSet, recordings: Sequence[Recording], config: DMPConfig | None = None
) -> DMPModelSet:
    """Learn DMPs on the training recordings, reusing the CLP set's preprocessing and offsets."""
    config = config or DMPConfig()
    demos = [demonstration(r, model_set.onset_speed, model_set.smoothing) for r in recordings]
    models = {}
    for a in model_set.actions:
        mine = [d for d in demos if d.action == a]
        if not mine:
            raise ValueError(f"no training recordings of action {a!r}")
        models[a] = fit_phase_dmp(
            mine, model_set.goal_offset(a), model_set.primitive.K, model_set.primitive.D, config
        )
    return DMPModelSet(models, model_set, config)


def dmp_trace(
    dmps: DMPModelSet,
    rec: Recording,
    condition: Condition = Condition(),
    config: RecognitionConfig | None = None,
    bounds: tuple[float, float] | None = None,
) -> Trace:
    """Recognize a recording with the DMPs: same errors and decision rule as CLPs.

    The simulation of every hypothesis starts at the first causal estimate at
    or after the true onset, with the phase already run for the time since
    the onset (under occlusion at the beginning the DMP still knows t0).

    Args:
        bounds: the recording's (onset, end) by :func:`movement_bounds`, if known.
    """
    config = config or RecognitionConfig()
    ms = dmps.clp
    objects = {o: rec.object_position(o) for o in ms.objects}
    bounds = bounds or movement_bounds(rec.t, rec.wrist, ms)
    t, x, (onset, end) = apply_condition(rec.t, rec.wrist, bounds, condition)
    hyps = [(a, o) for a in ms.actions for o in ms.objects]
    errors = np.zeros((len(t), len(hyps)))
    obs = causal_samples(t, x, ms.smoothing)
    after = np.flatnonzero(obs.t >= onset - 1e-9)
    if len(after):
        first = after[0]
        start = obs.t[first]
        dt = ms.primitive.dt
        n_steps = int(np.ceil(dmps.config.horizon_s / dt))
        steps = np.minimum(np.round((obs.t[first:] - start) / dt).astype(int), n_steps)
        roll = dmp_rollout(
            [dmps.models[a] for a, _ in hyps],
            np.stack([objects[o] + dmps.models[a].goal_offset for a, o in hyps]),
            obs.x[first],
            obs.v[first],
            start - onset,
            int(steps.max()),
            ms.primitive,
        )
        dist = np.linalg.norm(roll[steps] - obs.x[first:, None, :], axis=2)
        weights = obs.weights[first:].copy()
        weights[0] = 0.0
        scale = ms.length_scale * config.error_time_constant
        cumulative = np.cumsum(weights[:, None] * dist / scale, axis=0)
        errors = forward_fill(len(t), obs.rows[first:], cumulative)
    return Trace(rec.name, f"{rec.action}({rec.object})", t.copy(), errors, onset, end)
