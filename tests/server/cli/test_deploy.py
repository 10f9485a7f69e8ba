"""``clp deploy``: the HAProxy configuration, and two ``clp serve`` behind HAProxy.

The live tests run ``clp deploy run`` with two instances (no 3-D scene, one
recognition worker each, the shared small model set) on free loopback ports
and play through the proxy with the headless client. They share that one
deployment and run in this file's order: a game sticks to one instance,
``POST /api/recognize`` reaches both, then one instance is killed, and last
SIGTERM stops everything. They are skipped when HAProxy is not installed
(``.ci/run`` installs Debian's ``haproxy``).
"""

from __future__ import annotations

import collections
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest
import websockets

from clp.learning import ModelSet
from clp.model_io import save_model_set
from clp.recordings import Recording
from server.cli.commands.deploy import RUN_GLOBAL, Instance, haproxy_config, named
from server.client import GameClient
from server.settings import REPO
from server.web.live import free_port
from tests.server.conftest import body_of

HAPROXY = shutil.which("haproxy")
needs_haproxy = pytest.mark.skipif(
    HAPROXY is None, reason="haproxy is not installed (Debian: apt-get install haproxy)"
)
COOKIE = "clp_instance"


def test_the_configuration_names_every_instance_in_both_backends():
    text = haproxy_config("127.0.0.1:9000", named(["127.0.0.1:9001", "10.0.0.7:8000"]))
    assert "bind 127.0.0.1:9000\n" in text and "@" not in text
    game, spread = text.split("\nbackend game\n")[1].split("\nbackend recognize\n")
    assert "server clp1 127.0.0.1:9001 check cookie clp1" in game
    assert "server clp2 10.0.0.7:8000 check cookie clp2" in game
    assert "cookie clp_instance insert" in game and "balance leastconn" in game
    assert "server clp1 127.0.0.1:9001 track game/clp1" in spread
    assert "server clp2 10.0.0.7:8000 track game/clp2" in spread
    assert "cookie" not in spread.replace("track", "") and "balance roundrobin" in spread


def test_the_configuration_refuses_what_haproxy_would_misread():
    with pytest.raises(ValueError, match="must be host:port"):
        haproxy_config("0.0.0.0", named(["127.0.0.1:9001"]))
    with pytest.raises(ValueError, match="must be host:port"):
        named(["127.0.0.1:9001 backup"])
    with pytest.raises(ValueError, match="at least one instance"):
        haproxy_config("127.0.0.1:9000", [])
    with pytest.raises(ValueError, match="must differ"):
        haproxy_config("127.0.0.1:9000", [Instance("a", "h:1"), Instance("a", "h:2")])
    with pytest.raises(ValueError, match="instance name"):
        Instance("a b", "h:1")
    with pytest.raises(ValueError, match="has no @RECOGNIZE_SERVERS@"):
        haproxy_config("h:1", [Instance("a", "h:2")], template="@BIND@ @GAME_SERVERS@")


