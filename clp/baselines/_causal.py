"""The causal pass shared by the baselines: what an online observer has at each sample.

Neither baseline stamps an error before the CLP recognizer could have
started: the *onset-detection sample* j is the first causal estimate whose
onset-fit speed exceeds the recognizer's threshold
(:class:`clp.recognition.OnlineRecognizer`). Samples before j that a baseline
compares (backdated ones, already seen at j) are added at once in row j, as
``OnlineRecognizer.observe_all`` does, so no error and no decision is stamped
before j.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from statistics import median

import numpy as np
from numpy.typing import NDArray

from clp.learning import ModelSet
from clp.preprocess import CausalEstimator, SmoothingConfig
from clp.recognition import RecognitionConfig

Array = NDArray[np.float64]


@dataclass(frozen=True)
class CausalSamples:
    """Causal estimates at the observed samples that have one (n of them)."""

    rows: NDArray[np.int64]
    """Index of each sample in the observation, shape (n,)."""
    t: Array
    """Time stamps, shape (n,)."""
    x: Array
    """Causal positions x̂, shape (n, d)."""
    v: Array
    """Causal velocities, shape (n, d)."""
    weights: Array
    """Time weight of each sample (the recognizer's nominal interval), shape (n,)."""
    onset_speed: Array
    """Speed of the causal onset fit, shape (n,)."""


def causal_samples(t: Array, x: Array, smoothing: SmoothingConfig) -> CausalSamples:
    """Run :class:`CausalEstimator` over an observation (NaN rows unseen).

    Each sample's weight is the median of the last 16 sample intervals,
    capped by its own interval, as in :class:`clp.recognition.OnlineRecognizer`.
    """
    est = CausalEstimator(smoothing)
    rows, ts, xs, vs, ws, speeds = [], [], [], [], [], []
    intervals: deque[float] = deque(maxlen=16)
    t_prev: float | None = None
    for i, (ti, xi) in enumerate(zip(t, x, strict=True)):
        if np.isnan(xi).any():
            continue
        if t_prev is not None:
            intervals.append(ti - t_prev)
        weight = min(median(intervals), ti - t_prev) if t_prev is not None else 0.0
        t_prev = ti
        estimate = est.add(ti, xi)
        if estimate is None:
            continue
        rows.append(i)
        ts.append(ti)
        xs.append(estimate[0])
        vs.append(estimate[1])
        ws.append(weight)
        speeds.append(est.onset_speed)
    d = np.shape(x)[1]
    return CausalSamples(
        rows=np.asarray(rows, dtype=np.int64),
        t=np.asarray(ts, dtype=float),
        x=np.asarray(xs, dtype=float).reshape(-1, d),
        v=np.asarray(vs, dtype=float).reshape(-1, d),
        weights=np.asarray(ws, dtype=float),
        onset_speed=np.asarray(speeds, dtype=float),
    )


def onset_threshold(model_set: ModelSet, config: RecognitionConfig) -> float:
    """The onset-fit speed that starts the CLP recognizer's observation."""
    return config.onset_speed or model_set.online_onset_speed or model_set.onset_speed


def onset_detection(obs: CausalSamples, threshold: float) -> int | None:
    """Index (into ``obs``) of the first sample whose onset-fit speed exceeds ``threshold``."""
    above = np.flatnonzero(obs.onset_speed > threshold)
    return int(above[0]) if len(above) else None


def forward_fill(n: int, rows: NDArray[np.int64], values: Array) -> Array:
    """Rows (n, k) holding ``values[j]`` from ``rows[j]`` on, zeros before the first."""
    out = np.zeros((n, values.shape[1]))
    if len(rows) == 0:
        return out
    idx = np.full(n, -1)
    idx[rows] = np.arange(len(rows))
    idx = np.maximum.accumulate(idx)
    have = idx >= 0
    out[have] = values[idx[have]]
    return out


def errors_from(n: int, rows: NDArray[np.int64], running: Array, first_row: int) -> Array:
    """Running errors stamped from observation row ``first_row`` on, shape (n, k).

    Args:
        n: rows of the observation.
        rows: increasing observation row of each compared sample, shape (m,).
        running: running errors after each compared sample, shape (m, k).
        first_row: the earliest row that may hold an error (the detection
            sample's): samples before it count only from there on, so that
            row holds the sums of every sample up to it.
    """
    keep = rows >= first_row
    return forward_fill(n, rows[keep], running[keep])
