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

import numpy as np
from numpy.typing import NDArray

from clp.learning import ModelSet
from clp.preprocess import SmoothingConfig
from clp.recognition import CausalSamples, RecognitionConfig
from clp.recognition import causal_samples as recognition_causal_samples

Array = NDArray[np.float64]


def causal_samples(t: Array, x: Array, smoothing: SmoothingConfig) -> CausalSamples:
    """The samples of an observation (NaN rows unseen) that have a causal estimate, with
    the recognizer's weights: :func:`clp.recognition.causal_samples`, the same pass the
    CLP recognizer makes."""
    return recognition_causal_samples(t, x, smoothing).estimated()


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
