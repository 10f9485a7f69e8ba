"""Run the app in a background thread on a free loopback port (tests and benchmarks).

``clp serve`` runs uvicorn in the foreground; this is the same server, started
and stopped from Python::

    with LiveServer(settings, model_set) as live:
        httpx.get(live.url + "api/health")
"""

from __future__ import annotations

import socket
import threading
import time
from types import TracebackType

import uvicorn

from clp.learning import ModelSet
from server.settings import Settings
from server.web.app import create_app
from server.web.protocol import timed_protocol


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


class LiveServer:
    """uvicorn serving ``create_app(settings, model_set)`` in a daemon thread.

    ``settings.port = 0`` (or a port in use) picks a free port; ``viser_port``
    likewise.
    """

    def __init__(self, settings: Settings, model_set: ModelSet | None = None) -> None:
        port = settings.port or free_port(settings.host)
        viser_port = settings.viser_port or free_port(settings.viser_host)
        self.settings = settings.replace(port=port, viser_port=viser_port)
        self.app = create_app(self.settings, model_set)
        config = uvicorn.Config(
            self.app,
            log_level="warning",
            lifespan="on",
            http=timed_protocol(self.settings.header_timeout_s, self.settings.body_timeout_s),
            **self.settings.uvicorn_options(),  # type: ignore[arg-type]
        )
        self.server = uvicorn.Server(config)
        self._thread = threading.Thread(target=self.server.run, name="uvicorn", daemon=True)

    @property
    def url(self) -> str:
        """Base URL, ending with ``/``."""
        return f"http://{self.settings.host}:{self.settings.port}/"

    def start(self, timeout: float = 60.0) -> LiveServer:
        """Start serving and wait until the app has started."""
        self._thread.start()
        deadline = time.monotonic() + timeout
        while not self.server.started:
            if not self._thread.is_alive():
                raise RuntimeError("the server failed to start (see the log)")
            if time.monotonic() > deadline:
                raise TimeoutError("the server did not start in time")
            time.sleep(0.05)
        return self

    def stop(self) -> None:
        """Shut down (runs the lifespan's clean-up) and join the thread."""
        self.server.should_exit = True
        self._thread.join(30)

    def __enter__(self) -> LiveServer:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()
