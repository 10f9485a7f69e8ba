"""The FastAPI application: ``create_app(settings)``.

The lifespan loads the model set once, opens the session manager (and its
reaper of idle sessions) and starts the viser scene; on shutdown it closes
every session and stops viser. Uploaded recordings are kept in
``settings.uploads_dir`` (``server.game.uploads``). Routes live in
``server.web.routers``, one module per resource; the OpenAPI docs are at ``/docs``.
"""

from __future__ import annotations

import gc
import logging
import re
import sys
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import JSONResponse
from fastapi.staticfiles import StaticFiles
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import Match
from starlette.types import ASGIApp

from clp.learning import ModelSet
from server.game.catalogue import Catalogue
from server.game.manager import SessionManager
from server.game.uploads import UploadStore
from server.settings import Settings
from server.web import log_redaction, openapi
from server.web.middleware import BodyLimit, BodyRules, InstanceHeader, RecognizeFastPath
from server.web.routers import models, pages, recognition, recordings, sessions
from server.web.routers.deps import AppState
from server.web.schemas import MAX_COORDINATE, MAX_TIME
from server.web.workers import RecognitionWorkers, warm_up

logger = logging.getLogger(__name__)

DESCRIPTION = """
The game of *Recognition (along with Generation) of Actions from Demonstration*
(Closed Loop Primitives, §VII): an actor reaches one of two objects from its
left, right, top or bottom; iCub recognizes the action online by mentally
simulating every action–object pair with the learned CLPs (eq. 11–12), blinks
when rs_top1 / rs_top2 exceeds Υ, and answers with the counter action.

Play it in the browser at [/](/) or headlessly with `clp client play`.
"""


class _App(FastAPI):
    """FastAPI inside a front of its own: the instance's header (when named), CORS (when on),
    the body limit and the recognize fast path (``server.web.middleware``), in that order,
    around FastAPI's whole middleware stack. A relayed ``POST /api/recognize`` so passes
    none of FastAPI's error, telemetry and body-size layers (what they did for it, the front
    does: the 413, the errors of the workers' pool), and every other request passes the
    front first as before."""

    front: Callable[[ASGIApp], ASGIApp] | None = None
    """What wraps the stack (create_app sets it)."""

    def build_middleware_stack(self) -> ASGIApp:
        stack = super().build_middleware_stack()
        return stack if self.front is None else self.front(stack)


def body_kinds(app: FastAPI) -> Callable[[str], str | None]:
    """The media type each POST route's body must have (None: no body), as its OpenAPI
    description declares it (``application/json`` for a pydantic body, ``text/csv`` for
    an upload). Computed at the first request, when every route is in."""
    table: list[tuple[re.Pattern[str], str]] = []

    def build() -> None:
        for template, item in app.openapi()["paths"].items():
            content = item.get("post", {}).get("requestBody", {}).get("content", {})
            if content:
                pattern = re.sub(r"\\\{[^/]+?\\\}", "[^/]+", re.escape(template))
                table.append((re.compile(f"^{pattern}$"), next(iter(content))))

    def kind_of(path: str) -> str | None:
        if not table:
            build()
        for regex, kind in table:
            if regex.match(path):
                return kind
        return None

    return kind_of


