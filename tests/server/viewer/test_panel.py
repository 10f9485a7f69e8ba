"""The panel's text and HTML: pure functions of a game snapshot, read without viser."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest

from clp.recognition import Decision
from server.game.catalogue import CatalogueEntry
from server.game.events import CycleEnded, ScoreOut
from server.game.game import Game, GameSnapshot, Score
from server.robot.robot import Robot
from server.viewer.panel import (
    ViewFacts,
    cycle_message,
    option_key,
    recording_option,
    score_html,
    signals_html,
    status_html,
)
from tests.server.conftest import CYCLE

FACTS = ViewFacts(session="abc", actor="replay", blinks=2, message="Replaying <R_LO_03>.")


@pytest.fixture(scope="module")
def snapshot(model_set) -> GameSnapshot:
    objects = {"LO": np.array([0.0, -0.15, 0.0]), "RO": np.array([0.0, 0.15, 0.0])}
    return Game(model_set, objects, Robot(models=model_set)).snapshot()


def data_attributes(text: str) -> dict[str, str]:
    return dict(re.findall(r'data-([a-z-]+)="([^"]*)"', text))


def test_the_status_before_any_snapshot():
    attrs = data_attributes(status_html(FACTS, None))
    assert attrs == {
        "session": "abc",
        "phase": "waiting",
        "robot-phase": "rest",
        "blinks": "2",
        "cycles": "0",
        "actor": "replay",
        "decision": "",
        "last-truth": "",
        "last-decision": "",
        "last-correct": "",
        "blinking": "false",
    }
    assert "Replaying &lt;R_LO_03&gt;." in status_html(FACTS, None)


def test_the_status_shows_the_decision_and_the_last_cycle(snapshot):
    signals = np.full(len(snapshot.labels), 0.05)
    decision = Decision(index=1, action="R", object="LO", t=0.4, signals=signals)
    snap = dataclasses.replace(
        snapshot, decision=decision, decision_fraction=0.3, last_cycle=CYCLE, cycles=1
    )
    text = status_html(FACTS, snap)
    attrs = data_attributes(text)
    assert attrs["decision"] == "R(LO)" and attrs["cycles"] == "1"
    assert (attrs["last-truth"], attrs["last-decision"], attrs["last-correct"]) == (
        "R(LO)",
        "R(LO)",
        "true",
    )
    assert "at 30 % of the movement" in text and "iCub answered with L (left arm)" in text


def test_the_signal_bars_follow_the_snapshot(snapshot):
    labels = snapshot.labels
    signals = np.linspace(0.0, 1.0, len(labels))
    decision = Decision(index=len(labels) - 1, action="B", object="RO", t=0.4, signals=signals)
    text = signals_html(labels, dataclasses.replace(snapshot, signals=signals, decision=decision))
    rows = re.findall(r'data-label="([^"]+)" data-signal="([^"]+)"', text)
    assert [label for label, _ in rows] == list(labels)
    assert [float(s) for _, s in rows] == pytest.approx(signals, abs=1e-4)
    assert text.count("font-weight:bold") == 1 and labels[-1] == "B(RO)"
    even = re.findall(r'data-signal="([^"]+)"', signals_html(labels, None))
    assert [float(s) for s in even] == pytest.approx([1 / len(labels)] * len(labels), abs=1e-4)


def test_the_score_reads_the_snapshot(snapshot):
    score = Score(right=3, wrong=1, late=1, undecided=2, fractions=[0.2, 0.4])
    text = score_html(dataclasses.replace(snapshot, score=ScoreOut(**score.to_dict())))
    assert data_attributes(text) == {"right": "3", "wrong": "1", "late": "1", "undecided": "2"}
    assert "decided at 30 % of the movement" in text
    assert "decided at — of the movement" in score_html(None)


@pytest.mark.parametrize(
    ("change", "verdict"),
    [
        ({}, "right"),
        ({"decision": "L(LO)"}, "wrong"),
        ({"decision": None}, "undecided"),
        ({"fraction": 1.2}, "late: decided after the reach had ended"),
    ],
)
def test_the_cycle_message_names_the_verdict(change, verdict):
    cycle = dataclasses.replace(CYCLE, **change)
    event = CycleEnded(**cycle.to_dict(), score=ScoreOut(**Score().to_dict()))
    assert cycle_message(event).endswith(f"— {verdict}.")
    assert cycle_message(event).startswith("Cycle 1: you did R(LO), iCub recognized ")


def test_a_recording_option_gives_back_its_key(tmp_path):
    for action, obj in (("R", "LO"), (None, None)):
        entry = CatalogueEntry("uploads", "x_1", "upload", action, obj, tmp_path, None)
        assert option_key(recording_option(entry)) == "uploads/x_1"


def test_the_round_summary_and_history_say_each_verdict():
    from server.viewer.panel import history_html, summary_html, verdict

    late = dataclasses.replace(CYCLE, index=2, fraction=1.2)
    wrong = dataclasses.replace(CYCLE, index=3, decision="L(LO)")
    undecided = dataclasses.replace(CYCLE, index=4, decision=None, decision_t=None, fraction=None)
    assert [verdict(c) for c in (CYCLE, late, wrong, undecided)] == [
        "right",
        "late",
        "wrong",
        "undecided",
    ]
    attrs = data_attributes(summary_html(CYCLE))
    assert attrs == {
        "index": "1",
        "truth": "R(LO)",
        "decision": "R(LO)",
        "percent": "30",
        "verdict": "right",
    }
    assert data_attributes(summary_html(None)) == {"verdict": ""}
    rows = re.findall(r'<tr data-index="(\d+)" data-verdict="(\w+)">', history_html((CYCLE, late)))
    assert rows == [("2", "late"), ("1", "right")]  # newest first
    assert "No rounds yet" in history_html(())


def test_the_signal_plot_marks_the_decision_with_a_vertical_line(snapshot):
    from server.viewer.panel import signal_plot_data

    n = len(snapshot.labels)
    empty = signal_plot_data(None, n)
    assert len(empty) == n + 2 and all(len(c) == 2 for c in empty)
    t = np.arange(500) * 0.01
    history = np.tile(np.linspace(0, 1, n), (500, 1))
    decision = Decision(index=0, action="L", object="LO", t=99.0, signals=history[0])
    snap = dataclasses.replace(
        snapshot,
        signal_t=t,
        signal_history=history,
        decision=decision,
        decision_since_onset=1.234,
    )
    cols = signal_plot_data(snap, n, max_points=100)
    x, mark = cols[0], cols[-1]
    assert len(x) <= 103 and np.all(np.diff(x) >= 0) and x[-1] == t[-1]
    marked = np.flatnonzero(~np.isnan(mark))
    assert list(mark[marked]) == [0.0, 1.0] and np.all(x[marked] == 1.234)
    np.testing.assert_array_equal(cols[1 + n - 1][marked], [1.0, 1.0])
