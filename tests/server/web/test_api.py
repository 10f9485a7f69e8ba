"""The REST API through FastAPI's TestClient: every endpoint, good and bad input."""

from __future__ import annotations

import json
import os
import signal
import time

import numpy as np
import pytest

from clp.recognition import recognize
from server.settings import Settings
from tests.helpers import assert_close
from tests.server.conftest import body_of, objects_of


def test_health_and_pages(client):
    h = client.get("/api/health").json()
    assert h["status"] == "ok"
    assert h["sessions"] == 0 and h["max_sessions"] == 3
    assert h["scene"] is False and h["recordings"] > 0
    page = client.get("/")
    assert page.status_code == 200 and "iCub" in page.text and "/viser/" in page.text
    assert client.get("/static/style.css").status_code == 200
    assert client.get("/docs").status_code == 200
    schema = client.get("/openapi.json").json()
    assert "/api/recognize" in schema["paths"] and "/api/sessions/{session_id}" in schema["paths"]
    assert client.get("/viser/").status_code == 404  # no scene in these tests


def test_a_named_instance_says_so_on_every_response(make_client, recognized_right):
    named = make_client(instance="clp7")
    assert named.get("/api/health").json()["instance"] == "clp7"
    responses = [
        named.get("/"),
        named.get("/api/no-such-route"),
        named.post("/api/recognize", json=body_of(recognized_right)),
        named.post("/api/sessions", json={}),
    ]
    assert [r.headers.get("x-clp-instance") for r in responses] == ["clp7"] * 4
    plain = make_client()
    assert plain.get("/api/health").json()["instance"] is None
    assert "x-clp-instance" not in plain.get("/").headers
    with pytest.raises(ValueError, match="instance must be at most 64 letters"):
        Settings(instance="clp 7")


def test_models(client, model_set):
    m = client.get("/api/models").json()
    assert m["actions"] == list(model_set.actions)
    assert m["labels"][:2] == ["L(LO)", "L(RO)"] and len(m["labels"]) == 8
    assert [a["name"] for a in m["per_action"]] == list(model_set.actions)
    assert_close(m["per_action"][0]["goal_offset"], model_set.goal_offset("L"))
    assert m["default_objects"]["LO"] == [0.0, -0.15, 0.0]


def test_recognize_matches_the_batch_recognizer(client, model_set, recognized_right):
    rec = recognized_right
    r = client.post("/api/recognize", json=body_of(rec))
    assert r.status_code == 200, r.text
    out = r.json()
    expected = recognize(model_set, rec.t, rec.wrist, objects_of(rec))
    assert out["labels"] == list(expected.labels)
    assert out["decision"]["label"] == expected.decision.label == rec.label
    assert out["decision"]["t"] == expected.decision.t
    assert 0 < out["decision"]["fraction"] < 1.5
    assert out["decision"]["late"] == (out["decision"]["fraction"] > 1)
    assert out["onset_time"] == expected.onset_time
    signals = np.asarray(out["signals"])
    assert signals.shape == (len(rec.t), 8)
    assert_close(signals, expected.signals, atol=1e-6)
    assert_close(signals.sum(axis=1), 1.0, atol=1e-5)
    positions = np.asarray(out["rollouts"]["positions"])
    assert positions.shape == expected.rollouts.shape
    assert out["rollouts"]["t0"] == expected.onset_time
    without = client.post("/api/recognize", json=body_of(rec, include_rollouts=False)).json()
    assert without["rollouts"] is None and without["decision"] == out["decision"]


def test_recognize_threshold_changes_the_decision_time(client, recognized_right):
    low = client.post("/api/recognize", json=body_of(recognized_right, threshold=1.5)).json()
    high = client.post("/api/recognize", json=body_of(recognized_right, threshold=4)).json()
    assert low["decision"]["t"] <= high["decision"]["t"]


def test_recognize_occluded_samples_are_null(client, recognized_right):
    body = body_of(recognized_right)
    body["wrist"][5:40] = [None] * 35
    r = client.post("/api/recognize", json=body)
    assert r.status_code == 200
    assert len(r.json()["signals"]) == len(body["t"])


