"""What the routes share: the application's state, created once by the lifespan."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated, Protocol

import anyio
from fastapi import Depends, HTTPException, Request, WebSocket
from fastapi.exceptions import RequestValidationError

from clp.learning import ModelSet
from server.game.catalogue import Catalogue
from server.game.manager import SessionManager
from server.game.uploads import UploadStore
from server.settings import Settings
from server.web.schemas import Limits
from server.web.workers import RecognitionWorkers, request_limits


class Scene(Protocol):
    """What the routes read of the 3-D scene (:class:`server.viewer.scene.SceneServer`),
    so that no router imports viser."""

    @property
    def server(self) -> object | None:
        """The running viser server; None before it starts or after it stops."""
        ...

    @property
    def port(self) -> int:
        """The port viser serves on (the app relays ``/viser`` to it)."""
        ...


@dataclass
class AppState:
    """The loaded model set, the sessions, the recordings, the uploads and the 3-D scene."""

    settings: Settings
    model_set: ModelSet
    sessions: SessionManager
    catalogue: Catalogue
    scene: Scene | None = None
    workers: RecognitionWorkers | None = None
    uploads: UploadStore | None = None
    sockets: set[str] = field(default_factory=set)
    """Sessions with a WebSocket driving them (one at a time)."""
    uploading: set[str] = field(default_factory=set)
    """Clients (by address) with an upload being received or parsed (one each)."""
    upload_turns: dict[str, float] = field(default_factory=dict)
    """When each client may start its next upload (``time.monotonic()``)."""
    upload_threads: anyio.CapacityLimiter = field(init=False)
    """The threads that parse uploads (``max_parallel_uploads``), apart from the pool
    of the other routes."""
    limits: Limits = field(init=False)
    """What a request may hold (settings and the model set)."""

    def __post_init__(self) -> None:
        s = self.settings
        self.upload_threads = anyio.CapacityLimiter(s.max_parallel_uploads)
        self.limits = request_limits(self.model_set, s.max_request_samples, s.max_trajectory_s)


def app_state(request: Request) -> AppState:
    """The application's state; 503 while the server is starting."""
    state = getattr(request.app.state, "clp", None)
    if state is None:
        raise HTTPException(503, "the server is starting")
    return state


async def get_state(request: Request) -> AppState:
    """FastAPI dependency: the application's state (async: FastAPI runs a plain
    function dependency in its thread pool, a thread hop per request)."""
    return app_state(request)


def get_ws_state(websocket: WebSocket) -> AppState:
    """The application's state, for a WebSocket route."""
    return websocket.app.state.clp


def invalid(loc: tuple[str | int, ...], msg: str) -> RequestValidationError:
    """A 422 naming the field ``loc`` (e.g. ``("body", "action")``), shaped as the
    app's other validation errors."""
    return RequestValidationError([{"loc": loc, "msg": msg, "type": "value_error"}])


#: A route parameter ``state: State`` receives the application's state.
State = Annotated[AppState, Depends(get_state)]
