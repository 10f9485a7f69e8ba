"""A process per game: each game's loop runs in a process of its own.

The 100-Hz loop of a game (recognizer, actor, robot) shares no interpreter
with the web app, viser's pusher or the other games, so a busy request, a
garbage collection or another game cannot stall it, and a game that crashes
or hangs takes nothing else with it.

Three kinds of process:

* the **server** (uvicorn's) holds a :class:`ProcessSession` per game: the
  same interface as an in-process :class:`~server.game.sessions.Session`,
  relaying commands out and events and snapshots in over a socket pair;
* one **zygote** (:class:`GameHost`), spawned once: it loads the model set,
  builds and runs one game to warm every cache (MuJoCo's compiled scene,
  numba's compiled kernels), then forks a game process on request. A fork of
  a warmed, single-threaded process starts a game in milliseconds and shares
  its memory until written;
* a **game process** per session, forked by the zygote: it runs an
  in-process :class:`~server.game.sessions.Session` (its loop thread) and a
  relay that sends the session's events as they come (batched) and, for a
  viewer's game, its snapshot at ``settings.scene_hz``. It exits when its
  session is closed or the server's end of its socket closes.

A game process that dies, or sends nothing for ``settings.game_stuck_s``
(it is then killed), is replaced by a fresh game in a new process under the
same session id: its player gets an :class:`~server.game.events.Error` event
saying what happened and a :class:`~server.game.events.Restarted` event; the
round in progress and the score are lost, other games are not touched.
More than ``MAX_RESTARTS`` within ``RESTART_WINDOW_S`` close the session.

Messages are the frozen dataclasses below, pickled between processes of
this server only (a socket pair each, never a file or a network port).
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import gc
import itertools
import logging
import multiprocessing
import os
import queue
import shutil
import signal
import socket
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from multiprocessing.connection import Connection
from multiprocessing.reduction import recv_handle, send_handle
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from clp.evaluation import Condition
from clp.learning import ModelSet
from clp.recordings import Recording
from server.game.events import Closed, Error, GameEvent, Restarted
from server.game.game import Game, GameSnapshot
from server.game.messages import SessionInput
from server.game.sessions import (
    RobotFactory,
    Session,
    SessionClosed,
    Subscribers,
    TableInfo,
    log_tag,
)
from server.settings import Settings

Array = NDArray[np.float64]
Subscriber = Callable[[GameEvent], None]

logger = logging.getLogger(__name__)

#: A session whose game process is replaced more often than this within
#: ``RESTART_WINDOW_S`` is closed: its failures are not transient.
MAX_RESTARTS = 3
#: The window (s) of ``MAX_RESTARTS``.
RESTART_WINDOW_S = 60.0
#: A game process with nothing to send says so this often (s), so that
#: silence means it is stuck.
HEARTBEAT_S = 0.25
#: Streamed samples in flight to a game process at most (its input queue's size).
MAX_IN_FLIGHT = 2048


@dataclass(frozen=True)
class GameSpec:
    """What a game process is asked to run."""

    session_id: str
    kind: str
    objects: Mapping[str, Array]
    threshold: float
    events_every: int


def describe_exit(status: int | None) -> str:
    """How a process ended, from its ``waitpid`` status (None: not known)."""
    if status is None:
        return "it stopped"
    if os.WIFSIGNALED(status):
        sig = os.WTERMSIG(status)
        try:
            name = signal.Signals(sig).name
        except ValueError:
            name = str(sig)
        return f"it was killed by signal {sig} ({name})"
    return f"it exited with code {os.WEXITSTATUS(status)}"


# ---- the messages between the processes (pickled, over socket pairs) ----------------


@dataclass(frozen=True)
class Play:
    """Replay a recording."""

    recording: Recording
    condition: Condition


@dataclass(frozen=True)
class Drag:
    """Switch to a dragged marker at ``position``."""

    position: Array


@dataclass(frozen=True)
class Move:
    """The dragged marker's new position."""

    position: Array


@dataclass(frozen=True)
class Visible:
    """Show or hide the dragged marker."""

    visible: bool


@dataclass(frozen=True)
class StopActor:
    """Nobody plays."""


@dataclass(frozen=True)
class SetThreshold:
    """Change Υ."""

    value: float


@dataclass(frozen=True)
class ResetScore:
    """Start counting again."""


