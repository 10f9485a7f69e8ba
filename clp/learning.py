"""Learning CLPs from demonstrations (eq. 10, §II.C, §III.B–D).

One CLP per action is learned from every demonstration of that action, each
translated into the goal-centred frame of its own end point (the paper: "the
last point of the trajectory is used as the goal point"). The action's goal
offset — where the hand ends relative to the acted object — is the mean of the
demonstrations' end points in their object's frame (§III.D).

The forcing term f(z) is learned with LWPR by epochs in shuffled order until
a held-out part of the training demonstrations stops improving for
``patience`` epochs (§III.C).
"""

from __future__ import annotations

import dataclasses
import functools
import multiprocessing
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from clp.lwpr import LWPR, LWPRConfig
from clp.preprocess import (
    SmoothingConfig,
    causal_fits,
    movement_segment,
    smooth_derivatives,
    speed_threshold,
)
from clp.primitive import (
    Forcing,
    PrimitiveConfig,
    forcing_targets,
    goal_centred_state,
    weighting_factor,
)
from clp.recordings import Dataset, Recording

Array = NDArray[np.float64]

#: Progress callback: (action, epoch, validation nMSE).
Progress = Callable[[str, int, float], None]


@dataclass(frozen=True)
class TrainingConfig:
    """How CLPs are learned; defaults follow the paper and the reference LWPR."""

    primitive: PrimitiveConfig = field(default_factory=PrimitiveConfig)
    """Dynamics; its ``length_scale`` is replaced by the one measured on the data."""
    smoothing: SmoothingConfig = field(default_factory=SmoothingConfig)
    """Smoothing and the onset/end speed rule (windows for a 1-s reach)."""
    time_scale: float | None = None
    """s: the data's movement duration relative to a 1-s reach; K, D, p0, p2 and
    the smoothing windows (written for a 1-s reach) are scaled by it. None
    derives it from the demonstrations: their median duration / 1 s."""
    init_D: float = 10.0
    """LWPR's initial distance metric on range-normalised inputs. Wider than
    the reference's 25: on the paper-protocol set it gives ~80 receptive fields
    per output instead of ~320 and rollouts that stay closer to held-out
    demonstrations (median 2.4 vs 3.9 cm)."""
    w_gen: float = 0.1
    """LWPR's activation below which a new receptive field is created (default)."""
    sample_stride: int = 2
    """Use every n-th sample of a 1-s reach recorded at 100 Hz: consecutive
    samples are nearly identical inputs, so this halves training time at no
    loss. For other rates and time scales the stride keeps the same samples per
    movement (:func:`effective_stride`)."""
    max_epochs: int = 100
    """The paper's maximum number of epochs."""
    patience: int = 10
    """Epochs without improvement on the held-out part before stopping (paper: 10)."""
    validation_fraction: float = 0.15
    """Fraction of each action's demonstrations held out for early stopping."""
    support_low: float = 0.02
    """Largest LWPR activation at which the forcing term is fully off."""
    support_high: float = 0.2
    """Largest LWPR activation from which the forcing term is fully on."""

    def __post_init__(self) -> None:
        if self.max_epochs < 1:
            raise ValueError(f"max_epochs must be >= 1, got {self.max_epochs}")
        if self.sample_stride < 1:
            raise ValueError(f"sample_stride must be >= 1, got {self.sample_stride}")
        if self.patience < 1:
            raise ValueError(f"patience must be >= 1, got {self.patience}")
        if not 0 < self.validation_fraction < 1:
            raise ValueError(
                f"validation_fraction must be in (0, 1), got {self.validation_fraction}"
            )
        if self.time_scale is not None and not self.time_scale > 0:
            raise ValueError(f"time_scale must be > 0, got {self.time_scale}")
        if not 0 <= self.support_low < self.support_high <= 1:
            raise ValueError("need 0 <= support_low < support_high <= 1")


