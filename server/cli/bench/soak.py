"""``clp bench soak``: clients connect, play and leave for minutes; memory and threads stay flat.

Starts ``clp serve`` in a subprocess on free loopback ports (scene on, the
default settings otherwise), then for ``--minutes`` runs a churn of clients,
each kind in its own threads:

* **API game clients** (``--api-clients``): open a session with
  :class:`server.client.GameClient`, play 1–3 test recordings over its
  WebSocket as fast as the server takes them (``clp client play --fast``),
  then leave in turn by closing the WebSocket, by dropping the TCP connection
  without a close frame, or by ``DELETE /api/sessions/{id}``. A 429 (every
  slot taken) is normal and counted;
* **viewers** (``--viewers``): a WebSocket to ``/viser`` through the app's
  proxy, as a browser opens it (which opens a browser game, or shows "the
  server is full"), reading the scene for 2–5 s (and at least until the page
  shows which), then closed cleanly or dropped in turn;
* **REST clients** (``--rest-clients``): a new connection each time for
  ``POST /api/recognize`` with a test recording, ``GET /api/health`` and
  ``GET /api/recordings``.

Every ``--sample-s`` it reads from ``/proc`` the server process's RSS,
threads and open file descriptors, the RSS and number of its descendant
processes (the recognition workers, multiprocessing's resource tracker) and
their CPU time, and the open sessions from ``/api/health``. When the churn
stops it waits until no session is open and takes a final sample.

The report compares, per metric, the median over the first ``--window-s``
after the ``--warmup-s`` warm-up with the median over the last
``--window-s`` (ratio, difference) and gives the least-squares slope per
minute over the post-warm-up samples. Verdict "no growth" when neither RSS
grew by 5 % and 20 MB between the windows, the threads, descriptors and
processes at the end (idle) and in the last window are within a small
allowance of the first window, and no session was left open; otherwise
"GROWTH" naming the metric. The verdict is computed, not asserted: the exit
code is 1 only when the run itself failed (an error: a 5xx, a refused
handshake other than a 429, an exception, an ``ERROR`` in the server's log,
the server dying).
"""

from __future__ import annotations

import argparse
import functools
import itertools
import json
import os
import re
import socket
import tempfile
import threading
import time
from collections import Counter
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from server.cli.bench import add_data_arguments
from server.cli.bench.server import (
    _camera_message,
    proc_stat,
    start_server,
    stop_server,
    viser_payload,
)
from server.game.process import GAME_NAME

#: Metrics sampled from /proc and /api/health, in report order.
METRICS = (
    "rss_mb",
    "children_rss_mb",
    "threads",
    "fds",
    "children",
    "game_processes",
    "sessions",
)
#: RSS growth between the windows below either of these is not growth.
RSS_GROWTH_RATIO = 1.05
RSS_GROWTH_MB = 20.0
#: How far above the first window's median the count may be at the end (idle)
#: and in the last window: a few threads of a pool, a few sockets in flight.
ALLOWANCE = {"threads": 4, "fds": 10, "children": 0}
#: Disconnect modes of the API clients and of the viewers, taken in turn.
API_LEAVES = ("close", "drop", "delete")
VIEWER_LEAVES = ("close", "drop")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--minutes", type=float, default=10.0, help="length of the churn")
    parser.add_argument("--sample-s", type=float, default=10.0, help="seconds between samples")
    parser.add_argument("--warmup-s", type=float, default=60.0, help="samples ignored at first")
    parser.add_argument(
        "--window-s", type=float, default=120.0, help="length of the first and last windows"
    )
    add_data_arguments(parser)
    parser.add_argument("--api-clients", type=int, default=2, help="threads of API game clients")
    parser.add_argument("--viewers", type=int, default=2, help="threads of /viser viewers")
    parser.add_argument("--rest-clients", type=int, default=1, help="threads of REST clients")
    parser.add_argument(
        "--pause-s", type=float, default=0.5, help="mean pause of a thread between two clients"
    )


# ---- the server's process tree ---------------------------------------------------------


def _status_kb(pid: int, key: str) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1])
    raise KeyError(key)


