"""``clp bench uploads``: clients post 1-MiB CSVs back to back; the server stays responsive.

Starts ``clp serve`` in a subprocess on free loopback ports (the default
settings), measures ``GET /api/health`` idle (``--probes`` requests, one every
20 ms) and the server process's RSS, then for ``--seconds`` runs
``--clients`` threads, each posting one CSV of ``--mib`` MiB (about 44 000
rows, more than ``max_request_samples``) to ``POST /api/recordings`` as soon as
its previous answer came, while one prober times ``GET /api/health`` every
20 ms. When the load stops it waits ``--settle-s`` and reads the RSS again.

Figures: the health p50 and max idle and under load (target: p50 under load
≤ 2× idle), the RSS at start, at its peak and after the load (target: back
within 10 % of the start), and the answers the uploads got (a 422 for the row
limit, found while reading; a 429 while another upload of the same client is
in progress).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import threading
import time
from collections import Counter
from typing import Any

import httpx
import numpy as np

from server.cli.bench import add_data_arguments
from server.cli.bench.server import measure_on_a_server, proc_stat
from server.cli.bench.soak import _status_kb


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_data_arguments(parser)
    parser.add_argument("--clients", type=int, default=8, help="clients posting uploads")
    parser.add_argument("--seconds", type=float, default=20.0, help="length of the load")
    parser.add_argument("--mib", type=float, default=1.0, help="size of each CSV (MiB)")
    parser.add_argument("--probes", type=int, default=250, help="idle health requests")
    parser.add_argument("--settle-s", type=float, default=5.0, help="wait after the load")


def big_csv(size: int) -> bytes:
    """A recording CSV of at most ``size`` bytes, cut at a line end: a wrist going to and fro."""
    n = size // 20
    t = np.arange(n) * 0.01
    wrist = np.stack([0.3 * np.cos(t), 0.1 * np.sin(t), 0.1 + 0 * t], axis=1)
    lines = ["t,wrist_x,wrist_y,wrist_z"]
    lines += [f"{a:.2f},{x:.5f},{y:.5f},{z:.2f}" for a, (x, y, z) in zip(t, wrist, strict=True)]
    text = "\n".join(lines).encode()
    return text[: text.rfind(b"\n", 0, size) + 1]


def rss_mb(pid: int) -> float:
    return round(_status_kb(pid, "VmRSS") / 1024, 1)


def _percentiles(ms: list[float]) -> dict[str, float]:
    a = np.asarray(ms)
    return {
        "n": int(a.size),
        "p50_ms": round(float(np.percentile(a, 50)), 2),
        "p99_ms": round(float(np.percentile(a, 99)), 2),
        "max_ms": round(float(a.max()), 2),
    }


def _health_ms(http: httpx.Client) -> float:
    t0 = time.perf_counter()
    r = http.get("/api/health")
    if r.status_code != 200:
        raise RuntimeError(f"/api/health answered {r.status_code}")
    return (time.perf_counter() - t0) * 1e3


def _load(url: str, body: bytes, clients: int, stop: Any, results: Any) -> None:
    """``clients`` threads posting ``body`` back to back until ``stop``; their answers."""
    statuses: Counter[str] = Counter()

    def client(k: int) -> None:
        with httpx.Client(base_url=url, timeout=60) as http:
            while not stop.is_set():
                try:
                    r = http.post(
                        "/api/recordings",
                        params={"name": f"bench_{k}"},
                        content=body,
                        headers={"content-type": "text/csv"},
                    )
                    statuses[str(r.status_code)] += 1
                except httpx.HTTPError as exc:
                    statuses[type(exc).__name__] += 1

    threads = [threading.Thread(target=client, args=(k,)) for k in range(clients)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    results.put(dict(statuses))


def uploads(url: str, pid: int, args: argparse.Namespace) -> dict[str, Any]:
    body = big_csv(int(args.mib * 1024 * 1024))
    out: dict[str, Any] = {"csv_bytes": len(body), "csv_rows": body.count(b"\n") - 1}
    with httpx.Client(base_url=url, timeout=30) as http:
        for _ in range(20):
            _health_ms(http)
        out["rss_start_mb"] = rss_mb(pid)
        idle = []
        for _ in range(args.probes):  # paced as under load: a probe every 20 ms
            idle.append(_health_ms(http))
            time.sleep(0.02)
        out["health_idle"] = _percentiles(idle)
    stop = multiprocessing.get_context("fork").Event()
    loaded: list[float] = []
    peak = [out["rss_start_mb"]]
    results: Any = multiprocessing.get_context("fork").Queue()
    # The clients run in a process of their own, so that the prober's timings hold no
    # wait for this process's interpreter lock.
    load = multiprocessing.get_context("fork").Process(
        target=_load, args=(url, body, args.clients, stop, results)
    )
    cpu0 = proc_stat(pid)[1]
    load.start()
    t_end = time.monotonic() + args.seconds
    with httpx.Client(base_url=url, timeout=30) as http:
        while time.monotonic() < t_end:
            loaded.append(_health_ms(http))
            peak[0] = max(peak[0], rss_mb(pid))
            time.sleep(0.02)
    stop.set()
    out["server_cpu_share"] = round((proc_stat(pid)[1] - cpu0) / args.seconds, 2)
    statuses = results.get(timeout=180)
    load.join(60)
    time.sleep(args.settle_s)
    out["health_loaded"] = _percentiles(loaded)
    out["uploads"] = dict(statuses)
    out["rss_peak_mb"] = peak[0]
    out["rss_end_mb"] = rss_mb(pid)
    out["health_ratio"] = round(out["health_loaded"]["p50_ms"] / out["health_idle"]["p50_ms"], 2)
    out["rss_change"] = round(out["rss_end_mb"] / out["rss_start_mb"] - 1, 3)
    out["ok"] = out["health_ratio"] <= 2 and abs(out["rss_change"]) <= 0.10
    return out


def run(args: argparse.Namespace) -> int:
    out = measure_on_a_server(args, uploads)
    if args.json:
        print(json.dumps(out))
        return 0
    idle, loaded = out["health_idle"], out["health_loaded"]
    print(f"CSV: {out['csv_bytes']} bytes, {out['csv_rows']} rows; {args.clients} clients")
    print(f"uploads answered: {out['uploads']}; server CPU {out['server_cpu_share']} cores")
    print(f"GET /api/health idle:   p50 {idle['p50_ms']} ms, max {idle['max_ms']} ms")
    print(
        f"GET /api/health loaded: p50 {loaded['p50_ms']} ms, p99 {loaded['p99_ms']} ms, "
        f"max {loaded['max_ms']} ms ({out['health_ratio']}x idle p50; target <= 2x)"
    )
    print(
        f"server RSS: start {out['rss_start_mb']} MiB, peak {out['rss_peak_mb']} MiB, "
        f"end {out['rss_end_mb']} MiB ({out['rss_change']:+.1%}; target within 10 %)"
    )
    print("verdict:", "ok" if out["ok"] else "MISSED")
    return 0
