"""Game sessions over REST, and the WebSocket the headless client plays through.

WebSocket ``/api/sessions/{id}/ws`` — messages are JSON objects.

In (client → server):

* ``{"t": 0.01, "wrist": [x, y, z] | null}`` — one marker sample (null: not seen);
* ``{"type": "samples", "t": [...], "wrist": [...]}`` — several at once;
* ``{"type": "start", "name": "test/R_LO_03", "label": "R(LO)" | null,
  "objects": {"LO": [x, y, z], "RO": [x, y, z]}}`` — a new observation (the
  recognizer starts afresh, with these objects if given; the label only scores);
* ``{"type": "end", "realtime": true}`` — the actor is done: the cycle closes and
  the robot finishes its counter action and returns (at 100 Hz, or at once);
* ``{"type": "threshold", "value": 4}`` — change Υ.

Out (server → client): ``onset``, ``decision``, ``blink``, ``counter_action``,
``phase``, ``state`` (signals, robot state; every ``events_every`` samples),
``cycle`` (how the reach went, with the score), ``ready`` (after ``end``),
``error`` and ``closed``. The session is closed when its WebSocket disconnects.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
from typing import Any

import numpy as np
from fastapi import APIRouter, HTTPException, Response, WebSocket, WebSocketDisconnect

from clp.evaluation import Condition
from server.routers.deps import AppState, State, get_ws_state
from server.schemas import ReplayRequest, SessionCreate, SessionList, SessionOut
from server.sessions import Session, SessionsFull

router = APIRouter(prefix="/api", tags=["sessions"])


def _session(state: AppState, session_id: str) -> Session:
    try:
        session = state.sessions.get(session_id)
    except KeyError:
        raise HTTPException(404, f"no session {session_id!r}") from None
    session.touch()
    return session


@router.post(
    "/sessions",
    status_code=201,
    response_model=SessionOut,
    summary="Open a game session driven over the WebSocket",
    responses={503: {"description": "Every session slot is taken"}},
)
def create_session(state: State, body: SessionCreate | None = None) -> dict[str, Any]:
    """Open a game (its own robot and recognizer); play it through ``/api/sessions/{id}/ws``."""
    body = body or SessionCreate.model_validate({})
    objects = None
    if body.objects is not None:
        objects = {k: np.asarray(v, dtype=float) for k, v in body.objects.items()}
    try:
        session = state.sessions.create(
            "api", objects=objects, threshold=body.threshold, events_every=body.events_every
        )
    except SessionsFull as exc:
        raise HTTPException(503, str(exc), headers={"Retry-After": "10"}) from None
    return session.info()


@router.get("/sessions", response_model=SessionList, summary="Open sessions")
def list_sessions(state: State) -> dict[str, Any]:
    """Every open session (browser games and API games) and the capacity."""
    return {
        "max_sessions": state.settings.max_sessions,
        "sessions": [s.info() for s in state.sessions.sessions()],
    }


@router.get("/sessions/{session_id}", response_model=SessionOut, summary="One session")
def get_session(session_id: str, state: State) -> dict[str, Any]:
    """Phase, score, loop statistics and the last decision of a session."""
    return _session(state, session_id).info()


@router.delete("/sessions/{session_id}", status_code=204, summary="Close a session")
def delete_session(session_id: str, state: State) -> Response:
    """Stop the session's loop and free its slot."""
    if not state.sessions.close(session_id, "closed by the client"):
        raise HTTPException(404, f"no session {session_id!r}")
    return Response(status_code=204)


@router.post(
    "/sessions/{session_id}/replay",
    status_code=202,
    response_model=SessionOut,
    summary="Replay a recording in a browser's game",
    responses={409: {"description": "The session is streamed (an API session)"}},
)
def replay(session_id: str, body: ReplayRequest, state: State) -> dict[str, Any]:
    """Start replaying a recording in real time, as the page's Play button does."""
    session = _session(state, session_id)
    if session.kind != "viewer":
        raise HTTPException(409, "an API session is played through its WebSocket")
    try:
        recording = state.catalogue.get(body.recording).read()
    except ValueError as exc:
        raise HTTPException(404, str(exc)) from None
    fraction = body.occluded_fraction if body.occlusion != "none" else 0.0
    session.play(recording, Condition(body.occlusion, fraction, body.speed))
    return session.info()


