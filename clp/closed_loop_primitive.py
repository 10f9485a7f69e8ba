"""Closed Loop Primitives for one's own arrays: fit, roll out, recognize.

The rest of the package learns from a :class:`~clp.recordings.Dataset`; this
module is the same learning and recognition for plain arrays, in the
conventions of DMP libraries (dfki-ric ``movement_primitives``, ``pydmps``)::

    model = ClosedLoopPrimitive().fit([demo_a, demo_b, demo_c], times=0.01)
    x = model.rollout(x0=start, goal=target, duration=1.5)  # shape (n, d)

    primitives = fit_actions({"reach": reaches, "wave": waves}, times=0.01)
    recognizer = Recognizer(primitives, objects={"cup": cup_position})
    for t, x in stream:
        step = recognizer.feed(t, x)  # step.signals: rs, step.decision

Nothing here re-derives the math: the demonstrations become
:class:`~clp.recordings.Recording` objects and go through
:func:`clp.learning.prepare` (time scale, onset threshold,
:func:`~clp.learning.demonstration`), :func:`~clp.learning.training_samples`
and :func:`~clp.learning.fit_forcing` (by way of the learner of one action
that :func:`~clp.learning.train_model_set` uses); rollouts are
:func:`primitive.primitive.rollout`, and the recognizer is
:class:`clp.recognition.OnlineRecognizer` on a :class:`~clp.learning.ModelSet`
assembled from the fitted primitives.

Goals and objects. Each demonstration is translated to its own end point, so
a primitive is one shape for every goal g (the goal of a rollout). Where the
hand ends relative to the object acted on is the primitive's
``goal_offset``: the mean, over the demonstrations, of the end point minus
the object's position given to :meth:`ClosedLoopPrimitive.fit` (0 without
objects: the goal is the object). The recognizer's hypothesis "action a on
object o" then aims at o's position + a's goal offset.

Units: the docstrings say metres and seconds, as the paper's data, but any
length unit works unchanged: the onset threshold is relative to the peak
speeds, ℓ is measured on the data, and the dynamics' time constants are
scaled to the demonstrations' median duration (``TrainingConfig.time_scale``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Literal, TypeVar, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

from clp.learning import (
    ActionModel,
    ModelSet,
    Prepared,
    TrainingConfig,
    _train_action,
    demonstration,
    length_scale,
    lwpr_forcing,
    online_onset_speed,
    peak_speeds,
    prepare,
)
from clp.lwpr import LWPR
from clp.preprocess import SmoothingConfig, speed_threshold
from clp.primitive import Forcing, Generator, PrimitiveConfig, rollout
from clp.recognition import (
    Decision,
    OnlineRecognizer,
    RecognitionConfig,
    RecognitionResult,
    RecognitionStep,
)
from clp.recordings import Recording

Array = NDArray[np.float64]

#: Times of the demonstrations: None (the primitive's step, ``config.primitive.dt``),
#: one sampling interval in seconds for all, or time stamps per demonstration.
Times = float | Sequence[ArrayLike] | None

_T = TypeVar("_T")

_OBJECT = "object"
"""Marker name of the acted object inside the internal recordings."""


# ------------------------------------------------------------------ input checks


def _positions(trajectories: Sequence[ArrayLike]) -> list[Array]:
    """The demonstrations as float arrays of one shape (n_i, d), checked."""
    if isinstance(trajectories, np.ndarray) and trajectories.ndim == 2:
        raise ValueError(
            f"trajectories must be a list of demonstrations, each shape (n, d); got one "
            f"array of shape {trajectories.shape} (wrap it in a list, and add a second one)"
        )
    demos = [np.asarray(x, dtype=float) for x in trajectories]
    if len(demos) < 2:
        raise ValueError(
            f"need at least 2 demonstrations (one is held out for early stopping), got {len(demos)}"
        )
    for i, x in enumerate(demos):
        if x.ndim != 2:
            raise ValueError(f"demonstration {i} has shape {x.shape}, expected (n, d)")
        if x.shape[1] not in (2, 3):
            raise ValueError(
                f"demonstration {i} has {x.shape[1]} dimensions; positions must be 2-D or 3-D"
            )
        if x.shape[1] != demos[0].shape[1]:
            raise ValueError(
                f"demonstration {i} has {x.shape[1]} dimensions, demonstration 0 has "
                f"{demos[0].shape[1]}"
            )
        missing = np.isnan(x)
        partly = missing.any(axis=1) & ~missing.all(axis=1)
        if partly.any():
            raise ValueError(
                f"demonstration {i}: row {int(np.argmax(partly))} is partly NaN "
                "(a missing sample must be NaN in every coordinate)"
            )
        if np.isinf(x).any():
            raise ValueError(f"demonstration {i} has infinite positions")
        if missing.all():
            raise ValueError(f"demonstration {i} has no observed sample")
    return demos


def _time_stamps(times: Times, demos: Sequence[Array], default_dt: float) -> list[Array]:
    """Time stamps of each demonstration, shape (n_i,), finite and strictly increasing."""
    if times is None or isinstance(times, int | float | np.number):
        dt = default_dt if times is None else float(times)
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"the sampling interval must be > 0 s, got {dt}")
        return [np.arange(len(x), dtype=float) * dt for x in demos]
    stamps = [np.asarray(t, dtype=float) for t in times]
    if any(t.ndim == 0 for t in stamps):
        raise ValueError(
            "times must be one sampling interval (s) or one array of time stamps per "
            "demonstration, not a single array of time stamps"
        )
    if len(stamps) != len(demos):
        raise ValueError(f"{len(stamps)} time-stamp arrays for {len(demos)} demonstrations")
    for i, (t, x) in enumerate(zip(stamps, demos, strict=True)):
        if t.shape != (len(x),):
            raise ValueError(
                f"demonstration {i}: time stamps have shape {t.shape}, expected ({len(x)},)"
            )
        if not np.isfinite(t).all():
            raise ValueError(f"demonstration {i}: time stamps must be finite")
        steps = np.diff(t)
        if (steps <= 0).any():
            k = int(np.argmax(steps <= 0))
            raise ValueError(
                f"demonstration {i}: time stamps must be strictly increasing, "
                f"t[{k + 1}] = {t[k + 1]} after t[{k}] = {t[k]}"
            )
    return stamps


def _object_positions(objects: ArrayLike | None, demos: Sequence[Array]) -> list[Array] | None:
    """One object position of shape (d,) per demonstration, or None."""
    if objects is None:
        return None
    d = demos[0].shape[1]
    o = np.asarray(objects, dtype=float)
    if o.shape == (d,):
        o = np.tile(o, (len(demos), 1))
    if o.shape != (len(demos), d):
        raise ValueError(
            f"objects has shape {o.shape}, expected ({d},) or ({len(demos)}, {d}): "
            "one object position per demonstration"
        )
    if not np.isfinite(o).all():
        raise ValueError("object positions must be finite")
    return list(o)


def _vector(value: ArrayLike, name: str, d: int) -> Array:
    v = np.asarray(value, dtype=float)
    if v.shape != (d,):
        raise ValueError(f"{name} has shape {v.shape}, expected ({d},)")
    if not np.isfinite(v).all():
        raise ValueError(f"{name} must be finite")
    return v


def _recordings(
    positions: Sequence[Array], stamps: Sequence[Array], objects: Sequence[Array] | None
) -> list[Recording]:
    """Each demonstration as a recording of one action on one object (its end point
    when no object is given: the goal offset is then set to 0 after learning)."""
    out = []
    for i, (t, x) in enumerate(zip(stamps, positions, strict=True)):
        where = np.zeros(x.shape[1]) if objects is None else objects[i]
        out.append(
            Recording(
                t=t,
                wrist=x,
                objects={_OBJECT: np.tile(where, (len(t), 1))},
                action="action",
                object=_OBJECT,
                name=f"demonstration {i}",
            )
        )
    return out


def _prepare(recordings: Sequence[Recording], config: TrainingConfig) -> Prepared:
    """:func:`clp.learning.prepare`, after the first pass of it (smoothing with the
    configured windows, the onset threshold, the cut) one recording at a time, so
    that a failure names the demonstration."""
    smoothing = config.smoothing
    if config.time_scale is not None:
        smoothing = smoothing.time_scaled(config.time_scale)
    peaks = [_named(rec, lambda r: peak_speeds([r], smoothing)[0]) for rec in recordings]
    threshold = speed_threshold(np.asarray(peaks), smoothing)
    for rec in recordings:
        _named(rec, lambda r: demonstration(r, threshold, smoothing))
    return prepare(recordings, config)


def _named(rec: Recording, check: Callable[[Recording], _T]) -> _T:
    """``check(rec)``, its ValueError prefixed with the recording's name."""
    try:
        return check(rec)
    except ValueError as exc:
        text = str(exc)
        raise ValueError(text if rec.name in text else f"{rec.name}: {text}") from None


