"""Sessions: REST life cycle, capacity, clean-up, the WebSocket game, the clocked loop."""

from __future__ import annotations

import time

import numpy as np
import pytest
from starlette.websockets import WebSocketDisconnect

from clp.recognition import recognize
from server.game.sessions import SessionsFull
from tests.server.conftest import objects_of


def _stream(ws, rec, realtime=False, label=True):
    ws.send_json(
        {
            "type": "start",
            "name": rec.name,
            "label": rec.label if label else None,
            "objects": {k: v.tolist() for k, v in objects_of(rec).items()},
        }
    )
    for t, w in zip(rec.t.tolist(), rec.wrist, strict=True):
        ws.send_json({"t": t, "wrist": None if np.isnan(w).any() else w.tolist()})
    ws.send_json({"type": "end", "realtime": realtime})
    events = []
    while True:
        event = ws.receive_json()
        events.append(event)
        if event["type"] == "ready":
            return events


def test_session_life_cycle(client):
    r = client.post("/api/sessions", json={"threshold": 3, "events_every": 5})
    assert r.status_code == 201, r.text
    s = r.json()
    assert s["kind"] == "api" and s["phase"] == "waiting" and s["robot_phase"] == "rest"
    assert s["threshold"] == 3 and s["objects"]["LO"] == [0.0, -0.15, 0.0]
    assert s["score"] == {
        "right": 0,
        "wrong": 0,
        "late": 0,
        "undecided": 0,
        "mean_decision_percent": None,
    }
    assert client.get(f"/api/sessions/{s['id']}").json()["id"] == s["id"]
    listed = client.get("/api/sessions").json()
    assert listed == {"max_sessions": 3, "open": 1, "viewer": 0, "api": 1}  # no ids
    assert client.delete(f"/api/sessions/{s['id']}").status_code == 204
    assert client.get(f"/api/sessions/{s['id']}").status_code == 404
    assert client.delete(f"/api/sessions/{s['id']}").status_code == 404
    assert client.get("/api/health").json()["sessions"] == 0


@pytest.mark.parametrize(
    ("body", "message"),
    [
        ({"threshold": 0.5}, "greater than or equal to 1"),
        ({"objects": {"LO": [0, 0, 0]}}, "LO and RO"),
        ({"objects": {"LO": [0, 0.2, 0], "RO": [0, -0.2, 0]}}, "actor's left"),
        ({"events_every": 0}, "greater than or equal to 1"),
        ({"speed": 2}, "Extra inputs"),
    ],
)
def test_session_rejects_bad_input(client, body, message):
    r = client.post("/api/sessions", json=body)
    assert r.status_code == 422 and message in str(r.json()["detail"])


def test_sessions_are_bounded(client):
    ids = [client.post("/api/sessions", json={}).json()["id"] for _ in range(3)]
    r = client.post("/api/sessions", json={})
    assert r.status_code == 429
    assert "the server is full: 3 of 3 games" in r.json()["detail"]
    assert r.headers["retry-after"] == "10"
    client.delete(f"/api/sessions/{ids[0]}")
    assert client.post("/api/sessions", json={}).status_code == 201


def test_idle_sessions_are_closed(make_client):
    c = make_client(idle_timeout_s=1.0)
    sid = c.post("/api/sessions", json={}).json()["id"]
    manager = c.app.state.clp.sessions
    session = manager.get(sid)
    c.get(f"/api/sessions/{sid}")  # activity: idle from now (a 1-s margin on a slow host)
    assert session.idle_s < 0.5
    assert manager.reap() == []
    while session.idle_s <= 1.0:
        time.sleep(0.05)
    assert manager.reap() == [sid]
    assert c.get(f"/api/sessions/{sid}").status_code == 404
    assert session.closed and not session.alive
    assert "idle" in session.closed_reason