@dataclass(frozen=True)
class Demonstration:
    """One demonstration, truncated to its movement, in its goal-centred frame.

    Attributes:
        t: time stamps from the onset, shape (n,).
        x: positions relative to the demonstration's own goal, shape (n, d).
        v: velocities, shape (n, d).
        a: accelerations, shape (n, d).
        end_offset: end point relative to the acted object, shape (d,).
    """

    action: str
    object: str
    t: Array
    x: Array
    v: Array
    a: Array
    end_offset: Array

    @property
    def duration(self) -> float:
        """Movement duration (s) between onset and end."""
        return float(self.t[-1] - self.t[0])


def peak_speeds(recordings: Sequence[Recording], smoothing: SmoothingConfig) -> Array:
    """Peak smoothed wrist speed of each recording, shape (n,)."""
    out = []
    for rec in recordings:
        _, v, _ = smooth_derivatives(rec.t, rec.wrist, smoothing)
        out.append(np.linalg.norm(v, axis=1).max())
    return np.asarray(out)


def demonstration(rec: Recording, threshold: float, smoothing: SmoothingConfig) -> Demonstration:
    """Preprocess one recording: smooth, truncate by speed, translate to its end point."""
    if rec.action is None or rec.object is None:
        raise ValueError(f"recording {rec.name!r} has no action/object label")
    x, v, a = smooth_derivatives(rec.t, rec.wrist, smoothing)
    onset, end = movement_segment(np.linalg.norm(v, axis=1), threshold)
    if end - onset < 5:
        raise ValueError(f"recording {rec.name!r}: movement of {end - onset + 1} samples")
    seg = slice(onset, end + 1)
    goal = x[end]
    return Demonstration(
        action=rec.action,
        object=rec.object,
        t=rec.t[seg] - rec.t[onset],
        x=x[seg] - goal,
        v=v[seg],
        a=a[seg],
        end_offset=goal - rec.object_position(rec.object),
    )


def demonstrations(
    recordings: Sequence[Recording], smoothing: SmoothingConfig
) -> tuple[float, list[Demonstration]]:
    """The data set's onset/end speed threshold and every recording as a demonstration."""
    threshold = speed_threshold(peak_speeds(recordings, smoothing), smoothing)
    return threshold, [demonstration(r, threshold, smoothing) for r in recordings]


REFERENCE_DURATION = 1.0
"""The movement duration (s) the time constants of ``PrimitiveConfig`` and
``SmoothingConfig`` are written for: a human reach."""


@dataclass(frozen=True)
class Prepared:
    """The training recordings as demonstrations, with what was derived from them."""

    time_scale: float
    """s: the demonstrations' median duration / :data:`REFERENCE_DURATION` (or the
    configured one)."""
    smoothing: SmoothingConfig
    """The smoothing with its windows scaled by s."""
    threshold: float
    """The onset/end speed threshold."""
    demos: list[Demonstration]


def prepare(recordings: Sequence[Recording], config: TrainingConfig) -> Prepared:
    """Derive the data's time scale and speed threshold, then cut every recording.

    The time scale comes from a first pass with the configured (1-s) windows:
    the median duration of the movements; the windows are scaled by it and the
    recordings cut again. Nothing here depends on the length or time unit of
    the data: the threshold is relative to the peak speeds and the windows to
    the movements' duration.
    """
    scale = config.time_scale
    if scale is None:
        _, first = demonstrations(recordings, config.smoothing)
        scale = float(np.median([d.duration for d in first])) / REFERENCE_DURATION
        if not scale > 0:
            raise ValueError("the demonstrations have no duration")
    smoothing = config.smoothing.time_scaled(scale)
    threshold, demos = demonstrations(recordings, smoothing)
    return Prepared(scale, smoothing, threshold, demos)


def length_scale(demos: Sequence[Demonstration]) -> float:
    """ℓ: the median onset-to-goal distance of the demonstrations."""
    return float(np.median([np.linalg.norm(d.x[0]) for d in demos]))


