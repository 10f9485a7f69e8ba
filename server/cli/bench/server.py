"""``clp bench server``: REST latency under concurrent clients, and the 100-Hz loop's punctuality.

Starts ``clp serve`` in a subprocess on free loopback ports (so the load
generator does not share the server's interpreter), then

1. ``POST /api/recognize`` with 2-s trajectories (200 samples of the test
   recordings from just before their onsets, a different one each request)
   from ``--clients`` concurrent clients on their own keep-alive connections,
   each sending ``--requests`` requests back to back (a saturating closed
   loop), then paced (each client starting one every ``--interval`` s):
   latency percentiles, errors (anything but a 200 with a recognition result)
   and how many requests were decided (targets: p50 ≤ 30 ms, p99 ≤ 100 ms,
   no errors);
2. one browser game: a viewer connected through the app's ``/viser`` proxy
   (a WebSocket client that reads every scene message), replaying test
   recordings back to back for ``--seconds``: the share of late ticks of its
   100-Hz loop (target ≤ 1 %).

Before and after the REST runs it also times the same requests in its own
process, one at a time (``reference``: CPU per request with nothing else
running). The figures under load depend on how fast the machine is at the
time; this reference says how fast that was, so that runs made at different
times can be compared.
"""

from __future__ import annotations

import argparse
import asyncio
import gc
import itertools
import json
import logging
import os
import re
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import uvloop

from clp.learning import ModelSet
from server.cli.bench import add_data_arguments
from server.settings import REPO, Settings
from server.web.live import free_port


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_data_arguments(parser)
    parser.add_argument("--clients", type=int, default=20, help="concurrent REST clients")
    parser.add_argument("--requests", type=int, default=25, help="requests per client")
    parser.add_argument(
        "--interval",
        type=float,
        default=2.0,
        help="paced run: each client starts a request every INTERVAL s (0: skip it)",
    )
    parser.add_argument("--seconds", type=float, default=60.0, help="length of the loop run")
    parser.add_argument(
        "--games", type=int, default=1, help="browser games playing replays at once in the loop run"
    )
    parser.add_argument(
        "--loop-clients",
        type=int,
        default=None,
        help="REST clients recognizing back to back during the loop run (default: --clients)",
    )
    parser.add_argument(
        "--loop-interval",
        type=float,
        default=0.0,
        help="during the loop run each REST client starts a request every INTERVAL s "
        "(default 0: back to back)",
    )
    parser.add_argument(
        "--single-process",
        action="store_true",
        help="also run the loop run with every game a thread of the server process "
        "(game_processes off), on a second server, in the same run",
    )
    parser.add_argument("--skip-rest", action="store_true", help="only the game loop")
    parser.add_argument("--skip-loop", action="store_true", help="only the REST latency")


def reference_ms(model_set: ModelSet, bodies: list[bytes], passes: int = 3) -> float:
    """CPU (ms) per request of answering ``bodies`` in this process, one at a time: the
    median over ``passes`` passes (after one untimed pass that loads the compiled kernels)."""
    from server.settings import Settings
    from server.web.workers import handle_recognize, request_limits

    settings = Settings()
    limits = request_limits(model_set, settings.max_request_samples, settings.max_trajectory_s)
    for body in bodies:
        handle_recognize(model_set, body, limits)
    per_pass = []
    gc.collect()
    gc.freeze()  # as a worker does (server.web.workers): collections skip the models' heap
    try:
        for _ in range(passes):
            t0 = time.process_time()
            for body in bodies:
                handle_recognize(model_set, body, limits)
            per_pass.append((time.process_time() - t0) / len(bodies))
    finally:
        gc.unfreeze()
    return round(1e3 * float(np.median(per_pass)), 2)


