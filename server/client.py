"""The headless client: play recordings against a running game server.

It opens one API session (``POST /api/sessions``) and its WebSocket, which
carries the cookies that request got (behind a reverse proxy, the cookie that
keeps a player on one instance, ``docs/deploy.md``). For every recording it
sends over the WebSocket a ``start`` (name, label, object positions), the
wrist samples with the recording's own time stamps, and an ``end``; it
collects the game's events until ``ready`` and reports what the robot decided
and did. In real time the samples are paced by their time stamps; ``fast``
streams them as fast as the server accepts them.

The server feeds exactly these samples to the same causal recognizer that
``clp evaluate`` runs, so over a data set's test split the client's success
rate equals the evaluation's.
"""

from __future__ import annotations

import json
import queue
import threading
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import numpy as np
from websockets.sync.client import connect

from clp.recordings import MANIFEST, Recording, read_recording
from server.game.catalogue import label_from_name
from server.game.events import Closed, CycleEnded, Error, GameEvent, Ready, Restarted, parse_event
from server.game.messages import ClientMessage, End, Sample, Start


@dataclass(frozen=True)
class PlayResult:
    """What happened when one recording was played."""

    name: str
    truth: str | None
    decision: str | None
    decision_t: float | None
    fraction: float | None
    late: bool
    """Decided only after the reach had ended (not right)."""
    correct: bool
    blinked: bool
    counter_action: str | None
    arm: str | None
    reach_error: float | None
    reach_time: float | None
    wall_s: float
    """Seconds the play took."""
    events: dict[str, int] = field(default_factory=dict)
    """How many events of each type arrived."""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return dict(self.__dict__)

    def describe(self) -> str:
        """One line for a person."""
        if self.decision is None:
            did = "iCub stayed undecided and did nothing"
        else:
            when = f"t = {self.decision_t:.2f} s" if self.decision_t is not None else "?"
            if self.fraction is not None:
                when += f", {100 * self.fraction:.0f} % into the movement"
            did = f"iCub decided {self.decision} ({when})"
            if self.blinked:
                did += f", blinked and countered with {self.counter_action} ({self.arm} arm)"
                if self.reach_error is not None:
                    did += f", hand {100 * self.reach_error:.1f} cm from its goal"
                if self.reach_time is not None:
                    did += f" after {self.reach_time:.2f} s"
        verdict = (
            "right"
            if self.correct
            else "undecided"
            if self.decision is None
            else "late"
            if self.late
            else "wrong"
        )
        truth = self.truth or "unlabelled"
        return f"{self.name} [{truth}]: {did} — {verdict}"


def summary(results: Sequence[PlayResult]) -> dict[str, Any]:
    """Counts and rates over played recordings (``--json``)."""
    n = len(results)
    right = sum(r.correct for r in results)
    undecided = sum(r.decision is None for r in results)
    late = sum(r.late for r in results)
    fractions = [r.fraction for r in results if r.fraction is not None]
    return {
        "n": n,
        "right": right,
        "wrong": n - right - undecided - late,
        "late": late,
        "undecided": undecided,
        "success_rate": right / max(n, 1),
        "mean_decision_fraction": float(np.mean(fractions)) if fractions else None,
        "results": [r.to_dict() for r in results],
    }


def label_of(path: Path) -> tuple[str | None, str | None]:
    """(action, object) of a recording file: from the manifest of a data set holding it,
    else from a protocol-style file name, else (None, None)."""
    path = Path(path).resolve()
    for folder in path.parents:
        manifest = folder / MANIFEST
        if manifest.is_file():
            try:
                doc = json.loads(manifest.read_text(encoding="utf-8"))
                rel = path.relative_to(folder).as_posix()
                for entry in doc.get("recordings", []):
                    if entry.get("file") == rel:
                        return entry.get("action"), entry.get("object")
            except (OSError, ValueError, AttributeError):
                pass
            break
    return label_from_name(path.stem)


def load_recording(path: Path) -> Recording:
    """Read a recording CSV with its label (see :func:`label_of`)."""
    path = Path(path)
    action, obj = label_of(path)
    name = path.stem
    manifest_dir = next((p for p in path.resolve().parents if (p / MANIFEST).is_file()), None)
    if manifest_dir is not None:
        name = path.resolve().relative_to(manifest_dir).with_suffix("").as_posix()
    return read_recording(path, action=action, object=obj, name=name)


