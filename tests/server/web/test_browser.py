"""End to end in headless Chromium: the page, the scene, a replay, the decision, the blink."""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import pytest

from server.settings import REPO, Settings
from server.web.live import LiveServer
from tests.server.web.cdp import CHROMIUM, Browser

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(
        not Path(CHROMIUM).exists(),
        reason=f"{CHROMIUM} is absent (apt-get install chromium)",
    ),
]

SCENE = "document.querySelector('iframe#scene').contentDocument"
STATUS = f"{SCENE}.getElementById('clp-status')"


def _choose(browser: Browser, option: str) -> None:
    """Pick an option of the viser Recording dropdown, as a user would."""
    browser.evaluate(
        f"""(() => {{
          const input = [...{SCENE}.querySelectorAll('input')]
            .find(i => i.value.includes('/test/'));
          input.click();
        }})()"""
    )
    browser.wait_for(
        f"[...{SCENE}.querySelectorAll('[role=option]')]"
        f".some(o => o.textContent.trim() === {json.dumps(option)})"
    )
    browser.evaluate(
        f"""[...{SCENE}.querySelectorAll('[role=option]')]
          .find(o => o.textContent.trim() === {json.dumps(option)}).click()"""
    )
    browser.wait_for(
        f"[...{SCENE}.querySelectorAll('input')].some(i => i.value === {json.dumps(option)})"
    )


def test_replay_is_recognized_and_icub_blinks(model_set, recognized_right):
    rec = recognized_right
    settings = Settings(port=0, viser_port=0, max_sessions=2, recognize_workers=0)
    with LiveServer(settings, model_set) as live:
        browser = Browser()
        try:
            browser.goto(live.url)
            assert browser.wait_for("document.title").startswith("CLP game")
            session = browser.wait_for(f"{SCENE} && {STATUS} && {STATUS}.dataset.session", 120)
            assert session in {s.id for s in live.app.state.clp.sessions.sessions()}
            assert browser.wait_for(
                "document.getElementById('server-status').textContent.includes('1 of 2 games')"
            )
            option = f"paper-protocol/{rec.name} · {rec.label}"
            _choose(browser, option)
            browser.evaluate(
                f"[...{SCENE}.querySelectorAll('button')]"
                ".find(b => b.textContent.trim() === 'Play').click()"
            )
            decided = browser.wait_for(f"{STATUS}.dataset.decision", 60)
            shot = browser.screenshot(REPO / "artifacts" / "browser-replay-decision.png")
            assert shot.stat().st_size > 10_000
            assert decided == rec.label
            browser.wait_for(f"{STATUS}.dataset.lastDecision", 60)
            facts = browser.evaluate(f"Object.assign({{}}, {STATUS}.dataset)")
            assert facts["lastTruth"] == rec.label
            assert facts["lastDecision"] == rec.label
            assert facts["lastCorrect"] == "true"
            assert int(facts["blinks"]) >= 1
            score = browser.evaluate(f"{SCENE}.getElementById('clp-score').dataset.right")
            assert score == "1"
            bars = browser.evaluate(
                f"[...{SCENE}.querySelectorAll('#clp-signals [data-label]')]"
                ".map(e => [e.dataset.label, parseFloat(e.dataset.signal)])"
            )
            assert [b[0] for b in bars] == list(
                live.app.state.clp.sessions.sessions()[0].table.labels
            )
            assert max(bars, key=lambda b: b[1])[0] == rec.label
            browser.screenshot(REPO / "artifacts" / "browser-replay-after.png")

            # Its game's process dies: the page says so, and plays on with a fresh game.
            (game,) = live.app.state.clp.sessions.sessions()
            old_pid = game.pid
            os.kill(old_pid, signal.SIGKILL)
            browser.wait_for(f"{STATUS}.textContent.includes('process stopped')", 10)
            assert "killed by signal 9" in browser.evaluate(f"{STATUS}.textContent")
            assert game.pid != old_pid and not game.closed
            assert browser.wait_for(f"{STATUS}.dataset.session") == session
            browser.wait_for(f"!{STATUS}.dataset.decision", 10)  # the new game's state
            _choose(browser, option)
            browser.evaluate(
                f"[...{SCENE}.querySelectorAll('button')]"
                ".find(b => b.textContent.trim() === 'Play').click()"
            )
            assert browser.wait_for(f"{STATUS}.dataset.decision", 60) == rec.label
        finally:
            browser.close()
        # The browser is gone: its game is cleaned up.
        deadline = time.monotonic() + 10
        while live.app.state.clp.sessions.sessions():
            assert time.monotonic() < deadline, "the closed browser's session stayed open"
            time.sleep(0.1)