@dataclass(frozen=True)
class Inputs:
    """Streamed WebSocket messages of an API session."""

    items: list[SessionInput]


@dataclass(frozen=True)
class InfoRequest:
    """Ask for :meth:`Session.info`."""

    request: int
    loop_since: int | None


@dataclass(frozen=True)
class Stop:
    """Close the game (the process then exits)."""

    reason: str


Command = Play | Drag | Move | Visible | StopActor | SetThreshold | ResetScore | Inputs | Stop
"""What the server sends a game process (and :class:`InfoRequest`)."""


@dataclass(frozen=True)
class GameReady:
    """The game is built and its loop about to start."""

    table: TableInfo
    scheduling: str
    """How the process is scheduled: ``SCHED_RR 10``, or normal priority and why."""


@dataclass(frozen=True)
class GameFailed:
    """The game could not be built."""

    message: str


@dataclass(frozen=True)
class Update:
    """Events since the last update, the latest snapshot (a viewer's game, at the scene's
    rate), the actor, and how many streamed messages the game has handled."""

    events: list[GameEvent]
    snapshot: GameSnapshot | None
    actor: str
    handled: int


@dataclass(frozen=True)
class InfoReply:
    """The answer to an :class:`InfoRequest`."""

    request: int
    info: dict[str, Any]


@dataclass(frozen=True)
class GameClosed:
    """The session is over; the process exits."""

    reason: str


@dataclass(frozen=True)
class Open:
    """Server → zygote: fork a game process for ``spec`` (its socket follows)."""

    request: int
    spec: GameSpec


@dataclass(frozen=True)
class Warm:
    """Zygote → server: loaded and warm, ready to fork."""

    pid: int


@dataclass(frozen=True)
class Opened:
    """Zygote → server: the game process of request ``request`` is ``pid``."""

    request: int
    pid: int


@dataclass(frozen=True)
class Exited:
    """Zygote → server: game process ``pid`` ended with ``waitpid`` status ``status``."""

    pid: int
    status: int


#: What ``ps``, ``top`` and ``/proc/<pid>/comm`` call the zygote and the game processes.
ZYGOTE_NAME = "clp-zygote"
GAME_NAME = "clp-game"


def set_realtime(priority: int) -> str:
    """Put this process under round-robin real-time scheduling (``SCHED_RR``) at
    ``priority`` (1–99), so that on busy CPUs its 100-Hz loop runs as soon as it wakes;
    what it got: ``"SCHED_RR <priority>"``, or why not (it then keeps its normal priority).

    Needs root or ``CAP_SYS_NICE``. The kernel keeps 5 % of every second for other
    tasks (``sched_rt_runtime_us``), and a game sleeps most of each tick.
    """
    try:
        os.sched_setscheduler(0, os.SCHED_RR, os.sched_param(priority))
    except (OSError, AttributeError) as exc:
        return f"normal priority ({exc})"
    return f"SCHED_RR {priority}"