def expand_paths(paths: Iterable[str | Path]) -> list[Path]:
    """Files as given; a data-set folder stands for its test recordings (manifest order)."""
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            manifest = p / MANIFEST
            if not manifest.is_file():
                raise ValueError(f"{p} is a folder without a {MANIFEST}")
            doc = json.loads(manifest.read_text(encoding="utf-8"))
            out += [p / e["file"] for e in doc["recordings"] if e.get("split") == "test"]
        else:
            out.append(p)
    return out


class GameClient:
    """One API session on a game server, played through its WebSocket.

    Args:
        server: base URL, e.g. ``http://127.0.0.1:8000``.
        threshold: Υ for the session (default: the server's).
        events_every: ask for the state every n samples.
        timeout: seconds to wait for the server at each step.
    """

    def __init__(
        self,
        server: str,
        threshold: float | None = None,
        events_every: int = 25,
        timeout: float = 60.0,
    ) -> None:
        self.base = server.rstrip("/")
        self.timeout = timeout
        self.http = httpx.Client(base_url=self.base, timeout=timeout)
        body: dict[str, Any] = {"events_every": events_every}
        if threshold is not None:
            body["threshold"] = threshold
        r = self.http.post("/api/sessions", json=body)
        if r.status_code in (429, 503):
            raise RuntimeError(r.json().get("detail", "the server is full"))
        r.raise_for_status()
        self.session_id: str = r.json()["id"]
        path = f"/api/sessions/{self.session_id}/ws"
        # The cookies the server set (a reverse proxy's stickiness cookie among them) go
        # with the WebSocket too, so that it reaches the instance holding the session.
        cookie = self.http.build_request("GET", path).headers.get("cookie")
        ws_url = self.base.replace("http://", "ws://").replace("https://", "wss://")
        self.ws = connect(
            f"{ws_url}{path}",
            open_timeout=timeout,
            max_size=None,
            additional_headers=None if cookie is None else {"Cookie": cookie},
        )
        self._events: queue.Queue[GameEvent | None] = queue.Queue()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        try:
            for message in self.ws:
                self._events.put(parse_event(message))
        except Exception:  # the connection closed
            pass
        finally:
            self._events.put(None)

    def play(self, recording: Recording, realtime: bool = True) -> PlayResult:
        """Stream one recording and wait until the robot is back at rest."""
        lo, ro = (tuple(recording.object_position(o).tolist()) for o in ("LO", "RO"))
        label = recording.label if recording.action is not None else None
        t_start = time.perf_counter()
        self._send(Start(name=recording.name, label=label, objects={"LO": lo, "RO": ro}))
        t0 = float(recording.t[0])
        for t, w in zip(recording.t.tolist(), recording.wrist, strict=True):
            if realtime:
                wait = t_start + (t - t0) - time.perf_counter()
                if wait > 0:
                    time.sleep(wait)
            self._send(Sample(t=t, wrist=None if np.isnan(w).any() else tuple(w.tolist())))
        self._send(End(realtime=realtime))
        counts: dict[str, int] = {}
        cycle: CycleEnded | None = None
        errors: list[str] = []
        restarted = False
        while True:
            try:
                event = self._events.get(timeout=self.timeout)
            except queue.Empty:
                raise TimeoutError(f"{recording.name}: no answer from the server") from None
            if event is None:
                raise ConnectionError(f"{recording.name}: the server closed the connection")
            counts[event.type] = counts.get(event.type, 0) + 1
            if isinstance(event, CycleEnded):
                cycle = event
            elif isinstance(event, Error):
                errors.append(event.message)
            elif isinstance(event, Closed):
                raise ConnectionError(f"session closed: {event.reason}")
            elif isinstance(event, Restarted):
                restarted = True
            elif isinstance(event, Ready):
                break
        if restarted:  # the samples went partly to the old game, partly to the new one
            raise RuntimeError(f"{recording.name}: {errors[-1] if errors else 'restarted'}")
        if cycle is None:
            raise RuntimeError(f"{recording.name}: the server reported no cycle ({errors})")
        return PlayResult(
            name=recording.name,
            truth=cycle.truth,
            decision=cycle.decision,
            decision_t=cycle.decision_t,
            fraction=cycle.fraction,
            late=cycle.late,
            correct=cycle.correct,
            blinked=cycle.blinked,
            counter_action=cycle.counter_action,
            arm=cycle.arm,
            reach_error=cycle.reach_error,
            reach_time=cycle.reach_time,
            wall_s=time.perf_counter() - t_start,
            events=counts,
        )

    def _send(self, message: ClientMessage) -> None:
        self.ws.send(json.dumps(message.to_wire(), separators=(",", ":")))

    def close(self) -> None:
        """Close the WebSocket (the server then closes the session)."""
        try:
            self.ws.close()
        finally:
            self.http.close()

    def __enter__(self) -> GameClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
