"""Evaluation of online recognition: occlusion and speed transforms, metrics (§IV–VI).

An observation is run once through the causal recognizer to get its error
trace; the decision for any threshold Υ is then read off the trace (errors do
not depend on Υ), so threshold sweeps cost nothing extra.

Occlusion (§V) hides a fraction of the *movement* (between onset and end by
the speed rule on the offline-smoothed recording):

* ``begin``: from the start of the recording to onset + F·duration — the
  mental simulation starts at the first sample seen after it;
* ``middle``: the centred window of F·duration; the simulation continues
  through it but the errors are not updated;
* ``end``: from onset + (1 − F)·duration to the end of the recording; a
  recording still undecided then stays undecided.

Speed (§VI): the time stamps are divided by the multiplier M, positions kept.

The observation ends where the movement ends (§IV.B: every recording, test
included, is truncated where the speed falls below the threshold): samples
after the end are dropped, so a recognizer cannot use the rest at the goal,
and a decision that comes only then is no decision. ``observe_rest`` keeps
them for comparison; a decision after the end is then counted as *late*, not
as a success. The rest before the onset is kept: the recognizer finds the
onset itself, causally.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from clp.learning import ModelSet
from clp.preprocess import movement_segment, smooth_velocity
from clp.recognition import (
    Decision,
    RecognitionConfig,
    first_decision,
    hypothesis_labels,
    recognize,
)
from clp.recordings import Recording

Array = NDArray[np.float64]

OCCLUSIONS = ("none", "begin", "middle", "end")

LATE_TOLERANCE = 1e-6
"""A decision fraction above 1 + this is after the movement's end (late)."""


@dataclass(frozen=True)
class Condition:
    """How an observation is transformed before recognition."""

    occlusion: str = "none"
    """One of ``none``, ``begin``, ``middle``, ``end``."""
    occluded_fraction: float = 0.0
    """Fraction F of the movement's duration that is hidden."""
    speed: float = 1.0
    """Speed multiplier M: time stamps are divided by it."""
    observe_rest: bool = False
    """Keep the samples after the movement's end (the rest at the goal). By
    default the observation ends where the movement ends, as in §IV.B."""

    def __post_init__(self) -> None:
        if self.occlusion not in OCCLUSIONS:
            raise ValueError(f"occlusion must be one of {OCCLUSIONS}, got {self.occlusion!r}")
        if not 0 <= self.occluded_fraction < 1:
            raise ValueError(f"occluded_fraction must be in [0, 1), got {self.occluded_fraction}")
        if not self.speed > 0:
            raise ValueError(f"speed must be > 0, got {self.speed}")


def movement_bounds(t: Array, x: Array, model_set: ModelSet) -> tuple[float, float]:
    """Onset and end time of the movement by the speed rule (offline smoothing)."""
    v = smooth_velocity(t, x, model_set.smoothing)
    onset, end = movement_segment(np.linalg.norm(v, axis=1), model_set.onset_speed)
    return float(t[onset]), float(t[end])


def apply_condition(
    t: Array, x: Array, bounds: tuple[float, float], condition: Condition
) -> tuple[Array, Array, tuple[float, float]]:
    """Transform an observation: speed first, then the cut at the movement's end, then
    occlusion (NaN rows).

    Returns:
        (t, x, (onset, end)) of the transformed observation.
    """
    t = np.asarray(t, dtype=float) / condition.speed
    onset, end = bounds[0] / condition.speed, bounds[1] / condition.speed
    x = np.array(x, dtype=float, copy=True)
    if not condition.observe_rest:
        keep = t <= end + 1e-9
        t, x = t[keep], x[keep]
    frac = condition.occluded_fraction
    if condition.occlusion != "none" and frac > 0:
        dur = end - onset
        if condition.occlusion == "begin":
            hide = t < onset + frac * dur
        elif condition.occlusion == "middle":
            mid = onset + 0.5 * dur
            hide = np.abs(t - mid) < 0.5 * frac * dur
        else:
            hide = t > onset + (1 - frac) * dur
        x[hide] = np.nan
    return t, x, (onset, end)