def test_the_reaper_runs_by_itself(make_client):
    c = make_client(idle_timeout_s=0.1)
    c.post("/api/sessions", json={})
    deadline = time.monotonic() + 5
    while c.get("/api/health").json()["sessions"]:  # (GET /api/sessions/{id} would be activity)
        assert time.monotonic() < deadline, "the idle session was never reaped"
        time.sleep(0.1)


def test_websocket_game_matches_the_recognizer(client, model_set, recognized_right):
    rec = recognized_right
    expected = recognize(model_set, rec.t, rec.wrist, objects_of(rec)).decision
    sid = client.post("/api/sessions", json={"events_every": 50}).json()["id"]
    with client.websocket_connect(f"/api/sessions/{sid}/ws") as ws:
        events = _stream(ws, rec)
        kinds = [e["type"] for e in events]
        for kind in ("onset", "decision", "blink", "counter_action", "cycle", "state", "ready"):
            assert kind in kinds, kind
        assert kinds.index("onset") < kinds.index("decision") < kinds.index("cycle")
        decision = next(e for e in events if e["type"] == "decision")
        assert decision["label"] == expected.label == rec.label
        assert decision["t"] == expected.t
        cycle = next(e for e in events if e["type"] == "cycle")
        assert cycle["correct"] and cycle["blinked"] and cycle["truth"] == rec.label
        assert cycle["counter_action"] in model_set.actions and cycle["arm"] in ("left", "right")
        assert cycle["score"]["right"] == 1
        assert 0 < cycle["fraction"] < 1.5
        assert cycle["reach_error"] is not None
        info = client.get(f"/api/sessions/{sid}").json()
        assert info["robot_phase"] == "rest" and info["phase"] == "waiting"
        assert info["last_cycle"]["decision"] == rec.label
        ws.send_json({"t": "soon", "wrist": None})
        assert ws.receive_json() == {
            "type": "error",
            "message": "t must be a finite number within ±1e+10 s, got 'soon'",
        }
        ws.send_json({"t": 1.0, "wrist": [1, 2]})
        assert "wrist must be [x, y, z]" in ws.receive_json()["message"]
        ws.send_json({"type": "jump"})
        assert ws.receive_json()["message"].startswith("unknown message type 'jump'")
        ws.send_text("[1, 2]")
        assert ws.receive_json()["message"] == "each message must be a JSON object"
    # The game ends with its connection.
    deadline = time.monotonic() + 5
    while client.get(f"/api/sessions/{sid}").status_code != 404:
        assert time.monotonic() < deadline
        time.sleep(0.05)


def test_unlabelled_stream_is_scored_by_the_nearest_goal(client, recognized_right):
    sid = client.post("/api/sessions", json={"events_every": 1000}).json()["id"]
    with client.websocket_connect(f"/api/sessions/{sid}/ws") as ws:
        cycle = next(e for e in _stream(ws, recognized_right, label=False) if e["type"] == "cycle")
    assert cycle["truth_source"] == "nearest goal"
    assert cycle["truth"] == recognized_right.label


def test_undecided_stream(client, recognized_right):
    rec = recognized_right
    sid = client.post("/api/sessions", json={}).json()["id"]
    with client.websocket_connect(f"/api/sessions/{sid}/ws") as ws:
        ws.send_json({"type": "start", "name": "still", "label": rec.label})
        for k in range(50):
            ws.send_json({"t": 0.01 * k, "wrist": [0.4, 0.0, 0.1]})
        ws.send_json({"type": "end", "realtime": False})
        events = []
        while not events or events[-1]["type"] != "ready":
            events.append(ws.receive_json())
    cycle = next(e for e in events if e["type"] == "cycle")
    assert cycle["decision"] is None and not cycle["blinked"] and not cycle["correct"]
    assert "blink" not in [e["type"] for e in events]


def test_websocket_to_unknown_or_browser_session_is_refused(client, model_set):
    with pytest.raises(WebSocketDisconnect) as exc:
        with client.websocket_connect("/api/sessions/nope/ws") as ws:
            ws.receive_json()
    assert exc.value.code == 4404
    viewer = client.app.state.clp.sessions.create("viewer")
    with pytest.raises(WebSocketDisconnect) as exc:
        with client.websocket_connect(f"/api/sessions/{viewer.id}/ws") as ws:
            ws.receive_json()
    assert exc.value.code == 4409


