"""The viser server and the pusher thread: a game session and a view per browser.

:class:`SceneServer` runs the viser server (its own thread and port, relayed
by the app at ``/viser``) and gives every browser that connects a game
session of its own and a :class:`~server.viewer.view.ClientView`: the scene
nodes and GUI of that client only. A pusher thread renders every view from
its session's latest :class:`~server.game.game.GameSnapshot` at
``settings.scene_hz``.

The package, by concern: ``meshes`` (the geometry from MuJoCo), ``nodes``
(one client's nodes, built once and posed inside ``client.atomic()``),
``panel`` (the panel's text and HTML, pure functions of a snapshot), ``camera``
(the presets, fitted to a canvas, and the drag's plane), ``keyboard`` (the
marker moved by keys), ``view`` (one browser's nodes, panel and controls) and
this module.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque

import numpy as np
import viser

from server.game.catalogue import Catalogue
from server.game.manager import SessionManager
from server.game.sessions import GameSession, SessionsFull, log_tag
from server.settings import Settings
from server.viewer.camera import OVERVIEW
from server.viewer.view import ClientView

logger = logging.getLogger(__name__)


class SceneServer:
    """The viser server: a session and a view per connected browser."""

    def __init__(self, settings: Settings, sessions: SessionManager, catalogue: Catalogue) -> None:
        self.settings = settings
        self.sessions = sessions
        self.catalogue = catalogue
        self.server: viser.ViserServer | None = None
        self._views: dict[int, ClientView] = {}
        # Clients whose view is being built, and those of them that left meanwhile
        # (viser may run a client's disconnect while its connect is still busy).
        self._connecting: set[int] = set()
        self._left_early: set[int] = set()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._pusher: threading.Thread | None = None
        self.render_seconds: deque[float] = deque(maxlen=10_000)
        sessions.on_close(self._session_closed)

    def start(self) -> None:
        """Start viser (its own thread) and the pusher thread."""
        server = viser.ViserServer(
            host=self.settings.viser_host, port=self.settings.viser_port, verbose=False
        )
        server.gui.configure_theme(control_width="large", show_logo=False, show_share_button=False)
        server.gui.main_panel.dock_right()
        server.scene.set_up_direction("+z")
        server.initial_camera.position = OVERVIEW.position
        server.initial_camera.look_at = OVERVIEW.look_at
        server.initial_camera.fov = float(np.radians(OVERVIEW.fov_deg))
        server.scene.add_grid(
            "/floor", width=3.0, height=3.0, cell_size=0.25, position=(0, 0, -0.7)
        )
        server.on_client_connect(self._connect)
        server.on_client_disconnect(self._disconnect)
        self.server = server
        self._pusher = threading.Thread(target=self._push, name="scene-pusher", daemon=True)
        self._pusher.start()
        logger.info("viser listening on %s:%d", self.settings.viser_host, self.port)

    @property
    def port(self) -> int:
        """The port viser actually bound (it moves on if the asked one is taken)."""
        if self.server is None:
            raise RuntimeError("the scene server is not started")
        return self.server.get_port()

    def stop(self) -> None:
        """Stop the pusher and viser."""
        self._stop.set()
        if self._pusher is not None:
            self._pusher.join(2.0)
        if self.server is not None:
            self.server.stop()
            self.server = None

    def views(self) -> list[ClientView]:
        """Views of the connected clients."""
        with self._lock:
            return list(self._views.values())

    def _connect(self, client: viser.ClientHandle) -> None:
        with self._lock:
            self._connecting.add(client.client_id)
        try:
            self._open_view(client)
        finally:
            with self._lock:
                self._connecting.discard(client.client_id)
                self._left_early.discard(client.client_id)

    def _open_view(self, client: viser.ClientHandle) -> None:
        try:
            session = self.sessions.create("viewer")
        except SessionsFull as exc:
            client.gui.add_markdown(f"**{exc}.**")
            logger.info("client %d refused: %s", client.client_id, exc)
            return
        try:
            view = ClientView(client, session, self.catalogue, self.settings)
        except Exception:
            logger.exception("could not build the view of client %d", client.client_id)
            self.sessions.close(session.id, "view failed")
            return
        with self._lock:
            left = client.client_id in self._left_early
            if not left:
                self._views[client.client_id] = view
        if left:  # its disconnect came while the view was built: nobody will close it
            view.close("disconnected", notify=False)
            self.sessions.close(session.id, "viewer disconnected")
            return
        logger.info("client %d plays session %s", client.client_id, log_tag(session.id))

    def _disconnect(self, client: viser.ClientHandle) -> None:
        with self._lock:
            view = self._views.pop(client.client_id, None)
            if view is None and client.client_id in self._connecting:
                self._left_early.add(client.client_id)
        if view is not None:
            view.close("disconnected", notify=False)
            self.sessions.close(view.session.id, "viewer disconnected")

    def _session_closed(self, session: GameSession) -> None:
        with self._lock:
            views = [v for v in self._views.values() if v.session is session]
        for view in views:
            view.close(session.closed_reason or "closed")

    def _push(self) -> None:
        period = 1.0 / self.settings.scene_hz
        next_t = time.perf_counter()
        while not self._stop.is_set():
            next_t += period
            for view in self.views():
                t0 = time.perf_counter()
                try:
                    view.render()
                except Exception:
                    logger.exception("rendering client %d failed", view.client.client_id)
                self.render_seconds.append(time.perf_counter() - t0)
            wait = next_t - time.perf_counter()
            if wait > 0:
                self._stop.wait(wait)
            else:
                next_t = time.perf_counter()
