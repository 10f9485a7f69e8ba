"""Bad input, endpoint by endpoint and message by message: a 4xx naming the problem, never a 5xx.

Each case is a request (or a WebSocket message) and a phrase its answer must
contain. After every batch the server still answers a good request, so a bad
one broke nothing.
"""

from __future__ import annotations

import json
import math

import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from server.settings import Settings
from server.web.live import LiveServer
from tests.server.conftest import body_of

MB2 = 2 * 1024 * 1024


def _raw(client, path: str, text: str):
    return client.post(path, content=text.encode(), headers={"content-type": "application/json"})


def _recognize_cases(rec) -> list[tuple[str, dict | str, int, str]]:
    good = body_of(rec)
    n = len(good["t"])

    def with_(**changes: object) -> dict:
        return {**good, **changes}

    long_t = [i * 0.02 for i in range(3_100)]  # 62 s in 3 100 samples
    many_t = [i * 0.001 for i in range(6_001)]  # 6 001 samples in 6 s
    return [
        ("NaN", json.dumps(good).replace(f"{good['t'][1]}", "NaN", 1), 422, "finite"),
        ("Infinity", json.dumps(with_(threshold=math.inf)), 422, "finite"),
        ("lengths", with_(wrist=good["wrist"][:-1]), 422, f"t has {n} time stamps but wrist"),
        ("non-increasing", with_(t=[0.0, *good["t"][:-1]]), 422, "strictly increasing"),
        ("backwards", with_(t=good["t"][::-1]), 422, "strictly increasing"),
        ("over 60 s", with_(t=long_t, wrist=[[0.4, 0.0, 0.1]] * len(long_t)), 422, "at most 60 s"),
        ("over 6000", with_(t=many_t, wrist=[[0.4, 0.0, 0.1]] * 6_001), 422, "at most 6000"),
        ("unknown object", with_(objects={"XO": [0, 0, 0]}), 422, "unknown objects ['XO']"),
        ("no objects", with_(objects={}), 422, "at least one object"),
        ("2-D wrist", with_(wrist=[[0.1, 0.2]] * n), 422, "at least 3 items"),
        ("4-D wrist", with_(wrist=[[0.1, 0.2, 0.3, 0.4]] * n), 422, "at most 3 items"),
        ("2-D object", with_(objects={"LO": [0, 0]}), 422, "at least 3 items"),
        ("far away", with_(objects={"LO": [0, 1e6, 0]}), 422, "less than or equal to 100"),
        ("never seen", with_(wrist=[None] * n), 422, "never seen"),
        ("string number", with_(threshold="4"), 422, "valid number"),
        ("bool number", with_(threshold=True), 422, "valid number"),
        ("threshold < 1", with_(threshold=0.5), 422, "greater than or equal to 1"),
        ("extra field", with_(speed=2), 422, "Extra inputs"),
        ("not JSON", "{not json", 422, "JSON"),
        ("empty", "", 422, "JSON"),
        ("a list", "[1, 2]", 422, "should be an object"),
    ]


@pytest.mark.parametrize("workers", [0, 1])
def test_recognize_refuses_bad_input_naming_the_problem(make_client, recognized_right, workers):
    c = make_client(recognize_workers=workers)
    for name, body, status, phrase in _recognize_cases(recognized_right):
        if isinstance(body, str):
            r = _raw(c, "/api/recognize", body)
        else:
            r = c.post("/api/recognize", json=body)
        assert r.status_code == status, (name, r.text[:300])
        assert phrase in r.text, (name, r.text[:300])
        detail = r.json()["detail"]
        assert isinstance(detail, list) and detail[0]["loc"][0] == "body", (name, detail)
    assert c.post("/api/recognize", json=body_of(recognized_right)).status_code == 200


