"""The game's cycle: observe → decide → blink → counter action → the actor leaves → score."""

from __future__ import annotations

import numpy as np
import pytest

from clp.recognition import recognize
from server.game.game import Game, GameConfig, Score
from server.robot.robot import Robot
from tests.server.conftest import objects_of


@pytest.fixture
def game(model_set):
    objects = {"LO": np.array([0.0, -0.15, 0.0]), "RO": np.array([0.0, 0.15, 0.0])}
    return Game(model_set, objects, Robot(models=model_set), threshold=4.0)


def _play(game, rec):
    events = game.start_cycle(rec.name, rec.label)
    game.set_objects(objects_of(rec))
    for t, x in zip(rec.t, rec.wrist, strict=True):
        events += game.observe(float(t), None if np.isnan(x).any() else x)
        events += game.step()
    events += game.actor_done()
    for _ in range(1500):
        if game.idle:
            break
        events += game.step()
    return events


def test_a_recognized_reach_makes_icub_blink_and_answer(game, model_set, recognized_right):
    rec = recognized_right
    expected = recognize(model_set, rec.t, rec.wrist, objects_of(rec)).decision
    events = _play(game, rec)
    kinds = [e["type"] for e in events]
    assert kinds.count("decision") == kinds.count("blink") == kinds.count("cycle") == 1
    decision = events[kinds.index("decision")]
    assert decision["label"] == expected.label and decision["t"] == expected.t
    assert decision["fraction"] is None  # not known in advance for a stream
    counter = events[kinds.index("counter_action")]
    assert counter["against"] == rec.label and counter["arm"] in ("left", "right")
    cycle = game.cycles[-1]
    assert cycle.correct and cycle.blinked and cycle.truth_source == "label"
    assert cycle.reach_error is not None and cycle.reach_error < 0.05
    assert game.idle and game.robot.phase == "rest"
    assert game.score.right == 1 and game.score.mean_decision_percent == pytest.approx(
        100 * cycle.fraction
    )
    snap = game.snapshot()  # the last cycle stays on show until the next onset
    assert snap.decision is not None and snap.decision.label == rec.label
    assert snap.rollouts.shape[1:] == (8, 3) and len(snap.observed) > 10
    # what the viewer draws of it: the signals over time, the decision on the trace
    assert snap.signal_history.shape == (len(snap.signal_t), 8) and len(snap.signal_t) > 10
    assert snap.signal_t[0] >= 0 and np.all(np.diff(snap.signal_t) > 0)
    np.testing.assert_allclose(snap.signal_history.sum(axis=1), 1.0, atol=1e-9)
    assert 0 < snap.decision_since_onset < snap.signal_t[-1]
    k = int(np.argmin(abs(snap.signal_t - snap.decision_since_onset)))
    assert snap.signal_t[k] == pytest.approx(snap.decision_since_onset, abs=1e-9)
    np.testing.assert_allclose(snap.signal_history[k], expected.signals, atol=1e-12)
    seen = rec.wrist[(rec.t <= expected.t) & ~np.isnan(rec.wrist).any(axis=1)]
    np.testing.assert_array_equal(snap.decision_point, seen[-1])
    assert snap.history == (cycle,)


def test_a_still_hand_leaves_the_cycle_undecided(game):
    game.start_cycle("still", "R(LO)")
    for k in range(100):
        assert game.observe(0.01 * k, np.array([0.4, 0.0, 0.1])) == []
        game.step()
    events = game.actor_done()
    assert events[0]["type"] == "cycle"
    assert game.cycles[-1].decision is None and not game.cycles[-1].correct
    assert game.score.undecided == 1 and game.robot.phase == "rest"


def test_observations_must_move_forward_in_time(game):
    game.observe(1.0, np.array([0.4, 0.0, 0.1]))
    with pytest.raises(ValueError, match="time stamps must increase"):
        game.observe(1.0, np.array([0.4, 0.0, 0.1]))


def test_a_dragged_hand_is_scored_by_the_goal_it_came_closest_to(model_set):
    objects = {"LO": np.array([0.0, -0.15, 0.0]), "RO": np.array([0.0, 0.15, 0.0])}
    config = GameConfig(still_s=0.3, hold_s=0.5)
    game = Game(model_set, objects, Robot(models=model_set), threshold=1e300, config=config)
    game.start_cycle("drag", None, None, auto_end=True)
    goal = model_set.goal("T", objects["RO"])
    start = np.array([0.45, 0.0, 0.2])
    t = 0.0
    for s in np.linspace(0, 1, 100):  # one second to the goal, then still
        t += 0.01
        game.observe(t, start + (3 * s**2 - 2 * s**3) * (goal - start))
        game.step()
    for _ in range(100):
        t += 0.01
        game.observe(t, goal)
        game.step()
        if game.cycles:
            break
    assert game.cycles, "the stopped hand did not end the cycle"
    cycle = game.cycles[-1]
    assert cycle.truth == "T(RO)" and cycle.truth_source == "nearest goal"
    assert cycle.decision is None  # Υ too high to decide


def test_score_counts():
    from server.game.game import CycleResult

    score = Score()
    base = dict(name="x", truth_source="label", blinked=True, counter_action="L", arm="left")
    base.update(reach_error=0.01, reach_time=0.5, decision_t=1.0)
    score.add(CycleResult(index=1, truth="L(LO)", decision="L(LO)", fraction=0.4, **base))
    score.add(CycleResult(index=2, truth="L(LO)", decision="R(LO)", fraction=0.6, **base))
    score.add(CycleResult(index=3, truth="L(LO)", decision=None, fraction=None, **base))
    late = CycleResult(index=4, truth="L(LO)", decision="L(LO)", fraction=1.2, **base)
    assert late.late and not late.correct  # right label, but after the reach had ended
    score.add(late)
    assert score.to_dict() == {
        "right": 1,
        "wrong": 1,
        "late": 1,
        "undecided": 1,
        "mean_decision_percent": pytest.approx(100 * (0.4 + 0.6 + 1.2) / 3),
    }
