"""Nearest-neighbour recognition with open-end dynamic time warping.

For every hypothesis (action a, object o) the observed prefix, expressed
relative to the hypothesis' goal g = o + offset(a), is aligned with each
training demonstration of a (relative to its own end point) by an asymmetric
DTW in which every observed sample is matched exactly once and the
demonstration may advance by 0, 1 or 2 samples per observed sample (speeds
from 0× to 2×), with an open end. The hypothesis' error is the best
alignment's cost over the nearest demonstration, normalised exactly as the
CLP errors (∫‖·‖ dt / (ℓ τ)), so the same softmax and Υ rule apply. The
observation starts at the same causal onset as the CLP recognizer.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from clp.evaluation import Condition, Trace, apply_condition, movement_bounds
from clp.learning import ModelSet, demonstration
from clp.preprocess import CausalEstimator
from clp.recordings import Recording

Array = NDArray[np.float64]


@dataclass(frozen=True)
class DTWConfig:
    """Parameters of the DTW nearest-neighbour recognizer."""

    max_templates: int = 40
    """Demonstrations kept per action (a seeded random subset; bounds the cost)."""
    seed: int = 0
    """Seed of the subset."""
    error_time_constant: float = 0.004
    """τ (s) of the error normalisation, as for CLPs."""

    def __post_init__(self) -> None:
        if self.max_templates < 1:
            raise ValueError(f"max_templates must be >= 1, got {self.max_templates}")


@dataclass(frozen=True)
class DTWModelSet:
    """Templates per action: demonstrations in their goal-centred frame."""

    templates: Mapping[str, Array]
    """Action → shape (n_templates, max_len, d), NaN-padded."""
    clp: ModelSet = field(repr=False)
    config: DTWConfig = field(default_factory=DTWConfig)


def train_dtw(
    model_set: ModelSet, recordings: Sequence[Recording], config: DTWConfig | None = None
) -> DTWModelSet:
    """Collect the templates from the training recordings (same preprocessing as CLPs)."""
    config = config or DTWConfig()
    rng = np.random.default_rng(config.seed)
    demos = [demonstration(r, model_set.onset_speed, model_set.smoothing) for r in recordings]
    templates = {}
    for a in model_set.actions:
        mine = [d.x for d in demos if d.action == a]
        if not mine:
            raise ValueError(f"no training recordings of action {a!r}")
        if len(mine) > config.max_templates:
            keep = rng.choice(len(mine), config.max_templates, replace=False)
            mine = [mine[i] for i in sorted(keep)]
        length = max(len(m) for m in mine)
        arr = np.full((len(mine), length, mine[0].shape[1]), np.nan)
        for i, m in enumerate(mine):
            arr[i, : len(m)] = m
        templates[a] = arr
    return DTWModelSet(templates, model_set, config)


def _step(cost_so_far: Array, local: Array) -> Array:
    """One column of the asymmetric DTW: D_i(j) = c_i(j) + min(D(j), D(j−1), D(j−2))."""
    prev = cost_so_far
    best = prev.copy()
    best[..., 1:] = np.minimum(best[..., 1:], prev[..., :-1])
    best[..., 2:] = np.minimum(best[..., 2:], prev[..., :-2])
    return local + best


def dtw_trace(dtw: DTWModelSet, rec: Recording, condition: Condition = Condition()) -> Trace:
    """Recognize a recording by DTW nearest neighbour: same errors and decision rule."""
    ms = dtw.clp
    objects = {o: rec.object_position(o) for o in ms.objects}
    bounds = movement_bounds(rec.t, rec.wrist, ms)
    t, x, (onset, end) = apply_condition(rec.t, rec.wrist, bounds, condition)
    hyps = [(a, o) for a in ms.actions for o in ms.objects]
    goals = [objects[o] + ms.goal_offset(a) for a, o in hyps]
    est = CausalEstimator(ms.smoothing)
    scale = ms.length_scale * dtw.config.error_time_constant
    errors = np.zeros(len(hyps))
    acc: list[Array] | None = None
    rows, times, intervals = [], [], []
    t_prev = None
    for ti, xi in zip(t, x, strict=True):
        if not np.isnan(xi).any():
            if t_prev is not None:
                intervals = [*intervals[-15:], ti - t_prev]
            weight = min(float(np.median(intervals)), ti - t_prev) if intervals else 0.0
            t_prev = ti
            estimate = est.add(ti, xi)
            if estimate is not None:
                xh, vh = estimate
                if acc is None and est.onset_speed > ms.onset_speed:
                    acc = []
                    for (a, _), g in zip(hyps, goals, strict=True):
                        local = np.linalg.norm(dtw.templates[a] - (xh - g), axis=-1)
                        first = np.full(local.shape, np.inf)
                        first[:, 0] = 0.0
                        acc.append(first)
                elif acc is not None:
                    for i, ((a, _), g) in enumerate(zip(hyps, goals, strict=True)):
                        local = np.linalg.norm(dtw.templates[a] - (xh - g), axis=-1)
                        local = np.where(np.isnan(local), np.inf, local) * (weight / scale)
                        acc[i] = _step(acc[i], local)
                        errors[i] = acc[i].min()
        rows.append(errors.copy())
        times.append(ti)
    return Trace(
        rec.name, f"{rec.action}({rec.object})", np.asarray(times), np.asarray(rows), onset, end
    )