def descendants(pid: int) -> list[int]:
    """Every process below ``pid`` (children, their children, ...)."""
    parents: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                parent, _ = proc_stat(int(entry.name))
            except (OSError, IndexError, ValueError):
                continue  # gone meanwhile
            parents.setdefault(parent, []).append(int(entry.name))
    found, todo = [], [pid]
    while todo:
        for child in parents.get(todo.pop(), []):
            found.append(child)
            todo.append(child)
    return found


def thread_names(pid: int) -> dict[str, int]:
    """How many threads of ``pid`` carry each name (``/proc/<pid>/task/*/comm``)."""
    names: Counter[str] = Counter()
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            names[(task / "comm").read_text().strip()] += 1
        except OSError:
            continue
    return dict(sorted(names.items()))


def process_sample(pid: int) -> dict[str, Any]:
    """RSS (MB), threads, open descriptors and CPU seconds of ``pid``, and the RSS,
    number and CPU seconds of its descendant processes; game processes (one per open
    game, ``server.game.process.GAME_NAME``) are counted apart, as ``game_processes``."""
    children_rss = children_cpu = 0.0
    children = games = 0
    for child in descendants(pid):
        try:
            if Path(f"/proc/{child}/comm").read_text().strip() == GAME_NAME:
                games += 1
                children_cpu += proc_stat(child)[1]
                continue
            children_rss += _status_kb(child, "VmRSS") / 1024
            children_cpu += proc_stat(child)[1]
            children += 1
        except (OSError, KeyError, IndexError, ValueError):
            continue  # gone, or a zombie without VmRSS
    return {
        "rss_mb": round(_status_kb(pid, "VmRSS") / 1024, 1),
        "children_rss_mb": round(children_rss, 1),
        "threads": len(os.listdir(f"/proc/{pid}/task")),
        "fds": len(os.listdir(f"/proc/{pid}/fd")),
        "children": children,
        "game_processes": games,
        "cpu_s": round(proc_stat(pid)[1], 2),
        "children_cpu_s": round(children_cpu, 2),
        "thread_names": thread_names(pid),
    }


# ---- the report --------------------------------------------------------------------------


def slope_per_minute(t_s: Sequence[float], values: Sequence[float]) -> float:
    """Least-squares slope of ``values`` against time, per minute (0 with < 2 samples)."""
    if len(t_s) < 2 or np.ptp(np.asarray(t_s, dtype=float)) == 0:
        return 0.0
    return float(np.polyfit(np.asarray(t_s, dtype=float) / 60.0, values, 1)[0])


def analyse(
    samples: Sequence[dict[str, Any]],
    final: dict[str, Any],
    warmup_s: float,
    window_s: float,
) -> dict[str, Any]:
    """Per metric: the first and last windows' medians, ratio, difference, slope, final.

    ``samples`` are the churn's (each with ``t_s``); the windows are taken from
    those after ``warmup_s``, each ``window_s`` long but at most half of that
    span, so short runs still compare two disjoint windows.
    """
    post = [s for s in samples if s["t_s"] >= warmup_s] or list(samples[-1:])
    start, end = post[0]["t_s"], post[-1]["t_s"]
    window = min(window_s, (end - start) / 2)
    first = [s for s in post if s["t_s"] <= start + window]
    last = [s for s in post if s["t_s"] >= end - window]
    out: dict[str, Any] = {
        "windows_s": {
            "first": [first[0]["t_s"], first[-1]["t_s"]],
            "last": [last[0]["t_s"], last[-1]["t_s"]],
        },
        "samples_after_warmup": len(post),
    }
    for metric in METRICS:
        a = float(np.median([s[metric] for s in first]))
        b = float(np.median([s[metric] for s in last]))
        out[metric] = {
            "first": round(a, 2),
            "last": round(b, 2),
            "ratio": round(b / a, 4) if a else None,
            "diff": round(b - a, 2),
            "slope_per_min": round(
                slope_per_minute([s["t_s"] for s in post], [s[metric] for s in post]), 3
            ),
            "final": final[metric],
        }
    return out