def _trajectories(dataset: str) -> list[bytes]:
    """Request bodies: 2 s (200 samples) of each test recording from just before its onset.

    Every request of the run carries a different recording's trajectory in
    turn, as different players' reaches would (nothing can be reused between
    requests).
    """
    from clp.recordings import read_dataset

    bodies = []
    for rec in read_dataset(dataset).test():
        speed = np.linalg.norm(np.gradient(rec.wrist, rec.t, axis=0), axis=1)
        onset = int(np.argmax(np.nan_to_num(speed) > 0.05))
        start = max(0, onset - 20)
        sl = slice(start, start + 200)
        if len(rec.t[sl]) < 200:
            continue
        body = {
            "t": rec.t[sl].tolist(),
            "wrist": [None if np.isnan(w).any() else w.tolist() for w in rec.wrist[sl]],
            "objects": {o: rec.object_position(o).tolist() for o in ("LO", "RO")},
            "threshold": 4,
        }
        bodies.append(json.dumps(body).encode())
    if not bodies:
        raise ValueError(f"no test recording of {dataset} has 200 samples from its onset")
    return bodies


class _Connection:
    """A minimal HTTP/1.1 keep-alive client connection for the load generator.

    httpx spends about as much CPU per request as the server's HTTP stack; on a
    2-core machine where generator and server share the cores that would be
    measured as server latency. This sends a fixed POST and reads the response
    (Content-Length or chunked), nothing more.
    """

    def __init__(self, host: str, port: int) -> None:
        self.host, self.port = host, port
        self.reader: asyncio.StreamReader | None = None
        self.writer: asyncio.StreamWriter | None = None

    async def post(self, path: str, body: bytes) -> tuple[int, bytes]:
        if self.writer is None or self.writer.is_closing():
            self.reader, self.writer = await asyncio.open_connection(self.host, self.port)
        assert self.reader is not None
        head = (
            f"POST {path} HTTP/1.1\r\nHost: {self.host}:{self.port}\r\n"
            f"Content-Type: application/json\r\nContent-Length: {len(body)}\r\n\r\n"
        )
        self.writer.write(head.encode() + body)
        status_line, *lines = (await self.reader.readuntil(b"\r\n\r\n")).split(b"\r\n")
        status = int(status_line.split()[1])
        headers = {}
        for line in lines:
            if b":" in line:
                key, value = line.split(b":", 1)
                headers[key.strip().lower()] = value.strip()
        if b"content-length" in headers:
            content = await self.reader.readexactly(int(headers[b"content-length"]))
        elif headers.get(b"transfer-encoding") == b"chunked":
            parts = []
            while size := int((await self.reader.readuntil(b"\r\n")).strip(), 16):
                parts.append(await self.reader.readexactly(size + 2))
            await self.reader.readuntil(b"\r\n")
            content = b"".join(p[:-2] for p in parts)
        else:
            raise ValueError("response without Content-Length or chunked encoding")
        if headers.get(b"connection") == b"close":
            self.close()
        return status, content

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
            self.writer = None


