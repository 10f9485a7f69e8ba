"""Choosing the recognizer's defaults on the training split alone (cross-validation).

The recognizer has parameters the paper does not give: the error scale (κ of
the default, path-weighted recognizer; τ of the paper's, time-weighted one),
the weight c of the velocity error, and the length of the causal window (its
onset speed follows from the window by :func:`clp.learning.online_onset_speed`).
They are chosen here by a written procedure that reads only training recordings:

1. The training recordings are grouped by start position (single-linkage
   clusters of their first observed wrist sample, linked below
   ``start_link`` × the data's length scale ℓ), so that a held-out fold has
   starts its models never saw, as the test split has (§III.B: the test
   starts are new points of the same workspace). Data without repeated
   starts gives one group per recording: plain k-fold.
2. The groups are dealt into ``folds`` folds in a seeded random order (if that
   would leave an action with fewer than two training recordings in some
   fold — starts that go with the action, as in LASA where each shape starts
   in its own place — each action's recordings are dealt into the folds
   instead). For each fold a model set is learned from the other folds
   (:func:`clp.learning.train_model_set`, the same training configuration),
   and every held-out recording is recognized under the paper's protocol
   (observation cut at the movement's end, §IV.B), plain and under the
   tuning's conditions (by default replayed at 0.5× and 2×, and with 40 % of
   the movement occluded at the beginning and at the end: transformations of
   training recordings), once per causal window and velocity weight c with
   the default recognizer, and once per causal window with the paper's.
3. The error scale does not change a trace but its scale (errors are ∝ 1/κ,
   ∝ 1/τ), and the data-support term (:mod:`clp.data_support`) adds to it
   with weight μ, so every κ, μ and τ of the grids is read off the same
   traces (the support term is kept apart in them).
4. The rule: the candidate (window, c, μ, κ) with the highest score — the pooled
   success rate at Υ, averaged over the conditions — among those whose mean
   decision fraction on the plain observations is at most
   ``max_decision_fraction`` (0.4: the paper's "recognized before 50 % is
   completed on average", with a margin); ties go to the earlier decisions,
   then to the smaller scale. If no candidate decides early enough, the
   earliest one.
   The paper's recognizer gets its τ by the same rule at the chosen window
   (for the ablations and the baselines, which share its normalisation).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.cluster.hierarchy import fcluster, linkage

from clp.evaluation import Condition, Trace, outcomes_from_traces, traces
from clp.learning import (
    ModelSet,
    TrainingConfig,
    length_scale,
    online_onset_speed,
    prepare,
    train_model_set,
)
from clp.recognition import RecognitionConfig, hypothesis_labels
from clp.recordings import Dataset, Recording

Array = NDArray[np.float64]

#: Progress callback: a one-line message per step.
Progress = Callable[[str], None]


@dataclass(frozen=True)
class TuningConfig:
    """The grids and the rule of :func:`tune`."""

    folds: int = 3
    """Folds of the cross-validation over start positions."""
    error_path_constants: tuple[float, ...] = (
        0.0005, 0.00075, 0.001, 0.0015, 0.002, 0.003, 0.004, 0.006, 0.008, 0.012, 0.016,
        0.024, 0.032, 0.048,
    )  # fmt: skip
    """Grid of κ (the default recognizer's error scale)."""
    velocity_weights: tuple[float, ...] = (0.05, 0.15, 0.3)
    """Grid of c (the default recognizer's velocity weight)."""
    support_weights: tuple[float, ...] = (0.0, 0.01, 0.03, 0.1, 0.3)
    """Grid of μ (the default recognizer's data-support weight; 0: without it)."""
    error_time_constants: tuple[float, ...] = (
        0.001, 0.0015, 0.002, 0.0025, 0.003, 0.004, 0.005, 0.006, 0.008, 0.01, 0.015, 0.02,
    )  # fmt: skip
    """Grid of τ (s) (the paper's recognizer's error scale)."""
    causal_windows_s: tuple[float, ...] = (0.05, 0.1, 0.15)
    """Grid of causal window lengths (s, for a 1-s reach: scaled by the data's time scale)."""
    conditions: tuple[Condition, ...] = (
        Condition(),
        Condition(speed=0.5),
        Condition(speed=2.0),
        Condition("begin", 0.4),
        Condition("end", 0.4),
    )
    """The held-out recordings are recognized under each (the first must be the plain
    observation); a candidate's score is its mean success over them."""
    threshold: float = 4.0
    """Υ at which candidates are compared (the paper's)."""
    max_decision_fraction: float = 0.4
    """Largest acceptable mean decision fraction of the plain observations (the
    paper: before 50 % on average; 0.4 leaves a margin for new data)."""
    start_link: float = 0.1
    """Starts closer than this × ℓ belong to one group (one start position)."""
    seed: int = 0
    """Seeds the fold assignment and the fold models' training."""

    def __post_init__(self) -> None:
        if self.folds < 2:
            raise ValueError(f"folds must be >= 2, got {self.folds}")
        for name in ("error_path_constants", "error_time_constants", "causal_windows_s"):
            grid = getattr(self, name)
            if not grid or min(grid) <= 0:
                raise ValueError(f"{name} must be a non-empty grid of values > 0")
        for name in ("velocity_weights", "support_weights"):
            grid = getattr(self, name)
            if not grid or min(grid) < 0:
                raise ValueError(f"{name} must be a non-empty grid of values >= 0")
        if not self.threshold >= 1:
            raise ValueError(f"threshold must be >= 1, got {self.threshold}")
        if not 0 < self.max_decision_fraction <= 1:
            raise ValueError(
                f"max_decision_fraction must be in (0, 1], got {self.max_decision_fraction}"
            )
        if not self.start_link > 0:
            raise ValueError(f"start_link must be > 0, got {self.start_link}")
        if not self.conditions or self.conditions[0] != Condition():
            raise ValueError("conditions must start with the plain observation, Condition()")


@dataclass(frozen=True)
class Candidate:
    """One point of a grid and its cross-validated outcome."""

    recognizer: str
    """``default`` (path-weighted, tempo bank) or ``paper``."""
    causal_window_s: float
    velocity_weight: float
    support_weight: float
    """μ (0 for the paper's recognizer, which has no support term)."""
    error_scale: float
    """κ (default) or τ in s (paper)."""
    success_rate: float
    """Decided in time and right, over every held-out recording (plain observations)."""
    undecided: int
    mean_decision_fraction: float | None
    score: float
    """Mean success over the tuning's conditions."""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class TuningResult:
    """What :func:`tune` chose, and the grids it chose from."""

    chosen: Candidate
    """The default recognizer's choice."""
    chosen_paper: Candidate
    """The paper's recognizer's τ at the chosen window."""
    candidates: tuple[Candidate, ...]
    config: TuningConfig
    n_recordings: int
    """Training recordings used (each held out once)."""
    n_groups: int
    """Start-position groups found."""
    folds_by: str = "start positions"
    """``start positions`` (whole groups held out), or ``recordings`` when that would
    leave an action without training recordings in some fold (each action's
    recordings dealt into the folds)."""
    recordings: tuple[str, ...] = field(repr=False, default=())
    """Names of the recordings read (all from the training split)."""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record (written into the model set, printed by ``clp tune --json``)."""
        cfg = self.config
        return {
            "procedure": "clp.tuning.tune",
            "split": "train",
            "folds": cfg.folds,
            "groups": self.n_groups,
            "folds_by": self.folds_by,
            "n_recordings": self.n_recordings,
            "threshold": cfg.threshold,
            "max_decision_fraction": cfg.max_decision_fraction,
            "seed": cfg.seed,
            "chosen": self.chosen.to_dict(),
            "chosen_paper": self.chosen_paper.to_dict(),
            "candidates": [c.to_dict() for c in self.candidates],
        }


def start_groups(recordings: Sequence[Recording], link: float) -> NDArray[np.int64]:
    """Group index of each recording by its start (first observed wrist sample).

    Single-linkage clusters: two starts closer than ``link`` share a group.
    """
    starts = np.array([rec.wrist[np.flatnonzero(rec.wrist_visible)[0]] for rec in recordings])
    if len(starts) == 1:
        return np.zeros(1, dtype=np.int64)
    labels = fcluster(linkage(starts, method="single"), t=link, criterion="distance")
    _, index = np.unique(labels, return_inverse=True)
    return np.asarray(index, dtype=np.int64)


def assign_folds(groups: NDArray[np.int64], folds: int, seed: int) -> NDArray[np.int64]:
    """Fold of each recording: whole groups dealt round-robin in a seeded random order."""
    n_groups = int(groups.max()) + 1
    if n_groups < folds:
        raise ValueError(f"{n_groups} start positions cannot make {folds} folds")
    order = np.random.default_rng(seed).permutation(n_groups)
    fold_of_group = np.empty(n_groups, dtype=np.int64)
    fold_of_group[order] = np.arange(n_groups) % folds
    return fold_of_group[groups]


def stratified_folds(actions: Sequence[str | None], folds: int, seed: int) -> NDArray[np.int64]:
    """Fold of each recording: each action's recordings dealt round-robin in a seeded order."""
    rng = np.random.default_rng(seed)
    fold = np.empty(len(actions), dtype=np.int64)
    for action in dict.fromkeys(actions):
        mine = np.flatnonzero([a == action for a in actions])
        fold[rng.permutation(mine)] = np.arange(len(mine)) % folds
    return fold


def _every_action_trains(
    actions: Sequence[str | None], fold: NDArray[np.int64], folds: int
) -> bool:
    """Each fold leaves every action at least two training recordings."""
    for k in range(folds):
        inside = [a for a, f in zip(actions, fold, strict=True) if f != k]
        if any(inside.count(a) < 2 for a in set(actions)):
            return False
    return True


def scaled(trace: Trace, factor: float, support_weight: float = 0.0) -> Trace:
    """The trace with its errors multiplied by ``factor`` (a change of κ or τ), after
    adding its support term with weight μ (``support_weight``)."""
    errors = trace.errors
    if support_weight:
        if trace.support is None:
            raise ValueError(f"trace {trace.name!r} has no support term to weigh")
        errors = errors + support_weight * trace.support
    return replace(trace, errors=errors * factor, support=None)


def _references(config: TuningConfig) -> list[tuple[str, float, RecognitionConfig]]:
    """(recognizer, c, config with unit error scale) of every trace set."""
    u = config.threshold
    out = [
        (
            "default",
            c,
            RecognitionConfig(
                threshold=u,
                velocity_weight=c,
                error_path_constant=1.0,
                support_weight=0.0,
                keep_support=any(config.support_weights),
            ),
        )
        for c in config.velocity_weights
    ]
    return [*out, ("paper", 0.0, RecognitionConfig.paper(threshold=u, error_time_constant=1.0))]


def tune(
    dataset: Dataset,
    training: TrainingConfig | None = None,
    config: TuningConfig | None = None,
    workers: int = 1,
    progress: Progress | None = None,
) -> TuningResult:
    """Choose the recognizers' defaults by cross-validation on the training split.

    Only ``dataset.train()`` is read; the procedure is in the module docstring.

    Args:
        dataset: the data set; only its training recordings are used.
        training: how the fold models are learned (the final model's config).
        config: the grids and the rule.
        workers: processes for training and recognition.
        progress: called with a one-line message after each step.
    """
    training = training or TrainingConfig()
    config = config or TuningConfig()
    recordings = dataset.train()
    if not recordings:
        raise ValueError(f"data set {dataset.name!r} has no training recordings")
    prepared = prepare(recordings, training)
    groups = start_groups(recordings, config.start_link * length_scale(prepared.demos))
    windows = [w * prepared.time_scale for w in config.causal_windows_s]
    actions = [r.action for r in recordings]
    split_by = "start positions"
    try:
        fold = assign_folds(groups, config.folds, config.seed)
    except ValueError:
        fold = None
    if fold is None or not _every_action_trains(actions, fold, config.folds):
        # Starts that go with the action (one start per shape, say) would hold whole
        # actions out: deal each action's recordings into the folds instead.
        fold, split_by = stratified_folds(actions, config.folds, config.seed), "recordings"
    labels = hypothesis_labels(dataset.actions, dataset.objects)
    references = _references(config)
    conditions = list(config.conditions)
    held: dict[tuple[float, int], list[list[Trace]]] = {
        (w, r): [[] for _ in conditions] for w in windows for r in range(len(references))
    }
    for k in range(config.folds):
        inside = [r for r, f in zip(recordings, fold, strict=True) if f != k]
        outside = [r for r, f in zip(recordings, fold, strict=True) if f == k]
        sub = replace(dataset, recordings=tuple(inside), splits=("train",) * len(inside))
        model_set = train_model_set(sub, training, seed=config.seed + k, workers=workers)
        for w in windows:
            ms = with_causal_window(model_set, inside, w)
            for r, (_, _, reference) in enumerate(references):
                runs = traces(ms, outside, conditions, reference, workers)
                for i, trs in enumerate(runs):
                    held[(w, r)][i].extend(trs)
        if progress is not None:
            progress(f"fold {k + 1}/{config.folds}: {len(inside)} in, {len(outside)} held out")
    candidates = []
    for (w, r), per_condition in held.items():
        name, c, _ = references[r]
        grid = config.error_path_constants if name == "default" else config.error_time_constants
        mus = config.support_weights if name == "default" else (0.0,)
        for mu in mus:
            for sigma in grid:
                results = [
                    outcomes_from_traces(
                        [scaled(tr, 1.0 / sigma, mu) for tr in trs], labels, config.threshold
                    )
                    for trs in per_condition
                ]
                plain = results[0]
                score = float(np.mean([res.success_rate for res in results]))
                candidates.append(
                    Candidate(
                        name, w, c, mu, sigma, plain.success_rate, plain.undecided,
                        plain.mean_decision_fraction, score,
                    )
                )  # fmt: skip
    chosen = choose(
        [c for c in candidates if c.recognizer == "default"], config.max_decision_fraction
    )
    paper = [
        c
        for c in candidates
        if c.recognizer == "paper" and c.causal_window_s == chosen.causal_window_s
    ]
    return TuningResult(
        chosen=chosen,
        chosen_paper=choose(paper, config.max_decision_fraction),
        candidates=tuple(candidates),
        config=config,
        n_recordings=len(recordings),
        n_groups=int(groups.max()) + 1,
        folds_by=split_by,
        recordings=tuple(r.name for r in recordings),
    )


def choose(candidates: Sequence[Candidate], max_decision_fraction: float) -> Candidate:
    """The rule of step 4 of the module docstring."""

    def fraction(c: Candidate) -> float:
        return np.inf if c.mean_decision_fraction is None else c.mean_decision_fraction

    early = [c for c in candidates if fraction(c) <= max_decision_fraction]
    if not early:
        return min(candidates, key=lambda c: (fraction(c), c.error_scale))
    return min(early, key=lambda c: (-c.score, fraction(c), c.support_weight, c.error_scale))


def with_causal_window(
    model_set: ModelSet, recordings: Sequence[Recording], window_s: float
) -> ModelSet:
    """The model set with another causal window, and the onset speed that goes with it
    measured on ``recordings`` (its training recordings)."""
    smoothing = replace(model_set.smoothing, causal_window_s=window_s)
    return replace(
        model_set,
        smoothing=smoothing,
        online_onset_speed=online_onset_speed(recordings, model_set.onset_speed, smoothing),
    )


def apply_tuning(
    model_set: ModelSet, recordings: Sequence[Recording], result: TuningResult
) -> ModelSet:
    """The model set with the chosen defaults (its training ``recordings`` give the onset)."""
    tuned = with_causal_window(model_set, recordings, result.chosen.causal_window_s)
    return replace(
        tuned,
        error_path_constant=result.chosen.error_scale,
        velocity_weight=result.chosen.velocity_weight,
        support_weight=result.chosen.support_weight,
        error_time_constant=result.chosen_paper.error_scale,
        tuning=result.to_dict(),
    )