# ------------------------------------------------------------------ the primitive


@dataclass(frozen=True)
class FittedPrimitive:
    """What :meth:`ClosedLoopPrimitive.fit` learned (frozen)."""

    model: ActionModel
    """The learned CLP: LWPR forcing term, goal offset (m, shape (d,)), the
    demonstrations' count and mean duration (s), epochs and validation nMSE."""
    primitive: PrimitiveConfig
    """Dynamics: time constants scaled by ``time_scale``, ``length_scale`` ℓ (m)
    measured on (or given for) the data."""
    smoothing: SmoothingConfig
    """Smoothing, its windows scaled by ``time_scale``."""
    time_scale: float
    """s: the demonstrations' median duration / 1 s (or ``TrainingConfig.time_scale``)."""
    onset_speed: float
    """Speed (m/s) that marks the start and end of a movement in these demonstrations."""
    online_onset_speed: float
    """Speed (m/s) of the causal onset fit that starts online recognition
    (:func:`clp.learning.online_onset_speed`)."""
    dims: int
    """Spatial dimensions d."""


@dataclass(eq=False)
class ClosedLoopPrimitive:
    """One action's Closed Loop Primitive, learned from demonstrations given as arrays.

    ẍ = K (g − x) − D ẋ + w_f K f(z),  z = [x − g, ẋ]  (eq. 5–6 of the paper),
    with f learned by LWPR from every demonstration in the frame of its own
    end point (eq. 10, §III).

    Parameters
    ----------
    config : TrainingConfig
        Dynamics, smoothing and LWPR settings (the paper's by default); its
        ``time_scale`` None derives the time scale from the demonstrations.
    length_scale : float or None
        ℓ (m), the reach amplitude the dynamics refer to. None measures it on
        the demonstrations (their median onset-to-goal distance); primitives
        combined in one :class:`Recognizer` need the same ℓ, which
        :func:`fit_actions` sets for them (and one time scale).
    seed : int
        Seeds the held-out demonstration and LWPR's epoch order.

    Examples
    --------
    >>> model = ClosedLoopPrimitive().fit([demo1, demo2, demo3], times=0.01)  # doctest: +SKIP
    >>> x = model.rollout([0.4, -0.2, 0.1], goal=[0.1, 0.2, 0.0], duration=1.5)  # doctest: +SKIP
    """

    config: TrainingConfig = field(default_factory=TrainingConfig)
    length_scale: float | None = None
    seed: int = 0
    fitted: FittedPrimitive | None = field(default=None, init=False, repr=False)
    """The learned model once :meth:`fit` has run, else None."""

    def __post_init__(self) -> None:
        if self.length_scale is not None and not self.length_scale > 0:
            raise ValueError(f"length_scale must be > 0, got {self.length_scale}")

    # -- learning

    def fit(
        self,
        trajectories: Sequence[ArrayLike],
        times: Times = None,
        objects: ArrayLike | None = None,
    ) -> ClosedLoopPrimitive:
        """Learn the primitive from demonstrations of one action.

        Each demonstration is smoothed, cut to its movement (onset to end by
        speed) and translated to its own end point, as
        :func:`clp.learning.prepare` does for a data set; the forcing term is learned by
        LWPR epochs with early stopping on one held-out demonstration (about
        ``config.validation_fraction`` of them).

        Parameters
        ----------
        trajectories : sequence of array_like, each shape (n_i, d)
            Positions (m) of at least 2 demonstrations, d = 2 or 3, each in any
            frame, sampled uniformly enough for a Savitzky–Golay filter (with
            rests before and after the movement or not). A row of NaN is a
            missing sample (interpolated).
        times : None, float or sequence of array_like, each shape (n_i,)
            Time stamps (s) of each demonstration, strictly increasing; or one
            sampling interval (s) for all; None: ``config.primitive.dt``
            (100 Hz by default).
        objects : array_like, shape (d,) or (n_demonstrations, d), optional
            Position (m) of the object acted on in each demonstration (or one
            for all). The goal offset is the mean end point relative to it;
            without objects it is 0.

        Returns
        -------
        ClosedLoopPrimitive
            ``self``, fitted.

        Raises
        ------
        ValueError
            Wrong shapes, fewer than 2 demonstrations, time stamps that do not
            increase, or a demonstration too short for the smoothing window or
            without a movement above the onset speed.
        """
        positions = _positions(trajectories)
        stamps = _time_stamps(times, positions, self.config.primitive.dt)
        object_positions = _object_positions(objects, positions)
        recordings = _recordings(positions, stamps, object_positions)
        prepared = _prepare(recordings, self.config)
        demos = prepared.demos
        ell = length_scale(demos) if self.length_scale is None else self.length_scale
        primitive = replace(
            self.config.primitive.time_scaled(prepared.time_scale), length_scale=ell
        )
        rng = np.random.default_rng(self.seed)
        n_val = max(1, round(self.config.validation_fraction * len(demos)))
        held = set(rng.choice(len(demos), n_val, replace=False).tolist())
        train = [d for i, d in enumerate(demos) if i not in held]
        val = [d for i, d in enumerate(demos) if i in held]
        model = _train_action("action", train, val, primitive, self.config, self.seed)
        if object_positions is None:
            model = replace(model, goal_offset=np.zeros(positions[0].shape[1]))
        self.fitted = FittedPrimitive(
            model=model,
            primitive=primitive,
            smoothing=prepared.smoothing,
            time_scale=prepared.time_scale,
            onset_speed=prepared.threshold,
            online_onset_speed=online_onset_speed(
                recordings, prepared.threshold, prepared.smoothing
            ),
            dims=positions[0].shape[1],
        )
        return self

    def _learned(self) -> FittedPrimitive:
        if self.fitted is None:
            raise ValueError("this ClosedLoopPrimitive is not fitted yet: call fit() first")
        return self.fitted

    @property
    def forcing_model(self) -> LWPR:
        """The LWPR model of the forcing term f(z), z shape (2·d,) → f shape (d,)."""
        return self._learned().model.forcing_model

    @property
    def primitive(self) -> PrimitiveConfig:
        """The dynamics (K, D, p0–p2 scaled to the data's time scale, dt) with the
        fitted length scale ℓ."""
        return self._learned().primitive

    @property
    def time_scale(self) -> float:
        """s: the demonstrations' median duration / 1 s, by which the dynamics' and the
        smoothing's time constants (written for a 1-s reach) are scaled."""
        return self._learned().time_scale

    @property
    def dims(self) -> int:
        """Spatial dimensions d of the demonstrations."""
        return self._learned().dims

    @property
    def dt(self) -> float:
        """Step (s) of :meth:`rollout`: ``config.primitive.dt``."""
        return self.config.primitive.dt

    @property
    def mean_duration(self) -> float:
        """Mean movement duration (s) of the demonstrations, onset to end."""
        return self._learned().model.mean_duration

    @property
    def goal_offset(self) -> Array:
        """Mean end point relative to the acted object (m), shape (d,); 0 without objects."""
        return self._learned().model.goal_offset.copy()

    def goal_for(self, object_position: ArrayLike) -> Array:
        """The goal g for this action on an object.

        Parameters
        ----------
        object_position : array_like, shape (d,)
            The object's position (m).

        Returns
        -------
        ndarray, shape (d,)
            ``object_position + goal_offset`` (m).
        """
        return _vector(object_position, "object_position", self.dims) + self.goal_offset

    # -- generation

    @overload
    def rollout(
        self,
        x0: ArrayLike,
        goal: ArrayLike,
        v0: ArrayLike | None = ...,
        *,
        duration: float | None = ...,
        n_steps: int | None = ...,
        return_velocities: Literal[False] = ...,
    ) -> Array: ...

    @overload
    def rollout(
        self,
        x0: ArrayLike,
        goal: ArrayLike,
        v0: ArrayLike | None = ...,
        *,
        duration: float | None = ...,
        n_steps: int | None = ...,
        return_velocities: Literal[True],
    ) -> tuple[Array, Array]: ...

    def rollout(
        self,
        x0: ArrayLike,
        goal: ArrayLike,
        v0: ArrayLike | None = None,
        *,
        duration: float | None = None,
        n_steps: int | None = None,
        return_velocities: bool = False,
    ) -> Array | tuple[Array, Array]:
        """Simulate the primitive from a start state to a goal (open loop).

        Semi-implicit Euler steps of ``dt`` (:func:`primitive.primitive.rollout`);
        sample k is at time k·dt.

        Parameters
        ----------
        x0 : array_like, shape (d,)
            Start position (m).
        goal : array_like, shape (d,)
            Goal g (m), where the movement ends (for an object: :meth:`goal_for`).
        v0 : array_like, shape (d,), optional
            Start velocity (m/s); 0 by default.
        duration : float, optional
            Simulated time (s); ``n_steps = round(duration / dt)``.
        n_steps : int, optional
            Number of steps instead of ``duration``. With neither, the mean
            duration of the demonstrations.
        return_velocities : bool
            Also return the velocities.

        Returns
        -------
        x : ndarray, shape (n_steps + 1, d)
            Positions (m); ``x[0] == x0``.
        v : ndarray, shape (n_steps + 1, d)
            Velocities (m/s), only with ``return_velocities=True``.
        """
        learned = self._learned()
        d = learned.dims
        start = _vector(x0, "x0", d)
        g = _vector(goal, "goal", d)
        v_start = np.zeros(d) if v0 is None else _vector(v0, "v0", d)
        steps = _n_steps(duration, n_steps, self.dt, learned.model.mean_duration)
        xs, vs, _ = rollout(start, v_start, g, self.forcing(), learned.primitive, steps)
        return (xs[:, 0], vs[:, 0]) if return_velocities else xs[:, 0]

    def forcing(self) -> Forcing:
        """The learned forcing term as a :data:`primitive.primitive.Forcing`.

        Returns
        -------
        callable
            Maps z, shape (n, 2·d), to (f, support): f shape (n, d) and the
            data support in [0, 1], shape (n,) (:func:`clp.learning.lwpr_forcing`).
        """
        return lwpr_forcing(self.forcing_model, self.config)

    def generator(self, goal: ArrayLike) -> Generator:
        """A closed-loop generator: commanded ẍ from measured states (§VII).

        Parameters
        ----------
        goal : array_like, shape (d,)
            Goal g (m).

        Returns
        -------
        primitive.primitive.Generator
            Call ``.acceleration(x, v)`` with the measured position (m) and
            velocity (m/s), each shape (d,), every ``dt``.
        """
        learned = self._learned()
        return Generator(_vector(goal, "goal", learned.dims), self.forcing(), learned.primitive)