def verdict(metrics: dict[str, Any], sessions_left: int) -> tuple[bool, list[str]]:
    """(no growth?, what grew): see the module's docstring for the rule."""
    grew = []
    for metric in ("rss_mb", "children_rss_mb"):
        m = metrics[metric]
        ratio = m["last"] / m["first"] if m["first"] else float("inf")
        if m["diff"] >= RSS_GROWTH_MB and ratio >= RSS_GROWTH_RATIO:
            grew.append(
                f"{metric} {m['first']:g} → {m['last']:g} MB (+{m['diff']:g} MB, "
                f"×{ratio:.3f}; {m['slope_per_min']:+g} MB/min)"
            )
    for metric, allowance in ALLOWANCE.items():
        m = metrics[metric]
        for where in ("final", "last"):
            if m[where] > m["first"] + allowance:
                grew.append(
                    f"{metric} {where} {m[where]:g} > first window {m['first']:g} + {allowance}"
                )
    if sessions_left:
        grew.append(f"{sessions_left} sessions left open")
    if metrics["game_processes"]["final"]:
        grew.append(f"{metrics['game_processes']['final']:g} game processes left after the games")
    return not grew, grew


# ---- the clients ---------------------------------------------------------------------------


class Tally:
    """Counts and errors of the client threads (thread-safe)."""

    def __init__(self, max_kept: int = 20) -> None:
        self.counts: Counter[str] = Counter()
        self.errors = 0
        self.error_messages: list[str] = []
        self.max_kept = max_kept
        self._lock = threading.Lock()

    def add(self, key: str, n: int = 1) -> None:
        with self._lock:
            self.counts[key] += n

    def error(self, message: str) -> None:
        with self._lock:
            self.errors += 1
            if len(self.error_messages) < self.max_kept:
                self.error_messages.append(message)


def _pause(rng: np.random.Generator, stop: threading.Event, mean_s: float) -> None:
    stop.wait(rng.uniform(0.5, 1.5) * mean_s)


def _drop(sock: socket.socket) -> None:
    """End a TCP connection without a WebSocket close frame (reset, as a dead network)."""
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, b"\x01\x00\x00\x00\x00\x00\x00\x00")
        sock.shutdown(socket.SHUT_RDWR)
    except OSError:
        pass
    sock.close()


def _refused(exc: Exception) -> bool:
    """Whether opening a session failed only because every slot was taken (a 429).

    :class:`~server.client.GameClient` raises the server's message, "the server
    is full: ...", as a RuntimeError (an HTTPStatusError in older versions).
    """
    if isinstance(exc, httpx.HTTPStatusError):
        return exc.response.status_code == 429
    return isinstance(exc, RuntimeError) and str(exc).startswith("the server is full")


def _api_clients(
    url: str,
    recordings: Sequence[Any],
    turn: Callable[[], int],
    rng: np.random.Generator,
    stop: threading.Event,
    pause_s: float,
    tally: Tally,
) -> None:
    """API game clients one after another until ``stop``."""
    from server.client import GameClient

    while not stop.is_set():
        try:
            client = GameClient(url, timeout=30)
        except Exception as exc:
            if _refused(exc):
                tally.add("api_full")
            else:
                tally.error(f"api client opening: {type(exc).__name__}: {exc}")
            _pause(rng, stop, pause_s)
            continue
        tally.add("api_sessions")
        leave = API_LEAVES[turn() % len(API_LEAVES)]
        try:
            for k in rng.choice(len(recordings), size=int(rng.integers(1, 4)), replace=False):
                client.play(recordings[int(k)], realtime=False)
                tally.add("api_plays")
            if leave == "delete":
                r = client.http.delete(f"/api/sessions/{client.session_id}")
                if r.status_code != 204:
                    tally.error(f"DELETE /api/sessions/{{id}}: {r.status_code} {r.text}")
                client.close()
            elif leave == "drop":
                _drop(client.ws.socket)
                client.http.close()
            else:
                client.close()
            tally.add(f"api_leave_{leave}")
        except Exception as exc:
            tally.error(f"api client {client.session_id}: {type(exc).__name__}: {exc}")
            _drop(client.ws.socket)
            client.http.close()
        _pause(rng, stop, pause_s)


