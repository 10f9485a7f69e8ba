"""The human actor, as a source of wrist-marker samples for a clocked game loop.

* :class:`ReplayActor` plays a recording in real time, optionally faster or
  slower and with part of it occluded (``clp.evaluation.apply_condition``:
  the speed multiplier divides the time stamps, occluded samples are missing);
* :class:`DragActor` samples a marker the player drags in the 3-D scene, at
  every tick, as a mocap stream would deliver it.

Each :meth:`samples` call returns the samples due by the loop's clock, with
time stamps in the observation's own clock (the recording's, or the loop's).
"""

from __future__ import annotations

import threading
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from clp.evaluation import Condition, apply_condition, movement_bounds
from clp.learning import ModelSet
from clp.recordings import Recording

Array = NDArray[np.float64]
Sample = tuple[float, Array | None]


class IdleActor:
    """Nobody at the table: no samples."""

    kind = "idle"
    name = "idle"
    label: str | None = None
    bounds: tuple[float, float] | None = None
    auto_end = False
    done = False

    def samples(self, now: float) -> list[Sample]:
        """Nothing."""
        return []

    def progress(self, now: float) -> float:
        """Always 0."""
        return 0.0


class ReplayActor:
    """A recording played against the loop's clock.

    Args:
        recording: the recording (its ``t`` and ``wrist``).
        model_set: gives the speed rule that finds the movement (for occlusion).
        condition: speed multiplier and occlusion (§V–VI).
        start: the loop's clock (s) at which the replay starts.
    """

    kind = "replay"
    auto_end = False

    def __init__(
        self,
        recording: Recording,
        model_set: ModelSet,
        condition: Condition = Condition(),
        start: float = 0.0,
    ) -> None:
        self.recording = recording
        self.name = recording.name
        self.label = recording.label if recording.action is not None and recording.object else None
        self.condition = condition
        try:
            bounds = movement_bounds(recording.t, recording.wrist, model_set)
        except ValueError:
            bounds = (float(recording.t[0]), float(recording.t[-1]))
        # The actor rests at the goal after the reach: the replay keeps it (the score
        # counts a decision after the reach's end as late).
        self.t, self.x, self.bounds = apply_condition(
            recording.t, recording.wrist, bounds, replace(condition, observe_rest=True)
        )
        self.start = start
        self._next = 0

    @property
    def done(self) -> bool:
        """Every sample has been delivered."""
        return self._next >= len(self.t)

    def samples(self, now: float) -> list[Sample]:
        """Samples whose (transformed) time since the first one is ≤ now − start."""
        elapsed = now - self.start
        out: list[Sample] = []
        t0 = self.t[0]
        while self._next < len(self.t) and self.t[self._next] - t0 <= elapsed + 1e-9:
            x = self.x[self._next]
            out.append((float(self.t[self._next]), None if np.isnan(x).any() else x.copy()))
            self._next += 1
        return out

    def progress(self, now: float) -> float:
        """Fraction of the replay delivered."""
        return self._next / len(self.t)


class DragActor:
    """A marker the player drags: sampled at every tick at its current position.

    The position is set from the viewer's thread (:meth:`move`) and read by
    the loop's thread; a lock keeps the pair consistent.
    """

    kind = "drag"
    name = "drag"
    label: str | None = None
    bounds: tuple[float, float] | None = None
    auto_end = True
    done = False

    def __init__(self, position: Array, visible: bool = True) -> None:
        self._lock = threading.Lock()
        self._position = np.asarray(position, dtype=float).copy()
        self._visible = visible

    def move(self, position: Array) -> None:
        """The marker's new position (scene frame, m), shape (3,)."""
        p = np.asarray(position, dtype=float)
        if p.shape != (3,) or not np.isfinite(p).all():
            raise ValueError(f"position must be 3 finite numbers, got {position!r}")
        with self._lock:
            self._position = p.copy()

    def set_visible(self, visible: bool) -> None:
        """Hide the marker (occlusion by hand) or show it."""
        with self._lock:
            self._visible = bool(visible)

    @property
    def position(self) -> Array:
        """Current position, shape (3,)."""
        with self._lock:
            return self._position.copy()

    def samples(self, now: float) -> list[Sample]:
        """One sample at ``now``: the marker where it is, or None while hidden."""
        with self._lock:
            return [(float(now), self._position.copy() if self._visible else None)]

    def progress(self, now: float) -> float:
        """Not meaningful for a live marker: 0."""
        return 0.0