@dataclass(frozen=True)
class Trace:
    """A recognizer's error trace over one transformed observation."""

    name: str
    true_label: str
    t: Array
    errors: Array
    """Shape (n, n_hypotheses)."""
    onset: float
    """True movement onset (s) of the transformed observation."""
    end: float
    support: Array | None = None
    """The data-support term before μ and σ (``RecognitionResult.support``), when the
    recognizer kept it."""

    def decision(self, threshold: float) -> tuple[int | None, float | None]:
        """(hypothesis index, decision time) for threshold Υ, or (None, None)."""
        if self.errors.shape[0] == 0:
            return None, None
        if self.errors.shape[1] < 2:  # as clp.recognition.decide: decided once started
            started = np.flatnonzero(self.errors[:, 0] != 0)
            return (0, float(self.t[started[0]])) if started.size else (None, None)
        k = first_decision(self.errors, threshold)
        if k is None:
            return None, None
        return int(np.argmin(self.errors[k])), float(self.t[k])

    def forced_decision(self) -> int | None:
        """The best hypothesis at the end of the observation (§V suggestion 3)."""
        if self.errors.shape[0] == 0 or not np.any(self.errors[-1]):
            return None
        return int(np.argmin(self.errors[-1]))


def trace(
    model_set: ModelSet,
    rec: Recording,
    condition: Condition = Condition(),
    config: RecognitionConfig | None = None,
    bounds: tuple[float, float] | None = None,
) -> Trace:
    """Run the causal recognizer over a whole transformed recording.

    Args:
        bounds: the recording's movement (onset, end) if already known; by
            default computed with :func:`movement_bounds`.
    """
    if rec.action is None or rec.object is None:
        raise ValueError(f"recording {rec.name!r} has no action/object label")
    objects = {o: rec.object_position(o) for o in model_set.objects}
    bounds = bounds or movement_bounds(rec.t, rec.wrist, model_set)
    t, x, (onset, end) = apply_condition(rec.t, rec.wrist, bounds, condition)
    result = recognize(model_set, t, x, objects, config)
    return Trace(
        name=rec.name,
        true_label=rec.label,
        t=result.t,
        errors=result.errors,
        onset=onset,
        end=end,
        support=result.support,
    )


@dataclass(frozen=True)
class Outcome:
    """One recording's recognition outcome."""

    name: str
    true_label: str
    predicted_label: str | None
    decision_fraction: float | None
    """(t_decision − onset) / duration, or None if undecided."""

    @property
    def late(self) -> bool:
        """Decided only after the movement had ended (possible only when the rest is observed)."""
        return is_late(self.decision_fraction)

    @property
    def correct(self) -> bool:
        """Decided in time (by the movement's end) and right."""
        return self.predicted_label == self.true_label and not self.late


@dataclass(frozen=True)
class EvaluationResult:
    """Metrics over a set of recordings (`clp evaluate --json` prints them)."""

    labels: tuple[str, ...]
    outcomes: tuple[Outcome, ...]
    confusion: Array = field(repr=False)
    """Counts, shape (n_labels, n_labels + 2): true label × label decided in time, then
    the columns ``late`` (decided after the movement's end) and ``undecided``."""

    @property
    def n(self) -> int:
        """Number of recordings."""
        return len(self.outcomes)

    @property
    def success_rate(self) -> float:
        """Decided and correct / n."""
        return sum(o.correct for o in self.outcomes) / max(self.n, 1)

    @property
    def undecided(self) -> int:
        """Number of recordings left undecided."""
        return sum(o.predicted_label is None for o in self.outcomes)

    @property
    def late(self) -> int:
        """Number of recordings decided only after the movement's end (not successes)."""
        return sum(o.late for o in self.outcomes)

    @property
    def mean_decision_fraction(self) -> float | None:
        """Mean of the decision fractions over decided recordings (late ones included)."""
        fr = [o.decision_fraction for o in self.outcomes if o.decision_fraction is not None]
        return float(np.mean(fr)) if fr else None

    @property
    def mean_success_fraction(self) -> float | None:
        """Mean of the decision fractions over the successes (≤ 1 by definition)."""
        fr = [
            o.decision_fraction
            for o in self.outcomes
            if o.correct and o.decision_fraction is not None
        ]
        return float(np.mean(fr)) if fr else None

    def to_dict(self) -> dict:
        """JSON-ready summary with the keys of ``clp evaluate --json``."""
        return {
            "n": self.n,
            "success_rate": self.success_rate,
            "late": self.late,
            "undecided": self.undecided,
            "mean_decision_fraction": self.mean_decision_fraction,
            "mean_success_fraction": self.mean_success_fraction,
            "confusion": {
                "labels": list(self.labels),
                "columns": [*self.labels, "late", "undecided"],
                "matrix": self.confusion.astype(int).tolist(),
            },
        }


def decision_fraction(t_decision: float, onset: float, end: float) -> float:
    """How far into the movement a decision came: (t − onset) / (end − onset); > 1 is late."""
    return (t_decision - onset) / max(end - onset, 1e-9)