def training_samples(
    demos: Sequence[Demonstration], config: PrimitiveConfig
) -> tuple[Array, Array]:
    """Inputs z and targets f (eq. 10) pooled over demonstrations.

    Samples whose w_f is below ``config.wf_min`` are left out (see PrimitiveConfig).

    Returns:
        (Z, F) with shapes (n, 2·d) and (n, d).
    """
    zs, fs = [], []
    for demo in demos:
        goal = np.zeros(demo.x.shape[1])
        wf = weighting_factor(demo.t, demo.x, demo.v, goal, config)
        keep = wf >= config.wf_min
        zs.append(goal_centred_state(demo.x, demo.v, goal)[keep])
        fs.append(forcing_targets(demo.x, demo.v, demo.a, goal, wf, config)[keep])
    return np.concatenate(zs), np.concatenate(fs)


def nmse(pred: Array, target: Array) -> float:
    """Normalised mean squared error averaged over outputs (population variance)."""
    var = np.var(target, axis=0)
    return float(np.mean(np.mean((pred - target) ** 2, axis=0) / np.where(var > 0, var, 1.0)))


def _range_norm(values: Array) -> Array:
    half_range = 0.5 * (values.max(axis=0) - values.min(axis=0))
    return np.where(half_range > 0, half_range, 1.0)


def fit_forcing(
    z: Array,
    f: Array,
    z_val: Array,
    f_val: Array,
    config: TrainingConfig,
    seed: int,
    on_epoch: Callable[[int, float], None] | None = None,
) -> tuple[LWPR, int, float]:
    """Learn f(z) with LWPR by shuffled epochs and early stopping.

    Returns:
        (best model, epochs run, its validation nMSE).
    """
    n_in, n_out = z.shape[1], f.shape[1]
    lwpr_config = LWPRConfig(
        n_in=n_in,
        n_out=n_out,
        init_D=np.eye(n_in) * config.init_D,
        init_alpha=np.full((n_in, n_in), 50.0),
        w_gen=config.w_gen,
        norm_in=_range_norm(np.concatenate([z, z_val])),
        norm_out=_range_norm(np.concatenate([f, f_val])),
    )
    model = LWPR(lwpr_config)
    rng = np.random.default_rng(seed)
    best_state, best_score, since_best, epoch = None, np.inf, 0, 0
    for epoch in range(1, config.max_epochs + 1):
        order = rng.permutation(len(z))
        model.update_many(z[order], f[order])
        score = nmse(model.predict_batch(z_val), f_val)
        if on_epoch is not None:
            on_epoch(epoch, score)
        if score < best_score:
            best_state, best_score, since_best = model.to_state(), score, 0
        else:
            since_best += 1
            if since_best >= config.patience:
                break
    assert best_state is not None
    return LWPR.from_state(best_state), epoch, float(best_score)


@dataclass(frozen=True)
class ActionModel:
    """The learned CLP of one action."""

    name: str
    forcing_model: LWPR
    goal_offset: Array
    """Mean end point relative to the acted object, shape (d,)."""
    n_demonstrations: int
    mean_duration: float
    """Mean movement duration (s) of the demonstrations (used by the DMP baseline)."""
    epochs: int
    validation_nmse: float


