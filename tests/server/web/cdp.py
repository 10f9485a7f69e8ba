"""A minimal headless-Chromium driver over the DevTools protocol (no browser download).

Starts ``/usr/bin/chromium --headless --remote-debugging-port=0`` with a fresh
profile, opens one page target and talks to it over its WebSocket with the
``websockets`` package: navigate, evaluate JavaScript, take screenshots.
"""

from __future__ import annotations

import base64
import itertools
import json
import multiprocessing
import shutil
import subprocess
import tempfile
import time
import urllib.request
from pathlib import Path
from typing import Any

from websockets.sync.client import connect

CHROMIUM = "/usr/bin/chromium"

#: DevTools' key descriptions: ``key`` → (``code``, Windows virtual key code, text typed).
KEYS: dict[str, tuple[str, int, str]] = {
    "Tab": ("Tab", 9, ""),
    "Enter": ("Enter", 13, "\r"),
    " ": ("Space", 32, " "),
    "Escape": ("Escape", 27, ""),
    "Backspace": ("Backspace", 8, ""),
    "ArrowUp": ("ArrowUp", 38, ""),
    "ArrowDown": ("ArrowDown", 40, ""),
    "ArrowLeft": ("ArrowLeft", 37, ""),
    "ArrowRight": ("ArrowRight", 39, ""),
    "Home": ("Home", 36, ""),
    "End": ("End", 35, ""),
}
SHIFT = 8  # DevTools' modifier bits
CTRL = 2


