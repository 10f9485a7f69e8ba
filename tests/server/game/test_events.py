"""The typed game events and WebSocket messages: the JSON they stand for, and back."""

from __future__ import annotations

import json
import typing

import numpy as np
import pytest
from pydantic import ValidationError

from clp.evaluation import decision_summary
from clp.recognition import Decision
from server.game import events
from server.game.events import GameEvent, GameEventBase, parse_event
from server.game.game import Score
from server.game.messages import End, Sample, Start, Threshold
from server.web.routers.sessions import parse_message
from tests.server.conftest import CYCLE

ONE_OF_EACH: list[GameEventBase] = [
    events.Onset(t=0.1),
    events.PhaseChange(phase="observing", robot_phase="rest", robot_t=1.25),
    events.DecisionMade(
        action="R", object="LO", label="R(LO)", t=0.4, fraction=None, late=None, signals=[0.5] * 8
    ),
    events.Blink(t=0.4, robot_t=1.5),
    events.CounterActionStarted(action="L", against="R(LO)", arm="left", goal=[0.1, -0.2, 0.3]),
    events.CycleEnded(**CYCLE.to_dict(), score=events.ScoreOut(**Score().to_dict())),
    events.GameState(
        t=None,
        robot_t=2.0,
        phase="waiting",
        robot_phase="rest",
        signals=[0.125] * 8,
        eyelid_open=1.0,
        hands={"left": [0.1, 0.2, 0.3], "right": [0.1, -0.2, 0.3]},
        wrist=None,
    ),
    events.Fault(reason="qvel not finite", robot_t=3.0, resets=1),
    events.ActorStarted(actor="drag", name="drag"),
    events.Ready(robot_t=4.0),
    events.Error(message="unknown message type 'warp'"),
    events.Restarted(reason="it was killed by signal 9 (SIGKILL)"),
    events.Closed(reason="client disconnected"),
]


def test_one_of_each_event_covers_the_union():
    (union, _) = typing.get_args(GameEvent)
    assert {type(e) for e in ONE_OF_EACH} == set(typing.get_args(union))


@pytest.mark.parametrize("event", ONE_OF_EACH, ids=lambda e: e.type)
def test_an_event_reads_back_from_its_json(event):
    text = json.dumps(event.to_wire(), separators=(",", ":"))
    assert parse_event(text) == event
    assert next(iter(event.to_wire())) == "type"
    assert event["type"] == event.type


def test_the_cycle_event_is_the_cycle_as_json_with_the_score():
    score = Score(right=2, wrong=1, fractions=[0.3, 0.5])
    event = events.CycleEnded(**CYCLE.to_dict(), score=events.ScoreOut(**score.to_dict()))
    assert event.to_wire() == {"type": "cycle", **CYCLE.to_dict(), "score": score.to_dict()}


def test_the_decision_event_is_the_decision_summary_with_the_signals():
    signals = np.linspace(0.0, 1.0, 8)
    decision = Decision(index=5, action="R", object="LO", t=0.37, signals=signals)
    summary = decision_summary(decision, 0.4)
    event = events.DecisionMade(**summary, signals=signals.tolist())
    assert event.to_wire() == {"type": "decision", **summary, "signals": signals.tolist()}


def test_an_unknown_event_or_field_is_refused():
    with pytest.raises(ValidationError):
        parse_event('{"type": "teleport"}')
    with pytest.raises(ValidationError):
        parse_event('{"type": "ready", "robot_t": 1.0, "extra": 1}')
    with pytest.raises(KeyError):
        events.Ready(robot_t=1.0)["extra"]


@pytest.mark.parametrize(
    "message",
    [
        Sample(t=0.01, wrist=(0.3, -0.1, 0.05)),
        Sample(t=0.02, wrist=None),
        Start(
            name="test/R_LO_03", label="R(LO)", objects={"LO": (0, -0.15, 0), "RO": (0, 0.15, 0)}
        ),
        Start(),
        End(realtime=False),
        Threshold(value=3.0),
    ],
    ids=lambda m: m.type,
)
def test_what_the_client_sends_is_what_the_server_parses(message):
    wire = json.loads(json.dumps(message.to_wire()))
    assert parse_message(wire) == [message]


def test_a_sample_goes_on_the_wire_without_its_type():
    assert Sample(t=0.5, wrist=(1.0, 2.0, 3.0)).to_wire() == {"t": 0.5, "wrist": [1.0, 2.0, 3.0]}
    assert parse_message({"type": "samples", "t": [0.1, 0.2], "wrist": [None, [0, 0, 0]]}) == [
        Sample(t=0.1, wrist=None),
        Sample(t=0.2, wrist=(0.0, 0.0, 0.0)),
    ]
