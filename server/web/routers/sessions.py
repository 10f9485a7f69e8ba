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

They are parsed once, by :func:`parse_message`, into the models of
``server.game.messages``.

Out (server → client): the events of ``server.game.events`` — ``onset``,
``decision``, ``blink``, ``counter_action``, ``phase``, ``state`` (signals,
robot state; every ``events_every`` samples), ``cycle`` (how the reach went,
with the score), ``ready`` (after ``end``), ``error`` and ``closed``. The
session is closed when its WebSocket disconnects.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import json
import logging
import math
from typing import Annotated, Any

import numpy as np
import orjson
from fastapi import APIRouter, HTTPException, Query, Response, WebSocket, WebSocketDisconnect

from clp.evaluation import Condition
from clp.recognition import hypothesis_labels
from server.game.events import Closed, Error, GameEvent, GameState
from server.game.messages import End, Sample, SessionInput, Start, Threshold
from server.game.sessions import GameSession, SessionClosed, SessionsFull, log_tag
from server.web.routers.deps import AppState, State, get_ws_state, invalid
from server.web.schemas import (
    MAX_COORDINATE,
    MAX_TIME,
    Limits,
    ReplayRequest,
    SessionCreate,
    SessionList,
    SessionOut,
    error_responses,
)

logger = logging.getLogger(__name__)
router = APIRouter(prefix="/api", tags=["sessions"])


def _session(state: AppState, session_id: str) -> GameSession:
    try:
        session = state.sessions.get(session_id)
    except KeyError:
        raise HTTPException(404, f"no session {session_id!r}") from None
    session.touch()
    return session


def _info(session: GameSession, loop_since: int | None = None) -> SessionOut:
    """The session's summary; 404 once it is closed, 503 if its game does not answer."""
    try:
        return SessionOut.model_validate(session.info(loop_since))
    except SessionClosed as exc:
        raise HTTPException(404, str(exc)) from None
    except TimeoutError as exc:
        raise HTTPException(503, str(exc)) from None


@router.post(
    "/sessions",
    status_code=201,
    response_model=SessionOut,
    summary="Open a game session driven over the WebSocket",
    responses=error_responses(400, 413, 415, 422, 429, 503),
)
def create_session(state: State, body: SessionCreate | None = None) -> SessionOut:
    """Open a game (its own robot and recognizer); play it through ``/api/sessions/{id}/ws``."""
    body = body or SessionCreate.model_validate({})
    objects = None
    if body.objects is not None:
        objects = {k: np.asarray(v, dtype=float) for k, v in body.objects.items()}
        reach = state.settings.object_range_m
        for name, position in objects.items():
            home = np.asarray(state.settings.objects[name], dtype=float)
            if np.abs(position - home).max() > reach:
                raise invalid(
                    ("body", "objects", name),
                    f"{name} at {position.tolist()} is more than {reach:g} m from its place "
                    f"on the table {home.tolist()} in some coordinate: out of the robot's reach",
                )
    try:
        session = state.sessions.create(
            "api", objects=objects, threshold=body.threshold, events_every=body.events_every
        )
    except SessionsFull as exc:
        # 429, not 503: the server is well, this client must wait for a free slot.
        raise HTTPException(429, str(exc), headers={"Retry-After": "10"}) from None
    return _info(session)


@router.get(
    "/sessions",
    response_model=SessionList,
    summary="How many sessions are open",
    responses=error_responses(503),
)
def list_sessions(state: State) -> SessionList:
    """The number of open sessions (browser and API games) and the capacity; no ids."""
    kinds = [s.kind for s in state.sessions.sessions()]
    return SessionList(
        max_sessions=state.settings.max_sessions,
        open=len(state.sessions),
        viewer=kinds.count("viewer"),
        api=kinds.count("api"),
    )


@router.get(
    "/sessions/{session_id}",
    response_model=SessionOut,
    summary="One session",
    responses=error_responses(404, 503),
)
def get_session(
    session_id: str,
    state: State,
    loop_since: Annotated[
        int | None,
        Query(
            ge=0,
            description="Tick-time percentiles and maximum over the ticks after this one "
            "only (of the last 30 000 to 60 000 kept); default: over all kept.",
        ),
    ] = None,
) -> SessionOut:
    """Phase, score, loop statistics and the last decision of a session."""
    return _info(_session(state, session_id), loop_since)


@router.delete(
    "/sessions/{session_id}",
    status_code=204,
    summary="Close a session",
    responses=error_responses(404, 503),
)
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
    responses=error_responses(400, 404, 409, 413, 415, 422, 503),
)
def replay(session_id: str, body: ReplayRequest, state: State) -> SessionOut:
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
    return _info(session)


def _finite(value: Any) -> bool:
    if isinstance(value, bool):
        return False
    if isinstance(value, int):  # compared as an int: float() of a 400-digit one overflows
        return abs(value) <= 1e300
    return isinstance(value, float) and math.isfinite(value)


