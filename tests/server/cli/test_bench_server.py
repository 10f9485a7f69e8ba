"""The load generator of ``clp bench server`` against a live server."""

from __future__ import annotations

import asyncio
import json
import os

import pytest

from server.cli.bench.server import _Connection, _cpu_seconds, _load, reference_ms
from server.settings import Settings
from server.web.live import LiveServer
from tests.server.conftest import body_of


@pytest.fixture(scope="module")
def live(model_set):
    settings = Settings(scene=False, port=0, viser_port=0, max_sessions=2, recognize_workers=1)
    with LiveServer(settings, model_set) as s:
        yield s


def test_the_lean_client_reads_responses_and_keeps_the_connection(live, recognized_right):
    body = json.dumps(body_of(recognized_right)).encode()
    host, port = live.url.removeprefix("http://").rstrip("/").split(":")

    async def two_requests():
        conn = _Connection(host, int(port))
        try:
            first = await conn.post("/api/recognize", body)
            writer = conn.writer
            second = await conn.post("/api/recognize", b'{"t": [0, 1]}')
            return first, second, conn.writer is writer
        finally:
            conn.close()

    (s1, c1), (s2, c2), same = asyncio.run(two_requests())
    assert s1 == 200 and json.loads(c1)["decision"]["label"] == recognized_right.label
    assert s2 == 422 and "Field required" in c2.decode()
    assert same  # one keep-alive connection for both


def test_load_counts_requests_errors_and_cpu(live, paper_test):
    bodies = [json.dumps(body_of(rec, include_rollouts=False)).encode() for rec in paper_test[:4]]
    bodies.append(b'{"t": [0, 1]}')  # an error
    # enough requests for their CPU time to exceed the 10-ms resolution of /proc's counters
    run = asyncio.run(_load(live.url, bodies, 2, 25, server_pid=os.getpid()))
    assert len(run["latencies"]) == 50
    assert run["errors"] == 10  # the bad body, every fifth request of each client
    assert run["decided"] <= 40 and run["wall"] > 0
    # The live server runs in this process: its CPU shows as "server" and "client".
    assert set(run["cpu"]) == {"server", "workers", "client"}
    assert run["cpu"]["server"] > 0 and run["cpu"]["workers"] > 0


def test_cpu_seconds_of_this_process_grow():
    before = _cpu_seconds(os.getpid())["server"]
    sum(i * i for i in range(2_000_000))
    assert _cpu_seconds(os.getpid())["server"] > before


def test_the_reference_times_requests_in_this_process(model_set, paper_test):
    bodies = [json.dumps(body_of(rec)).encode() for rec in paper_test[:3]]
    ms = reference_ms(model_set, bodies, passes=2)
    assert 0.1 < ms < 1000  # milliseconds of CPU per request, measured


def test_the_loop_run_measures_each_game_under_rest_load(model_set, paper_test):
    from server.cli.bench.server import _loop_run
    from server.settings import REPO

    settings = Settings(port=0, viser_port=0, max_sessions=2, recognize_workers=1)
    bodies = [json.dumps(body_of(rec, include_rollouts=False)).encode() for rec in paper_test[:4]]
    with LiveServer(settings, model_set) as server:
        out = _loop_run(server.url, str(REPO / "recordings" / "paper-protocol"), 4.0, 2, 2, bodies)
    assert out["games"] == 2 and len(out["per_game"]) == 2
    pids = {g["pid"] for g in out["per_game"]}
    assert len(pids) == 2 and os.getpid() not in pids  # each game in a process of its own
    for game in out["per_game"]:
        assert game["ticks"] > 200 and game["tick_ms_max"] >= game["tick_ms_p99"] > 0
    assert out["late_percent"] == max(g["late_percent"] for g in out["per_game"])
    assert out["tick_ms_max"] == max(g["tick_ms_max"] for g in out["per_game"])
    assert out["rest"]["requests"] > 0 and out["rest"]["errors"] == 0
    assert out["viewer_messages"] > 0 and out["replays"] == 4
