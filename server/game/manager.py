"""The sessions of one server: at most ``settings.max_sessions``, each a game.

With ``settings.game_processes`` (the default) every game runs in a process
of its own (:class:`~server.game.process.ProcessSession`, forked by one
:class:`~server.game.process.GameHost`); without, in a thread of the server
process (:class:`~server.game.sessions.Session`), for comparison. Either way
the web app and the viewer see a :class:`~server.game.sessions.GameSession`.
Sessions idle for longer than ``settings.idle_timeout_s``, and those whose
game stopped, are closed by a reaper thread.
"""

from __future__ import annotations

import logging
import secrets
import threading
from collections.abc import Callable, Mapping

import numpy as np
from numpy.typing import NDArray

from clp.learning import ModelSet
from server.game.game import Game
from server.game.process import GameHost, GameSpec, ProcessSession
from server.game.sessions import (
    GameSession,
    RobotFactory,
    Session,
    SessionsFull,
    log_tag,
    release_memory,
)
from server.settings import Settings

Array = NDArray[np.float64]

logger = logging.getLogger(__name__)


class SessionManager:
    """Creates, finds and closes sessions; at most ``settings.max_sessions`` at once."""

    def __init__(
        self,
        settings: Settings,
        model_set: ModelSet,
        robot_factory: RobotFactory | None = None,
    ) -> None:
        self.settings = settings
        self.model_set = model_set
        self.default_objects = {k: np.asarray(v, float) for k, v in settings.objects.items()}
        self.robots = robot_factory or RobotFactory(model_set, self.default_objects)
        self.host: GameHost | None = (
            GameHost(model_set, settings) if settings.game_processes else None
        )
        self._sessions: dict[str, GameSession] = {}
        self._lock = threading.Lock()
        self._on_close: list[Callable[[GameSession], None]] = []
        self._stop = threading.Event()
        self._reaper: threading.Thread | None = None

    def start(self) -> None:
        """Start the game processes' zygote now (it warms up in the background)."""
        if self.host is not None:
            self.host.start()

    def on_close(self, hook: Callable[[GameSession], None]) -> None:
        """Call ``hook(session)`` after any session is closed."""
        self._on_close.append(hook)

    def create(
        self,
        kind: str,
        objects: Mapping[str, Array] | None = None,
        threshold: float | None = None,
        events_every: int = 1,
    ) -> GameSession:
        """Open a session and start its game (in a process of its own unless
        ``settings.game_processes`` is off).

        Raises:
            SessionsFull: ``max_sessions`` are open.
        """
        objs = self.default_objects if objects is None else objects
        objs = {k: np.asarray(v, dtype=float) for k, v in objs.items()}
        with self._lock:
            if len(self._sessions) >= self.settings.max_sessions:
                raise SessionsFull(
                    f"the server is full: {len(self._sessions)} of "
                    f"{self.settings.max_sessions} games are in progress; try again later"
                )
            # 128 random bits: the id is the only key to a session (never listed).
            session_id = secrets.token_urlsafe(16)
            # Reserve the slot before the (slower) robot construction.
            self._sessions[session_id] = None  # type: ignore[assignment]
        try:
            session: GameSession
            if self.host is not None:
                spec = GameSpec(
                    session_id,
                    kind,
                    objs,
                    self.settings.threshold if threshold is None else threshold,
                    events_every,
                )
                session = ProcessSession(spec, self.host, self.settings)
            else:
                robot = self.robots.make(objs)
                game = Game(
                    self.model_set,
                    objs,
                    robot,
                    threshold=self.settings.threshold if threshold is None else threshold,
                )
                session = Session(session_id, kind, game, self.settings, events_every)
            session.start()
        except BaseException:
            with self._lock:
                self._sessions.pop(session_id, None)
            raise
        with self._lock:
            self._sessions[session_id] = session
        logger.info("session %s (%s) opened; %d open", log_tag(session_id), kind, len(self))
        return session

    def get(self, session_id: str) -> GameSession:
        """The open session ``session_id``; KeyError if there is none."""
        with self._lock:
            session = self._sessions.get(session_id)
        if session is None:
            raise KeyError(session_id)
        return session

    def sessions(self) -> list[GameSession]:
        """Open sessions, oldest first."""
        with self._lock:
            sessions = [s for s in self._sessions.values() if s is not None]
        return sorted(sessions, key=lambda s: s.created)

    def __len__(self) -> int:
        with self._lock:
            return len(self._sessions)

    def close(self, session_id: str, reason: str = "closed") -> bool:
        """Stop and forget a session; False if it was not open."""
        with self._lock:
            session = self._sessions.get(session_id)
            if session is None:
                return False
            del self._sessions[session_id]
        session.stop(reason)
        release_memory()
        logger.info("session %s closed (%s); %d open", log_tag(session_id), reason, len(self))
        for hook in self._on_close:
            try:
                hook(session)
            except Exception:
                logger.exception("on_close hook failed for session %s", log_tag(session_id))
        return True

    def reap(self) -> list[str]:
        """Close sessions idle for too long or whose loop died; returns their ids."""
        closed = []
        for session in self.sessions():
            if session.idle_s > self.settings.idle_timeout_s:
                reason = f"idle for more than {self.settings.idle_timeout_s:g} s"
            elif not session.alive:
                reason = session.closed_reason or "loop stopped"
            else:
                continue
            if self.close(session.id, reason):
                closed.append(session.id)
        return closed

    def start_reaper(self, interval_s: float = 1.0) -> None:
        """Run :meth:`reap` every ``interval_s`` in a background thread."""

        def run() -> None:
            while not self._stop.wait(interval_s):
                try:
                    self.reap()
                except Exception:
                    logger.exception("reaping sessions failed")

        self._reaper = threading.Thread(target=run, name="session-reaper", daemon=True)
        self._reaper.start()

    def close_all(self, reason: str = "server shutting down") -> None:
        """Stop the reaper and every session."""
        self._stop.set()
        for session in self.sessions():
            self.close(session.id, reason)
        if self._reaper is not None:
            self._reaper.join(2.0)
        if self.host is not None:
            self.host.close()