def is_late(fraction: float | None) -> bool:
    """A decision at this fraction of the movement came after its end."""
    return fraction is not None and fraction > 1 + LATE_TOLERANCE


def movement_fraction(t: Array, x: Array, model_set: ModelSet, t_decision: float) -> float | None:
    """The decision fraction of a decision at ``t_decision`` in this observation's movement
    (the speed rule on the whole observation), or None if the hand never moved."""
    try:
        onset, end = movement_bounds(t, x, model_set)
    except ValueError:
        return None
    return decision_fraction(t_decision, onset, end)


def decision_summary(decision: Decision, fraction: float | None) -> dict[str, Any]:
    """A decision as JSON: its hypothesis, time, fraction of the movement and whether it
    was late (null while the fraction is unknown)."""
    return {
        "action": decision.action,
        "object": decision.object,
        "label": decision.label,
        "t": decision.t,
        "fraction": fraction,
        "late": None if fraction is None else is_late(fraction),
    }


def outcomes_from_traces(
    traces: Sequence[Trace], labels: Sequence[str], threshold: float, force: bool = False
) -> EvaluationResult:
    """Decisions at threshold Υ for precomputed traces.

    Args:
        force: decide on the best hypothesis at the end when undecided (§V, 3).
    """
    decisions = []
    for tr in traces:
        k, t_dec = tr.decision(threshold)
        if k is None and force:
            k = tr.forced_decision()
            t_dec = float(tr.t[-1]) if k is not None else None
        decisions.append((k, t_dec))
    return result_from_decisions(traces, labels, decisions)


def result_from_decisions(
    traces: Sequence[Trace],
    labels: Sequence[str],
    decisions: Sequence[tuple[int | None, float | None]],
) -> EvaluationResult:
    """Metrics of given (hypothesis index, decision time) per trace."""
    index = {lab: i for i, lab in enumerate(labels)}
    late, undecided = len(labels), len(labels) + 1
    confusion = np.zeros((len(labels), len(labels) + 2))
    outcomes = []
    for tr, (k, t_dec) in zip(traces, decisions, strict=True):
        pred = labels[k] if k is not None else None
        frac = None
        if t_dec is not None:
            frac = decision_fraction(t_dec, tr.onset, tr.end)
        outcome = Outcome(tr.name, tr.true_label, pred, frac)
        outcomes.append(outcome)
        column = undecided if pred is None else late if outcome.late else index[pred]
        confusion[index[tr.true_label], column] += 1
    return EvaluationResult(tuple(labels), tuple(outcomes), confusion)


#: Work shared with forked worker processes (recordings are not picklable by design).
_SHARED: dict[
    str, tuple[ModelSet, Sequence[Recording], Sequence[Condition], RecognitionConfig | None]
] = {}


def _traces_chunk(worker: int, workers: int) -> list[list[Trace]]:
    model_set, recordings, conditions, config = _SHARED["work"]
    mine = recordings[worker::workers]
    return [[trace(model_set, r, c, config) for r in mine] for c in conditions]


def traces(
    model_set: ModelSet,
    recordings: Sequence[Recording],
    conditions: Sequence[Condition] = (Condition(),),
    config: RecognitionConfig | None = None,
    workers: int = 1,
) -> list[list[Trace]]:
    """Traces for every condition × recording, in that nesting, using ``workers`` processes."""
    recordings = list(recordings)
    conditions = list(conditions)
    _SHARED["work"] = (model_set, recordings, conditions, config)
    try:
        if workers <= 1 or len(recordings) < 2:
            return _traces_chunk(0, 1)
        ctx = multiprocessing.get_context("fork")
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
            parts = list(pool.map(_traces_chunk, range(workers), [workers] * workers))
    finally:
        _SHARED.clear()
    out: list[list[Trace]] = []
    for ci in range(len(conditions)):
        merged: list[Trace | None] = [None] * len(recordings)
        for w, part in enumerate(parts):
            for j, tr in enumerate(part[ci]):
                merged[w + j * workers] = tr
        out.append([tr for tr in merged if tr is not None])
    return out


def evaluate(
    model_set: ModelSet,
    recordings: Sequence[Recording],
    condition: Condition = Condition(),
    config: RecognitionConfig | None = None,
    workers: int = 1,
) -> EvaluationResult:
    """Success rate, undecided count, decision fraction and confusion over recordings."""
    config = config or RecognitionConfig()
    labels = hypothesis_labels(model_set.actions, model_set.objects)
    (trs,) = traces(model_set, recordings, [condition], config, workers)
    return outcomes_from_traces(trs, labels, config.threshold)
