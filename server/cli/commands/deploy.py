"""``clp deploy``: several ``clp serve`` instances behind HAProxy (docs/deploy.md).

``clp deploy config`` prints the HAProxy configuration, the template
``deploy/haproxy.cfg`` with the proxy's address and the instances filled in.
``clp deploy run`` runs it all on one machine: it trains the shared model set
if it is missing, starts N instances on consecutive ports (each named, with its
own viser port), waits until each serves, then runs HAProxy in front of them in
the foreground; Ctrl-C (or SIGTERM) stops them all. An instance that exits is
not restarted: HAProxy takes it out and the others go on.
"""

from __future__ import annotations

import argparse
import logging
import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO

logger = logging.getLogger(__name__)

#: The placeholders of ``deploy/haproxy.cfg``.
PLACEHOLDERS = ("@BIND@", "@GAME_SERVERS@", "@RECOGNIZE_SERVERS@")

#: What ``clp deploy run`` puts before the template. HAProxy in the foreground (``-db``)
#: prints its warnings and alerts (a server going down or up) itself; its log goes to
#: stderr at level emerg only, so that those are not printed twice and requests are not
#: logged (the instances log them).
RUN_GLOBAL = "global\n    log stderr format raw local0 emerg\n\n"

#: How long an instance may take to serve (loading models, starting the 3-D scene).
START_TIMEOUT_S = 300.0

_ADDRESS = re.compile(r"(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):([0-9]{1,5})")


@dataclass(frozen=True)
class Instance:
    """One ``clp serve`` behind the proxy."""

    name: str
    """Its name: HAProxy's server and cookie value, and its ``CLP_INSTANCE``."""
    address: str
    """Where it serves HTTP, ``host:port``."""

    def __post_init__(self) -> None:
        if not re.fullmatch(r"[A-Za-z0-9_.-]{1,64}", self.name):
            raise ValueError(
                f"instance name {self.name!r} must be 1 to 64 letters, digits, '_', '.' or '-'"
            )
        check_address(self.address)

    @property
    def url(self) -> str:
        """Its base URL, ending in ``/``."""
        return f"http://{self.address}/"


def check_address(address: str) -> str:
    """``address`` if it is ``host:port`` (an IPv6 host in brackets); else ValueError."""
    match = _ADDRESS.fullmatch(address)
    if match is None or not 0 < int(match.group(2)) < 65536:
        raise ValueError(f"address {address!r} must be host:port, e.g. 127.0.0.1:8001")
    return address


def named(addresses: Sequence[str]) -> list[Instance]:
    """The instances at ``addresses``, named ``clp1``, ``clp2``, ... in that order."""
    return [Instance(f"clp{i}", a) for i, a in enumerate(addresses, start=1)]


