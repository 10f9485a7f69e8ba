"""The game's viser page as the browser tests drive it: open it, find and use its
controls (with the pointer or the keyboard), read its status, freeze its game.

Everything goes through :class:`tests.server.web.cdp.Browser` (headless Chromium over
the DevTools protocol).
"""

from __future__ import annotations

import json
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from server.viewer.camera import CameraPose
from tests.server.web.cdp import SHIFT, Browser

STATUS = "document.getElementById('clp-status')"
FRAMES_PER_S = (
    "new Promise(r => { let n = 0; const t0 = performance.now();"
    " function f() { n++; if (performance.now() - t0 < 1000) requestAnimationFrame(f);"
    " else r(n); } requestAnimationFrame(f); })"
)
#: The 3-D canvas (the largest; the signal plot is a canvas too): left, top, width, height.
CANVAS = (
    "(() => { const c = [...document.querySelectorAll('canvas')]"
    ".sort((a, b) => b.width * b.height - a.width * a.height)[0];"
    " const r = c.getBoundingClientRect(); return [r.left, r.top, r.width, r.height]; })()"
)
#: What a screen reader would say the focused element is: its label, else its
#: aria-label, else its text.
FOCUSED = (
    "(() => { const e = document.activeElement; if (!e || e === document.body) return null;"
    " const label = e.labels && e.labels.length ? e.labels[0].textContent : null;"
    " return (label || e.getAttribute('aria-label') || e.textContent || '').trim(); })()"
)


def open_game(browser: Browser, url: str, width: int = 1280, height: int = 720) -> None:
    """The viser page alone at ``width`` × ``height``, connected and rendering at a
    usable rate, viser's notice about software rendering closed."""
    browser.set_viewport(width, height)
    browser.goto(url.rstrip("/") + "/viser/")
    browser.wait_for(f"{STATUS} && {STATUS}.dataset.session", 120)
    deadline = time.monotonic() + 90  # the meshes arrive and compile first
    while browser.evaluate(FRAMES_PER_S) < 8 and time.monotonic() < deadline:
        pass
    # viser's notice about software rendering covers the scene's corner
    browser.evaluate(
        "[...document.querySelectorAll('.mantine-Notification-root button')]"
        ".forEach(b => b.click())"
    )


def status(browser: Browser) -> dict[str, str]:
    """The ``data-*`` facts of ``#clp-status``."""
    return browser.evaluate(f"Object.assign({{}}, {STATUS}.dataset)")


def choose(browser: Browser, shown: list[str], option: str) -> None:
    """Pick ``option`` of the dropdown now showing one of ``shown``, as a user would."""
    browser.evaluate(
        f"[...document.querySelectorAll('input')].find(i => {json.dumps(shown)}.includes(i.value))"
        ".click()"
    )
    browser.wait_for(
        f"[...document.querySelectorAll('[role=option]')]"
        f".some(o => o.textContent.trim() === {json.dumps(option)})"
    )
    browser.evaluate(
        f"[...document.querySelectorAll('[role=option]')]"
        f".find(o => o.textContent.trim() === {json.dumps(option)}).click()"
    )
    browser.wait_for(
        f"[...document.querySelectorAll('input')].some(i => i.value === {json.dumps(option)})"
    )


def click_button(browser: Browser, text: str) -> None:
    browser.evaluate(
        f"[...document.querySelectorAll('button')]"
        f".find(b => b.textContent.trim() === {json.dumps(text)}).click()"
    )


def tab_to(browser: Browser, name: str, backwards: bool = False, limit: int = 60) -> None:
    """Press Tab (Shift+Tab) until the focused control is called ``name``."""
    seen = []
    for _ in range(limit):
        browser.key("Tab", modifiers=SHIFT if backwards else 0)
        focused = browser.evaluate(FOCUSED)
        if focused == name:
            return
        seen.append(focused)
    raise AssertionError(f"Tab never reached {name!r}; it went through {seen}")


@dataclass(frozen=True)
class Control:
    """A control in Chromium's accessibility tree."""

    role: str
    name: str
    """Its accessible name, as a screen reader says it."""
    focusable: bool
    element: str
    """Its element: tag, ``#id`` and classes (``DOM.describeNode``)."""


def accessible_controls(browser: Browser) -> list[Control]:
    """Every control of the page, as Chromium's accessibility tree computes it
    (``Accessibility.getFullAXTree``)."""
    browser.call("Accessibility.enable")
    browser.call("DOM.enable")
    nodes = browser.call("Accessibility.getFullAXTree", timeout=60)["nodes"]
    roles = {"button", "combobox", "textbox", "spinbutton", "slider", "checkbox", "switch"}
    out = []
    for node in nodes:
        role = node.get("role", {}).get("value")
        if node.get("ignored") or role not in roles or "backendDOMNodeId" not in node:
            continue
        props = {p["name"]: p["value"].get("value") for p in node.get("properties", [])}
        described = browser.call("DOM.describeNode", backendNodeId=node["backendDOMNodeId"])
        attrs = described["node"].get("attributes", [])
        attr = dict(zip(attrs[::2], attrs[1::2], strict=True))
        element = described["node"]["nodeName"].lower()
        if attr.get("id"):
            element += f"#{attr['id']}"
        if attr.get("class"):
            element += "." + ".".join(attr["class"].split())
        name = str(node.get("name", {}).get("value") or "").strip()
        out.append(Control(role, name, bool(props.get("focusable")), element))
    return out


def project(pose: CameraPose, canvas: list[float], points: np.ndarray) -> np.ndarray:
    """Viewport pixels of scene points seen by a pinhole camera at ``pose`` (+z up)."""
    position = np.asarray(pose.position)
    forward = np.asarray(pose.look_at) - position
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    left, top, width, height = canvas
    tan = np.tan(np.radians(pose.fov_deg) / 2)
    d = np.atleast_2d(points) - position
    depth = d @ forward
    u = left + (1 + (d @ right) / (depth * tan * width / height)) * width / 2
    v = top + (1 - (d @ up) / (depth * tan)) * height / 2
    return np.stack([u, v], axis=1)


class Freeze:
    """Stop a session's game between two ticks (its loop waits) and publish its state
    then, so that a lagging software-rendered page catches up with one instant."""

    def __init__(self, session: Any) -> None:
        self.session = session
        self.release = threading.Event()

    def __enter__(self) -> Freeze:
        frozen = threading.Event()

        def hold() -> None:
            self.session._snapshot = self.session.game.snapshot()
            frozen.set()
            self.release.wait(60)

        self.session.post(hold)
        assert frozen.wait(10)
        return self

    def __exit__(self, *_: object) -> None:
        self.release.set()


def wait_until(condition: Any, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.001)