def _viewers(
    url: str,
    turn: Callable[[], int],
    rng: np.random.Generator,
    stop: threading.Event,
    pause_s: float,
    tally: Tally,
) -> None:
    """Viewers through the /viser proxy, one after another, each reading 2–5 s."""
    import viser
    from websockets.sync.client import connect
    from websockets.typing import Subprotocol

    ws_url = url.replace("http://", "ws://") + "viser"
    protocol = Subprotocol(f"viser-v{viser.__version__}")
    while not stop.is_set():
        try:
            ws = connect(ws_url, subprotocols=[protocol], max_size=None, open_timeout=30)
        except Exception as exc:
            tally.error(f"viewer handshake: {type(exc).__name__}: {exc}")
            _pause(rng, stop, pause_s)
            continue
        tally.add("viewers")
        leave = VIEWER_LEAVES[turn() % len(VIEWER_LEAVES)]
        outcome = "viewer_no_session"
        try:
            ws.send(_camera_message())
            opened = time.monotonic()
            deadline = opened + rng.uniform(2.0, 5.0)
            # At least until the page shows a game or "full" (the first view of a
            # fresh server builds the scene's meshes), at most 30 s.
            while (left := deadline - time.monotonic()) > 0 or (
                outcome == "viewer_no_session" and time.monotonic() < opened + 30
            ):
                try:
                    message = ws.recv(timeout=min(max(left, 0.1), 0.5))
                except TimeoutError:
                    continue
                raw = message if isinstance(message, bytes) else message.encode()
                tally.add("viewer_messages")
                tally.add("viewer_bytes", len(raw))
                if outcome == "viewer_no_session":
                    raw = viser_payload(raw)
                    if re.search(rb'data-session="[A-Za-z0-9_-]+"', raw):
                        outcome = "viewer_sessions"
                    elif b"the server is full" in raw:
                        outcome = "viewer_full"
            if leave == "drop":
                _drop(ws.socket)
            else:
                ws.close()
            tally.add(outcome)
            tally.add(f"viewer_leave_{leave}")
        except Exception as exc:
            tally.error(f"viewer: {type(exc).__name__}: {exc}")
            _drop(ws.socket)
        _pause(rng, stop, pause_s)


def _recognize_bodies(recordings: Sequence[Any]) -> list[bytes]:
    """``POST /api/recognize`` bodies of whole test recordings."""
    return [
        json.dumps(
            {
                "t": rec.t.tolist(),
                "wrist": [None if np.isnan(w).any() else w.tolist() for w in rec.wrist],
                "objects": {o: rec.object_position(o).tolist() for o in ("LO", "RO")},
            }
        ).encode()
        for rec in recordings
    ]


def _rest_clients(
    url: str,
    bodies: Sequence[bytes],
    rng: np.random.Generator,
    stop: threading.Event,
    pause_s: float,
    tally: Tally,
) -> None:
    """REST clients, each on a new connection: recognize, health, recordings."""
    while not stop.is_set():
        tally.add("rest_clients")
        try:
            with httpx.Client(base_url=url, timeout=60) as http:
                body = bodies[int(rng.integers(len(bodies)))]
                requests = (
                    ("POST /api/recognize", b'{"labels":'),
                    ("GET /api/health", b'{"status":"ok"'),
                    ("GET /api/recordings", b"["),
                )
                for what, starts in requests:
                    method, path = what.split()
                    headers = {"Content-Type": "application/json"}
                    content = body if method == "POST" else None
                    r = http.request(method, path, content=content, headers=headers)
                    if r.status_code != 200 or not r.content.lstrip().startswith(starts):
                        tally.error(f"{what}: {r.status_code} {r.text[:200]}")
                    tally.add(f"rest {what}")
        except Exception as exc:
            tally.error(f"rest client: {type(exc).__name__}: {exc}")
        _pause(rng, stop, pause_s)


# ---- the run -------------------------------------------------------------------------------


def _sessions_open(http: httpx.Client) -> int:
    return int(http.get("/api/health").json()["sessions"])


