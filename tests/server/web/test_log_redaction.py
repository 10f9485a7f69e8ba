"""No session id in the logs of a served game, uvicorn's access and WebSocket lines included."""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
import time

import httpx
from websockets.sync.client import connect

from server.web.live import free_port
from server.web.log_redaction import RedactSessionIds, redact


def test_redact_keeps_a_prefix_of_every_session_id_in_a_path():
    sid = "LYaPht1d-gA-aLJMMHoGKg"
    line = f'"GET /api/sessions/{sid} HTTP/1.1" 200; "WebSocket /api/sessions/{sid}/ws"'
    assert (
        redact(line)
        == '"GET /api/sessions/LYaPht… HTTP/1.1" 200; "WebSocket /api/sessions/LYaPht…/ws"'
    )
    assert redact("GET /api/sessions HTTP/1.1") == "GET /api/sessions HTTP/1.1"
    record = logging.LogRecord(
        "uvicorn.access", 20, "", 0, '%s - "%s %s"', ("c", "GET", f"/api/sessions/{sid}"), None
    )
    assert RedactSessionIds().filter(record) and sid not in record.getMessage()


def test_the_log_of_a_served_game_holds_no_session_id(model_set, tmp_path):
    from clp.model_io import save_model_set

    folder = save_model_set(model_set, tmp_path / "models")
    port = free_port("127.0.0.1")
    env = {**os.environ, "CLP_MODELS": str(folder), "CLP_UPLOADS_DIR": str(tmp_path / "up")}
    log = tmp_path / "serve.log"
    with log.open("wb") as out:
        server = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "server.cli",
                "serve",
                "--port",
                str(port),
                "--viser-port",
                "0",
                "--no-scene",
                "--log-level",
                "info",
            ],
            env=env,
            stdout=out,
            stderr=subprocess.STDOUT,
            cwd=tmp_path,
        )
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 120
        while True:
            try:
                if httpx.get(f"{base}/api/health").json()["status"] == "ok":
                    break
            except httpx.HTTPError:
                pass
            assert server.poll() is None and time.monotonic() < deadline, "clp serve did not start"
            time.sleep(0.3)
        sid = httpx.post(f"{base}/api/sessions", json={}, timeout=120).json()["id"]
        assert httpx.get(f"{base}/api/sessions/{sid}").status_code == 200
        with connect(f"ws://127.0.0.1:{port}/api/sessions/{sid}/ws") as ws:
            ws.send(json.dumps({"t": 0.0, "wrist": [0.4, 0.15, 0.2]}))
            ws.send(json.dumps({"type": "end", "realtime": False}))
            while json.loads(ws.recv(timeout=30))["type"] != "ready":
                pass
        other = httpx.post(f"{base}/api/sessions", json={}, timeout=120).json()["id"]
        assert httpx.delete(f"{base}/api/sessions/{other}").status_code == 204
        assert httpx.get(f"{base}/api/sessions/{other}").status_code == 404
    finally:
        server.terminate()
        server.wait(30)
    text = log.read_text(errors="replace")
    assert f"/api/sessions/{sid[:6]}…" in text  # the access log was on, and named it
    assert "WebSocket /api/sessions/" in text
    for session_id in (sid, other):
        assert session_id not in text
        assert session_id[:7] not in text
