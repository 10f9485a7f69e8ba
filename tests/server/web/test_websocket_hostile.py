"""The WebSocket against hostile clients: frames and JSON values that must not end the
connection, refusals with their close codes, and a client that never reads."""

from __future__ import annotations

import asyncio
import json
import socket
import time

import httpx
import pytest
from websockets.client import ClientProtocol
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.frames import Frame, Opcode
from websockets.http11 import Response
from websockets.sync.client import connect
from websockets.uri import parse_uri

from server.game.events import Error, GameState, Ready
from server.settings import Settings
from server.web.live import LiveServer
from server.web.routers.sessions import Outbox, parse_message

HUGE = "1" + "0" * 400


def _next_error(ws) -> str:
    event = ws.receive_json()
    while event["type"] != "error":
        event = ws.receive_json()
    return event["message"]


def test_hostile_frames_and_values_get_an_error_event_and_change_nothing(client):
    sid = client.post("/api/sessions", json={"threshold": 3, "events_every": 1000}).json()["id"]
    with client.websocket_connect(f"/api/sessions/{sid}/ws") as ws:
        ws.send_bytes(b'{"type": "threshold", "value": 5}')
        assert "binary frames are not accepted" in _next_error(ws)
        cases = {
            f'{{"t": {HUGE}, "wrist": null}}': "not JSON: number is infinity",
            f'{{"type": "threshold", "value": {HUGE}}}': "not JSON: number is infinity",
            f'{{"t": 0.1, "wrist": [{HUGE}, 0, 0]}}': "not JSON: number is infinity",
            "[" * 100_000 + "]" * 100_000: "not JSON: depth limit exceeded",
            '{"type": ["threshold"], "value": 5}': "unknown message type ['threshold']",
            '{"type": {"a": 1}}': "unknown message type {'a': 1}",
        }
        for message, phrase in cases.items():
            ws.send_text(message)
            assert phrase in _next_error(ws)
        assert client.get(f"/api/sessions/{sid}").json()["threshold"] == 3
        ws.send_text('{"type": "end", "realtime": false}')  # the connection still plays
        event = ws.receive_json()
        while event["type"] != "ready":
            event = ws.receive_json()


@pytest.mark.parametrize(
    "message",
    [
        {"t": 10**400, "wrist": None},
        {"t": 0.1, "wrist": [10**400, 0, 0]},
        {"type": "threshold", "value": 10**400},
        {"type": "start", "objects": {"LO": [10**400, 0, 0], "RO": [0, 0.1, 0]}},
    ],
)
def test_parse_message_refuses_integers_too_large_for_a_float(message):
    with pytest.raises(ValueError, match="must be"):
        parse_message(message)


def test_the_outbox_keeps_the_latest_state_and_overflows_on_other_events():
    def state(t: float) -> GameState:
        return GameState(
            t=t,
            robot_t=t,
            phase="waiting",
            robot_phase="rest",
            signals=[],
            eyelid_open=1.0,
            hands={},
            wrist=None,
        )

    async def scenario() -> None:
        box = Outbox(max_events=3)
        for k in range(100):
            box.put(state(k))
        assert len(box) == 1
        box.put(Ready(robot_t=0.0))
        box.put(state(100.0))
        first, second = await box.get(), await box.get()
        assert isinstance(first, Ready) and isinstance(second, GameState) and second.t == 100.0
        for _ in range(4):
            box.put(Error(message="x"))
        assert box.overflowed and len(box) == 0
        assert await box.get() is None

    asyncio.run(scenario())


@pytest.fixture
def live(model_set):
    settings = Settings(scene=False, port=0, recognize_workers=0, max_pending_events=16)
    with LiveServer(settings, model_set) as server:
        yield server


def test_refusals_are_close_codes_after_the_handshake(live):
    base = f"ws://127.0.0.1:{live.settings.port}/api/sessions"
    with connect(f"{base}/nope/ws") as ws:  # the handshake succeeds: no HTTP 403
        with pytest.raises(ConnectionClosed) as closed:
            ws.recv(timeout=10)
    assert closed.value.rcvd is not None and closed.value.rcvd.code == 4404
    sid = httpx.post(f"{live.url}api/sessions", json={}, timeout=120).json()["id"]
    with connect(f"{base}/{sid}/ws"):
        with connect(f"{base}/{sid}/ws") as second:
            with pytest.raises(ConnectionClosed) as closed:
                second.recv(timeout=10)
    assert closed.value.rcvd is not None and closed.value.rcvd.code == 4409
    assert "already driven" in closed.value.rcvd.reason
    with pytest.raises(InvalidStatus):  # not a WebSocket route at all
        connect(f"ws://127.0.0.1:{live.settings.port}/api/nothing/ws").close()


def _open_without_reading(port: int, path: str) -> tuple[socket.socket, ClientProtocol]:
    """A socket with a 4-KiB receive buffer, past the handshake, and its sans-I/O protocol.

    No thread reads it (the sync client's reader thread would keep reading into its
    queue): from here on, nothing is read until the test says so.
    """
    sock = socket.create_connection(("127.0.0.1", port))
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    sock.settimeout(30)
    protocol = ClientProtocol(parse_uri(f"ws://127.0.0.1:{port}{path}"))
    protocol.send_request(protocol.connect())
    sock.sendall(b"".join(protocol.data_to_send()))
    while not any(isinstance(e, Response) for e in protocol.events_received()):
        protocol.receive_data(sock.recv(4096))
    assert protocol.handshake_exc is None
    return sock, protocol


def test_a_client_that_never_reads_is_disconnected_and_its_session_closed(live):
    sid = httpx.post(f"{live.url}api/sessions", json={}, timeout=120).json()["id"]
    sock, protocol = _open_without_reading(live.settings.port, f"/api/sessions/{sid}/ws")
    bad = json.dumps({"type": "warp", "padding": "x" * 200}).encode()  # each answered by an error
    deadline = time.monotonic() + 60
    with sock:
        try:
            while httpx.get(f"{live.url}api/sessions/{sid}").status_code == 200:
                assert time.monotonic() < deadline, "the server kept a client that never reads"
                for _ in range(50):
                    protocol.send_text(bad)
                sock.sendall(b"".join(protocol.data_to_send()))
        except OSError:  # the server stopped reading us (timeout) or dropped us (reset)
            pass
        assert httpx.get(f"{live.url}api/sessions/{sid}").status_code == 404
        # Now read: what the server had buffered, then the end of the connection. A close
        # frame, when there was room for it, says why; a socket reset is an end too.
        ended = False
        try:
            while data := sock.recv(65536):
                protocol.receive_data(data)
            ended = True
        except ConnectionResetError:
            ended = True
        except TimeoutError:
            pass
    assert ended, "the server kept the connection of a client that never read"
    events = protocol.events_received()
    assert all(isinstance(e, Frame) and e.opcode in (Opcode.TEXT, Opcode.CLOSE) for e in events)
    if protocol.close_rcvd is not None:
        assert protocol.close_rcvd.code == 1008
        assert "not reading" in protocol.close_rcvd.reason
    assert httpx.get(f"{live.url}api/health").json()["sessions"] == 0