def _n_steps(duration: float | None, n_steps: int | None, dt: float, default_s: float) -> int:
    if duration is not None and n_steps is not None:
        raise ValueError("give duration or n_steps, not both")
    if n_steps is None:
        seconds = default_s if duration is None else float(duration)
        if not (np.isfinite(seconds) and seconds > 0):
            raise ValueError(f"duration must be > 0 s, got {seconds}")
        return max(1, round(seconds / dt))
    if int(n_steps) != n_steps or n_steps < 1:
        raise ValueError(f"n_steps must be an integer >= 1, got {n_steps}")
    return int(n_steps)


def fit_actions(
    demonstrations: Mapping[str, Sequence[ArrayLike]],
    times: Mapping[str, Times] | Times = None,
    objects: Mapping[str, ArrayLike] | None = None,
    config: TrainingConfig | None = None,
    seed: int = 0,
) -> dict[str, ClosedLoopPrimitive]:
    """Fit one primitive per action with shared scales, ready for a :class:`Recognizer`.

    The length scale ℓ (the median onset-to-goal distance) and the time scale
    (the median movement duration) are measured over every action's
    demonstrations together, as :func:`clp.learning.train_model_set` does.

    Parameters
    ----------
    demonstrations : mapping of str to sequence of array_like, each shape (n_i, d)
        Action name → its demonstrations' positions (m), at least 2 per action.
    times : None, float, or mapping of str to those or to time stamps
        As ``times`` of :meth:`ClosedLoopPrimitive.fit`, one for every action
        or per action name.
    objects : mapping of str to array_like, optional
        Action name → the acted object's position (m) per demonstration, shape
        (n_demonstrations, d) or (d,); actions left out have goal offset 0.
    config : TrainingConfig, optional
        The same for every action (its ``time_scale``, if None, is replaced by
        the shared one); the paper's by default.
    seed : int
        Action i is fitted with seed ``seed + 1000 (i + 1)``, as in
        :func:`clp.learning.train_model_set`.

    Returns
    -------
    dict of str to ClosedLoopPrimitive
        Action name → fitted primitive, in the order of ``demonstrations``.
    """
    if not demonstrations:
        raise ValueError("no actions given")
    config = config or TrainingConfig()
    objects = objects or {}
    unknown = set(objects) - set(demonstrations)
    if unknown:
        raise ValueError(f"objects given for unknown actions {sorted(unknown)}")
    per_action: dict[str, Times] = (
        dict(times) if isinstance(times, Mapping) else dict.fromkeys(demonstrations, times)
    )
    missing = set(demonstrations) - set(per_action)
    if missing:
        raise ValueError(f"no times given for actions {sorted(missing)}")
    every: list[Recording] = []
    for action, trajectories in demonstrations.items():
        try:
            positions = _positions(trajectories)
            stamps = _time_stamps(per_action[action], positions, config.primitive.dt)
            recordings = _recordings(positions, stamps, None)
            _prepare(recordings, config)
        except ValueError as exc:
            raise ValueError(f"action {action!r}: {exc}") from None
        every.extend(recordings)
    shared = prepare(every, config)
    ell = length_scale(shared.demos)
    config = replace(config, time_scale=shared.time_scale)
    fitted = {}
    for i, (action, trajectories) in enumerate(demonstrations.items()):
        primitive = ClosedLoopPrimitive(config, length_scale=ell, seed=seed + 1000 * (i + 1))
        try:
            fitted[action] = primitive.fit(trajectories, per_action[action], objects.get(action))
        except ValueError as exc:
            raise ValueError(f"action {action!r}: {exc}") from None
    return fitted