def _position(value: Any, what: str) -> tuple[float, float, float]:
    if (
        not isinstance(value, list)
        or len(value) != 3
        or not all(_finite(c) and abs(c) <= MAX_COORDINATE for c in value)
    ):
        raise ValueError(
            f"{what} must be [x, y, z]: finite numbers within ±{MAX_COORDINATE:g} m, got {value!r}"
        )
    x, y, z = value
    return float(x), float(y), float(z)


def parse_sample(t: Any, wrist: Any) -> Sample:
    """Validate one streamed sample; ValueError with a clear message."""
    if not _finite(t) or abs(t) > MAX_TIME:
        raise ValueError(f"t must be a finite number within ±{MAX_TIME:g} s, got {t!r}")
    return Sample(t=float(t), wrist=None if wrist is None else _position(wrist, "wrist"))


_KEYS = {
    "sample": {"type", "t", "wrist"},
    "samples": {"type", "t", "wrist"},
    "start": {"type", "name", "label", "objects"},
    "end": {"type", "realtime"},
    "threshold": {"type", "value"},
}


def parse_message(msg: Any, limits: Limits | None = None) -> list[SessionInput]:
    """The session inputs one WebSocket message stands for; ValueError naming the problem.

    ``limits`` (the app's) also bounds a ``samples`` message and checks a
    ``start`` label against the models' actions and objects.
    """
    if not isinstance(msg, dict):
        raise ValueError("each message must be a JSON object")
    kind = msg.get("type", "sample")
    if not isinstance(kind, str) or kind not in _KEYS:
        raise ValueError(f"unknown message type {kind!r}; known: {sorted(_KEYS)}")
    extra = sorted(set(msg) - _KEYS[kind])
    if extra:
        raise ValueError(f"unknown fields {extra} in a {kind!r} message")
    if kind == "sample":
        if "t" not in msg or "wrist" not in msg:
            raise ValueError('a sample needs "t" and "wrist"')
        return [parse_sample(msg["t"], msg["wrist"])]
    if kind == "samples":
        ts, ws = msg.get("t"), msg.get("wrist")
        if not isinstance(ts, list) or not isinstance(ws, list) or len(ts) != len(ws):
            raise ValueError('"samples" needs lists "t" and "wrist" of the same length')
        if limits is not None and len(ts) > limits.max_samples:
            raise ValueError(f'"samples" holds {len(ts)} samples; at most {limits.max_samples}')
        return [parse_sample(t, w) for t, w in zip(ts, ws, strict=True)]
    if kind == "start":
        name, label = msg.get("name", "stream"), msg.get("label")
        if not isinstance(name, str) or len(name) > 200:
            raise ValueError('"name" must be a string of at most 200 characters')
        if not (label is None or isinstance(label, str)):
            raise ValueError('"label" must be a string such as "R(LO)", or null')
        if label is not None and limits is not None:
            known = hypothesis_labels(limits.actions, limits.objects)
            if label not in known:
                raise ValueError(f"unknown label {label!r}; known: {known}")
        given = msg.get("objects")
        if given is None:
            return [Start(name=name, label=label)]
        if not isinstance(given, dict) or set(given) != {"LO", "RO"}:
            raise ValueError('"objects" must map LO and RO to [x, y, z]')
        lo, ro = _position(given["LO"], "object LO"), _position(given["RO"], "object RO")
        if not lo[1] < ro[1]:
            raise ValueError("LO must be on the actor's left of RO (smaller y)")
        return [Start(name=name, label=label, objects={"LO": lo, "RO": ro})]
    if kind == "end":
        realtime = msg.get("realtime", True)
        if not isinstance(realtime, bool):
            raise ValueError(f'"realtime" must be true or false, got {realtime!r}')
        return [End(realtime=realtime)]
    threshold: Any = msg.get("value")
    if not _finite(threshold) or not 1 <= threshold <= 1e6:
        raise ValueError(f"threshold must be a number in [1, 1e6], got {threshold!r}")
    return [Threshold(value=float(threshold))]


class StreamCheck:
    """The time stamps of one streamed observation: increasing, within the limits.

    An observation begins with the connection, a ``start`` or an ``end``.
    """

    def __init__(self, limits: Limits) -> None:
        self.limits = limits
        self.first: float | None = None
        self.last: float | None = None
        self.count = 0

    def restart(self) -> None:
        """A new observation begins."""
        self.first = self.last = None
        self.count = 0

    def check(self, t: float) -> None:
        """Accept the sample at ``t`` or raise ValueError (the sample is then dropped)."""
        if self.last is not None and not t > self.last:
            raise ValueError(f"t must increase: got {t} after {self.last}; sample dropped")
        if self.count >= self.limits.max_samples:
            raise ValueError(
                f"the observation has {self.count} samples, the most allowed; send "
                '{"type": "start"} to begin a new one'
            )
        if self.first is not None and t - self.first > self.limits.max_duration_s:
            raise ValueError(
                f"the observation would span {t - self.first:g} s, more than "
                f'{self.limits.max_duration_s:g} s; send {{"type": "start"}} to begin a new one'
            )
        if self.first is None:
            self.first = t
        self.last = t
        self.count += 1