def set_process_name(name: str) -> None:
    """Name this process (Linux ``prctl(PR_SET_NAME)``; elsewhere nothing)."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6").prctl(15, name.encode()[:15], 0, 0, 0)
    except (OSError, AttributeError):
        pass


# ---- the game process ----------------------------------------------------------------


class _Relay:
    """Inside a game process: the session, and the socket to the server."""

    def __init__(self, conn: Connection, session: Session, settings: Settings) -> None:
        self.conn = conn
        self.session = session
        self.settings = settings
        self.outbox: queue.SimpleQueue[GameEvent] = queue.SimpleQueue()
        self.inputs = 0
        self.drag: Any = None
        self._send_lock = threading.Lock()
        self._gone = threading.Event()
        session.subscribe(self._queue)

    def _queue(self, event: GameEvent) -> None:
        if not isinstance(event, Closed):  # the server's side says that itself
            self.outbox.put(event)

    def send(self, message: Update | InfoReply | GameClosed) -> None:
        with self._send_lock:
            self.conn.send(message)

    def receive(self) -> None:
        """The server's commands, until it closes its end or says stop."""
        session = self.session
        try:
            while True:
                message = self.conn.recv()
                if isinstance(message, Inputs):
                    for item in message.items:
                        if session.put_nowait(item):
                            self.inputs += 1
                elif isinstance(message, Move):
                    if self.drag is not None:
                        self.drag.move(message.position)
                elif isinstance(message, Visible):
                    if self.drag is not None:
                        self.drag.set_visible(message.visible)
                elif isinstance(message, Play):
                    self.drag = None
                    session.play(message.recording, message.condition)
                elif isinstance(message, Drag):
                    self.drag = session.drag(message.position)
                elif isinstance(message, StopActor):
                    self.drag = None
                    session.stop_actor()
                elif isinstance(message, SetThreshold):
                    session.set_threshold(message.value)
                elif isinstance(message, ResetScore):
                    session.reset_score()
                elif isinstance(message, InfoRequest):
                    self.send(InfoReply(message.request, session.info(message.loop_since)))
                elif isinstance(message, Stop):
                    session.stop(message.reason)
                    return
        except (EOFError, OSError):
            session.stop("the server closed the game")
        finally:
            self._gone.set()

    def run(self) -> None:
        """Send events as they come, snapshots at the scene's rate, until the session ends."""
        session = self.session
        viewer = session.kind == "viewer"
        period = 1.0 / self.settings.scene_hz
        last_snapshot: GameSnapshot | None = None
        next_snapshot = time.monotonic()
        last_sent = 0.0
        while True:
            timeout = max(0.0, min(next_snapshot - time.monotonic(), HEARTBEAT_S))
            events: list[GameEvent] = []
            try:
                events.append(self.outbox.get(timeout=timeout if viewer else HEARTBEAT_S))
                while True:
                    events.append(self.outbox.get_nowait())
            except queue.Empty:
                pass
            snapshot = None
            now = time.monotonic()
            if viewer and now >= next_snapshot:
                next_snapshot = now + period
                current = session.snapshot()
                if current is not last_snapshot:
                    snapshot = last_snapshot = current
            done = session.closed and not session.alive
            if events or snapshot is not None or done or now - last_sent >= HEARTBEAT_S:
                handled = self.inputs - session.queued_inputs()
                try:
                    self.send(Update(events, snapshot, session.actor.kind, handled))
                except OSError:  # the server's end is closed: nobody to play for
                    session.stop("the server closed the game")
                    return
                last_sent = now
            if done or self._gone.is_set():
                with contextlib.suppress(Exception):
                    self.send(GameClosed(session.closed_reason or "closed"))
                return


def _game_main(
    conn: Connection,
    spec: GameSpec,
    model_set: ModelSet,
    factory: RobotFactory,
    settings: Settings,
) -> None:
    """A forked game process: build the game, run its session and the relay, exit."""
    scheduling = "normal priority"
    if settings.game_realtime_priority:  # before any thread: they inherit it
        scheduling = set_realtime(settings.game_realtime_priority)
    objects = {k: np.asarray(v, dtype=float) for k, v in spec.objects.items()}
    try:
        robot = factory.make(objects)
        game = Game(model_set, objects, robot, threshold=spec.threshold)
        session = Session(spec.session_id, spec.kind, game, settings, spec.events_every)
    except Exception as exc:
        conn.send(GameFailed(f"{type(exc).__name__}: {exc}"))
        return
    conn.send(GameReady(session.table, scheduling))
    relay = _Relay(conn, session, settings)
    session.start()
    receiver = threading.Thread(target=relay.receive, name="relay-in", daemon=True)
    receiver.start()
    relay.run()


def _warm_up(model_set: ModelSet, factory: RobotFactory, settings: Settings) -> None:
    """Run one game for a second of a reach so that every lazy cache is filled."""
    objects = {k: np.asarray(v, dtype=float) for k, v in settings.objects.items()}
    game = Game(model_set, objects, factory.make(objects), threshold=settings.threshold)
    game.start_cycle("warm-up", None, None)
    start = np.array([0.45, 0.0, 0.05])
    goal = game.goals[0]
    for k in range(100):
        s = min(1.0, k / 80)
        game.observe(k * settings.tick_s, start + (goal - start) * s * s * (3 - 2 * s))
        game.step()
    game.snapshot()


