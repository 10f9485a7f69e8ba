"""Every setting of the game server, in one place.

``Settings()`` gives the defaults; ``Settings.from_env()`` reads overrides
from ``CLP_*`` environment variables (``CLP_PORT=9000``, ``CLP_MODELS=...``);
the ``clp serve`` options override both. The folders default to the package
data (read) and to the data folder ``$CLP_HOME`` (written), see
:mod:`server.paths`.
"""

from __future__ import annotations

import dataclasses
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from server.paths import SOURCE_ROOT, data_home, default_dataset, package_data

#: The repository root in a source checkout (tests and benchmarks read files there).
REPO = SOURCE_ROOT

#: What ``Settings.instance`` may be: a header value and an HAProxy cookie value alike.
_INSTANCE_NAME = re.compile(r"[A-Za-z0-9_.-]{0,64}")


@dataclass(frozen=True)
class Settings:
    """Configuration of one server process."""

    host: str = "127.0.0.1"
    """Interface the HTTP server binds (loopback by default)."""
    port: int = 8000
    """HTTP port of the FastAPI app."""
    models_dir: Path = field(default_factory=lambda: data_home() / "models" / "paper-protocol")
    """Trained model set to load at start-up (in the data folder; ``clp serve`` trains it)."""
    dataset_dir: Path = field(default_factory=default_dataset)
    """Data set the defaults are trained from and whose recordings the game replays."""
    recordings_dir: Path = field(default_factory=lambda: package_data("recordings"))
    """Folder searched (recursively, through each data set's manifest) for replays."""
    web_assets_dir: Path = field(default_factory=lambda: package_data("web_assets"))
    """Landing page and static files (package data)."""
    objects: Mapping[str, tuple[float, float, float]] = field(
        default_factory=lambda: {"LO": (0.0, -0.15, 0.0), "RO": (0.0, 0.15, 0.0)}
    )
    """Object centres of the game's table (scene frame, m): the data sets' layout."""
    object_range_m: float = 0.1
    """How far (m, in each coordinate) a session may move an object of the table
    from ``objects``: the workspace in which the robot reaches both objects."""
    threshold: float = 4.0
    """Default Υ of the game and of ``POST /api/recognize``."""
    max_sessions: int = 6
    """Games that may run at once (each has its own simulation and 100-Hz loop). Measured on
    a 2-core machine with 20 REST clients recognizing back to back: 6 games kept every loop
    on time (no late tick) and every viewer above half of ``scene_hz`` (BENCHMARKS.md)."""
    idle_timeout_s: float = 600.0
    """A session without any activity for this long is closed."""
    tick_hz: float = 100.0
    """Rate of the game loop (the paper's 10-ms period, §VII)."""
    game_processes: bool = True
    """Run every game in a process of its own (``server.game.process``); off, in a
    thread of the server process (``clp bench server --single-process`` compares)."""
    game_stuck_s: float = 2.0
    """A game process that sends nothing for this long is killed and replaced."""
    game_realtime_priority: int = 10
    """Game processes run under real-time round-robin scheduling (``SCHED_RR``) at this
    priority where allowed (root or ``CAP_SYS_NICE``), so that their 100-Hz loops run as
    soon as they wake on busy CPUs; elsewhere, and with 0, at normal priority."""
    scene: bool = True
    """Start the viser 3-D scene (off in REST-only tests)."""
    viser_host: str = "127.0.0.1"
    """Interface viser binds; the app proxies it at ``/viser``."""
    viser_port: int = 8081
    """Port asked of viser; it moves to the next free one if taken (0 = any)."""
    scene_hz: float = 30.0
    """Rate at which a session pushes its state to its viser client."""
    max_request_samples: int = 6_000
    """Most samples in one trajectory (``POST /api/recognize``, a streamed
    observation, an uploaded recording): 60 s at 100 Hz."""
    max_trajectory_s: float = 60.0
    """Longest time span of one trajectory, observation or uploaded recording (s)."""
    max_body_bytes: int = 2 * 1024 * 1024
    """Largest HTTP request body (413 above it) and WebSocket message (closed with 1009)."""
    uploads_dir: Path = field(default_factory=lambda: data_home() / "uploads")
    """Where recordings uploaded through the page or ``POST /api/recordings`` are stored."""
    max_upload_bytes: int = 1024 * 1024
    """Largest uploaded recording file."""
    max_uploads: int = 200
    """Most recordings kept in ``uploads_dir`` (an upload beyond it is refused)."""
    max_parallel_uploads: int = 2
    """Uploads received and parsed at once (one per client); one more gets a 429."""
    client_uploads_per_s: float = 4.0
    """Uploads one client (address) may start per second; one sooner waits for its turn
    (up to 2 s; beyond, a 429 after 1 s)."""
    uploads_per_s: float = 8.0
    """Uploads all clients together may start per second, paced as one client's are: many
    clients (addresses) uploading at once cannot stall the event loop either."""
    cors_origins: tuple[str, ...] = ()
    """Origins allowed to call the API from other pages (none: CORS off)."""
    max_pending_events: int = 256
    """Events waiting for one WebSocket client (``state`` events coalesced: the latest
    wins); more mean it does not read, and it is disconnected (close code 1008)."""
    header_timeout_s: float = 10.0
    """A request's headers must be complete this long after the connection opened or the
    previous response ended; otherwise a 408 and the connection is closed."""
    body_timeout_s: float = 30.0
    """A request's body must be complete this long after its headers; otherwise the
    connection is closed."""
    keep_alive_s: float = 5.0
    """An idle keep-alive connection is closed after this long (uvicorn's
    ``timeout_keep_alive``)."""
    max_connections: int = 256
    """Connections and WebSockets served at once; beyond, uvicorn answers 503."""
    recognize_workers: int = 2
    """Processes that run ``POST /api/recognize`` (0: threads of the server process)."""
    recognize_nice: int = 10
    """How much lower the recognition workers' CPU priority is (``nice``): on busy CPUs
    the games' 100-Hz loops come first (0: the same priority)."""
    recognize_timeout_s: float = 60.0
    """A recognition taking longer gets a 504, and its worker process is replaced."""
    instance: str = ""
    """This server's name behind a reverse proxy: sent as the ``X-CLP-Instance`` header of
    every HTTP response and as ``instance`` in ``/api/health`` (empty: no header)."""

    def __post_init__(self) -> None:
        folders = ("models_dir", "dataset_dir", "recordings_dir", "web_assets_dir", "uploads_dir")
        for name in folders:
            object.__setattr__(self, name, Path(getattr(self, name)))
        if set(self.objects) != {"LO", "RO"}:
            raise ValueError(f"objects must be LO and RO, got {sorted(self.objects)}")
        if not 0 <= self.port < 65536:
            raise ValueError(f"port must be in [0, 65535], got {self.port}")
        if not 0 <= self.viser_port < 65536:
            raise ValueError(f"viser_port must be in [0, 65535], got {self.viser_port}")
        if not 0 <= self.object_range_m <= 0.2:
            raise ValueError(f"object_range_m must be in [0, 0.2], got {self.object_range_m}")
        if not self.threshold >= 1:
            raise ValueError(f"threshold must be >= 1, got {self.threshold}")
        if self.max_sessions < 1:
            raise ValueError(f"max_sessions must be >= 1, got {self.max_sessions}")
        if not self.idle_timeout_s > 0:
            raise ValueError(f"idle_timeout_s must be > 0, got {self.idle_timeout_s}")
        if not 0 <= self.game_realtime_priority <= 99:
            raise ValueError(
                f"game_realtime_priority must be in [0, 99], got {self.game_realtime_priority}"
            )
        if not self.game_stuck_s > 0:
            raise ValueError(f"game_stuck_s must be > 0, got {self.game_stuck_s}")
        if not self.tick_hz > 0:
            raise ValueError(f"tick_hz must be > 0, got {self.tick_hz}")
        if not 0 < self.scene_hz <= self.tick_hz:
            raise ValueError(f"scene_hz must be in (0, tick_hz], got {self.scene_hz}")
        if not 0 <= self.recognize_nice <= 19:
            raise ValueError(f"recognize_nice must be in [0, 19], got {self.recognize_nice}")
        if self.recognize_workers < 0:
            raise ValueError(f"recognize_workers must be >= 0, got {self.recognize_workers}")
        if not self.recognize_timeout_s > 0:
            raise ValueError(f"recognize_timeout_s must be > 0, got {self.recognize_timeout_s}")
        for name in ("client_uploads_per_s", "uploads_per_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        for name in ("header_timeout_s", "body_timeout_s", "keep_alive_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.max_request_samples < 2:
            raise ValueError(f"max_request_samples must be >= 2, got {self.max_request_samples}")
        if not self.max_trajectory_s > 0:
            raise ValueError(f"max_trajectory_s must be > 0, got {self.max_trajectory_s}")
        positive = ("max_body_bytes", "max_upload_bytes", "max_uploads", "max_connections")
        for name in (*positive, "max_pending_events", "max_parallel_uploads"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not _INSTANCE_NAME.fullmatch(self.instance):
            raise ValueError(
                "instance must be at most 64 letters, digits, '_', '.' or '-', "
                f"got {self.instance!r}"
            )
        object.__setattr__(self, "cors_origins", tuple(self.cors_origins))

    @property
    def tick_s(self) -> float:
        """Period of the game loop (s)."""
        return 1.0 / self.tick_hz

    def uvicorn_options(self) -> dict[str, object]:
        """How uvicorn serves the app: this address, the limits, no ``Server`` header.

        The header and body deadlines are the HTTP protocol's
        (``server.web.protocol.timed_protocol``), which the caller adds as ``http``.
        """
        return {
            "host": self.host,
            "port": self.port,
            "ws": "websockets-sansio",
            "ws_max_size": self.max_body_bytes,
            "limit_concurrency": self.max_connections,
            "timeout_keep_alive": self.keep_alive_s,
            "server_header": False,
        }

    @property
    def url(self) -> str:
        """Where the landing page is served."""
        return f"http://{self.host}:{self.port}/"

    def replace(self, **changes: object) -> Settings:
        """A copy with some fields changed (``None`` values are ignored)."""
        kept = {k: v for k, v in changes.items() if v is not None}
        return dataclasses.replace(self, **kept)  # type: ignore[arg-type]

    @classmethod
    def from_env(cls, environ: dict[str, str] | None = None) -> Settings:
        """Defaults overridden by ``CLP_<FIELD>`` variables (``CLP_MODELS`` for models_dir)."""
        env = os.environ if environ is None else environ
        aliases = {"models_dir": "CLP_MODELS", "dataset_dir": "CLP_DATASET"}
        changes: dict[str, object] = {}
        defaults = cls()
        for f in dataclasses.fields(cls):
            key = aliases.get(f.name, f"CLP_{f.name.upper()}")
            if key not in env:
                continue
            raw = env[key]
            kind = type(getattr(defaults, f.name))
            if kind is dict:
                raise ValueError(f"{key} cannot be set from the environment")
            if kind is tuple:
                changes[f.name] = tuple(v.strip() for v in raw.split(",") if v.strip())
            elif kind is bool:
                changes[f.name] = raw.strip().lower() in ("1", "true", "yes", "on")
            elif issubclass(kind, Path):
                changes[f.name] = Path(raw)
            else:
                try:
                    changes[f.name] = kind(raw)
                except ValueError:
                    raise ValueError(f"{key}={raw!r} is not a valid {kind.__name__}") from None
        return cls(**changes)  # type: ignore[arg-type]
