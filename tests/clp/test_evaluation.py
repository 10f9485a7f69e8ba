"""The evaluation protocol: observations end with the movement, late decisions are no success."""

from __future__ import annotations

import numpy as np
import pytest

from clp.evaluation import (
    Condition,
    Trace,
    apply_condition,
    evaluate,
    movement_bounds,
    outcomes_from_traces,
    result_from_decisions,
)
from clp.recordings import read_dataset
from tests.conftest import REPO


def _trace(name: str, truth: str, onset: float, end: float) -> Trace:
    t = np.linspace(0.0, 2.0, 201)
    return Trace(name, truth, t, np.zeros((201, 2)), onset, end)


def test_the_observation_ends_where_the_movement_ends():
    t = np.linspace(0.0, 3.0, 301)
    x = np.zeros((301, 3))
    t2, x2, (onset, end) = apply_condition(t, x, (0.5, 2.0), Condition())
    assert t2[-1] == pytest.approx(2.0) and len(t2) == len(x2) == 201
    t3, _, _ = apply_condition(t, x, (0.5, 2.0), Condition(observe_rest=True))
    assert len(t3) == 301
    # The speed transform first: the end moves with the time stamps.
    t4, _, (_, end4) = apply_condition(t, x, (0.5, 2.0), Condition(speed=2.0))
    assert end4 == pytest.approx(1.0) and t4[-1] == pytest.approx(1.0)
    # A recording already cut at its end is left as it is.
    t5, _, _ = apply_condition(t, x, (0.5, 3.0), Condition())
    assert len(t5) == 301


def test_a_decision_after_the_end_is_late_not_a_success():
    labels = ["A", "B"]
    traces = [_trace("in time", "A", 0.5, 1.5), _trace("late", "A", 0.5, 1.5)]
    traces.append(_trace("at the end", "B", 0.5, 1.5))
    res = result_from_decisions(traces, labels, [(0, 1.0), (0, 1.8), (1, 1.5)])
    assert [o.late for o in res.outcomes] == [False, True, False]
    assert [o.correct for o in res.outcomes] == [True, False, True]
    assert res.success_rate == pytest.approx(2 / 3)
    assert res.late == 1 and res.undecided == 0
    # The late decision sits in the "late" column, not on the diagonal.
    assert res.confusion.tolist() == [[1, 0, 1, 0], [0, 1, 0, 0]]
    assert res.mean_success_fraction == pytest.approx((0.5 + 1.0) / 2)
    assert res.mean_decision_fraction == pytest.approx((0.5 + 1.3 + 1.0) / 3)
    summary = res.to_dict()
    assert summary["late"] == 1
    assert summary["confusion"]["columns"] == ["A", "B", "late", "undecided"]


def test_threshold_decisions_on_a_cut_trace_are_never_late():
    t = np.linspace(0.0, 1.0, 101)
    errors = np.zeros((101, 2))
    errors[60:, 1] = 10.0  # decided at t = 0.6
    tr = Trace("r", "A", t, errors, 0.2, 1.0)
    res = outcomes_from_traces([tr], ["A", "B"], 4.0)
    assert res.success_rate == 1.0 and res.late == 0
    assert res.outcomes[0].decision_fraction == pytest.approx(0.5)


@pytest.fixture(scope="module")
def paper_test_recordings():
    data = read_dataset(REPO / "recordings" / "paper-protocol", splits=("test",))
    return data.test()[::8]  # 25 recordings, every pair


def test_occluded_beginning_no_success_after_the_end(small_model_set, paper_test_recordings):
    """With half the movement hidden at the beginning, many decisions come only in the
    rest after the reach: under the protocol none of them is a success."""
    cond = Condition("begin", 0.5)
    res = evaluate(small_model_set, paper_test_recordings, cond)
    fractions = [o.decision_fraction for o in res.outcomes if o.decision_fraction is not None]
    assert res.late == 0 and max(fractions, default=0.0) <= 1 + 1e-9
    assert res.mean_success_fraction is None or res.mean_success_fraction <= 1
    rest = evaluate(small_model_set, paper_test_recordings, Condition("begin", 0.5, 1.0, True))
    assert rest.late > 0  # the comparison mode does see the rest, and counts those as late
    assert all(not o.correct for o in rest.outcomes if o.late)
    assert rest.success_rate <= (rest.n - rest.late - rest.undecided) / rest.n


def test_the_cut_keeps_the_movement_bounds(small_model_set, paper_test_recordings):
    rec = paper_test_recordings[0]
    bounds = movement_bounds(rec.t, rec.wrist, small_model_set)
    t, _, (onset, end) = apply_condition(rec.t, rec.wrist, bounds, Condition())
    assert (onset, end) == bounds
    assert t[-1] <= end < rec.t[-1]


def test_a_decision_summary_says_late_only_when_the_fraction_is_known():
    from clp.evaluation import decision_summary
    from clp.recognition import Decision

    d = Decision(0, "L", "LO", 1.25, np.array([0.9, 0.1]))
    assert decision_summary(d, 0.5) == {
        "action": "L",
        "object": "LO",
        "label": "L(LO)",
        "t": 1.25,
        "fraction": 0.5,
        "late": False,
    }
    assert decision_summary(d, 1.2)["late"] is True
    assert decision_summary(d, None)["late"] is None


def test_the_movement_fraction_of_a_hand_that_never_moved_is_unknown(small_model_set):
    from clp.evaluation import movement_fraction

    t = np.linspace(0.0, 2.0, 201)
    assert movement_fraction(t, np.zeros((201, 3)), small_model_set, 1.0) is None