def haproxy_config(bind: str, instances: Sequence[Instance], template: str | None = None) -> str:
    """``deploy/haproxy.cfg`` for a proxy listening on ``bind`` (``host:port``) in front of
    ``instances``: each a server of the sticky ``game`` backend (cookie value: its name),
    health-checked on ``GET /api/health``, and of the ``recognize`` backend, tracking it.

    Args:
        bind: the proxy's address.
        instances: at least one, with distinct names.
        template: the template's text (default: the packaged ``deploy/haproxy.cfg``).
    """
    check_address(bind)
    if not instances:
        raise ValueError("the proxy needs at least one instance")
    names = [i.name for i in instances]
    if len(set(names)) != len(names):
        raise ValueError(f"instance names must differ, got {names}")
    if template is None:
        from server.paths import package_data

        template = (package_data("deploy") / "haproxy.cfg").read_text(encoding="utf-8")
    game = [f"    server {i.name} {i.address} check cookie {i.name}" for i in instances]
    spread = [f"    server {i.name} {i.address} track game/{i.name}" for i in instances]
    text = template
    for placeholder, value in zip(
        PLACEHOLDERS, (bind, "\n".join(game), "\n".join(spread)), strict=True
    ):
        if placeholder not in text:
            raise ValueError(f"the HAProxy template has no {placeholder}")
        text = text.replace(placeholder, value)
    return text


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "deploy",
        help="several game servers behind HAProxy",
        description=(
            "Run several clp serve instances behind HAProxy (Debian's haproxy package): a "
            "player's HTTP requests and WebSockets stick to one instance by a cookie, POST "
            "/api/recognize is spread over all of them (docs/deploy.md)."
        ),
    )
    deploy_sub = p.add_subparsers(dest="deploy_command", metavar="ACTION", required=True)
    config = deploy_sub.add_parser(
        "config",
        help="print the HAProxy configuration",
        description=(
            "Print the HAProxy configuration for instances already running (on this machine "
            "or others): append it to Debian's /etc/haproxy/haproxy.cfg, or run it with "
            "haproxy -f."
        ),
    )
    config.add_argument(
        "--bind", default="127.0.0.1:8000", metavar="HOST:PORT", help="where HAProxy listens"
    )
    config.add_argument(
        "--server",
        action="append",
        metavar="HOST:PORT",
        help="an instance, named clp1, clp2, ... in the order given; repeat for each "
        "(default: 127.0.0.1:8001 and 127.0.0.1:8002, what clp deploy run starts)",
    )
    config.set_defaults(func=cmd_config)

    run = deploy_sub.add_parser(
        "run",
        help="run N instances and HAProxy in front of them, on this machine",
        description=(
            "Start N clp serve instances on consecutive ports, sharing one model set (trained "
            "first if it is missing), and HAProxy in front of them; their logs are relayed, "
            "each line prefixed with its instance's name. Ctrl-C stops them all. Other "
            "settings come from CLP_* environment variables, which every instance inherits, "
            "except CLP_PORT, CLP_VISER_PORT, CLP_INSTANCE, CLP_MODELS and CLP_DATASET, which "
            "this command sets."
        ),
    )
    run.add_argument("--instances", type=int, default=2, help="how many clp serve to run")
    run.add_argument(
        "--host", default="127.0.0.1", help="interface HAProxy binds (the instances: CLP_HOST)"
    )
    run.add_argument("--port", type=int, default=8000, help="HAProxy's port, the game's URL")
    run.add_argument(
        "--first-port",
        type=int,
        default=None,
        help="HTTP port of the first instance, the next ones counting up (default: --port + 1)",
    )
    run.add_argument(
        "--viser-first-port",
        type=int,
        default=8081,
        help="viser port of the first instance, the next ones counting up",
    )
    run.add_argument(
        "--models",
        default=None,
        metavar="DIR",
        help="the model set every instance loads (default: $CLP_HOME/models/paper-protocol)",
    )
    run.add_argument(
        "--dataset",
        default=None,
        metavar="DIR",
        help="data set to train from and replay (default: the packaged paper-protocol set)",
    )
    run.add_argument("--haproxy", default="haproxy", help="the HAProxy program")
    run.add_argument(
        "--log-level",
        default=None,
        choices=["debug", "info", "warning", "error"],
        help="level of the instances' logs (default: info, or as set by -v/-q)",
    )
    run.set_defaults(func=cmd_run)


def cmd_config(args: argparse.Namespace) -> int:
    servers = args.server or ["127.0.0.1:8001", "127.0.0.1:8002"]
    sys.stdout.write(haproxy_config(args.bind, named(servers)))
    return 0


class _Relay(threading.Thread):
    """Copies a child's output to stderr, each line prefixed with ``[name]``."""

    lock = threading.Lock()

    def __init__(self, name: str, stream: IO[bytes]) -> None:
        super().__init__(name=f"relay-{name}", daemon=True)
        self.prefix = f"[{name}] "
        self.stream = stream

    def run(self) -> None:
        for raw in self.stream:
            line = raw.decode("utf-8", errors="replace").rstrip("\n")
            with self.lock:
                sys.stderr.write(f"{self.prefix}{line}\n")
                sys.stderr.flush()


@dataclass
class _Child:
    name: str
    process: subprocess.Popen[bytes]
    relay: _Relay


def _start(name: str, argv: list[str], env: dict[str, str]) -> _Child:
    process = subprocess.Popen(
        argv, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT
    )
    assert process.stdout is not None
    relay = _Relay(name, process.stdout)
    relay.start()
    return _Child(name, process, relay)


def _stop(children: Sequence[_Child]) -> None:
    """SIGTERM to each child still running, then wait (SIGKILL after 20 s)."""
    for child in children:
        if child.process.poll() is None:
            child.process.terminate()
    for child in children:
        try:
            child.process.wait(20)
        except subprocess.TimeoutExpired:
            logger.warning("%s did not stop within 20 s: killed", child.name)
            child.process.kill()
            child.process.wait(10)
        child.relay.join(5)


def _check_free(host: str, port: int) -> None:
    """RuntimeError if something listens on ``host:port`` (HAProxy would share the port with
    another HAProxy, and a health check could reach another deployment's instance)."""
    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind((host.strip("[]"), port))
        except OSError as exc:
            raise RuntimeError(f"cannot use {host}:{port}: {exc.strerror}") from None