def test_every_body_over_2_mb_is_refused_before_it_is_read(client):
    big = b'{"t": [' + b"0.0," * (MB2 // 4) + b"1.0]}"
    for path in ("/api/recognize", "/api/generate", "/api/sessions", "/api/recordings?name=a"):
        r = client.post(path, content=big, headers={"content-type": "application/json"})
        assert r.status_code == 413, (path, r.text)
        assert f"at most {MB2} bytes" in r.json()["detail"]

    def chunks():  # no Content-Length: counted as it streams
        for _ in range(MB2 // 65536 + 2):
            yield b" " * 65536

    headers = {"content-type": "application/json"}
    r = client.post("/api/recognize", content=chunks(), headers=headers)
    assert r.status_code == 413 and "too large" in r.json()["detail"]
    assert client.get("/api/health").json()["status"] == "ok"


def test_non_utf8_bodies_get_a_4xx_that_says_so(client):
    for path in ("/api/generate", "/api/sessions", "/api/recognize"):
        r = client.post(path, content=b"\xff\xfe{", headers={"content-type": "application/json"})
        assert 400 <= r.status_code < 500, (path, r.status_code)
        assert "JSON" in r.text or "json" in r.text, (path, r.text)


@pytest.mark.parametrize(
    ("body", "phrase"),
    [
        ({"action": "X", "object": "LO", "start": {"x": [0.4, 0, 0.1]}}, "unknown action 'X'"),
        ({"action": "R", "object": "XO", "start": {"x": [0.4, 0, 0.1]}}, "unknown object 'XO'"),
        ({"action": "R", "object": "LO", "start": {"x": [0.4, 0]}}, "at least 3 items"),
        ({"action": "R", "object": [0, 0], "start": {"x": [0.4, 0, 0.1]}}, "object"),
        ({"action": "R", "object": "LO", "start": {"x": [0.4, 0, 0.1]}, "duration": 0}, "greater"),
        ({"action": "R", "object": "LO", "start": {"x": [0.4, 0, 0.1]}, "duration": 31}, "less"),
        (
            {"action": "R", "object": "LO", "start": {"x": [0.4, 0, 0.1], "v": [True, 0, 0]}},
            "number",
        ),
        ({"action": "R", "object": "LO"}, "Field required"),
    ],
)
def test_generate_refuses_bad_input(client, body, phrase):
    r = client.post("/api/generate", json=body)
    assert r.status_code == 422, r.text
    assert phrase in r.text and r.json()["detail"][0]["loc"][0] == "body"


def test_generate_refuses_nan(client):
    r = _raw(
        client, "/api/generate", '{"action": "R", "object": "LO", "start": {"x": [NaN, 0, 0]}}'
    )
    assert r.status_code == 422 and "finite" in r.text


@pytest.mark.parametrize(
    ("body", "status", "phrase"),
    [
        ({"objects": {"LO": [0, -0.15, 0], "RO": [0, 0.5, 0]}}, 422, "out of the robot's reach"),
        ({"objects": {"LO": [0, -0.15, 0], "XO": [0, 0.15, 0]}}, 422, "LO and RO"),
        ({"objects": {"LO": [0, -0.15], "RO": [0, 0.15, 0]}}, 422, "at least 3 items"),
        ({"events_every": 1.5}, 422, "valid integer"),
        ({"events_every": "5"}, 422, "valid integer"),
        ({"threshold": "4"}, 422, "valid number"),
    ],
)
def test_create_session_refuses_bad_input(client, body, status, phrase):
    r = client.post("/api/sessions", json=body)
    assert r.status_code == status, r.text
    assert phrase in r.text
    assert client.get("/api/health").json()["sessions"] == 0


def test_create_session_accepts_integral_floats_as_json_schema_does(client):
    r = client.post("/api/sessions", json={"events_every": 5.0})
    assert r.status_code == 201 and r.json()["id"]


def test_unknown_sessions_and_recordings_are_404(client):
    assert client.get("/api/sessions/..%2F..%2Fetc").status_code == 404
    for sid in ("nope", "x" * 300):
        assert client.get(f"/api/sessions/{sid}").status_code == 404
        assert client.delete(f"/api/sessions/{sid}").status_code == 404
        r = client.post(f"/api/sessions/{sid}/replay", json={"recording": "paper-protocol/x"})
        assert r.status_code == 404 and "no session" in r.text
    viewer = client.app.state.clp.sessions.create("viewer")
    r = client.post(f"/api/sessions/{viewer.id}/replay", json={"recording": "nope/x"})
    assert r.status_code == 404 and "unknown recording 'nope/x'" in r.text


def _ws_errors(ws, messages: list[str]) -> list[str]:
    out = []
    for m in messages:
        ws.send_text(m)
        event = ws.receive_json()
        assert event["type"] == "error", (m, event)
        out.append(event["message"])
    return out


def test_websocket_messages_are_validated(client):
    sid = client.post("/api/sessions", json={"events_every": 1000}).json()["id"]
    with client.websocket_connect(f"/api/sessions/{sid}/ws") as ws:
        cases = {
            '{"t": NaN, "wrist": null}': "the message is not JSON",
            '{"t": 0.1, "wrist": [Infinity, 0, 0]}': "the message is not JSON",
            '{"t": 0.1, "wrist": [0, 0]}': "wrist must be [x, y, z]",
            '{"t": 0.1, "wrist": [0, 0, 1e9]}': "within ±100 m",
            '{"t": 1e300, "wrist": null}': "within ±1e+10 s",
            '{"type": "samples", "t": [0.1, 0.2], "wrist": [null]}': "same length",
            '{"type": "start", "label": "Z(LO)"}': "unknown label 'Z(LO)'",
            '{"type": "start", "objects": {"LO": [0, 0, 0]}}': "LO and RO",
            '{"type": "start", "objects": {"LO": [0, 0.2, 0], "RO": [0, -0.2, 0]}}': "left",
            '{"type": "start", "name": 5}': '"name" must be a string',
            '{"type": "threshold", "value": 0}': "threshold must be a number in [1, 1e6]",
            '{"type": "end", "realtime": "yes"}': '"realtime" must be true or false',
            '{"type": "sample", "t": 0.1, "wrist": null, "extra": 1}': "unknown fields ['extra']",
            '{"type": "warp"}': "unknown message type 'warp'",
            "not json": "the message is not JSON: invalid literal",
        }
        for message, phrase in zip(cases.values(), _ws_errors(ws, list(cases)), strict=True):
            assert message in phrase, (message, phrase)
        # Time stamps of one observation must increase and stay within the limits.
        ws.send_text('{"type": "start", "name": "probe"}')
        ws.send_text('{"t": 5.0, "wrist": null}')
        ws.send_text('{"t": 5.0, "wrist": null}')
        event = ws.receive_json()
        while event["type"] != "error":
            event = ws.receive_json()
        assert "t must increase: got 5.0 after 5.0" in event["message"]
        ws.send_text('{"t": 66.0, "wrist": null}')
        event = ws.receive_json()
        while event["type"] != "error":
            event = ws.receive_json()
        assert "more than 60 s" in event["message"]
        too_many = {"type": "samples", "t": list(range(6_001)), "wrist": [None] * 6_001}
        ws.send_text(json.dumps(too_many))
        event = ws.receive_json()
        while event["type"] != "error":
            event = ws.receive_json()
        assert "at most 6000" in event["message"]
    assert client.get("/api/health").json()["status"] == "ok"


def test_a_websocket_message_over_the_limit_closes_the_connection(model_set):
    settings = Settings(scene=False, port=0, recognize_workers=0, max_body_bytes=10_000)
    with LiveServer(settings, model_set) as live:
        import httpx

        # The first game waits for the game processes' zygote to warm up.
        sid = httpx.post(f"{live.url}api/sessions", json={}, timeout=120).json()["id"]
        url = f"ws://127.0.0.1:{live.settings.port}/api/sessions/{sid}/ws"
        with connect(url) as ws:
            ws.send(json.dumps({"type": "samples", "t": [0.1] * 2000, "wrist": [None] * 2000}))
            with pytest.raises(ConnectionClosed) as closed:
                while True:
                    ws.recv(timeout=10)
        assert closed.value.rcvd is not None and closed.value.rcvd.code == 1009
        assert httpx.get(f"{live.url}api/health").json()["status"] == "ok"