def _finite(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def parse_sample(t: Any, wrist: Any) -> tuple[float, np.ndarray | None]:
    """Validate one streamed sample; ValueError with a clear message."""
    if not _finite(t):
        raise ValueError(f"t must be a finite number, got {t!r}")
    if wrist is None:
        return float(t), None
    if not isinstance(wrist, list) or len(wrist) != 3 or not all(_finite(c) for c in wrist):
        raise ValueError(f"wrist must be [x, y, z] (finite numbers) or null, got {wrist!r}")
    return float(t), np.asarray(wrist, dtype=float)


def parse_message(msg: Any) -> list[tuple[Any, ...]]:
    """The session inputs one WebSocket message stands for."""
    if not isinstance(msg, dict):
        raise ValueError("each message must be a JSON object")
    kind = msg.get("type", "sample")
    if kind == "sample":
        if "t" not in msg or "wrist" not in msg:
            raise ValueError('a sample needs "t" and "wrist"')
        return [("sample", *parse_sample(msg["t"], msg["wrist"]))]
    if kind == "samples":
        ts, ws = msg.get("t"), msg.get("wrist")
        if not isinstance(ts, list) or not isinstance(ws, list) or len(ts) != len(ws):
            raise ValueError('"samples" needs lists "t" and "wrist" of the same length')
        return [("sample", *parse_sample(t, w)) for t, w in zip(ts, ws, strict=True)]
    if kind == "start":
        name, label = msg.get("name", "stream"), msg.get("label")
        if not isinstance(name, str) or not (label is None or isinstance(label, str)):
            raise ValueError('"start" takes a string "name" and a string or null "label"')
        objects = msg.get("objects")
        if objects is not None:
            if not isinstance(objects, dict) or set(objects) != {"LO", "RO"}:
                raise ValueError('"objects" must map LO and RO to [x, y, z]')
            parsed = {}
            for key, value in objects.items():
                _, pos = parse_sample(0.0, value)
                if pos is None:
                    raise ValueError(f"object {key} needs a position [x, y, z]")
                parsed[key] = pos
            objects = parsed
        return [("start", name, label, objects)]
    if kind == "end":
        return [("end", bool(msg.get("realtime", True)))]
    if kind == "threshold":
        threshold: Any = msg.get("value")
        if not _finite(threshold) or threshold < 1:
            raise ValueError(f"threshold must be a number >= 1, got {threshold!r}")
        return [("threshold", float(threshold))]
    raise ValueError(f"unknown message type {kind!r}")


@router.websocket("/sessions/{session_id}/ws")
async def session_socket(websocket: WebSocket, session_id: str) -> None:
    """Stream marker samples in, receive the game's events out (see the module's docstring)."""
    state = get_ws_state(websocket)
    try:
        session = state.sessions.get(session_id)
    except KeyError:
        await websocket.close(code=4404, reason=f"no session {session_id!r}")
        return
    if session.kind != "api":
        await websocket.close(code=4409, reason="a browser's session is played in the browser")
        return
    await websocket.accept()
    loop = asyncio.get_running_loop()
    outbox: asyncio.Queue[dict[str, Any]] = asyncio.Queue()

    def deliver(event: dict[str, Any]) -> None:
        loop.call_soon_threadsafe(outbox.put_nowait, event)

    unsubscribe = session.subscribe(deliver)

    async def send() -> None:
        while True:
            event = await outbox.get()
            await websocket.send_text(json.dumps(event, separators=(",", ":")))
            if event.get("type") == "closed":
                await websocket.close(code=1000, reason=str(event.get("reason", ""))[:120])
                return

    async def receive() -> None:
        while True:
            text = await websocket.receive_text()
            try:
                items = parse_message(json.loads(text))
            except (ValueError, json.JSONDecodeError) as exc:
                outbox.put_nowait({"type": "error", "message": str(exc)})
                continue
            for item in items:
                while not session.put_nowait(item):
                    if session.closed:
                        return
                    await asyncio.sleep(0.002)

    tasks = [asyncio.create_task(send()), asyncio.create_task(receive())]
    try:
        done, _ = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
        for task in done:
            exc = task.exception()
            if exc is not None and not isinstance(exc, WebSocketDisconnect):
                raise exc
    finally:
        unsubscribe()
        for task in tasks:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        # The headless client's game ends with its connection, as a browser's does.
        await asyncio.to_thread(state.sessions.close, session_id, "client disconnected")