def _error(client, body, raw: str | None = None) -> str:
    if raw is None:
        r = client.post("/api/recognize", json=body)
    else:
        r = client.post("/api/recognize", content=raw, headers={"content-type": "application/json"})
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    text = json.dumps(detail)
    assert "input" not in (detail[0] if isinstance(detail, list) else {})
    return text


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda b: b.update(wrist=b["wrist"][:-1]), "they must match one to one"),
        (lambda b: b["wrist"].__setitem__(3, [0.1, 0.2]), "at least 3 items"),
        (lambda b: b["wrist"].__setitem__(3, [0.1, 0.2, 0.3, 0.4]), "at most 3 items"),
        (lambda b: b["t"].__setitem__(4, b["t"][3]), "t must be strictly increasing"),
        (lambda b: b.update(objects={}), "at least one object"),
        (lambda b: b.update(objects={"LO": [0, 0]}), "objects"),
        (lambda b: b.update(wrist=[None] * len(b["t"])), "never seen"),
        (lambda b: b.update(threshold=0.5), "greater than or equal to 1"),
        (lambda b: b.update(t=[0.0]), "at least 2 items"),
        (lambda b: b.update(colour="red"), "Extra inputs"),
        (lambda b: b.pop("objects"), "Field required"),
    ],
)
def test_recognize_rejects_bad_input_with_a_clear_message(
    client, recognized_right, change, message
):
    body = body_of(recognized_right)
    change(body)
    assert message in _error(client, body)


def test_recognize_rejects_non_finite_values(client, recognized_right):
    body = body_of(recognized_right)
    raw = json.dumps(body).replace(str(body["wrist"][10][0]), "NaN", 1)
    assert "finite number" in _error(client, None, raw)
    raw = json.dumps(body).replace(json.dumps(body["t"][10]), "Infinity", 1)
    assert "finite number" in _error(client, None, raw)
    assert "JSON" in _error(client, None, "{not json")


def test_recognize_limits_the_length(make_client, recognized_right):
    small = make_client(max_request_samples=50)
    r = small.post("/api/recognize", json=body_of(recognized_right))
    assert r.status_code == 422
    assert r.json()["detail"][0]["loc"] == ["body", "t"] and "at most 50" in r.text


def test_generate_reaches_the_goal(client, model_set):
    body = {"action": "R", "object": "LO", "start": {"x": [0.45, 0.1, 0.15]}, "duration": 4}
    r = client.post("/api/generate", json=body)
    assert r.status_code == 200, r.text
    out = r.json()
    goal = model_set.goal("R", np.array([0.0, -0.15, 0.0]))
    assert_close(out["goal"], goal)
    x = np.asarray(out["x"])
    assert x.shape == (401, 3) and len(out["t"]) == 401
    assert_close(x[0], [0.45, 0.1, 0.15])
    assert np.linalg.norm(x[-1] - goal) < 0.02
    assert out["wf"][0] == 1.0 and out["wf"][-1] < 1.0
    by_position = client.post("/api/generate", json={**body, "object": [0.0, -0.15, 0.0]}).json()
    assert_close(by_position["x"], out["x"])


@pytest.mark.parametrize(
    ("body", "status", "message"),
    [
        ({"action": "Z", "object": "LO", "start": {"x": [0.4, 0, 0]}}, 422, "unknown action"),
        ({"action": "R", "object": "XO", "start": {"x": [0.4, 0, 0]}}, 422, "unknown object"),
        ({"action": "R", "object": "LO", "start": {"x": [0.4, 0]}}, 422, "at least 3 items"),
        (
            {"action": "R", "object": "LO", "start": {"x": [0.4, 0, 0]}, "duration": 0},
            422,
            "greater",
        ),
        ({"action": "R", "object": "LO"}, 422, "Field required"),
    ],
)
def test_generate_rejects_bad_input(client, body, status, message):
    r = client.post("/api/generate", json=body)
    assert r.status_code == status
    assert message in json.dumps(r.json()["detail"])


def test_recordings_lists_the_test_split_first(client):
    all_ = client.get("/api/recordings").json()
    assert all_[0]["split"] == "test"
    test = client.get("/api/recordings", params={"split": "test"}).json()
    assert {r["split"] for r in test} == {"test"}
    names = {(r["dataset"], r["name"]) for r in test}
    assert ("paper-protocol", "test/R_LO_03") in names
    r = next(r for r in test if r["name"] == "test/R_LO_03")
    assert r["label"] == "R(LO)"


