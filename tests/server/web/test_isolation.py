"""Sessions are private and the server exposes only what it must.

A session's id is its only key: unguessable, never listed, never logged in
full. One connection drives an API session; a browser's session is driven
only from its own page. The server binds loopback, has CORS off, serves no
route beyond the documented ones, and every limit is a documented setting.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
from starlette.websockets import WebSocketDisconnect

from server.settings import REPO, Settings


def test_session_ids_are_unguessable_and_never_listed(client, caplog):
    caplog.set_level(logging.INFO, logger="server.game.manager")
    ids = [client.post("/api/sessions", json={}).json()["id"] for _ in range(3)]
    assert len(set(ids)) == 3
    for sid in ids:
        # 16 random bytes, URL-safe base64: 128 bits.
        assert re.fullmatch(r"[A-Za-z0-9_-]{22}", sid), sid
    listing = client.get("/api/sessions").text
    health = client.get("/api/health").text
    logged = "\n".join(r.getMessage() for r in caplog.records)
    for sid in ids:
        assert sid not in listing and sid not in health and sid not in logged
        assert sid[:6] in logged  # a prefix names it in the log
    # A neighbouring id (one character changed) opens nothing.
    probe = ids[0][:-1] + ("A" if ids[0][-1] != "A" else "B")
    assert client.get(f"/api/sessions/{probe}").status_code == 404


def test_one_connection_drives_a_session(client):
    sid = client.post("/api/sessions", json={}).json()["id"]
    with client.websocket_connect(f"/api/sessions/{sid}/ws") as ws:
        with pytest.raises(WebSocketDisconnect) as refused:
            with client.websocket_connect(f"/api/sessions/{sid}/ws") as intruder:
                intruder.receive_json()
        assert refused.value.code == 4409 and "already driven" in refused.value.reason
        ws.send_json({"type": "threshold", "value": 3})
        ws.send_json({"type": "warp"})
        assert ws.receive_json()["type"] == "error"  # the first connection still plays
    assert client.get(f"/api/sessions/{sid}").status_code == 404  # closed with it


def test_a_browser_session_cannot_be_driven_over_the_websocket(client):
    viewer = client.app.state.clp.sessions.create("viewer")
    with pytest.raises(WebSocketDisconnect) as refused:
        with client.websocket_connect(f"/api/sessions/{viewer.id}/ws") as ws:
            ws.receive_json()
    assert refused.value.code == 4409


def test_other_sessions_are_untouched_by_one_clients_requests(client, recognized_right):
    mine = client.post("/api/sessions", json={"threshold": 3}).json()["id"]
    theirs = client.post("/api/sessions", json={"threshold": 5}).json()["id"]
    with client.websocket_connect(f"/api/sessions/{mine}/ws") as ws:
        ws.send_json({"type": "threshold", "value": 2})
        ws.send_json({"type": "start", "name": "x"})
        for t in (0.0, 0.01, 0.02):
            ws.send_json({"t": t, "wrist": [0.4, 0.0, 0.1]})
        ws.send_json({"type": "end", "realtime": False})
        while ws.receive_json()["type"] != "ready":
            pass
    other = client.get(f"/api/sessions/{theirs}").json()
    assert other["threshold"] == 5 and other["ticks"] == 0 and other["phase"] == "waiting"


def test_the_session_limit_holds_with_a_clear_message(make_client):
    c = make_client(max_sessions=2)
    assert all(c.post("/api/sessions", json={}).status_code == 201 for _ in range(2))
    r = c.post("/api/sessions", json={})
    assert r.status_code == 429 and r.headers["retry-after"] == "10"
    assert "the server is full: 2 of 2 games are in progress" in r.json()["detail"]
    assert len(c.app.state.clp.sessions) == 2


def test_defaults_bind_loopback_with_cors_off():
    s = Settings()
    assert s.host == "127.0.0.1" and s.viser_host == "127.0.0.1" and s.cors_origins == ()
    options = s.uvicorn_options()
    assert options["host"] == "127.0.0.1" and options["server_header"] is False


def test_cors_is_off_unless_origins_are_set(make_client):
    origin = {"Origin": "http://example.test", "Access-Control-Request-Method": "POST"}
    off = make_client()
    r = off.options("/api/recognize", headers=origin)
    assert "access-control-allow-origin" not in r.headers
    assert "access-control-allow-origin" not in off.get("/api/health", headers=origin).headers
    on = make_client(cors_origins=("http://example.test",))
    r = on.get("/api/health", headers=origin)
    assert r.headers["access-control-allow-origin"] == "http://example.test"


def _paths(routes) -> list[str]:
    out = []
    for r in routes:
        if hasattr(r, "path"):
            out.append(r.path)
        else:  # an included router (FastAPI >= 0.120 keeps them as such)
            out += _paths(r.original_router.routes)
    return out


def test_only_the_documented_routes_exist(client):
    documented = set(client.get("/openapi.json").json()["paths"])
    pages = {"/", "/viser", "/viser/", "/static", "/docs", "/docs/oauth2-redirect", "/redoc"}
    pages |= {"/openapi.json", "/api/sessions/{session_id}/ws"}
    served = set(_paths(client.app.routes))
    assert served - documented - pages == set(), "an undocumented route"
    assert client.app.debug is False
    for probe in ("/debug", "/api/debug", "/admin", "/api/models/reload", "/metrics"):
        assert client.get(probe).status_code == 404


def test_every_setting_is_documented():
    text = (REPO / "docs" / "server.md").read_text(encoding="utf-8")
    missing = [f.name for f in dataclasses.fields(Settings) if f"`{f.name}`" not in text]
    assert missing == [], f"settings not in docs/server.md: {missing}"


def _listening(pid: int) -> set[tuple[str, int]]:
    """(address, port) of the TCP sockets process ``pid`` listens on (IPv4 and IPv6)."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    out = set()
    for table, width in (("tcp", 8), ("tcp6", 32)):
        for line in Path(f"/proc/net/{table}").read_text().splitlines()[1:]:
            parts = line.split()
            local, state, inode = parts[1], parts[3], parts[9]
            if state != "0A" or inode not in inodes:  # 0A: LISTEN
                continue
            address, port = local.split(":")
            assert len(address) == width
            if width == 8:
                ip = ".".join(str(int(address[i : i + 2], 16)) for i in (6, 4, 2, 0))
            else:
                ip = "v6:" + address
            out.add((ip, int(port, 16)))
    return out


def test_clp_serve_listens_on_loopback_only(model_set, tmp_path):
    from clp.model_io import save_model_set
    from server.web.live import free_port

    folder = save_model_set(model_set, tmp_path / "models")
    port = free_port("127.0.0.1")
    env = {**os.environ, "CLP_MODELS": str(folder), "CLP_UPLOADS_DIR": str(tmp_path / "up")}
    server = subprocess.Popen(
        [sys.executable, "-m", "server.cli", "serve", "--port", str(port), "--viser-port", "0"],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        cwd=tmp_path,
    )
    try:
        deadline = time.monotonic() + 120
        while True:
            try:
                if httpx.get(f"http://127.0.0.1:{port}/api/health").json()["status"] == "ok":
                    break
            except httpx.HTTPError:
                pass
            assert server.poll() is None and time.monotonic() < deadline, "clp serve did not start"
            time.sleep(0.3)
        sockets = _listening(server.pid)
        assert {p for _, p in sockets} >= {port}  # the app, and viser's own port
        assert len(sockets) >= 2
        assert {ip for ip, _ in sockets} == {"127.0.0.1"}, sockets
    finally:
        server.terminate()
        server.wait(30)