def _zygote_main(conn: Connection, models_dir: str, settings: Settings) -> None:
    """The zygote: load and warm once, then fork a game process per request."""
    from clp.model_io import load_model_set

    set_process_name(ZYGOTE_NAME)
    # A Ctrl-C or a service stop signals the whole process group: the server stops the
    # zygote itself (it closes its socket), and the zygote its game processes.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    logging.basicConfig(level=logging.WARNING)
    model_set = load_model_set(models_dir)
    objects = {k: np.asarray(v, dtype=float) for k, v in settings.objects.items()}
    factory = RobotFactory(model_set, objects)
    _warm_up(model_set, factory, settings)
    # What every game process inherits: a short GIL switch interval (a waking loop
    # takes the interpreter from the relay at once) and the long-lived objects
    # frozen out of the collector (no pause over them, and their pages stay shared).
    sys.setswitchinterval(0.001)
    gc.collect()
    gc.freeze()
    conn.send(Warm(os.getpid()))
    children: set[int] = set()
    try:
        while True:
            if conn.poll(0.1):
                try:
                    message = conn.recv()
                except EOFError:
                    return
                if isinstance(message, Open):
                    spec = message.spec
                    fd = recv_handle(conn)
                    pid = os.fork()
                    if pid == 0:  # the game process
                        status = 0
                        try:
                            conn.close()
                            set_process_name(GAME_NAME)  # SIGINT, SIGTERM ignored, as above
                            _game_main(Connection(fd), spec, model_set, factory, settings)
                        except BaseException:
                            logger.exception("game process %d failed", os.getpid())
                            status = 1
                        finally:
                            os._exit(status)
                    os.close(fd)
                    children.add(pid)
                    conn.send(Opened(message.request, pid))
            while children:
                pid, status = os.waitpid(-1, os.WNOHANG)
                if pid == 0:
                    break
                children.discard(pid)
                conn.send(Exited(pid, status))
    except (EOFError, OSError, BrokenPipeError):
        return
    finally:
        for pid in children:  # the server has stopped its games; these are leftovers
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)


# ---- the server's side ---------------------------------------------------------------


