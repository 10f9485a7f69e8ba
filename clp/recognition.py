"""Online recognition by mental simulation (§II.D, §IV–VI, eq. 11–12).

When the observed hand starts moving, every action–object hypothesis is
simulated forward from the first observed state with the learned CLPs. As the
observation unfolds, each hypothesis accumulates the distance between its
simulation and the observation (eq. 11); the recognition signals are a
softmax of the negative errors (eq. 12), and a decision is taken once
rs_top1 / rs_top2 > Υ.

Two recognizers share this machinery (:class:`RecognitionConfig`):

* the paper's (:meth:`RecognitionConfig.paper`): positions compared at equal
  time stamps, the error an integral over time,
  err_i(t_c) = 1/(ℓ τ) ∫ ‖x̂_i(t) − x(t)‖ dt — eq. 11 made independent of the
  sampling rate and the length unit (ℓ is the model set's length scale, the
  median onset-to-goal distance of its training data; with positions in
  metres at 100 Hz the paper's sum is this with ℓ τ = 0.01 m·s);
* the default, speed-invariant one: each simulation is compared with the
  observation under a bank of tempos (the same CLP replayed 0.25–4× as fast),
  the error integrated along the observed path rather than over time, with a
  relative velocity term (:mod:`clp.cumulative_error`). Replaying an
  observation faster or slower leaves its errors unchanged; generation is
  untouched.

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
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from clp._rollout_kernel import Forcing, clp_steps, forcing_tables
from clp.cumulative_error import accumulate, tempo_bank
from clp.data_support import DataSupport
from clp.learning import ModelSet
from clp.lwpr import LWPR
from clp.preprocess import CausalEstimator, SmoothingConfig, causal_fits
from clp.primitive import PrimitiveState
from clp.recordings import format_label

Array = NDArray[np.float64]


WEIGHTINGS = ("path", "time")
"""How samples weigh in the cumulative error (:mod:`clp.cumulative_error`)."""


@dataclass(frozen=True)
class RecognitionConfig:
    """Parameters of online recognition.

    The defaults are the speed-invariant recognizer (a bank of tempos, errors
    along the path, positions and velocities); :meth:`paper` is the paper's
    (equal time stamps, errors over time, positions only). Fields left None
    take the model set's values, which ``clp train`` chooses on the training
    split (:mod:`clp.tuning`), or the library defaults below for a model set
    without them.
    """

    threshold: float = 4.0
    """Υ: decide when rs_top1 / rs_top2 exceeds it (the paper's Υ = 4)."""
    weighting: str = "path"
    """``path``: each sample weighs the path the hand moved (speed-invariant);
    ``time``: the sample interval (eq. 11 as an integral over time)."""
    tempo_range: tuple[float, float] = (0.25, 4.0)
    """Slowest and fastest replay α of the simulations compared with the
    observation (an actor 4× slower to 4× faster than the demonstrations)."""
    tempo_count: int = 21
    """Tempos in the bank, log-spaced over ``tempo_range`` (1 with (1, 1): the paper's)."""
    velocity_weight: float | None = None
    """c: weight of the relative velocity error against the position error in ℓ."""
    error_path_constant: float | None = None
    """κ: the error scale of ``path`` weighting (unit-free; smaller decides earlier)."""
    error_time_constant: float | None = None
    """τ (s): the error scale of ``time`` weighting (smaller decides earlier)."""
    support_weight: float | None = None
    """μ: weight of the data-support term (:mod:`clp.data_support`: how far each observed
    state is from the receptive fields of the hypothesis' action) added to the
    error; 0 leaves it out."""
    keep_support: bool = False
    """Compute the support term and return it (``RecognitionResult.support``) even when
    μ is 0 (the tuning reads every μ off one run)."""
    horizon_s: float = 3.0
    """Length of the mental simulation, in seconds of a 1-s reach (it is scaled by
    the model set's time scale); later samples compare with its end (a reach of
    the demonstrations has settled by then: longer changed no decision on the
    paper-protocol training folds)."""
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
        if self.weighting not in WEIGHTINGS:
            raise ValueError(f"weighting must be one of {WEIGHTINGS}, got {self.weighting!r}")
        low, high = self.tempo_range
        if not (0 < low <= high < np.inf):
            raise ValueError(f"tempo_range must be 0 < low <= high, got {self.tempo_range}")
        if self.tempo_count < 1 or (self.tempo_count > 1 and low == high):
            raise ValueError(
                f"tempo_count must be >= 1 (1 when low == high), got {self.tempo_count}"
            )
        for name in ("error_time_constant", "error_path_constant"):
            value = getattr(self, name)
            if value is not None and not 0 < value < np.inf:
                raise ValueError(f"{name} must be > 0 and finite, got {value}")
        for name in ("velocity_weight", "support_weight"):
            value = getattr(self, name)
            if value is not None and not 0 <= value < np.inf:
                raise ValueError(f"{name} must be >= 0 and finite, got {value}")
        if not self.horizon_s > 0:
            raise ValueError(f"horizon_s must be > 0, got {self.horizon_s}")
        if not 0 <= self.onset_backdate <= 1:
            raise ValueError(f"onset_backdate must be in [0, 1], got {self.onset_backdate}")
        if self.onset_speed is not None and not self.onset_speed > 0:
            raise ValueError(f"onset_speed must be > 0, got {self.onset_speed}")

    @classmethod
    def paper(cls, **changes: Any) -> RecognitionConfig:
        """The paper's recognizer (§IV, §VI): positions compared at equal time stamps,
        errors integrated over time; ``changes`` override any field."""
        fields: dict[str, Any] = {
            "weighting": "time",
            "tempo_range": (1.0, 1.0),
            "tempo_count": 1,
            "velocity_weight": 0.0,
            "support_weight": 0.0,
        }
        return cls(**(fields | changes))

    @property
    def tempos(self) -> Array:
        """The bank of tempos α, shape (tempo_count,)."""
        return tempo_bank(*self.tempo_range, self.tempo_count)


DEFAULT_ERROR_TIME_CONSTANT = 0.002
"""τ (s) for a model set that carries no tuned value (``time`` weighting). The
value ``clp tune`` chose on paper-protocol's training split for the paper's
recognizer (docs/results.md, with its history)."""

DEFAULT_ERROR_PATH_CONSTANT = 0.002
"""κ for a model set that carries no tuned value (``path`` weighting); see
:data:`DEFAULT_ERROR_TIME_CONSTANT`."""

DEFAULT_VELOCITY_WEIGHT = 0.15
"""c for a model set that carries no tuned value (``path`` weighting); see
:data:`DEFAULT_ERROR_TIME_CONSTANT`."""

DEFAULT_SUPPORT_WEIGHT = 0.0
"""μ for a model set that carries no tuned value: no support term (the value
``clp tune`` chose on paper-protocol's training split)."""


def error_time_constant(config: RecognitionConfig, model_set: ModelSet) -> float:
    """The τ in force: the config's, else the model set's tuned one, else the default."""
    return (
        config.error_time_constant or model_set.error_time_constant or DEFAULT_ERROR_TIME_CONSTANT
    )


def error_scale(config: RecognitionConfig, model_set: ModelSet) -> tuple[float, float]:
    """(σ, c) in force for the config's weighting: the config's values, else the model
    set's tuned ones, else the library defaults (``time`` weighting: c defaults to 0)."""
    if config.weighting == "time":
        cv = 0.0 if config.velocity_weight is None else config.velocity_weight
        return error_time_constant(config, model_set), cv
    sigma = (
        config.error_path_constant or model_set.error_path_constant or DEFAULT_ERROR_PATH_CONSTANT
    )
    if config.velocity_weight is not None:
        cv = config.velocity_weight
    elif model_set.velocity_weight is not None:
        cv = model_set.velocity_weight
    else:
        cv = DEFAULT_VELOCITY_WEIGHT
    return sigma, cv


def support_weight(config: RecognitionConfig, model_set: ModelSet) -> float:
    """μ in force: the config's, else the model set's tuned one, else the default."""
    if config.support_weight is not None:
        return config.support_weight
    if model_set.support_weight is not None:
        return model_set.support_weight
    return DEFAULT_SUPPORT_WEIGHT


@dataclass(frozen=True)
class Hypothesis:
    """An action performed on an object, with the goal it implies."""

    action: str
    object: str
    goal: Array

    @property
    def label(self) -> str:
        """The paper's notation, e.g. ``L(LO)``."""
        return format_label(self.action, self.object)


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
        return format_label(self.action, self.object)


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


def decision_margin(errors: Array) -> Array:
    """log(rs_top1 / rs_top2) = err_2 − err_1 (eq. 12: the ratio of two signals is the
    exponential of their errors' difference) of each row of errors, shape (..., n_hypotheses)
    → (...); inf with a single hypothesis (nothing to compare it with)."""
    e = np.asarray(errors, dtype=float)
    if e.shape[-1] < 2:
        return np.full(e.shape[:-1], np.inf)
    two = np.partition(e, 1, axis=-1)[..., :2]
    return two[..., 1] - two[..., 0]


def first_decision(errors: Array, threshold: float | Array) -> int | None:
    """The Υ rule over a sequence: the first row of errors, shape (n, n_hypotheses), at which
    rs_top1 / rs_top2 > Υ, or None. ``threshold`` is Υ, or one Υ per row."""
    with np.errstate(invalid="ignore"):  # NaN errors never decide
        hits = np.flatnonzero(decision_margin(errors) > np.log(threshold))
    return int(hits[0]) if hits.size else None


def decide(errors: Array, threshold: float) -> int | None:
    """Index of the top hypothesis if rs_top1 / rs_top2 > Υ, else None (:func:`first_decision`
    of one sample)."""
    e = np.asarray(errors, dtype=float)
    if first_decision(e[None, :], threshold) is None:
        return None
    return int(np.argmin(e))


_INTERVALS = 16
"""Number of recent sample intervals whose median is the nominal interval."""


def _median(values: Sequence[float]) -> float:
    """Median of a short sequence (faster than np.median for a few values)."""
    s = sorted(values)
    n = len(s)
    return s[n // 2] if n % 2 else 0.5 * (s[n // 2 - 1] + s[n // 2])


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


@dataclass(frozen=True)
class CausalSamples:
    """What an online observer has at each observed sample: the batch form of feeding
    :class:`~clp.preprocess.CausalEstimator` sample by sample, as :meth:`OnlineRecognizer.feed`
    does (the seen samples, their weights in eq. 11's integral and the causal fits)."""

    rows: NDArray[np.int64]
    """Index in the observation of each seen sample, shape (m,)."""
    t: Array
    """Time stamps of the seen samples, shape (m,)."""
    weights: Array
    """Each seen sample's weight: the nominal interval (:func:`_sample_weights`), shape (m,)."""
    valid: NDArray[np.bool_]
    """Whether the causal fit has enough samples yet, shape (m,)."""
    x: Array
    """Causal positions x̂ (NaN where not valid), shape (m, d)."""
    v: Array
    """Causal velocities (NaN where not valid), shape (m, d)."""
    onset_speed: Array
    """Speed of the causal onset fit (0 where not valid), shape (m,)."""

    def estimated(self) -> CausalSamples:
        """The samples that have a causal estimate (``valid``)."""
        k = self.valid
        return CausalSamples(
            self.rows[k], self.t[k], self.weights[k], k[k], self.x[k], self.v[k],
            self.onset_speed[k],
        )  # fmt: skip


def causal_samples(t: Array, x: Array, smoothing: SmoothingConfig) -> CausalSamples:
    """The causal pass over an observation, shape (n,) and (n, d), NaN rows unseen."""
    seen = ~np.isnan(x).any(axis=1)
    rows = np.flatnonzero(seen)
    ts, xs = t[rows], np.ascontiguousarray(x[rows])
    sm = smoothing
    valid, xh, vh, speed = causal_fits(
        ts, xs, sm.causal_window_s, sm.causal_order, sm.onset_order,
        sm.causal_order + 2, 0.75 * sm.causal_window_s,
    )  # fmt: skip
    return CausalSamples(rows, ts, _sample_weights(ts), valid, xh, vh, speed)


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
        self._sigma, self._velocity_weight = error_scale(self.config, model_set)
        self._path = self.config.weighting == "path"
        self._tempos = self.config.tempos
        self._support_weight = support_weight(self.config, model_set)
        self._support = None
        if self._support_weight > 0 or self.config.keep_support:
            self._support = DataSupport(
                [model_set.models[h.action].forcing_model for h in self.hypotheses],
                np.stack([h.goal for h in self.hypotheses]),
                self.config.tempo_range,
            )
        horizon = self.config.horizon_s * model_set.time_scale
        self._n_horizon = int(np.ceil(horizon / model_set.primitive.dt))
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
        self._running = np.zeros((len(self.hypotheses), len(self._tempos)))
        self._support_running = np.zeros(len(self.hypotheses))
        self._support_added: Array | None = None
        self._t_shown = 0.0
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
    def tempos(self) -> Array:
        """Each hypothesis' best tempo α so far (the bank's middle before the onset), shape
        (n_hypotheses,)."""
        if not self._running.any():
            return np.full(len(self.hypotheses), self._tempos[np.argmin(abs(np.log(self._tempos)))])
        return self._tempos[np.argmin(self._running, axis=1)]

    @property
    def rollouts(self) -> Array:
        """The simulations in the observer's clock, each at its hypothesis' best tempo:
        x̂_i(α_i k dt) for k = 0 … up to the latest time simulated (the last sample, or
        :meth:`simulate_until`), shape (n_steps, n_hypotheses, d)."""
        if self._t_onset is None:
            return np.empty((0, len(self.hypotheses), self._dims))
        dt = self.model_set.primitive.dt
        n = int(np.floor(self._t_shown / dt + 1e-9)) + 1
        if len(self._tempos) == 1 and self._tempos[0] == 1.0:  # the paper's: no resampling
            return self._rollout[: min(n, self._n_rollout)].copy()
        k = np.arange(n)
        last = self._n_rollout - 1
        kf = np.minimum(k[:, None] * self.tempos[None, :], last)
        k0 = np.floor(kf).astype(int)
        k1 = np.minimum(k0 + 1, last)
        frac = (kf - k0)[..., None]
        cols = np.arange(len(self.hypotheses))[None, :]
        p0, p1 = self._rollout[k0, cols], self._rollout[k1, cols]
        return p0 + frac * (p1 - p0)

    def simulate_to(self, t: float) -> None:
        """Extend the mental simulation to cover time t (at every tempo)."""
        if self._t_onset is not None:
            self._cover(t)

    def simulate_until(self, t: float) -> Array:
        """Extend the mental simulation to cover time t and return it (see ``rollouts``)."""
        self.simulate_to(t)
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
        ts = t[idx]
        if len(ts) > 1 and not np.all(np.diff(ts) > 0):
            bad = int(np.flatnonzero(np.diff(ts) <= 0)[0])
            raise ValueError(f"time stamps must increase: {ts[bad + 1]} after {ts[bad]}")
        sm = self.model_set.smoothing
        obs = causal_samples(t, x, sm)
        weights, valid, xh, vh, speed = obs.weights, obs.valid, obs.x, obs.v, obs.onset_speed
        errors = np.zeros((n, len(self.hypotheses)))
        support = np.zeros_like(errors) if self._support is not None else None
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
            self._cover(float(t[-1]))
            running = self._add(ts[acc], xh[acc], vh[acc], weights[acc])
            # Replayed samples are only added at the onset sample j (as when fed one by one).
            rows = np.maximum(idx[acc], idx[j])
            last_of_row = np.ones(len(rows), dtype=bool)
            last_of_row[:-1] = rows[1:] != rows[:-1]
            errors[rows[last_of_row]] = running[last_of_row]
            filled = np.zeros(n, dtype=bool)
            filled[rows] = True
            carry = np.maximum.accumulate(np.where(filled, np.arange(n), -1))
            errors[carry >= 0] = errors[carry[carry >= 0]]
            if support is not None:
                assert self._support_added is not None
                support[rows[last_of_row]] = self._support_added[last_of_row]
                support[carry >= 0] = support[carry[carry >= 0]]
            # The rule is tested where feeding one by one tests it: once per row (the
            # replayed samples only at the onset row, with all of them added).
            tested = np.flatnonzero(last_of_row)
            at = first_decision(running[tested], self.config.threshold)
            hit = -1 if at is None else int(tested[at])
            if hit >= 0:
                best = decide(running[hit], self.config.threshold)
                assert best is not None
                h = self.hypotheses[best]
                decided_at = int(rows[hit])
                self.decision = Decision(
                    best,
                    h.action,
                    h.object,
                    float(t[decided_at]),
                    recognition_signals(running[hit]),
                )
                if stop_at_decision:  # the tempos and simulations as they were then
                    self._running[:] = 0.0
                    self._support_running[:] = 0.0
                    self._t_shown = 0.0
                    self._cover(float(t[decided_at]))
                    upto = acc[: hit + 1]
                    self._add(ts[upto], xh[upto], vh[upto], weights[upto])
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
            tempos=self.tempos,
            support=None if support is None else support[:end],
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
            samples = replay[1:]
        else:
            samples = [(t, x_hat, v_hat, weight)]
        if not samples:
            return
        self._cover(t)
        running = self._add(
            np.array([s[0] for s in samples]),
            np.array([s[1] for s in samples]),
            np.array([s[2] for s in samples]),
            np.array([s[3] for s in samples]),
        )
        self.errors = running[-1]
        if self.decision is None:
            best = decide(self.errors, self.config.threshold)
            if best is not None:
                h = self.hypotheses[best]
                self.decision = Decision(
                    best, h.action, h.object, t, recognition_signals(self.errors)
                )

    def _add(self, ts: Array, xs: Array, vs: Array, weights: Array) -> Array:
        """Accumulate samples (eq. 11 over the tempo bank); the normalised errors after each."""
        assert self._t_onset is not None
        dt = self.model_set.primitive.dt
        running = accumulate(
            self._rollout[: self._n_rollout], (ts - self._t_onset) / dt, self._tempos, xs, vs,
            weights, dt, self.model_set.length_scale, self._onset_speed, self._velocity_weight,
            self._path, self._running,
        )  # fmt: skip
        if self._support is not None:
            w = weights * np.linalg.norm(vs, axis=1) / self.model_set.length_scale
            s = self._support.increments(xs, vs, w if self._path else weights)
            support = self._support_running + np.cumsum(s, axis=0)
            if len(support):
                self._support_running = support[-1].copy()
            self._support_added = support
            running = running + self._support_weight * support
        return running / self._sigma

    def _start(self, t: float, x0: Array, v0: Array) -> None:
        n = len(self.hypotheses)
        goals = np.stack([h.goal for h in self.hypotheses])
        self._state = PrimitiveState(np.tile(x0, (n, 1)), np.tile(v0, (n, 1)), goals)
        self._t_onset = t
        self._onset_state = (np.array(x0, dtype=float), np.array(v0, dtype=float))
        self._rollout = np.empty((self._n_horizon + 1, n, self._dims))
        self._rollout[0] = self._state.x
        self._n_rollout = 1
        self._t_shown = 0.0

    def _cover(self, t: float) -> None:
        """Simulate far enough that every tempo reaches time t (up to the horizon)."""
        assert self._t_onset is not None
        elapsed = max(t - self._t_onset, 0.0)
        self._t_shown = max(self._t_shown, elapsed)
        k = int(np.ceil(elapsed * self._tempos[-1] / self.model_set.primitive.dt - 1e-9)) + 1
        self._advance(min(k, self._n_horizon))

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
    """The simulations from the onset in the observer's clock (each at its best tempo),
    shape (n_steps, n_hypotheses, d)."""
    rollout_dt: float
    tempos: Array
    """Each hypothesis' best tempo α at the end, shape (n_hypotheses,)."""
    support: Array | None = None
    """The data-support term Σ s after each sample (before μ and σ), shape (n,
    n_hypotheses), when it was computed (μ > 0 or ``keep_support``)."""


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
    return [format_label(a, o) for a in actions for o in objects]
