"""Simulation faults: a NaN or unstable state resets that session's robot, and only that one."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

import numpy as np
import pytest

from server.game.game import Game
from server.game.sessions import MAX_SIM_RESETS, SIM_RESET_WINDOW_S, Session, log_tag
from server.robot.robot import Robot
from tests.server.conftest import objects_of

REST_TOLERANCE = 0.01  # rad, the robot's own "back at rest" criterion


@pytest.fixture(autouse=True)
def _mujoco_log_in_tmp(tmp_path, monkeypatch):
    """MuJoCo writes its warnings to ./MUJOCO_LOG.TXT: keep them out of the repository."""
    monkeypatch.chdir(tmp_path)


@pytest.fixture
def client(make_client):
    """Games as threads of this process: the faults are injected into their game objects.

    The same :class:`Session` code runs inside every game process; what a dying game
    process means is tested in ``test_process.py``.
    """
    return make_client(game_processes=False)


def _wait_for(condition: Callable[[], object], what: str, timeout: float = 20.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.02)


def _robot_state(session: Session) -> dict:
    """The robot's state, read on the session's own thread (between two ticks)."""

    def read() -> dict:
        robot = session.game.robot
        d = robot.data
        return {
            "finite": bool(np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()),
            "rest_error": float(np.abs(robot.joint_positions - robot.rest_posture).max()),
            "phase": robot.phase,
            "t": robot.time,
        }

    return session.call(read)


def _events_of(session: Session) -> list[dict]:
    events: list[dict] = []
    session.subscribe(events.append)
    return events


def test_robot_fault_names_what_is_wrong():
    robot = Robot()
    robot.run(0.1)
    assert robot.fault() is None
    robot.data.qpos[3] = np.nan
    assert robot.fault() == "qpos not finite"
    robot.reset(time=1.5)
    assert robot.fault() is None and robot.time == 1.5
    robot.data.qvel[2] = np.inf
    assert robot.fault() == "qvel not finite"
    robot.reset()
    robot.q_command[4] = np.nan
    assert robot.fault() == "joint command not finite"
    robot.reset()
    robot.data.qvel[5] = 1e3 * robot.config.unstable_speed
    assert robot.fault() == "joint speed 5e+05 rad/s above 500 rad/s"
    robot.reset()
    # Past 1e10 MuJoCo resets the data itself: the state is fine, only its counter tells.
    robot.data.qvel[5] = 1e12
    robot.step()
    assert np.isfinite(robot.data.qvel).all()
    assert robot.fault() == (
        "MuJoCo warning: Nan, Inf or huge value in QVEL at DOF 5. The simulation is unstable."
    )
    assert robot.fault() is None  # reported once: the counter has not changed since


def test_a_fault_keeps_the_recognition_and_ends_the_counter_action(model_set, recognized_right):
    rec = recognized_right
    objects = {"LO": np.array([0.0, -0.15, 0.0]), "RO": np.array([0.0, 0.15, 0.0])}
    game = Game(model_set, objects, Robot(models=model_set))
    game.start_cycle(rec.name, rec.label)
    game.set_objects(objects_of(rec))
    for t, x in zip(rec.t, rec.wrist, strict=True):
        game.observe(float(t), None if np.isnan(x).any() else x)
        game.step()
        if game.robot.phase == "acting":
            break
    else:
        pytest.fail("the robot never acted")
    t = game.robot.time
    game.robot.data.qvel[0] = np.nan
    events = game.step()
    kinds = [e["type"] for e in events]
    assert kinds[0] == "fault" and "cycle" in kinds, kinds
    fault = events[0]
    assert "QVEL" in fault["reason"] and fault["resets"] == 1 and fault["robot_t"] == t
    cycle = events[kinds.index("cycle")]
    assert cycle["decision"] == rec.label and cycle["blinked"]
    assert game.score.right == 1 and game.sim_resets == 1
    assert game.robot.phase == "rest" and game.robot.decision is None
    assert game.robot.time == pytest.approx(t + game.robot.config.dt)
    assert np.abs(game.robot.joint_positions - game.robot.rest_posture).max() < 1e-9


def test_nan_resets_only_that_session(client, caplog):
    caplog.set_level(logging.WARNING, logger="server.game.sessions")
    manager = client.app.state.clp.sessions
    faulty, healthy = manager.create("viewer"), manager.create("viewer")
    faulty_events, healthy_events = _events_of(faulty), _events_of(healthy)
    _wait_for(lambda: faulty.stats.ticks > 20 and healthy.stats.ticks > 20, "both loops to tick")
    before = _robot_state(faulty)

    faulty.post(lambda: faulty.game.robot.data.qvel.__setitem__(0, np.nan))
    _wait_for(lambda: faulty.game.sim_resets >= 1, "the reset")
    ticks = {"faulty": faulty.stats.ticks, "healthy": healthy.stats.ticks}
    _wait_for(
        lambda: (
            faulty.stats.ticks > ticks["faulty"] + 20
            and healthy.stats.ticks > ticks["healthy"] + 20
        ),
        "both loops to keep ticking",
    )

    state = _robot_state(faulty)
    assert state["finite"] and state["phase"] == "rest"
    assert state["rest_error"] < REST_TOLERANCE
    assert state["t"] > before["t"]  # the simulation clock goes on
    assert faulty.alive and not faulty.closed
    info = client.get(f"/api/sessions/{faulty.id}").json()
    assert info["sim_resets"] == 1 and info["robot_phase"] == "rest"
    faults = [e for e in faulty_events if e["type"] == "fault"]
    assert len(faults) == 1 and faults[0]["resets"] == 1
    assert "qvel" in faults[0]["reason"].lower()
    warned = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert any(
        f"session {log_tag(faulty.id)} simulation reset" in r.getMessage()
        and faults[0]["reason"] in r.getMessage()
        for r in warned
    ), [r.getMessage() for r in warned]
    assert not any(log_tag(healthy.id) in r.getMessage() for r in warned)

    healthy_state = _robot_state(healthy)
    assert healthy_state["finite"] and healthy_state["rest_error"] < REST_TOLERANCE
    assert healthy.game.sim_resets == 0 and healthy.alive
    assert client.get(f"/api/sessions/{healthy.id}").json()["sim_resets"] == 0
    assert not [e for e in healthy_events if e["type"] in ("fault", "error", "closed")]


def test_an_unstable_but_finite_state_resets_a_streamed_session(client):
    sid = client.post("/api/sessions", json={}).json()["id"]
    session = client.app.state.clp.sessions.get(sid)
    with client.websocket_connect(f"/api/sessions/{sid}/ws") as ws:
        ws.send_json({"type": "start", "name": "kick", "label": None})
        # 1e4 rad/s on neck_yaw (dof 5): MuJoCo does not complain, the speed bound does.
        session.post(lambda: session.game.robot.data.qvel.__setitem__(5, 1e4))
        faults = []
        for k in range(500):  # each sample is a tick; its events end with "state"
            ws.send_json({"t": 0.01 * k, "wrist": [0.4, 0.0, 0.1]})
            kind = None
            while kind != "state":
                event = ws.receive_json()
                kind = event["type"]
                if kind == "fault":
                    faults.append(event)
            if faults:
                break
        assert len(faults) == 1, "no fault event"
        assert "joint speed" in faults[0]["reason"] and "above 500 rad/s" in faults[0]["reason"]
        assert faults[0]["resets"] == 1
        ws.send_json({"type": "end", "realtime": False})
        while ws.receive_json()["type"] != "ready":
            pass
        info = client.get(f"/api/sessions/{sid}").json()
        assert info["sim_resets"] == 1 and info["robot_phase"] == "rest"
        state = _robot_state(session)
        assert state["finite"] and state["rest_error"] < REST_TOLERANCE


def test_repeated_faults_close_the_session(client, caplog):
    caplog.set_level(logging.WARNING, logger="server.game.sessions")
    manager = client.app.state.clp.sessions
    session, other = manager.create("viewer"), manager.create("viewer")
    events = _events_of(session)
    _wait_for(lambda: session.stats.ticks > 5, "the loop to tick")

    def broken_step() -> None:
        raise RuntimeError("the physics is broken")

    # A tick that raises every time: each is a fault, and the session must not loop forever.
    session.post(lambda: setattr(session.game.robot, "step", broken_step))
    _wait_for(lambda: not session.alive, "the session's loop to stop")
    assert session.game.sim_resets == MAX_SIM_RESETS + 1
    window = f"{SIM_RESET_WINDOW_S:g} s"
    assert f"failed {MAX_SIM_RESETS + 1} times within {window}" in session.closed_reason
    assert "RuntimeError: the physics is broken" in session.closed_reason
    resets = [r for r in caplog.records if "simulation reset" in r.getMessage()]
    assert len(resets) == MAX_SIM_RESETS + 1
    assert all(r.exc_info is not None and r.exc_info[0] is RuntimeError for r in resets)
    # The reaper closes it with that reason; the other session plays on.
    _wait_for(lambda: client.get(f"/api/sessions/{session.id}").status_code == 404, "the reaper")
    kinds = [e["type"] for e in events]
    assert kinds.count("fault") == MAX_SIM_RESETS + 1 and "error" in kinds
    closed = next(e for e in events if e["type"] == "closed")
    assert closed["reason"] == session.closed_reason
    ticks = other.stats.ticks
    _wait_for(lambda: other.stats.ticks > ticks + 10, "the other loop to keep ticking")
    assert other.alive and other.game.sim_resets == 0