# ------------------------------------------------------------------ recognition


def assemble_model_set(
    primitives: Mapping[str, ClosedLoopPrimitive], objects: Sequence[str] = ()
) -> ModelSet:
    """A :class:`~clp.learning.ModelSet` of fitted primitives (for recognition or saving).

    Parameters
    ----------
    primitives : mapping of str to ClosedLoopPrimitive
        Action name → fitted primitive; all with the same dimensions, training
        configuration, length scale and time scale (see :func:`fit_actions`).
    objects : sequence of str
        Object names the model set lists (the recognizer takes positions).

    Returns
    -------
    ModelSet
        Its onset speeds are the largest of the primitives' (a movement starts
        once it is faster than every action's rest noise).
    """
    if not primitives:
        raise ValueError("no primitives given")
    learned = {name: p._learned() for name, p in primitives.items()}
    names = list(learned)
    first, ref = names[0], learned[names[0]]
    for name in names[1:]:
        other = learned[name]
        if other.dims != ref.dims:
            raise ValueError(f"{name!r} has {other.dims} dimensions, {first!r} has {ref.dims}")
        if _modulo_time_scale(primitives[name].config) != _modulo_time_scale(
            primitives[first].config
        ):
            raise ValueError(f"{name!r} and {first!r} were fitted with different TrainingConfigs")
        if other.primitive != ref.primitive or other.smoothing != ref.smoothing:
            raise ValueError(
                f"{name!r} has length scale {other.primitive.length_scale:.4g} m and time "
                f"scale {other.time_scale:.4g}, {first!r} {ref.primitive.length_scale:.4g} m "
                f"and {ref.time_scale:.4g}: fit them with fit_actions(), or with "
                "ClosedLoopPrimitive(TrainingConfig(time_scale=...), length_scale=...)"
            )
    return ModelSet(
        actions=tuple(names),
        objects=tuple(objects),
        dims=ref.dims,
        models={name: replace(p.model, name=name) for name, p in learned.items()},
        primitive=ref.primitive,
        smoothing=ref.smoothing,
        onset_speed=max(p.onset_speed for p in learned.values()),
        training=primitives[first].config,
        online_onset_speed=max(p.online_onset_speed for p in learned.values()),
        time_scale=ref.time_scale,
    )


