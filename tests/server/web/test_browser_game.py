"""The game as a player sees it, in headless Chromium: at 1280×720, screenshots of a
round (before, at the decision with the blink, during the counter action, the
summary) and the marker dragged with DevTools pointer events to each side of an
object; on a phone (420×860), the landing page with the scene, the panel and a round.

Screenshots go to ``artifacts/`` (not committed; ``docs/img/`` holds reduced copies).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from server.settings import REPO, Settings
from server.viewer.camera import OVERVIEW, PRESETS, fit_to_aspect
from server.viewer.nodes import MARKER_START
from server.web.live import LiveServer
from tests.server.web.cdp import CHROMIUM, SHIFT, Browser
from tests.server.web.game_page import (
    CANVAS,
    FRAMES_PER_S,
    STATUS,
    Freeze,
    choose,
    click_button,
    open_game,
    project,
    wait_until,
)

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(
        not Path(CHROMIUM).exists(),
        reason=f"{CHROMIUM} is absent (apt-get install chromium)",
    ),
]

WIDTH, HEIGHT = 1280, 720
ARTIFACTS = REPO / "artifacts"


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
            open_game(browser, live.url, WIDTH, HEIGHT)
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


#: How often the test's pointer reports its position while it draws a reach (Hz).
POINTER_HZ = 100
#: How long a drawn reach lasts (s).
REACH_S = 1.2
#: Waits for the page to have drawn two frames.
NEXT_FRAMES = "new Promise(r => requestAnimationFrame(() => requestAnimationFrame(() => r(true))))"
#: Counts, in the page, the pointer moves Chromium delivers and the samples they carry
#: (it merges the moves of one frame into one event, ``getCoalescedEvents``).
COUNT_POINTER_MOVES = """(() => {
  window.__moves = {events: 0, samples: 0};
  if (!window.__counting) {
    window.__counting = true;
    addEventListener('pointermove', e => {
      window.__moves.events++;
      window.__moves.samples += e.getCoalescedEvents ? e.getCoalescedEvents().length : 1;
    }, {capture: true});
  }
})()"""


def minimum_jerk(start: np.ndarray, goal: np.ndarray, bend: np.ndarray, n: int) -> np.ndarray:
    """``n`` points of a reach from ``start`` to ``goal``, evenly spaced in time: the
    minimum-jerk profile ``s = 10τ³ − 15τ⁴ + 6τ⁵`` (a hand's bell-shaped speed),
    bowed sideways by ``bend`` at its middle; shape (n, 3)."""
    tau = np.linspace(0.0, 1.0, n)[:, None]
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    return start + s * (goal - start) + np.sin(np.pi * s) * bend


def test_the_marker_dragged_to_each_side_of_an_object_is_recognized(model_set):
    """Pointer events draw a minimum-jerk reach to each side of LO, one move every 10 ms;
    3 of 4 must be recognized."""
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
    n = round(REACH_S * POINTER_HZ) + 1
    recognized: dict[str, str | None] = {}
    counts: dict[str, dict[str, int]] = {}
    with LiveServer(settings, model_set) as live:
        browser = Browser(WIDTH, HEIGHT)
        try:
            open_game(browser, live.url, WIDTH, HEIGHT)
            (view,) = live.app.state.clp.scene.views()
            choose(browser, ["Mocap replay"], "Drag the marker")
            browser.wait_for(f"{STATUS}.dataset.actor === 'drag'")
            wait_until(lambda: view._drag is not None, 10)
            moves: list[float] = []
            drag, move = view._drag, view._drag.move
            drag.move = lambda p: (moves.append(time.monotonic()), move(p))  # counted
            reported: list[np.ndarray] = []  # where the page says its camera is
            view.client.camera.on_update(lambda c: reported.append(np.array(c.position)))
            camera = "Overview"
            for action, (preset, modifiers, bend) in plans.items():
                canvas = browser.evaluate(CANVAS)
                pose = fit_to_aspect(PRESETS[preset], canvas[2] / canvas[3])
                if preset != camera:
                    reported.clear()
                    choose(browser, [camera], preset)
                    camera = preset
                    wait_until(  # the page has moved its camera there
                        lambda pose=pose: any(
                            np.allclose(p, pose.position, atol=1e-3) for p in reported
                        ),
                        60,
                    )
                    time.sleep(1.0)
                path = project(pose, canvas, minimum_jerk(start, goals[action], bend, n))
                before = int(browser.evaluate(f"{STATUS}.dataset.cycles"))
                # the pointer rests on the marker first, as a hand does before it grabs
                browser.mouse("mouseMoved", *path[0], buttons=0)
                browser.evaluate(NEXT_FRAMES)
                browser.mouse("mousePressed", *path[0], modifiers=modifiers)
                browser.evaluate(COUNT_POINTER_MOVES)
                moves.clear()
                sent = np.array(browser.pointer_path(path[1:], POINTER_HZ, modifiers))
                browser.mouse("mouseReleased", *path[-1], buttons=0, modifiers=modifiers)
                try:
                    wait_until(lambda: len(moves) > 0, 30)
                except AssertionError:
                    raise AssertionError(f"the press at {path[0]} missed the marker") from None
                browser.wait_for(f"{STATUS}.dataset.cycles > {before}", 60)
                page = browser.evaluate("window.__moves")
                counts[action] = {
                    "sent": len(sent),
                    "sent_ms": round(1000 * float(sent[-1])),
                    "most_late_ms": round(1000 * max(sent - np.arange(len(sent)) / POINTER_HZ)),
                    "page_events": page["events"],
                    "page_samples": page["samples"],
                    "server_moves": len(moves),
                    "server_span_ms": round(1000 * (moves[-1] - moves[0])) if moves else 0,
                }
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
    result = {"recognized": recognized, "right": len(right), "pointer": counts}
    (ARTIFACTS / "drag-sides.json").write_text(json.dumps(result, indent=1) + "\n")
    for c in counts.values():  # every sample sent reached the page
        assert c["page_samples"] >= c["sent"] - 2, counts
    assert len(right) >= 3, result


#: A phone held upright (CSS pixels).
NARROW = (420, 860)
FRAME = "document.getElementById('scene')"
SCENE = f"{FRAME}.contentDocument"


def in_frame(browser: Browser, expression: str) -> Any:
    """The value of a JavaScript expression about the game's frame, ``doc`` its document."""
    return browser.evaluate(f"(doc => ({expression}))({SCENE})")


def test_a_narrow_window_shows_the_scene_and_the_panel_and_starts_a_round(
    model_set, recognized_right
):
    """The landing page on a phone (420×860): nothing to scroll sideways, the game's frame
    fills the width, the scene shows iCub and both objects above viser's panel sheet, and
    Play, scrolled to in the sheet and tapped, starts a round that is recognized."""
    rec = recognized_right
    width, height = NARROW
    settings = Settings(port=0, viser_port=0, max_sessions=2, recognize_workers=0)
    with LiveServer(settings, model_set) as live:
        browser = Browser(width, height)
        try:
            browser.set_viewport(width, height, mobile=True)
            browser.goto(live.url)
            browser.wait_for(
                f"{SCENE} && {SCENE}.getElementById('clp-status')"
                f" && {SCENE}.getElementById('clp-status').dataset.session",
                120,
            )
            (view,) = live.app.state.clp.scene.views()
            assert browser.evaluate("[innerWidth, document.documentElement.scrollWidth]") == [
                width,
                width,
            ]
            browser.evaluate(f"{FRAME}.scrollIntoView()")
            left, top, frame_w, frame_h = browser.evaluate(
                f"(r => [r.left, r.top, r.width, r.height])({FRAME}.getBoundingClientRect())"
            )
            assert left >= 0 and left + frame_w <= width and frame_w >= width - 50
            assert top >= -1 and top + frame_h <= height + 1 and frame_h >= 0.8 * height
            deadline = time.monotonic() + 90  # the meshes arrive and compile first
            while time.monotonic() < deadline and (
                browser.evaluate(f"{FRAME}.contentWindow.eval({json.dumps(FRAMES_PER_S)})") < 8
            ):
                pass
            in_frame(
                browser,
                "[...doc.querySelectorAll('.mantine-Notification-root button')]"
                ".forEach(b => b.click())",
            )
            time.sleep(2.0)

            # the panel: viser's sheet over the lower part of the frame, the canvas above it
            sheet = in_frame(
                browser,
                "(() => { let e = doc.getElementById('clp-status');"
                " while (e && getComputedStyle(e).position !== 'fixed') e = e.parentElement;"
                " const r = e.getBoundingClientRect(); return [r.left, r.top, r.width, r.height];"
                " })()",
            )
            canvas = in_frame(
                browser,
                "(() => { const c = [...doc.querySelectorAll('canvas')]"
                ".sort((a, b) => b.width * b.height - a.width * a.height)[0];"
                " const r = c.getBoundingClientRect(); return [r.left, r.top, r.width, r.height];"
                " })()",
            )
            assert sheet[0] >= 0 and sheet[0] + sheet[2] <= frame_w + 1
            assert 0.3 * frame_h < sheet[1] < frame_h - 100, sheet  # both on show
            status_top = in_frame(
                browser, "doc.getElementById('clp-status').getBoundingClientRect().top"
            )
            assert sheet[1] <= status_top < frame_h  # the status is in the sheet, on show

            # the scene, fitted to the upright canvas: iCub's head, both objects and the
            # marker's start are on the canvas, above the sheet, and nothing covers them
            aspect = view.client.camera.aspect
            assert aspect == pytest.approx(canvas[2] / canvas[3], rel=0.02)
            pose = fit_to_aspect(OVERVIEW, aspect)
            np.testing.assert_allclose(view.client.camera.position, pose.position, atol=0.01)
            head, lo, ro = (-0.21, 0.0, 0.26), (0.0, -0.15, 0.0), (0.0, 0.15, 0.0)
            points = np.array([head, lo, ro, MARKER_START])
            for x, y in project(pose, canvas, points):
                assert canvas[0] < x < canvas[0] + canvas[2] and canvas[1] < y < sheet[1], (x, y)
                assert in_frame(browser, f"doc.elementFromPoint({x}, {y}).tagName") == "CANVAS"
            shots = [browser.screenshot(ARTIFACTS / "narrow-1-before.png")]

            # a round: pick the recording, scroll the sheet to Play, tap it
            option = f"paper-protocol/{rec.name} · {rec.label}"
            in_frame(
                browser,
                "[...doc.querySelectorAll('input')].find(i => i.value.includes('/test/')).click()",
            )
            browser.wait_for(
                f"[...{SCENE}.querySelectorAll('[role=option]')]"
                f".some(o => o.textContent.trim() === {json.dumps(option)})"
            )
            in_frame(
                browser,
                f"[...doc.querySelectorAll('[role=option]')]"
                f".find(o => o.textContent.trim() === {json.dumps(option)}).click()",
            )
            browser.wait_for(
                f"[...{SCENE}.querySelectorAll('input')]"
                f".some(i => i.value === {json.dumps(option)})"
            )
            play = "[...doc.querySelectorAll('button')].find(b => b.textContent.trim() === 'Play')"
            in_frame(browser, f"{play}.scrollIntoView({{block: 'center'}})")
            time.sleep(1.0)
            x, y = in_frame(
                browser,
                f"(r => [r.left + r.width / 2, r.top + r.height / 2])"
                f"({play}.getBoundingClientRect())",
            )
            assert 0 < x < frame_w and sheet[1] < y < frame_h, (x, y)
            assert in_frame(browser, f"{play}.contains(doc.elementFromPoint({x}, {y}))")
            browser.mouse("mouseMoved", left + x, top + y, buttons=0)
            browser.mouse("mousePressed", left + x, top + y)
            browser.mouse("mouseReleased", left + x, top + y, buttons=0)
            decided = browser.wait_for(f"{SCENE}.getElementById('clp-status').dataset.decision", 90)
            assert decided == rec.label
            time.sleep(1.0)
            shots.append(browser.screenshot(ARTIFACTS / "narrow-2-decision.png"))
            browser.wait_for(f"{SCENE}.getElementById('clp-summary').dataset.verdict", 90)
            assert in_frame(browser, "doc.getElementById('clp-summary').dataset.verdict") == (
                "right"
            )
            for shot in shots:
                assert shot.stat().st_size > 20_000
        finally:
            browser.close()
