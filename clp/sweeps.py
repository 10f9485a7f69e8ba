"""The experiments of §IV–VI as sweeps over traces, for CLPs and the baselines.

A sweep is a list of *jobs* — (method, condition, recognition config) — each
run over a set of recordings; every job gives one :class:`~clp.evaluation.Trace`
per recording. Traces hold the errors over time, which do not depend on Υ,
so every decision rule below (threshold grids, forced decisions, the
adaptive threshold under occlusion, accuracy vs fraction observed) reads its
decisions off the same traces.

Decision rules, all causal in what they use:

* :func:`outcomes_from_traces` (``clp.evaluation``): the first sample where
  rs_top1 / rs_top2 > Υ; with ``force`` the best hypothesis at the end of the
  observation when undecided (§V, suggestion 3);
* :func:`adaptive_outcomes`: Υ until the observer has missed the hand for
  more than ``gap_s``, then a lower Υ (§V, suggestion 2);
* :func:`prefix_accuracy`: the best hypothesis after the first p % of the
  movement (no threshold): how much of the movement a method needs.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import cast

import numpy as np
from numpy.typing import NDArray

from clp.baselines.dmp import DMPModelSet, dmp_trace
from clp.baselines.dtw import DTWModelSet, dtw_trace
from clp.evaluation import (
    Condition,
    EvaluationResult,
    Trace,
    apply_condition,
    movement_bounds,
    result_from_decisions,
    trace,
)
from clp.learning import ModelSet
from clp.recognition import RecognitionConfig, first_decision
from clp.recordings import Recording

Array = NDArray[np.float64]

#: Recognizers compared in the report, in display order: the default CLP recognizer
#: (tempo bank, path-weighted errors), the paper's (equal time stamps, eq. 11 over
#: time), and the two baselines.
METHODS: tuple[str, ...] = ("CLP", "CLP-paper", "DMP", "DTW")

Bounds = tuple[float, float]


@dataclass(frozen=True)
class Recognizers:
    """The learned recognizers compared on one data set."""

    model_set: ModelSet
    dmp: DMPModelSet | None = None
    dtw: DTWModelSet | None = None

    def available(self) -> tuple[str, ...]:
        """Methods that can run (CLP always; a baseline when trained)."""
        have = {
            "CLP": True,
            "CLP-paper": True,
            "DMP": self.dmp is not None,
            "DTW": self.dtw is not None,
        }
        return tuple(m for m in METHODS if have[m])


@dataclass(frozen=True)
class Job:
    """One recognizer run over a set of recordings under one condition."""

    method: str
    """One of :data:`METHODS`."""
    condition: Condition = Condition()
    config: RecognitionConfig = field(default_factory=RecognitionConfig)
    """Recognition parameters (onset speed, τ); Υ is applied later."""
    recordings: tuple[int, ...] = ()
    """Indices into the sweep's recordings; empty means all of them."""

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {self.method!r}")


def method_trace(
    recognizers: Recognizers,
    method: str,
    rec: Recording,
    condition: Condition = Condition(),
    config: RecognitionConfig | None = None,
    bounds: Bounds | None = None,
) -> Trace:
    """One recording's trace by ``method`` (``CLP``, ``DMP`` or ``DTW``)."""
    if method == "CLP":
        return trace(recognizers.model_set, rec, condition, config, bounds)
    if method == "CLP-paper":
        paper = RecognitionConfig.paper(threshold=(config or RecognitionConfig()).threshold)
        return trace(recognizers.model_set, rec, condition, paper, bounds)
    if method == "DMP" and recognizers.dmp is not None:
        return dmp_trace(recognizers.dmp, rec, condition, config, bounds)
    if method == "DTW" and recognizers.dtw is not None:
        return dtw_trace(recognizers.dtw, rec, condition, config, bounds)
    raise ValueError(f"method {method!r} is not available; have {recognizers.available()}")


#: Work shared with forked workers (recordings are deliberately not picklable).
_SHARED: dict[str, object] = {}


def _run_task(task: tuple[int, tuple[int, ...]]) -> tuple[int, list[tuple[int, Trace]]]:
    job_index, rec_indices = task
    work = cast(tuple[Recognizers, list[Recording], list[Bounds], list[Job]], _SHARED["work"])
    recognizers, recordings, bounds, jobs = work
    job = jobs[job_index]
    out = [
        (
            i,
            method_trace(
                recognizers, job.method, recordings[i], job.condition, job.config, bounds[i]
            ),
        )
        for i in rec_indices
    ]
    return job_index, out


