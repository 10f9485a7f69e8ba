"""DMP-based recognition with the phase variable (§II.A, eq. 1–4).

The transformation system is eq. 1 with the spatial and temporal scaling of
the standard DMP (Ijspeert, Nakanishi, Hoffmann, Pastor & Schaal 2013), per
dimension and with the CLP's K and D:

    τ² ẍ = K (g − x) − D τ ẋ + K (g − x0) f(s)
    s = exp(−α t / T),  α = −ln s_f,  τ = T / T̄
    f(s) = Σ_i ψ_i(s) w_i / Σ_i ψ_i(s) · s,  ψ_i(s) = exp(−h_i (s − c_i)²)

t is the time since the movement's start x0, T the duration it is run with
and T̄ the action's mean training duration, so at T = T̄ (τ = 1) the spring is
exactly the CLP's. The two scalings, which hold for the continuous system and
for its semi-implicit Euler discretisation alike (the tests check both):

* spatial: x(t) − x0 is linear in (g − x0, ẋ0) per dimension, so another start
  and goal give the same shape stretched by (g' − x0') / (g − x0) per
  dimension (mirrored where the sign differs; flat where g' = x0');
* temporal: run with duration T' instead of T (and ẋ0 scaled by T / T'), the
  system passes through x(t T / T'): the same path at the new tempo.

Learning. Demonstration k has duration T_k (so τ_k = T_k / T̄), its own phase
s = exp(−α t / T_k), start x0_k and, in its goal-centred frame, g = 0. Eq. 1
gives K (g − x0_k) f(s) = τ_k² ẍ − K (g − x) + D τ_k ẋ =: r. Dividing r by
K (g − x0_k) to get a target for f breaks down when a demonstration ends
where it started along a dimension (an arc that returns to its start height
has g − x0 ≈ 0 and an unbounded target). So nothing is divided: per
dimension the weights are the ridge regression of r on the features scaled by
K (g − x0_k), i.e. the division's fit weighted by K² (g − x0_k)². A
demonstration with no net displacement along a dimension then carries no
weight there (its r is no evidence about the scaled shape), and the rollout
only multiplies by (g − x0). This keeps the Ijspeert form rather than
Hoffmann et al. 2009's ẍ = K (g − x) − D ẋ − K (g − x0) s + K f(s), which also
needs no division but learns f in absolute units, so a reach's shape does not
grow or shrink with its start-to-goal distance: on paper-protocol (starts on a
3³ grid on both sides of the objects) run from each test movement's start to
its action's goal over T̄, the mean path error was 40 mm with this form, 47 mm
with Hoffmann's and 54 mm with the unscaled f this module had before.

Recognition. What the DMP is given that a CLP is not: the true start time t0
of the observed movement (the offline speed rule, :func:`movement_bounds`)
and, as duration T, the action's mean training duration T̄ (so τ = 1; it is
not given the observed movement's duration). It is not given the start
position: every hypothesis is simulated from, and scaled from, the first
causal estimate (x̂, ẋ̂) at or after t0 (later when the beginning is occluded),
with the phase already run for the time since t0. And it is given t0 no
sooner than an online observer could act on it: at the CLP recognizer's
causal onset-detection sample j (see :mod:`clp.baselines._causal`); the
errors of the samples between t0 and j are added at once in row j, as the CLP
recognizer adds its backdated samples, so no error or decision is stamped
before j. Errors and the Υ rule are the CLP recognizer's (``clp.recognition``),
so decisions are comparable.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from clp.baselines._causal import causal_samples, errors_from, onset_detection, onset_threshold
from clp.evaluation import Condition, Trace, apply_condition, movement_bounds
from clp.learning import Demonstration, ModelSet, demonstration
from clp.primitive import PrimitiveConfig
from clp.recognition import RecognitionConfig, error_time_constant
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
    """Mean training duration T̄ (s): the duration at which τ = 1."""
    goal_offset: Array
    """Goal relative to the acted object, shape (d,)."""

    def phase(self, t: ArrayLike, duration: float | None = None) -> Array:
        """s = exp(−α t / T) for times t since the start (eq. 4); T defaults to T̄."""
        T = self.duration if duration is None else duration
        return np.exp(-self.alpha * np.asarray(t, dtype=float) / T)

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
    """Learn one action's f(s) from its goal-centred demonstrations (eq. 1, scaled).

    Per dimension, ridge regression of r = τ_k² ẍ + K x + D τ_k ẋ (eq. 1 with
    g = 0) on the features scaled by K (g − x0_k) = −K x0_k (see the module
    docstring: no division by the amplitude).
    """
    if not demos:
        raise ValueError("no demonstrations to learn from")
    alpha = -np.log(config.final_phase)
    centres, widths = _basis(config.n_basis, alpha)
    mean_duration = float(np.mean([d.duration for d in demos]))
    feats, amplitudes, targets = [], [], []
    for d in demos:
        T = max(d.duration, 1e-6)
        tau = T / mean_duration
        feats.append(_features(np.exp(-alpha * d.t / T), centres, widths))
        amplitudes.append(np.broadcast_to(-K * d.x[0], d.x.shape))
        targets.append(tau**2 * d.a + K * d.x + D * tau * d.v)
    phi = np.concatenate(feats)
    amp = np.concatenate(amplitudes)
    r = np.concatenate(targets)
    weights = np.empty((config.n_basis, r.shape[1]))
    for c in range(r.shape[1]):
        a = phi * amp[:, c : c + 1]
        gram = a.T @ a
        reg = config.ridge * np.trace(gram) / len(gram)
        # lstsq: a dimension no demonstration moves along (zero Gram) gets w = 0.
        weights[:, c] = np.linalg.lstsq(gram + reg * np.eye(len(gram)), a.T @ r[:, c])[0]
    return PhaseDMP(
        weights=weights,
        centres=centres,
        widths=widths,
        alpha=float(alpha),
        duration=mean_duration,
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
    duration: float | None = None,
) -> Array:
    """Simulate a batch of DMPs from (x0, v0) with semi-implicit Euler (as CLPs).

    Args:
        models: the DMP of each system, length n.
        goals: shape (n, d).
        x0, v0: shape (d,) or (n, d); x0 is also the start x0 that scales f.
        elapsed: time (s) since the movement's start at step 0 (sets the phase).
        n_steps: steps of ``primitive.dt``.
        duration: T (s) the DMPs are run with; by default each model's T̄ (τ = 1).

    Returns:
        positions, shape (n_steps + 1, n, d); index 0 is x0.
    """
    goals = np.asarray(goals, dtype=float)
    n, d = goals.shape
    x = np.broadcast_to(np.asarray(x0, dtype=float), (n, d)).copy()
    v = np.broadcast_to(np.asarray(v0, dtype=float), (n, d)).copy()
    drive, tau = _drive(models, goals, x, elapsed, n_steps, primitive, duration)
    return _semi_implicit_euler(goals, x, v, drive, tau, primitive.K, primitive.D, primitive.dt)


def _drive(
    models: Sequence[PhaseDMP],
    goals: Array,
    x0: Array,
    elapsed: float,
    n_steps: int,
    primitive: PrimitiveConfig,
    duration: float | None,
) -> tuple[Array, Array]:
    """(K (g − x0) f(s) at each step, shape (n_steps, n, d); τ of each system, shape (n,))."""
    times = elapsed + primitive.dt * np.arange(n_steps)
    durations = [m.duration if duration is None else duration for m in models]
    forcing = np.stack(
        [m.forcing(m.phase(times, T)) for m, T in zip(models, durations, strict=True)], axis=1
    )
    tau = np.array([T / m.duration for m, T in zip(models, durations, strict=True)])
    return primitive.K * (goals - x0) * forcing, tau


def semi_implicit_euler(
    goals: Array, x0: Array, v0: Array, drive: Array, tau: Array, K: float, D: float, dt: float
) -> Array:
    """Numpy reference of the compiled integrator: τ² ẍ = K (g − x) − D τ ẋ + drive.

    Args:
        goals, x0, v0: shape (n, d).
        drive: the forcing term K (g − x0) f(s) at each step, shape (n_steps, n, d).
        tau: shape (n,).

    Returns:
        positions, shape (n_steps + 1, n, d); index 0 is x0.
    """
    x, v = np.array(x0, dtype=float), np.array(v0, dtype=float)
    tau = np.asarray(tau, dtype=float)[:, None]
    out = [x]
    for step in drive:
        acc = (K * (goals - x) - D * tau * v + step) / (tau * tau)
        v = v + acc * dt
        x = x + v * dt
        out.append(x)
    return np.stack(out)


@njit(cache=True)
def _semi_implicit_euler(goals, x, v, drive, tau, K, D, dt):  # pragma: no cover - compiled
    """:func:`semi_implicit_euler`, compiled (updates x and v in place)."""
    n_steps, n, d = drive.shape
    out = np.empty((n_steps + 1, n, d))
    out[0] = x
    for k in range(n_steps):
        for i in range(n):
            for c in range(d):
                acc = (K * (goals[i, c] - x[i, c]) - D * tau[i] * v[i, c] + drive[k, i, c]) / (
                    tau[i] * tau[i]
                )
                v[i, c] = v[i, c] + acc * dt
                x[i, c] = x[i, c] + v[i, c] * dt
        out[k + 1] = x
    return out


@dataclass(frozen=True)
class DMPModelSet:
    """One phase DMP per action, learned from the same data as a CLP model set."""

    models: Mapping[str, PhaseDMP]
    """Action → its DMP."""
    clp: ModelSet = field(repr=False)
    """The CLP model set whose preprocessing, objects and normalisation are shared."""
    config: DMPConfig = field(default_factory=DMPConfig)
    """What the DMPs were learned with."""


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
    or after the true onset t0, with the phase already run for the time since
    t0 (under occlusion at the beginning the DMP still knows t0). Its errors
    are stamped from the causal onset-detection sample on (or from that first
    estimate, if later): no decision before an online observer could start.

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
    detected = onset_detection(obs, onset_threshold(ms, config))
    after = np.flatnonzero(obs.t >= onset - 1e-9)
    if len(after) and detected is not None:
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
        scale = ms.length_scale * error_time_constant(config, ms)
        cumulative = np.cumsum(weights[:, None] * dist / scale, axis=0)
        stamped_from = int(obs.rows[max(first, detected)])
        errors = errors_from(len(t), obs.rows[first:], cumulative, stamped_from)
    return Trace(rec.name, rec.label, t.copy(), errors, onset, end)