def _wait_until_served(child: _Child, url: str, instance: str | None) -> None:
    """Until ``url``'s ``/api/health`` is ok (and names ``instance``, if given)."""
    import httpx

    deadline = time.monotonic() + START_TIMEOUT_S
    while True:
        try:
            health = httpx.get(f"{url}api/health", timeout=2).json()
            named_right = instance is None or health.get("instance") == instance
            if health.get("status") == "ok" and named_right:
                return
        except (httpx.HTTPError, ValueError):
            pass
        code = child.process.poll()
        if code is not None:
            raise RuntimeError(f"{child.name} exited with status {code} before it served")
        if time.monotonic() > deadline:
            raise RuntimeError(f"{child.name} did not serve {url} within {START_TIMEOUT_S:g} s")
        time.sleep(0.3)


class _Terminated(Exception):
    """SIGTERM arrived: stop everything, exit 0."""


def _terminate(signum: int, frame: object) -> None:
    raise _Terminated


def cmd_run(args: argparse.Namespace) -> int:
    import shutil

    # Here, so that without the [game] extra its one message comes before anything starts.
    import httpx  # noqa: F401
    import uvicorn  # noqa: F401

    from clp.model_io import model_set_exists
    from server.cli.commands.core import train_with_progress
    from server.settings import Settings

    logging.getLogger("httpx").setLevel(logging.WARNING)
    if args.instances < 1:
        raise ValueError(f"--instances must be >= 1, got {args.instances}")
    haproxy = shutil.which(args.haproxy)
    if haproxy is None:
        raise RuntimeError(
            f"{args.haproxy} is not installed (Debian: apt-get install haproxy): "
            "clp deploy run needs it"
        )
    settings = Settings.from_env().replace(
        models_dir=None if args.models is None else Path(args.models),
        dataset_dir=None if args.dataset is None else Path(args.dataset),
    )
    models, dataset = settings.models_dir.resolve(), settings.dataset_dir.resolve()
    if not model_set_exists(models):  # once, here: N instances would train it N times at once
        logger.info("no trained models in %s: training from %s", models, dataset)
        train_with_progress(str(dataset), str(models))
        logger.info("wrote %s", models)
    first = args.port + 1 if args.first_port is None else args.first_port
    ports = [first + k for k in range(args.instances)]
    instances = named([f"{settings.host}:{p}" for p in ports])
    bind = f"{args.host}:{args.port}"
    config = RUN_GLOBAL + haproxy_config(bind, instances)
    for host, port in [(args.host, args.port), *((settings.host, p) for p in ports)]:
        _check_free(host, port)
    level = args.log_level or logging.getLevelName(logging.getLogger().getEffectiveLevel())
    children: list[_Child] = []
    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        for k, instance in enumerate(instances):
            env = {
                **os.environ,
                "CLP_INSTANCE": instance.name,
                "CLP_PORT": str(ports[k]),
                "CLP_VISER_PORT": str(args.viser_first_port + k),
                "CLP_MODELS": str(models),
                "CLP_DATASET": str(dataset),
                "PYTHONUNBUFFERED": "1",
            }
            argv = [sys.executable, "-m", "server.cli", "serve", "--log-level", level.lower()]
            children.append(_start(instance.name, argv, env))
            logger.info(
                "started %s (pid %d) on %s", instance.name, children[-1].process.pid, instance.url
            )
        for child, instance in zip(children, instances, strict=True):
            _wait_until_served(child, instance.url, instance.name)
        with tempfile.TemporaryDirectory(prefix="clp-deploy-") as folder:
            path = Path(folder) / "haproxy.cfg"
            path.write_text(config, encoding="utf-8")
            proxy = _start("haproxy", [haproxy, "-db", "-f", str(path)], dict(os.environ))
            children.insert(0, proxy)
            _wait_until_served(proxy, f"http://{bind}/", None)
            logger.info(
                "CLP game server behind HAProxy: http://%s/ (pid %d), %d instances: %s. "
                "Ctrl-C stops them all.",
                bind,
                proxy.process.pid,
                len(instances),
                ", ".join(f"{i.name} {i.address}" for i in instances),
            )
            _supervise(proxy, children[1:])
    except _Terminated:
        logger.info("SIGTERM: stopping HAProxy and the instances")
    finally:
        _stop(children)
        signal.signal(signal.SIGTERM, previous)
    return 0


def _supervise(proxy: _Child, instances: Sequence[_Child]) -> None:
    """Forever: report an instance that exits; fail if HAProxy or every instance has."""
    gone: set[str] = set()
    while True:
        time.sleep(0.5)
        code = proxy.process.poll()
        if code is not None:
            raise RuntimeError(f"haproxy exited with status {code}")
        for child in instances:
            code = child.process.poll()
            if code is not None and child.name not in gone:
                gone.add(child.name)
                logger.warning(
                    "%s exited with status %d: HAProxy takes it out, its players lost their "
                    "games, new games go to the others",
                    child.name,
                    code,
                )
        if len(gone) == len(instances):
            raise RuntimeError("every instance has exited")
