"""ASGI middleware of the app: the request-body size limit, and the recognize fast path.

A body over ``Settings.max_body_bytes`` gets a 413 naming the limit, whether
it announces its length (``Content-Length``, refused before a byte of it is
read) or arrives in chunks (refused as soon as the running count passes the
limit), so an oversized upload is never buffered.

``POST /api/recognize`` forwards the raw body to a recognition worker and
returns the worker's bytes (``server.web.workers``); :class:`RecognizeFastPath`
does that below the body limit (and CORS, when on) but above FastAPI's
routing, dependencies and response classes, which added nothing to it but
cost: 0.26 of the server process's 0.64 ms per request under 20 clients.
The three are put in front of FastAPI's own middleware stack
(``server.web.app._App``), and :class:`InstanceHeader`, when the server has a
name (``Settings.instance``), in front of them all.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import orjson
from starlette.exceptions import HTTPException

Scope = dict[str, Any]
Message = dict[str, Any]


class BodyTooLarge(HTTPException):
    """Raised from ``receive`` when a chunked body passes the limit.

    An ``HTTPException``, so that whoever is reading the body (FastAPI's body
    parsing, a route reading ``request.body()``) lets it through to the app's
    exception handling, which answers 413.
    """

    def __init__(self, max_bytes: int) -> None:
        super().__init__(
            413, f"request body too large: more than {max_bytes} bytes; at most {max_bytes} bytes"
        )


class BodyLimit:
    """Refuse HTTP request bodies over ``max_bytes`` with a 413."""

    def __init__(self, app: Any, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    def _message(self, got: str) -> bytes:
        detail = f"request body too large: {got}; at most {self.max_bytes} bytes"
        return orjson.dumps({"detail": detail})

    async def _refuse(self, send: Any, got: str) -> None:
        body = self._message(got)
        await send(
            {
                "type": "http.response.start",
                "status": 413,
                "headers": [
                    (b"content-type", b"application/json"),
                    (b"content-length", str(len(body)).encode()),
                    (b"connection", b"close"),
                ],
            }
        )
        await send({"type": "http.response.body", "body": body})

    async def __call__(self, scope: Scope, receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        for name, value in scope.get("headers", ()):
            if name == b"content-length":
                try:
                    length = int(value)
                except ValueError:
                    length = -1
                if length < 0:
                    await self._refuse_bad_length(send, value)
                    return
                if length > self.max_bytes:
                    await self._refuse(send, f"{length} bytes")
                    return
        seen = 0
        started = False

        async def counted_receive() -> Message:
            nonlocal seen
            message: Message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > self.max_bytes:
                    raise BodyTooLarge(self.max_bytes)
            return message

        async def tracked_send(message: Message) -> None:
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, counted_receive, tracked_send)
        except BodyTooLarge:
            if started:
                raise
            await self._refuse(send, f"more than {self.max_bytes} bytes")

    async def _refuse_bad_length(self, send: Any, value: bytes) -> None:
        shown = value.decode(errors="replace")
        body = orjson.dumps({"detail": f"invalid Content-Length {shown!r}"})
        await send(
            {
                "type": "http.response.start",
                "status": 400,
                "headers": [(b"content-type", b"application/json")],
            }
        )
        await send({"type": "http.response.body", "body": body})


async def read_body(receive: Any) -> bytes | None:
    """The whole request body; None if the client left first."""
    chunks = []
    while True:
        message = await receive()
        if message["type"] == "http.disconnect":
            return None
        chunks.append(message.get("body", b""))
        if not message.get("more_body", False):
            return b"".join(chunks)


class RecognizeFastPath:
    """``POST /api/recognize`` straight to the recognition workers, when they run.

    ``workers()`` returns the running ``RecognitionWorkers`` or None (starting, shutting
    down, or recognition inline): then the request goes on to the FastAPI route, which
    answers the same way (and documents the endpoint).
    """

    def __init__(self, app: Any, workers: Callable[[], Any]) -> None:
        self.app = app
        self.workers = workers

    async def __call__(self, scope: Scope, receive: Any, send: Any) -> None:
        pool = None
        if scope["type"] == "http" and scope["method"] == "POST":
            path, root = scope["path"], scope.get("root_path", "")
            if root and path.startswith(root):
                path = path[len(root) :]  # as Starlette's routing matches it
            if path == "/api/recognize":
                pool = self.workers()
        if pool is None:
            await self.app(scope, receive, send)
            return
        body = await read_body(receive)
        if body is None:
            return  # the client left: nobody to answer
        status, content = await pool.recognize(body)
        await send(
            {
                "type": "http.response.start",
                "status": status,
                "headers": [
                    (b"content-length", str(len(content)).encode()),
                    (b"content-type", b"application/json"),
                ],
            }
        )
        await send({"type": "http.response.body", "body": content})


async def _answer(send: Any, status: int, detail: str) -> None:
    body = orjson.dumps({"detail": detail})
    await send(
        {
            "type": "http.response.start",
            "status": status,
            "headers": [
                (b"content-type", b"application/json"),
                (b"content-length", str(len(body)).encode()),
            ],
        }
    )
    await send({"type": "http.response.body", "body": body})


class BodyRules:
    """What a POST body must be, by the route's kind (``kind_of(path)``: ``"application/json"``,
    ``"text/csv"`` or None for a route without a body).

    The media type must be the route's, else a 415: a cross-site page can send a
    "simple" request (``text/plain``, a form, or no type at all) without asking,
    but not an ``application/json`` one. A ``charset`` other than UTF-8 is a 400. A
    JSON body must be UTF-8 (RFC 8259 §8.1), which Python's ``json.loads`` does not
    check (it reads UTF-16 and UTF-32 too) but orjson in the recognition workers
    does: so every JSON body is read here (within the body limit, which is outside)
    and checked once, and a body that is not UTF-8 is a 400 on every route alike.
    """

    def __init__(self, app: Any, kind_of: Callable[[str], str | None]) -> None:
        self.app = app
        self.kind_of = kind_of

    async def __call__(self, scope: Scope, receive: Any, send: Any) -> None:
        if scope["type"] != "http" or scope["method"] != "POST":
            await self.app(scope, receive, send)
            return
        path, root = scope["path"], scope.get("root_path", "")
        if root and path.startswith(root):
            path = path[len(root) :]
        expected = self.kind_of(path)
        if expected is None:
            await self.app(scope, receive, send)
            return
        given = b""
        for name, value in scope.get("headers", ()):
            if name == b"content-type":
                given = value
        media, _, params = given.decode("latin-1").partition(";")
        media = media.strip().lower()
        if media != expected:
            got = repr(media) if media else "no Content-Type"
            await _answer(send, 415, f"POST {path} takes {expected}; got {got}")
            return
        for param in params.split(";"):
            key, _, value = param.partition("=")
            charset = value.strip().strip('"').lower()
            if key.strip().lower() == "charset" and charset not in ("utf-8", "utf8"):
                await _answer(send, 400, f"the body must be UTF-8; got charset {charset!r}")
                return
        if expected != "application/json":
            await self.app(scope, receive, send)
            return
        body = await read_body(receive)
        if body is None:
            return  # the client left: nobody to answer
        try:
            body.decode("utf-8")
        except UnicodeDecodeError as exc:
            hint = " (UTF-16 or UTF-32?)" if b"\x00" in body[:4] else ""
            await _answer(send, 400, f"the body is not JSON in UTF-8{hint}: {exc}")
            return
        if b"\x00" in body[:4]:  # valid UTF-8, but a NUL cannot start JSON: UTF-16 or UTF-32
            await _answer(send, 400, "the body is not JSON in UTF-8 (UTF-16 or UTF-32?)")
            return
        replayed = False

        async def replay() -> Message:
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": body, "more_body": False}
            return dict(await receive())

        await self.app(scope, replay, send)


class InstanceHeader:
    """Add ``X-CLP-Instance: <name>`` to every HTTP response: which of the servers behind a
    reverse proxy answered (``docs/deploy.md``)."""

    def __init__(self, app: Any, name: str) -> None:
        self.app = app
        self.header = (b"x-clp-instance", name.encode("ascii"))

    async def __call__(self, scope: Scope, receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return

        async def named_send(message: Message) -> None:
            if message["type"] == "http.response.start":
                message = {**message, "headers": [*message.get("headers", ()), self.header]}
            await send(message)

        await self.app(scope, receive, named_send)