def soak(
    url: str,
    pid: int,
    dataset: str,
    seconds: float,
    sample_s: float,
    api_clients: int = 2,
    viewers: int = 2,
    rest_clients: int = 1,
    pause_s: float = 0.5,
    drain_s: float = 60.0,
    seed: int = 0,
    alive: Callable[[], bool] = lambda: True,
) -> dict[str, Any]:
    """Churn clients against the server at ``url`` (process ``pid``) for ``seconds``.

    Returns the samples (every ``sample_s`` during the churn), the final sample
    (once no session is open, or ``drain_s`` after the churn stopped), the
    counts of the clients and the errors. ``alive()`` false stops the run
    early (the server died): an error.
    """
    from server.client import expand_paths, load_recording

    recordings = [load_recording(p) for p in expand_paths([dataset])]
    bodies = _recognize_bodies(recordings)
    tally = Tally()
    stop = threading.Event()
    turns = {"api": itertools.count(), "viewer": itertools.count()}
    turn_lock = threading.Lock()

    def turn(kind: str) -> int:
        with turn_lock:
            return next(turns[kind])

    rngs = iter(np.random.default_rng(seed).spawn(api_clients + viewers + rest_clients))
    threads = [
        threading.Thread(
            target=_api_clients,
            args=(
                url,
                recordings,
                functools.partial(turn, "api"),
                next(rngs),
                stop,
                pause_s,
                tally,
            ),
            name=f"api-{k}",
        )
        for k in range(api_clients)
    ]
    threads += [
        threading.Thread(
            target=_viewers,
            args=(url, functools.partial(turn, "viewer"), next(rngs), stop, pause_s, tally),
            name=f"viewer-{k}",
        )
        for k in range(viewers)
    ]
    threads += [
        threading.Thread(
            target=_rest_clients,
            args=(url, bodies, next(rngs), stop, pause_s, tally),
            name=f"rest-{k}",
        )
        for k in range(rest_clients)
    ]
    http = httpx.Client(base_url=url, timeout=30)
    samples: list[dict[str, Any]] = []
    cpu_before: tuple[float, float, float] | None = None

    def sample(t0: float) -> dict[str, Any]:
        nonlocal cpu_before
        s = {"t_s": round(time.monotonic() - t0, 1), **process_sample(pid)}
        s["sessions"] = _sessions_open(http)
        s["load1"] = round(os.getloadavg()[0], 2)
        own = os.times()
        now = (time.monotonic(), s["cpu_s"] + s["children_cpu_s"], own.user + own.system)
        if cpu_before is not None:  # cores busy since the previous sample
            dt = now[0] - cpu_before[0]
            s["server_cores"] = round((now[1] - cpu_before[1]) / dt, 2)
            s["client_cores"] = round((now[2] - cpu_before[2]) / dt, 2)
        cpu_before = now
        return s

    load_start = os.getloadavg()
    t0 = time.monotonic()
    try:
        samples.append(sample(t0))
        for thread in threads:
            thread.start()
        for k in itertools.count(1):
            due = min(t0 + k * sample_s, t0 + seconds)
            if stop.wait(max(0.0, due - time.monotonic())) or not alive():
                break
            if k * sample_s > seconds + 1e-6:
                break
            samples.append(sample(t0))
    finally:
        stop.set()
        for thread in threads:
            thread.join(120)
    load_end = os.getloadavg()
    churn_s = time.monotonic() - t0
    if not alive():
        tally.error("the server died during the run")
    deadline = time.monotonic() + drain_s
    sessions = _sessions_open(http)
    while sessions and time.monotonic() < deadline:
        time.sleep(0.5)
        sessions = _sessions_open(http)
    drain = time.monotonic() - t0 - churn_s
    time.sleep(min(sample_s, 5.0))  # let closed sessions' threads finish
    final = sample(t0)
    http.close()
    counts = dict(sorted(tally.counts.items()))
    return {
        "seconds": round(churn_s, 1),
        "drain_s": round(drain, 1),
        "sample_s": sample_s,
        "clients": {"api": api_clients, "viewers": viewers, "rest": rest_clients},
        "pause_s": pause_s,
        "load_average": {"start": list(load_start), "end": list(load_end)},
        "samples": samples,
        "final": final,
        "counts": counts,
        "errors": tally.errors,
        "error_messages": tally.error_messages,
        "sessions_left": final["sessions"],
        "stuck_threads": [t.name for t in threads if t.is_alive()],
    }