@dataclass(frozen=True)
class ModelSet:
    """Every action's CLP, with the configuration they were learned with."""

    actions: tuple[str, ...]
    objects: tuple[str, ...]
    dims: int
    models: Mapping[str, ActionModel]
    primitive: PrimitiveConfig
    """Dynamics, with the data's length scale."""
    smoothing: SmoothingConfig
    onset_speed: float
    """Speed (m/s) that marks the start and end of a movement for this data."""
    training: TrainingConfig
    dataset_name: str = ""
    online_onset_speed: float | None = None
    """Speed of the causal onset fit that starts online observation: the
    offline onset speed, raised above the largest causal speed seen at rest in
    the training recordings (×1.25) so marker noise cannot start it (§V,
    suggestion 1). None means ``onset_speed``."""
    error_time_constant: float | None = None
    """τ (s) of the paper's recognizer (time weighting) chosen for this model set
    on its training split (:func:`clp.tuning.tune`); None means the library's
    default (``clp.recognition.DEFAULT_ERROR_TIME_CONSTANT``)."""
    error_path_constant: float | None = None
    """κ of the default recognizer (path weighting), chosen as τ; None: the default."""
    velocity_weight: float | None = None
    """c of the default recognizer, chosen as τ; None: the default."""
    support_weight: float | None = None
    """μ of the default recognizer's data-support term (:mod:`clp.data_support`), chosen
    as τ; None: the default (``clp.recognition.DEFAULT_SUPPORT_WEIGHT``)."""
    time_scale: float = 1.0
    """s: how much longer than a 1-s reach this data's movements are; the
    primitive's and the smoothing's time constants are scaled by it, and so are
    the recognizer's simulation horizon and the tuning's causal windows."""
    tuning: Mapping[str, Any] | None = None
    """How the recognition defaults were chosen (:meth:`clp.tuning.TuningResult.to_dict`),
    or None when they were not tuned."""

    @property
    def config(self) -> PrimitiveConfig:
        """The primitive's configuration (alias of ``primitive``)."""
        return self.primitive

    @property
    def length_scale(self) -> float:
        """ℓ: median onset-to-goal distance of the training demonstrations."""
        return self.primitive.length_scale

    def goal_offset(self, action: str) -> Array:
        """Goal of ``action`` relative to the acted object's centre, shape (d,)."""
        return self._model(action).goal_offset.copy()

    def goal(self, action: str, object_position: Array) -> Array:
        """Goal of ``action`` on an object at ``object_position``."""
        return np.asarray(object_position, dtype=float) + self._model(action).goal_offset

    def forcing(self, action: str) -> Forcing:
        """The learned forcing term of ``action``, with its data support."""
        return lwpr_forcing(self._model(action).forcing_model, self.training)

    def _model(self, action: str) -> ActionModel:
        try:
            return self.models[action]
        except KeyError:
            raise ValueError(f"unknown action {action!r}; known: {list(self.actions)}") from None


def support_table(model: LWPR) -> tuple[Array, Array, bool, Array]:
    """Centres, metrics, diagonality and input normalisation of the trustworthy RFs.

    Cached per model and number of training samples seen (a model that learns
    more gets a new table).

    Returns:
        (c, D, diag, norm_in): c shape (K, N) and D shape (K, N, N) over every
        output's trustworthy receptive fields (normalised input units).
    """
    return _support_table(model, model.n_data)


@functools.lru_cache(maxsize=64)
def _support_table(model: LWPR, n_data: int) -> tuple[Array, Array, bool, Array]:
    local = model.local_models()
    c = np.ascontiguousarray(np.concatenate([lm.centre for lm in local]))
    d = np.ascontiguousarray(np.concatenate([lm.metric for lm in local]))
    diag = bool(np.all(d == d * np.eye(d.shape[-1])))
    return c, d, diag, np.asarray(model.config.norm_in, dtype=float)


def support_distance(model: LWPR) -> Callable[[Array], Array]:
    """The smallest Mahalanobis distance q to a trustworthy receptive field, as a function of z.

    Built once from the model's state: returns a function mapping inputs of
    shape (n, N) to min_k (x − c_k)ᵀ D_k (x − c_k) over every output's
    trustworthy receptive fields (x: z in LWPR's normalised units), shape (n,);
    infinite for a model without any.
    """
    c, d, diag, norm_in = support_table(model)

    def distance(z: Array) -> Array:
        if len(c) == 0:
            return np.full(z.shape[0], np.inf)
        return _smallest_distance(np.ascontiguousarray(z, dtype=float), norm_in, c, d, diag)

    return distance


