"""Game sessions: one game per player, each with its own simulation, recognizer and actor.

A :class:`Session` owns a :class:`~server.game.game.Game` (recognizer + robot) and a
thread that drives it; nothing else touches the game, so sessions are
isolated from each other and from the uvicorn event loop. Other threads talk
to a session through :meth:`Session.post` (a command run between two ticks)
and receive its events through :meth:`Session.subscribe`.

Two kinds of loop:

* **clocked** (a viewer's game): deadline-scheduled at ``settings.tick_hz``;
  each tick asks the actor for the samples due (a replay in real time, or
  the dragged marker) and steps the robot once. A tick that ends after its
  slot is *late*; when the loop falls more than a period behind, the missed
  ticks are skipped and counted late too.
* **streamed** (the headless client's, over the WebSocket): every received
  marker sample is one tick, so the stream is the clock — real time when the
  client sends at 100 Hz, as fast as the server accepts with ``--fast``.

A fault of the simulation (NaN or unstable state, or an exception in the
robot's tick) resets that session's robot (``server.game.game``); the session logs
it, counts it and tells its subscribers. More than ``MAX_SIM_RESETS`` resets
within ``SIM_RESET_WINDOW_S`` stop the session with that reason.

The :class:`~server.game.manager.SessionManager` bounds the number of
sessions and closes those idle for longer than ``settings.idle_timeout_s``.
"""

from __future__ import annotations

import collections
import itertools
import logging
import math
import queue
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

import mujoco
import numpy as np
from numpy.typing import NDArray

from clp.evaluation import Condition, decision_summary
from clp.learning import ModelSet
from clp.recordings import Recording, parse_label
from server.game.actors import DragActor, IdleActor, ReplayActor
from server.game.events import ActorStarted, Closed, Error, GameEvent, Ready
from server.game.game import Game, GameSnapshot, SimulationFault
from server.game.messages import End, Sample, SessionInput, Start, Threshold
from server.robot.robot import Robot
from server.robot.scene import SceneLayout, scene_model
from server.settings import Settings

Array = NDArray[np.float64]
Subscriber = Callable[[GameEvent], None]

logger = logging.getLogger(__name__)

#: A session whose simulation is reset more often than this within
#: ``SIM_RESET_WINDOW_S`` is closed: its faults are not transient.
MAX_SIM_RESETS = 3
#: The window (s, wall clock) of ``MAX_SIM_RESETS``.
SIM_RESET_WINDOW_S = 10.0


def _malloc_trim() -> Callable[[], None]:
    """glibc's ``malloc_trim(0)``, or a no-op where there is none."""
    try:
        import ctypes

        trim = ctypes.CDLL("libc.so.6").malloc_trim
    except (OSError, AttributeError):
        return lambda: None
    trim.argtypes = [ctypes.c_size_t]

    def release() -> None:
        trim(0)

    return release


#: Hands the memory freed by a closed session back to the OS. A game's robot,
#: recognizer and scene leave glibc heaps fragmented: without it the server's
#: RSS grew ~0.1-0.2 MB per game played while the memory in use stayed flat
#: (``clp bench soak``, BENCHMARKS.md).
release_memory = _malloc_trim()


def log_tag(session_id: str) -> str:
    """How logs name a session: a prefix of its id (the whole id is the key to it)."""
    return session_id[:6] + "…"


class Subscribers:
    """Who receives a session's events; each called in turn, a failing one logged."""

    def __init__(self, session_id: str) -> None:
        self._id = session_id
        self._subscribers: list[Subscriber] = []
        self._lock = threading.Lock()

    def add(self, subscriber: Subscriber) -> Callable[[], None]:
        """Add ``subscriber``; returns what removes it."""
        with self._lock:
            self._subscribers.append(subscriber)

        def unsubscribe() -> None:
            with self._lock:
                if subscriber in self._subscribers:
                    self._subscribers.remove(subscriber)

        return unsubscribe

    def emit(self, events: list[GameEvent]) -> None:
        """Give every event to every subscriber."""
        if not events:
            return
        with self._lock:
            subscribers = list(self._subscribers)
        for event in events:
            for sub in subscribers:
                try:
                    sub(event)
                except Exception:
                    logger.exception("session %s: a subscriber failed", log_tag(self._id))


class DragControl(Protocol):
    """A dragged marker as a viewer moves it."""

    def move(self, position: Array) -> None: ...
    def set_visible(self, visible: bool) -> None: ...
    @property
    def position(self) -> Array: ...


