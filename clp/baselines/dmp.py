"""DMP-based recognition with the phase variable (§II.A, eq. 1–4).

ẍ = K (g − x) − D ẋ + K f(s),  s = exp(−α (t − t0) / T),  α = −ln s_f

One f(s) per action, learned from every demonstration in its goal-centred
frame with normalised Gaussian basis functions and ridge regression (the
paper's "regression in the cited work"). Each demonstration's phase uses its
own duration. For recognition the DMP is given what it needs and a CLP does
not: the true start time t0 of the observed movement and, as duration T, the
training set's mean duration of the action.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from clp.evaluation import Condition, Trace, apply_condition, movement_bounds
from clp.learning import Demonstration, ModelSet, demonstration
from clp.preprocess import CausalEstimator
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


@dataclass(frozen=True)
class PhaseDMP:
    """A learned f(s) for one action."""

    weights: Array
    """Shape (n_basis, d)."""
    centres: Array
    widths: Array
    alpha: float
    duration: float
    """Mean training duration T (s)."""
    goal_offset: Array

    def forcing(self, s: Array) -> Array:
        """f(s), shape (n, d) for phases of shape (n,)."""
        psi = np.exp(-self.widths * (np.asarray(s)[:, None] - self.centres) ** 2)
        return (psi / psi.sum(axis=1, keepdims=True)) @ self.weights * np.asarray(s)[:, None]


def _basis(n: int, alpha: float) -> tuple[Array, Array]:
    centres = np.exp(-alpha * np.linspace(0, 1, n))
    gaps = np.diff(centres)
    widths = 1.0 / np.append(gaps, gaps[-1]) ** 2
    return centres, widths


def fit_phase_dmp(
    demos: Sequence[Demonstration], goal_offset: Array, K: float, D: float, config: DMPConfig
) -> PhaseDMP:
    """Learn one action's f(s) from its demonstrations (goal-centred, eq. 1)."""
    alpha = -np.log(config.final_phase)
    centres, widths = _basis(config.n_basis, alpha)
    rows, targets = [], []
    for d in demos:
        s = np.exp(-alpha * d.t / max(d.duration, 1e-6))
        psi = np.exp(-widths * (s[:, None] - centres) ** 2)
        rows.append(psi / psi.sum(axis=1, keepdims=True) * s[:, None])
        targets.append((d.a + K * d.x + D * d.v) / K)  # goal at the origin: g − x = −x
    a = np.concatenate(rows)
    b = np.concatenate(targets)
    gram = a.T @ a
    reg = config.ridge * np.trace(gram) / len(gram)
    weights = np.linalg.solve(gram + reg * np.eye(len(gram)), a.T @ b)
    return PhaseDMP(
        weights=weights,
        centres=centres,
        widths=widths,
        alpha=float(alpha),
        duration=float(np.mean([d.duration for d in demos])),
        goal_offset=np.asarray(goal_offset, dtype=float),
    )


@dataclass(frozen=True)
class DMPModelSet:
    """One phase DMP per action, learned from the same data as a CLP model set."""

    models: Mapping[str, PhaseDMP]
    clp: ModelSet = field(repr=False)
    """The CLP model set whose preprocessing, objects and normalisation are shared."""
    config: DMPConfig = field(default_factory=DMPConfig)


def train_dmp(
    model_set: ModelSet, recordings: Sequence[Recording], config: DMPConfig | None = None
):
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


def _rollouts(dmps: DMPModelSet, goals: Array, actions: Sequence[str], x0, v0, phase0: float):
    """Simulate every hypothesis from (x0, v0), the phase starting at ``phase0`` seconds."""
    prim = dmps.clp.primitive
    n_steps = int(np.ceil(dmps.config.horizon_s / prim.dt))
    n = len(actions)
    x = np.tile(x0, (n, 1))
    v = np.tile(v0, (n, 1))
    out = np.empty((n_steps + 1, n, x.shape[1]))
    out[0] = x
    for k in range(1, n_steps + 1):
        t = phase0 + (k - 1) * prim.dt
        f = np.empty_like(x)
        for i, a in enumerate(actions):
            m = dmps.models[a]
            f[i] = m.forcing(np.array([np.exp(-m.alpha * t / m.duration)]))[0]
        acc = prim.K * (goals - x) - prim.D * v + prim.K * f
        v = v + acc * prim.dt
        x = x + v * prim.dt
        out[k] = x
    return out


def dmp_trace(
    dmps: DMPModelSet,
    rec: Recording,
    condition: Condition = Condition(),
    *,
    error_time_constant: float = 0.004,
) -> Trace:
    """Recognize a recording with the DMPs: same errors and decision rule as CLPs."""
    ms = dmps.clp
    objects = {o: rec.object_position(o) for o in ms.objects}
    bounds = movement_bounds(rec.t, rec.wrist, ms)
    t, x, (onset, end) = apply_condition(rec.t, rec.wrist, bounds, condition)
    hyps = [(a, o) for a in ms.actions for o in ms.objects]
    goals = np.stack([objects[o] + dmps.models[a].goal_offset for a, o in hyps])
    actions = [a for a, _ in hyps]
    est = CausalEstimator(ms.smoothing)
    scale = ms.length_scale * error_time_constant
    errors = np.zeros(len(hyps))
    rows, times = [], []
    start: float | None = None
    roll = None
    t_prev = None
    intervals: list[float] = []
    for ti, xi in zip(t, x, strict=True):
        if not np.isnan(xi).any():
            if t_prev is not None:
                intervals = [*intervals[-15:], ti - t_prev]
            weight = min(float(np.median(intervals)), ti - t_prev) if intervals else 0.0
            t_prev = ti
            estimate = est.add(ti, xi)
            if estimate is not None and ti >= onset:
                if roll is None:
                    # Given the true start: the phase has run since `onset`.
                    start = ti
                    roll = _rollouts(dmps, goals, actions, estimate[0], estimate[1], ti - onset)
                else:
                    k = min(int(round((ti - start) / ms.primitive.dt)), len(roll) - 1)
                    errors = errors + weight * np.linalg.norm(roll[k] - estimate[0], axis=1) / scale
        rows.append(errors.copy())
        times.append(ti)
    return Trace(
        rec.name, f"{rec.action}({rec.object})", np.asarray(times), np.asarray(rows), onset, end
    )
