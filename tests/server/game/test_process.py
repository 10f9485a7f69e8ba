"""A process per game: games run outside the server process, and a game process that
dies or hangs is replaced without another game noticing."""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Callable

import numpy as np
import pytest

from server.game.process import MAX_RESTARTS, ProcessSession, describe_exit
from tests.server.conftest import objects_of


def _wait_for(condition: Callable[[], object], what: str, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            pytest.fail(f"timed out waiting for {what}")
        time.sleep(0.01)


def _events_of(session) -> list:
    events: list = []
    session.subscribe(events.append)
    return events


def _types(events: list) -> list[str]:
    return [e.type for e in list(events)]


@pytest.fixture
def client(make_client):
    return make_client(game_processes=True, game_stuck_s=1.0)


def test_exit_statuses_are_described():
    assert describe_exit(9) == "it was killed by signal 9 (SIGKILL)"
    assert describe_exit(1 << 8) == "it exited with code 1"
    assert describe_exit(None) == "it stopped"


def test_a_game_runs_in_its_own_process_and_plays_a_replay(client, recognized_right):
    manager = client.app.state.clp.sessions
    a, b = manager.create("viewer"), manager.create("viewer")
    assert isinstance(a, ProcessSession) and isinstance(b, ProcessSession)
    assert len({a.pid, b.pid, os.getpid()}) == 3
    events = _events_of(a)
    r = client.post(
        f"/api/sessions/{a.id}/replay",
        json={"recording": "paper-protocol/" + recognized_right.name},
    )
    assert r.status_code == 202, r.text
    _wait_for(lambda: "cycle" in _types(events), "the replay's cycle")
    cycle = next(e for e in events if e.type == "cycle")
    assert cycle.decision == recognized_right.label and cycle.blinked
    info = client.get(f"/api/sessions/{a.id}").json()
    assert info["process"] == {"pid": a.pid, "restarts": 0, "scheduling": a.scheduling}
    if os.geteuid() == 0:  # allowed real-time scheduling
        assert a.scheduling == "SCHED_RR 10"
        assert os.sched_getscheduler(a.pid) == os.SCHED_RR
    assert info["score"]["right"] == 1 and info["ticks"] > 100
    snap = a.snapshot()
    assert snap is not None and snap.labels == a.table.labels
    assert snap.goals.shape == (len(a.table.labels), 3)
    assert client.get(f"/api/sessions/{b.id}").json()["score"]["right"] == 0


def test_a_killed_game_is_replaced_and_the_others_play_on(client, recognized_right):
    manager = client.app.state.clp.sessions
    victim, other = manager.create("viewer"), manager.create("viewer")
    victim_events, other_events = _events_of(victim), _events_of(other)
    body = {"recording": "paper-protocol/" + recognized_right.name}
    assert client.post(f"/api/sessions/{other.id}/replay", json=body).status_code == 202
    _wait_for(lambda: "cycle" in _types(other_events), "the other game's first round")
    for sid in (victim.id, other.id):  # a round in progress in both
        assert client.post(f"/api/sessions/{sid}/replay", json=body).status_code == 202
    _wait_for(lambda: "onset" in _types(victim_events), "the victim's onset")
    old_pid, other_pid = victim.pid, other.pid

    os.kill(old_pid, signal.SIGKILL)
    killed = time.monotonic()
    _wait_for(lambda: "restarted" in _types(victim_events), "the new game", timeout=2.0)
    assert time.monotonic() - killed < 2.0
    error = next(e for e in victim_events if e.type == "error")
    assert "killed by signal 9 (SIGKILL)" in error.message
    assert "a new game has started" in error.message
    info = client.get(f"/api/sessions/{victim.id}").json()
    assert info["process"]["restarts"] == 1 and info["process"]["pid"] != old_pid
    assert info["score"]["right"] == 0 and info["phase"] == "waiting"
    # The new game plays.
    victim_events.clear()
    assert client.post(f"/api/sessions/{victim.id}/replay", json=body).status_code == 202
    _wait_for(lambda: "cycle" in _types(victim_events), "a round in the new game")
    # The other game kept its round and its score.
    _wait_for(lambda: _types(other_events).count("cycle") == 2, "the other game's second round")
    assert not {"error", "restarted", "closed"} & set(_types(other_events))
    info = client.get(f"/api/sessions/{other.id}").json()
    assert info["score"]["right"] == 2
    assert info["process"]["pid"] == other_pid and info["process"]["restarts"] == 0


def test_a_stuck_game_is_killed_and_replaced(client):
    manager = client.app.state.clp.sessions
    session = manager.create("viewer")
    events = _events_of(session)
    old_pid = session.pid
    os.kill(old_pid, signal.SIGSTOP)  # alive, but it sends nothing any more
    try:
        _wait_for(lambda: "restarted" in _types(events), "the stuck game's replacement", 5.0)
    finally:
        with_pid = old_pid
        try:
            os.kill(with_pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    error = next(e for e in events if e.type == "error")
    assert "sent nothing for 1 s" in error.message
    assert session.pid != old_pid and session.alive and not session.closed


def test_a_game_that_keeps_dying_is_closed(client):
    manager = client.app.state.clp.sessions
    session = manager.create("viewer")
    events = _events_of(session)
    for k in range(MAX_RESTARTS + 1):
        pid = session.pid
        os.kill(pid, signal.SIGKILL)
        if k < MAX_RESTARTS:
            _wait_for(lambda pid=pid: session.pid != pid, "the replacement")
    _wait_for(lambda: "closed" in _types(events), "the reaper")
    assert client.get(f"/api/sessions/{session.id}").status_code == 404
    closed = next(e for e in events if e.type == "closed")
    assert f"stopped {MAX_RESTARTS + 1} times within" in closed.reason


def test_a_streamed_game_in_its_own_process(client, recognized_right):
    sid = client.post("/api/sessions", json={}).json()["id"]
    session = client.app.state.clp.sessions.get(sid)
    assert isinstance(session, ProcessSession) and session.pid != os.getpid()
    rec = recognized_right
    with client.websocket_connect(f"/api/sessions/{sid}/ws") as ws:
        ws.send_json(
            {
                "type": "start",
                "name": rec.name,
                "label": rec.label,
                "objects": {k: v.tolist() for k, v in objects_of(rec).items()},
            }
        )
        for t, w in zip(rec.t.tolist(), rec.wrist, strict=True):
            ws.send_json({"t": t, "wrist": None if np.isnan(w).any() else w.tolist()})
        ws.send_json({"type": "end", "realtime": False})
        kinds = []
        while not kinds or kinds[-1] != "ready":
            event = ws.receive_json()
            kinds.append(event["type"])
            if event["type"] == "cycle":
                assert event["decision"] == rec.label
    assert "decision" in kinds and "cycle" in kinds


def test_closing_a_game_ends_its_process(client):
    manager = client.app.state.clp.sessions
    session = manager.create("api")
    pid = session.pid
    assert manager.close(session.id)
    host = manager.host
    assert host is not None
    _wait_for(lambda: host.exit_status(pid) is not None, "the game process to exit")
    assert host.exit_status(pid) == 0