def proc_stat(pid: int) -> tuple[int, float]:
    """(parent pid, CPU seconds user + system) of ``pid``, from ``/proc/<pid>/stat``."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return int(fields[1]), (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _cpu_seconds(pid: int) -> dict[str, float]:
    """CPU time (user + system, s) of process ``pid``, of its child processes
    together, and of this process."""
    children = 0.0
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                parent, cpu = proc_stat(int(entry.name))
            except (OSError, IndexError, ValueError):
                continue  # gone meanwhile
            children += cpu if parent == pid else 0.0
    own = os.times()
    return {"server": proc_stat(pid)[1], "workers": children, "client": own.user + own.system}


async def _load(
    url: str,
    bodies: list[bytes],
    clients: int,
    requests: int,
    interval: float = 0.0,
    server_pid: int | None = None,
    seconds: float | None = None,
) -> dict[str, Any]:
    """Latencies, errors and decided responses of ``clients`` concurrent clients
    sending ``requests`` each; the wall time and, given ``server_pid`` (Linux),
    the CPU time of the server process, its children (the recognition workers)
    and this load generator, all over the measured requests only.

    Each client has its own keep-alive connection. ``interval`` 0: back to back
    (a saturating, closed loop); otherwise each client starts a request every
    ``interval`` s (staggered), as players submitting a 2-s movement each would.
    Given ``seconds``, each client stops after that long instead of after
    ``requests``. A response counts as an error unless it is a 200 with a
    recognition result.
    """
    latencies: list[float] = []
    errors = decided = 0
    address = httpx.URL(url)
    connections = [_Connection(address.host, address.port or 80) for _ in range(clients)]
    for c in connections:  # connect and warm up
        await c.post("/api/recognize", bodies[0])
    cpu0 = _cpu_seconds(server_pid) if server_pid else {}
    t0 = time.perf_counter()

    async def worker(k: int) -> None:
        nonlocal errors, decided
        start = time.perf_counter() + interval * k / clients
        end = None if seconds is None else start + seconds
        for i in range(requests) if end is None else itertools.count():
            if end is not None and time.perf_counter() >= end:
                break
            if interval > 0:
                await asyncio.sleep(max(0.0, start + i * interval - time.perf_counter()))
            t0 = time.perf_counter()
            try:
                body = bodies[(k * requests + i) % len(bodies)]
                status, content = await connections[k].post("/api/recognize", body)
                ok = status == 200 and content.startswith(b'{"labels":')
                decided += ok and b'"decision":{' in content
            except (OSError, ValueError, asyncio.IncompleteReadError):
                connections[k].close()
                ok = False
            latencies.append(time.perf_counter() - t0)
            errors += not ok

    try:
        await asyncio.gather(*(worker(k) for k in range(clients)))
        wall = time.perf_counter() - t0
        cpu1 = _cpu_seconds(server_pid) if server_pid else {}
    finally:
        for c in connections:
            c.close()
    return {
        "latencies": latencies,
        "errors": errors,
        "decided": decided,
        "wall": wall,
        "cpu": {k: cpu1[k] - cpu0[k] for k in cpu0},
    }


def _camera_message() -> bytes:
    """What a browser sends first: viser counts a client as connected from its camera."""
    import msgspec.msgpack

    return msgspec.msgpack.encode(
        {
            "type": "ViewerCameraMessage",
            "wxyz": [1.0, 0.0, 0.0, 0.0],
            "position": [0.95, 0.62, 0.42],
            "fov": 1.0,
            "near": 0.01,
            "far": 100.0,
            "image_height": 720,
            "image_width": 1280,
            "look_at": [-0.12, 0.0, -0.02],
            "up_direction": [0.0, 0.0, 1.0],
        }
    )


def viser_payload(message: bytes) -> bytes:
    """The msgpack part of a viser WebSocket message, decompressed.

    Viser sends ``[8 bytes] msgpack size, [8 bytes] compressed size, the zstd
    frame, binary buffers`` (``viser.infra._infra``); anything else is returned
    as it is.
    """
    import zstandard

    if len(message) >= 16 and message[16:20] == b"\x28\xb5\x2f\xfd":  # zstd's magic number
        size = int.from_bytes(message[:8], "little")
        compressed = int.from_bytes(message[8:16], "little")
        return zstandard.ZstdDecompressor().decompress(
            message[16 : 16 + compressed], max_output_size=size
        )
    return message


def _viewer(url: str, stop: threading.Event, counts: dict[str, Any]) -> None:
    """A headless viewer through the app's /viser proxy that reads every scene message."""
    import viser
    from websockets.sync.client import connect
    from websockets.typing import Subprotocol

    ws_url = url.replace("http://", "ws://") + "viser"
    protocol = Subprotocol(f"viser-v{viser.__version__}")
    with connect(ws_url, subprotocols=[protocol], max_size=None) as ws:
        ws.send(_camera_message())
        while not stop.is_set():
            try:
                message = ws.recv(timeout=0.5)
            except TimeoutError:
                continue
            counts["messages"] += 1
            counts["bytes"] += len(message)
            if "session" not in counts:  # the page's status names its own session
                raw = message if isinstance(message, bytes) else message.encode()
                found = re.search(rb'data-session="([A-Za-z0-9_-]+)"', viser_payload(raw))
                if found:
                    counts["session"] = found.group(1).decode()