def run_jobs(
    recognizers: Recognizers,
    recordings: Sequence[Recording],
    jobs: Sequence[Job],
    workers: int = 1,
    progress: Callable[[int], None] | None = None,
    chunk: int = 8,
    bounds: Sequence[Bounds] | None = None,
) -> list[list[Trace]]:
    """Traces of every job, in job order; each list follows the job's recordings.

    Args:
        workers: processes (``fork``); work is split in chunks of ``chunk``
            recordings so both cores stay busy to the end.
        progress: called with the number of traces finished after each chunk.
        bounds: each recording's movement (onset, end), if already known.
    """
    recordings = list(recordings)
    jobs = list(jobs)
    if bounds is None:
        bounds = [movement_bounds(r.t, r.wrist, recognizers.model_set) for r in recordings]
    tasks = []
    for j, job in enumerate(jobs):
        idx = job.recordings or tuple(range(len(recordings)))
        tasks += [(j, tuple(idx[k : k + chunk])) for k in range(0, len(idx), chunk)]
    tasks.sort(key=lambda task: jobs[task[0]].condition.speed)  # slow (long) observations first
    results: list[dict[int, Trace]] = [{} for _ in jobs]
    _SHARED["work"] = (recognizers, recordings, bounds, jobs)
    try:
        if workers <= 1:
            parts = map(_run_task, tasks)
            for j, part in parts:
                results[j].update(part)
                if progress is not None:
                    progress(len(part))
        else:
            ctx = multiprocessing.get_context("fork")
            with ctx.Pool(workers) as pool:
                for j, part in pool.imap_unordered(_run_task, tasks):
                    results[j].update(part)
                    if progress is not None:
                        progress(len(part))
    finally:
        _SHARED.clear()
    return [[res[i] for i in sorted(res)] for res in results]


def n_traces(jobs: Sequence[Job], n_recordings: int) -> int:
    """Number of traces :func:`run_jobs` computes (for a progress bar's total)."""
    return sum(len(j.recordings) or n_recordings for j in jobs)


def seen_mask(
    rec: Recording, model_set: ModelSet, condition: Condition, bounds: Bounds | None = None
) -> NDArray[np.bool_]:
    """Which samples of the transformed observation are seen, shape (n,)."""
    bounds = bounds or movement_bounds(rec.t, rec.wrist, model_set)
    _, x, _ = apply_condition(rec.t, rec.wrist, bounds, condition)
    return np.asarray(~np.isnan(x).any(axis=1), dtype=bool)


def occlusion_detected(t: Array, seen: NDArray[np.bool_], gap_s: float) -> NDArray[np.bool_]:
    """From which sample on the observer knows it has missed the hand for > ``gap_s``.

    At sample k the hand has been missing since the last sample seen before
    k (or since the first time stamp, when none was); a seen sample after a
    gap reveals it too. Once detected it stays detected.
    """
    t = np.asarray(t, dtype=float)
    if len(t) == 0:
        return np.zeros(0, dtype=bool)
    seen_t = np.where(seen, t, -np.inf)
    before = np.concatenate([[t[0]], np.maximum.accumulate(seen_t)[:-1]])
    before = np.maximum(before, t[0])
    return np.asarray(np.logical_or.accumulate((t - before) > gap_s), dtype=bool)


def adaptive_decision(
    tr: Trace,
    seen: NDArray[np.bool_],
    threshold: float,
    occluded_threshold: float,
    gap_s: float,
) -> tuple[int | None, float | None]:
    """(hypothesis, time) with Υ lowered to ``occluded_threshold`` once occlusion is detected.

    Every sample's errors are tested against the Υ in force at that sample,
    including the samples during a gap (the errors are then frozen, so a lower
    Υ can decide on what was seen before the hand disappeared).
    """
    if tr.errors.shape[0] == 0 or tr.errors.shape[1] < 2:
        return tr.decision(threshold)
    detected = occlusion_detected(tr.t, seen, gap_s)
    k = first_decision(tr.errors, np.where(detected, occluded_threshold, threshold))
    if k is None:
        return None, None
    return int(np.argmin(tr.errors[k])), float(tr.t[k])


def adaptive_outcomes(
    traces: Sequence[Trace],
    seen: Sequence[NDArray[np.bool_]],
    labels: Sequence[str],
    threshold: float,
    occluded_threshold: float,
    gap_s: float,
) -> EvaluationResult:
    """Metrics with the adaptive threshold of :func:`adaptive_decision`."""
    decisions = [
        adaptive_decision(tr, s, threshold, occluded_threshold, gap_s)
        for tr, s in zip(traces, seen, strict=True)
    ]
    return result_from_decisions(traces, labels, decisions)


def prefix_decision(tr: Trace, fraction: float) -> int | None:
    """The best hypothesis after the first ``fraction`` of the movement, or None.

    None when the observer has not started by then (all errors still equal).
    """
    limit = tr.onset + fraction * (tr.end - tr.onset)
    k = int(np.searchsorted(tr.t, limit + 1e-9, side="right")) - 1
    if k < 0:
        return None
    row = tr.errors[k]
    if np.ptp(row) == 0:
        return None
    return int(np.argmin(row))


def prefix_accuracy(
    traces: Sequence[Trace], labels: Sequence[str], fractions: Sequence[float]
) -> Array:
    """Fraction of traces whose best hypothesis after p of the movement is right, per p."""
    out = []
    for p in fractions:
        right = 0
        for tr in traces:
            k = prefix_decision(tr, p)
            right += k is not None and labels[k] == tr.true_label
        out.append(right / max(len(traces), 1))
    return np.asarray(out)


def success_grid(
    traces: Sequence[Trace], labels: Sequence[str], thresholds: Sequence[float]
) -> Array:
    """Success rate at each Υ of a grid, shape (n_thresholds,)."""
    from clp.evaluation import outcomes_from_traces

    return np.array([outcomes_from_traces(traces, labels, u).success_rate for u in thresholds])


def best_threshold(thresholds: Sequence[float], success: Array) -> tuple[float, float]:
    """(smallest Υ reaching the best success rate, that rate)."""
    success = np.asarray(success, dtype=float)
    k = int(np.flatnonzero(success >= success.max() - 1e-12)[0])
    return float(thresholds[k]), float(success[k])