class Browser:
    """One headless Chromium with one page."""

    def __init__(self, width: int = 1400, height: int = 1000) -> None:
        self.profile = tempfile.mkdtemp(prefix="clp-chromium-")
        self.process = subprocess.Popen(
            [
                CHROMIUM,
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--disable-background-networking",
                "--disable-component-update",
                "--disable-sync",
                "--no-first-run",
                "--mute-audio",
                "--remote-debugging-address=127.0.0.1",
                "--remote-debugging-port=0",
                f"--user-data-dir={self.profile}",
                f"--window-size={width},{height}",
                "about:blank",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        self.port = self._devtools_port()
        page = next(t for t in self._targets() if t["type"] == "page")
        self.page_url = page["webSocketDebuggerUrl"]
        self.ws = connect(self.page_url, max_size=None, open_timeout=20)
        self._ids = itertools.count(1)
        self.call("Page.enable")
        self.call("Runtime.enable")

    def _devtools_port(self, timeout: float = 30.0) -> int:
        deadline = time.monotonic() + timeout
        port_file = Path(self.profile) / "DevToolsActivePort"
        while time.monotonic() < deadline:
            if port_file.is_file():
                text = port_file.read_text().split("\n")
                if text and text[0].strip().isdigit():
                    return int(text[0])
            if self.process.poll() is not None:
                raise RuntimeError(f"chromium exited: {self.process.stderr.read()[-2000:]}")
            time.sleep(0.1)
        raise TimeoutError("chromium did not open its DevTools port")

    def _targets(self) -> list[dict[str, Any]]:
        for _ in range(100):
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{self.port}/json/list") as r:
                    targets = json.load(r)
                if any(t["type"] == "page" for t in targets):
                    return targets
            except OSError:
                pass
            time.sleep(0.1)
        raise TimeoutError("chromium has no page target")

    def call(self, method: str, timeout: float = 30.0, **params: Any) -> dict[str, Any]:
        """Send a DevTools command and wait for its result (events are skipped)."""
        msg_id = next(self._ids)
        self.ws.send(json.dumps({"id": msg_id, "method": method, "params": params}))
        deadline = time.monotonic() + timeout
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise TimeoutError(f"{method} timed out")
            reply = json.loads(self.ws.recv(timeout=remaining))
            if reply.get("id") == msg_id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply.get("result", {})

    def set_viewport(self, width: int, height: int, mobile: bool = False) -> None:
        """Make the page's viewport exactly ``width`` × ``height`` CSS pixels (screenshots);
        ``mobile``: as a phone's (the page's ``<meta name=viewport>`` counts)."""
        self.call(
            "Emulation.setDeviceMetricsOverride",
            width=width,
            height=height,
            deviceScaleFactor=1,
            mobile=mobile,
        )

    def send(self, method: str, **params: Any) -> None:
        """Send a DevTools command without waiting for its result (:meth:`call` skips
        the reply when it comes)."""
        self.ws.send(json.dumps({"id": next(self._ids), "method": method, "params": params}))

    def mouse(
        self, kind: str, x: float, y: float, buttons: int = 1, wait: bool = True, **extra: Any
    ) -> None:
        """One ``Input.dispatchMouseEvent`` (``mousePressed``, ``mouseMoved``,
        ``mouseReleased``) at viewport pixel (x, y) with the left button; ``wait=False``
        sends it at once, as a real pointer does, without waiting for the page."""
        params = dict(
            type=kind,
            x=x,
            y=y,
            button="left",
            buttons=buttons,
            clickCount=1 if kind != "mouseMoved" else 0,
            **extra,
        )
        if wait:
            self.call("Input.dispatchMouseEvent", **params)
        else:
            self.send("Input.dispatchMouseEvent", **params)

    def pointer_path(
        self, points: Any, hz: float, modifiers: int = 0, timeout: float = 60.0
    ) -> list[float]:
        """Move the pressed pointer through ``points`` (viewport pixels, shape (n, 2)),
        one ``mouseMoved`` every 1/``hz`` seconds, as a hand moving a mouse does.

        The moves are sent by a process of their own over a second DevTools connection
        to the page, so that their timing does not depend on this process (a test's
        server shares its interpreter). Returns when each move was sent (s after the
        first).
        """
        context = multiprocessing.get_context("spawn")
        parent, child = context.Pipe()
        sender = context.Process(
            target=_send_pointer_path,
            args=(self.page_url, [tuple(map(float, p)) for p in points], hz, modifiers, child),
            daemon=True,
        )
        sender.start()
        try:
            if not parent.poll(timeout):
                raise TimeoutError("the pointer's moves were not sent in time")
            sent: list[float] = parent.recv()
        finally:
            sender.join(10)
            if sender.is_alive():
                sender.kill()
        return sent

    def key(
        self,
        key: str,
        modifiers: int = 0,
        commands: list[str] | None = None,
        repeat: int = 0,
        wait: bool = True,
    ) -> None:
        """Press and release one key with ``Input.dispatchKeyEvent``, as a keyboard does:
        ``key`` is a name of :data:`KEYS` or one printable character; ``commands`` are
        the editing commands the key runs (``["selectAll"]`` for Ctrl+A); ``repeat``
        auto-repeated key-downs are sent before the key-up (a key held down);
        ``wait=False`` sends the events at once, as a keyboard does, without waiting
        for the page to have handled them."""
        if key in KEYS:
            code, vk, text = KEYS[key]
        elif len(key) == 1:
            code = f"Key{key.upper()}" if key.isalpha() else f"Digit{key}" if key.isdigit() else ""
            vk, text = ord(key.upper()), key
        else:
            raise ValueError(f"unknown key {key!r}")
        down: dict[str, Any] = dict(
            type="keyDown" if text and not modifiers & CTRL else "rawKeyDown",
            key=key,
            code=code,
            windowsVirtualKeyCode=vk,
            modifiers=modifiers,
        )
        if text and not modifiers & CTRL:
            down.update(text=text, unmodifiedText=text)
        if commands:
            down["commands"] = commands
        dispatch = self.call if wait else self.send
        dispatch("Input.dispatchKeyEvent", **down)
        for _ in range(repeat):
            dispatch("Input.dispatchKeyEvent", **down, autoRepeat=True)
        dispatch(
            "Input.dispatchKeyEvent",
            type="keyUp",
            key=key,
            code=code,
            windowsVirtualKeyCode=vk,
            modifiers=modifiers,
        )

    def type_text(self, text: str) -> None:
        """Type ``text`` one key at a time."""
        for char in text:
            self.key(char)

    def goto(self, url: str) -> None:
        """Navigate (does not wait for the page to settle: viser pages never go idle)."""
        self.call("Page.navigate", url=url)

    def evaluate(self, expression: str) -> Any:
        """The JSON value of a JavaScript expression in the page."""
        result = self.call(
            "Runtime.evaluate", expression=expression, returnByValue=True, awaitPromise=True
        )
        if "exceptionDetails" in result:
            raise RuntimeError(f"{expression[:80]}…: {result['exceptionDetails']}")
        return result["result"].get("value")

    def wait_for(self, expression: str, timeout: float = 60.0, poll: float = 0.25) -> Any:
        """Poll until the expression is truthy; returns its value."""
        deadline = time.monotonic() + timeout
        last: Any = None
        while time.monotonic() < deadline:
            try:
                last = self.evaluate(expression)
            except RuntimeError:
                last = None
            if last:
                return last
            time.sleep(poll)
        raise TimeoutError(f"timed out waiting for {expression!r} (last value {last!r})")

    def screenshot(self, path: Path) -> Path:
        """Save a PNG of the viewport."""
        data = self.call("Page.captureScreenshot", format="png", timeout=60)["data"]
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(base64.b64decode(data))
        return path

    def close(self) -> None:
        """Stop Chromium and delete its profile."""
        try:
            self.ws.close()
        finally:
            self.process.terminate()
            try:
                self.process.wait(10)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(10)
            shutil.rmtree(self.profile, ignore_errors=True)


def _send_pointer_path(
    url: str, points: list[tuple[float, float]], hz: float, modifiers: int, out: Any
) -> None:
    """:meth:`Browser.pointer_path`'s process: connect, then one move every 1/hz s."""
    with connect(url, max_size=None, open_timeout=20) as ws:
        sent = []
        t0 = time.perf_counter()
        for k, (x, y) in enumerate(points):
            delay = t0 + k / hz - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            params = dict(
                type="mouseMoved",
                x=x,
                y=y,
                button="left",
                buttons=1,
                clickCount=0,
                modifiers=modifiers,
            )
            message = {"id": k + 1, "method": "Input.dispatchMouseEvent", "params": params}
            ws.send(json.dumps(message))
            sent.append(time.perf_counter() - t0)
        replies = 0
        deadline = time.monotonic() + 30
        while replies < len(points) and time.monotonic() < deadline:  # all handled
            if "id" in json.loads(ws.recv(timeout=max(0.1, deadline - time.monotonic()))):
                replies += 1
    out.send(sent)


def js_string(text: str) -> str:
    """A JavaScript string literal."""
    return json.dumps(text)