class GameSession(Protocol):
    """What the web app and the viewer use of a session: a :class:`Session` (its game
    in a thread of this process) or a :class:`~server.game.process.ProcessSession`
    (its game in a process of its own)."""

    id: str
    kind: str
    created: float
    closed_reason: str | None

    @property
    def closed(self) -> bool: ...
    @property
    def alive(self) -> bool: ...
    @property
    def idle_s(self) -> float: ...
    @property
    def table(self) -> TableInfo: ...
    @property
    def actor_kind(self) -> str: ...
    def touch(self) -> None: ...
    def start(self) -> None: ...
    def stop(self, reason: str, timeout: float = 5.0) -> None: ...
    def subscribe(self, subscriber: Subscriber) -> Callable[[], None]: ...
    def snapshot(self) -> GameSnapshot | None: ...
    def play(self, recording: Recording, condition: Condition = ...) -> None: ...
    def drag(self, position: Array) -> DragControl: ...
    def stop_actor(self) -> None: ...
    def set_threshold(self, threshold: float) -> None: ...
    def reset_score(self) -> None: ...
    def put_nowait(self, item: SessionInput) -> bool: ...
    def info(self, loop_since: int | None = None) -> dict[str, Any]: ...


class SessionsFull(RuntimeError):
    """Every session slot is taken."""


class SessionClosed(RuntimeError):
    """The session has been closed."""


@dataclass
class LoopStats:
    """Timing of a clocked loop."""

    ticks: int = 0
    """Ticks run."""
    late_ticks: int = 0
    """Ticks that ended after their slot, plus ticks skipped."""
    skipped_ticks: int = 0
    """Ticks skipped because the loop fell behind by more than a period."""
    max_tick_s: float = 0.0
    """Longest tick (s)."""
    durations: list[float] = field(default_factory=list)
    """Recent tick durations (s), for percentiles (bounded)."""

    def to_dict(self, since: int | None = None) -> dict[str, Any]:
        """JSON-ready; the tick-time percentiles and maximum over the ticks after tick
        ``since`` only (of those kept), or over all kept ticks."""
        kept = self.durations
        if since is not None:
            kept = kept[len(kept) - min(len(kept), max(self.ticks - since, 0)) :]
        d = np.asarray(kept) if kept else np.zeros(1)
        longest = self.max_tick_s if since is None else float(d.max())
        return {
            "ticks": self.ticks,
            "late_ticks": self.late_ticks,
            "skipped_ticks": self.skipped_ticks,
            "late_fraction": self.late_ticks / max(self.ticks + self.skipped_ticks, 1),
            "tick_ms_p50": float(np.percentile(d, 50) * 1e3),
            "tick_ms_p99": float(np.percentile(d, 99) * 1e3),
            "tick_ms_max": longest * 1e3,
        }


class RobotFactory:
    """Makes one simulated iCub per session, sharing compiled scenes.

    A session whose objects are within ``tolerance`` of the default layout's
    shares its compiled MuJoCo model (the recognizer still uses the exact
    positions); others get a scene built for their objects.
    """

    def __init__(
        self,
        model_set: ModelSet,
        default_objects: Mapping[str, Array],
        tolerance: float = 0.02,
    ) -> None:
        self.model_set = model_set
        self.default_layout = SceneLayout.from_objects(
            np.asarray(default_objects["LO"]), np.asarray(default_objects["RO"])
        )
        self.tolerance = tolerance
        self._lock = threading.Lock()

    def layout_for(self, objects: Mapping[str, Array]) -> SceneLayout:
        """The scene layout a session with these objects plays in."""
        lo, ro = np.asarray(objects["LO"], float), np.asarray(objects["RO"], float)
        d = self.default_layout
        if (
            np.linalg.norm(lo - d.object_position("LO")) <= self.tolerance
            and np.linalg.norm(ro - d.object_position("RO")) <= self.tolerance
        ):
            return d
        return SceneLayout.from_objects(lo, ro)

    def make(self, objects: Mapping[str, Array]) -> Robot:
        """A robot at rest at a table with ``objects``."""
        layout = self.layout_for(objects)
        with self._lock:
            model = scene_model(layout)
        return Robot(models=self.model_set, layout=layout, model=model)