def _game_figures(before: dict[str, Any], after: dict[str, Any]) -> dict[str, Any]:
    """One game's loop over the measured window (``after`` read with ``loop_since``)."""
    ticks = after["ticks"] - before["ticks"]
    late = after["late_ticks"] - before["late_ticks"]
    skipped = after["loop"]["skipped_ticks"] - before["loop"]["skipped_ticks"]
    score = after["score"]
    return {
        "ticks": ticks,
        "late_ticks": late,
        "skipped_ticks": skipped,
        "late_percent": 100 * late / max(ticks + skipped, 1),
        "tick_ms_p50": after["loop"]["tick_ms_p50"],
        "tick_ms_p99": after["loop"]["tick_ms_p99"],
        "tick_ms_max": after["loop"]["tick_ms_max"],
        "cycles": score["right"] + score["wrong"] + score["undecided"],
        "pid": (after.get("process") or {}).get("pid"),
    }


def _loop_run(
    url: str,
    dataset: str,
    seconds: float,
    games: int = 1,
    rest_clients: int = 0,
    bodies: list[bytes] | None = None,
    interval: float = 0.0,
) -> dict[str, Any]:
    """``games`` browser games replaying test recordings for ``seconds`` while
    ``rest_clients`` recognize (back to back, or one request every ``interval`` s
    each); per game and worst-game figures.

    The load generator's thread runs at niceness 10: it stands for clients on
    other machines, and should not take the CPUs from the server it measures.
    """
    from clp.recordings import read_dataset

    http = httpx.Client(base_url=url, timeout=30)
    stop = threading.Event()
    counts: list[dict[str, Any]] = [{"messages": 0, "bytes": 0} for _ in range(games)]
    viewers = [threading.Thread(target=_viewer, args=(url, stop, c), daemon=True) for c in counts]
    for viewer in viewers:
        viewer.start()
    deadline = time.monotonic() + 90
    # Each viewer's session appears, and it receives the scene (meshes) before measuring.
    while any("session" not in c or c["bytes"] < 1_000_000 for c in counts):
        if time.monotonic() > deadline:
            raise RuntimeError("the viewers' sessions did not appear")
        time.sleep(0.2)
    time.sleep(1.0)
    ids = [str(c["session"]) for c in counts]
    dataset_ = read_dataset(dataset)
    recs = [r.name for r in dataset_.test()]
    before = {sid: http.get(f"/api/sessions/{sid}").json() for sid in ids}
    messages0 = [c["messages"] for c in counts]
    rest: dict[str, Any] = {}
    loader = None
    if rest_clients > 0 and bodies:

        def load() -> None:
            os.setpriority(os.PRIO_PROCESS, 0, 10)  # this thread only (Linux)
            rest.update(uvloop.run(_load(url, bodies, rest_clients, 0, interval, seconds=seconds)))

        loader = threading.Thread(target=load, daemon=True)
        loader.start()
    t_end = time.monotonic() + seconds
    k = 0
    while time.monotonic() < t_end:
        for j, sid in enumerate(ids):
            recording = f"{dataset_.name}/{recs[(k + j) % len(recs)]}"
            http.post(f"/api/sessions/{sid}/replay", json={"recording": recording})
        k += 1
        time.sleep(min(3.0, max(0.0, t_end - time.monotonic())))
    if loader is not None:
        loader.join(seconds + 60)
    after = {
        sid: http.get(f"/api/sessions/{sid}", params={"loop_since": before[sid]["ticks"]}).json()
        for sid in ids
    }
    stop.set()
    for viewer in viewers:
        viewer.join(5)
    per_game = [_game_figures(before[sid], after[sid]) for sid in ids]
    for game, c, m0 in zip(per_game, counts, messages0, strict=True):
        # scene messages its viewer got a second (the pusher sends one per changed state)
        game["scene_messages_per_s"] = round((c["messages"] - m0) / seconds, 1)
    out: dict[str, Any] = {
        "games": games,
        "seconds": seconds,
        "replays": k * games,
        "ticks": sum(g["ticks"] for g in per_game),
        "late_ticks": sum(g["late_ticks"] for g in per_game),
        "skipped_ticks": sum(g["skipped_ticks"] for g in per_game),
        "late_percent": max(g["late_percent"] for g in per_game),
        "tick_ms_p50": float(np.median([g["tick_ms_p50"] for g in per_game])),
        "tick_ms_p99": max(g["tick_ms_p99"] for g in per_game),
        "tick_ms_max": max(g["tick_ms_max"] for g in per_game),
        "cycles": sum(g["cycles"] for g in per_game),
        "scene_messages_per_s_min": min(g["scene_messages_per_s"] for g in per_game),
        "viewer_messages": sum(c["messages"] for c in counts),
        "viewer_mbytes": round(sum(c["bytes"] for c in counts) / 1e6, 2),
        "per_game": per_game,
        "rest_clients": rest_clients if loader is not None else 0,
        "rest_interval_s": interval,
    }
    if rest.get("latencies"):
        ms = np.asarray(rest["latencies"]) * 1e3
        out["rest"] = {
            "requests": int(ms.size),
            "errors": rest["errors"],
            "p50_ms": round(float(np.percentile(ms, 50)), 1),
            "p99_ms": round(float(np.percentile(ms, 99)), 1),
            "throughput_rps": round(ms.size / rest["wall"], 1),
        }
    return out


