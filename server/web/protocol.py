"""uvicorn's HTTP protocol (httptools) with read deadlines for slow clients.

uvicorn bounds only the idle time between two requests of a keep-alive
connection (``timeout_keep_alive``): a connection that opened and sent
nothing, or sends a header line now and then, or a body a byte at a time,
holds one of the ``limit_concurrency`` slots for as long as it likes, and
enough of them make every other request a 503. ASGI middleware cannot help,
since the app sees a request only once its headers are complete, so the
deadlines are set where the bytes arrive, in the protocol:

* **headers**: from the connection's opening, or from the end of the previous
  response on a keep-alive connection, the request's headers must be complete
  within ``header_timeout_s``; otherwise the server answers 408 and closes;
* **body**: from the end of the headers, the whole body must have arrived
  within ``body_timeout_s``; otherwise the connection is closed (the route
  reading it sees the client gone).

A WebSocket upgrade leaves both (its protocol has its own pings). The app's own
time (a recognition) is not counted: the body deadline ends with the body.
"""

from __future__ import annotations

import asyncio
import logging
from typing import Any

import orjson
from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

logger = logging.getLogger(__name__)


class TimedHttpToolsProtocol(HttpToolsProtocol):
    """``HttpToolsProtocol`` with a deadline for the request's headers and one for its body."""

    header_timeout_s: float = 10.0
    body_timeout_s: float = 30.0

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._deadline: asyncio.TimerHandle | None = None

    def _arm(self, seconds: float, what: str) -> None:
        self._disarm()
        self._deadline = self.loop.call_later(seconds, self._expired, what)

    def _disarm(self) -> None:
        if self._deadline is not None:
            self._deadline.cancel()
            self._deadline = None

    def _expired(self, what: str) -> None:
        self._deadline = None
        if self.transport.is_closing():
            return
        client = f"{self.client[0]}:{self.client[1]}" if self.client else "a client"
        if what == "headers":
            limit = self.header_timeout_s
            logger.info("%s: headers not complete within %g s, closed", client, limit)
            detail = f"the request's headers took longer than {self.header_timeout_s:g} s"
            body = orjson.dumps({"detail": detail})
            self.transport.write(
                b"HTTP/1.1 408 Request Timeout\r\ncontent-type: application/json\r\n"
                b"connection: close\r\ncontent-length: %d\r\n\r\n%s" % (len(body), body)
            )
        else:
            logger.info("%s: body not complete within %g s, closed", client, self.body_timeout_s)
        self.transport.close()

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        self._arm(self.header_timeout_s, "headers")

    def connection_lost(self, exc: Exception | None) -> None:
        self._disarm()
        super().connection_lost(exc)

    def on_headers_complete(self) -> None:
        super().on_headers_complete()
        if self.parser.should_upgrade() and self._should_upgrade():
            self._disarm()  # the WebSocket protocol takes the connection over
        else:
            self._arm(self.body_timeout_s, "body")

    def on_message_complete(self) -> None:
        super().on_message_complete()
        if self.cycle is not None and self.cycle.response_complete:
            # Answered before its body ended (a refused upload): the next request's turn.
            self._arm(self.header_timeout_s, "headers")
        else:
            self._disarm()

    def on_response_complete(self) -> None:
        super().on_response_complete()
        if not self.transport.is_closing() and not self.pipeline:
            # The next request's headers; the keep-alive timeout bounds the idle part.
            self._arm(self.header_timeout_s, "headers")


def timed_protocol(header_timeout_s: float, body_timeout_s: float) -> type[TimedHttpToolsProtocol]:
    """The protocol class uvicorn instantiates per connection, with these deadlines."""
    return type(
        "TimedHttpToolsProtocol",
        (TimedHttpToolsProtocol,),
        {"header_timeout_s": header_timeout_s, "body_timeout_s": body_timeout_s},
    )
