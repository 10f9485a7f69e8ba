"""The dragged marker moved from the keyboard: a press moves its goal, the marker glides.

A player without a mouse moves the marker with the panel's *Move the marker*
buttons (Tab to one, Enter or Space; Enter held repeats) or their keys
(:data:`NUDGE_KEYS`, J L I K U O: wherever the focus is but in a text field,
so that a reach can change direction without a Tab). Each press moves
where the hand is going by :data:`NUDGE_STEP`; the marker follows that goal
as a critically damped spring (:func:`glide_step`: no overshoot, its velocity
continuous), stepped at :data:`GLIDE_HZ` on a thread of its own while it
moves, so that the reach the recognizer samples is a hand's smooth movement,
not a staircase of key presses. No viser here:
:class:`~server.viewer.view.ClientView` puts each position on the marker.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from server.viewer.camera import DRAG_BOUNDS

Array = NDArray[np.float64]

#: How far one press moves the marker's goal (m).
NUDGE_STEP = 0.02
#: The buttons, in the player's words (the player faces iCub, along −x; LO is on the
#: player's left, −y), and the directions they move the goal in (scene frame).
NUDGES: dict[str, tuple[float, float, float]] = {
    "Left": (0.0, -1.0, 0.0),
    "Right": (0.0, 1.0, 0.0),
    "Toward iCub": (-1.0, 0.0, 0.0),
    "Away": (1.0, 0.0, 0.0),
    "Up": (0.0, 0.0, 1.0),
    "Down": (0.0, 0.0, -1.0),
}
#: The key of each button (viser's camera keeps W A S D Q E and the arrows).
NUDGE_KEYS: dict[str, str] = {
    "Left": "J",
    "Right": "L",
    "Toward iCub": "I",
    "Away": "K",
    "Up": "U",
    "Down": "O",
}


def nudge_button(direction: str) -> str:
    """The text of a direction's button: its name and its key, ``Left (J)``."""
    return f"{direction} ({NUDGE_KEYS[direction]})"


#: Natural frequency of the glide (rad/s): a step is 90 % done after 0.65 s (98 % after
#: 0.97 s), its speed peaks 1/ω = 0.17 s after the press, as a reach of about a second.
GLIDE_OMEGA = 6.0
#: Rate at which the glide moves the marker (Hz): the game samples it as often.
GLIDE_HZ = 100.0
#: The glide stops when the marker is this close to its goal (m) and this slow (m/s).
_SETTLED = (2e-4, 2e-3)


def glide_step(
    position: Array, velocity: Array, goal: Array, dt: float, omega: float = GLIDE_OMEGA
) -> tuple[Array, Array]:
    """The critically damped spring ``ẍ = ω²(g − x) − 2ωẋ`` after ``dt`` seconds.

    Exact for a goal that stays put: with ``e = x − g``,
    ``e(t) = (e₀ + (ẋ₀ + ωe₀) t) e^{−ωt}`` and
    ``ẋ(t) = (ẋ₀ − ω(ẋ₀ + ωe₀) t) e^{−ωt}``.

    Args:
        position, velocity, goal: shape (3,) (m, m/s, m).
        dt: the step (s).
        omega: the natural frequency (rad/s).

    Returns:
        the new position and velocity, shape (3,) each.
    """
    e0 = np.asarray(position, dtype=float) - np.asarray(goal, dtype=float)
    v0 = np.asarray(velocity, dtype=float)
    b = v0 + omega * e0
    decay = np.exp(-omega * dt)
    return np.asarray(goal, dtype=float) + (e0 + b * dt) * decay, (v0 - omega * b * dt) * decay


def nudged_goal(goal: Array, direction: str, step: float = NUDGE_STEP) -> Array:
    """``goal`` moved ``step`` along :data:`NUDGES` ``[direction]``, within
    :data:`~server.viewer.camera.DRAG_BOUNDS`; shape (3,)."""
    if direction not in NUDGES:
        raise ValueError(f"direction must be one of {', '.join(NUDGES)}, got {direction!r}")
    lo, hi = np.array(DRAG_BOUNDS).T
    return np.clip(np.asarray(goal, dtype=float) + step * np.array(NUDGES[direction]), lo, hi)


class MarkerGlide:
    """The marker's goal and its glide toward it.

    :meth:`nudge` (any thread) moves the goal and starts the glide's thread if
    it is not running; the thread calls ``on_move(position)`` :data:`GLIDE_HZ`
    times a second until the marker has settled on its goal, then ends.
    :meth:`reset` puts marker and goal somewhere at rest (a mouse drag moved it,
    or it went back to its start).
    """

    def __init__(
        self,
        position: Array,
        on_move: Callable[[Array], None],
        omega: float = GLIDE_OMEGA,
        hz: float = GLIDE_HZ,
    ) -> None:
        self._on_move = on_move
        self._omega = omega
        self._period = 1.0 / hz
        self._lock = threading.Lock()
        self._position = np.asarray(position, dtype=float).copy()
        self._velocity = np.zeros(3)
        self._goal = self._position.copy()
        self._thread: threading.Thread | None = None
        self._stopped = threading.Event()

    @property
    def goal(self) -> Array:
        """Where the marker is going, shape (3,)."""
        with self._lock:
            return self._goal.copy()

    @property
    def position(self) -> Array:
        """Where the marker is, shape (3,)."""
        with self._lock:
            return self._position.copy()

    @property
    def moving(self) -> bool:
        """Whether the glide's thread is running."""
        with self._lock:
            return self._thread is not None

    def reset(self, position: Array) -> None:
        """Marker and goal at ``position``, at rest (the thread, if any, ends)."""
        with self._lock:
            self._position = np.asarray(position, dtype=float).copy()
            self._goal = self._position.copy()
            self._velocity = np.zeros(3)

    def nudge(self, direction: str) -> Array:
        """Move the goal one step toward ``direction`` (a key of :data:`NUDGES`); returns it."""
        with self._lock:
            self._goal = nudged_goal(self._goal, direction)
            goal = self._goal.copy()
            if self._thread is None and not self._stopped.is_set():
                self._thread = threading.Thread(
                    target=self._glide, name="marker-glide", daemon=True
                )
                self._thread.start()
        return goal

    def stop(self) -> None:
        """End the glide for good (the view closes)."""
        self._stopped.set()
        with self._lock:
            thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(1.0)

    def _glide(self) -> None:
        last = time.perf_counter()
        next_t = last
        while not self._stopped.is_set():
            now = time.perf_counter()
            dt, last = now - last, now  # the time that passed: a late tick catches up
            with self._lock:
                self._position, self._velocity = glide_step(
                    self._position, self._velocity, self._goal, dt, self._omega
                )
                settled = (
                    np.linalg.norm(self._position - self._goal) < _SETTLED[0]
                    and np.linalg.norm(self._velocity) < _SETTLED[1]
                )
                if settled:
                    self._position, self._velocity = self._goal.copy(), np.zeros(3)
                    self._thread = None
                position = self._position.copy()
            self._on_move(position)
            if settled:
                return
            next_t += self._period
            wait = next_t - time.perf_counter()
            if wait > 0:
                self._stopped.wait(wait)
            else:
                next_t = time.perf_counter()
        with self._lock:
            self._thread = None