def activation_support(model: LWPR) -> Callable[[Array], Array]:
    """The largest activation of any trustworthy receptive field, as a function of z.

    Built once from the model's state: returns a function mapping inputs of
    shape (n, N) to the largest w_k = exp(−½ (x − c_k)ᵀ D_k (x − c_k)) over
    every output's trustworthy receptive fields, shape (n,), in [0, 1].
    """
    distance = support_distance(model)

    def support(z: Array) -> Array:
        return np.exp(-0.5 * distance(z))

    return support


@njit(cache=True)
def _smallest_distance(z, norm_in, c, d, diag):  # pragma: no cover - compiled
    """min_k (x − c_k)ᵀ D_k (x − c_k) per row of z (x = z / norm_in), with early exit."""
    n, dim = z.shape
    out = np.empty(n)
    x = np.empty(dim)
    for b in range(n):
        for i in range(dim):
            x[i] = z[b, i] / norm_in[i]
        best = np.inf
        for k in range(c.shape[0]):
            q = 0.0
            if diag:
                for i in range(dim):
                    dx = x[i] - c[k, i]
                    q += d[k, i, i] * dx * dx
                    if q >= best:
                        break
            else:
                for i in range(dim):
                    dxi = x[i] - c[k, i]
                    for j in range(dim):
                        q += dxi * d[k, i, j] * (x[j] - c[k, j])
            if q < best:
                best = q
        out[b] = best
    return out


def lwpr_forcing(model: LWPR, config: TrainingConfig) -> Forcing:
    """Wrap an LWPR model as a :data:`~clp.primitive.Forcing`.

    The support is 0 where LWPR's largest activation is below ``support_low``
    and 1 above ``support_high`` (linear in between): far from the
    demonstrations the primitive falls back to the spring–damper.
    """
    lo, hi = config.support_low, config.support_high
    max_activation = activation_support(model)

    def forcing(z: Array) -> tuple[Array, Array]:
        return model.predict_batch(z), np.clip((max_activation(z) - lo) / (hi - lo), 0.0, 1.0)

    return forcing


def effective_stride(demos: Sequence[Demonstration], config: TrainingConfig) -> int:
    """The stride that takes as many samples per movement as ``sample_stride`` does on a
    1-s reach at 100 Hz: it grows with the sampling rate and the time scale."""
    dt = float(np.median([np.median(np.diff(d.t)) for d in demos if len(d.t) > 1]))
    scale = config.time_scale or 1.0
    return max(1, round(config.sample_stride * 0.01 * scale / dt))


def _train_action(
    action: str,
    train: Sequence[Demonstration],
    val: Sequence[Demonstration],
    primitive: PrimitiveConfig,
    config: TrainingConfig,
    seed: int,
    progress: Progress | None = None,
) -> ActionModel:
    z, f = training_samples(train, primitive)
    stride = effective_stride(train, config)
    z, f = z[::stride], f[::stride]
    z_val, f_val = training_samples(val, primitive)
    hook = None if progress is None else (lambda e, s: progress(action, e, s))
    model, epochs, score = fit_forcing(z, f, z_val, f_val, config, seed, hook)
    every = [*train, *val]
    return ActionModel(
        name=action,
        forcing_model=model,
        goal_offset=np.mean([d.end_offset for d in every], axis=0),
        n_demonstrations=len(every),
        mean_duration=float(np.mean([d.duration for d in every])),
        epochs=epochs,
        validation_nmse=score,
    )