@needs_haproxy
def test_haproxy_accepts_the_configuration_without_a_warning(tmp_path):
    path = tmp_path / "haproxy.cfg"
    path.write_text(RUN_GLOBAL + haproxy_config("127.0.0.1:9000", named(["127.0.0.1:9001"])))
    done = subprocess.run([str(HAPROXY), "-c", "-f", str(path)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert "WARNING" not in done.stdout + done.stderr and "ALERT" not in done.stderr


def free_run(n: int) -> int:
    """The first of ``n`` consecutive loopback ports that are free now."""
    for _ in range(50):
        first = free_port()
        probes = []
        try:
            for port in range(first, first + n):
                s = socket.socket()
                probes.append(s)
                s.bind(("127.0.0.1", port))
            return first
        except OSError:
            continue
        finally:
            for s in probes:
                s.close()
    raise RuntimeError(f"no {n} consecutive free ports")


@dataclass
class Deployment:
    url: str
    runner: subprocess.Popen[bytes]
    log: Path
    instances: dict[str, str]
    """Name → the instance's own URL."""
    pids: dict[str, int]
    """Name (and ``haproxy``) → process id."""

    def text(self) -> str:
        return self.log.read_text(encoding="utf-8", errors="replace")

    def wait_for(self, pattern: str, timeout: float = 60) -> re.Match[str]:
        deadline = time.monotonic() + timeout
        while True:
            found = re.search(pattern, self.text())
            if found is not None:
                return found
            assert self.runner.poll() is None, self.text()
            assert time.monotonic() < deadline, f"no {pattern!r} in:\n{self.text()}"
            time.sleep(0.2)


@pytest.fixture(scope="module")
def deployment(small_model_set: ModelSet, tmp_path_factory) -> Iterator[Deployment]:
    assert HAPROXY is not None
    root = tmp_path_factory.mktemp("deploy")
    models = save_model_set(small_model_set, root / "models")
    port, first, viser_first = free_port(), free_run(2), free_run(2)
    env = {
        **os.environ,
        "CLP_HOME": str(root / "home"),
        "CLP_SCENE": "0",
        "CLP_RECOGNIZE_WORKERS": "1",
        "PYTHONUNBUFFERED": "1",
    }
    argv = [sys.executable, "-m", "server.cli", "deploy", "run", "--port", str(port)]
    argv += ["--first-port", str(first), "--viser-first-port", str(viser_first)]
    argv += ["--models", str(models)]
    log = root / "deploy.log"
    with log.open("wb") as out:
        runner = subprocess.Popen(argv, cwd=REPO, env=env, stdout=out, stderr=subprocess.STDOUT)
    instances = {f"clp{k + 1}": f"http://127.0.0.1:{first + k}/" for k in range(2)}
    d = Deployment(f"http://127.0.0.1:{port}/", runner, log, instances, {})
    try:
        ready = d.wait_for(r"behind HAProxy: \S+ \(pid (\d+)\)", timeout=180)
        d.pids["haproxy"] = int(ready.group(1))
        for name in instances:
            d.pids[name] = int(d.wait_for(rf"started {name} \(pid (\d+)\)").group(1))
        yield d
    finally:
        if runner.poll() is None:
            runner.send_signal(signal.SIGTERM)
            try:
                runner.wait(60)
            except subprocess.TimeoutExpired:
                runner.kill()
                runner.wait(10)


def _instance_of(response: httpx.Response) -> str:
    assert response.status_code < 500, response.text
    return response.headers["x-clp-instance"]


@needs_haproxy
def test_a_game_sticks_to_one_instance(deployment, recognized_right: Recording):
    d = deployment
    clients = [GameClient(d.url, timeout=30) for _ in range(2)]  # both open at once
    try:
        homes = []
        for client in clients:
            home = client.http.cookies[COOKIE]
            homes.append(home)
            seen = client.http.get(f"/api/sessions/{client.session_id}")
            assert seen.status_code == 200 and _instance_of(seen) == home
            for name, url in d.instances.items():  # the session lives there and nowhere else
                direct = httpx.get(f"{url}api/sessions/{client.session_id}")
                assert direct.status_code == (200 if name == home else 404)
            result = client.play(recognized_right, realtime=False)  # over the WebSocket
            assert result.decision == recognized_right.label and result.blinked
            again = client.http.get(f"/api/sessions/{client.session_id}")
            assert _instance_of(again) == home and again.json()["score"]["right"] == 1
        assert sorted(homes) == ["clp1", "clp2"]  # the second game went to the other one
    finally:
        for client in clients:
            client.close()
    with httpx.Client(base_url=d.url) as browser:  # the page sets the cookie, the rest follows
        page = browser.get("/")
        home = _instance_of(page)
        assert page.status_code == 200 and browser.cookies[COOKIE] == home
        assert "httponly" in page.headers["set-cookie"].lower()
        for path in ("/viser/", "/api/health", "/api/sessions", "/static/style.css"):
            assert _instance_of(browser.get(path)) == home, path
        assert browser.get("/api/health").json()["instance"] == home


@needs_haproxy
def test_recognize_is_spread_over_every_instance(deployment, recognized_right: Recording):
    body = body_of(recognized_right, include_rollouts=False)
    with httpx.Client(base_url=deployment.url, timeout=30) as browser:
        home = _instance_of(browser.get("/"))
        counts: collections.Counter[str] = collections.Counter()
        for _ in range(20):
            r = browser.post("/api/recognize", json=body)
            assert r.status_code == 200, r.text
            assert r.json()["decision"]["label"] == recognized_right.label
            assert "set-cookie" not in r.headers
            counts[_instance_of(r)] += 1
        assert browser.cookies[COOKIE] == home  # the player's own instance is unchanged
    assert set(counts) == {"clp1", "clp2"} and min(counts.values()) >= 5, counts


@needs_haproxy
def test_an_instance_that_dies_is_taken_out(deployment, recognized_right: Recording):
    d = deployment
    doomed = GameClient(d.url, timeout=10)
    victim = doomed.http.cookies[COOKIE]
    (survivor,) = set(d.instances) - {victim}
    try:
        os.kill(d.pids[victim], signal.SIGKILL)
        d.wait_for(rf"Server game/{victim} is DOWN")
        d.wait_for(rf"{victim} exited with status -9")
        # Its player's game is gone with it.
        with pytest.raises((ConnectionError, websockets.ConnectionClosed)):
            doomed.play(recognized_right, realtime=False)
        lost = doomed.http.get(f"/api/sessions/{doomed.session_id}")
        assert lost.status_code == 404 and _instance_of(lost) == survivor
        assert doomed.http.cookies[COOKIE] == survivor  # the proxy moved the player
    finally:
        doomed.close()
    with GameClient(d.url, timeout=30) as client:  # a new game goes to the survivor
        assert client.http.cookies[COOKIE] == survivor
        assert client.play(recognized_right, realtime=False).decision == recognized_right.label
    body = body_of(recognized_right, include_rollouts=False)
    with httpx.Client(base_url=d.url, timeout=30) as c:
        served = [_instance_of(c.post("/api/recognize", json=body)) for _ in range(6)]
    assert served == [survivor] * 6


@needs_haproxy
def test_sigterm_stops_haproxy_and_every_instance(deployment):
    d = deployment
    d.runner.send_signal(signal.SIGTERM)  # not SIGINT: a background job may ignore that one
    assert d.runner.wait(60) == 0, d.text()
    assert "SIGTERM: stopping HAProxy and the instances" in d.text()
    for name, pid in d.pids.items():
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
            pytest.fail(f"{name} (pid {pid}) still runs")
    with pytest.raises(httpx.ConnectError):
        httpx.get(f"{d.url}api/health", timeout=2)