class GameHost:
    """The server's handle on the zygote: opens game processes, learns how they end.

    Args:
        model_set: the models every game uses (saved once to a private folder the
            zygote loads).
        settings: the server's (tick rate, objects, scene rate).
    """

    def __init__(self, model_set: ModelSet, settings: Settings) -> None:
        self.model_set = model_set
        self.settings = settings
        self._lock = threading.Lock()
        self._send_lock = threading.Lock()
        self._conn: Connection | None = None
        self._process: multiprocessing.process.BaseProcess | None = None
        self._ready = threading.Event()
        self._requests = itertools.count()
        self._pending: dict[int, tuple[threading.Event, list[int]]] = {}
        self._exits: dict[int, int] = {}
        self._exit_waiters: dict[int, threading.Event] = {}
        self._folder: Path | None = None
        self._closed = False
        self.zygote_pid: int | None = None

    def _start(self) -> None:
        """Spawn the zygote (caller holds ``_lock``)."""
        from clp.model_io import save_model_set

        if self._folder is None:
            self._folder = Path(tempfile.mkdtemp(prefix="clp-games-"))
            save_model_set(self.model_set, self._folder / "models")
        context = multiprocessing.get_context("spawn")
        ours, theirs = context.Pipe(duplex=True)
        # One BLAS thread: the zygote must have no threads when it forks, and a
        # game's small matrices gain nothing from more.
        saved = {k: os.environ.get(k) for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")}
        os.environ.update({k: "1" for k in saved})
        try:
            process = context.Process(
                target=_zygote_main,
                args=(theirs, str(self._folder / "models"), self.settings),
                name="clp-game-zygote",
                daemon=True,
            )
            process.start()
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        theirs.close()
        self._conn, self._process = ours, process
        self._ready.clear()
        threading.Thread(target=self._read, args=(ours,), name="zygote-in", daemon=True).start()

    def start(self) -> None:
        """Spawn the zygote now (it warms up in the background)."""
        with self._lock:
            if self._process is None and not self._closed:
                self._start()

    def _read(self, conn: Connection) -> None:
        try:
            while True:
                message = conn.recv()
                if isinstance(message, Warm):
                    self.zygote_pid = message.pid
                    self._ready.set()
                elif isinstance(message, Opened):
                    waiter = self._pending.pop(message.request, None)
                    if waiter is not None:
                        waiter[1].append(message.pid)
                        waiter[0].set()
                elif isinstance(message, Exited):
                    pid, status = message.pid, message.status
                    self._exits[pid] = status
                    if len(self._exits) > 1000:
                        self._exits.pop(next(iter(self._exits)))
                    event = self._exit_waiters.pop(pid, None)
                    if event is not None:
                        event.set()
        except (EOFError, OSError, TypeError, ValueError):
            pass  # the zygote is gone, or close() closed our end
        with self._lock:
            if self._conn is conn:  # it died: the next open starts another
                logger.warning("the game zygote stopped")
                self._conn = None
                self._process = None
            for event, _ in self._pending.values():
                event.set()

    def open(self, spec: GameSpec, timeout: float = 120.0) -> tuple[Connection, int]:
        """Fork a game process for ``spec``: (our end of its socket, its pid).

        Raises:
            RuntimeError: the zygote could not start or fork in time.
        """
        with self._lock:
            if self._closed:
                raise RuntimeError("the game host is closed")
            if self._process is None:
                self._start()
        if not self._ready.wait(timeout):
            raise RuntimeError(f"the game processes' zygote was not ready within {timeout:g} s")
        ours, theirs = socket.socketpair()
        request = next(self._requests)
        done: tuple[threading.Event, list[int]] = (threading.Event(), [])
        self._pending[request] = done
        try:
            with self._send_lock:
                conn, process = self._conn, self._process
                if conn is None or process is None or process.pid is None:
                    raise RuntimeError("the game processes' zygote is not running")
                conn.send(Open(request, spec))
                send_handle(conn, theirs.fileno(), process.pid)
        except (OSError, RuntimeError) as exc:
            self._pending.pop(request, None)
            ours.close()
            raise RuntimeError(f"could not start a game process: {exc}") from exc
        finally:
            theirs.close()
        if not done[0].wait(10.0) or not done[1]:
            self._pending.pop(request, None)
            ours.close()
            raise RuntimeError("the game processes' zygote did not fork a game")
        return Connection(ours.detach()), done[1][0]

    def exit_status(self, pid: int, wait_s: float = 0.0) -> int | None:
        """How game process ``pid`` ended (its ``waitpid`` status), waiting up to ``wait_s``."""
        if pid not in self._exits and wait_s > 0:
            event = self._exit_waiters.setdefault(pid, threading.Event())
            if pid not in self._exits:
                event.wait(wait_s)
        return self._exits.get(pid)

    def close(self) -> None:
        """Stop the zygote (its game processes see their sockets close and exit)."""
        with self._lock:
            self._closed = True
            conn, process = self._conn, self._process
            self._conn = self._process = None
        if conn is not None:
            conn.close()
        if process is not None:
            process.join(5.0)
            if process.is_alive():
                process.kill()
                process.join(2.0)
        if self._folder is not None:
            shutil.rmtree(self._folder, ignore_errors=True)


class _DragHandle:
    """The server's side of a dragged marker: moves go to the game process."""

    def __init__(self, session: ProcessSession, position: Array) -> None:
        self._session = session
        self._position = np.asarray(position, dtype=float).copy()

    def move(self, position: Array) -> None:
        """The marker's new position (scene frame, m), shape (3,)."""
        p = np.asarray(position, dtype=float)
        if p.shape != (3,) or not np.isfinite(p).all():
            raise ValueError(f"position must be 3 finite numbers, got {position!r}")
        self._position = p.copy()
        self._session.send(Move(p))

    def set_visible(self, visible: bool) -> None:
        """Hide the marker (occlusion by hand) or show it."""
        self._session.send(Visible(bool(visible)))

    @property
    def position(self) -> Array:
        """Last position sent, shape (3,)."""
        return self._position.copy()


class ProcessSession:
    """A game session whose game runs in a process of its own (the server's side).

    Offers what :class:`~server.game.sessions.Session` offers to the web app and
    the viewer; every command is relayed to the game process.
    """

    def __init__(self, spec: GameSpec, host: GameHost, settings: Settings) -> None:
        if spec.kind not in ("viewer", "api"):
            raise ValueError(f"kind must be 'viewer' or 'api', got {spec.kind!r}")
        self.id = spec.session_id
        self.kind = spec.kind
        self.spec = spec
        self.host = host
        self.settings = settings
        self.created = time.time()
        self.last_activity = time.monotonic()
        self.closed_reason: str | None = None
        self.restarts = 0
        self.pid: int | None = None
        self.scheduling = ""
        self.table: TableInfo
        self._conn: Connection | None = None
        self._send_lock = threading.Lock()
        self._subscribers = Subscribers(spec.session_id)
        self._stop = threading.Event()
        self._reader_done = threading.Event()
        self._snapshot: GameSnapshot | None = None
        self._actor_kind = "idle"
        self._sent_inputs = 0
        self._handled_inputs = 0
        self._replies: dict[int, tuple[threading.Event, list[Any]]] = {}
        self._requests = itertools.count()
        self._restart_times: collections.deque[float] = collections.deque()

    # ---- life cycle --------------------------------------------------------------

    def _attach(self) -> None:
        conn, pid = self.host.open(self.spec)
        if not conn.poll(30.0):
            conn.close()
            raise RuntimeError("the game process did not start within 30 s")
        message = conn.recv()
        if not isinstance(message, GameReady):
            conn.close()
            detail = message.message if isinstance(message, GameFailed) else repr(message)
            raise RuntimeError(f"the game process could not start the game: {detail}")
        self.table = message.table
        self.scheduling = message.scheduling
        self._conn, self.pid = conn, pid
        self._sent_inputs = self._handled_inputs = 0
        self._snapshot = None
        self._actor_kind = "idle"

    def start(self) -> None:
        """Open the game process and start relaying its events."""
        self._attach()
        self.touch()
        self._reader = threading.Thread(
            target=self._read, name=f"game-in-{log_tag(self.id)}", daemon=True
        )
        self._reader.start()

    def stop(self, reason: str, timeout: float = 5.0) -> None:
        """Stop the game (idempotent) and tell the subscribers why."""
        if self.closed_reason is None:
            self.closed_reason = reason
        first = not self._stop.is_set()
        self._stop.set()
        if first:
            with contextlib.suppress(OSError, ValueError):
                self.send(Stop(self.closed_reason))
        if threading.current_thread() is not getattr(self, "_reader", None):
            self._reader_done.wait(timeout)
        conn = self._conn
        if conn is not None:
            conn.close()
        self._emit([Closed(reason=self.closed_reason)])

    @property
    def closed(self) -> bool:
        """Whether the session has been stopped."""
        return self._stop.is_set()

    @property
    def alive(self) -> bool:
        """Whether its relay runs (a game process dying is replaced, not an end)."""
        return not self._reader_done.is_set()

    def touch(self) -> None:
        """Record activity (it postpones the idle timeout)."""
        self.last_activity = time.monotonic()

    @property
    def idle_s(self) -> float:
        """Seconds since the last activity."""
        return time.monotonic() - self.last_activity

    # ---- the relay ---------------------------------------------------------------

    def send(self, message: Command | InfoRequest) -> None:
        """Send a command to the game process (dropped while it is being replaced)."""
        conn = self._conn
        if conn is None:
            return
        with self._send_lock:
            try:
                conn.send(message)
            except (OSError, ValueError):
                pass  # the reader notices the process is gone and replaces it

    def _command(self, message: Command) -> None:
        if self.closed:
            raise SessionClosed(f"session {self.id} is closed ({self.closed_reason})")
        self.touch()
        self.send(message)

    def _read(self) -> None:
        try:
            while not self._stop.is_set():
                conn = self._conn
                if conn is None:
                    return
                lost = None
                try:
                    if conn.poll(self.settings.game_stuck_s):
                        self._on_message(conn.recv())
                        continue
                    lost = f"it sent nothing for {self.settings.game_stuck_s:g} s and was stopped"
                    self._kill()
                except (EOFError, OSError, ValueError):
                    if self._stop.is_set():
                        return
                    lost = None
                if self._stop.is_set():
                    return
                self._replace(lost)
        except Exception as exc:
            logger.exception("session %s: relaying its game failed", log_tag(self.id))
            if self.closed_reason is None:
                self.closed_reason = f"error: {exc}"
            self._stop.set()
            self._emit([Error(message=str(exc))])
        finally:
            self._reader_done.set()

    def _on_message(self, message: Update | InfoReply | GameClosed) -> None:
        if isinstance(message, Update):
            if message.snapshot is not None:
                self._snapshot = message.snapshot
            self._actor_kind = message.actor
            self._handled_inputs = message.handled
            self._emit(message.events)
        elif isinstance(message, InfoReply):
            waiter = self._replies.pop(message.request, None)
            if waiter is not None:
                waiter[1].append(message.info)
                waiter[0].set()
        elif isinstance(message, GameClosed):
            if self.closed_reason is None:
                self.closed_reason = message.reason
            self._stop.set()  # the manager's reaper closes it, with this reason

    def _kill(self) -> None:
        if self.pid is not None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.pid, signal.SIGKILL)

    def _replace(self, lost: str | None) -> None:
        """The game process is gone: say why, and start a fresh game in a new one."""
        old = self.pid
        if lost is None:
            lost = describe_exit(None if old is None else self.host.exit_status(old, 0.5))
        conn, self._conn = self._conn, None
        if conn is not None:
            conn.close()
        for event, _ in list(self._replies.values()):
            event.set()
        now = time.monotonic()
        self._restart_times.append(now)
        while now - self._restart_times[0] > RESTART_WINDOW_S:
            self._restart_times.popleft()
        logger.error("session %s: its game process %s stopped: %s", log_tag(self.id), old, lost)
        if len(self._restart_times) > MAX_RESTARTS:
            reason = (
                f"the game's process stopped {len(self._restart_times)} times within "
                f"{RESTART_WINDOW_S:g} s (last: {lost})"
            )
            self.closed_reason = self.closed_reason or reason
            self._stop.set()
            self._emit([Error(message=reason)])
            return
        message = (
            f"The game's process stopped ({lost}); a new game has started. "
            "The round in progress and the score were lost."
        )
        try:
            self._attach()
        except RuntimeError as exc:
            reason = f"the game's process stopped ({lost}) and could not be restarted: {exc}"
            self.closed_reason = self.closed_reason or reason
            self._stop.set()
            self._emit([Error(message=reason)])
            return
        self.restarts += 1
        self._emit([Error(message=message), Restarted(reason=lost)])

    def _emit(self, events: list[GameEvent]) -> None:
        self._subscribers.emit(events)

    # ---- what a Session offers ---------------------------------------------------

    def subscribe(self, subscriber: Subscriber) -> Callable[[], None]:
        """Receive every event (called on the relay's thread; keep it quick)."""
        return self._subscribers.add(subscriber)

    def snapshot(self) -> GameSnapshot | None:
        """The latest state the game process sent (at ``settings.scene_hz``)."""
        return self._snapshot

    @property
    def actor_kind(self) -> str:
        """``idle``, ``replay`` or ``drag``, as the game process last said."""
        return self._actor_kind

    def play(self, recording: Recording, condition: Condition = Condition()) -> None:
        """Replay a recording, from the game's next tick."""
        self._actor_kind = "replay"
        self._command(Play(recording, condition))

    def drag(self, position: Array) -> _DragHandle:
        """Switch to a dragged marker at ``position``; move it with ``.move``."""
        handle = _DragHandle(self, position)
        self._actor_kind = "drag"
        self._command(Drag(np.asarray(position, dtype=float)))
        return handle

    def stop_actor(self) -> None:
        """Nobody plays: the current cycle ends and the robot returns."""
        self._command(StopActor())

    def set_threshold(self, threshold: float) -> None:
        """Change Υ (from the next cycle; a replacement game starts with it too)."""
        self._command(SetThreshold(threshold))
        self.spec = dataclasses.replace(self.spec, threshold=threshold)

    def reset_score(self) -> None:
        """Start counting again."""
        self._command(ResetScore())

    def put_nowait(self, item: SessionInput) -> bool:
        """Relay a streamed message; False while ``MAX_IN_FLIGHT`` are unhandled."""
        if self._sent_inputs - self._handled_inputs >= MAX_IN_FLIGHT:
            return False
        self._sent_inputs += 1
        self.touch()
        self.send(Inputs([item]))
        return True

    def info(self, loop_since: int | None = None, timeout: float = 5.0) -> dict[str, Any]:
        """JSON-ready summary from the game process (``GET /api/sessions/{id}``)."""
        request = next(self._requests)
        waiter: tuple[threading.Event, list[Any]] = (threading.Event(), [])
        self._replies[request] = waiter
        self.send(InfoRequest(request, loop_since))
        if not waiter[0].wait(timeout) or not waiter[1]:
            self._replies.pop(request, None)
            if self.closed:
                raise SessionClosed(f"session {self.id} is closed ({self.closed_reason})")
            raise TimeoutError(f"session {self.id}'s game did not answer within {timeout:g} s")
        info: dict[str, Any] = waiter[1][0]
        info.update(
            id=self.id,
            created=self.created,
            idle_s=self.idle_s,
            process={"pid": self.pid, "restarts": self.restarts, "scheduling": self.scheduling},
        )
        return info
