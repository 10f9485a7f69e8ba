"""Slow clients: headers, bodies and idle keep-alive connections are bounded in time
(``server.web.protocol``), and the server answers others meanwhile."""

from __future__ import annotations

import socket
import time

import httpx
import pytest

from server.settings import Settings
from server.web.live import LiveServer

HEADER_S, BODY_S, KEEP_ALIVE_S = 1.0, 1.5, 1.0
#: Generous: the deadline plus the time a loaded machine may take to act on it.
MARGIN_S = 3.0


@pytest.fixture(scope="module")
def live(small_model_set):
    settings = Settings(
        scene=False,
        port=0,
        recognize_workers=0,
        header_timeout_s=HEADER_S,
        body_timeout_s=BODY_S,
        keep_alive_s=KEEP_ALIVE_S,
        max_connections=40,
    )
    with LiveServer(settings, small_model_set) as server:
        yield server


def _open(live: LiveServer) -> socket.socket:
    sock = socket.create_connection(("127.0.0.1", live.settings.port), timeout=10)
    sock.setblocking(False)
    return sock


def _closed(sock: socket.socket) -> bytes | None:
    """What the server sent if it has closed the connection, else None."""
    got = b""
    try:
        while chunk := sock.recv(4096):
            got += chunk
    except BlockingIOError:
        return None
    except ConnectionResetError:
        pass
    return got or b"(closed)"


def test_header_tricklers_are_closed_within_the_timeout_and_health_stays_up(live):
    socks = [_open(live) for _ in range(30)]
    for sock in socks:
        sock.sendall(b"GET /api/health HTTP/1.1\r\n")
    t0 = time.monotonic()
    closed: dict[int, tuple[float, bytes]] = {}
    health = []
    with httpx.Client(base_url=live.url, timeout=10) as http:
        line = 0
        while len(closed) < len(socks) and time.monotonic() - t0 < HEADER_S + MARGIN_S:
            line += 1
            for k, sock in enumerate(socks):
                if k in closed:
                    continue
                got = _closed(sock)
                if got is not None:
                    closed[k] = (time.monotonic() - t0, got)
                    continue
                try:
                    sock.sendall(b"X-Trickle-%d: 1\r\n" % line)
                except OSError:
                    pass
            health.append(http.get("/api/health").status_code)
            time.sleep(0.2)
    for sock in socks:
        sock.close()
    assert len(closed) == 30, f"{30 - len(closed)} trickling connections still open"
    assert all(HEADER_S - 0.1 <= t <= HEADER_S + MARGIN_S for t, _ in closed.values())
    assert all(got.startswith(b"HTTP/1.1 408") for _, got in closed.values())
    assert b"headers took longer than 1 s" in closed[0][1]
    assert health and set(health) == {200}


def test_a_silent_connection_and_a_trickled_body_are_closed(live):
    silent = _open(live)
    body = _open(live)
    body.sendall(
        b"POST /api/sessions HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
        b"Content-Length: 100\r\n\r\n{"
    )
    t0 = time.monotonic()
    ends: dict[str, float] = {}
    while len(ends) < 2 and time.monotonic() - t0 < BODY_S + MARGIN_S:
        for name, sock in (("silent", silent), ("body", body)):
            if name not in ends and _closed(sock) is not None:
                ends[name] = time.monotonic() - t0
        if "body" not in ends:
            try:
                body.sendall(b" ")
            except OSError:
                pass
        time.sleep(0.2)
    silent.close()
    body.close()
    assert HEADER_S - 0.1 <= ends["silent"] <= HEADER_S + MARGIN_S
    assert BODY_S - 0.1 <= ends["body"] <= BODY_S + MARGIN_S
    assert httpx.get(live.url + "api/health").json()["sessions"] == 0  # nothing opened


def test_keep_alive_serves_requests_then_an_idle_connection_is_closed(live):
    sock = socket.create_connection(("127.0.0.1", live.settings.port), timeout=10)
    for _ in range(3):
        sock.sendall(b"GET /api/health HTTP/1.1\r\nHost: x\r\n\r\n")
        assert sock.recv(4096).startswith(b"HTTP/1.1 200")
    t0 = time.monotonic()
    assert sock.recv(4096) == b""  # closed by the server, not by the recv timeout
    assert time.monotonic() - t0 <= KEEP_ALIVE_S + MARGIN_S
    sock.close()
