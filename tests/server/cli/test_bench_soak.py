"""``clp bench soak``: a short churn against ``clp serve`` on the small model set; the verdict."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import httpx
import pytest

from clp.model_io import save_model_set
from server.cli.bench.soak import (
    ALLOWANCE,
    METRICS,
    _refused,
    add_arguments,
    analyse,
    descendants,
    process_sample,
    run,
    slope_per_minute,
    verdict,
)


def _samples(rss: list[float], threads: list[int], step_s: float = 10.0) -> list[dict]:
    return [
        {
            "t_s": k * step_s,
            "rss_mb": r,
            "children_rss_mb": 400.0,
            "threads": n,
            "fds": 30,
            "children": 3,
            "game_processes": 2,
            "sessions": 2,
        }
        for k, (r, n) in enumerate(zip(rss, threads, strict=True))
    ]


def test_slope_is_per_minute():
    assert slope_per_minute([0, 30, 60, 90], [100, 105, 110, 115]) == pytest.approx(10.0)
    assert slope_per_minute([5], [1]) == 0.0


def test_flat_metrics_are_no_growth_and_a_leak_is_growth():
    flat = _samples([500 + (k % 3) for k in range(30)], [16 + k % 2 for k in range(30)])
    final = {**flat[-1], "sessions": 0, "threads": 15, "game_processes": 0}
    metrics = analyse(flat, final, warmup_s=60, window_s=60)
    assert set(METRICS) <= set(metrics)
    assert metrics["windows_s"] == {"first": [60, 120], "last": [230, 290]}
    assert metrics["rss_mb"]["slope_per_min"] == pytest.approx(0.0, abs=0.5)
    assert verdict(metrics, sessions_left=0) == (True, [])

    # 2 MB per sample: 500 → 560 MB over the windows, > 5 % and > 20 MB.
    leaking = _samples([500 + 2 * k for k in range(30)], [16 + k // 3 for k in range(30)])
    metrics = analyse(leaking, {**leaking[-1], "sessions": 0}, warmup_s=60, window_s=60)
    assert metrics["rss_mb"]["slope_per_min"] == pytest.approx(12.0)
    assert metrics["rss_mb"]["ratio"] > 1.05 and metrics["rss_mb"]["diff"] > 20
    ok, grew = verdict(metrics, sessions_left=1)
    assert not ok
    assert any(g.startswith("rss_mb") for g in grew)
    allowance = ALLOWANCE["threads"]
    assert any(g.startswith(f"threads final 25 > first window 19 + {allowance}") for g in grew)
    assert "1 sessions left open" in grew


def test_small_rss_growth_below_20_mb_is_not_growth():
    samples = _samples([100 + k for k in range(30)], [16] * 30)  # +30 % but +17 MB
    final = {**samples[-1], "game_processes": 0}
    metrics = analyse(samples, final, warmup_s=60, window_s=60)
    assert metrics["rss_mb"]["ratio"] > 1.05 and metrics["rss_mb"]["diff"] < 20
    assert verdict(metrics, sessions_left=0)[0]
    left = analyse(samples, {**final, "game_processes": 1}, warmup_s=60, window_s=60)
    assert verdict(left, sessions_left=0) == (
        False,
        ["1 game processes left after the games"],
    )


def test_only_a_full_server_is_a_normal_refusal():
    request = httpx.Request("POST", "http://127.0.0.1/api/sessions")

    def status(code: int) -> httpx.HTTPStatusError:
        return httpx.HTTPStatusError("", request=request, response=httpx.Response(code))

    assert _refused(RuntimeError("the server is full: 4 of 4 games are in progress"))
    assert _refused(status(429))
    assert not _refused(RuntimeError("the server is starting"))
    assert not _refused(status(503)) and not _refused(ConnectionError("the server is full"))


def test_process_sample_reads_this_process():
    s = process_sample(os.getpid())
    assert s["rss_mb"] > 10 and s["threads"] >= 1 and s["fds"] >= 3
    assert s["children"] + s["game_processes"] == len(descendants(os.getpid()))
    assert sum(s["thread_names"].values()) == s["threads"]


def test_a_short_soak_churns_every_client_and_stops_its_server(tmp_path, model_set, capsys):
    models = tmp_path / "models"
    save_model_set(model_set, models)
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    args = parser.parse_args(
        ["--minutes", "0.4", "--warmup-s", "4", "--window-s", "8", "--sample-s", "2",
         "--pause-s", "0.3", "--models", str(models), "--json"]
    )  # fmt: skip
    code = run(args)
    out = json.loads(capsys.readouterr().out)
    assert out["errors"] == 0, out["error_messages"] + out["server_log"]["tail"]
    assert code == 0
    counts = out["counts"]
    for kind in ("api_sessions", "api_plays", "viewers", "viewer_sessions", "rest_clients"):
        assert counts.get(kind, 0) >= 1, (kind, counts)
    for what in ("POST /api/recognize", "GET /api/health", "GET /api/recordings"):
        assert counts[f"rest {what}"] == counts["rest_clients"]
    assert counts["api_leave_close"] >= 1  # the first API client leaves by closing
    assert sum(counts.get(f"api_leave_{m}", 0) for m in ("close", "drop", "delete")) >= 1
    assert counts.get("viewer_no_session", 0) == 0  # each viewer got a game or "full"

    assert len(out["samples"]) >= 10 and out["samples"][0]["t_s"] == 0
    assert max(s["sessions"] for s in out["samples"]) >= 1
    final = out["final"]
    assert out["sessions_left"] == 0 == final["sessions"]
    # The recognition workers and the game zygote; each game had a process of its own.
    assert final["children"] == out["samples"][0]["children"] >= 3
    assert max(s["game_processes"] for s in out["samples"]) >= 1
    assert final["game_processes"] == 0
    assert final["rss_mb"] > 50 and final["threads"] > 5
    for metric in METRICS:
        fields = {"first", "last", "ratio", "diff", "slope_per_min", "final"}
        assert set(out["metrics"][metric]) == fields
    assert out["verdict"] == "no growth" or out["verdict"].startswith("GROWTH: ")
    assert out["stuck_threads"] == [] and out["processes_left"] == []
    assert not Path(f"/proc/{out['server_pid']}").exists()
