"""Session ids out of the logs, uvicorn's included.

A session id is the only key to its session, so logs name a session by a prefix
(``server.game.sessions.log_tag``). uvicorn's own lines carry the request's path
— the access log's ``"GET /api/sessions/<id> HTTP/1.1" 200``, the WebSocket's
``"WebSocket /api/sessions/<id>/ws" [accepted]`` — so a filter on its loggers
cuts every id in a path under ``/api/sessions/`` to its prefix before any
handler sees the record.
"""

from __future__ import annotations

import logging
import re

#: A session id in a path, and the part of it that is kept (the prefix of ``log_tag``).
_SESSION_PATH = re.compile(r"(/api/sessions/[A-Za-z0-9_-]{1,6})[A-Za-z0-9_-]*")

#: The loggers of uvicorn whose lines hold request paths.
LOGGERS = ("uvicorn.access", "uvicorn.error")


def redact(text: str) -> str:
    """``text`` with every session id in an ``/api/sessions/<id>`` path cut to its prefix."""
    return _SESSION_PATH.sub(r"\1…", text)


class RedactSessionIds(logging.Filter):
    """Rewrites a record's message and arguments with :func:`redact`; drops nothing."""

    def filter(self, record: logging.LogRecord) -> bool:
        if isinstance(record.msg, str):
            record.msg = redact(record.msg)
        if isinstance(record.args, tuple):
            record.args = tuple(redact(a) if isinstance(a, str) else a for a in record.args)
        return True


def install() -> RedactSessionIds:
    """Put the filter on uvicorn's loggers (call after uvicorn configured logging)."""
    redaction = RedactSessionIds()
    for name in LOGGERS:
        logging.getLogger(name).addFilter(redaction)
    return redaction


def uninstall(redaction: RedactSessionIds) -> None:
    """Take the filter off again."""
    for name in LOGGERS:
        logging.getLogger(name).removeFilter(redaction)