def rest_speed(
    recordings: Sequence[Recording], threshold: float, smoothing: SmoothingConfig
) -> float:
    """Largest causal onset-fit speed in the rest before each movement (up to 0.1 s before
    its onset by the offline ``threshold``), over recordings."""
    peak = 0.0
    for rec in recordings:
        _, v, _ = smooth_derivatives(rec.t, rec.wrist, smoothing)
        onset, _ = movement_segment(np.linalg.norm(v, axis=1), threshold)
        rest = rec.t < rec.t[onset] - 0.1
        seen = rest & ~np.isnan(rec.wrist).any(axis=1)
        if seen.sum() < 2:
            continue
        valid, _, _, speed = causal_fits(
            rec.t[seen], np.ascontiguousarray(rec.wrist[seen]), smoothing.causal_window_s,
            smoothing.causal_order, smoothing.onset_order, smoothing.causal_order + 2,
            0.75 * smoothing.causal_window_s,
        )  # fmt: skip
        if valid.any():
            peak = max(peak, float(speed[valid].max()))
    return peak


def online_onset_speed(
    recordings: Sequence[Recording], threshold: float, smoothing: SmoothingConfig
) -> float:
    """The speed of the causal onset fit that starts an observation (see
    ``ModelSet.online_onset_speed``): the offline threshold, raised to 1.25 × the
    largest causal speed at rest in ``recordings``."""
    return max(threshold, 1.25 * rest_speed(recordings, threshold, smoothing))


def _train_action_portable(*job: Any) -> tuple[dict, dict]:
    """:func:`_train_action` (without progress) in a worker process; returns plain arrays
    and fields."""
    model = _train_action(*job)
    fields = {f.name: getattr(model, f.name) for f in dataclasses.fields(model)}
    return fields.pop("forcing_model").to_state(), fields


def train_model_set(
    dataset: Dataset,
    config: TrainingConfig | None = None,
    seed: int = 0,
    workers: int = 1,
    progress: Progress | None = None,
) -> ModelSet:
    """Learn one CLP per action of a data set's training split.

    Args:
        dataset: the data set; its ``train`` split is used.
        config: training configuration.
        seed: seeds the validation split and the epoch orders.
        workers: processes to train actions in parallel (progress is then
            reported per finished action only).
        progress: called after every epoch with (action, epoch, validation nMSE).
    """
    config = config or TrainingConfig()
    recordings = dataset.train()
    if not recordings:
        raise ValueError(f"data set {dataset.name!r} has no training recordings")
    prepared = prepare(recordings, config)
    threshold, demos, smoothing = prepared.threshold, prepared.demos, prepared.smoothing
    primitive = replace(
        config.primitive.time_scaled(prepared.time_scale), length_scale=length_scale(demos)
    )
    rng = np.random.default_rng(seed)
    scaled = replace(config, time_scale=prepared.time_scale)  # for the stride
    jobs = []
    for i, action in enumerate(dataset.actions):
        mine = [d for d in demos if d.action == action]
        if len(mine) < 2:
            raise ValueError(f"action {action!r} has {len(mine)} training recordings, need >= 2")
        n_val = max(1, round(config.validation_fraction * len(mine)))
        held = set(rng.choice(len(mine), n_val, replace=False).tolist())
        train = [d for j, d in enumerate(mine) if j not in held]
        val = [d for j, d in enumerate(mine) if j in held]
        jobs.append((action, train, val, primitive, scaled, seed + 1000 * (i + 1)))
    if workers > 1:
        ctx = multiprocessing.get_context("fork")
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
            futures = [pool.submit(_train_action_portable, *job) for job in jobs]
            models = {}
            for job, fut in zip(jobs, futures, strict=True):
                state, fields = fut.result()
                models[job[0]] = ActionModel(forcing_model=LWPR.from_state(state), **fields)
                if progress is not None:
                    m = models[job[0]]
                    progress(job[0], m.epochs, m.validation_nmse)
    else:
        models = {job[0]: _train_action(*job, progress) for job in jobs}
    return ModelSet(
        online_onset_speed=online_onset_speed(recordings, threshold, smoothing),
        actions=tuple(dataset.actions),
        objects=tuple(dataset.objects),
        dims=demos[0].x.shape[1],
        models=models,
        primitive=primitive,
        smoothing=smoothing,
        onset_speed=threshold,
        training=config,
        dataset_name=dataset.name,
        time_scale=prepared.time_scale,
    )