def start_server(
    models: str, dataset: str, log: Any = None, env: dict[str, str] | None = None
) -> tuple[subprocess.Popen[bytes], str]:
    """``clp serve`` in a subprocess on free loopback ports, once it answers; (process, URL).

    Its stderr goes to ``log`` (default: this process's); ``env`` adds to its environment;
    it is stopped if it fails to start.
    """
    port, viser_port = free_port(), free_port()
    url = f"http://127.0.0.1:{port}/"
    cmd = [
        sys.executable, "-m", "server.cli", "serve", "--port", str(port),
        "--viser-port", str(viser_port), "--models", models, "--dataset", dataset,
        "--log-level", "warning",
    ]  # fmt: skip
    server = subprocess.Popen(
        cmd,
        cwd=REPO,
        env={**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})},
        stdout=subprocess.DEVNULL,
        stderr=log,
    )
    deadline = time.monotonic() + 180
    while True:
        try:
            if httpx.get(url + "api/health", timeout=2).json().get("status") == "ok":
                return server, url
        except (httpx.HTTPError, ValueError):
            pass
        if server.poll() is not None or time.monotonic() > deadline:
            stop_server(server)
            raise RuntimeError("the server did not start")
        time.sleep(0.3)


def stop_server(server: subprocess.Popen[bytes]) -> None:
    """Terminate, then kill if it has not exited within 20 s."""
    server.terminate()
    try:
        server.wait(20)
    except subprocess.TimeoutExpired:
        server.kill()
        server.wait(10)


def measure_on_a_server(
    args: argparse.Namespace, measure: Callable[[str, int, argparse.Namespace], dict[str, Any]]
) -> dict[str, Any]:
    """Train ``args.models`` from ``args.dataset`` if it is missing, start ``clp serve`` on
    it, and return ``measure(url, server pid, args)``; the server is stopped either way."""
    logging.getLogger("httpx").setLevel(logging.WARNING)
    from clp.model_io import model_set_exists
    from server.cli.commands.core import train_with_progress

    if not model_set_exists(args.models):
        train_with_progress(args.dataset, args.models)
    server, url = start_server(args.models, args.dataset)
    try:
        return measure(url, server.pid, args)
    finally:
        stop_server(server)


