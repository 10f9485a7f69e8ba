"""The game without a mouse, in headless Chromium at 1280×720: every main control has
an accessible name (Chromium's accessibility tree), a round is played with Tab, Enter
and the arrow keys alone, and the dragged marker is moved with its keys — all sent as
DevTools ``Input.dispatchKeyEvent``.

What the tests saw goes to ``artifacts/keyboard-*.json`` and ``artifacts/keyboard-*.png``.
"""

from __future__ import annotations

import json
import re
import time
from dataclasses import asdict
from pathlib import Path

import httpx
import numpy as np
import pytest

from server.settings import REPO, Settings
from server.viewer.camera import PRESETS, fit_to_aspect
from server.viewer.keyboard import NUDGE_KEYS, NUDGE_STEP, NUDGES, nudge_button
from server.viewer.nodes import MARKER_START
from server.web.live import LiveServer
from tests.server.web.cdp import CHROMIUM, CTRL, Browser
from tests.server.web.game_page import (
    STATUS,
    Control,
    accessible_controls,
    open_game,
    status,
    tab_to,
    wait_until,
)

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(
        not Path(CHROMIUM).exists(),
        reason=f"{CHROMIUM} is absent (apt-get install chromium)",
    ),
]

ARTIFACTS = REPO / "artifacts"
#: viser gives each control of the panel its element id, a UUID.
_PANEL_ID = re.compile(r"#[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-")

#: The main controls, as a screen reader names them (role, accessible name).
MAIN_CONTROLS = {
    ("combobox", "Actor"),
    ("combobox", "Recording"),
    ("textbox", "Speed ×"),
    ("combobox", "Occlusion"),
    ("textbox", "Occluded %"),
    ("button", "Play"),
    ("button", "Upload a recording (.csv)"),
    ("button", "Stop (the actor leaves)"),
    ("combobox", "View"),
    ("checkbox", "Cut to iCub's face at the decision"),
    ("textbox", "Υ (threshold)"),
    ("button", "Reset the score"),
}
#: Those shown while the marker is dragged.
DRAG_CONTROLS = {("button", nudge_button(d)) for d in NUDGES} | {
    ("checkbox", "Marker seen"),
    ("button", "Marker back to start"),
}


def check_names(browser: Browser, expected: set[tuple[str, str]]) -> list[Control]:
    """Every control of ``expected`` is there with its name, and no control of the
    panel lacks one; returns the page's controls."""
    controls = accessible_controls(browser)
    shown = {(c.role, c.name) for c in controls}
    assert expected <= shown, sorted(expected - shown)
    unnamed = [c for c in controls if c.focusable and not c.name]
    assert [c for c in unnamed if _PANEL_ID.search(c.element)] == []
    # the rest are viser's own icon buttons (the panel's header, a notice's close)
    assert all("ActionIcon" in c.element or "CloseButton" in c.element for c in unnamed), unnamed
    return controls


def threshold(live: LiveServer, session_id: str) -> float:
    """Υ of the session, as the REST API reports it."""
    reply = httpx.get(f"{live.url}api/sessions/{session_id}", timeout=10)
    reply.raise_for_status()
    return float(reply.json()["threshold"])


def test_a_round_is_played_with_the_keyboard_alone(model_set, recognized_right):
    """Tab to each control; type and pick the recording, step Υ with the arrows and back,
    pick a camera preset, press Play with Enter: the round is recognized."""
    rec = recognized_right
    settings = Settings(port=0, viser_port=0, max_sessions=2, recognize_workers=0)
    with LiveServer(settings, model_set) as live:
        browser = Browser(1280, 720)
        try:
            open_game(browser, live.url)
            (session,) = live.app.state.clp.sessions.sessions()
            (view,) = live.app.state.clp.scene.views()
            controls = check_names(browser, MAIN_CONTROLS)
            (ARTIFACTS / "keyboard-controls.json").write_text(
                json.dumps([asdict(c) for c in controls], indent=1, ensure_ascii=False) + "\n"
            )

            # the recording: Tab to its field, select what it shows, type, pick the match
            tab_to(browser, "Recording")
            browser.key("a", modifiers=CTRL, commands=["selectAll"])
            browser.type_text(f"paper-protocol/{rec.name}")
            browser.key("ArrowDown")
            browser.key("Enter")
            option = f"paper-protocol/{rec.name} · {rec.label}"
            browser.wait_for(f"document.activeElement.value === {json.dumps(option)}", 30)
            wait_until(lambda: view.recording.value == option, 10)

            # Υ: two steps up, as the server sees it, then back to the paper's 4
            tab_to(browser, "Υ (threshold)")
            browser.key("ArrowUp")
            browser.key("ArrowUp")
            wait_until(lambda: threshold(live, session.id) == 5.0, 10)
            browser.key("ArrowDown")
            browser.key("ArrowDown")
            wait_until(lambda: threshold(live, session.id) == 4.0, 10)

            # a camera preset: the next one of the View dropdown
            tab_to(browser, "View", backwards=True)
            browser.key("ArrowDown")
            browser.key("Enter")
            browser.wait_for('document.activeElement.value === "Actor\'s view"', 30)
            wanted = fit_to_aspect(PRESETS["Actor's view"], view.client.camera.aspect)
            wait_until(
                lambda: np.allclose(view.client.camera.position, wanted.position, atol=0.01), 10
            )

            # Play
            tab_to(browser, "Play", backwards=True)
            browser.key("Enter")
            browser.wait_for("document.getElementById('clp-summary').dataset.verdict", 90)
            summary = browser.evaluate(
                "Object.assign({}, document.getElementById('clp-summary').dataset)"
            )
            browser.screenshot(ARTIFACTS / "keyboard-round.png")
            assert summary["truth"] == summary["decision"] == rec.label, summary
            assert summary["verdict"] == "right"
            assert status(browser)["blinks"] == "1"
        finally:
            browser.close()


