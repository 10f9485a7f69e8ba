"""``clp bench stalled``: a WebSocket client that never reads; the server's memory stays put.

Starts ``clp serve`` in a subprocess on free loopback ports (the default
settings), opens an API session with a ``state`` event after every sample
(``events_every`` 1) and, over a socket whose receive buffer is 4 KiB, streams
the test recordings as fast as the server takes them (``--realtime``: 10
samples every 0.1 s), each between a ``start`` and an ``end``, for
``--seconds`` without reading a byte.
Every second it reads the server process's RSS. Then the client closes its
socket (without a close frame) and, after ``--settle-s``, the RSS is read again.

Figures: the RSS at the start, its peak while the client does not read
(target: grows by less than 20 MiB) and after the client left (target: back
within 5 MiB of the start), and whether and when the server closed the
connection (1008: the client is not reading).
"""

from __future__ import annotations

import argparse
import json
import socket
import threading
import time
from typing import Any

import httpx

from server.cli.bench import add_data_arguments
from server.cli.bench.server import measure_on_a_server
from server.cli.bench.uploads import rss_mb


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_data_arguments(parser)
    parser.add_argument("--seconds", type=float, default=60.0, help="how long it never reads")
    parser.add_argument("--settle-s", type=float, default=10.0, help="wait after it leaves")
    parser.add_argument(
        "--realtime", action="store_true", help="send at 100 Hz (default: as fast as taken)"
    )


def _messages(dataset: str) -> list[list[str]]:
    """Per test recording, its messages: start, samples 10 at a time, end."""
    from clp.recordings import read_dataset

    out = []
    for rec in read_dataset(dataset).test()[:20]:
        msgs = [json.dumps({"type": "start", "name": rec.name})]
        for k in range(0, rec.n_samples, 10):
            wrist = [None if w[0] != w[0] else w.tolist() for w in rec.wrist[k : k + 10]]
            t = rec.t[k : k + 10].tolist()
            msgs.append(json.dumps({"type": "samples", "t": t, "wrist": wrist}))
        msgs.append(json.dumps({"type": "end", "realtime": True}))
        out.append(msgs)
    return out


def stalled(url: str, pid: int, args: argparse.Namespace) -> dict[str, Any]:
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect

    recordings = _messages(args.dataset)
    http = httpx.Client(base_url=url, timeout=30)
    for _ in range(20):
        http.get("/api/health")
    host, port = url.split("//")[1].rstrip("/").split(":")
    for _ in range(2):  # a session's first uses (threads' heaps, caches) are not growth
        sid = http.post("/api/sessions", json={}).json()["id"]
        with connect(f"ws://{host}:{port}/api/sessions/{sid}/ws") as ws:
            for m in [*recordings[0][:-1], json.dumps({"type": "end", "realtime": False})]:
                ws.send(m)
            while json.loads(ws.recv(timeout=60))["type"] != "ready":
                pass
    time.sleep(2)
    out: dict[str, Any] = {"rss_start_mb": rss_mb(pid)}
    sid = http.post("/api/sessions", json={"events_every": 1}).json()["id"]
    sock = socket.create_connection((host, int(port)))
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    # recv() is never called: past its queue of 16 messages the client stops reading
    # from the socket, and the 4-KiB buffer fills.
    ws = connect(f"ws://{host}:{port}/api/sessions/{sid}/ws", sock=sock, ping_interval=None)
    samples: list[float] = []
    closed_at = None
    sending = threading.Event()
    sending.set()

    def sampler() -> None:  # apart: a send may wait for the server for a while
        while sending.is_set():
            samples.append(rss_mb(pid))
            time.sleep(1.0)

    watcher = threading.Thread(target=sampler)
    watcher.start()
    t0 = time.monotonic()
    try:
        while time.monotonic() - t0 < args.seconds and closed_at is None:
            for msgs in recordings:
                for m in msgs:
                    ws.send(m)
                    if args.realtime:
                        time.sleep(0.1)
                    if time.monotonic() - t0 >= args.seconds:
                        break
                else:
                    continue
                break
    except (ConnectionClosed, OSError):
        closed_at = round(time.monotonic() - t0, 1)
    out["not_reading_s"] = round(time.monotonic() - t0, 1)
    sending.clear()
    watcher.join()
    peak = max([out["rss_start_mb"], *samples])
    out["rss_peak_mb"] = peak
    out["rss_samples_mb"] = samples
    out["rss_growth_mb"] = round(peak - out["rss_start_mb"], 1)
    out["closed_by_server_at_s"] = closed_at
    sock.close()  # gone, without a close frame
    time.sleep(args.settle_s)
    out["rss_end_mb"] = rss_mb(pid)
    out["sessions_left"] = http.get("/api/health").json()["sessions"]
    out["ok"] = out["rss_growth_mb"] < 20 and out["rss_end_mb"] - out["rss_start_mb"] < 5
    http.close()
    return out


def run(args: argparse.Namespace) -> int:
    out = measure_on_a_server(args, stalled)
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"the client did not read for {out['not_reading_s']} s")
    print(
        f"server RSS: start {out['rss_start_mb']} MiB, peak while not reading "
        f"{out['rss_peak_mb']} MiB (+{out['rss_growth_mb']} MiB; target < 20), "
        f"after it left {out['rss_end_mb']} MiB (target within 5 of the start)"
    )
    closed = out["closed_by_server_at_s"]
    print("closed by the server:", "no" if closed is None else f"after {closed} s")
    print(f"sessions left open: {out['sessions_left']}")
    print("RSS every second (MiB):", " ".join(f"{v:.0f}" for v in out["rss_samples_mb"]))
    print("verdict:", "ok" if out["ok"] else "MISSED")
    return 0