@router.websocket("/sessions/{session_id}/ws")
async def session_socket(websocket: WebSocket, session_id: str) -> None:
    """Stream marker samples in, receive the game's events out (see the module's docstring)."""
    state = get_ws_state(websocket)
    refusal = None
    try:
        session = state.sessions.get(session_id)
    except KeyError:
        refusal = (4404, "no such session")  # the id is not echoed: it may be half a secret
    else:
        if session.kind != "api":
            refusal = (4409, "a browser's session is played in the browser")
        elif session_id in state.sockets:
            refusal = (4409, "the session is already driven by a connection")
    if refusal is not None:
        # Accepted first: a close before the handshake is an HTTP 403 without the code.
        await websocket.accept()
        await websocket.close(code=refusal[0], reason=refusal[1])
        return
    state.sockets.add(session_id)
    try:
        await _drive(websocket, state, session_id, session)
    finally:
        state.sockets.discard(session_id)


class Outbox:
    """One connection's events waiting to be sent, bounded.

    A ``state`` event replaces the one still waiting (the latest snapshot wins);
    other events queue. More than ``max_events`` waiting means the client does not
    read: the outbox overflows, takes nothing more, and the connection is closed.
    """

    def __init__(self, max_events: int) -> None:
        self.max_events = max_events
        self.overflowed = False
        self._events: collections.deque[GameEvent] = collections.deque()
        self._ready = asyncio.Event()

    def __len__(self) -> int:
        return len(self._events)

    def put(self, event: GameEvent) -> None:
        """Queue an event (on the event loop's thread)."""
        if self.overflowed:
            return
        if isinstance(event, GameState):
            for waiting in self._events:
                if isinstance(waiting, GameState):
                    self._events.remove(waiting)
                    break
        self._events.append(event)
        if len(self._events) > self.max_events:
            self.overflowed = True
            self._events.clear()
        self._ready.set()

    async def get(self) -> GameEvent | None:
        """The next event; None once the outbox has overflowed."""
        while not self._events and not self.overflowed:
            self._ready.clear()
            await self._ready.wait()
        return None if self.overflowed else self._events.popleft()


async def _drive(
    websocket: WebSocket, state: AppState, session_id: str, session: GameSession
) -> None:
    """Relay one connection's messages to its session and the session's events back."""
    await websocket.accept()
    loop = asyncio.get_running_loop()
    outbox = Outbox(state.settings.max_pending_events)

    def deliver(event: GameEvent) -> None:
        loop.call_soon_threadsafe(outbox.put, event)

    unsubscribe = session.subscribe(deliver)

    async def send() -> None:
        while True:
            event = await outbox.get()
            if event is None:
                reason = (
                    f"the client is not reading: more than {outbox.max_events} events were waiting"
                )
                logger.warning("session %s: closed, %s", log_tag(session_id), reason)
                with contextlib.suppress(Exception):
                    # The close frame waits for room the client may never make.
                    await asyncio.wait_for(websocket.close(code=1008, reason=reason), 1.0)
                return
            await websocket.send_text(json.dumps(event.to_wire(), separators=(",", ":")))
            if isinstance(event, Closed):
                await websocket.close(code=1000, reason=event.reason[:120])
                return

    stream = StreamCheck(state.limits)

    async def receive() -> None:
        while True:
            message = await websocket.receive()
            if message["type"] == "websocket.disconnect":
                return
            text = message.get("text")
            if text is None:
                outbox.put(Error(message="binary frames are not accepted: send JSON as text"))
                continue
            try:
                items = parse_message(orjson.loads(text), state.limits)
            except orjson.JSONDecodeError as exc:  # also NaN, Infinity, depth over 1024
                outbox.put(Error(message=f"the message is not JSON: {exc}"))
                continue
            except ValueError as exc:
                outbox.put(Error(message=str(exc)))
                continue
            except Exception as exc:  # a message must never end the connection
                logger.warning("session %s: unreadable message: %r", log_tag(session_id), exc)
                outbox.put(Error(message=f"the message could not be read ({type(exc).__name__})"))
                continue
            accepted = []
            for item in items:
                if isinstance(item, Sample):
                    try:
                        stream.check(item.t)
                    except ValueError as exc:
                        outbox.put(Error(message=str(exc)))
                        continue
                elif isinstance(item, Start | End):
                    stream.restart()
                accepted.append(item)
            for item in accepted:
                while not session.put_nowait(item):
                    if session.closed or outbox.overflowed:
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