def _left_behind(pids: Sequence[int], timeout: float = 10.0) -> list[int]:
    """The processes of ``pids`` still running after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while True:
        running = []
        for pid in pids:
            try:
                state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
            except OSError:
                continue
            if state != "Z":
                running.append(pid)
        if not running or time.monotonic() > deadline:
            return running
        time.sleep(0.2)


def run(args: argparse.Namespace) -> int:
    from clp.model_io import model_set_exists
    from server.cli.commands.core import train_with_progress

    if not model_set_exists(args.models):
        train_with_progress(args.dataset, args.models)
    with tempfile.TemporaryFile() as log:
        server, url = start_server(args.models, args.dataset, log)
        try:
            out = soak(
                url,
                server.pid,
                args.dataset,
                seconds=60.0 * args.minutes,
                sample_s=args.sample_s,
                api_clients=args.api_clients,
                viewers=args.viewers,
                rest_clients=args.rest_clients,
                pause_s=args.pause_s,
                alive=lambda: server.poll() is None,
            )
            processes = [server.pid, *descendants(server.pid)]
        finally:
            stop_server(server)
        log.seek(0)
        log_lines = log.read().decode(errors="replace").splitlines()
    out["server_pid"] = server.pid
    out["processes_left"] = _left_behind(processes)
    out["cpus"] = os.cpu_count()
    logged = Counter(m.group(1) for line in log_lines if (m := re.search(r" ([A-Z]+) ", line)))
    out["server_log"] = {
        "warnings": logged["WARNING"],
        "errors": logged["ERROR"] + logged["CRITICAL"],
        "python_warnings": sum(bool(re.search(r"\w+Warning: ", line)) for line in log_lines),
        "tail": log_lines[-20:],
    }
    out["errors"] += out["server_log"]["errors"]
    out["warmup_s"], out["window_s"] = args.warmup_s, args.window_s
    out["metrics"] = analyse(out["samples"], out["final"], args.warmup_s, args.window_s)
    ok, grew = verdict(out["metrics"], out["sessions_left"])
    out["growth"] = grew
    out["verdict"] = "no growth" if ok else "GROWTH: " + "; ".join(grew)
    if args.json:
        print(json.dumps(out))
    else:
        _print_report(out)
    return 1 if out["errors"] or out["stuck_threads"] or out["processes_left"] else 0


def _print_report(out: dict[str, Any]) -> None:
    print(
        f"soak: {out['seconds']:g} s of churn ({out['clients']['api']} API game clients, "
        f"{out['clients']['viewers']} viewers, {out['clients']['rest']} REST clients at a time; "
        f"load average {out['load_average']['start'][0]:.2f} → "
        f"{out['load_average']['end'][0]:.2f})"
    )
    print(
        "   t s  RSS MB  workers MB  threads  fds  procs  games  sessions  server cores"
        "  client cores"
    )
    for s in [*out["samples"], out["final"]]:
        print(
            f"{s['t_s']:6.0f}  {s['rss_mb']:6.1f}  {s['children_rss_mb']:10.1f}  "
            f"{s['threads']:7d}  {s['fds']:3d}  {s['children']:5d}  {s['game_processes']:5d}  "
            f"{s['sessions']:8d}  "
            f"{s.get('server_cores', float('nan')):12.2f}  "
            f"{s.get('client_cores', float('nan')):12.2f}"
        )
    m = out["metrics"]
    print(
        f"after the {out['warmup_s']:g}-s warm-up: first window {m['windows_s']['first']} s, "
        f"last window {m['windows_s']['last']} s (medians)"
    )
    for metric in METRICS:
        r = m[metric]
        ratio = "—" if r["ratio"] is None else f"×{r['ratio']:.3f}"
        print(
            f"  {metric:16s} {r['first']:8g} → {r['last']:8g}  {ratio:>7s}  "
            f"{r['diff']:+8g}  slope {r['slope_per_min']:+.3f}/min  final {r['final']:g}"
        )
    print("clients: " + ", ".join(f"{k} {v}" for k, v in out["counts"].items()))
    print(
        f"errors: {out['errors']}; sessions left: {out['sessions_left']} "
        f"(drained in {out['drain_s']:g} s); server log: {out['server_log']['warnings']} "
        f"warnings, {out['server_log']['errors']} errors, "
        f"{out['server_log']['python_warnings']} Python warnings; processes left: "
        f"{out['processes_left'] or 'none'}"
    )
    for message in out["error_messages"]:
        print(f"  error: {message}")
    print(f"verdict: {out['verdict']}")
