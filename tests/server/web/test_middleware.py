"""server.web.middleware's recognize fast path: its answers, below the body limit and CORS."""

from __future__ import annotations

import asyncio
import json

from server.web.middleware import RecognizeFastPath
from tests.server.conftest import body_of


class FakePool:
    def __init__(self) -> None:
        self.bodies: list[bytes] = []

    async def recognize(self, body: bytes) -> tuple[int, bytes]:
        self.bodies.append(body)
        return 200, b'{"labels":[]}'


def run(middleware: RecognizeFastPath, scope: dict, messages: list[dict]) -> list[dict]:
    sent: list[dict] = []

    async def receive() -> dict:
        return messages.pop(0)

    async def send(message: dict) -> None:
        sent.append(message)

    asyncio.run(middleware(scope, receive, send))
    return sent


def test_it_forwards_the_whole_body_and_returns_the_workers_bytes():
    pool, inner = FakePool(), []

    async def app(scope, receive, send):
        inner.append(scope["path"])

    fast = RecognizeFastPath(app, lambda: pool)
    scope = {"type": "http", "method": "POST", "path": "/api/recognize"}
    sent = run(
        fast,
        scope,
        [
            {"type": "http.request", "body": b'{"t": [0', "more_body": True},
            {"type": "http.request", "body": b", 1]}", "more_body": False},
        ],
    )
    assert pool.bodies == [b'{"t": [0, 1]}'] and not inner
    assert sent[0]["status"] == 200
    assert dict(sent[0]["headers"]) == {
        b"content-type": b"application/json",
        b"content-length": b"13",
    }
    assert sent[1] == {"type": "http.response.body", "body": b'{"labels":[]}'}
    # a client that leaves before its body is in gets no answer and costs no recognition
    assert run(fast, scope, [{"type": "http.disconnect"}]) == [] and len(pool.bodies) == 1
    # other requests, and every request while no workers run, go to the app
    for method, path in (("GET", "/api/recognize"), ("POST", "/api/x")):
        run(fast, {**scope, "method": method, "path": path}, [])
    run(RecognizeFastPath(app, lambda: None), scope, [])
    assert inner == ["/api/recognize", "/api/x", "/api/recognize"] and len(pool.bodies) == 1
    # behind a root path, as Starlette's routing matches it
    mounted = {**scope, "path": "/clp/api/recognize", "root_path": "/clp"}
    run(fast, mounted, [{"type": "http.request", "body": b"{}"}])
    assert pool.bodies[-1] == b"{}" and len(inner) == 3


def test_through_the_workers_the_answers_are_the_routes(make_client, recognized_right):
    inline, pooled = make_client(recognize_workers=0), make_client(recognize_workers=1)
    body = body_of(recognized_right)
    a, b = inline.post("/api/recognize", json=body), pooled.post("/api/recognize", json=body)
    assert a.status_code == b.status_code == 200
    assert a.content == b.content
    assert a.headers["content-type"] == b.headers["content-type"] == "application/json"
    bad = pooled.post("/api/recognize", json={**body, "threshold": True})
    assert bad.status_code == 422 and bad.json()["detail"][0]["loc"] == ["body", "threshold"]
    assert pooled.get("/api/recognize").status_code == 405


def test_the_body_limit_and_cors_still_apply(make_client, recognized_right):
    c = make_client(recognize_workers=1, max_body_bytes=4000, cors_origins=("http://a.test",))
    body = json.dumps(body_of(recognized_right)).encode()
    assert len(body) > 4000
    r = c.post("/api/recognize", content=body, headers={"content-type": "application/json"})
    assert r.status_code == 413 and "at most 4000 bytes" in r.json()["detail"]

    def chunks():  # no Content-Length: counted as it streams
        yield body[:3000]
        yield body[3000:]

    r = c.post("/api/recognize", content=chunks(), headers={"content-type": "application/json"})
    assert r.status_code == 413
    small = body_of(recognized_right)
    small = {**small, "t": small["t"][:80], "wrist": small["wrist"][:80]}
    r = c.post("/api/recognize", json=small, headers={"origin": "http://a.test"})
    assert r.status_code == 200, r.text[:200]
    assert r.headers["access-control-allow-origin"] == "http://a.test"