def test_recognize_in_worker_processes_gives_the_same_answer(make_client, recognized_right):
    inline = make_client().post("/api/recognize", json=body_of(recognized_right)).json()
    pooled_client = make_client(recognize_workers=1)
    assert pooled_client.app.state.clp.workers is not None
    pooled = pooled_client.post("/api/recognize", json=body_of(recognized_right)).json()
    assert pooled == inline


def test_recognize_in_worker_processes_rejects_bad_input_as_inline(make_client, recognized_right):
    body = body_of(recognized_right)
    body["wrist"][3] = [0.1, 0.2]
    inline = make_client().post("/api/recognize", json=body)
    pooled = make_client(recognize_workers=1).post("/api/recognize", json=body)
    assert inline.status_code == pooled.status_code == 422
    assert inline.json() == pooled.json()
    assert pooled.json()["detail"][0]["loc"] == ["body", "wrist", 3]


def test_recognize_workers_answer_concurrent_requests_in_order(make_client, paper_test):
    from concurrent.futures import ThreadPoolExecutor

    bodies = [body_of(rec, include_rollouts=False) for rec in paper_test[:6]]
    inline = [make_client().post("/api/recognize", json=b).json() for b in bodies]
    pooled_client = make_client(recognize_workers=2)
    with ThreadPoolExecutor(6) as pool:
        pooled = list(pool.map(lambda b: pooled_client.post("/api/recognize", json=b), bodies * 2))
    assert [r.status_code for r in pooled] == [200] * 12
    assert [r.json() for r in pooled] == inline * 2


def _long_body(rec, reps: int = 150) -> dict:
    """The recording over and over (50 000 samples or so): 0.1 s or more of work."""
    dur = rec.t[-1] - rec.t[0] + 0.01
    body = body_of(rec, include_rollouts=False)
    body["t"] = [float(t + k * dur) for k in range(reps) for t in rec.t]
    body["wrist"] = body["wrist"] * reps
    return body


def test_a_dead_recognition_worker_is_replaced(make_client, recognized_right):
    from concurrent.futures import ThreadPoolExecutor

    c = make_client(
        recognize_workers=1,
        max_request_samples=200_000,
        max_trajectory_s=10_000,
        max_body_bytes=50_000_000,
    )
    workers = c.app.state.clp.workers
    (worker,) = workers._ready
    with ThreadPoolExecutor(1) as pool:
        in_flight = pool.submit(c.post, "/api/recognize", json=_long_body(recognized_right))
        deadline = time.monotonic() + 30
        while not worker.pending and time.monotonic() < deadline:
            time.sleep(0.005)
        os.kill(worker.process.pid, signal.SIGKILL)
        r = in_flight.result(timeout=60)
    assert r.status_code == 503, r.text
    assert "recognition worker stopped (exit code -9)" in r.json()["detail"]
    # The next request waits for the replacement.
    assert c.post("/api/recognize", json=body_of(recognized_right)).status_code == 200
    (replacement,) = workers._ready
    assert replacement is not worker and not worker.process.is_alive()


def test_a_recognition_over_the_timeout_gets_504_and_a_new_worker(make_client, recognized_right):
    c = make_client(
        recognize_workers=1,
        recognize_timeout_s=0.05,
        max_request_samples=200_000,
        max_trajectory_s=10_000,
        max_body_bytes=50_000_000,
    )
    workers = c.app.state.clp.workers
    (worker,) = workers._ready
    long = _long_body(recognized_right)
    r = c.post("/api/recognize", json=long)
    assert r.status_code == 504 and "longer than 0.05 s" in r.json()["detail"]
    deadline = time.monotonic() + 120
    while not (workers._ready and workers._ready[0] is not worker):  # replaced, maybe late
        assert time.monotonic() < deadline, "the stuck worker was not replaced"
        time.sleep(0.1)
    worker.process.join(30)
    assert not worker.process.is_alive()


def test_recognition_workers_ignore_a_ctrl_c_of_the_process_group(make_client, recognized_right):
    c = make_client(recognize_workers=1)
    (worker,) = c.app.state.clp.workers._ready
    os.kill(worker.process.pid, signal.SIGINT)
    time.sleep(0.3)
    assert worker.process.is_alive()
    assert c.post("/api/recognize", json=body_of(recognized_right)).status_code == 200
    assert c.app.state.clp.workers._ready == [worker]