def run(args: argparse.Namespace) -> int:
    from clp.model_io import load_model_set, model_set_exists
    from server.cli.commands.core import train_with_progress

    if not model_set_exists(args.models):
        train_with_progress(args.dataset, args.models)
    # Room for --games browser games, whatever the default session limit.
    room = {"CLP_MAX_SESSIONS": str(max(args.games, Settings().max_sessions))}
    server, url = start_server(args.models, args.dataset, env=room)
    out: dict[str, Any] = {"cpus": os.cpu_count()}
    try:
        if not args.skip_rest:
            bodies = _trajectories(args.dataset)
            model_set = load_model_set(args.models)
            reference = {"before_ms": reference_ms(model_set, bodies)}
            runs = {"recognize": 0.0}
            if args.interval > 0:
                runs["recognize_paced"] = args.interval
            for key, interval in runs.items():
                load = _load(url, bodies, args.clients, args.requests, interval, server.pid)
                run_ = uvloop.run(load)
                ms = np.asarray(run_["latencies"]) * 1e3
                out[key] = {
                    "clients": args.clients,
                    "interval_s": interval,
                    "requests": int(ms.size),
                    "samples_per_request": 200,
                    "errors": run_["errors"],
                    "decided": run_["decided"],
                    "p50_ms": round(float(np.percentile(ms, 50)), 1),
                    "p90_ms": round(float(np.percentile(ms, 90)), 1),
                    "p99_ms": round(float(np.percentile(ms, 99)), 1),
                    "max_ms": round(float(ms.max()), 1),
                    "throughput_rps": round(ms.size / run_["wall"], 1),
                    "cpu_ms_per_request": {
                        k: round(1e3 * v / ms.size, 2) for k, v in run_["cpu"].items()
                    },
                }
            reference["after_ms"] = reference_ms(model_set, bodies)
            out["reference"] = {"cpu_ms_per_request": reference}
        if not args.skip_loop:
            clients = args.clients if args.loop_clients is None else args.loop_clients
            bodies = _trajectories(args.dataset)
            out["game_loop"] = _loop_run(
                url, args.dataset, args.seconds, args.games, clients, bodies, args.loop_interval
            )
    finally:
        stop_server(server)
    if args.single_process and not args.skip_loop:
        # The same run with every game a thread of the server process, for comparison.
        threads = {**room, "CLP_GAME_PROCESSES": "0"}
        server, url = start_server(args.models, args.dataset, env=threads)
        try:
            out["game_loop_single_process"] = _loop_run(
                url, args.dataset, args.seconds, args.games, clients, bodies, args.loop_interval
            )
        finally:
            stop_server(server)
    if args.json:
        print(json.dumps(out))
        return 0
    for key in ("recognize", "recognize_paced"):
        if key not in out:
            continue
        r = out[key]
        how = (
            "back to back"
            if r["interval_s"] == 0
            else f"each starting one every {r['interval_s']:g} s"
        )
        print(
            f"POST /api/recognize (2-s trajectory), {r['clients']} concurrent clients {how}, "
            f"{r['requests']} requests: p50 {r['p50_ms']} ms, p90 {r['p90_ms']} ms, "
            f"p99 {r['p99_ms']} ms, max {r['max_ms']} ms, {r['errors']} errors, "
            f"{r['decided']} decided, "
            f"{r['throughput_rps']} req/s (targets p50 ≤ 30 ms, p99 ≤ 100 ms)"
        )
        cpu = r["cpu_ms_per_request"]
        if cpu:
            print(
                f"  CPU per request: server process {cpu['server']} ms, recognition workers "
                f"{cpu['workers']} ms, load generator {cpu['client']} ms"
            )
    if "reference" in out:
        ref = out["reference"]["cpu_ms_per_request"]
        print(
            f"  reference (the same requests in one process, one at a time): "
            f"{ref['before_ms']} ms of CPU per request before, {ref['after_ms']} ms after"
        )
    for key, how in (("game_loop", "a process per game"), ("game_loop_single_process", "threads")):
        if key not in out:
            continue
        g = out[key]
        rest = g.get("rest")
        during = (
            f"while {g['rest_clients']} REST clients recognized ({rest['requests']} requests, "
            f"p50 {rest['p50_ms']} ms, {rest['errors']} errors)"
            if rest
            else "without REST load"
        )
        print(
            f"game loop ({how}), {g['games']} browser games, {g['seconds']:g} s {during}: "
            f"{g['replays']} replays, {g['cycles']} cycles; worst game {g['late_percent']:.2f} % "
            f"late (target ≤ 1 %), tick p99 {g['tick_ms_p99']:.2f} ms (≤ 5), max "
            f"{g['tick_ms_max']:.1f} ms (≤ 20), median p50 {g['tick_ms_p50']:.2f} ms; "
            f"{g['late_ticks']} late of {g['ticks']} ticks in all; viewers got "
            f"{g['viewer_messages']} messages ({g['viewer_mbytes']} MB), the slowest "
            f"{g['scene_messages_per_s_min']:g} a second"
        )
    return 0