def _modulo_time_scale(config: TrainingConfig) -> TrainingConfig:
    return replace(config, time_scale=None)


class Recognizer:
    """Online recognition of which action, on which object, is being observed (§IV).

    Every action × object hypothesis is simulated from the observed onset state
    with its primitive; the recognition signals rs are a softmax of the
    negative cumulative errors between simulation and observation (eq. 11–12)
    and the decision is taken once rs_top1 / rs_top2 > Υ
    (``config.threshold``). A thin front of
    :class:`clp.recognition.OnlineRecognizer`.

    Parameters
    ----------
    primitives : mapping of str to ClosedLoopPrimitive
        Action name → fitted primitive, sharing a length scale (:func:`fit_actions`).
    objects : mapping of str to array_like, each shape (d,)
        Object name → position (m) in the observer's frame. Without objects in
        mind, one named after the goal, at the goal.
    config : RecognitionConfig, optional
        Υ and the error model; the library's speed-invariant default.
    """

    def __init__(
        self,
        primitives: Mapping[str, ClosedLoopPrimitive],
        objects: Mapping[str, ArrayLike],
        config: RecognitionConfig | None = None,
    ) -> None:
        self.model_set = assemble_model_set(primitives, tuple(objects))
        positions = {
            name: _vector(p, f"object {name!r}", self.model_set.dims) for name, p in objects.items()
        }
        self._online = OnlineRecognizer(self.model_set, positions, config)

    @property
    def labels(self) -> list[str]:
        """Hypothesis labels ``action(object)``, in the order of the signals."""
        return self._online.labels

    @property
    def config(self) -> RecognitionConfig:
        """The recognition configuration in use (Υ is ``config.threshold``)."""
        return self._online.config

    @property
    def decision(self) -> Decision | None:
        """The decision once taken (it then stays until :meth:`reset`), else None."""
        return self._online.decision

    def goals(self) -> Array:
        """Each hypothesis' goal (m), shape (n_hypotheses, d), in the order of ``labels``."""
        return np.stack([h.goal for h in self._online.hypotheses])

    def feed(self, t: float, x: ArrayLike | None) -> RecognitionStep:
        """Observe one sample.

        Parameters
        ----------
        t : float
            Time stamp (s), larger than the previous one.
        x : array_like, shape (d,), or None
            Observed position (m); None or NaN when not seen (occlusion).

        Returns
        -------
        RecognitionStep
            ``signals`` rs, shape (n_hypotheses,) (uniform before the onset),
            ``errors``, ``started`` and ``decision`` (None until taken).
        """
        return self._online.feed(t, None if x is None else np.asarray(x, dtype=float))

    def recognize(self, t: ArrayLike, x: ArrayLike) -> RecognitionResult:
        """Observe a whole trajectory (causally, as if fed sample by sample), from a reset.

        Parameters
        ----------
        t : array_like, shape (n,)
            Time stamps (s), strictly increasing.
        x : array_like, shape (n, d)
            Observed positions (m); NaN rows where not seen.

        Returns
        -------
        RecognitionResult
            ``signals`` shape (n, n_hypotheses), ``errors``, ``decision``.
        """
        times = np.asarray(t, dtype=float)
        positions = np.asarray(x, dtype=float)
        if times.ndim != 1 or positions.shape != (len(times), self.model_set.dims):
            raise ValueError(
                f"t has shape {times.shape} and x {positions.shape}; expected (n,) and "
                f"(n, {self.model_set.dims})"
            )
        self.reset()
        return self._online.observe_all(times, positions)

    def reset(self) -> None:
        """Forget the observation; the next sample may start a new one."""
        self._online.reset()
