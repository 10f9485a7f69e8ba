"""The game as a player sees it, in headless Chromium at 1280×720: screenshots of a
round (before, at the decision with the blink, during the counter action, the
summary) and the marker dragged with DevTools pointer events to each side of an object.

Screenshots go to ``artifacts/`` (not committed; ``docs/img/`` holds reduced copies).
"""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from server.settings import REPO, Settings
from server.viewer.camera import PRESETS, CameraPose
from server.viewer.nodes import MARKER_START
from server.web.live import LiveServer
from tests.server.web.cdp import CHROMIUM, Browser

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(
        not Path(CHROMIUM).exists(),
        reason=f"{CHROMIUM} is absent (apt-get install chromium)",
    ),
]

WIDTH, HEIGHT = 1280, 720
ARTIFACTS = REPO / "artifacts"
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
SHIFT = 8  # DevTools' modifier bit


def open_game(browser: Browser, live: LiveServer) -> None:
    """The viser page alone at 1280×720, connected and rendering at a usable rate."""
    browser.set_viewport(WIDTH, HEIGHT)
    browser.goto(live.url.rstrip("/") + "/viser/")
    browser.wait_for(f"{STATUS} && {STATUS}.dataset.session", 120)
    deadline = time.monotonic() + 90  # the meshes arrive and compile first
    while browser.evaluate(FRAMES_PER_S) < 8 and time.monotonic() < deadline:
        pass
    # viser's notice about software rendering covers the scene's corner
    browser.evaluate(
        "[...document.querySelectorAll('.mantine-Notification-root button')]"
        ".forEach(b => b.click())"
    )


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

    def __init__(self, session) -> None:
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


def wait_until(condition, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.001)


def test_a_round_as_the_player_sees_it(model_set, recognized_right):
    """Screenshots before, at the decision (the blink), during the counter action, after."""
    rec = recognized_right
    # Games as threads of the server: Freeze holds the game object between two ticks.
    settings = Settings(
        port=0, viser_port=0, max_sessions=2, recognize_workers=0, game_processes=False
    )
    with LiveServer(settings, model_set) as live:
        browser = Browser(WIDTH, HEIGHT)
        try:
            open_game(browser, live)
            (session,) = live.app.state.clp.sessions.sessions()
            robot = session.game.robot
            option = f"paper-protocol/{rec.name} · {rec.label}"
            browser.evaluate(
                "[...document.querySelectorAll('input')].find(i => i.value.includes('/test/'))"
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
            time.sleep(1.0)
            shots = [browser.screenshot(ARTIFACTS / "game-1-before.png")]
            click_button(browser, "Play")
            wait_until(lambda: robot.blinking and robot.eyelid_open < 0.3)
            with Freeze(session):  # the lids closed: the view has cut to iCub's face
                browser.wait_for(f"{STATUS}.dataset.blinking === 'true'", 30)
                time.sleep(1.5)
                shots.append(browser.screenshot(ARTIFACTS / "game-2-decision-blink.png"))
                assert browser.evaluate(f"{STATUS}.dataset.decision") == rec.label
            decided_at = robot.time
            wait_until(lambda: robot.phase != "acting" or robot.time > decided_at + 0.3)
            with Freeze(session):  # the counter action, from the actor's side
                assert robot.phase == "acting"
                choose(browser, list(PRESETS), "Actor's view")
                browser.wait_for(f"{STATUS}.dataset.robotPhase === 'acting'", 30)
                time.sleep(1.5)
                shots.append(browser.screenshot(ARTIFACTS / "game-3-counter-action.png"))
            browser.wait_for("document.getElementById('clp-summary').dataset.verdict", 60)
            time.sleep(1.0)
            summary = browser.evaluate(
                "Object.assign({}, document.getElementById('clp-summary').dataset)"
            )
            shots.append(browser.screenshot(ARTIFACTS / "game-4-summary.png"))
            assert summary["truth"] == summary["decision"] == rec.label
            assert summary["verdict"] == "right" and 0 < int(summary["percent"]) <= 100
            rows = browser.evaluate(
                "[...document.querySelectorAll('#clp-history tbody tr[data-index]')]"
                ".map(r => r.dataset.verdict)"
            )
            assert rows == ["right"]
            for shot in shots:
                assert shot.stat().st_size > 20_000
        finally:
            browser.close()


def _reach(start: np.ndarray, goal: np.ndarray, bend: np.ndarray, n: int = 30) -> np.ndarray:
    s = np.linspace(0.0, 1.0, n)[:, None]
    eased = 0.5 - 0.5 * np.cos(np.pi * s)  # bell-shaped speed, as a hand's
    return start + eased * (goal - start) + np.sin(np.pi * eased) * bend


def test_the_marker_dragged_to_each_side_of_an_object_is_recognized(model_set):
    """Pointer events draw a reach to each side of LO; 3 of 4 must be recognized."""
    settings = Settings(port=0, viser_port=0, max_sessions=2, recognize_workers=0)
    lo = np.array([0.0, -0.15, 0.0])
    goals = {a: model_set.goal(a, lo) for a in ("L", "R", "T", "B")}
    start = np.asarray(MARKER_START)
    # (camera, drag modifiers, sideways bend): L and R on the table's plane seen from
    # above (Shift), T and B on the vertical plane facing the side camera.
    plans = {
        "L": ("Top view", SHIFT, np.array([0.0, -0.05, 0.0])),
        "R": ("Top view", SHIFT, np.array([0.0, 0.05, 0.0])),
        "T": ("Side view", 0, np.array([0.0, 0.0, 0.06])),
        "B": ("Side view", 0, np.array([0.0, 0.0, -0.06])),
    }
    recognized: dict[str, str | None] = {}
    with LiveServer(settings, model_set) as live:
        browser = Browser(WIDTH, HEIGHT)
        try:
            open_game(browser, live)
            choose(browser, ["Mocap replay"], "Drag the marker")
            browser.wait_for(f"{STATUS}.dataset.actor === 'drag'")
            camera = "Overview"
            for action, (view, modifiers, bend) in plans.items():
                if view != camera:
                    choose(browser, [camera], view)
                    camera = view
                    time.sleep(2.0)
                canvas = browser.evaluate(CANVAS)
                path = project(PRESETS[view], canvas, _reach(start, goals[action], bend))
                before = int(browser.evaluate(f"{STATUS}.dataset.cycles"))
                browser.mouse("mouseMoved", *path[0], buttons=0)
                browser.mouse("mousePressed", *path[0], modifiers=modifiers)
                t0 = time.monotonic()
                for k, (x, y) in enumerate(path[1:], 1):  # ~1.5 s, as a reach
                    browser.mouse("mouseMoved", x, y, modifiers=modifiers, wait=False)
                    time.sleep(max(0.0, t0 + 0.05 * k - time.monotonic()))
                browser.mouse("mouseReleased", *path[-1], buttons=0, modifiers=modifiers)
                browser.wait_for(f"{STATUS}.dataset.cycles > {before}", 60)
                decisions = browser.evaluate(
                    "[...document.querySelectorAll('#clp-history tbody tr[data-index]')]"
                    f".filter(r => +r.dataset.index > {before})"
                    ".map(r => r.children[2].textContent)"
                )
                decided = [d for d in reversed(decisions) if d != "—"]
                recognized[action] = decided[0] if decided else None
                browser.screenshot(ARTIFACTS / f"drag-{action}.png")
                click_button(browser, "Marker back to start")
                time.sleep(1.5)
        finally:
            browser.close()
    right = [a for a, label in recognized.items() if label == f"{a}(LO)"]
    assert len(right) >= 3, recognized