#: Keys for a reach from the marker's start to each side of LO (2 cm a press): left or
#: right first, then toward iCub; toward iCub first, then up or down, then on.
KEY_PLANS = {
    "L": "J" * 3 + "I" * 21,
    "R": "L" * 3 + "I" * 21,
    "T": "I" * 6 + "U" * 3 + "I" * 15,
    "B": "I" * 6 + "O" * 3 + "I" * 15,
}
#: Time between two presses of a reach (s): a fast typist, or a held key's repeat.
KEY_PERIOD_S = 0.05


def test_the_marker_is_moved_with_the_keyboard(model_set):
    """Drag mode chosen with the keyboard; a button moves the marker one step; a reach to
    each side of LO with the buttons' keys: 3 of 4 must be recognized."""
    settings = Settings(port=0, viser_port=0, max_sessions=2, recognize_workers=0)
    lo = np.array([0.0, -0.15, 0.0])
    by_key = {key: d for d, key in NUDGE_KEYS.items()}
    for action, plan in KEY_PLANS.items():  # each plan ends within 1.5 cm of its goal
        end = np.asarray(MARKER_START) + NUDGE_STEP * sum(np.array(NUDGES[by_key[k]]) for k in plan)
        assert np.linalg.norm(end - model_set.goal(action, lo)) < 0.015, (action, end)
    recognized: dict[str, str | None] = {}
    arrivals: dict[str, list[float]] = {}
    with LiveServer(settings, model_set) as live:
        browser = Browser(1280, 720)
        try:
            open_game(browser, live.url)
            (view,) = live.app.state.clp.scene.views()
            tab_to(browser, "Actor")
            browser.key("ArrowDown")
            browser.key("Enter")
            browser.wait_for(f"{STATUS}.dataset.actor === 'drag'", 30)
            check_names(browser, DRAG_CONTROLS)

            # a button: Tab to it, Enter, one step
            tab_to(browser, nudge_button("Left"))
            before = view._glide.goal
            browser.key("Enter")
            wait_until(lambda: not np.allclose(view._glide.goal, before), 10)
            np.testing.assert_allclose(view._glide.goal - before, [0.0, -NUDGE_STEP, 0.0])
            wait_until(lambda: not view._glide.moving, 10)
            np.testing.assert_allclose(view.nodes.handle.position, view._glide.goal)

            nudged: list[float] = []
            on_nudge = view._on_nudge
            view._on_nudge = lambda d: (nudged.append(time.monotonic()), on_nudge(d))
            for action, plan in KEY_PLANS.items():
                tab_to(browser, "Marker back to start")
                browser.key("Enter")
                wait_until(lambda: np.allclose(view.nodes.handle.position, MARKER_START), 10)
                time.sleep(1.5)  # unseen while it jumps back, then still
                tab_to(browser, nudge_button("Left"), backwards=True)  # the keys: anywhere
                cycles = int(status(browser)["cycles"])
                nudged.clear()
                t0 = time.monotonic()
                for k, key in enumerate(plan):
                    browser.key(key.lower(), wait=False)
                    time.sleep(max(0.0, t0 + (k + 1) * KEY_PERIOD_S - time.monotonic()))
                browser.wait_for(f"{STATUS}.dataset.cycles > {cycles}", 60)
                arrivals[action] = [round(t - t0, 3) for t in nudged]
                decisions = browser.evaluate(
                    "[...document.querySelectorAll('#clp-history tbody tr[data-index]')]"
                    f".filter(r => +r.dataset.index > {cycles})"
                    ".map(r => r.children[2].textContent)"
                )
                decided = [d for d in reversed(decisions) if d != "—"]
                recognized[action] = decided[0] if decided else None
                browser.screenshot(ARTIFACTS / f"keyboard-marker-{action}.png")
        finally:
            browser.close()
    right = [a for a, label in recognized.items() if label == f"{a}(LO)"]
    result = {"recognized": recognized, "right": len(right), "key_arrivals_s": arrivals}
    (ARTIFACTS / "keyboard-marker.json").write_text(json.dumps(result, indent=1) + "\n")
    assert all(len(arrivals[a]) == len(KEY_PLANS[a]) for a in KEY_PLANS), arrivals
    assert len(right) >= 3, result