@dataclass(frozen=True)
class TableInfo:
    """What a viewer draws of a game's table (fixed while the game lasts)."""

    labels: tuple[str, ...]
    """Hypothesis labels, e.g. ``("L(LO)", "L(RO)", ...)``."""
    objects: Mapping[str, Array]
    """Object name → scene position, shape (3,)."""
    goals: Array
    """Goal of every hypothesis, shape (n_hypotheses, 3)."""
    layout: SceneLayout
    """The robot's table."""

    @property
    def model(self) -> mujoco.MjModel:
        """The compiled MuJoCo scene (the robot's geometry; cached per layout)."""
        return scene_model(self.layout)


class Session:
    """One game and the thread that drives it.

    Args:
        session_id: the id clients use.
        kind: ``viewer`` (a viser client's game, clocked) or ``api`` (streamed).
        game: the game it owns.
        settings: tick rate.
        events_every: in a streamed session, send the state every n samples.
    """

    def __init__(
        self,
        session_id: str,
        kind: str,
        game: Game,
        settings: Settings,
        events_every: int = 1,
    ) -> None:
        if kind not in ("viewer", "api"):
            raise ValueError(f"kind must be 'viewer' or 'api', got {kind!r}")
        self.id = session_id
        self.kind = kind
        self.game = game
        self.settings = settings
        self.events_every = events_every
        self.created = time.time()
        self.last_activity = time.monotonic()
        self.actor: IdleActor | ReplayActor | DragActor = IdleActor()
        self.stats = LoopStats()
        self.closed_reason: str | None = None
        self._commands: queue.SimpleQueue[Callable[[], None]] = queue.SimpleQueue()
        self._input: queue.Queue[SessionInput] = queue.Queue(maxsize=2048)
        self._subscribers = Subscribers(session_id)
        self._stop = threading.Event()
        self._snapshot: GameSnapshot | None = None
        self._snapshot_every = max(1, round(settings.tick_hz / settings.scene_hz))
        self._clock = 0.0
        self._streamed = 0
        self._resets_seen = 0
        self._fault_times: collections.deque[float] = collections.deque()
        self._thread = threading.Thread(
            target=self._run_clocked if kind == "viewer" else self._run_streamed,
            name=f"game-{log_tag(session_id)}",
            daemon=True,
        )

    # ---- life cycle --------------------------------------------------------------

    def start(self) -> None:
        """Start the loop thread."""
        self._snapshot = self.game.snapshot()
        self._thread.start()

    def stop(self, reason: str, timeout: float = 5.0) -> None:
        """Stop the loop (idempotent) and tell the subscribers why."""
        if self.closed_reason is None:
            self.closed_reason = reason
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout)
        self._emit([Closed(reason=self.closed_reason)])

    @property
    def closed(self) -> bool:
        """Whether the session has been stopped."""
        return self._stop.is_set()

    @property
    def alive(self) -> bool:
        """Whether its thread runs."""
        return self._thread.is_alive()

    def touch(self) -> None:
        """Record activity (it postpones the idle timeout)."""
        self.last_activity = time.monotonic()

    @property
    def idle_s(self) -> float:
        """Seconds since the last activity."""
        return time.monotonic() - self.last_activity

    # ---- talking to the loop -----------------------------------------------------

    def post(self, command: Callable[[], None]) -> None:
        """Run ``command`` on the loop's thread between two ticks."""
        if self.closed:
            raise SessionClosed(f"session {self.id} is closed ({self.closed_reason})")
        self._commands.put(command)

    def call(self, command: Callable[[], Any], timeout: float = 5.0) -> Any:
        """Run ``command`` on the loop's thread and return its result."""
        done = threading.Event()
        box: dict[str, Any] = {}

        def run() -> None:
            try:
                box["value"] = command()
            except Exception as exc:  # handed back to the caller
                box["error"] = exc
            finally:
                done.set()

        self.post(run)
        if not done.wait(timeout):
            raise TimeoutError(f"session {self.id} did not answer within {timeout} s")
        if "error" in box:
            raise box["error"]
        return box.get("value")

    def subscribe(self, subscriber: Subscriber) -> Callable[[], None]:
        """Receive every event (called on the loop's thread; keep it quick)."""
        return self._subscribers.add(subscriber)

    def snapshot(self) -> GameSnapshot | None:
        """The latest state for a viewer (refreshed at ``settings.scene_hz``)."""
        return self._snapshot

    @property
    def table(self) -> TableInfo:
        """The game's hypotheses, objects, goals and scene."""
        g = self.game
        return TableInfo(g.labels, dict(g.objects), g.goals.copy(), g.robot.layout)

    @property
    def actor_kind(self) -> str:
        """``idle``, ``replay`` or ``drag``."""
        return self.actor.kind

    def queued_inputs(self) -> int:
        """Streamed messages received and not yet handled."""
        return self._input.qsize()

    # ---- actors (viewer sessions) ------------------------------------------------

    def play(self, recording: Recording, condition: Condition = Condition()) -> None:
        """Replay a recording, from the next tick.

        The replay is prepared (speed rule, occlusion) on the caller's thread, so
        that the tick that starts it stays short.
        """
        self.touch()
        actor = ReplayActor(recording, self.game.model_set, condition)

        def start() -> None:
            actor.start = self._clock
            self.actor = actor
            self._emit(self.game.start_cycle(actor.name, actor.label, actor.bounds))
            self._emit([ActorStarted(actor="replay", name=actor.name)])

        self.post(start)

    def drag(self, position: Array) -> DragActor:
        """Switch to a dragged marker at ``position``; returns it (move it with ``.move``)."""
        self.touch()
        actor = DragActor(position)

        def start() -> None:
            self.actor = actor
            self._emit(self.game.start_cycle("drag", None, None, auto_end=True))
            self._emit([ActorStarted(actor="drag", name="drag")])

        self.post(start)
        return actor

    def stop_actor(self) -> None:
        """Nobody plays: the current cycle ends and the robot returns."""
        self.touch()

        def stop() -> None:
            self.actor = IdleActor()
            self.game.actor_left()
            self._emit(self.game.start_cycle("idle", None, None))

        self.post(stop)

    def set_threshold(self, threshold: float) -> None:
        """Change Υ (from the next cycle)."""
        self.touch()
        self.post(lambda: self.game.set_threshold(threshold))

    def reset_score(self) -> None:
        """Start counting again."""
        self.touch()

        def reset() -> None:
            self.game.score = type(self.game.score)()
            self.game.cycles.clear()

        self.post(reset)

    # ---- streamed input (api sessions) -------------------------------------------

    def put_nowait(self, item: SessionInput) -> bool:
        """Queue a streamed message; False when the queue is full (back-pressure)."""
        try:
            self._input.put_nowait(item)
        except queue.Full:
            return False
        self.touch()
        return True

    # ---- the loops ---------------------------------------------------------------

    def _emit(self, events: list[GameEvent]) -> None:
        self._subscribers.emit(events)

    def _run_commands(self) -> None:
        while True:
            try:
                command = self._commands.get_nowait()
            except queue.Empty:
                return
            try:
                command()
            except Exception as exc:
                logger.exception("session %s: command failed", log_tag(self.id))
                self._emit([Error(message=str(exc))])

    def _step(self) -> list[GameEvent]:
        """One robot tick of the game, and what a simulation fault means for the session."""
        events = self.game.step()
        if self.game.sim_resets != self._resets_seen and self.game.last_fault is not None:
            self._resets_seen = self.game.sim_resets
            events += self._on_fault(self.game.last_fault)
        return events

    def _on_fault(self, fault: SimulationFault) -> list[GameEvent]:
        logger.warning(
            "session %s simulation reset: %s (reset %d, robot t = %.2f s)",
            log_tag(self.id),
            fault.reason,
            fault.resets,
            fault.robot_t,
            exc_info=fault.error,
        )
        now = time.monotonic()
        self._fault_times.append(now)
        while now - self._fault_times[0] > SIM_RESET_WINDOW_S:
            self._fault_times.popleft()
        if len(self._fault_times) > MAX_SIM_RESETS:
            reason = (
                f"the simulation failed {len(self._fault_times)} times within "
                f"{SIM_RESET_WINDOW_S:g} s (last: {fault.reason})"
            )
            logger.error("session %s stopped: %s", log_tag(self.id), reason)
            if self.closed_reason is None:
                self.closed_reason = reason
            self._stop.set()  # the manager's reaper closes it, with this reason
            return [Error(message=reason)]
        return []

    def _tick(self) -> None:
        self._run_commands()
        events: list[GameEvent] = []
        for t, x in self.actor.samples(self._clock):
            events += self.game.observe(t, x)
        if self.actor.done:
            events += self.game.actor_done()
            self.actor = IdleActor()
        events += self._step()
        self._emit(events)
        if self.stats.ticks % self._snapshot_every == 0:
            self._snapshot = self.game.snapshot()

    def _run_clocked(self) -> None:
        period = self.settings.tick_s
        stats = self.stats
        t0 = time.perf_counter()
        k = 0
        try:
            while not self._stop.is_set():
                deadline = t0 + k * period
                wait = deadline - time.perf_counter()
                if wait > 0:
                    time.sleep(wait)
                begin = time.perf_counter()
                self._clock = k * period
                self._tick()
                end = time.perf_counter()
                stats.ticks += 1
                duration = end - begin
                stats.max_tick_s = max(stats.max_tick_s, duration)
                if len(stats.durations) >= 60_000:
                    del stats.durations[:30_000]
                stats.durations.append(duration)
                if end > deadline + period:
                    stats.late_ticks += 1
                k += 1
                behind = math.floor((time.perf_counter() - t0) / period) - k
                if behind >= 1:
                    k += behind
                    stats.skipped_ticks += behind
                    stats.late_ticks += behind
        except Exception as exc:
            logger.exception("session %s: the game loop failed", log_tag(self.id))
            self.closed_reason = f"error: {exc}"
            self._stop.set()
            self._emit([Error(message=str(exc))])

    def _run_streamed(self) -> None:
        try:
            while not self._stop.is_set():
                self._run_commands()
                try:
                    item = self._input.get(timeout=0.05)
                except queue.Empty:
                    continue
                self._handle(item)
        except Exception as exc:
            logger.exception("session %s: the game loop failed", log_tag(self.id))
            self.closed_reason = f"error: {exc}"
            self._stop.set()
            self._emit([Error(message=str(exc))])

    def _handle(self, item: SessionInput) -> None:
        game = self.game
        if isinstance(item, Sample):
            x = None if item.wrist is None else np.asarray(item.wrist, dtype=float)
            try:
                events = game.observe(item.t, x)
            except ValueError as exc:
                self._emit([Error(message=str(exc))])
                return
            events += self._step()
            self.stats.ticks += 1
            self._streamed += 1
            if self._streamed % self.events_every == 0:
                events.append(game.state_event())
            self._emit(events)
        elif isinstance(item, Start):
            self._streamed = 0
            events = game.start_cycle(item.name, item.label)
            if item.objects is not None:
                objects: dict[str, Array] = {
                    k: np.asarray(v, dtype=np.float64) for k, v in item.objects.items()
                }
                try:
                    game.set_objects(objects)
                except ValueError as exc:
                    events.append(Error(message=str(exc)))
            self._emit(events)
        elif isinstance(item, End):
            self._emit(game.actor_done())
            self._settle(item.realtime)
            self._emit([game.state_event(), Ready(robot_t=game.robot.time)])
        elif isinstance(item, Threshold):
            game.set_threshold(item.value)
        else:
            self._emit([Error(message=f"unknown message {item!r}")])

    def _settle(self, realtime: bool, max_s: float = 15.0) -> None:
        """Step the robot until the cycle is closed and the robot is at rest."""
        period = self.settings.tick_s
        t0 = time.perf_counter()
        for k in itertools.count():
            if self.game.idle or self._stop.is_set() or k * period > max_s:
                return
            if realtime:
                wait = t0 + k * period - time.perf_counter()
                if wait > 0:
                    time.sleep(wait)
            self._emit(self._step())

    def info(self, loop_since: int | None = None) -> dict[str, Any]:
        """JSON-ready summary (``GET /api/sessions/{id}``); tick times after tick
        ``loop_since`` only, if given."""
        g = self.game
        last = g.cycles[-1] if g.cycles else None
        decision = g.decision
        if decision is not None:
            last_decision: dict[str, Any] | None = decision_summary(decision, g.decision_fraction)
        elif last is not None and last.decision is not None:
            action, obj = parse_label(last.decision)
            last_decision = {
                "action": action,
                "object": obj,
                "label": last.decision,
                "t": last.decision_t,
                "fraction": last.fraction,
                "late": last.late,
            }
        else:
            last_decision = None
        return {
            "id": self.id,
            "kind": self.kind,
            "created": self.created,
            "idle_s": self.idle_s,
            "phase": g.phase,
            "robot_phase": g.robot.phase,
            "actor": self.actor.kind,
            "threshold": g.threshold,
            "objects": {k: v.tolist() for k, v in g.objects.items()},
            "score": g.score.to_dict(),
            "ticks": self.stats.ticks,
            "late_ticks": self.stats.late_ticks,
            "sim_resets": g.sim_resets,
            "loop": self.stats.to_dict(loop_since),
            "last_decision": last_decision,
            "last_cycle": None if last is None else last.to_dict(),
        }
