"""Online recognition by mental simulation (§II.D, §IV–VI, eq. 11–12).

When the observed hand starts moving, every action–object hypothesis is
simulated forward from the first observed state with the learned CLPs. As the
observation unfolds, each hypothesis accumulates the distance between its
simulated position and the observed one at the closest time stamp (eq. 11);
the recognition signals are a softmax of the negative errors (eq. 12), and a
decision is taken once rs_top1 / rs_top2 > Υ.

Normalisation of eq. 11. As written the sum runs over samples and adds
lengths, so the decision would depend on the sampling rate and the length
unit. Here the sum is an integral over time, divided by the model set's
length scale ℓ (median onset-to-goal distance of its training data) and by a
time constant τ:

    err_i(t_c) = 1/(ℓ τ) ∫_{t0}^{t_c} ‖x̂_i(t) − x(t)‖ dt

so the same data in mm or m, at 100 or 200 Hz, give the same decisions. With
positions in metres at 100 Hz the paper's sum equals this with ℓ τ = 0.01 m·s.
Each observed sample weighs the nominal sample interval (the median of the
recent intervals), so an occlusion gap adds nothing (§V).

The recognizer is causal: at time t it has seen only the samples up to t, and
positions and velocities come from :class:`~clp.preprocess.CausalEstimator`.
"""

from __future__ import annotations

import functools
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import NDArray

from clp._rollout_kernel import Forcing, clp_steps, forcing_tables
from clp.learning import ModelSet
from clp.lwpr import LWPR
from clp.preprocess import CausalEstimator, causal_fits
from clp.primitive import PrimitiveState

Array = NDArray[np.float64]


@dataclass(frozen=True)
class RecognitionConfig:
    """Parameters of online recognition."""

    threshold: float = 4.0
    """Υ: decide when rs_top1 / rs_top2 exceeds it (the paper's Υ = 4)."""
    error_time_constant: float | None = None
    """τ (s) of the error normalisation; None takes the model set's, which
    ``clp train`` chooses on the training split (:mod:`clp.tuning`), or
    :data:`DEFAULT_ERROR_TIME_CONSTANT` for a model set without one. Smaller
    τ decides earlier and less surely."""
    horizon_s: float = 6.0
    """Length (s) of the mental simulation; later samples compare with its end."""
    onset_speed: float | None = None
    """Speed that starts the observation; None takes the model set's."""
    onset_backdate: float = 0.5
    """The onset speed comes from a line fitted over the causal window, which
    lags the hand by about half the window; once it crosses the threshold the
    simulation starts from the state this fraction of the window earlier
    (samples already seen, so still causal) and their errors are added at once."""

    def __post_init__(self) -> None:
        if not self.threshold >= 1:
            raise ValueError(f"threshold must be >= 1, got {self.threshold}")
        if self.error_time_constant is not None and not self.error_time_constant > 0:
            raise ValueError(f"error_time_constant must be > 0, got {self.error_time_constant}")
        if not self.horizon_s > 0:
            raise ValueError(f"horizon_s must be > 0, got {self.horizon_s}")
        if not 0 <= self.onset_backdate <= 1:
            raise ValueError(f"onset_backdate must be in [0, 1], got {self.onset_backdate}")
        if self.onset_speed is not None and not self.onset_speed > 0:
            raise ValueError(f"onset_speed must be > 0, got {self.onset_speed}")


DEFAULT_ERROR_TIME_CONSTANT = 0.004
"""τ (s) for a model set that carries no tuned value. The value ``clp tune``
chooses on paper-protocol's training split (docs/results.md, with its history);
with ℓ ≈ 0.54 m, ℓ τ ≈ 0.002 m·s, five times sharper than the paper's effective
0.01 m·s."""


def error_time_constant(config: RecognitionConfig, model_set: ModelSet) -> float:
    """The τ in force: the config's, else the model set's tuned one, else the default."""
    return (
        config.error_time_constant or model_set.error_time_constant or DEFAULT_ERROR_TIME_CONSTANT
    )


@dataclass(frozen=True)
class Hypothesis:
    """An action performed on an object, with the goal it implies."""

    action: str
    object: str
    goal: Array

    @property
    def label(self) -> str:
        """The paper's notation, e.g. ``L(LO)``."""
        return f"{self.action}({self.object})"


@dataclass(frozen=True)
class Decision:
    """A recognition decision."""

    index: int
    """Index of the chosen hypothesis."""
    action: str
    object: str
    t: float
    """Time stamp of the sample that triggered it."""
    signals: Array
    """Recognition signals at that moment, shape (n_hypotheses,)."""

    @property
    def label(self) -> str:
        """E.g. ``L(LO)``."""
        return f"{self.action}({self.object})"


