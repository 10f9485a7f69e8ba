"""The landing page, its static files, and viser's client proxied at ``/viser``.

Viser serves its single-file client and its WebSocket on its own port. The
client connects to the WebSocket at its page's URL (http → ws), so serving
the page at ``/viser/`` and relaying ``/viser`` to viser's port keeps the
whole game on the app's origin.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import gzip
from pathlib import Path

import viser
import websockets
from fastapi import APIRouter, Request, WebSocket, WebSocketDisconnect
from fastapi.responses import FileResponse, RedirectResponse, Response

from server.web.routers.deps import app_state, get_ws_state

router = APIRouter(tags=["pages"])

VISER_INDEX = Path(viser.__file__).resolve().parent / "client" / "build" / "index.html"


@functools.cache
def _viser_page() -> tuple[bytes, bytes]:
    raw = VISER_INDEX.read_bytes()
    return raw, gzip.compress(raw, compresslevel=6)


@router.get("/", include_in_schema=False)
def index(request: Request) -> FileResponse:
    """The landing page."""
    return FileResponse(app_state(request).settings.web_assets_dir / "index.html")


@router.get("/viser", include_in_schema=False)
def viser_redirect() -> RedirectResponse:
    """The viewer lives at ``/viser/``."""
    return RedirectResponse("/viser/")


@router.get("/viser/", include_in_schema=False)
def viser_page(request: Request) -> Response:
    """Viser's client page; it connects back to ``ws://<this host>/viser``."""
    if app_state(request).scene is None:
        return Response("the 3-D scene is disabled on this server", status_code=404)
    raw, packed = _viser_page()
    headers = {"Cache-Control": "no-cache"}
    if "gzip" in request.headers.get("accept-encoding", ""):
        headers["Content-Encoding"] = "gzip"
        return Response(packed, media_type="text/html; charset=utf-8", headers=headers)
    return Response(raw, media_type="text/html; charset=utf-8", headers=headers)


@router.websocket("/viser")
async def viser_socket(websocket: WebSocket) -> None:
    """Relay a viser client's WebSocket to the viser server, frame by frame."""
    state = get_ws_state(websocket)
    if state.scene is None or state.scene.server is None:
        await websocket.close(code=1011, reason="the 3-D scene is disabled")
        return
    upstream_url = f"ws://{state.settings.viser_host}:{state.scene.port}"
    protocols = websocket.scope.get("subprotocols") or []
    try:
        upstream = await websockets.connect(
            upstream_url,
            subprotocols=protocols,
            max_size=None,
            compression=None,
            open_timeout=5,
        )
    except (OSError, websockets.InvalidHandshake, TimeoutError):
        await websocket.close(code=1011, reason="the 3-D scene is not reachable")
        return
    await websocket.accept(subprotocol=upstream.subprotocol)

    async def down() -> None:
        async for message in upstream:
            if isinstance(message, bytes):
                await websocket.send_bytes(message)
            else:
                await websocket.send_text(message)

    async def up() -> None:
        while True:
            message = await websocket.receive()
            if message["type"] == "websocket.disconnect":
                return
            if message.get("bytes") is not None:
                await upstream.send(message["bytes"])
            elif message.get("text") is not None:
                await upstream.send(message["text"])

    tasks = [asyncio.create_task(down()), asyncio.create_task(up())]
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for task in tasks:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception, WebSocketDisconnect):
                await task
        await upstream.close()
        with contextlib.suppress(Exception):
            await websocket.close()