def test_replay_in_a_clocked_session(client, recognized_right):
    manager = client.app.state.clp.sessions
    viewer = manager.create("viewer")
    key = f"paper-protocol/{recognized_right.name}"
    r = client.post(f"/api/sessions/{viewer.id}/replay", json={"recording": key})
    assert r.status_code == 202, r.text
    deadline = time.monotonic() + 20
    while True:
        info = client.get(f"/api/sessions/{viewer.id}").json()
        if info["last_cycle"] is not None:
            break
        assert time.monotonic() < deadline, info
        time.sleep(0.05)
    assert info["last_cycle"]["name"] == recognized_right.name
    assert info["last_cycle"]["truth"] == recognized_right.label
    assert info["last_cycle"]["blinked"]
    assert info["ticks"] > 50 and info["loop"]["tick_ms_max"] > 0
    api = client.post("/api/sessions", json={}).json()["id"]
    r = client.post(f"/api/sessions/{api}/replay", json={"recording": key})
    assert r.status_code == 409
    r = client.post(f"/api/sessions/{viewer.id}/replay", json={"recording": "nope/x"})
    assert r.status_code == 404 and "unknown recording" in r.json()["detail"]
    r = client.post(f"/api/sessions/{viewer.id}/replay", json={"recording": key, "speed": 9})
    assert r.status_code == 422


def test_late_ticks_are_counted(make_client):
    client = make_client(game_processes=False)  # a slow tick injected into the game object
    manager = client.app.state.clp.sessions
    session = manager.create("viewer")
    slow = {"n": 3}
    step = session.game.step

    def slow_step():
        if slow["n"] > 0:
            slow["n"] -= 1
            time.sleep(0.025)
        return step()

    session.post(lambda: setattr(session.game, "step", slow_step))
    time.sleep(0.6)
    stats = session.stats
    assert stats.ticks > 20
    assert 3 <= stats.late_ticks <= stats.ticks
    assert stats.skipped_ticks >= 3
    assert stats.max_tick_s >= 0.025


def test_manager_capacity_and_close_all(model_set):
    from server.game.manager import SessionManager
    from server.settings import Settings

    manager = SessionManager(Settings(scene=False, max_sessions=2), model_set)
    a, b = manager.create("api"), manager.create("viewer")
    with pytest.raises(SessionsFull):
        manager.create("api")
    closed = []
    manager.on_close(closed.append)
    manager.close_all()
    assert len(manager) == 0 and set(closed) == {a, b}
    assert not a.alive and not b.alive


def test_a_dragged_marker_is_sampled_by_the_clocked_loop(make_client, model_set):
    client = make_client(game_processes=False)  # reads the game object
    manager = client.app.state.clp.sessions
    session = manager.create("viewer", threshold=1e300)  # never decides: the stop ends the cycle
    objects = session.game.objects
    goal = model_set.goal("B", objects["LO"])
    start = np.array([0.45, 0.0, 0.2])
    marker = session.drag(start)
    time.sleep(0.3)
    for s in np.linspace(0.0, 1.0, 60):
        marker.move(start + (3 * s**2 - 2 * s**3) * (goal - start))
        time.sleep(0.015)
    deadline = time.monotonic() + 10
    while not session.game.cycles:
        assert time.monotonic() < deadline, "the stopped marker did not end the cycle"
        time.sleep(0.05)
    cycle = session.game.cycles[-1]
    assert cycle.name == "drag" and cycle.decision is None
    assert cycle.truth == "B(LO)" and cycle.truth_source == "nearest goal"
    assert session.actor.kind == "drag"
    with pytest.raises(ValueError, match="3 finite numbers"):
        marker.move([0.0, np.nan, 0.0])
