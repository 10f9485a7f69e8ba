"""What the routes share: the application's state, created once by the lifespan."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

from fastapi import Depends, HTTPException, Request, WebSocket

from clp.learning import ModelSet
from server.catalogue import Catalogue
from server.scene import SceneServer
from server.sessions import SessionManager
from server.settings import Settings
from server.workers import RecognitionWorkers


@dataclass
class AppState:
    """The loaded model set, the sessions, the recordings and the 3-D scene."""

    settings: Settings
    model_set: ModelSet
    sessions: SessionManager
    catalogue: Catalogue
    scene: SceneServer | None = None
    workers: RecognitionWorkers | None = None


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


#: A route parameter ``state: State`` receives the application's state.
State = Annotated[AppState, Depends(get_state)]