@dataclass(frozen=True)
class RecognitionStep:
    """What the recognizer knows after one sample."""

    t: float
    started: bool
    errors: Array
    """Normalised cumulative errors, shape (n_hypotheses,) (zeros before onset)."""
    signals: Array
    """Recognition signals rs (eq. 12), shape (n_hypotheses,); uniform before onset."""
    decision: Decision | None
    """The decision, once taken (it then stays)."""


def recognition_signals(errors: Array) -> Array:
    """rs_i = exp(−err_i) / Σ_j exp(−err_j) (eq. 12), computed stably."""
    e = np.asarray(errors, dtype=float)
    w = np.exp(-(e - e.min()))
    return w / w.sum()


def decide(errors: Array, threshold: float) -> int | None:
    """Index of the top hypothesis if rs_top1 / rs_top2 > Υ, else None.

    The ratio of two signals is exp(err_2 − err_1), so this compares errors.
    """
    if len(errors) < 2:
        return 0
    order = np.argsort(errors, kind="stable")
    return int(order[0]) if errors[order[1]] - errors[order[0]] > np.log(threshold) else None


_INTERVALS = 16
"""Number of recent sample intervals whose median is the nominal interval."""


def _median(values: Sequence[float]) -> float:
    """Median of a short sequence (faster than np.median for a few values)."""
    s = sorted(values)
    n = len(s)
    return s[n // 2] if n % 2 else 0.5 * (s[n // 2 - 1] + s[n // 2])


@njit(cache=True)
def _running_errors(
    roll, ks, x_obs, weights, scale, rows, keep, errors, log_threshold
):  # pragma: no cover - compiled
    """Eq. 11's running sums over the accumulated samples, written into ``errors``.

    Sample a (observed at x_obs[a], simulated step ks[a], weight weights[a])
    adds weight · ‖x̂ − x‖ / scale to every hypothesis. The sums after sample
    a go to row rows[a] of errors (n, n_hypotheses) if keep[a]; rows that get
    nothing carry the previous row (zeros before the first).

    Returns:
        (running sums per sample (n_acc, n_hypotheses), the first sample at
        which the two smallest differ by more than log Υ, or -1).
    """
    n_acc = len(ks)
    n_hyp, d = roll.shape[1], roll.shape[2]
    running = np.empty((n_acc, n_hyp))
    total = np.zeros(n_hyp)
    hit = -1
    for a in range(n_acc):
        best, second = np.inf, np.inf
        for i in range(n_hyp):
            sq = 0.0
            for j in range(d):
                e = roll[ks[a], i, j] - x_obs[a, j]
                sq += e * e
            total[i] += weights[a] * np.sqrt(sq) / scale
            running[a, i] = total[i]
            if total[i] < best:
                best, second = total[i], best
            elif total[i] < second:
                second = total[i]
        # (With NaN sums, as np.sort puts NaN last: no decision on fewer than two numbers.)
        if hit < 0 and second < np.inf and second - best > log_threshold:
            hit = a
        if keep[a]:
            errors[rows[a]] = running[a]
    if n_hyp < 2 and n_acc:  # as decide(): a single hypothesis is decided at once
        hit = 0
    # Carry the running errors over samples that add nothing.
    filled = np.zeros(len(errors), dtype=np.bool_)
    for a in range(n_acc):
        if keep[a]:
            filled[rows[a]] = True
    last = -1
    for row in range(len(errors)):
        if filled[row]:
            last = row
        elif last >= 0:
            errors[row] = errors[last]
    return running, hit


@njit(cache=True)
def _sample_weights(ts):  # pragma: no cover - compiled
    """The weight of each sample in eq. 11's integral, as :meth:`OnlineRecognizer.feed` sets it.

    The median of the last 16 intervals (as :func:`_median`), and never more
    than the last interval (0 for the first sample).
    """
    n = len(ts)
    weights = np.zeros(n)
    recent = np.empty(_INTERVALS)
    for i in range(1, n):
        count = min(i, _INTERVALS)
        for k in range(count):  # the last ``count`` intervals, insertion-sorted
            value = ts[i - count + k + 1] - ts[i - count + k]
            at = k
            while at > 0 and recent[at - 1] > value:
                recent[at] = recent[at - 1]
                at -= 1
            recent[at] = value
        if count % 2:
            median = recent[count // 2]
        else:
            median = 0.5 * (recent[count // 2 - 1] + recent[count // 2])
        weights[i] = min(median, ts[i] - ts[i - 1])
    return weights


def hypotheses(model_set: ModelSet, objects: Mapping[str, Array]) -> list[Hypothesis]:
    """Every action × object pair (actions outer, objects inner)."""
    return [
        Hypothesis(a, o, model_set.goal(a, np.asarray(p, dtype=float)))
        for a in model_set.actions
        for o, p in objects.items()
    ]


class OnlineRecognizer:
    """Incremental recognizer: feed one sample at a time (the game loop's API)."""

    def __init__(
        self,
        model_set: ModelSet,
        objects: Mapping[str, Array],
        config: RecognitionConfig | None = None,
    ) -> None:
        if not objects:
            raise ValueError("at least one object position is needed")
        self.model_set = model_set
        self.config = config or RecognitionConfig()
        self._dims = model_set.dims
        for name, pos in objects.items():
            if np.shape(pos) != (self._dims,):
                raise ValueError(
                    f"object {name!r} has shape {np.shape(pos)}, expected ({self._dims},)"
                )
        self.hypotheses = hypotheses(model_set, objects)
        self._engine = _RolloutEngine(model_set, [h.action for h in self.hypotheses])
        self._onset_speed = (
            self.config.onset_speed or model_set.online_onset_speed or model_set.onset_speed
        )
        self._scale = model_set.length_scale * error_time_constant(self.config, model_set)
        self._n_horizon = int(np.ceil(self.config.horizon_s / model_set.primitive.dt))
        self.reset()

    def reset(self) -> None:
        """Forget the observation: the next sample may start a new one."""
        self._estimator = CausalEstimator(self.model_set.smoothing)
        self._t_onset: float | None = None
        self._onset_state: tuple[Array, Array] | None = None
        self._t_prev: float | None = None
        self._intervals: deque[float] = deque(maxlen=_INTERVALS)
        self._recent: deque[tuple[float, Array, Array, float]] = deque(maxlen=64)
        self._state: PrimitiveState | None = None
        self._rollout = np.empty((0, len(self.hypotheses), self._dims))
        self._n_rollout = 0
        self.errors = np.zeros(len(self.hypotheses))
        self.decision: Decision | None = None

    @property
    def labels(self) -> list[str]:
        """Hypothesis labels, e.g. ``["L(LO)", "L(RO)", ...]``."""
        return [h.label for h in self.hypotheses]

    @property
    def onset_state(self) -> tuple[Array, Array] | None:
        """(x, ẋ) from which the mental simulation started, or None before the onset."""
        return self._onset_state

    @property
    def onset_time(self) -> float | None:
        """Time stamp at which the observation (mental simulation) started."""
        return self._t_onset

    @property
    def rollouts(self) -> Array:
        """Simulated positions so far, shape (n_steps, n_hypotheses, d)."""
        return self._rollout[: self._n_rollout].copy()

    def simulate_until(self, t: float) -> Array:
        """Extend the mental simulation to cover time t and return it (see ``rollouts``)."""
        if self._t_onset is not None:
            self._advance(self._index(t))
        return self.rollouts

    def feed(self, t: float, x: Array | None) -> RecognitionStep:
        """Process one sample.

        Args:
            t: time stamp (s), increasing.
            x: observed wrist position, shape (d,), or None (NaN) if not seen.
        """
        seen = x is not None and not np.isnan(np.asarray(x, dtype=float)).any()
        if seen:
            x = np.asarray(x, dtype=float)
            if x.shape != (self._dims,):
                raise ValueError(f"x has shape {x.shape}, expected ({self._dims},)")
            self._observe(float(t), x)
        return RecognitionStep(
            t=float(t),
            started=self._t_onset is not None,
            errors=self.errors.copy(),
            signals=recognition_signals(self.errors),
            decision=self.decision,
        )

    def observe_all(self, t: Array, x: Array, stop_at_decision: bool = False) -> RecognitionResult:
        """Feed a whole observation at once; the same numbers as :meth:`feed` per sample.

        The per-sample work (causal fits, rollout steps, errors) is batched: the
        causal fits only look back, the rollouts are the same compiled steps,
        and the errors are the same running sums, so the result is that of
        feeding the samples one by one (the tests compare the two).
        """
        if self._t_prev is not None:
            raise ValueError("observe_all needs a fresh recognizer (call reset())")
        n = len(t)
        seen = ~np.isnan(x).any(axis=1)
        if x.shape[1] != self._dims:
            raise ValueError(f"x has shape {x.shape}, expected (n, {self._dims})")
        idx = np.flatnonzero(seen)
        ts, xs = t[idx], np.ascontiguousarray(x[idx])
        if len(ts) > 1 and not np.all(np.diff(ts) > 0):
            bad = int(np.flatnonzero(np.diff(ts) <= 0)[0])
            raise ValueError(f"time stamps must increase: {ts[bad + 1]} after {ts[bad]}")
        weights = _sample_weights(ts)
        sm = self.model_set.smoothing
        valid, xh, vh, speed = causal_fits(
            ts, xs, sm.causal_window_s, sm.causal_order, sm.onset_order,
            sm.causal_order + 2, 0.75 * sm.causal_window_s,
        )  # fmt: skip
        errors = np.zeros((n, len(self.hypotheses)))
        onset_at = np.flatnonzero(valid & (speed > self._onset_speed))
        decided_at = n
        if onset_at.size:
            j = int(onset_at[0])
            recent = np.flatnonzero(valid[: j + 1])[-64:]
            back = self.config.onset_backdate * sm.causal_window_s
            first = int(recent[ts[recent] >= ts[j] - back - 1e-9][0])
            self._start(float(ts[first]), xh[first], vh[first])
            acc = np.flatnonzero(valid)
            acc = acc[acc > first]
            dt = self.model_set.primitive.dt
            ks = np.minimum(np.rint((ts[acc] - ts[first]) / dt).astype(int), self._n_horizon)
            last_k = min(int(np.rint((t[-1] - ts[first]) / dt)), self._n_horizon)
            self._advance(max(int(ks.max()) if ks.size else 0, max(last_k, 0)))
            # Replayed samples are only added at the onset sample j (as when fed one by one).
            rows = np.maximum(idx[acc], idx[j])
            running, r = _running_errors(
                self._rollout, ks, xh[acc], weights[acc], self._scale,
                rows, acc >= j, errors, np.log(self.config.threshold),
            )  # fmt: skip
            if r >= 0:
                best = decide(running[r], self.config.threshold)
                assert best is not None
                h = self.hypotheses[best]
                decided_at = int(rows[r])
                self.decision = Decision(
                    best, h.action, h.object, float(t[decided_at]), recognition_signals(running[r])
                )
        end = decided_at + 1 if (stop_at_decision and self.decision is not None) else n
        self._t_prev = float(ts[-1]) if len(ts) else None
        self.errors = errors[end - 1].copy() if end else self.errors
        shifted = np.exp(-(errors[:end] - errors[:end].min(axis=1, keepdims=True)))
        return RecognitionResult(
            labels=tuple(self.labels),
            t=t[:end],
            signals=shifted / shifted.sum(axis=1, keepdims=True),
            errors=errors[:end],
            decision=self.decision,
            onset_time=self.onset_time,
            rollouts=self.simulate_until(float(t[end - 1])) if end else self.rollouts,
            rollout_dt=self.model_set.primitive.dt,
        )

    def _observe(self, t: float, x: Array) -> None:
        if self._t_prev is not None:
            if t <= self._t_prev:
                raise ValueError(f"time stamps must increase: {t} after {self._t_prev}")
            self._intervals.append(t - self._t_prev)
        weight = _median(self._intervals) if self._intervals else 0.0
        if self._t_prev is not None:
            weight = min(weight, t - self._t_prev)
        self._t_prev = t
        estimate = self._estimator.add(t, x)
        if estimate is None:
            return
        x_hat, v_hat = estimate
        if self._t_onset is None:
            self._recent.append((t, x_hat, v_hat, weight))
            if self._estimator.onset_speed <= self._onset_speed:
                return
            back = self.config.onset_backdate * self.model_set.smoothing.causal_window_s
            replay = [r for r in self._recent if r[0] >= t - back - 1e-9]
            self._recent.clear()
            t0, x0, v0, _ = replay[0]
            self._start(t0, x0, v0)
            for ti, xi, _, wi in replay[1:]:
                self._accumulate(ti, xi, wi, now=t)
            return
        self._accumulate(t, x_hat, weight, now=t)

    def _accumulate(self, t: float, x_hat: Array, weight: float, now: float) -> None:
        k = self._index(t)
        self._advance(k)
        dist = np.linalg.norm(self._rollout[k] - x_hat, axis=1)
        self.errors = self.errors + weight * dist / self._scale
        if self.decision is None:
            best = decide(self.errors, self.config.threshold)
            if best is not None:
                h = self.hypotheses[best]
                self.decision = Decision(
                    best, h.action, h.object, now, recognition_signals(self.errors)
                )

    def _start(self, t: float, x0: Array, v0: Array) -> None:
        n = len(self.hypotheses)
        goals = np.stack([h.goal for h in self.hypotheses])
        self._state = PrimitiveState(np.tile(x0, (n, 1)), np.tile(v0, (n, 1)), goals)
        self._t_onset = t
        self._onset_state = (np.array(x0, dtype=float), np.array(v0, dtype=float))
        self._rollout = np.empty((self._n_horizon + 1, n, self._dims))
        self._rollout[0] = self._state.x
        self._n_rollout = 1

    def _index(self, t: float) -> int:
        assert self._t_onset is not None
        k = int(round((t - self._t_onset) / self.model_set.primitive.dt))
        return min(k, self._n_horizon)

    def _advance(self, k: int) -> None:
        assert self._state is not None
        n_steps = k + 1 - self._n_rollout
        if n_steps > 0:
            done = self._n_rollout
            self._engine.advance(self._state, n_steps, self._rollout[done : done + n_steps])
            self._n_rollout += n_steps


class _RolloutEngine:
    """Steps every hypothesis at once in compiled code (see clp._rollout_kernel).

    Equivalent to :func:`clp.primitive.step` with each action's
    :func:`clp.learning.lwpr_forcing`.
    """

    def __init__(self, model_set: ModelSet, actions_of: Sequence[str]) -> None:
        models = tuple(model_set.models[a].forcing_model for a in model_set.actions)
        self._model_of = np.array([model_set.actions.index(a) for a in actions_of], dtype=np.int64)
        tr = model_set.training
        forcing = _forcing(
            models,
            tuple(m.n_data for m in models),
            float(models[0].config.predict_cutoff),
            (float(tr.support_low), float(tr.support_high)),
        )
        self._work = forcing.workspace(len(actions_of))
        p = model_set.primitive
        self._prim = np.array(
            [p.K, p.D, p.p0, p.p1, p.p2, p.length_scale, p.goal_radius * p.length_scale, p.dt]
        )

    def advance(self, state: PrimitiveState, n_steps: int, out: Array | None = None) -> Array:
        """Advance ``state`` in place by ``n_steps``; positions after each step, (n_steps, n, d).

        ``out``, if given, is a C-contiguous array of that shape to write them to.
        """
        if out is None:
            out = np.empty((n_steps, *state.x.shape))
        clp_steps(
            n_steps, state.x, state.v, state.g, state.penalty_integral, self._model_of,
            self._work.handle, self._prim, out,
        )  # fmt: skip
        return out


@functools.lru_cache(maxsize=32)
def _forcing(
    models: tuple[LWPR, ...],
    n_data: tuple[int, ...],
    cutoff: float,
    support: tuple[float, float],
) -> Forcing:
    """The models' compiled forcing term, cached per models and their sample counts."""
    return Forcing(forcing_tables(models), cutoff, support)


@dataclass(frozen=True)
class RecognitionResult:
    """The recognizer's output over a whole observation (the batch API)."""

    labels: tuple[str, ...]
    t: Array
    """Time stamps of the samples, shape (n,)."""
    signals: Array
    """Recognition signals after each sample, shape (n, n_hypotheses)."""
    errors: Array
    """Cumulative errors after each sample, shape (n, n_hypotheses)."""
    decision: Decision | None
    onset_time: float | None
    rollouts: Array
    """Simulated positions from the onset, shape (n_steps, n_hypotheses, d)."""
    rollout_dt: float


def recognize(
    model_set: ModelSet,
    t: Array,
    x: Array,
    objects: Mapping[str, Array],
    config: RecognitionConfig | None = None,
    stop_at_decision: bool = False,
) -> RecognitionResult:
    """Recognize a whole observation by feeding it sample by sample (causal).

    Args:
        t: time stamps, shape (n,).
        x: observed positions, shape (n, d), NaN rows where not seen.
        objects: object name → position, shape (d,).
        stop_at_decision: stop feeding once decided (faster for evaluation).
    """
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    if t.ndim != 1 or x.ndim != 2 or len(t) != len(x):
        raise ValueError(f"t has shape {t.shape} and x {x.shape}; expected (n,) and (n, d)")
    rec = OnlineRecognizer(model_set, objects, config)
    return rec.observe_all(t, x, stop_at_decision)


def hypothesis_labels(actions: Sequence[str], objects: Sequence[str]) -> list[str]:
    """Labels in the recognizer's order, e.g. ``["L(LO)", "L(RO)", ...]``."""
    return [f"{a}({o})" for a in actions for o in objects]