def create_app(settings: Settings | None = None, model_set: ModelSet | None = None) -> FastAPI:
    """Build the app.

    Args:
        settings: server settings (default ``Settings()``).
        model_set: an already loaded model set; by default the lifespan loads
            ``settings.models_dir``.
    """
    settings = settings or Settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        ms = model_set
        if ms is None:
            from clp.model_io import load_model_set, model_set_exists

            if not model_set_exists(settings.models_dir):
                raise RuntimeError(
                    f"no trained model set in {settings.models_dir}; run `clp serve` "
                    "(it trains one) or `clp train`"
                )
            ms = load_model_set(settings.models_dir)
        logger.info("model set %r: actions %s", ms.dataset_name, ", ".join(ms.actions))
        warm_up(ms)
        manager = SessionManager(settings, ms)
        uploads = UploadStore(
            settings.uploads_dir,
            max_bytes=settings.max_upload_bytes,
            max_rows=settings.max_request_samples,
            max_duration_s=settings.max_trajectory_s,
            max_files=settings.max_uploads,
            max_coordinate=MAX_COORDINATE,
            max_time=MAX_TIME,
        )
        catalogue = Catalogue(settings.recordings_dir, uploads)
        state = AppState(settings, ms, manager, catalogue, uploads=uploads)
        scene = None
        if settings.scene:
            from server.viewer.scene import SceneServer

            scene = SceneServer(settings, manager, catalogue)
            scene.start()
            state.scene = scene
            manager.start()  # browsers will play: warm the game processes' zygote now
        if settings.recognize_workers > 0:
            state.workers = await RecognitionWorkers.start(
                ms,
                settings.recognize_workers,
                state.limits,
                settings.recognize_timeout_s,
                nice=settings.recognize_nice,
            )
        manager.start_reaper()
        openapi.install(app, ms.actions, ms.objects, settings.objects, settings.object_range_m)
        redaction = log_redaction.install()
        app.state.clp = state
        # The 100-Hz loops wake every 10 ms; a short GIL switch interval (5 ms by
        # default) lets a waking loop take the interpreter from the scene pusher.
        switch_interval = sys.getswitchinterval()
        sys.setswitchinterval(min(switch_interval, 0.001))
        # Models, kernels, MuJoCo and viser leave hundreds of thousands of
        # long-lived objects; a full collection over them takes ~0.1 s, a
        # pause in every game loop. Frozen, the collector skips them.
        gc.collect()
        gc.freeze()
        try:
            yield
        finally:
            log_redaction.uninstall(redaction)
            gc.unfreeze()
            sys.setswitchinterval(switch_interval)
            manager.close_all()
            if scene is not None:
                scene.stop()
            if state.workers is not None:
                state.workers.close()
            app.state.clp = None

    app = _App(
        title="CLP game server",
        description=DESCRIPTION,
        version="0.1.0",
        lifespan=lifespan,
    )
    app.state.clp = None

    @app.exception_handler(RequestValidationError)
    async def validation_error(request: Request, exc: RequestValidationError) -> JSONResponse:
        # FastAPI echoes the whole input back; a trajectory makes that unreadable.
        errors = [
            {"loc": list(e.get("loc", ())), "msg": e.get("msg", ""), "type": e.get("type", "")}
            for e in exc.errors()
        ]
        return JSONResponse({"detail": errors}, status_code=422)

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        detail, headers = exc.detail, dict(exc.headers or {})
        if exc.status_code == 400 and exc.__cause__ is not None:
            # FastAPI says only "There was an error parsing the body".
            detail = f"the body is not JSON: {type(exc.__cause__).__name__}: {exc.__cause__}"
        if exc.status_code == 405:
            # Starlette's Allow lists the methods of the first route on the path only.
            allowed: set[str] = set()
            for route in app.routes:
                match, _ = route.matches(request.scope)
                if match != Match.NONE:
                    allowed |= set(getattr(route, "methods", None) or ())
            allowed.discard("HEAD")
            headers["Allow"] = ", ".join(sorted(allowed))
        return JSONResponse({"detail": detail}, status_code=exc.status_code, headers=headers)

    def running_workers() -> RecognitionWorkers | None:
        state: AppState | None = app.state.clp
        return None if state is None else state.workers

    def front(inner: ASGIApp) -> ASGIApp:
        outer: Any = RecognizeFastPath(inner, workers=running_workers)
        outer = BodyRules(outer, kind_of=body_kinds(app))
        outer = BodyLimit(outer, max_bytes=settings.max_body_bytes)
        if settings.cors_origins:  # off by default: only pages of this origin call the API
            outer = CORSMiddleware(
                outer,
                allow_origins=list(settings.cors_origins),
                allow_methods=["GET", "POST", "DELETE"],
                allow_headers=["content-type"],
            )
        if settings.instance:
            outer = InstanceHeader(outer, settings.instance)
        return outer

    app.front = front

    for module in (pages, models, recognition, recordings, sessions):
        app.include_router(module.router)

    @app.get("/api/health", tags=["health"], summary="Liveness and capacity")
    def health() -> dict[str, object]:
        state: AppState | None = app.state.clp
        if state is None:
            return {"status": "starting"}
        return {
            "status": "ok",
            "instance": settings.instance or None,
            "dataset": state.model_set.dataset_name,
            "sessions": len(state.sessions),
            "max_sessions": settings.max_sessions,
            "scene": state.scene is not None,
            "viser_port": None if state.scene is None else state.scene.port,
            "recordings": len(state.catalogue),
        }

    if settings.web_assets_dir.is_dir():
        app.mount("/static", StaticFiles(directory=settings.web_assets_dir), name="static")
    return app
